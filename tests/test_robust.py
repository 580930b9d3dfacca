"""Runs that survive what users do (run.py end to end): Ctrl-C and SIGTERM, divergence, short runs."""

import json
import math
import os
import signal
import subprocess
import time

import pytest

from helpers import child_env, signalled_at_training
from test_cli import ROOT, RUN, TINY, _table, run


def _start(args):
    return subprocess.Popen(RUN + args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=child_env())


def _wait_for(predicate, proc, timeout=300):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not predicate():
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the signal could be sent"


def test_sigint_during_compilation_then_same_command_runs(tmp_path):
    out = tmp_path / "run"
    args = TINY + ["--algo", "td3", "--steps", "400", "--out", str(out)]
    proc = _start(args)
    _wait_for(lambda: (out / "config.json").exists(), proc)  # written before compiling
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "stopped before training started" in err and "Segmentation" not in err and "Traceback" not in err
    assert not (out / "summary.json").exists()
    assert not [s for s in os.listdir(out / "checkpoints") if s.isdigit()] if (out / "checkpoints").exists() else True
    again = run(args)  # the same command reuses the folder it left
    assert again.returncode == 0, again.stderr
    assert [int(r["step"]) for r in _table(out / "metrics.csv")] == [200, 400]


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_training_saves_a_checkpoint(tmp_path, signum, code):
    out = tmp_path / "run"
    # --buffer-size 400: the replay of the 400-step run above, so that its chunk program comes from the session's
    # compilation cache (tests/conftest.py) instead of being compiled again for a 20,000-slot buffer.
    proc = _start(TINY + ["--algo", "td3", "--steps", "20000", "--buffer-size", "400", "--checkpoint-every", "0",
                          "--out", str(out)])
    _wait_for(lambda: (out / "metrics.csv").exists() and len(_table(out / "metrics.csv")) >= 1, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    steps = sorted(int(s) for s in os.listdir(out / "checkpoints") if s.isdigit())
    assert len(steps) == 1 and 0 < steps[0] < 20000, steps  # the chunk it was in, checkpointed
    assert f"--resume {out}" in err and "Segmentation" not in err and "Traceback" not in err
    assert max(int(r["step"]) for r in _table(out / "metrics.csv")) == steps[0]


def test_a_signal_in_the_last_chunk_finishes_the_run_and_stops_the_process(tmp_path, monkeypatch, capfd):
    """In one process (suite.py, bounded_transfer.py), SIGTERM during a run's last chunk: the run finishes, with
    its folder complete, and returns the signal's status, not 0, so its caller does not go on to the next run.
    SIGTERM after a run has returned (between a suite's programs) stops the next run before it starts. Each is
    answered once: the run after that starts. In process and deterministic: the first signal is sent the moment
    the only chunk starts."""
    from spgjax import runner
    from spgjax.run.signals import StopRequest

    handlers = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(runner, "StopRequest", signalled_at_training())
    try:
        one = tmp_path / "one"
        status = runner.main(TINY + ["--algo", "td3", "--steps", "200", "--out", str(one)])
        assert status == 143
        assert (one / "summary.json").exists() and [int(r["step"]) for r in _table(one / "metrics.csv")] == [200]
        monkeypatch.setattr(runner, "StopRequest", StopRequest)
        os.kill(os.getpid(), signal.SIGTERM)  # between runs: the finished run's handler takes it
        two = tmp_path / "two"
        assert runner.main(TINY + ["--algo", "td3", "--steps", "200", "--out", str(two)]) == 143
        assert not two.exists()
        three = tmp_path / "three"
        assert runner.main(TINY + ["--algo", "td3", "--steps", "200", "--out", str(three)]) == 0
        assert (three / "summary.json").exists()
    finally:
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    err = capfd.readouterr().err
    assert "the run had reached its last step; it finished" in err and "arrived between runs" in err, err


def test_divergence_stops_with_one_line_and_a_good_checkpoint(tmp_path):
    out = tmp_path / "run"
    # Updates start at step 201, so the checkpoint at 200 holds no update at the absurd learning rate; the
    # chunk after it diverges (critic loss inf at step 400 on a 2-core CPU).
    result = run(TINY + ["--algo", "ddpg", "--steps", "1000", "--checkpoint-every", "200", "--actor-lr", "1e6",
                         "--critic-lr", "1e6", "--warmup-steps", "201", "--out", str(out)])
    assert result.returncode == 3, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("run.py: error")]
    assert len(lines) == 1 and "diverged at step" in lines[0] and "seed 0" in lines[0], result.stderr
    assert not (out / "summary.json").exists()
    good = max(int(s) for s in os.listdir(out / "checkpoints") if s.isdigit())
    assert f"last good checkpoint is step {good}" in lines[0]
    # Continued from it with a sane learning rate, it finishes, and summary.json is strict JSON.
    resumed = run(["--resume", str(out), "--actor-lr", "1e-3", "--critic-lr", "1e-3", "--quiet"])
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert summary["steps"] == 1000
    config = json.loads((out / "config.json").read_text())
    assert config["hparams"]["actor_lr"] == 1e-3 and config["history"] == [{"hparams": {"actor_lr": 1e-3,
                                                                                        "critic_lr": 1e-3}}]
    rows = _table(out / "metrics.csv")
    assert [int(r["step"]) for r in rows] == list(range(200, 1001, 200))
    assert all(math.isfinite(float(r["critic_loss"])) for r in rows if int(r["step"]) > good)


