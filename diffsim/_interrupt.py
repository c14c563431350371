"""Ctrl-C held until a loop reaches a point where stopping is clean.

A Ctrl-C raises KeyboardInterrupt wherever Python happens to be: inside emcee's call of the
log-posterior, emcee's bare `except:` prints "Exception while calling your likelihood
function", every walker's parameters and a traceback before passing it on. Inside
`deferred_interrupt()` the first Ctrl-C only sets a flag; the loop calls `check()` between
its steps, and the KeyboardInterrupt is raised there, where the loop saves what it has. A
second Ctrl-C interrupts at once (Python's own handler is back by then), for a loop stuck
inside one step.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class DeferredInterrupt:
    """Whether a Ctrl-C came; `check()` raises KeyboardInterrupt if one did."""

    def __init__(self):
        self.requested = False

    def check(self) -> None:
        if self.requested:
            self.requested = False
            raise KeyboardInterrupt


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[DeferredInterrupt]:
    """Hold the first SIGINT until `check()`; outside the main thread, or where SIGINT is not
    Python's default handler (an embedding program's own), nothing changes."""
    state = DeferredInterrupt()
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield state
        return

    def hold(signum, frame):
        state.requested = True
        signal.signal(signal.SIGINT, signal.default_int_handler)  # a second one is at once

    signal.signal(signal.SIGINT, hold)
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
