//! The task scene (`scene-g1`, config/scenes/task-g1): robot + scene composed into one model, seeded
//! initial poses (deterministic, within the documented ranges, re-applied at reset, carried through a
//! checkpoint), objects at rest on their tables, contact forces, name errors, rendered frames.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
use rt_pipeline::Pipeline;
use rt_sim::SimCore;
use shared_types::{Payload, RobotState};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

fn pipeline() -> Pipeline {
    std::env::set_current_dir(root()).unwrap();
    assert!(root().join("build/assets/holosoma_g1").exists(), "build/assets/holosoma_g1 missing: run scripts/setup");
    Pipeline::load(Path::new("config/pipelines/scene-g1.toml")).unwrap()
}

fn with_seed(p: &Pipeline, seed: u64) -> Pipeline {
    let mut p = p.clone();
    p.scene.as_mut().unwrap().seed = seed;
    p
}

fn body(core: &SimCore, name: &str) -> usize {
    core.data.model().name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, name).unwrap()
}

/// [x, y, z, yaw] of a tracked body now.
fn pose(core: &SimCore, name: &str) -> [f64; 4] {
    core.scene.as_ref().unwrap().poses(&core.data)[name]
}

/// The nominal (MJCF) poses: the scene without randomization.
fn nominal(p: &Pipeline) -> std::collections::BTreeMap<String, [f64; 4]> {
    let mut q = p.clone();
    q.scene.as_mut().unwrap().randomize.clear();
    SimCore::from_pipeline(&q).unwrap().scene.unwrap().initial
}

/// The robot keeps its start pose: PD on the initial joint positions (what the motor drivers do
/// with a constant command), no policy.
fn hold(core: &mut SimCore, q0: &[f64]) {
    let n = core.n_joints();
    let mut tau = vec![0.0; n];
    let (q, dq) = (core.data.qpos().to_vec(), core.data.qvel().to_vec());
    for i in 0..n {
        let (kp, kd) = if i < 12 { (300.0, 8.0) } else { (150.0, 4.0) };
        tau[i] = kp * (q0[i] - q[core.joints.qpos_adr[i]]) - kd * dq[core.joints.dof_adr[i]];
    }
    core.apply_torques(&tau);
    core.step();
}

#[test]
fn composed_model_keeps_the_robot_first_and_adds_the_scene() {
    let p = pipeline();
    let core = SimCore::from_pipeline(&p).unwrap();
    let robot = SimCore::from_pipeline(&Pipeline { scene: None, ..p.clone() }).unwrap();
    let (nq, nq_robot) = (core.data.qpos().len(), robot.data.qpos().len());
    // The robot's 7 + 29 positions first, then the bag's and the obstacle's free joints.
    assert_eq!((nq_robot, nq), (36, 50));
    assert_eq!(core.joints.qpos_adr, robot.joints.qpos_adr);
    assert_eq!(core.robot_info().joint_names, robot.robot_info().joint_names);
    assert_eq!(&core.data.qpos()[..36], &robot.data.qpos()[..36]);
    let m = core.data.model();
    let mass = |n: &str| m.body_mass()[body(&core, n)];
    assert!((mass("bag") - 1.0).abs() < 1e-12 && (mass("obstacle") - 0.3).abs() < 1e-12);
    // No contact between the robot and the scene at the start pose.
    let nrobot = robot.data.model().ffi().nbody as usize;
    for c in core.data.contact() {
        let (b1, b2) = (m.geom_bodyid()[c.geom[0] as usize] as usize, m.geom_bodyid()[c.geom[1] as usize] as usize);
        let robot_side = (1..nrobot).contains(&b1) || (1..nrobot).contains(&b2);
        let scene_side = b1 >= nrobot || b2 >= nrobot;
        assert!(!(robot_side && scene_side), "robot touches the scene at start: bodies {b1} and {b2}");
    }
}

