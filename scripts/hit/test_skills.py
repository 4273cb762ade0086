"""Tests of per-skill HIT training from task demonstrations (dataset cropping by /supervisor/events,
train.py --skill, train_skills.py). All of them run under .venv-hit, like test_hit.py:

  .venv-hit/bin/python -m pytest scripts/hit/test_skills.py -q

scripts/test (and so CI) runs those that need no torch with the main .venv (-m "not torch and not recording").

Set G1RT_HIT_DEMOS=DIR to also crop real task recordings (scripts/eval task-g1 --record-demos DIR), any ground truth.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import contract as C  # noqa: E402
import dataset as D  # noqa: E402
import synthetic  # noqa: E402

STATE = C.default_state_joints()
ACT = C.default_action_joints()
CAMS = list(C.DEFAULT_CAMERAS)
HW = (48, 64)
KW = dict(state_joints=STATE, action_joints=ACT, cameras=CAMS)

# A task run as the supervisor logs it: push done, pick done, place failed, replanned pick still running
# when the recording ends (no step_end).
STEPS = [("push", 0.5, 1.5, "completed"), ("pick", 1.5, 2.5, "completed"), ("place", 2.5, 3.2, "failed"),
         ("pick", 3.2, None, None)]


def _write(path: Path, steps=STEPS, duration_s: float = 4.0, hw=HW, seed: int = 0, **kw) -> dict:
    return synthetic.write(path, duration_s=duration_s, image_hw=hw, seed=seed,
                           events=synthetic.task_events(steps) if steps is not None else None, **kw)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    p = tmp_path_factory.mktemp("demo") / "trial_000_seed0.mcap"
    return p, _write(p)


def test_events_and_segments(demo):
    p, _ = demo
    ev = D.read_events(p)
    assert [e["event"] for e in ev][:3] == ["start", "step_start", "verdict"]
    segs = D.step_segments(ev, D.end_time_s(p))
    assert D.end_time_s(p) == pytest.approx(4.0)
    got = [(s.skill, s.start_s, s.end_s, s.ground_truth) for s in segs]
    assert got == [("push", 0.5, 1.5, "completed"), ("pick", 1.5, 2.5, "completed"), ("place", 2.5, 3.2, "failed"),
                   ("pick", 3.2, pytest.approx(4.0), None)]
    assert segs[0].hit_skill == "tiny" and segs[0].step == 1 and segs[0].verdict == "completed"
    # A step_start without a step_end ends at the next step_start.
    ev2 = [e for e in ev if not (e["event"] == "step_end" and e["skill"] == "push")]
    assert [(s.skill, s.end_s, s.ground_truth) for s in D.step_segments(ev2)][:2] == [("push", 1.5, None),
                                                                                        ("pick", 2.5, "completed")]
    assert D.parse_ground_truth(None) == {"completed"} and D.parse_ground_truth("any") is None
    assert D.parse_ground_truth("completed, failed") == {"completed", "failed"}


def test_crop_by_skill(demo):
    p, truth = demo
    sd = D.read_skill_episodes([p], "pick", **KW)  # default: completed steps only → 1.5–2.5 s
    assert [(s.start_s, s.end_s) for s in sd.segments] == [(1.5, 2.5)]
    (ep,) = sd.episodes
    tq = truth["q_ref_t"]  # samples: the skill layer's steps inside the segment
    want = tq[(tq >= 1.5 - 1e-9) & (tq < 2.5 - 1e-9)]
    np.testing.assert_allclose(ep.times, want, atol=1e-9)
    assert len(ep) == sd.samples == 25 and sd.seconds == pytest.approx(1.0)
    # The skill's clock, yaw and previous command start at the segment's first step (1.52 s: the first
    # 25 Hz step at or after the step_start at 1.5 s).
    assert ep.times[0] == pytest.approx(1.52)
    np.testing.assert_allclose(ep.inputs["time_since_start"][:, 0], ep.times - ep.times[0], atol=1e-6)
    yaw = truth["imu_yaw_rad"][::2][(tq >= 1.5 - 1e-9) & (tq < 2.5 - 1e-9)]
    np.testing.assert_allclose(ep.inputs["yaw_since_start"][:, 0], yaw - yaw[0], atol=5e-4)
    assert (ep.inputs["last_command"][0] == 0).all()
    q0 = int(round(ep.times[0] * 25))
    np.testing.assert_allclose(ep.inputs["last_command"][1:4], truth["root_command"][q0:q0 + 3], atol=1e-6)
    np.testing.assert_allclose(ep.root_command[0, 3], truth["root_command"][q0 + 3], atol=1e-6)
    assert np.isnan(ep.root_command[-1, 2:]).all()  # past the segment's end
    # Images, qpos are the recording's at those times.
    assert np.array_equal(ep.images[3, 1], synthetic.frame(ep.times[3], HW, truth["period_s"], 1))
    names = truth["names"]
    k = int(np.argmin(np.abs(truth["joint_t"] - ep.times[0])))
    np.testing.assert_allclose(ep.qpos[0], truth["joint_q"][k, [names.index(j) for j in STATE]], atol=1e-6)
    # Chunk steps after the segment's end (2.5 s) are invalid: they are the next skill's actions.
    for i in (0, 10, len(ep) - 1):
        n_ok = int(np.floor((2.5 - ep.times[i]) * 25 + 1e-6)) + 1  # steps t + k/25 ≤ 2.5 s
        assert np.isfinite(ep.actions[i, :n_ok]).all() and np.isnan(ep.actions[i, n_ok:]).all()
    cols = [names.index(j) for j in ACT]
    q = int(round(ep.times[0] * 25))
    np.testing.assert_allclose(ep.actions[0, 5], truth["q_ref"][q + 5, cols], atol=1e-6)
    # The feature-loss frame stays inside the segment.
    assert ep.future.max() == len(ep) - 1 and (ep.segment == 0).all()
    # Any ground truth: also the unfinished pick at the end (3.2 s → end of recording), its own segment.
    sd = D.read_skill_episodes([p], "pick", None, **KW)
    (ep,) = sd.episodes
    assert [(s.start_s, s.ground_truth) for s in sd.segments] == [(1.5, "completed"), (3.2, None)]
    assert ep.intervals[1][0] == 3.2 and set(ep.segment.tolist()) == {0, 1}
    first1 = int(np.flatnonzero(ep.segment == 1)[0])
    assert ep.times[first1] >= 3.2 and ep.future[first1 - 1] == first1 - 1  # clamped at segment 0's end
    assert ep.future[first1] > first1
    # A new segment restarts the skill's clock, yaw and previous command.
    for k in (0, first1):
        assert ep.inputs["time_since_start"][k, 0] == 0 and ep.inputs["yaw_since_start"][k, 0] == 0
        assert (ep.inputs["last_command"][k] == 0).all()
    assert ep.inputs["time_since_start"][first1 - 1, 0] == pytest.approx(0.96, abs=1e-6)
    # Frame stride applies after cropping.
    assert len(D.read_skill_episodes([p], "push", frame_stride=5, **KW).episodes[0]) == 5


def test_crop_errors_are_named(tmp_path, demo):
    p, _ = demo
    bare = tmp_path / "no_events.mcap"
    _write(bare, steps=None, duration_s=1.0)
    with pytest.raises(D.DatasetError, match=r"no_events.mcap: no /supervisor/events: not a recording of a task pipeline"):
        D.read_skill_episodes([p, bare], "pick", **KW)
    with pytest.raises(D.DatasetError, match=r"skill 'wave' never ran in the 1 recording\(s\) \(steps found: "
                                            r"pick: completed ×1, unfinished ×1; place: failed ×1; push: completed ×1\)"):
        D.read_skill_episodes([p], "wave", **KW)
    with pytest.raises(D.DatasetError, match=r"skill 'place' ran 1 time\(s\) .* no step of it ended with ground_truth "
                                            r"completed \(found: place: failed ×1\); --ground-truth any"):
        D.read_skill_episodes([p], "place", **KW)
    assert len(D.read_skill_episodes([p], "place", frozenset({"failed"}), **KW).episodes[0]) > 0
    # The step is logged but the recording has no frames then: no valid samples.
    late = tmp_path / "late.mcap"
    _write(late, steps=[("push", 0.2, 0.5, "completed"), ("pick", 5.0, 6.0, "completed")], duration_s=1.0)
    with pytest.raises(D.DatasetError, match=r"skill 'pick': no valid samples in its 1 segment\(s\): .*late.mcap: "
                                            r"no /hit/q_ref step in the intervals 5.00–6.00 s"):
        D.read_skill_episodes([late], "pick", **KW)
    # A recording where the skill didn't run is skipped when another has it.
    other = tmp_path / "push_only.mcap"
    _write(other, steps=[("push", 0.2, 0.8, "completed")], duration_s=1.0)
    sd = D.read_skill_episodes([p, other], "pick", **KW)
    assert sd.per_file[str(other)]["skipped"] == "never ran" and len(sd.episodes) == 1
    with pytest.raises(D.DatasetError, match="no recordings given"):
        D.read_skill_episodes([], "pick", **KW)


@pytest.mark.recording
@pytest.mark.skipif(not os.environ.get("G1RT_HIT_DEMOS"), reason="set G1RT_HIT_DEMOS to a folder of task recordings")
def test_crop_real_demos():
    files = sorted(Path(os.environ["G1RT_HIT_DEMOS"]).glob("*.mcap"))
    assert files
    for skill in ("push", "pick", "place"):
        try:
            sd = D.read_skill_episodes(files, skill, None, image_hw=(240, 320), frame_stride=5, **KW)
        except D.DatasetError as e:
            assert "never ran" in str(e)
            continue
        for ep in sd.episodes:
            assert len(ep) > 0 and all(np.isfinite(v).all() for v in ep.inputs.values())
            assert np.isfinite(ep.actions[:, 0, :14]).all() and np.isfinite(ep.root_command[:, 0]).all()
            lo, hi = np.array(ep.intervals)[ep.segment].T
            assert (ep.times >= lo - 1e-9).all() and (ep.times < hi).all()


def test_held_out_split_is_by_episode_deterministic_and_disjoint():
    names = [f"/d/trial_{k:03d}_seed{1000 + k}.mcap" for k in range(41)]
    tr, held = D.split_by_episode(names, 0.15)
    assert len(held) == 6 and len(tr) == 35 and not set(tr) & set(held) and set(tr) | set(held) == set(names)
    assert [Path(f).name[:9] for f in held] == ["trial_003", "trial_010", "trial_017", "trial_023", "trial_030",
                                                "trial_037"]  # evenly spaced in file-name order
    rev = list(reversed(names))
    assert D.split_by_episode(rev, 0.15) == (tr, held)  # the order given doesn't matter
    assert D.split_by_episode(names + names[:3], 0.15) == (tr, held)  # nor duplicates
    assert D.split_by_episode(names[:2], 0.15) == ([names[0]], [names[1]])  # at least one of two
    assert D.split_by_episode(names[:5], 0.15)[1] == [names[2]]
    assert D.split_by_episode(names[:1], 0.15) == ([names[0]], [])  # a single recording: nothing to hold out
    assert D.split_by_episode(names[:5], 0.0) == (names[:5], [])
    assert len(D.split_by_episode(names[:3], 0.9)[0]) == 1  # never every recording


def test_image_size_from_the_recordings_and_mixed_sizes_refused(tmp_path):
    import train_skills as TS

    a, b, c = tmp_path / "trial_000_seed0.mcap", tmp_path / "trial_001_seed1.mcap", tmp_path / "trial_002_seed2.mcap"
    for p, hw in ((a, (96, 128)), (b, (96, 128)), (c, (48, 64))):
        _write(p, duration_s=1.0, hw=hw)
    assert D.frame_hw(a, CAMS) == {"cam_left": (96, 128), "cam_right": (96, 128)}
    hw, by = TS.image_size([str(a), str(b)], CAMS, None)
    assert hw == (96, 128) and by == {(96, 128): [str(a), str(b)]}
    with pytest.raises(TS.SkillsError, match=r"recordings of different camera sizes: 64×48 \(W×H\): trial_002_seed2.mcap; "
                                             r"128×96 \(W×H\): trial_000_seed0.mcap, trial_001_seed1.mcap .* --image-hw"):
        TS.image_size([str(a), str(b), str(c)], CAMS, None)
    assert TS.image_size([str(a), str(c)], CAMS, [60, 80])[0] == (60, 80)  # given: frames are resized to it
    assert D.recording_finished(a)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(a.read_bytes()[: a.stat().st_size // 2])  # a recording still being written
    assert not D.recording_finished(cut)


def test_manifest_says_what_made_the_models_and_what_they_need():
    import tomllib

    import train_skills as TS

    files = ["build/demos/v1/trial_000_seed1000.mcap", "build/demos/v1/trial_001_seed1001.mcap"]
    text = TS.manifest_text("scripts/hit/train_skills.py --data build/demos/v1 --cpu", files, (96, 128),
                            {"pick": "out/pick.onnx"}, {"pick": [files[1]]}, "cpu")
    m = tomllib.loads(text)
    assert m == {"set": {"cameras.width_px": 128, "cameras.height_px": 96, "tracker.command_source": "skill",
                         "hit.mode": "temporal_ensemble"}}
    assert list(m["set"]) == ["cameras.width_px", "cameras.height_px", "tracker.command_source", "hit.mode"]
    assert "#   scripts/hit/train_skills.py --data build/demos/v1 --cpu\n" in text
    assert all(f"#   {f}\n" in text for f in files) and "held out (never trained on) for pick: trial_001_seed1001.mcap" in text


# The tests below need .venv-hit (PyTorch, onnx: scripts/hit/setup). Each is marked `torch`: scripts/test,
# which runs these files with the main .venv (no torch), leaves them out (-m "not torch"); run anywhere else
# without torch, each is skipped with this reason. The tests above need no torch.
try:
    import torch
except ModuleNotFoundError:
    torch = None


def needs_torch(f):
    return pytest.mark.torch(pytest.mark.skipif(torch is None, reason="needs .venv-hit (PyTorch, onnx: scripts/hit/setup)")(f))


@needs_torch
def test_train_skill_crops(tmp_path, demo):
    import train

    p, _ = demo
    res = train.main(["--tiny", "--data", str(p.parent), "--skill", "pick", "--image-hw", "64", "96", "--steps", "2",
                      "--batch", "2", "--threads", "1", "--out", str(tmp_path / "run"), "--log-every", "1"])
    d = res["data"]
    assert d["cropped_to_skill"] and d["segments"] == 1 and d["samples"] == 25 and d["ground_truth"] == ["completed"]
    res = train.main(["--tiny", "--data", str(p), "--skill", "pick", "--whole-episodes", "--image-hw", "64", "96",
                      "--steps", "1", "--batch", "2", "--threads", "1", "--out", str(tmp_path / "run2")])
    assert not res["data"]["cropped_to_skill"] and res["data"]["samples"] == 101
    with pytest.raises(D.DatasetError, match="no such file or folder"):
        train.main(["--tiny", "--data", str(tmp_path / "nope"), "--skill", "pick", "--out", str(tmp_path / "r3")])


@needs_torch
def test_train_skills_exports_models_the_pipeline_accepts(tmp_path):
    import onnx

    import train_skills as TS
    from export import default_verify_python

    demos = tmp_path / "demos"
    demos.mkdir()
    hw = (240, 320)  # task-g1's cameras
    for k in range(2):
        _write(demos / f"trial_{k:03d}_seed{k}.mcap", duration_s=3.2, hw=hw, seed=k,
               steps=[("push", 0.2, 1.0, "completed"), ("pick", 1.0, 2.0, "completed"), ("place", 2.0, 3.0, "completed")])
    out = tmp_path / "skills"
    s = TS.main(["--data", str(demos), "--tiny", "--steps", "2", "--batch", "2", "--out", str(out), "--eval-every", "1"])
    assert sorted(s["skills"]) == ["pick", "place", "push"] and not s["skipped"]
    summary = json.loads((out / "train_summary.json").read_text())
    # One of the two recordings is held out (the second in file-name order), for every skill.
    for skill, n in (("pick", 25), ("push", 20)):
        r = summary["skills"][skill]
        assert (r["samples_train"], r["samples_heldout"], r["episodes_train"], r["episodes_heldout"]) == (n, n, 1, 1)
        assert r["files_train"] == ["trial_000_seed0.mcap"] and r["files_heldout"] == ["trial_001_seed1.mcap"]
        assert r["steps"] == 2 and r["batch"] == 2 and r["image_hw"] == [240, 320] and r["onnx_bytes"] > 0
        assert np.isfinite([r["final_train_l1"], r["final_heldout_l1"], r["final_heldout_l1_actions"],
                            r["final_heldout_l1_root_command"], r["best_heldout_l1"]]).all()
        assert r["best_heldout_step"] in (1, 2) and r["wall_s"] > 0 and r["s_per_step"] > 0 and r["samples_per_s"] > 0
        assert r["plot"] == str(out / f"{skill}_loss.png") and (out / f"{skill}_loss.png").stat().st_size > 0
        log = [json.loads(x) for x in (out / "runs" / skill / "train_log.jsonl").read_text().splitlines()]
        ev = [x for x in log if x["kind"] == "eval"]
        assert [x["step"] for x in ev] == [1, 2] and all(x["heldout_samples_eval"] == n for x in ev)
        assert {"train_l1", "heldout_l1", "heldout_l1_actions", "heldout_l1_root_command"} <= set(ev[0])
    assert summary["size"] == "tiny" and summary["ground_truth"] == ["completed"] and summary["image_hw"] == [240, 320]
    import tomllib

    m = tomllib.loads((out / "skills.toml").read_text())
    assert m["set"] == {"cameras.width_px": 320, "cameras.height_px": 240, "tracker.command_source": "skill",
                        "hit.mode": "temporal_ensemble"}
    assert str(demos / "trial_001_seed1.mcap") in (out / "skills.toml").read_text()
    py = default_verify_python()
    pc = TS.pipeline_contract(TS.DEFAULT_PIPELINE)
    for skill in ("push", "pick", "place"):
        f = out / f"{skill}.onnx"
        r = summary["skills"][skill]
        assert r["onnx"] == str(f) and r["contract_ok"] and r["pipeline_problems"] == []
        assert np.isfinite([r["loss_first"], r["loss_last"]]).all() and r["params"] > 0
        v = subprocess.run([py, str(HERE / "verify_onnx.py"), str(f), "--json"], capture_output=True, text=True)
        assert v.returncode == 0 and json.loads(v.stdout.strip().splitlines()[-1])["contract_ok"], v.stderr
        md = {p.key: p.value for p in onnx.load(str(f)).metadata_props}
        assert md["g1rt.skill"] == skill and json.loads(md["g1rt.image_hw"]) == [240, 320]
        assert json.loads(md["g1rt.cameras"]) == pc["cameras"] == ["cam_left", "cam_right"]
        assert json.loads(md["g1rt.state_joints"]) == C.robot_joints()
        act, mask = json.loads(md["g1rt.action_joints"]), json.loads(md["g1rt.joint_mask"])
        assert [j for j, m in zip(act, mask) if m] == pc["external_joints"]
        assert "train_skills" in md["g1rt.made_by"] or "pytest" in md["g1rt.made_by"]
    # The pipeline check catches what services/mid/hit would refuse.
    toml = (C.ROOT / "config/pipelines/task-g1.toml").read_text()
    other = tmp_path / "vga.toml"
    other.write_text(toml.replace("width_px = 320", "width_px = 640").replace("height_px = 240", "height_px = 480")
                     .replace('robot = "config', f'robot = "{C.ROOT}/config'))
    probs = TS.pipeline_problems({"pick": out / "pick.onnx"}, TS.pipeline_contract(other))
    assert any("image_hw [240, 320], the pipeline renders [480, 640]" in x for x in probs["pick"])
    probs = TS.pipeline_problems({"push": out / "pick.onnx"}, pc)
    assert probs["push"] == ["g1rt.skill = 'pick', expected 'push'"]


@needs_torch
def test_train_skills_missing_skill(tmp_path):
    import train_skills as TS

    demos = tmp_path / "demos"
    demos.mkdir()
    _write(demos / "a.mcap", steps=[("push", 0.2, 1.0, "completed"), ("pick", 1.0, 1.6, "failed")], duration_s=1.6)
    with pytest.raises(TS.SkillsError, match=r"no usable steps for pick \(its steps: pick: failed ×1\); place "
                                            r"\(its steps: none\)"):
        TS.main(["--data", str(demos), "--tiny", "--steps", "1", "--out", str(tmp_path / "o")])
    s = TS.main(["--data", str(demos), "--tiny", "--steps", "1", "--batch", "2", "--skip-missing",
                 "--out", str(tmp_path / "o"), "--pipeline", str(TS.DEFAULT_PIPELINE)])
    assert list(s["skills"]) == ["push"] and set(s["skipped"]) == {"pick", "place"}
    # The CLI reports errors in one line, exit status 2.
    r = subprocess.run([sys.executable, str(HERE / "train_skills.py"), "--data", str(demos), "--tiny",
                        "--skills", "wave", "--out", str(tmp_path / "o2")], capture_output=True, text=True)
    assert r.returncode == 2 and "train_skills: error: no usable steps for wave" in r.stderr


@needs_torch
def test_train_skills_image_size_comes_from_the_recordings(tmp_path):
    """Models at the recordings' camera size (not the pipeline's 320×240), the manifest sets the pipeline's
    cameras to it, and the exports pass the pipeline check with the manifest applied."""
    import onnx

    import train_skills as TS

    demos = tmp_path / "demos"
    demos.mkdir()
    for k in range(2):
        _write(demos / f"trial_{k:03d}_seed{k}.mcap", duration_s=2.0, hw=(48, 64), seed=k,
               steps=[("push", 0.2, 1.0, "completed"), ("pick", 1.0, 1.9, "completed")])
    out = tmp_path / "skills"
    s = TS.main(["--data", str(demos), "--tiny", "--skills", "pick", "--steps", "1", "--batch", "2", "--out", str(out)])
    md = {p.key: p.value for p in onnx.load(str(out / "pick.onnx")).metadata_props}
    assert json.loads(md["g1rt.image_hw"]) == [48, 64] and s["image_hw"] == [48, 64]
    assert s["skills"]["pick"]["pipeline_problems"] == [] and s["manifest_set"]["cameras.width_px"] == 64
    assert "cameras.height_px\" = 48" in (out / "skills.toml").read_text()
    # A recording still being written is refused by name, or left out with --skip-unfinished.
    (demos / "trial_002_seed2.mcap").write_bytes((demos / "trial_000_seed0.mcap").read_bytes()[:5000])
    with pytest.raises(TS.SkillsError, match=r"unfinished recording\(s\) .*trial_002_seed2.mcap .*--skip-unfinished"):
        TS.main(["--data", str(demos), "--tiny", "--skills", "pick", "--steps", "1", "--out", str(out)])


@needs_torch
def test_cpu_and_paper_presets(tmp_path, demo):
    """--cpu is the measured CPU recipe; --paper-size stays the paper's (a few steps on the CPU as a smoke test)."""
    import train
    from presets import CPU_PRESET

    p, _ = demo
    res = train.main(["--cpu", "--data", str(p), "--skill", "pick", "--steps", "2", "--batch", "2",
                      "--out", str(tmp_path / "cpu")])
    c = res["config"]
    assert (c["backbone"], tuple(c["tiny_channels"]), c["hidden"], c["layers"]) == \
        ("tiny", CPU_PRESET["tiny_channels"], CPU_PRESET["hidden"], CPU_PRESET["layers"])
    assert c["image_hw"] == [48, 64]  # the frames' size
    assert (res["lr"], res["lr_schedule"], res["warmup_steps"], res["threads"]) == (CPU_PRESET["lr"], "cosine", CPU_PRESET["warmup_steps"], 2)
    assert train.lr_factor(50, 3000, "cosine", 100) == pytest.approx(0.5)
    assert train.lr_factor(100, 3000, "cosine", 100) == pytest.approx(1.0)
    assert train.lr_factor(3000, 3000, "cosine", 100) == pytest.approx(0.1)
    assert train.lr_factor(7, 10, "constant", 0) == 1.0
    res = train.main(["--data", str(p), "--skill", "pick", "--steps", "2", "--batch", "2", "--threads", "1",
                      "--out", str(tmp_path / "paper")])
    c = res["config"]
    assert (c["backbone"], c["hidden"], c["ff"], c["layers"], c["heads"], c["chunk"]) == ("resnet18", 512, 512, 6, 8, 50)
    assert (res["lr"], res["lr_schedule"], res["warmup_steps"], res["preset"]) == (1e-5, "constant", 0, "paper")
    assert res["samples_per_s"] > 0 and np.isfinite(res["last"]["loss"]) and res["params"] > 10_000_000
