"""The compiled training loop: vmap-over-seeds equivalence, determinism, no retracing, no key reuse."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax import make_train, resolve

SMALL = dict(env="inverted_pendulum", steps=600, eval_every=200, warmup_steps=200, batch_size=32,
             actor_hidden=(32, 32), critic_hidden=(32, 32), episode_length=100, final_eval_episodes=2)


def _setup(algo="td3", **kw):
    config, hparams = resolve({**SMALL, "algo": algo, **kw})
    return make_train(config), config, hparams


def _run_single(trainer, config, hparams, seed):
    state = jax.jit(trainer.init)(jax.random.key(seed), hparams)
    chunk = jax.jit(trainer.chunk)
    metrics = []
    for _ in range(config.num_chunks):
        state, m = chunk(state)
        metrics.append(m)
    return state, metrics


@functools.lru_cache(maxsize=None)
def _vmap_setup():
    return _setup(num_envs=2, updates_per_step=0.5)


@functools.lru_cache(maxsize=None)
def _alone(seed):
    """Seed ``seed`` trained on its own, once for both cases below (one worker runs a test file: pyproject.toml)."""
    return _run_single(*_vmap_setup(), seed)


@pytest.mark.parametrize("seed_axis", [None, "seed"])
def test_vmap_over_seeds_equals_each_seed_alone(seed_axis):
    # With the axis named, the loop's branches stay branches (ops.any_across); without, they become selects.
    trainer, config, hparams = _vmap_setup()
    vtrainer = make_train(config, seed_axis=seed_axis)
    seeds = [3, 4, 5]
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
    state = jax.jit(jax.vmap(vtrainer.init, in_axes=(0, None)))(keys, hparams)
    chunk = jax.jit(jax.vmap(vtrainer.chunk, axis_name=seed_axis))
    vmetrics = []
    for _ in range(config.num_chunks):
        state, m = chunk(state)
        vmetrics.append(m)
    for i, seed in enumerate(seeds):
        alone, metrics = _alone(seed)
        # Tolerance, not bitwise: XLA may fuse and vectorise a batched program differently from the
        # unbatched one, so float32 results can differ in the last bits; anything systematic would be far larger.
        jax.tree.map(lambda v, a: np.testing.assert_allclose(v[i], a, rtol=1e-4, atol=1e-5),
                     state.agent.actor_params, alone.agent.actor_params)
        for vm, m in zip(vmetrics, metrics):
            np.testing.assert_allclose(vm.test_return[i], m.test_return, rtol=1e-4, atol=1e-3)
            np.testing.assert_allclose(vm.agent["critic_loss"][i], m.agent["critic_loss"], rtol=1e-3, atol=1e-5)
        assert int(state.env_steps[i]) == int(alone.env_steps) == config.steps
    # Different seeds learn different things.
    assert not np.allclose(state.agent.actor_params["params"]["Dense_0"]["kernel"][0],
                           state.agent.actor_params["params"]["Dense_0"]["kernel"][1])


# DDPG at 400 steps: the program test_sweep_of_per_member_hyperparameters_equals_each_member_alone runs alone, so
# that the second test loads it from the session's compilation cache (tests/conftest.py) instead of compiling it.
@pytest.mark.parametrize("algo, extra", [("ddpg", {"steps": 400}), ("spg", {"per": True})])
def test_deterministic(algo, extra):
    trainer, config, hparams = _setup(algo, **extra)
    a, ma = _run_single(trainer, config, hparams, 0)
    b, mb = _run_single(trainer, config, hparams, 0)
    jax.tree.map(lambda x, y: np.testing.assert_array_equal(x, y), a.agent, b.agent)
    jax.tree.map(lambda x, y: np.testing.assert_array_equal(x, y), ma, mb)


def test_chunk_compiles_once():
    trainer, config, hparams = _setup(steps=800)
    traces = []

    def counted(state):
        traces.append(1)
        return trainer.chunk(state)

    chunk = jax.jit(counted, donate_argnums=0)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    for _ in range(config.num_chunks):
        state, _ = chunk(state)
    assert config.num_chunks == 4
    assert len(traces) == 1


@pytest.mark.parametrize("algo, extra", [("td3", {}), ("spgr-td3", {"per": True, "search": "chunked"})])
def test_no_key_reuse(algo, extra):
    trainer, config, hparams = _setup(algo, steps=400, **extra)
    with jax.debug_key_reuse(True):
        state = jax.jit(trainer.init)(jax.random.key(0), hparams)
        # The checker runs on the traced program, inside scans and branches too: a jitted chunk is checked whole
        # (an un-jitted one, run op by op outside its scan, cost a minute more and checked nothing more).
        state, _ = jax.jit(trainer.chunk)(state)
        jax.jit(trainer.final_eval)(state)


def test_warmup_then_updates_and_delay():
    trainer, config, hparams = _setup("td3", steps=400, warmup_steps=200, eval_every=200)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk)
    state, m = chunk(state)
    # The first chunk is warm-up but for its last iteration: updates start in the iteration whose env_steps
    # reaches warmup_steps (200), so the chunk ends with exactly one update.
    assert int(state.agent.num_updates) == 1 and float(m.agent["critic_loss"]) > 0
    assert config.total_updates == 201
    state, m = chunk(state)
    assert int(state.agent.num_updates) == 201
    # TD3: the actor's optimiser took one step per two critic updates.
    assert int(state.agent.actor_opt_state.inner_state[0].count) == 100
    assert int(state.agent.critic_opt_state.inner_state[0].count) == 201


class _NanAfterEnd:
    """Reward 1 for three steps, then done; any step after that gives a nan reward (a broken env past its end)."""

    observation_size = 1
    action_size = 1

    def _state(self, t, reward, done):
        from brax.envs.base import State

        return State(pipeline_state=None, obs=jnp.zeros((1,)), reward=jnp.float32(reward), done=jnp.float32(done),
                     metrics={}, info={"t": jnp.int32(t)})

    def reset(self, key):
        return self._state(0, 0.0, 0.0)

    def step(self, state, action):
        t = state.info["t"] + 1
        return self._state(t, jnp.where(t <= 3, 1.0, jnp.nan), t >= 3)


def test_evaluation_ignores_steps_after_the_episode_ended():
    from spgjax.envs import VecEnv

    config, hparams = resolve({**SMALL, "algo": "ddpg", "episode_length": 10})
    trainer = make_train(config, env=VecEnv(_NanAfterEnd(), config.episode_length))
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    result = jax.jit(trainer.evaluate, static_argnums=2)(state.agent, jax.random.key(1), 2)
    np.testing.assert_array_equal(result.returns, [3.0, 3.0])


def test_seeds_of_a_sweep_must_share_their_step():
    """The named-axis branches (warm-up, TD3's delay) are exact only while every seed is at the same step."""
    from spgjax.training.base import check_seeds_in_step

    check_seeds_in_step(np.array([400, 400]), np.array([201, 201]))
    with pytest.raises(ValueError, match="num_updates.*201, 202"):
        check_seeds_in_step(np.array([400, 400]), np.array([201, 202]))
    with pytest.raises(ValueError, match="env_steps"):
        check_seeds_in_step(np.array([400, 600]), np.array([201, 201]))


def test_exploration_noise_follows_its_schedule():
    """--expl-noise-end: the collection noise falls linearly after the warm-up; at 0 the stored actions are
    mu(s) itself (the actor barely moves at a learning rate of 1e-12)."""
    trainer, config, hparams = _setup("ddpg", steps=600, eval_every=600, warmup_steps=200, expl_noise=0.5,
                                      expl_noise_end=0.0, expl_decay_steps=200.0, actor_lr=1e-12)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    state, _ = jax.jit(trainer.chunk)(state)
    data = state.replay.data
    gap = np.abs(np.asarray(data.action) - np.asarray(trainer.networks.actor_apply(state.agent.actor_params,
                                                                                    data.obs)))
    gap = gap.max(axis=-1)
    # Slot t holds the action of env step t + 1: t + 1 - 200 steps after the warm-up, noise 0.5 (1 - (t - 199) / 200).
    # Mean |noise| is 0.8 std (less where clipped): about 0.35 at std 0.44 (slots 210-250), about 0.05 at std
    # 0.06 (slots 350-400, falling to 0); a constant noise would give the same in both.
    assert gap[210:250].mean() > 0.2
    assert gap[350:400].mean() < 0.3 * gap[210:250].mean()
    np.testing.assert_allclose(gap[400:], 0.0, atol=1e-5)  # after it: mu(s) exactly


def test_sweep_of_per_member_hyperparameters_equals_each_member_alone():
    """sharding.sweep_functions with one HParams per member (a grid of traced values in one program): member i
    trains as a sweep of hparams[i] alone, from the key of seeds[i]."""
    import dataclasses

    from spgjax.sharding import sweep_functions

    trainer, config, hparams = _setup(algo="ddpg", steps=400)
    vtrainer = make_train(config, seed_axis="seed")
    grid = [dataclasses.replace(hparams, gamma=0.9, actor_lr=1e-3), dataclasses.replace(hparams, gamma=0.5)]
    sweep = sweep_functions(vtrainer, grid, [7, 7], None, "seed")
    state = sweep.init()
    assert np.allclose(np.asarray(state.hparams.gamma), [0.9, 0.5])
    for _ in range(config.num_chunks):
        state, _ = sweep.chunk(state)
    for i, hp in enumerate(grid):
        alone, _ = _run_single(trainer, config, hp, 7)
        jax.tree.map(lambda v, a: np.testing.assert_allclose(v[i], a, rtol=1e-4, atol=1e-5),
                     state.agent.critic_params, alone.agent.critic_params)
    # The same key, other hyperparameters: the two members learn different critics.
    assert not np.allclose(state.agent.critic_params["params"]["Dense_0"]["kernel"][0],
                           state.agent.critic_params["params"]["Dense_0"]["kernel"][1])
