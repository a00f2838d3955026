"""The excursion search of ``globalization = "lowest"``: descents from the boundary cubic with one
joint taken once round and back.

Every other search starts from the boundary cubic and ends in a basin next to it. On the first
three joints of the UR5 the lower minima swing a joint through a full turn (``python
studies/excursion_starts.py``: nine certified minima at T = 10 s, PI 12.73 to 92.05); a descent
on the coarsest mesh from each excursion start screens them at little cost, and the chain
continues from the lowest."""
from __future__ import annotations

import math
import types

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends.descent import (EXCURSION_AMPLITUDES, EXCURSION_WINDOWS,
                                          excursion_path, revolute_joints)
from ocp_toolbox.backends.globalization import EVENT_KEYS
from ocp_toolbox.backends.starts import boundary_cubic
from ocp_toolbox.models.urdf import UrdfModel


@pytest.fixture(scope="module")
def ur5_arm3():
    from pathlib import Path
    return ot.load_problem(Path(__file__).resolve().parents[1] / "studies" / "problems"
                           / "ur5_arm3.toml")


def test_an_excursion_keeps_the_boundary_values_and_turns_one_joint(two_link):
    """q and q̇ at 0 and T are the boundary values; inside its window joint j is the cubic plus
    a (1 − cos 2πs)/2 (a full turn at the window's middle), the other joint is the cubic."""
    p = two_link.with_boundary(T=2.0)
    path = excursion_path(p, 20, 0, 2 * math.pi, (0.0, 0.3))
    f = path.interpolant
    b = p.boundary
    for t, q, v in ((0.0, b.q0, b.v0), (2.0, b.qT, b.vT)):
        assert np.allclose(f(np.array([t]), 0)[:, 0], q, atol=1e-12)
        assert np.allclose(f(np.array([t]), 1)[:, 0], v, atol=1e-12)
    t = np.array([0.3, 1.2])                  # the window's middle (a node), and outside it
    cubic = boundary_cubic(p, t)[0]
    q = f(t, 0)
    assert q[0, 0] - cubic[0, 0] == pytest.approx(2 * math.pi, rel=1e-12)
    assert np.allclose(q[1], cubic[1], atol=1e-12) and q[0, 1] == pytest.approx(cubic[0, 1])


def test_only_turning_joints_go_on_excursions(tmp_path):
    """A URDF model's prismatic joints get no excursion; a model without a joint tree (the
    built-in planar arms) turns every joint."""
    from test_urdf import mixed_urdf
    model = UrdfModel(str(mixed_urdf(tmp_path)))
    kinds = {j["v"]: j["kind"] for j in model.tree}
    turning = revolute_joints(types.SimpleNamespace(model=model, n=model.dof))
    assert turning == sorted(v for v, k in kinds.items() if k != "prismatic")
    assert len(turning) == model.dof - 2                       # j3, j4 are prismatic
    planar = types.SimpleNamespace(model=object(), n=3)
    assert revolute_joints(planar) == [0, 1, 2]


def test_lowest_returns_the_excursion_search_minimum_on_the_ur5_arm(ur5_arm3):
    """T = 5 s, qhfe N = 400: auto and lowest's other searches end on the certified minimum of
    PI 68.199. The screen's lowest start (joint 3 once round over the first 30 %) descends to
    J_h = 31.9 on 13 elements against the cubic's 68.2, and the search from it ends on a
    certified minimum of PI 29.251; the shoulder's lowest start (joint 2 once round over the
    whole horizon) descends to 55.7 only, but the search from it ends on one of 13.1216, the
    lowest that results/lowest_minimum/excursions.md knows at 5 s, which lowest returns."""
    p = ur5_arm3.with_horizon(5.0)
    auto = ot.solve(p, backend="qhfe", nodes=400)
    low = ot.solve(p, backend="qhfe", nodes=400, globalization="lowest")
    assert auto.minimality == "local-minimum" and auto.pi == pytest.approx(68.19925, rel=1e-6)
    assert low.minimality == "local-minimum" and low.pi == pytest.approx(13.12158, rel=1e-6)
    events = low.info["globalization"]["events"]
    screen = [e for e in events if e["event"] == "screen"]
    assert len(screen) == 1 and set(screen[0]) == {"event", "note", *EVENT_KEYS["screen"]}
    assert screen[0]["searched"] and screen[0]["starts"] == 3 * len(EXCURSION_AMPLITUDES) * \
        len(EXCURSION_WINDOWS)
    assert screen[0]["J_h"] < 0.5 * screen[0]["cubic_J_h"]
    shoulder = "joint 2 -2π over 0-1 T"
    assert screen[0]["followed"] == [screen[0]["best"], shoulder]
    lowest = [e for e in events if e["event"] == "lowest"][-1]
    assert lowest["returned"] == f"excursion descent ({shoulder})"
    assert lowest["compared"][f"excursion descent ({shoulder})"] == low.pi
    assert lowest["compared"]["excursion descent"] == pytest.approx(29.25129, rel=1e-6)
    assert lowest["compared"]["descent"] == pytest.approx(auto.pi, rel=1e-9)
    assert f"(from the excursion {shoulder})" in low.message
    assert any("(from the excursion" in e["label"] for e in events if e["event"] == "attempt")
    # auto has no screen
    assert not any(e["event"] == "screen" for e in auto.info["globalization"]["events"])


