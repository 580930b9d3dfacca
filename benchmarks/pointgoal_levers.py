"""PointGoal step variants timed against each other on one machine in one run, interleaved (issue 45's levers).

Each variant is a ``PointGoalConfig`` override (name=JSON); the first is the baseline. Every variant's rollout
(random actions through spgjax's VecEnv, as benchmarks/pointgoal_envs.py) is compiled first; then ``--rounds``
rounds time one call of each variant in turn, the order rotated each round, so that a slow spell of the machine
falls on every variant alike. Every call of a round starts from the same state (the envs' reset, the same for
every variant) with the same key: a step's work depends on its contacts and resets, so variants whose states
had drifted apart (float rounding, then chaos) would time different work. Reported per variant: the median env steps/s over rounds, and the median over
rounds of its ratio to the baseline's call in the same round (with the lowest and highest of those ratios).

    python benchmarks/pointgoal_levers.py --levels 1 2 --num-envs 16 \\
        --variant 'before={}' --variant 'sensors_once={"substep_sensors": false}' \\
        --out benchmarks/results/cpu_pointgoal_levers.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from common import run_meta, write_results  # noqa: E402
from pointgoal_envs import random_rollout  # noqa: E402

from spgjax.envs import make_env  # noqa: E402


def compiled_rollout(level: int, num_envs: int, scan_steps: int, overrides: dict):
    """(reset state, call, compile seconds): ``call(state, key) -> (state, reward, cost)`` runs ``scan_steps`` vector
    steps. The seconds are the reset and the first call, compilation included (the committed 2026-12-21 figures
    also include a second compile of the reset, which this no longer does)."""
    env = make_env(f"pointgoal{level}", "mjx", 1000, **overrides)
    rollout = random_rollout(env, num_envs, scan_steps)
    t0 = time.perf_counter()
    start = jax.jit(env.reset, static_argnums=1)(jax.random.key(0), num_envs)  # not donated: every round reuses it
    _, _, cost = rollout(start, jax.random.key(1))
    jax.block_until_ready(cost)
    return start, rollout, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--scan-steps", type=int, default=200, help="vector steps per timed call")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--variant", action="append", required=True, metavar="NAME=JSON",
                        help="a PointGoalConfig override, e.g. 'fixed={\"solver_loop\": \"fixed\"}'; the first is "
                             "the baseline (repeatable)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    variants = []
    for spec in args.variant:
        name, _, overrides = spec.partition("=")
        try:
            variants.append((name, json.loads(overrides) if overrides else {}))
        except json.JSONDecodeError as e:
            parser.error(f"--variant {spec!r}: the part after '=' is not JSON ({e})")
    meta = run_meta(num_envs=args.num_envs, scan_steps=args.scan_steps, rounds=args.rounds)
    print(f"{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}", flush=True)
    results = []
    for level in args.levels:
        built = {}
        for name, overrides in variants:
            state, call, compile_s = compiled_rollout(level, args.num_envs, args.scan_steps, overrides)
            built[name] = [state, call, compile_s]
            print(f"level {level} {name}: compiled in {compile_s:.1f} s", flush=True)
        seconds = {name: [] for name, _ in variants}
        names = [name for name, _ in variants]
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[: r % len(names)]:
                state, call, _ = built[name]
                t0 = time.perf_counter()
                _, _, cost = call(state, jax.random.key(100 + r))
                jax.block_until_ready(cost)
                seconds[name].append(time.perf_counter() - t0)
        steps = args.scan_steps * args.num_envs
        base = seconds[names[0]]
        print(f"{'variant':>18} {'level':>5} {'steps/s':>9} {'vs ' + names[0]:>14} {'range':>13} {'compile s':>9}")
        for name, overrides in variants:
            ratios = [b / s for b, s in zip(base, seconds[name])]
            row = dict(variant=name, overrides=overrides, level=level, num_envs=args.num_envs,
                       steps_per_s=statistics.median(steps / s for s in seconds[name]),
                       ratio_median=statistics.median(ratios), ratio_min=min(ratios), ratio_max=max(ratios),
                       seconds=seconds[name], compile_s=built[name][2])
            results.append(row)
            print(f"{name:>18} {level:>5} {row['steps_per_s']:>9.0f} {row['ratio_median']:>13.3f}x "
                  f"[{row['ratio_min']:.3f}, {row['ratio_max']:.3f}] {row['compile_s']:>9.1f}", flush=True)
        write_results(args.out, meta, results)


if __name__ == "__main__":
    main()
