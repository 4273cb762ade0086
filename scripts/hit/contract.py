"""The HIT skill contract "hit/2": the ONNX metadata keys services/mid/hit reads, the inputs a skill model may
take (ALLOWED_INPUTS) and the outputs it must give (OUTPUTS), and the G1's default joint sets.

No torch, numpy or onnx here: make_test_models.py, verify_onnx.py (numpy + onnxruntime only) and the tests
use it.
"""

from __future__ import annotations

import json
import shlex
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROBOT_TOML = ROOT / "config/robots/g1_29dof_holosoma.toml"
LOCO_POLICY_TOML = ROOT / "config/policies/holosoma_g1_29dof_loco.toml"

CONTRACT = "hit/2"
OLD_CONTRACTS = ("hit/1",)  # refused: normalisation outside the graph, actions only, qpos + image only


@dataclass(frozen=True)
class TensorSpec:
    """One named graph input or output: its shape (a str dim names a contract size) and its meaning."""

    name: str
    shape: tuple  # ints, or "n_cam", "H", "W", "n_state", "n_action", "chunk"
    meaning: str


# The inputs a skill model may take (all float32, batch 1). A model takes any subset, in the order
# `g1rt.inputs` lists; HIT exports take all of them, in this order. Each is measured or computed on the robot
# (no privileged simulator state): the runtime refuses, by name, any other input (object_poses, base_pos, …).
ALLOWED_INPUTS: tuple[TensorSpec, ...] = (
    TensorSpec("image", (1, "n_cam", 3, "H", "W"),
               "RGB in [0, 1], cameras in g1rt.cameras order (ImageNet normalisation inside the model)"),
    TensorSpec("qpos", (1, "n_state"), "measured joint positions, rad, g1rt.state_joints order"),
    TensorSpec("qvel", (1, "n_state"), "measured joint velocities, rad/s, g1rt.state_joints order"),
    TensorSpec("gyro", (1, 3), "pelvis IMU angular velocity in the IMU frame, rad/s"),
    TensorSpec("gravity", (1, 3), "unit gravity direction in the IMU frame: R(q_imu)ᵀ·(0, 0, −1)"),
    TensorSpec("yaw_since_start", (1, 1),
               "yaw turned since the skill started, rad: integral of ω_imu · (R(q_imu)ᵀ·(0, 0, 1)) dt, trapezoid "
               "rule over the 25 Hz steps the skill was stepped at, 0 at its first step"),
    TensorSpec("last_command", (1, 3),
               "(vx m/s, vy m/s, yaw rate rad/s) the skill layer published at the previous 25 Hz step; 0 at the "
               "skill's first step"),
    TensorSpec("time_since_start", (1, 1), "s since the skill's first step (0 at it)"),
)
ALLOWED_INPUT_NAMES: tuple[str, ...] = tuple(s.name for s in ALLOWED_INPUTS)
# What a skill model outputs (float32, in this order, exactly these): everything the skill layer publishes,
# per chunk step k = k / rate_hz s after the query's state, in SI units (de-normalised inside the graph).
OUTPUTS: tuple[TensorSpec, ...] = (
    TensorSpec("actions", (1, "chunk", "n_action"), "q_ref of the g1rt.action_joints, rad"),
    TensorSpec("root_command", (1, "chunk", 3),
               "root motion goal (vx m/s, vy m/s in the pelvis heading frame, yaw rate rad/s)"),
)
OUTPUT_NAMES: tuple[str, ...] = tuple(s.name for s in OUTPUTS)
HIT_INPUTS: tuple[str, ...] = ALLOWED_INPUT_NAMES  # what scripts/hit's HIT takes: all of them, in table order
INPUT_IMAGE = "image"
INPUT_QPOS = "qpos"
OUTPUT_ACTIONS = "actions"
OUTPUT_ROOT_COMMAND = "root_command"
ROOT_COMMAND_DIM = 3  # vx m/s, vy m/s, yaw rate rad/s

# Every key services/mid/hit reads (all values strings; JSON where structured).
KEYS = (
    "g1rt.contract",
    "g1rt.skill",
    "g1rt.cameras",
    "g1rt.image_hw",
    "g1rt.state_joints",
    "g1rt.action_joints",
    "g1rt.joint_mask",
    "g1rt.inputs",
    "g1rt.outputs",
    "g1rt.chunk",
    "g1rt.rate_hz",
    "g1rt.made_by",
)
# Optional, for information only (the runtime ignores it): the statistics baked into the graph, one JSON
# object {name: {"mean": [...], "std": [...]}} per normalised input and per output.
STATS_KEY = "g1rt.stats"
# hit/1's normalisation keys: under hit/2 the normalisation is inside the graph, so a model carrying them is
# refused (the runtime would otherwise be tempted to normalise twice).
REMOVED_KEYS = ("g1rt.qpos_mean", "g1rt.qpos_std", "g1rt.action_mean", "g1rt.action_std")
REEXPORT_HINT = ("hit/2 models take raw SI inputs by name (g1rt.inputs) and output actions and root_command, with "
                 "the normalisation inside the graph: retrain with scripts/hit/train.py (it exports hit/2; "
                 "scripts/hit/train_skills.py for a task's skills), or re-export a hit/2 checkpoint with "
                 ".venv-hit/bin/python scripts/hit/export.py --checkpoint CKPT --out FILE")
