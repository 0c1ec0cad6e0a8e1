"""Table 5's grid (report §5.3.1) in the training rollouts, without DDS: how the situation the
locomotion student is graded in plays in the rollouts it is trained in.

    .venv/bin/python -m policies.train.table5                     # the shipped student
    .venv/bin/python -m policies.train.table5 --latency 1         # one motor tick more delay
    .venv/bin/python -m policies.train.table5 --teacher           # the teacher, at the student's PD
    .venv/bin/python -m policies.train.table5 --teacher --own-gains --rate-factor 0.8   # the gait as deployed

A development check, not the evaluation: that is `abot eval locomotion --backend onnx`, through the
graph. The grid and the shove mirror `tables()` in nodes/abot/src/eval.rs (speeds 0.3 and 0.6 m/s,
payload 0/2/4 kg, lateral CoM −5/0/+5 cm, 40 N to the left for 0.2 s five seconds into the walk,
graded for ten); keep them in step. A run counts as a fall where the graph's would: the arbiter's
tilt guard in `locomotion` (launch_configs/behavior_graph.yaml), or the evaluation's fall.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, default=SHIPPED_POLICY)
    ap.add_argument("--teacher", action="store_true", help="the teacher drives (β = 1), not the student")
    ap.add_argument("--own-gains", action="store_true", help="the teacher with its own PD (as deployed)")
    ap.add_argument("--latency", type=int, default=0, help="motor ticks of extra command delay")
    ap.add_argument(
        "--rate-factor",
        type=float,
        help=f"the bridge's target_rate_factor (default: training's, {student.BRIDGE})",
    )
    ap.add_argument(
        "--push-after",
        type=float,
        default=PUSH_AFTER_S,
        help="seconds from the walk command to the shove (another phase of the trot)",
    )
    args = ap.parse_args(argv)
    contract = student.load_contract(args.policy)
    bridge = student.BRIDGE if args.rate_factor is None else {"target_rate_factor": args.rate_factor}
    # Nothing drawn: the nominal robot, and the delay fixed at `--latency`.
    randomization = dataclasses.replace(
        env.Randomization.none(), latency_min_ticks=args.latency, latency_ticks=args.latency
    )
    seconds = WALK_S + args.push_after + (GRADED_S - PUSH_AFTER_S)  # graded as long after the shove
    guard = tilt_guard_rad()
    who = "teacher" if args.teacher else f"student {args.policy}"
    print(
        f"Table 5's grid in the training rollouts: {who}, latency {args.latency}, bridge {bridge}, "
        f"shove {args.push_after:.2f} s into the walk"
    )
    falls, started = 0, time.monotonic()
    for v in SPEEDS:
        for payload in PAYLOADS_KG:
            for com in COM_Y_M:
                ep = env.rollout(
                    args.policy,
                    contract,
                    0,
                    seconds,
                    1.0 if args.teacher else 0.0,
                    randomization,
                    [(WALK_S, np.array([v, 0.0, 0.0]))],
                    intervene=False,
                    sim_config=scenario(payload, com, args.push_after),
                    teacher_overrides={} if args.own_gains else None,
                    bridge_overrides=bridge,
                )
                fell = ep.fell or ep.max_tilt_rad > guard
                falls += fell
                print(
                    f"  v {v:.1f} m/s  payload {payload:.0f} kg  CoM {com * 100:+.0f} cm  "
                    f"worst tilt {math.degrees(ep.max_tilt_rad):5.1f}°  {'FALL' if fell else 'ok'}",
                    flush=True,
                )
    n = len(SPEEDS) * len(PAYLOADS_KG) * len(COM_Y_M)
    print(f"falls {falls} of {n} ({time.monotonic() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
