"""The flow-matching tracker (report §3.1.2) as a network to train: the reference-window VAE, the
Transformer observation encoder, the velocity head of conditional flow matching, and the residual
head, the four graphs the `flow` backend runs (nodes/motion_tracker/src/flow.rs).

The layers, their names and their order are the ones `policies/make_policies.py` builds the
graphs from, so the export is those builders with trained weights (`make_policies.Trained`).
`forward_*` are written once over an array module `xp` (numpy or jax.numpy): the trainer
differentiates them in JAX, and the tests compare the numpy version with onnxruntime on the
exported graphs.

Inputs are normalised inside the network while training (the statistics of the data) and the
normalisation is folded into the first layers at export, so the runtime feeds the graphs the
observation as the contract lays it out. The lookahead window is the exception: the runtime
normalises it with the contract's `window_mean`/`window_std`, which the export fills with the
data's statistics.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import onnx

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "policies"))

import make_policies as mp  # noqa: E402

# The student's encoder depth (the random fixture has 4 layers; 2 train twice as fast on 2 cores).
LAYERS = 2
# ONNX metadata key of the training provenance (JSON), as the locomotion student's.
TRAINING_KEY = "abot.training"
FILES = {
    "vae_encoder": "vae_encoder.onnx",
    "flow_encoder": "flow_encoder.onnx",
    "flow_velocity": "flow_velocity.onnx",
    "residual": "residual.onnx",
}
P, R, W, L, H = mp.PROPRIO_DIM, mp.REFERENCE_DIM, mp.WINDOW_DIM, mp.LATENT_DIM, mp.TRACKING_HISTORY
# One training sample's observation: [window (480, raw: not normalised), history (450), proprio
# (45), reference (24)], what `abot_py.Tracker.flow_inputs` returns, concatenated, with the
# window's normalisation undone (it changes when the statistics are fitted).
OBS = W + H * P + P + R
ACTIONS = len(mp.JOINT_NAMES)
TIME_EMBED = 1 + 2 * len(mp.TIME_FREQUENCIES)


def split(obs):
    """window, history [.., 10, 45], proprio, reference of a batch of OBS rows."""
    window = obs[..., :W]
    history = obs[..., W : W + H * P].reshape(*obs.shape[:-1], H, P)
    proprio = obs[..., W + H * P : W + H * P + P]
    reference = obs[..., W + H * P + P :]
    return window, history, proprio, reference


def _linear(p, name, x):
    return x @ p[f"{name}_w"] + p[f"{name}_b"]


def _elu(xp, x):
    return xp.where(x > 0, x, xp.expm1(xp.minimum(x, 0.0)))


def _layer_norm(xp, p, name, x):
    mean = x.mean(-1, keepdims=True)
    centred = x - mean
    var = (centred * centred).mean(-1, keepdims=True)
    return centred / xp.sqrt(var + 1e-5) * p[f"{name}_gamma"] + p[f"{name}_beta"]


def _gelu_tanh(xp, x):
    return 0.5 * x * (1.0 + xp.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x * x * x)))


def _mlp(xp, p, prefix, x, n):
    for i in range(n - 1):
        x = _elu(xp, _linear(p, f"{prefix}{i}", x))
    return _linear(p, f"{prefix}{n - 1}", x)


def forward_vae(xp, p, window):
    """(mu, logvar) of a normalised window."""
    h = _elu(xp, _linear(p, "vae1", _elu(xp, _linear(p, "vae0", window))))
    return _linear(p, "vae_mu", h), _linear(p, "vae_logvar", h)


def forward_decoder(xp, p, z):
    """The VAE's decoder (training only: not exported)."""
    return _mlp(xp, p, "dec", z, 3)


def _attention(xp, p, name, x):
    heads, d_head = mp.N_HEADS, mp.D_MODEL // mp.N_HEADS

    def split_heads(y):
        return y.reshape(*y.shape[:-1], heads, d_head)

    q, k, v = (split_heads(_linear(p, f"{name}_{n}", x)) for n in "qkv")
    scores = xp.einsum("...thd,...shd->...hts", q, k) / math.sqrt(d_head)
    scores = scores - scores.max(-1, keepdims=True)
    weights = xp.exp(scores)
    weights = weights / weights.sum(-1, keepdims=True)
    mixed = xp.einsum("...hts,...shd->...thd", weights, v)
    return _linear(p, f"{name}_o", mixed.reshape(*mixed.shape[:-2], mp.D_MODEL))


