"""``python -m mujoco_sim --params FILE [--snapshot FILE.png]``"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from .model import ModelConfig
from .params import NodeParams, ParamError, load, parse
from .sim import Sim, SimConfig

log = logging.getLogger("mujoco_sim")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="mujoco_sim", description="MuJoCo simulator node for Tutu")
    p.add_argument("--params", help="node parameter YAML written by the launcher (defaults if left out)")
    p.add_argument("--snapshot", metavar="FILE.png", help="render the boot state to FILE.png and exit")
    return p.parse_args(argv)


def make_sim(params: NodeParams) -> Sim:
    """The core Sim for these params; joint or foot names the model lacks are a ParamError."""
    cfg = SimConfig(
        robot_joint_order=list(params.robot_joint_order),
        foot_names=list(params.foot_names),
        # The firmware watchdog runs on sim ticks; only in realtime do those track the wall clock.
        watchdog_s=params.watchdog_s if params.mode == "realtime" else None,
        damping_kd=params.damping_kd,
        model=ModelConfig(urdf=Path(params.urdf), feet=tuple(params.foot_names)),
    )
    try:
        return Sim(cfg)
    except KeyError as exc:
        raise ParamError(f"parameter params.robot_joint_order / params.foot_names: {exc.args[0]}") from exc
    except ValueError as exc:  # MuJoCo cannot read or compile the URDF
        raise ParamError(f"parameter params.urdf: {exc}") from exc


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(name)s] %(levelname)s %(message)s", stream=sys.stderr)
    try:
        params = load(args.params) if args.params else parse({})
        sim = make_sim(params)
    except ParamError as exc:
        log.error("%s", exc)
        return 2
    if args.snapshot:
        from .render import snapshot  # needs an OpenGL context: only load it when asked

        snapshot(sim, args.snapshot)
        log.info("wrote %s", args.snapshot)
        return 0
    from .node import SimNode  # creates DDS entities: not needed for --snapshot

    node = SimNode(params, sim)

    def request_stop(*_: object) -> None:
        node.stop = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    log.info("%s: %s mode, %d joints in robot order", params.name, params.mode, len(params.robot_joint_order))
    node.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
