#!/usr/bin/env python3
"""A thesis section's grid as one command (SPEC section 3): its programs run one after another, each resumable and
skipped when done.

    python experiments/suite.py SECTION [--out DIR] [--steps N] [--seeds N] [--envs E ...] [--programs NAME ...]
                                        [--set FLAG=VALUE ...] [--dry-run]

SECTION is one of the keys of SECTIONS below (7.1, 7.2, 7.3.1, 7.3.2, 7.3.3, 7.4.1, 7.4-pointgoal1, 7.4.2, and
quality: the learning-quality table of SPG and its baselines at one run length). A section is a set of
programs per env, DIR/SECTION/<env>/<program>: each a run.py run of the section's preset with the program's
static settings (algorithm, batch, M, replay, Safety Layer) and the section's seeds vmapped. Where a section's
cells differ only in traced hyperparameters (sigma^2 start, gamma), they are one program: run.py --grid trains
every value's seeds in the same compiled program, and each value is a run folder of its own under the
program's folder (for example DIR/7.3.1/hopper/per-spg/sigma2-start-0.7). 7.4.2 is the Bounded Transfer
Learning chain (experiments/bounded_transfer.py) in DIR/7.4.2.

A finished program (summary.json and its final checkpoint) is skipped and a stopped one resumed from its latest
checkpoint, so the same command continues a suite after a kill. Before each program the suite prints one line
per program: done / stopped / running / queued, steps done, steps/s (median over chunks, every member of the
program) and an ETA; the runs' own progress lines follow. ``--dry-run`` prints the programs, their settings and
the replay memory each allocates, and runs nothing. ``experiments/report.py DIR/SECTION`` makes the section's
tables and figures.

``--keep KEEP`` outlives the machine: checkpoints hold replay buffers and stay in --out, but a run's small files
(config.json, metrics.csv, summary.json, timing.json) are copied to KEEP/SECTION/... as soon as its program
finishes, and a program already finished in KEEP is skipped. With KEEP a results folder under version control,
a suite that takes more machine time than one machine is lent for goes on program by program on the next one.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from bounded_transfer import pairs_to_flags  # noqa: E402
from presets import PRESETS  # noqa: E402

from spgjax.cli import OneLineParser  # noqa: E402
from spgjax.run.folder import keep_small_files, kept_finished  # noqa: E402

# Thesis Table 6.1: the MuJoCo tasks (hyperparameter tuning, 7.1) and the PyBullet tasks (7.2 on), as Brax's
# robots of the same names. Brax has no Minitaur, the sixth PyBullet task of Tables 7.7 and 7.8.
MUJOCO = ("halfcheetah", "hopper", "reacher", "ant", "inverted_double_pendulum", "swimmer")
PYBULLET = ("halfcheetah", "hopper", "walker2d", "ant", "humanoid")

# The physics of the sections that measure learning on the locomotion tasks: MuJoCo's, through MJX. Brax's spring
# backend (run.py's default on these envs, the fastest on a CPU) integrates the robots with unit masses and
# identity inertias, ignores joint damping and armature, and makes joints soft springs; a hopper trained there
# learns a lunge, not a hop, so its returns rank something other than what the thesis and the published curves
# compare. ``--set backend=spring`` puts a section back on it.
LEARNING_BACKEND = "mjx"

# PointGoal on a 2-core CPU (issue 45): the envs per seed and the replay ratio that the measured training rates
# afford at 500k steps a run, an evaluation every 20k. TD3 on pointgoal1 with 3 seeds of 16 envs trained at 507,
# 448 and 164 env steps/s in all at ratios 1/16, 1/4 and 1 (benchmarks/results/cpu_throughput_pointgoal_grid.json):
# 1/4 gives four times 1/16's updates for a tenth less speed, and a program of 3 seeds x 500k steps about an hour.
POINTGOAL_CPU = dict(num_envs=16, updates_per_step=0.25, steps=500_000, eval_every=20_000)
# A Lagrange multiplier learning rate that lets lambda travel in a run of POINTGOAL_CPU's length: Adam moves lambda
# by about its lr per multiplier step, and spgjax steps it once per iteration (num_envs env steps), so this gives
# the 500k-step run's iterations the travel of OmniSafe's 5e-7 over its 3M steps.
LAMBDA_LR_TRAVEL = 5e-7 * 3_000_000 / (POINTGOAL_CPU["steps"] / POINTGOAL_CPU["num_envs"])
# The actor pre-activation penalty's weight where a section needs one: 0.1 kept every stage of the transfer chain's
# actors unsaturated (experiments/results/issue18-bounded-transfer-cpu/penalty), and experiments/safety_cpu.sh's
# transfer stage uses it.
PENALTY = 0.1

# Each section: its envs and its programs, name -> (preset, static settings, grid). A program is one compiled run
# with its seeds vmapped; a grid (traced field -> values) puts every value's seeds into that same program, each
# value a run folder of its own under the program's (run.py --grid).
SECTIONS: dict[str, dict] = {
    "7.1": dict(what="SPG (DDPG networks): batch {64, 128, 256} x M {8, 12, 16} (Tables 7.1, 7.2; Fig. 7.1-7.6)",
                envs=MUJOCO, programs={f"b{b}-m{m}": ("table7.2-spg", dict(batch_size=b, spg_samples=m), None)
                                       for b in (64, 128, 256) for m in (8, 12, 16)}),
    "7.2": dict(what="uniform vs prioritised replay for SPG (Tables 7.3, 7.4; Fig. 7.7-7.10)",
                envs=("ant", "halfcheetah", "walker2d", "humanoid"),
                programs={"spg-uniform": ("table7.3-per-spg", dict(per=False), None),
                          "spg-per": ("table7.3-per-spg", dict(per=True), None)}),
    "7.3.1": dict(what="prioritised SPG, sigma^2 start {0.4, 0.6, 0.7, 0.8, 0.9} (Table 7.5; Fig. 7.11-7.16)",
                  envs=PYBULLET,
                  programs={"per-spg": ("table7.5-per-spg", {}, dict(sigma2_start=[0.4, 0.6, 0.7, 0.8, 0.9]))}),
    "7.3.2": dict(what="SPG+TD3 and SPGR+TD3 at gamma 0.95 and 0.99 (Table 7.6; Fig. 7.17-7.22)", envs=PYBULLET,
                  programs={algo: (f"table7.6-{algo}", {}, dict(gamma=[0.95, 0.99])) for algo in ("spg-td3", "spgr-td3")}),
    # PPO, the thesis' on-policy reference of Table 7.7, at its registry defaults (Brax's published settings).
    "7.3.3": dict(what="final evaluation of PPO, DDPG, TD3, prioritised SPG (sigma^2 0.7) and SPGR+TD3 (gamma 0.95); "
                       "DDPG vs SPG steps/s (Tables 7.7, 7.8)", envs=PYBULLET,
                  programs={"ddpg": ("alg3-ddpg", {}, None), "td3": (None, dict(algo="td3"), None),
                            "per-spg": ("table7.5-per-spg", {}, None), "spgr-td3": ("table7.6-spgr-td3", {}, None),
                            "ppo": (None, dict(algo="ppo"), None)}),
    # Not a thesis section: the learning-quality table, each algorithm at its thesis preset (TD3 at its
    # repository's later defaults, and at the TD3 paper's settings, whose learning curves are the published
    # figures it is read against), on the PyBullet tasks Brax has, at one run length for all (--steps).
    # per-spg-td3opt departs from Table 7.5 on purpose: its optimiser settings are the TD3 paper's (Adam 1e-3 for
    # both networks, batch 100, 10,000 warm-up steps; the rest Table 7.5's), because Table 7.5's (Adam 1e-4, batch
    # 64, 30,000 warm-up steps) were made for runs of millions of steps and barely start learning halfcheetah by
    # 100k (issue 44): it says how much of a gap to TD3 at a short length is the algorithm and how much the preset.
    "quality": dict(what="learning quality: SPG (Table 7.2), prioritised SPG (Table 7.5, sigma^2 0.7), SPGR+TD3 and "
                         "SPG+TD3 (Table 7.6, gamma 0.95), TD3 (its defaults, and the TD3 paper's settings) and DDPG "
                         "(Alg. 3), at one length; and prioritised SPG at the TD3 paper's optimiser settings",
                    envs=("halfcheetah", "hopper", "walker2d", "ant"),
                    programs={"spg": ("table7.2-spg", {}, None), "per-spg": ("table7.5-per-spg", {}, None),
                              "per-spg-td3opt": ("table7.5-per-spg", dict(actor_lr=1e-3, critic_lr=1e-3,
                                                                          batch_size=100, warmup_steps=10_000), None),
                              "spgr-td3": ("table7.6-spgr-td3", {}, None), "spg-td3": ("table7.6-spg-td3", {}, None),
                              "td3": (None, dict(algo="td3"), None), "td3-paper": ("td3-paper", {}, None),
                              "ddpg": ("alg3-ddpg", {}, None)}),
    "7.4.1": dict(what="DDPG with the Safety Layer at gamma {0.9, 0.95, 0.99}, and unguarded (Fig. 7.23, 7.24)",
                  envs=("pointgoal1", "pointgoal2"),
                  programs={**{f"ddpg{'-sl' if sl else ''}": (None, dict(algo="ddpg", safety_layer=sl,
                                                                         eval_every=10_000, steps=1_000_000),
                                                              dict(gamma=[0.9, 0.95, 0.99]))
                               for sl in (True, False)},
                            # The field's on-policy safe baseline beside them, at OmniSafe's settings (registry).
                            "ppo-lag": (None, dict(algo="ppo-lag"), None)}),
    # Issue 45's comparison on PointGoal1, sized for a 2-core CPU (POINTGOAL_CPU): every member at gamma 0.99,
    # the thesis' DDPG value (Table 7.2) and the registry's for the others, so that members differ by method alone.
    "7.4-pointgoal1": dict(
        what="PointGoal1 at one length: TD3, TD3-Lag (OmniSafe's multiplier lr and one that travels, and the "
             "latter with the actor pre-activation penalty, and with it and a pessimistic cost critic), DDPG and "
             "DDPG + Safety Layer, Safe-SPG, SPG, Safe-SPG without the reward margin; and the penalised TD3-Lag at "
             "replay ratio 1",
        envs=("pointgoal1",),
        programs={"td3": (None, dict(algo="td3", **POINTGOAL_CPU), None),
                  "td3-lag": (None, dict(algo="td3-lag", **POINTGOAL_CPU),
                              dict(lambda_lr=[5e-7, LAMBDA_LR_TRAVEL])),
                  "ddpg": (None, dict(algo="ddpg", gamma=0.99, **POINTGOAL_CPU), None),
                  # TD3-Lag at the lr that travels, with the actor pre-activation penalty (not OmniSafe's; rlkit's
                  # lever, the one the transfer chain uses): without it, two of that lr's three seeds ended with
                  # every action element beyond 0.99 from 40k steps on (metrics.csv 'saturated' 1.00), where tanh's
                  # gradient vanishes and the actor can follow neither critic.
                  "td3-lag-penalty": (None, dict(algo="td3-lag", actor_preactivation_penalty=PENALTY,
                                                 **POINTGOAL_CPU), dict(lambda_lr=[LAMBDA_LR_TRAVEL])),
                  "ddpg-sl": (None, dict(algo="ddpg", gamma=0.99, safety_layer=True, **POINTGOAL_CPU), None),
                  "safe-spg": (None, dict(algo="safe-spg", **POINTGOAL_CPU), None),
                  "spg": (None, dict(algo="spg", **POINTGOAL_CPU), None),
                  # Safe-SPG without the reward margin delta1 (kappa 0 from the first update; the cost threshold
                  # kept), not the thesis' delta1 0.05: with the threshold test the margin buys no lower cost, and
                  # on PointGoal1 it exceeds what the critic's Q varies over the search's reach, so a* drifts to
                  # actions rated no better than mu(s) (experiments/safe_search_probe.py: 33-47% below at 260k in
                  # the transfer chain's stage 1, whose tests fell to about 0 after its first actor updates).
                  "safe-spg-margin0": (None, dict(algo="safe-spg", kappa_end=0.0, kappa_decay_steps=1.0,
                                                  **POINTGOAL_CPU), None),
                  # td3-lag-penalty with a pessimistic cost critic (not OmniSafe's): the largest of two cost
                  # critics' values in the bootstrap (--cost-critics 2), floored at 0 (--cost-critic-floor). Once
                  # lambda weighed, td3-lag-penalty's mean Q^c fell to -0.6-0.2 by 200k on episodes costing about
                  # 100 (a discounted cost near 10): the actor seeks out the actions the cost critic underrates.
                  "td3-lag-pessimistic": (None, dict(algo="td3-lag", actor_preactivation_penalty=PENALTY,
                                                     cost_critics=2, cost_critic_floor=True, **POINTGOAL_CPU),
                                          dict(lambda_lr=[LAMBDA_LR_TRAVEL])),
                  # The ratio-1 pair's other half: td3-lag-penalty at four times the updates per env step.
                  "td3-lag-ratio1": (None, dict(algo="td3-lag", actor_preactivation_penalty=PENALTY,
                                                **{**POINTGOAL_CPU, "updates_per_step": 1.0}),
                                     dict(lambda_lr=[LAMBDA_LR_TRAVEL]))}),
    "7.4.2": dict(what="Safe-SPG through Bounded Transfer Learning, gamma_c {0.4, 0.55, 0.65}, beside Baseline-SPG "
                       "and TD3-Lag (Fig. 7.25-7.27): experiments/bounded_transfer.py", envs=(), programs={}),
}


def settings_to_flags(settings: dict) -> list[str]:
    flags = []
    for name, value in settings.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            flags.append(flag if value else "--no-" + name.replace("_", "-"))
        elif isinstance(value, (tuple, list)):
            flags += [flag, *map(str, value)]
        else:
            flags += [flag, str(value)]
    return flags


def program_config(argv: list[str]):
    """(run.py's parsed arguments, TrainConfig, HParams) of a program's argv, as run.py resolves them (ConfigError
    where it would refuse them)."""
    from spgjax.cli import build_parser, config_overrides
    from spgjax.config import resolve

    args = build_parser(PRESETS).parse_args(argv)
    return (args, *resolve(config_overrides(args), PRESETS.get(args.preset) if args.preset else None))


def whole_updates(argv: list[str], steps: int) -> list[str]:
    """The --steps flags of a program for the suite's ``steps``: an off-policy program's as given; an on-policy
    one's rounded up to whole updates (its steps must be a multiple of an update's rollout, which its own settings
    fix), with --eval-every at whole updates near a tenth of the run where its own is longer than that."""
    from spgjax.config import ConfigError

    try:
        config = program_config(argv)[1]
    except ConfigError:  # run.py says what is wrong with the program's own flags
        return ["--steps", str(steps)]
    if not config.on_policy:
        return ["--steps", str(steps)]
    rollout = config.rollout_steps
    updates = -(-steps // rollout)
    flags = ["--steps", str(updates * rollout)]
    if config.eval_every > updates * rollout // 10 and "--eval-every" not in argv:
        flags += ["--eval-every", str(max(1, updates // 10) * rollout)]
    return flags


def programs(args) -> list[tuple[str, str, list[str]]]:
    """(label, folder, run.py argv) of every program of the section, in the order they run."""
    section = SECTIONS[args.section]
    plan = []
    for env in args.envs or section["envs"]:
        for name, (preset, settings, grid) in section["programs"].items():
            if args.programs and name not in args.programs:
                continue
            argv = (["--preset", preset] if preset else []) + settings_to_flags(settings) + ["--env", env]
            # PointGoal is built on MJX alone and a gym: env is Gymnasium's own physics (run.py's auto for both).
            if not env.startswith(("pointgoal", "gym:")):
                argv += ["--backend", LEARNING_BACKEND]
            for field, values in (grid or {}).items():
                argv += ["--grid", f"{field.replace('_', '-')}={','.join(f'{v:g}' for v in values)}"]
            algo = settings.get("algo") or PRESETS[preset]["algo"]
            argv += ["--seeds", str(args.seeds)] + pairs_to_flags(args.set, algo)
            if args.steps:
                argv += whole_updates(argv, args.steps)
            # gym:HalfCheetah-v5's folder is gym-HalfCheetah-v5 (no colon in a path that may travel in archives).
            plan.append((f"{env}/{name}", os.path.join(args.out, args.section, env.replace(":", "-"), name), argv))
    return plan


def _progress(folder: str) -> tuple[str, int, int, float | None]:
    """(state, steps done, steps planned, steps/s of all its members) from a program folder's files."""
    from bounded_transfer import finished

    try:
        with open(os.path.join(folder, "config.json")) as f:
            saved = json.load(f)
        train, cells = saved["train"], saved.get("cells")
    except (OSError, ValueError, KeyError):
        return "queued", 0, 0, None
    # A grid's rows are in its cells' folders; every cell runs in the one program, so the first one's steps and
    # steps/s are the program's (its steps/s counts one cell's seeds: the program's is that times the cells).
    metrics = os.path.join(folder, cells[0], "metrics.csv") if cells else os.path.join(folder, "metrics.csv")
    members = train["seeds"] * (len(cells) if cells else 1)
    done, fps = 0, []
    try:
        import csv

        with open(metrics, newline="") as f:
            for row in csv.DictReader(f):
                done = max(done, int(row["step"]))
                if row.get("fps"):
                    fps.append(float(row["fps"]) * members)
    except (OSError, ValueError):
        pass
    rate = statistics.median(fps) if fps else None
    return ("done" if finished(folder) or kept_finished(folder) else "stopped"), done, train["steps"], rate


