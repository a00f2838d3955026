"""Measures of a solution, computed the same way for every backend, from its callables.

* ``pi`` — the performance index J = ∫ ½ u_i M^ij(q) u_j dt, eq. (6);
* ``f_m`` — ‖fᵐ‖ = (∫ Σ_i (f^m_i)² dt)^½, eq. (18), the residual of the motion equations (10a);
* ``f_c`` — ‖fᶜ‖, eq. (19), the residual of the control equations (10b);
* ``boundary_error`` — max |q(0) − q0|, |q̇(0) − v0|, |q(T) − qT|, |q̇(T) − vT|;
* ``rms_torque`` — (∫ |u|² dt / T)^½, as quoted in Section IV-B.

Quadrature: the solution's breakpoints (its mesh) are subdivided until there are at least
:data:`MIN_INTERVALS` intervals, and each interval gets a :data:`GAUSS_POINTS`-point
Gauss–Legendre rule. Aligning with the breakpoints keeps the rule exact-order on piecewise
polynomials; 6 points integrate degree 11 exactly, beyond what any backend's pieces need (the
integrands are smooth functions of them: measured against 200 subdivided intervals, the PIs of
every backend at coarse meshes agree to 3e-14 relative). The grid is cached per mesh.

The residuals use :func:`ocp_toolbox.equations.optimality_conditions` with ``form="auto"`` (the
tensor form (10b) where it is used), whatever form a backend solved with.
"""
from __future__ import annotations

import math
import threading

import numpy as np

from .backends.buffers import BufferedCall, csr_into
from .cache import cache, digest
from .equations import optimality_conditions
from .hermite import _evaluation_operator, fields, gauss_points, reference_nodes


MIN_INTERVALS = 20
GAUSS_POINTS = 6

_GRIDS = cache("quadrature grids", maxsize=128)


