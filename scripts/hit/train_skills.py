#!/usr/bin/env python3
"""One HIT per skill from task demonstrations: crop, train, export, check against the pipeline.

  scripts/eval task-g1 --trials 40 --seed 1000 --record-demos demos/     # successful expert episodes (training block)
  scripts/hit/train_skills.py --data demos/ --cpu                          # CPU recipe: ~10–15 min per skill on 2 cores
  scripts/hit/train_skills.py --data demos/ --tiny                         # plumbing: tiny models, 300 steps
  scripts/hit/train_skills.py --data demos/ --paper-size --device cuda     # GPU: the paper's size, 100k steps
  → build/hit/skills/{push,pick,place}.onnx, <skill>_loss.png, skills.toml, train_summary.json (what
    skills.backend=hit loads)

For each skill (--skills, default push,pick,place) train.py trains on that skill's segments of every
recording — the sim-time intervals between its step_start and step_end on /supervisor/events, by default
only steps whose ground truth is "completed" (--ground-truth any|LIST) — and exports
OUT/<skill>.onnx (contract hit/2: the non-privileged inputs of contract.ALLOWED_INPUTS in, actions and
root_command out, normalisation inside the graph). The image size is the recordings' camera size (--image-hw H W
overrides it, frames are then resized; recordings of different sizes are refused, naming them); the rest of
the contract is the pipeline's (--pipeline, default config/pipelines/task-g1.toml): its [cameras] names, the
robot's joints as qpos/qvel, and actions = 14 arm + 3 waist joints with joint_mask 1 exactly on the tracker's
external_joints (the same joint set as config/skills/hit_tiny.onnx, so learned and plumbing models can share
a pipeline). OUT/skills.toml (the manifest) says which command and demonstrations made the models and, in
its [set] table, what the pipeline needs to run them: "cameras.width_px", "cameras.height_px" (the models'
image size), "tracker.command_source" = "skill" and "hit.mode" = "temporal_ensemble" (ACT's temporal ensemble:
on the tuning block it beat re-planning from each newest chunk; the supervisor applies them when --set
skills.backend=hit loads the folder). Every export is checked with ONNX Runtime (verify_onnx.py: contract keys, allowed inputs,
shapes, torch vs ONNX Runtime on both outputs) and against the pipeline with the manifest applied, as
services/mid/hit checks it (cameras, size, joints on the robot, chunk, rate, the same joints and chunk in
every skill).

Held out: --val-fraction (default 0.15, at least 1) of each skill's recordings, by recording (train.py,
dataset.split_by_episode), never trained on; evaluated every --eval-every steps (train_log.jsonl) and plotted
with the train loss in OUT/<skill>_loss.png.

Prints per skill: segments, samples and episodes train/held-out, final train and held-out L1, best held-out
L1 and its step, wall time, s/step, samples/s, parameters, model size, export path; writes
OUT/train_summary.json with the same and the file names. Checkpoints and logs go to --work (default
OUT/runs/<skill>/: last.pt, best.pt, train_log.jsonl).

Runs under .venv-hit (scripts/hit/setup); started with another python it re-executes itself there.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
_VENV_PY = ROOT / ".venv-hit/bin/python"


def _ensure_venv() -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        if _VENV_PY.exists() and not os.environ.get("G1RT_TRAIN_SKILLS_REEXEC"):
            os.environ["G1RT_TRAIN_SKILLS_REEXEC"] = "1"
            os.execv(str(_VENV_PY), [str(_VENV_PY), __file__, *sys.argv[1:]])
        raise SystemExit("train_skills.py: torch is not importable: run scripts/hit/setup (makes .venv-hit)")


if __name__ == "__main__":
    # Passive OpenMP waits (train.py; README "CPU recipe"): set before torch is first imported.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    _ensure_venv()

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402

sys.path.insert(0, str(HERE))
import contract as C  # noqa: E402
import dataset as D  # noqa: E402
from presets import CPU_PRESET  # noqa: E402

DEFAULT_SKILLS = ("push", "pick", "place")
DEFAULT_PIPELINE = ROOT / "config/pipelines/task-g1.toml"
DEFAULT_OUT = ROOT / "build/hit/skills"


class SkillsError(RuntimeError):
    pass


# --- the pipeline's side of the contract ---------------------------------------------------------------------

def pipeline_contract(path: str | Path) -> dict:
    """What a skill model for this pipeline must say: cameras, image size, robot joints, driven joints."""
    path = Path(path)
    with open(path, "rb") as f:
        p = tomllib.load(f)
    cams = p.get("cameras")
    if not cams:
        raise SkillsError(f"{path}: no [cameras]: a HIT skill needs the pipeline's head cameras")
    robot_toml = ROOT / p.get("sim", {}).get("robot", str(C.ROBOT_TOML.relative_to(ROOT)))
    with open(robot_toml, "rb") as f:
        robot = list(tomllib.load(f)["joints"])
    external = list(p.get("tracker", {}).get("external_joints", []))
    if not external:
        raise SkillsError(f"{path}: [tracker] external_joints is empty: the tracker takes no q_ref from skills")
    return {"pipeline": str(path), "cameras": list(cams["names"]),
            "image_hw": [int(cams.get("height_px", 240)), int(cams.get("width_px", 320))],
            "robot_joints": robot, "external_joints": external, "chunk": 50, "rate_hz": 25.0}


def pipeline_problems(models: dict[str, str | Path], pc: dict) -> dict[str, list[str]]:
    """services/mid/hit's checks of each model's metadata against the pipeline (empty lists: all fine):
    the hit/2 contract itself (allowed inputs only, both outputs), camera names/count/size, every joint on
    the robot, 25 Hz, the driven joints = the tracker's external_joints, and every skill with the same action
    joints and chunk as the first."""
    import onnx

    out: dict[str, list[str]] = {}
    first = None
    for skill, path in models.items():
        probs: list[str] = []
        md = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
        try:
            c = C.Contract.from_metadata(md)
        except (ValueError, AssertionError) as e:
            out[skill] = [f"contract: {e}"]
            continue
        if c.skill != skill:
            probs.append(f"g1rt.skill = {c.skill!r}, expected {skill!r}")
        if c.cameras != pc["cameras"]:
            probs.append(f"cameras {c.cameras}, the pipeline's [cameras] names are {pc['cameras']}")
        if list(c.image_hw) != pc["image_hw"]:
            probs.append(f"image_hw {list(c.image_hw)}, the pipeline renders {pc['image_hw']} (H, W)")
        robot = set(pc["robot_joints"])
        for key, names in (("state_joints", c.state_joints), ("action_joints", c.action_joints)):
            bad = [j for j in names if j not in robot]
            if bad:
                probs.append(f"{key} {bad} not on the robot")
        driven = [j for j, m in zip(c.action_joints, c.joint_mask) if m]
        if set(driven) != set(pc["external_joints"]):
            probs.append(f"driven joints {driven} != the tracker's external_joints {pc['external_joints']}")
        if float(c.rate_hz) != pc["rate_hz"]:
            probs.append(f"rate_hz {c.rate_hz}, the skill layer runs at {pc['rate_hz']}")
        if first is None:
            first = (skill, c)
        elif (c.action_joints, c.chunk) != (first[1].action_joints, first[1].chunk):
            probs.append(f"action joints / chunk differ from skill {first[0]}'s (every skill of a pipeline drives "
                         "the same joints with the same chunk)")
        out[skill] = probs
    return out


# --- main ---------------------------------------------------------------------------------------------------

def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, help="demo folder(s) (their *.mcap) or MCAP files")
    p.add_argument("--skills", default=",".join(DEFAULT_SKILLS), help="comma list (default push,pick,place)")
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--cpu", action="store_true",
                      help="the CPU recipe (presets.CPU_PRESET, measured on 2 cores: README \"CPU recipe\"): "
                           f"{CPU_PRESET['tiny_channels']}-channel ResNet, hidden {CPU_PRESET['hidden']}, "
                           f"{CPU_PRESET['layers']} layers, batch {CPU_PRESET['batch']}, {CPU_PRESET['steps']} steps, "
                           f"lr {CPU_PRESET['lr']:g} cosine, {CPU_PRESET['threads']} threads")
    size.add_argument("--tiny", action="store_true", help="tiny HIT (plumbing: hidden 64, 2 layers, small ResNet, 300 steps)")
    size.add_argument("--paper-size", action="store_true", help="the paper's HIT (ResNet-18, hidden 512, 6 layers): a GPU job")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="models, skills.toml, loss plots and train_summary.json "
                                                           "(default build/hit/skills)")
    p.add_argument("--work", default=None, help="checkpoints and logs, one folder per skill (default OUT/runs)")
    p.add_argument("--pipeline", default=str(DEFAULT_PIPELINE), help="the pipeline the skills are for (contract)")
    p.add_argument("--image-hw", type=int, nargs=2, metavar=("H", "W"), default=None,
                   help="model image size (default: the recordings' frame size; mixed sizes are refused)")
    p.add_argument("--ground-truth", default=None, help="steps whose ground_truth is in this comma list (default completed), or 'any'")
    p.add_argument("--steps", type=int, default=None,
                   help=f"default {CPU_PRESET['steps']} with --cpu, 300 with --tiny, 100000 with --paper-size")
    p.add_argument("--batch", type=int, default=None,
                   help=f"default {CPU_PRESET['batch']} with --cpu, 8 with --tiny, 34 (paper) with --paper-size")
    p.add_argument("--lr", type=float, default=None, help="peak lr; default: train.py's (1e-3 cpu, 1e-4 tiny, 1e-5 paper)")
    p.add_argument("--lr-schedule", choices=["constant", "cosine"], default=None, help="default: train.py's (cosine with --cpu)")
    p.add_argument("--warmup-steps", type=int, default=None, help="default: train.py's (100 with --cpu, else 0)")
    p.add_argument("--val-fraction", type=float, default=0.15, help="recordings held out per skill (by recording; at least 1)")
    p.add_argument("--eval-every", type=int, default=None, help="held-out evaluation every N steps (default: train.py's: 150 with --cpu, else steps/20)")
    p.add_argument("--eval-samples", type=int, default=256, help="fixed evaluation subset size (held-out and train)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None,
                   help=f"torch CPU threads (default {CPU_PRESET['threads']} with --cpu, else 1)")
    p.add_argument("--device", default=None, help="torch device (default cpu with --cpu and --tiny, auto with --paper-size)")
    p.add_argument("--skip-unfinished", action="store_true",
                   help="leave out recordings that are still being written (no MCAP summary) instead of refusing them")
    p.add_argument("--frame-stride", type=int, default=1, help="use every Nth frame pair (memory: ~11.5 MB per s at 1)")
    p.add_argument("--backbone-weights", default=None, help="ResNet-18 ImageNet state dict (with --paper-size)")
    p.add_argument("--save-every", type=int, default=None, help="checkpoint every N steps (default: only at the end)")
    p.add_argument("--log-every", type=int, default=None)
    p.add_argument("--skip-missing", action="store_true", help="train the skills that have data, report the others")
    return p.parse_args(argv)


def _scan(files: list[str]) -> dict[str, list[D.Segment]]:
    """Every recording's step segments (events only: cheap). Errors name the file."""
    return {f: D.step_segments(D.read_events(f), D.end_time_s(f)) for f in files}


