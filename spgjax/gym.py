"""A Gymnasium face for spgjax's JAX environments, with Safety-Gymnasium's step API for the tasks with costs.

>>> from spgjax.gym import make
>>> env = make("pointgoal1")                  # a gymnasium.Env, like safety_gymnasium.make("SafetyPointGoal1-v0")
>>> obs, info = env.reset(seed=0)
>>> obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
>>> envs = make("pointgoal1", num_envs=8)    # a gymnasium.vector.VectorEnv (same-step autoreset)
>>> env = make("halfcheetah")                # the Brax envs: gymnasium's 5-tuple (no cost)

``make(name, num_envs=1)`` returns a ``JaxEnv`` (a ``gymnasium.Env``); ``num_envs > 1`` a ``JaxVectorEnv`` (a
``gymnasium.vector.VectorEnv``). Both are backed by ``spgjax.envs.make_env`` and step the JAX environment through
functions compiled once per object (numpy in, numpy out; one device transfer per step).

- Envs with costs (PointGoal; ``VecEnv.has_cost``) step as Safety-Gymnasium does: ``(obs, reward, cost,
  terminated, truncated, info)``, ``cost`` the step's indicator ``state.info["cost"]`` (0 or 1) and ``info`` its
  components (``spgjax.envs.pointgoal.COST_COMPONENTS``) and ``goal_met``. ``SafetyToGymnasium`` turns that into
  gymnasium's 5-tuple with the cost in ``info["cost"]`` (for gymnasium's wrappers and its ``check_env``). The
  Brax envs step as gymnasium does, ``(obs, reward, terminated, truncated, info)``, ``info`` their
  ``state.metrics``.
- ``terminated`` is the env's own ``done`` (PointGoal: no new goal could be placed; hopper: it fell);
  ``truncated`` is the time limit, ``episode_length`` steps (Safety-Gymnasium's 1000 by default), where not
  terminated.
- ``reset(seed=s)`` seeds ``np_random`` (``super().reset``) and draws the JAX key from it, so a seed gives the same
  episode, and ``reset()`` without one goes on from the generator as gymnasium's envs do.
- The action goes to the env as given (as float32, shape checked, not clipped: PointGoal clips to [-1, 1]
  itself, Brax's envs take what they get), as with Safety-Gymnasium.
- ``JaxEnv.state`` is the current brax ``State`` (on device; PointGoal's layout and MJX data sit in it),
  ``JaxVectorEnv.state`` the ``VecEnvState``; ``.vec_env`` is the ``VecEnv`` and ``.vec_env.env`` the brax env.
- Stepping a ``JaxEnv`` before ``reset`` or after its episode ended raises ``gymnasium.error.ResetNeeded``
  (Safety-Gymnasium's builder refuses the same; gymnasium leaves it undefined).
- ``JaxVectorEnv`` resets an ended env in the same step (``AutoresetMode.SAME_STEP``, as ``VecEnv.step`` does): the
  returned observation is the new episode's first; ``info["final_obs"]`` (float32 ``[n, O]``, meaningful where
  ``info["_final_obs"]``) holds the observation the step reached. Both keys appear only on steps where an env
  ended, as in gymnasium's ``SyncVectorEnv``, whose ``final_obs`` is an object array of the same rows.
- ``render_mode="rgb_array"``: ``render()`` draws with ``spgjax.render.Renderer`` (``width`` x ``height``).
- The first ``reset`` and the first ``step`` of each object compile its function first (PointGoal: about 20 s each
  on a 2-core CPU): each prints ``spgjax: compiling NAME's reset (about N s the first time) ...`` on stderr before.

Needs gymnasium (``pip install 'spgjax[gym]'``).
"""

from __future__ import annotations

import contextlib
import warnings
from typing import Any

import numpy as np

from spgjax.config import ENVS, ConfigError

try:
    import gymnasium as _gym
    from gymnasium import spaces as _spaces
except ImportError:  # make() says what to install
    _gym = _spaces = None

_GYM_MISSING = "spgjax.gym needs gymnasium: pip install 'spgjax[gym]'"
# Without gymnasium the classes are still defined (over object) so that importing this module works.
_Env = _gym.Env if _gym is not None else object
_Wrapper = _gym.Wrapper if _gym is not None else object
_VectorEnv = _gym.vector.VectorEnv if _gym is not None else object

__all__ = ["JaxEnv", "JaxVectorEnv", "SafetyToGymnasium", "jax_key", "make"]


