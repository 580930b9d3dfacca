"""The training loop of the on-policy family (PPO), as a factory of pure functions beside ``training.offpolicy``.

``make_trainer(config, env, ppo, seed_axis=None)`` returns a ``Trainer`` (training.base: the off-policy loop's
contract: init, chunk, chunk_of, evaluate, final_eval, metric_names), so the runner, its checkpoints, the seed sweeps and their
sharding serve both families unchanged. One iteration is one update:

    [unrolls_per_update x (unroll_length steps of num_envs envs) (lax.scan) -> GAE -> epochs x minibatches]

and a chunk is a lax.scan of ``config.eval_every / rollout_steps`` iterations, then the evaluation both loops
share (training.evaluation). Nothing is replayed: each rollout is learnt from and dropped.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from spgjax.agents.base import OnPolicyAgent, with_learning_rates
from spgjax.agents.ppo import PPOState, Rollout
from spgjax.config import HParams, TrainConfig
from spgjax.envs import VecEnv, VecEnvState
from spgjax.training.base import Trainer, hparams_to_arrays
from spgjax.training.evaluation import EvalResult, make_evaluate
from spgjax.training.metrics import ChunkMetrics, chunk_metrics, ended_episodes, traced_metric_names


@struct.dataclass
class OnPolicyState:
    """The whole state of one seed's on-policy run: checkpointing it and resuming continues the run exactly."""

    agent: PPOState
    env: VecEnvState
    hparams: HParams  # float32 leaves (traced)
    key: jax.Array
    env_steps: jax.Array  # int32: environment steps taken (all envs together)


