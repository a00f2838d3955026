"""The peer backends (``scipy-bvp``, ``rockit``): labelled, skipped cleanly without their extra,
and reproducing the committed reference PIs (results/references.csv) to the accuracy of their
method at their default resolution.

The rockit tests need the ``[peers]`` extra (``rockit-meco``, in ``[test]`` so that CI runs
them) and are skipped with ``pytest.importorskip`` where it is missing.
"""
import math

import pytest

import ocp_toolbox as ot
from ocp_toolbox import references
from ocp_toolbox.backends import BACKENDS, rockit_peer
from ocp_toolbox.cli import main
from ocp_toolbox.commands.compare import compare
from ocp_toolbox.errors import InputError

from conftest import HELD_INERTIA, OMEGA, PROBLEMS, T_CONJUGATE, held  # noqa: E402

REFS = references.load()


def rel(sol, case):
    assert sol.converged, sol.message
    return abs(sol.pi / REFS[case].pi - 1)


# -- labelling and the missing extra --------------------------------------------------------------
def test_peers_are_registered_and_labelled():
    for name, requires in (("scipy-bvp", None), ("rockit", "peers")):
        cls = BACKENDS[name]
        assert cls.peer is True and cls.requires == requires
        assert cls.summary.startswith("peer: ")
        assert "nodes" not in cls.option_map()        # nodes is the resolution, not an option
    assert not any(getattr(BACKENDS[b], "peer", False) for b in
                   ("chfe", "qhfe", "collocation", "direct-shooting", "indirect-shooting"))


def test_rockit_without_the_extra_is_listed_and_refused_naming_it(monkeypatch, two_link,
                                                                problems_dir, capsys):
    monkeypatch.setattr(rockit_peer, "available", lambda: False)
    with pytest.raises(InputError, match=r"ocp-toolbox\[peers\]"):
        ot.solve(two_link, backend="rockit")
    with pytest.raises(InputError, match=r"ocp-toolbox\[peers\]"):
        rockit_peer.Rockit(two_link, 10, rockit_peer.Rockit.resolve_options({}))
    rows = compare(two_link, ["rockit", "chfe"])
    assert rows[0]["status"] == "refused" and "ocp-toolbox[peers]" in rows[0]["message"]
    assert rows[1]["converged"]
    assert main(["solve", str(problems_dir / "two_link.toml"), "--backend", "rockit"]) == 2
    assert "ocp-toolbox[peers]" in capsys.readouterr().err
    assert main(["backends", "rockit"]) == 0
    assert "peer: rockit" in capsys.readouterr().out


# -- scipy-bvp ------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["one_link-T1", "two_link-T1"])
def test_scipy_bvp_reproduces_the_references(one_link, two_link, case):
    """solve_bvp's tol bounds the relative residual of its cubic collocation polynomial, not
    the PI error: measured, tol = 1e-6 (default) gives 2.8e-9 (one_link) and 1.3e-9
    (two_link), tol = 1e-8 gives 2e-12 and 3e-13. The bounds are 4x those errors; J as an
    extra state (info["pi_state"]) has the same accuracy."""
    problem = one_link if case.startswith("one") else two_link
    default = ot.solve(problem, backend="scipy-bvp")
    assert rel(default, case) < 1.2e-8
    assert abs(default.info["pi_state"] / REFS[case].pi - 1) < 1.2e-8
    tight = ot.solve(problem, backend="scipy-bvp", tol=1e-8)
    assert rel(tight, case) < 1e-11
    assert default.info["mesh_nodes"] < tight.info["mesh_nodes"] <= 2000
    assert default.metrics["boundary_error"] < 1e-12


def test_scipy_bvp_from_a_direct_solution_on_a_longer_horizon(two_link):
    """From the cubic start solve_bvp does not converge at T = 3 s (the mesh grows to
    max_nodes: status 1, no PI); from its default start, a coarse collocation solution, it
    reaches the reference, as solvers of the optimality conditions need on long horizons."""
    problem = two_link.with_horizon(3.0)
    failed = ot.solve(problem, backend="scipy-bvp", start="cubic", max_nodes=2000)
    assert failed.status == 1 and failed.pi is None
    assert "maximum number of mesh nodes" in failed.message
    # max_nodes is solve_bvp's: it stopped the mesh at 2000, not at the default 10000
    assert failed.info["mesh_nodes"] <= 2000
    sol = ot.solve(problem, backend="scipy-bvp")
    assert sol.info["seed"]["nodes"] == 30 and "collocation" in sol.message
    assert rel(sol, "two_link-T3") < 1.2e-8
    seed = ot.solve(problem, backend="collocation", nodes=30)
    again = ot.solve(problem, backend="scipy-bvp", start=seed)      # the same, by hand
    assert again.pi == pytest.approx(sol.pi, rel=1e-13)


