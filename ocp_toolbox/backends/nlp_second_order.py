"""The second-order test of a direct backend's solution: is the NLP's KKT point a local minimum?

At a KKT point w* of min f(w) s.t. c(w) (equalities, bounds) with IPOPT's multipliers
(``lam_g``, ``lam_x``), let A be the Jacobian of the active constraints (the equalities, the
torque bounds at their bound) and H = ∇²L the Hessian of the Lagrangian L = f + λᵀg. The point
is a strict local minimum if ZᵀHZ is positive definite for a basis Z of the null space of A
(second-order sufficient condition), and not a minimum if ZᵀHZ has a negative eigenvalue on the
null space of *all* the active constraints (the necessary condition fails), A having full rank
(Nocedal & Wright 2006, Thms. 12.5, 12.6).

Method: the inertia of the KKT matrix
    With A (m × n) of full row rank, K = [[H, Aᵀ], [A, 0]] has In(K) = In(ZᵀHZ) + (m, m, 0)
    (Gould 1985; Sylvester's law of inertia), so ZᵀHZ ≻ 0 exactly when K has n positive and
    m negative eigenvalues. Z is never formed: K is factorized by a block LDLᵀ in the order of
    the time intervals. The transcriptions are sums of stages (one per interval,
    :mod:`ocp_toolbox.backends.nlp_structure`); ordering every unknown by the first stage that
    uses it and every constraint by its stage makes K block tridiagonal, with blocks of a few
    dozen rows. The block recursion S_0 = D_0, S_k = D_k − C_k S_{k−1}⁻¹ C_kᵀ is a discrete
    Riccati recursion, and Haynsworth's inertia additivity gives In(K) = Σ_k In(S_k), each from
    the eigenvalues of one small dense S_k (so that near-zero pivots are seen, not hidden).
    The cost is linear in N: about N eigen-decompositions of 40 × 40 matrices.

    Rounding. The recursion eliminates in time order, without pivoting across blocks, so a
    small pivot's sign is only as good as the rounding of the Schur complements before it.
    Two guards:

    * where no bound is active, K is first equilibrated (Ruiz's symmetric scaling, D K D with
      every row's largest entry about 1: a congruence, so the inertia is unchanged). Unscaled,
      the pivots of unknowns in small units are tiny only through those units: direct
      shooting's control derivatives u'_k = T u̇ on ur5_arm3 at T = 12-20 s, where the
      smallest pivot falls with N, to 8e-13 of the largest entry at T = 20 s, N = 558, and one
      loses its sign there (the parity check below catches it); equilibrated, the smallest
      pivots of those cases are 3e-7 to 2e-9. With active bounds, the unscaled matrix is kept:
      equilibration scales the bounds' rows up, and on two_link with its torque bound the
      genuine pivots of direct shooting, where many bounds are active, fall to 1e-14 .. 4e-12,
      among the zeros of dependent active rows (up to 5e-15); unscaled, the zeros stay below
      3e-15 and the genuine pivots above 2e-9. ``python studies/kkt_scaling.py`` measures both
      (``results/kkt_scaling/table.md``);
    * where the recursion finds no zero pivot, the parity of its count of negative pivots is
      checked against sign(det K) from SuperLU's pivoted LU (backward stable: it sees K, not
      the elimination order). A mismatch means a sign was lost, and the verdict is unknown.

    When the inertia shows negative curvature, the directions of it are computed (shift-invert
    Lanczos, ARPACK, on the (1, 1) block of K⁻¹ = Z(ZᵀHZ)⁻¹Zᵀ, one sparse LU of K) and the
    most negative curvature dᵀHd/dᵀd (in the Euclidean metric of the NLP's unknowns) is
    reported with the time span that carries 90 % of |d|².

    Active rows that depend on others (a torque saturated along an arc: more active samples
    of one interval's cubic than it has coefficients) are reduced to an independent subset,
    interval by interval (QR with column pivoting). They are linear, so their multipliers,
    which are then not unique, do not enter ∇²L, and the null space is unchanged.

Verdicts
    ``local-minimum``: In(K) = (n, m, 0) with every pivot block well conditioned, where the
    weakly active bounds (at the bound with a multiplier below :data:`MULTIPLIER_TOL`) are left
    free (the sufficient condition on the larger space). ``not-a-minimum``: negative curvature
    on the null space of all active constraints, weakly active ones included (a necessary
    condition fails). ``unknown``: the two disagree (weakly active bounds), a pivot block is
    near-singular (relative eigenvalue below :data:`SINGULAR_TOL`: degenerate or rank-deficient
    constraints), fewer negative eigenvalues than constraints (rank-deficient A), the parity
    check fails, or the NLP has more than :data:`MAX_UNKNOWNS` unknowns.

References
    N. I. M. Gould, "On practical conditions for the existence and uniqueness of solutions to
    the general equality quadratic programming problem," Math. Prog. 32, 1985; E. V.
    Haynsworth, "Determination of the inertia of a partitioned Hermitian matrix," Linear Algebra
    Appl. 1, 1968; J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006,
    Sec. 12.5 and 16.2; D. H. Jacobson, D. Q. Mayne, *Differential Dynamic Programming*,
    Elsevier 1970 (the Riccati recursion and conjugate points of discrete problems); D. Ruiz,
    "A scaling algorithm to equilibrate both rows and columns norms in matrices," Rutherford
    Appleton Laboratory report RAL-TR-2001-034, 2001.
"""
from __future__ import annotations

