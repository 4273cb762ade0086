#!/usr/bin/env python3
"""Export a HIT model to ONNX with the skill contract in its metadata (services/mid/hit reads it).

  .venv-hit/bin/python scripts/hit/export.py --checkpoint runs/hit/pick/last.pt --out config/skills/pick.onnx
  .venv-hit/bin/python scripts/hit/export.py --paper-size --image-hw 480 640 --out build/hit/hit_paper_640x480.onnx
  .venv-hit/bin/python scripts/hit/export.py --tiny --out build/hit/tiny_random.onnx

Without --checkpoint the model is randomly initialised (no ImageNet weights here unless
--backbone-weights FILE) and the contract's statistics are placeholders: qpos_mean / action_mean = the
locomotion policy's default pose, qpos_std = 1, action_std = 0.1 — enough for latency benchmarks and
plumbing tests, not a skill.

Inputs `qpos` [1, state_dim] and `image` [1, n_cam, 3, H, W], output `actions` [1, chunk, action_dim], all
float32, static batch 1, opset 17. After writing, the file is checked with ONNX Runtime: contract keys,
shapes, and torch vs ONNX Runtime outputs on random inputs (max |diff| < 1e-4), by default in the repo's
main venv (.venv, the ONNX Runtime the Rust side loads) through scripts/hit/verify_onnx.py.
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


class _Export(torch.nn.Module):
    def __init__(self, m: HIT):
        super().__init__()
        self.m = m

    def forward(self, qpos, image):
        return self.m(qpos, image)


def export_onnx(model: HIT, ctr: C.Contract, out: str | Path, verify: bool = True, verify_python: str | None = None,
                seed: int = 0, quiet: bool = False) -> dict:
    """Writes `out` (one file, weights inside); returns {"path", "bytes", "max_abs_diff", ...}."""
    import onnx

    cfg = model.cfg
    assert list(ctr.image_hw) == list(cfg.image_hw), (ctr.image_hw, cfg.image_hw)
    assert len(ctr.cameras) == cfg.n_cam and len(ctr.state_joints) == cfg.state_dim
    assert len(ctr.action_joints) == cfg.action_dim and ctr.chunk == cfg.chunk
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    h, w = cfg.image_hw
    g = torch.Generator().manual_seed(seed)
    qpos = torch.randn(1, cfg.state_dim, generator=g)
    image = torch.rand(1, cfg.n_cam, 3, h, w, generator=g)
    with torch.no_grad():
        ref = model(qpos, image).numpy()
    with tempfile.TemporaryDirectory() as td, warnings.catch_warnings():
        # torch 2.9+ calls the TorchScript-based exporter deprecated; it handles this static graph exactly.
        warnings.simplefilter("ignore", DeprecationWarning)
        tmp = Path(td) / "m.onnx"
        torch.onnx.export(_Export(model).eval(), (qpos, image), str(tmp), input_names=[C.INPUT_QPOS, C.INPUT_IMAGE],
                          output_names=[C.OUTPUT_ACTIONS], opset_version=OPSET, dynamo=False,
                          do_constant_folding=True)
        proto = onnx.load(str(tmp), load_external_data=True)
    model.eval()  # the exporter restores the wrapper's mode afterwards; keep the model in eval either way
    C.write_metadata(proto, ctr.metadata())
    proto.producer_name = "g1rt scripts/hit"
    onnx.checker.check_model(proto)
    onnx.save_model(proto, str(out), save_as_external_data=False)
    info = {"path": str(out), "bytes": out.stat().st_size, "params": inference_params(model)}
    if verify:
        with tempfile.TemporaryDirectory() as td:
            refp = Path(td) / "ref.npz"
            np.savez(refp, qpos=qpos.numpy(), image=image.numpy(), actions=ref)
            py = verify_python or default_verify_python()
            cmd = [py, str(Path(__file__).resolve().parent / "verify_onnx.py"), str(out), "--ref", str(refp), "--json"]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"verify failed ({' '.join(cmd)}):\n{r.stdout}\n{r.stderr}")
            import json

            info.update(json.loads(r.stdout.strip().splitlines()[-1]))
            info["verified_with"] = py
    if not quiet:
        print(f"export: wrote {out} ({info['bytes'] / 1e6:.2f} MB, {info['params']:,} parameters in the graph)")
        if verify:
            print(f"export: onnxruntime {info.get('onnxruntime')} ({info['verified_with']}): torch vs onnxruntime "
                  f"max |diff| = {info['max_abs_diff']:.3g}")
    return info


def default_verify_python() -> str:
    main = C.ROOT / ".venv/bin/python"
    if main.exists():
        r = subprocess.run([str(main), "-c", "import onnxruntime, numpy"], capture_output=True)
        if r.returncode == 0:
            return str(main)
    return sys.executable


def placeholder_stats(state_joints: list[str], action_joints: list[str]) -> dict[str, list[float]]:
    pose = C.default_pose()
    return {
        "qpos_mean": [pose.get(j, 0.0) for j in state_joints],
        "qpos_std": [1.0] * len(state_joints),
        "action_mean": [pose.get(j, 0.0) for j in action_joints],
        "action_std": [0.1] * len(action_joints),
    }


def load_checkpoint(path: str | Path) -> tuple[HIT, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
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
        ctr = C.Contract(**{**cd, "made_by": made_by})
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
                         action_joints=act, joint_mask=C.parse_mask(a.mask, act), chunk=cfg.chunk, rate_hz=25.0,
                         made_by=made_by, **placeholder_stats(state, act))
    export_onnx(model, ctr, a.out, verify=not a.no_verify, verify_python=a.verify_python, seed=a.seed)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
