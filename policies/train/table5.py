"""Table 5's grid (report §5.3.1) in the training rollouts, without DDS: how the situation the
locomotion student is graded in plays in the rollouts it is trained in.

    .venv/bin/python -m policies.train.table5                     # the shipped student
    .venv/bin/python -m policies.train.table5 --latency 1         # one motor tick more delay
    .venv/bin/python -m policies.train.table5 --teacher           # the teacher as trained (env.teacher_gains)
    .venv/bin/python -m policies.train.table5 --teacher --own-gains --rate-factor 0.8   # the gait as deployed
    .venv/bin/python -m policies.train.table5 --latency 0 1 2 --push-after 5.0 5.1 5.2 5.3  # 216 runs, ~3 min
    .venv/bin/python -m policies.train.table5 --teacher --teacher-set raibert_gain=0.15  # deployed step

The shove's moment in the trot (0.4 s a cycle) and a tick of delay decide at the grid's heavy
corners, so a margin shows over several of each (`--push-after`, `--latency`), not in one grid.

A development check, not the evaluation: that is `abot eval locomotion --backend onnx`, through the
graph. The grid and the shove mirror `tables()` in nodes/abot/src/eval.rs (speeds 0.3 and 0.6 m/s,
payload 0/2/4 kg, lateral CoM −5/0/+5 cm, 40 N to the left for 0.2 s five seconds into the walk,
graded for ten); keep them in step. A run counts as a fall where the graph's would: the arbiter's
tilt guard in `locomotion` (launch_configs/behavior_graph.yaml), or the evaluation's fall.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import multiprocessing
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from . import env, student

SPEEDS = (0.3, 0.6)
PAYLOADS_KG = (0.0, 2.0, 4.0)
COM_Y_M = (-0.05, 0.0, 0.05)
PUSH_N, PUSH_S = 40.0, 0.2
WALK_S = 1.5  # the rollouts' first command (env.rollout)
PUSH_AFTER_S, GRADED_S = 5.0, 10.0  # eval.rs: walk at 4 s, push at 9 s, end at 14 s
SHIPPED_POLICY = env.REPO / "policies/locomotion_student/policy.onnx"


@functools.cache
def tilt_guard_rad() -> float:
    graph = yaml.safe_load((env.REPO / "launch_configs/behavior_graph.yaml").read_text())
    return math.radians(graph["states"]["locomotion"]["max_tilt_deg"])


def scenario(payload_kg: float, com_y: float, push_after_s: float = PUSH_AFTER_S) -> env.SimConfig:
    """The model and scripted shove of one run of the grid, built by the sim node's own
    `model_steps` from the parameters the evaluation sets (`payload_kg`, `com_offset`, `pushes`)."""
    from mujoco_sim.__main__ import model_steps  # on the path env set up
    from mujoco_sim.params import NodeParams
    from mujoco_sim.sim import Push

    steps = model_steps(NodeParams(payload_kg=payload_kg, com_offset=[0.0, com_y, 0.0]))
    push = Push(WALK_S + push_after_s, (0.0, PUSH_N, 0.0), PUSH_S)
    return env.SimConfig(model=env.ModelConfig(extra_steps=steps), pushes=(push,))


@dataclasses.dataclass(frozen=True)
class Run:
    """One run of the grid: who drives, with what delay, and when the shove comes."""

    policy: str
    contract: dict
    teacher: bool
    teacher_overrides: dict | None
    bridge: dict
    latency: int
    push_after_s: float
    speed: float
    payload_kg: float
    com_y: float


def play(run: Run) -> tuple[bool, float]:
    """Whether `run` fell (as the graph grades it) and its worst tilt (rad)."""
    # Nothing drawn: the nominal robot, and the delay fixed at `latency`.
    randomization = dataclasses.replace(
        env.Randomization.none(), latency_min_ticks=run.latency, latency_ticks=run.latency
    )
    seconds = WALK_S + run.push_after_s + (GRADED_S - PUSH_AFTER_S)  # graded as long after the shove
    ep = env.rollout(
        Path(run.policy),
        run.contract,
        0,
        seconds,
        1.0 if run.teacher else 0.0,
        randomization,
        [(WALK_S, np.array([run.speed, 0.0, 0.0]))],
        intervene=False,
        sim_config=scenario(run.payload_kg, run.com_y, run.push_after_s),
        teacher_overrides=run.teacher_overrides,
        bridge_overrides=run.bridge,
    )
    return ep.fell or ep.max_tilt_rad > tilt_guard_rad(), ep.max_tilt_rad


def teacher_parameters(contract: dict, own_gains: bool, settings: list[str]) -> dict | None:
    """The teacher's overrides: training's (env.teacher_gains) or none (as deployed), then
    `key=value` settings of the runner's parameters on top."""
    if not settings:
        return {} if own_gains else None
    out = {} if own_gains else env.teacher_gains(contract)
    for setting in settings:
        key, _, value = setting.partition("=")
        if not value:
            raise SystemExit(f"--teacher-set {setting!r}: expected key=value")
        out[key] = yaml.safe_load(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, default=SHIPPED_POLICY)
    ap.add_argument("--teacher", action="store_true", help="the teacher drives (β = 1), not the student")
    ap.add_argument("--own-gains", action="store_true", help="the teacher with its own PD (as deployed)")
    ap.add_argument(
        "--teacher-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a runner parameter of the teacher's (e.g. raibert_gain=0.15), on top of the above",
    )
    ap.add_argument(
        "--latency", type=int, nargs="+", default=[0], help="motor ticks of extra command delay (each)"
    )
    ap.add_argument(
        "--rate-factor",
        type=float,
        help=f"the bridge's target_rate_factor (default: training's, {student.BRIDGE})",
    )
    ap.add_argument(
        "--push-after",
        type=float,
        nargs="+",
        default=[PUSH_AFTER_S],
        help="seconds from the walk command to the shove (each: other moments of the trot)",
    )
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    contract = student.load_contract(args.policy)
    bridge = student.BRIDGE if args.rate_factor is None else {"target_rate_factor": args.rate_factor}
    overrides = teacher_parameters(contract, args.own_gains, args.teacher_set)
    who = "teacher" if args.teacher else f"student {args.policy}"
    print(
        f"Table 5's grid in the training rollouts: {who}, latency {args.latency}, bridge {bridge}, "
        f"shove {args.push_after} s into the walk"
        + (f", teacher {overrides}" if args.teacher and overrides is not None else "")
    )
    runs = [
        Run(str(args.policy), contract, args.teacher, overrides, bridge, latency, push_after, v, payload, com)
        for latency in args.latency
        for push_after in args.push_after
        for v in SPEEDS
        for payload in PAYLOADS_KG
        for com in COM_Y_M
    ]
    started, falls, tilts = time.monotonic(), 0, []
    with multiprocessing.Pool(args.workers) as pool:
        for run, (fell, tilt) in zip(runs, pool.imap(play, runs), strict=True):
            falls += fell
            tilts.append(math.degrees(tilt))
            print(
                f"  latency {run.latency}  shove {run.push_after_s:.2f} s  v {run.speed:.1f} m/s  "
                f"payload {run.payload_kg:.0f} kg  CoM {run.com_y * 100:+.0f} cm  "
                f"worst tilt {tilts[-1]:5.1f}°  {'FALL' if fell else 'ok'}",
                flush=True,
            )
    print(
        f"falls {falls} of {len(runs)}; worst tilt mean {np.mean(tilts):.1f}°, P90 "
        f"{np.percentile(tilts, 90):.1f}° ({time.monotonic() - started:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
