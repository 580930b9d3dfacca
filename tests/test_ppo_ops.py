"""The on-policy ops of issue 20 (spgjax/ops.py: GAE, PPO's clipped surrogate and value loss) and the running
observation statistics (spgjax/normalization.py), against plain-numpy references and known values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax import ops
from spgjax.normalization import init_stats, merge, normalize, update


def numpy_gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    """GAE as a loop: bootstrap from V(s') unless terminated; the recursion stops at either end."""
    advantages = np.zeros_like(rewards)
    following = 0.0
    for t in reversed(range(len(rewards))):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        following = delta + gamma * lam * (1.0 - terminated[t]) * (1.0 - truncated[t]) * following
        advantages[t] = following
    return advantages, advantages + values


def test_gae_matches_the_numpy_loop_with_terminations_and_truncations():
    rng = np.random.default_rng(0)
    steps = 64
    rewards, values, next_values = (rng.normal(size=steps).astype(np.float32) for _ in range(3))
    terminated = (rng.random(steps) < 0.1).astype(np.float32)
    truncated = ((rng.random(steps) < 0.1) & (terminated == 0)).astype(np.float32)
    assert terminated.sum() >= 3 and truncated.sum() >= 3  # both kinds of end occur
    want = numpy_gae(rewards, values, next_values, terminated, truncated, 0.99, 0.95)
    got = ops.gae(*map(jnp.asarray, (rewards, values, next_values, terminated, truncated)), jnp.float32(0.99),
                  jnp.float32(0.95))
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-5, atol=1e-5)
    # Vmapped over envs, as the caller uses it: each row its own rollout.
    batched = jax.vmap(ops.gae, in_axes=(0, 0, 0, 0, 0, None, None))(
        *(jnp.stack([jnp.asarray(x), jnp.asarray(x[::-1])]) for x in (rewards, values, next_values, terminated,
                                                                        truncated)), jnp.float32(0.99), jnp.float32(0.95))
    np.testing.assert_allclose(batched[0][0], want[0], rtol=1e-5, atol=1e-5)


def test_gae_known_values_at_an_end_and_a_time_limit():
    # Three steps, gamma 0.5, lam 1, V = 0 everywhere but V(s') = 4 at the truncated step 1.
    r = jnp.array([1.0, 1.0, 1.0])
    v = jnp.zeros(3)
    nv = jnp.array([0.0, 4.0, 8.0])
    zero, one = jnp.float32(0.0), jnp.float32(1.0)
    truncated = jnp.array([0.0, 1.0, 0.0])
    adv, ret = ops.gae(r, v, nv, jnp.zeros(3), truncated, jnp.float32(0.5), one)
    # Step 2 (the rollout's last) bootstraps: 1 + 0.5 * 8 = 5. Step 1 is cut by the time limit: 1 + 0.5 * 4 = 3,
    # and step 2's advantage does not flow back. Step 0: 1 + 0.5 * 0 + 0.5 * 3 = 2.5.
    np.testing.assert_allclose(adv, [2.5, 3.0, 5.0])
    np.testing.assert_allclose(ret, adv)
    # Terminated at step 1 instead: no bootstrap there, and the recursion stops too.
    adv, _ = ops.gae(r, v, nv, truncated, jnp.zeros(3), jnp.float32(0.5), one)
    np.testing.assert_allclose(adv, [1.5, 1.0, 5.0])
    # lam = 0 is the one-step TD error.
    adv, _ = ops.gae(r, v, nv, jnp.zeros(3), jnp.zeros(3), jnp.float32(0.5), zero)
    np.testing.assert_allclose(adv, r + 0.5 * nv)
    with pytest.raises(AssertionError):
        ops.gae(r[None], v[None], nv[None], r[None], r[None], jnp.float32(0.5), one)


def test_clipped_surrogate_known_values():
    eps = jnp.float32(0.2)
    # Ratios 1.5 and 0.5 with advantage 2: min(1.5 * 2, 1.2 * 2) = 2.4 and min(0.5 * 2, 0.8 * 2) = 1.
    log_ratio = jnp.log(jnp.array([1.5, 0.5]))
    loss = ops.ppo_clipped_surrogate(log_ratio, jnp.array([2.0, 2.0]), eps)
    assert float(loss) == pytest.approx(-(2.4 + 1.0) / 2, rel=1e-6)
    # Negative advantage -1: min(-1.5, -1.2) = -1.5 and min(-0.5, -0.8) = -0.8.
    loss = ops.ppo_clipped_surrogate(log_ratio, jnp.array([-1.0, -1.0]), eps)
    assert float(loss) == pytest.approx((1.5 + 0.8) / 2, rel=1e-6)
    # Clipped where the ratio has left the band in the advantage's direction: no gradient there.
    grad = jax.grad(lambda lr: ops.ppo_clipped_surrogate(lr, jnp.array([2.0, 2.0]), eps))(log_ratio)
    assert float(grad[0]) == 0.0 and float(grad[1]) == pytest.approx(-0.5 * 2.0 / 2, rel=1e-6)


