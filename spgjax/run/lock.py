"""An advisory lock on a run folder while a process trains or resumes in it: ``OUT/.lock``, holding the holder's pid
and host, created atomically (``O_CREAT | O_EXCL``: of two processes that try at once, one gets it).

A second process is refused with one line naming the holder. A lock left by a process that died (SIGKILL, a lost
machine) is taken over where that can be known: the same host and no process of that pid. A lock from another
host is never taken over (its process cannot be seen from here); the line says how to remove it. Imports no JAX.
"""

from __future__ import annotations

import json
import os
import socket

from spgjax.config import ConfigError

LOCK_FILE = ".lock"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user holds that pid
        return True
    return True


def read_lock(out: str) -> dict | None:
    """The holder recorded in ``out``'s lock ({"pid", "host"}), or None where there is no lock. An unreadable lock
    (a holder killed while writing it) reads as {"pid": None, "host": None}."""
    try:
        with open(os.path.join(out, LOCK_FILE)) as f:
            holder = json.load(f)
        return {"pid": int(holder["pid"]), "host": str(holder["host"])}
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError):
        return {"pid": None, "host": None}


def live_holder(out: str) -> dict | None:
    """The holder of ``out``'s lock where it may be alive (another host's, or a live pid of this one), else None."""
    holder = read_lock(out)
    if holder is None or holder["pid"] is None:
        return None
    if holder["host"] == socket.gethostname() and not _alive(holder["pid"]):
        return None
    return holder


class RunLock:
    """``with RunLock(out) as lock:`` holds ``out``'s lock for the block (``lock.note``: a line to print where a
    stale lock was taken over, else None). ConfigError (one line) where a live process holds it."""

    def __init__(self, out: str):
        self.path = os.path.join(out, LOCK_FILE)
        self.out = out
        self.held = False
        self.note: str | None = None

    def acquire(self) -> "RunLock":
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        for _ in range(2):  # a second try after a stale lock is removed
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = read_lock(self.out)
                if holder is None:  # released between the two calls
                    continue
                if live_holder(self.out) is None:  # stale: unreadable, or a dead pid of this host
                    who = "an unreadable lock" if holder["pid"] is None else f"a lock of pid {holder['pid']}, which has exited"
                    os.remove(self.path)
                    self.note = f"{self.out} had {who}; taken over"
                    continue
                raise ConfigError(f"{self.out} is in use by pid {holder['pid']} on {holder['host']} (its lock "
                                  f"{self.path}); wait for it to finish or stop it, or delete the lock if that "
                                  "process is gone") from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return self
        raise ConfigError(f"{self.out}: could not take its lock {self.path}; try again")

    def release(self) -> None:
        if self.held:
            self.held = False
            try:
                os.remove(self.path)
            except FileNotFoundError:
                pass

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def lock_folder(out: str, cleanup: list) -> str | None:
    """``out`` created where it is missing and locked (ConfigError where a live process holds it), with what undoes
    both appended to ``cleanup`` (run.signals.StopRequest.cleanup: the lock released, a folder this call created
    removed if it is still empty). Returns the note of a stale lock taken over, or None."""
    if not os.path.isdir(out):  # a command refused from here on (exit 2) leaves no empty folder behind
        os.makedirs(out)
        cleanup.append(lambda: os.path.isdir(out) and not os.listdir(out) and os.rmdir(out))
    lock = RunLock(out).acquire()
    cleanup.append(lock.release)
    return lock.note
