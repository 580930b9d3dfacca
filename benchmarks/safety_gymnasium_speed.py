"""Safety-Gymnasium 1.0.0's own PointGoal steps/s on one CPU core (random actions, resets included).

The reference beside benchmarks/pointgoal_envs.py. Runs in the Python 3.10 side environment that
tests/fixtures/build_safety_gymnasium_fixtures.sh builds (spgjax is not imported), pinned to one core:

    taskset -c 0 .sidevenv/safety-gymnasium/bin/python benchmarks/safety_gymnasium_speed.py \\
        --out benchmarks/results/cpu_safety_gymnasium.json
"""

import argparse
import datetime
import json
import os
import platform
import sys
import time

import mujoco
import numpy as np
import safety_gymnasium
from common import command_line  # benchmarks/, this script's folder; imports no jax


def measure(level: int, steps: int) -> dict:
    env = safety_gymnasium.make(f"SafetyPointGoal{level}-v0")
    env.reset(seed=level)
    rng = np.random.default_rng(level)
    actions = rng.uniform(-1, 1, (steps, 2))
    resets = 0
    t0 = time.perf_counter()
    for t in range(steps):
        _, _, _, terminated, truncated, _ = env.step(actions[t])
        if terminated or truncated:
            env.reset()
            resets += 1
    elapsed = time.perf_counter() - t0
    env.close()
    return dict(level=level, steps=steps, resets=resets, seconds=elapsed, steps_per_s=steps / elapsed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    meta = dict(device=f"{platform.processor() or platform.machine()} CPU, cores {cores}", platform="cpu",
                jax="n/a (safety-gymnasium %s, mujoco %s, python %s)" % (
                    safety_gymnasium.__version__, mujoco.__version__, platform.python_version()),
                date=datetime.date.today().isoformat(), cpu_count=os.cpu_count(),
                command=command_line(sys.argv))
    results = []
    for level in args.levels:
        r = measure(level, args.steps)
        results.append(r)
        print(f"level {level}: {r['steps_per_s']:.0f} steps/s ({r['steps']} steps, {r['resets']} resets)", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(meta=meta, results=results), f, indent=2)


if __name__ == "__main__":
    main()