import contextvars
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import scipy.linalg
import scipy.sparse as sps
import scipy.sparse.csgraph
import scipy.sparse.linalg as spla

from ..solution import Certificate

#: a bound or inequality counts as strongly active when its multiplier exceeds this, relative
#: to the largest multiplier (IPOPT leaves inactive ones at about mu / slack, below 1e-9)
MULTIPLIER_TOL = 1e-6
#: a bound is at its limit within this relative distance (IPOPT's bound_relax_factor is 1e-8)
ACTIVE_TOL = 1e-6
#: a pivot block's eigenvalue below this, relative to the largest entry of K (equilibrated
#: where no bound is active), is a zero (``results/kkt_scaling/table.md``: the zeros of
#: dependent active rows below 3e-15 unscaled; the smallest genuine pivots 2e-9 unscaled with
#: active bounds, 9e-11 equilibrated without, ur5_arm3 collocation at T = 10 s, N = 100)
SINGULAR_TOL = 1e-14
#: sweeps of the equilibration of the KKT matrix (:func:`equilibrated`); Ruiz's iteration
#: brings every row's largest entry to within a few per cent of 1 in a handful
EQUILIBRATION_SWEEPS = 8
#: when the KKT matrix is equilibrated: "auto" (where no bound is active, module docstring,
#: "Rounding"), "always" or "never"; set for a block of code by :func:`equilibration`
#: (``python studies/kkt_scaling.py`` compares the two), per thread and task
EQUILIBRATIONS = ("auto", "always", "never")
_EQUILIBRATE: contextvars.ContextVar[str] = contextvars.ContextVar("ocp_toolbox_equilibrate",
                                                                   default="auto")
#: the largest NLP tested (collocation at N = 1000 on two_link has 22 000 unknowns)
MAX_UNKNOWNS = 400_000
#: ARPACK restarts allowed to the search of a negative-curvature direction
MAX_RESTARTS = 200


@contextmanager
def equilibration(mode: str) -> Iterator[None]:
    """Within this context (in this thread or task), the certificates equilibrate the KKT
    matrix per ``mode``, one of :data:`EQUILIBRATIONS` (a study's comparison; the toolbox
    always runs with "auto")."""
    if mode not in EQUILIBRATIONS:
        raise ValueError(f"expected one of {EQUILIBRATIONS}, got {mode!r}")
    token = _EQUILIBRATE.set(mode)
    try:
        yield
    finally:
        _EQUILIBRATE.reset(token)


