"""The Jacobi (conjugate-point) test of an extremal, against an exact case and a brute-force check.

The exact case: the one-link arm held horizontal. With q0 = qT = π/2 at rest, q(t) ≡ π/2 with
u ≡ M ω² is an extremal of (10) (cos q = 0 makes the control equation ü = 0). Its second
variation is δ²J[η] = M ∫ (η̈² − ω⁴ η²) dt, the energy of a clamped beam on a softening
foundation, whose Jacobi equation η'''' = ω⁴ η has a conjugate point where
cos(ω t) cosh(ω t) = 1: ω t = 4.7300, 7.8532, … So the hold is a local minimum for
T < 4.7300/ω = 1.8130 s, a saddle of Morse index 1 up to 7.8532/ω = 3.0100 s, of index 2 after.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.effort import Effort
from ocp_toolbox.minimality import brute_force, certify_path, second_variation

from conftest import HELD_INERTIA, OMEGA, T_CONJUGATE, held  # noqa: E402


@pytest.mark.parametrize("backend, rate", [("chfe", 40), ("qhfe", 20)])
@pytest.mark.parametrize("T, verdict, index", [(1.5, "local-minimum", None),
                                               (1.78, "local-minimum", None),
                                               (1.85, "not-a-minimum", 1),
                                               (2.9, "not-a-minimum", 1),
                                               (3.2, "not-a-minimum", 2)])
def test_the_held_arm_has_its_conjugate_points_where_the_beam_equation_puts_them(
        one_link, backend, rate, T, verdict, index):
    problem = held(one_link, T)
    # the hold is an exact solution of the collocated system too: one step from the straight
    # start (which is the hold) confirms it
    sol = ot.solve(problem, backend=backend, nodes=math.ceil(rate * T), start="straight",
                   globalization="none")
    assert sol.converged and sol.niter == 1
    assert sol.pi == pytest.approx(0.5 * HELD_INERTIA * OMEGA ** 4 * T, rel=1e-12)
    assert sol.minimality == verdict, sol.minimality_detail
    if index is not None:
        cert = sol.certificate.get()
        assert cert.data["morse_index"] == index
        # the first conjugate point, located to within an element or two of the exact one
        h = T / sol.nodes
        assert abs(cert.data["first_conjugate_point"] - T_CONJUGATE[0]) <= 2 * h
        assert "conjugate point lies near" in sol.minimality_detail


def test_the_margin_vanishes_at_the_conjugate_point(one_link):
    """μ, the smallest eigenvalue of δ²J relative to its Legendre term, goes to 0 as T approaches
    the conjugate point from below (linearly: it is a simple eigenvalue crossing zero)."""
    mus = []
    for T in (1.70, 1.75, 1.80):
        N = math.ceil(40 * T)
        X = np.zeros((N + 1, 2, 1))
        X[:, 0] = np.pi / 2
        cert = second_variation(held(one_link, T), X, N, 3)
        assert cert.verdict == "local-minimum"
        mus.append(cert.data["mu_min"])
    assert mus[0] > mus[1] > mus[2] > 0
    # linear extrapolation of μ(T) to zero lands on the exact conjugate point
    slope = (mus[2] - mus[0]) / 0.10
    assert 1.80 - mus[2] / slope == pytest.approx(T_CONJUGATE[0], abs=5e-3)


@pytest.mark.parametrize("T, negative", [(1.5, False), (2.9, True)])
def test_brute_force_agrees_on_the_held_arm(one_link, T, negative):
    sol = ot.solve(held(one_link, T), backend="qhfe", nodes=math.ceil(20 * T),
                   start="straight", globalization="none")
    bf = brute_force(sol)      # a random basis of the mode space: its exact Ritz value
    assert (bf["mu_min"] < 0) == negative, bf
    assert (sol.minimality == "not-a-minimum") == negative


def test_minima_of_the_two_link_arm_are_certified_and_brute_force_agrees(two_link):
    for T in (1.0, 5.0):
        sol = ot.solve(two_link.with_horizon(T), backend="chfe", nodes=int(40 * T))
        assert sol.converged and sol.minimality == "local-minimum", sol.minimality_detail
        bf = brute_force(sol, modes=8)
        assert bf["mu_min"] > 0 and bf["negative_directions"] == 0, bf


def test_a_verdict_that_changes_with_the_resolution_is_unknown(two_link):
    """two_link at T = 12 s: at N = 60 (a PI error estimate of about 1 %) the discrete
    extremal has a conjugate point, at twice that N the same extremal is a minimum, as at
    N = 480 (the stiffness study certifies it). The verdict says it is not resolved; at N = 80
    both resolutions agree."""
    problem = two_link.with_horizon(12.0)
    coarse = ot.solve(problem, backend="chfe", nodes=60)
    assert coarse.converged and coarse.certificate.get().verdict == "not-a-minimum"
    assert coarse.minimality == "unknown"
    detail = coarse.minimality_detail
    assert detail.startswith("not resolved: not-a-minimum at nodes = 60") and \
        "local-minimum at nodes = 120" in detail, detail
    assert 5e-3 < coarse.pi_error_estimate < 2e-2   # about 1 %; its solve is the check's
    finer = ot.solve(problem, backend="chfe", nodes=80)
    assert finer.converged and finer.minimality == "local-minimum"
    assert finer.minimality_detail.endswith("the same at nodes = 160"), finer.minimality_detail
    assert "(start: solution of descent (N = 60)" in finer.message


def test_a_finer_resolution_breaks_a_tie_with_a_coarser_level(two_link):
    """A pi_tol solve checks its verdict against its previous, coarser level; where they
    disagree, the solve at twice the returned resolution decides (ErrorEstimate.finer): the
    two finest resolutions agreeing confirm the verdict. two_link at T = 12 s, chfe: N = 60
    says not-a-minimum, N = 120 and N = 240 local-minimum."""
    from ocp_toolbox.solution import ErrorEstimate, Lazy
    problem = two_link.with_horizon(12.0)
    sols = {N: ot.solve(problem, backend="chfe", nodes=N) for N in (60, 120, 240)}
    assert sols[60].own_certificate().verdict == "not-a-minimum"
    sol = sols[120]

    def estimate(finer):
        return Lazy.of(ErrorEstimate(1e-3, "levels 60, 120", reference=sols[60],
                                     resolution="nodes = 120", reference_resolution="nodes = 60",
                                     finer=finer, finer_resolution="nodes = 240"))
    sol.estimate = estimate(None)                      # no tie-breaker: not resolved
    assert sol.minimality == "unknown"
    assert sol.minimality_detail.startswith("not resolved: local-minimum at nodes = 120")
    sol.estimate = estimate(Lazy.of(None))             # the finer solve failed: not resolved
    assert sol.minimality == "unknown"
    sol.estimate = estimate(Lazy.of(sols[240]))
    assert sol.minimality == "local-minimum", sol.minimality_detail
    assert "the same at nodes = 240; not-a-minimum at the coarser nodes = 60" in \
        sol.minimality_detail


@pytest.mark.slow
def test_a_long_shooting_pi_tol_solve_is_certified(two_link):
    """two_link at T = 50 s, indirect shooting with pi_tol = 1e-6: levels 1000, 2000 and 6228
    RK4 steps, the finer two on the 64 segments that the first level's chain needed (a level
    continues on its start's segments). The Jacobi test on the quintic space of 2000 elements
    finds no conjugate point at the last level and at the coarser one, each with a narrow
    margin (the smallest eigenvalue 1e-5 and 2e-8 of the Legendre term; on the single-shooting
    path of 2000 steps it found one near 48.4 s): a local minimum, confirmed at the coarser
    resolution, within the tolerance asked of the best-resolved minimum of the stiffness study
    (qhfe, N = 1000: 0.57462339)."""
    sol = ot.solve(two_link.with_horizon(50.0), backend="indirect-shooting", pi_tol=1e-6)
    assert sol.converged and sol.minimality == "local-minimum", sol.minimality_detail
    assert "the same at steps = 2000" in sol.minimality_detail
    levels = sol.info["pi_tol"]["levels"]
    assert [lv["resolution"] for lv in levels[:2]] == [1000, 2000] and len(levels) == 3
    assert sol.info["segments"] == 64
    assert abs(sol.pi / 0.57462339 - 1) < 1e-6


def test_the_test_applies_to_any_backends_path(two_link):
    """Indirect shooting's path, through a quintic space, gives the CHFE verdict."""
    sol = ot.solve(two_link, backend="indirect-shooting", globalization="none")
    assert sol.converged
    assert certify_path(sol).verdict == "local-minimum" == sol.minimality


