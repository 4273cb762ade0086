//! hit-g1 split over two real network stacks: the robot (sim, PD, tracker) in one network namespace, the skill
//! layer in another, joined by a veth pair (rt_gateway::netns: addresses on that pair only, a private /dev/shm
//! and /tmp per host, so data crosses only through the veth and the two gateways' Zenoh session). Each host has
//! its own supervisor (`scripts/start hit-g1 --host robot|offboard`), run namespace and run folder; frames cross
//! as JPEG. One kernel clock serves both namespaces, so the hosts' monotonic stamps compare directly.
//!
//! Needs root and iproute2: `#[ignore]`d for that reason; run as root with
//! `cargo test --release -p rt-tests --test two_hosts -- --ignored --nocapture --test-threads=1`.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_gateway::netns::TwoHosts;
use rt_tests::{assert_setup_done, root, summary_of};
use serde_json::Value;
use std::process::{Child, Stdio};
use std::time::Duration;

/// CLOCK_MONOTONIC, ns (the clock of every stamp in the reports).
fn now_ns() -> u64 {
    (rt_tests::monotonic_s() * 1e9) as u64
}

/// `scripts/start PIPELINE --host HOST ARGS` inside that host's namespace; stdout (the summary) and stderr to files.
fn start_on(hosts: &TwoHosts, robot: bool, pipeline: &str, args: &str, out: &std::path::Path) -> Child {
    let host = if robot { "robot" } else { "offboard" };
    let (root, out) = (root(), out.display());
    let script = format!("cd {} && exec scripts/start {pipeline} --host {host} {args} > {out} 2> {out}.err", root.display());
    hosts.on(robot, &script).stdin(Stdio::null()).spawn().unwrap()
}

fn summary(out: &std::path::Path) -> Value {
    let text = std::fs::read(out).unwrap_or_default();
    let err = std::fs::read_to_string(format!("{}.err", out.display())).unwrap_or_default();
    summary_of(&text).unwrap_or_else(|| panic!("{}: no summary; stderr:\n{err}", out.display()))
}

/// Both hosts' summaries of one split hit-g1 run: the robot's started first, the off-board one 2 s later;
/// `during` runs while both are up.
fn split_run(name: &str, subnet: u8, robot_args: &str, during: impl FnOnce(&TwoHosts)) -> (Value, Value) {
    split_pipeline("hit-g1", name, subnet, robot_args, "", during)
}

/// [`split_run`] of `pipeline`, with `both_args` given to both hosts (after the robot's own).
fn split_pipeline(
    pipeline: &str,
    name: &str,
    subnet: u8,
    robot_args: &str,
    both_args: &str,
    during: impl FnOnce(&TwoHosts),
) -> (Value, Value) {
    assert_setup_done();
    let hosts = TwoHosts::make(name, subnet).expect("two network namespaces (root and iproute2 needed)");
    let dir = root().join("target/e2e/two_hosts");
    std::fs::create_dir_all(&dir).unwrap();
    let (ro, oo) = (dir.join(format!("{name}-robot.json")), dir.join(format!("{name}-offboard.json")));
    let mut robot = start_on(&hosts, true, pipeline, &format!("{robot_args} {both_args}"), &ro);
    std::thread::sleep(Duration::from_secs(2));
    let addr = format!("--set 'hosts.robot_address=\"tcp/{}:7447\"'", hosts.robot_addr);
    let mut off = start_on(&hosts, false, pipeline, &format!("{addr} {both_args}"), &oo);
    during(&hosts);
    let (rs, os) = (robot.wait().unwrap(), off.wait().unwrap());
    let (r, o) = (summary(&ro), summary(&oo));
    assert!(rs.success() && os.success(), "robot {rs}, offboard {os}: {r} {o}");
    (r, o)
}

fn tracker(r: &Value) -> &Value {
    &r["tracker_instances"][0]
}

fn link_events(s: &Value) -> Vec<(u64, bool)> {
    s["gateway"]["link_events"].as_array().unwrap().iter().map(|e| (e["at_ns"].as_u64().unwrap(), e["up"].as_bool().unwrap())).collect()
}

