"""PPO's agent (Schulman et al. 2017; thesis 3.1.2, the on-policy reference of Table 7.7): a Gaussian policy
with a state-independent log std, a value network, running observation statistics, and the update of one
rollout (epochs x minibatches of the clipped surrogate, the value loss and an entropy bonus).

This module is the algorithm's part of issue 20; the on-policy training loop that collects rollouts from a
``VecEnv`` and the CLI's ``--algo ppo`` come on top of it.

The policy: a ~ N(mu(s), diag(exp(2 log_std))), and the env receives clip(a, -1, 1); the log-probability is the
unclipped sample's. Clipped rather than tanh-squashed: the Gaussian keeps its closed-form log-probability and
entropy (no Jacobian term, no sampled entropy estimate), it is what OmniSafe's PPO and PPO-Lag do (the source
of the PointGoal figures spgjax compares with) and CleanRL's continuous PPO, and the deterministic policy is
clip(mu(s), -1, 1). Brax's PPO squashes with tanh instead, which a side-by-side with it must state.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from spgjax import ops
from spgjax.normalization import RunningStats, init_stats, normalize, update as update_stats


class GaussianPolicy(nn.Module):
    """mu(s) from tanh hidden layers (Brax's and OmniSafe's PPO use tanh; CleanRL too), and a learned log std
    per action dimension that does not depend on s."""

    hidden: Sequence[int]
    action_size: int
    log_std_init: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs
        for width in self.hidden:
            x = jnp.tanh(nn.Dense(width)(x))
        mean = nn.Dense(self.action_size, kernel_init=nn.initializers.orthogonal(0.01))(x)
        log_std = self.param("log_std", nn.initializers.constant(self.log_std_init), (self.action_size,))
        return mean, jnp.broadcast_to(log_std, mean.shape)


class ValueNetwork(nn.Module):
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs
        for width in self.hidden:
            x = jnp.tanh(nn.Dense(width)(x))
        return nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(x)[..., 0]


def gaussian_log_prob(action: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log N(a; mean, diag(exp(log_std)^2)) summed over the last axis: [..., A] -> [...]."""
    chex.assert_equal_shape([action, mean, log_std])
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * jnp.square(z) - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """The entropy of a diagonal Gaussian, sum_j (log_std_j + 1/2 log(2 pi e)): [..., A] -> [...]."""
    return jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)


class PPOHyper(NamedTuple):
    """PPO's traced hyperparameters (float32 scalars; vmappable like HParams). Defaults: Brax's and CleanRL's."""

    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5


@struct.dataclass
class PPOState:
    policy_params: dict
    value_params: dict
    opt_state: optax.OptState
    obs_stats: RunningStats
    num_updates: jax.Array  # int32: minibatch gradient steps taken


@struct.dataclass
class Rollout:
    """One rollout of T steps of N envs ([T, N, ...]); obs are raw (the statistics normalise them when used)."""

    obs: jax.Array  # [T, N, O]
    action: jax.Array  # [T, N, A], the unclipped Gaussian sample
    log_prob: jax.Array  # [T, N] under the policy that collected it
    value: jax.Array  # [T, N] V(s_t) then
    next_value: jax.Array  # [T, N] V(s'_t) of the true next state, then
    reward: jax.Array  # [T, N]
    terminated: jax.Array  # [T, N]
    truncated: jax.Array  # [T, N]


class PPO(NamedTuple):
    init: callable  # (key, hyper) -> PPOState
    sample: callable  # (state, obs [N, O], key) -> (action [N, A] unclipped, log_prob [N], value [N])
    act: callable  # (state, obs) -> clip(mu(s), -1, 1), the deterministic policy
    value: callable  # (state, obs) -> V(s)
    learn: callable  # (state, rollout, hyper, key) -> (state, metrics dict)


