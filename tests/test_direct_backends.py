"""The direct backends (collocation, direct-shooting): reference values, rates, bounds, failures.

Reference values are those of ``results/references.csv`` (``ocp-toolbox reference``), rounded
to 9 (one_link: 8.34153491, ±6e-10 relative), 9 (two_link T = 1) and 7 (two_link T = 3:
16.86269, ±3e-7 relative) significant digits. The tolerances below are set from the errors measured
at each setting (quoted next to each test), with a margin, not from the 1e-4 acceptance level.
"""
import dataclasses

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends import BACKENDS, clear_cache
from ocp_toolbox.backends._ipopt import map_status
from ocp_toolbox.equations import optimality_conditions
from ocp_toolbox.errors import InputError

PI_ONE_LINK_T1 = 8.34153491
PI_TWO_LINK_T1 = 32.0009123
PI_TWO_LINK_T3 = 16.86269
DIRECT = ("collocation", "direct-shooting")


def defaults(backend):
    # the shipped files set [solver] nodes for chfe; "defaults" means the backend's own
    return BACKENDS[backend].default_nodes


def rel(pi, ref):
    return abs(pi / ref - 1)


# -- reference values at the defaults -------------------------------------------------------------
@pytest.mark.parametrize("backend", DIRECT)
def test_reference_pi_at_defaults(one_link, two_link, backend):
    # measured at the defaults: collocation 6e-10 and 4e-10 (the references' rounding),
    # direct-shooting 1.0e-9 and 1.4e-8
    for problem, ref in ((one_link, PI_ONE_LINK_T1), (two_link, PI_TWO_LINK_T1)):
        sol = ot.solve(problem, backend=backend, nodes=defaults(backend))
        assert sol.converged, sol.message
        assert sol.info["return_status"] == "Solve_Succeeded"
        assert rel(sol.pi, ref) < 1e-7
        assert rel(sol.info["nlp_cost"], ref) < 1e-7
        assert sol.metrics["boundary_error"] < 1e-12


@pytest.mark.parametrize("backend", DIRECT)
def test_two_link_T3_experiment2(two_link, backend):
    # measured: collocation -1.6e-7, direct-shooting +1.0e-6 (RK4 error grows with T at fixed N)
    p = two_link.with_boundary(T=3.0, qT=[1.1, 1.2])
    sol = ot.solve(p, backend=backend, nodes=defaults(backend))
    assert sol.converged, sol.message
    assert rel(sol.pi, PI_TWO_LINK_T3) < 5e-6


# -- the settings table of the README (PI within 1e-6 of the reference) ----------------------------
SETTINGS_1E6 = [
    ("collocation", 40, {"scheme": "legendre", "degree": 2}),
    ("collocation", 10, {"scheme": "legendre", "degree": 3}),
    ("collocation", 10, {"scheme": "legendre", "degree": 4}),
    ("collocation", 20, {"scheme": "radau", "degree": 3}),
    ("collocation", 10, {"scheme": "radau", "degree": 4}),
    ("direct-shooting", 20, {"substeps": 4}),
    ("direct-shooting", 40, {"substeps": 2}),
]


@pytest.mark.parametrize("backend,nodes,options", SETTINGS_1E6)
def test_settings_reaching_1e6(one_link, two_link, backend, nodes, options):
    for problem, ref in ((one_link, PI_ONE_LINK_T1), (two_link, PI_TWO_LINK_T1)):
        sol = ot.solve(problem, backend=backend, nodes=nodes, **options)
        assert sol.converged, sol.message
        assert rel(sol.pi, ref) < 1e-6, (problem.name, sol.pi)


