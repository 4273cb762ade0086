//! `rt-gateway`: one host's end of a two-host link (see the crate's README.md). Wiring only.

use anyhow::Context;
use clap::Parser;
use rt_gateway::codec::FrameCodec;
use rt_gateway::gateway::Gateway;
use rt_gateway::link::{Endpoints, ZenohLink};
use rt_gateway::route::{self, RouteSpec};

/// Forwards chosen iceoryx2 services of one run to the peer host over Zenoh, and the peer's into it.
#[derive(Parser, Debug)]
#[command(name = "rt-gateway")]
struct Args {
    /// This host's run namespace (iceoryx2 services `<run>/<path>`).
    #[arg(long)]
    run: String,
    /// The link's name: the same on both hosts (Zenoh keys `g1rt/<link>/<side>/<path>`).
    #[arg(long)]
    link: String,
    /// This host: robot | offboard.
    #[arg(long)]
    side: String,
    /// Zenoh endpoint to listen on (e.g. tcp/10.0.0.1:7447); repeatable.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint of the peer (e.g. tcp/10.0.0.1:7447); repeatable, retried until it answers.
    #[arg(long)]
    connect: Vec<String>,
    /// Topic paths sent to the peer (comma-separated, e.g. sim/state,camera/0).
    #[arg(long, value_delimiter = ',')]
    out: Vec<String>,
    /// Topic paths taken from the peer.
    #[arg(long = "in", value_delimiter = ',')]
    inn: Vec<String>,
    /// Frames on the link: raw | jpeg.
    #[arg(long, default_value = "raw")]
    frames: String,
    /// JPEG quality (1–100).
    #[arg(long, default_value_t = 85)]
    jpeg_quality: u8,
    /// Largest raw frame published on this host, bytes (width × height × 3 of the cameras).
    #[arg(long, default_value_t = 320 * 240 * 3)]
    frame_max_bytes: usize,
    /// Heartbeat period, ms.
    #[arg(long, default_value_t = 100)]
    heartbeat_ms: u64,
    /// The link is down after this long without a message from the peer, ms.
    #[arg(long, default_value_t = 500)]
    link_timeout_ms: u64,
    /// Longest wait for the peer's next message when nothing goes out, µs (the Out routes' polling period).
    #[arg(long, default_value_t = 100)]
    idle_wait_us: u64,
    /// Epoch stamped into what this gateway publishes.
    #[arg(long, default_value_t = 1)]
    epoch: u32,
    /// Write the report (JSON) here at exit.
    #[arg(long)]
    report: Option<std::path::PathBuf>,
}

fn peer_of(side: &str) -> anyhow::Result<&'static str> {
    match side {
        "robot" => Ok("offboard"),
        "offboard" => Ok("robot"),
        other => anyhow::bail!("--side {other:?} is not one of robot, offboard"),
    }
}

fn main() -> anyhow::Result<()> {
    if std::env::args().any(|a| a == "--pipeline") {
        // Started by a supervisor of a split pipeline (`scripts/start PIPELINE --host robot|offboard`).
        rt_common::service_main(
            "gateway",
            |args| {
                let p = rt_pipeline::Pipeline::load(&args.pipeline).map_err(|e| format!("{e:#}"))?;
                let mut lines = Vec::new();
                for host in [rt_pipeline::hosts::Host::Robot, rt_pipeline::hosts::Host::Offboard] {
                    let (_, c) = rt_gateway::service::plan(&p, host).map_err(|e| format!("{e:#}"))?;
                    lines.push(format!("gateway ({}): out [{}], in [{}]", host.as_str(), c.out.join(", "), c.inn.join(", ")));
                }
                Ok(lines.join("\n"))
            },
            |args| rt_gateway::service::run(args).map_err(|e| format!("{e:#}")),
        );
        return Ok(());
    }
    let a = Args::parse();
    rt_common::signals::install();
    let peer = peer_of(&a.side)?;
    let codec = FrameCodec::parse(&a.frames, a.jpeg_quality).map_err(anyhow::Error::msg).context("--frames")?;
    let spec = RouteSpec { out: a.out.clone(), inn: a.inn.clone(), codec, frame_max_bytes: a.frame_max_bytes, control_out_targets: None };
    let node = rt_common::ipc::node(&a.run, &format!("gateway-{}", a.side))?;
    let routes = route::open_routes(&node, &a.run, &spec, a.epoch)?;
    let ep = Endpoints { listen: a.listen.clone(), connect: a.connect.clone() };
    let mut link = ZenohLink::open(&ep, &a.link, &a.side, peer)?;
    for p in a.out.iter().map(String::as_str).chain([rt_gateway::gateway::HEARTBEAT_PATH]) {
        link.declare(p)?;
    }
    eprintln!(
        "rt-gateway: {} side of link {:?}, run {}: out [{}], in [{}], frames {:?}; listen {:?}, connect {:?}",
        a.side,
        a.link,
        a.run,
        a.out.join(", "),
        a.inn.join(", "),
        codec,
        a.listen,
        a.connect
    );
    let mut gw = Gateway::new(&a.side, routes, link, a.heartbeat_ms * 1_000_000, a.link_timeout_ms * 1_000_000);
    let idle = std::time::Duration::from_micros(a.idle_wait_us);
    while !rt_common::signals::stop_requested() {
        let (_, event) = gw.step(rt_common::time::monotonic_ns, idle)?;
        if let Some(e) = event {
            eprintln!("rt-gateway: link to the {peer} host {}", if e.up { "up" } else { "DOWN (no message within the timeout)" });
        }
    }
    let report = serde_json::to_string(gw.report())?;
    if let Some(p) = &a.report {
        std::fs::write(p, &report).with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{report}");
    Ok(())
}
