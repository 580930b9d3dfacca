"""spgjax.gym: the Gymnasium face of the JAX envs (gymnasium's checker, Safety-Gymnasium's loop, equality with the
JAX env). PointGoal compiles slowly on CPU, so one single env and one vector env serve the whole module, and the
JAX references reuse their compiled functions (each compiles once: ``trace_counts``)."""

import importlib.util
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gymnasium.utils import seeding  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from spgjax import gym as sgym  # noqa: E402
from spgjax.envs import VecEnvState  # noqa: E402
from spgjax.envs.pointgoal import COST_COMPONENTS  # noqa: E402

# What the checker may say about these envs: the observation bounds are (-inf, inf), as Safety-Gymnasium's and
# gymnasium's MuJoCo envs have them, and a wrapper (SafetyToGymnasium) is always reported. Deprecation notices
# that third-party code raises inside its own files (brax, MJX, JAX) are not this module's to fix.
EXPECTED_WARNINGS = ("Box observation space minimum value is -infinity",
                     "Box observation space maximum value is infinity",
                     "is different from the unwrapped version")


# Level 0 (the goal alone): the wrappers do not depend on the layout, and its MJX step compiles in about 30 s
# against 43 s for level 1's (2-core CPU); every level has the same cost components in its info.
@pytest.fixture(scope="module")
def pointgoal():
    return sgym.make("pointgoal0", episode_length=50)


@pytest.fixture(scope="module")
def pointgoal_vec():
    return sgym.make("pointgoal0", num_envs=4, episode_length=30)


@pytest.fixture(scope="module")
def halfcheetah():
    return sgym.make("halfcheetah")