def make_trainer(config: TrainConfig, env: VecEnv, ppo: OnPolicyAgent, seed_axis: str | None = None) -> Trainer:
    """Pure functions for one seed's on-policy run of ``config`` on ``env`` (any env with brax's interface) with
    the agent ``ppo`` (agents.ppo.make_agent). ``seed_axis``: as in ``training.offpolicy.make_trainer`` (the env's
    resets stay a real branch under it)."""
    lagrangian = ppo.cost_value is not None  # PPO-Lag: the rollout carries costs and V^c
    n_envs, unroll, unrolls = config.num_envs, config.unroll_length, config.unrolls_per_update
    rollout_steps = config.rollout_steps
    if config.eval_every % rollout_steps:
        raise ValueError(f"eval_every {config.eval_every} is not a multiple of a rollout's {rollout_steps} env steps")
    policy = ppo.act  # (state, obs) -> clip(mu(s), -1, 1): the deterministic policy
    evaluate = make_evaluate(env, config.episode_length, policy)

    def init(key: jax.Array, hparams: HParams) -> OnPolicyState:
        agent_key, env_key, run_key = jax.random.split(key, 3)
        hp = hparams_to_arrays(hparams)
        return OnPolicyState(agent=ppo.init(agent_key, hp), env=env.reset(env_key, n_envs), hparams=hp, key=run_key,
                             env_steps=jnp.int32(0))

    def unroll_once(agent: PPOState, env_state: VecEnvState, key: jax.Array):
        """``unroll_length`` steps of every env under the current policy: the Rollout ([T, N]) and the ended
        episodes' sums."""

        def step(env_state, step_key):
            act_key, env_key = jax.random.split(step_key)
            obs = env_state.core.obs
            action, log_prob = ppo.sample(agent, obs, act_key)
            # The env receives the clipped action; the rollout keeps the Gaussian sample (its log-probability).
            env_state, result = env.step(env_state, jnp.clip(action, -1.0, 1.0), env_key, seed_axis)
            out = dict(obs=obs, action=action, log_prob=log_prob, next_obs=result.next_obs, reward=result.reward,
                       terminated=result.terminated, truncated=result.truncated, ended=result.ended,
                       episode_return=result.episode_return, episode_cost=result.episode_cost, cost=result.cost)
            return env_state, out

        env_state, out = jax.lax.scan(step, env_state, jax.random.split(key, unroll))
        # V(s_t) and V(s'_t) (s'_t the step's true next state) in one batched pass after the unroll rather than a
        # small one at every step: the same values, since the statistics that normalise them are the collecting ones.
        both = jnp.concatenate([out["obs"], out["next_obs"]]).reshape(2 * unroll * n_envs, -1)

        def values_of(value_fn):
            return value_fn(agent, both).reshape(2, unroll, n_envs)

        value, next_value = values_of(ppo.value)
        cost_side = {}
        if lagrangian:
            cost_value, next_cost_value = values_of(ppo.cost_value)
            cost_side = dict(cost=out["cost"], cost_value=cost_value, next_cost_value=next_cost_value,
                             ended=out["ended"], episode_cost=out["episode_cost"])
        rollout = Rollout(obs=out["obs"], action=out["action"], log_prob=out["log_prob"], value=value,
                          next_value=next_value, reward=out["reward"], terminated=out["terminated"],
                          truncated=out["truncated"], **cost_side)
        return env_state, rollout, ended_episodes(out["ended"], out["episode_return"], out["episode_cost"])

    def collect(agent: PPOState, env_state: VecEnvState, key: jax.Array):
        """``unrolls_per_update`` unrolls one after another, as one Rollout of [T, unrolls x N] (each unroll's
        column is a trajectory of its own, bootstrapped at its end: Brax's layout of its batch)."""

        def one(env_state, unroll_key):
            env_state, rollout, ended = unroll_once(agent, env_state, unroll_key)
            return env_state, (rollout, ended)

        env_state, (rollouts, ended) = jax.lax.scan(one, env_state, jax.random.split(key, unrolls))
        # [K, T, N, ...] -> [T, K * N, ...]
        rollout = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1).reshape((unroll, unrolls * n_envs) + x.shape[3:]),
                               rollouts)
        return env_state, rollout, jax.tree.map(jnp.sum, ended)

    def iteration(state: OnPolicyState, _):
        key, collect_key, learn_key = jax.random.split(state.key, 3)
        env_state, rollout, ended = collect(state.agent, state.env, collect_key)
        agent = state.agent
        if config.anneal_lr:  # the actor's rate falls linearly to 0 at the run's end (OmniSafe's linear_lr_decay)
            fraction = 1.0 - state.env_steps.astype(jnp.float32) / config.steps
            agent = with_learning_rates(agent, {"actor_lr": "policy_opt_state"},
                                        {"actor_lr": state.hparams.actor_lr * fraction})
        agent, metrics = ppo.learn(agent, rollout, state.hparams, learn_key)
        state = state.replace(agent=agent, env=env_state, key=key, env_steps=state.env_steps + rollout_steps)
        return state, dict(metrics=metrics, **ended)

    def chunk_of(env_steps: int):
        """A chunk of ``env_steps`` environment steps (a multiple of the rollout) and its evaluation: the last
        chunk of a run whose eval_every does not divide its steps is shorter."""
        if env_steps <= 0 or env_steps % rollout_steps:
            raise ValueError(f"a chunk of {env_steps} env steps is not a positive multiple of the rollout's "
                             f"{rollout_steps}")
        return functools.partial(chunk, iterations=env_steps // rollout_steps)

    def chunk(state: OnPolicyState, iterations: int = config.eval_every // rollout_steps
              ) -> tuple[OnPolicyState, ChunkMetrics]:
        state, out = jax.lax.scan(iteration, state, None, length=iterations)
        eval_key, run_key = jax.random.split(state.key)
        state = state.replace(key=run_key)
        test = evaluate(state.agent, eval_key, config.eval_episodes)
        return state, chunk_metrics(state.env_steps, test, out, state.agent)

    def final_eval(state: OnPolicyState) -> EvalResult:
        # A key of its own (folded from the run key, which is not advanced): the training state is left untouched.
        return evaluate(state.agent, jax.random.fold_in(state.key, 0x5EED), config.final_eval_episodes)

    def metric_names() -> tuple[str, ...]:
        def names(key):
            return iteration(init(key, HParams()), None)[1]["metrics"]

        return traced_metric_names(names, seed_axis)

    def describe(members: int) -> str:
        del members  # nothing is held per member beyond the networks
        return (f"each update learns from {rollout_steps} env steps per seed ({n_envs} envs x {unroll} steps x "
                f"{unrolls} unrolls), {config.ppo_epochs} epochs of {config.ppo_minibatches} minibatches")

    return Trainer(init=init, chunk=chunk, chunk_of=chunk_of, evaluate=evaluate, final_eval=final_eval, env=env,
                   agent=ppo, networks=None, replay=None, chunk_steps=config.eval_every,
                   metric_names=metric_names, policy=policy, policy_fields=ppo.policy_fields, describe=describe)

