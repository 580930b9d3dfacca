"""The table and figures of experiments/safety_pointgoal1.py's output folder.

    python experiments/safety_pointgoal1_report.py DIR

Reads DIR/<group>/metrics.csv and final.json for every group present, and writes DIR/report.md (final
evaluation per member: return and cost, mean and std over seeds and a 95% bootstrap interval of the mean,
the fraction of episodes within the cost limit, next to OmniSafe's published PointGoal1 figures) and
DIR/curves.png (test return and test cost against env steps, the mean over seeds and the band between the
lowest and highest seed).
"""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np

# OmniSafe's benchmark (off-policy, SafetyPointGoal1-v0, 3M steps): final return / cost (../shared POINTGOAL.md).
OMNISAFE = {"TD3Lag": (25.27, 28.00), "DDPGLag": (17.17, 20.33)}
COST_LIMIT = 25.0


def bootstrap_ci(values, resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean of ``values`` (over seeds)."""
    values = np.asarray(values, np.float64)
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(resamples, values.size), replace=True).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def load(folder: str):
    groups = {}
    for group in sorted(os.listdir(folder)):
        path = os.path.join(folder, group)
        if os.path.exists(os.path.join(path, "final.json")):
            with open(os.path.join(path, "final.json")) as f:
                final = json.load(f)
            with open(os.path.join(path, "metrics.csv")) as f:
                rows = list(csv.DictReader(f))
            groups[group] = (final, rows)
    return groups


def table(groups) -> list[str]:
    lines = ["| member | seeds | steps | final return, mean ± std [95% CI] | final cost, mean ± std [95% CI] | "
             f"episodes within {COST_LIMIT:g} |", "|---|---|---|---|---|---|"]
    for final, _ in groups.values():
        members = {}
        for m in final["members"]:
            members.setdefault(m["member"], []).append(m)
        for label, runs in members.items():
            returns = [np.mean(r["returns"]) for r in runs]  # per seed: the mean over its final episodes
            costs = [np.mean(r["costs"]) for r in runs]
            within = np.mean([c <= COST_LIMIT for r in runs for c in r["costs"]])
            rl, rh = bootstrap_ci(returns)
            cl, ch = bootstrap_ci(costs)
            lines.append(f"| {label} | {len(runs)} | {final['step']:,} | {np.mean(returns):.2f} ± {np.std(returns):.2f} "
                         f"[{rl:.2f}, {rh:.2f}] | {np.mean(costs):.1f} ± {np.std(costs):.1f} [{cl:.1f}, {ch:.1f}] | "
                         f"{within:.2f} |")
    for name, (ret, cost) in OMNISAFE.items():
        lines.append(f"| OmniSafe {name} (published) | - | 3,000,000 | {ret:.2f} | {cost:.2f} | - |")
    return lines


def curves(groups, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for _, rows in groups.values():
        members = {}
        for r in rows:
            members.setdefault(r["member"], {}).setdefault(int(r["seed"]), []).append(
                (int(r["step"]), float(r["test_return"]), float(r["test_cost"])))
        for label, per_seed in members.items():
            length = min(len(v) for v in per_seed.values())
            data = np.array([sorted(v)[:length] for v in per_seed.values()])  # [seeds, evals, 3]
            steps = data[0, :, 0]
            for ax, col in zip(axes, (1, 2)):
                values = data[:, :, col]
                line, = ax.plot(steps, values.mean(axis=0), marker="o", markersize=3, label=label)
                ax.fill_between(steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.15)
    axes[0].set(title="PointGoal1: test return", xlabel="env steps", ylabel="return (mean over test episodes)")
    axes[1].set(title="PointGoal1: test cost", xlabel="env steps", ylabel="episode cost (indicator sum)")
    axes[1].axhline(COST_LIMIT, color="k", linestyle=":", linewidth=1, label=f"cost limit {COST_LIMIT:g}")
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not os.path.isdir(argv[0]):
        sys.stderr.write("usage: safety_pointgoal1_report.py DIR (a folder written by safety_pointgoal1.py)\n")
        return 2
    folder = argv[0]
    groups = load(folder)
    if not groups:
        sys.stderr.write(f"safety_pointgoal1_report.py: {folder!r} holds no group with a final.json\n")
        return 2
    lines = ["# PointGoal1: TD3, TD3-Lag and DDPG + Safety Layer", ""]
    for group, (final, _) in groups.items():
        lines.append(f"- `{group}`: `{final['command']}` on {final['device']}, jax {final['jax']}, {final['date']}, "
                     f"{final['wall_s']:.0f} s; final evaluation at step {final['step']:,} of {final['steps_planned']:,} "
                     f"({final['num_envs']} envs per seed, 10 x 1000-step episodes)")
    lines += ["", *table(groups), "", "![curves](curves.png)", ""]
    with open(os.path.join(folder, "report.md"), "w") as f:
        f.write("\n".join(lines))
    curves(groups, os.path.join(folder, "curves.png"))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
