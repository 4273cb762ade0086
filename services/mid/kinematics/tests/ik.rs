//! Point Jacobians against finite differences, and the arm IK on reachable targets (FK of random arm
//! configurations) from the default pose. Run with `--nocapture` for the figures.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
mod common;
use common::{random_qpos, robot, Rng, G1_29DOF};
use rt_kinematics::ik::G1_ARM_JOINTS;
use rt_kinematics::{point_jacobian, ArmIk, ArmSide, IkConfig, IkTarget, KinError, Model, Poses};

const N_TARGETS: usize = 500;

fn model() -> Model {
    Model::from_mjcf(robot(G1_29DOF).0).unwrap()
}

fn arm_joints(model: &Model, side: ArmSide) -> Vec<usize> {
    G1_ARM_JOINTS.iter().map(|j| model.joint_index(&format!("{}_{j}_joint", side.prefix())).unwrap()).collect()
}

#[test]
fn jacobian_matches_finite_differences() {
    let model = model();
    let mut rng = Rng::new(11);
    let mut poses = Poses::new(&model);
    let body = model.body_index("left_wrist_yaw_link").unwrap();
    let offset = [0.08, 0.01, -0.02];
    // The left arm chain plus the waist, plus a right-arm joint (must give a zero column).
    let mut joints = arm_joints(&model, ArmSide::Left);
    joints.extend(["waist_yaw_joint", "waist_pitch_joint", "right_elbow_joint"].map(|n| model.joint_index(n).unwrap()));
    let mut jp = vec![[0.0; 3]; joints.len()];
    let mut jr = vec![[0.0; 3]; joints.len()];
    let mut max_err: f64 = 0.0;
    for _ in 0..100 {
        let q = random_qpos(&model, &mut rng);
        model.fk(&q, &mut poses).unwrap();
        let p = poses.point_in_world(body, &offset);
        let r0 = poses.rot_in_world[body];
        point_jacobian(&model, &poses, body, &p, &joints, &mut jp, Some(&mut jr)).unwrap();
        let h = 1e-6;
        let mut poses2 = Poses::new(&model);
        for (k, &j) in joints.iter().enumerate() {
            let mut q2 = q.clone();
            q2[model.joints()[j].qpos_adr] += h;
            model.fk(&q2, &mut poses2).unwrap();
            let p2 = poses2.point_in_world(body, &offset);
            let r1 = poses2.rot_in_world[body];
            // ω from dR Rᵀ (skew part).
            let mut w = [0.0; 3];
            let d = |a: usize, b: usize| (0..3).map(|c| (r1[a * 3 + c] - r0[a * 3 + c]) / h * r0[b * 3 + c]).sum::<f64>();
            w[0] = 0.5 * (d(2, 1) - d(1, 2));
            w[1] = 0.5 * (d(0, 2) - d(2, 0));
            w[2] = 0.5 * (d(1, 0) - d(0, 1));
            for c in 0..3 {
                max_err = max_err.max(((p2[c] - p[c]) / h - jp[k][c]).abs());
                max_err = max_err.max((w[c] - jr[k][c]).abs());
            }
        }
        assert_eq!(jp[joints.len() - 1], [0.0; 3], "the right elbow does not move the left hand");
    }
    println!("point Jacobian vs finite differences (h = 1e-6): max |Δ| {max_err:.2e}");
    assert!(max_err < 1e-5, "{max_err}");
}

struct Stats {
    converged: usize,
    ok: Vec<bool>,
    iterations: Vec<usize>,
    residual_m: Vec<f64>,
    rot_residual_rad: Vec<f64>,
}

