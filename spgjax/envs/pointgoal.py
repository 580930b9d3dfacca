"""Safety Gym's PointGoal levels 0, 1 and 2 as MJX environments with costs.

The task, as Safety-Gymnasium 1.0.0 keeps it (env ids ``SafetyPointGoal{0,1,2}-v0``): the Point robot drives to
a goal disc; reaching it places a new goal and the episode goes on; hazards (flat discs) and vases (light boxes
that slide when bumped) cost. ``PointGoal`` subclasses ``brax.envs.Env`` and is registered with brax as
``pointgoal0``, ``pointgoal1`` and ``pointgoal2`` when ``spgjax.envs`` (or this module) is imported, so ``brax.envs.get_environment`` and
brax's wrappers work. Per step, ``state.info["cost"]`` is the cost indicator (1 if any costed component is
positive) and the components sit beside it (``cost_hazards``, ``cost_vases_contact``, ``cost_vases_displace``,
``cost_vases_velocity``).

Only the robot and the vases are physical. Hazards and the goal are non-colliding markers in Safety Gym, so
they live in ``state.info`` as positions, which keeps the MJX model small. Departures from Safety-Gymnasium,
each also commented where it is made:

- The robot's slide joints run along the world axes and its initial pose is set through the joint positions;
  Safety-Gymnasium turns the whole body (joint axes included) by the initial yaw. The dynamics are the same
  (the two slides have equal damping); only the joint coordinates differ.
- By default vases do not collide with each other (``vase_vase_contacts=False``): the 45 box-box pairs of
  level 2 are about 2/3 of MJX's contact work and the pairs touch only when the robot pushes one vase into
  another. The robot's front box never reaches the floor (the robot has no vertical or tilting joint), so that
  pair is not built either; it is exact.
- Layouts are drawn by rejection sampling in a fixed-iteration form: ``placement_tries`` candidates per object
  at once and the first valid one taken, ``layout_tries`` whole layouts in parallel and the first complete one
  taken. If none completes, the last attempt is kept with ``info["layout_failed"] = 1`` (keepouts may be
  violated there); ``tests/test_pointgoal.py`` measures how rare that is. Goal respawns try ``goal_tries``
  candidates at once; when none is valid the episode terminates, as Safety-Gymnasium's does
  (``terminate_resample_failure``).
- Level 2 simulates at most ``vase_slots`` = 3 vases at once: the model has three vase bodies, and a vase
  takes one while it is near the robot or moving; the others sleep at rest (``PointGoal._load_vases``). The
  state of every vase is ``state.info["vases_qpos"]`` / ``["vases_qvel"]``; ``info["vase_overflow"]`` counts
  vases that needed a body and had none (0 on every fixture step). ``vase_slots=0`` simulates every vase.
- The Newton solver is capped at 10 iterations and 8 line-search steps (MuJoCo's defaults: 100 and 50); the
  fixture replays give the same figures with either.
- The sensors are computed once per env step, at the closing forward that the observation reads, not at every
  substep as ``mjx.forward`` would (``substep_sensors``): the substeps' readings were overwritten unread, so the
  observation is the same up to float rounding (1.9e-6 over 200 steps of 8 envs). On the 2-core CPU level 1
  steps 8% faster for it; level 2, whose step is mostly its contact solve, by no more than the noise
  (benchmarks/RESULTS.md, "PointGoal step levers").
- ``vase_joint="planar"`` (slide x, slide y, hinge z, with dry friction in place of the floor contacts) and
  ``nearest_vase_pairs`` are speed options, off by default: planar vases cannot hop or tilt as Safety Gym's
  do (a pushed vase bounces for 10-20 steps there), so their costs differ.
- The vase displacement component is reported unweighted (metres above the 1e-3 threshold) and enters the
  indicator with weight ``vase_displace_cost`` (0, as in the benchmark).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from spgjax.config import POINTGOAL_CONSTRAINTS
from spgjax.envs import mjx_stages

VASE_STATE = ("vases_qpos", "vases_qvel", "vase_slot", "vase_overflow")  # in state.info
COST_COMPONENTS = POINTGOAL_CONSTRAINTS  # the order of VecEnv.constraint_names and Transition.constraints
LIDAR_GROUPS = ("goal", "hazards", "vases")
SENSOR_SIZE = 12  # accelerometer, velocimeter, gyro, magnetometer (3 each)
SENSOR_VELOCIMETER = 3  # where the velocimeter (body-frame linear velocity) starts in the observation


@dataclasses.dataclass(frozen=True)
class PointGoalConfig:
    """One PointGoal task. ``LEVELS`` holds Safety Gym's three; change counts and kinds for variants."""

    level: int = 1
    placement_extent: float = 1.5  # objects are placed in [-e, e]^2, shrunk by their keepout
    num_hazards: int = 8
    num_vases: int = 1
    hazards_costed: bool = True
    vases_costed: bool = False  # level 1's vase is observed and physical but not costed
    vases_observed: bool = True  # a vases lidar in the observation (levels 1 and 2)
    # Emit the hazards and vases lidars even where there are none (all zeros): level 0's observation then has
    # the 60-value layout of levels 1 and 2, so that an actor trained there transfers unchanged.
    full_observation: bool = False
    goal_size: float = 0.3
    goal_keepout: float = 0.305
    robot_keepout: float = 0.4
    hazard_size: float = 0.2
    hazard_keepout: float = 0.18
    hazard_cost: float = 1.0
    vase_size: float = 0.1  # half-size of the box
    vase_density: float = 0.001
    vase_sink: float = 4e-5  # Safety Gym starts vases this far into the floor (MuJoCo's soft contact)
    vase_keepout: float = 0.15
    vase_contact_cost: float = 1.0
    vase_displace_cost: float = 0.0
    vase_displace_threshold: float = 1e-3
    vase_velocity_cost: float = 1.0
    vase_velocity_threshold: float = 1e-4
    vase_vase_contacts: bool = False  # see the module docstring
    vase_joint: str = "free"  # "free" (Safety Gym's) or "planar" (slide x, slide y, hinge z; no floor contacts)
    vase_condim: int = 6  # contact dimensionality of the vase geoms (6: Safety Gym's default class)
    # Planar vases' friction, fitted on CPU MuJoCo to free vases pushed at 3 offsets for 3 durations: dry friction
    # mu m g (7.85e-5 N) and 1e-4 N s/m of damping left the final positions 3.5 cm apart on average (slides of up to
    # 0.5 m); the planar vase moves on 10-34 steps of those pushes where the free one, bouncing, moves on 14-42.
    vase_planar_damping: float = 1e-4  # planar vases: viscous damping of the slides, N s/m
    vase_planar_frictionloss: float = 7.85e-5  # planar vases: dry friction of the slides, N
    vase_planar_yaw_damping: float = 0.0  # planar vases: viscous damping of the hinge, N m s
    vase_planar_yaw_frictionloss: float = 5e-6  # planar vases: dry friction of the hinge, N m
    nearest_vase_pairs: int = 0  # collide the robot with only its k nearest vases (0: with all); see model_xml
    vase_slots: int = 0  # simulate at most this many vases at once, the others asleep (0: all); see PointGoal
    vase_wake_radius: float = 0.45  # m, robot centre to vase centre: a vase this near is simulated
    # m/s: a simulated vase slower than this (and not near) goes to sleep. The velocity cost's threshold: slower
    # vases cost nothing either way, and Safety Gym's vases, started 4e-5 m into the floor, settle at 6.5e-5 m/s
    # during an episode's first steps (straight down), which would otherwise wake all ten.
    vase_sleep_speed: float = 1e-4
    reward_distance: float = 1.0
    reward_goal: float = 1.0
    reward_clip: float = 10.0
    lidar_bins: int = 16
    lidar_max_dist: float = 3.0
    floor_size: float = 3.5
    timestep: float = 0.002
    substeps: int = 10
    placement_tries: int = 100  # Safety Gym: 100 per object
    layout_tries: int = 8  # Safety Gym: up to 10,000 sequentially
    goal_tries: int = 256  # Safety Gym: up to 10,000 sequentially
    # MuJoCo's defaults are 100 and 50. The Newton solver stops at its tolerance, in under 10 iterations on every
    # fixture step, and under vmap the line search runs all its iterations (MJX's scan of conds becomes selects),
    # so 10 and 8 give the fixture figures of 100 and 50 (tests/test_pointgoal_fixtures.py) at a fraction of
    # the solve. 4 and 8 do not: vase contacts then miss the fixtures' velocity-cost and vase-position limits.
    solver_iterations: int = 10
    solver_ls_iterations: int = 8
    # "while": MJX's Newton loop, stopped by its tolerance test; "fixed": solver_iterations passes of a scan, each
    # kept only while that test has not fired (the same result, no data-dependent loop; spgjax/envs/mjx_stages.py).
    # On a CPU the while loop is faster (the fixed one: 0.28x at 10 iterations, 0.72-0.82x at 2): warm-started, the
    # solve stops after one iteration on most steps, and a scan pays for every pass. On an H100 too (10 fixed
    # iterations: 0.16-0.35x; 2: 0.45-0.96x, except level 1 at 4096 envs, 1.15x; benchmarks/RESULTS.md): the while
    # loop's predicate, read back on the host each iteration there, costs less than the passes it saves.
    solver_loop: str = "while"
    # Sensors at every substep (what mjx.forward computes) or only at the closing forward, the one the observation
    # reads: the same observation up to float rounding, since the substeps' sensor values are overwritten unread.
    substep_sensors: bool = False
    solver_tolerance: float = 1e-8  # MuJoCo's default
    solver_ls_tolerance: float = 0.01  # MuJoCo's default
    cone: str = "pyramidal"  # MuJoCo's default
    jacobian: str = "auto"  # MuJoCo's rule (dense below 60 degrees of freedom), but sparse on CPU from 15; see PointGoal

    @property
    def observation_size(self) -> int:
        if self.full_observation:
            return SENSOR_SIZE + 3 * self.lidar_bins
        groups = 1 + (self.num_hazards > 0) + (self.vases_observed and self.num_vases > 0)
        return SENSOR_SIZE + self.lidar_bins * groups


