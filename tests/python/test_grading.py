"""The terrain evaluation's grading in the sim (nodes/mujoco_sim/mujoco_sim/grading.py): edges found
where the terrain has them and not on slopes, contact impulses that balance gravity, motor energy,
touchdowns and unsafe footholds, the scenes' goals, and the record the sim writes.

.venv/bin/python -m pytest tests/python/test_grading.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim"), str(ROOT / "msgs" / "python")]

from mujoco_sim import grading, terrain
from mujoco_sim import params as sim_params
from mujoco_sim.__main__ import make_sim
from mujoco_sim.sim import PROFILE, TICK_S

import abot_msgs_py as msgs

LowCmd = msgs.get("abot_msgs/LowCmd")


def graded(scene: str = "flat", level: int = 0, tmp: Path | None = None, from_s: float = 0.0):
    out = str((tmp or Path("/tmp")) / "grading.json")
    p = {"scene": scene, "scene_level": level, "grading_out": out, "grading_from_s": from_s}
    return make_sim(sim_params.parse({"params": p}))


def edge_xs(sim) -> np.ndarray:
    """x of the height changes along the centre line."""
    tr = sim.truth
    row = sim.grader.x_edges[tr.ny // 2]
    return tr.x0 + (np.flatnonzero(row) + 1) * tr.resolution


def test_stair_risers_are_edges_and_slopes_are_not():
    sim = graded("stairs_up", 3)
    run = terrain.scene_params("stairs_up", 3)["step_length_m"]
    xs = edge_xs(sim)
    for k in range(10):  # each riser, at FEATURE_X + k * run, within a cell
        riser = terrain.FEATURE_X + k * run
        assert np.min(np.abs(xs - riser)) <= sim.truth.resolution, f"no edge at riser {k}"
    assert not np.any((xs > 0.1) & (xs < terrain.FEATURE_X - 0.05)), "an edge on the flat approach"
    # A 35 deg ramp (level 9) is steep but has no edges inside it; its two kinks are not steps.
    slope = graded("slope", 9)
    xs = edge_xs(slope)
    inside = (xs > terrain.FEATURE_X + 0.1) & (xs < terrain.FEATURE_X + terrain.SLOPE_RUN_M - 0.1)
    assert not np.any(inside), xs[inside]


def test_contact_impulse_of_a_robot_at_rest_balances_its_weight_and_passive_motors_use_no_energy():
    sim = graded()
    seconds = 1.0
    for _ in range(round(seconds / TICK_S)):
        sim.step_tick(None)
    s = sim.grader.summary()
    mass = float(np.sum(sim.model.body_mass[sim.model.body_rootid == sim.model.body("base").id]))
    weight_impulse = mass * 9.81 * seconds
    # Lying folded: trunk and legs carry it (bad impulse), the feet a part or nothing.
    total = s["body_impulse_ns"] + s["riser_impulse_ns"]
    assert 0.6 * weight_impulse < total <= 1.02 * weight_impulse, (total, weight_impulse)
    assert s["energy_j"] == 0.0  # the motors are off at boot


def test_standing_up_counts_motor_energy_and_touchdowns():
    sim = graded()
    target = np.array(PROFILE.pose("nominal", sim.cfg.robot_joint_order))
    start = sim.joint_positions().copy()
    for k in range(400):  # 2 s: ramp to the stand pose over 1 s, then hold
        q = start + (target - start) * min(1.0, k / 200)
        cmd = LowCmd()
        cmd.seq, cmd.mode = sim.tick, LowCmd.MODE_SERVO
        for i, m in enumerate(cmd.motor_cmd):
            m.q, m.kp, m.kd = float(q[i]), 40.0, 1.0
        sim.step_tick(cmd)
    s = sim.grader.summary()
    assert s["energy_j"] > 1.0, s
    # The feet came down onto the floor as it stood: at least one touchdown each, all on flat ground.
    assert s["touchdowns"] >= 4 and s["unsafe_footholds"] == 0, s


def test_a_foot_next_to_an_edge_is_unsafe_and_one_mid_tread_is_not():
    sim = graded("stairs_up", 3)
    run = terrain.scene_params("stairs_up", 3)["step_length_m"]
    riser = terrain.FEATURE_X + 2 * run
    assert sim.grader._near_edge(riser + 0.01, 0.0)
    assert sim.grader._near_edge(riser - 0.03, 0.0)
    assert sim.grader._near_edge(riser + 0.035, 0.0)
    # The margin is a distance from the edge itself, not a window of cells around the foot.
    assert not sim.grader._near_edge(riser + grading.EDGE_MARGIN_M + 0.015, 0.0)
    assert not sim.grader._near_edge(riser - grading.EDGE_MARGIN_M - 0.015, 0.0)
    assert not sim.grader._near_edge(riser + run / 2, 0.0)
    assert not sim.grader._near_edge(0.0, 0.0)


@pytest.mark.parametrize("scene", terrain.SCENES)
def test_every_scene_has_its_goal_past_the_feature_and_on_the_truth_grid(scene):
    for level in (0, 9):
        goal = terrain.goal_x(scene, level)
        assert terrain.FEATURE_X < goal < 12.0  # sim.TRUTH_X_M's far end
    if scene == "stairs_up":
        run = terrain.scene_params(scene, 3)["step_length_m"]
        assert terrain.goal_x(scene, 3) == pytest.approx(terrain.FEATURE_X + 9 * run + terrain.GOAL_PAST_M)


def test_the_record_is_written_whole(tmp_path):
    path = tmp_path / "g.json"
    grading.write_json(str(path), {"goal_x": 1.5, "final": False})
    assert json.loads(path.read_text()) == {"goal_x": 1.5, "final": False}
    assert not (tmp_path / "g.json.tmp").exists()


def test_grading_params_are_checked():
    with pytest.raises(sim_params.ParamError, match="grading_from_s"):
        sim_params.parse({"params": {"grading_out": "/tmp/x.json", "grading_from_s": -1.0}})
    with pytest.raises(sim_params.ParamError, match="grading_out"):
        sim_params.parse({"params": {"grading_out": 3}})
    assert graded().grader is not None
    assert make_sim(sim_params.parse({"params": {}})).grader is None
