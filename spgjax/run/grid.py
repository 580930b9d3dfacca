"""The members of one compiled program and the run folders they write: a plain run's seeds, or a --grid's cells
with their seeds, cell after cell (member ``c * seeds + i`` is cell c's seed i).

A plain run is one cell named "" whose folder is the run folder itself. A grid's cell has a run folder of its own
under the grid folder (config.json pointing back at it, metrics.csv, summary.json, policy.npz, ...), while the
grid folder keeps the grid's config.json, the shared checkpoints and a summary.json of every cell. Imports no
JAX at module level.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

from spgjax.config import HParams, TrainConfig, to_dict
from spgjax.run.folder import history, read_rows, write_json, write_rows
from spgjax.run.plan import Cell, grid_cells


class Grid:
    """The cells of a run, their folders, their seeds and the metrics rows each has logged so far."""

    def __init__(self, config: TrainConfig, hparams: HParams, out: str, grid: dict[str, list[float]] | None):
        self.config, self.hparams, self.out, self.values = config, hparams, out, grid
        self.cells: list[Cell] = grid_cells(config, hparams, grid)
        self.dirs = [os.path.join(out, cell.name) if cell.name else out for cell in self.cells]
        self.seeds = [config.seed + i for i in range(config.seeds)]
        self.rows: list[list[dict[str, Any]]] = [[] for _ in self.cells]

    @property
    def is_grid(self) -> bool:
        return bool(self.values)

    @property
    def member_seeds(self) -> list[int]:
        return [seed for _ in self.cells for seed in self.seeds]

    @property
    def member_hparams(self) -> HParams | list[HParams]:
        """What ``sharding.sweep_functions`` takes: one HParams for every member of a plain run, else one each."""
        return [cell.hparams for cell in self.cells for _ in self.seeds] if self.values else self.hparams

    @property
    def member_names(self) -> list[str]:
        """Each member as an error names it: "seed S", or "CELL, seed S" in a grid."""
        return [f"{cell.name}, seed {seed}" if cell.name else f"seed {seed}" for cell in self.cells for seed in self.seeds]

    def members(self, c: int) -> slice:
        """Cell ``c``'s members along the program's member axis."""
        return slice(c * len(self.seeds), (c + 1) * len(self.seeds))

    def metrics_path(self, c: int) -> str:
        return os.path.join(self.dirs[c], "metrics.csv")

    def write_configs(self, changed_hparams: dict[str, float] | None) -> None:
        """config.json of the run folder (with its history and, for a grid, the cells) and of each cell's folder."""
        config_path = os.path.join(self.out, "config.json")
        grid_fields = {"grid": self.values, "cells": [cell.name for cell in self.cells]} if self.values else {}
        write_json(config_path, {**to_dict(self.config, self.hparams), **history(config_path, changed_hparams),
                                 **grid_fields})
        for cell, cell_dir in zip(self.cells, self.dirs):
            if cell.name:  # a grid's cell: a run folder of its own, which --resume of the grid folder continues
                os.makedirs(cell_dir, exist_ok=True)
                write_json(os.path.join(cell_dir, "config.json"), {**to_dict(self.config, cell.hparams),
                                                                    "grid_run": os.pardir})

    def keep_rows_until(self, step: int) -> list[str]:
        """Each cell's logged rows up to ``step`` (a resumed checkpoint's): rows logged after it came from chunks
        the restored state has not run, which the resumed run writes again (identically). Returns a line for each
        metrics.csv that is missing or lacks evaluations before ``step``: the checkpoints hold the state, not the
        history, so those rows cannot be rebuilt, and the file goes on from ``step``."""
        warnings = []
        expected = {s for s in range(self.config.eval_every, step + 1, self.config.eval_every)}
        for c in range(len(self.cells)):
            path = self.metrics_path(c)
            try:
                self.rows[c] = [r for r in read_rows(path) if int(r["step"]) <= step]
            except FileNotFoundError:
                self.rows[c] = []
            except (OSError, ValueError, KeyError, TypeError) as err:
                self.rows[c] = []
                warnings.append(f"{path} is unreadable ({type(err).__name__}); it is set aside as {path}.bad")
                os.replace(path, path + ".bad")
            missing = sorted(expected - {int(r["step"]) for r in self.rows[c]})
            if missing:
                what = "is missing" if not self.rows[c] else f"lacks the evaluations at {len(missing)} step(s) from {missing[0]}"
                warnings.append(f"{path} {what}; the checkpoints cannot rebuild them (they hold the state, not the "
                                f"history), so it goes on from step {step} without them")
        return warnings

    def write_rows(self, columns: Sequence[str], new_rows: Sequence[dict[str, Any]] = (), boards=()) -> None:
        """Append a chunk's member rows to each cell's and rewrite its metrics.csv (and TensorBoard events)."""
        for c in range(len(self.cells)):
            mine = list(new_rows[self.members(c)])
            self.rows[c].extend(mine)
            write_rows(self.metrics_path(c), self.rows[c], columns)
            if boards and mine:
                boards[c].write(mine)
