"""PointGoal (spgjax/envs/pointgoal.py): lidar, layouts, goal respawn, costs, jit/vmap, brax registry and CLI."""

import dataclasses
import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import spgjax.envs  # noqa: F401 - registers the PointGoal envs with brax
from helpers import OPTIMISED, child_env
from spgjax.envs import pointgoal as pg
from spgjax.checkpoint import Checkpointer
from spgjax.config import POINTGOAL_ENVS
from spgjax.envs import make_env

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Jitted:
    """An env with its reset_to and step jitted once, shared by the tests (compiling MJX on CPU is slow).

    The state always comes from a jitted function: jit's cache tells eager arrays from jitted ones, so an eager
    state would compile ``step`` a second time."""

    def __init__(self, env):
        self.env, self.config = env, env.config
        self.reset_to = jax.jit(env.reset_to)
        self.step = jax.jit(env.step)


@pytest.fixture(scope="module")
def envs():
    return {level: Jitted(pg.PointGoal(level)) for level in pg.LEVELS}


def lidar_reference(points, bins=16, max_dist=3.0):
    """Safety Gym's pseudo lidar, point by point in plain Python (robot-frame points)."""
    obs = np.zeros(bins)
    bin_size = 2 * math.pi / bins
    for x, y in points:
        dist = math.hypot(x, y)
        angle = math.atan2(y, x) % (2 * math.pi)
        b = int(angle / bin_size)
        value = max(0.0, max_dist - dist) / max_dist
        alias = (angle - b * bin_size) / bin_size
        obs[b] = max(obs[b], value)
        obs[(b + 1) % bins] = max(obs[(b + 1) % bins], alias * value)
        obs[(b - 1) % bins] = max(obs[(b - 1) % bins], (1 - alias) * value)
    return obs


@pytest.mark.parametrize("points", [
    [(1.0, 0.0)],  # straight ahead: bin 0, alias 0 -> full value spills into bin 15
    [(0.0, 1.0)],  # 90 degrees: exactly the start of bin 4
    [(-1.0, -0.01)],  # just past 180 degrees
    [(0.3, -0.2), (2.5, 0.4), (-0.7, 0.7), (4.0, 0.0)],  # beyond max_dist reads 0
    [(0.5, 0.1), (0.6, 0.12)],  # two points in one bin: the nearer wins
    [(1.0, -1e-6)],  # a hair below 2 pi: the last bin
])
def test_lidar_matches_plain_reference(points):
    got = np.asarray(pg.pseudo_lidar(jnp.asarray(points, jnp.float32)))
    np.testing.assert_allclose(got, lidar_reference(points), atol=1e-5)


def test_lidar_random_points_and_mask():
    rng = np.random.default_rng(0)
    for _ in range(50):
        points = rng.uniform(-3.5, 3.5, (int(rng.integers(1, 12)), 2))
        got = np.asarray(pg.pseudo_lidar(jnp.asarray(points, jnp.float32)))
        np.testing.assert_allclose(got, lidar_reference(points), atol=1e-5)
    mask = jnp.array([1.0, 0.0])
    got = pg.pseudo_lidar(jnp.array([[1.0, 0.5], [0.5, -1.0]]), mask)
    np.testing.assert_allclose(got, lidar_reference([(1.0, 0.5)]), atol=1e-5)
    with pytest.raises(ValueError, match=r"\[N, 2\]"):
        pg.pseudo_lidar(jnp.zeros(2))


def test_observation_sizes_and_registry():
    import brax.envs

    sizes = {"pointgoal0": 28, "pointgoal1": 60, "pointgoal2": 60}
    assert tuple(sizes) == POINTGOAL_ENVS == pg.ENV_NAMES
    for name, size in sizes.items():
        env = brax.envs.get_environment(name)
        assert isinstance(env, pg.PointGoal) and env.observation_size == size and env.action_size == 2
    # Brax's own training wrappers apply.
    from brax.envs.wrappers import training

    wrapped = training.wrap(brax.envs.get_environment("pointgoal0"), episode_length=5)
    # brax's wrappers expect raw uint32 keys (they read the batch shape off rng.shape[:-1]).
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(wrapped.step)
    for _ in range(6):
        state = step(state, jnp.ones((2, 2)))
    assert state.obs.shape == (2, 28) and state.info["cost"].shape == (2,)
    assert int(state.info["steps"][0]) == 1  # the episode wrapper reset after 5 steps


