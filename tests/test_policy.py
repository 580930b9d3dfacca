"""Exported policies (spgjax.policy) and experiments/evaluate.py: export then load gives the training policy's
actions exactly for every algorithm; evaluate.py's figures equal the run's final evaluation; bad input is one line."""

import json
import os
import shutil
import subprocess
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import child_env

from spgjax import load_policy, resolve
from spgjax.policy import POLICY_FILE, Policy, PolicyError, export_state, read_policy, rebuild
from spgjax.registry import ALGOS, REGISTRY

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = [sys.executable, os.path.join(ROOT, "experiments", "run.py")]
EVALUATE = [sys.executable, os.path.join(ROOT, "experiments", "evaluate.py")]
SMALL = dict(actor_hidden=(16, 16), critic_hidden=(16, 16), steps=2000, eval_every=1000, warmup_steps=100,
             buffer_size=1000, batch_size=32, num_envs=2, safety_pretrain_steps=256, safety_pretrain_envs=2,
             safety_batch_size=32, safety_fit_updates=2)
ON_POLICY = dict(num_envs=2, unroll_length=5, unrolls_per_update=2, ppo_minibatches=2, steps=2000, eval_every=1000)


def _cases():
    # Every registered algorithm on an env it runs on (constrained ones on pointgoal1), and the Safety Layer; DDPG-Lag
    # is TD3-Lag's agent on other networks, left out to save the suite a PointGoal build.
    cases = []
    for algo in ALGOS:
        if algo == "ddpg-lag":  # td3-lag's state and policy fields (agents/lagrangian.py) on DDPG's networks
            continue
        cases.append((algo, "pointgoal1" if REGISTRY[algo].needs_cost else "inverted_pendulum", False))
    cases.append(("td3", "pointgoal1", True))
    return cases


def _config(algo, env, safety_layer):
    fields = dict(ON_POLICY) if REGISTRY[algo].family == "on-policy" else dict(SMALL)
    fields.update(actor_hidden=(16, 16), critic_hidden=(16, 16))
    return resolve({**fields, "algo": algo, "env": env, "safety_layer": safety_layer, "seeds": 2})


@pytest.mark.parametrize("algo, env, safety_layer", _cases())
def test_export_then_load_gives_the_training_policy(algo, env, safety_layer, tmp_path):
    from spgjax import make_train as _make_train
    from spgjax.training.base import hparams_to_arrays

    config, hparams = _config(algo, env, safety_layer)
    trainer = _make_train(config)
    template = jax.eval_shape(jax.vmap(trainer.agent.init, in_axes=(0, None)),
                              jax.random.split(jax.random.key(0), 2), hparams_to_arrays(hparams))
    # Every field random (a trained state's stand-in): a policy that read a field the file lacks would differ.
    leaves, treedef = jax.tree.flatten(template)
    keys = jax.random.split(jax.random.key(1), len(leaves))
    filled = [jax.random.normal(k, x.shape, x.dtype) * 0.3 if jnp.issubdtype(x.dtype, jnp.floating) else
              jnp.ones(x.shape, x.dtype) for k, x in zip(keys, leaves)]
    agents = jax.tree.unflatten(treedef, filled)
    if config.normalize_obs and config.on_policy:  # a variance must be positive
        agents = agents.replace(obs_stats=jax.tree.map(jnp.abs, agents.obs_stats))
    state = types.SimpleNamespace(agent=agents, key=jax.random.split(jax.random.key(2), 2),
                                  env_steps=jnp.full((2,), 1000, jnp.int32))
    export_state(str(tmp_path), config, hparams, trainer, state, [0, 1])
    obs = jax.random.normal(jax.random.key(3), (5, trainer.env.obs_size))
    policy_fn = jax.jit(trainer.policy)
    # load_policy's steps, the file read and the algorithm rebuilt once for both seeds (a rebuild traces the agent's
    # init, which for the Safety Layer includes its pretraining: most of this test's time).
    file = read_policy(str(tmp_path))
    rebuilt = rebuild(file)
    for index, seed in enumerate([0, 1]):
        policy, env_loaded = Policy(rebuilt, file, seed), rebuilt.vec_env.env
        agent = jax.tree.map(lambda x: x[index], agents)
        np.testing.assert_array_equal(np.asarray(policy(obs)), np.asarray(policy_fn(agent, obs)))
        # One observation is a batch of one (a batch of 5 may round a matmul's last bit otherwise).
        np.testing.assert_array_equal(np.asarray(policy(obs[0])), np.asarray(policy_fn(agent, obs[:1])[0]))
        assert policy.algo == algo and policy.step == 1000 and env_loaded.observation_size == trainer.env.obs_size
    if safety_layer:  # the same file, its layer left out: the wrapped agent's own actor, no correction
        bare = rebuild(file, without_safety_layer=True)
        assert not bare.config.safety_layer
        for index, seed in enumerate([0, 1]):
            inner = jax.tree.map(lambda x: x[index], agents.agent)
            np.testing.assert_array_equal(np.asarray(Policy(bare, file, seed)(obs)),
                                          np.asarray(jax.jit(bare.trainer.policy)(inner, obs)))
    else:
        with pytest.raises(PolicyError, match="not trained under a Safety Layer"):
            rebuild(file, without_safety_layer=True)
    # A file holds the policy only: nothing of the critics, the optimisers or a replay buffer.
    names = file.arrays
    assert names and not any("critic" in n or "opt_state" in n or "value_params" in n for n in names), sorted(names)


