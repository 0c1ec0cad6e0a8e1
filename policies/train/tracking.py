"""Distils the flow-matching tracker (report §3.1.2) from the `reference` backend by DAgger, on the CPU.

    .venv/bin/python -m policies.train.tracking                  # retrain policies/tracking_student
    .venv/bin/python -m policies.train.tracking --resume         # go on from the last finished round
    .venv/bin/python -m policies.train.tracking --smoke --out /tmp/s   # seconds, tiny data

First the data engine (data_engine.py) makes the generated train set: procedural clips the teacher
completes in the sim. Each round, every clip of the motion library and of that set is played in
domain-randomised rollouts (tracking_env.rollout) in worker processes; the student drives in
stretches with probability 1 − β (round 1 is behaviour cloning, β = 1), the teacher labels every
decision, the data are aggregated.
Then, warm-started from the last round:
  1. the VAE of the 20-frame lookahead (its encoder's μ is the latent the policy sees; its decoder
     only trains it): reconstruction + a small KL term;
  2. the observation encoder and the velocity head by conditional flow matching: a_t = (1 − t) a* +
     t ε, ε ~ N(0, I), t ~ U(0, 1), the head regresses ε − a* (the runtime integrates it back from
     t = 1 to 0 in 5 reverse-Euler steps);
  3. the residual head on the flow's own 5-step actions: clip((a* − a_flow) / s, ±c).
After every round: a checkpoint (resumable), the student's closed-loop check on every clip (β = 0,
nominal robot), a line of metrics.csv and the curves. The round that did best on its check is
exported (four graphs, contracts, provenance).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from . import data_engine, env, flow, rounds, tracking_env

DEFAULT_OUT = env.REPO / "policies" / "tracking_student"
LIBRARY = "motions"
LIBRARY_CLIPS = [
    "bow",
    "lie_down",
    "look_around",
    "nod",
    "push_up",
    "shake_hand",
    "sit",
    "stretch",
    "sway",
    "tail_wag",
    "wave_front_left",
    "wave_front_right",
]
# The VAE's KL weight (small: the latent is a feature, not a generative model here).
KL_WEIGHT = 1e-3


@dataclass(frozen=True)
class Plan:
    rounds: int = 5
    # Rollouts per round of each library clip and of each generated one.
    episodes_per_clip: int = 8
    generated_episodes: int = 1
    # The generated train set: candidates asked of the generator, and its seed (the unseen set
    # for evaluation uses another: README, Learned policies).
    generated: int = 100
    generated_seed: int = 1
    # The student's check after each round: the library and this many generated clips.
    check_generated: int = 12
    vae_steps: int = 800
    flow_steps: int = 2000
    residual_steps: int = 600
    batch: int = 256
    learning_rate: float = 1e-3
    betas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.0)

    @staticmethod
    def smoke() -> Plan:
        return Plan(
            rounds=2,
            episodes_per_clip=1,
            generated=2,
            check_generated=1,
            vae_steps=20,
            flow_steps=40,
            residual_steps=10,
            batch=64,
            betas=(1.0, 0.5),
        )

    def beta(self, r: int) -> float:
        return self.betas[min(r, len(self.betas) - 1)]


def _episode(job: tuple) -> dict:
    policy, contract, (motions, clip), seed, beta, randomize = job
    r = tracking_env.RANDOMIZATION if randomize else env.Randomization.none()
    ep = tracking_env.rollout(Path(policy), contract, clip, seed, beta, r, randomize, motions)
    return {
        "clip": clip,
        "obs": np.array(ep.obs, np.float32).reshape(-1, flow.OBS),
        "actions": np.array(ep.actions, np.float32).reshape(-1, flow.ACTIONS),
        "fell": ep.fell,
        "joint_error": float(np.mean(ep.joint_error)) if ep.joint_error else float("nan"),
    }


def collect(
    pool, policy: Path, contract: dict, jobs: list[tuple[tuple[str, str], int]], beta: float, randomize: bool
):
    work = [(str(policy), contract, clip, seed, beta, randomize) for clip, seed in jobs]
    out = []
    for i, result in enumerate(pool.imap(_episode, work)):
        out.append(result)
        falls = sum(r["fell"] for r in out)
        bar = "#" * (20 * (i + 1) // len(work))
        print(f"\r  rollouts [{bar:<20}] {i + 1}/{len(work)}  falls {falls}", end="", flush=True)
    print()
    return out


def train(params: dict, stats: dict, x: np.ndarray, y: np.ndarray, plan: Plan, rng: np.random.Generator):
    """The three stages on (x, y) from `params`; returns the new params and each stage's loss over
    its last 10 % of steps."""
    import jax
    import jax.numpy as jnp
    import optax

    x = np.asarray(flow.normalise(np, stats, x), np.float32)
    p = {k: jnp.asarray(v) for k, v in params.items()}
    key = jax.random.PRNGKey(int(rng.integers(2**31)))

    def stage(label, names, loss, steps, data):
        nonlocal p, key
        trainable = {k: v for k, v in p.items() if k.startswith(tuple(names))}
        frozen = {k: v for k, v in p.items() if k not in trainable}
        opt = optax.adam(optax.cosine_decay_schedule(plan.learning_rate, steps, alpha=0.1))
        state = opt.init(trainable)

        @jax.jit
        def update(tr, s, k, *batch):
            value, grads = jax.value_and_grad(lambda t: loss(t | frozen, k, *batch))(tr)
            updates, s = opt.update(grads, s, tr)
            return optax.apply_updates(tr, updates), s, value

        losses, began = [], time.monotonic()
        for i in range(steps):
            idx = rng.integers(0, len(data[0]), plan.batch)
            key, sub = jax.random.split(key)
            trainable, state, value = update(trainable, state, sub, *(d[idx] for d in data))
            losses.append(float(value))
            if (i + 1) % 100 == 0 or i + 1 == steps:
                print(
                    f"\r  {label}: step {i + 1}/{steps}  loss {value:.4g}  {time.monotonic() - began:.0f} s",
                    end="",
                )
        print()
        p = trainable | frozen
        return float(np.mean(losses[-max(1, steps // 10) :]))

    def vae_loss(q, k, obs):
        window = obs[:, : flow.W]
        mu, logvar = flow.forward_vae(jnp, q, window)
        z = mu + jnp.exp(0.5 * logvar) * jax.random.normal(k, mu.shape)
        recon = jnp.mean((flow.forward_decoder(jnp, q, z) - window) ** 2)
        kl = -0.5 * jnp.mean(jnp.sum(1.0 + logvar - mu**2 - jnp.exp(logvar), -1))
        return recon + KL_WEIGHT * kl

    def flow_loss(q, k, obs, label):
        window, history, proprio, reference = flow.split(obs)
        mu, _ = flow.forward_vae(jnp, q, window)
        context = flow.forward_encoder(jnp, q, history, proprio, reference, jax.lax.stop_gradient(mu))
        k1, k2 = jax.random.split(k)
        t = jax.random.uniform(k1, (obs.shape[0], 1))
        eps = jax.random.normal(k2, label.shape)
        a_t = (1.0 - t) * label + t * eps
        return jnp.mean((flow.forward_velocity(jnp, q, context, a_t, t) - (eps - label)) ** 2)

    def residual_loss(q, k, obs, label):
        window, history, proprio, reference = flow.split(obs)
        mu, _ = flow.forward_vae(jnp, q, window)
        context = flow.forward_encoder(jnp, q, history, proprio, reference, mu)
        a_flow = jax.lax.stop_gradient(flow.reverse_euler(jnp, q, context, jax.random.normal(k, label.shape)))
        delta = flow.forward_residual(jnp, q, jnp.concatenate([proprio, reference], -1), a_flow)
        c = flow.mp.RESIDUAL_CLIP
        target = jnp.clip((label - a_flow) / flow.mp.RESIDUAL_SCALE, -c, c)
        return jnp.mean((delta - target) ** 2)

    vae = ["vae0", "vae1", "vae_mu", "vae_logvar", "dec0", "dec1", "dec2"]
    encoder = ["embed", "pos_embed", "layer", "final_ln", "context", "vel0", "vel1", "vel2"]
    losses = {
        "vae": stage("vae", vae, vae_loss, plan.vae_steps, (x,)),
        "flow": stage("flow", encoder, flow_loss, plan.flow_steps, (x, y)),
        "residual": stage("residual", ["res0", "res1", "res2"], residual_loss, plan.residual_steps, (x, y)),
    }
    return {k: np.asarray(v, np.float32) for k, v in p.items()}, losses


def action_error(params: dict, stats: dict, x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> dict:
    """RMS error of a_flow and a_total to the labels on `x` (numpy, the runtime's computation)."""
    noise = rng.standard_normal(y.shape).astype(np.float32)
    a_flow, a_total = flow.act(np, params, flow.normalise(np, stats, x), noise)
    return {
        "flow_rms": float(np.sqrt(np.mean((a_flow - y) ** 2))),
        "total_rms": float(np.sqrt(np.mean((a_total - y) ** 2))),
    }


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = [row["round"] for row in rows]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
    for k in ("loss_vae", "loss_flow", "loss_residual"):
        ax[0].semilogy(r, [row[k] for row in rows], "o-", label=k[5:])
    ax[0].semilogy(r, [row["heldout_total_rms"] for row in rows], "s--", label="held-out action RMS")
    ax[0].set_title("training losses, held-out error")
    ax[0].legend()
    ax[1].plot(r, [row["eval_falls"] for row in rows], "o-", label="student alone")
    ax[1].plot(r, [row["collect_falls"] for row in rows], "s--", label="DAgger mixture")
    ax[1].set_title("falls (rollouts)")
    ax[1].legend()
    ax[2].plot(r, [1e3 * row["eval_joint_error"] for row in rows], "o-", label="library + generated")
    ax[2].plot(r, [1e3 * row["eval_library_joint_error"] for row in rows], "s--", label="library")
    ax[2].set_title("student alone: joint error to the clip (mrad)")
    ax[2].legend()
    for a in ax:
        a.set_xlabel("DAgger round")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _contract(folder: Path) -> dict:
    import onnx

    props = {q.key: q.value for q in onnx.load(str(folder / flow.FILES["flow_encoder"])).metadata_props}
    return json.loads(props[flow.mp.CONTRACT_KEY])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="policy folder (four graphs, train/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rounds", type=int, help="DAgger rounds (default: the plan's)")
    ap.add_argument("--resume", action="store_true", help="go on from the last finished round")
    ap.add_argument(
        "--smoke", action="store_true", help="a few seconds on tiny data (the training smoke test)"
    )
    args = ap.parse_args(argv)
    plan = Plan.smoke() if args.smoke else Plan()
    if args.rounds:
        plan = Plan(**(asdict(plan) | {"rounds": args.rounds}))
    work = args.out / "train"
    work.mkdir(parents=True, exist_ok=True)
    library = [(LIBRARY, c) for c in (LIBRARY_CLIPS[:2] if args.smoke else LIBRARY_CLIPS)]
    generated_folder = work / "generated"
    if not args.resume or not (generated_folder / "index.yaml").exists():
        print(
            f"data engine: {plan.generated} procedural clips (seed {plan.generated_seed}), "
            "validated by the teacher"
        )
        shutil.rmtree(generated_folder, ignore_errors=True)
        data_engine.make(generated_folder, plan.generated, plan.generated_seed, args.workers)
    names = [c["name"] for c in yaml.safe_load((generated_folder / "index.yaml").read_text())["clips"]]
    generated = [(str(generated_folder), n) for n in names]
    print(f"  {len(generated)} of {plan.generated} generated clips kept")
    check = library + generated[: plan.check_generated]
    rng = np.random.default_rng(args.seed)
    params, stats = flow.init(rng), flow.identity_statistics()
    rows: list[dict] = []
    first, elapsed = 0, 0.0
    best: rounds.Best | None = None
    if args.resume and (work / "checkpoint.npz").exists():
        params, ck, best, first, elapsed, rows = rounds.resume(work)
        stats = {k[2:]: ck[k] for k in ck.files if k.startswith("s_")}
        rng = np.random.default_rng([args.seed, first])
        print(f"resuming after round {first} ({elapsed / 60:.1f} min so far)")
    started = time.monotonic() - elapsed
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for r in range(first, plan.rounds):
            beta = plan.beta(r)
            print(
                f"round {r + 1}/{plan.rounds}: β = {beta:.2f}, "
                f"{plan.episodes_per_clip} rollouts × {len(library)} library clips, "
                f"{plan.generated_episodes} × {len(generated)} generated"
            )
            policy = work / f"round-{r}"
            flow.export(params, stats, policy)
            contract = _contract(policy)
            base = args.seed * 1_000_003 + r * 10_000
            jobs = [
                (c, base + 100 * i + k) for i in range(plan.episodes_per_clip) for k, c in enumerate(library)
            ]
            jobs += [
                (c, base + 5000 + 200 * i + k)
                for i in range(plan.generated_episodes)
                for k, c in enumerate(generated)
            ]
            results = collect(pool, policy, contract, jobs, beta, True)
            x = np.concatenate([e["obs"] for e in results])
            y = np.concatenate([e["actions"] for e in results])
            xs, ys = rounds.aggregate(work, r, x, y)
            if r == 0:
                stats = flow.statistics(xs)
            # A tenth of this round's rollouts held out to measure the action error.
            held = np.concatenate([e["obs"] for e in results[: max(1, len(results) // 10)]])
            held_y = np.concatenate([e["actions"] for e in results[: max(1, len(results) // 10)]])
            params, losses = train(params, stats, xs, ys, plan, rng)
            errors = action_error(params, stats, held, held_y, rng)
            flow.export(params, stats, work / "latest")
            evals = collect(
                pool, work / "latest", contract, [(c, 900_000 + k) for k, c in enumerate(check)], 0.0, False
            )
            row = {
                "round": r + 1,
                "beta": beta,
                "samples": int(len(xs)),
                **{f"loss_{k}": v for k, v in losses.items()},
                "heldout_flow_rms": errors["flow_rms"],
                "heldout_total_rms": errors["total_rms"],
                "collect_falls": int(sum(e["fell"] for e in results)),
                "collect_rollouts": len(results),
                "eval_falls": int(sum(e["fell"] for e in evals)),
                "eval_joint_error": float(np.nanmean([e["joint_error"] for e in evals])),
                "eval_library_joint_error": float(
                    np.nanmean([e["joint_error"] for e in evals[: len(library)]])
                ),
                "eval_fell": [e["clip"] for e in evals if e["fell"]],
                "wall_min": (time.monotonic() - started) / 60.0,
            }
            score = (row["eval_falls"], row["eval_joint_error"])
            stat_arrays = {f"s_{k}": v for k, v in stats.items()}
            best = rounds.end_round(work, rows, row, score, best, params, started, plot, **stat_arrays)
    provenance = {
        "teacher": "reference backend (launch_configs/sim_track.yaml)",
        "method": "DAgger; conditional flow matching (§3.1.2)",
        "seed": args.seed,
        "plan": asdict(plan),
        "clips": [c for _, c in library],
        "generated": {"asked": plan.generated, "seed": plan.generated_seed, "kept": len(generated)},
        "samples": rows[-1]["samples"] if rows else 0,
        "kept_round": best[1] if best else None,
        "wall_min": round((time.monotonic() - started) / 60.0, 1),
        "cpu": rounds.cpu(),
    }
    flow.export(
        best[2] if best else params,
        stats,
        args.out,
        provenance,
        "distilled by DAgger from the reference backend",
    )
    rounds.finish(args.out, work, provenance, rows)
    print(f"wrote {args.out} ({provenance['wall_min']} min); through the graph:")
    print(f"  target/release/abot eval tracking --backend flow --policy {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
