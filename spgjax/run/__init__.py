"""The host side of a training run, by job, below the loop (``spgjax.runner``: argv to files) that builds on them:

- ``plan``: what a command will do (a new run, the same run again, a resume), decided before anything is written;
  imports no JAX.
- ``folder``: the run folder's files (config.json and its history, metrics.csv rows, strict JSON, checkpoint
  steps) and restoring a checkpoint into a state.
- ``grid``: the members of one program (a plain run's seeds, or a --grid's cells and their seeds) and their folders.
- ``summary``: metrics.csv's columns and rows, summary.json, timing.json, the curves and the closing line.
- ``lock``: the advisory lock a training process holds on its folder.
- ``signals``: Ctrl-C and SIGTERM, and the worker thread that lets the main thread answer them.

``policy``, ``transfer``, ``evaluate`` and the experiment scripts read run folders through ``folder`` and never
import the loop.

A run folder:

    config.json    the resolved configuration (what --resume reads back), with its history of resumes
    metrics.csv    one row per evaluation per seed
    summary.json   final evaluation per seed and across seeds (deterministic: no timings)
    timing.json    compile time, wall time and the device (these differ from run to run)
    curves.png     test return (and cost) against env steps, drawn when the run ends (--no-curves: not drawn)
    tensorboard/   with --tensorboard: metrics.csv's rows as TensorBoard scalars, one event folder per seed
    checkpoints/   orbax checkpoints of the whole vmapped training state (N.unreadable: one set aside as damaged)
    policy.npz     the deterministic policy of the latest checkpoint, every seed's (spgjax.load_policy reads it)
    .lock          while a process trains or resumes in it: that process's pid and host
"""
