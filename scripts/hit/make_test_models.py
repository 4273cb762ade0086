#!/usr/bin/env python3
"""Small ONNX files for the Rust tests' contract checks (config/skills/test/), built with onnx's helper API
(no torch). Every hit/2 model here takes raw SI inputs by name (contract.ALLOWED_INPUTS) and outputs raw
`actions` (rad) and `root_command` (vx m/s, vy m/s, yaw rate rad/s):

  trivial graph   actions = pose + 0.1 · (expand((qpos − pose) · W) + mean(image)) + 0 · Σ(every input)
                  (pose = the locomotion policy's default pose: the arms stay near it)
                  root_command = expand((0.1, −0.05, 0.2)) + 0 · Σ(every input)

  .venv-hit/bin/python scripts/hit/make_test_models.py --out config/skills/test

  ok_trivial.onnx          a valid hit/2 contract (2 cameras, 240×320, 29 state joints, 17 action joints = 14 arm
                           + 3 waist, skill `test`), takes all 8 allowed inputs
  one_camera.onnx          valid on its own, but 1 camera (cam_left; image [1, 1, 3, 240, 320])
  wrong_joint_count.onnx   g1rt.state_joints has 12 names while the `qpos` (and `qvel`) input is [1, 29]
  no_metadata.onnx         the same graph with no g1rt.* metadata at all
  image_hw_mismatch.onnx   g1rt.image_hw = [240, 320] while the `image` input is [1, 2, 3, 480, 640]
  privileged_input.onnx    valid, but also takes `object_poses` [1, 7], listed in g1rt.inputs (not allowed)
  unlisted_input.onnx      the graph has an input `qvel` that g1rt.inputs does not list
  no_root_command.onnx     outputs only `actions` (g1rt.outputs = ["actions"])
  old_contract.onnx        a hit/1 model: g1rt.contract "hit/1", its normalisation keys, inputs qpos + image,
                           output normalised actions
  inputs_echo.onnx         valid, all 8 inputs: actions[0, k, j] = qpos[0, s(j)] (s(j): action joint j's state
                           index, so the robot holds its pose); root_command[0, k, :] = (time_since_start,
                           yaw_since_start, last_command[0, 2]) for every k; + 0 · Σ(image, qvel, gyro, gravity)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contract as C  # noqa: E402

OPSET = 17
ROOT_COMMAND_CONST = (0.1, -0.05, 0.2)  # vx m/s, vy m/s, yaw rate rad/s
HW = (240, 320)


class _Graph:
    """Nodes and initializers with generated names."""

    def __init__(self):
        self.nodes: list = []
        self.inits: list = []
        self._n = 0

    def const(self, arr, name: str | None = None) -> str:
        name = name or f"c{len(self.inits)}"
        self.inits.append(numpy_helper.from_array(np.asarray(arr), name))
        return name

    def op(self, op_type: str, inputs: list[str], out: str | None = None, **attrs) -> str:
        self._n += 1
        out = out or f"{op_type.lower()}_{self._n}"
        self.nodes.append(helper.make_node(op_type, inputs, [out], **attrs))
        return out

    def expand_chunk(self, row: str, chunk: int, width: int) -> str:
        """[1, width] → [1, chunk, width]."""
        r3 = self.op("Unsqueeze", [row, self.const(np.array([1], np.int64))])
        return self.op("Expand", [r3, self.const(np.array([1, chunk, width], np.int64))])

    def zero_of(self, names: list[str]) -> str:
        """0 · Σ(sum of each input): a scalar 0 that keeps every named input in the graph."""
        total = None
        for n in names:
            s = self.op("ReduceSum", [n], keepdims=0)
            total = s if total is None else self.op("Add", [total, s])
        return self.op("Mul", [total, self.const(np.array(0.0, np.float32))])


def _shape(name: str, state_dim: int, n_cam: int, hw, extra: dict[str, list[int]]) -> list[int]:
    if name in extra:
        return extra[name]
    return C.shape_of(C.input_spec(name), n_cam=n_cam, hw=hw, n_state=state_dim)


def _model(g: _Graph, inputs: list[str], outputs: dict[str, list[int]], state_dim: int, n_cam: int, hw,
           extra: dict[str, list[int]] | None = None, name: str = "g1rt_hit_trivial") -> onnx.ModelProto:
    extra = extra or {}
    graph = helper.make_graph(
        g.nodes, name,
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, _shape(n, state_dim, n_cam, hw, extra)) for n in inputs],
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, s) for n, s in outputs.items()],
        initializer=g.inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="g1rt scripts/hit")
    m.ir_version = 8  # readable by every ONNX Runtime ≥ 1.10
    onnx.checker.check_model(m)
    return m


def trivial_graph(state: list[str], act: list[str], n_cam: int, hw: tuple[int, int], chunk: int = 50,
                  inputs: tuple[str, ...] = C.HIT_INPUTS, extra_inputs: dict[str, list[int]] | None = None,
                  outputs: tuple[str, ...] = C.OUTPUT_NAMES, seed: int = 0) -> onnx.ModelProto:
    """The trivial hit/2 graph (module docstring) over `inputs` (+ `extra_inputs` name → shape, in the zero term)."""
    rng = np.random.default_rng(seed)
    pose = C.default_pose()
    g = _Graph()
    all_inputs = list(inputs) + list(extra_inputs or {})
    zero = g.zero_of(all_inputs)
    w = g.const((0.01 * rng.standard_normal((len(state), len(act)))).astype(np.float32), "W")
    qc = g.op("Sub", ["qpos", g.const(np.array([pose[j] for j in state], np.float32), "qpos_pose")])
    qe = g.expand_chunk(g.op("MatMul", [qc, w]), chunk, len(act))
    a_norm = g.op("Add", [qe, g.op("ReduceMean", ["image"], keepdims=0)])
    a_raw = g.op("Add", [g.op("Mul", [a_norm, g.const(np.float32(0.1))]),
                         g.const(np.array([pose[j] for j in act], np.float32), "action_pose")])
    g.op("Add", [a_raw, zero], "actions")
    outs = {"actions": [1, chunk, len(act)]}
    if "root_command" in outputs:
        rc = g.expand_chunk(g.const(np.array([ROOT_COMMAND_CONST], np.float32)), chunk, 3)
        g.op("Add", [rc, zero], "root_command")
        outs["root_command"] = [1, chunk, 3]
    return _model(g, all_inputs, outs, len(state), n_cam, hw, extra_inputs)


def echo_graph(state: list[str], act: list[str], n_cam: int, hw: tuple[int, int], chunk: int = 50) -> onnx.ModelProto:
    """inputs_echo.onnx's graph (module docstring): every input reaches an output the runtime can check."""
    g = _Graph()
    zero = g.zero_of(["image", "qvel", "gyro", "gravity"])
    held = g.op("Gather", ["qpos", g.const(np.array([state.index(j) for j in act], np.int64))], axis=1)  # [1, A]
    g.op("Add", [g.expand_chunk(held, chunk, len(act)), zero], "actions")
    yaw_rate = g.op("Slice", ["last_command", g.const(np.array([2], np.int64)), g.const(np.array([3], np.int64)),
                              g.const(np.array([1], np.int64))])  # [1, 1]
    row = g.op("Concat", ["time_since_start", "yaw_since_start", yaw_rate], axis=1)  # [1, 3]
    g.op("Identity", [g.expand_chunk(row, chunk, 3)], "root_command")
    return _model(g, list(C.HIT_INPUTS), {"actions": [1, chunk, len(act)], "root_command": [1, chunk, 3]},
                  len(state), n_cam, hw, name="g1rt_hit_inputs_echo")


