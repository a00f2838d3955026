"""Cubic and quintic Hermite time finite elements, eq. (11)–(13).

The paper's basis functions on the reference interval |t| ≤ 1 are

* cubic (CHFE):   φ(t) = (1 − |t|)² (1 + 2|t|),   ψ(t) = t (1 − |t|)²;
* quintic (QHFE): φ(t) = (1 − |t|)³ (1 + 3|t| + 6t²),  ψ(t) = t (1 − |t|)³ (1 + 3|t|),
  χ(t) = ½ t² (1 − |t|)³;

and on a mesh t_p = p h they are shifted, φ_p(t) = φ(t/h − p) (eq. 11), so that

    q_h(t) = Σ_p a_p φ_p(t) + h b_p ψ_p(t) [+ h² c_p χ_p(t)]          (eq. 12, 13)

with a_p, b_p, c_p the values of q, q̇, q̈ at t_p. On one element [t_p, t_p+1] with local
coordinate s = (t − t_p)/h ∈ [0, 1] the left node contributes f(s) and the right node f(s − 1);
:func:`local_basis` returns those element shape functions and their derivatives.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.polynomial import Polynomial as P

from .cache import cache, digest

DEGREES = (3, 5)


def _check_degree(degree: int) -> int:
    if degree not in DEGREES:
        raise ValueError(f"Hermite degree must be 3 (cubic) or 5 (quintic), got {degree}")
    return degree


def fields(degree: int) -> int:
    """Nodal values per variable: 2 (value, first derivative) for cubic, 3 for quintic."""
    return (_check_degree(degree) + 1) // 2


def reference_basis(degree: int, t, deriv: int = 0) -> np.ndarray:
    """The paper's φ, ψ[, χ] on the reference line, eq. (11) before shifting.

    Returns an array (len(t), fields(degree)); zero for |t| > 1.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.zeros((t.size, fields(degree)))
    left = (t >= -1) & (t < 0)
    right = (t >= 0) & (t <= 1)
    shapes = _element_polynomials(degree)
    # t in [0, 1] is the left node of an element at s = t; t in [-1, 0) the right node at s = 1 + t
    for k in range(fields(degree)):
        out[right, k] = shapes[0][k].deriv(deriv)(t[right]) if deriv else shapes[0][k](t[right])
        out[left, k] = shapes[1][k].deriv(deriv)(1 + t[left]) if deriv else shapes[1][k](1 + t[left])
    return out


@lru_cache(maxsize=None)
def _element_polynomials(degree: int):
    """Element shape functions as polynomials in s: ``[side][field]``, side 0 = left node.

    They are the paper's formulas with |t| = s, t = s for the left node and |t| = 1 − s,
    t = s − 1 for the right node.
    """
    s = P([0.0, 1.0])
    one = P([1.0])
    if _check_degree(degree) == 3:
        def basis(t, a):   # a = |t|
            return [(one - a) ** 2 * (one + 2 * a), t * (one - a) ** 2]
    else:
        def basis(t, a):
            return [(one - a) ** 3 * (one + 3 * a + 6 * t * t),
                    t * (one - a) ** 3 * (one + 3 * a),
                    0.5 * t * t * (one - a) ** 3]
    return (tuple(basis(s, s)), tuple(basis(s - one, one - s)))


@lru_cache(maxsize=None)
def _coefficients(degree: int, deriv: int) -> np.ndarray:
    """Monomial coefficients of the deriv-th derivative of every shape function: (degree+1, 2, nf)."""
    polys = _element_polynomials(degree)
    nf = fields(degree)
    out = np.zeros((degree + 1, 2, nf))
    for side in range(2):
        for k in range(nf):
            c = polys[side][k].deriv(deriv).coef if deriv else polys[side][k].coef
            out[:c.size, side, k] = c
    out.setflags(write=False)
    return out


