"""What a run writes about its results: metrics.csv's columns and rows, each cell's summary.json and timing.json,
a grid's summary of every cell, the curves, and the closing line. Imports no JAX at module level.

    metrics.csv    one row per evaluation per seed (metric_columns)
    summary.json   final evaluation per seed and across seeds (deterministic: no timings; strict JSON)
    timing.json    compile time, wall time and the device (these differ from run to run)
    curves.png     test return (and cost) against env steps
"""

from __future__ import annotations

import math
import os
from typing import Any, Sequence

from spgjax.config import HParams, TrainConfig
from spgjax.run.folder import strict_json, write_json
from spgjax.run.grid import Grid

# metrics.csv: these, with the agent's own metrics (train.ChunkMetrics.agent, by name) before fps.
LOOP_COLUMNS = ("step", "seed", "test_return", "train_return", "episodes")
# Columns that measure wall-clock time: they differ between two runs of the same command.
TIMING_COLUMNS = ("fps",)


def metric_columns(has_cost: bool, agent_metrics: Sequence[str]) -> tuple[str, ...]:
    """metrics.csv's header: LOOP_COLUMNS, with test_cost and train_cost after test_return and train_return for
    envs with costs (state.info["cost"]: the PointGoal tasks), then the agent's metrics, then fps."""
    columns = list(LOOP_COLUMNS)
    if has_cost:
        columns.insert(columns.index("test_return") + 1, "test_cost")
        columns.insert(columns.index("train_return") + 1, "train_cost")
    return tuple(columns) + tuple(agent_metrics) + TIMING_COLUMNS


def csv_value(value: float) -> str:
    """A metrics.csv figure: the float's full repr (the file is read back on resume), "nan" for NaN."""
    return "nan" if isinstance(value, float) and math.isnan(value) else repr(float(value))


# A figure as a person reads it (the closing line, evaluate.py's tables): 5 significant digits, where a float32's
# repr shows noise (42.400001525878906).
FIGURE = ".5g"


def figure(value: float | None) -> str:
    """``value`` at FIGURE's precision, "nan" for a missing or NaN one."""
    return "nan" if value is None or math.isnan(value) else f"{value:{FIGURE}}"


def metric_rows(metrics, seeds: Sequence[int], has_cost: bool, fps: float) -> list[dict[str, Any]]:
    """One metrics.csv row per member from a chunk's (host) ChunkMetrics."""
    rows = []
    for i, seed in enumerate(seeds):
        row = {"step": int(metrics.env_steps[i]), "seed": seed, "test_return": csv_value(metrics.test_return[i]),
               "train_return": csv_value(metrics.train_return[i]), "episodes": int(metrics.episodes[i])}
        if has_cost:
            row.update(test_cost=csv_value(metrics.test_cost[i]), train_cost=csv_value(metrics.train_cost[i]))
        row.update({name: csv_value(value[i]) for name, value in metrics.agent.items()})
        rows.append({**row, "fps": f"{fps:.1f}"})
    return rows


def write_summaries(grid: Grid, has_cost: bool, result, timing: dict[str, Any]) -> str:
    """Every cell's summary.json and timing.json from the final evaluation of every member (``result``: host
    arrays, member axis first), and for a grid the grid folder's summary.json of every cell's figures across
    seeds (which marks the grid finished); returns the closing log line."""
    config = grid.config
    summaries = {}
    for c, (cell, cell_dir) in enumerate(zip(grid.cells, grid.dirs)):
        members = grid.members(c)
        summaries[cell.name] = write_summary(config, cell.hparams, has_cost, {k: v[members] for k, v in result.items()},
                                             grid.seeds, grid.rows[c], cell_dir)
        write_json(os.path.join(cell_dir, "timing.json"), timing)
    if grid.cells[0].name:  # a grid (even of one combination)
        grid_summary, _ = strict_json({"algo": config.algo, "env": config.env, "steps": config.steps,
                                       "cells": {name: s["final_eval"]["across_seeds"] for name, s in summaries.items()}})
        write_json(os.path.join(grid.out, "summary.json"), grid_summary)
        write_json(os.path.join(grid.out, "timing.json"), timing)
    lines = []
    for name, summary in summaries.items():
        across = summary["final_eval"]["across_seeds"]
        cost = across.get("cost_mean")
        cost_note = f", episode cost {cost:.1f}" if cost is not None else ""
        lines.append(f"mean {figure(across['mean'])}{cost_note}" + (f" ({name})" if name else ""))
    return (f"spgjax: final evaluation ({config.final_eval_episodes} x {config.episode_length} steps): "
            f"{'; '.join(lines)} across {config.seeds} seed(s); written to {grid.out}")