def hit1_graph(state_dim: int, action_dim: int, n_cam: int, hw, chunk: int = 50, seed: int = 0) -> onnx.ModelProto:
    """A hit/1 model's graph: inputs qpos (normalised) and image, output normalised actions."""
    rng = np.random.default_rng(seed)
    g = _Graph()
    w = g.const((0.01 * rng.standard_normal((state_dim, action_dim))).astype(np.float32), "W")
    qe = g.expand_chunk(g.op("MatMul", ["qpos", w]), chunk, action_dim)
    g.op("Add", [qe, g.op("ReduceMean", ["image"], keepdims=0)], "actions")
    return _model(g, ["qpos", "image"], {"actions": [1, chunk, action_dim]}, state_dim, n_cam, hw)


def contract_for(state: list[str], act: list[str], cams: list[str], hw: tuple[int, int], made_by: str,
                 skill: str = "test", inputs: tuple[str, ...] = C.HIT_INPUTS) -> C.Contract:
    return C.Contract(skill=skill, cameras=cams, image_hw=hw, state_joints=state, action_joints=act,
                      joint_mask=C.default_mask(act), inputs=list(inputs), made_by=made_by)


def hit1_metadata(state: list[str], act: list[str], cams: list[str], hw, made_by: str) -> dict[str, str]:
    """What a hit/1 export wrote: its contract keys with the normalisation statistics, no inputs/outputs."""
    pose = C.default_pose()
    return {
        "g1rt.contract": "hit/1", "g1rt.skill": "test", "g1rt.cameras": json.dumps(cams),
        "g1rt.image_hw": json.dumps(list(hw)), "g1rt.state_joints": json.dumps(state),
        "g1rt.action_joints": json.dumps(act), "g1rt.joint_mask": json.dumps(C.default_mask(act)),
        "g1rt.qpos_mean": json.dumps([pose[j] for j in state]), "g1rt.qpos_std": json.dumps([1.0] * len(state)),
        "g1rt.action_mean": json.dumps([pose[j] for j in act]), "g1rt.action_std": json.dumps([0.1] * len(act)),
        "g1rt.chunk": "50", "g1rt.rate_hz": "25", "g1rt.made_by": made_by,
    }


