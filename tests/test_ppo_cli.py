"""``--algo ppo`` through experiments/run.py: the off-policy runs' contract on the on-policy loop (outputs, kill
and resume to identical files, seeds sharded across devices to float rounding, bad input in one line)."""

import json

from test_cli import _table, kill_at_checkpoint, run
from test_sharding import FOUR_DEVICES, assert_same_results, run4

# 8 envs x 8 steps x 2 unrolls = 128 steps per update, 4 updates per chunk.
PPO_TINY = ["--algo", "ppo", "--env", "inverted_pendulum", "--num-envs", "8", "--unroll-length", "8",
            "--unrolls-per-update", "2", "--ppo-minibatches", "4", "--ppo-epochs", "2", "--actor-hidden", "16", "16",
            "--critic-hidden", "32", "32", "--episode-length", "100", "--eval-every", "512", "--steps", "2048",
            "--checkpoint-every", "512", "--final-eval-episodes", "3", "--quiet", "--no-curves"]


def test_ppo_outputs_kill_and_resume_and_sharded_seeds(tmp_path):
    args = PPO_TINY + ["--seeds", "4"]
    full = run4(args + ["--devices", "1", "--out", str(tmp_path / "full")])
    assert full.returncode == 0, full.stderr
    rows = _table(tmp_path / "full" / "metrics.csv", drop=())
    assert [int(r["step"]) for r in rows] == [s for s in (512, 1024, 1536, 2048) for _ in range(4)]
    assert {"test_return", "train_return", "policy_loss", "value_loss", "entropy", "approx_kl", "epochs"} <= set(rows[0])
    assert all(float(r["epochs"]) == 2 for r in rows)  # no --target-kl: every epoch runs
    config = json.loads((tmp_path / "full" / "config.json").read_text())
    assert config["train"]["algo"] == "ppo" and config["train"]["unrolls_per_update"] == 2
    summary = json.loads((tmp_path / "full" / "summary.json").read_text())
    assert len(summary["final_eval"]["per_seed"]) == 4

    # Killed after its first checkpoint (no clean-up) and resumed: the same files as the run never stopped.
    out = tmp_path / "killed"
    kill_at_checkpoint(args + ["--devices", "1", "--out", str(out)], out, 512, env=FOUR_DEVICES)
    # (--devices 1 again: left out, the resumed run would split the four seeds over the four devices.)
    resumed = run4(["--resume", str(out), "--devices", "1", "--quiet"])
    assert resumed.returncode == 0 and "WARNING" not in resumed.stderr, resumed.stderr
    assert (out / "summary.json").read_text() == (tmp_path / "full" / "summary.json").read_text()
    assert _table(out / "metrics.csv") == _table(tmp_path / "full" / "metrics.csv")

    # The four seeds split over four devices: the single-device sweep's results, to float32 rounding.
    sharded = run4(args + ["--devices", "4", "--out", str(tmp_path / "sharded")])
    assert sharded.returncode == 0, sharded.stderr
    assert_same_results(tmp_path / "sharded", tmp_path / "full")


def test_ppo_bad_input_one_line(tmp_path):
    for extra, needle in ((["--steps", "1000"], "multiple of an update's rollout"),
                          (["--ppo-minibatches", "5"], "--ppo-minibatches 5 must divide"),
                          (["--per"], "--per applies to the off-policy algorithms"),
                          (["--gae-lambda", "1.5"], "--gae-lambda"),
                          (["--target-kl", "-1"], "--target-kl")):
        result = run(PPO_TINY + extra + ["--out", str(tmp_path / "x")])
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and needle in lines[0], (extra, result.stderr)
        assert not (tmp_path / "x").exists()
