"""The fixed linear structure of a Hermite finite-element transcription (CHFE, QHFE).

Everything here depends on the model's size n, the number of elements N and the degree, never
on h = T/N or on the boundary values: with the scaled unknowns x̃ = (a, h b[, h² c], x, h y[,
h² z]) of eq. (12)–(13) the element basis is h-independent, and the time scaling of a jet
entry or a Jacobian column of derivative order ν is the diagonal factor h^-ν, applied by the
per-solve workspace (:mod:`ocp_toolbox.backends.hfe_workspace`). One structure therefore serves
every T of a sweep, and it is immutable, so one structure serves concurrent solves.

The operators, all sparse and built once:

* ``jet_op`` — x̃ ↦ z̃, the jets (q, q̇, q̈, u, u̇, ü) at the P collocation points before the
  h^-ν scaling;
* ``band_op`` — the point-Jacobian nonzeros (after their h^-ν column scaling) ↦ the LAPACK band
  storage of the Newton matrix (and ``csc`` for SuperLU);
* ``gram`` — the Gram matrix of the stopping norm ‖Δq‖₃ or ‖Δq‖₅ (Section III-B) on the free
  unknowns, by 6-point Gauss quadrature per element.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from .. import hermite


def _csr(rows, cols, vals, shape) -> scipy.sparse.csr_matrix:
    """The CSR matrix of the triplets, broadcast to one shape, duplicates summed."""
    rows, cols, vals = np.broadcast_arrays(rows, cols, np.asarray(vals, dtype=float))
    A = scipy.sparse.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=shape)
    A.sum_duplicates()
    return A


@dataclass(frozen=True)
class HFEStructure:
    """The h-independent index sets and operators of one transcription (see the module
    docstring). Built by :func:`build_structure`; never written to after."""

    n: int
    N: int
    degree: int
    nf: int                  # fields per variable (2 cubic, 3 quintic)
    uf: int                  # control fields (0 for an initial-value problem)
    F: int                   # fields per node
    m: int                   # residual rows per point
    P: int                   # collocation points
    elem: np.ndarray         # element of every point
    s: np.ndarray            # local coordinate of every point
    n_dofs: int
    n_free: int
    fixed: np.ndarray        # (N + 1, F, n) bool
    free_idx: np.ndarray
    fixed_idx: np.ndarray
    field_power: np.ndarray  # h-power of every field (x̃ = X h^k)
    jet_nu: np.ndarray       # ν of every jet entry (6n)
    j_nu: np.ndarray         # ν of the jet entry of every point-Jacobian nonzero (nnz)
    nnz: int
    jet_op: scipy.sparse.csr_matrix
    band_op: scipy.sparse.csr_matrix
    kl: int
    ku: int
    ldab: int
    gram: scipy.sparse.csr_matrix
    #: (points, J_b): the jet at the points next to the boundary as a linear map of the fixed
    #: unknowns, dense (points, 6n, fixed), unscaled (the linearized start's right-hand sides)
    boundary_jet: tuple

    def dof(self, node, field, comp):
        return (node * self.F + field) * self.n + comp

    @functools.cached_property
    def csc_map(self) -> tuple:
        """(operator, indices, indptr) of the SuperLU assembly (``linear_solver = "splu"``),
        built on first use from ``band_op``: a band position (kl + ku + r − c) + c · ldab
        orders the entries (r, c) by column, then row, which is the CSC order, so the band
        operator's nonempty rows, in order, are the CSC data."""
        op = self.band_op
        b = np.nonzero(np.diff(op.indptr))[0]                  # the matrix's nonzeros
        c = b // self.ldab
        r = b % self.ldab - (self.kl + self.ku) + c
        indptr = np.r_[0, np.cumsum(np.bincount(c, minlength=self.n_free))]
        return op[b], r.astype(np.int32), indptr.astype(np.int32)


def collocation_points(degree: int, N: int, closure: str) -> tuple[np.ndarray, np.ndarray]:
    """(element, local s) of every collocation point: 2 (CHFE) or 3 (QHFE) Gauss–Legendre points
    per element, QHFE closed by the point t = 0 (``"start"``) or t = T (``"end"``)."""
    gauss = 0.5 * (np.polynomial.legendre.leggauss(2 if degree == 3 else 3)[0] + 1.0)
    elem = np.repeat(np.arange(N), gauss.size)
    s = np.tile(gauss, N)
    if degree == 5:
        if closure == "start":
            elem, s = np.r_[0, elem], np.r_[0.0, s]
        else:
            elem, s = np.r_[elem, N - 1], np.r_[s, 1.0]
    return elem, s


