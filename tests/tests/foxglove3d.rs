//! End-to-end: the robot in Foxglove's 3D panel. A lockstep walk-g1 run with `--record` writes `/tf`
//! (foxglove.FrameTransforms, `world` → every body, at the policy rate) and `/scene/meshes` (one
//! foxglove.SceneUpdate: an entity per body in its own frame with the decimated meshes embedded); read
//! back, the pelvis's transform equals the sim's base pose (`/sim/base_pose`) at the same sim time.
//! scene-g1's recording carries the task scene's boxes the same way.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::*;
use serde_json::Value;
use std::path::Path;

/// `rt-mcap topic FILE TOPIC`: one JSON value per message.
fn topic(mcap: &Path, t: &str) -> Vec<Value> {
    let out = std::process::Command::new(root().join("target/release/rt-mcap")).arg("topic").arg(mcap).arg(t).output().expect("rt-mcap");
    assert!(out.status.success(), "rt-mcap topic {t}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The scene's entities and their mesh (TriangleListPrimitive) count.
fn meshes(scene: &Value) -> (usize, usize) {
    let ents = scene["entities"].as_array().unwrap();
    (ents.len(), ents.iter().map(|e| e["triangle_lists"].as_array().unwrap().len()).sum())
}

#[test]
fn walk_g1_recording_has_every_body_on_tf_and_the_meshes_in_one_scene_update() {
    assert_setup_done();
    let mcap = tmp("foxglove3d-walk.mcap");
    let s = start(&["walk-g1", "--duration", "1", "--lockstep", "--record", mcap.to_str().unwrap()]);
    assert_eq!(s["fell"], false, "{s}");
    let info = mcap_info(&mcap);
    assert_eq!(info["topics"]["/tf"]["schema"], "foxglove.FrameTransforms", "{info}");
    assert_eq!(info["topics"]["/scene/meshes"]["schema"], "foxglove.SceneUpdate", "{info}");
    // 1 s at the policy rate (50 Hz).
    let tf = topic(&mcap, "/tf");
    assert_eq!(tf.len(), 50, "{} /tf messages", tf.len());
    // holosoma's G1 (29 DoF): 32 bodies besides the world, each a child of `world`.
    let first = tf[0]["transforms"].as_array().unwrap();
    assert_eq!(first.len(), 32);
    assert!(first.iter().all(|t| t["parent"] == "world"));
    let children: Vec<&str> = first.iter().map(|t| t["child"].as_str().unwrap()).collect();
    for b in ["pelvis", "left_ankle_roll_link", "right_ankle_roll_link", "torso_link"] {
        assert!(children.contains(&b), "{b} not in /tf: {children:?}");
    }
    // One SceneUpdate: the bodies with visual geoms, 35 decimated meshes, each entity in a /tf frame.
    let scene = topic(&mcap, "/scene/meshes");
    assert_eq!(scene.len(), 1);
    let (entities, mesh_count) = meshes(&scene[0]);
    eprintln!("/tf: {} messages × {} bodies; /scene/meshes: {entities} entities, {mesh_count} meshes", tf.len(), first.len());
    assert_eq!(mesh_count, 35);
    for e in scene[0]["entities"].as_array().unwrap() {
        let f = e["frame_id"].as_str().unwrap();
        assert!(f == "world" || children.contains(&f), "entity frame {f} is not on /tf");
    }
    let pelvis = scene[0]["entities"].as_array().unwrap().iter().find(|e| e["frame_id"] == "pelvis").unwrap();
    let pts: u64 = pelvis["triangle_lists"].as_array().unwrap().iter().map(|t| t["points"].as_u64().unwrap()).sum();
    assert!(pts > 50, "pelvis mesh has {pts} points");
    // The pelvis's transform is the sim's base pose at that sim time, to the bit.
    let poses = topic(&mcap, "/sim/base_pose");
    let mut compared = 0;
    for m in &tf {
        let p = m["transforms"].as_array().unwrap().iter().find(|t| t["child"] == "pelvis").unwrap();
        let Some(b) = poses.iter().find(|b| b["timestamp_ns"] == p["timestamp_ns"]) else { continue };
        let q = f64s(&b["orientation_xyzw"]);
        assert_eq!(f64s(&p["translation"]), f64s(&b["position"]), "at {} ns", p["timestamp_ns"]);
        assert_eq!(f64s(&p["rotation_wxyz"]), vec![q[3], q[0], q[1], q[2]], "at {} ns", p["timestamp_ns"]);
        compared += 1;
    }
    eprintln!("pelvis /tf = /sim/base_pose at {compared} sim times; last {}", tf[49]["transforms"][0]);
    assert_eq!(compared, 50);
}

#[test]
fn scene_g1_recording_carries_the_task_scenes_boxes() {
    assert_setup_done();
    let mcap = tmp("foxglove3d-scene.mcap");
    let s = start(&["scene-g1", "--duration", "0.2", "--record", mcap.to_str().unwrap()]);
    assert_eq!(s["fell"], false, "{s}");
    let scene = topic(&mcap, "/scene/meshes");
    let ents = scene[0]["entities"].as_array().unwrap();
    for b in ["bag", "obstacle", "table_a", "table_b"] {
        let e = ents.iter().find(|e| e["frame_id"] == b).unwrap_or_else(|| panic!("no entity {b}"));
        assert!(!e["cubes"].as_array().unwrap().is_empty(), "{b} has no box: {e}");
    }
    // The bag's /tf transform is its pose in the sim's object states (same policy tick).
    let tf = topic(&mcap, "/tf");
    let objects = topic(&mcap, "/sim/objects");
    let bag_tf = tf[0]["transforms"].as_array().unwrap().iter().find(|t| t["child"] == "bag").unwrap().clone();
    let bag_obj = objects
        .iter()
        .find(|o| o["timestamp_ns"] == bag_tf["timestamp_ns"])
        .and_then(|o| o["entities"].as_array().unwrap().iter().find(|e| e["id"] == "bag").cloned())
        .unwrap();
    let (t, c) = (f64s(&bag_tf["translation"]), f64s(&bag_obj["cubes"][0]["position"]));
    eprintln!("bag: /tf {t:?}, /sim/objects box centre {c:?}; {} entities", ents.len());
    for k in 0..3 {
        assert!((t[k] - c[k]).abs() < 1e-9, "bag /tf {t:?} vs /sim/objects {c:?}");
    }
}
