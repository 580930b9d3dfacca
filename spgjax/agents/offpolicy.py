"""The deterministic actor-critic agents: one agent state, one update step, per algorithm only what differs.

DDPG, TD3, SPG-OffGE, SPG+TD3 and SPGR+TD3 share the critic regression, the target networks and the loop.
What differs is expressed by the ``AlgoSpec``: TD3's target smoothing and policy delay (the number of
critics is a network setting) and the actor loss (DPG, or SPG's regression onto the searched a*).
``make_agent`` gives any of them as an ``agents.base.Agent``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Agent, Metrics, gradient_step, init_optimizer, metric
from spgjax.config import TrainConfig
from spgjax.networks import Networks, make_networks
from spgjax.replay import Transition
from spgjax.search import SearchResult, search_rounds, spg_search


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


# actor_loss(actor_params, critic_params, search_critic_params, batch, hparams, num_updates, key, context)
#   -> (loss, values): values a dict of the scalars named in AlgoSpec.actor_metrics (SPG's search: the
#   fraction of rows it improved, "improved"; every loss: "saturated", ops.saturated_fraction of mu(s) on the
#   batch), logged weighted by whether the actor was updated. critic_params is the critic after this update's
#   critic step (DDPG and TD3 differentiate through it); search_critic_params is the critic before it (SPG's
#   Alg. 5 runs the search, line 13, before the critic step, line 16). context: what an algorithm built on this update passes to its
#   own actor loss (the Lagrangian methods: the cost critic and the multiplier); None otherwise.
ActorLoss = Callable[..., tuple[jax.Array, dict[str, jax.Array]]]


class AlgoSpec(NamedTuple):
    """What distinguishes one off-policy algorithm from another in this loop."""

    name: str
    actor_loss: ActorLoss
    target_smoothing: bool  # TD3's noise on the target action
    policy_delay: int
    actor_metrics: tuple[str, ...] = ("saturated",)  # the names of the values the actor loss returns besides
    # Critic updates before the actor's first (Bounded Transfer Learning's stage 1 lets the cost critic fit
    # before Safe-SPG's search consults it). The critic's target follows it at every one of them.
    actor_warmup: int = 0


def init_agent(key: jax.Array, networks: Networks, actor_lr: jax.Array, critic_lr: jax.Array) -> AgentState:
    actor_key, critic_key = jax.random.split(key)
    actor_params = networks.actor_init(actor_key)
    critic_params = networks.critic_init(critic_key)
    actor_opt_state = init_optimizer(actor_params, actor_lr)
    critic_opt_state = init_optimizer(critic_params, critic_lr)
    return AgentState(actor_params=actor_params, critic_params=critic_params,
                      target_actor_params=actor_params, target_critic_params=critic_params,
                      actor_opt_state=actor_opt_state, critic_opt_state=critic_opt_state,
                      num_updates=jnp.int32(0))


def actor_outputs(networks: Networks, actor_params, obs: jax.Array, hparams) -> tuple[jax.Array, jax.Array, dict]:
    """(mu(s) [B, A], the pre-activation penalty, the values every actor loss logs) of a batch of states: the
    actor's output computed once for each loss, its penalty (ops.preactivation_penalty at
    hparams.actor_preactivation_penalty, exactly 0 at its default 0) and ``saturated`` (ops.saturated_fraction)."""
    preactivation = networks.actor_preactivation(actor_params, obs)
    policy = jnp.tanh(preactivation)
    penalty = ops.preactivation_penalty(preactivation, hparams.actor_preactivation_penalty)
    return policy, penalty, dict(saturated=ops.saturated_fraction(policy))


def dpg_actor_loss(networks: Networks) -> ActorLoss:
    """Deterministic policy gradient: maximise Q_1(s, mu(s)) (DDPG Alg. 3 line 14; TD3 uses Q_1 too)."""

    def loss(actor_params, critic_params, search_critic_params, batch, hparams, num_updates, key, context=None):
        del search_critic_params, num_updates, key, context
        actions, penalty, values = actor_outputs(networks, actor_params, batch.obs, hparams)
        q1 = networks.q1_apply(critic_params, batch.obs, actions)
        return -jnp.mean(q1) + penalty, values

    return loss


def batched_search(networks: Networks, critic_params, obs: jax.Array, mu: jax.Array, stored: jax.Array,
                   noise: jax.Array, sigma2: jax.Array, rounds: int, unroll: bool = False,
                   search_critic: str = "q1") -> SearchResult:
    """``search.spg_search`` of every row of a batch (obs [B, O], mu and stored [B, A], noise [B, M, A]),
    candidates scored by Q_1 (``search_critic="q1"``) or by min(Q_1, Q_2) (``"min"``)."""

    # The first critic alone (networks.q1_apply), not both and discard one; or the min of the critics.
    score = networks.q1_apply if search_critic == "q1" else \
        (lambda params, o, a: jnp.min(networks.critic_apply(params, o, a), axis=0))
    return jax.vmap(lambda o, m, a, n: spg_search(state_scorer(score, critic_params, o), m, a, n, sigma2, rounds,
                                                  unroll))(obs, mu, stored, noise)


def state_scorer(apply_fn, params, obs_row: jax.Array):
    """``actions [..., A] -> apply_fn(params, obs, actions) [...]`` for one state ``obs_row`` [O], broadcast over
    the candidates: the score function a search takes."""
    return lambda actions: apply_fn(params, jnp.broadcast_to(obs_row, actions.shape[:-1] + obs_row.shape), actions)


def spg_actor_loss(networks: Networks, num_samples: int, rounds: int, search_critic: str = "q1",
                   regularised: bool = False, normalizer: str = "q_astar", unroll: bool = False) -> ActorLoss:
    """SPG's actor objective: regress mu(s) onto the searched a* (eq. 4.3), or SPGR's (eq. 7.1 and 7.2).

        SPG:   min_theta  1/(B A) sum_ij (mu(s_i)_j - a*_ij)^2                       (ops.spg_regression_loss)
        SPGR:  min_theta  -lambda 1/B sum_i Q_1(s_i, mu(s_i)) + the same regression  (ops.spgr_actor_loss)
               lambda = alpha / mean_i |Q_1(s_i, a*_i)|   (eq. 7.2; ``normalizer="q_mu"``: |Q_1(s_i, mu(s_i))|)

    The regression is a mean over batch x action elements (the thesis' code and TD3+BC; ops.spg_regression_loss
    says why). a* and lambda carry no gradient. lambda is computed afresh from each batch: the reference code
    overwrote alpha with alpha / mean|Q| at every update, so it compounded, collapsing or exploding. Rows where
    the search found nothing better have a* = mu(s) and contribute no regression gradient.
    """

    def loss(actor_params, critic_params, search_critic_params, batch, hparams, num_updates, key, context=None):
        del context
        policy, penalty, values = actor_outputs(networks, actor_params, batch.obs, hparams)  # [B, A]
        sigma2 = ops.linear_schedule(hparams.sigma2_start, hparams.sigma2_end, hparams.sigma2_decay_steps,
                                 num_updates.astype(jnp.float32))
        noise = jax.random.normal(key, (policy.shape[0], num_samples, policy.shape[1]))
        found = batched_search(networks, search_critic_params, batch.obs, policy, batch.action, noise, sigma2, rounds,
                               unroll, search_critic)
        target = jax.lax.stop_gradient(found.action)
        values.update(improved=jnp.mean(found.improved.astype(jnp.float32)))
        if not regularised:
            return ops.spg_regression_loss(policy, target) + penalty, values
        return spgr_loss(networks, critic_params, batch.obs, policy, target, hparams, normalizer) + penalty, values

    return loss


def spgr_loss(networks: Networks, critic_params, obs: jax.Array, policy: jax.Array, target: jax.Array, hparams,
              normalizer: str) -> jax.Array:
    """SPGR's actor loss (eq. 7.1) of mu(s) = ``policy`` with the searched ``target`` (``spg_actor_loss``)."""
    q1_policy = networks.q1_apply(critic_params, obs, policy)
    q_normaliser = networks.q1_apply(critic_params, obs, target) if normalizer == "q_astar" else q1_policy
    return ops.spgr_actor_loss(q1_policy, q_normaliser, policy, target, hparams.spgr_alpha)


