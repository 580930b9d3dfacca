"""spgjax's Gymnasium v5 envs on MJX (spgjax/envs/mujoco_v5.py) against Gymnasium's own envs on CPU MuJoCo.

Each env replays STEPS one-step transitions: from a Gymnasium state (Gymnasium's set_state, then its step; spgjax's
set_state, then its step), with the same uniform random action, along Gymnasium's own trajectory (reset where it
terminates), plus a few states chosen to be unhealthy. One jitted scan per env replays them all.

Where the two differ, and why (measured on the 2-core CPU, jax 0.10.2, mujoco 4.0.1, mujoco-mjx 3.17.0, gymnasium
1.4.0, 2026-12-21; the largest error over the replayed steps):
- float32 MJX against float64 MuJoCo, one step of 4 or 5 RK4 (Euler: halfcheetah) substeps, each stage with a
  Newton solve. Positions in the observation agree to 2.4e-7 (hopper), 5.3e-7 (walker2d), 1.5e-6 (halfcheetah,
  ant) of a metre or radian; velocities to 2.9e-6, 8.8e-5, 1.7e-4 and 6.4e-5; the reward to 1.4e-6, 4.2e-6,
  1.6e-6 and 2.1e-6 (the forward reward is a position difference over dt = 0.008 or 0.05 s); ant's y velocity
  (its torso's xpos over dt) to 1.1e-5. Single ant steps replayed in float64 MJX agree to 2e-7 in velocity: the
  errors above are float32's.
- Ant's contact forces are clipped to [-1, 1] in the observation and the contact cost; the raw forces are newtons
  to tens of newtons, so the clipped ones differ only where a component is near 0: 3.1e-5 at most here, 2.5e-3
  over experiments/physics_check.py's 100 steps.
- The control cost is of the action alone: float32 rounding (1.2e-7). The healthy reward and termination agree on
  every replayed step (no replayed state lies within the errors above of a healthy range's bound).
- A contact entering its margin, or a joint its limit, during the step switches its constraint on with its
  damping force at once, so where a stage's distance lies within float32 rounding of the threshold the two
  simulators can differ by far more on that step. Compiled at XLA's -O0 (the tests' setting, conftest.py), one
  ant step of physics_check.py's 100 does, an ankle 0.021 m from the floor against its 0.02 m margin (0.30 rad/s
  of one velocity, 5e-3 rad of its angle; 1e-6 at the default -O2, which rounds differently), and none of the
  replays here. At most EDGE_STEPS steps of a replay may exceed
  LIMITS, and those stay within EDGE.
LIMITS are about 10x the largest figure measured.
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import child_env
from spgjax.config import GYMNASIUM_MJX_ENVS, ConfigError, resolve_backend
from spgjax.envs import make_env, mujoco_v5

gymnasium = pytest.importorskip("gymnasium")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEPS = 32  # one-step replays along Gymnasium's trajectory, per env
RESETS = 256  # resets whose observations are held to the reset noise's bounds
GYMNASIUM_IDS = {"hopper-v5": "Hopper-v5", "walker2d-v5": "Walker2d-v5", "halfcheetah-v5": "HalfCheetah-v5",
                 "ant-v5": "Ant-v5"}
OBS_SIZES = {"hopper-v5": 11, "walker2d-v5": 17, "halfcheetah-v5": 17, "ant-v5": 105}
# Maximum absolute errors over the replayed steps, about 10x the largest measured (the module docstring; ant's
# contact forces 2x physics_check.py's largest):
# observation positions and velocities, the reward (and its terms but the control cost), the velocities and
# positions of Gymnasium's info (a velocity limit; positions are held to qpos's), ant's clipped contact forces.
LIMITS = {
    "hopper-v5": {"qpos": 3e-6, "qvel": 3e-5, "reward": 2e-5, "velocity": 2e-5},
    "walker2d-v5": {"qpos": 5e-6, "qvel": 1e-3, "reward": 5e-5, "velocity": 5e-5},
    "halfcheetah-v5": {"qpos": 2e-5, "qvel": 2e-3, "reward": 2e-5, "velocity": 2e-5},
    "ant-v5": {"qpos": 2e-5, "qvel": 1e-3, "reward": 3e-5, "velocity": 2e-4, "contact_forces": 5e-3},
}
# A step with a constraint switching on at its threshold (module docstring): at most this many per replay, within
# EDGE (about 3x physics_check.py's one such step; the contact forces to their whole range).
EDGE_STEPS = 1
EDGE = {"qpos": 0.02, "qvel": 1.0, "reward": 0.5, "velocity": 0.5, "contact_forces": 2.0}
CONTROL_COST_LIMIT = 1e-6  # float32 rounding of weight * sum(a^2) <= 0.5 * 8
# XLA's CPU loop emitters for the replay programs, as helpers.child_env gives the run.py processes tests start:
# they compile the MJX step about two fifths faster here (hopper 17 s to 10 s on the 2-core CPU). The comparisons
# are with float64 MuJoCo, to limits far above the rounding this changes.
COMPILE_FAST = {"xla_cpu_use_fusion_emitters": False}


def unhealthy_states(name, init_qpos, nv):
    """(qpos, qvel) pairs that Gymnasium's healthy test rejects, one per condition of the task's test."""
    qvel = np.zeros(nv)
    states = []
    if name in ("hopper-v5", "walker2d-v5"):
        tilted = init_qpos.copy()
        tilted[2] = 0.3 if name == "hopper-v5" else 1.2  # the torso's angle past healthy_angle_range
        states.append((tilted, qvel))
        high = init_qpos.copy()
        high[1] = 2.5 if name == "walker2d-v5" else 1.5  # walker2d: above its z range; hopper: in the air, and
        fast = qvel.copy()
        fast[0] = 0.0 if name == "walker2d-v5" else 120.0  # hopper: a velocity past healthy_state_range
        states.append((high, fast))
    elif name == "ant-v5":
        high = init_qpos.copy()
        high[2] = 1.1  # above healthy_z_range's 1.0 after one step of falling
        states.append((high, qvel))
    return states


def gymnasium_replay(name, seed=0):
    """Gymnasium's one-step transitions: STEPS along its trajectory under uniform random actions, then the
    unhealthy states. Returns the inputs (qpos, qvel, action) and Gymnasium's outputs, as arrays."""
    env = gymnasium.make(GYMNASIUM_IDS[name]).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    starts = []
    for _ in range(STEPS):
        starts.append((env.data.qpos.copy(), env.data.qvel.copy()))
        _, _, terminated, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        if terminated:
            env.reset(seed=int(rng.integers(1 << 30)))
    starts += unhealthy_states(name, env.init_qpos, env.model.nv)
    rows = []
    for qpos, qvel in starts:
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        env.set_state(qpos, qvel)
        obs, reward, terminated, _, info = env.step(action)
        rows.append({"qpos": qpos, "qvel": qvel, "action": action, "obs": obs, "reward": reward,
                     "terminated": terminated, **{k: v for k, v in info.items() if np.ndim(v) == 0}})
    env.close()
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


