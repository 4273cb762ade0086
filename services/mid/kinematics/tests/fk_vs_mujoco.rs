//! FK against MuJoCo's own `mj_kinematics`: the same model structure (bodies, parents, joints, qpos
//! layout, ranges, qpos0) and, for random configurations, every body's xpos/xquat/xmat, every joint's
//! xanchor/xaxis and every site's site_xpos/site_xmat. Run with `--nocapture` for the figures.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
mod common;
use common::{random_qpos, robot, Rng, G1_12DOF, G1_29DOF};
use mujoco_rs::prelude::*;
use rt_kinematics::{JointMap, KeypointSet, Model, Poses};
use std::path::Path;
use std::time::Instant;

const N_CONFIGS: usize = 500;
const TOLERANCE: f64 = 1e-6;

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Sign-insensitive quaternion distance (q and −q are one rotation).
fn quat_dist(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let neg = [-b[0], -b[1], -b[2], -b[3]];
    dist(a, b).min(dist(a, &neg))
}

#[derive(Default, Debug)]
struct MaxErr {
    xpos_m: f64,
    xquat: f64,
    xmat: f64,
    xanchor_m: f64,
    xaxis: f64,
    site_xpos_m: f64,
    site_xmat: f64,
}

impl MaxErr {
    fn max(&self) -> f64 {
        [self.xpos_m, self.xquat, self.xmat, self.xanchor_m, self.xaxis, self.site_xpos_m, self.site_xmat].into_iter().fold(0.0, f64::max)
    }
}

