"""Defaults against the thesis: per-algorithm tables, schedules that follow the run, presets' run lengths."""

import os
import sys

import pytest

from spgjax import HParams, TrainConfig, resolve
from spgjax.config import ConfigError, run_lengths, with_run_defaults

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments"))
from presets import PRESETS  # noqa: E402


def test_total_updates_counts_iterations_past_the_warmup():
    # Iteration i (1-based) ends at i * num_envs steps; it trains when that reaches the warm-up.
    assert TrainConfig(steps=400, warmup_steps=200, batch_size=32).total_updates == 201
    assert TrainConfig(steps=400, warmup_steps=201, num_envs=4, batch_size=32).total_updates == (100 - 51 + 1) * 4
    assert TrainConfig(steps=400, warmup_steps=0, num_envs=2, updates_per_step=0.5, batch_size=1).total_updates == 200


@pytest.mark.parametrize("algo", ["spg", "spg-td3", "spgr-td3"])
def test_sigma2_anneals_over_the_run_by_default(algo):
    config, hparams = resolve({"algo": algo, "steps": 100_000})
    assert hparams.sigma2_decay_steps == config.total_updates > 0
    assert hparams.sigma2_end == 0.01


def test_preset_schedule_applies_only_where_the_run_is_that_long():
    preset = PRESETS["table7.5-per-spg"]
    assert preset["sigma2_decay_steps"] == 6_000_000 and preset["per_beta_steps"] == 2_000_000
    full, hp_full = resolve({}, preset)
    assert full.steps == 8_000_000 and hp_full.sigma2_decay_steps == 6_000_000 and full.per_beta_steps == 2_000_000
    short, hp_short = resolve({"steps": 100_000}, preset)
    assert hp_short.sigma2_decay_steps == short.total_updates == 70_001  # 100k steps after a 30k warm-up
    assert short.per_beta_steps == short.total_updates
    # A flag is used as it is, even beyond the run (sigma^2 then stops part way, as the user asked).
    _, hp_flag = resolve({"steps": 100_000, "sigma2_decay_steps": 6_000_000}, preset)
    assert hp_flag.sigma2_decay_steps == 6_000_000


def test_resolved_config_round_trips():
    from spgjax.config import from_dict, to_dict

    config, hparams = resolve({"algo": "spg", "steps": 50_000, "per": True}, PRESETS["table7.3-per-spg"])
    assert from_dict(to_dict(config, hparams)) == (config, hparams)


def test_td3_variants_of_spg_drop_target_smoothing_by_default():
    assert resolve({"algo": "td3"})[0].target_smoothing is True
    for algo in ("spg-td3", "spgr-td3", "ddpg", "spg"):
        assert resolve({"algo": algo})[0].target_smoothing is False
    assert resolve({"algo": "spg-td3", "target_smoothing": True})[0].target_smoothing is True


def test_algorithm_defaults_follow_their_tables():
    spg, hp = resolve({"algo": "spg"})  # Table 7.2
    assert (spg.actor_hidden, spg.batch_size, spg.spg_samples, spg.warmup_steps) == ((400, 300), 64, 8, 10_000)
    assert (hp.actor_lr, hp.gamma, hp.sigma2_start) == (1e-4, 0.99, 1.0)
    for algo, gamma in (("spg-td3", 0.99), ("spgr-td3", 0.95)):  # Table 7.6
        config, hp = resolve({"algo": algo})
        assert (config.actor_hidden, config.batch_size, config.warmup_steps) == ((256, 256), 64, 50_000)
        assert (hp.sigma2_start, hp.spgr_alpha, hp.gamma) == (0.7, 2.5, gamma)


def test_presets_carry_the_thesis_run_lengths():
    steps = {name: resolve({}, preset)[0].steps for name, preset in PRESETS.items()}
    assert steps["table7.2-spg"] == 1_000_000
    assert steps["table7.3-per-spg"] == 4_000_000
    assert steps["table7.5-per-spg"] == steps["table7.6-spg-td3"] == steps["table7.6-spgr-td3"] == 8_000_000


