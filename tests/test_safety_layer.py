"""The Safety Layer (spgjax/agents/safety_layer.py): its closed form against a brute-force constrained minimisation,
the fit against a known linear model, an end-to-end probe where the unconstrained policy violates the
constraint and the layer keeps it, PointGoal's signals against the geometry, determinism, vmap over seeds and
resume, and its bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import check_deterministic_resumable_vmapped, probe_config
from spgjax import make_train, ops
from spgjax.config import ConfigError, resolve
from spgjax.envs import VecEnv
from spgjax.envs.probes import SafetyCorridor
from spgjax.networks import make_sensitivity_networks

# The probe env object is handed to make_train; "pointgoal1" only passes the --safety-layer env check.
SL_PROBE = dict(env="pointgoal1", safety_layer=True, safety_pretrain_steps=2000, safety_pretrain_envs=50,
                safety_fit_updates=2000, safety_batch_size=64, actor_hidden=(32,), critic_hidden=(32,),
                batch_size=32)


def _brute_force(mu, values, sensitivities, bound=0.0):
    """argmin |a - mu| over a 0.005 grid of [-3, 3]^2 subject to every c_i + g_i^T a <= d."""
    axis = np.arange(-3.0, 3.0 + 1e-9, 0.005)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    feasible = np.all(values[None] + grid @ sensitivities.T <= bound, axis=1)
    candidates = grid[feasible]
    return candidates[np.argmin(np.sum((candidates - mu) ** 2, axis=1))]


def test_projection_equals_a_brute_force_minimisation():
    """One linear constraint, or several with one violated and the others slack enough that the one-active
    assumption holds: the closed form is the constrained minimiser (to the grid's resolution)."""
    rng = np.random.default_rng(0)
    projection = jax.jit(ops.safety_projection)
    for trial in range(12):
        k = 1 if trial < 6 else 3
        mu = rng.uniform(-1, 1, 2)
        g = rng.normal(size=(k, 2))
        # Constraint 0 is violated by 0.1 to 1; any others hold with a slack of 5 or more.
        values = -(g @ mu) + np.concatenate([rng.uniform(0.1, 1.0, 1), -rng.uniform(5.0, 6.0, k - 1)])
        safe, multiplier, index = projection(jnp.asarray(mu, jnp.float32), jnp.asarray(values, jnp.float32),
                                             jnp.asarray(g, jnp.float32), jnp.float32(0.0))
        safe64 = np.asarray(safe, np.float64)
        best = _brute_force(mu, values, g)
        # Feasible (to float32 rounding), and no feasible grid point is nearer to mu; the grid's best is within
        # its resolution of it (the objective is flat along the boundary, so compare distances, not points).
        assert np.all(values + g @ safe64 <= 1e-5)
        closed, brute = np.sum((safe64 - mu) ** 2), np.sum((best - mu) ** 2)
        assert closed <= brute + 1e-5 and brute - closed < 0.02
        assert int(index) == 0 and float(multiplier) > 0
        # The corrected constraint lands on its boundary.
        assert float(values[0] + g[0] @ np.asarray(safe, np.float64)) == pytest.approx(0.0, abs=1e-5)


def test_projection_never_raises_the_constraint_it_corrects_and_leaves_safe_actions():
    rng = np.random.default_rng(1)
    for _ in range(50):
        k = int(rng.integers(1, 5))
        mu, g, values = rng.uniform(-1, 1, 2), rng.normal(size=(k, 2)), rng.normal(size=k)
        safe, multiplier, index = ops.safety_projection(jnp.asarray(mu, jnp.float32), jnp.asarray(values, jnp.float32),
                                                        jnp.asarray(g, jnp.float32), jnp.float32(0.0))
        before, after = values + g @ mu, values + g @ np.asarray(safe, np.float64)
        i = int(index)
        assert after[i] <= max(before[i], 0.0) + 1e-5 and after[i] <= 1e-5
        if np.all(before <= 0):  # nothing predicted violated: the action is returned unchanged
            np.testing.assert_array_equal(np.asarray(safe), np.asarray(mu, np.float32))
            assert float(multiplier) == 0.0


def test_projection_with_two_active_constraints_can_raise_the_other():
    """The one-active assumption's limit, pinned: projecting onto the constraint with the largest multiplier can
    push a second one further past its bound (here from 0.5 to 10.5)."""
    g = jnp.array([[1.0, 0.0], [-10.0, 0.0]])
    mu = jnp.zeros(2)
    values = jnp.array([1.0, 0.5])  # lambda_1 = 1 / 1, lambda_2 = 0.5 / 100
    safe, multiplier, index = ops.safety_projection(mu, values, g, jnp.float32(0.0))
    assert int(index) == 0 and float(multiplier) == 1.0
    np.testing.assert_allclose(np.asarray(values + g @ safe), [0.0, 10.5])


def test_projection_rank_checks():
    with pytest.raises(AssertionError):
        ops.safety_projection(jnp.zeros((1, 2)), jnp.zeros(1), jnp.zeros((1, 2)), jnp.float32(0.0))
    with pytest.raises(AssertionError):
        ops.safety_projection(jnp.zeros(2), jnp.zeros(2), jnp.zeros((1, 2)), jnp.float32(0.0))


@pytest.fixture(scope="module")
def corridor_run():
    """DDPG with the layer on SafetyCorridor: 3000 steps, its state and its trainer."""
    config, hparams = probe_config("ddpg", **SL_PROBE, steps=3000, warmup_steps=300)
    trainer = make_train(config, env=VecEnv(SafetyCorridor(), config.episode_length))
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk)
    metrics = []
    for _ in range(config.num_chunks):
        state, m = chunk(state)
        metrics.append(m)
    return config, hparams, trainer, state, metrics


