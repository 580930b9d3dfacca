"""DDPG-Lag and TD3-Lag (spgjax/agents/lagrangian.py): the cost critic against analytic Q^c on a cost probe, the
multiplier on a scripted cost stream, the actor objective at known values, and determinism, vmap over seeds and
an interrupted run against an uninterrupted one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import check_deterministic_resumable_vmapped, probe_config
from spgjax import make_train, ops
from spgjax.agents.base import EndedEpisodes
from spgjax.agents.multiplier import RECENT_EPISODES, MultiplierState, observe_episodes, recent_episode_cost
from spgjax.agents.base import init_optimizer
from spgjax.envs import VecEnv
from spgjax.envs.probes import CostCountdown, CostlyAction

# The probe env object is handed to make_train; "pointgoal1" only passes the cost-env check of validation.
COST_PROBE = dict(env="pointgoal1")


def _train(probe, algo="td3-lag", chunks=None, **overrides):
    config, hparams = probe_config(algo, **{**COST_PROBE, **overrides})
    trainer = make_train(config, env=VecEnv(probe, config.episode_length))
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk)
    metrics = []
    for _ in range(chunks or config.num_chunks):
        state, m = chunk(state)
        metrics.append(m)
    return trainer, state, metrics


def _qc(trainer, state, obs):
    # The cost critic shares the reward critic's layout: the same networks' apply reads its parameters.
    cost_params = state.agent.cost_critic.params
    obs = jnp.asarray(obs, jnp.float32)
    return np.asarray(trainer.networks.q1_apply(cost_params, obs, jnp.zeros((obs.shape[0], 1))))


@pytest.mark.parametrize("cost_gamma, signal, scale", [(0.4, "indicator", 1.0), (0.95, "indicator", 1.0),
                                                       (0.95, "cost_hazards", 0.5)])
def test_cost_critic_learns_the_analytic_value(cost_gamma, signal, scale):
    """Q^c(t) = sum_{k < 4 - t} gamma_c^k on CostCountdown (x 0.5 for its constraint signal), within 0.05."""
    trainer, state, _ = _train(CostCountdown(), cost_gamma=cost_gamma, cost_signal=signal, cost_critic_lr=1e-3,
                               lambda_lr=1e-9)
    obs = np.array([[0.0], [0.25], [0.5], [0.75]])
    truth = scale * np.asarray(CostCountdown.qc(obs, None, cost_gamma))
    np.testing.assert_allclose(_qc(trainer, state, obs), truth, atol=0.05)


@pytest.mark.parametrize("floor, critics", [(False, 1), (True, 1), (False, 2)])
def test_cost_critic_targets_known_values(floor, critics):
    """One cost critic step against its loss computed by hand: y_c = c + gamma_c (1 - d) Q^c'(s', a') with Q^c' the
    largest of the --cost-critics targets' values, and with --cost-critic-floor max(Q^c', 0); the loss sums the
    critics' weighted squared errors. The target networks' output bias is set to -3 so that every Q^c' is negative:
    the floor then leaves y_c = c."""
    from spgjax.agents.cost_critic import make_cost_critic
    from spgjax.replay import Transition

    config, _ = probe_config("td3-lag", **COST_PROBE, cost_critic_floor=floor, cost_critics=critics)
    critic = make_cost_critic(config, VecEnv(CostCountdown(), config.episode_length))
    state = critic.init(jax.random.key(1), jnp.float32(1e-3))
    out_layer = sorted(state.target_params["params"])[-1]  # Dense_N, the head, sorts last
    target = jax.tree.map(lambda p: p, state.target_params)
    target["params"][out_layer]["bias"] = jnp.full_like(target["params"][out_layer]["bias"], -3.0)
    state = state.replace(target_params=target)
    obs = jnp.array([[0.0], [0.25], [0.5], [0.75]])
    batch = Transition(obs=obs, action=jnp.zeros((4, 1)), reward=jnp.zeros(4), next_obs=obs + 0.25,
                       terminated=jnp.array([0.0, 0.0, 0.0, 1.0]), cost=jnp.array([1.0, 0.0, 1.0, 1.0]),
                       constraints=jnp.zeros((4, 1)))
    next_action = jnp.full((4, 1), 0.5)
    gamma = 0.9
    _, metrics = critic.update(state, batch, jnp.ones(4), next_action, jnp.float32(gamma))
    next_qcs = np.asarray(critic.networks.critic_apply(target, batch.next_obs, next_action))  # [N, B]
    assert next_qcs.shape == (critics, 4) and (next_qcs < 0).all()  # the case the floor is for
    if critics > 1:
        assert np.abs(next_qcs[0] - next_qcs[1]).min() > 1e-4  # independent initialisations: the max chooses
    bootstrap = next_qcs.max(axis=0)
    bootstrap = np.maximum(bootstrap, 0.0) if floor else bootstrap
    y = np.asarray(batch.cost) + gamma * (1.0 - np.asarray(batch.terminated)) * bootstrap
    qcs = np.asarray(critic.networks.critic_apply(state.params, obs, batch.action))
    loss = metrics["cost_critic_loss"]
    np.testing.assert_allclose(float(loss.value / loss.weight), np.sum(np.mean((qcs - y) ** 2, axis=1)), rtol=1e-5)
    np.testing.assert_allclose(float(metrics["qc_mean"].value / metrics["qc_mean"].weight), qcs[0].mean(), rtol=1e-5)
    if floor:
        np.testing.assert_allclose(y, np.asarray(batch.cost))


def _multiplier(value=0.0, lr=0.05):
    value = jnp.float32(value)
    return MultiplierState(value=value, opt_state=init_optimizer(value, lr),
                           recent_costs=jnp.zeros((RECENT_EPISODES,), jnp.float32), episodes_seen=jnp.int32(0),
                           integral=value, previous_cost=jnp.float32(0.0))


def test_multiplier_rises_above_the_limit_and_falls_back_to_zero():
    """A scripted stream of episode costs, 4 envs, one episode ending every step: 40 (over the limit of 25) for
    200 steps, then 0 for 400. lambda rises every step while J_c > d, then falls and stays clamped at 0."""
    step = jax.jit(observe_episodes)
    m = _multiplier()
    ended = jnp.array([1.0, 0.0, 0.0, 0.0])
    values = []
    for t in range(600):
        cost = 40.0 if t < 200 else 0.0
        m = step(m, EndedEpisodes(ended=ended, episode_return=jnp.zeros(4), episode_cost=jnp.full(4, cost)),
                 jnp.float32(25.0), jnp.bool_(True))
        values.append(float(m.value))
    values = np.asarray(values)
    assert np.all(np.diff(values[:200]) > 0) and values[199] > 1.0  # Adam: about lr per step
    # J_c is the mean of the last 10 episodes: it crosses below 25 within 10 steps of the change.
    assert values[215] < values[205] and values[-1] == 0.0 and np.all(values >= 0)
    assert float(recent_episode_cost(m)) == 0.0


def test_multiplier_waits_for_a_finished_episode_and_the_warm_up():
    m = _multiplier(value=0.5)
    none_ended = EndedEpisodes(ended=jnp.zeros(2), episode_return=jnp.zeros(2), episode_cost=jnp.zeros(2))
    m1 = observe_episodes(m, none_ended, jnp.float32(25.0), jnp.bool_(True))
    assert float(m1.value) == 0.5 and np.isnan(float(recent_episode_cost(m1)))
    one = EndedEpisodes(ended=jnp.array([0.0, 1.0]), episode_return=jnp.zeros(2), episode_cost=jnp.array([9.0, 30.0]))
    m2 = observe_episodes(m, one, jnp.float32(25.0), jnp.bool_(False))  # in the warm-up: recorded, not stepped
    assert float(m2.value) == 0.5 and float(recent_episode_cost(m2)) == 30.0 and int(m2.episodes_seen) == 1


def test_ring_keeps_the_last_ten_episodes():
    m = _multiplier()
    for cost in range(1, 14):  # 13 episodes, one at a time
        m = observe_episodes(m, EndedEpisodes(jnp.ones(1), jnp.zeros(1), jnp.full(1, float(cost))),
                             jnp.float32(25.0), jnp.bool_(False))
    assert float(recent_episode_cost(m)) == pytest.approx(np.mean(np.arange(4, 14)))


def test_lagrangian_actor_loss_known_values():
    q, qc = jnp.array([1.0, 3.0]), jnp.array([2.0, 0.0])
    # mean(-q + 3 qc) / 4 = mean(5, -3) / 4 = 0.25
    assert float(ops.lagrangian_actor_loss(q, qc, jnp.float32(3.0))) == pytest.approx(0.25)
    assert float(ops.lagrangian_actor_loss(q, qc, jnp.float32(0.0))) == pytest.approx(-2.0)  # DDPG's loss
    grad = jax.grad(lambda lam: ops.lagrangian_actor_loss(q, qc, lam))(jnp.float32(3.0))
    assert float(grad) == 0.0  # lambda is not trained by the actor loss
    assert float(jax.grad(ops.multiplier_loss)(jnp.float32(1.0), jnp.float32(40.0), jnp.float32(25.0))) == -15.0


@pytest.mark.parametrize("algo, method", [("ddpg-lag", "adam"), ("td3-lag", "pid")])
def test_deterministic_vmapped_and_resumable(algo, method, tmp_path):
    """Two runs of the same seed agree exactly; the seed vmapped beside another gives the same state to float
    rounding; a state checkpointed after one chunk and restored continues as the uninterrupted run."""
    overrides = dict(steps=600, eval_every=300, warmup_steps=150, lambda_lr=0.01, lambda_init=0.1,
                     lambda_method=method)
    config, hparams = probe_config(algo, **{**COST_PROBE, **overrides})
    a, ma = check_deterministic_resumable_vmapped(
        config, hparams, CostlyAction(), tmp_path,
        lambda agent: (agent.agent.actor_params, agent.cost_critic.params, agent.multiplier.value))
    assert float(a.agent.multiplier.value) != 0.1 and int(a.agent.multiplier.episodes_seen) == 600
    assert {"qc_mean", "cost_critic_loss", "lambda", "recent_episode_cost"} <= set(ma.agent)


def test_pid_multiplier_against_a_numpy_reference():
    """--lambda-method pid on a scripted stream (one episode ending every other step, costs 40 then 0) equals
    the controller computed by hand in numpy, and stays put on steps where no episode ended."""
    kp, ki, kd, limit = 0.1, 0.01, 0.01, 25.0
    m = _multiplier(value=0.0)
    step = jax.jit(lambda m, e: observe_episodes(m, e, jnp.float32(limit), jnp.bool_(True), "pid",
                                                 (jnp.float32(kp), jnp.float32(ki), jnp.float32(kd))))
    integral, previous, costs, expected, got = 0.0, None, [], [], []
    for t in range(40):
        ends = t % 2 == 0
        cost = 40.0 if t < 20 else 0.0
        m = step(m, EndedEpisodes(ended=jnp.array([float(ends)]), episode_return=jnp.zeros(1),
                                  episode_cost=jnp.array([cost])))
        if ends:
            costs.append(cost)
            j = np.mean(costs[-RECENT_EPISODES:])
            error = j - limit
            integral = max(0.0, integral + ki * error)
            lam = max(0.0, kp * error + integral + kd * max(0.0, j - (j if previous is None else previous)))
            previous = j
        expected.append(lam)
        got.append(float(m.value))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    assert max(got) > 1.0 and got[-1] == 0.0
