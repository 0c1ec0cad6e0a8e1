#!/usr/bin/env python3
"""Builds the test policies in policies/: small ONNX graphs with RANDOM weights (fixed seeds) that carry
the policy contract (JSON in the ONNX metadata, key `abot.policy_contract`), plus reference
input/output pairs computed with onnxruntime (CPUExecutionProvider).

    .venv/bin/python policies/make_policies.py             # regenerate everything in policies/
    .venv/bin/python policies/make_policies.py --out-dir D # write the same files under D instead

The graphs are built with numpy and onnx.helper only (no PyTorch), opset 17, ir_version 8, float32,
static shapes, batch 1, from basic operators only, so tract-onnx 0.23 can load them. The weights mean
nothing: these models exercise the runtime's loading, contract checks, observation layout and tick
pipeline, not behaviour. See policies/README.md for the model cards.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "msgs" / "python"))

from abot_msgs_py.profile import RobotProfile  # noqa: E402

OPSET = 17
IR_VERSION = 8
CONTRACT_KEY = "abot.policy_contract"
CONTRACT_FORMAT = "abot-policy-contract/1"
REFERENCE_FORMAT = "abot-policy-reference/1"
PRODUCER = "abot policies/make_policies.py"

# Robot facts from the robot profile (urdf/tutu.yaml). The policies list joints in the driver's motor
# order (FR, FL, RR, RL), unlike the URDF (FL, FR, RL, RR), so the runtime must map joints by name,
# never by position; the default pose is the profile's `nominal`, the PD gains its stand gains.
PROFILE = RobotProfile.load()
JOINT_NAMES = list(PROFILE.motor_order)
DEFAULT_POSE = PROFILE.pose("nominal", JOINT_NAMES)
# Technical report §3.1.3: q_tar = q0 + α a, α = 0.25.
ACTION_SCALE = 0.25
KP = [PROFILE.stand_kp] * len(JOINT_NAMES)
KD = [PROFILE.stand_kd] * len(JOINT_NAMES)
# The decision rate; a whole number is written as an integer (50, not 50.0), as the contract always had.
RATE_HZ = int(PROFILE.decision_hz) if PROFILE.decision_hz.is_integer() else PROFILE.decision_hz

# Locomotion: one 45-value frame = these terms in order, each value = raw * scale; the policy input is
# 10 frames, oldest first (§3.2.1's 10-step proprioceptive buffer).
LOCOMOTION_HISTORY = 10
LOCOMOTION_TERMS = [
    {"name": "base_angular_velocity", "dim": 3, "scale": [0.25, 0.25, 0.25]},
    {"name": "projected_gravity", "dim": 3, "scale": [1.0, 1.0, 1.0]},
    {"name": "velocity_command", "dim": 3, "scale": [2.0, 2.0, 0.25]},
    {"name": "joint_position", "dim": 12, "scale": [1.0] * 12},  # q - default_pose, policy joint order
    {"name": "joint_velocity", "dim": 12, "scale": [0.05] * 12},
    {"name": "last_action", "dim": 12, "scale": [1.0] * 12},
]
LOCOMOTION_FRAME = sum(t["dim"] for t in LOCOMOTION_TERMS)  # 45
LOCOMOTION_OBS = LOCOMOTION_HISTORY * LOCOMOTION_FRAME  # 450

# Tracking (§3.1.2-§3.1.3): flow-matching student with a reference-window VAE and a residual policy.
# D = 5 ODE steps, residual scale s = 0.2 and clip c = 0.5 are the report's §3.1.2 values.
ODE_STEPS = 5
RESIDUAL_SCALE = 0.2
RESIDUAL_CLIP = 0.5
TRACKING_HISTORY = 10
LOOKAHEAD = 20
LATENT_DIM = 32
PROPRIO_TERMS = [
    {"name": "joint_position", "dim": 12},
    {"name": "joint_velocity", "dim": 12},
    {"name": "base_angular_velocity", "dim": 3},
    {"name": "orientation_error_6d", "dim": 6},
    {"name": "last_action", "dim": 12},
]
REFERENCE_TERMS = [
    {"name": "reference_joint_position", "dim": 12},
    {"name": "reference_joint_velocity", "dim": 12},
]
PROPRIO_DIM = sum(t["dim"] for t in PROPRIO_TERMS)  # 45
REFERENCE_DIM = sum(t["dim"] for t in REFERENCE_TERMS)  # 24
WINDOW_DIM = LOOKAHEAD * REFERENCE_DIM  # 480
FLOW_OBS = TRACKING_HISTORY * PROPRIO_DIM + PROPRIO_DIM + REFERENCE_DIM + LATENT_DIM  # 551
RESIDUAL_OBS = PROPRIO_DIM + REFERENCE_DIM  # 69
CONTEXT_DIM = 128
# Placeholder normalization statistics of the lookahead-window features (not fitted to any data).
WINDOW_MEAN = [0.0] * REFERENCE_DIM
WINDOW_STD = [0.3] * 12 + [2.0] * 12

# Flow encoder (Transformer) sizes.
D_MODEL = 64
N_HEADS = 4
N_LAYERS = 4
D_MLP = 128
N_TOKENS = TRACKING_HISTORY + 3  # 10 history tokens + current proprio + reference + latent
# Velocity-head time embedding: [t, sin(k t), cos(k t)] for these k.
TIME_FREQUENCIES = [math.pi * 2.0**i for i in range(4)]

REFERENCE_CASES = 8
TICK_CASES = 3

# One seed per graph so that changing one graph leaves the others' weights as they were.
SEEDS = {
    "locomotion": 1001,
    "vae_encoder": 2001,
    "flow_encoder": 2002,
    "flow_velocity": 2003,
    "residual": 2004,
    "reference_inputs": 3001,
    "lidar_encoder": 4001,
}

# LiDAR memory encoder (§3.2.3: an 8-frame memory, each scan a body-frame occupancy grid with its
# scan age; per-frame CNN features pooled into one latent). The grid is the lidar_memory node's
# default (nodes/lidar_memory: 5 cm voxels over x [-1.0, 1.6], y [-0.8, 0.8], z [-1.2, 1.2] m of the
# heading frame); the node refuses an encoder made for another grid.
LIDAR_MEMORY = {"frames": 8, "resolution_m": 0.05, "x_m": [-1.0, 1.6], "y_m": [-0.8, 0.8], "z_m": [-1.2, 1.2]}
LIDAR_GRID = [
    round((hi - lo) / LIDAR_MEMORY["resolution_m"])
    for lo, hi in (LIDAR_MEMORY[k] for k in ("z_m", "y_m", "x_m"))
]
LIDAR_LATENT = 64
LIDAR_RATE_HZ = int(PROFILE.lidar.rate_hz)


# --------------------------------------------------------------------------------------------------
# Graph building


class Graph:
    """Accumulates nodes and float32 initializers; every value gets a unique name.

    A weight is drawn from the seeded generator, or, with `weights` (name -> array), taken from a
    trained network (policies/train): the same builder then writes the trained graph. `params`
    holds every weight by name as the graph used it."""

    def __init__(self, seed: int, weights: dict[str, np.ndarray] | None = None):
        self.rng = np.random.default_rng(seed)
        self.weights = weights
        self.params: dict[str, np.ndarray] = {}
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []
        self.count = 0

    def param(self, name: str, draw) -> np.ndarray:
        """The weight `name`: the trained one, else `draw()` (which draws from the generator)."""
        value = np.asarray(draw() if self.weights is None else self.weights[name], np.float32)
        self.params[name] = value
        return value

    def fresh(self, prefix: str) -> str:
        self.count += 1
        return f"{prefix}_{self.count}"

    def const(self, value, prefix: str = "const", dtype=np.float32) -> str:
        name = self.fresh(prefix)
        self.initializers.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, op_type: str, inputs: list[str], out: str | None = None, **attrs) -> str:
        out = out or self.fresh(op_type.lower())
        self.nodes.append(helper.make_node(op_type, inputs, [out], name=f"n_{out}", **attrs))
        return out

    def linear(self, x: str, fan_in: int, fan_out: int, gain: float, prefix: str, out: str | None = None):
        """x @ W + b with W ~ N(0, gain^2 / fan_in), b ~ N(0, 0.02^2)."""
        w = self.param(
            f"{prefix}_w", lambda: self.rng.standard_normal((fan_in, fan_out)) * (gain / math.sqrt(fan_in))
        )
        b = self.param(f"{prefix}_b", lambda: self.rng.standard_normal(fan_out) * 0.02)
        y = self.op("MatMul", [x, self.const(w, f"{prefix}_w")])
        return self.op("Add", [y, self.const(b, f"{prefix}_b")], out=out)

    def scalar(self, value: float) -> str:
        return self.const(np.float32(value), "scalar")

    def slice(self, x: str, start: int, end: int, axis: int = 1) -> str:
        ints = np.int64
        return self.op(
            "Slice",
            [
                x,
                self.const([start], "starts", ints),
                self.const([end], "ends", ints),
                self.const([axis], "axes", ints),
            ],
        )

    def reshape(self, x: str, shape: list[int]) -> str:
        return self.op("Reshape", [x, self.const(shape, "shape", np.int64)])

    def layer_norm(self, x: str, dim: int, prefix: str) -> str:
        """Layer norm over the last axis from ReduceMean/Sub/Mul/Sqrt/Div (no LayerNormalization op)."""
        mean = self.op("ReduceMean", [x], axes=[-1], keepdims=1)
        centred = self.op("Sub", [x, mean])
        var = self.op("ReduceMean", [self.op("Mul", [centred, centred])], axes=[-1], keepdims=1)
        std = self.op("Sqrt", [self.op("Add", [var, self.scalar(1e-5)])])
        normed = self.op("Div", [centred, std])
        gamma = self.param(f"{prefix}_gamma", lambda: 1.0 + 0.1 * self.rng.standard_normal(dim))
        beta = self.param(f"{prefix}_beta", lambda: 0.02 * self.rng.standard_normal(dim))
        scaled = self.op("Mul", [normed, self.const(gamma, f"{prefix}_gamma")])
        return self.op("Add", [scaled, self.const(beta, f"{prefix}_beta")])

    def gelu_tanh(self, x: str) -> str:
        """0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))."""
        cube = self.op("Mul", [self.op("Mul", [x, x]), x])
        inner = self.op("Add", [x, self.op("Mul", [cube, self.scalar(0.044715)])])
        th = self.op("Tanh", [self.op("Mul", [inner, self.scalar(math.sqrt(2.0 / math.pi))])])
        return self.op("Mul", [self.op("Mul", [x, self.scalar(0.5)]), self.op("Add", [th, self.scalar(1.0)])])

    def mlp(self, x: str, sizes: list[int], prefix: str, out: str, out_gain: float) -> str:
        """Linear layers with Elu between them; the last layer has gain out_gain and is named out."""
        for i in range(len(sizes) - 2):
            x = self.op("Elu", [self.linear(x, sizes[i], sizes[i + 1], 1.0, f"{prefix}{i}")], alpha=1.0)
        return self.linear(x, sizes[-2], sizes[-1], out_gain, f"{prefix}{len(sizes) - 2}", out=out)


def attention(g: Graph, x: str, prefix: str) -> str:
    """Multi-head self-attention over x [tokens, d_model]."""
    d_head = D_MODEL // N_HEADS
    q, k, v = (g.linear(x, D_MODEL, D_MODEL, 1.0, f"{prefix}_{n}") for n in "qkv")
    heads = [N_TOKENS, N_HEADS, d_head]
    qh = g.op("Transpose", [g.reshape(q, heads)], perm=[1, 0, 2])  # [H, T, dh]
    kt = g.op("Transpose", [g.reshape(k, heads)], perm=[1, 2, 0])  # [H, dh, T]
    vh = g.op("Transpose", [g.reshape(v, heads)], perm=[1, 0, 2])  # [H, T, dh]
    scores = g.op("Mul", [g.op("MatMul", [qh, kt]), g.scalar(1.0 / math.sqrt(d_head))])
    weights = g.op("Softmax", [scores], axis=-1)
    mixed = g.op("Transpose", [g.op("MatMul", [weights, vh])], perm=[1, 0, 2])  # [T, H, dh]
    return g.linear(g.reshape(mixed, [N_TOKENS, D_MODEL]), D_MODEL, D_MODEL, 1.0, f"{prefix}_o")


def make_model(
    g: Graph,
    name: str,
    inputs: dict[str, int | list[int]],
    outputs: dict[str, int | list[int]],
    contract: dict,
    doc: str,
) -> onnx.ModelProto:
    """The model of graph `g`; a tensor's size is its width ([1, width]) or its whole shape."""

    def info(n: str, dim: int | list[int]):
        return helper.make_tensor_value_info(n, TensorProto.FLOAT, dim if isinstance(dim, list) else [1, dim])

    graph = helper.make_graph(
        g.nodes,
        name,
        [info(n, d) for n, d in inputs.items()],
        [info(n, d) for n, d in outputs.items()],
        initializer=g.initializers,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        ir_version=IR_VERSION,
        producer_name=PRODUCER,
        producer_version="1",
        doc_string=doc,
    )
    helper.set_model_props(model, {CONTRACT_KEY: json.dumps(contract)})
    onnx.checker.check_model(model, full_check=True)
    return model


