"""experiments/run.py end to end: bad input, outputs, determinism, checkpoint round trip, kill and resume."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from helpers import child_env

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = [sys.executable, os.path.join(ROOT, "experiments", "run.py")]
TINY = ["--env", "inverted_pendulum", "--eval-every", "200", "--warmup-steps", "200", "--batch-size", "32",
        "--actor-hidden", "32", "32", "--critic-hidden", "32", "32", "--episode-length", "100",
        "--final-eval-episodes", "3", "--quiet", "--no-curves"]


def run(args, env=None, **kw):
    return subprocess.run(RUN + args, capture_output=True, text=True, cwd=ROOT, env=env or child_env(), **kw)


def kill_at_checkpoint(args, out, step, env=None):
    """Start run.py with ``args`` and SIGKILL it (no clean-up) as soon as checkpoint ``step`` in ``out`` is
    complete; asserts the run had not finished by then."""
    proc = subprocess.Popen(RUN + args, cwd=ROOT, env=env or child_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not (out / "checkpoints" / str(step)).exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "summary.json").exists(), "the run finished before it could be killed"


@pytest.mark.parametrize("args, needle", [
    (["--env", "cartpole"], "cartpole"),
    (["--algo", "ppo2"], "ppo2"),
    (["--search", "random"], "random"),
    (["--algo", "spg", "--search", "chunked", "--spg-samples", "8", "--search-rounds", "3"], "--search-rounds"),
    (["--steps", "0"], "--steps"),
    (["--steps", "-5"], "--steps"),
    (["--seeds", "0"], "--seeds"),
    (["--num-envs", "0"], "--num-envs"),
    (["--batch-size", "-1"], "--batch-size"),
    (["--actor-hidden", "0"], "--actor-hidden"),
    (["--steps", "1000", "--eval-every", "500", "--batch-size", "2000", "--warmup-steps", "2000"], "larger than the replay"),
    (["--buffer-size", "100", "--batch-size", "256"], "larger than the replay"),
    (["--steps", "abc"], "abc"),
    (["--backend", "warp"], "warp"),
    (["--env", "swimmer", "--backend", "spring"], "generalized"),
    (["--resume", "/nonexistent/run"], "/nonexistent/run"),
    (["--no-such-flag"], "--no-such-flag"),
    (["--algo", "td3-lag", "--env", "halfcheetah"], "has none"),
    (["--algo", "ddpg-lag", "--env", "pointgoal1", "--cost-limit", "-1"], "--cost-limit"),
    (["--algo", "td3-lag", "--env", "pointgoal1", "--cost-signal", "vase"], "vase"),
    (["--algo", "ddpg", "--env", "pointgoal0", "--safety-layer"], "--safety-layer needs"),
    (["--algo", "safe-spg", "--env", "hopper"], "has none"),
    (["--algo", "safe-spg", "--env", "pointgoal1", "--cost-test", "lower"], "lower"),
    (["--algo", "safe-spg", "--env", "pointgoal1", "--kappa-end", "0.95"], "--kappa-end"),
    (["--algo", "safe-spg", "--env", "pointgoal1", "--kappa-end", "-0.1"], "--kappa-end"),
    (["--pointgoal-full-obs"], "PointGoal tasks only"),
    (["--algo", "ddpg", "--env", "pointgoal1", "--safety-layer", "--safety-hidden", "0"], "--safety-hidden"),
    (["--grid", "batch-size=32,64"], "a static setting"),
    (["--grid", "gama=0.9,0.99"], "gama"),
    (["--grid", "gamma=0.9,high"], "must be numbers"),
    (["--grid", "gamma=0.9,1.5"], "gamma"),
    (["--grid", "gamma=0.9", "--grid", "gamma=0.5"], "given twice"),
])
def test_bad_input_one_line_exit_2(args, needle, tmp_path):
    out = tmp_path / "out"
    result = run(args + ["--out", str(out)] if "--resume" not in args else args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert needle in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()  # nothing was written


def test_valid_values_are_named():
    result = run(["--env", "cartpole"])
    assert "halfcheetah" in result.stderr and "swimmer" in result.stderr
    result = run(["--algo", "x"])
    assert "ddpg" in result.stderr and "td3" in result.stderr


def test_help_documents_flags():
    result = run(["--help"])
    assert result.returncode == 0
    for text in ["--algo", "--env", "--steps", "--seeds", "--out", "--resume", "--checkpoint-every", "--eval-every",
                 "--num-envs", "--batch-size", "--actor-lr", "--gamma", "--tau", "Polyak rate"]:
        assert text in result.stdout


def test_existing_out_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    result = run(TINY + ["--steps", "400", "--out", str(out)])
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert (out / "keep.txt").read_text() == "precious" and sorted(os.listdir(out)) == ["keep.txt"]


def test_resume_with_broken_folder_loses_nothing(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text("{not json")
    result = run(["--resume", str(out)])
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert (out / "config.json").read_text() == "{not json"


def _table(path, drop=("fps",)):
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


# DDPG, two seeds, gamma 0.5 and actor lr 1e-3: the plain run of one cell of the grid test below.
DDPG = TINY + ["--algo", "ddpg", "--seeds", "2", "--gamma", "0.5", "--actor-lr", "0.001"]


@pytest.fixture(scope="module")
def ddpg_run(tmp_path_factory):
    """A finished 600-step run of DDPG, shared by the tests below (each copies it before changing it): a run.py
    process of this size costs about 30 s of tracing and compiling on the 2-core CPU, most of such a test."""
    out = tmp_path_factory.mktemp("ddpg") / "run"
    result = run(DDPG + ["--steps", "600", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out


def test_outputs_extension_and_determinism(ddpg_run, tmp_path):
    """A run's outputs; the same command extended gives the files of a run asked for the longer length from the
    start. The run is resumed from a copy of its folder: a run folder moved elsewhere continues. (A run killed
    with SIGKILL and resumed is held to the files of the run never stopped by the grid test below, whose cells are
    written by the same loop, and by test_ppo_cli for the on-policy loop: a third pair of processes here checked
    no code path those two do not.)"""
    shutil.copytree(ddpg_run, tmp_path / "a")
    for name in ["config.json", "metrics.csv", "summary.json", "checkpoints"]:
        assert (tmp_path / "a" / name).exists()
    rows = _table(tmp_path / "a" / "metrics.csv", drop=())
    assert [int(r["step"]) for r in rows] == [200, 200, 400, 400, 600, 600]
    # Checkpoints by default: every tenth of the run in whole chunks (here every chunk), the newest two kept.
    assert sorted(os.listdir(tmp_path / "a" / "checkpoints")) == ["400", "600"]
    # A finished run resumed with nothing to do says so and changes nothing.
    timing = (tmp_path / "a" / "timing.json").read_text()
    again = run(["--resume", str(tmp_path / "a")])
    assert again.returncode == 0 and "nothing to do" in again.stderr, again.stderr
    assert (tmp_path / "a" / "timing.json").read_text() == timing
    # Extended to 1000 steps, it equals a run asked for 1000 from the start (DDPG: no schedule follows the length
    # here, and the replay buffer grows from 600 to 1000 slots). The equality of two processes' files is also
    # the determinism check (tests/test_train.py checks it within one process).
    longer = run(["--resume", str(tmp_path / "a"), "--steps", "1000", "--quiet"])
    assert longer.returncode == 0, longer.stderr
    fresh = run(DDPG + ["--steps", "1000", "--out", str(tmp_path / "c")])
    assert fresh.returncode == 0, fresh.stderr
    assert _table(tmp_path / "a" / "metrics.csv") == _table(tmp_path / "c" / "metrics.csv")
    assert (tmp_path / "a" / "summary.json").read_text() == (tmp_path / "c" / "summary.json").read_text()
    assert {r["seed"] for r in rows} == {"0", "1"}
    assert {"test_return", "fps", "critic_loss", "actor_loss", "q_mean"} <= set(rows[0])
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    per_seed = summary["final_eval"]["per_seed"]
    assert len(per_seed) == 2 and len(per_seed[0]["returns"]) == 3
    assert per_seed[0]["max"] == max(per_seed[0]["returns"])
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["train"]["algo"] == "ddpg" and config["train"]["actor_hidden"] == [32, 32]
    assert config["hparams"]["gamma"] == 0.5


def test_resume_rejects_static_flags(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"train": {"algo": "td3", "steps": 400}, "hparams": {}}))
    result = run(["--resume", str(out), "--batch-size", "16"])
    assert result.returncode == 2 and "--batch-size" in result.stderr and "static" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unknown_preset(tmp_path):
    result = run(["--preset", "table9.9", "--out", str(tmp_path / "x")])
    assert result.returncode == 2 and "table7.2-spg" in result.stderr and len(result.stderr.splitlines()) == 1


def test_bool_flags_turn_on_and_off():
    """A bool field gets --flag and --no-flag, so a default of True (search_unroll) can be turned off."""
    from spgjax import resolve
    from spgjax.cli import build_parser, config_overrides

    parser = build_parser()
    assert config_overrides(parser.parse_args([])).get("search_unroll") is None
    assert resolve({})[0].search_unroll is True
    off = config_overrides(parser.parse_args(["--no-search-unroll", "--per"]))
    assert off["search_unroll"] is False and off["per"] is True
    assert resolve(off)[0].search_unroll is False


def test_grid_cells_are_runs_of_their_own_and_resume_together(ddpg_run, tmp_path):
    """--grid: each combination of traced values is a run folder under --out, trained in the one program beside
    the others; it equals a plain run of its hyperparameters (``ddpg_run``; up to float32 rounding of the larger
    vmapped program), and the grid killed at a checkpoint and resumed gives what it gives uninterrupted."""
    args = TINY + ["--algo", "ddpg", "--steps", "600", "--seeds", "2", "--checkpoint-every", "200",
                   "--grid", "gamma=0.9,0.5", "--grid", "actor-lr=0.001"]
    whole = run(args + ["--out", str(tmp_path / "whole")])
    assert whole.returncode == 0, whole.stderr
    cells = ["gamma-0.9_actor-lr-0.001", "gamma-0.5_actor-lr-0.001"]
    assert json.loads((tmp_path / "whole" / "config.json").read_text())["cells"] == cells
    summary = json.loads((tmp_path / "whole" / "summary.json").read_text())
    assert list(summary["cells"]) == cells
    plain = ddpg_run
    cell = tmp_path / "whole" / cells[1]
    config = json.loads((cell / "config.json").read_text())
    assert config["hparams"]["gamma"] == 0.5 and config["grid_run"] == ".."
    plain_train = json.loads((plain / "config.json").read_text())["train"]
    assert {**config["train"], "checkpoint_every": None} == plain_train
    grid_rows, plain_rows = _table(cell / "metrics.csv"), _table(plain / "metrics.csv")
    assert [(r["step"], r["seed"]) for r in grid_rows] == [(r["step"], r["seed"]) for r in plain_rows]
    for g, p in zip(grid_rows, plain_rows):
        assert abs(float(g["critic_loss"]) - float(p["critic_loss"])) <= 1e-3 * abs(float(p["critic_loss"])) + 1e-5
    for g, p in zip(*(json.loads((d / "summary.json").read_text())["final_eval"]["per_seed"]
                      for d in (cell, plain))):
        assert abs(g["mean"] - p["mean"]) <= 1e-3 * abs(p["mean"]) + 1e-3
    out = tmp_path / "killed"
    kill_at_checkpoint(args + ["--out", str(out)], out, 200)
    refused = run(["--resume", str(out), "--gamma", "0.7"])
    assert refused.returncode == 2 and "keeps its hyperparameters" in refused.stderr
    resumed = run(["--resume", str(out), "--quiet"])
    assert resumed.returncode == 0, resumed.stderr
    for name in cells:
        assert _table(out / name / "metrics.csv") == _table(tmp_path / "whole" / name / "metrics.csv")
        assert (out / name / "summary.json").read_text() == (tmp_path / "whole" / name / "summary.json").read_text()
        _same_policy(out / name, tmp_path / "whole" / name)
    # Each cell's policy file holds its own hyperparameters and its two seeds; the grid folder has none.
    from spgjax.policy import read_policy

    policy = read_policy(str(tmp_path / "whole" / cells[1]))
    assert policy.hparams.gamma == 0.5 and policy.seeds == [0, 1] and policy.step == 600
    assert not (tmp_path / "whole" / "policy.npz").exists()


def _same_policy(a, b):
    """Two run folders' policy.npz hold the same arrays (and the same step, seeds and configuration)."""
    import numpy as np

    with np.load(a / "policy.npz") as x, np.load(b / "policy.npz") as y:
        assert sorted(x.files) == sorted(y.files)
        for name in x.files:
            np.testing.assert_array_equal(x[name], y[name])


