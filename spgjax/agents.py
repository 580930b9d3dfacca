"""Off-policy actor-critic agents: one agent state, one update step, per algorithm only what differs.

DDPG and TD3 (and the SPG family in a later module) share the critic regression, the target networks and
the loop. What differs is expressed by the ``AlgoSpec``: the number of critics, TD3's target smoothing and
policy delay, and the actor loss.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from spgjax import ops
from spgjax.networks import Networks
from spgjax.replay import Transition


@struct.dataclass
class AgentState:
    """Everything an agent learns, as one pytree; changed only by ``.replace``."""

    actor_params: Any
    critic_params: Any  # leading axis num_critics
    target_actor_params: Any
    target_critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    num_updates: jax.Array  # int32: critic updates done so far


class UpdateMetrics(NamedTuple):
    critic_loss: jax.Array
    actor_loss: jax.Array
    q_mean: jax.Array
    actor_updated: jax.Array  # 1.0 where the (delayed) actor update ran


# actor_loss(actor_params, critic_params, batch, hparams, key) -> scalar loss
ActorLoss = Callable[[Any, Any, Transition, Any, jax.Array], jax.Array]


class AlgoSpec(NamedTuple):
    """What distinguishes one off-policy algorithm from another in this loop."""

    name: str
    actor_loss: ActorLoss
    target_smoothing: bool  # TD3's noise on the target action
    policy_delay: int


def make_optimizer() -> optax.GradientTransformation:
    # inject_hyperparams puts the learning rate into the optimiser state, so it is traced (and vmappable).
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)


def init_agent(key: jax.Array, networks: Networks, actor_lr: jax.Array, critic_lr: jax.Array) -> AgentState:
    actor_key, critic_key = jax.random.split(key)
    actor_params = networks.actor_init(actor_key)
    critic_params = networks.critic_init(critic_key)
    optimizer = make_optimizer()
    actor_opt_state = optimizer.init(actor_params)
    critic_opt_state = optimizer.init(critic_params)
    actor_opt_state.hyperparams["learning_rate"] = jnp.asarray(actor_lr, jnp.float32)
    critic_opt_state.hyperparams["learning_rate"] = jnp.asarray(critic_lr, jnp.float32)
    return AgentState(actor_params=actor_params, critic_params=critic_params,
                      target_actor_params=actor_params, target_critic_params=critic_params,
                      actor_opt_state=actor_opt_state, critic_opt_state=critic_opt_state,
                      num_updates=jnp.int32(0))


def dpg_actor_loss(networks: Networks) -> ActorLoss:
    """Deterministic policy gradient: maximise Q_1(s, mu(s)) (DDPG Alg. 3 line 14; TD3 uses Q_1 too)."""

    def loss(actor_params, critic_params, batch, hparams, key):
        del hparams, key
        actions = networks.actor_apply(actor_params, batch.obs)
        q1 = networks.critic_apply(critic_params, batch.obs, actions)[0]
        return -jnp.mean(q1)

    return loss


def make_spec(algo: str, networks: Networks, policy_delay: int) -> AlgoSpec:
    if algo == "ddpg":
        return AlgoSpec("ddpg", dpg_actor_loss(networks), target_smoothing=False, policy_delay=policy_delay)
    if algo == "td3":
        return AlgoSpec("td3", dpg_actor_loss(networks), target_smoothing=True, policy_delay=policy_delay)
    raise ValueError(f"unknown algo {algo!r}")


def make_update(spec: AlgoSpec, networks: Networks, seed_axis: str | None = None):
    """One gradient update: critic regression every call, actor and targets every ``policy_delay``-th.

    ``seed_axis``: the name of an enclosing vmap over seeds, so that the delay stays a real branch.
    """
    optimizer = make_optimizer()

    def critic_targets(agent: AgentState, batch: Transition, hparams, key: jax.Array) -> jax.Array:
        next_action = networks.actor_apply(agent.target_actor_params, batch.next_obs)
        noise = jax.random.normal(key, next_action.shape)
        noise_scale = hparams.target_noise if spec.target_smoothing else jnp.float32(0.0)
        next_action = jax.vmap(ops.smoothed_target_action, in_axes=(0, 0, None, None))(
            next_action, noise, noise_scale, hparams.target_noise_clip)
        next_qs = networks.critic_apply(agent.target_critic_params, batch.next_obs, next_action)  # [C, B]
        next_q = jax.vmap(ops.clipped_double_q, in_axes=1)(next_qs)
        return jax.vmap(ops.td_target, in_axes=(0, 0, None, 0))(
            batch.reward, batch.terminated, hparams.gamma, next_q)

    def critic_loss(critic_params, batch, targets, weights):
        qs = networks.critic_apply(critic_params, batch.obs, batch.action)  # [C, B]
        td_errors = qs - targets[None]
        # Importance weights (ones for uniform replay) multiply the per-sample loss; the critics are summed.
        loss = jnp.sum(jnp.mean(weights[None] * jnp.square(td_errors), axis=1))
        return loss, (td_errors, qs)

    def update(agent: AgentState, batch: Transition, weights: jax.Array, hparams, key: jax.Array):
        target_key, actor_key = jax.random.split(key)
        targets = critic_targets(agent, batch, hparams, target_key)
        (c_loss, (td_errors, qs)), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
            agent.critic_params, batch, targets, weights)
        c_updates, critic_opt_state = optimizer.update(c_grads, agent.critic_opt_state, agent.critic_params)
        critic_params = optax.apply_updates(agent.critic_params, c_updates)
        agent = agent.replace(critic_params=critic_params, critic_opt_state=critic_opt_state,
                              num_updates=agent.num_updates + 1)

        def actor_step(agent: AgentState):
            a_loss, a_grads = jax.value_and_grad(spec.actor_loss)(
                agent.actor_params, agent.critic_params, batch, hparams, actor_key)
            a_updates, actor_opt_state = optimizer.update(a_grads, agent.actor_opt_state, agent.actor_params)
            actor_params = optax.apply_updates(agent.actor_params, a_updates)
            agent = agent.replace(
                actor_params=actor_params, actor_opt_state=actor_opt_state,
                target_actor_params=ops.polyak(actor_params, agent.target_actor_params, hparams.tau),
                target_critic_params=ops.polyak(agent.critic_params, agent.target_critic_params, hparams.tau))
            return agent, a_loss

        def skip(agent: AgentState):
            return agent, jnp.float32(0.0)

        # TD3's delay: the actor and the targets follow the critic every policy_delay-th update (counted
        # after this critic update, so update 2, 4, ... with delay 2). DDPG: delay 1, every update.
        do_actor = (agent.num_updates % spec.policy_delay) == 0
        agent, a_loss = jax.lax.cond(ops.any_across(do_actor, seed_axis), actor_step, skip, agent)
        metrics = UpdateMetrics(critic_loss=c_loss, actor_loss=a_loss, q_mean=jnp.mean(qs[0]),
                                actor_updated=do_actor.astype(jnp.float32))
        # Priorities for a prioritised buffer: the first critic's absolute TD error.
        return agent, metrics, jnp.abs(td_errors[0])

    return update
