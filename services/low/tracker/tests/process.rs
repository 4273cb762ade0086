//! The rt-tracker process against a scripted fake sim over iceoryx2: RobotInfo, READY, lockstep answers with the
//! golden targets and header stamps, END → report and exit 0.

mod common;
use common::*;
use rt_common::{ipc, topics};
use shared_types::*;
use std::time::{Duration, Instant};

#[test]
fn tracker_process_answers_policy_ticks_and_reports() {
    let g = golden("rlgym_walk.json");
    let run_id = format!("trk-test-{}", std::process::id());
    let dir = std::env::temp_dir().join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    let pipeline = dir.join("pipeline.toml");
    std::fs::write(
        &pipeline,
        r#"name = "t"
mode = "lockstep"
duration_s = 1.0
[sim]
robot = "config/robots/g1_12dof.toml"
timestep_s = 0.002
[pd]
[tracker]
policy = "config/policies/unitree_rlgym_g1_walk.toml"
decimation = 10
run_at_start = false
[command]
schedule = [[0.0, 0.5, 0.0, 0.0]]
"#,
    )
    .unwrap();

    let node = ipc::node(&run_id, "fake-sim").unwrap();
    let mut info_pub = topics::ROBOT_INFO.publisher(&node, &run_id, 1).unwrap();
    let mut state_pub = topics::ROBOT_STATE.publisher(&node, &run_id, 1).unwrap();
    let status_sub = topics::SERVICE_STATUS.subscriber(&node, &run_id, 64).unwrap();
    let targets_sub = topics::JOINT_TARGETS.subscriber(&node, &run_id, 64).unwrap();
    let mut info = RobotInfo::zeroed();
    info.n_joints = 12;
    info.physics_dt_ns = 2_000_000;
    for (i, n) in g.joint_names.iter().enumerate() {
        info.joint_names[i] = name_to_bytes(n).unwrap();
    }
    info_pub.send(&info).unwrap();

    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_rt-tracker"))
        .current_dir(root())
        .args(["--pipeline", pipeline.to_str().unwrap(), "--run-id", &run_id, "--epoch", "3", "--run-dir", dir.to_str().unwrap()])
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut ready = false;
    while !ready {
        assert!(Instant::now() < deadline, "no READY from rt-tracker");
        info_pub.refresh();
        while let Some(s) = status_sub.recv().unwrap() {
            assert_eq!(s.kind(), Ok(ServiceKind::Tracker));
            assert_eq!(s.header.epoch, 3);
            ready |= s.state() == Ok(ServiceState::Ready);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    state_pub.refresh();

    let ticks = 30;
    for t in g.ticks.iter().take(ticks) {
        let mut s = state_of(t);
        s.flags = state_flags::POLICY_TICK | state_flags::LOCKSTEP | state_flags::SIMULATED;
        s.header.wall_time_ns = 1000 + s.header.seq;
        let seq = s.header.seq;
        // The publisher numbers states itself (header.seq = physics step): send the steps between policy ticks.
        while state_pub.sent() < seq {
            let mut filler = s;
            filler.flags = state_flags::LOCKSTEP | state_flags::SIMULATED;
            state_pub.send(&filler).unwrap();
        }
        state_pub.send(&s).unwrap();
        let t0 = Instant::now();
        let jt = loop {
            if let Some(jt) = targets_sub.recv().unwrap() {
                break jt;
            }
            assert!(t0.elapsed() < Duration::from_secs(5), "no targets for state {seq}");
            std::hint::spin_loop();
        };
        assert_eq!(jt.header.source_seq, seq);
        assert_eq!(jt.header.sim_time_ns, s.header.sim_time_ns);
        assert_eq!(jt.n_joints, 12);
        assert_eq!(jt.header.epoch, 3);
        let want = f64s(&t["target"]);
        for (j, &w) in want.iter().enumerate().take(12) {
            assert!((jt.q_rad[j] - w).abs() < 1e-5, "state {seq} joint {j}: {} vs {}", jt.q_rad[j], w);
            assert_eq!(jt.mask[j], 1);
            assert_eq!(jt.dq_rad_s[j], 0.0);
        }
        assert_eq!(jt.kp_nm_rad[3], 150.0);
        assert_eq!(jt.kd_nm_s_rad[3], 4.0);
    }
    let mut end = state_of(&g.ticks[ticks]);
    end.flags = state_flags::END | state_flags::LOCKSTEP;
    state_pub.send(&end).unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("rt-tracker did not exit on END");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "exit {status:?}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("tracker.3.json")).unwrap()).unwrap();
    eprintln!("{report}");
    assert_eq!(report["policy"], "unitree_rlgym_g1_walk");
    assert_eq!(report["ticks"], ticks as u64);
    assert_eq!(report["inferences"], ticks as u64 - 1);
    assert_eq!(report["obs_size"], 47);
    assert!(report["q_ref_err_mean_rad"].is_null());
    assert!(report["inference_us_p50"].as_u64().is_some() && report["inference_us_p99"].as_u64().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}
