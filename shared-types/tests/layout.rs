//! Golden test of the shared-memory contract: every payload's size, alignment, iceoryx2 type name and
//! each field's offset, size and type, against `tests/layout.golden`.
//!
//! Processes built at different times meet in shared memory, so a layout change must be visible to
//! them: the changed payload's iceoryx2 type name changes (`…v4` → `…v5`) and `LAYOUT_VERSION` goes up.
//! This test fails when a payload's layout differs from the golden file and either was not bumped.
//! After a bump, regenerate the file: `G1RT_BLESS_LAYOUT=1 cargo test -p shared-types --test layout`
//! (refused, and failing, while a changed payload is not bumped). A new payload type needs only its
//! own type name. Every field must be listed below: the `let T { a, b, … } = v;` pattern each entry
//! expands to does not compile when a field is added to a payload and not to this list.

use iceoryx2::prelude::ZeroCopySend;
use shared_types::frame::FrameHeader;
use shared_types::*;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One payload's layout as text lines (first line: the type, then one line per field).
macro_rules! layout {
    ($out:expr, $t:ident { $($f:ident),+ $(,)? }) => {{
        // SAFETY: every payload is repr(C) plain data (numbers and arrays of numbers), for which the
        // all-zero bit pattern is a valid value.
        let v: $t = unsafe { core::mem::zeroed() };
        // Exhaustive: a field missing from the list is a compile error here.
        #[allow(unused_variables, reason = "the pattern exists only to force the field list to be complete")]
        let $t { $($f),+ } = v;
        // SAFETY: type_name only returns the static string given in #[type_name].
        let type_name = unsafe { <$t as ZeroCopySend>::type_name() };
        let mut s = format!(
            "{} type_name={} size={} align={}\n",
            stringify!($t),
            type_name,
            core::mem::size_of::<$t>(),
            core::mem::align_of::<$t>()
        );
        $(
            let _ = writeln!(
                s,
                "  {} offset={} size={} type={}",
                stringify!($f),
                core::mem::offset_of!($t, $f),
                core::mem::size_of_val(&v.$f),
                std::any::type_name_of_val(&v.$f).replace("shared_types::frame::", "").replace("shared_types::", "")
            );
        )+
        $out.insert(stringify!($t).to_string(), (type_name.to_string(), s));
    }};
}

fn current() -> BTreeMap<String, (String, String)> {
    let mut m = BTreeMap::new();
    layout!(m, BodyPoses { header, n_bodies, model_bodies, pos_in_world_m, quat_wxyz });
    layout!(m, Header { seq, sim_time_ns, wall_time_ns, source_seq, source_wall_ns, layout_version, epoch });
    layout!(
        m,
        RobotState {
            header,
            n_joints,
            flags,
            q_rad,
            dq_rad_s,
            tau_est_nm,
            imu_quat_wxyz,
            imu_gyro_rad_s,
            imu_accel_m_s2,
            torso_quat_wxyz,
            torso_gyro_rad_s,
            base_pos_in_world_m,
            base_quat_wxyz_in_world,
            base_lin_vel_in_world_m_s,
            base_ang_vel_in_base_rad_s,
            wireless_remote,
        }
    );
    layout!(
        m,
        JointTargets {
            header,
            n_joints,
            flags,
            policy_slot,
            reserved,
            q_rad,
            dq_rad_s,
            kp_nm_rad,
            kd_nm_s_rad,
            tau_ff_nm,
            mask,
            default_q_rad
        }
    );
    layout!(
        m,
        MotorCommand {
            header,
            n_joints,
            mode,
            tau_nm,
            q_target_rad,
            dq_target_rad_s,
            kp_nm_rad,
            kd_nm_s_rad,
            targets_epoch,
            reserved,
            targets_seq,
            targets_source_seq,
            targets_source_wall_ns,
            targets_wall_ns,
        }
    );
    layout!(
        m,
        MotionGoal {
            header,
            vx_m_s,
            vy_m_s,
            yaw_rate_rad_s,
            n_joints,
            n_keypoints,
            q_ref_rad,
            dq_ref_rad_s,
            q_ref_mask,
            keypoints_in_base_m,
        }
    );
    layout!(
        m,
        PdStatus {
            header,
            stage,
            active_targets_epoch,
            ticks,
            deadline_misses,
            rejected_targets,
            target_age_ns,
            max_target_gap_ns,
            window_max_target_gap_ns,
            window_mark,
            window_max_tick_ns,
            window_max_wake_late_ns,
            fsm_state,
            fsm_transitions,
            active_policy,
            switch_phase,
        }
    );
    layout!(m, FsmEvent { header, request_id, accepted, from, to, cause, text_len, from_policy, to_policy, text });
    layout!(m, RobotInfo { header, n_joints, reserved, physics_dt_ns, joint_names, q_min_rad, q_max_rad, tau_max_nm, q_init_rad });
    layout!(m, ServiceStatus { header, kind, state, pid, instance, counter });
    layout!(m, CtlRequest { header, request_id, kind, text_len, args, service, text });
    layout!(m, CtlResponse { header, request_id, ok, len, json });
    layout!(m, Control { header, kind, target_kind, arg_epoch, reserved, args });
    layout!(m, RecorderAck { header, taken_through_seq });
    layout!(m, TaskAck { header, decided_through_seq });
    layout!(m, LogLine { header, kind, level, len, reserved, text });
    layout!(
        m,
        ObjectStates {
            header,
            n_objects,
            n_pairs,
            names,
            pos_in_world_m,
            quat_wxyz,
            lin_vel_in_world_m_s,
            half_extents_m,
            pair_names,
            contact_force_n,
            geom_offset_m,
            contact_count,
        }
    );
    layout!(m, JointGains { header, n_joints, reserved, kp_nm_rad, kd_nm_s_rad, mask });
    layout!(m, FrameHeader { header, camera_id, width_px, height_px, encoding, stride_bytes, data_bytes });
    m
}

