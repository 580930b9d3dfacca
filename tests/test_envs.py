import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax.config import BRAX_ENVS, ConfigError
from spgjax.envs import VecEnv, make_env
from spgjax.envs.probes import Countdown, Endless


def _run(env, steps, num_envs=2):
    state = env.reset(jax.random.key(0), num_envs)
    outs = []
    for i in range(steps):
        obs = state.core.obs
        state, out = env.step(state, jnp.zeros((num_envs, env.action_size)), jax.random.key(100 + i))
        outs.append((obs, out, state.core.obs))
    return outs


def test_termination_keeps_true_final_observation():
    outs = _run(VecEnv(Countdown(), episode_length=1000), 8)
    for t, (obs, out, after) in enumerate(outs):
        step_in_episode = t % 4 + 1
        np.testing.assert_allclose(out.next_obs[:, 0], step_in_episode / 4.0)
        assert np.all(out.terminated == (1.0 if step_in_episode == 4 else 0.0))
        assert np.all(out.truncated == 0.0)
        # After a termination the env has been reset: the next observation handed to the policy is the start.
        np.testing.assert_allclose(after[:, 0], 0.0 if step_in_episode == 4 else step_in_episode / 4.0)
    assert np.all(outs[3][1].episode_return == 4.0)


def test_time_limit_truncates_without_terminating():
    outs = _run(VecEnv(Endless(), episode_length=3), 7)
    truncated = [float(out.truncated[0]) for _, out, _ in outs]
    terminated = [float(out.terminated[0]) for _, out, _ in outs]
    assert truncated == [0, 0, 1, 0, 0, 1, 0]
    assert terminated == [0] * 7
    assert float(outs[2][1].episode_return[0]) == 3.0


def test_termination_at_the_time_limit_counts_as_termination():
    outs = _run(VecEnv(Countdown(), episode_length=4), 4)
    assert float(outs[3][1].terminated[0]) == 1.0 and float(outs[3][1].truncated[0]) == 0.0


def test_brax_reset_draws_fresh_random_states():
    env = make_env("hopper", "spring")
    state = jax.jit(env.reset, static_argnums=1)(jax.random.key(0), 3)
    obs = np.asarray(state.core.obs)
    assert not np.allclose(obs[0], obs[1])
    # Reset after an episode end draws a new random state, not a cached one: force ends with a 1-step limit.
    env1 = make_env("hopper", "spring", episode_length=1)
    s = jax.jit(env1.reset, static_argnums=1)(jax.random.key(0), 2)
    step = jax.jit(env1.step)  # one compilation: stepped op by op, brax's step took most of a minute
    firsts = []
    for i in range(3):
        s, out = step(s, jnp.zeros((2, env1.action_size)), jax.random.key(i + 7))
        assert np.all(out.truncated == 1.0)
        firsts.append(np.asarray(s.core.obs))
    assert not np.allclose(firsts[0], firsts[1]) and not np.allclose(firsts[1], firsts[2])


def test_swimmer_steps():
    # brax 0.14.2's fluid model calls jnp.clip(a_min=...), removed from JAX; spgjax patches it.
    env = make_env("swimmer")
    state = env.reset(jax.random.key(0), 2)
    state, out = jax.jit(env.step)(state, jnp.full((2, env.action_size), 0.5), jax.random.key(1))
    assert np.all(np.isfinite(out.next_obs)) and out.next_obs.shape == (2, env.obs_size)


def test_every_env_builds():
    for name in BRAX_ENVS:
        env = make_env(name)
        assert env.obs_size > 0 and env.action_size > 0


def test_unknown_env_and_backend():
    with pytest.raises(ConfigError, match="valid"):
        make_env("cartpole")
    with pytest.raises(ConfigError, match="generalized"):
        make_env("swimmer", "spring")


def test_pointgoal_registers_with_brax_on_import_of_spgjax_envs():
    """As the README says: ``import spgjax`` alone loads no brax (nor JAX) and registers nothing; ``import
    spgjax.envs`` registers pointgoal0/1/2, so that brax's get_environment and create (its wrappers) build them.
    A fresh process, since this one has long imported spgjax.envs."""
    from helpers import run_python

    code = [
        "import sys",
        "import spgjax",
        "assert 'brax' not in sys.modules and 'jax' not in sys.modules, 'import spgjax imported brax or jax'",
        "import spgjax.envs",
        "import brax.envs",
        "assert {'pointgoal0', 'pointgoal1', 'pointgoal2'} <= set(brax.envs._envs)",
        "env = brax.envs.get_environment('pointgoal1')",
        "assert type(env).__name__ == 'PointGoal' and env.observation_size == 60 and env.action_size == 2",
        "wrapped = brax.envs.create('pointgoal2', episode_length=10)",
        "assert wrapped.unwrapped.__class__.__name__ == 'PointGoal'",
        "print('ok')",
    ]
    done = run_python(code)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
