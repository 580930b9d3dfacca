"""Training loops, as factories of pure functions that the caller jits and vmaps over seeds. Each loop module has
``make_trainer(config, env, agent, seed_axis)``; ``spgjax.make_train(config)`` (spgjax/build.py) picks the one that
the algorithm's registry entry names and builds its env and agent.

- ``base``: the ``Trainer`` every loop returns, and what the host loop applies to any state between chunks.
- ``offpolicy``: the off-policy family: collect, store, update, in compiled chunks, with an in-jit evaluation
  after each.
- ``onpolicy``: PPO and PPO-Lag: rollouts of num_envs x unroll_length steps, then epochs x minibatches of
  updates, in compiled chunks with the same evaluation.
- ``evaluation``: the deterministic-policy evaluation every loop shares (``make_evaluate``).
- ``metrics``: what a chunk logs (``ChunkMetrics``) and the divergence guard's reading of it.
"""
