"""The solution object that every backend fills the same way.

Modelled on ``scipy.integrate.solve_bvp``'s result: a ``status`` code with its ``message``,
``niter``, callables for the trajectory, plus the measures of :mod:`ocp_toolbox.metrics`.

Status codes (shared by all backends; a backend's own return code is kept in
``info["return_status"]``):

* 0 — converged: the backend's termination test was met.
* 1 — the maximum number of iterations was reached.
* 2 — the linear system (Newton matrix, KKT system) was singular.
* 3 — the iteration diverged: non-finite values appeared.
* 4 — the problem was found infeasible (e.g. torque bounds too tight to reach q(T)).
* 5 — another failure of the underlying solver or integrator; ``message`` says which.
"""
from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .io import json_safe
from .problem import Problem

STATUS_NAMES = {
    0: "converged",
    1: "max_iterations",
    2: "singular",
    3: "diverged",
    4: "infeasible",
    5: "failed",
}

STATUS_MESSAGES = {
    0: "The termination test was met.",
    1: "The maximum number of iterations was reached.",
    2: "A singular linear system was encountered.",
    3: "The iteration diverged (non-finite values).",
    4: "The problem is infeasible.",
    5: "The solver or integrator failed.",
}

#: A trajectory: ``f(t, nu)`` returns the ν-th time derivative at times t, shape (n, len(t)).
Trajectory = Callable[[np.ndarray, int], np.ndarray]

MINIMALITY = ("local-minimum", "not-a-minimum", "unknown")


class LazyMetrics(Mapping):
    """The measures of :mod:`ocp_toolbox.metrics`, computed on first access, once.

    ``boundary_error`` is computed alone (two evaluations of the trajectory), and so is ``pi``
    on a uniform Hermite mesh (:func:`ocp_toolbox.metrics.pi_only`: q and u only, no residuals);
    any other key computes them all, keeping what was computed already. Thread-safe; values
    given at construction are kept as they are."""

    def __init__(self, solution: "Solution", values: Mapping | None = None):
        self._solution = solution
        self._values = dict(values or {})
        self._complete = bool(values) and "pi" in self._values
        self._lock = threading.Lock()

    def _all(self) -> dict:
        if not self._complete:
            with self._lock:
                if not self._complete:
                    from .metrics import evaluate
                    computed = evaluate(self._solution, self._values)
                    computed.update(self._values)
                    self._values, self._complete = computed, True
        return self._values

    def __getitem__(self, key):
        if key in self._values:
            return self._values[key]
        if key == "boundary_error":
            from .metrics import boundary_error
            with self._lock:
                if key not in self._values:
                    self._values[key] = boundary_error(self._solution)
            return self._values[key]
        if key == "pi" and not self._complete:
            from .metrics import pi_only
            with self._lock:
                if key not in self._values:
                    value = pi_only(self._solution)
                    if value is not None:
                        self._values[key] = value
            if key in self._values:
                return self._values[key]
        return self._all()[key]

    def __iter__(self):
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    @property
    def computed(self) -> bool:
        """Whether the full set has been computed (for benchmarks that time it apart)."""
        return self._complete

    def __getstate__(self):
        return {"values": dict(self._all())}

    def __setstate__(self, state):
        self._solution = None
        self._values = state["values"]
        self._complete = True
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"LazyMetrics({self._values if self._complete else 'not computed'})"


class Lazy:
    """A value a backend can compute for a solution on demand, once (thread-safe).

    Used for the answers that cost a computation of their own, which a user who does not ask
    should not pay: the minimality certificate and the a-posteriori error estimate. ``Lazy.of``
    wraps a value already known."""

    def __init__(self, compute: Callable[[], Any] | None = None):
        self._compute = compute
        self._value = None
        self._done = compute is None
        self._lock = threading.Lock()

    @classmethod
    def of(cls, value) -> "Lazy":
        lazy = cls(None)
        lazy._value = value
        return lazy

    @property
    def computed(self) -> bool:
        return self._done

    def get(self):
        if not self._done:
            with self._lock:
                if not self._done:
                    self._value = self._compute()
                    self._done, self._compute = True, None
        return self._value

    def __getstate__(self):
        return {"value": self.get()}

    def __setstate__(self, state):
        self._value, self._done, self._compute = state["value"], True, None
        self._lock = threading.Lock()


