#!/usr/bin/env python3
"""A markdown table of evaluate.py's reward terms: one row per run (named by its folder), each figure the
mean over the run's seeds.

    python experiments/evaluate.py --run RUN_DIR --reward-terms --json RUN.json     # for each run, then
    python experiments/reward_terms_table.py RUN.json... [--out TABLE.md]

Rows are grouped by env and training step, in the order the files are given; the columns are the terms of the
group's env (evaluate.py's --reward-terms: the return, each reward term's episode sum, what the terms leave of the
return, the episode length, the actions' mean |a| and the fraction of action components at the bound).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

PROG = "reward_terms_table.py"


def fail(message: str):
    sys.stderr.write(f"{PROG}: error: {message}\n")
    raise SystemExit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message):
        fail(message)


def read(path: str) -> dict:
    try:
        with open(path) as f:
            report = json.load(f)
    except (OSError, ValueError) as err:
        fail(f"{path!r}: {err}")
    seeds = report.get("per_seed") if isinstance(report, dict) else None
    if not seeds or not all(isinstance(s, dict) and "reward_terms" in s for s in seeds):
        fail(f"{path!r} is not an evaluate.py --json report with --reward-terms")
    return report


def run_name(path: str) -> str:
    """The run folder's name (evaluate.py records the policy file or the folder)."""
    path = os.path.normpath(path)
    return os.path.basename(os.path.dirname(path) if path.endswith(".npz") else path)


def table(reports: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for report in reports:
        groups.setdefault((report["env"], report["step"]), []).append(report)
    lines = []
    for (env, step), members in groups.items():
        names = list(members[0]["per_seed"][0]["reward_terms"])
        lines += [f"{env}, {step} steps ({members[0]['episodes']} episodes per seed; mean over seeds):", "",
                  "| run | algorithm | seeds | " + " | ".join(names) + " |", "|---|---|---|" + "---|" * len(names)]
        for report in members:
            seeds = report["per_seed"]
            means = {n: sum(s["reward_terms"].get(n, float("nan")) for s in seeds) / len(seeds) for n in names}
            cells = [f"{means[n]:.3f}" if n in ("abs_action", "at_bound") else f"{means[n]:.1f}" for n in names]
            lines.append(f"| {run_name(report['run'])} | {report['algo']} | {len(seeds)} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = Parser(prog=PROG, description="A markdown table of evaluate.py --reward-terms reports, one row per run.")
    parser.add_argument("reports", nargs="+", help="evaluate.py --json files written with --reward-terms")
    parser.add_argument("--out", default=None, help="write the table to this file (default: print it)")
    args = parser.parse_args(argv)
    if args.out is not None and os.path.exists(args.out):
        fail(f"--out {args.out!r} already exists; choose a new file")
    text = table([read(path) for path in args.reports])
    if args.out is None:
        print(text)
    else:
        with open(args.out + ".tmp", "w") as f:
            f.write(text)
        os.replace(args.out + ".tmp", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