def local_basis(degree: int, s, deriv: int = 0) -> np.ndarray:
    """d^deriv/ds^deriv of the element shape functions at local points ``s`` ∈ [0, 1].

    Returns an array (len(s), 2, fields): ``[point, side, field]``. The shape function of
    field k (the k-th derivative nodal value) enters q_h multiplied by h^k, and a time
    derivative of order ν divides by h^ν.
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    coef = _coefficients(degree, deriv)
    return np.tensordot(np.vander(s, degree + 1, increasing=True), coef, axes=1)


def time_basis(degree: int, s, h: float, max_deriv: int = 2) -> np.ndarray:
    """Physical basis: B[point, ν, side, k] with q^(ν)(t) = Σ B · (k-th derivative nodal values).

    Includes the h^k scaling of eq. (12)–(13) and the 1/h^ν of the time derivative.
    """
    nf = fields(degree)
    scale_k = h ** np.arange(nf)
    return np.stack([local_basis(degree, s, nu) * scale_k / h**nu
                     for nu in range(max_deriv + 1)], axis=1)


class HermiteInterpolant:
    """The piecewise Hermite function (12) or (13) through given nodal data.

    Parameters
    ----------
    degree : {3, 5}
    t_nodes : array (N+1,)
        Increasing node times.
    nodal : array (fields, n, N+1)
        ``nodal[k]`` holds the k-th time derivative at the nodes.

    Calling it with ``(t, nu)`` returns d^ν/dt^ν at the times ``t``, shape (n, len(t)).
    """

    def __init__(self, degree: int, t_nodes, nodal):
        self.degree = _check_degree(degree)
        self.t_nodes = np.asarray(t_nodes, dtype=float)
        self.nodal = np.asarray(nodal, dtype=float)
        nf = fields(degree)
        if self.nodal.ndim != 3 or self.nodal.shape[0] != nf or \
                self.nodal.shape[2] != self.t_nodes.size:
            raise ValueError(f"nodal data must have shape ({nf}, n, {self.t_nodes.size}), "
                             f"got {self.nodal.shape}")

    @property
    def breakpoints(self) -> np.ndarray:
        return self.t_nodes

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        return self.derivatives(t, (nu,))[0]

    def derivatives(self, t, nus=(0, 1, 2)) -> np.ndarray:
        """d^ν/dt^ν at the times ``t`` for every ν in ``nus``, shape (len(nus), n, len(t)).

        Each ν is one sparse product of the nodal data with an evaluation operator that
        depends only on the node times and ``t`` and is cached by their content (the metrics
        ask for ν = 0, 1, 2 on the same quadrature grid after every solve of a sweep)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = self.nodal.shape[1]
        flat = self.flat_nodal()                                          # ((N+1) nf, n)
        out = np.empty((len(nus), n, t.size))
        key = (self.degree, self._nodes_digest(), _digest_of_times(t))
        for j, nu in enumerate(nus):
            W = _OPERATORS.get(key + (nu,), lambda nu=nu: _evaluation_operator(
                self.degree, self.t_nodes, t, nu))
            out[j] = (W @ flat).T
        return out

    def jet_with(self, other: "HermiteInterpolant", t) -> np.ndarray | None:
        """[q, q̇, q̈, u, u̇, ü] at ``t`` (shape (6n, len(t))) with ``self`` as q and ``other`` as u,
        in one sparse product, when both have the same degree and nodes; else None.

        The operator stacks ν = 0, 1, 2 and is cached like :meth:`derivatives`'s (the metrics
        of a sweep on one mesh build it once)."""
        if (type(other) is not HermiteInterpolant or other.degree != self.degree
                or other.nodal.shape[1] != self.nodal.shape[1]
                or other._nodes_digest() != self._nodes_digest()):
            return None
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n, P = self.nodal.shape[1], t.size
        key = (self.degree, self._nodes_digest(), _digest_of_times(t), "jet")
        W = _OPERATORS.get(key, lambda: _stacked_operator(self.degree, self.t_nodes, t))
        r = (W @ np.hstack([self.flat_nodal(), other.flat_nodal()])).reshape(3, P, 2 * n)
        return np.concatenate([r[:, :, :n].transpose(0, 2, 1).reshape(3 * n, P),
                               r[:, :, n:].transpose(0, 2, 1).reshape(3 * n, P)])

    def uniform_elements(self) -> int | None:
        """N when the nodes are T·(0, 1/N, …, 1) to rounding (T the last node), else None."""
        hit = self.__dict__.get("_uniform", False)
        if hit is False:
            tn, N = self.t_nodes, self.t_nodes.size - 1
            hit = self._uniform = (N if N >= 1 and tn[0] == 0.0 and float(np.max(np.abs(
                tn - tn[-1] * reference_nodes(N)))) <= 1e-12 * abs(tn[-1]) else None)
        return hit

    def shared_uniform_mesh(self, other) -> int | None:
        """N when ``other`` is a HermiteInterpolant of the same degree and shape on the same
        uniform mesh of N elements of [0, T] (see :meth:`uniform_elements`), else None."""
        N = self.uniform_elements()
        if (N is None or type(other) is not HermiteInterpolant or other.degree != self.degree
                or other.nodal.shape != self.nodal.shape or other.uniform_elements() != N
                or other.t_nodes[-1] != self.t_nodes[-1]):
            return None
        return N

    def reference_jet(self, other: "HermiteInterpolant", t_ref) -> np.ndarray | None:
        """:meth:`jet_with` at t = T t_ref on a uniform mesh, through the operator of the mesh
        of [0, 1] (cached per N and t_ref, so that a sweep in T builds it once): the k-th
        nodal derivative is scaled by T^k and the ν-th derivative of the result by T^-ν.
        None unless both interpolants are uniform on the same nodes."""
        r = self._on_reference_mesh(other, t_ref)
        if r is None:
            return None
        n, P, T = self.nodal.shape[1], r.shape[0] // 3, float(self.t_nodes[-1])
        r = r.reshape(3, P, 2 * n) * (T ** -np.arange(3.0))[:, None, None]
        return np.concatenate([r[:, :, :n].transpose(0, 2, 1).reshape(3 * n, P),
                               r[:, :, n:].transpose(0, 2, 1).reshape(3 * n, P)])

    def _on_reference_mesh(self, other, t_ref) -> np.ndarray | None:
        """[q | u] and their first two derivatives in the reference time s = t / T (rows
        ν-major: (3 P, 2n)) at s = t_ref, from the nodal derivatives scaled by T^k; None unless
        ``self`` and ``other`` share one uniform mesh."""
        N = self.shared_uniform_mesh(other)
        if N is None:
            return None
        T = float(self.t_nodes[-1])
        t_ref = np.atleast_1d(np.asarray(t_ref, dtype=float))
        tn = reference_nodes(N)
        key = (self.degree, "reference", N, _digest_of_times(t_ref), "jet")
        W = _OPERATORS.get(key, lambda: _stacked_operator(self.degree, tn, t_ref))
        scale = np.tile(T ** np.arange(fields(self.degree)), N + 1)[:, None]
        return W @ (np.hstack([self.flat_nodal(), other.flat_nodal()]) * scale)

    def _nodes_digest(self) -> str:
        d = self.__dict__.get("_tn_digest")
        if d is None:
            d = self._tn_digest = digest(self.t_nodes)
        return d

    def flat_nodal(self) -> np.ndarray:
        """The nodal values as one C-ordered array ((N + 1) fields, n), node-major (cached)."""
        flat = self.__dict__.get("_flat")
        if flat is None:
            flat = self._flat = np.ascontiguousarray(
                self.nodal.transpose(2, 0, 1).reshape(-1, self.nodal.shape[1]))
        return flat


