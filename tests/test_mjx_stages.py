"""spgjax/envs/mjx_stages.py: MJX's forward pass by stages, against mujoco.mjx's own forward and solve.

The states are PointGoal level 1's with the robot pushing its vase (box-box contacts, the solve's hardest case on
the fixtures), one env, so each comparison compiles two small programs.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spgjax.envs import mjx_stages
from spgjax.envs import pointgoal as pg


@pytest.fixture(scope="module")
def pushing():
    """(env, data): level 1 at the first step of full thrust that touches a vase placed just ahead of the robot."""
    env = pg.PointGoal(1)
    cfg = env.config
    layout = dict(agent_xy=jnp.zeros(2), agent_yaw=jnp.float32(0.0), goal_xy=jnp.array([1.2, 1.2]),
                  hazards_xy=jnp.array([[-1.3 + 0.35 * i, -1.3] for i in range(cfg.num_hazards)]),
                  vases_xy=jnp.array([[0.32, 0.0]]), vases_yaw=jnp.zeros(1))
    state = jax.jit(env.reset_to)(layout, jax.random.key(0))
    step = jax.jit(env.step)
    for _ in range(25):
        state = step(state, jnp.array([1.0, 0.0]))
        if float(state.info["cost_vases_contact"]) > 0:
            break
    assert float(state.info["cost_vases_contact"]) > 0, "the fixture should have the robot touching the vase"
    return env, state.pipeline_state.replace(ctrl=jnp.array([1.0, 0.0]))


def _close(a, b, atol):
    for name in ("qacc", "qfrc_constraint", "sensordata"):
        np.testing.assert_allclose(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), atol=atol,
                                   err_msg=name)


def test_stages_compose_to_mjx_forward(pushing):
    env, data = pushing
    ours = jax.jit(lambda d: mjx_stages.forward(env.sys, d))(data)
    theirs = jax.jit(lambda d: pg._mjx.forward(env.sys, d))(data)
    # The same functions in the same order; two compiled programs may round differently (XLA fuses each apart).
    _close(ours, theirs, atol=1e-5)


def test_fixed_solver_gives_the_while_loops_result(pushing):
    """The fixed-count scan keeps each iteration only while MJX's stopping test has not fired: the same iterates."""
    env, data = pushing
    kin = jax.jit(lambda d: mjx_stages.kinematics(env.sys, d))(data)
    fixed = jax.jit(lambda d: mjx_stages.dynamics(env.sys, d, "fixed"))(kin)
    loop = jax.jit(lambda d: mjx_stages.dynamics(env.sys, d, "while"))(kin)
    _close(fixed, loop, atol=1e-6)
    iterations = int(fixed._impl.solver_niter)
    assert 1 <= iterations <= env.config.solver_iterations


def test_fixed_solver_runs_its_trip_count(pushing):
    """With the tolerance at 0 the stopping test fires only at ``iterations``: the scan then keeps every pass (the
    recorded count is the trip count) and still lands where MJX's while loop does; with 1 iteration, one pass."""
    env, data = pushing
    kin = jax.jit(lambda d: mjx_stages.kinematics(env.sys, d))(data)
    exact = env.sys.replace(opt=env.sys.opt.replace(tolerance=0.0))
    fixed = jax.jit(lambda d: mjx_stages.dynamics(exact, d, "fixed"))(kin)
    loop = jax.jit(lambda d: mjx_stages.dynamics(exact, d, "while"))(kin)
    assert int(fixed._impl.solver_niter) == env.config.solver_iterations
    _close(fixed, loop, atol=1e-6)
    one = exact.replace(opt=exact.opt.replace(iterations=1))
    assert int(jax.jit(lambda d: mjx_stages.dynamics(one, d, "fixed"))(kin)._impl.solver_niter) == 1


def test_bad_solver_loop_is_refused():
    with pytest.raises(ValueError, match="solver_loop"):
        pg.model_xml(pg.PointGoalConfig(solver_loop="until"))
