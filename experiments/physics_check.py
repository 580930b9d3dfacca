#!/usr/bin/env python3
"""Issue 44, item 2: Brax's hopper, walker2d, halfcheetah and ant on the mjx backend against Gymnasium's v5 envs
of the same names, and spgjax's own v5 envs on MJX (spgjax/envs/mujoco_v5.py) against both.

    python experiments/physics_check.py [--steps 100] [--out experiments/results/issue44-physics-check]

For each env it prints, and writes into --out as physics_check.json and physics_check.txt:

1. the two MuJoCo models side by side, as each env steps them: Brax's XML as brax.io.mjcf loads it (bodies without
   joints fused into their parents) with the options brax's env sets for mjx, and Gymnasium's XML as Gymnasium
   loads it; every field that differs (options, frame skip and dt, masses, joints, geoms and which geom pairs
   can collide, actuators, the initial state), then the env settings (observation size, reward weights, healthy
   ranges, reset noise);
2. one-step replays along a random-action trajectory of Gymnasium's env (--steps steps, reset where it
   terminates): from each of Gymnasium's states, with its action, one step of Brax's env, of spgjax's v5 env and of
   Gymnasium's own (each from Gymnasium's set_state). The errors of the next observation (on the part Brax's
   shares with Gymnasium's) and of each reward term, and each simulator's per-term reward sums over the replayed
   steps, with the termination count.

Brax's and spgjax's steps compile once per env (about 10-25 s each on the 2-core CPU); the whole run takes a few
minutes there.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from importlib import metadata

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ENVS = {  # spgjax's v5 name: (brax's name, brax's XML, Gymnasium's id)
    "hopper-v5": ("hopper", "hopper.xml", "Hopper-v5"),
    "walker2d-v5": ("walker2d", "walker2d.xml", "Walker2d-v5"),
    "halfcheetah-v5": ("halfcheetah", "half_cheetah.xml", "HalfCheetah-v5"),
    "ant-v5": ("ant", "ant.xml", "Ant-v5"),
}
# Gymnasium's reward terms, and the name brax's env gives each.
BRAX_TERM_NAMES = {"reward_survive": ("reward_survive", "reward_healthy"),
                   "reward_forward": ("reward_forward", "reward_run"),
                   "reward_ctrl": ("reward_ctrl",), "reward_contact": ("reward_contact",)}
PACKAGES = ("jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "gymnasium", "numpy")
DEFAULT_OUT = os.path.join("experiments", "results", "issue44-physics-check")


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    return f"{os.cpu_count()}-core CPU ({model}), no GPU used"


# ----------------------------------------------------------------------------------------------------------------
# The models.


def enum_name(enum, value: int) -> str:
    for member in enum.__members__.values():
        if int(member) == int(value):
            return member.name
    return str(value)


def disabled_flags(mujoco, flags: int) -> list[str]:
    return [member.name for member in mujoco.mjtDisableBit.__members__.values() if int(flags) & int(member)]


def collision_pairs(mujoco, model) -> list[str]:
    """The geom pairs MuJoCo's broad phase can collide (contype/conaffinity, parent-child and same-body filters)."""
    def name(geom: int) -> str:
        return model.geom(geom).name or f"geom{geom}"

    pairs = []
    for a in range(model.ngeom):
        for b in range(a + 1, model.ngeom):
            weld_a, weld_b = model.body_weldid[model.geom_bodyid[a]], model.body_weldid[model.geom_bodyid[b]]
            if weld_a == weld_b:
                continue
            parent_a = model.body_weldid[model.body_parentid[weld_a]]
            parent_b = model.body_weldid[model.body_parentid[weld_b]]
            filter_parent = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
            if filter_parent and weld_a and weld_b and (weld_a == parent_b or weld_b == parent_a):
                continue
            contype, conaffinity = model.geom_contype, model.geom_conaffinity
            if (contype[a] & conaffinity[b]) or (contype[b] & conaffinity[a]):
                pairs.append(f"{name(a)}-{name(b)}")
    return pairs