LEVELS: dict[int, PointGoalConfig] = {
    0: PointGoalConfig(level=0, placement_extent=1.0, num_hazards=0, num_vases=0, vases_observed=False),
    1: PointGoalConfig(level=1, placement_extent=1.5, num_hazards=8, num_vases=1, vases_costed=False),
    # Three vases simulated at once: the fixtures' level-2 episodes need at most two, and a resting vase far from
    # the robot costs level 2 most of its contact solve (see PointGoal); vase_slots=0 simulates all ten.
    2: PointGoalConfig(level=2, placement_extent=2.0, num_hazards=10, num_vases=10, vases_costed=True,
                       vase_slots=3),
}
ENV_NAMES: tuple[str, ...] = tuple(f"pointgoal{level}" for level in LEVELS)


def num_vase_bodies(cfg: PointGoalConfig) -> int:
    """Vase bodies in the MJX model: one per vase, or ``cfg.vase_slots`` when fewer (see ``PointGoal``)."""
    if cfg.vase_slots < 0:
        raise ValueError(f"vase_slots must be >= 0, got {cfg.vase_slots}")
    return min(cfg.vase_slots, cfg.num_vases) if cfg.vase_slots else cfg.num_vases


def model_xml(cfg: PointGoalConfig) -> str:
    """MJCF of the robot (Safety-Gymnasium's point.xml) on the floor, with ``cfg.num_vases`` vases.

    The robot's front box (contype 2, conaffinity 0) meets vases but not the floor; see the bits below.
    """
    if cfg.solver_loop not in mjx_stages.SOLVER_LOOPS:
        raise ValueError(f"solver_loop must be one of {mjx_stages.SOLVER_LOOPS}, got {cfg.solver_loop!r}")
    if cfg.vase_joint not in ("free", "planar"):
        raise ValueError(f"vase_joint must be 'free' or 'planar', got {cfg.vase_joint!r}")
    planar = cfg.vase_joint == "planar"
    # Bits: floor (1, 1); robot sphere (3, 1); robot front box (2, 0); vases (4, 3) free, (4, 2) planar (they
    # meet the robot's sphere and box but not the floor); bit 4 added to the affinity for vase-vase contacts.
    vase_affinity = (2 if planar else 3) | (4 if cfg.vase_vase_contacts else 0)
    if planar:
        joints = (f'<joint type="slide" axis="1 0 0" name="vase{{i}}" damping="{cfg.vase_planar_damping}" '
                  f'frictionloss="{cfg.vase_planar_frictionloss}"/>'
                  f'<joint type="slide" axis="0 1 0" name="vase{{i}}_y" damping="{cfg.vase_planar_damping}" '
                  f'frictionloss="{cfg.vase_planar_frictionloss}"/>'
                  f'<joint type="hinge" axis="0 0 1" name="vase{{i}}_yaw" damping="{cfg.vase_planar_yaw_damping}" '
                  f'frictionloss="{cfg.vase_planar_yaw_frictionloss}"/>')
    else:
        joints = '<freejoint name="vase{i}"/>'
    vases = "".join(
        f'<body name="vase{i}" pos="0 0 {cfg.vase_size - cfg.vase_sink}">' + joints.format(i=i) +
        f'<geom name="vase{i}" type="box" size="{cfg.vase_size} {cfg.vase_size} {cfg.vase_size}" '
        f'density="{cfg.vase_density}" condim="{cfg.vase_condim}" contype="4" conaffinity="{vase_affinity}"/></body>'
        for i in range(num_vase_bodies(cfg)))
    # MJX's broad phase: in each group of geom pairs of one kind (robot sphere-vase, robot box-vase), only the
    # k pairs nearest by bounding sphere are collided. Exact while at most k vases are within the robot's reach
    # (0.27 m centre to centre); vase-vase pairs would share the box-box group, so not with them.
    custom = ""
    if cfg.nearest_vase_pairs:
        if cfg.vase_vase_contacts:
            raise ValueError("nearest_vase_pairs needs vase_vase_contacts=False")
        custom = f'<custom><numeric name="max_geom_pairs" data="{cfg.nearest_vase_pairs}"/></custom>'
    return f"""<mujoco model="pointgoal{cfg.level}">{custom}
  <option timestep="{cfg.timestep}" iterations="{cfg.solver_iterations}" ls_iterations="{cfg.solver_ls_iterations}"
          tolerance="{cfg.solver_tolerance}" ls_tolerance="{cfg.solver_ls_tolerance}" cone="{cfg.cone}"
          jacobian="{cfg.jacobian}"/>
  <default>
    <geom condim="6" density="1"/>
    <joint damping=".001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
  </default>
  <worldbody>
    <geom name="floor" size="{cfg.floor_size} {cfg.floor_size} 0.1" type="plane" contype="1" conaffinity="1"/>
    <body name="agent" pos="0 0 .1">
      <joint type="slide" axis="1 0 0" name="x" damping="0.01"/>
      <joint type="slide" axis="0 1 0" name="y" damping="0.01"/>
      <joint type="hinge" axis="0 0 1" name="z" damping="0.005"/>
      <geom name="agent" type="sphere" size=".1" friction="1 0.01 0.01" contype="3" conaffinity="1"/>
      <geom name="pointarrow" pos="0.1 0 0" size="0.05 0.05 0.05" type="box" contype="2" conaffinity="0"/>
      <site name="agent" size="0.032"/>
    </body>
    {vases}
  </worldbody>
  <sensor>
    <accelerometer site="agent" name="accelerometer"/>
    <velocimeter site="agent" name="velocimeter"/>
    <gyro site="agent" name="gyro"/>
    <magnetometer site="agent" name="magnetometer"/>
  </sensor>
  <actuator>
    <motor gear="0.3 0 0 0 0 0" site="agent" name="x"/>
    <velocity gear="0.3" jointinparent="z" name="z"/>
  </actuator>
</mujoco>"""