def test_scipy_bvp_max_nodes_from_a_file_is_solve_bvps(two_link):
    """A problem file's max_nodes for scipy-bvp is its option (solve_bvp's mesh cap), not the
    cap of pi_tol levels that it has none of (the file's value was taken and dropped)."""
    from ocp_toolbox.config import problem_from_dict
    import tomllib
    data = tomllib.loads((PROBLEMS / "two_link.toml").read_text())
    data["solver"] = {"backend": "scipy-bvp", "max_nodes": 3}
    sol = ot.solve(problem_from_dict(data, "capped.toml", base_dir=PROBLEMS))
    assert sol.status == 1 and "maximum number of mesh nodes" in sol.message


def test_scipy_bvp_options_are_checked(two_link):
    with pytest.raises(InputError, match="tol"):
        ot.solve(two_link, backend="scipy-bvp", tol=1e-10)    # below the rounding floor
    with pytest.raises(InputError, match="control_form"):
        ot.solve(two_link, backend="scipy-bvp", control_form="tensor")


@pytest.mark.parametrize("case", ["one_link-T1", "two_link-T1"])
def test_scipy_bvp_estimates_its_pi_error_by_a_solve_at_a_tenth_of_its_tol(one_link, two_link,
                                                                          case):
    """The difference from the solve at tol / 10, times 1.2, bounds the true error (module
    docstring: the difference alone was 0.85-0.99 of it); measured 1.15-1.18 times it here, so
    the upper bound 1.5 fails if the factor or the finer tol changes."""
    problem = one_link if case.startswith("one") else two_link
    sol = ot.solve(problem, backend="scipy-bvp")
    true = rel(sol, case)
    assert true <= sol.pi_error_estimate < 1.5 * true, (sol.pi_error_estimate, true)
    assert sol.error_estimate_method.startswith("the difference from the solve at tol = 1e-07")
    assert sol.error_estimate.shape == (sol.t.size - 1,)
    assert sol.minimality_detail.endswith("the same at tol = 1e-07")
    finest = ot.solve(problem, backend="scipy-bvp", tol=1e-9)
    assert finest.converged and finest.pi_error_estimate is None
    assert "below 1e-09" in finest.error_estimate_method
    with pytest.raises(InputError, match="no PI error estimate"):
        ot.solve(problem, backend="scipy-bvp", pi_tol=1e-6)


# -- rockit ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rockit():
    return pytest.importorskip("rockit")


@pytest.mark.parametrize("case", ["one_link-T1", "two_link-T1"])
def test_rockit_reproduces_the_references_at_its_default(rockit, one_link, two_link, case):
    """Default: DirectCollocation, Legendre degree 3, piecewise-linear torque, N = 40. The
    torque's approximation limits the PI error to O(h⁴): measured 2.2e-8 (one_link) and
    1.2e-7 (two_link) at N = 40, 16x those at N = 20 (2 of the 4 measured bounds below carry
    a factor 3 of margin)."""
    problem = one_link if case.startswith("one") else two_link
    sol = ot.solve(problem, backend="rockit", nodes=40)
    assert sol.info["method"] == "collocation"
    assert rel(sol, case) < 4e-7
    coarse = ot.solve(problem, backend="rockit", nodes=20)
    observed = math.log2(rel(coarse, case) / rel(sol, case))
    assert 3.5 < observed < 5.0
    assert sol.metrics["boundary_error"] < 1e-10
    assert abs(sol.info["nlp_cost"] / sol.pi - 1) < 1e-8     # rockit's J and the metrics' PI


@pytest.mark.parametrize("method,order,expected", [("collocation", 0, 2),
                                                   ("multiple-shooting", 1, 4)])
def test_rockit_orders_of_the_docstring(rockit, two_link, method, order, expected):
    """Piecewise-constant torque (rockit's default) gives O(h²) whatever the method; multiple
    shooting with RK4 and a piecewise-linear torque O(h⁴) (module docstring)."""
    e = [rel(ot.solve(two_link, backend="rockit", nodes=N, method=method,
                      control_order=order), "two_link-T1") for N in (20, 40)]
    assert expected - 0.3 < math.log2(e[0] / e[1]) < expected + 0.5, e


