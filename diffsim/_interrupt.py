"""Ctrl-C and SIGTERM held until a loop reaches a point where stopping is clean.

A Ctrl-C raises KeyboardInterrupt wherever Python happens to be (and the CLI's SIGTERM handler
raises `Terminated` likewise): inside emcee's call of the log-posterior, emcee's bare `except:`
prints "Exception while calling your likelihood function", every walker's parameters and a
traceback before passing it on. Inside `deferred_interrupt()` the first signal only sets a
flag; the loop calls `check()` between its steps, and the exception is raised there, where the
loop saves what it has. A second signal interrupts at once (the handler before is back by
then), for a loop stuck inside one step.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler's stop, `kill`): handled where Ctrl-C is, so a long run
    writes its checkpoint and says how to resume, then exits 143."""


class DeferredInterrupt:
    """Which signal came, if any; `check()` raises its exception."""

    def __init__(self):
        self.pending: type[KeyboardInterrupt] | None = None

    def check(self) -> None:
        if self.pending is not None:
            pending, self.pending = self.pending, None
            raise pending


def _raises_terminated(handler) -> bool:
    return getattr(handler, "raises", None) is Terminated


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[DeferredInterrupt]:
    """Hold the first SIGINT (Python's default handler) or SIGTERM (the CLI's handler, which
    raises `Terminated`) until `check()`; outside the main thread, or where a signal has an
    embedding program's own handler, nothing changes for that signal."""
    state = DeferredInterrupt()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    held = {}
    for signum, exception, ours in (
        (
            signal.SIGINT,
            KeyboardInterrupt,
            signal.getsignal(signal.SIGINT) is signal.default_int_handler,
        ),
        (signal.SIGTERM, Terminated, _raises_terminated(signal.getsignal(signal.SIGTERM))),
    ):
        if ours:
            held[signum] = signal.getsignal(signum)

            def hold(signum, frame, exception=exception):
                state.pending = state.pending or exception
                signal.signal(signum, held[signum])  # a second one is at once

            signal.signal(signum, hold)
    try:
        yield state
    finally:
        for signum, before in held.items():
            signal.signal(signum, before)


def raise_terminated(signum, frame):
    """The CLI's SIGTERM handler."""
    raise Terminated


raise_terminated.raises = Terminated
