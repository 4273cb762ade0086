//! End-to-end: the scripted expert skills (`skills-g1`, services/hit/src/scripted.rs) in lockstep sim,
//! judged on the summary's final scene with the task layer's own criteria
//! (config/pipelines/task-g1.toml `bag_held`: both palm contacts > 1 N and the bag's bottom > 3 cm
//! above table A's top) and the robot never falling. The obstacle starts pushed aside (as after the
//! push skill), so pick runs alone. Only skills that work have a test here (place and push: see
//! services/hit/README.md, "Scripted skills").

use rt_tests::*;
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// One pick run: seed `seed`, 14 s of sim time.
fn pick(seed: u32) -> Value {
    let seed = format!("scene.seed={seed}");
    start(&[
        "skills-g1",
        "--duration",
        "14",
        "--set",
        &seed,
        "--set",
        "scene.randomize.obstacle.y_m=[-0.36,-0.32]",
    ])
}

#[test]
fn scripted_pick_lifts_the_bag_with_both_palms() {
    if !root().join("build/assets/holosoma_g1").exists() {
        eprintln!("skipped: run scripts/setup");
        return;
    }
    let mut ok = 0;
    for seed in [0, 5] {
        let s = pick(seed);
        assert_eq!(s["fell"], false, "seed {seed}: {s}");
        let sc = &s["scene"];
        let bag = &sc["final"]["bag"];
        let table_a = &sc["final"]["table_a"];
        let fc = &sc["final_contact_force_n"];
        // Bag bottom over table A's top (bag half height 0.07, table top slab half 0.02).
        let lift = f(&bag[2]) - 0.07 - (f(&table_a[2]) + 0.02);
        let (l, r) = (f(&fc["left_wrist_yaw_link|bag"]), f(&fc["right_wrist_yaw_link|bag"]));
        eprintln!("seed {seed}: bag bottom {:.1} cm above table A, palms {l:.1} N / {r:.1} N, bag–table_a {:.1} N, phases {}", lift * 100.0, f(&fc["bag|table_a"]), s["hit"]["inputs"]["scripted"]["pick"]["phases"]);
        assert!(l > 1.0 && r > 1.0, "seed {seed}: palm contacts {l} N, {r} N");
        assert!(lift >= 0.03, "seed {seed}: bag lifted only {lift} m");
        assert!(f(&fc["bag|table_a"]) < 1e-6, "seed {seed}: bag still touches table A");
        ok += 1;
    }
    assert_eq!(ok, 2);
}
