"""Environments: what the training loops step.

- ``vec``: ``VecEnv``, any brax-interface env vectorised over ``num_envs`` with an auto-reset that keeps the
  true final observation and the termination/truncation split; ``make_env`` by name;
- ``pointgoal``: the constrained PointGoal levels 0, 1 and 2 on MuJoCo MJX;
- ``mujoco_v5``: Gymnasium's MuJoCo v5 locomotion tasks (hopper-v5, ...) on MJX, from Gymnasium's own XML files;
- ``gymnasium_host``: Gymnasium's own MuJoCo envs (``gym:HalfCheetah-v5``) stepped by CPU MuJoCo on the host;
- ``probes``: probe envs whose values are known in closed form, for the tests.

Importing this package registers pointgoal0/1/2 with brax's environment registry.
"""

from spgjax.envs.vec import StepResult, VecEnv, VecEnvState, make_env, register_pointgoal

__all__ = ["StepResult", "VecEnv", "VecEnvState", "make_env", "register_pointgoal"]