@pytest.mark.parametrize("options, order", [({}, 4), ({"control_order": 0}, 2),
                                            ({"control_order": 2}, 6),
                                            ({"control_order": 2, "degree": 2}, 4),
                                            ({"scheme": "radau", "degree": 2}, 3),
                                            ({"method": "multiple-shooting"}, 4),
                                            ({"method": "multiple-shooting",
                                              "integrator": "cvodes"}, None)])
def test_rockit_pi_order_follows_the_torque_and_the_method(options, order):
    from ocp_toolbox.backends.rockit_peer import Rockit
    assert Rockit.order_of_pi(Rockit.resolve_options(options)) == order


def test_rockit_estimates_its_pi_error_and_meets_pi_tol(rockit, two_link):
    """Richardson at order 4 against the solve at 2N: at N = 20 the true error is 2.0e-6
    (module docstring) and the estimate within a factor 2 of it; pi_tol = 1e-8 is met, as
    measured against the reference, and is the default resolution's contract at 1e-6."""
    sol = ot.solve(two_link, backend="rockit", nodes=20)
    true = rel(sol, "two_link-T1")
    assert 0.5 * true < sol.pi_error_estimate < 2.0 * true, (sol.pi_error_estimate, true)
    assert "order 4" in sol.error_estimate_method
    fine = ot.solve(two_link, backend="rockit", pi_tol=1e-8)
    assert fine.converged and fine.pi_error_estimate <= 1e-8
    assert rel(fine, "two_link-T1") <= 1e-8
    default = ot.solve(two_link, backend="rockit")
    assert default.pi_error_estimate <= 1e-6 and rel(default, "two_link-T1") <= 1e-6
    assert default.info["pi_tol"]["pi_tol"] == 1e-6


def test_rockit_pi_tol_below_what_ipopt_resolves_is_not_met(rockit, two_link):
    """pi_tol = 1e-11: at N = 512 IPOPT stops at its acceptable level, and again when restarted
    from that point, short of tol = 1e-10. That level's PI is off by more than pi_tol (about
    3e-9), yet it agreed with the coarser levels' prediction to under 1e-11, and pi_tol was
    "met". A level short of its tol now ends the ladder, not met (status 1), saying why."""
    sol = ot.solve(two_link, backend="rockit", pi_tol=1e-11)
    assert sol.status == 1 and sol.pi is None
    assert "stopped at IPOPT's acceptable level, short of its tol" in sol.message
    restart = sol.info["acceptable_restart"]
    assert restart["return_status"] == "Solved_To_Acceptable_Level"
    assert "restarted from that point" in sol.message
    assert abs(sol.metrics["pi"] / REFS["two_link-T1"].pi - 1) > 1e-11  # the claim was false


def test_rockit_torque_bounds_and_failures(rockit, two_link):
    import dataclasses

    import numpy as np
    bounded = dataclasses.replace(two_link, torque_max=np.array([14.0, 14.0]))
    sol = ot.solve(bounded, backend="rockit")
    assert sol.converged, sol.message
    u = sol.u(np.linspace(0.0, 1.0, 801))
    # u is piecewise linear, so the bound at the control grid holds everywhere; it is active
    assert np.max(np.abs(u[0])) == pytest.approx(14.0, abs=1e-6)
    assert sol.pi > REFS["two_link-T1"].pi * 1.01
    short = ot.solve(bounded, backend="rockit", max_iterations=3)
    assert short.status == 1 and short.pi is None and "Maximum_Iterations" in short.message
    # the Jacobi test of the path is that of the unconstrained problem: not applied here
    assert sol.minimality == "unknown"
    assert sol.minimality_detail.startswith("not tested: a torque bound is active along the path")
    assert short.minimality == "unknown" and "did not converge" in short.minimality_detail
    # a bound that the solution does not reach leaves the test to the path (max |u_1| = 18.6)
    loose = ot.solve(dataclasses.replace(two_link, torque_max=np.array([19.0, 19.0])),
                     backend="rockit")
    assert loose.minimality == "local-minimum", loose.minimality_detail


