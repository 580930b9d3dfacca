"""Safe-SPG (thesis 5.4.2.1, Alg. 6): SPG whose action search also consults a low-discount cost critic.

- The reward side is SPG-OffGE's (``offpolicy.make_update``: DDPG's critic target with mu'(s'), one loop).
- The cost critic Q^c (``agents.cost_critic``, gamma_c in (0, 0.65] in the thesis) is fitted on the cost
  indicator or a constraint signal (``--cost-signal``; stage 2 of Bounded Transfer Learning uses the mean of
  the four); its target follows whenever the actor's target does.
- The search (``search.safe_spg_search``) accepts a candidate when Q(s, cand) > Q(s, best) - delta1 and the
  cost test holds (``--cost-test``); delta1 = kappa delta2 (eq. 5.10), kappa falling linearly from
  ``kappa_start`` to ``kappa_end`` over the run's updates and delta2 = safe_delta1 / kappa_start, so delta1
  starts at ``--safe-delta1``. Q and Q^c in the search are the online critics before this update's critic
  steps (as SPG's Alg. 5 runs its search before the critic's step).
- The actor objective (``--safe-objective``): dpg (eq. 5.12, DDPG's; the search then only reports), spg (the
  regression onto the safe a*, eq. 4.3) or spgr (eq. 7.1 with the safe a*).
- ``--actor-warmup-updates``: critic-only updates before the actor's first (stage 1's time for Q^c to fit).
  The reward critic trains through them too (not Q^c alone): a critic transferred from the previous level meets
  this level's data for the first time as well, and nothing is gained by holding it still.

Metrics: ``improved`` (the fraction of rows where the search accepted a candidate, so a* != mu(s)),
``cost_rejected`` (the fraction where the cost test turned down the candidate of highest Q that passed the
reward test), ``qc_astar`` (the mean Q^c(s, a*)), ``delta1``, and the cost critic's ``qc_mean`` and
``cost_critic_loss``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from spgjax import ops
from spgjax.agents.base import Agent, ReadsThrough
from spgjax.agents.cost_critic import COST_AWARE_RATES, CostCriticState, make_cost_aware
from spgjax.agents.offpolicy import AgentState, actor_outputs, spgr_loss, state_scorer
from spgjax.config import TrainConfig
from spgjax.networks import Networks
from spgjax.search import safe_spg_search, search_rounds


@struct.dataclass
class SafeSPGState(ReadsThrough):
    agent: AgentState  # SPG's state (actor, critic, targets, optimisers)
    cost_critic: CostCriticState


def safe_margins(hparams, num_updates: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(delta1, delta2) after ``num_updates`` updates: delta1 = kappa delta2 (eq. 5.10), kappa linear from
    kappa_start to kappa_end over kappa_decay_steps, delta2 = safe_delta1 / kappa_start."""
    kappa = ops.linear_schedule(hparams.kappa_start, hparams.kappa_end, hparams.kappa_decay_steps,
                            num_updates.astype(jnp.float32))
    delta2 = hparams.safe_delta1 / hparams.kappa_start
    return kappa * delta2, delta2


def batched_safe_search(networks: Networks, cost_networks: Networks, critic_params, cost_params, obs: jax.Array,
                        mu: jax.Array, stored: jax.Array, noise: jax.Array, sigma2: jax.Array, rounds: int,
                        delta1: jax.Array, delta2: jax.Array, cost_test: str, unroll: bool = False):
    """``search.safe_spg_search`` of every row of a batch (obs [B, O], mu and stored [B, A], noise [B, M, A]),
    candidates scored by Q_1 and Q^c."""

    def row(o, m, a, n):
        q, qc = state_scorer(networks.q1_apply, critic_params, o), state_scorer(cost_networks.q1_apply, cost_params, o)
        return safe_spg_search(q, qc, m, a, n, sigma2, rounds, delta1, delta2, cost_test, unroll)

    return jax.vmap(row)(obs, mu, stored, noise)


def safe_actor_loss(networks: Networks, cost_networks: Networks, config: TrainConfig):
    """The actor loss of ``offpolicy.make_update`` for Safe-SPG; ``context`` holds the cost critic's parameters
    before this update's step."""
    rounds = search_rounds(config.search, config.spg_samples, config.search_rounds)
    objective, num_samples = config.safe_objective, config.spg_samples

    def loss(actor_params, critic_params, search_critic_params, batch, hparams, num_updates, key, context):
        policy, penalty, values = actor_outputs(networks, actor_params, batch.obs, hparams)  # [B, A]
        sigma2 = ops.linear_schedule(hparams.sigma2_start, hparams.sigma2_end, hparams.sigma2_decay_steps,
                                 num_updates.astype(jnp.float32))
        delta1, delta2 = safe_margins(hparams, num_updates)
        noise = jax.random.normal(key, (policy.shape[0], num_samples, policy.shape[1]))
        found = batched_safe_search(networks, cost_networks, search_critic_params, context["cost_critic_params"],
                                    batch.obs, policy, batch.action, noise, sigma2, rounds, delta1, delta2,
                                    config.cost_test, config.search_unroll)
        target = jax.lax.stop_gradient(found.action)
        values.update(improved=jnp.mean(found.improved.astype(jnp.float32)),
                      cost_rejected=jnp.mean(found.cost_rejected.astype(jnp.float32)),
                      qc_astar=jnp.mean(found.qc_best), delta1=delta1)
        if objective == "dpg":
            return -jnp.mean(networks.q1_apply(critic_params, batch.obs, policy)) + penalty, values
        if objective == "spg":
            return ops.spg_regression_loss(policy, target) + penalty, values
        return spgr_loss(networks, critic_params, batch.obs, policy, target, hparams,
                         config.spgr_normalizer) + penalty, values

    return loss


def make_agent(config: TrainConfig, env, seed_axis: str | None = None) -> Agent:
    """Safe-SPG as an ``Agent`` for ``env`` (a ``VecEnv`` with costs)."""

    def follows(agent, metrics):
        """The cost critic's target follows when the actor's does, and at every update of the actor's warm-up."""
        rate = metrics["actor_loss"].weight
        if config.actor_warmup_updates:
            rate = jnp.maximum(rate, (agent.num_updates <= config.actor_warmup_updates).astype(jnp.float32))
        return rate

    # The search reads the cost critic before its step (the reward critic's likewise, offpolicy.make_update).
    side = make_cost_aware(config, env, seed_axis, lambda networks, cost: safe_actor_loss(networks, cost, config),
                           context=lambda state, _: dict(cost_critic_params=state.cost_critic.params),
                           follows=follows, actor_warmup=config.actor_warmup_updates,
                           actor_metrics=("improved", "cost_rejected", "qc_astar", "delta1", "saturated"))

    def init(key: jax.Array, hparams) -> SafeSPGState:
        agent, cost_critic = side.init(key, hparams)
        return SafeSPGState(agent=agent, cost_critic=cost_critic)

    return Agent(init=init, act=side.act, update=side.update, networks=side.networks, learning_rates=COST_AWARE_RATES,
                 policy_fields=("agent.actor_params",))
