//! Two "hosts" in one process (two run namespaces, each with its own gateway routes) joined by an in-memory
//! link: what one host publishes arrives on the other with the same content and the receiver's clock; wrong
//! types, sizes and paths are refused by name; a service forwarded both ways does not echo; frames cross raw
//! and as JPEG. The real Zenoh link between two network namespaces is `tests/netns.rs`.

#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_common::ipc::{self, RtNode};
use rt_common::time::monotonic_ns;
use rt_common::topics;
use rt_gateway::codec::FrameCodec;
use rt_gateway::gateway::{Gateway, Source};
use rt_gateway::route::{self, Link, RouteSpec};
use rt_gateway::GatewayError;
use shared_types::frame::{encoding, FrameHeader};
use shared_types::{ControlKind, MotionGoal, Payload, ServiceKind};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

type Wire = Arc<Mutex<VecDeque<(String, Vec<u8>)>>>;

/// One end of an in-memory link: puts go to the peer's inbox.
struct Mem {
    to_peer: Wire,
    inbox: Wire,
}

impl Link for Mem {
    fn put(&mut self, path: &str, msg: &[u8]) -> Result<(), GatewayError> {
        self.to_peer.lock().unwrap().push_back((path.into(), msg.to_vec()));
        Ok(())
    }
}

impl Source for Mem {
    fn next(&mut self, _timeout: Duration) -> Result<Option<(String, Vec<u8>)>, GatewayError> {
        Ok(self.inbox.lock().unwrap().pop_front())
    }
}

fn pair() -> (Mem, Mem, Wire) {
    let (a, b): (Wire, Wire) = Default::default();
    (Mem { to_peer: b.clone(), inbox: a.clone() }, Mem { to_peer: a, inbox: b.clone() }, b)
}

fn run(name: &str) -> String {
    format!("gwtest-{}-{name}", std::process::id())
}

fn spec(out: &[&str], inn: &[&str], codec: FrameCodec) -> RouteSpec {
    RouteSpec {
        out: out.iter().map(|s| s.to_string()).collect(),
        inn: inn.iter().map(|s| s.to_string()).collect(),
        codec,
        frame_max_bytes: 320 * 240 * 3,
        control_out_targets: None,
    }
}

fn gateway(node: &RtNode, run: &str, side: &str, s: &RouteSpec, link: Mem) -> Gateway<Mem> {
    Gateway::new(side, route::open_routes(node, run, s, 7).unwrap(), link, 100_000_000, 500_000_000)
}

fn steps(gws: &mut [&mut Gateway<Mem>], n: usize) {
    for _ in 0..n {
        for g in gws.iter_mut() {
            g.step(monotonic_ns, Duration::ZERO).unwrap();
        }
    }
}

#[test]
fn a_q_ref_crosses_with_its_content_and_the_receivers_clock() {
    let (ra, rb) = (run("qa"), run("qb"));
    let (na, nb) = (ipc::node(&ra, "a").unwrap(), ipc::node(&rb, "b").unwrap());
    let (la, lb, _) = pair();
    let mut ga = gateway(&na, &ra, "offboard", &spec(&["hit/q_ref"], &[], FrameCodec::Raw), la);
    let mut gb = gateway(&nb, &rb, "robot", &spec(&[], &["hit/q_ref"], FrameCodec::Raw), lb);
    let mut p = topics::HIT_Q_REF.publisher(&na, &ra, 1).unwrap();
    let sub = topics::HIT_Q_REF.subscriber(&nb, &rb, 16).unwrap();
    let mut g = MotionGoal::zeroed();
    g.n_joints = 29;
    g.q_ref_rad[3] = 0.25;
    g.q_ref_mask[3] = 1;
    g.header.sim_time_ns = 40_000_000;
    g.header.source_seq = 17;
    // The sender's clock far from ours: a state 2 ms old when the q_ref was written, 1 h away.
    g.header.wall_time_ns = 3_600_000_000_000 + 5_000_000;
    g.header.source_wall_ns = 3_600_000_000_000 + 3_000_000;
    p.send(&g).unwrap();
    let before = monotonic_ns();
    steps(&mut [&mut ga, &mut gb], 2);
    let got = sub.recv().unwrap().expect("the q_ref crossed");
    let after = monotonic_ns();
    assert_eq!((got.n_joints, got.q_ref_rad[3], got.q_ref_mask[3]), (29, 0.25, 1));
    assert_eq!((got.header.sim_time_ns, got.header.source_seq), (40_000_000, 17), "sim time and source pass unchanged");
    assert!((before..=after).contains(&got.header.wall_time_ns), "wall time is the receiver's: {}", got.header.wall_time_ns);
    let age = got.header.wall_time_ns - got.header.source_wall_ns;
    assert!((2_000_000..2_000_000 + (after - before)).contains(&age), "the source's age kept on our clock: {age} ns");
    assert_eq!(ga.report().routes[0].out, 1);
    assert_eq!(gb.report().routes[0].delivered, 1);
}