def test_a_ladder_level_runs_lowest_without_the_excursion_search(ur5_arm3):
    """Within ``without_excursions`` (the levels of a pi_tol ladder after the first, whose
    resolutions certify an excursion's minimum too late: globalization.without_excursions),
    lowest has no screen and returns what its other searches find: at T = 5 s, N = 400, the
    68.199 minimum instead of the excursion search's 29.251."""
    from ocp_toolbox.backends.globalization import without_excursions
    p = ur5_arm3.with_horizon(5.0)
    with without_excursions():
        low = ot.solve(p, backend="qhfe", nodes=400, globalization="lowest")
    assert low.minimality == "local-minimum" and low.pi == pytest.approx(68.19925, rel=1e-6)
    events = low.info["globalization"]["events"]
    assert not any(e["event"] == "screen" for e in events)
    assert "excursion descent" not in [e for e in events if e["event"] == "lowest"][-1][
        "compared"]


def test_the_six_joint_ur5_lowest_with_fixed_n_and_with_pi_tol():
    """The 6-joint UR5 (ur5.toml, T = 2 s): qhfe N = 40 with lowest returns the excursion
    search's certified minimum of PI 37.104, half auto's 77.223.
    With pi_tol = 1e-6 and no N, the ladder's first level (6 elements) is too coarse to certify
    it and the later levels leave the excursion search out, so the ladder meets pi_tol on
    auto's minimum at 30 elements; the excursion search alone at that level
    (globalization.only_excursions) certifies 37.104 there, and the ladder starts again on it,
    to the same minimum as the fixed N."""
    from pathlib import Path
    p = ot.load_problem(Path(__file__).resolve().parents[1] / "studies" / "problems"
                        / "ur5.toml")
    auto = ot.solve(p, backend="qhfe", nodes=40)
    low = ot.solve(p, backend="qhfe", nodes=40, globalization="lowest")
    assert auto.minimality == "local-minimum" and auto.pi == pytest.approx(77.2234, rel=1e-4)
    assert low.minimality == "local-minimum" and low.pi == pytest.approx(37.1040, rel=1e-4)
    lowest = [e for e in low.info["globalization"]["events"] if e["event"] == "lowest"][-1]
    assert lowest["returned"] == "excursion descent"
    ladder = ot.solve(p, backend="qhfe", pi_tol=1e-6, globalization="lowest")
    assert ladder.converged and ladder.minimality == "local-minimum"
    record = ladder.info["pi_tol"]
    assert record["met"] and record["restarted_at"] == [30]
    assert "the excursion search after the ladder met pi_tol" in record["restarts"][0]
    # the same minimum: N = 40 is 4.5e-6 above the ladder's (met at 90 elements, estimate
    # 2e-9), the error of order 6 at 40 elements
    assert 0.0 < (low.pi - ladder.pi) / ladder.pi < 1e-5 and record["estimate"] < 1e-6
    assert ladder.pi == pytest.approx(37.104006, rel=1e-6)


def test_the_final_excursion_search_keeps_the_met_ladder_where_its_rival_fails(monkeypatch):
    """Where the ladder restarted on the final excursion search's minimum does not meet pi_tol
    (here: max_nodes leaves it one level), the ladder that met pi_tol is returned, converged,
    with the rival's PI and the reason in its message and info."""
    from pathlib import Path
    p = ot.load_problem(Path(__file__).resolve().parents[1] / "studies" / "problems"
                        / "ur5.toml")
    ladder = ot.solve(p, backend="qhfe", pi_tol=1e-6, globalization="lowest", max_nodes=40)
    assert ladder.converged and ladder.pi == pytest.approx(77.2234, rel=1e-4)
    record = ladder.info["pi_tol"]
    assert record["met"] and "restarted_at" not in record
    rival = record["unmet_rival"]
    assert rival["resolution"] == 30 and rival["pi"] == pytest.approx(37.104, rel=1e-4)
    assert "exceeds max_nodes = 40" in rival["stop"]
    assert "whose ladder did not meet pi_tol" in ladder.message
    # the call's time counts the rival's levels too, each solve once
    spent = [lv["solve_time_s"] for lv in record["levels"] + rival["levels"]]
    assert ladder.solve_time_s == pytest.approx(sum(spent), rel=1e-12)


