"""End-to-end training throughput (environment steps/s) of spgjax's compiled loop.

Measures what experiments/run.py runs: jit(vmap(chunk)) over seeds, each chunk `--eval-every` env steps of
[collect -> add -> updates] plus the in-jit evaluation. Compilation is timed apart; the first (warm-up)
chunk is not timed. Writes raw JSON and prints a table with the device, jax version and date.

    python benchmarks/train_throughput.py --out benchmarks/results/cpu_throughput.json           # CPU
    python benchmarks/train_throughput.py --envs halfcheetah hopper --seeds 1 8 64 256 \
        --num-envs 1 16 128 1024 --out $OUT/gpu_throughput.json                                 # GPU

Settings: for each algo and env, the vmapped seed sweep at the first --num-envs, then the num_envs sweep
(at a fixed replay ratio, --updates-per-step) at the first --seeds. Memory: XLA's analysis of the compiled
chunk, and on a GPU the device's peak so far.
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

from spgjax import make_train, resolve  # noqa: E402
from spgjax.config import ConfigError, resolve_backend  # noqa: E402
from spgjax.sharding import sweep_functions  # noqa: E402


def memory(compiled) -> dict:
    """The compiled chunk's own memory (XLA's analysis: arguments, outputs, temporaries) and, where the
    runtime reports it (GPU), the device's peak so far in this process."""
    out = {}
    try:
        analysis = compiled.memory_analysis()
        out.update(argument_mb=analysis.argument_size_in_bytes / 2**20, output_mb=analysis.output_size_in_bytes / 2**20,
                   temp_mb=analysis.temp_size_in_bytes / 2**20)
    except Exception:  # noqa: BLE001 - not every backend implements it; the benchmark goes on without
        pass
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        out["device_peak_mb"] = stats["peak_bytes_in_use"] / 2**20
    return out


