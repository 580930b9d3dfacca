"""The SPG search (thesis Alg. 4): against plain numpy, monotone, bounded, converging, right mask."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import probe_config
from spgjax.agents.offpolicy import spg_actor_loss
from spgjax.networks import make_networks
from spgjax.replay import Transition
from spgjax.ops import linear_schedule
from spgjax.search import search_rounds, spg_search

A = 3
W = np.random.default_rng(0).normal(size=(4, A)).astype(np.float32)


def centre(obs):
    return 0.9 * np.tanh(obs @ W)


def q_np(obs, a):
    return -np.sum((a - centre(obs)) ** 2, axis=-1)


def q_jax(obs):
    c = 0.9 * jnp.tanh(obs @ W)
    return lambda a: -jnp.sum((a - c) ** 2, axis=-1)


def numpy_sequential(obs, mu, stored, noise, sigma2):
    """Alg. 4 line by line, with candidates clipped before scoring."""
    best = mu.copy()
    if q_np(obs, stored) > q_np(obs, best):
        best = stored.copy()
    for eps in noise:
        cand = np.clip(best + np.sqrt(sigma2) * eps, -1.0, 1.0)
        if q_np(obs, cand) > q_np(obs, best):
            best = cand
    return best, q_np(obs, best) > q_np(obs, mu)


def _batch(key, batch=64, m=8):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    obs = jax.random.normal(k1, (batch, 4))
    mu = jax.random.uniform(k2, (batch, A), minval=-1, maxval=1)
    stored = jax.random.uniform(k3, (batch, A), minval=-1, maxval=1)
    noise = jax.random.normal(k4, (batch, m, A))
    return obs, mu, stored, noise


def _search(obs, mu, stored, noise, sigma2, rounds, unroll=False):
    return jax.vmap(lambda o, m, s, n: spg_search(q_jax(o), m, s, n, jnp.float32(sigma2), rounds, unroll))(
        obs, mu, stored, noise)


def test_sequential_equals_numpy_loop():
    obs, mu, stored, noise = _batch(jax.random.key(0))
    result = _search(obs, mu, stored, noise, 0.3, rounds=8)
    for i in range(obs.shape[0]):
        best, improved = numpy_sequential(*(np.asarray(x[i]) for x in (obs, mu, stored, noise)), 0.3)
        np.testing.assert_allclose(result.action[i], best, atol=1e-6)
        assert bool(result.improved[i]) == bool(improved)


@pytest.mark.parametrize("rounds", [8, 2])
def test_unrolled_rounds_equal_rolled(rounds):
    obs, mu, stored, noise = _batch(jax.random.key(5))
    rolled = jax.jit(lambda *a: _search(*a, 0.3, rounds))(obs, mu, stored, noise)
    unrolled = jax.jit(lambda *a: _search(*a, 0.3, rounds, unroll=True))(obs, mu, stored, noise)
    np.testing.assert_allclose(unrolled.action, rolled.action, atol=1e-6)
    np.testing.assert_array_equal(unrolled.improved, rolled.improved)
    # Not a vacuous comparison: the search moved most rows.
    assert float(jnp.mean(rolled.improved)) > 0.5


@pytest.mark.parametrize("rounds", [8, 1, 2, 4])
def test_never_worse_than_start_and_inside_bounds(rounds):
    obs, mu, stored, noise = _batch(jax.random.key(1))
    result = _search(obs, mu, stored, 4.0 * noise, 1.0, rounds)  # large steps: most candidates hit the bounds
    q_start = jax.vmap(lambda o, a: q_jax(o)(a))(obs, mu)
    q_best = jax.vmap(lambda o, a: q_jax(o)(a))(obs, result.action)
    assert np.all(np.asarray(q_best) >= np.asarray(q_start))
    assert np.all(np.abs(np.asarray(result.action)) <= 1.0)
    # The improved mask is exactly Q(s, a*) > Q(s, mu(s)), and rows not improved keep a* = mu(s).
    np.testing.assert_array_equal(result.improved, np.asarray(q_best) > np.asarray(q_start))
    not_improved = ~np.asarray(result.improved)
    np.testing.assert_array_equal(np.asarray(result.action)[not_improved], np.asarray(mu)[not_improved])


def test_stored_action_taken_when_better():
    obs = jnp.zeros((4,))
    c = centre(np.zeros(4))
    mu, stored = jnp.asarray(c + 0.5).clip(-1, 1), jnp.asarray(c)
    result = spg_search(q_jax(obs), mu, stored, jnp.zeros((2, A)), jnp.float32(0.1), 2)
    np.testing.assert_allclose(result.action, stored)  # zero noise: only the stored action could improve
    assert bool(result.improved)


@pytest.mark.parametrize("mode_rounds, sigma2", [("sequential", 0.05), ("parallel", 0.5)])
def test_approaches_known_maximiser_as_m_grows(mode_rounds, sigma2):
    # Parallel candidates all sit around the start, so they need a wider spread to reach the maximiser.
    obs, mu, stored, _ = _batch(jax.random.key(2), batch=256)
    stored = mu  # no help from the buffer
    errors = []
    for m in (1, 4, 16, 64):
        noise = jax.random.normal(jax.random.key(m), (256, m, A))
        rounds = search_rounds(mode_rounds, m, 1)
        result = _search(obs, mu, stored, noise, sigma2, rounds)
        errors.append(float(np.mean(np.linalg.norm(np.asarray(result.action) - centre(np.asarray(obs)), axis=-1))))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.5 * errors[0], errors


def test_search_rounds_modes():
    assert search_rounds("sequential", 16, 4) == 16
    assert search_rounds("parallel", 16, 4) == 1
    assert search_rounds("chunked", 16, 4) == 4
    with pytest.raises(ValueError):
        search_rounds("chunked", 10, 4)


def test_sigma2_linear_schedule():
    values = [float(linear_schedule(1.0, 0.01, 100.0, t)) for t in (0, 50, 100, 1000)]
    np.testing.assert_allclose(values, [1.0, 0.505, 0.01, 0.01], rtol=1e-6)


def _spgr_setup(normalizer="q_astar"):
    config, hparams = probe_config("spgr-td3")
    networks = make_networks(2, A, (16,), (16,), 0, 2)
    actor = networks.actor_init(jax.random.key(0))
    critic = networks.critic_init(jax.random.key(1))
    obs = jax.random.normal(jax.random.key(2), (32, 2))
    batch = Transition(obs=obs, action=jax.random.uniform(jax.random.key(3), (32, A), minval=-1, maxval=1),
                       reward=jnp.zeros(32), next_obs=obs, terminated=jnp.zeros(32), cost=jnp.zeros(32),
                       constraints=jnp.zeros((32, 0)))
    hp = jax.tree.map(jnp.float32, hparams)
    return networks, actor, critic, batch, hp


def _q1_score(networks, critic, obs):
    return lambda actions: networks.q1_apply(critic, jnp.broadcast_to(obs, actions.shape[:-1] + obs.shape), actions)


def test_spgr_lambda_is_fresh_and_has_no_gradient():
    networks, actor, critic, batch, hp = _spgr_setup()
    loss_fn = spg_actor_loss(networks, 8, 8, regularised=True)
    key = jax.random.key(5)
    first, _ = loss_fn(actor, critic, critic, batch, hp, jnp.int32(0), key)
    # The same inputs give the same loss however many times it is evaluated: no state carries lambda over.
    for _ in range(3):
        again, _ = loss_fn(actor, critic, critic, batch, hp, jnp.int32(0), key)
        assert float(again) == float(first)
    # The gradient equals that of the loss with lambda and a* frozen as constants.
    policy = networks.actor_apply(actor, batch.obs)
    q_astar_net = spg_actor_loss(networks, 8, 8)  # plain SPG regression: same a* for the same key
    reg, _ = q_astar_net(actor, critic, critic, batch, hp, jnp.int32(0), key)
    lam_times_q = float(reg) - float(first)  # = lambda * mean Q1(s, mu(s))
    q1_mean = float(jnp.mean(networks.critic_apply(critic, batch.obs, policy)[0]))
    lam = lam_times_q / q1_mean

    def frozen(actor_params):
        p = networks.actor_apply(actor_params, batch.obs)
        return -lam * jnp.mean(networks.critic_apply(critic, batch.obs, p)[0])

    g_full = jax.grad(lambda a: loss_fn(a, critic, critic, batch, hp, jnp.int32(0), key)[0])(actor)
    g_reg = jax.grad(lambda a: q_astar_net(a, critic, critic, batch, hp, jnp.int32(0), key)[0])(actor)
    g_frozen = jax.grad(frozen)(actor)
    jax.tree.map(lambda f, r, z: np.testing.assert_allclose(f, r + z, rtol=1e-3, atol=1e-6), g_full, g_reg, g_frozen)
    # lambda follows eq. 7.2: alpha / mean |Q1(s, a*)|, here alpha = 2.5, with a* the search's result (the
    # same noise as the loss draws, scored by Q1).
    noise = jax.random.normal(key, policy.shape[:1] + (8,) + policy.shape[1:])
    found = jax.vmap(lambda o, m, s, n: spg_search(_q1_score(networks, critic, o), m, s, n,
                                                   jnp.float32(hp.sigma2_start), 8))(batch.obs, policy, batch.action,
                                                                                     noise)
    q_astar = networks.q1_apply(critic, batch.obs, found.action)
    np.testing.assert_allclose(lam, 2.5 / float(jnp.mean(jnp.abs(q_astar))), rtol=1e-3)


@pytest.mark.parametrize("search_critic", ["q1", "min"])
def test_search_critic_of_twin_critics(search_critic):
    """With twin critics the search is scored by Q1 (evaluated from the first critic's parameters alone) or
    by min(Q1, Q2); the actor's regression target equals a search run on that score from the full critic."""
    networks, actor, critic, batch, hp = _spgr_setup()
    key = jax.random.key(7)
    loss_fn = spg_actor_loss(networks, 8, 8, search_critic=search_critic)
    regression, _ = loss_fn(actor, critic, critic, batch, hp, jnp.int32(0), key)

    policy = networks.actor_apply(actor, batch.obs)
    noise = jax.random.normal(key, policy.shape[:1] + (8,) + policy.shape[1:])  # as the loss draws it
    sigma2 = jnp.float32(hp.sigma2_start)

    def score(obs):
        def q(actions):
            qs = networks.critic_apply(critic, jnp.broadcast_to(obs, actions.shape[:-1] + obs.shape), actions)
            return qs[0] if search_critic == "q1" else jnp.min(qs, axis=0)
        return q

    found = jax.vmap(lambda o, m, s, n: spg_search(score(o), m, s, n, sigma2, 8))(batch.obs, policy, batch.action,
                                                                                 noise)
    expected = jnp.mean(jnp.square(policy - found.action))  # the element mean (ops.spg_regression_loss)
    np.testing.assert_allclose(float(regression), float(expected), rtol=1e-5)
    assert float(regression) > 0  # the search moved a* away from mu(s) on some rows


def test_q1_apply_is_the_first_critic():
    """networks.q1_apply (used by the DPG actor loss, SPGR and the q1 search) equals critic_apply's first row."""
    networks, _, critic, batch, _ = _spgr_setup()
    both = networks.critic_apply(critic, batch.obs, batch.action)
    np.testing.assert_allclose(networks.q1_apply(critic, batch.obs, batch.action), both[0], rtol=1e-6, atol=1e-6)
    assert not np.allclose(both[0], both[1])  # the two critics differ, so taking the wrong one would show


def test_actor_losses_add_the_preactivation_penalty_and_log_saturation():
    """DDPG's and SPG's actor losses at --actor-preactivation-penalty w: the unpenalised loss plus
    w * mean_i sum_j z_ij^2 (z the actor's pre-tanh output), and ``saturated`` the fraction of |mu(s)| > 0.99; a
    saturated actor gets a gradient from the penalty alone."""
    import dataclasses

    from spgjax.agents.offpolicy import dpg_actor_loss, spg_actor_loss
    from spgjax.config import HParams
    from spgjax.networks import make_networks
    from spgjax.replay import Transition

    networks = make_networks(3, 2, (8,), (8,))
    keys = jax.random.split(jax.random.key(0), 4)
    actor, critic = networks.actor_init(keys[0]), networks.critic_init(keys[1])
    obs = jax.random.normal(keys[2], (5, 3))
    batch = Transition(obs=obs, action=jnp.zeros((5, 2)), reward=jnp.zeros(5), next_obs=obs, terminated=jnp.zeros(5),
                       cost=jnp.zeros(5), constraints=jnp.zeros((5, 0)))
    z = networks.actor_preactivation(actor, obs)
    np.testing.assert_array_equal(jnp.tanh(z), networks.actor_apply(actor, obs))
    plain, weighted = HParams(), dataclasses.replace(HParams(), actor_preactivation_penalty=0.3)
    for loss in (dpg_actor_loss(networks), spg_actor_loss(networks, 4, 4)):
        args = (critic, critic, batch)
        base, values = loss(actor, *args, plain, jnp.int32(0), keys[3])
        penalised, _ = loss(actor, *args, weighted, jnp.int32(0), keys[3])
        assert float(penalised) == pytest.approx(float(base) + 0.3 * float(jnp.mean(jnp.sum(z ** 2, axis=-1))), rel=1e-5)
        assert float(values["saturated"]) == float(jnp.mean(jnp.abs(jnp.tanh(z)) > 0.99))
    # An actor whose output bias is huge: tanh is flat there, so DDPG's loss has no gradient without the penalty.
    out_layer = sorted(actor["params"])[-1]
    saturated = jax.tree.map(lambda p: p, actor)
    saturated["params"][out_layer]["bias"] = jnp.full((2,), 30.0)
    loss = dpg_actor_loss(networks)
    _, values = loss(saturated, critic, critic, batch, plain, jnp.int32(0), keys[3])
    assert float(values["saturated"]) == 1.0
    grad = lambda h: jax.grad(lambda p: loss(p, critic, critic, batch, h, jnp.int32(0), keys[3])[0])(saturated)
    assert float(jnp.abs(grad(plain)["params"][out_layer]["bias"]).max()) == 0.0
    assert float(jnp.abs(grad(weighted)["params"][out_layer]["bias"]).min()) > 1.0
