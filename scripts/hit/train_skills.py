#!/usr/bin/env python3
"""One HIT per skill from task demonstrations: crop, train, export, check against the pipeline.

  scripts/eval task-g1 --trials 20 --seed 0 --record-demos demos/        # successful expert episodes
  scripts/hit/train_skills.py --data demos/ --tiny                         # CPU: tiny models, 300 steps
  scripts/hit/train_skills.py --data demos/ --paper-size --device cuda     # GPU: the paper's size, 100k steps
  → build/hit/skills/{push,pick,place}.onnx + train_summary.json (what skills.backend=hit loads)

For each skill (--skills, default push,pick,place) train.py trains on that skill's segments of every
recording — the sim-time intervals between its step_start and step_end on /supervisor/events, by default
only steps whose ground truth is "completed" (--ground-truth any|LIST) — and exports
OUT/<skill>.onnx (contract hit/2: the non-privileged inputs of contract.ALLOWED_INPUTS in, actions and
root_command out, normalisation inside the graph). The contract is the pipeline's (--pipeline, default
config/pipelines/task-g1.toml): its [cameras] names and size, the robot's joints as qpos/qvel, and actions =
14 arm + 3 waist joints with joint_mask 1 exactly on the tracker's external_joints (the same joint set as
config/skills/hit_tiny.onnx, so learned and plumbing models can share a pipeline). Every export is checked
with ONNX Runtime (verify_onnx.py: contract keys, allowed inputs, shapes, torch vs ONNX Runtime on both
outputs) and against the pipeline as services/mid/hit checks it (cameras, size, joints on the robot, chunk,
rate, the same joints and chunk in every skill).

Prints per skill: segments, samples, train loss first/last, train time, model size, export path; writes
OUT/train_summary.json. Checkpoints and logs go to --work (default OUT/runs/<skill>/).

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
    _ensure_venv()

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402

sys.path.insert(0, str(HERE))
import contract as C  # noqa: E402
import dataset as D  # noqa: E402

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
    size.add_argument("--tiny", action="store_true", help="tiny HIT (CPU: hidden 64, 2 layers, small ResNet)")
    size.add_argument("--paper-size", action="store_true", help="the paper's HIT (ResNet-18, hidden 512, 6 layers): a GPU job")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="models and train_summary.json (default build/hit/skills)")
    p.add_argument("--work", default=None, help="checkpoints and logs, one folder per skill (default OUT/runs)")
    p.add_argument("--pipeline", default=str(DEFAULT_PIPELINE), help="the pipeline the skills are for (contract)")
    p.add_argument("--ground-truth", default=None, help="steps whose ground_truth is in this comma list (default completed), or 'any'")
    p.add_argument("--steps", type=int, default=None, help="default 300 with --tiny, 100000 with --paper-size")
    p.add_argument("--batch", type=int, default=None, help="default 8 with --tiny, 34 (paper) with --paper-size")
    p.add_argument("--lr", type=float, default=None, help="default: train.py's (1e-4 tiny, 1e-5 paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--device", default=None, help="torch device (default cpu with --tiny, auto with --paper-size)")
    p.add_argument("--frame-stride", type=int, default=1, help="use every Nth frame pair (memory: ~11.5 MB per s at 1)")
    p.add_argument("--backbone-weights", default=None, help="ResNet-18 ImageNet state dict (with --paper-size)")
    p.add_argument("--save-every", type=int, default=None, help="checkpoint every N steps (default: only at the end)")
    p.add_argument("--log-every", type=int, default=None)
    p.add_argument("--skip-missing", action="store_true", help="train the skills that have data, report the others")
    return p.parse_args(argv)


def _scan(files: list[str]) -> dict[str, list[D.Segment]]:
    """Every recording's step segments (events only: cheap). Errors name the file."""
    return {f: D.step_segments(D.read_events(f), D.end_time_s(f)) for f in files}


