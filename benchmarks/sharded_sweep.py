"""Aggregate env steps/s of a vmapped seed sweep against the number of devices its seeds are sharded across.

Builds what ``experiments/run.py --devices N`` runs (spgjax/sharding.py: shard_map of vmap(chunk) over a
1-D mesh) for each N in ``--devices`` and times whole chunks after an untimed warm-up chunk; scaling
efficiency is (steps/s on N devices) / (N x steps/s on 1 device).

    python benchmarks/sharded_sweep.py --devices 1 2 4 8 --seeds 256 --out $OUT/gpu_sharded_sweep.json  # 8 GPUs
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python benchmarks/sharded_sweep.py --devices 1 2 4 \\
        --seeds 8 --eval-every 1000        # CPU: checks the script only (forced devices share the same cores)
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
from train_throughput import time_chunks  # noqa: E402

from spgjax import make_train, resolve  # noqa: E402
from spgjax.sharding import seed_mesh, sweep_functions  # noqa: E402


def measure(algo: str, env: str, seeds: int, devices: int, eval_every: int, chunks: int) -> dict:
    config, hparams = resolve(dict(algo=algo, env=env, steps=eval_every * 2, eval_every=eval_every,
                                   warmup_steps=eval_every, seeds=seeds, buffer_size=max(8 * eval_every, 100_000)))
    t0 = time.perf_counter()
    sweep = sweep_functions(make_train(config, seed_axis="seed"), hparams, range(seeds), seed_mesh(devices), "seed")
    state = sweep.init()
    compiled = sweep.chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    median, times = time_chunks(compiled, state, chunks)
    return dict(algo=algo, env=env, seeds=seeds, devices=devices, eval_every=eval_every, compile_s=compile_s,
                chunk_s=times, steps_per_s_total=seeds * eval_every / median)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="spg")
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--seeds", type=int, default=256)
    parser.add_argument("--devices", nargs="+", type=int, default=[1, 2, 4, 8])
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--chunks", type=int, default=2)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    available = len(jax.devices())
    bad = [d for d in args.devices if d < 1 or d > available or args.seeds % d]
    if bad:
        parser.error(f"--devices {bad}: each must divide --seeds {args.seeds} and be at most the {available} "
                     f"device(s) here")
    meta = run_meta(devices_available=available)
    results = []
    for n in args.devices:
        r = measure(args.algo, args.env, args.seeds, n, args.eval_every, args.chunks)
        base = next((x["steps_per_s_total"] for x in results if x["devices"] == 1), None)
        r["efficiency"] = None if base is None else r["steps_per_s_total"] / (n * base)
        results.append(r)
        write_results(args.out, meta, results)
        eff = "" if r["efficiency"] is None else f", efficiency {r['efficiency']:.2f}"
        print(f"{args.algo} {args.env} {args.seeds} seeds on {n} device(s): {r['steps_per_s_total']:,.0f} steps/s"
              f"{eff} (compile {r['compile_s']:.1f}s)", flush=True)
    print(f"\n{meta['device']} x {available} ({meta['platform']}), jax {meta['jax']}, {meta['date']}")


if __name__ == "__main__":
    main()
