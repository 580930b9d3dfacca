"""Prioritised replay (Schaul et al. 2015; thesis chapter 4, eq. 4.4 and 4.5) behind the ReplayBuffer interface.

A flat sum tree of p_i^alpha lives in the buffer state: leaves at [P, 2P) for P = the next power of two
above the capacity, node k holds the sum of nodes 2k and 2k + 1, the root is node 1. Everything is a pure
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

from spgjax.replay import ReplayBuffer, ReplayState, SampleInfo, Transition, ring_add
from spgjax.search import linear_schedule


@struct.dataclass
class PrioritisedState(ReplayState):
    tree: jax.Array  # float32 [2P]: sums of p^alpha; leaves at [P, P + capacity)
    max_priority: jax.Array  # float32: the largest p seen (new items get it)
    num_updates: jax.Array  # int32: priority updates so far (drives the beta schedule)


def _tree_size(capacity: int) -> int:
    return 1 << max(1, (capacity - 1).bit_length())


def _set_leaves(tree: jax.Array, slots: jax.Array, values: jax.Array, leaf_base: int) -> jax.Array:
    nodes = slots + leaf_base
    # Duplicates: reset, then keep the largest value written to each slot (deterministic).
    tree = tree.at[nodes].set(0.0).at[nodes].max(values)
    depth = leaf_base.bit_length() - 1
    for _ in range(depth):  # static: log2(P) levels
        nodes = nodes // 2
        tree = tree.at[nodes].set(tree[2 * nodes] + tree[2 * nodes + 1])
    return tree


def prioritised_replay(capacity: int, batch_size: int, alpha: float = 0.6, beta_start: float = 0.4,
                       beta_steps: float = 2_000_000, eps: float = 1e-6) -> ReplayBuffer:
    """A prioritised ring buffer: same four functions as ``uniform_replay``, with priorities."""
    leaf_base = _tree_size(capacity)
    depth = leaf_base.bit_length() - 1

    def init(example: Transition) -> PrioritisedState:
        data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
        return PrioritisedState(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0),
                                tree=jnp.zeros((2 * leaf_base,), jnp.float32), max_priority=jnp.float32(1.0),
                                num_updates=jnp.int32(0))

    def add(state: PrioritisedState, batch: Transition) -> PrioritisedState:
        n = jax.tree.leaves(batch)[0].shape[0]
        slots = (state.insert_pos + jnp.arange(n, dtype=jnp.int32)) % capacity
        state = ring_add(state, batch, capacity)
        values = jnp.full((n,), state.max_priority ** alpha, jnp.float32)
        return state.replace(tree=_set_leaves(state.tree, slots, values, leaf_base))

    def sample(state: PrioritisedState, key: jax.Array) -> tuple[Transition, SampleInfo]:
        total = state.tree[1]
        points = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) * (total / batch_size)

        def descend(_, carry):
            node, u = carry
            left, right = state.tree[2 * node], state.tree[2 * node + 1]
            go_left = (left > 0) & ((u < left) | (right <= 0))
            return jnp.where(go_left, 2 * node, 2 * node + 1), jnp.where(go_left, u, u - left)

        nodes, _ = jax.lax.fori_loop(0, depth, descend, (jnp.ones((batch_size,), jnp.int32), points))
        indices = (nodes - leaf_base).astype(jnp.int32)
        probs = state.tree[nodes] / jnp.maximum(total, 1e-30)
        beta = linear_schedule(jnp.float32(beta_start), jnp.float32(1.0), jnp.float32(beta_steps),
                               state.num_updates.astype(jnp.float32))
        weights = (state.size.astype(jnp.float32) * jnp.maximum(probs, 1e-30)) ** (-beta)
        weights = weights / jnp.max(weights)
        batch = jax.tree.map(lambda store: store[indices], state.data)
        return batch, SampleInfo(indices=indices, weights=weights)

    def update(state: PrioritisedState, indices: jax.Array, td_errors: jax.Array) -> PrioritisedState:
        priorities = jnp.abs(td_errors).astype(jnp.float32) + eps  # p_i = |delta_i| + eps
        tree = _set_leaves(state.tree, indices, priorities ** alpha, leaf_base)
        return state.replace(tree=tree, max_priority=jnp.maximum(state.max_priority, jnp.max(priorities)),
                             num_updates=state.num_updates + 1)

    return ReplayBuffer(init=init, add=add, sample=sample, update=update, capacity=capacity, batch_size=batch_size)
