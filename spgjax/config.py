"""Configuration: frozen dataclasses whose field docstrings are the CLI help text.

Two kinds of settings are kept apart (the habit of Rejax and PureJaxRL):

* ``TrainConfig`` holds *static* settings. They fix shapes or program structure (network sizes, batch
  size, number of environments, chunk length), so changing one recompiles the program. They cannot be
  vmapped.
* ``HParams`` holds *traced* settings (learning rates, discount, noise scales, Polyak rate). They enter the
  compiled program as arrays inside the training state, so a sweep over them is one ``jax.vmap``.

This module imports nothing heavy, so the CLI can reject bad input before JAX starts.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

from spgjax.registry import ALGORITHMS, ALGOS, PART_NAMES, REGISTRY, Field, defaults_for

# Kept here (not derived from brax's registry) so that bad input is rejected without importing brax.
BRAX_ENVS: tuple[str, ...] = (
    "halfcheetah", "hopper", "walker2d", "ant", "humanoid", "reacher", "swimmer", "inverted_pendulum",
    "inverted_double_pendulum", "pusher", "humanoidstandup",
)
# spgjax's own constrained tasks (spgjax/envs/pointgoal.py), registered with brax when spgjax.envs is imported.
POINTGOAL_ENVS: tuple[str, ...] = ("pointgoal0", "pointgoal1", "pointgoal2")
# Gymnasium's MuJoCo v5 tasks on MJX, built from Gymnasium's own XML files (spgjax/envs/mujoco_v5.py): the physics,
# observations, rewards and terminations of published Gym/Gymnasium figures, where brax's envs of the same names
# differ (experiments/results/issue44-physics-check/README.md).
GYMNASIUM_MJX_ENVS: tuple[str, ...] = ("hopper-v5", "walker2d-v5", "halfcheetah-v5", "ant-v5")
ENVS: tuple[str, ...] = BRAX_ENVS + POINTGOAL_ENVS + GYMNASIUM_MJX_ENVS
# The tasks with the Safety Layer's continuous signals (PointGoal.safety_signals: keep-out margins of the costed
# objects); level 0 has no hazard or vase.
SAFETY_LAYER_ENVS: tuple[str, ...] = ("pointgoal1", "pointgoal2")
# The continuous constraint signals PointGoal logs beside its cost indicator (spgjax/envs/pointgoal.py reads
# them from here): hazard penetration, vase contacts, vase displacement and vase speed.
POINTGOAL_CONSTRAINTS: tuple[str, ...] = ("cost_hazards", "cost_vases_contact", "cost_vases_displace",
                                          "cost_vases_velocity")
COST_SIGNALS: tuple[str, ...] = ("indicator", "mean") + POINTGOAL_CONSTRAINTS
# brax implements swimmer (fluid drag) on the generalized pipeline only.
ONLY_GENERALIZED: tuple[str, ...] = ("swimmer",)
BACKENDS: tuple[str, ...] = ("auto", "spring", "positional", "generalized", "mjx")
# --env gym:<id>: one of Gymnasium's own MuJoCo envs (HalfCheetah-v5, Hopper-v5, ...), stepped on the host by CPU
# MuJoCo inside the compiled loop (spgjax/envs/gymnasium_host.py); its physics is Gymnasium's, whatever --backend.
GYMNASIUM_PREFIX = "gym:"


def is_gymnasium_env(env: str) -> bool:
    """``gym:<Gymnasium id>``: an env of Gymnasium's, stepped on the host (a non-empty id after the prefix)."""
    return env.startswith(GYMNASIUM_PREFIX) and len(env) > len(GYMNASIUM_PREFIX)


# The characters that end a line for str.splitlines (and so for whoever reads stderr line by line).
LINE_BREAKS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"


def one_line(text: str) -> str:
    """``text`` with each line break (LINE_BREAKS) written as its escape (``\\n``, ``\\u2028``): a message that
    quotes a value as the user gave it stays one line."""
    return text.translate({ord(c): c.encode("unicode_escape").decode("ascii") for c in LINE_BREAKS})


class ConfigError(ValueError):
    """A setting that cannot be run. The message is one line naming the value and the valid ones (a line break in
    a quoted value is escaped: ``one_line``)."""

    def __str__(self) -> str:
        return one_line(super().__str__())


# Bounds of the numeric settings, from what the compiled program holds them in (TrainConfig.check_ranges,
# validate_hparams). The loops count environment steps and gradient updates in int32 (training/offpolicy.py and
# training/onpolicy.py's env_steps, the agents' num_updates), and an int setting that enters the program is an
# int32 constant there (jax without x64): --steps 1e30 would overflow the counter; 2**31 - 1 steps is 2.1 billion.
INT32_MAX = 2**31 - 1
# The PRNG seeds are uint32 (sharding.py's np.asarray(seeds, np.uint32), then jax.random.key): the seeds
# --seed .. --seed + --seeds - 1 must all fit.
UINT32_MAX = 2**32 - 1
# Float settings enter the program as float32: a value beyond its range is inf there, and a nonzero one below its
# smallest normal number is flushed to 0 (XLA's CPU and GPU backends flush subnormals).
FLOAT32_MAX = 3.4028234663852886e38
FLOAT32_TINY = 1.1754943508222875e-38
# Int settings that the program never holds as they are: the replay capacity is min(--buffer-size, --steps).
UNBOUNDED_INTS = ("buffer_size",)


def shown(value: int) -> str:
    """An int as a message shows it: as it is up to 16 digits, else as ``1.000e+30`` (``--steps 1e30`` arrives as
    1000000000000000019884624838656; a 4000-digit argument would fill the line)."""
    digits = str(abs(value))
    if len(digits) <= 16:
        return str(value)
    return f"{'-' if value < 0 else ''}{digits[0]}.{digits[1:4]}e+{len(digits) - 1}"


