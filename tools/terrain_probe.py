"""The `gait` runner on a terrain scene through the node cores (abot_py), for tuning its stepping.

A development probe, not an evaluation (that is `abot eval terrain`, the whole graph): the sim core,
the bridge's, the runner's and the LiDAR memory's cores in one loop, in lockstep without DDS, so a
change to the stepping can be tried in seconds. The runner's height maps come from the sim's LiDAR
through the memory's core, placed by the runner's own odometry as in the graph (`--map lidar`), or
are the scene's true heights around the robot in that odometry frame, at the memory's resolution
(`--map truth`: what perception at its best would give). What it prints is read off the sim's
ground truth: every touchdown (foot, where, on which height), and the outcome.

    .venv/bin/python tools/terrain_probe.py --scene stairs_up --level 0 [--set PARAM=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO / "nodes" / "mujoco_sim"), str(REPO / "msgs" / "python")]

import abot_py  # noqa: E402  (the bindings: tools/build-bindings.sh)
import mujoco  # noqa: E402
from mujoco_sim.lidar import LidarConfig  # noqa: E402
from mujoco_sim.model import ModelConfig  # noqa: E402
from mujoco_sim.sim import PROFILE, TICK_S, Sim, SimConfig  # noqa: E402
from mujoco_sim.terrain import goal_x, scene_step  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402

HeightMap = msgs.get("abot_msgs/HeightMap")
BehaviorState = msgs.get("abot_msgs/BehaviorState")
LowCmd = msgs.get("abot_msgs/LowCmd")
JointTargets = msgs.get("abot_msgs/JointTargets")
LAUNCH = "launch_configs/sim_terrain.yaml"
TICKS_PER_DECISION = round(PROFILE.motor_hz / PROFILE.decision_hz)
TICK_NS = round(TICK_S * 1e9)
# The LiDAR memory's defaults (lidar_memory MemoryConfig): cell size and extent around the robot.
RESOLUTION_M, X_M, Y_M = 0.05, (-1.0, 1.6), (-0.8, 0.8)
MAP_EVERY_TICKS = 20  # 10 Hz, the LiDAR's rate
CONTACT_N = 5.0


def yaw_of(w: float, x: float, y: float, z: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def world_from_odom(sim: Sim, odom: tuple) -> tuple[float, float, np.ndarray]:
    """world <- the runner's odometry frame, from its estimate and the truth (the frame the
    memory's scans are placed in): the cosine and sine of the yaw between them and the translation."""
    gt = sim.ground_truth()
    ex, ey, ez, qw, qx, qy, qz = odom
    turn = yaw_of(*gt.quat_wxyz) - yaw_of(qw, qx, qy, qz)  # world yaw - odom yaw
    c, s = math.cos(turn), math.sin(turn)
    return c, s, gt.pos - np.array([c * ex - s * ey, s * ex + c * ey, ez])