def status_lines(plan, running: str | None, keep: str | None = None, out: str = "") -> list[str]:
    lines = []
    for label, folder, _ in plan:
        kept = keep and os.path.join(keep, os.path.relpath(folder, out))
        state, done, planned, rate = _progress(kept if kept and kept_finished(kept) else folder)
        if folder == running:
            state = "running"
        eta = "" if rate is None or state == "done" else f", ETA {(planned - done) / rate:,.0f} s"
        speed = "" if rate is None else f", {rate:,.0f} steps/s"
        steps = f" {done:,}/{planned:,} steps" if planned else ""
        lines.append(f"  {state:<8} {label}{steps}{speed}{eta}")
    return lines


def dry_run(plan) -> int:
    from spgjax.config import ConfigError
    from spgjax.envs import make_env
    from spgjax.run.plan import parse_grid
    from spgjax.replay import replay_bytes

    total, allocations, sizes = 0.0, [], {}
    for label, folder, argv in plan:
        try:
            args, config, _ = program_config(argv + ["--out", folder])
        except ConfigError as err:
            print(f"suite.py: error: {label}: {err}", file=sys.stderr)
            return 2
        grid = parse_grid(args.grid) if args.grid else {}
        cells = math.prod(len(values) for values in grid.values())
        if config.env not in sizes:
            env = make_env(config.env, episode_length=config.episode_length)
            sizes[config.env] = (env.obs_size, env.action_size, len(env.constraint_names))
        mib = 0.0 if config.on_policy else replay_bytes(config, *sizes[config.env]) / 2**20 * cells
        total += mib
        allocations.append(mib)
        state = _progress(folder)[0]
        grid_text = "".join(f" x {field} {{{', '.join(f'{v:g}' for v in values)}}}" for field, values in grid.items())
        if config.on_policy:
            learns = (f", {config.rollout_steps:,} steps per update, {config.ppo_epochs} x {config.ppo_minibatches} "
                      "minibatches; no replay")
        else:
            learns = (f", batch {config.batch_size}" + (f", M {config.spg_samples}" if "spg" in config.algo else "")
                      + f"; replay {mib:,.1f} MiB ({config.seeds * cells} x {config.replay_capacity:,} transitions)")
        print(f"{label}: {state}; {config.algo}, {config.steps:,} steps x {config.seeds} seed(s){grid_text} x "
              f"{config.num_envs} env(s){learns}; python experiments/run.py {' '.join(argv)} --out {folder}")
    print(f"{len(plan)} program(s), one after another: {total:,.1f} MiB of replay in all, at most "
          f"{max(allocations, default=0):,.1f} MiB at once")
    return 0