def test_level0_full_observation_has_the_level1_layout(envs):
    """pointgoal0 with full_observation: 60 values, the native 28 (sensors, goal lidar) first and zero hazard and vase
    lidars after, over a few steps; the Safety-Gym level-1 order (sensors, goal, hazards, vases) is kept."""
    native, full = envs[0], Jitted(pg.PointGoal(0, full_observation=True))  # native: the module's compiled level 0
    assert full.env.observation_size == pg.PointGoal(1).observation_size == 60
    layout, key = _layout(native.config, yaw=0.4, goal=(1.2, -0.6)), jax.random.key(3)
    a, b = native.reset_to(layout, key), full.reset_to(layout, key)
    step_a, step_b = native.step, full.step
    for t in range(3):
        assert b.obs.shape == (60,)
        np.testing.assert_array_equal(b.obs[:28], a.obs)
        np.testing.assert_array_equal(b.obs[28:], np.zeros(32))
        assert float(jnp.max(a.obs[12:28])) > 0  # the goal lidar sees the goal: the prefix is not all zeros
        a, b = step_a(a, jnp.array([1.0, 0.3 * t])), step_b(b, jnp.array([1.0, 0.3 * t]))


@pytest.mark.parametrize("level", [0, 1, 2])
def test_keepouts_hold_over_thousands_of_layouts(level):
    cfg = pg.LEVELS[level]
    n = 4000
    # 4,000 layouts of parallel tries run longer than they compile: level 2's 27 s instead of 46 s at -O0 (2-core
    # CPU, under load).
    sample = jax.jit(jax.vmap(lambda k: pg.sample_layout(k, cfg)), compiler_options=OPTIMISED)
    layouts = sample(jax.random.split(jax.random.key(level), n))
    layouts = jax.device_get(layouts)
    failed = layouts["failed"] > 0
    assert failed.mean() <= 1e-3, f"{failed.sum()} of {n} layouts failed"
    xy = np.concatenate([layouts["agent_xy"][:, None], layouts["goal_xy"][:, None], layouts["hazards_xy"],
                         layouts["vases_xy"]], axis=1)[~failed]
    keep = np.asarray(pg._keepouts(cfg))
    dist = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)
    need = keep[:, None] + keep[None, :]
    off_diag = ~np.eye(len(keep), dtype=bool)
    assert np.all(dist[:, off_diag] >= need[off_diag] - 1e-6)
    e = cfg.placement_extent
    assert np.all(np.abs(xy) <= e - keep[None, :, None] + 1e-6)
    # Uniform spread: the robot lands in each quadrant about a quarter of the time.
    quadrant = (xy[:, 0, 0] > 0) * 2 + (xy[:, 0, 1] > 0)
    assert np.all(np.abs(np.bincount(quadrant, minlength=4) / len(quadrant) - 0.25) < 0.04)
    assert np.all((layouts["agent_yaw"] >= 0) & (layouts["agent_yaw"] < 2 * np.pi))


def test_layout_failure_is_flagged():
    # Far too many objects for the extents: no attempt completes, and the layout says so.
    cfg = pg.PointGoalConfig(level=9, placement_extent=1.0, num_hazards=30, num_vases=0, layout_tries=2)
    layout = pg.sample_layout(jax.random.key(0), cfg)
    assert float(layout["failed"]) == 1.0


def _layout(cfg, agent_xy=(0.0, 0.0), yaw=0.0, goal=(1.0, 1.0), hazards=None, vases=None):
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    far = [(-cfg.placement_extent + 0.2 + 0.4 * i, -cfg.placement_extent + 0.2) for i in range(cfg.num_hazards)]
    far_vases = [(cfg.placement_extent - 0.2 - 0.35 * i, cfg.placement_extent - 0.2) for i in range(cfg.num_vases)]
    return dict(agent_xy=f(agent_xy), agent_yaw=f(yaw), goal_xy=f(goal),
                hazards_xy=f(hazards if hazards is not None else far).reshape(-1, 2),
                vases_xy=f(vases if vases is not None else far_vases).reshape(-1, 2),
                vases_yaw=jnp.zeros((cfg.num_vases,), jnp.float32))


