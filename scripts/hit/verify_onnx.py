#!/usr/bin/env python3
"""Check a HIT skill ONNX against the contract with ONNX Runtime; optionally time it.

Needs only numpy and onnxruntime, so it runs in the repo's main venv (the ONNX Runtime the Rust side loads):

  .venv/bin/python scripts/hit/verify_onnx.py config/skills/hit_tiny.onnx
  .venv/bin/python scripts/hit/verify_onnx.py build/hit/hit_paper_640x480.onnx --bench 30 --threads 1,2

--ref FILE.npz (qpos, image, actions from torch; export.py writes one) compares outputs: max |diff| < 1e-4.
--json prints one JSON line last. Exit status 1 on any contract or comparison failure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import onnxruntime as ort

KEYS = ("g1rt.contract", "g1rt.skill", "g1rt.cameras", "g1rt.image_hw", "g1rt.state_joints", "g1rt.action_joints",
        "g1rt.joint_mask", "g1rt.qpos_mean", "g1rt.qpos_std", "g1rt.action_mean", "g1rt.action_std", "g1rt.chunk",
        "g1rt.rate_hz", "g1rt.made_by")


def session(path: str, threads: int = 1) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def contract_problems(sess: ort.InferenceSession) -> tuple[list[str], dict]:
    """What disagrees between the metadata contract and the graph's inputs/outputs (empty: fine)."""
    md = sess.get_modelmeta().custom_metadata_map
    probs = [f"missing metadata key {k}" for k in KEYS if k not in md]
    if probs:
        return probs, md
    if md["g1rt.contract"] != "hit/1":
        probs.append(f"g1rt.contract = {md['g1rt.contract']!r}, expected 'hit/1'")
    j = {k: json.loads(md[k]) for k in KEYS if k not in ("g1rt.contract", "g1rt.skill", "g1rt.made_by", "g1rt.chunk", "g1rt.rate_hz")}
    s, a, cams, hw = len(j["g1rt.state_joints"]), len(j["g1rt.action_joints"]), len(j["g1rt.cameras"]), j["g1rt.image_hw"]
    chunk = int(md["g1rt.chunk"])
    ins = {i.name: i.shape for i in sess.get_inputs()}
    outs = {o.name: o.shape for o in sess.get_outputs()}
    want_in = {"qpos": [1, s], "image": [1, cams, 3, hw[0], hw[1]]}
    want_out = {"actions": [1, chunk, a]}
    for name, shape in want_in.items():
        if name not in ins:
            probs.append(f"no input '{name}' (inputs: {sorted(ins)})")
        elif list(ins[name]) != shape:
            probs.append(f"input '{name}' has shape {ins[name]}, the contract says {shape}")
    for name, shape in want_out.items():
        if name not in outs:
            probs.append(f"no output '{name}' (outputs: {sorted(outs)})")
        elif list(outs[name]) != shape:
            probs.append(f"output '{name}' has shape {outs[name]}, the contract says {shape}")
    for k, n in (("g1rt.qpos_mean", s), ("g1rt.qpos_std", s), ("g1rt.action_mean", a), ("g1rt.action_std", a),
                 ("g1rt.joint_mask", a)):
        if len(j[k]) != n:
            probs.append(f"{k} has {len(j[k])} entries, expected {n}")
    if any(v not in (0, 1) for v in j["g1rt.joint_mask"]):
        probs.append("g1rt.joint_mask must be 0/1")
    return probs, md


def latency(path: str, threads: int, runs: int, warmup: int = 3, seed: int = 0) -> dict:
    sess = session(path, threads)
    rng = np.random.default_rng(seed)
    feeds = {i.name: rng.random([d if isinstance(d, int) else 1 for d in i.shape], dtype=np.float32)
             for i in sess.get_inputs()}
    for _ in range(warmup):
        sess.run(None, feeds)
    ms, cpu = [], []
    for _ in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        sess.run(None, feeds)
        ms.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    ms, cpu = np.array(ms), np.array(cpu)
    # cpu_ms: this process's CPU time per run (all its threads): with 1 thread, close to the wall time the
    # run would take on an otherwise idle core; wall p50/p99 include waiting for a core on a busy machine.
    return {"threads": threads, "runs": runs, "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "mean_ms": float(ms.mean()), "max_ms": float(ms.max()),
            "cpu_ms_p50": float(np.percentile(cpu, 50)), "loadavg_1min": _loadavg()}


def _loadavg() -> float | None:
    try:
        return float(open("/proc/loadavg").read().split()[0])
    except OSError:
        return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("--ref", help="npz with qpos, image, actions (torch outputs)")
    p.add_argument("--tol", type=float, default=1e-4)
    p.add_argument("--bench", type=int, default=0, help="timed runs per thread count")
    p.add_argument("--threads", default="1", help="comma list of intra-op thread counts for --bench")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    sess = session(a.model, 1)
    probs, md = contract_problems(sess)
    res: dict = {"model": a.model, "onnxruntime": ort.__version__, "contract_ok": not probs, "problems": probs}
    log = (lambda *x: print(*x, file=sys.stderr)) if a.json else print
    for pr in probs:
        log(f"verify: {a.model}: {pr}")
    if not probs:
        log(f"verify: {a.model}: contract hit/1 ok (skill {md['g1rt.skill']}, cameras {md['g1rt.cameras']}, "
            f"image_hw {md['g1rt.image_hw']}, state {len(json.loads(md['g1rt.state_joints']))}, "
            f"actions {md['g1rt.chunk']}×{len(json.loads(md['g1rt.action_joints']))})")
    if a.ref:
        r = np.load(a.ref)
        out = sess.run(["actions"], {"qpos": r["qpos"].astype(np.float32), "image": r["image"].astype(np.float32)})[0]
        diff = float(np.max(np.abs(out - r["actions"])))
        res["max_abs_diff"] = diff
        log(f"verify: torch vs onnxruntime {ort.__version__}: max |diff| = {diff:.3g} (tolerance {a.tol:g})")
        if not diff < a.tol:
            probs.append(f"max |diff| {diff} ≥ {a.tol}")
    if a.bench:
        res["latency"] = []
        for t in [int(x) for x in a.threads.split(",")]:
            lat = latency(a.model, t, a.bench)
            res["latency"].append(lat)
            log(f"verify: latency, {t} intra-op thread(s), {a.bench} runs: p50 {lat['p50_ms']:.2f} ms, "
                f"p99 {lat['p99_ms']:.2f} ms, mean {lat['mean_ms']:.2f} ms; CPU time p50 {lat['cpu_ms_p50']:.2f} ms; "
                f"load average {lat['loadavg_1min']}")
    if a.json:
        print(json.dumps(res))
    return 1 if probs else 0


if __name__ == "__main__":
    sys.exit(main())
