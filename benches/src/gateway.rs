//! The `gateway` section: one-way latency of a joint message and of a camera frame pair across two hosts
//! joined by `rt-gateway` (Zenoh over TCP), raw and JPEG, next to the same payloads over iceoryx2 on one host
//! (`gateway_baseline`), all in one bench run.
//!
//! The two hosts are two network namespaces joined by a veth pair (made here, addresses on that pair only),
//! each process tree also in a mount namespace of its own with a private `/dev/shm` and `/tmp`: iceoryx2's
//! shared memory of one "host" is invisible to the other, so data crosses only through the veth. Both
//! namespaces run on one kernel, so `CLOCK_MONOTONIC` is one clock: the one-way figures are exact here. Between
//! real hosts they need synchronised clocks (PTP, `ptp4l` + `phc2sys`, or chrony on a quiet LAN: tens of µs),
//! else report round trips.
//!
//! A probe (`rt-bench gateway-probe`) publishes on the sending host with its monotonic send time in the
//! payload's `sim_time_ns` (which no gateway rewrites) and the message index in `source_seq`; the receiving
//! probe takes `now − sim_time_ns` when it first reads the message (for a frame pair, when the second frame of
//! the pair has arrived). Needs root (`ip netns`, `mount`); without it every row says why it is missing.

use anyhow::{bail, Context, Result};
use rt_common::time::monotonic_ns;
use rt_common::topics;
use rt_gateway::netns::TwoHosts;
use serde_json::{json, Value};
use shared_types::frame::{encoding, FrameHeader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Frame size of the probe (the head cameras' 320 × 240 RGB8).
pub const FRAME_W: u32 = 320;
/// Frame height.
pub const FRAME_H: u32 = 240;

/// What a probe sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    /// `JointTargets` on `tracker/targets`.
    JointTargets,
    /// Two camera frames (`camera/0`, `camera/1`) of one stamp.
    FramePair,
}

impl Probe {
    /// By name.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "joint_targets" => Ok(Self::JointTargets),
            "frame_pair" => Ok(Self::FramePair),
            o => bail!("--payload joint_targets|frame_pair, not {o:?}"),
        }
    }
    fn name(self) -> &'static str {
        match self {
            Self::JointTargets => "joint_targets",
            Self::FramePair => "frame_pair",
        }
    }
    fn paths(self) -> &'static str {
        match self {
            Self::JointTargets => "tracker/targets",
            Self::FramePair => "camera/0,camera/1",
        }
    }
}

/// A synthetic head-camera image: smooth shading with fine texture (JPEG has real work; neither flat nor noise).
pub fn probe_image(w: u32, h: u32) -> Vec<u8> {
    let mut px = Vec::with_capacity((w * h * 3) as usize);
    let mut r: u32 = 0x1234_5678;
    for y in 0..h {
        for x in 0..w {
            r ^= r << 13;
            r ^= r >> 17;
            r ^= r << 5;
            let n = (r & 15) as u8;
            let checker = if (x / 16 + y / 16) % 2 == 0 { 40 } else { 0 };
            px.extend_from_slice(&[(x * 200 / w) as u8 + n, (y * 200 / h) as u8 + checker, 90 + n]);
        }
    }
    px
}

/// The sending probe: `warmup + samples` messages at `rate_hz` after `delay_s`.
pub fn run_send(run: &str, p: Probe, samples: u64, warmup: u64, rate_hz: f64, delay_s: f64) -> Result<()> {
    let node = rt_common::ipc::node(run, "probe-send")?;
    std::thread::sleep(std::time::Duration::from_secs_f64(delay_s));
    let period_ns = (1e9 / rate_hz) as u64;
    let mut next = monotonic_ns();
    let total = warmup + samples;
    match p {
        Probe::JointTargets => {
            let mut publ = topics::JOINT_TARGETS.publisher(&node, run, 1)?;
            for i in 0..total {
                rt_common::time::sleep_until_ns(next);
                next += period_ns;
                publ.send_with(|t| {
                    t.n_joints = 29;
                    t.header.source_seq = i;
                    t.header.sim_time_ns = monotonic_ns();
                })?;
            }
        }
        Probe::FramePair => {
            let bytes = (FRAME_W * FRAME_H * 3) as usize;
            let img = probe_image(FRAME_W, FRAME_H);
            let mut pubs = [topics::CAMERA.publisher(&node, run, 0, bytes, 1)?, topics::CAMERA.publisher(&node, run, 1, bytes, 1)?];
            for i in 0..total {
                rt_common::time::sleep_until_ns(next);
                next += period_ns;
                let t = monotonic_ns();
                for (cam, publ) in pubs.iter_mut().enumerate() {
                    let mut h = FrameHeader {
                        camera_id: cam as u32,
                        width_px: FRAME_W,
                        height_px: FRAME_H,
                        encoding: encoding::RGB8,
                        stride_bytes: FRAME_W * 3,
                        data_bytes: bytes as u32,
                        ..Default::default()
                    };
                    h.header.source_seq = i;
                    h.header.sim_time_ns = t;
                    publ.send_with(h, |d| d.copy_from_slice(&img))?;
                }
            }
        }
    }
    Ok(())
}