STD_MIN = 1e-2  # std clipped at or above this (hit_act.md)


def input_spec(name: str) -> TensorSpec:
    """The allowed input `name`'s spec; ValueError naming it (and what is allowed) otherwise."""
    for s in ALLOWED_INPUTS:
        if s.name == name:
            return s
    raise ValueError(f"input {name!r} is not an allowed skill input (allowed, by name: {list(ALLOWED_INPUT_NAMES)}; "
                     "simulator state such as object or base poses is privileged and never a skill input)")


def check_inputs(names) -> None:
    """ValueError naming every input that is not in ALLOWED_INPUTS, or is listed twice."""
    names = list(names)
    bad = [n for n in names if n not in ALLOWED_INPUT_NAMES]
    if bad:
        raise ValueError(f"inputs {bad} are not allowed skill inputs (allowed, by name: {list(ALLOWED_INPUT_NAMES)}; "
                         "simulator state such as object or base poses is privileged and never a skill input)")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"inputs {dup} are listed more than once")
    if not names:
        raise ValueError("a skill model takes at least one input")


def shape_of(spec: TensorSpec, *, n_cam: int, hw, n_state: int, n_action: int = 0, chunk: int = 50) -> list[int]:
    """The concrete shape of an input or output spec for a contract's sizes."""
    sizes = {"n_cam": n_cam, "H": int(hw[0]), "W": int(hw[1]), "n_state": n_state, "n_action": n_action,
             "chunk": chunk}
    return [sizes[d] if isinstance(d, str) else int(d) for d in spec.shape]


def input_width(name: str, n_state: int) -> int:
    """Width of a non-image input (the last dim of its [1, width] shape)."""
    if name == INPUT_IMAGE:
        raise ValueError("image is not a flat input")
    return shape_of(input_spec(name), n_cam=1, hw=(1, 1), n_state=n_state)[-1]


DEFAULT_CAMERAS = ["cam_left", "cam_right"]


def robot_joints() -> list[str]:
    """The G1's 29 joints in MJCF (= robot, unitree_sdk2 motor) order."""
    with open(ROBOT_TOML, "rb") as f:
        return list(tomllib.load(f)["joints"])


def default_pose() -> dict[str, float]:
    """The locomotion policy's default joint angles, by joint name."""
    with open(LOCO_POLICY_TOML, "rb") as f:
        q = tomllib.load(f)["joints"]["default_q_rad"]
    names = robot_joints()
    assert len(q) == len(names), f"{LOCO_POLICY_TOML}: {len(q)} default angles for {len(names)} joints"
    return dict(zip(names, map(float, q)))


def arm_joints() -> list[str]:
    """The 14 arm joints (left 7, right 7) in robot order."""
    return [j for j in robot_joints() if j.startswith(("left_shoulder", "left_elbow", "left_wrist",
                                                        "right_shoulder", "right_elbow", "right_wrist"))]


def waist_joints() -> list[str]:
    return [j for j in robot_joints() if j.startswith("waist_")]


def default_state_joints() -> list[str]:
    return robot_joints()


def default_action_joints() -> list[str]:
    """14 arm joints, then the 3 waist joints."""
    return arm_joints() + waist_joints()


def default_mask(action_joints: list[str]) -> list[int]:
    """1 for arm joints (driven from the skill), 0 for the rest (waist stays with the low level)."""
    arms = set(arm_joints())
    return [1 if j in arms else 0 for j in action_joints]


def parse_joint_list(spec: str | None, default: list[str]) -> list[str]:
    """`--state-joints` / `--action-joints`: a comma list, `all`, `arms`, `waist`, `arms+waist`, or a JSON list."""
    if spec is None:
        return list(default)
    spec = spec.strip()
    if spec.startswith("["):
        return list(json.loads(spec))
    out: list[str] = []
    for part in spec.replace("+", ",").split(","):
        part = part.strip()
        if part == "all":
            out += robot_joints()
        elif part == "arms":
            out += arm_joints()
        elif part == "waist":
            out += waist_joints()
        elif part:
            out.append(part)
    known = set(robot_joints())
    unknown = [j for j in out if j not in known]
    if unknown:
        raise ValueError(f"unknown joint names {unknown} (known: {sorted(known)})")
    return out


def parse_mask(spec: str | None, action_joints: list[str]) -> list[int]:
    """`--mask`: `arms` (default), `all`, `none`, a JSON 0/1 list, or a comma list of the joints to drive."""
    if spec is None or spec == "arms":
        return default_mask(action_joints)
    if spec == "all":
        return [1] * len(action_joints)
    if spec == "none":
        return [0] * len(action_joints)
    if spec.strip().startswith("["):
        m = [int(v) for v in json.loads(spec)]
    else:
        driven = set(parse_joint_list(spec, []))
        m = [1 if j in driven else 0 for j in action_joints]
    if len(m) != len(action_joints) or any(v not in (0, 1) for v in m):
        raise ValueError(f"--mask: need {len(action_joints)} values of 0/1, got {m}")
    return m