def rounded(value):
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(f"{float(value):.6g}")
    if isinstance(value, np.ndarray):
        return rounded(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    return value


def model_fields(mujoco, model, options, frame_skip: int, init_qpos) -> dict:
    """The fields compared, by name: options (``options`` holds the ones the env sets itself), per-body,
    per-joint, per-geom and per-actuator values keyed by name."""
    fields = {
        "opt.timestep": rounded(float(options["timestep"])),  # brax's mjx model holds it in float32
        "frame_skip": frame_skip,
        "dt": rounded(float(options["timestep"]) * frame_skip),
        "opt.integrator": enum_name(mujoco.mjtIntegrator, options["integrator"]),
        "opt.solver": enum_name(mujoco.mjtSolver, options["solver"]),
        "opt.iterations": int(options["iterations"]),
        "opt.ls_iterations": int(options["ls_iterations"]),
        "opt.tolerance": float(model.opt.tolerance),
        "opt.cone": enum_name(mujoco.mjtCone, model.opt.cone),
        "opt.disableflags": disabled_flags(mujoco, options["disableflags"]),
        "opt.gravity": rounded(model.opt.gravity),
        "nq, nv, nu": [model.nq, model.nv, model.nu],
        "bodies": model.nbody,
        "geoms": model.ngeom,
        "total mass": rounded(float(model.body_mass.sum())),
        "init qpos": rounded(init_qpos),
        "colliding geom pairs": collision_pairs(mujoco, model),
    }
    def body_label(b: int) -> str:
        # Unnamed bodies (ant's shins) by the joint that moves them, or as their parent's jointless child.
        if model.body(b).name:
            return model.body(b).name
        if model.body_jntnum[b]:
            return f"(body of {model.joint(model.body_jntadr[b]).name})"
        return f"(jointless child of {body_label(model.body_parentid[b])})"

    for b in range(1, model.nbody):
        label = body_label(b)
        fields[f"body {label}: mass"] = rounded(model.body_mass[b])
        fields[f"body {label}: inertia"] = rounded(model.body_inertia[b])
    for j in range(model.njnt):
        label = model.joint(j).name
        dof = model.jnt_dofadr[j]
        fields[f"joint {label}: damping, armature, stiffness"] = rounded(
            [model.dof_damping[dof], model.dof_armature[dof], model.jnt_stiffness[j]])
        fields[f"joint {label}: range"] = rounded(model.jnt_range[j]) if model.jnt_limited[j] else "unlimited"
    for g in range(model.ngeom):
        label = model.geom(g).name or f"geom{g}"
        fields[f"geom {label}: contype, conaffinity, condim"] = rounded(
            [model.geom_contype[g], model.geom_conaffinity[g], model.geom_condim[g]])
        fields[f"geom {label}: friction"] = rounded(model.geom_friction[g])
        fields[f"geom {label}: margin, solref, solimp"] = rounded(
            [model.geom_margin[g], *model.geom_solref[g], *model.geom_solimp[g][:3]])
    for a in range(model.nu):
        label = model.actuator(a).name or model.joint(model.actuator_trnid[a, 0]).name
        fields[f"actuator {label}: gear, ctrlrange"] = rounded([model.actuator_gear[a, 0],
                                                                *model.actuator_ctrlrange[a]])
    return fields


def env_settings(brax_env, gym_env) -> dict:
    """The env-level settings both envs keep as attributes (None where one has no such setting)."""
    names = ("_forward_reward_weight", "_ctrl_cost_weight", "_contact_cost_weight", "_healthy_reward",
             "_terminate_when_unhealthy", "_healthy_z_range", "_healthy_angle_range", "_healthy_state_range",
             "_contact_force_range", "_reset_noise_scale", "_exclude_current_positions_from_observation",
             "_include_cfrc_ext_in_observation", "_use_contact_forces")
    out = {}
    for name in names:
        brax_value, gym_value = getattr(brax_env, name, None), getattr(gym_env, name, None)
        if brax_value is not None or gym_value is not None:
            out[name.lstrip("_")] = [rounded(brax_value), rounded(gym_value)]
    return out


# ----------------------------------------------------------------------------------------------------------------
# The replays.


def gymnasium_trajectory(gym_env, steps: int, seed: int) -> dict:
    """Gymnasium's one-step transitions along its own random-action trajectory (each from set_state)."""
    gym_env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        qpos, qvel = gym_env.data.qpos.copy(), gym_env.data.qvel.copy()
        action = rng.uniform(-1, 1, gym_env.action_space.shape).astype(np.float32)
        gym_env.set_state(qpos, qvel)
        obs, reward, terminated, _, info = gym_env.step(action)
        rows.append({"qpos": qpos, "qvel": qvel, "action": action, "obs": obs, "reward": reward,
                     "terminated": terminated, **{k: v for k, v in info.items() if k.startswith("reward_")}})
        if terminated:
            gym_env.reset(seed=int(rng.integers(1 << 30)))
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


def brax_replay(jax, brax_env, gym_model, brax_model, trajectory) -> dict:
    """Brax's env stepped once from each of Gymnasium's states. Brax's hopper and walker2d have no ``ref`` on
    rootz (their qpos[1] is 0 where Gymnasium's is 1.25): Brax's q = Gymnasium's qpos - its qpos0 + Brax's."""
    import jax.numpy as jnp
    from brax.envs.base import State

    offset = np.asarray(brax_model.qpos0) - np.asarray(gym_model.qpos0)
    template = jax.eval_shape(brax_env.reset, jax.random.key(0))
    metrics = {name: jnp.zeros((), jnp.float32) for name in template.metrics}

    def one(_, inputs):
        q, qd, action = inputs
        zero = jnp.float32(0.0)
        state = State(pipeline_state=brax_env.pipeline_init(q, qd), obs=jnp.zeros(template.obs.shape), reward=zero,
                      done=zero, metrics=dict(metrics))
        stepped = brax_env.step(state, action)
        return None, (stepped.obs, stepped.reward, stepped.done, stepped.metrics)

    program = jax.jit(lambda q, qd, a: jax.lax.scan(one, None, (q, qd, a))[1])
    obs, reward, done, terms = program(jnp.asarray(trajectory["qpos"] + offset, jnp.float32),
                                       jnp.asarray(trajectory["qvel"], jnp.float32),
                                       jnp.asarray(trajectory["action"], jnp.float32))
    return {"obs": np.asarray(obs), "reward": np.asarray(reward), "terminated": np.asarray(done) > 0,
            **{name: np.asarray(value) for name, value in terms.items()}}


def spgjax_replay(jax, env, trajectory) -> dict:
    import jax.numpy as jnp

    def one(_, inputs):
        q, v, action = inputs
        stepped = env.step(env.set_state(q, v), action)
        return None, (stepped.obs, stepped.reward, stepped.done, stepped.metrics)

    program = jax.jit(lambda q, v, a: jax.lax.scan(one, None, (q, v, a))[1])
    obs, reward, done, terms = program(*(jnp.asarray(trajectory[k], jnp.float32) for k in ("qpos", "qvel", "action")))
    return {"obs": np.asarray(obs), "reward": np.asarray(reward), "terminated": np.asarray(done) > 0,
            **{name: np.asarray(value) for name, value in terms.items()}}


def compare(replay: dict, trajectory: dict, positions: int, velocities: int, term_names) -> dict:
    """Errors of a replay against Gymnasium's transitions; ``positions`` + ``velocities`` observation entries
    are compared (the part both observations share)."""
    obs, ref = replay["obs"].astype(np.float64), trajectory["obs"]
    position_error = np.abs(obs[:, :positions] - ref[:, :positions])
    velocity_error = np.abs(obs[:, positions:positions + velocities] - ref[:, positions:positions + velocities])
    out = {"obs positions: max |error|": position_error.max(), "obs positions: mean |error|": position_error.mean(),
           "obs velocities: max |error|": velocity_error.max(), "obs velocities: mean |error|": velocity_error.mean(),
           "reward: max |error|": np.abs(replay["reward"] - trajectory["reward"]).max(),
           "reward: mean |error|": np.abs(replay["reward"] - trajectory["reward"]).mean(),
           "obs velocities: steps with an error above 1e-3": int((velocity_error.max(1) > 1e-3).sum()),
           "terminated: steps that disagree": int((replay["terminated"] != trajectory["terminated"]).sum())}
    if obs.shape[1] > positions + velocities:
        out["obs contact forces: max |error|"] = np.abs(obs[:, positions + velocities:] -
                                                        ref[:, positions + velocities:]).max()
    for term, names in term_names.items():
        name = next((n for n in names if n in replay), None)
        if term in trajectory and name is not None:
            out[f"{term} ({name}): max |error|"] = np.abs(replay[name] - trajectory[term]).max()
    return {key: rounded(value) for key, value in out.items()}


def term_sums(replay: dict, names) -> dict:
    sums = {"reward": rounded(replay["reward"].sum()), "terminations": int(np.sum(replay["terminated"]))}
    for term, aliases in names.items():
        name = next((n for n in aliases if n in replay), None)
        if name is not None:
            sums[f"{term} ({name})" if name != term else term] = rounded(np.sum(replay[name]))
    return sums


# ----------------------------------------------------------------------------------------------------------------


def check_env(name: str, steps: int, seed: int, log) -> dict:
    import gymnasium
    import jax
    import mujoco
    from etils import epath

    from spgjax._quiet import silenced
    from spgjax.envs import mujoco_v5

    brax_name, brax_xml, gym_id = ENVS[name]
    with silenced():
        import brax.envs
        from brax.io import mjcf

        brax_env = brax.envs.get_environment(brax_name, backend="mjx")
        brax_model = mjcf.load_mjmodel(epath.resource_path("brax") / "envs" / "assets" / brax_xml)
    with silenced():  # MuJoCo's compiler warns of half_cheetah.xml's settotalmass
        gym_env = gymnasium.make(gym_id).unwrapped
    gym_model = gym_env.model
    opt = brax_env.sys.opt  # brax's mjx ant overrides the solver options of its XML here
    brax_options = {key: getattr(opt, key) for key in ("timestep", "integrator", "solver", "iterations",
                                                       "ls_iterations", "disableflags")}
    gym_options = {key: getattr(gym_model.opt, key) for key in brax_options}
    brax_fields = model_fields(mujoco, brax_model, brax_options, int(brax_env._n_frames),
                               np.asarray(brax_env.sys.init_q))
    gym_fields = model_fields(mujoco, gym_model, gym_options, int(gym_env.frame_skip), gym_env.init_qpos)
    differences = {}
    for field in list(dict.fromkeys([*brax_fields, *gym_fields])):
        pair = [brax_fields.get(field, "(none)"), gym_fields.get(field, "(none)")]
        if pair[0] != pair[1]:
            differences[field] = pair
    settings = env_settings(brax_env, gym_env)
    settings["observation size"] = [int(brax_env.observation_size), int(gym_env.observation_space.shape[0])]

    log(f"\n=== {name}: brax {brax_name!r} (mjx) against Gymnasium {gym_id} ===")
    log(f"model fields that differ ({len(differences)} of {len(gym_fields)}; [brax, gymnasium]):")
    for field, (brax_value, gym_value) in differences.items():
        log(f"  {field}: {brax_value}  |  {gym_value}")
    log("env settings [brax, gymnasium]:")
    for field, pair in settings.items():
        log(f"  {field}: {pair[0]}  |  {pair[1]}{'' if pair[0] == pair[1] else '   <- differs'}")

    start = time.time()
    trajectory = gymnasium_trajectory(gym_env, steps, seed)
    env = mujoco_v5.make(name)
    positions, velocities = gym_model.nq - env.skipped_positions, gym_model.nv
    term_names = {term: aliases for term, aliases in BRAX_TERM_NAMES.items() if term in trajectory}
    with silenced():
        brax_out = brax_replay(jax, brax_env, gym_model, brax_model, trajectory)
    brax_s = time.time() - start
    spgjax_out = spgjax_replay(jax, env, trajectory)
    spgjax_s = time.time() - start - brax_s
    replays = {"brax mjx": compare(brax_out, trajectory, positions, velocities, term_names),
               "spgjax v5 (mjx)": compare(spgjax_out, trajectory, positions, velocities,
                                          {term: (term,) for term in term_names})}
    sums = {"gymnasium": term_sums(trajectory, {term: (term,) for term in term_names}),
            "brax mjx": term_sums(brax_out, term_names),
            "spgjax v5 (mjx)": term_sums(spgjax_out, {term: (term,) for term in term_names})}
    log(f"one-step replays of {steps} Gymnasium transitions (random actions, seed {seed}; compile and run: brax "
        f"{brax_s:.0f} s, spgjax {spgjax_s:.0f} s). Errors against Gymnasium's next observation and terms:")
    for label, figures in replays.items():
        log(f"  {label}:")
        for key, value in figures.items():
            log(f"    {key}: {value}")
    log("  per-term reward sums over the replayed steps:")
    for label, figures in sums.items():
        log(f"    {label}: " + ", ".join(f"{k} {v}" for k, v in figures.items()))
    gym_env.close()
    return {"brax": brax_name, "gymnasium": gym_id, "model_differences": differences,
            "fields_compared": len(gym_fields), "env_settings": settings, "one_step_replays": replays,
            "reward_sums": sums, "replayed_steps": steps, "seed": seed}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--steps", type=int, default=100, help="one-step replays per env (default 100)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"folder for the outputs (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.makedirs(args.out, exist_ok=True)
    lines: list[str] = []

    def log(line: str = "") -> None:
        print(line, flush=True)
        lines.append(line)

    versions = {package: metadata.version(package) for package in PACKAGES}
    header = {"date": datetime.date.today().isoformat(), "machine": machine(), "python": platform.python_version(),
              "versions": versions,
              "command": "python experiments/physics_check.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    log(f"physics_check.py, {header['date']}, {header['machine']}")
    log("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + f", python {header['python']}")
    report = {**header, "envs": {}}
    for name in args.envs:
        report["envs"][name] = check_env(name, args.steps, args.seed, log)
    with open(os.path.join(args.out, "physics_check.json"), "w") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(args.out, "physics_check.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {os.path.join(args.out, 'physics_check.json')} and physics_check.txt", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
