"""Offscreen pictures of the sim, so a person can see the robot (``MUJOCO_GL=egl``, set by the package)."""

from __future__ import annotations

import zlib
from pathlib import Path

import mujoco
import numpy as np

from .sim import Sim


def render(sim: Sim, width: int = 960, height: int = 720) -> np.ndarray:
    """RGB image from a camera tracking the base, front-left and slightly above it."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = sim.model.body("base").id
    cam.distance, cam.azimuth, cam.elevation = 1.3, 135.0, -20.0
    with mujoco.Renderer(sim.model, height=height, width=width) as renderer:
        renderer.update_scene(sim.data, camera=cam)
        return renderer.render()


def snapshot(sim: Sim, path: str | Path) -> None:
    write_png(path, render(sim))


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    """Minimal PNG writer (8-bit RGB), to avoid an imaging dependency for one picture."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].astype(np.uint8).tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        body = tag + data
        return len(data).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")

    header = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
    Path(path).write_bytes(png + chunk(b"IEND", b""))
