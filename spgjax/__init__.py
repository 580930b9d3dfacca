"""spgjax: Sampled Policy Gradient and its baselines in JAX, trained as compiled, vmapped programs."""

from spgjax.config import ConfigError, HParams, TrainConfig, resolve
from spgjax.train import TrainState, Trainer, make_train

__all__ = ["ConfigError", "HParams", "TrainConfig", "TrainState", "Trainer", "make_train", "resolve"]
__version__ = "0.1.0"
