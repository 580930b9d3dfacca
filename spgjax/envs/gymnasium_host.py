"""Gymnasium's own MuJoCo envs (``gym:HalfCheetah-v5``), stepped on the host by CPU MuJoCo inside spgjax's loop.

For envs that are not written in JAX, and to read spgjax against figures made on Gymnasium's envs with nothing
of the env reimplemented: ``GymnasiumEnv`` has brax's env interface (``reset(key)``, ``step(state, action)``
returning a ``brax.envs.base.State``), and its reset and step call Gymnasium's ``reset`` and ``step`` through
``jax.pure_callback``. The training chunk stays one compiled ``lax.scan``; each env step leaves the program for
the host and comes back, so it is slower than an env on device by design (and a GPU gains nothing from it).

The env is kept pure. MuJoCo's state between Gymnasium's steps is ``qpos``, ``qvel`` and the solver's warm start
``qacc_warmstart`` (its models have no actuator activations, and ``data.time`` enters no dynamics or reward):
all three travel in the JAX state, as the bits of their float64 values (uint32 pairs, so that rounding to
float32 never touches the physics), and every callback writes them into one MjData before Gymnasium steps it.
So a step is a function of its inputs alone: vmapping over envs and seeds, replaying a step, a checkpoint and
``--resume`` all give what Gymnasium's env would have given from that state. A reset draws a seed from the JAX
key and calls Gymnasium's ``reset(seed=...)``, whose ``reset_model`` adds the env's own reset noise.

Only Gymnasium's MuJoCo envs (``gymnasium.envs.mujoco.MujocoEnv``) qualify: their state is those arrays. Their
time limit is not used (Gymnasium's ``TimeLimit`` wrapper is not applied); spgjax's ``--episode-length``
truncates instead, 1000 by default as for Gymnasium's locomotion envs.
"""

from __future__ import annotations

import threading
import types

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

PREFIX = "gym:"


@struct.dataclass
class HostPhysics:
    """MuJoCo's state between two of Gymnasium's steps, each float64 array as its bits (uint32 pairs)."""

    qpos_bits: jax.Array  # uint32 [2 nq]
    qvel_bits: jax.Array  # uint32 [2 nv]
    warmstart_bits: jax.Array  # uint32 [2 nv]: qacc_warmstart, where MuJoCo's solver starts the next step

    @property
    def q(self) -> np.ndarray:
        """qpos as float64 on the host (what spgjax.render draws a frame from)."""
        return _floats(np.asarray(self.qpos_bits))


def _gymnasium_env(env_id: str):
    """Gymnasium's env ``env_id`` without its wrappers (``.unwrapped``): a MujocoEnv, or ValueError."""
    import gymnasium
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    from spgjax._quiet import silenced

    with silenced():  # MuJoCo's XML deprecation warnings on Gymnasium's models
        env = gymnasium.make(env_id).unwrapped
    if not isinstance(env, MujocoEnv):
        env.close()
        raise ValueError(f"gym:{env_id} is not one of Gymnasium's MuJoCo envs (gymnasium.envs.mujoco), whose "
                         "state spgjax can carry")
    return env


def _bits(values: np.ndarray) -> np.ndarray:
    """float64 [..., n] -> its bits as uint32 [..., 2n]."""
    return np.ascontiguousarray(values, np.float64).view(np.uint32)


def _floats(bits: np.ndarray) -> np.ndarray:
    """uint32 [..., 2n] -> the float64 [..., n] whose bits they are."""
    return np.ascontiguousarray(bits, np.uint32).view(np.float64)


def _stack(rows, batch: tuple[int, ...], width: int | None = None) -> np.ndarray:
    """One value (or ``width`` values) per env of a flattened batch -> [*batch] (or [*batch, width])."""
    return np.asarray(rows).reshape(batch + (() if width is None else (width,)))