def forward_encoder(xp, p, history, proprio, reference, mu, layers: int = LAYERS):
    """The 128-d context of a batch: history [.., 10, 45], proprio, reference, latent."""
    tokens = [
        _linear(p, "embed_history", history),
        _linear(p, "embed_proprio", proprio)[..., None, :],
        _linear(p, "embed_reference", reference)[..., None, :],
        _linear(p, "embed_latent", mu)[..., None, :],
    ]
    x = xp.concatenate(tokens, axis=-2) + p["pos_embed"]
    for layer in range(layers):
        name = f"layer{layer}"
        x = x + _attention(xp, p, f"{name}_attn", _layer_norm(xp, p, f"{name}_ln1", x))
        h = _gelu_tanh(xp, _linear(p, f"{name}_mlp0", _layer_norm(xp, p, f"{name}_ln2", x)))
        x = x + _linear(p, f"{name}_mlp1", h)
    pooled = _layer_norm(xp, p, "final_ln", x).mean(-2)
    return _linear(p, "context", pooled)


def time_embedding(xp, t):
    kt = t * xp.asarray(mp.TIME_FREQUENCIES, dtype=np.float32)
    return xp.concatenate([t, xp.sin(kt), xp.cos(kt)], axis=-1)


def forward_velocity(xp, p, context, action, t):
    """v(a_t, t, context); t has shape [.., 1]."""
    return _mlp(xp, p, "vel", xp.concatenate([context, action, time_embedding(xp, t)], axis=-1), 3)


def forward_residual(xp, p, obs69, flow_action):
    return _mlp(xp, p, "res", xp.concatenate([obs69, flow_action], axis=-1), 3)


def reverse_euler(xp, p, context, noise, steps: int = mp.ODE_STEPS):
    """The runtime's ODE (flow.rs): a ← a − (1/D) v(a, t) for t = 1, (D−1)/D, …, 1/D."""
    a = noise
    for i in range(steps):
        t = xp.full((*a.shape[:-1], 1), 1.0 - i / steps, dtype=np.float32)
        a = a - forward_velocity(xp, p, context, a, t) / steps
    return a


def act(xp, p, obs, noise):
    """What one tick computes from a batch of (normalised) observations: (a_flow, a_total)."""
    window, history, proprio, reference = split(obs)
    mu, _ = forward_vae(xp, p, window)
    context = forward_encoder(xp, p, history, proprio, reference, mu)
    a_flow = reverse_euler(xp, p, context, noise)
    delta = forward_residual(xp, p, xp.concatenate([proprio, reference], axis=-1), a_flow)
    clip = mp.RESIDUAL_CLIP
    return a_flow, a_flow + mp.RESIDUAL_SCALE * xp.clip(delta, -clip, clip)


# --------------------------------------------------------------------------------------------------
# Parameters


def _dense(rng, fan_in, fan_out, gain=1.0):
    w = rng.standard_normal((fan_in, fan_out)) * gain / math.sqrt(fan_in)
    return w.astype(np.float32), np.zeros(fan_out, np.float32)


def init(rng: np.random.Generator, layers: int = LAYERS) -> dict[str, np.ndarray]:
    """Fresh weights (the names of make_policies' builders, and the decoder's)."""
    p: dict[str, np.ndarray] = {}

    def dense(name, fan_in, fan_out, gain=1.0):
        p[f"{name}_w"], p[f"{name}_b"] = _dense(rng, fan_in, fan_out, gain)

    def norm(name, dim):
        p[f"{name}_gamma"], p[f"{name}_beta"] = np.ones(dim, np.float32), np.zeros(dim, np.float32)

    for name, (i, o, g) in {
        "vae0": (W, 256, 1.0),
        "vae1": (256, 128, 1.0),
        "vae_mu": (128, L, 0.5),
        "vae_logvar": (128, L, 0.1),
        "dec0": (L, 128, 1.0),
        "dec1": (128, 256, 1.0),
        "dec2": (256, W, 0.5),
        "embed_history": (P, mp.D_MODEL, 1.0),
        "embed_proprio": (P, mp.D_MODEL, 1.0),
        "embed_reference": (R, mp.D_MODEL, 1.0),
        "embed_latent": (L, mp.D_MODEL, 1.0),
        "context": (mp.D_MODEL, mp.CONTEXT_DIM, 1.0),
        "vel0": (mp.CONTEXT_DIM + ACTIONS + TIME_EMBED, 256, 1.0),
        "vel1": (256, 256, 1.0),
        "vel2": (256, ACTIONS, 0.1),
        "res0": (P + R + ACTIONS, 128, 1.0),
        "res1": (128, 128, 1.0),
        "res2": (128, ACTIONS, 0.01),
    }.items():
        dense(name, i, o, g)
    p["pos_embed"] = (0.1 * rng.standard_normal((mp.N_TOKENS, mp.D_MODEL))).astype(np.float32)
    for layer in range(layers):
        name = f"layer{layer}"
        norm(f"{name}_ln1", mp.D_MODEL)
        norm(f"{name}_ln2", mp.D_MODEL)
        for n in "qkvo":
            dense(f"{name}_attn_{n}", mp.D_MODEL, mp.D_MODEL, 1.0 if n != "o" else 0.5)
        dense(f"{name}_mlp0", mp.D_MODEL, mp.D_MLP)
        dense(f"{name}_mlp1", mp.D_MLP, mp.D_MODEL, 0.5)
    norm("final_ln", mp.D_MODEL)
    return p