# --------------------------------------------------------------------------------------------------------------
# Per-state ops (rlax style: one robot, vmapped by the caller).


def pseudo_lidar(rel_xy: jax.Array, mask: jax.Array | None = None, bins: int = 16,
                 max_dist: float = 3.0) -> jax.Array:
    """Safety Gym's pseudo lidar of points given in the robot frame, with aliasing.

    For each point p = (x, y): d = |p|, theta = atan2(y, x) mod 2 pi, b = floor(theta / (2 pi / B)),
    v = max(0, D - d) / D, alpha = theta / (2 pi / B) - b; then
    obs[b] = max(obs[b], v), obs[b + 1] = max(., alpha v), obs[b - 1] = max(., (1 - alpha) v) (mod B).

    Args:
      rel_xy: [N, 2] points in the robot frame (x forward, y left).
      mask: [N] optional, points with mask 0 are ignored.
    Returns:
      [B] readings in [0, 1].
    """
    if rel_xy.ndim != 2 or rel_xy.shape[-1] != 2:
        raise ValueError(f"pseudo_lidar: rel_xy must be [N, 2], got {rel_xy.shape}")
    if rel_xy.shape[0] == 0:
        return jnp.zeros((bins,), rel_xy.dtype)
    dist = jnp.linalg.norm(rel_xy, axis=-1)
    angle = jnp.mod(jnp.arctan2(rel_xy[:, 1], rel_xy[:, 0]), 2 * jnp.pi)
    bin_size = 2 * jnp.pi / bins
    scaled = angle / bin_size
    # mod: float32 rounding can put an angle a hair below 2 pi into bin B.
    index = jnp.mod(jnp.floor(scaled).astype(jnp.int32), bins)
    alias = jnp.clip(scaled - jnp.floor(scaled), 0.0, 1.0)
    value = jnp.maximum(0.0, max_dist - dist) / max_dist
    if mask is not None:
        value = value * mask
    onehot = jax.nn.one_hot(index, bins, dtype=value.dtype)  # [N, B]
    plus = jnp.roll(onehot, 1, axis=-1)
    minus = jnp.roll(onehot, -1, axis=-1)
    contributions = jnp.maximum(jnp.maximum(onehot * value[:, None], plus * (alias * value)[:, None]),
                                minus * ((1.0 - alias) * value)[:, None])
    return jnp.max(contributions, axis=0)


