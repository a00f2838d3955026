"""The minimality certificate of the direct backends (issue 12): the reduced Hessian of the NLP
on the null space of the active constraints, by the inertia of the KKT matrix.

The known saddle is built from first principles. The one-link arm of eq. (16),
M (q̈ + ω² sin q) = u, held still at q = π/2 (u = M ω²) from rest to rest at q0 = qT = π/2 is an
extremal of J = ½ ∫ u²/M: the first variation M ω² ∫ (δq̈ + ω² cos q δq) dt vanishes because
cos(π/2) = 0 and δq̇ = 0 at both ends. Its second variation is

    δ²J = M ∫₀ᵀ (δq̈² − ω⁴ δq²) dt,   δq = δq̇ = 0 at t = 0 and T,

whose minimum over δq is negative exactly when (β₁/T)⁴ < ω⁴, β₁ = 4.7300 (the first clamped
beam mode, cos β cosh β = 1): the first conjugate point is T₁ = β₁/ω = 1.813 s (ω = 2.609 s⁻¹),
the second T₂ = β₂/ω = 3.010 s (β₂ = 7.8532). Both direct transcriptions start from the cubic
through the boundary values, which is this hold exactly, and IPOPT stops there at iteration 0:
a stationary point of the NLP with 0, 1 and 2 negative reduced-Hessian eigenvalues at
T = 1.5, 2.5 and 3.5 s.
"""
import dataclasses

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse

import ocp_toolbox as ot
from ocp_toolbox.api import transcribe
from ocp_toolbox.backends import nlp_second_order as so

DIRECT = ("collocation", "direct-shooting")
OMEGA = 2.609
BETA = (4.730040745, 7.853204624)       # roots of cos β cosh β = 1


def hold(T):
    return ot.load_problem(_problems() / "one_link.toml",
                           overrides={"boundary.T": T, "boundary.q0": [np.pi / 2],
                                      "boundary.qT": [np.pi / 2]})


def _problems():
    from conftest import PROBLEMS
    return PROBLEMS