@pytest.mark.parametrize("backend,options,order", [
    ("collocation", {"scheme": "legendre", "degree": 2}, 4.0),   # h^(2d)   (measured 4.0)
    ("collocation", {"scheme": "radau", "degree": 2}, 3.0),      # h^(2d-1) (measured 3.0-3.1)
    ("collocation", {"scheme": "legendre", "degree": 1}, 2.0),   # midpoint (measured 1.99)
    ("direct-shooting", {"substeps": 2}, 4.0),                   # RK4      (measured 4.0)
])
def test_pi_convergence_order(two_link, backend, options, order):
    errs = [rel(ot.solve(two_link, backend=backend, nodes=N, **options).pi, PI_TWO_LINK_T1)
            for N in (10, 20)]
    assert abs(np.log2(errs[0] / errs[1]) - order) < 0.3, errs


def test_viscous_friction_agrees_with_optimality_conditions():
    """With friction the direct backends (forward dynamics with F_v q̇) and QHFE on the
    Euler–Lagrange form of (10b) solve the same problem; measured PI 37.2562641 with relative
    differences 5e-11 (collocation) and 9e-9 (direct-shooting) to QHFE, N = 60."""
    from conftest import PROBLEMS
    p = ot.load_problem(PROBLEMS / "two_link.toml",
                        overrides={"robot.viscous_friction": [0.5, 0.3]})
    ref = ot.solve(p, backend="qhfe", nodes=60)
    assert ref.converged
    for backend in DIRECT:
        sol = ot.solve(p, backend=backend, nodes=defaults(backend))
        assert sol.converged, sol.message
        assert rel(sol.pi, ref.pi) < 1e-7
    assert rel(ref.pi, PI_TWO_LINK_T1) > 0.1          # friction changes the problem


# -- the trajectories ------------------------------------------------------------------------------
def test_collocation_trajectories(two_link):
    N = 20
    sol = ot.solve(two_link, backend="collocation", nodes=N)
    assert sol.converged
    np.testing.assert_allclose(sol.breakpoints, np.linspace(0, 1, N + 1), atol=1e-15)
    # at the collocation points the polynomials satisfy the motion equations (2) exactly
    tc = sol.info["t_collocation"]
    oc = optimality_conditions(two_link.model)
    r = np.asarray(oc.mapped("motion_residual", tc.size)(sol.jet(tc)))
    assert np.max(np.abs(r)) < 1e-9
    np.testing.assert_allclose(sol.u(tc), sol.info["u_collocation"], atol=1e-10)
    # u̇ is the derivative of u (a polynomial per interval): check by a central difference
    t, e = np.array([0.123, 0.517]), 1e-6
    np.testing.assert_allclose(sol.du(t), (sol.u(t + e) - sol.u(t - e)) / (2 * e), atol=1e-5)


def test_shooting_control_is_c1(two_link):
    sol = ot.solve(two_link, backend="direct-shooting", nodes=10)
    assert sol.converged
    tk, e = sol.t[1:-1], 1e-9
    np.testing.assert_allclose(sol.u(tk - e), sol.u(tk + e), atol=1e-6)
    np.testing.assert_allclose(sol.du(tk - e), sol.du(tk + e), atol=1e-5)
    # the interpolated state follows the integrated one: small motion residual everywhere
    assert sol.f_m < 1e-3


# -- torque bounds ---------------------------------------------------------------------------------
def _bounded(problem, tmax):
    return dataclasses.replace(problem, torque_max=np.asarray(tmax, dtype=float))


def _u_where_bounded(sol):
    """u at the points where the backend imposes the bounds (see the module docstrings)."""
    if sol.backend == "collocation":
        return sol.info["u_collocation"]
    N, M = sol.nodes, sol.info["substeps"]
    return sol.u(np.linspace(0.0, sol.T, 2 * M * N + 1))   # nodes and RK4 stage times


