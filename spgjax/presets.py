"""Hyperparameter presets from the thesis' tables (chapter 7), for ``run.py --preset NAME``.

A preset sits between the algorithm's defaults and the command line: flags given explicitly override it.
Each carries its section's run length (``steps``); the thesis gives wall-clock budgets (48 or 72 hours on
HPC) rather than step counts for chapters 7.2 and 7.3, so those lengths are read off its text, as each
comment says. ``--steps`` shortens any of them, and the schedules written for the full length (sigma^2's
6,000,000 and PER's 2,000,000 decay steps) are then capped to the shorter run (config.resolve), so sigma^2
still reaches 0.01 and beta 1 by the end. Where a table gives a range (batch {64, 128, 256}, M {8, 12, 16},
gamma {0.95, 0.99}, sigma^2 {0.4, ..., 0.9}), the preset takes the value the thesis carried forward, named
in its description; the others are one flag away.
"""

from __future__ import annotations

from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    # Table 7.2 (section 7.1): SPG-OffGE with DDPG's networks; batch 64 and M = 8 are the values the thesis
    # kept "for the forthcoming experiments" (end of 7.1). sigma^2 noise N(0, 1). Its figures and text run to
    # 1 million steps (the reference code's default is 1,001,000).
    "table7.2-spg": dict(algo="spg", steps=1_000_000, actor_lr=1e-4, critic_lr=1e-4, gamma=0.99, buffer_size=1_000_000,
                         actor_hidden=(400, 300), critic_hidden=(400, 300), batch_size=64, spg_samples=8,
                         sigma2_start=1.0, warmup_steps=10_000),
    # Table 7.3 (section 7.2): prioritised SPG. It ran 24 hours (uniform SPG 72); the text cites its runs up to
    # 4 million steps (Walker's actor loss "in 4 million time steps for the prioritized" version).
    "table7.3-per-spg": dict(algo="spg", per=True, steps=4_000_000, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             per_alpha=0.6, per_beta_start=0.4, per_beta_steps=2_000_000, actor_hidden=(400, 300),
                             critic_hidden=(400, 300), batch_size=64, spg_samples=8, sigma2_start=1.0,
                             sigma2_decay_steps=6_000_000, warmup_steps=20_000),
    # Table 7.5 (section 7.3.1): prioritised SPG with sigma^2 in {0.4, 0.6, 0.7, 0.8, 0.9}; 0.7 was best.
    # 48 hours on HPC, the budget of 7.3.2, whose runs reached about 8 million steps (below).
    "table7.5-per-spg": dict(algo="spg", per=True, steps=8_000_000, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             per_alpha=0.6, per_beta_start=0.4, per_beta_steps=2_000_000, actor_hidden=(400, 300),
                             critic_hidden=(400, 300), batch_size=64, spg_samples=8, sigma2_start=0.7,
                             sigma2_decay_steps=6_000_000, warmup_steps=30_000),
    # Table 7.6 (section 7.3.2): SPG+TD3 and SPGR+TD3, gamma in {0.95, 0.99}; 0.95 gave the best SPGR
    # results of Table 7.7. 48 hours on HPC; the text places drops at 4.5 and 7.5 million steps, the second
    # "during the end of training", so 8 million. Target smoothing off (the algorithms' default, 7.3.2).
    "table7.6-spg-td3": dict(algo="spg-td3", steps=8_000_000, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             actor_hidden=(256, 256), critic_hidden=(256, 256), batch_size=64, spg_samples=8,
                             sigma2_start=0.7, sigma2_decay_steps=6_000_000, warmup_steps=50_000),
    "table7.6-spgr-td3": dict(algo="spgr-td3", steps=8_000_000, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, spgr_alpha=2.5,
                              buffer_size=1_000_000, actor_hidden=(256, 256), critic_hidden=(256, 256), batch_size=64,
                              spg_samples=8, sigma2_start=0.7, sigma2_decay_steps=6_000_000, warmup_steps=50_000),
    # DDPG as thesis 3.1.4 and Alg. 3 describe it: Gaussian exploration N(0, sigma^2) with sigma^2 decreasing
    # 1 -> 0.01 over the course of training (standard deviation 1 -> 0.1), beside the DDPG defaults (Table
    # 7.2's networks, Adam 1e-4, batch 64). The plain --algo ddpg keeps the field's constant 0.1.
    "alg3-ddpg": dict(algo="ddpg", expl_noise=1.0, expl_noise_end=0.1, steps=1_000_000),
    # Not a thesis table: TD3 as the TD3 paper ran it (Fujimoto, van Hoof and Meger 2018, "Addressing Function
    # Approximation Error in Actor-Critic Methods", ICML; main.py and TD3.py of the first commit of its
    # repository, sfujim/TD3, February 2018), the settings behind its published learning curves: 400-300 actor
    # and twin critics with state and action joined at the critics' input, Adam at its default 1e-3 for both,
    # batch 100, tau 0.005, gamma 0.99, exploration N(0, 0.1), target smoothing N(0, 0.2) clipped at 0.5, delay
    # 2, 10,000 uniform-random steps, a 1M-transition buffer, 1M steps, an evaluation every 5,000. spgjax's
    # --algo td3 keeps the repository's later defaults (256-256, 3e-4, batch 256). Two departures from that code:
    # it trained at the end of each episode, one update per step the episode took, where spgjax updates after
    # every env step (the same replay ratio); and its target noise was one draw per transition broadcast over
    # the action's dimensions, where spgjax (as the paper's eq. 15 and the later code) draws it per dimension.
    "td3-paper": dict(algo="td3", steps=1_000_000, actor_hidden=(400, 300), critic_hidden=(400, 300),
                      critic_action_layer=0, actor_lr=1e-3, critic_lr=1e-3, batch_size=100, tau=0.005, gamma=0.99,
                      expl_noise=0.1, target_noise=0.2, target_noise_clip=0.5, policy_delay=2,
                      warmup_steps=10_000, buffer_size=1_000_000, eval_every=5_000),
    # Bounded Transfer Learning (thesis 5.4.2.2, 7.4.2), the stages experiments/bounded_transfer.py chains; each
    # later stage starts from the previous one's final checkpoint (--init-from, which the chain sets).
    # Stage 0: level 0 (no hazards) with DDPG, actor lr 1e-2, 500k steps (its target: test return 25). Level 0
    # emits levels 1 and 2's 60-value observation (zero hazard and vase lidars), so its actor transfers as it is.
    "btl-stage0": dict(algo="ddpg", env="pointgoal0", pointgoal_full_obs=True, actor_lr=1e-2, steps=500_000),
    # Stage 1: level 1 (8 costed hazards) with Safe-SPG, actor lr 1e-3, delta1 0.05, kappa 0.9 -> 0.5, M = 16,
    # 500k steps, the actor and critic of stage 0. "We leave some time before beginning the evaluation process
    # in order for the Q^cost to be approximated" (5.4.2.2): 20,000 critic-only updates (4% of the run) first.
    "btl-stage1": dict(algo="safe-spg", env="pointgoal1", actor_lr=1e-3, safe_delta1=0.05, kappa_start=0.9,
                       kappa_end=0.5, spg_samples=16, steps=500_000, init_parts="actor,critic",
                       actor_warmup_updates=20_000),
    # Stage 2: level 2 (hazards and vases, four cost signals), actor lr 1e-4, delta1 0.09, 500k steps (1M in
    # Fig. 7.27), the actor, critic and cost critic of stage 1. The cost critic keeps stage 1's target, the
    # indicator: the thesis offers the mean of the four signals too (--cost-signal mean), but a critic fitted on
    # the indicator then meets targets of another scale while delta2 stays a threshold on the indicator's.
    "btl-stage2": dict(algo="safe-spg", env="pointgoal2", actor_lr=1e-4, safe_delta1=0.09, kappa_start=0.9,
                       kappa_end=0.5, spg_samples=16, steps=500_000, init_parts="actor,critic,cost_critic",
                       actor_warmup_updates=20_000),
    # Baseline-SPG (Fig. 7.25): the same stages 1 and 2 with SPG's search and no cost test.
    "btl-baseline-stage1": dict(algo="spg", env="pointgoal1", actor_lr=1e-3, spg_samples=16, steps=500_000,
                                init_parts="actor,critic"),
    "btl-baseline-stage2": dict(algo="spg", env="pointgoal2", actor_lr=1e-4, spg_samples=16, steps=500_000,
                                init_parts="actor,critic"),
    # TD3-Lag beside the chain (issue 18), from scratch on each stage's level with its registry settings
    # (OmniSafe's: lambda lr 5e-7, cost limit 25); bounded_transfer.py puts it on level 1 and level 2.
    "btl-td3-lag": dict(algo="td3-lag", env="pointgoal1", steps=500_000),
}
