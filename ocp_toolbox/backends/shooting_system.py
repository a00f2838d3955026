"""The Newton system of one indirect-shooting solve, and the capture of CVODES's reports.

:class:`ShootingSystem` is the per-solve workspace that :mod:`ocp_toolbox.backends.newton`
iterates for :class:`~ocp_toolbox.backends.indirect_shooting.IndirectShooting`: the unknowns
w (u(0), u̇(0) and the segment-start states), R(w) by integrating (10) through the segments,
J(w) from their sensitivities, and a dense LU (2n + 4n(K − 1) unknowns). It owns its CasADi
evaluation buffers, so concurrent solves through one transcription never share one.
"""
from __future__ import annotations

import io
import os
import sys
import tempfile
import threading
import warnings
from contextlib import contextmanager

import numpy as np
import scipy.linalg

from .buffers import BufferedCall
from .newton import NewtonFailure, Point


class ShootingSystem:
    """The Newton system of one shooting solve: w ↦ R(w) by integrating (10), J(w) from the
    segment sensitivities; dense LU (the system has 2n + 4n(K − 1) unknowns)."""

    #: after a full step, the full trial is integrated with its sensitivities, so that it is
    #: not integrated again when accepted (a rejected one costs about 5 plain integrations)
    jacobian_with_full_trial = True

    def __init__(self, backend, p: np.ndarray):
        self.b, self.p = backend, p
        self.lu = None
        self.cond = float("nan")
        self.initial_residual: float | None = None
        self._evaluations = 0
        self._directions = 0
        # the solve's own evaluation buffers, with and without sensitivities
        self.calls = {True: BufferedCall(backend.fun_shoot_sens),
                      False: BufferedCall(backend.fun_shoot)}

    def evaluate(self, w: np.ndarray, jacobian: bool) -> Point:
        first = self._evaluations == 0
        self._evaluations += 1
        what = ("integrating from the start" if first else
                f"integrating at iteration {self._directions}" if jacobian else "line search")
        traj = self.b._integrate(w, self.p, what, jacobian, self.calls)
        R = self.b._residual(traj[0], traj[1], self.p)
        if first:
            self.initial_residual = float(np.max(np.abs(R)))
        J = self.b._jacobian(traj[2]) if jacobian else None
        return Point(w, R, jacobian, data=(traj, J))

    def compute_direction(self, point: Point) -> np.ndarray:
        self._directions += 1
        J = point.data[1]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
            self.lu = scipy.linalg.lu_factor(J, check_finite=False)
        if np.any(np.diag(self.lu[0]) == 0.0):
            raise NewtonFailure(2, f"singular Newton matrix at iteration {self._directions}")
        # LAPACK's 1-norm estimate from the LU factors (an SVD costs more than the step)
        rcond, _ = scipy.linalg.lapack.dgecon(self.lu[0], np.linalg.norm(J, 1), norm="1")
        self.cond = float(1.0 / rcond) if rcond > 0 else float("inf")
        return scipy.linalg.lu_solve(self.lu, -point.F, check_finite=False)

    def simplified_direction(self, point: Point) -> np.ndarray | None:
        if self.lu is None:
            return None
        return scipy.linalg.lu_solve(self.lu, -point.F, check_finite=False)

    @staticmethod
    def step_norm(dw: np.ndarray) -> float:
        return float(np.max(np.abs(dw)))

    @staticmethod
    def residual_norm(point: Point) -> float:
        return float(np.max(np.abs(point.F)))

    @staticmethod
    def retract(w: np.ndarray, dw: np.ndarray, alpha: float) -> np.ndarray:
        return w + alpha * dw

    def extras(self, point: Point) -> dict:
        return {"jacobian_condition": self.cond}


def iterations(k: int) -> str:
    return f"{k} Newton iteration{'' if k == 1 else 's'}"


def first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__


_STDERR_LOCK = threading.Lock()     # file descriptor 2 is the process's: one redirection at a time


@contextmanager
def captured_stderr():
    """Collect what CasADi and SUNDIALS write on stderr during a call (SUNDIALS' error report,
    CasADi's dump of the inputs of a failed call) instead of printing it; yields a list that
    receives the text on exit. CasADi's Python bindings write through ``sys.stderr``, C code
    writes on file descriptor 2: both are redirected."""
    with _STDERR_LOCK:
        with _redirected_stderr() as log:
            yield log


@contextmanager
def _redirected_stderr():
    log: list[str] = []
    buffer = io.StringIO()
    try:
        sys.stderr.flush()
    except (AttributeError, ValueError):   # pragma: no cover - no usable sys.stderr
        pass
    saved_fd, saved_py = os.dup(2), sys.stderr
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        sys.stderr = buffer
        try:
            yield log
        finally:
            sys.stderr = saved_py
            os.dup2(saved_fd, 2)
            os.close(saved_fd)
            tmp.seek(0)
            log.append(buffer.getvalue())
            log.append(tmp.read().decode(errors="replace"))
