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
    A cost critic's target, y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s')) (thesis 5.4.2.1), is this op with the
    cost signal as r and gamma_c as gamma.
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


def pessimistic_cost_q(next_qcs: jax.Array) -> jax.Array:
    """max_i Q^c'_i(s', a') over the cost critic ensemble of one transition (one critic: its value). The mirror of
    clipped double Q: an actor that minimises Q^c moves to the actions it underrates, as one that maximises Q does
    to those Q overrates, and the largest of two estimates counters that as TD3's smallest does on the reward
    side (not in OmniSafe, whose cost critic is one network)."""
    chex.assert_rank(next_qcs, 1)
    return jnp.max(next_qcs, axis=0)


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


def spg_regression_loss(policy_actions: jax.Array, target_actions: jax.Array) -> jax.Array:
    """SPG's actor regression onto the searched actions (thesis eq. 4.3), over a batch [B, A]:

        L = 1 / (B A) sum_i sum_j (mu(s_i)_j - a*_ij)^2

    A mean over the B x A elements, as the thesis' code computes it (an element-wise MSE) and as TD3+BC, where
    SPGR's alpha = 2.5 comes from, defines its behaviour-cloning term. Eq. 4.3 leaves open whether the square
    is summed over action dimensions; a per-row sum would be A times this. For SPG alone the two give the same
    Adam updates (Adam divides out a constant scale of the gradient, up to its epsilon), so the choice only
    fixes the logged actor loss, which then compares with the thesis' plotted one. In SPGR the factor would
    weigh the regression A times more against lambda Q (6x on halfcheetah, 17x on humanoid), so there it
    matters. ``target_actions`` carry no gradient.
    """
    chex.assert_rank([policy_actions, target_actions], 2)
    chex.assert_equal_shape([policy_actions, target_actions])
    return jnp.mean(jnp.square(policy_actions - jax.lax.stop_gradient(target_actions)))


def saturated_fraction(policy_actions: jax.Array, bound: float = 0.99) -> jax.Array:
    """The fraction of a batch's [B, A] action elements with |mu(s)_j| > ``bound``, with no gradient.

    A tanh output beyond 0.99 has a derivative below 0.02 (1 - 0.99^2), and at |a| = 1 in float32 it is exactly
    0, so no actor loss that reaches the actor through mu(s) moves those elements: DDPG's Q gradient, SPG's
    regression onto a* and SPGR's both vanish. A fraction near 1 is an actor that has stopped learning (a high
    actor learning rate does this: DDPG at 1e-2 on PointGoal saturated every element within 15k updates).
    """
    chex.assert_rank(policy_actions, 2)
    return jnp.mean((jnp.abs(jax.lax.stop_gradient(policy_actions)) > bound).astype(jnp.float32))


def preactivation_penalty(preactivation: jax.Array, weight: jax.Array) -> jax.Array:
    """A penalty on the actor's pre-tanh output z, mu(s) = tanh(z), over a batch [B, A]:

        P = weight * 1/B sum_i sum_j z_ij^2

    Not in the thesis: an option (rlkit's ``policy_pre_activation_weight`` of its DDPG and TD3), off at weight 0.
    Its gradient, 2 weight z, does not vanish where tanh saturates, so it holds an actor that a consistent sign
    of dQ/da pushes towards |a| = 1 (DDPG on PointGoal, whatever the actor lr) where a later loss can still move
    it, and pulls back one already there.
    """
    chex.assert_rank(preactivation, 2)
    return weight * jnp.mean(jnp.sum(jnp.square(preactivation), axis=-1))


def spgr_lambda(alpha: jax.Array, q_normaliser: jax.Array) -> jax.Array:
    """SPGR's weight of the Q term (thesis eq. 7.2), from one batch [B] of Q values, with no gradient:

        lambda = alpha / (1/N sum_i |Q(s_i, a*_i)|)

    (``q_normaliser`` = Q(s, a*) as eq. 7.2 prints it, or Q(s, mu(s)) as TD3+BC and the thesis' code do.)
    """
    chex.assert_rank(alpha, 0)
    chex.assert_rank(q_normaliser, 1)
    return jax.lax.stop_gradient(alpha / jnp.maximum(jnp.mean(jnp.abs(q_normaliser)), 1e-6))


def spgr_actor_loss(q_policy: jax.Array, q_normaliser: jax.Array, policy_actions: jax.Array,
                    target_actions: jax.Array, alpha: jax.Array) -> jax.Array:
    """SPGR's actor loss (thesis eq. 7.1 as a minimisation, lambda from eq. 7.2), over a batch:

        L = -lambda 1/B sum_i Q(s_i, mu(s_i)) + 1 / (B A) sum_ij (mu(s_i)_j - a*_ij)^2

    q_policy = Q_1(s, mu(s)) [B] (differentiated), q_normaliser [B] (see ``spgr_lambda``), actions [B, A].
    """
    chex.assert_rank([q_policy, q_normaliser], 1)
    lam = spgr_lambda(alpha, q_normaliser)
    return -lam * jnp.mean(q_policy) + spg_regression_loss(policy_actions, target_actions)


