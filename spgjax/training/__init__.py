"""Training loops, as factories of pure functions that the caller jits and vmaps over seeds.

- ``offpolicy``: ``make_train`` of the off-policy family: collect, store, update, in compiled chunks, with an
  in-jit evaluation after each.
- ``onpolicy``: ``make_train`` of PPO: rollouts of num_envs x unroll_length steps, then epochs x minibatches of
  updates, in compiled chunks with the same evaluation (not yet behind the CLI).
- ``evaluation``: the deterministic-policy evaluation every loop shares (``make_evaluate``).
"""
