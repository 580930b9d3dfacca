"""Ctrl-C and SIGTERM during a run, and the worker thread that lets the main thread answer them at once."""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + the signal's number, as a shell reports it


class StopRequest:
    """Ctrl-C and SIGTERM, handled between chunks instead of as a KeyboardInterrupt inside JAX.

    The first signal asks the host loop to stop at the end of the current chunk (after a checkpoint); while
    nothing has trained yet (compiling), it stops at once. A second signal stops at once. "At once" is
    ``os._exit``: the files on disk are complete (each is written to a temporary name and renamed), and
    skipping the interpreter's teardown avoids the segmentation fault that ending Python while XLA's compiler
    threads run gave (4 of 4 Ctrl-C presses during compilation, before this).
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.training = False  # set once the first chunk has started: from then on a stop saves first
        self.message = ""  # what the line printed on an immediate stop says about the folder
        self.cleanup: list = []  # what must run on every way out, os._exit's included (the run folder's lock)

    def run_cleanup(self) -> None:
        while self.cleanup:
            self.cleanup.pop()()

    def exit_now(self, code: int):
        """``os._exit(code)`` after the cleanup (see the class docstring for why not a return)."""
        self.run_cleanup()
        sys.stderr.flush()
        os._exit(code)

    def install(self) -> None:
        """Handle Ctrl-C and SIGTERM from now on. Where a run before this one in the same process (a suite's
        earlier program) installed its own and a signal reached it after that run had ended, the request is this
        one's: it was meant for the process, and the caller (``runner.main``) stops before starting anything."""
        # Its own copy of stderr: while brax and MuJoCo load, fd 2 points at /dev/null (_quiet.silenced).
        self._stderr = os.dup(2)
        for signum in SIGNAL_EXIT:
            earlier = getattr(signal.getsignal(signum), "__self__", None)
            if isinstance(earlier, StopRequest) and earlier.signum is not None and self.signum is None:
                self.signum = earlier.signum
            signal.signal(signum, self._handle)

    def _say(self, text: str) -> None:
        sys.stderr.flush()
        os.write(getattr(self, "_stderr", 2), text.encode())

    def _handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.signum is not None or not self.training:
            self._say(f"\nrun.py: {name}: stopped{' before training started' if not self.training else ''}."
                      f"{(' ' + self.message) if self.message else ''}\n")
            self.exit_now(SIGNAL_EXIT[signum])
        self.signum = signum
        self._say(f"\nrun.py: {name}: stopping after the current chunk, with a checkpoint ({name} again stops at "
                  "once)\n")

    def answer(self) -> int:
        """The exit status of a request that a run has answered without stopping the process (it finished its last
        chunk, or did not start), and the request cleared: a later run in the same process starts, unless another
        signal comes."""
        code = self.exit_code
        self.signum = None
        return code

    @property
    def name(self) -> str:
        """The requested signal's name ("SIGTERM")."""
        return signal.Signals(self.signum).name

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def exit_code(self) -> int:
        return SIGNAL_EXIT.get(self.signum, 130)


def in_worker(fn):
    """``fn()`` in a thread while the main thread waits in short joins, so that a signal is handled when it
    arrives rather than when a long JAX call (a compilation, a chunk) returns."""
    box: dict[str, Any] = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as err:  # re-raised in the main thread
            box["error"] = err

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if "error" in box:
        raise box["error"]
    return box["value"]