def test_script_help_descriptions_are_whole_paragraphs():
    """Every script whose --help description comes from its docstring shows the docstring's whole first paragraph:
    its first line alone stopped mid-sentence in four of them."""
    import ast

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    checked = 0
    for folder in ("experiments", "benchmarks"):
        for name in sorted(os.listdir(os.path.join(root, folder))):
            if not name.endswith(".py"):
                continue
            path = os.path.join(root, folder, name)
            with open(path) as f:
                tree = ast.parse(f.read())
            doc = ast.get_docstring(tree, clean=False)
            for node in ast.walk(tree):
                if isinstance(node, ast.keyword) and node.arg == "description" and "__doc__" in ast.unparse(node.value):
                    shown = eval(compile(ast.Expression(node.value), path, "eval"), {"__doc__": doc})
                    assert shown == " ".join(doc.split("\n\n")[0].split()), f"{folder}/{name}: {shown!r}"
                    checked += 1
    assert checked >= 15  # the scripts that take their description from the docstring


def test_a_benchmarks_recorded_command_runs_again_as_recorded(monkeypatch, tmp_path):
    """benchmarks/common.command_line, the command every results JSON records: shell words that split back into
    the arguments given (a --variant's JSON was written unquoted, so the recorded command could not be pasted),
    with the repository's paths relative and the device's output folder left as $OUT."""
    import shlex

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import common
    finally:
        sys.path.pop(0)
    monkeypatch.setenv("OUT", str(tmp_path))
    argv = [os.path.join(ROOT, "benchmarks", "pointgoal_levers.py"), "--variant",
            'fixed2={"solver_loop": "fixed", "solver_iterations": 2}', "--out", str(tmp_path / "a b.json")]
    line = common.command_line(argv)
    assert line.startswith("python benchmarks/pointgoal_levers.py --variant '")
    words = shlex.split(line.replace("$OUT", "OUTDIR"))
    assert words == ["python", "benchmarks/pointgoal_levers.py", "--variant", argv[2], "--out", "OUTDIR/a b.json"]
