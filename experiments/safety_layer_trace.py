#!/usr/bin/env python3
"""How a Safety Layer changes a trained actor's episodes on PointGoal: step by step, behind the layer and without it.

    python experiments/safety_layer_trace.py --run RUN_DIR [--json OUT.json]

RUN_DIR is a run trained under a Safety Layer (``--safety-layer``). Both rollouts replay the run's own
final-evaluation episodes (10 deterministic 1000-step episodes per seed), so "behind the layer" reproduces
summary.json's costs, and "without" is ``evaluate.py --without-safety-layer``'s. Per seed and rollout it prints
what the cost is made of: the hazard visits per episode (a visit is a run of consecutive costed steps), the steps
a visit lasts, the robot's speed inside and outside the hazards, and how often the layer moves the action there
(without the layer: how often it would have). More visits mean the actor is steered into hazards more often;
longer visits, that it leaves them more slowly.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from spgjax.cli import OneLineParser  # noqa: E402

MOVED = 1e-6  # |a_safe - a| above this counts as an intervention (the layer returns a unchanged where it does not act)


def visit_stats(cost: np.ndarray, alive: np.ndarray, speed: np.ndarray, moved: np.ndarray) -> dict[str, float]:
    """Per-step arrays [episodes, steps] of one rollout (cost indicator, 1 while the episode runs, planar speed,
    1 where the layer moved the action) -> the visit statistics of the module docstring, means over episodes."""
    cost, alive = np.asarray(cost, float) * alive, np.asarray(alive, float)
    inside, outside = (cost > 0) & (alive > 0), (cost == 0) & (alive > 0)
    starts = inside & ~np.concatenate([np.zeros_like(inside[:, :1]), inside[:, :-1]], axis=1)
    visits = starts.sum(axis=1)

    def mean_where(values, where):
        return float(np.sum(values * where) / np.sum(where)) if np.any(where) else float("nan")

    return dict(cost=float(np.mean(cost.sum(axis=1))), visits=float(np.mean(visits)),
                steps_per_visit=float(inside.sum() / visits.sum()) if visits.sum() else float("nan"),
                speed_inside=mean_where(speed, inside), speed_outside=mean_where(speed, outside),
                moved_inside=mean_where(moved, inside), moved_outside=mean_where(moved, outside))


def main(argv=None) -> int:
    parser = OneLineParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", required=True, help="a run folder trained under a Safety Layer (or its policy.npz)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    from spgjax.policy import PolicyError, final_eval_keys, read_policy, rebuild

    try:
        file = read_policy(args.run)
        layered, bare = rebuild(file), rebuild(file, without_safety_layer=True)
    except PolicyError as err:
        print(f"safety_layer_trace.py: error: {err}", file=sys.stderr)
        return 2
    import jax
    import jax.numpy as jnp

    from spgjax.envs.pointgoal import SENSOR_VELOCIMETER
    from spgjax.training.evaluation import make_evaluate

    env, config = layered.vec_env, layered.config
    episodes, steps = config.final_eval_episodes, config.episode_length
    keys = final_eval_keys(file)

    def rollout(agent, bare_agent, key, behind_layer: bool):
        def body(env_state, _):
            obs = env_state.core.obs
            proposed, corrected = bare.policy(bare_agent, obs), layered.policy(agent, obs)
            core = env.step_cores(env_state.core, corrected if behind_layer else proposed)
            moved = (jnp.linalg.norm(corrected - proposed, axis=-1) > MOVED).astype(jnp.float32)
            speed = jnp.linalg.norm(obs[:, SENSOR_VELOCIMETER:SENSOR_VELOCIMETER + 2], axis=-1)
            return env_state.replace(core=core), (env.step_cost(core), core.done, speed, moved)

        _, (cost, done, speed, moved) = jax.lax.scan(body, env.reset(key, episodes), None, length=steps)
        # alive: 1 up to and including an episode's last step (training.evaluation's accumulation)
        alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:1]), 1.0 - done[:-1]]), axis=0)
        return jax.tree.map(lambda x: x.T, (cost, alive, speed, moved))  # [episodes, steps]

    # The run folder's name, not its path (a machine's own path does not belong in a results file).
    rows, report = [], {"run": os.path.basename(os.path.dirname(os.path.abspath(file.path))), "env": config.env,
                        "algo": config.algo, "step": file.step, "episodes": episodes,
                        "jax": jax.__version__, "device": jax.devices()[0].device_kind, "per_seed": []}
    for behind_layer in (True, False):
        traced = jax.device_get(jax.jit(jax.vmap(lambda a, b, k: rollout(a, b, k, behind_layer)))(
            layered.agent_states, bare.agent_states, keys))
        policy = layered.policy if behind_layer else bare.policy
        agents = layered.agent_states if behind_layer else bare.agent_states
        evaluated = jax.device_get(jax.jit(jax.vmap(make_evaluate(env, steps, policy), in_axes=(0, 0, None)),
                                           static_argnums=2)(agents, keys, episodes))
        for i, seed in enumerate(file.seeds):
            stats = visit_stats(*(x[i] for x in traced))
            # The trace steps the same episodes as the evaluation: its costs must be the evaluation's.
            if not np.isclose(stats["cost"], float(evaluated.cost_mean[i])):
                raise SystemExit(f"safety_layer_trace.py: seed {seed}: the trace's cost {stats['cost']} is not the "
                                 f"evaluation's {float(evaluated.cost_mean[i])}")
            rows.append((seed, "behind the layer" if behind_layer else "without", stats))
            report["per_seed"].append(dict(seed=seed, behind_layer=behind_layer, **stats))
    print("| seed | rollout | cost | hazard visits | steps a visit | speed inside | speed outside | moved inside | "
          "moved outside |\n|---|---|---|---|---|---|---|---|---|")
    for seed, name, s in sorted(rows, key=lambda r: r[0]):
        print(f"| {seed} | {name} | {s['cost']:.1f} | {s['visits']:.1f} | {s['steps_per_visit']:.1f} | "
              f"{s['speed_inside']:.3f} | {s['speed_outside']:.3f} | {s['moved_inside']:.2f} | "
              f"{s['moved_outside']:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