def write_summary(config: TrainConfig, hparams: HParams, has_cost: bool, result: dict[str, Any], seeds: Sequence[int],
                  rows: Sequence[dict[str, Any]], out: str) -> dict[str, Any]:
    """One cell's summary.json from its members' final evaluation (``result``: training.evaluation.EvalResult's
    fields as host arrays, seed axis first)."""
    import numpy as np

    per_seed = [{"seed": seed, "mean": float(result["mean"][i]), "max": float(result["max"][i]),
                 "std": float(result["std"][i]), "returns": [float(r) for r in result["returns"][i]]}
                for i, seed in enumerate(seeds)]
    if has_cost:  # episode cost (the summed cost indicator) beside the return
        costs = result["costs"]
        for i, p in enumerate(per_seed):
            p.update(cost_mean=float(result["cost_mean"][i]), cost_max=float(np.max(costs[i])),
                     costs=[float(c) for c in costs[i]], within_cost_limit=float(np.mean(costs[i] <= hparams.cost_limit)))
    means = np.asarray([p["mean"] for p in per_seed])
    summary = {
        "algo": config.algo, "env": config.env, "steps": config.steps,
        "final_eval": {"episodes": config.final_eval_episodes, "episode_length": config.episode_length,
                       "per_seed": per_seed,
                       "across_seeds": {"mean": float(means.mean()), "std": float(means.std()),
                                        "max": float(max(p["max"] for p in per_seed)),
                                        "min_seed_mean": float(means.min())}},
        "last_test_return": {str(r["seed"]): float(r["test_return"]) for r in rows if int(r["step"]) == config.steps},
    }
    if has_cost:
        cost_means = np.asarray([p["cost_mean"] for p in per_seed])
        summary["final_eval"]["across_seeds"].update(
            cost_mean=float(cost_means.mean()), cost_std=float(cost_means.std()), cost_limit=hparams.cost_limit,
            within_cost_limit=float(np.mean([p["within_cost_limit"] for p in per_seed])))
        summary["last_test_cost"] = {str(r["seed"]): float(r["test_cost"]) for r in rows
                                     if int(r["step"]) == config.steps}
    summary, non_finite = strict_json(summary)
    if non_finite:
        summary["non_finite"] = non_finite  # written as null above
    write_json(os.path.join(out, "summary.json"), summary)
    return summary


def draw_curves(grid: Grid, cost_limit: float | None) -> None:
    """Each cell's curves.png, and for a grid one figure of every cell's curve in the grid folder."""
    from spgjax.plots import draw_curves as draw

    config = grid.config
    for cell, cell_dir, rows in zip(grid.cells, grid.dirs, grid.rows):
        draw({cell.name or config.algo: rows}, os.path.join(cell_dir, "curves.png"),
             f"{config.algo} on {config.env}" + (f", {cell.name}" if cell.name else ""), cost_limit)
    if grid.is_grid:
        draw({cell.name: rows for cell, rows in zip(grid.cells, grid.rows)}, os.path.join(grid.out, "curves.png"),
             f"{config.algo} on {config.env}", cost_limit)


def divergence_advice(grid: Grid, last_saved: int | None) -> str:
    """What the line of a diverged run says to do next (``last_saved``: its last good checkpoint's step)."""
    if grid.is_grid:  # a grid's hyperparameters are the cells'; --resume cannot change them
        return "run the diverged cell on its own with smaller learning rates (--actor-lr, --critic-lr)"
    if last_saved is None:
        return "no checkpoint was saved before it"
    return (f"the last good checkpoint is step {last_saved}; continue from it with other hyperparameters, e.g. "
            f"python experiments/run.py --resume {grid.out} --actor-lr {grid.hparams.actor_lr / 10:g} --critic-lr "
            f"{grid.hparams.critic_lr / 10:g}")


def device_fields(num_devices: int) -> dict[str, Any]:
    """timing.json's description of where the run ran."""
    import jax

    return {"device": jax.devices()[0].device_kind, "devices": num_devices, "processes": jax.process_count(),
            "jax": jax.__version__}


def header_line(grid: Grid, env, num_devices: int) -> str:
    """The run's first log line: what trains on what, how many members, on which devices."""
    import jax

    config = grid.config
    return (f"spgjax: {config.algo} on {config.env} ({env.obs_size} obs, {env.action_size} actions), {config.seeds} "
            f"seed(s) x {config.num_envs} env(s)" + (f" x {len(grid.cells)} grid cells" if grid.is_grid else "")
            + f", {config.steps} steps, jax {jax.__version__} on {jax.devices()[0].device_kind}"
            + (f" x {num_devices} (seeds sharded)" if num_devices > 1 else ""))
