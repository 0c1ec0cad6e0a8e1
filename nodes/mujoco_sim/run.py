#!/usr/bin/env python3
"""Launcher entry: ``python nodes/mujoco_sim/run.py --params FILE`` (no PYTHONPATH needed)."""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parents[1] / "msgs" / "python")]

from mujoco_sim.__main__ import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