def mjx_replay(env, qpos, qvel, action, reset_keys):
    """spgjax's one-step transitions from the same states, in one jitted scan (one compile of the step), and
    resets from ``reset_keys`` in the same program."""

    def one(_, inputs):
        q, v, a = inputs
        return None, env.step(env.set_state(q, v), a)

    def program(q, v, a, keys):
        return jax.lax.scan(one, None, (q, v, a))[1], jax.vmap(env.reset)(keys)

    return jax.jit(program, compiler_options=COMPILE_FAST)(
        jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), jnp.asarray(action, jnp.float32), reset_keys)


def agreement(name, env, reference, stepped):
    """The absolute errors of spgjax's replay against Gymnasium's, per step (the largest over a step's entries),
    by quantity: observation parts, the reward and each of Gymnasium's info values."""
    obs, ref = np.asarray(stepped.obs, np.float64), reference["obs"]
    positions = env.mj_model.nq - env.skipped_positions
    velocities = slice(positions, positions + env.mj_model.nv)
    errors = {"qpos": np.abs(obs[:, :positions] - ref[:, :positions]).max(1),
              "qvel": np.abs(obs[:, velocities] - ref[:, velocities]).max(1),
              "reward": np.abs(np.asarray(stepped.reward) - reference["reward"])}
    if name == "ant-v5":
        errors["contact_forces"] = np.abs(obs[:, velocities.stop:] - ref[:, velocities.stop:]).max(1)
    for term in stepped.metrics:
        errors[term] = np.abs(np.asarray(stepped.metrics[term], np.float64) - reference[term])
    return errors


