"""``python -m mujoco_sim --params FILE [--snapshot FILE.png]``"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from .model import ModelConfig
from .params import NodeParams, ParamError, load, parse
from .person import add_person
from .sim import PROFILE, Sim, SimConfig
from .terrain import com_offset_step, friction_step, payload_step, scene_step

log = logging.getLogger("mujoco_sim")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="mujoco_sim", description="MuJoCo simulator node for Tutu")
    p.add_argument("--params", help="node parameter YAML written by the launcher (defaults if left out)")
    p.add_argument("--snapshot", metavar="FILE.png", help="render the boot state to FILE.png and exit")
    p.add_argument(
        "--video",
        metavar="OUT",
        help="record a passive run (pushes act): OUT.mp4 via ffmpeg on PATH, else PNG frames in OUT_frames/",
    )
    p.add_argument("--video-seconds", type=float, default=3.0, metavar="S", help="sim seconds to record (3)")
    p.add_argument("--video-fps", type=int, default=25, metavar="N", help="frames per sim second (25)")
    p.add_argument(
        "--camera",
        choices=("track", "wide"),
        help="track: close on the base; wide: robot and terrain (default: by scene)",
    )
    return p.parse_args(argv)


def model_steps(params: NodeParams) -> tuple:
    """Scene and disturbance steps for ModelConfig.extra_steps; none at all for the defaults, so
    the default model is exactly the tuned flat one."""
    steps = []
    scene = scene_step(params.scene, params.scene_level, params.scene_seed)
    if scene is not None:
        steps.append(scene)
    if params.friction is not None:
        steps.append(friction_step(params.friction))  # after the scene: covers its geoms too
    if params.payload_kg > 0:
        steps.append(payload_step(params.payload_kg))
    if any(params.com_offset):
        steps.append(com_offset_step(tuple(params.com_offset)))
    if params.person is not None:
        person = params.person
        steps.append(lambda spec: add_person(spec, person))
    return tuple(steps)


def make_sim(params: NodeParams) -> Sim:
    """The core Sim for these params; joint or foot names the model lacks are a ParamError."""
    cfg = SimConfig(
        robot_joint_order=list(params.robot_joint_order),
        foot_names=list(params.foot_names),
        # The firmware watchdog runs on sim ticks; only in realtime do those track the wall clock.
        watchdog_s=params.watchdog_s if params.mode == "realtime" else None,
        damping_kd=params.damping_kd,
        model=ModelConfig(
            urdf=Path(params.urdf), feet=tuple(params.foot_names), extra_steps=model_steps(params)
        ),
        pushes=params.pushes,
        person=params.person,
        lidar=params.lidar,
        grading_from_s=params.grading_from_s if params.grading_out is not None else None,
        boot_at=(params.boot_at[0], params.boot_at[1], params.boot_at[2]),
    )
    if params.lidar.enabled and PROFILE.lidar is None:
        raise ParamError(f"parameter params.lidar.enabled: {PROFILE.path} has no `lidar` section")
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
    kind = args.camera or ("track" if params.scene == "flat" else "wide")
    if args.snapshot or args.video:
        from . import render  # needs an OpenGL context: only load it when asked

        if args.snapshot:
            render.snapshot(sim, args.snapshot, kind)
            log.info("wrote %s", args.snapshot)
        if args.video:
            if not (args.video_seconds > 0 and args.video_fps > 0):
                log.error("--video-seconds and --video-fps must be > 0")
                return 2
            out = render.video(sim, args.video, args.video_seconds, args.video_fps, kind)
            log.info("wrote %s", out)
        return 0
    from .node import SimNode  # creates DDS entities: not needed for --snapshot

    try:
        node = SimNode(params, sim)
    except RuntimeError as exc:
        log.error("%s", exc)
        return 2

    def request_stop(*_: object) -> None:
        node.stop = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    log.info("%s: %s mode, %d joints in robot order", params.name, params.mode, len(params.robot_joint_order))
    node.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
