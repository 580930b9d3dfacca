"""The cost critic Q^c(s, a) that the cost-aware agents share (the Lagrangian methods, Safe-SPG).

It has its own network (the reward critic's layout, one head), Adam optimiser and target, and is fitted on

    y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s'))                               (``ops.td_target``)

with c the cost indicator, the mean of the env's constraint signals or one of them (``--cost-signal``), and
mu'(s') the reward side's target action. Its target follows it at the rate the caller gives (the reward
side's: whenever the actor's target does).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Metrics, gradient_step, init_optimizer, metric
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
    networks: Networks  # num_critics 1: apply with ``networks.q1_apply(params, obs, action)``
    init: Callable[[jax.Array, jax.Array], CostCriticState]  # (key, learning rate) -> state
    # (state, batch, weights, next_action, gamma_c) -> (state, metrics): one Adam step of the online critic
    # (its target untouched), metrics qc_mean and cost_critic_loss.
    update: Callable[..., tuple[CostCriticState, Metrics]]
    follow: Callable[[CostCriticState, jax.Array], CostCriticState]  # (state, rate): Polyak step of the target


def make_cost_critic(config: TrainConfig, env) -> CostCritic:
    """The cost critic of ``config`` for ``env`` (a ``VecEnv``); a ``--cost-signal`` the env lacks is a
    ValueError naming the valid ones."""
    signal, names = config.cost_signal, env.constraint_names
    if signal != "indicator" and signal not in names + (("mean",) if names else ()):
        raise ValueError(f"--cost-signal {signal} is not a constraint signal of this env (it has: "
                         f"{', '.join(names) or 'none'}); valid: indicator"
                         + (", mean, " + ", ".join(names) if names else ""))
    # One cost critic with the reward critic's layout (OmniSafe's DDPGLag and TD3Lag use one).
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, num_critics=1)

    def init(key: jax.Array, learning_rate: jax.Array) -> CostCriticState:
        params = networks.critic_init(key)
        return CostCriticState(params=params, target_params=params, opt_state=init_optimizer(params, learning_rate))

    def loss(params, batch, targets, weights):
        qc = networks.critic_apply(params, batch.obs, batch.action)[0]  # [B]
        return jnp.mean(weights * jnp.square(qc - targets)), qc

    def update(state: CostCriticState, batch: Transition, weights: jax.Array, next_action: jax.Array,
               gamma_c: jax.Array):
        next_qc = networks.q1_apply(state.target_params, batch.next_obs, next_action)
        costs = cost_signal(batch, signal, names)
        targets = jax.vmap(ops.td_target, in_axes=(0, 0, None, 0))(costs, batch.terminated, gamma_c, next_qc)
        params, opt_state, qc_loss, qc = gradient_step(loss, state.params, state.opt_state, batch, targets, weights)
        metrics: Metrics = {"cost_critic_loss": metric(qc_loss), "qc_mean": metric(jnp.mean(qc))}
        return state.replace(params=params, opt_state=opt_state), metrics

    def follow(state: CostCriticState, rate: jax.Array) -> CostCriticState:
        return state.replace(target_params=ops.polyak(state.params, state.target_params, rate))

    return CostCritic(networks=networks, init=init, update=update, follow=follow)
