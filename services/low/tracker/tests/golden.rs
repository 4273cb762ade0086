//! Golden tests: the Python reference loops (scripts/reference/) dumped ~100 policy ticks of state inputs, the
//! observation they built and the targets they sent; the tracker, fed the same inputs through its spec, must
//! reproduce them within 1e-5. Also shows that a swapped term or a wrong joint map is caught.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

mod common;
use common::*;
use rt_tracker::TrackerOptions;

const TOL: f64 = 1e-5;

fn check(spec_file: &str, golden_file: &str) {
    let g = golden(golden_file);
    let p = policy_from(spec_file, &spec_text(spec_file)).unwrap();
    let mut t = tracker(p, &g, &TrackerOptions::default());
    let d = run_golden(&mut t, &g);
    eprintln!("{spec_file}: {} ticks, max |Δobs| {:.3e}, max |Δtarget| {:.3e}", g.ticks.len(), d.obs, d.target);
    assert!(
        d.obs < TOL && d.target < TOL,
        "{spec_file}: max |Δobs| {} max |Δtarget| {} (first bad tick {:?})",
        d.obs,
        d.target,
        d.first_bad_tick
    );
}

#[test]
fn golden_rlgym_walk_matches_reference() {
    check("unitree_rlgym_g1_walk.toml", "rlgym_walk.json");
}

#[test]
fn golden_holosoma_loco_matches_reference() {
    check("holosoma_g1_29dof_loco.toml", "holosoma_loco.json");
}

#[test]
fn golden_holosoma_dance_matches_reference() {
    check("holosoma_g1_29dof_dance.toml", "holosoma_dance.json");
}

#[test]
fn golden_holosoma_dance_static_reference_matches_reference() {
    check("holosoma_g1_29dof_dance_static.toml", "holosoma_dance_static.json");
}

/// Swapping two terms of equal size in an explicit order (dof_pos ↔ dof_vel) changes the observation: detected.
#[test]
fn swapped_term_order_fails_golden() {
    let text = spec_text("unitree_rlgym_g1_walk.toml");
    let a = "[[observation.term]]\nname = \"dof_pos\"             # q − default\nsize = 12\n";
    let b = "[[observation.term]]\nname = \"dof_vel\"\nscale = 0.05\nsize = 12\n";
    assert!(text.contains(a) && text.contains(b));
    let swapped = text.replace(a, "@@A@@").replace(b, a).replace("@@A@@", b);
    let g = golden("rlgym_walk.json");
    let mut t = tracker(policy_from("swapped.toml", &swapped).unwrap(), &g, &TrackerOptions::default());
    let d = run_golden(&mut t, &g);
    assert!(d.obs > 1e-3, "swap not detected: max |Δobs| {}", d.obs);
    assert_eq!(d.first_bad_tick, Some(1), "the first policy tick already differs");
}

/// holosoma's order is alphabetical: the same terms in their listing order (explicit) are wrong.
#[test]
fn holosoma_listing_order_instead_of_alphabetical_fails_golden() {
    let text = spec_text("holosoma_g1_29dof_loco.toml").replace("order = \"alphabetical\"", "order = \"explicit\"");
    let g = golden("holosoma_loco.json");
    let mut t = tracker(policy_from("explicit.toml", &text).unwrap(), &g, &TrackerOptions::default());
    let d = run_golden(&mut t, &g);
    assert!(d.obs > 1e-3 && d.first_bad_tick == Some(0), "not detected: {} {:?}", d.obs, d.first_bad_tick);
}

/// A wrong scale (dof_vel 0.05 → 0.5) is caught too.
#[test]
fn wrong_scale_fails_golden() {
    let text = spec_text("holosoma_g1_29dof_loco.toml").replace("name = \"dof_vel\"\nscale = 0.05", "name = \"dof_vel\"\nscale = 0.5");
    let g = golden("holosoma_loco.json");
    let mut t = tracker(policy_from("scale.toml", &text).unwrap(), &g, &TrackerOptions::default());
    assert!(run_golden(&mut t, &g).obs > 1e-4);
}

