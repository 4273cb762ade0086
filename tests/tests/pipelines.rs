//! End-to-end: whole pipelines through `scripts/start` (separate processes over iceoryx2), judged by
//! numbers — distance walked, falls, trajectory match with the upstream deploy loop, bitwise
//! determinism, realtime factor, watchdog stage timing. Run by `scripts/test` (after `scripts/setup`).

use rt_tests::*;

#[test]
fn walk_rlgym_matches_unitree_deploy_loop() {
    let mcap = tmp("walk-rlgym.mcap");
    let s = start(&["walk-rlgym", "--lockstep", "--duration", "20", "--record", mcap.to_str().unwrap()]);
    assert_eq!(s["fell"], false, "{s}");
    assert!(s["min_base_z"].as_f64().unwrap() > 0.6, "min pelvis z {}", s["min_base_z"]);
    let d = xy_dist(&s["base_start"], &s["base_end"]);
    assert!(d >= 8.5, "walked {d:.3} m in 20 s");
    // The same files through unitree_rl_gym's own loop (scripts/reference, Python + onnxruntime).
    let ref_traj = tmp("rlgym_ref.json");
    let out = std::process::Command::new(root().join(".venv/bin/python"))
        .current_dir(root())
        .args(["scripts/reference/deploy_mujoco_rlgym.py", "--out", ref_traj.to_str().unwrap()])
        .output()
        .expect("python reference (run scripts/setup)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reference = reference_positions(&ref_traj);
    let ours = base_pose(&mcap);
    for (t, tol) in [(5.0, 1e-3), (20.0, 1e-2)] {
        let a = at(&ours, t);
        let b = at(&reference, t);
        let e = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        eprintln!("t = {t} s: ours {a:?}, upstream {b:?}, |Δ| = {e:.2e} m");
        assert!(e <= tol, "t = {t} s: |Δ| = {e} m > {tol} m");
    }
}

#[test]
fn two_lockstep_runs_record_bitwise_identical_base_poses() {
    let a = tmp("det-a.mcap");
    let b = tmp("det-b.mcap");
    for f in [&a, &b] {
        let s = start(&["walk-g1", "--lockstep", "--duration", "7", "--record", f.to_str().unwrap()]);
        assert_eq!(s["fell"], false);
    }
    let pa = base_pose_text(&a);
    let pb = base_pose_text(&b);
    assert!(pa.lines().count() >= 1400, "{} poses", pa.lines().count());
    assert!(pa == pb, "two lockstep runs differ");
}

#[test]
fn walk_g1_stands_then_walks_three_meters() {
    let mcap = tmp("walk-g1.mcap");
    let s = start(&["walk-g1", "--lockstep", "--record", mcap.to_str().unwrap()]);
    assert_eq!(s["fell"], false, "{s}");
    let poses = base_pose(&mcap);
    let p5 = at(&poses, 5.0);
    let p15 = at(&poses, 15.0);
    let d = ((p15[0] - p5[0]).powi(2) + (p15[1] - p5[1]).powi(2)).sqrt();
    eprintln!("walk-g1: {d:.3} m from t = 5 s to 15 s");
    assert!(d >= 3.0, "walked {d:.3} m from t = 5 to 15 s");
    let p0 = at(&poses, 0.0);
    let standing = ((p5[0] - p0[0]).powi(2) + (p5[1] - p0[1]).powi(2)).sqrt();
    assert!(standing < 0.3, "drifted {standing:.3} m while standing");
}

#[test]
fn stand_g1_stays_put_for_30_s() {
    let s = start(&["stand-g1", "--lockstep", "--duration", "30"]);
    assert_eq!(s["fell"], false, "{s}");
    let d = xy_dist(&s["base_start"], &s["base_end"]);
    eprintln!("stand-g1: drift {d:.3} m");
    assert!(d < 0.3, "drift {d:.3} m");
    assert!((s["sim_time_s"].as_f64().unwrap() - 30.0).abs() < 1e-6);
}

#[test]
fn dance_g1_tracks_the_clip() {
    let s = start(&["dance-g1", "--lockstep", "--duration", "10"]);
    assert_eq!(s["fell"], false, "{s}");
    let e = s["q_ref_err_mean_rad"].as_f64().expect("q_ref_err_mean_rad");
    eprintln!("dance-g1: mean |q - q_ref| = {e:.4} rad");
    assert!(e <= 0.1, "q_ref_err_mean_rad {e}");
}

/// Absolute deadlines keep wall-clock pace: never ahead of the wall clock (the mechanism, exact), and behind
/// it by at most 2 % plus what the hypervisor stole in the run (a stalled step loop skips ahead instead of
/// bursting, so a stolen CPU loses sim time it never makes up).
#[test]
fn walk_g1_realtime_keeps_wall_clock_pace() {
    let steal = Steal::start();
    let s = start(&["walk-g1", "--realtime", "--duration", "20"]);
    let steal = steal.stop();
    assert_eq!(s["fell"], false, "{s}");
    let sim = s["sim_time_s"].as_f64().unwrap();
    let wall = s["wall_time_s"].as_f64().unwrap();
    let ratio = sim / wall;
    eprintln!(
        "realtime: sim/wall {ratio:.4}, misses {}, period err p50 {} us p99 {} us, PD ticks {}; {steal}",
        s["pd_deadline_misses"], s["pd_period_err_p50_us"], s["pd_period_err_p99_us"], s["pd_ticks"]
    );
    assert!((sim - 20.0).abs() < 1e-6, "the run reached its duration: {sim} s");
    // From the first to the last of 4000 steps of 5 ms: at least 3999 periods of wall time.
    assert!(ratio <= 1.001, "sim ran ahead of the wall clock: sim/wall = {ratio}");
    let behind_bound_s = 0.02 * wall + steal.steal_s;
    assert!(wall - sim <= behind_bound_s, "sim/wall = {ratio}: {:.3} s behind, bound {behind_bound_s:.3} s ({steal})", wall - sim);
    assert!(s["pd_deadline_misses"].is_u64());
    assert!(s["pd_period_err_p50_us"].as_f64().is_some() && s["pd_period_err_p99_us"].as_f64().is_some());
    // 200 Hz for 20 s; a stolen CPU costs the PD the ticks it skips (200 per stolen second).
    let ticks_bound = 3900.0 - 200.0 * steal.steal_s;
    assert!(s["pd_ticks"].as_f64().unwrap() >= ticks_bound, "pd ticks {} < {ticks_bound:.0} ({steal})", s["pd_ticks"]);
    // The shared schedule: one epoch, the PD's tick just after the state it uses (the independent clocks leave
    // it anywhere in the 5 ms period: a median state age near 2.5 ms), every figure of it reported.
    let sched = &s["pd_instances"][0]["schedule"];
    assert_eq!(sched["mode"], "shared", "{sched}");
    assert!(sched["epoch_ns"].as_u64().is_some_and(|e| e > 0), "{sched}");
    assert!(sched["state_offset_us"].as_f64().is_some() && sched["tracker_offset_us"].as_f64().is_some(), "{sched}");
    let l = &s["pipeline_latency"];
    let age_p50 = l["state_age_at_pd_p50_ns"].as_u64().unwrap_or(u64::MAX);
    assert!(age_p50 < 1_000_000, "state age at the PD p50 {age_p50} ns: the PD does not tick just after the state ({l})");
    assert!(l["target_to_pd_p50_ns"].as_u64().is_some_and(|v| v < 1_000_000), "{l}");
    assert!(l["first_step_share"].as_f64().is_some_and(|f| f > 0.9), "{l}");
    assert!(s["steal_pct"].as_f64().is_some(), "realtime figures carry the steal of their interval: {s}");
}

/// Lockstep reports where its wall time went; the physics floor is a ratio of 1.
#[test]
fn lockstep_reports_physics_inference_and_handoffs() {
    let s = start(&["walk-g1", "--lockstep", "--duration", "3"]);
    let (w, ph, inf) = (s["wall_time_s"].as_f64().unwrap(), s["physics_s"].as_f64().unwrap(), s["inference_s"].as_f64().unwrap());
    let (h, r) = (s["handoff_s"].as_f64().unwrap(), s["lockstep_ratio"].as_f64().unwrap());
    eprintln!("lockstep walk-g1 3 s: wall {w:.3} s, physics {ph:.3} s, inference {inf:.3} s, hand-offs {h:.3} s, ratio {r:.3}");
    assert!(ph > 0.0 && inf > 0.0, "{s}");
    assert!((w - ph - inf - h).abs() < 1e-9 && (r - w / (ph + inf)).abs() < 1e-9, "{s}");
    assert!(r >= 1.0, "wall time below the work it contains: {r}");
    assert!(s["sim"]["lockstep_handoff"]["pd_response"]["samples"].as_u64().unwrap_or(0) > 400, "{}", s["sim"]["lockstep_handoff"]);
}

#[test]
fn unknown_set_key_is_an_error_naming_it() {
    let out = start_raw(&["walk-g1", "--set", "pd.watchdog.hold_mz=50", "--duration", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("hold_mz"), "{err}");
}
