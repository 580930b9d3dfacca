"""End-to-end training throughput (environment steps/s) of spgjax's compiled loop.

Measures what experiments/run.py runs: jit(vmap(chunk)) over seeds, each chunk `--eval-every` env steps of
[collect -> add -> updates] plus the in-jit evaluation. Compilation is timed apart; the first (warm-up)
chunk is not timed. Writes raw JSON and prints a table with the device, jax version and date.

    python benchmarks/train_throughput.py --out benchmarks/results/cpu_throughput.json           # CPU
    python benchmarks/train_throughput.py --seeds 1 8 64 --chunks 3 --out $OUT/gpu.json          # GPU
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
import jax.numpy as jnp  # noqa: E402

from spgjax import make_train, resolve  # noqa: E402


def measure(algo: str, env: str, seeds: int, chunks: int, eval_every: int, num_envs: int) -> dict:
    # warmup_steps = eval_every: the untimed first chunk is the warm-up, every timed chunk updates.
    steps = eval_every * (chunks + 1)
    config, hparams = resolve(dict(algo=algo, env=env, steps=steps, eval_every=eval_every, warmup_steps=eval_every,
                                   num_envs=num_envs, seeds=seeds, buffer_size=steps))
    trainer = make_train(config, seed_axis="seed")
    keys = jax.vmap(jax.random.key)(jnp.arange(seeds, dtype=jnp.uint32))
    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(keys, hparams)
    chunk = jax.jit(jax.vmap(trainer.chunk, axis_name="seed"), donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - t0
    state, m = chunk(state)
    jax.block_until_ready(m)
    times = []
    for _ in range(chunks):
        t = time.perf_counter()
        state, m = chunk(state)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t)
    median = sorted(times)[len(times) // 2]
    return dict(algo=algo, env=env, seeds=seeds, num_envs=num_envs, eval_every=eval_every,
                batch_size=config.batch_size, updates_per_step=config.updates_per_step,
                actor_hidden=list(config.actor_hidden), compile_s=compile_s, chunk_s=times,
                steps_per_s_per_seed=eval_every / median, steps_per_s_total=seeds * eval_every / median)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["ddpg", "td3"])
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--chunks", type=int, default=2, help="timed chunks per setting (median reported)")
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--out", default=None, help="JSON file to write")
    args = parser.parse_args()
    meta = run_meta()
    results = []
    for algo in args.algos:
        for seeds in args.seeds:
            r = measure(algo, args.env, seeds, args.chunks, args.eval_every, args.num_envs)
            results.append(r)
            print(f"{algo:5s} seeds {seeds:4d}: {r['steps_per_s_total']:10.0f} steps/s total, "
                  f"{r['steps_per_s_per_seed']:8.0f} per seed (compile {r['compile_s']:.1f}s)", flush=True)
    write_results(args.out, meta, results)
    print(f"\n{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}: {args.env}, "
          f"num_envs {args.num_envs}, eval every {args.eval_every}")
    print("| algo | seeds | steps/s total | steps/s per seed | compile s |")
    print("|---|---|---|---|---|")
    for r in results:
        print(f"| {r['algo']} | {r['seeds']} | {r['steps_per_s_total']:.0f} | {r['steps_per_s_per_seed']:.0f} | "
              f"{r['compile_s']:.1f} |")


if __name__ == "__main__":
    main()