def test_value_loss_clip_known_values():
    values, old, returns = jnp.array([2.0, 0.0]), jnp.array([0.0, 0.0]), jnp.array([3.0, 0.0])
    assert float(ops.ppo_value_loss(values, old, returns, None)) == pytest.approx(0.5 * (1.0 + 0.0) / 2)
    # Clipped at 0.5 around V_old: the clipped value 0.5 is 2.5 from R, so max(1, 6.25) = 6.25 counts.
    assert float(ops.ppo_value_loss(values, old, returns, jnp.float32(0.5))) == pytest.approx(0.5 * 6.25 / 2)
    # A value past R in the clip's direction keeps the unclipped (larger) error: max(1, 0) with V = 4, R = 3.
    assert float(ops.ppo_value_loss(jnp.array([4.0]), jnp.array([3.9]), jnp.array([3.0]),
                                    jnp.float32(0.5))) == pytest.approx(0.5 * 1.0)


def test_running_stats_merge_equals_the_statistics_of_the_whole():
    rng = np.random.default_rng(1)
    parts = [rng.normal(loc=3.0, scale=s, size=(n, 4)).astype(np.float32) for n, s in ((5, 1.0), (17, 2.0), (1, 1.0))]
    whole = np.concatenate(parts)
    folded = init_stats(4)
    for part in parts:
        folded = update(folded, jnp.asarray(part))
    assert float(folded.count) == len(whole)
    np.testing.assert_allclose(folded.mean, whole.mean(0), rtol=1e-5)
    np.testing.assert_allclose(folded.variance, whole.var(0), rtol=1e-4)
    # Gathered apart (two seeds, two devices) and merged: the same statistics, in either order.
    a = update(init_stats(4), jnp.asarray(parts[0]))
    b = update(update(init_stats(4), jnp.asarray(parts[1])), jnp.asarray(parts[2]))
    for merged in (merge(a, b), merge(b, a)):
        np.testing.assert_allclose(merged.mean, whole.mean(0), rtol=1e-5)
        np.testing.assert_allclose(merged.variance, whole.var(0), rtol=1e-4)
    # An empty side changes nothing; normalising by empty statistics is the identity (up to clipping).
    np.testing.assert_allclose(merge(init_stats(4), a).mean, a.mean)
    x = jnp.asarray(parts[0])
    np.testing.assert_allclose(normalize(init_stats(4), x), x, rtol=1e-6)
    z = normalize(folded, jnp.asarray(whole))
    np.testing.assert_allclose(np.mean(np.asarray(z), 0), 0.0, atol=1e-4)
    np.testing.assert_allclose(np.std(np.asarray(z), 0), 1.0, rtol=1e-3)
    assert float(jnp.max(jnp.abs(normalize(folded, jnp.full((1, 4), 1e6))))) == 10.0


def test_gaussian_log_prob_and_entropy_match_scipy():
    from scipy import stats

    from spgjax.agents.ppo import gaussian_entropy, gaussian_log_prob

    a, mean, log_std = np.array([[0.3, -1.2]]), np.array([[0.0, -1.0]]), np.array([[-0.5, 0.2]])
    want = stats.norm.logpdf(a, mean, np.exp(log_std)).sum(-1)
    np.testing.assert_allclose(gaussian_log_prob(jnp.asarray(a), jnp.asarray(mean), jnp.asarray(log_std)), want,
                               rtol=1e-5)
    np.testing.assert_allclose(gaussian_entropy(jnp.asarray(log_std)), stats.norm.entropy(0, np.exp(log_std)).sum(-1),
                               rtol=1e-5)


def test_ppo_learns_a_contextual_bandit():
    """One-step episodes: the state is +-1 and the reward -(a - s/2)^2, so the best action is s/2. A few dozen
    rollouts of PPO's update move the deterministic policy there, for both states."""
    from spgjax.agents.ppo import Rollout, make_ppo
    from spgjax.config import HParams

    ppo = make_ppo(1, 1, policy_hidden=(16,), value_hidden=(16,), epochs=4, minibatches=4)
    hyper = HParams(actor_lr=3e-3, critic_lr=3e-3, entropy_coef=0.0, max_grad_norm=0.5)
    state = ppo.init(jax.random.key(0), hyper)
    steps, envs = 4, 32

    @jax.jit
    def iteration(state, key):
        obs_key, act_key, learn_key = jax.random.split(key, 3)
        obs = jnp.where(jax.random.bernoulli(obs_key, 0.5, (steps, envs, 1)), 1.0, -1.0)
        action, log_prob = jax.vmap(ppo.sample, in_axes=(None, 0, 0))(state, obs, jax.random.split(act_key, steps))
        value = jax.vmap(ppo.value, in_axes=(None, 0))(state, obs)
        reward = -jnp.square(jnp.clip(action[..., 0], -1, 1) - obs[..., 0] / 2)
        ones = jnp.ones((steps, envs))
        rollout = Rollout(obs=obs, action=action, log_prob=log_prob, value=value, next_value=0 * ones, reward=reward,
                          terminated=ones, truncated=0 * ones)
        return ppo.learn(state, rollout, hyper, learn_key)

    for key in jax.random.split(jax.random.key(1), 100):
        state, metrics = iteration(state, key)
    greedy = ppo.act(state, jnp.array([[1.0], [-1.0]]))[:, 0]
    np.testing.assert_allclose(greedy, [0.5, -0.5], atol=0.05)
    assert float(state.obs_stats.count) == 100 * steps * envs and int(state.num_updates) == 100 * 4 * 4
    assert {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"} <= set(metrics)