def certify(backend, problem, x, lam_g, lam_x, bounds) -> Certificate:
    """The minimality :class:`Certificate` of the KKT point ``x`` of ``backend``'s NLP (an
    :class:`~ocp_toolbox.backends._ipopt.IpoptBackend`) with multipliers ``lam_g``, ``lam_x``
    and ``bounds`` = (lbx, ubx, lbg, ubg)."""
    nlp = backend.current_nlp()
    if nlp.nw > MAX_UNKNOWNS:
        return Certificate("unknown", f"not tested: {nlp.nw} unknowns > {MAX_UNKNOWNS}",
                           {"unknowns": nlp.nw})
    p = backend.parameter_values(problem)
    H, A, g = hessian_and_jacobian(nlp, p, x, lam_g)
    lbx, ubx, lbg, ubg = (np.asarray(b, float) for b in bounds)
    strong, weak = active_sets(x, lam_x, lbx, ubx, g, lam_g, lbg, ubg)
    t_break = np.linspace(0.0, problem.T, nlp.N + 1)
    wide = inertia_test(nlp, H, A, strong, t_break)          # weakly active bounds left free
    if wide["verdict"] == "local-minimum" or not weak["any"]:
        return _certificate(wide, nlp, H, A, strong, t_break, weak=False)
    narrow = inertia_test(nlp, H, A, _union(strong, weak), t_break)
    if narrow["verdict"] == "not-a-minimum":
        return _certificate(narrow, nlp, H, A, _union(strong, weak), t_break, weak=True)
    return Certificate("unknown", f"weakly active bounds ({weak['count']}): positive curvature "
                       "with them held, not with them free (" + wide["detail"] + ")",
                       {"weakly_active": weak["count"]})


def hessian_and_jacobian(nlp, p, x, lam_g):
    """∇²L (symmetric, scipy CSC) with σ = 1, the constraint Jacobian (CSR) and g at (x, λ)."""
    Hu = _csc(nlp.functions["hess_lag"](x, p, 1.0, lam_g))
    H = Hu + sps.triu(Hu, 1).T
    g, J = nlp.functions["jac_g"](x, p)
    return H.tocsc(), _csc(J).tocsr(), np.asarray(g, float).ravel()


def _csc(dm) -> sps.csc_matrix:
    sp = dm.sparsity()
    return sps.csc_matrix((np.asarray(dm.nonzeros(), float), sp.row(), sp.colind()),
                          shape=(sp.size1(), sp.size2()))


def active_sets(x, lam_x, lbx, ubx, g, lam_g, lbg, ubg) -> tuple[dict, dict]:
    """(strong, weak): the fixed variables and the active rows. ``strong`` has every equality
    row and the bounds with a significant multiplier; ``weak`` the bounds at their limit with a
    negligible one."""
    lam_x, lam_g = np.asarray(lam_x, float).ravel(), np.asarray(lam_g, float).ravel()
    scale = max(1.0, float(np.max(np.abs(np.r_[lam_g, lam_x]))) if lam_g.size else 1.0)
    equal = lbg == ubg

    def at_bound(v, lo, hi):
        tol = ACTIVE_TOL * (1 + np.abs(np.where(np.isfinite(lo), lo, 0)))
        tol_hi = ACTIVE_TOL * (1 + np.abs(np.where(np.isfinite(hi), hi, 0)))
        return (v - lo <= tol) | (hi - v <= tol_hi)

    big_x, big_g = np.abs(lam_x) > MULTIPLIER_TOL * scale, np.abs(lam_g) > MULTIPLIER_TOL * scale
    bx, bg = at_bound(x, lbx, ubx), at_bound(g, lbg, ubg) & ~equal
    free_bound = lbx < ubx                     # not a boundary value fixed by its bounds
    strong = {"vars": bx & big_x, "rows": equal | (bg & big_g),
              "bounds": int(np.sum(bx & big_x & free_bound) + np.sum(bg & big_g))}
    weak = {"vars": bx & ~big_x, "rows": bg & ~big_g,
            "bounds": int(np.sum(bx & ~big_x & free_bound) + np.sum(bg & ~big_g))}
    weak["count"] = int(weak["vars"].sum() + weak["rows"].sum())
    weak["any"] = weak["count"] > 0
    return strong, weak


def _union(a: dict, b: dict) -> dict:
    return {"vars": a["vars"] | b["vars"], "rows": a["rows"] | b["rows"],
            "bounds": a["bounds"] + b["bounds"]}


def owners(nlp) -> np.ndarray:
    """The block (interval) of every unknown: the first stage that uses it."""
    owner = np.full(nlp.nw, nlp.N - 1, dtype=int)
    for k in range(nlp.N - 1, -1, -1):          # the first stage wins
        z = nlp.Z[:, k]
        owner[z[z < nlp.nw]] = k
    return owner


