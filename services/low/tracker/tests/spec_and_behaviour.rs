//! Spec parsing and contract errors, joint mapping, external joints, start behaviour, static reference mode.

mod common;
use common::*;
use rt_tracker::{Tracker, TrackerError, TrackerOptions};
use shared_types::{JointTargets, MotionGoal, Payload};

fn err_of(r: Result<impl Sized, TrackerError>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_key_names_file_and_key() {
    let text = spec_text("holosoma_g1_29dof_loco.toml").replace("[action]\nscale = 0.25", "[action]\nsacle = 0.25\nscale = 0.25");
    let e = parse_spec("config/policies/bad.toml", &text).unwrap_err().to_string();
    assert!(e.contains("config/policies/bad.toml") && e.contains("action") && e.contains("sacle"), "{e}");
}

#[test]
fn unknown_term_key_names_the_term_index() {
    let text =
        spec_text("unitree_rlgym_g1_walk.toml").replace("name = \"projected_gravity\"\n", "name = \"projected_gravity\"\nscael = 2.0\n");
    let e = parse_spec("p.toml", &text).unwrap_err().to_string();
    assert!(e.contains("p.toml") && e.contains("observation.term[1]") && e.contains("scael"), "{e}");
}

#[test]
fn unknown_source_is_refused_with_the_list() {
    let text = spec_text("unitree_rlgym_g1_walk.toml").replace("name = \"projected_gravity\"", "name = \"gravity_vec\"");
    let e = parse_spec("p.toml", &text).unwrap_err().to_string();
    assert!(e.contains("gravity_vec") && e.contains("projected_gravity"), "{e}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]
    #[test]
    fn any_unknown_key_is_named(key in "[a-z]{3,12}_x") {
        let text = spec_text("holosoma_g1_29dof_dance.toml").replace("[motion]\n", &format!("[motion]\n{key} = 1\n"));
        let e = parse_spec("d.toml", &text).unwrap_err().to_string();
        proptest::prop_assert!(e.contains("d.toml") && e.contains("motion") && e.contains(&key), "{}", e);
    }
}

#[test]
fn tensor_shape_mismatch_names_tensor_expected_and_found() {
    let text = spec_text("unitree_rlgym_g1_walk.toml").replace("shape = [1, 47]", "shape = [1, 48]");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("'obs'") && e.contains("[1, 48]") && e.contains("[1, 47]"), "{e}");
}

#[test]
fn output_shape_mismatch_is_refused() {
    let text = spec_text("holosoma_g1_29dof_dance.toml")
        .replace("name = \"ref_quat_xyzw\"\nshape = [1, 4]", "name = \"ref_quat_xyzw\"\nshape = [1, 3]");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("'ref_quat_xyzw'") && e.contains("[1, 3]") && e.contains("[1, 4]"), "{e}");
}

#[test]
fn missing_tensor_is_named_with_the_model_tensors() {
    let text = spec_text("holosoma_g1_29dof_loco.toml").replace("name = \"actor_obs\"", "name = \"observations\"");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("'observations'") && e.contains("actor_obs"), "{e}");
}

#[test]
fn model_input_missing_from_spec_is_refused() {
    let text = spec_text("unitree_rlgym_g1_walk.toml")
        .replace("[[input]]\nname = \"c_in\"\nshape = [1, 1, 64]\nrole = \"recurrent\"\nfrom_output = \"c_out\"\n", "");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("'c_in'") && e.contains("not in the spec"), "{e}");
}

#[test]
fn wrong_observation_size_is_a_clear_error() {
    let text = spec_text("unitree_rlgym_g1_walk.toml").replace("[[observation.term]]\nname = \"cos_phase\"\nsize = 1\n", "");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("observation size") && e.contains("47") && e.contains("46") && e.contains("sin_phase(1)"), "{e}");
}

#[test]
fn term_size_mismatch_is_named() {
    let text = spec_text("holosoma_g1_29dof_loco.toml").replace("name = \"sin_phase\"\nsize = 2", "name = \"sin_phase\"\nsize = 1");
    let e = err_of(policy_from("p.toml", &text));
    assert!(e.contains("sin_phase") && e.contains("size"), "{e}");
}

#[test]
fn joint_missing_from_robot_is_named() {
    let p = policy_from("p.toml", &spec_text("unitree_rlgym_g1_walk.toml")).unwrap();
    let robot: Vec<String> = golden("rlgym_walk.json").joint_names.into_iter().filter(|n| n != "left_knee_joint").collect();
    let e = err_of(Tracker::new(p, &robot, None, &TrackerOptions::default()));
    assert!(e.contains("'left_knee_joint'"), "{e}");
}