/// The receiving probe: latencies of messages `warmup..warmup + samples`, until they are in or `timeout_s`;
/// one JSON row.
pub fn run_recv(run: &str, p: Probe, samples: u64, warmup: u64, timeout_s: f64) -> Result<Value> {
    let node = rt_common::ipc::node(run, "probe-recv")?;
    let mut hist = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let end = monotonic_ns() + (timeout_s * 1e9) as u64;
    let last = warmup + samples - 1;
    let mut done = false;
    let mut record = |i: u64, stamp: u64, now: u64| {
        if i >= warmup {
            let _ = hist.record(now.saturating_sub(stamp).max(1));
        }
        i >= last
    };
    match p {
        Probe::JointTargets => {
            let sub = topics::JOINT_TARGETS.subscriber(&node, run, 64)?;
            while !done && monotonic_ns() < end {
                match sub.recv()? {
                    Some(t) => done = record(t.header.source_seq, t.header.sim_time_ns, monotonic_ns()),
                    None => std::hint::spin_loop(),
                }
            }
        }
        Probe::FramePair => {
            let bytes = (FRAME_W * FRAME_H * 3) as usize;
            let mut subs = [topics::CAMERA.subscriber(&node, run, 0, 8, bytes)?, topics::CAMERA.subscriber(&node, run, 1, 8, bytes)?];
            let mut seen = [u64::MAX; 2];
            while !done && monotonic_ns() < end {
                let mut any = false;
                for (k, s) in subs.iter_mut().enumerate() {
                    while let Some((i, stamp)) = s.recv_with(|h, _| (h.header.source_seq, h.header.sim_time_ns))? {
                        any = true;
                        seen[k] = i;
                        if seen[0] == seen[1] {
                            done = record(i, stamp, monotonic_ns());
                        }
                    }
                }
                if !any {
                    std::hint::spin_loop();
                }
            }
        }
    }
    let n = hist.len();
    Ok(json!({
        "samples": n, "expected": samples,
        "p50_ns": (n > 0).then(|| hist.value_at_quantile(0.5)), "p99_ns": (n > 0).then(|| hist.value_at_quantile(0.99)),
        "max_ns": (n > 0).then(|| hist.max()),
    }))
}

struct Case {
    probe: Probe,
    jpeg: bool,
    samples: u64,
    warmup: u64,
    rate_hz: f64,
}

const CASES: [Case; 3] = [
    Case { probe: Probe::JointTargets, jpeg: false, samples: 2000, warmup: 200, rate_hz: 500.0 },
    Case { probe: Probe::FramePair, jpeg: false, samples: 250, warmup: 25, rate_hz: 25.0 },
    Case { probe: Probe::FramePair, jpeg: true, samples: 250, warmup: 25, rate_hz: 25.0 },
];