def test_a_saturated_actor_is_warned_of_once_even_quiet(tmp_path):
    # At actor lr 1 Adam moves every actor weight by about 1 per update, so the first chunk of updates drives
    # tanh to the bounds (saturated 1.0 from step 400 on a 2-core CPU); the critic's lr stays sane.
    out = tmp_path / "run"
    result = run(TINY + ["--algo", "ddpg", "--steps", "800", "--actor-lr", "1", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    rows = _table(out / "metrics.csv")
    assert float(rows[0]["saturated"]) < 0.99 and float(rows[-1]["saturated"]) >= 0.99  # warm-up, then the bounds
    warnings = [line for line in result.stderr.splitlines() if "the actor is saturated" in line]
    first = next(int(r["step"]) for r in rows if float(r["saturated"]) >= 0.99)
    assert len(warnings) == 1 and f"at step {first:,}" in warnings[0] and "seed 0 (" in warnings[0], result.stderr
    assert "--actor-preactivation-penalty" in warnings[0]


def test_short_run_shortens_the_default_warmup_and_ends_with_a_short_chunk(tmp_path):
    out = tmp_path / "run"
    args = [a for a in TINY if a not in ("--quiet",)]
    i = args.index("--warmup-steps")
    args = args[:i] + args[i + 2:]  # the default warm-up, 10,000 steps
    result = run(args + ["--algo", "td3", "--steps", "5e2", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    assert "shortened to 50" in result.stderr
    rows = _table(out / "metrics.csv")
    assert [int(r["step"]) for r in rows] == [200, 400, 500]  # the last chunk is 100 steps
    assert float(rows[-1]["critic_loss"]) > 0
    # Given explicitly, a warm-up that leaves no update is an error that suggests a value.
    bad = run(TINY + ["--steps", "500", "--warmup-steps", "600", "--out", str(tmp_path / "bad")])
    assert bad.returncode == 2 and "--warmup-steps 50" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_strict_json_names_what_it_nulls():
    from spgjax.run.folder import strict_json

    data, bad = strict_json({"mean": float("nan"), "per_seed": [{"returns": [1.0, float("inf")]}], "n": 3})
    assert data == {"mean": None, "per_seed": [{"returns": [1.0, None]}], "n": 3}
    assert bad == ["mean", "per_seed[0].returns[1]"]
    json.dumps(data, allow_nan=False)  # strict


def test_saturation_names_the_members_at_the_bounds():
    """``training.metrics.saturation`` on a chunk's host figures: members at or above SATURATED_AT, by name and
    fraction; a chunk without actor updates (nan) or an agent that logs no ``saturated`` gives None."""
    import numpy as np

    from spgjax.training.metrics import SATURATED_AT, ChunkMetrics, saturation

    def chunk(agent):
        return ChunkMetrics(env_steps=None, test_return=None, test_cost=None, train_return=None, train_cost=None,
                            episodes=None, agent=agent, nonfinite={}, finite=None)

    names = ["seed 0", "seed 1", "seed 2"]
    assert saturation(chunk({"saturated": np.array([0.5, 0.995, 1.0])}), names) == "seed 1 (99.5%), seed 2 (100.0%)"
    assert saturation(chunk({"saturated": np.array([SATURATED_AT, 0.0, 0.0])}), names) == "seed 0 (99.0%)"
    assert saturation(chunk({"saturated": np.array([0.98, np.nan, 0.0])}), names) is None
    assert saturation(chunk({"critic_loss": np.zeros(3)}), names) is None
