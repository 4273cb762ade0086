"""A synthetic recording in this project's MCAP layout, written with the Foxglove protobuf schemas
(foxglove-schemas-protobuf + mcap-protobuf-support), for the reader's tests and the `--tiny` training run.

Topics as the recorder writes them: /robot/joint_states (50 Hz, all 29 joints, position+velocity),
/hit/q_ref (25 Hz, all 29 names; positions only for the driven joints, as the recorder leaves masked
joints out), /camera/left and /camera/right (foxglove.RawImage rgb8, 25 Hz, same sim time for both).
`timestamp` = sim time from 0; `log_time` = a wall clock base + sim time.

`events`: JSON objects written as foxglove.Log on /supervisor/events (as the supervisor's task layer does;
`task_events` makes step_start/step_end pairs for a list of steps), each at its `sim_time_s`.

`empty_goal_topic`: also a JointStates topic with names but no positions (as walk-g1 records its motion goal).

Content: arms and waist follow smooth sinusoids of a phase; each frame shows a coloured disc whose
position encodes the phase (left and right cameras see it shifted by a small disparity), so a policy
can learn the chunk from the image and the joint state.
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


def trajectory(t: np.ndarray, joints: list[str], period_s: float, seed: int) -> np.ndarray:
    """(len(t), len(joints)) joint angles: default pose + sinusoids on the arms and waist."""
    rng = np.random.default_rng(seed)
    pose = C.default_pose()
    moving = set(C.arm_joints()) | set(C.waist_joints())
    q = np.empty((len(t), len(joints)))
    for c, j in enumerate(joints):
        base = pose.get(j, 0.0)
        if j in moving:
            amp = (0.05 if j.startswith("waist") else 0.3) * rng.uniform(0.5, 1.0)
            ph = rng.uniform(0, 2 * math.pi)
            q[:, c] = base + amp * np.sin(2 * math.pi * t / period_s + ph)
        else:
            q[:, c] = base
    return q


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
    q_ref_topic: str = "/hit/q_ref",
    q_ref_driven: list[str] | None = None,
    period_s: float = 3.0,
    seed: int = 0,
    row_padding: int = 0,
    empty_goal_topic: str | None = None,
    events: list[dict] | None = None,
) -> dict:
    """Writes the recording; returns what was written (times and values) for tests to compare against."""
    from foxglove_schemas_protobuf.JointState_pb2 import JointState
    from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap_protobuf.writer import Writer

    from dataset import camera_topic

    events_in = events
    names = C.robot_joints()
    driven = set(q_ref_driven if q_ref_driven is not None else C.default_action_joints())
    tj = np.arange(0, duration_s + 1e-9, 1.0 / joint_rate_hz)
    tq = np.arange(0, duration_s + 1e-9, 1.0 / q_ref_rate_hz)
    tc = np.arange(0, duration_s + 1e-9, 1.0 / camera_rate_hz)
    qj = trajectory(tj, names, period_s, seed)
    # q_ref leads the measured state a little (a tracker lags its reference).
    qr = trajectory(tq + 0.08, names, period_s, seed)
    events: list[tuple[float, int, str, object]] = []
    for i, t in enumerate(tj):
        m = JointStates(timestamp=_ts(t))
        for c, n in enumerate(names):
            m.joints.append(JointState(name=n, position=float(qj[i, c]), velocity=0.0))
        events.append((t, 0, "/robot/joint_states", m))
    for i, t in enumerate(tq):
        m = JointStates(timestamp=_ts(t))
        for c, n in enumerate(names):
            js = JointState(name=n)
            if n in driven:
                js.position = float(qr[i, c])
            m.joints.append(js)
        events.append((t, 1, q_ref_topic, m))
    if empty_goal_topic:  # names and velocities, no positions (walk-g1's /tracker/motion_goal)
        for t in tj:
            m = JointStates(timestamp=_ts(t))
            for n in names:
                m.joints.append(JointState(name=n, velocity=0.0))
            events.append((t, 1, empty_goal_topic, m))
    h, w = image_hw
    for i, t in enumerate(tc):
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
            events.append((t, 2 + k, camera_topic(cam), m))
    if events_in:
        import json

        from foxglove_schemas_protobuf.Log_pb2 import Log

        for ev in events_in:
            t = float(ev["sim_time_s"])
            events.append((t, 9, "/supervisor/events", Log(timestamp=_ts(t), level=Log.INFO, name="supervisor",
                                                          message=json.dumps(ev))))
    events.sort(key=lambda e: (e[0], e[1]))
    with open(path, "wb") as f:
        wr = Writer(f)
        seq: dict[str, int] = {}
        for t, _, topic, m in events:
            ns = WALL_BASE_NS + int(round(t * 1e9))
            seq[topic] = seq.get(topic, 0) + 1
            wr.write_message(topic, m, log_time=ns, publish_time=ns, sequence=seq[topic])
        wr.finish()
    return {"joint_t": tj, "joint_q": qj, "q_ref_t": tq, "q_ref": qr, "frame_t": tc, "names": names,
            "driven": driven, "period_s": period_s}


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
