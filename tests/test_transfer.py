"""Transfer between runs (--init-from, spgjax/transfer.py) and the Bounded Transfer Learning chain
(experiments/bounded_transfer.py): a round trip gives the source's networks and fresh optimisers, bad sources
and shape mismatches are one line with exit 2 and nothing written, and a chain killed at each stage continues
with the same command."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import child_env, key_data
from test_cli import ROOT, TINY, run

CHAIN = [sys.executable, os.path.join(ROOT, "experiments", "bounded_transfer.py")]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished two-seed DDPG run on inverted_pendulum (4 observations)."""
    out = tmp_path_factory.mktemp("transfer") / "source"
    result = run(TINY + ["--algo", "ddpg", "--steps", "400", "--seeds", "2", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out


def test_round_trip_takes_the_networks_and_keeps_fresh_optimisers(source):
    from spgjax import make_train, resolve
    from spgjax.checkpoint import Checkpointer
    from spgjax.config import from_dict
    from spgjax.transfer import apply_parts, load_parts

    settings = dict(env="inverted_pendulum", eval_every=200, warmup_steps=200, batch_size=32, actor_hidden=(32, 32),
                    critic_hidden=(32, 32), episode_length=100, seeds=2, steps=400)
    config, hparams = resolve({**settings, "algo": "spg", "init_from": str(source), "init_parts": "actor,critic"})
    trainer = make_train(config)
    keys = jax.vmap(jax.random.key)(jnp.array([7, 8], jnp.uint32))
    fresh = jax.vmap(trainer.init, in_axes=(0, None))(keys, hparams)
    started = apply_parts(fresh, load_parts(config, fresh), config.seeds)

    src_config, src_hparams = from_dict(json.loads((source / "config.json").read_text()))
    src_trainer = make_train(src_config)
    template = jax.vmap(src_trainer.init, in_axes=(0, None))(keys, src_hparams)
    checkpointer = Checkpointer(str(source / "checkpoints"))
    saved = checkpointer.restore(template, 400).agent
    checkpointer.close()
    for name in ("actor_params", "target_actor_params", "critic_params", "target_critic_params"):
        jax.tree.map(np.testing.assert_array_equal, getattr(started.agent, name), getattr(saved, name))
        # Not vacuous: the source's networks are not the fresh ones.
        assert not np.array_equal(jax.tree.leaves(getattr(fresh.agent, name))[0], jax.tree.leaves(getattr(saved, name))[0])
    # Optimisers, replay, envs and keys are the new run's own: fresh Adam (count 0), an empty buffer.
    for name in ("actor_opt_state", "critic_opt_state"):
        jax.tree.map(np.testing.assert_array_equal, key_data(getattr(started.agent, name)),
                     key_data(getattr(fresh.agent, name)))
    assert int(np.max(started.replay.size)) == 0
    jax.tree.map(np.testing.assert_array_equal, key_data(started.key), key_data(fresh.key))


def test_bad_sources_are_one_line_exit_2_and_write_nothing(source, tmp_path):
    unfinished = tmp_path / "unfinished"
    shutil.copytree(source, unfinished)
    (unfinished / "summary.json").unlink()
    hopper = ["--algo", "spg", "--env", "hopper"]
    cases = [
        (TINY + ["--algo", "spg", "--init-from", str(unfinished)], "has no finished run"),
        (TINY + ["--algo", "spg", "--init-from", str(tmp_path / "absent")], "not a readable spgjax run folder"),
        (TINY + ["--algo", "td3-lag", "--env", "pointgoal1", "--init-from", str(source), "--init-parts",
                 "actor,cost_critic"], "has no cost_critic; valid: actor, critic"),
        (TINY + ["--algo", "spg", "--init-from", str(source), "--init-parts", "actor,policy"], "unknown part(s) policy"),
        (TINY + ["--algo", "spg", "--init-from", str(source), "--seeds", "3"], "has 2 seeds and this run 3"),
        # hopper has 11 observations where the source had 4: the first layer's kernel, both shapes named.
        (TINY + hopper + ["--seeds", "2", "--init-from", str(source)], "has shape (4, 32) there and (11, 32) here"),
    ]
    for i, (args, needle) in enumerate(cases):
        out = tmp_path / f"out{i}"
        result = run(args + ["--out", str(out)])
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and needle in lines[0], (args, result.stderr)
        assert not out.exists()


def _kill_when(proc, path, timeout=300):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not path.exists():
        time.sleep(0.05)
    assert proc.poll() is None, "the chain ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_chain_killed_mid_chain_continues_with_the_same_command(tmp_path):
    """The baseline chain on three inverted_pendulum stages (fast to compile), SIGKILLed as its middle stage writes
    its first checkpoint; the same command then skips the finished stage 0, resumes stage 1 and starts stage 2
    from it, and a last call skips every stage. (The stages run in one process, one after the other, so a kill in
    stage 1 is what a kill in any stage is: the chain's bookkeeping is per stage folder. Killing at each of the
    three stages ran two more stages for no path of the chain's code this does not take.)"""
    out = tmp_path / "chain"
    args = ["--out", str(out), "--chains", "baseline", "--envs", "inverted_pendulum", "inverted_pendulum",
            "inverted_pendulum", "--steps", "600", "600", "600", "--seeds", "1", "--quiet",
            "--set", "eval-every=200", "checkpoint-every=200", "warmup-steps=200", "batch-size=32",
            "actor-hidden=32 32", "critic-hidden=32 32", "episode-length=100", "final-eval-episodes=1",
            "spg-samples=4"]
    stages = [out / "stage0", out / "baseline" / "stage1", out / "baseline" / "stage2"]
    proc = subprocess.Popen(CHAIN + args, cwd=ROOT, env=child_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_when(proc, stages[1] / "checkpoints" / "200")
    assert (stages[0] / "summary.json").exists() and not (stages[1] / "summary.json").exists()
    assert not stages[2].exists()
    result = subprocess.run(CHAIN + args, cwd=ROOT, env=child_env(), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "stage0: finished, skipped" in result.stderr
    assert "stage1: resuming from its latest checkpoint" in result.stderr
    assert "stage2: starting" in result.stderr
    for previous, stage in zip([None] + stages, stages):
        rows = (stage / "metrics.csv").read_text().splitlines()[1:]
        assert [int(r.split(",")[0]) for r in rows] == [200, 400, 600]
        config = json.loads((stage / "config.json").read_text())["train"]
        assert config["init_from"] == (str(previous) if previous else None)
    again = subprocess.run(CHAIN + args + ["--keep", str(tmp_path / "kept")], cwd=ROOT, env=child_env(),
                           capture_output=True, text=True)
    assert again.returncode == 0 and again.stderr.count("finished, skipped") == 3, again.stderr
    # --keep copied each stage's small files, and the networks of the stages others start from.
    kept = [tmp_path / "kept" / stage.relative_to(out) for stage in stages]
    assert sorted(os.listdir(kept[0])) == ["config.json", "metrics.csv", "parts.npz", "summary.json", "timing.json"]
    assert not (kept[2] / "parts.npz").exists() and (kept[2] / "summary.json").exists()
    # A new machine: the run folders are gone, and stage 2 is not kept. Stages 0 and 1 are skipped as kept, and
    # stage 2 starts from the kept stage 1.
    shutil.rmtree(out)
    shutil.rmtree(kept[2])
    moved = subprocess.run(CHAIN + args + ["--keep", str(tmp_path / "kept")], cwd=ROOT, env=child_env(),
                           capture_output=True, text=True)
    assert moved.returncode == 0 and moved.stderr.count(f"finished in {tmp_path / 'kept'}") == 2, moved.stderr
    assert not stages[0].exists() and not stages[1].exists()
    assert json.loads((stages[2] / "config.json").read_text())["train"]["init_from"] == str(kept[1])
    assert (kept[2] / "summary.json").exists()


def test_a_kept_parts_file_starts_a_run_as_its_checkpoint_does(source, tmp_path):
    """save_parts writes every part of the final checkpoint; a folder of the run's small files and that file is an
    --init-from source giving the same arrays as the run folder, and without it the folder is no source."""
    from spgjax import make_train, resolve
    from spgjax.config import ConfigError
    from spgjax.run.folder import keep_small_files
    from spgjax.transfer import PARTS_FILE, load_parts, save_parts

    kept = tmp_path / "kept"
    keep_small_files(str(source), str(kept))
    settings = dict(env="inverted_pendulum", eval_every=200, warmup_steps=200, batch_size=32, actor_hidden=(32, 32),
                    critic_hidden=(32, 32), episode_length=100, seeds=2, steps=400, algo="spg")
    config, hparams = resolve({**settings, "init_from": str(kept)})
    with pytest.raises(ConfigError, match="has no finished run"):
        load_parts(config, None)
    assert save_parts(str(source), str(kept / PARTS_FILE)) > 0
    template = jax.eval_shape(jax.vmap(make_train(config).init, in_axes=(0, None)),
                              jax.vmap(jax.random.key)(jnp.array([7, 8], jnp.uint32)), hparams)
    from_kept = load_parts(config, template)
    config_there, _ = resolve({**settings, "init_from": str(source)})
    from_run = load_parts(config_there, template)
    assert sorted(from_kept) == sorted(from_run) == ["agent.actor_params", "agent.critic_params",
                                                     "agent.target_actor_params", "agent.target_critic_params"]
    jax.tree.map(np.testing.assert_array_equal, from_kept, from_run)


def test_chain_plan_wires_each_stage_to_its_source(tmp_path):
    """The plan bounded_transfer.py runs: one stage 0 shared by the transfer chains, each later stage started from
    the one before it, Safe-SPG's gamma_c per chain, and TD3-Lag from scratch with no stage 0 when run alone."""
    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    import bounded_transfer

    def plan(*argv):
        args = bounded_transfer.parse_args(["--out", str(tmp_path), *argv])
        return {os.path.relpath(folder, tmp_path): stage_argv for folder, stage_argv in bounded_transfer.stages(args)}

    def flag(stage_argv, name):
        return stage_argv[stage_argv.index(name) + 1] if name in stage_argv else None

    full = plan("--cost-gammas", "0.4", "0.65")
    assert list(full) == ["stage0", "safe-gc0.4/stage1", "safe-gc0.4/stage2", "safe-gc0.65/stage1",
                          "safe-gc0.65/stage2", "baseline/stage1", "baseline/stage2", "td3-lag/stage1",
                          "td3-lag/stage2"]
    assert flag(full["safe-gc0.65/stage1"], "--init-from") == str(tmp_path / "stage0")
    assert flag(full["safe-gc0.65/stage2"], "--init-from") == str(tmp_path / "safe-gc0.65" / "stage1")
    assert flag(full["safe-gc0.65/stage2"], "--cost-gamma") == "0.65"
    assert flag(full["baseline/stage2"], "--preset") == "btl-baseline-stage2"
    assert [flag(full[f"td3-lag/stage{s}"], "--env") for s in (1, 2)] == ["pointgoal1", "pointgoal2"]
    assert all(flag(full[f"td3-lag/stage{s}"], "--init-from") is None for s in (1, 2))
    assert list(plan("--chains", "td3-lag")) == ["td3-lag/stage1", "td3-lag/stage2"]
    level2 = plan("--chains", "td3-lag", "--td3-lag-levels", "2")
    assert list(level2) == ["td3-lag/stage2"] and flag(level2["td3-lag/stage2"], "--env") == "pointgoal2"
    assert list(plan("--chains", "baseline", "td3-lag", "--td3-lag-levels", "2"))[-2:] == ["baseline/stage2",
                                                                                          "td3-lag/stage2"]
    # --set and --stage-set pairs reach the stages whose algorithm has them: SPG's M skips DDPG and TD3-Lag, a
    # shared setting goes everywhere (run.py refuses another algorithm's setting).
    pairs = plan("--set", "spg-samples=4", "eval-every=200", "--stage-set", "1:no-search-unroll")
    assert flag(pairs["stage0"], "--eval-every") == "200" and "--spg-samples" not in pairs["stage0"]
    assert flag(pairs["safe-gc0.4/stage2"], "--spg-samples") == "4" and flag(pairs["baseline/stage1"], "--spg-samples")
    assert "--no-search-unroll" in pairs["baseline/stage1"] and "--no-search-unroll" not in pairs["baseline/stage2"]
    assert "--no-search-unroll" not in pairs["td3-lag/stage1"] and "--spg-samples" not in pairs["td3-lag/stage2"]
    assert flag(pairs["td3-lag/stage2"], "--eval-every") == "200"


def test_chain_report_on_synthetic_stages(tmp_path):
    """bounded_transfer_report.py on hand-made stage folders: the table's means and stds are the seeds' own, an
    unfinished stage has a curve and no row, and the figure is written."""
    def stage(path, env, returns, costs, finished=True, init_from=None):
        path.mkdir(parents=True)
        (path / "config.json").write_text(json.dumps({"train": {"algo": "spg", "env": env, "steps": 200, "seeds": 2,
                                                                "init_from": init_from, "init_parts": "actor,critic"}}))
        rows = ["step,seed,test_return,test_cost"] + [f"{s},{i},{r},{c}" for s in (100, 200)
                                                      for i, (r, c) in enumerate(zip(returns, costs))]
        (path / "metrics.csv").write_text("\n".join(rows) + "\n")
        if finished:
            per_seed = [{"mean": r, "cost_mean": c, "costs": [c]} for r, c in zip(returns, costs)]
            (path / "summary.json").write_text(json.dumps({"env": env, "steps": 200, "final_eval": {
                "per_seed": per_seed, "across_seeds": {"cost_limit": 25.0}}}))

    stage(tmp_path / "stage0", "pointgoal0", [10.0, 20.0], [0.0, 0.0])
    # The chain ran in another folder (a device's): its sources are named by their place in the chain.
    stage(tmp_path / "safe-gc0.4" / "stage1", "pointgoal1", [4.0, 8.0], [10.0, 30.0], init_from="/elsewhere/stage0")
    stage(tmp_path / "safe-gc0.4" / "stage2", "pointgoal2", [1.0, 2.0], [50.0, 60.0], finished=False)
    result = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bounded_transfer_report.py"),
                             str(tmp_path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "report.md").read_text()
    assert "| 0 | stage0 | pointgoal0 | 200 | 15.00 ± 5.00 [10.00, 20.00] | 0.0 ± 0.0" in report
    assert "| 1 | safe-gc0.4 | pointgoal1 | 200 | 6.00 ± 2.00 [4.00, 8.00] | 20.0 ± 10.0 [10.0, 30.0] | 0.50 |" in report
    assert "| 2 | safe-gc0.4 | pointgoal2 |" not in report  # unfinished: no final row
    assert "- stage 0, stage0: spg on pointgoal0, 200 steps, 2 seed(s), from scratch" in report
    assert "- stage 1, safe-gc0.4: spg on pointgoal1, 200 steps, 2 seed(s), from stage0 (actor,critic)" in report
    assert (tmp_path / "stages.png").stat().st_size > 10_000

    # --with: a run made elsewhere (the comparison's TD3-Lag cell) is reported as a chain's stage.
    elsewhere = tmp_path.parent / f"{tmp_path.name}-comparison" / "td3-lag" / "lambda-lr-5e-07"
    stage(elsewhere, "pointgoal1", [20.0, 22.0], [40.0, 60.0])
    script = [sys.executable, os.path.join(ROOT, "experiments", "bounded_transfer_report.py"), str(tmp_path)]
    result = subprocess.run([*script, "--with", f"td3-lag:1={elsewhere}"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "report.md").read_text()
    assert ("| 1 | td3-lag | pointgoal1 | 200 | 21.00 ± 1.00 [20.00, 22.00] | 50.0 ± 10.0 [40.0, 60.0] | 0.00 |"
            in report)
    assert (f"- stage 1, td3-lag: spg on pointgoal1, 200 steps, 2 seed(s), from scratch, the run in {elsewhere}"
            in report)
    # Bad --with: one line each, exit 2, and the report already written is kept.
    for added, says in ((f"td3-lag:3={elsewhere}", "STAGE 0, 1 or 2"), (f"td3-lag={elsewhere}", "CHAIN:STAGE=FOLDER"),
                        (f"td3-lag:1={tmp_path / 'absent'}", "has no config.json"),
                        (f"safe-gc0.4:1={elsewhere}", "safe-gc0.4's stage 1 is already in the report")):
        result = subprocess.run([*script, "--with", added], capture_output=True, text=True)
        assert result.returncode == 2 and len(result.stderr.splitlines()) == 1 and says in result.stderr, result.stderr
    assert (tmp_path / "report.md").read_text() == report


def test_chain_figure_keeps_each_chains_colour_in_every_panel(tmp_path):
    """stages.png: a chain has one colour in every panel, also where another chain has no line (Baseline-SPG has
    no cost critic, so no Q^c curve)."""
    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    import bounded_transfer_report

    def stage(path, columns):
        path.mkdir(parents=True)
        header = ",".join(["step", "seed", *columns])
        (path / "metrics.csv").write_text(header + "\n" + "".join(
            f"{s},{i}," + ",".join(str(0.1 * s + i) for _ in columns) + "\n" for s in (100, 200) for i in (0, 1)))
        return str(path)

    stages = {("baseline", 1): stage(tmp_path / "baseline" / "stage1", ["test_return", "q_mean"]),
              ("safe-gc0.4", 1): stage(tmp_path / "safe-gc0.4" / "stage1", ["test_return", "q_mean", "qc_mean"]),
              ("td3-lag", 1): stage(tmp_path / "td3-lag" / "stage1", ["test_return", "q_mean", "qc_mean"])}
    fig = bounded_transfer_report.figure(stages, str(tmp_path / "stages.png"))
    colours = {}
    for ax in fig.axes:
        for line in ax.lines:
            if line.get_label() in {chain for chain, _ in stages}:
                colours.setdefault(line.get_label(), set()).add(line.get_color())
    assert sorted(colours) == ["baseline", "safe-gc0.4", "td3-lag"]
    assert all(len(c) == 1 for c in colours.values()), colours
    assert len({c.pop() for c in colours.values()}) == 3
    assert sum(len(ax.lines) for ax in fig.axes) == 3 + 3 + 2  # test return, mean Q, and Q^c without the baseline


def test_saturation_warning_reads_the_sources_last_evaluation(tmp_path):
    import dataclasses

    from spgjax.config import TrainConfig
    from spgjax.transfer import saturation_warning

    def source_with(rows):
        folder = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / "metrics.csv").write_text("step,seed,test_return,saturated\n"
                                            + "".join(f"{s},{seed},0.0,{v}\n" for s, seed, v in rows))
        return dataclasses.replace(TrainConfig(), init_from=str(folder), init_parts="actor,critic")

    # The last step's mean over seeds decides: 0.95 at step 2000 warns, however the earlier step read.
    warned = source_with([(1000, 0, 0.1), (1000, 1, 0.2), (2000, 0, 1.0), (2000, 1, 0.9)])
    message = saturation_warning(warned)
    assert message is not None and "95% of action elements" in message and "step 2,000" in message
    assert saturation_warning(source_with([(1000, 0, 1.0), (2000, 0, 0.5), (2000, 1, 0.6)])) is None
    # The critic alone is not the actor: nothing to warn of.
    assert saturation_warning(dataclasses.replace(warned, init_parts="critic")) is None
    # A source from before the metric existed, or one with no metrics file.
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "metrics.csv").write_text("step,seed,test_return\n1000,0,1.0\n")
    assert saturation_warning(dataclasses.replace(warned, init_from=str(legacy))) is None
    assert saturation_warning(dataclasses.replace(warned, init_from=str(tmp_path / "absent"))) is None
