"""The thin host loop behind experiments/run.py: compile once, run chunks, log, evaluate, checkpoint.

What the command will do is decided first (``spgjax.run.plan``, which imports no JAX); the run folder's files
are read and written by ``spgjax.run.folder``; Ctrl-C and SIGTERM are ``spgjax.run.signals``'.

Everything between two evaluations is one compiled call; Python only writes metrics, prints progress and
saves checkpoints between calls. What it guarantees:

* Interruption: the first Ctrl-C or SIGTERM stops the run at the end of the current chunk, after a
  checkpoint (exit 130 or 143); during compilation, before any training, it stops at once. A second one stops
  at once. The blocking calls run in a worker thread so that the signal is handled when it arrives.
* config.json is written before compiling, so a folder stopped at any point can be resumed (or the same
  command run again on it when it holds no checkpoint yet).
* Divergence: a chunk whose losses or parameters are not finite ends the run with one line naming the step,
  the seed and the quantity (exit 3); its state is not checkpointed, so the last checkpoint is a good one,
  and ``--resume DIR --actor-lr ...`` continues from it with other traced hyperparameters.
* summary.json is strict JSON: a non-finite number is written as null and named under "non_finite".

Output folder:

    config.json    the resolved configuration (what --resume reads back)
    metrics.csv    one row per evaluation per seed
    summary.json   final evaluation per seed and across seeds (deterministic: no timings)
    timing.json    compile time, wall time and steps/s (these differ from run to run)
    curves.png     test return (and cost) against env steps, drawn when the run ends (--no-curves: not drawn)
    tensorboard/   with --tensorboard: metrics.csv's rows as TensorBoard scalars, one event folder per seed
    checkpoints/   orbax checkpoints of the whole vmapped training state
    policy.npz     the deterministic policy of the latest checkpoint, every seed's (spgjax.load_policy reads it)
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from typing import Any, NoReturn, Sequence

from spgjax.config import ConfigError, HParams, TrainConfig, to_dict
from spgjax.run.folder import (OPTIONAL_FIELDS, checkpoint_steps, history, is_writer, read_config, read_rows,
                               strict_json, write_json, write_rows)
from spgjax.run.plan import grid_cells, prepare
from spgjax.run.signals import StopRequest, in_worker

# metrics.csv: these, with the agent's own metrics (train.ChunkMetrics.agent, by name) before fps.
LOOP_COLUMNS = ("step", "seed", "test_return", "train_return", "episodes")
EXIT_DIVERGED = 3
# A periodic checkpoint also follows any chunk that ends this long after the last one (README, "Running").
CHECKPOINT_SECONDS = 600.0
SEED_AXIS = "seed"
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


def metric_rows(metrics, seeds: Sequence[int], has_cost: bool, fps: float) -> list[dict[str, Any]]:
    """One metrics.csv row per seed from a chunk's (host) ChunkMetrics."""
    rows = []
    for i, seed in enumerate(seeds):
        row = {"step": int(metrics.env_steps[i]), "seed": seed, "test_return": _fmt(metrics.test_return[i]),
               "train_return": _fmt(metrics.train_return[i]), "episodes": int(metrics.episodes[i])}
        if has_cost:
            row.update(test_cost=_fmt(metrics.test_cost[i]), train_cost=_fmt(metrics.train_cost[i]))
        row.update({name: _fmt(value[i]) for name, value in metrics.agent.items()})
        rows.append({**row, "fps": f"{fps:.1f}"})
    return rows


def _fail(message: str) -> NoReturn:
    sys.stderr.write(f"run.py: error: {message}\n")
    raise SystemExit(2)


def replay_bytes(config: TrainConfig, obs_size: int, action_size: int, num_constraints: int = 0) -> int:
    from spgjax.replay.prioritised import _tree_size

    per_transition = 4 * (2 * obs_size + action_size + 3 + num_constraints)  # reward, terminated, cost
    tree = 4 * 2 * _tree_size(config.replay_capacity) if config.per else 0  # float32 levels: about 2P
    return config.seeds * (config.replay_capacity * per_transition + tree)


