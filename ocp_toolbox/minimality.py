"""Is an extremal a minimum? The second variation and the Jacobi (conjugate-point) condition.

An extremal of the optimality conditions (10) is a stationary point of the effort
J[q] = ∫ ½ f(q)ᵀM⁻¹f(q) dt (:mod:`ocp_toolbox.effort`); it can be a minimum, a saddle, or
degenerate. Legendre's condition holds everywhere (∂²L/∂q̈² = M(q) is positive definite), so
the extremal is a local minimum exactly when the second variation

    δ²J[η] = ∫ ηᵀ ∇²L η dt   (η = (δq, δq̇, δq̈), δq and δq̇ zero at t = 0 and t = T)

is positive definite, i.e. when there is no point conjugate to t = 0 in (0, T] (Jacobi's
condition; Gelfand & Fomin §§ 25–29). The test here is its Ritz discretization on a Hermite space:

* the Hessian H of J_h at the extremal, assembled in band storage with the unknowns ordered by
  node, is factorized by LAPACK's banded Cholesky (``dpbtrf``). Success: δ²J is positive definite
  on the space, so there is no conjugate point in (0, T]: ``"local-minimum"``.
* Failure at the leading minor of order k: the variations supported on [0, t_j] (t_j the node of
  unknown k) already make δ²J negative, and those on a shorter interval do not, so the first
  conjugate point lies near t_j (Sylvester's law of inertia on the leading blocks is the discrete
  Morse index theorem). The number of negative eigenvalues of H is the Morse index: the number of
  conjugate points in (0, T). ``"not-a-minimum"``.
* The margin is measured by the eigenvalues μ of δ²J relative to its Legendre part,
  H v = μ G v with G the Gram matrix of ∫ η̈ᵀ M η̈ dt (dimensionless; μ → 0 as a conjugate point
  approaches T, as at a fold of a branch of extremals): the verdicts above are taken for the
  shifted pencils H ∓ τG, τ = :data:`MU_TOL`, and an eigenvalue in [−τ, τ] is ``"unknown"``: the
  discretization cannot decide.

A negative Ritz value proves a negative direction of the continuous δ²J at this path (the
Hermite space is a subspace of the admissible variations); a positive one is an upper bound of
the continuous one, exact up to O(h^(2(degree−1))) for the smooth modes, which the margin
absorbs.

The test decides for the discrete extremal. The continuous extremal it approximates can be
decided otherwise when the discretization error is of the size of the margin, so
``Solution.minimality`` checks the verdict against the test at the error estimate's other
resolution (:func:`ocp_toolbox.solution.resolution_check`): opposite verdicts are ``"unknown"``.

The test needs the path only (q, q̇, q̈), so it applies to any backend's solution: the Hermite
backends use their own space (their N and degree), indirect shooting and the peers (scipy-bvp;
rockit where no torque bound is active) a quintic space through their interpolants
(:func:`certify_path`).

:func:`brute_force` is an independent check: second differences of J along random admissible
directions, J evaluated by quadrature of the inverse dynamics.

References
    I. M. Gelfand, S. V. Fomin, *Calculus of Variations*, Prentice-Hall 1963, §§ 25–29.
    M. R. Hestenes, *Calculus of Variations and Optimal Control Theory*, Wiley 1966, ch. 2 (the
    Morse index and the count of conjugate points).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.linalg.lapack

from .effort import Effort
from .problem import Problem
from .solution import Certificate

#: |μ| below this (μ the smallest eigenvalue of δ²J in the metric of its Legendre part) is
#: degenerate: the verdict is "unknown"
MU_TOL = 1e-8
#: a torque bound counts as active along a path where |u_i| >= (1 - this) torque_max_i
BOUND_MARGIN = 1e-6


def _band_matvec(ab: np.ndarray, x: np.ndarray) -> np.ndarray:
    return scipy.linalg.blas.dsbmv(ab.shape[0] - 1, 1.0, ab, x, lower=1)


def _smallest_generalized(chol: np.ndarray, H: np.ndarray, G: np.ndarray,
                          shift: float = 0.0) -> float:
    """The smallest μ of H v = μ G v, with H − shift·G positive definite and ``chol`` its banded
    Cholesky factor (lower): the largest ν = 1/(μ − shift) of G v = ν (H − shift G) v, by ARPACK's
    Lanczos iteration in its generalized mode (the factor solves with H − shift G)."""
    import scipy.sparse.linalg as spla
    n = chol.shape[1]
    if n == 1:                          # ARPACK needs two unknowns; the pencil is 1 x 1
        return float(H[0, 0] / G[0, 0])
    K = H - shift * G

    def solve(v):
        y, info = scipy.linalg.lapack.dpbtrs(chol, v, lower=1)
        return y
    A = spla.LinearOperator((n, n), matvec=lambda v: _band_matvec(G, v), dtype=float)
    M = spla.LinearOperator((n, n), matvec=lambda v: _band_matvec(K, v), dtype=float)
    Minv = spla.LinearOperator((n, n), matvec=solve, dtype=float)
    try:
        nu = spla.eigsh(A, k=1, M=M, Minv=Minv, which="LA", tol=1e-4,
                        v0=np.ones(n), return_eigenvectors=False)[0]
    except spla.ArpackNoConvergence as exc:   # pragma: no cover - a bound is still a bound
        nu = exc.eigenvalues[0] if exc.eigenvalues.size else math.nan
    return shift + 1.0 / nu if nu > 0 else math.inf


def second_variation(problem: Problem, q_nodal: np.ndarray, N: int, degree: int) -> Certificate:
    """The Jacobi test of the extremal whose path has the Hermite nodal values ``q_nodal``
    (N + 1, nf, n) on N uniform elements of ``degree``: a :class:`Certificate`.

    With the margin τ = :data:`MU_TOL`: H − τG positive definite (banded Cholesky) is a minimum;
    H + τG not positive definite has Morse index (its count of negative eigenvalues,
    :func:`negative_eigenvalues`) conjugate points, the first near the node where its
    Cholesky fails; in between the pencil has an eigenvalue in [−τ, τ]: degenerate."""
    E = Effort(problem, N, degree)
    x = E.from_nodal(q_nodal)
    with np.errstate(all="ignore"):
        H = E.hessian(x)
        G = E.legendre(x)
    space = f"{'cubic' if degree == 3 else 'quintic'} Hermite space, N = {N}"
    data = {"space": space, "N": N, "degree": degree}
    if E.st.n_free == 0:
        return Certificate("unknown", f"nothing to test: the {space} has no free unknowns (the "
                           "boundary values fix its one path); give more nodes", data)
    if not (np.isfinite(H).all() and np.isfinite(G).all()):
        return Certificate("unknown", f"second variation not finite on the {space}", data)
    chol, info = scipy.linalg.lapack.dpbtrf(H - MU_TOL * G, lower=1)
    if info == 0:
        mu = _smallest_generalized(chol, H, G, shift=MU_TOL)
        data["mu_min"] = mu
        return Certificate("local-minimum", f"second variation positive definite on the "
                           f"{space}: no conjugate point in (0, T] (smallest eigenvalue "
                           f"relative to the Legendre term μ = {mu:.3g})", data)
    above = H + MU_TOL * G
    _, info = scipy.linalg.lapack.dpbtrf(above, lower=1)
    if info == 0:
        return Certificate("unknown", f"second variation degenerate on the {space} (an "
                           f"eigenvalue relative to the Legendre term within ±{MU_TOL:g}): a "
                           "conjugate point at or near T", data)
    node = int(E.st.node_of_free[info - 1])
    t_c = problem.T * node / N
    index = negative_eigenvalues(above)
    data.update(morse_index=index, first_conjugate_point=t_c)
    return Certificate("not-a-minimum", f"second variation indefinite on the {space}: the first "
                       f"conjugate point lies near t = {t_c:.4g} s (between "
                       f"{problem.T * max(node - 1, 0) / N:.4g} and "
                       f"{problem.T * min(node + 1, N) / N:.4g} s); Morse index {index} "
                       "(conjugate points in (0, T))", data)


def negative_eigenvalues(ab: np.ndarray) -> int:
    """The number of negative eigenvalues of the symmetric band matrix ``ab`` (lower storage,
    (kd + 1, n)), by Sylvester's law of inertia: the negative pivots of its sparse LDLᵀ
    factorization (CasADi's ``ldl`` linear solver, ``Linsol.neig``), O(n kd²). The factorization
    does not pivot, so it is checked by a solve: a residual above 1e-6 of the right side (a
    pivot near zero) falls back to LAPACK's ``dsbevx`` eigenvalue count, exact but O(n² kd) for
    its reduction to tridiagonal form: seconds at the n = 12 000, kd = 11 of two_link at
    T = 50 s on 40 elements per second."""
    import casadi as ca
    import scipy.sparse
    kd, n = ab.shape[0] - 1, ab.shape[1]
    diagonals = [ab[abs(k), :n - abs(k)] for k in range(-kd, kd + 1)]
    A = scipy.sparse.diags(diagonals, list(range(-kd, kd + 1)), shape=(n, n), format="csc")
    A.sort_indices()
    S = ca.Sparsity(n, n, A.indptr.tolist(), A.indices.tolist())
    M = ca.DM(S, A.data)
    b = np.cos(np.arange(n, dtype=float))
    try:
        solver = ca.Linsol("inertia", "ldl", S)
        solver.sfact(M)
        solver.nfact(M)
        x = np.asarray(solver.solve(M, ca.DM(b))).ravel()
        good = np.all(np.isfinite(x)) and \
            np.linalg.norm(_band_matvec(ab, x) - b) <= 1e-6 * np.linalg.norm(b)
        if good:
            return int(solver.neig(M))
    except RuntimeError:
        pass
    return int(scipy.linalg.eigvals_banded(ab, lower=True, select="v",
                                           select_range=(-np.inf, 0.0)).size)


def positive_definite(problem: Problem, q_nodal: np.ndarray, N: int, degree: int) -> bool:
    """Whether the second variation is positive definite on the Hermite space (one banded
    Cholesky of H, no margin and no conjugate-point location): the quick form of
    :func:`second_variation` that the globalization uses to accept an extremal; the full test
    remains the solution's certificate."""
    E = Effort(problem, N, degree)
    with np.errstate(all="ignore"):
        H = E.hessian(E.from_nodal(q_nodal))
    if not np.isfinite(H).all():
        return False
    return scipy.linalg.lapack.dpbtrf(H, lower=1)[1] == 0


def quintic_nodal(solution, N: int) -> np.ndarray:
    """(q, q̇, q̈) of ``solution`` at N + 1 uniform nodes, shape (N + 1, 3, n): the quintic
    Hermite path through the solution's own interpolant."""
    t = np.linspace(0.0, solution.T, N + 1)
    return np.stack([solution.q(t), solution.dq(t), solution.ddq(t)]).transpose(2, 0, 1)


def path_space(solution, elements_per_second: float = 40.0, min_elements: int = 40):
    """(quintic nodal values, N) of the Hermite space through any solution's interpolant, with
    at least ``elements_per_second`` elements per second."""
    N = max(min_elements, math.ceil(elements_per_second * solution.T))
    return quintic_nodal(solution, N), N


def certify_path(solution, elements_per_second: float = 40.0, min_elements: int = 40) -> Certificate:
    """The Jacobi test of any solution's path, on a quintic Hermite space of at least
    ``elements_per_second`` elements per second through its interpolant.

    The test is that of the unconstrained problem: with torque bounds it applies only where no
    bound is active along the path (:func:`active_bound`); otherwise the verdict is
    ``"unknown"`` (the direct backends test their NLP's active set instead,
    :mod:`ocp_toolbox.backends.nlp_second_order`)."""
    X, N = path_space(solution, elements_per_second, min_elements)
    active = active_bound(solution, N)
    if active is not None:
        return Certificate("unknown", f"not tested: a torque bound is active along the path "
                           f"({active}), and the Jacobi test of the path is that of the "
                           "unconstrained problem", {"bound_active": True})
    return second_variation(solution.problem, X, N, 5)


def active_bound(solution, N: int) -> str | None:
    """Where a torque bound |u_i| <= torque_max_i is active along ``solution`` (within
    :data:`BOUND_MARGIN`, relative), sampled at the 2N + 1 points of the bisected path space
    and at the solution's breakpoints; None without bounds or where none is active."""
    tm = solution.problem.torque_max
    if tm is None:
        return None
    t = np.union1d(np.linspace(0.0, solution.T, 2 * N + 1),
                   np.clip(np.asarray(solution.breakpoints, float), 0.0, solution.T))
    ratio = np.abs(solution.u(t)) / np.asarray(tm, float)[:, None]
    i, k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if not ratio[i, k] >= 1.0 - BOUND_MARGIN:   # NaN too: the test reports a non-finite path
        return None
    return f"|u_{i + 1}| = {ratio[i, k]:.6g} torque_max_{i + 1} at t = {t[k]:.4g} s"


def brute_force(solution, directions: int | None = None, eps: float = 1e-3,
                modes: int | None = None, seed: int = 0, intervals: int = 400) -> dict:
    """Second differences of J along random admissible directions (an independent check).

    J(q) = ∫ ½ f(q)ᵀM⁻¹f(q) dt is evaluated from the inverse dynamics of q* + s η, q* the
    solution's path, by 6-point Gauss quadrature on the solution's breakpoints subdivided into
    at least ``intervals`` intervals (aligned, so that the kinks of a piecewise polynomial q̈*
    fall between nodes). The directions are η(t) = b(t)² Σ_k c_k sin(kπt/T),
    b(t) = 4 (t/T)(1 − t/T) (η and η̇ vanish at both ends), c random with |c_k| ~ 1/k, k ≤
    ``modes`` (default: 4 per second of horizon, at least 8), then made orthonormal in the
    Legendre metric ∫ η̈ᵀ M(q*) η̈ dt, so that errors of the differences are not amplified. The
    second difference (J(q* + εη) − 2J(q*) + J(q* − εη)) / ε² is δ²J[η] + O(ε²); the O(ε²)
    term is removed by Richardson extrapolation over ε and ε/2. By polarization over the
    directions this gives the matrix Q of δ²J on their span in that orthonormal basis, whose
    smallest eigenvalue μ bounds the smallest eigenvalue of δ²J relative to the Legendre term
    from above (Rayleigh–Ritz on a subspace); with ``directions`` (default) equal to n·modes
    the directions span the whole mode space, so that bound is the exact value on that space.
    Returns ``mu_min``, the count of basis directions with δ²J[η] < 0, and the sizes used."""
    from .equations import optimality_conditions
    from .hermite import gauss_points
    T, problem = solution.T, solution.problem
    n = problem.n
    oc = optimality_conditions(problem.model)
    bp = np.unique(np.r_[0.0, np.clip(np.asarray(solution.breakpoints, float), 0.0, T), T])
    sub = max(1, math.ceil(intervals / (bp.size - 1)))
    fine = np.r_[(bp[:-1, None] + np.diff(bp)[:, None] * np.arange(sub) / sub).ravel(), T]
    t, w = gauss_points(fine, 6)
    base = np.stack([solution.q(t), solution.dq(t), solution.ddq(t)])
    modes = modes or max(8, int(4 * T))
    directions = directions or n * modes
    rng = np.random.default_rng(seed)
    k = np.arange(1, modes + 1)
    s = t / T
    arg = np.pi * k[:, None] * s[None, :]
    sn, cs = np.sin(arg), np.cos(arg)
    b = 4 * s * (1 - s)
    db, ddb = 4 * (1 - 2 * s) / T, -8 / T**2
    B, dB, ddB = b * b, 2 * b * db, 2 * db * db + 2 * b * ddb
    wk = np.pi * k[:, None] / T

    def direction():
        c = rng.standard_normal((n, modes)) / k
        S, dS, ddS = c @ sn, c @ (cs * wk), c @ (-sn * wk ** 2)
        return np.stack([B * S, dB * S + B * dS, ddB * S + 2 * dB * dS + B * ddS])

    def J(path):
        u = oc.map_eval("inverse_dynamics", path[0], path[1], path[2])
        return float(np.sum(w * oc.map_eval("cost_integrand", path[0], u).ravel()))

    etas = np.stack([direction() for _ in range(directions)])            # (dirs, 3, n, P)
    M = oc.map_eval("mass_matrix", base[0]).reshape(n, t.size, n)        # M(q*(t)) (row, p, col)
    acc = etas[:, 2]                                                      # (dirs, n, P)
    G = np.einsum("drp,rpc,ecp,p->de", acc, M, acc, w)
    L = np.linalg.cholesky(G)
    etas = np.einsum("de,e...->d...", np.linalg.inv(L), etas)            # Legendre-orthonormal
    J0 = J(base)

    def second_difference(e, h):
        return (J(base + h * e) - 2 * J0 + J(base - h * e)) / (h * h)

    D = np.zeros((directions, directions))
    for i in range(directions):
        for j in range(i, directions):
            e = etas[i] + etas[j]
            D[i, j] = D[j, i] = (4 * second_difference(e, eps / 2) -
                                 second_difference(e, eps)) / 3
    # δ²J[η_i + η_j] = Q_ii + Q_jj + 2 Q_ij, and δ²J[2 η_i] = 4 Q_ii
    Q = np.diag(np.diag(D) / 4)
    for i in range(directions):
        for j in range(i + 1, directions):
            Q[i, j] = Q[j, i] = (D[i, j] - Q[i, i] - Q[j, j]) / 2
    mu = float(np.linalg.eigvalsh(Q)[0])
    return {"mu_min": mu, "negative_directions": int(np.sum(np.diag(Q) < 0)),
            "directions": directions, "modes": modes}
