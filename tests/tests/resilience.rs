//! Live swap, crash recovery, supervisor death and leftovers — with the robot's state as the judge.

use rt_tests::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A pipeline running in the background with a known run id.
struct Bg {
    child: Child,
    run_id: String,
    log: std::thread::JoinHandle<String>,
    ready: std::sync::mpsc::Receiver<()>,
}

fn start_bg(name: &str, args: &[&str]) -> Bg {
    let run_id = format!("e2e-{}-{name}", std::process::id());
    let mut child = Command::new(root().join("scripts/start"))
        .args(args)
        .args(["--run-id", &run_id])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    let log = std::thread::spawn(move || {
        let mut all = String::new();
        for line in stderr.lines().map_while(Result::ok) {
            if line.contains("; GO") {
                let _ = tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let bg = Bg { child, run_id, log, ready: rx };
    bg.ready.recv_timeout(Duration::from_secs(60)).expect("pipeline did not start");
    bg
}

impl Bg {
    fn ctl(&self, args: &[&str]) -> (bool, Value) {
        let out = Command::new(root().join("scripts/ctl")).arg("--run").arg(&self.run_id).args(args).current_dir(root()).output().unwrap();
        let v = summary_of(&out.stdout).unwrap_or(Value::Null);
        (out.status.success(), v)
    }
    fn pid_of(&self, service: &str) -> (u32, u64) {
        let (_, st) = self.ctl(&["status"]);
        let s = st["services"].as_array().unwrap().iter().find(|s| s["name"] == service).cloned().unwrap();
        (s["pid"].as_u64().unwrap() as u32, s["epoch"].as_u64().unwrap())
    }
    fn finish(self) -> (Value, String) {
        let out = self.child.wait_with_output().unwrap();
        let log = self.log.join().unwrap();
        assert!(out.status.success(), "run failed:\n{log}");
        (summary_of(&out.stdout).expect("summary"), log)
    }
}

fn kill9(pid: u32) {
    assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
}

/// Waits until `service` runs under a newer epoch; returns the time from `t0`.
fn wait_restarted(bg: &Bg, service: &str, old_epoch: u64, t0: Instant) -> Duration {
    loop {
        let (_, st) = bg.ctl(&["status"]);
        if let Some(s) = st["services"].as_array().and_then(|a| a.iter().find(|s| s["name"] == service)) {
            if s["epoch"].as_u64().unwrap_or(0) > old_epoch && s["state"] == "running" {
                return t0.elapsed();
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "{service} not restarted after 10 s");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn five_tracker_swaps_while_walking() {
    let bg = start_bg("swap", &["walk-g1", "--realtime", "--duration", "24"]);
    std::thread::sleep(Duration::from_secs(3));
    let mut pids = vec![bg.pid_of("tracker").0];
    for _ in 0..5 {
        let (ok, r) = bg.ctl(&["swap", "tracker"]);
        assert!(ok && r["ok"] == true, "swap reply {r}");
        let new_pid = r["new_pid"].as_u64().unwrap() as u32;
        assert!(!pids.contains(&new_pid), "swap reused pid {new_pid}");
        assert_eq!(r["old_pid"].as_u64().unwrap() as u32, *pids.last().unwrap());
        pids.push(new_pid);
        std::thread::sleep(Duration::from_millis(2500));
    }
    let (s, _) = bg.finish();
    assert_eq!(s["fell"], false, "{s}");
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 5);
    let total_misses = s["pd_deadline_misses"].as_u64().unwrap() as f64;
    let run_s = s["wall_time_s"].as_f64().unwrap();
    let mut window_s = 0.0;
    let mut window_misses = 0.0;
    for w in swaps {
        eprintln!("swap window: {w}");
        let gap = w["max_target_gap_ms"].as_f64().expect("gap measured");
        assert!(gap <= 40.0, "target gap {gap} ms during a swap: {w}");
        window_s += w["took_ms"].as_f64().unwrap() * 1e-3 + 1.0;
        window_misses += w["pd_deadline_misses"].as_f64().unwrap();
    }
    let outside_rate = (total_misses - window_misses).max(0.0) / (run_s - window_s);
    eprintln!(
        "swaps: gaps {:?} ms, took {:?} ms, PD longest tick {:?} µs, latest wake-up {:?} µs; misses in windows {window_misses} over {window_s:.1} s, outside {:.3}/s",
        swaps.iter().map(|w| w["max_target_gap_ms"].as_f64().unwrap()).collect::<Vec<_>>(),
        swaps.iter().map(|w| w["took_ms"].as_f64().unwrap()).collect::<Vec<_>>(),
        swaps.iter().map(|w| w["pd_max_tick_us"].as_f64().unwrap()).collect::<Vec<_>>(),
        swaps.iter().map(|w| w["pd_max_wake_late_us"].as_f64().unwrap()).collect::<Vec<_>>(),
        outside_rate
    );
    // No misses beyond the run's own rate (one of slack for a rate measured over a few seconds).
    assert!(window_misses <= outside_rate * window_s + 1.0, "swap windows added misses: {window_misses}");
}

#[test]
fn tracker_killed_while_standing_hold_keeps_it_upright() {
    let bg = start_bg("kill-tracker", &["stand-g1", "--realtime", "--duration", "8"]);
    std::thread::sleep(Duration::from_secs(3));
    let (pid, epoch) = bg.pid_of("tracker");
    let t0 = Instant::now();
    kill9(pid);
    let took = wait_restarted(&bg, "tracker", epoch, t0);
    let (s, _) = bg.finish();
    eprintln!("tracker restarted after {} ms (ctl view); supervisor {:?}", took.as_millis(), s["restart_ms"]);
    assert!(took < Duration::from_secs(1), "restart took {took:?}");
    assert_eq!(s["fell"], false, "fell after the tracker kill: {s}");
    let stages: Vec<&str> = s["pd_instances"][0]["transitions"].as_array().unwrap().iter().map(|t| t["stage"].as_str().unwrap()).collect();
    assert!(stages.contains(&"hold") && !stages.contains(&"damp"), "default limits: hold only, {stages:?}");
}

#[test]
fn every_service_restarts_within_a_second_and_the_recording_stays_readable() {
    let mcap = tmp("kills.mcap");
    let bg = start_bg("kill-all", &["stand-g1", "--realtime", "--duration", "20", "--record", mcap.to_str().unwrap()]);
    std::thread::sleep(Duration::from_secs(2));
    let mut took = Vec::new();
    for service in ["recorder", "pd", "sim", "tracker"] {
        let (pid, epoch) = bg.pid_of(service);
        let t0 = Instant::now();
        kill9(pid);
        let d = wait_restarted(&bg, service, epoch, t0);
        took.push((service, d.as_millis()));
        assert!(d < Duration::from_secs(1), "{service} restart took {d:?}");
        std::thread::sleep(Duration::from_secs(2));
    }
    let (s, _) = bg.finish();
    eprintln!("restart times (kill → running, ms): {took:?}; supervisor (crash noticed → ready): {}", s["restart_ms"]);
    for svc in ["recorder", "pd", "sim", "tracker"] {
        assert_eq!(s["restarts_by_service"][svc], 1, "{s}");
    }
    // The sim continued from its checkpoint: the run reached its full duration.
    assert!((s["sim_time_s"].as_f64().unwrap() - 20.0).abs() < 1e-6, "{s}");
    // The killed recorder's file is readable; the restarted one wrote beside it and finished.
    let first = mcap_info(&mcap);
    assert!(first["topics"]["/sim/base_pose"]["messages"].as_u64().unwrap() > 100, "{first}");
    let second = mcap_info(&mcap.with_file_name("kills.e2.mcap"));
    assert_eq!(second["finished"], true, "{second}");
    assert!(second["topics"]["/sim/base_pose"]["messages"].as_u64().unwrap() > 1000);
}

#[test]
fn killed_supervisor_leaves_nothing_behind() {
    let mut bg = start_bg("kill-supervisor", &["stand-g1", "--realtime", "--duration", "30"]);
    std::thread::sleep(Duration::from_secs(2));
    let run_dir = root().join("runs").join(&bg.run_id);
    let sup: Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join("supervisor.json")).unwrap()).unwrap();
    let pids: Vec<u32> = bg.ctl(&["status"]).1["services"].as_array().unwrap().iter().map(|s| s["pid"].as_u64().unwrap() as u32).collect();
    kill9(sup["pid"].as_u64().unwrap() as u32);
    let _ = bg.child.wait();
    let t0 = Instant::now();
    loop {
        let alive: Vec<u32> = pids.iter().copied().filter(|p| std::path::Path::new(&format!("/proc/{p}")).exists()).collect();
        let files = run_files(&bg.run_id);
        if alive.is_empty() && files.is_empty() {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "after 5 s: alive {alive:?}, files {files:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!("services gone and namespace clean {} ms after the supervisor was killed", t0.elapsed().as_millis());
    // The PD went to damping on its way out.
    let pd: Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join("pd.1.json")).unwrap()).unwrap();
    assert_eq!(pd["exit_damping_sent"], true, "{pd}");
    // And the next run starts cleanly.
    let s = start(&["walk-rlgym", "--duration", "1"]);
    assert_eq!(s["ipc_leftover_files"], 0);
}

#[test]
fn a_normal_run_leaves_nothing_behind() {
    let run_id = format!("e2e-{}-clean", std::process::id());
    let s = start(&["walk-rlgym", "--duration", "2", "--run-id", &run_id]);
    assert_eq!(s["ipc_leftover_files"], 0);
    assert!(run_files(&run_id).is_empty(), "{:?}", run_files(&run_id));
}

#[test]
fn a_missing_library_is_named_with_what_to_do() {
    let out = Command::new(root().join("target/release/rt-supervisor"))
        .args(["walk-rlgym", "--duration", "1"])
        .env_remove("LD_LIBRARY_PATH")
        .env("G1RT_ROOT", root())
        .current_dir(root())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("libmujoco.so.3.17.0") && err.contains("scripts/setup"), "{err}");
}

#[test]
fn ctl_without_a_run_or_with_a_bad_request_fails_clearly() {
    let out = Command::new(root().join("scripts/ctl")).args(["--run", "no-such-run", "status"]).current_dir(root()).output().unwrap();
    assert!(!out.status.success());
    let v = summary_of(&out.stdout).unwrap();
    assert_eq!(v["ok"], false);
    assert!(v["error"].as_str().unwrap().contains("no-such-run"));
    let bg = start_bg("ctl-bad", &["stand-g1", "--realtime", "--duration", "8"]);
    let (ok, r) = bg.ctl(&["swap", "sim"]);
    assert!(!ok && r["error"].as_str().unwrap().contains("cannot be swapped"), "{r}");
    let (ok, r) = bg.ctl(&["swap", "tracker", "--set", "tracker.no_such_key=1"]);
    assert!(!ok && r["error"].as_str().unwrap().contains("no_such_key"), "{r}");
    // A new instance that cannot start (missing model) is refused with its reason; the old one keeps running.
    let (ok, r) = bg.ctl(&["swap", "tracker", "--set", "tracker.model=\"no-such-model.onnx\""]);
    assert!(!ok && r["error"].as_str().unwrap().contains("no-such-model.onnx"), "{r}");
    // Another binary path.
    let copy = tmp("rt-tracker-copy");
    std::fs::copy(root().join("target/release/rt-tracker"), &copy).unwrap();
    let (ok, r) = bg.ctl(&["swap", "tracker", "--set", &format!("supervisor.binaries.tracker=\"{}\"", copy.display())]);
    assert!(ok && r["ok"] == true, "{r}");
    let (ok, r) = bg.ctl(&["cmd", "0.2", "0", "0"]);
    assert!(ok && r["ok"] == true, "{r}");
    let (ok, _) = bg.ctl(&["damp"]);
    assert!(ok);
    let (ok, _) = bg.ctl(&["resume"]);
    assert!(ok);
    let (s, _) = bg.finish();
    let stages: Vec<&str> = s["pd_instances"][0]["transitions"].as_array().unwrap().iter().map(|t| t["stage"].as_str().unwrap()).collect();
    assert!(stages.windows(2).any(|w| w == ["damp", "ramp"]), "damp then resume: {stages:?}");
}

fn run_files(run_id: &str) -> Vec<String> {
    let mut out = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2", "/tmp/iceoryx2/nodes", "/tmp/iceoryx2/services"] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.contains(run_id) {
                    out.push(format!("{dir}/{n}"));
                }
            }
        }
    }
    out
}
