//! The writer and reader without processes: a fake run fed through `Recorder`, read back.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

mod common;

use common::*;
use rt_io_config::RecorderConfig;
use rt_recorder::reader;
use rt_recorder::record::Recorder;
use rt_recorder::writer::{metadata_names, topics, McapFile, RunMetadata};
use shared_types::{JointTargets, LogKind, LogLine, MotionGoal, Payload, PdStage, PdStatus};
use std::collections::BTreeMap;

fn meta() -> RunMetadata {
    RunMetadata {
        git_commit: "0123456789abcdef".into(),
        mujoco_version: "3.17.0".into(),
        onnxruntime_version: "1.31.1".into(),
        pipeline_path: "runs/x/pipeline.toml".into(),
        pipeline_toml: MIN_PIPELINE.into(),
        extra: BTreeMap::from([("run_id".to_string(), "t".to_string())]),
    }
}

fn recorder(path: &std::path::Path, cfg: RecorderConfig) -> Recorder {
    let mut r = Recorder::new(McapFile::create(path, &meta()).unwrap(), cfg);
    r.on_robot_info(&robot_info());
    r
}

const STEPS: u64 = 100;

fn fake_run(r: &mut Recorder, from: u64, to: u64) {
    for n in from..to {
        r.on_state(&state(n, u64::MAX));
        r.on_command(&command(n));
        if n % DECIMATION == 0 {
            let mut t = JointTargets::zeroed();
            t.header.sim_time_ns = n * DT_NS;
            t.header.source_seq = n;
            t.n_joints = N_JOINTS as u32;
            t.q_rad[3] = 0.25;
            r.on_targets(&t);
            let mut g = MotionGoal::zeroed();
            g.header.sim_time_ns = n * DT_NS;
            // Every other goal carries joint references.
            if n % (2 * DECIMATION) == 0 {
                g.n_joints = 3;
                g.q_ref_rad[..3].copy_from_slice(&[0.1, 0.2, 0.3]);
                g.q_ref_mask[..3].copy_from_slice(&[1, 0, 1]);
            }
            r.on_motion_goal(&g);
        }
        r.flow.commands_drained();
    }
}