def make_ppo(obs_size: int, action_size: int, policy_hidden: Sequence[int] = (32, 32, 32, 32),
             value_hidden: Sequence[int] = (256, 256, 256, 256, 256), epochs: int = 4, minibatches: int = 32,
             value_clip: bool = False, normalize_obs: bool = True, normalize_advantages: bool = True) -> PPO:
    """PPO's functions. The defaults are Brax's published PPO settings for its locomotion envs (policy 4 x 32,
    value 5 x 256, 4 epochs of 32 minibatches, no value clip, observation normalisation on)."""
    policy = GaussianPolicy(tuple(policy_hidden), action_size)
    value_net = ValueNetwork(tuple(value_hidden))
    # One optimiser over both networks, the gradient's global norm clipped first (Brax, CleanRL); the rate is
    # set in the state (inject_hyperparams), so it is traced and an annealing schedule can change it.
    optimizer = optax.inject_hyperparams(
        lambda learning_rate, max_norm: optax.chain(optax.clip_by_global_norm(max_norm), optax.adam(learning_rate))
    )(learning_rate=3e-4, max_norm=0.5)

    def inputs(state: PPOState, obs: jax.Array) -> jax.Array:
        return normalize(state.obs_stats, obs) if normalize_obs else obs

    def init(key: jax.Array, hyper: PPOHyper) -> PPOState:
        policy_key, value_key = jax.random.split(key)
        dummy = jnp.zeros((1, obs_size))
        params = dict(policy=policy.init(policy_key, dummy), value=value_net.init(value_key, dummy))
        opt_state = optimizer.init(params)
        opt_state.hyperparams["learning_rate"] = jnp.asarray(hyper.learning_rate, jnp.float32)
        opt_state.hyperparams["max_norm"] = jnp.asarray(hyper.max_grad_norm, jnp.float32)
        return PPOState(policy_params=params["policy"], value_params=params["value"], opt_state=opt_state,
                        obs_stats=init_stats(obs_size), num_updates=jnp.int32(0))

    def sample(state: PPOState, obs: jax.Array, key: jax.Array):
        x = inputs(state, obs)
        mean, log_std = policy.apply(state.policy_params, x)
        action = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return action, gaussian_log_prob(action, mean, log_std), value_net.apply(state.value_params, x)

    def act(state: PPOState, obs: jax.Array) -> jax.Array:
        return jnp.clip(policy.apply(state.policy_params, inputs(state, obs))[0], -1.0, 1.0)

    def value(state: PPOState, obs: jax.Array) -> jax.Array:
        return value_net.apply(state.value_params, inputs(state, obs))

    def loss_fn(params, stats: RunningStats, batch: dict, hyper: PPOHyper):
        x = normalize(stats, batch["obs"]) if normalize_obs else batch["obs"]
        mean, log_std = policy.apply(params["policy"], x)
        log_prob = gaussian_log_prob(batch["action"], mean, log_std)
        advantages = batch["advantage"]
        if normalize_advantages:  # per minibatch (Brax, CleanRL)
            advantages = (advantages - jnp.mean(advantages)) / (jnp.std(advantages) + 1e-8)
        log_ratio = log_prob - batch["log_prob"]
        surrogate = ops.ppo_clipped_surrogate(log_ratio, advantages, hyper.clip_epsilon)
        values = value_net.apply(params["value"], x)
        value_loss = ops.ppo_value_loss(values, batch["value"], batch["return"],
                                        hyper.clip_epsilon if value_clip else None)
        entropy = jnp.mean(gaussian_entropy(log_std))
        loss = surrogate + hyper.value_coef * value_loss - hyper.entropy_coef * entropy
        ratio = jnp.exp(log_ratio)
        return loss, dict(policy_loss=surrogate, value_loss=value_loss, entropy=entropy,
                          # Schulman's low-variance estimator of KL(old || new): mean (r - 1) - log r.
                          approx_kl=jnp.mean((ratio - 1.0) - log_ratio),
                          clip_fraction=jnp.mean((jnp.abs(ratio - 1.0) > hyper.clip_epsilon).astype(jnp.float32)))

    def learn(state: PPOState, rollout: Rollout, hyper: PPOHyper, key: jax.Array):
        """GAE over the rollout (per env), the observation statistics updated with its states (after the
        rollout: the policy that collected it saw the old ones, and its log-probabilities are under those, so
        the minibatches normalise with the old statistics too and the new ones apply from the next rollout),
        then ``epochs`` passes over it in ``minibatches`` shuffled minibatches. Metrics: means over the steps."""
        chex.assert_rank(rollout.reward, 2)
        advantages, returns = jax.vmap(ops.gae, in_axes=(1, 1, 1, 1, 1, None, None), out_axes=1)(
            rollout.reward, rollout.value, rollout.next_value, rollout.terminated, rollout.truncated,
            jnp.asarray(hyper.gamma, jnp.float32), jnp.asarray(hyper.gae_lambda, jnp.float32))
        steps = rollout.reward.size
        if steps % minibatches:
            raise ValueError(f"a rollout of {steps} steps does not split into {minibatches} minibatches")
        flat = dict(obs=rollout.obs.reshape(steps, -1), action=rollout.action.reshape(steps, -1),
                    log_prob=rollout.log_prob.reshape(-1), value=rollout.value.reshape(-1),
                    advantage=advantages.reshape(-1), **{"return": returns.reshape(-1)})
        stats = state.obs_stats

        def minibatch_step(carry, batch):
            params, opt_state = carry
            (_, values), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, stats, batch, hyper)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), values

        def epoch(carry, epoch_key):
            order = jax.random.permutation(epoch_key, steps)
            batches = jax.tree.map(lambda x: x[order].reshape((minibatches, -1) + x.shape[1:]), flat)
            return jax.lax.scan(minibatch_step, carry, batches)

        params = dict(policy=state.policy_params, value=state.value_params)
        (params, opt_state), metrics = jax.lax.scan(epoch, (params, state.opt_state), jax.random.split(key, epochs))
        new_stats = update_stats(stats, flat["obs"]) if normalize_obs else stats
        state = state.replace(policy_params=params["policy"], value_params=params["value"], opt_state=opt_state,
                              obs_stats=new_stats, num_updates=state.num_updates + epochs * minibatches)
        return state, jax.tree.map(jnp.mean, metrics)

    return PPO(init=init, sample=sample, act=act, value=value, learn=learn)