def recordings_hw(files: list[str], cameras: list[str]) -> dict[str, tuple[int, int]]:
    """Each recording's camera frame size (H, W) (every camera the same); SkillsError naming a recording whose
    cameras are missing or differ."""
    out = {}
    for f in files:
        hw = D.frame_hw(f, cameras)
        missing = [c for c in cameras if c not in hw]
        if missing:
            raise SkillsError(f"{f}: no frames on the cameras {missing} (topics {[D.camera_topic(c) for c in missing]}): "
                              "record with the cameras on (scripts/eval task-g1 --record-demos DIR)")
        if len(set(hw.values())) > 1:
            raise SkillsError(f"{f}: cameras of different sizes {hw}")
        out[f] = next(iter(hw.values()))
    return out


def image_size(files: list[str], cameras: list[str], wanted: list[int] | None) -> tuple[tuple[int, int], dict]:
    """The models' image size (H, W): `wanted`, else the recordings' frame size, refusing recordings of mixed
    sizes (naming the files of each size). Also returns {(H, W): [files]}."""
    by: dict[tuple[int, int], list[str]] = {}
    for f, hw in recordings_hw(files, cameras).items():
        by.setdefault(hw, []).append(f)
    if wanted:
        return (int(wanted[0]), int(wanted[1])), by
    if len(by) > 1:
        raise SkillsError("recordings of different camera sizes: " + "; ".join(
            f"{w}×{h} (W×H): {', '.join(Path(f).name for f in fs)}" for (h, w), fs in sorted(by.items()))
            + " — train on recordings of one size, or give --image-hw H W to resize them all")
    return next(iter(by)), by


