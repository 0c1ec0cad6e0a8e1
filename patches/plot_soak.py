"""Plots `abot soak`'s resources.csv: RSS and CPU of every node of the graph over the soak, one
line per node (a restarted node continues its line with a gap), with the node kills and stops of
actions.csv marked as vertical lines.

Usage: python tools/plot_soak.py resources.csv actions.csv soak.png
"""

import csv
import math
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(resources: str, actions: str, png: str) -> None:
    series: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    with open(resources, newline="") as f:
        for row in csv.DictReader(f):
            s = series[row["node"]]
            # A new pid starts a new life: break the line there.
            if s["pid"] and s["pid"][-1] != float(row["pid"]):
                for key in ("t", "rss", "cpu"):
                    s[key].append(math.nan)
                s["pid"].append(math.nan)
            s["pid"].append(float(row["pid"]))
            s["t"].append(float(row["t_s"]) / 60.0)
            s["rss"].append(float(row["rss_mb"]))
            s["cpu"].append(float(row["cpu_pct"]))
    faults = []
    with open(actions, newline="") as f:
        for row in csv.DictReader(f):
            if row["action"].startswith(("kill_", "stop_")):
                faults.append((float(row["t_s"]) / 60.0, row["action"].startswith("kill_")))
    fig, (rss, cpu) = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for node, s in sorted(series.items()):
        rss.plot(s["t"], s["rss"], label=node, lw=1.2)
        cpu.plot(s["t"], s["cpu"], label=node, lw=0.8)
    for t, kill in faults:
        for ax in (rss, cpu):
            ax.axvline(t, color="red" if kill else "orange", lw=0.4, alpha=0.5)
    rss.set_ylabel("RSS (MB)")
    cpu.set_ylabel("CPU (% of one core)")
    cpu.set_xlabel("soak time (min); red: a node killed, orange: stopped and continued")
    rss.legend(fontsize=7, ncol=4, loc="upper left")
    rss.set_title("abot soak: per-node memory and CPU", fontsize=10)
    for ax in (rss, cpu):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:4])
