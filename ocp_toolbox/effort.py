"""The invariant effort as a function of the path: J[q] = ∫₀ᵀ ½ f(q)ᵀ M(q)⁻¹ f(q) dt.

For a fully actuated arm without torque bounds the motion equations (2) give the torque of a
path, u = f(q) = M q̈ + Γ q̇q̇ + ∇V (+ F_v q̇), so the optimal control problem is the
unconstrained minimization of J[q] (eq. 6 with u eliminated) over paths with the four boundary
values fixed. Its Euler–Lagrange equation is the covariant control equation (10b) with u = f(q)
(Section II), so its stationary points are the extremals that the indirect backends compute, and
its second variation decides which of them are minima.

This module discretizes J over C¹ piecewise cubic (eq. 12) or C² quintic (eq. 13) Hermite
paths on N uniform elements, with the scaled nodal unknowns x̃ = (a, h b[, h² c]) of
:mod:`ocp_toolbox.hermite` and ``nf + 2`` Gauss–Legendre points per element by default (exact for
the leading term ½ q̈ᵀM q̈ with M frozen, of degree 2(degree − 2) in s, with a point to spare; the
descent takes 4 on quintics, :data:`ocp_toolbox.backends.descent.DESCENT_POINTS`):

    J_h(x̃) = Σ_e Σ_g w_g h L(q, q̇, q̈)(t_eg),   L = ½ f ᵀ M⁻¹ f,

with its gradient and its Hessian in LAPACK's symmetric band storage (unknowns ordered by node, so
the bandwidth is 2·nf·n − 1). Both come from CasADi's AD of the point function L(q, q̇, q̈),
evaluated for all points in one mapped call and assembled with one matrix product per Gauss
point (the basis is a Kronecker product with the identity: :meth:`Effort._assemble_hessian`).
Uses:

* the descent phase of the globalization (:mod:`ocp_toolbox.backends.descent`): a Newton method
  on J_h goes downhill, towards minima rather than saddles;
* the second-variation test (:mod:`ocp_toolbox.minimality`): the Hessian of J_h at an extremal
  is the Ritz discretization of the second variation.

References
    I. M. Gelfand, S. V. Fomin, *Calculus of Variations*, Prentice-Hall 1963, §§ 25–29 (second
    variation, Jacobi condition, conjugate points).
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, IEEE Access 9 (2021), eq. (6)–(10).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from . import hermite
from .backends.buffers import BufferedCall
from .cache import cache
from .equations import optimality_conditions
from .problem import Problem

_STRUCTURES = cache("effort structures", maxsize=32)


@dataclass(frozen=True)
class EffortStructure:
    """What J_h needs besides h: index maps, basis values, assembly operators, point functions.

    Immutable; built once per (model, N, degree) by :func:`effort_structure`."""

    n: int
    N: int
    degree: int
    nf: int
    ng: int
    weights: np.ndarray       # (ng,) Gauss weights on [0, 1]
    basis: np.ndarray         # (ng, 3n, d): z at Gauss point g from the element unknowns, h = 1
    shapes: np.ndarray        # (ng, 3, 2 nf): the shape functions' ν-th s-derivatives, per side
    pairs: np.ndarray         # (P, 2): the pairs (a, c), a >= c, of element shape functions
    nu: np.ndarray            # (3n,) derivative order of every jet entry
    edofs: np.ndarray         # (N, d) element unknowns in the full vector
    free: np.ndarray          # free unknowns (full index)
    fixed: np.ndarray         # fixed unknowns (full index)
    n_dofs: int
    kd: int                   # band width of the Hessian (lower storage has kd + 1 rows)
    hess_op: scipy.sparse.csr_matrix   # pair products (N, i, j, pair) -> lower band storage
    grad_op: scipy.sparse.csr_matrix   # element gradients (N d) -> free gradient
    node_of_free: np.ndarray  # node of every free unknown (for conjugate-point locations)

    @property
    def d(self) -> int:
        return 2 * self.nf * self.n

    @property
    def n_free(self) -> int:
        return self.free.size


def effort_structure(model, N: int, degree: int, points: int | None = None) -> EffortStructure:
    """The (cached) structure of J_h for ``model`` on N elements of ``degree`` (3 or 5), with
    ``points`` Gauss points per element (default nf + 2)."""
    ng = int(points) if points is not None else hermite.fields(degree) + 2
    return _STRUCTURES.get((model.key, int(N), int(degree), ng),
                           lambda: _build_structure(model, int(N), int(degree), ng))


def _build_structure(model, N, degree, ng) -> EffortStructure:
    n, nf = model.dof, hermite.fields(degree)
    xg, wg = np.polynomial.legendre.leggauss(ng)
    s = 0.5 * (xg + 1.0)
    d = 2 * nf * n
    B = np.stack([hermite.local_basis(degree, s, nu) for nu in range(3)], axis=1)   # (g,ν,side,k)
    basis = np.zeros((ng, 3 * n, d))
    for g in range(ng):
        for nu in range(3):
            for side in range(2):
                for k in range(nf):
                    for i in range(n):
                        basis[g, nu * n + i, (side * nf + k) * n + i] = B[g, nu, side, k]
    shapes = B.reshape(ng, 3, 2 * nf)
    pairs = np.array([(a, c) for a in range(2 * nf) for c in range(a + 1)])
    nodes = np.arange(N)
    local = np.arange(d)
    edofs = (nodes[:, None] * nf * n + local[None, :])            # node-major: (node, k, i)
    n_dofs = (N + 1) * nf * n
    fixed_mask = np.zeros((N + 1, nf, n), dtype=bool)
    fixed_mask[0, :2] = fixed_mask[N, :2] = True
    fixed = np.nonzero(fixed_mask.ravel())[0]
    free = np.nonzero(~fixed_mask.ravel())[0]
    to_free = np.full(n_dofs, -1)
    to_free[free] = np.arange(free.size)
    fe = to_free[edofs]                                             # (N, d), -1 where fixed
    kd = d - 1
    # Hessian: the product of element e, joints (i, j) and shape pair (a, c) is the element
    # entry (a n + i, c n + j) -> lower band ab[r - k, k] with r = fe[e, a n + i] >= k = fe[...]
    e_, i_, j_, p_ = np.meshgrid(nodes, np.arange(n), np.arange(n), np.arange(len(pairs)),
                                 indexing="ij")
    r, k = fe[e_, pairs[p_, 0] * n + i_], fe[e_, pairs[p_, 1] * n + j_]
    keep = (r >= 0) & (k >= 0) & (r >= k)
    src = (((e_ * n + i_) * n + j_) * len(pairs) + p_)[keep]
    band = (r[keep] - k[keep]) + (kd + 1) * k[keep]                 # Fortran-ordered (kd+1, n)
    hess_op = scipy.sparse.csr_matrix((np.ones(src.size), (band, src)),
                                      shape=((kd + 1) * free.size, N * n * n * len(pairs)))
    hess_op.sum_duplicates()
    e2, a2 = np.meshgrid(nodes, local, indexing="ij")
    k2 = fe[e2, a2] >= 0
    grad_op = scipy.sparse.csr_matrix((np.ones(int(k2.sum())), (fe[e2, a2][k2],
                                                                (e2 * d + a2)[k2])),
                                      shape=(free.size, N * d))
    grad_op.sum_duplicates()
    return EffortStructure(
        n=n, N=N, degree=degree, nf=nf, ng=ng, weights=0.5 * wg, basis=basis, shapes=shapes,
        pairs=pairs,
        nu=np.repeat(np.arange(3), n), edofs=edofs, free=free, fixed=fixed, n_dofs=n_dofs,
        kd=kd, hess_op=hess_op, grad_op=grad_op, node_of_free=free // (nf * n))


_MESHES = cache("effort meshes", maxsize=64)
#: the largest matrix product (multiply-adds) of the Hessian assembly: below OpenBLAS's
#: threshold for threads (65536 x 4)
_GEMM_CHUNK = 2 ** 18
#: evaluation buffers, one set per thread (a BufferedCall must not be shared between threads)
_THREAD_BUFFERS = threading.local()


def _mesh(st: EffortStructure, h: float):
    """The h-dependent, read-only data of a mesh: the scaled basis (g, 3n, d) and its
    transpose (g, d, 3n: z at Gauss point g of every element from the element unknowns), the
    pair weights of the Hessian assembly (g, 9, P): w_g b_ν,a b_μ,c for the shape-function
    pair (a, c) with b the shape functions' time derivatives (of order ν, μ), the weights and
    the scaling of the unknowns x̃ = X h^k."""
    scale = h ** -st.nu.astype(float)                                            # z = h^-ν z̃
    basis = st.basis * scale[None, :, None]                                      # (g, 3n, d)
    basis_t = np.ascontiguousarray(basis.transpose(0, 2, 1))                     # (g, d, 3n)
    w = st.weights * h
    b = st.shapes * (h ** -np.arange(3.0))[None, :, None]                         # (g, ν, a)
    a, c = st.pairs.T
    pair_weights = np.ascontiguousarray(
        (w[:, None, None, None] * b[:, :, None, a] * b[:, None, :, c]).reshape(st.ng, 9, -1))
    xscale = np.tile(np.repeat(h ** np.arange(st.nf, dtype=float), st.n), st.N + 1)
    for arr in (basis, basis_t, pair_weights, w, xscale):
        arr.setflags(write=False)
    return basis, basis_t, pair_weights, w, xscale


class Effort:
    """J_h of one problem on one mesh (cheap to create: the mesh data are cached, and the
    evaluation buffers are the calling thread's own).

    Parameters
    ----------
    problem : Problem
        The robot and the boundary values (two-point problem).
    N, degree : int
        Elements and Hermite degree (3 or 5).
    points : int, optional
        Gauss points per element (default nf + 2).
    """

    def __init__(self, problem: Problem, N: int, degree: int = 5, points: int | None = None):
        self.problem = problem
        self.st = st = effort_structure(problem.model, N, degree, points)
        self.T = T = problem.T
        self.h = h = T / N
        self.basis, self._basis_t, self._pair_weights, self.w, self.xscale = _MESHES.get(
            (problem.model.key, N, degree, st.ng, h), lambda: _mesh(st, h))
        self.oc = optimality_conditions(problem.model)

    # -- unknowns -----------------------------------------------------------------------------
    def boundary(self) -> np.ndarray:
        """Scaled unknowns with the boundary values set and the free ones zero."""
        st, b = self.st, self.problem.boundary
        X = np.zeros((st.N + 1, st.nf, st.n))
        X[0, 0], X[0, 1], X[-1, 0], X[-1, 1] = b.q0, b.v0, b.qT, b.vT
        return X.ravel() * self.xscale

    def from_nodal(self, X: np.ndarray) -> np.ndarray:
        """Scaled unknowns from physical nodal values (N + 1, nf, n), boundary values imposed."""
        x = np.asarray(X, dtype=float).ravel() * self.xscale
        x[self.st.fixed] = self.boundary()[self.st.fixed]
        return x

    def nodal(self, x: np.ndarray) -> np.ndarray:
        st = self.st
        return (x / self.xscale).reshape(st.N + 1, st.nf, st.n)

    def interpolant(self, x: np.ndarray) -> hermite.HermiteInterpolant:
        tn = np.linspace(0.0, self.T, self.st.N + 1)
        return hermite.HermiteInterpolant(self.st.degree, tn, self.nodal(x).transpose(1, 2, 0))

    def retract(self, x: np.ndarray, dx: np.ndarray, alpha: float = 1.0) -> np.ndarray:
        out = x.copy()
        out[self.st.free] += dx if alpha == 1.0 else alpha * dx
        return out

    # -- evaluation ---------------------------------------------------------------------------
    def jets(self, x: np.ndarray) -> np.ndarray:
        """z = (q, q̇, q̈) at every Gauss point, shape (ng, N, 3n): Gauss point major, the
        order of the points of the mapped calls (one matrix product per Gauss point in the
        Hessian assembly)."""
        xe = x[self.st.edofs]                                                     # (N, d)
        return np.matmul(xe, self._basis_t)

    def _call(self, name: str) -> BufferedCall:
        """The point function ``name`` of the equations (compiled once that is ready), mapped
        over the N ng points, evaluated through buffers of the calling thread's own."""
        fun = self.oc.mapped(name, self.st.N * self.st.ng)
        calls = _THREAD_BUFFERS.__dict__.setdefault("calls", {})
        call = calls.get(id(fun))
        if call is None or call.fun is not fun:
            if len(calls) > 64:
                calls.clear()
            call = calls[id(fun)] = BufferedCall(fun)
        return call

    def value(self, x: np.ndarray) -> float:
        """J_h(x̃)."""
        z = self.jets(x)
        L = self._call("effort").views(z.reshape(-1, 3 * self.st.n).T)[0]
        return float(np.sum(L.reshape(self.st.ng, self.st.N) * self.w[:, None]))

    def derivatives(self, x: np.ndarray):
        """(J_h, gradient on the free unknowns, Hessian in lower band storage (kd + 1, n_free))."""
        st = self.st
        L, g, H = self._call("effort_derivatives").views(self.jets(x).reshape(-1, 3 * st.n).T)
        J = float(np.sum(L.reshape(st.ng, st.N) * self.w[:, None]))
        g = g.reshape(st.ng, st.N, 3 * st.n) * self.w[:, None, None]
        return J, self._assemble_gradient(g), self._assemble_hessian(H)

    def hessian(self, x: np.ndarray) -> np.ndarray:
        """The Hessian of J_h alone, in lower band storage (what the second-variation test
        needs)."""
        st = self.st
        H = self._call("effort_derivatives").views(self.jets(x).reshape(-1, 3 * st.n).T)[2]
        return self._assemble_hessian(H)

    def _assemble_gradient(self, g: np.ndarray) -> np.ndarray:
        st = self.st
        ge = np.matmul(g, self.basis).sum(axis=0)                                 # (N, d)
        return st.grad_op @ ge.ravel()

    def _assemble_hessian(self, H: np.ndarray) -> np.ndarray:
        """Σ_g w_g B_gᵀ H_eg B_g per element, into band storage, from the point Hessians as the
        mapped call lays them out (per point the 9n² entries ordered (i, j, ν, μ), Gauss point
        major).

        B_g is the Kronecker product of the shape functions' derivatives b (3 x 2nf) with the
        n x n identity, so the element entry of joints (i, j) and shape functions (a, c) is
        Σ_g Σ_νμ w_g b_νa b_μc H_eg[(ν, i), (μ, j)]: per Gauss point, one product of the
        (N n², 9) matrix of the point Hessians' 3 x 3 blocks with the (9, P) pair weights,
        for the P pairs a >= c that the lower band needs; then one sparse scatter into band
        storage. The products are split into pieces of at most :data:`_GEMM_CHUNK`
        multiply-adds, which OpenBLAS runs on one thread: a threaded product is slow on a
        machine whose other cores are busy (a study's workers)."""
        st = self.st
        rows, P = st.N * st.n * st.n, st.pairs.shape[0]
        blocks = H.reshape(st.ng, rows, 9)
        step = max(1, _GEMM_CHUNK // (9 * P))
        out = np.empty((rows, P))
        part = np.empty((min(step, rows), P))
        for lo in range(0, rows, step):
            hi = min(rows, lo + step)
            np.matmul(blocks[0, lo:hi], self._pair_weights[0], out=out[lo:hi])
            for g in range(1, st.ng):
                np.matmul(blocks[g, lo:hi], self._pair_weights[g], out=part[:hi - lo])
                out[lo:hi] += part[:hi - lo]
        return (st.hess_op @ out.ravel()).reshape(st.kd + 1, st.n_free, order="F")

    def legendre(self, x: np.ndarray) -> np.ndarray:
        """The Gram matrix of ∫ η̈ᵀ M(q) η̈ dt on the free unknowns (band storage): the leading
        (Legendre) term of the second variation, a metric in which to measure its eigenvalues."""
        st = self.st
        z = self.jets(x)
        G = self._call("effort_legendre").views(z.reshape(-1, 3 * st.n).T)[0]
        return self._assemble_hessian(G)
