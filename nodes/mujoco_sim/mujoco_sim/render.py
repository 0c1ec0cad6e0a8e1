"""Offscreen pictures of the sim, so a person can see the robot (``MUJOCO_GL=egl``, set by the package)."""

from __future__ import annotations

import logging
import shutil
import subprocess
import zlib
from pathlib import Path

import mujoco
import numpy as np

from .sim import TICK_S, Sim
from .terrain import FEATURE_X

log = logging.getLogger("mujoco_sim")
CAMERAS = ("track", "wide")


def camera(sim: Sim, kind: str = "track") -> mujoco.MjvCamera:
    """ "track": close, front-left of the base, following it. "wide": fixed, from behind-right,
    framing the robot and the scene's feature ahead of it."""
    cam = mujoco.MjvCamera()
    if kind == "track":
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = sim.model.body("base").id
        cam.distance, cam.azimuth, cam.elevation = 1.3, 135.0, -20.0
    elif kind == "wide":
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = [FEATURE_X + 1.0, 0.0, 0.5 * float(sim.data.qpos[2])]  # raised boot: look down
        cam.distance, cam.azimuth, cam.elevation = 5.5, 60.0, -25.0
    else:
        raise ValueError(f"camera must be one of {CAMERAS}, got {kind!r}")
    return cam


def render(sim: Sim, width: int = 960, height: int = 720, kind: str = "track") -> np.ndarray:
    """RGB image of the current state."""
    with mujoco.Renderer(sim.model, height=height, width=width) as renderer:
        renderer.update_scene(sim.data, camera=camera(sim, kind))
        return renderer.render()


def snapshot(sim: Sim, path: str | Path, kind: str = "track") -> None:
    write_png(path, render(sim, kind=kind))


def video(sim: Sim, path: str | Path, seconds: float, fps: int = 25, kind: str = "track") -> Path:
    """Run the sim passively (no LowCmd; scripted pushes still act) for `seconds` and record it.

    ``*.mp4`` is encoded by an ``ffmpeg`` executable on PATH when there is one (no Python package
    ships an encoder in this venv); otherwise, and for any other path, the frames are written as
    ``frame_00000.png ...`` into a folder (``X.mp4`` -> ``X_frames/``). Returns what was written.
    """
    path = Path(path)
    width, height = 640, 480
    ticks_per_frame = max(1, round(1.0 / (fps * TICK_S)))
    frames = max(1, round(seconds * fps))
    ffmpeg = shutil.which("ffmpeg") if path.suffix == ".mp4" else None
    if path.suffix == ".mp4" and ffmpeg is None:
        log.warning("no ffmpeg on PATH to encode %s: writing PNG frames instead", path)
    out = path if ffmpeg else (path.with_name(path.stem + "_frames") if path.suffix == ".mp4" else path)
    enc = None
    if ffmpeg:
        cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"]
        cmd += ["-s", f"{width}x{height}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p", str(path)]
        enc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    else:
        out.mkdir(parents=True, exist_ok=True)
    with mujoco.Renderer(sim.model, height=height, width=width) as renderer:
        for k in range(frames):
            if k:
                for _ in range(ticks_per_frame):
                    sim.step_tick(None)
            renderer.update_scene(sim.data, camera=camera(sim, kind))
            rgb = renderer.render()
            if enc:
                enc.stdin.write(rgb.tobytes())
            else:
                write_png(out / f"frame_{k:05d}.png", rgb)
    if enc:
        enc.stdin.close()
        if enc.wait() != 0:
            raise RuntimeError(f"ffmpeg failed writing {path}")
    return out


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
