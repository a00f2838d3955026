"""A reference motion (q_h, u_h) on [0, T] for the controller, and its files.

Plans on file (:func:`save_plan`, :func:`load_plan`)
    ``.csv``: a header row ``t,q1..qn,dq1..dqn,ddq1..ddqn,u1..un`` and one row per sample;
    ``.npz``: arrays ``t`` (K,), ``q``, ``dq``, ``ddq``, ``u`` (n, K) plus metadata. Samples at
    t = 0, Δ, 2Δ, … and T. A plan read back is interpolated by cubic Hermite splines from
    (q, q̇) at the samples (error O(Δ⁴)), q̇ and q̈ by differentiating that spline, and u by a
    not-a-knot cubic spline through the samples (error O(Δ⁴) where u is smooth; the samples
    carry no u̇). Linear interpolation of u would be O(Δ²); with the cubic spline the PI of the
    2-link plan read back agrees to 1e-9 relative
    (``tests/test_tracking.py::test_plan_round_trip``). q̈ is stored for the hardware only.
"""
from __future__ import annotations

import csv
import io as _stdio
import math
from pathlib import Path

import numpy as np

from ..equations import optimality_conditions
from ..errors import InputError
from ..io import atomic_path, write_text
from ..models.base import RobotModel
from ..validate import as_float
from .tables import DEFAULT_SAMPLE_TIME, PLAN_SUFFIXES

_GAUSS3 = ((0.5 - math.sqrt(0.15), 0.5, 0.5 + math.sqrt(0.15)), (5 / 18, 8 / 18, 5 / 18))


class Plan:
    """A reference motion (q_h, u_h) on [0, T] for the controller.

    Build it with :meth:`from_solution` or :func:`load_plan`. ``q(t, nu)`` gives the ν-th
    derivative (ν = 0, 1, 2) and ``u(t)`` the torque, both (n, len(t)); times are clipped to
    [0, T].
    """

    def __init__(self, T: float, n: int, q_fun, u_fun, *, pi: float | None = None,
                 source: str = "", label: str = "", breakpoints=None):
        self.T = float(T)
        self.n = int(n)
        self._q = q_fun
        self._u = u_fun
        self.pi = pi
        self.source = source
        self.label = label
        self.breakpoints = (np.linspace(0.0, self.T, 201) if breakpoints is None
                            else np.asarray(breakpoints, dtype=float))

    @classmethod
    def from_solution(cls, sol) -> "Plan":
        return cls(sol.T, sol.problem.n, lambda t, nu: sol.q_traj(t, nu),
                   lambda t: sol.u_traj(t, 0), pi=sol.pi,
                   source=f"{sol.backend} solution of {sol.problem.name}",
                   label=f"{sol.problem.name} ({sol.backend}, N = {sol.nodes})",
                   breakpoints=sol.breakpoints)

    def _clip(self, t):
        return np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.T)

    def q(self, t, nu: int = 0) -> np.ndarray:
        return np.asarray(self._q(self._clip(t), nu), dtype=float).reshape(self.n, -1)

    def u(self, t) -> np.ndarray:
        return np.asarray(self._u(self._clip(t)), dtype=float).reshape(self.n, -1)

    def u_mean(self, t0, width: float) -> np.ndarray:
        """Mean of u_h over [t0, t0 + width] (3-point Gauss; u_h(T) beyond T), (n, len(t0))."""
        t0 = np.atleast_1d(np.asarray(t0, dtype=float))
        return sum(w * self.u(t0 + s * width) for s, w in zip(*_GAUSS3))

    def sample(self, dt: float) -> dict[str, np.ndarray]:
        """t = 0, dt, 2 dt, …, T (T always included) and q, q̇, q̈, u there."""
        t = sample_grid(self.T, dt)
        return {"t": t, "q": self.q(t, 0), "dq": self.q(t, 1), "ddq": self.q(t, 2),
                "u": self.u(t)}

    def performance_index(self, model: RobotModel) -> float:
        """∫₀ᵀ ½ u_hᵀ M(q_h)⁻¹ u_h dt of this plan (3-point Gauss on every breakpoint
        interval, refined to at least 400 intervals)."""
        bp = np.unique(np.r_[0.0, np.clip(self.breakpoints, 0, self.T), self.T])
        sub = max(1, math.ceil(400 / (bp.size - 1)))
        fine = np.r_[(bp[:-1, None] + np.diff(bp)[:, None] * np.arange(sub) / sub).ravel(),
                     self.T]
        h = np.diff(fine)
        t = np.concatenate([fine[:-1] + s * h for s in _GAUSS3[0]])
        w = np.concatenate([wi * h for wi in _GAUSS3[1]])
        oc = optimality_conditions(model)
        gamma = oc.map_eval("cost_integrand", self.q(t), self.u(t)).ravel()
        return float(np.sum(w * gamma))


