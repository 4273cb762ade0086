//! One-way IPC latency: a publisher process and a subscriber process (or two threads for the
//! in-process `crossbeam` floor), one payload, one transport.
//!
//! Timed span: from the publisher's `CLOCK_MONOTONIC` read just before send (the message already
//! written in the loan / send buffer; filling it is not timed) to the subscriber's clock read when
//! it first touches the payload (sockets: once the whole message has been read). The stamp travels
//! inside the payload: `JointTargets.header.wall_time_ns`, or the first 8 bytes of a frame pair.
//! The publisher paces sends on absolute deadlines so queueing is not what is measured.

use std::io::{Read, Write};
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use rt_common::time::{monotonic_ns, Periodic};
use serde::{Deserialize, Serialize};
use shared_types::{JointTargets, Payload as _};

use crate::hist::{self, Summary};

/// Bytes of a binocular frame pair: 2 × 640×480 RGB.
pub const FRAME_BYTES: usize = 2 * 640 * 480 * 3;
/// Bytes of the real `JointTargets` message.
pub const JT_BYTES: usize = core::mem::size_of::<JointTargets>();
/// Byte offset of the stamp in a `JointTargets` (`header.wall_time_ns`).
pub const JT_STAMP_AT: usize = core::mem::offset_of!(JointTargets, header) + core::mem::offset_of!(shared_types::Header, wall_time_ns);
/// A subscriber waits at most this long for the next message before giving up.
const STALL_NS: u64 = 10_000_000_000;

/// The transports compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// iceoryx2 zero-copy pub-sub, busy-polling receiver.
    Iceoryx2,
    /// iceoryx2 pub-sub plus an event service: notify after send, the receiver blocks on a Listener.
    Iceoryx2Event,
    /// Unix domain stream socket.
    Uds,
    /// TCP loopback with TCP_NODELAY.
    Tcp,
    /// In-process crossbeam channel between two threads (busy-polling receiver): the floor.
    Crossbeam,
}

impl Transport {
    /// Every transport, in table order.
    pub const ALL: [Transport; 5] = [Transport::Iceoryx2, Transport::Iceoryx2Event, Transport::Uds, Transport::Tcp, Transport::Crossbeam];
    /// Name in `latest.json`.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Iceoryx2Event => "iceoryx2_event",
            Transport::Uds => "uds",
            Transport::Tcp => "tcp",
            Transport::Crossbeam => "crossbeam",
        }
    }
    /// From its name.
    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| anyhow!("unknown transport '{s}' (iceoryx2 iceoryx2_event uds tcp crossbeam)"))
    }
}

/// The payloads compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    /// The real `shared_types::JointTargets`.
    JointTargets,
    /// 2 × 640×480 RGB.
    FramePair,
}

impl Payload {
    /// Both, in table order.
    pub const ALL: [Payload; 2] = [Payload::JointTargets, Payload::FramePair];
    /// Name in `latest.json`.
    pub fn name(self) -> &'static str {
        match self {
            Payload::JointTargets => "joint_targets",
            Payload::FramePair => "frame_pair",
        }
    }
    /// From its name.
    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| anyhow!("unknown payload '{s}' (joint_targets frame_pair)"))
    }
    /// Message size.
    pub fn bytes(self) -> usize {
        match self {
            Payload::JointTargets => JT_BYTES,
            Payload::FramePair => FRAME_BYTES,
        }
    }
    /// Where the send stamp lives.
    fn stamp_at(self) -> usize {
        match self {
            Payload::JointTargets => JT_STAMP_AT,
            Payload::FramePair => 0,
        }
    }
    /// Where the sequence number lives (written while filling, not timed).
    fn seq_at(self) -> usize {
        match self {
            Payload::JointTargets => 0,
            Payload::FramePair => 8,
        }
    }
}

/// One case: what both sides need to know.
#[derive(Debug, Clone)]
pub struct Case {
    /// Transport.
    pub transport: Transport,
    /// Payload.
    pub payload: Payload,
    /// Per-run iceoryx2 namespace / socket name.
    pub run_id: String,
    /// Recorded messages.
    pub samples: u64,
    /// Messages sent first and not recorded.
    pub warmup: u64,
    /// Publisher rate, Hz (absolute deadlines).
    pub rate_hz: f64,
    /// This side's CPU (None: not pinned).
    pub cpu: Option<usize>,
    /// The other side's CPU (in-process transport: the publisher thread).
    pub peer_cpu: Option<usize>,
    /// TCP port (publisher side).
    pub port: u16,
}

