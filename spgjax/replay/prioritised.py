"""Prioritised replay (Schaul et al. 2015; thesis chapter 4, eq. 4.4 and 4.5) behind the ReplayBuffer interface.

A sum tree of p_i^alpha lives in the buffer state, one array per level: level 0 is the root, level d the
P leaves (P = the next power of two at or above the capacity), and node j of level l holds the sum of nodes
2j and 2j + 1 of level l + 1. (One array per level rather than one flat array: each update then writes a
level while reading only the level below, which XLA can do in place; writing and reading one flat array made
it copy the whole tree at every level: 5.6 ms against 1.9 ms per sample + update at 100k slots, measured
on the 2-core CPU.) Everything is a pure
function of arrays, so it runs under jit and under vmap over seeds like the uniform buffer.

* Sampling is stratified and O(batch log N): the total mass is cut into ``batch`` equal segments and one
  point drawn in each; each point descends from the root. A descent never enters a subtree of zero mass, so
  slots of zero priority (unfilled ones included) are never drawn, even where float rounding would put the
  point past the last positive leaf.
* Updates write the leaves and recompute each ancestor as the sum of its two children, level by level
  (O(batch log N)). Parents are recomputed rather than incremented, so the tree never drifts, and duplicate
  indices in one update are harmless: a duplicated slot takes the largest of its new priorities.
* P(i) = p_i^alpha / sum_k p_k^alpha; w_i = (N P(i))^-beta, divided by the largest weight in the batch
  (the batch rather than the whole buffer: no min-tree is needed, and the weights stay in (0, 1]).
* beta rises linearly from ``beta_start`` to 1 over ``beta_steps`` priority updates (one per gradient
  update); new transitions get the largest priority seen so far.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from spgjax.replay.base import ReplayBuffer, ReplayState, SampleInfo, Transition, empty_storage, ring_add
from spgjax.ops import linear_schedule


@struct.dataclass
class PrioritisedState(ReplayState):
    tree: tuple  # float32 arrays of sizes 1, 2, 4, ..., P: sums of p^alpha; leaves in tree[-1][:capacity]
    max_priority: jax.Array  # float32: the largest p seen (new items get it)
    num_updates: jax.Array  # int32: priority updates so far (drives the beta schedule)


def _tree_size(capacity: int) -> int:
    return 1 << max(1, (capacity - 1).bit_length())


def _set_leaves(tree: tuple, slots: jax.Array, values: jax.Array) -> tuple:
    """Write leaf values at ``slots`` and recompute their ancestors from their children, level by level."""
    levels = list(tree)
    # Duplicates: reset, then keep the largest value written to each slot (deterministic).
    levels[-1] = levels[-1].at[slots].set(0.0).at[slots].max(values)
    nodes = slots
    for level in range(len(levels) - 2, -1, -1):  # static: log2(P) levels
        nodes = nodes // 2
        below = levels[level + 1]
        levels[level] = levels[level].at[nodes].set(below[2 * nodes] + below[2 * nodes + 1])
    return tuple(levels)


def pad_tree(tree: tuple, capacity: int, shrink: bool = False) -> tuple:
    """The sum tree of a buffer grown to ``capacity`` (``replay.pad_capacity``): each old level padded with zero
    nodes, under new top levels whose first node is the old root (plus zeros, so every sum is unchanged).
    Levels may carry leading (seed) axes. ``shrink``: the tree of the smaller capacity, zeros (a shape only)."""
    depth = _tree_size(capacity).bit_length() - 1
    lead = tree[0].shape[:-1]
    if shrink:
        return tuple(jnp.zeros(lead + (1 << level,), jnp.float32) for level in range(depth + 1))
    extra = depth - (len(tree) - 1)
    top = tuple(jnp.zeros(lead + (1 << level,), jnp.float32).at[..., 0].set(tree[0][..., 0])
                for level in range(extra))
    grown = tuple(jnp.pad(level, [(0, 0)] * len(lead) + [(0, (1 << (extra + i)) - level.shape[-1])])
                  for i, level in enumerate(tree))
    return top + grown


def prioritised_replay(capacity: int, batch_size: int, alpha: float = 0.6, beta_start: float = 0.4,
                       beta_steps: float = 2_000_000, eps: float = 1e-6) -> ReplayBuffer:
    """A prioritised ring buffer: same four functions as ``uniform_replay``, with priorities."""
    leaves = _tree_size(capacity)
    depth = leaves.bit_length() - 1

    def init(example: Transition) -> PrioritisedState:
        return PrioritisedState(data=empty_storage(example, capacity), insert_pos=jnp.int32(0), size=jnp.int32(0),
                                tree=tuple(jnp.zeros((1 << level,), jnp.float32) for level in range(depth + 1)),
                                max_priority=jnp.float32(1.0),
                                num_updates=jnp.int32(0))

    def add(state: PrioritisedState, batch: Transition) -> PrioritisedState:
        n = jax.tree.leaves(batch)[0].shape[0]
        slots = (state.insert_pos + jnp.arange(n, dtype=jnp.int32)) % capacity
        state = ring_add(state, batch, capacity)
        values = jnp.full((n,), state.max_priority ** alpha, jnp.float32)
        return state.replace(tree=_set_leaves(state.tree, slots, values))

    def sample(state: PrioritisedState, key: jax.Array) -> tuple[Transition, SampleInfo]:
        total = state.tree[0][0]
        u = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) * (total / batch_size)
        nodes = jnp.zeros((batch_size,), jnp.int32)
        for level in range(1, depth + 1):  # static: log2(P) levels
            left, right = state.tree[level][2 * nodes], state.tree[level][2 * nodes + 1]
            go_left = (left > 0) & ((u < left) | (right <= 0))
            u = jnp.where(go_left, u, u - left)
            nodes = jnp.where(go_left, 2 * nodes, 2 * nodes + 1)
        indices = nodes
        probs = state.tree[-1][indices] / jnp.maximum(total, 1e-30)
        beta = linear_schedule(jnp.float32(beta_start), jnp.float32(1.0), jnp.float32(beta_steps),
                               state.num_updates.astype(jnp.float32))
        weights = (state.size.astype(jnp.float32) * jnp.maximum(probs, 1e-30)) ** (-beta)
        weights = weights / jnp.max(weights)
        batch = jax.tree.map(lambda store: store[indices], state.data)
        return batch, SampleInfo(indices=indices, weights=weights)

    def update(state: PrioritisedState, indices: jax.Array, td_errors: jax.Array) -> PrioritisedState:
        priorities = jnp.abs(td_errors).astype(jnp.float32) + eps  # p_i = |delta_i| + eps
        tree = _set_leaves(state.tree, indices, priorities ** alpha)
        return state.replace(tree=tree, max_priority=jnp.maximum(state.max_priority, jnp.max(priorities)),
                             num_updates=state.num_updates + 1)

    return ReplayBuffer(init=init, add=add, sample=sample, update=update, capacity=capacity, batch_size=batch_size)
