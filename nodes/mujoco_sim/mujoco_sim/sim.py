"""The simulator core: one motor tick (5 ms at the profile's 200 Hz) of Tutu's "hardware" per call,
no I/O.

``Sim.step_tick(lowcmd_or_None)`` applies the command (or keeps the previous one), advances five
1 kHz physics steps with the PD evaluated inside MuJoCo, and returns the LowState of the new tick.
Motors are addressed in the driver's order (the robot profile's ``motor_order``: FR, FL, RR, RL),
mapped to MuJoCo by name. Robot facts come from the profile, ``urdf/tutu.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

import abot_msgs_py as msgs
from abot_msgs_py.profile import RobotProfile

from .grading import Grader
from .lidar import LidarConfig, Scan, SimLidar, TerrainTruth, terrain_truth
from .model import TIMESTEP_S, ModelConfig, actuator_ids, build_model
from .person import HandScene, Person

LowState = msgs.get("abot_msgs/LowState")
LowCmd = msgs.get("abot_msgs/LowCmd")

PROFILE = RobotProfile.load()

# One tick per motor period (1 / motor_hz), a whole number of physics steps.
TICK_S = PROFILE.motor_period_s
STEPS_PER_TICK = round(TICK_S / TIMESTEP_S)
if STEPS_PER_TICK < 1 or not math.isclose(STEPS_PER_TICK * TIMESTEP_S, TICK_S, rel_tol=1e-12):
    raise ValueError(f"motor_hz {PROFILE.motor_hz} is not a whole number of {TIMESTEP_S} s physics steps")

UNITREE_JOINT_ORDER = list(PROFILE.motor_order)
UNITREE_FOOT_NAMES = list(PROFILE.foot_order)

# Boot pose: the profile's `lying` (legs folded, calf against its limit), like a robot switched off.
BOOT_POSE = "lying"
# Passive settling before t = 0, so tick 0 already shows the robot at rest on the floor.
SETTLE_S = 1.0
MOTOR_TEMPERATURE_C = 30.0
# The grid of the scene's true heights (/sim/terrain, grading): the whole curriculum's extent.
TRUTH_X_M, TRUTH_Y_M, TRUTH_RES_M = (-3.0, 12.0), (-2.0, 2.0), 0.025


@dataclass(frozen=True)
class SimConfig:
    robot_joint_order: list[str] = field(default_factory=lambda: list(UNITREE_JOINT_ORDER))
    foot_names: list[str] = field(default_factory=lambda: list(UNITREE_FOOT_NAMES))
    # Firmware watchdog: no new LowCmd for this long -> damping. None disables it (lockstep, where
    # the clock only moves when commands arrive).
    watchdog_s: float | None = None
    # Nm s/rad of the damping mode (kp 0): entered when the firmware watchdog trips (realtime runs
    # only, see watchdog_s) and when a command is refused (non-finite, negative gains), in any mode.
    damping_kd: float = PROFILE.damping_kd
    model: ModelConfig = field(default_factory=ModelConfig)
    # Scripted pushes on the base (disturbances): applied as xfrc_applied at the base's CoM.
    pushes: tuple[Push, ...] = ()
    # A person holding out a hand (person.py); the model must have been built with add_person.
    person: Person | None = None
    # The robot's LiDAR (lidar.py); scans are taken with take_scans().
    lidar: LidarConfig = field(default_factory=LidarConfig)
    # Grade the rollout from this sim time (grading.py): bad impulse, footholds, energy. Ground
    # truth for evaluations; None: no grading.
    grading_from_s: float | None = None
    # Where the robot boots: x, y (m) and yaw (rad) from the scene's start, the origin.
    boot_at: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Push:
    """External force (N, world frame) on the base from sim time t_s for duration_s."""

    t_s: float
    force: tuple[float, float, float]
    duration_s: float

    def steps(self) -> tuple[int, int]:
        """[first, end) physics step indices (step k integrates from k ms): exact, no float drift."""
        first = round(self.t_s / TIMESTEP_S)
        return first, first + max(1, round(self.duration_s / TIMESTEP_S))


@dataclass(frozen=True)
class GroundTruth:
    """Base pose and twist: position/quaternion (w, x, y, z) in world, velocities in the base frame."""

    pos: np.ndarray
    quat_wxyz: np.ndarray
    lin_vel_body: np.ndarray
    ang_vel_body: np.ndarray

    def tilt_rad(self) -> float:
        """Angle between the base z axis and world up."""
        w, x, y, _ = self.quat_wxyz
        z_up = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
        return math.acos(max(-1.0, min(1.0, z_up)))


class Sim:
    def __init__(self, cfg: SimConfig = SimConfig()) -> None:
        self.cfg = cfg
        self.model = build_model(cfg.model)
        self.data = mujoco.MjData(self.model)
        if len(cfg.robot_joint_order) != 12 or len(set(cfg.robot_joint_order)) != 12:
            raise ValueError("robot_joint_order must name 12 distinct joints")
        self.act = actuator_ids(self.model, cfg.robot_joint_order)  # robot index -> actuator
        try:
            self._boot_q = np.array(PROFILE.pose(BOOT_POSE, cfg.robot_joint_order))
        except ValueError as exc:  # a joint the profile's poses do not cover: a joint-order problem
            raise KeyError(str(exc)) from exc
        self.qadr = self.model.jnt_qposadr[self.model.actuator_trnid[self.act, 0]]
        self.dadr = self.model.jnt_dofadr[self.model.actuator_trnid[self.act, 0]]
        self.foot_sensors = [self._sensor_adr(f"{foot}_force") for foot in cfg.foot_names]
        self.imu = {k: self._sensor_adr(f"imu_{k}") for k in ("quat", "gyro", "acc")}
        self.tick = 0
        self.rejected_cmds = 0
        self.watchdog_tripped = False
        self._last_cmd_tick: int | None = None
        self._base = self.model.body("base").id
        self._pushes = [(*p.steps(), np.array(p.force, dtype=float)) for p in cfg.pushes]
        self._boot()
        self.hand = HandScene(self.model, self.data, cfg.person, PROFILE) if cfg.person is not None else None
        if self.hand is not None:
            mujoco.mj_forward(self.model, self.data)
        if cfg.lidar.enabled and PROFILE.lidar is None:
            raise ValueError(f"the LiDAR is enabled but {PROFILE.path} has no `lidar` section")
        self.lidar = (
            SimLidar(self.model, self.data, PROFILE.lidar, cfg.lidar, TICK_S) if cfg.lidar.enabled else None
        )
        self._scans: list[Scan] = []
        # The scene's true heights, computed once, only when something grades against them.
        self.truth: TerrainTruth | None = None
        if cfg.lidar.enabled or cfg.grading_from_s is not None:
            self.truth = terrain_truth(self.model, self.data, TRUTH_X_M, TRUTH_Y_M, TRUTH_RES_M)
        self.grader = (
            Grader(
                self.model,
                self.data,
                self.truth,
                list(cfg.foot_names),
                self.foot_sensors,
                self.dadr,
                self.act,
                TIMESTEP_S,
            )
            if cfg.grading_from_s is not None
            else None
        )

    def _sensor_adr(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if i < 0:
            raise KeyError(f"no sensor {name!r} (is {name.rsplit('_', 1)[0]!r} a foot of the model?)")
        return int(self.model.sensor_adr[i])

    @property
    def time_s(self) -> float:
        return self.tick * TICK_S

    # --- boot -------------------------------------------------------------------------------------

    def _boot(self) -> None:
        """Deterministic power-on state: legs folded, dropped from just above the floor, motors off,
        left to settle passively; then the clock is set to 0."""
        d = self.data
        x, y, yaw = self.cfg.boot_at
        d.qpos[0:2] = [x, y]
        d.qpos[3:7] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
        self.place(BOOT_POSE)  # keeps x, y and the heading
        self._set_passive()
        for _ in range(round(SETTLE_S / TIMESTEP_S)):
            mujoco.mj_step(self.model, d)
        d.time = 0.0
        mujoco.mj_forward(self.model, d)

    def place(self, pose: str) -> None:
        """Legs in the profile's `pose`, the base level and at rest, lowered onto the ground where
        it is (x, y and heading kept). The boot, a righting, and training's resets use it."""
        d = self.data
        w, x, y, z = d.qpos[3:7]
        # Where the body's x axis points, projected on the ground (any tilt, lying on its back too).
        heading = np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        d.qpos[3:7] = [np.cos(heading / 2.0), 0.0, 0.0, np.sin(heading / 2.0)]
        d.qvel[0:6] = 0.0
        d.qvel[self.dadr] = 0.0
        d.qpos[self.qadr] = PROFILE.pose(pose, self.cfg.robot_joint_order)
        d.qpos[2] = 0.0
        mujoco.mj_kinematics(self.model, d)
        # Lift so the lowest bounding sphere of any robot geom just clears the ground (the robot's
        # geoms: those of the bodies under `base`, not a person's).
        bodies = self.model.geom_bodyid
        robot = (bodies > 0) & (self.model.body_rootid[bodies] == self._base)
        lowest = np.min(d.geom_xpos[robot, 2] - self.model.geom_rbound[robot])
        d.qpos[2] = -lowest + 0.002 + self._ground_height()

    def right(self) -> None:
        """A helping hand: the robot, tipped over, is set back on its belly where it lies, legs
        folded as at boot (what a person does for a real robot that cannot stand up by itself).
        Only ``abot soak`` asks for it (/sim/right); the clock and the motors' commands go on."""
        self.place(BOOT_POSE)
        mujoco.mj_forward(self.model, self.data)

    def _ground_height(self) -> float:
        """Height of the terrain under the boot position (0 on flat ground; raised boot areas of
        some scenes): a ray straight down from above, cast with the robot moved far below."""
        if self.model.ngeom == 0 or not np.any(self.model.geom_bodyid == 0):
            return 0.0
        d = self.data
        z = d.qpos[2]
        d.qpos[2] = -1000.0
        mujoco.mj_kinematics(self.model, d)
        geomid = np.zeros(1, dtype=np.int32)
        top = 100.0
        dist = mujoco.mj_ray(
            self.model,
            d,
            np.array([d.qpos[0], d.qpos[1], top]),
            np.array([0.0, 0.0, -1.0]),
            None,
            1,
            -1,
            geomid,
        )
        d.qpos[2] = z
        mujoco.mj_kinematics(self.model, d)
        return 0.0 if dist < 0 else top - dist

    # --- command ----------------------------------------------------------------------------------

    def _set_gains(
        self, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, ff: np.ndarray
    ) -> None:
        # force = ctrl - kp*q - kd*qdot; see model._add_pd_actuators.
        self.data.ctrl[self.act] = kp * q + kd * dq + ff
        self.model.actuator_biasprm[self.act, 1] = -kp
        self.model.actuator_biasprm[self.act, 2] = -kd

    def _set_passive(self) -> None:
        z = np.zeros(12)
        self._set_gains(z, z, z, z, z)

    def _set_damping(self) -> None:
        z = np.zeros(12)
        self._set_gains(z, z, z, np.full(12, self.cfg.damping_kd), z)

    def apply(self, cmd) -> None:
        """Take a LowCmd as the motors' new setpoint. A non-finite one is rejected: damping."""
        self._last_cmd_tick = self.tick
        self.watchdog_tripped = False
        if cmd.mode != LowCmd.MODE_SERVO:
            if cmd.mode != LowCmd.MODE_PASSIVE:
                self.rejected_cmds += 1  # an unknown mode: motors off, and say so
            self._set_passive()
            return
        a = np.array([[m.q, m.dq, m.kp, m.kd, m.tau_ff] for m in cmd.motor_cmd], dtype=float)
        # Like a motor driver: non-finite values, negative gains (they pump energy in) or a control
        # value that overflows are refused, and the motors damp.
        with np.errstate(over="ignore", invalid="ignore"):
            ctrl = a[:, 2] * a[:, 0] + a[:, 3] * a[:, 1] + a[:, 4]
        if not (np.all(np.isfinite(a)) and np.all(a[:, 2:4] >= 0.0) and np.all(np.isfinite(ctrl))):
            self.rejected_cmds += 1
            self._set_damping()
            return
        self._set_gains(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])

    def _check_watchdog(self) -> None:
        if self.cfg.watchdog_s is None or self._last_cmd_tick is None or self.watchdog_tripped:
            return
        if (self.tick - self._last_cmd_tick) * TICK_S >= self.cfg.watchdog_s:
            self.watchdog_tripped = True
            self._set_damping()

    # --- step -------------------------------------------------------------------------------------

    def step_tick(self, cmd=None):
        """Apply cmd (None: keep the previous setpoint), advance one tick, return its LowState."""
        if cmd is not None:
            self.apply(cmd)
        self._check_watchdog()
        for i in range(STEPS_PER_TICK):
            if self._pushes:
                self._apply_pushes(self.tick * STEPS_PER_TICK + i)
            if self.hand is not None:
                self.hand.apply_arm((self.tick * STEPS_PER_TICK + i) * TIMESTEP_S)
            mujoco.mj_step(self.model, self.data)
            if self.grader is not None and self.data.time >= self.cfg.grading_from_s:
                self.grader.physics_step()
        # mj_step evaluates sensors and actuator forces before integrating: recompute them at the
        # new state so the LowState's IMU, foot forces and tau_est belong to the same instant as q.
        mujoco.mj_forward(self.model, self.data)
        self.tick += 1
        if self.grader is not None and self.time_s >= self.cfg.grading_from_s:
            self.grader.tick()
        if self.lidar is not None:
            self._scans.extend(self.lidar.step(self.time_s))
        return self.lowstate()

    def take_scans(self) -> list[Scan]:
        """The LiDAR scans delivered since the last call (none without a LiDAR)."""
        scans, self._scans = self._scans, []
        return scans

    def _apply_pushes(self, step: int) -> None:
        force = np.zeros(3)
        for first, end, f in self._pushes:
            if first <= step < end:
                force += f
        self.data.xfrc_applied[self._base, :3] = force

    def lowstate(self):
        d, s = self.data, self.data.sensordata
        msg = LowState()
        sec, nsec = divmod(self.tick * round(TICK_S * 1e9), 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.header.frame_id = "base"
        msg.seq = self.tick
        for i, m in enumerate(msg.motor_state):
            m.q = float(d.qpos[self.qadr[i]])
            m.dq = float(d.qvel[self.dadr[i]])
            m.tau_est = float(d.actuator_force[self.act[i]])
            m.temperature = MOTOR_TEMPERATURE_C
        qa = self.imu["quat"]
        o = msg.imu_orientation
        o.w, o.x, o.y, o.z = (float(v) for v in s[qa : qa + 4])
        _set_vec(msg.imu_angular_velocity, s, self.imu["gyro"])
        _set_vec(msg.imu_linear_acceleration, s, self.imu["acc"])
        msg.foot_force = [float(s[a]) for a in self.foot_sensors]
        msg.foot_names = list(self.cfg.foot_names)
        return msg

    def ground_truth(self) -> GroundTruth:
        d = self.data
        quat = d.qpos[3:7].copy()
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        # Free joint: qvel[0:3] is the world-frame linear velocity, qvel[3:6] the body-frame angular.
        lin_body = rot.reshape(3, 3).T @ d.qvel[0:3]
        return GroundTruth(d.qpos[0:3].copy(), quat, lin_body, d.qvel[3:6].copy())

    def joint_positions(self) -> np.ndarray:
        """q in the robot's joint order."""
        return self.data.qpos[self.qadr].copy()


def _set_vec(vec, sensordata: np.ndarray, adr: int) -> None:
    vec.x, vec.y, vec.z = (float(v) for v in sensordata[adr : adr + 3])