@pytest.mark.parametrize("backend", DIRECT)
def test_active_torque_bounds(two_link, backend):
    free = ot.solve(two_link, backend=backend, nodes=20)
    # unconstrained max |u| is 18.6 and 2.1 N m; [10, 10] makes the first bound active
    sol = ot.solve(_bounded(two_link, [10.0, 10.0]), backend=backend, nodes=20)
    assert sol.converged, sol.message
    umax = np.max(np.abs(_u_where_bounded(sol)), axis=1)
    # IPOPT relaxes bounds by bound_relax_factor = 1e-8 (relative)
    assert np.all(umax <= 10.0 * (1 + 1e-7)), umax
    assert umax[0] > 10.0 * (1 - 1e-6)                  # the bound is active
    assert sol.pi > free.pi * 1.5                       # measured 128.2 against 32.0


@pytest.mark.parametrize("backend", DIRECT)
def test_infeasible_bounds_reported(two_link, backend):
    sol = ot.solve(_bounded(two_link, [1.0, 1.0]), backend=backend, nodes=10)
    assert not sol.converged
    assert sol.status == 4 and sol.status_name == "infeasible"
    assert sol.info["return_status"] == "Infeasible_Problem_Detected"
    assert "Infeasible_Problem_Detected" in sol.message
    assert sol.pi is None


def test_hfe_refuses_torque_bounds(two_link):
    with pytest.raises(InputError, match="torque_max"):
        ot.solve(_bounded(two_link, [10.0, 10.0]), backend="chfe")


@pytest.mark.parametrize("backend", DIRECT)
def test_ivp_refused(backend, pendulum):
    with pytest.raises(InputError, match="qT"):
        ot.solve(pendulum, backend=backend)


# -- starts, reuse, iterations ---------------------------------------------------------------------
@pytest.mark.parametrize("backend", DIRECT)
def test_warm_start_from_chfe(two_link, backend):
    p = two_link.with_boundary(T=3.0, qT=[1.1, 1.2])
    N = defaults(backend)
    cold = ot.solve(p, backend=backend, nodes=N)
    chfe = ot.solve(p, backend="chfe", nodes=60)
    warm = ot.solve(p, backend=backend, nodes=N, start=chfe)
    assert cold.converged and chfe.converged and warm.converged
    assert "chfe" in warm.message
    # the same minimum (measured cold 16-18 iterations, warm 2-3)
    assert abs(warm.pi - cold.pi) < 1e-9 * cold.pi
    assert warm.niter < cold.niter / 2


@pytest.mark.parametrize("backend", DIRECT)
def test_continuation_in_T_reuses_the_solver(two_link, backend):
    clear_cache()
    first = ot.solve(two_link, backend=backend, nodes=12)
    second = ot.solve(two_link.with_horizon(1.3), backend=backend, nodes=12, start=first)
    assert first.build_time_s > 0
    assert second.build_time_s == 0 and second.info["reused_transcription"]
    assert second.converged and second.T == 1.3
    assert "T = 1 s, rescaled" in second.info["start"]
    # the rescaled start is already close: fewer iterations than from the cubic
    assert second.niter <= ot.solve(two_link.with_horizon(1.3), backend=backend, nodes=12).niter


@pytest.mark.parametrize("backend", DIRECT)
def test_max_iterations_reported(two_link, backend):
    sol = ot.solve(two_link.with_horizon(3.0), backend=backend, nodes=10, max_iterations=2)
    assert not sol.converged and sol.status == 1
    assert "Maximum_Iterations_Exceeded" in sol.message and sol.niter == 2
    assert sol.pi is None


@pytest.mark.parametrize("backend", DIRECT)
def test_callback_and_history(two_link, backend):
    seen = []
    sol = ot.solve(two_link, backend=backend, nodes=10, callback=seen.append)
    assert sol.converged
    assert len(seen) == len(sol.history) == sol.niter + 1      # IPOPT's iteration 0 included
    assert seen[-1]["backend"] == backend and seen[-1]["iteration"] == sol.niter
    assert abs(seen[-1]["objective"] - sol.info["nlp_cost"]) < 1e-9 * sol.pi


