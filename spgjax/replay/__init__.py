"""Replay buffers that live on the device, inside the compiled training chunk.

- ``base``: the ``Transition`` stored, the ``ReplayBuffer`` interface of four pure functions, and the ring
  write every buffer shares;
- ``uniform``: uniform sampling;
- ``prioritised``: proportional prioritised replay over a sum tree (thesis chapter 4);
- ``resize``: a buffer's size in bytes, and its capacity padded for a run extended to more steps.
"""

from spgjax.replay.base import ReplayBuffer, ReplayState, SampleInfo, Transition, empty_storage, ring_add
from spgjax.replay.prioritised import PrioritisedState, prioritised_replay
from spgjax.replay.resize import pad_capacity, replay_bytes
from spgjax.replay.uniform import uniform_replay

__all__ = ["PrioritisedState", "ReplayBuffer", "ReplayState", "SampleInfo", "Transition", "empty_storage",
           "pad_capacity", "prioritised_replay", "replay_bytes", "ring_add", "uniform_replay"]
