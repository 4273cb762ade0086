"""The HIT skill contract: the ONNX metadata keys services/mid/hit reads, and the G1's default joint sets.

No torch here: scripts/hit/make_test_models.py and the tests use this with only `onnx` installed.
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

CONTRACT = "hit/1"
# Every key services/mid/hit reads (all values strings; JSON where structured).
KEYS = (
    "g1rt.contract",
    "g1rt.skill",
    "g1rt.cameras",
    "g1rt.image_hw",
    "g1rt.state_joints",
    "g1rt.action_joints",
    "g1rt.joint_mask",
    "g1rt.qpos_mean",
    "g1rt.qpos_std",
    "g1rt.action_mean",
    "g1rt.action_std",
    "g1rt.chunk",
    "g1rt.rate_hz",
    "g1rt.made_by",
)
INPUT_QPOS = "qpos"
INPUT_IMAGE = "image"
OUTPUT_ACTIONS = "actions"
DEFAULT_CAMERAS = ["cam_left", "cam_right"]
STD_MIN = 1e-2  # std clipped at or above this (hit_act.md)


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
    qpos_mean: list[float]
    qpos_std: list[float]
    action_mean: list[float]
    action_std: list[float]
    chunk: int = 50
    rate_hz: float = 25.0
    made_by: str = field(default_factory=command_line)

    def check(self) -> None:
        s, a = len(self.state_joints), len(self.action_joints)
        assert len(self.qpos_mean) == s and len(self.qpos_std) == s, "qpos stats must have state_dim entries"
        assert len(self.action_mean) == a and len(self.action_std) == a, "action stats must have action_dim entries"
        assert len(self.joint_mask) == a, "joint_mask must have action_dim entries"
        assert len(self.image_hw) == 2 and len(self.cameras) >= 1

    def metadata(self) -> dict[str, str]:
        self.check()
        rate = self.rate_hz
        return {
            "g1rt.contract": CONTRACT,
            "g1rt.skill": self.skill,
            "g1rt.cameras": json.dumps(self.cameras),
            "g1rt.image_hw": json.dumps([int(self.image_hw[0]), int(self.image_hw[1])]),
            "g1rt.state_joints": json.dumps(self.state_joints),
            "g1rt.action_joints": json.dumps(self.action_joints),
            "g1rt.joint_mask": json.dumps([int(v) for v in self.joint_mask]),
            "g1rt.qpos_mean": json.dumps([float(v) for v in self.qpos_mean]),
            "g1rt.qpos_std": json.dumps([float(v) for v in self.qpos_std]),
            "g1rt.action_mean": json.dumps([float(v) for v in self.action_mean]),
            "g1rt.action_std": json.dumps([float(v) for v in self.action_std]),
            "g1rt.chunk": str(int(self.chunk)),
            "g1rt.rate_hz": str(int(rate)) if float(rate).is_integer() else repr(float(rate)),
            "g1rt.made_by": self.made_by,
        }

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> "Contract":
        missing = [k for k in KEYS if k not in md]
        if missing:
            raise ValueError(f"missing contract keys {missing}")
        if md["g1rt.contract"] != CONTRACT:
            raise ValueError(f"g1rt.contract = {md['g1rt.contract']!r}, expected {CONTRACT!r}")
        j = lambda k: json.loads(md[k])  # noqa: E731
        c = cls(skill=md["g1rt.skill"], cameras=j("g1rt.cameras"), image_hw=tuple(j("g1rt.image_hw")),
                state_joints=j("g1rt.state_joints"), action_joints=j("g1rt.action_joints"),
                joint_mask=j("g1rt.joint_mask"), qpos_mean=j("g1rt.qpos_mean"), qpos_std=j("g1rt.qpos_std"),
                action_mean=j("g1rt.action_mean"), action_std=j("g1rt.action_std"),
                chunk=int(md["g1rt.chunk"]), rate_hz=float(md["g1rt.rate_hz"]), made_by=md["g1rt.made_by"])
        c.check()
        return c


def write_metadata(model_proto, md: dict[str, str]) -> None:
    """Replaces the onnx ModelProto's metadata_props with `md` (other keys kept)."""
    keep = [(p.key, p.value) for p in model_proto.metadata_props if p.key not in md]
    del model_proto.metadata_props[:]
    for k, v in keep + sorted(md.items()):
        e = model_proto.metadata_props.add()
        e.key, e.value = k, v