#[test]
fn same_seed_same_poses_different_seeds_differ_all_within_the_ranges() {
    let p = pipeline();
    let nom = nominal(&p);
    let a = SimCore::from_pipeline(&with_seed(&p, 7)).unwrap().scene.unwrap().initial;
    let b = SimCore::from_pipeline(&with_seed(&p, 7)).unwrap().scene.unwrap().initial;
    assert_eq!(a, b, "same seed, same poses");
    let sc = p.scene.as_ref().unwrap();
    let mut seen = std::collections::BTreeSet::new();
    let mut extremes = std::collections::BTreeMap::<String, [f64; 6]>::new();
    for seed in 0..24u64 {
        let init = SimCore::from_pipeline(&with_seed(&p, seed)).unwrap().scene.unwrap().initial;
        for (name, r) in &sc.randomize {
            let (i, n) = (init[name], nom[name]);
            let (dx, dy, dyaw) = (i[0] - n[0], i[1] - n[1], (i[3] - n[3]).to_degrees());
            let e = 1e-9;
            assert!(dx >= r.x_m[0] - e && dx <= r.x_m[1] + e, "seed {seed} {name}: dx {dx} outside {:?}", r.x_m);
            assert!(dy >= r.y_m[0] - e && dy <= r.y_m[1] + e, "seed {seed} {name}: dy {dy} outside {:?}", r.y_m);
            assert!(dyaw >= r.yaw_deg[0] - 1e-6 && dyaw <= r.yaw_deg[1] + 1e-6, "seed {seed} {name}: yaw {dyaw}° outside {:?}", r.yaw_deg);
            assert!((i[2] - n[2]).abs() < 1e-9, "seed {seed} {name}: height changed");
            let x = extremes.entry(name.clone()).or_insert([f64::MAX, f64::MIN, f64::MAX, f64::MIN, f64::MAX, f64::MIN]);
            *x = [x[0].min(dx), x[1].max(dx), x[2].min(dy), x[3].max(dy), x[4].min(dyaw), x[5].max(dyaw)];
        }
        seen.insert(format!("{:?}", init["bag"]));
    }
    for (name, x) in &extremes {
        eprintln!(
            "{name}: dx [{:.4}, {:.4}] m, dy [{:.4}, {:.4}] m, yaw [{:.2}, {:.2}]° over 24 seeds",
            x[0], x[1], x[2], x[3], x[4], x[5]
        );
    }
    assert_eq!(seen.len(), 24, "24 seeds give 24 different bag poses");
    // Unrandomized bodies stay at their MJCF pose.
    assert_eq!(a["table_a"], nom["table_a"]);
}

