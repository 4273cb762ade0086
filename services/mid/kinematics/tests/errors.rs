//! Errors name what is wrong: the file (and line), the element and its name, the attribute and its value.
#![allow(clippy::unwrap_used, reason = "integration test: a failed unwrap is the test's failure, reported with its location")]
mod common;
use common::{robot, G1_29DOF};
use rt_kinematics::{JointMap, KeypointSet, KinError, Model, Poses};
use std::path::PathBuf;

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rt-kinematics-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn err(name: &str, text: &str) -> String {
    let p = write(name, text);
    let e = Model::from_mjcf(&p).unwrap_err();
    let s = e.to_string();
    assert!(s.contains(name), "error does not name the file: {s}");
    s
}

#[test]
fn unknown_joint_name() {
    let model = Model::from_mjcf(robot(G1_29DOF).0).unwrap();
    let e = JointMap::new(&model, &["left_hip_pitch_joint", "left_knee"]).unwrap_err();
    assert!(matches!(&e, KinError::UnknownJoint { name, .. } if name == "left_knee"));
    let s = e.to_string();
    assert!(s.contains("unknown joint 'left_knee'") && s.contains("left_knee_joint") && s.contains("scene_g1_29dof_wbt_plane.xml"), "{s}");
    let e = JointMap::new(&model, &["left_knee_joint", "left_knee_joint"]).unwrap_err();
    assert!(e.to_string().contains("'left_knee_joint' is listed twice"), "{e}");
    let e = JointMap::new(&model, &["floating_base_joint"]).unwrap_err();
    assert!(e.to_string().contains("free joint"), "{e}");
    let e = KeypointSet::new(&model, &["pelvis", "left_hand"]).unwrap_err();
    assert!(e.to_string().contains("unknown body or site 'left_hand'"), "{e}");
    let map = JointMap::new(&model, &["left_knee_joint"]).unwrap();
    let mut qpos = model.qpos0().to_vec();
    let e = map.write_qpos(&[0.1, 0.2], &mut qpos).unwrap_err();
    assert!(e.to_string().contains("has 2 values, expected 1"), "{e}");
}

#[test]
fn fk_checks_lengths() {
    let model = Model::from_mjcf(robot(G1_29DOF).0).unwrap();
    let mut poses = Poses::new(&model);
    let e = model.fk(&[0.0; 5], &mut poses).unwrap_err();
    assert_eq!(e.to_string(), "qpos has 5 values, expected 36");
}

#[test]
fn missing_files() {
    let e = Model::from_mjcf("/nonexistent/robot.xml").unwrap_err();
    assert!(matches!(e, KinError::Io { .. }) && e.to_string().contains("/nonexistent/robot.xml"), "{e}");
    let s = err("includes_missing.xml", r#"<mujoco><include file="parts/nothere.xml"/><worldbody/></mujoco>"#);
    assert!(s.contains("parts/nothere.xml") && s.contains("included from") && s.contains("includes_missing.xml:1"), "{s}");
}

#[test]
fn unsupported_constructs() {
    let s = err("fusestatic.xml", r#"<mujoco><compiler fusestatic="true"/><worldbody/></mujoco>"#);
    assert!(s.contains("<compiler>") && s.contains("fusestatic=\"true\"") && s.contains("not supported"), "{s}");
    let s = err(
        "align.xml",
        "<mujoco>\n<worldbody>\n<body name=\"b\">\n<freejoint name=\"root\" align=\"true\"/>\n</body>\n</worldbody>\n</mujoco>",
    );
    assert!(s.contains("align.xml:4") && s.contains("<freejoint name=\"root\">") && s.contains("align=\"true\""), "{s}");
    let s = err("replicate.xml", r#"<mujoco><worldbody><replicate count="3"/></worldbody></mujoco>"#);
    assert!(s.contains("<replicate>") && s.contains("not supported"), "{s}");
    let s = err("fromto.xml", r#"<mujoco><worldbody><body name="b"><site name="s" fromto="0 0 0 1 0 0"/></body></worldbody></mujoco>"#);
    assert!(s.contains("<site name=\"s\">") && s.contains("fromto"), "{s}");
}

#[test]
fn bad_attributes() {
    let s = err("type.xml", r#"<mujoco><worldbody><body name="b"><joint name="j" type="screw"/></body></worldbody></mujoco>"#);
    assert!(s.contains("<joint name=\"j\">") && s.contains("type=\"screw\"") && s.contains("hinge, slide, ball or free"), "{s}");
    let s = err("pos.xml", r#"<mujoco><worldbody><body name="thigh" pos="0 0.1"/></worldbody></mujoco>"#);
    assert!(s.contains("<body name=\"thigh\">") && s.contains("pos=\"0 0.1\"") && s.contains("expected 3 numbers, found 2"), "{s}");
    let s = err("quat.xml", r#"<mujoco><worldbody><body name="b" quat="1 0 x 0"/></worldbody></mujoco>"#);
    assert!(s.contains("'x' is not a number"), "{s}");
    let s = err("angle.xml", r#"<mujoco><compiler angle="grad"/><worldbody/></mujoco>"#);
    assert!(s.contains("angle=\"grad\"") && s.contains("degree or radian"), "{s}");
    let s = err("class.xml", r#"<mujoco><worldbody><body name="b"><joint name="j" class="knee"/></body></worldbody></mujoco>"#);
    assert!(s.contains("class=\"knee\"") && s.contains("no <default> class"), "{s}");
    let s = err("twice.xml", r#"<mujoco><worldbody><body name="b" quat="1 0 0 0" euler="0 0 1"/></worldbody></mujoco>"#);
    assert!(s.contains("more than one orientation (quat, euler)"), "{s}");
    let s = err("dup.xml", r#"<mujoco><worldbody><body name="b"/><body name="b"/></worldbody></mujoco>"#);
    assert!(s.contains("repeated body name 'b'"), "{s}");
    let s = err("xml.xml", r#"<mujoco><worldbody></mujoco>"#);
    assert!(s.contains("not well-formed XML"), "{s}");
}
