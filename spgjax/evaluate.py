"""experiments/evaluate.py (and ``spgjax-evaluate``): a trained policy evaluated, and optionally watched.

    python experiments/evaluate.py --run RUN_DIR                       # the run's final evaluation, again
    python experiments/evaluate.py --run RUN_DIR --episodes 20 --eval-seed 7 --seeds 0 2
    python experiments/evaluate.py --run RUN_DIR --env pointgoal2      # on another env of the same sizes
    python experiments/evaluate.py --run RUN_DIR --video run.mp4       # or .gif; --html run.html (Brax envs)
    python experiments/evaluate.py --export RUN_DIR                    # policy.npz of an older run's checkpoint
    python experiments/evaluate.py --run RUN_DIR --reward-terms        # where each seed's return comes from

The protocol is the thesis' (and the runs' final evaluation): N deterministic episodes of the run's episode
length (1000 steps), vectorised and jitted, reported per seed as return mean / max / std and, on constrained
envs, the episode cost (the summed cost indicator) beside it. By default the episodes are the run's own final
evaluation's (its number of episodes, its keys), so the figures equal summary.json's where the policy runs on the
same kind of device; ``--eval-seed`` draws other episodes (the same for every seed of the run).

``--video`` renders episode 0 of the first seed evaluated through MuJoCo's offscreen renderer (spgjax.render):
EGL by default without a display (``MUJOCO_GL=egl``; ``MUJOCO_GL=osmesa`` for the software OSMesa). ``--html``
writes brax's own viewer for Brax envs (it loads its JavaScript from public CDNs when opened).

``--reward-terms`` splits each seed's mean return over the same episodes into the env's reward terms (the Brax
envs' metrics named ``reward_*``: ant's forward, survive, ctrl and contact terms, for one), with what they leave of
the return (``rest``: zero where the terms make up the reward, as they do in Brax's locomotion envs), and the
actions' mean |a| and the fraction of action components at the bound (|a| >= 0.99): a return sunk by control
costs, an actor pinned at its bounds or a body that stops early reads off it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import NoReturn, Sequence

from spgjax.run.summary import FIGURE  # the printed figures' format (the JSON report keeps every digit)

PROG = "evaluate.py"


def fail(message: str) -> NoReturn:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    raise SystemExit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, as run.py
        fail(message)


def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Evaluate (and watch) a trained spgjax policy: N deterministic episodes "
                                           "per seed, return mean / max / std and episode cost.")
    parser.add_argument("--run", help="a run folder of experiments/run.py (or its policy.npz)")
    parser.add_argument("--export", metavar="RUN_DIR",
                        help="write RUN_DIR/policy.npz from the latest checkpoint of a run made before spgjax "
                             "exported policies, then stop")
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes per seed (default: the run's --final-eval-episodes)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="which of the run's seeds to evaluate (default: all)")
    parser.add_argument("--env", default=None,
                        help="evaluate on this env instead of the run's (same observation and action sizes)")
    parser.add_argument("--eval-seed", type=int, default=None,
                        help="draw the episodes from this seed, the same for every seed of the run (default: the "
                             "run's final-evaluation episodes)")
    parser.add_argument("--video", default=None, help="write episode 0 of the first seed as a video: .mp4 or .gif")
    parser.add_argument("--html", default=None, help="write episode 0 of the first seed as brax's HTML viewer "
                                                     "(Brax envs)")
    parser.add_argument("--video-steps", type=int, default=None,
                        help="steps of the episode to render (default: the whole episode)")
    parser.add_argument("--width", type=int, default=480, help="video width in pixels")
    parser.add_argument("--height", type=int, default=360, help="video height in pixels")
    parser.add_argument("--reward-terms", action="store_true",
                        help="also split each seed's mean return into the env's reward terms (Brax envs), with the "
                             "actions' mean |a| and fraction at the bound")
    parser.add_argument("--without-safety-layer", action="store_true",
                        help="for a run trained under a Safety Layer: evaluate its actor alone, with no correction "
                             "(what the layer changes at deployment)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--quiet", action="store_true", help="print only the table")
    return parser


def _check_new_file(flag: str, path: str | None, suffixes: Sequence[str]) -> None:
    if path is None:
        return
    if not path.lower().endswith(tuple(suffixes)):
        fail(f"{flag} {path!r}: the file must end in {' or '.join(suffixes)}")
    if os.path.exists(path):
        fail(f"{flag} {path!r} already exists; choose a new file")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        fail(f"{flag} {path!r}: folder {folder!r} does not exist")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if (args.run is None) == (args.export is None):
        fail("give --run RUN_DIR (evaluate) or --export RUN_DIR (write an older run's policy.npz)")
    if args.export is not None:
        return _export(args.export)
    if args.episodes is not None and args.episodes < 1:
        fail(f"--episodes {args.episodes} must be at least 1")
    if args.width < 16 or args.height < 16:
        fail("--width and --height must be at least 16 pixels")
    if args.video_steps is not None and args.video_steps < 1:
        fail(f"--video-steps {args.video_steps} must be at least 1")
    if args.eval_seed is not None and not -2**63 <= args.eval_seed < 2**63:  # jax.random.key takes an int64
        fail(f"--eval-seed {args.eval_seed} is out of range; valid: {-2**63} to {2**63 - 1}")
    _check_new_file("--video", args.video, (".mp4", ".gif"))
    _check_new_file("--html", args.html, (".html",))
    _check_new_file("--json", args.json, (".json",))
    if args.video is not None:
        from spgjax.render import select_gl_backend

        select_gl_backend()  # before MuJoCo is imported: it reads MUJOCO_GL then

    from spgjax.policy import PolicyError, read_policy

    try:
        file = read_policy(args.run)
    except PolicyError as err:
        fail(str(err))
    seeds = file.seeds if args.seeds is None else list(dict.fromkeys(args.seeds))
    unknown = [s for s in seeds if s not in file.seeds]
    if unknown:
        fail(f"--seeds {unknown[0]} is not one of the run's seeds {file.seeds}")
    if args.video is not None and args.video.lower().endswith(".mp4"):
        import importlib.util

        if not all(importlib.util.find_spec(name) for name in ("imageio", "imageio_ffmpeg")):
            fail("--video .mp4 needs imageio and imageio-ffmpeg: pip install 'spgjax[video]' (or write a .gif, "
                 "which needs nothing more)")
    if args.video is not None:
        from spgjax.render import check_renderer

        problem = check_renderer()
        if problem:
            fail(problem)
    target = args.env or file.config.env
    if args.html is not None and target.startswith("pointgoal"):
        fail(f"--html shows Brax envs only: brax's viewer cannot show {target}'s goal and hazards; use --video")

    import jax
    import numpy as np

    from spgjax.policy import final_eval_keys, rebuild

    try:
        rebuilt = rebuild(file, args.env, without_safety_layer=args.without_safety_layer)
    except PolicyError as err:
        fail(str(err))
    config = rebuilt.config
    terms = reward_term_names(rebuilt.vec_env) if args.reward_terms else ()
    if args.reward_terms and not terms:
        fail(f"--reward-terms: {config.env} reports no reward terms (Brax envs' metrics named reward_*)")
    episodes = args.episodes or config.final_eval_episodes
    index = np.asarray([file.seeds.index(s) for s in seeds])
    agents = jax.tree.map(lambda x: x[index], rebuilt.agent_states)
    if args.eval_seed is not None:
        keys = jax.vmap(lambda _: jax.random.key(args.eval_seed))(np.arange(len(seeds)))
        episodes_from = f"eval seed {args.eval_seed}"
    else:
        keys = final_eval_keys(file)
        if keys is None:
            fail(f"{file.path!r} holds no run keys to replay the final evaluation with; pass --eval-seed")
        keys = keys[index]
        episodes_from = "the run's final-evaluation keys"
    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    layer = (", its Safety Layer left out" if args.without_safety_layer else
             ", behind its Safety Layer" if config.safety_layer else "")
    log(f"{PROG}: {config.algo}{layer} trained on {file.config.env} for {file.step} steps, seeds {seeds}; {episodes} "
        f"episode(s) of {config.episode_length} steps on {config.env} per seed ({episodes_from}), jax "
        f"{jax.__version__} on {jax.devices()[0].device_kind}")
    from spgjax.compiling import first_compile_seconds
    from spgjax.training.evaluation import make_evaluate

    def compiling(what: str) -> None:  # before each compile: tens of seconds on a CPU (spgjax.compiling)
        log(f"{PROG}: compiling {what} (about {first_compile_seconds(config.env)} s the first time) ...")

    compiling("the evaluation")
    evaluate = make_evaluate(rebuilt.vec_env, config.episode_length, rebuilt.policy)
    result = jax.device_get(jax.jit(jax.vmap(evaluate, in_axes=(0, 0, None)), static_argnums=2)(agents, keys,
                                                                                               episodes))
    has_cost = rebuilt.vec_env.has_cost
    rows = []
    for i, seed in enumerate(seeds):
        row = {"seed": seed, "mean": float(result.mean[i]), "max": float(result.max[i]), "std": float(result.std[i]),
               "returns": [float(r) for r in result.returns[i]]}
        if has_cost:
            row.update(cost_mean=float(result.cost_mean[i]), cost_max=float(np.max(result.costs[i])),
                       costs=[float(c) for c in result.costs[i]],
                       within_cost_limit=float(np.mean(result.costs[i] <= rebuilt.hparams.cost_limit)))
        rows.append(row)
    _print_table(rows, has_cost, rebuilt.hparams.cost_limit)
    if terms:
        compiling("the reward terms' split")
        split = jax.device_get(jax.jit(jax.vmap(
            lambda agent, key: reward_terms(rebuilt.vec_env, rebuilt.policy, agent, key, episodes,
                                            config.episode_length)))(agents, keys))
        # In the table's order (a dict through jax comes back with its keys sorted).
        order = ["return", *(name[len("reward_"):] for name in terms), "rest", "length", "abs_action", "at_bound"]
        for i, row in enumerate(rows):
            row["reward_terms"] = {name: float(split[name][i]) for name in order}
        _print_terms(rows)
    report = {"run": file.path, "algo": config.algo, "trained_on": file.config.env, "env": config.env,
              "step": file.step, "episodes": episodes, "episode_length": config.episode_length,
              "eval_seed": args.eval_seed, "safety_layer": bool(config.safety_layer),
              "device": jax.devices()[0].device_kind, "jax": jax.__version__, "per_seed": rows}
    if args.video is not None or args.html is not None:
        compiling("episode 0's replay")
        _watch(args, rebuilt, agents, keys, episodes, float(result.returns[0][0]), seeds[0], log)
    if args.json is not None:
        from spgjax.run.folder import strict_json

        data, _ = strict_json(report)
        with open(args.json + ".tmp", "w") as f:
            json.dump(data, f, indent=2, allow_nan=False)
        os.replace(args.json + ".tmp", args.json)
        log(f"{PROG}: wrote {args.json}")
    return 0


def _print_table(rows, has_cost: bool, cost_limit: float) -> None:
    head = f"{'seed':>6}  {'return mean':>12}  {'max':>10}  {'std':>9}"
    if has_cost:
        head += f"  {'cost mean':>10}  {'cost max':>9}  {f'<= {cost_limit:g}':>8}"
    print(head)
    for r in rows:  # 5 significant digits (FIGURE): a return of 42.400001525878906 reads 42.4
        line = f"{r['seed']:>6}  {r['mean']:>12{FIGURE}}  {r['max']:>10{FIGURE}}  {r['std']:>9{FIGURE}}"
        if has_cost:
            line += f"  {r['cost_mean']:>10{FIGURE}}  {r['cost_max']:>9{FIGURE}}  {r['within_cost_limit']:>8.0%}"
        print(line)
    if len(rows) > 1:
        import numpy as np

        means = np.asarray([r["mean"] for r in rows])
        line = (f"{'all':>6}  {means.mean():>12{FIGURE}}  {max(r['max'] for r in rows):>10{FIGURE}}  "
                f"{means.std():>9{FIGURE}}")
        if has_cost:
            costs = np.asarray([r["cost_mean"] for r in rows])
            line += (f"  {costs.mean():>10{FIGURE}}  {max(r['cost_max'] for r in rows):>9{FIGURE}}  "
                     f"{np.mean([r['within_cost_limit'] for r in rows]):>8.0%}")
        print(line)


def reward_term_names(vec_env) -> tuple[str, ...]:
    """The env's reward terms: the names of its state's metrics that start with ``reward_`` (Brax's locomotion
    envs; none for PointGoal or the probes)."""
    import jax

    core = jax.eval_shape(lambda key: vec_env.reset(key, 1).core, jax.random.key(0))
    metrics = getattr(core, "metrics", None) or {}
    return tuple(sorted(name for name in metrics if name.startswith("reward_")))


def reward_terms(vec_env, policy, agent, key, episodes: int, steps: int) -> dict:
    """The episodes of ``evaluate(agent, key, episodes)`` (training.evaluation.evaluation_rollout, the same
    episodes stepped the same way) split into the env's reward terms: for each term, the mean over the episodes of
    its sum over each episode's steps; ``return``, the mean return; ``rest``, the return less the terms;
    ``abs_action``, the mean |a| over the episodes' steps and action components; ``at_bound``, the fraction of
    those with |a| >= 0.99; ``length``, the mean episode length. Jittable; vmap it over seeds."""
    import jax
    import jax.numpy as jnp

    from spgjax.training.evaluation import evaluation_rollout

    names = reward_term_names(vec_env)

    def record(core):
        return {name: core.metrics[name] for name in names}, core.obs, core.done

    returns, _, (metrics, next_obs, done) = evaluation_rollout(vec_env, policy, agent, key, episodes, steps,
                                                               record=record)
    # The actions taken, recomputed from the observations they were taken on (the reset's, then each step's): the
    # policy is deterministic, so these are the rollout's actions (up to the rounding of a differently batched
    # matmul), and the rollout keeps its one signature.
    first_obs = vec_env.reset(key, episodes).core.obs
    obs = jnp.concatenate([first_obs[None], next_obs[:-1]], axis=0)  # [steps, episodes, O]
    actions = jax.vmap(policy, in_axes=(None, 0))(agent, obs)  # [steps, episodes, A]
    # Step t counts while no earlier step ended the episode: the rollout's own rule for its returns.
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:1]), 1.0 - done[:-1]], axis=0), axis=0)

    def episode_sum(values):  # [steps, episodes] -> the mean over episodes of the sum over alive steps
        return jnp.mean(jnp.sum(jnp.where(alive > 0, values, 0.0), axis=0))

    split = {name[len("reward_"):]: episode_sum(metrics[name]) for name in names}
    out = {"return": jnp.mean(returns), **split}
    out["rest"] = out["return"] - sum(split.values())
    weight = jnp.broadcast_to(alive[..., None], actions.shape)  # each action component of an alive step
    out["abs_action"] = jnp.sum(weight * jnp.abs(actions)) / jnp.sum(weight)
    out["at_bound"] = jnp.sum(weight * (jnp.abs(actions) >= 0.99)) / jnp.sum(weight)
    out["length"] = jnp.mean(jnp.sum(alive, axis=0))
    return out


def _print_terms(rows) -> None:
    names = list(rows[0]["reward_terms"])
    width = max(10, *(len(n) for n in names))
    print("\n" + f"{'seed':>6}  " + "  ".join(f"{n:>{width}}" for n in names))
    for r in rows:
        terms = r["reward_terms"]
        print(f"{r['seed']:>6}  " + "  ".join(f"{terms[n]:>{width}{FIGURE}}" for n in names))


def _watch(args, rebuilt, agents, keys, episodes: int, expected_return: float, seed: int, log) -> None:
    """Episode 0 of the first seed evaluated, replayed step by step on the host's copy of its states, then
    rendered (--video) or written as brax's viewer (--html)."""
    import jax
    import numpy as np

    config = rebuilt.config
    steps = min(args.video_steps or config.episode_length, config.episode_length)
    agent = jax.tree.map(lambda x: x[0], agents)
    states, episode_return = episode_states(rebuilt.vec_env, rebuilt.policy, agent, keys[0], episodes, steps)
    # What the video shows: the reset and the steps after it, which end where the episode does (it may end before
    # --video-steps or the episode length).
    shown = len(states) - 1
    ended = shown < steps or (shown > 0 and float(np.asarray(states[-1].done)) > 0)
    if ended or shown == config.episode_length:  # the whole episode: its return is the table's episode 0
        whole = f"the whole episode (it ended at step {shown})" if ended else "the whole episode"
        note = (f"{shown} steps, {whole}, return {episode_return:{FIGURE}} (the table's episode 0: "
                f"{expected_return:{FIGURE}})")
    else:
        note = f"its first {shown} of {config.episode_length} steps, return {episode_return:{FIGURE}} over them"
    if args.video is not None:
        from spgjax.render import frames, video_fps, write_video

        images = frames(rebuilt.vec_env, states, args.width, args.height)
        write_video(args.video, images, fps=video_fps(rebuilt.vec_env))
        log(f"{PROG}: wrote {args.video} ({len(images)} frames, seed {seed}, episode 0: {note})")
    if args.html is not None:
        from spgjax.render import brax_html

        html = brax_html(rebuilt.vec_env, states)
        with open(args.html + ".tmp", "w") as f:
            f.write(html)
        os.replace(args.html + ".tmp", args.html)
        log(f"{PROG}: wrote {args.html} (seed {seed}, episode 0: {note}; brax's viewer loads its scripts from "
            "public CDNs when opened)")


