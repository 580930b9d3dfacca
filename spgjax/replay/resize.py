"""A replay buffer's size: its bytes before it is allocated, and its capacity changed for a run extended to more
steps. The one place that knows every buffer's layout (the ring storage of ``base`` and the sum tree of
``prioritised``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from spgjax.replay.base import ReplayState
from spgjax.replay.prioritised import PrioritisedState, _tree_size, pad_tree


def replay_bytes(config, obs_size: int, action_size: int, num_constraints: int = 0) -> int:
    """The bytes of a run's replay buffers (``config``: a TrainConfig; all its seeds), before they are allocated."""
    per_transition = 4 * (2 * obs_size + action_size + 3 + num_constraints)  # reward, terminated, cost
    tree = 4 * 2 * _tree_size(config.replay_capacity) if config.per else 0  # float32 levels: about 2P
    return config.seeds * (config.replay_capacity * per_transition + tree)


def pad_capacity(state: ReplayState, capacity: int, shrink: bool = False) -> ReplayState:
    """``state`` with room for ``capacity`` transitions, for a run extended to more steps (its capacity is
    min(--buffer-size, --steps), so it grows with --steps). Arrays may carry leading (seed) axes; the
    capacity axis is the one right before each transition leaf's own shape, found from ``reward``.

    Exact: a buffer smaller than --buffer-size was sized to its run and never wrapped, so its slots [0, size)
    are the filled ones at the same places as in a run asked for the longer length from the start, the new
    slots are zeros, as that run's empty ones are, and the next write goes to slot ``size``. A prioritised buffer's sum tree grows by whole levels
    over zero leaves, which leaves every sum as it was (``prioritised.pad_tree``). ``shrink``: cut to ``capacity``
    instead (only to describe the saved shape of a checkpoint; the data is not used).
    """
    axis = state.data.reward.ndim - 1  # reward is [..., capacity]

    def resize(x):
        if shrink:
            return jax.lax.slice_in_dim(x, 0, capacity, axis=axis)
        pad = [(0, 0)] * x.ndim
        pad[axis] = (0, capacity - x.shape[axis])
        return jnp.pad(x, pad)

    state = state.replace(data=jax.tree.map(resize, state.data))
    if not shrink:
        # A buffer filled to exactly its capacity has wrapped its write position to 0; in the larger buffer the
        # next write goes after the filled slots, as it does in the run asked for the longer length.
        state = state.replace(insert_pos=jnp.copy(state.size))  # a buffer of its own: the state is donated
    if isinstance(state, PrioritisedState):
        state = state.replace(tree=pad_tree(state.tree, capacity, shrink))
    return state
