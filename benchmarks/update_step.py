"""Cost of one jitted gradient update (and of the SPG search alone) against M and the batch size.

The update is spgjax's own (``spgjax.agents.offpolicy.make_update``), with the thesis' networks per algorithm
(``config.ALGO_DEFAULTS``: DDPG and SPG 400-300, TD3, SPG+TD3 and SPGR+TD3 256-256 with twin critics) on
halfcheetah-sized inputs. Each timed call is one jitted ``lax.scan`` of ``--updates-per-call`` updates on a
fixed batch (replay sampling apart), the agent state donated; the figure is the median call time over
``--repeats`` calls (each synchronised with block_until_ready) divided by the updates per call. An even count
keeps TD3's delayed actor step at its average share. Compilation is timed apart. With ``--interleave`` every
setting is compiled first and the settings are then timed in turn, one call each per round, so that a host
whose speed drifts slows all of them alike (the CPU figures are measured so).

Variants: ddpg, td3, spg-sequential (XLA's rolled loop, ``--no-search-unroll``) and spg-sequential-unrolled
(its rounds unrolled, spgjax's default since the first H100 run), spg-parallel, spg-chunked (K = 2), spg-td3,
spgr-td3 (sequential search, rolled), and search-{sequential,sequential-unrolled,parallel,chunked}:
``spgjax.agents.offpolicy.batched_search`` with SPG's critic, nothing else.

    python benchmarks/update_step.py --quick --interleave --out benchmarks/results/cpu_update_step.json  # CPU
    python benchmarks/update_step.py --out $OUT/gpu_update_step.json                                    # GPU
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from common import run_meta, write_results  # noqa: E402
from render_results import update_ratios  # noqa: E402

from spgjax import resolve  # noqa: E402
from spgjax.agents.offpolicy import batched_search, init_agent, make_spec, make_update  # noqa: E402
from spgjax.networks import make_networks  # noqa: E402
from spgjax.replay import Transition  # noqa: E402
from spgjax.search import search_rounds  # noqa: E402
from spgjax.training.base import hparams_to_arrays  # noqa: E402

OBS_SIZE, ACTION_SIZE = 18, 6  # brax halfcheetah
# name -> (algo, search mode, unrolled search rounds, the search alone)
VARIANTS = {
    "ddpg": ("ddpg", "sequential", False, False),
    "td3": ("td3", "sequential", False, False),
    "spg-sequential": ("spg", "sequential", False, False),
    "spg-sequential-unrolled": ("spg", "sequential", True, False),
    "spg-parallel": ("spg", "parallel", False, False),
    "spg-chunked": ("spg", "chunked", False, False),
    "spg-td3": ("spg-td3", "sequential", False, False),
    "spgr-td3": ("spgr-td3", "sequential", False, False),
    "search-sequential": ("spg", "sequential", False, True),
    "search-sequential-unrolled": ("spg", "sequential", True, True),
    "search-parallel": ("spg", "parallel", False, True),
    "search-chunked": ("spg", "chunked", False, True),
}
SEARCH_VARIANTS = tuple(v for v, spec in VARIANTS.items() if spec[3])
SAMPLES = (1, 2, 4, 8, 12, 16, 32, 64)
BATCHES = (64, 128, 256, 1024, 4096)


def variant_config(variant: str, num_samples: int, batch: int, unroll: bool | None = None):
    """(TrainConfig, HParams) of a variant: its algorithm's thesis defaults, M and the batch overridden
    (and the search's unrolling, if ``unroll`` is given)."""
    algo, search, variant_unroll, _ = VARIANTS[variant]
    unroll = variant_unroll if unroll is None else unroll
    # Chunked: K = 2 rounds where M allows it (M = 1 has one round).
    rounds = 2 if num_samples % 2 == 0 else 1
    return resolve(dict(algo=algo, search=search, spg_samples=num_samples, search_rounds=rounds, search_unroll=unroll,
                        batch_size=batch,
                        warmup_steps=max(batch, 10_000), buffer_size=max(batch, 1_000_000)))


def random_batch(key: jax.Array, batch: int) -> Transition:
    obs_key, action_key, reward_key, next_key = jax.random.split(key, 4)
    return Transition(obs=jax.random.normal(obs_key, (batch, OBS_SIZE)),
                      action=jax.random.uniform(action_key, (batch, ACTION_SIZE), minval=-1, maxval=1),
                      reward=jax.random.normal(reward_key, (batch,)),
                      next_obs=jax.random.normal(next_key, (batch, OBS_SIZE)),
                      terminated=jnp.zeros((batch,)), cost=jnp.zeros((batch,)),
                      constraints=jnp.zeros((batch, 0)))


def one_update(variant: str, num_samples: int, batch: int, unroll: bool | None = None):
    """(one update or search as a scan body ``(carry, key) -> (carry, None)``, its initial carry, a key, config)."""
    config, hparams = variant_config(variant, num_samples, batch, unroll)
    networks = make_networks(OBS_SIZE, ACTION_SIZE, config.actor_hidden, config.critic_hidden,
                             config.critic_action_layer, config.num_critics)
    agent_key, batch_key, run_key = jax.random.split(jax.random.key(0), 3)
    hp = hparams_to_arrays(hparams)
    agent = init_agent(agent_key, networks, hp.actor_lr, hp.critic_lr)
    data = random_batch(batch_key, batch)

    if VARIANTS[variant][3]:
        rounds = search_rounds(config.search, config.spg_samples, config.search_rounds)

        def one(carry, key):
            total = carry
            policy = networks.actor_apply(agent.actor_params, data.obs)
            noise = jax.random.normal(key, (batch, num_samples, ACTION_SIZE))
            found = batched_search(networks, agent.critic_params, data.obs, policy, data.action, noise,
                                   hp.sigma2_start, rounds, config.search_unroll, config.search_critic)
            # Summed into the carry so that nothing of the search is dead code.
            return total + jnp.sum(found.action) + jnp.sum(found.q_best), None

        carry = jnp.float32(0.0)
    else:
        update = make_update(make_spec(config, networks), networks)
        weights = jnp.ones((batch,))

        def one(carry, key):
            agent, _, _ = update(carry, data, weights, hp, key)
            return agent, None

        # Distinct buffers: the target networks start as the same arrays as the online ones, and a buffer
        # cannot be donated twice.
        carry = jax.tree.map(jnp.copy, agent)

    return one, carry, run_key, config


def build(variant: str, num_samples: int, batch: int, updates_per_call: int):
    """(jitted step function, its initial carry, a key, config): one call runs ``updates_per_call`` updates or
    searches."""
    one, carry, run_key, config = one_update(variant, num_samples, batch)

    def step(carry, key):
        keys = jax.random.split(key, updates_per_call)
        carry, _ = jax.lax.scan(one, carry, keys)
        return carry

    return jax.jit(step, donate_argnums=0), carry, run_key, config


def flops_per_update(variant: str, num_samples: int, batch: int) -> float | None:
    """XLA's count of floating-point operations in one update (or search), from the lowered HLO.

    XLA counts a while loop's body once, whatever its trip count, so the count is taken of one update with the
    search's rounds unrolled (the same arithmetic as the scanned form). TD3's delayed actor step sits in a
    ``lax.cond`` and is counted as taken. None where this jax gives no count.
    """
    one, carry, key, _ = one_update(variant, num_samples, batch, unroll=True)
    # Lowered for the CPU wherever this runs: the count is of the program, not of a device, and jax 0.11.2
    # gave no count for a GPU lowering (the first H100 run's file has none).
    try:
        # Abstract arguments: the H100 run of 2026-12-15 recorded no count when the concrete carry, already
        # placed on the GPU, was passed to a CPU lowering (this form works on the CPU; not yet re-run on a GPU).
        abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (carry, key))
        cost = jax.jit(one).trace(*abstract).lower(lowering_platforms=("cpu",)).cost_analysis()
    except Exception:  # a jax without trace/lowering_platforms or cost analysis: no count, not a failed run
        return None
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost  # older jax: one dict per computation
    return float(cost["flops"]) if cost and "flops" in cost else None