/// What the subscriber prints (one JSON line on stdout).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IpcResult {
    /// Transport name.
    pub transport: String,
    /// Payload name.
    pub payload: String,
    /// Message size.
    pub bytes: usize,
    /// Percentiles.
    #[serde(flatten)]
    pub summary: Summary,
    /// `[[quantile, ns], …]` for plots.
    pub quantiles: Vec<[f64; 2]>,
    /// Publisher rate, Hz.
    pub rate_hz: f64,
    /// Messages discarded as warm-up.
    pub warmup: u64,
    /// Subscriber / publisher CPUs (null: not pinned).
    pub cpus: [Option<usize>; 2],
}

/// The message as plain bytes, ready to copy into a loan or a send buffer (filling is not timed).
pub fn template(payload: Payload) -> Vec<u8> {
    match payload {
        Payload::JointTargets => {
            let mut t = JointTargets::zeroed();
            t.n_joints = 29;
            for j in 0..29 {
                t.q_rad[j] = 0.01 * j as f64;
                t.kp_nm_rad[j] = 100.0;
                t.kd_nm_s_rad[j] = 2.0;
                t.mask[j] = 1;
            }
            // SAFETY: JointTargets is repr(C) plain old data; reading its bytes is sound.
            let b = unsafe { core::slice::from_raw_parts((&t as *const JointTargets).cast::<u8>(), JT_BYTES) };
            b.to_vec()
        }
        Payload::FramePair => (0..FRAME_BYTES).map(|i| (i % 251) as u8).collect(),
    }
}

fn jt_from_bytes(b: &[u8]) -> JointTargets {
    assert_eq!(b.len(), JT_BYTES);
    // SAFETY: b holds the bytes of a valid JointTargets (made by `template`); read unaligned.
    unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<JointTargets>()) }
}

#[inline]
fn read_u64(b: &[u8], at: usize) -> u64 {
    u64::from_ne_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

#[inline]
fn write_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_ne_bytes());
}

fn service_name(c: &Case, suffix: &str) -> Result<ServiceName> {
    ServiceName::new(&format!("{}/bench/{}{}", c.run_id, c.payload.name(), suffix)).map_err(|e| anyhow!("service name: {e:?}"))
}

/// Subscriber buffer: deep enough that paced messages never overflow.
fn buffer(payload: Payload) -> usize {
    match payload {
        Payload::JointTargets => 16,
        Payload::FramePair => 4,
    }
}

/// Sets up the calling thread for a latency-critical side: pinned (where asked), 1 ns timer slack.
fn prepare_thread(cpu: Option<usize>) {
    if let Some(c) = cpu {
        rt_common::time::pin_to_cpu(c);
    }
    rt_common::time::set_timer_slack_ns(1);
}

/// Collects `warmup + samples` latencies from `next` (Some(latency) per message); `idle` runs when
/// nothing was there (spin, or block on a listener).
fn collect(
    c: &Case,
    mut next: impl FnMut() -> Result<Option<u64>>,
    mut idle: impl FnMut() -> Result<()>,
) -> Result<hdrhistogram::Histogram<u64>> {
    let mut h = hist::new_hist();
    let total = c.warmup + c.samples;
    let mut got = 0u64;
    let mut last = monotonic_ns();
    let mut polls = 0u32;
    while got < total {
        match next()? {
            Some(lat) => {
                if got >= c.warmup {
                    h.saturating_record(lat.max(1));
                }
                got += 1;
                polls = 0;
                last = monotonic_ns();
            }
            None => {
                idle()?;
                polls = polls.wrapping_add(1);
                if polls % 1024 == 0 && monotonic_ns() - last > STALL_NS {
                    bail!(
                        "{} {}: no message for {} s after {got} of {total}",
                        c.transport.name(),
                        c.payload.name(),
                        STALL_NS / 1_000_000_000
                    );
                }
            }
        }
    }
    Ok(h)
}

fn result(c: &Case, h: &hdrhistogram::Histogram<u64>) -> IpcResult {
    IpcResult {
        transport: c.transport.name().into(),
        payload: c.payload.name().into(),
        bytes: c.payload.bytes(),
        summary: Summary::of(h),
        quantiles: hist::quantiles(h),
        rate_hz: c.rate_hz,
        warmup: c.warmup,
        cpus: [c.cpu, c.peer_cpu],
    }
}

fn uds_path(run_id: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("rt-bench-{}.sock", rt_common::ipc::sanitize(run_id)))
}

