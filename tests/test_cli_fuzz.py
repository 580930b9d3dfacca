"""run.py's bad input (issue 47): every command line is a valid config or one line on stderr and exit 2, never a
traceback, and nothing is written before it is checked.

A property-based test throws generated command lines (the parser's own flags with values of the wrong type, huge and
tiny numbers, unicode, empty strings, unknown names, repeated and conflicting flags, presets against algorithms) at
run.py's parser and ``resolve`` (``spgjax.run.plan.prepare``) in a process of its own, which must not import JAX;
the inputs the issue lists each go to a real run.py process, which must refuse them before JAX starts.
"""

import os
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = [sys.executable, os.path.join(ROOT, "experiments", "run.py")]
EXAMPLES = 500
# Values of no use to any flag, or of use to none as given: wrong types, numbers at and past every range the
# program holds (int32 steps, uint32 seeds, float32 hyperparameters), unicode, lone surrogates (what Python makes
# of an argv byte that is not UTF-8), line breaks, empty strings.
JUNK = ["", " ", "-", "--", "-1", "-0", "0", "1e308", "-1e308", "1e400", "1e-320", "-1e-320", "4.9e-324", "nan",
        "-nan", "inf", "-inf", "Infinity", "1e20", "1e30", "2147483647", "2147483648", "4294967295", "4294967296",
        "-2147483649", "9" * 30, "0x10", "1_000", "1,000", " 3", "3 ", "1.5", "2.5e4", "True", "None", "null", "[]",
        "{}", "٣", "１２", "∞", "π", "é", "日本", "\U0001f600", "\udcff", "x\udcffy", "a\nb", "a\rb", "a\u2028b",
        "a\x85b", "%s", "%(prog)s", "'", '"', "\\", "../..", "/", "/proc/x", "--help-me", "-x", "--steps"]


def _flags():
    """(option strings, nargs, kind) of each flag of run.py's parser but --help: kind "int", "float", "bool",
    "names" (a list of valid values) or "text"."""
    from spgjax.cli import CHOICES, build_parser
    from spgjax.config import ALGOS
    from spgjax.presets import PRESETS

    names = {"algo": list(ALGOS), "preset": sorted(PRESETS), **{k: list(v) for k, v in CHOICES.items() if k != "algo"}}
    flags = []
    for action in build_parser(PRESETS)._actions:
        if not action.option_strings or "--help" in action.option_strings or action.dest == "out":
            continue  # --out is chosen apart (command_lines' outs): in the test's folder, or refused
        if action.nargs == 0:
            kind = "bool"
        elif action.dest in names:
            kind = names[action.dest]
        elif action.metavar and action.metavar.startswith("{"):
            kind = action.metavar.strip("{}").split(",")
        elif getattr(action.type, "__name__", "") == "int":
            kind = "int"
        elif action.type is float:
            kind = "float"
        else:
            kind = "text"
        flags.append((tuple(action.option_strings), action.nargs, kind))
    return flags