def true_height_map(sim: Sim, odom: tuple, stamp_ns: int) -> bytes:
    """The true heights around the robot, in the runner's odometry frame."""
    truth = sim.truth
    ex, ey = odom[0], odom[1]
    c, s, t = world_from_odom(sim, odom)
    nx, ny = round((X_M[1] - X_M[0]) / RESOLUTION_M), round((Y_M[1] - Y_M[0]) / RESOLUTION_M)
    cx, cy = ex + sum(X_M) / 2, ey + sum(Y_M) / 2
    elevation = np.full((ny, nx), np.nan, dtype=np.float32)
    for j in range(ny):
        for i in range(nx):
            ox = cx + (i + 0.5) * RESOLUTION_M - nx * RESOLUTION_M / 2
            oy = cy + (j + 0.5) * RESOLUTION_M - ny * RESOLUTION_M / 2
            best = np.nan
            for dx in (-0.25, 0.25):
                for dy in (-0.25, 0.25):
                    px, py = ox + dx * RESOLUTION_M, oy + dy * RESOLUTION_M
                    wx, wy = c * px - s * py + t[0], s * px + c * py + t[1]
                    ti = int((wx - truth.x0) / truth.resolution)
                    tj = int((wy - truth.y0) / truth.resolution)
                    if 0 <= ti < truth.nx and 0 <= tj < truth.ny:
                        h = float(truth.elevation[tj, ti])
                        best = h if np.isnan(best) else max(best, h)
            elevation[j, i] = best - t[2]
    msg = HeightMap()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = "odom"
    msg.pose.position.x, msg.pose.position.y = cx, cy
    msg.pose.orientation.w = 1.0
    msg.resolution, msg.size_x, msg.size_y = RESOLUTION_M, nx, ny
    msg.elevation = [float(v) for v in elevation.ravel()]
    msg.frames = 8
    msg.ego_motion = True
    return msg.serialize()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="stairs_up")
    ap.add_argument("--level", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=0.5, help="commanded v_x, m/s (the evaluation's)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument(
        "--start-x",
        type=float,
        default=0.0,
        help="the robot's start, m along x (another phase at each riser)",
    )
    ap.add_argument("--set", action="append", default=[], help="a runner parameter, PARAM=VALUE (YAML)")
    ap.add_argument(
        "--memory-set",
        action="append",
        default=[],
        help="a field of the LiDAR memory's `memory` parameter, KEY=VALUE (YAML), e.g. deskew=false",
    )
    ap.add_argument(
        "--delay-ticks",
        type=int,
        default=0,
        help="motor ticks the runner's targets take to reach the bridge (the graph's DDS hops)",
    )
    ap.add_argument(
        "--hand-over-s",
        type=float,
        default=None,
        help="the runner inactive (its zero command still driving the legs) until this sim time, then "
        "handed the robot as the arbiter does (take-over, commands held for the 0.5 s blend); walking "
        "starts then (default: active from the start, walking at 1 s)",
    )
    ap.add_argument("--quiet", action="store_true", help="only the outcome")
    ap.add_argument(
        "--map",
        choices=("lidar", "truth"),
        default="lidar",
        help="lidar: the sim's LiDAR through the memory's core, as in the graph; truth: the scene's "
        "true heights around the robot",
    )
    ap.add_argument(
        "--map-error",
        action="store_true",
        help="with --map lidar: each height map against the true heights (placed by the current odometry)",
    )
    ap.add_argument("--trace", default=None, help="FOOT:T0:T1: print that foot's planned and true position")
    args = ap.parse_args()
    import yaml

    overrides = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.set)}
    step = scene_step(args.scene, args.level, args.seed)
    lidar = args.map == "lidar"
    sim = Sim(
        SimConfig(
            model=ModelConfig(extra_steps=(step,) if step else ()),
            lidar=LidarConfig(enabled=lidar),
            grading_from_s=0.0,
        )
    )
    memory_set = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.memory_set)}
    memory_overrides = json.dumps({"memory": memory_set}) if memory_set else None
    memory = abot_py.Memory(LAUNCH, overrides=memory_overrides) if lidar else None
    errors: list = []
    sim.place("nominal")
    sim.data.qpos[0] += args.start_x
    mujoco.mj_forward(sim.model, sim.data)
    bridge = abot_py.Bridge(LAUNCH)
    runner = abot_py.Runner(LAUNCH, overrides=json.dumps(overrides))
    feet = [sim.model.body(f).id for f in PROFILE.foot_order]
    names = list(PROFILE.foot_order)
    goal = goal_x(args.scene, args.level)
    scratch = mujoco.MjData(sim.model)
    trace = None
    if args.trace:
        foot, t0, t1 = args.trace.split(":")
        trace = (foot, float(t0), float(t1))
    state, was_down, outcome = sim.lowstate(), [True] * 4, "timeout"
    in_flight: list = []  # (tick due, targets)
    walk_at = 1.0 if args.hand_over_s is None else args.hand_over_s
    active_from, blend_s = (0.0, 0.0) if args.hand_over_s is None else (args.hand_over_s, 0.5)
    for tick in range(round(args.seconds / TICK_S)):
        now, t = tick * TICK_NS, tick * TICK_S
        lowcmd, fresh = bridge.tick(now, state.serialize())
        if fresh is not None:
            runner.lowstate(fresh, now)
        pose = runner.odometry_pose()
        if memory is not None:
            # As the node does: the core holds a scan for the odometry of its whole sweep.
            placed = memory.place_held()
            for scan in sim.take_scans():
                points = scan.points.astype("<f4").tobytes()
                placed += memory.take_scan(scan.stamp_ns, PROFILE.lidar.link, points)
            for _, payload, refused in placed:
                if payload is None:
                    print(f"{t:6.2f} s scan refused: {refused}")
                    continue
                runner.height_map(payload)
                if args.map_error and pose is not None:
                    print(f"{t:6.2f} s map {map_error(sim, pose, HeightMap.deserialize(payload), errors)}")
        elif tick % MAP_EVERY_TICKS == 0 and pose is not None:
            runner.height_map(true_height_map(sim, pose, now))
        if tick % TICKS_PER_DECISION == 0:
            if memory is not None and pose is not None:
                memory.odometry(t, pose)  # /odom, published by the runner at its rate
            active = t >= active_from
            runner.behavior(
                BehaviorState(
                    state="walk" if active else "stand",
                    active_runner="locomotion" if active else "",
                    time_in_state=t - active_from if active else t,
                    blend_s=blend_s,
                ).serialize()
            )
            if t >= walk_at:
                runner.cmd_vel(args.speed, 0.0, 0.0, now)
            targets = runner.step(now)
            if targets is None:
                print(f"{t:6.2f} s no targets: {runner.last_error}")
            else:
                in_flight.append((tick + args.delay_ticks, targets))
                if trace is not None and trace[1] <= t <= trace[2]:
                    k = names.index(trace[0])
                    planned = planned_foot(sim, scratch, JointTargets.deserialize(targets), feet[k])
                    p = sim.data.xpos[feet[k]]
                    print(
                        f"{t:6.2f} s {trace[0]} planned x {planned[0]:.3f} z {planned[2]:.3f}"
                        f"   true x {p[0]:.3f} z {p[2]:.3f}"
                        f"   force {state.foot_force[k]:5.1f}"
                    )
        while in_flight and in_flight[0][0] <= tick:
            bridge.command(in_flight.pop(0)[1], now)
        state = sim.step_tick(LowCmd.deserialize(lowcmd))
        gt = sim.ground_truth()
        forces = [state.foot_force[k] for k in range(4)]
        for k in range(4):
            down = forces[k] > CONTACT_N
            if down and not was_down[k] and not args.quiet:
                p = sim.data.xpos[feet[k]]
                ground = sim.truth.elevation[
                    int((p[1] - sim.truth.y0) / sim.truth.resolution),
                    int((p[0] - sim.truth.x0) / sim.truth.resolution),
                ]
                odom = runner.odometry_pose()
                print(
                    f"{t:6.2f} s {names[k]:8s} down at x {p[0]:6.3f} y {p[1]:+.3f} z {p[2]:.3f}"
                    f" (ground {ground:.2f})"
                    f"   base x {gt.pos[0]:.3f} z {gt.pos[2]:.3f} pitch {math.degrees(pitch_of(gt)):+5.1f}"
                    f"   odometry x - true x {odom[0] - gt.pos[0]:+.3f}, z {odom[2] - gt.pos[2]:+.3f}"
                )
            was_down[k] = down
        if gt.tilt_rad() > math.radians(45.0):
            outcome = f"fell at base x {gt.pos[0]:.2f} m, {t:.2f} s"
            break
        if gt.pos[0] > goal:
            outcome = f"reached the goal x {goal:.2f} m in {t - walk_at:.1f} s of walking"
            break
    if errors:
        a = np.abs(errors)
        print(
            f"height maps, cells under and ahead of the robot off an edge: {len(a)},"
            f" error mean {a.mean() * 1e3:.1f} mm, P90 {np.percentile(a, 90) * 1e3:.1f} mm,"
            f" over 3 cm {np.mean(a > 0.03) * 100:.1f} %"
        )
    summary = sim.grader.summary()
    print(
        f"{args.scene} L{args.level}: {outcome}; touchdowns {summary['touchdowns']}, "
        f"unsafe {summary['unsafe_footholds']}, bad impulse {summary['bad_impulse_ns']:.1f} N s"
    )
    return 0 if outcome.startswith("reached") else 1


