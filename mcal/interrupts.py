"""Interrupt requests (Ctrl-C, SIGTERM) kept so that none is lost.

The ``mcal`` command line's signal handlers raise :class:`KeyboardInterrupt` (SIGINT) or
:class:`Terminated` (SIGTERM) in the main thread, wherever it is. Python only prints such an
exception when it lands in a weakref callback or a finaliser (``Exception ignored in
<function _get_module_lock.<locals>.cb>``: seen when Ctrl-C came during an import), and the
command went on and wrote its results. So the handlers also :func:`record` the signal, and
mcal calls :func:`check` before it commits any result and in every progress report: a signal
swallowed that way still stops the command, with nothing written.

Nothing is recorded outside the command line (the API's callers keep their own handlers).
"""

from __future__ import annotations

import signal

_pending: list[int] = []


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that a run unwinds as on Ctrl-C (its staging
    area and lock removed, its workers stopped) and exits with 143.
    """


def record(signum: int) -> None:
    """Remember that a signal arrived (the command line's
    handlers).

    Parameters
    ----------
    signum : int
        The signal's number.
    """
    _pending.append(signum)


def pending() -> int | None:
    """The first signal recorded and not yet cleared, or None."""
    return _pending[0] if _pending else None


def clear() -> None:
    """Forget the recorded signals (the command line, once it has reported them)."""
    _pending.clear()


def check() -> None:
    """Raise the recorded interrupt again, if there is one (before a commit, in progress
    reports).
    """
    signum = pending()
    if signum is None:
        return
    if signum == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt()


__all__ = ["Terminated", "check", "clear", "pending", "record"]
