"""PPO's agent (Schulman et al. 2017; thesis 3.1.2, the on-policy reference of Table 7.7): a Gaussian policy
with a state-independent log std, a value network, running observation statistics, and the update of one
rollout (epochs x minibatches of the clipped surrogate, the value loss and an entropy bonus); and PPO-Lag, with a
cost value network and a Lagrange multiplier (``make_ppo(..., lagrangian=True)``).

The on-policy loop (training/onpolicy.py) collects the rollouts and calls ``learn``; ``--algo ppo`` runs it.

The policy: a ~ N(mu(s), diag(exp(2 log_std))), and the env receives clip(a, -1, 1); the log-probability is the
unclipped sample's. Clipped rather than tanh-squashed: the Gaussian keeps its closed-form log-probability and
entropy (no Jacobian term, no sampled entropy estimate), it is what OmniSafe's PPO and PPO-Lag do (the source
of the PointGoal figures spgjax compares with) and CleanRL's continuous PPO, and the deterministic policy is
clip(mu(s), -1, 1). Brax's PPO squashes with tanh instead, which a side-by-side with it must state.
"""

from __future__ import annotations

import math
from typing import Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from spgjax import ops
from spgjax.agents.base import OnPolicyAgent, init_optimizer, make_optimizer, metric
from spgjax.agents.multiplier import MultiplierState, init_multiplier, record_episodes, step_multiplier
from spgjax.normalization import RunningStats, init_stats, normalize, update as update_stats


class GaussianPolicy(nn.Module):
    """mu(s) from tanh hidden layers (OmniSafe's and CleanRL's PPO; Brax's uses swish), and a learned log std per
    action dimension that does not depend on s."""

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


@struct.dataclass
class PPOState:
    policy_params: dict
    value_params: dict
    # One Adam each (agents.base.init_optimizer: the traced rate in the state), so --actor-lr and --critic-lr are
    # the policy's and the value network's as in OmniSafe; Brax's one optimiser over both is the case of equal rates
    # without gradient clipping (clipping here is per network, as OmniSafe's).
    policy_opt_state: optax.OptState
    value_opt_state: optax.OptState
    obs_stats: RunningStats
    num_updates: jax.Array  # int32: minibatch gradient steps taken
    # PPO-Lag: the cost value network V^c, its Adam (--cost-critic-lr) and the Lagrange multiplier (the off-policy
    # Lagrangian methods' MultiplierState); None for PPO.
    cost_value_params: dict | None = None
    cost_value_opt_state: optax.OptState | None = None
    multiplier: MultiplierState | None = None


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
    # PPO-Lag: the cost indicator, V^c(s_t) and V^c(s'_t), and the training episodes that ended (their costs are
    # J_c's sample); None for PPO.
    cost: jax.Array | None = None  # [T, N]
    cost_value: jax.Array | None = None  # [T, N]
    next_cost_value: jax.Array | None = None  # [T, N]
    ended: jax.Array | None = None  # [T, N] float32
    episode_cost: jax.Array | None = None  # [T, N], valid where ended


# PPO's agent is an on-policy agent (agents.base.OnPolicyAgent: init, sample, act, value, cost_value, learn).
PPO = OnPolicyAgent


LEARNING_RATES = {"actor_lr": "policy_opt_state", "critic_lr": "value_opt_state"}
LAGRANGIAN_RATES = {**LEARNING_RATES, "cost_critic_lr": "cost_value_opt_state", "lambda_lr": "multiplier.opt_state"}


def clip_by_global_norm(grads, max_norm: jax.Array):
    """``grads`` scaled to global norm ``max_norm`` where it is larger; ``max_norm`` 0 (traced) clips nothing."""
    norm = optax.global_norm(grads)
    scale = jnp.where((max_norm > 0) & (norm > max_norm), max_norm / jnp.maximum(norm, 1e-12), 1.0)
    return jax.tree.map(lambda g: g * scale, grads), norm