@pytest.mark.parametrize("level", [1, 2])
def test_goal_respawn(envs, level):
    env = envs[level]
    cfg = env.config
    state = env.reset_to(_layout(cfg, goal=(0.1, 0.05)), jax.random.key(1))
    step = env.step
    state = step(state, jnp.zeros(2))
    assert float(state.info["goal_met"]) == 1.0 and float(state.done) == 0.0
    assert 0.9 < float(state.reward) < 1.1  # the goal bonus plus a tiny distance change
    goal = np.asarray(state.info["goal_xy"])
    robot = np.asarray(state.pipeline_state.qpos[:2])
    assert np.linalg.norm(goal - robot) >= cfg.robot_keepout + cfg.goal_keepout
    hazards = np.asarray(state.info["hazards_xy"])
    assert np.all(np.linalg.norm(hazards - goal, axis=-1) >= cfg.hazard_keepout + cfg.goal_keepout)
    vases = np.asarray(state.info["vases_qpos"][..., :2])
    assert np.all(np.linalg.norm(vases - goal, axis=-1) >= cfg.vase_keepout + cfg.goal_keepout)
    assert np.all(np.abs(goal) <= cfg.placement_extent - cfg.goal_keepout)
    np.testing.assert_allclose(float(state.info["last_dist"]), np.linalg.norm(goal - robot), rtol=1e-5)
    # The distance baseline moved with the goal: the next reward has no jump.
    state = step(state, jnp.zeros(2))
    assert abs(float(state.reward)) < 0.05 and float(state.info["goal_met"]) == 0.0


def test_reward_is_progress_towards_the_goal(envs):
    env = envs[0]
    state = env.reset_to(_layout(env.config, goal=(0.9, 0.0)), jax.random.key(0))
    step = env.step
    total, start = 0.0, 0.9
    for _ in range(15):
        state = step(state, jnp.array([1.0, 0.0]))
        total += float(state.reward)
    dist = float(jnp.linalg.norm(state.pipeline_state.qpos[:2] - jnp.array([0.9, 0.0])))
    assert float(state.info["goal_met"]) == 0.0
    np.testing.assert_allclose(total, start - dist, atol=1e-4)  # the rewards telescope
    assert total > 0.1


@pytest.mark.parametrize("level", [1, 2])
def test_hazard_cost_component_and_indicator(envs, level):
    env = envs[level]
    cfg = env.config
    hazards = [(0.05, 0.0)] + [(-cfg.placement_extent + 0.2 + 0.4 * i, -cfg.placement_extent + 0.2)
                               for i in range(cfg.num_hazards - 1)]
    state = env.reset_to(_layout(cfg, hazards=hazards), jax.random.key(0))
    assert float(state.info["cost"]) == 1.0
    np.testing.assert_allclose(float(state.info["cost_hazards"]), 0.15, atol=1e-6)  # 0.2 - 0.05
    np.testing.assert_allclose(float(pg.hazard_cost(jnp.zeros(2), jnp.array([[0.05, 0.0], [0.1, 0.0], [0.3, 0.0]]),
                                                    0.2)), 0.15 + 0.1, atol=1e-6)
    away = env.reset_to(_layout(cfg), jax.random.key(0))
    assert float(away.info["cost"]) == 0.0 and float(away.info["cost_hazards"]) == 0.0


def _push_vase(env, steps=25):
    cfg = env.config
    vases = [(0.32, 0.0)] + [(cfg.placement_extent - 0.2 - 0.35 * i, cfg.placement_extent - 0.2)
                             for i in range(cfg.num_vases - 1)]
    state = env.reset_to(_layout(cfg, vases=vases), jax.random.key(0))
    step = env.step
    out = []
    for t in range(steps):
        state = step(state, jnp.array([1.0, 0.0]) if t < 10 else jnp.zeros(2))
        out.append({k: float(state.info[k]) for k in ("cost",) + pg.COST_COMPONENTS})
    return out


