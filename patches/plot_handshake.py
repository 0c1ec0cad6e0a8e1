"""Plots the active paw against the person's hand through each reach of `abot eval handshake`
(paths.csv): side view (x forward, z up) and top view (x, y), world frame.

Usage: python tools/plot_handshake.py paths.csv paths.png
"""

import csv
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(csv_path: str, png_path: str) -> None:
    trials: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            trial = trials[row["trial"]]
            for key in ("paw_x", "paw_y", "paw_z", "hand_x", "hand_y", "hand_z"):
                trial[key].append(float(row[key]))
    fig, axes = plt.subplots(len(trials), 2, figsize=(10, 3.2 * len(trials)), squeeze=False)
    for (side, top), (name, t) in zip(axes, trials.items(), strict=True):
        for ax, (a, b), label in ((side, ("x", "z"), "side"), (top, ("x", "y"), "top")):
            ax.plot(t[f"paw_{a}"], t[f"paw_{b}"], "C0", lw=1, label="active paw")
            ax.plot(t[f"hand_{a}"], t[f"hand_{b}"], "C3", lw=1, label="hand")
            ax.plot(t[f"hand_{a}"][:1], t[f"hand_{b}"][:1], "C3o", ms=4)
            ax.set_xlabel(f"{a} (m)")
            ax.set_ylabel(f"{b} (m)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"trial {name}: {label} view", fontsize=9)
        side.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
