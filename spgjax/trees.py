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
    """Whether every field of a dotted path exists (a reward-only agent has no "agent.multiplier")."""
    for name in path.split("."):
        if not dataclasses.is_dataclass(tree) or name not in {f.name for f in dataclasses.fields(tree)}:
            return False
        tree = getattr(tree, name)
    return True


def find_field(tree, name: str, prefix: str = "") -> str | None:
    """The dotted path of the first field called ``name`` in nested dataclasses, or in nested dicts keyed by field
    name (a checkpoint's saved tree), searched breadth first (the shallowest wins); None if there is none."""
    level = [(prefix, tree)]
    while level:
        deeper = []
        for path, node in level:
            if dataclasses.is_dataclass(node):
                children = [(f.name, getattr(node, f.name)) for f in dataclasses.fields(node)]
            elif isinstance(node, dict):
                children = list(node.items())
            else:
                continue
            for child_name, child in children:
                child_path = f"{path}.{child_name}" if path else child_name
                if child_name == name:
                    return child_path
                deeper.append((child_path, child))
        level = deeper
    return None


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