# HLO instructions that launch no kernel of their own (views, tuples, plumbing); while, conditional and call
# are counted through the computations they run.
_NO_KERNEL = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "after-all", "partition-id",
              "replica-id", "opt-barrier", "add-dependency", "domain"}
_INSTRUCTION = re.compile(r"^\s+(?:ROOT\s+)?%?[\w.\-]+\s*=\s*.*?\s([a-z][\w\-]*)\(")
_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")


def kernels_per_update(hlo_text: str, updates_per_call: int) -> tuple[int | None, int | None]:
    """Kernels one update launches, counted in the compiled (optimised, fused) HLO of a call.

    Every instruction of a non-fused computation that is not plumbing (``_NO_KERNEL``) is one kernel: a
    fusion, a library call (cuBLAS GEMM), a copy. A while loop counts its body and condition times its known
    trip count (a rolled search round is one trip); a conditional counts its largest branch (TD3's delayed
    actor step as taken). ``predicates`` counts the loop trips and conditionals: in XLA's GPU runtime each
    one copies its predicate to the host before the next kernel can be chosen (unless the loop is put in a
    CUDA graph). On a CPU, threefry's rounds are while loops too (a GPU build fuses them). The update is the
    body of the call's scan of ``updates_per_call`` steps. Returns (kernels, predicates), (None, None) if that
    scan is not found.
    """
    computations: dict[str, list[str]] = {}
    current, scan = None, None
    for line in hlo_text.splitlines():
        header = _HEADER.match(line)
        if header and not line.startswith((" ", "HloModule")):
            current = computations.setdefault(header.group(1), [])
        elif current is not None and line.startswith(" "):
            current.append(line)
            # The scan of build()'s step: a while of updates_per_call trips at the top level of jit(step).
            if (" while(" in line and 'op_name="jit(step)/while"' in line
                    and f'"known_trip_count":{{"n":"{updates_per_call}"}}' in line):
                scan = line

    def attr(line: str, name: str) -> list[str]:
        m = re.search(name + r"=\{([^}]*)\}", line) or re.search(name + r"=(%?[\w.\-]+)", line)
        return [c.strip().lstrip("%") for c in m.group(1).split(",")] if m else []

    def count(name: str) -> tuple[int, int]:
        kernels = trips = 0
        for line in computations.get(name, []):
            m = _INSTRUCTION.match(line)
            op = m.group(1) if m else ""
            if op == "while":
                n = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
                n = int(n.group(1)) if n else 1
                body = [count(c) for c in attr(line, "body") + attr(line, "condition")]
                kernels += n * sum(k for k, _ in body)
                trips += n * (1 + sum(t for _, t in body))
            elif op == "conditional":
                branches = [count(c) for c in attr(line, "branch_computations")
                            + attr(line, "true_computation") + attr(line, "false_computation")]
                kernels += max((k for k, _ in branches), default=0)
                trips += 1 + max((t for _, t in branches), default=0)
            elif op == "call":
                k, t = count((attr(line, "to_apply") or [""])[0])
                kernels, trips = kernels + k, trips + t
            elif op and op not in _NO_KERNEL:
                kernels += 1
        return kernels, trips

    if scan is None:
        return None, None
    kernels, trips = count(attr(scan, "body")[0])
    cond_kernels, _ = count(attr(scan, "condition")[0])
    return kernels + cond_kernels, trips


