"""Uniform replay: a ring buffer sampled uniformly over its filled slots (the ``ReplayBuffer`` interface of
``spgjax.replay.base``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from spgjax.replay.base import ReplayBuffer, ReplayState, SampleInfo, Transition, empty_storage, ring_add


def uniform_replay(capacity: int, batch_size: int) -> ReplayBuffer:
    """A ring buffer with uniform sampling over the filled slots, O(batch) per sample."""

    def init(example: Transition) -> ReplayState:
        return ReplayState(data=empty_storage(example, capacity), insert_pos=jnp.int32(0), size=jnp.int32(0))

    def add(state: ReplayState, batch: Transition) -> ReplayState:
        return ring_add(state, batch, capacity)

    def sample(state: ReplayState, key: jax.Array) -> tuple[Transition, SampleInfo]:
        # Slots [0, size) are exactly the filled ones: writes start at slot 0 and go in order.
        indices = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1), dtype=jnp.int32)
        batch = jax.tree.map(lambda store: store[indices], state.data)
        return batch, SampleInfo(indices=indices, weights=jnp.ones((batch_size,), jnp.float32))

    def update(state: ReplayState, indices: jax.Array, td_errors: jax.Array) -> ReplayState:
        del indices, td_errors  # uniform replay keeps no priorities
        return state

    return ReplayBuffer(init=init, add=add, sample=sample, update=update, capacity=capacity,
                        batch_size=batch_size)
