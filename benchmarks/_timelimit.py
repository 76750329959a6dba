"""A time limit per benchmark case. The alarm raises a KeyboardInterrupt subclass, which
simulate() treats as an interrupt: it keeps the steps it has and its status says why."""

from __future__ import annotations

import signal
from contextlib import contextmanager


class Timeout(KeyboardInterrupt):
    """Raised when a case's time is up."""


@contextmanager
def time_limit(seconds: int):
    """Raise :class:`Timeout` after ``seconds`` (0: no limit) inside the block; yields a
    dict whose ``"fired"`` says whether it did."""
    state = {"fired": False}

    def alarm(signum, frame):
        state["fired"] = True
        raise Timeout(f"by the {seconds} s timeout")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield state
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