def io_fields(inputs: dict[str, int], outputs: dict[str, int]) -> dict:
    """Contract "inputs"/"outputs": role -> ONNX tensor name and shape (roles equal the names here)."""
    return {
        "inputs": {n: {"name": n, "shape": [1, d]} for n, d in inputs.items()},
        "outputs": {n: {"name": n, "shape": [1, d]} for n, d in outputs.items()},
    }


def common_contract(kind: str, joint_names: list[str]) -> dict:
    return {
        "format": CONTRACT_FORMAT,
        "kind": kind,
        "rate_hz": RATE_HZ,
        "joint_names": list(joint_names),
        "default_pose": list(DEFAULT_POSE),
        "action_scale": ACTION_SCALE,
        "kp": list(KP),
        "kd": list(KD),
    }


# --------------------------------------------------------------------------------------------------
# The models


def locomotion_model(joint_names: list[str]) -> onnx.ModelProto:
    """MLP 450 -> 128 -> 64 -> 12 with Elu."""
    inputs, outputs = {"obs": LOCOMOTION_OBS}, {"action": 12}
    g = Graph(SEEDS["locomotion"])
    g.mlp("obs", [LOCOMOTION_OBS, 128, 64, 12], "loco", out="action", out_gain=1.0)
    contract = common_contract("locomotion", joint_names) | io_fields(inputs, outputs)
    contract["observation"] = {
        "history": LOCOMOTION_HISTORY,
        "order": "oldest_first",
        "terms": LOCOMOTION_TERMS,
    }
    doc = "ABot-C0 locomotion TEST policy: RANDOM weights, no learned behaviour."
    return make_model(g, "locomotion_test", inputs, outputs, contract, doc)