def test_the_smallest_spaces_get_a_verdict_or_say_why_not(two_link, one_link):
    """One cubic element has no free unknowns (the boundary values fix its path): nothing to
    test, "unknown" with the reason (the eigenvalue solver used to raise); one_link on two
    elements has two free unknowns, the fewest ARPACK takes."""
    sol = ot.solve(two_link, backend="chfe", nodes=1)
    assert sol.converged and sol.minimality == "unknown"
    assert "no free unknowns" in sol.minimality_detail and "minimality" in sol.to_dict()
    two = ot.solve(one_link, backend="chfe", nodes=2)
    assert two.converged and two.minimality == "local-minimum"


def test_no_verdict_without_convergence(two_link):
    sol = ot.solve(two_link.with_horizon(6.0), backend="chfe", nodes=240, max_iterations=2,
                   globalization="none")
    assert not sol.converged
    assert sol.minimality == "unknown" and "did not converge" in sol.minimality_detail
    assert sol.to_dict()["minimality"] == "unknown"


def test_effort_derivatives_match_finite_differences(two_link):
    """∇J_h and the banded ∇²J_h of the Hermite effort (the engine of the test and of the
    descent; the test's own Hessian-only evaluation is the same matrix) against central
    differences; step 1e-6 gives ~1e-8 truncation."""
    rng = np.random.default_rng(4)
    for degree in (3, 5):
        E = Effort(two_link.with_horizon(3.0), 10, degree)
        x = E.boundary()
        x[E.st.free] = 0.1 * rng.standard_normal(E.st.n_free)
        J, G, H = E.derivatives(x)
        np.testing.assert_array_equal(E.hessian(x), H)      # the test's Hessian-only path
        n, kd = E.st.n_free, E.st.kd
        dense = np.zeros((n, n))
        for r in range(kd + 1):
            idx = np.arange(n - r)
            dense[idx + r, idx] = dense[idx, idx + r] = H[r, :n - r]
        eps = 1e-6
        for i in (0, n // 2, n - 1):
            e = np.zeros(n)
            e[i] = eps
            fd = (E.value(E.retract(x, e)) - E.value(E.retract(x, -e))) / (2 * eps)
            assert fd == pytest.approx(G[i], rel=1e-6, abs=1e-6)
            col = (E.derivatives(E.retract(x, e))[1] - E.derivatives(E.retract(x, -e))[1]) / (2 * eps)
            np.testing.assert_allclose(dense[:, i], col, rtol=1e-5, atol=1e-6 * np.abs(col).max())


def test_effort_of_an_extremal_is_its_pi(two_link):
    """J_h at the CHFE solution's path, with u eliminated, is the PI to the discretization."""
    sol = ot.solve(two_link, backend="qhfe", nodes=30)
    X = np.stack([sol.nodal[k] for k in ("q", "dq", "ddq")]).transpose(2, 0, 1)
    E = Effort(two_link, 30, 5)
    assert E.value(E.from_nodal(X)) == pytest.approx(sol.pi, rel=1e-6)


def test_the_morse_index_is_the_count_of_negative_eigenvalues():
    """negative_eigenvalues (Sylvester's inertia of a sparse LDLᵀ) gives LAPACK's eigenvalue
    count on indefinite band matrices, also where the LDLᵀ without pivoting breaks down (a zero
    leading pivot: the eigenvalue count is used then)."""
    from scipy.linalg import eigvals_banded
    from ocp_toolbox.minimality import negative_eigenvalues
    rng = np.random.default_rng(5)
    for n, kd, shift in [(40, 3, 0.0), (600, 11, 2.5), (900, 7, 1.0)]:
        ab = rng.normal(size=(kd + 1, n))
        ab[0] += shift
        ab[0, 0] = 0.0 if n == 40 else ab[0, 0]            # a zero first pivot
        count = eigvals_banded(ab, lower=True, select="v", select_range=(-np.inf, 0.0)).size
        assert 0 < count < n and negative_eigenvalues(ab) == count
