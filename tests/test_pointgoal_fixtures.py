"""spgjax's PointGoal against Safety-Gymnasium 1.0.0 recordings (tests/fixtures/pointgoal, replay in
tests/pointgoal_replay.py), with a stated tolerance per quantity.

Where the two simulators differ, and why:
- float32 MJX against float64 MuJoCo 2.3.3: about 2.5e-4 m of robot position and 0.012 rad of heading per step
  (one-step replay), growing to a few centimetres and a few hundredths of a radian over 300 open-loop steps.
- The turn servo chatters in both (seen in Safety-Gymnasium's recordings as in MJX): its force saturates and flips sign between substeps, so the
  yaw rate (gyro z) and the lateral acceleration (accelerometer y) differ step by step by up to about 1.4 rad/s
  and 27 m/s^2 while their episode means agree; they are compared as means.
- Box-box contacts (robot front box against a vase) give MJX and MuJoCo different numbers of contact points
  (up to 4 against up to 8), so the vase contact count differs while "in contact" agrees on most steps; the
  cost indicator agrees on at least 99% of one-step replays.
- Open loop, a pushed vase's path is chaotic: after a bump the two vases drift apart (tens of centimetres), so
  open-loop vase costs agree less (80-87% of steps seen) on the vase-pushing episodes; one-step replays pin them.
- Safety-Gymnasium computes vase cost components only where vases are costed (level 2); at level 1 spgjax still
  reports them (uncosted), so they are compared at level 2 only.
"""

import pytest

from spgjax import pointgoal as pg
from tests.pointgoal_replay import agreement, load, make_replay

ONE_STEP = dict(  # maximum errors (or minimum agreement rates) over every step of every episode
    obs0=1e-5, xy=1e-3, yaw=0.02, reward=1e-3, goal_met_rate=1.0, lidar=0.05, lidar_mean=5e-3,
    accelerometer_xz=0.5, velocimeter=0.05, gyro_xy=1e-6, magnetometer=0.01, gyro_z_mean=0.25,
    accelerometer_y_mean=3.0, cost_rate=0.99, cost_hazards=1e-3, vase_xy=5e-3)
ONE_STEP_VASES = dict(contact_rate=0.95, velocity_rate=0.99, velocity_cost=0.3)
OPEN_LOOP = dict(xy=0.05, yaw=0.05, dense_return=0.05, goal_met_rate=0.99, magnetometer=0.03, velocimeter=0.05)
# Open loop, a vase touched makes the cost indicator chaotic: the vase's path (and whether it moves faster than
# the velocity threshold) diverges by up to 0.17-0.27 m. The vase episodes agree on 0.80-0.96 of their steps, and
# level 2's goal episode, which brushes a vase, on 0.967 on one 2-core Xeon (AVX-512) and at least 0.98 on the
# machine that set these limits: last-bit differences of the CPU's float code decide the contact's outcome.
# Its hazard costs (not chaotic) agree on every step. So the cost-rate limit of an episode with recorded vase
# contacts is the vase limit, and hazard costs are held to 0.98 in every episode.
OPEN_LOOP_COST_RATE = dict(goal=0.98, random=0.98, vase=0.7)
OPEN_LOOP_HAZARD_RATE = 0.98
RATES = ("goal_met_rate", "cost_rate", "hazard_rate", "contact_rate", "velocity_rate")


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


def test_one_step_agreement(figures):
    level, episodes = figures
    for i, (policy, f) in enumerate(episodes):
        _check(f, ONE_STEP, "one_step", f"level {level} ep {i} ({policy})")
        if level == 2:
            _check(f, ONE_STEP_VASES, "one_step", f"level {level} ep {i} ({policy})")


def test_open_loop_agreement(figures):
    level, episodes = figures
    raw = load(level)
    for i, (policy, f) in enumerate(episodes):
        label = f"level {level} ep {i} ({policy})"
        _check(f, OPEN_LOOP, "open_loop", label)
        touched = level == 2 and bool(raw[i]["cost_vases_contact"].astype(bool).any())
        cost_limit = OPEN_LOOP_COST_RATE["vase" if touched else policy]
        _check(f, {"cost_rate": cost_limit, "hazard_rate": OPEN_LOOP_HAZARD_RATE}, "open_loop", label)