#[test]
fn objects_rest_on_their_tables_and_the_bag_weighs_m_g() {
    let p = pipeline();
    let mut core = SimCore::from_pipeline(&with_seed(&p, 3)).unwrap();
    let q0: Vec<f64> = core.robot_info().q_init_rad[..core.n_joints()].to_vec();
    let start: Vec<[f64; 4]> = ["bag", "obstacle"].iter().map(|n| pose(&core, n)).collect();
    let steps = (5.0 / core.dt_s).round() as usize;
    let mut force_sum = 0.0;
    let mut force_n = 0;
    for k in 0..steps {
        hold(&mut core, &q0);
        if k >= steps - 200 {
            force_sum += core.scene.as_ref().unwrap().forces[2]; // bag–table_a
            force_n += 1;
        }
    }
    assert!(core.base_pos()[2] > 0.7, "the robot kept standing: pelvis z {}", core.base_pos()[2]);
    for (i, n) in ["bag", "obstacle"].iter().enumerate() {
        let e = pose(&core, n);
        let drift = ((e[0] - start[i][0]).powi(2) + (e[1] - start[i][1]).powi(2) + (e[2] - start[i][2]).powi(2)).sqrt();
        eprintln!("{n}: drift over 5 s {:.4} mm, yaw change {:.4}°", drift * 1e3, (e[3] - start[i][3]).to_degrees());
        assert!(drift < 2e-3, "{n} drifted {drift} m");
    }
    let m = core.data.model();
    let mg = m.body_mass()[body(&core, "bag")] * -m.opt().gravity[2];
    let f = force_sum / force_n as f64;
    eprintln!("bag–table_a normal force {f:.4} N (mean of the last 1 s), m·g = {mg:.4} N, ratio {:.4}", f / mg);
    assert!((f / mg - 1.0).abs() < 0.10, "bag–table_a {f} N vs m·g {mg} N");
    // The published message carries the same figures, the pairs order-insensitively.
    let mut st = RobotState::zeroed();
    core.fill_state(&mut st, 1000, 0);
    let msg = *core.scene.as_mut().unwrap().fill(&core.data, 1000, st.header.sim_time_ns);
    let o = msg.find("bag").unwrap();
    assert_eq!(msg.object_name(o), "bag");
    assert_eq!(msg.half_extents_m[o], [0.06, 0.11, 0.07]);
    assert_eq!(msg.half_extents_m[msg.find("table_a").unwrap()], [0.25, 0.55, 0.02]);
    assert_eq!(msg.half_extents_m[msg.find("pelvis").unwrap()], [0.0; 3], "no box geom");
    assert!(msg.lin_vel_in_world_m_s[o].iter().all(|v| v.abs() < 1e-3), "{:?}", msg.lin_vel_in_world_m_s[o]);
    let fb = msg.pair_force("table_a", "bag").unwrap();
    assert!((fb / mg - 1.0).abs() < 0.10, "{fb}");
    assert_eq!(msg.pair_force("bag", "floor"), Some(0.0));
    assert_eq!(msg.pair_force("bag", "left_wrist_yaw_link"), Some(0.0));
    let fo = msg.pair_force("obstacle", "table_a").unwrap();
    assert!((fo / (0.3 * 9.81) - 1.0).abs() < 0.10, "obstacle–table_a {fo} N");
    assert_eq!(msg.pair_force("bag", "obstacle"), None, "not a configured pair");
}

