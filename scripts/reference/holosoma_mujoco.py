#!/usr/bin/env python3
"""Single-process reference for holosoma's G1 29-DoF policies in MuJoCo (reference/policies.md B and C).

Mirrors holosoma_inference 0.1.3 (policies/base.py, locomotion.py, wbt.py; its quaternion helpers are imported
from holosoma_inference.utils.math.quat) without its SDK/DDS plumbing:

  loco:  stand 5 s (command 0), then vx 0.5 m/s for 10 s
  dance: replay the clip embedded in the WBT ONNX for 10 s (reference fed back from the previous step's outputs)

Sim: holosoma's scene_g1_29dof_wbt_plane.xml with timestep 0.005 s, pelvis at z 0.76 in the default pose; PD at
every physics step (kp/kd from the ONNX metadata, dq* = 0), torque clamped to the joints' actuatorfrcrange;
policy every 4 physics steps, on the state before the step (n % 4 == 0, including n = 0), like the runtime's
tick protocol with run_at_start = true.

Holosoma reads the IMU (pelvis site, aligned with the pelvis body) for base_quat / base_ang_vel; here they are
qpos[3:7] / qvel[3:6], which equal the IMU's framequat / gyro for that site but are current (MuJoCo's sensordata
after mj_step lags by one step). The WBT's reference body is torso_link (holosoma: pinocchio FK from the URDF;
here MuJoCo's xquat after mj_kinematics).

  --golden FILE  dump the first --golden-ticks policy ticks (state inputs, obs, raw action, target); the checked-in
                 loco golden uses --stand-s 1 so that its 100 ticks cover standing (phase held at π), the phase reset
                 when the command starts, and walking
Last stdout line: JSON figures.
"""
import time

T_PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
from holosoma_inference.utils.math.quat import (  # noqa: E402
    matrix_from_quat,
    quat_mul,
    quat_rotate_inverse,
    quat_to_rpy,
    rpy_to_quat,
    subtract_frame_transforms,
    xyzw_to_wxyz,
)

