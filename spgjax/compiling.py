"""The line printed before a long first compile: without it, the Gymnasium face's first reset and step and
evaluate.py's evaluation are tens of seconds of silence on a CPU.

The figures are rough, for a 2-core CPU: PointGoal's reset and first step (MJX with its layout and lidar code)
compile in about 20 s each, Brax's own envs and the MJX -v5 tasks in about 5-15 s. A GPU, or a persistent
compilation cache that holds the program, takes less.
"""

from __future__ import annotations

import sys


def first_compile_seconds(env: str) -> int:
    """About how long the first compile of an env's reset, step or evaluation takes on a 2-core CPU."""
    return 20 if "pointgoal" in env.lower() else 10


def announce(prefix: str, what: str, env: str) -> None:
    """``PREFIX: compiling WHAT (about N s the first time) ...`` on stderr, before a compile of ``env``'s code."""
    print(f"{prefix}: compiling {what} (about {first_compile_seconds(env)} s the first time) ...", file=sys.stderr,
          flush=True)
