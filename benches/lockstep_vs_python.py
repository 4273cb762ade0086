#!/usr/bin/env python3
"""Lockstep speed against the single-process Python loop it replaces, measured in one run.

Alternates, N times each (default 5):
  A. `scripts/start walk-rlgym --lockstep` (20 s of sim, four... three processes over iceoryx2)
  B. `scripts/reference/deploy_mujoco_rlgym.py` (unitree_rl_gym's deploy loop with the ONNX policy,
     same MJCF, same policy file, one Python process)
and prints medians and ratios as one JSON line:
  loop:  our wall_time_s (first to last physics step)  vs  Python's wall_loop_s (loop only;
         imports and model compile excluded)
  whole: the whole `scripts/start` command             vs  the whole Python script
Ratios < 1 mean the runtime is faster. Run after scripts/setup, from anywhere:
  .venv/bin/python benches/lockstep_vs_python.py [--runs N] [--record]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def last_json(stdout):
    for line in reversed(stdout.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError("no JSON line in output")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--record", action="store_true", help="also record an MCAP in the runtime runs")
    a = ap.parse_args()
    ours_loop, ours_whole, py_loop, py_whole = [], [], [], []
    for i in range(a.runs):
        cmd = [os.path.join(ROOT, "scripts/start"), "walk-rlgym", "--lockstep", "--duration", "20"]
        if a.record:
            cmd += ["--record", os.path.join(ROOT, "target", "bench-walk-rlgym.mcap")]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
        ours_whole.append(time.perf_counter() - t0)
        s = last_json(r.stdout)
        ours_loop.append(s["wall_time_s"])
        t0 = time.perf_counter()
        r = subprocess.run([os.path.join(ROOT, ".venv/bin/python"), os.path.join(ROOT, "scripts/reference/deploy_mujoco_rlgym.py")],
                           cwd=ROOT, capture_output=True, text=True, check=True)
        py_whole.append(time.perf_counter() - t0)
        py_loop.append(last_json(r.stdout)["wall_loop_s"])
        print(f"run {i + 1}: ours loop {ours_loop[-1]:.3f} s whole {ours_whole[-1]:.3f} s | python loop {py_loop[-1]:.3f} s whole {py_whole[-1]:.3f} s",
              file=sys.stderr)
    med = statistics.median
    out = {
        "runs": a.runs,
        "record": a.record,
        "ours_wall_time_s_median": round(med(ours_loop), 4),
        "python_wall_loop_s_median": round(med(py_loop), 4),
        "loop_ratio": round(med(ours_loop) / med(py_loop), 3),
        "ours_whole_command_s_median": round(med(ours_whole), 4),
        "python_whole_script_s_median": round(med(py_whole), 4),
        "whole_ratio": round(med(ours_whole) / med(py_whole), 3),
        "ours_wall_time_s": [round(x, 4) for x in ours_loop],
        "python_wall_loop_s": [round(x, 4) for x in py_loop],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
