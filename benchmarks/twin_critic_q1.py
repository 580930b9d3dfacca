"""Q1 of twin critics two ways: every critic evaluated and the first kept (``critic_apply(...)[0]``, what the
DPG actor loss and the q1 search did before) against the first critic alone (``networks.q1_apply``).

Times the TD3 actor-loss gradient, the two forms alternating in one process so that a noisy host affects
both alike, and checks that their gradients agree. Prints the device, jax version and date.

    python benchmarks/twin_critic_q1.py --batch 256
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import run_meta  # noqa: E402

from spgjax.networks import make_networks  # noqa: E402

OBS_SIZE, ACTION_SIZE = 17, 6  # halfcheetah


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=15, help="alternating timed calls of each form")
    parser.add_argument("--grads-per-call", type=int, default=20)
    args = parser.parse_args()
    if min(args.batch, args.rounds, args.grads_per_call) < 1:
        parser.error("--batch, --rounds and --grads-per-call must be positive")
    params_key, critic_key, obs_key = jax.random.split(jax.random.key(0), 3)
    networks = make_networks(OBS_SIZE, ACTION_SIZE, (256, 256), (256, 256), 0, 2)  # TD3's networks
    actor, critic = networks.actor_init(params_key), networks.critic_init(critic_key)
    obs = jax.random.normal(obs_key, (args.batch, OBS_SIZE))

    def every_critic_then_first(actor_params):
        return -jnp.mean(networks.critic_apply(critic, obs, networks.actor_apply(actor_params, obs))[0])

    def first_critic_alone(actor_params):
        return -jnp.mean(networks.q1_apply(critic, obs, networks.actor_apply(actor_params, obs)))

    def repeated(loss):  # grads_per_call dependent gradients in one jitted call
        def body(_, params):
            return jax.tree.map(lambda p, g: p + 1e-9 * g, params, jax.grad(loss)(params))
        return jax.jit(lambda params: jax.lax.fori_loop(0, args.grads_per_call, body, params))

    forms = {"critic_apply(...)[0]": repeated(every_critic_then_first), "q1_apply": repeated(first_critic_alone)}
    for fn in forms.values():
        jax.block_until_ready(fn(actor))  # compile
    times = {name: [] for name in forms}
    for _ in range(args.rounds):
        for name, fn in forms.items():
            start = time.perf_counter()
            jax.block_until_ready(fn(actor))
            times[name].append(1e6 * (time.perf_counter() - start) / args.grads_per_call)
    diff = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(
        jax.tree.leaves(jax.grad(every_critic_then_first)(actor)), jax.tree.leaves(jax.grad(first_critic_alone)(actor))))
    meta = run_meta()
    print(f"{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}; batch {args.batch}")
    for name, values in times.items():
        print(f"{name:22s} {np.median(values):8.0f} us per TD3 actor-loss gradient (median of {args.rounds})")
    print(f"largest gradient difference: {diff:.3g}")


if __name__ == "__main__":
    main()
