"""spgjax: Sampled Policy Gradient and its baselines in JAX, trained as compiled, vmapped programs."""

from spgjax.config import ConfigError, HParams, TrainConfig, resolve
from spgjax.train import TrainState, Trainer, make_train
from spgjax import pointgoal  # noqa: E402,F401 - registers pointgoal0/1/2 with brax's environment registry

__all__ = ["ConfigError", "HParams", "TrainConfig", "TrainState", "Trainer", "make_train", "resolve"]
__version__ = "0.1.0"