#[test]
fn reset_and_checkpoint_restore_the_seeded_scene() {
    let p = pipeline();
    let p = with_seed(&p, 11);
    let mut core = SimCore::from_pipeline(&p).unwrap();
    let init = core.scene.as_ref().unwrap().initial.clone();
    let q0: Vec<f64> = core.robot_info().q_init_rad[..core.n_joints()].to_vec();
    // Push the obstacle: after a reset it is back at the seed's pose.
    let adr = core.data.model().jnt_qposadr()[core.data.model().body_jntadr()[body(&core, "obstacle")] as usize] as usize;
    core.data.qpos_mut()[adr + 1] += 0.1;
    core.data.step1();
    for _ in 0..50 {
        hold(&mut core, &q0);
    }
    assert!((pose(&core, "obstacle")[1] - init["obstacle"][1]).abs() > 0.05);
    core.reset();
    assert_eq!(core.scene.as_ref().unwrap().poses(&core.data), init, "reset re-applies the seeded poses");
    // A checkpoint mid-run restored into a fresh sim (a restart): same objects, same static table B.
    for _ in 0..100 {
        hold(&mut core, &q0);
    }
    let mut buf = Vec::new();
    core.checkpoint(100, 100, &mut buf);
    let mut fresh = SimCore::from_pipeline(&p).unwrap();
    assert_eq!(fresh.restore(&buf), Some((100, 100)));
    assert_eq!(fresh.scene.as_ref().unwrap().poses(&fresh.data), core.scene.as_ref().unwrap().poses(&core.data));
    let b = body(&core, "table_b");
    assert_eq!(fresh.data.xpos()[b], core.data.xpos()[b]);
    assert_ne!(core.data.xpos()[b], SimCore::from_pipeline(&with_seed(&p, 12)).unwrap().data.xpos()[b], "table B moves with the seed");
    for _ in 0..20 {
        hold(&mut core, &q0);
        hold(&mut fresh, &q0);
    }
    // The solver's warm start is not part of a checkpoint: the continuation agrees to solver tolerance.
    let d = core.data.qpos().iter().zip(fresh.data.qpos()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!("qpos difference 20 steps after the restore: {d:.2e}");
    assert!(d < 1e-6, "{d}");
}

#[test]
fn unknown_body_names_are_an_error_naming_them() {
    let p = pipeline();
    let mut q = p.clone();
    let sc = q.scene.as_mut().unwrap();
    sc.tracked_bodies.push("bag_typo".into());
    sc.contact_pairs.push(["left_hand".into(), "bag".into()]);
    let e = SimCore::from_pipeline(&q).err().expect("unknown names refused").to_string();
    eprintln!("{e}");
    assert!(e.contains("scene.tracked_bodies: 'bag_typo'") && e.contains("scene.contact_pairs: 'left_hand'"), "{e}");
    let mut q = p.clone();
    q.scene.as_mut().unwrap().randomize.insert("left_wrist_yaw_link".into(), Default::default());
    let e = SimCore::from_pipeline(&q).err().expect("a hinged link is not placeable").to_string();
    assert!(e.contains("scene.randomize.left_wrist_yaw_link") && e.contains("neither a free body nor a static"), "{e}");
    // Value checks at load, with the dotted key.
    let text = std::fs::read_to_string("config/pipelines/scene-g1.toml").unwrap().replace("yaw_deg = [-8.0, 8.0]", "yaw_deg = [8.0, -8.0]");
    let e = rt_common::config::parse_toml::<Pipeline>(Path::new("x.toml"), &text)
        .unwrap()
        .validate(Path::new("x.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene.randomize.bag.yaw_deg"), "{e}");
    let text = std::fs::read_to_string("config/pipelines/scene-g1.toml").unwrap().replace("seed = 0 ", "seeds = 0 ");
    let e = rt_common::config::parse_toml::<Pipeline>(Path::new("x.toml"), &text).unwrap_err().to_string();
    assert!(e.contains("scene") && e.contains("seeds"), "{e}");
}

/// Mean RGB of a rectangle of an RGB8 image.
fn mean_rgb(img: &[u8], w: usize, x0: usize, y0: usize, x1: usize, y1: usize) -> [f64; 3] {
    let mut s = [0.0; 3];
    for y in y0..y1 {
        for x in x0..x1 {
            for c in 0..3 {
                s[c] += img[(y * w + x) * 3 + c] as f64;
            }
        }
    }
    let n = ((x1 - x0) * (y1 - y0)) as f64;
    [s[0] / n, s[1] / n, s[2] / n]
}

#[test]
fn camera_frames_show_table_a_and_the_bag() {
    let p = pipeline();
    // scripts/setup installs EGL and Mesa (libegl1 libegl-mesa0 libgl1-mesa-dri): without them this fails with the reason.
    let (with, _, _) = rt_sim::camera::snapshot(&p, None, 1).unwrap_or_else(|e| panic!("{e:#}"));
    let (without, _, _) = rt_sim::camera::snapshot(&Pipeline { scene: None, ..p.clone() }, None, 1).unwrap();
    let w = p.cameras.as_ref().unwrap().width_px as usize;
    // Left camera, 320×240: the upper middle (rows 40–120, columns 100–220) is the bag and table
    // A with the scene, the blue checker floor without.
    let a = mean_rgb(&with[0], w, 100, 40, 220, 120);
    let b = mean_rgb(&without[0], w, 100, 40, 220, 120);
    eprintln!("mean RGB of the region: with the scene {a:.1?}, without {b:.1?}");
    assert!(a[0] > b[0] + 60.0, "red (bag, wooden table) dominates with the scene: {a:?} vs {b:?}");
    assert!(a[0] > a[2] + 40.0 && b[2] > b[0], "with: red > blue; without: blue floor: {a:?} {b:?}");
}