def check_number(flag: str, value: Any) -> None:
    """ConfigError unless ``value`` (an int or float setting, as given) fits what the program holds it in:
    ints in int32, floats finite float32 (0, or at least its smallest normal number in magnitude)."""
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, int):
        if abs(value) > INT32_MAX:
            raise ConfigError(f"--{flag} {shown(value)} is out of range; valid: at most {INT32_MAX} in magnitude "
                              "(the compiled program holds it, and counts steps and updates, in int32)")
    elif isinstance(value, float):
        if not math.isfinite(value) or abs(value) > FLOAT32_MAX:
            raise ConfigError(f"--{flag} {value!r} is out of range; valid: a finite number of at most "
                              f"{FLOAT32_MAX:.4g} in magnitude (the compiled program holds it in float32)")
        if value and abs(value) < FLOAT32_TINY:
            raise ConfigError(f"--{flag} {value!r} is 0 in float32, which the compiled program holds it in; valid: "
                              f"0, or at least {FLOAT32_TINY:.4g} in magnitude")


def resolve_backend(env: str, backend: str) -> str:
    """The brax backend for ``env``: ``auto`` is spring, the fastest measured on CPU (benchmarks/RESULTS.md),
    or generalized where brax has only that (swimmer), or mjx for PointGoal and the -v5 envs (built on MJX only)."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if is_gymnasium_env(env):
        if backend != "auto":
            raise ConfigError(f"{env} is Gymnasium's own env on CPU MuJoCo, not a brax backend's; drop --backend "
                              f"{backend} (valid: auto)")
        return "gymnasium"
    if env in POINTGOAL_ENVS or env in GYMNASIUM_MJX_ENVS:
        if backend not in ("auto", "mjx"):
            raise ConfigError(f"{env} runs on the mjx backend only, not {backend!r}; valid: auto, mjx")
        return "mjx"
    if backend == "auto":
        return "generalized" if env in ONLY_GENERALIZED else "spring"
    if env in ONLY_GENERALIZED and backend != "generalized":
        raise ConfigError(f"brax's {env} runs on the generalized backend only, not {backend!r}; "
                          "valid: auto, generalized")
    return backend


@dataclasses.dataclass(frozen=True)
class SharedHParams:
    """Traced hyperparameters (vmappable: one compiled program serves any values): the shared ones; ``HParams``
    adds those that the algorithms declare themselves (registry.Field)."""

    # A checkpoint written before a field existed restores without it (trees.optional_paths): config.json holds
    # every value, and the resumed run's state is built from it.
    optional_in_checkpoints = True

    actor_lr: float = 1e-4
    """Adam learning rate of the actor (PPO: of the policy)."""
    critic_lr: float = 1e-4
    """Adam learning rate of the critic(s) (PPO: of the value network)."""
    gamma: float = 0.99
    """Discount factor of the TD target."""
    tau: float = 0.005
    """Polyak rate: target <- (1 - tau) target + tau online. The thesis gives no value; 0.005 is TD3's (Fujimoto et al. 2018)."""
    expl_noise: float = 0.1
    """Standard deviation of the Gaussian exploration noise added to mu(s) when collecting (SPG: the lambda of Alg. 5, for which the thesis gives no value; 0.1 is TD3's). At the start of the schedule when --expl-noise-end is set."""
    expl_noise_end: float | None = None
    """Standard deviation the exploration noise falls to, linearly over --expl-decay-steps (default: none, constant --expl-noise). The thesis' DDPG (3.1.4) decays the variance 1 -> 0.01: --expl-noise 1 --expl-noise-end 0.1, or --preset alg3-ddpg."""
    expl_decay_steps: float = 0.0
    """Environment steps after the warm-up over which the exploration noise falls to --expl-noise-end (0: the rest of the run)."""
    target_noise: float = 0.2
    """TD3 target policy smoothing: standard deviation of the noise on mu'(s') (used with --target-smoothing; the thesis gives no value, 0.2 is TD3's)."""
    target_noise_clip: float = 0.5
    """TD3 target policy smoothing: the noise is clipped to [-clip, clip] (used with --target-smoothing; the thesis gives no value, 0.5 is TD3's)."""
    actor_preactivation_penalty: float = 0.0
    """Weight of a penalty on the actor's pre-tanh output z, weight * mean over the batch of sum_j z_j^2, added to every actor loss (not in the thesis; rlkit's policy_pre_activation_weight). 0, the default, adds nothing. Where dQ/da keeps one sign, DDPG drives tanh into saturation (|a| = 1, a zero gradient) at any actor lr, and a saturated actor cannot learn again: the metric 'saturated' logs the fraction of action elements beyond 0.99."""
    cost_limit: float = 25.0
    """Budget d on the episode sum of the cost indicator (Safety Gym's 25 per 1000-step episode); the Lagrange multiplier rises while the recent episode cost exceeds it. summary.json also reports the fraction of final-evaluation episodes within it."""


