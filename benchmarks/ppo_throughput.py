"""Env steps/s of PPO training: spgjax's ``--algo ppo`` beside Brax's own PPO (brax.training.agents.ppo) on the
same env, backend, card and batch settings, at each of ``--num-envs``.

Matched settings per point: N envs, unrolls of ``--unroll-length`` steps, one unroll per update (Brax:
batch_size = N / minibatches, so that batch_size x num_minibatches = N trajectories, one unroll of all envs),
``--minibatches`` minibatches, ``--epochs`` epochs, policy 4 x 32 and value 5 x 256 (Brax's defaults), observation
normalisation, Adam 3e-4. What differs and is not a setting: Brax squashes actions with tanh and its layers are
swish (spgjax: a clipped Gaussian and tanh layers, agents/ppo.py); Brax masks the advantage at a time limit where
spgjax bootstraps from the true final state; spgjax's update steps two Adams (policy and value); and Brax's
auto-reset puts an ended env back to the first state it was reset to, where spgjax's VecEnv draws a new
initial state (on PointGoal, a new layout of goal and hazards for every episode, as Safety Gym does).

Timing: spgjax runs compiled chunks of ``--updates`` updates and of one update, alternating, each ending with
its one 1000-step test episode; steps/s is (updates - 1) x the rollout over the difference of their medians over
``--repeats`` (training alone: the evaluation, 1000 sequential steps of one env, cancels; ``with_eval_sps`` keeps
it, as a run of chunks this short would see it). Each is compiled and run once untimed first.
Brax's figure is its own 'training/sps' (env steps of a training epoch over its wall time, evaluation excluded)
from ``--repeats`` epochs after the first two, median. Brax 0.14.2's PPO calls ``jax.device_put_replicated``, which
jax 0.10 removed: a one-device stand-in (a leading axis of one, as pmap over one device takes) is installed
when it is missing, and said so in the JSON.

    python benchmarks/ppo_throughput.py --envs halfcheetah --num-envs 256 1024 --out benchmarks/results/cpu_ppo.json
    python benchmarks/ppo_throughput.py --envs halfcheetah ant pointgoal1 --num-envs 256 1024 4096 16384 \\
        --out $OUT/gpu_ppo.json                                                                         # GPU
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from common import run_meta, write_results  # noqa: E402

from spgjax.config import resolve, resolve_backend  # noqa: E402


def spgjax_sps(env: str, num_envs: int, args) -> dict:
    from spgjax import make_train

    rollout = num_envs * args.unroll_length
    config, hparams = resolve(dict(algo="ppo", env=env, num_envs=num_envs, unroll_length=args.unroll_length,
                                   unrolls_per_update=1, ppo_minibatches=args.minibatches, ppo_epochs=args.epochs,
                                   actor_hidden=(32,) * 4, critic_hidden=(256,) * 5, eval_every=rollout * args.updates,
                                   steps=rollout * args.updates * (args.repeats + 1), anneal_lr=False,
                                   # Every epoch runs and no clip (PointGoal's defaults stop at a KL and clip).
                                   target_kl=0.0, max_grad_norm=0.0))
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    # Chunks of ``updates`` updates and of one, each ending in its test episode: their difference is
    # updates - 1 updates of training alone (the evaluation, 1000 sequential steps of one env, and the call's
    # overhead cancel), as Brax's figure leaves its evaluation out.
    long_chunk = jax.jit(trainer.chunk_of(rollout * args.updates), donate_argnums=0)
    short_chunk = jax.jit(trainer.chunk_of(rollout), donate_argnums=0)
    t0 = time.perf_counter()
    for chunk in (long_chunk, short_chunk):  # compile (and run) each once, untimed
        state, metrics = chunk(state)
        jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - t0
    times = {"long": [], "short": []}
    for _ in range(args.repeats):
        for name, chunk in (("long", long_chunk), ("short", short_chunk)):
            t0 = time.perf_counter()
            state, metrics = chunk(state)
            jax.block_until_ready(metrics)
            times[name].append(time.perf_counter() - t0)
    train_s = statistics.median(times["long"]) - statistics.median(times["short"])
    return dict(library="spgjax", env=env, num_envs=num_envs, steps_per_update=rollout,
                sps=(args.updates - 1) * rollout / train_s, with_eval_sps=args.updates * rollout /
                statistics.median(times["long"]), first_chunks_s=compile_s, chunk_s=times,
                test_return=float(metrics.test_return))


def brax_sps(env: str, num_envs: int, args) -> dict:
    shim = False
    if not hasattr(jax, "device_put_replicated"):
        def device_put_replicated(tree, devices):
            return jax.tree.map(lambda a: jax.device_put(jnp.broadcast_to(a, (len(devices),) + jnp.shape(a)),
                                                         devices[0]), tree)

        jax.device_put_replicated = device_put_replicated
        shim = True
    from brax import envs as brax_envs
    from brax.training.agents.ppo import train as ppo

    import spgjax  # noqa: F401  (registers the PointGoal tasks with brax)

    backend = resolve_backend(env, "auto")
    environment = brax_envs.get_environment(env, backend=backend)
    rollout = num_envs * args.unroll_length
    sps = []

    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    # num_evals = repeats + 3: two epochs not timed (the first compiles; the second's figure was also off by an
    # order of magnitude on the CPU, 233 against 3821 steps/s after it), then ``repeats`` timed; each epoch is
    # ``updates`` updates.
    ppo.train(environment=environment, num_timesteps=rollout * args.updates * (args.repeats + 2),
              num_evals=args.repeats + 3, episode_length=1000, num_envs=num_envs,
              batch_size=num_envs // args.minibatches, num_minibatches=args.minibatches,
              unroll_length=args.unroll_length, num_updates_per_batch=args.epochs, learning_rate=3e-4,
              normalize_observations=True, progress_fn=progress, num_eval_envs=1)
    return dict(library="brax", env=env, num_envs=num_envs, steps_per_update=rollout,
                sps=statistics.median(sps[2:]) if len(sps) > 2 else float("nan"), epoch_sps=sps,
                device_put_replicated_shim=shim)


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--envs", nargs="+", default=["halfcheetah"])
    parser.add_argument("--num-envs", nargs="+", type=int, default=[256, 1024])
    parser.add_argument("--unroll-length", type=int, default=5)
    parser.add_argument("--minibatches", type=int, default=32)
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--updates", type=int, default=4, help="updates per timed chunk (Brax: per epoch); >= 2")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-brax", action="store_true", help="spgjax only")
    parser.add_argument("--no-spgjax", action="store_true", help="Brax only")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    meta = run_meta(unroll_length=args.unroll_length, minibatches=args.minibatches, epochs=args.epochs,
                    updates=args.updates)
    results = []
    for env in args.envs:
        for num_envs in args.num_envs:
            runners = ([] if args.no_spgjax else [spgjax_sps]) + ([] if args.no_brax else [brax_sps])
            for runner in runners:
                try:
                    row = runner(env, num_envs, args)
                except Exception as err:  # a library that fails here is reported as such, the rest still run
                    row = dict(library=runner.__name__.split("_")[0], env=env, num_envs=num_envs,
                               error=f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")
                results.append(row)
                print(row.get("library"), env, num_envs, round(row.get("sps", float("nan"))), row.get("error", ""),
                      flush=True)
                write_results(args.out, meta, results)  # row by row: a run cut short keeps what it measured


if __name__ == "__main__":
    main()