def limit_of(name, quantity):
    """(limit, edge limit) of a quantity of ``agreement``: an info value by its kind."""
    kind = quantity
    if quantity.endswith("_velocity"):
        kind = "velocity"
    elif quantity.endswith("_position") or "distance" in quantity:
        kind = "qpos"
    elif quantity.startswith("reward_"):
        kind = "reward"
    if quantity == "reward_ctrl":
        return CONTROL_COST_LIMIT, CONTROL_COST_LIMIT
    return LIMITS[name][kind], EDGE[kind]


@pytest.fixture(scope="module", params=GYMNASIUM_MJX_ENVS)
def replayed(request):
    name = request.param
    env = mujoco_v5.make(name)
    reference = gymnasium_replay(name)
    stepped, resets = mjx_replay(env, reference["qpos"], reference["qvel"], reference["action"],
                                 jax.random.split(jax.random.key(1), RESETS))
    return name, env, reference, stepped, resets


def test_observation_reward_and_terms_agree_with_gymnasium(replayed):
    name, env, reference, stepped, _ = replayed
    errors = agreement(name, env, reference, stepped)
    # Every reward term and value of Gymnasium's info is reported, under Gymnasium's names.
    assert set(stepped.metrics) == {k for k in reference if k.startswith(("reward_", "x_", "y_", "z_", "distance"))}
    edge_steps = np.zeros(len(reference["reward"]), bool)
    for quantity, values in errors.items():
        limit, edge = limit_of(name, quantity)
        assert values.max() <= edge, f"{name} {quantity}: {values.max():.3g} > {edge} (step {values.argmax()})"
        edge_steps |= values > limit
    over = {q: f"{v.max():.3g} > {limit_of(name, q)[0]}" for q, v in errors.items() if (v > limit_of(name, q)[0]).any()}
    assert edge_steps.sum() <= EDGE_STEPS, f"{name}: {edge_steps.sum()} steps beyond the limits: {over}"


def test_termination_agrees_with_gymnasium(replayed):
    name, env, reference, stepped, _ = replayed
    done = np.asarray(stepped.done)
    np.testing.assert_array_equal(done.astype(bool), reference["terminated"])
    unhealthy = len(unhealthy_states(name, env._init_qpos, env.mj_model.nv))
    if name == "halfcheetah-v5":
        assert not done.any()  # HalfCheetah never terminates
    else:
        assert done[-unhealthy:].all() and unhealthy > 0  # every chosen unhealthy state ends the episode
        if "reward_survive" in stepped.metrics:  # v5: no healthy reward on the step that ends the episode
            np.testing.assert_array_equal(np.asarray(stepped.metrics["reward_survive"]) == 0, done.astype(bool))


