"""Orbax checkpoints of the whole training state (agent, optimiser states, replay, envs, keys, counters)."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from spgjax.trees import get_path, has_path, replace, set_path


def _orbax():
    # orbax logs every save through absl at INFO level; keep the user's terminal for the progress line.
    logging.getLogger("absl").setLevel(logging.WARNING)
    _drop_closed_loop_callbacks()
    _drop_disk_full_thread_logs()
    import orbax.checkpoint as ocp

    return ocp


def _drop_closed_loop_callbacks() -> None:
    """Keep out of the user's terminal the "Event loop is closed" RuntimeErrors that orbax's reads and writes leave.

    orbax runs each save and restore on an event loop of its own and closes it when the call returns or fails.
    Where a read or write failed (a damaged checkpoint, a full disk), tensorstore's futures still outstanding
    finish later and their callbacks, scheduling onto the closed loop, raise RuntimeError("Event loop is closed"):
    Python reports each through sys.unraisablehook, hundreds of tracebacks, some after the call returned. The
    failure itself is raised by the call. Only that one error is dropped; every other goes to the hook there was.
    """
    previous = sys.unraisablehook
    if getattr(previous, "_spgjax_drops_closed_loops", False):
        return

    def hook(unraisable):
        if isinstance(unraisable.exc_value, RuntimeError) and str(unraisable.exc_value) == "Event loop is closed":
            return
        previous(unraisable)

    hook._spgjax_drops_closed_loops = True
    sys.unraisablehook = hook


class _DiskFullThreadLog(logging.Filter):
    """Drops the records of orbax's writer threads that report a full disk (a traceback each, hundreds of lines)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.levelno >= logging.ERROR and "No space left on device" in record.getMessage())


def _drop_disk_full_thread_logs() -> None:
    """Keep orbax's writer threads' full-disk tracebacks out of the user's terminal, whenever they come.

    A save that meets a full disk raises the failure in the caller, which reports it in one line. The save's
    writer threads each log it too, and one may do so after the save has raised and absl's level has been put
    back (the threads finish on their own), so quieting absl around the save alone is a race; this filter is not.
    """
    absl = logging.getLogger("absl")
    if not any(isinstance(f, _DiskFullThreadLog) for f in absl.filters):
        absl.addFilter(_DiskFullThreadLog())


@contextlib.contextmanager
def _absl_quieted(level: int):
    """absl's logger (orbax logs through it) at ``level`` for the block, then as it was."""
    absl = logging.getLogger("absl")
    previous = absl.level
    absl.setLevel(level)
    try:
        yield
    finally:
        absl.setLevel(previous)


def saved_tree(directory: str, step: int) -> dict:
    """The array metadata of checkpoint ``step`` under ``directory`` (a Checkpointer's), as nested dicts keyed by
    field name, each leaf with its shape and dtype; no array is read."""
    ocp = _orbax()
    # A manager knows an item's metadata only after it saved or restored one; the item's own folder ("default",
    # the manager's single item) always has it. That folder has no _CHECKPOINT_METADATA of its own (the step
    # folder has it), which orbax logs as a warning on every call although the tree's metadata is there.
    item = os.path.join(os.path.abspath(directory), str(int(step)), "default")
    with _absl_quieted(logging.ERROR):
        node = ocp.StandardCheckpointer().metadata(item)
    node = getattr(node, "item_metadata", node)
    return getattr(node, "tree", node)


def _is_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _keys_to_data(tree: Any) -> Any:
    # Orbax stores plain arrays; typed PRNG keys are saved as their uint32 key data.
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, tree)


def _data_to_keys(data: Any, like: Any) -> Any:
    return jax.tree.map(lambda d, x: jax.random.wrap_key_data(d, impl=jax.random.key_impl(x)) if _is_key(x) else d,
                        data, like)


def _is_empty(x: Any) -> bool:
    return hasattr(x, "size") and x.size == 0


def _fill_empty(tree: Any) -> Any:
    # Orbax refuses zero-size arrays (an MJX Data has several, e.g. `act` of a model without activations;
    # pointgoal0 has no hazards; the constraint signals of an env without any). They hold nothing, so a scalar
    # stands in for each on disk and the template's own empty array is put back on restore. The scalar is a
    # numpy one: orbax writes those from the first process, where a jax.Array on one device would be a
    # host-local array, which it refuses under jax.distributed.
    return jax.tree.map(lambda x: np.zeros((), x.dtype) if _is_empty(x) else x, tree)


def state_bytes(state: Any) -> int:
    """The bytes of ``state``'s arrays (keys as their data): about what a checkpoint of it takes on disk."""
    return int(sum(np.prod(x.shape, dtype=np.int64) * np.dtype(x.dtype).itemsize
                   for x in jax.tree.leaves(_keys_to_data(state))))


