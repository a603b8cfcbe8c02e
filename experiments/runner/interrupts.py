"""Ctrl-C (SIGINT) as a request the runner (or a live node's loop) acts on at a safe point
(`SigintGuard`), and SIGINT kept from worker processes while they start (`sigint_blocked`)."""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any


class SigintGuard:
    """Turn SIGINT into a request the runner acts on at a safe point.

    While active (in the main thread), SIGINT only sets ``requested``; the runner stops once the
    trial at hand is saved (leaving ``deferred()`` raises KeyboardInterrupt then). It is never raised
    inside a trial: a KeyboardInterrupt raised while a compiled kernel hands back its result (numba
    boxing a NamedTuple runs Python code) can crash the interpreter. Elsewhere (another thread)
    signals keep their handlers and only KeyboardInterrupt counts. Its handler is installed whatever
    the process inherited, so SIGINT counts even where the process started with it ignored (Python
    keeps an inherited SIG_IGN, as a background job of a non-interactive shell has it).
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None  # the SIGINT handler to restore

    def _handle(self, signum, frame) -> None:
        self.requested = True

    def __enter__(self) -> SigintGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    @contextlib.contextmanager
    def deferred(self):
        """Run the block (saving a trial) whole; raise KeyboardInterrupt after it if SIGINT came."""
        yield
        if self.requested:
            raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_blocked():
    """Block SIGINT while workers are forked, so none starts before its initializer ignores it;
    a SIGINT meanwhile reaches the driver when this ends."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX: nothing to block
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)