def _fmt(value: float) -> str:
    return "nan" if isinstance(value, float) and math.isnan(value) else repr(float(value))


def main(argv: Sequence[str] | None = None, presets: dict[str, dict[str, Any]] | None = None) -> int:
    stop = StopRequest()
    if threading.current_thread() is threading.main_thread():
        stop.install()
    try:
        plan = prepare(argv, presets or {})
    except ConfigError as err:
        _fail(str(err))
    if plan.distributed is not None:
        import jax

        # One process per host, before any other JAX call: afterwards jax.devices() lists every host's devices
        # and the seed mesh spans them (README, "Several GPUs").
        coordinator, num_processes, process_id = plan.distributed
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    try:
        return train_and_log(plan.config, plan.hparams, plan.out, resuming=plan.resuming, quiet=plan.quiet,
                             devices=plan.devices, stop=stop, notes=plan.notes, changed_hparams=plan.changed_hparams,
                             grid=plan.grid, **plan.outputs)
    except ConfigError as err:  # raised before anything is written (the device count)
        _fail(str(err))


def console() -> int:
    """The ``spgjax-run`` command of an installed spgjax: experiments/run.py's, with the thesis' presets."""
    from spgjax.presets import PRESETS

    return main(presets=PRESETS)


def train_and_log(config: TrainConfig, hparams: HParams, out: str, resuming: bool = False, quiet: bool = False,
                  devices: int | None = None, stop: StopRequest | None = None, notes: Sequence[str] = (),
                  changed_hparams: dict[str, float] | None = None, curves: bool = True,
                  tensorboard: bool = False, grid: dict[str, list[float]] | None = None) -> int:
    """Run (or resume) a sweep and write its folder. ``devices``: how many devices share the seeds
    (``sharding.seed_device_count``; None picks the largest that divides the seed count). ``curves``: draw
    curves.png when the run ends (finished or diverged); ``tensorboard``: event files after every chunk.
    ``grid``: traced field -> values; every combination is a cell, its seeds vmapped beside the other cells' in
    the one program, with a run folder of its own under ``out`` (config.json, metrics.csv, summary.json, ...),
    while ``out`` keeps the grid's config.json, the shared checkpoints and a summary.json of every cell. Returns
    the exit status: 0, EXIT_DIVERGED, or the stop signal's (``stop``)."""
    stop = stop or StopRequest()
    import jax
    import numpy as np

    from spgjax.checkpoint import Checkpointer
    from spgjax.sharding import gather, put_seeds, seed_device_count, seed_mesh, sweep_functions
    from spgjax.training.offpolicy import check_seeds_in_step
    if config.on_policy:
        from spgjax.training.onpolicy import make_train
    else:
        from spgjax.training.offpolicy import make_train
    from spgjax.versions import drift_message

    cells = grid_cells(config, hparams, grid)
    cell_dirs = [os.path.join(out, cell.name) if cell.name else out for cell in cells]
    seeds = [config.seed + i for i in range(config.seeds)]
    # The program's members: each cell's seeds, cell after cell (member c * seeds + i: cell c, seed i).
    member_seeds = [seed for _ in cells for seed in seeds]
    num_devices = seed_device_count(len(member_seeds), devices, len(jax.devices()))
    mesh = seed_mesh(num_devices) if num_devices > 1 else None

    def log(msg: str) -> None:
        if not quiet and is_writer():
            print(msg, file=sys.stderr, flush=True)

    for note in notes:
        log(f"spgjax: note: {note}")
    drifted = drift_message()
    if drifted:  # before building the env: an untested mujoco fails inside brax's loader with a traceback
        log(f"spgjax: warning: {drifted}")
    metrics_paths = [os.path.join(d, "metrics.csv") for d in cell_dirs]
    config_path = os.path.join(out, "config.json")
    previous_steps = read_config(out)[0].steps if resuming and os.path.exists(config_path) else None
    summary_path = os.path.join(out, "summary.json")
    if resuming and previous_steps == config.steps and not changed_hparams and os.path.exists(summary_path) \
            and config.steps in checkpoint_steps(out):
        log(f"spgjax: {out} is finished ({config.steps} steps); nothing to do (extend it with --resume {out} "
            f"--steps N)")
        return 0
    trainer = make_train(config, seed_axis=SEED_AXIS)
    sweep = sweep_functions(trainer, [cell.hparams for cell in cells for _ in seeds] if grid else hparams,
                            member_seeds, mesh, SEED_AXIS)
    transferred = None
    if config.init_from is not None and not checkpoint_steps(out):
        from spgjax.transfer import load_parts

        # Read (and every shape checked) before anything is written: a mismatch is one line, exit 2.
        transferred = load_parts(config, jax.eval_shape(sweep.init))
    os.makedirs(out, exist_ok=True)
    # Before compiling: a folder stopped from here on can be resumed (README, "Running").
    if not resuming or changed_hparams or previous_steps != config.steps:
        write_json(config_path, {**to_dict(config, hparams), **history(config_path, changed_hparams),
                                  **({"grid": grid, "cells": [cell.name for cell in cells]} if grid else {})})
        for cell, cell_dir in zip(cells, cell_dirs):
            if cell.name:  # a grid's cell: a run folder of its own, which --resume of the grid folder continues
                os.makedirs(cell_dir, exist_ok=True)
                write_json(os.path.join(cell_dir, "config.json"), {**to_dict(config, cell.hparams),
                                                                    "grid_run": os.pardir})
    stop.message = f"Continue with: python experiments/run.py --resume {out}"

    log(f"spgjax: {config.algo} on {config.env} ({trainer.env.obs_size} obs, {trainer.env.action_size} actions), "
        f"{config.seeds} seed(s) x {config.num_envs} env(s)" + (f" x {len(cells)} grid cells" if grid else "")
        + f", {config.steps} steps, jax {jax.__version__} on "
        f"{jax.devices()[0].device_kind}" + (f" x {num_devices} (seeds sharded)" if mesh else ""))
    if config.on_policy:
        log(f"spgjax: each update learns from {config.rollout_steps} env steps per seed ({config.num_envs} envs x "
            f"{config.unroll_length} steps x {config.unrolls_per_update} unrolls), {config.ppo_epochs} epochs of "
            f"{config.ppo_minibatches} minibatches")
    else:
        replay_mib = replay_bytes(config, trainer.env.obs_size, trainer.env.action_size,
                                  len(trainer.env.constraint_names)) / 2**20 * len(cells)
        log(f"spgjax: replay will allocate {replay_mib:.1f}"
            f" MiB on {jax.devices()[0].platform} ({len(member_seeds)} x {config.replay_capacity} transitions)")

    checkpointer = Checkpointer(os.path.join(out, "checkpoints"))

    def save(step: int, state, checkpoint: bool = True) -> None:
        """A checkpoint, then each cell's policy file of the same step (spgjax.policy), so the policy on disk is
        the latest checkpoint's (a kill between the two leaves the previous one, which the resumed run replaces)."""
        from spgjax.policy import export_state

        if checkpoint:
            checkpointer.save(step, state)
        for c, (cell, cell_dir) in enumerate(zip(cells, cell_dirs)):
            export_state(cell_dir, config, cell.hparams, trainer, state, seeds,
                         slice(c * len(seeds), (c + 1) * len(seeds)), write=is_writer())

    t_compile = time.perf_counter()
    state = in_worker(sweep.init)
    if transferred is not None:
        from spgjax.transfer import apply_parts

        state = put_seeds(apply_parts(state, transferred, config.seeds), mesh)
        log(f"spgjax: started from {config.init_from}'s final checkpoint: {config.init_parts.replace(',', ', ')}")
    cell_rows: list[list[dict[str, Any]]] = [[] for _ in cells]
    step = checkpointer.latest_step() if resuming else None
    if step is not None:
        state = put_seeds(_restore(checkpointer, step, state, config, changed_hparams, trainer.agent), mesh)
        try:
            check_seeds_in_step(gather(state.env_steps), gather(state.agent.num_updates))
        except ValueError as err:
            _fail(f"--resume {out!r}: {err}")
        # Rows logged after the checkpoint came from chunks the restored state has not run: drop them, the
        # resumed run writes them again (identically).
        cell_rows = [[r for r in read_rows(path) if int(r["step"]) <= step] if os.path.exists(path) else []
                     for path in metrics_paths]
        log(f"spgjax: resumed from step {step}")
    env_steps = int(gather(state.env_steps)[0])
    compiled = {}
    if env_steps < config.steps:
        length = config.chunk_end(env_steps) - env_steps
        # One trace gives both the program and the agent's metric names (the keys of ChunkMetrics.agent):
        # tracing a chunk costs a small run.py process more than compiling it, once the compilation is cached.
        traced = in_worker(lambda: sweep.chunk_of(length).trace(state))
        agent_metrics = tuple(sorted(traced.out_info[1].agent))
        compiled[length] = in_worker(lambda: traced.lower().compile())
    else:  # a finished run given --resume: nothing to compile, the names alone are traced
        agent_metrics = trainer.metric_names()
    columns = metric_columns(trainer.env.has_cost, agent_metrics)
    for path, rows in zip(metrics_paths, cell_rows):
        write_rows(path, rows, columns)
    boards = []
    if tensorboard and is_writer():
        from spgjax.plots import TensorBoardLog

        boards = [TensorBoardLog(d, seeds, resumed_step=step) for d in cell_dirs]
    compile_s = time.perf_counter() - t_compile
    log(f"spgjax: compiled in {compile_s:.1f}s")

    t_start = time.perf_counter()
    last_saved, last_save_time = step, time.perf_counter()
    stop.training = True
    status = 0
    while env_steps < config.steps:
        length = config.chunk_end(env_steps) - env_steps
        if length not in compiled:  # the shorter last chunk: compiled when it is reached
            t0 = time.perf_counter()
            compiled[length] = in_worker(lambda: sweep.chunk_of(length).lower(state).compile())
            compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        state, metrics = in_worker(lambda: _run_chunk(compiled[length], state, gather))
        dt = time.perf_counter() - t0
        env_steps = int(metrics.env_steps[0])
        fps = length / dt
        new_rows = metric_rows(metrics, member_seeds, trainer.env.has_cost, fps)
        for c, (path, rows) in enumerate(zip(metrics_paths, cell_rows)):
            rows.extend(new_rows[c * len(seeds):(c + 1) * len(seeds)])
            write_rows(path, rows, columns)
            if boards:
                boards[c].write(new_rows[c * len(seeds):(c + 1) * len(seeds)])
        diverged = divergence(metrics, [f"{cell.name}, seed {seed}" if cell.name else f"seed {seed}"
                                        for cell in cells for seed in seeds])
        if diverged:
            if grid:  # a grid's hyperparameters are the cells'; --resume cannot change them
                where = "run the diverged cell on its own with smaller learning rates (--actor-lr, --critic-lr)"
            elif last_saved is not None:
                where = (f"the last good checkpoint is step {last_saved}; continue from it with other "
                         f"hyperparameters, e.g. python experiments/run.py --resume {out} --actor-lr "
                         f"{hparams.actor_lr / 10:g} --critic-lr {hparams.critic_lr / 10:g}")
            else:
                where = "no checkpoint was saved before it"
            sys.stderr.write(f"run.py: error: training diverged at step {env_steps}: {diverged}; {where}\n")
            status = EXIT_DIVERGED
            break
        chunk_index = -(-env_steps // config.eval_every)
        periodic = config.checkpoint_chunks is not None and (
            chunk_index % config.checkpoint_chunks == 0 or time.perf_counter() - last_save_time >= CHECKPOINT_SECONDS)
        if env_steps < config.steps and (periodic or stop.requested):
            in_worker(lambda: save(env_steps, state))
            last_saved, last_save_time = env_steps, time.perf_counter()
        if stop.requested and env_steps < config.steps:
            if is_writer():  # said even with --quiet: it is the answer to the user's signal
                sys.stderr.write(f"run.py: stopped at step {env_steps} with a checkpoint; continue with: python "
                                 f"experiments/run.py --resume {out}\n")
            status = stop.exit_code
            break
        remaining = (config.steps - env_steps) / max(fps, 1e-9)
        cost_note = f"  test cost {float(np.mean(metrics.test_cost)):7.1f}" if trainer.env.has_cost else ""
        log(f"step {env_steps:>9}/{config.steps}  {fps * config.seeds:>8.0f} steps/s  ETA {remaining:6.0f}s  "
            f"test return {float(np.mean(metrics.test_return)):9.2f}{cost_note}")

    for board in boards:
        board.close()

    def draw() -> None:  # after everything else is written: a figure is never in the way of a checkpoint
        if not (curves and is_writer() and cell_rows[0]):
            return
        from spgjax.plots import draw_curves

        limit = hparams.cost_limit if trainer.env.has_cost else None
        for cell, cell_dir, rows in zip(cells, cell_dirs, cell_rows):
            draw_curves({cell.name or config.algo: rows}, os.path.join(cell_dir, "curves.png"),
                        f"{config.algo} on {config.env}" + (f", {cell.name}" if cell.name else ""), limit)
        if grid:  # the grid folder: every cell's curve in one figure
            draw_curves({cell.name: rows for cell, rows in zip(cells, cell_rows)}, os.path.join(out, "curves.png"),
                        f"{config.algo} on {config.env}", limit)

    if status == 0:
        # The policy files of the final state, even where its checkpoint exists (a run killed between the two).
        in_worker(lambda: save(config.steps, state, checkpoint=checkpointer.latest_step() != config.steps))
        checkpointer.close()
        log(_write_summaries(config, cells, cell_dirs, trainer, sweep, state, seeds, cell_rows, out, gather,
                             compile_s, t_start, num_devices))
        draw()
        return 0
    checkpointer.close()
    if status == EXIT_DIVERGED:
        draw()
    if stop.requested:
        sys.stderr.flush()
        os._exit(status)  # not a return: see StopRequest
    return status


def _run_chunk(compiled_chunk, state, gather):
    state, metrics = compiled_chunk(state)
    return state, gather(metrics)


def divergence(metrics, members: Sequence[str]) -> str | None:
    """The first non-finite quantity of a chunk, as "MEMBER: NAME is VALUE" (members named "seed S", or "CELL,
    seed S" in a grid), or None. A metric counts only where the chunk computed it (actor_loss is nan by design
    in a chunk without actor updates, every update metric in a chunk of warm-up)."""
    for i, member in enumerate(members):
        if not metrics.finite[i]:
            return f"{member}: the agent's parameters or optimiser state are not finite"
        for name in sorted(metrics.nonfinite):
            if metrics.nonfinite[name][i]:
                return f"{member}: {name} is {float(metrics.agent[name][i])}"
    return None


def _restore(checkpointer, step: int, template, config: TrainConfig, changed_hparams, agent):
    """The checkpoint at ``step`` restored into ``template``'s structure. A run extended to more steps may have
    a larger replay buffer (its capacity is min(--buffer-size, --steps)): the checkpoint is read at the size it
    was saved with and padded (``replay.pad_capacity``). Changed traced hyperparameters are applied."""
    from spgjax.replay import pad_capacity

    # The replay capacity it was saved with: the length of its stored rewards (after the seed axis).
    shape = checkpointer.saved_shape(step, ("replay", "data", "reward"))
    saved = None if shape is None else int(shape[1])
    if saved is not None and saved != config.replay_capacity:
        like = template.replace(replay=pad_capacity(template.replay, saved, shrink=True))
        state = checkpointer.restore(like, step, OPTIONAL_FIELDS)
        state = state.replace(replay=pad_capacity(state.replay, config.replay_capacity))
    else:
        state = checkpointer.restore(template, step, OPTIONAL_FIELDS)
    if changed_hparams:
        from spgjax.training.offpolicy import with_hparams

        state = with_hparams(state, changed_hparams, agent.learning_rates)
    return state


def _write_summaries(config, cells, cell_dirs, trainer, sweep, state, seeds, cell_rows, out, gather, compile_s,
                     t_start, num_devices) -> str:
    """The final evaluation of every member, written as each cell's summary.json and timing.json (and, for a
    grid, the grid folder's summary.json of every cell's figures across seeds); returns the closing log line."""
    import jax

    result = gather(in_worker(lambda: jax.block_until_ready(sweep.final_eval(state))))
    timing = {"compile_s": compile_s, "train_s": time.perf_counter() - t_start,
              "device": jax.devices()[0].device_kind, "devices": num_devices, "processes": jax.process_count(),
              "jax": jax.__version__}
    summaries = {}
    for c, (cell, cell_dir, rows) in enumerate(zip(cells, cell_dirs, cell_rows)):
        members = slice(c * len(seeds), (c + 1) * len(seeds))
        summaries[cell.name] = _write_summary(config, cell.hparams, trainer, jax.tree.map(lambda x: x[members], result),
                                              seeds, rows, cell_dir)
        write_json(os.path.join(cell_dir, "timing.json"), timing)
    if cells[0].name:  # a grid (even of one combination): its folder's own summary, which marks it finished
        grid_summary, _ = strict_json({"algo": config.algo, "env": config.env, "steps": config.steps,
                                       "cells": {name: s["final_eval"]["across_seeds"] for name, s in summaries.items()}})
        write_json(os.path.join(out, "summary.json"), grid_summary)
        write_json(os.path.join(out, "timing.json"), timing)
    lines = []
    for name, summary in summaries.items():
        across = summary["final_eval"]["across_seeds"]
        cost = across.get("cost_mean")
        cost_note = f", episode cost {cost:.1f}" if cost is not None else ""
        lines.append(f"mean {_fmt(across['mean'] if across['mean'] is not None else float('nan'))}{cost_note}"
                     + (f" ({name})" if name else ""))
    return (f"spgjax: final evaluation ({config.final_eval_episodes} x {config.episode_length} steps): "
            f"{'; '.join(lines)} across {config.seeds} seed(s); written to {out}")


def _write_summary(config, hparams, trainer, result, seeds, rows, out) -> dict[str, Any]:
    """One cell's summary.json from its members' final evaluation (``result``, host arrays, seed axis first)."""
    import numpy as np

    per_seed = [{"seed": seed, "mean": float(result.mean[i]), "max": float(result.max[i]),
                 "std": float(result.std[i]), "returns": [float(r) for r in result.returns[i]]}
                for i, seed in enumerate(seeds)]
    if trainer.env.has_cost:  # episode cost (the summed cost indicator) beside the return
        for i, p in enumerate(per_seed):
            p.update(cost_mean=float(result.cost_mean[i]), cost_max=float(np.max(result.costs[i])),
                     costs=[float(c) for c in result.costs[i]],
                     within_cost_limit=float(np.mean(result.costs[i] <= hparams.cost_limit)))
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
    if trainer.env.has_cost:
        costs = np.asarray([p["cost_mean"] for p in per_seed])
        summary["final_eval"]["across_seeds"].update(
            cost_mean=float(costs.mean()), cost_std=float(costs.std()), cost_limit=hparams.cost_limit,
            within_cost_limit=float(np.mean([p["within_cost_limit"] for p in per_seed])))
        summary["last_test_cost"] = {str(r["seed"]): float(r["test_cost"]) for r in rows
                                     if int(r["step"]) == config.steps}
    summary, non_finite = strict_json(summary)
    if non_finite:
        summary["non_finite"] = non_finite  # written as null above
    write_json(os.path.join(out, "summary.json"), summary)
    return summary
