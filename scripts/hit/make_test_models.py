#!/usr/bin/env python3
"""Small ONNX files for the Rust tests' contract checks (config/skills/test/), built with onnx's helper API
(no torch): a trivial graph `actions = expand(qpos · W) + mean(image)` with the right output shape.

  .venv-hit/bin/python scripts/hit/make_test_models.py --out config/skills/test

  ok_trivial.onnx          a valid hit/1 contract (2 cameras, 240×320, 29 state joints, 17 action joints)
  one_camera.onnx          valid on its own, but 1 camera (cam_left; image [1, 1, 3, 240, 320])
  wrong_joint_count.onnx   g1rt.state_joints has 12 names while the `qpos` input is [1, 29]
  no_metadata.onnx         the same graph with no g1rt.* metadata at all
  image_hw_mismatch.onnx   g1rt.image_hw = [240, 320] while the `image` input is [1, 2, 3, 480, 640]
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

OPSET = 17


def trivial_graph(state_dim: int, action_dim: int, n_cam: int, hw: tuple[int, int], chunk: int = 50,
                  seed: int = 0) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)
    w = numpy_helper.from_array((0.01 * rng.standard_normal((state_dim, action_dim))).astype(np.float32), "W")
    shape = numpy_helper.from_array(np.array([1, chunk, action_dim], np.int64), "out_shape")
    nodes = [
        helper.make_node("MatMul", ["qpos", "W"], ["qw"]),  # [1, A]
        helper.make_node("Unsqueeze", ["qw", "ax1"], ["qw3"]),  # [1, 1, A]
        helper.make_node("Expand", ["qw3", "out_shape"], ["qe"]),  # [1, chunk, A]
        helper.make_node("ReduceMean", ["image"], ["img_mean"], keepdims=0),  # scalar
        helper.make_node("Add", ["qe", "img_mean"], ["actions"]),
    ]
    ax1 = numpy_helper.from_array(np.array([1], np.int64), "ax1")
    g = helper.make_graph(
        nodes, "g1rt_hit_trivial",
        [helper.make_tensor_value_info("qpos", TensorProto.FLOAT, [1, state_dim]),
         helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, n_cam, 3, hw[0], hw[1]])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, chunk, action_dim])],
        initializer=[w, shape, ax1])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="g1rt scripts/hit")
    m.ir_version = 8  # readable by every ONNX Runtime ≥ 1.10
    onnx.checker.check_model(m)
    return m


def contract_for(state: list[str], act: list[str], cams: list[str], hw: tuple[int, int], made_by: str,
                 skill: str = "test") -> C.Contract:
    pose = C.default_pose()
    return C.Contract(skill=skill, cameras=cams, image_hw=hw, state_joints=state, action_joints=act,
                      joint_mask=C.default_mask(act), qpos_mean=[pose[j] for j in state], qpos_std=[1.0] * len(state),
                      action_mean=[pose[j] for j in act], action_std=[0.1] * len(act), made_by=made_by)


def build_all(out: Path, made_by: str) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    state, act, cams, hw = C.default_state_joints(), C.default_action_joints(), list(C.DEFAULT_CAMERAS), (240, 320)
    files: dict[str, Path] = {}

    def save(name: str, m: onnx.ModelProto, md: dict[str, str] | None):
        if md is not None:
            C.write_metadata(m, md)
        p = out / name
        onnx.save_model(m, str(p))
        files[name] = p

    save("ok_trivial.onnx", trivial_graph(len(state), len(act), 2, hw), contract_for(state, act, cams, hw, made_by).metadata())
    save("one_camera.onnx", trivial_graph(len(state), len(act), 1, hw),
         contract_for(state, act, ["cam_left"], hw, made_by).metadata())
    # 12 state joint names in the contract (stats of 12 too), but the graph's qpos is [1, 29].
    md = contract_for(state[:12], act, cams, hw, made_by).metadata()
    save("wrong_joint_count.onnx", trivial_graph(len(state), len(act), 2, hw), md)
    save("no_metadata.onnx", trivial_graph(len(state), len(act), 2, hw), None)
    save("image_hw_mismatch.onnx", trivial_graph(len(state), len(act), 2, (480, 640)),
         contract_for(state, act, cams, hw, made_by).metadata())
    return files


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(C.ROOT / "config/skills/test"))
    a = p.parse_args()
    for name, path in build_all(Path(a.out), C.command_line()).items():
        print(f"make_test_models: wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
