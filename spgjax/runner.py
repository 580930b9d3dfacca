"""The thin host loop behind experiments/run.py: compile once, run chunks, log, evaluate, checkpoint.

What the command will do is decided first (``spgjax.run.plan``, which imports no JAX); the run's members and
their folders are ``spgjax.run.grid``'s, the files ``spgjax.run.folder``'s and ``spgjax.run.summary``'s, the
folder's lock ``spgjax.run.lock``'s, Ctrl-C and SIGTERM ``spgjax.run.signals``'; the run itself is built by
``spgjax.build.make_train`` from the algorithm's registry entry. The run folder's files: ``spgjax.run``'s docstring.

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
* One process per folder: a second one (training or resuming) gets one line and exit 2; a lock left by a killed
  process of this host is taken over, with a line that says so.
* A full disk is one line naming the folder and the room a checkpoint needs (exit 4); every file is written whole
  or not at all, so the folder resumes from its last good checkpoint. A damaged checkpoint is set aside on resume.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any, NoReturn, Sequence

from spgjax.config import ConfigError, HParams, TrainConfig
from spgjax.run.folder import (check_room, checkpoint_steps, disk_full_message, is_writer, read_config,
                               restore_newest, restore_state)
from spgjax.run.grid import Grid
from spgjax.run.lock import lock_folder
from spgjax.run.plan import prepare
from spgjax.run.signals import StopRequest, in_worker
from spgjax.run.summary import (device_fields, divergence_advice, draw_curves, header_line, metric_columns, metric_rows,
                                write_summaries)

EXIT_DIVERGED = 3
EXIT_DISK_FULL = 4
# A periodic checkpoint also follows any chunk that ends this long after the last one (README, "Running").
CHECKPOINT_SECONDS = 600.0
SEED_AXIS = "seed"


def _fail(message: str) -> NoReturn:
    sys.stderr.write(f"run.py: error: {message}\n")
    raise SystemExit(2)


def main(argv: Sequence[str] | None = None, presets: dict[str, dict[str, Any]] | None = None) -> int:
    stop = StopRequest()
    if threading.current_thread() is threading.main_thread():
        stop.install()
    if stop.requested:  # a signal that reached the run before this one after it had ended (a suite's program)
        sys.stderr.write(f"run.py: {stop.name} arrived between runs: this one did not start\n")
        return stop.answer()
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
    ``grid``: traced field -> values; every combination is a cell (``run.grid.Grid``), its seeds vmapped beside
    the other cells' in the one program. Returns the exit status: 0, EXIT_DIVERGED, or the stop signal's. The
    folder is locked (``run.lock``) from before its first write to the end."""
    stop = stop or StopRequest()
    try:
        return _train_and_log(config, hparams, out, resuming, quiet, devices, stop, notes, changed_hparams, curves,
                              tensorboard, grid)
    except Exception as err:  # DiskFull, another OSError, or orbax's ValueError wording of a failed write
        message = disk_full_message(err, out)
        if message is None:
            raise
        # Every file is written whole or not at all, and a failed save is cleared away: the folder is as the
        # last good checkpoint left it, and resumes.
        sys.stderr.write(f"run.py: error: {message}\n")
        return EXIT_DISK_FULL
    finally:
        stop.run_cleanup()


