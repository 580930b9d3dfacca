"""Fields of nested dataclass pytrees by dotted path ("agent.actor_opt_state"): read and replaced."""

from __future__ import annotations

import dataclasses


def get_path(tree, path: str):
    """The field at a dotted path of nested dataclasses ("agent.actor_opt_state")."""
    for name in path.split("."):
        tree = getattr(tree, name)
    return tree


def has_path(tree, path: str) -> bool:
    """Whether every field of a dotted path exists (a reward-only agent has no "agent.multiplier")."""
    for name in path.split("."):
        if not dataclasses.is_dataclass(tree) or name not in {f.name for f in dataclasses.fields(tree)}:
            return False
        tree = getattr(tree, name)
    return True


def set_path(tree, path: str, value):
    """``tree`` with the field at a dotted path replaced, level by level."""
    head, _, rest = path.partition(".")
    return replace(tree, **{head: set_path(getattr(tree, head), rest, value) if rest else value})


def replace(node, **changes):
    """A copy of a dataclass with fields changed: flax's ``.replace``, or ``dataclasses.replace`` for plain frozen
    dataclasses (``HParams``)."""
    return node.replace(**changes) if hasattr(node, "replace") else dataclasses.replace(node, **changes)