#[test]
fn metadata_gains_and_names_are_read() {
    let p = policy_from("p.toml", &spec_text("holosoma_g1_29dof_loco.toml")).unwrap();
    assert_eq!(p.joint_names.len(), 29);
    assert_eq!(p.joint_names[15], "left_shoulder_pitch_joint");
    assert!((p.kp[0] - 40.179238471).abs() < 1e-9 && (p.kd[3] - 6.308801854).abs() < 1e-9);
}

#[test]
fn dance_action_scale_is_quarter_effort_over_kp() {
    let p = policy_from("p.toml", &spec_text("holosoma_g1_29dof_dance.toml")).unwrap();
    let want = [0.547546465219, 0.350661466378, 0.547546465219, 0.350661466378, 0.438577313919, 0.438577313919];
    for (a, b) in p.action_scale.iter().zip(want) {
        assert!((a - b).abs() < 1e-8, "{a} vs {b}");
    }
    assert!((p.action_scale[20] - 0.074500870329).abs() < 1e-8);
}

/// External joints take the latest motion goal's q_ref; the observation keeps the policy's own action.
#[test]
fn external_joints_take_the_motion_goal() {
    let g = golden("holosoma_loco.json");
    let spec = spec_text("holosoma_g1_29dof_loco.toml");
    let mut plain = tracker(policy_from("p.toml", &spec).unwrap(), &g, &TrackerOptions::default());
    let opts =
        TrackerOptions { external_joints: vec!["left_shoulder_pitch_joint".into(), "right_elbow_joint".into()], ..Default::default() };
    let mut ext = tracker(policy_from("p.toml", &spec).unwrap(), &g, &opts);
    let (mut a, mut b) = (JointTargets::zeroed(), JointTargets::zeroed());
    let mut goal = MotionGoal::zeroed();
    goal.n_joints = 29;
    goal.q_ref_rad[15] = 1.234;
    goal.q_ref_mask[15] = 1;
    goal.q_ref_rad[25] = -0.5; // right elbow: mask 0 → the policy's target stays
    for (k, t) in g.ticks.iter().take(20).enumerate() {
        if k == 5 {
            ext.set_external_goal(&goal);
        }
        let s = state_of(t);
        plain.tick(&s, command_of(t), true).unwrap();
        ext.tick(&s, command_of(t), true).unwrap();
        assert_eq!(plain.last_obs(), ext.last_obs(), "the observation must not see the external targets");
        plain.fill_targets(&mut a);
        ext.fill_targets(&mut b);
        for j in 0..29 {
            if j == 15 && k >= 5 {
                assert_eq!(b.q_rad[j], 1.234);
            } else {
                assert_eq!(a.q_rad[j], b.q_rad[j], "joint {j} tick {k}");
            }
            assert_eq!(a.kp_nm_rad[j], b.kp_nm_rad[j]);
            assert_eq!(b.mask[j], 1);
        }
    }
    let bad = TrackerOptions { external_joints: vec!["left_hand_thumb_joint".into()], ..Default::default() };
    let e = err_of(Tracker::new(policy_from("p.toml", &spec).unwrap(), &g.joint_names, None, &bad));
    assert!(e.contains("left_hand_thumb_joint"), "{e}");
}

/// With run_at_start = false the first targets are the default pose and nothing advances: the next tick equals a
/// fresh tracker's first tick (LSTM state and phase untouched).
#[test]
fn default_pose_tick_does_not_advance_state() {
    for (spec, gf) in [("unitree_rlgym_g1_walk.toml", "rlgym_walk.json"), ("holosoma_g1_29dof_loco.toml", "holosoma_loco.json")] {
        let g = golden(gf);
        let mut a = tracker(policy_from("p.toml", &spec_text(spec)).unwrap(), &g, &TrackerOptions::default());
        let mut b = tracker(policy_from("p.toml", &spec_text(spec)).unwrap(), &g, &TrackerOptions::default());
        let s0 = state_of(&g.ticks[0]);
        let s1 = state_of(&g.ticks[1]);
        let info = a.tick(&s0, [0.5, 0.0, 0.0], false).unwrap();
        assert!(!info.ran);
        let mut jt = JointTargets::zeroed();
        a.fill_targets(&mut jt);
        for (i, &r) in a.joint_map().iter().enumerate() {
            assert_eq!(jt.q_rad[r], a.policy.default_q[i]);
        }
        a.tick(&s1, [0.5, 0.0, 0.0], true).unwrap();
        b.tick(&s1, [0.5, 0.0, 0.0], true).unwrap();
        assert_eq!(a.last_obs(), b.last_obs(), "{spec}");
        assert_eq!(a.last_target(), b.last_target(), "{spec}");
    }
}