def command_line() -> str:
    """The exact command line of this process, for `g1rt.made_by`."""
    exe = sys.executable
    try:
        exe = str(Path(exe).relative_to(ROOT))
    except ValueError:
        pass
    return " ".join(shlex.quote(a) for a in [exe, *sys.argv])


@dataclass
class Contract:
    skill: str
    cameras: list[str]
    image_hw: tuple[int, int]
    state_joints: list[str]
    action_joints: list[str]
    joint_mask: list[int]
    inputs: list[str] = field(default_factory=lambda: list(HIT_INPUTS))
    outputs: list[str] = field(default_factory=lambda: list(OUTPUT_NAMES))
    chunk: int = 50
    rate_hz: float = 25.0
    made_by: str = field(default_factory=command_line)
    stats: dict | None = None  # {name: {"mean": [...], "std": [...]}}: written as g1rt.stats, for information

    def check(self) -> None:
        """ValueError naming what is inconsistent (a not-allowed input first)."""
        check_inputs(self.inputs)
        if list(self.outputs) != list(OUTPUT_NAMES):
            raise ValueError(f"outputs {list(self.outputs)}: a hit/2 skill outputs exactly {list(OUTPUT_NAMES)}")
        if len(self.joint_mask) != len(self.action_joints):
            raise ValueError(f"joint_mask has {len(self.joint_mask)} entries for {len(self.action_joints)} action joints")
        if any(int(v) not in (0, 1) for v in self.joint_mask):
            raise ValueError(f"joint_mask must be 0/1, got {self.joint_mask}")
        if len(self.image_hw) != 2 or not self.cameras:
            raise ValueError(f"need image_hw [H, W] and at least one camera (got {self.image_hw}, {self.cameras})")

    def metadata(self) -> dict[str, str]:
        self.check()
        rate = self.rate_hz
        md = {
            "g1rt.contract": CONTRACT,
            "g1rt.skill": self.skill,
            "g1rt.cameras": json.dumps(self.cameras),
            "g1rt.image_hw": json.dumps([int(self.image_hw[0]), int(self.image_hw[1])]),
            "g1rt.state_joints": json.dumps(self.state_joints),
            "g1rt.action_joints": json.dumps(self.action_joints),
            "g1rt.joint_mask": json.dumps([int(v) for v in self.joint_mask]),
            "g1rt.inputs": json.dumps(list(self.inputs)),
            "g1rt.outputs": json.dumps(list(self.outputs)),
            "g1rt.chunk": str(int(self.chunk)),
            "g1rt.rate_hz": str(int(rate)) if float(rate).is_integer() else repr(float(rate)),
            "g1rt.made_by": self.made_by,
        }
        if self.stats is not None:
            md[STATS_KEY] = json.dumps(self.stats, separators=(",", ":"))
        return md

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> "Contract":
        """The contract of a model's metadata; ValueError naming what is wrong (a hit/1 model: how to re-export)."""
        version = md.get("g1rt.contract")
        if version in OLD_CONTRACTS:
            raise ValueError(f"g1rt.contract = {version!r}: the runtime needs {CONTRACT!r}. {REEXPORT_HINT}")
        missing = [k for k in KEYS if k not in md]
        if missing:
            raise ValueError(f"missing contract keys {missing}")
        if version != CONTRACT:
            raise ValueError(f"g1rt.contract = {version!r}, expected {CONTRACT!r}")
        old = [k for k in REMOVED_KEYS if k in md]
        if old:
            raise ValueError(f"hit/1 keys {old} present: under {CONTRACT} the normalisation is inside the graph. "
                             f"{REEXPORT_HINT}")
        j = lambda k: json.loads(md[k])  # noqa: E731
        c = cls(skill=md["g1rt.skill"], cameras=j("g1rt.cameras"), image_hw=tuple(j("g1rt.image_hw")),
                state_joints=j("g1rt.state_joints"), action_joints=j("g1rt.action_joints"),
                joint_mask=j("g1rt.joint_mask"), inputs=j("g1rt.inputs"), outputs=j("g1rt.outputs"),
                chunk=int(md["g1rt.chunk"]), rate_hz=float(md["g1rt.rate_hz"]), made_by=md["g1rt.made_by"],
                stats=json.loads(md[STATS_KEY]) if STATS_KEY in md else None)
        c.check()
        return c


def write_metadata(model_proto, md: dict[str, str]) -> None:
    """Replaces the onnx ModelProto's metadata_props with `md` (other keys kept)."""
    keep = [(p.key, p.value) for p in model_proto.metadata_props if p.key not in md]
    del model_proto.metadata_props[:]
    for k, v in keep + sorted(md.items()):
        e = model_proto.metadata_props.add()
        e.key, e.value = k, v
