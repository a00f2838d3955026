"""The HFE/perturbation backend (CHFE, QHFE) against the reference values.

Reference values are ``results/references.csv`` (``ocp-toolbox reference``: two methods
independent of the backends, which agree to 5e-14 or better), rounded. The acceptance tolerance
2e-5 (relative) is well above the discretization error measured at these resolutions (PI error
~ h^4: 3e-6 for CHFE at N = 60 on two_link, T = 1; h^6 for QHFE)."""
import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.metrics import oscillation_period

PI_ONE_LINK_T1 = 8.34153491
PI_TWO_LINK_T1 = 32.0009123
PI_TWO_LINK_T3 = 16.86269
EXACT_PERIOD = 2.0607891710026305


@pytest.mark.parametrize("backend", ["chfe", "qhfe"])
def test_one_link_table1(one_link, backend):
    sol = ot.solve(one_link, backend=backend, nodes=50)
    assert sol.converged, sol.message
    assert abs(sol.pi / PI_ONE_LINK_T1 - 1) < 2e-5
    assert sol.metrics["boundary_error"] < 1e-12
    # residual norms (18)-(19) are small and QHFE's are smaller (Table 1's ordering)
    assert sol.f_m < 1e-3 and sol.f_c < 1e-2


def test_qhfe_residual_norms_below_chfe(one_link):
    c = ot.solve(one_link, backend="chfe", nodes=50)
    q = ot.solve(one_link, backend="qhfe", nodes=50)
    assert q.f_m < c.f_m / 100 and q.f_c < c.f_c / 100


@pytest.mark.parametrize("backend", ["chfe", "qhfe"])
def test_two_link_T1(two_link, backend):
    sol = ot.solve(two_link, backend=backend, nodes=60)
    assert sol.converged, sol.message
    assert abs(sol.pi / PI_TWO_LINK_T1 - 1) < 2e-5


@pytest.mark.parametrize("backend", ["chfe", "qhfe"])
def test_two_link_T3_experiment2(two_link, backend):
    p = two_link.with_boundary(T=3.0, qT=[1.1, 1.2])
    sol = ot.solve(p, backend=backend, nodes=60)
    assert sol.converged, sol.message
    assert abs(sol.pi / PI_TWO_LINK_T3 - 1) < 2e-5


def test_pendulum_period(pendulum):
    p = pendulum
    assert p.is_ivp
    errors = {}
    for backend in ("chfe", "qhfe"):
        sol = ot.solve(p, backend=backend, nodes=100)
        assert sol.converged, sol.message
        assert sol.pi is None and sol.f_c is None
        errors[backend] = abs(oscillation_period(sol) - EXACT_PERIOD)
    assert errors["chfe"] <= 1e-6
    assert errors["qhfe"] < errors["chfe"]


def test_max_iterations_reports_non_convergence(two_link):
    sol = ot.solve(two_link, backend="chfe", nodes=60, max_iterations=1, globalization="none")
    assert not sol.converged
    assert sol.status == 1 and sol.status_name == "max_iterations"
    assert "maximum number of iterations" in sol.message
    assert sol.niter == 1 and len(sol.history) == 1
    assert sol.pi is None and sol.f_m is None
    assert sol.to_dict()["pi"] is None


def test_newton_converges_quadratically(two_link):
    sol = ot.solve(two_link, backend="chfe", nodes=60)
    steps = [h["step_norm"] for h in sol.history]
    # from the third step on, each step is below a constant times the square of the previous
    for a, b in zip(steps[1:-1], steps[2:]):
        assert b < 10 * a**2 or b < 1e-13


def test_start_strategies_agree(two_link):
    base = ot.solve(two_link, backend="chfe", nodes=60)
    straight = ot.solve(two_link, backend="chfe", nodes=60, start="straight")
    armijo = ot.solve(two_link, backend="chfe", nodes=60, damping="armijo")
    splu = ot.solve(two_link, backend="chfe", nodes=60, linear_solver="splu")
    for other in (straight, armijo, splu):
        assert other.converged, other.message
        assert abs(other.pi - base.pi) < 1e-10 * base.pi
    t = np.linspace(0, 1, 17)
    np.testing.assert_allclose(splu.u(t), base.u(t), atol=1e-9)


