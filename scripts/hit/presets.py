"""Training recipes (stdlib only, so train_skills.py's arguments and manifest need no torch).

`CPU_PRESET` is `--cpu` of train.py / train_skills.py: the model sizes and optimisation chosen from the
measurements in README.md "CPU recipe" (s/step on 2 threads at 96×128, held-out L1 on real task-g1
demonstrations): the tiny backbone (3×3 stem + 3 BasicBlocks, stride 32) with `tiny_channels`, a decoder-only
transformer of `layers` blocks at width `hidden`, and AdamW at peak `lr` with `warmup_steps` of linear
warm-up and a cosine decay to 10 % at `steps`. `PRESETS` holds each recipe's optimisation defaults (flags
override each; eval_every None: steps / 20).
"""

CPU_PRESET = dict(tiny_channels=(32, 64, 128, 128), hidden=128, ff=256, layers=2, heads=4,
                  steps=1500, batch=16, lr=1e-3, lr_schedule="cosine", warmup_steps=100, eval_every=150, threads=2)

PRESETS = {
    "paper": dict(steps=100_000, batch=34, lr=1e-5, lr_schedule="constant", warmup_steps=0, eval_every=None),
    "tiny": dict(steps=200, batch=34, lr=1e-4, lr_schedule="constant", warmup_steps=0, eval_every=None),
    "cpu": {k: CPU_PRESET[k] for k in ("steps", "batch", "lr", "lr_schedule", "warmup_steps", "eval_every")},
}
MIN_LR_RATIO = 0.1  # cosine: decays to this fraction of the peak lr at the last step
