"""A short learning run on a real Brax task: TD3's test return on reacher clearly rises."""

import jax
import numpy as np

from spgjax import make_train, resolve


def test_td3_learns_reacher():
    config, hparams = resolve(dict(algo="td3", env="reacher", steps=6_000, eval_every=1_000, warmup_steps=1_000,
                                   eval_episodes=4))
    trainer = make_train(config)
    state = jax.jit(trainer.init)(jax.random.key(0), hparams)
    chunk = jax.jit(trainer.chunk, donate_argnums=0)
    returns = []
    for _ in range(config.num_chunks):
        state, metrics = chunk(state)
        returns.append(float(metrics.test_return))
    assert np.all(np.isfinite(returns))
    # The first evaluation (end of warm-up, one update) is the untrained policy: about -900 per 1000 steps,
    # mostly control cost. 5,000 steps of TD3 bring it above -250 (about -150 measured on a 2-core CPU).
    assert returns[0] < -500, returns
    assert max(returns[-2:]) > -250, returns
    assert max(returns[-2:]) > returns[0] + 400, returns
