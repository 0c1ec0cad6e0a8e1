"""Terrain scenes and physical disturbances, as ``(spec) -> None`` steps for ``ModelConfig.extra_steps``.

Each scene follows the terrain curriculum of the ABot-C0 report, §5.2.3 "All-Terrain Locomotion",
Table ``tab:parkour_terrains`` (levels 0-9, each quantity interpolated linearly from its level-0 to
its level-9 value). The robot boots at the origin facing +x on flat ground; every feature starts
``FEATURE_X`` ahead of it. Scenes that go *down* (stairs_down, gap) raise the boot area instead of
digging into the infinite ground plane; the sim finds the boot height by a ray cast.

Random parts (rough heights, obstacle placement, gap depths) come from ``numpy.random.default_rng(seed)``:
the same (scene, level, seed) always builds the same model.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from .model import WORLD_CONAFFINITY, WORLD_CONTYPE, ModelConfig

SCENES = ("flat", "rough", "slope", "stairs_up", "stairs_down", "platform", "gap", "obstacles")
LEVELS = range(10)

FEATURE_X = 1.0  # m ahead of the boot position where a feature starts (robot is ~0.7 m long)
WIDTH = 3.0  # m, lateral extent of walkways, stairs, ramps and the rough patch

# Report §5.2.3, Table tab:parkour_terrains: (level 0, level 9) of each scheduled quantity.
ROUGH_AMPLITUDE_M = (0.01, 0.08)  # "random ground height perturbation increases from 0.01 m to 0.08 m"
OBSTACLE_COUNT = (8, 60)  # "low obstacle count increases from 8 to 60"
OBSTACLE_SIZE_M = (0.05, 0.20)  # "obstacle size increases from 0.05 m to 0.20 m"
OBSTACLE_LATERAL_M = (0.15, 0.55)  # "larger lateral offsets of 0.15-0.55 m"
SLOPE_DEG = (10.0, 35.0)  # "inclination angle increases from 10 deg to 35 deg", up- and downhill
STAIR_COUNT = 10  # "the staircase consists of 10 steps"
STAIR_HEIGHT_M = (0.10, 0.30)  # "step height increasing from 0.10 m to 0.30 m"
STAIR_LENGTH_M = (0.40, 0.25)  # "step length decreasing from 0.40 m to 0.25 m"
PLATFORM_HEIGHT_M = (0.10, 0.60)  # "single step-up or step-down height difference 0.10 m to 0.60 m"
GAP_COUNT = 5  # "each terrain contains five gaps"
GAP_WIDTH_M = (0.10, 0.60)  # "gap width increases from 0.10 m to 0.60 m"
GAP_DEPTH_M = (0.50, 0.80)  # "depth sampled from 0.50 m to 0.80 m" (per gap, uniform)

# Our own choices where the table gives no number.
ROUGH_LENGTH_M, ROUGH_CELL_M = 4.0, 0.1  # patch length; height sample spacing (legged_gym-like)
OBSTACLE_FIELD_M = 4.0  # obstacles are scattered over x in [FEATURE_X, FEATURE_X + this]
SLOPE_RUN_M, SLOPE_TOP_M = 1.5, 1.0  # horizontal run of each ramp; plateau between up and down ramp
STAIR_LANDING_M = 1.5  # landing after the last step (stairs_up) / boot landing (stairs_down)
PLATFORM_LENGTH_M = 2.0  # step up onto it, walk 2 m, step down
GAP_SEGMENT_M = 1.0  # walkway between two gaps
BOOT_PAD_M = 2.0  # raised boot area behind FEATURE_X (stairs_down, gap)

TERRAIN_RGBA = (0.55, 0.5, 0.42, 1.0)
# Terrain contacts as stiff and as grippy as the default ground (friction: see friction_step).
_CONTACT = {"solref": list(ModelConfig().contact_solref), "friction": list(ModelConfig().ground_friction)}


def lerp(span: tuple[float, float], level: int) -> float:
    """The level's value of a (level 0, level 9) schedule."""
    a, b = span
    return a + (b - a) * level / 9.0


def scene_params(scene: str, level: int) -> dict[str, float]:
    """Per-level parameters of a scene, as the builders use them (the README's table)."""
    check_scene(scene, level)
    lv = level
    if scene == "flat":
        return {}
    if scene == "rough":
        return {"amplitude_m": lerp(ROUGH_AMPLITUDE_M, lv)}
    if scene == "obstacles":
        return {
            "count": round(lerp(OBSTACLE_COUNT, lv)),
            "size_m": lerp(OBSTACLE_SIZE_M, lv),
            "lateral_m": lerp(OBSTACLE_LATERAL_M, lv),
        }
    if scene == "slope":
        return {"angle_deg": lerp(SLOPE_DEG, lv)}
    if scene in ("stairs_up", "stairs_down"):
        return {
            "steps": STAIR_COUNT,
            "step_height_m": lerp(STAIR_HEIGHT_M, lv),
            "step_length_m": lerp(STAIR_LENGTH_M, lv),
        }
    if scene == "platform":
        return {"height_m": lerp(PLATFORM_HEIGHT_M, lv)}
    return {"gaps": GAP_COUNT, "width_m": lerp(GAP_WIDTH_M, lv), "depth_m": GAP_DEPTH_M}


