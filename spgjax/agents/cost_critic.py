"""The cost critic Q^c(s, a) that the cost-aware agents share (the Lagrangian methods, Safe-SPG), and their
skeleton (``make_cost_aware``: the reward side's update beside the cost critic's).

It has its own network (the reward critic's layout, one head), Adam optimiser and target, and is fitted on

    y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s'))                               (``ops.td_target``)

with c the cost indicator, the mean of the env's constraint signals or one of them (``--cost-signal``), and
mu'(s') the reward side's target action. With ``--cost-critics N`` there are N networks, each fitted on that
target, with Q^c' the largest of their targets' values (``ops.pessimistic_cost_q``); the agents read the first.
With ``--cost-critic-floor``, Q^c' is max(Q^c', 0). Its target follows it at the rate the caller gives (the reward
side's: whenever the actor's target does).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Metrics, gradient_step, init_optimizer, metric
from spgjax.agents.offpolicy import AlgoSpec, gaussian_act, init_agent, make_update, target_action
from spgjax.config import TrainConfig
from spgjax.networks import Networks, make_networks
from spgjax.replay import Transition


@struct.dataclass
class CostCriticState:
    params: Any
    target_params: Any
    opt_state: Any


def cost_signal(batch: Transition, signal: str, names: tuple[str, ...]) -> jax.Array:
    """The per-transition cost the cost critic is trained on, [B]: the indicator, the mean of the env's
    constraint signals, or the one named."""
    if signal == "indicator":
        return batch.cost
    if signal == "mean":
        return jnp.mean(batch.constraints, axis=-1)
    return batch.constraints[..., names.index(signal)]


class CostCritic(NamedTuple):
    networks: Networks  # num_critics --cost-critics: the agents read the first, ``networks.q1_apply``
    init: Callable[[jax.Array, jax.Array], CostCriticState]  # (key, learning rate) -> state
    # (state, batch, weights, next_action, gamma_c) -> (state, metrics): one Adam step of the online critic
    # (its target untouched), metrics qc_mean and cost_critic_loss.
    update: Callable[..., tuple[CostCriticState, Metrics]]
    follow: Callable[[CostCriticState, jax.Array], CostCriticState]  # (state, rate): Polyak step of the target


def make_cost_critic(config: TrainConfig, env) -> CostCritic:
    """The cost critic of ``config`` for ``env`` (a ``VecEnv``); a ``--cost-signal`` the env lacks is a
    ValueError naming the valid ones."""
    signal, names, floor = config.cost_signal, env.constraint_names, config.cost_critic_floor
    if signal != "indicator" and signal not in names + (("mean",) if names else ()):
        raise ValueError(f"--cost-signal {signal} is not a constraint signal of this env (it has: "
                         f"{', '.join(names) or 'none'}); valid: indicator"
                         + (", mean, " + ", ".join(names) if names else ""))
    # The reward critic's layout; one network by default, as OmniSafe's DDPGLag and TD3Lag have.
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, num_critics=config.cost_critics)

    def init(key: jax.Array, learning_rate: jax.Array) -> CostCriticState:
        params = networks.critic_init(key)
        return CostCriticState(params=params, target_params=params, opt_state=init_optimizer(params, learning_rate))

    def loss(params, batch, targets, weights):
        qcs = networks.critic_apply(params, batch.obs, batch.action)  # [N, B]
        # As the reward critics' loss: importance-weighted squared errors, the critics summed.
        return jnp.sum(jnp.mean(weights[None] * jnp.square(qcs - targets[None]), axis=1)), qcs[0]

    def update(state: CostCriticState, batch: Transition, weights: jax.Array, next_action: jax.Array,
               gamma_c: jax.Array):
        next_qcs = networks.critic_apply(state.target_params, batch.next_obs, next_action)  # [N, B]
        next_qc = jax.vmap(ops.pessimistic_cost_q, in_axes=1)(next_qcs)
        if floor:  # costs are at least 0, and so is every discounted sum of them
            next_qc = jnp.maximum(next_qc, 0.0)
        costs = cost_signal(batch, signal, names)
        targets = jax.vmap(ops.td_target, in_axes=(0, 0, None, 0))(costs, batch.terminated, gamma_c, next_qc)
        params, opt_state, qc_loss, qc = gradient_step(loss, state.params, state.opt_state, batch, targets, weights)
        metrics: Metrics = {"cost_critic_loss": metric(qc_loss), "qc_mean": metric(jnp.mean(qc))}
        return state.replace(params=params, opt_state=opt_state), metrics

    def follow(state: CostCriticState, rate: jax.Array) -> CostCriticState:
        return state.replace(target_params=ops.polyak(state.params, state.target_params, rate))

    return CostCritic(networks=networks, init=init, update=update, follow=follow)


# The learning rates of a cost-aware state (fields agent and cost_critic) and the optimiser states that carry them.
COST_AWARE_RATES = {"actor_lr": "agent.actor_opt_state", "critic_lr": "agent.critic_opt_state",
                    "cost_critic_lr": "cost_critic.opt_state"}


class CostAware(NamedTuple):
    """The skeleton of a cost-aware off-policy agent (the Lagrangian methods, Safe-SPG): the reward side's update
    (``offpolicy.make_update``) beside a cost critic, over a state with the fields ``agent`` (the reward side's)
    and ``cost_critic``; the agent adds what is its own (a multiplier, a search)."""

    networks: Networks  # the reward side's
    cost_critic: CostCritic
    spec: Any  # offpolicy.AlgoSpec of the reward side
    # (key, hparams) -> (reward side's state, cost critic's state)
    init: Callable[[jax.Array, Any], tuple[Any, CostCriticState]]
    update: Callable[..., tuple[Any, Metrics, jax.Array]]  # Agent.update over the whole state
    act: Callable[..., tuple[jax.Array, Metrics]]  # Agent.act: the reward side's Gaussian exploration


def make_cost_aware(config: TrainConfig, env, seed_axis: str | None, actor_loss: Callable[[Networks, Networks], Any],
                    context: Callable[[Any, CostCriticState], dict], follows: Callable[[Any, Metrics], jax.Array] | None
                    = None, actor_metrics: tuple[str, ...] = ("saturated",), actor_warmup: int = 0) -> CostAware:
    """The reward side of ``config`` (networks, TD3's delay and smoothing where the registry's settings have them)
    with the actor loss ``actor_loss(networks, cost_networks)`` and a cost critic. One update:

        mu'(s') (the reward side's target action, TD3's smoothing where it is on)
        -> the cost critic's Adam step on y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s'))
        -> the reward side's update, its actor loss given ``context(state, cost critic's new state)``
        -> the cost critic's target follows at tau x ``follows(reward side's new state, its metrics)``
           (default: the actor loss's weight, so whenever the actor's target does, TD3's delay included)
    """
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    cost_critic = make_cost_critic(config, env)
    spec = AlgoSpec(config.algo, actor_loss(networks, cost_critic.networks), target_smoothing=config.target_smoothing,
                    policy_delay=config.policy_delay, actor_metrics=actor_metrics, actor_warmup=actor_warmup)
    reward_update = make_update(spec, networks, seed_axis)
    base_act = gaussian_act(networks)

    def init(key: jax.Array, hparams):
        agent_key, cost_key = jax.random.split(key)
        return (init_agent(agent_key, networks, hparams.actor_lr, hparams.critic_lr),
                cost_critic.init(cost_key, hparams.cost_critic_lr))

    def update(state, batch: Transition, weights: jax.Array, hparams, key: jax.Array):
        cost_key, reward_key = jax.random.split(key)
        next_action = target_action(networks, spec, state.agent, batch, hparams, cost_key)
        cost_state, cost_metrics = cost_critic.update(state.cost_critic, batch, weights, next_action,
                                                      hparams.cost_gamma)
        agent, metrics, priorities = reward_update(state.agent, batch, weights, hparams, reward_key,
                                                   context(state, cost_state))
        rate = metrics["actor_loss"].weight if follows is None else follows(agent, metrics)
        cost_state = cost_critic.follow(cost_state, hparams.tau * rate)
        return state.replace(agent=agent, cost_critic=cost_state), {**metrics, **cost_metrics}, priorities

    def act(state, obs: jax.Array, key: jax.Array | None = None, noise_std=None):
        return base_act(state.agent, obs, key, noise_std)

    return CostAware(networks=networks, cost_critic=cost_critic, spec=spec, init=init, update=update, act=act)
