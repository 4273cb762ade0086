"""Tests of the Python side of the HIT skill layer (contract hit/2). All of them run under .venv-hit:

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


def test_contract_tables_and_refusals():
    assert C.CONTRACT == "hit/2"
    assert C.ALLOWED_INPUT_NAMES == ("image", "qpos", "qvel", "gyro", "gravity", "yaw_since_start", "last_command",
                                     "time_since_start") == C.HIT_INPUTS
    sizes = dict(n_cam=2, hw=(240, 320), n_state=29, n_action=17, chunk=50)
    shapes = {s.name: C.shape_of(s, **sizes) for s in C.ALLOWED_INPUTS}
    assert shapes == {"image": [1, 2, 3, 240, 320], "qpos": [1, 29], "qvel": [1, 29], "gyro": [1, 3],
                      "gravity": [1, 3], "yaw_since_start": [1, 1], "last_command": [1, 3], "time_since_start": [1, 1]}
    assert all(s.meaning for s in C.ALLOWED_INPUTS + C.OUTPUTS)
    assert {s.name: C.shape_of(s, **sizes) for s in C.OUTPUTS} == {"actions": [1, 50, 17], "root_command": [1, 50, 3]}
    assert C.OUTPUT_NAMES == ("actions", "root_command")
    with pytest.raises(ValueError, match=r"\['object_poses'\] are not allowed skill inputs"):
        C.check_inputs(["image", "qpos", "object_poses"])
    with pytest.raises(ValueError, match="'base_pos' is not an allowed skill input"):
        C.input_spec("base_pos")
    ctr = C.Contract(skill="s", cameras=CAMS, image_hw=(240, 320), state_joints=STATE, action_joints=ACT,
                     joint_mask=C.default_mask(ACT), made_by="test", stats={"qpos": {"mean": [0.0], "std": [1.0]}})
    md = ctr.metadata()
    assert set(C.KEYS) <= set(md) and not set(C.REMOVED_KEYS) & set(md)
    assert json.loads(md["g1rt.inputs"]) == list(C.HIT_INPUTS) and json.loads(md["g1rt.outputs"]) == ["actions", "root_command"]
    assert C.Contract.from_metadata(md) == ctr
    with pytest.raises(ValueError, match="'object_poses'"):
        C.Contract.from_metadata({**md, "g1rt.inputs": json.dumps(["image", "object_poses"])})
    with pytest.raises(ValueError, match=r"outputs exactly \['actions', 'root_command'\]"):
        C.Contract.from_metadata({**md, "g1rt.outputs": '["actions"]'})
    with pytest.raises(ValueError, match=r"g1rt.contract = 'hit/1': the runtime needs 'hit/2'.*export.py --checkpoint"):
        C.Contract.from_metadata({**md, "g1rt.contract": "hit/1"})
    with pytest.raises(ValueError, match=r"hit/1 keys \['g1rt.qpos_mean'\] present"):
        C.Contract.from_metadata({**md, "g1rt.qpos_mean": "[]"})


def test_reader_samples_match_what_was_written(rec):
    p, truth = rec
    ep = D.read_episode(p, STATE, ACT, CAMS, chunk=50, rate_hz=25.0)
    n = len(truth["q_ref_t"])  # one sample per skill step (/hit/q_ref timestamp)
    assert len(ep) == n and np.allclose(ep.times, truth["q_ref_t"], atol=1e-9)
    assert ep.images.shape == (n, 2, HW[0], HW[1], 3) and ep.images.dtype == np.uint8
    assert ep.actions.shape == (n, 50, 17) and ep.root_command.shape == (n, 50, 3)
    assert list(ep.inputs) == list(C.HIT_INPUTS[1:])
    assert {k: v.shape[1] for k, v in ep.inputs.items()} == {"qpos": 29, "qvel": 29, "gyro": 3, "gravity": 3,
                                                             "yaw_since_start": 1, "last_command": 1 * 3,
                                                             "time_since_start": 1}
    # Frames: decoded rgb8 with a padded row step, left and right are the right cameras.
    for i in (0, 7, n - 1):
        t = truth["frame_t"][i]
        assert abs(ep.times[i] - t) < 1e-9
        assert np.array_equal(ep.images[i, 0], synthetic.frame(t, HW, truth["period_s"], 0))
        assert np.array_equal(ep.images[i, 1], synthetic.frame(t, HW, truth["period_s"], 1))
    # qpos, qvel, gyro, gravity at a step = the robot state at that time (50 Hz states include every step).
    names = truth["names"]
    cols_s = [names.index(j) for j in STATE]
    for i in (0, 10, n - 1):
        k = int(np.argmin(np.abs(truth["joint_t"] - ep.times[i])))
        np.testing.assert_allclose(ep.inputs["qpos"][i], truth["joint_q"][k, cols_s], atol=1e-6)
        np.testing.assert_allclose(ep.inputs["qvel"][i], truth["joint_qd"][k, cols_s], atol=1e-6)
        np.testing.assert_allclose(ep.inputs["gyro"][i], truth["imu_gyro"][k], atol=1e-6)
        np.testing.assert_allclose(ep.inputs["gravity"][i], truth["imu_gravity"][k], atol=1e-6)
    assert np.abs(ep.inputs["qvel"][:, 15:]).max() > 0.1  # the arms move: velocities are really read
    np.testing.assert_allclose(np.linalg.norm(ep.inputs["gravity"], axis=1), 1.0, atol=1e-6)
    # The skill's clock, yaw and previous command (one segment from the recording's start).
    np.testing.assert_allclose(ep.inputs["time_since_start"][:, 0], ep.times - ep.times[0], atol=1e-6)
    np.testing.assert_allclose(ep.inputs["yaw_since_start"][:, 0], truth["imu_yaw_rad"][::2], atol=5e-4)
    assert ep.inputs["yaw_since_start"][0, 0] == 0.0 and np.ptp(ep.inputs["yaw_since_start"]) > 0.1
    assert (ep.inputs["last_command"][0] == 0).all()
    np.testing.assert_allclose(ep.inputs["last_command"][1:], truth["root_command"][:-1], atol=1e-6)
    # Chunk k = q_ref and the root command at t + k/25 s, by name (q_ref has all 29 names; positions only
    # for the 17 driven).
    cols = [names.index(j) for j in ACT]
    i = 5
    for k in (0, 1, 49):
        np.testing.assert_allclose(ep.actions[i, k], truth["q_ref"][i + k, cols], atol=1e-6)
        np.testing.assert_allclose(ep.root_command[i, k], truth["root_command"][i + k], atol=1e-6)
    # Past the recording's end: invalid (NaN), not extrapolated.
    last = n - 1
    assert np.isfinite(ep.actions[0]).all() and np.isfinite(ep.root_command[0]).all()
    assert np.isnan(ep.actions[last, 1:]).all() and np.isfinite(ep.actions[last, 0]).all()
    assert np.isfinite(ep.actions[last - 10, :11]).all() and np.isnan(ep.actions[last - 10, 11:]).all()
    assert np.isnan(ep.root_command[last - 10, 11:]).all() and np.isfinite(ep.root_command[last - 10, :11]).all()
    # Feature-loss target: the sample one chunk (2 s) later, clamped to the last.
    assert ep.future[0] == 50 and ep.future[n - 1] == n - 1


def test_reader_yaw_since_start_at_a_constant_rate(tmp_path):
    """A tilted IMU turning about the world's vertical at 0.5 rad/s: yaw_since_start = 0.5 · t, whatever the
    tilt (the gyro's own z axis sees only part of the turn)."""
    p = tmp_path / "turn.mcap"
    truth = synthetic.write(p, duration_s=2.0, image_hw=HW, tilt_rad=(0.3, -0.4), imu_yaw_rate_rad_s=0.5)
    ep = D.read_episode(p, STATE, ACT, CAMS)
    t = ep.inputs["time_since_start"][:, 0]
    np.testing.assert_allclose(ep.inputs["yaw_since_start"][:, 0], 0.5 * t, atol=1e-5)
    assert abs(ep.inputs["yaw_since_start"][-1, 0] - 1.0) < 1e-5
    naive = ep.inputs["gyro"][:, 2] * t
    assert abs(naive[-1] - 1.0) > 0.05  # the projection on the world's vertical matters
    np.testing.assert_allclose(ep.inputs["gravity"][0], truth["imu_gravity"][0], atol=1e-6)


def test_reader_between_samples_interpolates(tmp_path):
    # Joint states and IMU at 30 Hz, cameras at 20 Hz: states interpolated to the 25 Hz steps, the frame
    # is each camera's latest at or before the step.
    p = tmp_path / "r.mcap"
    truth = synthetic.write(p, duration_s=2.0, image_hw=HW, camera_rate_hz=20.0, joint_rate_hz=30.0)
    ep = D.read_episode(p, STATE, ACT, CAMS)
    names = truth["names"]
    c = names.index(ACT[0])
    i = 7
    np.testing.assert_allclose(ep.inputs["qpos"][i, STATE.index(ACT[0])],
                               np.interp(ep.times[i], truth["joint_t"], truth["joint_q"][:, c]), atol=1e-9)
    np.testing.assert_allclose(ep.inputs["gyro"][i, 2], np.interp(ep.times[i], truth["imu_t"], truth["imu_gyro"][:, 2]),
                               atol=1e-9)
    tf = truth["frame_t"][truth["frame_t"] <= ep.times[i] + 1e-9].max()
    assert np.array_equal(ep.images[i, 0], synthetic.frame(tf, HW, truth["period_s"], 0)) and tf < ep.times[i]


def test_reader_missing_positions_are_invalid(tmp_path):
    # q_ref carries positions only for the arms: the waist action dims are invalid everywhere.
    p = tmp_path / "arms.mcap"
    synthetic.write(p, duration_s=2.0, image_hw=HW, q_ref_driven=C.arm_joints())
    ep = D.read_episode(p, STATE, ACT, CAMS)
    assert np.isnan(ep.actions[..., 14:]).all() and np.isfinite(ep.actions[0, :, :14]).all()
    st = D.statistics([ep])
    assert st["actions"]["mean"][14:].tolist() == [0.0] * 3 and st["actions"]["std"][14:].tolist() == [1.0] * 3


def test_reader_refuses_recordings_without_the_hit2_topics(tmp_path):
    for topic, kw in (("/robot/imu", {"imu": False}), ("/hit/root_command", {"root_command": False})):
        p = tmp_path / f"old_{kw and list(kw)[0]}.mcap"
        synthetic.write(p, duration_s=1.0, image_hw=HW, **kw)
        with pytest.raises(D.DatasetError, match=f"no {topic} .*predates the hit/2 skill inputs: record it again "
                                                 "with the current recorder"):
            D.read_episode(p, STATE, ACT, CAMS)


def test_reader_errors_are_clear(tmp_path, rec):
    p, _ = rec
    with pytest.raises(D.DatasetError, match="no camera topics"):
        D.read_episode(p, STATE, ACT, ["cam_left", "cam_top"])
    with pytest.raises(D.DatasetError, match="not in the message"):
        D.read_episode(p, STATE + ["no_such_joint"], ACT, CAMS)
    # Without cameras, only on request: black frames at the skill steps.
    ep = D.read_episode(p, STATE, ACT, ["cam_left", "cam_top"], image_hw=HW, allow_missing_cameras=True)
    assert ep.images.shape[1:] == (2, HW[0], HW[1], 3) and not ep.images.any() and len(ep) == 76


def test_statistics(rec):
    p, _ = rec
    ep = D.read_episode(p, STATE, ACT, CAMS)
    st = D.statistics([ep], 1e-2)
    assert set(st) == set(C.HIT_INPUTS[1:]) | {"actions", "root_command"}
    assert st["qpos"]["std"].min() >= 1e-2  # legs don't move: clipped
    for name, x in ep.inputs.items():
        np.testing.assert_allclose(st[name]["mean"], x.astype(np.float64).mean(axis=0), atol=1e-6)
        np.testing.assert_allclose(st[name]["std"], np.maximum(x.astype(np.float64).std(axis=0), 1e-2), atol=1e-6)
    a = ep.actions.reshape(-1, 17).astype(np.float64)
    np.testing.assert_allclose(st["actions"]["mean"], np.nanmean(a, axis=0), atol=1e-9)
    np.testing.assert_allclose(st["actions"]["std"], np.maximum(np.nanstd(a, axis=0), 1e-2), atol=1e-9)
    r = ep.root_command.reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(st["root_command"]["mean"], np.nanmean(r, axis=0), atol=1e-9)


@pytest.mark.recording
@pytest.mark.skipif(not os.environ.get("G1RT_HIT_MCAP"), reason="set G1RT_HIT_MCAP to a recording")
def test_reader_real_recording():
    ep = D.read_episode(os.environ["G1RT_HIT_MCAP"], STATE, ACT, CAMS, image_hw=(240, 320), allow_missing_cameras=True)
    assert len(ep) > 0 and all(np.isfinite(v).all() for v in ep.inputs.values())
    assert np.isfinite(ep.actions[:, 0]).any(axis=-1).all() and np.isfinite(ep.root_command[:, 0]).all()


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


PROPRIO_DIM = 29 + 29 + 3 + 3 + 1 + 3 + 1


@needs_torch
def test_model_shapes_and_losses():
    from hit import HIT, HITConfig

    cfg = HITConfig.tiny(image_hw=(64, 96))
    assert cfg.proprio_inputs == list(C.HIT_INPUTS[1:]) and cfg.proprio_dim == PROPRIO_DIM and cfg.out_dim == 20
    m = HIT(cfg)
    x, img = torch.randn(3, PROPRIO_DIM), torch.rand(3, 2, 3, 64, 96)
    assert m(x, img).shape == (3, 50, 17 + 3)
    assert m.n_img == 2 * 2 * 3  # 64×96 / 32 = 2×3 per camera, side by side
    tgt, valid = torch.randn(3, 50, 20), torch.ones(3, 50, 20, dtype=torch.bool)
    valid[:, 40:] = False
    out = m.losses(x, img, tgt, valid, torch.rand(3, 2, 3, 64, 96))
    assert set(out) == {"l1", "l1_actions", "l1_root_command", "feature", "loss"}
    assert torch.isclose(out["loss"], out["l1"] + 0.005 * out["feature"])
    assert torch.isclose(out["l1"], (out["l1_actions"] * 17 + out["l1_root_command"] * 3) / 20)
    out["loss"].backward()
    with pytest.raises(ValueError, match="'object_poses'"):
        HIT(HITConfig.tiny(image_hw=(64, 96), inputs=(*C.HIT_INPUTS, "object_poses")))


@needs_torch
def test_paper_config_defaults():
    from hit import HITConfig

    c = HITConfig.paper()
    assert (c.chunk, c.hidden, c.ff, c.layers, c.heads, c.backbone, c.feature_loss_weight) == (50, 512, 512, 6, 8, "resnet18", 0.005)
    assert c.inputs == C.HIT_INPUTS and c.command_dim == 3


def _verify_python() -> str:
    from export import default_verify_python

    return default_verify_python()


def _stats(state=STATE, act=ACT) -> dict:
    from export import placeholder_stats

    st = placeholder_stats(state, act)
    st["qvel"]["std"] = [2.0] * len(state)  # not all 1: the normalisation inside the graph is exercised
    st["time_since_start"] = {"mean": [3.0], "std": [1.5]}
    st["root_command"] = {"mean": [0.2, 0.0, 0.1], "std": [0.3, 0.05, 0.4]}
    return st


def _contract(hw, **kw) -> C.Contract:
    return C.Contract(**{"skill": "pick", "cameras": CAMS, "image_hw": hw, "state_joints": STATE, "action_joints": ACT,
                         "joint_mask": C.default_mask(ACT), "made_by": "test_hit.py", "stats": _stats(), **kw})


@needs_torch
def test_export_round_trip(tmp_path):
    import onnx

    from export import export_onnx
    from hit import HIT, HITConfig

    torch.manual_seed(0)
    m = HIT(HITConfig.tiny(image_hw=(64, 96)))
    out = tmp_path / "m.onnx"
    info = export_onnx(m, _contract((64, 96)), out, verify=True, verify_python=_verify_python(), quiet=True)
    assert info["max_abs_diff"] < 1e-4 and info["contract_ok"]
    assert set(info["max_abs_diff_per_output"]) == {"actions", "root_command"}
    proto = onnx.load(str(out))
    md = {p.key: p.value for p in proto.metadata_props}
    assert set(C.KEYS) <= set(md) and not set(C.REMOVED_KEYS) & set(md)
    assert md["g1rt.contract"] == "hit/2" and md["g1rt.chunk"] == "50" and md["g1rt.rate_hz"] == "25"
    assert json.loads(md["g1rt.inputs"]) == list(C.HIT_INPUTS)
    assert json.loads(md["g1rt.outputs"]) == ["actions", "root_command"]
    assert json.loads(md["g1rt.cameras"]) == CAMS and json.loads(md["g1rt.image_hw"]) == [64, 96]
    assert json.loads(md["g1rt.state_joints"]) == STATE and json.loads(md["g1rt.joint_mask"]) == [1] * 14 + [0] * 3
    assert json.loads(md["g1rt.stats"])["qvel"]["std"] == [2.0] * 29
    back = C.Contract.from_metadata(md)
    assert back.stats["root_command"]["std"] == [0.3, 0.05, 0.4] and back.made_by == "test_hit.py"
    assert proto.opset_import[0].version >= 17
    dims = lambda vi: [d.dim_value for d in vi.type.tensor_type.shape.dim]  # noqa: E731
    ins = [(i.name, dims(i)) for i in proto.graph.input]
    assert ins == [("image", [1, 2, 3, 64, 96]), ("qpos", [1, 29]), ("qvel", [1, 29]), ("gyro", [1, 3]),
                   ("gravity", [1, 3]), ("yaw_since_start", [1, 1]), ("last_command", [1, 3]),
                   ("time_since_start", [1, 1])]
    assert [(o.name, dims(o)) for o in proto.graph.output] == [("actions", [1, 50, 17]), ("root_command", [1, 50, 3])]
    # onnxruntime's view of the custom metadata (what the Rust side reads through ort).
    import onnxruntime as ort

    cm = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    assert cm["g1rt.skill"] == "pick" and json.loads(cm["g1rt.action_joints"]) == ACT


@needs_torch
def test_export_refuses_an_input_that_is_not_allowed(tmp_path):
    from export import export_onnx
    from hit import HIT, HITConfig

    m = HIT(HITConfig.tiny(image_hw=(64, 64)))
    for bad in ("object_poses", "base_pos"):
        with pytest.raises(ValueError, match=rf"\['{bad}'\] are not allowed skill inputs"):
            export_onnx(m, _contract((64, 64), inputs=[*C.HIT_INPUTS, bad]), tmp_path / "bad.onnx", verify=False,
                        quiet=True)
    assert not (tmp_path / "bad.onnx").exists()


@needs_torch
def test_export_matches_onnxruntime_here(tmp_path):
    """torch vs onnxruntime in this venv too, on several random raw inputs, for both outputs; the graph
    normalises its inputs and de-normalises its outputs with the baked-in statistics."""
    import onnxruntime as ort

    from export import RawIO, example_inputs, export_onnx
    from hit import HIT, HITConfig

    torch.manual_seed(1)
    m = HIT(HITConfig.tiny(image_hw=(64, 64))).eval()
    ctr = _contract((64, 64))
    out = tmp_path / "m.onnx"
    export_onnx(m, ctr, out, verify=False, quiet=True)
    s = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    wrapped = RawIO(m, ctr.stats).eval()
    st = ctr.stats
    for k in range(3):
        x = example_inputs(m.cfg, st, seed=10 + k)
        with torch.no_grad():
            ref_a, ref_r = (y.numpy() for y in wrapped(*(x[n] for n in C.HIT_INPUTS)))
            # By hand: normalise, run HIT, de-normalise.
            norm = [(x[n] - torch.tensor(st[n]["mean"])) / torch.tensor(st[n]["std"]) for n in C.HIT_INPUTS[1:]]
            y = m(torch.cat(norm, dim=-1).float(), x["image"])
        hand_r = y[..., 17:].numpy() * np.array(st["root_command"]["std"]) + np.array(st["root_command"]["mean"])
        np.testing.assert_allclose(ref_r, hand_r, atol=1e-5)
        got_a, got_r = s.run(["actions", "root_command"], {n: v.numpy() for n, v in x.items()})
        assert np.abs(got_a - ref_a).max() < 1e-4 and np.abs(got_r - ref_r).max() < 1e-4


@needs_torch
def test_train_tiny_on_synthetic_and_export(tmp_path):
    import train

    res = train.main(["--tiny", "--synthetic", "1", "--synthetic-seconds", "3", "--image-hw", "64", "96",
                      "--steps", "3", "--batch", "4", "--out", str(tmp_path / "run"), "--export", str(tmp_path / "t.onnx"),
                      "--log-every", "1"])
    assert res["export"]["contract_ok"] and res["export"]["max_abs_diff"] < 1e-4
    ck = torch.load(res["checkpoint"], map_location="cpu", weights_only=False)
    assert ck["step"] == 3 and min(ck["stats"]["qpos"]["std"]) >= 1e-2 and len(ck["stats"]["actions"]["mean"]) == 17
    assert set(ck["stats"]) == set(C.HIT_INPUTS[1:]) | {"actions", "root_command"}
    assert ck["contract"]["inputs"] == list(C.HIT_INPUTS)
    # export.py from the checkpoint gives the same contract and statistics.
    from export import main as export_main

    export_main(["--checkpoint", res["checkpoint"], "--out", str(tmp_path / "e.onnx"), "--verify-python", _verify_python()])
    import onnx

    md = {p.key: p.value for p in onnx.load(str(tmp_path / "e.onnx")).metadata_props}
    assert json.loads(md["g1rt.stats"])["qpos"]["std"] == pytest.approx(ck["stats"]["qpos"]["std"])
    assert C.Contract.from_metadata(md).inputs == list(C.HIT_INPUTS)


@needs_torch
def test_export_refuses_a_hit1_checkpoint(tmp_path):
    from export import load_checkpoint

    p = tmp_path / "old.pt"
    torch.save({"config": {}, "state_dict": {}, "stats": {"qpos_mean": [0.0]}, "contract": {}}, p)
    with pytest.raises(ValueError, match="a hit/1 checkpoint .* retrain"):
        load_checkpoint(p)


MISMATCH = {  # file → what verify_onnx.py must say (None: the contract is fine)
    "ok_trivial.onnx": None,
    "one_camera.onnx": None,  # self-consistent: the pipeline (2 cameras) refuses it, not the contract
    "inputs_echo.onnx": None,
    "wrong_joint_count.onnx": "input 'qpos' has shape [1, 29], the contract says [1, 12]",
    "no_metadata.onnx": "missing metadata key g1rt.contract",
    "image_hw_mismatch.onnx": "input 'image' has shape",
    "privileged_input.onnx": "g1rt.inputs lists 'object_poses', which is not an allowed skill input",
    "unlisted_input.onnx": "graph input 'qvel' is not listed in g1rt.inputs",
    "no_root_command.onnx": "no output 'root_command'",
    "old_contract.onnx": "g1rt.contract = 'hit/1': the runtime needs 'hit/2'",
}


def _verify(path: Path) -> tuple[int, dict]:
    r = subprocess.run([_verify_python(), str(HERE / "verify_onnx.py"), str(path), "--json"], capture_output=True,
                       text=True)
    return r.returncode, json.loads(r.stdout.strip().splitlines()[-1])


@needs_torch
def test_contract_mismatch_set(tmp_path):
    import make_test_models

    files = make_test_models.build_all(tmp_path, "test")
    assert set(files) == set(MISMATCH)
    for name, msg in MISMATCH.items():
        assert files[name].stat().st_size <= 200_000
        rc, res = _verify(files[name])
        if msg is None:
            assert rc == 0 and res["contract_ok"], res
        else:
            assert rc == 1 and any(msg in p for p in res["problems"]), res
    import onnx

    md = {p.key: p.value for p in onnx.load(str(files["one_camera.onnx"])).metadata_props}
    assert json.loads(md["g1rt.cameras"]) == ["cam_left"]
    md = {p.key: p.value for p in onnx.load(str(files["old_contract.onnx"])).metadata_props}
    assert md["g1rt.contract"] == "hit/1" and "g1rt.qpos_mean" in md and "g1rt.inputs" not in md


@needs_torch
def test_trivial_and_echo_models_compute_what_they_say(tmp_path):
    import onnxruntime as ort

    import make_test_models

    files = make_test_models.build_all(tmp_path, "test")
    rng = np.random.default_rng(0)

    def run(name):
        s = ort.InferenceSession(str(files[name]), providers=["CPUExecutionProvider"])
        feeds = {i.name: rng.random(i.shape, dtype=np.float32) for i in s.get_inputs()}
        return feeds, dict(zip([o.name for o in s.get_outputs()], s.run(None, feeds))), [i.name for i in s.get_inputs()]

    feeds, out, names = run("ok_trivial.onnx")
    assert names == list(C.HIT_INPUTS)
    np.testing.assert_allclose(out["root_command"], np.broadcast_to([0.1, -0.05, 0.2], (1, 50, 3)), atol=1e-7)
    pose = C.default_pose()
    assert np.abs(out["actions"][0, 0] - [pose[j] for j in ACT]).max() < 0.15  # near the default pose
    feeds, out, names = run("inputs_echo.onnx")
    assert names == list(C.HIT_INPUTS)
    held = feeds["qpos"][0, [STATE.index(j) for j in ACT]]
    assert all(np.array_equal(out["actions"][0, k], held) for k in (0, 17, 49))
    want = [feeds["time_since_start"][0, 0], feeds["yaw_since_start"][0, 0], feeds["last_command"][0, 2]]
    assert all(np.array_equal(out["root_command"][0, k], want) for k in (0, 49))
    feeds, out, names = run("privileged_input.onnx")
    assert names == [*C.HIT_INPUTS, "object_poses"]
    assert list(run("no_root_command.onnx")[1]) == ["actions"]
    assert run("old_contract.onnx")[2] == ["qpos", "image"]


@needs_torch
def test_committed_models_are_current():
    """config/skills/hit_tiny.onnx and config/skills/test/* exist under hit/2, fit their budgets, say what made
    them, and verify_onnx.py says of each what it says of a freshly made one."""
    import onnx

    tiny = C.ROOT / "config/skills/hit_tiny.onnx"
    assert tiny.exists(), "config/skills/hit_tiny.onnx missing: the command in config/skills/README.md makes it"
    assert tiny.stat().st_size < 5_000_000
    md = {p.key: p.value for p in onnx.load(str(tiny)).metadata_props}
    ctr = C.Contract.from_metadata(md)
    assert ctr.cameras == CAMS and list(ctr.image_hw) == [240, 320] and ctr.inputs == list(C.HIT_INPUTS)
    readme = (C.ROOT / "config/skills/README.md").read_text()
    assert md["g1rt.made_by"] in readme
    rc, res = _verify(tiny)
    assert rc == 0 and res["contract_ok"], res
    test_dir = C.ROOT / "config/skills/test"
    for name, msg in {**MISMATCH, "slow.onnx": None}.items():
        f = test_dir / name
        assert f.exists() and f.stat().st_size <= 200_000, f
        assert f"`{name}`" in readme, f"{name} is not described in config/skills/README.md"
        rc, res = _verify(f)
        assert (rc == 0 and res["contract_ok"]) if msg is None else (rc == 1 and any(msg in p for p in res["problems"])), (name, res)