GOAL_PAST_M = 0.5  # the base this far past a feature's end has all four feet beyond it (ours)


def goal_x(scene: str, level: int) -> float:
    """World x the base must pass for a traversal to count (terrain evaluation): GOAL_PAST_M beyond
    the end of the scene's feature (the last step's edge, the platform's far edge, the last gap)."""
    p = scene_params(scene, level)
    if scene in ("flat", "rough"):
        end = FEATURE_X + ROUGH_LENGTH_M
    elif scene == "obstacles":
        end = FEATURE_X + OBSTACLE_FIELD_M
    elif scene == "slope":
        end = FEATURE_X + 2 * SLOPE_RUN_M + SLOPE_TOP_M
    elif scene in ("stairs_up", "stairs_down"):
        end = FEATURE_X + (STAIR_COUNT - 1) * p["step_length_m"]
    elif scene == "platform":
        end = FEATURE_X + PLATFORM_LENGTH_M
    else:
        end = FEATURE_X + GAP_COUNT * p["width_m"] + (GAP_COUNT - 1) * GAP_SEGMENT_M
    return end + GOAL_PAST_M


def check_scene(scene: str, level: int) -> None:
    """ValueError naming the parameter for an unknown scene or a level outside 0..9."""
    if scene not in SCENES:
        raise ValueError(f"parameter params.scene must be one of {SCENES}, got {scene!r}")
    if isinstance(level, bool) or not isinstance(level, int) or level not in LEVELS:
        raise ValueError(f"parameter params.scene_level must be an int in 0..9, got {level!r}")


def scene_step(scene: str, level: int, seed: int = 0) -> Callable[[mujoco.MjSpec], None] | None:
    """The model step that builds the scene, or None for flat (the model stays exactly as it was)."""
    p = scene_params(scene, level)
    if scene == "flat":
        return None
    builder = _BUILDERS[scene]

    def step(spec: mujoco.MjSpec) -> None:
        builder(spec, p, np.random.default_rng(seed))

    step.__name__ = f"scene_{scene}_{level}"
    return step


# --- builders -----------------------------------------------------------------------------------------


def _box(spec: mujoco.MjSpec, name: str, center, half, euler_deg=(0.0, 0.0, 0.0), rgba=TERRAIN_RGBA) -> None:
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.radians(euler_deg), "xyz")
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[float(v) for v in center],
        quat=[float(v) for v in quat],
        size=[float(v) for v in half],
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
        rgba=list(rgba),
        **_CONTACT,
    )


def _solid(spec: mujoco.MjSpec, name: str, x0: float, x1: float, top: float, width: float = WIDTH) -> None:
    """Box from the ground (z = 0) up to `top`, over x in [x0, x1]."""
    _box(spec, name, ((x0 + x1) / 2, 0.0, top / 2), ((x1 - x0) / 2, width / 2, top / 2))


