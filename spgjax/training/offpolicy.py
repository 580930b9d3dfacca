"""The training loop of the off-policy family, as a factory of pure functions (PureJaxRL's shape).

``make_train(config, env=None, seed_axis=None)`` returns a ``Trainer`` whose functions are pure and
un-jitted, so callers choose how to transform them: ``trainer.init(key, hparams)`` builds one seed's state
(the traced ``HParams`` go inside it), and ``jax.jit(jax.vmap(trainer.chunk))`` runs seeds (and traced
hyperparameters) as one program. One chunk is ``config.eval_every`` environment steps of

    [collect num_envs steps -> add to replay -> updates_per_iter gradient updates]   (lax.scan)

followed by an in-jit evaluation of the deterministic policy. Python only runs between chunks.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax.agents.offpolicy import AgentState, UpdateMetrics, init_agent, make_spec, make_update
from spgjax.config import HPARAM_FIELDS, RUN_LENGTH_FIELDS, HParams, TrainConfig, run_lengths, with_run_defaults
from spgjax.envs import VecEnv, VecEnvState, make_env
from spgjax.ops import any_across
from spgjax.networks import Networks, make_networks
from spgjax.replay.prioritised import prioritised_replay
from spgjax.replay import ReplayBuffer, ReplayState, Transition, uniform_replay
from spgjax.search import linear_schedule


@struct.dataclass
class TrainState:
    """The whole state of one seed's run: checkpointing it and resuming continues the run exactly."""

    agent: AgentState
    replay: ReplayState
    env: VecEnvState
    hparams: HParams  # float32 leaves (traced)
    key: jax.Array
    env_steps: jax.Array  # int32: environment steps taken (all envs together)


class ChunkMetrics(NamedTuple):
    env_steps: jax.Array
    test_return: jax.Array  # mean over config.eval_episodes test episodes
    test_cost: jax.Array  # mean over the test episodes of the summed cost indicator (0 for envs without costs)
    train_return: jax.Array  # mean return of the training episodes that ended in this chunk (nan if none)
    train_cost: jax.Array  # mean cost of the training episodes that ended in this chunk (nan if none)
    episodes: jax.Array  # training episodes ended in this chunk
    critic_loss: jax.Array
    actor_loss: jax.Array  # mean over the updates where the actor was updated (nan if none)
    q_mean: jax.Array
    improved: jax.Array  # SPG: mean fraction of rows whose search improved on mu(s) (nan for DDPG/TD3)
    actor_updates: jax.Array  # actor updates in this chunk (TD3's delay, warm-up: fewer than the critic's)
    finite: jax.Array  # 1.0 if every actor and critic parameter is finite at the chunk's end (the NaN guard)


class EvalResult(NamedTuple):
    returns: jax.Array  # [episodes]
    mean: jax.Array
    max: jax.Array
    std: jax.Array
    costs: jax.Array  # [episodes]: the cost indicator summed over each episode (zeros for envs without costs)
    cost_mean: jax.Array


class Trainer(NamedTuple):
    init: Callable[[jax.Array, Any], TrainState]  # (key, hparams) -> state
    chunk: Callable[[TrainState], tuple[TrainState, ChunkMetrics]]  # config.eval_every env steps
    chunk_of: Callable[[int], Callable[[TrainState], tuple[TrainState, ChunkMetrics]]]  # a chunk of n env steps
    evaluate: Callable[[Any, jax.Array, int], EvalResult]  # (actor_params, key, episodes)
    final_eval: Callable[[TrainState], EvalResult]
    env: VecEnv
    networks: Networks
    replay: ReplayBuffer
    chunk_steps: int  # env steps of ``chunk`` (config.eval_every)


# HParams is a plain frozen dataclass (config.py imports no JAX); registered here as a pytree so that it
# is carried, traced and vmapped inside TrainState.
jax.tree_util.register_dataclass(HParams, data_fields=[f.name for f in dataclasses.fields(HParams)], meta_fields=[])


def hparams_to_arrays(hparams: HParams) -> HParams:
    """HParams with float32 scalar leaves (the traced form carried in TrainState)."""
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


def with_hparams(state: TrainState, changes: dict[str, float]) -> TrainState:
    """A state (vmapped or not) with traced hyperparameters changed: in ``state.hparams`` and, for the learning
    rates, in the optimiser states that carry them (optax.inject_hyperparams). What --resume with
    --actor-lr (say) applies to the restored checkpoint."""
    hp = dataclasses.replace(state.hparams, **{k: jnp.full_like(getattr(state.hparams, k), v)
                                               for k, v in changes.items()})
    agent = state.agent
    for name, field in (("actor_lr", "actor_opt_state"), ("critic_lr", "critic_opt_state")):
        if name in changes:
            opt = getattr(agent, field)
            lr = jnp.full_like(opt.hyperparams["learning_rate"], changes[name])
            agent = agent.replace(**{field: opt._replace(hyperparams={**opt.hyperparams, "learning_rate": lr})})
    return state.replace(hparams=hp, agent=agent)