/// Structure and FK of `mjcf` against MuJoCo over `n` seeded random configurations; returns the max errors.
fn compare(label: &str, mjcf: &Path, n: usize, seed: u64) -> MaxErr {
    let ours = Model::from_mjcf(mjcf).unwrap_or_else(|e| panic!("{label}: {e}"));
    let mj = MjModel::from_xml(mjcf).unwrap_or_else(|e| panic!("{label}: MuJoCo: {e:?}"));
    let f = mj.ffi();
    let (nbody, njnt, nsite, nq) = (f.nbody as usize, f.njnt as usize, f.nsite as usize, f.nq as usize);

    // Structure.
    assert_eq!(ours.bodies().len(), nbody, "{label}: body count");
    assert_eq!(ours.joints().len(), njnt, "{label}: joint count");
    assert_eq!(ours.sites().len(), nsite, "{label}: site count");
    assert_eq!(ours.nq(), nq, "{label}: nq");
    assert_eq!(ours.nv(), f.nv as usize, "{label}: nv");
    for (i, b) in ours.bodies().iter().enumerate().skip(1) {
        assert_eq!(mj.id_to_name(MjtObjBase::mjOBJ_BODY, i).unwrap_or(""), b.name, "{label}: body {i} name");
        assert_eq!(mj.body_parentid()[i] as usize, b.parent.unwrap(), "{label}: body {i} ({}) parent", b.name);
    }
    for (j, jt) in ours.joints().iter().enumerate() {
        assert_eq!(mj.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or(""), jt.name, "{label}: joint {j} name");
        assert_eq!(mj.jnt_qposadr()[j] as usize, jt.qpos_adr, "{label}: joint {} qpos address", jt.name);
        assert_eq!(mj.jnt_dofadr()[j] as usize, jt.dof_adr, "{label}: joint {} dof address", jt.name);
        assert_eq!(mj.jnt_bodyid()[j] as usize, jt.body, "{label}: joint {} body", jt.name);
        match jt.range {
            Some(r) => {
                assert!(mj.jnt_limited()[j], "{label}: joint {} limited", jt.name);
                assert!(dist(&r, &mj.jnt_range()[j]) < 1e-12, "{label}: joint {} range {r:?} vs {:?}", jt.name, mj.jnt_range()[j]);
            }
            None => assert!(!mj.jnt_limited()[j], "{label}: joint {} unlimited", jt.name),
        }
    }
    for (s, st) in ours.sites().iter().enumerate() {
        assert_eq!(mj.id_to_name(MjtObjBase::mjOBJ_SITE, s).unwrap_or(""), st.name, "{label}: site {s} name");
        assert_eq!(mj.site_bodyid()[s] as usize, st.body, "{label}: site {} body", st.name);
    }
    assert!(dist(ours.qpos0(), mj.qpos0()) < 1e-12, "{label}: qpos0 {:?} vs {:?}", ours.qpos0(), mj.qpos0());

    // Poses.
    let mut data = MjData::new(&mj);
    let mut poses = Poses::new(&ours);
    let mut rng = Rng::new(seed);
    let mut err = MaxErr::default();
    let mut configs = Vec::with_capacity(n + 1);
    configs.push(ours.qpos0().to_vec());
    for _ in 0..n {
        configs.push(random_qpos(&ours, &mut rng));
    }
    for q in &configs {
        data.qpos_mut().copy_from_slice(q);
        data.kinematics();
        ours.fk(q, &mut poses).unwrap();
        for i in 0..nbody {
            err.xpos_m = err.xpos_m.max(dist(&poses.pos_in_world_m[i], &data.xpos()[i]));
            err.xquat = err.xquat.max(quat_dist(&poses.quat_in_world_wxyz[i], &data.xquat()[i]));
            err.xmat = err.xmat.max(dist(&poses.rot_in_world[i], &data.xmat()[i]));
        }
        for j in 0..njnt {
            err.xanchor_m = err.xanchor_m.max(dist(&poses.joint_anchor_in_world_m[j], &data.xanchor()[j]));
            err.xaxis = err.xaxis.max(dist(&poses.joint_axis_in_world[j], &data.xaxis()[j]));
        }
        for s in 0..nsite {
            err.site_xpos_m = err.site_xpos_m.max(dist(&poses.site_pos_in_world_m[s], &data.site_xpos()[s]));
            err.site_xmat = err.site_xmat.max(dist(&poses.site_rot_in_world[s], &data.site_xmat()[s]));
        }
    }

    // Timing: ours vs mj_kinematics on the same configurations.
    let reps = 20;
    let t = Instant::now();
    for _ in 0..reps {
        for q in &configs {
            ours.fk(std::hint::black_box(q), &mut poses).unwrap();
            std::hint::black_box(&poses);
        }
    }
    let ours_us = t.elapsed().as_secs_f64() * 1e6 / (reps * configs.len()) as f64;
    let t = Instant::now();
    for _ in 0..reps {
        for q in &configs {
            data.qpos_mut().copy_from_slice(q);
            data.kinematics();
            std::hint::black_box(data.xpos());
        }
    }
    let mj_us = t.elapsed().as_secs_f64() * 1e6 / (reps * configs.len()) as f64;
    println!(
        "{label}: {nbody} bodies, {njnt} joints, {nsite} sites, nq {nq}; {} configurations; max |Δ| xpos {:.2e} m, xquat {:.2e}, xmat {:.2e}, xanchor {:.2e} m, xaxis {:.2e}, site_xpos {:.2e} m, site_xmat {:.2e}; FK {ours_us:.3} µs/call (mj_kinematics {mj_us:.3} µs/call)",
        configs.len(),
        err.xpos_m,
        err.xquat,
        err.xmat,
        err.xanchor_m,
        err.xaxis,
        err.site_xpos_m,
        err.site_xmat
    );
    assert!(err.max() <= TOLERANCE, "{label}: FK differs from MuJoCo by {err:?}");
    err
}

#[test]
fn g1_29dof_holosoma_matches_mujoco() {
    let (mjcf, joints) = robot(G1_29DOF);
    compare("g1_29dof_holosoma", &mjcf, N_CONFIGS, 29);
    // The robot config's joint order maps onto the MJCF.
    let model = Model::from_mjcf(&mjcf).unwrap();
    let map = JointMap::new(&model, &joints).unwrap();
    assert_eq!(map.len(), 29);
}

