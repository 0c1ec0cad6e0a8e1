"""The LiDAR memory's core through the bindings (`abot_py.Memory`, what `tools/terrain_probe.py`
runs): the sim's LiDAR on a standing robot gives a height map of the floor, in the odometry frame,
and a scan from another frame is refused with the reason. Needs the bindings
(tools/build-bindings.sh; tools/test.sh runs it)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from graph_clients import ROOT

sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim")]

import abot_py  # noqa: E402
import mujoco  # noqa: E402
from mujoco_sim.lidar import LidarConfig  # noqa: E402
from mujoco_sim.model import ModelConfig  # noqa: E402
from mujoco_sim.sim import PROFILE, Sim, SimConfig  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402

HeightMap = msgs.get("abot_msgs/HeightMap")
LAUNCH = "launch_configs/sim_terrain.yaml"


def _scan():
    """The first scan of a robot placed standing on flat ground."""
    sim = Sim(SimConfig(model=ModelConfig(), lidar=LidarConfig(enabled=True)))
    sim.place("nominal")
    sim.model.opt.gravity[:] = 0.0  # held still where it was placed until the scan
    mujoco.mj_forward(sim.model, sim.data)
    while True:
        sim.step_tick(None)
        scans = sim.take_scans()
        if scans:
            return sim, scans[0]


def test_a_scan_of_the_floor_is_a_height_map_at_the_floor_in_the_odometry_frame():
    sim, scan = _scan()
    memory = abot_py.Memory(LAUNCH)
    gt = sim.ground_truth()
    # The odometry frame 0.2 m below and 1 m behind the world: the map's heights follow it.
    pose = (float(gt.pos[0]) + 1.0, float(gt.pos[1]), float(gt.pos[2]) + 0.2, *map(float, gt.quat_wxyz))
    memory.odometry(scan.stamp_ns * 1e-9, pose)
    payload = memory.scan(scan.stamp_ns, PROFILE.lidar.link, scan.points.astype("<f4").tobytes())
    hm = HeightMap.deserialize(payload)
    assert hm.header.frame_id == "odom"
    elevation = np.array(hm.elevation, dtype=float)
    seen = elevation[~np.isnan(elevation)]
    assert len(seen) > 100
    # The floor (world z 0) is at +0.2 in this odometry frame; a cell holds its highest point.
    assert abs(np.median(seen) - 0.2) < 0.02, np.median(seen)
    assert abs(hm.pose.position.x - (gt.pos[0] + 1.0)) < 1.0


def test_a_scan_from_another_frame_or_before_any_odometry_is_refused_by_name():
    sim, scan = _scan()
    memory = abot_py.Memory(LAUNCH)
    points = scan.points.astype("<f4").tobytes()
    with pytest.raises(ValueError, match="odometry"):
        memory.scan(scan.stamp_ns, PROFILE.lidar.link, points)
    gt = sim.ground_truth()
    memory.odometry(scan.stamp_ns * 1e-9, (*map(float, gt.pos), *map(float, gt.quat_wxyz)))
    with pytest.raises(ValueError, match="frame `base`"):
        memory.scan(scan.stamp_ns, "base", points)
    with pytest.raises(ValueError, match="float32 points"):
        memory.scan(scan.stamp_ns, PROFILE.lidar.link, points[:-1])


def test_a_scan_taken_as_the_node_takes_it_waits_for_the_odometry_of_its_sweep():
    sim, scan = _scan()
    memory = abot_py.Memory(LAUNCH)
    gt = sim.ground_truth()
    pose = (*map(float, gt.pos), *map(float, gt.quat_wxyz))
    points = scan.points.astype("<f4").tobytes()
    t = scan.stamp_ns * 1e-9
    memory.odometry(t, pose)
    # Deskewed: held until the odometry reaches the end of its sweep (half a scan period on).
    assert memory.take_scan(scan.stamp_ns, PROFILE.lidar.link, points) == []
    assert memory.place_held() == []
    memory.odometry(t + 0.5 / PROFILE.lidar.rate_hz + 0.01, pose)
    [(stamp_ns, payload, refused)] = memory.place_held()
    assert stamp_ns == scan.stamp_ns and refused is None
    assert HeightMap.deserialize(payload).header.frame_id == "odom"
    # A bad scan is refused at once, by name, and nothing is held for it.
    [(_, payload, refused)] = memory.take_scan(scan.stamp_ns + 1, "base", points)
    assert payload is None and "frame `base`" in refused
    assert memory.place_held() == []
