#!/usr/bin/env python3
"""Train HIT on this project's MCAP recordings (one file per episode); checkpoints; optional ONNX export.

  .venv-hit/bin/python scripts/hit/train.py --data runs/pick/*.mcap --skill pick --steps 100000 --out runs/hit/pick
  .venv-hit/bin/python scripts/hit/train.py --tiny --synthetic 2 --steps 200 --out build/hit/tiny \\
      --export config/skills/hit_tiny.onnx

Defaults are the seed paper's (chunk 50, hidden 512, feed-forward 512, 6 layers, 8 heads, ResNet-18, batch 34,
AdamW lr 1e-5, feature loss weight 0.005, seed 0; 100k steps in the paper, --steps here). --tiny: hidden 64,
feed-forward 64, 2 layers, 4 heads, a 3-block ResNet with 16–64 channels, image 240×320, lr 1e-4.

Inputs (hit/2, contract.ALLOWED_INPUTS): both cameras' images and the proprio token from qpos, qvel, gyro,
gravity, yaw_since_start, last_command, time_since_start (dataset.py: one sample per 25 Hz skill step).
Loss = L1 on the normalised targets — per chunk step the actions, then the root_command (vx, vy, yaw rate) —
over the valid steps (past a segment's end, or without a position, they are left out) + 0.005 · L2 between
predicted and actual projected image features `--future-steps` action steps ahead (default: one chunk).
Dataset statistics (mean/std per input and for actions and root_command, std ≥ 1e-2) are computed over the
training data, stored in each checkpoint and baked into the exported graph (export.py).

--skill NAME: trains on that skill's segments only — the sim-time intervals in which the task layer ran it,
from the recordings' /supervisor/events (step_start → step_end; by default only steps whose ground truth
is "completed", --ground-truth any|LIST), as scripts/eval --record-demos and scripts/start task-g1 --record
write them. --whole-episodes: every recording whole (one skill per recording, e.g. hit-g1's), --skill then
only names the contract (as it does with --synthetic, whose recordings have no events). Without --skill:
whole recordings, contract skill "pick". A folder in --data means its *.mcap. scripts/hit/train_skills.py trains one model per skill this way.

--synthetic N: writes N synthetic recordings (scripts/hit/synthetic.py, same topics and schemas as the
recorder) under --out and trains on them: for the tiny test model and for trying the loop.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402
import dataset as D  # noqa: E402
from hit import HIT, HITConfig, count_params  # noqa: E402


def _ms(stats: dict, name: str) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(stats[name]["mean"], np.float32),
            np.maximum(np.asarray(stats[name]["std"], np.float32), np.float32(C.STD_MIN)))


class Batcher:
    """Random batches over every sample of every episode (seeded), normalised with the statistics: `proprio`
    = the normalised non-image inputs concatenated in `proprio_inputs` order, `target` = the normalised
    actions then root_command per chunk step, `valid` where the target exists."""

    def __init__(self, episodes: list[D.Episode], stats: dict, seed: int, proprio_inputs: list[str]):
        self.eps = episodes
        self.index = [(e, i) for e, ep in enumerate(episodes) for i in range(len(ep))]
        self.rng = np.random.default_rng(seed)
        self.names = list(proprio_inputs)
        self.norm = {n: _ms(stats, n) for n in self.names}
        am, as_ = _ms(stats, "actions")
        rm, rs = _ms(stats, "root_command")
        self.out_mean, self.out_std = np.concatenate([am, rm]), np.concatenate([as_, rs])

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, n: int) -> dict[str, torch.Tensor]:
        picks = self.rng.integers(0, len(self.index), size=n)
        prop, img, fut, tgt = [], [], [], []
        for p in picks:
            e, i = self.index[p]
            ep = self.eps[e]
            prop.append(np.concatenate([(ep.inputs[k][i] - self.norm[k][0]) / self.norm[k][1] for k in self.names]))
            img.append(ep.images[i])
            fut.append(ep.images[ep.future[i]])
            tgt.append(np.concatenate([ep.actions[i], ep.root_command[i]], axis=-1))
        tgt = np.stack(tgt)
        valid = np.isfinite(tgt)
        to_img = lambda x: torch.from_numpy(np.stack(x)).permute(0, 1, 4, 2, 3).float().div_(255.0)  # noqa: E731
        return {
            "proprio": torch.from_numpy(np.stack(prop).astype(np.float32)),
            "image": to_img(img),
            "future_image": to_img(fut),
            "target": torch.from_numpy(np.where(valid, (tgt - self.out_mean) / self.out_std, 0.0).astype(np.float32)),
            "valid": torch.from_numpy(valid),
        }


def stats_lists(stats: dict) -> dict[str, dict[str, list[float]]]:
    """D.statistics' arrays as JSON-able lists (checkpoints, g1rt.stats)."""
    return {k: {"mean": [float(x) for x in v["mean"]], "std": [float(x) for x in v["std"]]} for k, v in stats.items()}


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="*", default=[], help="MCAP recordings, one episode each (a folder: its *.mcap)")
    p.add_argument("--ground-truth", default=None,
                   help="with --skill: steps whose step_end ground_truth is in this comma list (default completed), or 'any'")
    p.add_argument("--whole-episodes", action="store_true",
                   help="train on whole recordings even with --skill (no cropping to the skill's steps)")
    p.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda, cuda:N or auto")
    p.add_argument("--synthetic", type=int, default=0, metavar="N", help="train on N synthetic recordings")
    p.add_argument("--synthetic-seconds", type=float, default=8.0)
    p.add_argument("--tiny", action="store_true")
    p.add_argument("--out", required=True, help="folder for checkpoints (last.pt, step_*.pt) and train_log.jsonl")
    p.add_argument("--steps", type=int, default=None, help="default 100000 (paper), 200 with --tiny")
    p.add_argument("--batch", type=int, default=34)
    p.add_argument("--lr", type=float, default=None, help="default 1e-5 (paper), 1e-4 with --tiny")
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-every", type=int, default=5000)
    p.add_argument("--log-every", type=int, default=20)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--image-hw", type=int, nargs=2, metavar=("H", "W"), default=None,
                   help="model input size; recordings are resized to it (default: the frames' size; 240 320 with --tiny)")
    p.add_argument("--chunk", type=int, default=50)
    p.add_argument("--rate-hz", type=float, default=25.0)
    p.add_argument("--hidden", type=int, default=None)
    p.add_argument("--ff", type=int, default=None)
    p.add_argument("--layers", type=int, default=None)
    p.add_argument("--heads", type=int, default=None)
    p.add_argument("--backbone", choices=["resnet18", "tiny"], default=None)
    p.add_argument("--backbone-weights", default=None, help="ResNet-18 ImageNet state dict (torchvision layout)")
    p.add_argument("--feature-loss-weight", type=float, default=0.005)
    p.add_argument("--future-steps", type=int, default=None, help="feature-loss target frame, action steps ahead (default chunk)")
    p.add_argument("--frame-stride", type=int, default=1, help="use every Nth frame pair")
    p.add_argument("--allow-missing-cameras", action="store_true", help="black frames for recordings without cameras")
    p.add_argument("--export", default=None, help="export the final model to this ONNX file")
    p.add_argument("--resume", default=None, help="checkpoint to continue from")
    from export import add_contract_args

    add_contract_args(p)
    a = p.parse_args(argv)
    if not a.data and not a.synthetic:
        p.error("give --data FILES or --synthetic N")
    return a


