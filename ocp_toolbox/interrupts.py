"""Interrupts that CasADi cannot lose.

CasADi calls back into Python during a solve (IPOPT's intermediate callback checks for
signals). When Ctrl-C arrives there, Python's handler raises ``KeyboardInterrupt`` inside that
check; CasADi catches it, prints ``WARNING("KeyboardInterruptException")`` and ends the solve
as a failure (IPOPT's ``NonIpopt_Exception_Thrown``), and the caller would go on as if the
solver had failed by itself: a study saved the interrupted case as a failure and ran on
(measured: collocation on two_link, T = 30 s, N = 600, interrupted after 0.3 s).

:func:`guard` chains onto the Python handlers of SIGINT and SIGTERM for the duration of a
block, remembers what they raised, and raises it again when the block ends as if nothing had
happened. :func:`ocp_toolbox.solve` and every backend's ``solve_with`` run inside it. Only the
main thread receives signals, so elsewhere the guard does nothing.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

#: the signals whose Python handlers raise (SIGINT by default; SIGTERM where a study runs)
SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: guards open in the main thread: an inner one adds nothing (the outer re-raises)
_depth = 0


@contextmanager
def guard() -> Iterator[None]:
    """Re-raise, when the block ends, what a signal handler raised in it and something
    swallowed (see the module docstring); the handlers are restored either way."""
    global _depth
    if _depth or threading.current_thread() is not threading.main_thread():
        yield
        return
    raised: list[BaseException] = []
    previous = {}
    for signum in SIGNALS:
        handler = signal.getsignal(signum)
        if callable(handler):          # not SIG_DFL / SIG_IGN / None (set outside Python)
            previous[signum] = handler
            signal.signal(signum, _chained(handler, raised))
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if raised:
        raise raised[0]


def _chained(handler, raised: list):
    def on_signal(signum, frame):
        try:
            handler(signum, frame)
        except BaseException as exc:
            raised.append(exc)
            raise
    return on_signal