def test_warm_start_from_other_backend_and_continuation(two_link):
    chfe = ot.solve(two_link, backend="chfe", nodes=60)
    warm = ot.solve(two_link, backend="qhfe", nodes=60, start=chfe)
    assert warm.converged and warm.niter <= 3
    cold = ot.solve(two_link, backend="qhfe", nodes=60)
    assert warm.niter < cold.niter
    assert abs(warm.pi - cold.pi) < 1e-10 * cold.pi
    # continuation in T: start T = 1.02 from the T = 1 solution, time-rescaled
    nxt = ot.solve(two_link.with_horizon(1.02), backend="chfe", nodes=60, start=chfe)
    assert nxt.converged and nxt.niter < cold.niter
    assert "rescaled" in nxt.info["start"]


def test_second_solve_reuses_the_transcription(two_link):
    from ocp_toolbox.backends import clear_cache
    clear_cache()
    first = ot.solve(two_link, backend="chfe", nodes=60)
    second = ot.solve(two_link.with_horizon(2.0), backend="chfe", nodes=60)
    assert first.build_time_s > 0
    assert second.build_time_s == 0 and second.info["reused_transcription"]


def test_solution_callables_shapes(two_link):
    sol = ot.solve(two_link, backend="qhfe", nodes=20)
    assert sol.q(0.5).shape == (2,)
    assert sol.ddu(np.linspace(0, 1, 7)).shape == (2, 7)
    np.testing.assert_allclose(sol.q(1.0), [0.8, 1.0], atol=1e-14)
    s = sol.sample([0.0, 0.5])
    assert set(s) == {"t", "q", "dq", "ddq", "u", "du", "ddu"}
    # QHFE carries q̈ at the nodes: the callable reproduces it
    np.testing.assert_allclose(sol.ddq(sol.t), sol.nodal["ddq"], atol=1e-10)


def test_euler_lagrange_form_gives_the_same_solution(two_link):
    cov = ot.solve(two_link, backend="qhfe", nodes=40, control_form="covariant")
    lag = ot.solve(two_link, backend="qhfe", nodes=40, control_form="euler_lagrange")
    assert cov.converged and lag.converged
    # both discretize the same continuous conditions: the difference is discretization error
    assert abs(cov.pi - lag.pi) < 1e-7 * cov.pi


def test_quintic_closure_end(two_link):
    start = ot.solve(two_link, backend="qhfe", nodes=40)
    end = ot.solve(two_link, backend="qhfe", nodes=40, quintic_closure="end")
    assert end.converged
    assert abs(end.pi - start.pi) < 1e-7 * start.pi


@pytest.mark.parametrize("backend,nodes", [("chfe", 25), ("qhfe", 9)])
def test_reading_the_pi_alone_computes_only_the_pi(two_link, backend, nodes):
    """``Solution.pi`` of a uniform Hermite solution takes the PI-only path (q and u on the
    metrics' grid, no residuals): the full set is not computed, the value equals the full
    evaluation's to rounding (the same grid and integrand), and it is kept when the full set is
    computed later, so a solution never reports two PIs."""
    from ocp_toolbox import metrics
    sol = ot.solve(two_link.with_horizon(1.7), backend=backend, nodes=nodes)
    pi = sol.pi
    assert not sol.metrics.computed
    full = metrics.evaluate(sol)["pi"]
    assert abs(pi - full) <= 4 * np.finfo(float).eps * abs(full)
    assert sol.metrics["f_m"] > 0 and sol.metrics.computed
    assert sol.metrics["pi"] == pi and sol.to_dict()["pi"] == pi


def test_pi_of_a_free_motion_is_none(pendulum):
    sol = ot.solve(pendulum, backend="chfe", nodes=20)
    assert sol.converged and sol.pi is None and sol.metrics["f_c"] is None


def test_a_resolution_too_coarse_for_the_horizon_says_so(two_link):
    """two_link at T = 10 s on 8 elements: the descent of the globalization converges, the
    polish at the backend's resolution cannot; the failure says the resolution may be the
    cause and what to give instead (100 elements solve it)."""
    problem = two_link.with_horizon(10.0)
    sol = ot.solve(problem, backend="chfe", nodes=8)
    assert not sol.converged and sol.pi is None
    assert "every polish failed: nodes = 8 (0.8 per second) may be too coarse for T = 10 s; " \
           "give more nodes, or pi_tol" in sol.message
    assert ot.solve(problem, backend="chfe", nodes=100).converged