#[test]
fn g1_12dof_matches_mujoco() {
    let (mjcf, joints) = robot(G1_12DOF);
    compare("g1_12dof", &mjcf, N_CONFIGS, 12);
    let model = Model::from_mjcf(&mjcf).unwrap();
    assert_eq!(JointMap::new(&model, &joints).unwrap().len(), 12);
}

/// Unitree motor order ↔ MJCF order: writing robot-order q through the map gives the same FK as MuJoCo
/// with the same values placed by joint name.
#[test]
fn joint_map_places_values_by_name() {
    let (mjcf, joints) = robot(G1_29DOF);
    let model = Model::from_mjcf(&mjcf).unwrap();
    let mj = MjModel::from_xml(&mjcf).unwrap();
    let map = JointMap::new(&model, &joints).unwrap();
    let mut rng = Rng::new(7);
    let q_robot: Vec<f64> = joints.iter().map(|_| rng.uniform(-0.3, 0.3)).collect();
    let mut qpos = model.qpos0().to_vec();
    map.write_qpos(&q_robot, &mut qpos).unwrap();
    let mut back = vec![0.0; joints.len()];
    map.read_qpos(&qpos, &mut back).unwrap();
    assert_eq!(back, q_robot);
    let mut data = MjData::new(&mj);
    let mut mj_qpos = mj.qpos0().to_vec();
    for (name, v) in joints.iter().zip(&q_robot) {
        let j = mj.name_to_id(MjtObjBase::mjOBJ_JOINT, name).unwrap();
        mj_qpos[mj.jnt_qposadr()[j] as usize] = *v;
    }
    data.qpos_mut().copy_from_slice(&mj_qpos);
    data.kinematics();
    let mut poses = Poses::new(&model);
    model.fk(&qpos, &mut poses).unwrap();
    for i in 0..model.bodies().len() {
        assert!(dist(&poses.pos_in_world_m[i], &data.xpos()[i]) < 1e-12);
    }
}

/// Keypoints: world positions are MuJoCo's body / site positions; pelvis-frame ones are invariant to the base pose.
#[test]
fn keypoints_world_and_pelvis_frame() {
    let (mjcf, _) = robot(G1_29DOF);
    let model = Model::from_mjcf(&mjcf).unwrap();
    let mj = MjModel::from_xml(&mjcf).unwrap();
    let kp = KeypointSet::g1_default(&model).unwrap();
    assert_eq!(kp.len(), rt_kinematics::G1_DEFAULT_KEYPOINTS.len());
    assert_eq!(kp.frame_body, model.body_index("pelvis").unwrap());
    let mut rng = Rng::new(3);
    let mut poses = Poses::new(&model);
    let mut data = MjData::new(&mj);
    let mut world = vec![[0.0; 3]; kp.len()];
    let mut local_a = vec![[0.0; 3]; kp.len()];
    let mut local_b = vec![[0.0; 3]; kp.len()];
    for _ in 0..50 {
        let mut q = random_qpos(&model, &mut rng);
        model.fk(&q, &mut poses).unwrap();
        kp.world(&poses, &mut world).unwrap();
        kp.in_frame(&poses, &mut local_a).unwrap();
        data.qpos_mut().copy_from_slice(&q);
        data.kinematics();
        for (k, name) in rt_kinematics::G1_DEFAULT_KEYPOINTS.iter().enumerate() {
            let want = match mj.name_to_id(MjtObjBase::mjOBJ_BODY, name) {
                Some(b) => data.xpos()[b],
                None => data.site_xpos()[mj.name_to_id(MjtObjBase::mjOBJ_SITE, name).unwrap()],
            };
            assert!(dist(&world[k], &want) < 1e-9, "{name}");
        }
        // Another base pose, same joints: the pelvis-frame keypoints do not change.
        let other = random_qpos(&model, &mut rng);
        q[..7].copy_from_slice(&other[..7]);
        model.fk(&q, &mut poses).unwrap();
        kp.in_frame(&poses, &mut local_b).unwrap();
        for k in 0..kp.len() {
            assert!(dist(&local_a[k], &local_b[k]) < 1e-9);
        }
    }
    assert!(dist(&local_a[0], &[0.0; 3]) < 1e-12, "the pelvis is the origin of its own frame");
    // The free functions on body indices agree with the set.
    let bodies: Vec<usize> = ["pelvis", "torso_link", "left_elbow_link"].iter().map(|n| model.body_index(n).unwrap()).collect();
    let mut out = vec![[0.0; 3]; 3];
    rt_kinematics::keypoints::keypoints_in_body_frame(&poses, kp.frame_body, &bodies, &mut out).unwrap();
    assert!(dist(&out[1], &local_b[1]) < 1e-12 && dist(&out[2], &local_b[9]) < 1e-12);
}

