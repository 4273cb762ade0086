//! kill -9 of the tracker in a realtime run: the PD enters hold, then damping, each within two PD
//! periods of its limit; the supervisor restarts the tracker; the PD ramps back; the run goes on;
//! the MCAP stays readable.

use rt_tests::*;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn tracker_kill_walks_the_pd_through_hold_damp_and_back() {
    let mcap = tmp("watchdog.mcap");
    let mut child = Command::new(root().join("scripts/start"))
        .args(["stand-g1", "--realtime", "--duration", "10", "--record", mcap.to_str().unwrap()])
        .args(["--set", "pd.watchdog.hold_ms=50", "--set", "pd.watchdog.damp_ms=200"])
        // A first restart delay longer than damp_ms, so the PD goes through both stages before the
        // restarted tracker takes over (an immediate restart takes ~120 ms here).
        .args(["--set", "supervisor.first_restart_delay_ms=300"])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Keep draining the supervisor's stderr in a thread (a closed pipe would kill its logging).
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let drain = std::thread::spawn(move || {
        let mut all = String::new();
        for line in stderr.lines().map_while(Result::ok) {
            all.push_str(&line);
            all.push('\n');
            let _ = tx.send(line);
        }
        all
    });
    let mut tracker_pid = None;
    let mut lines = Vec::new();
    for line in rx.iter() {
        if let Some(rest) = line.split("started tracker (pid ").nth(1) {
            tracker_pid = rest.split(|c: char| !c.is_ascii_digit()).next().and_then(|p| p.parse::<i32>().ok());
        }
        let go = line.contains("; GO");
        lines.push(line);
        if go {
            break;
        }
    }
    let pid = tracker_pid.expect("tracker pid in the supervisor's log");
    std::thread::sleep(std::time::Duration::from_secs(3));
    let steal = Steal::start();
    assert_eq!(unsafe_kill(pid), 0, "kill -9 {pid}");
    // The interval in which the PD enters hold (50 ms) and damping (200 ms) after the kill.
    std::thread::sleep(std::time::Duration::from_millis(400));
    let steal = steal.stop();
    let out = child.wait_with_output().unwrap();
    let log = drain.join().unwrap();
    assert!(out.status.success(), "{log}");
    let s = summary_of(&out.stdout).expect("summary");
    assert_eq!(s["restarts_by_service"]["tracker"], 1, "{s}");
    assert!((s["sim_time_s"].as_f64().unwrap() - 10.0).abs() < 1e-6, "the run went on to its end: {s}");
    let pd = &s["pd_instances"][0];
    let tr = pd["transitions"].as_array().unwrap();
    let stages: Vec<&str> = tr.iter().map(|t| t["stage"].as_str().unwrap()).collect();
    eprintln!("PD stages: {stages:?}");
    let period_ms = pd["period_ms"].as_f64().unwrap();
    let entry = |name: &str| tr.iter().find(|t| t["stage"] == name).unwrap_or_else(|| panic!("no {name} stage in {stages:?}"));
    let hold_age = entry("hold")["target_age_ns"].as_f64().unwrap() * 1e-6;
    let damp_age = entry("damp")["target_age_ns"].as_f64().unwrap() * 1e-6;
    eprintln!(
        "hold entered at target age {hold_age:.2} ms (limit 50), damp at {damp_age:.2} ms (limit 200), PD period {period_ms} ms; {steal}"
    );
    // Never before the limit (the mechanism, exact); after it within two PD periods, plus what the
    // hypervisor stole around the kill (a stolen CPU wakes the PD's next tick that much later).
    let late_ms = 2.0 * period_ms + steal.steal_s * 1e3;
    assert!(hold_age > 50.0 && hold_age <= 50.0 + late_ms, "hold at {hold_age} ms (bound 50 + {late_ms:.1} ms; {steal})");
    assert!(damp_age > 200.0 && damp_age <= 200.0 + late_ms, "damp at {damp_age} ms (bound 200 + {late_ms:.1} ms; {steal})");
    assert!(stages.iter().position(|s| *s == "hold") < stages.iter().position(|s| *s == "damp"), "hold before damp: {stages:?}");
    // Back to fresh targets after the restart: a ramp, then running.
    let after_damp: Vec<&str> = stages.iter().skip_while(|s| **s != "damp").copied().collect();
    assert!(after_damp.windows(2).any(|w| w == ["ramp", "running"]), "no ramp back: {stages:?}");
    // The recording is readable and shows the restart.
    let info = mcap_info(&mcap);
    assert!(info["topics"]["/sim/base_pose"]["messages"].as_u64().unwrap() > 1500, "{info}");
    let events =
        Command::new(root().join("target/release/rt-mcap")).args(["topic", mcap.to_str().unwrap(), "/supervisor/events"]).output().unwrap();
    let ev = String::from_utf8_lossy(&events.stdout);
    assert!(ev.contains("restart") && ev.contains("tracker"), "events: {ev}");
}

fn unsafe_kill(pid: i32) -> i32 {
    Command::new("kill").args(["-9", &pid.to_string()]).status().map(|s| if s.success() { 0 } else { 1 }).unwrap_or(1)
}
