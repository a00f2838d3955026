"""The per-solve workspace of a Hermite finite-element transcription (Crocoddyl's "data").

A :class:`HFEWorkspace` owns every buffer one solve writes: the jets z at the collocation
points, the residual and the point-Jacobian nonzeros (CasADi evaluates into them), the LAPACK
band storage and its LU factors, and the h-scaling of the current horizon. It implements the
:class:`~ocp_toolbox.backends.newton.System` of the Newton driver, plus the starts of Algorithm 2.
The transcription (:class:`~ocp_toolbox.backends.hermite_fe.HermiteFE`) hands out workspaces
from a pool, so that sequential solves reuse buffers and concurrent solves never share one.

Time scaling: with h = T/N, a jet entry of derivative order ν is z = h^-ν z̃ and a column of the
point Jacobian ∂r/∂z̃ = (∂r/∂z) h^-ν, so the structure's operators stay h-independent and a
new T costs three short vector powers (and, for the linearized start, one factorization).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg.lapack
import scipy.sparse
import scipy.sparse.linalg

from ..problem import Problem
from ..solution import Solution
from .buffers import csr_into
from .newton import NewtonFailure, Point
from .starts import straight_line


class HFEWorkspace:
    """Buffers and Newton-system methods of one solve (see the module docstring)."""

    #: a full trial's residual is cheap next to F and J together: no Jacobian with trials
    jacobian_with_full_trial = False

    def __init__(self, fe, maps):
        st = fe.st
        self.fe, self.st, self.maps = fe, st, maps
        P, n = st.P, st.n
        self.z = np.zeros((P, 6 * n))
        self.r = np.zeros((P, st.m))
        self.r_only = np.zeros((P, st.m))
        self.jnz = np.zeros(P * st.nnz)
        self.ab = np.zeros((st.ldab, st.n_free), order="F")
        self._ab_flat = self.ab.reshape(-1, order="F")
        assert np.shares_memory(self._ab_flat, self.ab)
        self._gram_out = np.zeros(st.n_free)
        self.factors = None
        self.linear_solver = "banded"
        self.h = None
        _, rj_map, r_map = maps
        buf_rj, self._eval_rj = rj_map.buffer()
        buf_rj.set_arg(0, memoryview(self.z))
        buf_rj.set_res(0, memoryview(self.r))
        buf_rj.set_res(1, memoryview(self.jnz))
        buf_r, self._eval_r = r_map.buffer()
        buf_r.set_arg(0, memoryview(self.z))
        buf_r.set_res(0, memoryview(self.r_only))
        self._buffers = (buf_rj, buf_r)    # must outlive their evaluators

    # -- the horizon --------------------------------------------------------------------------
    def set_horizon(self, T: float) -> None:
        h = T / self.st.N
        if h == self.h:
            return
        st = self.st
        self.h = h
        self.dz = h ** -st.jet_nu.astype(float)               # (6n,) jet scaling
        self.dj = h ** -st.j_nu.astype(float)                 # (nnz,) Jacobian column scaling
        self.node_scale = np.repeat(h ** st.field_power.astype(float), st.n)   # (F n,)
        self.factors = None

    def scale(self) -> np.ndarray:
        """h^k for every entry of x̃ (x̃ = X h^k), length n_dofs."""
        return np.tile(self.node_scale, self.st.N + 1)

    def nodal(self, xs: np.ndarray) -> np.ndarray:
        """The physical nodal values X (N + 1, F, n) of the scaled unknowns ``xs``."""
        st = self.st
        return (xs.reshape(st.N + 1, st.F * st.n) / self.node_scale).reshape(st.N + 1, st.F, st.n)

    def scaled(self, X: np.ndarray) -> np.ndarray:
        """The scaled unknowns x̃ of physical nodal values X (N + 1, F, n)."""
        return np.asarray(X, dtype=float).ravel() * self.scale()

    # -- the Newton system --------------------------------------------------------------------
    def _set_jet(self, x: np.ndarray) -> None:
        csr_into(self.st.jet_op, x, self.z)
        self.z *= self.dz

    def evaluate(self, x: np.ndarray, jacobian: bool) -> Point:
        """F at x (a view of the buffer, valid until the next evaluation of the same kind) and,
        with ``jacobian``, the scaled point-Jacobian nonzeros in ``jnz``."""
        self._set_jet(x)
        if jacobian:
            self._eval_rj()
            self.jnz.reshape(self.st.P, self.st.nnz)[...] *= self.dj
            return Point(x, self.r.reshape(-1), True)
        self._eval_r()
        return Point(x, self.r_only.reshape(-1), False)

    def compute_direction(self, point: Point) -> np.ndarray:
        """−J⁻¹F at the point evaluated last with its Jacobian; the factors are kept."""
        return self.solve_jacobian(self.jnz, -point.F)

    def newton_step(self, x: np.ndarray) -> np.ndarray:
        """One full perturbation step from x: evaluate, assemble, factorize, solve, update."""
        return self.retract(x, self.compute_direction(self.evaluate(x, jacobian=True)), 1.0)

    def assemble(self, jnz: np.ndarray) -> np.ndarray:
        """The band storage of the Newton matrix from scaled nonzeros (as a step builds it)."""
        self.factors = None
        return csr_into(self.st.band_op, jnz, self._ab_flat)

    def csc_matrix(self, jnz: np.ndarray) -> scipy.sparse.csc_matrix:
        """The Newton matrix from scaled nonzeros, in CSC form (SuperLU's input)."""
        op, indices, indptr = self.st.csc_map
        return scipy.sparse.csc_matrix((op @ jnz, indices, indptr),
                                       shape=(self.st.n_free, self.st.n_free))

    def solve_jacobian(self, jnz: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Assemble the Newton matrix from scaled nonzeros ``jnz``, factorize, solve ``rhs``
        (overwritten; several columns allowed). Raises NewtonFailure(2) when singular."""
        self.factors = None                       # none if the factorization fails
        self.factors = self.factorize(jnz)
        return self.factored_solve(rhs)

    def factorize(self, jnz: np.ndarray, what: str = "Newton matrix", keep: bool = False):
        """The LU factors of the matrix with scaled nonzeros ``jnz``: LAPACK's banded (lu, piv),
        in this workspace's band storage unless ``keep`` asks for a copy that outlives it, or
        SuperLU's. Raises NewtonFailure(2, "singular <what> (...)") when singular."""
        st = self.st
        if self.linear_solver == "banded":
            self.assemble(jnz)
            lu, piv, info = scipy.linalg.lapack.dgbtrf(self.ab, st.kl, st.ku,
                                                       overwrite_ab=0 if keep else 1)
            if info > 0:
                raise NewtonFailure(2, f"singular {what} (zero pivot {info} in the banded LU)")
            if info < 0:   # pragma: no cover - argument error
                raise RuntimeError(f"dgbtrf argument {-info} invalid")
            return lu, piv
        try:
            return scipy.sparse.linalg.splu(self.csc_matrix(jnz))
        except RuntimeError as exc:
            raise NewtonFailure(2, f"singular {what} ({exc})") from None

    def simplified_direction(self, point: Point) -> np.ndarray | None:
        """−J(x_prev)⁻¹F(point) with the factors of the last Newton matrix, or None."""
        if self.factors is None or not np.isfinite(point.F).all():
            return None
        return self.factored_solve(-point.F)

    def factored_solve(self, rhs: np.ndarray) -> np.ndarray:
        return solve_factored(self.factors, self.st.kl, self.st.ku, rhs)

    def step_norm(self, dx: np.ndarray) -> float:
        """‖Δq‖₃ or ‖Δq‖₅ of the Hermite increment (free unknowns ``dx``): with scaled unknowns
        h^ν d^ν/dt^ν Δq = d^ν/ds^ν Δq̃, so the norm is (h Δx̃ᵀ G Δx̃)^½ with the Gram matrix G
        of the 6-point Gauss quadrature per element."""
        quad = float(np.dot(dx, csr_into(self.st.gram, dx, self._gram_out)))
        # G is positive definite on Δq: a negative quad is rounding, |quad| its size (NaN stays)
        return math.sqrt(self.h * abs(quad))

    @staticmethod
    def residual_norm(point: Point) -> float:
        return float(np.abs(point.F).max())

    def retract(self, x: np.ndarray, dx: np.ndarray, alpha: float) -> np.ndarray:
        out = x.copy()
        out[self.st.free_idx] += dx if alpha == 1.0 else alpha * dx
        return out

    # -- starts (Algorithm 2, lines 2-3, and the alternatives) ---------------------------------
    def boundary_nodal(self, problem: Problem) -> np.ndarray:
        b, N = problem.boundary, self.st.N
        Xb = np.zeros((N + 1, self.st.F, self.st.n))
        Xb[0, 0], Xb[0, 1] = b.q0, b.v0
        if not problem.is_ivp:
            Xb[N, 0], Xb[N, 1] = b.qT, b.vT
        return Xb

    def _impose(self, X, Xb) -> np.ndarray:
        X = X.copy()
        X[self.st.fixed] = Xb[self.st.fixed]
        return X

    def start(self, problem: Problem, start, tn: np.ndarray) -> tuple[np.ndarray, str]:
        """Initial scaled unknowns x̃ and a description, for a checked ``start``."""
        st, fe = self.st, self.fe
        n, N, nf = st.n, st.N, st.nf
        scale = self.scale()
        if isinstance(start, Solution):
            z = start.rescaled_jet(tn, problem.T).reshape(6, n, N + 1)   # (field6, n, nodes)
            X = np.zeros((N + 1, st.F, n))
            X[:, :nf] = z[:nf].transpose(2, 0, 1)
            if st.uf:
                X[:, nf:] = z[3:3 + nf].transpose(2, 0, 1)
            return (self._impose(X, self.boundary_nodal(problem)).ravel() * scale,
                    f"solution of {start.backend} (T = {start.T:g} s, rescaled)")
        if start == "linearized":
            b = self.boundary_nodal(problem).ravel()[st.fixed_idx] * scale[st.fixed_idx]
            xs = np.zeros(st.n_dofs)
            xs[st.fixed_idx] = b
            xs[st.free_idx] = self.linearized_solution(b)
            return xs, "linearized system (about q = 0)"
        # "straight"
        X = np.zeros((N + 1, st.F, n))
        line = straight_line(problem, tn)
        X[:, 0], X[:, 1] = line[0].T, line[1].T
        if st.uf:
            X[:, nf] = fe.oc.map_eval("inverse_dynamics", line[0], line[1],
                                      np.zeros((n, N + 1))).T
        return self._impose(X, self.boundary_nodal(problem)).ravel() * scale, "straight line"

    def linearized_solution(self, b: np.ndarray) -> np.ndarray:
        """The free unknowns of the linearized start for the scaled boundary values ``b``
        (read-only: the last one is kept per h).

        The linearized residual is r̄ + J̄ z(x̃) at every point, and z is linear in x̃, whose only
        nonzeros at the start are b: F_lin = r̄ₜ + K b, with K nonzero at the points of the end
        elements only. Its solution is Δx̃ = −A⁻¹ (r̄ₜ + K b), with the rest-state Newton
        matrix A, which depends on h only: it is factorized once per h (the factors are cached
        by the transcription), and a start is one triangular solve, or none when the same b
        comes again at that h. The start of a problem is therefore the same bits whichever
        solves came before it."""
        st = self.st
        rest = self.fe.start_factors.get((self.h, self.linear_solver), self._rest_state)
        if isinstance(rest, NewtonFailure):
            raise rest
        key = b.tobytes()
        last = rest.last                                 # replaced whole, never mutated
        if last is not None and last[0] == key:
            return last[1]
        rbar, jbar, _ = self.fe.linearization
        pts, jz_b = st.boundary_jet                      # z depends on b in the end elements
        F = np.tile(rbar, st.P).reshape(st.P, st.m)
        F[pts] += (jz_b @ b * self.dz) @ jbar.T
        x = solve_factored(rest.factors, st.kl, st.ku, -F.ravel())
        x.setflags(write=False)
        rest.last = (key, x)
        return x

    def _rest_state(self):
        """The factorized rest-state Newton matrix at this h, or the NewtonFailure of a
        singular one."""
        st = self.st
        jnz = (self.fe.linearization[2].reshape(st.P, st.nnz) * self.dj).ravel()
        try:
            return _RestState(self.factorize(jnz, "linearized system", keep=True))
        except NewtonFailure as fail:          # cached: a singular start is a result too
            return fail


class _RestState:
    """The factors of the rest-state matrix at one h (as the workspace keeps a Newton
    matrix's) and the last start solved with them (``last``: the bytes of b and the solution,
    replaced as one tuple so that threads sharing the entry read a consistent pair)."""

    def __init__(self, factors):
        self.factors = factors
        self.last: tuple[bytes, np.ndarray] | None = None


def solve_factored(factors, kl: int, ku: int, rhs: np.ndarray) -> np.ndarray:
    """``rhs`` (overwritten) solved with LAPACK banded LU factors (lu, piv) or a SuperLU
    object."""
    if not isinstance(factors, tuple):
        return factors.solve(rhs)
    lu, piv = factors
    x, info = scipy.linalg.lapack.dgbtrs(lu, kl, ku, rhs, piv, overwrite_b=1)
    if info != 0:   # pragma: no cover - argument error
        raise RuntimeError(f"dgbtrs argument {-info} invalid")
    return x
