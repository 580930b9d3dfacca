"""Starting a run from a finished run's networks (``--init-from RUN_DIR --init-parts ...``): Bounded Transfer
Learning's stages (thesis 5.4.2.2), each starting from the previous stage's final checkpoint.

What is taken: the parameters of the parts asked for, and their target networks, from the source's final
checkpoint, at the paths each algorithm's registry entry declares (``registry.state_parts``). Everything else is the new run's own fresh state: optimiser states (Adam's moments start at
zero), an empty replay buffer, new envs and keys. Seed i of the new run takes seed i of the source (or a
one-seed source's networks, in every seed).

``check_source`` reads only JSON and folder names (no JAX), so the CLI rejects a folder with no finished run or
a part the source does not have before anything is written; ``load_parts`` reads the arrays (orbax's partial
restore: the source's replay buffer is never read) and checks every shape against the new run's.

A source may also be a folder of a finished run's small files with its parts file (``PARTS_FILE``, written by
``save_parts``: every part's arrays of the final checkpoint, a few MiB where the checkpoint holds the replay
buffer too): what bounded_transfer.py ``--keep`` keeps of a stage, so that a later machine can run the next one.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from spgjax.config import ConfigError, TrainConfig, from_dict, parse_parts
from spgjax.registry import PART_NAMES, REGISTRY, state_parts
from spgjax.trees import get_path, has_path, set_path


def _has_part(algo: str, part: str) -> bool:
    return part in REGISTRY[algo].parts


PARTS_FILE = "parts.npz"


def parts_step(source: str) -> int | None:
    """The step of the final checkpoint that ``source``'s parts file was taken from (None: no readable one)."""
    try:
        with np.load(os.path.join(source, PARTS_FILE)) as saved:
            return int(saved["step"])
    except (OSError, ValueError, KeyError):
        return None


def _from_checkpoint(source: str, step: int) -> bool:
    from spgjax.run.folder import checkpoint_steps

    return step in checkpoint_steps(source)


def check_source(config: TrainConfig) -> tuple[TrainConfig, int]:
    """(the source run's config, its final checkpoint's step) for ``config.init_from``, or ConfigError (one line)
    where the folder holds no finished run or lacks a part asked for, or this run lacks one."""
    source = config.init_from
    parts = parse_parts(config.init_parts)
    try:
        with open(os.path.join(source, "config.json")) as f:
            src_config, _ = from_dict(json.load(f))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--init-from {source!r} is not a readable spgjax run folder ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else 'no config.json'})") from None
    final = src_config.steps
    if not os.path.exists(os.path.join(source, "summary.json")) or not (
            _from_checkpoint(source, final) or parts_step(source) == final):
        raise ConfigError(f"--init-from {source!r} has no finished run (no final checkpoint, or {PARTS_FILE}, at its "
                          f"{final} steps and summary.json); finish it first with --resume {source}")
    for part in parts:
        if not _has_part(src_config.algo, part):
            have = [p for p in PART_NAMES if _has_part(src_config.algo, p)]
            raise ConfigError(f"--init-parts {part}: the run in {source!r} ({src_config.algo}) has no {part}; "
                              f"valid: {', '.join(have) or 'none'}")
        if not _has_part(config.algo, part):
            raise ConfigError(f"--init-parts {part}: --algo {config.algo} has no {part} to start from it")
    return src_config, src_config.steps


# ops.saturated_fraction above which the source's actor is reported as saturated before it is transferred.
SATURATED_WARNING = 0.9


def saturation_warning(config: TrainConfig) -> str | None:
    """A one-line warning where ``config.init_from``'s actor, taken by this run, ended saturated: its last logged
    ``saturated`` (ops.saturated_fraction of mu(s) on the replayed batch, mean over seeds) is at least
    SATURATED_WARNING. Such an actor's tanh gradient is zero, so the new run's actor loss cannot move it. None
    where the actor is not taken or the source logged no such column (runs from before it existed)."""
    if "actor" not in parse_parts(config.init_parts):
        return None
    import csv

    by_step: dict[int, list[float]] = {}
    try:
        with open(os.path.join(config.init_from, "metrics.csv"), newline="") as f:
            for row in csv.DictReader(f):  # one row per evaluation and seed
                if row.get("saturated") not in (None, "", "nan"):
                    by_step.setdefault(int(row["step"]), []).append(float(row["saturated"]))
    except (OSError, ValueError, KeyError):
        return None
    if not by_step:
        return None
    step = max(by_step)
    fraction = float(np.mean(by_step[step]))
    if fraction < SATURATED_WARNING:
        return None
    return (f"--init-from {config.init_from!r}: its actor ended saturated ({fraction:.0%} of action elements beyond "
            f"|a| > 0.99 at step {step:,}, mean over seeds); tanh's gradient there is zero, so this run's actor "
            f"loss will barely move it (a smaller --actor-lr only delays this; train the source with "
            f"--actor-preactivation-penalty, e.g. 0.1)")


def _item(source: str, step: int) -> str:
    return os.path.abspath(os.path.join(source, "checkpoints", str(step), "default"))


def _nested(flat: dict[str, Any]) -> dict:
    tree: dict = {}
    for path, value in flat.items():
        tree = set_path(tree, path, value)
    return tree


def _saved_tree(source: str, step: int) -> dict:
    """The source checkpoint's tree of array metadata, as nested dicts keyed by field name (from its parts file,
    the arrays themselves, where the folder has no checkpoint of ``step``)."""
    if not _from_checkpoint(source, step):
        with np.load(os.path.join(source, PARTS_FILE)) as saved:
            return _nested({name: saved[name] for name in saved.files if name != "step"})
    from spgjax.checkpoint import saved_tree

    return saved_tree(os.path.join(source, "checkpoints"), step)