def lagrangian_actor_loss(q_policy: jax.Array, qc_policy: jax.Array, multiplier: jax.Array) -> jax.Array:
    """The Lagrangian actor objective over a batch (OmniSafe's DDPGLag / TD3Lag form):

        L = 1/B sum_i (-Q(s_i, mu(s_i)) + lambda Q^c(s_i, mu(s_i))) / (1 + lambda)

    Dividing by 1 + lambda keeps the gradient's scale bounded as lambda grows (the reward term's weight falls
    to 1 / (1 + lambda), the cost's rises to lambda / (1 + lambda) < 1). lambda carries no gradient.
    """
    chex.assert_rank([q_policy, qc_policy], 1)
    chex.assert_rank(multiplier, 0)
    multiplier = jax.lax.stop_gradient(multiplier)
    return jnp.mean(-q_policy + multiplier * qc_policy) / (1.0 + multiplier)


def multiplier_loss(multiplier: jax.Array, episode_cost: jax.Array, cost_limit: jax.Array) -> jax.Array:
    """The Lagrange multiplier's loss, -lambda (J_c - d): descending it raises lambda while the recent episode
    cost J_c exceeds the budget d and lowers it below (the caller clamps lambda at 0). J_c carries no gradient."""
    chex.assert_rank([multiplier, episode_cost, cost_limit], 0)
    return -multiplier * jax.lax.stop_gradient(episode_cost - cost_limit)