def traced_run_defaults(config: TrainConfig, hp: HParams) -> HParams:
    """``config.with_run_defaults`` for HParams whose leaves may be traced (an init jitted or vmapped over
    hyperparameters): a schedule length of 0 becomes the length of the run, an unset expl_noise_end the start."""
    lengths = run_lengths(config)
    changes = {name: jnp.where(getattr(hp, name) > 0, getattr(hp, name), jnp.float32(lengths[name]))
               for name in RUN_LENGTH_FIELDS if name in HPARAM_FIELDS}
    if hp.expl_noise_end is None:
        changes["expl_noise_end"] = hp.expl_noise
    return dataclasses.replace(hp, **changes)


def make_train(config: TrainConfig, env: VecEnv | None = None, seed_axis: str | None = None) -> Trainer:
    """Pure functions for one seed's run of ``config`` (any env with brax's interface can be passed).

    ``seed_axis``: when the functions run under ``jax.vmap(..., axis_name=seed_axis)`` over seeds, naming the
    axis lets the loop's branches (warm-up, TD3's delay, env resets) stay real branches instead of selects
    (``ops.any_across``); results are unchanged. Leave it None when the functions are not vmapped by name.

    Schedule lengths left at 0 (a config built by hand rather than by ``config.resolve``) follow the run, as
    ``config.with_run_defaults`` says; ``init`` fills the traced ones the same way (``traced_run_defaults``).
    """
    config = with_run_defaults(config, HParams())[0]
    env = env if env is not None else make_env(config.env, config.backend, config.episode_length)
    networks = make_networks(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    spec = make_spec(config, networks)
    update = make_update(spec, networks, seed_axis)
    if config.per:
        replay = prioritised_replay(config.replay_capacity, config.batch_size, config.per_alpha,
                                    config.per_beta_start, config.per_beta_steps)
    else:
        replay = uniform_replay(config.replay_capacity, config.batch_size)
    n_envs, action_size = config.num_envs, env.action_size

    def init(key: jax.Array, hparams: HParams) -> TrainState:
        agent_key, env_key, run_key = jax.random.split(key, 3)
        hp = traced_run_defaults(config, hparams_to_arrays(hparams))
        agent = init_agent(agent_key, networks, hp.actor_lr, hp.critic_lr)
        example = Transition(obs=jnp.zeros(env.obs_size), action=jnp.zeros(action_size), reward=jnp.float32(0),
                             next_obs=jnp.zeros(env.obs_size), terminated=jnp.float32(0))
        return TrainState(agent=agent, replay=replay.init(example), env=env.reset(env_key, n_envs), hparams=hp,
                          key=run_key, env_steps=jnp.int32(0))

    def collect_action(state: TrainState, key: jax.Array) -> jax.Array:
        random_key, noise_key = jax.random.split(key)
        obs = state.env.core.obs
        uniform = jax.random.uniform(random_key, (n_envs, action_size), minval=-1.0, maxval=1.0)
        policy = networks.actor_apply(state.agent.actor_params, obs)
        hp = state.hparams
        # Constant unless --expl-noise-end is set (the thesis' DDPG decays its noise over training, 3.1.4).
        after_warmup = jnp.maximum(state.env_steps - config.warmup_steps, 0).astype(jnp.float32)
        noise_std = linear_schedule(hp.expl_noise, hp.expl_noise_end, hp.expl_decay_steps, after_warmup)
        noisy = jnp.clip(policy + noise_std * jax.random.normal(noise_key, policy.shape), -1, 1)
        # Warm-up: uniform random actions for the first warmup_steps environment steps.
        return jnp.where(state.env_steps < config.warmup_steps, uniform, noisy)

    def gradient_updates(agent: AgentState, replay_state: ReplayState, hparams, key: jax.Array):
        def one_update(carry, update_key):
            agent, replay_state = carry
            sample_key, step_key = jax.random.split(update_key)
            batch, info = replay.sample(replay_state, sample_key)
            agent, metrics, priorities = update(agent, batch, info.weights, hparams, step_key)
            replay_state = replay.update(replay_state, info.indices, priorities)
            return (agent, replay_state), metrics

        return jax.lax.scan(one_update, (agent, replay_state), jax.random.split(key, config.updates_per_iter))

    def iteration(state: TrainState, _):
        key, action_key, env_key, update_key = jax.random.split(state.key, 4)
        action = collect_action(state, action_key)
        obs = state.env.core.obs
        env_state, step = env.step(state.env, action, env_key, seed_axis)
        replay_state = replay.add(state.replay, Transition(obs=obs, action=action, reward=step.reward,
                                                           next_obs=step.next_obs, terminated=step.terminated))
        env_steps = state.env_steps + n_envs

        def train(args):
            agent, replay_state = args
            (agent, replay_state), metrics = gradient_updates(agent, replay_state, state.hparams, update_key)
            return agent, replay_state, jax.tree.map(jnp.mean, metrics)

        def no_train(args):
            agent, replay_state = args
            zero = jnp.float32(0.0)
            return agent, replay_state, UpdateMetrics(zero, zero, zero, zero, zero)

        # No updates during warm-up; the first updates run once warmup_steps transitions are stored.
        trained = env_steps >= config.warmup_steps
        agent, replay_state, metrics = jax.lax.cond(any_across(trained, seed_axis), train, no_train,
                                                    (state.agent, replay_state))
        # Exact under any_across: env_steps starts at 0 and grows by num_envs in every seed, so all seeds leave
        # their warm-up at the same iteration. (A per-seed select here would copy the whole replay buffer.)
        ended = step.ended
        out = dict(trained=trained.astype(jnp.float32), metrics=metrics, ended=jnp.sum(ended),
                   ended_return=jnp.sum(ended * step.episode_return), ended_cost=jnp.sum(ended * step.episode_cost))
        new_state = state.replace(agent=agent, replay=replay_state, env=env_state, key=key, env_steps=env_steps)
        return new_state, out

    def evaluate(actor_params, key: jax.Array, episodes: int) -> EvalResult:
        """Deterministic policy on ``episodes`` vectorised test episodes of episode_length steps."""
        eval_state = env.reset(key, episodes)

        def body(carry, _):
            env_state, alive, total, total_cost = carry
            action = networks.actor_apply(actor_params, env_state.core.obs)
            core = jax.vmap(env.env.step)(env_state.core, action)
            # where, not alive * reward: an env stepped past its end may give nan or inf, and 0 * nan is nan.
            total = total + jnp.where(alive > 0, core.reward, 0.0)
            total_cost = total_cost + jnp.where(alive > 0, env.step_cost(core), 0.0)
            alive = alive * (1.0 - core.done)
            return (env_state.replace(core=core), alive, total, total_cost), None

        init = (eval_state, jnp.ones(episodes), jnp.zeros(episodes), jnp.zeros(episodes))
        (_, _, returns, costs), _ = jax.lax.scan(body, init, None, length=config.episode_length)
        return EvalResult(returns=returns, mean=jnp.mean(returns), max=jnp.max(returns), std=jnp.std(returns),
                          costs=costs, cost_mean=jnp.mean(costs))

    def chunk_of(env_steps: int):
        """A chunk of ``env_steps`` environment steps (a multiple of num_envs) and its evaluation: the last
        chunk of a run whose eval_every does not divide its steps is shorter."""
        if env_steps <= 0 or env_steps % n_envs:
            raise ValueError(f"a chunk of {env_steps} env steps is not a positive multiple of num_envs {n_envs}")
        return functools.partial(chunk, iterations=env_steps // n_envs)

    def chunk(state: TrainState, iterations: int = config.iters_per_chunk) -> tuple[TrainState, ChunkMetrics]:
        state, out = jax.lax.scan(iteration, state, None, length=iterations)
        eval_key, run_key = jax.random.split(state.key)
        state = state.replace(key=run_key)
        test = evaluate(state.agent.actor_params, eval_key, config.eval_episodes)
        n_trained = jnp.maximum(jnp.sum(out["trained"]), 1.0)
        m = out["metrics"]
        n_actor = jnp.maximum(jnp.sum(m.actor_updated), 1e-9)
        episodes = jnp.sum(out["ended"])
        metrics = ChunkMetrics(
            env_steps=state.env_steps, test_return=test.mean, test_cost=test.cost_mean,
            train_return=jnp.where(episodes > 0, jnp.sum(out["ended_return"]) / jnp.maximum(episodes, 1), jnp.nan),
            train_cost=jnp.where(episodes > 0, jnp.sum(out["ended_cost"]) / jnp.maximum(episodes, 1), jnp.nan),
            episodes=episodes,
            critic_loss=jnp.sum(m.critic_loss * out["trained"]) / n_trained,
            # Per-iteration metrics are means over its updates; skipped actor updates contribute 0 to the
            # sums, so these are means over the actor updates that ran.
            actor_loss=jnp.where(n_actor >= 1, jnp.sum(m.actor_loss) / n_actor, jnp.nan),
            q_mean=jnp.sum(m.q_mean * out["trained"]) / n_trained,
            improved=jnp.where(n_actor >= 1, jnp.sum(m.improved) / n_actor, jnp.nan),
            actor_updates=jnp.sum(m.actor_updated) * config.updates_per_iter,
            # One reduction over the parameters per chunk: the host checks it between chunks, so divergence is
            # caught without a sync inside the chunk.
            finite=jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in
                                      jax.tree.leaves((state.agent.actor_params, state.agent.critic_params))]))
            .astype(jnp.float32))
        return state, metrics

    def final_eval(state: TrainState) -> EvalResult:
        # A key of its own (folded from the run key, which is not advanced), so that the final evaluation
        # leaves the training state untouched.
        return evaluate(state.agent.actor_params, jax.random.fold_in(state.key, 0x5EED), config.final_eval_episodes)

    return Trainer(init=init, chunk=chunk, chunk_of=chunk_of, evaluate=evaluate, final_eval=final_eval, env=env,
                   networks=networks, replay=replay, chunk_steps=config.eval_every)
