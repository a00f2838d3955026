"""The stage structure of the direct transcriptions, and the NLP derivatives assembled from it.

A direct transcription is a sum of identical *stages* (one per interval) plus a few linear rows:

    minimize   Σ_k c(z_k, s)
    subject to g(z_k, s) = 0 (rows R_k),   E w − b(p) = 0 (the linear rows),

where the stage vector z_k gathers the entries of a = [w; p] (decision vector, parameters) that
interval k touches (its own unknowns and its neighbours' shared nodes, or a boundary value from
p) and s are stage constants computed from p (h = T/N). :class:`StagedNLP` holds the stage
function, the index map z_k = a[Z[:, k]] and the rows R_k, and builds from them the functions
IPOPT needs, each the map of one small function of one stage (CasADi ``Function.map``) followed
by a constant sparse scatter:

* ``nlp`` (f, g), for ``nlpsol`` itself;
* ``grad_f`` = (f, ∇f), ``jac_g`` = (g, ∂g/∂w) and ``hess_lag`` = triu(σ∇²f + Σ λ_i ∇²g_i),
  passed to CasADi's IPOPT interface as its ``grad_f``, ``jac_g`` and ``hess_lag`` options.

Why (measured: ``python studies/ipopt_tuning.py``, :mod:`ocp_toolbox.backends._ipopt`,
"Tuning"): CasADi's automatic NLP derivatives of the mapped MX graph cost most of a solve
(graph colouring over the whole NLP, one sweep of the MX virtual machine per colour), and
``expand = True`` trades that for a creation time that grows superlinearly with N (SX sparsity
propagation over the whole expanded graph: seconds for collocation at N = 1000). The stage
derivatives are SX functions of a few dozen variables, exact (AD of the same expressions),
independent of N, and their global sparsity follows from the index map without any
propagation. The same functions give the second-order test its ∇²L and ∂g/∂w
(:mod:`ocp_toolbox.backends.nlp_second_order`).

References
    J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006, Sec. 7.4
    (partially separable functions, element Hessians); A. Griewank, A. Walther, *Evaluating
    Derivatives*, 2nd ed., SIAM 2008, ch. 11 (exploiting structure); J. A. E. Andersson et al.,
    "CasADi," Math. Prog. Comp. 11, 2019.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.sparse as sps


@dataclass(frozen=True)
class StageFunctions:
    """The SX functions of one stage: ``value`` (z, s) -> (g_k, c_k) and its derivatives
    ``grad`` (z, s) -> ∇_z c, ``jac`` (z, s) -> ∂g_k/∂z and ``hess`` (z, s, λ_k, σ) ->
    ∇²_zz (σ c + λ_kᵀ g_k) (symmetric, sparse)."""

    value: ca.Function
    grad: ca.Function
    jac: ca.Function
    hess: ca.Function

    @classmethod
    def of(cls, name: str, z: ca.SX, s: ca.SX, g: ca.SX, c: ca.SX) -> "StageFunctions":
        lam = ca.SX.sym("lam", g.numel())
        sigma = ca.SX.sym("sigma")
        lagrangian = sigma * c + ca.dot(lam, g)
        return cls(ca.Function(f"{name}_value", [z, s], [g, c]),
                   ca.Function(f"{name}_grad", [z, s], [ca.densify(ca.gradient(c, z))]),
                   ca.Function(f"{name}_jac", [z, s], [ca.jacobian(g, z)]),
                   ca.Function(f"{name}_hess", [z, s, lam, sigma],
                               [ca.hessian(lagrangian, z)[0]]))

    def bundle(self) -> list[ca.Function]:
        return [self.value, self.grad, self.jac, self.hess]


def _scatter(rows: np.ndarray, cols: np.ndarray, valid: np.ndarray, shape: tuple[int, int],
             extra: tuple[np.ndarray, np.ndarray] | None = None):
    """The global sparsity and the 0/1 matrix S with nz_global = S @ [vec(local nz); extra].

    ``rows``/``cols`` (nnz_local, N) are the global positions of every local nonzero of every
    stage, ``valid`` which of them are kept; ``extra`` = (rows, cols) of constant entries
    appended after the stage entries. Entries falling on one global position are summed."""
    nnz_local, N = rows.shape
    src = np.arange(nnz_local * N).reshape(N, nnz_local).T          # vec() is column-major
    r, c, sources = rows[valid], cols[valid], src[valid]
    if extra is not None:
        r = np.concatenate([r, extra[0]])
        c = np.concatenate([c, extra[1]])
        sources = np.concatenate([sources, nnz_local * N + np.arange(extra[0].size)])
    key = c.astype(np.int64) * shape[0] + r                         # column-major order
    unique, position = np.unique(key, return_inverse=True)
    sp = ca.Sparsity.triplet(shape[0], shape[1], (unique % shape[0]).tolist(),
                             (unique // shape[0]).tolist())
    n_src = nnz_local * N + (0 if extra is None else extra[0].size)
    S = sps.csc_matrix((np.ones(position.size), (position, sources)),
                       shape=(unique.size, n_src))
    return sp, _dm(S)


def _nonzeros(M: ca.MX) -> ca.MX:
    """The nonzeros of M as a dense column (a mapped output: stage after stage)."""
    return ca.sparsity_cast(M, ca.Sparsity.dense(M.nnz(), 1))


def _dm(S: sps.spmatrix) -> ca.DM:
    S = sps.csc_matrix(S)
    S.sort_indices()
    return ca.DM(ca.Sparsity(S.shape[0], S.shape[1], S.indptr.tolist(), S.indices.tolist()),
                 S.data)


class StagedNLP:
    """The NLP of a direct transcription from its stage structure (see the module docstring).

    Parameters
    ----------
    stage : StageFunctions
    Z : int array (nz, N)
        Index of every stage entry into a = [w; p] (entries >= nw are parameters).
    R : int array (ng_stage, N)
        The global constraint row of every stage row.
    s : MX (ns, 1) or (ns, N)
        The stage constants as expressions of the parameter symbol ``p``.
    w, p : MX symbols of the decision vector and the parameters.
    linear : (E, b, rows) or None
        Linear rows E w − b(p) = 0 (E a scipy sparse matrix, b an MX of p) at global ``rows``.
    """

    def __init__(self, stage: StageFunctions, Z, R, s, w, p, linear=None,
                 compiled: dict | None = None, scatters: dict | None = None):
        self.stage = stage
        self._args = (stage, Z, R, s, w, p, linear)
        self.compiled = compiled is not None
        # the global sparsities and scatter matrices depend on the structure alone: shared
        # with the compiled version (:meth:`with_functions`)
        self._scatters = {} if scatters is None else scatters
        funs = {f.name(): f for f in stage.bundle()} | (compiled or {})
        value, grad, jac, hess = (funs[f.name()] for f in stage.bundle())
        self.Z, self.R = np.asarray(Z), np.asarray(R)
        self.nz, self.N = self.Z.shape
        self.nw, self.ns = w.numel(), stage.value.size1_in(1)
        n_stage_rows = self.R.size
        E, b, lin_rows = linear if linear is not None else (
            sps.csr_matrix((0, self.nw)), ca.MX(0, 1), np.zeros(0, int))
        E = sps.coo_matrix(E)
        self.ng = n_stage_rows + E.shape[0]
        a = ca.vertcat(w, p)
        Zm = ca.reshape(a[self.Z.T.ravel().tolist()], self.nz, self.N)    # column k = z_k
        self.inputs = (w, p)
        # g and f: stage rows and linear rows, placed at their global rows
        G, C = value.map(self.N)(Zm, s)
        order = np.empty(self.ng, dtype=int)
        order[np.concatenate([self.R.T.ravel(), np.asarray(lin_rows, int)])] = np.arange(self.ng)
        g_all = ca.vertcat(ca.vec(G), ca.mtimes(_dm(E), w) - b) if E.shape[0] else ca.vec(G)
        self.f, self.g = ca.sum2(C), g_all[order.tolist()]
        # ∇f: local gradients summed into w
        valid = self.Z < self.nw
        rows = self.Z
        sp, S = self._scatter("grad", rows, np.zeros_like(rows), valid, (self.nw, 1))
        grad_nz = ca.mtimes(S, ca.vec(grad.map(self.N)(Zm, s)))
        self.grad = ca.densify(ca.sparsity_cast(grad_nz, sp))
        # ∂g/∂w: local Jacobians placed at (R_k, Z_k), the linear rows' constant entries
        lsp = stage.jac.sparsity_out(0)
        lr, lc = (np.asarray(v) for v in lsp.get_triplet())
        jrows, jcols = self.R[lr, :], self.Z[lc, :]
        extra = (np.asarray(lin_rows, int)[E.row], E.col)
        self.jac_sp, S = self._scatter("jac", jrows, jcols, jcols < self.nw,
                                       (self.ng, self.nw), extra)
        jnz = ca.vertcat(_nonzeros(jac.map(self.N)(Zm, s)), ca.DM(E.data))
        self.jac = ca.sparsity_cast(ca.mtimes(S, jnz), self.jac_sp)
        # triu(∇²L): local Hessians summed at (Z_k, Z_k), upper triangle only
        lam_g, sigma = ca.MX.sym("lam_g", self.ng), ca.MX.sym("lam_f")
        Lam = ca.reshape(lam_g[self.R.T.ravel().tolist()], self.R.shape[0], self.N)
        hsp = stage.hess.sparsity_out(0)
        hr, hc = (np.asarray(v) for v in hsp.get_triplet())
        hrows, hcols = self.Z[hr, :], self.Z[hc, :]
        keep = (hrows < self.nw) & (hcols < self.nw) & (hrows <= hcols)
        self.hess_sp, S = self._scatter("hess", hrows, hcols, keep, (self.nw, self.nw))
        hnz = ca.mtimes(S, _nonzeros(hess.map(self.N)(Zm, s, Lam, sigma)))
        self.hess = ca.sparsity_cast(hnz, self.hess_sp)
        self.lam_g, self.sigma = lam_g, sigma

    def _scatter(self, name: str, *args):
        if name not in self._scatters:
            self._scatters[name] = _scatter(*args)
        return self._scatters[name]

    def with_functions(self, compiled: dict) -> "StagedNLP":
        """The same NLP evaluated by ``compiled`` (name -> function: compiled equivalents of
        some or all of the stage functions, from :class:`ocp_toolbox.codegen.Bundle`)."""
        return StagedNLP(*self._args, compiled=compiled, scatters=self._scatters)

    # -- what IPOPT is given ----------------------------------------------------------------------
    def nlp(self) -> dict:
        w, p = self.inputs
        return {"x": w, "p": p, "f": self.f, "g": self.g}

    @cached_property
    def functions(self) -> dict:
        """The NLP's functions of (x, p): ``grad_f`` -> (f, ∇f), ``jac_g`` -> (g, ∂g/∂w) and
        ``hess_lag`` (x, p, σ, λ) -> triu(σ∇²f + Σ λ_i ∇²g_i), under CasADi's IPOPT option
        names (they replace its automatic NLP derivatives)."""
        w, p = self.inputs
        return {"grad_f": ca.Function("nlp_grad_f", [w, p], [self.f, self.grad],
                                      ["x", "p"], ["f", "grad_f_x"]),
                "jac_g": ca.Function("nlp_jac_g", [w, p], [self.g, self.jac],
                                     ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("nlp_hess_l", [w, p, self.sigma, self.lam_g],
                                        [self.hess], ["x", "p", "lam_f", "lam_g"],
                                        ["triu_hess_gamma_x_x"])}