def test_observation_layout_dtypes_and_no_retrace(replayed):
    name, env, _, stepped, _ = replayed
    gym_env = gymnasium.make(GYMNASIUM_IDS[name])
    assert env.observation_size == OBS_SIZES[name] == gym_env.observation_space.shape[0]
    assert env.action_size == gym_env.action_space.shape[0]
    assert env.dt == pytest.approx(gym_env.unwrapped.dt)
    gym_env.close()
    # A step's output state has the reset state's tree, shapes and dtypes (float32, none weakly typed), so a
    # jitted step compiles once: VecEnv's step is called on both.
    reset = jax.eval_shape(env.reset, jax.random.key(0))
    assert jax.tree.structure(reset) == jax.tree.structure(stepped)
    for before, after in zip(jax.tree.leaves(reset), jax.tree.leaves(stepped)):
        assert (before.shape, before.dtype, before.weak_type) == (after.shape[1:], after.dtype, after.weak_type)
        assert not jnp.issubdtype(after.dtype, jnp.floating) or after.dtype == jnp.float32


def test_reset_noise(replayed):
    name, env, _, _, states = replayed
    obs = np.asarray(states.obs, np.float64)
    init = env._init_qpos.astype(np.float64)
    scale = env.reset_noise_scale
    positions = env.mj_model.nq - env.skipped_positions
    position_noise = obs[:, :positions] - init[env.skipped_positions:]
    velocity_noise = obs[:, positions:positions + env.mj_model.nv]
    assert np.abs(position_noise).max() <= scale * (1 + 1e-5)  # uniform in [-scale, scale]
    assert np.abs(position_noise).max() > 0.9 * scale and abs(position_noise.mean()) < 0.1 * scale
    if env.velocity_noise == "normal":  # scale * N(0, 1): RESETS x nv draws
        assert velocity_noise.std() == pytest.approx(scale, rel=0.1) and abs(velocity_noise.mean()) < 0.1 * scale
    else:
        assert np.abs(velocity_noise).max() <= scale * (1 + 1e-5) and np.abs(velocity_noise).max() > 0.9 * scale
    if name == "ant-v5":  # Gymnasium's reset observation has cfrc_ext as mj_resetData left it: zeros
        assert not obs[:, positions + env.mj_model.nv:].any()
        gym_obs, _ = gymnasium.make("Ant-v5").reset(seed=0)
        assert not gym_obs[27:].any()
    assert not np.asarray(states.done).any() and not np.asarray(states.reward).any()
    assert all(not np.asarray(value).any() for term, value in states.metrics.items() if term.startswith("reward_"))


def test_names_backends_and_missing_gymnasium(monkeypatch):
    assert all(resolve_backend(name, "auto") == resolve_backend(name, "mjx") == "mjx" for name in GYMNASIUM_MJX_ENVS)
    with pytest.raises(ConfigError, match=r"^hopper-v5 runs on the mjx backend only, not 'spring'; valid: auto, mjx$"):
        resolve_backend("hopper-v5", "spring")
    real_find_spec = mujoco_v5.importlib.util.find_spec
    monkeypatch.setattr(mujoco_v5.importlib.util, "find_spec",
                        lambda name, *a: None if name == "gymnasium" else real_find_spec(name, *a))
    missing = r"^ant-v5 is built from Gymnasium's MuJoCo model ant.xml, and gymnasium is not installed; pip install"
    with pytest.raises(ConfigError, match=missing + r" -e '\.\[gym\]'$") as error:
        make_env("ant-v5")
    assert "\n" not in str(error.value)


def test_run_py_trains_on_halfcheetah_v5(tmp_path):
    # halfcheetah-v5: Euler, so its step compiles 5 forward passes where the RK4 hopper's compiles 16.
    args = ["--env", "halfcheetah-v5", "--algo", "td3", "--steps", "400", "--warmup-steps", "200", "--eval-every", "200",
            "--actor-hidden", "32", "32", "--critic-hidden", "32", "32", "--batch-size", "32",
            "--final-eval-episodes", "1", "--eval-episodes", "1", "--episode-length", "100", "--no-curves",
            "--out", str(tmp_path / "run")]
    result = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "run.py"), *args], cwd=ROOT,
                            env=child_env(), capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert "td3 on halfcheetah-v5 (17 obs, 6 actions)" in result.stderr
    assert (tmp_path / "run" / "summary.json").exists()
