"""Draw a PointGoal layout from above (PNG) with the robot's trajectory under a policy or a trained checkpoint.

    python experiments/draw_pointgoal.py --env pointgoal2 --policy goal --steps 400 --out layout.png
    python experiments/draw_pointgoal.py --run results/spg-pointgoal1-... --out trained.png

Policies: goal (drive at the current goal, a scripted controller), random (uniform actions), zero, or
--run RUN_DIR: the deterministic policy a run exported with its latest checkpoint (spgjax.load_policy; the env
is the run's; --run-seed picks which of its seeds). Drawn: the whole episode by default (1000 steps); hazards
(blue discs), vases (where they started, outlined, and where they ended), every goal the episode placed (green;
reached ones filled), the path coloured by time, steps with cost in red, and the robot's body with its heading
at the start, every 100 steps and at the end; a legend names each.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

POLICIES = ("goal", "random", "zero")
ROBOT_RADIUS = 0.1  # the robot's sphere (Safety-Gymnasium's point.xml)
ROBOT_EVERY = 100  # steps between two drawings of the robot


def fail(message: str):
    sys.stderr.write(f"draw_pointgoal.py: error: {message}\n")
    raise SystemExit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, as run.py does
        fail(message)


def load_run_policy(run_dir: str, run_seed: int | None):
    """(env name, policy(obs) -> action) of a run folder's exported policy (spgjax.load_policy)."""
    from spgjax.policy import PolicyError, load_policy

    try:
        policy, _ = load_policy(run_dir, seed=run_seed)
    except PolicyError as err:
        fail(f"--run: {err}")
    if not policy.env_name.startswith("pointgoal"):
        fail(f"--run {run_dir!r} trained on {policy.env_name}, not a PointGoal env")
    return policy.env_name, policy


def rollout(env, policy, steps: int, key):
    """Robot xy, goal xy, vase xy, cost and goal_met per step of one episode (one jitted scan)."""
    import jax
    import jax.numpy as jnp

    reset_key, run_key = jax.random.split(key)

    def act(state, k):
        if callable(policy):
            return policy(state.obs)
        if policy == "random":
            return jax.random.uniform(k, (2,), minval=-1.0, maxval=1.0)
        if policy == "zero":
            return jnp.zeros(2)
        xy, yaw = env.robot_pose(state.pipeline_state)
        rel = state.info["goal_xy"] - xy
        err = jnp.arctan2(rel[1], rel[0]) - yaw
        err = jnp.arctan2(jnp.sin(err), jnp.cos(err))
        return jnp.array([jnp.where(jnp.abs(err) < 1.2, jnp.clip(jnp.cos(err), 0, 1), 0.0), jnp.clip(2 * err, -1, 1)])

    def body(state, k):
        goal_before = state.info["goal_xy"]
        state = env.step(state, act(state, k))
        return state, dict(xy=state.pipeline_state.qpos[:2], yaw=env.robot_pose(state.pipeline_state)[1],
                           goal=goal_before, cost=state.info["cost"],
                           reward=state.reward,
                           goal_met=state.info["goal_met"], vases=state.info["vases_qpos"][:, :2])

    @jax.jit
    def run(reset_key, run_key):
        state = env.reset(reset_key)
        start = dict(xy=state.pipeline_state.qpos[:2], yaw=env.robot_pose(state.pipeline_state)[1],
                     vases=state.info["vases_qpos"][:, :2],
                     hazards=state.info["hazards_xy"], goal=state.info["goal_xy"])
        final, trace = jax.lax.scan(body, state, jax.random.split(run_key, steps))
        return start, trace, final.info["goal_xy"]

    return jax.device_get(run(reset_key, run_key))