@dataclass(frozen=True)
class Certificate:
    """The answer of a minimality test: ``verdict`` (one of :data:`MINIMALITY`), ``detail``
    (what was tested and found, e.g. where a conjugate point lies) and ``data`` (numbers)."""

    verdict: str
    detail: str
    data: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.verdict not in MINIMALITY:
            raise ValueError(f"unknown minimality {self.verdict!r}")


@dataclass(frozen=True)
class ErrorEstimate:
    """An a-posteriori estimate of the relative PI error, with its per-element or
    per-interval ``indicator`` and how it was obtained (``method``).

    ``reference`` is the solution at the other resolution that the estimate compares with
    (the solve at twice the resolution, or a pi_tol solve's previous level), and
    ``resolution`` / ``reference_resolution`` name both (e.g. ``"nodes = 60"``): the
    minimality verdict is checked against the reference's (:func:`resolution_check`).
    ``finer`` (a pi_tol solve's, whose reference is coarser) is a :class:`Lazy` solution at a
    finer resolution, ``finer_resolution``, computed only when the two verdicts disagree: a
    coarser level can be decided wrongly where the margin of the test is of the size of its
    discretization error, and agreement at the two finest resolutions settles it."""

    pi_error: float | None
    method: str
    indicator: np.ndarray | None = None
    reference: "Solution | None" = field(default=None, repr=False)
    resolution: str = ""
    reference_resolution: str = ""
    finer: "Lazy | None" = field(default=None, repr=False)
    finer_resolution: str = ""


def resolution_check(cert: Certificate, reference: "Solution", here: str,
                     there: str) -> Certificate:
    """The verdict ``cert`` (of a solution at the resolution ``here``) checked against the
    minimality test of the same extremal computed at the resolution ``there`` (``reference``).

    A test at one resolution decides for the discrete extremal at that resolution; the
    continuous extremal it approximates can be decided otherwise when the discretization error
    is of the size of the margin (two_link at T = 12 s, chfe: not-a-minimum at N = 60, where
    the PI error estimate is about 1 %, a local minimum at N = 120 and at N = 80:
    ``tests/test_minimality.py``). So: the same definite verdict at both resolutions is
    confirmed; opposite definite verdicts give ``"unknown"`` (not resolved: refine); a
    reference that did not converge or whose test is undecided leaves the verdict as it is,
    with a note."""
    other = reference.own_certificate()
    data = dict(cert.data)
    if other is None or other.verdict == "unknown":
        why = ("the solve there did not converge" if not reference.converged else
               "no test there" if other is None else other.detail)
        data["confirmed"] = False
        return Certificate(cert.verdict, f"{cert.detail} (not confirmed at {there}: {why})",
                           data)
    if other.verdict == cert.verdict:
        data["confirmed"] = True
        return Certificate(cert.verdict, f"{cert.detail}; the same at {there}", data)
    data.update(confirmed=False, verdicts={here: cert.verdict, there: other.verdict})
    return Certificate("unknown", f"not resolved: {cert.verdict} at {here} ({cert.detail}), but "
                       f"{other.verdict} at {there} ({other.detail}); refine (nodes or pi_tol) "
                       "to decide", data)


