"""Build the simulated Tutu: the URDF as MuJoCo compiles it, plus the sim-only extras.

The URDF stays the single source of geometry, masses and limits. Everything MuJoCo needs beyond it
(free joint, motor armature, contact stiffness, PD actuators, IMU and foot sensors, the ground) is
added here, in steps that each touch one concern, so terrain can later be added as one more step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_URDF = REPO_ROOT / "urdf" / "tutu.urdf"

TIMESTEP_S = 0.001

# Geoms of the robot collide with the world but not with each other: the folded boot pose and the
# stand-up motion would otherwise need hand-tuned exclusions, and a real leg does not hit the trunk.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 0
WORLD_CONTYPE, WORLD_CONAFFINITY = 0, 1
# The robot's geoms are in this geom group (the rest of the scene in 0), so its LiDAR does not see
# the robot itself.
ROBOT_GEOM_GROUP = 2


@dataclass(frozen=True)
class ModelConfig:
    """Sim-only physical extras; the defaults are the tuned values the tests rely on."""

    urdf: Path = DEFAULT_URDF
    # Reflected rotor inertia of the motors (kg m^2). Go2-class gearboxes give ~0.01 at the output;
    # it also keeps the light calf stable under stiff PD at 1 kHz.
    armature: float = 0.01
    # Viscous joint friction (Nm s/rad) of the unpowered drive, so a passive leg does not swing freely.
    joint_damping: float = 0.05
    # Contact stiffness: time constant 5 ms, critically damped (MuJoCo's default 20 ms lets a
    # 15 kg robot sink visibly into the ground).
    contact_solref: tuple[float, float] = (0.005, 1.0)
    ground_friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    # Touch-sensor zone around each foot sphere (m): a bit larger than the 0.022 m foot, so the
    # contact points on its surface are inside it.
    foot_touch_radius: float = 0.026
    feet: tuple[str, ...] = ("FL_foot", "FR_foot", "RL_foot", "RR_foot")
    extra_steps: tuple = ()  # callables (spec) -> None, e.g. terrain builders


def build_spec(cfg: ModelConfig = ModelConfig()) -> mujoco.MjSpec:
    """The full MjSpec: URDF, then each sim-only step in turn."""
    spec = mujoco.MjSpec.from_file(str(cfg.urdf))
    # The URDF asks to discard visuals (its visuals repeat its collisions); that also drops unused
    # materials, so turn it off now that parsing is done, for the ground texture.
    spec.compiler.discardvisual = False
    spec.option.timestep = TIMESTEP_S
    # implicitfast integrates joint damping and the actuators' velocity term implicitly: stable with
    # kd up to several Nm s/rad on the light calf links at 1 kHz.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.body("base").add_freejoint(name="base_free")
    _add_joint_dynamics(spec, cfg)
    _set_contacts(spec, cfg)
    _add_ground(spec, cfg)
    _add_pd_actuators(spec)
    _add_sensors(spec, cfg)
    _add_visuals(spec)
    for step in cfg.extra_steps:
        step(spec)
    return spec


def build_model(cfg: ModelConfig = ModelConfig()) -> mujoco.MjModel:
    return build_spec(cfg).compile()


def hinge_joints(spec: mujoco.MjSpec) -> list:
    return [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]


def _add_joint_dynamics(spec: mujoco.MjSpec, cfg: ModelConfig) -> None:
    for joint in hinge_joints(spec):
        joint.armature = cfg.armature
        joint.damping = [cfg.joint_damping, 0.0, 0.0]  # MuJoCo 4: (linear, nonlinear terms)


def _set_contacts(spec: mujoco.MjSpec, cfg: ModelConfig) -> None:
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        geom.group = ROBOT_GEOM_GROUP
        geom.solref = cfg.contact_solref
        geom.friction = cfg.ground_friction


def _add_ground(spec: mujoco.MjSpec, cfg: ModelConfig) -> None:
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.25, 0.3, 0.35],
        rgb2=[0.4, 0.45, 0.5],
        width=256,
        height=256,
    )
    mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.worldbody.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],  # 0 = infinite plane
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
        solref=cfg.contact_solref,
        friction=cfg.ground_friction,
        material="grid",
    )


def _add_pd_actuators(spec: mujoco.MjSpec) -> None:
    """One general actuator per hinge, named after its joint.

    force = ctrl + biasprm[1]*q + biasprm[2]*qdot with gain 1. The sim writes
    ctrl = kp*q* + kd*dq* + tau_ff and biasprm[1:3] = (-kp, -kd) from the newest LowCmd, so the
    engine evaluates tau = kp(q* - q) + kd(dq* - dq) + tau_ff exactly at every physics step, also
    for kp = 0 (damping, passive). The force range is the URDF effort.
    """
    for joint in hinge_joints(spec):
        effort = float(joint.actfrcrange[1])
        act = spec.add_actuator(name=joint.name, target=joint.name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = 1.0
        act.biasprm[:3] = [0.0, 0.0, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]


def _add_sensors(spec: mujoco.MjSpec, cfg: ModelConfig) -> None:
    spec.body("imu").add_site(name="imu", size=[0.005, 0, 0])
    site = mujoco.mjtObj.mjOBJ_SITE
    for name, kind in (
        ("imu_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
        ("imu_gyro", mujoco.mjtSensor.mjSENS_GYRO),
        ("imu_acc", mujoco.mjtSensor.mjSENS_ACCELEROMETER),
    ):
        spec.add_sensor(name=name, type=kind, objtype=site, objname="imu")
    for foot in cfg.feet:
        body = spec.body(foot)
        if body is None:
            raise KeyError(f"no foot body named {foot!r} in the model")
        body.add_site(name=f"{foot}_touch", size=[cfg.foot_touch_radius, 0, 0])
        spec.add_sensor(
            name=f"{foot}_force", type=mujoco.mjtSensor.mjSENS_TOUCH, objtype=site, objname=f"{foot}_touch"
        )


def _add_visuals(spec: mujoco.MjSpec) -> None:
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960


def joint_efforts(model: mujoco.MjModel) -> dict[str, float]:
    """Actuator force limit per joint name (equals the URDF effort)."""
    return {model.actuator(i).name: float(model.actuator_forcerange[i, 1]) for i in range(model.nu)}


def actuator_ids(model: mujoco.MjModel, joint_names: list[str]) -> np.ndarray:
    """Actuator index of each joint name, in the given order; KeyError names an unknown joint."""
    ids = []
    for name in joint_names:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if i < 0:
            raise KeyError(f"no joint/actuator named {name!r} in the model")
        ids.append(i)
    return np.array(ids, dtype=int)
