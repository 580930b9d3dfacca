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
    def body(carry, _):
        env_state, alive, total, total_cost = carry
        action = policy(agent, env_state.core.obs)
        core = jax.vmap(env.env.step)(env_state.core, action)
        # where, not alive * reward: an env stepped past its end may give nan or inf, and 0 * nan is nan.
        total = total + jnp.where(alive > 0, core.reward, 0.0)
        total_cost = total_cost + jnp.where(alive > 0, env.step_cost(core), 0.0)
        alive = alive * (1.0 - core.done)
        return (env_state.replace(core=core), alive, total, total_cost), None if record is None else record(core)

    init = (env.reset(key, episodes), jnp.ones(episodes), jnp.zeros(episodes), jnp.zeros(episodes))
    (_, _, returns, costs), trace = jax.lax.scan(body, init, None, length=steps)
    return returns, costs, trace


def make_evaluate(env: VecEnv, episode_length: int, policy: Callable[[Any, jax.Array], jax.Array]):
    def evaluate(agent, key: jax.Array, episodes: int) -> EvalResult:
        """``policy`` on ``episodes`` vectorised test episodes of episode_length steps."""
        returns, costs, _ = evaluation_rollout(env, policy, agent, key, episodes, episode_length)
        return EvalResult(returns=returns, mean=jnp.mean(returns), max=jnp.max(returns), std=jnp.std(returns),
                          costs=costs, cost_mean=jnp.mean(costs))

    return evaluate
