"""Statistics over seeds and envs for the reports (numpy only, no JAX): bootstrap intervals, the interquartile
mean, and the stratified bootstrap that rliable (Agarwal et al., 2021, "Deep RL at the Edge of the Statistical
Precipice") uses for aggregate scores across tasks.

Run folders (experiments/run.py's ``--out``) are read by ``load_run``: config.json, metrics.csv, summary.json and
timing.json, whichever exist.
"""

from __future__ import annotations

import csv
import json
import os
from typing import Any, Callable, Sequence

import numpy as np


def bootstrap_ci(values: Sequence[float], statistic: Callable[[np.ndarray], float] = np.mean,
                 resamples: int = 10_000, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic(values)`` (values over seeds): resample the values with
    replacement ``resamples`` times and take the (1 - level)/2 and (1 + level)/2 quantiles of the statistic."""
    values = np.asarray(values, np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"bootstrap_ci needs a non-empty 1-d sample, got shape {values.shape}")
    rng = np.random.default_rng(seed)
    draws = values[rng.integers(0, values.size, size=(resamples, values.size))]
    stats = np.mean(draws, axis=1) if statistic is np.mean else np.apply_along_axis(statistic, 1, draws)
    tail = 100 * (1 - level) / 2
    return float(np.percentile(stats, tail)), float(np.percentile(stats, 100 - tail))


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean, rliable's definition: scipy.stats.trim_mean(x, 0.25), the mean after dropping
    floor(n / 4) values from each end of the sorted sample (so 1 to 3 values give their plain mean)."""
    from scipy.stats import trim_mean

    x = np.asarray(values, np.float64).ravel()
    if x.size == 0:
        raise ValueError("iqm of an empty sample")
    return float(trim_mean(x, 0.25))


def stratified_bootstrap_ci(scores: dict[str, Sequence[float]], statistic: Callable[[np.ndarray], float] = iqm,
                            resamples: int = 2_000, seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """An aggregate over tasks and its interval, as rliable computes it: ``scores`` maps each task (env) to its
    runs' (seeds') normalised scores; each resample draws, within every task, as many runs as it has, with
    replacement, and applies ``statistic`` to all drawn scores together. Returns (point, low, high)."""
    tasks = [np.asarray(v, np.float64) for v in scores.values()]
    if not tasks or any(t.ndim != 1 or t.size == 0 for t in tasks):
        raise ValueError("stratified_bootstrap_ci needs at least one task with at least one score each")
    point = statistic(np.concatenate(tasks))
    rng = np.random.default_rng(seed)
    stats = np.empty(resamples)
    for r in range(resamples):
        stats[r] = statistic(np.concatenate([t[rng.integers(0, t.size, t.size)] for t in tasks]))
    tail = 100 * (1 - level) / 2
    return float(point), float(np.percentile(stats, tail)), float(np.percentile(stats, 100 - tail))


def min_max_normalise(scores: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
    """Per env, map every algorithm's scores to [0, 1] by the lowest and highest score any run of the report
    reached on that env: ``scores[env][algo]`` -> the same layout. An env where all scores are equal maps to 0.
    (Envs have no common scale and the Brax envs no published random/expert scores, so the report's own runs
    set it: the normalised figures compare the algorithms of one report, not across reports.)"""
    normalised = {}
    for env, per_algo in scores.items():
        values = np.concatenate([np.asarray(v, np.float64) for v in per_algo.values()])
        lo, span = values.min(), values.max() - values.min()
        normalised[env] = {algo: (np.asarray(v, np.float64) - lo) / span if span > 0 else np.zeros(len(v))
                           for algo, v in per_algo.items()}
    return normalised


def _read_json(path: str) -> Any:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def is_run(folder: str) -> bool:
    """A run folder: experiments/run.py's config.json beside its metrics.csv."""
    return os.path.isfile(os.path.join(folder, "config.json")) and os.path.isfile(os.path.join(folder, "metrics.csv"))


def find_runs(paths: Sequence[str]) -> list[str]:
    """Every run folder at or below each path (a run folder, a suite folder, a chain folder), sorted, each once."""
    found = set()
    for path in paths:
        if is_run(path):
            found.add(os.path.normpath(path))
            continue
        for root, dirs, _ in os.walk(path):
            dirs[:] = sorted(d for d in dirs if d != "checkpoints")
            if is_run(root):
                found.add(os.path.normpath(root))
                dirs[:] = []
    return sorted(found)


def load_run(folder: str) -> dict[str, Any]:
    """A run folder's config (train and hparams), metrics rows, summary and timing (None where absent)."""
    config = _read_json(os.path.join(folder, "config.json")) or {}
    with open(os.path.join(folder, "metrics.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    return dict(folder=folder, train=config.get("train", {}), hparams=config.get("hparams", {}), rows=rows,
                summary=_read_json(os.path.join(folder, "summary.json")),
                timing=_read_json(os.path.join(folder, "timing.json")))
