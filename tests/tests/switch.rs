//! Several policies in one run (`switch-g1`: holosoma locomotion, the fallback, and the dance tracker) in
//! MuJoCo lockstep: the whole sequence passive → soft_start → stand → walk → dance → walk policy → stand with
//! the largest per-tick target jump at each switch against the walking policy's own; the fallback taking over
//! from NaN outputs and from a killed tracker, with the time from the fault to its first target.
#![allow(clippy::unwrap_used, reason = "end-to-end test helpers: a failed unwrap fails the calling test with its location")]
use rt_tests::*;
use serde_json::Value;
use std::time::{Duration, Instant};

/// The transitions as (at_s, from, to, cause, [policy before, after]).
fn transitions(s: &Value) -> Vec<(f64, String, String, String, String)> {
    s["fsm"]["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let p = format!("{}→{}", t["policy"][0].as_str().unwrap(), t["policy"][1].as_str().unwrap());
            (
                t["at_s"].as_f64().unwrap(),
                t["from"].as_str().unwrap().into(),
                t["to"].as_str().unwrap().into(),
                t["cause"].as_str().unwrap().into(),
                p,
            )
        })
        .collect()
}

fn switches(s: &Value) -> Vec<Value> {
    s["fsm"]["switches"].as_array().unwrap().clone()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn switch_g1_walks_dances_walks_and_stands_with_switch_jumps_no_larger_than_walking() {
    assert_setup_done();
    let s = start(&["switch-g1"]);
    let t = transitions(&s);
    for x in &t {
        eprintln!("{x:?}");
    }
    let sw = switches(&s);
    eprintln!("switches: {}", serde_json::to_string_pretty(&sw).unwrap());
    eprintln!(
        "own max steps: {}; min z {}; base {} → {}",
        s["fsm"]["policy_max_step_rad"], s["min_base_z"], s["base_start"], s["base_end"]
    );
    let kinds: Vec<(&str, &str, &str, &str)> = t.iter().map(|x| (x.1.as_str(), x.2.as_str(), x.3.as_str(), x.4.as_str())).collect();
    assert_eq!(
        kinds,
        [
            ("passive", "soft_start", "request", "loco→loco"),
            ("soft_start", "stand", "ramped", "loco→loco"),
            ("stand", "policy", "request", "loco→loco"),
            ("policy", "policy", "request", "loco→dance"),
            ("policy", "policy", "switched", "dance→dance"),
            ("policy", "policy", "cooled", "dance→dance"),
            ("policy", "policy", "request", "dance→loco"),
            ("policy", "policy", "switched", "loco→loco"),
            ("policy", "policy", "cooled", "loco→loco"),
            ("policy", "stand", "request", "loco→loco"),
        ]
    );
    for (k, at) in [(3, 18.0), (6, 26.0), (9, 29.0)] {
        assert!((t[k].0 - at).abs() < 1e-6, "the script's times: {:?}", t[k]);
    }
    assert!(s["fsm"]["refusals"].as_array().unwrap().is_empty(), "{}", s["fsm"]["refusals"]);
    assert_eq!(s["fell"], false, "min pelvis z {}", s["min_base_z"]);
    assert!(f(&s["min_base_z"]) > 0.5, "min pelvis z {}", s["min_base_z"]);
    assert_eq!(s["fsm"]["state"], "stand");
    // Walked 10 s at 0.5 m/s before the dance.
    assert!(xy_dist(&s["base_start"], &s["base_end"]) > 2.5, "{} → {}", s["base_start"], s["base_end"]);
    let own = f(&s["fsm"]["policy_max_step_rad"]["loco"]);
    assert_eq!(sw.len(), 2);
    for w in &sw {
        assert!(w["first_target_at_s"].is_number(), "{w}");
        // The handover (prepare, blend-in, two policy periods): no larger than the walking policy's own steps.
        let jump = f(&w["max_step_rad"]);
        assert!(
            jump <= own,
            "switch {} → {}: largest per-tick jump {jump:.3} rad ({}) > the walking policy's own {own:.3} rad",
            w["from"],
            w["to"],
            w["max_step_joint"]
        );
        eprintln!(
            "switch {} → {}: handover max step {jump:.3} rad ({} at {} s); the new policy's own in the rest of the cooldown {:.3} rad; walking's own {own:.3} rad",
            w["from"],
            w["to"],
            w["max_step_joint"],
            w["max_step_at_s"],
            f(&w["cooldown_max_step_rad"])
        );
    }
    // The dance policy drove: its tracker ran its model.
    let dance = &s["policy_tracker_instances"]["dance"][0];
    assert!(dance["inferences"].as_u64().unwrap() > 300, "{dance}");
    assert!(dance["standby_ticks"].as_u64().unwrap() > 500 && dance["starts"] == 1, "{dance}");
}

/// switch-g1 standing with the locomotion policy, then the dance from 8 s (at 8.5 s after its prepare).
const TO_DANCE: [&str; 6] = [
    "--set",
    "command.schedule=[[0.0,0.0,0.0,0.0]]",
    "--set",
    "fsm.script=[[0.5,\"soft_start\"],[4.0,\"engage\"],[8.0,\"switch dance\"]]",
    "--duration",
    "16",
];

fn check_fallback(s: &Value, fault: &str) -> Value {
    let sw = switches(s);
    eprintln!("switches: {}", serde_json::to_string_pretty(&sw).unwrap());
    eprintln!("min z {}; policy at the end {}", s["min_base_z"], s["fsm"]["policy"]);
    assert_eq!(sw.len(), 2, "{sw:?}");
    let fb = &sw[1];
    assert_eq!(
        (fb["from"].as_str(), fb["to"].as_str(), fb["cause"].as_str(), fb["fault"].as_str()),
        (Some("dance"), Some("loco"), Some("fallback"), Some(fault))
    );
    assert!(fb["first_target_at_s"].is_number(), "{fb}");
    assert_eq!(s["fsm"]["policy"], "loco");
    assert_eq!(s["fsm"]["state"], "policy", "the fallback drives: no damping");
    assert_eq!(s["fell"], false, "min pelvis z {}", s["min_base_z"]);
    fb.clone()
}

#[test]
fn the_fallback_takes_over_when_the_active_policy_sends_nan() {
    assert_setup_done();
    let mut args = vec!["switch-g1", "--set", "policies.0.inject_nan_at_s=3.0"];
    args.extend_from_slice(&TO_DANCE);
    let s = start(&args);
    let fb = check_fallback(&s, "rejected");
    // The dance started at 8.5 s; NaN from 11.5 s; the fallback's first target at its next policy tick.
    assert!((f(&fb["fault_at_s"]) - 11.5).abs() < 0.03, "{fb}");
    let ms = f(&fb["to_first_target_ms"]);
    assert!(ms <= 40.0, "fault → the fallback's first target {ms} ms (policy period 20 ms)");
    assert!(s["pd_rejected_targets"].as_u64().unwrap() >= 1);
}

#[test]
fn the_fallback_takes_over_when_the_active_policys_tracker_is_killed() {
    assert_setup_done();
    // The restart waits 300 ms of wall time: with the default (at once) a fast machine brings the new
    // tracker-dance up within the 100 ms of sim time (~100 ms of wall time here: 20 ms of lockstep wait per
    // policy tick) the PD waits before its fallback, and the dance goes on (CI saw it) — a correct outcome, but
    // not the one this test is about. 60 s instead of 16: the restart falls well inside the run (here lockstep runs the 48 s after the kill in ~2 s).
    let mut args = vec!["switch-g1", "--set", "pd.lockstep_wait_ms=20", "--set", "supervisor.first_restart_delay_ms=300"];
    args.extend_from_slice(&TO_DANCE);
    let d = args.iter().position(|a| *a == "--duration").unwrap();
    args[d + 1] = "60";
    let bg = start_bg("kill-dance", &args);
    let t0 = Instant::now();
    // Past the dance's cooldown (8.5 + 2 s): kill its tracker.
    loop {
        let (_, st) = bg.ctl(&["state"]);
        if st["policy"] == "dance" && st["switch"] == "none" && st["at_s"].as_f64().unwrap_or(0.0) > 11.0 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "the dance never became the settled active policy: {st}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (pid, _) = bg.pid_of("tracker-dance");
    kill9(pid);
    let (s, _) = bg.finish();
    let fb = check_fallback(&s, "stale");
    let ms = f(&fb["to_first_target_ms"]);
    eprintln!(
        "tracker-dance killed; the last targets → the fallback's first target: {ms:.1} ms of sim time (switch.fallback_after_ms 100)"
    );
    assert!((100.0..=150.0).contains(&ms), "{ms} ms");
    assert_eq!(s["restarts_by_service"]["tracker-dance"], 1, "{}", s["restarts_by_service"]);
}
