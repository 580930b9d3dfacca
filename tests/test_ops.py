import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax import ops


def test_td_target_known_values():
    assert float(ops.td_target(jnp.float32(1.0), jnp.float32(0.0), jnp.float32(0.9), jnp.float32(2.0))) == \
        pytest.approx(1.0 + 0.9 * 2.0)
    # Termination: no bootstrap.
    assert float(ops.td_target(jnp.float32(1.0), jnp.float32(1.0), jnp.float32(0.9), jnp.float32(2.0))) == 1.0
    batched = jax.vmap(ops.td_target, in_axes=(0, 0, None, 0))(
        jnp.array([0.0, 1.0, -1.0]), jnp.array([0.0, 0.0, 1.0]), jnp.float32(0.5), jnp.array([4.0, -2.0, 7.0]))
    np.testing.assert_allclose(batched, [2.0, 0.0, -1.0])


def test_td_target_has_no_gradient():
    grad = jax.grad(lambda q: ops.td_target(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.9), q))(2.0)
    assert float(grad) == 0.0


def test_td_target_rank_check():
    with pytest.raises(AssertionError):
        ops.td_target(jnp.zeros(3), jnp.zeros(3), jnp.float32(0.9), jnp.zeros(3))


def test_polyak_known_values():
    online = {"w": jnp.array([1.0, 2.0]), "b": jnp.float32(10.0)}
    target = {"w": jnp.array([0.0, 0.0]), "b": jnp.float32(0.0)}
    new = ops.polyak(online, target, jnp.float32(0.25))
    np.testing.assert_allclose(new["w"], [0.25, 0.5])
    np.testing.assert_allclose(new["b"], 2.5)
    # Repeated updates converge geometrically: after n steps, 1 - (1 - tau)^n of the way.
    t = target
    for _ in range(3):
        t = ops.polyak(online, t, jnp.float32(0.25))
    np.testing.assert_allclose(t["b"], 10.0 * (1 - 0.75**3), rtol=1e-6)


def test_smoothed_target_action_clips_noise_and_action():
    action = jnp.array([0.9, -0.2, 0.0])
    noise = jnp.array([10.0, -10.0, 0.1])
    out = ops.smoothed_target_action(action, noise, jnp.float32(0.2), jnp.float32(0.5))
    np.testing.assert_allclose(out, [1.0, -0.7, 0.02], rtol=1e-6)
    # DDPG: no smoothing.
    np.testing.assert_allclose(ops.smoothed_target_action(action, noise, jnp.float32(0.0), jnp.float32(0.5)), action)


def test_clipped_double_q():
    assert float(ops.clipped_double_q(jnp.array([3.0, -1.0]))) == -1.0
    chex.assert_rank(jax.vmap(ops.clipped_double_q, in_axes=1)(jnp.ones((2, 5))), 1)


def test_spg_regression_is_the_element_mean():
    policy = jnp.array([[0.5, -0.5], [0.0, 1.0]])
    target = jnp.array([[0.0, 0.0], [0.0, 0.0]])
    # (0.25 + 0.25 + 0 + 1) / 4 elements; a per-row sum over actions would give 0.75 (A = 2 times more).
    np.testing.assert_allclose(ops.spg_regression_loss(policy, target), 0.375, rtol=1e-6)
    grad = jax.grad(lambda t: ops.spg_regression_loss(policy, t))(target)
    np.testing.assert_array_equal(grad, np.zeros((2, 2)))  # a* is a target, not a parameter


def test_spgr_actor_loss_known_values():
    policy = jnp.array([[0.5, -0.5], [0.0, 1.0]])
    target = jnp.zeros((2, 2))
    q_policy = jnp.array([1.0, 3.0])
    q_astar = jnp.array([2.0, -4.0])
    # eq. 7.2: lambda = 2.5 / mean(|2|, |-4|) = 2.5 / 3; eq. 7.1: -lambda mean(1, 3) + 0.375.
    np.testing.assert_allclose(ops.spgr_lambda(jnp.float32(2.5), q_astar), 2.5 / 3, rtol=1e-6)
    np.testing.assert_allclose(ops.spgr_actor_loss(q_policy, q_astar, policy, target, jnp.float32(2.5)),
                               -2.5 / 3 * 2.0 + 0.375, rtol=1e-6)
    # lambda carries no gradient: d/dq_astar is zero, d/dq_policy is -lambda / B.
    g_astar = jax.grad(lambda q: ops.spgr_actor_loss(q_policy, q, policy, target, jnp.float32(2.5)))(q_astar)
    g_policy = jax.grad(lambda q: ops.spgr_actor_loss(q, q_astar, policy, target, jnp.float32(2.5)))(q_policy)
    np.testing.assert_array_equal(g_astar, np.zeros(2))
    np.testing.assert_allclose(g_policy, [-2.5 / 3 / 2] * 2, rtol=1e-6)



def test_saturated_fraction_counts_elements_beyond_the_bound():
    actions = jnp.array([[0.5, -0.995], [1.0, 0.99], [-1.0, 0.0]])
    # Beyond 0.99 in absolute value: -0.995, 1.0, -1.0 (0.99 itself is not beyond).
    assert float(ops.saturated_fraction(actions)) == pytest.approx(3 / 6)
    assert float(ops.saturated_fraction(actions, bound=0.4)) == pytest.approx(5 / 6)
    assert float(jax.grad(lambda a: ops.saturated_fraction(a))(actions).sum()) == 0.0
    with pytest.raises(AssertionError):
        ops.saturated_fraction(jnp.zeros(3))


def test_preactivation_penalty_known_value_and_gradient():
    z = jnp.array([[3.0, -4.0], [1.0, 0.0]])
    # weight * mean over rows of the row's sum of squares: 0.5 * (25 + 1) / 2.
    assert float(ops.preactivation_penalty(z, jnp.float32(0.5))) == pytest.approx(6.5)
    # Its gradient, 2 weight z / B, stays where tanh's has vanished (z = 20: tanh'(z) is 0 in float32).
    saturated = jnp.array([[20.0, -20.0]])
    grad = jax.grad(lambda x: ops.preactivation_penalty(x, jnp.float32(0.1)))(saturated)
    np.testing.assert_allclose(grad, [[4.0, -4.0]], rtol=1e-6)
    assert float(jax.grad(lambda x: jnp.sum(jnp.tanh(x)))(saturated).sum()) == 0.0
    assert float(ops.preactivation_penalty(z, jnp.float32(0.0))) == 0.0
