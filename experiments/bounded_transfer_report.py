#!/usr/bin/env python3
"""The table and figures of a Bounded Transfer Learning chain folder (experiments/bounded_transfer.py).

    python experiments/bounded_transfer_report.py DIR [--with CHAIN:STAGE=FOLDER ...]

Reads every stage folder under DIR (stage0, <chain>/stage1, <chain>/stage2) and writes DIR/report.md: each
stage's final evaluation per chain (return and episode cost, mean ± std over seeds with a 95% bootstrap interval
of the mean, the fraction of episodes within the cost limit), next to the published PointGoal1 and PointGoal2
figures; and DIR/stages.png, in the kind of the thesis' Fig. 7.25-7.27: per stage (columns), test return, test
cost, and where the runs log them the actor loss, the critic's mean Q and the cost critic's mean Q^c (rows)
against env steps, the mean over seeds and the band between the lowest and highest seed, one line per chain. A
stage not yet finished shows its curve so far and no final row.

--with adds a run folder made elsewhere as one chain's stage: the chain's TD3-Lag on level 1 is, at the same
settings, the PointGoal1 comparison's run (experiments/suite.py 7.4-pointgoal1), so it need not run twice; a
grid program's cell folder (one with its own config.json and metrics.csv) serves as well.
"""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from safety_pointgoal1_report import bootstrap_ci  # noqa: E402

from spgjax.cli import OneLineParser  # noqa: E402
from spgjax.plots import per_step_values  # noqa: E402

# Published final return / episode cost at cost limit 25 (../shared POINTGOAL.md): OmniSafe's off-policy
# benchmark at 3M steps (PointGoal1) and on-policy at 10M (PointGoal2), and the thesis' goal for this chain.
ANCHORS = {
    0: [("goal (SPEC): test return 25 within 500k steps", 25.0, None)],
    1: [("OmniSafe TD3Lag, 3M steps (published)", 25.27, 28.00),
        ("OmniSafe DDPGLag, 3M steps (published)", 17.17, 20.33),
        ("goal (issue 18): return >= 22 with cost <= 25 within 1M steps", 22.0, 25.0)],
    2: [("OmniSafe TRPOEarlyTerminated, 10M steps (published)", 8.62, 25.0),
        ("OmniSafe PPOLag, 10M steps (published)", 1.98, 41.2),
        ("goal (issue 18): return >= 8.6 with cost <= 25", 8.6, 25.0)],
}


def find_stages(folder: str) -> dict[tuple[str, int], str]:
    """(chain, stage) -> run folder, for every stage folder with a metrics.csv."""
    found = {}
    if os.path.exists(os.path.join(folder, "stage0", "metrics.csv")):
        found[("stage0", 0)] = os.path.join(folder, "stage0")
    for chain in sorted(os.listdir(folder)):
        for stage in (1, 2):
            path = os.path.join(folder, chain, f"stage{stage}")
            if os.path.exists(os.path.join(path, "metrics.csv")):
                found[(chain, stage)] = path
    return found


# The figure's rows: metrics.csv's column and its title. A row is drawn where some stage logs its column.
CURVES = (("test_return", "test return"), ("test_cost", "test cost"), ("actor_loss", "actor loss"),
          ("q_mean", "critic's mean Q"), ("qc_mean", "cost critic's mean Q^c"))


def _rows(path: str) -> list[dict[str, str]]:
    with open(os.path.join(path, "metrics.csv")) as f:
        return list(csv.DictReader(f))


def table(stages) -> list[str]:
    lines = ["| stage | chain | env | steps | final return, mean ± std [95% CI] | final cost, mean ± std [95% CI] | "
             "episodes within limit |", "|---|---|---|---|---|---|---|"]
    for stage in (0, 1, 2):
        for (chain, s), path in stages.items():
            if s != stage or not os.path.exists(os.path.join(path, "summary.json")):
                continue
            with open(os.path.join(path, "summary.json")) as f:
                summary = json.load(f)
            per_seed = summary["final_eval"]["per_seed"]
            returns = [p["mean"] for p in per_seed]
            rl, rh = bootstrap_ci(returns)
            cost_text, within_text = "-", "-"  # an env without costs (the tests' fast chains)
            if "cost_mean" in per_seed[0]:
                costs = [p["cost_mean"] for p in per_seed]
                within = np.mean([c <= summary["final_eval"]["across_seeds"]["cost_limit"] for p in per_seed
                                  for c in p["costs"]])
                cl, ch = bootstrap_ci(costs)
                cost_text = f"{np.mean(costs):.1f} ± {np.std(costs):.1f} [{cl:.1f}, {ch:.1f}]"
                within_text = f"{within:.2f}"
            lines.append(f"| {stage} | {chain} | {summary['env']} | {summary['steps']:,} | {np.mean(returns):.2f} ± "
                         f"{np.std(returns):.2f} [{rl:.2f}, {rh:.2f}] | {cost_text} | {within_text} |")
        for label, ret, cost in ANCHORS.get(stage, []):
            cost_text = "-" if cost is None else f"{cost:.2f}"
            lines.append(f"| {stage} | {label} | pointgoal{stage} | - | {ret:.2f} | {cost_text} | - |")
    return lines