def tracking_fields(window_mean: list[float] | None = None, window_std: list[float] | None = None) -> dict:
    """The contract's `tracking` block; the window statistics are the placeholders unless given
    (a trained model's, fitted to its data)."""
    return {
        "tracking": {
            "ode_steps": ODE_STEPS,
            "residual_scale": RESIDUAL_SCALE,
            "residual_clip": RESIDUAL_CLIP,
            "history": TRACKING_HISTORY,
            "lookahead": LOOKAHEAD,
            "latent_dim": LATENT_DIM,
            "proprio_terms": PROPRIO_TERMS,
            "reference_terms": REFERENCE_TERMS,
            "window_mean": list(WINDOW_MEAN if window_mean is None else window_mean),
            "window_std": list(WINDOW_STD if window_std is None else window_std),
        }
    }


@dataclass(frozen=True)
class Trained:
    """What makes a tracking builder write a trained graph: the weights by name, the window
    statistics of its contract, and a line of provenance for the doc string."""

    weights: dict[str, np.ndarray]
    window_mean: list[float]
    window_std: list[float]
    doc: str


def tracking_graph(kind: str, trained: Trained | None) -> Graph:
    return Graph(SEEDS[kind], None if trained is None else trained.weights)


def tracking_model(
    g: Graph, kind: str, inputs, outputs, doc: str, trained: Trained | None = None
) -> onnx.ModelProto:
    fields = tracking_fields(*((trained.window_mean, trained.window_std) if trained else ()))
    contract = common_contract(kind, JOINT_NAMES) | io_fields(inputs, outputs) | fields
    what = (
        f"ABot-C0 tracking model, {trained.doc}."
        if trained
        else "ABot-C0 tracking TEST model: RANDOM weights."
    )
    return make_model(g, kind, inputs, outputs, contract, f"{what} {doc}")


