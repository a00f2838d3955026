"""Ctrl-C is never lost inside CasADi: :mod:`ocp_toolbox.interrupts`.

CasADi catches the KeyboardInterrupt that Python's handler raises during IPOPT's solve and ends
it as a failure ("NonIpopt_Exception_Thrown"); ``ot.solve`` must raise it all the same."""
import os
import signal
import sys
import threading
import time

import pytest

import ocp_toolbox as ot
from ocp_toolbox import interrupts

from conftest import PROBLEMS

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


@pytest.fixture(autouse=True)
def python_sigint_handler():
    """Python's own SIGINT handler for each test: a process started in the background by a
    non-interactive shell (a CI script's ``cmd &``) inherits SIGINT ignored, and Python then
    installs no handler, so no KeyboardInterrupt could arise (the guard rightly leaves an
    ignored SIGINT alone)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _swallowing():
    """What CasADi does with the exception of a signal handler."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)                   # the handler runs here
    except KeyboardInterrupt:
        pass


def test_a_swallowed_interrupt_is_raised_when_the_block_ends():
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with interrupts.guard():
            _swallowing()
    assert signal.getsignal(signal.SIGINT) is before
    with interrupts.guard():             # nothing received: nothing raised
        pass


def test_an_interrupt_that_propagates_is_raised_once():
    with pytest.raises(KeyboardInterrupt):
        with interrupts.guard():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)


def test_outside_the_main_thread_the_guard_does_nothing():
    out = []

    def work():
        with interrupts.guard():
            out.append(signal.getsignal(signal.SIGINT))
    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert out == [signal.getsignal(signal.SIGINT)]


def test_ctrl_c_during_an_ipopt_solve_raises_keyboard_interrupt():
    # collocation on two_link at T = 30 s, N = 600: about 1.3 s of IPOPT iterations after the
    # build; without the guard the call returned status "failed" and the interrupt was lost
    p = ot.load_problem(PROBLEMS / "two_link.toml").with_horizon(30.0)
    ot.solve(p, backend="collocation", nodes=20)         # the imports and the compiler
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            sol = ot.solve(p, backend="collocation", nodes=600)
            pytest.fail(f"returned after {time.perf_counter() - t0:.2f} s: {sol.status_name}, "
                        f"{sol.message}")
    finally:
        timer.cancel()
