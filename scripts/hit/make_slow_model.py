#!/usr/bin/env python3
"""A hit/2 contract-valid skill whose inference is slower than one 40 ms tick on this CPU, and small on
disk: the trivial graph of make_test_models.py (all 8 allowed inputs; arms near the default pose; root_command
the constants (0.1, −0.05, 0.2)) plus a chain of 512×512 MatMuls on a seeded RandomNormal matrix computed
inside the graph (no weights stored), added to `actions` with weight 1e-9. The Rust e2e test uses it to show
that slow inference never starves the tracker (q_ref gap figures).

  .venv-hit/bin/python scripts/hit/make_slow_model.py --matmuls 24 --out config/skills/test/slow.onnx
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402
from make_test_models import contract_for, trivial_graph  # noqa: E402


def slow_graph(matmuls: int, n: int = 512) -> onnx.ModelProto:
    state, act, cams, hw = C.default_state_joints(), C.default_action_joints(), list(C.DEFAULT_CAMERAS), (240, 320)
    m = trivial_graph(state, act, 2, hw)
    g = m.graph
    # Rename the trivial output, then add the busy chain and a zero-weighted link to it.
    for node in g.node:
        node.output[:] = ["actions_fast" if o == "actions" else o for o in node.output]
    g.node.append(helper.make_node("RandomNormal", [], ["x0"], shape=[n, n], seed=1.0, scale=1.0 / np.sqrt(n),
                                   dtype=TensorProto.FLOAT))
    prev = "x0"
    for i in range(matmuls):
        g.node.append(helper.make_node("MatMul", [prev, "x0"], [f"y{i}"]))
        g.node.append(helper.make_node("Tanh", [f"y{i}"], [f"t{i}"]))
        prev = f"t{i}"
    g.node.append(helper.make_node("ReduceMean", [prev], ["busy"], keepdims=0))
    g.initializer.append(numpy_helper.from_array(np.array(1e-9, np.float32), "tiny"))
    g.node.append(helper.make_node("Mul", ["busy", "tiny"], ["busy_small"]))
    g.node.append(helper.make_node("Add", ["actions_fast", "busy_small"], ["actions"]))
    onnx.checker.check_model(m)
    return m


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--matmuls", type=int, default=12)
    p.add_argument("--out", default=str(C.ROOT / "config/skills/test/slow.onnx"))
    a = p.parse_args()
    state, act, cams, hw = C.default_state_joints(), C.default_action_joints(), list(C.DEFAULT_CAMERAS), (240, 320)
    m = slow_graph(a.matmuls)
    C.write_metadata(m, contract_for(state, act, cams, hw, C.command_line(), skill="slow").metadata())
    onnx.save_model(m, a.out)
    print(f"make_slow_model: wrote {a.out} ({Path(a.out).stat().st_size} bytes)")


if __name__ == "__main__":
    main()