def test_rockit_reuses_its_transcription_in_a_sweep_of_T(rockit, two_link):
    """T is an ocp.parameter: a new T reuses the transcription. At T = 2 s and N = 80 the
    step is that of the default at T = 1 s, and so is the error bound (measured 1.3e-7)."""
    first = ot.solve(two_link.with_horizon(2.0), backend="rockit", nodes=80)
    second = ot.solve(two_link.with_horizon(2.0 + 1e-3), backend="rockit", nodes=80,
                      start=first)
    assert second.build_time_s == 0.0 and second.converged
    assert rel(first, "two_link-T2") < 4e-7


# -- minimality: the Jacobi test of the path ------------------------------------------------------
@pytest.mark.parametrize("backend", ["scipy-bvp", "rockit"])
def test_peers_are_tested_for_minimality_and_a_saddle_is_found(one_link, two_link, backend):
    """Both peers stop at the extremal near their start: from the straight start (the hold
    itself) at T = 2.9 s that is the saddle, whose conjugate point (exact: 1.8130 s) the test of
    the path locates within an element of its space (h = 2.9 / 116 s). At T = 1.5 s the hold
    is a minimum, and so is the two-link solution of the references."""
    if backend == "rockit":
        pytest.importorskip("rockit")
    sol = ot.solve(two_link, backend=backend)
    assert sol.minimality == "local-minimum", sol.minimality_detail
    assert "quintic Hermite space, N = 40" in sol.minimality_detail
    assert ot.solve(held(one_link, 1.5), backend=backend,
                    start="straight").minimality == "local-minimum"
    saddle = ot.solve(held(one_link, 2.9), backend=backend, start="straight")
    assert saddle.converged and saddle.pi == pytest.approx(
        0.5 * HELD_INERTIA * OMEGA ** 4 * 2.9, rel=1e-6)
    assert saddle.minimality == "not-a-minimum", saddle.minimality_detail
    cert = saddle.certificate.get()
    assert cert.data["morse_index"] == 1
    assert abs(cert.data["first_conjugate_point"] - T_CONJUGATE[0]) <= 2.9 / 116
    assert saddle.to_dict()["minimality"] == "not-a-minimum"


def test_a_peer_saddle_agrees_with_the_brute_force_check(one_link):
    from ocp_toolbox.minimality import brute_force
    saddle = ot.solve(held(one_link, 2.9), backend="scipy-bvp", start="straight")
    assert brute_force(saddle)["mu_min"] < 0
    minimum = ot.solve(held(one_link, 1.5), backend="scipy-bvp", start="straight")
    assert brute_force(minimum)["mu_min"] > 0


@pytest.mark.parametrize("backend, kwargs, key", [
    ("rockit", {"nodes": 10 ** 7}, "solver.nodes"),
    ("rockit", {"nodes": 10, "substeps": 10 ** 6}, "solver.substeps"),
    ("scipy-bvp", {"nodes": 10 ** 8}, "solver.nodes"),
    ("scipy-bvp", {"max_nodes": 10 ** 7}, "solver.max_nodes")])
def test_absurd_peer_sizes_are_refused_before_anything_is_built(two_link, backend, kwargs, key):
    """The size guards cover the peers too (rockit at substeps = 10⁶ grew past 6 GB before it
    was stopped; scipy-bvp at 10⁸ nodes ended in numpy's MemoryError)."""
    if backend == "rockit":
        pytest.importorskip("rockit")
    with pytest.raises(InputError, match=rf"\[{key}\]: backend '{backend}' .* would need about"):
        ot.solve(two_link, backend=backend, **kwargs)


def test_rockit_degree_beyond_casadis_collocation_is_refused(two_link):
    """CasADi's collocation_points stop at degree 9 (it raised from integration_tools.cpp)."""
    pytest.importorskip("rockit")
    with pytest.raises(InputError, match=r"\[solver.degree\]: expected a number <= 9"):
        ot.solve(two_link, backend="rockit", nodes=10, degree=10)


def test_rockits_history_is_ipopts_iterations(two_link):
    """It was empty, and the callback got one summary dict instead of the iterations."""
    pytest.importorskip("rockit")
    seen = []
    sol = ot.solve(two_link, backend="rockit", nodes=20, callback=seen.append)
    assert sol.converged and len(sol.history) == sol.niter + 1 == len(seen)
    assert sol.history[-1]["iteration"] == sol.niter
    assert sol.history[-1]["primal_infeasibility"] < 1e-8 and seen[0]["backend"] == "rockit"
