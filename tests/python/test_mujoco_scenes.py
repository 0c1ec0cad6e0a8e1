"""Scenes (terrain curriculum levels) and disturbances of the MuJoCo sim node (nodes/mujoco_sim).

.venv/bin/python -m pytest tests/python/test_mujoco_scenes.py
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim"), str(ROOT / "msgs" / "python")]

import numpy as np
import yaml
from mujoco_sim import params as sim_params
from mujoco_sim import terrain
from mujoco_sim.__main__ import make_sim

from test_mujoco_sim import stand_up_cmds, state_hash


def sim_for(**params):
    return make_sim(sim_params.parse({"params": params}))


def geom(sim, name: str):
    return sim.model.geom(name)


def top(sim, name: str) -> float:
    """Height of the top face of an axis-aligned box geom."""
    g = geom(sim, name)
    return float(g.pos[2] + g.size[2])


# --- scenes -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("scene", terrain.SCENES)
@pytest.mark.parametrize("level", [0, 9])
def test_scene_builds_robot_boots_on_flat_ground_before_feature(scene, level):
    sim = sim_for(scene=scene, scene_level=level)
    m, d = sim.model, sim.data
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    gt = sim.ground_truth()
    ground = sim._ground_height()
    assert gt.pos[2] - ground < 0.1, "lying on the ground"
    assert math.degrees(gt.tilt_rad()) < 15.0, "lying flat, not on an edge"
    assert float(np.linalg.norm(d.qvel)) < 0.05, "at rest"
    # Feature geoms (world geoms other than the plane) start ahead of the robot; its feet are on
    # ground of one height (no feature under it).
    robot = m.geom_bodyid > 0
    assert np.max(d.geom_xpos[robot, 0] + m.geom_rbound[robot]) < terrain.FEATURE_X
    for i in np.flatnonzero(m.geom_bodyid == 0):
        name = m.geom(i).name
        if name in ("ground", "boot_landing", "gap_walk_0"):
            continue
        assert d.geom_xpos[i, 0] > terrain.FEATURE_X - 0.01, name
    if scene in ("stairs_down", "gap"):
        assert ground > 0.5, "boots on the raised landing"
    else:
        assert ground == 0.0


def test_feature_sizes_follow_the_curriculum_table():
    lo, hi = ({s: sim_for(scene=s, scene_level=lv) for s in terrain.SCENES if s != "flat"} for lv in (0, 9))
    # Rough: height perturbation 0.01 -> 0.08 m.
    for sims, amp in ((lo, 0.01), (hi, 0.08)):
        assert sims["rough"].model.hfield_size[0, 2] == pytest.approx(amp)
    # Obstacles: count 8 -> 60, size 0.05 -> 0.20 m, lateral spread 0.15 -> 0.55 m.
    for sims, n, size, lat in ((lo, 8, 0.05, 0.15), (hi, 60, 0.20, 0.55)):
        m = sims["obstacles"].model
        ids = [i for i in range(m.ngeom) if m.geom(i).name.startswith("obstacle_")]
        assert len(ids) == n
        assert np.allclose(m.geom_size[ids], size / 2)
        assert np.max(np.abs(m.geom_pos[ids, 1])) <= lat
    # Slope: 10 -> 35 degrees (ramp top face normal).
    for sims, deg in ((lo, 10.0), (hi, 35.0)):
        x_axis = sims["slope"].data.geom_xmat[geom(sims["slope"], "slope_up").id].reshape(3, 3)[:, 0]
        assert math.degrees(math.atan2(x_axis[2], x_axis[0])) == pytest.approx(deg)
    # Stairs: 10 steps, height 0.10 -> 0.30 m, length 0.40 -> 0.25 m.
    for sims, h, run in ((lo, 0.10, 0.40), (hi, 0.30, 0.25)):
        up, down = sims["stairs_up"], sims["stairs_down"]
        assert top(up, "step_1") == pytest.approx(h) and top(up, "step_10") == pytest.approx(10 * h)
        assert 2 * geom(up, "step_1").size[0] == pytest.approx(run)
        assert top(down, "boot_landing") == pytest.approx(10 * h)
        assert top(down, "step_9") == pytest.approx(h)
    # Platform: 0.10 -> 0.60 m.
    assert top(lo["platform"], "platform") == pytest.approx(0.10)
    assert top(hi["platform"], "platform") == pytest.approx(0.60)
    # Gap: five gaps 0.10 -> 0.60 m wide, 0.5-0.8 m deep.
    for sims, w in ((lo, 0.10), (hi, 0.60)):
        g = sims["gap"]
        for i in range(terrain.GAP_COUNT):
            a, b = geom(g, f"gap_walk_{i}"), geom(g, f"gap_walk_{i + 1}")
            assert (b.pos[0] - b.size[0]) - (a.pos[0] + a.size[0]) == pytest.approx(w)
            assert 0.5 - 1e-9 <= top(g, "gap_walk_0") - top(g, f"gap_floor_{i}") <= 0.8 + 1e-9


def test_rough_is_seeded():
    a = sim_for(scene="rough", scene_level=5).model.hfield_data
    b = sim_for(scene="rough", scene_level=5).model.hfield_data
    c = sim_for(scene="rough", scene_level=5, scene_seed=1).model.hfield_data
    assert np.array_equal(a, b) and not np.array_equal(a, c)


# --- disturbances -----------------------------------------------------------------------------------


def test_payload_adds_exact_mass_and_com_offset_moves_com():
    base = sim_for().model
    heavy = sim_for(payload_kg=2.5).model
    assert float(np.sum(heavy.body_mass)) == pytest.approx(float(np.sum(base.body_mass)) + 2.5, abs=1e-12)
    shifted = sim_for(com_offset=[0.03, -0.01, 0.0]).model
    b = base.body("base").id
    assert shifted.body_ipos[b] - base.body_ipos[b] == pytest.approx([0.03, -0.01, 0.0])
    assert float(np.sum(shifted.body_mass)) == pytest.approx(float(np.sum(base.body_mass)))


def test_friction_sets_ground_and_terrain():
    m = sim_for(scene="platform", friction=0.4).model
    for name in ("ground", "platform"):
        g = m.geom(name)
        assert g.friction[0] == pytest.approx(0.4) and g.priority[0] > 0


def test_push_moves_base_in_push_direction_only_after_start():
    push = {"t": 0.5, "force": [300.0, 300.0, 0.0], "duration": 0.2}
    calm, pushed = sim_for(), sim_for(pushes=[push])
    for _ in range(100):  # 0.5 s: up to the push
        calm.step_tick(None)
        pushed.step_tick(None)
    assert np.array_equal(calm.data.qpos, pushed.data.qpos), "nothing before the push starts"
    p0 = pushed.ground_truth().pos
    for _ in range(100):
        calm.step_tick(None)
        pushed.step_tick(None)
    moved = pushed.ground_truth().pos - p0
    still = calm.ground_truth().pos - p0
    assert np.linalg.norm(still[:2]) < 0.005
    assert np.linalg.norm(moved[:2]) > 0.05
    assert moved[:2] @ np.array([1.0, 1.0]) / np.sqrt(2) / np.linalg.norm(moved[:2]) > 0.9
    assert not np.any(pushed.data.xfrc_applied), "force removed after its duration"


def test_the_robot_boots_where_it_is_told_and_stands_up_there():
    def booted(at):
        """Base position and yaw lying settled, and standing up from there."""
        sim = sim_for(scene="stairs_up", boot_at=at)
        gt = sim.ground_truth()
        w, _, _, z = gt.quat_wxyz
        lying = (gt.pos[:2].copy(), 2.0 * math.atan2(z, w))
        for cmd in stand_up_cmds(sim, ticks=400):
            sim.step_tick(cmd)
        return lying, sim.ground_truth().pos

    (origin, _), origin_standing = booted([0.0, 0.0, 0.0])
    (pos, yaw), standing = booted([0.07, -0.04, 0.03])
    # Moved by the offset, lying (the folded legs set it down the same way) and standing up.
    assert pos - origin == pytest.approx([0.07, -0.04], abs=0.003)
    assert yaw == pytest.approx(0.03, abs=0.003)
    assert standing[2] > 0.25, "standing"
    assert standing[:2] - origin_standing[:2] == pytest.approx([0.07, -0.04], abs=0.01)


def test_deterministic_with_rough_scene_and_pushes():
    def run():
        sim = sim_for(scene="rough", scene_level=9, pushes=[{"t": 0.3, "force": [0, 80, 0], "duration": 0.1}])
        return [sim.step_tick(cmd) for cmd in stand_up_cmds(sim, ticks=150)]

    assert state_hash(run()) == state_hash(run())


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"scene": "moon"}, "params.scene"),
        ({"scene": "slope", "scene_level": 10}, "params.scene_level"),
        ({"scene_level": -1}, "params.scene_level"),
        ({"scene_level": 2.0}, "params.scene_level"),
        ({"scene_seed": "x"}, "params.scene_seed"),
        ({"payload_kg": -1.0}, "params.payload_kg"),
        ({"payload_kg": float("nan")}, "params.payload_kg"),
        ({"payload_kg": 100}, "params.payload_kg"),
        ({"com_offset": [0.0, 0.0]}, "params.com_offset"),
        ({"com_offset": [0.0, float("inf"), 0.0]}, "params.com_offset"),
        ({"com_offset": [1.0, 0.0, 0.0]}, "params.com_offset"),
        ({"boot_at": [0.1, 0.0]}, "params.boot_at"),
        ({"boot_at": [0.1, float("nan"), 0.0]}, "params.boot_at"),
        ({"boot_at": [2.0, 0.0, 0.0]}, "params.boot_at"),
        ({"boot_at": [0.0, 0.0, 4.0]}, "params.boot_at"),
        ({"friction": 0.0}, "params.friction"),
        ({"friction": float("nan")}, "params.friction"),
        ({"friction": "high"}, "params.friction"),
        ({"pushes": {"t": 1}}, "params.pushes"),
        ({"pushes": [{"t": 1.0, "force": [1, 0, 0]}]}, r"params.pushes\[0\]"),
        ({"pushes": [{"t": -1.0, "force": [1, 0, 0], "duration": 0.1}]}, r"params.pushes\[0\].t"),
        ({"pushes": [{"t": 1.0, "force": [1, "x", 0], "duration": 0.1}]}, r"params.pushes\[0\].force"),
        ({"pushes": [{"t": 1.0, "force": [1, 0, 0], "duration": 0.0}]}, r"params.pushes\[0\].duration"),
    ],
)
def test_bad_scene_and_disturbance_params_rejected(params, named):
    with pytest.raises(sim_params.ParamError, match=named):
        sim_params.parse({"params": params})


def test_video_frames(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"params": {"scene": "stairs_up", "scene_level": 5}}))
    out = tmp_path / "clip.mp4"
    args = ["--params", str(f), "--video", str(out), "--video-seconds", "0.2"]
    r = subprocess.run(
        [sys.executable, str(ROOT / "nodes" / "mujoco_sim" / "run.py"), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if r.returncode != 0 and "OpenGL" in r.stderr:
        pytest.skip("no EGL on this machine")
    assert r.returncode == 0, r.stderr
    if not out.exists():  # no ffmpeg on PATH: PNG frames instead
        frames = sorted((tmp_path / "clip_frames").glob("frame_*.png"))
        assert len(frames) == 5 and frames[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
