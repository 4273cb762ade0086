//! End-to-end: the task scene (`scene-g1`: holosoma's G1 standing at table A with the obstacle and
//! the bag, white table B to its left) through `scripts/start`, judged by numbers: the robot stands,
//! the summary's `scene` carries the seed's initial poses (same seed → same, other seed → other,
//! inside config/scenes/task-g1/README.md's ranges), the objects stay on table A, and the recording
//! has `/sim/objects` at the policy rate.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_tests::*;
use serde_json::Value;

fn v3(v: &Value) -> [f64; 4] {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap(), a[3].as_f64().unwrap()]
}

fn dist(a: [f64; 4], b: [f64; 4]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn scene_g1_stands_with_seeded_objects_at_rest_and_records_them() {
    assert_setup_done();
    let mcap = tmp("scene-g1.mcap");
    let s = start(&["scene-g1", "--duration", "5", "--set", "scene.seed=5", "--record", mcap.to_str().unwrap()]);
    assert_eq!(s["fell"], false, "{s}");
    let sc = &s["scene"];
    eprintln!("scene: {sc}");
    assert_eq!(sc["seed"], 5);
    assert_eq!(sc["file"], "config/scenes/task-g1/scene.xml");
    // The seed's poses: MJCF pose + the drawn offsets, offsets inside the documented ranges.
    // [x, y, z, yaw]: table B stands turned 45°.
    let nominal = [
        ("bag", [0.52, 0.0, 0.85, 0.0]),
        ("obstacle", [0.34, 0.0, 0.84, 0.0]),
        ("table_b", [-0.19, 0.64, 0.76, std::f64::consts::FRAC_PI_4]),
    ];
    let ranges = [("bag", [0.02, 0.05, 8.0]), ("obstacle", [0.01, 0.08, 10.0]), ("table_b", [0.03, 0.03, 5.0])];
    for ((name, n), (_, r)) in nominal.iter().zip(ranges) {
        let i = v3(&sc["initial"][name]);
        let o = &sc["offsets"][name];
        let (dx, dy, yaw) = (o["dx_m"].as_f64().unwrap(), o["dy_m"].as_f64().unwrap(), o["yaw_rad"].as_f64().unwrap());
        assert!((i[0] - n[0] - dx).abs() < 1e-9 && (i[1] - n[1] - dy).abs() < 1e-9 && (i[2] - n[2]).abs() < 1e-9, "{name}: {i:?}");
        assert!((i[3] - n[3] - yaw).abs() < 1e-4, "{name}: yaw {} vs {} + {yaw}", i[3], n[3]);
        assert!(dx.abs() <= r[0] && dy.abs() <= r[1] && yaw.to_degrees().abs() <= r[2] + 1e-9, "{name}: offsets {o} outside {r:?}");
    }
    // At rest on table A while the robot stands (5 s).
    for name in ["bag", "obstacle"] {
        let d = dist(v3(&sc["initial"][name]), v3(&sc["final"][name]));
        eprintln!("{name}: drift {:.3} mm", d * 1e3);
        assert!(d < 2e-3, "{name} drifted {d} m");
    }
    let f = sc["final_contact_force_n"]["bag|table_a"].as_f64().unwrap();
    let mg = sc["mass_kg"]["bag"].as_f64().unwrap() * 9.81;
    eprintln!("bag–table_a {f:.3} N, m·g {mg:.3} N");
    assert!((f / mg - 1.0).abs() < 0.1, "bag–table_a {f} N vs m·g {mg} N");
    assert_eq!(sc["final_contact_force_n"]["left_wrist_yaw_link|bag"], 0.0);
    // Object states at every policy tick (50 Hz for 5 s), all recorded.
    assert_eq!(sc["published"], 250, "{sc}");
    let info = mcap_info(&mcap);
    let t = &info["topics"]["/sim/objects"];
    assert_eq!(t["schema"], "foxglove.SceneUpdate", "{info}");
    assert_eq!(t["messages"], 250, "{info}");
    let out =
        std::process::Command::new(root().join("target/release/rt-mcap")).arg("topic").arg(&mcap).arg("/sim/objects").output().unwrap();
    assert!(out.status.success());
    let last: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    let bag = last["entities"].as_array().unwrap().iter().find(|e| e["id"] == "bag").expect("bag entity");
    let p = &bag["cubes"][0]["position"];
    let fin = v3(&sc["final"]["bag"]);
    assert!((p[0].as_f64().unwrap() - fin[0]).abs() < 1e-3 && (p[2].as_f64().unwrap() - fin[2]).abs() < 1e-3, "{bag}");
    assert_eq!(bag["cubes"][0]["size"], serde_json::json!([0.12, 0.22, 0.14]));
    // A body without a box (the pelvis, standing ~0.76 m up near the origin) is a sphere at its origin.
    let pelvis = last["entities"].as_array().unwrap().iter().find(|e| e["id"] == "pelvis").expect("pelvis entity");
    let p = &pelvis["spheres"][0]["position"];
    assert!(p[0].as_f64().unwrap().abs() < 0.1 && (p[2].as_f64().unwrap() - 0.76).abs() < 0.1, "{pelvis}");

    // Same seed, same poses; another seed, other poses.
    let again = start(&["scene-g1", "--duration", "0.5", "--set", "scene.seed=5"]);
    assert_eq!(again["scene"]["initial"], sc["initial"]);
    let other = start(&["scene-g1", "--duration", "0.5", "--set", "scene.seed=6"]);
    assert_ne!(other["scene"]["initial"]["bag"], sc["initial"]["bag"]);
    assert_ne!(other["scene"]["initial"]["table_b"], sc["initial"]["table_b"]);
}