@dataclasses.dataclass(frozen=True)
class SharedTrainConfig:
    """Static settings of one run (changing one recompiles): the shared ones; ``TrainConfig`` adds those that the
    algorithms declare themselves (registry.Field)."""

    algo: str = "spg"
    """Algorithm (spgjax/registry.py holds each one's defaults and agent)."""
    env: str = "halfcheetah"
    """Environment: a brax env (halfcheetah, hopper, ...), a constrained PointGoal task (pointgoal0, pointgoal1, pointgoal2; these log test_cost), one of Gymnasium's MuJoCo v5 tasks on MJX (hopper-v5, walker2d-v5, halfcheetah-v5, ant-v5: Gymnasium's models, observations, rewards and terminations; needs the gym extra), or gym:ID, one of Gymnasium's own MuJoCo envs stepped by CPU MuJoCo on the host (gym:HalfCheetah-v5; needs the gym extra)."""
    backend: str = "auto"
    """Brax physics backend: auto (spring, the fastest on a CPU but an approximation; generalized where brax has only that: swimmer; mjx for pointgoal* and the -v5 envs), spring, positional, generalized, mjx (MuJoCo's physics through MJX, what the learning benchmarks use)."""
    pointgoal_full_obs: bool = False
    """PointGoal: emit the hazards and vases lidars even where the level has none, as zeros, so that level 0's observation has the 60-value layout of levels 1 and 2 and an actor trained there transfers unchanged (Bounded Transfer Learning's stage 0; levels 1 and 2 already have it)."""
    steps: int = 100_000
    """Environment steps per seed, warm-up included (all envs together)."""
    seed: int = 0
    """First seed; seeds seed, seed+1, ... run as one vmapped program."""
    seeds: int = 1
    """Number of seeds run together (vmapped)."""
    num_envs: int = 1
    """Environments stepped in parallel per seed; each iteration collects num_envs transitions."""
    updates_per_step: float = 1.0
    """Gradient updates per environment step (replay ratio); num_envs * this must be a whole number."""
    batch_size: int = 256
    """Minibatch size of each gradient update."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed, in transitions (capped to --steps)."""
    warmup_steps: int = 10_000
    """Environment steps with uniform random actions and no updates at the start (Table 7.2: 10,000; Table 7.6: 50,000 for spg-td3 and spgr-td3)."""
    actor_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the actor."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the critic (with --critic-action-layer 1 the action joins after layer 1)."""
    critic_action_layer: int = 0
    """Index of the critic layer at which the action is concatenated: 0 = with the input (TD3), 1 = after the first layer (DDPG paper and thesis)."""
    policy_delay: int = 1
    """Actor and target updates happen every policy_delay-th critic update (TD3: 2)."""
    num_critics: int = 1
    """Number of critics; 2 gives TD3's clipped double Q."""
    target_smoothing: bool = False
    """TD3's target policy smoothing, clip(mu'(s') + clip(noise, -c, c)) (td3: on; spg-td3 and spgr-td3: off, since SPG's exploration "replaces the clipped noise addition of TD3", thesis 7.3.2)."""
    safety_layer: bool = False
    """Safety Layer (Dalal et al. 2018, thesis 5.4.1) on the algorithm's actions, in collection (warm-up included) and in evaluation: each is moved onto the boundary of the constraint with the largest multiplier, a = clip(a - lambda* g(s; w_i*)), where the linear model c_i(s') ~ c_i(s) + g(s; w_i)^T a predicts a violation; g is fitted before training on --safety-pretrain-steps uniform random steps and then frozen (pointgoal1 and pointgoal2; any algorithm with a deterministic actor)."""
    safety_pretrain_steps: int = 150_000
    """Safety Layer: environment steps of uniform random actions on which g is fitted, before training and not counted in --steps (the public re-implementations: about 150,000)."""
    safety_pretrain_envs: int = 64
    """Safety Layer: environments stepped in parallel in the pre-training phase (its steps are rounded up to a multiple of it)."""
    safety_fit_updates: int = 10_000
    """Safety Layer: Adam updates of the fit of g, each on --safety-batch-size pre-training transitions drawn uniformly."""
    safety_batch_size: int = 256
    """Safety Layer: minibatch of the fit of g (public re-implementations: 256)."""
    safety_hidden: tuple[int, ...] = (10, 10)
    """Safety Layer: hidden layer sizes of each constraint's g(s; w_i) (public re-implementations: [10, 10] or [10])."""
    safety_lr: float = 1e-3
    """Safety Layer: Adam learning rate of the fit of its sensitivities g(s; w_i) (public re-implementations: 1e-4 to 1e-3)."""
    safety_margin: float = 0.05
    """Safety Layer: metres added to every keep-out distance of PointGoal's signals (hazard radius 0.2; a vase's reach 0.29), room for the linear model's error and the lidar's 22.5 degree bins."""
    safety_lookahead: float = 0.16
    """Safety Layer: seconds of look-ahead in PointGoal's signals, which keep the distance predicted at the current velocity this far ahead, so that one step's action changes the next step's signal (0.16 s: the time top speed, 1.5 m/s, takes to cover the braking distance, 0.24 m)."""
    # Both defaults come from the PointGoal1 ablation of the 3 x 3 readings (experiments/results/
    # issue18-safe-spg-ablation-cpu, 40k steps, 3 seeds): threshold / spg had the lowest final episode cost.
    actor_warmup_updates: int = 0
    """Gradient updates of the critics (reward and cost) before the actor's first, after the --warmup-steps of random actions (Bounded Transfer Learning's stage 1 lets the cost critic fit before Safe-SPG's search consults it); the critics' targets follow them meanwhile."""
    cost_signal: str = "indicator"
    """Cost critic: what it is trained on, the cost indicator (indicator), the mean of the env's constraint signals (mean), or one of them by name (cost_hazards, cost_vases_contact, cost_vases_displace, cost_vases_velocity)."""
    per: bool = False
    """Prioritised replay (thesis chapter 4, Table 7.3): sample transition i with P(i) = p_i^alpha / sum p^alpha."""
    per_alpha: float = 0.6
    """Prioritised replay: priority exponent alpha (Table 7.3: 0.6)."""
    per_beta_start: float = 0.4
    """Prioritised replay: importance-weight exponent beta at the start, rising linearly to 1 (Table 7.3: 0.4)."""
    per_beta_steps: int = 0
    """Prioritised replay: gradient updates over which beta reaches 1 (0: the run's number of gradient updates, so beta is 1 at the end of training as in Schaul et al. 2015; a preset's "prioritized decay steps", 2,000,000 in Tables 7.3 and 7.5, applies where the run has that many updates)."""
    episode_length: int = 1000
    """Time limit of an episode; reaching it truncates (the critic bootstraps through it)."""
    eval_every: int = 5_000
    """Environment steps between evaluations (one chunk of compiled training). When it does not divide --steps, the last chunk is shorter (one more compilation); both must be multiples of --num-envs."""
    eval_episodes: int = 1
    """Test episodes (deterministic policy, vectorised) at each evaluation."""
    final_eval_episodes: int = 10
    """Test episodes of the final evaluation (thesis Tables 7.4, 7.7: 10 x 1000 steps; mean, max, std)."""
    init_from: str | None = None
    """A finished run's folder to start from: the networks named by --init-parts (and their targets) are taken from its final checkpoint, with fresh optimiser states and an empty replay buffer (Bounded Transfer Learning's stages, thesis 5.4.2.2; spgjax/transfer.py)."""
    init_parts: str = "actor,critic"
    """With --init-from: the parts taken from it, a comma-separated list of actor, critic, cost_critic."""
    checkpoint_every: int | None = None
    """Environment steps between checkpoints, a multiple of --eval-every (default: every tenth of the run rounded to whole chunks, and after any chunk that ends 10 minutes or more after the last checkpoint; 0: only at the end). Ctrl-C or SIGTERM also saves one at the end of the current chunk."""

    @property
    def iters_per_chunk(self) -> int:
        return self.eval_every // self.num_envs

    @property
    def updates_per_iter(self) -> int:
        return int(round(self.num_envs * self.updates_per_step))

    @property
    def replay_capacity(self) -> int:
        return min(self.buffer_size, self.steps)

    @property
    def num_chunks(self) -> int:
        """Chunks of the run: one per --eval-every steps, the last one shorter where it does not divide --steps."""
        return -(-self.steps // self.eval_every)

    def chunk_end(self, env_steps: int) -> int:
        """Where the chunk that starts at ``env_steps`` ends: the next multiple of eval_every, or the run's end."""
        return min((env_steps // self.eval_every + 1) * self.eval_every, self.steps)

    @property
    def checkpoint_chunks(self) -> int | None:
        """Chunks between periodic checkpoints (None: only the final one)."""
        if self.checkpoint_every is None:
            return max(1, round(self.num_chunks / 10))
        return self.checkpoint_every // self.eval_every if self.checkpoint_every else None

    @property
    def on_policy(self) -> bool:
        """Whether the algorithm trains in the on-policy loop (rollouts, no replay: training/onpolicy.py)."""
        return REGISTRY[self.algo].family == "on-policy"

    @property
    def rollout_steps(self) -> int:
        """On-policy: env steps that one update learns from, num_envs x unroll_length x unrolls_per_update."""
        return self.num_envs * self.unroll_length * self.unrolls_per_update

    @property
    def total_updates(self) -> int:
        """Gradient (critic) updates in the whole run: updates_per_iter in every iteration that ends at or past
        the warm-up (iteration i, 1-based, ends at i * num_envs environment steps). On-policy: the rollouts."""
        if self.on_policy:
            return self.steps // self.rollout_steps
        iterations = self.steps // self.num_envs
        first_trained = max(1, -(-self.warmup_steps // self.num_envs))
        return max(0, iterations - first_trained + 1) * self.updates_per_iter

    def check_ranges(self) -> "TrainConfig":
        """ConfigError for a number the compiled program cannot hold (``check_number``; the seeds as uint32); the
        first check of ``validate``, and of ``resolve`` before it computes with the numbers."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in UNBOUNDED_INTS + ("seed",):
                continue
            for item in (value if isinstance(value, tuple) else (value,)):
                check_number(_flag(field.name), item)
        highest = UINT32_MAX - max(self.seeds - 1, 0)  # a negative seed is validate()'s (">= 0")
        if self.seed > highest:
            given = f" with --seeds {self.seeds}" if self.seeds > 1 else ""
            raise ConfigError(f"--seed {shown(self.seed)}{given} is out of range; valid: 0 to {highest} (the seeds "
                              "--seed .. --seed + --seeds - 1 are uint32 PRNG seeds)")
        return self

    def validate(self) -> "TrainConfig":
        """Raise ConfigError (one line) for a setting that cannot be run; return self otherwise."""
        self.check_ranges()
        check_declared(self)  # the algorithms' own fields, by their declared bounds
        if self.algo not in ALGOS:
            raise ConfigError(f"unknown --algo {self.algo!r}; valid: {', '.join(ALGOS)}")
        if self.env not in ENVS and not is_gymnasium_env(self.env):
            raise ConfigError(f"unknown --env {self.env!r}; valid: {', '.join(ENVS)}, or {GYMNASIUM_PREFIX}<id> for "
                              "one of Gymnasium's MuJoCo envs (gym:HalfCheetah-v5)")
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown --backend {self.backend!r}; valid: {', '.join(BACKENDS)}")
        resolve_backend(self.env, self.backend)
        algorithm = REGISTRY[self.algo]
        if self.pointgoal_full_obs and self.env not in POINTGOAL_ENVS:
            raise ConfigError(f"--pointgoal-full-obs applies to the PointGoal tasks only, not --env {self.env}; valid: "
                              f"{', '.join(POINTGOAL_ENVS)}")
        if algorithm.needs_cost and self.env not in POINTGOAL_ENVS:
            raise ConfigError(f"--algo {self.algo} learns from costs, and --env {self.env} has none; valid: "
                              f"{', '.join(POINTGOAL_ENVS)}")
        if self.safety_layer:
            if not algorithm.deterministic_actor:
                raise ConfigError(f"--safety-layer corrects a deterministic actor's actions, and --algo {self.algo} "
                                  f"has none; valid: {', '.join(a.name for a in REGISTRY.values() if a.deterministic_actor)}")
            if self.env not in SAFETY_LAYER_ENVS:
                raise ConfigError(f"--safety-layer needs the continuous constraint signals of a task with hazards, and "
                                  f"--env {self.env} has none; valid: {', '.join(SAFETY_LAYER_ENVS)}")
        for name in ("safety_pretrain_steps", "safety_pretrain_envs", "safety_fit_updates", "safety_batch_size"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"--{_flag(name)} must be a positive integer, got {getattr(self, name)}")
        if not self.safety_lr > 0:
            raise ConfigError(f"--safety-lr must be positive, got {self.safety_lr}")
        for name in ("safety_margin", "safety_lookahead"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"--{_flag(name)} must be >= 0, got {getattr(self, name)}")
        if not self.safety_hidden or any(h <= 0 for h in self.safety_hidden):
            raise ConfigError(f"--safety-hidden must be positive layer sizes, got {list(self.safety_hidden)}")
        if self.safety_layer and self.safety_batch_size > self.safety_pretrain_steps:
            raise ConfigError(f"--safety-batch-size {self.safety_batch_size} is larger than the pre-training's "
                              f"{self.safety_pretrain_steps} transitions (--safety-pretrain-steps)")
        if self.init_from is not None or self.init_parts != "actor,critic":
            parse_parts(self.init_parts)
        if self.cost_signal not in COST_SIGNALS:
            raise ConfigError(f"unknown --cost-signal {self.cost_signal!r}; valid: {', '.join(COST_SIGNALS)}")
        for name in ("steps", "seeds", "num_envs", "batch_size", "buffer_size", "eval_every", "eval_episodes",
                     "final_eval_episodes", "episode_length", "policy_delay", "num_critics"):
            value = getattr(self, name)
            if value <= 0:
                raise ConfigError(f"--{_flag(name)} must be a positive integer, got {value}")
        for name in ("warmup_steps", "checkpoint_every", "seed", "critic_action_layer", "actor_warmup_updates"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ConfigError(f"--{_flag(name)} must be >= 0, got {getattr(self, name)}")
        for name in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, name)
            if not sizes or any(h <= 0 for h in sizes):
                raise ConfigError(f"--{_flag(name)} must be positive layer sizes, got {list(sizes)}")
        if self.critic_action_layer > len(self.critic_hidden):
            raise ConfigError(f"--critic-action-layer {self.critic_action_layer} is past the critic's "
                              f"{len(self.critic_hidden)} hidden layers; valid: 0..{len(self.critic_hidden)}")
        if self.checkpoint_every and self.checkpoint_every % self.eval_every:
            raise ConfigError(f"--checkpoint-every {self.checkpoint_every} must be a multiple of --eval-every "
                              f"{self.eval_every} (checkpoints are taken between chunks); valid: for example "
                              f"{_multiple(self.checkpoint_every, self.eval_every)}, or 0 for none but the last")
        self._validate_on_policy() if self.on_policy else self._validate_off_policy()
        for check in algorithm.checks:  # the algorithm's own checks across its fields, named by its registry entry
            ALGORITHM_CHECKS[check](self)
        return self

    def _validate_on_policy(self) -> "TrainConfig":
        # Off-policy settings that an on-policy run would silently ignore, when they ask for something.
        for name, asked in (("per", self.per), ("init_from", self.init_from is not None),
                            ("actor_warmup_updates", self.actor_warmup_updates > 0)):
            if asked:
                raise ConfigError(f"--{_flag(name)} applies to the off-policy algorithms, not --algo {self.algo}")
        return self

    def _validate_off_policy(self) -> "TrainConfig":
        if self.per and not (0 <= self.per_alpha <= 1 and 0 <= self.per_beta_start <= 1 and self.per_beta_steps >= 0):
            raise ConfigError(f"prioritised replay needs --per-alpha and --per-beta-start in [0, 1] and --per-beta-steps "
                              f">= 0, got {self.per_alpha}, {self.per_beta_start}, {self.per_beta_steps}")
        if self.eval_every % self.num_envs:
            raise ConfigError(f"--eval-every {self.eval_every} must be a multiple of --num-envs {self.num_envs}; "
                              f"valid: for example {_multiple(self.eval_every, self.num_envs)}")
        if self.steps % self.num_envs:
            raise ConfigError(f"--steps {self.steps} must be a multiple of --num-envs {self.num_envs} (each iteration "
                              f"steps every env once); valid: for example {_multiple(self.steps, self.num_envs)}")
        if not (self.updates_per_step > 0 and math.isfinite(self.updates_per_step)):
            raise ConfigError(f"--updates-per-step must be positive, got {self.updates_per_step}")
        if abs(self.num_envs * self.updates_per_step - self.updates_per_iter) > 1e-9 or self.updates_per_iter < 1:
            raise ConfigError(f"--num-envs {self.num_envs} x --updates-per-step {self.updates_per_step} must be a "
                              "whole number of updates per iteration (>= 1)")
        if self.batch_size > self.replay_capacity:
            raise ConfigError(f"--batch-size {self.batch_size} is larger than the replay buffer "
                              f"({self.replay_capacity} transitions); valid: at most {self.replay_capacity}")
        if self.num_envs > self.replay_capacity:
            raise ConfigError(f"--num-envs {self.num_envs} is larger than the replay buffer ({self.replay_capacity})")
        if self.warmup_steps < self.batch_size:
            raise ConfigError(f"--warmup-steps {self.warmup_steps} must be at least --batch-size "
                              f"{self.batch_size}, so that no update samples a nearly empty buffer")
        if self.total_updates < 1:
            raise ConfigError(f"--warmup-steps {self.warmup_steps} leaves no gradient update in a run of "
                              f"{self.steps} steps; valid: below {self.steps - self.num_envs + 1} (for example "
                              f"--warmup-steps {short_warmup(self)}), or a longer --steps")
        if self.total_updates > INT32_MAX:  # the agents count their updates in int32 (INT32_MAX)
            raise ConfigError(f"--steps {self.steps} x --updates-per-step {self.updates_per_step:g} is "
                              f"{self.total_updates} gradient updates; valid: at most {INT32_MAX} (counted in int32)")
        return self


def _field_type(field: Field) -> Any:
    """The annotation of a declared field, from its default (and its choices): what the CLI parses it as."""
    if field.choices:
        return Literal[field.choices]
    if field.traced:
        return float | None if field.default is None else float
    if isinstance(field.default, tuple):
        return tuple[int, ...]
    return type(field.default)


def declared_fields(traced: bool) -> dict[str, Field]:
    """Every algorithm's own fields of one kind (registry.Field), by name; a name that two algorithms declare must
    be the same Field (SAC and SAC-Lag share theirs)."""
    fields: dict[str, Field] = {}
    for algorithm in ALGORITHMS:
        for field in algorithm.fields:
            if field.traced is not traced:
                continue
            if fields.setdefault(field.name, field) != field:
                raise TypeError(f"registry: {field.name} is declared twice, differently")
    return fields


# Each algorithm-declared field (registry.Field) by name, and the algorithms that declare it.
DECLARED = {**declared_fields(True), **declared_fields(False)}
DECLARED_BY: dict[str, tuple[str, ...]] = {
    name: tuple(a.name for a in ALGORITHMS if any(f.name == name for f in a.fields)) for name in DECLARED}


def is_foreign(name: str, algo: str) -> bool:
    """Whether ``name`` is a setting that other algorithms declare and ``algo`` does not (one it would ignore)."""
    return name in DECLARED_BY and algo not in DECLARED_BY[name]


def foreign_settings(algo: str, settings: dict[str, Any]) -> list[str]:
    """The names in ``settings`` that are foreign to ``algo`` (``is_foreign``) and set to other than their
    default."""
    return [name for name, value in settings.items() if is_foreign(name, algo) and value != DECLARED[name].default]


def _with_declared(shared: type, name: str) -> type:
    """``shared`` with every algorithm's own fields of its kind added (``declared_fields``); their docs and bounds
    are in each field's metadata."""
    traced = shared is SharedHParams
    own = [f.name for f in dataclasses.fields(shared)]
    extra = []
    for field in declared_fields(traced).values():
        if field.name in own:
            raise TypeError(f"registry: {field.name} is a shared field of {name}; an algorithm cannot declare it")
        extra.append((field.name, _field_type(field), dataclasses.field(default=field.default,
                                                                        metadata={"doc": field.doc, "field": field})))
    return dataclasses.make_dataclass(name, extra, bases=(shared,), frozen=True,
                                      namespace={"__doc__": shared.__doc__, "__module__": __name__})


HParams = _with_declared(SharedHParams, "HParams")
TrainConfig = _with_declared(SharedTrainConfig, "TrainConfig")


def check_declared(values: Any) -> None:
    """Each algorithm-declared field of ``values`` (an HParams or a TrainConfig) within its declared bounds."""
    for item in dataclasses.fields(values):
        field = item.metadata.get("field")
        if field is None:
            continue
        value, flag = getattr(values, item.name), "--" + _flag(item.name)
        if field.choices:
            if value not in field.choices:
                raise ConfigError(f"unknown {flag} {value!r}; valid: {', '.join(field.choices)}")
            continue
        if value is None or isinstance(value, (bool, tuple, str)):
            continue
        low_ok = field.low is None or (value >= field.low if field.low_closed else value > field.low)
        high_ok = field.high is None or (value <= field.high if field.high_closed else value < field.high)
        if field.at_most is not None and value > getattr(values, field.at_most):
            raise ConfigError(f"{flag} must be at most --{_flag(field.at_most)} ({getattr(values, field.at_most)}), "
                              f"got {value}")
        if not (low_ok and high_ok):
            left = "(-inf" if field.low is None else ("[" if field.low_closed else "(") + f"{field.low:g}"
            right = "inf)" if field.high is None else f"{field.high:g}" + ("]" if field.high_closed else ")")
            raise ConfigError(f"{flag} must be in {left}, {right}, got {shown(value) if isinstance(value, int) else value}")


def _check_chunked_search(train: TrainConfig) -> None:
    if train.search == "chunked" and train.spg_samples % train.search_rounds:
        raise ConfigError(f"--spg-samples {train.spg_samples} must be a multiple of --search-rounds "
                          f"{train.search_rounds} for the chunked search")


def _check_ppo_rollout(train: TrainConfig) -> None:
    rollout = train.rollout_steps
    shape = (f"num_envs {train.num_envs} x unroll_length {train.unroll_length} x unrolls_per_update "
             f"{train.unrolls_per_update} = {rollout}")
    if rollout % train.ppo_minibatches:
        raise ConfigError(f"--ppo-minibatches {train.ppo_minibatches} must divide an update's rollout of {shape} steps")
    for name in ("steps", "eval_every"):
        if getattr(train, name) % rollout:
            raise ConfigError(f"--{_flag(name)} {getattr(train, name)} must be a multiple of an update's rollout "
                              f"({shape} env steps); valid: for example {_multiple(getattr(train, name), rollout)}")


def _check_cost_indicator_only(train: TrainConfig) -> None:
    if train.cost_signal != "indicator":
        raise ConfigError(f"--algo {train.algo} learns from the cost indicator only, not --cost-signal "
                          f"{train.cost_signal}")


# The checks across an algorithm's own fields that its declared bounds cannot express, by the names its registry
# entry gives (Algorithm.checks); TrainConfig.validate calls those of the run's algorithm, after the shared ones.
ALGORITHM_CHECKS = {"chunked_search": _check_chunked_search, "ppo_rollout": _check_ppo_rollout,
                    "cost_indicator_only": _check_cost_indicator_only}
_unknown_checks = {c for a in ALGORITHMS for c in a.checks} - set(ALGORITHM_CHECKS)
if _unknown_checks:
    raise TypeError(f"registry: unknown checks {sorted(_unknown_checks)}; config.ALGORITHM_CHECKS has "
                    f"{sorted(ALGORITHM_CHECKS)}")


def parse_parts(text: str) -> tuple[str, ...]:
    """--init-parts' comma-separated names of what a run takes from --init-from's (registry.PART_NAMES)."""
    parts = tuple(p.strip() for p in text.split(",") if p.strip())
    unknown = [p for p in parts if p not in PART_NAMES]
    if unknown or not parts:
        raise ConfigError(f"--init-parts {text!r}: unknown part(s) {', '.join(unknown) or '(none given)'}; valid: "
                          f"a comma-separated list of {', '.join(PART_NAMES)}")
    return parts


def validate_hparams(hp: HParams) -> HParams:
    for field in dataclasses.fields(hp):  # first: every comparison below is then between finite numbers
        check_number(_flag(field.name), getattr(hp, field.name))
    check_declared(hp)  # the algorithms' own fields, by their declared bounds
    for name in ("actor_lr", "critic_lr", "tau"):
        if not getattr(hp, name) > 0:
            raise ConfigError(f"--{_flag(name)} must be positive, got {getattr(hp, name)}")
    if not 0 <= hp.gamma <= 1:
        raise ConfigError(f"--gamma must be in [0, 1], got {hp.gamma}")
    if hp.tau > 1:
        raise ConfigError(f"--tau must be in (0, 1], got {hp.tau}")
    if not hp.cost_limit >= 0:
        raise ConfigError(f"--cost-limit must be >= 0, got {hp.cost_limit}")
    for name in ("expl_decay_steps",):
        if not getattr(hp, name) >= 0:
            raise ConfigError(f"--{_flag(name)} must be >= 0 (0: the length of the run), got {getattr(hp, name)}")
    for name in ("expl_noise", "expl_noise_end", "target_noise", "target_noise_clip"):
        if getattr(hp, name) is not None and getattr(hp, name) < 0:
            raise ConfigError(f"--{_flag(name)} must be >= 0, got {getattr(hp, name)}")
    return hp


def _flag(name: str) -> str:
    return name.replace("_", "-")


def _multiple(value: int, of: int) -> int:
    """The nearest positive multiple of ``of`` to ``value`` (the value an error message suggests)."""
    return max(of, int(round(value / of)) * of)


def short_warmup(train: TrainConfig) -> int:
    """The warm-up a too-short run gets: a tenth of it, at least a batch, a whole number of iterations."""
    n = train.num_envs
    return max(-(-train.batch_size // n) * n, (train.steps // 10) // n * n)


# Per-algorithm defaults (spgjax/registry.py, with their sources), applied under anything the user sets.
ALGO_DEFAULTS: dict[str, dict[str, Any]] = {a.name: dict(a.defaults) for a in ALGORITHMS}
# The per-env ones over them: algorithm -> env -> settings (--help lists them beside ALGO_DEFAULTS').
ENV_DEFAULTS: dict[str, dict[str, dict[str, Any]]] = {a.name: {e: dict(d) for e, d in a.env_defaults.items()}
                                                      for a in ALGORITHMS if a.env_defaults}

TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig))
HPARAM_FIELDS = tuple(f.name for f in dataclasses.fields(HParams))
# Schedule lengths whose default (0) is the length of the run; a preset's fixed value is capped to it.
RUN_LENGTH_FIELDS = ("sigma2_decay_steps", "per_beta_steps", "expl_decay_steps", "kappa_decay_steps")


def run_lengths(train: TrainConfig) -> dict[str, float]:
    """The length of the run in the unit of each schedule of RUN_LENGTH_FIELDS (at least 1)."""
    updates = max(1, train.total_updates)
    return {"sigma2_decay_steps": float(updates), "per_beta_steps": updates, "kappa_decay_steps": float(updates),
            "expl_decay_steps": float(max(1, train.steps - train.warmup_steps))}


def _given_or(value, length):
    return value if value > 0 else length


def with_run_defaults(train: TrainConfig, hparams: HParams, given_or=_given_or) -> tuple[TrainConfig, HParams]:
    """The configs with each "follows the run" default filled in: a schedule length of 0 becomes the length of
    the run (``run_lengths``) and an unset --expl-noise-end becomes --expl-noise (constant noise).

    ``given_or(value, length)``: a traced schedule length where it is set (> 0), else the run's. The default is
    Python's; a loop whose hyperparameters may be traced (an init jitted or vmapped over them) passes jnp.where's,
    so that both fill the defaults by this one rule."""
    lengths = run_lengths(train)
    # Only the run's own schedules: another algorithm's keeps its default, which resolve reads as no choice.
    own = [k for k in RUN_LENGTH_FIELDS if not is_foreign(k, train.algo)]
    train_changes = {k: lengths[k] for k in own if k in TRAIN_FIELDS and not getattr(train, k)}
    hp_changes = {k: given_or(getattr(hparams, k), lengths[k]) for k in own if k in HPARAM_FIELDS}
    if hparams.expl_noise_end is None:
        hp_changes["expl_noise_end"] = hparams.expl_noise
    return dataclasses.replace(train, **train_changes), dataclasses.replace(hparams, **hp_changes)


def resolve(overrides: dict[str, Any], preset: dict[str, Any] | None = None,
            notes: list[str] | None = None) -> tuple[TrainConfig, HParams]:
    """Build the configs: dataclass defaults < the algorithm's defaults < ``preset`` < ``overrides``.

    Schedule lengths (RUN_LENGTH_FIELDS) follow the run unless set: a value given in ``overrides`` is used as
    it is, a preset's (a thesis table's, written for runs of millions of steps) only up to the length of this
    run, so a shortened run still anneals; the default (0) is the length of the run. The result has every
    such default filled in, so config.json says what ran. A warm-up not given in ``overrides`` that would
    leave no update is shortened to a tenth of the run, with a line appended to ``notes``.
    """
    preset = preset or {}
    algo = overrides.get("algo") or preset.get("algo") or TrainConfig.algo
    if algo not in ALGOS:
        raise ConfigError(f"unknown --algo {algo!r}; valid: {', '.join(ALGOS)}")
    if preset.get("algo") and algo != preset["algo"]:
        # A preset's settings are its algorithm's (a table's sigma^2, M, delay...): under another algorithm they
        # would be another method's, applied unchecked.
        raise ConfigError(f"the preset is for --algo {preset['algo']}, not --algo {algo}; drop --algo, or choose a "
                          f"preset of {algo}")
    given = {k: v for k, v in overrides.items() if v is not None}
    foreign = foreign_settings(algo, given)
    if foreign:  # one of another algorithm's settings would be recorded in config.json and have no effect
        name = foreign[0]
        raise ConfigError(f"--{_flag(name)} is a setting of {', '.join(DECLARED_BY[name])}, not of --algo {algo}; "
                          f"drop it")
    env = given.get("env") or preset.get("env") or TrainConfig.env
    merged = {**defaults_for(algo, env), **preset, **given}
    unknown = set(merged) - set(TRAIN_FIELDS) - set(HPARAM_FIELDS)
    if unknown:
        raise ConfigError(f"unknown settings {sorted(unknown)}")
    for key in ("actor_hidden", "critic_hidden", "safety_hidden"):
        if key in merged:
            merged[key] = tuple(int(h) for h in merged[key])
    train = TrainConfig(**{k: v for k, v in merged.items() if k in TRAIN_FIELDS}).check_ranges()
    sizes_valid = train.num_envs > 0 and train.steps > 0 and train.batch_size > 0  # else validate() says which
    if "warmup_steps" not in given and sizes_valid and not train.on_policy and train.warmup_steps >= train.batch_size \
            and train.total_updates < 1:
        # The warm-up of a table or an algorithm's default (10,000-50,000 steps, set for runs of a million)
        # would leave a short run without a single update: it is shortened, and the caller says so. One given
        # on the command line is the user's choice and stays an error (TrainConfig.validate).
        merged["warmup_steps"] = short_warmup(train)
        if notes is not None:
            notes.append(f"the warm-up of {train.warmup_steps} steps would leave no gradient update in a run of "
                         f"{train.steps} steps; it is shortened to {merged['warmup_steps']} (a tenth of the run); "
                         "set --warmup-steps to choose")
        train = TrainConfig(**{k: v for k, v in merged.items() if k in TRAIN_FIELDS})
    train = train.validate()
    lengths = run_lengths(train)
    for key in RUN_LENGTH_FIELDS:
        if key not in given and preset.get(key):
            merged[key] = type(lengths[key])(min(preset[key], lengths[key]))
    train = TrainConfig(**{k: v for k, v in merged.items() if k in TRAIN_FIELDS})
    for key, value in merged.items():  # an int (config.json, a preset) too large for float() itself
        if key in HPARAM_FIELDS and isinstance(value, int) and abs(value) > FLOAT32_MAX:
            raise ConfigError(f"--{_flag(key)} {shown(value)} is out of range; valid: at most {FLOAT32_MAX:.4g} in "
                              "magnitude (the compiled program holds it in float32)")
    hparams = HParams(**{k: (None if v is None else float(v)) for k, v in merged.items() if k in HPARAM_FIELDS})
    hparams = validate_hparams(hparams)
    train, hparams = with_run_defaults(train.validate(), hparams)
    if notes is not None and train.eval_every > train.steps:
        notes.append(f"--eval-every {train.eval_every} is longer than the run's {train.steps} steps: the run is one "
                     "chunk, evaluated once, at its end")
    return train, hparams


def to_dict(train: TrainConfig, hparams: HParams) -> dict[str, Any]:
    return {"train": dataclasses.asdict(train), "hparams": dataclasses.asdict(hparams)}


def from_dict(data: dict[str, Any]) -> tuple[TrainConfig, HParams]:
    """config.json's configs. It records every field, other algorithms' own ones at the defaults of the version
    that wrote it; those are left out, as they did nothing, so a later default cannot make it unreadable."""
    settings = {**data["train"], **data["hparams"]}
    algo = settings.get("algo", TrainConfig.algo)
    return resolve({k: v for k, v in settings.items() if not is_foreign(k, algo)})
