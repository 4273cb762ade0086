//! One route per forwarded service: a local iceoryx2 port on each end of the link, typed by the topic table
//! (`rt_common::topics`), so a gateway carries exactly the services its config names and refuses every other.
//!
//! Out (this host → the peer): every local sample is read (not only the newest: control and ctl messages
//! must all cross) and put on the link. In (the peer → this host): each message is checked (envelope, type
//! name, size, layout version), then published locally **restamped on this host's clock**: `wall_time_ns` is
//! the receive time and `source_wall_ns` keeps the source's age (receive time − the age the sender saw), so
//! every staleness check downstream (PD target age, the tracker's q_ref age, the supervisor's heartbeats)
//! compares this host's stamps only, never the sender's clock. `sim_time_ns` and `source_seq` pass unchanged.
//! A service forwarded both ways skips the samples its own In port published (no echo).

use crate::codec::FrameCodec;
use crate::wire::{self, Envelope, Kind, WireError};
use crate::GatewayError;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::prelude::ZeroCopySend;
use rt_common::frames::{FramePub, FrameSub};
use rt_common::ipc::{Pub, RtNode, Sub};
use rt_common::topics::{self, Topic};
use shared_types::frame::FrameHeader;
use shared_types::Payload;

/// Where the forwarded messages go (the Zenoh session; a vector in tests).
pub trait Link {
    /// Puts one message for `path` (a topic path, e.g. `hit/q_ref`).
    fn put(&mut self, path: &str, msg: &[u8]) -> Result<(), GatewayError>;
}

/// One forwarded service.
pub trait Route {
    /// The topic path (below the run namespace).
    fn path(&self) -> &str;
    /// Out: every local sample waiting → the link. Returns how many were put.
    fn pump(&mut self, link: &mut dyn Link, buf: &mut Vec<u8>, now_ns: u64) -> Result<usize, GatewayError>;
    /// In: one message of the peer → the local service.
    fn deliver(&mut self, env: &Envelope, now_ns: u64) -> Result<(), GatewayError>;
    /// Out, when the link (re)comes up: a latched service's last sample again (the peer may have missed it).
    fn resend_latched(&mut self, _link: &mut dyn Link, _buf: &mut Vec<u8>, _now_ns: u64) -> Result<usize, GatewayError> {
        Ok(0)
    }
}

/// Services sent once and kept for late subscribers (the robot description): a gateway sends the last one again
/// whenever the link comes up, so a peer that connects (or reconnects) late still gets it.
pub const LATCHED_PATHS: [&str; 1] = ["sim/robot_info"];

/// The typed services a gateway can carry (paths of `rt_common::topics`), and `camera/<id>`.
pub const TYPED_PATHS: [&str; 15] = [
    "sim/robot_info",
    "sim/state",
    "sim/objects",
    "tracker/targets",
    "tracker/motion_goal",
    "pd/status",
    "pd/fsm_events",
    "supervisor/status",
    "supervisor/control",
    "supervisor/log",
    "supervisor/ctl_request",
    "supervisor/ctl_response",
    "supervisor/task_ack",
    "hit/q_ref",
    "hit/gains",
];

/// Where each end's restamped `source_wall_ns` comes from: the age the sender saw, put on this host's clock.
pub fn restamp(h: &mut shared_types::Header, now_ns: u64) {
    if h.source_wall_ns != 0 && h.wall_time_ns >= h.source_wall_ns {
        h.source_wall_ns = now_ns.saturating_sub(h.wall_time_ns - h.source_wall_ns);
    } else {
        h.source_wall_ns = 0;
    }
    // Pub::send stamps the local monotonic clock into a zero wall time.
    h.wall_time_ns = 0;
}

/// The bytes of a payload (or of a frame header).
fn payload_bytes<T: Copy + ZeroCopySend>(v: &T) -> &[u8] {
    // SAFETY: payloads are `#[repr(C)]` plain data whose fields tile the struct without implicit padding
    // (explicit `reserved` fields; `tests/padding.rs` checks every routed type against
    // shared-types/tests/layout.golden), so all `size_of::<T>()` bytes are initialised.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), core::mem::size_of::<T>()) }
}

/// A payload (or frame header) from bytes (`bytes.len() == size_of::<T>()`, checked by the caller), over `v`.
fn payload_from<T: Copy + ZeroCopySend>(mut v: T, bytes: &[u8]) -> T {
    let n = core::mem::size_of::<T>().min(bytes.len());
    // SAFETY: payloads hold only integers, floats and byte arrays (no bool, enum or pointer fields: the layout
    // golden file lists every field), for which every bit pattern is valid; `n` bytes fit in both.
    unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&mut v as *mut T).cast::<u8>(), n) };
    v
}

/// Which local samples a route sends to the peer.
type Keep<T> = Box<dyn Fn(&T) -> bool>;