/// IK on `N_TARGETS` targets from FK of random arm configurations, from the default arm pose, with a
/// random base pose and waist (the seed's) that the IK keeps.
fn run(side: ArmSide, frame: &str, with_orientation: bool, seed: u64, cfg: IkConfig) -> Stats {
    let model = model();
    let mut ik = ArmIk::g1(&model, side, frame, cfg).unwrap();
    let chain = arm_joints(&model, side);
    let mut rng = Rng::new(seed);
    let mut stats = Stats { converged: 0, ok: vec![], iterations: vec![], residual_m: vec![], rot_residual_rad: vec![] };
    let mut check = ik.clone();
    let mut solve_s = 0.0;
    for _ in 0..N_TARGETS {
        let random = random_qpos(&model, &mut rng);
        let mut seed_qpos = random.clone();
        for &j in &chain {
            let a = model.joints()[j].qpos_adr;
            seed_qpos[a] = model.qpos0()[a]; // the default (zero) arm pose
        }
        let (pos, quat) = ik.end_effector_in_frame(&model, &random).unwrap();
        let target = IkTarget { pos_in_frame_m: pos, quat_in_frame_wxyz: with_orientation.then_some(quat) };
        let t = std::time::Instant::now();
        let sol = ik.solve(&model, &seed_qpos, &target).unwrap();
        solve_s += t.elapsed().as_secs_f64();
        for (k, &j) in chain.iter().enumerate() {
            let [lo, hi] = model.joints()[j].range.unwrap();
            assert!(sol.q_rad[k] >= lo && sol.q_rad[k] <= hi, "joint {} at {} outside [{lo}, {hi}]", model.joints()[j].name, sol.q_rad[k]);
            assert!(sol.q_rad[k].is_finite());
        }
        // The reported residual is the FK of the returned q.
        let mut q = seed_qpos.clone();
        for (k, &j) in chain.iter().enumerate() {
            q[model.joints()[j].qpos_adr] = sol.q_rad[k];
        }
        let (p, _) = check.end_effector_in_frame(&model, &q).unwrap();
        let e = ((p[0] - pos[0]).powi(2) + (p[1] - pos[1]).powi(2) + (p[2] - pos[2]).powi(2)).sqrt();
        assert!((e - sol.pos_err_m).abs() < 1e-12);
        let ok = sol.converged && sol.pos_err_m < 1e-3;
        stats.converged += ok as usize;
        stats.ok.push(ok);
        stats.iterations.push(sol.iterations);
        stats.residual_m.push(sol.pos_err_m);
        stats.rot_residual_rad.push(sol.rot_err_rad);
    }
    let rate = stats.converged as f64 / N_TARGETS as f64;
    let conv_iters: Vec<usize> = stats.iterations.iter().zip(&stats.ok).filter(|(_, ok)| **ok).map(|(i, _)| *i).collect();
    let mean_iter = conv_iters.iter().sum::<usize>() as f64 / conv_iters.len().max(1) as f64;
    let mut res = stats.residual_m.clone();
    res.sort_by(f64::total_cmp);
    println!(
        "IK {} arm, target in {frame}{}: {}/{N_TARGETS} = {:.1} % converged (< 0.1 mm{}), mean {mean_iter:.1} / max {} iterations when converged ({} per attempt, {} restarts), residual median {:.2e} m, p95 {:.2e} m, max {:.2e} m; {:.1} µs per solve",
        side.prefix(),
        if with_orientation { " (position + orientation)" } else { " (position)" },
        stats.converged,
        100.0 * rate,
        if with_orientation { ", < 1e-3 rad" } else { "" },
        conv_iters.iter().max().unwrap_or(&0),
        cfg.max_iterations,
        cfg.restarts,
        res[res.len() / 2],
        res[res.len() * 95 / 100],
        res[res.len() - 1],
        solve_s * 1e6 / N_TARGETS as f64
    );
    stats
}

#[test]
fn ik_left_arm_position_pelvis_frame() {
    let s = run(ArmSide::Left, "pelvis", false, 1, IkConfig::default());
    assert!(s.converged as f64 >= 0.95 * N_TARGETS as f64, "{} of {N_TARGETS}", s.converged);
}

#[test]
fn ik_right_arm_position_torso_frame() {
    let s = run(ArmSide::Right, "torso_link", false, 2, IkConfig::default());
    assert!(s.converged as f64 >= 0.95 * N_TARGETS as f64, "{} of {N_TARGETS}", s.converged);
}

