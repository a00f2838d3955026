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
    h^4 (Table 2) with its over-determined, generalized-inverse system (``tests/test_convergence.py``
    and ``studies/convergence.toml`` measure our rates; no least-squares variant is implemented).

Iteration (Algorithm 2)
    The first iterate solves the system linearized about the rest state q = 0, q̇ = q̈ = 0,
    u = 0 (the paper's start, ``start = "linearized"``). Each further iteration is one
    perturbation step, eq. (14)–(15): the exact Newton step of the collocated system. Its
    Jacobian is assembled from the Jacobian of the point residual with respect to the jet
    z = (q, q̇, q̈, u, u̇, ü), obtained by CasADi's AD and evaluated for all collocation points
    in one mapped call, times the (constant) Hermite basis matrices. The banded (or sparse) matrix
    is factorized once per step. Iteration stops when ‖Δq‖ < ``tol`` in the paper's norm ‖·‖₃
    (CHFE) or ‖·‖₅ (QHFE) of Section III-B.

    The last perturbation (``last_step = "simplified"``, default): once the contraction of the
    last two steps, Θ = ‖Δq_k‖ / ‖Δq_k-1‖, predicts the next step below ``tol`` (Θ ‖Δq_k‖ < tol),
    that step is computed with the Newton matrix already factorized, J(x_k-1), instead of a new
    one: Δ̄ = -J(x_k-1)⁻¹ F(x_k), Deuflhard's simplified Newton correction. It differs from the
    exact step by a relative O(‖Δq_k‖) (about 1e-8 where it is taken), so the test ‖Δ̄q‖ < tol
    and the returned iterate are the exact loop's to rounding, at the cost of a residual
    evaluation and a triangular solve instead of a full step. If ‖Δ̄q‖ ≥ tol, the step is not
    taken and the exact step follows. ``last_step = "newton"`` takes every step exactly.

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
    last_step : {"simplified", "newton"}, default "simplified"
        How the last, confirming perturbation is computed (see Iteration above).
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
    P. Deuflhard, *Newton Methods for Nonlinear Problems*, Springer, 2004, Sec. 2.1 (simplified
    Newton corrections for the convergence monitor and the termination test).
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, "Optimal control of robotic systems
    using finite elements for time integration of covariant control equations," IEEE Access 9,
    104980–105001, 2021.
"""
from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse
import scipy.sparse.linalg

from .. import codegen, hermite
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
    Option("last_step", "simplified", "'simplified': the last, confirming perturbation reuses the "
           "factorized Newton matrix once the contraction predicts it below tol; 'newton': every "
           "step exact", str, choices=("simplified", "newton")),
    Option("damping", "none", "'armijo': backtracking on the residual norm; 'none': full steps",
           str, choices=("none", "armijo")),
    Option("linear_solver", "banded", "LAPACK banded LU or SuperLU", str,
           choices=("banded", "splu")),
    Option("control_form", "auto", "form of the control equations (10b)", str,
           choices=("auto", "covariant", "euler_lagrange"), structural=True),
    Option("jit", "auto", "'auto': compile the point functions to C (cached on disk; falls back "
           "to CasADi's interpreter without a compiler); 'off': interpret", str,
           choices=("auto", "off"), structural=True),
)


class _NewtonFailure(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


try:   # SciPy's kernel y += A x, into a fixed buffer, without A @ x's dispatch and allocation
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:   # pragma: no cover - private module moved; the public product is used
    _csr_matvec = None


class _MatVec:
    """y = A x for a CSR matrix fixed at build time, written into a fixed buffer ``out``."""

    def __init__(self, A, out: np.ndarray | None = None):
        A = scipy.sparse.csr_matrix(A, dtype=float)
        A.sum_duplicates()
        self.A = A
        self.shape = A.shape
        self.out = np.zeros(A.shape[0]) if out is None else out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        out, A = self.out, self.A
        if _csr_matvec is None:   # pragma: no cover
            out[...] = (A @ x).reshape(out.shape)
            return out
        out.fill(0.0)
        _csr_matvec(self.shape[0], self.shape[1], A.indptr, A.indices, A.data,
                    np.ascontiguousarray(x, dtype=float), out.reshape(-1))
        return out


def _coo(rows, cols, vals, shape) -> scipy.sparse.csr_matrix:
    return scipy.sparse.csr_matrix((np.asarray(vals, dtype=float).ravel(),
                                    (np.asarray(rows).ravel(), np.asarray(cols).ravel())),
                                   shape=shape)


class _StepOperators:
    """Everything of a Newton step that depends on h: the scaling of x̃, the jet operator
    x̃ -> z and the assembly operator (Jacobian nonzeros -> band storage), with the h^-ν of
    each derivative folded in, writing into fixed buffers."""

    def __init__(self, fe: "HermiteFE", h: float):
        self.h = h
        self.scale = np.tile(np.repeat(h ** fe.field_power.astype(float), fe.model.dof),
                             fe.nodes + 1)
        jet_scale = np.tile(h ** -fe.jet_nu.astype(float), fe.P)
        self.jac_scale = np.tile(h ** -fe.j_nu.astype(float), fe.P)
        self.jet = (scipy.sparse.diags(jet_scale) @ fe.jet_op).tocsr()
        self.band = (fe.band_op @ scipy.sparse.diags(self.jac_scale)).tocsr()
        self.jet_mv = _MatVec(self.jet, fe.z)
        # LAPACK band storage, Fortran order; the flat view is what the assembly writes
        self.ab = np.zeros((fe.ldab, fe.n_free), order="F")
        self.band_mv = _MatVec(self.band, self.ab.reshape(-1, order="F"))
        assert np.shares_memory(self.band_mv.out, self.ab)
        #: the factors of the Newton matrix assembled last: (LU in ``ab``, pivots) or a SuperLU
        self.factors = None
        self.start_map = None     # the linearized start as a map of the boundary values

    def assemble(self, jnz: np.ndarray) -> np.ndarray:
        """The Newton matrix from the point-Jacobian nonzeros, into the band storage ``ab``
        (which the LU then overwrites); any factors kept from before are gone with it."""
        self.factors = None
        return self.band_mv(jnz)


class HermiteFE(Backend):
    """Shared implementation of CHFE and QHFE (see the module docstring).

    Internally the unknowns are the *scaled* nodal values x̃ = (a, h b, h² c, x, h y, h² z) of
    eq. (12)–(13), which makes the element basis independent of h. Everything that depends only
    on the structure (model, N, degree) is built once: the compiled point functions and linear
    operators that map x̃ to the jets at the collocation points, and the nonzeros of the point
    Jacobians to the LAPACK band storage of the Newton matrix. A Newton step is then one mapped
    evaluation, two sparse products and one banded LU.
    """

    degree = 3
    default_nodes = 50
    nodes_meaning = "finite elements N (h = T/N; N + 1 nodes)"
    supports_ivp = True

    # -- structure ----------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        n, N, deg = self.model.dof, self.nodes, self.degree
        self.oc = optimality_conditions(self.model, self.opts["control_form"])
        self.nf = nf = hermite.fields(deg)
        self.uf = 0 if self.is_ivp else nf
        self.F = F = nf + self.uf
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
        s_unique, g = np.unique(s, return_inverse=True)
        basis = np.stack([hermite.local_basis(deg, s_unique, nu) for nu in range(3)], axis=1)
        bp = basis[g]                                                    # (P, ν, side, k)
        # degrees of freedom: x̃[node, field, component], fields = q (nf) then u (uf)
        self.n_dofs = n_dofs = (N + 1) * F * n
        self.field_power = np.r_[np.arange(nf), np.arange(self.uf)]      # h-power of each field
        fixed = np.zeros((N + 1, F, n), dtype=bool)
        fixed[0, :2] = True
        if not self.is_ivp:
            fixed[N, :2] = True
        self.fixed = fixed
        self.free_idx = np.nonzero(~fixed.ravel())[0]
        self.n_free = nfree = self.free_idx.size
        col_to_free = np.full(n_dofs, -1)
        col_to_free[self.free_idx] = np.arange(nfree)
        if P * m != nfree:   # pragma: no cover - guaranteed by the choice of points
            raise AssertionError(f"collocation system not square: {P * m} x {nfree}")

        def dof(node, field, comp):
            return (node * F + field) * n + comp

        # jet operator: x̃ -> z̃ (P, 6n) with z = z̃ h^-ν; indices [p, qu, ν, side, k, i]
        p_, qu, nu, side, k, i = np.meshgrid(np.arange(P), np.arange(2 if self.uf else 1),
                                             np.arange(3), np.arange(2), np.arange(nf),
                                             np.arange(n), indexing="ij")
        self.jet_op = _coo(p_ * 6 * n + qu * 3 * n + nu * n + i,
                           dof(elem[p_] + side, qu * nf + k, i),
                           bp[p_, nu, side, k], (P * 6 * n, n_dofs))
        self.jet_nu = np.tile(np.repeat(np.arange(3), n), 2)            # ν of each jet entry
        # compiled point functions, mapped over all points, evaluated into fixed buffers
        rj1 = self.oc.motion_jacobian if self.is_ivp else self.oc.residual_jacobian
        r1 = self.oc.motion_residual if self.is_ivp else self.oc.residual
        self.fun_rj1 = rj1
        self._rj_name, self._r_name = rj1.name(), r1.name()
        jr, jc = rj1.sparsity_out(1).get_triplet()
        jr, jc = np.asarray(jr), np.asarray(jc)
        if self.is_ivp:
            keep = jc < 3 * n                      # u is not an unknown of the free motion
        else:
            keep = np.ones(jr.size, dtype=bool)
        self.nnz_j = nnz = jr.size
        self.z = np.zeros((P, 6 * n))
        self.r = np.zeros((P, m))
        self.jnz = np.zeros(P * nnz)
        self.r_only = np.zeros((P, m))
        self._evaluators = None
        self._evaluators_final = False
        self._setup_evaluators()
        self._ops = None          # per-h operators, see _operators
        self._lin = None          # the rest-state linearization, see _linearization
        self._nodes_t = None      # the node times of the last T (copied into each solution)
        # assembly operator: Jacobian nonzeros (scaled by h^-ν) -> band storage of the matrix
        j_qu, j_nu, j_i = jc // (3 * n), (jc // n) % 3, jc % n
        self.j_nu = j_nu
        pp, jj, ss, kk = np.meshgrid(np.arange(P), np.nonzero(keep)[0], np.arange(2),
                                     np.arange(nf), indexing="ij")
        rows = pp * m + jr[jj]
        cols = col_to_free[dof(elem[pp] + ss, j_qu[jj] * nf + kk, j_i[jj])]
        vals = bp[pp, j_nu[jj], ss, kk]
        ok = cols >= 0
        rows, cols, vals, src = rows[ok], cols[ok], vals[ok], (pp * nnz + jj)[ok]
        self.kl = int(np.max(rows - cols))
        self.ku = int(np.max(cols - rows))
        self.ldab = 2 * self.kl + self.ku + 1
        band_pos = (self.kl + self.ku + rows - cols) + cols * self.ldab
        self.band_op = _coo(band_pos, src, vals, (self.ldab * nfree, P * nnz))
        self._csc = (rows, cols, vals, src)      # SuperLU operator, built on first use
        self._csc_op = None
        # stopping norm: values of d^ν/ds^ν Δq at 6 Gauss points per element, ν < nf
        xq, wq = np.polynomial.legendre.leggauss(6)
        bq = np.stack([hermite.local_basis(deg, 0.5 * (xq + 1), nu) for nu in range(nf)], axis=1)
        e_, g_, nu_, s_, k_, i_ = np.meshgrid(np.arange(N), np.arange(6), np.arange(nf),
                                              np.arange(2), np.arange(nf), np.arange(n),
                                              indexing="ij")
        # acting on the free unknowns (the fixed ones never change); the quadratic form's Gram
        # matrix G = Bᵀ W B is banded and much smaller than B
        norm_op = _coo(((e_ * 6 + g_) * nf + nu_) * n + i_, dof(e_ + s_, k_, i_),
                       bq[g_, nu_, s_, k_], (N * 6 * nf * n, n_dofs))[:, self.free_idx]
        norm_w = np.repeat(np.tile(0.5 * wq, N), nf * n)
        self._norm_gram = _MatVec(norm_op.T @ scipy.sparse.diags(norm_w) @ norm_op)

    # -- evaluation ---------------------------------------------------------------------------
    def _setup_evaluators(self) -> None:
        """Map the point functions over all points, evaluating into the fixed buffers.

        Uses the compiled functions as soon as they are ready (option ``jit``); until then the
        interpreted ones, with identical results."""
        if self._evaluators_final:
            return
        # nothing better can come once compilation has ended (compiled, or impossible) or is
        # off; asked first, so that a compilation ending meanwhile is picked up next time
        final = self.opts.get("jit", "auto") != "auto" or self.oc.compile_seconds() is not None
        if self.opts.get("jit", "auto") == "auto":
            rj, r = self.oc.hot(self._rj_name), self.oc.hot(self._r_name)
            self.jit_status = codegen.last_status(self._rj_name)
        else:
            rj, r = getattr(self.oc, self._rj_name), getattr(self.oc, self._r_name)
            self.jit_status = "off"
        if self._evaluators is not None and self._evaluators[0] is rj:
            self._evaluators_final = final
            return
        buf_rj, eval_rj = rj.map(self.P).buffer()
        buf_rj.set_arg(0, memoryview(self.z))
        buf_rj.set_res(0, memoryview(self.r))
        buf_rj.set_res(1, memoryview(self.jnz))
        buf_r, eval_r = r.map(self.P).buffer()
        buf_r.set_arg(0, memoryview(self.z))
        buf_r.set_res(0, memoryview(self.r_only))
        self._evaluators = (rj, buf_rj, buf_r)     # the buffers must outlive their evaluators
        self._eval_rj, self._eval_r = eval_rj, eval_r
        self._evaluators_final = final

    def _scale(self, h: float) -> np.ndarray:
        """h^k for every entry of x̃ (x̃ = X h^k)."""
        return self._operators(h).scale

    def _operators(self, h: float) -> "_StepOperators":
        """The jet and assembly operators with the time scaling h^-ν folded in (cached per h)."""
        if self._ops is None or self._ops.h != h:
            self._ops = _StepOperators(self, h)
        return self._ops

    def _set_jet(self, xs: np.ndarray, h: float) -> None:
        self._operators(h).jet_mv(xs)          # into self.z

    def evaluate(self, xs: np.ndarray, h: float):
        """Residual F and the Jacobian nonzeros at scaled nodal values ``xs``.

        Both are views of the evaluation buffers, valid until the next evaluation;
        :meth:`linear_solve` assembles the Newton matrix from the nonzeros."""
        self._set_jet(xs, h)
        self._eval_rj()
        return self.r.reshape(-1), self.jnz

    def residual(self, xs: np.ndarray, h: float) -> np.ndarray:
        """The collocation residual F at ``xs`` (a copy)."""
        return self._residual_view(xs, h).copy()

    def _residual_view(self, xs: np.ndarray, h: float) -> np.ndarray:
        """F at ``xs`` as a view of the evaluation buffer, valid until the next evaluation."""
        self._set_jet(xs, h)
        self._eval_r()
        return self.r_only.reshape(-1)

    def linear_solve(self, jnz: np.ndarray, rhs: np.ndarray, h: float) -> np.ndarray:
        """Assemble the Newton matrix from the point-Jacobian nonzeros and solve it.

        ``rhs`` is overwritten. The factors stay with the per-h operators until the next
        assembly, for :meth:`factored_solve`."""
        ops = self._operators(h)
        if self.opts["linear_solver"] == "banded":
            ops.assemble(jnz)
            lu, piv, x, info = scipy.linalg.lapack.dgbsv(self.kl, self.ku, ops.ab, rhs,
                                                         overwrite_ab=1, overwrite_b=1)
            if info > 0:
                raise _NewtonFailure(2, f"singular Newton matrix (zero pivot {info} in the "
                                        "banded LU)")
            if info < 0:   # pragma: no cover - argument error
                raise RuntimeError(f"dgbsv argument {-info} invalid")
            ops.factors = (lu, piv)
            return x
        ops.factors = None
        A = self._csc_matrix(jnz * ops.jac_scale)
        try:
            lu = scipy.sparse.linalg.splu(A)
        except RuntimeError as exc:
            raise _NewtonFailure(2, f"singular Newton matrix ({exc})") from None
        ops.factors = lu
        return lu.solve(rhs)

    def factored_solve(self, rhs: np.ndarray, h: float) -> np.ndarray | None:
        """Solve with the Newton matrix factorized last (``rhs`` is overwritten), or None when
        there is none for this h."""
        factors = self._operators(h).factors
        if factors is None:
            return None
        if not isinstance(factors, tuple):
            return factors.solve(rhs)
        lu, piv = factors
        x, info = scipy.linalg.lapack.dgbtrs(lu, self.kl, self.ku, rhs, piv, overwrite_b=1)
        if info != 0:   # pragma: no cover - argument error
            raise RuntimeError(f"dgbtrs argument {-info} invalid")
        return x

    def _csc_matrix(self, jsc):
        if self._csc_op is None:
            rows, cols, vals, src = self._csc
            # sorted column-major keys are the CSC data order; several Jacobian entries may add
            # to one matrix entry
            uniq, pos = np.unique(cols.astype(np.int64) * self.n_free + rows, return_inverse=True)
            indptr = np.r_[0, np.cumsum(np.bincount(uniq // self.n_free, minlength=self.n_free))]
            self._csc_op = (_coo(pos, src, vals, (uniq.size, self.P * self.nnz_j)),
                            (uniq % self.n_free).astype(np.int32), indptr.astype(np.int32))
        op, indices, indptr = self._csc_op
        return scipy.sparse.csc_matrix((op @ jsc, indices, indptr),
                                       shape=(self.n_free, self.n_free))

    def _step_norm(self, dx: np.ndarray, h: float) -> float:
        """‖Δq‖₃ or ‖Δq‖₅ of the Hermite increment (free unknowns ``dx``), by 6-point Gauss
        quadrature per element.

        With scaled unknowns h^ν d^ν/dt^ν Δq = d^ν/ds^ν Δq̃, so the norm is
        (h Σ w (d^ν/ds^ν Δq̃)²)^½ = (h Δx̃ᵀ G Δx̃)^½ with the Gram matrix G of the quadrature."""
        quad = float(np.dot(dx, self._norm_gram(dx)))
        # G is positive definite on Δq: a negative quad is rounding, |quad| its size (NaN stays)
        return math.sqrt(h * abs(quad))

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

    def _start(self, problem: Problem, start, tn, h):
        """Initial scaled nodal values x̃ and a description."""
        n, N, nf = self.model.dof, self.nodes, self.nf
        scale = self._scale(h)
        kind = None if isinstance(start, Solution) else (start or self.opts["start"])
        if kind == "linearized":
            # Algorithm 2, lines 2-3: solve the system linearized about the rest state z̄ = 0:
            # r(z) ≈ r̄ + J̄ z at every point, with the boundary values imposed.
            fixed_idx, start_map = self._start_map(h)
            b = self._boundary_nodal(problem).ravel()[fixed_idx] * scale[fixed_idx]
            xs = np.zeros(self.n_dofs)
            xs[fixed_idx] = b
            xs[self.free_idx] = start_map[:, 0] + start_map[:, 1:] @ b
            return xs, "linearized system (about q = 0)"
        Xb = self._boundary_nodal(problem)
        if isinstance(start, Solution):
            if start.problem.n != n:
                raise ValueError(f"start solution has {start.problem.n} joints, problem has {n}")
            z = start.rescaled_jet(tn, problem.T).reshape(6, n, N + 1)   # (field6, n, nodes)
            X = np.zeros((N + 1, self.F, n))
            X[:, :nf] = z[:nf].transpose(2, 0, 1)
            if self.uf:
                X[:, nf:] = z[3:3 + nf].transpose(2, 0, 1)
            return (self._impose(X, Xb).ravel() * scale,
                    f"solution of {start.backend} (T = {start.T:g} s, rescaled)")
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
                    u = self.oc.map_eval("inverse_dynamics", X[:, 0].T, X[:, 1].T,
                                         np.zeros((n, N + 1)))
                    X[:, nf] = u.T
            return self._impose(X, Xb).ravel() * scale, "straight line"
        raise ValueError(f"unknown start {kind!r}")

    def _start_map(self, h: float):
        """The linearized start as an affine map of the (scaled) boundary values b.

        The linearized residual is r̄ + J̄ z(x̃) at every point, and z is linear in x̃, whose only
        nonzeros at the start are b: f_lin = r̄ₜ + K b. Its solution Δx̃ = -A⁻¹ r̄ₜ - A⁻¹K b, with
        the rest-state Newton matrix A, depends on h only, so the columns S = -A⁻¹ [r̄ₜ, K] are
        computed once per h (one factorization, 1 + dim b right-hand sides): a sweep over
        boundary values then pays one small dense product for its start."""
        ops = self._operators(h)
        if ops.start_map is None:
            rbar, jbar, jnz = self._linearization
            fixed_idx = np.nonzero(self.fixed.ravel())[0]
            # z depends on b at the points of the first (and last) element only
            nz6 = 6 * self.model.dof
            jz = ops.jet[:, fixed_idx].tocoo()
            pts, inv = np.unique(jz.row // nz6, return_inverse=True)
            jz_d = np.zeros((pts.size, nz6, fixed_idx.size))
            np.add.at(jz_d, (inv, jz.row % nz6, jz.col), jz.data)
            K = np.zeros((self.P, self.m, fixed_idx.size))
            K[pts] = np.einsum("rc,pcf->prf", jbar, jz_d)
            rhs = -np.asfortranarray(np.column_stack([np.tile(rbar, self.P),
                                                      K.reshape(self.P * self.m, -1)]))
            try:
                ops.start_map = (fixed_idx, self.linear_solve(jnz, rhs, h))
            except _NewtonFailure as fail:
                ops.start_map = _NewtonFailure(
                    2, fail.message.replace("Newton matrix", "linearized system"))
        if isinstance(ops.start_map, _NewtonFailure):
            raise ops.start_map
        return ops.start_map

    @property
    def _linearization(self):
        """r̄, dense J̄ and J̄'s nonzeros tiled over the points, at the rest state (cached)."""
        if self._lin is None:
            rbar, jbar = self.fun_rj1(np.zeros(6 * self.model.dof))
            rbar, jbar = np.asarray(rbar).ravel(), np.asarray(jbar)
            jr, jc = self.fun_rj1.sparsity_out(1).get_triplet()
            self._lin = (rbar, jbar, np.tile(jbar[np.asarray(jr), np.asarray(jc)], self.P))
        return self._lin

    # -- Newton (perturbation) iteration --------------------------------------------------------
    def run(self, problem: Problem, start, callback: Callback | None) -> Solution:
        t0 = time.perf_counter()
        self._setup_evaluators()
        N, n, T = self.nodes, self.model.dof, problem.T
        h = T / N
        if self._nodes_t is None or self._nodes_t[-1] != T:
            self._nodes_t = np.linspace(0.0, T, N + 1)
        tn = self._nodes_t
        scale = self._scale(h)
        tol, max_it = self.opts["tol"], self.opts["max_iterations"]
        simplified_last = self.opts.get("last_step", "simplified") == "simplified"
        history: list[dict] = []
        status, message, niter = 1, "", 0
        xs = None
        start_kind = ""
        with np.errstate(all="ignore"):
            try:
                xs, start_kind = self._start(problem, start, tn, h)
                if not np.isfinite(xs).all():
                    raise _NewtonFailure(3, "the start contains non-finite values")
                prev, try_simplified = None, False
                for it in range(1, max_it + 1):
                    entry = None
                    if try_simplified:
                        xs_new, entry = self.simplified_step(xs, h, it, tol)
                        if entry is not None:
                            xs = xs_new
                    if entry is None:
                        xs, entry = self.newton_step(xs, h, it)
                    step = entry["step_norm"]
                    niter = it
                    history.append(entry)
                    if callback is not None:
                        callback(dict(entry, backend=self.name))
                    if not math.isfinite(step):
                        raise _NewtonFailure(3, f"non-finite step norm at iteration {it}")
                    if step < tol:
                        status = 0
                        how = (", the last a simplified Newton step" if entry["simplified"]
                               else "")
                        message = (f"‖Δq‖ = {step:.3e} < tol = {tol:g} after {it} perturbation "
                                   f"steps{how} (start: {start_kind})")
                        break
                    # the contraction Θ = step / prev predicts the next step as Θ · step
                    try_simplified = (simplified_last and entry["alpha"] == 1.0
                                      and prev is not None and step < prev
                                      and step * step < tol * prev)
                    prev = step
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
            if xs is not None and np.isfinite(xs).all():
                final_res = float(np.abs(self._residual_view(xs, h)).max())
        solve_time = time.perf_counter() - t0
        X = (xs / scale).reshape(N + 1, self.F, n) if xs is not None \
            else self._boundary_nodal(problem)
        return self._solution(problem, X, tn.copy(), status, message, niter, history, solve_time,
                              final_res, start_kind)

    def newton_step(self, xs: np.ndarray, h: float, it: int = 1):
        """One perturbation step, eq. (14)-(15): evaluate, assemble, factorize, solve, update.

        Returns the new scaled nodal values and the iteration record; raises _NewtonFailure."""
        r, jnz = self.evaluate(xs, h)
        res_norm = float(np.abs(r).max())
        if not math.isfinite(res_norm):    # a non-finite Jacobian shows in dx below
            raise _NewtonFailure(3, f"non-finite residual at iteration {it}")
        dx = self.linear_solve(jnz, -r, h)
        if not np.isfinite(dx).all():
            raise _NewtonFailure(3, f"non-finite Newton step at iteration {it}")
        alpha = 1.0
        if self.opts["damping"] == "armijo":
            alpha = self._armijo(xs, dx, r, h)
            dx *= alpha
        xs = xs.copy()
        xs[self.free_idx] += dx
        return xs, {"iteration": it, "step_norm": self._step_norm(dx, h),
                    "residual_norm": res_norm, "alpha": alpha, "simplified": False}

    def simplified_step(self, xs: np.ndarray, h: float, it: int, tol: float):
        """The simplified Newton step Δ̄ = -J(x_prev)⁻¹ F(xs), with the factors of the last
        Newton matrix (see the module docstring, Iteration).

        Returns the new values and the iteration record if ‖Δ̄q‖ < ``tol``; otherwise
        ``(xs, None)``: the step is not taken, and an exact step follows."""
        r = self._residual_view(xs, h)
        res_norm = float(np.abs(r).max())
        if not math.isfinite(res_norm):
            return xs, None
        dx = self.factored_solve(-r, h)
        if dx is None:
            return xs, None
        step = self._step_norm(dx, h)
        if not step < tol or not np.isfinite(dx).all():
            return xs, None
        xs = xs.copy()
        xs[self.free_idx] += dx
        return xs, {"iteration": it, "step_norm": step, "residual_norm": res_norm, "alpha": 1.0,
                    "simplified": True}

    def _armijo(self, xs, dx, r, h) -> float:
        f0 = float(r @ r)
        alpha = 1.0
        for _ in range(30):
            xt = xs.copy()
            xt[self.free_idx] += alpha * dx
            rt = self.residual(xt, h)
            ft = float(rt @ rt)
            if np.isfinite(ft) and ft <= (1 - 1e-4 * alpha) * f0:
                return alpha
            alpha *= 0.5
        return alpha

    def _solution(self, problem, X, tn, status, message, niter, history, solve_time,
                  final_res, start_kind) -> Solution:
        nf = self.nf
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
            "bandwidth": (self.kl, self.ku),
            "unknowns": self.n_free,
            "final_residual_max": final_res,
            "start": start_kind,
            "jit": self.jit_status,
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
