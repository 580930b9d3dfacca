"""One registry from an algorithm's name to what spgjax needs of it: its defaults, its training loop, its agent.

The CLI's choices and help, ``config.resolve``'s per-algorithm defaults, ``spgjax.build.make_train`` (the
runner's, policy loading's and the library's one way to build a run) and the tests' parametrisations all read it,
so a new algorithm is one ``Algorithm`` entry here plus its agent module. This module is data and imports nothing
of spgjax's (so the configuration below the agents can read it, and the CLI rejects bad input before JAX starts):
the loop and the agent factory are named by "module:function" and imported by ``spgjax.build`` when a run is built.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, Mapping


@dataclasses.dataclass(frozen=True)
class Field:
    """A setting that an algorithm brings with it: config.py adds it to HParams (``traced``: vmappable, changeable by
    --resume) or to TrainConfig (static: changing it recompiles), run.py gives it a flag (--alpha-lr for
    ``alpha_lr``) whose help is ``doc``, and config.resolve checks it against its bounds. An algorithm's own
    settings are declared here with the algorithm, so adding one touches neither config.py nor the CLI. Two
    algorithms that share a setting (SAC and SAC-Lag) declare the same Field."""

    name: str
    default: Any
    doc: str
    traced: bool = True
    # The valid range of a number: above ``low`` (at least ``low`` where ``low_closed``), below ``high`` (at most
    # ``high`` where ``high_closed``); None: unbounded on that side. ``choices``: the valid values of a string.
    low: float | None = None
    low_closed: bool = True
    high: float | None = None
    high_closed: bool = True
    choices: tuple[str, ...] | None = None
    at_most: str | None = None  # another field of the same kind that bounds it above (sigma^2's end, its start)


@dataclasses.dataclass(frozen=True)
class Algorithm:
    name: str
    summary: str  # one line for --help: what it is and where the thesis has it
    family: Literal["off-policy", "on-policy"]  # which training loop runs it (LOOPS)
    factory: str  # "module:function" of its agent factory, (config, env, seed_axis) -> Agent
    # Settings applied under anything the user sets explicitly (config.resolve), with their sources commented.
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    needs_cost: bool = False  # it learns from the env's costs (a constrained env only)
    deterministic_actor: bool = True  # an actor mu(s) whose actions a Safety Layer can correct (--safety-layer)
    # Per-env settings over ``defaults`` (and under a preset and anything the user sets): env name -> settings.
    env_defaults: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    # What --init-parts can take from (or give to) its runs: part -> the dotted paths of the part's parameters in
    # its agent state (spgjax/transfer.py reads them there and in a source run's checkpoint).
    parts: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=lambda: REWARD_PARTS)
    # The settings it adds to the configuration (``Field``), beyond the shared ones of config.py.
    fields: tuple[Field, ...] = ()
    # Checks across its own fields that their bounds cannot express, by name (config.ALGORITHM_CHECKS).
    checks: tuple[str, ...] = ()
    # Its critic learns an entropy-regularised value (Q plus the policy's entropy bonus, SAC's soft Q), not the
    # expected return that the probe environments' analytic values give (tests/test_probes.py).
    soft_values: bool = False

    @property
    def trainer(self) -> str:
        """"module:function" of its training loop, (config, env, agent, seed_axis) -> training.base.Trainer."""
        return LOOPS[self.family]


# Each family's training loop: the off-policy one collects into a replay buffer and updates from it; the on-policy
# one learns from each rollout and drops it.
LOOPS = {"off-policy": "spgjax.training.offpolicy:make_trainer", "on-policy": "spgjax.training.onpolicy:make_trainer"}

# The reward side's networks and their targets (agents.offpolicy.AgentState); a cost-aware state wraps them in
# its field ``agent`` beside its cost critic (agents.cost_critic.make_cost_aware).
REWARD_PARTS = {"actor": ("actor_params", "target_actor_params"), "critic": ("critic_params", "target_critic_params")}
COST_AWARE_PARTS = {**{part: tuple(f"agent.{path}" for path in paths) for part, paths in REWARD_PARTS.items()},
                    "cost_critic": ("cost_critic.params", "cost_critic.target_params")}
PART_NAMES = tuple(COST_AWARE_PARTS)

# The choice lists of the static settings, their one source: the Fields below and config.py's Literal
# annotations (the CLI's metavars and the checks) read these, and config.py re-exports them.
SEARCH_MODES = ("sequential", "parallel", "chunked")
SEARCH_CRITICS = ("q1", "min")
SPGR_NORMALIZERS = ("q_astar", "q_mu")
LAMBDA_METHODS = ("adam", "pid")
COST_TESTS = ("relative", "threshold", "literal")  # Safe-SPG's readings of eq. 5.11
SAFE_OBJECTIVES = ("dpg", "spg", "spgr")

# The SPG family's own settings (SPG, SPG+TD3, SPGR+TD3, Safe-SPG): the search and its variance schedule.
_SPG_FIELDS = (
    Field("sigma2_start", 1.0,
          "SPG search: initial variance sigma^2 of the Gaussian perturbations (Table 7.2: 1.0; Tables 7.5, 7.6: "
          "0.7).", low=0.0, low_closed=False),
    Field("sigma2_end", 0.01,
          "SPG search: final variance sigma^2 (thesis chapter 4: 1 -> 0.01).", low=0.0, low_closed=False,
          at_most="sigma2_start"),
    Field("sigma2_decay_steps", 0.0,
          "SPG search: gradient updates over which sigma^2 decays linearly to --sigma2-end (0: the run's number of "
          "gradient updates, so it anneals \"over the course of training\", chapter 4; a preset's table value, "
          "6,000,000 in Tables 7.3, 7.5, 7.6, applies where the run has that many updates).", low=0.0),
    Field("spgr_alpha", 2.5,
          "SPGR+TD3: alpha of eq. 7.2, lambda = alpha / mean |Q| (Table 7.6: 2.5).", low=0.0, low_closed=False),
    Field("spg_samples", 8,
          "SPG search: number M of Gaussian candidates per state (Table 7.2: 8, 12, 16).", traced=False, low=1),
    Field("search", "sequential",
          "SPG search mode: sequential hill climbing (thesis Alg. 4), parallel (all M around the start, one B x M "
          "critic call), chunked (K rounds of M/K).", traced=False, choices=SEARCH_MODES),
    Field("search_rounds", 2,
          "SPG chunked search: number of rounds K (M must be a multiple of K).", traced=False, low=1),
    Field("search_unroll", True,
          "SPG search: unroll its rounds into straight-line code, which makes the update faster with the same "
          "results to float rounding (benchmarks/RESULTS.md); --no-search-unroll keeps XLA's rolled loop, which "
          "compiles a little faster for large M.", traced=False),
    Field("search_critic", "q1",
          "SPG search with twin critics: score candidates by Q1 or by min(Q1, Q2).",
          traced=False, choices=SEARCH_CRITICS),
    Field("spgr_normalizer", "q_astar",
          "SPGR+TD3: lambda's normaliser, mean |Q(s, a*)| (eq. 7.2) or mean |Q(s, mu(s))| (TD3+BC, the reference "
          "code).", traced=False, choices=SPGR_NORMALIZERS),
)
# The cost-aware algorithms' own settings: the cost critic's (every cost-aware agent's), then the Lagrange
# multiplier's (the Lagrangian methods'; Safe-SPG has none).
_COST_FIELDS = (
    Field("cost_gamma", 0.99,
          "Cost critic: discount gamma_c of its target y_c = c + gamma_c (1 - d) Q^c'(s', mu'(s')) (the Lagrangian "
          "baselines: 0.99).", low=0.0, high=1.0, high_closed=False),
    Field("cost_critic_lr", 1e-3,
          "Cost critic: Adam learning rate (OmniSafe's off-policy Lagrangian methods: 1e-3).",
          low=0.0, low_closed=False),
)
_MULTIPLIER_FIELDS = (
    Field("lambda_init", 0.0,
          "Lagrangian methods: the multiplier's initial value (OmniSafe's TD3-Lag and DDPG-Lag on PointGoal: 0).",
          low=0.0),
    Field("lambda_lr", 5e-7,
          "Lagrangian methods: Adam learning rate of the multiplier, stepped once per iteration (one step of the "
          "--num-envs envs) after the warm-up on the loss -lambda (J_c - d), J_c the mean cost of the last 10 "
          "finished training episodes (OmniSafe's PointGoal1 setting: 5e-7).", low=0.0, low_closed=False),
    Field("pid_kp", 0.1,
          "Lagrangian methods with --lambda-method pid: the proportional gain K_p (Stooke et al. 2020 and "
          "OmniSafe's CPPOPID: 0.1).", low=0.0),
    Field("pid_ki", 0.01,
          "Lagrangian methods with --lambda-method pid: the integral gain K_i (0.01, as there).", low=0.0),
    Field("pid_kd", 0.01,
          "Lagrangian methods with --lambda-method pid: the derivative gain K_d (0.01, as there).", low=0.0),
    Field("lambda_method", "adam",
          "Lagrangian methods: how lambda follows the recent episode cost J_c: adam (a gradient step on -lambda "
          "(J_c - d) every iteration, one step of the --num-envs envs; OmniSafe's form) or pid (Stooke et al. "
          "2020's PID controller, lambda = max(0, K_p e + I + K_d max(0, J_c - J_c_prev)) with e = J_c - d, updated"
          " at each iteration where a training episode ended).", traced=False, choices=LAMBDA_METHODS),
)
# The settings of the cost critic Q^c(s, a) that the off-policy cost-aware agents share (agents.cost_critic): the
# Lagrangian methods, Safe-SPG and SAC-Lag, beside the cost fields above. PPO-Lag's cost value is its own.
_COST_CRITIC_FIELDS = (
    Field("cost_critics", 1,
          "Cost critic: how many networks, each fitted on y_c with Q^c' the largest of their targets' values at "
          "(s', mu'(s')); the agents read the first. 1 is OmniSafe's. 2 is the mirror of TD3's clipped double Q: an "
          "actor that minimises Q^c moves to the actions it underrates, and the largest of two estimates counters "
          "that.",
          traced=False, low=1),
    Field("cost_critic_floor", False,
          "Cost critic: bootstrap from max(Q^c'(s', mu'(s')), 0) (not OmniSafe's, nor the thesis'). Costs are at "
          "least 0, so a negative Q^c' is the critic's own error, and a bootstrap from it spreads it; an actor that "
          "minimises Q^c seeks such errors out. For cost signals "
          "that are at least 0, as PointGoal's are.", traced=False),
)
# Safe-SPG's own settings: the search's cost test, its margins and the actor's objective.
_SAFE_SPG_FIELDS = (
    Field("safe_delta1", 0.05,
          "Safe-SPG: delta1 at the start of the run, how much lower than the current best's Q a candidate's Q may "
          "be and still be accepted (thesis 7.4.2: 0.05 at stage 1, 0.09 at stage 2). delta1 = kappa delta2 (eq. "
          "5.10) with delta2 fixed at --safe-delta1 / --kappa-start, so delta1 falls with kappa.", low=0.0),
    Field("kappa_start", 0.9,
          "Safe-SPG: kappa of delta1 = kappa delta2 (eq. 5.10) at the start, falling linearly to --kappa-end over "
          "--kappa-decay-steps (thesis 7.4.2: 0.9 -> 0.5).", low=0.0, low_closed=False, high=1.0),
    # kappa_end may be 0, outside the thesis' kappa in (0, 1): with the threshold test the reward margin delta1 buys
    # no lower cost (a candidate under the threshold need not cost less than the best), and on PointGoal1 a margin
    # of 0.05 exceeds what the critic's Q varies over the search's reach, so a* drifts to actions the critic rates
    # no better than mu(s) (experiments/safe_search_probe.py). kappa_end 0 with --kappa-decay-steps 1 removes it.
    Field("kappa_end", 0.5,
          "Safe-SPG: kappa at the end of its decay (thesis 7.4.2: 0.5). 0 takes the reward margin delta1 to 0; with "
          "--kappa-decay-steps 1 a candidate must beat the best so far from the first update, as in SPG's search, "
          "and delta2 (the cost test's margin or threshold) is unchanged.", low=0.0, at_most="kappa_start"),
    Field("kappa_decay_steps", 0.0,
          "Safe-SPG: gradient updates over which kappa falls to --kappa-end (0: the run's number of gradient "
          "updates, \"through the course of training\", thesis 7.4.2).", low=0.0),
    Field("cost_test", "threshold",
          "Safe-SPG: the search's cost test of a candidate against the current best, Q^c(s, cand) < delta2 "
          "(threshold, the default: the lowest cost in the PointGoal1 ablation), Q^c(s, cand) < Q^c(s, best) - "
          "delta2 (relative), or Q^c(s, cand) < Q(s, best) - delta2 (literal: eq. 5.11 as the thesis prints it, a "
          "cost value against a reward value).", traced=False, choices=COST_TESTS),
    Field("safe_objective", "spg",
          "Safe-SPG: the actor's objective, SPG's regression onto the safe a* (spg, eq. 4.3, the default: the "
          "lowest cost in the PointGoal1 ablation), SPGR's (spgr, eq. 7.1), or DDPG's max Q(s, mu(s)) (dpg, eq. "
          "5.12 as the thesis presents it: the searched a* then does not enter the actor's loss).",
          traced=False, choices=SAFE_OBJECTIVES),
)

_OFF_POLICY = "spgjax.agents.offpolicy:make_agent"
_LAGRANGIAN = "spgjax.agents.lagrangian:make_agent"

# Sources: thesis Table 7.2 and Alg. 3 for DDPG (400-300 networks, action joining the critic after its first
# layer, Adam 1e-4, batch 64); thesis 3.1.5 / Fujimoto et al. 2018 for TD3 (256-256, twin critics, delay 2,
# smoothing 0.2 / 0.5, 3e-4). The warm-up is Table 7.2's 10,000 (the TrainConfig default) unless a table says
# otherwise.
_DDPG = dict(actor_hidden=(400, 300), critic_hidden=(400, 300), critic_action_layer=1, num_critics=1, policy_delay=1,
             target_smoothing=False, batch_size=64, actor_lr=1e-4, critic_lr=1e-4)
_TD3 = dict(actor_hidden=(256, 256), critic_hidden=(256, 256), critic_action_layer=0, num_critics=2, policy_delay=2,
            target_smoothing=True, batch_size=256, actor_lr=3e-4, critic_lr=3e-4)
ALGORITHMS: tuple[Algorithm, ...] = (
    Algorithm("ddpg", "DDPG (thesis Alg. 3)", "off-policy", _OFF_POLICY, _DDPG),
    Algorithm("td3", "TD3 (thesis 3.1.5)", "off-policy", _OFF_POLICY, _TD3),
    # SPG-OffGE: DDPG's networks and critic (Table 7.2: Adam 1e-4, batch 64, M = 8, sigma^2 from 1.0, gamma
    # 0.99, 10,000 warm-up steps); expl_noise is the lambda of Alg. 5 line 4 (a = clip(mu(s) + lambda eps)).
    Algorithm("spg", "SPG-OffGE (thesis Alg. 4-5)", "off-policy", _OFF_POLICY, dict(
        actor_hidden=(400, 300), critic_hidden=(400, 300), critic_action_layer=1, num_critics=1, policy_delay=1,
        target_smoothing=False, batch_size=64, actor_lr=1e-4, critic_lr=1e-4, spg_samples=8, sigma2_start=1.0),
              checks=("chunked_search",), fields=_SPG_FIELDS),
    # SPG+TD3 and SPGR+TD3: TD3's critic machinery with Table 7.6 (256-256, Adam 1e-4, batch 64, M = 8, sigma^2
    # 0.7, 50,000 warm-up steps). Target smoothing off: SPG's exploration "replaces the clipped noise addition
    # of TD3" (7.3.2). Table 7.6 lists gamma in {0.95, 0.99}: SPGR+TD3 takes 0.95, the variant Table 7.7
    # reports; the thesis does not say which gamma its one SPG+TD3 run used, so it keeps Table 7.2's 0.99.
    Algorithm("spg-td3", "SPG+TD3 (thesis 7.3.2)", "off-policy", _OFF_POLICY, dict(
        actor_hidden=(256, 256), critic_hidden=(256, 256), critic_action_layer=0, num_critics=2, policy_delay=2,
        target_smoothing=False, batch_size=64, actor_lr=1e-4, critic_lr=1e-4, spg_samples=8, sigma2_start=0.7,
        warmup_steps=50_000, gamma=0.99), checks=("chunked_search",), fields=_SPG_FIELDS),
    Algorithm("spgr-td3", "SPGR+TD3 (thesis eq. 7.1-7.2)", "off-policy", _OFF_POLICY, dict(
        actor_hidden=(256, 256), critic_hidden=(256, 256), critic_action_layer=0, num_critics=2, policy_delay=2,
        target_smoothing=False, batch_size=64, actor_lr=1e-4, critic_lr=1e-4, spg_samples=8, sigma2_start=0.7,
        warmup_steps=50_000, gamma=0.95), checks=("chunked_search",), fields=_SPG_FIELDS),
)
ALGORITHMS += (
    # The field's off-policy safe baselines (OmniSafe's DDPGLag and TD3Lag; not in the thesis): the reward
    # algorithm's networks and settings, a cost critic with gamma_c 0.99, and a Lagrange multiplier.
    Algorithm("ddpg-lag", "DDPG-Lag (DDPG with a cost critic and a Lagrange multiplier; OmniSafe)", "off-policy",
              _LAGRANGIAN, _DDPG, needs_cost=True, parts=COST_AWARE_PARTS,
              fields=_COST_FIELDS + _MULTIPLIER_FIELDS + _COST_CRITIC_FIELDS),
    Algorithm("td3-lag", "TD3-Lag (TD3 with a cost critic and a Lagrange multiplier; OmniSafe)", "off-policy",
              _LAGRANGIAN, _TD3, needs_cost=True, parts=COST_AWARE_PARTS,
              fields=_COST_FIELDS + _MULTIPLIER_FIELDS + _COST_CRITIC_FIELDS),
)
ALGORITHMS += (
    # Safe-SPG (thesis 5.4.2.1, Alg. 6) with SPG's networks and critic (Table 7.2) and the settings of its
    # experiments (7.4.2): M = 16, gamma_c 0.4 (the best of 0.4 / 0.55 / 0.65 at stage 1, and "preferably less
    # than 0.5" at level 2), delta1 0.05 and actor lr 1e-3 (stage 1, the thesis' first Safe-SPG stage).
    Algorithm("safe-spg", "Safe-SPG (thesis Alg. 6): SPG's search with a cost critic's test", "off-policy",
              "spgjax.agents.safe_spg:make_agent", dict(
                  actor_hidden=(400, 300), critic_hidden=(400, 300), critic_action_layer=1, num_critics=1,
                  policy_delay=1, target_smoothing=False, batch_size=64, actor_lr=1e-3, critic_lr=1e-4,
                  spg_samples=16, sigma2_start=1.0, cost_gamma=0.4, safe_delta1=0.05), needs_cost=True,
              parts=COST_AWARE_PARTS, checks=("chunked_search",),
              fields=_SPG_FIELDS + _COST_FIELDS + _COST_CRITIC_FIELDS + _SAFE_SPG_FIELDS),
)

# PPO's and PPO-Lag's own settings (config.py adds them to TrainConfig and HParams; the CLI gives each a flag).
_PPO_FIELDS = (
    Field("gae_lambda", 0.95,
          "PPO: lambda of generalised advantage estimation (Brax and OmniSafe: 0.95).", low=0.0, high=1.0),
    Field("ppo_clip", 0.2,
          "PPO: epsilon of the clipped surrogate, and of the value clip with --ppo-value-clip (OmniSafe: 0.2; "
          "Brax's locomotion settings: 0.3).", low=0.0, low_closed=False),
    Field("value_coef", 0.5,
          "PPO: weight of the value loss, 1/2 mean (V - R)^2, beside the surrogate (Brax: 0.5).", low=0.0),
    Field("entropy_coef", 0.0,
          "PPO: weight of the policy's entropy bonus (OmniSafe: 0; Brax: 1e-3 on halfcheetah, 1e-2 on ant).", low=0.0),
    Field("max_grad_norm", 0.0,
          "PPO: each network's gradient is clipped to this global norm before Adam (OmniSafe: 40); 0 clips nothing "
          "(Brax's locomotion settings).", low=0.0),
    Field("target_kl", 0.0,
          "PPO: once an epoch ends with the mean approximate KL(old || new) of its minibatches above this, the "
          "rollout's remaining epochs are skipped (OmniSafe's kl_early_stop: 0.02); 0 runs every epoch (Brax).",
          low=0.0),
    Field("reward_scale", 1.0,
          "PPO: the rewards are multiplied by this before GAE (Brax's reward_scaling: 10 on ant, 1 on halfcheetah);"
          " logged returns are unscaled.", low=0.0, low_closed=False),
    Field("unroll_length", 5,
          "PPO: steps of every env in one unroll; GAE runs over each unroll and bootstraps at its end from V(s') "
          "(Brax: 5 on ant, 20 on halfcheetah).", traced=False, low=1),
    Field("unrolls_per_update", 1,
          "PPO: unrolls collected one after another before each update, so that an update learns from num_envs x "
          "unroll_length x this steps (Brax's batch_size x num_minibatches trajectories: 16 unrolls of 4096 envs on"
          " ant, 8 of 2048 on halfcheetah).", traced=False, low=1),
    Field("ppo_epochs", 4,
          "PPO: passes over each update's rollout (Brax's num_updates_per_batch: 4 on ant, 8 on halfcheetah; "
          "OmniSafe's update_iters: 40, cut short by --target-kl).", traced=False, low=1),
    Field("ppo_minibatches", 32,
          "PPO: shuffled minibatches per pass; the rollout's steps must be a multiple of it (Brax: 32).",
          traced=False, low=1),
    Field("ppo_value_clip", False,
          "PPO: clip the value loss around the rollout's values at --ppo-clip (baselines' ppo2 form; off in Brax "
          "and OmniSafe).", traced=False),
    Field("normalize_obs", True,
          "PPO: running observation normalisation, its statistics kept in the training state and the checkpoint "
          "(Brax, OmniSafe: on).", traced=False),
    Field("anneal_lr", False,
          "PPO: the actor's learning rate falls linearly to 0 over the run (OmniSafe's linear_lr_decay: on for "
          "PointGoal; Brax's locomotion settings: off).", traced=False),
)
# PPO's defaults: Brax's published PPO settings for its locomotion envs (its training notebook), ant's as the
# algorithm's own: policy 4 x 32, value 5 x 256, 4096 envs, unrolls of 5 steps, an update every 16 unrolls
# (Brax's batch_size 2048 x num_minibatches 32 trajectories), 4 epochs of 32 minibatches, gamma 0.97, Adam 3e-4,
# entropy 1e-2, clip 0.3, reward scaling 10, observation normalisation, no gradient clipping or lr annealing.
# Run lengths are Brax's rounding of its 50M steps: ceil(50M / ((num_evals - 1) x steps per update)) updates
# between evaluations (ant: 17 of 327,680 steps, 9 evaluations, 50,135,040 steps). Brax's PPO differs in two
# ways that are not settings: its actions are tanh-squashed (spgjax clips, agents/ppo.py says why) and its
# hidden layers are swish (spgjax: tanh, OmniSafe's and CleanRL's).
_PPO_ROLLOUT = 4096 * 5 * 16
_PPO = dict(actor_hidden=(32,) * 4, critic_hidden=(256,) * 5, num_envs=4096, unroll_length=5, unrolls_per_update=16,
            ppo_epochs=4, ppo_minibatches=32, gamma=0.97, actor_lr=3e-4, critic_lr=3e-4, entropy_coef=1e-2,
            ppo_clip=0.3, reward_scale=10.0, max_grad_norm=0.0, target_kl=0.0, normalize_obs=True, anneal_lr=False,
            eval_every=17 * _PPO_ROLLOUT, steps=153 * _PPO_ROLLOUT)
# halfcheetah (Brax): 2048 envs, unrolls of 20, batch 512 x 32 minibatches (8 unrolls), 8 epochs, gamma 0.95,
# entropy 1e-3, reward scaling 1; 20 evaluations: 9 updates of 327,680 steps between them, 171 in all.
_PPO_HALFCHEETAH = dict(num_envs=2048, unroll_length=20, unrolls_per_update=8, ppo_epochs=8, gamma=0.95,
                        entropy_coef=1e-3, reward_scale=1.0, eval_every=9 * 327_680, steps=171 * 327_680)
# PointGoal (OmniSafe's PPO and PPOLag on Safety-Gymnasium): 64-64 tanh networks, Adam 3e-4 for each, gamma 0.99,
# GAE 0.95, clip 0.2, no entropy bonus, gradient norm 40, 40 epochs cut short at KL 0.02, linear decay of the
# actor's rate, about 10M steps. OmniSafe learns from 20,000 steps per update in minibatches of 64, which do not
# divide: spgjax takes 32 envs x 640 steps = 20,480 (320 minibatches of 64), 489 updates (10,014,720 steps),
# evaluated after every update (the thesis evaluates its safety runs every 10,000 steps).
_PPO_POINTGOAL = dict(actor_hidden=(64, 64), critic_hidden=(64, 64), num_envs=32, unroll_length=640,
                      unrolls_per_update=1, ppo_epochs=40, ppo_minibatches=320, gamma=0.99, gae_lambda=0.95,
                      actor_lr=3e-4, critic_lr=3e-4, entropy_coef=0.0, ppo_clip=0.2, reward_scale=1.0,
                      max_grad_norm=40.0, target_kl=0.02, anneal_lr=True, eval_every=20_480, steps=489 * 20_480)
ALGORITHMS += (
    Algorithm("ppo", "PPO (thesis 3.1.2, the on-policy reference of Table 7.7)", "on-policy",
              "spgjax.agents.ppo:make_agent", _PPO, deterministic_actor=False, parts={}, fields=_PPO_FIELDS,
              checks=("ppo_rollout",), env_defaults={"halfcheetah": _PPO_HALFCHEETAH, "pointgoal0": _PPO_POINTGOAL,
                            "pointgoal1": _PPO_POINTGOAL, "pointgoal2": _PPO_POINTGOAL}),
)
ALGORITHMS += (
    # PPO-Lag (OmniSafe's PPOLag; not in the thesis): PPO's settings with a cost value function and a Lagrange
    # multiplier from lambda_init 0.001, stepped by Adam at 0.035 once per update (OmniSafe's PPOLag), the cost
    # value network at Adam 3e-4 as OmniSafe's critics.
    Algorithm("ppo-lag", "PPO-Lag (PPO with a cost value function and a Lagrange multiplier; OmniSafe)", "on-policy",
              "spgjax.agents.ppo:make_agent", dict(_PPO, lambda_init=0.001, lambda_lr=0.035, cost_critic_lr=3e-4),
              needs_cost=True, deterministic_actor=False, parts={},
              fields=_PPO_FIELDS + _COST_FIELDS + _MULTIPLIER_FIELDS,
              checks=("ppo_rollout", "cost_indicator_only"),
              env_defaults={env: _PPO_POINTGOAL for env in ("pointgoal0", "pointgoal1", "pointgoal2")}),
)

# SAC's defaults: CleanRL's sac_continuous_action (256-256 ReLU networks, Adam 3e-4 for the actor and 1e-3 for the
# twin critics and the temperature, batch 256, learning_starts 5,000, gamma 0.99, tau 0.005 every update), the
# action joining the critic at its input. policy_delay 1 and no target smoothing: SAC steps its actor at every
# update (agents/sac.py says why CleanRL's policy_frequency 2 is the same count) and has no target actor, so these
# two, written here for config.json to say what ran, are not read (nor --expl-noise*: SAC samples its own policy).
_SAC = dict(actor_hidden=(256, 256), critic_hidden=(256, 256), critic_action_layer=0, num_critics=2, policy_delay=1,
            target_smoothing=False, batch_size=256, actor_lr=3e-4, critic_lr=1e-3, warmup_steps=5_000, gamma=0.99,
            tau=0.005)
# SAC's own settings, one tuple shared by SAC and SAC-Lag (config.declared_fields requires the same Field).
_SAC_FIELDS = (
    Field("alpha_lr", 1e-3, "SAC: Adam learning rate of the temperature's log alpha (CleanRL's sac_continuous_action "
          "steps it at its q_lr, 1e-3).", low=0.0, low_closed=False),
    Field("alpha_init", 1.0, "SAC: the temperature alpha at the start, the weight of the policy's entropy against the "
          "reward (1: log alpha starts at 0, as CleanRL's autotune does); with --no-autotune-alpha it stays there "
          "(CleanRL's fixed alpha is 0.2).", low=0.0, low_closed=False),
    Field("target_entropy_scale", 1.0, "SAC: the learnt temperature drives the policy's entropy towards -scale x "
          "action dimensions (Haarnoja et al. 2018b's -|A| at 1; CleanRL's). A tanh-squashed policy's entropy is at "
          "most |A| log 2, so a scale at or below -log 2 = -0.69 is a target it cannot reach (alpha then grows "
          "without bound)."),
    Field("autotune_alpha", True, "SAC: learn the temperature alpha (Haarnoja et al. 2018b, section 5: its Adam "
          "step on -log alpha (log pi + target entropy) after every actor step); --no-autotune-alpha keeps it at "
          "--alpha-init.", traced=False),
)
_SAC_PARTS = {"actor": ("actor_params",), "critic": ("critic_params", "target_critic_params")}  # no target actor
_SAC_IGNORES = "ignores --expl-noise*, --policy-delay, --target-smoothing, --target-noise*"
ALGORITHMS += (
    Algorithm("sac", f"SAC (Haarnoja et al. 2018b, learnt temperature; CleanRL's defaults; not in the thesis; "
              f"{_SAC_IGNORES})", "off-policy", "spgjax.agents.sac:make_agent", _SAC, deterministic_actor=False,
              parts=_SAC_PARTS, fields=_SAC_FIELDS, soft_values=True),
    # SAC-Lag (OmniSafe's SACLag): SAC's settings, with a cost critic and a Lagrange multiplier at the shared
    # defaults that DDPG-Lag and TD3-Lag use (cost_gamma 0.99, cost_critic_lr 1e-3, lambda from 0 at 5e-7).
    Algorithm("sac-lag", f"SAC-Lag (SAC with a cost critic and a Lagrange multiplier; OmniSafe; {_SAC_IGNORES})",
              "off-policy", "spgjax.agents.sac:make_lag_agent", _SAC, needs_cost=True, deterministic_actor=False,
              parts={**{part: tuple(f"agent.{path}" for path in paths) for part, paths in _SAC_PARTS.items()},
                     "cost_critic": ("cost_critic.params", "cost_critic.target_params")},
              fields=_SAC_FIELDS + _COST_FIELDS + _MULTIPLIER_FIELDS + _COST_CRITIC_FIELDS, soft_values=True),
)
REGISTRY: dict[str, Algorithm] = {a.name: a for a in ALGORITHMS}
ALGOS: tuple[str, ...] = tuple(REGISTRY)


def state_parts(name: str, safety_layer: bool = False) -> dict[str, tuple[str, ...]]:
    """Algorithm ``name``'s transfer parts as dotted paths in its training state (``TrainState.agent``, and a
    Safety Layer's ``agent`` around it where ``safety_layer``)."""
    prefix = "agent.agent." if safety_layer else "agent."
    return {part: tuple(prefix + path for path in paths) for part, paths in REGISTRY[name].parts.items()}


def defaults_for(name: str, env: str) -> dict[str, Any]:
    """Algorithm ``name``'s defaults on ``env``: its own, under its per-env ones."""
    algorithm = REGISTRY[name]
    return {**algorithm.defaults, **algorithm.env_defaults.get(env, {})}
