"""Grading of a terrain rollout (report §5.2.3, Table 12), from the simulator's ground truth.

No node of the graph reads any of this: the terrain evaluation (``abot eval terrain``) asks the sim
for it with ``params.grading_out`` and reads the JSON file the sim writes there (once at start,
with the scene's goal, and again when it stops, with the totals).

The report names its metrics but does not define them; ours:

- **Bad impulse** (N·s): the normal-force impulse of every contact between the terrain and a robot
  body that is not a foot (trunk, thighs, calves, hips), plus that of every foot contact on a near-
  vertical face (normal within ``RISER_NORMAL_Z`` of horizontal: a foot hitting a riser or a gap's
  wall instead of stepping onto a tread).
- **Unsafe foothold** (%): of the touchdowns (a foot's touch sensor rising above
  ``TOUCH_N`` after at least ``AIRBORNE_TICKS`` ticks below it), those whose foot centre has a
  terrain edge within ``EDGE_MARGIN_M``: two neighbouring cells of the true height grid that differ
  by more than ``EDGE_STEP_M`` (a riser, a platform's or gap's edge; 35° slopes are not edges).
- **Energy** (J): Σ ∫ |τ · q̇| dt over the twelve motors, every physics step.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from .lidar import TerrainTruth
from .model import ROBOT_GEOM_GROUP

TOUCH_N = 5.0  # a foot is down above this touch-sensor force
AIRBORNE_TICKS = 4  # ticks below TOUCH_N before a contact counts as a new touchdown (20 ms)
EDGE_MARGIN_M = 0.04  # an edge this close to the foot centre makes the foothold unsafe (foot r 0.022)
EDGE_STEP_M = 0.03  # a height change between neighbouring 2.5 cm cells that makes an edge (> 50°)
RISER_NORMAL_Z = math.cos(math.radians(60.0))  # a foot contact with |n_z| below this hits a riser
MAX_LISTED = 200  # unsafe touchdowns listed one by one in the record


@dataclass
class Totals:
    touchdowns: int = 0
    unsafe_footholds: int = 0
    body_impulse_ns: float = 0.0
    riser_impulse_ns: float = 0.0
    energy_j: float = 0.0


class Grader:
    """Accumulates the metrics of one rollout; ``physics_step`` after every ``mj_step``, ``tick``
    after every motor tick."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        truth: TerrainTruth,
        feet: list[str],
        foot_sensor_adr: list[int],
        qvel_adr: np.ndarray,
        actuators: np.ndarray,
        timestep_s: float,
    ) -> None:
        self.model, self.data, self.truth = model, data, truth
        self.dt = timestep_s
        self.robot_geom = model.geom_group == ROBOT_GEOM_GROUP
        foot_bodies = {model.body(f).id for f in feet}
        self.foot_geom = self.robot_geom & np.isin(model.geom_bodyid, list(foot_bodies))
        self.feet = [model.body(f).id for f in feet]
        self.foot_sensor_adr = foot_sensor_adr
        self.qvel_adr, self.actuators = qvel_adr, actuators
        self.airborne = [AIRBORNE_TICKS] * len(feet)
        self.names = list(feet)
        self.unsafe: list[dict] = []  # the first MAX_LISTED unsafe touchdowns, for inspection
        self.totals = Totals()
        self.x_edges, self.y_edges = _edges(truth)
        self._force = np.zeros(6)

    def physics_step(self) -> None:
        m, d, t = self.model, self.data, self.totals
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if self.robot_geom[g1] == self.robot_geom[g2]:
                continue  # robot-robot (none: self-collision is off) or terrain-terrain
            robot = g1 if self.robot_geom[g1] else g2
            mujoco.mj_contactForce(m, d, i, self._force)
            impulse = abs(self._force[0]) * self.dt
            if not self.foot_geom[robot]:
                t.body_impulse_ns += impulse
            elif abs(c.frame[2]) < RISER_NORMAL_Z:  # frame[0:3]: the contact normal, world frame
                t.riser_impulse_ns += impulse
        power = np.abs(d.actuator_force[self.actuators] * d.qvel[self.qvel_adr])
        t.energy_j += float(power.sum()) * self.dt

    def tick(self) -> None:
        d = self.data
        for k, adr in enumerate(self.foot_sensor_adr):
            if d.sensordata[adr] < TOUCH_N:
                self.airborne[k] += 1
                continue
            if self.airborne[k] >= AIRBORNE_TICKS:
                self.totals.touchdowns += 1
                x, y = (float(v) for v in d.xpos[self.feet[k], :2])
                if self._near_edge(x, y):
                    self.totals.unsafe_footholds += 1
                    if len(self.unsafe) < MAX_LISTED:
                        t = round(float(d.time), 3)
                        self.unsafe.append({"t": t, "foot": self.names[k], "x": x, "y": y})
            self.airborne[k] = 0

    def _near_edge(self, x: float, y: float) -> bool:
        """An edge (a height change between two neighbouring cells) within EDGE_MARGIN_M of (x, y),
        measured to the boundary between the two cells."""
        tr, res = self.truth, self.truth.resolution
        r = math.ceil(EDGE_MARGIN_M / res) + 1
        i = math.floor((x - tr.x0) / res)
        j = math.floor((y - tr.y0) / res)
        if not (0 <= i < tr.nx and 0 <= j < tr.ny):
            return False  # off the graded grid: nothing known
        j0, i0 = max(0, j - r), max(0, i - r)
        # Between cells (j, i) and (j, i + 1): the boundary x = x0 + (i + 1) res, over the row.
        jj, ii = np.nonzero(self.x_edges[j0 : j + r + 1, i0 : i + r + 1])
        bx, cy = tr.x0 + (i0 + ii + 1) * res, tr.y0 + (j0 + jj + 0.5) * res
        dx = np.hypot(np.abs(x - bx), np.maximum(0.0, np.abs(y - cy) - res / 2))
        # Between cells (j, i) and (j + 1, i): the boundary y = y0 + (j + 1) res.
        jj, ii = np.nonzero(self.y_edges[j0 : j + r + 1, i0 : i + r + 1])
        cx, by = tr.x0 + (i0 + ii + 0.5) * res, tr.y0 + (j0 + jj + 1) * res
        dy = np.hypot(np.maximum(0.0, np.abs(x - cx) - res / 2), np.abs(y - by))
        gaps = np.concatenate([dx, dy])
        return bool(gaps.size and gaps.min() < EDGE_MARGIN_M)

    def summary(self) -> dict:
        t = self.totals
        return {
            "touchdowns": t.touchdowns,
            "unsafe_footholds": t.unsafe_footholds,
            "body_impulse_ns": float(t.body_impulse_ns),
            "riser_impulse_ns": float(t.riser_impulse_ns),
            "bad_impulse_ns": float(t.body_impulse_ns + t.riser_impulse_ns),
            "energy_j": float(t.energy_j),
            "unsafe": self.unsafe,
        }


def _edges(truth: TerrainTruth) -> tuple[np.ndarray, np.ndarray]:
    """Height changes of more than EDGE_STEP_M (or to nothing below) between neighbouring cells:
    along x, (ny, nx - 1), between (j, i) and (j, i + 1); along y, (ny - 1, nx)."""
    h = np.nan_to_num(truth.elevation.astype(np.float64), nan=-10.0)
    return np.abs(np.diff(h, axis=1)) > EDGE_STEP_M, np.abs(np.diff(h, axis=0)) > EDGE_STEP_M


def write_json(path: str, record: dict) -> None:
    """Writes atomically: a reader never sees half a file."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(record, f, indent=1)
    os.replace(tmp, path)
