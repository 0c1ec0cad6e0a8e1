"""The locomotion student: an MLP over the report's robust-baseline observation (§3.2.1: command and
proprioception, a 10-frame history), its policy contract, and its export to ONNX.

The network is held as numpy arrays (the trainer updates them with JAX); the ONNX graph is
MatMul/Add/Elu with the observation's normalisation folded into the first layer, so the runtime
feeds it the contract's scaled terms as they are.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import onnx

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "policies"))

from make_policies import (  # noqa: E402
    CONTRACT_FORMAT,
    CONTRACT_KEY,
    Graph,
    io_fields,
    make_model,
)

from abot_msgs_py.profile import RobotProfile  # noqa: E402

PROFILE = RobotProfile.load()
JOINTS = list(PROFILE.motor_order)  # the policy's order: Unitree's, matched by name at run time
# ONNX metadata key of the training provenance (JSON).
TRAINING_KEY = "abot.training"
HISTORY = 10  # §3.2.1: a 10-step proprioceptive buffer
HIDDEN = (256, 256)
# The terms of one frame, with their scales (the test policy's, without `last_action`: the
# observation is then the robot's state and the command only, the same whichever policy drove;
# with the estimator's base velocity, the report's explicit estimate).
TERMS = [
    {"name": "base_linear_velocity", "dim": 3, "scale": [2.0] * 3},
    {"name": "base_angular_velocity", "dim": 3, "scale": [0.25] * 3},
    {"name": "projected_gravity", "dim": 3, "scale": [1.0] * 3},
    {"name": "velocity_command", "dim": 3, "scale": [2.0, 2.0, 0.25]},
    {"name": "joint_position", "dim": 12, "scale": [1.0] * 12},
    {"name": "joint_velocity", "dim": 12, "scale": [0.05] * 12},
    # The teacher's state its actions depend on and the robot's do not show (policies/README.md):
    # which step of its trot it is in, and its integral velocity term (at most 0.3).
    {"name": "gait_clock", "dim": 2, "scale": [1.0, 1.0]},
    {"name": "gait_integral", "dim": 3, "scale": [3.0, 3.0, 3.0]},
]
FRAME = sum(t["dim"] for t in TERMS)
OBS = FRAME * HISTORY
ACTIONS = len(JOINTS)


# The student's PD on every joint: the profile's stand stiffness and the damping of the gait
# teacher's stance (GaitConfig's stance_kd). The teacher is run with these same gains on every leg
# in training (env.rollout), so that what it does between two decisions is what the student's
# targets do: with its own swing gains (30 / 0.8) its exact commands, re-expressed as the student's
# targets, fell in 12 of 16 shoved walks where it fell in 5 (docs/ARCHITECTURE.md).
KD = 2.0
# The motor bridge the student runs behind: its targets carry its torque in their offset from the
# measured pose, and the bridge's default ramp (0.8 of the joint's velocity limit a tick) delayed
# it so that even the teacher's exact commands, re-expressed as such targets, fell in 11 of 16
# shoved walks (2 and 3 of 16 in two runs at 1.2). Every graph that runs it sets this (README,
# Learned policies).
BRIDGE = {"target_rate_factor": 1.2}
# The teacher's foothold feedback in training (GaitConfig's raibert_gain, 0.15 as deployed): a
# side shove is caught by stepping under it, and the student learns the margin only if its teacher
# has it. On Table 5's grid at four moments of the trot (CoM 0 and +5 cm), the teacher fell in 10
# of 96 runs with 0-1 motor ticks of delay and 14 of 48 with 2 at 0.15; 1 and 1 at 0.2; 1 and 4
# at 0.25; 13 of 96 at 0.3 (docs/ARCHITECTURE.md, policies/locomotion_student/README.md).
TEACHER_STEPPING = {"raibert_gain": 0.2}


def contract() -> dict:
    """The student's policy contract (policies/README.md): the stand stiffness of the profile, `KD`,
    its nominal pose, α = 0.25 (§3.1.3)."""
    c = {
        "format": CONTRACT_FORMAT,
        "kind": "locomotion",
        "rate_hz": PROFILE.decision_hz,
        "joint_names": JOINTS,
        "default_pose": PROFILE.pose("nominal", JOINTS),
        "action_scale": 0.25,
        "kp": [PROFILE.stand_kp] * ACTIONS,
        "kd": [KD] * ACTIONS,
        "observation": {"history": HISTORY, "order": "oldest_first", "terms": TERMS},
    } | io_fields({"obs": OBS}, {"action": ACTIONS})
    return c


def init(rng: np.random.Generator) -> dict[str, np.ndarray]:
    sizes = [OBS, *HIDDEN, ACTIONS]
    params = {"mean": np.zeros(OBS, np.float32), "std": np.ones(OBS, np.float32)}
    for i in range(len(sizes) - 1):
        gain = 1.0 if i < len(sizes) - 2 else 0.01
        params[f"w{i}"] = (rng.standard_normal((sizes[i], sizes[i + 1])) * gain / np.sqrt(sizes[i])).astype(
            np.float32
        )
        params[f"b{i}"] = np.zeros(sizes[i + 1], np.float32)
    return params


def layers(params: dict) -> int:
    return sum(1 for k in params if k.startswith("w"))


def forward(params: dict, obs: np.ndarray) -> np.ndarray:
    """The network in numpy (the export's reference)."""
    x = (obs - params["mean"]) / params["std"]
    n = layers(params)
    for i in range(n):
        x = x @ params[f"w{i}"] + params[f"b{i}"]
        if i < n - 1:
            x = np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))
    return x


def export(params: dict, path: Path, provenance: dict | None = None) -> None:
    """Writes the ONNX model with its contract; normalisation folded into the first layer."""
    g = Graph(0)
    w0 = params["w0"] / params["std"][:, None]
    b0 = params["b0"] - (params["mean"] / params["std"]) @ params["w0"]
    weights = [(w0, b0)] + [(params[f"w{i}"], params[f"b{i}"]) for i in range(1, layers(params))]
    x = "obs"
    for i, (w, b) in enumerate(weights):
        last = i == len(weights) - 1
        y = g.op("MatMul", [x, g.const(w, f"l{i}_w")])
        x = g.op("Add", [y, g.const(b, f"l{i}_b")], out="action" if last else None)
        if not last:
            x = g.op("Elu", [x], alpha=1.0)
    doc = "ABot-C0 locomotion student, distilled from the gait backend (policies/train)."
    model = make_model(g, "locomotion_student", {"obs": OBS}, {"action": ACTIONS}, contract(), doc)
    if provenance:
        # Beside the contract, not in it (the runtime refuses a contract with fields it does not know).
        onnx.helper.set_model_props(
            model, {CONTRACT_KEY: json.dumps(contract()), TRAINING_KEY: json.dumps(provenance)}
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))


def _props(path: Path) -> dict:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def load_contract(path: Path) -> dict:
    return json.loads(_props(path)[CONTRACT_KEY])


def load_training(path: Path) -> dict | None:
    """How the model was trained (seed, plan, data, wall time), if it says."""
    text = _props(path).get(TRAINING_KEY)
    return json.loads(text) if text else None