def vae_encoder_model(trained: Trained | None = None) -> onnx.ModelProto:
    """Two-layer MLP 480 -> 256 -> 128 (Elu) with separate linear heads for mu and logvar (32 each)."""
    g = tracking_graph("vae_encoder", trained)
    h = g.op("Elu", [g.linear("window", WINDOW_DIM, 256, 1.0, "vae0")], alpha=1.0)
    h = g.op("Elu", [g.linear(h, 256, 128, 1.0, "vae1")], alpha=1.0)
    g.linear(h, 128, LATENT_DIM, 0.7, "vae_mu", out="mu")
    g.linear(h, 128, LATENT_DIM, 0.3, "vae_logvar", out="logvar")
    doc = "Reference-window VAE encoder (posterior mean and log-variance)."
    outputs = {"mu": LATENT_DIM, "logvar": LATENT_DIM}
    return tracking_model(g, "tracking_vae_encoder", {"window": WINDOW_DIM}, outputs, doc, trained)


def flow_encoder_model(trained: Trained | None = None, layers: int = N_LAYERS) -> onnx.ModelProto:
    """13 tokens (10 history + proprio + reference + latent), linear embeddings to d_model = 64 plus a
    learned positional embedding, 4 pre-layernorm Transformer encoder layers (4 heads, GELU-tanh MLP
    of width 128), final layer norm, mean-pool over tokens, linear to the 128-d context. (`layers`:
    the trained student's depth may differ.)"""
    g = tracking_graph("flow_encoder", trained)
    n_hist = TRACKING_HISTORY * PROPRIO_DIM
    history = g.reshape(g.slice("obs", 0, n_hist), [TRACKING_HISTORY, PROPRIO_DIM])
    # The ten history tokens share one embedding (the positional embedding tells them apart).
    tokens = [g.linear(history, PROPRIO_DIM, D_MODEL, 1.0, "embed_history")]
    start = n_hist
    for name, dim in (("proprio", PROPRIO_DIM), ("reference", REFERENCE_DIM), ("latent", LATENT_DIM)):
        tokens.append(g.linear(g.slice("obs", start, start + dim), dim, D_MODEL, 1.0, f"embed_{name}"))
        start += dim
    assert start == FLOW_OBS
    x = g.op("Concat", tokens, axis=0)  # [13, 64]
    pos = g.param("pos_embed", lambda: 0.1 * g.rng.standard_normal((N_TOKENS, D_MODEL)))
    x = g.op("Add", [x, g.const(pos, "pos_embed")])
    for layer in range(layers):
        p = f"layer{layer}"
        x = g.op("Add", [x, attention(g, g.layer_norm(x, D_MODEL, f"{p}_ln1"), f"{p}_attn")])
        h = g.gelu_tanh(g.linear(g.layer_norm(x, D_MODEL, f"{p}_ln2"), D_MODEL, D_MLP, 1.0, f"{p}_mlp0"))
        x = g.op("Add", [x, g.linear(h, D_MLP, D_MODEL, 0.5, f"{p}_mlp1")])
    x = g.layer_norm(x, D_MODEL, "final_ln")
    pooled = g.op("ReduceMean", [x], axes=[0], keepdims=1)  # [1, 64]
    g.linear(pooled, D_MODEL, CONTEXT_DIM, 1.0, "context", out="context")
    doc = "Flow-policy observation encoder (Transformer over proprioceptive history, reference, latent)."
    return tracking_model(
        g, "tracking_flow_encoder", {"obs": FLOW_OBS}, {"context": CONTEXT_DIM}, doc, trained
    )