/// Position and orientation from the default pose alone hits joint-limit local minima about one time in
/// five; with restarts (deterministic, inside the ranges) it converges ≥ 95 % of the time.
#[test]
fn ik_arms_position_and_orientation() {
    let single = run(ArmSide::Left, "pelvis", true, 3, IkConfig::default());
    assert!(single.converged as f64 >= 0.7 * N_TARGETS as f64, "{} of {N_TARGETS}", single.converged);
    let cfg = IkConfig { restarts: 8, ..IkConfig::default() };
    for (side, frame, seed) in [(ArmSide::Left, "pelvis", 3), (ArmSide::Right, "torso_link", 4)] {
        let s = run(side, frame, true, seed, cfg);
        assert!(s.converged as f64 >= 0.95 * N_TARGETS as f64, "{} of {N_TARGETS}", s.converged);
    }
}

#[test]
fn ik_rejects_non_finite_targets_and_seeds() {
    let model = model();
    let mut ik = ArmIk::g1(&model, ArmSide::Left, "pelvis", IkConfig::default()).unwrap();
    let q0 = model.qpos0().to_vec();
    let e = ik.solve(&model, &q0, &IkTarget::position([0.2, f64::NAN, 0.1])).unwrap_err();
    assert!(matches!(e, KinError::NonFinite { .. }) && e.to_string().contains("IK target position"), "{e}");
    let e = ik.solve(&model, &q0, &IkTarget::position([f64::INFINITY, 0.0, 0.1])).unwrap_err();
    assert!(matches!(e, KinError::NonFinite { .. }), "{e}");
    let e = ik
        .solve(&model, &q0, &IkTarget { pos_in_frame_m: [0.2, 0.2, 0.1], quat_in_frame_wxyz: Some([f64::NAN, 0.0, 0.0, 0.0]) })
        .unwrap_err();
    assert!(e.to_string().contains("orientation"), "{e}");
    let mut bad = q0.clone();
    bad[3] = f64::NAN;
    let e = ik.solve(&model, &bad, &IkTarget::position([0.2, 0.2, 0.1])).unwrap_err();
    assert!(e.to_string().contains("seed"), "{e}");
    let e = ik.solve(&model, &q0[..10], &IkTarget::position([0.2, 0.2, 0.1])).unwrap_err();
    assert!(matches!(e, KinError::Length { .. }), "{e}");
    // Unreachable target: no error, no NaN, not converged, limits held.
    let sol = ik.solve(&model, &q0, &IkTarget::position([3.0, 0.0, 0.0])).unwrap();
    assert!(!sol.converged && sol.pos_err_m.is_finite() && sol.pos_err_m > 2.0);
    for (q, r) in sol.q_rad.iter().zip(ik.range_rad()) {
        assert!(q.is_finite() && *q >= r[0] && *q <= r[1]);
    }
}

#[test]
fn ik_chain_errors_name_the_problem() {
    let model = model();
    let cfg = IkConfig::default();
    let e = ArmIk::new(&model, &["left_shoulder_pitch_joint", "left_elbow_joint"], "right_wrist_yaw_link", [0.0; 3], "pelvis", cfg)
        .unwrap_err();
    assert!(e.to_string().contains("does not move the end-effector body 'right_wrist_yaw_link'"), "{e}");
    let e = ArmIk::new(&model, &["waist_yaw_joint", "left_elbow_joint"], "left_wrist_yaw_link", [0.0; 3], "torso_link", cfg).unwrap_err();
    assert!(e.to_string().contains("moves the target frame body 'torso_link'"), "{e}");
    let e = ArmIk::new(&model, &["floating_base_joint"], "left_wrist_yaw_link", [0.0; 3], "pelvis", cfg).unwrap_err();
    assert!(e.to_string().contains("free joint"), "{e}");
    let e = ArmIk::new(&model, &["left_elbow"], "left_wrist_yaw_link", [0.0; 3], "pelvis", cfg).unwrap_err();
    assert!(e.to_string().contains("unknown joint 'left_elbow'"), "{e}");
}