/// Shuffled policy joint names (left/right legs swapped) map the policy to the wrong motors: targets differ.
#[test]
fn shuffled_joint_names_fail_golden() {
    let text = spec_text("unitree_rlgym_g1_walk.toml");
    let left = "\"left_hip_pitch_joint\", \"left_hip_roll_joint\", \"left_hip_yaw_joint\", \"left_knee_joint\", \"left_ankle_pitch_joint\", \"left_ankle_roll_joint\"";
    let right = "\"right_hip_pitch_joint\", \"right_hip_roll_joint\", \"right_hip_yaw_joint\", \"right_knee_joint\", \"right_ankle_pitch_joint\", \"right_ankle_roll_joint\"";
    assert!(text.contains(left) && text.contains(right));
    let shuffled = text.replace(left, "@@L@@").replace(right, left).replace("@@L@@", right);
    let g = golden("rlgym_walk.json");
    let mut t = tracker(policy_from("shuffled.toml", &shuffled).unwrap(), &g, &TrackerOptions::default());
    assert_eq!(t.joint_map()[0], 6);
    let d = run_golden(&mut t, &g);
    assert!(d.obs > 1e-3 || d.target > 1e-3, "joint shuffle not detected");
}

/// The robot's joint order may differ from the policy's: mapping by name gives the same targets per joint.
#[test]
#[allow(clippy::needless_range_loop, reason = "the reversed index `11 - j` is what the test permutes; iterators would hide it")]
fn permuted_robot_order_is_mapped_by_name() {
    let g = golden("rlgym_walk.json");
    let p = policy_from("a.toml", &spec_text("unitree_rlgym_g1_walk.toml")).unwrap();
    let mut rev: Vec<String> = g.joint_names.clone();
    rev.reverse();
    let mut t = rt_tracker::Tracker::new(p, &rev, None, &TrackerOptions::default()).unwrap();
    assert_eq!(t.joint_map(), &[11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0]);
    let mut jt = shared_types::JointTargets::zeroed();
    use shared_types::Payload;
    for tk in g.ticks.iter().take(30) {
        let mut s = state_of(tk);
        let q = s.q_rad;
        let dq = s.dq_rad_s;
        for j in 0..12 {
            s.q_rad[j] = q[11 - j];
            s.dq_rad_s[j] = dq[11 - j];
        }
        t.tick(&s, command_of(tk), s.header.seq != 0).unwrap();
        t.fill_targets(&mut jt);
        let want = f64s(&tk["target"]);
        for j in 0..12 {
            assert!((jt.q_rad[11 - j] - want[j]).abs() < TOL);
        }
    }
}

/// The loco golden covers standing → walking (command at t = 1 s): swapped start phases [π, 0] are caught once
/// the robot walks.
#[test]
fn wrong_gait_phase_fails_golden() {
    let text =
        spec_text("holosoma_g1_29dof_loco.toml").replace("start_rad = [0.0, 3.141592653589793]", "start_rad = [3.141592653589793, 0.0]");
    let g = golden("holosoma_loco.json");
    let mut t = tracker(policy_from("phase.toml", &text).unwrap(), &g, &TrackerOptions::default());
    let d = run_golden(&mut t, &g);
    assert!(d.obs > 1e-3, "phase error not detected");
    assert_eq!(d.first_bad_tick, Some(50), "standing ticks agree; the first walking tick differs");
}

/// Inference latency of each shipped policy (single-threaded ONNX Runtime), printed for the record.
#[test]
fn inference_latency_per_policy() {
    for (spec, gf) in [
        ("unitree_rlgym_g1_walk.toml", "rlgym_walk.json"),
        ("holosoma_g1_29dof_loco.toml", "holosoma_loco.json"),
        ("holosoma_g1_29dof_dance.toml", "holosoma_dance.json"),
    ] {
        let g = golden(gf);
        let mut t = tracker(policy_from(spec, &spec_text(spec)).unwrap(), &g, &TrackerOptions::default());
        let mut h = rt_tracker::stats::LatencyHist::new();
        for _ in 0..5 {
            t.reset();
            for tk in &g.ticks {
                let i = t.tick(&state_of(tk), command_of(tk), true).unwrap();
                h.record_ns(i.inference_ns);
            }
        }
        let (p50, p99) = (h.quantile_us(0.5).unwrap(), h.quantile_us(0.99).unwrap());
        eprintln!("{spec}: inference p50 {p50} µs, p99 {p99} µs, max {} µs over {} runs", h.max_us(), h.len());
        assert!(p50 < 5_000, "{spec}: p50 {p50} µs");
    }
}
