"""The SPG action search (thesis Alg. 4, offline Gaussian exploration) as one per-state op.

``spg_search`` works on one state; callers vmap it across the batch, which turns each critic evaluation
into one batched call over the minibatch (and, in parallel rounds, over B x M candidates at once).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp

SEARCH_MODES = ("sequential", "parallel", "chunked")


class SearchResult(NamedTuple):
    action: jax.Array  # a*: [A]
    improved: jax.Array  # bool: Q(s, a*) > Q(s, mu(s))  (thesis Alg. 4 line 13)
    q_start: jax.Array  # Q(s, mu(s))
    q_best: jax.Array  # Q(s, a*)


def search_rounds(mode: str, num_samples: int, chunks: int) -> int:
    """Rounds K of the chunked search for ``mode``: sequential K = M, parallel K = 1, chunked K = chunks."""
    if mode == "sequential":
        return num_samples
    if mode == "parallel":
        return 1
    if mode == "chunked":
        if num_samples % chunks:
            raise ValueError(f"chunked search: M = {num_samples} must be a multiple of the rounds K = {chunks}")
        return chunks
    raise ValueError(f"unknown search mode {mode!r}; valid: {', '.join(SEARCH_MODES)}")


def spg_search(q_fn: Callable[[jax.Array], jax.Array], policy_action: jax.Array, stored_action: jax.Array,
               noise: jax.Array, sigma2: jax.Array, rounds: int, unroll: bool = False) -> SearchResult:
    """Best action found around mu(s) by Gaussian perturbation, scored by the critic (thesis Alg. 4).

        best <- mu(s);  if Q(s, a_buf) > Q(s, best): best <- a_buf
        for k in 1..K:  cand_j = clip(best + sigma eps_kj, -1, 1), j = 1..M/K      (eps ~ N(0, I))
                        j* = argmax_j Q(s, cand_j);  if Q(s, cand_j*) > Q(s, best): best <- cand_j*
        a* = best;  improved = Q(s, a*) > Q(s, mu(s))

    K = M is the thesis' sequential hill climbing (each sample perturbs the current best); K = 1 draws all
    M candidates around the start and scores them in one critic call. ``sigma2`` is a variance (the
    thesis' N(0, sigma^2)). Departure from the reference code: candidates are clipped to the action bounds
    before they are scored (it scored them unclipped and drifted to the bounds, thesis 7.3.1).

    Args:
      q_fn: a -> Q(s, a) for this state, for actions of shape [..., A] (returns [...]).
      policy_action: mu(s), [A].
      stored_action: the replay buffer's action for s, [A].
      noise: standard normal draws, [M, A]; M must be a multiple of ``rounds``.
      sigma2: the search variance, scalar.
      rounds: K, a static int.
      unroll: unroll the K rounds into straight-line code (same result). On a GPU each iteration of a rolled
        loop is a separate kernel sequence behind a loop condition; unrolled, XLA can fuse across rounds.
    """
    chex.assert_rank([policy_action, stored_action, noise, sigma2], [1, 1, 2, 0])
    chex.assert_equal_shape([policy_action, stored_action])
    num_samples, action_size = noise.shape
    chex.assert_equal(action_size, policy_action.shape[0])
    policy_action = jax.lax.stop_gradient(policy_action)
    # One critic call scores both starting points (2 rows instead of two 1-row calls: half the kernel
    # launches of this step on a GPU, the same arithmetic).
    q_start, q_stored = q_fn(jnp.stack([policy_action, stored_action]))
    take_stored = q_stored > q_start
    best = jnp.where(take_stored, stored_action, policy_action)
    q_best = jnp.where(take_stored, q_stored, q_start)
    noise = noise.reshape(rounds, num_samples // rounds, action_size)
    sigma = jnp.sqrt(sigma2)

    def round_(carry, round_noise):
        best, q_best = carry
        candidates = jnp.clip(best[None] + sigma * round_noise, -1.0, 1.0)  # [M/K, A]
        q_candidates = q_fn(candidates)  # [M/K]
        j = jnp.argmax(q_candidates)
        better = q_candidates[j] > q_best
        return (jnp.where(better, candidates[j], best), jnp.where(better, q_candidates[j], q_best)), None

    (best, q_best), _ = jax.lax.scan(round_, (best, q_best), noise, unroll=bool(unroll))
    return SearchResult(action=best, improved=q_best > q_start, q_start=q_start, q_best=q_best)


def linear_schedule(start: jax.Array, end: jax.Array, steps: jax.Array, t: jax.Array) -> jax.Array:
    """start -> end linearly over ``steps``, then constant (the thesis' sigma^2 decay, Tables 7.2, 7.5)."""
    frac = jnp.clip(t / jnp.maximum(steps, 1.0), 0.0, 1.0)
    return start + frac * (end - start)
