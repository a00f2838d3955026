"""Hermite time finite elements with the perturbation (Newton) method: CHFE and QHFE.

The method of Rojas-Quintero, Villalobos-Chin and Santibañez (IEEE Access 9, 2021), Sections
III–IV, Algorithms 1–2.

Discretization
    q_h and u_h are piecewise cubic (CHFE, eq. 12) or quintic (QHFE, eq. 13) Hermite functions on
    N uniform elements, h = T/N. The unknowns are the nodal values (a, b[, c]) of
    (q, q̇[, q̈]) and (x, y[, z]) of (u, u̇[, ü]) at the N + 1 nodes; the boundary values
    a_0 = q(0), b_0 = q̇(0), a_N = q(T), b_N = q̇(T) are fixed (Section IV-A). An initial-value
    problem fixes a_0, b_0 only and integrates the free motion (10a) with u = 0 (Section III-D).

Collocation (our choice; the paper collocates more points than unknowns and solves the
rectangular system by generalized inversion)
    * CHFE: the residuals of (10) at the 2 Gauss–Legendre points of every element. The system
      is square: 4nN equations for 4nN unknowns.
    * QHFE: the residuals at the 3 Gauss–Legendre points of every element, closed by the
      residuals at t = 0 (``quintic_closure = "start"``, default) or t = T (``"end"``). The
      system is square: 6nN + 2n equations and unknowns.

    Gauss collocation of a second-order system with s points per element is superconvergent: the
    measured errors of q and u decay as h^4 (CHFE) and h^6 (QHFE), against the paper's h^3.5 and
    h^4 (Table 2); over-determined least-squares variants lose orders (``tests/test_convergence.py``
    and ``studies/convergence.toml`` measure the rates).

Iteration (Algorithm 2)
    The first iterate solves the system linearized about the rest state q = 0, q̇ = q̈ = 0,
    u = 0 (the paper's start, ``start = "linearized"``). Each further iteration is one
    perturbation step, eq. (14)–(15): the exact Newton step of the collocated system. Its
    Jacobian is assembled from the Jacobian of the point residual with respect to the jet
    z = (q, q̇, q̈, u, u̇, ü), obtained by CasADi's AD and evaluated for all collocation points
    in one mapped call, times the (constant) Hermite basis matrices. The banded (or sparse) matrix
    is factorized once per step. Iteration stops when ‖Δq‖ < ``tol`` in the paper's norm ‖·‖₃
    (CHFE) or ‖·‖₅ (QHFE) of Section III-B.

Options
    tol : float, default 1e-10
        Termination threshold on ‖Δq‖₃ or ‖Δq‖₅ (rad · s^½).
    max_iterations : int, default 50
        Maximum number of perturbation (Newton) steps after the first iterate.
    start : {"linearized", "straight"}, default "linearized"
        Initial iterate when no solution is given: the paper's linearized system, or the
        straight line from q0 to qT (q0 + v0 t for an initial-value problem) with u from the
        inverse dynamics (2). A :class:`~ocp_toolbox.solution.Solution` passed as ``start`` is
        used instead, time-rescaled to this T (continuation in T, or a start from another backend).
    damping : {"none", "armijo"}, default "none"
        ``"armijo"`` halves the step until the collocation residual's 2-norm decreases
        sufficiently (at most 30 halvings); ``"none"`` is the paper's full step.
    linear_solver : {"banded", "splu"}, default "banded"
        LAPACK banded LU (``scipy.linalg.solve_banded``) or SuperLU (``scipy.sparse.linalg.splu``).
    control_form : {"auto", "covariant", "euler_lagrange"}, default "auto"
        Form of the control equations (10b); see :mod:`ocp_toolbox.equations`.
    quintic_closure : {"start", "end"}, QHFE only, default "start"
        Where the two extra equation sets that square the quintic system are collocated.

Status codes: 0 converged, 1 maximum iterations, 2 singular Newton matrix, 3 non-finite values
(see :mod:`ocp_toolbox.solution`).

References
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, "Optimal control of robotic systems
    using finite elements for time integration of covariant control equations," IEEE Access 9,
    104980–105001, 2021.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from .. import hermite
from ..equations import optimality_conditions
from ..problem import Problem
from ..solution import Solution
from .base import Backend, Callback, Option

_COMMON_OPTIONS = (
    Option("tol", 1e-10, "stop when the perturbation ‖Δq‖₃ (CHFE) or ‖Δq‖₅ (QHFE) is below this",
           float, positive=True),
    Option("max_iterations", 50, "maximum number of perturbation (Newton) steps", int, minimum=1),
    Option("start", "linearized", "initial iterate: the system linearized about q = 0 (the "
           "paper's), or a straight line", str, choices=("linearized", "straight")),
    Option("damping", "none", "'armijo': backtracking on the residual norm; 'none': full steps",
           str, choices=("none", "armijo")),
    Option("linear_solver", "banded", "LAPACK banded LU or SuperLU", str,
           choices=("banded", "splu")),
    Option("control_form", "auto", "form of the control equations (10b)", str,
           choices=("auto", "covariant", "euler_lagrange"), structural=True),
)


class _NewtonFailure(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


class HermiteFE(Backend):
    """Shared implementation of CHFE and QHFE (see the module docstring)."""

    degree = 3
    default_nodes = 50
    nodes_meaning = "finite elements N (h = T/N; N + 1 nodes)"
    supports_ivp = True

    # -- structure ----------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        n, N, deg = self.model.dof, self.nodes, self.degree
        self.oc = optimality_conditions(self.model, self.opts["control_form"])
        self.nf = nf = hermite.fields(deg)
        self.qf = nf
        self.uf = 0 if self.is_ivp else nf
        self.F = F = self.qf + self.uf
        self.m = m = n if self.is_ivp else 2 * n          # residual rows per point
        # collocation points: (element, local s)
        gauss = 0.5 * (np.polynomial.legendre.leggauss(2 if deg == 3 else 3)[0] + 1.0)
        elem = np.repeat(np.arange(N), gauss.size)
        s = np.tile(gauss, N)
        if deg == 5:
            if self.opts.get("quintic_closure", "start") == "start":
                elem, s = np.r_[0, elem], np.r_[0.0, s]
            else:
                elem, s = np.r_[elem, N - 1], np.r_[s, 1.0]
        self.elem, self.s = elem, s
        self.P = P = elem.size
        self.s_unique, self.s_index = np.unique(s, return_inverse=True)
        # pointwise functions, mapped over all points (built once)
        if self.is_ivp:
            self.fun_rj = self.oc.mapped("motion_jacobian", P)
            self.fun_r = self.oc.mapped("motion_residual", P)
            self.fun_r1 = self.oc.motion_jacobian
        else:
            self.fun_rj = self.oc.mapped("residual_jacobian", P)
            self.fun_r = self.oc.mapped("residual", P)
            self.fun_r1 = self.oc.residual_jacobian
        # index arithmetic for the Jacobian blocks: [point, row, side, field, component]
        n_dofs = (N + 1) * F * n
        rows = (np.arange(P)[:, None] * m + np.arange(m)[None, :])
        node = elem[:, None] + np.arange(2)[None, :]                      # (P, 2)
        cols = ((node[:, :, None] * F + np.arange(F)[None, None, :])[..., None] * n
                + np.arange(n)[None, None, None, :])                      # (P, 2, F, n)
        rows_b = np.broadcast_to(rows[:, :, None, None, None], (P, m, 2, F, n))
        cols_b = np.broadcast_to(cols[:, None], (P, m, 2, F, n))
        fixed = np.zeros((N + 1, F, n), dtype=bool)
        fixed[0, :2] = True
        if not self.is_ivp:
            fixed[N, :2] = True
        self.fixed = fixed
        fixed_flat = fixed.ravel()
        self.free_idx = np.nonzero(~fixed_flat)[0]
        self.n_free = self.free_idx.size
        col_to_free = np.full(n_dofs, -1)
        col_to_free[self.free_idx] = np.arange(self.n_free)
        self.n_rows = P * m
        if self.n_rows != self.n_free:   # pragma: no cover - guarded by the point choice
            raise AssertionError(f"collocation system not square: {self.n_rows} x {self.n_free}")
        fc = col_to_free[cols_b.ravel()]
        self.keep = fc >= 0
        r_k, c_k = rows_b.ravel()[self.keep], fc[self.keep]
        self.lower = int(np.max(r_k - c_k))
        self.upper = int(np.max(c_k - r_k))
        self.band_flat = (self.upper + r_k - c_k) * self.n_free + c_k
        csc = scipy.sparse.csc_matrix((np.arange(r_k.size, dtype=float) + 1, (r_k, c_k)),
                                      shape=(self.n_rows, self.n_free))
        csc.sort_indices()
        self.csc_perm = csc.data.astype(np.int64) - 1
        self.csc_indices, self.csc_indptr = csc.indices.copy(), csc.indptr.copy()
        # quadrature for the stopping norm: 6 Gauss points per element integrate degree 10
        xq, wq = np.polynomial.legendre.leggauss(6)
        self.sq = 0.5 * (xq + 1.0)
        self.wq = 0.5 * wq

    # -- basis at this T ----------------------------------------------------------------------
    def _basis(self, h: float) -> np.ndarray:
        """B[point, ν, side, k] at the collocation points."""
        return hermite.time_basis(self.degree, self.s_unique, h)[self.s_index]

    def _jet(self, X: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Jet z (6n, P) at the collocation points from nodal values X (N+1, F, n)."""
        n, nf = self.model.dof, self.nf
        Xe = np.stack([X[self.elem], X[self.elem + 1]], axis=1)            # (P, 2, F, n)
        zq = np.einsum("pvsk,pski->pvi", B, Xe[:, :, :nf])
        if self.uf:
            zu = np.einsum("pvsk,pski->pvi", B, Xe[:, :, nf:])
        else:
            zu = np.zeros_like(zq)
        return np.concatenate([zq, zu], axis=1).reshape(self.P, 6 * n).T

    def _blocks(self, J: np.ndarray, B: np.ndarray) -> np.ndarray:
        """∂(residual at point p)/∂(nodal values of its element): (P, m, 2, F, n)."""
        n, m, P = self.model.dof, self.m, self.P
        J = J.reshape(m, P, 6 * n).transpose(1, 0, 2).reshape(P, m, 2, 3, n)
        bq = np.einsum("prvi,pvsk->prski", J[:, :, 0], B)
        if not self.uf:
            return bq
        bu = np.einsum("prvi,pvsk->prski", J[:, :, 1], B)
        return np.concatenate([bq, bu], axis=3)

    def _residual_and_blocks(self, X, B):
        z = self._jet(X, B)
        r, J = self.fun_rj(z)
        return np.asarray(r).T.ravel(), self._blocks(np.asarray(J), B)

    def _residual(self, X, B):
        r = self.fun_r(self._jet(X, B))
        return np.asarray(r).T.ravel()

    def _solve_linear(self, blocks: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        vals = blocks.ravel()[self.keep]
        if self.opts["linear_solver"] == "banded":
            ab = np.zeros((self.lower + self.upper + 1) * self.n_free)
            ab[self.band_flat] = vals
            ab = ab.reshape(self.lower + self.upper + 1, self.n_free)
            try:
                return scipy.linalg.solve_banded((self.lower, self.upper), ab, rhs,
                                                 overwrite_ab=True, overwrite_b=False,
                                                 check_finite=False)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise _NewtonFailure(2, f"singular Newton matrix ({exc})") from None
        A = scipy.sparse.csc_matrix((vals[self.csc_perm], self.csc_indices, self.csc_indptr),
                                    shape=(self.n_rows, self.n_free))
        try:
            return scipy.sparse.linalg.splu(A).solve(rhs)
        except RuntimeError as exc:
            raise _NewtonFailure(2, f"singular Newton matrix ({exc})") from None

    def _step_norm(self, dX: np.ndarray, h: float) -> float:
        """‖Δq‖₃ or ‖Δq‖₅ of the Hermite increment, by 6-point Gauss quadrature per element."""
        nf = self.nf
        B = hermite.time_basis(self.degree, self.sq, h, max_deriv=nf - 1)  # (6, ν, 2, nf)
        d = np.stack([dX[:-1, :nf], dX[1:, :nf]], axis=1)                    # (N, 2, nf, n)
        vals = np.einsum("gvsk,eski->egvi", B, d)                            # (N, 6, ν, n)
        weights = h ** (2 * np.arange(nf))
        total = np.einsum("g,egvi,v->", self.wq * h, vals**2, weights)
        return float(np.sqrt(total))

    # -- starts -------------------------------------------------------------------------------
    def _boundary_nodal(self, problem: Problem) -> np.ndarray:
        b, N = problem.boundary, self.nodes
        Xb = np.zeros((N + 1, self.F, self.model.dof))
        Xb[0, 0], Xb[0, 1] = b.q0, b.v0
        if not problem.is_ivp:
            Xb[N, 0], Xb[N, 1] = b.qT, b.vT
        return Xb

    def _impose(self, X, Xb):
        X = X.copy()
        X[self.fixed] = Xb[self.fixed]
        return X

    def _start(self, problem: Problem, start, B, tn):
        n, N = self.model.dof, self.nodes
        Xb = self._boundary_nodal(problem)
        if isinstance(start, Solution):
            if start.problem.n != n:
                raise ValueError(f"start solution has {start.problem.n} joints, problem has {n}")
            z = start.rescaled_jet(tn, problem.T).reshape(6, n, N + 1)   # (field6, n, nodes)
            X = np.zeros((N + 1, self.F, n))
            X[:, :self.nf] = z[:self.nf].transpose(2, 0, 1)
            if self.uf:
                X[:, self.nf:] = z[3:3 + self.nf].transpose(2, 0, 1)
            return self._impose(X, Xb), f"solution of {start.backend} (T = {start.T:g} s, rescaled)"
        kind = start or self.opts["start"]
        if kind == "straight":
            b = problem.boundary
            X = np.zeros((N + 1, self.F, n))
            if problem.is_ivp:
                X[:, 0] = b.q0 + np.outer(tn, b.v0)
                X[:, 1] = b.v0
            else:
                X[:, 0] = b.q0 + np.outer(tn / problem.T, b.qT - b.q0)
                X[:, 1] = (b.qT - b.q0) / problem.T
                if self.uf:
                    u = self.oc.inverse_dynamics.map(N + 1)(X[:, 0].T, X[:, 1].T,
                                                           np.zeros((n, N + 1)))
                    X[:, self.nf] = np.asarray(u).T
            return self._impose(X, Xb), "straight line"
        if kind != "linearized":
            raise ValueError(f"unknown start {kind!r}")
        # Algorithm 2, lines 2-3: solve the system linearized about the rest state
        Xbar = np.zeros((N + 1, self.F, n))
        zbar = np.zeros(6 * n)
        r1, J1 = self.fun_r1(zbar)
        r1 = np.asarray(r1).ravel()
        J1 = np.asarray(J1)
        J = np.tile(J1, (1, self.P))
        blocks = self._blocks(J, B)
        X0 = self._impose(Xbar, Xb)
        d = X0 - Xbar
        de = np.stack([d[self.elem], d[self.elem + 1]], axis=1)           # (P, 2, F, n)
        lin_res = np.tile(r1, self.P) + np.einsum("prsfi,psfi->pr", blocks, de).ravel()
        dx = self._solve_linear(blocks, -lin_res)
        X = X0.copy().reshape(-1)
        X[self.free_idx] += dx
        return X.reshape(N + 1, self.F, n), "linearized system (about q = 0)"

    # -- Newton (perturbation) iteration --------------------------------------------------------
    def run(self, problem: Problem, start, callback: Callback | None) -> Solution:
        t0 = time.perf_counter()
        N, n, T = self.nodes, self.model.dof, problem.T
        h = T / N
        tn = np.linspace(0.0, T, N + 1)
        B = self._basis(h)
        tol, max_it = self.opts["tol"], self.opts["max_iterations"]
        history: list[dict] = []
        status, message, niter = 1, "", 0
        X = None
        start_kind = ""
        with np.errstate(all="ignore"):
            try:
                X, start_kind = self._start(problem, start, B, tn)
                if not np.all(np.isfinite(X)):
                    raise _NewtonFailure(3, "the start contains non-finite values")
                for it in range(1, max_it + 1):
                    r, blocks = self._residual_and_blocks(X, B)
                    res_norm = float(np.max(np.abs(r)))
                    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(blocks))):
                        raise _NewtonFailure(3, f"non-finite residual at iteration {it}")
                    dx = self._solve_linear(blocks, -r)
                    if not np.all(np.isfinite(dx)):
                        raise _NewtonFailure(3, f"non-finite Newton step at iteration {it}")
                    alpha = 1.0
                    if self.opts["damping"] == "armijo":
                        alpha = self._armijo(X, dx, r, B)
                    dX = np.zeros((N + 1) * self.F * n)
                    dX[self.free_idx] = alpha * dx
                    dX = dX.reshape(N + 1, self.F, n)
                    X = X + dX
                    step = self._step_norm(dX, h)
                    niter = it
                    entry = {"iteration": it, "step_norm": step, "residual_norm": res_norm,
                             "alpha": alpha}
                    history.append(entry)
                    if callback is not None:
                        callback(dict(entry, backend=self.name))
                    if not np.isfinite(step):
                        raise _NewtonFailure(3, f"non-finite step norm at iteration {it}")
                    if step < tol:
                        status = 0
                        message = (f"‖Δq‖ = {step:.3e} < tol = {tol:g} after {it} perturbation "
                                   f"steps (start: {start_kind})")
                        break
                else:
                    status = 1
                    message = (f"maximum number of iterations ({max_it}) reached: last "
                               f"‖Δq‖ = {history[-1]['step_norm']:.3e} > tol = {tol:g}, "
                               f"residual max|F| = {history[-1]['residual_norm']:.3e} "
                               f"(start: {start_kind})")
            except _NewtonFailure as fail:
                status, message = fail.status, fail.message + (
                    f" (start: {start_kind})" if start_kind else "")
        final_res = float("nan")
        if X is not None and np.all(np.isfinite(X)):
            with np.errstate(all="ignore"):
                final_res = float(np.max(np.abs(self._residual(X, B))))
        solve_time = time.perf_counter() - t0
        if X is None:
            X = self._boundary_nodal(problem)
        return self._solution(problem, X, tn, status, message, niter, history, solve_time,
                              final_res, start_kind)

    def _armijo(self, X, dx, r, B) -> float:
        f0 = float(r @ r)
        alpha = 1.0
        N, n = self.nodes, self.model.dof
        for _ in range(30):
            Xt = X.reshape(-1).copy()
            Xt[self.free_idx] += alpha * dx
            rt = self._residual(Xt.reshape(N + 1, self.F, n), B)
            ft = float(rt @ rt)
            if np.isfinite(ft) and ft <= (1 - 1e-4 * alpha) * f0:
                return alpha
            alpha *= 0.5
        return alpha

    def _solution(self, problem, X, tn, status, message, niter, history, solve_time,
                  final_res, start_kind) -> Solution:
        nf, n = self.nf, self.model.dof
        q_nodal = X[:, :nf].transpose(1, 2, 0)          # (nf, n, N+1)
        q_traj = hermite.HermiteInterpolant(self.degree, tn, q_nodal)
        nodal = {"q": q_nodal[0], "dq": q_nodal[1]}
        if nf == 3:
            nodal["ddq"] = q_nodal[2]
        u_traj = None
        if self.uf:
            u_nodal = X[:, nf:].transpose(1, 2, 0)
            u_traj = hermite.HermiteInterpolant(self.degree, tn, u_nodal)
            nodal.update(u=u_nodal[0], du=u_nodal[1])
            if nf == 3:
                nodal["ddu"] = u_nodal[2]
        info = {
            "degree": self.degree,
            "collocation": ("2 Gauss points per element" if self.degree == 3 else
                            f"3 Gauss points per element + end point "
                            f"({self.opts.get('quintic_closure', 'start')})"),
            "control_form": self.oc.form,
            "linear_solver": self.opts["linear_solver"],
            "bandwidth": (self.lower, self.upper),
            "unknowns": self.n_free,
            "final_residual_max": final_res,
            "start": start_kind,
        }
        return Solution(backend=self.name, problem=problem, status=status, message=message,
                        niter=niter, nodes=self.nodes, t=tn, q_traj=q_traj, u_traj=u_traj,
                        nodal=nodal, history=history, solve_time_s=solve_time, info=info)


class CHFE(HermiteFE):
    """Cubic Hermite finite elements + perturbation (CHFE/Perturbation)."""

    name = "chfe"
    summary = "cubic Hermite time finite elements + perturbation (Newton), Gauss collocation"
    degree = 3
    options = _COMMON_OPTIONS


class QHFE(HermiteFE):
    """Quintic Hermite finite elements + perturbation (QHFE/Perturbation)."""

    name = "qhfe"
    summary = "quintic Hermite time finite elements + perturbation (Newton), Gauss collocation"
    degree = 5
    options = _COMMON_OPTIONS + (
        Option("quintic_closure", "start", "where the 2n closing equations of the quintic "
               "system are collocated: t = 0 or t = T", str, choices=("start", "end"),
               structural=True),
    )
