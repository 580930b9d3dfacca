import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax.replay import Transition, uniform_replay


def _batch(values):
    values = jnp.asarray(values, jnp.float32)
    n = values.shape[0]
    return Transition(obs=values[:, None], action=values[:, None], reward=values, next_obs=values[:, None] + 0.5,
                      terminated=jnp.zeros(n), cost=values / 10, constraints=jnp.stack([values, -values], -1))


def _example():
    return Transition(obs=jnp.zeros(1), action=jnp.zeros(1), reward=jnp.float32(0), next_obs=jnp.zeros(1),
                      terminated=jnp.float32(0), cost=jnp.float32(0), constraints=jnp.zeros(2))


def test_wraparound_overwrites_oldest_in_order():
    buf = uniform_replay(capacity=5, batch_size=4)
    state = buf.init(_example())
    state = buf.add(state, _batch([1, 2, 3]))
    assert int(state.size) == 3 and int(state.insert_pos) == 3
    state = buf.add(state, _batch([4, 5, 6, 7]))  # crosses the end: 6 and 7 overwrite slots 0 and 1
    assert int(state.size) == 5 and int(state.insert_pos) == 2
    np.testing.assert_array_equal(state.data.reward, [6, 7, 3, 4, 5])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], np.array([6, 7, 3, 4, 5]) + 0.5)
    # The cost indicator and the constraint signals travel with their transition.
    np.testing.assert_allclose(state.data.cost, np.array([6, 7, 3, 4, 5]) / 10)
    np.testing.assert_array_equal(state.data.constraints, np.array([[6, -6], [7, -7], [3, -3], [4, -4], [5, -5]]))
    state = buf.add(state, _batch([8, 9, 10, 11, 12]))  # a full lap
    np.testing.assert_array_equal(state.data.reward, [11, 12, 8, 9, 10])
    assert int(state.insert_pos) == 2


def test_never_samples_unfilled_slots():
    buf = uniform_replay(capacity=1000, batch_size=256)
    state = buf.add(buf.init(_example()), _batch(np.arange(1, 8)))  # 7 of 1000 slots filled, all nonzero
    for i in range(20):
        batch, info = buf.sample(state, jax.random.key(i))
        assert int(info.indices.max()) < 7
        assert float(batch.reward.min()) >= 1.0
        np.testing.assert_array_equal(batch.reward, np.asarray(state.data.reward)[np.asarray(info.indices)])
        np.testing.assert_array_equal(info.weights, np.ones(256))


def test_sampling_is_roughly_uniform_and_jittable():
    buf = uniform_replay(capacity=10, batch_size=20_000)
    state = buf.add(buf.init(_example()), _batch(np.arange(10)))
    batch, info = jax.jit(buf.sample)(state, jax.random.key(0))
    counts = np.bincount(np.asarray(info.indices), minlength=10)
    assert counts.min() > 1800 and counts.max() < 2200  # expected 2000 each; 4.5 sigma is about 190


def test_add_more_than_capacity_is_an_error():
    buf = uniform_replay(capacity=3, batch_size=1)
    with pytest.raises(ValueError):
        buf.add(buf.init(_example()), _batch([1, 2, 3, 4]))