def inertia_test(nlp, H, A, active: dict, t_break) -> dict:
    """The inertia of the KKT matrix of the free unknowns and the active rows, by the block
    recursion (see the module docstring): a verdict, a detail and the counts."""
    owner_w = owners(nlp)
    owner_g = np.full(nlp.ng, -1, dtype=int)
    for k in range(nlp.N):
        owner_g[nlp.R[:, k]] = k
    fw, rows = np.flatnonzero(~active["vars"]), np.flatnonzero(active["rows"])
    Af = A[rows][:, fw].tocsr()
    owner_g = owner_g[rows]
    for i in np.flatnonzero(owner_g < 0):         # a linear row: the block of its last unknown
        cols = Af.indices[Af.indptr[i]:Af.indptr[i + 1]]
        owner_g[i] = int(owner_w[fw][cols].max()) if cols.size else 0
    keep = independent_rows(Af, owner_g)
    dropped = rows.size - keep.size
    Af, owner_g, rows = Af[keep], owner_g[keep], rows[keep]
    n, m = fw.size, rows.size
    Hf = H[fw][:, fw]
    K = sps.bmat([[Hf, Af.T], [Af, None]], format="csr")
    blocks = np.concatenate([owner_w[fw], owner_g])
    kind = np.concatenate([np.zeros(n, int), np.ones(m, int)])
    order = np.lexsort((np.arange(n + m), kind, blocks))
    K = K[order][:, order].tocsr()
    blocks = blocks[order]
    coo = K.tocoo()
    if coo.nnz and np.max(np.abs(blocks[coo.row] - blocks[coo.col])) > 1:
        return {"verdict": "unknown", "_system": None, "detail": "the KKT matrix is not block tridiagonal in "
                "the order of the intervals", "unknowns": n, "active": m}
    mode = _EQUILIBRATE.get()
    if mode == "always" or (mode == "auto" and not active["bounds"]):
        K = equilibrated(K)
    out = _recursion(K, blocks, kind[order], n, m, t_break)
    if out["verdict"] != "unknown" and not out["zero"]:
        _check_parity(K, out)
    out["dependent_rows_dropped"] = int(dropped)
    out["active_bounds"] = int(active["bounds"])
    out["_system"] = (fw, Hf.tocsc(), Af.tocsc())
    if dropped and out["verdict"] != "unknown":
        out["detail"] += f"; {dropped} dependent active rows dropped"
    return out


def independent_rows(Af, owner_g, rtol: float = 1e-10) -> np.ndarray:
    """Indices of an independent subset of the rows of ``Af``, chosen block by block (QR with
    column pivoting of each block's rows)."""
    keep = []
    for k in np.unique(owner_g):
        rows = np.flatnonzero(owner_g == k)
        sub = Af[rows]
        cols = np.unique(sub.indices)
        M = sub[:, cols].toarray()
        if M.size == 0:
            continue
        R, piv = scipy.linalg.qr(M.T, mode="r", pivoting=True, check_finite=False)
        d = np.abs(np.diag(R))
        rank = int(np.sum(d > rtol * d[0])) if d.size and d[0] > 0 else 0
        keep.append(rows[np.sort(piv[:rank])])
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, int)


def equilibrated(K: sps.csr_matrix, sweeps: int = EQUILIBRATION_SWEEPS) -> sps.csr_matrix:
    """D K D for the positive diagonal D of Ruiz's symmetric equilibration: every row's (and
    column's) largest entry about 1. A congruence, so In(DKD) = In(K) (Sylvester); it makes a
    pivot's size measure the conditioning of the reduced Hessian, not the units of an unknown."""
    K = K.tocsr()
    n = K.shape[0]
    counts = np.diff(K.indptr)
    rows = np.repeat(np.arange(n), counts)
    cols, size = K.indices, np.abs(K.data)
    nonempty = counts > 0
    d = np.ones(n)
    for _ in range(sweeps):
        entry = size * d[rows] * d[cols]
        largest = np.ones(n)
        if entry.size:
            largest[nonempty] = np.maximum.reduceat(entry, K.indptr[:-1][nonempty])
        largest[largest == 0.0] = 1.0
        d /= np.sqrt(largest)
    return sps.csr_matrix((K.data * d[rows] * d[cols], K.indices.copy(), K.indptr.copy()),
                          shape=K.shape)