def flow_velocity_model(trained: Trained | None = None) -> onnx.ModelProto:
    """Three-layer MLP (149 -> 256 -> 256 -> 12, Elu) on concat(context, action, [t, sin kt, cos kt])."""
    g = tracking_graph("flow_velocity", trained)
    kt = g.op("Mul", ["t", g.const([TIME_FREQUENCIES], "time_freq")])  # [1, 4]
    t_embed = g.op("Concat", ["t", g.op("Sin", [kt]), g.op("Cos", [kt])], axis=1)  # [1, 9]
    x = g.op("Concat", ["context", "action", t_embed], axis=1)
    width = CONTEXT_DIM + 12 + 1 + 2 * len(TIME_FREQUENCIES)
    g.mlp(x, [width, 256, 256, 12], "vel", out="velocity", out_gain=0.5)
    inputs = {"context": CONTEXT_DIM, "action": 12, "t": 1}
    doc = "Flow-matching velocity field v(a_t, t, context)."
    return tracking_model(g, "tracking_flow_velocity", inputs, {"velocity": 12}, doc, trained)


def residual_model(trained: Trained | None = None) -> onnx.ModelProto:
    """MLP (81 -> 128 -> 128 -> 12, Elu) on concat(obs69, flow_action)."""
    g = tracking_graph("residual", trained)
    x = g.op("Concat", ["obs", "flow_action"], axis=1)
    g.mlp(x, [RESIDUAL_OBS + 12, 128, 128, 12], "res", out="delta", out_gain=0.4)
    doc = "Residual policy: correction delta on top of the flow action."
    inputs = {"obs": RESIDUAL_OBS, "flow_action": 12}
    return tracking_model(g, "tracking_residual", inputs, {"delta": 12}, doc, trained)


