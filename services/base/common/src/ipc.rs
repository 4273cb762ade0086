//! iceoryx2 setup shared by every process: a per-run namespace, one QoS table (so every process
//! opens each service with the same settings), and thin publisher/subscriber wrappers that stamp
//! and check headers.

use iceoryx2::node::NodeView;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shared_types::{Header, HeaderError, Payload, ServiceKind, ServiceState};

/// The node type every process uses (inter-process, not thread-safe ports).
pub type Svc = ipc::Service;
/// A node of this runtime.
pub type RtNode = Node<Svc>;

/// Errors of the IPC layer, with the service named.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node '{node}': {detail}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open iceoryx2 service '{service}' ({payload}): {detail}")]
    Service {
        /// Service name.
        service: String,
        /// Payload type.
        payload: &'static str,
        /// iceoryx2's error, explained.
        detail: String,
    },
    /// A port could not be created.
    #[error("cannot create a {port} on '{service}': {detail}")]
    Port {
        /// "publisher" | "subscriber".
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Sending failed.
    #[error("send on '{service}' failed: {detail}")]
    Send {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Receiving failed.
    #[error("receive on '{service}' failed: {detail}")]
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The peer writes another layout.
    #[error(transparent)]
    Layout(#[from] HeaderError),
}

/// The iceoryx2 config of a run: its own file prefix, so a run's shared memory and files are
/// separate from every other run's (`/dev/shm/iox2_<run>_…`, `/tmp/iceoryx2/…`).
pub fn run_config(run_id: &str) -> Config {
    let mut cfg = Config::default();
    let prefix = format!("g1rt_{}_", sanitize(run_id));
    cfg.global.prefix = FileName::new(prefix.as_bytes()).expect("sanitized prefix is a valid file name");
    cfg
}

/// Characters allowed in the file prefix.
pub fn sanitize(run_id: &str) -> String {
    run_id.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '-' }).take(48).collect()
}

/// Creates this process's node in the run's namespace. Signal handling is left to the service
/// (iceoryx2's own handler is disabled so SIGTERM means an orderly stop we control).
pub fn node(run_id: &str, name: &str) -> Result<RtNode, IpcError> {
    let cfg = run_config(run_id);
    let node_name = NodeName::new(name).map_err(|e| IpcError::Node { node: name.into(), detail: format!("{e:?}") })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| IpcError::Node { node: name.into(), detail: format!("{e:?}") })
}

/// Quality of service of one service; every process opens a service with the same values.
#[derive(Debug, Clone, Copy)]
pub struct Qos {
    /// Largest subscriber buffer (the recorder takes the largest).
    pub max_buffer: usize,
    /// History kept for late subscribers.
    pub history: usize,
    /// Publishers: old + new instance during a swap + one not yet cleaned up.
    pub max_publishers: usize,
    /// Subscribers.
    pub max_subscribers: usize,
}

impl Qos {
    /// Per-step streams (state, motor command): the recorder's buffer (1.28 s at 200 Hz; lockstep
    /// waits for the recorder at half of it). Each publisher's data segment holds
    /// max_buffer × max_subscribers samples, and a process that connects to a new publisher (the PD
    /// after a tracker swap) maps and — being mlocked — populates that whole segment inside its loop:
    /// keep these no larger than needed (1024/256 made 17 MB / 4.3 MB segments).
    pub const STREAM: Qos = Qos { max_buffer: 256, history: 1, max_publishers: 4, max_subscribers: 8 };
    /// Policy-rate streams (≥ STREAM.max_buffer / 2 / the smallest tracker decimation).
    pub const POLICY: Qos = Qos { max_buffer: 64, history: 1, max_publishers: 4, max_subscribers: 8 };
    /// Low-rate status and control.
    pub const STATUS: Qos = Qos { max_buffer: 64, history: 1, max_publishers: 16, max_subscribers: 8 };
    /// Latched description.
    pub const LATCHED: Qos = Qos { max_buffer: 2, history: 1, max_publishers: 2, max_subscribers: 16 };
    /// Camera frames (`[u8]` + `FrameHeader`, see `crate::frames`). Each publisher's segment holds
    /// about max_subscribers × (max_buffer + 2) frames (4 × 18 × 230 KB = 17 MB at 320×240, 69 MB at
    /// 640×480); lockstep keeps the recorder's frame backlog under max_buffer − 3 (the sim's
    /// recorder wait shrinks to that many frame periods).
    pub const FRAMES: Qos = Qos { max_buffer: 16, history: 1, max_publishers: 3, max_subscribers: 4 };
}

/// An opened pub-sub service.
pub type PubSub<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;

