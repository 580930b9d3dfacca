"""Running observation statistics for normalising inputs (PPO's observation normaliser, issue 20).

The statistics are data (a ``flax.struct`` dataclass), kept in the agent's state and its checkpoints, updated by
pure functions: ``update`` folds in a batch, ``merge`` joins two sets of statistics (Chan, Golub and LeVeque's
pairwise formula), so statistics gathered apart, in chunks or on several devices, combine exactly as if the
observations had been seen together.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunningStats:
    """count N, mean and M2 = sum (x - mean)^2 of the observations seen, per feature."""

    count: jax.Array  # float32 scalar; exact up to 2^24 observations, a relative error below 1e-7 past that
    mean: jax.Array  # [O]
    m2: jax.Array  # [O]

    @property
    def variance(self) -> jax.Array:
        """The population variance M2 / N; 1 before any observation, so that normalising then is the identity
        (as Brax's running statistics start with std 1)."""
        return jnp.where(self.count > 0, self.m2 / jnp.maximum(self.count, 1.0), 1.0)


def init_stats(size: int) -> RunningStats:
    """Statistics of no observations: N = 0, mean 0, M2 0 (variance 1: normalise is then the identity)."""
    return RunningStats(count=jnp.float32(0.0), mean=jnp.zeros(size, jnp.float32), m2=jnp.zeros(size, jnp.float32))


def merge(a: RunningStats, b: RunningStats) -> RunningStats:
    """The statistics of a's and b's observations together (Chan et al. 1979):

        N = N_a + N_b,   delta = mean_b - mean_a
        mean = mean_a + delta N_b / N
        M2 = M2_a + M2_b + delta^2 N_a N_b / N

    Either side may be empty (N = 0)."""
    chex.assert_equal_shape([a.mean, b.mean, a.m2, b.m2])
    count = a.count + b.count
    safe = jnp.maximum(count, 1.0)
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.count / safe)
    m2 = a.m2 + b.m2 + jnp.square(delta) * (a.count * b.count / safe)
    return RunningStats(count=count, mean=mean, m2=m2)


def update(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """``stats`` with a batch [N, O] of observations folded in."""
    chex.assert_rank(batch, 2)
    batch_mean = jnp.mean(batch, axis=0)
    batch_stats = RunningStats(count=jnp.float32(batch.shape[0]), mean=batch_mean,
                               m2=jnp.sum(jnp.square(batch - batch_mean), axis=0))
    return merge(stats, batch_stats)


def normalize(stats: RunningStats, obs: jax.Array, clip: float = 10.0, epsilon: float = 1e-8) -> jax.Array:
    """(obs - mean) / sqrt(variance + epsilon), clipped to [-clip, clip] (Brax's and OmniSafe's PPO: 10); the
    statistics carry no gradient. ``obs`` [..., O]."""
    chex.assert_axis_dimension(obs, -1, stats.mean.shape[0])
    mean, variance = jax.lax.stop_gradient(stats.mean), jax.lax.stop_gradient(stats.variance)
    return jnp.clip((obs - mean) / jnp.sqrt(variance + epsilon), -clip, clip)