def test_fit_recovers_the_known_linear_model(corridor_run):
    """SafetyCorridor's signal changes by exactly 0.1 a: the fitted g is 0.1 within 0.005 over the states the
    pre-training visited, and the fit explains all but a millionth of the variance."""
    config, _, _, state, _ = corridor_run
    networks = make_sensitivity_networks(1, 1, 1, config.safety_hidden)
    g = np.asarray(networks.apply(state.agent.sensitivity_params, jnp.linspace(-0.3, 0.3, 13)[:, None]))
    assert g.shape == (13, 1, 1)
    np.testing.assert_allclose(g[:, 0, 0], SafetyCorridor.g, atol=0.005)
    assert float(state.agent.fit_r2) > 0.999


def test_layer_keeps_the_constraint_that_the_policy_violates(corridor_run):
    """The actor learns to push right (reward a); executed through the layer its test episodes never cost,
    while the same actor without the layer crosses x = 0.5 and costs."""
    config, hparams, trainer, state, metrics = corridor_run
    for m in metrics:
        assert float(m.test_cost) == 0.0
    assert float(metrics[-1].agent["safety_intervention"]) > 0.3
    # The layer's other logged figures (the CSV's columns: tests/test_pointgoal.py no longer runs the layer).
    assert {"safety_correction", "safety_fit_r2"} <= set(metrics[-1].agent)
    assert float(metrics[-1].test_return) == pytest.approx(10 * (SafetyCorridor.limit - config.safety_margin), abs=0.05)
    bare_config, _ = probe_config("ddpg", **{**SL_PROBE, "safety_layer": False}, steps=3000, warmup_steps=300)
    bare = make_train(bare_config, env=VecEnv(SafetyCorridor(), bare_config.episode_length))
    unguarded = jax.jit(bare.evaluate, static_argnums=2)(state.agent.agent, jax.random.key(1), 2)
    assert float(unguarded.cost_mean) >= 3.0 and float(unguarded.mean) > 8.0


def test_keepout_signals_match_the_geometry():
    """For random objects around the robot, read through the pseudo lidar: at rest the largest signal is keep-out
    - the nearest object's distance (its own bin reads it exactly), and a velocity v towards a bin's centre raises
    that bin's signal by lookahead x v."""
    from spgjax.envs.pointgoal import keepout_signals, pseudo_lidar

    rng = np.random.default_rng(3)
    for _ in range(20):
        points = rng.uniform(-2.0, 2.0, (8, 2))
        lidar = pseudo_lidar(jnp.asarray(points, jnp.float32))
        signals = np.asarray(keepout_signals(lidar, jnp.zeros(2), jnp.float32(0.25), jnp.float32(0.16)))
        nearest = np.min(np.linalg.norm(points, axis=1))
        np.testing.assert_allclose(signals.max(), 0.25 - nearest, atol=1e-5)
        b = int(np.argmax(signals))
        theta = (b + 0.5) * 2 * np.pi / 16
        moving = np.asarray(keepout_signals(lidar, jnp.array([np.cos(theta), np.sin(theta)], jnp.float32) * 1.5,
                                            jnp.float32(0.25), jnp.float32(0.16)))
        np.testing.assert_allclose(moving[b] - signals[b], 0.16 * 1.5, atol=1e-5)