def build_structure(n: int, N: int, degree: int, is_ivp: bool, jac_sparsity,
                    closure: str = "start") -> HFEStructure:
    """The structure for n joints, N elements and ``degree``; ``jac_sparsity`` is the
    (rows, cols) triplet of the point Jacobian ∂r/∂z."""
    nf = hermite.fields(degree)
    uf = 0 if is_ivp else nf
    F, m = nf + uf, (n if is_ivp else 2 * n)
    elem, s = collocation_points(degree, N, closure)
    P = elem.size
    s_unique, g = np.unique(s, return_inverse=True)
    # the basis at the distinct local points; point p's is b_unique[g[p]]
    b_unique = np.stack([hermite.local_basis(degree, s_unique, nu) for nu in range(3)], axis=1)
    n_dofs = (N + 1) * F * n
    fixed = np.zeros((N + 1, F, n), dtype=bool)
    fixed[0, :2] = True
    if not is_ivp:
        fixed[N, :2] = True
    fixed.setflags(write=False)
    free_idx = np.nonzero(~fixed.ravel())[0]
    nfree = free_idx.size
    if P * m != nfree:   # pragma: no cover - guaranteed by the choice of points
        raise AssertionError(f"collocation system not square: {P * m} x {nfree}")
    col_to_free = np.full(n_dofs, -1)
    col_to_free[free_idx] = np.arange(nfree)

    def dof(node, field, comp):
        return (node * F + field) * n + comp

    # The operators' triplets over (point, local pattern): an index is the point's offset plus
    # a small pattern (dof(node, field, comp) = node F n + field n + comp), a value the
    # pattern's values at the point's local coordinate (b_unique[g]): few passes over the
    # large arrays, no full index grids.
    # jet operator x̃ -> z̃ (P, 6n); indices [p, qu, ν, side, k, i]
    qu, nu, side, k, i = np.meshgrid(np.arange(2 if uf else 1), np.arange(3), np.arange(2),
                                     np.arange(nf), np.arange(n), indexing="ij", sparse=True)
    p_ = np.arange(P).reshape(-1, 1, 1, 1, 1, 1)
    jet_op = _csr(p_ * 6 * n + (qu * 3 * n + nu * n + i),
                  elem[p_] * F * n + ((side * F + qu * nf + k) * n + i),
                  b_unique[:, nu, side, k][g], (P * 6 * n, n_dofs))
    jr, jc = (np.asarray(a) for a in jac_sparsity)
    keep = jc < 3 * n if is_ivp else np.ones(jr.size, dtype=bool)   # u is not free in an IVP
    nnz = jr.size
    j_qu, j_nu, j_i = jc // (3 * n), (jc // n) % 3, jc % n
    # assembly operator: Jacobian nonzeros (scaled by h^-ν) -> band storage of the matrix
    jj, ss, kk = np.meshgrid(np.nonzero(keep)[0], np.arange(2), np.arange(nf), indexing="ij",
                             sparse=True)
    pp = np.arange(P).reshape(-1, 1, 1, 1)
    cols = col_to_free[elem[pp] * F * n + ((ss * F + j_qu[jj] * nf + kk) * n + j_i[jj])]
    ok = cols >= 0
    cols = cols[ok]
    rows = np.broadcast_to(pp * m + jr[jj], ok.shape)[ok]
    vals = b_unique[:, j_nu[jj], ss, kk][g][ok]
    src = np.broadcast_to(pp * nnz + jj, ok.shape)[ok]
    kl, ku = int(np.max(rows - cols)), int(np.max(cols - rows))
    ldab = 2 * kl + ku + 1
    band_op = _csr((kl + ku + rows - cols) + cols * ldab, src, vals, (ldab * nfree, P * nnz))
    # stopping norm: d^ν/ds^ν Δq at 6 Gauss points per element, ν < nf; G = Bᵀ W B is banded
    xq, wq = np.polynomial.legendre.leggauss(6)
    bq = np.stack([hermite.local_basis(degree, 0.5 * (xq + 1), nu) for nu in range(nf)], axis=1)
    e_, g_, nu_, s_, k_, i_ = np.meshgrid(np.arange(N), np.arange(6), np.arange(nf),
                                          np.arange(2), np.arange(nf), np.arange(n), indexing="ij",
                                          sparse=True)
    norm_op = _csr(((e_ * 6 + g_) * nf + nu_) * n + i_, dof(e_ + s_, k_, i_), bq[g_, nu_, s_, k_],
                   (N * 6 * nf * n, n_dofs))[:, free_idx]
    norm_w = np.repeat(np.tile(0.5 * wq, N), nf * n)
    gram = (norm_op.T @ scipy.sparse.diags(norm_w) @ norm_op).tocsr()
    gram.sum_duplicates()
    fixed_idx = np.nonzero(fixed.ravel())[0]
    jz = jet_op[:, fixed_idx].tocoo()
    pts, inv = np.unique(jz.row // (6 * n), return_inverse=True)
    jz_b = np.zeros((pts.size, 6 * n, fixed_idx.size))
    np.add.at(jz_b, (inv, jz.row % (6 * n), jz.col), jz.data)
    for a in (elem, s, free_idx, fixed_idx, pts, jz_b):
        a.setflags(write=False)
    return HFEStructure(
        n=n, N=N, degree=degree, nf=nf, uf=uf, F=F, m=m, P=P, elem=elem, s=s, n_dofs=n_dofs,
        n_free=nfree, fixed=fixed, free_idx=free_idx,
        fixed_idx=fixed_idx, field_power=np.r_[np.arange(nf), np.arange(uf)],
        jet_nu=np.tile(np.repeat(np.arange(3), n), 2), j_nu=j_nu, nnz=nnz, jet_op=jet_op,
        band_op=band_op, kl=kl, ku=ku, ldab=ldab, gram=gram,
        boundary_jet=(pts, jz_b))
