"""Trained policies as small files: exported beside a run's checkpoints, loaded in three lines.

    import spgjax
    policy, env = spgjax.load_policy("results/td3-halfcheetah-...")   # a run folder, or its policy.npz
    state = env.reset(jax.random.key(0)); state = env.step(state, policy(state.obs))

Every run of experiments/run.py writes ``policy.npz`` (``POLICY_FILE``) into its folder (each cell's folder in a
--grid run) whenever it saves a checkpoint, so the file always holds the policy of the latest checkpoint. It holds
only what the deterministic policy reads (the agent's ``policy_fields``: the actor's parameters; PPO's policy
and observation statistics; under a Safety Layer, its sensitivity networks too) for every seed of the run, and
the run's resolved configuration (networks, env, algorithm) as JSON: no replay buffer, critics or optimiser
states. Plain numpy arrays in one .npz, so a policy trained on a GPU loads on a CPU and the other way round.

Loading rebuilds the algorithm from the configuration and puts the saved fields into an agent state whose other
fields are zeros: the policy is the training code's own (``Trainer.policy``), not a copy of it, and the tests
check that it gives the training actor's actions exactly.

A run of an older spgjax has checkpoints but no policy file: ``export_from_checkpoint(RUN_DIR)`` (or
``python experiments/evaluate.py --export RUN_DIR``) writes it from the latest checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from spgjax.config import ConfigError, HParams, TrainConfig, from_dict, to_dict

POLICY_FILE = "policy.npz"
FORMAT = 1  # the file's layout; a reader refuses a newer one
META_KEY = "__spgjax__"  # the .npz entry holding the JSON metadata
RUN_KEY = "__run_key__"  # the .npz entry holding each seed's run key (its final evaluation's key derives from it)
FINAL_EVAL_FOLD = 0x5EED  # training.*.final_eval: the final evaluation's key is fold_in(run key, this)


class PolicyError(ConfigError):
    """A policy file or run folder that cannot be loaded, or an env it does not fit; one line, for the CLI."""


def _flat(tree: Any, prefix: str) -> dict[str, Any]:
    """Leaves of a pytree keyed "prefix/path/to/leaf" (flax's parameter dicts: "actor_params/params/Dense_0/kernel")."""
    import jax

    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    out = {}
    for path, leaf in leaves:
        names = [str(getattr(k, "key", getattr(k, "name", getattr(k, "idx", k)))) for k in path]
        out["/".join([prefix] + names)] = leaf
    return out


def policy_arrays(fields: dict[str, Any]) -> dict[str, np.ndarray]:
    """Policy fields (dotted path -> its value, with any leading axes, e.g. seeds) as host numpy arrays keyed
    "path/to/leaf"."""
    import jax

    arrays = {}
    for field, value in fields.items():
        arrays.update(_flat(jax.device_get(value), field))
    return {name: np.asarray(value) for name, value in arrays.items()}


def write_policy(path: str, config: TrainConfig, hparams: HParams, arrays: dict[str, np.ndarray],
                 fields: Sequence[str], seeds: Sequence[int], step: int, run_keys: np.ndarray | None,
                 key_impl: str | None, obs_size: int, action_size: int) -> None:
    """Write a policy file atomically (a temporary name, then renamed): ``arrays`` with a leading axis of
    ``len(seeds)``; ``run_keys`` the key data of each seed's run key (for evaluate's default key)."""
    from spgjax import __version__

    meta = {"format": FORMAT, "spgjax": __version__, "algo": config.algo, "env": config.env, "step": int(step),
            "seeds": [int(s) for s in seeds], "fields": list(fields), "obs_size": int(obs_size),
            "action_size": int(action_size), "key_impl": key_impl, "config": to_dict(config, hparams)}
    entries = dict(arrays)
    entries[META_KEY] = np.asarray(json.dumps(meta))
    if run_keys is not None:
        entries[RUN_KEY] = np.asarray(run_keys)
    tmp = path + ".tmp.npz"  # np.savez adds .npz to a name without it
    np.savez(tmp, **entries)
    os.replace(tmp, path)


class PolicyFile(NamedTuple):
    """A policy file as read: its metadata, its arrays (leading seed axis) and the run's configuration."""

    path: str
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    run_keys: np.ndarray | None
    config: TrainConfig
    hparams: HParams

    @property
    def seeds(self) -> list[int]:
        return list(self.meta["seeds"])

    @property
    def step(self) -> int:
        return int(self.meta["step"])


def policy_path(path: str) -> str:
    """The policy file of a run folder (or ``path`` itself if it names a file). Raises PolicyError with what to do
    for a folder that has none: a --grid folder (its cells have theirs), a run of an older spgjax (export it), a
    folder that is not a run."""
    if os.path.isfile(path):
        return path
    if not os.path.isdir(path):
        raise PolicyError(f"{path!r} is neither a run folder nor a policy file")
    candidate = os.path.join(path, POLICY_FILE)
    if os.path.isfile(candidate):
        return candidate
    config_path = os.path.join(path, "config.json")
    if not os.path.isfile(config_path):
        raise PolicyError(f"{path!r} is not an spgjax run folder (no config.json)")
    try:
        with open(config_path) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        saved = {}
    if saved.get("cells"):
        raise PolicyError(f"{path!r} is a --grid folder; load one of its cells, e.g. "
                          f"{os.path.join(path, saved['cells'][0])!r}")
    from spgjax.run.folder import checkpoint_steps

    has_checkpoint = bool(checkpoint_steps(path))
    if saved.get("grid_run"):
        raise PolicyError(f"{path!r} is a cell of a --grid run that has saved no checkpoint yet")
    if has_checkpoint:
        raise PolicyError(f"{path!r} has checkpoints but no {POLICY_FILE} (a run of an older spgjax); write it from "
                          f"the latest checkpoint with: python experiments/evaluate.py --export {path}")
    raise PolicyError(f"{path!r} holds no {POLICY_FILE} and no checkpoint yet (the run saved nothing to load)")


def read_policy(path: str) -> PolicyFile:
    """Read a policy file (or a run folder's)."""
    path = policy_path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            entries = {name: data[name] for name in data.files}
        meta = json.loads(str(entries.pop(META_KEY)))
    except (OSError, ValueError, KeyError) as err:
        raise PolicyError(f"{path!r} is not a readable spgjax policy file ({type(err).__name__})") from None
    if int(meta.get("format", 0)) > FORMAT:
        raise PolicyError(f"{path!r} was written by a newer spgjax (policy format {meta['format']}; this one reads "
                          f"up to {FORMAT}): upgrade spgjax")
    run_keys = entries.pop(RUN_KEY, None)
    try:
        config, hparams = from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise PolicyError(f"{path!r}: its configuration does not load in this spgjax ({err})") from None
    return PolicyFile(path, meta, entries, run_keys, config, hparams)


class Rebuilt(NamedTuple):
    """A policy file rebuilt on an env: the training code's policy and one agent state per seed."""

    policy: Callable[[Any, Any], Any]  # (agent state, obs [n, O]) -> action [n, A]: Trainer.policy
    agent_states: Any  # the agent state with a leading seed axis: the saved fields, zeros elsewhere
    vec_env: Any  # spgjax.envs.VecEnv
    config: TrainConfig  # the run's, with env set to the one rebuilt on
    hparams: HParams  # the run's (its cost limit, for one)
    trainer: Any


def rebuild(file: PolicyFile, env: str | None = None, without_safety_layer: bool = False) -> Rebuilt:
    """The policy of ``file`` on its run's env, or on ``env`` (another env with the same observation and action
    sizes, e.g. pointgoal2 for a pointgoal1 policy). ``without_safety_layer``: a run trained under a Safety Layer
    as its bare actor, mu(s) with no correction (what the layer changes at deployment)."""
    import jax
    import jax.numpy as jnp

    from spgjax.config import ENVS, is_gymnasium_env, resolve
    from spgjax.trees import get_path, set_path

    config, hparams = file.config, file.hparams
    # The saved fields of a layered run are the wrapped agent's under "agent." (agents.safety_layer).
    prefix = ""
    if without_safety_layer:
        if not config.safety_layer:
            raise PolicyError(f"{file.path!r} was not trained under a Safety Layer; there is none to leave out")
        config = dataclasses.replace(config, safety_layer=False)
        prefix = "agent."
    if env is not None and env != config.env:
        if env not in ENVS and not is_gymnasium_env(env):
            raise PolicyError(f"unknown env {env!r}; valid: {', '.join(ENVS)}, or gym:<id>")
        fields = {**dataclasses.asdict(config), **dataclasses.asdict(hparams), "env": env}
        try:
            config, hparams = resolve(fields)
        except ConfigError:
            try:  # the run's physics backend may not exist for the other env (PointGoal is MJX only)
                config, hparams = resolve({**fields, "backend": "auto"})
            except ConfigError as err:
                raise PolicyError(f"the run's settings do not apply to {env}: {err}") from None
    from spgjax.build import make_train
    from spgjax.training.base import hparams_to_arrays

    trainer = make_train(config)
    sizes = (trainer.env.obs_size, trainer.env.action_size)
    if sizes != (file.meta["obs_size"], file.meta["action_size"]):
        raise PolicyError(f"the policy of {file.meta['env']} takes {file.meta['obs_size']} observations and gives "
                          f"{file.meta['action_size']} actions; {config.env} has {sizes[0]} and {sizes[1]}")
    # Shapes only: an agent's init may fit networks (a Safety Layer) or draw parameters; none of that is run.
    template = jax.eval_shape(trainer.agent.init, jax.random.key(0), hparams_to_arrays(hparams))

    num_seeds = len(file.seeds)

    def zeros(leaf):  # with the leading seed axis
        shape = (num_seeds,) + leaf.shape
        if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            return jax.random.wrap_key_data(jnp.zeros(shape + (2,), jnp.uint32))
        return jnp.zeros(shape, leaf.dtype)

    state = jax.tree.map(zeros, template)
    absent = [field for field in trainer.policy_fields if prefix + field not in file.meta["fields"]]
    if absent:  # zeros in a field the policy reads would be a wrong policy, not an error
        raise PolicyError(f"{file.path!r} lacks {absent[0]}, which this spgjax's {config.algo} policy reads (a file "
                          "of another spgjax version?); delete it and write it again from the run's latest checkpoint with "
                          "python experiments/evaluate.py --export RUN_DIR")
    for field in trainer.policy_fields:
        like = get_path(template, field)
        names = {prefix + name: leaf for name, leaf in _flat(like, field).items()}
        missing = [name for name in names if name not in file.arrays]
        if missing:
            raise PolicyError(f"{file.path!r} lacks {missing[0]}, which {config.algo}'s policy reads (a file of "
                              "another spgjax version?)")
        for name, leaf in names.items():
            saved = file.arrays[name]
            if saved.shape != (num_seeds,) + leaf.shape:
                raise PolicyError(f"{file.path!r}: {name} has shape {saved.shape[1:]} per seed, but this {config.algo} "
                                  f"network has {leaf.shape}")
        value = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like),
                                             [jnp.asarray(file.arrays[name]) for name in names])
        state = set_path(state, field, value)
    return Rebuilt(trainer.policy, state, trainer.env, config, hparams, trainer)


