#!/usr/bin/env python3
"""Reference loop: unitree_rl_gym deploy/deploy_mujoco/deploy_mujoco.py for the pretrained G1 walking policy.

A faithful copy of the upstream loop (as specified in ../shared/policies/README.md), with the TorchScript
policy replaced by the ONNX export whose LSTM state is explicit (h/c fed back), no viewer, a fixed number of
physics steps instead of a wall-clock duration, and optional dumps:

  --out FILE      base pose trajectory: one row per physics step [t, x, y, z, qw, qx, qy, qz] (JSON)
  --golden FILE   the first N policy ticks (state inputs, obs, raw action, target) for the Rust golden test

The last stdout line is a JSON object with the figures (wall_loop_s excludes imports and model loading).

Run from the repository root: .venv/bin/python scripts/reference/deploy_mujoco_rlgym.py
"""
import time

T_PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402


def get_gravity_orientation(quaternion):
    # Upstream deploy_mujoco.py, verbatim.
    qw = quaternion[0]
    qx = quaternion[1]
    qy = quaternion[2]
    qz = quaternion[3]

    gravity_orientation = np.zeros(3)

    gravity_orientation[0] = 2 * (-qz * qx + qw * qy)
    gravity_orientation[1] = -2 * (qz * qy + qw * qx)
    gravity_orientation[2] = 1 - 2 * (qw * qw + qz * qz)

    return gravity_orientation


