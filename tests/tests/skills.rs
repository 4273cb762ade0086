//! End-to-end: the scripted expert skills (`skills-g1`, services/mid/hit/src/scripted.rs) in lockstep sim,
//! judged on the summary's final scene with the task layer's own criteria
//! (config/pipelines/task-g1.toml `bag_held`: both palm contacts > 1 N and the bag's bottom > 3 cm
//! above table A's top) and the robot never falling. The obstacle starts pushed aside (as after the
//! push skill), so pick runs alone; pick → place runs as a `hit.sequence`. Push runs alone from the
//! scene's own start (obstacle in front of the bag) and is judged by task-g1's `obstacle_clear` and
//! `obstacle_on_a` (it must not knock the obstacle off table A).

use rt_tests::*;
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// One pick run: seed `seed`, 22 s of sim time (seed 0's walk stalls at table A's edge until
/// walk_timeout_s, 10 s, and goes on from there: services/mid/hit/README.md).
fn pick(seed: u32) -> Value {
    let seed = format!("scene.seed={seed}");
    start(&["skills-g1", "--duration", "22", "--set", &seed, "--set", "scene.randomize.obstacle.y_m=[-0.46,-0.40]"])
}

#[test]
fn scripted_pick_lifts_the_bag_with_both_palms() {
    assert_setup_done();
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
        eprintln!(
            "seed {seed}: bag bottom {:.1} cm above table A, palms {l:.1} N / {r:.1} N, bag–table_a {:.1} N, phases {}",
            lift * 100.0,
            f(&fc["bag|table_a"]),
            s["hit"]["inputs"]["scripted"]["pick"]["phases"]
        );
        assert!(l > 1.0 && r > 1.0, "seed {seed}: palm contacts {l} N, {r} N");
        assert!(lift >= 0.03, "seed {seed}: bag lifted only {lift} m");
        assert!(f(&fc["bag|table_a"]) < 1e-6, "seed {seed}: bag still touches table A");
        ok += 1;
    }
    assert_eq!(ok, 2);
}

/// Pick, then place at 14 s (pick's lift has ended by ~12.5 s on these seeds), 36 s of sim time.
fn pick_place(seed: u32) -> Value {
    let seed = format!("scene.seed={seed}");
    start(&[
        "skills-g1",
        "--duration",
        "36",
        "--set",
        &seed,
        "--set",
        "scene.randomize.obstacle.y_m=[-0.46,-0.40]",
        "--set",
        r#"hit.sequence=[[0.0,"pick"],[14.0,"place"]]"#,
    ])
}

#[test]
fn scripted_place_puts_the_picked_bag_on_table_b() {
    assert_setup_done();
    for seed in [0, 5] {
        let s = pick_place(seed);
        assert_eq!(s["fell"], false, "seed {seed}: {s}");
        let sc = &s["scene"];
        let bag = &sc["final"]["bag"];
        let tb = &sc["final"]["table_b"];
        let fc = &sc["final_contact_force_n"];
        // The task layer's bag_on_b: resting on table B (bottom within 3 cm of its top, centre over
        // its top face: half 0.30 × 0.25), no palm contact.
        let bottom_over_b = f(&bag[2]) - 0.07 - (f(&tb[2]) + 0.02);
        // In table B's frame (it stands turned 45°, plus the seed's yaw).
        let (wx, wy) = (f(&bag[0]) - f(&tb[0]), f(&bag[1]) - f(&tb[1]));
        let yaw = f(&tb[3]);
        let (dx, dy) = (wx * yaw.cos() + wy * yaw.sin(), -wx * yaw.sin() + wy * yaw.cos());
        let (l, r) = (f(&fc["left_wrist_yaw_link|bag"]), f(&fc["right_wrist_yaw_link|bag"]));
        eprintln!("seed {seed}: bag bottom {:.1} cm over table B, centre ({dx:.3}, {dy:.3}) from its centre, palms {l:.1} N / {r:.1} N, phases {}", bottom_over_b * 100.0, s["hit"]["inputs"]["scripted"]["place"]["phases"]);
        assert!(bottom_over_b.abs() < 0.03, "seed {seed}: bag bottom {bottom_over_b} m from table B's top");
        assert!(dx.abs() < 0.30 && dy.abs() < 0.25, "seed {seed}: bag centre ({dx}, {dy}) not over table B");
        assert!(f(&fc["bag|table_b"]) > 1.0, "seed {seed}: bag not resting on table B");
        assert!(l < 1e-6 && r < 1e-6, "seed {seed}: palms still touch the bag ({l} N, {r} N)");
    }
}