/// Opens (or creates) a publish-subscribe service with the QoS table's settings.
pub fn open<T: Payload + ZeroCopySend + core::fmt::Debug>(node: &RtNode, name: &str, qos: Qos) -> Result<PubSub<T>, IpcError> {
    let sname =
        ServiceName::new(name).map_err(|e| IpcError::Service { service: name.into(), payload: T::NAME, detail: format!("{e:?}") })?;
    node.service_builder(&sname)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(qos.max_buffer)
        .history_size(qos.history)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(32)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| {
            let detail = match format!("{e:?}") {
                d if d.contains("IncompatibleTypes") => format!(
                    "{d}: a peer uses another payload type or layout version for this service (this process: {}); rebuild every service from the same shared-types",
                    T::NAME
                ),
                d => d,
            };
            IpcError::Service { service: name.into(), payload: T::NAME, detail }
        })
}

/// A publisher that stamps headers (sequence, epoch, layout version).
pub struct Pub<T: Payload + ZeroCopySend + core::fmt::Debug> {
    inner: iceoryx2::port::publisher::Publisher<Svc, T, ()>,
    svc: PubSub<T>,
    service: String,
    seq: u64,
    epoch: u32,
}

impl<T: Payload + ZeroCopySend + core::fmt::Debug> Pub<T> {
    /// Creates a publisher on `service`.
    pub fn new(node: &RtNode, name: &str, qos: Qos, epoch: u32) -> Result<Self, IpcError> {
        let svc = open::<T>(node, name, qos)?;
        let inner = svc.publisher_builder().max_loaned_samples(2).create().map_err(|e| IpcError::Port {
            port: "publisher",
            service: name.into(),
            detail: format!("{e:?}"),
        })?;
        Ok(Self { inner, svc, service: name.into(), seq: 0, epoch })
    }

    /// Subscribers on the service now (a publisher whose message nobody reads may skip building it).
    pub fn subscribers(&self) -> usize {
        subscriber_count(&self.svc)
    }

    /// Sends `value` with a fresh header (its `sim_time_ns`, `source_*` fields are kept). Zero-copy:
    /// the value is written straight into the shared-memory loan.
    #[inline]
    pub fn send(&mut self, value: &T) -> Result<(), IpcError> {
        let err = |e: String| IpcError::Send { service: self.service.clone(), detail: e };
        let _ = self.inner.update_connections();
        let sample = self.inner.loan_uninit().map_err(|e| err(format!("{e:?}")))?;
        let mut v = *value;
        let h: &mut Header = v.header_mut();
        h.seq = self.seq;
        h.epoch = self.epoch;
        h.layout_version = shared_types::LAYOUT_VERSION;
        if h.wall_time_ns == 0 {
            h.wall_time_ns = crate::time::monotonic_ns();
        }
        let sample = sample.write_payload(v);
        sample.send().map_err(|e| err(format!("{e:?}")))?;
        self.seq += 1;
        Ok(())
    }

    /// Fills the loan in place with `f` (no copy of the payload), then sends.
    #[inline]
    pub fn send_with(&mut self, f: impl FnOnce(&mut T)) -> Result<(), IpcError> {
        let err = |e: String| IpcError::Send { service: self.service.clone(), detail: e };
        let _ = self.inner.update_connections();
        let sample = self.inner.loan_uninit().map_err(|e| err(format!("{e:?}")))?;
        // Start from zero in the loan, then let the caller fill it in place.
        let mut sample = sample.write_payload(T::zeroed());
        let payload = sample.payload_mut();
        f(payload);
        let h = payload.header_mut();
        h.seq = self.seq;
        h.epoch = self.epoch;
        h.layout_version = shared_types::LAYOUT_VERSION;
        if h.wall_time_ns == 0 {
            h.wall_time_ns = crate::time::monotonic_ns();
        }
        sample.send().map_err(|e| err(format!("{e:?}")))?;
        self.seq += 1;
        Ok(())
    }

    /// Re-reads the subscriber list (a late subscriber is seen and gets the history).
    pub fn refresh(&self) {
        let _ = self.inner.update_connections();
    }

    /// This port's id (a gateway skips its own samples when it also forwards the service the other way).
    pub fn port_id(&self) -> iceoryx2::identifiers::UniquePublisherId {
        self.inner.id()
    }

    /// Samples sent.
    pub fn sent(&self) -> u64 {
        self.seq
    }
}

/// A subscriber that checks headers.
pub struct Sub<T: Payload + ZeroCopySend + core::fmt::Debug> {
    inner: iceoryx2::port::subscriber::Subscriber<Svc, T, ()>,
    service: String,
    svc: PubSub<T>,
}