def _run(args, **kw):
    return subprocess.run(args, capture_output=True, text=True, cwd=ROOT, env=child_env(), **kw)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "td3"
    done = _run(RUN + ["--env", "inverted_pendulum", "--algo", "td3", "--steps", "400", "--eval-every", "200",
                       "--warmup-steps", "200", "--batch-size", "32", "--actor-hidden", "32", "32",
                       "--critic-hidden", "32", "32", "--episode-length", "100", "--final-eval-episodes", "3",
                       "--seeds", "2", "--quiet", "--no-curves", "--out", str(out)])
    assert done.returncode == 0, done.stderr
    return out


def test_evaluate_reproduces_the_final_evaluation(run_dir, tmp_path):
    from spgjax.render import check_renderer

    report, video = tmp_path / "eval.json", tmp_path / "episode.gif"
    watch = ["--video", str(video), "--width", "64", "--height", "48"] if check_renderer() is None else []
    done = _run(EVALUATE + ["--run", str(run_dir), "--json", str(report), "--quiet"] + watch)
    assert done.returncode == 0, done.stderr
    figures = json.loads(report.read_text())["per_seed"]
    summary = json.loads((run_dir / "summary.json").read_text())["final_eval"]["per_seed"]
    assert [{k: r[k] for k in ("seed", "mean", "max", "std", "returns")} for r in figures] == summary
    assert "return mean" in done.stdout and len(done.stdout.splitlines()) == 4  # header, 2 seeds, all
    if watch:  # episode 0 of seed 0, from the reset to its end (an inverted pendulum falls within 100 steps)
        from PIL import Image

        with Image.open(video) as gif:
            assert gif.size == (64, 48) and gif.n_frames > 1
    # Other episodes (--eval-seed) for one seed, and brax's viewer of its episode 0.
    page = tmp_path / "episode.html"
    other = _run(EVALUATE + ["--run", str(run_dir), "--eval-seed", "7", "--episodes", "2", "--seeds", "1",
                             "--html", str(page), "--quiet"])
    assert other.returncode == 0, other.stderr
    assert len(other.stdout.splitlines()) == 2 and "<html" in page.read_text().lower()