class GymnasiumEnv:
    """Gymnasium's MuJoCo env ``env_id`` behind brax's env interface (module docstring)."""

    def __init__(self, env_id: str):
        from brax.envs.base import State

        self._state_class = State
        self.env_id = env_id
        self._env = _gymnasium_env(env_id)
        # One env object serves every callback: each one writes the whole state before stepping. XLA may run
        # callbacks of independent parts of a program on several threads, so they take turns.
        self._lock = threading.Lock()
        model = self._env.model
        self.sys = types.SimpleNamespace(mj_model=model)  # brax's envs' sys.mj_model, for spgjax.render
        self.dt = float(self._env.dt)  # seconds of one env step: timestep x frame_skip (a video's frame rate)
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.action_size = int(np.prod(self._env.action_space.shape))
        self.action_low = np.asarray(self._env.action_space.low, np.float64)
        self.action_high = np.asarray(self._env.action_space.high, np.float64)
        obs, _ = self._env.reset(seed=0)
        self.observation_size = int(np.asarray(obs).size)
        # The info entries that are numbers become the state's metrics (the reward terms, x_position, ...); the
        # set is the first step's, which every step of a Gymnasium MuJoCo env repeats.
        _, _, _, _, info = self._env.step(np.zeros(self.action_size))
        self.metric_names = tuple(sorted(k for k, v in info.items() if np.ndim(v) == 0 and np.isreal(v)))

    def _physics(self, qpos: np.ndarray, qvel: np.ndarray, warmstart: np.ndarray) -> None:
        # Written straight into MjData, not through Gymnasium's set_state, whose mj_forward would compute what
        # mj_step's own forward pass computes again from these same inputs (and the models have no activations).
        data = self._env.data
        data.qpos[:], data.qvel[:], data.qacc_warmstart[:] = qpos, qvel, warmstart

    def _host_reset(self, seeds: np.ndarray):
        batch = seeds.shape
        qpos, qvel, warm, obs = [], [], [], []
        with self._lock:
            for seed in seeds.reshape(-1):
                o, _ = self._env.reset(seed=int(seed))
                data = self._env.data
                qpos.append(data.qpos.copy()), qvel.append(data.qvel.copy())
                warm.append(data.qacc_warmstart.copy()), obs.append(np.asarray(o, np.float64))

        return (_bits(_stack(qpos, batch, self.nq)), _bits(_stack(qvel, batch, self.nv)),
                _bits(_stack(warm, batch, self.nv)), _stack(obs, batch, self.observation_size).astype(np.float32))

    def _host_step(self, qpos_bits, qvel_bits, warm_bits, action):
        batch = action.shape[:-1]
        qpos, qvel, warm = (_floats(b).reshape((-1, b.shape[-1] // 2)) for b in (qpos_bits, qvel_bits, warm_bits))
        actions = np.asarray(action, np.float64).reshape((-1, self.action_size))
        out = dict(qpos=[], qvel=[], warm=[], obs=[], reward=[], done=[], metrics=[])
        with self._lock:
            for i in range(actions.shape[0]):
                self._physics(qpos[i], qvel[i], warm[i])
                obs, reward, terminated, _, info = self._env.step(actions[i])
                data = self._env.data
                out["qpos"].append(data.qpos.copy()), out["qvel"].append(data.qvel.copy())
                out["warm"].append(data.qacc_warmstart.copy()), out["obs"].append(np.asarray(obs, np.float64))
                out["reward"].append(reward), out["done"].append(float(terminated))
                out["metrics"].append([float(info[name]) for name in self.metric_names])

        return (_bits(_stack(out["qpos"], batch, self.nq)), _bits(_stack(out["qvel"], batch, self.nv)),
                _bits(_stack(out["warm"], batch, self.nv)),
                _stack(out["obs"], batch, self.observation_size).astype(np.float32),
                _stack(out["reward"], batch).astype(np.float32), _stack(out["done"], batch).astype(np.float32),
                _stack(out["metrics"], batch, len(self.metric_names)).astype(np.float32))

    def _shapes(self, batch=()):
        u32 = jnp.uint32
        return (jax.ShapeDtypeStruct(batch + (2 * self.nq,), u32), jax.ShapeDtypeStruct(batch + (2 * self.nv,), u32),
                jax.ShapeDtypeStruct(batch + (2 * self.nv,), u32),
                jax.ShapeDtypeStruct(batch + (self.observation_size,), jnp.float32))

    def reset(self, rng: jax.Array):
        seed = jax.random.randint(rng, (), 0, np.iinfo(np.int32).max, dtype=jnp.int32)
        # broadcast_all: under vmap (envs, seeds) the host gets the whole batch in one call and loops over it.
        qpos, qvel, warm, obs = jax.pure_callback(self._host_reset, self._shapes(), seed, vmap_method="broadcast_all")
        zero = jnp.float32(0)
        return self._state_class(pipeline_state=HostPhysics(qpos, qvel, warm), obs=obs, reward=zero,
                                 done=zero, metrics={name: zero for name in self.metric_names}, info={})

    def step(self, state, action: jax.Array):
        physics = state.pipeline_state
        shapes = self._shapes() + (jax.ShapeDtypeStruct((), jnp.float32), jax.ShapeDtypeStruct((), jnp.float32),
                                   jax.ShapeDtypeStruct((len(self.metric_names),), jnp.float32))
        # Gymnasium's envs clip nothing: their actuators' ctrlrange does (MuJoCo clamps ctrl), as it does here.
        qpos, qvel, warm, obs, reward, done, metrics = jax.pure_callback(
            self._host_step, shapes, physics.qpos_bits, physics.qvel_bits, physics.warmstart_bits,
            jnp.asarray(action, jnp.float32), vmap_method="broadcast_all")
        return state.replace(pipeline_state=HostPhysics(qpos, qvel, warm), obs=obs, reward=reward,
                             done=done, metrics={**state.metrics, **{name: metrics[i]
                                                                     for i, name in enumerate(self.metric_names)}})
