"""The Safety Layer (Dalal et al. 2018; thesis 5.4.1) over any agent with a deterministic actor.

``with_safety_layer(agent, config, env)`` returns the same algorithm with a filter on its actions
(``Agent.correct``): for each of the env's safety signals c_i(s) <= 0 (``VecEnv.safety_signals``, functions of
the observation), a network g(s; w_i) models the one-step change c_i(s') - c_i(s) ~ g(s; w_i)^T a (eq. 5.3),
and every executed action a is replaced by clip(a - lambda_i* g_i*, -1, 1) (``ops.safety_projection``, eq.
5.5-5.6).

- The fit: before training, ``config.safety_pretrain_steps`` env steps of uniform random actions (on
  ``safety_pretrain_envs`` envs at once, not counted in the run's steps), then ``safety_fit_updates`` Adam steps
  of the mean squared error over batches of them. g is then frozen, as in the paper. It all runs inside
  ``init``, so a vmap over seeds fits one layer per seed and a checkpoint holds the fitted layer.
- What is corrected: the action about to be executed, in collection (the policy's noisy action, and the
  warm-up's uniform ones) and in evaluation (mu(s)). The paper's formula is written for mu(s); correcting the
  explored action is what keeps exploration itself safe, which is the layer's purpose (thesis 7.4.1: it
  "prevents the agent to run into dangerous states during exploration"). The stored transition holds the
  corrected action, the one the env received.
- Metrics (metrics.csv): ``safety_intervention``, the fraction of executed actions the layer moved;
  ``safety_correction``, the mean |a_safe - a| over all executed actions; ``safety_fit_r2``, the fraction of the
  variance of c_i(s') - c_i(s) on the pre-training data that the fitted model explains (the thesis found its g
  "almost constant"; this says how much of the signal the linear model holds).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Agent, ReadsThrough, gradient_step, init_optimizer, metric
from spgjax.config import TrainConfig
from spgjax.networks import SensitivityNetworks, make_sensitivity_networks

FIT_LOSS_WINDOW = 100  # the fit quality (fit_r2) uses the mean loss of its last this many updates


@struct.dataclass
class SafetyLayerState(ReadsThrough):
    agent: Any  # the wrapped algorithm's own state, updated by it as without the layer
    sensitivity_params: Any  # g(s; w_i) of every constraint, leading axis S; frozen after the fit
    fit_r2: jax.Array  # float32: 1 - the fit's final mean squared error / the variance of its targets


class PretrainingData(struct.PyTreeNode):
    obs: jax.Array  # [N, O]
    action: jax.Array  # [N, A]
    signal_change: jax.Array  # [N, S]: c_i(s') - c_i(s)


def collect_pretraining(env, key: jax.Array, config: TrainConfig) -> PretrainingData:
    """``config.safety_pretrain_steps`` (rounded up to whole vector steps) transitions of uniform random actions
    on ``config.safety_pretrain_envs`` envs, with the change of each safety signal. c_i(s') is read from the
    true next observation (``StepResult.next_obs``), not the reset one where an episode ended.

    The env steps name no seed axis: ``init``, which runs this, is vmapped over seeds without one (the runner's
    and most callers' ``jax.vmap(trainer.init)``), so under such a vmap the reset branch becomes a select."""
    n = config.safety_pretrain_envs
    iterations = -(-config.safety_pretrain_steps // n)
    reset_key, run_key = jax.random.split(key)

    def signals(obs):
        return env.safety_signals(obs, config.safety_margin, config.safety_lookahead)

    def step(env_state, step_key):
        action_key, env_key = jax.random.split(step_key)
        obs = env_state.core.obs
        action = jax.random.uniform(action_key, (n, env.action_size), minval=-1.0, maxval=1.0)
        env_state, result = env.step(env_state, action, env_key)
        return env_state, PretrainingData(obs=obs, action=action,
                                          signal_change=signals(result.next_obs) - signals(obs))

    _, data = jax.lax.scan(step, env.reset(reset_key, n), jax.random.split(run_key, iterations))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)


def fit_sensitivities(networks: SensitivityNetworks, key: jax.Array, data: PretrainingData,
                      config: TrainConfig) -> tuple[Any, jax.Array]:
    """Fit every g(s; w_i) by Adam on 1/(B S) sum_{b, i} (g_i(s_b)^T a_b - (c_i(s'_b) - c_i(s_b)))^2, batches of
    ``config.safety_batch_size`` drawn uniformly. Returns (params, 1 - the mean loss of the last FIT_LOSS_WINDOW
    updates / the variance of the targets, or 0 where they do not vary)."""
    init_key, batches_key = jax.random.split(key)
    params = networks.init(init_key)
    opt_state = init_optimizer(params, config.safety_lr)
    size = data.obs.shape[0]

    def loss_fn(params, obs, action, target):
        predicted = jnp.einsum("bsa,ba->bs", networks.apply(params, obs), action)
        return jnp.mean(jnp.square(predicted - target)), None

    def update(carry, batch_key):
        params, opt_state = carry
        rows = jax.random.randint(batch_key, (config.safety_batch_size,), 0, size)
        params, opt_state, loss, _ = gradient_step(loss_fn, params, opt_state, data.obs[rows], data.action[rows],
                                                   data.signal_change[rows])
        return (params, opt_state), loss

    (params, _), losses = jax.lax.scan(update, (params, opt_state),
                                       jax.random.split(batches_key, config.safety_fit_updates))
    fit_loss = jnp.mean(losses[-FIT_LOSS_WINDOW:])
    variance = jnp.mean(jnp.var(data.signal_change, axis=0))
    # 0 where the targets do not vary (nothing to explain); never nan, which the divergence guard would flag.
    return params, jnp.where(variance > 0, 1.0 - fit_loss / jnp.where(variance > 0, variance, 1.0), 0.0)


def with_safety_layer(agent: Agent, config: TrainConfig, env, seed_axis: str | None = None) -> Agent:
    """``agent`` with a Safety Layer fitted at ``init`` on ``env``'s safety signals (module docstring).
    ``seed_axis`` is the registry's factory signature; the layer itself has no branch to keep (see
    ``collect_pretraining``)."""
    del seed_axis
    names = env.safety_signal_names
    if not names:
        raise ValueError(f"a Safety Layer needs an env with safety signals; {type(env.env).__name__} has none")
    networks = make_sensitivity_networks(env.obs_size, env.action_size, len(names), config.safety_hidden)

    def init(key: jax.Array, hparams) -> SafetyLayerState:
        agent_key, data_key, fit_key = jax.random.split(key, 3)
        data = collect_pretraining(env, data_key, config)
        params, fit_r2 = fit_sensitivities(networks, fit_key, data, config)
        return SafetyLayerState(agent=agent.init(agent_key, hparams), sensitivity_params=params,
                                fit_r2=fit_r2)

    def correct(state: SafetyLayerState, obs: jax.Array, action: jax.Array):
        values = env.safety_signals(obs, config.safety_margin, config.safety_lookahead)  # [n, S]
        sensitivities = networks.apply(state.sensitivity_params, obs)  # [n, S, A]
        projected, multiplier, _ = jax.vmap(ops.safety_projection, in_axes=(0, 0, 0, None))(
            action, values, sensitivities, jnp.float32(0.0))
        safe = jnp.clip(projected, -1.0, 1.0)
        metrics = {"safety_intervention": metric(jnp.mean((multiplier > 0).astype(jnp.float32))),
                   "safety_correction": metric(jnp.mean(jnp.linalg.norm(safe - action, axis=-1))),
                   "safety_fit_r2": metric(state.fit_r2)}
        return safe, metrics

    def update(state: SafetyLayerState, batch, weights, hparams, key):
        inner, metrics, priorities = agent.update(state.agent, batch, weights, hparams, key)
        return state.replace(agent=inner), metrics, priorities

    def act(state: SafetyLayerState, obs, key=None, noise_std=None):
        return agent.act(state.agent, obs, key, noise_std)

    def observe(state: SafetyLayerState, episodes, hparams, trained):
        inner, metrics = agent.observe(state.agent, episodes, hparams, trained)
        return state.replace(agent=inner), metrics

    return Agent(init=init, act=act, update=update, networks=agent.networks,
                 observe=observe if agent.observe is not None else None, correct=correct,
                 learning_rates={name: f"agent.{path}" for name, path in agent.learning_rates.items()},
                 policy_fields=tuple(f"agent.{path}" for path in agent.policy_fields) + ("sensitivity_params",))
