"""Gymnasium's MuJoCo v5 locomotion tasks on MJX: ``hopper-v5``, ``walker2d-v5``, ``halfcheetah-v5``, ``ant-v5``.

Brax's envs of the same names (``brax.envs.get_environment("hopper", backend="mjx")``) are not Gymnasium's: their
XML files differ (Euler where Gymnasium integrates with RK4, 4 solver iterations where Gymnasium has MuJoCo's
100, fewer colliding geoms, walker2d's right foot friction of v4, ant's foot spheres and starting pose) and so do
some terms (the healthy reward on the terminal step, ant's contact cost and observation).
experiments/results/issue44-physics-check/README.md tabulates every difference. The envs here compute what
Gymnasium 1.x's ``Hopper-v5``, ``Walker2d-v5``, ``HalfCheetah-v5`` and ``Ant-v5`` compute with their default
arguments, stepping MuJoCo's model with MJX:

- the model is Gymnasium's own XML file, read from the installed ``gymnasium`` package when an env is built
  (``gymnasium_xml``), with every option it sets unchanged (timestep; RK4 or Euler; the Newton solver's 100
  iterations, 50 line-search steps and tolerance 1e-8, MuJoCo's defaults);
- ``frame_skip`` MuJoCo steps per action (4, 4, 5, 5), the action written to ``ctrl`` unclipped (MuJoCo clamps
  it to the actuators' ``ctrlrange``; the control cost is of the action as given, as Gymnasium's);
- the observation, reward terms and weights, healthy ranges (strict, or inclusive for ant, as Gymnasium's),
  ``terminate_when_unhealthy`` and reset noise (uniform on qpos; uniform, or Gaussian for halfcheetah and ant,
  on qvel) of Gymnasium v5, with its keyword arguments and defaults;
- ``state.metrics`` holds Gymnasium's step ``info``: the reward terms (``reward_forward``, ``reward_ctrl``,
  ``reward_survive``, ant's ``reward_contact``) and the positions and velocities (``x_position``,
  ``x_velocity``, ...). After a reset the reward terms and velocities are 0 and the positions are those of
  Gymnasium's reset ``info``.

tests/test_mujoco_v5.py replays Gymnasium's transitions and states the agreement per quantity (float32 MJX against
float64 MuJoCo). Where MJX (mujoco-mjx 3.17) computes differently from MuJoCo's C library, and what is done here,
each also commented where it is made:

- float32 (MJX's arrays, with JAX's default precision) against Gymnasium's float64. Kept.
- MJX's plane-capsule collider turns the contact frame of a capsule steeper than 60 degrees to the world's y
  axis, where MuJoCo aligns it with the capsule's axis at any angle; under the pyramidal friction cone the frame
  changes the contact forces. The frames are set as MuJoCo's here (``forward``, which runs mjx.forward's stages).
- A capsule-capsule pair gives MJX one contact where MuJoCo gives two for near-parallel capsules. Kept: only the
  hopper's body geoms collide with each other (torso, leg and foot; condim 1, frictionless), which happens when
  it folds up, past the healthy ranges that end its episodes; the other models collide their bodies with the
  floor only.
- MuJoCo's ``mj_step`` resets the simulation to ``qpos0`` (with a warning) when a position, velocity or
  acceleration is not finite or exceeds 1e10; MJX keeps stepping the non-finite state. Kept: it arises only
  after the simulation diverges; ant's healthy test (a finite state) and the hopper's and walker's ranges then
  end the episode, halfcheetah's runs to the time limit.

Two departures of the program, not of what it computes: RK4 runs as one scan over its stages (``rk4_step``: the
arithmetic of MuJoCo's mj_RungeKutta and MJX's rungekutta4, with one forward pass to compile instead of four),
and a reset (Gymnasium's set_state) runs MuJoCo's kinematics, not a whole forward pass (``_state_at``).

Episodes last 1000 steps in Gymnasium (``max_episode_steps``), which is spgjax's default ``--episode-length``.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from spgjax._quiet import silenced as _silenced
from spgjax.config import ConfigError


def _import_brax_env():
    with _silenced():
        from brax.envs.base import Env, State
        from mujoco import mjx
    return Env, State, mjx


_BraxEnv, _BraxState, _mjx = _import_brax_env()

GYM_INSTALL = "pip install -e '.[gym]'"


def gymnasium_xml(file_name: str, env_name: str = "this env") -> str:
    """The path of ``file_name`` among the installed Gymnasium's MuJoCo models (gymnasium/envs/mujoco/assets).

    The package is located, not imported (its MuJoCo module would import its renderer too). A ConfigError, one
    line naming the install command, where gymnasium or the model is missing."""
    spec = importlib.util.find_spec("gymnasium")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(f"{env_name} is built from Gymnasium's MuJoCo model {file_name}, and gymnasium is not "
                          f"installed; {GYM_INSTALL}")
    path = os.path.join(next(iter(spec.submodule_search_locations)), "envs", "mujoco", "assets", file_name)
    if not os.path.isfile(path):
        version = importlib.metadata.version("gymnasium")
        raise ConfigError(f"{env_name} is built from Gymnasium's MuJoCo model {file_name}, which gymnasium {version} "
                          f"lacks (the v5 models came with Gymnasium 1.0); {GYM_INSTALL}")
    return path


class MujocoV5Env(_BraxEnv):
    """One Gymnasium v5 MuJoCo task on MJX (the brax ``Env`` interface). Subclasses set the task's class
    attributes and its ``_rewards``; the keyword arguments are Gymnasium's, with its defaults in each subclass."""

    name: str = ""  # spgjax's name (spgjax.config.GYMNASIUM_MJX_ENVS)
    xml_file: str = ""  # Gymnasium's model file
    gymnasium_id: str = ""  # the Gymnasium env this one matches
    skipped_positions: int = 1  # leading qpos entries left out of the observation (x; ant: x and y)
    velocity_noise: str = "uniform"  # reset noise on qvel: "uniform" in [-scale, scale] or "normal" (scale * N(0, 1))
    velocity_clip: float | None = None  # the observation's qvel clipped to [-clip, clip] (hopper, walker2d: 10)
    computes_contact_forces: bool = False  # after the step, MuJoCo's rne_postconstraint fills cfrc_ext (ant)

    def __init__(self, frame_skip: int, reset_noise_scale: float, exclude_current_positions_from_observation: bool,
                 backend: str = "mjx", solver_iterations: int | None = None, solver_ls_iterations: int | None = None):
        """``solver_iterations``, ``solver_ls_iterations``: caps on the Newton solver's iterations and line-search
        steps in place of the XML's (MuJoCo's defaults, 100 and 50). A departure from Gymnasium, off by default
        (None), for speed under vmap: there every lane runs to the slowest lane's iteration count, and every
        line-search step is computed (MJX's line search is a scan of conditionals, which vmap makes selects)."""
        import mujoco

        if backend not in ("mjx", "auto"):
            raise ValueError(f"{type(self).__name__} runs on MJX only, not backend {backend!r}")
        self.frame_skip = int(frame_skip)
        self.reset_noise_scale = float(reset_noise_scale)
        self.exclude_positions = bool(exclude_current_positions_from_observation)
        path = gymnasium_xml(self.xml_file, self.name)
        with _silenced():  # MuJoCo's compiler warns of halfcheetah's settotalmass at the C level
            self.mj_model = mujoco.MjModel.from_xml_path(path)
            if solver_iterations is not None:
                self.mj_model.opt.iterations = int(solver_iterations)
            if solver_ls_iterations is not None:
                self.mj_model.opt.ls_iterations = int(solver_ls_iterations)
            self.sys = _mjx.put_model(self.mj_model)
            self._data0 = _mjx.make_data(self.sys)
        # Gymnasium's init_qpos and init_qvel: the state of a fresh MjData, qpos0 and zeros. (Ant's XML also has a
        # custom numeric "init_qpos", the pose Brax starts from; Gymnasium does not read it.)
        self._init_qpos = np.asarray(self.mj_model.qpos0, np.float32)
        self._init_qvel = np.zeros(self.mj_model.nv, np.float32)
        self._first_position = self.skipped_positions if self.exclude_positions else 0
        integrator = self.mj_model.opt.integrator
        if integrator not in (mujoco.mjtIntegrator.mjINT_RK4, mujoco.mjtIntegrator.mjINT_EULER):
            raise ValueError(f"{self.xml_file}: integrator {integrator} is neither RK4 nor Euler")
        self._rk4 = integrator == mujoco.mjtIntegrator.mjINT_RK4
        # The RK4 tableau per stage: a (X_i = X0 + h a (v, qacc) of the stage before), b (the final weights) and
        # the stage's time as a fraction of h.
        self._rk4_tableau = (np.array([0.0, 0.5, 0.5, 1.0], np.float32),
                             np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6], np.float32),
                             np.array([0.0, 0.5, 0.5, 1.0], np.float32))
        # Plane-capsule pairs collide in every model here; their contact frames are set as MuJoCo's (``forward``).
        self._plane, self._capsule = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)
        types = set(self.mj_model.geom_type[(self.mj_model.geom_contype | self.mj_model.geom_conaffinity) > 0])
        self._has_plane_capsule = {self._plane, self._capsule} <= types
        if self.mj_model.nsensor:
            raise ValueError(f"{self.xml_file}: sensors are not computed here (``forward`` skips MJX's sensor stages)")
        # (type, qpos address, qvel address) of each joint. The four models have free, hinge and slide joints and
        # no actuator with activation state (which the RK4 here would have to carry).
        self._joints = [(int(kind), int(q), int(v)) for kind, q, v in
                        zip(self.mj_model.jnt_type, self.mj_model.jnt_qposadr, self.mj_model.jnt_dofadr)]
        if any(kind == mujoco.mjtJoint.mjJNT_BALL for kind, _, _ in self._joints) or self.mj_model.na:
            raise ValueError(f"{self.xml_file}: ball joints and actuator activations are not supported here")

    # brax.envs.Env interface ------------------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        size = self.mj_model.nq - self._first_position + self.mj_model.nv
        return size + (6 * (self.mj_model.nbody - 1) if self._observes_contact_forces() else 0)

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        """Seconds per env step, Gymnasium's ``dt``: the model's timestep x frame_skip."""
        return float(self.mj_model.opt.timestep) * self.frame_skip

    def reset(self, rng: jax.Array):
        """Gymnasium's ``reset_model``: init_qpos + U(-s, s) and init_qvel + U(-s, s) (hopper, walker2d) or
        init_qvel + s N(0, 1) (halfcheetah, ant), s = reset_noise_scale, from a fresh data (mj_resetData)."""
        position_key, velocity_key = jax.random.split(rng)
        scale = self.reset_noise_scale
        qpos = self._init_qpos + jax.random.uniform(position_key, self._init_qpos.shape, jnp.float32, -scale, scale)
        if self.velocity_noise == "normal":
            noise = scale * jax.random.normal(velocity_key, self._init_qvel.shape, jnp.float32)
        else:
            noise = jax.random.uniform(velocity_key, self._init_qvel.shape, jnp.float32, -scale, scale)
        return self._state_at(self._data0.replace(qpos=qpos, qvel=self._init_qvel + noise))

    def step(self, state, action: jax.Array):
        """``frame_skip`` MuJoCo steps with ``ctrl = action``, then Gymnasium's observation, reward and termination."""
        before = state.pipeline_state
        action = jnp.asarray(action, jnp.float32)
        after = self.physics_step(before, action)
        contact_forces = self._contact_forces(after)
        reward, healthy, metrics = self._rewards(before, after, action, contact_forces)
        done = jnp.where(self._terminates(healthy), 1.0, 0.0).astype(jnp.float32)
        return state.replace(pipeline_state=after, obs=self.observe(after, contact_forces),
                             reward=reward.astype(jnp.float32), done=done, metrics=metrics)

    # Pieces, public for tests -------------------------------------------------------------------------------------
    def physics_step(self, data, action: jax.Array):
        """Gymnasium's ``do_simulation``: ``mj_step`` ``frame_skip`` times with the control held, then (ant) MuJoCo's
        ``mj_rnePostConstraint`` for ``cfrc_ext``.

        Each step is mj_step's order: a forward pass, then the model's integrator, RK4 for hopper, walker2d and ant
        (``rk4_step``), Euler for halfcheetah (``euler_step``). Either way the compiled step holds one forward pass
        (and so one constraint solver), in a scan."""
        data = data.replace(ctrl=action)
        substep = self.rk4_step if self._rk4 else self.euler_step
        data, _ = jax.lax.scan(lambda d, _: (substep(d), None), data, None, length=self.frame_skip)
        if self.computes_contact_forces:
            data = _mjx.rne_postconstraint(self.sys, data)
        return data

    def forward(self, data):
        """MuJoCo's mj_forward: ``mjx.forward``'s stages, with MuJoCo's contact frames for plane-capsule contacts.

        MJX 3.17's plane-capsule collider aligns the contact frame with the capsule's axis projected on the plane
        only while the capsule is within 60 degrees of the plane; a steeper capsule gets the frame of the world's y
        axis. MuJoCo aligns it with the projected axis at any angle (mju_makeFrame, degenerate only for an exactly
        vertical capsule). Under the pyramidal friction cone of these models the frame turns the friction
        pyramid, so the contact forces differ: ant's ankles meet the floor steeper than that (one substep from a
        recorded Ant-v5 state gave 0.16 m/s of velocity against MuJoCo). So the forward pass is run stage by stage,
        as mjx.forward runs it (fwd_position, fwd_velocity, fwd_actuation, fwd_acceleration, the solver; these
        models have no sensors), with the frames set as MuJoCo's between the collision and the constraints. For
        hopper, walker2d and halfcheetah, which move in the x-z plane, both frames give the same pyramid (edges
        along x and y), so it changes only their rounding."""
        m = self.sys
        d = _mjx.kinematics(m, data)
        d = _mjx.com_pos(m, d)
        d = _mjx.camlight(m, d)
        d = _mjx.tendon(m, d)
        d = _mjx.crb(m, d)
        d = _mjx.tendon_armature(m, d)
        d = _mjx.factor_m(m, d)
        d = _mjx.collision(m, d)
        d = self._mujoco_contact_frames(d)
        d = _mjx.make_constraint(m, d)
        d = _mjx.transmission(m, d)
        d = _mjx.fwd_velocity(m, d)
        d = _mjx.fwd_actuation(m, d)
        d = _mjx.fwd_acceleration(m, d)
        return _mjx.solve(m, d)

    def _mujoco_contact_frames(self, data):
        """The frames of the plane-capsule contacts as MuJoCo makes them: (n, b, n x b), b the capsule's axis
        minus its normal component, normalised (the x axis where that vanishes)."""
        if not self._has_plane_capsule:
            return data
        contact = data._impl.contact  # MJX keeps contacts in data._impl (its own deprecation notice says so)
        kinds = jnp.asarray(self.mj_model.geom_type)[contact.geom]  # MJX puts the plane first in a plane-capsule pair
        plane_capsule = (kinds[:, 0] == self._plane) & (kinds[:, 1] == self._capsule)
        normal = contact.frame[:, 0]
        axis = data.geom_xmat[contact.geom[:, 1]][:, :, 2]
        tangent = axis - normal * jnp.sum(normal * axis, axis=-1, keepdims=True)
        norm = jnp.linalg.norm(tangent, axis=-1, keepdims=True)
        degenerate = norm < _MUJOCO_MINVAL
        tangent = jnp.where(degenerate, jnp.array([1.0, 0.0, 0.0], tangent.dtype),
                            tangent / jnp.where(degenerate, 1.0, norm))
        frame = jnp.stack([normal, tangent, jnp.cross(normal, tangent)], axis=1)
        frame = jnp.where(plane_capsule[:, None, None], frame, contact.frame)
        return data.tree_replace({"_impl.contact": contact.replace(frame=frame)})

    def euler_step(self, data):
        """One ``mj_step`` with MuJoCo's Euler integrator (halfcheetah): ``forward``, then ``mjx.euler`` (implicit in
        the joint damping, as MuJoCo's)."""
        return _mjx.euler(self.sys, self.forward(data))

    def rk4_step(self, data):
        """One ``mj_step`` with MuJoCo's RK4 integrator: the four stages' forward passes as one scan.

        MuJoCo's mj_RungeKutta computes, from the state X0 = (qpos0, qvel0) and its forward pass, stages i = 1, 2,
        3 at X_i = X0 + h a_i (v_{i-1}, qacc_{i-1}), a = (1/2, 1/2, 1), each with a forward pass, then advances X0
        by h sum_i b_i (v_i, qacc_i), b = (1/6, 1/3, 1/3, 1/6), with the last stage's qacc as the next warm start.
        MuJoCo 4.0 added a Runge-Kutta-Munthe-Kaas correction for rotations (``_rotation_rates``): a stage's
        angular velocity of a free joint enters the later stages and the final sum as the rate of its rotation
        vector, not as it is (the forward pass still sees it as it is). ``mjx.rungekutta4`` (MJX 3.17, which
        mjx.step calls) predates it, and MuJoCo before 4.0 has none: the correction is made here where the
        installed MuJoCo makes it (``MUJOCO_4_RK4``; MuJoCo 4.0.1 gave tests/test_mujoco_v5.py's figures). It
        changes only ant, the one free joint of the four models: one substep from a recorded Ant-v5 state moved
        0.0095 rad/s of velocity without it.

        The same arithmetic as MuJoCo's; what differs is the program: mjx.step traces the forward pass four times
        (mj_step's own and three unrolled stages), which made a hopper step take 26 s to compile on the 2-core
        CPU where this one scan of four takes about half of that. The data left after the step hold the derived
        fields (xpos, contacts, constraint forces) of the last stage, as MuJoCo's do, with the advanced qpos and
        qvel."""
        h = self.sys.opt.timestep
        qpos0, qvel0, time0 = data.qpos, data.qvel, data.time

        def stage(carry, coefficients):
            d, velocity_sum, acceleration_sum, velocity, acceleration = carry
            a, b, c = coefficients
            # Stage 0 is X0 itself (integrating a zero velocity would normalise a free joint's quaternion).
            step_velocity = a * velocity
            qpos = jnp.where(a > 0, self._integrate_positions(qpos0, step_velocity, h), qpos0)
            qvel = qvel0 + a * acceleration * h
            d = self.forward(d.replace(qpos=qpos, qvel=qvel, time=time0 + c * h))
            if MUJOCO_4_RK4:  # identity at stage 0, whose rotation vector is 0
                qvel = self._rotation_rates(qvel, h * step_velocity)
            return (d, velocity_sum + b * qvel, acceleration_sum + b * d.qacc, qvel, d.qacc), None

        zeros = jnp.zeros_like(qvel0)
        (data, velocity_sum, acceleration_sum, _, _), _ = jax.lax.scan(
            stage, (data, zeros, zeros, zeros, zeros), self._rk4_tableau)
        # The next warm start is the last stage's qacc; MuJoCo 4.0 then leaves qacc as the weighted acceleration the
        # step advanced by (before 4.0, the last stage's). Of the outputs here only rne_postconstraint's cacc reads
        # qacc, and no output reads cacc.
        return data.replace(qpos=self._integrate_positions(qpos0, velocity_sum, h),
                            qvel=qvel0 + h * acceleration_sum, time=time0 + h, qacc_warmstart=data.qacc,
                            qacc=acceleration_sum if MUJOCO_4_RK4 else data.qacc)

    def _rotation_rates(self, qvel: jax.Array, rotation: jax.Array) -> jax.Array:
        """qvel with each free joint's angular velocity w replaced by the rate of its rotation vector r (the
        stage's rotation, ``rotation`` at the same dofs): dexp^-1_{-r}(w) = w + r x w / 2 + c(|r|^2) r x (r x w),
        c(t^2) = (1 - (t/2) / tan(t/2)) / t^2, r first reduced to an angle in (-pi, pi], as MuJoCo 4.0's
        mju_derivExpmap."""
        for kind, _, velocity in self._joints:
            if kind != _FREE_JOINT:
                continue
            dofs = slice(velocity + 3, velocity + 6)
            r, w = rotation[dofs], qvel[dofs]
            angle = jnp.linalg.norm(r)
            wrapped = angle - 2 * jnp.pi * jnp.floor(angle / (2 * jnp.pi) + 0.5)
            r = jnp.where(angle > jnp.pi, r * wrapped / jnp.where(angle > 0, angle, 1.0), r)
            t2 = jnp.dot(r, r)
            # The series of c below t^2 = 1 (its next term is 2e-8 there), the closed form above it.
            series = 1 / 12 + t2 * (1 / 720 + t2 * (1 / 30240 + t2 / 1209600))
            big = jnp.maximum(t2, 1.0)
            half = 0.5 * jnp.sqrt(big)
            closed = (1 - half / jnp.tan(half)) / big
            coefficient = jnp.where(t2 < 1.0, series, closed)
            rate = w + 0.5 * jnp.cross(r, w) + coefficient * jnp.cross(r, jnp.cross(r, w))
            qvel = qvel.at[dofs].set(rate)
        return qvel

    def _integrate_positions(self, qpos: jax.Array, qvel: jax.Array, h) -> jax.Array:
        """MuJoCo's mj_integratePos: qpos advanced by h qvel, a free joint's quaternion by its angular velocity
        (in the body frame) and normalised."""
        parts = []
        for kind, position, velocity in self._joints:
            if kind == _FREE_JOINT:
                parts += [qpos[position:position + 3] + h * qvel[velocity:velocity + 3],
                          _quaternion_integrate(qpos[position + 3:position + 7], qvel[velocity + 3:velocity + 6], h)]
            else:  # hinge or slide
                parts.append(qpos[position:position + 1] + h * qvel[velocity:velocity + 1])
        return jnp.concatenate(parts)

    def observe(self, data, contact_forces: jax.Array) -> jax.Array:
        """Gymnasium's ``_get_obs``: qpos without the skipped entries, qvel (clipped where Gymnasium clips), and
        (ant) the clipped contact forces of every body but the world."""
        velocity = data.qvel
        if self.velocity_clip is not None:
            velocity = jnp.clip(velocity, -self.velocity_clip, self.velocity_clip)
        parts = [data.qpos[self._first_position:], velocity]
        if self._observes_contact_forces():
            parts.append(contact_forces[1:].reshape(-1))
        return jnp.concatenate(parts).astype(jnp.float32)

    def set_state(self, qpos: jax.Array, qvel: jax.Array, data=None):
        """The state of Gymnasium's ``set_state(qpos, qvel)`` (see ``_state_at``). ``data``: the data to write them
        into (by default a fresh one, whose solver warm start is 0; MuJoCo's set_state keeps the data's own)."""
        data = self._data0 if data is None else data
        return self._state_at(data.replace(qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32)))

    def _state_at(self, data):
        """The brax State at ``data``'s coordinates, with a reset's metrics and observation.

        Gymnasium's set_state runs mj_forward; here only its kinematics pass runs (body positions and frames). What
        the env computes reads nothing else of a forward pass at the set state: the observation is of qpos and qvel,
        mj_step begins with its own forward pass, and the one derived field read before a step is ant's torso xpos
        (the forward reward), which kinematics sets. A full forward pass here would be a second copy of the
        constraint solver in every compiled program that resets (about 15 s more compilation per program on the
        2-core CPU); so the data's other derived fields (contacts, forces, accelerations) stay as they were until
        the first step."""
        coordinates = data.qpos
        # MJX's kinematics also writes a free joint's quaternion back into qpos normalised; MuJoCo's leaves qpos as
        # it was set (Gymnasium's reset observation holds ant's noisy quaternion unnormalised), so qpos is put back.
        data = _mjx.kinematics(self.sys, data).replace(qpos=coordinates)
        # Gymnasium's reset observation reads cfrc_ext as mj_resetData left it, zeros: mj_forward does not compute
        # it (rne_postconstraint runs only after a step). The same zeros here.
        contact_forces = jnp.zeros((self.mj_model.nbody, 6), jnp.float32)
        # The metrics of a step that went nowhere: the reward terms and velocities 0, the positions those of
        # Gymnasium's reset info.
        _, _, metrics = self._rewards(data, data, jnp.zeros(self.action_size, jnp.float32), contact_forces)
        metrics = {name: jnp.zeros_like(value) if name.startswith("reward_") or name.endswith("_velocity") else value
                   for name, value in metrics.items()}
        zero = jnp.float32(0.0)
        return _BraxState(pipeline_state=data, obs=self.observe(data, contact_forces), reward=zero, done=zero,
                          metrics=metrics, info={})

    # Task hooks -------------------------------------------------------------------------------------------------
    def _observes_contact_forces(self) -> bool:
        return False

    def _contact_forces(self, data) -> jax.Array:
        """[nbody, 6]: the contact forces the reward and observation read (zeros where the task has none)."""
        return jnp.zeros((self.mj_model.nbody, 6), jnp.float32)

    def _terminates(self, healthy: jax.Array) -> jax.Array:
        return jnp.asarray(False)

    def _rewards(self, before, after, action: jax.Array, contact_forces: jax.Array):
        """(reward, healthy, metrics) of the step from MJX data ``before`` to ``after``."""
        raise NotImplementedError

    def _x_velocity(self, before, after) -> jax.Array:
        # Gymnasium: (qpos[0] after - qpos[0] before) / dt, the root's x slide joint.
        return (after.qpos[0] - before.qpos[0]) / self.dt


