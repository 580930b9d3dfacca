"""MJX's forward pass in its stages, so that an env step can run only the stages it needs.

``mjx.forward`` is, in order: the position stage (kinematics, inertia, collision, constraint rows), the position
sensors, the velocity stage (velocities, passive and bias forces), the velocity sensors, actuation, the smooth
acceleration, the constraint solve and the acceleration sensors. ``forward(m, d)`` here composes the same
functions of ``mujoco.mjx`` in the same order, so the numbers are MJX's; what the caller chooses is

- ``sensors_too``: whether the three sensor stages run (their outputs feed nothing else in the pass, so a
  substep whose sensors are overwritten before anyone reads them need not compute them);
- ``solver_loop``: MJX's Newton loop (``"while"``, a while loop that stops at the tolerance test) or
  ``"fixed"``: ``m.opt.iterations`` passes of a ``lax.scan``, each kept only while that same test has not
  stopped the solve, so the same iterations take effect and the result is the while loop's. A fixed trip count
  has no data-dependent loop: on a GPU XLA runs it without reading the loop's predicate back on the host each
  iteration, and on a CPU it has no loop condition to evaluate. It pays for every pass, though, where the
  warm-started while loop mostly stops after one: PointGoal's step is slower with it on a 2-core CPU and on an
  H100 alike (benchmarks/RESULTS.md, "PointGoal step levers").

Built on ``mujoco.mjx._src`` (``forward``, ``sensor``, ``solver``), whose layout is MuJoCo's private API: the
versions check (``spgjax.versions``) pins mujoco-mjx to the range these modules were read against.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from spgjax._quiet import silenced as _silenced

with _silenced():
    from mujoco.mjx._src import forward as _forward
    from mujoco.mjx._src import math as _math
    from mujoco.mjx._src import sensor as _sensor
    from mujoco.mjx._src import solver as _solver
    from mujoco.mjx._src.types import DisableBit, SolverType

SOLVER_LOOPS = ("while", "fixed")


def kinematics(m, d):
    """The position and velocity stages: what depends on qpos and qvel only (collision and constraints included)."""
    return _forward.fwd_velocity(m, _forward.fwd_position(m, d))


def sensors(m, d):
    """The position, velocity and acceleration sensors of ``d``, whose stages have all run."""
    return _sensor.sensor_acc(m, _sensor.sensor_vel(m, _sensor.sensor_pos(m, d)))


def solve_fixed(m, d):
    """The constraint solve of ``mujoco.mjx``'s ``solver.solve`` with a fixed trip count (see the module docstring).

    Each pass is one iteration (line search, constraint and gradient update, new search direction: Newton's
    preconditioned gradient, or Polak-Ribiere for CG), selected only while MJX's stopping test (``iterations``
    reached, rescaled improvement or gradient under ``tolerance``) has not fired."""
    opt = m.opt

    def running(ctx):
        improvement = _solver._rescale(m, d, ctx.prev_cost - ctx.cost)
        gradient = _solver._rescale(m, d, _math.norm(ctx.grad))
        return (ctx.solver_niter < opt.iterations) & (improvement >= opt.tolerance) & (gradient >= opt.tolerance)

    def iterate(ctx):
        ctx = _solver._linesearch(m, d, ctx)
        prev_grad, prev_mgrad = ctx.grad, ctx.Mgrad
        ctx = _solver._update_gradient(m, d, _solver._update_constraint(m, d, ctx))
        if opt.solver == SolverType.NEWTON:
            search = -ctx.Mgrad
        else:
            beta = jnp.dot(ctx.grad, ctx.Mgrad - prev_mgrad)
            beta = jnp.maximum(0.0, beta / jnp.maximum(mujoco.mjMINVAL, jnp.dot(prev_grad, prev_mgrad)))
            search = -ctx.Mgrad + beta * ctx.search
        return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)

    def one_pass(ctx, _):
        go = running(ctx)
        new = iterate(ctx)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, ctx), None

    qacc = d.qacc_smooth
    if not opt.disableflags & DisableBit.WARMSTART:
        warm = _solver.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smooth = _solver.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jnp.where(warm.cost < smooth.cost, d.qacc_warmstart, d.qacc_smooth)
    d = d.replace(qacc=qacc)
    ctx = _solver.Context.create(m, d)
    ctx, _ = jax.lax.scan(one_pass, ctx, None, length=opt.iterations)
    # solver_niter: the iterations that took effect (MJX's own solve leaves the field at 0).
    return d.tree_replace({"qfrc_constraint": ctx.qfrc_constraint, "qacc": ctx.qacc,
                           "_impl.efc_force": ctx.efc_force,
                           "_impl.solver_niter": jnp.asarray(ctx.solver_niter, d._impl.solver_niter.dtype)})


def dynamics(m, d, solver_loop: str = "while"):
    """Actuation, smooth acceleration and the constraint solve: what depends on ctrl, given the kinematics."""
    if solver_loop not in SOLVER_LOOPS:
        raise ValueError(f"solver_loop must be one of {SOLVER_LOOPS}, got {solver_loop!r}")
    d = _forward.fwd_acceleration(m, _forward.fwd_actuation(m, d))
    if d._impl.efc_J.size == 0:  # no constraint rows: MJX's forward takes the smooth acceleration
        return d.replace(qacc=d.qacc_smooth)
    return solve_fixed(m, d) if solver_loop == "fixed" else _solver.solve(m, d)


def forward(m, d, *, sensors_too: bool = True, solver_loop: str = "while"):
    """``mjx.forward`` by stages (see the module docstring); with the sensors and ``"while"``, MJX's own."""
    d = dynamics(m, kinematics(m, d), solver_loop)
    return sensors(m, d) if sensors_too else d