/// A typed service's route.
struct TypedRoute<T: Payload + ZeroCopySend + core::fmt::Debug> {
    path: &'static str,
    sub: Option<Sub<T>>,
    publ: Option<Pub<T>>,
    own: Option<UniquePublisherId>,
    /// Latched services: the last sample sent.
    last: Option<T>,
    latched: bool,
    /// Which local samples go out (None: all).
    keep: Option<Keep<T>>,
}

impl<T: Payload + ZeroCopySend + core::fmt::Debug> TypedRoute<T> {
    fn put(&self, v: &T, link: &mut dyn Link, buf: &mut Vec<u8>, now_ns: u64) -> Result<(), GatewayError> {
        // SAFETY: type_name has no preconditions (iceoryx2 marks it unsafe for implementors only).
        wire::begin(buf, Kind::Typed, now_ns, unsafe { <T as ZeroCopySend>::type_name() });
        buf.extend_from_slice(payload_bytes(v));
        link.put(self.path, buf)
    }

    fn open(topic: &Topic<T>, node: &RtNode, run: &str, out: bool, inn: bool, epoch: u32) -> Result<Self, GatewayError> {
        let publ = if inn { Some(topic.publisher(node, run, epoch)?) } else { None };
        let sub = if out { Some(topic.subscriber_max_buffer(node, run)?) } else { None };
        let own = publ.as_ref().map(Pub::port_id);
        Ok(Self { path: topic.path, sub, publ, own, last: None, latched: LATCHED_PATHS.contains(&topic.path), keep: None })
    }
}

impl<T: Payload + ZeroCopySend + core::fmt::Debug> Route for TypedRoute<T> {
    fn path(&self) -> &str {
        self.path
    }

    fn pump(&mut self, link: &mut dyn Link, buf: &mut Vec<u8>, now_ns: u64) -> Result<usize, GatewayError> {
        let Some(sub) = self.sub.as_ref() else { return Ok(0) };
        let mut n = 0;
        while let Some((v, from)) = sub.recv_from()? {
            if Some(from) == self.own || self.keep.as_ref().is_some_and(|keep| !keep(&v)) {
                continue;
            }
            self.put(&v, link, buf, now_ns)?;
            if self.latched {
                self.last = Some(v);
            }
            n += 1;
        }
        Ok(n)
    }

    fn resend_latched(&mut self, link: &mut dyn Link, buf: &mut Vec<u8>, now_ns: u64) -> Result<usize, GatewayError> {
        match self.last {
            Some(v) => self.put(&v, link, buf, now_ns).map(|()| 1),
            None => Ok(0),
        }
    }

    fn deliver(&mut self, env: &Envelope, now_ns: u64) -> Result<(), GatewayError> {
        let Some(p) = self.publ.as_mut() else { return Err(GatewayError::NotForwarded { path: self.path.into(), dir: "in" }) };
        // SAFETY: as above.
        let name = unsafe { <T as ZeroCopySend>::type_name() };
        let body = env.typed_body(name, core::mem::size_of::<T>()).map_err(|e| GatewayError::Wire { path: self.path.into(), e })?;
        let mut v: T = payload_from(T::zeroed(), body);
        v.check().map_err(|e| GatewayError::Wire {
            path: self.path.into(),
            e: WireError::TypeName { expected: name.into(), found: e.to_string() },
        })?;
        restamp(v.header_mut(), now_ns);
        p.send(&v)?;
        Ok(())
    }
}

/// A camera's route: frames raw or JPEG on the link, always raw RGB8 on each host.
struct FrameRoute {
    path: String,
    sub: Option<FrameSub>,
    publ: Option<FramePub>,
    own: Option<UniquePublisherId>,
    codec: FrameCodec,
    scratch: Vec<u8>,
}

impl Route for FrameRoute {
    fn path(&self) -> &str {
        &self.path
    }

    fn pump(&mut self, link: &mut dyn Link, buf: &mut Vec<u8>, now_ns: u64) -> Result<usize, GatewayError> {
        let Some(sub) = self.sub.as_mut() else { return Ok(0) };
        let mut n = 0;
        while let Some(f) = sub.recv()? {
            if Some(f.publisher_id()) == self.own {
                continue;
            }
            // SAFETY: as above.
            let at = wire::begin(buf, Kind::Frame, now_ns, unsafe { <FrameHeader as ZeroCopySend>::type_name() });
            let mut h = *f.header();
            buf.extend_from_slice(&[0u8; core::mem::size_of::<FrameHeader>()]);
            self.codec.encode(&mut h, f.data(), buf).map_err(|detail| GatewayError::Codec { path: self.path.clone(), detail })?;
            buf[at..at + core::mem::size_of::<FrameHeader>()].copy_from_slice(payload_bytes(&h));
            link.put(&self.path, buf)?;
            n += 1;
        }
        Ok(n)
    }

