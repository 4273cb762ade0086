"""A synthetic recording in this project's MCAP layout, written with the Foxglove protobuf schemas
(foxglove-schemas-protobuf + mcap-protobuf-support), for the reader's tests and the `--tiny` training run.

Topics as the recorder writes them (dataset.py reads exactly these):
  /robot/joint_states  foxglove.JointStates, 50 Hz, all 29 joints, position (rad) and velocity (rad/s)
  /robot/imu           foxglove.Odometry, one per robot state (same timestamps as /robot/joint_states):
                       frame_id "world", body_frame_id "imu", pose.orientation = the IMU quaternion (x, y, z, w),
                       pose.position unset, angular_velocity = gyro in the IMU frame (rad/s), linear_velocity unset
  /hit/q_ref           foxglove.JointStates, 25 Hz, all 29 names; positions only for the driven joints (the
                       recorder leaves masked joints out)
  /hit/root_command    foxglove.Odometry, 25 Hz, one per skill-layer step, same timestamps as /hit/q_ref:
                       frame_id "pelvis", body_frame_id "pelvis", linear_velocity = (vx, vy, 0) m/s,
                       angular_velocity = (0, 0, yaw rate) rad/s, pose unset
  /camera/left, /camera/right   foxglove.RawImage rgb8, 25 Hz, same sim time for both
`timestamp` = sim time from 0; `log_time` = a wall clock base + sim time.

`events`: JSON objects written as foxglove.Log on /supervisor/events (as the supervisor's task layer does;
`task_events` makes step_start/step_end pairs for a list of steps), each at its `sim_time_s`.
`imu=False` / `root_command=False` leave that topic out (a recording from before hit/2).

Content: arms and waist follow smooth sinusoids of a phase; the root command is a smooth walk-and-turn
(vx, vy, yaw rate sinusoids of the phase); the pelvis IMU, tilted by a fixed `tilt_rad` (roll, pitch), turns
about the world's vertical at the commanded yaw rate (or at a constant `imu_yaw_rate_rad_s`), so the yaw it
turned is the integral of that rate; each frame shows a coloured disc whose position encodes the phase (left
and right cameras see it shifted by a small disparity), so a policy can learn the chunk from the image and
the state.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import contract as C

WALL_BASE_NS = 1_797_000_000_000_000_000


def _ts(t: float):
    from google.protobuf.timestamp_pb2 import Timestamp

    s = int(math.floor(t))
    return Timestamp(seconds=s, nanos=int(round((t - s) * 1e9)) % 1_000_000_000)


def trajectory(t: np.ndarray, joints: list[str], period_s: float, seed: int,
               velocity: bool = False) -> np.ndarray:
    """(len(t), len(joints)) joint angles, rad: default pose + sinusoids on the arms and waist (`velocity`:
    their time derivative, rad/s)."""
    rng = np.random.default_rng(seed)
    pose = C.default_pose()
    moving = set(C.arm_joints()) | set(C.waist_joints())
    w = 2 * math.pi / period_s
    q = np.empty((len(t), len(joints)))
    for c, j in enumerate(joints):
        base = pose.get(j, 0.0)
        if j in moving:
            amp = (0.05 if j.startswith("waist") else 0.3) * rng.uniform(0.5, 1.0)
            ph = rng.uniform(0, 2 * math.pi)
            q[:, c] = amp * w * np.cos(w * t + ph) if velocity else base + amp * np.sin(w * t + ph)
        else:
            q[:, c] = 0.0 if velocity else base
    return q


def root_command_trajectory(t: np.ndarray, period_s: float, seed: int) -> np.ndarray:
    """(len(t), 3) the skill layer's root motion goal: vx m/s, vy m/s, yaw rate rad/s (smooth in the phase)."""
    rng = np.random.default_rng(seed + 1000)
    ph = rng.uniform(0, 2 * math.pi, size=3)
    w = 2 * math.pi / period_s
    return np.stack([0.15 + 0.1 * np.sin(w * t + ph[0]), 0.05 * np.sin(w * t + ph[1]),
                     0.3 * np.sin(w * t + ph[2])], axis=1)