class Policy:
    """One seed's trained deterministic policy: ``policy(obs)`` -> action, for one observation [O] or a batch
    [n, O]; jittable (``jax.jit(policy)``) and usable inside jit, vmap and lax.scan.

    ``apply(params, obs)`` is the same function of explicit parameters (``params``: this seed's agent state,
    the saved fields filled in, the others zeros), for vmapping over seeds or swapping parameters.
    """

    def __init__(self, rebuilt: Rebuilt, file: PolicyFile, seed: int):
        import jax

        index = file.seeds.index(seed)
        self.params = jax.tree.map(lambda x: x[index], rebuilt.agent_states)
        self._policy = rebuilt.policy
        self.seed = seed
        self.step = file.step
        self.algo = file.config.algo
        self.trained_on = file.config.env
        self.env_name = rebuilt.config.env
        self.config = rebuilt.config
        self.vec_env = rebuilt.vec_env
        self.path = file.path
        self._jitted = jax.jit(self.apply)

    def apply(self, params, obs):
        import jax.numpy as jnp

        obs = jnp.asarray(obs, jnp.float32)
        if obs.ndim == 1:
            return self._policy(params, obs[None])[0]
        return self._policy(params, obs)

    def __call__(self, obs):
        import jax.numpy as jnp

        obs = jnp.asarray(obs, jnp.float32)
        # One observation runs as a batch of one, outside the jitted program: the same program as a training
        # batch's, to the last bit (reshaping inside it lets XLA fuse, and round, differently).
        return self._jitted(self.params, obs[None])[0] if obs.ndim == 1 else self._jitted(self.params, obs)

    def __repr__(self) -> str:
        return (f"Policy({self.algo} trained on {self.trained_on}, seed {self.seed}, step {self.step}"
                + (f", on {self.env_name}" if self.env_name != self.trained_on else "") + ")")