# --------------------------------------------------------------------------------------------------
# Reference inputs (plausible magnitudes, seeded) and outputs (onnxruntime)


def lidar_encoder_model() -> onnx.ModelProto:
    """`memory` [1, 8, nz, ny, nx] + `scan_age` [1, 8] -> `latent` [1, 64]: per frame (height folded
    into channels) 2x2 average pooling, two stride-2 3x3 convolutions with Elu, global mean; the
    scan age appended; a linear layer with Elu; the mean over frames; a linear layer. (The report's
    encoder runs a GRU over the frames; a mean keeps this fixture to basic operators.)"""
    g = Graph(SEEDS["lidar_encoder"])
    frames, (nz, ny, nx) = LIDAR_MEMORY["frames"], LIDAR_GRID
    x = g.reshape("memory", [frames, nz, ny, nx])
    x = g.op("AveragePool", [x], kernel_shape=[2, 2], strides=[2, 2])

    def conv(x: str, c_in: int, c_out: int, prefix: str) -> str:
        w = g.rng.standard_normal((c_out, c_in, 3, 3)) * math.sqrt(2.0 / (c_in * 9))
        b = g.rng.standard_normal(c_out) * 0.02
        y = g.op(
            "Conv",
            [x, g.const(w, f"{prefix}_w"), g.const(b, f"{prefix}_b")],
            strides=[2, 2],
            pads=[1, 1, 1, 1],
        )
        return g.op("Elu", [y], alpha=1.0)

    x = conv(conv(x, nz, 16, "conv0"), 16, 32, "conv1")
    x = g.op("ReduceMean", [x], axes=[2, 3], keepdims=0)  # [frames, 32]
    age = g.reshape("scan_age", [frames, 1])
    x = g.op("Concat", [x, age], axis=1)  # [frames, 33]
    x = g.op("Elu", [g.linear(x, 33, LIDAR_LATENT, 1.0, "frame")], alpha=1.0)
    x = g.op("ReduceMean", [x], axes=[0], keepdims=1)  # [1, 64]
    g.linear(x, LIDAR_LATENT, LIDAR_LATENT, 1.0, "latent", out="latent")
    shapes = {"memory": [1, frames, nz, ny, nx], "scan_age": [1, frames], "latent": [1, LIDAR_LATENT]}
    contract = common_contract("lidar_memory_encoder", JOINT_NAMES) | {
        "rate_hz": LIDAR_RATE_HZ,
        "inputs": {n: {"name": n, "shape": shapes[n]} for n in ("memory", "scan_age")},
        "outputs": {"latent": {"name": "latent", "shape": shapes["latent"]}},
        "memory": LIDAR_MEMORY,
    }
    doc = "ABot-C0 LiDAR memory encoder TEST model: RANDOM weights, no learned representation."
    inputs = {n: shapes[n] for n in ("memory", "scan_age")}
    return make_model(g, "lidar_encoder", inputs, {"latent": shapes["latent"]}, contract, doc)


def f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