def _train_and_log(config, hparams, out, resuming, quiet, devices, stop, notes, changed_hparams, curves, tensorboard,
                   grid) -> int:
    import jax
    import numpy as np

    from spgjax.checkpoint import Checkpointer, state_bytes
    from spgjax.build import make_train
    from spgjax.sharding import gather, put_seeds, seed_device_count, seed_mesh, sweep_functions
    from spgjax.training.base import check_seeds_in_step
    from spgjax.training.metrics import divergence, saturation
    from spgjax.versions import drift_message

    cells = Grid(config, hparams, out, grid)
    num_devices = seed_device_count(len(cells.member_seeds), devices, len(jax.devices()))
    mesh = seed_mesh(num_devices) if num_devices > 1 else None

    def log(msg: str, always: bool = False) -> None:  # always: even with --quiet (files not as they were)
        if (always or not quiet) and is_writer():
            print(msg, file=sys.stderr, flush=True)

    previous_steps = read_config(out)[0].steps if resuming and os.path.exists(os.path.join(out, "config.json")) else None
    if resuming and previous_steps == config.steps and not changed_hparams \
            and os.path.exists(os.path.join(out, "summary.json")) and config.steps in checkpoint_steps(out):
        log(f"spgjax: {out} is finished ({config.steps} steps); nothing to do (extend it with --resume {out} "
            f"--steps N)")
        return 0
    if is_writer():  # before anything is built: a second process on the folder is told at once
        try:
            taken_over = lock_folder(out, stop.cleanup)
        except ConfigError as err:
            _fail(str(err))
        if taken_over:
            log(f"spgjax: warning: {taken_over}", always=True)
    for note in notes:
        log(f"spgjax: note: {note}")
    drifted = drift_message()
    if drifted:  # before building the env: an untested mujoco fails inside brax's loader with a traceback
        log(f"spgjax: warning: {drifted}")
    trainer = make_train(config, seed_axis=SEED_AXIS)
    sweep = sweep_functions(trainer, cells.member_hparams, cells.member_seeds, mesh, SEED_AXIS)
    transferred = None
    if config.init_from is not None and not checkpoint_steps(out):
        from spgjax.transfer import load_parts

        # Read (and every shape checked) before anything is written: a mismatch is one line, exit 2.
        transferred = load_parts(config, jax.eval_shape(sweep.init))
    os.makedirs(out, exist_ok=True)
    # A new run's config.json before compiling: a folder stopped from here on can be resumed (README, "Running").
    # A resume's changes (traced values, the length) only with the first checkpoint that holds them: one that
    # fails or is killed before it leaves config.json as its checkpoints are, and its history without them.
    rewrite = not resuming or bool(changed_hparams) or previous_steps != config.steps
    if rewrite and not resuming:
        cells.write_configs(changed_hparams)
        rewrite = False
    resume_hint = f"continue with: python experiments/run.py --resume {out}"
    stop.message = resume_hint[0].upper() + resume_hint[1:]

    log(header_line(cells, trainer.env, num_devices))
    log(f"spgjax: {trainer.describe(len(cells.member_seeds))}")
    checkpointer = Checkpointer(os.path.join(out, "checkpoints"))

    def save(step: int, state, checkpoint: bool = True) -> None:
        """A checkpoint, then each cell's policy file of the same step (spgjax.policy), so the policy on disk is
        the latest checkpoint's (a kill between the two leaves the previous one, which the resumed run replaces)."""
        from spgjax.policy import export_state

        nonlocal rewrite
        if checkpoint:
            if is_writer():
                check_room(out, checkpoint_room, resume_hint)
            checkpointer.save(step, state)
        if rewrite:
            cells.write_configs(changed_hparams)
            rewrite = False
        for c, (cell, cell_dir) in enumerate(zip(cells.cells, cells.dirs)):
            export_state(cell_dir, config, cell.hparams, trainer, state, cells.seeds, cells.members(c), is_writer())

    t_compile = time.perf_counter()
    state = in_worker(sweep.init)
    # Room for one more checkpoint (orbax writes the new one before it deletes the oldest kept), with a tenth and
    # a MiB for its metadata and the policy files; checked before compiling and before every save.
    checkpoint_room = int(state_bytes(state) * 1.1) + 2**20
    if is_writer():
        check_room(out, checkpoint_room, resume_hint if resuming else "run the same command again")
    if transferred is not None:
        from spgjax.transfer import apply_parts

        state = put_seeds(apply_parts(state, transferred, config.seeds), mesh)
        log(f"spgjax: started from {config.init_from}'s final checkpoint: {config.init_parts.replace(',', ', ')}")
    step = checkpointer.latest_step() if resuming else None
    if step is not None:
        try:
            restored, step, set_aside = restore_newest(checkpointer, lambda at: restore_state(
                checkpointer, at, state, config, changed_hparams, trainer.agent.learning_rates),
                "resuming from step {step}")
            state = put_seeds(restored, mesh)
            check_seeds_in_step(gather(state.env_steps), gather(state.agent.num_updates))
        except (ConfigError, ValueError) as err:
            # os._exit: orbax's threads, left by a damaged checkpoint, print tracebacks as the interpreter ends.
            sys.stderr.write(f"run.py: error: --resume {out!r}: {err}\n")
            stop.exit_now(2)
        for line in set_aside + cells.keep_rows_until(step):
            log(f"spgjax: warning: {line}", always=True)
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
    cells.write_rows(columns)
    boards = []
    if tensorboard and is_writer():
        from spgjax.plots import TensorBoardLog

        boards = [TensorBoardLog(d, cells.seeds, resumed_step=step) for d in cells.dirs]
    compile_s = time.perf_counter() - t_compile
    log(f"spgjax: compiled in {compile_s:.1f}s")

    t_start = time.perf_counter()
    last_saved, last_save_time = step, time.perf_counter()
    saturation_warned = False  # once a run: the metric stays in metrics.csv's 'saturated' column
    stop.training = True
    status = 0
    while env_steps < config.steps:
        length = config.chunk_end(env_steps) - env_steps
        if length not in compiled:  # the shorter last chunk: compiled when it is reached
            t0 = time.perf_counter()
            compiled[length] = in_worker(lambda: sweep.chunk_of(length).lower(state).compile())
            compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        # The state stays on the devices; only the chunk's metrics come to the host.
        state, metrics = in_worker(lambda: (lambda new, logged: (new, gather(logged)))(*compiled[length](state)))
        dt = time.perf_counter() - t0
        env_steps = int(metrics.env_steps[0])
        fps = length / dt
        cells.write_rows(columns, metric_rows(metrics, cells.member_seeds, trainer.env.has_cost, fps), boards)
        diverged = divergence(metrics, cells.member_names)
        if diverged:
            sys.stderr.write(f"run.py: error: training diverged at step {env_steps}: {diverged}; "
                             f"{divergence_advice(cells, last_saved)}\n")
            status = EXIT_DIVERGED
            break
        saturated = None if saturation_warned else saturation(metrics, cells.member_names)
        if saturated:
            saturation_warned = True
            log(f"spgjax: warning: at step {env_steps:,} the actor is saturated (action elements beyond |a| = 0.99 on "
                f"the replayed states): {saturated}. tanh's gradient vanishes there, so it may stay there; "
                f"--actor-preactivation-penalty (e.g. 0.1) keeps an actor off the bounds", always=True)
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
        if curves and is_writer() and cells.rows[0]:
            draw_curves(cells, hparams.cost_limit if trainer.env.has_cost else None)

    if status == 0:
        # The policy files of the final state, even where its checkpoint exists (a run killed between the two).
        in_worker(lambda: save(config.steps, state, checkpoint=checkpointer.latest_step() != config.steps))
        checkpointer.close()
        result = gather(in_worker(lambda: jax.block_until_ready(sweep.final_eval(state))))
        timing = dict(compile_s=compile_s, train_s=time.perf_counter() - t_start, **device_fields(num_devices))
        log(write_summaries(cells, trainer.env.has_cost, result._asdict(), timing))
        draw()
        if stop.requested:
            # The signal came during the last chunk: the run finished and its folder is complete, but the process
            # was asked to stop, so an in-process caller (a suite, the transfer chain) must not go on to its next.
            sys.stderr.write(f"run.py: {stop.name}: the run had reached its last step; it "
                             "finished, and its folder is complete\n")
            return stop.answer()
        return 0
    checkpointer.close()
    if status == EXIT_DIVERGED:
        draw()
    if stop.requested:
        stop.exit_now(status)  # not a return: see StopRequest
    return status

