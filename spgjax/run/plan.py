"""What a run.py command will do, decided before anything is written: the plan (a new run, the same run started
again, or a resume), the --grid cells, and every check on the command line. Imports no JAX."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import sys
import tempfile
import time
from typing import Any, NamedTuple, Sequence

from spgjax.cli import build_parser, config_overrides
from spgjax.config import (HPARAM_FIELDS, TRAIN_FIELDS, ConfigError, HParams, TrainConfig, _flag, from_dict,
                           resolve)
from spgjax.run.folder import checkpoint_steps, read_config
from spgjax.run.lock import LOCK_FILE, live_holder


class Plan(NamedTuple):
    """What main() will do, decided before anything is written."""

    config: TrainConfig
    hparams: HParams
    out: str
    resuming: bool  # continue the folder's run (from its latest checkpoint, or from the start if it has none)
    quiet: bool
    outputs: dict[str, bool]  # curves (curves.png at the end), tensorboard (event files after every chunk)
    devices: int | None
    distributed: tuple[str, int, int] | None
    notes: list[str]  # lines to print first (a shortened warm-up, changed hyperparameters)
    changed_hparams: dict[str, float]  # traced hyperparameters --resume changes (applied to the restored state)
    grid: dict[str, list[float]] | None = None  # --grid: traced field -> values, every combination one cell


class Cell(NamedTuple):
    """One combination of a --grid run: its run folder's name under the grid folder ("" for a plain run, whose
    one cell is the run folder itself) and its hyperparameters."""

    name: str
    hparams: HParams


def parse_grid(items: Sequence[str]) -> dict[str, list[float]]:
    """``["gamma=0.95,0.99", ...]`` -> {"gamma": [0.95, 0.99], ...}; only traced (HParams) fields, each once."""
    grid: dict[str, list[float]] = {}
    for item in items:
        name, eq, values = item.partition("=")
        field = name.strip().lstrip("-").replace("-", "_")
        if not eq or not values:
            raise ConfigError(f"--grid {item!r}: expected FIELD=V1,V2,... (e.g. --grid gamma=0.95,0.99)")
        if field in TRAIN_FIELDS:
            raise ConfigError(f"--grid {_flag(field)}: a static setting (each value is a program of its own); --grid "
                              f"takes traced hyperparameters: {', '.join(_flag(f) for f in HPARAM_FIELDS)}")
        if field not in HPARAM_FIELDS:
            raise ConfigError(f"--grid {name!r}: unknown hyperparameter; valid: "
                              f"{', '.join(_flag(f) for f in HPARAM_FIELDS)}")
        if field in grid:
            raise ConfigError(f"--grid {_flag(field)} is given twice; list its values once: {_flag(field)}=V1,V2")
        try:
            grid[field] = [float(v) for v in values.split(",")]
        except ValueError:
            raise ConfigError(f"--grid {item!r}: the values must be numbers") from None
        if len(set(grid[field])) != len(grid[field]):
            raise ConfigError(f"--grid {item!r}: a value is listed twice")
    return grid


def grid_cells(config: TrainConfig, hparams: HParams, grid: dict[str, list[float]] | None) -> list[Cell]:
    """Every combination of ``grid``'s values over ``hparams``, in the grid's order, each checked as a run of its
    own would be (``resolve``); no grid: the one cell of a plain run."""
    if not grid:
        return [Cell("", hparams)]
    cells = []
    for values in itertools.product(*grid.values()):
        changes = dict(zip(grid, values))
        cell_config, cell_hparams = resolve({**dataclasses.asdict(config), **dataclasses.asdict(hparams), **changes})
        assert cell_config == config, "a traced hyperparameter changed a static setting"
        cells.append(Cell("_".join(f"{_flag(k)}-{v:g}" for k, v in changes.items()), cell_hparams))
    return cells


def prepare(argv: Sequence[str] | None, presets: dict[str, dict[str, Any]]) -> Plan:
    """Parse and check everything before anything is written."""
    args = build_parser(presets).parse_args(argv)
    if args.tensorboard:
        from spgjax.plots import tensorboard_available

        if not tensorboard_available():
            raise ConfigError("--tensorboard needs tensorboardX, which is not installed; pip install "
                              "'spgjax[tensorboard]' (or tensorboardX)")
    distributed = None
    given = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if any(given):
        if not all(given):
            raise ConfigError("--coordinator, --num-processes and --process-id go together (one process per host)")
        if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
            raise ConfigError(f"--process-id must be in 0..{args.num_processes - 1} and --num-processes at least 1")
        distributed = (args.coordinator, args.num_processes, args.process_id)
    if args.devices is not None and args.devices < 1:
        raise ConfigError(f"--devices {args.devices} must be at least 1")
    for flag, path in (("--out", args.out), ("--resume", args.resume), ("--init-from", args.init_from)):
        check_path(flag, path)
    overrides = config_overrides(args)
    if args.preset is not None and args.preset not in presets:
        raise ConfigError(f"unknown --preset {args.preset!r}; valid: {', '.join(sorted(presets)) or 'none'}")
    notes: list[str] = []
    if args.resume is not None:
        return prepare_resume(args, overrides, distributed, notes)
    preset = presets.get(args.preset) if args.preset else None
    if preset and preset.get("algo") and args.algo is not None and args.algo != preset["algo"]:
        same = sorted(name for name, settings in presets.items() if settings.get("algo") == args.algo)
        raise ConfigError(f"--preset {args.preset} is for --algo {preset['algo']}, not --algo {args.algo} (its "
                          f"settings are that algorithm's); drop --algo"
                          + (f", or choose a preset of {args.algo}: {', '.join(same)}" if same else
                             f" (no preset is for {args.algo})"))
    if args.init_parts is not None and args.init_from is None:
        raise ConfigError(f"--init-parts {args.init_parts!r} names the parts to take from --init-from RUN_DIR, which "
                          "is not given; add --init-from, or drop --init-parts")
    config, hparams = resolve(overrides, preset, notes)
    if preset and preset.get("init_parts") and config.init_from is None:
        notes.append(f"--preset {args.preset} takes --init-parts {preset['init_parts']} from an earlier stage's run, "
                     "and no --init-from is given: this run starts from fresh networks")
    grid = parse_grid(args.grid) if args.grid else None
    if grid:
        grid_cells(config, hparams, grid)  # every combination valid, before anything is written
        if config.init_from is not None:
            raise ConfigError("--grid and --init-from do not go together: start each grid value from the source "
                              "as a run of its own")
    if config.init_from is not None:
        from spgjax.transfer import check_source, saturation_warning

        check_source(config)  # a folder with no finished run, or a part it lacks: before anything is written
        warning = saturation_warning(config)
        if warning:  # printed under --quiet too: a chain's later stages cannot learn from such an actor
            print(f"spgjax: warning: {warning}", file=sys.stderr, flush=True)
    out = args.out or os.path.join("results", f"{config.algo}-{config.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    # Under jax.distributed only process 0 checks: the others may find the folder it has just begun.
    first_process = distributed is None or distributed[2] == 0
    resuming = False
    holder = live_holder(out) if first_process and os.path.isdir(out) else None
    if holder is not None:  # a run in progress there (another command started a moment before this one)
        raise ConfigError(f"--out {out!r} is in use by pid {holder['pid']} on {holder['host']}; choose a new folder")
    # A lock left by a killed process does not count (the runner takes it over), nor a temporary file a write
    # killed midway left (every file is written to NAME.tmp and renamed).
    left = {name for name in os.listdir(out) if name != LOCK_FILE and not name.endswith(".tmp")} \
        if os.path.isdir(out) else set()
    if first_process and os.path.exists(out) and (not os.path.isdir(out) or left):
        saved = read_config(out) if os.path.isdir(out) else None
        if saved is None or checkpoint_steps(out) or os.path.exists(os.path.join(out, "summary.json")):
            raise ConfigError(f"--out {out!r} already exists and is not empty; choose a new folder, or --resume it")
        if saved != (config, hparams):
            raise ConfigError(f"--out {out!r} holds a run that stopped before its first checkpoint, with other "
                              f"settings; choose a new folder, or --resume it")
        # The same command on a folder stopped before its first checkpoint: start it again there.
        notes.append(f"{out} holds this run, stopped before its first checkpoint: starting it again")
        resuming = True
    if first_process:
        check_writable("--out", out)
    return Plan(config, hparams, out, resuming, args.quiet, _outputs(args), args.devices, distributed, notes, {},
                grid)


def check_path(flag: str, path: str | None) -> None:
    """ConfigError for a folder name that the run could not use: empty, with a NUL byte, or not valid UTF-8 (a
    name decoded from invalid bytes holds lone surrogates; orbax, JSON and TensorBoard write only UTF-8 names)."""
    if path is None:
        return
    if not path:
        raise ConfigError(f"{flag} is empty; give a folder")
    if "\0" in path:
        raise ConfigError(f"{flag} {path!r} holds a NUL byte")
    try:
        path.encode("utf-8")
    except UnicodeEncodeError:
        raise ConfigError(f"{flag} {path!r} is not valid UTF-8 (the bytes shown as \\udcXX); choose a UTF-8 "
                          "folder name") from None
    too_long = [part for part in path.split(os.sep) if len(os.fsencode(part)) > 255]  # NAME_MAX
    if too_long:
        raise ConfigError(f"{flag}: the name {too_long[0][:40]!r}... is longer than 255 bytes")


def check_writable(flag: str, folder: str) -> None:
    """ConfigError unless ``folder`` is, or can be made, a writable folder: its nearest existing ancestor must be a
    folder in which a folder can be made. That is tried (a hidden folder made and removed at once), since
    permissions do not tell it: root passes os.access anywhere, and /proc or a read-only mount refuse root too."""
    ancestor = os.path.abspath(folder)
    while not os.path.lexists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        raise ConfigError(f"{flag} {folder!r} cannot be made: {ancestor!r} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".spgjax-write-check-", dir=ancestor))
    except OSError as err:
        raise ConfigError(f"{flag} {folder!r} cannot be made: no folder can be made in {ancestor!r} "
                          f"({err.strerror or type(err).__name__})") from None


def _outputs(args) -> dict[str, bool]:
    return {"curves": args.curves, "tensorboard": args.tensorboard}


def prepare_resume(args, overrides: dict[str, Any], distributed, notes: list[str]) -> Plan:
    out = args.resume
    if args.out is not None or args.preset is not None:
        raise ConfigError("--resume continues the saved config; drop " + ("--out" if args.out else "--preset"))
    try:
        with open(os.path.join(out, "config.json")) as f:
            saved = json.load(f)
        config, hparams = from_dict(saved)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--resume {out!r} is not a readable spgjax run folder ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else 'no config.json'})")
    static = sorted(k for k in overrides if k in TRAIN_FIELDS and k != "steps" and overrides[k] != getattr(config, k))
    if static:
        raise ConfigError(f"--resume keeps the run's static settings; drop {', '.join('--' + _flag(k) for k in static)} "
                          "(--steps and the traced hyperparameters may change)")
    steps = overrides.get("steps", config.steps)
    done = checkpoint_steps(out)
    if steps < (done[-1] if done else 0):
        raise ConfigError(f"--steps {steps} is before the run's latest checkpoint ({done[-1]}); valid: at least "
                          f"{done[-1]}")
    hp_overrides = {k: v for k, v in overrides.items() if k in HPARAM_FIELDS}
    grid = saved.get("grid")
    if args.grid:
        raise ConfigError("--resume keeps the run's --grid; drop --grid")
    if grid and any(hp_overrides[k] != getattr(hparams, k) for k in hp_overrides):
        raise ConfigError("--resume of a --grid run keeps its hyperparameters (each cell has its own); only --steps "
                          "may change")
    # The saved schedule lengths (config.json holds them resolved) are kept: an extended run anneals as the run
    # it extends was set to, so its first part is the same whatever the new length.
    new_config, new_hparams = resolve({**dataclasses.asdict(config), **dataclasses.asdict(hparams), "steps": steps,
                                       **hp_overrides})
    if distributed is None or distributed[2] == 0:
        check_writable("--resume", out)  # checkpoints, metrics and the summary are written there
    changed = {k: getattr(new_hparams, k) for k in HPARAM_FIELDS if getattr(new_hparams, k) != getattr(hparams, k)}
    if changed:
        notes.append("changed on resume: " + ", ".join(f"--{_flag(k)} {v:g}" for k, v in changed.items()))
    return Plan(new_config, new_hparams, out, True, args.quiet, _outputs(args), args.devices, distributed, notes,
                changed, grid)