/// Push alone from the scene's start (obstacle in front of the bag), 18 s of sim time.
#[test]
fn scripted_push_moves_the_obstacle_out_of_the_bags_way_on_table_a() {
    assert_setup_done();
    for seed in [0, 11] {
        let s = start(&["skills-g1", "--duration", "28", "--set", &format!("scene.seed={seed}"), "--set", "hit.active=push"]);
        assert_eq!(s["fell"], false, "seed {seed}: {s}");
        let sc = &s["scene"];
        let (ob, bag, ta) = (&sc["final"]["obstacle"], &sc["final"]["bag"], &sc["final"]["table_a"]);
        let d = ((f(&ob[0]) - f(&bag[0])).powi(2) + (f(&ob[1]) - f(&bag[1])).powi(2)).sqrt();
        let fc = &sc["final_contact_force_n"];
        let moved = ((f(&bag[0]) - f(&sc["initial"]["bag"][0])).powi(2) + (f(&bag[1]) - f(&sc["initial"]["bag"][1])).powi(2)).sqrt();
        eprintln!(
            "seed {seed}: obstacle {:.3} m from the bag (xy), obstacle–table_a {:.2} N, bag moved {:.1} mm, phases {}",
            d,
            f(&fc["obstacle|table_a"]),
            moved * 1e3,
            s["hit"]["inputs"]["scripted"]["push"]["phases"]
        );
        // task-g1 obstacle_clear: far_xy(obstacle, bag, 0.34); obstacle_on_a: resting on table A.
        assert!(d > 0.34, "seed {seed}: obstacle only {d} m from the bag");
        assert!(f(&fc["obstacle|table_a"]) > 1.0 && f(&fc["obstacle|floor"]) < 1e-6, "seed {seed}: obstacle not on table A: {fc}");
        assert!((f(&ob[2]) - f(&ta[2])) > 0.0, "seed {seed}: obstacle below table A's top");
        assert!(moved < 0.01, "seed {seed}: the bag was moved {moved} m");
    }
}

/// The whole task through the top layer (oracle planner and monitor, scripted skills): push → pick →
/// place succeeds on seeds 100–102 (scripts/eval task-g1 --seed 100: 39/40), each step's verdict
/// agreeing with the ground truth.
#[test]
fn oracle_task_pushes_picks_and_places_through_all_layers() {
    assert_setup_done();
    for seed in [100, 101, 102] {
        let s = start(&["task-g1", "--lockstep", "--set", &format!("scene.seed={seed}"), "--set", "cameras.enabled=false"]);
        let t = &s["task"];
        eprintln!("seed {seed}: success {}, {} s sim, steps {}", t["success"], t["sim_time_s"], t["steps"]);
        assert_eq!(s["fell"], false, "seed {seed}");
        assert_eq!(t["success"], true, "seed {seed}: {t}");
        assert_eq!(t["goal_met"], true, "seed {seed}: {t}");
        let steps = t["steps"].as_array().unwrap();
        let skills: Vec<&str> = steps.iter().map(|x| x["skill"].as_str().unwrap()).collect();
        assert_eq!(skills, ["push", "pick", "place"], "seed {seed}: {t}");
        for x in steps {
            assert_eq!(x["verdict"], "completed", "seed {seed}: {x}");
            assert_eq!(x["ground_truth"], "completed", "seed {seed}: {x}");
        }
        assert_eq!(t["verdicts_disagreeing_with_ground_truth"], 0, "seed {seed}");
        // The bag ends on table B, the obstacle on table A.
        let fc = &s["scene"]["final_contact_force_n"];
        assert!(f(&fc["bag|table_b"]) > 5.0 && f(&fc["obstacle|table_a"]) > 1.0, "seed {seed}: {fc}");
    }
}