#[test]
fn a_service_forwarded_both_ways_does_not_echo() {
    let (ra, rb) = (run("ca"), run("cb"));
    let (na, nb) = (ipc::node(&ra, "a").unwrap(), ipc::node(&rb, "b").unwrap());
    let (la, lb, _) = pair();
    let both = spec(&["supervisor/control"], &["supervisor/control"], FrameCodec::Raw);
    let mut ga = gateway(&na, &ra, "robot", &both, la);
    let mut gb = gateway(&nb, &rb, "offboard", &both, lb);
    let mut p = topics::CONTROL.publisher(&na, &ra, 1).unwrap();
    let sub_a = topics::CONTROL.subscriber(&na, &ra, 16).unwrap();
    let sub_b = topics::CONTROL.subscriber(&nb, &rb, 16).unwrap();
    let mut c = shared_types::Control::zeroed();
    c.kind = 3;
    p.send(&c).unwrap();
    steps(&mut [&mut ga, &mut gb], 6);
    assert_eq!(sub_b.latest().unwrap().map(|c| c.kind), Some(3));
    let mut seen_a = 0;
    while sub_a.recv().unwrap().is_some() {
        seen_a += 1;
    }
    assert_eq!(seen_a, 1, "host A sees its own control once, not echoed back");
    assert_eq!((ga.report().routes[0].out, gb.report().routes[0].out), (1, 0), "B does not send A's message back");
}

#[test]
fn the_offboard_hosts_controls_reach_the_robot_only_when_aimed_at_a_robot_service() {
    let (ra, rb) = (run("fa"), run("fb"));
    let (na, nb) = (ipc::node(&ra, "a").unwrap(), ipc::node(&rb, "b").unwrap());
    let (la, lb, _) = pair();
    let mut off = spec(&["supervisor/control"], &[], FrameCodec::Raw);
    off.control_out_targets = Some(vec![ServiceKind::Sim, ServiceKind::Pd]);
    let mut ga = gateway(&na, &ra, "offboard", &off, la);
    let mut gb = gateway(&nb, &rb, "robot", &spec(&[], &["supervisor/control"], FrameCodec::Raw), lb);
    let mut p = topics::CONTROL.publisher(&na, &ra, 1).unwrap();
    let sub_b = topics::CONTROL.subscriber(&nb, &rb, 16).unwrap();
    // The off-board supervisor's broadcast STOP and its skill command stay there; the top layer's STOP for the sim crosses.
    for (kind, target) in
        [(ControlKind::Stop, None), (ControlKind::SetSkill, Some(ServiceKind::Hit)), (ControlKind::Stop, Some(ServiceKind::Sim))]
    {
        p.send(&shared_types::Control::new(kind, target)).unwrap();
    }
    steps(&mut [&mut ga, &mut gb], 6);
    let mut got = Vec::new();
    while let Some(c) = sub_b.recv().unwrap() {
        got.push((c.kind(), c.target()));
    }
    assert_eq!(got, [(Ok(ControlKind::Stop), Ok(Some(ServiceKind::Sim)))]);
}

#[test]
fn wrong_types_and_unknown_paths_are_refused_by_name() {
    let ra = run("wa");
    let na = ipc::node(&ra, "a").unwrap();
    let err = route::open_routes(&na, &ra, &spec(&["hit/qref"], &[], FrameCodec::Raw), 1).err().expect("unknown path refused");
    assert!(err.to_string().contains("\"hit/qref\" is not a service") && err.to_string().contains("hit/q_ref"), "{err}");
    let (la, lb, to_b) = pair();
    let mut gb = gateway(&na, &ra, "robot", &spec(&[], &["hit/q_ref"], FrameCodec::Raw), lb);
    drop(la);
    let mut msg = Vec::new();
    rt_gateway::wire::begin(&mut msg, rt_gateway::wire::Kind::Typed, 1, "g1rt.MotionGoal.v0");
    msg.extend_from_slice(&[0u8; 16]);
    to_b.lock().unwrap().push_back(("hit/q_ref".into(), msg));
    to_b.lock().unwrap().push_back(("pd/status".into(), vec![0u8; 40]));
    gb.step(monotonic_ns, Duration::ZERO).unwrap();
    let r = gb.report();
    assert_eq!(r.routes[0].refused, 1);
    let why = r.routes[0].last_error.clone().unwrap();
    assert!(why.contains("g1rt.MotionGoal.v0") && why.contains("same shared-types"), "{why}");
    assert_eq!((r.unrouted, r.unrouted_paths.clone()), (1, vec!["pd/status".to_string()]));
}

