"""A run folder's files: config.json (with its history), metrics.csv rows, summaries, and the checkpoint steps.

    OUT/config.json     the run's TrainConfig and HParams (spgjax.config.to_dict), and "history": each resume that
                        changed the traced hyperparameters or the length
    OUT/metrics.csv     one row per evaluation and seed
    OUT/summary.json    the final evaluation (strict JSON: non-finite figures are null)
    OUT/checkpoints/N   orbax's checkpoint of step N (a save in progress has another name)

Every file is written whole to ``PATH.tmp`` and renamed over ``PATH``, so a reader (or a kill) never sees half a
file. Under ``jax.distributed`` every process runs the loop and process 0 alone writes these files. Imports no
JAX at module level.
"""

from __future__ import annotations

import csv
import json
import math
import os
from typing import Any, Sequence

from spgjax.config import HParams, TrainConfig, from_dict

# Fields that checkpoints of older versions lack, restored from the template where absent: the replay's cost
# fields (zeros: a resumed reward-only run never reads them) and the cost hyperparameters (the template holds
# the resumed run's config values).
OPTIONAL_FIELDS = ("replay.data.cost", "replay.data.constraints", "hparams.cost_gamma", "hparams.cost_critic_lr",
                   "hparams.cost_limit", "hparams.lambda_init", "hparams.lambda_lr", "hparams.pid_kp", "hparams.pid_ki",
                   "hparams.pid_kd", "agent.multiplier.integral", "agent.multiplier.previous_cost",
                   # PPO's traced settings, which every run's HParams has carried since they were added.
                   "hparams.gae_lambda", "hparams.ppo_clip", "hparams.value_coef", "hparams.entropy_coef",
                   "hparams.max_grad_norm", "hparams.target_kl", "hparams.reward_scale")


def is_writer() -> bool:
    """Whether this process writes the run folder's files: process 0 of a ``jax.distributed`` run (orbax's
    checkpoints are written by all of them together), or the only process."""
    import jax

    return jax.process_index() == 0


def read_rows(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def strict_json(data: Any, path: str = "") -> tuple[Any, list[str]]:
    """``data`` with every non-finite float replaced by None, and the paths of those replaced."""
    if isinstance(data, float) and not math.isfinite(data):
        return None, [path or "."]
    if isinstance(data, dict):
        pairs = [(k, strict_json(v, f"{path}.{k}" if path else str(k))) for k, v in data.items()]
        return {k: v for k, (v, _) in pairs}, [p for _, (_, bad) in pairs for p in bad]
    if isinstance(data, (list, tuple)):
        items = [strict_json(v, f"{path}[{i}]") for i, v in enumerate(data)]
        return [v for v, _ in items], [p for _, bad in items for p in bad]
    return data, []


def write_json(path: str, data: Any) -> None:
    if is_writer():
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, allow_nan=False)
        os.replace(tmp, path)


def write_rows(path: str, rows: list[dict[str, Any]], columns: Sequence[str]) -> None:
    if not is_writer():
        return
    tmp = path + ".tmp"
    # A row read back from an older run's file may have columns this version does not log: kept, at the end.
    columns = list(columns) + [c for row in rows for c in row if c not in columns]
    columns = list(dict.fromkeys(columns))
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def checkpoint_steps(out: str) -> list[int]:
    """Steps of the complete checkpoints in ``out`` (orbax renames a finished save to its step; a save in
    progress has another name), read without importing orbax."""
    folder = os.path.join(out, "checkpoints")
    if not os.path.isdir(folder):
        return []
    return sorted(int(name) for name in os.listdir(folder) if name.isdigit())


def read_config(out: str) -> tuple[TrainConfig, HParams] | None:
    """The run's saved (TrainConfig, HParams), or None where config.json is missing or unreadable."""
    try:
        with open(os.path.join(out, "config.json")) as f:
            return from_dict(json.load(f))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def history(config_path: str, changed: dict[str, float] | None) -> dict[str, Any]:
    """config.json's "history": each resume that changed the traced hyperparameters or the length."""
    try:
        with open(config_path) as f:
            entries = json.load(f).get("history", [])
    except (OSError, ValueError):
        entries = []
    if changed:
        entries.append({"hparams": changed})
    return {"history": entries} if entries else {}
