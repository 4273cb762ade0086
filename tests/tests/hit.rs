//! The skill layer end to end: hit-g1 (cameras → HIT → tracker arms, locomotion policy balancing)
//! in lockstep and in realtime with inference slower than a 40 ms tick.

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

#[test]
fn slow_inference_never_starves_the_tracker_in_realtime() {
    // config/skills/test/slow.onnx: a contract-valid skill whose inference takes > 40 ms here.
    let s = start(&[
        "hit-g1", "--realtime", "--duration", "8",
        "--set", r#"hit.skills=[{name="slow",model="config/skills/test/slow.onnx"}]"#,
        "--set", "hit.active=slow",
    ]);
    assert_eq!(s["fell"], false, "{s}");
    let h = &s["hit"];
    let (p50_inf, gap_p99, gap_max) = (f(h, "inference_ms_p50"), f(h, "q_ref_gap_ms_p99"), f(h, "q_ref_gap_ms_max"));
    let cams = &s["sim"]["cameras"];
    eprintln!("inference p50 {p50_inf:.1} ms; q_ref gap p99 {gap_p99:.2} ms, max {gap_max:.2} ms; camera rate {} Hz, render p99 {} ms; PD misses {}", cams["rate_hz"], cams["render_ms_p99"], s["pd_deadline_misses"]);
    assert!(p50_inf > 40.0, "the test needs inference slower than one tick: {h}");
    assert!(gap_p99 <= 45.0 && gap_max <= 80.0, "q_ref gaps: {h}");
    assert!(h["chunks"].as_u64().unwrap() >= 3, "{h}");
}
