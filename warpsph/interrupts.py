"""Signals that end a run: SIGINT (Ctrl-C), SIGTERM and SIGHUP.

The command line installs `handler` for all three before it imports anything heavy; each then raises
`Interrupted` (a KeyboardInterrupt that knows its signal), so a run ends the way Ctrl-C ends it: the
frames written so far kept, one line, exit status 128 + the signal number (130, 143, 129). Inside
`held()` (imports: pxr's module set-up catches and prints exceptions raised in it, which would lose a
Ctrl-C) a signal is only recorded and raised when the block ends. `deferred()` holds the signals
while a frame is written, wherever Python handles them (also for library users, for SIGINT).
"""
from __future__ import annotations

import contextlib
import signal
import threading

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal; `signum` is the signal, `exit_status` 128 + signum."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal_name(signum))

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_status(exc: KeyboardInterrupt) -> int:
    """128 + the signal that raised `exc` (a plain KeyboardInterrupt is SIGINT: 130)."""
    return getattr(exc, "exit_status", 128 + signal.SIGINT)


_held = 0
_pending: list = []


def handler(signum, frame) -> None:
    """The command line's handler of SIGNALS: raise Interrupted now, or when `held()` ends."""
    if _held:
        if not _pending:
            _pending.append(signum)
        return
    raise Interrupted(signum)


def install() -> dict:
    """Install `handler` for SIGNALS (main thread only); returns the previous handlers for `restore`."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, handler) for s in SIGNALS}


def restore(previous: dict) -> None:
    for s, h in previous.items():
        signal.signal(s, signal.SIG_DFL if h is None else h)  # None: set outside Python
    _pending.clear()


@contextlib.contextmanager
def held():
    """Record the signals `handler` gets inside the block and raise the first when it ends."""
    global _held
    _held += 1
    try:
        yield
    finally:
        _held -= 1
    if not _held and _pending:
        signum = _pending.pop()
        raise Interrupted(signum)


@contextlib.contextmanager
def deferred():
    """Hold SIGINT, and SIGTERM / SIGHUP where a Python handler takes them, until the block ends, so a
    frame is written whole: its USD sample and its diagnostics row together, or neither. Then the
    first one caught is delivered as its previous handler would have (SIG_IGN: dropped; SIGINT with no
    Python handler: KeyboardInterrupt). Only the main thread can take signals; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {}
    for s in SIGNALS:
        if s == signal.SIGINT or callable(signal.getsignal(s)):
            previous[s] = signal.signal(s, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)  # None: set outside Python
    if caught:
        signum = caught[0]
        h = previous[signum]
        if callable(h):
            h(signum, None)
        elif h in (signal.SIG_DFL, None):
            raise KeyboardInterrupt
