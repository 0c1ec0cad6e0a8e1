"""MuJoCo stand-in for the Tutu robot's hardware: see ../README.md."""

import os
from pathlib import Path

_LOOPBACK = Path(__file__).resolve().parents[3] / "launch_configs" / "cyclonedds-loopback.xml"

# Pin DDS to loopback unless the caller chose a config: must be set before cyclonedds creates a
# domain, and every import path of this package (node, tests) passes through here first.
if not os.environ.get("CYCLONEDDS_URI"):
    os.environ["CYCLONEDDS_URI"] = _LOOPBACK.as_uri()
# Headless offscreen rendering (--snapshot) needs EGL, chosen when mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