def map_error(sim: Sim, odom: tuple, msg, errors: list) -> str:
    """A height map's cells under and ahead of the robot against the true heights: the signed mean,
    the mean and P90 of the error's size, and the share over 3 cm; cells on a true edge (their
    footprint spanning over 2 cm of height) apart; the plain cells' errors are added to `errors`."""
    truth = sim.truth
    c, s, t = world_from_odom(sim, odom)
    o = msg.pose.orientation
    yaw = yaw_of(o.w, o.x, o.y, o.z)
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    r, nx, ny = msg.resolution, msg.size_x, msg.size_y
    elevation = np.asarray(msg.elevation, dtype=np.float64).reshape(ny, nx)
    plain, edge, unseen, cells = [], [], [0, 0, 0], [0, 0, 0]
    for j in range(ny):
        ly = (j + 0.5) * r - ny * r / 2
        for i in range(nx):
            lx = (i + 0.5) * r - nx * r / 2
            hx = lx + nx * r / 2 + X_M[0]  # ahead of the base
            if not (-0.5 <= hx <= 0.9 and abs(ly + ny * r / 2 + Y_M[0]) <= 0.3):
                continue
            zone = 0 if hx < -0.1 else 1 if hx < 0.3 else 2
            cells[zone] += 1
            if np.isnan(elevation[j, i]):
                unseen[zone] += 1
                continue
            px, py = msg.pose.position.x + cy_ * lx - sy_ * ly, msg.pose.position.y + sy_ * lx + cy_ * ly
            heights = []
            for dx in (-0.45, 0.0, 0.45):
                for dy in (-0.45, 0.0, 0.45):
                    qx_, qy_ = px + dx * r, py + dy * r
                    wx, wy = c * qx_ - s * qy_ + t[0], s * qx_ + c * qy_ + t[1]
                    ti, tj = int((wx - truth.x0) / truth.resolution), int((wy - truth.y0) / truth.resolution)
                    if 0 <= ti < truth.nx and 0 <= tj < truth.ny:
                        heights.append(float(truth.elevation[tj, ti]))
            if heights:
                (edge if max(heights) - min(heights) > 0.02 else plain).append(
                    elevation[j, i] - (max(heights) - t[2])
                )

    def stats(e: list) -> str:
        if not e:
            return "none"
        a = np.abs(e)
        return (
            f"{len(e)} bias {np.mean(e) * 1e3:+5.1f} |e| {a.mean() * 1e3:4.1f}"
            f" P90 {np.percentile(a, 90) * 1e3:5.1f} mm >3cm {np.mean(a > 0.03) * 100:3.0f}%"
        )

    errors += plain
    seen = " ".join(f"{100 - 100 * u / max(1, n):3.0f}%" for u, n in zip(unseen, cells, strict=True))
    return f"seen rear/mid/front {seen}; plain {stats(plain)}; edge {stats(edge)}"


def planned_foot(sim: Sim, scratch, targets, foot_body: int) -> np.ndarray:
    """Where the targets put a foot, with the base where it truly is (world frame)."""
    scratch.qpos[:] = sim.data.qpos
    for name, q in zip(targets.joint_names, targets.q, strict=True):
        scratch.qpos[sim.model.joint(name).qposadr[0]] = q
    mujoco.mj_kinematics(sim.model, scratch)
    return scratch.xpos[foot_body].copy()


def pitch_of(gt) -> float:
    w, x, y, z = gt.quat_wxyz
    return math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))


if __name__ == "__main__":
    raise SystemExit(main())