def test_older_run_without_policy_is_exported_from_its_checkpoint(run_dir, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    os.remove(old / POLICY_FILE)
    before = sorted(os.listdir(old))
    refused = _run(EVALUATE + ["--run", str(old)])
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    assert "--export" in refused.stderr and sorted(os.listdir(old)) == before
    exported = _run(EVALUATE + ["--export", str(old)])
    assert exported.returncode == 0, exported.stderr
    new, original = read_policy(str(old)), read_policy(str(run_dir))
    assert new.arrays.keys() == original.arrays.keys() and new.step == original.step
    for name in original.arrays:
        np.testing.assert_array_equal(new.arrays[name], original.arrays[name])
    np.testing.assert_array_equal(new.run_keys, original.run_keys)


@pytest.mark.parametrize("args, needle", [
    ([], "--run"),
    (["--run", "{run}", "--env", "halfcheetah"], "observations"),
    (["--run", "{run}", "--seeds", "9"], "--seeds 9"),
    (["--run", "{run}", "--episodes", "0"], "--episodes"),
    (["--run", "{run}", "--video", "{tmp}/out.avi"], ".mp4 or .gif"),
    (["--run", "{run}", "--video", "{tmp}/no/such/folder/out.gif"], "does not exist"),
    (["--run", "{run}", "--video", "{run}/config.json"], ".mp4 or .gif"),
    (["--run", "{run}", "--json", "{run}/summary.json"], "already exists"),
    (["--run", "{tmp}"], "not an spgjax run folder"),
    (["--export", "{run}"], "already has"),
    (["--run", "{run}", "--reward-terms"], "no reward terms"),
    (["--run", "{run}", "--without-safety-layer"], "not trained under a Safety Layer"),
])
def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, args, needle):
    before = {p: os.path.getmtime(os.path.join(run_dir, p)) for p in os.listdir(run_dir)}
    args = [a.format(run=run_dir, tmp=tmp_path) for a in args]
    done = _run(EVALUATE + args)
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert len(done.stderr.strip().splitlines()) == 1 and needle in done.stderr, done.stderr
    assert {p: os.path.getmtime(os.path.join(run_dir, p)) for p in os.listdir(run_dir)} == before
    assert os.listdir(tmp_path) == []


def test_load_policy_errors_are_one_line(run_dir, tmp_path):
    with pytest.raises(PolicyError, match="not one of the run's seeds"):
        load_policy(str(run_dir), seed=5)
    with pytest.raises(PolicyError, match="neither a run folder nor a policy file"):
        load_policy(str(tmp_path / "missing"))
    # A file without a field the policy reads is refused (zeros there would be a wrong policy, silently).
    with np.load(run_dir / POLICY_FILE) as data:
        entries = {name: data[name] for name in data.files}
    meta = json.loads(str(entries["__spgjax__"]))
    meta["fields"] = []
    entries["__spgjax__"] = np.asarray(json.dumps(meta))
    np.savez(tmp_path / "partial.npz", **{k: v for k, v in entries.items() if not k.startswith("actor_params")})
    with pytest.raises(PolicyError, match="lacks actor_params"):
        load_policy(str(tmp_path / "partial.npz"))


