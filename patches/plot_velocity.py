"""Plots commanded vs achieved base velocity from `abot eval locomotion`'s velocity.csv.

Usage: python tools/plot_velocity.py velocity.csv velocity.png
"""

import csv
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(csv_path: str, png_path: str) -> None:
    runs: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            run = runs[row["run"]]
            for key in ("t", "cmd_vx", "cmd_vy", "vx", "vy"):
                run[key].append(float(row[key]))
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.6 * len(runs)), squeeze=False)
    for ax, (name, run) in zip(axes[:, 0], runs.items(), strict=True):
        ax.plot(run["t"], run["cmd_vx"], "k--", lw=1, label="commanded v_x")
        ax.plot(run["t"], run["vx"], "C0", lw=1, label="achieved v_x")
        ax.plot(run["t"], run["cmd_vy"], "k:", lw=1, label="commanded v_y")
        ax.plot(run["t"], run["vy"], "C1", lw=1, label="achieved v_y")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("m/s")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("sim time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
