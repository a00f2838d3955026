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
    sol = ot.solve(problem, backend="scipy-bvp")
    assert sol.info["seed"]["nodes"] == 30 and "collocation" in sol.message
    assert rel(sol, "two_link-T3") < 1.2e-8
    seed = ot.solve(problem, backend="collocation", nodes=30)
    again = ot.solve(problem, backend="scipy-bvp", start=seed)      # the same, by hand
    assert again.pi == pytest.approx(sol.pi, rel=1e-13)


def test_scipy_bvp_options_are_checked(two_link):
    with pytest.raises(InputError, match="tol"):
        ot.solve(two_link, backend="scipy-bvp", tol=1e-10)    # below the rounding floor
    with pytest.raises(InputError, match="control_form"):
        ot.solve(two_link, backend="scipy-bvp", control_form="tensor")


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
    sol = ot.solve(problem, backend="rockit")
    assert sol.nodes == 40 and sol.info["method"] == "collocation"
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


def test_rockit_reuses_its_transcription_in_a_sweep_of_T(rockit, two_link):
    """T is an ocp.parameter: a new T reuses the transcription. At T = 2 s and N = 80 the
    step is that of the default at T = 1 s, and so is the error bound (measured 1.3e-7)."""
    first = ot.solve(two_link.with_horizon(2.0), backend="rockit", nodes=80)
    second = ot.solve(two_link.with_horizon(2.0 + 1e-3), backend="rockit", nodes=80,
                      start=first)
    assert second.build_time_s == 0.0 and second.converged
    assert rel(first, "two_link-T2") < 4e-7