def make(env_name: str, num_envs: int = 1, episode_length: int = 1000, backend: str = "auto",
         render_mode: str | None = None, width: int = 256, height: int = 256, **env_kwargs: Any):
    """The JAX env ``env_name`` (``spgjax.config.ENVS``) as a ``JaxEnv`` (``num_envs == 1``) or a ``JaxVectorEnv``.

    ``episode_length``: the time limit (truncation); ``backend``: brax's physics backend (``auto``: see
    ``spgjax.config.resolve_backend``); ``render_mode``: None or "rgb_array", drawn ``width`` x ``height``;
    ``env_kwargs`` go to the env (PointGoal: fields of ``PointGoalConfig``; Brax: its constructor's keywords).
    """
    if _gym is None:
        raise ImportError(_GYM_MISSING)
    if env_name not in ENVS:
        raise ConfigError(f"unknown env {env_name!r}; valid: {', '.join(ENVS)}")
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ConfigError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if isinstance(episode_length, bool) or not isinstance(episode_length, (int, np.integer)) or episode_length < 1:
        raise ConfigError(f"episode_length must be an integer >= 1, got {episode_length!r}")
    if render_mode not in (None, "rgb_array"):
        raise ConfigError(f"unknown render_mode {render_mode!r}; valid: None, rgb_array")
    from spgjax.envs import make_env

    vec_env = make_env(env_name, backend, int(episode_length), **env_kwargs)
    kwargs = dict(render_mode=render_mode, width=width, height=height, name=env_name)
    if num_envs == 1:
        return JaxEnv(vec_env, **kwargs)
    return JaxVectorEnv(vec_env, int(num_envs), **kwargs)


def jax_key(np_random: np.random.Generator):
    """The JAX key a reset draws from the env's ``np_random`` (32 bits of it)."""
    import jax

    return jax.random.key(int(np_random.integers(0, 2**32, dtype=np.uint32)))


@contextlib.contextmanager
def _tracing():
    # brax 0.14.2's contact code reads MJX Data fields that mujoco-mjx 3.17 deprecates; the warning comes once per
    # trace and names nothing a user of this module can change.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"Accessing `\w+` directly from `Data` is deprecated", DeprecationWarning)
        yield


def _strong(tree):
    # Some brax leaves are weakly typed after reset but not after step (spgjax/envs/vec.py's _strong): making all
    # leaves strong keeps the step compiled once.
    import jax
    import jax.numpy as jnp

    # A Python number leaf (brax's inverted_pendulum step leaves one) has no dtype: jnp.asarray's own, made strong.
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _announce(env, what: str) -> None:
    """The "compiling ... (about N s the first time)" line before the first call of ``env``'s ``what`` (reset or
    step), whose compile takes tens of seconds on a CPU for PointGoal (spgjax.compiling)."""
    if what not in env._announced:
        env._announced.add(what)
        from spgjax.compiling import announce

        name = env.name or type(env.vec_env.env).__name__
        announce("spgjax", f"{name}'s {what}", name)


def _metadata(vec_env) -> dict[str, Any]:
    env = vec_env.env
    config = getattr(env, "config", None)  # PointGoal: dt = timestep * substeps
    dt = config.timestep * config.substeps if hasattr(config, "substeps") else float(getattr(env, "dt", 0.05))
    return {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / dt))}


def _info_arrays(vec_env, state) -> dict[str, Any]:
    """The per-step info of brax ``state``, as arrays: the cost components and goal_met, or the Brax metrics."""
    if vec_env.has_cost:
        names = tuple(vec_env.constraint_names) + ("goal_met",)
        return {name: state.info[name] for name in names if name in state.info}
    return dict(state.metrics)


def _check_action(action, shape: tuple[int, ...]) -> np.ndarray:
    action = np.asarray(action, dtype=np.float32)
    if action.shape != shape:
        raise ValueError(f"action has shape {action.shape}; expected {shape}")
    return action


def _renderer_of(env, name: str):
    """The ``spgjax.render.Renderer`` of a ``JaxEnv`` or ``JaxVectorEnv`` (made on first use), or None where its
    render_mode is not "rgb_array"; ``name`` is how gymnasium's message calls it ("env", "envs")."""
    if env.render_mode != "rgb_array":
        return None
    if env.state is None:
        raise _gym.error.ResetNeeded(f"Cannot call {name}.render() before calling {name}.reset()")
    if env._renderer is None:
        from spgjax.render import Renderer

        env._renderer = Renderer(env.vec_env, width=env.width, height=env.height)
    return env._renderer


def _close_renderer(env) -> None:
    if env._renderer is not None:
        env._renderer.close()
        env._renderer = None


