"""Ctrl-C and SIGTERM: a command stops with one line and exit 128 + the signal number (130, 143).

Outside a DEM scene the signal stops the command at once (its outputs are written whole or not at
all). Inside a scene's stepping loop (`deferred`) the integrator may be halfway through a step, so
the signal is only noted; the scene takes it at its next safe point (`pending`), writes its
checkpoint there and stops, and `--resume` continues from that checkpoint. A second signal while
one is pending stops at once.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; `what` says what was kept and how to go on."""

    def __init__(self, signum: int, what: str = "outputs are written whole or not at all; nothing half-written"):
        super().__init__(what)
        self.signum, self.what = signum, what

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


_deferring = 0
_pending: int | None = None


def _handler(signum: int, frame) -> None:
    global _pending
    if _deferring and _pending is None:
        _pending = signum
        return
    raise Interrupted(signum)


@contextmanager
def installed() -> Iterator[None]:
    """Route SIGINT and SIGTERM through this module while the block runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _handler) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def deferred() -> Iterator[None]:
    """Inside: a signal is noted for the next `pending` check instead of raised. A signal still
    pending when the block ends is raised then, unless an error is on its way out (it wins)."""
    global _deferring, _pending
    _deferring += 1
    try:
        yield
    except BaseException:
        _deferring -= 1
        if not _deferring:
            _pending = None
        raise
    _deferring -= 1
    if not _deferring and _pending is not None:
        signum, _pending = _pending, None
        raise Interrupted(signum)


def pending() -> int | None:
    """The signal noted inside `deferred`, if any."""
    return _pending


def take(what: str) -> None:
    """Stop for the pending signal (after the caller saved what it had), saying what was kept."""
    global _pending
    signum, _pending = _pending, None
    raise Interrupted(signum, what)