def test_status_mapping():
    assert map_status("Solve_Succeeded") == 0
    assert map_status("Solved_To_Acceptable_Level") == 0
    assert map_status("Solved_To_Acceptable_Level", acceptable=False) == 5
    assert map_status("Infeasible_Problem_Detected") == 4
    assert map_status("Maximum_Iterations_Exceeded") == 1
    assert map_status("Error_In_Step_Computation") == 2
    assert map_status("Diverging_Iterates") == 3
    assert map_status("Restoration_Failed") == 5


def test_bad_options(two_link):
    with pytest.raises(InputError, match="substeps"):
        ot.solve(two_link, backend="direct-shooting", substeps=1)
    with pytest.raises(InputError, match="scheme"):
        ot.solve(two_link, backend="collocation", scheme="lobatto")
    with pytest.raises(InputError, match="start"):
        ot.solve(two_link, backend="collocation", start="linearized")


@pytest.mark.parametrize("backend", DIRECT)
def test_an_acceptable_point_is_restarted_from(two_link, backend):
    # tol = 1e-16 is below the rounding floor: IPOPT stops at the acceptable level, the
    # restart from that point too, and the solve reports both runs as one
    seen = []
    sol = ot.solve(two_link, backend=backend, nodes=20, tol=1e-16, callback=seen.append)
    info = sol.info["acceptable_restart"]
    assert sol.converged and sol.info["return_status"] == "Solved_To_Acceptable_Level"
    assert sol.niter == info["first"] + info["restart"] and info["restart"] >= 1
    assert "restarted from that point: Solved_To_Acceptable_Level" in sol.message
    assert [e["iteration"] for e in seen] == list(range(sol.niter + 1))
    assert rel(sol.pi, PI_TWO_LINK_T1) < 1e-6
    plain = ot.solve(two_link, backend=backend, nodes=20)
    assert "acceptable_restart" not in plain.info and "restarted" not in plain.message


@pytest.mark.slow
def test_an_acceptable_crawl_is_solved_by_the_restart():
    # one_link, direct shooting, T = 100 s, N = 1000 from the cubic: IPOPT stops acceptable
    # after 257 iterations at PI 3.9505 (an indefinite KKT inertia); the restart from there
    # succeeds at PI 3.94702, which the solve at N = 2000 (3.94701, estimate below 1e-6)
    # confirms, and the inertia certifies a local minimum at both resolutions
    problem = ot.load_problem("studies/problems/one_link.toml").with_horizon(100.0)
    sol = ot.solve(problem, backend="direct-shooting", nodes=1000)
    assert sol.converged and sol.info["return_status"] == "Solve_Succeeded"
    restart = sol.info["acceptable_restart"]
    assert restart["return_status"] == "Solve_Succeeded"
    assert 5e-4 < restart["acceptable_cost"] / sol.info["nlp_cost"] - 1 < 2e-3
    assert sol.minimality == "local-minimum", sol.minimality_detail
    assert "the same at nodes = 2000" in sol.minimality_detail
    assert sol.pi_error_estimate < 1e-5


def test_a_failed_restart_keeps_the_acceptable_point():
    from ocp_toolbox.backends._ipopt import _restart, restart_note
    first = {"x": np.array([1.0, 2.0]), "f": 3.0}

    class Failing:
        def __init__(self, status=None):
            self.status = status

        def __call__(self, x0, **args):
            assert np.array_equal(x0, first["x"])
            if self.status is None:
                raise RuntimeError("Error in Function::call for 'nlp_f'\nmore")
            return {"x": np.array([np.nan, 0.0])}

        def stats(self):
            return {"return_status": self.status, "iter_count": 7,
                    "iterations": {"obj": [1.0] * 8}}

    for solver, said in ((Failing(), "exception: Error in Function::call for 'nlp_f' after 0"),
                         (Failing("Restoration_Failed"), "Restoration_Failed after 7")):
        res, status, history, record = _restart(solver, first, 30, {})
        text = restart_note(record)
        assert res is first and status == "Solved_To_Acceptable_Level"
        assert said in text and text.endswith("the acceptable point kept")
    assert [e["iteration"] for e in history] == list(range(31, 38))
