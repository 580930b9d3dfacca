"""The agent protocol that the training loops call, and the pieces every agent shares.

An ``Agent`` is a few pure functions over the algorithm's own state dataclass, so a cost critic, a Lagrange
multiplier, a safety layer's parameters or a frozen source policy are fields of that state and never new
arguments of the loop:

    init(key, hparams) -> state                                     hparams: the traced HParams
    act(state, obs [n, O], key, noise_std) -> (action [n, A], metrics)
    update(state, batch, weights [B], hparams, key) -> (state, metrics, priorities [B])
    observe(state, episodes, hparams, trained) -> (state, metrics)     optional: after every vector env step
    correct(state, obs [n, O], action [n, A]) -> (action [n, A], metrics)   optional: a filter on every action

``act`` without a key is the deterministic policy (evaluation); the loop passes a key and its exploration
schedule's value when collecting. ``observe`` sees the training episodes that ended at each env step
(``EndedEpisodes``) and whether the warm-up is over: what a Lagrange multiplier, updated from the recent
episode cost, needs. ``correct``, where an agent has it, is applied by the loop to every action it executes,
in collection (the warm-up's uniform actions too) and in evaluation: what a Safety Layer is. The executed
policy is therefore ``correct(act(...))``, and ``policy_fields`` names the state fields it reads. Metrics are named dicts of ``Metric``; the loop averages each over a chunk
by its weight and writes it to metrics.csv under its own name, so a new quantity is added where it is
computed and nowhere else.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import optax
from flax import struct

from spgjax.config import HParams
from spgjax.trees import get_path, set_path

# HParams is a plain frozen dataclass (config.py imports no JAX); registered here, below every agent and loop, as
# a pytree so that it is carried, traced and vmapped inside agent and training states.
jax.tree_util.register_dataclass(HParams, data_fields=[f.name for f in dataclasses.fields(HParams)], meta_fields=[])


@struct.dataclass
class Metric:
    """One logged quantity of an update (or an action) and its weight in the chunk's mean.

    The chunk reports sum(value * weight) / sum(weight) over its updates, nan where the weights sum to 0: a
    weight of 0 marks an update where the quantity was not computed (TD3's delayed actor), so the mean is
    over the updates where it was.
    """

    value: jax.Array
    weight: jax.Array


def metric(value, weight=1.0) -> Metric:
    return Metric(value=jnp.asarray(value, jnp.float32), weight=jnp.asarray(weight, jnp.float32))


Metrics = dict[str, Metric]


class Agent(NamedTuple):
    """What a training loop needs of an algorithm (module docstring)."""

    init: Callable[[jax.Array, Any], Any]  # the state has ``num_updates`` (AgentStateProtocol)
    act: Callable[[Any, jax.Array, jax.Array, jax.Array], tuple[jax.Array, Metrics]]
    update: Callable[[Any, Any, jax.Array, Any, jax.Array], tuple[Any, Metrics, jax.Array]]
    networks: Any  # the algorithm's networks (pure functions), for tests, benchmarks and drawing
    # Traced learning rates and the state fields of the optimiser states that carry them
    # (optax.inject_hyperparams), e.g. {"actor_lr": "actor_opt_state"}: what --resume --actor-lr changes.
    learning_rates: dict[str, str]
    observe: Callable[[Any, "EndedEpisodes", Any, jax.Array], tuple[Any, Metrics]] | None = None
    correct: Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, Metrics]] | None = None
    # Dotted paths of the state fields that the deterministic policy (``act`` without a key, then ``correct``)
    # reads, and nothing else: what an exported policy file holds (spgjax.policy). tests/test_policy.py checks,
    # for every kind of agent state, that the policy is unchanged when every other field is zeroed.
    policy_fields: tuple[str, ...] = ("actor_params",)


class OnPolicyAgent(NamedTuple):
    """What the on-policy loop (training/onpolicy.py) needs of an algorithm: it collects rollouts with ``sample``,
    values them with ``value`` (and ``cost_value``) and learns from each with ``learn``.

        init(key, hparams) -> state                       the state has ``num_updates`` (AgentStateProtocol)
        sample(state, obs [N, O], key) -> (action [N, A] unclipped, log_prob [N])
        act(state, obs [N, O]) -> action [N, A]            the deterministic policy as the env receives it
        value(state, obs [N, O]) -> V(s) [N]
        cost_value: (state, obs) -> V^c(s) [N] of a Lagrangian agent, or None
        learn(state, rollout, hparams, key) -> (state, metrics)
    """

    init: Callable
    sample: Callable
    act: Callable
    value: Callable
    cost_value: Callable | None
    learn: Callable
    # As ``Agent.learning_rates``.
    learning_rates: dict
    # The state fields ``act`` reads (as ``Agent.policy_fields``): for PPO the policy and the observation statistics.
    policy_fields: tuple[str, ...] = ("policy_params", "obs_stats")


class AgentStateProtocol(Protocol):
    """What the loops and the run folder read of any agent's state (both protocols'): its gradient steps, which the
    seeds of one sweep share (``training.base.check_seeds_in_step``). Everything else is the algorithm's own."""

    num_updates: jax.Array  # int32


class ReadsThrough:
    """For a state that wraps another algorithm's state in its field ``agent`` (the Lagrangian methods, the Safety
    Layer): the reward side's fields, read through, since the runner, the tests and the drawing read these
    names on any agent state."""

    @property
    def actor_params(self):
        return self.agent.actor_params

    @property
    def critic_params(self):
        return self.agent.critic_params

    @property
    def num_updates(self):
        return self.agent.num_updates


class EndedEpisodes(NamedTuple):
    """The training episodes of one vectorised env step, [n] each: which ended, and their return and cost."""

    ended: jax.Array  # float32: 1.0 where an episode ended at this step
    episode_return: jax.Array  # valid where ended
    episode_cost: jax.Array  # the episode's summed cost indicator, valid where ended


def make_optimizer() -> optax.GradientTransformation:
    # inject_hyperparams puts the learning rate into the optimiser state, so it is traced (and vmappable).
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3)


def init_optimizer(params, learning_rate: jax.Array):
    """Adam's state for ``params`` with its (traced) learning rate set."""
    opt_state = make_optimizer().init(params)
    opt_state.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
    return opt_state


def gradient_step(loss_fn: Callable[..., tuple[jax.Array, Any]], params, opt_state, *args):
    """One Adam step on ``loss_fn(params, *args) -> (loss, aux)``: (params, opt_state, loss, aux)."""
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
    updates, opt_state = make_optimizer().update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss, aux


def with_learning_rates(agent_state, learning_rates: dict[str, str], changes: dict[str, float]):
    """``agent_state`` (vmapped or not) with the traced learning rates in ``changes`` set in the optimiser
    states that carry them (``learning_rates``: name -> the field's dotted path in the state, e.g.
    "cost_critic.opt_state"); names not in ``learning_rates`` are left to the caller."""
    for name, path in learning_rates.items():
        if name in changes:
            opt = get_path(agent_state, path)
            lr = jnp.full_like(opt.hyperparams["learning_rate"], changes[name])
            agent_state = set_path(agent_state, path, opt._replace(hyperparams={**opt.hyperparams,
                                                                                "learning_rate": lr}))
    return agent_state


def all_finite(tree) -> jax.Array:
    """1.0 if every floating leaf of ``tree`` is finite (the NaN guard, one reduction per chunk)."""
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves])).astype(jnp.float32)
