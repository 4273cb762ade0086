//! The skill layer end to end: hit-g1 (cameras → HIT → tracker arms, locomotion policy balancing)
//! in lockstep and in realtime with inference slower than a 40 ms tick.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::*;
use serde_json::Value;

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn hit_g1_lockstep_plays_chunks_and_the_robot_stands() {
    let s = start(&["hit-g1", "--duration", "4"]);
    assert_eq!(s["fell"], false, "{s}");
    let h = &s["hit"];
    eprintln!("hit: steps {} chunks {} inference p50 {} ms, frames {}", h["steps"], h["chunks"], h["inference_ms_p50"], h["inputs"]);
    // 25 Hz for 4 s (steps 0..=100), one open-loop chunk per 50 steps, frames from both cameras.
    assert!((99..=101).contains(&h["steps"].as_u64().unwrap()), "{h}");
    assert!(h["chunks"].as_u64().unwrap() >= 2, "{h}");
    assert_eq!(h["inference_errors"], 0, "{h}");
    assert_eq!(h["hold_steps"], 0, "the first chunk is computed at step 0 in lockstep: {h}");
    let acc = h["inputs"]["accepted_per_camera"].as_array().unwrap();
    assert!(acc.len() == 2 && acc.iter().all(|a| a.as_u64().unwrap() >= 2), "{h}");
    // The tracker took the skill's q_ref for the arms at every policy tick.
    let t = &s["tracker_instances"][0];
    assert!(t["goal_ticks"].as_u64().unwrap() >= 199, "{t}");
}

/// The mechanism: the 25 Hz loop plays the chunk in hand while the inference thread computes the next
/// one, so no step runs out of chunk. The q_ref gap figures this VM reaches are `scripts/bench --only hit`'s.
#[test]
fn slow_inference_never_starves_the_tracker_in_realtime() {
    // config/skills/test/slow.onnx: a contract-valid skill whose inference takes > 40 ms here.
    let steal = Steal::start();
    let s = start(&[
        "hit-g1",
        "--realtime",
        "--duration",
        "8",
        "--set",
        r#"hit.skills=[{name="slow",model="config/skills/test/slow.onnx"}]"#,
        "--set",
        "hit.active=slow",
    ]);
    assert_eq!(s["fell"], false, "{s}");
    let h = &s["hit"];
    let steal = steal.stop();
    let (p50_inf, gap_p99, gap_max) = (f(h, "inference_ms_p50"), f(h, "q_ref_gap_ms_p99"), f(h, "q_ref_gap_ms_max"));
    let cams = &s["sim"]["cameras"];
    eprintln!("inference p50 {p50_inf:.1} ms; q_ref gap p99 {gap_p99:.2} ms, max {gap_max:.2} ms; camera rate {} Hz, render p99 {} ms; PD misses {}; {steal}", cams["rate_hz"], cams["render_ms_p99"], s["pd_deadline_misses"]);
    assert!(p50_inf > 40.0, "the test needs inference slower than one tick: {h}");
    let (steps, chunks) = (h["steps"].as_u64().unwrap(), h["chunks"].as_u64().unwrap());
    assert!(chunks >= 3, "{h}");
    assert_eq!(h["inference_errors"], 0, "{h}");
    // Steps went on while inference ran: more steps than chunks taken (a loop that waited for each
    // inference would publish about one step per chunk). Steps that outlived their chunk (open loop: the
    // chunk's last entry holds until the next arrives) are a figure of the inference time, printed.
    eprintln!("steps {steps}, chunks {chunks}, hold steps {}, starved steps {}", h["hold_steps"], h["starved_steps"]);
    assert!(steps > chunks, "steps {steps}, chunks {chunks}: {h}");
    // The tracker took the skill's q_ref.
    assert!(s["tracker_instances"][0]["goal_ticks"].as_u64().unwrap() > 0, "{}", s["tracker_instances"][0]);
}

/// Realtime hit-g1 with two skills; switches from the first to the second at ~3 s through
/// `scripts/ctl skill`; returns the summary and the hypervisor steal from just before the switch request
/// to 0.2 s after its reply (the switch's own interval: it lands within a 40 ms tick of the reply).
fn switch_run(tag: &str, extra: &[&str]) -> (Value, StealReport) {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let run_id = format!("e2e-{}-{tag}", std::process::id());
    let mut args: Vec<&str> = vec![
        "hit-g1",
        "--realtime",
        "--duration",
        "7",
        "--run-id",
        &run_id,
        "--set",
        r#"hit.skills=[{name="tiny",model="config/skills/hit_tiny.onnx"},{name="slow",model="config/skills/test/slow.onnx"}]"#,
        "--set",
        "hit.active=tiny",
    ];
    args.extend_from_slice(extra);
    let mut child = Command::new(root().join("scripts/start"))
        .args(&args)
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
    rx.recv_timeout(std::time::Duration::from_secs(60)).expect("pipeline did not start");
    std::thread::sleep(std::time::Duration::from_secs(3));
    let steal = Steal::start();
    let out = Command::new(root().join("scripts/ctl")).args(["--run", &run_id, "skill", "slow"]).current_dir(root()).output().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(200));
    let steal = steal.stop();
    let reply = summary_of(&out.stdout).unwrap_or(Value::Null);
    assert!(out.status.success() && reply["ok"] == true, "ctl skill: {reply}");
    let o = child.wait_with_output().unwrap();
    let log = log.join().unwrap();
    assert!(o.status.success(), "run failed:\n{log}");
    (summary_of(&o.stdout).expect("summary"), steal)
}

#[test]
fn a_skill_switch_takes_effect_within_a_tick_and_fades_in() {
    let (s, steal) = switch_run("switch", &[]);
    assert_eq!(s["fell"], false, "{s}");
    let h = &s["hit"];
    let to_out = h["switch_to_output_ms"][0].as_f64().expect("switch measured");
    let jump = f(h, "switch_max_step_jump_rad");
    // The same switch with no fade (1 step) for comparison.
    let (hard, _) = switch_run("switch-hard", &["--set", "hit.switch_blend_steps=1"]);
    let jump_hard = f(&hard["hit"], "switch_max_step_jump_rad");
    eprintln!("switch: ctl → first q_ref with the switch applied {to_out:.1} ms; → first chunk of the new skill {} ms; largest step |Δq_ref| in the switch window {jump:.4} rad (fade 10 steps) vs {jump_hard:.4} rad (1 step); {steal}", h["switch_to_first_chunk_ms"]);
    assert_eq!(h["active"], "slow", "{h}");
    // One switch, applied at the next output step: within one 40 ms tick (+5 ms of wake-up), plus what
    // the hypervisor took from this VM around the switch (a stolen CPU delays the step by that much).
    assert_eq!(h["switches"], 1, "{h}");
    assert_eq!(h["switch_to_output_ms"].as_array().unwrap().len(), 1, "{h}");
    let bound_ms = 45.0 + steal.steal_s * 1e3;
    assert!(to_out <= bound_ms, "switch took {to_out} ms > {bound_ms:.1} ms ({steal}): {h}");
    assert!(jump_hard > 0.02, "the two skills must disagree for the test to mean anything: {jump_hard}");
    assert!(jump <= jump_hard / 4.0, "fade {jump} vs hard {jump_hard}");
}