def _rough(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    amp = p["amplitude_m"]
    ncol = round(ROUGH_LENGTH_M / ROUGH_CELL_M) + 1  # along x
    nrow = round(WIDTH / ROUGH_CELL_M) + 1  # along y
    h = rng.uniform(0.0, 1.0, size=(nrow, ncol))
    # Border samples at ground level, so the patch begins without a ledge.
    h[0, :] = h[-1, :] = h[:, 0] = h[:, -1] = 0.0
    spec.add_hfield(
        name="rough",
        size=[ROUGH_LENGTH_M / 2, WIDTH / 2, amp, 0.05],
        nrow=nrow,
        ncol=ncol,
        userdata=[float(v) for v in h.ravel()],
    )
    # Heights span [0, amp] above the ground plane.
    spec.worldbody.add_geom(
        name="rough",
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="rough",
        pos=[FEATURE_X + ROUGH_LENGTH_M / 2, 0.0, 0.0],
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
        rgba=list(TERRAIN_RGBA),
        **_CONTACT,
    )


def _obstacles(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    s, lat = p["size_m"], p["lateral_m"]
    for i in range(p["count"]):
        x = FEATURE_X + s / 2 + rng.uniform(0.0, OBSTACLE_FIELD_M - s)
        y = rng.uniform(-lat, lat)
        yaw = rng.uniform(0.0, 90.0)
        _box(spec, f"obstacle_{i}", (x, y, s / 2), (s / 2, s / 2, s / 2), (0.0, 0.0, yaw))


def _slope(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    """Uphill ramp, plateau, downhill ramp: both directions of the report in one scene."""
    th = math.radians(p["angle_deg"])
    rise, t = SLOPE_RUN_M * math.tan(th), 0.1  # ramp height; box thickness
    half_len = SLOPE_RUN_M / math.cos(th) / 2
    x_top0 = FEATURE_X + SLOPE_RUN_M
    x_top1 = x_top0 + SLOPE_TOP_M
    for name, x_mid, sign in (
        ("slope_up", FEATURE_X + SLOPE_RUN_M / 2, 1.0),
        ("slope_down", x_top1 + SLOPE_RUN_M / 2, -1.0),
    ):
        # Top face through the ramp's mid point; the box centre lies half a thickness below it.
        normal = np.array([-sign * math.sin(th), 0.0, math.cos(th)])
        centre = np.array([x_mid, 0.0, rise / 2]) - normal * t / 2
        _box(spec, name, centre, (half_len, WIDTH / 2, t / 2), (0.0, -sign * p["angle_deg"], 0.0))
    _solid(spec, "slope_top", x_top0, x_top1, rise)


def _stairs_up(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    h, run = p["step_height_m"], p["step_length_m"]
    for k in range(1, STAIR_COUNT + 1):
        x0 = FEATURE_X + (k - 1) * run
        x1 = x0 + (run if k < STAIR_COUNT else STAIR_LANDING_M)
        _solid(spec, f"step_{k}", x0, x1, k * h)


def _stairs_down(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    h, run = p["step_height_m"], p["step_length_m"]
    _solid(spec, "boot_landing", FEATURE_X - BOOT_PAD_M, FEATURE_X, STAIR_COUNT * h)
    for k in range(1, STAIR_COUNT):  # the 10th step down lands on the ground itself
        x0 = FEATURE_X + (k - 1) * run
        _solid(spec, f"step_{k}", x0, x0 + run, (STAIR_COUNT - k) * h)


def _platform(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    _solid(spec, "platform", FEATURE_X, FEATURE_X + PLATFORM_LENGTH_M, p["height_m"])


def _gap(spec: mujoco.MjSpec, p: dict, rng: np.random.Generator) -> None:
    """A walkway at the deepest gap's height with five gaps; each gap's floor is raised so its depth
    is sampled in the report's range."""
    w, top = p["width_m"], GAP_DEPTH_M[1]
    _solid(spec, "gap_walk_0", FEATURE_X - BOOT_PAD_M, FEATURE_X, top)
    x = FEATURE_X
    for i in range(GAP_COUNT):
        depth = rng.uniform(*GAP_DEPTH_M)
        if top - depth > 1e-6:
            _box(
                spec,
                f"gap_floor_{i}",
                (x + w / 2, 0.0, (top - depth) / 2),
                (w / 2, WIDTH / 2, (top - depth) / 2),
                rgba=(0.3, 0.25, 0.2, 1.0),
            )
        x += w
        length = GAP_SEGMENT_M if i < GAP_COUNT - 1 else BOOT_PAD_M
        _solid(spec, f"gap_walk_{i + 1}", x, x + length, top)
        x += length


_BUILDERS = {
    "rough": _rough,
    "obstacles": _obstacles,
    "slope": _slope,
    "stairs_up": _stairs_up,
    "stairs_down": _stairs_down,
    "platform": _platform,
    "gap": _gap,
}


# --- disturbances ---------------------------------------------------------------------------------------


def payload_step(payload_kg: float, body: str = "base") -> Callable[[mujoco.MjSpec], None]:
    """Adds payload_kg to the base, spread like the base itself (inertia scaled with the mass)."""

    def step(spec: mujoco.MjSpec) -> None:
        b = spec.body(body)
        scale = (b.mass + payload_kg) / b.mass
        b.mass = b.mass + payload_kg
        b.fullinertia = [float(v) * scale for v in b.fullinertia]

    return step


def com_offset_step(
    offset: tuple[float, float, float], body: str = "base"
) -> Callable[[mujoco.MjSpec], None]:
    """Shifts the base's centre of mass by offset (m, base frame)."""

    def step(spec: mujoco.MjSpec) -> None:
        b = spec.body(body)
        b.ipos = [float(a + o) for a, o in zip(b.ipos, offset, strict=True)]

    return step


def friction_step(sliding: float) -> Callable[[mujoco.MjSpec], None]:
    """Sliding friction of the ground and every terrain geom. MuJoCo mixes two geoms' friction by the
    maximum, so the world geoms get a higher priority: their friction alone is used in a contact."""

    def step(spec: mujoco.MjSpec) -> None:
        for g in spec.worldbody.geoms:
            g.friction = [sliding, float(g.friction[1]), float(g.friction[2])]
            g.priority = 1

    return step