def expand_data(paths: list[str]) -> list[str]:
    """Files as given; a folder → its *.mcap (sorted). A missing path or an empty folder is an error."""
    out = []
    for s in paths:
        q = Path(s)
        if q.is_dir():
            found = sorted(str(f) for f in q.glob("*.mcap"))
            if not found:
                raise D.DatasetError(f"{q}: no *.mcap in this folder")
            out += found
        elif q.exists():
            out.append(str(q))
        else:
            raise D.DatasetError(f"{q}: no such file or folder")
    return out


def pick_device(spec: str) -> torch.device:
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    d = torch.device(spec)
    if d.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"--device {spec}: torch sees no CUDA device here")
    return d


def main(argv=None) -> dict:
    a = parse(argv)
    made_by = C.command_line()
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    if a.threads:
        torch.set_num_threads(a.threads)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = a.steps if a.steps is not None else (200 if a.tiny else 100_000)
    lr = a.lr if a.lr is not None else (1e-4 if a.tiny else 1e-5)
    state = C.parse_joint_list(a.state_joints, C.default_state_joints())
    act = C.parse_joint_list(a.action_joints, C.default_action_joints())
    mask = C.parse_mask(a.mask, act)
    cams = a.cameras.split(",") if a.cameras else list(C.DEFAULT_CAMERAS)
    image_hw = tuple(a.image_hw) if a.image_hw else ((240, 320) if a.tiny else None)

    files = expand_data(a.data)
    if a.synthetic:
        import synthetic

        hw = image_hw or (240, 320)
        for k in range(a.synthetic):
            f = out / f"synthetic_{k}.mcap"
            synthetic.write(f, duration_s=a.synthetic_seconds, image_hw=hw, cameras=tuple(cams), seed=a.seed + k,
                            period_s=3.0 + k)
            files.append(str(f))
    t0 = time.time()
    read_kw = dict(state_joints=state, action_joints=act, cameras=cams, image_hw=image_hw, chunk=a.chunk,
                   rate_hz=a.rate_hz, future_steps=a.future_steps,
                   frame_stride=a.frame_stride, allow_missing_cameras=a.allow_missing_cameras)
    crop = bool(a.skill) and not a.whole_episodes and not a.synthetic
    data_info: dict = {"recordings": len(files), "cropped_to_skill": crop}
    if crop:
        gt = D.parse_ground_truth(a.ground_truth)
        sd = D.read_skill_episodes(files, a.skill, gt, **read_kw)
        episodes = sd.episodes
        data_info.update(segments=len(sd.segments), segment_seconds=round(sd.seconds, 3),
                         ground_truth="any" if gt is None else sorted(gt), per_file=sd.per_file)
        skipped = {f: v["skipped"] for f, v in sd.per_file.items() if v["skipped"]}
        print(f"train: skill {a.skill}: {len(sd.segments)} segment(s), {sd.seconds:.1f} s of sim time in "
              f"{len(episodes)} of {len(files)} recording(s)" + (f"; skipped {len(skipped)}" if skipped else ""))
    else:
        episodes = [D.read_episode(f, **read_kw) for f in files]
    image_hw = tuple(episodes[0].images.shape[2:4])
    n = sum(len(e) for e in episodes)
    data_info.update(episodes=len(episodes), samples=n,
                     valid_action_steps=int(sum(e.valid.all(axis=-1).sum() for e in episodes)))
    print(f"train: {len(episodes)} episode(s), {n} samples (25 Hz skill steps), image {image_hw[0]}×{image_hw[1]}, "
          f"read in {time.time() - t0:.1f} s")

    kw = dict(state_dim=len(state), action_dim=len(act), n_cam=len(cams), image_hw=image_hw, chunk=a.chunk,
              feature_loss_weight=a.feature_loss_weight, backbone_weights=a.backbone_weights)
    for k in ("hidden", "ff", "layers", "heads", "backbone"):
        if getattr(a, k) is not None:
            kw[k] = getattr(a, k)
    cfg = HITConfig.tiny(**kw) if a.tiny else HITConfig.paper(**kw)
    device = pick_device(a.device)
    model = HIT(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=a.weight_decay)
    step0 = 0
    if a.resume:
        ck = torch.load(a.resume, map_location=device, weights_only=False)
        model.load_state_dict(ck["state_dict"])
        opt.load_state_dict(ck["optimizer"])
        step0 = ck["step"]
        if "qpos_mean" in ck["stats"]:
            raise SystemExit(f"--resume {a.resume}: a hit/1 checkpoint (qpos-only input, no root_command head); "
                             "train a new model")
        stats = ck["stats"]
    else:
        stats = stats_lists(D.statistics(episodes, C.STD_MIN))
    print(f"train: {count_params(model):,} parameters, {steps} steps, batch {a.batch}, AdamW lr {lr:g}, seed {a.seed}, "
          f"device {device}")
    batcher = Batcher(episodes, stats, a.seed, cfg.proprio_inputs)
    contract = dict(skill=a.skill or "pick", cameras=cams, image_hw=list(image_hw), state_joints=state,
                    action_joints=act, joint_mask=mask, inputs=list(cfg.inputs), chunk=a.chunk, rate_hz=a.rate_hz)

    def save(path: Path, step: int):
        cfg_d = cfg.to_dict()
        torch.save({"config": cfg_d, "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
                    "stats": stats, "contract": contract, "made_by": made_by, "data": files}, path)

    log = open(out / "train_log.jsonl", "a")
    model.train()
    t0 = time.time()
    first = last = None
    hist: list[float] = []
    for step in range(step0 + 1, step0 + steps + 1):
        b = {k: v.to(device, non_blocking=True) for k, v in batcher.batch(a.batch).items()}
        losses = model.losses(b["proprio"], b["image"], b["target"], b["valid"], b["future_image"])
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
        rec = {"step": step, **{k: float(v.detach()) for k, v in losses.items()}, "wall_s": round(time.time() - t0, 3)}
        first = first or rec
        last = rec
        hist.append(rec["loss"])
        if step % a.log_every == 0 or step == step0 + 1 or step == step0 + steps:
            log.write(json.dumps(rec) + "\n")
            log.flush()
            print(f"train: step {step} loss {rec['loss']:.4f} l1 {rec['l1']:.4f} (actions {rec['l1_actions']:.4f}, "
                  f"root_command {rec['l1_root_command']:.4f}) feature {rec.get('feature', 0):.4f} "
                  f"({rec['wall_s'] / (step - step0):.2f} s/step)")
        if a.save_every and step % a.save_every == 0:
            save(out / f"step_{step}.pt", step)
    train_s = time.time() - t0
    save(out / "last.pt", step0 + steps)
    print(f"train: wrote {out / 'last.pt'}")
    tail = hist[-max(1, len(hist) // 10):]  # one batch's loss is noisy: also the mean over the last 10% of steps
    res = {"first": first, "last": last, "loss_tail_mean": float(np.mean(tail)) if tail else None,
           "loss_tail_steps": len(tail), "checkpoint": str(out / "last.pt"), "data": data_info, "steps": steps,
           "batch": a.batch, "lr": lr, "params": count_params(model), "train_s": round(train_s, 3),
           "device": str(device), "config": cfg.to_dict()}
    if a.export:
        from export import export_onnx

        ctr = C.Contract(**contract, made_by=made_by, stats=stats)
        res["export"] = export_onnx(model.cpu().eval(), ctr, a.export)
    return res


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