def manifest_set(image_hw: tuple[int, int]) -> dict:
    """The pipeline keys the models need ([set] of skills.toml; the supervisor applies them)."""
    return {"cameras.width_px": int(image_hw[1]), "cameras.height_px": int(image_hw[0]),
            "tracker.command_source": "skill", "hit.mode": "temporal_ensemble"}


def manifest_text(made_by: str, files: list[str], image_hw: tuple[int, int], models: dict[str, str],
                  heldout: dict[str, list[str]], preset: str) -> str:
    """OUT/skills.toml: comments saying exactly which command and demonstrations made the models, and the
    [set] table of dotted pipeline keys they need."""
    def q(v):
        return f'"{v}"' if isinstance(v, str) else str(v)

    lines = ["# HIT skill models of this folder, made by scripts/hit/train_skills.py — the exact command:",
             f"#   {made_by}",
             f"# preset {preset}, image {image_hw[0]}×{image_hw[1]} (H×W), contract {C.CONTRACT}; models: "
             + ", ".join(f"{s} = {Path(m).name}" for s, m in models.items()),
             f"# from these {len(files)} demonstration recording(s):"]
    lines += [f"#   {f}" for f in files]
    for s, fs in heldout.items():
        lines.append(f"# held out (never trained on) for {s}: " + (", ".join(Path(f).name for f in fs) or "none"))
    lines += ["#",
              "# What the models need from the pipeline: `--set skills.backend=hit` (with skills.hit_models_dir = this",
              "# folder) applies [set] over the pipeline (services/supervisor resolve.rs, apply_skills_manifest).",
              "[set]"]
    lines += [f'"{k}" = {q(v)}' for k, v in manifest_set(image_hw).items()]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    import torch

    import train

    a = parse(argv)
    made_by = C.command_line()
    t_all = time.time()
    skills = [s.strip() for s in a.skills.split(",") if s.strip()]
    if not skills:
        raise SkillsError("--skills is empty")
    out = Path(a.out)
    work = Path(a.work) if a.work else out / "runs"
    pc = pipeline_contract(a.pipeline)
    files = train.expand_data(a.data)
    unfinished = [f for f in files if not D.recording_finished(f)]
    if unfinished and not a.skip_unfinished:
        raise SkillsError(f"unfinished recording(s) (no MCAP summary: still being written, or cut off): "
                          f"{', '.join(unfinished)} — wait for them, or --skip-unfinished leaves them out")
    if unfinished:
        print(f"train_skills: leaving out {len(unfinished)} unfinished recording(s): "
              f"{', '.join(Path(f).name for f in unfinished)}")
        files = [f for f in files if f not in unfinished]
    if not files:
        raise SkillsError("no finished recordings")
    gt = D.parse_ground_truth(a.ground_truth)
    preset = "cpu" if a.cpu else "tiny" if a.tiny else "paper"
    steps = a.steps if a.steps is not None else {"cpu": CPU_PRESET["steps"], "tiny": 300, "paper": 100_000}[preset]
    batch = a.batch if a.batch is not None else {"cpu": CPU_PRESET["batch"], "tiny": 8, "paper": 34}[preset]
    threads = a.threads if a.threads is not None else (CPU_PRESET["threads"] if a.cpu else 1)
    device = a.device or ("auto" if a.paper_size else "cpu")
    image_hw, by_size = image_size(files, pc["cameras"], a.image_hw)
    rec_sizes = ", ".join(f"{w}×{h}" for h, w in by_size)
    # The pipeline as the models will run in it: skills.toml's [set] over --pipeline (the camera size).
    pc_run = {**pc, "image_hw": [image_hw[0], image_hw[1]]}

    t_scan = time.time()
    segs = _scan(files)
    print(f"train_skills: {len(files)} recording(s) (frames {rec_sizes} W×H), events read in {time.time() - t_scan:.1f} s; "
          f"models at {image_hw[1]}×{image_hw[0]} (W×H); pipeline {Path(pc['pipeline']).name}: cameras {pc['cameras']} "
          f"(renders {pc['image_hw'][1]}×{pc['image_hw'][0]}; skills.toml sets {image_hw[1]}×{image_hw[0]}), "
          f"driven joints = {len(pc['external_joints'])} external_joints; preset {preset}")
    plan: dict[str, list[D.Segment]] = {}
    for s in skills:
        use = [x for v in segs.values() for x in D.select_segments(v, s, gt)]
        ran = [x for v in segs.values() for x in v if x.skill == s]
        plan[s] = use
        print(f"train_skills: {s:>6}: ran {len(ran)} time(s), {len(use)} step(s) with ground truth "
              f"{'any' if gt is None else '/'.join(sorted(gt))} ({sum(x.duration_s for x in use):.1f} s)")
    missing = {s: D._tally([x for v in segs.values() for x in v if x.skill == s]) for s in skills if not plan[s]}
    if missing and not a.skip_missing:
        raise SkillsError("no usable steps for " + "; ".join(f"{s} (its steps: {t})" for s, t in missing.items())
                          + f" — every step found: {D._tally([x for v in segs.values() for x in v])}; "
                          "--ground-truth any uses unfinished/failed steps too, --skip-missing trains the others")

    summary: dict = {"made_by": made_by, "pipeline": pc["pipeline"], "data": files, "unfinished_left_out": unfinished,
                     "size": preset, "preset": preset, "image_hw": list(image_hw),
                     "ground_truth": "any" if gt is None else sorted(gt), "steps": steps, "batch": batch,
                     "seed": a.seed, "threads": threads, "device": device, "val_fraction": a.val_fraction,
                     "torch": torch.__version__, "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                     "skills": {}, "skipped": {s: f"no usable steps ({t})" for s, t in missing.items()}}
    models: dict[str, str] = {}
    heldout: dict[str, list[str]] = {}
    log_every = a.log_every or max(1, steps // 50)
    for s in skills:
        if s in missing:
            continue
        argv_s = ["--data", *files, "--skill", s, "--out", str(work / s), "--export", str(out / f"{s}.onnx"),
                  "--steps", str(steps), "--batch", str(batch), "--seed", str(a.seed), "--threads", str(threads),
                  "--device", device, "--frame-stride", str(a.frame_stride),
                  "--image-hw", str(image_hw[0]), str(image_hw[1]), "--cameras", ",".join(pc["cameras"]),
                  "--state-joints", json.dumps(pc["robot_joints"]),
                  "--action-joints", json.dumps(C.arm_joints() + C.waist_joints()),
                  "--mask", ",".join(pc["external_joints"]),
                  "--val-fraction", str(a.val_fraction), "--eval-samples", str(a.eval_samples),
                  "--save-every", str(a.save_every or 0), "--log-every", str(log_every)]
        for flag, v in (("--ground-truth", a.ground_truth), ("--lr", a.lr), ("--lr-schedule", a.lr_schedule),
                        ("--warmup-steps", a.warmup_steps), ("--eval-every", a.eval_every),
                        ("--backbone-weights", a.backbone_weights)):
            if v is not None:
                argv_s += [flag, str(v)]
        if a.tiny:
            argv_s.append("--tiny")
        if a.cpu:
            argv_s.append("--cpu")
        print(f"train_skills: --- {s} ---")
        res = train.main(argv_s)
        ex = res["export"]
        models[s] = ex["path"]
        d = res["data"]
        heldout[s] = d["files_heldout"]
        fin, best = res["final"], res["best"] or {}
        summary["skills"][s] = {
            "segments": d["segments"], "segment_seconds": d["segment_seconds"],
            "samples_train": d["samples"], "samples_heldout": d["samples_heldout"],
            "episodes_train": d["episodes"], "episodes_heldout": d["episodes_heldout"],
            "files_train": [Path(f).name for f in d["files_train"]],
            "files_heldout": [Path(f).name for f in d["files_heldout"]],
            "steps": res["steps"], "batch": res["batch"], "lr": res["lr"], "lr_schedule": res["lr_schedule"],
            "warmup_steps": res["warmup_steps"], "threads": res["threads"],
            "wall_s": res["wall_s"], "read_s": d["read_s"], "train_s": res["train_s"], "eval_s": res["eval_s"],
            "s_per_step": res["s_per_step"], "cpu_s_per_step": res["cpu_s_per_step"],
            "samples_per_s": res["samples_per_s"], "loadavg_1min_end": res["loadavg_1min_end"],
            "data_s_per_step": round(res["data_s"] / max(1, res["steps"]), 4),
            "final_train_l1": fin.get("train_l1"),
            "final_train_loss_batch_mean_last_10pct": res["loss_tail_mean"],
            "final_heldout_l1": fin.get("heldout_l1"), "final_heldout_l1_actions": fin.get("heldout_l1_actions"),
            "final_heldout_l1_root_command": fin.get("heldout_l1_root_command"),
            "best_heldout_l1": best.get("heldout_l1"), "best_heldout_step": best.get("step"),
            "best_checkpoint": res["best_checkpoint"],
            "loss_first": res["first"]["loss"], "loss_last": res["last"]["loss"],
            "params": res["params"], "onnx": ex["path"], "onnx_bytes": ex["bytes"], "onnx_params": ex["params"],
            "image_hw": list(res["config"]["image_hw"]), "config": res["config"], "plot": res["plot"],
            "torch_vs_onnxruntime_max_abs_diff": ex.get("max_abs_diff"),
            "torch_vs_onnxruntime_max_abs_diff_per_output": ex.get("max_abs_diff_per_output"),
            "contract_ok": ex.get("contract_ok"),
            "checkpoint": res["checkpoint"], "device": res["device"],
            "per_file": d["per_file"],
        }
    probs = pipeline_problems(models, pc_run) if models else {}
    for s, pr in probs.items():
        summary["skills"][s]["pipeline_problems"] = pr
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "skills.toml"
    if models:
        manifest.write_text(manifest_text(made_by, files, image_hw, models, heldout, preset))
        summary["manifest"] = str(manifest)
        summary["manifest_set"] = manifest_set(image_hw)
    summary["wall_s"] = round(time.time() - t_all, 3)
    summary_path = out / "train_summary.json"
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")

    f4 = lambda x: "—" if x is None else f"{x:.4f}"  # noqa: E731
    print("train_skills: skill  samples train/held-out  episodes  train L1  held-out L1 (actions, root_command)  "
          "best held-out (step)  wall s  s/step  samples/s  params  ONNX")
    for s, r in summary["skills"].items():
        ok = "ok" if r["contract_ok"] and not r["pipeline_problems"] else "PROBLEMS: " + "; ".join(r["pipeline_problems"])
        print(f"train_skills: {s:>6} {r['samples_train']:>7}/{r['samples_heldout']:<7} {r['episodes_train']:>4}/"
              f"{r['episodes_heldout']:<3} {f4(r['final_train_l1'])}  {f4(r['final_heldout_l1'])} "
              f"({f4(r['final_heldout_l1_actions'])}, {f4(r['final_heldout_l1_root_command'])})  "
              f"{f4(r['best_heldout_l1'])} ({r['best_heldout_step']})  {r['wall_s']:.0f}  {r['s_per_step']:.3f}  "
              f"{r['samples_per_s']:.1f}  {r['params']:,}  {r['onnx']} ({r['onnx_bytes'] / 1e6:.2f} MB, "
              f"{r['image_hw'][1]}×{r['image_hw'][0]}, contract {ok}); held out {', '.join(r['files_heldout']) or 'none'}; "
              f"plot {r['plot']}")
    for s, why in summary["skipped"].items():
        print(f"train_skills: {s:>6} skipped: {why}")
    if models:
        print(f"train_skills: wrote {manifest} ([set] {json.dumps(summary['manifest_set'])})")
    print(f"train_skills: wrote {summary_path}")
    bad = {s: pr for s, pr in probs.items() if pr} | {s: ["verify_onnx: contract not ok"] for s, r in summary["skills"].items()
                                                       if not r["contract_ok"]}
    if bad:
        raise SkillsError(f"exported models don't fit {pc['pipeline']} with {manifest.name} applied: {bad}")
    summary["summary_path"] = str(summary_path)
    return summary


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.stdout.reconfigure(line_buffering=True)  # progress lines show up at once in a log file too
    try:
        main()
    except (SkillsError, D.DatasetError) as e:
        print(f"train_skills: error: {e}", file=sys.stderr)
        sys.exit(2)