def load_policy(path: str, seed: int | None = None, env: str | None = None):
    """``(policy, env)`` of a run folder (or its policy.npz): ``policy(obs) -> action`` for seed ``seed`` (default:
    the run's first) and the brax-interface env it was trained on (or ``env``, another with the same observation and
    action sizes), whose ``reset(key)`` and ``step(state, action)`` it acts in. Raises ``PolicyError`` (one line)
    for a folder without a policy, a seed the run did not train, or an env that does not fit."""
    file = read_policy(path)
    seed = file.seeds[0] if seed is None else int(seed)
    if seed not in file.seeds:
        raise PolicyError(f"seed {seed} is not one of the run's seeds {file.seeds}")
    policy = Policy(rebuild(file, env), file, seed)
    return policy, policy.vec_env.env


def final_eval_keys(file: PolicyFile):
    """Each seed's key of the run's final evaluation (``training.*.final_eval``), [seeds]; None where the file has
    no run keys."""
    import jax

    if file.run_keys is None:
        return None
    impl = file.meta.get("key_impl")
    keys = jax.random.wrap_key_data(np.asarray(file.run_keys), impl=impl) if impl else \
        jax.random.wrap_key_data(np.asarray(file.run_keys))
    return jax.vmap(lambda k: jax.random.fold_in(k, FINAL_EVAL_FOLD))(keys)