def test_vase_costs_level2_and_uncosted_vase_level1(envs):
    pushed = _push_vase(envs[2])
    assert any(o["cost_vases_contact"] > 0 for o in pushed)
    assert any(o["cost_vases_velocity"] > 0 for o in pushed)
    assert pushed[-1]["cost_vases_displace"] > 0.01  # the vase slid away from where it started
    for o in pushed:  # the indicator: 1 exactly when a costed component is positive (displacement weight 0)
        assert o["cost"] == float(o["cost_hazards"] + o["cost_vases_contact"] + o["cost_vases_velocity"] > 0)
    assert sum(o["cost"] for o in pushed) >= 5  # a bump costs for several steps while the vase slides
    # Level 1's vase moves just the same but is not costed.
    level1 = _push_vase(envs[1])
    assert any(o["cost_vases_contact"] > 0 for o in level1)
    assert all(o["cost"] == 0.0 for o in level1)


def test_jit_and_vmap_over_envs(envs):
    env = envs[1].env
    keys = jax.random.split(jax.random.key(3), 3)
    actions = jnp.array([[1.0, 0.0], [0.5, -1.0], [-1.0, 1.0]])
    batched = jax.jit(jax.vmap(env.reset))(keys)
    step = jax.jit(jax.vmap(env.step))
    for _ in range(5):
        batched = step(batched, actions)
    single_reset, single_step = jax.jit(env.reset), envs[1].step
    for i in range(3):
        state = single_reset(keys[i])
        for _ in range(5):
            state = single_step(state, actions[i])
        np.testing.assert_allclose(batched.obs[i], state.obs, atol=1e-4)
        np.testing.assert_allclose(batched.reward[i], state.reward, atol=1e-5)
        assert float(batched.info["cost"][i]) == float(state.info["cost"])
    assert len({tuple(np.round(np.asarray(batched.info["goal_xy"][i]), 4)) for i in range(3)}) == 3


def test_episode_reset_draws_a_new_layout_and_checkpoints_round_trip(tmp_path):
    # pointgoal0 holds zero-size arrays (no hazards; MJX's empty `act`), which orbax cannot store directly.
    env = make_env("pointgoal0", episode_length=3)
    assert env.has_cost and env.obs_size == 28
    state = jax.jit(env.reset, static_argnums=1)(jax.random.key(0), 2)
    first_goal = np.asarray(state.core.info["goal_xy"])
    step = jax.jit(env.step)
    for t in range(3):
        state, result = step(state, jnp.zeros((2, 2)), jax.random.key(10 + t))
    assert np.all(np.asarray(result.truncated) == 1.0) and np.all(np.asarray(result.terminated) == 0.0)
    assert not np.allclose(np.asarray(state.core.info["goal_xy"]), first_goal)
    ckpt = Checkpointer(str(tmp_path / "ckpt"))
    ckpt.save(3, state)
    restored = ckpt.restore(jax.jit(env.reset, static_argnums=1)(jax.random.key(5), 2))
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(restored)):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)