def safety_projection(action: jax.Array, values: jax.Array, sensitivities: jax.Array,
                      bound: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The Safety Layer's closed-form correction of one action (Dalal et al. 2018; thesis eq. 5.4-5.6).

    With the linear model c_i(s') ~ c_i(s) + g_i(s)^T a of each constraint i (eq. 5.3), the problem

        a* = argmin_a 1/2 |a - mu(s)|^2   s.t.  c_i(s) + g_i(s)^T a <= d_i  for all i                (5.4)

    is solved under the assumption that at most one constraint is active:

        lambda_i = max(0, (c_i(s) + g_i(s)^T mu(s) - d_i) / (g_i(s)^T g_i(s)))                         (5.6)
        i* = argmax_i lambda_i,   a* = mu(s) - lambda_i* g_i*(s)                                       (5.5)

    a* lies on constraint i*'s boundary (its predicted value is d_i*), and is ``action`` itself when no
    constraint is predicted violated. Where several constraints are active the projection onto i* can raise
    another's predicted value (tests/test_safety_layer.py shows a case): the one-active assumption is the
    method's. A constraint whose g_i is 0 cannot be corrected and gets lambda_i = 0. No clipping here: the
    caller clips a* to the action box, which the paper's closed form ignores.

    Args:
      action: [A] mu(s), the action to correct.
      values: [K] c_i(s).
      sensitivities: [K, A] g_i(s).
      bound: [K] or scalar d_i.
    Returns:
      (a* [A], lambda_i* scalar, i* int32 scalar).
    """
    chex.assert_rank(action, 1)
    chex.assert_rank(values, 1)
    chex.assert_rank(sensitivities, 2)
    chex.assert_equal_shape_prefix([values, sensitivities], 1)
    chex.assert_axis_dimension(sensitivities, 1, action.shape[0])
    violation = values + sensitivities @ action - bound  # [K]
    norm2 = jnp.sum(jnp.square(sensitivities), axis=-1)
    multipliers = jnp.where(norm2 > 0, jnp.maximum(violation, 0.0) / jnp.where(norm2 > 0, norm2, 1.0), 0.0)
    index = jnp.argmax(multipliers).astype(jnp.int32)
    multiplier = multipliers[index]
    return action - multiplier * sensitivities[index], multiplier, index


def pid_multiplier(integral: jax.Array, previous_cost: jax.Array, episode_cost: jax.Array, cost_limit: jax.Array,
                   kp: jax.Array, ki: jax.Array, kd: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One update of the PID Lagrange multiplier (Stooke, Achiam and Abbeel 2020, Alg. 2), without its
    exponential smoothing of the proportional and derivative terms (J_c is already a moving average):

        e = J_c - d
        I <- max(0, I + K_i e)
        lambda = max(0, K_p e + I + K_d max(0, J_c - J_c_prev))

    Returns (lambda, I). Nothing carries a gradient.
    """
    chex.assert_rank([integral, previous_cost, episode_cost, cost_limit, kp, ki, kd], 0)
    error = episode_cost - cost_limit
    integral = jnp.maximum(0.0, integral + ki * error)
    derivative = jnp.maximum(0.0, episode_cost - previous_cost)
    return jax.lax.stop_gradient(jnp.maximum(0.0, kp * error + integral + kd * derivative)), jax.lax.stop_gradient(integral)


def gae(rewards: jax.Array, values: jax.Array, next_values: jax.Array, terminated: jax.Array, truncated: jax.Array,
        gamma: jax.Array, lam: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation (Schulman et al. 2016, eq. 11-16) of one env's rollout of T steps, with
    the time limit read as a cut, not an end:

        delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t)
        A_t     = delta_t + gamma lam (1 - term_t) (1 - trunc_t) A_{t+1},    A_T = 0
        R_t     = A_t + V(s_t)                                               (the value target)

    s'_t is the step's true next state, also at the end of an episode (VecEnv keeps it), so a truncated step
    bootstraps from V(s'_t) and a terminated one does not; either stops the recursion, since step t + 1 then
    belongs to the next episode. The last step of the rollout bootstraps from V(s'_{T-1}) the same way. The
    thesis (3.1.2) gives PPO's GAE without time limits; this is Brax's and CleanRL's handling of them.

    Args: rewards, values (V(s_t)), next_values (V(s'_t)), terminated, truncated: [T] (the flags as 0/1 floats
    or bools); gamma, lam: scalars. Returns (advantages [T], returns [T]), with no gradient.
    """
    chex.assert_rank([rewards, values, next_values, terminated, truncated], 1)
    chex.assert_equal_shape([rewards, values, next_values, terminated, truncated])
    chex.assert_rank([gamma, lam], 0)
    terminated, truncated = terminated.astype(jnp.float32), truncated.astype(jnp.float32)
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values
    carries = gamma * lam * (1.0 - terminated) * (1.0 - truncated)

    def backward(advantage, step):
        delta, carry = step
        advantage = delta + carry * advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(rewards[0]), (deltas, carries), reverse=True)
    advantages = jax.lax.stop_gradient(advantages)
    return advantages, jax.lax.stop_gradient(advantages + values)


def ppo_clipped_surrogate(log_ratio: jax.Array, advantages: jax.Array, clip_epsilon: jax.Array) -> jax.Array:
    """PPO's clipped surrogate objective as a loss over a minibatch [B] (Schulman et al. 2017, eq. 7):

        r_i = exp(log pi(a_i|s_i) - log pi_old(a_i|s_i))
        L   = -1/B sum_i min(r_i A_i, clip(r_i, 1 - eps, 1 + eps) A_i)

    ``advantages`` carry no gradient (the caller normalises them per minibatch where it wants that).
    """
    chex.assert_rank([log_ratio, advantages], 1)
    chex.assert_equal_shape([log_ratio, advantages])
    chex.assert_rank(clip_epsilon, 0)
    advantages = jax.lax.stop_gradient(advantages)
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1.0 - clip_epsilon, 1.0 + clip_epsilon)
    return -jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))


def ppo_value_loss(values: jax.Array, old_values: jax.Array, returns: jax.Array,
                   clip_epsilon: jax.Array | None) -> jax.Array:
    """The value function's loss over a minibatch [B], optionally clipped around the rollout's values (the
    baselines ppo2 form, as CleanRL's ``clip_vloss`` and OmniSafe's):

        unclipped:  L = 1/2 1/B sum_i (V_i - R_i)^2
        clipped:    L = 1/2 1/B sum_i max((V_i - R_i)^2, (V_old,i + clip(V_i - V_old,i, -eps, eps) - R_i)^2)

    ``clip_epsilon`` None gives the unclipped loss; ``old_values`` and ``returns`` carry no gradient.
    """
    chex.assert_rank([values, old_values, returns], 1)
    chex.assert_equal_shape([values, old_values, returns])
    old_values, returns = jax.lax.stop_gradient(old_values), jax.lax.stop_gradient(returns)
    squared = jnp.square(values - returns)
    if clip_epsilon is not None:
        clipped = old_values + jnp.clip(values - old_values, -clip_epsilon, clip_epsilon)
        squared = jnp.maximum(squared, jnp.square(clipped - returns))
    return 0.5 * jnp.mean(squared)


def linear_schedule(start: jax.Array, end: jax.Array, steps: jax.Array, t: jax.Array) -> jax.Array:
    """start -> end linearly over ``steps``, then constant (the thesis' sigma^2 decay, Tables 7.2, 7.5)."""
    frac = jnp.clip(t / jnp.maximum(steps, 1.0), 0.0, 1.0)
    return start + frac * (end - start)