def random_rotation_6d(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """First two columns of a random rotation matrix of angle <= max_angle, column-major."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
    return np.concatenate([r[:, 0], r[:, 1]])


def locomotion_frame(rng: np.random.Generator) -> np.ndarray:
    gravity = np.array([0.0, 0.0, -1.0]) + 0.1 * rng.standard_normal(3)
    raw = {
        "base_angular_velocity": 0.5 * rng.standard_normal(3),
        "projected_gravity": gravity / np.linalg.norm(gravity),
        "velocity_command": rng.uniform([-1.0, -0.5, -1.0], [1.0, 0.5, 1.0]),
        "joint_position": 0.15 * rng.standard_normal(12),
        "joint_velocity": 1.5 * rng.standard_normal(12),
        "last_action": 0.5 * rng.standard_normal(12),
    }
    return np.concatenate([raw[t["name"]] * np.asarray(t["scale"]) for t in LOCOMOTION_TERMS])


def locomotion_obs(rng: np.random.Generator) -> np.ndarray:
    return f32(np.concatenate([locomotion_frame(rng) for _ in range(LOCOMOTION_HISTORY)]))[None]


def tracking_proprio(rng: np.random.Generator) -> np.ndarray:
    raw = {
        "joint_position": 0.15 * rng.standard_normal(12),
        "joint_velocity": 1.5 * rng.standard_normal(12),
        "base_angular_velocity": 0.5 * rng.standard_normal(3),
        "orientation_error_6d": random_rotation_6d(rng, 0.3),
        "last_action": 0.5 * rng.standard_normal(12),
    }
    return f32(np.concatenate([raw[t["name"]] for t in PROPRIO_TERMS]))


def tracking_reference(rng: np.random.Generator) -> np.ndarray:
    return f32(np.concatenate([0.15 * rng.standard_normal(12), 1.5 * rng.standard_normal(12)]))


def tracking_window(rng: np.random.Generator) -> np.ndarray:
    """A normalized lookahead window: 20 frames of raw features, (raw - mean) / std per feature."""
    raw = np.stack([tracking_reference(rng) for _ in range(LOOKAHEAD)])
    return f32((raw - np.asarray(WINDOW_MEAN)) / np.asarray(WINDOW_STD)).reshape(-1)


def session(model: onnx.ModelProto):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])


def tensor(a: np.ndarray) -> dict:
    """Exact float32 values written as Python floats (repr round-trips exactly)."""
    a = f32(a)
    return {"shape": list(a.shape), "data": [float(v) for v in a.reshape(-1)]}


def run_cases(model: onnx.ModelProto, cases: list[dict[str, np.ndarray]]) -> list[dict]:
    sess = session(model)
    out_names = [o.name for o in sess.get_outputs()]
    result = []
    for feeds in cases:
        outs = sess.run(out_names, feeds)
        result.append(
            {
                "inputs": {k: tensor(v) for k, v in feeds.items()},
                "outputs": {k: tensor(v) for k, v in zip(out_names, outs, strict=True)},
            }
        )
    return result


def flow_tick(sessions: dict, window, history, proprio, reference, eps) -> dict[str, np.ndarray]:
    """One tracking tick: VAE mu, context, D Euler steps of the flow from eps, residual, a_total."""
    (mu, _) = sessions["vae_encoder"].run(["mu", "logvar"], {"window": window[None]})
    obs = f32(np.concatenate([history, proprio, reference, mu[0]]))[None]
    (context,) = sessions["flow_encoder"].run(["context"], {"obs": obs})
    a = eps[None].copy()
    step = np.float32(1.0 / ODE_STEPS)
    steps = []
    for i in range(ODE_STEPS):
        t = f32([[(ODE_STEPS - i) / ODE_STEPS]])  # 1, 0.8, 0.6, 0.4, 0.2
        (v,) = sessions["flow_velocity"].run(["velocity"], {"context": context, "action": a, "t": t})
        a = f32(a - step * v)
        steps.append(a[0])
    obs69 = f32(np.concatenate([proprio, reference]))[None]
    (delta,) = sessions["residual"].run(["delta"], {"obs": obs69, "flow_action": a})
    clipped = np.clip(delta, np.float32(-RESIDUAL_CLIP), np.float32(RESIDUAL_CLIP))
    total = f32(a + np.float32(RESIDUAL_SCALE) * clipped)
    return {
        "mu": mu[0],
        "context": context[0],
        "a_steps": np.stack(steps),
        "a_flow": a[0],
        "delta": delta[0],
        "a_total": total[0],
    }


def dumps(obj, level: int = 0) -> str:
    """JSON with one line per number list (compact files, readable structure)."""
    pad = "  " * (level + 1)
    if isinstance(obj, dict) and obj:
        items = [f"{pad}{json.dumps(k)}: {dumps(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * level + "}"
    if isinstance(obj, list) and obj and not all(isinstance(v, int | float) for v in obj):
        return "[\n" + ",\n".join(pad + dumps(v, level + 1) for v in obj) + "\n" + "  " * level + "]"
    return json.dumps(obj)


def reference_header() -> dict:
    import onnxruntime as ort

    return {
        "format": REFERENCE_FORMAT,
        "generator": "policies/make_policies.py",
        "onnxruntime": ort.__version__,
        "provider": "CPUExecutionProvider",
        "note": "RANDOM-weight test models; outputs are exact float32 values from onnxruntime.",
    }


def write(path: Path, data: bytes | str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    path.write_bytes(data)
    print(f"wrote {path} ({len(data)} bytes)")


def generate(out_dir: Path) -> None:
    rng = np.random.default_rng(SEEDS["reference_inputs"])

    # Locomotion.
    loco_dir = out_dir / "locomotion_test"
    loco = locomotion_model(JOINT_NAMES)
    wrong = locomotion_model([n.replace("FR_calf", "FR_knee") for n in JOINT_NAMES])
    write(loco_dir / "policy.onnx", loco.SerializeToString())
    write(loco_dir / "policy_wrong_joint.onnx", wrong.SerializeToString())
    loco_cases = [{"obs": locomotion_obs(rng)} for _ in range(REFERENCE_CASES)]
    loco_ref = reference_header() | {"models": {"policy.onnx": {"cases": run_cases(loco, loco_cases)}}}
    write(loco_dir / "reference.json", dumps(loco_ref) + "\n")

    # Tracking.
    track_dir = out_dir / "tracking_random"
    models = {
        "vae_encoder": vae_encoder_model(),
        "flow_encoder": flow_encoder_model(),
        "flow_velocity": flow_velocity_model(),
        "residual": residual_model(),
    }
    for name, model in models.items():
        write(track_dir / f"{name}.onnx", model.SerializeToString())

    def flow_obs():
        history = np.concatenate([tracking_proprio(rng) for _ in range(TRACKING_HISTORY)])
        latent = 0.7 * rng.standard_normal(LATENT_DIM)
        return f32(np.concatenate([history, tracking_proprio(rng), tracking_reference(rng), latent]))[None]

    case_inputs = {
        "vae_encoder": lambda: {"window": tracking_window(rng)[None]},
        "flow_encoder": lambda: {"obs": flow_obs()},
        "flow_velocity": lambda: {
            "context": f32(rng.standard_normal(CONTEXT_DIM))[None],
            "action": f32(rng.standard_normal(12))[None],
            "t": f32([[rng.uniform(0.0, 1.0)]]),
        },
        "residual": lambda: {
            "obs": f32(np.concatenate([tracking_proprio(rng), tracking_reference(rng)]))[None],
            "flow_action": f32(0.7 * rng.standard_normal(12))[None],
        },
    }
    track_models = {}
    for name, model in models.items():
        cases = [case_inputs[name]() for _ in range(REFERENCE_CASES)]
        track_models[f"{name}.onnx"] = {"cases": run_cases(model, cases)}

    sessions = {name: session(model) for name, model in models.items()}
    ticks = []
    for _ in range(TICK_CASES):
        inputs = {
            "window": tracking_window(rng),
            "history": f32(np.concatenate([tracking_proprio(rng) for _ in range(TRACKING_HISTORY)])),
            "proprio": tracking_proprio(rng),
            "reference": tracking_reference(rng),
            "eps": f32(rng.standard_normal(12)),
        }
        outputs = flow_tick(sessions, **inputs)
        ticks.append(
            {
                "inputs": {k: tensor(v) for k, v in inputs.items()},
                "outputs": {k: tensor(v) for k, v in outputs.items()},
            }
        )
    tick = {
        "description": (
            "Whole tick: mu = vae(window); obs = [history (10x45, oldest first), proprio, reference, mu]; "
            "context = flow_encoder(obs); a = eps; for t in 1, 0.8, 0.6, 0.4, 0.2: "
            "a = a - (1/5) velocity(context, a, t) (a_steps holds a after each step); "
            "delta = residual([proprio, reference], a); a_flow = a; "
            "a_total = a_flow + 0.2 clip(delta, -0.5, 0.5). All float32."
        ),
        "cases": ticks,
    }
    track_ref = reference_header() | {"models": track_models, "tick": tick}
    write(track_dir / "reference.json", dumps(track_ref) + "\n")

    # The LiDAR memory encoder (no reference file: each input is 640 k values).
    write(out_dir / "lidar_random" / "encoder.onnx", lidar_encoder_model().SerializeToString())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=HERE, help="where to write (default: policies/)")
    generate(parser.parse_args().out_dir)


if __name__ == "__main__":
    main()