/// The subscriber side. Calls `ready(info)` once it can receive (info: the TCP port, else 0), then
/// returns the histogram summary. For `crossbeam` it runs the publisher thread itself.
pub fn run_sub(c: &Case, ready: impl FnOnce(u16)) -> Result<IpcResult> {
    prepare_thread(c.cpu);
    let h = match c.transport {
        Transport::Iceoryx2 | Transport::Iceoryx2Event => {
            let node = rt_common::ipc::node(&c.run_id, "bench_sub").map_err(|e| anyhow!("{e}"))?;
            let listener = if c.transport == Transport::Iceoryx2Event {
                let ev = node
                    .service_builder(&service_name(c, "/event")?)
                    .event()
                    .open_or_create()
                    .map_err(|e| anyhow!("event service: {e:?}"))?;
                Some(ev.listener_builder().create().map_err(|e| anyhow!("listener: {e:?}"))?)
            } else {
                None
            };
            let wait = |l: &Option<iceoryx2::port::listener::Listener<ipc::Service>>| -> Result<()> {
                match l {
                    Some(l) => {
                        l.timed_wait(|_| {}, Duration::from_millis(200)).map_err(|e| anyhow!("listener wait: {e:?}"))?;
                    }
                    None => core::hint::spin_loop(),
                }
                Ok(())
            };
            match c.payload {
                Payload::JointTargets => {
                    let svc = open_jt(&node, c)?;
                    let sub = svc.subscriber_builder().buffer_size(buffer(c.payload)).create().map_err(|e| anyhow!("subscriber: {e:?}"))?;
                    ready(0);
                    collect(
                        c,
                        || {
                            Ok(sub.receive().map_err(|e| anyhow!("receive: {e:?}"))?.map(|s| {
                                let stamp = s.payload().header.wall_time_ns;
                                monotonic_ns().saturating_sub(stamp)
                            }))
                        },
                        || wait(&listener),
                    )?
                }
                Payload::FramePair => {
                    let svc = open_frames(&node, c)?;
                    let sub = svc.subscriber_builder().buffer_size(buffer(c.payload)).create().map_err(|e| anyhow!("subscriber: {e:?}"))?;
                    ready(0);
                    collect(
                        c,
                        || {
                            Ok(sub.receive().map_err(|e| anyhow!("receive: {e:?}"))?.map(|s| {
                                let stamp = read_u64(s.payload(), 0);
                                monotonic_ns().saturating_sub(stamp)
                            }))
                        },
                        || wait(&listener),
                    )?
                }
            }
        }
        Transport::Uds => {
            let path = uds_path(&c.run_id);
            let _ = std::fs::remove_file(&path);
            let l = std::os::unix::net::UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
            ready(0);
            let (mut s, _) = l.accept().context("accept")?;
            let _ = std::fs::remove_file(&path);
            s.set_read_timeout(Some(Duration::from_nanos(STALL_NS)))?;
            let h = stream_collect(c, &mut s)?;
            drop(s);
            h
        }
        Transport::Tcp => {
            let l = std::net::TcpListener::bind("127.0.0.1:0").context("bind 127.0.0.1:0")?;
            let port = l.local_addr()?.port();
            ready(port);
            let (mut s, _) = l.accept().context("accept")?;
            s.set_nodelay(true)?;
            s.set_read_timeout(Some(Duration::from_nanos(STALL_NS)))?;
            stream_collect(c, &mut s)?
        }
        Transport::Crossbeam => {
            ready(0);
            inproc(c)?
        }
    };
    Ok(result(c, &h))
}

fn stream_collect(c: &Case, s: &mut impl Read) -> Result<hdrhistogram::Histogram<u64>> {
    let mut buf = vec![0u8; c.payload.bytes()];
    let at = c.payload.stamp_at();
    collect(
        c,
        || {
            s.read_exact(&mut buf).context("read")?;
            // The whole message is in: the clock read counts from here.
            let now = monotonic_ns();
            Ok(Some(now.saturating_sub(read_u64(&buf, at))))
        },
        || Ok(()),
    )
}

type JtFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, JointTargets, ()>;
type FrameFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>;

fn open_jt(node: &rt_common::ipc::RtNode, c: &Case) -> Result<JtFactory> {
    node.service_builder(&service_name(c, "")?)
        .publish_subscribe::<JointTargets>()
        .subscriber_max_buffer_size(buffer(c.payload))
        .history_size(0)
        .max_publishers(1)
        .max_subscribers(1)
        .open_or_create()
        .map_err(|e| anyhow!("pub-sub service: {e:?}"))
}

fn open_frames(node: &rt_common::ipc::RtNode, c: &Case) -> Result<FrameFactory> {
    node.service_builder(&service_name(c, "")?)
        .publish_subscribe::<[u8]>()
        .subscriber_max_buffer_size(buffer(c.payload))
        .history_size(0)
        .max_publishers(1)
        .max_subscribers(1)
        .open_or_create()
        .map_err(|e| anyhow!("pub-sub service: {e:?}"))
}

fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz.max(1.0)) as u64
}

/// Waits (bounded) until `cond` holds.
fn wait_for(what: &str, mut cond: impl FnMut() -> bool) -> Result<()> {
    let t0 = monotonic_ns();
    while !cond() {
        if monotonic_ns() - t0 > STALL_NS {
            bail!("timed out waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// The publisher side (a separate process; not used for `crossbeam`).
pub fn run_pub(c: &Case) -> Result<()> {
    prepare_thread(c.cpu);
    let total = c.warmup + c.samples;
    let tpl = template(c.payload);
    let (seq_at, stamp_at) = (c.payload.seq_at(), c.payload.stamp_at());
    match c.transport {
        Transport::Iceoryx2 | Transport::Iceoryx2Event => {
            let node = rt_common::ipc::node(&c.run_id, "bench_pub").map_err(|e| anyhow!("{e}"))?;
            let ev = if c.transport == Transport::Iceoryx2Event {
                Some(
                    node.service_builder(&service_name(c, "/event")?)
                        .event()
                        .open_or_create()
                        .map_err(|e| anyhow!("event service: {e:?}"))?,
                )
            } else {
                None
            };
            let notifier = match &ev {
                Some(ev) => {
                    wait_for("the listener", || ev.dynamic_config().number_of_listeners() >= 1)?;
                    Some(ev.notifier_builder().create().map_err(|e| anyhow!("notifier: {e:?}"))?)
                }
                None => None,
            };
            let notify = || -> Result<()> {
                if let Some(n) = &notifier {
                    n.notify().map_err(|e| anyhow!("notify: {e:?}"))?;
                }
                Ok(())
            };
            let mut clock = Periodic::new(period_ns(c.rate_hz), monotonic_ns() + 20_000_000);
            match c.payload {
                Payload::JointTargets => {
                    let svc = open_jt(&node, c)?;
                    let p = svc.publisher_builder().max_loaned_samples(2).create().map_err(|e| anyhow!("publisher: {e:?}"))?;
                    wait_for("the subscriber", || svc.dynamic_config().number_of_subscribers() >= 1)?;
                    p.update_connections().map_err(|e| anyhow!("update_connections: {e:?}"))?;
                    let base = jt_from_bytes(&tpl);
                    for i in 0..total {
                        // Fill the loan in place (not timed).
                        let mut s = p.loan_uninit().map_err(|e| anyhow!("loan: {e:?}"))?.write_payload(base);
                        s.payload_mut().header.seq = i;
                        clock.wait();
                        s.payload_mut().header.wall_time_ns = monotonic_ns();
                        s.send().map_err(|e| anyhow!("send: {e:?}"))?;
                        notify()?;
                    }
                    wait_for("the subscriber to finish", || svc.dynamic_config().number_of_subscribers() == 0)?;
                }
                Payload::FramePair => {
                    let svc = open_frames(&node, c)?;
                    let p = svc
                        .publisher_builder()
                        .initial_max_slice_len(FRAME_BYTES)
                        .allocation_strategy(AllocationStrategy::Static)
                        .max_loaned_samples(2)
                        .create()
                        .map_err(|e| anyhow!("publisher: {e:?}"))?;
                    wait_for("the subscriber", || svc.dynamic_config().number_of_subscribers() >= 1)?;
                    p.update_connections().map_err(|e| anyhow!("update_connections: {e:?}"))?;
                    for i in 0..total {
                        // The frame is written in place in the shared-memory loan (not timed).
                        let mut s = p.loan_slice_uninit(FRAME_BYTES).map_err(|e| anyhow!("loan: {e:?}"))?.write_from_slice(&tpl);
                        write_u64(s.payload_mut(), seq_at, i);
                        clock.wait();
                        write_u64(s.payload_mut(), stamp_at, monotonic_ns());
                        s.send().map_err(|e| anyhow!("send: {e:?}"))?;
                        notify()?;
                    }
                    wait_for("the subscriber to finish", || svc.dynamic_config().number_of_subscribers() == 0)?;
                }
            }
        }
        Transport::Uds => {
            let path = uds_path(&c.run_id);
            let mut s = connect_retry(|| std::os::unix::net::UnixStream::connect(&path))?;
            stream_send(c, &mut s, &tpl)?;
            s.set_read_timeout(Some(Duration::from_nanos(STALL_NS)))?;
            let _ = s.read(&mut [0u8; 1]); // until the subscriber closes
        }
        Transport::Tcp => {
            let port = c.port;
            let mut s = connect_retry(|| std::net::TcpStream::connect(("127.0.0.1", port)))?;
            s.set_nodelay(true)?;
            stream_send(c, &mut s, &tpl)?;
            s.set_read_timeout(Some(Duration::from_nanos(STALL_NS)))?;
            let _ = s.read(&mut [0u8; 1]);
        }
        Transport::Crossbeam => bail!("crossbeam runs in one process: use the subscriber side"),
    }
    Ok(())
}

fn connect_retry<S>(mut f: impl FnMut() -> std::io::Result<S>) -> Result<S> {
    let t0 = monotonic_ns();
    loop {
        match f() {
            Ok(s) => return Ok(s),
            Err(e) if monotonic_ns() - t0 > STALL_NS => return Err(e).context("connect"),
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

fn stream_send(c: &Case, s: &mut impl Write, tpl: &[u8]) -> Result<()> {
    let mut buf = tpl.to_vec();
    let (seq_at, stamp_at) = (c.payload.seq_at(), c.payload.stamp_at());
    let mut clock = Periodic::new(period_ns(c.rate_hz), monotonic_ns() + 20_000_000);
    for i in 0..c.warmup + c.samples {
        // Fill the send buffer (not timed).
        buf.copy_from_slice(tpl);
        write_u64(&mut buf, seq_at, i);
        clock.wait();
        write_u64(&mut buf, stamp_at, monotonic_ns());
        s.write_all(&buf).context("write")?;
    }
    s.flush()?;
    Ok(())
}

/// In-process floor: a publisher thread and this (receiving) thread over a bounded crossbeam
/// channel. Buffers are preallocated and handed back over a second channel: nothing allocates per
/// message. The receiver busy-polls (`try_recv`), like the iceoryx2 busy-poll subscriber.
fn inproc(c: &Case) -> Result<hdrhistogram::Histogram<u64>> {
    let (tx, rx) = crossbeam_channel::bounded::<Box<[u8]>>(4);
    let (pool_tx, pool_rx) = crossbeam_channel::bounded::<Box<[u8]>>(4);
    let tpl = template(c.payload);
    for _ in 0..3 {
        pool_tx.send(tpl.clone().into_boxed_slice()).expect("pool");
    }
    let pc = c.clone();
    let publisher = std::thread::spawn(move || {
        prepare_thread(pc.peer_cpu);
        let (seq_at, stamp_at) = (pc.payload.seq_at(), pc.payload.stamp_at());
        let mut clock = Periodic::new(period_ns(pc.rate_hz), monotonic_ns() + 20_000_000);
        for i in 0..pc.warmup + pc.samples {
            let Ok(mut b) = pool_rx.recv_timeout(Duration::from_nanos(STALL_NS)) else { return };
            b.copy_from_slice(&tpl);
            write_u64(&mut b, seq_at, i);
            clock.wait();
            write_u64(&mut b, stamp_at, monotonic_ns());
            if tx.send(b).is_err() {
                return;
            }
        }
    });
    let at = c.payload.stamp_at();
    let h = collect(
        c,
        || match rx.try_recv() {
            Ok(b) => {
                let lat = monotonic_ns().saturating_sub(read_u64(&b, at));
                let _ = pool_tx.try_send(b);
                Ok(Some(lat))
            }
            Err(crossbeam_channel::TryRecvError::Empty) => Ok(None),
            Err(e) => Err(anyhow!("channel: {e}")),
        },
        || {
            core::hint::spin_loop();
            Ok(())
        },
    );
    publisher.join().map_err(|_| anyhow!("publisher thread panicked"))?;
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_stamp_offset() {
        assert_eq!(FRAME_BYTES, 1_843_200);
        assert_eq!(template(Payload::FramePair).len(), FRAME_BYTES);
        assert_eq!(template(Payload::JointTargets).len(), JT_BYTES);
        let mut b = template(Payload::JointTargets);
        write_u64(&mut b, JT_STAMP_AT, 0x1234_5678);
        assert_eq!(jt_from_bytes(&b).header.wall_time_ns, 0x1234_5678);
    }

    #[test]
    fn crossbeam_floor_runs_in_process() {
        let c = Case {
            transport: Transport::Crossbeam,
            payload: Payload::JointTargets,
            run_id: "unit".into(),
            samples: 50,
            warmup: 5,
            rate_hz: 5000.0,
            cpu: None,
            peer_cpu: None,
            port: 0,
        };
        let r = run_sub(&c, |_| {}).unwrap();
        assert_eq!(r.summary.samples, 50);
        assert_eq!(r.bytes, JT_BYTES);
    }
}
