"""Plots commanded vs achieved velocity of every envelope cell and random command from
`abot eval locomotion`'s envelope.csv: one panel per axis (v_x, v_y, yaw rate), the grid's cells
and the sequences' commands apart, the ideal line dashed; and the commands in the (v_x, v_y) plane.

Usage: python tools/plot_envelope.py envelope.csv envelope.png
"""

import csv
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

AXES = [("cmd_vx", "vx", "v_x (m/s)"), ("cmd_vy", "vy", "v_y (m/s)"), ("cmd_wz", "wz", "yaw rate (rad/s)")]


def main(csv_path: str, png_path: str) -> None:
    with open(csv_path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if "silence" not in r["label"]]
    fig, panels = plt.subplots(1, 4, figsize=(17, 4.2))
    for kind, style in (("segment", dict(c="C1", s=10, alpha=0.5)), ("cell", dict(c="C0", s=28, marker="s"))):
        chosen = [r for r in rows if r["kind"] == kind and not math.isnan(float(r["vx"]))]
        label = "grid cell" if kind == "cell" else "random command"
        for ax, (cmd, got, title) in zip(panels[:3], AXES, strict=True):
            ax.scatter([float(r[cmd]) for r in chosen], [float(r[got]) for r in chosen], label=label, **style)
            ax.set_title(title, fontsize=9)
        fell = [r for r in chosen if r["fell"] == "true"]
        panels[3].scatter(
            [float(r["cmd_vx"]) for r in chosen], [float(r["cmd_vy"]) for r in chosen], label=label, **style
        )
        if fell:
            panels[3].scatter(
                [float(r["cmd_vx"]) for r in fell], [float(r["cmd_vy"]) for r in fell], c="red", marker="x"
            )
    for ax in panels[:3]:
        lo, hi = ax.get_xlim()
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel("commanded")
        ax.set_ylabel("achieved (mean over the settled part)")
        ax.grid(alpha=0.3)
    panels[3].set_title("commands in (v_x, v_y); red x: fell", fontsize=9)
    panels[3].set_xlabel("v_x (m/s)")
    panels[3].set_ylabel("v_y (m/s)")
    panels[3].grid(alpha=0.3)
    panels[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
