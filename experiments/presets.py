"""Hyperparameter presets from the thesis' tables (chapter 7), for ``run.py --preset NAME``.

A preset sits between the algorithm's defaults and the command line: flags given explicitly override it.
The thesis ran each setting for up to 48-72 hours; ``--steps`` shortens any of them. Where a table gives a
range (batch {64, 128, 256}, M {8, 12, 16}, gamma {0.95, 0.99}, sigma^2 {0.4, ..., 0.9}), the preset takes
the value the thesis carried forward, named in its description; the others are one flag away.
"""

from __future__ import annotations

from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    # Table 7.2 (section 7.1): SPG-OffGE with DDPG's networks; batch 64 and M = 8 are the values the thesis
    # kept "for the forthcoming experiments" (end of 7.1). sigma^2 noise N(0, 1).
    "table7.2-spg": dict(algo="spg", actor_lr=1e-4, critic_lr=1e-4, gamma=0.99, buffer_size=1_000_000,
                         actor_hidden=(400, 300), critic_hidden=(400, 300), batch_size=64, spg_samples=8,
                         sigma2_start=1.0, warmup_steps=10_000),
    # Table 7.3 (section 7.2): prioritised SPG.
    "table7.3-per-spg": dict(algo="spg", per=True, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             per_alpha=0.6, per_beta_start=0.4, per_beta_steps=2_000_000, actor_hidden=(400, 300),
                             critic_hidden=(400, 300), batch_size=64, spg_samples=8, sigma2_start=1.0,
                             sigma2_decay_steps=6_000_000, warmup_steps=20_000),
    # Table 7.5 (section 7.3.1): prioritised SPG with sigma^2 in {0.4, 0.6, 0.7, 0.8, 0.9}; 0.7 was best.
    "table7.5-per-spg": dict(algo="spg", per=True, actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             per_alpha=0.6, per_beta_start=0.4, per_beta_steps=2_000_000, actor_hidden=(400, 300),
                             critic_hidden=(400, 300), batch_size=64, spg_samples=8, sigma2_start=0.7,
                             sigma2_decay_steps=6_000_000, warmup_steps=30_000),
    # Table 7.6 (section 7.3.2): SPG+TD3 and SPGR+TD3, gamma in {0.95, 0.99}; 0.95 gave the best SPGR
    # results of Table 7.7.
    "table7.6-spg-td3": dict(algo="spg-td3", actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, buffer_size=1_000_000,
                             actor_hidden=(256, 256), critic_hidden=(256, 256), batch_size=64, spg_samples=8,
                             sigma2_start=0.7, sigma2_decay_steps=6_000_000, warmup_steps=50_000),
    "table7.6-spgr-td3": dict(algo="spgr-td3", actor_lr=1e-4, critic_lr=1e-4, gamma=0.95, spgr_alpha=2.5,
                              buffer_size=1_000_000, actor_hidden=(256, 256), critic_hidden=(256, 256), batch_size=64,
                              spg_samples=8, sigma2_start=0.7, sigma2_decay_steps=6_000_000, warmup_steps=50_000),
}