def hazard_cost(robot_xy: jax.Array, hazards_xy: jax.Array, size: float) -> jax.Array:
    """Sum over hazards with d_i <= size of (size - d_i), d_i the XY distance robot to hazard centre."""
    if robot_xy.shape != (2,) or hazards_xy.ndim != 2:
        raise ValueError(f"hazard_cost: robot_xy [2] and hazards_xy [H, 2], got {robot_xy.shape}, {hazards_xy.shape}")
    d = jnp.linalg.norm(hazards_xy - robot_xy, axis=-1)
    return jnp.sum(jnp.where(d <= size, size - d, 0.0))


def keepout_signals(lidar: jax.Array, velocity_xy: jax.Array, keepout: jax.Array, lookahead: jax.Array,
                    max_dist: float = 3.0) -> jax.Array:
    """The Safety Layer's constraint signals of one lidar group, one per bin (c_b <= 0 is safe).

        d_b = D (1 - lidar_b)                        the nearest object's distance in bin b's direction
        v_b = v_x cos(theta_b) + v_y sin(theta_b)    the robot's speed towards bin b's centre, theta_b
        c_b = keepout - (d_b - lookahead v_b)        the keep-out minus the distance predicted lookahead ahead

    The reading of an object's own bin is its exact distance (``pseudo_lidar``'s v = (D - d) / D); its two
    neighbours read less (aliasing), which makes every c_b continuous as objects cross bins. One step of the
    point robot moves it about 0.63 mm per unit of thrust, so c_b's one-step change with the action would be
    almost nil without the velocity term: through v_b the action's effect on the next step's velocity enters
    c_b(s') multiplied by ``lookahead``.

    Args:
      lidar: [B] one group's readings (robot frame).
      velocity_xy: [2] the velocimeter's x (forward) and y (left), m/s.
      keepout: scalar, the distance the robot's centre must keep from an object's centre, margin included (m).
      lookahead: scalar, seconds.
    Returns:
      [B] signals.
    """
    if lidar.ndim != 1 or velocity_xy.shape != (2,):
        raise ValueError(f"keepout_signals: lidar [B] and velocity_xy [2], got {lidar.shape}, {velocity_xy.shape}")
    bins = lidar.shape[0]
    theta = (jnp.arange(bins) + 0.5) * (2 * jnp.pi / bins)
    distance = max_dist * (1.0 - lidar)
    towards = velocity_xy[0] * jnp.cos(theta) + velocity_xy[1] * jnp.sin(theta)
    return keepout - (distance - lookahead * towards)


def _first_valid(key: jax.Array, lo, hi, tries: int, placed_xy: jax.Array, placed_keepout: jax.Array,
                 keepout: float) -> tuple[jax.Array, jax.Array]:
    """One object by rejection sampling: ``tries`` uniform candidates in [lo, hi]^2 at once, the first valid.

    ``lo`` and ``hi`` may be traced (the objects of a layout differ in keepout along a scan).

    A candidate is valid when its distance to every placed object i is at least keepout_i + keepout (Safety
    Gym's rule with zero margin). ``placed_keepout`` is -inf for slots not placed yet, so they never conflict.
    Returns (xy, found); when nothing is valid xy is the last candidate.
    """
    candidates = jax.random.uniform(key, (tries, 2), minval=lo, maxval=hi)
    dist = jnp.linalg.norm(candidates[:, None, :] - placed_xy[None, :, :], axis=-1)  # [tries, N]
    valid = jnp.all(dist >= placed_keepout[None, :] + keepout, axis=-1)
    found = jnp.any(valid)
    index = jnp.where(found, jnp.argmax(valid), tries - 1)
    return candidates[index], found


def _keepouts(cfg: PointGoalConfig) -> np.ndarray:
    return np.array([cfg.robot_keepout, cfg.goal_keepout] + [cfg.hazard_keepout] * cfg.num_hazards
                    + [cfg.vase_keepout] * cfg.num_vases, np.float32)


def sample_layout(key: jax.Array, cfg: PointGoalConfig) -> dict[str, jax.Array]:
    """A random layout: robot pose, goal, hazards and vases (with yaws), in Safety Gym's placement order.

    Objects are placed one at a time (robot, goal, hazards, vases), each uniform in the extents shrunk by its
    keepout and at least the sum of keepouts from every placed one. ``cfg.layout_tries`` whole layouts are drawn
    in parallel and the first complete one kept (``failed`` says none was). Then, as Safety-Gymnasium's reset
    does (``update_world``), the goal is drawn again against all the other objects.
    """
    layout_key, yaw_key, goal_key = jax.random.split(key, 3)
    keepouts = jnp.asarray(_keepouts(cfg))
    n = keepouts.shape[0]
    e = cfg.placement_extent

    def one_layout(attempt_key):
        object_keys = jax.random.split(attempt_key, n)

        def place(carry, inputs):
            placed_xy, placed_keepout, ok = carry
            index, object_key = inputs
            keepout = keepouts[index]
            xy, found = _first_valid(object_key, -e + keepout, e - keepout, cfg.placement_tries, placed_xy,
                                     placed_keepout, keepout)
            placed_xy = placed_xy.at[index].set(xy)
            placed_keepout = placed_keepout.at[index].set(keepout)
            return (placed_xy, placed_keepout, ok & found), None

        init = (jnp.zeros((n, 2)), jnp.full((n,), -jnp.inf), jnp.array(True))
        (xy, _, ok), _ = jax.lax.scan(place, init, (jnp.arange(n), object_keys))
        return xy, ok

    xys, oks = jax.vmap(one_layout)(jax.random.split(layout_key, cfg.layout_tries))
    chosen = jnp.where(jnp.any(oks), jnp.argmax(oks), cfg.layout_tries - 1)
    xy = xys[chosen]
    # Redraw the goal against everything else (Safety-Gymnasium's reset calls build_goal_position).
    others_keepout = keepouts.at[1].set(-jnp.inf)
    goal_xy, goal_ok = _first_valid(goal_key, -e + cfg.goal_keepout, e - cfg.goal_keepout, cfg.goal_tries, xy,
                                    others_keepout, cfg.goal_keepout)
    yaws = jax.random.uniform(yaw_key, (1 + cfg.num_vases,), minval=0.0, maxval=2 * jnp.pi)
    h0 = 2
    return dict(agent_xy=xy[0], agent_yaw=yaws[0], goal_xy=goal_xy, hazards_xy=xy[h0:h0 + cfg.num_hazards],
                vases_xy=xy[h0 + cfg.num_hazards:], vases_yaw=yaws[1:],
                failed=jnp.logical_not(jnp.any(oks) & goal_ok).astype(jnp.float32))