def statistics(obs: np.ndarray) -> dict[str, np.ndarray]:
    """Per-feature mean and std of the data: the window's (for the contract) and the proprio and
    reference blocks' (folded into the first layers)."""
    window, history, proprio, reference = split(obs)

    def ms(x):
        x = x.reshape(-1, x.shape[-1])
        return x.mean(0).astype(np.float32), np.maximum(x.std(0), 1e-2).astype(np.float32)

    frames = window.reshape(-1, R)
    (wm, ws), (rm, rs) = ms(frames), ms(reference)
    pm, ps = ms(np.concatenate([history.reshape(-1, P), proprio]))
    return {
        "window_mean": wm,
        "window_std": ws,
        "proprio_mean": pm,
        "proprio_std": ps,
        "ref_mean": rm,
        "ref_std": rs,
    }


def identity_statistics() -> dict[str, np.ndarray]:
    one = {k: np.ones(n, np.float32) for k, n in (("window", R), ("proprio", P), ("ref", R))}
    return {f"{k}_mean": np.zeros_like(v) for k, v in one.items()} | {f"{k}_std": v for k, v in one.items()}


def normalise(xp, stats, obs):
    """An observation row as the network trains on it (each block by its statistics)."""
    window, history, proprio, reference = split(obs)
    window = (window - xp.tile(stats["window_mean"], mp.LOOKAHEAD)) / xp.tile(
        stats["window_std"], mp.LOOKAHEAD
    )
    history = (history - stats["proprio_mean"]) / stats["proprio_std"]
    proprio = (proprio - stats["proprio_mean"]) / stats["proprio_std"]
    reference = (reference - stats["ref_mean"]) / stats["ref_std"]
    lead = obs.shape[:-1]
    return xp.concatenate([window, history.reshape(*lead, H * P), proprio, reference], axis=-1)


def _fold(w, b, mean, std):
    """x ↦ ((x − mean)/std) W + b as x W' + b'."""
    return (w / std[:, None]).astype(np.float32), (b - (mean / std) @ w).astype(np.float32)


def folded(p: dict, stats: dict) -> dict[str, np.ndarray]:
    """The weights with the proprio/reference normalisation folded into the first layers."""
    out = {k: np.asarray(v, np.float32) for k, v in p.items()}
    pm, ps, rm, rs = stats["proprio_mean"], stats["proprio_std"], stats["ref_mean"], stats["ref_std"]
    for name, (m, s) in {
        "embed_history": (pm, ps),
        "embed_proprio": (pm, ps),
        "embed_reference": (rm, rs),
    }.items():
        out[f"{name}_w"], out[f"{name}_b"] = _fold(out[f"{name}_w"], out[f"{name}_b"], m, s)
    m = np.concatenate([pm, rm, np.zeros(ACTIONS, np.float32)])
    s = np.concatenate([ps, rs, np.ones(ACTIONS, np.float32)])
    out["res0_w"], out["res0_b"] = _fold(out["res0_w"], out["res0_b"], m, s)
    return out


# --------------------------------------------------------------------------------------------------
# Export


def export(p: dict, stats: dict, folder: Path, provenance: dict | None = None, doc: str = "") -> None:
    """Writes the four graphs into `folder` with their contracts (and the provenance beside them)."""
    trained = mp.Trained(
        weights=folded(p, stats),
        window_mean=[float(v) for v in stats["window_mean"]],
        window_std=[float(v) for v in stats["window_std"]],
        doc=doc or "trained in the project (policies/train/tracking.py)",
    )
    models = {
        "vae_encoder": mp.vae_encoder_model(trained),
        "flow_encoder": mp.flow_encoder_model(trained, layers=LAYERS),
        "flow_velocity": mp.flow_velocity_model(trained),
        "residual": mp.residual_model(trained),
    }
    folder.mkdir(parents=True, exist_ok=True)
    for name, model in models.items():
        if provenance is not None:
            props = {q.key: q.value for q in model.metadata_props}
            onnx.helper.set_model_props(model, props | {TRAINING_KEY: json.dumps(provenance)})
        onnx.save(model, str(folder / FILES[name]))


def load_training(folder: Path) -> dict | None:
    props = {q.key: q.value for q in onnx.load(str(folder / FILES["flow_encoder"])).metadata_props}
    text = props.get(TRAINING_KEY)
    return json.loads(text) if text else None