impl<T: Payload + ZeroCopySend + core::fmt::Debug> Sub<T> {
    /// Creates a subscriber with `buffer` slots (≤ the QoS's max) that asks for the latest
    /// `history` samples on connect.
    pub fn new(node: &RtNode, name: &str, qos: Qos, buffer: usize) -> Result<Self, IpcError> {
        let svc = open::<T>(node, name, qos)?;
        let inner = svc.subscriber_builder().buffer_size(buffer.min(qos.max_buffer).max(1)).create().map_err(|e| IpcError::Port {
            port: "subscriber",
            service: name.into(),
            detail: format!("{e:?}"),
        })?;
        Ok(Self { inner, service: name.into(), svc })
    }

    /// Takes the next sample (copied out: payloads are small plain data), checking its layout.
    #[inline]
    pub fn recv(&self) -> Result<Option<T>, IpcError> {
        match self.inner.receive() {
            Ok(Some(s)) => {
                let v = *s.payload();
                v.check()?;
                Ok(Some(v))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(IpcError::Receive { service: self.service.clone(), detail: format!("{e:?}") }),
        }
    }

    /// Like [`Sub::recv`], with the id of the publisher that sent the sample.
    #[inline]
    pub fn recv_from(&self) -> Result<Option<(T, iceoryx2::identifiers::UniquePublisherId)>, IpcError> {
        match self.inner.receive() {
            Ok(Some(s)) => {
                let v = *s.payload();
                v.check()?;
                Ok(Some((v, s.header().publisher_id())))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(IpcError::Receive { service: self.service.clone(), detail: format!("{e:?}") }),
        }
    }

    /// Drains the queue and returns the newest sample.
    #[inline]
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        while let Some(v) = self.recv()? {
            last = Some(v);
        }
        Ok(last)
    }

    /// Publishers currently connected to the service.
    pub fn publishers(&self) -> usize {
        self.svc.dynamic_config().number_of_publishers()
    }

    /// Refreshes connections.
    pub fn refresh(&self) {
        let _ = self.inner.update_connections();
    }
}

/// Number of subscribers currently on a service.
pub fn subscriber_count<T: Payload + ZeroCopySend + core::fmt::Debug>(svc: &PubSub<T>) -> usize {
    svc.dynamic_config().number_of_subscribers()
}

/// Removes the iceoryx2 resources of dead nodes of this run's namespace (through iceoryx2's API).
/// Returns (dead nodes found, cleaned).
pub fn cleanup_dead_nodes(run_id: &str) -> (usize, usize) {
    let cfg = run_config(run_id);
    let mut dead = Vec::new();
    let _ = Node::<Svc>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let found = dead.len();
    let mut cleaned = 0;
    for view in dead {
        if view.try_remove_stale_resources().is_ok() {
            cleaned += 1;
        }
    }
    (found, cleaned)
}

/// Alive nodes of the run's namespace (name, pid).
pub fn alive_nodes(run_id: &str) -> Vec<(String, u32)> {
    let cfg = run_config(run_id);
    let mut out = Vec::new();
    let _ = Node::<Svc>::list(&cfg, |state| {
        if let NodeState::Alive(view) = state {
            let name = view.details().as_ref().map(|d| d.name().to_string()).unwrap_or_default();
            out.push((name, view.id().pid::<Svc>().map(|p| p.value() as u32).unwrap_or(0)));
        }
        CallbackProgression::Continue
    });
    out
}

/// Removes what is left of a run's namespace once no process uses it: dead nodes' resources,
/// then iceoryx2's per-namespace management segment (`/dev/shm/g1rt_<run>_…global_mgmt`), which
/// iceoryx2 keeps after the last node is gone. Returns true when the namespace is gone.
pub fn remove_namespace_if_unused(run_id: &str) -> bool {
    cleanup_dead_nodes(run_id);
    let cfg = run_config(run_id);
    let mut any = false;
    let _ = Node::<Svc>::list(&cfg, |state| {
        if !matches!(state, NodeState::Dead(_)) {
            any = true;
        }
        CallbackProgression::Continue
    });
    if any {
        return false;
    }
    // SAFETY: no node (alive, inaccessible or undefined) of this namespace exists, so no process
    // uses its management segment; iceoryx2's precondition for removing it.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Svc>(&cfg).is_ok() }
}

/// Why waiting for a latched sample (e.g. the sim's `RobotInfo`) ended without one.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// SIGINT/SIGTERM arrived while waiting.
    #[error("stopped while waiting for '{service}'")]
    Stopped {
        /// Service waited on.
        service: String,
    },
    /// Nothing arrived in time.
    #[error("nothing on iceoryx2 service '{service}' after {timeout_s:.1} s: {hint}")]
    Timeout {
        /// Service waited on.
        service: String,
        /// How long we waited, s.
        timeout_s: f64,
        /// What is probably wrong (names the publisher that should be there).
        hint: String,
    },
    /// Receiving failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Polls `poll` every `every` until it yields a value, `stop()` turns true, or `timeout` passes.
/// The one waiting loop behind [`wait_latched`]; plain code so tests drive it without iceoryx2.
pub fn poll_until<T>(
    service: &str,
    hint: &str,
    timeout: std::time::Duration,
    every: std::time::Duration,
    stop: impl Fn() -> bool,
    mut poll: impl FnMut() -> Result<Option<T>, IpcError>,
) -> Result<T, WaitError> {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(v) = poll()? {
            return Ok(v);
        }
        if stop() {
            return Err(WaitError::Stopped { service: service.into() });
        }
        if t0.elapsed() >= timeout {
            return Err(WaitError::Timeout { service: service.into(), timeout_s: timeout.as_secs_f64(), hint: hint.into() });
        }
        std::thread::sleep(every);
    }
}

