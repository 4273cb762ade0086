"""HIT training samples from this project's MCAP recordings (one file = one episode).

Topics (../shared/reference/interfaces.md, "MCAP topics"):
  /camera/left, /camera/right   foxglove.RawImage (rgb8/bgr8/rgba8/bgra8/mono8) or foxglove.CompressedImage
  /robot/joint_states           foxglove.JointStates, measured position; names = MJCF joint names
  /hit/q_ref                    foxglove.JointStates, the skill layer's q_ref (25 Hz)
  /tracker/motion_goal, /tracker/targets   foxglove.JointStates (fallback action sources)

Time is the message's own `timestamp` (sim time); `log_time` (wall) only where a message has none.
A sample pairs the two frames at time t (right frame = the one nearest t, within `pair_tol_s`), the joint
state at t (linear interpolation) and the action chunk: the action topic at t + k/rate_hz, k = 0..chunk-1
(linear interpolation between its messages). Steps past the recording's end, or where a joint has no
position in the message (the recorder leaves masked joints out), are marked invalid and left out of
the loss (ACT's `is_pad`). Joints are picked by name, so the message's joint order doesn't matter.

Per-skill episodes (task pipelines, e.g. task-g1): `/supervisor/events` (foxglove.Log, `message` = one JSON
object) has `step_start` {step, skill, hit_skill, sim_time_s, plan_no} and `step_end` {skill, verdict,
ground_truth, duration_s, sim_time_s}; `step_segments` turns them into the sim-time intervals each step was
active, `skill_intervals` picks one skill's (by default only steps whose step_end says ground_truth
"completed"), and `read_episode(..., intervals=...)` keeps only the samples inside them, with chunk steps
past the segment's end invalid (the next skill's actions are not this skill's) and the feature-loss frame
clamped to the segment. `read_skill_episodes` does this over many recordings with clear errors.

Decoding uses the schemas stored in the file (mcap-protobuf-support), so no generated classes are needed.
Only numpy, mcap and mcap-protobuf-support are imported here (torch stays in train.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_CAMERA_TOPICS = {"cam_left": "/camera/left", "cam_right": "/camera/right"}
ACTION_TOPICS = ("/hit/q_ref", "/tracker/motion_goal", "/tracker/targets")
JOINT_TOPIC = "/robot/joint_states"
EVENTS_TOPIC = "/supervisor/events"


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


def _joint_rows(msgs: list[tuple[float, object]], names: list[str], topic: str) -> tuple[np.ndarray, np.ndarray]:
    """JointStates messages → times (N,), positions (N, len(names)) with NaN where a joint has no position."""
    t = np.empty(len(msgs))
    q = np.full((len(msgs), len(names)), np.nan)
    index_cache: dict[tuple, list[int | None]] = {}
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
            if j.HasField("position"):
                q[i, c] = j.position
    order = np.argsort(t, kind="stable")
    return t[order], q[order]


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


@dataclass
class Episode:
    path: str
    times: np.ndarray  # (N,) sample times, s (sim time)
    images: np.ndarray  # (N, n_cam, H, W, 3) uint8
    qpos: np.ndarray  # (N, state_dim) float32, raw (rad)
    actions: np.ndarray  # (N, chunk, action_dim) float32, raw; NaN where invalid
    future: np.ndarray  # (N,) index of the frame `future_steps` action steps later (clamped to the last)
    action_topic: str
    segment: np.ndarray | None = None  # (N,) index into `intervals` of each sample (cropped episodes)
    intervals: list[tuple[float, float]] | None = None  # the sim-time intervals kept, s

    def __len__(self) -> int:
        return len(self.times)

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.actions)


def read_episode(
    path: str | Path,
    state_joints: list[str],
    action_joints: list[str],
    cameras: list[str],
    image_hw: tuple[int, int] | None = None,
    chunk: int = 50,
    rate_hz: float = 25.0,
    action_topic: str | None = None,
    camera_topics: dict[str, str] | None = None,
    pair_tol_s: float | None = None,
    future_steps: int | None = None,
    frame_stride: int = 1,
    allow_missing_cameras: bool = False,
    intervals: list[tuple[float, float]] | None = None,
) -> Episode:
    """Reads one recording into memory (frames as uint8).

    `action_topic` None: the first of /hit/q_ref, /tracker/motion_goal, /tracker/targets present.
    `allow_missing_cameras`: a recording without camera topics gives black frames at `rate_hz` (to try
    the pipeline on the recordings that exist before the cameras do); otherwise it is an error.
    `image_hw` None: the frames' own size (all cameras must agree); else frames are resized to it.
    `intervals`: [(start_s, end_s), ...] sim-time intervals (e.g. one skill's steps, `skill_intervals`): only
    samples with start ≤ t < end are kept, chunk steps after `end` are invalid, and the feature-loss frame
    stays inside the sample's interval. None: the whole recording.
    """
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = str(path)
    if intervals is not None:
        intervals = sorted((float(a), float(b)) for a, b in intervals if b > a)
        if not intervals:
            raise DatasetError(f"{path}: no non-empty interval to read")
        iv = np.array(intervals)
        margin = 0.5  # s: frames just outside an interval may still pair with one inside

        def near(ts: float) -> bool:
            k = int(np.searchsorted(iv[:, 0], ts, side="right")) - 1
            return (k >= 0 and ts < iv[k, 1] + margin) or (k + 1 < len(iv) and ts > iv[k + 1, 0] - margin)
    camera_topics = {c: (camera_topics or {}).get(c, camera_topic(c)) for c in cameras}
    future_steps = chunk if future_steps is None else future_steps
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            raise DatasetError(f"{path}: no MCAP summary (unfinished recording?)")
        present = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        if JOINT_TOPIC not in present:
            raise DatasetError(f"{path}: no {JOINT_TOPIC} (topics: {sorted(present)})")
        if action_topic is None:
            candidates = [t for t in ACTION_TOPICS if t in present]
            if not candidates:
                raise DatasetError(f"{path}: none of the action topics {ACTION_TOPICS} (topics: {sorted(present)})")
        elif action_topic not in present:
            raise DatasetError(f"{path}: no {action_topic} (topics: {sorted(present)})")
        else:
            candidates = [action_topic]
        missing_cams = [t for t in camera_topics.values() if t not in present]
        if missing_cams and not allow_missing_cameras:
            raise DatasetError(f"{path}: no camera topics {missing_cams} (topics: {sorted(present)}); "
                               "record with cameras on, or pass allow_missing_cameras / --allow-missing-cameras")
        cam_topics = [] if missing_cams else list(camera_topics.values())
        frames: dict[str, list[tuple[float, np.ndarray]]] = {t: [] for t in cam_topics}
        joint_msgs: list[tuple[float, object]] = []
        action_msgs: dict[str, list[tuple[float, object]]] = {t: [] for t in candidates}
        wanted = [JOINT_TOPIC, *candidates, *cam_topics]
        for schema, channel, message, proto in reader.iter_decoded_messages(topics=wanted, log_time_order=False):
            ts = _stamp_s(proto, message.log_time)
            if channel.topic in frames:
                if intervals is None or near(ts):  # decode (and keep in memory) only the frames wanted
                    frames[channel.topic].append((ts, decode_image(schema.name, proto)))
            if channel.topic == JOINT_TOPIC:
                joint_msgs.append((ts, proto))
            if channel.topic in action_msgs:  # may be the same topic as the joints
                action_msgs[channel.topic].append((ts, proto))

    tj, qj = _joint_rows(joint_msgs, state_joints, JOINT_TOPIC)
    if len(tj) == 0:
        raise DatasetError(f"{path}: no {JOINT_TOPIC} messages")
    # The first candidate whose messages have positions for the action joints (walk-g1's motion_goal has none).
    empty = []
    for topic in candidates:
        ta, qa = _joint_rows(action_msgs[topic], action_joints, topic)
        if np.isfinite(qa).any():
            action_topic = topic
            break
        empty.append(f"{topic} ({len(ta)} messages)")
    else:
        raise DatasetError(f"{path}: no positions for the action joints in {', '.join(empty)}")

    if cam_topics:
        per_cam = []
        for t in cam_topics:
            fr = sorted(frames[t], key=lambda x: x[0])
            if not fr:
                where = "" if intervals is None else f" in the intervals {_fmt_intervals(intervals)}"
                raise DatasetError(f"{path}: {t} has no frames{where}")
            per_cam.append((np.array([x[0] for x in fr]), [x[1] for x in fr]))
        t0 = per_cam[0][0]
        if pair_tol_s is None:
            period = float(np.median(np.diff(t0))) if len(t0) > 1 else 1.0 / rate_hz
            pair_tol_s = 0.5 * period
        if image_hw is None:
            image_hw = per_cam[0][1][0].shape[:2]
        times, imgs = [], []
        for i, ti in enumerate(t0):
            row = [per_cam[0][1][i]]
            for tc, fc in per_cam[1:]:
                k = int(np.argmin(np.abs(tc - ti)))
                if abs(tc[k] - ti) > pair_tol_s:
                    row = None
                    break
                row.append(fc[k])
            if row is not None:
                times.append(ti)
                imgs.append(np.stack([_resize(r, image_hw) for r in row]))
        times = np.array(times)
        images = np.stack(imgs) if imgs else np.zeros((0, len(cameras), *image_hw, 3), np.uint8)
    else:
        if image_hw is None:
            raise DatasetError("image_hw is needed when a recording has no cameras")
        times = np.arange(tj[0], tj[-1] + 1e-9, 1.0 / rate_hz)
        images = np.zeros((len(times), len(cameras), *image_hw, 3), np.uint8)

    # Cropped to the intervals (sample times inside one), then every `frame_stride`-th frame.
    seg = None
    if intervals is not None:
        k = np.searchsorted(iv[:, 0], times, side="right") - 1
        inside = (k >= 0) & (times < iv[np.clip(k, 0, None), 1] - 1e-9)
        if not inside.any():
            raise DatasetError(f"{path}: no frame in the intervals {_fmt_intervals(intervals)} "
                               f"(frames {times[:1]}..{times[-1:]} s)")
        times, images, seg = times[inside], images[inside], k[inside]
    sel = np.arange(0, len(times), max(1, frame_stride))
    times, images = times[sel], images[sel]
    seg = None if seg is None else seg[sel]
    # State at t; chunk at t + k/rate_hz (invalid past the end of the sample's interval).
    qpos = interp_rows(tj, qj, times)
    grid = times[:, None] + np.arange(chunk)[None, :] / rate_hz
    actions = interp_rows(ta, qa, grid)
    if seg is not None:
        actions[grid > iv[seg, 1][:, None] + 1e-6] = np.nan
    keep = np.isfinite(qpos).all(axis=1) & np.isfinite(actions[:, 0, :]).any(axis=1)
    if not keep.any():
        raise DatasetError(f"{path}: no sample has both a joint state and an action at its time "
                           f"(frames {times[:1]}..{times[-1:]}, joints {tj[0]:.3f}..{tj[-1]:.3f} s, "
                           f"actions {ta[0]:.3f}..{ta[-1]:.3f} s)")
    times, images, qpos, actions = times[keep], images[keep], qpos[keep], actions[keep]
    # Frame future_steps action steps ahead (nearest; clamped to the last frame of the sample's interval).
    tf = times + future_steps / rate_hz
    future = np.clip(np.searchsorted(times, tf - 1e-9, side="left"), 0, len(times) - 1)
    if seg is not None:
        seg = seg[keep]
        last = np.array([np.flatnonzero(seg == s).max() if (seg == s).any() else -1 for s in range(len(iv))])
        future = np.minimum(future, last[seg])
    return Episode(path=path, times=times, images=images, qpos=qpos.astype(np.float32),
                   actions=actions.astype(np.float32), future=future, action_topic=action_topic,
                   segment=seg, intervals=intervals)


def statistics(episodes: list[Episode], std_min: float = 1e-2) -> dict[str, np.ndarray]:
    """qpos and action mean/std over every sample (actions: every valid step), std clipped ≥ std_min."""
    q = np.concatenate([e.qpos for e in episodes]).astype(np.float64)
    a = np.concatenate([e.actions.reshape(-1, e.actions.shape[-1]) for e in episodes]).astype(np.float64)
    seen = np.isfinite(a).any(axis=0)  # a joint that never has a position: identity (mean 0, std 1)
    a_mean = np.zeros(a.shape[1])
    a_std = np.ones(a.shape[1])
    a_mean[seen] = np.nanmean(a[:, seen], axis=0)
    a_std[seen] = np.nanstd(a[:, seen], axis=0)
    return {
        "qpos_mean": q.mean(axis=0),
        "qpos_std": np.maximum(q.std(axis=0), std_min),
        "action_mean": a_mean,
        "action_std": np.maximum(a_std, std_min),
    }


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
