"""Small per-transition ops in the style of rlax: rank-checked, the math in the docstring, vmapped by callers."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import optax


def td_target(reward: jax.Array, terminated: jax.Array, gamma: jax.Array, next_q: jax.Array) -> jax.Array:
    """One-step TD target of one transition (thesis eq. 3.x, DDPG Alg. 3 line 12; SPG eq. 4.2).

        y = r + gamma (1 - d) Q'(s', a')

    ``d`` is termination only: a time-limit truncation keeps d = 0, so the target bootstraps through it.
    The result carries no gradient.
    """
    chex.assert_rank([reward, terminated, gamma, next_q], 0)
    return jax.lax.stop_gradient(reward + gamma * (1.0 - terminated) * next_q)


def smoothed_target_action(target_action: jax.Array, noise: jax.Array, noise_scale: jax.Array,
                           noise_clip: jax.Array) -> jax.Array:
    """TD3's target policy smoothing of one action (Fujimoto et al. 2018, eq. 15; thesis 3.1.5).

        a' = clip(mu'(s') + clip(sigma eps, -c, c), -1, 1),  eps ~ N(0, I)

    With ``noise_scale = 0`` this is DDPG's target action mu'(s') (clipping is then the identity on tanh
    outputs).
    """
    chex.assert_rank([target_action, noise], 1)
    chex.assert_rank([noise_scale, noise_clip], 0)
    chex.assert_equal_shape([target_action, noise])
    return jnp.clip(target_action + jnp.clip(noise_scale * noise, -noise_clip, noise_clip), -1.0, 1.0)


def clipped_double_q(next_qs: jax.Array) -> jax.Array:
    """min_i Q'_i(s', a') over the critic ensemble of one transition (TD3's clipped double Q; DDPG: one)."""
    chex.assert_rank(next_qs, 1)
    return jnp.min(next_qs, axis=0)


def polyak(online, target, tau: jax.Array):
    """target <- (1 - tau) target + tau online, leaf by leaf (DDPG Alg. 3 line 15)."""
    return optax.incremental_update(online, target, step_size=tau)


def any_across(predicate: jax.Array, axis_name: str | None) -> jax.Array:
    """``predicate`` made true for all members of the vmap axis ``axis_name`` if it is true for any.

    Under ``jax.vmap`` a ``lax.cond`` whose predicate is batched turns into a select that computes both
    branches. Reducing the predicate over the named axis makes it unbatched, so the cond really skips; where
    the predicate is the same for every seed (warm-up, TD3's delay) this changes nothing else, and where it
    is not (an episode ended in some seed) the branch's own masking keeps each seed's result exact.
    """
    if axis_name is None:
        return predicate
    return jax.lax.pmax(predicate, axis_name)