/// Waits for the newest sample of a latched service (history 1), e.g. the sim's `RobotInfo`, until
/// `timeout` or a stop signal. `hint` says who should be publishing it ("is the sim running in
/// this run's namespace?"). Refreshes the subscriber's connections between polls.
pub fn wait_latched<T: Payload + ZeroCopySend + core::fmt::Debug>(
    sub: &Sub<T>,
    timeout: std::time::Duration,
    hint: &str,
) -> Result<T, WaitError> {
    poll_until(&sub.service, hint, timeout, std::time::Duration::from_millis(2), crate::signals::stop_requested, || {
        sub.refresh();
        sub.latest()
    })
}

/// How long a service waits for the sim's latched `RobotInfo` at start (the sim loads and compiles
/// its model first).
pub const ROBOT_INFO_WAIT: std::time::Duration = std::time::Duration::from_secs(30);

/// The hint of a wait for the sim's `RobotInfo`.
pub const ROBOT_INFO_HINT: &str = "no robot description: is the sim running in this run's namespace?";

/// A service's heartbeat on `<run>/supervisor/status`: its kind, pid, state and a progress counter.
pub struct Heartbeat {
    publisher: Pub<shared_types::ServiceStatus>,
    kind: ServiceKind,
    instance: u32,
}

impl Heartbeat {
    /// Opens the status service ([`crate::topics::SERVICE_STATUS`]) for a service of `kind`.
    pub fn new(node: &RtNode, run_id: &str, kind: ServiceKind, epoch: u32) -> Result<Self, IpcError> {
        let publisher = crate::topics::SERVICE_STATUS.publisher(node, run_id, epoch)?;
        Ok(Self { publisher, kind, instance: 0 })
    }

    /// Which instance of its kind this is ([`shared_types::ServiceStatus::instance`]: a tracker's policy slot).
    pub fn with_instance(self, instance: u32) -> Self {
        Self { instance, ..self }
    }

    /// Publishes one heartbeat with `state` and `counter` (ticks, steps, messages: whatever shows
    /// progress). A failed send is ignored: the supervisor treats a silent service as stalled, which is
    /// the right reaction.
    pub fn beat(&mut self, state: ServiceState, counter: u64) {
        self.beat_at(state, counter, 0);
    }

    /// [`Heartbeat::beat`] stamped with the sim time the service has reached (`sim_time_ns` in the
    /// header; 0 = none), e.g. the recorder's last recorded state.
    pub fn beat_at(&mut self, state: ServiceState, counter: u64, sim_time_ns: u64) {
        let (kind, instance) = (self.kind, self.instance);
        let _ = self.publisher.send_with(|s| {
            s.set_kind(kind);
            s.instance = instance;
            s.set_state(state);
            s.pid = std::process::id();
            s.counter = counter;
            s.header.sim_time_ns = sim_time_ns;
        });
    }
}

#[cfg(test)]
mod wait_tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn poll_until_returns_the_first_value() {
        let mut n = 0;
        let v = poll_until(
            "s",
            "h",
            Duration::from_secs(1),
            Duration::ZERO,
            || false,
            || {
                n += 1;
                Ok((n == 3).then_some(7))
            },
        );
        assert_eq!(v.unwrap(), 7);
        assert_eq!(n, 3);
    }

    #[test]
    fn poll_until_times_out_naming_service_and_hint() {
        let e = poll_until::<u8>(
            "run/sim/robot_info",
            "is the sim running?",
            Duration::from_millis(20),
            Duration::from_millis(1),
            || false,
            || Ok(None),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("run/sim/robot_info") && e.contains("is the sim running?"), "{e}");
    }

    #[test]
    fn poll_until_stops_on_request() {
        let e = poll_until::<u8>("s", "h", Duration::from_secs(5), Duration::ZERO, || true, || Ok(None)).unwrap_err();
        assert!(matches!(e, WaitError::Stopped { .. }), "{e}");
    }
}
