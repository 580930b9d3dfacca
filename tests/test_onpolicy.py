"""The on-policy loop (spgjax/training/onpolicy.py) on probe envs: PPO learns a bandit and the values of a
two-step probe and of an endless one (which only the time limit ends), and the loop is deterministic and the
same vmapped over seeds as seed by seed; PPO-Lag learns a cost value and keeps a costly action down under a
budget, its multiplier rising only when the episodes exceed it."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax.config import HParams, TrainConfig
from spgjax.envs import VecEnv
from spgjax.envs.probes import ActionReward, CostCountdown, CostlyAction, Endless, TwoStep
from spgjax import make_train

SMALL = dict(algo="ppo", unroll_length=4, unrolls_per_update=1, ppo_epochs=4, ppo_minibatches=4, actor_hidden=(16,),
             critic_hidden=(32,), anneal_lr=False)
# PPO's own defaults where the probes need no other (HParams' are the off-policy family's).
PPO_HP = HParams(actor_lr=3e-3, critic_lr=3e-3, gamma=0.99, max_grad_norm=0.5)


def train(probe, chunks, episode_length=10, hyper=PPO_HP, seed=0):
    config = TrainConfig(**SMALL, num_envs=16, eval_every=16 * 4 * 10, steps=16 * 4 * 10 * chunks,
                         episode_length=episode_length, eval_episodes=2, final_eval_episodes=2)
    trainer = make_train(config, env=VecEnv(probe, episode_length))
    state = jax.jit(trainer.init)(jax.random.key(seed), hyper)
    chunk = jax.jit(trainer.chunk)
    for _ in range(chunks):
        state, metrics = chunk(state)
    return trainer, state, metrics


def test_ppo_learns_the_bandit_probe():
    trainer, state, metrics = train(ActionReward(), chunks=10)
    greedy = trainer.agent.act(state.agent, jnp.zeros((1, 1)))
    assert float(greedy[0, 0]) == pytest.approx(ActionReward.best_action, abs=0.05)
    assert float(metrics.test_return) == pytest.approx(1.0, abs=0.01)
    assert int(state.env_steps) == 6400 and float(metrics.episodes) == 640  # one-step episodes
    assert {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"} <= set(metrics.agent)


def test_values_of_the_two_step_probe_and_through_the_time_limit():
    gamma = 0.9
    hyper = dataclasses.replace(PPO_HP, gamma=gamma)
    # TwoStep: V(0) = gamma, V(1) = 1 (reward only at the end, bootstrapped across the first step).
    trainer, state, _ = train(TwoStep(), chunks=10, hyper=hyper)
    values = trainer.agent.value(state.agent, jnp.array([[0.0], [1.0]]))
    np.testing.assert_allclose(values, [gamma, 1.0], atol=0.05)
    # Endless: reward 1 every step and only the 10-step time limit ends an episode. GAE bootstraps through the
    # limit from V(s'), so V = 1 / (1 - gamma) = 10; read as an end it would be a blend of 1 ... 10 (mean 6.1).
    trainer, state, _ = train(Endless(), chunks=15, hyper=hyper)
    assert float(trainer.agent.value(state.agent, jnp.zeros((1, 1)))[0]) == pytest.approx(1 / (1 - gamma), rel=0.05)


def test_deterministic_and_vmap_over_seeds_equals_each_seed():
    config = TrainConfig(**SMALL, num_envs=8, eval_every=8 * 4 * 2, steps=8 * 4 * 4, episode_length=10, eval_episodes=2)
    trainer = make_train(config, env=VecEnv(TwoStep(), 10))
    hyper = HParams()
    keys = jax.random.split(jax.random.key(3), 2)
    run = jax.jit(lambda key: trainer.chunk(trainer.chunk(trainer.init(key, hyper))[0]))
    alone = [run(key) for key in keys]
    again = run(keys[0])
    for a, b in zip(jax.tree.leaves(alone[0]), jax.tree.leaves(again)):
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(a, b)
    together = jax.jit(jax.vmap(run))(keys)
    for i in range(2):
        # The state (parameters, optimiser, statistics, envs, keys) to float32 rounding of the vmapped program's
        # reductions; the metrics too, but the surrogate loss averages normalised advantages to about 1e-5, so
        # there the rounding of a near-cancelling mean (about 1e-6 absolute) is what remains.
        for part, atol in ((0, 1e-6), (1, 1e-5)):
            member = jax.tree.map(lambda x: x[i], together[part])
            for a, b in zip(jax.tree.leaves(alone[i][part]), jax.tree.leaves(member)):
                if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
                    a, b = jax.random.key_data(a), jax.random.key_data(b)
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=atol)


def test_rollout_must_divide_the_chunk():
    config = TrainConfig(**SMALL, num_envs=8, eval_every=100, steps=200, episode_length=10)
    with pytest.raises(ValueError, match="not a multiple of a rollout"):
        make_train(config, env=VecEnv(TwoStep(), 10))


def lag_train(probe, chunks, hyper, episode_length=10, seed=0):
    """PPO-Lag on ``probe``: the trainer, the final state and every chunk's metrics."""
    config = TrainConfig(**{**SMALL, "algo": "ppo-lag"}, num_envs=16, eval_every=16 * 4 * 10,
                         steps=16 * 4 * 10 * chunks, episode_length=episode_length, eval_episodes=2)
    trainer = make_train(config, env=VecEnv(probe, episode_length))
    state = jax.jit(trainer.init)(jax.random.key(seed), hyper)
    chunk = jax.jit(trainer.chunk)
    history = []
    for _ in range(chunks):
        state, metrics = chunk(state)
        history.append(metrics)
    return trainer, state, history


