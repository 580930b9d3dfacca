"""experiments/suite.py: a two-cell section at a tiny length runs, resumes after a kill, is skipped when finished,
and its dry run lists the cells and their memory without running anything."""

import json
import os
import subprocess
import sys

from helpers import child_env
from test_cli import ROOT
from test_transfer import _kill_when

SUITE = [sys.executable, os.path.join(ROOT, "experiments", "suite.py")]
TINY_SET = ["eval-every=200", "checkpoint-every=200", "warmup-steps=200", "batch-size=32", "actor-hidden=32 32",
            "critic-hidden=32 32", "episode-length=100", "final-eval-episodes=1", "spg-samples=4", "no-curves"]


def test_two_cell_suite_runs_resumes_and_skips(tmp_path):
    # Section 7.2 has two cells per env (uniform and prioritised replay); inverted_pendulum compiles fast.
    args = ["7.2", "--out", str(tmp_path), "--envs", "inverted_pendulum", "--steps", "600", "--seeds", "1",
            "--quiet", "--set", *TINY_SET]
    cells = [tmp_path / "7.2" / "inverted_pendulum" / name for name in ("spg-uniform", "spg-per")]
    dry = subprocess.run(SUITE + args + ["--dry-run"], cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert dry.returncode == 0, dry.stderr
    assert "inverted_pendulum/spg-uniform: queued" in dry.stdout and "inverted_pendulum/spg-per: queued" in dry.stdout
    assert "2 cell(s)" in dry.stdout and not (tmp_path / "7.2").exists()

    proc = subprocess.Popen(SUITE + args, cwd=ROOT, env=child_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_when(proc, cells[1] / "checkpoints" / "200")  # the first cell done, the second one mid-run
    assert (cells[0] / "summary.json").exists() and not (cells[1] / "summary.json").exists()
    result = subprocess.run(SUITE + args, cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "spg-uniform: finished, skipped" in result.stderr
    assert "spg-per: resuming from its latest checkpoint" in result.stderr
    assert "done     inverted_pendulum/spg-per 600/600 steps" in result.stderr  # the closing status lines
    for cell, per in zip(cells, (False, True)):
        config = json.loads((cell / "config.json").read_text())["train"]
        assert config["per"] is per and config["steps"] == 600 and config["env"] == "inverted_pendulum"
        assert [int(r.split(",")[0]) for r in (cell / "metrics.csv").read_text().splitlines()[1:]] == [200, 400, 600]
    again = subprocess.run(SUITE + args, cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert again.returncode == 0 and again.stderr.count("finished, skipped") == 2, again.stderr


def test_unknown_section_and_bad_steps_exit_2(tmp_path):
    for args in (["7.9"], ["7.2", "--steps", "0"]):
        result = subprocess.run(SUITE + args + ["--out", str(tmp_path / "s")], cwd=ROOT, env=child_env(),
                                capture_output=True, text=True)
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert not (tmp_path / "s").exists()
