//! The gateway as a service of a split pipeline: each host's supervisor starts it (`--pipeline … --run-id …`,
//! the host in [`HOST_ENV`]) like every other service. Its routes are the pipeline's crossing services
//! ([`rt_pipeline::hosts::Hosts::crossing`]), the robot's end listens on `hosts.robot_listen`, the off-board
//! end connects to `hosts.robot_address`. READY once the routes and the Zenoh session are open (the peer may
//! come later); it stops on a signal (its supervisor terminates it once every other service of its host has
//! stopped), after a last pass that forwards what is still queued (the robot's STOP).

use crate::codec::FrameCodec;
use crate::gateway::{Gateway, GatewayReport, HEARTBEAT_PATH};
use crate::link::{Endpoints, ZenohLink};
use crate::route::{open_routes, RouteSpec};
use anyhow::Context;
use rt_common::ipc::{self, Heartbeat};
use rt_common::time::monotonic_ns;
use rt_common::ServiceArgs;
use rt_pipeline::hosts::{Crossing, Host, Hosts};
use rt_pipeline::Pipeline;
use shared_types::{ServiceKind, ServiceState};
use std::time::Duration;

/// The environment variable that tells a gateway started by a supervisor which host it is on.
pub const HOST_ENV: &str = "G1RT_HOST";

/// Longest wait for the peer's next message when nothing goes out (the Out routes' polling period).
const IDLE_WAIT: Duration = Duration::from_micros(100);

/// The services a pipeline runs (by name), for [`Hosts::crossing`].
pub fn pipeline_services(p: &Pipeline) -> Vec<String> {
    let mut s = p.supervisor.start_order.clone();
    if p.hit.is_some() && !s.iter().any(|x| x == "hit") {
        s.push("hit".into());
    }
    if p.task.is_some() {
        // The top layer, in the supervisor of its host.
        s.push("top".into());
    }
    s
}

/// The pipeline's `[hosts]` and what crosses from `host`'s side.
pub fn plan(p: &Pipeline, host: Host) -> anyhow::Result<(Hosts, Crossing)> {
    let hosts = p.hosts.clone().with_context(|| format!("pipeline {}: no [hosts] section: it runs on one host", p.name))?;
    let cameras = p.cameras.as_ref().map_or(0, |c| c.names.len());
    let crossing = hosts.crossing(host, &pipeline_services(p), cameras, p.scene.is_some());
    for path in crossing.out.iter().chain(&crossing.inn) {
        if !path.starts_with("camera/") && !crate::route::TYPED_PATHS.contains(&path.as_str()) {
            anyhow::bail!(
                "pipeline {}: {path} must cross between the hosts ([hosts] offboard = {:?}) but the gateway does not carry it: keep its publisher and subscribers on one host",
                p.name,
                hosts.offboard
            );
        }
    }
    Ok((hosts, crossing))
}

/// The process body; returns the report.
pub fn run(args: &ServiceArgs) -> anyhow::Result<GatewayReport> {
    let p = Pipeline::load(&args.pipeline)?;
    let host_s =
        std::env::var(HOST_ENV).with_context(|| format!("{HOST_ENV} is not set: the supervisor sets it (scripts/start --host)"))?;
    let host = Host::parse(&host_s).map_err(anyhow::Error::msg)?;
    let (hosts, crossing) = plan(&p, host)?;
    let run = args.run_id.as_str();
    let node = ipc::node(run, "gateway")?;
    let mut heartbeat = Heartbeat::new(&node, run, ServiceKind::Gateway, args.epoch)?;
    heartbeat.beat(ServiceState::Starting, 0);
    let codec = FrameCodec::parse(&hosts.frames, hosts.jpeg_quality).map_err(anyhow::Error::msg).context("hosts.frames")?;
    let frame_max_bytes = p.cameras.as_ref().map_or(0, |c| c.width_px as usize * c.height_px as usize * 3);
    // The off-board host's controls reach the robot only when aimed at a robot service (the top layer's end of the
    // task: STOP for the sim); its supervisor's own STOP and skill commands stay there.
    let control_out_targets =
        (host == Host::Offboard).then(|| vec![ServiceKind::Sim, ServiceKind::Bridge, ServiceKind::Pd, ServiceKind::Tracker]);
    let spec = RouteSpec { out: crossing.out.clone(), inn: crossing.inn.clone(), codec, frame_max_bytes, control_out_targets };
    let routes = open_routes(&node, run, &spec, args.epoch)?;
    let ep = match host {
        Host::Robot => Endpoints { listen: vec![hosts.robot_listen.clone()], connect: vec![] },
        Host::Offboard => Endpoints { listen: vec![], connect: vec![hosts.robot_address.clone()] },
    };
    let mut link = ZenohLink::open(&ep, hosts.link_name(&p.name), host.as_str(), host.peer().as_str())?;
    for path in crossing.out.iter().map(String::as_str).chain([HEARTBEAT_PATH]) {
        link.declare(path)?;
    }
    eprintln!(
        "rt-gateway: {} host of link {:?}: out [{}], in [{}], frames {:?}; {:?}",
        host.as_str(),
        hosts.link_name(&p.name),
        crossing.out.join(", "),
        crossing.inn.join(", "),
        codec,
        ep
    );
    let mut gw = Gateway::new(host.as_str(), routes, link, hosts.heartbeat_ms * 1_000_000, hosts.link_timeout_ms * 1_000_000);
    heartbeat.beat(ServiceState::Ready, 0);
    let mut beat_at = monotonic_ns();
    let mut running = false;
    while !rt_common::signals::stop_requested() {
        let (_, event) = gw.step(monotonic_ns, IDLE_WAIT)?;
        if let Some(e) = event {
            let peer = host.peer().as_str();
            eprintln!("rt-gateway: link to the {peer} host {}", if e.up { "up" } else { "DOWN (no message within hosts.link_timeout_ms)" });
        }
        let now = monotonic_ns();
        if !running || now - beat_at > 500_000_000 {
            // The counter: the link's state (1 up, 0 down) for `scripts/ctl status`.
            heartbeat.beat(ServiceState::Running, gw.link_up() as u64);
            beat_at = now;
            running = true;
        }
    }
    // What is still queued (the supervisor's STOP) goes out before the session closes.
    for _ in 0..3 {
        gw.step(monotonic_ns, Duration::from_millis(1))?;
    }
    heartbeat.beat(ServiceState::Stopping, gw.link_up() as u64);
    Ok(gw.report().clone())
}