def command_lines(out_root):
    """A hypothesis strategy of run.py command lines; every --out is under ``out_root`` or cannot be made."""
    from hypothesis import strategies as st

    from spgjax.config import ALGOS
    from spgjax.presets import PRESETS

    flags = _flags()
    junk = st.one_of(st.sampled_from(JUNK), st.text(max_size=12),
                     st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.integers(-2**80, 2**80).map(str))

    def value_of(kind):
        if kind == "int":
            good = st.one_of(st.sampled_from([1, 2, 32, 64, 100, 200, 400, 1000, 5000, 100_000]), st.integers(0, 10**4))
            return good.map(str)
        if kind == "float":
            return st.one_of(st.sampled_from(["0.5", "0.99", "1e-3", "0", "1", "2"]),
                             st.floats(0, 1).map(repr))
        if kind == "text":  # paths (--resume, --init-from), the coordinator, --grid, --init-parts, --env names...
            return st.sampled_from(["gamma=0.9,0.99", "actor_lr=1e-3,1e-4", "actor-lr=0.001", "batch-size=32,64",
                                    "gamma=", "gamma=0.9,0.9", "x=1", "actor,critic", "actor", "cost_critic",
                                    "policy", "localhost:1234", "no/such/run", "."])
        return st.sampled_from(kind)

    def flag_item(flag):
        options, nargs, kind = flag
        option = st.sampled_from(options)
        if kind == "bool":
            return option.map(lambda o: [o])
        value = st.one_of(value_of(kind), value_of(kind), junk)
        if nargs == "+":
            return st.tuples(option, st.lists(value, min_size=1, max_size=3)).map(lambda t: [t[0], *t[1]])
        return st.one_of(st.tuples(option, value).map(list),
                         st.tuples(option, value).map(lambda t: [f"{t[0]}={t[1]}"]))  # --flag=value

    known = st.sampled_from(flags).flatmap(flag_item)
    unknown = st.one_of(st.text(min_size=1, max_size=10).map(lambda t: ["--" + t]),
                        st.sampled_from(["--no-such-flag", "--stepz", "--seed-", "--Algo", "-s", "--no-steps"]).map(
                            lambda t: [t]),
                        junk.map(lambda t: [t]))  # a bare argument
    preset_vs_algo = st.tuples(st.sampled_from(sorted(PRESETS)), st.sampled_from(list(ALGOS))).map(
        lambda t: ["--preset", t[0], "--algo", t[1]])
    tiny = st.just(["--env", "inverted_pendulum", "--steps", "400", "--eval-every", "200", "--warmup-steps", "200",
                    "--batch-size", "32"])  # a valid run to which the other items are added
    conflicting = st.sampled_from([
        ["--per", "--no-per"], ["--algo", "ddpg", "--algo", "td3"], ["--steps", "1000", "--steps", "-1"],
        ["--resume", "no/such/run", "--steps", "10"], ["--init-parts", "actor"],
        ["--coordinator", "h:1", "--num-processes", "2"], ["--env", "pointgoal1", "--backend", "spring"],
        ["--seed", "4294967295", "--seeds", "2"], ["--env", "halfcheetah", "--algo", "td3-lag"],
        ["--steps", "400", "--eval-every", "1000"]])
    item = st.one_of(known, known, known, unknown, preset_vs_algo, conflicting, tiny)
    outs = st.sampled_from([None, "out", "sub/out", "", "/proc/spgjax/out", os.path.abspath(__file__) + "/out",
                            "x\udcffy", "a\nb", "\U0001f600", "é" * 200, "/"])

    def assemble(parts):
        items, out = parts
        line = [token for tokens in items for token in tokens]
        if out is not None:  # relative names land in out_root, the process's working folder
            line += ["--out", out if not out or out.startswith("/") or "\udcff" in out else os.path.join(out_root, out)]
        return line

    return st.tuples(st.lists(item, max_size=6), outs).map(assemble)


def check(argv, counts):
    """``prepare(argv)`` (run.py's parse and resolve) is a valid config, or SystemExit(2) with one line on stderr
    (a ConfigError becomes one in runner.main, as here); anything else fails the test."""
    import contextlib
    import io
    import json

    from spgjax.config import ConfigError, HParams, TrainConfig, from_dict, to_dict, validate_hparams
    from spgjax.presets import PRESETS
    from spgjax.run.plan import prepare

    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                plan = prepare(argv, PRESETS)
            except ConfigError as error:
                sys.stderr.write(f"run.py: error: {error}\n")  # runner.main's _fail
                raise SystemExit(2) from None
    except SystemExit as exit_:
        if exit_.code == 0:  # --help (an abbreviation of it, such as --he) prints the usage and stops
            assert out.getvalue().startswith("usage:") and any(a.startswith("--h") for a in argv), argv
            counts["help"] += 1
            return
        lines = err.getvalue().splitlines()
        assert exit_.code == 2 and len(lines) == 1 and lines[0].startswith("run.py: error: "), (argv, err.getvalue())
        assert "Traceback" not in err.getvalue() and not out.getvalue(), argv
        counts["refused"] += 1
        return
    assert isinstance(plan.config, TrainConfig) and isinstance(plan.hparams, HParams), argv
    plan.config.validate()
    validate_hparams(plan.hparams)
    # config.json (strict JSON) reads back as the same run: what --resume and policy files rely on.
    saved = json.loads(json.dumps(to_dict(plan.config, plan.hparams), allow_nan=False))
    assert from_dict(saved) == (plan.config, plan.hparams), argv
    assert not err.getvalue().strip() or err.getvalue().startswith("spgjax: warning: "), (argv, err.getvalue())
    counts["valid"] += 1


def fuzz(examples: int, out_root: str) -> dict:
    from hypothesis import HealthCheck, given, settings

    counts = {"valid": 0, "refused": 0, "help": 0}

    @settings(max_examples=examples, deadline=None, database=None, print_blob=True,
              suppress_health_check=list(HealthCheck))
    @given(command_lines(out_root))
    def property_(argv):
        check(argv, counts)

    property_()
    assert "jax" not in sys.modules, "parsing and resolving a command line imported JAX"
    return counts