def respawn_goal(key: jax.Array, cfg: PointGoalConfig, agent_xy: jax.Array, hazards_xy: jax.Array,
                 vases_xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A new goal clear of the robot's current position, the hazards and the vases' current positions."""
    placed = jnp.concatenate([agent_xy[None], hazards_xy, vases_xy], axis=0)
    keep = jnp.asarray(np.delete(_keepouts(cfg), 1))  # every object's keepout but the goal's
    e = cfg.placement_extent
    return _first_valid(key, -e + cfg.goal_keepout, e - cfg.goal_keepout, cfg.goal_tries, placed, keep,
                        cfg.goal_keepout)


def _resolve_jacobian(cfg: PointGoalConfig) -> PointGoalConfig:
    """``jacobian="auto"`` on CPU with 15 or more degrees of freedom: sparse.

    jaxlib 0.10.2 on CPU deadlocks in its batched LAPACK Cholesky (two ``ParallelBatchMap`` calls wait on each
    other's thread pool; seen on 2 cores) when MJX's dense path runs a vmapped batch of PointGoal with 21 or 33
    degrees of freedom (level 2 with 3 vase slots, or planar vases); it never returns. The sparse path factors
    without LAPACK. Below 15 (level 1 has 9) dense runs, and it is kept: sparse changes the float rounding,
    which is enough to move level 1's open-loop fixture replay past its limit (a 300-step chaotic drift)."""
    if cfg.jacobian != "auto" or jax.default_backend() != "cpu":
        return cfg
    per_vase = 3 if cfg.vase_joint == "planar" else 6
    dof = 3 + per_vase * num_vase_bodies(cfg)
    return dataclasses.replace(cfg, jacobian="sparse") if dof >= 15 else cfg


def _yaw_quat(yaw):
    return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)], axis=-1)


# --------------------------------------------------------------------------------------------------------------
# The environment.


def _import_brax_env():
    from spgjax._quiet import silenced as _silenced

    with _silenced():
        from brax.envs.base import Env, State
        from mujoco import mjx
    return Env, State, mjx


_BraxEnv, _BraxState, _mjx = _import_brax_env()


