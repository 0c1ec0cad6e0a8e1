"""The robot's LiDAR in the sim: the profile's hemispherical pattern (``lidar`` in ``urdf/tutu.yaml``)
cast from the URDF's ``lidar`` link with ``mj_multiRay`` against the scene, the robot's own geoms
excluded, with the report's LiDAR randomisation (§3.2.3: sensor noise, point dropout, holes, pose
perturbation, extrinsic disturbance, scan delay) as options.

A scan is the points of one sweep in the link's frame (x, y, z, float32), like a driver's, stamped
with its capture time; rays that hit nothing within range, dropped or in a hole give no point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from abot_msgs_py.profile import Lidar

from .model import ROBOT_GEOM_GROUP


@dataclass(frozen=True)
class LidarNoise:
    """The randomisation of §3.2.3, all off by default (a clean LiDAR)."""

    range_sigma_m: float = 0.0  # Gaussian noise on every range
    dropout: float = 0.0  # chance a return is lost
    holes: int = 0  # patches with no returns per scan (dirt, glare), each at a random direction
    hole_deg: float = 10.0  # angular radius of a hole
    pose_sigma_m: float = 0.0  # per-scan jitter of the sensor position (vibration)
    pose_sigma_rad: float = 0.0  # per-scan jitter of its orientation
    # A fixed mounting error for the whole run: the sensor sits this far (m, link frame) and this
    # rotated (roll, pitch, yaw rad) from where the URDF puts it.
    extrinsic_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extrinsic_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_s: float = 0.0  # a scan is delivered this long after its capture


@dataclass(frozen=True)
class LidarConfig:
    enabled: bool = False
    rate_hz: float | None = None  # None: the profile's
    noise: LidarNoise = field(default_factory=LidarNoise)
    seed: int = 0
    # Fault injection (sim seconds): no scans in [start, end); scans of NaN points, an empty scan,
    # a scan of ten times the points, each once at the given time.
    stop: tuple[float, float] | None = None
    nan_at_s: float | None = None
    empty_at_s: float | None = None
    oversized_at_s: float | None = None


@dataclass(frozen=True)
class Scan:
    stamp_ns: int  # capture time, sim clock
    seq: int
    points: np.ndarray  # (n, 3) float32, the link's frame


def directions(lidar: Lidar) -> np.ndarray:
    """Unit ray directions in the link's frame, (horizontal_steps, channels, 3): column j at azimuth
    2 pi j / horizontal_steps from +y towards +z, ring k at fov_deg * (1 - k / (channels - 1)) off
    the x axis."""
    off_axis = math.radians(lidar.fov_deg) * (1.0 - np.arange(lidar.channels) / max(1, lidar.channels - 1))
    azimuth = 2.0 * math.pi * np.arange(lidar.horizontal_steps) / lidar.horizontal_steps
    az, off = np.meshgrid(azimuth, off_axis, indexing="ij")
    return np.stack([np.cos(off), np.sin(off) * np.cos(az), np.sin(off) * np.sin(az)], axis=-1)


def _rotation(rpy) -> np.ndarray:
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_euler2Quat(quat, np.asarray(rpy, dtype=float), "xyz")
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


class SimLidar:
    """A spinning LiDAR: each tick casts the columns of the sweep that the tick covers, so a sweep
    takes one scan period (a tick stays short, and the points carry the sensor's motion during the
    sweep, as a real spinning LiDAR's do). A finished sweep is one scan, stamped with the sweep's
    mid time; ``step(t)`` returns the scans due for delivery (capture + the configured delay)."""

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, lidar: Lidar, cfg: LidarConfig, tick_s: float
    ) -> None:
        self.model, self.data, self.lidar, self.cfg = model, data, lidar, cfg
        self.body = model.body(lidar.link).id
        self.rays = directions(lidar)
        self.period_s = 1.0 / (cfg.rate_hz or lidar.rate_hz)
        self.ticks_per_scan = round(self.period_s / tick_s)
        if self.ticks_per_scan < 1 or not math.isclose(
            self.ticks_per_scan * tick_s, self.period_s, rel_tol=1e-9
        ):
            raise ValueError(
                f"a LiDAR scan period of {self.period_s} s is not a whole number of {tick_s} s ticks"
            )
        self.tick_s = tick_s
        self.rng = np.random.default_rng(cfg.seed)
        noise = cfg.noise
        # The mount as it truly is: the URDF's, moved and turned by the extrinsic error.
        self.mount_rot = _rotation(noise.extrinsic_rad)
        self.mount_pos = np.asarray(noise.extrinsic_m, dtype=float)
        # Everything but the robot (its geoms are in ROBOT_GEOM_GROUP).
        self.geomgroup = np.ones(6, dtype=np.uint8)
        self.geomgroup[ROBOT_GEOM_GROUP] = 0
        steps, channels = self.rays.shape[:2]
        self._dist = np.zeros((steps, channels))
        self._hit = np.zeros((steps, channels), dtype=bool)
        self._geomid = np.zeros(channels * steps, dtype=np.int32)
        self._ray_dist = np.zeros(channels * steps)
        self._jitter = (np.zeros(3), np.eye(3))
        self.seq = 0
        self._tick_in_sweep = 0
        self._sweep_start_s: float | None = None
        self._pending: list[tuple[float, Scan]] = []

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of the sensor now: the link's, the mount error, the scan's jitter."""
        d = self.data
        link_rot = d.xmat[self.body].reshape(3, 3)
        rot = link_rot @ self.mount_rot @ self._jitter[1]
        pos = d.xpos[self.body] + link_rot @ self.mount_pos + self._jitter[0]
        return pos, rot

    def _new_sweep(self, t_s: float) -> None:
        noise = self.cfg.noise
        shift = self.rng.normal(0.0, noise.pose_sigma_m, 3) if noise.pose_sigma_m > 0 else np.zeros(3)
        turn = (
            _rotation(self.rng.normal(0.0, noise.pose_sigma_rad, 3))
            if noise.pose_sigma_rad > 0
            else np.eye(3)
        )
        self._jitter = (shift, turn)
        self._sweep_start_s = t_s
        self._hit[:] = False

    def _cast(self, first: int, end: int) -> None:
        """Cast columns [first, end) of the sweep from the sensor's pose now."""
        if end <= first:
            return
        lo, hi = self.lidar.range_m
        pos, rot = self._pose()
        rays = self.rays[first:end].reshape(-1, 3)
        n = len(rays)
        mujoco.mj_multiRay(
            self.model,
            self.data,
            pos,
            (rays @ rot.T).ravel(),
            self.geomgroup,
            1,
            -1,
            self._geomid[:n],
            self._ray_dist[:n],
            None,
            n,
            hi,
        )
        dist = self._ray_dist[:n]
        self._dist[first:end] = dist.reshape(end - first, -1)
        self._hit[first:end] = ((self._geomid[:n] >= 0) & (dist >= lo) & (dist <= hi)).reshape(
            end - first, -1
        )

    def _finish(self, t_end_s: float) -> Scan:
        """The sweep's points, with the configured noise, dropout and holes."""
        noise = self.cfg.noise
        keep, dist = self._hit.copy(), self._dist.copy()
        if noise.range_sigma_m > 0.0:
            dist += self.rng.normal(0.0, noise.range_sigma_m, dist.shape)
        if noise.dropout > 0.0:
            keep &= self.rng.random(dist.shape) >= noise.dropout
        for _ in range(noise.holes):
            centre = self.rng.normal(size=3)
            keep &= self.rays @ (centre / np.linalg.norm(centre)) < math.cos(math.radians(noise.hole_deg))
        # In the sensor's own frame, which its user takes for the URDF's: the mount error is what
        # the robot does not know.
        points = (self.rays[keep] * dist[keep, None]).astype(np.float32)
        mid_s = (self._sweep_start_s + t_end_s) / 2.0
        scan = Scan(stamp_ns=round(mid_s * 1e9), seq=self.seq, points=points)
        self.seq += 1
        return self._faulty(mid_s, scan)

    def _faulty(self, t_s: float, scan: Scan) -> Scan:
        """The fault injections of ``LidarConfig``, each on the scan whose sweep holds its time."""
        cfg, half = self.cfg, self.period_s / 2

        def now(at: float | None) -> bool:
            return at is not None and abs(t_s - at) <= half

        if now(cfg.nan_at_s):
            points = scan.points.copy()
            points[:: max(1, len(points) // 100)] = np.nan
            points[1 :: max(1, len(points) // 100)] = np.inf
            return Scan(scan.stamp_ns, scan.seq, points)
        if now(cfg.empty_at_s):
            return Scan(scan.stamp_ns, scan.seq, np.zeros((0, 3), dtype=np.float32))
        if now(cfg.oversized_at_s):
            return Scan(scan.stamp_ns, scan.seq, np.tile(scan.points, (10, 1)))
        return scan

    def step(self, t_s: float) -> list[Scan]:
        """Call once per tick, after the physics, at sim time t_s: casts this tick's columns,
        closes a finished sweep, and returns the scans whose delivery time has come."""
        k = self._tick_in_sweep
        if k == 0:
            self._new_sweep(t_s)
        steps = self.lidar.horizontal_steps
        self._cast(k * steps // self.ticks_per_scan, (k + 1) * steps // self.ticks_per_scan)
        self._tick_in_sweep = (k + 1) % self.ticks_per_scan
        if self._tick_in_sweep == 0:
            stop = self.cfg.stop
            if stop is None or not stop[0] <= t_s < stop[1]:
                scan = self._finish(t_s)
                self._pending.append((t_s + self.cfg.noise.delay_s, scan))
        due = [scan for at, scan in self._pending if at <= t_s + 1e-9]
        self._pending = [(at, scan) for at, scan in self._pending if at > t_s + 1e-9]
        return due


@dataclass(frozen=True)
class TerrainTruth:
    """The scene's true surface heights on a grid (ground truth, for grading the robot's height
    map): cell (i, j) at index i + j * nx, its centre at (x0 + (i + 0.5) res, y0 + (j + 0.5) res)."""

    x0: float
    y0: float
    resolution: float
    nx: int
    ny: int
    elevation: np.ndarray  # (ny, nx) float32, m; NaN where nothing is below


def terrain_truth(
    model: mujoco.MjModel, data: mujoco.MjData, x: tuple[float, float], y: tuple[float, float], res: float
) -> TerrainTruth:
    """Heights of the highest static surface (the robot and the person excluded) under each cell
    centre, by a ray straight down from above."""
    nx, ny = round((x[1] - x[0]) / res), round((y[1] - y[0]) / res)
    group = np.ones(6, dtype=np.uint8)
    group[ROBOT_GEOM_GROUP] = 0
    top = 50.0
    down = np.array([0.0, 0.0, -1.0])
    geomid = np.zeros(1, dtype=np.int32)
    out = np.full((ny, nx), np.nan, dtype=np.float32)
    for j in range(ny):
        for i in range(nx):
            origin = np.array([x[0] + (i + 0.5) * res, y[0] + (j + 0.5) * res, top])
            dist = mujoco.mj_ray(model, data, origin, down, group, 1, -1, geomid)
            if dist >= 0:
                out[j, i] = top - dist
    return TerrainTruth(x[0], y[0], res, nx, ny, out)
