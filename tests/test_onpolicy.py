"""The on-policy loop (spgjax/training/onpolicy.py) on probe envs: PPO learns a bandit and the values of a
two-step probe and of an endless one (which only the time limit ends), and the loop is deterministic and the
same vmapped over seeds as seed by seed."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax.agents.ppo import PPOHyper
from spgjax.config import TrainConfig
from spgjax.envs import VecEnv
from spgjax.envs.probes import ActionReward, Endless, TwoStep
from spgjax.training.onpolicy import PPOSettings, make_train

SMALL = PPOSettings(unroll_length=4, epochs=4, minibatches=4, policy_hidden=(16,), value_hidden=(32,),
                    anneal_lr=False)


def train(probe, chunks, episode_length=10, hyper=PPOHyper(learning_rate=3e-3), settings=SMALL, seed=0):
    config = dataclasses.replace(TrainConfig(), num_envs=16, eval_every=16 * 4 * 10, steps=16 * 4 * 10 * chunks,
                                 episode_length=episode_length, eval_episodes=2, final_eval_episodes=2)
    trainer = make_train(config, settings, env=VecEnv(probe, episode_length))
    state = jax.jit(trainer.init)(jax.random.key(seed), hyper)
    chunk = jax.jit(trainer.chunk)
    for _ in range(chunks):
        state, metrics = chunk(state)
    return trainer, state, metrics


def test_ppo_learns_the_bandit_probe():
    trainer, state, metrics = train(ActionReward(), chunks=10)
    greedy = trainer.ppo.act(state.agent, jnp.zeros((1, 1)))
    assert float(greedy[0, 0]) == pytest.approx(ActionReward.best_action, abs=0.05)
    assert float(metrics.test_return) == pytest.approx(1.0, abs=0.01)
    assert int(state.env_steps) == 6400 and float(metrics.episodes) == 640  # one-step episodes
    assert {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"} <= set(metrics.agent)


def test_values_of_the_two_step_probe_and_through_the_time_limit():
    gamma = 0.9
    hyper = PPOHyper(learning_rate=3e-3, gamma=gamma)
    # TwoStep: V(0) = gamma, V(1) = 1 (reward only at the end, bootstrapped across the first step).
    trainer, state, _ = train(TwoStep(), chunks=10, hyper=hyper)
    values = trainer.ppo.value(state.agent, jnp.array([[0.0], [1.0]]))
    np.testing.assert_allclose(values, [gamma, 1.0], atol=0.05)
    # Endless: reward 1 every step and only the 10-step time limit ends an episode. GAE bootstraps through the
    # limit from V(s'), so V = 1 / (1 - gamma) = 10; read as an end it would be a blend of 1 ... 10 (mean 6.1).
    trainer, state, _ = train(Endless(), chunks=15, hyper=hyper)
    assert float(trainer.ppo.value(state.agent, jnp.zeros((1, 1)))[0]) == pytest.approx(1 / (1 - gamma), rel=0.05)


def test_deterministic_and_vmap_over_seeds_equals_each_seed():
    config = dataclasses.replace(TrainConfig(), num_envs=8, eval_every=8 * 4 * 2, steps=8 * 4 * 4, episode_length=10,
                                 eval_episodes=2)
    trainer = make_train(config, SMALL, env=VecEnv(TwoStep(), 10))
    hyper = PPOHyper()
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
    config = dataclasses.replace(TrainConfig(), num_envs=8, eval_every=100, steps=200, episode_length=10)
    with pytest.raises(ValueError, match="not a multiple of a rollout"):
        make_train(config, SMALL, env=VecEnv(TwoStep(), 10))
