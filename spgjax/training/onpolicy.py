"""The on-policy training loop (PPO, issue 20), as a factory of pure functions beside ``training.offpolicy``.

``make_train(config, settings, env=None)`` returns an ``OnPolicyTrainer`` with the off-policy Trainer's
functions: ``init(key, hyper)``, ``chunk(state)`` (``config.eval_every`` env steps, then an in-jit evaluation),
``evaluate`` (shared with the off-policy loop: training.evaluation) and ``final_eval``, pure and un-jitted, so
``jax.jit(jax.vmap(trainer.chunk))`` runs seeds as one program. One iteration is

    [unroll_length steps of num_envs envs (lax.scan) -> GAE -> epochs x minibatches of PPO's update]

and a chunk is a lax.scan of iterations. Not yet wired to the CLI, the runner and its checkpoints: that is
the next step of issue 20 (``config`` supplies the run's shared fields: env, num_envs, steps, eval_every,
episode_length, eval_episodes, final_eval_episodes; ``settings`` PPO's static ones).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax.agents.ppo import PPO, PPOHyper, PPOState, Rollout, make_ppo
from spgjax.config import TrainConfig
from spgjax.envs import VecEnv, VecEnvState, make_env
from spgjax.training.evaluation import EvalResult, make_evaluate


@dataclasses.dataclass(frozen=True)
class PPOSettings:
    """PPO's static settings. Defaults: Brax's published PPO for its locomotion envs (unroll 5 of 2048 envs
    there; num_envs is the run's --num-envs)."""

    unroll_length: int = 5
    """Steps of every env in one rollout; a rollout is num_envs x unroll_length transitions."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 32
    """Minibatches per pass; num_envs x unroll_length must be a multiple of it."""
    policy_hidden: tuple[int, ...] = (32, 32, 32, 32)
    value_hidden: tuple[int, ...] = (256, 256, 256, 256, 256)
    value_clip: bool = False
    """Clip the value loss around the rollout's values at the surrogate's epsilon (baselines' ppo2)."""
    normalize_obs: bool = True
    """Running observation normalisation, its statistics kept in the state."""
    anneal_lr: bool = True
    """The learning rate falls linearly to 0 over the run (CleanRL's default)."""


@struct.dataclass
class OnPolicyState:
    """The whole state of one seed's on-policy run (no replay: each rollout is used and dropped)."""

    agent: PPOState
    env: VecEnvState
    hyper: PPOHyper  # float32 leaves (traced)
    key: jax.Array
    env_steps: jax.Array  # int32


@struct.dataclass
class OnPolicyMetrics:
    env_steps: jax.Array
    test_return: jax.Array
    test_cost: jax.Array
    train_return: jax.Array  # mean return of the training episodes that ended in this chunk (nan if none)
    train_cost: jax.Array
    episodes: jax.Array
    agent: dict  # the update's metrics, mean over the chunk's iterations


class OnPolicyTrainer(NamedTuple):
    init: Callable[[jax.Array, PPOHyper], OnPolicyState]
    chunk: Callable[[OnPolicyState], tuple[OnPolicyState, OnPolicyMetrics]]
    evaluate: Callable[[PPOState, jax.Array, int], EvalResult]
    final_eval: Callable[[OnPolicyState], EvalResult]
    env: VecEnv
    ppo: PPO
    chunk_steps: int


def make_train(config: TrainConfig, settings: PPOSettings = PPOSettings(), env: VecEnv | None = None,
               seed_axis: str | None = None) -> OnPolicyTrainer:
    env = env if env is not None else make_env(config.env, config.backend, config.episode_length)
    n_envs, unroll = config.num_envs, settings.unroll_length
    rollout_steps = n_envs * unroll
    if config.eval_every % rollout_steps:
        raise ValueError(f"eval_every {config.eval_every} is not a multiple of a rollout's num_envs x unroll_length "
                         f"= {rollout_steps} env steps")
    iterations = config.eval_every // rollout_steps
    ppo = make_ppo(env.obs_size, env.action_size, settings.policy_hidden, settings.value_hidden, settings.epochs,
                   settings.minibatches, settings.value_clip, settings.normalize_obs)
    evaluate = make_evaluate(env, config.episode_length, lambda agent, obs: ppo.act(agent, obs))

    def init(key: jax.Array, hyper: PPOHyper) -> OnPolicyState:
        agent_key, env_key, run_key = jax.random.split(key, 3)
        hyper = PPOHyper(*(jnp.asarray(v, jnp.float32) for v in hyper))
        return OnPolicyState(agent=ppo.init(agent_key, hyper), env=env.reset(env_key, n_envs), hyper=hyper,
                             key=run_key, env_steps=jnp.int32(0))

    def collect(agent: PPOState, env_state: VecEnvState, key: jax.Array):
        """``unroll_length`` steps of every env under the current policy: the Rollout and the ended episodes."""

        def step(env_state, step_key):
            act_key, env_key = jax.random.split(step_key)
            obs = env_state.core.obs
            action, log_prob, value = ppo.sample(agent, obs, act_key)
            # The env receives the clipped action; the rollout keeps the Gaussian sample (its log-probability).
            env_state, result = env.step(env_state, jnp.clip(action, -1.0, 1.0), env_key, seed_axis)
            out = dict(obs=obs, action=action, log_prob=log_prob, value=value, next_obs=result.next_obs,
                       reward=result.reward, terminated=result.terminated, truncated=result.truncated,
                       ended=result.ended, episode_return=result.episode_return, episode_cost=result.episode_cost)
            return env_state, out

        env_state, out = jax.lax.scan(step, env_state, jax.random.split(key, unroll))
        # V(s'_t) of every step's true next state in one batched pass, under the statistics that collected it.
        next_value = ppo.value(agent, out["next_obs"].reshape(rollout_steps, -1)).reshape(unroll, n_envs)
        rollout = Rollout(obs=out["obs"], action=out["action"], log_prob=out["log_prob"], value=out["value"],
                          next_value=next_value, reward=out["reward"], terminated=out["terminated"],
                          truncated=out["truncated"])
        ended = dict(ended=jnp.sum(out["ended"]), ended_return=jnp.sum(out["ended"] * out["episode_return"]),
                     ended_cost=jnp.sum(out["ended"] * out["episode_cost"]))
        return env_state, rollout, ended

    def iteration(state: OnPolicyState, _):
        key, collect_key, learn_key = jax.random.split(state.key, 3)
        env_state, rollout, ended = collect(state.agent, state.env, collect_key)
        agent = state.agent
        if settings.anneal_lr:
            fraction = 1.0 - state.env_steps.astype(jnp.float32) / config.steps
            hyperparams = {**agent.opt_state.hyperparams, "learning_rate": state.hyper.learning_rate * fraction}
            agent = agent.replace(opt_state=agent.opt_state._replace(hyperparams=hyperparams))
        agent, metrics = ppo.learn(agent, rollout, state.hyper, learn_key)
        state = state.replace(agent=agent, env=env_state, key=key, env_steps=state.env_steps + rollout_steps)
        return state, dict(metrics=metrics, **ended)

    def chunk(state: OnPolicyState) -> tuple[OnPolicyState, OnPolicyMetrics]:
        state, out = jax.lax.scan(iteration, state, None, length=iterations)
        eval_key, run_key = jax.random.split(state.key)
        state = state.replace(key=run_key)
        test = evaluate(state.agent, eval_key, config.eval_episodes)
        episodes = jnp.sum(out["ended"])
        per_episode = lambda total: jnp.where(episodes > 0, total / jnp.maximum(episodes, 1), jnp.nan)  # noqa: E731
        return state, OnPolicyMetrics(
            env_steps=state.env_steps, test_return=test.mean, test_cost=test.cost_mean,
            train_return=per_episode(jnp.sum(out["ended_return"])), train_cost=per_episode(jnp.sum(out["ended_cost"])),
            episodes=episodes, agent=jax.tree.map(jnp.mean, out["metrics"]))

    def final_eval(state: OnPolicyState) -> EvalResult:
        return evaluate(state.agent, jax.random.fold_in(state.key, 0x5EED), config.final_eval_episodes)

    return OnPolicyTrainer(init=init, chunk=chunk, evaluate=evaluate, final_eval=final_eval, env=env, ppo=ppo,
                           chunk_steps=config.eval_every)