/// reset() brings the LSTM, phase and previous action back to the start.
#[test]
fn reset_restarts_the_policy() {
    let g = golden("rlgym_walk.json");
    let mut a = tracker(policy_from("p.toml", &spec_text("unitree_rlgym_g1_walk.toml")).unwrap(), &g, &TrackerOptions::default());
    let first: Vec<f64> = {
        a.tick(&state_of(&g.ticks[1]), [0.5, 0.0, 0.0], true).unwrap();
        a.last_target().to_vec()
    };
    for t in g.ticks.iter().skip(2).take(10) {
        a.tick(&state_of(t), [0.5, 0.0, 0.0], true).unwrap();
    }
    a.reset();
    a.tick(&state_of(&g.ticks[1]), [0.5, 0.0, 0.0], true).unwrap();
    assert_eq!(a.last_target(), &first[..]);
}

/// Static default-pose reference: motion_command = default pose and zero velocity; the reference orientation is
/// the robot's initial one (identity 6-D orientation at start).
#[test]
fn dance_static_reference_holds_default_pose() {
    let g = golden("holosoma_dance.json");
    let p = policy_from("s.toml", &spec_text("holosoma_g1_29dof_dance_static.toml")).unwrap();
    let default = p.default_q.clone();
    let mut t = tracker(p, &g, &TrackerOptions::default());
    // alphabetical: actions 29, base_ang_vel 3, dof_pos 29, dof_vel 29, motion_command 58, motion_ref_ori_b 6
    for (k, tk) in g.ticks.iter().take(5).enumerate() {
        let info = t.tick(&state_of(tk), [0.0; 3], true).unwrap();
        let obs = t.last_obs();
        for i in 0..29 {
            assert_eq!(obs[90 + i], default[i] as f32);
            assert_eq!(obs[119 + i], 0.0);
        }
        if k == 0 {
            let o = &obs[148..154];
            let want = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0];
            for (a, b) in o.iter().zip(want) {
                assert!((*a as f64 - b).abs() < 1e-6, "{o:?}");
            }
        }
        assert!(info.q_ref_err.is_some());
        assert_eq!(t.q_ref().unwrap(), &default[..]);
    }
    let mut goal = MotionGoal::zeroed();
    t.fill_motion_goal(&mut goal);
    assert_eq!(goal.q_ref_mask[0], 1);
    assert_eq!(goal.q_ref_rad[3], default[3]);
}

/// The clip mode reports the clip's joint reference; loco has none.
#[test]
fn q_ref_exists_only_with_a_motion_reference() {
    let g = golden("holosoma_dance.json");
    let mut d = tracker(policy_from("d.toml", &spec_text("holosoma_g1_29dof_dance.toml")).unwrap(), &g, &TrackerOptions::default());
    let s = state_of(&g.ticks[0]);
    assert!(d.tick(&s, [0.0; 3], true).unwrap().q_ref_err.is_some());
    let gl = golden("holosoma_loco.json");
    let mut l = tracker(policy_from("l.toml", &spec_text("holosoma_g1_29dof_loco.toml")).unwrap(), &gl, &TrackerOptions::default());
    assert!(l.tick(&state_of(&gl.ticks[0]), [0.0; 3], true).unwrap().q_ref_err.is_none());
    assert!(l.q_ref().is_none());
}

fn bin() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_rt-tracker"));
    c.current_dir(root());
    c
}

#[test]
fn check_spec_validates_every_shipped_spec() {
    for f in
        ["unitree_rlgym_g1_walk.toml", "holosoma_g1_29dof_loco.toml", "holosoma_g1_29dof_dance.toml", "holosoma_g1_29dof_dance_static.toml"]
    {
        let robot = if f.starts_with("unitree") { "config/robots/g1_12dof.toml" } else { "config/robots/g1_29dof_holosoma.toml" };
        let out = bin().args(["--check-spec", &format!("config/policies/{f}"), "--robot", robot]).output().unwrap();
        assert!(out.status.success(), "{f}: {}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["ok"], true);
    }
}

#[test]
fn missing_onnxruntime_says_how_to_fix_it() {
    let out = bin().args(["--check-spec", "config/policies/holosoma_g1_29dof_loco.toml"]).env_remove("ORT_DYLIB_PATH").output().unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("ORT_DYLIB_PATH") && e.contains("scripts/setup"), "{e}");
    let out = bin()
        .args(["--check-spec", "config/policies/holosoma_g1_29dof_loco.toml"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("/nonexistent/libonnxruntime.so") && e.contains("scripts/setup"), "{e}");
}