def make_ppo(obs_size: int, action_size: int, policy_hidden: Sequence[int] = (32, 32, 32, 32),
             value_hidden: Sequence[int] = (256, 256, 256, 256, 256), epochs: int = 4, minibatches: int = 32,
             value_clip: bool = False, normalize_obs: bool = True, normalize_advantages: bool = True,
             lagrangian: bool = False, lambda_method: str = "adam") -> PPO:
    """PPO's functions; the traced settings (rates, gamma, GAE's lambda, the clip, the loss weights, the gradient
    norm, the KL target, the reward scale) come from the ``config.HParams`` passed to ``init`` and ``learn``.

    ``lagrangian``: PPO-Lag (OmniSafe's PPOLag, the field's on-policy safe baseline; not in the thesis). A cost
    value network V^c (the value network's layers, its own Adam at --cost-critic-lr) is fitted on the returns of
    cost GAE (--cost-gamma, --gae-lambda, on the cost indicator). Before each rollout's epochs lambda takes one
    step on J_c, the mean cost of the training episodes that ended in the rollout, against --cost-limit (the
    off-policy Lagrangian methods' multiplier: Adam on -lambda (J_c - d) clamped at 0, or --lambda-method pid),
    and the surrogate's advantage is (A - lambda A^c) / (1 + lambda), A normalised per minibatch and A^c centred
    (OmniSafe standardises the reward advantages and centres the cost ones, over the whole rollout)."""
    policy = GaussianPolicy(tuple(policy_hidden), action_size)
    value_net = ValueNetwork(tuple(value_hidden))
    optimizer = make_optimizer()

    def inputs(state: PPOState, obs: jax.Array) -> jax.Array:
        return normalize(state.obs_stats, obs) if normalize_obs else obs

    def init(key: jax.Array, hparams) -> PPOState:
        policy_key, value_key = jax.random.split(key)
        dummy = jnp.zeros((1, obs_size))
        policy_params, value_params = policy.init(policy_key, dummy), value_net.init(value_key, dummy)
        return PPOState(policy_params=policy_params, value_params=value_params,
                        policy_opt_state=init_optimizer(policy_params, hparams.actor_lr),
                        value_opt_state=init_optimizer(value_params, hparams.critic_lr),
                        obs_stats=init_stats(obs_size), num_updates=jnp.int32(0),
                        **(init_cost_side(key, hparams) if lagrangian else {}))

    def init_cost_side(key: jax.Array, hparams) -> dict:
        cost_params = value_net.init(jax.random.fold_in(key, 1), jnp.zeros((1, obs_size)))
        return dict(cost_value_params=cost_params, cost_value_opt_state=init_optimizer(cost_params,
                                                                                      hparams.cost_critic_lr),
                    multiplier=init_multiplier(hparams))

    def sample(state: PPOState, obs: jax.Array, key: jax.Array):
        mean, log_std = policy.apply(state.policy_params, inputs(state, obs))
        action = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return action, gaussian_log_prob(action, mean, log_std)

    def act(state: PPOState, obs: jax.Array) -> jax.Array:
        return jnp.clip(policy.apply(state.policy_params, inputs(state, obs))[0], -1.0, 1.0)

    def value(state: PPOState, obs: jax.Array) -> jax.Array:
        return value_net.apply(state.value_params, inputs(state, obs))

    def cost_value(state: PPOState, obs: jax.Array) -> jax.Array:
        return value_net.apply(state.cost_value_params, inputs(state, obs))

    def policy_loss(params, x: jax.Array, batch: dict, hparams):
        mean, log_std = policy.apply(params, x)
        log_prob = gaussian_log_prob(batch["action"], mean, log_std)
        advantages = batch["advantage"]
        if normalize_advantages:  # per minibatch (Brax, CleanRL)
            advantages = (advantages - jnp.mean(advantages)) / (jnp.std(advantages) + 1e-8)
        if lagrangian:
            penalty = jax.lax.stop_gradient(batch["multiplier"])
            cost_advantages = batch["cost_advantage"] - jnp.mean(batch["cost_advantage"])
            advantages = (advantages - penalty * cost_advantages) / (1.0 + penalty)
        log_ratio = log_prob - batch["log_prob"]
        surrogate = ops.ppo_clipped_surrogate(log_ratio, advantages, hparams.ppo_clip)
        entropy = jnp.mean(gaussian_entropy(log_std))
        ratio = jnp.exp(log_ratio)
        return surrogate - hparams.entropy_coef * entropy, dict(
            policy_loss=surrogate, entropy=entropy, policy_std=jnp.mean(jnp.exp(log_std)),
            # Schulman's low-variance estimator of KL(old || new): mean (r - 1) - log r.
            approx_kl=jnp.mean((ratio - 1.0) - log_ratio),
            clip_fraction=jnp.mean((jnp.abs(ratio - 1.0) > hparams.ppo_clip).astype(jnp.float32)))

    def value_loss(params, x: jax.Array, batch: dict, hparams, prefix: str = ""):
        values = value_net.apply(params, x)
        loss = ops.ppo_value_loss(values, batch[prefix + "value"], batch[prefix + "return"],
                                  hparams.ppo_clip if value_clip else None)
        return hparams.value_coef * loss, {prefix + "value_loss": loss}

    def learn(state: PPOState, rollout: Rollout, hparams, key: jax.Array):
        """GAE over the rollout (per env), the observation statistics updated with its states (after the
        rollout: the policy that collected it saw the old ones, and its log-probabilities are under those, so
        the minibatches normalise with the old statistics too and the new ones apply from the next rollout),
        then up to ``epochs`` passes over it in ``minibatches`` shuffled minibatches. An epoch that ends with the
        mean of its minibatches' approx_kl above ``hparams.target_kl`` (when that is > 0) skips the epochs after it
        (OmniSafe stops on the closed-form KL over the whole rollout after each epoch; the minibatches' estimate
        is free, where that costs a forward pass over the rollout per epoch). Metrics: means over the minibatch
        steps taken, and ``epochs`` run."""
        chex.assert_rank(rollout.reward, 2)
        reward = rollout.reward * hparams.reward_scale
        advantages, returns = jax.vmap(ops.gae, in_axes=(1, 1, 1, 1, 1, None, None), out_axes=1)(
            reward, rollout.value, rollout.next_value, rollout.terminated, rollout.truncated,
            jnp.asarray(hparams.gamma, jnp.float32), jnp.asarray(hparams.gae_lambda, jnp.float32))
        steps = rollout.reward.size
        if steps % minibatches:
            raise ValueError(f"a rollout of {steps} steps does not split into {minibatches} minibatches")
        flat = dict(obs=rollout.obs.reshape(steps, -1), action=rollout.action.reshape(steps, -1),
                    log_prob=rollout.log_prob.reshape(-1), value=rollout.value.reshape(-1),
                    advantage=advantages.reshape(-1), **{"return": returns.reshape(-1)})
        stats = state.obs_stats
        cost_metrics = {}
        if lagrangian:
            state, flat, cost_metrics = cost_side(state, rollout, flat, hparams)

        def minibatch_step(state: PPOState, batch):
            x = normalize(stats, batch["obs"]) if normalize_obs else batch["obs"]
            (_, p_aux), p_grads = jax.value_and_grad(policy_loss, has_aux=True)(state.policy_params, x, batch, hparams)
            (_, v_aux), v_grads = jax.value_and_grad(value_loss, has_aux=True)(state.value_params, x, batch, hparams)
            p_grads, p_norm = clip_by_global_norm(p_grads, hparams.max_grad_norm)
            v_grads, v_norm = clip_by_global_norm(v_grads, hparams.max_grad_norm)
            p_updates, p_opt = optimizer.update(p_grads, state.policy_opt_state, state.policy_params)
            v_updates, v_opt = optimizer.update(v_grads, state.value_opt_state, state.value_params)
            state = state.replace(policy_params=optax.apply_updates(state.policy_params, p_updates),
                                  value_params=optax.apply_updates(state.value_params, v_updates),
                                  policy_opt_state=p_opt, value_opt_state=v_opt, num_updates=state.num_updates + 1)
            out = dict(**p_aux, **v_aux, policy_grad_norm=p_norm, value_grad_norm=v_norm)
            if lagrangian:
                (_, c_aux), c_grads = jax.value_and_grad(value_loss, has_aux=True)(state.cost_value_params, x, batch,
                                                                                   hparams, "cost_")
                c_grads, _ = clip_by_global_norm(c_grads, hparams.max_grad_norm)
                c_updates, c_opt = optimizer.update(c_grads, state.cost_value_opt_state, state.cost_value_params)
                state = state.replace(cost_value_params=optax.apply_updates(state.cost_value_params, c_updates),
                                      cost_value_opt_state=c_opt)
                out.update(c_aux)
            return state, out

        def run_epoch(state: PPOState, epoch_key):
            order = jax.random.permutation(epoch_key, steps)
            batches = jax.tree.map(lambda x: x[order].reshape((minibatches, -1) + x.shape[1:]), flat)
            state, metrics = jax.lax.scan(minibatch_step, state, batches)
            return state, jax.tree.map(jnp.mean, metrics)

        def epoch(carry, epoch_key):
            state, stopped = carry
            shapes = jax.eval_shape(run_epoch, state, epoch_key)[1]
            skip = lambda state, _: (state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes))  # noqa: E731
            state, metrics = jax.lax.cond(stopped, skip, run_epoch, state, epoch_key)
            ran = 1.0 - stopped.astype(jnp.float32)
            stopped = stopped | ((hparams.target_kl > 0) & (metrics["approx_kl"] > hparams.target_kl))
            return (state, stopped), (metrics, ran)

        (state, _), (metrics, ran) = jax.lax.scan(epoch, (state, jnp.bool_(False)), jax.random.split(key, epochs))
        new_stats = update_stats(stats, flat["obs"]) if normalize_obs else stats
        state = state.replace(obs_stats=new_stats)
        epochs_run = jnp.sum(ran)  # >= 1: the first epoch always runs
        means = {name: metric(jnp.sum(values * ran) / epochs_run) for name, values in metrics.items()}
        return state, {**means, **cost_metrics, "epochs": metric(epochs_run),
                       "advantage_mean": metric(jnp.mean(advantages))}

    def cost_side(state: PPOState, rollout: Rollout, flat: dict, hparams):
        """PPO-Lag before the epochs: lambda's step on the rollout's J_c, then cost GAE; ``flat`` gains the cost
        advantages and returns, the rollout's V^c and lambda (broadcast, so minibatches carry it)."""
        ended, episode_cost = rollout.ended.reshape(-1), rollout.episode_cost.reshape(-1)
        finished = jnp.sum(ended)
        episode_mean = jnp.where(finished > 0, jnp.sum(ended * episode_cost) / jnp.maximum(finished, 1.0), jnp.nan)
        first = state.multiplier.episodes_seen == 0
        multiplier = record_episodes(state.multiplier, ended, episode_cost)
        multiplier = step_multiplier(multiplier, episode_mean, hparams.cost_limit, finished > 0, finished > 0, first,
                                     lambda_method, (hparams.pid_kp, hparams.pid_ki, hparams.pid_kd))
        cost_advantages, cost_returns = jax.vmap(ops.gae, in_axes=(1, 1, 1, 1, 1, None, None), out_axes=1)(
            rollout.cost, rollout.cost_value, rollout.next_cost_value, rollout.terminated, rollout.truncated,
            jnp.asarray(hparams.cost_gamma, jnp.float32), jnp.asarray(hparams.gae_lambda, jnp.float32))
        steps = rollout.reward.size
        flat = dict(flat, cost_advantage=cost_advantages.reshape(-1), cost_return=cost_returns.reshape(-1),
                    cost_value=rollout.cost_value.reshape(-1), multiplier=jnp.full((steps,), multiplier.value))
        metrics = {"lambda": metric(multiplier.value),
                   "rollout_episode_cost": metric(jnp.nan_to_num(episode_mean), finished > 0)}
        return state.replace(multiplier=multiplier), flat, metrics

    return PPO(init=init, sample=sample, act=act, value=value, cost_value=cost_value if lagrangian else None,
               learn=learn, learning_rates=LAGRANGIAN_RATES if lagrangian else LEARNING_RATES)


def make_agent(config, env, seed_axis: str | None = None) -> PPO:
    """The registry's factory: PPO for ``env`` (a ``VecEnv``) with ``config``'s static settings (the policy on
    --actor-hidden, the value network on --critic-hidden)."""
    del seed_axis  # PPO's update has no branch that a named seed axis could keep real
    return make_ppo(env.obs_size, env.action_size, config.actor_hidden, config.critic_hidden, config.ppo_epochs,
                    config.ppo_minibatches, config.ppo_value_clip, config.normalize_obs,
                    lagrangian=config.algo == "ppo-lag", lambda_method=config.lambda_method)
