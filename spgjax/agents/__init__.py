"""Agents: what each algorithm learns and how one gradient update changes it.

- ``offpolicy``: the deterministic actor-critic family (DDPG, TD3, SPG, SPG+TD3, SPGR+TD3): the agent state,
  the actor objectives and the update step.
"""