def kkt_point(problem, backend, nodes):
    """The transcription, IPOPT's solution and multipliers, and the bounds, exactly as the
    backend's solve computes them (the same solver, start and bounds)."""
    tr = transcribe(problem, backend=backend, nodes=nodes)
    solver, _ = tr.solver(tr.defaults)
    x0, _ = tr.initial_guess(problem, "cubic")
    bounds = tr.torque_bounds(problem)
    lbx, ubx, lbg, ubg = bounds
    res = solver(x0=x0, p=tr.parameter_values(problem), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    x, lam_g, lam_x = (np.asarray(res[k]).ravel() for k in ("x", "lam_g", "lam_x"))
    return tr, x, lam_g, lam_x, bounds


def kkt_system(problem, backend, nodes):
    """(nlp, ∇²L, A, the strongly active sets, the interval breakpoints) at IPOPT's solution:
    what :func:`so.inertia_test` takes."""
    tr, x, lam_g, lam_x, (lbx, ubx, lbg, ubg) = kkt_point(problem, backend, nodes)
    nlp = tr.current_nlp()
    H, A, g = so.hessian_and_jacobian(nlp, tr.parameter_values(problem), x, lam_g)
    strong, _ = so.active_sets(x, lam_x, lbx, ubx, g, lam_g, lbg, ubg)
    return nlp, H, A, strong, np.linspace(0.0, problem.T, nlp.N + 1)


def dense_reduced_hessian(problem, backend, nodes):
    """Brute force: the eigenvalues of Zᵀ∇²L Z with a dense orthonormal null-space basis Z of
    the active constraints (free unknowns), and (Z, eigenvectors, free, tr, x) for the
    perturbation test."""
    tr, x, lam_g, lam_x, (lbx, ubx, lbg, ubg) = kkt_point(problem, backend, nodes)
    nlp = tr.current_nlp()
    H, A, g = so.hessian_and_jacobian(nlp, tr.parameter_values(problem), x, lam_g)
    strong, _ = so.active_sets(x, lam_x, lbx, ubx, g, lam_g, lbg, ubg)
    free = np.flatnonzero(~strong["vars"])
    Af = A[np.flatnonzero(strong["rows"])][:, free].toarray()
    Z = scipy.linalg.null_space(Af)
    Hf = H[free][:, free].toarray()
    eig, V = np.linalg.eigh(Z.T @ Hf @ Z)
    return eig, (Z, V, free, tr, x)


# -- known minima ----------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", DIRECT)
@pytest.mark.parametrize("T", [1.0, 3.0, 5.0])
def test_known_minima_certified(two_link, backend, T):
    # the regression problems' minima (results/reference_pi.csv), at 10 intervals per second
    sol = ot.solve(two_link.with_horizon(T), backend=backend, nodes=int(10 * T))
    assert sol.converged
    assert sol.minimality == "local-minimum", sol.minimality_detail
    cert = sol.certificate.get()
    assert cert.data["positive"] == cert.data["unknowns"]
    assert cert.data["negative"] == cert.data["active"] and cert.data["zero"] == 0


def test_bounded_minima_certified(two_link):
    # the torque bound [10, 10] is active (test_direct_backends.py); on direct shooting more
    # samples of one interval's cubic sit on the bound than it has coefficients: the dependent
    # rows are dropped or seen as zero pivots, and the verdict stands
    p = dataclasses.replace(two_link, torque_max=np.array([10.0, 10.0]))
    for backend in DIRECT:
        sol = ot.solve(p, backend=backend, nodes=20)
        assert sol.converged and sol.minimality == "local-minimum", sol.minimality_detail


# -- the known saddle: the hold at π/2 through its conjugate points ---------------------------------
@pytest.mark.parametrize("backend", DIRECT)
def test_hold_through_conjugate_points(backend):
    assert BETA[0] / OMEGA == pytest.approx(1.813, abs=1e-3)
    expected = {1.5: 0, 1.75: 0, 1.85: 1, 2.5: 1, 3.5: 2}   # T₁ = 1.813 s, T₂ = 3.010 s
    for T, negative in expected.items():
        sol = ot.solve(hold(T), backend=backend, nodes=40)
        assert sol.converged and sol.niter == 0           # the start is the stationary hold
        np.testing.assert_allclose(sol.u(np.linspace(0, T, 7)), 1.384 * OMEGA ** 2, rtol=1e-9)
        cert = sol.certificate.get()
        assert cert.data["negative"] - cert.data["active"] == negative, (T, cert.detail)
        assert sol.minimality == ("local-minimum" if negative == 0 else "not-a-minimum")
        if negative:
            assert cert.data["curvature"] < 0 and "most negative curvature" in cert.detail
            # the clamped-beam modes are symmetric about T/2 and fill the horizon
            assert cert.data["t_from"] < 0.3 * T and cert.data["t_to"] > 0.7 * T


# -- agreement with brute force ---------------------------------------------------------------------
SMALL = [("collocation", 10, 2.5), ("direct-shooting", 12, 2.5), ("collocation", 8, 3.5),
         ("direct-shooting", 10, 1.5)]


@pytest.mark.parametrize("backend,nodes,T", SMALL)
def test_agrees_with_dense_reduced_hessian(backend, nodes, T):
    eig, _ = dense_reduced_hessian(hold(T), backend, nodes)
    sol = ot.solve(hold(T), backend=backend, nodes=nodes)
    cert = sol.certificate.get()
    assert cert.data["negative"] - cert.data["active"] == int(np.sum(eig < 0))
    if np.any(eig < 0):
        # the shift-invert Lanczos finds every negative eigenvalue (at most 6): the smallest
        assert cert.data["curvature"] == pytest.approx(eig[0], rel=1e-6)
    else:
        assert sol.minimality == "local-minimum"


@pytest.mark.parametrize("backend", DIRECT)
def test_agrees_with_dense_on_two_link(two_link, backend):
    p = two_link.with_boundary(T=3.0, qT=[1.1, 1.2])
    eig, _ = dense_reduced_hessian(p, backend, 12)
    sol = ot.solve(p, backend=backend, nodes=12)
    assert eig[0] > 0 and sol.minimality == "local-minimum"


def _restore(tr, problem, x, steps=8):
    """x moved back onto g = 0 by minimum-norm Gauss–Newton corrections."""
    nlp, p = tr.current_nlp(), tr.parameter_values(problem)
    for _ in range(steps):
        g, J = nlp.functions["jac_g"](x, p)
        g = np.asarray(g).ravel()
        if np.max(np.abs(g)) < 1e-14:
            break
        x = x - np.linalg.lstsq(np.asarray(J.full()), g, rcond=None)[0]
    return x


def _cost(tr, problem, x):
    return float(tr.current_nlp().functions["grad_f"](x, tr.parameter_values(problem))[0])


@pytest.mark.parametrize("backend,nodes,T", SMALL[:2] + [("collocation", 10, 1.5)])
def test_agrees_with_feasible_perturbations(backend, nodes, T):
    """On the feasible set the cost changes by ½ ε² dᵀ∇²L d (the first-order change vanishes at
    a KKT point): along random null-space directions of a minimum it rises, along the
    negative-curvature direction of a saddle it falls, as the test says."""
    problem = hold(T)
    eig, (Z, V, free, tr, x) = dense_reduced_hessian(problem, backend, nodes)
    f0 = _cost(tr, problem, x)
    rng = np.random.default_rng(1)
    eps = 1e-3
    changes = []
    for _ in range(10):
        d = np.zeros_like(x)
        d[free] = Z @ rng.standard_normal(Z.shape[1])
        d /= np.linalg.norm(d)
        changes.append(_cost(tr, problem, _restore(tr, problem, x + eps * d)) - f0)
    verdict = ot.solve(problem, backend=backend, nodes=nodes).minimality
    if verdict == "local-minimum":
        assert min(changes) > 0
    else:
        d = np.zeros_like(x)
        d[free] = Z @ V[:, 0]
        drop = _cost(tr, problem, _restore(tr, problem, x + eps * d)) - f0
        assert drop < 0
        # second order: ½ ε² μ; the third-order remainder is O(ε): measured 7e-5 (collocation)
        # and 1.0e-4 (direct-shooting) relative at ε = 1e-3, 7e-4 and 1.0e-3 at ε = 1e-2
        assert drop == pytest.approx(0.5 * eps ** 2 * eig[0], rel=1e-3)


# -- rounding: the units of the unknowns, and the parity of the count ----------------------------------
def test_equilibration_keeps_the_inertia_and_levels_the_rows():
    rng = np.random.default_rng(3)
    A = scipy.sparse.random(60, 60, density=0.1, random_state=4)
    K = (A + A.T + scipy.sparse.identity(60) * 0.3).tocsr()
    D = scipy.sparse.diags(10.0 ** rng.uniform(-7, 7, 60))
    E = so.equilibrated((D @ K @ D).tocsr())
    largest = abs(E).max(axis=1).toarray().ravel()
    assert largest.min() > 0.5 and largest.max() <= 1.0 + 1e-12
    inertia = lambda M: tuple(np.sum(f(np.linalg.eigvalsh(M.toarray()))) for f in (
        lambda e: e > 0, lambda e: e < 0))
    assert inertia(E) == inertia(K)


@pytest.mark.parametrize("seed", range(6))
def test_determinant_sign_is_numpys(seed):
    rng = np.random.default_rng(seed)
    M = scipy.sparse.random(40, 40, density=0.15, random_state=seed) + \
        scipy.sparse.diags(rng.standard_normal(40))
    sign, _ = np.linalg.slogdet(M.toarray())
    assert so.determinant_sign(M) == int(sign)


def test_verdict_does_not_depend_on_the_units_of_the_unknowns(two_link):
    # the NLP's unknowns rescaled by 1e-8 ... 1: the KKT matrix changes by a congruence, its
    # inertia does not. Unequilibrated, the pivots of the small units fall below SINGULAR_TOL
    # and the verdict was unknown
    nlp, H, A, strong, t = kkt_system(two_link.with_horizon(3.0), "direct-shooting", 30)
    plain = so.inertia_test(nlp, H, A, strong, t)
    D = scipy.sparse.diags(10.0 ** np.random.default_rng(0).uniform(-8, 0, H.shape[0]))
    scaled = so.inertia_test(nlp, (D @ H @ D).tocsc(), (A @ D).tocsr(), strong, t)
    assert plain["verdict"] == scaled["verdict"] == "local-minimum", scaled["detail"]
    assert (scaled["positive"], scaled["negative"]) == (plain["positive"], plain["negative"])


def test_a_count_of_the_wrong_parity_is_not_a_verdict():
    K = scipy.sparse.csr_matrix(np.array([[2.0, 1.0, 0.0], [1.0, -1.0, 0.5], [0.0, 0.5, 3.0]]))
    right = {"verdict": "local-minimum", "detail": "d", "negative": 1, "smallest_pivot": 0.1}
    so._check_parity(K, right)
    assert right["verdict"] == "local-minimum"
    wrong = {"verdict": "not-a-minimum", "detail": "d", "negative": 2, "smallest_pivot": 0.1}
    so._check_parity(K, wrong)
    assert wrong["verdict"] == "unknown" and "lost to rounding" in wrong["detail"]


@pytest.mark.slow
def test_long_direct_shooting_minimum_on_ur5_arm3_is_certified():
    # a minimum with the Jacobi test's μ = 0.84 (chfe); unequilibrated, one pivot of the
    # control derivatives' small units lost its sign at N = 558 and the verdict was not resolved
    p = ot.load_problem(_problems() / "ur5_arm3.toml").with_horizon(20.0)
    sol = ot.solve(p, backend="direct-shooting", nodes=279)
    assert sol.converged
    assert sol.minimality == "local-minimum", sol.minimality_detail


# -- what is not certified ---------------------------------------------------------------------------
@pytest.mark.parametrize("backend", DIRECT)
def test_not_converged_is_unknown(two_link, backend):
    sol = ot.solve(two_link.with_horizon(3.0), backend=backend, nodes=10, max_iterations=2)
    assert not sol.converged
    assert sol.minimality == "unknown" and "did not converge" in sol.minimality_detail


def test_too_large_is_unknown(two_link, monkeypatch):
    monkeypatch.setattr(so, "MAX_UNKNOWNS", 100)
    sol = ot.solve(two_link, backend="collocation", nodes=10)
    assert sol.converged and sol.minimality == "unknown"
    assert "220 unknowns > 100" in sol.minimality_detail


# -- the studies' sizes and the committed non-minimal cold cases (slow) -------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("problem,backend,T,verdict", [
    # results/stiffness_limit/cases.csv marks these cold cases non-min (a lower PI exists at the
    # same T); measured verdicts of this test (the cold solves land on other extremals than the
    # committed ones at one_link T = 25 and 40: long cold IPOPT paths are sensitive to rounding).
    # one_link T = 100 s: IPOPT stops at its acceptable level (PI 3.95049, the reduced Hessian
    # indefinite at N = 1000, positive definite at 2000: not resolved); the restart from that
    # point ends at a local minimum, certified at both resolutions
    ("two_link", "collocation", 50.0, "local-minimum"),        # PI 2.98869 (lowest 0.575)
    ("one_link", "direct-shooting", 100.0, "local-minimum"),   # PI 3.94702 (lowest 0.0955)
])
def test_stiffness_cold_cases(problem, backend, T, verdict):
    p = ot.load_problem(_problems() / f"{problem}.toml").with_horizon(T)
    sol = ot.solve(p, backend=backend, nodes=int(10 * T))
    assert sol.converged
    assert sol.minimality == verdict, sol.minimality_detail
    assert sol.minimality_detail.endswith("the same at nodes = %d" % int(20 * T))


def test_equilibration_is_set_per_context_and_thread(two_link):
    """kkt_scaling.py compares the certificates with and without equilibration through
    so.equilibration(mode); the setting is the calling thread's (contextvars), so a certificate
    computed elsewhere meanwhile keeps the toolbox's "auto"."""
    import threading
    nlp, H, A, strong, t = kkt_system(two_link.with_horizon(3.0), "direct-shooting", 30)

    def pivot():
        return so.inertia_test(nlp, H, A, strong, t)["smallest_pivot"]
    auto = pivot()                          # no active bound: "auto" equilibrates
    with so.equilibration("never"):
        never = pivot()
        elsewhere = []
        th = threading.Thread(target=lambda: elsewhere.append(pivot()))
        th.start()
        th.join()
    with so.equilibration("always"):
        assert pivot() == auto
    assert never != auto and elsewhere == [auto] and pivot() == auto
    with pytest.raises(ValueError, match="sometimes"):
        with so.equilibration("sometimes"):
            pass