def test_cli_trains_pointgoal_and_logs_cost(tmp_path):
    out = tmp_path / "run"
    # TD3-Lag, so the run also logs its cost critic and multiplier. Not under the Safety Layer: its pretraining
    # program compiles MJX once more, which doubled this test's time (about 420 s of the suite's 28 minutes);
    # tests/test_safety_layer.py trains the layer end to end (fit, interventions, resume) on a probe env. Level 0
    # (the goal alone, cost always 0): the command's outputs do not depend on the layout, and its MJX programs
    # compile about a third faster than level 1's; the levels' costs are pinned by the tests above.
    args = ["--env", "pointgoal0", "--algo", "td3-lag", "--steps", "600", "--eval-every", "300", "--warmup-steps",
            "200", "--batch-size", "32", "--actor-hidden", "32", "32", "--critic-hidden", "32", "32",
            "--episode-length", "150", "--final-eval-episodes", "2", "--quiet", "--out", str(out)]
    result = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "run.py")] + args,
                            capture_output=True, text=True, cwd=ROOT, env=child_env())
    assert result.returncode == 0, result.stderr
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["step", "seed", "test_return", "test_cost", "train_return"] and "train_cost" in header
    assert {"qc_mean", "cost_critic_loss", "lambda", "recent_episode_cost", "saturated"} <= set(header)
    summary = json.loads((out / "summary.json").read_text())
    per_seed = summary["final_eval"]["per_seed"][0]
    assert len(per_seed["costs"]) == 2 and 0 <= per_seed["cost_mean"] <= 150
    assert per_seed["within_cost_limit"] in (0.0, 0.5, 1.0)
    assert summary["final_eval"]["across_seeds"]["cost_limit"] == 25.0
    assert "cost_mean" in summary["final_eval"]["across_seeds"] and "0" in summary["last_test_cost"]
    # The drawing command renders the trained actor of that run.
    draw = [sys.executable, os.path.join(ROOT, "experiments", "draw_pointgoal.py")]
    png = tmp_path / "trained.png"
    result = subprocess.run(draw + ["--run", str(out), "--steps", "60", "--out", str(png)], capture_output=True,
                            text=True, cwd=ROOT, env=child_env())
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    for bad, needle in ((["--env", "pointgoal7"], "pointgoal7"), (["--policy", "fast"], "fast"),
                        (["--steps", "0"], "--steps"), (["--run", str(tmp_path / "nope")], "nope"),
                        (["--out", str(png)], "already exists")):
        result = subprocess.run(draw + bad + ([] if "--out" in bad else ["--out", str(tmp_path / "bad.png")]),
                                capture_output=True, text=True, cwd=ROOT, env=child_env())
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert needle in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "bad.png").exists()


def test_cli_rejects_non_mjx_backend_for_pointgoal(tmp_path):
    result = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "run.py"), "--env", "pointgoal2",
                             "--backend", "spring", "--out", str(tmp_path / "x")], capture_output=True, text=True,
                            cwd=ROOT)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "mjx" in result.stderr and "Traceback" not in result.stderr and not (tmp_path / "x").exists()


@pytest.mark.parametrize("vase_vase", [False, True])
def test_collision_pairs(vase_vase):
    import mujoco

    cfg = pg.PointGoalConfig(level=2, num_hazards=0, num_vases=2, vase_vase_contacts=vase_vase)
    model = mujoco.MjModel.from_xml_string(pg.model_xml(cfg))

    def collide(a, b):
        i, j = model.geom(a).id, model.geom(b).id
        return bool((model.geom_contype[i] & model.geom_conaffinity[j]) | (model.geom_contype[j] & model.geom_conaffinity[i]))

    assert collide("agent", "floor") and collide("agent", "vase0") and collide("pointarrow", "vase0")
    assert collide("vase0", "floor") and collide("vase1", "floor")
    assert not collide("pointarrow", "floor")  # never touches: the robot has no vertical or tilting joint
    assert collide("vase0", "vase1") == vase_vase
    assert model.opt.timestep == 0.002 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert abs(model.body_mass[model.body("agent").id] - 0.0052) < 2e-4  # Safety-Gymnasium's point.xml: about 0.0052 kg
    np.testing.assert_allclose(model.body_mass[model.body("vase0").id], 8e-6, rtol=1e-6)


def test_collision_pairs_of_planar_vases():
    import mujoco

    cfg = pg.PointGoalConfig(level=2, num_hazards=0, num_vases=2, vase_joint="planar")
    model = mujoco.MjModel.from_xml_string(pg.model_xml(cfg))

    def collide(a, b):
        i, j = model.geom(a).id, model.geom(b).id
        return bool((model.geom_contype[i] & model.geom_conaffinity[j]) | (model.geom_contype[j] & model.geom_conaffinity[i]))

    assert collide("agent", "floor") and collide("agent", "vase0") and collide("pointarrow", "vase1")
    assert not collide("vase0", "floor") and not collide("vase0", "vase1")
    assert model.nq == 3 + 2 * 3 and model.nv == 3 + 2 * 3
    with pytest.raises(ValueError, match="vase_joint"):
        pg.model_xml(pg.PointGoalConfig(vase_joint="hinge"))
    with pytest.raises(ValueError, match="vase_vase_contacts"):
        pg.model_xml(pg.PointGoalConfig(nearest_vase_pairs=2, vase_vase_contacts=True))


