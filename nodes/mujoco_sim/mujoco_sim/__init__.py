"""MuJoCo stand-in for the Tutu robot's hardware: see ../README.md."""

import os
from pathlib import Path

_CONFIGS = Path(__file__).resolve().parents[3] / "launch_configs"

# Pin DDS to loopback unless the caller chose a config, before either DDS stack starts: every import
# path of this package (node, tests) passes through here first. The node is rclpy (Fast DDS,
# `ros.py`); the tests' own clients of it are cyclonedds.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(_CONFIGS / "fastdds-loopback.xml"))
if not os.environ.get("CYCLONEDDS_URI"):
    os.environ["CYCLONEDDS_URI"] = (_CONFIGS / "cyclonedds-loopback.xml").as_uri()
# Headless offscreen rendering (--snapshot) needs EGL, chosen when mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