@pytest.fixture
def no_probe(monkeypatch):
    """A context in which the Hermite backends have no probe (the Armijo attempt runs on the
    backend's own mesh only)."""
    from contextlib import contextmanager
    from ocp_toolbox.backends import globalization

    @contextmanager
    def disabled():
        with monkeypatch.context() as m:
            m.setattr(globalization, "_probe", lambda backend, problem, opts: None)
            yield
    return disabled


@pytest.mark.parametrize("name, T, nodes, skipped", [("two_link", 10.0, 400, True),
                                                    ("one_link", 60.0, 800, False)])
def test_the_armijo_attempt_is_probed_on_a_coarse_mesh_first(name, T, nodes, skipped, no_probe,
                                                               request):
    """Phase 1's Armijo attempt runs first on the probe (6 elements per second for chfe), and
    on the backend's mesh only where it converged there; either way the auto solve ends where
    it ends without the probe, to the bit. two_link at T = 10 s: the attempt stalls on both
    meshes (skipped on 400 elements); one_link at T = 60 s: it converges on both (made on
    800 elements too)."""
    problem = request.getfixturevalue(name).with_horizon(T)
    sol = ot.solve(problem, backend="chfe", nodes=nodes)
    with no_probe():
        plain = ot.solve(problem, backend="chfe", nodes=nodes)
    steps = sol.info["globalization"]["steps"]
    assert sol.converged and sol.minimality == "local-minimum" and sol.pi == plain.pi
    assert steps[1].startswith("Newton (armijo damping) from the linearized start on "
                               f"nodes = {int(6 * T)}, the probe: ")
    assert (steps[2] == "Newton (armijo damping) from the linearized start: skipped, as it "
                        "did not converge on the probe") == skipped
    assert sol.info["globalization"]["attempts"] == plain.info["globalization"]["attempts"] + \
        (0 if skipped else 1)
    assert not any("probe" in s for s in plain.info["globalization"]["steps"])


def test_no_probe_on_a_mesh_less_than_twice_the_probes(two_link):
    """At nodes below twice the probe's (chfe at T = 10 s: 120 against 60) the Armijo attempt
    runs on the backend's mesh directly."""
    sol = ot.solve(two_link.with_horizon(10.0), backend="chfe", nodes=110)
    assert not any("probe" in s for s in sol.info["globalization"]["steps"])
    assert sol.info["globalization"]["steps"][1].startswith(
        "Newton (armijo damping) from the linearized start: ")


def test_a_given_start_is_not_probed(two_link):
    """A start solution is not probed (projected on the probe's coarse mesh it is a worse start
    than on the backend's): from the T = 3 s solution at T = 10 s full steps diverge and the
    Armijo attempt runs on the backend's 400 elements directly."""
    start = ot.solve(two_link.with_horizon(3.0), backend="chfe", nodes=120)
    sol = ot.solve(two_link.with_horizon(10.0), backend="chfe", nodes=400, start=start)
    steps = sol.info["globalization"]["steps"]
    assert sol.converged and not any("probe" in s for s in steps)
    assert steps[0].startswith("Newton (none damping) from the given start (chfe): diverged")
    assert steps[1].startswith("Newton (armijo damping) from the given start (chfe): ")


def test_the_probe_skips_no_attempt_that_converges():
    """On the committed comparison (``python studies/probe_check.py``: every cold auto case of
    the stiffness study, the Armijo attempt on its probe and at the case's resolution) no case
    is missed: wherever the probe ran and failed, the attempt fails too. Each backend that
    globalizes has cases, and some attempts are skipped."""
    import csv
    from conftest import ROOT
    rows = list(csv.DictReader(open(ROOT / "results" / "probe_check" / "probe.csv",
                                    encoding="utf-8")))
    assert {r["backend"] for r in rows} == {"chfe", "qhfe", "indirect-shooting"}
    assert not [r for r in rows if r["outcome"] == "missed"]
    for r in rows:
        if r["outcome"] == "skipped":
            assert r["status"] != "converged" and r["probe_status"] != "converged"
            assert int(r["probe_steps"]) > 0
    assert all(any(r["outcome"] == "skipped" for r in rows if r["backend"] == b)
               for b in ("chfe", "qhfe", "indirect-shooting"))
