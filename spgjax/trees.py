"""Fields of nested dataclass pytrees by dotted path ("agent.actor_opt_state"): read, found and replaced."""

from __future__ import annotations

import dataclasses


def get_path(tree, path: str):
    """The field at a dotted path of nested dataclasses ("agent.actor_opt_state"), or of nested dicts keyed by
    field name (a checkpoint's saved tree)."""
    for name in path.split("."):
        tree = tree[name] if isinstance(tree, dict) else getattr(tree, name)
    return tree


def has_path(tree, path: str) -> bool:
    """Whether every field of a dotted path exists, in nested dataclasses or nested dicts (a reward-only agent has no
    "agent.multiplier")."""
    for name in path.split("."):
        if isinstance(tree, dict):
            if name not in tree:
                return False
            tree = tree[name]
        elif dataclasses.is_dataclass(tree) and name in {f.name for f in dataclasses.fields(tree)}:
            tree = getattr(tree, name)
        else:
            return False
    return True


def set_path(tree, path: str, value):
    """``tree`` with the field at a dotted path replaced, level by level; in nested dicts, missing levels are
    made."""
    head, _, rest = path.partition(".")
    if isinstance(tree, dict):
        return {**tree, head: set_path(tree.get(head, {}), rest, value) if rest else value}
    return replace(tree, **{head: set_path(getattr(tree, head), rest, value) if rest else value})


def replace(node, **changes):
    """A copy of a dataclass with fields changed: flax's ``.replace``, or ``dataclasses.replace`` for plain frozen
    dataclasses (``HParams``)."""
    return node.replace(**changes) if hasattr(node, "replace") else dataclasses.replace(node, **changes)