/// One cross-host row.
fn cross_case(hosts: &TwoHosts, exe: &Path, out_dir: &Path, c: &Case) -> Result<Value> {
    let addr = &hosts.robot_addr;
    let (gw, e) = (gateway_exe(exe).display().to_string(), exe.display().to_string());
    let frames = if c.jpeg { "jpeg" } else { "raw" };
    let paths = c.probe.paths();
    let row_file = out_dir.join(format!("gateway-{}-{frames}.json", c.probe.name()));
    let log = |side: &str| out_dir.join(format!("gateway-{}-{frames}-{side}.log", c.probe.name())).display().to_string();
    let (log_r, log_o) = (log("robot"), log("offboard"));
    let _ = std::fs::remove_file(&row_file);
    let common = format!("--link bench --heartbeat-ms 100 --frames {frames} --frame-max-bytes {}", FRAME_W * FRAME_H * 3);
    let n = format!("--payload {} --samples {} --warmup {}", c.probe.name(), c.samples, c.warmup);
    let send_s = (c.samples + c.warmup) as f64 / c.rate_hz;
    let robot = format!(
        "{gw} --run gwr --side robot --listen tcp/{addr}:7447 --out {paths} {common} >{log_r} 2>&1 & G=$!; sleep 1; \
         {e} gateway-probe --role send --run gwr {n} --rate-hz {} --delay-s 1.5; sleep 1; kill -INT $G; wait $G",
        c.rate_hz
    );
    let offboard = format!(
        "{gw} --run gwo --side offboard --connect tcp/{addr}:7447 --in {paths} {common} >{log_o} 2>&1 & G=$!; sleep 1; \
         {e} gateway-probe --role recv --run gwo {n} --timeout-s {} > {}; kill -INT $G; wait $G",
        send_s + 8.0,
        row_file.display()
    );
    let steal = rt_common::steal::Interval::start();
    let mut b = hosts.on(false, &offboard).stdin(Stdio::null()).spawn().context("starting the offboard host")?;
    let a = hosts.on(true, &robot).stdin(Stdio::null()).output().context("running the robot host")?;
    let bs = b.wait()?;
    let steal_pct = steal.pct();
    if !a.status.success() || !bs.success() {
        bail!("robot host exit {}, offboard host exit {bs}: {}", a.status, String::from_utf8_lossy(&a.stderr).trim());
    }
    let mut row: Value = serde_json::from_str(std::fs::read_to_string(&row_file)?.trim()).context("the receiving probe's row")?;
    row["payload"] = json!(c.probe.name());
    row["encoding"] = json!(frames);
    row["steal_pct"] = json!(steal_pct);
    Ok(row)
}

/// One same-host iceoryx2 row (the probes alone, no gateway).
fn local_case(exe: &Path, c: &Case) -> Result<Value> {
    let run = format!("gwbase-{}", std::process::id());
    let args = |role: &str| {
        let mut v = vec!["gateway-probe".to_string(), "--role".into(), role.into(), "--run".into(), run.clone()];
        v.extend(["--payload", c.probe.name()].map(String::from));
        v.extend(["--samples".into(), c.samples.to_string(), "--warmup".into(), c.warmup.to_string()]);
        v
    };
    let steal = rt_common::steal::Interval::start();
    let recv = Command::new(exe).args(args("recv")).args(["--timeout-s", "30"]).stdout(Stdio::piped()).spawn()?;
    Command::new(exe).args(args("send")).args(["--rate-hz", &c.rate_hz.to_string(), "--delay-s", "0.5"]).status()?;
    let out = recv.wait_with_output()?;
    let mut row: Value = serde_json::from_slice(&out.stdout).context("the receiving probe's row")?;
    row["payload"] = json!(c.probe.name());
    row["encoding"] = json!("raw");
    row["steal_pct"] = json!(steal.pct());
    Ok(row)
}

fn gateway_exe(bench_exe: &Path) -> PathBuf {
    bench_exe.with_file_name("rt-gateway")
}

fn missing(c: &Case, why: &str) -> Value {
    json!({"payload": c.probe.name(), "encoding": if c.jpeg { "jpeg" } else { "raw" }, "samples": null, "p50_ns": null,
        "p99_ns": null, "max_ns": null, "steal_pct": null, "note": why})
}

/// The section: (`gateway` cross-host rows, `gateway_baseline` same-host rows).
pub fn section(exe: &Path, out_dir: &Path) -> (Vec<Value>, Vec<Value>) {
    let mut base = Vec::new();
    for c in CASES.iter().filter(|c| !c.jpeg) {
        eprintln!("rt-bench: gateway_baseline: {} over iceoryx2 on one host…", c.probe.name());
        base.push(local_case(exe, c).unwrap_or_else(|e| missing(c, &format!("not available: {e:#}"))));
    }
    let hosts = match TwoHosts::make("g1rtbn", 7) {
        Ok(h) => h,
        Err(e) => {
            let why = format!("not available: two network namespaces could not be made ({e:#}; needs root and iproute2)");
            return (CASES.iter().map(|c| missing(c, &why)).collect(), base);
        }
    };
    let mut rows = Vec::new();
    for c in &CASES {
        eprintln!("rt-bench: gateway: {} {} across two network namespaces…", c.probe.name(), if c.jpeg { "jpeg" } else { "raw" });
        rows.push(cross_case(&hosts, exe, out_dir, c).unwrap_or_else(|e| missing(c, &format!("not available: {e:#}"))));
    }
    drop(hosts);
    (rows, base)
}
