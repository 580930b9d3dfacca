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


# XLA compiler options for a test program that runs longer than it compiles: LLVM's optimisation back on (conftest
# turns it off for the tests' many small programs, whose compilation dominates). Pass as jax.jit(...,
# compiler_options=OPTIMISED).
OPTIMISED = {"xla_backend_optimization_level": 2}


def train_probe(probe, algo, **overrides):
    """Train `algo` on a probe env; returns (trainer, final state, config, hparams)."""
    config, hparams = probe_config(algo, **overrides)
    trainer = make_train(config, env=VecEnv(probe, config.episode_length))
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk)
    for _ in range(config.num_chunks):
        state, _ = chunk(state)
    return trainer, state, config, hparams


class SwitchProbe:
    """The probe ``members[index]``, with ``index`` traced: a training run vmapped over ``index`` trains each member
    in its own lane of one compiled program, instead of compiling one program per probe."""

    observation_size = 1
    action_size = 1

    def __init__(self, members, index):
        self.members, self.index = members, index

    def reset(self, key):
        return jax.lax.switch(self.index, [member.reset for member in self.members], key)

    def step(self, state, action):
        return jax.lax.switch(self.index, [member.step for member in self.members], state, action)


def train_probes(members, algo, gammas, **overrides):
    """Train ``algo`` on each probe of ``members``, member i with discount ``gammas[i]``, all in one program (the
    members vmapped, each from PRNG key 0 as ``train_probe``'s single run). Returns (trainer, {probe class: final state
    of that member}). Each member's state is its own learner's: a lane of the vmap, which differs from a single run of
    that probe by float rounding only (the lanes share nothing; VecEnv's reset runs when any lane ended but
    changes only the envs that did)."""
    config, _ = probe_config(algo, **overrides)
    hparams = [probe_config(algo, gamma=gamma, **overrides)[1] for gamma in gammas]
    member_hparams = jax.tree.map(lambda *values: jnp.asarray(values, jnp.float32), *hparams)
    lanes = {type(member): i for i, member in enumerate(members)}
    if len(lanes) != len(members):
        raise ValueError("train_probes: one member per probe class")

    def trainer_of(index):
        return make_train(config, env=VecEnv(SwitchProbe(members, index), config.episode_length), seed_axis="probe")

    indices = jnp.arange(len(members))
    init = jax.jit(jax.vmap(lambda i, key, hp: trainer_of(i).init(key, hp), in_axes=(0, None, 0)))
    # Its lanes make it run longer than it compiles: TD3's six probes 13 s instead of 17 s at -O0 (2-core CPU).
    chunk = jax.jit(jax.vmap(lambda i, s: trainer_of(i).chunk(s)[0], axis_name="probe"), compiler_options=OPTIMISED)
    state = init(indices, jax.random.key(0), member_hparams)
    for _ in range(config.num_chunks):
        state = chunk(indices, state)
    trainer = make_train(config, env=VecEnv(members[0], config.episode_length))  # its networks serve every lane
    return trainer, {cls: jax.tree.map(lambda x: x[i], state) for cls, i in lanes.items()}


def q1(trainer, state, obs, actions):
    return trainer.networks.critic_apply(state.agent.critic_params, jnp.asarray(obs, jnp.float32),
                                         jnp.asarray(actions, jnp.float32))[0]


def _loop_emitters_flag() -> str:
    """XLA's CPU loop emitters instead of its newer MLIR fusion emitters, for the processes the tests start: they
    compile about a fifth faster (a cold run.py process of test_cli's DDPG run 31.7 s instead of 39.0 s, 2-core
    CPU, jaxlib 0.10.2). Not for the test processes themselves: their comparisons of a batched program against
    the unbatched one (test_gym, test_probes' lanes, test_policy's reward terms) round differently under these
    emitters and then exceed their float32 tolerances. Set only on the jaxlib minor version it was checked on:
    XLA aborts a process on a flag it does not know, and a later jaxlib may drop this one."""
    from importlib import metadata

    try:
        return "--xla_cpu_use_fusion_emitters=false" if metadata.version("jaxlib").startswith("0.10.") else ""
    except metadata.PackageNotFoundError:
        return ""


