"""Short learning runs on a real Brax task: TD3's and SPG's test returns on reacher clearly rise."""

import jax
import numpy as np
import pytest

from spgjax import make_train, resolve


def _returns(settings):
    config, hparams = resolve(dict(env="reacher", steps=6_000, eval_every=1_000, warmup_steps=1_000, eval_episodes=4,
                                   **settings))
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk, donate_argnums=0)
    returns = []
    for _ in range(config.num_chunks):
        state, metrics = chunk(state)
        returns.append(float(metrics.test_return))
    return returns


# SPG with its Table 7.2 defaults (400-300 networks, batch 64, M = 8, sequential search, sigma^2 1 -> 0.01 over
# the run) but Adam 1e-3: the thesis' 1e-4 is set for million-step runs and barely moves in 5,000 updates.
# Measured on a 2-core CPU (seeds 0 / 1 / 2): -294 / -109 / -179 at the end, from about -1100 to -2000 untrained.
@pytest.mark.parametrize("algo, settings", [("td3", {}), ("spg", dict(actor_lr=1e-3, critic_lr=1e-3))])
def test_learns_reacher(algo, settings):
    returns = _returns(dict(algo=algo, **settings))
    assert np.all(np.isfinite(returns))
    # The first evaluation (end of warm-up, one update) is the untrained policy: about -900 to -2000 per 1000
    # steps, mostly control cost. 5,000 steps bring it above -250 (TD3: about -150 measured on a 2-core CPU).
    assert returns[0] < -500, returns
    assert max(returns[-2:]) > -250, returns
    assert max(returns[-2:]) > returns[0] + 400, returns
