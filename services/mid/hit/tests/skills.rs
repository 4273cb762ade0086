//! The skill models in config/skills: the tiny test skill loads and runs; every contract-mismatch
//! model is refused with a message naming what was expected and found; frames reach the input
//! tensor with exactly one copy after rendering.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]

use rt_hit::frames::frame_into_chw;
use rt_hit::skill::{OnnxSkill, Skill};
use shared_types::frame::{encoding, FrameHeader};
use shared_types::{Payload, RobotState};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

fn robot_joints() -> Vec<String> {
    let r: rt_common::config::RobotConfig = rt_common::config::load_toml(&root().join("config/robots/g1_29dof_holosoma.toml")).unwrap();
    r.joints
}

fn cams() -> Vec<String> {
    vec!["cam_left".into(), "cam_right".into()]
}

fn load(model: &str, cameras: &[String], wh: (u32, u32)) -> Result<OnnxSkill, String> {
    OnnxSkill::load("t", &root().join(model), 1, &robot_joints(), cameras, wh).map_err(|e| e.to_string())
}

#[test]
fn the_tiny_skill_loads_and_gives_finite_chunks_within_the_joint_range() {
    let mut s = load("config/skills/hit_tiny.onnx", &cams(), (320, 240)).expect("tiny skill");
    assert_eq!(s.contract.chunk, 50);
    assert_eq!(s.contract.cameras, cams());
    assert_eq!(s.contract.inputs.len(), 8, "the tiny skill takes every allowed input");
    let mut out = vec![0.0; s.chunk_values()];
    let mut st = RobotState::zeroed();
    st.imu_quat_wxyz = [1.0, 0.0, 0.0, 0.0];
    s.set_state(&st);
    s.run(&mut out).unwrap();
    let (q, cmd) = out.split_at(50 * 17);
    assert!(q.iter().all(|v| v.is_finite() && v.abs() < 3.2), "{:?}", &q[..17]);
    assert!(cmd.iter().all(|v| v.is_finite() && v.abs() < 2.0), "root commands {:?}", &cmd[..6]);
}

