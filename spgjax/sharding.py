"""Sharding the vmapped seed axis across devices with jax.sharding (a 1-D Mesh and shard_map).

A sweep's seeds (and the traced hyperparameters that ride along with them in ``TrainState.hparams``) are
independent runs, so the seed axis splits across devices with no communication at all: each device runs
``vmap(chunk)`` over its own seeds. ``shard_map`` (rather than letting the partitioner split a
``jit(vmap(chunk))``) keeps it that way. The loop's named-axis branch predicates (``ops.any_across``: a pmax
over the vmap axis, so that lax.cond stays a real branch) then reduce over a device's own seeds only, instead
of becoming a cross-device all-reduce at every environment step. Those predicates decide only whether a
branch runs, never what it computes, so the split changes results only by float32 rounding: each device's
vmap batches fewer seeds together, and XLA may pick other matrix kernels for that size
(tests/test_sharding.py checks a sharded sweep against the single-device one).

Seed counts: the number of devices must divide the number of seeds (every device gets equal work, and no
padded dummy seeds are trained and thrown away). ``--devices`` left out takes the largest count of local
devices that divides ``--seeds``; an explicit count that does not divide it is an error saying so.

Multi-host (one process per host, ``jax.distributed.initialize()`` first; README "Several GPUs"): the mesh then
spans ``jax.devices()`` of every process and each process holds its own devices' seeds.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from spgjax.config import ConfigError

MESH_AXIS = "devices"


def seed_device_count(seeds: int, requested: int | None, available: int) -> int:
    """How many devices a sweep of ``seeds`` seeds runs on.

    ``requested`` None: the largest d <= available with seeds % d == 0 (1 always qualifies).
    """
    if requested is None:
        return max(d for d in range(1, min(seeds, available) + 1) if seeds % d == 0)
    if requested < 1:
        raise ConfigError(f"--devices must be at least 1, got {requested}")
    if requested > available:
        raise ConfigError(f"--devices {requested}: only {available} device(s) here ({jax.devices()[0].platform})")
    if seeds % requested:
        divisors = [d for d in range(1, min(seeds, available) + 1) if seeds % d == 0]
        raise ConfigError(f"--seeds {seeds} must be a multiple of --devices {requested} (every device runs the same "
                          f"number of seeds); use --devices {' or '.join(map(str, divisors))}, or a seed count that "
                          f"{requested} divides")
    return requested


def seed_mesh(num_devices: int) -> Mesh:
    """A 1-D mesh over the first ``num_devices`` devices (of every process, under jax.distributed)."""
    devices = jax.devices()
    if num_devices > len(devices):
        raise ConfigError(f"--devices {num_devices}: only {len(devices)} device(s)")
    return Mesh(np.asarray(devices[:num_devices]), (MESH_AXIS,))


def seed_sharding(mesh: Mesh) -> NamedSharding:
    """Leading (seed) axis split across the mesh, everything else whole on each device."""
    return NamedSharding(mesh, PartitionSpec(MESH_AXIS))


def shard_seeds(fn: Callable, mesh: Mesh) -> Callable:
    """``fn`` (already vmapped over the leading seed axis) run per device on its block of seeds.

    Every input and output has the seed axis first. No collective crosses devices.
    """
    spec = PartitionSpec(MESH_AXIS)
    return jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)


def put_seeds(tree, mesh: Mesh | None):
    """Place a seed-leading pytree on the mesh (``mesh`` None: leave it where it is)."""
    return tree if mesh is None else jax.device_put(tree, seed_sharding(mesh))


def gather(tree):
    """A (possibly sharded) pytree as host numpy arrays, between chunks.

    One process: ``jax.device_get``. Several (jax.distributed): every process gets the whole arrays
    (``multihost_utils.process_allgather``), since a process can only read its own devices' shards.
    """
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


class SweepFunctions(NamedTuple):
    """A whole sweep's jitted functions: every input and output has the seed axis first."""

    init: Callable[[], Any]  # () -> the vmapped TrainState, one key per seed
    chunk: jax.stages.Wrapped  # state -> (state, metrics); the state is donated
    chunk_of: Callable[[int], jax.stages.Wrapped]  # env steps -> a chunk of that length (the shorter last one)
    final_eval: jax.stages.Wrapped  # state -> EvalResult


def sweep_functions(trainer, hparams, seeds: Sequence[int], mesh: Mesh | None, seed_axis: str) -> SweepFunctions:
    """``trainer``'s functions vmapped over ``seeds`` (one PRNG key each) and jitted, on one device
    (``mesh`` None) or with the seeds split across ``mesh`` (``shard_seeds``). ``seed_axis`` names the vmap
    axis, as given to ``make_train``. ``hparams``: one HParams for every member, or a sequence of one per
    member (a grid of traced hyperparameters: member i trains with ``hparams[i]`` from the key of ``seeds[i]``)."""
    seed_array = np.asarray(seeds, dtype=np.uint32)
    if not isinstance(hparams, (list, tuple)):
        hparams = [hparams] * len(seed_array)
    if len(hparams) != len(seed_array):
        raise ValueError(f"{len(hparams)} hyperparameter sets for {len(seed_array)} members")
    # Host arrays with the member axis first, an argument of init (not a constant in it), so that each device
    # receives the block of its own members, as with the keys.
    member_hparams = jax.tree.map(lambda *values: np.asarray(values, np.float32), *hparams)

    def make_keys():
        return jax.vmap(jax.random.key)(jnp.asarray(seed_array))

    def init_all(keys, hp):
        return jax.vmap(trainer.init)(keys, hp)

    final_eval = jax.vmap(trainer.final_eval)
    if mesh is None:
        keys_fn, init_fn = jax.jit(make_keys), jax.jit(init_all)
    else:
        # The keys are made under jit with the seed sharding, so that they exist only where they are used
        # (also across processes under jax.distributed); each device then runs vmap over its own seeds.
        # Outputs are placed explicitly: jit would otherwise give a zero-size leaf (an MJX Data field, the
        # constraint signals of an env without any) a replicated sharding, which a resumed state, placed with
        # the seed sharding like every other leaf, then disagrees with.
        keys_fn = jax.jit(make_keys, out_shardings=seed_sharding(mesh))
        init_fn = jax.jit(shard_seeds(init_all, mesh), out_shardings=seed_sharding(mesh))
        final_eval = shard_seeds(final_eval, mesh)
    cache: dict[int, jax.stages.Wrapped] = {}

    def chunk_of(env_steps: int) -> jax.stages.Wrapped:
        if env_steps not in cache:
            fn = jax.vmap(trainer.chunk_of(env_steps), axis_name=seed_axis)
            if mesh is None:
                cache[env_steps] = jax.jit(fn, donate_argnums=0)
            else:
                cache[env_steps] = jax.jit(shard_seeds(fn, mesh), donate_argnums=0,
                                           in_shardings=seed_sharding(mesh), out_shardings=seed_sharding(mesh))
        return cache[env_steps]

    return SweepFunctions(init=lambda: init_fn(keys_fn(), put_seeds(member_hparams, mesh)),
                          chunk=chunk_of(trainer.chunk_steps),
                          chunk_of=chunk_of, final_eval=jax.jit(final_eval))