def quadrature_grid(breakpoints, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss nodes and weights on the breakpoints, refined to >= MIN_INTERVALS intervals
    (cached by the breakpoints' content: a sweep of solves on one mesh builds it once)."""
    bp = np.asarray(breakpoints, dtype=float)
    return _GRIDS.get(digest(bp, float(T)), lambda: _grid(bp, float(T)))


def _unit_grid(N: int):
    """The quadrature grid of the uniform mesh of N elements on [0, 1] (scaled to T by the
    callers, so that a sweep in T reuses it)."""
    return _GRIDS.get(("unit", N), lambda: _grid(reference_nodes(N), 1.0))


def _grid(bp, T):
    bp = np.unique(np.clip(bp, 0.0, T))
    if bp[0] > 0:
        bp = np.r_[0.0, bp]
    if bp[-1] < T:
        bp = np.r_[bp, T]
    sub = max(1, math.ceil(MIN_INTERVALS / (bp.size - 1)))
    fine = (bp[:-1, None] + (bp[1:] - bp[:-1])[:, None] * np.arange(sub)[None, :] / sub).ravel()
    fine = np.r_[fine, T]
    t, w = gauss_points(fine, GAUSS_POINTS)
    t.setflags(write=False)
    w.setflags(write=False)
    return t, w


def evaluate(solution, known: dict | None = None) -> dict:
    """All measures of ``solution``; non-finite values come out as NaN, never as an error.
    ``known`` holds measures computed already (the boundary error of the converged
    invariant), which are not computed again."""
    problem = solution.problem
    oc = optimality_conditions(problem.model)
    T = problem.T
    out: dict = {}
    with np.errstate(all="ignore"):
        t, w, z = _jet_on_grid(solution, T)
        if not np.all(np.isfinite(z)):
            nan = float("nan")
            return {"pi": nan, "f_m": nan, "f_c": None if problem.is_ivp else nan,
                    "boundary_error": nan, "rms_torque": nan}
        m2, c2, gamma, u2 = (oc.map_eval("measures", z) @ w).tolist()
        out["f_m"] = math.sqrt(m2)
        # an initial-value problem has no control equations to satisfy and no cost to report
        out["f_c"] = None if problem.is_ivp else math.sqrt(c2)
        out["pi"] = None if problem.is_ivp else gamma
        out["rms_torque"] = math.sqrt(u2 / T)
        out["boundary_error"] = (known or {}).get("boundary_error")
        if out["boundary_error"] is None:
            out["boundary_error"] = boundary_error(solution)
    return out


def pi_only(solution) -> float | None:
    """The PI (6) alone, on the grid and with the integrand of :func:`evaluate` (equal to its
    value to rounding: a few 1e-16 relative), from q and u without their derivatives or the
    residuals: the cheap path of a Hermite solution on a uniform mesh that is read for its PI
    only (one call of :func:`pi_functional`). None where that path does not apply (the caller
    computes every measure then)."""
    problem = solution.problem
    q, u = solution.q_traj, solution.u_traj
    if problem.is_ivp or not hasattr(q, "shared_uniform_mesh") or q.t_nodes[-1] != problem.T:
        return None
    N = q.shared_uniform_mesh(u)
    if N is None:
        return None
    with np.errstate(all="ignore"):
        value = pi_functional(problem.model, q.degree, N)(q.flat_nodal(), u.flat_nodal(),
                                                          float(problem.T))
    return value if math.isfinite(value) else float("nan")


_OPERATORS = cache("PI operators", maxsize=64)
_THREAD = threading.local()


class _PiFunctional:
    """PI(yq, yu, T) on one uniform mesh: the ν = 0 operator W of the mesh of [0, 1] (CSR),
    the T^k scaling of the nodal derivatives, and the mapped cost integrand, evaluated
    through a buffer of the thread's own; ``compiled`` says whether that integrand is the
    compiled one (no later rebuild)."""

    def __init__(self, cost, compiled: bool, W, w_ref, powers):
        self.cost, self.compiled, self.W, self.w_ref = cost, compiled, W, w_ref
        self.powers = powers                              # (R,) derivative order of each row
        self._call = BufferedCall(cost)
        # the integrand's inputs (n, P) are C-ordered (P, n) buffers: W y is written there
        self._zq, self._zu = (a.reshape(-1) for a in self._call.ins)
        self._gamma = self._call.outs[0].reshape(-1)

    def __call__(self, yq: np.ndarray, yu: np.ndarray, T: float) -> float:
        scale = (T ** self.powers)[:, None]
        for y, z in ((yq, self._zq), (yu, self._zu)):     # z = W (y T^k): q, u on the grid
            csr_into(self.W, y * scale, z)
        self._call._evaluate()
        # the weights applied as evaluate applies them (one matrix-vector product)
        return float(self._gamma @ (T * self.w_ref))


def pi_functional(model, degree: int, N: int):
    """PI(yq, yu, T) of Hermite interpolants of ``degree`` on the uniform mesh of N elements
    of [0, T], from their flat nodal values ((N + 1) fields, n), C-ordered: the grid and the
    integrand of :func:`evaluate` (the ν = 0 operator of the mesh of [0, 1] and the T^k
    scaling of the nodal derivatives in NumPy, the compiled integrand mapped over the grid,
    the weights applied as :func:`evaluate` applies them). Cached per thread, equations,
    degree and N; rebuilt once when the compiled integrand becomes available."""
    calls = _THREAD.__dict__.setdefault("functionals", {})
    key = (id(model), degree, N)
    hit = calls.get(key)
    if hit is not None and hit[0] is model and hit[1].compiled:
        return hit[1]                                    # the hot path: nothing to look up
    oc = optimality_conditions(model)
    t_ref, w_ref = _unit_grid(N)
    # asked before the map: compiled now means the map is of the compiled integrand
    compiled = oc.hot("cost_integrand") is not oc.cost_integrand
    cost = oc.mapped("cost_integrand", t_ref.size)
    if hit is not None and hit[0] is model and hit[1].cost is cost:
        return hit[1]
    W, powers = _OPERATORS.get((degree, N), lambda: _pi_operator(degree, N, t_ref))
    fun = _PiFunctional(cost, compiled, W, w_ref, powers)
    if len(calls) > 64:
        calls.clear()
    calls[key] = (model, fun)                            # the model kept: its id stays its own
    return fun


def _pi_operator(degree: int, N: int, t_ref):
    nf = fields(degree)
    W = _evaluation_operator(degree, reference_nodes(N), t_ref, 0).tocsr()
    powers = np.tile(np.arange(nf, dtype=float), N + 1)
    for a in (W.data, W.indices, W.indptr, powers):
        a.setflags(write=False)
    return W, powers


def _jet_on_grid(solution, T: float):
    """The quadrature grid and the solution's jet on it. A Hermite solution on a uniform mesh
    is evaluated on the grid of the mesh of [0, 1], scaled to T (cached per N, so that a sweep
    in T builds neither its grid nor its operator again); any other through its callables."""
    q = solution.q_traj
    N = q.uniform_elements() if hasattr(q, "uniform_elements") else None
    if N is not None and q.t_nodes[-1] == T:
        t_ref, w_ref = _unit_grid(N)
        z = q.reference_jet(solution.u_traj, t_ref)
        if z is not None:
            return T * t_ref, T * w_ref, z
    t, w = quadrature_grid(solution.breakpoints, T)
    return t, w, solution.jet(t)


def boundary_error(solution) -> float:
    """Largest violation of the prescribed boundary values."""
    b = solution.problem.boundary
    ends = np.array([0.0, b.T])
    traj = solution.q_traj
    tn = getattr(traj, "t_nodes", None)
    if tn is not None and tn[0] == 0.0 and tn[-1] == b.T:
        # a Hermite interpolant holds q and q̇ at its end nodes: read, not evaluated
        q, dq = traj.nodal[0][:, [0, -1]], traj.nodal[1][:, [0, -1]]
    elif hasattr(traj, "derivatives"):          # both in one evaluation (HermiteInterpolant)
        q, dq = traj.derivatives(ends, (0, 1))
    else:
        q, dq = solution.q(ends), solution.dq(ends)
    errs = [q[:, 0] - b.q0, dq[:, 0] - b.v0]
    if not b.is_ivp:
        errs += [q[:, 1] - b.qT, dq[:, 1] - b.vT]
    return float(np.max(np.abs(np.concatenate(errs))))


def oscillation_period(solution, component: int = 0, center: float = 0.0) -> float:
    """Period of a free oscillation from the crossings of q_component = center.

    Crossings are bracketed on a grid of 50 points per mesh interval and refined with Brent's
    method on the solution's own interpolant; the period is twice the mean spacing of
    consecutive crossings (two are needed). Returns NaN if fewer than two crossings exist.
    """
    from scipy.optimize import brentq      # scipy.optimize costs 0.2 s to import
    T = solution.T
    grid = np.unique(np.concatenate([np.linspace(a, b, 50, endpoint=False) for a, b in
                                     zip(solution.breakpoints[:-1], solution.breakpoints[1:])]
                                    + [[T]]))
    f = lambda s: float(solution.q(s)[component] - center)
    vals = solution.q(grid)[component] - center
    roots = [brentq(f, grid[i], grid[i + 1], xtol=1e-15, rtol=1e-15)
             for i in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]]
    if len(roots) < 2:
        return float("nan")
    return float(2 * np.mean(np.diff(roots)))