def test_ppo_lag_cost_value_is_the_analytic_one():
    # CostCountdown: cost 1 at each of 4 steps, so V^c(t / 4) = sum_{k < 4 - t} gamma_c^k (obs 0: 3.44 at 0.9).
    hyper = dataclasses.replace(PPO_HP, cost_gamma=0.9, cost_critic_lr=3e-3)
    trainer, state, history = lag_train(CostCountdown(), chunks=8, hyper=hyper)
    obs = jnp.array([[0.0], [0.25], [0.5], [0.75]])
    np.testing.assert_allclose(trainer.agent.cost_value(state.agent, obs), CostCountdown.qc(obs, None, 0.9),
                               rtol=0.05)
    # Every episode costs 4, below the limit of 25: lambda falls from its start to 0 and stays there.
    assert float(state.agent.multiplier.value) == 0.0
    assert float(history[-1].agent["rollout_episode_cost"]) == 4.0


@pytest.mark.parametrize("limit, rises", [(0.1, True), (2.0, False)])
def test_ppo_lag_keeps_the_costly_action_down_and_lambda_follows_the_cost(limit, rises):
    """CostlyAction: reward a, cost 1 where a > 0. lambda starts at 3, where the cost outweighs the reward at a = 0
    (the reward advantages are normalised, so its weight is about 1 / std(a) = 1.6 against lambda's on the cost's
    jump). With the budget 0.1 below the cost of the unconstrained policy (a = 1, cost 1 per episode), lambda
    first rises and the policy keeps a at or below 0; with a budget of 2 no episode exceeds it, lambda falls to 0
    and PPO-Lag is PPO (a -> 1). (From lambda 0 the policy first runs past the clip at 1, where every sample costs
    1: the cost advantages are then 0 and no lambda brings it back, a known trap of a penalty on a step cost.)"""
    hyper = dataclasses.replace(PPO_HP, cost_limit=limit, lambda_init=3.0, lambda_lr=0.05)
    trainer, state, history = lag_train(CostlyAction(), chunks=12, hyper=hyper)
    greedy = float(trainer.agent.act(state.agent, jnp.zeros((1, 1)))[0, 0])
    lambdas = [float(m.agent["lambda"]) for m in history]
    if rises:
        assert lambdas[0] > 3.0 and greedy <= 0.05, (lambdas, greedy)
        assert float(history[-1].train_cost) < 0.25  # the unconstrained policy: 1
    else:
        assert lambdas[0] < 3.0 and float(state.agent.multiplier.value) == 0.0 and greedy > 0.9, (lambdas, greedy)