    fn deliver(&mut self, env: &Envelope, now_ns: u64) -> Result<(), GatewayError> {
        let Some(p) = self.publ.as_mut() else { return Err(GatewayError::NotForwarded { path: self.path.clone(), dir: "in" }) };
        let hs = core::mem::size_of::<FrameHeader>();
        // SAFETY: as above.
        let name = unsafe { <FrameHeader as ZeroCopySend>::type_name() };
        if env.type_name != name || env.body.len() < hs {
            let e = WireError::TypeName { expected: name.into(), found: env.type_name.into() };
            return Err(GatewayError::Wire { path: self.path.clone(), e });
        }
        let mut h: FrameHeader = payload_from(FrameHeader::default(), &env.body[..hs]);
        let data = &env.body[hs..];
        let codec_err = |detail| GatewayError::Codec { path: self.path.clone(), detail };
        FrameCodec::decode(&mut h, data, &mut self.scratch).map_err(codec_err)?;
        if h.data_bytes as usize > p.max_bytes() {
            return Err(codec_err(format!(
                "frame of {} bytes ({}×{}) exceeds the gateway's frame_max_bytes {}",
                h.data_bytes,
                h.width_px,
                h.height_px,
                p.max_bytes()
            )));
        }
        restamp(&mut h.header, now_ns);
        let px: &[u8] = if self.scratch.is_empty() { data } else { &self.scratch };
        p.send_with(h, |dst| dst.copy_from_slice(&px[..dst.len()]))?;
        Ok(())
    }
}

/// What a gateway carries: the paths out (this host → peer) and in, the frames' codec and size limit.
#[derive(Debug, Clone)]
pub struct RouteSpec {
    /// Paths sent to the peer.
    pub out: Vec<String>,
    /// Paths taken from the peer.
    pub inn: Vec<String>,
    /// Frames on the link.
    pub codec: FrameCodec,
    /// Largest raw frame published locally, bytes.
    pub frame_max_bytes: usize,
    /// Control messages sent to the peer: None, all; Some(kinds), only those targeted at one of these services
    /// (the off-board host's: its supervisor's broadcast STOP and its skill commands stay on that host).
    pub control_out_targets: Option<Vec<shared_types::ServiceKind>>,
}

/// Opens one route per distinct path of `spec` (a path in both lists is one route both ways).
pub fn open_routes(node: &RtNode, run: &str, spec: &RouteSpec, epoch: u32) -> Result<Vec<Box<dyn Route>>, GatewayError> {
    let mut paths: Vec<&str> = spec.out.iter().chain(spec.inn.iter()).map(String::as_str).collect();
    paths.sort_unstable();
    paths.dedup();
    let mut routes = Vec::with_capacity(paths.len());
    for path in paths {
        let out = spec.out.iter().any(|p| p == path);
        let inn = spec.inn.iter().any(|p| p == path);
        routes.push(open_route(node, run, path, out, inn, spec, epoch)?);
    }
    Ok(routes)
}

fn open_route(
    node: &RtNode,
    run: &str,
    path: &str,
    out: bool,
    inn: bool,
    spec: &RouteSpec,
    epoch: u32,
) -> Result<Box<dyn Route>, GatewayError> {
    if path == topics::CONTROL.path {
        let mut r = TypedRoute::open(&topics::CONTROL, node, run, out, inn, epoch)?;
        if let Some(kinds) = spec.control_out_targets.clone() {
            r.keep = Some(Box::new(move |c: &shared_types::Control| matches!(c.target(), Ok(Some(k)) if kinds.contains(&k))));
        }
        return Ok(Box::new(r));
    }
    macro_rules! typed {
        ($($t:ident),*) => {
            $(if path == topics::$t.path {
                return Ok(Box::new(TypedRoute::open(&topics::$t, node, run, out, inn, epoch)?));
            })*
        };
    }
    typed!(
        ROBOT_INFO,
        ROBOT_STATE,
        SIM_OBJECTS,
        JOINT_TARGETS,
        MOTION_GOAL,
        PD_STATUS,
        FSM_EVENTS,
        SERVICE_STATUS,
        CONTROL,
        SUPERVISOR_LOG,
        CTL_REQUEST,
        CTL_RESPONSE,
        TASK_ACK,
        HIT_Q_REF,
        HIT_GAINS
    );
    if let Some(id) = path.strip_prefix("camera/").and_then(|s| s.parse::<u32>().ok()) {
        let publ = if inn { Some(topics::CAMERA.publisher(node, run, id, spec.frame_max_bytes, epoch)?) } else { None };
        let sub = if out { Some(topics::CAMERA.subscriber(node, run, id, 4, spec.frame_max_bytes.max(1 << 20))?) } else { None };
        let own = publ.as_ref().map(FramePub::port_id);
        return Ok(Box::new(FrameRoute { path: path.into(), sub, publ, own, codec: spec.codec, scratch: Vec::new() }));
    }
    Err(GatewayError::UnknownService { path: path.into() })
}