class JaxEnv(_Env):
    """One JAX environment as a ``gymnasium.Env`` (see the module docstring); built by ``make``.

    ``state``: the brax ``State`` after the last reset or step (None before the first reset).
    ``vec_env``: the ``spgjax.envs.VecEnv`` (``vec_env.env`` the brax env); ``has_cost``: step returns the cost.
    """

    def __init__(self, vec_env, render_mode: str | None = None, width: int = 256, height: int = 256,
                 name: str | None = None):
        import jax

        if _gym is None:
            raise ImportError(_GYM_MISSING)
        self.vec_env = vec_env
        self.name = name
        self.has_cost = bool(vec_env.has_cost)
        self.episode_length = vec_env.episode_length
        self.metadata = _metadata(vec_env)
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.observation_space = _spaces.Box(-np.inf, np.inf, (vec_env.obs_size,), np.float32)
        self.action_space = _spaces.Box(-1.0, 1.0, (vec_env.action_size,), np.float32)
        self.state = None
        self.episode_step = 0
        self._ended = True
        self._renderer = None
        self.trace_counts = {"reset": 0, "step": 0}  # how often each function was traced (compiled)
        self._announced: set[str] = set()  # the functions whose first call's compile was announced (_announce)
        env = vec_env.env

        def reset(key):
            self.trace_counts["reset"] += 1
            with _tracing():
                state = _strong(env.reset(key))
            return state, (state.obs, _info_arrays(vec_env, state))

        def step(state, action):
            self.trace_counts["step"] += 1
            with _tracing():
                state = _strong(env.step(state, action))
            return state, (state.obs, state.reward, vec_env.step_cost(state), state.done,
                           _info_arrays(vec_env, state))

        self._reset_fn = jax.jit(reset)
        self._step_fn = jax.jit(step)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A fresh episode: ``(obs, info)``. ``options`` are accepted and unused."""
        import jax

        super().reset(seed=seed)
        _announce(self, "reset")
        self.state, outputs = self._reset_fn(jax_key(self.np_random))
        obs, info = jax.device_get(outputs)
        self.episode_step = 0
        self._ended = False
        return np.array(obs, dtype=np.float32), {k: float(v) for k, v in info.items()}

    def step(self, action):
        """Safety-Gymnasium's ``(obs, reward, cost, terminated, truncated, info)`` for envs with costs, else
        gymnasium's ``(obs, reward, terminated, truncated, info)``."""
        import jax

        if self.state is None:
            raise _gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()")
        if self._ended:
            raise _gym.error.ResetNeeded("The episode ended (terminated or truncated): call env.reset() before "
                                         "env.step()")
        action = _check_action(action, self.action_space.shape)
        _announce(self, "step")
        self.state, outputs = self._step_fn(self.state, action)
        obs, reward, cost, done, info = jax.device_get(outputs)
        self.episode_step += 1
        terminated = bool(done > 0)
        truncated = not terminated and self.episode_step >= self.episode_length
        self._ended = terminated or truncated
        obs = np.array(obs, dtype=np.float32)
        info = {k: float(v) for k, v in info.items()}
        if self.has_cost:
            return obs, float(reward), float(cost), terminated, truncated, info
        return obs, float(reward), terminated, truncated, info

    def render(self):
        """An RGB frame (uint8 [height, width, 3]) of the current state with ``render_mode="rgb_array"``."""
        renderer = _renderer_of(self, "env")
        return None if renderer is None else renderer.frame(self.state)

    def close(self):
        _close_renderer(self)
        super().close()