def pd_control(target_q, q, kp, target_dq, dq, kd):
    """Calculates torques from position commands"""
    return (target_q - q) * kp + (target_dq - dq) * kd


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--xml", default="../shared/assets/unitree_g1/scene.xml")
    ap.add_argument("--policy", default="../shared/policies/g1_walk_lstm.onnx")
    ap.add_argument("--duration", type=float, default=20.0, help="sim seconds")
    ap.add_argument("--cmd", type=float, nargs=3, default=[0.5, 0.0, 0.0])
    ap.add_argument("--out", default=None)
    ap.add_argument("--golden", default=None)
    ap.add_argument("--golden-ticks", type=int, default=100)
    args = ap.parse_args()

    # deploy/deploy_mujoco/configs/g1.yaml
    simulation_dt = 0.002
    control_decimation = 10
    kps = np.array([100, 100, 100, 150, 40, 40, 100, 100, 100, 150, 40, 40], dtype=np.float32)
    kds = np.array([2, 2, 2, 4, 2, 2, 2, 2, 2, 4, 2, 2], dtype=np.float32)
    default_angles = np.array([-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0], dtype=np.float32)
    ang_vel_scale = 0.25
    dof_pos_scale = 1.0
    dof_vel_scale = 0.05
    action_scale = 0.25
    cmd_scale = np.array([2.0, 2.0, 0.25], dtype=np.float32)
    num_actions = 12
    num_obs = 47
    cmd = np.array(args.cmd, dtype=np.float32)

    # define context variables
    action = np.zeros(num_actions, dtype=np.float32)
    target_dof_pos = default_angles.copy()
    obs = np.zeros(num_obs, dtype=np.float32)

    counter = 0

    # Load robot model
    m = mujoco.MjModel.from_xml_path(args.xml)
    d = mujoco.MjData(m)
    m.opt.timestep = simulation_dt

    # load policy (ONNX export of motion.pt with explicit LSTM state)
    sess = ort.InferenceSession(args.policy, providers=["CPUExecutionProvider"])
    h = np.zeros((1, 1, 64), dtype=np.float32)
    c = np.zeros((1, 1, 64), dtype=np.float32)

    n_steps = int(round(args.duration / simulation_dt))
    traj = [] if args.out else None
    golden = []
    min_z = float("inf")
    pos_t5 = None

    def golden_row(n, obs_vec, act, target):
        return {
            "seq": n,
            "sim_time_ns": n * 2_000_000,
            "q": d.qpos[7:].tolist(),
            "dq": d.qvel[6:].tolist(),
            "imu_quat_wxyz": d.qpos[3:7].tolist(),
            "imu_gyro": d.qvel[3:6].tolist(),
            "torso_quat_wxyz": d.qpos[3:7].tolist(),
            "command": cmd.astype(np.float64).tolist(),
            "obs": None if obs_vec is None else obs_vec.astype(np.float64).tolist(),
            "action": None if act is None else act.astype(np.float64).tolist(),
            "target": target.astype(np.float64).tolist(),
        }

    if args.golden:
        # State S_0: upstream runs no policy here; target = default.
        golden.append(golden_row(0, None, None, target_dof_pos))

    t_loop = time.perf_counter()
    while counter < n_steps:
        tau = pd_control(target_dof_pos, d.qpos[7:], kps, np.zeros_like(kds), d.qvel[6:], kds)
        d.ctrl[:] = tau
        # mj_step can be replaced with code that also evaluates
        # a policy and applies a control signal before stepping the physics.
        mujoco.mj_step(m, d)

        counter += 1
        if counter % control_decimation == 0:
            # create observation
            qj = d.qpos[7:]
            dqj = d.qvel[6:]
            quat = d.qpos[3:7]
            omega = d.qvel[3:6]

            qj = (qj - default_angles) * dof_pos_scale
            dqj = dqj * dof_vel_scale
            gravity_orientation = get_gravity_orientation(quat)
            omega = omega * ang_vel_scale

            period = 0.8
            count = counter * simulation_dt
            phase = count % period / period
            sin_phase = np.sin(2 * np.pi * phase)
            cos_phase = np.cos(2 * np.pi * phase)

            obs[:3] = omega
            obs[3:6] = gravity_orientation
            obs[6:9] = cmd * cmd_scale
            obs[9 : 9 + num_actions] = qj
            obs[9 + num_actions : 9 + 2 * num_actions] = dqj
            obs[9 + 2 * num_actions : 9 + 3 * num_actions] = action
            obs[9 + 3 * num_actions : 9 + 3 * num_actions + 2] = np.array([sin_phase, cos_phase])
            obs_tensor = obs.reshape(1, -1)
            # policy inference
            out = sess.run(["actions", "h_out", "c_out"], {"obs": obs_tensor, "h_in": h, "c_in": c})
            action = out[0].squeeze()
            h, c = out[1], out[2]
            # transform action to target_dof_pos
            target_dof_pos = action * action_scale + default_angles

            if args.golden and len(golden) < args.golden_ticks:
                golden.append(golden_row(counter, obs.copy(), action.copy(), target_dof_pos))

        z = float(d.qpos[2])
        min_z = min(min_z, z)
        if traj is not None:
            traj.append([counter * simulation_dt] + d.qpos[0:7].tolist())
        if counter == int(round(5.0 / simulation_dt)):
            pos_t5 = d.qpos[0:3].tolist()
    wall_loop = time.perf_counter() - t_loop

    if args.out:
        with open(args.out, "w") as f:
            json.dump({"columns": ["t_s", "x", "y", "z", "qw", "qx", "qy", "qz"], "rows": traj}, f)
    if args.golden:
        with open(args.golden, "w") as f:
            json.dump(
                {
                    "policy": "config/policies/unitree_rlgym_g1_walk.toml",
                    "physics_dt_ns": 2_000_000,
                    "decimation": control_decimation,
                    "run_at_start": False,
                    "joint_names": [m.actuator(i).name for i in range(m.nu)],
                    "ticks": golden,
                },
                f,
                separators=(",", ":"),
            )

    init_xy = np.array([0.0, 0.0])
    res = {
        "wall_loop_s": round(wall_loop, 3),
        "wall_total_s": round(time.perf_counter() - T_PROCESS_START, 3),
        "sim_s": n_steps * simulation_dt,
        "base_xy_disp_m": round(float(np.linalg.norm(d.qpos[0:2] - init_xy)), 4),
        "min_base_z": round(min_z, 4),
        "base_pos_t5": [round(v, 4) for v in pos_t5] if pos_t5 else None,
        "base_pos_t20": [round(v, 4) for v in d.qpos[0:3].tolist()],
    }
    print(json.dumps(res))


if __name__ == "__main__":
    main()
