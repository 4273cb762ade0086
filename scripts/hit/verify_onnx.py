#!/usr/bin/env python3
"""Check a HIT skill ONNX against the hit/2 contract with ONNX Runtime; optionally time it.

Needs only numpy and onnxruntime (and contract.py beside it: the allowed-input table), so it runs in the repo's
main venv (the ONNX Runtime the Rust side loads):

  .venv/bin/python scripts/hit/verify_onnx.py config/skills/hit_tiny.onnx
  .venv/bin/python scripts/hit/verify_onnx.py build/hit/hit_paper_640x480.onnx --bench 30 --threads 1,2

Checks: every g1rt.* key, no hit/1 key; g1rt.inputs lists only allowed inputs (contract.ALLOWED_INPUTS), exactly
the graph's inputs in graph order, each with its contract shape; g1rt.outputs = ["actions", "root_command"],
the graph's outputs with their shapes; joint_mask. Each problem is printed on its own line.
--ref FILE.npz (every input by name, and the torch outputs `actions`, `root_command`; export.py writes one)
compares outputs: max |diff| < 1e-4 over both. --json prints one JSON line last. Exit status 1 on any
contract or comparison failure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402  (stdlib only: no torch, no onnx)

JSON_KEYS = ("g1rt.cameras", "g1rt.image_hw", "g1rt.state_joints", "g1rt.action_joints", "g1rt.joint_mask",
             "g1rt.inputs", "g1rt.outputs")


def session(path: str, threads: int = 1) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def _header_problems(md: dict[str, str]) -> list[str]:
    """Contract version and keys: a hit/1 model, missing keys, leftover hit/1 keys, unparsable JSON."""
    version = md.get("g1rt.contract")
    if version in C.OLD_CONTRACTS:
        return [f"g1rt.contract = {version!r}: the runtime needs {C.CONTRACT!r}. {C.REEXPORT_HINT}"]
    probs = [f"missing metadata key {k}" for k in C.KEYS if k not in md]
    if probs:
        return probs
    if version != C.CONTRACT:
        probs.append(f"g1rt.contract = {version!r}, expected {C.CONTRACT!r}")
    probs += [f"{k} is a hit/1 key: under {C.CONTRACT} the normalisation is inside the graph" for k in C.REMOVED_KEYS
              if k in md]
    for k in JSON_KEYS + ((C.STATS_KEY,) if C.STATS_KEY in md else ()):
        try:
            json.loads(md[k])
        except ValueError as e:
            probs.append(f"{k} is not valid JSON ({e})")
    return probs


def _input_problems(listed: list, ins: dict[str, list], sizes: dict) -> list[str]:
    """g1rt.inputs against the allowed table and the graph's inputs (names, order, shapes)."""
    probs = []
    allowed = set(C.ALLOWED_INPUT_NAMES)
    for n in listed:
        if n not in allowed:
            probs.append(f"g1rt.inputs lists {n!r}, which is not an allowed skill input (privileged or unknown; "
                         f"allowed: {list(C.ALLOWED_INPUT_NAMES)})")
        elif n not in ins:
            probs.append(f"g1rt.inputs lists {n!r} but the graph has no such input (inputs: {list(ins)})")
    for n in ins:
        if n not in listed:
            probs.append(f"graph input {n!r} is not listed in g1rt.inputs (listed: {listed})")
    if set(listed) == set(ins) and list(listed) != list(ins):
        probs.append(f"g1rt.inputs order {listed} differs from the graph's {list(ins)}")
    for n in listed:
        if n in allowed and n in ins:
            want = C.shape_of(C.input_spec(n), **sizes)
            if list(ins[n]) != want:
                probs.append(f"input {n!r} has shape {ins[n]}, the contract says {want}")
    return probs


def contract_problems(sess: ort.InferenceSession) -> tuple[list[str], dict]:
    """What disagrees between the metadata contract and the graph's inputs/outputs (empty: fine)."""
    md = sess.get_modelmeta().custom_metadata_map
    probs = _header_problems(md)
    if probs:
        return probs, md
    j = {k: json.loads(md[k]) for k in JSON_KEYS}
    a = len(j["g1rt.action_joints"])
    hw = j["g1rt.image_hw"]
    sizes = dict(n_cam=len(j["g1rt.cameras"]), hw=hw, n_state=len(j["g1rt.state_joints"]), n_action=a,
                 chunk=int(md["g1rt.chunk"]))
    ins = {i.name: i.shape for i in sess.get_inputs()}
    outs = {o.name: o.shape for o in sess.get_outputs()}
    probs += _input_problems(list(j["g1rt.inputs"]), ins, sizes)
    if list(j["g1rt.outputs"]) != list(C.OUTPUT_NAMES):
        probs.append(f"g1rt.outputs = {j['g1rt.outputs']}, a {C.CONTRACT} skill outputs exactly {list(C.OUTPUT_NAMES)}")
    for spec in C.OUTPUTS:
        want = C.shape_of(spec, **sizes)
        if spec.name not in outs:
            probs.append(f"no output {spec.name!r} (outputs: {sorted(outs)})")
        elif list(outs[spec.name]) != want:
            probs.append(f"output {spec.name!r} has shape {outs[spec.name]}, the contract says {want}")
    if len(j["g1rt.joint_mask"]) != a:
        probs.append(f"g1rt.joint_mask has {len(j['g1rt.joint_mask'])} entries, expected {a}")
    if any(v not in (0, 1) for v in j["g1rt.joint_mask"]):
        probs.append("g1rt.joint_mask must be 0/1")
    if len(hw) != 2:
        probs.append(f"g1rt.image_hw = {hw}, expected [H, W]")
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


def compare(sess: ort.InferenceSession, ref_path: str) -> dict[str, float]:
    """Max |ONNX Runtime − torch| per output, on the inputs the npz holds (by name)."""
    r = np.load(ref_path)
    feeds = {i.name: r[i.name].astype(np.float32) for i in sess.get_inputs()}
    names = [o.name for o in sess.get_outputs() if o.name in r.files]
    got = sess.run(names, feeds)
    return {n: float(np.max(np.abs(g - r[n]))) for n, g in zip(names, got)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("--ref", help="npz with every input by name and the torch outputs actions, root_command")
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
        log(f"verify: {a.model}: contract {C.CONTRACT} ok (skill {md['g1rt.skill']}, cameras {md['g1rt.cameras']}, "
            f"image_hw {md['g1rt.image_hw']}, inputs {md['g1rt.inputs']}, state {len(json.loads(md['g1rt.state_joints']))}, "
            f"actions {md['g1rt.chunk']}×{len(json.loads(md['g1rt.action_joints']))}, "
            f"root_command {md['g1rt.chunk']}×{C.ROOT_COMMAND_DIM})")
    if a.ref:
        per = compare(sess, a.ref)
        diff = max(per.values()) if per else float("nan")
        res["max_abs_diff"], res["max_abs_diff_per_output"] = diff, per
        log(f"verify: torch vs onnxruntime {ort.__version__}: max |diff| = {diff:.3g} "
            f"({', '.join(f'{k} {v:.3g}' for k, v in per.items())}; tolerance {a.tol:g})")
        if set(per) != set(C.OUTPUT_NAMES):
            probs.append(f"--ref compared {sorted(per)}, expected every output {list(C.OUTPUT_NAMES)}")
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
