#!/usr/bin/env python3
"""Times the test policies in onnxruntime (CPUExecutionProvider, 1 thread), as a baseline for the
runtime's own inference.

    .venv/bin/python policies/ort_tick_bench.py --iterations 2000      # one tracking tick
    .venv/bin/python policies/ort_tick_bench.py --locomotion           # one locomotion policy call

A tracking tick is what the runtime does each control step: VAE encoder on the lookahead window, flow
encoder on [history, proprio, reference, mu], D = 5 velocity-head calls (Euler steps from noise), the
residual policy, and a_total = a_flow + s clip(delta, ±c), including the numpy glue between the calls.
Prints one JSON object to stdout: {"median_us": ..., "p99_us": ..., ...}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

HERE = Path(__file__).resolve().parent
CONTRACT_KEY = "abot.policy_contract"


def session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def contract(path: Path) -> dict:
    props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    return json.loads(props[CONTRACT_KEY])


def tracking_tick_fn(folder: Path, rng: np.random.Generator):
    names = ("vae_encoder", "flow_encoder", "flow_velocity", "residual")
    vae, encoder, velocity, residual = (session(folder / f"{n}.onnx") for n in names)
    tracking = contract(folder / "flow_velocity.onnx")["tracking"]
    steps = tracking["ode_steps"]
    scale = np.float32(tracking["residual_scale"])
    clip = np.float32(tracking["residual_clip"])
    proprio_dim = sum(t["dim"] for t in tracking["proprio_terms"])
    reference_dim = sum(t["dim"] for t in tracking["reference_terms"])
    window = rng.standard_normal((1, tracking["lookahead"] * reference_dim)).astype(np.float32)
    history = rng.standard_normal(tracking["history"] * proprio_dim).astype(np.float32)
    proprio = rng.standard_normal(proprio_dim).astype(np.float32)
    reference = rng.standard_normal(reference_dim).astype(np.float32)
    times = [np.array([[(steps - i) / steps]], dtype=np.float32) for i in range(steps)]
    dt = np.float32(1.0 / steps)

    def tick() -> np.ndarray:
        (mu,) = vae.run(["mu"], {"window": window})
        obs = np.concatenate([history, proprio, reference, mu[0]])[None]
        (context,) = encoder.run(["context"], {"obs": obs})
        a = rng.standard_normal((1, 12)).astype(np.float32)
        for t in times:
            (v,) = velocity.run(["velocity"], {"context": context, "action": a, "t": t})
            a = a - dt * v
        obs69 = np.concatenate([proprio, reference])[None]
        (delta,) = residual.run(["delta"], {"obs": obs69, "flow_action": a})
        return a + scale * np.clip(delta, -clip, clip)

    return tick


def locomotion_fn(path: Path, rng: np.random.Generator):
    policy = session(path)
    obs = rng.standard_normal((1, contract(path)["inputs"]["obs"]["shape"][1])).astype(np.float32)
    return lambda: policy.run(["action"], {"obs": obs})[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--locomotion", action="store_true", help="time the locomotion policy instead")
    parser.add_argument(
        "--tracking", type=Path, default=HERE / "tracking_student", help="the flow policy's folder"
    )
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error("--iterations must be at least 1")

    rng = np.random.default_rng(0)
    if args.locomotion:
        fn, mode = locomotion_fn(HERE / "locomotion_test" / "policy.onnx", rng), "locomotion"
    else:
        fn, mode = tracking_tick_fn(args.tracking, rng), "tracking_tick"
    for _ in range(args.warmup):
        fn()
    samples = np.empty(args.iterations)
    for i in range(args.iterations):
        start = time.perf_counter_ns()
        fn()
        samples[i] = (time.perf_counter_ns() - start) / 1000.0
    result = {
        "median_us": round(float(np.median(samples)), 2),
        "p99_us": round(float(np.percentile(samples, 99)), 2),
        "mean_us": round(float(samples.mean()), 2),
        "max_us": round(float(samples.max()), 2),
        "iterations": args.iterations,
        "mode": mode,
        "onnxruntime": ort.__version__,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