def _yaw_rad(t: np.ndarray, period_s: float, seed: int, rate_rad_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis' yaw (from 0 at t = 0) and yaw rate: the commanded yaw rate's integral, or a constant rate."""
    if rate_rad_s is not None:
        return rate_rad_s * t, np.full(len(t), float(rate_rad_s))
    rng = np.random.default_rng(seed + 1000)
    ph = rng.uniform(0, 2 * math.pi, size=3)[2]
    w = 2 * math.pi / period_s
    return -0.3 / w * (np.cos(w * t + ph) - math.cos(ph)), 0.3 * np.sin(w * t + ph)


def _quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def imu_trajectory(t: np.ndarray, period_s: float, seed: int, tilt_rad: tuple[float, float],
        yaw_rate_rad_s: float | None) -> dict[str, np.ndarray]:
    """The pelvis IMU: orientation q = yaw(ψ(t)) ⊗ roll ⊗ pitch (x, y, z, w), gyro in the IMU frame (rad/s),
    gravity R(q)ᵀ·(0, 0, −1), yaw ψ (rad). Turning about the world's vertical at ψ̇: ω_imu = R_tiltᵀ·(0, 0, ψ̇),
    so ω_imu · (R(q)ᵀ·(0, 0, 1)) = ψ̇."""
    import dataset as D

    yaw, rate = _yaw_rad(t, period_s, seed, yaw_rate_rad_s)
    roll, pitch = tilt_rad
    q_roll = np.array([math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2)])
    q_pitch = np.array([0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2)])
    q_tilt = _quat_mul_xyzw(q_roll, q_pitch)
    q_yaw = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], -1)
    quat = _quat_mul_xyzw(q_yaw, np.broadcast_to(q_tilt, q_yaw.shape))
    r_tilt = D.rot_xyzw(q_tilt)
    gyro = (r_tilt.T @ np.stack([np.zeros_like(rate), np.zeros_like(rate), rate])).T
    return {"quat_xyzw": quat, "gyro": gyro, "gravity": -D.world_up_in_imu(quat), "yaw_rad": yaw,
            "yaw_rate_rad_s": rate}


def frame(t: float, hw: tuple[int, int], period_s: float, cam: int) -> np.ndarray:
    """(H, W, 3) uint8: grey floor, a coloured disc on a circle at the phase (cam 1 shifted by disparity)."""
    h, w = hw
    yy, xx = np.mgrid[0:h, 0:w]
    ph = 2 * math.pi * t / period_s
    cx = w * (0.5 + 0.3 * math.cos(ph)) - (0.03 * w if cam else 0.0)
    cy = h * (0.5 + 0.3 * math.sin(ph))
    r = 0.12 * min(h, w)
    img = np.empty((h, w, 3), np.uint8)
    img[...] = (90, 90, 90)
    img[yy > 0.7 * h] = (60, 70, 60)
    disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    img[disc] = (230, 60 + int(120 * (0.5 + 0.5 * math.sin(ph))), 40)
    return img


def write(
    path: str | Path,
    duration_s: float = 4.0,
    image_hw: tuple[int, int] = (48, 64),
    cameras: tuple[str, ...] = ("cam_left", "cam_right"),
    camera_rate_hz: float = 25.0,
    joint_rate_hz: float = 50.0,
    q_ref_rate_hz: float = 25.0,
    q_ref_driven: list[str] | None = None,
    period_s: float = 3.0,
    seed: int = 0,
    row_padding: int = 0,
    events: list[dict] | None = None,
    imu: bool = True,
    root_command: bool = True,
    tilt_rad: tuple[float, float] = (0.03, -0.05),
    imu_yaw_rate_rad_s: float | None = None,
) -> dict:
    """Writes the recording; returns what was written (times and values) for tests to compare against."""
    from foxglove_schemas_protobuf.JointState_pb2 import JointState
    from foxglove_schemas_protobuf.JointStates_pb2 import JointStates

    import dataset as D

    names = C.robot_joints()
    driven = set(q_ref_driven if q_ref_driven is not None else C.default_action_joints())
    tj = np.arange(0, duration_s + 1e-9, 1.0 / joint_rate_hz)
    tq = np.arange(0, duration_s + 1e-9, 1.0 / q_ref_rate_hz)
    tc = np.arange(0, duration_s + 1e-9, 1.0 / camera_rate_hz)
    qj = trajectory(tj, names, period_s, seed)
    qdj = trajectory(tj, names, period_s, seed, velocity=True)
    # q_ref leads the measured state a little (a tracker lags its reference).
    qr = trajectory(tq + 0.08, names, period_s, seed)
    rc = root_command_trajectory(tq, period_s, seed)
    body = imu_trajectory(tj, period_s, seed, tilt_rad, imu_yaw_rate_rad_s)
    msgs: list[tuple[float, int, str, object]] = []
    for i, t in enumerate(tj):
        m = JointStates(timestamp=_ts(t))
        for c, n in enumerate(names):
            m.joints.append(JointState(name=n, position=float(qj[i, c]), velocity=float(qdj[i, c])))
        msgs.append((t, 0, D.JOINT_TOPIC, m))
        if imu:
            msgs.append((t, 1, D.IMU_TOPIC, _imu_msg(t, body["quat_xyzw"][i], body["gyro"][i])))
    for i, t in enumerate(tq):
        m = JointStates(timestamp=_ts(t))
        for c, n in enumerate(names):
            js = JointState(name=n)
            if n in driven:
                js.position = float(qr[i, c])
            m.joints.append(js)
        msgs.append((t, 2, D.Q_REF_TOPIC, m))
        if root_command:
            msgs.append((t, 3, D.ROOT_COMMAND_TOPIC, _root_command_msg(t, rc[i])))
    msgs += _frame_msgs(tc, image_hw, cameras, period_s, row_padding)
    for ev in events or []:
        msgs.append((float(ev["sim_time_s"]), 9, D.EVENTS_TOPIC, _event_msg(ev)))
    _write_mcap(path, msgs)
    return {"joint_t": tj, "joint_q": qj, "joint_qd": qdj, "q_ref_t": tq, "q_ref": qr, "root_command": rc,
            "imu_t": tj, **{f"imu_{k}": v for k, v in body.items()}, "frame_t": tc, "names": names,
            "driven": driven, "period_s": period_s}


def _imu_msg(t: float, quat_xyzw: np.ndarray, gyro_rad_s: np.ndarray):
    from foxglove_schemas_protobuf.Odometry_pb2 import Odometry
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    x, y, z, w = map(float, quat_xyzw)
    return Odometry(timestamp=_ts(t), frame_id="world", body_frame_id="imu",
                    pose=Pose(orientation=Quaternion(x=x, y=y, z=z, w=w)),
                    angular_velocity=Vector3(x=float(gyro_rad_s[0]), y=float(gyro_rad_s[1]), z=float(gyro_rad_s[2])))


def _root_command_msg(t: float, cmd: np.ndarray):
    from foxglove_schemas_protobuf.Odometry_pb2 import Odometry
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    vx, vy, wz = map(float, cmd)
    return Odometry(timestamp=_ts(t), frame_id="pelvis", body_frame_id="pelvis",
                    linear_velocity=Vector3(x=vx, y=vy, z=0.0), angular_velocity=Vector3(x=0.0, y=0.0, z=wz))


def _frame_msgs(tc: np.ndarray, image_hw, cameras, period_s: float, row_padding: int) -> list:
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    from dataset import camera_topic

    h, w = image_hw
    out = []
    for t in tc:
        for k, cam in enumerate(cameras):
            img = frame(t, image_hw, period_s, k)
            step = w * 3 + row_padding
            if row_padding:
                buf = np.zeros((h, step), np.uint8)
                buf[:, : w * 3] = img.reshape(h, w * 3)
                data = buf.tobytes()
            else:
                data = img.tobytes()
            m = RawImage(timestamp=_ts(t), frame_id=cam, width=w, height=h, encoding="rgb8", step=step, data=data)
            out.append((t, 4 + k, camera_topic(cam), m))
    return out


def _event_msg(ev: dict):
    import json

    from foxglove_schemas_protobuf.Log_pb2 import Log

    return Log(timestamp=_ts(float(ev["sim_time_s"])), level=Log.INFO, name="supervisor", message=json.dumps(ev))


def _write_mcap(path: str | Path, msgs: list[tuple[float, int, str, object]]) -> None:
    from mcap_protobuf.writer import Writer

    msgs.sort(key=lambda e: (e[0], e[1]))
    with open(path, "wb") as f:
        wr = Writer(f)
        seq: dict[str, int] = {}
        for t, _, topic, m in msgs:
            ns = WALL_BASE_NS + int(round(t * 1e9))
            seq[topic] = seq.get(topic, 0) + 1
            wr.write_message(topic, m, log_time=ns, publish_time=ns, sequence=seq[topic])
        wr.finish()


def task_events(steps: list[tuple[str, float, float, str]], hit_skill: str = "tiny") -> list[dict]:
    """[(skill, start_s, end_s, ground_truth), ...] → the task layer's step_start / step_end events (one plan,
    steps numbered in order; end_s None: no step_end, as when a recording is cut)."""
    out: list[dict] = [{"event": "start", "mode": "lockstep", "pipeline": "task-g1", "sim_time_s": 0.0}]
    for k, (skill, t0, t1, gt) in enumerate(steps, 1):
        out.append({"event": "step_start", "step": k, "skill": skill, "hit_skill": hit_skill, "plan_no": 1,
                    "sim_time_s": t0})
        if t1 is not None:
            out.append({"event": "verdict", "skill": skill, "step": k, "verdict": "in_progress",
                        "ground_truth": "in_progress", "sim_time_s": (t0 + t1) / 2})
            out.append({"event": "step_end", "step": k, "skill": skill, "plan_no": 1, "verdict": gt,
                        "ground_truth": gt, "duration_s": t1 - t0, "sim_time_s": t1})
    return out