class JaxVectorEnv(_VectorEnv):
    """``num_envs`` JAX environments as a ``gymnasium.vector.VectorEnv`` (same-step autoreset; see the module
    docstring); built by ``make``.

    ``state``: the ``VecEnvState`` after the last reset or step; ``key``: the JAX key the next step splits for
    its resets (``key, sub = jax.random.split(key)``; ``VecEnv.step(state, action, sub)``).
    """

    def __init__(self, vec_env, num_envs: int, render_mode: str | None = None, width: int = 256,
                 height: int = 256, name: str | None = None):
        import jax

        if _gym is None:
            raise ImportError(_GYM_MISSING)
        from gymnasium.vector.utils import batch_space

        self.vec_env = vec_env
        self.name = name
        self.num_envs = int(num_envs)
        self.has_cost = bool(vec_env.has_cost)
        self.metadata = {**_metadata(vec_env), "autoreset_mode": _gym.vector.AutoresetMode.SAME_STEP}
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.single_observation_space = _spaces.Box(-np.inf, np.inf, (vec_env.obs_size,), np.float32)
        self.single_action_space = _spaces.Box(-1.0, 1.0, (vec_env.action_size,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.state = None
        self.key = None
        self._renderer = None
        self.trace_counts = {"reset": 0, "step": 0}
        self._announced: set[str] = set()
        n = self.num_envs

        def reset(key):
            self.trace_counts["reset"] += 1
            reset_key, key = jax.random.split(key)
            with _tracing():
                state = vec_env.reset(reset_key, n)
            return state, key, (state.core.obs, self._info(state.core, vec_env.step_constraints(state.core)))

        def step(state, action, key):
            self.trace_counts["step"] += 1
            key, sub = jax.random.split(key)
            with _tracing():
                state, result = vec_env.step(state, action, sub)
            outputs = (state.core.obs, result.reward, result.cost, result.terminated, result.truncated,
                       result.next_obs, self._info(state.core, result.constraints))
            return state, key, outputs

        self._reset_fn = jax.jit(reset)
        self._step_fn = jax.jit(step)

    def _info(self, core, constraints) -> dict[str, Any]:
        # The cost components are the step's (VecEnv.step's constraints: of the transition, also in an env that
        # reset); goal_met is the returned state's (0 where an env reset). Brax metrics are left out: VecEnv.step
        # keeps those of the reset state only.
        if not self.has_cost:
            return {}
        info = {name: constraints[:, i] for i, name in enumerate(self.vec_env.constraint_names)}
        if "goal_met" in core.info:
            info["goal_met"] = core.info["goal_met"]
        return info

    def _with_masks(self, info: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for key, value in info.items():
            out[key] = np.array(value, dtype=np.float32)
            out[f"_{key}"] = np.ones(self.num_envs, dtype=np.bool_)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Fresh episodes in every env: ``(obs [n, O], info)``. ``seed``: one int for all envs (None: go on from
        ``np_random``); ``options`` are accepted and unused."""
        import jax

        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(f"JaxVectorEnv.reset takes one int seed for all envs, got {seed!r}")
        super().reset(seed=seed)
        _announce(self, "reset")
        self.state, self.key, outputs = self._reset_fn(jax_key(self.np_random))
        obs, info = jax.device_get(outputs)
        return np.array(obs, dtype=np.float32), self._with_masks(info)

    def step(self, actions):
        """``(obs, rewards, costs, terminations, truncations, info)`` for envs with costs, else
        ``(obs, rewards, terminations, truncations, info)``; arrays over the envs, obs after any reset."""
        import jax

        if self.state is None:
            raise _gym.error.ResetNeeded("Cannot call envs.step() before calling envs.reset()")
        actions = _check_action(actions, self.action_space.shape)
        _announce(self, "step")
        self.state, self.key, outputs = self._step_fn(self.state, actions, self.key)
        obs, reward, cost, terminated, truncated, final_obs, info = jax.device_get(outputs)
        terminated, truncated = terminated > 0, truncated > 0
        info = self._with_masks(info)
        ended = terminated | truncated
        if ended.any():
            info["final_obs"] = np.array(final_obs, dtype=np.float32)
            info["_final_obs"] = ended
        obs = np.array(obs, dtype=np.float32)
        reward = np.array(reward, dtype=np.float32)
        if self.has_cost:
            return obs, reward, np.array(cost, dtype=np.float32), terminated, truncated, info
        return obs, reward, terminated, truncated, info

    def render(self):
        """One RGB frame per env with ``render_mode="rgb_array"`` (a tuple of uint8 [height, width, 3])."""
        renderer = _renderer_of(self, "envs")
        if renderer is None:
            return None
        import jax

        core = self.state.core
        return tuple(renderer.frame(jax.tree.map(lambda x, i=i: x[i], core)) for i in range(self.num_envs))

    def close_extras(self, **kwargs):
        _close_renderer(self)


class SafetyToGymnasium(_Wrapper):
    """Safety-Gymnasium's ``(obs, reward, cost, terminated, truncated, info)`` as gymnasium's five values, the cost
    in ``info["cost"]``: for gymnasium's wrappers, its ``check_env`` and learners that know no costs."""

    def __init__(self, env):
        if _gym is None:
            raise ImportError(_GYM_MISSING)
        if getattr(env.unwrapped, "has_cost", True) is False:
            raise ValueError(f"{env.unwrapped} has no cost: its step already returns gymnasium's five values")
        super().__init__(env)

    def step(self, action):
        result = self.env.step(action)
        if len(result) != 6:
            raise TypeError(f"expected (obs, reward, cost, terminated, truncated, info) from {self.env}, got "
                            f"{len(result)} values")
        obs, reward, cost, terminated, truncated, info = result
        return obs, reward, terminated, truncated, {**info, "cost": cost}
