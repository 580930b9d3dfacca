"""The thin host loop behind experiments/run.py: compile once, run chunks, log, evaluate, checkpoint.

Everything between two evaluations is one compiled call; Python only writes metrics, prints progress and
saves checkpoints between calls. Output folder:

    config.json    the resolved configuration (what --resume reads back)
    metrics.csv    one row per evaluation per seed
    summary.json   final evaluation per seed and across seeds (deterministic: no timings)
    timing.json    compile time, wall time and steps/s (these differ from run to run)
    checkpoints/   orbax checkpoints of the whole vmapped training state
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from typing import Any, NoReturn, Sequence

from spgjax.cli import build_parser, config_overrides
from spgjax.config import ConfigError, HParams, TrainConfig, from_dict, resolve, to_dict

METRIC_COLUMNS = ("step", "seed", "test_return", "train_return", "episodes", "critic_loss", "actor_loss", "q_mean",
                  "improved", "fps")
SEED_AXIS = "seed"
# Columns that measure wall-clock time: they differ between two runs of the same command.
TIMING_COLUMNS = ("fps",)


def metric_columns(has_cost: bool) -> tuple[str, ...]:
    """METRIC_COLUMNS, with test_cost and train_cost after test_return and train_return for envs with costs
    (state.info["cost"]: the PointGoal tasks)."""
    if not has_cost:
        return METRIC_COLUMNS
    columns = list(METRIC_COLUMNS)
    columns.insert(columns.index("test_return") + 1, "test_cost")
    columns.insert(columns.index("train_return") + 1, "train_cost")
    return tuple(columns)


def _fail(message: str) -> NoReturn:
    sys.stderr.write(f"run.py: error: {message}\n")
    raise SystemExit(2)


def replay_bytes(config: TrainConfig, obs_size: int, action_size: int) -> int:
    from spgjax.per import _tree_size

    per_transition = 4 * (2 * obs_size + action_size + 2)
    tree = 4 * 2 * _tree_size(config.replay_capacity) if config.per else 0  # float32 levels: about 2P
    return config.seeds * (config.replay_capacity * per_transition + tree)


def _fmt(value: float) -> str:
    return "nan" if isinstance(value, float) and math.isnan(value) else repr(float(value))


def _read_rows(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _is_writer() -> bool:
    # Under jax.distributed every process runs this loop; process 0 alone writes the files (orbax's
    # checkpoints are written by all of them together).
    import jax

    return jax.process_index() == 0


def _write_json(path: str, data: Any) -> None:
    if _is_writer():
        with open(path, "w") as f:
            json.dump(data, f, indent=2)


def _write_rows(path: str, rows: list[dict[str, Any]], columns: Sequence[str] = METRIC_COLUMNS) -> None:
    if not _is_writer():
        return
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def _prepare(argv: Sequence[str] | None, presets: dict[str, dict[str, Any]]
             ) -> tuple[TrainConfig, HParams, str, bool, bool, int | None, tuple[str, int, int] | None]:
    """Parse and check everything before anything is written.

    Returns (config, hparams, out, resume, quiet, devices, distributed), where distributed is None or
    (coordinator address, number of processes, this process' id)."""
    args = build_parser(presets).parse_args(argv)
    distributed = None
    given = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if any(given):
        if not all(given):
            raise ConfigError("--coordinator, --num-processes and --process-id go together (one process per host)")
        if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
            raise ConfigError(f"--process-id must be in 0..{args.num_processes - 1} and --num-processes at least 1")
        distributed = (args.coordinator, args.num_processes, args.process_id)
    overrides = config_overrides(args)
    if args.preset is not None and args.preset not in presets:
        raise ConfigError(f"unknown --preset {args.preset!r}; valid: {', '.join(sorted(presets)) or 'none'}")
    if args.resume is not None:
        if overrides or args.out is not None or args.preset is not None:
            names = ", ".join("--" + k.replace("_", "-") for k in overrides) or "--out / --preset"
            raise ConfigError(f"--resume continues the saved config; drop {names}")
        out = args.resume
        config_path = os.path.join(out, "config.json")
        try:
            with open(config_path) as f:
                saved = json.load(f)
            config, hparams = from_dict(saved)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"--resume {out!r} is not a readable spgjax run folder ({type(err).__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else 'no config.json'})")
        if not os.path.isdir(os.path.join(out, "checkpoints")):
            raise ConfigError(f"--resume {out!r} holds no checkpoints/ folder")
        return config, hparams, out, True, args.quiet, args.devices, distributed
    config, hparams = resolve(overrides, presets.get(args.preset) if args.preset else None)
    out = args.out or os.path.join("results", f"{config.algo}-{config.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    # Under jax.distributed only process 0 checks: the others may find the folder it has just begun.
    first_process = distributed is None or distributed[2] == 0
    if first_process and os.path.exists(out) and (not os.path.isdir(out) or os.listdir(out)):
        raise ConfigError(f"--out {out!r} already exists and is not empty; choose a new folder, or --resume it")
    return config, hparams, out, False, args.quiet, args.devices, distributed


def main(argv: Sequence[str] | None = None, presets: dict[str, dict[str, Any]] | None = None) -> int:
    try:
        config, hparams, out, resuming, quiet, devices, distributed = _prepare(argv, presets or {})
    except ConfigError as err:
        _fail(str(err))
    if distributed is not None:
        import jax

        # One process per host, before any other JAX call: afterwards jax.devices() lists every host's devices
        # and the seed mesh spans them (README, "Several GPUs").
        coordinator, num_processes, process_id = distributed
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    try:
        return train_and_log(config, hparams, out, resuming=resuming, quiet=quiet, devices=devices)
    except ConfigError as err:  # raised before anything is written (the device count)
        _fail(str(err))
    except KeyboardInterrupt:
        sys.stderr.write(f"\nrun.py: interrupted; continue from the last checkpoint with: "
                         f"python experiments/run.py --resume {out}\n")
        return 130


def train_and_log(config: TrainConfig, hparams: HParams, out: str, resuming: bool = False, quiet: bool = False,
                  devices: int | None = None) -> int:
    """Run (or resume) a sweep and write its folder. ``devices``: how many devices share the seeds
    (``sharding.seed_device_count``; None picks the largest that divides the seed count)."""
    import jax
    import numpy as np

    from spgjax.checkpoint import Checkpointer
    from spgjax.sharding import gather, put_seeds, seed_device_count, seed_mesh, sweep_functions
    from spgjax.train import check_seeds_in_step, make_train
    from spgjax.versions import drift_message

    num_devices = seed_device_count(config.seeds, devices, len(jax.devices()))
    mesh = seed_mesh(num_devices) if num_devices > 1 else None

    def log(msg: str) -> None:
        if not quiet and _is_writer():
            print(msg, file=sys.stderr, flush=True)

    drifted = drift_message()
    if drifted:  # before building the env: an untested mujoco fails inside brax's loader with a traceback
        log(f"spgjax: warning: {drifted}")
    trainer = make_train(config, seed_axis=SEED_AXIS)
    log(f"spgjax: {config.algo} on {config.env} ({trainer.env.obs_size} obs, {trainer.env.action_size} actions), "
        f"{config.seeds} seed(s) x {config.num_envs} env(s), {config.steps} steps, jax {jax.__version__} on "
        f"{jax.devices()[0].device_kind}" + (f" x {num_devices} (seeds sharded)" if mesh else ""))
    log(f"spgjax: replay will allocate {replay_bytes(config, trainer.env.obs_size, trainer.env.action_size) / 2**20:.1f}"
        f" MiB on {jax.devices()[0].platform} ({config.seeds} x {config.replay_capacity} transitions)")

    seeds = [config.seed + i for i in range(config.seeds)]
    sweep = sweep_functions(trainer, hparams, seeds, mesh, SEED_AXIS)

    metrics_path = os.path.join(out, "metrics.csv")
    os.makedirs(out, exist_ok=True)
    checkpointer = Checkpointer(os.path.join(out, "checkpoints"))
    t_compile = time.perf_counter()
    state = sweep.init()
    rows: list[dict[str, Any]] = []
    if resuming:
        step = checkpointer.latest_step()
        if step is None:
            _fail(f"--resume {out!r}: no complete checkpoint in checkpoints/")
        # Restored onto the same sharding as a fresh state (the checkpoint holds whole arrays, so any device
        # count that divides the seeds can resume it).
        state = put_seeds(checkpointer.restore(state, step), mesh)
        try:
            check_seeds_in_step(gather(state.env_steps), gather(state.agent.num_updates))
        except ValueError as err:
            _fail(f"--resume {out!r}: {err}")
        # Rows logged after the checkpoint came from chunks the restored state has not run: drop them, the
        # resumed run writes them again (identically).
        if os.path.exists(metrics_path):
            rows = [r for r in _read_rows(metrics_path) if int(r["step"]) <= step]
        log(f"spgjax: resumed from step {step}")
    else:
        _write_json(os.path.join(out, "config.json"), to_dict(config, hparams))
    columns = metric_columns(trainer.env.has_cost)
    _write_rows(metrics_path, rows, columns)
    compiled_chunk = sweep.chunk.lower(state).compile()
    compile_s = time.perf_counter() - t_compile
    log(f"spgjax: compiled in {compile_s:.1f}s")

    start_chunk = int(gather(state.env_steps)[0]) // config.eval_every
    t_start = time.perf_counter()
    last_test = float("nan")
    for index in range(start_chunk, config.num_chunks):
        t0 = time.perf_counter()
        state, metrics = compiled_chunk(state)
        metrics = gather(metrics)
        dt = time.perf_counter() - t0
        step = int(metrics.env_steps[0])
        fps = config.eval_every / dt
        for i, seed in enumerate(seeds):
            rows.append({"step": step, "seed": seed, "test_return": _fmt(metrics.test_return[i]),
                         "train_return": _fmt(metrics.train_return[i]), "episodes": int(metrics.episodes[i]),
                         "critic_loss": _fmt(metrics.critic_loss[i]), "actor_loss": _fmt(metrics.actor_loss[i]),
                         "q_mean": _fmt(metrics.q_mean[i]), "improved": _fmt(metrics.improved[i]),
                         "fps": f"{fps:.1f}"})
            if trainer.env.has_cost:
                rows[-1].update(test_cost=_fmt(metrics.test_cost[i]), train_cost=_fmt(metrics.train_cost[i]))
        _write_rows(metrics_path, rows, columns)
        done = index + 1
        if config.checkpoint_every and step % config.checkpoint_every == 0 and done < config.num_chunks:
            checkpointer.save(step, state)
        last_test = float(np.mean(metrics.test_return))
        # The last chunk's pace: warm-up chunks (no updates) run many times faster than training ones.
        remaining = (config.num_chunks - done) * dt
        cost_note = f"  test cost {float(np.mean(metrics.test_cost)):7.1f}" if trainer.env.has_cost else ""
        log(f"step {step:>9}/{config.steps}  {fps * config.seeds:>8.0f} steps/s  ETA {remaining:6.0f}s  "
            f"test return {last_test:9.2f}{cost_note}")

    final_step = config.steps
    if checkpointer.latest_step() != final_step:
        checkpointer.save(final_step, state)
    checkpointer.close()
    result = gather(sweep.final_eval(state))
    per_seed = [{"seed": seed, "mean": float(result.mean[i]), "max": float(result.max[i]),
                 "std": float(result.std[i]), "returns": [float(r) for r in result.returns[i]]}
                for i, seed in enumerate(seeds)]
    if trainer.env.has_cost:  # episode cost (the summed cost indicator) beside the return
        for i, p in enumerate(per_seed):
            p.update(cost_mean=float(result.cost_mean[i]), cost_max=float(np.max(result.costs[i])),
                     costs=[float(c) for c in result.costs[i]])
    means = np.asarray([p["mean"] for p in per_seed])
    summary = {
        "algo": config.algo, "env": config.env, "steps": config.steps,
        "final_eval": {"episodes": config.final_eval_episodes, "episode_length": config.episode_length,
                       "per_seed": per_seed,
                       "across_seeds": {"mean": float(means.mean()), "std": float(means.std()),
                                        "max": float(max(p["max"] for p in per_seed)),
                                        "min_seed_mean": float(means.min())}},
        "last_test_return": {str(r["seed"]): float(r["test_return"]) for r in rows if int(r["step"]) == final_step},
    }
    if trainer.env.has_cost:
        costs = np.asarray([p["cost_mean"] for p in per_seed])
        summary["final_eval"]["across_seeds"].update(cost_mean=float(costs.mean()), cost_std=float(costs.std()))
        summary["last_test_cost"] = {str(r["seed"]): float(r["test_cost"]) for r in rows
                                     if int(r["step"]) == final_step}
    _write_json(os.path.join(out, "summary.json"), summary)
    _write_json(os.path.join(out, "timing.json"),
                {"compile_s": compile_s, "train_s": time.perf_counter() - t_start,
                 "device": jax.devices()[0].device_kind, "devices": num_devices, "processes": jax.process_count(),
                 "jax": jax.__version__})
    cost_note = (f", episode cost {summary['final_eval']['across_seeds']['cost_mean']:.1f}" if trainer.env.has_cost
                 else "")
    log(f"spgjax: final evaluation ({config.final_eval_episodes} x {config.episode_length} steps): mean "
        f"{summary['final_eval']['across_seeds']['mean']:.2f}{cost_note} across {config.seeds} seed(s); "
        f"written to {out}")
    return 0