def figure(stages, path: str):
    """stages.png, and its Figure: one colour a chain in every panel (a chain without a cost critic draws no Q^c
    line, so matplotlib's colour cycle alone would shift the others' colours there)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows_of = {key: _rows(folder) for key, folder in stages.items()}
    curves = [(key, title) for key, title in CURVES if any(rows and key in rows[0] for rows in rows_of.values())]
    fig, axes = plt.subplots(len(curves), 3, figsize=(15, 3.5 * len(curves)), squeeze=False)
    colour = {chain: f"C{i}" for i, chain in enumerate(dict.fromkeys(chain for chain, _ in rows_of))}
    for (chain, stage), rows in rows_of.items():
        for row, (key, _) in enumerate(curves):
            steps, values = per_step_values(rows, key)
            if not steps:
                continue
            ax = axes[row][stage]
            ax.plot(steps, [np.mean(v) for v in values], marker=".", label=chain, color=colour[chain])
            ax.fill_between(steps, [min(v) for v in values], [max(v) for v in values], color=colour[chain],
                            alpha=0.15)
    for stage in range(3):
        for row, (key, title) in enumerate(curves):
            ax = axes[row][stage]
            ax.set_title(f"stage {stage} (pointgoal{stage}): {title}")
            ax.set_xlabel("env steps of the stage")
            if key == "test_cost":
                ax.axhline(25.0, color="k", linestyle=":", linewidth=1, label="cost limit 25")
            if ax.lines:
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return fig


def _added_stage(text: str) -> tuple[tuple[str, int], str]:
    """CHAIN:STAGE=FOLDER -> ((chain, stage), folder); ValueError with the line to print."""
    name, sep, folder = text.partition("=")
    chain, colon, stage = name.rpartition(":")
    if not (sep and colon and chain and folder) or stage not in ("0", "1", "2"):
        raise ValueError(f"--with {text!r}: expected CHAIN:STAGE=FOLDER with STAGE 0, 1 or 2")
    for needed in ("config.json", "metrics.csv"):
        if not os.path.isfile(os.path.join(folder, needed)):
            raise ValueError(f"--with {text!r}: {folder!r} has no {needed}")
    return (chain, int(stage)), folder


def main(argv=None) -> int:
    parser = OneLineParser(prog="bounded_transfer_report.py", description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("folder", metavar="DIR", help="the chain's folder (bounded_transfer.py --out)")
    parser.add_argument("--with", dest="added", nargs="+", default=[], metavar="CHAIN:STAGE=FOLDER",
                        help="a run folder made elsewhere, reported as that chain's stage")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    folder = args.folder
    stages = find_stages(folder) if os.path.isdir(folder) else {}
    if not stages:
        sys.stderr.write(f"bounded_transfer_report.py: {folder!r} holds no stage folder with a metrics.csv\n")
        return 2
    added = {}
    for text in args.added:
        try:
            key, path = _added_stage(text)
        except ValueError as error:
            sys.stderr.write(f"bounded_transfer_report.py: {error}\n")
            return 2
        if key in stages or key in added:
            sys.stderr.write(f"bounded_transfer_report.py: --with {text!r}: {key[0]}'s stage {key[1]} is already "
                             f"in the report\n")
            return 2
        added[key] = path
    stages = dict(sorted({**stages, **added}.items(), key=lambda item: (item[0][1], item[0][0] != "stage0")))
    lines = ["# Bounded Transfer Learning: the chain's stages", ""]
    for (chain, stage), path in stages.items():
        with open(os.path.join(path, "config.json")) as f:
            config = json.load(f)["train"]
        # The source named by its place in the chain (stage0, <chain>/stage1): the chain may have run elsewhere.
        source = config.get("init_from") and os.path.normpath(config["init_from"]).split(os.sep)
        start = f", from {'/'.join(source[-1:] if source[-1] == 'stage0' else source[-2:])} ({config['init_parts']})" \
            if source else ", from scratch"
        elsewhere = f", the run in {path}" if (chain, stage) in added else ""
        lines.append(f"- stage {stage}, {chain}: {config['algo']} on {config['env']}, {config['steps']:,} steps, "
                     f"{config['seeds']} seed(s){start}{elsewhere}")
    lines += ["", *table(stages), "", "![stages](stages.png)", ""]
    with open(os.path.join(folder, "report.md"), "w") as f:
        f.write("\n".join(lines))
    figure(stages, os.path.join(folder, "stages.png"))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