#[test]
#[ignore = "needs root and iproute2 (network and mount namespaces); run with --ignored as root"]
fn hit_g1_with_the_skill_layer_offboard_gets_q_ref_every_25_hz_step() {
    let (r, o) = split_run("g1split", 11, "--duration 20", |_| {});
    let t = tracker(&r);
    let gap = |k: &str| t[k].as_f64().unwrap();
    println!(
        "q_ref at the tracker (robot clock, JPEG frames): {} gaps, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; goal events {}; fell {}, min pelvis z {}, PD deadline misses {}, steal robot {:.2} % offboard {:.2} %",
        t["q_ref_gap_samples"],
        gap("q_ref_gap_p50_ms"),
        gap("q_ref_gap_p99_ms"),
        gap("q_ref_gap_max_ms"),
        t["goal_events"],
        r["fell"],
        r["min_base_z"],
        r["pd_deadline_misses"],
        r["steal_pct"].as_f64().unwrap_or(f64::NAN),
        o["steal_pct"].as_f64().unwrap_or(f64::NAN)
    );
    println!("robot gateway routes: {}", r["gateway"]["routes"]);
    println!("offboard gateway routes: {}", o["gateway"]["routes"]);
    assert_eq!((r["host"].as_str(), o["host"].as_str()), (Some("robot"), Some("offboard")));
    assert_eq!(r["fell"], false);
    // 25 Hz from the first q_ref on (the skill layer starts ~2 s after the robot): ≥ 15 s of steps.
    assert!(t["q_ref_gap_samples"].as_u64().unwrap() > 15 * 25, "{t}");
    assert!((gap("q_ref_gap_p50_ms") - 40.0).abs() < 5.0, "{t}");
    assert!(gap("q_ref_gap_max_ms") < 80.0 * 1.5, "a q_ref gap long enough to hold: {t}");
    assert_eq!(t["goal_stage"], "following");
    assert_eq!(o["hit"]["stop_reason"], "end_of_run", "the off-board skill layer ends with the robot's run");
    assert_eq!(o["hit"]["pauses"].as_array().unwrap().len(), 0);
}

#[test]
#[ignore = "needs root and iproute2 (network and mount namespaces); run with --ignored as root"]
fn a_two_second_link_cut_mid_walk_is_held_released_and_taken_back_without_a_fall() {
    // Walking forward from 3 s (the locomotion policy's command, robot side); the link cut from ~8 s for 2 s.
    let walk = "--duration 20 --set 'command.schedule=[[0.0,0.0,0.0,0.0],[3.0,0.3,0.0,0.0]]'";
    let mut cut = (0u64, 0u64);
    let (r, o) = split_run("g1cut", 12, walk, |hosts| {
        std::thread::sleep(Duration::from_secs(6));
        cut.0 = now_ns();
        hosts.set_link(false).unwrap();
        std::thread::sleep(Duration::from_secs(2));
        hosts.set_link(true).unwrap();
        cut.1 = now_ns();
    });
    let ms = |t: u64, from: u64| (t as f64 - from as f64) * 1e-6;
    let t = tracker(&r);
    let mut stages = Vec::new();
    for (side, ev) in [("robot gateway", link_events(&r)), ("offboard gateway", link_events(&o))] {
        println!("{side}: link {:?} (ms from the cut)", ev.iter().map(|&(at, up)| (ms(at, cut.0).round(), up)).collect::<Vec<_>>());
        assert!(ev.len() >= 3 && ev[0].1 && !ev[1].1 && ev[2].1, "{side}: up, down, up expected: {ev:?}");
        stages.push((ms(ev[1].0, cut.0), format!("{side}: link lost")));
        stages.push((ms(ev[2].0, cut.0), format!("{side}: link back")));
    }
    for e in t["goal_events"].as_array().unwrap() {
        let at = ms(e["at_ns"].as_u64().unwrap(), cut.0);
        if at > -500.0 {
            stages.push((at, format!("tracker: q_ref {}", e["stage"].as_str().unwrap())));
        }
    }
    let pauses = o["hit"]["pauses"].as_array().unwrap();
    stages.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!("link restored at {:.0} ms; the sequence:", ms(cut.1, cut.0));
    for (at, what) in &stages {
        println!("  {at:8.1} ms  {what}");
    }
    println!("offboard skill layer pauses: {pauses:?}");
    let following_again = stages.iter().find(|(at, w)| *at > ms(cut.1, cut.0) && w == "tracker: q_ref following").map(|s| s.0);
    println!(
        "recovery: q_ref followed again {:.0} ms after the link returned; fell {}, min pelvis z {}, walked {:.2} m, PD deadline misses {}, steal {:.2} %",
        following_again.map_or(f64::NAN, |f| f - ms(cut.1, cut.0)),
        r["fell"],
        r["min_base_z"],
        rt_tests::xy_dist(&r["base_start"], &r["base_end"]),
        r["pd_deadline_misses"],
        r["steal_pct"].as_f64().unwrap_or(f64::NAN)
    );
    assert_eq!(r["fell"], false, "min pelvis z {}", r["min_base_z"]);
    let seq: Vec<&str> = stages.iter().filter(|(at, _)| *at > 0.0).map(|(_, w)| w.as_str()).filter(|w| w.starts_with("tracker")).collect();
    assert_eq!(seq[..3], ["tracker: q_ref holding", "tracker: q_ref released", "tracker: q_ref following"], "{stages:?}");
    assert!(following_again.is_some_and(|f| f - ms(cut.1, cut.0) < 2000.0), "q_ref back within 2 s of the link: {stages:?}");
    assert_eq!(pauses.len(), 1, "the off-board skill layer paused once: {pauses:?}");
    assert!(pauses[0]["resumed_after_ms"].as_f64().is_some_and(|p| (1500.0..4000.0).contains(&p)), "{pauses:?}");
    assert_eq!(t["goal_stage"], "following");
    assert!(rt_tests::xy_dist(&r["base_start"], &r["base_end"]) > 1.0, "it walked on through the cut");
}