_OPERATORS = cache("Hermite evaluation operators", maxsize=256)
_TIMES: dict[int, tuple] = {}


def _digest_of_times(t: np.ndarray) -> str:
    """digest(t), remembered for read-only arrays (the cached quadrature grids), which are kept
    alive by the memo itself so that their id cannot be reused."""
    if t.flags.writeable:
        return digest(t)
    hit = _TIMES.get(id(t))
    if hit is not None and hit[0] is t:
        return hit[1]
    if len(_TIMES) > 256:
        _TIMES.clear()
    d = digest(t)
    _TIMES[id(t)] = (t, d)
    return d


def _evaluation_operator(degree: int, tn: np.ndarray, t: np.ndarray, nu: int):
    """The CSR matrix W with d^ν q/dt^ν (t_p) = Σ W[p, node nf + k] · (k-th derivative at node)."""
    import scipy.sparse
    nf = fields(degree)
    e = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, tn.size - 2)
    h = tn[e + 1] - tn[e]
    s = (t - tn[e]) / h
    powers = np.vander(s, degree + 1, increasing=True)                   # (P, degree+1)
    shape = powers @ _coefficients(degree, nu).reshape(degree + 1, 2 * nf)
    scale = h[:, None] ** (np.arange(nf)[None, :] - nu)                  # (P, nf)
    vals = np.concatenate([shape[:, :nf] * scale, shape[:, nf:] * scale], axis=1)   # (P, 2 nf)
    cols = np.concatenate([e[:, None] * nf + np.arange(nf), (e[:, None] + 1) * nf
                           + np.arange(nf)], axis=1)
    rows = np.repeat(np.arange(t.size), 2 * nf)
    W = scipy.sparse.csr_matrix((vals.ravel(), (rows, cols.ravel())),
                                shape=(t.size, tn.size * nf))
    W.sum_duplicates()
    return W


@lru_cache(maxsize=64)
def reference_nodes(N: int) -> np.ndarray:
    """(0, 1/N, …, 1), read-only (the mesh of [0, 1] of uniform interpolants)."""
    tn = np.linspace(0.0, 1.0, N + 1)
    tn.setflags(write=False)
    return tn


def _stacked_operator(degree: int, tn: np.ndarray, t: np.ndarray):
    import scipy.sparse
    return scipy.sparse.vstack([_evaluation_operator(degree, tn, t, nu) for nu in range(3)],
                               format="csr")


def hfe_norm(fun, t_breaks, degree: int, h: float, points: int = 8) -> float:
    """The paper's ‖e‖₃ (cubic) or ‖e‖₅ (quintic) of Section III-B.

    ‖e‖₃² = ∫ (e² + h² ė²) dt,  ‖e‖₅² = ∫ (e² + h² ė² + h⁴ ë²) dt, summed over the components.
    ``fun(t, nu)`` returns the ν-th derivative of e, shape (n, len(t)); the integral is taken by
    Gauss–Legendre quadrature with ``points`` nodes on every interval of ``t_breaks``.
    """
    t, w = gauss_points(t_breaks, points)
    total = 0.0
    for nu in range(fields(degree)):
        total += h ** (2 * nu) * float(np.sum(w * np.sum(fun(t, nu) ** 2, axis=0)))
    return float(np.sqrt(total))


@lru_cache(maxsize=None)
def _leggauss(points: int):
    x, w = np.polynomial.legendre.leggauss(points)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def gauss_points(t_breaks, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights with ``points`` nodes on each interval of ``t_breaks``."""
    tb = np.asarray(t_breaks, dtype=float)
    x, w = _leggauss(points)
    a, b = tb[:-1, None], tb[1:, None]
    t = 0.5 * (a + b) + 0.5 * (b - a) * x[None, :]
    ww = 0.5 * (b - a) * w[None, :]
    return t.ravel(), ww.ravel()