def make_spec(config: TrainConfig, networks: Networks) -> AlgoSpec:
    """The AlgoSpec of ``config.algo``. TD3's target smoothing is ``config.target_smoothing`` for every algorithm
    (on by default for td3 only: SPG+TD3's exploration replaces it, thesis 7.3.2)."""
    algo, delay, smoothing = config.algo, config.policy_delay, config.target_smoothing
    if algo in ("ddpg", "td3"):
        return AlgoSpec(algo, dpg_actor_loss(networks), target_smoothing=smoothing, policy_delay=delay)
    rounds = search_rounds(config.search, config.spg_samples, config.search_rounds)
    if algo == "spg":
        # SPG-OffGE: DDPG's critic target with mu'(s') (eq. 4.2). The reference code used the action searched
        # for s at s' (Q'(s', a*(s))) and left the actor target unused.
        loss = spg_actor_loss(networks, config.spg_samples, rounds, config.search_critic,
                              unroll=config.search_unroll)
        return AlgoSpec(algo, loss, target_smoothing=smoothing, policy_delay=delay,
                        actor_metrics=("improved", "saturated"))
    if algo in ("spg-td3", "spgr-td3"):
        loss = spg_actor_loss(networks, config.spg_samples, rounds, config.search_critic,
                              regularised=algo == "spgr-td3", normalizer=config.spgr_normalizer,
                              unroll=config.search_unroll)
        return AlgoSpec(algo, loss, target_smoothing=smoothing, policy_delay=delay,
                        actor_metrics=("improved", "saturated"))
    raise ValueError(f"unknown algo {algo!r}")


