"""Environment steps/s of each Brax backend through spgjax's VecEnv (random actions, auto-reset included).

This is the measurement behind `--backend auto`. Writes raw JSON and prints a table with device, jax, date.

    python benchmarks/env_backends.py --out benchmarks/results/cpu_env_backends.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from common import run_meta, write_results  # noqa: E402

from spgjax.envs import make_env  # noqa: E402


def measure(name: str, backend: str, num_envs: int, steps: int) -> dict:
    env = make_env(name, backend)

    @jax.jit
    def rollout(state, key):
        def body(state, k):
            action_key, reset_key = jax.random.split(k)
            action = jax.random.uniform(action_key, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
            state, out = env.step(state, action, reset_key)
            return state, out.reward

        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, rewards.sum()

    t0 = time.perf_counter()
    # A jitted reset, as in benchmarks/pointgoal_envs.py: there an eager PointGoal state made the timed (second)
    # call compile again. Brax's own envs were checked not to (one compiled version), so earlier figures stand.
    state = jax.jit(env.reset, static_argnums=1)(jax.random.key(0), num_envs)
    state, r = rollout(state, jax.random.key(1))
    jax.block_until_ready(r)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, r = rollout(state, jax.random.key(2))
    jax.block_until_ready(r)
    run_s = time.perf_counter() - t0
    return dict(env=name, backend=backend, num_envs=num_envs, steps=steps, compile_s=compile_s,
                steps_per_s=steps * num_envs / run_s)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["halfcheetah", "hopper", "inverted_pendulum"])
    parser.add_argument("--backends", nargs="+", default=["spring", "positional", "generalized", "mjx"])
    parser.add_argument("--num-envs", nargs="+", type=int, default=[1])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    meta = run_meta()
    results = []
    for name in args.envs:
        for backend in args.backends:
            for n in args.num_envs:
                r = measure(name, backend, n, args.steps)
                results.append(r)
                print(f"{name:18s} {backend:12s} n={n:5d}: {r['steps_per_s']:12.0f} steps/s "
                      f"(compile {r['compile_s']:.1f}s)", flush=True)
    write_results(args.out, meta, results)
    print(f"\n{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}")
    print("| env | backend | num_envs | steps/s |")
    print("|---|---|---|---|")
    for r in results:
        print(f"| {r['env']} | {r['backend']} | {r['num_envs']} | {r['steps_per_s']:.0f} |")


if __name__ == "__main__":
    main()