/// The MJCF features the G1 files do not use, against MuJoCo: degrees, euler (intrinsic and extrinsic),
/// axisangle, xyaxes, zaxis, `<frame>`, ball and slide joints, `ref`, joint `pos`, nested default classes
/// with `childclass`, nested `<include>`, sites with orientations, a fixed (jointless) top-level body.
#[test]
fn mjcf_features_match_mujoco() {
    let dir = std::env::temp_dir().join(format!("rt-kinematics-features-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("parts")).unwrap();
    std::fs::write(
        dir.join("parts/arm.xml"),
        r#"<mujoco>
  <body name="arm_base" pos="0.1 0.2 0.3" xyaxes="0 1 0 -1 0 0.3"><geom size="0.02"/>
    <joint name="arm_slide" type="slide" axis="1 1 0" range="-0.2 0.3" ref="0.05"/>
    <body name="arm_link" zaxis="0.3 -0.4 0.8" pos="0 0 0.1"><geom size="0.02"/>
      <joint name="arm_hinge" class="tilted" pos="0.01 0.02 0.03" ref="10"/>
      <site name="arm_tip" pos="0 0 0.2" euler="10 20 30"/>
    </body>
  </body>
</mujoco>"#,
    )
    .unwrap();
    std::fs::write(dir.join("parts/defaults.xml"), r#"<mujoco><default><default class="robot"><joint axis="0 1 0" range="-90 90"/><default class="tilted"><joint axis="1 0 1"/></default></default></default></mujoco>"#).unwrap();
    let scene = dir.join("scene.xml");
    std::fs::write(
        &scene,
        r#"<mujoco model="features">
  <compiler angle="degree" eulerseq="zYx"/>
  <include file="parts/defaults.xml"/>
  <worldbody>
    <site name="world_site" pos="1 2 3" axisangle="0 0 1 45"/>
    <body name="base" pos="0 0 1" euler="10 -20 30" childclass="robot"><geom size="0.02"/>
      <freejoint name="root"/>
      <site name="base_site" quat="0.9 0.1 0.2 0.3"/>
      <body name="leg" pos="0.1 0 -0.2" axisangle="1 2 3 40"><geom size="0.02"/>
        <joint name="leg_hinge"/>
        <joint name="leg_hinge2" axis="0 0 1" pos="0 0 0.05"/>
        <frame pos="0.05 0 0" euler="0 90 0">
          <body name="foot" pos="0 0 -0.3" quat="1 0.1 0 0"><geom size="0.02"/>
            <joint name="ankle" type="ball" range="0 60"/>
            <site name="toe" pos="0.1 0 0"/>
          </body>
        </frame>
      </body>
      <include file="parts/arm.xml"/>
    </body>
    <body name="fixed" pos="2 0 0" euler="0 0 90"><geom size="0.02"/>
      <joint name="fixed_hinge" axis="0 1 0" range="-45 45"/>
      <body name="fixed_child" pos="0 0.5 0"/>
    </body>
  </worldbody>
</mujoco>"#,
    )
    .unwrap();
    let err = compare("mjcf-features", &scene, 300, 5);
    assert!(err.max() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}