def target_action(networks: Networks, spec: AlgoSpec, agent: AgentState, batch: Transition, hparams,
                  key: jax.Array) -> jax.Array:
    """mu'(s') of a batch, with TD3's smoothing noise where ``spec.target_smoothing``."""
    next_action = networks.actor_apply(agent.target_actor_params, batch.next_obs)
    noise = jax.random.normal(key, next_action.shape)
    noise_scale = hparams.target_noise if spec.target_smoothing else jnp.float32(0.0)
    return jax.vmap(ops.smoothed_target_action, in_axes=(0, 0, None, None))(
        next_action, noise, noise_scale, hparams.target_noise_clip)


def make_update(spec: AlgoSpec, networks: Networks, seed_axis: str | None = None):
    """One gradient update: critic regression every call, actor and targets every ``policy_delay``-th.

    Returns ``update(agent, batch, weights, hparams, key, context=None) -> (agent, metrics, priorities)``
    (``context`` goes to the actor loss unchanged): metrics
    critic_loss and q_mean (the first critic's mean Q on the batch) every update; actor_loss and the actor
    loss's own values (``spec.actor_metrics``; SPG's search: ``improved``, the fraction of rows it improved),
    weighted by whether the actor was updated.

    ``seed_axis``: the name of an enclosing vmap over seeds, so that the delay stays a real branch. The seeds
    must then be at the same update count (``spgjax.training.offpolicy.check_seeds_in_step``): the branch is
    taken or skipped for all of them together.
    """

    def critic_targets(agent: AgentState, batch: Transition, hparams, key: jax.Array) -> jax.Array:
        next_action = target_action(networks, spec, agent, batch, hparams, key)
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

    def update(agent: AgentState, batch: Transition, weights: jax.Array, hparams, key: jax.Array, context=None):
        target_key, actor_key = jax.random.split(key)
        search_critic_params, num_updates = agent.critic_params, agent.num_updates
        targets = critic_targets(agent, batch, hparams, target_key)
        critic_params, critic_opt_state, c_loss, (td_errors, qs) = gradient_step(
            critic_loss, agent.critic_params, agent.critic_opt_state, batch, targets, weights)
        agent = agent.replace(critic_params=critic_params, critic_opt_state=critic_opt_state,
                              num_updates=agent.num_updates + 1)

        def actor_step(agent: AgentState):
            actor_params, actor_opt_state, a_loss, values = gradient_step(
                spec.actor_loss, agent.actor_params, agent.actor_opt_state, agent.critic_params,
                search_critic_params, batch, hparams, num_updates, actor_key, context)
            agent = agent.replace(
                actor_params=actor_params, actor_opt_state=actor_opt_state,
                target_actor_params=ops.polyak(actor_params, agent.target_actor_params, hparams.tau),
                target_critic_params=ops.polyak(agent.critic_params, agent.target_critic_params, hparams.tau))
            return agent, (a_loss, values)

        def skip(agent: AgentState):
            if spec.actor_warmup:
                # In the warm-up the critic's target follows it at every update (the actor's stays).
                rate = hparams.tau * warming.astype(jnp.float32)
                agent = agent.replace(target_critic_params=ops.polyak(agent.critic_params,
                                                                      agent.target_critic_params, rate))
            return agent, (jnp.float32(0.0), {name: jnp.float32(0.0) for name in spec.actor_metrics})

        # TD3's delay: the actor and the targets follow the critic every policy_delay-th update (counted
        # after this critic update, so update 2, 4, ... with delay 2). DDPG: delay 1, every update.
        warming = agent.num_updates <= spec.actor_warmup
        do_actor = ((agent.num_updates % spec.policy_delay) == 0) & ~warming
        if spec.policy_delay == 1 and not spec.actor_warmup:
            # Every update: no lax.cond. XLA keeps a conditional even when its predicate is always true, and on
            # a GPU a conditional reads its predicate back to the host before it can pick a branch.
            agent, (a_loss, values) = actor_step(agent)
        else:
            # Under a named seed axis the branch runs for every seed when any is due. That is exact because all
            # seeds of a sweep share num_updates (it starts at 0 and grows with env_steps, the same in every
            # seed); training.offpolicy.check_seeds_in_step asserts it wherever a state enters a sweep. A
            # per-seed select instead would add a kernel per parameter leaf to every update (30 more of 441 for
            # 8 vmapped TD3 seeds in the CPU build's HLO), a real cost where the update is launch-bound (a GPU
            # at batch 64).
            agent, (a_loss, values) = jax.lax.cond(ops.any_across(do_actor, seed_axis), actor_step, skip, agent)
        actor_updated = do_actor.astype(jnp.float32)
        metrics: Metrics = dict(critic_loss=metric(c_loss), q_mean=metric(jnp.mean(qs[0])),
                                actor_loss=metric(a_loss, actor_updated))
        metrics.update({name: metric(values[name], actor_updated) for name in spec.actor_metrics})
        # Priorities for a prioritised buffer: the first critic's absolute TD error.
        return agent, metrics, jnp.abs(td_errors[0])

    return update


def gaussian_act(networks: Networks):
    """The family's ``act``: mu(s), or clip(mu(s) + noise_std eps, -1, 1) with eps ~ N(0, I) drawn from ``key``
    (Gaussian exploration: DDPG Alg. 3 line 8, SPG's lambda of Alg. 5 line 4)."""

    def act(agent: AgentState, obs: jax.Array, key: jax.Array | None = None, noise_std=None):
        action = networks.actor_apply(agent.actor_params, obs)
        if key is not None:
            action = jnp.clip(action + noise_std * jax.random.normal(key, action.shape), -1, 1)
        return action, {}

    return act


def make_agent(config: TrainConfig, env, seed_axis: str | None = None) -> Agent:
    """``config.algo`` (one of the deterministic actor-critic family) as an ``Agent`` for ``env`` (a VecEnv)."""
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    update = make_update(make_spec(config, networks), networks, seed_axis)

    def init(key: jax.Array, hparams) -> AgentState:
        return init_agent(key, networks, hparams.actor_lr, hparams.critic_lr)

    return Agent(init=init, act=gaussian_act(networks), update=update, networks=networks,
                 learning_rates={"actor_lr": "actor_opt_state", "critic_lr": "critic_opt_state"})
