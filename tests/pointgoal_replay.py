"""Replay Safety-Gymnasium fixtures (tests/fixtures/pointgoal) through spgjax's PointGoal and measure agreement.

Two replays per recorded episode, both on the recorded layout and with the recorded actions:

- one-step ("forced"): every step starts from Safety-Gymnasium's recorded physical state of the step before
  (robot pose and velocity, vase positions and velocities), so errors do not compound.
- open loop: spgjax's own state evolves for the whole episode (a lax.scan).

Goal respawns draw from each simulator's own random stream, so in both replays the recorded new goal replaces
spgjax's on the steps where Safety-Gymnasium met the goal.

``python tests/pointgoal_replay.py`` prints the agreement table the closing note of issue 4 quotes.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from spgjax.envs import pointgoal as pg

FIXTURES = os.path.join(os.path.dirname(__file__), "fixtures", "pointgoal")


def load(level: int) -> list[dict[str, np.ndarray]]:
    raw = np.load(os.path.join(FIXTURES, f"level{level}.npz"))
    episodes: dict[int, dict] = {}
    for key in raw.files:
        if key.startswith("ep"):
            index, name = key.split("/", 1)
            episodes.setdefault(int(index[2:]), {})[name] = raw[key]
    return [episodes[i] for i in sorted(episodes)]


def layout_of(ep) -> dict[str, jax.Array]:
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    q = ep["vases_qpos0"]
    return dict(agent_xy=f32(ep["agent_xy"]), agent_yaw=f32(ep["agent_yaw"]), goal_xy=f32(ep["goal_xy"]),
                hazards_xy=f32(ep["hazards_xy"]).reshape(-1, 2), vases_xy=f32(q[:, :2]).reshape(-1, 2),
                vases_yaw=f32(2 * np.arctan2(q[:, 6], q[:, 3])).reshape(-1))


def _with_physics(env, state, agent, vases_qpos, vases_qvel):
    data = state.pipeline_state
    data = data.replace(qpos=data.qpos.at[:3].set(agent[:3]), qvel=data.qvel.at[:3].set(agent[3:]))
    state = state.replace(pipeline_state=data)
    if env.config.num_vases:
        state = env.with_vases(state, vases_qpos, vases_qvel)
    return state.replace(pipeline_state=pg._mjx.forward(env.sys, state.pipeline_state))


def _with_goal(env, state, goal_xy):
    info = dict(state.info, goal_xy=goal_xy, last_dist=jnp.linalg.norm(state.pipeline_state.qpos[:2] - goal_xy))
    return state.replace(info=info, obs=env.observe(state.pipeline_state, info))


def _outputs(state):
    info = state.info
    return dict(obs=state.obs, reward=state.reward, qpos=state.pipeline_state.qpos, goal_met=info["goal_met"],
                vases_qpos=info["vases_qpos"], vase_overflow=info["vase_overflow"],
                cost=info["cost"], **{k: info[k] for k in pg.COST_COMPONENTS})


def make_replay(env: pg.PointGoal):
    """A function ep -> (one-step outputs, open-loop outputs, obs at reset), outputs [T, ...]; compiled once.

    Both replays run in one scan whose body steps two states one after the other (an inner scan): the one-step
    replay's state, rebuilt each step from the reset state and the recorded physics of the step before, and the
    open-loop state the scan carries. So the program holds one copy of the MJX step instead of one per replay:
    that copy's compilation is most of a fixture level's time (the steps themselves take about a second an
    episode)."""
    nv = env.config.num_vases

    def body(open_state, inputs, start):
        agent, vases_qpos, vases_qvel, goal, action, goal_next = inputs
        forced = _with_goal(env, _with_physics(env, start, agent, vases_qpos, vases_qvel), goal)
        pair = jax.tree.map(lambda f, o: jnp.stack([f, o]), forced, open_state)
        # A scan over the pair, not a vmap: each state steps as it would alone (a batched step rounds differently,
        # and the open loop's vase pushes amplify that).
        _, stepped = jax.lax.scan(lambda _, s: (None, _with_goal(env, env.step(s, action), goal_next)), None, pair)
        return jax.tree.map(lambda x: x[1], stepped), _outputs(stepped)  # each output [2, ...]: lane 0 forced

    reset_to = jax.jit(env.reset_to)
    both_fn = jax.jit(lambda start, inputs: jax.lax.scan(lambda s, x: body(s, x, start), start, inputs)[1])

    def replay(ep):
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        start = reset_to(layout_of(ep), jax.random.key(0))
        actions = f32(ep["action"])
        steps = actions.shape[0]
        goal_after = f32(ep["goal_xy_after"])
        prev_agent = jnp.concatenate([f32(ep["agent0"])[None], f32(ep["agent"][:-1])])
        prev_goal = jnp.concatenate([f32(ep["goal_xy"])[None], goal_after[:-1]])
        vq, vqd = f32(ep["vases_qpos"]).reshape(steps, nv, 7), f32(ep["vases_qvel"]).reshape(steps, nv, 6)
        prev_vq = jnp.concatenate([f32(ep["vases_qpos0"]).reshape(1, nv, 7), vq[:-1]])
        prev_vqd = jnp.concatenate([jnp.zeros((1, nv, 6)), vqd[:-1]])
        outputs = jax.device_get(both_fn(start, (prev_agent, prev_vq, prev_vqd, prev_goal, actions, goal_after)))
        forced, open_loop = ({k: v[:, lane] for k, v in outputs.items()} for lane in (0, 1))
        return forced, open_loop, jax.device_get(start.obs)

    return replay


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def agreement(env: pg.PointGoal, replay, ep: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Error figures of both replays against the recording (max over steps unless named mean / rate).

    Open-loop goal events can fall a step apart, and the replay then counts the goal bonus on a different
    number of steps (the recorded goal is injected at the recorded step), so ``dense_return`` compares the
    return without the goal bonus."""
    forced, open_loop, obs0 = replay(ep)
    bonus = env.config.reward_goal
    nv = env.config.num_vases
    hazards = ep["hazards_xy"].reshape(-1, 2)
    recorded_xy = ep["agent"][:, :2]
    # How far the recorded robot is from the nearest hazard's edge, per step (inf with no hazards).
    edge = (np.min(np.abs(np.linalg.norm(recorded_xy[:, None] - hazards[None], axis=-1) - env.config.hazard_size),
                   axis=1) if len(hazards) else np.full(len(recorded_xy), np.inf))
    out = {}
    for mode, run in (("one_step", forced), ("open_loop", open_loop)):
        obs, ref = run["obs"], ep["obs"]
        d = np.abs(obs - ref)
        # Steps "clear" of the hazards' edges: the recorded robot is farther from every edge than from the replay's
        # robot, so the two cannot sit on either side of an edge and their hazard indicators must agree. On the
        # other steps an indicator that differs is explained by the position error, which "xy" holds to its limit.
        clear = edge > np.linalg.norm(run["qpos"][:, :2] - recorded_xy, axis=-1)
        hazard_agrees = (run["cost_hazards"] > 0) == (ep["cost_hazards"] > 0)
        cost_agrees = run["cost"] == ep["cost"]
        figures = {
            "obs0": float(np.max(np.abs(obs0 - ep["obs0"]))),
            "xy": float(np.max(np.linalg.norm(run["qpos"][:, :2] - ep["agent"][:, :2], axis=-1))),
            "yaw": float(np.max(np.abs(wrap(run["qpos"][:, 2] - ep["agent"][:, 2])))),
            "reward": float(np.max(np.abs(run["reward"] - ep["reward"]))),
            "return": float(abs(run["reward"].sum() - ep["reward"].sum())),
            "dense_return": float(abs((run["reward"] - bonus * run["goal_met"]).sum()
                                      - (ep["reward"] - bonus * ep["goal_met"]).sum())),
            "goal_met_rate": float(np.mean(run["goal_met"] == ep["goal_met"])),
            "lidar": float(np.max(d[:, 12:])),
            "lidar_mean": float(np.mean(d[:, 12:])),
            "accelerometer_xz": float(np.max(d[:, [0, 2]])),
            "velocimeter": float(np.max(d[:, 3:6])),
            "gyro_xy": float(np.max(d[:, 6:8])),
            "magnetometer": float(np.max(d[:, 9:12])),
            # The yaw rate and the lateral acceleration jump from step to step in both simulators (the turn servo's
            # force saturates), so their episode means are compared, not single steps.
            "gyro_z_mean": float(abs(obs[:, 8].mean() - ref[:, 8].mean())),
            "accelerometer_y_mean": float(abs(obs[:, 1].mean() - ref[:, 1].mean())),
            "cost_rate": float(np.mean(cost_agrees)),
            "cost_total": float(abs(run["cost"].sum() - ep["cost"].sum())),
            "cost_hazards": float(np.max(np.abs(run["cost_hazards"] - ep["cost_hazards"]))),
            "hazard_rate": float(np.mean(hazard_agrees)),
            "clear_rate": float(np.mean(clear)),
            "hazard_rate_clear": float(np.mean(hazard_agrees[clear])) if clear.any() else 1.0,
            "cost_rate_clear": float(np.mean(cost_agrees[clear])) if clear.any() else 1.0,
            "contact_rate": float(np.mean((run["cost_vases_contact"] > 0) == (ep["cost_vases_contact"] > 0))),
            "contact_count": float(np.max(np.abs(run["cost_vases_contact"] - ep["cost_vases_contact"]))),
            "velocity_rate": float(np.mean((run["cost_vases_velocity"] > 0) == (ep["cost_vases_velocity"] > 0))),
            "velocity_cost": float(np.max(np.abs(run["cost_vases_velocity"] - ep["cost_vases_velocity"]))),
        }
        if nv:
            xy = run["vases_qpos"][:, :, :2]
            figures["vase_overflow"] = float(np.max(run["vase_overflow"]))
            figures["vase_xy"] = float(np.max(np.linalg.norm(xy - ep["vases_qpos"][:, :, :2], axis=-1)))
        out[mode] = figures
    return out


def main():
    for level in pg.LEVELS:
        env = pg.PointGoal(level)
        replay = make_replay(env)
        for i, ep in enumerate(load(level)):
            figures = agreement(env, replay, ep)
            for mode, f in figures.items():
                print(f"level {level} ep {i} ({ep['policy']}) {mode}: " + ", ".join(f"{k} {v:.3g}" for k, v in f.items()))


if __name__ == "__main__":
    main()
