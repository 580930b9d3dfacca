"""What a chunk of training logs, shared by both training loops: ``ChunkMetrics`` and ``chunk_metrics``, which
reduces a chunk's per-iteration outputs to it (the agent's named ``Metric``s by weight, the training episodes
that ended, the NaN guard), and ``divergence`` and ``saturation``, which read a chunk's figures on the host."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from flax import struct

from spgjax.agents.base import all_finite
from spgjax.training.evaluation import EvalResult


@struct.dataclass
class ChunkMetrics:
    """What one chunk logs: the loop's own figures, and the agent's named metrics (metrics.csv's columns)."""

    env_steps: jax.Array
    test_return: jax.Array  # mean over config.eval_episodes test episodes
    test_cost: jax.Array  # mean over the test episodes of the summed cost indicator (0 for envs without costs)
    train_return: jax.Array  # mean return of the training episodes that ended in this chunk (nan if none)
    train_cost: jax.Array  # mean cost of the training episodes that ended in this chunk (nan if none)
    episodes: jax.Array  # training episodes ended in this chunk
    agent: dict  # name -> the weighted mean over the chunk of the agent's Metric (nan where never computed)
    nonfinite: dict  # name -> 1.0 where that metric was computed in this chunk and its mean is not finite
    finite: jax.Array  # 1.0 if every float of the agent state is finite at the chunk's end (the NaN guard)


def ended_episodes(ended: jax.Array, episode_return: jax.Array, episode_cost: jax.Array) -> dict:
    """One vectorised step's (or unroll's) ended training episodes, summed: what ``chunk_metrics`` reads."""
    return dict(ended=jnp.sum(ended), ended_return=jnp.sum(ended * episode_return),
                ended_cost=jnp.sum(ended * episode_cost))


def chunk_metrics(env_steps: jax.Array, test: EvalResult, out: dict, agent_state) -> ChunkMetrics:
    """``out``: the chunk's scan outputs, "metrics" (name -> Metric of value x weight and weight, per iteration)
    and ``ended_episodes``' sums per iteration; ``agent_state`` the state at the chunk's end."""
    sums = jax.tree.map(jnp.sum, out["metrics"])  # over the chunk's iterations
    means = {name: jnp.where(m.weight > 0, m.value / jnp.where(m.weight > 0, m.weight, 1.0), jnp.nan)
             for name, m in sums.items()}
    episodes = jnp.sum(out["ended"])

    def per_episode(total):
        return jnp.where(episodes > 0, total / jnp.maximum(episodes, 1), jnp.nan)

    return ChunkMetrics(
        env_steps=env_steps, test_return=test.mean, test_cost=test.cost_mean,
        train_return=per_episode(jnp.sum(out["ended_return"])), train_cost=per_episode(jnp.sum(out["ended_cost"])),
        episodes=episodes, agent=means,
        nonfinite={name: ((sums[name].weight > 0) & ~jnp.isfinite(v)).astype(jnp.float32) for name, v in means.items()},
        # One reduction over the agent state per chunk: the host checks it between chunks, so divergence is
        # caught without a sync inside the chunk.
        finite=all_finite(agent_state))


def traced_metric_names(names, seed_axis: str | None) -> tuple[str, ...]:
    """The sorted keys of ``names(key)`` (a dict of metrics), found by tracing alone. Under a named seed axis the
    loop's branches (the env's resets, the update's) reduce over that axis, so it is traced under a vmap of one
    seed."""
    if seed_axis is None:
        return tuple(sorted(jax.eval_shape(names, jax.random.key(0))))
    keys = jax.random.split(jax.random.key(0), 1)
    return tuple(sorted(jax.eval_shape(jax.vmap(names, axis_name=seed_axis), keys)))


def divergence(metrics: ChunkMetrics, members: Sequence[str]) -> str | None:
    """The first non-finite quantity of a chunk (host arrays, member axis first), as "MEMBER: NAME is VALUE"
    (``members``: how each is named), or None. A metric counts only where the chunk computed it (actor_loss is nan
    by design in a chunk without actor updates, every update metric in a chunk of warm-up)."""
    for i, member in enumerate(members):
        if not metrics.finite[i]:
            return f"{member}: the agent's parameters or optimiser state are not finite"
        for name in sorted(metrics.nonfinite):
            if metrics.nonfinite[name][i]:
                return f"{member}: {name} is {float(metrics.agent[name][i])}"
    return None


# The chunk-mean ``saturated`` (ops.saturated_fraction: the fraction of mu(s)'s elements beyond |a| = 0.99 on the
# replayed batches) at or above which the host loop warns that an actor sits at the bounds of the action box.
SATURATED_AT = 0.99


def saturation(metrics: ChunkMetrics, members: Sequence[str]) -> str | None:
    """The members whose actor was saturated over this chunk (``saturated`` at least SATURATED_AT), as "MEMBER
    (FRACTION), ..." with the fraction, or None (also where the agent logs no ``saturated``, or the chunk ran no
    actor update). At the bounds tanh's gradient vanishes, so neither critic can move such an actor: DDPG-style
    actors on PointGoal stayed there for hundreds of thousands of steps."""
    fractions = metrics.agent.get("saturated")
    if fractions is None:
        return None
    found = [f"{member} ({float(fractions[i]):.1%})" for i, member in enumerate(members)
             if fractions[i] >= SATURATED_AT]  # nan (no actor update in the chunk) compares False
    return ", ".join(found) or None