def export_state(out: str, config: TrainConfig, hparams: HParams, trainer, state, seeds: Sequence[int],
                 members: slice | None = None, write: bool = True) -> str:
    """Write ``out``/policy.npz from a training state with a leading member axis (``members``: the slice of it
    that belongs to this folder, a --grid cell's; default all). Under jax.distributed every process calls it (the
    arrays are gathered from all of them) and one writes (``write``). Returns the file's path."""
    import jax

    from spgjax.sharding import gather
    from spgjax.trees import get_path

    members = members or slice(None)
    picked = {field: jax.tree.map(lambda x: x[members], get_path(state.agent, field))
              for field in trainer.policy_fields}
    arrays = policy_arrays(gather(picked))
    # Keys travel as their data: gathering across processes (jax.distributed) goes through numpy, which holds no keys.
    key_data = np.asarray(gather(jax.random.key_data(state.key)))[members]
    impl = str(jax.random.key_impl(state.key))
    step = int(np.asarray(gather(state.env_steps)).reshape(-1)[0])
    path = os.path.join(out, POLICY_FILE)
    if write:
            write_policy(path, config, hparams, arrays, trainer.policy_fields, seeds, step, key_data, impl,
                     trainer.env.obs_size, trainer.env.action_size)
    return path


def restore_run(run_dir: str, doing: str, then: str):
    """(config, hparams, trainer, seed-vmapped state, seeds) of the newest checkpoint of ``run_dir`` that restores;
    damaged newer ones are set aside, each named on stderr (as a resume does). Refuses, with a PolicyError, a
    folder that is not a readable run, a --grid folder and one without checkpoints. ``doing`` names the use in
    those errors ("export a policy from"), ``then`` in restore_newest's ("exporting step {step}'s policy")."""
    from spgjax.checkpoint import Checkpointer
    from spgjax.run.folder import checkpoint_steps, restore_newest

    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            saved = json.load(f)
        config, hparams = from_dict(saved)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise PolicyError(f"{run_dir!r} is not a readable spgjax run folder ({type(err).__name__})") from None
    if saved.get("grid") or saved.get("grid_run"):
        raise PolicyError(f"{run_dir!r} belongs to a --grid run; to {doing} checkpoints of a grid is not "
                          "supported: rerun the cell on its own")
    if not checkpoint_steps(run_dir):
        raise PolicyError(f"{run_dir!r} holds no checkpoint to {doing}")
    seeds = [config.seed + i for i in range(config.seeds)]
    checkpointer = Checkpointer(os.path.join(run_dir, "checkpoints"))
    try:
        (trainer, state), _, set_aside = restore_newest(
            checkpointer, lambda step: _restored(checkpointer, step, config, hparams, seeds), then)
        for line in set_aside:
            print(f"spgjax: warning: {line}", file=sys.stderr, flush=True)
    except ConfigError as err:
        raise PolicyError(str(err)) from None
    finally:
        checkpointer.close()
    return config, hparams, trainer, state, seeds