def episode_states(vec_env, policy, agent, key, episodes: int, steps: int):
    """The states of episode 0 of ``evaluate(agent, key, episodes)``: the same vectorised episodes stepped the same
    way (training.evaluation.evaluation_rollout), env 0's brax state kept at every step. Returns (the states from
    the reset to the episode's end or ``steps``, as a list of host pytrees, and the episode's return over them)."""
    import jax
    import numpy as np

    from spgjax.training.evaluation import evaluation_rollout

    def first(tree):
        return jax.tree.map(lambda x: x[0], tree)

    @jax.jit
    def run(key):
        returns, _, trace = evaluation_rollout(vec_env, policy, agent, key, episodes, steps, record=first)
        return first(vec_env.reset(key, episodes).core), trace, returns[0]

    start, trace, total = jax.device_get(run(key))
    done = np.asarray(trace.done)
    length = int(np.argmax(done > 0)) + 1 if np.any(done > 0) else steps
    states = [start] + [jax.tree.map(lambda x: x[t], trace) for t in range(length)]
    return states, float(total)


def _export(run_dir: str) -> int:
    from spgjax.policy import PolicyError, export_from_checkpoint

    try:
        path = export_from_checkpoint(run_dir)
    except PolicyError as err:
        fail(str(err))
    print(f"{PROG}: wrote {path}", file=sys.stderr)
    return 0
