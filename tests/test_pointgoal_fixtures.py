"""spgjax's PointGoal against Safety-Gymnasium 1.0.0 recordings (tests/fixtures/pointgoal, replay in
tests/pointgoal_replay.py), with a stated tolerance per quantity.

Where the two simulators differ, and why (figures measured on a 2-core Xeon, jax 0.10.2, 2026-12-16):
- float32 MJX against float64 MuJoCo 2.3.3. One-step, with the robot alone (no vase touched): at most 4e-7 m
  of position, 1.7e-5 rad of heading, 6e-4 m/s^2 of acceleration and 2.2e-4 m/s of velocity per step. Open
  loop this grows to a few centimetres and a few hundredths of a radian over 300 steps.
  (Until 2026-12-16 physics_step integrated each step's first substep with the previous action: 2.5e-4 m and
  0.012 rad per step, which these tolerances then put down to float32 and to a "chattering" turn servo.)
- Box-box contacts (robot front box against a vase) give MJX and MuJoCo different numbers of contact points
  (up to 4 against up to 8), so a step with a vase contact differs more: up to 1.7e-5 m, 4.5e-4 rad, 0.5 m/s^2
  of accelerometer (it reads the contact force) and 3e-3 m of vase position per step. Episodes with a vase
  touched (the vase-pushing ones, and level 2's goal episode) are held to ONE_STEP_CONTACT instead.
- Box-box contacts (robot front box against a vase) give MJX and MuJoCo different numbers of contact points
  (up to 4 against up to 8), so the vase contact count differs while "in contact" agrees on most steps; the
  cost indicator agrees on at least 99% of one-step replays.
- Open loop, a pushed vase's path is chaotic: after a bump the two vases drift apart (tens of centimetres), so
  open-loop vase costs agree less (80-87% of steps seen) on the vase-pushing episodes; one-step replays pin them.
- These run the default model: the Newton solver capped at 10 iterations and 8 line-search steps, and level 2
  with 3 vase bodies shared by its 10 vases (the rest asleep). MuJoCo's budget (100 and 50) with every vase
  simulated gives the same figures to the digits above; 4 iterations do not (level 2's vase episodes then
  reach 0.012 m of vase position and 1.1-3.5 m/s of summed vase speed on single steps). No fixture step
  overflows the vase bodies (``vase_overflow`` is held to 0).
- Safety-Gymnasium computes vase cost components only where vases are costed (level 2); at level 1 spgjax still
  reports them (uncosted), so they are compared at level 2 only.
"""

import pytest

from spgjax.envs import pointgoal as pg
from tests.pointgoal_replay import agreement, load, make_replay

# Maximum errors (or minimum agreement rates) over every step of an episode: about 5-10x the largest measured
# (the module docstring gives those), for episodes with the robot alone and with a vase touched.
ONE_STEP = dict(
    obs0=1e-5, xy=4e-6, yaw=2e-4, reward=1e-5, goal_met_rate=1.0, lidar=3e-4, lidar_mean=1e-6,
    accelerometer_xz=5e-3, velocimeter=2e-3, gyro_xy=1e-6, magnetometer=1e-4, gyro_z_mean=3e-4,
    accelerometer_y_mean=3e-3, cost_rate=1.0, cost_hazards=1e-5, vase_xy=1e-6, vase_overflow=0.0)
ONE_STEP_CONTACT = dict(
    obs0=1e-5, xy=1e-4, yaw=2e-3, reward=1e-4, goal_met_rate=1.0, lidar=0.05, lidar_mean=5e-5,
    accelerometer_xz=1.0, velocimeter=0.02, gyro_xy=1e-6, magnetometer=1e-3, gyro_z_mean=5e-3,
    accelerometer_y_mean=0.2, cost_rate=1.0, cost_hazards=1e-5, vase_xy=5e-3, vase_overflow=0.0)
ONE_STEP_VASES = dict(contact_rate=0.95, velocity_rate=0.99, velocity_cost=0.3)
OPEN_LOOP = dict(xy=0.05, yaw=0.05, dense_return=0.05, goal_met_rate=0.99, magnetometer=0.03, velocimeter=0.05,
                 vase_overflow=0.0)
