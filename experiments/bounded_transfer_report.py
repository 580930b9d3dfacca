#!/usr/bin/env python3
"""The table and figures of a Bounded Transfer Learning chain folder (experiments/bounded_transfer.py).

    python experiments/bounded_transfer_report.py DIR

Reads every stage folder under DIR (stage0, <chain>/stage1, <chain>/stage2) and writes DIR/report.md: each
stage's final evaluation per chain (return and episode cost, mean ± std over seeds with a 95% bootstrap interval
of the mean, the fraction of episodes within the cost limit), next to the published PointGoal1 and PointGoal2
figures; and DIR/stages.png, in the kind of the thesis' Fig. 7.25-7.27: test return and test cost against env
steps per stage (columns), the mean over seeds and the band between the lowest and highest seed, one line per
chain. A stage not yet finished shows its curve so far and no final row.
"""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from safety_pointgoal1_report import bootstrap_ci  # noqa: E402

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


def figure(stages, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 7), squeeze=False)
    for (chain, stage), folder in stages.items():
        rows = _rows(folder)
        for row, key in enumerate(("test_return", "test_cost")):
            steps, values = per_step_values(rows, key)
            if not steps:
                continue
            ax = axes[row][stage]
            line, = ax.plot(steps, [np.mean(v) for v in values], marker=".", label=chain)
            ax.fill_between(steps, [min(v) for v in values], [max(v) for v in values], color=line.get_color(),
                            alpha=0.15)
    for stage in range(3):
        axes[0][stage].set_title(f"stage {stage} (pointgoal{stage}): test return")
        axes[1][stage].set_title(f"stage {stage}: test cost")
        axes[1][stage].axhline(25.0, color="k", linestyle=":", linewidth=1, label="cost limit 25")
        for row in range(2):
            axes[row][stage].set_xlabel("env steps of the stage")
            if axes[row][stage].lines:
                axes[row][stage].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        sys.stderr.write("usage: bounded_transfer_report.py DIR\n")
        return 2
    folder = argv[0]
    stages = find_stages(folder) if os.path.isdir(folder) else {}
    if not stages:
        sys.stderr.write(f"bounded_transfer_report.py: {folder!r} holds no stage folder with a metrics.csv\n")
        return 2
    lines = ["# Bounded Transfer Learning: the chain's stages", ""]
    for (chain, stage), path in stages.items():
        with open(os.path.join(path, "config.json")) as f:
            config = json.load(f)["train"]
        # The source named by its place in the chain (stage0, <chain>/stage1): the chain may have run elsewhere.
        source = config.get("init_from") and os.path.normpath(config["init_from"]).split(os.sep)
        start = f", from {'/'.join(source[-1:] if source[-1] == 'stage0' else source[-2:])} ({config['init_parts']})" \
            if source else ", from scratch"
        lines.append(f"- stage {stage}, {chain}: {config['algo']} on {config['env']}, {config['steps']:,} steps, "
                     f"{config['seeds']} seed(s){start}")
    lines += ["", *table(stages), "", "![stages](stages.png)", ""]
    with open(os.path.join(folder, "report.md"), "w") as f:
        f.write("\n".join(lines))
    figure(stages, os.path.join(folder, "stages.png"))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
