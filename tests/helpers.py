"""Small helpers shared by the tests."""

import os

import jax
import jax.numpy as jnp

from spgjax import make_train, resolve
from spgjax.envs import VecEnv

PROBE_SETTINGS = dict(env="halfcheetah", steps=4000, eval_every=1000, warmup_steps=500, batch_size=64,
                      actor_hidden=(64, 64), critic_hidden=(64, 64), episode_length=10, eval_episodes=1,
                      final_eval_episodes=2, actor_lr=1e-3, critic_lr=1e-3, tau=0.01)


def probe_config(algo, **overrides):
    # `env` only passes validation: the probe env object is handed to make_train directly.
    return resolve({**PROBE_SETTINGS, "algo": algo, **overrides})


def train_probe(probe, algo, **overrides):
    """Train `algo` on a probe env; returns (trainer, final state, config, hparams)."""
    config, hparams = probe_config(algo, **overrides)
    trainer = make_train(config, env=VecEnv(probe, config.episode_length))
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk)
    for _ in range(config.num_chunks):
        state, _ = chunk(state)
    return trainer, state, config, hparams


def q1(trainer, state, obs, actions):
    return trainer.networks.critic_apply(state.agent.critic_params, jnp.asarray(obs, jnp.float32),
                                         jnp.asarray(actions, jnp.float32))[0]


def child_env(xla_flags: str = "", **variables) -> dict:
    """The environment of a run.py (or other script) process a test starts: this one's, with LLVM's optimisation
    off in XLA's CPU backend. The tests' runs are tiny, so compiling dominates them: about 15 s instead of 23 s
    for a two-seed TD3 chunk (2-core CPU). The program's operations are the same, and every comparison a test
    makes is between processes run alike."""
    inherited = os.environ.get("XLA_FLAGS", "")  # conftest.py already turns the optimisation off in this process
    level = "" if "--xla_backend_optimization_level=0" in inherited else "--xla_backend_optimization_level=0"
    flags = " ".join(f for f in (inherited, level, xla_flags) if f)
    return dict(os.environ, XLA_FLAGS=flags, **variables)


def key_data(tree):
    """``tree`` with PRNG keys as their raw data (comparable with numpy)."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x, tree)


def check_deterministic_resumable_vmapped(config, hparams, probe, tmp_path, compared):
    """Two chunks of ``config`` on ``probe``: the same seed twice agrees exactly; a checkpoint after the first
    chunk, restored into a fresh template, continues as the uninterrupted run; and seed 0 vmapped beside seed 5
    (named axis, as the runner runs it) agrees to float rounding on ``compared(agent_state)``, a tuple of
    trees. Returns the final state and the last chunk's metrics."""
    import numpy as np

    from spgjax.checkpoint import Checkpointer

    trainer = make_train(config, env=VecEnv(probe, config.episode_length))
    init, chunk = jax.jit(trainer.init), jax.jit(trainer.chunk)
    a, metrics = chunk(chunk(init(jax.random.key(0), hparams))[0])
    b, _ = chunk(chunk(init(jax.random.key(0), hparams))[0])
    jax.tree.map(np.testing.assert_array_equal, key_data(a), key_data(b))
    first, _ = chunk(init(jax.random.key(0), hparams))
    checkpointer = Checkpointer(str(tmp_path / "ckpt"))
    checkpointer.save(int(first.env_steps), first)
    restored = checkpointer.restore(init(jax.random.key(1), hparams))
    checkpointer.close()
    jax.tree.map(np.testing.assert_array_equal, key_data(chunk(restored)[0]), key_data(a))
    vtrainer = make_train(config, env=VecEnv(probe, config.episode_length), seed_axis="seed")
    keys = jax.vmap(jax.random.key)(jnp.array([0, 5], jnp.uint32))
    vstate = jax.jit(jax.vmap(vtrainer.init, in_axes=(0, None)))(keys, hparams)
    vchunk = jax.jit(jax.vmap(vtrainer.chunk, axis_name="seed"))
    vstate, _ = vchunk(vchunk(vstate)[0])
    jax.tree.map(lambda v, x: np.testing.assert_allclose(v[0], x, rtol=1e-4, atol=1e-5),
                 compared(vstate.agent), compared(a.agent))
    return a, metrics