def determinant_sign(K) -> int | None:
    """sign(det K) from SuperLU's pivoted LU (sign of U's diagonal and of the two
    permutations), or None where K is singular to working precision."""
    try:
        lu = spla.splu(sps.csc_matrix(K))
    except RuntimeError:
        return None
    d = lu.U.diagonal()
    if not np.all(np.isfinite(d)) or np.any(d == 0.0):
        return None
    negative = int(np.sum(d < 0)) + _odd(lu.perm_r) + _odd(lu.perm_c)
    return -1 if negative % 2 else 1


def _odd(perm: np.ndarray) -> int:
    """1 if the permutation is odd (n minus its number of cycles is odd), else 0; the cycles are
    the connected components of the graph i -> perm[i]."""
    n = perm.size
    graph = sps.csr_matrix((np.ones(n), (np.arange(n), perm)), shape=(n, n))
    cycles = scipy.sparse.csgraph.connected_components(graph, directed=False)[0]
    return (n - cycles) % 2


def _check_parity(K, out: dict) -> None:
    """Demote the verdict to unknown where the recursion's count of negative pivots has the
    wrong parity for sign(det K) of a pivoted LU: the unpivoted block elimination lost the
    sign of a small pivot to rounding (see the module docstring)."""
    sign = determinant_sign(K)
    if sign is None or sign == (-1 if out["negative"] % 2 else 1):
        return
    out.update(verdict="unknown",
               detail=f"not decided: the block recursion counts {out['negative']} negative "
                      f"pivots ({out['detail']}), but the sign of det K from a pivoted LU says "
                      f"their number is {'odd' if sign < 0 else 'even'}: a small pivot's sign "
                      f"is lost to rounding (smallest relative pivot "
                      f"{out['smallest_pivot']:.1e})")
    out["parity_mismatch"] = True


def _recursion(K, blocks, kind, n, m, t_break) -> dict:
    """Σ In(S_k) over the block recursion; near-zero pivots are counted as zeros and left out
    of S_k⁻¹ (a pseudo-inverse: the zero modes of dependent constraints do not couple to the
    next block, so the generalized Schur complement keeps the inertia additive)."""
    scale = float(np.max(np.abs(K.data))) if K.nnz else 1.0
    starts = np.flatnonzero(np.r_[True, blocks[1:] != blocks[:-1]])
    ends = np.r_[starts[1:], blocks.size]
    pos = neg = zero = 0
    smallest, largest_zero, first_zero, prev = np.inf, 0.0, None, None
    for a, b in zip(starts, ends):
        D = K[a:b, a:b].toarray()
        if prev is not None:
            pa, pb, V, inv_e = prev
            CV = K[a:b, pa:pb].toarray() @ V
            D = D - (CV * inv_e) @ CV.T
        # scipy's LAPACK: numpy's eigh measured 2 ms on a 38 x 38 block once IPOPT had run in
        # the process (its BLAS threads), scipy's 0.13 ms
        e, V = scipy.linalg.eigh((D + D.T) / 2, check_finite=False)
        null = np.abs(e) <= SINGULAR_TOL * scale
        if null.any():
            first_zero = int(blocks[a]) if first_zero is None else first_zero
            largest_zero = max(largest_zero, float(np.max(np.abs(e[null]))) / scale)
        if (~null).any():
            smallest = min(smallest, float(np.min(np.abs(e[~null]))) / scale)
        pos += int(np.sum(e[~null] > 0))
        neg += int(np.sum(e[~null] < 0))
        zero += int(null.sum())
        prev = (a, b, V, np.where(null, 0.0, 1.0 / np.where(null, 1.0, e)))
    out = {"unknowns": n, "active": m, "positive": pos, "negative": neg, "zero": zero,
           "smallest_pivot": smallest, "largest_zero": largest_zero}
    inertia = f"KKT inertia ({pos}, {neg}, {zero}), {n} unknowns, {m} active constraints"
    if pos == n:
        why = "" if not zero else (f"; {zero} zero pivot(s) from dependent active constraints "
                                   f"(first in interval {first_zero})")
        out.update(verdict="local-minimum",
                   detail=f"reduced Hessian of the NLP positive definite: {inertia}; smallest "
                          f"relative pivot eigenvalue {smallest:.1e}{why}")
    elif neg > m:
        out.update(verdict="not-a-minimum",
                   detail=f"reduced Hessian of the NLP has at least {neg - m} negative "
                          f"eigenvalue(s): {inertia}")
    else:
        k = first_zero if first_zero is not None else 0
        out.update(verdict="unknown",
                   detail=f"singular or degenerate: {inertia} (zero pivots, relative < "
                          f"{SINGULAR_TOL:g}, first in interval {k}, t ∈ "
                          f"[{t_break[min(k, t_break.size - 2)]:.4g}, "
                          f"{t_break[min(k + 1, t_break.size - 1)]:.4g}] s)")
    return out


