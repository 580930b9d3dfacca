"""Building a run from its configuration: the env, the agent and the training loop that ``config.algo``'s
registry entry names (``spgjax.registry``), imported by their "module:function" names when a run is built. The
one way a run is built: the runner, policy loading and the library (``spgjax.make_train``) all call ``make_train``.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

from spgjax.registry import REGISTRY


def _load(target: str) -> Callable[..., Any]:
    module, function = target.split(":")
    return getattr(importlib.import_module(module), function)


def make_train(config, env=None, seed_axis: str | None = None):
    """Pure functions for one seed's run of ``config`` (a resolved ``TrainConfig``): a ``training.base.Trainer``
    from the training loop of ``config.algo``'s family, its agent (``make_agent``) and ``env`` (default: the env
    ``config`` names; any env with brax's interface and ``spgjax.envs.VecEnv``'s fields can be passed).

    ``seed_axis``: when the functions run under ``jax.vmap(..., axis_name=seed_axis)`` over seeds, naming the
    axis lets the loop's branches (warm-up, TD3's delay, env resets) stay real branches instead of selects
    (``ops.any_across``); results are unchanged. Leave it None when the functions are not vmapped by name."""
    if env is None:
        from spgjax.envs import make_env

        options = dict(full_observation=True) if config.pointgoal_full_obs else {}
        env = make_env(config.env, config.backend, config.episode_length, **options)
    return _load(REGISTRY[config.algo].trainer)(config, env, make_agent(config, env, seed_axis), seed_axis)


def make_agent(config, env, seed_axis: str | None = None):
    """The ``agents.base.Agent`` of ``config.algo`` for ``env`` (a ``spgjax.envs.VecEnv``), under a Safety Layer
    where ``config.safety_layer``."""
    agent = _load(REGISTRY[config.algo].factory)(config, env, seed_axis)
    if config.safety_layer:
        from spgjax.agents.safety_layer import with_safety_layer

        agent = with_safety_layer(agent, config, env, seed_axis)
    return agent
