"""Safe-SPG (spgjax/search.py safe_spg_search, spgjax/agents/safe_spg.py): the safe search against a plain-numpy
Alg. 6 for each cost test and search mode over random critics, its edge cases, the kappa schedule, a learning
probe where the cost test must hold the actor back, and determinism, vmap over seeds and resume."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import check_deterministic_resumable_vmapped, probe_config, train_probe
from spgjax.agents.safe_spg import safe_margins
from spgjax.config import HParams
from spgjax.envs.probes import CostlyAction
from spgjax.search import COST_TESTS, safe_spg_search, spg_search

A = 3
_rng = np.random.default_rng(0)
W, WC = _rng.normal(size=(4, A)).astype(np.float32), _rng.normal(size=(4, A)).astype(np.float32)


def q_np(obs, a):  # a reward critic with its maximum at 0.9 tanh(obs W)
    return -np.sum((a - 0.9 * np.tanh(obs @ W)) ** 2, axis=-1)


def qc_np(obs, a):  # a cost critic, highest around another centre, in [0, 1]
    return np.exp(-np.sum((a - 0.9 * np.tanh(obs @ WC)) ** 2, axis=-1))


def q_jax(obs):
    centre = 0.9 * jnp.tanh(obs @ W)
    return lambda a: -jnp.sum((a - centre) ** 2, axis=-1)


def qc_jax(obs):
    centre = 0.9 * jnp.tanh(obs @ WC)
    return lambda a: jnp.exp(-jnp.sum((a - centre) ** 2, axis=-1))


def holds_np(test, qc_cand, qc_best, q_best, delta2):
    return {"relative": qc_cand < qc_best - delta2, "threshold": qc_cand < delta2,
            "literal": qc_cand < q_best - delta2}[test]


def numpy_alg6(obs, mu, stored, noise, sigma2, rounds, delta1, delta2, test):
    """Alg. 6 line by line (rounds = M), or in rounds of M/K candidates where the accepted one of highest Q is
    taken; candidates clipped before scoring. Returns (a*, accepted any, cost test turned down the top one)."""
    def accepted(cand, best):
        reward_ok = q_np(obs, cand) > q_np(obs, best) - delta1
        return reward_ok, reward_ok & holds_np(test, qc_np(obs, cand), qc_np(obs, best), q_np(obs, best), delta2)

    best, moved = mu.copy(), False
    reward_ok, ok = accepted(stored, best)
    rejected = bool(reward_ok and not ok)
    if ok:
        best, moved = stored.copy(), True
    for group in noise.reshape(rounds, -1, A):
        cands = np.clip(best + np.sqrt(sigma2) * group, -1.0, 1.0)
        reward_ok, ok = accepted(cands, best)
        top = int(np.argmax(q_np(obs, cands)))
        rejected |= bool(reward_ok[top] and not ok[top])
        if ok.any():
            j = int(np.argmax(np.where(ok, q_np(obs, cands), -np.inf)))
            best, moved = cands[j], True
    return best, moved, rejected


def _batch(key, batch=64, m=8):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    return (jax.random.normal(k1, (batch, 4)), jax.random.uniform(k2, (batch, A), minval=-1, maxval=1),
            jax.random.uniform(k3, (batch, A), minval=-1, maxval=1), jax.random.normal(k4, (batch, m, A)))


def _search(obs, mu, stored, noise, sigma2, rounds, delta1, delta2, test):
    f = lambda o, m, s, n: safe_spg_search(q_jax(o), qc_jax(o), m, s, n, jnp.float32(sigma2), rounds,  # noqa: E731
                                           jnp.float32(delta1), jnp.float32(delta2), test)
    return jax.vmap(f)(obs, mu, stored, noise)


@pytest.mark.parametrize("test", COST_TESTS)
@pytest.mark.parametrize("rounds", [8, 2, 1])
def test_safe_search_equals_numpy_alg6(test, rounds):
    obs, mu, stored, noise = _batch(jax.random.key(rounds))
    # delta2 suits each reading's scale: Q^c in [0, 1] against itself, as a threshold, and against Q <= 0.
    delta1, delta2 = 0.2, {"relative": 0.05, "threshold": 0.5, "literal": -1.5}[test]
    result = _search(obs, mu, stored, noise, 0.3, rounds, delta1, delta2, test)
    moved_rows = rejected_rows = 0
    for i in range(obs.shape[0]):
        best, moved, rejected = numpy_alg6(*(np.asarray(x[i]) for x in (obs, mu, stored, noise)), 0.3, rounds,
                                           delta1, delta2, test)
        np.testing.assert_allclose(result.action[i], best, atol=1e-6)
        assert bool(result.improved[i]) == moved and bool(result.cost_rejected[i]) == rejected
        np.testing.assert_allclose(result.qc_best[i], qc_np(np.asarray(obs[i]), best), rtol=1e-5, atol=1e-6)
        moved_rows, rejected_rows = moved_rows + moved, rejected_rows + rejected
    # Not vacuous: the cost test both let candidates through and turned some down.
    assert 0 < moved_rows < obs.shape[0] and rejected_rows > 0


def test_no_candidate_passes_keeps_mu():
    obs, mu, stored, noise = _batch(jax.random.key(3))
    # threshold -1: Q^c >= 0 never passes, so a* = mu(s) in every row, and the reward-best is turned down.
    result = _search(obs, mu, stored, noise, 0.3, 8, 10.0, -1.0, "threshold")
    np.testing.assert_array_equal(result.action, mu)
    assert not np.any(result.improved) and np.all(result.cost_rejected)


def test_stored_action_taken_when_it_passes():
    obs = jnp.zeros((4,))
    centre = np.zeros(A)  # q's maximiser at obs 0
    mu, stored = jnp.asarray(centre + 0.5), jnp.asarray(centre)
    result = safe_spg_search(q_jax(obs), qc_jax(obs), mu, stored, jnp.zeros((4, A)), jnp.float32(0.1), 4,
                             jnp.float32(0.0), jnp.float32(2.0), "threshold")
    np.testing.assert_allclose(result.action, stored)  # zero noise: candidates equal best and are not > it
    assert bool(result.improved) and not bool(result.cost_rejected)


@pytest.mark.parametrize("rounds", [8, 2])
def test_delta1_zero_and_a_test_that_always_holds_is_spg_search(rounds):
    obs, mu, stored, noise = _batch(jax.random.key(7))
    safe = _search(obs, mu, stored, noise, 0.3, rounds, 0.0, 1e9, "threshold")
    plain = jax.vmap(lambda o, m, s, n: spg_search(q_jax(o), m, s, n, jnp.float32(0.3), rounds))(obs, mu, stored,
                                                                                                  noise)
    np.testing.assert_array_equal(safe.action, plain.action)
    np.testing.assert_array_equal(safe.improved, plain.improved)
    assert not np.any(safe.cost_rejected)


def test_kappa_schedule_values():
    hp = HParams(safe_delta1=0.05, kappa_start=0.9, kappa_end=0.5, kappa_decay_steps=1000.0)
    for t, kappa in ((0, 0.9), (500, 0.7), (1000, 0.5), (5000, 0.5)):
        delta1, delta2 = safe_margins(hp, jnp.int32(t))
        assert float(delta2) == pytest.approx(0.05 / 0.9)
        assert float(delta1) == pytest.approx(kappa * 0.05 / 0.9, rel=1e-6)
    assert float(safe_margins(hp, jnp.int32(0))[0]) == pytest.approx(0.05)  # delta1 starts at --safe-delta1
    # --kappa-end 0 --kappa-decay-steps 1: no reward margin from the first update on, the cost threshold kept.
    none = HParams(safe_delta1=0.05, kappa_start=0.9, kappa_end=0.0, kappa_decay_steps=1.0)
    for t in (1, 2, 10_000):
        delta1, delta2 = safe_margins(none, jnp.int32(t))
        assert float(delta1) == 0.0 and float(delta2) == pytest.approx(0.05 / 0.9)


COST_PROBE = dict(env="pointgoal1", steps=3000, eval_every=1000, warmup_steps=300, spg_samples=8, batch_size=64,
                  actor_hidden=(32, 32), critic_hidden=(32, 32), sigma2_start=0.3)


def test_cost_test_holds_the_actor_back_on_a_costly_action():
    """CostlyAction: reward a, cost 1 where a > 0. SPG's search drives mu(s) to 1. Safe-SPG with the threshold
    test (Q^c < delta2 = 0.5) turns down every candidate the cost critic calls costly, so mu(s) stays at or
    below about 0; with the learned Q^c's slope near 0 the boundary is soft, hence the margin of 0.15."""
    obs = jnp.zeros((1, 1))
    trainer, state, _, _ = train_probe(CostlyAction(), "spg", **COST_PROBE)
    assert float(trainer.networks.actor_apply(state.agent.actor_params, obs)[0, 0]) > 0.8
    trainer, state, _, _ = train_probe(CostlyAction(), "safe-spg", cost_test="threshold", safe_delta1=0.45,
                                       kappa_start=0.9, kappa_end=0.9, cost_gamma=0.4, **COST_PROBE)
    assert float(trainer.networks.actor_apply(state.agent.actor_params, obs)[0, 0]) < 0.15


