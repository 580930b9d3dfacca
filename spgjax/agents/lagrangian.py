"""DDPG-Lag and TD3-Lag: the reward algorithm, a cost critic and a Lagrange multiplier (OmniSafe's off-policy
Lagrangian methods; the field's standard comparison for safe off-policy RL, not in the thesis).

- The cost critic Q^c(s, a) (``agents.cost_critic``) has its own network, Adam optimiser and target, and is
  fitted on y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s')) with c the cost indicator or a constraint signal
  (``--cost-signal``); its target follows it whenever the actor's target does (TD3's delay).
- The actor minimises (-Q(s, mu(s)) + lambda Q^c(s, mu(s))) / (1 + lambda) (``ops.lagrangian_actor_loss``),
  otherwise DDPG's or TD3's update unchanged (``offpolicy.make_update``).
- lambda >= 0 is stepped by Adam once per iteration (one step of the num_envs envs) after the warm-up on -lambda (J_c - d)
  (``ops.multiplier_loss``), J_c the mean cost of the last ``RECENT_EPISODES`` finished training episodes and
  d ``--cost-limit``; before any episode has finished it stays where it is. ``--lambda-method pid`` sets it
  instead by Stooke et al.'s PID controller (``ops.pid_multiplier``), at each iteration after the warm-up where
  a training episode ended (J_c is new only then).

Everything is a field of ``LagrangianState``, so the loop, the checkpoints and the seed vmap carry it unchanged.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Agent, EndedEpisodes, ReadsThrough, gradient_step, init_optimizer, metric
from spgjax.agents.cost_critic import CostCriticState, make_cost_critic
from spgjax.agents.offpolicy import (AgentState, AlgoSpec, actor_outputs, gaussian_act, init_agent, make_update,
                                     target_action)
from spgjax.config import TrainConfig
from spgjax.networks import Networks, make_networks
from spgjax.replay import Transition

RECENT_EPISODES = 10  # OmniSafe's window for J_c


@struct.dataclass
class MultiplierState:
    value: jax.Array  # float32 lambda >= 0
    opt_state: Any  # Adam's, on the unconstrained value (lambda is clamped after each step)
    recent_costs: jax.Array  # float32 [RECENT_EPISODES]: a ring of the latest finished episodes' costs
    episodes_seen: jax.Array  # int32: finished training episodes so far (the ring's write position)
    integral: jax.Array  # float32: the PID controller's integral term I (--lambda-method pid; unused by adam)
    previous_cost: jax.Array  # float32: J_c after the latest env step where an episode ended (0 before any)


@struct.dataclass
class LagrangianState(ReadsThrough):
    agent: AgentState  # the reward algorithm's state (actor, critics, targets, optimisers)
    cost_critic: CostCriticState
    multiplier: MultiplierState


def recent_episode_cost(multiplier: MultiplierState) -> jax.Array:
    """J_c: the mean cost of the finished episodes in the ring (nan before the first)."""
    filled = jnp.arange(RECENT_EPISODES) < multiplier.episodes_seen
    count = jnp.sum(filled)
    return jnp.where(count > 0, jnp.sum(jnp.where(filled, multiplier.recent_costs, 0.0)) / jnp.maximum(count, 1),
                     jnp.nan)


def init_multiplier(hparams) -> MultiplierState:
    """lambda at --lambda-init with Adam's state at --lambda-lr, and an empty ring of episode costs."""
    value = jnp.asarray(hparams.lambda_init, jnp.float32)
    return MultiplierState(value=value, opt_state=init_optimizer(value, hparams.lambda_lr),
                           recent_costs=jnp.zeros((RECENT_EPISODES,), jnp.float32), episodes_seen=jnp.int32(0),
                           integral=value, previous_cost=jnp.float32(0.0))


def record_episodes(multiplier: MultiplierState, ended: jax.Array, episode_cost: jax.Array) -> MultiplierState:
    """The ring with the costs of the episodes that ended (``ended`` [n] > 0) written in, in order. Where more
    than RECENT_EPISODES end at once, the ring keeps RECENT_EPISODES of them."""
    ended = ended > 0
    slots = (multiplier.episodes_seen + jnp.cumsum(ended) - 1) % RECENT_EPISODES
    slots = jnp.where(ended, slots, RECENT_EPISODES)  # envs whose episode did not end write out of range (dropped)
    recent = multiplier.recent_costs.at[slots].set(episode_cost, mode="drop")
    return multiplier.replace(recent_costs=recent,
                              episodes_seen=multiplier.episodes_seen + jnp.sum(ended).astype(jnp.int32))


def step_multiplier(multiplier: MultiplierState, episode_cost: jax.Array, cost_limit: jax.Array, take: jax.Array,
                    new_cost: jax.Array, first_cost: jax.Array, method: str = "adam",
                    gains: tuple = ()) -> MultiplierState:
    """lambda moved by J_c = ``episode_cost`` where ``take``: one Adam step on -lambda (J_c - d), clamped at 0,
    where J_c is finite; or, with ``method="pid"`` and ``gains`` (K_p, K_i, K_d), one update of the PID
    controller. ``new_cost``: J_c changed since the last call (an episode ended), the PID's derivative's
    reference is then moved to it; ``first_cost``: no J_c before this one (the derivative compares with itself)."""
    if method == "pid":
        previous = jnp.where(first_cost, episode_cost, multiplier.previous_cost)
        value, integral = ops.pid_multiplier(multiplier.integral, previous, jnp.nan_to_num(episode_cost), cost_limit,
                                             *gains)
        return multiplier.replace(value=jnp.where(take, value, multiplier.value),
                                  integral=jnp.where(take, integral, multiplier.integral),
                                  previous_cost=jnp.where(new_cost, episode_cost, multiplier.previous_cost))
    stepped, opt_state, _, _ = gradient_step(lambda value: (ops.multiplier_loss(value, jnp.nan_to_num(episode_cost),
                                                                                cost_limit), None),
                                             multiplier.value, multiplier.opt_state)
    stepped = jnp.maximum(stepped, 0.0)
    take = take & jnp.isfinite(episode_cost)
    return multiplier.replace(value=jnp.where(take, stepped, multiplier.value),
                              opt_state=jax.tree.map(lambda new, old: jnp.where(take, new, old), opt_state,
                                                     multiplier.opt_state))


