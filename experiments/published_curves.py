#!/usr/bin/env python3
"""The published TD3 learning curves as one CSV of figures, for report.py to read results against.

    python experiments/published_curves.py TD3_REPO [--out experiments/published/td3_fujimoto2018.csv]

TD3_REPO is a checkout of Fujimoto's TD3 repository (github.com/sfujim/TD3), whose ``learning_curves/<Env>/``
holds the paper's curves: one NumPy array of 201 evaluations per seed (10 seeds, Gym -v1 MuJoCo envs, MuJoCo
1.50), each the mean return of 10 deterministic episodes, the first before any training and one every 5,000
steps after it. The CSV holds, per env and evaluation step, the number of seeds and their mean, median, minimum
and maximum: figures read off the arrays, not the arrays themselves. Its env column uses spgjax's env names.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import sys

import numpy as np

# The repository's folder names -> spgjax's env names (the Brax robots of the same tasks).
FOLDERS = {"HalfCheetah": "halfcheetah", "Hopper": "hopper", "Walker": "walker2d", "Ant": "ant",
           "Reacher": "reacher", "InvertedPendulum": "inverted_pendulum",
           "InvertedDoublePendulum": "inverted_double_pendulum"}
EVAL_EVERY = 5_000  # the repository's README: an evaluation every 5,000 time steps, the first at step 0
SOURCE = ("Fujimoto, van Hoof, Meger 2018, TD3 paper's learning curves (github.com/sfujim/TD3 learning_curves/, "
          "Gym -v1, MuJoCo 1.50, 10 deterministic episodes per evaluation)")
DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "published", "td3_fujimoto2018.csv")


def rows(repo: str) -> list[dict]:
    out = []
    for folder, env in FOLDERS.items():
        files = sorted(glob.glob(os.path.join(repo, "learning_curves", folder, "*.npy")))
        if not files:
            continue
        curves = np.stack([np.load(f) for f in files])  # [seeds, evaluations]
        for index in range(curves.shape[1]):
            values = curves[:, index]
            out.append(dict(env=env, step=index * EVAL_EVERY, seeds=len(files), mean=f"{values.mean():.1f}",
                            median=f"{np.median(values):.1f}", min=f"{values.min():.1f}", max=f"{values.max():.1f}"))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("repo", help="a checkout of github.com/sfujim/TD3")
    parser.add_argument("--out", default=DEFAULT_OUT, help="the CSV to write (default: experiments/published/"
                                                           "td3_fujimoto2018.csv)")
    args = parser.parse_args(argv)
    table = rows(args.repo)
    if not table:
        print(f"published_curves.py: error: no learning_curves/<Env>/*.npy under {args.repo}", file=sys.stderr)
        return 2
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", newline="") as f:
        f.write(f"# {SOURCE}\n")
        writer = csv.DictWriter(f, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    print(f"published_curves.py: wrote {len(table)} rows to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
