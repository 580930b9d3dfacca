#!/usr/bin/env python3
"""What Safe-SPG's search returns, on a run's own replayed states: how far a* lies from the actor's action and
whether the critic rates it above or below it, under the run's cost test and under the other readings.

    python experiments/safe_search_probe.py --run RUN_DIR [--states 2048] [--json OUT.json]

RUN_DIR is a Safe-SPG run (``--algo safe-spg``) with a checkpoint, or an SPG one (then only the ``spg`` variant,
its own search, is run: Baseline-SPG's beside Safe-SPG's). From its newest checkpoint the script takes
each seed's actor, critic, cost critic and replay buffer, draws ``--states`` replayed transitions per seed, and
runs the search (``spgjax.agents.safe_spg.batched_safe_search``, the training update's op) with the run's M,
rounds, sigma^2, delta1 and delta2 at the checkpoint's update count, in four variants on the same states and
noise:

- ``as run``: the run's cost test and reward margin delta1;
- ``margin 0``: the run's cost test, delta1 = 0 (a candidate must beat the best so far);
- ``relative``: the relative cost test with the run's delta1;
- ``spg``: no cost test, delta1 = 0 (SPG's search, Baseline-SPG's target).

Per variant and seed it prints the fraction of states whose a* moved from mu(s), the mean of
Q(s, a*) - Q(s, mu(s)) and the fraction below 0, the mean |a* - mu(s)| (Euclidean), Q^c(s, a*) - Q^c(s, mu(s)),
and the fraction of states where a cost test rejected the best-rated candidate. The regression actor loss pulls
mu(s) toward a*: where Q(s, a*) < Q(s, mu(s)) it pulls the policy toward actions its own critic rates lower.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from spgjax.cli import OneLineParser  # noqa: E402

VARIANTS = ("as run", "margin 0", "relative", "spg")


def search_stats(found, q_fn, qc_fn, mu) -> dict[str, float]:
    """The figures of one variant from a batched ``SafeSearchResult`` ([B] fields, action [B, A]); q_fn and qc_fn
    map (action [B, A]) -> [B] for the same states."""
    import jax.numpy as jnp

    gain = found.q_best - found.q_start
    qc_change = qc_fn(found.action) - qc_fn(mu)
    distance = jnp.linalg.norm(found.action - mu, axis=-1)
    return dict(moved=float(jnp.mean(found.improved)), q_gain=float(jnp.mean(gain)),
                q_below=float(jnp.mean(gain < 0)), distance=float(jnp.mean(distance)),
                qc_change=float(jnp.mean(qc_change)), rejected=float(jnp.mean(found.cost_rejected)),
                q_check=float(jnp.max(jnp.abs(q_fn(found.action) - found.q_best))))


def variant_settings(name: str, cost_test: str, delta1: float, delta2: float) -> tuple[str, float, float]:
    """(cost test, delta1, delta2) of a variant."""
    if name == "as run":
        return cost_test, delta1, delta2
    if name == "margin 0":
        return cost_test, 0.0, delta2
    if name == "relative":
        return "relative", delta1, delta2
    return "threshold", 0.0, float(np.finfo(np.float32).max)  # spg: a threshold no Q^c reaches


def probe(run_dir: str, states: int, seed: int = 0) -> dict:
    import jax
    import jax.numpy as jnp

    from spgjax.agents.safe_spg import batched_safe_search, safe_margins
    from spgjax.config import ConfigError
    from spgjax.networks import make_networks
    from spgjax.ops import linear_schedule
    from spgjax.policy import restore_run
    from spgjax.search import search_rounds

    config, hparams, _, state, seeds = restore_run(run_dir, "probe the search from", "probing step {step}'s search")
    if config.algo not in ("safe-spg", "spg"):
        raise ConfigError(f"{run_dir!r} is a {config.algo} run; the probe reads Safe-SPG's search (or SPG's)")
    safe = config.algo == "safe-spg"
    env_obs = state.replay.data.obs.shape[-1]
    action_size = state.replay.data.action.shape[-1]
    networks = make_networks(env_obs, action_size, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    cost_networks = make_networks(env_obs, action_size, config.actor_hidden, config.critic_hidden,
                                  config.critic_action_layer, config.cost_critics)
    rounds = search_rounds(config.search, config.spg_samples, config.search_rounds)
    step = int(np.asarray(state.env_steps).reshape(-1)[0])
    out = dict(run=run_dir, step=step, states=states, variants={})
    key = jax.random.key(seed)
    for index, run_seed in enumerate(seeds):
        pick = jax.tree.map(lambda x: x[index], state)
        # An SPG run has no cost critic: its search is the "spg" variant, whose cost test never rejects; the
        # reward critic stands in for Q^c there, and the Q^c column is left empty.
        agent = pick.agent.agent if safe else pick.agent
        cost_params = pick.agent.cost_critic.params if safe else agent.critic_params
        num_updates = agent.num_updates
        sigma2 = linear_schedule(hparams.sigma2_start, hparams.sigma2_end, hparams.sigma2_decay_steps,
                                 num_updates.astype(jnp.float32))
        delta1, delta2 = (float(x) for x in safe_margins(hparams, num_updates)) if safe else (0.0, 0.0)
        key, pick_key, noise_key = jax.random.split(key, 3)
        rows = jax.random.randint(pick_key, (states,), 0, pick.replay.size)
        obs, stored = pick.replay.data.obs[rows], pick.replay.data.action[rows]
        mu = networks.actor_apply(agent.actor_params, obs)
        noise = jax.random.normal(noise_key, (states, config.spg_samples, action_size))
        q_batch = lambda a: networks.q1_apply(agent.critic_params, obs, a)  # noqa: E731
        qc_batch = lambda a: cost_networks.q1_apply(cost_params, obs, a)  # noqa: E731
        for name in VARIANTS if safe else ("spg",):
            test, d1, d2 = variant_settings(name, config.cost_test, delta1, delta2)

            found = batched_safe_search(networks, cost_networks, agent.critic_params, cost_params, obs, mu, stored,
                                        noise, sigma2, rounds, jnp.float32(d1), jnp.float32(d2), test)
            stats = search_stats(found, q_batch, qc_batch, mu)
            if not safe:
                stats["qc_change"] = float("nan")
            stats.update(seed=run_seed, num_updates=int(num_updates), sigma2=float(sigma2), cost_test=test,
                         delta1=d1, delta2=d2)
            out["variants"].setdefault(name, []).append(stats)
    return out


def main(argv=None) -> int:
    parser = OneLineParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--run", required=True, help="a Safe-SPG run folder with a checkpoint")
    parser.add_argument("--states", type=int, default=2048, help="replayed states per seed (default 2048)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.states < 1:
        parser.error(f"--states {args.states}: must be at least 1")

    from spgjax.config import ConfigError

    try:
        out = probe(args.run, args.states)
    except ConfigError as err:
        print(f"safe_search_probe.py: error: {err}", file=sys.stderr)
        return 2
    print(f"{out['run']} at step {out['step']:,}, {out['states']} replayed states per seed")
    print("| variant | seed | sigma^2 | delta1 | moved | Q(a*) - Q(mu) | below 0 | abs(a* - mu) | Q^c(a*) - Q^c(mu) "
          "| rejected |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, per_seed in out["variants"].items():
        for s in per_seed:
            print(f"| {name} | {s['seed']} | {s['sigma2']:.3f} | {s['delta1']:.4f} | {s['moved']:.3f} | "
                  f"{s['q_gain']:+.4f} | {s['q_below']:.3f} | {s['distance']:.3f} | {s['qc_change']:+.4f} | "
                  f"{s['rejected']:.3f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