#[test]
fn fake_run_round_trips_topics_schemas_times_and_quaternion_order() {
    let dir = scratch("roundtrip");
    let path = dir.join("rec.mcap");
    let mut r = recorder(&path, RecorderConfig { torques_every: 2, ..Default::default() });
    fake_run(&mut r, 0, STEPS);
    let mut p = PdStatus::zeroed();
    for (stage, t) in [(PdStage::Waiting, 0), (PdStage::Running, 1), (PdStage::Running, 2), (PdStage::Hold, 3), (PdStage::Damp, 4)] {
        p.set_stage(stage);
        p.header.sim_time_ns = t * 1_000_000_000;
        r.on_pd_status(&p);
    }
    let mut l = LogLine::zeroed();
    l.set_text("hello from the supervisor");
    l.level = 2;
    r.on_log_line(&l);
    l.set_kind(LogKind::Event);
    l.set_text(r#"{"event":"swap","service":"tracker"}"#);
    r.on_log_line(&l);
    assert_eq!(r.flow.confirmed(), Some(STEPS - 1));
    r.file.finish().unwrap();

    let buf = std::fs::read(&path).unwrap();
    let info = reader::info(&buf);
    assert!(info.finished, "{info:?}");
    let schema = |t: &str| info.topics.get(t).map(|x| x.schema.as_str());
    assert_eq!(schema(topics::BASE_POSE), Some("foxglove.PoseInFrame"));
    for t in [topics::JOINT_STATES, topics::TARGETS, topics::MOTION_GOAL, topics::TORQUES] {
        assert_eq!(schema(t), Some("foxglove.JointStates"), "{t}");
    }
    assert_eq!(schema(topics::LOG), Some("foxglove.Log"));
    assert_eq!(schema(topics::EVENTS), Some("foxglove.Log"));
    let count = |t: &str| info.topics[t].messages;
    assert_eq!(count(topics::BASE_POSE), STEPS);
    assert_eq!(count(topics::JOINT_STATES), STEPS / DECIMATION, "joint states at policy ticks");
    assert_eq!(count(topics::TORQUES), STEPS / 2, "torques_every = 2");
    assert_eq!(count(topics::TARGETS), STEPS / DECIMATION);
    assert_eq!(count(topics::MOTION_GOAL), STEPS.div_ceil(2 * DECIMATION), "goals without joints are skipped");
    assert_eq!(count(topics::EVENTS), 1 + 4, "4 stage changes + 1 supervisor event");
    assert!(count(topics::LOG) >= 2, "decimation line + supervisor line");

    // Metadata.
    let md = reader::metadata(&buf);
    assert_eq!(md[metadata_names::RUN]["git_commit"], "0123456789abcdef");
    assert_eq!(md[metadata_names::RUN]["mujoco_version"], "3.17.0");
    assert_eq!(md[metadata_names::RUN]["onnxruntime_version"], "1.31.1");
    assert_eq!(md[metadata_names::PIPELINE]["toml"], MIN_PIPELINE);

    // Base pose: timestamp = sim time, quaternion stored x, y, z, w, bitwise equal.
    let poses = reader::base_poses(&buf).unwrap();
    for (n, p) in poses.iter().enumerate() {
        let s = state(n as u64, u64::MAX);
        assert_eq!(p.sim_ns, n as u64 * DT_NS);
        assert_eq!(p.pos.map(f64::to_bits), s.base_pos_in_world_m.map(f64::to_bits));
        let [w, x, y, z] = s.base_quat_wxyz_in_world;
        assert_eq!(p.quat_xyzw.map(f64::to_bits), [x, y, z, w].map(f64::to_bits));
        // The printed line round-trips exactly.
        let line = reader::base_pose_line(p);
        let vals: Vec<f64> = line.split(' ').skip(1).map(|v| v.parse().unwrap()).collect();
        assert_eq!(
            vals.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            p.pos.iter().chain(&p.quat_xyzw).map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    // Log time is wall time (CLOCK_REALTIME, after 2020), not sim time.
    let (msgs, tail) = reader::messages(&buf);
    assert!(tail.is_none(), "{tail:?}");
    assert!(msgs.iter().all(|m| m.log_time > 1_577_836_800_000_000_000));

    // Joint states: names from RobotInfo, values, timestamp.
    let js = reader::topic_json(&buf, topics::JOINT_STATES).unwrap();
    assert_eq!(js[1]["timestamp_ns"], DECIMATION * DT_NS);
    assert_eq!(js[1]["name"][5], joint_name(5));
    assert_eq!(js[1]["position"][5], state(DECIMATION, u64::MAX).q_rad[5]);
    assert_eq!(js[1]["effort"][4], 2.0);
    let tq = reader::topic_json(&buf, topics::TORQUES).unwrap();
    assert_eq!(tq[1]["effort"][1], 2.01, "second recorded torque is command 2");
    assert!(tq[1]["position"][1].is_null());
    let goal = reader::topic_json(&buf, topics::MOTION_GOAL).unwrap();
    assert_eq!(goal[0]["position"], serde_json::json!([0.1, null, 0.3]), "masked q_ref");
    let ev = reader::topic_json(&buf, topics::EVENTS).unwrap();
    let stages: Vec<String> = ev
        .iter()
        .filter_map(|e| serde_json::from_str::<serde_json::Value>(e["message"].as_str()?).ok())
        .filter(|v| v["event"] == "watchdog_stage")
        .map(|v| v["stage"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(stages, ["waiting", "running", "hold", "damp"]);
    cleanup(&dir);
}

#[test]
fn flushed_but_unfinished_file_yields_every_message_before_the_flush() {
    let dir = scratch("trunc");
    let path = dir.join("rec.mcap");
    let mut r = recorder(&path, RecorderConfig::default());
    fake_run(&mut r, 0, 60);
    r.file.flush().unwrap();
    let written_before_flush = r.file.stats().topics[topics::BASE_POSE];
    // More messages that are not flushed, then a copy "as of now" (what kill -9 leaves).
    fake_run(&mut r, 60, 90);
    let cut = std::fs::read(&path).unwrap();
    // And a torn tail: a few bytes of a record that never completed.
    let mut torn = cut.clone();
    torn.extend_from_slice(&[0x06, 0xff, 0x00, 0x00]);
    r.file.finish().unwrap();

    for (what, buf) in [("cut", &cut), ("torn", &torn)] {
        let info = reader::info(buf);
        assert!(!info.finished, "{what}: no summary");
        assert_eq!(info.topics[topics::BASE_POSE].messages, written_before_flush, "{what}");
        assert_eq!(info.topics[topics::JOINT_STATES].messages, 15, "{what}");
        assert!(info.metadata.contains(&"run".to_string()) && info.metadata.contains(&"pipeline".to_string()), "{what}");
        let poses = reader::base_poses(buf).unwrap();
        assert_eq!(poses.len(), 60);
        assert!(poses.iter().enumerate().all(|(n, p)| p.sim_ns == n as u64 * DT_NS));
    }
    // The finished file has everything.
    let full = std::fs::read(&path).unwrap();
    let info = reader::info(&full);
    assert!(info.finished);
    assert_eq!(info.topics[topics::BASE_POSE].messages, 90);
    cleanup(&dir);
}

#[test]
fn abandoned_writer_leaves_a_readable_file() {
    let dir = scratch("abandon");
    let path = dir.join("rec.mcap");
    let mut r = recorder(&path, RecorderConfig::default());
    fake_run(&mut r, 0, 40);
    r.file.flush().unwrap();
    fake_run(&mut r, 40, 50);
    let Recorder { file, .. } = r;
    file.abandon();
    let buf = std::fs::read(&path).unwrap();
    let info = reader::info(&buf);
    assert!(!info.finished);
    assert_eq!(info.topics[topics::BASE_POSE].messages, 40);
    cleanup(&dir);
}

/// Writer throughput (printed; run with --nocapture to see it).
#[test]
fn writer_throughput() {
    let dir = scratch("tput");
    let path = dir.join("rec.mcap");
    let mut r = recorder(&path, RecorderConfig::default());
    let t0 = std::time::Instant::now();
    let steps = 20_000u64;
    fake_run(&mut r, 0, steps);
    r.file.flush().unwrap();
    let dt = t0.elapsed().as_secs_f64();
    let msgs = r.file.messages();
    let flush_t = std::time::Instant::now();
    r.file.finish().unwrap();
    let st = r.file.stats();
    eprintln!(
        "writer throughput: {msgs} messages in {:.3} s = {:.0} msg/s ({:.0} states/s), {} bytes, {:.1} MB/s on disk; finish {:.1} ms; flush max {:.2} ms",
        dt,
        msgs as f64 / dt,
        steps as f64 / dt,
        st.bytes,
        st.bytes as f64 / dt / 1e6,
        flush_t.elapsed().as_secs_f64() * 1e3,
        st.flush_ms_max
    );
    assert_eq!(reader::info(&std::fs::read(&path).unwrap()).topics[topics::BASE_POSE].messages, steps);
    cleanup(&dir);
}

#[test]
fn a_second_recorder_on_a_held_file_does_not_clobber_it() {
    let dir = scratch("busy");
    let path = dir.join("rec.mcap");
    let mut a = recorder(&path, RecorderConfig::default());
    fake_run(&mut a, 0, 10);
    let mut b = Recorder::new(McapFile::create_unclobbered(&path, 2, &meta()).unwrap(), RecorderConfig::default());
    assert_eq!(b.file.path(), dir.join("rec.e2.mcap"));
    fake_run(&mut b, 0, 5);
    a.file.finish().unwrap();
    b.file.finish().unwrap();
    assert_eq!(reader::info(&std::fs::read(&path).unwrap()).topics[topics::BASE_POSE].messages, 10);
    assert_eq!(reader::info(&std::fs::read(dir.join("rec.e2.mcap")).unwrap()).topics[topics::BASE_POSE].messages, 5);
    // A later instance (restart, swap) never reuses the first instance's path, even once it is free.
    let c = McapFile::create_unclobbered(&path, 3, &meta()).unwrap();
    assert_eq!(c.path(), dir.join("rec.e3.mcap"));
    drop(c);
    // A new run (epoch 1) overwrites it.
    let d = McapFile::create_unclobbered(&path, 1, &meta()).unwrap();
    assert_eq!(d.path(), path);
    drop(d);
    cleanup(&dir);
}