# Open loop, the robot drifts up to a few centimetres from the recording, and on a step where the recorded
# robot is nearer a hazard's edge than to the replay's robot the two can sit on either side of it: their hazard
# indicators then differ for a reason "xy" already holds to its limit. How many such steps an episode has turns on
# the drift, and so on last-bit differences of the CPU's float code (level 1's goal episode: 7 of 300 steps on a
# 2-core AVX-512 EPYC, at most 6 where the earlier limit of 0.98 was set). So the indicators are held to
# agree on every step clear of the edges (all 7 above lie within the drift), and at least 90% of an episode's
# steps must be clear (291-300 of 300 seen), so that the check covers the episode.
# With a vase touched the vase costs are chaotic: the vase's path (and whether it moves faster than the velocity
# threshold) diverges by 0.16-0.95 m, and the vase episodes' costs agree on 0.76-1.0 of their steps. Their cost
# rate is held to 0.7 over all steps; the other episodes' costs (no vase touched: hazards' alone) to every clear
# step.
OPEN_LOOP_CLEAR = dict(clear_rate=0.9, hazard_rate_clear=1.0)
OPEN_LOOP_VASE_COST_RATE = 0.7
RATES = ("goal_met_rate", "cost_rate", "hazard_rate", "contact_rate", "velocity_rate", "clear_rate",
         "hazard_rate_clear", "cost_rate_clear")


@pytest.fixture(scope="module", params=[0, 1, 2], ids=lambda level: f"level{level}")
def figures(request):
    env = pg.PointGoal(request.param)
    replay = make_replay(env)
    return request.param, [(ep["policy"].item(), agreement(env, replay, ep)) for ep in load(request.param)]


def _check(figures, limits, mode, label):
    for name, limit in limits.items():
        if name not in figures[mode]:
            continue
        value = figures[mode][name]
        if name in RATES:
            assert value >= limit, f"{label} {mode} {name}: {value:.4g} < {limit}"
        else:
            assert value <= limit, f"{label} {mode} {name}: {value:.4g} > {limit}"


def test_fixtures_cover_what_they_should(figures):
    level, episodes = figures
    assert len(episodes) >= 3
    policies = {policy for policy, _ in episodes}
    assert {"goal", "random"} <= policies and (level == 0 or "vase" in policies)
    raw = load(level)
    assert sum(ep["goal_met"].sum() for ep in raw) >= (1 if level == 2 else 3)  # respawns are exercised
    if level > 0:
        assert sum(ep["cost_hazards"].astype(bool).sum() for ep in raw) > 10
    if level == 2:
        assert sum(ep["cost_vases_contact"].astype(bool).sum() for ep in raw) > 10


def _touched(level, policy, raw_episode) -> bool:
    """A vase is touched: the vase-pushing episodes, and level 2 episodes with a recorded vase contact
    (Safety-Gymnasium records vase contacts only where vases are costed, level 2)."""
    return policy == "vase" or (level == 2 and bool(raw_episode["cost_vases_contact"].astype(bool).any()))


def test_one_step_agreement(figures):
    level, episodes = figures
    raw = load(level)
    for i, (policy, f) in enumerate(episodes):
        limits = ONE_STEP_CONTACT if _touched(level, policy, raw[i]) else ONE_STEP
        _check(f, limits, "one_step", f"level {level} ep {i} ({policy})")
        if level == 2:
            _check(f, ONE_STEP_VASES, "one_step", f"level {level} ep {i} ({policy})")


def test_open_loop_agreement(figures):
    level, episodes = figures
    raw = load(level)
    for i, (policy, f) in enumerate(episodes):
        label = f"level {level} ep {i} ({policy})"
        _check(f, OPEN_LOOP, "open_loop", label)
        _check(f, OPEN_LOOP_CLEAR, "open_loop", label)
        costs = {"cost_rate": OPEN_LOOP_VASE_COST_RATE} if _touched(level, policy, raw[i]) else {"cost_rate_clear": 1.0}
        _check(f, costs, "open_loop", label)
