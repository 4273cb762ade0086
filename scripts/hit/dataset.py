"""HIT training samples from this project's MCAP recordings (one file = one episode), for the hit/2 contract.

Topics (../shared/reference/interfaces.md, "MCAP topics"):
  /camera/left, /camera/right   foxglove.RawImage (rgb8/bgr8/rgba8/bgra8/mono8) or foxglove.CompressedImage
  /robot/joint_states           foxglove.JointStates: measured position (→ qpos) and velocity (→ qvel), by name
  /robot/imu                    foxglove.Odometry, one per robot state: pose.orientation = the IMU quaternion
                                (x, y, z, w), angular_velocity = gyro in the IMU frame, rad/s
  /hit/q_ref                    foxglove.JointStates, the skill layer's q_ref at 25 Hz (→ actions)
  /hit/root_command             foxglove.Odometry at 25 Hz, same timestamps as /hit/q_ref: linear_velocity =
                                (vx, vy, 0) m/s, angular_velocity = (0, 0, yaw rate) rad/s (→ root_command)
  /supervisor/events            foxglove.Log: step_start / step_end (per-skill segments)

In demonstrations recorded with noise injection (DART) /hit/q_ref and /hit/root_command hold the expert's
clean outputs while the executed ones were perturbed: the labels come from these two topics only.

Time is the message's own `timestamp` (sim time); `log_time` (wall) only where a message has none.

A sample is taken at each 25 Hz step time t of a skill segment (the /hit/q_ref timestamps inside it; a
whole-episode read is one segment from the recording's start; t_first = the segment's first step):
  image             per camera the latest frame at or before t (what the skill layer had), at most
                    `frame_max_age_s` old
  qpos, qvel        /robot/joint_states at t (linear interpolation), by joint name
  gyro              /robot/imu angular velocity at t (linear interpolation)
  gravity           R(q_imu(t))ᵀ·(0, 0, −1), q_imu normalised-lerped between its neighbours
  yaw_since_start   Σ trapezoid of ω_imu · (R(q_imu)ᵀ·(0, 0, 1)) over the segment's step times, 0 at t_first
  time_since_start  t − t_first
  last_command      /hit/root_command at t − 1/rate_hz (the previous step's); zeros at t_first
  actions[k]        /hit/q_ref at t + k/rate_hz, k = 0..chunk−1
  root_command[k]   /hit/root_command at t + k/rate_hz
Chunk steps past the segment's end (or the recording's), or where q_ref has no position for a joint (the
recorder leaves masked joints out), are NaN = invalid and left out of the loss (ACT's `is_pad`).

Per-skill episodes (task pipelines, e.g. task-g1): `/supervisor/events` (foxglove.Log, `message` = one JSON
object) has `step_start` {step, skill, hit_skill, sim_time_s, plan_no} and `step_end` {skill, verdict,
ground_truth, duration_s, sim_time_s}; `step_segments` turns them into the sim-time intervals each step was
active, `skill_intervals` picks one skill's (by default only steps whose step_end says ground_truth
"completed"), and `read_episode(..., intervals=...)` keeps only the samples inside them, each interval its
own segment (its own t_first), with the feature-loss frame clamped to the segment. `read_skill_episodes`
does this over many recordings with clear errors.

Decoding uses the schemas stored in the file (mcap-protobuf-support), so no generated classes are needed.
Only numpy, mcap and mcap-protobuf-support are imported here (torch stays in train.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_CAMERA_TOPICS = {"cam_left": "/camera/left", "cam_right": "/camera/right"}
JOINT_TOPIC = "/robot/joint_states"
IMU_TOPIC = "/robot/imu"
Q_REF_TOPIC = "/hit/q_ref"
ROOT_COMMAND_TOPIC = "/hit/root_command"
EVENTS_TOPIC = "/supervisor/events"
# The non-image inputs the reader produces (contract.ALLOWED_INPUTS' names), in contract order.
PROPRIO_INPUTS = ("qpos", "qvel", "gyro", "gravity", "yaw_since_start", "last_command", "time_since_start")
RECORD_AGAIN = ("record it again with the current recorder (scripts/start PIPELINE --record FILE, "
                "scripts/eval task-g1 --record-demos DIR): it writes the hit/2 topics")
FRAME_AT_TOL_S = 1e-3  # a frame stamped up to this much after a step still counts as "at" it


class DatasetError(ValueError):
    pass


def camera_topic(name: str) -> str:
    """cam_left → /camera/left; anything else → /camera/<name>."""
    if name in DEFAULT_CAMERA_TOPICS:
        return DEFAULT_CAMERA_TOPICS[name]
    return "/camera/" + (name[4:] if name.startswith("cam_") else name)


def _stamp_s(proto, log_time_ns: int) -> float:
    if proto.HasField("timestamp"):
        return proto.timestamp.seconds + proto.timestamp.nanos * 1e-9
    return log_time_ns * 1e-9


def decode_image(schema_name: str, m) -> np.ndarray:
    """A foxglove image message → (H, W, 3) uint8 RGB."""
    if schema_name.endswith("RawImage"):
        w, h, enc = int(m.width), int(m.height), m.encoding.lower()
        ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc3": 3, "8uc1": 1}.get(enc)
        if ch is None:
            raise DatasetError(f"RawImage encoding {m.encoding!r} not supported (rgb8, bgr8, rgba8, bgra8, mono8)")
        step = int(m.step) or w * ch
        buf = np.frombuffer(m.data, dtype=np.uint8)
        if buf.size < step * h or step < w * ch:
            raise DatasetError(f"RawImage {w}x{h} {enc}: {buf.size} bytes for step {step}")
        img = buf[: step * h].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
        if enc in ("bgr8", "bgra8"):
            img = img[..., [2, 1, 0]]
        elif ch == 1:
            img = np.repeat(img, 3, axis=2)
        return np.ascontiguousarray(img[..., :3])
    if schema_name.endswith("CompressedImage"):
        import io

        from PIL import Image  # lazily: only compressed recordings need it

        return np.asarray(Image.open(io.BytesIO(m.data)).convert("RGB"))
    raise DatasetError(f"not an image schema: {schema_name}")


def _resize(img: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    if img.shape[:2] == tuple(hw):
        return img
    from PIL import Image

    return np.asarray(Image.fromarray(img).resize((hw[1], hw[0]), Image.BILINEAR))


def _joint_rows(msgs: list[tuple[float, object]], names: list[str], topic: str,
                fields: tuple[str, ...] = ("position",)) -> tuple[np.ndarray, list[np.ndarray]]:
    """JointStates messages → times (N,) and per field (N, len(names)), NaN where a joint lacks that field."""
    t = np.empty(len(msgs))
    vals = [np.full((len(msgs), len(names)), np.nan) for _ in fields]
    index_cache: dict[tuple, list[int]] = {}
    for i, (ts, m) in enumerate(msgs):
        key = tuple(j.name for j in m.joints)
        idx = index_cache.get(key)
        if idx is None:
            where = {n: k for k, n in enumerate(key)}
            missing = [n for n in names if n not in where]
            if missing:
                raise DatasetError(f"{topic}: joints {missing} not in the message (has {list(key)})")
            idx = index_cache[key] = [where[n] for n in names]
        t[i] = ts
        joints = m.joints
        for c, k in enumerate(idx):
            j = joints[k]
            for f, v in zip(fields, vals):
                if j.HasField(f):
                    v[i, c] = getattr(j, f)
    order = np.argsort(t, kind="stable")
    return t[order], [v[order] for v in vals]


def _odometry_rows(msgs: list[tuple[float, object]], what: str) -> tuple[np.ndarray, np.ndarray]:
    """foxglove.Odometry messages → times (N,) and (N, 10) rows: orientation x, y, z, w; linear velocity
    x, y, z; angular velocity x, y, z (0 where a field is unset: protobuf's default)."""
    t = np.empty(len(msgs))
    v = np.empty((len(msgs), 10))
    for i, (ts, m) in enumerate(msgs):
        o, lv, av = m.pose.orientation, m.linear_velocity, m.angular_velocity
        t[i] = ts
        v[i] = (o.x, o.y, o.z, o.w, lv.x, lv.y, lv.z, av.x, av.y, av.z)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def interp_rows(t_src: np.ndarray, v_src: np.ndarray, t_query: np.ndarray, tol: float = 1e-6):
    """Linear interpolation of rows `v_src` (N, D) at `t_query` (...); NaN outside [t0 - tol, tN + tol].

    A NaN in either neighbour makes the result NaN (that joint had no position there)."""
    tq = np.asarray(t_query, dtype=np.float64)
    flat = tq.reshape(-1)
    out = np.full((flat.size, v_src.shape[1]), np.nan)
    if len(t_src) == 0:
        return out.reshape(*tq.shape, v_src.shape[1])
    inside = (flat >= t_src[0] - tol) & (flat <= t_src[-1] + tol)
    f = np.clip(flat[inside], t_src[0], t_src[-1])
    hi = np.clip(np.searchsorted(t_src, f, side="left"), 0, len(t_src) - 1)
    lo = np.clip(hi - 1, 0, len(t_src) - 1)
    exact = np.isclose(t_src[hi], f, rtol=0, atol=tol)
    lo = np.where(exact, hi, lo)
    span = t_src[hi] - t_src[lo]
    w = np.where(span > 0, (f - t_src[lo]) / np.where(span > 0, span, 1), 0.0)[:, None]
    out[inside] = v_src[lo] * (1 - w) + v_src[hi] * w
    return out.reshape(*tq.shape, v_src.shape[1])


def interp_quat_xyzw(t_src: np.ndarray, q_src: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) x, y, z, w at `t_query` (M,): normalised lerp between the neighbours (the second's
    sign aligned with the first's); NaN outside the source's time range."""
    q = np.array(q_src, dtype=np.float64)
    for i in range(1, len(q)):  # one hemisphere, so neighbouring rows lerp the short way
        if np.dot(q[i - 1], q[i]) < 0:
            q[i] = -q[i]
    out = interp_rows(t_src, q, t_query)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def rot_xyzw(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) x, y, z, w (body → world)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def world_up_in_imu(q_xyzw: np.ndarray) -> np.ndarray:
    """R(q)ᵀ·(0, 0, 1) (..., 3): the world's up axis in the IMU frame (its gravity direction is the negative)."""
    return rot_xyzw(q_xyzw)[..., 2, :]


def yaw_since_start(times_s: np.ndarray, yaw_rate_rad_s: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """(N,) trapezoid integral of the yaw rate over each segment's step times, 0 at its first step."""
    out = np.zeros(len(times_s))
    for i in range(1, len(times_s)):
        if segment[i] == segment[i - 1]:
            out[i] = out[i - 1] + 0.5 * (yaw_rate_rad_s[i - 1] + yaw_rate_rad_s[i]) * (times_s[i] - times_s[i - 1])
    return out


@dataclass
class Episode:
    path: str
    times: np.ndarray  # (N,) sample times = the skill layer's 25 Hz step times, s (sim time)
    images: np.ndarray  # (N, n_cam, H, W, 3) uint8
    inputs: dict[str, np.ndarray]  # PROPRIO_INPUTS name → (N, width) float32, raw SI (rad, rad/s, s, m/s)
    actions: np.ndarray  # (N, chunk, action_dim) float32, rad; NaN where invalid
    root_command: np.ndarray  # (N, chunk, 3) float32 (vx m/s, vy m/s, yaw rate rad/s); NaN where invalid
    future: np.ndarray  # (N,) index of the sample `future_steps` action steps later (clamped to its segment's last)
    segment: np.ndarray  # (N,) index of each sample's segment (into `intervals`; 0 for a whole episode)
    intervals: list[tuple[float, float]] | None = None  # the sim-time intervals kept, s (None: the whole recording)

    def __len__(self) -> int:
        return len(self.times)

    @property
    def qpos(self) -> np.ndarray:
        return self.inputs["qpos"]

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.actions)


@dataclass
class _Streams:
    """What read_episode takes from a recording, as arrays (times sorted)."""

    joint_t: np.ndarray
    joint_q: np.ndarray
    joint_qd: np.ndarray
    imu_t: np.ndarray
    imu: np.ndarray  # (N, 10) odometry rows
    q_ref_t: np.ndarray
    q_ref: np.ndarray
    root_t: np.ndarray
    root: np.ndarray  # (N, 3) vx, vy, yaw rate
    frames: list[tuple[str, np.ndarray, list[np.ndarray]]]  # per camera: topic, times, frames ([]: no cameras)


def _check_topics(path: str, present: dict[str, str], camera_topics: list[str], allow_missing_cameras: bool) -> bool:
    """DatasetError naming a missing or mistyped topic and the fix; returns whether the cameras are there."""
    need = {JOINT_TOPIC: ("JointStates", "joint states"),
            IMU_TOPIC: ("Odometry", "the IMU: gyro, gravity and yaw_since_start"),
            Q_REF_TOPIC: ("JointStates", "the skill layer's q_ref: the action labels"),
            ROOT_COMMAND_TOPIC: ("Odometry", "the skill layer's root motion goal: the root_command labels and "
                                             "last_command")}
    for topic, (schema, what) in need.items():
        if topic not in present:
            raise DatasetError(f"{path}: no {topic} ({what}); this recording predates the hit/2 skill inputs: "
                               f"{RECORD_AGAIN}; topics: {sorted(present)}")
        if not present[topic].endswith(schema):
            raise DatasetError(f"{path}: {topic} has schema {present[topic]}, expected foxglove.{schema}")
    missing_cams = [t for t in camera_topics if t not in present]
    if missing_cams and not allow_missing_cameras:
        raise DatasetError(f"{path}: no camera topics {missing_cams} (topics: {sorted(present)}); "
                           "record with cameras on, or pass allow_missing_cameras / --allow-missing-cameras")
    return not missing_cams


def _read_streams(path: str, state_joints: list[str], action_joints: list[str], camera_topics: list[str],
                  allow_missing_cameras: bool, keep_frame) -> _Streams:
    """Every message read_episode uses (frames only where `keep_frame(t)`), as arrays; errors name the topic."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            raise DatasetError(f"{path}: no MCAP summary (unfinished recording?)")
        present = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        cams = camera_topics if _check_topics(path, present, camera_topics, allow_missing_cameras) else []
        msgs: dict[str, list[tuple[float, object]]] = {t: [] for t in (JOINT_TOPIC, IMU_TOPIC, Q_REF_TOPIC,
                                                                          ROOT_COMMAND_TOPIC)}
        frames: dict[str, list[tuple[float, np.ndarray]]] = {t: [] for t in cams}
        for schema, channel, message, proto in reader.iter_decoded_messages(topics=[*msgs, *cams],
                                                                            log_time_order=False):
            ts = _stamp_s(proto, message.log_time)
            if channel.topic in frames:
                if keep_frame(ts):  # decode (and keep in memory) only the frames wanted
                    frames[channel.topic].append((ts, decode_image(schema.name, proto)))
            else:
                msgs[channel.topic].append((ts, proto))
    for topic, m in msgs.items():
        if not m:
            raise DatasetError(f"{path}: {topic} has no messages")
    tj, (qj, qdj) = _joint_rows(msgs[JOINT_TOPIC], state_joints, JOINT_TOPIC, ("position", "velocity"))
    no_vel = [n for c, n in enumerate(state_joints) if np.isnan(qdj[:, c]).all()]
    if no_vel:
        raise DatasetError(f"{path}: {JOINT_TOPIC} has no velocity for {no_vel} (the qvel input); {RECORD_AGAIN}")
    ta, (qa,) = _joint_rows(msgs[Q_REF_TOPIC], action_joints, Q_REF_TOPIC)
    if not np.isfinite(qa).any():
        raise DatasetError(f"{path}: {Q_REF_TOPIC} has no positions for the action joints {action_joints}")
    ti, imu = _odometry_rows(msgs[IMU_TOPIC], IMU_TOPIC)
    if (np.linalg.norm(imu[:, :4], axis=1) < 1e-6).any():
        raise DatasetError(f"{path}: {IMU_TOPIC} has a message without an orientation (pose.orientation all 0); "
                           f"{RECORD_AGAIN}")
    tr, odo = _odometry_rows(msgs[ROOT_COMMAND_TOPIC], ROOT_COMMAND_TOPIC)
    per_cam = []
    for t in cams:
        fr = sorted(frames[t], key=lambda x: x[0])
        per_cam.append((t, np.array([x[0] for x in fr]), [x[1] for x in fr]))
    return _Streams(joint_t=tj, joint_q=qj, joint_qd=qdj, imu_t=ti, imu=imu, q_ref_t=ta, q_ref=qa, root_t=tr,
                    root=odo[:, [4, 5, 9]], frames=per_cam)


def _step_times(path: str, q_ref_t: np.ndarray, iv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The skill layer's step times (/hit/q_ref timestamps) inside the intervals [start, end) and each one's
    interval index."""
    k = np.searchsorted(iv[:, 0], q_ref_t, side="right") - 1
    inside = (k >= 0) & (q_ref_t < iv[np.clip(k, 0, None), 1] - 1e-9)
    if not inside.any():
        raise DatasetError(f"{path}: no {Q_REF_TOPIC} step in the intervals {_fmt_intervals(iv)} "
                           f"({Q_REF_TOPIC} {q_ref_t[0]:.3f}..{q_ref_t[-1]:.3f} s)")
    return q_ref_t[inside], k[inside]


def _frames_at(path: str, times: np.ndarray, per_cam, image_hw, n_cam: int, rate_hz: float,
               frame_max_age_s: float | None, intervals) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Per sample time, each camera's latest frame at or before it (within frame_max_age_s; default 1.5
    frame periods) → images (N, n_cam, H, W, 3) uint8, found (N,) bool, image_hw. Without cameras: black."""
    if not per_cam:
        if image_hw is None:
            raise DatasetError("image_hw is needed when a recording has no cameras")
        return np.zeros((len(times), n_cam, *image_hw, 3), np.uint8), np.ones(len(times), bool), tuple(image_hw)
    picks = []
    for topic, tc, fc in per_cam:
        if not fc:
            where = "" if intervals is None else f" in the intervals {_fmt_intervals(intervals)}"
            raise DatasetError(f"{path}: {topic} has no frames{where}")
        period = float(np.median(np.diff(tc))) if len(tc) > 1 else 1.0 / rate_hz
        max_age = 1.5 * period if frame_max_age_s is None else frame_max_age_s
        k = np.searchsorted(tc, times + FRAME_AT_TOL_S, side="right") - 1
        ok = (k >= 0) & (times - tc[np.clip(k, 0, None)] <= max_age + 1e-9)
        picks.append((k, ok, fc))
    if image_hw is None:
        image_hw = per_cam[0][2][0].shape[:2]
    found = np.logical_and.reduce([ok for _, ok, _ in picks])
    images = np.zeros((len(times), n_cam, *image_hw, 3), np.uint8)
    for c, (k, _, fc) in enumerate(picks):
        for i in np.flatnonzero(found):
            images[i, c] = _resize(fc[k[i]], image_hw)
    return images, found, tuple(image_hw)


def _proprio_inputs(s: _Streams, times: np.ndarray, seg: np.ndarray, first: np.ndarray,
                    rate_hz: float) -> dict[str, np.ndarray]:
    """The non-image inputs at the step times (raw SI), as the runtime computes them at those steps."""
    quat = interp_quat_xyzw(s.imu_t, s.imu[:, :4], times)
    gyro = interp_rows(s.imu_t, s.imu[:, 7:10], times)
    up = world_up_in_imu(quat)
    yaw = yaw_since_start(times, np.sum(gyro * up, axis=-1), seg)
    t_first = np.array([times[first[k]] for k in seg]) if len(times) else np.zeros(0)
    last = interp_rows(s.root_t, s.root, times - 1.0 / rate_hz)
    last[times - t_first < 0.5 / rate_hz] = 0.0  # the segment's first step: nothing published before it
    return {
        "qpos": interp_rows(s.joint_t, s.joint_q, times),
        "qvel": interp_rows(s.joint_t, s.joint_qd, times),
        "gyro": gyro,
        "gravity": -up,
        "yaw_since_start": yaw[:, None],
        "last_command": last,
        "time_since_start": (times - t_first)[:, None],
    }


def read_episode(
    path: str | Path,
    state_joints: list[str],
    action_joints: list[str],
    cameras: list[str],
    image_hw: tuple[int, int] | None = None,
    chunk: int = 50,
    rate_hz: float = 25.0,
    camera_topics: dict[str, str] | None = None,
    frame_max_age_s: float | None = None,
    future_steps: int | None = None,
    frame_stride: int = 1,
    allow_missing_cameras: bool = False,
    intervals: list[tuple[float, float]] | None = None,
) -> Episode:
    """Reads one recording into memory (frames as uint8): one sample per skill step (module docstring).

    `allow_missing_cameras`: a recording without camera topics gives black frames (to try the pipeline on
    recordings without cameras); otherwise it is an error. `image_hw` None: the frames' own size; else frames
    are resized to it. `intervals`: [(start_s, end_s), ...] sim-time intervals (e.g. one skill's steps,
    `skill_intervals`), each a segment: samples at the steps with start ≤ t < end, chunk steps after `end`
    invalid, the feature-loss frame inside the segment. None: the whole recording, one segment.
    `frame_stride` keeps every Nth sample (after the inputs are computed over every step).
    """
    path = str(path)
    whole = intervals is None
    if whole:
        iv = np.array([(-np.inf, np.inf)])
    else:
        intervals = sorted((float(a), float(b)) for a, b in intervals if b > a)
        if not intervals:
            raise DatasetError(f"{path}: no non-empty interval to read")
        iv = np.array(intervals)
    margin = 0.5  # s: frames just before an interval may still be the latest at its first step

    def keep_frame(ts: float) -> bool:
        k = int(np.searchsorted(iv[:, 0], ts, side="right")) - 1
        return (k >= 0 and ts < iv[k, 1] + margin) or (k + 1 < len(iv) and ts > iv[k + 1, 0] - margin)

    topics = [(camera_topics or {}).get(c, camera_topic(c)) for c in cameras]
    s = _read_streams(path, state_joints, action_joints, topics, allow_missing_cameras, keep_frame)
    times, seg = _step_times(path, s.q_ref_t, iv)
    first = {int(k): int(np.flatnonzero(seg == k)[0]) for k in np.unique(seg)}
    inputs = _proprio_inputs(s, times, seg, first, rate_hz)
    images, found, image_hw = _frames_at(path, times, s.frames, image_hw, len(cameras), rate_hz, frame_max_age_s,
                                         None if whole else intervals)
    # Chunk at t + k/rate_hz (invalid past the end of the sample's interval).
    grid = times[:, None] + np.arange(chunk)[None, :] / rate_hz
    actions = interp_rows(s.q_ref_t, s.q_ref, grid)
    root = interp_rows(s.root_t, s.root, grid)
    past = grid > iv[seg, 1][:, None] + 1e-6
    actions[past], root[past] = np.nan, np.nan
    keep = found & np.isfinite(actions[:, 0, :]).any(axis=1) & np.isfinite(root[:, 0]).all(axis=1)
    for v in inputs.values():
        keep &= np.isfinite(v).all(axis=1)
    keep[np.setdiff1d(np.arange(len(times)), np.arange(0, len(times), max(1, frame_stride)))] = False
    if not keep.any():
        raise DatasetError(f"{path}: no step has a frame, a joint state, an IMU reading and both labels at its "
                           f"time (steps {times[0]:.3f}..{times[-1]:.3f} s, joints {s.joint_t[0]:.3f}.."
                           f"{s.joint_t[-1]:.3f} s, imu {s.imu_t[0]:.3f}..{s.imu_t[-1]:.3f} s)")
    times, seg, images = times[keep], seg[keep], images[keep]
    actions, root = actions[keep], root[keep]
    inputs = {k: v[keep].astype(np.float32) for k, v in inputs.items()}
    # The sample future_steps action steps ahead (clamped to the last sample of its segment).
    ahead_steps = chunk if future_steps is None else future_steps
    future = np.clip(np.searchsorted(times, times + ahead_steps / rate_hz - 1e-9), 0, len(times) - 1)
    last = {k: int(np.flatnonzero(seg == k).max()) for k in np.unique(seg)}
    future = np.minimum(future, np.array([last[k] for k in seg]))
    return Episode(path=path, times=times, images=images, inputs=inputs, actions=actions.astype(np.float32),
                   root_command=root.astype(np.float32), future=future, segment=seg,
                   intervals=None if whole else intervals)


def _mean_std(x: np.ndarray, std_min: float) -> dict[str, np.ndarray]:
    """Per-column mean and std (std ≥ std_min) over the finite entries; a column never finite: 0 and 1."""
    x = x.astype(np.float64)
    seen = np.isfinite(x).any(axis=0)
    mean, std = np.zeros(x.shape[1]), np.ones(x.shape[1])
    mean[seen] = np.nanmean(x[:, seen], axis=0)
    std[seen] = np.maximum(np.nanstd(x[:, seen], axis=0), std_min)
    return {"mean": mean, "std": std}


def statistics(episodes: list[Episode], std_min: float = 1e-2) -> dict[str, dict[str, np.ndarray]]:
    """{name: {"mean", "std"}} for every non-image input (over every sample) and for `actions` and
    `root_command` (over every valid chunk step), std clipped ≥ std_min; an action joint that never has a
    position: mean 0, std 1."""
    out = {name: _mean_std(np.concatenate([e.inputs[name] for e in episodes]), std_min)
           for name in episodes[0].inputs}
    out["actions"] = _mean_std(np.concatenate([e.actions.reshape(-1, e.actions.shape[-1]) for e in episodes]),
                               std_min)
    out["root_command"] = _mean_std(np.concatenate([e.root_command.reshape(-1, 3) for e in episodes]), std_min)
    return out


# --- per-skill segments from the task layer's events ------------------------------------------------------

@dataclass
class Segment:
    """One step of a task run: the sim-time interval its skill was active."""

    skill: str  # the library skill (push, pick, place)
    hit_skill: str | None  # the [hit] skill that ran it
    step: int | None
    plan_no: int | None
    start_s: float
    end_s: float
    ground_truth: str | None  # the step_end's ground truth; None: the recording ended before its step_end
    verdict: str | None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def read_events(path: str | Path) -> list[dict]:
    """The `/supervisor/events` JSON objects in recording order; each has `sim_time_s` (from the object,
    else the message's timestamp). A recording without the topic is an error naming what it has."""
    import json

    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = str(path)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            raise DatasetError(f"{path}: no MCAP summary (unfinished recording?)")
        topics = {c.topic for c in summary.channels.values()}
        if EVENTS_TOPIC not in topics:
            raise DatasetError(f"{path}: no {EVENTS_TOPIC}: not a recording of a task pipeline, so there are no "
                               f"skill steps to crop (record with scripts/eval task-g1 --record-demos DIR or "
                               f"scripts/start task-g1 --record FILE; train a whole recording as one skill with "
                               f"train.py --whole-episodes); topics: {sorted(topics)}")
        out = []
        for _, _, message, proto in reader.iter_decoded_messages(topics=[EVENTS_TOPIC], log_time_order=True):
            try:
                ev = json.loads(proto.message)
            except ValueError:
                continue
            if not isinstance(ev, dict) or "event" not in ev:
                continue
            if not isinstance(ev.get("sim_time_s"), (int, float)):
                ev["sim_time_s"] = _stamp_s(proto, message.log_time)
            out.append(ev)
    return out


def end_time_s(path: str | Path) -> float | None:
    """Sim time of the last joint state (the end of the recording's data); None without joint states."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(str(path), "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, m, p in r.iter_decoded_messages(topics=[JOINT_TOPIC], log_time_order=True, reverse=True):
            return _stamp_s(p, m.log_time)
    return None


def step_segments(events: list[dict], end_s: float | None = None) -> list[Segment]:
    """Every step's active interval: step_start → its step_end (else the next step_start, else `end_s`,
    with ground_truth None)."""
    segs: list[Segment] = []
    open_: dict | None = None

    def close(at: float, end: dict | None):
        segs.append(Segment(skill=str(open_["skill"]), hit_skill=open_.get("hit_skill"), step=open_.get("step"),
                            plan_no=open_.get("plan_no"), start_s=float(open_["sim_time_s"]), end_s=float(at),
                            ground_truth=None if end is None else end.get("ground_truth"),
                            verdict=None if end is None else end.get("verdict")))

    for ev in events:
        kind = ev.get("event")
        if kind == "step_start" and "skill" in ev:
            if open_ is not None:
                close(ev["sim_time_s"], None)
            open_ = ev
        elif kind == "step_end" and open_ is not None:
            close(ev["sim_time_s"], ev)
            open_ = None
    if open_ is not None and end_s is not None and end_s > float(open_["sim_time_s"]):
        close(end_s, None)
    return segs


def parse_ground_truth(spec: str | None) -> frozenset[str] | None:
    """`--ground-truth`: 'completed' (default), 'any' (every step, also unfinished ones), or a comma list."""
    if spec is None:
        return frozenset({"completed"})
    spec = spec.strip()
    if spec == "any":
        return None
    return frozenset(s.strip() for s in spec.split(",") if s.strip())


def _fmt_intervals(iv) -> str:
    return ", ".join(f"{a:.2f}–{b:.2f} s" for a, b in iv)


def _tally(segs: list[Segment]) -> str:
    from collections import Counter

    c = Counter((s.skill, s.ground_truth or "unfinished") for s in segs)
    by: dict[str, list[str]] = {}
    for (sk, gt), n in sorted(c.items()):
        by.setdefault(sk, []).append(f"{gt} ×{n}")
    return "; ".join(f"{sk}: {', '.join(v)}" for sk, v in by.items()) or "none"


def select_segments(segs: list[Segment], skill: str, ground_truth: frozenset[str] | None) -> list[Segment]:
    return [s for s in segs if s.skill == skill and (ground_truth is None or s.ground_truth in ground_truth)
            and s.duration_s > 0]


@dataclass
class SkillData:
    """One skill's episodes over many recordings, and what was found where."""

    skill: str
    episodes: list[Episode]
    segments: list[Segment]  # the segments used
    per_file: dict[str, dict]  # path → {"segments": n used, "samples": n, "skipped": why} for every file

    @property
    def samples(self) -> int:
        return sum(len(e) for e in self.episodes)

    @property
    def seconds(self) -> float:
        return sum(s.duration_s for s in self.segments)


def read_skill_episodes(files: list[str | Path], skill: str, ground_truth: frozenset[str] | None = frozenset({"completed"}),
                        segments: dict[str, list[Segment]] | None = None, **read_kw) -> SkillData:
    """`skill`'s segments of every recording, read with `read_episode(..., intervals=...)`.

    Errors (DatasetError): a recording without events; the skill never ran in any recording (says which
    skills did); it ran but no step has the wanted ground truth; no valid sample in its segments.
    A recording where the skill didn't run (or not with that ground truth) is skipped when others have it.
    `segments`: path → step_segments(...) already read (else read here)."""
    if not files:
        raise DatasetError("no recordings given")
    all_segs: dict[str, list[Segment]] = {}
    for f in map(str, files):
        all_segs[f] = segments[f] if segments and f in segments else step_segments(read_events(f), end_time_s(f))
    ran = {f: [s for s in v if s.skill == skill] for f, v in all_segs.items()}
    if not any(ran.values()):
        every = [s for v in all_segs.values() for s in v]
        raise DatasetError(f"skill {skill!r} never ran in the {len(files)} recording(s) "
                           f"(steps found: {_tally(every)})")
    use = {f: select_segments(v, skill, ground_truth) for f, v in all_segs.items()}
    if not any(use.values()):
        want = "any" if ground_truth is None else ", ".join(sorted(ground_truth))
        raise DatasetError(f"skill {skill!r} ran {sum(map(len, ran.values()))} time(s) in {len(files)} recording(s) "
                           f"but no step of it ended with ground_truth {want} (found: "
                           f"{_tally([s for v in ran.values() for s in v])}); --ground-truth any uses every step")
    episodes, used, per_file, errors = [], [], {}, []
    for f, segs in use.items():
        if not segs:
            per_file[f] = {"segments": 0, "samples": 0,
                           "skipped": "never ran" if not ran[f] else f"no step with that ground truth ({_tally(ran[f])})"}
            continue
        try:
            ep = read_episode(f, intervals=[(s.start_s, s.end_s) for s in segs], **read_kw)
        except DatasetError as e:
            per_file[f] = {"segments": len(segs), "samples": 0, "skipped": str(e)}
            errors.append(str(e))
            continue
        episodes.append(ep)
        used += segs
        per_file[f] = {"segments": len(segs), "samples": len(ep), "skipped": None}
    if not episodes:
        raise DatasetError(f"skill {skill!r}: no valid samples in its {sum(map(len, use.values()))} segment(s): "
                           + "; ".join(errors))
    return SkillData(skill=skill, episodes=episodes, segments=used, per_file=per_file)


# --- held-out demonstrations, frame sizes, unfinished recordings ----------------------------------------------

def split_by_episode(paths: list[str | Path], val_fraction: float) -> tuple[list[str], list[str]]:
    """(train, held_out) recordings, deterministic and by recording (episode): the paths sorted by file name
    (then full path), n_held = max(1, round(val_fraction · N)) of them (at most N − 1; none when
    val_fraction ≤ 0 or N < 2), evenly spaced through that order (N = 41, 0.15 → 6: the 4th, 11th, 18th, 24th,
    31st, 38th). Every sample of a held-out recording is held out; the two lists are disjoint."""
    order = sorted({str(p) for p in paths}, key=lambda p: (Path(p).name, p))
    n = len(order)
    if val_fraction <= 0 or n < 2:
        return order, []
    k = min(n - 1, max(1, int(round(val_fraction * n))))
    held = sorted({int((i + 0.5) * n / k) for i in range(k)})
    held_set = {order[i] for i in held}
    return [p for p in order if p not in held_set], [order[i] for i in held]


def recording_finished(path: str | Path) -> bool:
    """Whether the MCAP file is complete (has its summary and footer): a recording still being written isn't."""
    from mcap.reader import make_reader

    try:
        with open(str(path), "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # noqa: BLE001 — a truncated file makes the mcap reader raise various errors
        return False


def frame_hw(path: str | Path, cameras: list[str], camera_topics: dict[str, str] | None = None) -> dict[str, tuple[int, int]]:
    """Each camera's frame size (H, W) from its first frame in the recording (camera name → (H, W)); a camera
    without frames is left out."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, tuple[int, int]] = {}
    with open(str(path), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        if reader.get_summary() is None:
            raise DatasetError(f"{path}: no MCAP summary (unfinished recording?)")
        for cam in cameras:
            topic = (camera_topics or {}).get(cam, camera_topic(cam))
            for schema, _, _, proto in reader.iter_decoded_messages(topics=[topic], log_time_order=False):
                if schema.name.endswith("RawImage"):
                    out[cam] = (int(proto.height), int(proto.width))
                else:
                    out[cam] = tuple(decode_image(schema.name, proto).shape[:2])
                break
    return out