/// The contract: a learned skill that asks for privileged state (object poses) is refused by
/// name, as is a graph input the contract does not list, a model without the root command and an
/// old hit/1 model.
#[test]
fn a_learned_skill_asking_for_privileged_state_is_refused_by_name() {
    let e = load("config/skills/test/privileged_input.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("'object_poses'") && e.contains("privileged"), "{e}");
    let e = load("config/skills/test/unlisted_input.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("'qvel'") && e.contains("not listed"), "{e}");
    let e = load("config/skills/test/no_root_command.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("root_command"), "{e}");
    let e = load("config/skills/test/old_contract.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("hit/2") && e.contains("hit/1") && e.contains("re-export"), "{e}");
}

/// The runtime fills each input as the contract says: inputs_echo.onnx returns qpos of the action
/// joints as q_ref and (time_since_start, yaw_since_start, last_command yaw rate) as every command.
#[test]
fn each_input_reaches_the_model_as_the_contract_says() {
    let mut s = load("config/skills/test/inputs_echo.onnx", &cams(), (320, 240)).expect("echo skill");
    let rj = robot_joints();
    let mut st = RobotState::zeroed();
    st.imu_quat_wxyz = [1.0, 0.0, 0.0, 0.0];
    st.imu_gyro_rad_s = [0.0, 0.0, 0.5];
    for (i, q) in st.q_rad.iter_mut().enumerate().take(29) {
        *q = 0.01 * i as f64;
    }
    s.activate(None);
    // 1 s of 25 Hz steps from sim time 2 s, turning at 0.5 rad/s; the last one asks for a chunk.
    let mut out = vec![0.0; s.chunk_values()];
    for k in 0..=25u64 {
        st.header.sim_time_ns = 2_000_000_000 + k * 40_000_000;
        s.set_last_command([0.1, 0.0, 0.3]);
        let chunk = if k == 25 { Some(&mut out[..]) } else { None };
        s.step(50 + k, &st, None, chunk).unwrap();
    }
    let na = s.contract.action_joints.len();
    for (j, name) in s.contract.action_joints.iter().enumerate() {
        let r = rj.iter().position(|n| n == name).unwrap();
        assert!((out[49 * na + j] - st.q_rad[r]).abs() < 1e-6, "{name}: {} vs {}", out[49 * na + j], st.q_rad[r]);
    }
    let cmd = &out[50 * na..50 * na + 3];
    assert!((cmd[0] - 1.0).abs() < 1e-6, "time_since_start {}", cmd[0]);
    assert!((cmd[1] - 0.5).abs() < 1e-6, "yaw_since_start {}", cmd[1]);
    assert!((cmd[2] - 0.3).abs() < 1e-6, "last_command yaw rate {}", cmd[2]);
}

#[test]
fn wrong_camera_count_is_refused() {
    let e = load("config/skills/test/one_camera.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("camera count") && e.contains("expected 1") && e.contains("found 2"), "{e}");
}

#[test]
fn wrong_joint_count_is_refused() {
    let e = load("config/skills/test/wrong_joint_count.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("qpos") || e.contains("joint"), "{e}");
    eprintln!("{e}");
}

#[test]
fn missing_metadata_is_refused_with_how_to_fix() {
    let e = load("config/skills/test/no_metadata.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("g1rt.contract") && e.contains("scripts/hit/export.py"), "{e}");
}

#[test]
fn image_shape_disagreeing_with_the_contract_is_refused() {
    let e = load("config/skills/test/image_hw_mismatch.onnx", &cams(), (320, 240)).err().expect("refused");
    assert!(e.contains("'image'"), "{e}");
}

#[test]
fn cameras_of_another_size_than_the_model_are_refused() {
    let e = load("config/skills/hit_tiny.onnx", &cams(), (640, 480)).err().expect("refused");
    assert!(e.contains("image size") && e.contains("320×240") && e.contains("640×480"), "{e}");
}

/// The mapping of /proc/self/maps that holds `addr`.
fn mapping_of(addr: usize) -> String {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    for line in maps.lines() {
        let mut f = line.split_whitespace();
        let range = f.next().unwrap();
        let (a, b) = range.split_once('-').unwrap();
        let (a, b) = (usize::from_str_radix(a, 16).unwrap(), usize::from_str_radix(b, 16).unwrap());
        if (a..b).contains(&addr) {
            return line.split_whitespace().nth(5).unwrap_or("[anonymous]").to_string();
        }
    }
    "unmapped".into()
}

#[test]
fn frames_reach_the_input_tensor_with_exactly_one_copy() {
    let run = format!("hit-onecopy-{}", std::process::id());
    let node = rt_common::ipc::node(&run, "t").unwrap();
    let (w, h) = (320u32, 240u32);
    let n = (w * h * 3) as usize;
    let mut publ = rt_common::topics::CAMERA.publisher(&node, &run, 0, n, 1).unwrap();
    let mut sub = rt_common::topics::CAMERA.subscriber(&node, &run, 0, 2, n).unwrap();
    let mut hdr = FrameHeader {
        camera_id: 0,
        width_px: w,
        height_px: h,
        encoding: encoding::RGB8,
        stride_bytes: w * 3,
        data_bytes: n as u32,
        ..Default::default()
    };
    hdr.header.sim_time_ns = 40_000_000;
    // The "renderer" writes the pixels straight into the shared-memory loan.
    publ.send_with(hdr, |px| {
        for (i, b) in px.iter_mut().enumerate() {
            *b = (i * 7 % 251) as u8;
        }
    })
    .unwrap();
    let mut skill = load("config/skills/hit_tiny.onnx", &cams(), (w, h)).unwrap();
    let frame = sub.recv().unwrap().expect("a frame");
    // 1. The bytes the converter reads are the iceoryx2 sample in /dev/shm, not a copy on the heap.
    let src = frame.data().as_ptr() as usize;
    let map = mapping_of(src);
    assert!(map.starts_with("/dev/shm/"), "frame bytes at {src:#x} are in {map}, not in shared memory");
    // 2. The converter writes into the ONNX Runtime input tensor's own memory.
    let slot_ptr = skill.image_slot_mut(0).as_ptr() as usize;
    let tensor_ptr = skill.image_data().as_ptr() as usize;
    assert_eq!(slot_ptr, tensor_ptr, "camera slot 0 is the start of the image tensor");
    frame_into_chw(frame.header(), frame.data(), w, h, skill.image_slot_mut(0)).unwrap();
    // 3. And the values arrived: tensor = pixels / 255, channel-major.
    let t = skill.image_data();
    let plane = (w * h) as usize;
    for &(x, y, c) in &[(0usize, 0usize, 0usize), (17, 3, 1), (319, 239, 2)] {
        let byte = ((y * w as usize + x) * 3 + c) * 7 % 251;
        assert!((t[c * plane + y * w as usize + x] - byte as f32 / 255.0).abs() < 1e-7);
    }
    eprintln!("frame bytes in {map} → image tensor at {tensor_ptr:#x}: one copy (the conversion)");
    drop(frame);
    drop(sub);
    drop(publ);
    drop(node);
    rt_common::ipc::remove_namespace_if_unused(&run);
}

/// Arm gains come from any skill's config (a learned skill imitates an expert that ran with them),
/// mapped to robot joints by name; a half-given pair or a wrong count is refused by name.
#[test]
fn arm_gains_map_to_robot_joints_for_any_backend() {
    let rj = robot_joints();
    let toml =
        |extra: &str| -> rt_mid_config::SkillConfig { toml::from_str(&format!("name = \"pick\"\nmodel = \"x.onnx\"\n{extra}")).unwrap() };
    let sc = toml("arm_kp_nm_rad = [100.0, 100.0, 60.0, 100.0, 20.0, 20.0, 20.0]\narm_kd_nm_s_rad = [3.0, 3.0, 2.0, 3.0, 1.0, 1.0, 1.0]");
    let g = rt_hit::scripted::arm_gains(&sc, &rj).unwrap().unwrap();
    assert_eq!(g.len(), 14);
    let ls = rj.iter().position(|j| j == "left_shoulder_pitch_joint").unwrap();
    let re = rj.iter().position(|j| j == "right_elbow_joint").unwrap();
    assert_eq!(g[0], (ls, 100.0, 3.0));
    assert_eq!(g[10], (re, 100.0, 3.0));
    assert!(rt_hit::scripted::arm_gains(&toml(""), &rj).unwrap().is_none());
    let e = rt_hit::scripted::arm_gains(&toml("arm_kp_nm_rad = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]"), &rj).unwrap_err().to_string();
    assert!(e.contains("both"), "{e}");
    let e = rt_hit::scripted::arm_gains(&toml("arm_kp_nm_rad = [1.0]\narm_kd_nm_s_rad = [1.0]"), &rj).unwrap_err().to_string();
    assert!(e.contains("arm_kp_nm_rad has 1 values"), "{e}");
}
