#!/usr/bin/env python3
"""Export a HIT model to ONNX with the hit/2 skill contract in its metadata (services/mid/hit reads it).

  .venv-hit/bin/python scripts/hit/export.py --checkpoint runs/hit/pick/last.pt --out config/skills/pick.onnx
  .venv-hit/bin/python scripts/hit/export.py --paper-size --image-hw 480 640 --out build/hit/hit_paper_640x480.onnx
  .venv-hit/bin/python scripts/hit/export.py --tiny --out build/hit/tiny_random.onnx

The graph takes the named raw SI inputs of contract.ALLOWED_INPUTS (HIT: all of them, in that order: image,
qpos, qvel, gyro, gravity, yaw_since_start, last_command, time_since_start), normalises the non-image ones
with the dataset statistics baked in as constants (std clipped ≥ 1e-2), runs HIT and de-normalises its
outputs: `actions` [1, chunk, action_dim] (q_ref, rad) and `root_command` [1, chunk, 3] (vx m/s, vy m/s,
yaw rate rad/s); all float32, static batch 1, opset 17. The statistics are also in `g1rt.stats` (for
information; the runtime ignores it). An input name not in contract.ALLOWED_INPUTS is refused (ValueError).

Without --checkpoint the model is randomly initialised (no ImageNet weights here unless
--backbone-weights FILE) and the statistics are placeholders: qpos / action means = the locomotion policy's
default pose, other means 0 (gravity (0, 0, −1)), input std 1, action and root_command std 0.1 — enough for
latency benchmarks and plumbing tests, not a skill.

After writing, the file is checked with ONNX Runtime: contract keys, shapes, and torch vs ONNX Runtime on
random inputs (max |diff| < 1e-4 over both outputs), by default in the repo's main venv (.venv, the ONNX
Runtime the Rust side loads) through scripts/hit/verify_onnx.py.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402
from hit import HIT, HITConfig, inference_params  # noqa: E402

OPSET = 17


class RawIO(torch.nn.Module):
    """The hit/2 graph around HIT: the named raw SI inputs (cfg.inputs order) → normalised with the baked-in
    statistics → concatenated into the proprio vector → HIT → de-normalised → (actions, root_command)."""

    def __init__(self, model: HIT, stats: dict):
        super().__init__()
        cfg = model.cfg
        C.check_inputs(cfg.inputs)
        self.m = model
        self.names = list(cfg.inputs)
        self.proprio_names = cfg.proprio_inputs
        for n in self.proprio_names:
            mean, std = _stat(stats, n, C.input_width(n, cfg.state_dim))
            self.register_buffer(f"mean_{n}", mean)
            self.register_buffer(f"std_{n}", std)
        am, as_ = _stat(stats, C.OUTPUT_ACTIONS, cfg.action_dim)
        rm, rs = _stat(stats, C.OUTPUT_ROOT_COMMAND, cfg.command_dim)
        self.register_buffer("out_mean", torch.cat([am, rm]))
        self.register_buffer("out_std", torch.cat([as_, rs]))

    def forward(self, *xs):
        x = dict(zip(self.names, xs))
        proprio = torch.cat([(x[n] - getattr(self, f"mean_{n}")) / getattr(self, f"std_{n}") for n in self.proprio_names],
                            dim=-1)
        y = self.m(proprio, x[C.INPUT_IMAGE]) * self.out_std + self.out_mean
        a = self.m.cfg.action_dim
        return y[..., :a], y[..., a:]


def _stat(stats: dict, name: str, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std clipped ≥ STD_MIN) of `name` as float32 tensors; ValueError naming a missing or mis-sized one."""
    if name not in stats:
        raise ValueError(f"no statistics for {name!r} (have {sorted(stats)}): the checkpoint or contract lacks them")
    mean = np.asarray(stats[name]["mean"], np.float64)
    std = np.maximum(np.asarray(stats[name]["std"], np.float64), C.STD_MIN)
    if mean.shape != (width,) or std.shape != (width,):
        raise ValueError(f"statistics of {name!r} have {mean.shape}/{std.shape} entries, expected {width}")
    return torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)


