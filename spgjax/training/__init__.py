"""Training loops, as factories of pure functions that the caller jits and vmaps over seeds.

- ``offpolicy``: ``make_train`` of the off-policy family: collect, store, update, in compiled chunks, with an
  in-jit evaluation after each.
- ``evaluation``: the deterministic-policy evaluation every loop shares (``make_evaluate``).
"""
