#!/usr/bin/env python3
"""Measures HIT configurations for the CPU recipe (README "CPU recipe"): seconds per training step (wall and
this process's CPU time) and, with --loss-steps, the train and held-out L1 after that many steps on real
demonstrations of one skill (the held-out recordings as train.py splits them).

  .venv-hit/bin/python scripts/hit/bench_cpu.py --data build/demos/v1 --skill pick --threads 2 \\
      --config c16-h64-l2:16,32,64,64:64:2 --config c32-h128-l4:32,64,128,128:128:4 --batch 16,32 --time-steps 8
  .venv-hit/bin/python scripts/hit/bench_cpu.py --data build/demos/v1 --skill pick --threads 2 \\
      --config c32-h128-l4:32,64,128,128:128:4 --batch 32 --loss-steps 300 --lr 3e-4

A config is NAME:CHANNELS:HIDDEN:LAYERS[:FF[:BATCH[:STEPS]]] (tiny backbone channels, transformer width, depth,
feed-forward width, default 2·hidden; 4 heads; BATCH and STEPS override --batch and --loss-steps for it). Prints one line per (config, batch) and a JSON list at the end
(--json FILE too). Timing excludes the first 2 steps (allocation). Keep runs short on a shared machine.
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
import train as T  # noqa: E402
from hit import HIT, HITConfig, inference_params  # noqa: E402


def parse_config(spec: str) -> tuple[str, dict, dict]:
    """NAME:CHANNELS:HIDDEN:LAYERS[:FF[:BATCH[:STEPS]]] → name, HITConfig keywords, {batch, steps} overrides."""
    parts = spec.split(":")
    name, ch, hidden, layers = parts[:4]
    ff = int(parts[4]) if len(parts) > 4 and parts[4] else 2 * int(hidden)
    over = {}
    if len(parts) > 5 and parts[5]:
        over["batch"] = int(parts[5])
    if len(parts) > 6 and parts[6]:
        over["steps"] = int(parts[6])
    return name, dict(backbone="tiny", tiny_channels=tuple(int(c) for c in ch.split(",")), hidden=int(hidden),
                      ff=ff, layers=int(layers), heads=4), over


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True)
    p.add_argument("--skill", default="pick")
    p.add_argument("--config", action="append", required=True)
    p.add_argument("--batch", default="16,32")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--time-steps", type=int, default=8)
    p.add_argument("--loss-steps", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--lr-schedule", default="cosine")
    p.add_argument("--warmup-steps", type=int, default=100)
    p.add_argument("--val-fraction", type=float, default=0.15)
    p.add_argument("--eval-samples", type=int, default=256)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    files = [f for f in T.expand_data(a.data) if D.recording_finished(f)]
    t0 = time.time()
    sd = D.read_skill_episodes(files, a.skill, state_joints=C.default_state_joints(),
                               action_joints=C.default_action_joints(), cameras=list(C.DEFAULT_CAMERAS))
    train_f, held_f = D.split_by_episode([e.path for e in sd.episodes], a.val_fraction)
    tr = [e for e in sd.episodes if e.path in train_f]
    he = [e for e in sd.episodes if e.path in held_f]
    hw = tuple(tr[0].images.shape[2:4])
    print(f"bench: {a.skill}: {len(tr)} train recordings ({sum(map(len, tr))} samples), {len(he)} held out "
          f"({sum(map(len, he))} samples: {[Path(f).name for f in held_f]}), image {hw}, read in {time.time() - t0:.0f} s; "
          f"{a.threads} thread(s), load average {os.getloadavg()[0]:.1f}", flush=True)
    stats = T.stats_lists(D.statistics(tr, C.STD_MIN))
    results = []
    for spec in a.config:
        name, kw, over = parse_config(spec)
        for bs in ([over["batch"]] if "batch" in over else [int(b) for b in a.batch.split(",")]):
            torch.manual_seed(0)
            cfg = HITConfig(image_hw=hw, **kw)
            model = HIT(cfg)
            opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=1e-4)
            bt = T.Batcher(tr, stats, 0, cfg.proprio_inputs)
            hb = T.Batcher(he, stats, 0, cfg.proprio_inputs) if he else None
            tp, hp = bt.fixed(a.eval_samples), (hb.fixed(a.eval_samples) if hb else [])
            n_steps = max(a.time_steps + 2, over.get("steps", a.loss_steps))
            loss_run = bool(over.get("steps", a.loss_steps))
            wall, cpu, data, evals = [], [], [], []
            la = []
            for step in range(1, n_steps + 1):
                for g in opt.param_groups:
                    g["lr"] = a.lr * T.lr_factor(step, n_steps, a.lr_schedule, a.warmup_steps)
                w0, c0 = time.perf_counter(), time.process_time()
                b = bt.batch(bs)
                d = time.perf_counter() - w0
                out = model.losses(b["proprio"], b["image"], b["target"], b["valid"], b["future_image"])
                opt.zero_grad(set_to_none=True)
                out["loss"].backward()
                opt.step()
                if step > 2:
                    wall.append(time.perf_counter() - w0)
                    cpu.append(time.process_time() - c0)
                    data.append(d)
                    la.append(os.getloadavg()[0])
                if loss_run and (step % a.eval_every == 0 or step == n_steps):
                    e_tr = T.evaluate(model, bt, tp, "cpu")
                    e_he = T.evaluate(model, hb, hp, "cpu") if hb else {}
                    evals.append({"step": step, "train_l1": e_tr["l1"], **{f"heldout_{k}": v for k, v in e_he.items()}})
                    print(f"bench:   {name} b{bs} step {step}: train L1 {e_tr['l1']:.4f}, held-out L1 "
                          f"{e_he.get('l1', float('nan')):.4f} (actions {e_he.get('l1_actions', float('nan')):.4f}, "
                          f"root_command {e_he.get('l1_root_command', float('nan')):.4f}); "
                          f"{np.mean(wall):.3f} s/step so far", flush=True)
            r = {"config": name, "spec": spec, "batch": bs, "threads": a.threads, "params": inference_params(model),
                 "s_per_step": float(np.median(wall)), "s_per_step_mean": float(np.mean(wall)),
                 "cpu_s_per_step": float(np.median(cpu)), "data_s_per_step": float(np.median(data)),
                 "samples_per_s": bs / float(np.median(wall)), "loadavg": float(np.mean(la)), "steps": n_steps,
                 "evals": evals}
            results.append(r)
            print(f"bench: {name:>16} batch {bs:>3}: {r['params']:>9,} params, {r['s_per_step']:.3f} s/step wall "
                  f"(mean {r['s_per_step_mean']:.3f}), {r['cpu_s_per_step']:.3f} CPU s/step, data "
                  f"{r['data_s_per_step'] * 1e3:.1f} ms/step, load avg {r['loadavg']:.1f}", flush=True)
    print(json.dumps(results))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1) + "\n")
    return results


if __name__ == "__main__":
    main()