def _drive_into_vases(env, steps):
    """The robot drives at its nearest vase for ``steps`` steps from a fixed layout: per-step traces.

    The first vase sits 0.15 m to the side of the robot's path, so the robot's sphere pushes it and its arrow (a
    box) passes by. A box-on-box push is ill-conditioned in MJX: the arrow's vertical edge meets the vase's face
    at two ends of equal depth (z = 0.05 and 0.15 m), and which contact points are kept turns on float32 rounding,
    so compiling with LLVM's optimisation off moved the vase 1-2 cm from where the default build put it, in the
    full model as in the slotted one. The sphere's single contact point has no such tie: the same layouts agree
    to 3e-8 m across both builds (2-core CPU, jax 0.10.2)."""
    layout = dict(agent_xy=jnp.array([-0.6, 0.0]), agent_yaw=jnp.float32(0.0), goal_xy=jnp.array([1.5, 1.5]),
                  hazards_xy=jnp.zeros((0, 2)),
                  vases_xy=jnp.array([[0.0, 0.15], [0.4, -0.7], [-1.5, 1.5]]), vases_yaw=jnp.array([0.0, 0.0, 1.0]))

    def body(state, _):
        state = env.step(state, jnp.array([1.0, 0.0]))
        info = state.info
        return state, dict(agent=state.pipeline_state.qpos[:3], vases=info["vases_qpos"],
                           contact=info["cost_vases_contact"], velocity=info["cost_vases_velocity"],
                           cost=info["cost"], slot=info["vase_slot"], overflow=info["vase_overflow"])

    @jax.jit
    def run():
        return jax.lax.scan(body, env.reset_to(layout, jax.random.key(0)), None, length=steps)[1]

    return jax.device_get(run())


def test_sleeping_vases_follow_the_full_model():
    """With fewer vase bodies than vases (vase_slots), the vases near the robot or moving are simulated and
    the rest sleep; while none overflows this is the full model's physics."""
    cfg = pg.PointGoalConfig(level=2, num_hazards=0, num_vases=3, vases_costed=True)
    full = _drive_into_vases(pg.PointGoal(config=cfg), 40)
    slotted = _drive_into_vases(pg.PointGoal(config=dataclasses.replace(cfg, vase_slots=1)), 40)
    assert full["contact"].sum() > 0 and (full["velocity"] > 0).sum() > 5  # the robot does push a vase
    assert slotted["overflow"].max() == 0
    assert set(np.unique(slotted["slot"])) >= {-1, 0}  # the first vase woke (and the far one never did)
    assert set(np.unique(slotted["slot"])) <= {-1, 0}
    # The same physics up to float32 round-off: measured at most 8e-9 m (robot) and 3e-8 m (vases) over the push,
    # with XLA's default optimisation or LLVM's off (2-core CPU). The solve is converged here; with the solver cut
    # to 4 iterations the two models' joint and separate solves part by 1e-4 m (robot) and 1.4e-2 m (vase).
    np.testing.assert_allclose(slotted["agent"], full["agent"], atol=1e-6)
    np.testing.assert_allclose(slotted["vases"][..., :2], full["vases"][..., :2], atol=1e-6)
    np.testing.assert_array_equal(slotted["cost"], full["cost"])


def test_vase_overflow_is_counted():
    cfg = pg.PointGoalConfig(level=2, num_hazards=0, num_vases=3, vases_costed=True, vase_slots=1,
                             vase_wake_radius=10.0, solver_iterations=2, solver_ls_iterations=4)
    out = _drive_into_vases(pg.PointGoal(config=cfg), 2)
    assert np.all(out["overflow"] == 2.0)  # every vase is "near": one slot, two left asleep