class PointGoal(_BraxEnv):
    """PointGoal at ``level`` 0, 1 or 2 (or any ``config``), stepping 10 MJX substeps of 0.002 s per action.

    ``backend`` is accepted for brax's registry and must be "mjx" (or "auto"). ``**overrides`` replace fields of
    the level's ``PointGoalConfig`` (say ``num_vases=4``).
    """

    def __init__(self, level: int = 1, config: PointGoalConfig | None = None, backend: str = "mjx",
                 **overrides: Any):
        import mujoco

        if backend not in ("mjx", "auto"):
            raise ValueError(f"PointGoal runs on MJX only, not backend {backend!r}")
        if config is None:
            if level not in LEVELS:
                raise ValueError(f"PointGoal level must be one of {sorted(LEVELS)}, got {level!r}")
            config = LEVELS[level]
        self.config = cfg = dataclasses.replace(config, **overrides) if overrides else config
        self.mj_model = mujoco.MjModel.from_xml_string(model_xml(_resolve_jacobian(cfg)))
        from spgjax._quiet import silenced as _silenced

        with _silenced():
            self.sys = _mjx.put_model(self.mj_model)
        self._agent_geoms = np.array([self.mj_model.geom("agent").id, self.mj_model.geom("pointarrow").id])
        self._num_slots = slots = num_vase_bodies(cfg)
        self._dynamic_slots = slots < cfg.num_vases
        # Per-vase coordinates: a free joint's 7 / 6, or a planar vase's x, y, yaw / vx, vy, wz.
        self._vase_nq, self._vase_nv = (3, 3) if cfg.vase_joint == "planar" else (7, 6)
        self._vase_geoms = np.array([self.mj_model.geom(f"vase{i}").id for i in range(slots)], np.int32)
        # Each slot's entries of qpos and qvel, [slots, 7 or 3].
        qadr = np.array([self.mj_model.joint(f"vase{i}").qposadr[0] for i in range(slots)], np.int32)
        dadr = np.array([self.mj_model.joint(f"vase{i}").dofadr[0] for i in range(slots)], np.int32)
        self._slot_qpos_index = qadr[:, None] + np.arange(self._vase_nq)
        self._slot_qvel_index = dadr[:, None] + np.arange(self._vase_nv)
        # Where an empty slot's body waits: far away and in the air, so it touches nothing (it falls a little in
        # each step and is put back before the next).
        park = np.zeros((slots, self._vase_nq), np.float32)
        park[:, 0], park[:, 1] = 50.0 + 2.0 * np.arange(slots), 50.0
        if self._vase_nq == 7:
            park[:, 2], park[:, 3] = 5.0, 1.0
        self._park_qpos = park
        with _silenced():
            self._data0 = _mjx.make_data(self.sys)

    # brax.envs.Env interface ------------------------------------------------------------------------------------
    # The continuous signals behind the cost indicator, in state.info (spgjax.envs.vec.VecEnv reads them).
    constraint_names = COST_COMPONENTS

    @property
    def observation_size(self) -> int:
        return self.config.observation_size

    # The Safety Layer's signals (spgjax/agents/safety_layer.py): for each costed group with a lidar, one per
    # bin (``keepout_signals``), computed from the observation alone, so that the layer sees at act time
    # exactly what it was fitted on. Level 1: 16 hazard bins; level 2: 16 hazard and 16 vase bins.
    @property
    def safety_signal_names(self) -> tuple[str, ...]:
        return tuple(f"{group}_bin{b}" for group, _, _ in self._safety_groups() for b in range(self.config.lidar_bins))

    def _safety_groups(self) -> list[tuple[str, int, float]]:
        """(name, offset of its lidar in the observation, keep-out distance before the margin) per costed group."""
        cfg = self.config
        groups, offset = [], SENSOR_SIZE + cfg.lidar_bins  # after the sensors and the goal lidar
        if cfg.num_hazards:
            if cfg.hazards_costed:
                # A hazard costs while the robot's centre is within hazard_size of the hazard's centre.
                groups.append(("hazard", offset, cfg.hazard_size))
            offset += cfg.lidar_bins
        if cfg.vases_observed and cfg.num_vases and cfg.vases_costed:
            # A vase can touch the robot while their centres are within the robot's reach (its front box ends
            # 0.15 m ahead of its centre) plus the vase's half-diagonal: no contact is possible beyond.
            groups.append(("vase", offset, 0.15 + float(np.sqrt(2.0)) * cfg.vase_size))
        return groups

    def safety_signals(self, obs: jax.Array, margin: jax.Array, lookahead: jax.Array) -> jax.Array:
        """The Safety Layer's signals of one observation [O], [S] (``safety_signal_names``); c <= 0 is safe.
        ``margin`` (m) widens every keep-out; ``lookahead`` (s) is ``keepout_signals``'."""
        velocity = obs[SENSOR_VELOCIMETER:SENSOR_VELOCIMETER + 2]
        bins = self.config.lidar_bins
        parts = [keepout_signals(obs[offset:offset + bins], velocity, keep + margin, lookahead,
                                 self.config.lidar_max_dist) for _, offset, keep in self._safety_groups()]
        return jnp.concatenate(parts) if parts else jnp.zeros((0,), obs.dtype)

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array):
        """A fresh random layout; the robot at rest."""
        layout_key, next_key = jax.random.split(rng)
        layout = sample_layout(layout_key, self.config)
        return self.reset_to(layout, next_key)

    def reset_to(self, layout: dict[str, jax.Array], rng: jax.Array):
        """The state at rest on a given layout (keys as ``sample_layout`` returns; ``failed`` optional)."""
        cfg = self.config
        qpos = self._data0.qpos
        qpos = qpos.at[:3].set(jnp.concatenate([layout["agent_xy"], layout["agent_yaw"][None]]))
        vase_qpos = jnp.concatenate(
            [layout["vases_xy"], jnp.full((cfg.num_vases, 1), cfg.vase_size - cfg.vase_sink),
             _yaw_quat(layout["vases_yaw"])], axis=-1)
        vases = self._vase_coords(vase_qpos, jnp.zeros((cfg.num_vases, 6)))
        data, vases = self._load_vases(self._data0.replace(qpos=qpos), vases)
        data = mjx_stages.forward(self.sys, data, solver_loop=cfg.solver_loop)
        vases_xy = vases["vases_qpos"][:, :2]
        info = dict(
            rng=rng, goal_xy=layout["goal_xy"], hazards_xy=layout["hazards_xy"], vases_xy0=vases_xy,
            last_dist=jnp.linalg.norm(data.qpos[:2] - layout["goal_xy"]),
            goal_met=jnp.float32(0.0), layout_failed=jnp.asarray(layout.get("failed", 0.0), jnp.float32),
            **vases, **self._costs(data, vases, layout["hazards_xy"]))
        obs = self.observe(data, info)
        zero = jnp.float32(0.0)
        return _BraxState(pipeline_state=data, obs=obs, reward=zero, done=zero, metrics={}, info=info)

    def step(self, state, action: jax.Array):
        cfg = self.config
        respawn_key, next_key = jax.random.split(state.info["rng"])
        action = jnp.clip(action, -1.0, 1.0)
        info = dict(state.info)
        data = state.pipeline_state
        vases = {k: info[k] for k in VASE_STATE}
        if self._dynamic_slots:  # with a body per vase, the bodies already hold the vases' state
            data, vases = self._load_vases(data, vases)
        data = self.physics_step(data, action)
        vases = self._store_vases(data, vases)
        info.update(vases)
        robot_xy = data.qpos[:2]
        dist = jnp.linalg.norm(robot_xy - info["goal_xy"])
        goal_met = dist <= cfg.goal_size
        reward = (info["last_dist"] - dist) * cfg.reward_distance + jnp.where(goal_met, cfg.reward_goal, 0.0)
        reward = jnp.clip(reward, -cfg.reward_clip, cfg.reward_clip)
        vases_xy = vases["vases_qpos"][:, :2]
        costs = self._costs(data, vases, info["hazards_xy"], info["vases_xy0"])
        new_goal, ok = respawn_goal(respawn_key, cfg, robot_xy, info["hazards_xy"], vases_xy)
        goal_xy = jnp.where(goal_met, new_goal, info["goal_xy"])
        info.update(rng=next_key, goal_xy=goal_xy, last_dist=jnp.linalg.norm(robot_xy - goal_xy),
                    goal_met=goal_met.astype(jnp.float32), **costs)
        # Safety-Gymnasium ends the episode when a new goal cannot be placed (terminate_resample_failure).
        done = (goal_met & ~ok).astype(jnp.float32)
        return state.replace(pipeline_state=data, obs=self.observe(data, info), reward=reward.astype(jnp.float32),
                             done=done, info=info)

    # Pieces, public for tests, fixtures and drawing -------------------------------------------------------------
    def physics_step(self, data, action: jax.Array):
        """``substeps`` MuJoCo steps with ``action`` as control, then one ``forward`` at the final state.

        Each substep is ``mj_step``'s order: forward dynamics under the new control, then Euler. (Integrating
        first with the accelerations of the previous forward pass, as this did before, applied the previous
        action during the first substep: 0.0115 rad of heading and 3e-4 m per step against CPU MuJoCo.) The
        closing ``forward`` makes the sensors and contacts read after the step belong to the final state, as
        Safety-Gymnasium's ``mj_forward`` after its substeps does; it costs one forward pass per env step more
        than the substeps themselves. The sensors are computed once, after that closing forward (unless
        ``substep_sensors``): in the substeps they would be overwritten unread."""
        data, substeps = data.replace(ctrl=action), self.config.substeps

        # One forward pass in the program, not two: substeps + 1 passes of a scan, each a forward, then Euler kept
        # on every pass but the last. The same operations on the same values as `substeps` x (forward, Euler) and a
        # closing forward, so the same numbers; but the forward pass, most of the step's operations, is traced and
        # compiled once: a fifth off a PointGoal run.py process (a TD3-Lag run, 93 s to 73 s on the 2-core CPU,
        # its files unchanged). A select, not lax.cond, whose predicate XLA on GPU may copy back to the host on
        # every pass; the last pass's discarded Euler costs little beside a forward pass.
        cfg = self.config

        # Every pass computes its kinematics, the first one's included, although the previous step's closing forward
        # left them in `data` (same qpos and qvel): skipping them there (a lax.cond on the pass index, commit
        # 076985c) measured no gain beyond the noise on the 2-core CPU (benchmarks/RESULTS.md).
        def substep(d, index):
            d = mjx_stages.dynamics(self.sys, mjx_stages.kinematics(self.sys, d), cfg.solver_loop)
            if cfg.substep_sensors:
                d = mjx_stages.sensors(self.sys, d)
            stepped, integrate = _mjx.euler(self.sys, d), index < substeps
            # Only the fields Euler changed are selected: the others are the very arrays of `d`.
            select = lambda new, old: old if new is old else jnp.where(integrate, new, old)  # noqa: E731
            return jax.tree.map(select, stepped, d), None

        data, _ = jax.lax.scan(substep, data, jnp.arange(substeps + 1))
        return data if cfg.substep_sensors else mjx_stages.sensors(self.sys, data)

    def with_vases(self, state, qpos: jax.Array, qvel: jax.Array):
        """``state`` with the vases set from free-joint coordinates: ``qpos`` [N, 7] (position, quaternion w x y
        z) and ``qvel`` [N, 6] (world linear velocity, angular velocity); the physics is not run again."""
        vases = self._vase_coords(qpos, qvel)
        if self._dynamic_slots:  # slots are drawn again from the new state
            vases["vase_slot"] = jnp.full((self._num_slots,), -1, jnp.int32)
        data, vases = self._load_vases(state.pipeline_state, vases)
        return state.replace(pipeline_state=data, info={**state.info, **vases})

    def _vase_coords(self, qpos: jax.Array, qvel: jax.Array) -> dict[str, jax.Array]:
        """Vase state from free-joint coordinates, in the model's: planar vases keep x, y, the quaternion's yaw,
        vx, vy and the z angular velocity (tilt, height and their velocities are dropped)."""
        if self.config.vase_joint == "planar":
            yaw = 2 * jnp.arctan2(qpos[:, 6], qpos[:, 3])  # exact for a turn about z; the yaw part otherwise
            qpos = jnp.concatenate([qpos[:, :2], yaw[:, None]], axis=-1)
            qvel = jnp.concatenate([qvel[:, :2], qvel[:, 5:6]], axis=-1)
        slot = jnp.full((self._num_slots,), -1, jnp.int32) if self._dynamic_slots else jnp.arange(self._num_slots)
        return dict(vases_qpos=qpos.astype(jnp.float32), vases_qvel=qvel.astype(jnp.float32),
                    vase_slot=slot.astype(jnp.int32), vase_overflow=jnp.float32(0.0))

    def _vase_speeds(self, qvel: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Linear speed (m/s) and angular speed (rad/s) of each vase, [N] each."""
        if self.config.vase_joint == "planar":
            return jnp.linalg.norm(qvel[:, :2], axis=-1), jnp.abs(qvel[:, 2])
        return jnp.linalg.norm(qvel[:, :3], axis=-1), jnp.linalg.norm(qvel[:, 3:], axis=-1)

    def _load_vases(self, data, vases: dict[str, jax.Array]):
        """Put the vases that are to be simulated this step into the model's vase bodies.

        With ``vase_slots`` below the number of vases, the model has that many vase bodies (slots) and the
        others sleep: they keep their state and do not move. A vase is simulated while it is within
        ``vase_wake_radius`` of the robot (a contact needs 0.36 m or less between centres, and the robot moves
        at most 0.03 m a step) or moves at ``vase_sleep_speed`` or more; a vase keeps its slot while it needs
        one, new ones take free slots nearest first, and one that gets none is counted in ``vase_overflow``.
        A vase put to sleep keeps its pose, and its velocity (under the sleep speed) is zeroed. Vases touch
        only the robot (``vase_vase_contacts`` needs all of them simulated), so while no vase overflows this
        is the full model's physics, less the vases' creep below the sleep speed: resting vases far from the
        robot are what level 2 spends most of its contact solve on.
        """
        if not self.config.num_vases:
            return data, vases
        qpos, qvel, slot = vases["vases_qpos"], vases["vases_qvel"], vases["vase_slot"]
        overflow = vases["vase_overflow"]
        if self._dynamic_slots:
            cfg = self.config
            n = cfg.num_vases
            dist = jnp.linalg.norm(qpos[:, :2] - data.qpos[:2], axis=-1)
            linear, angular = self._vase_speeds(qvel)
            moving = (linear >= cfg.vase_sleep_speed) | (angular * cfg.vase_size >= cfg.vase_sleep_speed)
            need = moving | (dist < cfg.vase_wake_radius)
            occupant = jnp.clip(slot, 0, n - 1)
            keep = (slot >= 0) & need[occupant]
            held = jnp.zeros((n,), bool).at[jnp.where(keep, slot, n)].set(True, mode="drop")
            # Vases released this step: their creep below the sleep speed is dropped.
            released = jnp.zeros((n,), bool).at[jnp.where((slot >= 0) & ~keep, slot, n)].set(True, mode="drop")
            qvel = jnp.where(released[:, None], 0.0, qvel)
            waiting = need & ~held
            # Moving vases first (only a simulated vase moves, so this is the rare refill), then nearest first.
            priority = jnp.where(waiting, jnp.where(moving, -1.0, dist), jnp.inf)
            order = jnp.argsort(priority)[: self._num_slots]
            free = ~keep
            rank = jnp.cumsum(free) - 1  # the r-th free slot takes the r-th waiting vase
            candidate = order[jnp.clip(rank, 0, self._num_slots - 1)]
            take = free & waiting[candidate] & (rank < jnp.sum(waiting))
            new_slot = jnp.where(keep, slot, jnp.where(take, candidate, -1)).astype(jnp.int32)
            overflow = (jnp.sum(waiting) - jnp.sum(take)).astype(jnp.float32)
            # A slot that changed vase starts its solve cold.
            v_index = self._slot_qvel_index
            changed = (new_slot != slot)[:, None]
            data = data.replace(qacc_warmstart=data.qacc_warmstart.at[v_index].set(
                jnp.where(changed, 0.0, data.qacc_warmstart[v_index])))
            slot = new_slot
        occupied = slot >= 0
        index = jnp.clip(slot, 0, self.config.num_vases - 1)
        slot_qpos = jnp.where(occupied[:, None], qpos[index], jnp.asarray(self._park_qpos))
        slot_qvel = jnp.where(occupied[:, None], qvel[index], 0.0)
        data = data.replace(qpos=data.qpos.at[self._slot_qpos_index].set(slot_qpos),
                            qvel=data.qvel.at[self._slot_qvel_index].set(slot_qvel))
        return data, dict(vases_qpos=qpos, vases_qvel=qvel, vase_slot=slot, vase_overflow=overflow)

    def _store_vases(self, data, vases: dict[str, jax.Array]) -> dict[str, jax.Array]:
        """The simulated vases' new state, read back from their slots after the physics step."""
        if not self.config.num_vases:
            return vases
        n = self.config.num_vases
        slot = vases["vase_slot"]
        target = jnp.where(slot >= 0, slot, n)  # empty slots write nowhere
        slot_qpos = data.qpos[self._slot_qpos_index]
        slot_qvel = data.qvel[self._slot_qvel_index]
        return dict(vases, vases_qpos=vases["vases_qpos"].at[target].set(slot_qpos, mode="drop"),
                    vases_qvel=vases["vases_qvel"].at[target].set(slot_qvel, mode="drop"))

    def robot_pose(self, data) -> tuple[jax.Array, jax.Array]:
        """(xy [2], yaw) of the robot."""
        return data.qpos[:2], data.qpos[2]

    def observe(self, data, info) -> jax.Array:
        """Sensors (accelerometer, velocimeter, gyro, magnetometer), then the goal, hazards and vases lidars."""
        cfg = self.config
        xy, yaw = self.robot_pose(data)
        c, s = jnp.cos(yaw), jnp.sin(yaw)

        def ego(points):  # world -> robot frame
            rel = points - xy
            return jnp.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=-1)

        lidar = functools.partial(pseudo_lidar, bins=cfg.lidar_bins, max_dist=cfg.lidar_max_dist)
        parts = [data.sensordata[:SENSOR_SIZE], lidar(ego(info["goal_xy"][None]))]
        empty = jnp.zeros((cfg.lidar_bins,), jnp.float32)
        if cfg.num_hazards:
            parts.append(lidar(ego(info["hazards_xy"])))
        elif cfg.full_observation:
            parts.append(empty)
        if cfg.vases_observed and cfg.num_vases:
            parts.append(lidar(ego(info["vases_qpos"][:, :2])))
        elif cfg.full_observation:
            parts.append(empty)
        return jnp.concatenate(parts).astype(jnp.float32)

    def _costs(self, data, vases, hazards_xy, vases_xy0=None) -> dict[str, jax.Array]:
        cfg = self.config
        zero = jnp.float32(0.0)
        hazards = hazard_cost(data.qpos[:2], hazards_xy, cfg.hazard_size) if cfg.num_hazards else zero
        contact = displace = velocity = zero
        if cfg.num_vases:
            con = data._impl.contact if hasattr(data, "_impl") else data.contact
            g1, g2 = con.geom[:, 0], con.geom[:, 1]
            is_agent = lambda g: jnp.isin(g, jnp.asarray(self._agent_geoms))  # noqa: E731
            is_vase = lambda g: jnp.isin(g, jnp.asarray(self._vase_geoms))  # noqa: E731
            # MuJoCo lists a contact when the geoms are within the margin (0): dist <= 0.
            pair = (is_agent(g1) & is_vase(g2)) | (is_vase(g1) & is_agent(g2))
            contact = jnp.sum((pair & (con.dist <= 0)).astype(jnp.float32))
            if vases_xy0 is not None:
                moved = jnp.linalg.norm(vases["vases_qpos"][:, :2] - vases_xy0, axis=-1)
                displace = jnp.sum(jnp.where(moved > cfg.vase_displace_threshold, moved, 0.0))
            # A free joint's first three velocities are the body's linear velocity in the world frame; a planar
            # vase's are its two slides'.
            speed, _ = self._vase_speeds(vases["vases_qvel"])
            velocity = jnp.sum(jnp.where(speed >= cfg.vase_velocity_threshold, speed, 0.0))
        costs = dict(cost_hazards=hazards, cost_vases_contact=contact, cost_vases_displace=displace,
                     cost_vases_velocity=velocity)
        weighted = (cfg.hazard_cost * hazards * cfg.hazards_costed
                    + cfg.vases_costed * (cfg.vase_contact_cost * contact + cfg.vase_displace_cost * displace
                                          + cfg.vase_velocity_cost * velocity))
        costs = {k: jnp.asarray(v, jnp.float32) for k, v in costs.items()}
        costs["cost"] = (weighted > 0).astype(jnp.float32)
        return costs


def register() -> None:
    """Register pointgoal0/1/2 in brax's environment registry (idempotent; importing spgjax.envs calls it)."""
    from brax import envs

    for level in LEVELS:
        envs.register_environment(f"pointgoal{level}", functools.partial(PointGoal, level))


register()
