"""Prioritised replay: sampling law, importance weights, duplicates, zero priorities, vmap, tree integrity."""

import jax
import jax.numpy as jnp
import numpy as np

from spgjax.replay.prioritised import _set_leaves, prioritised_replay
from spgjax.replay import Transition


def _example():
    return Transition(obs=jnp.zeros(1), action=jnp.zeros(1), reward=jnp.float32(0), next_obs=jnp.zeros(1),
                      terminated=jnp.float32(0), cost=jnp.float32(0), constraints=jnp.zeros(0))


def _batch(n, offset=0):
    v = jnp.arange(offset, offset + n, dtype=jnp.float32)
    return Transition(obs=v[:, None], action=v[:, None], reward=v, next_obs=v[:, None], terminated=jnp.zeros(n),
                      cost=jnp.zeros(n), constraints=jnp.zeros((n, 0)))


def _filled(capacity=16, n=10, batch_size=64, alpha=0.6, **kw):
    buf = prioritised_replay(capacity, batch_size, alpha=alpha, **kw)
    state = buf.add(buf.init(_example()), _batch(n))
    td = jnp.linspace(0.1, 3.0, n)
    state = buf.update(state, jnp.arange(n), td)
    return buf, state, np.asarray(td)


def test_sampling_frequencies_match_priorities():
    buf, state, td = _filled(batch_size=500)
    sample = jax.jit(buf.sample)
    counts = np.zeros(16)
    for i in range(200):  # 100,000 draws with fixed keys
        _, info = sample(state, jax.random.key(i))
        counts += np.bincount(np.asarray(info.indices), minlength=16)
    p = (td + 1e-6) ** 0.6
    expected = p / p.sum()
    freq = counts[:10] / counts.sum()
    assert counts[10:].sum() == 0
    # Binomial std at 100k draws is at most 0.0016; 5 sigma.
    np.testing.assert_allclose(freq, expected, atol=0.008)
    chi2 = np.sum((counts[:10] - expected * counts.sum()) ** 2 / (expected * counts.sum()))
    assert chi2 < 40  # 9 degrees of freedom: p < 1e-5 by chance


def test_importance_weights_match_formula():
    buf, state, td = _filled(batch_size=32, beta_start=0.4, beta_steps=100)
    batch, info = buf.sample(state, jax.random.key(0))
    p = (td + 1e-6) ** 0.6
    probs = p / p.sum()
    beta = 0.4 + (1.0 - 0.4) * (1 / 100)  # one priority update so far
    w = (10 * probs[np.asarray(info.indices)]) ** (-beta)
    np.testing.assert_allclose(info.weights, w / w.max(), rtol=1e-4)
    np.testing.assert_array_equal(batch.reward, np.asarray(info.indices, np.float32))  # data follows indices


def test_beta_schedule_reaches_one():
    buf, state, _ = _filled(beta_start=0.4, beta_steps=10)
    for _ in range(20):
        state = buf.update(state, jnp.array([0]), jnp.array([1.0]))
    _, info = buf.sample(state, jax.random.key(0))
    leaves = np.asarray(state.tree[-1][:10])
    probs = leaves / leaves.sum()
    w = (10 * probs[np.asarray(info.indices)]) ** -1.0
    np.testing.assert_allclose(info.weights, w / w.max(), rtol=1e-4)


def test_duplicate_indices_in_one_update():
    buf, state, _ = _filled()
    state = buf.update(state, jnp.array([3, 3, 3, 5]), jnp.array([0.5, 2.0, 1.0, 0.0]))
    leaves = np.asarray(state.tree[-1])
    np.testing.assert_allclose(leaves[3], (2.0 + 1e-6) ** 0.6, rtol=1e-6)  # the largest of the duplicates
    np.testing.assert_allclose(leaves[5], (1e-6) ** 0.6, rtol=1e-4)
    np.testing.assert_allclose(float(state.tree[0][0]), leaves.sum(), rtol=1e-6)


def test_zero_priority_never_sampled():
    buf, state, _ = _filled(capacity=1000, n=7, batch_size=256)
    # Unfilled slots (priority 0) and a filled slot forced to priority 0.
    state = state.replace(tree=_set_leaves(state.tree, jnp.array([2, 6]), jnp.zeros(2)))
    for i in range(50):
        _, info = buf.sample(state, jax.random.key(i))
        idx = np.asarray(info.indices)
        assert idx.max() < 7 and not np.isin(idx, [2, 6]).any()


def test_tree_stays_consistent_after_many_updates():
    buf, state, _ = _filled(capacity=100, n=100)
    update = jax.jit(buf.update)
    rng = np.random.default_rng(0)
    for _ in range(200):
        state = update(state, jnp.asarray(rng.integers(0, 100, 32)), jnp.asarray(rng.exponential(size=32)))
    for level in range(len(state.tree) - 1):
        above = np.asarray(state.tree[level], np.float64)
        below = np.asarray(state.tree[level + 1], np.float64)
        np.testing.assert_allclose(above, below[0::2] + below[1::2], rtol=1e-5)


def test_new_items_get_max_priority_and_wraparound():
    buf, state, td = _filled(capacity=16, n=10)
    state = buf.add(state, _batch(8, offset=100))  # slots 10..15, then 0, 1
    leaves = np.asarray(state.tree[-1])
    np.testing.assert_allclose(leaves[[10, 11, 12, 13, 14, 15, 0, 1]], (td.max() + 1e-6) ** 0.6, rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(state.data.reward)[[0, 1, 2]], [106, 107, 2])


def test_correct_inside_vmap():
    buf, state, _ = _filled(batch_size=16)
    states = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    states = jax.vmap(buf.update)(states, jnp.array([[0, 1], [2, 2]]), jnp.array([[5.0, 0.1], [9.0, 1.0]]))
    keys = jax.random.split(jax.random.key(0), 2)
    _, vinfo = jax.jit(jax.vmap(buf.sample))(states, keys)
    for i in range(2):
        alone = buf.update(state, jnp.array([[0, 1], [2, 2]])[i], jnp.array([[5.0, 0.1], [9.0, 1.0]])[i])
        _, info = buf.sample(alone, keys[i])
        np.testing.assert_array_equal(vinfo.indices[i], info.indices)
        np.testing.assert_allclose(vinfo.weights[i], info.weights, rtol=1e-6)
