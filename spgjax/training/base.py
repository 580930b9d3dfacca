"""What every training loop returns and what the host loop does with any of them: the ``Trainer`` contract, the
traced hyperparameters' form, and the checks and changes applied to a state between chunks.

A loop module (``training.offpolicy``, ``training.onpolicy``) provides ``make_trainer(config, env, agent,
seed_axis)``; ``spgjax.build.make_train`` builds the env and the agent and calls the loop its algorithm names.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from spgjax.agents.base import Agent, with_learning_rates
from spgjax.config import HParams
from spgjax.envs import VecEnv
from spgjax.replay import ReplayBuffer
from spgjax.training.evaluation import EvalResult
from spgjax.training.metrics import ChunkMetrics


class Trainer(NamedTuple):
    """One seed's run as pure functions (the caller jits and vmaps them), and what the host loop reads."""

    init: Callable[[jax.Array, Any], Any]  # (key, hparams) -> state
    chunk: Callable[[Any], tuple[Any, ChunkMetrics]]  # config.eval_every env steps
    chunk_of: Callable[[int], Callable[[Any], tuple[Any, ChunkMetrics]]]  # a chunk of n env steps
    evaluate: Callable[[Any, jax.Array, int], EvalResult]  # (actor_params, key, episodes)
    final_eval: Callable[[Any], EvalResult]
    env: VecEnv
    agent: Agent
    networks: Any  # agent.networks
    replay: ReplayBuffer | None  # None in the on-policy loop (nothing is replayed)
    chunk_steps: int  # env steps of ``chunk`` (config.eval_every)
    metric_names: Callable[[], tuple[str, ...]]  # the agent's metric names (ChunkMetrics.agent), sorted
    # The deterministic policy as the env receives it, (agent state, obs [n, O]) -> action [n, A]: what evaluate
    # runs and what an exported policy file (spgjax.policy) is loaded into; it reads only ``policy_fields``.
    policy: Callable[[Any, jax.Array], jax.Array]
    policy_fields: tuple[str, ...]  # dotted paths into the agent state (agents.base.Agent.policy_fields)
    # The log line that says what the run will hold for ``members`` seeds x cells (the replay's size, or what
    # an on-policy update learns from), printed before compiling.
    describe: Callable[[int], str]


def hparams_to_arrays(hparams: HParams) -> HParams:
    """HParams with float32 scalar leaves (the traced form carried in a training state)."""
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), hparams)


def check_seeds_in_step(env_steps, num_updates) -> None:
    """Raise ValueError unless every seed of a sweep (host arrays [seeds]) is at the same step.

    Under a named seed axis the loop's branches (warm-up, TD3's delayed actor) are taken or skipped for all
    seeds together (``ops.any_across``), which is exact because seeds initialised together advance in step:
    env_steps grows by num_envs per iteration in each, and num_updates follows from it. This checks it where a
    state enters a sweep from outside (a checkpoint, or states stacked by hand).
    """
    import numpy as np

    for name, values in (("env_steps", env_steps), ("num_updates", num_updates)):
        values = np.asarray(values).reshape(-1)
        if values.size and np.any(values != values[0]):
            raise ValueError(f"the seeds of one sweep must be at the same step, but their {name} are "
                             f"{', '.join(str(v) for v in sorted(set(values.tolist())))}; run such states apart")


def with_hparams(state, changes: dict[str, float], learning_rates: dict[str, str]) -> Any:
    """A state (vmapped or not) with traced hyperparameters changed: in ``state.hparams`` and, for the learning
    rates, in the optimiser states that carry them (optax.inject_hyperparams; ``learning_rates`` is the agent's
    map from each rate to its state field, ``Agent.learning_rates``). What --resume with --actor-lr (say)
    applies to the restored checkpoint."""
    hp = dataclasses.replace(state.hparams, **{k: jnp.full_like(getattr(state.hparams, k), v)
                                               for k, v in changes.items()})
    return state.replace(hparams=hp, agent=with_learning_rates(state.agent, learning_rates, changes))


