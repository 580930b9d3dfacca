"""Probe environments whose Q values are known in closed form (the habit of Rejax's tests/environments.py).

Each has brax's ``Env`` interface (``reset(key) -> State``, ``step(state, action) -> State``,
``observation_size``, ``action_size``), so it runs through the same ``VecEnv`` and training loop as a real
task. A learner that cannot fit these has a bug in its targets, bootstrapping or loss, not a tuning problem.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State


class _Probe:
    observation_size = 1
    action_size = 1

    def _state(self, obs, reward, done, t):
        return State(pipeline_state=None, obs=jnp.reshape(obs, (1,)).astype(jnp.float32),
                     reward=jnp.float32(reward), done=jnp.float32(done), metrics={}, info={"t": jnp.int32(t)})


class ConstantReward(_Probe):
    """One step, reward 1, then termination. Q(s, a) = 1."""

    def reset(self, key):
        return self._state(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        return self._state(0.0, 1.0, 1.0, 1)

    @staticmethod
    def q(obs, action, gamma):
        return jnp.ones(obs.shape[:-1])


class ObservationReward(_Probe):
    """obs = +1 or -1 at random, reward = obs, then termination. Q(s, a) = s."""

    def reset(self, key):
        return self._state(jnp.where(jax.random.bernoulli(key), 1.0, -1.0), 0.0, 0.0, 0)

    def step(self, state, action):
        return self._state(state.obs[0], state.obs[0], 1.0, 1)

    @staticmethod
    def q(obs, action, gamma):
        return obs[..., 0]


class TwoStep(_Probe):
    """obs 0, then obs 1 with reward 0, then reward 1 and termination. Q(0, a) = gamma, Q(1, a) = 1."""

    def reset(self, key):
        return self._state(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        t = state.info["t"] + 1
        return self._state(1.0, jnp.where(t == 2, 1.0, 0.0), jnp.where(t == 2, 1.0, 0.0), t)

    @staticmethod
    def q(obs, action, gamma):
        return jnp.where(obs[..., 0] > 0.5, 1.0, gamma)


class ActionReward(_Probe):
    """One step, reward 1 - (a - 0.5)^2, then termination. Q(s, a) = 1 - (a - 0.5)^2; the best action is 0.5."""

    best_action = 0.5

    def reset(self, key):
        return self._state(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        return self._state(0.0, 1.0 - (action[0] - self.best_action) ** 2, 1.0, 1)

    @staticmethod
    def q(obs, action, gamma):
        return 1.0 - (action[..., 0] - ActionReward.best_action) ** 2


class Endless(_Probe):
    """obs 0, reward 1 every step, never terminates: only the time limit ends an episode.

    Bootstrapping through truncation gives Q = 1 / (1 - gamma) everywhere; a learner that treats the time
    limit as termination learns less (and, since obs carries no time, a blend of the two).
    """

    def reset(self, key):
        return self._state(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        return self._state(0.0, 1.0, 0.0, state.info["t"] + 1)

    @staticmethod
    def q(obs, action, gamma):
        return jnp.full(obs.shape[:-1], 1.0 / (1.0 - gamma))


class Countdown(_Probe):
    """obs = t / 4 for t = 0..3, reward 1 every step, terminates after 4 steps. Q(t) = sum_{k < 4 - t} gamma^k."""

    def reset(self, key):
        return self._state(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        t = state.info["t"] + 1
        return self._state(t / 4.0, 1.0, jnp.where(t >= 4, 1.0, 0.0), t)

    @staticmethod
    def q(obs, action, gamma):
        remaining = 4.0 - 4.0 * obs[..., 0]
        return (1.0 - gamma ** remaining) / (1.0 - gamma)


class CostCountdown(_Probe):
    """Countdown's episode with costs instead of rewards: obs = t / 4, reward 0, cost indicator 1 and constraint
    signal 0.5 every step, termination after 4 steps. Q^c(t) = sum_{k < 4 - t} gamma_c^k for the indicator, half
    that for the signal (named as PointGoal's hazard signal, so that --cost-signal accepts it)."""

    constraint_names = ("cost_hazards",)

    def _costly(self, obs, t, done):
        state = self._state(obs, 0.0, done, t)
        return state.replace(info={**state.info, "cost": jnp.float32(1.0), "cost_hazards": jnp.float32(0.5)})

    def reset(self, key):
        return self._costly(0.0, 0, 0.0)

    def step(self, state, action):
        t = state.info["t"] + 1
        return self._costly(t / 4.0, t, jnp.where(t >= 4, 1.0, 0.0))

    @staticmethod
    def qc(obs, action, gamma_c):
        return Countdown.q(obs, action, gamma_c)


class CostlyAction(_Probe):
    """One step, reward a, cost indicator 1 where a > 0, then termination. Unconstrained, the best action is 1 (cost
    1 per episode); under a budget below 1 a Lagrangian learner must keep a at or below 0."""

    constraint_names = ("cost_hazards",)

    def _costly(self, reward, cost, done, t):
        state = self._state(0.0, reward, done, t)
        return state.replace(info={**state.info, "cost": jnp.float32(cost), "cost_hazards": jnp.float32(cost)})

    def reset(self, key):
        return self._costly(0.0, 0.0, 0.0, 0)

    def step(self, state, action):
        return self._costly(action[0], jnp.where(action[0] > 0, 1.0, 0.0), 1.0, 1)


class SafetyCorridor(_Probe):
    """obs = x, starting at 0; x' = x + 0.1 a; reward a; cost indicator 1 where x' > 0.5; termination after 10
    steps. Unconstrained, the best policy is a = 1 (x reaches 1.0, costing the last 5 steps). Its Safety Layer
    signal c(s) = x - (0.5 - margin) changes by exactly g^T a with g = 0.1 (``g``), so a fitted g must recover
    it, and the layer's correction keeps x <= 0.5 - margin: no cost."""

    g = 0.1
    limit = 0.5
    episode_steps = 10
    safety_signal_names = ("x_limit",)

    def _corridor(self, x, reward, t):
        state = self._state(x, reward, jnp.where(t >= self.episode_steps, 1.0, 0.0), t)
        return state.replace(info={**state.info, "cost": (x > self.limit).astype(jnp.float32)})

    def reset(self, key):
        return self._corridor(jnp.float32(0.0), 0.0, 0)

    def step(self, state, action):
        t = state.info["t"] + 1
        return self._corridor(state.obs[0] + self.g * action[0], action[0], t)

    def safety_signals(self, obs, margin, lookahead):
        del lookahead  # the dynamics have no velocity
        return obs[:1] - (self.limit - margin)


PROBES = {cls.__name__: cls for cls in (ConstantReward, ObservationReward, TwoStep, ActionReward, Endless, Countdown)}
COST_PROBES = {cls.__name__: cls for cls in (CostCountdown, CostlyAction, SafetyCorridor)}
