"""experiments/suite.py: a two-program section (each program a two-cell --grid) at a tiny length runs, resumes
after a kill, is skipped when finished, and its dry run lists the programs and their memory without running
anything."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from helpers import child_env, signalled_at_training
from test_cli import ROOT, _table
from test_transfer import _kill_when

SUITE = [sys.executable, os.path.join(ROOT, "experiments", "suite.py")]
# actor-lr and batch-size also differ from the presets' (1e-4, 64): the flags beat the preset (checked below).
TINY_SET = ["eval-every=200", "checkpoint-every=200", "warmup-steps=200", "batch-size=32", "actor-hidden=32 32",
            "critic-hidden=32 32", "episode-length=100", "final-eval-episodes=1", "spg-samples=4", "actor-lr=0.002",
            "no-curves", "backend=spring"]  # the sections' own mjx compiles slower; the spring run tests the suite


def test_two_program_suite_runs_resumes_and_skips(tmp_path):
    # Section 7.3.2: two programs per env (SPG+TD3, SPGR+TD3), each a --grid of gamma 0.95 and 0.99 whose cells
    # are run folders of their own; inverted_pendulum compiles fast.
    args = ["7.3.2", "--out", str(tmp_path), "--envs", "inverted_pendulum", "--steps", "400", "--seeds", "1",
            "--quiet", "--set", *TINY_SET]
    programs = [tmp_path / "7.3.2" / "inverted_pendulum" / name for name in ("spg-td3", "spgr-td3")]
    dry = subprocess.run(SUITE + args + ["--dry-run"], cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert dry.returncode == 0, dry.stderr
    assert "inverted_pendulum/spg-td3: queued; spg-td3, 400 steps x 1 seed(s) x gamma {0.95, 0.99}" in dry.stdout
    assert "2 program(s)" in dry.stdout and not (tmp_path / "7.3.2").exists()
    # The learning sections run on MuJoCo's physics (MJX) unless --set names another backend, which wins.
    assert "--backend mjx" in dry.stdout and dry.stdout.rindex("--backend spring") > dry.stdout.rindex("--backend mjx")
    mjx = subprocess.run(SUITE + args[:-1] + ["--dry-run"], cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert mjx.returncode == 0 and "--backend spring" not in mjx.stdout and mjx.stdout.count("--backend mjx") == 2
    # --programs picks some of a section's programs; an unknown name is one line, exit 2.
    one = subprocess.run(SUITE + args + ["--dry-run", "--programs", "spgr-td3"], cwd=ROOT, env=child_env(),
                         capture_output=True, text=True)
    assert one.returncode == 0 and "1 program(s)" in one.stdout and "spg-td3:" not in one.stdout, one.stderr
    bad = subprocess.run(SUITE + args + ["--programs", "sac"], cwd=ROOT, env=child_env(), capture_output=True,
                         text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "valid: spg-td3, spgr-td3" in bad.stderr

    proc = subprocess.Popen(SUITE + args, cwd=ROOT, env=child_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_when(proc, programs[1] / "checkpoints" / "200")  # the first program done, the second one mid-run
    assert (programs[0] / "summary.json").exists() and not (programs[1] / "summary.json").exists()
    result = subprocess.run(SUITE + args, cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "spg-td3: finished, skipped" in result.stderr
    assert "spgr-td3: resuming from its latest checkpoint" in result.stderr
    assert "done     inverted_pendulum/spgr-td3 400/400 steps" in result.stderr  # the closing status lines
    for program, algo in zip(programs, ("spg-td3", "spgr-td3")):
        for gamma in (0.95, 0.99):
            cell = program / f"gamma-{gamma:g}"
            config = json.loads((cell / "config.json").read_text())
            assert config["train"]["algo"] == algo and config["hparams"]["gamma"] == pytest.approx(gamma)
            assert config["train"]["steps"] == 400 and config["train"]["env"] == "inverted_pendulum"
            # The section's preset under the flags: the flags win (a traced and a static one), the rest is the
            # preset's (table7.6-spgr-td3: SPGR's alpha 2.5, sigma^2 starting at 0.7).
            assert config["hparams"]["actor_lr"] == 0.002 and config["train"]["batch_size"] == 32
            if algo == "spgr-td3":
                assert config["hparams"]["spgr_alpha"] == 2.5 and config["hparams"]["sigma2_start"] == 0.7
            rows = _table(cell / "metrics.csv")
            assert [int(r["step"]) for r in rows] == [200, 400]
            assert rows[-1]["improved"] != "nan"  # the SPG search ran and reported its improved fraction
            assert (cell / "summary.json").exists()
    kept = tmp_path / "kept"
    again = subprocess.run(SUITE + args + ["--keep", str(kept)], cwd=ROOT, env=child_env(), capture_output=True,
                           text=True)
    assert again.returncode == 0 and again.stderr.count("finished, skipped") == 2, again.stderr
    # --keep copied every finished program's small files, its cells' too, and no checkpoint.
    for program in programs:
        copy = kept / program.relative_to(tmp_path)
        assert (copy / "config.json").exists() and not (copy / "checkpoints").exists()
        assert sorted(os.listdir(copy / "gamma-0.99")) == ["config.json", "metrics.csv", "summary.json", "timing.json"]
    # On a machine without the run folders, the kept programs are finished: skipped, nothing written.
    shutil.rmtree(tmp_path / "7.3.2")
    moved = subprocess.run(SUITE + args + ["--keep", str(kept)], cwd=ROOT, env=child_env(), capture_output=True,
                           text=True)
    assert moved.returncode == 0 and moved.stderr.count(f"finished in {kept}") == 2, moved.stderr
    assert not (tmp_path / "7.3.2").exists()


def test_a_signal_in_a_programs_last_chunk_keeps_it_and_stops_the_suite(tmp_path, monkeypatch, capfd):
    """SIGTERM during the first program's last chunk: that program finishes and is kept, and the suite stops there
    with the signal's status instead of starting the second (in process; the signal is sent as the only chunk
    starts, as in test_robust)."""
    import signal

    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    import suite
    from spgjax import runner

    handlers = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(runner, "StopRequest", signalled_at_training())
    kept = tmp_path / "kept"
    try:
        status = suite.main(["7.3.2", "--out", str(tmp_path), "--envs", "inverted_pendulum", "--steps", "200",
                             "--seeds", "1", "--quiet", "--keep", str(kept), "--set", *TINY_SET])
    finally:
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    err = capfd.readouterr().err
    assert status == 143, err
    first, second = (tmp_path / "7.3.2" / "inverted_pendulum" / name for name in ("spg-td3", "spgr-td3"))
    assert (first / "gamma-0.99" / "summary.json").exists() and not second.exists()
    assert (kept / "7.3.2" / "inverted_pendulum" / "spg-td3" / "gamma-0.99" / "summary.json").exists()
    assert "stopped after inverted_pendulum/spg-td3 (exit status 143)" in err, err


def test_unknown_section_and_bad_steps_exit_2(tmp_path):
    for args in (["7.9"], ["7.2", "--steps", "0"]):
        result = subprocess.run(SUITE + args + ["--out", str(tmp_path / "s")], cwd=ROOT, env=child_env(),
                                capture_output=True, text=True)
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert not (tmp_path / "s").exists()


def test_pointgoal1_section_programs():
    """Issue 45's section: every member on pointgoal1 at the CPU settings, TD3-Lag's two multiplier lrs as one
    program's grid, and the ratio-1 pair; each argv is one run.py accepts (resolved without JAX)."""
    import argparse

    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    import suite

    args = argparse.Namespace(section="7.4-pointgoal1", envs=None, programs=None, seeds=3, set=[], steps=None,
                              out="s")
    plan = {label: argv for label, _, argv in suite.programs(args)}
    assert sorted(plan) == sorted(f"pointgoal1/{name}" for name in
                                  ("td3", "td3-lag", "td3-lag-penalty", "ddpg", "ddpg-sl", "safe-spg", "spg",
                                   "safe-spg-margin0", "td3-lag-pessimistic", "td3-lag-ratio1"))
    resolved = {label: suite.program_config(argv) for label, argv in plan.items()}
    configs = {label: config for label, (_, config, _) in resolved.items()}
    hparams = {label: values for label, (_, _, values) in resolved.items()}
    for label, config in configs.items():
        assert (config.env, config.steps, config.num_envs, config.seeds) == ("pointgoal1", 500_000, 16, 3), label
        assert config.updates_per_step == (1.0 if label.endswith("ratio1") else 0.25), label
    assert configs["pointgoal1/ddpg-sl"].safety_layer and not configs["pointgoal1/ddpg"].safety_layer
    # The ratio-1 pair differs by the ratio alone: both at the travelling lr, both with the penalty.
    for label in ("pointgoal1/td3-lag-penalty", "pointgoal1/td3-lag-pessimistic", "pointgoal1/td3-lag-ratio1"):
        assert hparams[label].actor_preactivation_penalty == suite.PENALTY > 0, label
        assert plan[label][plan[label].index("--grid") + 1] == f"lambda-lr={suite.LAMBDA_LR_TRAVEL:g}", label
    assert hparams["pointgoal1/td3-lag"].actor_preactivation_penalty == 0
    pessimistic = [label for label, config in configs.items() if config.cost_critic_floor or config.cost_critics > 1]
    assert pessimistic == ["pointgoal1/td3-lag-pessimistic"]
    assert configs["pointgoal1/td3-lag-pessimistic"].cost_critics == 2
    # Safe-SPG without the reward margin: delta1 0 from the first update, the cost threshold as the registry's.
    margin0 = hparams["pointgoal1/safe-spg-margin0"]
    assert (margin0.kappa_end, margin0.kappa_decay_steps) == (0.0, 1.0)
    assert margin0.safe_delta1 == hparams["pointgoal1/safe-spg"].safe_delta1 > 0
    assert hparams["pointgoal1/safe-spg"].kappa_end > 0
    lag = plan["pointgoal1/td3-lag"]
    assert lag[lag.index("--grid") + 1] == f"lambda-lr=5e-07,{suite.LAMBDA_LR_TRAVEL:g}"
    # 5e-7 over OmniSafe's 3M steps, spread over the 31,250 multiplier steps of 500k env steps at 16 envs.
    assert suite.LAMBDA_LR_TRAVEL == pytest.approx(4.8e-5)