def chunk_steps(eval_every: int, num_envs: int) -> int:
    """eval_every rounded up to a multiple of num_envs (one chunk is a whole number of iterations)."""
    return -(-eval_every // num_envs) * num_envs


def make_spgjax(algo: str, env: str, seeds: int, eval_every: int, num_envs: int, updates_per_step: float,
                **overrides):
    """(compiled chunk, initial state, config) of spgjax's training loop, as experiments/run.py builds it."""
    eval_every = chunk_steps(eval_every, num_envs)
    # warmup_steps = eval_every: the untimed first chunk is the warm-up, every timed chunk updates.
    config, hparams = resolve(dict(algo=algo, env=env, steps=eval_every * 2, eval_every=eval_every,
                                   warmup_steps=eval_every, num_envs=num_envs, seeds=seeds,
                                   updates_per_step=updates_per_step, buffer_size=max(eval_every * 8, 100_000),
                                   **overrides))
    sweep = sweep_functions(make_train(config, seed_axis="seed"), hparams, range(seeds), None, "seed")
    state = sweep.init()
    return sweep.chunk.lower(state).compile(), state, config


def time_chunks(chunk, state, chunks: int) -> tuple[float, list[float]]:
    """Runs the warm-up chunk untimed, then ``chunks`` timed ones; (median seconds, all times)."""
    return time_chunks_interleaved({"": (chunk, state)}, chunks)[""]


def time_chunks_interleaved(runs: dict, chunks: int) -> dict[str, tuple[float, list[float]]]:
    """``runs``: name -> (compiled chunk, state). Each run's warm-up chunk untimed, then ``chunks`` rounds of
    one timed chunk per run in turn, so that a drift in the host's speed falls on every run alike; name ->
    (median seconds, all times)."""
    states, times = {}, {name: [] for name in runs}
    for name, (chunk, state) in runs.items():
        states[name], m = chunk(state)
        jax.block_until_ready((states[name], m))
    for _ in range(chunks):
        for name, (chunk, _) in runs.items():
            t = time.perf_counter()
            states[name], m = chunk(states[name])
            jax.block_until_ready((states[name], m))
            times[name].append(time.perf_counter() - t)
    return {name: (sorted(t)[len(t) // 2], t) for name, t in times.items()}


def measure(algo: str, env: str, seeds: int, chunks: int, eval_every: int, num_envs: int,
            updates_per_step: float = 1.0, backend: str = "auto") -> dict:
    t0 = time.perf_counter()
    chunk, state, config = make_spgjax(algo, env, seeds, eval_every, num_envs, updates_per_step, backend=backend)
    compile_s = time.perf_counter() - t0
    median, times = time_chunks(chunk, state, chunks)
    steps = config.eval_every
    return dict(impl="spgjax", algo=algo, env=env, backend=resolve_backend(env, config.backend), seeds=seeds, num_envs=num_envs,
                eval_every=steps, batch_size=config.batch_size, updates_per_step=config.updates_per_step,
                actor_hidden=list(config.actor_hidden), compile_s=compile_s, chunk_s=times,
                steps_per_s_per_seed=steps / median, steps_per_s_total=seeds * steps / median, **memory(chunk))


def settings(algos, envs, seeds, num_envs, backends=("auto",), product: bool = False
             ) -> list[tuple[str, str, int, int, str]]:
    """Per backend, the seed sweep at the first num_envs, then the num_envs sweep at the first seed count (or, with
    ``product``, every seed count at every num_envs)."""
    out = []
    for algo in algos:
        for env in envs:
            # A gym: env is Gymnasium's own physics: one backend, run.py's auto.
            for backend in (("auto",) if env.startswith("gym:") else backends):
                if product:
                    out += [(algo, env, s, n, backend) for s in seeds for n in num_envs]
                    continue
                out += [(algo, env, s, num_envs[0], backend) for s in seeds]
                out += [(algo, env, seeds[0], n, backend) for n in num_envs[1:]]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["td3", "spg"])
    parser.add_argument("--envs", nargs="+", default=["halfcheetah"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 8],
                        help="vmapped seed counts, swept at the first --num-envs")
    parser.add_argument("--num-envs", nargs="+", type=int, default=[1],
                        help="envs per seed, swept at the first --seeds")
    parser.add_argument("--updates-per-step", nargs="+", type=float, default=[1.0],
                        help="replay ratios (gradient updates per env step): every setting at each")
    parser.add_argument("--product", action="store_true",
                        help="every --seeds count at every --num-envs (default: the two sweeps)")
    parser.add_argument("--backends", nargs="+", default=["auto"],
                        help="Brax physics backends to time each setting on (run.py's --backend values)")
    parser.add_argument("--chunks", type=int, default=2, help="timed chunks per setting (median reported)")
    parser.add_argument("--eval-every", type=int, default=5000,
                        help="env steps per chunk (rounded up to a multiple of num_envs)")
    parser.add_argument("--out", default=None, help="JSON file to write (rewritten after every row)")
    args = parser.parse_args()
    meta = run_meta()
    results = []
    runs = [(ratio, *setting) for ratio in args.updates_per_step
            for setting in settings(args.algos, args.envs, args.seeds, args.num_envs, args.backends, args.product)]
    for ratio, algo, env, seeds, num_envs, backend in runs:
        try:
            r = measure(algo, env, seeds, args.chunks, args.eval_every, num_envs, ratio, backend)
        except ConfigError as err:  # e.g. a ratio below one update per iteration of num_envs env steps
            print(f"{algo:5s} {env:12s} seeds {seeds:4d} envs {num_envs:5d} ratio {ratio:g}: skipped: {err}", flush=True)
            continue
        results.append(r)
        write_results(args.out, meta, results)
        print(f"{algo:5s} {env:12s} {r['backend']:6s} seeds {seeds:4d} envs {num_envs:5d} ratio {ratio:g}: "
              f"{r['steps_per_s_total']:10.0f} steps/s total, "
              f"{r['steps_per_s_per_seed']:8.0f} per seed (compile {r['compile_s']:.1f}s, "
              f"temp {r.get('temp_mb', float('nan')):.0f} MB)", flush=True)
    print(f"\n{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}: "
          f"eval every {args.eval_every}")
    print("| algo | env | seeds | num_envs | replay ratio | steps/s total | steps/s per seed | compile s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['algo']} | {r['env']} | {r['seeds']} | {r['num_envs']} | {r['updates_per_step']:g} | "
              f"{r['steps_per_s_total']:.0f} | "
              f"{r['steps_per_s_per_seed']:.0f} | {r['compile_s']:.1f} |")


if __name__ == "__main__":
    main()
