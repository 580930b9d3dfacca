"""Brax environments, vectorised over ``num_envs``, with an auto-reset that keeps what training needs.

Brax's training wrappers lose two things an off-policy learner needs (seen in brax 0.14.2): the
``AutoResetWrapper`` overwrites the final observation of an episode with the first observation of the next
one, and it resets to one cached initial state. Here the step returns the true next observation, keeps
termination (the task ended: bootstrap with 0) apart from truncation (the time limit: bootstrap through
it), and each reset draws a fresh random initial state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from spgjax._quiet import silenced as _silenced
from spgjax.config import (ENVS, GYMNASIUM_MJX_ENVS, GYMNASIUM_PREFIX, POINTGOAL_ENVS, ConfigError, is_gymnasium_env,
                           resolve_backend)
from spgjax.ops import any_across


def _quiet_import_brax():
    with _silenced():
        import brax.envs  # noqa: F401
    return brax


class _ClipCompat:
    """``jax.numpy`` with the ``a_min`` / ``a_max`` keywords of ``clip`` that current JAX removed.

    brax 0.14.2 ``brax/fluid.py`` calls ``jp.clip(x, a_min=1e-12)``, which makes swimmer (the only env
    with fluid drag) fail on current JAX (``TypeError: clip() got an unexpected keyword argument 'a_min'``). Only that module's ``jp`` is replaced.
    """

    def __getattr__(self, name: str) -> Any:
        return getattr(jnp, name)

    @staticmethod
    def clip(x, a_min=None, a_max=None, *, min=None, max=None):  # noqa: A002 - mirrors jnp.clip
        return jnp.clip(x, min if min is not None else a_min, max if max is not None else a_max)


def _patch_brax_fluid() -> None:
    import brax.fluid

    if not isinstance(brax.fluid.jp, _ClipCompat):
        brax.fluid.jp = _ClipCompat()


@struct.dataclass
class VecEnvState:
    """State of ``num_envs`` environments (every leaf has a leading ``num_envs`` axis)."""

    core: Any  # the brax State of each env (obs after any reset)
    episode_step: jax.Array  # int32 [n]: steps taken in the current episode
    episode_return: jax.Array  # float32 [n]: return accumulated in the current episode
    episode_cost: jax.Array  # float32 [n]: cost indicator summed over the current episode (0 without costs)


class StepResult(NamedTuple):
    """What one vectorised step produced, per env ([n] or [n, obs_dim])."""

    reward: jax.Array
    next_obs: jax.Array  # the true observation after the action, before any reset
    terminated: jax.Array  # float32: the task ended (bootstrap with 0)
    truncated: jax.Array  # float32: the time limit ended the episode (bootstrap through it)
    episode_return: jax.Array  # return of the episode that just ended (valid where ended)
    cost: jax.Array  # the step's cost indicator, state.info["cost"] (0 for envs without costs)
    episode_cost: jax.Array  # cost of the episode that just ended (valid where ended)
    constraints: jax.Array  # [n, K]: the env's continuous constraint signals (VecEnv.constraint_names) after the step

    @property
    def ended(self) -> jax.Array:
        return jnp.maximum(self.terminated, self.truncated)


def _strong(tree):
    # brax makes some leaves (reward, done, info) weakly typed in reset or step but not in the other; a
    # state whose types change after a step would retrace the training chunk, so all leaves are made strong.
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), tree)


class VecEnv:
    """Pure functions over a batch of independent environments of one brax env."""

    def __init__(self, env, episode_length: int):
        self.env = env
        self.episode_length = int(episode_length)
        # One env's step and reset as jitted functions, vmapped where they are used, so that JAX traces each once
        # per process and reuses the jaxpr at every call site (the training steps, the resets of ended episodes,
        # the in-chunk and final evaluations, the abstract reset below); inside a compiled program XLA inlines
        # the call. Tracing an MJX step or reset takes 2.5-3 s on a 2-core CPU (PointGoal), and a run.py process
        # traced them up to 8 times without this.
        # Not under jax.distributed (more than one process): MJX's put_model, which brax's mjcf.load calls
        # without a device, places the env's model on jax.devices()[0], a device of process 0, in every process.
        # A top-level jit takes such closed-over arrays as arguments and JAX moves them between processes, but a
        # nested jit embeds them as literals, which a process cannot read from another's device.
        if jax.process_count() > 1:
            self._step_one, self._reset_one = env.step, env.reset
        else:
            self._step_one, self._reset_one = jax.jit(env.step), jax.jit(env.reset)
        # The sizes from an abstract reset: brax's ``observation_size`` runs a reset eagerly, op by op, which costs
        # a run.py process about 3 s of dispatch and small compilations on a 2-core CPU before anything is trained.
        first = jax.eval_shape(self._reset_one, jax.random.key(0))
        self.obs_size = int(first.obs.shape[-1])
        self.action_size = int(env.action_size)
        # Constrained tasks put their per-step cost indicator in state.info["cost"] (spgjax/envs/pointgoal.py).
        info = first.info
        self.has_cost = "cost" in info
        # The continuous signals behind the indicator, each a scalar in state.info, named by the env's
        # ``constraint_names`` (PointGoal: hazard penetration, vase contacts, displacement and speed; the
        # Safety Layer and the cost critics' "--cost-signal" read them). None for the Brax envs.
        self.constraint_names: tuple[str, ...] = tuple(getattr(env, "constraint_names", ()))
        missing = [name for name in self.constraint_names if name not in info]
        if missing:
            raise ValueError(f"{type(env).__name__} names constraint signals its state.info lacks: {missing}")
        # The Safety Layer's signals c_i(s) <= 0, functions of the observation (``env.safety_signals(obs [O],
        # margin, lookahead) -> [S]``): PointGoal's keep-out margins per lidar bin. None for the Brax envs.
        self.safety_signal_names: tuple[str, ...] = tuple(getattr(env, "safety_signal_names", ()))

    def safety_signals(self, obs: jax.Array, margin: jax.Array, lookahead: jax.Array) -> jax.Array:
        """The Safety Layer's signals of observations [..., O], [..., S] (``safety_signal_names``)."""
        if not self.safety_signal_names:
            raise ValueError(f"{type(self.env).__name__} has no safety signals for a Safety Layer")
        flat = obs.reshape((-1, obs.shape[-1]))
        signals = jax.vmap(self.env.safety_signals, in_axes=(0, None, None))(flat, margin, lookahead)
        return signals.reshape(obs.shape[:-1] + signals.shape[-1:])

    def step_cost(self, core) -> jax.Array:
        """The cost indicator of a batch of brax states ([n]; zeros for envs without costs)."""
        return core.info["cost"] if self.has_cost else jnp.zeros_like(core.reward)

    def step_constraints(self, core) -> jax.Array:
        """The constraint signals of a batch of brax states, [n, K] (K = 0 for envs without them)."""
        if not self.constraint_names:
            return jnp.zeros(core.reward.shape + (0,), jnp.float32)
        return jnp.stack([core.info[name] for name in self.constraint_names], axis=-1).astype(jnp.float32)

    def step_cores(self, core, action: jax.Array):
        """The brax env's step of a batch of its states ``core`` with ``action`` [n, A] (no time limit, no reset)."""
        return jax.vmap(self._step_one)(core, action)

    def _reset(self, key: jax.Array, num_envs: int):
        return _strong(jax.vmap(self._reset_one)(jax.random.split(key, num_envs)))

    def reset(self, key: jax.Array, num_envs: int) -> VecEnvState:
        core = self._reset(key, num_envs)
        zeros = jnp.zeros((num_envs,), jnp.float32)
        return VecEnvState(core=core, episode_step=jnp.zeros((num_envs,), jnp.int32), episode_return=zeros,
                           episode_cost=zeros)

    def step(self, state: VecEnvState, action: jax.Array, key: jax.Array,
             axis_name: str | None = None) -> tuple[VecEnvState, StepResult]:
        """Step every env with ``action`` [n, A]; envs whose episode ended restart from a fresh random state.

        ``axis_name``: the name of an enclosing ``jax.vmap`` axis (over seeds), if any; see ``reset_needed``.
        """
        num_envs = action.shape[0]
        stepped = _strong(self.step_cores(state.core, action))
        episode_step = state.episode_step + 1
        episode_return = state.episode_return + stepped.reward
        cost = self.step_cost(stepped)
        episode_cost = state.episode_cost + cost
        terminated = stepped.done.astype(jnp.float32)
        truncated = jnp.where(episode_step >= self.episode_length, 1.0 - terminated, 0.0)
        ended = jnp.maximum(terminated, truncated) > 0

        def reset_ended(stepped):
            fresh = self._reset(key, num_envs)
            # Brax's step may add bookkeeping to info/metrics; keep the tree of `fresh` equal to `stepped`'s.
            fresh = fresh.replace(info={**stepped.info, **fresh.info},
                                  metrics={**stepped.metrics, **fresh.metrics})

            def select(new, old):
                mask = ended.reshape(ended.shape + (1,) * (old.ndim - 1))
                return jnp.where(mask, new, old)

            return jax.tree.map(select, fresh, stepped)

        # A reset costs about two steps and most steps end no episode, so it runs only when one did.
        core = jax.lax.cond(any_across(jnp.any(ended), axis_name), reset_ended, lambda s: s, stepped)
        result = StepResult(reward=stepped.reward, next_obs=stepped.obs, terminated=terminated,
                            truncated=truncated, episode_return=episode_return, cost=cost, episode_cost=episode_cost,
                            constraints=self.step_constraints(stepped))
        new_state = VecEnvState(core=core, episode_step=jnp.where(ended, 0, episode_step),
                                episode_return=jnp.where(ended, 0.0, episode_return),
                                episode_cost=jnp.where(ended, 0.0, episode_cost))
        return new_state, result


