"""Render benchmarks/RESULTS.md from the raw JSON files in benchmarks/results/ (no figure is typed by hand)."""

from __future__ import annotations

import glob
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
PLOTS = os.path.join(HERE, "plots")

# The issue-5 targets on the GPU, at the thesis' SPG batch (64): (label, numerator, denominator, bound).
UPDATE_TARGETS = (
    ("SPG sequential / DDPG at M = 8", ("spg-sequential", 8), ("ddpg", 0), 1.3),
    ("SPG sequential, unrolled / DDPG at M = 8", ("spg-sequential-unrolled", 8), ("ddpg", 0), 1.3),
    ("SPG parallel / DDPG at M = 8", ("spg-parallel", 8), ("ddpg", 0), 1.1),
    ("SPG parallel, M = 16 / M = 8", ("spg-parallel", 16), ("spg-parallel", 8), 1.05),
    ("SPG sequential, M = 16 / M = 8 (thesis Table 7.1: fps -31%, 1.45x)", ("spg-sequential", 16),
     ("spg-sequential", 8), None),
)


def _load(pattern: str) -> list[dict]:
    return [json.load(open(p)) | {"file": os.path.relpath(p, HERE)} for p in sorted(glob.glob(os.path.join(HERE, "results", pattern)))]


def _mb(row: dict, key: str) -> str:
    return f"{row[key]:.0f}" if key in row else "-"


def _meta_line(data: dict) -> str:
    m = data["meta"]
    return (f"Device: **{m['device']}** ({m['platform']}, {m.get('cpu_count', '?')} host cores), jax {m['jax']}, "
            f"{m['date']}. Command: `{m['command']}`. Raw: `{data['file']}`.")


def _row(results: list[dict], variant: str, m: int, batch: int) -> dict | None:
    for r in results:
        if r["variant"] == variant and r["num_samples"] == m and r["batch"] == batch:
            return r
    return None


def _us(results: list[dict], variant: str, m: int, batch: int) -> float | None:
    row = _row(results, variant, m, batch)
    return None if row is None else row["median_us"]


def update_ratios(results: list[dict]) -> list[tuple[str, int, float, float | None, float | None]]:
    """(comparison, batch, ratio of update times, target bound or None, ratio of XLA's FLOP counts or None) for
    each UPDATE_TARGETS entry and batch where both sides were measured (benchmarks/update_step.py prints these
    too). Where the time ratio follows the FLOP ratio the device is compute-bound at that size."""
    out = []
    for label, (nv, nm), (dv, dm), bound in UPDATE_TARGETS:
        for b in sorted({r["batch"] for r in results}):
            num, den = _row(results, nv, nm, b), _row(results, dv, dm, b)
            if num and den:
                flops = (num["flops_per_update"] / den["flops_per_update"]
                         if num.get("flops_per_update") and den.get("flops_per_update") else None)
                out.append((label, b, num["median_us"] / den["median_us"], bound, flops))
    return out


