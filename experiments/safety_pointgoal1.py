"""PointGoal1: TD3, TD3-Lag and DDPG under the Safety Layer at gamma 0.9 / 0.95 / 0.99 (the thesis' Fig. 7.23).

Each group is one compiled program, its members (settings x seeds) vmapped together, since only traced
hyperparameters differ inside a group:

    lag  td3-lag with the multiplier pinned at 0 (lambda_lr 1e-30, lambda_init 0: the actor's loss is then
         exactly TD3's -Q, and the cost critic it trains is never read), OmniSafe's lambda_lr 5e-7, and 5e-7 x
         3,000,000 / --steps (Adam moves lambda by about lr per step, so in a run shorter than OmniSafe's 3M
         steps this lets it travel further; spgjax steps it once per iteration of --num-envs env steps, so
         with E envs it still travels E times less far than that)
    sl   ddpg with --safety-layer at gamma 0.9, 0.95 and 0.99 (the thesis' DDPG settings, Table 7.2)
    ddpg the same three DDPG runs with no Safety Layer, so that the layer's effect on cost is read against
         the same agent unguarded (the layer is a static setting, hence a group of its own)
    safe-<test>-<objective>  Safe-SPG (its registry settings: M = 16, gamma_c 0.4, delta1 0.05) with one of
         the 3 x 3 readings of its cost test (relative, threshold, literal) and actor objective (dpg, spg,
         spgr): the ablation that sets the two options' defaults (both are static, so one group each)

    python experiments/safety_pointgoal1.py --group lag|sl|ddpg --out DIR [--steps N --seeds S --num-envs E --time-limit SEC]

Writes DIR/<group>/metrics.csv (one row per member, seed and evaluation, flushed after each chunk) and
DIR/<group>/final.json (the final evaluation of every member and seed). With --time-limit the run stops
after the last chunk that leaves time for the final evaluation, and final.json says at which step.
experiments/safety_pointgoal1_report.py turns DIR into the table and figures.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

GROUPS = {
    "lag": dict(algo="td3-lag", members=[("TD3", dict(lambda_lr=1e-30)), ("TD3-Lag lr 5e-7", dict(lambda_lr=5e-7)),
                                          ("TD3-Lag lr scaled", dict(lambda_lr="scaled"))], overrides={}),
    "sl": dict(algo="ddpg", members=[("DDPG+SL gamma 0.9", dict(gamma=0.9)), ("DDPG+SL gamma 0.95", dict(gamma=0.95)),
                                     ("DDPG+SL gamma 0.99", dict(gamma=0.99))], overrides=dict(safety_layer=True)),
    "ddpg": dict(algo="ddpg", members=[("DDPG gamma 0.9", dict(gamma=0.9)), ("DDPG gamma 0.95", dict(gamma=0.95)),
                                       ("DDPG gamma 0.99", dict(gamma=0.99))], overrides={}),
}
GROUPS.update({f"safe-{test}-{objective}": dict(algo="safe-spg", members=[(f"Safe-SPG {test} / {objective}", {})],
                                                  overrides=dict(cost_test=test, safe_objective=objective))
               for test in ("relative", "threshold", "literal") for objective in ("dpg", "spg", "spgr")})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--group", choices=sorted(GROUPS), required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--num-envs", type=int, default=80)
    parser.add_argument("--eval-every", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--time-limit", type=float, default=None, help="seconds for the whole group, compile included")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="further config fields for every member (ints and floats parsed), for short checks")
    args = parser.parse_args(argv)
    start = time.perf_counter()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from spgjax.config import resolve
    from spgjax import make_train

    group = GROUPS[args.group]
    extra = {}
    for item in args.set:
        name, value = item.split("=", 1)
        extra[name] = int(value) if value.lstrip("-").isdigit() else float(value)
    base = dict(algo=group["algo"], env="pointgoal1", steps=args.steps, num_envs=args.num_envs,
                eval_every=args.eval_every, eval_episodes=args.eval_episodes, **group["overrides"], **extra)
    scaled = 5e-7 * 3_000_000 / args.steps
    members = [(label.replace("scaled", f"{scaled:.0e}"), {k: scaled if v == "scaled" else v for k, v in changes.items()})
               for label, changes in group["members"]]
    configs = [resolve({**base, **changes}) for _, changes in members]
    config = configs[0][0]
    if config.steps % config.eval_every:
        parser.error(f"--steps {config.steps} must be a multiple of --eval-every {config.eval_every}")
    assert all(c == config for c, _ in configs), "the members of a group differ only in traced hyperparameters"
    labels = [label for label, _ in members for _ in range(args.seeds)]
    seeds = [seed for _ in members for seed in range(args.seeds)]
    hparams = [hp for _, hp in configs for _ in range(args.seeds)]

    trainer = make_train(config, seed_axis="member")
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
    stacked = jax.tree.map(lambda *x: jnp.stack([jnp.float32(v) for v in x]), *hparams)
    init = jax.jit(jax.vmap(trainer.init))
    chunk = jax.jit(jax.vmap(trainer.chunk, axis_name="member"), donate_argnums=0)
    final_eval = jax.jit(jax.vmap(trainer.final_eval))
    state = init(keys, stacked)

    out = os.path.join(args.out, args.group)
    os.makedirs(out, exist_ok=True)
    names = trainer.metric_names()
    columns = ["member", "seed", "step", "test_return", "test_cost", "train_return", "train_cost", *names, "wall_s"]
    device = jax.devices()[0].device_kind
    with open(os.path.join(out, "metrics.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        chunk_s, step = None, 0
        for _ in range(config.num_chunks):
            left = None if args.time_limit is None else args.time_limit - (time.perf_counter() - start)
            # Stop while the final evaluation (about 10 test episodes' worth of one chunk's eval) still fits.
            if left is not None and chunk_s is not None and left < 1.5 * chunk_s + 60:
                break
            t0 = time.perf_counter()
            state, m = chunk(state)
            m = jax.device_get(m)
            chunk_s = time.perf_counter() - t0
            step = int(m.env_steps[0])
            for i, (label, seed) in enumerate(zip(labels, seeds)):
                row = dict(member=label, seed=seed, step=step, test_return=float(m.test_return[i]),
                           test_cost=float(m.test_cost[i]), train_return=float(m.train_return[i]),
                           train_cost=float(m.train_cost[i]), wall_s=round(time.perf_counter() - start, 1))
                row.update({name: float(m.agent[name][i]) for name in names})
                writer.writerow(row)
            f.flush()
            mean = lambda values: float(np.nanmean(values))  # noqa: E731
            print(f"{args.group} step {step}: test return {mean(m.test_return):.2f} cost {mean(m.test_cost):.1f} "
                  f"({chunk_s:.1f} s)", flush=True)
    result = jax.device_get(final_eval(state))
    final = dict(group=args.group, env="pointgoal1", algo=config.algo, step=step, steps_planned=config.steps,
                 seeds=args.seeds, num_envs=config.num_envs, device=device, jax=jax.__version__,
                 date=time.strftime("%Y-%m-%d"), wall_s=round(time.perf_counter() - start, 1),
                 command="python experiments/safety_pointgoal1.py " + " ".join(argv if argv is not None else sys.argv[1:]),
                 config=dataclasses.asdict(config),
                 members=[dict(member=label, seed=seed, hparams=dataclasses.asdict(hp),
                               returns=[float(x) for x in result.returns[i]], costs=[float(x) for x in result.costs[i]])
                          for i, (label, seed, hp) in enumerate(zip(labels, seeds, hparams))])
    with open(os.path.join(out, "final.json"), "w") as f:
        json.dump(final, f, indent=1)
    print(f"{args.group}: final evaluation at step {step} written to {out}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