def _fields(tree, paths: tuple[str, ...], part: str, where: str) -> tuple[str, ...]:
    """``paths`` (a part's, as its algorithm declares them), each checked to be in ``tree`` (the new state, or the
    saved dicts)."""
    for path in paths:
        if not has_path(tree, path):
            raise ConfigError(f"--init-parts {part}: {where} has no field {path}")
    return paths


def _leaves(tree, prefix: str = "") -> dict[str, Any]:
    """Leaves of nested dicts (or flax FrozenDicts) by dotted path."""
    if hasattr(tree, "items") and not hasattr(tree, "shape"):
        out = {}
        for key, value in tree.items():
            out.update(_leaves(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    return {prefix: tree}


def load_parts(config: TrainConfig, state) -> dict[str, Any]:
    """The arrays of ``config.init_parts`` from ``config.init_from``'s final checkpoint, keyed by their dotted path
    in ``state`` (the new run's seed-vmapped TrainState, or its ``jax.eval_shape``). ConfigError (one line) where a
    shape differs, naming both, or the seed counts cannot be matched."""
    src_config, step = check_source(config)
    saved = _saved_tree(config.init_from, step)
    seeds = config.seeds
    wanted = {}
    paths_here = state_parts(config.algo, config.safety_layer)
    paths_there = state_parts(src_config.algo, src_config.safety_layer)
    for part in parse_parts(config.init_parts):
        for here, there in zip(_fields(state, paths_here[part], part, "this run's state"),
                               _fields(saved, paths_there[part], part, f"{config.init_from!r}")):
            mine, theirs = _leaves(get_path(state, here)), _leaves(get_path(saved, there))
            if set(mine) != set(theirs):
                raise ConfigError(f"--init-from {config.init_from!r}: {part} has other layers there "
                                  f"({', '.join(sorted(theirs))}) than here ({', '.join(sorted(mine))})")
            for leaf, meta in theirs.items():
                shape_there, shape_here = tuple(meta.shape), tuple(mine[leaf].shape)
                if shape_there[0] not in (1, seeds):
                    raise ConfigError(f"--init-from {config.init_from!r} has {shape_there[0]} seeds and this run "
                                      f"{seeds}; valid: the same number, or a one-seed source")
                if shape_there[1:] != shape_here[1:]:
                    raise ConfigError(f"--init-from {config.init_from!r}: {part} {there}.{leaf} has shape "
                                      f"{shape_there[1:]} there and {shape_here[1:]} here")
            wanted[there] = (here, _zeros_at(saved, there))
    restored = _restore(config.init_from, step, saved, {there: zeros for there, (_, zeros) in wanted.items()})
    return {here: get_path(restored, there) for there, (here, _) in wanted.items()}


def _zeros_at(saved: dict, there: str):
    """Zeros of the shapes and dtypes of the saved arrays at path ``there``: what a partial restore fills."""
    import jax

    return jax.tree.map(lambda m: np.zeros(m.shape, m.dtype), get_path(saved, there))


def _restore(source: str, step: int, saved: dict, wanted: dict[str, Any]) -> dict:
    """The arrays at ``wanted``'s paths (path -> a tree of zeros of their shapes) of the final checkpoint, as nested
    dicts: orbax's partial restore, or the parts file's arrays (``saved``, from ``_saved_tree``)."""
    if not _from_checkpoint(source, step):
        return saved
    import jax
    import orbax.checkpoint as ocp

    item = {}
    for there, zeros in wanted.items():
        item = set_path(item, there, zeros)
    restore_args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), item)
    return ocp.PyTreeCheckpointer().restore(_item(source, step), args=ocp.args.PyTreeRestore(
        item, restore_args=restore_args, partial_restore=True))


def save_parts(source: str, path: str) -> int:
    """Write to ``path`` (a ``PARTS_FILE``) every transfer part of ``source``'s final checkpoint (each path its
    algorithm declares, with all seeds) and the step, whole or not at all; returns the bytes written. A folder of
    the run's small files and this file is a source for ``--init-from`` like the run folder itself."""
    with open(os.path.join(source, "config.json")) as f:
        src_config, _ = from_dict(json.load(f))
    step = src_config.steps
    if not _from_checkpoint(source, step):
        raise ConfigError(f"{source!r} has no final checkpoint (step {step}) to take the parts of")
    saved = _saved_tree(source, step)
    declared = [there for part_paths in state_parts(src_config.algo, src_config.safety_layer).values()
                for there in part_paths]
    wanted = {there: _zeros_at(saved, there) for there in declared if has_path(saved, there)}
    restored = _restore(source, step, saved, wanted)
    arrays = {f"{there}.{leaf}" if leaf else there: np.asarray(value) for there in wanted
              for leaf, value in _leaves(get_path(restored, there)).items()}
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a name that lacks it
        np.savez(f, step=np.asarray(step), **arrays)
    os.replace(tmp, path)
    return os.path.getsize(path)


def apply_parts(state, parts: dict[str, Any], seeds: int):
    """``state`` with each loaded part put in place (a one-seed source broadcast over ``seeds``), as arrays of the
    dtypes the state holds."""
    import jax
    import jax.numpy as jnp

    for path, value in parts.items():
        current = get_path(state, path)
        state = set_path(state, path, jax.tree.map(
            lambda v, c: jnp.asarray(np.broadcast_to(v, (seeds,) + v.shape[1:]), c.dtype), value, current))
    return state