def test_fuzzed_command_lines_are_a_config_or_one_line(tmp_path):
    """At least EXAMPLES generated command lines, in a process that imports no JAX (its working folder, where every
    --out lands, stays empty)."""
    pytest.importorskip("hypothesis")
    started = time.time()
    work = tmp_path / "work"
    work.mkdir()
    # Hypothesis keeps its caches in HYPOTHESIS_STORAGE_DIRECTORY (default: .hypothesis in the working folder).
    env = dict(os.environ, PYTHONPATH=ROOT, HYPOTHESIS_STORAGE_DIRECTORY=str(tmp_path / "hypothesis"))
    done = subprocess.run([sys.executable, os.path.abspath(__file__), str(EXAMPLES), str(work)], cwd=work,
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    counts = dict(item.split("=") for item in done.stdout.split())
    assert int(counts["valid"]) + int(counts["refused"]) + int(counts["help"]) >= EXAMPLES, done.stdout
    assert int(counts["valid"]) >= EXAMPLES // 20 and int(counts["refused"]) >= EXAMPLES // 2, done.stdout
    assert os.listdir(work) == [], "a command line wrote into its --out or the working folder"
    print(f"{done.stdout.strip()} in {time.time() - started:.1f} s")


def run(args, tmp_path):
    return subprocess.run(RUN + args, capture_output=True, text=True, cwd=tmp_path, timeout=120)


TINY = ["--env", "inverted_pendulum", "--eval-every", "200", "--warmup-steps", "200", "--batch-size", "32",
        "--actor-hidden", "32", "32", "--critic-hidden", "32", "32", "--episode-length", "100", "--quiet",
        "--no-curves"]


@pytest.mark.parametrize("args, out, needle", [
    (["--seed", "1e20"], "out", "--seed 1.000e+20 is out of range"),
    (["--seed", "4294967295", "--seeds", "2"], "out", "valid: 0 to 4294967294"),
    (["--steps", "1e30"], "out", "--steps 1.000e+30 is out of range"),
    (["--steps", "400", "--actor-lr", "inf"], "out", "--actor-lr inf is out of range"),
    (["--steps", "400", "--gamma", "nan"], "out", "--gamma nan is out of range"),
    (["--steps", "400"], "/proc/spgjax-test/out", "no folder can be made in '/proc'"),
    (["--steps", "400"], os.path.abspath(__file__) + "/out", "is a file, not a folder"),
    (["--steps", "400"], "bad-\udcff-name", "is not valid UTF-8"),
    (["--steps", "400"], "", "--out is empty"),
    (["--steps", "400", "--init-parts", "actor"], "out",
     "--init-parts 'actor' names the parts to take from --init-from"),
    (["--preset", "table7.6-spgr-td3", "--algo", "ddpg", "--steps", "400"], "out",
     "--preset table7.6-spgr-td3 is for --algo spgr-td3, not --algo ddpg"),
    (["--preset", "table7.2-spg", "--algo", "ppo", "--steps", "400"], "out",
     "--preset table7.2-spg is for --algo spg, not --algo ppo"),
    (["--steps", "400", "no\nsuch\u2028argument"], "out", "unrecognized arguments: no\\nsuch\\u2028argument"),
])
def test_listed_bad_input_is_one_line_and_exit_2(args, out, needle, tmp_path):
    """The bad input of issue 47, each in a real run.py process: one line, exit 2, and nothing written (the run.py
    process's working folder, where a relative --out lands, stays empty)."""
    result = run(TINY + args + ["--out", out], tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith("run.py: error: ") and needle in lines[0], lines[0]
    assert os.listdir(tmp_path) == []
    if out.startswith("/"):
        assert not os.path.exists(out)


def test_eval_every_past_the_run_is_a_note(tmp_path):
    """--eval-every larger than --steps is valid (one chunk, evaluated at the end), and run.py says so before it
    starts: the process is stopped once the note is out, before its compile."""
    args = [arg for arg in TINY if arg != "--quiet"]
    proc = subprocess.Popen(RUN + args + ["--steps", "400", "--eval-every", "1000", "--out", str(tmp_path / "run")],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stderr:  # the note comes first; the loop ends at the note, or at the end of the run
            lines.append(line)
            if "note:" in line:
                break
    finally:
        proc.kill()
        proc.wait()
        proc.stderr.close()
    assert any(line.startswith("spgjax: note: --eval-every 1000 is longer than the run's 400 steps: the run is one "
                               "chunk") for line in lines), lines


if __name__ == "__main__":  # the fuzz's own process (test_fuzzed_command_lines_are_a_config_or_one_line)
    sys.path.insert(0, ROOT)
    result = fuzz(int(sys.argv[1]), sys.argv[2])
    print(" ".join(f"{k}={v}" for k, v in result.items()))