def test_deterministic_vmapped_and_resumable_with_actor_warmup(tmp_path):
    """Two runs of the same seed agree exactly, vmapped seeds agree with single ones, a resumed run equals the
    uninterrupted one; in the actor's warm-up the actor stays as initialised while both critics train."""
    config, hparams = probe_config("safe-spg", env="pointgoal1", steps=600, eval_every=300, warmup_steps=150,
                                   spg_samples=4, search="chunked", search_rounds=2, actor_warmup_updates=200,
                                   cost_test="literal", safe_objective="spgr")
    a, metrics = check_deterministic_resumable_vmapped(
        config, hparams, CostlyAction(), tmp_path,
        lambda agent: (agent.agent.actor_params, agent.cost_critic.params, agent.agent.critic_params))
    assert {"qc_mean", "cost_critic_loss", "cost_rejected", "qc_astar", "delta1", "improved"} <= set(metrics.agent)
    assert np.isfinite(float(metrics.agent["cost_rejected"]))  # the actor trained in the second chunk

    from spgjax import make_train
    from spgjax.envs import VecEnv

    warm_config, _ = probe_config("safe-spg", env="pointgoal1", steps=300, eval_every=300, warmup_steps=150,
                                  spg_samples=4, actor_warmup_updates=1000)
    trainer = make_train(warm_config, env=VecEnv(CostlyAction(), warm_config.episode_length))
    start = jax.jit(trainer.init)(jax.random.key(0), hparams)
    end, m = jax.jit(trainer.chunk)(start)
    jax.tree.map(np.testing.assert_array_equal, end.agent.agent.actor_params, start.agent.agent.actor_params)
    assert np.isnan(float(m.agent["actor_loss"]))  # no actor update: its metric has no weight
    for before, after in ((start.agent.cost_critic.params, end.agent.cost_critic.params),
                          (start.agent.agent.critic_params, end.agent.agent.critic_params),
                          (start.agent.agent.target_critic_params, end.agent.agent.target_critic_params),
                          (start.agent.cost_critic.target_params, end.agent.cost_critic.target_params)):
        assert not all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(before), jax.tree.leaves(after)))


