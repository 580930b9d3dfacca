"""PointGoal environment steps/s at each level and number of envs (random actions, auto-reset included).

Steps go through spgjax's VecEnv (what training runs: the 10 MJX substeps, lidars, costs, goal respawns and
the fresh-layout reset when the 1000-step episodes end), inside one jitted lax.scan per call; compilation is
timed apart. Writes raw JSON and prints a table with the device, jax version and date.

    python benchmarks/pointgoal_envs.py --out benchmarks/results/cpu_pointgoal_envs.json
    python benchmarks/pointgoal_envs.py --num-envs 1 64 1024 4096 16384 --min-seconds 3 \\
        --out $OUT/gpu_pointgoal_envs.json        # on the GPU (one device call)

Safety-Gymnasium's own figure on one CPU core comes from benchmarks/safety_gymnasium_speed.py (side env).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from common import run_meta, write_results  # noqa: E402

from spgjax.envs import make_env  # noqa: E402


def random_rollout(env, num_envs: int, scan_steps: int):
    """A jitted ``(state, key) -> (state, summed reward, summed cost)``: ``scan_steps`` vector steps of uniform
    random actions through ``env`` (a VecEnv), auto-reset included."""

    @jax.jit
    def rollout(state, key):
        def body(state, k):
            action_key, reset_key = jax.random.split(k)
            action = jax.random.uniform(action_key, (num_envs, 2), minval=-1.0, maxval=1.0)
            state, out = env.step(state, action, reset_key)
            return state, (out.reward.sum(), out.cost.sum())

        state, (rewards, costs) = jax.lax.scan(body, state, jax.random.split(key, scan_steps))
        return state, rewards.sum(), costs.sum()

    return rollout


def measure(level: int, num_envs: int, scan_steps: int, min_seconds: float, **env_kwargs) -> dict:
    env = make_env(f"pointgoal{level}", "mjx", 1000, **env_kwargs)
    rollout = random_rollout(env, num_envs, scan_steps)

    t0 = time.perf_counter()
    # Jitted, so that the state's arrays are of the kind a jitted call returns: an eager state would make the
    # second call of `rollout` compile again (jit's cache tells the two apart).
    state = jax.jit(env.reset, static_argnums=1)(jax.random.key(0), num_envs)
    state, r, c = rollout(state, jax.random.key(1))
    jax.block_until_ready(r)
    compile_s = time.perf_counter() - t0
    calls, run_s, cost = 0, 0.0, 0.0
    while calls < 2 or run_s < min_seconds:
        t0 = time.perf_counter()
        state, r, c = rollout(state, jax.random.key(2 + calls))
        jax.block_until_ready(r)
        run_s += time.perf_counter() - t0
        cost += float(c)
        calls += 1
    steps = calls * scan_steps * num_envs
    # Latency: wall time of one vector step (all num_envs envs at once), what a test episode (num_envs 1) or
    # an off-policy training step (a few envs) waits for.
    return dict(level=level, num_envs=num_envs, scan_steps=scan_steps, calls=calls, env_steps=steps,
                compile_s=compile_s, run_s=run_s, steps_per_s=steps / run_s,
                ms_per_vector_step=1e3 * run_s / (calls * scan_steps), cost_rate=cost / steps,
                **{k: v for k, v in env_kwargs.items()})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--num-envs", nargs="+", type=int, default=[1, 64, 1024, 4096])
    parser.add_argument("--env-steps", type=int, default=20000,
                        help="env steps (all envs) per timed call; the scan length is this / num_envs, at least 1")
    parser.add_argument("--max-scan", type=int, default=1000, help="longest scan per call")
    parser.add_argument("--min-seconds", type=float, default=2.0, help="timed calls repeat until this much time")
    parser.add_argument("--vase-vase-contacts", action="store_true", help="also time level 2 with vase-vase contacts")
    parser.add_argument("--model", action="append", default=None, metavar="NAME=JSON",
                        help="a PointGoalConfig variant to time, as a name and JSON overrides, e.g. "
                             "'it4={\"solver_iterations\": 4}' (repeatable; default: the level's defaults)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    meta = run_meta()
    results = []
    print(f"{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}", flush=True)
    print(f"{'model':>10} {'level':>5} {'num_envs':>8} {'steps/s':>12} {'ms/step':>9} {'compile s':>9} "
          f"{'cost rate':>9}", flush=True)
    models = [("default", {})]
    if args.model:
        models = []
        for spec in args.model:
            name, _, overrides = spec.partition("=")
            try:
                models.append((name, json.loads(overrides) if overrides else {}))
            except json.JSONDecodeError as e:
                parser.error(f"--model {spec!r}: the part after '=' is not JSON ({e})")
    runs = [(name, level, n, dict(overrides)) for name, overrides in models for level in args.levels
            for n in args.num_envs]
    if args.vase_vase_contacts:
        runs += [("vase_vase", 2, n, {"vase_vase_contacts": True}) for n in args.num_envs]
    for name, level, n, kwargs in runs:
        scan = max(1, min(args.max_scan, args.env_steps // n))
        r = dict(model=name, **measure(level, n, scan, args.min_seconds, **kwargs))
        results.append(r)
        write_results(args.out, meta, results)  # after each row: a run cut short keeps what it measured
        print(f"{name:>10} {level:>5} {n:>8} {r['steps_per_s']:>12.0f} {r['ms_per_vector_step']:>9.3f} "
              f"{r['compile_s']:>9.1f} {r['cost_rate']:>9.3f}", flush=True)


if __name__ == "__main__":
    main()