def test_a_rival_ladder_on_another_extremal_returns_the_ladder_that_met(monkeypatch):
    """The 6-joint UR5 at 2 s, qhfe, pi_tol = 1e-6, with the level after the restart on the
    excursion search's minimum (37.104 at 30 elements) made to land on auto's 77.223 extremal:
    the PI jump ends the rival's ladder, and the ladder that met pi_tol is returned with why."""
    from pathlib import Path

    from ocp_toolbox.backends import accuracy
    p = ot.load_problem(Path(__file__).resolve().parents[1] / "studies" / "problems"
                        / "ur5.toml")
    following = accuracy.solve_following

    def astray(cls, problem, nodes, opts, R, start, callback=None):
        if start.metrics["pi"] < 50.0:          # from the rival: solve cold, with auto
            return accuracy.solve_at(cls, problem, nodes, {**opts, "globalization": "auto"},
                                     R, None, callback)
        return following(cls, problem, nodes, opts, R, start, callback)
    monkeypatch.setattr(accuracy, "solve_following", astray)
    ladder = ot.solve(p, backend="qhfe", pi_tol=1e-6, globalization="lowest")
    assert ladder.converged and ladder.pi == pytest.approx(77.2234, rel=1e-4)
    rival = ladder.info["pi_tol"]["unmet_rival"]
    assert rival["resolution"] == 30 and rival["pi"] == pytest.approx(37.104, rel=1e-4)
    assert rival["stop"].startswith("the level nodes = 60 is on another extremal, of PI 77.22")


@pytest.mark.slow
def test_a_rival_ladder_that_loses_its_minimum_returns_the_ladder_that_met(ur5_arm3):
    """ur5_arm3 at 20 s, qhfe, pi_tol = 1e-6: the ladder meets pi_tol on the 68.199 minimum at
    278 elements, where the excursion search certifies one of PI 29.5995; on the restarted
    ladder the single Newton iteration from it does not reach 556 elements, nor does the
    excursion search there or at 1112 certify a minimum, so the ladder that met is returned,
    converged, with the lower minimum's PI and why in its message and info; its PI is not the
    rival's (a level on another extremal would end the rival's ladder too)."""
    p = ur5_arm3.with_horizon(20.0)
    ladder = ot.solve(p, backend="qhfe", pi_tol=1e-6, globalization="lowest")
    assert ladder.converged and ladder.minimality == "local-minimum"
    assert ladder.pi == pytest.approx(68.19913, rel=1e-6)
    record = ladder.info["pi_tol"]
    assert record["met"] and [lv["resolution"] for lv in record["levels"]] == [60, 120, 185, 278]
    rival = record["unmet_rival"]
    assert rival["resolution"] == 278 and rival["pi"] == pytest.approx(29.5995, rel=1e-5)
    assert [lv["resolution"] for lv in rival["levels"]] == [278, 556, 1112]
    assert "whose ladder did not meet pi_tol" in ladder.message


@pytest.mark.slow
def test_the_excursion_search_reaches_the_lowest_minimum_known_at_10_s(ur5_arm3):
    """T = 10 s, qhfe N = 800: the screen's lowest start is the shoulder once round over the
    first 30 % (J_h = 21.7 on 25 elements, the cubic 68.2); the search from it needs its extra
    mesh (800 quintic elements, 80 per second: the polish of the 400-element path does not
    converge) and ends on the certified minimum of PI 12.7346, the lowest of
    results/lowest_minimum/excursions.md, 5.4 times below auto's."""
    p = ur5_arm3.with_horizon(10.0)
    low = ot.solve(p, backend="qhfe", nodes=800, globalization="lowest")
    assert low.minimality == "local-minimum" and low.pi == pytest.approx(12.7346, rel=1e-5)
    events = low.info["globalization"]["events"]
    screen = [e for e in events if e["event"] == "screen"][0]
    assert screen["best"] == "joint 2 -2π over 0-0.3 T" and screen["searched"]
    assert [e for e in events if e["event"] == "lowest"][-1]["returned"] == "excursion descent"
    assert max(e["N"] for e in events if e["event"] == "descent") == 800
    # the same extremal on the coarser meshes of the reach target (chfe 40, qhfe 20 elements
    # per second) is no certified minimum: a saddle of those discretizations (why a pi_tol
    # ladder's final excursion search doubles its resolution: accuracy._final_search)
    verdicts = {}
    for backend, N in (("chfe", 400), ("qhfe", 200), ("chfe", 800)):
        near = ot.solve(p, backend=backend, nodes=N, start=low, globalization="none")
        assert near.converged and near.pi == pytest.approx(12.7346, rel=1e-3)
        verdicts[backend, N] = near.minimality
    assert verdicts == {("chfe", 400): "not-a-minimum", ("qhfe", 200): "not-a-minimum",
                        ("chfe", 800): "local-minimum"}


def test_no_excursion_search_where_the_screen_finds_nothing_lower(two_link):
    """two_link at T = 5 s: no excursion start descends below the cubic's J_h on the first mesh,
    so the search does not run and the comparison has no entry for it."""
    p = two_link.with_boundary(T=5.0)
    low = ot.solve(p, backend="qhfe", nodes=100, globalization="lowest")
    events = low.info["globalization"]["events"]
    screen = [e for e in events if e["event"] == "screen"][0]
    assert not screen["searched"] and screen["starts"] == 2 * 2 * 3
    assert screen["J_h"] >= (1 - 1e-3) * screen["cubic_J_h"]
    lowest = [e for e in events if e["event"] == "lowest"][-1]
    assert "excursion descent" not in lowest["compared"]
    assert "not searched" in low.message