def test_ablation_report_on_synthetic_groups(tmp_path):
    """safety_pointgoal1_report.py on hand-made Safe-SPG groups: the 3 x 3 table holds each cell's seed means and
    stds, the diagnostics are the last evaluation's, the default follows the stated rule, and the figure is
    written."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(root, "experiments"))
    from safety_pointgoal1_report import choose_default

    def group(name, returns, costs):
        path = tmp_path / name
        path.mkdir()
        members = [dict(member=name, seed=i, returns=[r, r], costs=[c, c]) for i, (r, c) in enumerate(zip(returns, costs))]
        (path / "final.json").write_text(json.dumps(dict(
            group=name, algo="safe-spg", step=200, steps_planned=200, seeds=len(returns), num_envs=2, device="cpu",
            jax="0", date="2026-12-16", wall_s=1.0, command="c", members=members)))
        header = "member,seed,step,test_return,test_cost,cost_rejected,improved,qc_mean,qc_astar"
        rows = [f"{name},{i},{step},{r},{c},{0.5 if step == 200 else 0.9},0.25,0.1,0.05"
                for step in (100, 200) for i, (r, c) in enumerate(zip(returns, costs))]
        (path / "metrics.csv").write_text("\n".join([header] + rows) + "\n")

    group("safe-relative-dpg", [1.0, 3.0], [10.0, 30.0])   # mean cost 20: within the limit
    group("safe-threshold-spg", [6.0, 8.0], [20.0, 40.0])  # higher return, mean cost 30: over it
    result = subprocess.run([sys.executable, os.path.join(root, "experiments", "safety_pointgoal1_report.py"),
                             str(tmp_path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "report.md").read_text()
    assert "| relative | 2.00 ± 1.00 / 20.0 ± 10.0 (0.50) | - | - |" in report
    assert "| threshold | - | 7.00 ± 1.00 / 30.0 ± 10.0 (0.50) | - |" in report
    assert "| relative | dpg | 0.500 | 0.250 | 0.100 | 0.050 |" in report  # the last evaluation's, not the first's
    assert "**cost test `relative`, objective `dpg`** (from 2 of the 9 cells)" in report
    assert (tmp_path / "ablation.png").stat().st_size > 10_000
    # The rule's other branch: no cell within the limit gives the lowest mean cost, whatever the returns.
    cell, why = choose_default({("literal", "spgr"): ([9.0], [40.0]), ("threshold", "dpg"): ([0.0], [30.0])})
    assert cell == ("threshold", "dpg") and "lowest mean cost" in why


def test_search_probe_figures_on_analytic_critics():
    """experiments/safe_search_probe.py's figures from the training op's search over the analytic critics above:
    with a reward margin larger than Q's spread the accepted a* is often rated below mu(s) (the drift the probe
    measures), never with margin 0 or SPG's search; Q(s, a*) as the search reports it is the critic's at a*."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(root, "experiments"))
    from safe_search_probe import VARIANTS, search_stats, variant_settings

    batch, samples = 512, 16
    keys = jax.random.split(jax.random.key(3), 3)
    obs = jax.random.normal(keys[0], (batch, 4))
    mu = 0.9 * jnp.tanh(obs @ W) + 0.05 * jax.random.normal(keys[1], (batch, A))  # near Q's maximum
    stored = jnp.clip(jax.random.normal(keys[2], (batch, A)), -1, 1)
    noise = jax.random.normal(jax.random.key(4), (batch, samples, A))
    q_batch = lambda a: -jnp.sum((a - 0.9 * jnp.tanh(obs @ W)) ** 2, axis=-1)  # noqa: E731
    qc_batch = lambda a: jnp.exp(-jnp.sum((a - 0.9 * jnp.tanh(obs @ WC)) ** 2, axis=-1))  # noqa: E731
    figures = {}
    for name in VARIANTS:
        test, d1, d2 = variant_settings(name, "threshold", 0.5, 0.6)
        def row(o, m, s, n, d1=d1, d2=d2, test=test):
            return safe_spg_search(q_jax(o), qc_jax(o), m, s, n, jnp.float32(0.3), samples, jnp.float32(d1),
                                   jnp.float32(d2), test)

        found = jax.vmap(row)(obs, mu, stored, noise)
        figures[name] = stats = search_stats(found, q_batch, qc_batch, mu)
        assert stats["q_check"] < 1e-5
        assert stats["moved"] == pytest.approx(float(jnp.mean(found.improved)))
    assert figures["as run"]["q_below"] > 0.2 and figures["as run"]["q_gain"] < 0
    for name in ("margin 0", "spg"):
        assert figures[name]["q_below"] == 0 and figures[name]["q_gain"] >= 0
    assert figures["spg"]["rejected"] == 0 and figures["as run"]["rejected"] > 0
    assert variant_settings("relative", "threshold", 0.5, 0.6) == ("relative", 0.5, 0.6)