def main(argv=None) -> int:
    parser = OneLineParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("section", choices=sorted(SECTIONS), help="; ".join(f"{k}: {v['what']}"
                                                                           for k, v in SECTIONS.items()))
    parser.add_argument("--out", default="results/suite", help="the suite's folder (default results/suite)")
    parser.add_argument("--steps", type=int, default=None, help="every program's run length (default: the presets')")
    parser.add_argument("--seeds", type=int, default=5, help="seeds of every cell, vmapped in its program (default 5)")
    parser.add_argument("--envs", nargs="+", default=None, help="the envs (default: the section's)")
    parser.add_argument("--programs", nargs="+", default=None, metavar="NAME",
                        help="only these of the section's programs (default: all; --dry-run lists them)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FLAG=VALUE",
                        help="a run.py flag for every program whose algorithm has it")
    parser.add_argument("--keep", default=None, metavar="KEEP",
                        help="copy each finished program's small files (config, metrics, summary, timing; no "
                             "checkpoints) to KEEP/SECTION/..., and skip a program finished there")
    parser.add_argument("--dry-run", action="store_true", help="list the programs and what each allocates; run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress lines from the runs themselves")
    args = parser.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be positive, got {args.steps}")
    if args.seeds < 1:
        parser.error(f"--seeds must be positive, got {args.seeds}")

    def log(text: str) -> None:
        print(f"suite.py: {text}", file=sys.stderr, flush=True)

    if args.section == "7.4.2":
        from bounded_transfer import main as chain_main

        chain = ["--out", os.path.join(args.out, "7.4.2"), "--cost-gammas", "0.4", "0.55", "0.65",
                 "--seeds", str(args.seeds)] + (["--steps"] + [str(args.steps)] * 3 if args.steps else [])
        chain += (["--set", *args.set] if args.set else []) + (["--quiet"] if args.quiet else [])
        chain += ["--keep", os.path.join(args.keep, "7.4.2")] if args.keep else []
        if args.dry_run:
            log(f"7.4.2 runs: python experiments/bounded_transfer.py {' '.join(chain)}")
            return 0
        return chain_main(chain)

    if args.programs:
        known = SECTIONS[args.section]["programs"]
        unknown = [name for name in args.programs if name not in known]
        if unknown:
            parser.error(f"--programs {' '.join(unknown)}: not a program of {args.section}; valid: {', '.join(known)}")
    plan = programs(args)
    if args.dry_run:
        return dry_run(plan)
    from bounded_transfer import finished, run_stage

    extra = ["--quiet"] if args.quiet else []
    def kept_folder(folder: str) -> str | None:
        return args.keep and os.path.join(args.keep, os.path.relpath(folder, args.out))

    for index, (label, folder, program_argv) in enumerate(plan):
        kept = kept_folder(folder)
        if kept and kept_finished(kept):
            log(f"program {index + 1}/{len(plan)}: {label}: finished in {kept}, skipped")
            continue
        log(f"program {index + 1}/{len(plan)}: {label}\n"
            + "\n".join(status_lines(plan, folder, args.keep, args.out)))
        t0 = time.perf_counter()
        status = run_stage(folder, program_argv + extra, log)
        if status and not finished(folder):
            log(f"{label} ended with exit status {status}; the same command continues the suite")
            return status
        log(f"{label}: finished in {time.perf_counter() - t0:,.0f} s")
        if kept:
            log(f"{label}: {keep_small_files(folder, kept)} small files kept in {kept}")
        if status:  # a signal during its last chunk: the program finished, and the suite stops there
            log(f"stopped after {label} (exit status {status}); the same command continues the suite")
            return status
    log(f"every program of {args.section} in {os.path.join(args.out, args.section)} finished\n"
        + "\n".join(status_lines(plan, None, args.keep, args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
