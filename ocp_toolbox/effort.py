"""The invariant effort as a function of the path: J[q] = ∫₀ᵀ ½ f(q)ᵀ M(q)⁻¹ f(q) dt.

For a fully actuated arm without torque bounds the motion equations (2) give the torque of a
path, u = f(q) = M q̈ + Γ q̇q̇ + ∇V (+ F_v q̇), so the optimal control problem is the
unconstrained minimization of J[q] (eq. 6 with u eliminated) over paths with the four boundary
values fixed. Its Euler–Lagrange equation is the covariant control equation (10b) with u = f(q)
(Section II), so its stationary points are the extremals that the indirect backends compute, and
its second variation decides which of them are minima.

This module discretizes J over C¹ piecewise cubic (eq. 12) or C² quintic (eq. 13) Hermite
paths on N uniform elements, with the scaled nodal unknowns x̃ = (a, h b[, h² c]) of
:mod:`ocp_toolbox.hermite` and ``nf + 2`` Gauss–Legendre points per element (exact for the
leading term ½ q̈ᵀM q̈ with M frozen, of degree 2(degree − 2) in s):

    J_h(x̃) = Σ_e Σ_g w_g h L(q, q̇, q̈)(t_eg),   L = ½ f ᵀ M⁻¹ f,

with its gradient and its Hessian in LAPACK's symmetric band storage (unknowns ordered by node, so
the bandwidth is 2·nf·n − 1). Both come from CasADi's AD of the point function L(q, q̇, q̈),
evaluated for all points in one mapped call and assembled element by element. Uses:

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
    nu: np.ndarray            # (3n,) derivative order of every jet entry
    edofs: np.ndarray         # (N, d) element unknowns in the full vector
    free: np.ndarray          # free unknowns (full index)
    fixed: np.ndarray         # fixed unknowns (full index)
    n_dofs: int
    kd: int                   # band width of the Hessian (lower storage has kd + 1 rows)
    hess_op: scipy.sparse.csr_matrix   # element Hessians (N d d) -> lower band storage
    grad_op: scipy.sparse.csr_matrix   # element gradients (N d) -> free gradient
    node_of_free: np.ndarray  # node of every free unknown (for conjugate-point locations)

    @property
    def d(self) -> int:
        return 2 * self.nf * self.n

    @property
    def n_free(self) -> int:
        return self.free.size


def effort_structure(model, N: int, degree: int) -> EffortStructure:
    """The (cached) structure of J_h for ``model`` on N elements of ``degree`` (3 or 5)."""
    return _STRUCTURES.get((model.key, int(N), int(degree)),
                           lambda: _build_structure(model, int(N), int(degree)))


def _build_structure(model, N, degree) -> EffortStructure:
    n, nf = model.dof, hermite.fields(degree)
    ng = nf + 2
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
    # Hessian: element entry (e, a, b) -> lower band ab[i - j, j] with i = fe[e, a] >= j = fe[e, b]
    e_, a_, b_ = np.meshgrid(nodes, local, local, indexing="ij")
    i, j = fe[e_, a_], fe[e_, b_]
    keep = (i >= 0) & (j >= 0) & (i >= j)
    src = ((e_ * d + a_) * d + b_)[keep]
    band = (i[keep] - j[keep]) + (kd + 1) * j[keep]                 # Fortran-ordered (kd+1, n)
    hess_op = scipy.sparse.csr_matrix((np.ones(src.size), (band, src)),
                                      shape=((kd + 1) * free.size, N * d * d))
    hess_op.sum_duplicates()
    e2, a2 = np.meshgrid(nodes, local, indexing="ij")
    k2 = fe[e2, a2] >= 0
    grad_op = scipy.sparse.csr_matrix((np.ones(int(k2.sum())), (fe[e2, a2][k2],
                                                                (e2 * d + a2)[k2])),
                                      shape=(free.size, N * d))
    grad_op.sum_duplicates()
    return EffortStructure(
        n=n, N=N, degree=degree, nf=nf, ng=ng, weights=0.5 * wg, basis=basis,
        nu=np.repeat(np.arange(3), n), edofs=edofs, free=free, fixed=fixed, n_dofs=n_dofs,
        kd=kd, hess_op=hess_op, grad_op=grad_op, node_of_free=free // (nf * n))


_MESHES = cache("effort meshes", maxsize=64)
#: evaluation buffers, one set per thread (a BufferedCall must not be shared between threads)
_THREAD_BUFFERS = threading.local()


def _mesh(st: EffortStructure, h: float):
    """The h-dependent, read-only data of a mesh: the scaled basis, the stacked w_g B_gᵀ
    (d, ng 3n) of the Hessian assembly, the basis as one matrix (d, ng 3n: z at all Gauss
    points of an element at once), the weights and the scaling of the unknowns x̃ = X h^k."""
    scale = h ** -st.nu.astype(float)                                            # z = h^-ν z̃
    basis = st.basis * scale[None, :, None]                                      # (g, 3n, d)
    flat = np.ascontiguousarray(basis.transpose(2, 0, 1).reshape(st.d, -1))
    w = st.weights * h
    # w_g B_gᵀ stacked over the Gauss points, (d, ng 3n)
    basis_wt = np.ascontiguousarray((basis * w[:, None, None]).reshape(-1, st.d).T)
    xscale = np.tile(np.repeat(h ** np.arange(st.nf, dtype=float), st.n), st.N + 1)
    for a in (basis, basis_wt, flat, w, xscale):
        a.setflags(write=False)
    return basis, basis_wt, flat, w, xscale


class Effort:
    """J_h of one problem on one mesh (cheap to create: the mesh data are cached, and the
    evaluation buffers are the calling thread's own).

    Parameters
    ----------
    problem : Problem
        The robot and the boundary values (two-point problem).
    N, degree : int
        Elements and Hermite degree (3 or 5).
    """

    def __init__(self, problem: Problem, N: int, degree: int = 5):
        self.problem = problem
        self.st = st = effort_structure(problem.model, N, degree)
        self.T = T = problem.T
        self.h = h = T / N
        self.basis, self._basis_wt, self._basis_flat, self.w, self.xscale = _MESHES.get(
            (problem.model.key, N, degree, h), lambda: _mesh(st, h))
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
        """z = (q, q̇, q̈) at every Gauss point, shape (N, ng, 3n)."""
        st = self.st
        xe = x[st.edofs]                                                          # (N, d)
        return (xe @ self._basis_flat).reshape(st.N, st.ng, 3 * st.n)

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
        L = self._call("effort")(z.reshape(-1, 3 * self.st.n).T)[0]
        return float(np.sum(L.reshape(self.st.N, self.st.ng) * self.w))

    def derivatives(self, x: np.ndarray):
        """(J_h, gradient on the free unknowns, Hessian in lower band storage (kd + 1, n_free))."""
        st = self.st
        L, g, H = self._call("effort_derivatives").views(self.jets(x).reshape(-1, 3 * st.n).T)
        J = float(np.sum(L.reshape(st.N, st.ng) * self.w))
        g = g.reshape(st.N, st.ng, 3 * st.n) * self.w[None, :, None]
        return J, self._assemble_gradient(g), self._assemble_hessian(H)

    def hessian(self, x: np.ndarray) -> np.ndarray:
        """The Hessian of J_h alone, in lower band storage (what the second-variation test
        needs)."""
        st = self.st
        H = self._call("effort_derivatives").views(self.jets(x).reshape(-1, 3 * st.n).T)[2]
        return self._assemble_hessian(H)

    def _assemble_gradient(self, g: np.ndarray) -> np.ndarray:
        st = self.st
        ge = g.reshape(st.N, -1) @ self._basis_flat.T                             # (N, d)
        return st.grad_op @ ge.ravel()

    def _assemble_hessian(self, H: np.ndarray) -> np.ndarray:
        """Σ_g w_g B_gᵀ H_eg B_g per element, into band storage, from the point Hessians as the
        mapped call lays them out ((N ng 3n, 3n), symmetric blocks): H_eg B_g at every point,
        then per element one product with the stacked w_g B_gᵀ (d, ng 3n).

        Both are batches of small products, each of which OpenBLAS runs on one thread: a
        threaded product is slow on a machine whose other cores are busy (a study's
        workers)."""
        st = self.st
        nz = 3 * st.n
        HB = np.matmul(H.reshape(st.N, st.ng, nz, nz), self.basis)              # (N, g, z, d)
        He = np.matmul(self._basis_wt, HB.reshape(st.N, st.ng * nz, st.d))       # (N, d, d)
        return (st.hess_op @ He.ravel()).reshape(st.kd + 1, st.n_free, order="F")

    def legendre(self, x: np.ndarray) -> np.ndarray:
        """The Gram matrix of ∫ η̈ᵀ M(q) η̈ dt on the free unknowns (band storage): the leading
        (Legendre) term of the second variation, a metric in which to measure its eigenvalues."""
        st = self.st
        z = self.jets(x)
        G = self._call("effort_legendre").views(z.reshape(-1, 3 * st.n).T)[0]
        return self._assemble_hessian(G)