def sample_grid(T: float, dt: float) -> np.ndarray:
    """0, dt, 2 dt, … up to T, with T appended unless it is (to 1e-9 dt) on the grid."""
    k = int(math.floor(T / dt + 1e-9))
    t = np.arange(k + 1) * dt
    if T - t[-1] > 1e-9 * dt:
        return np.r_[t, T]
    t[-1] = T      # T is on the grid: remove the rounding of k * dt
    return t


def check_plan_path(path, key: str = "--save") -> Path:
    path = Path(path)
    if path.suffix.lower() not in PLAN_SUFFIXES:
        raise InputError(f"unknown plan format {path.suffix or '(no ending)'!r}; expected a file "
                         f"ending in {' or '.join(PLAN_SUFFIXES)}", str(path), key)
    return path


def _plan_columns(n: int) -> list[str]:
    return (["t"] + [f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)]
            + [f"ddq{i + 1}" for i in range(n)] + [f"u{i + 1}" for i in range(n)])


def save_plan(plan, path, dt: float = DEFAULT_SAMPLE_TIME) -> dict[str, np.ndarray]:
    """Write a plan (a :class:`Plan` or a converged Solution) sampled every ``dt`` seconds.

    The format follows the file ending (``.csv`` or ``.npz``, see the module docstring); the
    write is atomic. Returns the samples. Raises InputError for another ending or a bad ``dt``.
    """
    path = check_plan_path(path)
    if not isinstance(plan, Plan):
        if not plan.converged:
            raise InputError(f"the solution did not converge ({plan.status_name}); a plan is "
                             "only written for a converged solution", str(path), "--save")
        plan = Plan.from_solution(plan)
    dt = as_float(dt, str(path), "--sample", positive=True)
    if dt > plan.T:
        raise InputError(f"expected a sample period <= T = {plan.T:g} s, got {dt:g}",
                         str(path), "--sample")
    # 4n + 1 numbers a sample, as floats and as CSV text (about 24 characters each)
    check_samples(plan.T, dt, str(path), "--sample", (4 * plan.n + 1) * 32.0)
    s = plan.sample(dt)
    if path.suffix.lower() == ".csv":
        buf = _stdio.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(_plan_columns(plan.n))
        data = np.vstack([s["t"][None, :], s["q"], s["dq"], s["ddq"], s["u"]]).T
        for row in data:
            writer.writerow([repr(float(v)) for v in row])
        write_text(path, buf.getvalue())
    else:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=s["t"], q=s["q"], dq=s["dq"], ddq=s["ddq"], u=s["u"],
                         T=plan.T, sample_time=dt, pi=np.nan if plan.pi is None else plan.pi,
                         source=np.array(plan.source), label=np.array(plan.label))
    return s