def child_env(xla_flags: str = "", **variables) -> dict:
    """The environment of a run.py (or other script) process a test starts: this one's, with LLVM's optimisation
    off in XLA's CPU backend and its loop emitters (``_loop_emitters_flag``). The tests' runs are tiny, so
    compiling dominates them: about 15 s instead of 23 s for a two-seed TD3 chunk at -O0 (2-core CPU). The
    program's operations are the same, and every comparison a test makes is between processes run alike."""
    inherited = os.environ.get("XLA_FLAGS", "")  # conftest.py already turns the optimisation off in this process
    level = "" if "--xla_backend_optimization_level=0" in inherited else "--xla_backend_optimization_level=0"
    emitters = "" if "xla_cpu_use_fusion_emitters" in inherited else _loop_emitters_flag()
    flags = " ".join(f for f in (inherited, level, emitters, xla_flags) if f)
    return dict(os.environ, XLA_FLAGS=flags, **variables)


def key_data(tree):
    """``tree`` with PRNG keys as their raw data (comparable with numpy)."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x, tree)


def check_deterministic_resumable_vmapped(config, hparams, probe, tmp_path, compared, rtol=1e-4,
                                         exact_isolation=False):
    """Two chunks of ``config`` on ``probe``: the same seed twice agrees exactly; a checkpoint after the first
    chunk, restored into a fresh template, continues as the uninterrupted run; and seed 0 vmapped beside seed 5
    (named axis, as the runner runs it) agrees to float rounding (``assert_leaf_close`` at ``rtol``) on
    ``compared(agent_state)``, a tuple of trees. With ``exact_isolation``, seed 0's lane beside seed 5 also equals
    its lane beside another seed 0 exactly: the same compiled program, so no rounding can part them, only a lane
    that read the other's data. Returns the final state and the last chunk's metrics."""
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
    jax.tree.map(lambda v, x: assert_leaf_close(v[0], x, rtol), compared(vstate.agent), compared(a.agent))
    if exact_isolation:
        twins = jax.jit(jax.vmap(vtrainer.init, in_axes=(0, None)))(jax.vmap(jax.random.key)(jnp.zeros(2, jnp.uint32)),
                                                                    hparams)
        twins, _ = vchunk(vchunk(twins)[0])
        jax.tree.map(lambda v, w: np.testing.assert_array_equal(v[0], w[0]), key_data(vstate.agent),
                     key_data(twins.agent))
    return a, metrics


def assert_leaf_close(actual, desired, rtol=1e-4):
    """``actual`` is ``desired`` to float32 rounding, leaf as a whole: ``|actual - desired| <= rtol |desired|`` in
    the Euclidean norm. Not element by element: after hundreds of updates two programs that round differently
    part on a few elements of a kernel far more than on the rest (TD3-Lag's cost critic on a 2-core AVX-512 EPYC:
    7 of its 4,096 hidden weights by up to 3.6e-5, while the leaf agrees to 9e-6 of its norm), and which elements
    and by how much turns on the CPU's float code. A lane that saw another seed's data, or a state restored
    wrongly, differs by a sizeable fraction of the leaf's norm."""
    import numpy as np

    actual, desired = np.asarray(actual, np.float64), np.asarray(desired, np.float64)
    assert actual.shape == desired.shape, (actual.shape, desired.shape)
    gap, scale = np.linalg.norm(actual - desired), np.linalg.norm(desired)
    assert gap <= rtol * scale + 1e-6, f"leaf {desired.shape}: |difference| {gap:.3g} > {rtol:g} x |leaf| {scale:.3g}"


def run_python(lines):
    """``lines`` of Python run in a fresh interpreter (nothing imported yet), from the repository's root."""
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return subprocess.run([sys.executable, "-c", "\n".join(lines)], capture_output=True, text=True, cwd=root,
                          timeout=300, env=dict(os.environ, PYTHONPATH=root))


def returns_per_chunk(config, hparams, seed: int = 0) -> list[float]:
    """The test return after each chunk of one seed's run of ``config``, its chunk compiled at -O2 (``OPTIMISED``):
    the learning tests' runs are long enough that the faster program pays for its longer compile."""
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.key(seed), hparams)
    chunk = jax.jit(trainer.chunk, donate_argnums=0, compiler_options=OPTIMISED)
    returns = []
    for _ in range(config.num_chunks):
        state, metrics = chunk(state)
        returns.append(float(metrics.test_return))
    return returns


def signalled_at_training():
    """A StopRequest that sends this process SIGTERM the moment training starts (its first chunk): a signal in a
    one-chunk run's last chunk, deterministically. For runner.main in the test's own process."""
    import signal

    from spgjax.run.signals import StopRequest

    class SignalledAtTraining(StopRequest):
        @property
        def training(self):
            return getattr(self, "_training", False)

        @training.setter
        def training(self, value):
            self._training = value
            if value:
                os.kill(os.getpid(), signal.SIGTERM)

    return SignalledAtTraining
