"""Plots `abot eval terrain`'s results in its output folder: success against level for each terrain
and method (success_by_level.csv -> success_by_level.png), and the height map under the robot that
one rollout kept (height_map.csv -> height_map.png, if there is one).

Usage: python tools/plot_terrain.py OUT_DIR
"""

import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def success_by_level(out: Path) -> None:
    rows: dict[str, dict[str, list[tuple[int, float]]]] = defaultdict(lambda: defaultdict(list))
    with open(out / "success_by_level.csv", newline="") as f:
        for row in csv.DictReader(f):
            rows[row["terrain"]][row["method"]].append((int(row["level"]), float(row["success_pct"])))
    if not rows:
        return
    cols = min(4, len(rows))
    nrows = math.ceil(len(rows) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 2.8 * nrows), squeeze=False)
    for ax, (terrain, methods) in zip(axes.flat, rows.items(), strict=False):
        for k, (method, points) in enumerate(sorted(methods.items())):
            levels, success = zip(*sorted(points), strict=True)
            ax.plot(levels, success, f"C{k}o-", ms=4, lw=1, label=method)
        ax.set_title(terrain, fontsize=9)
        ax.set_xlim(-0.5, 9.5)
        ax.set_ylim(-5, 105)
        ax.set_xlabel("level")
        ax.set_ylabel("success (%)")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(rows) :]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(out / "success_by_level.png", dpi=90)


def height_map(out: Path) -> None:
    path = out / "height_map.csv"
    if not path.exists():
        return
    with open(path) as f:
        title = f.readline().lstrip("# ").strip()
        cells = list(csv.DictReader(f))
    nx = 1 + max(int(c["i"]) for c in cells)
    ny = 1 + max(int(c["j"]) for c in cells)
    grid = np.full((ny, nx), np.nan)
    for c in cells:
        grid[int(c["j"]), int(c["i"])] = float(c["elevation_m"])
    fig, ax = plt.subplots(figsize=(6, 4))
    image = ax.imshow(grid, origin="lower", cmap="viridis", interpolation="nearest")
    ax.set_xlabel("i (along the heading)")
    ax.set_ylabel("j (to the left)")
    ax.set_title(title, fontsize=8)
    fig.colorbar(image, ax=ax, label="elevation (m, odometry frame)")
    fig.tight_layout()
    fig.savefig(out / "height_map.png", dpi=90)


if __name__ == "__main__":
    out_dir = Path(sys.argv[1])
    success_by_level(out_dir)
    height_map(out_dir)