def main(argv=None) -> dict:
    import torch

    import train

    a = parse(argv)
    made_by = C.command_line()
    skills = [s.strip() for s in a.skills.split(",") if s.strip()]
    if not skills:
        raise SkillsError("--skills is empty")
    out = Path(a.out)
    work = Path(a.work) if a.work else out / "runs"
    pc = pipeline_contract(a.pipeline)
    files = train.expand_data(a.data)
    gt = D.parse_ground_truth(a.ground_truth)
    steps = a.steps if a.steps is not None else (300 if a.tiny else 100_000)
    batch = a.batch if a.batch is not None else (8 if a.tiny else 34)
    device = a.device or ("cpu" if a.tiny else "auto")

    t_scan = time.time()
    segs = _scan(files)
    print(f"train_skills: {len(files)} recording(s), events read in {time.time() - t_scan:.1f} s; "
          f"pipeline {Path(pc['pipeline']).name}: cameras {pc['cameras']} {pc['image_hw'][1]}×{pc['image_hw'][0]}, "
          f"driven joints = {len(pc['external_joints'])} external_joints")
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

    summary: dict = {"made_by": made_by, "pipeline": pc["pipeline"], "data": files, "size": "tiny" if a.tiny else "paper",
                     "ground_truth": "any" if gt is None else sorted(gt), "steps": steps, "batch": batch,
                     "seed": a.seed, "threads": a.threads, "torch": torch.__version__, "skills": {},
                     "skipped": {s: f"no usable steps ({t})" for s, t in missing.items()}}
    models: dict[str, str] = {}
    for s in skills:
        if s in missing:
            continue
        argv_s = ["--data", *files, "--skill", s, "--out", str(work / s), "--export", str(out / f"{s}.onnx"),
                  "--steps", str(steps), "--batch", str(batch), "--seed", str(a.seed), "--threads", str(a.threads),
                  "--device", device, "--frame-stride", str(a.frame_stride),
                  "--image-hw", str(pc["image_hw"][0]), str(pc["image_hw"][1]), "--cameras", ",".join(pc["cameras"]),
                  "--state-joints", json.dumps(pc["robot_joints"]),
                  "--action-joints", json.dumps(C.arm_joints() + C.waist_joints()),
                  "--mask", ",".join(pc["external_joints"]),
                  "--save-every", str(a.save_every or 0), "--log-every", str(a.log_every or max(1, steps // 10))]
        if a.ground_truth:
            argv_s += ["--ground-truth", a.ground_truth]
        if a.tiny:
            argv_s.append("--tiny")
        if a.lr is not None:
            argv_s += ["--lr", str(a.lr)]
        if a.backbone_weights:
            argv_s += ["--backbone-weights", a.backbone_weights]
        print(f"train_skills: --- {s} ---")
        res = train.main(argv_s)
        ex = res["export"]
        models[s] = ex["path"]
        summary["skills"][s] = {
            "segments": res["data"]["segments"], "segment_seconds": res["data"]["segment_seconds"],
            "recordings_used": res["data"]["episodes"], "samples": res["data"]["samples"],
            "loss_first": res["first"]["loss"], "loss_last": res["last"]["loss"],
            "loss_mean_last_10pct": res["loss_tail_mean"],
            "l1_first": res["first"]["l1"], "l1_last": res["last"]["l1"],
            "train_s": res["train_s"], "s_per_step": round(res["train_s"] / max(1, steps), 4),
            "params": res["params"], "onnx": ex["path"], "onnx_bytes": ex["bytes"], "onnx_params": ex["params"],
            "torch_vs_onnxruntime_max_abs_diff": ex.get("max_abs_diff"),
            "torch_vs_onnxruntime_max_abs_diff_per_output": ex.get("max_abs_diff_per_output"),
            "contract_ok": ex.get("contract_ok"),
            "checkpoint": res["checkpoint"], "device": res["device"],
            "per_file": res["data"]["per_file"],
        }
    probs = pipeline_problems(models, pc) if models else {}
    for s, pr in probs.items():
        summary["skills"][s]["pipeline_problems"] = pr
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "train_summary.json"
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")

    print("train_skills: skill  segments  samples  loss first → last (mean last 10%)  train s    params  ONNX")
    for s, r in summary["skills"].items():
        ok = "ok" if r["contract_ok"] and not r["pipeline_problems"] else "PROBLEMS: " + "; ".join(r["pipeline_problems"])
        print(f"train_skills: {s:>6} {r['segments']:>8} {r['samples']:>8}  {r['loss_first']:.4f} → {r['loss_last']:.4f} ({r['loss_mean_last_10pct']:.4f})"
              f"  {r['train_s']:>14.1f}  {r['params']:>8,}  {r['onnx']} ({r['onnx_bytes'] / 1e6:.2f} MB, contract {ok})")
    for s, why in summary["skipped"].items():
        print(f"train_skills: {s:>6} skipped: {why}")
    print(f"train_skills: wrote {summary_path}")
    bad = {s: pr for s, pr in probs.items() if pr} | {s: ["verify_onnx: contract not ok"] for s, r in summary["skills"].items()
                                                       if not r["contract_ok"]}
    if bad:
        raise SkillsError(f"exported models don't fit {pc['pipeline']}: {bad}")
    summary["summary_path"] = str(summary_path)
    return summary


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    try:
        main()
    except (SkillsError, D.DatasetError) as e:
        print(f"train_skills: error: {e}", file=sys.stderr)
        sys.exit(2)
