"""What every DAgger trainer here does after a round and at the end (locomotion.py, tracking.py):
the aggregated data, the round's line, the resumable checkpoint, the metrics files, and the
finished policy folder's record of how it was made."""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np


def aggregate(work: Path, r: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Saves round `r`'s data and returns all rounds' so far (observations, labels)."""
    np.savez_compressed(work / f"data-{r}.npz", obs=x, actions=y)
    data = [np.load(work / f"data-{k}.npz") for k in range(r + 1)]
    return np.concatenate([d["obs"] for d in data]), np.concatenate([d["actions"] for d in data])


def print_row(row: dict) -> None:
    print("  " + "  ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))


def save(work: Path, rows: list[dict], checkpoint: Path, arrays: dict, plot) -> None:
    """The checkpoint (`arrays`: numpy arrays and scalars by name), metrics.json, metrics.csv
    (the scalar fields) and the curves (`plot(rows, path)`)."""
    np.savez(checkpoint, **arrays)
    (work / "metrics.json").write_text(json.dumps(rows, indent=1))
    fields = [k for k, v in rows[0].items() if not isinstance(v, list | dict)]
    with open(work / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    plot(rows, work / "curves.png")


# The round kept: (its score, lower is better; its number; its parameters).
Best = tuple[tuple[float, float], int, dict]


def end_round(
    work: Path,
    rows: list[dict],
    row: dict,
    score: tuple,
    best: Best | None,
    params: dict,
    started: float,
    plot,
    **extra,
) -> Best:
    """Keeps the round if its student did best on its own check (`score`: fewest falls, then the
    least error), prints and records its line, and saves the checkpoint (the parameters, the
    kept round's, and `extra` arrays by name) and the metrics."""
    r = row["round"] - 1
    if best is None or score < best[0]:
        best = (score, r + 1, dict(params))
    row["best_round"] = best[1]
    rows.append(row)
    print_row(row)
    arrays = dict(
        round=r,
        elapsed_s=time.monotonic() - started,
        best_round=best[1],
        best_falls=best[0][0],
        best_error=best[0][1],
        **{f"p_{k}": v for k, v in params.items()},
        **{f"b_{k}": v for k, v in best[2].items()},
        **extra,
    )
    save(work, rows, work / "checkpoint.npz", arrays, plot)
    return best


def resume(work: Path):
    """The checkpoint of the last finished round: (parameters, the file's arrays, the kept round,
    the next round, the minutes so far in seconds, the metrics rows)."""
    ck = np.load(work / "checkpoint.npz", allow_pickle=False)
    params = {k[2:]: ck[k] for k in ck.files if k.startswith("p_")}
    kept = {k[2:]: ck[k] for k in ck.files if k.startswith("b_")}
    best = ((float(ck["best_falls"]), float(ck["best_error"])), int(ck["best_round"]), kept)
    rows = json.loads((work / "metrics.json").read_text())
    return params, ck, best, int(ck["round"]) + 1, float(ck["elapsed_s"]), rows


def finish(out: Path, work: Path, provenance: dict, rows: list[dict]) -> None:
    """Copies the curves and metrics beside the exported policy and writes training.json."""
    for name in ("curves.png", "metrics.csv"):
        if (work / name).exists():
            shutil.copyfile(work / name, out / name)
    (out / "training.json").write_text(json.dumps(provenance | {"rounds": rows}, indent=1) + "\n")


def cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x{os.cpu_count()}"
    except OSError:
        pass
    return "unknown"