fn frames_cross(codec: FrameCodec, name: &str) -> (FrameHeader, Vec<u8>, Vec<u8>) {
    let (ra, rb) = (run(&format!("{name}a")), run(&format!("{name}b")));
    let (na, nb) = (ipc::node(&ra, "a").unwrap(), ipc::node(&rb, "b").unwrap());
    let (la, lb, _) = pair();
    let mut ga = gateway(&na, &ra, "robot", &spec(&["camera/0"], &[], codec), la);
    let mut gb = gateway(&nb, &rb, "offboard", &spec(&[], &["camera/0"], codec), lb);
    let (w, h) = (320u32, 240u32);
    let mut p = topics::CAMERA.publisher(&na, &ra, 0, (w * h * 3) as usize, 1).unwrap();
    let mut sub = topics::CAMERA.subscriber(&nb, &rb, 0, 4, (w * h * 3) as usize).unwrap();
    let px: Vec<u8> = (0..w * h).flat_map(|i| [(i % w * 255 / w) as u8, (i / w * 255 / h) as u8, 128]).collect();
    let hdr = FrameHeader {
        camera_id: 0,
        width_px: w,
        height_px: h,
        encoding: encoding::RGB8,
        stride_bytes: w * 3,
        data_bytes: w * h * 3,
        ..Default::default()
    };
    p.send_with(hdr, |d| d.copy_from_slice(&px)).unwrap();
    steps(&mut [&mut ga, &mut gb], 2);
    let (h2, data) = sub.recv_with(|h, d| (*h, d.to_vec())).unwrap().expect("the frame crossed");
    (h2, data, px)
}

#[test]
fn frames_cross_raw_bit_for_bit_and_as_jpeg_close() {
    let (h, data, px) = frames_cross(FrameCodec::Raw, "fr");
    assert_eq!((h.encoding, h.width_px, h.height_px), (encoding::RGB8, 320, 240));
    assert!(data == px, "raw: the same bytes");
    let (h, data, px) = frames_cross(FrameCodec::Jpeg { quality: 85 }, "fj");
    assert_eq!((h.encoding, h.data_bytes), (encoding::RGB8, 320 * 240 * 3), "decoded back to RGB8 on the receiving host");
    let err: f64 = data.iter().zip(&px).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / px.len() as f64;
    assert!(err > 0.0 && err < 3.0, "JPEG: close, not equal ({err})");
}

/// Every routed payload's fields tile it without padding (the gateway sends all `size_of` bytes), read from
/// shared-types' layout golden file.
#[test]
fn every_routed_payload_is_padding_free() {
    let golden = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared-types/tests/layout.golden")).unwrap();
    let mut types = 0;
    let mut cur: Option<(String, u64, u64)> = None; // (name, size, covered up to)
    let check = |c: Option<(String, u64, u64)>| {
        if let Some((n, size, end)) = c {
            assert_eq!(end, size, "{n}: fields end at {end}, the struct is {size} bytes (padding)");
        }
    };
    for line in golden.lines().filter(|l| !l.starts_with('#') && !l.starts_with("layout_version")) {
        let kv = |k: &str| line.split_whitespace().find_map(|w| w.strip_prefix(k)).and_then(|v| v.parse::<u64>().ok());
        if !line.starts_with(' ') {
            check(cur.take());
            cur = Some((line.split_whitespace().next().unwrap_or("").into(), kv("size=").unwrap(), 0));
            types += 1;
        } else if let Some((n, _, end)) = cur.as_mut() {
            let (off, size) = (kv("offset=").unwrap(), kv("size=").unwrap());
            assert_eq!(off, *end, "{n}: a gap before offset {off}");
            *end = off + size;
        }
    }
    check(cur);
    assert!(types >= 15, "{types} types read");
}

#[test]
fn the_robot_description_is_sent_again_when_the_peer_connects() {
    let (ra, rb) = (run("la"), run("lb"));
    let (na, nb) = (ipc::node(&ra, "a").unwrap(), ipc::node(&rb, "b").unwrap());
    let (la, lb, to_b) = pair();
    let mut ga = gateway(&na, &ra, "robot", &spec(&["sim/robot_info"], &[], FrameCodec::Raw), la);
    let mut gb = gateway(&nb, &rb, "offboard", &spec(&[], &["sim/robot_info"], FrameCodec::Raw), lb);
    let mut p = topics::ROBOT_INFO.publisher(&na, &ra, 1).unwrap();
    let mut info = shared_types::RobotInfo::zeroed();
    info.n_joints = 29;
    p.send(&info).unwrap();
    ga.step(monotonic_ns, Duration::ZERO).unwrap();
    // Lost on the way (the peer was not connected yet): only A's heartbeat may be left of it.
    to_b.lock().unwrap().retain(|(path, _)| path != "sim/robot_info");
    gb.step(monotonic_ns, Duration::ZERO).unwrap(); // B's heartbeat → A
    let sub = topics::ROBOT_INFO.subscriber(&nb, &rb, 2).unwrap();
    assert!(sub.recv().unwrap().is_none(), "nothing yet on B");
    ga.step(monotonic_ns, Duration::ZERO).unwrap(); // A sees B: link up → the description again
    gb.step(monotonic_ns, Duration::ZERO).unwrap();
    assert_eq!(sub.recv().unwrap().map(|i| i.n_joints), Some(29), "B got the description after connecting");
    assert!(ga.link_up() && gb.link_up());
}