def export_from_checkpoint(run_dir: str) -> str:
    """Write ``run_dir``/policy.npz from the run's latest checkpoint (a run of an older spgjax, which wrote none).
    Refuses a folder that already has one, a --grid folder (export writes each cell's) and one without
    checkpoints. Returns the file's path."""
    if not os.path.isdir(run_dir):
        raise PolicyError(f"{run_dir!r} is not a folder")
    if os.path.exists(os.path.join(run_dir, POLICY_FILE)):
        raise PolicyError(f"{run_dir!r} already has {POLICY_FILE}; nothing to export")
    config, hparams, trainer, state, seeds = restore_run(run_dir, "export a policy from",
                                                         "exporting step {step}'s policy")
    return export_state(run_dir, config, hparams, trainer, state, seeds)


def _restored(checkpointer, step: int, config: TrainConfig, hparams: HParams, seeds: Sequence[int]):
    """(trainer, seed-vmapped training state) of checkpoint ``step``, built without running anything."""
    import jax
    import jax.numpy as jnp

    from spgjax.build import make_train
    from spgjax.trees import optional_paths

    # The template is abstract (jax.eval_shape: no replay buffer is allocated, no Safety Layer fitted), at the
    # replay capacity the checkpoint was saved with (a run extended with --steps may have grown it since).
    shape = checkpointer.saved_shape(step, ("replay", "data", "reward"))
    built = config
    if shape is not None and not config.on_policy and int(shape[1]) != config.replay_capacity:
        built = dataclasses.replace(config, buffer_size=int(shape[1]), steps=max(config.steps, int(shape[1])))
    trainer = make_train(built)
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, dtype=jnp.uint32))
    template = jax.eval_shape(jax.vmap(trainer.init, in_axes=(0, None)), keys, hparams)
    # Keys are restored from their saved data into concrete keys of the template's shape (orbax reads the
    # abstract arrays' shapes; a key's data is what it stores).
    template = jax.tree.map(lambda x: jax.random.split(jax.random.key(0), int(np.prod(x.shape))).reshape(x.shape)
                            if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x, template)
    return trainer, checkpointer.restore(template, step, optional_paths(template))