def check_samples(T: float, dt: float, source: str, key: str, bytes_per_sample: float,
                  seconds_per_sample: float = 0.0) -> None:
    """Refuse at once a sample grid of [0, T] with step ``dt`` that is absurdly large
    (:func:`ocp_toolbox.guards.check_size`), from the bytes and seconds one sample costs."""
    from ..guards import check_size
    samples = T / dt + 1.0
    check_size(f"{samples:.3g} samples of [0, {T:g}] s every {dt:g} s",
               memory=samples * bytes_per_sample, seconds=samples * seconds_per_sample,
               source=source, key=key)


def _read_csv_plan(path: Path, src: str):
    from ..config import read_text
    from ..errors import ConfigError
    try:
        text = read_text(path, "plan file")
    except ConfigError as exc:
        raise InputError(exc.detail, src, "--plan") from None
    rows = list(csv.reader(_stdio.StringIO(text, newline="")))
    if len(rows) < 3:
        raise InputError("expected a header row and at least two samples", src, "--plan")
    header = [h.strip() for h in rows[0]]
    m = len(header) - 1
    if m < 4 or m % 4 or header != _plan_columns(m // 4):
        raise InputError("expected the header t,q1..qn,dq1..dqn,ddq1..ddqn,u1..un, got "
                         f"{','.join(header)}", src, "--plan")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise InputError(f"expected numbers: {exc}", src, "--plan") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise InputError(f"expected {len(header)} columns in every row", src, "--plan")
    k = m // 4
    return (data[:, 0], data[:, 1:1 + k].T, data[:, 1 + k:1 + 2 * k].T,
            data[:, 1 + 2 * k:1 + 3 * k].T, data[:, 1 + 3 * k:].T, path.stem)


def _read_npz_plan(path: Path, src: str):
    try:
        with np.load(path, allow_pickle=False) as z:
            t, q, dq, ddq, u = (np.asarray(z[key], dtype=float)
                                for key in ("t", "q", "dq", "ddq", "u"))
            label = str(z["label"]) if "label" in z else path.stem
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"not a plan file (arrays t, q, dq, ddq, u): {exc}", src,
                         "--plan") from None
    q, dq, ddq, u = (np.atleast_2d(a) for a in (q, dq, ddq, u))
    return t, q, dq, ddq, u, label


def load_plan(path, n: int | None = None) -> Plan:
    """Read a plan written by :func:`save_plan` (``.csv`` or ``.npz``) and interpolate it:
    cubic Hermite in (q, q̇), cubic spline in u. ``n`` checks the number of joints."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline
    path = check_plan_path(path, "--plan")
    src = str(path)
    if not path.is_file():
        raise InputError("file not found" if not path.exists() else "not a file", src, "--plan")
    read = _read_csv_plan if path.suffix.lower() == ".csv" else _read_npz_plan
    t, q, dq, ddq, u, label = read(path, src)
    if t.ndim != 1 or t.size < 2 or any(a.shape != (q.shape[0], t.size) for a in (q, dq, ddq, u)):
        raise InputError("inconsistent array shapes: expected t (K,) and q, dq, ddq, u (n, K)",
                         src, "--plan")
    if not all(np.all(np.isfinite(a)) for a in (t, q, dq, ddq, u)):
        raise InputError("the plan contains non-finite values", src, "--plan")
    if abs(t[0]) > 1e-12 or np.any(np.diff(t) <= 0):
        raise InputError("expected times strictly increasing from t = 0", src, "--plan")
    if n is not None and q.shape[0] != n:
        raise InputError(f"the plan has {q.shape[0]} joints, the problem's model {n}", src,
                         "--plan")
    spline = CubicHermiteSpline(t, q.T, dq.T, axis=0)
    derivs = (spline, spline.derivative(1), spline.derivative(2))

    def q_fun(tt, nu):
        return derivs[nu](tt).T

    u_spline = CubicSpline(t, u.T, axis=0) if t.size >= 4 else None

    def u_fun(tt):
        if u_spline is None:
            return np.vstack([np.interp(tt, t, ui) for ui in u])
        return u_spline(tt).T

    return Plan(t[-1], q.shape[0], q_fun, u_fun, pi=None, source=src, label=label,
                breakpoints=t)