def _certificate(result, nlp, H, A, active, t_break, weak: bool) -> Certificate:
    data = {k: v for k, v in result.items() if k not in ("verdict", "detail", "_system")}
    detail = result["detail"]
    if weak:
        detail += " (weakly active bounds held at their limits)"
    if result["verdict"] == "not-a-minimum":
        found = negative_direction(nlp, *result["_system"], t_break,
                                   count=result["negative"] - result["active"])
        if found is not None:
            data.update(found)
            detail += (f"; most negative curvature found dᵀHd/dᵀd = {found['curvature']:.3e}, "
                       f"direction concentrated in t ∈ [{found['t_from']:.4g}, "
                       f"{found['t_to']:.4g}] s")
    return Certificate(result["verdict"], detail, data)


def negative_direction(nlp, free, Hf, Af, t_break, count: int = 1):
    """The directions d of the free unknowns ``free`` with Af d = 0 and negative curvature
    dᵀHd/dᵀd, by shift-invert Lanczos (ARPACK) on the (1, 1) block of K⁻¹, Z(ZᵀHZ)⁻¹Zᵀ,
    whose eigenvalues are the 1/μ of ZᵀHZ: the ``count`` most negative of them give every
    negative μ when ZᵀHZ has at most ``count``. The most negative curvature found, and where
    its direction lives: the interval with the largest share of |d|² and the span of 90 % of
    it. None if ARPACK does not converge."""
    n, m = Hf.shape[0], Af.shape[0]
    scale = max(1.0, float(np.max(np.abs(Hf.data))) if Hf.nnz else 1.0)
    # a tiny negative (2, 2) block keeps K invertible when dependent active rows remain
    K = sps.bmat([[Hf, Af.T], [Af, -1e-13 * scale * sps.identity(m)]], format="csc")
    try:
        lu = spla.splu(K)
    except RuntimeError:
        return None
    op = spla.LinearOperator((n, n), matvec=lambda v: lu.solve(np.r_[v, np.zeros(m)])[:n],
                             dtype=float)
    k = int(min(max(count, 1), 6, n - 1))
    v0 = np.random.default_rng(0).standard_normal(n)
    try:
        # 60 Lanczos vectors: with 20 ARPACK measured no convergence on the one_link hold
        # (T = 2.5 s, the spectrum 1/μ spans -10 ... 3e7), with 40 or more 10 ms. At most
        # MAX_RESTARTS restarts: the verdict comes from the inertia, the direction is a detail,
        # and near-degenerate cases can take thousands (ur5_arm3, direct shooting, T = 12 s,
        # N = 240, had not converged after 2000, the former limit)
        vals, vecs = spla.eigsh(op, k=k, which="SA", v0=v0, tol=1e-10, maxiter=MAX_RESTARTS,
                                ncv=min(n - 1, 60))
    except spla.ArpackNoConvergence:
        return None
    best = None
    for val, d in zip(vals, vecs.T):
        if val < 0:
            curvature = float(d @ (Hf @ d) / (d @ d))
            if best is None or curvature < best[0]:
                best = (curvature, d)
    if best is None:
        return None
    curvature, d = best
    share = np.bincount(owners(nlp)[free], weights=d * d, minlength=nlp.N)[:nlp.N]
    share = share / share.sum()
    order = np.argsort(share)[::-1]
    span = order[:np.searchsorted(np.cumsum(share[order]), 0.9) + 1]
    return {"curvature": curvature, "direction_interval": int(order[0]),
            "t_from": float(t_break[span.min()]), "t_to": float(t_break[span.max() + 1]),
            "direction_constraint_residual": float(np.max(np.abs(Af @ d))) if m else 0.0,
            "direction": (free, d)}