def build_all(out: Path, made_by: str) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    state, act, cams, hw = C.default_state_joints(), C.default_action_joints(), list(C.DEFAULT_CAMERAS), HW
    files: dict[str, Path] = {}

    def save(name: str, m: onnx.ModelProto, md: dict[str, str] | None):
        if md is not None:
            C.write_metadata(m, md)
        p = out / name
        onnx.save_model(m, str(p))
        files[name] = p

    ok_md = contract_for(state, act, cams, hw, made_by).metadata()
    save("ok_trivial.onnx", trivial_graph(state, act, 2, hw), ok_md)
    save("one_camera.onnx", trivial_graph(state, act, 1, hw), contract_for(state, act, ["cam_left"], hw, made_by).metadata())
    # 12 state joint names in the contract, but the graph's qpos and qvel are [1, 29].
    save("wrong_joint_count.onnx", trivial_graph(state, act, 2, hw), contract_for(state[:12], act, cams, hw, made_by).metadata())
    save("no_metadata.onnx", trivial_graph(state, act, 2, hw), None)
    save("image_hw_mismatch.onnx", trivial_graph(state, act, 2, (480, 640)), ok_md)
    # Contract.metadata() refuses these, as the runtime must: the wrong metadata is written by hand.
    save("privileged_input.onnx", trivial_graph(state, act, 2, hw, extra_inputs={"object_poses": [1, 7]}),
         {**ok_md, "g1rt.inputs": json.dumps([*C.HIT_INPUTS, "object_poses"])})
    save("unlisted_input.onnx", trivial_graph(state, act, 2, hw),
         {**ok_md, "g1rt.inputs": json.dumps([n for n in C.HIT_INPUTS if n != "qvel"])})
    save("no_root_command.onnx", trivial_graph(state, act, 2, hw, outputs=("actions",)),
         {**ok_md, "g1rt.outputs": json.dumps(["actions"])})
    save("old_contract.onnx", hit1_graph(len(state), len(act), 2, hw), hit1_metadata(state, act, cams, hw, made_by))
    save("inputs_echo.onnx", echo_graph(state, act, 2, hw), contract_for(state, act, cams, hw, made_by, skill="inputs_echo").metadata())
    return files


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(C.ROOT / "config/skills/test"))
    a = p.parse_args()
    for name, path in build_all(Path(a.out), C.command_line()).items():
        print(f"make_test_models: wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
