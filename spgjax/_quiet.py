"""Silencing what brax and MuJoCo print while they load, kept apart so that envs/vec.py and envs/pointgoal.py can both use
it without importing each other."""

from __future__ import annotations

import contextlib
import os
import sys
import warnings


@contextlib.contextmanager
def silenced():
    """Silence what brax and MuJoCo print while loading (not errors: those still raise).

    mujoco.mjx prints "Failed to import warp" (an optional GPU backend) and MuJoCo's compiler prints a
    deprecation notice for brax's models at the C level, so file descriptors 1 and 2 are redirected too.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        with warnings.catch_warnings(), contextlib.redirect_stdout(open(os.devnull, "w")):
            warnings.simplefilter("ignore")
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [devnull]:
            os.close(fd)
