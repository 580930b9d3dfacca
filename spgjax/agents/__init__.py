"""Agents: what each algorithm learns and how one gradient update changes it.

- ``base``: the protocols the loops call (``Agent`` for the off-policy loop, ``OnPolicyAgent`` for the on-policy
  one), the ``Metric`` an agent logs, and the optimiser helpers every agent shares.
- ``offpolicy``: the deterministic actor-critic family (DDPG, TD3, SPG, SPG+TD3, SPGR+TD3): the agent state,
  the actor objectives and the update step.
- ``cost_critic``: the cost critic Q^c and the skeleton of a cost-aware agent (``make_cost_aware``).
- ``multiplier``: the Lagrange multiplier (Adam or PID).
- ``lagrangian``: DDPG-Lag and TD3-Lag. ``safe_spg``: Safe-SPG. ``safety_layer``: the Safety Layer around any
  deterministic actor. ``ppo``: PPO and PPO-Lag.
"""