fn render(version: u32, m: &BTreeMap<String, (String, String)>) -> String {
    let mut s = format!("# Generated by shared-types/tests/layout.rs; see its doc comment before editing.\nlayout_version = {version}\n");
    for (_, text) in m.values() {
        s.push_str(text);
    }
    s
}

/// Parses the golden file: its layout version and each type's (type name, text block).
fn parse(text: &str) -> (u32, BTreeMap<String, (String, String)>) {
    let mut version = 0;
    let mut m: BTreeMap<String, (String, String)> = BTreeMap::new();
    let mut cur: Option<String> = None;
    for line in text.lines() {
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        if let Some(v) = line.strip_prefix("layout_version = ") {
            version = v.trim().parse().expect("layout_version in the golden file is a number");
        } else if let Some(field) = line.strip_prefix("  ") {
            let t = cur.as_ref().expect("a field line follows a type line");
            let e = m.get_mut(t).expect("type entry");
            e.1.push_str(&format!("  {field}\n"));
        } else {
            let name = line.split(' ').next().unwrap_or_default().to_string();
            let type_name = line.split("type_name=").nth(1).and_then(|r| r.split(' ').next()).unwrap_or_default().to_string();
            m.insert(name.clone(), (type_name, format!("{line}\n")));
            cur = Some(name);
        }
    }
    (version, m)
}

/// What is wrong with `now` against `golden` (empty: consistent, maybe needing a re-bless).
fn unbumped_changes(
    golden_version: u32,
    golden: &BTreeMap<String, (String, String)>,
    now: &BTreeMap<String, (String, String)>,
) -> Vec<String> {
    let mut problems = Vec::new();
    for (name, (type_name, text)) in now {
        match golden.get(name) {
            Some((g_type_name, g_text)) if g_text != text => {
                if g_type_name == type_name {
                    problems.push(format!("{name}: layout changed but its type name is still {type_name} (bump its .vN)"));
                }
                if LAYOUT_VERSION <= golden_version {
                    problems
                        .push(format!("{name}: layout changed but LAYOUT_VERSION is still {LAYOUT_VERSION} (golden: {golden_version})"));
                }
            }
            _ => {}
        }
    }
    for name in golden.keys().filter(|n| !now.contains_key(*n)) {
        if LAYOUT_VERSION <= golden_version {
            problems.push(format!("{name}: payload removed but LAYOUT_VERSION is still {LAYOUT_VERSION}"));
        }
    }
    problems
}

#[test]
fn payload_layouts_match_the_golden_file_or_were_bumped() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/layout.golden");
    let now = current();
    let golden_text = std::fs::read_to_string(&path).unwrap_or_default();
    let (golden_version, golden) = parse(&golden_text);
    let problems = unbumped_changes(golden_version, &golden, &now);
    let rendered = render(LAYOUT_VERSION, &now);
    let bless = std::env::var_os("G1RT_BLESS_LAYOUT").is_some();
    assert!(
        problems.is_empty(),
        "payload layout changed without a version bump:\n  {}\n(bump the changed payload's #[type_name] .vN and shared_types::LAYOUT_VERSION, then \
         G1RT_BLESS_LAYOUT=1 cargo test -p shared-types --test layout)",
        problems.join("\n  ")
    );
    if bless {
        std::fs::write(&path, &rendered).expect("write tests/layout.golden");
        return;
    }
    assert_eq!(
        golden_text, rendered,
        "the layout was bumped but tests/layout.golden is stale: G1RT_BLESS_LAYOUT=1 cargo test -p shared-types --test layout"
    );
}

#[test]
fn an_unbumped_field_addition_is_caught() {
    // The check itself, on a synthetic change: PdStatus gains a field, same type name.
    let now = current();
    let mut changed = now.clone();
    let e = changed.get_mut("PdStatus").expect("PdStatus");
    e.1.push_str("  new_field offset=120 size=8 type=u64\n");
    let problems = unbumped_changes(LAYOUT_VERSION, &now, &changed);
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(problems[0].contains("PdStatus") && problems[0].contains("type name"), "{problems:?}");
    assert!(problems[1].contains("LAYOUT_VERSION"), "{problems:?}");
    // A new payload with its own type name needs no bump.
    let mut added = now.clone();
    added.insert("NewPayload".into(), ("g1rt.NewPayload.v1".into(), "NewPayload type_name=g1rt.NewPayload.v1 size=8 align=8\n".into()));
    assert!(unbumped_changes(LAYOUT_VERSION, &now, &added).is_empty());
}
