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
    flags = " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=0", xla_flags) if f)
    return dict(os.environ, XLA_FLAGS=flags, **variables)