/// The seeds of the task comparison: `G1RT_SPLIT_SEEDS=FIRST..END` (default 5000..5005, the tuning block; nothing
/// is tuned on this comparison).
fn split_seeds() -> std::ops::Range<u64> {
    let v = std::env::var("G1RT_SPLIT_SEEDS").unwrap_or_else(|_| "5000..5005".into());
    let (a, b) = v.split_once("..").expect("G1RT_SPLIT_SEEDS=FIRST..END");
    a.parse().unwrap()..b.parse().unwrap()
}

#[test]
#[ignore = "needs root and iproute2 (network and mount namespaces); run with --ignored as root"]
fn task_g1_learned_skills_offboard_with_jpeg_frames_vs_one_host_same_seeds() {
    let mut rows = Vec::new();
    for seed in split_seeds() {
        let sets = format!("--set skills.backend=hit --set scene.seed={seed} --set task.seed={seed}");
        let mut one = vec!["task-g1", "--realtime"];
        one.extend(sets.split(' '));
        let s1 = rt_tests::start(&one);
        let (r, o) = split_pipeline("task-g1", &format!("g1task{}", seed % 100), 13, "", &sets, |_| {});
        let ok = |s: &Value| s["task"]["success"].as_bool();
        let line = format!(
            "seed {seed}: one host (raw frames) success {:?} in {:.1} s sim, fell {}; two hosts (JPEG) success {:?} in {:.1} s sim, fell {}, q_ref gap p99 {} ms max {} ms, skill-layer pauses {}, steal {:.2} % / {:.2} %",
            ok(&s1),
            s1["sim_time_s"].as_f64().unwrap_or(f64::NAN),
            s1["fell"],
            ok(&r),
            r["sim_time_s"].as_f64().unwrap_or(f64::NAN),
            r["fell"],
            tracker(&r)["q_ref_gap_p99_ms"],
            tracker(&r)["q_ref_gap_max_ms"],
            o["hit"]["pauses"].as_array().map_or(0, Vec::len),
            s1["steal_pct"].as_f64().unwrap_or(f64::NAN),
            r["steal_pct"].as_f64().unwrap_or(f64::NAN)
        );
        println!("{line}");
        assert!(ok(&s1).is_some() && ok(&r).is_some(), "every run has a task verdict: {line}");
        assert_eq!(o["hit"]["stop_reason"], "end_of_run", "{line}");
        rows.push((ok(&s1) == Some(true), ok(&r) == Some(true)));
    }
    let n = rows.len();
    println!(
        "task-g1, learned skills, realtime, seeds {:?}: one host {}/{n}, skill layer off-board with JPEG frames {}/{n}",
        split_seeds(),
        rows.iter().filter(|r| r.0).count(),
        rows.iter().filter(|r| r.1).count()
    );
}

#[test]
#[ignore = "needs root and iproute2 (network and mount namespaces); run with --ignored as root"]
fn task_g1_with_the_top_layer_offboard_too_same_seeds() {
    let mut wins = 0;
    for seed in split_seeds() {
        let sets =
            format!("--set skills.backend=hit --set scene.seed={seed} --set task.seed={seed} --set 'hosts.offboard=[\"hit\",\"top\"]'");
        let (r, o) = split_pipeline("task-g1", &format!("g1top{}", seed % 100), 14, "", &sets, |_| {});
        let ok = o["task"]["success"].as_bool();
        println!(
            "seed {seed}: skill and top layer off-board (JPEG) success {ok:?} ({:?}) in {:.1} s sim, fell {}, q_ref gap p99 {} ms max {} ms, steal {:.2} % / {:.2} %",
            o["task"]["failure"],
            r["sim_time_s"].as_f64().unwrap_or(f64::NAN),
            r["fell"],
            tracker(&r)["q_ref_gap_p99_ms"],
            tracker(&r)["q_ref_gap_max_ms"],
            r["steal_pct"].as_f64().unwrap_or(f64::NAN),
            o["steal_pct"].as_f64().unwrap_or(f64::NAN)
        );
        assert!(ok.is_some(), "the off-board summary has the task's verdict: {}", o["task"]);
        assert!(r["task"].is_null(), "no top layer on the robot");
        wins += usize::from(ok == Some(true));
    }
    println!(
        "task-g1, learned skills, realtime, seeds {:?}: skill and top layer off-board {wins}/{}",
        split_seeds(),
        split_seeds().count()
    );
}
