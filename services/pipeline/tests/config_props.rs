//! Property tests of pipeline parsing: any unknown key or wrong-typed value is an error that names
//! the file and the dotted key; any valid override round-trips.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
use proptest::prelude::*;
use rt_common::config::from_value;
use rt_pipeline::{apply_set, Pipeline, MINIMAL_TOML as BASE};
use std::path::Path;

fn base() -> toml::Value {
    toml::from_str(BASE).unwrap()
}

proptest! {
    #[test]
    fn unknown_keys_are_named(table in prop::sample::select(vec!["", "sim.", "pd.", "pd.watchdog.", "tracker.", "recorder.", "supervisor.", "command."]),
                              key in "[a-z][a-z_]{2,12}") {
        let known = ["name","description","mode","duration_s","sim","pd","tracker","command","recorder","supervisor","robot","mjcf","timestep_s",
            "init_q_rad","init_base_z_m","init_keyframe","fall_z_m","sched_fifo","cpu","decimation","start_ramp_s","watchdog","lockstep_wait_ms",
            "priority","status_every","hold_ms","damp_ms","damp_kd_nm_s_rad","ramp_ms","policy","run_at_start","model","external_joints","schedule",
            "torques_every","base_pose_every","joint_states_every","flush_ms","start_order","ready_timeout_s","max_restarts","restart_backoff_ms",
            "restart_backoff_max_ms","binaries","cpu_dma_latency_zero","stale_command_ms","first_restart_delay_ms","hosts","goal_timeout_ms","goal_blend_ms"];
        prop_assume!(!known.contains(&key.as_str()));
        let mut v = base();
        apply_set(&mut v, &format!("{table}{key}=1")).unwrap();
        let e = from_value::<Pipeline>(Path::new("pipe.toml"), v).unwrap_err().to_string();
        prop_assert!(e.contains("pipe.toml") && e.contains(&key), "{}", e);
    }

    #[test]
    fn wrong_types_name_key_and_expected_type(key in prop::sample::select(vec!["duration_s", "sim.timestep_s", "pd.watchdog.hold_ms", "pd.watchdog.damp_ms", "tracker.decimation", "pd.decimation"]),
                                              bad in prop::sample::select(vec!["\"fast\"", "[1, 2]", "{ a = 1 }", "true"])) {
        let mut v = base();
        apply_set(&mut v, &format!("{key}={bad}")).unwrap();
        let e = from_value::<Pipeline>(Path::new("pipe.toml"), v).unwrap_err().to_string();
        prop_assert!(e.contains(key) && e.contains("expected"), "{}", e);
    }

    #[test]
    fn valid_watchdog_overrides_round_trip(hold in 1.0f64..500.0, extra in 1.0f64..5000.0) {
        let mut v = base();
        apply_set(&mut v, &format!("pd.watchdog.hold_ms={hold:?}")).unwrap();
        apply_set(&mut v, &format!("pd.watchdog.damp_ms={:?}", hold + extra)).unwrap();
        let p: Pipeline = from_value(Path::new("pipe.toml"), v).unwrap();
        p.validate(Path::new("pipe.toml")).unwrap();
        prop_assert_eq!(p.pd.watchdog.hold_ms, hold);
        prop_assert_eq!(p.pd.watchdog.damp_ms, hold + extra);
    }
}
