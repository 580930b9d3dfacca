"""DDPG, TD3, SPG, SPG+TD3 and SPGR+TD3 learn Q within 0.1 of its analytic value on probe environments."""

import numpy as np
import pytest

from helpers import q1, train_probe
from spgjax.envs import probes
from spgjax.registry import ALGORITHMS

# The reward-only algorithms: the cost-aware ones (needs_cost) run on constrained envs only and have their own
# probes (tests/test_lagrangian.py).
ALGOS = [a.name for a in ALGORITHMS if a.family == "off-policy" and not a.needs_cost]
GRID = np.linspace(-1.0, 1.0, 9)[:, None]


def _check(trainer, state, obs, actions, truth, tol=0.1):
    learned = np.asarray(q1(trainer, state, obs, actions))
    np.testing.assert_allclose(learned, truth, atol=tol)


@pytest.mark.parametrize("algo", ALGOS)
def test_constant_reward(algo):
    trainer, state, *_ = train_probe(probes.ConstantReward(), algo)
    _check(trainer, state, np.zeros((9, 1)), GRID, np.ones(9))


@pytest.mark.parametrize("algo", ALGOS)
def test_observation_dependent_reward(algo):
    trainer, state, *_ = train_probe(probes.ObservationReward(), algo)
    obs = np.array([[1.0], [-1.0], [1.0], [-1.0]])
    _check(trainer, state, obs, np.array([[0.0], [0.0], [0.7], [-0.7]]), obs[:, 0])


@pytest.mark.parametrize("algo", ALGOS)
def test_two_step_discounting(algo):
    gamma = 0.7
    trainer, state, *_ = train_probe(probes.TwoStep(), algo, gamma=gamma)
    obs = np.array([[0.0], [1.0], [0.0], [1.0]])
    _check(trainer, state, obs, np.array([[0.0], [0.0], [0.5], [-0.5]]), [gamma, 1.0, gamma, 1.0])


@pytest.mark.parametrize("algo", ALGOS)
def test_action_dependent_reward(algo):
    trainer, state, *_ = train_probe(probes.ActionReward(), algo)
    actions = np.linspace(-0.5, 1.0, 7)[:, None]
    _check(trainer, state, np.zeros((7, 1)), actions, probes.ActionReward.q(None, actions, None))
    # The actor found the maximiser.
    best = float(trainer.networks.actor_apply(state.agent.actor_params, np.zeros((1, 1), np.float32))[0, 0])
    assert abs(best - probes.ActionReward.best_action) < 0.1


@pytest.mark.parametrize("algo", ALGOS)
def test_bootstraps_through_truncation(algo):
    # Reward 1 forever, episodes cut by the time limit (10 steps): Q = 1 / (1 - gamma) = 2 at every step.
    # Treating the limit as termination would pull Q down towards 1.8 (an average over steps to the limit).
    trainer, state, *_ = train_probe(probes.Endless(), algo, gamma=0.5)
    _check(trainer, state, np.zeros((9, 1)), GRID, np.full(9, 2.0), tol=0.05)


@pytest.mark.parametrize("algo", ALGOS)
def test_termination_is_not_bootstrapped(algo):
    gamma = 0.9
    trainer, state, *_ = train_probe(probes.Countdown(), algo, gamma=gamma)
    obs = np.array([[0.0], [0.25], [0.5], [0.75]])
    _check(trainer, state, obs, np.zeros((4, 1)), probes.Countdown.q(obs, None, gamma))


@pytest.mark.parametrize("probe", [probes.TwoStep, probes.ActionReward])
def test_prioritised_spg_learns(probe):
    gamma = 0.7
    trainer, state, *_ = train_probe(probe(), "spg", per=True, gamma=gamma)
    if probe is probes.TwoStep:
        obs = np.array([[0.0], [1.0]])
        _check(trainer, state, obs, np.zeros((2, 1)), [gamma, 1.0])
    else:
        actions = np.linspace(-0.5, 1.0, 7)[:, None]
        _check(trainer, state, np.zeros((7, 1)), actions, probes.ActionReward.q(None, actions, None))