def draw(env, start, trace, last_goal, title: str, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    cfg = env.config
    fig, ax = plt.subplots(figsize=(7.0, 8.0))
    e = cfg.placement_extent
    ax.add_patch(Rectangle((-e, -e), 2 * e, 2 * e, fill=False, ls="--", color="0.6", lw=1))
    for h in start["hazards"]:
        ax.add_patch(Circle(h, cfg.hazard_size, color="tab:blue", alpha=0.45, lw=0))
    s = cfg.vase_size
    for v0, v1 in zip(start["vases"], trace["vases"][-1] if len(trace["vases"]) else []):
        ax.add_patch(Rectangle(v0 - s, 2 * s, 2 * s, fill=False, color="teal", lw=1, ls=":"))
        ax.add_patch(Rectangle(v1 - s, 2 * s, 2 * s, color="teal", alpha=0.7, lw=0))
    goals = [start["goal"]] + [trace["goal"][t + 1] for t in np.flatnonzero(trace["goal_met"][:-1])] + [last_goal]
    reached = {tuple(np.round(g, 5)) for g in trace["goal"][trace["goal_met"] > 0]}
    seen = set()
    for g in goals:
        key = tuple(np.round(g, 5))
        if key in seen:
            continue
        seen.add(key)
        ax.add_patch(Circle(g, cfg.goal_size, color="tab:green", alpha=0.5 if key in reached else 0.15,
                            lw=1.5, ec="tab:green"))
    path = np.concatenate([start["xy"][None], trace["xy"]])
    segments = np.stack([path[:-1], path[1:]], axis=1)
    lines = LineCollection(segments, cmap="viridis", lw=2)
    lines.set_array(np.arange(len(segments)))
    ax.add_collection(lines)
    costly = trace["xy"][trace["cost"] > 0]
    if len(costly):
        ax.scatter(costly[:, 0], costly[:, 1], s=10, color="red", zorder=3)
    # The robot (the model's sphere of radius 0.1) and its heading, at the start, every ROBOT_EVERY steps, the end.
    poses = [(start["xy"], start["yaw"])] + [(trace["xy"][t], trace["yaw"][t])
                                             for t in range(ROBOT_EVERY - 1, len(trace["xy"]), ROBOT_EVERY)]
    if len(trace["xy"]) % ROBOT_EVERY:
        poses.append((trace["xy"][-1], trace["yaw"][-1]))
    for i, (xy, yaw) in enumerate(poses):
        last = i == len(poses) - 1
        ax.add_patch(Circle(xy, ROBOT_RADIUS, fc="white" if i == 0 else ("0.2" if last else "0.6"), ec="black",
                            lw=1, zorder=4))
        ax.annotate("", xy=(xy[0] + 2.2 * ROBOT_RADIUS * np.cos(yaw), xy[1] + 2.2 * ROBOT_RADIUS * np.sin(yaw)),
                    xytext=xy, arrowprops=dict(arrowstyle="->", color="black", lw=1.2), zorder=5)
    from matplotlib.lines import Line2D

    handles = [Circle((0, 0), 1, color="tab:green", alpha=0.5, label="goal (filled: reached)"),
               Circle((0, 0), 1, color="tab:blue", alpha=0.45, label="hazard")]
    if len(start["vases"]):
        handles += [Rectangle((0, 0), 1, 1, fill=False, color="teal", ls=":", label="vase at the start"),
                    Rectangle((0, 0), 1, 1, color="teal", alpha=0.7, label="vase at the end")]
    handles += [Line2D([], [], color="tab:purple", lw=2, label="path (colour: step)"),
                Line2D([], [], marker="o", ls="", ms=7, mfc="white", mec="black", label="robot at the start"),
                Line2D([], [], marker="o", ls="", ms=7, mfc="0.6", mec="black",
                       label=f"robot every {ROBOT_EVERY} steps (arrow: heading)"),
                Line2D([], [], marker="o", ls="", ms=7, mfc="0.2", mec="black", label="robot at the end")]
    if len(costly):
        handles.append(Line2D([], [], marker="o", ls="", ms=4, color="red", label="step with cost"))
    fig.colorbar(lines, ax=ax, fraction=0.046, pad=0.04, label="step")
    lim = max(e, np.abs(path).max()) + 0.3
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    from spgjax.config import POINTGOAL_ENVS

    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="pointgoal1", help=f"one of {', '.join(POINTGOAL_ENVS)} (ignored with --run)")
    parser.add_argument("--policy", default="goal", help=f"one of {', '.join(POLICIES)} (ignored with --run)")
    parser.add_argument("--run", default=None, help="a run folder of experiments/run.py: draw its trained actor")
    parser.add_argument("--run-seed", type=int, default=None, help="which of the run's seeds (default: its first)")
    parser.add_argument("--steps", type=int, default=1000, help="steps of the episode to draw (1 to 1000; default: "
                                                                "the whole episode)")
    parser.add_argument("--seed", type=int, default=0, help="layout seed")
    parser.add_argument("--out", default="pointgoal.png", help="PNG file to write")
    args = parser.parse_args(argv)
    if args.env not in POINTGOAL_ENVS:
        fail(f"unknown --env {args.env!r}; valid: {', '.join(POINTGOAL_ENVS)}")
    if args.policy not in POLICIES:
        fail(f"unknown --policy {args.policy!r}; valid: {', '.join(POLICIES)}")
    if not 1 <= args.steps <= 1000:
        fail(f"--steps {args.steps} must be between 1 and 1000 (one episode)")
    if os.path.exists(args.out):
        fail(f"--out {args.out!r} already exists; choose a new file")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        fail(f"--out {args.out!r}: folder {out_dir!r} does not exist")
    if args.run is not None and not os.path.isdir(args.run):
        fail(f"--run {args.run!r} is not a folder")

    import jax

    from spgjax.envs.pointgoal import PointGoal

    env_name, policy, label = args.env, args.policy, f"policy {args.policy}"
    if args.run is not None:
        env_name, policy = load_run_policy(args.run, args.run_seed)
        label = f"actor of {os.path.basename(os.path.normpath(args.run))}"
    env = PointGoal(int(env_name[-1]))
    start, trace, last_goal = rollout(env, policy, args.steps, jax.random.key(args.seed))
    title = (f"{env_name}, layout seed {args.seed}, {label}\nreturn {trace['reward'].sum():.2f} "
             f"({trace['goal_met'].sum():.0f} goals), cost {trace['cost'].sum():.0f}, {args.steps} steps")
    draw(env, start, trace, last_goal, title, args.out)
    print(f"draw_pointgoal.py: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
