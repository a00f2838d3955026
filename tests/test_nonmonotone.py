"""The nonmonotone descent (an Armijo test against the largest J_h of the last M iterates) and
the second search it gives ``globalization = "lowest"``.

Long horizons have many certified minima, and which one a descent ends on depends on its path:
on the first three joints of the UR5 every cold solve of the stiffness study, of every backend,
ends on a minimum of PI 68.20 at T = 10-12 s, and a minimum of PI 29.25 exists there (joint 3
swings through its lower half instead of being lifted; ``python studies/lowest_minimum.py``
follows it from 2 to 20 s)."""
from __future__ import annotations

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends.descent import initial_path, mesh_sizes, newton_descent, refine
from ocp_toolbox.backends.globalization import EVENT_KEYS, LOWEST_WINDOW
from ocp_toolbox.effort import Effort


@pytest.fixture(scope="module")
def ur5_arm3(problems_dir_module):
    return ot.load_problem(problems_dir_module / "ur5_arm3.toml")


@pytest.fixture(scope="module")
def problems_dir_module():
    from pathlib import Path
    return Path(__file__).resolve().parents[1] / "studies" / "problems"


def _second_mesh(problem):
    """(Effort, unknowns) of the descent's second mesh, from the first mesh's converged path."""
    from ocp_toolbox.backends.descent import transfer
    N0 = mesh_sizes(problem.T)[0]
    path = refine(initial_path(problem, N0), N0, 1e-10, 400)
    E = Effort(problem, 2 * N0, 5, 4)
    return E, transfer(path.effort, path.x, E)


def _spied(E):
    """E with its J_h at every iterate recorded (the list returned)."""
    Js, derivatives = [], E.derivatives

    def spy(x):
        out = derivatives(x)
        Js.append(out[0])
        return out
    E.derivatives = spy
    return Js


def test_a_window_of_one_is_the_monotone_descent(two_link):
    """window = 1 compares with the current J_h: the default's iterates, bit for bit, and J_h
    falls at every step."""
    E, x0 = _second_mesh(two_link.with_horizon(20.0))
    Js = _spied(E)
    xa, a = newton_descent(E, x0, window=1)
    xb, b = newton_descent(E, x0)
    assert (xa == xb).all() and a.iterations == b.iterations and a.window == b.window == 1
    assert a.converged and not np.any(np.diff(Js[:a.iterations]) > 0)


def test_the_nonmonotone_descent_crosses_the_valley_in_fewer_steps(two_link):
    """two_link at T = 20 s on the second mesh (100 elements) from the first mesh's path: the
    monotone test zigzags (full steps rejected, halved ones taken); with a window of
    LOWEST_WINDOW full steps pass, J_h rises at some of them, and the descent ends in fewer
    steps on the same minimum of J_h (to its tolerance)."""
    E, x0 = _second_mesh(two_link.with_horizon(20.0))
    Js = _spied(E)
    _, mono = newton_descent(E, x0)
    rises_mono = int(np.sum(np.diff(Js) > 0))
    Js.clear()
    _, nm = newton_descent(E, x0, window=LOWEST_WINDOW)
    rises_nm = int(np.sum(np.diff(Js) > 0))
    assert mono.converged and nm.converged and nm.window == LOWEST_WINDOW
    assert rises_mono == 0 < rises_nm                 # monotone vs not
    assert nm.iterations < mono.iterations
    assert nm.J == pytest.approx(mono.J, rel=1e-9)


def test_lowest_finds_the_lower_minimum_of_the_ur5_arm(ur5_arm3):
    """UR5 (3 joints) at T = 10 s, qhfe N = 200: ``auto`` (the monotone descent) ends on the
    certified minimum of PI 68.199 that every cold solve of the stiffness study returns;
    ``lowest``'s nonmonotone search ends on a certified one of PI 29.248, which it returns,
    with the comparison in its event."""
    p = ur5_arm3.with_horizon(10.0)
    auto = ot.solve(p, backend="qhfe", nodes=200)
    low = ot.solve(p, backend="qhfe", nodes=200, globalization="lowest")
    assert auto.minimality == "local-minimum" and auto.pi == pytest.approx(68.1991, rel=1e-5)
    assert low.minimality == "local-minimum" and low.pi == pytest.approx(29.2484, rel=1e-5)
    event = [e for e in low.info["globalization"]["events"] if e["event"] == "lowest"][-1]
    assert set(event) == {"event", "note", *EVENT_KEYS["lowest"]}
    assert event["returned"] == "nonmonotone descent"
    # phase 1 (Newton from the straight start) certified no minimum: None; the excursion
    # search ran from the shoulder's lead (its screen J_h, 21.7, is below the cubic's 68.2)
    # and its polishes, at 20 elements per second, certified none (tests/test_excursions.py:
    # at 80 they do); from the elbow's lead it ends on the nonmonotone descent's minimum
    elbow = "excursion descent (joint 3 -2π over 0-0.3 T)"
    assert event["compared"] == {"start": None, "descent": auto.pi,
                                 "nonmonotone descent": low.pi, "excursion descent": None,
                                 elbow: pytest.approx(low.pi, rel=1e-12)}
    assert "the start certified none" in low.message
    windows = {e["window"] for e in low.info["globalization"]["events"]
               if e["event"] == "descent"}
    assert windows == {1, LOWEST_WINDOW}
    assert f"(nonmonotone, window {LOWEST_WINDOW})" in low.message
    assert "returned the nonmonotone descent's" in low.message


def test_lowest_with_pi_tol_restarts_the_ladder_on_a_lower_minimum(ur5_arm3):
    """The same arm with pi_tol = 1e-6 and no N: the ladder's first levels (3, 6, 9.2 qhfe
    elements per second) are too coarse for the nonmonotone search's polish, and converge on
    the 68.199 minimum; at 13.8 per second the level's own search certifies the 29.248 one, and
    the ladder starts again on it (its note in the message and in info["pi_tol"]). That ladder
    meets pi_tol at 414 elements, where the excursion search alone certifies nothing (the
    excursion's minimum is no certified minimum of the coarser discretizations), and at twice
    that certifies the 12.7346 one: the ladder starts again there. auto's ladder ends on
    68.199."""
    p = ur5_arm3.with_horizon(10.0)
    auto = ot.solve(p, backend="qhfe", pi_tol=1e-6)
    low = ot.solve(p, backend="qhfe", pi_tol=1e-6, globalization="lowest")
    assert auto.converged and auto.pi == pytest.approx(68.1991, rel=1e-5)
    assert "restarts" not in auto.info["pi_tol"]
    assert low.converged and low.minimality == "local-minimum"
    assert low.pi == pytest.approx(12.7346, rel=1e-5) and low.pi_error_estimate <= 1e-6
    record = low.info["pi_tol"]
    assert record["restarted_at"] == [138, 828]
    first, final = record["restarts"]
    assert "this level's search" in first and "29.248" in first
    assert "the excursion search after the ladder met pi_tol" in final
    assert all("the ladder starts again on it" in r for r in record["restarts"])
    assert "lowest: nodes = " in low.message