_FREE_JOINT = 0  # mujoco.mjtJoint.mjJNT_FREE


def _mujoco_major() -> int:
    try:
        return int(importlib.metadata.version("mujoco").split(".")[0])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return 0


# MuJoCo 4.0 changed RK4 (MujocoV5Env.rk4_step): free and ball joints' stage angular velocities are corrected, and
# qacc after the step is the stages' weighted acceleration. Gymnasium steps whichever MuJoCo is installed, so these
# follow it.
MUJOCO_4_RK4 = _mujoco_major() >= 4
_MUJOCO_MINVAL = 1e-15  # mujoco.mjMINVAL: below this norm MuJoCo's mju_normalize3 gives the x axis


def _quaternion_integrate(quat: jax.Array, angular_velocity: jax.Array, h) -> jax.Array:
    """quat (w, x, y, z) turned by h angular_velocity about the body's own axes, normalised (mju_quatIntegrate)."""
    speed = jnp.linalg.norm(angular_velocity)
    safe = jnp.where(speed > 0, speed, 1.0)
    half = 0.5 * h * speed
    turn = jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * angular_velocity / safe])
    w0, x0, y0, z0 = quat[0], quat[1], quat[2], quat[3]
    w1, x1, y1, z1 = turn[0], turn[1], turn[2], turn[3]
    product = jnp.stack([w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1, w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
                         w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1, w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1])
    return product / jnp.linalg.norm(product)


