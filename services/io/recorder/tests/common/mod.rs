//! Helpers shared by the recorder's tests: made-up payloads and scratch folders.
#![allow(dead_code, reason = "each test binary that includes this module uses only some of the helpers")]
#![allow(clippy::unwrap_used, reason = "test helpers: a failed unwrap fails the calling test with its location")]

use shared_types::{name_to_bytes, state_flags, MotorCommand, Payload, RobotInfo, RobotState};
use std::path::PathBuf;

pub const N_JOINTS: usize = 29;
pub const DT_NS: u64 = 5_000_000;
pub const DECIMATION: u64 = 4;

/// A fresh scratch folder.
pub fn scratch(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    let d = std::env::temp_dir().join(format!("rt-recorder-test-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Removes a scratch folder unless `RT_RECORDER_KEEP` is set (then prints where it is).
pub fn cleanup(dir: &std::path::Path) {
    if std::env::var_os("RT_RECORDER_KEEP").is_some() {
        eprintln!("kept {}", dir.display());
    } else {
        std::fs::remove_dir_all(dir).ok();
    }
}

/// Removes the 16-byte iceoryx2 global management segment a finished test namespace leaves in /dev/shm.
pub fn remove_namespace_shm(run_id: &str) {
    let prefix = format!("g1rt_{}_", rt_common::ipc::sanitize(run_id));
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(e.path()).ok();
            }
        }
    }
}

pub fn joint_name(i: usize) -> String {
    format!("j{i:02}_joint")
}

pub fn robot_info() -> RobotInfo {
    let mut info = RobotInfo::zeroed();
    info.n_joints = N_JOINTS as u32;
    info.physics_dt_ns = DT_NS;
    for i in 0..N_JOINTS {
        info.joint_names[i] = name_to_bytes(&joint_name(i)).unwrap();
    }
    info
}

/// State `n`: values that encode `n` so a reader can check every field.
pub fn state(n: u64, last: u64) -> RobotState {
    let mut s = RobotState::zeroed();
    s.header.seq = n;
    s.header.sim_time_ns = n * DT_NS;
    s.header.wall_time_ns = rt_common::time::monotonic_ns();
    s.n_joints = N_JOINTS as u32;
    s.flags = state_flags::PD_TICK | state_flags::SIMULATED | state_flags::LOCKSTEP;
    if n % DECIMATION == 0 {
        s.flags |= state_flags::POLICY_TICK;
    }
    if n == last {
        s.flags |= state_flags::END;
    }
    for i in 0..N_JOINTS {
        s.q_rad[i] = n as f64 * 1e-3 + i as f64;
        s.dq_rad_s[i] = -(i as f64);
        s.tau_est_nm[i] = 0.5 * i as f64;
    }
    let t = n as f64 * 0.01;
    s.base_pos_in_world_m = [t, 2.0 * t, 0.793 + 1e-17 * n as f64];
    // A unit quaternion with distinct w, x, y, z.
    let (w, x, y, z) = (0.9f64, 0.1 + t * 1e-3, -0.2, 0.3);
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    s.base_quat_wxyz_in_world = [w / norm, x / norm, y / norm, z / norm];
    s
}

pub fn command(n: u64) -> MotorCommand {
    let mut c = MotorCommand::zeroed();
    c.header.seq = n;
    c.header.source_seq = n;
    c.header.sim_time_ns = n * DT_NS;
    c.header.wall_time_ns = rt_common::time::monotonic_ns();
    c.n_joints = N_JOINTS as u32;
    for i in 0..N_JOINTS {
        c.tau_nm[i] = n as f64 + 0.01 * i as f64;
    }
    c
}

pub const MIN_PIPELINE: &str = r#"
name = "rectest"
duration_s = 1.0
mode = "lockstep"
[sim]
robot = "r.toml"
timestep_s = 0.005
[pd]
[tracker]
policy = "p.toml"
decimation = 4
[recorder]
flush_ms = 50
"#;
