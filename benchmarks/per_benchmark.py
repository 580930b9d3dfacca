"""Prioritised replay cost: one sample (batch 256) plus one priority update, against buffer size.

spgjax's sum tree (spgjax/replay/prioritised.py) beside Flashbax's prioritised flat buffer (a benchmark-only dependency:
`pip install flashbax`; skipped when it is missing), on halfcheetah-sized transitions (17 obs, 6 actions).
Timed as training uses it: a jitted lax.scan of `--steps` sample + update steps carrying the buffer state
(so updates can happen in place), median of `--repeats` synchronised calls after compilation, divided by
`--steps`. Writes JSON, prints a table.

    python benchmarks/per_benchmark.py --out benchmarks/results/cpu_per.json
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

from spgjax.replay.prioritised import prioritised_replay  # noqa: E402
from spgjax.replay import Transition  # noqa: E402

OBS, ACT, BATCH, ADD = 17, 6, 256, 1000


def _items(n, key):
    k1, k2 = jax.random.split(key)
    return Transition(obs=jax.random.normal(k1, (n, OBS)), action=jax.random.uniform(k2, (n, ACT)),
                      reward=jnp.zeros(n), next_obs=jax.random.normal(k1, (n, OBS)), terminated=jnp.zeros(n),
                      cost=jnp.zeros(n), constraints=jnp.zeros((n, 0)))


def _scanned(step, steps):
    @jax.jit
    def run(state, key):
        state, rewards = jax.lax.scan(step, state, jax.random.split(key, steps))
        return state, rewards.sum()

    return run


def _median_time(fn, state, repeats, steps):
    out = fn(state, jax.random.key(0))
    jax.block_until_ready(out)
    times = []
    for i in range(repeats):
        t = time.perf_counter()
        out = fn(state, jax.random.key(i + 1))
        jax.block_until_ready(out)
        times.append((time.perf_counter() - t) / steps)
    return sorted(times)[len(times) // 2]


def time_spgjax(capacity, repeats, steps):
    buf = prioritised_replay(capacity, BATCH)
    example = jax.tree.map(lambda x: x[0], _items(1, jax.random.key(0)))
    state = buf.init(example)
    add = jax.jit(buf.add)
    for i in range(max(1, capacity // ADD)):
        state = add(state, _items(min(ADD, capacity), jax.random.key(i)))

    def step(state, key):
        k1, k2 = jax.random.split(key)
        batch, info = buf.sample(state, k1)
        return buf.update(state, info.indices, jax.random.uniform(k2, (BATCH,))), batch.reward.sum()

    return _median_time(_scanned(step, steps), state, repeats, steps)


def time_flashbax(capacity, repeats, steps, device):
    import flashbax as fbx

    add_batch = min(ADD, capacity // 4)  # flashbax needs max_length // add_batch_size > 2
    buf = fbx.make_prioritised_flat_buffer(max_length=capacity, min_length=BATCH, sample_batch_size=BATCH,
                                           add_batch_size=add_batch, device=device)
    example = jax.tree.map(lambda x: x[0], _items(1, jax.random.key(0)))
    state = buf.init(example)
    add = jax.jit(buf.add)
    for i in range(max(1, capacity // add_batch) + 1):
        state = add(state, _items(add_batch, jax.random.key(i)))

    def step(state, key):
        k1, k2 = jax.random.split(key)
        sample = buf.sample(state, k1)
        return buf.set_priorities(state, sample.indices, jax.random.uniform(k2, (BATCH,))), sample.probabilities.sum()

    return _median_time(_scanned(step, steps), state, repeats, steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", type=int, default=[1_000, 10_000, 100_000, 1_000_000])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--steps", type=int, default=50, help="sample + update steps per timed call")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    meta = run_meta()
    try:
        import importlib.metadata

        import flashbax

        meta["flashbax"] = importlib.metadata.version("flashbax")
    except ImportError:
        flashbax = None
    results = []
    for size in args.sizes:
        row = dict(size=size, batch=BATCH, spgjax_ms=1e3 * time_spgjax(size, args.repeats, args.steps))
        if flashbax is not None:
            row["flashbax_ms"] = 1e3 * time_flashbax(size, args.repeats, args.steps, "gpu" if meta["platform"] == "gpu" else "cpu")
        results.append(row)
        print(row, flush=True)
    write_results(args.out, meta, results)
    print(f"\n{meta['device']} ({meta['platform']}), jax {meta['jax']}, flashbax {meta.get('flashbax', '-')}, {meta['date']}")
    print("| buffer size | spgjax sample+update ms | flashbax sample+update ms |")
    print("|---|---|---|")
    for r in results:
        print(f"| {r['size']} | {r['spgjax_ms']:.3f} | {r.get('flashbax_ms', float('nan')):.3f} |")


if __name__ == "__main__":
    main()
