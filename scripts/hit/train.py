#!/usr/bin/env python3
"""Train HIT on this project's MCAP recordings (one file per episode); checkpoints; optional ONNX export.

  .venv-hit/bin/python scripts/hit/train.py --data runs/pick/*.mcap --skill pick --steps 100000 --out runs/hit/pick
  .venv-hit/bin/python scripts/hit/train.py --tiny --synthetic 2 --steps 200 --out build/hit/tiny \\
      --export config/skills/hit_tiny.onnx

Defaults are the seed paper's (chunk 50, hidden 512, feed-forward 512, 6 layers, 8 heads, ResNet-18, batch 34,
AdamW lr 1e-5 constant, feature loss weight 0.005, seed 0; 100k steps in the paper, --steps here). --tiny: hidden
64, feed-forward 64, 2 layers, 4 heads, a 3-block ResNet with 16–64 channels, image 240×320, lr 1e-4. --cpu: the
CPU recipe (presets.CPU_PRESET, measured on 2 cores: README "CPU recipe"): a 3-block ResNet with 32–128 channels,
hidden 128, feed-forward 256, 2 layers, 4 heads, batch 16, 1500 steps, AdamW lr 1e-3 with 100 warm-up steps and
a cosine decay to 10 %, held-out evaluation every 150 steps, 2 threads, image = the frames' size.

Held-out demonstrations: --val-fraction (default 0.15) of the recordings that have samples — by recording, never
by sample; dataset.split_by_episode: sorted by file name, evenly spaced, at least 1 when there are 2 or more —
are never trained on (nor in the statistics). Every --eval-every steps the model (eval mode) is scored on a
fixed subset (--eval-samples, evenly spaced) of the held-out samples and of the training samples: L1 of the
normalised targets, total and per part (actions, root_command); train_log.jsonl gets these records
("kind": "eval") beside the training-batch losses ("kind": "train"); best.pt is the best held-out step; the
plot (--plot, default OUT/loss.png or <export>'s folder/<skill>_loss.png) shows train and held-out loss vs step.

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

# Passive OpenMP waits: with active (spinning) waits, 2 torch threads on a 2-core machine that also runs
# something else were 25x slower per step (README "CPU recipe"). Must be set before torch loads libgomp.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402
import dataset as D  # noqa: E402
from hit import HIT, HITConfig, count_params  # noqa: E402
from presets import CPU_PRESET, MIN_LR_RATIO, PRESETS  # noqa: E402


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
        return self.make(self.rng.integers(0, len(self.index), size=n))

    def fixed(self, n: int) -> list[int]:
        """A fixed subset of at most n samples, evenly spaced over all of them (indices for `make`)."""
        m = len(self.index)
        return list(range(m)) if m <= n else sorted({int((i + 0.5) * m / n) for i in range(n)})

    def make(self, picks) -> dict[str, torch.Tensor]:
        """The batch of these samples (indices into every sample of every episode). Frames stay uint8 in memory;
        only the batch is converted to float."""
        prop, img, fut, tgt = [], [], [], []
        for p in picks:
            e, i = self.index[int(p)]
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


def lr_factor(step: int, total: int, schedule: str, warmup: int, min_ratio: float = MIN_LR_RATIO) -> float:
    """Multiplier of the peak lr at `step` (1-based): linear warm-up over `warmup` steps, then constant or a
    cosine decay to `min_ratio` at `total`."""
    if warmup > 0 and step <= warmup:
        return step / warmup
    if schedule == "constant":
        return 1.0
    if schedule == "cosine":
        span = max(1, total - warmup)
        x = min(1.0, max(0.0, (step - warmup) / span))
        return min_ratio + (1 - min_ratio) * 0.5 * (1 + np.cos(np.pi * x))
    raise ValueError(f"unknown lr schedule {schedule!r} (constant, cosine)")


@torch.no_grad()
def evaluate(model: HIT, batcher: Batcher, picks: list[int], device, chunk_size: int = 32) -> dict[str, float]:
    """L1 of the normalised targets on these samples, model in eval mode (no dropout, BatchNorm's running
    statistics): total and per part, each the mean over the valid entries (as the training loss's L1)."""
    was = model.training
    model.eval()
    a = model.cfg.action_dim
    s_a = s_r = n_a = n_r = 0.0
    for k in range(0, len(picks), chunk_size):
        b = {key: v.to(device) for key, v in batcher.make(picks[k:k + chunk_size]).items()}
        pred = model(b["proprio"], b["image"])
        v = b["valid"].to(pred.dtype)
        err = (pred - b["target"]).abs() * v
        s_a += float(err[..., :a].sum())
        s_r += float(err[..., a:].sum())
        n_a += float(v[..., :a].sum())
        n_r += float(v[..., a:].sum())
    model.train(was)
    return {"l1": (s_a + s_r) / max(1.0, n_a + n_r), "l1_actions": s_a / max(1.0, n_a),
            "l1_root_command": s_r / max(1.0, n_r)}


def plot_losses(train_recs: list[dict], eval_recs: list[dict], path: str | Path, title: str) -> str | None:
    """Train and held-out loss vs step → PNG (matplotlib; None, with a note, when it is not installed)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("train: matplotlib not installed (scripts/hit/setup): no loss plot")
        return None
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    if train_recs:
        ax.plot([r["step"] for r in train_recs], [r["l1_mean"] for r in train_recs], color="tab:blue", alpha=0.35,
                lw=1, label="train L1 (training batches, mean per log interval)")
    if eval_recs:
        st = [r["step"] for r in eval_recs]
        ax.plot(st, [r["train_l1"] for r in eval_recs], color="tab:blue", marker="o", ms=3, label="train L1 (fixed subset)")
        if eval_recs[0].get("heldout_l1") is not None:
            ax.plot(st, [r["heldout_l1"] for r in eval_recs], color="tab:red", marker="o", ms=3, label="held-out L1")
            ax.plot(st, [r["heldout_l1_actions"] for r in eval_recs], color="tab:red", ls="--", lw=1,
                    label="held-out L1 actions")
            ax.plot(st, [r["heldout_l1_root_command"] for r in eval_recs], color="tab:red", ls=":", lw=1,
                    label="held-out L1 root_command")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("L1 of the normalised targets")
    import textwrap

    ax.set_title("\n".join(textwrap.wrap(title, 100)), fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(path))
    plt.close(fig)
    return str(path)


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
    size = p.add_mutually_exclusive_group()
    size.add_argument("--tiny", action="store_true", help="tiny HIT (hidden 64, 2 layers, 16–64-channel ResNet)")
    size.add_argument("--cpu", action="store_true", help="the CPU recipe (presets.CPU_PRESET; README \"CPU recipe\")")
    p.add_argument("--out", required=True, help="folder for checkpoints (last.pt, best.pt, step_*.pt) and train_log.jsonl")
    p.add_argument("--steps", type=int, default=None, help="default 100000 (paper), 200 with --tiny, 1500 with --cpu")
    p.add_argument("--batch", type=int, default=None, help="default 34 (paper, --tiny), 16 with --cpu")
    p.add_argument("--lr", type=float, default=None, help="peak lr: default 1e-5 (paper), 1e-4 (--tiny), 1e-3 (--cpu)")
    p.add_argument("--lr-schedule", choices=["constant", "cosine"], default=None,
                   help="default constant (paper, --tiny), cosine to 10%% (--cpu)")
    p.add_argument("--warmup-steps", type=int, default=None, help="linear lr warm-up (default 0; 100 with --cpu)")
    p.add_argument("--val-fraction", type=float, default=0.15,
                   help="fraction of the recordings held out (by recording; at least 1 of 2 or more; 0: none)")
    p.add_argument("--eval-every", type=int, default=None, help="held-out evaluation every N steps (default steps/20; 150 with --cpu)")
    p.add_argument("--eval-samples", type=int, default=256, help="fixed evaluation subset size (held-out and train)")
    p.add_argument("--plot", default=None, help="loss plot PNG (default <export folder>/<skill>_loss.png, else OUT/loss.png)")
    p.add_argument("--tiny-channels", default=None, help="tiny backbone channels, comma list (default 16,32,64,64; "
                                                         "--cpu 32,64,128,128)")
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-every", type=int, default=5000)
    p.add_argument("--log-every", type=int, default=20)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--image-hw", type=int, nargs=2, metavar=("H", "W"), default=None,
                   help="model input size; recordings are resized to it (default: the frames' size; 240 320 with --tiny "
                        "and --synthetic)")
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
    t_wall = time.time()
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    preset = "cpu" if a.cpu else "tiny" if a.tiny else "paper"
    pre = PRESETS[preset]
    if a.threads:
        torch.set_num_threads(a.threads)
    elif a.cpu:
        torch.set_num_threads(CPU_PRESET["threads"])
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = a.steps if a.steps is not None else pre["steps"]
    batch_size = a.batch if a.batch is not None else pre["batch"]
    lr = a.lr if a.lr is not None else pre["lr"]
    schedule = a.lr_schedule or pre["lr_schedule"]
    warmup = a.warmup_steps if a.warmup_steps is not None else pre["warmup_steps"]
    eval_every = a.eval_every if a.eval_every is not None else (pre["eval_every"] or max(1, steps // 20))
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
        all_eps = sd.episodes
        data_info.update(segments=len(sd.segments), segment_seconds=round(sd.seconds, 3),
                         ground_truth="any" if gt is None else sorted(gt), per_file=sd.per_file)
        skipped = {f: v["skipped"] for f, v in sd.per_file.items() if v["skipped"]}
        print(f"train: skill {a.skill}: {len(sd.segments)} segment(s), {sd.seconds:.1f} s of sim time in "
              f"{len(all_eps)} of {len(files)} recording(s)" + (f"; skipped {len(skipped)}" if skipped else ""))
    else:
        all_eps = [D.read_episode(f, **read_kw) for f in files]
    read_s = time.time() - t0
    image_hw = tuple(all_eps[0].images.shape[2:4])
    # Held-out recordings: by episode, deterministic (dataset.split_by_episode), never trained on.
    train_files, held_files = D.split_by_episode([e.path for e in all_eps], a.val_fraction)
    episodes = [e for e in all_eps if e.path in set(train_files)]
    held = [e for e in all_eps if e.path in set(held_files)]
    episodes.sort(key=lambda e: train_files.index(e.path))
    held.sort(key=lambda e: held_files.index(e.path))
    n = sum(len(e) for e in episodes)
    n_held = sum(len(e) for e in held)
    data_info.update(episodes=len(episodes), samples=n, episodes_heldout=len(held), samples_heldout=n_held,
                     files_train=train_files, files_heldout=held_files,
                     valid_action_steps=int(sum(e.valid.all(axis=-1).sum() for e in episodes)), read_s=round(read_s, 3))
    print(f"train: {len(episodes)} episode(s), {n} samples (25 Hz skill steps) to train on; held out "
          f"{len(held)} episode(s), {n_held} samples"
          + (f" ({', '.join(Path(f).name for f in held_files)})" if held_files else
             " (none: --val-fraction 0 or a single recording)")
          + f"; image {image_hw[0]}×{image_hw[1]}, read in {read_s:.1f} s")

    kw = dict(state_dim=len(state), action_dim=len(act), n_cam=len(cams), image_hw=image_hw, chunk=a.chunk,
              feature_loss_weight=a.feature_loss_weight, backbone_weights=a.backbone_weights)
    for k in ("hidden", "ff", "layers", "heads", "backbone"):
        if getattr(a, k) is not None:
            kw[k] = getattr(a, k)
    if a.tiny_channels:
        kw["tiny_channels"] = tuple(int(c) for c in a.tiny_channels.split(","))
    cfg = (HITConfig.cpu if a.cpu else HITConfig.tiny if a.tiny else HITConfig.paper)(**kw)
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
    total = step0 + steps
    print(f"train: {count_params(model):,} parameters, {steps} steps, batch {batch_size}, AdamW lr {lr:g} ({schedule}"
          f"{f', warm-up {warmup}' if warmup else ''}), seed {a.seed}, device {device}, {torch.get_num_threads()} "
          f"thread(s), preset {preset}")
    batcher = Batcher(episodes, stats, a.seed, cfg.proprio_inputs)
    held_b = Batcher(held, stats, a.seed, cfg.proprio_inputs) if held else None
    train_picks = batcher.fixed(a.eval_samples)
    held_picks = held_b.fixed(a.eval_samples) if held_b else []
    contract = dict(skill=a.skill or "pick", cameras=cams, image_hw=list(image_hw), state_joints=state,
                    action_joints=act, joint_mask=mask, inputs=list(cfg.inputs), chunk=a.chunk, rate_hz=a.rate_hz)

    def save(path: Path, step: int, optimizer: bool = True):
        cfg_d = cfg.to_dict()
        torch.save({"config": cfg_d, "state_dict": model.state_dict(), "optimizer": opt.state_dict() if optimizer else None,
                    "step": step, "stats": stats, "contract": contract, "made_by": made_by, "data": files,
                    "files_train": train_files, "files_heldout": held_files}, path)

    log = open(out / "train_log.jsonl", "a" if a.resume else "w")
    model.train()
    for g in opt.param_groups:
        g["lr"] = lr * lr_factor(step0 + 1, total, schedule, warmup)
    first = last = None
    hist: list[float] = []
    train_recs: list[dict] = []
    eval_recs: list[dict] = []
    best: dict | None = None
    win: dict[str, list[float]] = {}
    t_train = t_data = t_eval = c_train = 0.0

    def run_eval(step: int) -> dict:
        nonlocal best
        te = time.time()
        tr = evaluate(model, batcher, train_picks, device)
        he = evaluate(model, held_b, held_picks, device) if held_b else None
        rec = {"kind": "eval", "step": step, "lr": opt.param_groups[0]["lr"],
               **{f"train_{k}": v for k, v in tr.items()},
               **{f"heldout_{k}": (he[k] if he else None) for k in tr},
               "train_samples_eval": len(train_picks), "heldout_samples_eval": len(held_picks)}
        if he and (best is None or he["l1"] < best["heldout_l1"]):
            best = {"step": step, "heldout_l1": he["l1"], "heldout_l1_actions": he["l1_actions"],
                    "heldout_l1_root_command": he["l1_root_command"]}
            save(out / "best.pt", step, optimizer=False)
        rec["eval_s"] = round(time.time() - te, 3)
        rec["wall_s"] = round(time.time() - t_wall, 3)
        eval_recs.append(rec)
        log.write(json.dumps(rec) + "\n")
        log.flush()
        print(f"train: step {step} eval: train L1 {tr['l1']:.4f}" + (
            f", held-out L1 {he['l1']:.4f} (actions {he['l1_actions']:.4f}, root_command {he['l1_root_command']:.4f})"
            if he else "") + f" [{rec['eval_s']:.1f} s]")
        return rec

    for step in range(step0 + 1, total + 1):
        ts, cs = time.time(), time.process_time()
        b = {k: v.to(device, non_blocking=True) for k, v in batcher.batch(batch_size).items()}
        td = time.time()
        losses = model.losses(b["proprio"], b["image"], b["target"], b["valid"], b["future_image"])
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
        vals = {k: float(v.detach()) for k, v in losses.items()}  # syncs a GPU: the step's time is complete
        t_data += td - ts
        t_train += time.time() - ts
        c_train += time.process_time() - cs  # this process's CPU time, all threads: less load-dependent than wall
        for g in opt.param_groups:  # the next step's lr
            g["lr"] = lr * lr_factor(step + 1, total, schedule, warmup)
        for k, v in vals.items():
            win.setdefault(k, []).append(v)
        rec = {"kind": "train", "step": step, **vals, "lr": lr * lr_factor(step, total, schedule, warmup),
               "train_s": round(t_train, 3), "wall_s": round(time.time() - t_wall, 3)}
        first = first or rec
        last = rec
        hist.append(rec["loss"])
        if step % a.log_every == 0 or step == step0 + 1 or step == total:
            rec.update({f"{k}_mean": float(np.mean(v)) for k, v in win.items()})
            win = {}
            train_recs.append(rec)
            log.write(json.dumps(rec) + "\n")
            log.flush()
            print(f"train: step {step} loss {rec['loss']:.4f} l1 {rec['l1']:.4f} (actions {rec['l1_actions']:.4f}, "
                  f"root_command {rec['l1_root_command']:.4f}) feature {rec.get('feature', 0):.4f}; mean since last "
                  f"log l1 {rec['l1_mean']:.4f}; lr {rec['lr']:.3g} ({t_train / (step - step0):.3f} s/step, data "
                  f"{t_data / (step - step0):.3f})")
        if step % eval_every == 0 or step == step0 + 1 or step == total:
            t = time.time()
            run_eval(step)
            t_eval += time.time() - t
        if a.save_every and step % a.save_every == 0:
            save(out / f"step_{step}.pt", step)
    save(out / "last.pt", total)
    log.close()
    print(f"train: wrote {out / 'last.pt'}" + (f" and {out / 'best.pt'} (held-out best at step {best['step']})" if best else ""))
    tail = hist[-max(1, len(hist) // 10):]  # one batch's loss is noisy: also the mean over the last 10% of steps
    fin = eval_recs[-1]
    res = {"first": first, "last": last, "loss_tail_mean": float(np.mean(tail)) if tail else None,
           "loss_tail_steps": len(tail), "checkpoint": str(out / "last.pt"),
           "best_checkpoint": str(out / "best.pt") if best else None, "data": data_info, "steps": steps,
           "batch": batch_size, "lr": lr, "lr_schedule": schedule, "warmup_steps": warmup, "preset": preset,
           "params": count_params(model), "train_s": round(t_train, 3), "data_s": round(t_data, 3),
           "eval_s": round(t_eval, 3), "s_per_step": round(t_train / max(1, steps), 4),
           "cpu_s_per_step": round(c_train / max(1, steps), 4), "loadavg_1min_end": round(os.getloadavg()[0], 2),
           "samples_per_s": round(steps * batch_size / max(t_train, 1e-9), 2),
           "threads": torch.get_num_threads(), "device": str(device), "config": cfg.to_dict(),
           "eval_every": eval_every, "eval": eval_recs,
           "final": {k: fin[k] for k in fin if k.startswith(("train_l1", "heldout_l1"))},
           "best": best}
    if a.export:
        from export import export_onnx

        ctr = C.Contract(**contract, made_by=made_by, stats=stats)
        res["export"] = export_onnx(model.cpu().eval(), ctr, a.export)
    plot = a.plot or (str(Path(a.export).parent / f"{contract['skill']}_loss.png") if a.export else str(out / "loss.png"))
    title = (f"{contract['skill']}: {preset} preset, {count_params(model):,} params, batch {batch_size}, {steps} steps; "
             f"{len(episodes)} train / {len(held)} held-out episodes ({n} / {n_held} samples)")
    res["plot"] = plot_losses(train_recs, eval_recs, plot, title)
    res["wall_s"] = round(time.time() - t_wall, 3)
    if res["plot"]:
        print(f"train: wrote {res['plot']}")
    return res


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.stdout.reconfigure(line_buffering=True)  # progress lines show up at once in a log file too
    main()
