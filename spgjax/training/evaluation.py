"""The evaluation both training loops share: a deterministic policy on vectorised test episodes, in jit.

``make_evaluate(env, episode_length, policy)`` returns ``evaluate(agent, key, episodes) -> EvalResult``, where
``policy(agent, obs [n, O]) -> action [n, A]`` is the agent's deterministic policy as the env receives it (the
off-policy family: ``act`` without a key, then the Safety Layer's ``correct`` where there is one; PPO: the clipped
mean). Every episode runs episode_length steps in one lax.scan; an episode's return and cost stop accumulating
at its end.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from spgjax.envs import VecEnv


class EvalResult(NamedTuple):
    returns: jax.Array  # [episodes]
    mean: jax.Array
    max: jax.Array
    std: jax.Array
    costs: jax.Array  # [episodes]: the cost indicator summed over each episode (zeros for envs without costs)
    cost_mean: jax.Array


def evaluation_rollout(env: VecEnv, policy: Callable[[Any, jax.Array], jax.Array], agent, key: jax.Array,
                       episodes: int, steps: int, record: Callable[[Any], Any] | None = None):
    """``policy`` on ``episodes`` vectorised episodes from ``env.reset(key, episodes)`` for ``steps`` steps:
    (returns [episodes], costs [episodes], the stacked ``record(core)`` of every step, or None without ``record``).
    An episode's return and cost stop accumulating at its end."""
    # Two scans: the episodes' steps, whose carry is the env state alone, then the sums over the steps' rewards,
    # costs and ends, in the same order and arithmetic as one scan carrying them. Carried beside the env state,
    # the sums start unbatched under a vmap over seeds and become batched after one step, so JAX batched the
    # whole step (the policy and the env's physics) twice to find out; here only the small second scan is.
    def body(env_state, _):
        action = policy(agent, env_state.core.obs)
        core = env.step_cores(env_state.core, action)
        step = (core.reward, env.step_cost(core), core.done)
        return env_state.replace(core=core), (step, None if record is None else record(core))

    _, ((rewards, costs, dones), trace) = jax.lax.scan(body, env.reset(key, episodes), None, length=steps)

    def accumulate(carry, step):
        alive, total, total_cost = carry
        reward, cost, done = step
        # where, not alive * reward: an env stepped past its end may give nan or inf, and 0 * nan is nan.
        total = total + jnp.where(alive > 0, reward, 0.0)
        total_cost = total_cost + jnp.where(alive > 0, cost, 0.0)
        return (alive * (1.0 - done), total, total_cost), None

    init = (jnp.ones(episodes), jnp.zeros(episodes), jnp.zeros(episodes))
    (_, returns, costs), _ = jax.lax.scan(accumulate, init, (rewards, costs, dones))
    return returns, costs, trace


def make_evaluate(env: VecEnv, episode_length: int, policy: Callable[[Any, jax.Array], jax.Array]):
    def evaluate(agent, key: jax.Array, episodes: int) -> EvalResult:
        """``policy`` on ``episodes`` vectorised test episodes of episode_length steps."""
        returns, costs, _ = evaluation_rollout(env, policy, agent, key, episodes, episode_length)
        return EvalResult(returns=returns, mean=jnp.mean(returns), max=jnp.max(returns), std=jnp.std(returns),
                          costs=costs, cost_mean=jnp.mean(costs))

    return evaluate