def test_td3_paper_preset_is_the_papers_settings_not_td3s_defaults():
    # Fujimoto et al. 2018 (the first commit of sfujim/TD3, its learning curves' code): the settings behind them.
    config, hp = resolve({}, PRESETS["td3-paper"])
    assert (config.algo, config.actor_hidden, config.critic_hidden, config.critic_action_layer) == (
        "td3", (400, 300), (400, 300), 0)
    assert (config.batch_size, config.warmup_steps, config.num_critics, config.policy_delay) == (100, 10_000, 2, 2)
    assert (hp.actor_lr, hp.critic_lr, hp.tau, hp.expl_noise, hp.target_noise, hp.target_noise_clip) == (
        1e-3, 1e-3, 0.005, 0.1, 0.2, 0.5)
    assert config.target_smoothing and config.steps == 1_000_000 and config.eval_every == 5_000
    # --algo td3 alone keeps the later defaults the preset departs from.
    config, hp = resolve({"algo": "td3"})
    assert (config.actor_hidden, config.batch_size, hp.actor_lr) == ((256, 256), 256, 3e-4)


def test_exploration_schedule_default_is_constant_and_alg3_decays():
    _, hp = resolve({"algo": "ddpg", "steps": 20_000})
    assert hp.expl_noise_end == hp.expl_noise == 0.1
    config, hp = resolve({}, PRESETS["alg3-ddpg"])
    assert (hp.expl_noise, hp.expl_noise_end) == (1.0, 0.1)  # variance 1 -> 0.01 (thesis 3.1.4)
    assert hp.expl_decay_steps == config.steps - config.warmup_steps


def test_hand_built_configs_fill_the_same_defaults():
    config = TrainConfig(steps=20_000)
    filled, hp = with_run_defaults(config, HParams())
    assert hp.sigma2_decay_steps == run_lengths(config)["sigma2_decay_steps"] == config.total_updates
    assert filled.per_beta_steps == config.total_updates and hp.expl_noise_end == hp.expl_noise


def test_negative_schedule_lengths_are_rejected():
    with pytest.raises(ConfigError, match="--sigma2-decay-steps"):
        resolve({"sigma2_decay_steps": -1})
    with pytest.raises(ConfigError, match="--expl-noise-end"):
        resolve({"expl_noise_end": -0.1})



def test_make_train_fills_a_hand_built_per_schedule(monkeypatch):
    import spgjax.training.offpolicy as train
    from spgjax import make_train
    from spgjax.envs import VecEnv
    from spgjax.envs.probes import ConstantReward

    seen = {}
    real = train.prioritised_replay
    monkeypatch.setattr(train, "prioritised_replay", lambda *a, **k: seen.setdefault("args", a) and real(*a, **k))
    config = TrainConfig(steps=400, warmup_steps=200, eval_every=200, batch_size=32, per=True)
    make_train(config, env=VecEnv(ConstantReward(), 10))
    # per_beta_steps 0 follows the run (201 updates), not a 1-update schedule that puts beta at 1 at once.
    assert config.per_beta_steps == 0 and seen["args"][4] == config.total_updates == 201


def test_another_algorithms_setting_is_refused_and_old_config_files_still_read():
    """A setting that only other algorithms declare (registry.Field) would have no effect: resolve refuses it in one
    line naming who has it. At its default it is no choice and passes. config.json, which records every field,
    reads back even where another algorithm's field holds a value that is no longer its default."""
    from spgjax.config import DECLARED, from_dict, to_dict

    with pytest.raises(ConfigError, match=r"^--lambda-lr is a setting of ddpg-lag, td3-lag, .*not of --algo td3; "):
        resolve({"algo": "td3", "lambda_lr": 1e-3})
    with pytest.raises(ConfigError, match="not of --algo safe-spg"):  # Safe-SPG has a cost critic, no multiplier
        resolve({"algo": "safe-spg", "lambda_lr": 1e-3})
    with pytest.raises(ConfigError, match="--cost-critic-floor is a setting of .*not of --algo ppo-lag"):
        resolve({"algo": "ppo-lag", "cost_critic_floor": True})
    with pytest.raises(ConfigError, match="--search-unroll is a setting of spg"):
        resolve({"algo": "td3", "search_unroll": False})
    assert resolve({"algo": "td3", "lambda_lr": DECLARED["lambda_lr"].default})[1].lambda_lr == 5e-7
    lagrangian = {"algo": "td3-lag", "env": "pointgoal1", "lambda_lr": 1e-3, "cost_critic_floor": True}
    assert resolve(lagrangian)[0].cost_critic_floor
    saved = to_dict(*resolve({"algo": "td3", "env": "hopper"}))
    saved["hparams"]["lambda_lr"] = 1e-3  # a default that has since changed, in a file written for td3
    train, hparams = from_dict(saved)
    assert (train.algo, train.env, hparams.lambda_lr) == ("td3", "hopper", 5e-7)