def _gymnasium_env(env_id: str, **kwargs):
    """Gymnasium's MuJoCo env ``env_id`` behind brax's interface (spgjax/envs/gymnasium_host.py), or ConfigError."""
    if kwargs:
        raise ConfigError(f"gym:{env_id} takes no env options, got {', '.join(sorted(kwargs))}")
    try:
        import gymnasium  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError:
        raise ConfigError(f"gym:{env_id} needs Gymnasium with MuJoCo; pip install -e '.[gym]'") from None
    from spgjax.envs.gymnasium_host import GymnasiumEnv

    try:
        return GymnasiumEnv(env_id)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    except Exception as err:  # noqa: BLE001 - gymnasium.make's own errors (an unknown id, a missing dependency)
        raise ConfigError(f"gym:{env_id}: Gymnasium could not make it ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else ''})") from None


def make_env(name: str, backend: str = "auto", episode_length: int = 1000, **kwargs) -> VecEnv:
    """The brax env ``name`` on ``backend``, wrapped for vectorised stepping with a time limit."""
    if is_gymnasium_env(name):
        resolve_backend(name, backend)
        return VecEnv(_gymnasium_env(name[len(GYMNASIUM_PREFIX):], **kwargs), episode_length)
    if name not in ENVS:
        raise ConfigError(f"unknown env {name!r}; valid: {', '.join(ENVS)}")
    backend = resolve_backend(name, backend)
    if name in POINTGOAL_ENVS:
        from spgjax.envs.pointgoal import PointGoal

        return VecEnv(PointGoal(int(name[-1]), **kwargs), episode_length)
    if name in GYMNASIUM_MJX_ENVS:
        # Gymnasium's XML files are needed here only (a ConfigError names the install where they are missing).
        from spgjax.envs import mujoco_v5

        return VecEnv(mujoco_v5.make(name, **kwargs), episode_length)
    brax = _quiet_import_brax()
    _patch_brax_fluid()
    with _silenced():
        env = brax.envs.get_environment(name, backend=backend, **kwargs)
    return VecEnv(env, episode_length)


def register_pointgoal() -> None:
    """Register pointgoal0/1/2 with brax's registry as factories that build (and import) spgjax.envs.pointgoal only
    when an env is made, so importing this module adds no PointGoal code to brax's own imports."""
    brax = _quiet_import_brax()

    def factory(level: int):
        def make(**kwargs):
            from spgjax.envs.pointgoal import PointGoal

            return PointGoal(level, **kwargs)

        return make

    for name in POINTGOAL_ENVS:
        brax.envs.register_environment(name, factory(int(name[-1])))


register_pointgoal()
