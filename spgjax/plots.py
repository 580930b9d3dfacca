"""Learning curves (matplotlib, drawn off screen) and TensorBoard event files for run folders.

``draw_curves`` is the figure run.py writes at the end of a run (curves.png) and experiments/report.py per env;
``TensorBoardLog`` writes metrics.csv's rows as TensorBoard scalars (``--tensorboard``), one event folder per seed.
"""

from __future__ import annotations

import os
from collections import defaultdict
from typing import Any, Mapping, Sequence

import numpy as np

Rows = Sequence[Mapping[str, Any]]


def per_step_values(rows: Rows, key: str) -> tuple[list[int], list[list[float]]]:
    """Steps and, at each, the values of ``key`` over the rows' seeds (blank and non-finite cells left out)."""
    per_step: dict[int, list[float]] = defaultdict(list)
    for row in rows:
        value = row.get(key)
        if value in (None, ""):
            continue
        value = float(value)
        if np.isfinite(value):
            per_step[int(row["step"])].append(value)
    steps = sorted(per_step)
    return steps, [per_step[s] for s in steps]


def draw_curves(series: Mapping[str, Rows], path: str, title: str, cost_limit: float | None = None,
                reference: tuple[str, Sequence[Mapping[str, Any]]] | None = None) -> None:
    """Test return (and, where the rows have it, test cost with ``cost_limit``) against env steps: one line per
    label of ``series`` (label -> metrics.csv rows of all its seeds), the mean over seeds and a band from the
    lowest to the highest seed. ``reference``: (label, rows with step, mean, min and max), a published curve drawn
    dashed in black with its seeds' band in grey, up to the last step the series reached."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_cost = any("test_cost" in row for rows in series.values() for row in rows[:1])
    keys = ("test_return", "test_cost") if has_cost else ("test_return",)
    fig, axes = plt.subplots(1, len(keys), figsize=(6 * len(keys), 4.5), squeeze=False)
    for label, rows in series.items():
        for ax, key in zip(axes[0], keys):
            steps, values = per_step_values(rows, key)
            if not steps:
                continue
            line, = ax.plot(steps, [np.mean(v) for v in values], marker=".", label=label)
            if max(len(v) for v in values) > 1:
                ax.fill_between(steps, [min(v) for v in values], [max(v) for v in values], color=line.get_color(),
                                alpha=0.15)
    if reference is not None:
        last = max((int(row["step"]) for rows in series.values() for row in rows), default=0)
        label, ref = reference[0], [r for r in reference[1] if int(r["step"]) <= last]
        if ref:
            steps = [int(r["step"]) for r in ref]
            axes[0][0].plot(steps, [float(r["mean"]) for r in ref], "k--", linewidth=1, label=label)
            axes[0][0].fill_between(steps, [float(r["min"]) for r in ref], [float(r["max"]) for r in ref],
                                    color="0.5", alpha=0.12)
    axes[0][0].set(title=f"{title}: test return", xlabel="env steps", ylabel="return (test episode)")
    if has_cost:
        if cost_limit is not None:
            axes[0][1].axhline(cost_limit, color="k", linestyle=":", linewidth=1, label=f"cost limit {cost_limit:g}")
        axes[0][1].set(title=f"{title}: test episode cost", xlabel="env steps", ylabel="cost")
    for ax in axes[0]:
        if ax.lines:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


class TensorBoardLog:
    """metrics.csv's numeric columns as TensorBoard scalars, under ``out/tensorboard/seed_<seed>`` (tensorboardX:
    event files without TensorFlow). A resumed run purges the events after its checkpoint's step, which it runs
    again, so the curves hold each step once."""

    def __init__(self, out: str, seeds: Sequence[int], resumed_step: int | None = None):
        from tensorboardX import SummaryWriter

        purge = None if resumed_step is None else resumed_step + 1
        self.writers = {seed: SummaryWriter(os.path.join(out, "tensorboard", f"seed_{seed}"), purge_step=purge)
                        for seed in seeds}

    def write(self, rows: Rows) -> None:
        for row in rows:
            writer = self.writers[int(row["seed"])]
            step = int(row["step"])
            for key, value in row.items():
                if key in ("step", "seed") or value in (None, ""):
                    continue
                try:
                    writer.add_scalar(key, float(value), step)
                except (TypeError, ValueError):
                    continue
            writer.flush()

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()


def tensorboard_available() -> bool:
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        return False
    return True
