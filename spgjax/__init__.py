"""spgjax: Sampled Policy Gradient and its baselines in JAX, trained as compiled, vmapped programs.

Importing the package loads only the configuration (no JAX, brax or MuJoCo), so the CLI answers at once;
``make_train``, ``TrainState``, ``Trainer`` and ``load_policy`` import the training stack when first used. Importing
``spgjax.envs`` (which training does) registers pointgoal0/1/2 with brax's environment registry.
"""

from __future__ import annotations

from typing import Any

from spgjax.config import ConfigError, HParams, TrainConfig, resolve

__all__ = ["ConfigError", "HParams", "TrainConfig", "TrainState", "Trainer", "load_policy", "make_train", "resolve"]
__version__ = "0.1.0"

_LAZY = {"make_train": "spgjax.build", "TrainState": "spgjax.training.offpolicy", "Trainer": "spgjax.training.base",
         "load_policy": "spgjax.policy"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'spgjax' has no attribute {name!r}")
