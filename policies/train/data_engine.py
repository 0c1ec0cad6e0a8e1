"""The data engine in miniature (report §2): procedural clips, physically validated.

    .venv/bin/python -m policies.train.data_engine OUT [--count N] [--seed S]

`make_motions --generate` writes N clips of the seeded procedural generator
(nodes/motions/src/procedural.rs: random base poses, rhythms and paw lifts, whole-body IK, the
library's static-feasibility and validity checks, an annotation from the parameters). Then the
report's physical-validation filter: each clip is played by the teacher (the `reference` backend)
in the sim on the nominal robot, and kept only if it completes without a fall and without
diverging (the joint error to the clip stays under the bounds below). The folder's index.yaml is
rewritten with the kept clips; `refused.yaml` names the others and why. The folder is then a
motion library like `motions/` (the tracker's and the arbiter's `motions` parameter).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from . import env, tracking_env

MAKE_MOTIONS = env.REPO / "target" / "release" / "make_motions"
# Divergence: the teacher's RMS joint error to the clip, mean over the clip and worst instant
# (rad). On the curated library it tracks at 3-6 mrad mean.
MEAN_ERROR_RAD = 0.03
WORST_ERROR_RAD = 0.1


def _validate(job: tuple[str, str]) -> dict:
    folder, clip = job
    ep = tracking_env.rollout(None, None, clip, 0, 1.0, env.Randomization.none(), False, folder)
    err = np.asarray(ep.joint_error) if ep.joint_error else np.array([np.inf])
    why = ""
    if ep.fell:
        why = "the teacher fell"
    elif err.mean() > MEAN_ERROR_RAD or err.max() > WORST_ERROR_RAD:
        why = f"the teacher diverged (joint error mean {err.mean():.3f}, worst {err.max():.3f} rad)"
    return {"clip": clip, "why": why, "mean": float(err.mean()), "worst": float(err.max())}


def make(folder: Path, count: int, seed: int, workers: int | None = None) -> list[str]:
    """Generates `count` candidates into `folder`, validates them, keeps what passes; returns the
    kept clips' names."""
    if not MAKE_MOTIONS.exists():
        raise FileNotFoundError(f"{MAKE_MOTIONS}: build the workspace first (cargo build --release)")
    subprocess.run(
        [str(MAKE_MOTIONS), "--generate", str(count), "--seed", str(seed), str(folder)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    index_path = folder / "index.yaml"
    header = "".join(
        line for line in index_path.read_text().splitlines(keepends=True) if line.startswith("#")
    )
    index = yaml.safe_load(index_path.read_text())
    jobs = [(str(folder), c["name"]) for c in index["clips"]]
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers or os.cpu_count() or 1) as pool:
        results = list(pool.imap(_validate, jobs))
    refused = {r["clip"]: r["why"] for r in results if r["why"]}
    kept = [c for c in index["clips"] if c["name"] not in refused]
    for c in index["clips"]:
        if c["name"] in refused:
            (folder / c["file"]).unlink()
    index["clips"] = kept
    note = f"# Physically validated (policies/train/data_engine.py): {len(kept)} of {len(results)} kept.\n"
    index_path.write_text(header + note + yaml.safe_dump(index, sort_keys=False))
    (folder / "refused.yaml").write_text(yaml.safe_dump(refused, sort_keys=True))
    return [c["name"] for c in kept]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    kept = make(args.out, args.count, args.seed)
    print(f"{len(kept)} of {args.count} clips kept in {args.out} (refused: {args.out / 'refused.yaml'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
