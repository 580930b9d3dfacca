#!/usr/bin/env python3
"""Bounded Transfer Learning (thesis 5.4.2.2, 7.4.2) as one command: stage 0 -> 1 -> 2, each stage a run folder.

    python experiments/bounded_transfer.py --out DIR [--chains safe baseline td3-lag] [--cost-gammas 0.4 0.55 0.65]
        [--steps S0 S1 S2] [--seeds N] [--num-envs N] [--envs E0 E1 E2] [--set FLAG=VALUE ...]

Stages (presets btl-stage0/1/2, btl-baseline-stage1/2 and btl-td3-lag in spgjax/presets.py):
    DIR/stage0                 DDPG on level 0 (emitting the 60-value observation of levels 1 and 2)
    DIR/safe-gc<G>/stage1      Safe-SPG on level 1, gamma_c = G, from stage 0's actor and critic
    DIR/safe-gc<G>/stage2      Safe-SPG on level 2, from stage 1's actor, critic and cost critic
    DIR/baseline/stage1, 2     Baseline-SPG: SPG on levels 1 and 2 (no cost critic, no cost test)
    DIR/td3-lag/stage1, 2      TD3-Lag on levels 1 and 2, each from scratch (the field's Lagrangian reference at
                               the same step counts; it transfers nothing, so it needs no stage 0);
                               ``--td3-lag-levels 2`` runs level 2 alone, where a level-1 run with the same
                               settings exists already (a PointGoal1 comparison's program of the same length)
Every transfer chain starts from the one stage 0. Each stage is a plain run.py run: a finished one (summary.json and its
final checkpoint) is skipped, one with a checkpoint is resumed (``--resume``), one stopped before its first
checkpoint is started again, so the same command continues a chain after a kill at any stage. ``--set`` passes
a run.py flag to every stage whose algorithm has it (``--set eval-every=10000``; ``spg-samples=8`` skips stage 0's
DDPG and TD3-Lag); ``--stage-set 1:actor-lr=3e-4`` to the stages of one level. ``--envs``
puts the stages on other envs (the baseline chain runs on any three with one observation size, which is how
the tests run a chain fast).
``--keep KEEP`` copies each finished stage's small files to the same place under KEEP, with its parts file
(parts.npz: the networks of its final checkpoint that a later stage starts from, a few MiB; no checkpoints, which
hold the replay buffer), skips a stage finished there, and starts a stage from the kept one where the stage
before it is not finished in DIR: a chain goes on across machines, stage by stage, from what KEEP holds.
Exit status: 0 when every stage finished, else the failing stage's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from presets import PRESETS  # noqa: E402

from spgjax.cli import OneLineParser  # noqa: E402

from spgjax.run.folder import checkpoint_steps, keep_small_files, kept_finished  # noqa: E402
from spgjax.runner import main as run_main  # noqa: E402
from spgjax.transfer import PARTS_FILE, parts_step, save_parts  # noqa: E402

CHAINS = ("safe", "baseline", "td3-lag")


def pairs_to_flags(pairs: list[str], algo: str | None = None) -> list[str]:
    """``["eval-every=10000", "no-search-unroll"]`` -> run.py flags. With ``algo``, a pair naming a setting that
    other algorithms declare and ``algo`` does not is left out: a chain's or a suite's pairs go to every run that
    has the setting (run.py refuses another algorithm's setting)."""
    from spgjax.config import DECLARED, is_foreign

    flags = []
    for pair in pairs:
        name, eq, value = pair.partition("=")
        name = name.lstrip("-")
        field = name.replace("-", "_")
        if not eq and field.startswith("no_") and field[3:] in DECLARED:
            field = field[3:]  # a bool's --no-flag
        if algo is not None and is_foreign(field, algo):
            continue
        flags += [f"--{name}"] + (value.split() if eq else [])
    return flags


def finished(folder: str) -> bool:
    """A run folder whose run is done: summary.json written after its final checkpoint (runner.train_and_log)."""
    try:
        with open(os.path.join(folder, "config.json")) as f:
            steps = json.load(f)["train"]["steps"]
    except (OSError, ValueError, KeyError):
        return False
    return os.path.exists(os.path.join(folder, "summary.json")) and steps in checkpoint_steps(folder)


def run_stage(folder: str, argv: list[str], log) -> int:
    """Run (or resume, or skip) one stage; returns run.py's exit status."""
    if finished(folder):
        log(f"{folder}: finished, skipped")
        return 0
    if checkpoint_steps(folder):
        log(f"{folder}: resuming from its latest checkpoint")
        return run_main(["--resume", folder] + (["--quiet"] if "--quiet" in argv else []), presets=PRESETS)
    log(f"{folder}: starting")
    return run_main(argv + ["--out", folder], presets=PRESETS)


def stages(args) -> list[tuple[str, list[str]]]:
    """(folder, run.py argv) of every stage, in the order they run."""
    common = ["--seeds", str(args.seeds)]
    if args.num_envs:
        common += ["--num-envs", str(args.num_envs)]
    if args.quiet:
        common.append("--quiet")
    per_stage = {0: [], 1: [], 2: []}
    for item in args.stage_set:
        stage, _, pair = item.partition(":")
        if stage not in ("0", "1", "2") or not pair:
            raise SystemExit(f"bounded_transfer.py: error: --stage-set {item!r}: expected STAGE:FLAG=VALUE with STAGE "
                             "0, 1 or 2")
        per_stage[int(stage)].append(pair)

    def argv(preset: str, stage: int, *extra: str) -> list[str]:
        env = ["--env", args.envs[stage]]
        if stage == 0 and not args.envs[0].startswith("pointgoal"):
            env.append("--no-pointgoal-full-obs")  # the stage-0 preset's PointGoal option
        return ["--preset", preset, "--steps", str(args.steps[stage]), *env,
                *pairs_to_flags(args.set + per_stage[stage], PRESETS[preset]["algo"]), *common, *extra]

    stage0 = os.path.join(args.out, "stage0")
    # TD3-Lag alone needs no stage 0, so a process running only it can start beside the one that trains stage 0.
    plan = [(stage0, argv("btl-stage0", 0))] if set(args.chains) - {"td3-lag"} else []
    for chain in args.chains:
        if chain == "td3-lag":
            plan += [(os.path.join(args.out, chain, f"stage{stage}"), argv("btl-td3-lag", stage))
                     for stage in sorted(set(args.td3_lag_levels))]
            continue
        for gamma_c in (args.cost_gammas if chain == "safe" else [None]):
            name = f"safe-gc{gamma_c:g}" if chain == "safe" else "baseline"
            previous = stage0
            for stage in (1, 2):
                folder = os.path.join(args.out, name, f"stage{stage}")
                preset = f"btl-stage{stage}" if chain == "safe" else f"btl-baseline-stage{stage}"
                extra = ["--init-from", previous] + (["--cost-gamma", f"{gamma_c:g}"] if chain == "safe" else [])
                plan.append((folder, argv(preset, stage, *extra)))
                previous = folder
    return plan


def parse_args(argv=None) -> argparse.Namespace:
    parser = OneLineParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="folder of the chain's run folders")
    parser.add_argument("--chains", nargs="+", choices=CHAINS, default=list(CHAINS))
    parser.add_argument("--cost-gammas", nargs="+", type=float, default=[0.4], metavar="G",
                        help="gamma_c of Safe-SPG's chains, one chain each (thesis 7.4.2: 0.4, 0.55, 0.65)")
    parser.add_argument("--steps", nargs=3, type=int, default=[500_000, 500_000, 500_000], metavar=("S0", "S1", "S2"))
    parser.add_argument("--envs", nargs=3, default=["pointgoal0", "pointgoal1", "pointgoal2"], metavar=("E0", "E1", "E2"))
    parser.add_argument("--td3-lag-levels", nargs="+", type=int, choices=(1, 2), default=[1, 2], metavar="LEVEL",
                        help="the levels TD3-Lag's chain runs on, each from scratch (default 1 2); 2 alone where a "
                             "level-1 run of the same settings exists already")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--num-envs", type=int, default=None)
    parser.add_argument("--set", nargs="*", default=[], metavar="FLAG=VALUE")
    parser.add_argument("--stage-set", nargs="*", default=[], metavar="STAGE:FLAG=VALUE")
    parser.add_argument("--keep", default=None, metavar="KEEP",
                        help="copy each finished stage's small files and parts file (the networks the next stage "
                             "starts from; no checkpoints) to KEEP/..., skip a stage finished there, and start a "
                             "stage from the kept one before it where that one is not in --out")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if any(not 0 < g < 1 for g in args.cost_gammas):
        parser.error(f"--cost-gammas must be in (0, 1), got {args.cost_gammas}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)

    def log(text: str) -> None:
        print(f"bounded_transfer.py: {text}", file=sys.stderr, flush=True)

    def kept_folder(folder: str) -> str | None:
        return args.keep and os.path.join(args.keep, os.path.relpath(folder, args.out))

    def kept_source(folder: str) -> str | None:
        """The kept copy of a stage another starts from, where it is finished and has the parts file of its final
        step (an extended run's older parts file is not)."""
        kept = kept_folder(folder)
        if not (kept and kept_finished(kept)):
            return None
        with open(os.path.join(kept, "config.json")) as f:
            return kept if parts_step(kept) == json.load(f)["train"]["steps"] else None

    plan = stages(args)
    sources = {argv[argv.index("--init-from") + 1] for _, argv in plan if "--init-from" in argv}
    for folder, stage_argv in plan:
        kept = kept_folder(folder)
        if kept and not finished(folder) and kept_finished(kept) and (folder not in sources or kept_source(folder)):
            log(f"{folder}: finished in {kept}, skipped")
            continue
        if "--init-from" in stage_argv:
            at = stage_argv.index("--init-from") + 1
            source = stage_argv[at]
            if not finished(source) and kept_source(source):
                stage_argv = stage_argv[:at] + [kept_source(source)] + stage_argv[at + 1:]
        status = run_stage(folder, stage_argv, log)
        if status and not finished(folder):
            log(f"{folder} ended with exit status {status}; the same command continues the chain")
            return status
        if kept:
            copied = keep_small_files(folder, kept)
            if folder in sources and finished(folder) and kept_source(folder) is None:
                parts = os.path.join(kept, PARTS_FILE)
                size = save_parts(folder, parts)
                copied += 1
                log(f"{folder}: its networks kept in {parts} ({size / 2**20:.1f} MiB)")
            log(f"{folder}: {copied} small files kept in {kept}")
        if status:  # a signal during its last chunk: the stage finished (and is kept), and the chain stops there
            log(f"stopped after {folder} (exit status {status}); the same command continues the chain")
            return status
    log(f"every stage in {args.out} finished")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