def observe_episodes(multiplier: MultiplierState, episodes: EndedEpisodes, cost_limit: jax.Array,
                     step: jax.Array, method: str = "adam", gains: tuple = ()) -> MultiplierState:
    """Record the episodes that ended in this env step, then (where ``step`` and J_c exists) take one Adam step
    of lambda on -lambda (J_c - d), clamping at 0; or, with ``method="pid"`` and ``gains`` (K_p, K_i, K_d),
    where an episode ended in this step, one update of the PID controller."""
    seen_before = multiplier.episodes_seen
    multiplier = record_episodes(multiplier, episodes.ended, episodes.episode_cost)
    any_ended = jnp.any(episodes.ended > 0)
    take = step & any_ended if method == "pid" else step
    return step_multiplier(multiplier, recent_episode_cost(multiplier), cost_limit, take, any_ended, seen_before == 0,
                           method, gains)


def lagrangian_actor_loss(networks: Networks, cost_networks: Networks):
    """The actor loss of ``offpolicy.make_update`` for the Lagrangian methods; ``context`` holds the cost
    critic's parameters and lambda."""

    def loss(actor_params, critic_params, search_critic_params, batch, hparams, num_updates, key, context):
        del search_critic_params, num_updates, key
        actions, penalty, values = actor_outputs(networks, actor_params, batch.obs, hparams)
        q1 = networks.q1_apply(critic_params, batch.obs, actions)
        qc = cost_networks.q1_apply(context["cost_critic_params"], batch.obs, actions)
        return ops.lagrangian_actor_loss(q1, qc, context["multiplier"]) + penalty, values

    return loss


def make_agent(config: TrainConfig, env, seed_axis: str | None = None) -> Agent:
    """``config.algo`` (ddpg-lag or td3-lag) as an ``Agent`` for ``env`` (a ``VecEnv``): DDPG's or TD3's update
    as the registry's settings make it (networks, TD3's delay and smoothing), with the cost critic and lambda."""
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    cost_critic = make_cost_critic(config, env)
    spec = AlgoSpec(config.algo, lagrangian_actor_loss(networks, cost_critic.networks),
                    target_smoothing=config.target_smoothing, policy_delay=config.policy_delay)
    reward_update = make_update(spec, networks, seed_axis)
    base_act = gaussian_act(networks)

    def init(key: jax.Array, hparams) -> LagrangianState:
        agent_key, cost_key = jax.random.split(key)
        return LagrangianState(
            agent=init_agent(agent_key, networks, hparams.actor_lr, hparams.critic_lr),
            cost_critic=cost_critic.init(cost_key, hparams.cost_critic_lr), multiplier=init_multiplier(hparams))

    def update(state: LagrangianState, batch: Transition, weights: jax.Array, hparams, key: jax.Array):
        cost_key, reward_key = jax.random.split(key)
        # The cost critic first, on the reward side's target actor (with TD3's smoothing where it is on).
        next_action = target_action(networks, spec, state.agent, batch, hparams, cost_key)
        cost_state, cost_metrics = cost_critic.update(state.cost_critic, batch, weights, next_action,
                                                      hparams.cost_gamma)
        context = dict(cost_critic_params=cost_state.params, multiplier=state.multiplier.value)
        agent, metrics, priorities = reward_update(state.agent, batch, weights, hparams, reward_key, context)
        # The cost critic's target follows when the actor's does (every update but under TD3's delay).
        cost_state = cost_critic.follow(cost_state, hparams.tau * metrics["actor_loss"].weight)
        return state.replace(agent=agent, cost_critic=cost_state), {**metrics, **cost_metrics}, priorities

    def observe(state: LagrangianState, episodes: EndedEpisodes, hparams, trained: jax.Array):
        multiplier = observe_episodes(state.multiplier, episodes, hparams.cost_limit, trained, config.lambda_method,
                                      (hparams.pid_kp, hparams.pid_ki, hparams.pid_kd))
        episode_cost = recent_episode_cost(multiplier)
        metrics = {"lambda": metric(multiplier.value),
                   "recent_episode_cost": metric(jnp.nan_to_num(episode_cost), jnp.isfinite(episode_cost))}
        return state.replace(multiplier=multiplier), metrics

    def act(state: LagrangianState, obs: jax.Array, key: jax.Array | None = None, noise_std=None):
        return base_act(state.agent, obs, key, noise_std)

    return Agent(init=init, act=act, update=update, networks=networks, observe=observe,
                 learning_rates={"actor_lr": "agent.actor_opt_state", "critic_lr": "agent.critic_opt_state",
                                 "cost_critic_lr": "cost_critic.opt_state", "lambda_lr": "multiplier.opt_state"},
                 policy_fields=("agent.actor_params",))