def _control_cost(weight: float, action: jax.Array) -> jax.Array:
    return weight * jnp.sum(jnp.square(action))


def _inside(value: jax.Array, bounds: tuple[float, float]) -> jax.Array:
    """lower < value < upper, strictly, as Gymnasium's hopper and walker2d compare."""
    return (bounds[0] < value) & (value < bounds[1])


class _PlanarWalker(MujocoV5Env):
    """Hopper and Walker2d: forward velocity, a healthy reward while healthy, the control cost; an unhealthy state
    ends the episode."""

    velocity_clip = 10.0

    def __init__(self, frame_skip: int, forward_reward_weight: float, ctrl_cost_weight: float, healthy_reward: float,
                 terminate_when_unhealthy: bool, healthy_z_range: tuple[float, float],
                 healthy_angle_range: tuple[float, float], reset_noise_scale: float,
                 exclude_current_positions_from_observation: bool, backend: str = "mjx", **solver: int | None):
        super().__init__(frame_skip, reset_noise_scale, exclude_current_positions_from_observation, backend, **solver)
        self.forward_reward_weight = float(forward_reward_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.healthy_reward = float(healthy_reward)
        self.terminate_when_unhealthy = bool(terminate_when_unhealthy)
        self.healthy_z_range = tuple(map(float, healthy_z_range))
        self.healthy_angle_range = tuple(map(float, healthy_angle_range))

    def is_healthy(self, data) -> jax.Array:
        """The torso's height (rootz, qpos[1]) and angle (rooty, qpos[2]) inside their ranges."""
        z, angle = data.qpos[1], data.qpos[2]
        return _inside(z, self.healthy_z_range) & _inside(angle, self.healthy_angle_range)

    def _terminates(self, healthy: jax.Array) -> jax.Array:
        return jnp.logical_not(healthy) & self.terminate_when_unhealthy

    def _rewards(self, before, after, action, contact_forces):
        x_velocity = self._x_velocity(before, after)
        healthy = self.is_healthy(after)
        forward = self.forward_reward_weight * x_velocity
        # v5: the healthy reward only while healthy, so 0 on the step that ends the episode (v4 and Brax: always).
        survive = jnp.where(healthy, self.healthy_reward, 0.0)
        ctrl_cost = _control_cost(self.ctrl_cost_weight, action)
        metrics = {"x_position": after.qpos[0], "z_distance_from_origin": after.qpos[1] - self._init_qpos[1],
                   "x_velocity": x_velocity, "reward_forward": forward, "reward_ctrl": -ctrl_cost,
                   "reward_survive": survive}
        return forward + survive - ctrl_cost, healthy, _float32(metrics)


class HopperV5(_PlanarWalker):
    """Gymnasium's ``Hopper-v5`` (hopper.xml): 11 observations, 3 actions, dt 0.008 s."""

    name = "hopper-v5"
    xml_file = "hopper.xml"
    gymnasium_id = "Hopper-v5"

    def __init__(self, frame_skip: int = 4, forward_reward_weight: float = 1.0, ctrl_cost_weight: float = 1e-3,
                 healthy_reward: float = 1.0, terminate_when_unhealthy: bool = True,
                 healthy_state_range: tuple[float, float] = (-100.0, 100.0),
                 healthy_z_range: tuple[float, float] = (0.7, float("inf")),
                 healthy_angle_range: tuple[float, float] = (-0.2, 0.2), reset_noise_scale: float = 5e-3,
                 exclude_current_positions_from_observation: bool = True, backend: str = "mjx",
                 **solver: int | None):
        super().__init__(frame_skip, forward_reward_weight, ctrl_cost_weight, healthy_reward, terminate_when_unhealthy,
                         healthy_z_range, healthy_angle_range, reset_noise_scale,
                         exclude_current_positions_from_observation, backend, **solver)
        self.healthy_state_range = tuple(map(float, healthy_state_range))

    def is_healthy(self, data) -> jax.Array:
        """Walker2d's test and every entry of (qpos, qvel) but x and z inside ``healthy_state_range``."""
        state = jnp.concatenate([data.qpos, data.qvel])[2:]
        return super().is_healthy(data) & jnp.all(_inside(state, self.healthy_state_range))


class Walker2dV5(_PlanarWalker):
    """Gymnasium's ``Walker2d-v5`` (walker2d_v5.xml: both feet of friction 1.9): 17 observations, 6 actions,
    dt 0.008 s."""

    name = "walker2d-v5"
    xml_file = "walker2d_v5.xml"
    gymnasium_id = "Walker2d-v5"

    def __init__(self, frame_skip: int = 4, forward_reward_weight: float = 1.0, ctrl_cost_weight: float = 1e-3,
                 healthy_reward: float = 1.0, terminate_when_unhealthy: bool = True,
                 healthy_z_range: tuple[float, float] = (0.8, 2.0),
                 healthy_angle_range: tuple[float, float] = (-1.0, 1.0), reset_noise_scale: float = 5e-3,
                 exclude_current_positions_from_observation: bool = True, backend: str = "mjx",
                 **solver: int | None):
        super().__init__(frame_skip, forward_reward_weight, ctrl_cost_weight, healthy_reward, terminate_when_unhealthy,
                         healthy_z_range, healthy_angle_range, reset_noise_scale,
                         exclude_current_positions_from_observation, backend, **solver)


class HalfCheetahV5(MujocoV5Env):
    """Gymnasium's ``HalfCheetah-v5`` (half_cheetah.xml, Euler): 17 observations, 6 actions, dt 0.05 s; it never
    terminates."""

    name = "halfcheetah-v5"
    xml_file = "half_cheetah.xml"
    gymnasium_id = "HalfCheetah-v5"
    velocity_noise = "normal"

    def __init__(self, frame_skip: int = 5, forward_reward_weight: float = 1.0, ctrl_cost_weight: float = 0.1,
                 reset_noise_scale: float = 0.1, exclude_current_positions_from_observation: bool = True,
                 backend: str = "mjx", **solver: int | None):
        super().__init__(frame_skip, reset_noise_scale, exclude_current_positions_from_observation, backend, **solver)
        self.forward_reward_weight = float(forward_reward_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)

    def _rewards(self, before, after, action, contact_forces):
        x_velocity = self._x_velocity(before, after)
        forward = self.forward_reward_weight * x_velocity
        ctrl_cost = _control_cost(self.ctrl_cost_weight, action)
        metrics = {"x_position": after.qpos[0], "x_velocity": x_velocity, "reward_forward": forward,
                   "reward_ctrl": -ctrl_cost}
        return forward - ctrl_cost, jnp.asarray(True), _float32(metrics)


class AntV5(MujocoV5Env):
    """Gymnasium's ``Ant-v5`` (ant.xml): 105 observations (13 qpos, 14 qvel, 78 contact forces: 13 bodies x 6),
    8 actions, dt 0.05 s."""

    name = "ant-v5"
    xml_file = "ant.xml"
    gymnasium_id = "Ant-v5"
    skipped_positions = 2
    velocity_noise = "normal"
    computes_contact_forces = True

    def __init__(self, frame_skip: int = 5, forward_reward_weight: float = 1.0, ctrl_cost_weight: float = 0.5,
                 contact_cost_weight: float = 5e-4, healthy_reward: float = 1.0, main_body: int | str = 1,
                 terminate_when_unhealthy: bool = True, healthy_z_range: tuple[float, float] = (0.2, 1.0),
                 contact_force_range: tuple[float, float] = (-1.0, 1.0), reset_noise_scale: float = 0.1,
                 exclude_current_positions_from_observation: bool = True,
                 include_cfrc_ext_in_observation: bool = True, backend: str = "mjx", **solver: int | None):
        super().__init__(frame_skip, reset_noise_scale, exclude_current_positions_from_observation, backend, **solver)
        self.forward_reward_weight = float(forward_reward_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.contact_cost_weight = float(contact_cost_weight)
        self.healthy_reward = float(healthy_reward)
        self.terminate_when_unhealthy = bool(terminate_when_unhealthy)
        self.healthy_z_range = tuple(map(float, healthy_z_range))
        self.contact_force_range = tuple(map(float, contact_force_range))
        self.include_cfrc_ext_in_observation = bool(include_cfrc_ext_in_observation)
        self.main_body = main_body if isinstance(main_body, int) else int(self.mj_model.body(main_body).id)

    def _observes_contact_forces(self) -> bool:
        return self.include_cfrc_ext_in_observation

    def _contact_forces(self, data) -> jax.Array:
        # cfrc_ext as rne_postconstraint left it (MJX keeps it in data._impl, where MJX's own deprecation notice
        # points), clipped to contact_force_range; the world body's row is 0, as in MuJoCo.
        low, high = self.contact_force_range
        return jnp.clip(data._impl.cfrc_ext, low, high)

    def is_healthy(self, data) -> jax.Array:
        """Every coordinate finite and the torso's height qpos[2] in ``healthy_z_range``, bounds included."""
        state = jnp.concatenate([data.qpos, data.qvel])
        low, high = self.healthy_z_range
        return jnp.all(jnp.isfinite(state)) & (low <= data.qpos[2]) & (data.qpos[2] <= high)

    def _terminates(self, healthy: jax.Array) -> jax.Array:
        return jnp.logical_not(healthy) & self.terminate_when_unhealthy

    def _rewards(self, before, after, action, contact_forces):
        # Gymnasium reads the main body's xpos here, not qpos: after mj_step with RK4 that is the position of the
        # integrator's last stage (about one substep before the final qpos), and MJX's data holds the same.
        xy_velocity = (after.xpos[self.main_body, :2] - before.xpos[self.main_body, :2]) / self.dt
        healthy = self.is_healthy(after)
        forward = self.forward_reward_weight * xy_velocity[0]
        survive = jnp.where(healthy, self.healthy_reward, 0.0)  # v5: only while healthy
        ctrl_cost = _control_cost(self.ctrl_cost_weight, action)
        # Over every body, the world's (always 0) included, as Gymnasium sums.
        contact_cost = self.contact_cost_weight * jnp.sum(jnp.square(contact_forces))
        metrics = {"x_position": after.qpos[0], "y_position": after.qpos[1],
                   "distance_from_origin": jnp.linalg.norm(after.qpos[:2]), "x_velocity": xy_velocity[0],
                   "y_velocity": xy_velocity[1], "reward_forward": forward, "reward_ctrl": -ctrl_cost,
                   "reward_contact": -contact_cost, "reward_survive": survive}
        return forward + survive - ctrl_cost - contact_cost, healthy, _float32(metrics)


def _float32(tree: dict[str, Any]) -> dict[str, jax.Array]:
    return {name: jnp.asarray(value, jnp.float32) for name, value in tree.items()}


# spgjax's env names (spgjax.config.GYMNASIUM_MJX_ENVS) and their classes.
ENVS: dict[str, type[MujocoV5Env]] = {"hopper-v5": HopperV5, "walker2d-v5": Walker2dV5,
                                      "halfcheetah-v5": HalfCheetahV5, "ant-v5": AntV5}


def make(name: str, **kwargs: Any) -> MujocoV5Env:
    """The env ``name`` (a key of ``ENVS``) with Gymnasium's keyword arguments ``kwargs``."""
    if name not in ENVS:
        raise ConfigError(f"unknown Gymnasium v5 env {name!r}; valid: {', '.join(ENVS)}")
    return ENVS[name](**kwargs)
