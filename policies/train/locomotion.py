"""Distils the locomotion student from the `gait` backend by DAgger, on the CPU.

    .venv/bin/python -m policies.train.locomotion                 # retrain policies/locomotion_student
    .venv/bin/python -m policies.train.locomotion --resume        # go on from the last finished round
    .venv/bin/python -m policies.train.locomotion --smoke --out /tmp/s   # seconds, tiny data

Round 0 is behaviour cloning: the teacher drives (β = 1) and the student's observation is recorded
with the teacher's action. Each later round the student drives at each decision tick with
probability 1 − β (β halves each round, down to 1/8), the teacher labels what the student visits,
the data are aggregated and the network is trained on all of it. Rollouts run in parallel worker
processes (one per core by default), each a seeded, domain-randomised episode of env.rollout; a
share of them walk straight under side shoves with the CoM shifted (Table 5's situation, harder).
The teacher runs with the student's PD on every leg and the bridge as the student's graphs run it
(student.KD, student.BRIDGE), so its commands are ones the student's targets can give. After
every round: a checkpoint (resumable), the student's own closed-loop checks (β = 0: the nominal
robot on any command, and shoved straight walks), a line of metrics.csv and the curves
(curves.png). The student with the fewest falls in its checks is exported with its contract and
provenance.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import env, rounds, student

DEFAULT_OUT = env.REPO / "policies" / "locomotion_student"


@dataclass(frozen=True)
class Plan:
    rounds: int = 10
    episodes: int = 48  # per round
    seconds: float = 20.0  # per episode
    steps: int = 3000  # gradient steps per round
    batch: int = 2048
    learning_rate: float = 1e-3
    eval_episodes: int = 12
    shoved_episodes: int = 16
    beta_decay: float = 0.5
    # β stops halving here: below it the student drove nearly all the time, the rollouts fell in
    # 42-45 of 48 and the student alone fell in 11 of 12 from then on (measured: README).
    beta_floor: float = 0.125

    @staticmethod
    def smoke() -> Plan:
        return Plan(
            rounds=2, episodes=2, seconds=3.0, steps=60, batch=256, eval_episodes=1, shoved_episodes=1
        )

    def beta(self, r: int) -> float:
        return 1.0 if r == 0 else max(self.beta_floor, self.beta_decay**r)


# What a rollout drives and suffers, by its kind (`_episode`). Collection: the general draw (any
# command, every randomisation, shoves from any side) and, for a third of the rollouts, the
# evaluation's situation (straight walks, the lateral CoM shift often at ±5 cm, full-force shoves
# from the side: Table 5's, harder). The teacher alone falls in many of them too: in 11 of 24 of the
# earlier draw (shoves up to 60 N), in 22 of 48 of this mix in round 1 (metrics.csv).
TRAIN = env.Randomization(push_n=45.0, com_edge=0.3)
SHOVED = env.Randomization(push_n=45.0, com_edge=0.7, push_lateral=True)
# The student's own checks, on seeds apart from training: the nominal robot on any command, and
# straight walks with Table 5's shifts and shoves (40 N from the side, the CoM at ±5 cm, 0-4 kg)
# at random instants and speeds, not its grid.
CHECK_SHOVED = env.Randomization(
    friction=(1.0, 1.0),
    com_offset_m=(0.0, 0.05, 0.0),
    motor_strength=(1.0, 1.0),
    latency_ticks=0,
    push_n=40.0,
    com_edge=1.0,
    push_lateral=True,
)
KINDS = {
    "train": (TRAIN, False, True),
    "shoved": (SHOVED, True, True),
    "check": (env.Randomization.none(), False, False),
    "check_shoved": (CHECK_SHOVED, True, False),
}


def _episode(job: tuple) -> dict:
    policy, contract, seed, seconds, beta, kind = job
    randomization, straight, collecting = KINDS[kind]
    commands = env.straight_commands(np.random.default_rng([seed, 1]), seconds, 1.5) if straight else None
    # Collection with the teacher stepping in; the student's checks without.
    ep = env.rollout(
        Path(policy), contract, seed, seconds, beta, randomization, commands, intervene=collecting
    )
    err = np.abs(np.array(ep.commanded) - np.array(ep.measured)) if ep.commanded else np.zeros((0, 3))
    return {
        "obs": np.array(ep.obs, np.float32).reshape(-1, student.OBS),
        "actions": np.array(ep.actions, np.float32).reshape(-1, student.ACTIONS),
        "fell": ep.fell,
        "seconds": ep.seconds,
        "velocity_error": err.mean(0).tolist() if len(err) else [0.0, 0.0, 0.0],
    }


def collect(pool, policy: Path, contract: dict, jobs: list[tuple[int, str]], seconds: float, beta: float):
    """The rollouts `jobs` (seed, kind) of `policy` with the teacher's share `beta`."""
    jobs = [(str(policy), contract, seed, seconds, beta, kind) for seed, kind in jobs]
    out = []
    for i, result in enumerate(pool.imap(_episode, jobs)):
        out.append(result)
        falls = sum(r["fell"] for r in out)
        bar = "#" * (20 * (i + 1) // len(jobs))
        print(f"\r  rollouts [{bar:<20}] {i + 1}/{len(jobs)}  falls {falls}", end="", flush=True)
    print()
    return out


def train(
    params: dict, x: np.ndarray, y: np.ndarray, plan: Plan, rng: np.random.Generator
) -> tuple[dict, float]:
    """`plan.steps` Adam steps of MSE on (x, y) from `params`; returns the new params and the loss
    of the last 10 % of the steps."""
    import jax
    import jax.numpy as jnp
    import optax

    trainable = {k: jnp.asarray(v) for k, v in params.items() if k[0] in "wb"}
    mean, std = jnp.asarray(params["mean"]), jnp.asarray(params["std"])
    n_layers = student.layers(params)

    def predict(p, obs):
        h = (obs - mean) / std
        for i in range(n_layers):
            h = h @ p[f"w{i}"] + p[f"b{i}"]
            if i < n_layers - 1:
                h = jax.nn.elu(h)
        return h

    def loss(p, obs, act):
        return jnp.mean((predict(p, obs) - act) ** 2)

    opt = optax.adam(optax.cosine_decay_schedule(plan.learning_rate, plan.steps, alpha=0.1))
    state = opt.init(trainable)

    @jax.jit
    def update(p, s, obs, act):
        value, grads = jax.value_and_grad(loss)(p, obs, act)
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, value

    losses = []
    for _ in range(plan.steps):
        idx = rng.integers(0, len(x), plan.batch)
        trainable, state, value = update(trainable, state, x[idx], y[idx])
        losses.append(float(value))
    out = dict(params)
    out.update({k: np.asarray(v, np.float32) for k, v in trainable.items()})
    return out, losses


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = [row["round"] for row in rows]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
    ax[0].semilogy(r, [row["loss"] for row in rows], "o-")
    ax[0].set_title("training loss (MSE, action units²)")
    ax[1].plot(r, [row["eval_fall_rate"] for row in rows], "o-", label="student alone")
    ax[1].plot(r, [row.get("shoved_fall_rate", 0.0) for row in rows], "^-", label="alone, shoved")
    ax[1].plot(r, [row["collect_fall_rate"] for row in rows], "s--", label="DAgger mixture")
    ax[1].set_title("falls per rollout")
    ax[1].legend()
    ax[2].plot(r, [row["eval_vx_error"] for row in rows], "o-", label="v_x")
    ax[2].plot(r, [row["eval_vy_error"] for row in rows], "s-", label="v_y")
    ax[2].set_title("student: |command − velocity| (m/s)")
    ax[2].legend()
    for a in ax:
        a.set_xlabel("DAgger round")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="policy folder (policy.onnx, train/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rounds", type=int, help="DAgger rounds (default: the plan's)")
    ap.add_argument("--episodes", type=int, help="rollouts per round")
    ap.add_argument("--resume", action="store_true", help="go on from the last finished round")
    ap.add_argument(
        "--smoke", action="store_true", help="a few seconds on tiny data (the training smoke test)"
    )
    args = ap.parse_args(argv)
    plan = Plan.smoke() if args.smoke else Plan()
    if args.rounds is not None or args.episodes is not None:
        plan = Plan(
            **(asdict(plan) | {k: v for k, v in (("rounds", args.rounds), ("episodes", args.episodes)) if v})
        )
    work = args.out / "train"
    work.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    rows: list[dict] = []
    first = 0
    params = student.init(rng)
    best: rounds.Best | None = None
    elapsed = 0.0
    if args.resume and (work / "checkpoint.npz").exists():
        params, _, best, first, elapsed, rows = rounds.resume(work)
        rng = np.random.default_rng([args.seed, first])
        print(f"resuming after round {first} ({elapsed / 60:.1f} min so far)")
    contract = student.contract()
    started = time.monotonic() - elapsed
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for r in range(first, plan.rounds):
            beta = plan.beta(r)
            print(
                f"round {r + 1}/{plan.rounds}: β = {beta:.3f}, "
                f"{plan.episodes} rollouts of {plan.seconds:.0f} s"
            )
            policy = work / f"round-{r}.onnx"
            student.export(params, policy)
            jobs = [
                (args.seed * 1_000_003 + r * 10_000 + i, "shoved" if i % 3 == 2 else "train")
                for i in range(plan.episodes)
            ]
            results = collect(pool, policy, contract, jobs, plan.seconds, beta)
            x = np.concatenate([e["obs"] for e in results])
            y = np.concatenate([e["actions"] for e in results])
            xs, ys = rounds.aggregate(work, r, x, y)
            if r == 0:
                params["mean"] = xs.mean(0).astype(np.float32)
                params["std"] = np.maximum(xs.std(0), 1e-2).astype(np.float32)
            params, losses = train(params, xs, ys, plan, rng)
            loss = float(np.mean(losses[-max(1, len(losses) // 10) :]))
            student.export(params, work / "latest.onnx")
            checks = [(900_000 + i, "check") for i in range(plan.eval_episodes)]
            checks += [(950_000 + i, "check_shoved") for i in range(plan.shoved_episodes)]
            evals = collect(pool, work / "latest.onnx", contract, checks, plan.seconds, 0.0)
            evals, shoved = evals[: plan.eval_episodes], evals[plan.eval_episodes :]
            verr = np.mean([e["velocity_error"] for e in evals], axis=0)
            row = {
                "round": r + 1,
                "beta": beta,
                "samples": int(len(xs)),
                "loss": loss,
                "collect_fall_rate": float(np.mean([e["fell"] for e in results])),
                "eval_fall_rate": float(np.mean([e["fell"] for e in evals])),
                "shoved_fall_rate": float(np.mean([e["fell"] for e in shoved])) if shoved else 0.0,
                "eval_vx_error": float(verr[0]),
                "eval_vy_error": float(verr[1]),
                "eval_yaw_error": float(verr[2]),
                "wall_min": (time.monotonic() - started) / 60.0,
            }
            # The student kept is the best on its own checks: fewest falls in both, then the least
            # velocity error (the checks' seeds are not training seeds).
            score = (sum(e["fell"] for e in evals + shoved), row["eval_vx_error"] + row["eval_vy_error"])
            best = rounds.end_round(work, rows, row, score, best, params, started, plot)
    provenance = {
        "teacher": "gait backend (launch_configs/sim.yaml)",
        "teacher_parameters": env.teacher_gains(contract),
        "bridge_parameters": student.BRIDGE,
        "method": "DAgger",
        "seed": args.seed,
        "plan": asdict(plan),
        "samples": rows[-1]["samples"] if rows else 0,
        "kept_round": best[1] if best else None,
        "wall_min": round((time.monotonic() - started) / 60.0, 1),
        "cpu": rounds.cpu(),
    }
    student.export(best[2] if best else params, args.out / "policy.onnx", provenance)
    rounds.finish(args.out, work, provenance, rows)
    print(f"wrote {args.out / 'policy.onnx'} ({provenance['wall_min']} min); through the graph:")
    print(f"  target/release/abot eval locomotion --backend onnx --policy {args.out / 'policy.onnx'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