def test_reward_terms_split_the_return_as_a_step_by_step_reference():
    """evaluate.reward_terms against a Python loop over the same episodes: hopper (its reward is its forward, healthy
    and ctrl terms) under a strong fixed policy, so that some episodes fall before the episode's end."""
    from spgjax.envs import make_env
    from spgjax.evaluate import reward_term_names, reward_terms

    env, episodes, steps = make_env("hopper", "spring"), 3, 40
    weights = 3.0 * jax.random.normal(jax.random.key(5), (env.obs_size, env.action_size))

    def policy(w, obs):
        return jnp.clip(jnp.sin(obs @ w) * 1.5, -1.0, 1.0)

    key = jax.random.key(11)
    split = jax.device_get(jax.jit(lambda w, k: reward_terms(env, policy, w, k, episodes, steps))(weights, key))
    names = reward_term_names(env)
    assert names == ("reward_ctrl", "reward_forward", "reward_healthy")
    # The reference: the episodes stepped one at a time on the host, each summed until its first end.
    core = env.reset(key, episodes).core
    @jax.jit
    def step(core, w):
        action = policy(w, core.obs)
        return env.step_cores(core, action), action

    alive = np.ones(episodes)
    sums = {name: np.zeros(episodes) for name in names}
    total, length, abs_sum, bound, count = np.zeros(episodes), np.zeros(episodes), 0.0, 0.0, 0.0
    for _ in range(steps):
        core, action = step(core, weights)
        action = np.asarray(action)
        for name in names:
            sums[name] += alive * np.asarray(core.metrics[name])
        total += alive * np.asarray(core.reward)
        length += alive
        abs_sum += float(np.sum(alive[:, None] * np.abs(action)))
        bound += float(np.sum(alive[:, None] * (np.abs(action) >= 0.99)))
        count += float(np.sum(alive)) * env.action_size
        alive = alive * (1.0 - np.asarray(core.done))
    assert 0 < length.min() < steps, length  # an episode that ended early: the alive mask is exercised
    np.testing.assert_allclose(split["return"], total.mean(), rtol=1e-5)
    for name in names:
        np.testing.assert_allclose(split[name[len("reward_"):]], sums[name].mean(), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(split["rest"], 0.0, atol=1e-3)  # hopper's reward is the sum of its terms
    np.testing.assert_allclose(split["length"], length.mean())
    np.testing.assert_allclose(split["abs_action"], abs_sum / count, rtol=1e-5)
    np.testing.assert_allclose(split["at_bound"], bound / count, rtol=1e-5)
    assert 0 < split["at_bound"] < 1


def test_evaluate_says_it_compiles_and_what_its_video_shows(run_dir, tmp_path):
    """evaluate.py says that it compiles before each compile, prints its figures at 5 significant digits, and its
    video line states the steps the video shows, which end where the episode does (an inverted pendulum falls
    within its 100 steps; --video-steps asks for more); the .mp4 comes without JAX's os.fork() warning (issue 47)."""
    import importlib.util
    import re

    from spgjax.render import check_renderer

    if check_renderer() is not None or not all(importlib.util.find_spec(n) for n in ("imageio", "imageio_ffmpeg")):
        pytest.skip("no offscreen renderer, or no imageio-ffmpeg, for an .mp4")
    video = tmp_path / "episode.mp4"
    done = subprocess.run(EVALUATE + ["--run", str(run_dir), "--video", str(video), "--width", "64", "--height", "48",
                                      "--video-steps", "200"], cwd=ROOT, env=child_env(), text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # one stream: the lines' order
    assert done.returncode == 0, done.stdout
    lines = done.stdout.splitlines()
    compiling = [i for i, line in enumerate(lines)
                 if re.fullmatch(r"evaluate\.py: compiling .+ \(about \d+ s the first time\) \.\.\.", line)]
    table = next(i for i, line in enumerate(lines) if "return mean" in line)
    assert len(compiling) == 2 and compiling[0] < table < compiling[1], done.stdout  # the evaluation, the replay
    assert "os.fork()" not in done.stdout and video.exists(), done.stdout
    for line in lines[table + 1:table + 4]:  # seeds 0 and 1, then all
        for figure in line.split()[1:]:
            assert len(figure.lstrip("-").replace(".", "").lstrip("0")) <= 5, line
    wrote = next(line for line in lines if line.startswith("evaluate.py: wrote"))
    shown = re.search(r"\((\d+) frames, seed 0, episode 0: (\d+) steps, the whole episode \(it ended at step (\d+)\), "
                      r"return ([\d.]+) ", wrote)
    assert shown, wrote
    frames, steps, ended, episode_return = int(shown[1]), int(shown[2]), int(shown[3]), float(shown[4])
    # The reset's frame and one per step; inverted_pendulum's reward is 1 a step, so its return counts the steps.
    assert frames == steps + 1 and ended == steps < 100 and episode_return == steps, wrote