@dataclass
class Solution:
    """Result of one backend run.

    Attributes
    ----------
    backend : str
        The backend's registry name.
    problem : Problem
        The problem that was solved.
    status : int
        See the module docstring; ``converged`` is ``status == 0``.
    message : str
        Human-readable reason for termination.
    niter : int
        Iterations performed (Newton/perturbation steps, IPOPT iterations, ...).
    nodes : int
        The resolution used (elements, intervals or segments, per backend).
    t : ndarray
        Node times of the backend's mesh.
    nodal : dict of ndarray
        Nodal data as the backend carries it (e.g. ``"q"``, ``"dq"``, ``"u"``), each (n, len(t)).
    history : list of dict
        One entry per iteration (e.g. ``step_norm``, ``residual_norm``).
    build_time_s, solve_time_s : float
        Time spent building the transcription (0 when it was reused) and solving.
    info : dict
        Backend-specific details.
    pi, f_m, f_c : float or None
        The performance index (6) and the error norms (18)–(19), computed by
        :func:`ocp_toolbox.metrics.evaluate` from the callables; ``None`` when the run did not
        converge (a PI is never reported for an unsolved problem) or when not applicable (an
        initial-value problem has no cost and no control equations).
    metrics : Mapping
        Every measure computed by the metrics module (also ``boundary_error``, ``rms_torque``),
        computed lazily on first access (:class:`LazyMetrics`), once. For a run that did not
        converge they describe the last iterate, for diagnosis only.
    minimality : str (property)
        ``"local-minimum"``, ``"not-a-minimum"`` or ``"unknown"``: the backend's intrinsic test
        of the second-order conditions on the converged solution (never ``"local-minimum"``
        for a run that did not converge); ``minimality_detail`` says what was tested and found.
        Computed on first access (``certificate``, a :class:`Lazy` of a :class:`Certificate`).
        When the solution has an error estimate, the verdict is checked against the test at
        the estimate's other resolution, which computing it then solves for: opposite verdicts
        make it ``"unknown"`` (:func:`resolution_check`).
    pi_error_estimate : float or None (property)
        An a-posteriori estimate of the relative error of ``pi``; ``error_estimate`` holds the
        backend's per-element or per-interval indicator, and ``error_estimate_method`` how it
        was obtained. Computed on first access (``estimate``, a :class:`Lazy` of an
        :class:`ErrorEstimate`) unless the solve already had it (``pi_tol``).
    """

    backend: str
    problem: Problem
    status: int
    message: str
    niter: int
    nodes: int
    t: np.ndarray
    q_traj: Trajectory = field(repr=False)
    u_traj: Trajectory | None = field(repr=False, default=None)
    breakpoints: np.ndarray | None = field(repr=False, default=None)
    nodal: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    history: list[dict] = field(default_factory=list, repr=False)
    build_time_s: float = 0.0
    solve_time_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict, repr=False)
    metrics: Mapping[str, Any] | None = field(default=None, repr=False)
    certificate: Lazy | None = field(default=None, repr=False)
    estimate: Lazy | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.status not in STATUS_NAMES:
            raise ValueError(f"unknown status {self.status}")
        if self.breakpoints is None:
            self.breakpoints = np.asarray(self.t, dtype=float)
        if not isinstance(self.metrics, LazyMetrics):
            self.metrics = LazyMetrics(self, self.metrics)

    # -- status -------------------------------------------------------------------------------
    @property
    def converged(self) -> bool:
        return self.status == 0

    @property
    def status_name(self) -> str:
        return STATUS_NAMES[self.status]

    @property
    def T(self) -> float:
        return self.problem.T

    # -- measures (None unless converged) -----------------------------------------------------
    def _measure(self, key):
        return self.metrics.get(key) if self.converged else None

    @property
    def pi(self) -> float | None:
        return self._measure("pi")

    @property
    def f_m(self) -> float | None:
        return self._measure("f_m")

    @property
    def f_c(self) -> float | None:
        return self._measure("f_c")

    # -- second-order conditions and error estimate (computed on first access) -------------------
    def own_certificate(self) -> Certificate | None:
        """The backend's test at this resolution alone (None unless converged and tested)."""
        if not self.converged or self.certificate is None:
            return None
        return self.certificate.get()

    def _certificate(self) -> Certificate | None:
        """:meth:`own_certificate`, checked against the error estimate's other resolution when
        the solution has an estimate (:func:`resolution_check`)."""
        cert = self.own_certificate()
        if cert is None or cert.verdict == "unknown":
            return cert
        est = self._estimate()
        if est is None or est.reference is None:
            return cert
        checked = resolution_check(cert, est.reference, est.resolution, est.reference_resolution)
        if checked.verdict != "unknown" or "verdicts" not in checked.data or est.finer is None:
            return checked
        fine = est.finer.get()                 # the tie-breaker: a finer resolution
        if fine is None:
            return checked
        tie = resolution_check(cert, fine, est.resolution, est.finer_resolution)
        if not tie.data.get("confirmed"):
            return Certificate("unknown", f"{checked.detail}; at {est.finer_resolution}: "
                               f"{tie.detail}", {**checked.data, "finer": tie.data})
        coarse = checked.data["verdicts"][est.reference_resolution]
        return Certificate(cert.verdict, f"{tie.detail}; {coarse} at the coarser "
                           f"{est.reference_resolution} (the two finest resolutions agree)",
                           {**tie.data, "verdicts": {**checked.data["verdicts"],
                                                     est.finer_resolution: cert.verdict}})

    @property
    def minimality(self) -> str:
        cert = self._certificate()
        return cert.verdict if cert is not None else "unknown"

    @property
    def minimality_detail(self) -> str:
        if not self.converged:
            return "not tested: the run did not converge"
        if self.problem.is_ivp:
            return "not tested: an initial-value problem has no cost to minimize"
        cert = self._certificate()
        return cert.detail if cert is not None else "no minimality test for this backend"

    def _estimate(self) -> ErrorEstimate | None:
        if not self.converged or self.estimate is None:
            return None
        return self.estimate.get()

    @property
    def pi_error_estimate(self) -> float | None:
        est = self._estimate()
        return None if est is None else est.pi_error

    @property
    def error_estimate(self) -> np.ndarray | None:
        est = self._estimate()
        return None if est is None else est.indicator

    @property
    def error_estimate_method(self) -> str:
        est = self._estimate()
        return "" if est is None else est.method

    # -- callables ----------------------------------------------------------------------------
    def q(self, t) -> np.ndarray:
        """q(t), shape (n,) for a scalar t, (n, len(t)) for a 1-D array; t in [0, T] (a
        ValueError otherwise), as for every trajectory below."""
        return self._eval(self.q_traj, t, 0)

    def dq(self, t) -> np.ndarray:
        return self._eval(self.q_traj, t, 1)

    def ddq(self, t) -> np.ndarray:
        return self._eval(self.q_traj, t, 2)

    def u(self, t) -> np.ndarray:
        """The covariant torque u_i(t); zero for an initial-value problem."""
        return self._eval(self.u_traj, t, 0)

    def du(self, t) -> np.ndarray:
        return self._eval(self.u_traj, t, 1)

    def ddu(self, t) -> np.ndarray:
        return self._eval(self.u_traj, t, 2)

    def _times(self, t) -> np.ndarray:
        """``t`` as a 1-D float array within [0, T] (to 1e-9 T, rounding); a ValueError
        otherwise: the trajectories are defined on the horizon only, and each backend's
        interpolant would extrapolate differently beyond it."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1:
            raise ValueError(f"expected a time or a 1-D array of times, got an array of shape "
                             f"{tt.shape}")
        if tt.size:
            lo, hi = float(tt.min()), float(tt.max())
            slack = 1e-9 * max(1.0, self.T)
            if not (lo >= -slack and hi <= self.T + slack):      # NaN fails too
                raise ValueError(f"expected times in [0, T] = [0, {self.T:g}] s, got "
                                 f"{lo if not lo >= -slack else hi:g}")
        return tt

    def _eval(self, traj, t, nu):
        scalar = np.ndim(t) == 0
        tt = self._times(t)
        if traj is None:
            out = np.zeros((self.problem.n, tt.size))
        else:
            out = np.asarray(traj(tt, nu), dtype=float)
        return out[:, 0] if scalar else out

    def jet(self, t) -> np.ndarray:
        """The stacked jet [q, q̇, q̈, u, u̇, ü] at times t in [0, T], shape (6n, len(t))."""
        t = self._times(t)
        n = self.problem.n
        if hasattr(self.q_traj, "jet_with"):        # q and u on one Hermite mesh: one product
            z = self.q_traj.jet_with(self.u_traj, t)
            if z is not None:
                return z
        parts = []
        for traj in (self.q_traj, self.u_traj):
            if traj is None:
                parts.append(np.zeros((3 * n, t.size)))
            elif hasattr(traj, "derivatives"):      # all three at once (HermiteInterpolant)
                parts.append(np.asarray(traj.derivatives(t, (0, 1, 2))).reshape(3 * n, t.size))
            else:
                parts += [np.asarray(traj(t, nu), dtype=float) for nu in range(3)]
        return np.vstack(parts)

    def sample(self, t) -> dict[str, np.ndarray]:
        """Every trajectory quantity on the grid ``t`` in [0, T] (rockit's ``solution.sample``)."""
        t = self._times(t)
        return {"t": t, "q": self.q(t), "dq": self.dq(t), "ddq": self.ddq(t),
                "u": self.u(t), "du": self.du(t), "ddu": self.ddu(t)}

    def rescaled_jet(self, t_new, T_new: float) -> np.ndarray:
        """The jet of this solution stretched to horizon ``T_new``, at times ``t_new``.

        q̂(t) = q(t r), with r = T/T_new, so q̂' = r q'(t r) and q̂'' = r² q''(t r); u is stretched
        the same way. This is the warm start of continuation in T.
        """
        r = self.T / float(T_new)
        z = self.jet(np.asarray(t_new, dtype=float) * r)
        n = self.problem.n
        scale = np.repeat(np.array([1, r, r * r, 1, r, r * r]), n)[:, None]
        return z * scale

    # -- reporting ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``ocp-toolbox solve --json`` (``globalization``: the auto
        strategy's record, :mod:`ocp_toolbox.backends.globalization`, or None)."""
        num = json_safe
        return {
            "problem": self.problem.name,
            "backend": self.backend,
            "status": self.status_name,
            "status_code": self.status,
            "converged": self.converged,
            "pi": num(self.pi),
            "f_m": num(self.f_m),
            "f_c": num(self.f_c),
            "iterations": int(self.niter),
            "nodes": int(self.nodes),
            "T": float(self.T),
            "build_time_s": float(self.build_time_s),
            "solve_time_s": float(self.solve_time_s),
            "boundary_error": num(self.metrics.get("boundary_error")),
            "minimality": self.minimality,
            "minimality_detail": self.minimality_detail,
            "pi_error_estimate": num(self.pi_error_estimate),
            "message": self.message,
            "globalization": json_safe(self.info.get("globalization")),
        }

    def summary(self) -> str:
        d = self.to_dict()
        fmt = lambda x: "n/a" if x is None else f"{x:.10g}"
        lines = [f"{self.problem.describe()}",
                 f"backend {self.backend}, nodes {self.nodes}: {d['status']} after "
                 f"{self.niter} iterations — {self.message}"]
        if self.converged:
            lines.append(f"PI = {fmt(d['pi'])}   ||f^m|| = {fmt(d['f_m'])}   "
                         f"||f^c|| = {fmt(d['f_c'])}   boundary error = "
                         f"{fmt(d['boundary_error'])}")
            if not self.problem.is_ivp:
                est, how = d["pi_error_estimate"], self.error_estimate_method
                lines.append("relative PI error estimate: " + (
                    f"{est:.2g} ({how})" if est is not None
                    else "none (" + how.removeprefix("none: ") + ")"))
            lines.append(f"minimality: {d['minimality']} ({d['minimality_detail']})")
        lines.append(f"build {self.build_time_s:.3f} s, solve {self.solve_time_s:.3f} s")
        return "\n".join(lines)