class Checkpointer:
    """Saves and restores a state pytree under ``directory`` by step; keeps the newest ``max_to_keep``."""

    def __init__(self, directory: str, max_to_keep: int = 2):
        ocp = _orbax()
        self._ocp = ocp
        self._directory = os.path.abspath(directory)
        self.directory = directory
        self._manager = ocp.CheckpointManager(
            os.path.abspath(directory), options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True))

    def save(self, step: int, state: Any) -> None:
        # Synchronous: a checkpoint on disk is complete before training goes on (orbax writes to a temporary
        # folder and renames it, so a kill mid-save leaves the previous checkpoint as the latest).
        try:
            # orbax's writer threads each log a failed save (a full disk) with a traceback, hundreds of lines; the
            # failure itself is raised here and reported by the caller.
            with _absl_quieted(logging.CRITICAL):
                self._manager.save(int(step), args=self._ocp.args.StandardSave(_fill_empty(_keys_to_data(state))))
                self._manager.wait_until_finished()
        except BaseException:
            self.discard_partial()  # a save that failed (a full disk) leaves only the complete checkpoints
            raise

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def discard_partial(self) -> None:
        """Remove what a save that failed left (orbax's temporary folders): only complete checkpoints remain."""
        import shutil

        for name in os.listdir(self._directory):
            if not name.isdigit() and "tmp" in name:
                shutil.rmtree(os.path.join(self._directory, name), ignore_errors=True)
        self._manager.reload()

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def set_aside(self, step: int) -> str:
        """Checkpoint ``step``'s folder renamed out of the manager's sight (``N.unreadable``; kept, not deleted), as
        for one that cannot be restored. Returns its new path."""
        folder = os.path.join(self._directory, str(int(step)))
        target, n = folder + ".unreadable", 1
        while os.path.exists(target):
            n += 1
            target = f"{folder}.unreadable-{n}"
        os.replace(folder, target)
        self._manager.reload()
        return target

    def restore(self, like: Any, step: int | None = None, optional: Sequence[str] = ()) -> Any:
        """Restore into the structure, shapes and dtypes of ``like`` (a state or its ``jax.eval_shape``).

        ``optional``: dotted paths of dataclass fields ("replay.data.cost") that a checkpoint of an older spgjax may
        lack; where one is absent on disk, ``like``'s own value is kept (the replay's cost fields, which are
        zeros in a fresh state).
        """
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError("no checkpoint found")
        # Paths that ``like`` lacks too (a field of another algorithm's state) are not this restore's concern.
        absent = [path for path in optional
                  if has_path(like, path) and self.saved_shape(step, tuple(path.split("."))) is None]
        if absent:
            parents = {path.rpartition(".")[0] for path in absent}
            trimmed = like
            for parent in parents:
                node = get_path(like, parent)
                names = {path.rpartition(".")[2] for path in absent if path.rpartition(".")[0] == parent}
                trimmed = set_path(trimmed, parent, {f.name: getattr(node, f.name) for f in dataclasses.fields(node)
                                                 if f.name not in names})
            restored = self.restore(trimmed, step)
            for parent in parents:  # the saved fields, and like's own for the absent ones
                trimmed_node = get_path(restored, parent)
                restored = set_path(restored, parent, replace(get_path(like, parent), **trimmed_node))
            return restored
        like_data = _keys_to_data(like)
        # Each array is restored onto the sharding of ``like``'s (a sharded sweep's seeds stay split).
        abstract = jax.tree.map(lambda x: x if isinstance(x, np.ndarray) else
                                jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)),
                                _fill_empty(like_data))
        data = self._manager.restore(step, args=self._ocp.args.StandardRestore(abstract))
        # An empty leaf of ``like`` is put back as it is (keeping its sharding), or made where ``like`` is abstract.
        data = jax.tree.map(lambda d, x: (x if isinstance(x, jax.Array) else jnp.zeros(x.shape, x.dtype))
                            if _is_empty(x) else d, data, like_data)
        return _data_to_keys(data, like)

    def saved_shape(self, step: int, path: tuple[str, ...]) -> tuple[int, ...] | None:
        """The shape an array was saved with, found by its path of field names in the saved tree (None if the
        metadata does not say)."""
        try:
            node = saved_tree(self._directory, step)
            for name in path:
                node = node[name]
            return tuple(node.shape)
        except (KeyError, AttributeError, TypeError, ValueError, FileNotFoundError):
            return None

    def close(self) -> None:
        self._manager.close()