def update_step_section(data: dict) -> list[str]:
    results, stem = data["results"], os.path.splitext(os.path.basename(data["file"]))[0]
    out = [_meta_line(data), ""]
    if data["meta"].get("interleaved"):
        out += ["Interleaved (`--interleave`): every setting compiled first, then timed in turn, one call each "
                "per round, so that a drift in the host's speed falls on all settings alike.", ""]
    variants = list(dict.fromkeys(r["variant"] for r in results))
    samples = sorted({r["num_samples"] for r in results if r["num_samples"]})
    out += ["Median microseconds per update (search variants: per search of the whole batch), by M:", "",
            "| variant | batch | " + " | ".join(f"M={m}" if m else "-" for m in [0] + samples) + " |",
            "|---|---|" + "---|" * (len(samples) + 1)]
    for v in variants:
        for b in sorted({r["batch"] for r in results if r["variant"] == v}):
            cells = [_us(results, v, m, b) for m in [0] + samples]
            out.append(f"| {v} | {b} | " + " | ".join("" if c is None else f"{c:.0f}" for c in cells) + " |")
    out += ["", "Ratios (update time, so 1.78x is the thesis' 55% of DDPG's fps). FLOP ratio: the same ratio of XLA's "
            "count of floating-point operations per update (benchmarks/update_step.py `flops_per_update`); a time "
            "ratio near it means the device is compute-bound there, one well below it means fixed costs (launches, "
            "latency) dominate.", "",
            "| comparison | batch | ratio | target | met | FLOP ratio |", "|---|---|---|---|---|---|"]
    gpu = data["meta"]["platform"] == "gpu"
    for label, b, ratio, bound, flops in update_ratios(results):
        met = "-" if bound is None or not gpu else ("yes" if ratio <= bound else "no")
        out.append(f"| {label} | {b} | {ratio:.2f}x | {'-' if bound is None else f'<= {bound}x'} | {met} | "
                   f"{'-' if flops is None else f'{flops:.2f}x'} |")
    out.append("")
    smallest_batch = min(r["batch"] for r in results)
    counted = [r for r in results if r.get("kernels_per_update") and r["batch"] == smallest_batch]
    if counted:
        out += ["Kernels per update, counted in the compiled HLO of the scanned update (`kernels_per_update`: every "
                "fusion, library call and copy, a while body times its trip count), at the smallest batch. Predicates: "
                "while-loop trips and conditionals in one update, each of which a GPU reads back to the host before "
                "it goes on (unless XLA puts the loop in a CUDA graph); a CPU build also loops over threefry's rounds.",
                "", "| variant | M | batch | kernels | predicates | us per update | us per kernel |",
                "|---|---|---|---|---|---|---|"]
        for r in counted:
            per_kernel = r["median_us"] / r["kernels_per_update"]
            out.append(f"| {r['variant']} | {r['num_samples'] or '-'} | {r['batch']} | {r['kernels_per_update']} | "
                       f"{r['predicates_per_update']} | {r['median_us']:.0f} | {per_kernel:.2f} |")
        out.append("")
    os.makedirs(PLOTS, exist_ok=True)
    fig, (ax_m, ax_b) = plt.subplots(1, 2, figsize=(14, 4.5))
    colours = plt.get_cmap("tab20")
    for i, v in enumerate(variants):
        # One colour per variant in both panels; the search alone dashed.
        style = dict(marker="o", color=colours(i % 20), linestyle="--" if v.startswith("search-") else "-", label=v)
        pts = sorted((r["num_samples"], r["median_us"]) for r in results
                     if r["variant"] == v and r["batch"] == smallest_batch and r["num_samples"])
        if len(pts) > 1:
            ax_m.plot(*zip(*pts), **style)
        pts = sorted((r["batch"], r["median_us"]) for r in results
                     if r["variant"] == v and r["num_samples"] in (0, 8))
        if len(pts) > 1:
            ax_b.plot(*zip(*pts), **style)
    ax_m.set(xscale="log", yscale="log", xlabel="M (candidates per state)", ylabel="us per update",
             title=f"cost against M, batch {smallest_batch}")
    ax_b.set(xscale="log", yscale="log", xlabel="batch", ylabel="us per update", title="cost against batch, M = 8")
    for ax in (ax_m, ax_b):
        ax.grid(True, which="both", alpha=0.3)
    # Both panels' lines in one legend (the search alone appears only in the M panel).
    legend = {}
    for ax in (ax_b, ax_m):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(list(legend.values()), list(legend), loc="center right", fontsize=7)
    m = data["meta"]
    fig.suptitle(f"{m['device']}, jax {m['jax']}, {m['date']}", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    png = os.path.join(PLOTS, f"{stem}.png")
    fig.savefig(png, dpi=110)
    plt.close(fig)
    out += [f"![update cost]({os.path.relpath(png, HERE)})", ""]
    return out


def _device(data: dict) -> str:
    m = data["meta"]
    return f"{m['device']}, jax {m['jax']}, {m['date']}"


def _source(data: dict) -> str:
    return f"{_device(data)}, `{os.path.basename(data['file'])}`"


def ppo_rows(files: list[dict]) -> dict:
    """(env, num_envs) -> {"spgjax": row, "brax": row} over ``files`` (one platform's): for spgjax the training-alone
    figure (rows with ``with_eval_sps``) over an earlier file's chunk-with-evaluation one; later files win."""
    rows: dict = {}
    for data in files:
        for r in data["results"]:
            if "sps" not in r or r["sps"] != r["sps"]:
                rows.setdefault((r["env"], r["num_envs"]), {}).setdefault(r.get("library"), r)
                continue
            slot = rows.setdefault((r["env"], r["num_envs"]), {})
            old = slot.get(r["library"])
            if old is None or "sps" not in old or r.get("with_eval_sps") or not old.get("with_eval_sps"):
                slot[r["library"]] = dict(r, file=os.path.basename(data["file"]))
    return rows


def ppo_section() -> list[str]:
    files = _load("*_ppo*.json")
    if not files:
        return []
    out = ["## PPO training throughput against Brax's PPO", "",
           "`benchmarks/ppo_throughput.py`: env steps per second of PPO training, spgjax's `--algo ppo` and Brax's "
           "`brax.training.agents.ppo` on the same env, backend and batch settings (N envs, unrolls of 5, one unroll "
           "per update, 4 epochs of 32 minibatches, policy 4 x 32, value 5 x 256); spgjax: training alone, from the "
           "difference of chunks of several updates and of one (their test episodes cancel); Brax: median of its own "
           "`training/sps` after two epochs (evaluation excluded). Brax squashes actions with tanh, uses swish layers "
           "and resets an ended env to its first state (spgjax: a clipped Gaussian, tanh layers, a fresh reset).",
           ""]
    for platform in ("cpu", "gpu"):
        group = [data for data in files if data["meta"]["platform"] == platform]
        if not group:
            continue
        out += [f"{platform.upper()}, from {len(group)} file(s):", ""] + [f"- {_meta_line(data)}" for data in group] + [""]
        out += ["| env | num_envs | steps per update | spgjax steps/s | Brax steps/s | spgjax / Brax | files |",
                "|---|---|---|---|---|---|---|"]

        def fig(r):
            if r is None:
                return "not run"
            return f"{r['sps']:,.0f}" if "sps" in r and r["sps"] == r["sps"] else f"failed: {r.get('error', '?')}"

        for (env, n), pair in ppo_rows(group).items():
            ours, theirs = pair.get("spgjax"), pair.get("brax")
            both = all(r is not None and "sps" in r and r["sps"] == r["sps"] for r in (ours, theirs))
            steps = (ours or theirs or {}).get("steps_per_update", "")
            names = ", ".join(sorted({f"`{r['file']}`" for r in (ours, theirs) if r is not None and "file" in r}))
            ratio = f"{ours['sps'] / theirs['sps']:.2f}x" if both else ""
            out.append(f"| {env} | {n} | {steps} | {fig(ours)} | {fig(theirs)} | {ratio} | {names} |")
        out.append("")
    return out


def gpu_targets_section() -> list[str]:
    """One row per measured figure of a stated GPU target (issues 4 and 5), gathered from the GPU files."""
    def gpu_files(pattern: str) -> list[dict]:
        return [data for data in _load(pattern) if data["meta"]["platform"] == "gpu"]

    rows = []  # (target, measured, met, device and raw file)
    for data in gpu_files("*update_step*.json"):
        for label, b, ratio, bound, _ in update_ratios(data["results"]):
            if bound is not None:
                rows.append((f"{label} <= {bound}x", f"{ratio:.2f}x at batch {b}", ratio <= bound, _source(data)))
    for data in gpu_files("*rejax*.json"):
        for theirs in data["results"][1::2]:
            ratio = theirs["spgjax_over_rejax"]
            rows.append(("spgjax TD3 >= 1.5x Rejax TD3 steps/s", f"{ratio:.2f}x at {theirs['seeds']} seed(s)",
                         ratio >= 1.5, _source(data)))
    for data in gpu_files("*throughput*.json"):
        for r in data["results"]:
            if r["seeds"] == 64:
                rows.append(("64-seed sweep >= 150,000 aggregate steps/s",
                             f"{r['steps_per_s_total']:,.0f} ({r['algo']}, {r['env']}, num_envs {r['num_envs']}, "
                             f"replay ratio {r['updates_per_step']:g})",
                             r["steps_per_s_total"] >= 150_000, _source(data)))
    for data in gpu_files("*pointgoal_envs*.json"):
        for r in data["results"]:
            if r["level"] == 2 and not r.get("vase_vase_contacts"):
                rows.append(("PointGoal level 2 >= 1,000,000 steps/s", f"{r['steps_per_s']:,.0f} at {r['num_envs']} envs",
                             r["steps_per_s"] >= 1e6, _source(data)))
    for data in gpu_files("*pointgoal_*.json"):
        for r in data["results"]:
            if "model" not in r or r["model"] != "default":
                continue
            if r["num_envs"] == 16384:
                rows.append((f"PointGoal level {r['level']} >= 1,000,000 steps/s at 16384 envs",
                             f"{r['steps_per_s']:,.0f}", r["steps_per_s"] >= 1e6, _source(data)))
            if r["num_envs"] == 1 and r["level"] in (1, 2):
                rows.append((f"PointGoal level {r['level']} <= 1 ms a step at 1 env",
                             f"{r['ms_per_vector_step']:.2f} ms", r["ms_per_vector_step"] <= 1.0, _source(data)))
    for data in gpu_files("*throughput_pointgoal*.json"):
        for r in data["results"]:
            rows.append((f"TD3 on {r['env']}, 8 seeds x 16 envs >= 20,000 steps/s", f"{r['steps_per_s_total']:,.0f}",
                         r["steps_per_s_total"] >= 20_000, _source(data)))
    ppo_files = gpu_files("*_ppo*.json")
    for (env, n), pair in ppo_rows(ppo_files).items():
        ours, theirs = pair.get("spgjax"), pair.get("brax")
        if all(r is not None and "sps" in r and r["sps"] == r["sps"] for r in (ours, theirs)):
            ratio = ours["sps"] / theirs["sps"]
            data = next(d for d in ppo_files if os.path.basename(d["file"]) == ours["file"])
            rows.append((f"spgjax PPO >= Brax PPO steps/s ({env}, same batch settings)",
                         f"{ratio:.2f}x at {n} envs ({ours['sps']:,.0f} vs {theirs['sps']:,.0f})", ratio >= 1.0,
                         _source(data)))
    out = ["## GPU targets", ""]
    if not rows:
        return out + ["No GPU figures yet. The GPU commands are in `benchmarks/run_all.sh` and in each script's "
                      "docstring.", ""]
    out += ["Every measured figure of a stated target, from the sections below. Each file is one run on one "
            "machine; the update-step times of one run spread by about +-10% between its p10 and p90 (see below), "
            "and two runs on two machines differ further (compare the rows the update-step files share), so a ratio "
            "within about 10% of its bound can be met in one run and missed in another.", "",
            "| target | measured | met | device, raw file |", "|---|---|---|---|"]
    out += [f"| {t} | {v} | {'yes' if met else 'no'} | {d} |" for t, v, met, d in rows]
    return out + [""]


def main() -> None:
    out = ["# spgjax benchmark results", "",
           "Generated by `python benchmarks/render_results.py` from the JSON files in `benchmarks/results/`.",
           "Every figure below was measured by the script named beside it; none is copied from elsewhere, except in "
           "the last section, \"Figures stated in prose\", which is written by hand in `benchmarks/NOTES.md`.", ""]
    out += gpu_targets_section()
    out += ["## End-to-end training throughput", "",
            "`benchmarks/train_throughput.py`: environment steps per second of the compiled training loop "
            "(what `experiments/run.py` runs: jit(vmap(chunk)) over seeds; each chunk is `eval_every` env steps of "
            "collect, replay insert and one gradient update per env step, then one 1000-step test episode). "
            "Compilation apart; the first chunk (the warm-up) untimed; median of the timed chunks.", ""]
    for data in _load("*throughput*.json"):
        out += [_meta_line(data), "",
                "| algo | env | physics | seeds | num_envs | replay ratio | batch | networks | steps/s (all seeds) "
                "| steps/s per seed | compile s | chunk temp MB | device peak MB |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['algo']} | {r['env']} | {r.get('backend', '-')} | {r['seeds']} | {r['num_envs']} | {r['updates_per_step']:g} | "
                       f"{r['batch_size']} | "
                       f"{'-'.join(map(str, r['actor_hidden']))} | {r['steps_per_s_total']:.0f} | "
                       f"{r['steps_per_s_per_seed']:.0f} | {r['compile_s']:.1f} | {_mb(r, 'temp_mb')} | "
                       f"{_mb(r, 'device_peak_mb')} |")
        best64 = [r["steps_per_s_total"] for r in data["results"] if r["seeds"] == 64]
        if best64 and data["meta"]["platform"] == "gpu":
            out.append(f"\n64 vmapped seeds: best {max(best64):,.0f} aggregate steps/s against the 150,000 target.")
        out.append("")
    out += ["## spgjax TD3 against Rejax TD3", "",
            "`benchmarks/rejax_td3.py`: both libraries' compiled TD3 loops in one process on the same Brax env and "
            "backend, 256-256 ReLU networks, batch 256, one update per env step, chunks of `eval_every` steps each "
            "ending in one test episode; warm-up chunk untimed, median of the timed chunks; seeds vmapped in both.", ""]
    for data in _load("*rejax*.json"):
        out += [_meta_line(data) + f" Rejax {data['meta'].get('rejax', '?')}.", "",
                "| env | seeds | spgjax steps/s | Rejax steps/s | spgjax / Rejax | compile s (spgjax, Rejax) |",
                "|---|---|---|---|---|---|"]
        rows = data["results"]
        for ours, theirs in zip(rows[0::2], rows[1::2]):
            out.append(f"| {ours['env']} | {ours['seeds']} | {ours['steps_per_s_total']:.0f} | "
                       f"{theirs['steps_per_s_total']:.0f} | {theirs['spgjax_over_rejax']:.2f}x | "
                       f"{ours['compile_s']:.0f}, {theirs['compile_s']:.0f} |")
        out.append("")
    out += ppo_section()
    out += ["## Update-step cost", "",
            "`benchmarks/update_step.py`: one jitted gradient update of each algorithm (thesis networks, "
            "halfcheetah-sized inputs, a fixed batch: replay sampling apart), timed as a jitted lax.scan of several "
            "updates per call, synchronised, median over many calls; and the SPG search alone.", ""]
    for data in _load("*update_step*.json"):
        out += update_step_section(data)
    out += ["## Environment backends", "",
            "`benchmarks/env_backends.py`: env steps/s through spgjax's `VecEnv` (uniform random actions, "
            "auto-reset included), the measurement behind `--backend auto`.", ""]
    for data in _load("*env_backends*.json"):
        out += [_meta_line(data), "", "| env | backend | num_envs | steps/s | compile s |", "|---|---|---|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['env']} | {r['backend']} | {r['num_envs']} | {r['steps_per_s']:.0f} | {r['compile_s']:.1f} |")
        out.append("")
    out += ["## Prioritised replay", "",
            "`benchmarks/per_benchmark.py`: one sample (batch 256) plus one priority update, per step of a jitted "
            "lax.scan carrying the buffer state (as in training), halfcheetah-sized transitions; spgjax's sum tree "
            "against Flashbax's prioritised flat buffer.", ""]
    for data in _load("*per*.json"):
        out += [_meta_line(data) + f" Flashbax {data['meta'].get('flashbax', '-')}.", "",
                "| buffer size | spgjax ms | flashbax ms |", "|---|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['size']} | {r['spgjax_ms']:.3f} | {r.get('flashbax_ms', float('nan')):.3f} |")
        out.append("")
    out += ["## PointGoal environments", "",
            "`benchmarks/pointgoal_envs.py`: env steps/s of pointgoal0/1/2 through spgjax's `VecEnv` (uniform random "
            "actions; 10 MJX substeps, lidars, costs, goal respawns and fresh-layout resets included), one jitted "
            "lax.scan per call, compilation apart. `cost rate` is the fraction of steps with cost 1 under random "
            "actions. Reference: Safety-Gymnasium 1.0.0 itself on one CPU core "
            "(`benchmarks/safety_gymnasium_speed.py`, random actions). The tables without a model column "
            "(2026-12-14) time the model before issue 16: MuJoCo's solver budget, every vase simulated, and the "
            "substep order that integrated each step's first substep with the previous action.", ""]
    for data in _load("*pointgoal_envs*.json"):
        out += [_meta_line(data), "", "| level | num_envs | steps/s | compile s | cost rate |", "|---|---|---|---|---|"]
        for r in data["results"]:
            variant = " (vase-vase contacts)" if r.get("vase_vase_contacts") else ""
            out.append(f"| {r['level']}{variant} | {r['num_envs']} | {r['steps_per_s']:.0f} | {r['compile_s']:.1f} | "
                       f"{r['cost_rate']:.3f} |")
        best2 = max((r["steps_per_s"] for r in data["results"] if r["level"] == 2 and not r.get("vase_vase_contacts")),
                    default=None)
        if best2 is not None and data["meta"]["platform"] == "gpu":
            out.append(f"\nLevel 2, best over num_envs: {best2:,.0f} steps/s against the 1,000,000 target.")
        out.append("")
    out += ["### PointGoal models: default, faithful and a smaller solver budget (issue 16)", "",
            "`benchmarks/pointgoal_envs.py --model NAME=JSON` (the GPU rows: `benchmarks/pointgoal_speed.sh`). "
            "`default`: the levels' defaults (Newton solver capped at 10 iterations and 8 line-search steps; level 2 "
            "simulates at most 3 vases at once, the others asleep). `faithful`: MuJoCo's solver budget (100 and 50) "
            "and every vase simulated, the model before issue 16. `it1`: 1 iteration and 4 line-search steps, which "
            "misses the fixtures' vase-contact limits (for scale only). `ms/step`: wall time of one vector step, "
            "all envs at once (the latency a test episode or a few-env training step waits for). The two CPU "
            "tables of 2026-12-18 time the step's program before 11d36a9 (ebb82fa: two copies of the forward pass, "
            "in the substep scan and after it) and after it (one copy, in a scan of substeps + 1 passes), run one "
            "after the other on one machine.", ""]
    for data in _load("*pointgoal_*.json"):
        if not all("model" in r for r in data["results"]):
            continue
        out += [_meta_line(data), "", "| model | level | num_envs | steps/s | ms/step | compile s | cost rate |",
                "|---|---|---|---|---|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['model']} | {r['level']} | {r['num_envs']} | {r['steps_per_s']:.0f} | "
                       f"{r['ms_per_vector_step']:.2f} | {r['compile_s']:.1f} | {r['cost_rate']:.3f} |")
        out.append("")
    out += ["### PointGoal step levers, timed against each other (issue 45)", "",
            "`benchmarks/pointgoal_levers.py`: each variant is a `PointGoalConfig` override of the step's program; "
            "all are compiled first, then each round times one call of every variant in turn (order rotated), so "
            "that the machine's drift falls on all alike. `vs baseline`: the median over rounds of the baseline's "
            "call time over the variant's in the same round (above 1: faster), with the lowest and highest round. "
            "`substep_sensors=false`: sensors only at the closing forward; `reuse_kinematics` (at commit 076985c, "
            "removed after this measurement): the first substep took the position and velocity stages of the "
            "previous step's closing forward; `solver_loop=fixed`: "
            "the Newton solve as a scan of `solver_iterations` passes instead of MJX's tolerance-stopped while loop "
            "(spgjax/envs/mjx_stages.py). The H100 tables of 2026-12-24 are experiments/GPU_QUEUE.md's entry 8 in "
            "three calls: in the first, each env count's level 2 was cut by its 270 s limit before its rounds, so "
            "level 2 ran again alone (1 env: 3 rounds; 4096 envs: 2 rounds of 50 steps). There `fixed10` and "
            "`fixed2` override `solver_loop` alone, so they take the sensors once like `sensors_once`, the "
            "default since the CPU tables; read them against `sensors_once`. These tables' commands were recorded "
            "before benchmarks/common.py quoted each argument: a `--variant`'s JSON needs its quotes back to run "
            "again.", ""]
    for data in _load("*pointgoal_levers*.json"):
        out += [_meta_line(data) + f" {data['meta'].get('num_envs')} envs, {data['meta'].get('scan_steps')} vector "
                f"steps a call, {data['meta'].get('rounds')} rounds.", "",
                "| variant | overrides | level | steps/s (median) | vs baseline, median [min, max] | compile s |",
                "|---|---|---|---|---|---|"]
        for r in data["results"]:
            overrides = ", ".join(f"{k}={v}" for k, v in r["overrides"].items()) or "(the defaults then)"
            out.append(f"| {r['variant']} | {overrides} | {r['level']} | {r['steps_per_s']:.0f} | "
                       f"{r['ratio_median']:.3f} [{r['ratio_min']:.3f}, {r['ratio_max']:.3f}] | {r['compile_s']:.1f} |")
        out.append("")
    for data in _load("*safety_gymnasium*.json"):
        out += [_meta_line(data), "", "| level | Safety-Gymnasium steps/s (one core) |", "|---|---|"]
        for r in data["results"]:
            out.append(f"| {r['level']} | {r['steps_per_s']:.0f} |")
        out.append("")
    out += ["## Seeds sharded across devices", "",
            "`benchmarks/sharded_sweep.py`: aggregate env steps/s of one vmapped sweep with its seeds sharded across "
            "N devices (`--devices N`; shard_map over a 1-D mesh); efficiency = steps/s on N / (N x steps/s on 1).", ""]
    sharded = _load("*sharded_sweep*.json")
    if not sharded:
        out += ["No figures yet: no machine with several GPUs has been lent (tests/test_sharding.py checks the "
                "sharded sweep on forced CPU devices).", ""]
    for data in sharded:
        out += [_meta_line(data), "", "| algo | env | seeds | devices | steps/s | efficiency | compile s |",
                "|---|---|---|---|---|---|---|"]
        for r in data["results"]:
            eff = "-" if r["efficiency"] is None else f"{r['efficiency']:.2f}"
            out.append(f"| {r['algo']} | {r['env']} | {r['seeds']} | {r['devices']} | {r['steps_per_s_total']:.0f} | "
                       f"{eff} | {r['compile_s']:.1f} |")
        out.append("")
    # The figures stated in prose (moved from the README and the flags' help texts), kept by hand in NOTES.md.
    notes = os.path.join(HERE, "NOTES.md")
    if os.path.exists(notes):
        with open(notes) as f:
            out += [f.read().rstrip("\n"), ""]
    with open(os.path.join(HERE, "RESULTS.md"), "w") as f:
        f.write("\n".join(out))


if __name__ == "__main__":
    main()
