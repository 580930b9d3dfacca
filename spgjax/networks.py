"""Actor and critic networks (flax.linen) and a factory with the thesis' sizes as defaults."""

from __future__ import annotations

from typing import NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


def relu_layers(x: jax.Array, hidden: Sequence[int]) -> jax.Array:
    """Dense layers of the given widths, each followed by a ReLU (inside an ``nn.compact`` method)."""
    for width in hidden:
        x = nn.relu(nn.Dense(width)(x))
    return x


class Actor(nn.Module):
    """Deterministic policy mu(s) in [-1, 1]^A: hidden ReLU layers, tanh output."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs: jax.Array, squash: bool = True) -> jax.Array:
        """mu(s); with ``squash=False`` the output layer's pre-activation z, mu(s) = tanh(z)."""
        # The hidden layers are built first, so they are Dense_0.. and the output layer the last: flax names
        # layers in the order they are made, and nn.Dense(...)(relu_layers(...)) would make the output Dense_0,
        # changing every parameter's name and initial value (and breaking older checkpoints' restore).
        hidden = relu_layers(obs, self.hidden)
        preactivation = nn.Dense(self.action_size)(hidden)
        return jnp.tanh(preactivation) if squash else preactivation


class Critic(nn.Module):
    """Q(s, a): hidden ReLU layers, the action concatenated before layer ``action_layer``.

    ``action_layer = 0`` joins state and action at the input (TD3); ``action_layer = 1`` joins the action
    after the first layer, as in the DDPG paper and the thesis' DDPG/SPG critic (s -> 400, [., a] -> 300 -> 1).
    """

    hidden: Sequence[int]
    action_layer: int = 0

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = obs
        for i, width in enumerate(self.hidden):
            if i == self.action_layer:
                x = jnp.concatenate([x, action], axis=-1)
            x = nn.relu(nn.Dense(width)(x))
        if self.action_layer == len(self.hidden):
            x = jnp.concatenate([x, action], axis=-1)
        return nn.Dense(1)(x)[..., 0]


class Networks(NamedTuple):
    """Pure functions over parameters. Critic parameters carry a leading ensemble axis of ``num_critics``."""

    actor_init: callable
    actor_apply: callable  # (params, obs) -> action
    actor_preactivation: callable  # (params, obs) -> z, the output layer before its tanh (action = tanh(z))
    critic_init: callable  # key -> params with leading axis num_critics
    critic_apply: callable  # (params, obs, action) -> q [num_critics, ...]
    num_critics: int
    q1_apply: callable  # (params, obs, action) -> Q_1 [...]: the first critic alone


def make_networks(obs_size: int, action_size: int, actor_hidden: Sequence[int] = (400, 300),
                  critic_hidden: Sequence[int] = (400, 300), critic_action_layer: int = 1,
                  num_critics: int = 1) -> Networks:
    """Defaults are the thesis' DDPG/SPG networks (Alg. 3 and Table 7.2)."""
    actor = Actor(hidden=tuple(actor_hidden), action_size=action_size)
    critic = Critic(hidden=tuple(critic_hidden), action_layer=critic_action_layer)
    dummy_obs = jnp.zeros((1, obs_size))
    dummy_action = jnp.zeros((1, action_size))

    def actor_init(key):
        return actor.init(key, dummy_obs)

    def critic_init(key):
        # Independent initialisations, stacked: one vmapped apply evaluates every critic.
        return jax.vmap(lambda k: critic.init(k, dummy_obs, dummy_action))(jax.random.split(key, num_critics))

    def critic_apply(params, obs, action):
        return jax.vmap(critic.apply, in_axes=(0, None, None))(params, obs, action)

    def q1_apply(params, obs, action):
        # Q_1 from the first critic's parameters only. critic_apply(...)[0] would evaluate every critic and
        # keep one: XLA does not drop the others, so TD3's actor loss and the SPG search paid for Q_2 too.
        return critic.apply(jax.tree.map(lambda p: p[0], params), obs, action)

    def actor_preactivation(params, obs):
        return actor.apply(params, obs, squash=False)

    return Networks(actor_init=actor_init, actor_apply=actor.apply, actor_preactivation=actor_preactivation,
                    critic_init=critic_init,
                    critic_apply=critic_apply, num_critics=num_critics, q1_apply=q1_apply)


class Sensitivity(nn.Module):
    """g(s; w) of one constraint (the Safety Layer's eq. 5.3): how its signal changes per unit of each action
    component. Hidden ReLU layers, a linear output of size A."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        hidden = relu_layers(obs, self.hidden)  # first: see Actor
        return nn.Dense(self.action_size)(hidden)


class SensitivityNetworks(NamedTuple):
    """K independent g(s; w_i), one per constraint, their parameters stacked on a leading axis K."""

    init: callable  # key -> params [K, ...]
    apply: callable  # (params, obs [..., O]) -> g [..., K, A]
    num_constraints: int


def make_sensitivity_networks(obs_size: int, action_size: int, num_constraints: int,
                              hidden: Sequence[int] = (10, 10)) -> SensitivityNetworks:
    """Dalal et al. 2018 fit one network per constraint; the default [10, 10] is the public re-implementations'."""
    model = Sensitivity(hidden=tuple(hidden), action_size=action_size)
    dummy_obs = jnp.zeros((1, obs_size))

    def init(key):
        return jax.vmap(lambda k: model.init(k, dummy_obs))(jax.random.split(key, num_constraints))

    def apply(params, obs):
        g = jax.vmap(model.apply, in_axes=(0, None))(params, obs)  # [K, ..., A]
        return jnp.moveaxis(g, 0, -2)

    return SensitivityNetworks(init=init, apply=apply, num_constraints=num_constraints)
