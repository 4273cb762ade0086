"""Tests of the Python side of the HIT skill layer. All of them run under .venv-hit:

  .venv-hit/bin/python -m pytest scripts/hit/test_hit.py -q

scripts/test (and so CI) runs those that need no torch with the main .venv (-m "not torch and not recording").

The torch-vs-ONNX-Runtime check uses the repo's main venv (.venv, ONNX Runtime 1.31.1) when it exists.
Set G1RT_HIT_MCAP=FILE to also read a real recording (e.g. one made by scripts/start --record).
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


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    p = tmp_path_factory.mktemp("mcap") / "synthetic.mcap"
    truth = synthetic.write(p, duration_s=3.0, image_hw=HW, row_padding=5)
    return p, truth


def test_default_joints():
    assert len(STATE) == 29 and STATE[0] == "left_hip_pitch_joint" and STATE[-1] == "right_wrist_yaw_joint"
    assert len(ACT) == 17 and ACT[:7] == STATE[15:22] and ACT[7:14] == STATE[22:29] and ACT[14:] == STATE[12:15]
    assert C.default_mask(ACT) == [1] * 14 + [0] * 3


def test_reader_samples_match_what_was_written(rec):
    p, truth = rec
    ep = D.read_episode(p, STATE, ACT, CAMS, chunk=50, rate_hz=25.0)
    assert ep.action_topic == "/hit/q_ref"
    n = len(truth["frame_t"])  # every frame pair has a joint state and at least its first action step
    assert len(ep) == n
    assert ep.images.shape == (n, 2, HW[0], HW[1], 3) and ep.images.dtype == np.uint8
    assert ep.qpos.shape == (n, 29) and ep.actions.shape == (n, 50, 17)
    # Frames: decoded rgb8 with a padded row step, left and right are the right cameras.
    for i in (0, 7, n - 1):
        t = truth["frame_t"][i]
        assert abs(ep.times[i] - t) < 1e-9
        assert np.array_equal(ep.images[i, 0], synthetic.frame(t, HW, truth["period_s"], 0))
        assert np.array_equal(ep.images[i, 1], synthetic.frame(t, HW, truth["period_s"], 1))
    # qpos at a frame time = the joint state at that time (joint states at 50 Hz include every frame time).
    names = truth["names"]
    for i in (0, 10, n - 1):
        k = int(np.argmin(np.abs(truth["joint_t"] - ep.times[i])))
        np.testing.assert_allclose(ep.qpos[i], truth["joint_q"][k, [names.index(j) for j in STATE]], atol=1e-6)
    # Action chunk k = q_ref at t + k/25 s, by name (q_ref has all 29 names; positions only for the 17 driven).
    cols = [names.index(j) for j in ACT]
    i = 5
    for k in (0, 1, 49):
        if i + k < len(truth["q_ref_t"]):
            np.testing.assert_allclose(ep.actions[i, k], truth["q_ref"][i + k, cols], atol=1e-6)
    # Past the recording's end: invalid (NaN), not extrapolated.
    last = len(truth["q_ref_t"]) - 1
    assert np.isfinite(ep.actions[0]).all()
    assert np.isnan(ep.actions[n - 1, 1:]).all() and np.isfinite(ep.actions[n - 1, 0]).all()
    assert np.isfinite(ep.actions[last - 10, :11]).all() and np.isnan(ep.actions[last - 10, 11:]).all()
    # Feature-loss target: the frame one chunk (2 s) later, clamped to the last.
    assert ep.future[0] == 50 and ep.future[n - 1] == n - 1


def test_reader_between_samples_interpolates(tmp_path):
    p = tmp_path / "r.mcap"
    truth = synthetic.write(p, duration_s=2.0, image_hw=HW, camera_rate_hz=20.0, q_ref_rate_hz=50.0,
                            q_ref_topic="/tracker/motion_goal")
    ep = D.read_episode(p, STATE, ACT, CAMS)
    assert ep.action_topic == "/tracker/motion_goal"
    names = truth["names"]
    c = names.index(ACT[0])
    t = ep.times[3] + 7 / 25.0
    np.testing.assert_allclose(ep.actions[3, 7, 0], np.interp(t, truth["q_ref_t"], truth["q_ref"][:, c]), atol=1e-9)


def test_reader_missing_positions_are_invalid(tmp_path):
    # q_ref carries positions only for the arms: the waist action dims are invalid everywhere.
    p = tmp_path / "arms.mcap"
    synthetic.write(p, duration_s=2.0, image_hw=HW, q_ref_driven=C.arm_joints())
    ep = D.read_episode(p, STATE, ACT, CAMS)
    assert np.isnan(ep.actions[..., 14:]).all() and np.isfinite(ep.actions[0, :, :14]).all()
    st = D.statistics([ep])
    assert st["action_mean"][14:].tolist() == [0.0] * 3 and st["action_std"][14:].tolist() == [1.0] * 3


def test_reader_skips_an_action_topic_without_positions(tmp_path):
    p = tmp_path / "walk.mcap"
    synthetic.write(p, duration_s=2.0, image_hw=HW, q_ref_topic="/tracker/targets", empty_goal_topic="/tracker/motion_goal")
    assert D.read_episode(p, STATE, ACT, CAMS).action_topic == "/tracker/targets"
    with pytest.raises(D.DatasetError, match="no positions for the action joints in /tracker/motion_goal"):
        D.read_episode(p, STATE, ACT, CAMS, action_topic="/tracker/motion_goal")


def test_reader_errors_are_clear(tmp_path, rec):
    p, _ = rec
    with pytest.raises(D.DatasetError, match="no camera topics"):
        D.read_episode(p, STATE, ACT, ["cam_left", "cam_top"])
    with pytest.raises(D.DatasetError, match="not in the message"):
        D.read_episode(p, STATE + ["no_such_joint"], ACT, CAMS)
    with pytest.raises(D.DatasetError, match="no /tracker/targets"):
        D.read_episode(p, STATE, ACT, CAMS, action_topic="/tracker/targets")
    # Without cameras, only on request: black frames at the action rate.
    ep = D.read_episode(p, STATE, ACT, ["cam_left", "cam_top"], image_hw=HW, allow_missing_cameras=True)
    assert ep.images.shape[1:] == (2, HW[0], HW[1], 3) and not ep.images.any()


def test_statistics(rec):
    p, _ = rec
    ep = D.read_episode(p, STATE, ACT, CAMS)
    st = D.statistics([ep], 1e-2)
    assert st["qpos_std"].min() >= 1e-2  # legs don't move: clipped
    np.testing.assert_allclose(st["qpos_mean"], ep.qpos.astype(np.float64).mean(axis=0), atol=1e-9)
    a = ep.actions.reshape(-1, 17).astype(np.float64)
    np.testing.assert_allclose(st["action_mean"], np.nanmean(a, axis=0), atol=1e-9)
    np.testing.assert_allclose(st["action_std"], np.maximum(np.nanstd(a, axis=0), 1e-2), atol=1e-9)


@pytest.mark.recording
@pytest.mark.skipif(not os.environ.get("G1RT_HIT_MCAP"), reason="set G1RT_HIT_MCAP to a recording")
def test_reader_real_recording():
    ep = D.read_episode(os.environ["G1RT_HIT_MCAP"], STATE, ACT, CAMS, image_hw=(240, 320), allow_missing_cameras=True)
    assert len(ep) > 0 and np.isfinite(ep.qpos).all() and np.isfinite(ep.actions[:, 0]).all()


# --- model, export, contract ---------------------------------------------------------------------------------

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
def test_model_shapes_and_losses():
    from hit import HIT, HITConfig

    cfg = HITConfig.tiny(image_hw=(64, 96))
    m = HIT(cfg)
    q, img = torch.randn(3, 29), torch.rand(3, 2, 3, 64, 96)
    assert m(q, img).shape == (3, 50, 17)
    assert m.n_img == 2 * 2 * 3  # 64×96 / 32 = 2×3 per camera, side by side
    acts, valid = torch.randn(3, 50, 17), torch.ones(3, 50, 17, dtype=torch.bool)
    valid[:, 40:] = False
    out = m.losses(q, img, acts, valid, torch.rand(3, 2, 3, 64, 96))
    assert set(out) == {"l1", "feature", "loss"}
    assert torch.isclose(out["loss"], out["l1"] + 0.005 * out["feature"])
    out["loss"].backward()


@needs_torch
def test_paper_config_defaults():
    from hit import HITConfig

    c = HITConfig.paper()
    assert (c.chunk, c.hidden, c.ff, c.layers, c.heads, c.backbone, c.feature_loss_weight) == (50, 512, 512, 6, 8, "resnet18", 0.005)


def _verify_python() -> str:
    from export import default_verify_python

    return default_verify_python()


@needs_torch
def test_export_round_trip(tmp_path):
    import onnx

    from export import export_onnx
    from hit import HIT, HITConfig

    torch.manual_seed(0)
    cfg = HITConfig.tiny(image_hw=(64, 96))
    m = HIT(cfg)
    ctr = C.Contract(skill="pick", cameras=CAMS, image_hw=(64, 96), state_joints=STATE, action_joints=ACT,
                     joint_mask=C.default_mask(ACT), qpos_mean=[0.1] * 29, qpos_std=[0.5] * 29,
                     action_mean=[0.2] * 17, action_std=[0.3] * 17, made_by="test_hit.py")
    out = tmp_path / "m.onnx"
    info = export_onnx(m, ctr, out, verify=True, verify_python=_verify_python(), quiet=True)
    assert info["max_abs_diff"] < 1e-4 and info["contract_ok"]
    proto = onnx.load(str(out))
    md = {p.key: p.value for p in proto.metadata_props}
    assert set(C.KEYS) <= set(md)
    assert md["g1rt.contract"] == "hit/1" and md["g1rt.chunk"] == "50" and md["g1rt.rate_hz"] == "25"
    assert json.loads(md["g1rt.cameras"]) == CAMS and json.loads(md["g1rt.image_hw"]) == [64, 96]
    assert json.loads(md["g1rt.state_joints"]) == STATE and json.loads(md["g1rt.joint_mask"]) == [1] * 14 + [0] * 3
    back = C.Contract.from_metadata(md)
    assert back.action_std == [0.3] * 17 and back.made_by == "test_hit.py"
    assert proto.opset_import[0].version >= 17
    dims = lambda vi: [d.dim_value for d in vi.type.tensor_type.shape.dim]  # noqa: E731
    ins = {i.name: dims(i) for i in proto.graph.input}
    assert ins == {"qpos": [1, 29], "image": [1, 2, 3, 64, 96]}
    assert {o.name: dims(o) for o in proto.graph.output} == {"actions": [1, 50, 17]}
    # onnxruntime's view of the custom metadata (what the Rust side reads through ort).
    import onnxruntime as ort

    cm = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    assert cm["g1rt.skill"] == "pick" and json.loads(cm["g1rt.action_joints"]) == ACT


@needs_torch
def test_export_matches_onnxruntime_here(tmp_path):
    """torch vs onnxruntime in this venv too, on several random inputs."""
    import onnxruntime as ort

    from export import export_onnx, placeholder_stats
    from hit import HIT, HITConfig

    torch.manual_seed(1)
    m = HIT(HITConfig.tiny(image_hw=(64, 64))).eval()
    ctr = C.Contract(skill="s", cameras=CAMS, image_hw=(64, 64), state_joints=STATE, action_joints=ACT,
                     joint_mask=C.default_mask(ACT), **placeholder_stats(STATE, ACT))
    out = tmp_path / "m.onnx"
    export_onnx(m, ctr, out, verify=False, quiet=True)
    s = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    for k in range(3):
        q, img = torch.randn(1, 29), torch.rand(1, 2, 3, 64, 64)
        with torch.no_grad():
            ref = m(q, img).numpy()
        got = s.run(["actions"], {"qpos": q.numpy(), "image": img.numpy()})[0]
        assert np.abs(got - ref).max() < 1e-4


@needs_torch
def test_train_tiny_on_synthetic_and_export(tmp_path):
    import train

    res = train.main(["--tiny", "--synthetic", "1", "--synthetic-seconds", "3", "--image-hw", "64", "96",
                      "--steps", "3", "--batch", "4", "--out", str(tmp_path / "run"), "--export", str(tmp_path / "t.onnx"),
                      "--log-every", "1"])
    assert res["export"]["contract_ok"] and res["export"]["max_abs_diff"] < 1e-4
    ck = torch.load(res["checkpoint"], map_location="cpu", weights_only=False)
    assert ck["step"] == 3 and min(ck["stats"]["qpos_std"]) >= 1e-2 and len(ck["stats"]["action_mean"]) == 17
    # export.py from the checkpoint gives the same contract and statistics.
    from export import main as export_main

    export_main(["--checkpoint", res["checkpoint"], "--out", str(tmp_path / "e.onnx"), "--verify-python", _verify_python()])
    import onnx

    md = {p.key: p.value for p in onnx.load(str(tmp_path / "e.onnx")).metadata_props}
    assert json.loads(md["g1rt.qpos_std"]) == pytest.approx(ck["stats"]["qpos_std"])


@needs_torch
def test_contract_mismatch_set(tmp_path):
    import make_test_models

    files = make_test_models.build_all(tmp_path, "test")
    py = _verify_python()
    expect = {"ok_trivial.onnx": None, "one_camera.onnx": None, "wrong_joint_count.onnx": "input 'qpos' has shape",
              "no_metadata.onnx": "missing metadata key g1rt.contract", "image_hw_mismatch.onnx": "input 'image' has shape"}
    for name, msg in expect.items():
        assert files[name].stat().st_size <= 200_000
        r = subprocess.run([py, str(HERE / "verify_onnx.py"), str(files[name]), "--json"], capture_output=True, text=True)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        if msg is None:
            assert r.returncode == 0 and res["contract_ok"], res
        else:
            assert r.returncode == 1 and any(msg in p for p in res["problems"]), res
    import onnx

    md = {p.key: p.value for p in onnx.load(str(files["one_camera.onnx"])).metadata_props}
    assert json.loads(md["g1rt.cameras"]) == ["cam_left"]


@needs_torch
def test_committed_models_are_current():
    """config/skills/hit_tiny.onnx and config/skills/test/* exist, fit their budgets, and say what made them."""
    import onnx

    tiny = C.ROOT / "config/skills/hit_tiny.onnx"
    assert tiny.exists(), "config/skills/hit_tiny.onnx missing: scripts/hit/make_test_models.py makes it"
    assert tiny.stat().st_size < 5_000_000
    md = {p.key: p.value for p in onnx.load(str(tiny)).metadata_props}
    assert json.loads(md["g1rt.cameras"]) == CAMS and json.loads(md["g1rt.image_hw"]) == [240, 320]
    assert md["g1rt.made_by"] in (C.ROOT / "config/skills/README.md").read_text()
    for f in (C.ROOT / "config/skills/test").glob("*.onnx"):
        assert f.stat().st_size <= 200_000