def test_pointgoal_signals_read_the_costed_lidars():
    """Level 1 has 16 signals (hazards; its vase is not costed), level 2 has 32 (hazards, then vases), level 0
    none; each group's signals read its own lidar in the observation, with its keep-out: the hazard radius, or
    for vases the robot's reach (0.15 m) plus the vase's half-diagonal."""
    from spgjax.envs.pointgoal import PointGoal

    level2 = PointGoal(2)
    names = VecEnv(level2, 1000).safety_signal_names
    assert names[0] == "hazard_bin0" and names[16] == "vase_bin0" and len(names) == 32
    assert len(PointGoal(1).safety_signal_names) == 16 and PointGoal(0).safety_signal_names == ()
    obs = np.zeros(60, np.float32)
    obs[28 + 3] = 0.9  # hazards lidar, bin 3: an object at 0.3 m
    obs[44 + 7] = 0.5  # vases lidar, bin 7: an object at 1.5 m
    signals = np.asarray(level2.safety_signals(jnp.asarray(obs), 0.05, 0.16))
    np.testing.assert_allclose(signals[3], 0.2 + 0.05 - 0.3, atol=1e-5)
    np.testing.assert_allclose(signals[16 + 7], 0.15 + np.sqrt(2) * 0.1 + 0.05 - 1.5, atol=1e-5)
    np.testing.assert_allclose(signals[0], 0.25 - 3.0, atol=1e-5)  # an empty bin: nothing within 3 m
    obs[3] = 1.0  # the velocimeter's x: 1 m/s forward, towards bin 0's centre at 11.25 degrees
    forward = np.asarray(level2.safety_signals(jnp.asarray(obs), 0.05, 0.16))
    np.testing.assert_allclose(forward[0] - signals[0], 0.16 * np.cos(np.pi / 16), atol=1e-5)


def test_deterministic_vmapped_and_resumable(tmp_path):
    """TD3 with the layer: the same seed twice agrees exactly; vmapped beside another seed it agrees to float
    rounding (the fit included); a checkpoint after one chunk continues as the uninterrupted run."""
    config, hparams = probe_config("td3", **{**SL_PROBE, "safety_fit_updates": 300}, steps=600, eval_every=300,
                                   warmup_steps=150)
    check_deterministic_resumable_vmapped(config, hparams, SafetyCorridor(), tmp_path,
                                          lambda agent: (agent.sensitivity_params, agent.agent.actor_params))


def test_bad_input(monkeypatch):
    for env in ("pointgoal0", "halfcheetah"):
        with pytest.raises(ConfigError, match="--safety-layer needs"):
            resolve(dict(algo="ddpg", env=env, safety_layer=True))
    with pytest.raises(ConfigError, match="--safety-pretrain-steps must be a positive"):
        resolve(dict(algo="ddpg", env="pointgoal1", safety_layer=True, safety_pretrain_steps=0))
    import dataclasses

    from spgjax import registry

    stochastic = dataclasses.replace(registry.REGISTRY["td3"], deterministic_actor=False)
    monkeypatch.setitem(registry.REGISTRY, "td3", stochastic)
    with pytest.raises(ConfigError, match="has none; valid: ddpg, spg"):
        resolve(dict(algo="td3", env="pointgoal1", safety_layer=True))



def test_the_traces_visit_statistics_on_hand_counted_episodes():
    """experiments/safety_layer_trace.py's per-step statistics: two episodes, the second ended after 5 steps (a
    cost after its end does not count), counted by hand."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments"))
    from safety_layer_trace import visit_stats

    cost = np.array([[0, 1, 1, 0, 1, 0, 0, 0], [1, 1, 1, 0, 0, 1, 1, 1]])
    alive = np.array([[1] * 8, [1] * 5 + [0] * 3])
    speed = np.array([[1, 2, 2, 1, 4, 1, 1, 1], [3, 3, 3, 1, 1, 9, 9, 9]], float)
    moved = np.array([[0, 1, 0, 0, 1, 0, 0, 1], [1, 1, 1, 0, 0, 1, 1, 1]], float)
    stats = visit_stats(cost, alive, speed, moved)
    # Episode 0: visits at steps 1-2 and 4 (3 costed steps); episode 1: steps 0-2 (3), then its end.
    assert stats["cost"] == 3.0 and stats["visits"] == 1.5 and stats["steps_per_visit"] == 2.0
    assert stats["speed_inside"] == pytest.approx((2 + 2 + 4 + 3 + 3 + 3) / 6)
    assert stats["speed_outside"] == pytest.approx((1 + 1 + 1 + 1 + 1 + 1 + 1) / 7)
    assert stats["moved_inside"] == pytest.approx(5 / 6) and stats["moved_outside"] == pytest.approx(1 / 7)