def example_inputs(cfg, stats: dict, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random raw inputs at the data's scale (mean + std · N(0, 1); gravity a unit vector; image U[0, 1])."""
    g = torch.Generator().manual_seed(seed)
    h, w = cfg.image_hw
    out = {}
    for n in cfg.inputs:
        if n == C.INPUT_IMAGE:
            out[n] = torch.rand(1, cfg.n_cam, 3, h, w, generator=g)
            continue
        mean, std = _stat(stats, n, C.input_width(n, cfg.state_dim))
        x = mean + std * torch.randn(1, len(mean), generator=g)
        out[n] = x / x.norm() if n == "gravity" else x
    return out


def export_onnx(model: HIT, ctr: C.Contract, out: str | Path, verify: bool = True, verify_python: str | None = None,
                seed: int = 0, quiet: bool = False) -> dict:
    """Writes `out` (one file, weights inside) with ctr's statistics (ctr.stats) baked into the graph; returns
    {"path", "bytes", "params", "max_abs_diff", "max_abs_diff_per_output", ...}. ValueError for an input name
    that is not an allowed skill input, or a contract that doesn't fit the model."""
    import onnx

    C.check_inputs(ctr.inputs)  # first: a privileged input is refused by name, whatever else is wrong
    cfg = model.cfg
    if list(ctr.inputs) != list(cfg.inputs):
        raise ValueError(f"contract inputs {list(ctr.inputs)} != the model's {list(cfg.inputs)}")
    if ctr.stats is None:
        raise ValueError("the contract has no statistics (ctr.stats): the exported graph normalises with them")
    ctr.check()
    if list(ctr.image_hw) != list(cfg.image_hw) or len(ctr.cameras) != cfg.n_cam or ctr.chunk != cfg.chunk \
            or len(ctr.state_joints) != cfg.state_dim or len(ctr.action_joints) != cfg.action_dim:
        raise ValueError(f"contract (image_hw {list(ctr.image_hw)}, {len(ctr.cameras)} cameras, {len(ctr.state_joints)} "
                         f"state / {len(ctr.action_joints)} action joints, chunk {ctr.chunk}) doesn't fit the model "
                         f"(image_hw {list(cfg.image_hw)}, {cfg.n_cam}, {cfg.state_dim} / {cfg.action_dim}, {cfg.chunk})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    wrapped = RawIO(model, ctr.stats).eval()
    feeds = example_inputs(cfg, ctr.stats, seed)
    args = tuple(feeds[n] for n in cfg.inputs)
    with torch.no_grad():
        ref = [y.numpy() for y in wrapped(*args)]
    with tempfile.TemporaryDirectory() as td, warnings.catch_warnings():
        # torch 2.9+ calls the TorchScript-based exporter deprecated; it handles this static graph exactly.
        warnings.simplefilter("ignore", DeprecationWarning)
        tmp = Path(td) / "m.onnx"
        torch.onnx.export(wrapped, args, str(tmp), input_names=list(cfg.inputs), output_names=list(C.OUTPUT_NAMES),
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
        proto = onnx.load(str(tmp), load_external_data=True)
    model.eval()  # the exporter restores the wrapper's mode afterwards; keep the model in eval either way
    got_in = [i.name for i in proto.graph.input]
    if got_in != list(cfg.inputs):  # the exporter drops inputs the graph doesn't use
        raise RuntimeError(f"exported graph inputs {got_in} != {list(cfg.inputs)}")
    C.write_metadata(proto, ctr.metadata())
    proto.producer_name = "g1rt scripts/hit"
    onnx.checker.check_model(proto)
    onnx.save_model(proto, str(out), save_as_external_data=False)
    info = {"path": str(out), "bytes": out.stat().st_size, "params": inference_params(model)}
    if verify:
        info.update(_verify(out, {n: v.numpy() for n, v in feeds.items()}, dict(zip(C.OUTPUT_NAMES, ref)), verify_python))
    if not quiet:
        print(f"export: wrote {out} ({info['bytes'] / 1e6:.2f} MB, {info['params']:,} parameters in the graph)")
        if verify:
            per = ", ".join(f"{k} {v:.3g}" for k, v in info["max_abs_diff_per_output"].items())
            print(f"export: onnxruntime {info.get('onnxruntime')} ({info['verified_with']}): torch vs onnxruntime "
                  f"max |diff| = {info['max_abs_diff']:.3g} ({per})")
    return info


def _verify(path: Path, inputs: dict, outputs: dict, verify_python: str | None) -> dict:
    """verify_onnx.py on `path` with the torch reference (in .venv by default); its JSON result."""
    import json

    with tempfile.TemporaryDirectory() as td:
        refp = Path(td) / "ref.npz"
        np.savez(refp, **inputs, **outputs)
        py = verify_python or default_verify_python()
        cmd = [py, str(Path(__file__).resolve().parent / "verify_onnx.py"), str(path), "--ref", str(refp), "--json"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"verify failed ({' '.join(cmd)}):\n{r.stdout}\n{r.stderr}")
        res = json.loads(r.stdout.strip().splitlines()[-1])
    res["verified_with"] = py
    return res


def default_verify_python() -> str:
    main = C.ROOT / ".venv/bin/python"
    if main.exists():
        r = subprocess.run([str(main), "-c", "import onnxruntime, numpy"], capture_output=True)
        if r.returncode == 0:
            return str(main)
    return sys.executable


def placeholder_stats(state_joints: list[str], action_joints: list[str]) -> dict[str, dict[str, list[float]]]:
    """Statistics for a randomly initialised model (benchmarks, plumbing): see the module docstring."""
    pose = C.default_pose()
    n = len(state_joints)
    ms = lambda mean, std: {"mean": [float(v) for v in mean], "std": [float(v) for v in std]}  # noqa: E731
    return {
        "qpos": ms([pose.get(j, 0.0) for j in state_joints], [1.0] * n),
        "qvel": ms([0.0] * n, [1.0] * n),
        "gyro": ms([0.0] * 3, [1.0] * 3),
        "gravity": ms([0.0, 0.0, -1.0], [1.0] * 3),
        "yaw_since_start": ms([0.0], [1.0]),
        "last_command": ms([0.0] * 3, [1.0] * 3),
        "time_since_start": ms([0.0], [1.0]),
        "actions": ms([pose.get(j, 0.0) for j in action_joints], [0.1] * len(action_joints)),
        "root_command": ms([0.0] * 3, [0.1] * 3),
    }


def load_checkpoint(path: str | Path) -> tuple[HIT, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    if "qpos_mean" in ck.get("stats", {}) or "qpos_mean" in ck.get("contract", {}):
        raise ValueError(f"{path}: a hit/1 checkpoint (qpos + image in, actions out, normalisation outside the "
                         "graph): it cannot make a hit/2 model (no root_command head, no other inputs); retrain "
                         "with scripts/hit/train.py")
    cfg = HITConfig.from_dict(ck["config"])
    cfg.backbone_weights = None  # the checkpoint has the trained weights
    model = HIT(cfg)
    model.load_state_dict(ck["state_dict"])
    return model.eval(), ck


def add_contract_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--skill", default=None, help="skill name (g1rt.skill); default 'pick', or the checkpoint's")
    p.add_argument("--cameras", default=None, help="comma list of camera names in input order (default cam_left,cam_right)")
    p.add_argument("--state-joints", default=None, help="qpos joints: 'all' (default), 'arms', 'waist', a comma or JSON list")
    p.add_argument("--action-joints", default=None, help="action joints: default 'arms,waist' (14 arm + 3 waist)")
    p.add_argument("--mask", default=None, help="joint_mask: 'arms' (default), 'all', 'none', a JSON 0/1 list or the driven joints")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="a train.py checkpoint (.pt)")
    src.add_argument("--paper-size", action="store_true", help="random init, the paper's sizes (ResNet-18, 512, 6 layers)")
    src.add_argument("--tiny", action="store_true", help="random init, the tiny configuration")
    p.add_argument("--out", required=True)
    p.add_argument("--image-hw", type=int, nargs=2, metavar=("H", "W"), default=None)
    p.add_argument("--backbone-weights", default=None, help="ResNet-18 state dict (torchvision layout) to load")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-verify", action="store_true")
    p.add_argument("--verify-python", default=None, help="python with onnxruntime for the check (default: .venv/bin/python)")
    add_contract_args(p)
    a = p.parse_args(argv)
    torch.manual_seed(a.seed)
    made_by = C.command_line()
    if a.checkpoint:
        model, ck = load_checkpoint(a.checkpoint)
        cd = dict(ck["contract"])
        if a.skill:
            cd["skill"] = a.skill
        ctr = C.Contract(**{**cd, "stats": ck["stats"], "made_by": made_by})
        if a.image_hw and list(a.image_hw) != list(ctr.image_hw):
            p.error(f"--image-hw {a.image_hw}: the checkpoint was trained at {ctr.image_hw}")
    else:
        state = C.parse_joint_list(a.state_joints, C.default_state_joints())
        act = C.parse_joint_list(a.action_joints, C.default_action_joints())
        cams = a.cameras.split(",") if a.cameras else list(C.DEFAULT_CAMERAS)
        kw = dict(state_dim=len(state), action_dim=len(act), n_cam=len(cams), backbone_weights=a.backbone_weights)
        if a.image_hw:
            kw["image_hw"] = tuple(a.image_hw)
        cfg = HITConfig.tiny(**kw) if a.tiny else HITConfig.paper(**kw)
        model = HIT(cfg).eval()
        ctr = C.Contract(skill=a.skill or "pick", cameras=cams, image_hw=tuple(cfg.image_hw), state_joints=state,
                         action_joints=act, joint_mask=C.parse_mask(a.mask, act), inputs=list(cfg.inputs),
                         chunk=cfg.chunk, rate_hz=25.0, made_by=made_by, stats=placeholder_stats(state, act))
    export_onnx(model, ctr, a.out, verify=not a.no_verify, verify_python=a.verify_python, seed=a.seed)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