def _checked(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    def ours(w):
        return "gymnasium" in w.filename or "spgjax" in w.filename or not issubclass(w.category, DeprecationWarning)

    unexpected = [f"{w.filename}: {w.message}" for w in caught
                  if ours(w) and not any(text in str(w.message) for text in EXPECTED_WARNINGS)]
    assert not unexpected, unexpected


def test_checker_pointgoal(pointgoal):
    assert isinstance(pointgoal, gym.Env) and pointgoal.has_cost
    _checked(sgym.SafetyToGymnasium(pointgoal))
    assert pointgoal.trace_counts == {"reset": 1, "step": 1}


def test_checker_brax(halfcheetah):
    _checked(halfcheetah)
    obs, info = halfcheetah.reset(seed=0)
    out = halfcheetah.step(np.zeros(6, np.float32))
    assert len(out) == 5 and isinstance(out[1], float) and out[2] is False and out[3] is False
    assert "reward_run" in out[4] and all(isinstance(v, float) for v in out[4].values())
    assert halfcheetah.trace_counts == {"reset": 1, "step": 1}
    with pytest.raises(ValueError, match="no cost"):
        sgym.SafetyToGymnasium(halfcheetah)


def test_safety_gymnasium_loop(pointgoal):
    env = pointgoal
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert set(info) == set(COST_COMPONENTS) | {"goal_met"}
    steps, costs = 0, []
    while True:
        obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        costs.append(cost)
        assert isinstance(reward, float) and isinstance(cost, float) and env.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert (steps, terminated, truncated) == (50, False, True)
    assert set(costs) <= {0.0, 1.0}
    with pytest.raises(gym.error.ResetNeeded):
        env.step(env.action_space.sample())


def _batched(state, n):
    return VecEnvState(core=jax.tree.map(lambda x: jnp.stack([x] * n), state),
                       episode_step=jnp.zeros((n,), jnp.int32), episode_return=jnp.zeros((n,), jnp.float32),
                       episode_cost=jnp.zeros((n,), jnp.float32))


def test_steps_match_jax_env(pointgoal, pointgoal_vec):
    """The gym env's returns against spgjax's VecEnv.step (the vector env's compiled step) from the same state
    with the same actions. Equal to 1e-5: one runs the brax step unbatched and the other vmapped, which XLA may
    fuse differently (float32 rounding)."""
    env, venv = pointgoal, pointgoal_vec
    obs, _ = env.reset(seed=7)
    # The reset key comes from np_random, seeded by reset(seed=...).
    _, (ref_obs, _) = env._reset_fn(sgym.jax_key(seeding.np_random(7)[0]))
    np.testing.assert_array_equal(obs, np.asarray(ref_obs))
    venv.state, venv.key = _batched(env.state, venv.num_envs), jax.random.key(0)
    actions = np.random.default_rng(0).uniform(-1.5, 1.5, (20, 2)).astype(np.float32)
    for action in actions:
        obs, reward, cost, terminated, truncated, info = env.step(action)
        v_obs, v_reward, v_cost, v_term, v_trunc, v_info = venv.step(np.tile(action, (venv.num_envs, 1)))
        np.testing.assert_allclose(obs, v_obs[0], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(reward, v_reward[0], rtol=1e-5, atol=1e-5)
        assert cost == v_cost[0] and (terminated, truncated) == (v_term[0], v_trunc[0]) == (False, False)
        for name in COST_COMPONENTS:
            np.testing.assert_allclose(info[name], v_info[name][0], rtol=1e-5, atol=1e-5)
    assert env.trace_counts == {"reset": 1, "step": 1}


def test_vector_env(pointgoal, pointgoal_vec):
    """Shapes, the time limit and same-step autoreset, and each env's values against the single env stepped with
    the same keys (VecEnv.reset and the resets in VecEnv.step split their key over the envs)."""
    env, venv, n = pointgoal, pointgoal_vec, 4
    OBS = env.observation_space.shape[0]
    assert isinstance(venv, gym.vector.VectorEnv) and venv.num_envs == n
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert venv.observation_space.shape == (n, OBS) and venv.action_space.shape == (n, 2)
    obs, info = venv.reset(seed=3)
    assert obs.shape == (n, OBS) and obs.dtype == np.float32 and info["_cost_hazards"].all()
    reset_key, key = jax.random.split(sgym.jax_key(seeding.np_random(3)[0]))
    refs = [env._reset_fn(k)[0] for k in jax.random.split(reset_key, n)]
    np.testing.assert_allclose(obs, np.stack([np.asarray(s.obs) for s in refs]), rtol=1e-5, atol=1e-5)
    actions = np.random.default_rng(1).uniform(-1, 1, (35, n, 2)).astype(np.float32)
    for t, action in enumerate(actions, start=1):
        obs, reward, cost, terminated, truncated, info = venv.step(action)
        assert reward.shape == cost.shape == terminated.shape == truncated.shape == (n,)
        assert terminated.dtype == truncated.dtype == np.bool_
        key, sub = jax.random.split(key)
        fresh = jax.random.split(sub, n)
        for i in range(n):
            refs[i], (r_obs, r_reward, r_cost, r_done, r_info) = env._step_fn(refs[i], action[i])
            np.testing.assert_allclose(reward[i], r_reward, rtol=1e-5, atol=1e-5)
            assert cost[i] == r_cost and terminated[i] == (r_done > 0)
            np.testing.assert_allclose(info["cost_hazards"][i], r_info["cost_hazards"], rtol=1e-5, atol=1e-5)
            if terminated[i] or truncated[i]:
                np.testing.assert_allclose(info["final_obs"][i], r_obs, rtol=1e-5, atol=1e-5)
                refs[i] = env._reset_fn(fresh[i])[0]
            np.testing.assert_allclose(obs[i], refs[i].obs, rtol=1e-5, atol=1e-5)
        if t == 30:
            assert truncated.all() and not terminated.any() and info["_final_obs"].all()
            assert info["final_obs"].shape == (n, OBS) and not np.allclose(info["final_obs"], obs)
        elif not (terminated | truncated).any():
            assert "final_obs" not in info and "_final_obs" not in info
    assert venv.trace_counts == {"reset": 1, "step": 1}
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((n + 1, 2), np.float32))


def test_bad_input():
    with pytest.raises(ValueError, match="unknown env 'cartpole'; valid: .*halfcheetah.*pointgoal1"):
        sgym.make("cartpole")
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got 0"):
        sgym.make("pointgoal1", num_envs=0)
    with pytest.raises(ValueError, match="valid: None, rgb_array"):
        sgym.make("pointgoal1", render_mode="human")


def test_without_gymnasium(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "gymnasium", None)
    spec = importlib.util.spec_from_file_location("spgjax_gym_without_gymnasium", sgym.__file__)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # importing works without gymnasium
    with pytest.raises(ImportError, match=r"^spgjax.gym needs gymnasium: pip install 'spgjax\[gym\]'$"):
        module.make("pointgoal1")


def test_first_reset_and_step_say_they_compile():
    """A new user's first reset and first step each compile (PointGoal: about 20 s apiece on a 2-core CPU), and say
    so on stderr before, once per env object; in a real process, with a probe env standing in to compile fast."""
    from helpers import run_python

    code = [
        "import sys",
        "from spgjax.envs import VecEnv",
        "from spgjax.envs.probes import ConstantReward",
        "from spgjax.gym import JaxEnv, JaxVectorEnv",
        "for env in (JaxEnv(VecEnv(ConstantReward(), 5), name='probe'),",
        "            JaxVectorEnv(VecEnv(ConstantReward(), 5), 2, name='probes')):",
        "    for _ in range(2):",
        "        env.reset(seed=0); print('reset done', file=sys.stderr, flush=True)",
        "        env.step(env.action_space.sample()); print('step done', file=sys.stderr, flush=True)",
    ]
    done = run_python(code)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith(("spgjax:", "reset done", "step done"))]
    expected = []
    for name in ("probe", "probes"):
        expected += [f"spgjax: compiling {name}'s reset (about 10 s the first time) ...", "reset done",
                     f"spgjax: compiling {name}'s step (about 10 s the first time) ...", "step done",
                     "reset done", "step done"]
    assert lines == expected, done.stderr


def test_python_number_leaves_are_made_strong():
    """brax's inverted_pendulum step leaves a Python float in its state, which has no dtype: the single env's step
    failed on it (AttributeError) before ``_strong`` took jnp.asarray's dtype."""
    tree = sgym._strong({"reward": 1.0, "done": 0, "obs": jnp.ones(2, jnp.float32)})
    assert all(not leaf.weak_type for leaf in jax.tree.leaves(tree))
    assert tree["reward"].dtype == jnp.float32 and tree["obs"].dtype == jnp.float32