DEFAULT = np.array(
    [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0, -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, 0.0, 0.0, 0.0,
     0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0, 0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
)
# holosoma_inference config_values/observation.py
LOCO_TERMS = ["base_ang_vel", "projected_gravity", "command_lin_vel", "command_ang_vel", "dof_pos", "dof_vel",
              "actions", "sin_phase", "cos_phase"]
LOCO_SCALES = {"base_ang_vel": 0.25, "projected_gravity": 1.0, "command_lin_vel": 1.0, "command_ang_vel": 1.0,
               "dof_pos": 1.0, "dof_vel": 0.05, "actions": 1.0, "sin_phase": 1.0, "cos_phase": 1.0}
WBT_TERMS = ["motion_command", "motion_ref_ori_b", "base_ang_vel", "dof_pos", "dof_vel", "actions"]
# config_values/robot.py G1_29DOF_PER_JOINT_ACTION_SCALE (0.25 * effort / kp)
WBT_ACTION_SCALE = np.array([
    0.547546465219, 0.350661466378, 0.547546465219, 0.350661466378, 0.438577313919, 0.438577313919,
    0.547546465219, 0.350661466378, 0.547546465219, 0.350661466378, 0.438577313919, 0.438577313919,
    0.547546465219, 0.438577313919, 0.438577313919, 0.438577313919, 0.438577313919, 0.438577313919,
    0.438577313919, 0.438577313919, 0.074500870329, 0.074500870329, 0.438577313919, 0.438577313919,
    0.438577313919, 0.438577313919, 0.438577313919, 0.074500870329, 0.074500870329])


def quat_yaw(q_wxyz):
    return float(quat_to_rpy(q_wxyz.reshape(-1, 4)[0])[2])


def remove_yaw_offset(q_wxyz, yaw):
    if abs(yaw) < 1e-6:
        return q_wxyz
    return quat_mul(rpy_to_quat((0.0, 0.0, -yaw)).reshape(1, 4), q_wxyz)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["loco", "dance"])
    ap.add_argument("--xml", default="build/assets/holosoma_g1/scenes/scene_g1_29dof_wbt_plane.xml")
    ap.add_argument("--model", default=None)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--golden", default=None)
    ap.add_argument("--golden-ticks", type=int, default=100)
    ap.add_argument("--static", action="store_true", help="dance: static default-pose reference instead of the clip")
    ap.add_argument("--stand-s", type=float, default=5.0, help="loco: seconds of zero command before vx 0.5")
    args = ap.parse_args()
    loco = args.mode == "loco"
    model = args.model or (
        "build/assets/holosoma_models/loco/g1_29dof/ppo_g1_29dof.onnx" if loco
        else "build/assets/holosoma_models/wbt/ppo_g1_29dof_dancing.onnx")
    duration = args.duration or (15.0 if loco else 10.0)

    dt, decimation = 0.005, 4
    m = mujoco.MjModel.from_xml_path(args.xml)
    m.opt.timestep = dt
    d = mujoco.MjData(m)
    d.qpos[0:3] = [0.0, 0.0, 0.76]
    d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    d.qpos[7:] = DEFAULT
    mujoco.mj_forward(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    frc = np.array([m.jnt_actfrcrange[m.actuator_trnid[i, 0]] for i in range(m.nu)])

    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    meta = {k: json.loads(v) for k, v in sess.get_modelmeta().custom_metadata_map.items() if k in ("kp", "kd", "dof_names")}
    kp, kd = np.array(meta["kp"]), np.array(meta["kd"])
    assert meta["dof_names"] == [m.actuator(i).name for i in range(m.nu)], "MJCF actuator order differs from dof_names"
    n = 29

    terms = sorted(LOCO_TERMS if loco else WBT_TERMS)  # holosoma: alphabetical order of term names
    last_action = np.zeros((1, n), dtype=np.float32)
    target = DEFAULT.copy()
    # loco: phase state (base.py _init_phase_components + _handle_start_policy)
    phase = np.array([[0.0, np.pi]])
    phase_dt = 2 * np.pi / (50 * 1.0)
    is_standing = False
    # wbt: motion state (wbt.py setup_policy, _handle_start_policy)
    if not loco:
        out0 = sess.run(["joint_pos", "joint_vel", "ref_quat_xyzw"],
                        {"obs": np.zeros((1, 154), dtype=np.float32), "time_step": np.zeros((1, 1), dtype=np.float32)})
        motion_command = np.concatenate(out0[0:2], axis=1)
        ref_quat_xyzw = out0[2]
        motion_yaw_offset = quat_yaw(xyzw_to_wxyz(ref_quat_xyzw))
        robot_yaw_offset = None
        timestep = 0

    def command_at(t):
        return np.array([0.5, 0.0, 0.0]) if (loco and t >= args.stand_s - 1e-12) else np.zeros(3)

    golden, qerr, qerr_next, z_min = [], [], [], float("inf")
    pos_t5 = None
    n_steps = int(round(duration / dt))
    t_loop = time.perf_counter()
    for step in range(n_steps):
        if step % decimation == 0:
            t = step * dt
            cmd = command_at(t)
            q, dq = d.qpos[7:].copy(), d.qvel[6:].copy()
            base_quat = d.qpos[3:7].reshape(1, 4).copy()
            gyro = d.qvel[3:6].reshape(1, 3).copy()
            mujoco.mj_kinematics(m, d)
            torso_quat = d.xquat[torso].reshape(1, 4).copy()
            cur = {
                "actions": last_action,
                "base_ang_vel": gyro,
                "dof_pos": (q - DEFAULT).reshape(1, -1),
                "dof_vel": dq.reshape(1, -1),
            }
            if loco:
                # LocomotionPolicy.update_phase_time (run() calls it before policy_action)
                phase = np.fmod(phase + phase_dt + np.pi, 2 * np.pi) - np.pi
                if np.linalg.norm(cmd[:2]) < 0.01 and abs(cmd[2]) < 0.01:
                    phase[0, :] = np.pi * np.ones(2)
                    is_standing = True
                elif is_standing:
                    phase = np.array([[0.0, np.pi]])
                    is_standing = False
                cur["projected_gravity"] = quat_rotate_inverse(base_quat, np.array([[0.0, 0.0, -1.0]]))
                cur["command_lin_vel"] = cmd[None, :2]
                cur["command_ang_vel"] = cmd[None, 2:3]
                cur["sin_phase"] = np.array([np.sin(phase[0, :])])
                cur["cos_phase"] = np.array([np.cos(phase[0, :])])
                scales = LOCO_SCALES
            else:
                if robot_yaw_offset is None:  # captured when the policy starts
                    robot_yaw_offset = quat_yaw(torso_quat)
                    if args.static:  # reference = default pose, zero velocity, the robot's initial orientation
                        motion_command = np.concatenate([DEFAULT, np.zeros(n)])[None, :].astype(np.float32)
                        ref_quat_xyzw = np.concatenate([torso_quat[:, 1:], torso_quat[:, :1]], axis=1)
                        motion_yaw_offset = robot_yaw_offset
                motion_ref_ori = remove_yaw_offset(xyzw_to_wxyz(ref_quat_xyzw), motion_yaw_offset)
                robot_ref_ori = remove_yaw_offset(torso_quat, robot_yaw_offset)
                ori_b = matrix_from_quat(subtract_frame_transforms(robot_ref_ori, motion_ref_ori))
                cur["motion_command"] = motion_command
                cur["motion_ref_ori_b"] = ori_b[..., :2].reshape(1, -1)
                scales = {k: 1.0 for k in terms}
                q_ref_obs = motion_command[0, :n].astype(np.float64)
                qerr.append(float(np.mean(np.abs(q - q_ref_obs))))
            obs = np.concatenate([(cur[k] * scales[k]).astype(np.float32) for k in terms], axis=1)
            if loco:
                action = sess.run(["action"], {"actor_obs": obs})[0]
                action = np.clip(action, -100, 100)
                scaled = action * 0.25
            else:
                out = sess.run(["actions", "joint_pos", "joint_vel", "ref_quat_xyzw"],
                               {"obs": obs, "time_step": np.array([[timestep]], dtype=np.float32)})
                action = np.clip(out[0], -100, 100)
                if not args.static:
                    motion_command = np.concatenate(out[1:3], axis=1)
                    ref_quat_xyzw = out[3]
                    qerr_next.append(float(np.mean(np.abs(q - out[1][0].astype(np.float64)))))
                    timestep += 1
                scaled = action * WBT_ACTION_SCALE
            last_action = action.copy()
            target = (scaled + DEFAULT)[0]
            if args.golden and len(golden) < args.golden_ticks:
                golden.append({
                    "seq": step, "sim_time_ns": step * 5_000_000, "q": q.tolist(), "dq": dq.tolist(),
                    "imu_quat_wxyz": base_quat[0].tolist(), "imu_gyro": gyro[0].tolist(),
                    "torso_quat_wxyz": torso_quat[0].tolist(), "command": cmd.tolist(),
                    "obs": obs[0].astype(np.float64).tolist(), "action": action[0].astype(np.float64).tolist(),
                    "target": target.astype(np.float64).tolist(),
                })
        tau = np.clip(kp * (target - d.qpos[7:]) + kd * (0.0 - d.qvel[6:]), frc[:, 0], frc[:, 1])
        d.ctrl[:] = tau
        mujoco.mj_step(m, d)
        z_min = min(z_min, float(d.qpos[2]))
        if step + 1 == int(round(5.0 / dt)):
            pos_t5 = d.qpos[0:3].copy()
    wall_loop = time.perf_counter() - t_loop

    if args.golden:
        with open(args.golden, "w") as f:
            json.dump({
                "policy": f"config/policies/holosoma_g1_29dof_{'loco' if loco else 'dance'}{'_static' if args.static else ''}.toml",
                "physics_dt_ns": 5_000_000, "decimation": decimation, "run_at_start": True,
                "joint_names": [m.actuator(i).name for i in range(m.nu)], "ticks": golden,
            }, f, separators=(",", ":"))
    res = {
        "mode": args.mode,
        "wall_loop_s": round(wall_loop, 3),
        "wall_total_s": round(time.perf_counter() - T_PROCESS_START, 3),
        "sim_s": duration,
        "base_xy_disp_m": round(float(np.linalg.norm(d.qpos[0:2])), 4),
        "min_base_z": round(z_min, 4),
        "fell": bool(z_min < 0.5),
        "base_pos_t5": [round(v, 4) for v in pos_t5.tolist()] if pos_t5 is not None else None,
        "base_pos_end": [round(v, 4) for v in d.qpos[0:3].tolist()],
    }
    if loco and pos_t5 is not None and args.stand_s == 5.0:
        res["walked_after_t5_m"] = round(float(np.linalg.norm(d.qpos[0:2] - pos_t5[0:2])), 4)
    if not loco:
        res["q_ref_err_mean_rad"] = round(float(np.mean(qerr)), 4)
        if qerr_next:
            res["q_ref_err_mean_vs_output_rad"] = round(float(np.mean(qerr_next)), 4)
        res["reference"] = "default_pose" if args.static else "clip"
    print(json.dumps(res))


if __name__ == "__main__":
    main()