class Setting:
    """One compiled (variant, M, batch) setting, ready to be timed call by call."""

    def __init__(self, variant: str, num_samples: int, batch: int, updates_per_call: int, repeats: int):
        # num_samples 0 (DDPG, TD3: no search) is recorded as 0 and built with M = 1, which they ignore.
        self.variant, self.num_samples, self.batch = variant, num_samples, batch
        self.updates_per_call, self.repeats = updates_per_call, repeats
        step, self.carry, key, self.config = build(variant, max(num_samples, 1), batch, updates_per_call)
        self.keys = jax.random.split(key, repeats + 1)
        t0 = time.perf_counter()
        self.compiled = step.lower(self.carry, self.keys[0]).compile()
        self.compile_s = time.perf_counter() - t0
        self.flops = flops_per_update(variant, max(num_samples, 1), batch)
        self.kernels, self.predicates = kernels_per_update(self.compiled.as_text(), updates_per_call)
        self.carry = self.compiled(self.carry, self.keys[0])  # first run: allocation and autotuning, untimed
        jax.block_until_ready(self.carry)
        self.times: list[float] = []

    def time_one_call(self) -> None:
        key = self.keys[len(self.times) + 1]
        t = time.perf_counter()
        self.carry = self.compiled(self.carry, key)
        jax.block_until_ready(self.carry)
        self.times.append(time.perf_counter() - t)

    def result(self) -> dict:
        times, per = sorted(self.times), 1e6 / self.updates_per_call
        config = self.config
        return dict(variant=self.variant, num_samples=self.num_samples, batch=self.batch,
                    updates_per_call=self.updates_per_call, repeats=self.repeats,
                    networks=f"{'-'.join(map(str, config.actor_hidden))}", num_critics=config.num_critics,
                    search=config.search, unrolled=config.search_unroll, median_us=per * times[len(times) // 2],
                    p10_us=per * times[len(times) // 10], p90_us=per * times[(9 * len(times)) // 10],
                    compile_s=self.compile_s, flops_per_update=self.flops,
                    kernels_per_update=self.kernels, predicates_per_update=self.predicates)


def measure(variant: str, num_samples: int, batch: int, updates_per_call: int, repeats: int) -> dict:
    """Compile one setting and time its ``repeats`` calls back to back."""
    setting = Setting(variant, num_samples, batch, updates_per_call, repeats)
    for _ in range(repeats):
        setting.time_one_call()
    return setting.result()


def measure_interleaved(settings: list[tuple[str, int, int]], updates_per_call: int, repeats: int) -> list[dict]:
    """Compile every setting, then time them in turn, one call each per round, ``repeats`` rounds.

    On a shared host whose speed drifts (this project's 2-core CPUs: +-30% between back-to-back runs of the
    grid), a slow spell then falls on every setting alike instead of on whichever ran during it, so the
    ratios between settings hold even when the absolute figures move.
    """
    prepared = [Setting(v, m, b, updates_per_call, repeats) for v, m, b in settings]
    for _ in range(repeats):
        for setting in prepared:
            setting.time_one_call()
    return [setting.result() for setting in prepared]


def grid(quick: bool, variants: list[str], samples: list[int], batches: list[int]) -> list[tuple[str, int, int]]:
    """(variant, M, batch) settings. M is 0 for DDPG and TD3 (no search).

    The full grid is every SPG variant at every M and batch. ``--quick``: every variant at M = 8 over the
    batches, and the M sweep at the first batch for spg-sequential (rolled and unrolled), spg-parallel and the
    searches.
    """
    settings = []
    for variant in variants:
        if variant in ("ddpg", "td3"):
            settings += [(variant, 0, b) for b in batches]
            continue
        for b in batches:
            for m in samples:
                if quick and not (m == 8 or (b == batches[0] and variant in (
                        "spg-sequential", "spg-sequential-unrolled", "spg-parallel", *SEARCH_VARIANTS))):
                    continue
                settings.append((variant, m, b))
    return settings


def print_row(r: dict) -> None:
    print(f"{r['variant']:18s} M {r['num_samples']:3d} batch {r['batch']:5d}: {r['median_us']:9.1f} us/update "
          f"(p10 {r['p10_us']:.1f}, p90 {r['p90_us']:.1f}; compile {r['compile_s']:.1f}s)", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--samples", nargs="+", type=int, default=list(SAMPLES), help="values of M")
    parser.add_argument("--batches", nargs="+", type=int, default=list(BATCHES))
    parser.add_argument("--quick", action="store_true", help="M = 8 everywhere, the M sweep at the first batch only (the CPU mode, and the GPU's shorter grid)")
    parser.add_argument("--updates-per-call", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--interleave", action="store_true",
                        help="compile every setting first, then time them in turn, one call each per round (for a "
                             "noisy host; the JSON is written once, at the end)")
    parser.add_argument("--out", default=None,
                        help="JSON file to write (rewritten after every row; with --interleave, once at the end)")
    args = parser.parse_args()
    if args.updates_per_call < 1 or args.repeats < 1 or min(args.samples) < 1 or min(args.batches) < 1:
        parser.error("--updates-per-call, --repeats, --samples and --batches must be positive")
    meta = run_meta(obs_size=OBS_SIZE, action_size=ACTION_SIZE, interleaved=args.interleave)
    settings = grid(args.quick, args.variants, args.samples, args.batches)
    if args.interleave:
        results = measure_interleaved(settings, args.updates_per_call, args.repeats)
        write_results(args.out, meta, results)
        for r in results:
            print_row(r)
    else:
        results = []
        for variant, m, b in settings:
            results.append(measure(variant, m, b, args.updates_per_call, args.repeats))
            write_results(args.out, meta, results)  # row by row: a run stopped for time keeps what it measured
            print_row(results[-1])
    print(f"\n{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}")
    for label, batch, ratio, bound, flops in update_ratios(results):
        print(f"batch {batch:5d}  {label}: {ratio:.2f}x" + ("" if bound is None else f" (target <= {bound}x)")
              + ("" if flops is None else f"; XLA FLOP ratio {flops:.2f}x"))


if __name__ == "__main__":
    main()
