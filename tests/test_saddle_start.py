"""The descent of ``globalization = "auto"`` leaves a saddle it starts on.

The one-link arm held horizontal (q0 = qT = π/2 at rest, tests/test_minimality.py) beyond its
first conjugate point: the boundary cubic, the descent's start, is the constant hold, an exact
stationary point of J and a saddle there. Newton's decrement vanishes on it whatever the
Levenberg shift, so the descent used to stop at once on every mesh and every polish returned the
saddle (PI ½ M ω⁴ T = 80.157 at T = 2.5 s). A negative-curvature step
(:func:`ocp_toolbox.backends.descent.newton_descent`) takes it downhill, to the certified minimum
that Newton from the linearized start finds (PI 3.0724).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import ocp_toolbox as ot
from ocp_toolbox.backends.descent import initial_path, mesh_sizes, newton_descent
from ocp_toolbox.effort import Effort

from conftest import HELD_INERTIA, OMEGA, T_CONJUGATE, held  # noqa: E402

T = 2.5
SADDLE_PI = 0.5 * HELD_INERTIA * OMEGA ** 4 * T               # 80.157
LINEARIZED_PI = 3.0723646388723433                             # chfe's default, a minimum


def test_the_horizon_is_past_the_first_conjugate_point():
    assert T_CONJUGATE[0] < T < T_CONJUGATE[1]                 # the hold: Morse index 1


@pytest.fixture(scope="module")
def saddle_path(one_link):
    path = initial_path(held(one_link, T), mesh_sizes(T)[0])
    return path.effort, path.x


def test_the_boundary_cubic_is_the_saddle(saddle_path):
    E, x = saddle_path
    J, G, H = E.derivatives(x)
    assert J == pytest.approx(SADDLE_PI, rel=1e-10)
    assert np.max(np.abs(G)) < 1e-10 * J                       # stationary
    eig = scipy.linalg.eig_banded(H, lower=True, eigvals_only=True)
    assert eig[0] < 0 < eig[1]                                 # one direction of descent


def test_newton_descent_leaves_the_saddle_along_its_negative_curvature(saddle_path):
    E, x0 = saddle_path
    x, level = newton_descent(E, x0)
    assert level.converged and not level.saddle
    assert level.curvature_steps == 1
    assert level.J == pytest.approx(E.value(x)) and level.J < 0.05 * SADDLE_PI
    assert level.J == pytest.approx(LINEARIZED_PI, rel=1e-3)   # the same minimum, N = 7
    _, info = scipy.linalg.lapack.dpbtrf(np.array(E.hessian(x), order="F"), lower=1)
    assert info == 0                                           # a minimum of J_h
    assert "(1 of negative curvature)" in level.describe()
    q = E.nodal(x)[:, 0, 0]
    assert np.min(q) < 0.0                                     # the arm swings down through 0


def test_a_minimum_takes_no_negative_curvature_step(one_link):
    """Before the conjugate point the hold is a minimum: the descent stays on it."""
    path = initial_path(held(one_link, 1.5), mesh_sizes(1.5)[0])
    x, level = newton_descent(path.effort, path.x)
    assert level.converged and level.curvature_steps == 0 and not level.saddle
    assert np.array_equal(x, path.x)


class _NoDecrease(Effort):
    """J_h with every trial point worse: the step of negative curvature finds no decrease."""

    def value(self, x):
        return math.inf


def test_no_decrease_along_the_negative_curvature_is_reported(one_link):
    problem = held(one_link, T)
    E = _NoDecrease(problem, mesh_sizes(T)[0], 5)
    x0 = initial_path(problem, E.st.N).x
    x, level = newton_descent(E, x0)
    assert level.converged and level.saddle and level.curvature_steps == 0
    assert np.array_equal(x, x0)
    assert level.describe().endswith("ended on a saddle")


@pytest.mark.parametrize("backend, kwargs", [
    ("indirect-shooting", {}), ("chfe", {"start": "straight"}), ("qhfe", {"start": "straight"}),
    ("indirect-shooting", {"steps": 150}), ("qhfe", {"start": "straight", "nodes": 50})])
def test_auto_from_the_saddle_ends_on_a_certified_minimum(one_link, backend, kwargs):
    sol = ot.solve(held(one_link, T), backend=backend, **kwargs)
    assert sol.converged and sol.minimality == "local-minimum", sol.message
    assert sol.pi <= SADDLE_PI
    # the linearized start's minimum, to the discretizations' PI error (the minimum on the
    # other side of the saddle, swinging up instead of down, has J_h = 71.6)
    assert sol.pi == pytest.approx(LINEARIZED_PI, rel=1e-5)
    steps = sol.info.get("globalization", {}).get("steps")
    if steps is not None:           # a fixed resolution (a pi_tol solve returns a later level,
        # continued from the first one's solution, without the first one's notes)
        assert "Jacobi test: not-a-minimum" in steps[1]            # Newton found the saddle
        assert any("N = 7: " in s and "(1 of negative curvature)" in s for s in steps), steps
        assert "negative curvature" in sol.message


def test_a_polish_that_leaves_the_descents_basin_is_not_returned(one_link):
    """At T = 4 s single shooting with 160 RK4 steps polishes the N = 20 descent path
    (J_h = 4.1924) for 18 steps into another certified minimum, PI 19.79 (4.7 times; the one
    that chfe's linearized start ends on at once: auto returns the first certified minimum it
    meets): the chain keeps it as a candidate and polishes the next mesh's path, which lands on
    4.1924. (With the descent's former 5 Gauss points the same happened at 80 steps, into a
    minimum of PI 357.12.)"""
    sol = ot.solve(held(one_link, 4.0), backend="indirect-shooting", steps=160)
    notes = sol.info["globalization"]["steps"]
    assert any("left its basin" in n and "PI 19.78" in n for n in notes), notes
    assert sol.converged and sol.minimality == "local-minimum"
    assert sol.pi == pytest.approx(4.19248, rel=1e-4)


@pytest.mark.parametrize("N, relative", [(7, -1.2e-2), (112, -2.4e-7)])
def test_the_saddles_negative_mode_is_far_above_the_rounding_threshold(one_link, N, relative):
    """descent.NEGATIVE_CURVATURE (1e-12 max H_ii) against the held arm's negative eigenvalue
    at T = 2.5 s relative to max H_ii, which falls like h⁴ (the figures of its comment)."""
    from ocp_toolbox.backends.descent import NEGATIVE_CURVATURE
    path = initial_path(held(one_link, T), N)
    _, _, H = path.effort.derivatives(path.x)
    lam = scipy.linalg.eig_banded(H, lower=True, eigvals_only=True, select="i",
                                  select_range=(0, 0))[0]
    ratio = lam / np.max(np.abs(H[0]))
    assert ratio == pytest.approx(relative, rel=0.05) and ratio < -1e4 * NEGATIVE_CURVATURE


def test_committed_polishes_stay_in_their_descent_paths_basin():
    """globalization.POLISH_BASIN (1.1) against every converged polish of the committed
    studies: its PI over the polished descent path's J_h, read from the row's message. A
    ``lowest`` row returns the lowest of several searches, so only its first (monotone)
    search is read, with that search's PI from the ``lowest`` note."""
    import csv
    import re

    from conftest import ROOT
    from ocp_toolbox.backends.globalization import POLISH_BASIN
    ratios = []
    for path in sorted((ROOT / "results").glob("*/cases.csv")):
        with open(path, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                m = row.get("message") or ""
                if row.get("status") != "converged" or "Newton polish of the descent" not in m:
                    continue
                pi = float(row["pi"])
                if "lowest: " in m:
                    found = re.search(r"the descent's certified minimum has PI ([0-9.eE+-]+)", m)
                    if found is None:
                        continue
                    pi = float(found.group(1))
                    m = m.split("(nonmonotone", 1)[0]       # the notes of the first search
                # the notes in order: a polish follows the descent note of the path it
                # polishes (paused, or resumed: "N = 500, resumed: …")
                J_h, ratio = {}, None
                for note in re.findall(r"descent on J over quintic Hermite paths, N = (\d+)"
                                       r"[^;]*?J_h = ([0-9.eE+-]+)|Newton polish of the descent "
                                       r"path \(N = (\d+)[^;]*?: (converged)", m):
                    if note[0]:
                        J_h[note[0]] = float(note[1])
                    elif note[2] in J_h:
                        ratio = pi / J_h[note[2]]
                if ratio is not None:
                    ratios.append(ratio)
    assert len(ratios) >= 100
    assert 0.98 <= min(ratios) and max(ratios) <= 1.0 + 1e-6 < POLISH_BASIN


@pytest.mark.parametrize("backend, nodes", [("chfe", 50), ("qhfe", 30)])
@pytest.mark.parametrize("T, start_pi, descent_pi", [(4.0, 19.7859, 4.19245),
                                                     (6.0, 126.553, 0.344342)])
def test_lowest_returns_the_lower_of_the_two_certified_minima(one_link, backend, nodes, T,
                                                              start_pi, descent_pi):
    """The held arm beyond its conjugate points: Newton from the linearized start converges to
    a certified local minimum that swings awkwardly (PI 19.79 at T = 4 s, 126.55 at 6 s), which
    ``auto`` returns; the descent from the boundary cubic (the hold, a saddle) ends on a far
    lower certified minimum (4.1924, 0.34434), which ``lowest`` returns, with a note and an
    event saying so."""
    p = held(one_link, T)
    first = ot.solve(p, backend=backend, nodes=nodes)
    low = ot.solve(p, backend=backend, nodes=nodes, globalization="lowest")
    assert first.converged and first.minimality == "local-minimum"
    assert low.converged and low.minimality == "local-minimum"
    assert first.pi == pytest.approx(start_pi, rel=1e-4)
    assert low.pi == pytest.approx(descent_pi, rel=1e-4)
    record = low.info["globalization"]
    assert record["strategy"] == "lowest"
    event = [e for e in record["events"] if e["event"] == "lowest"][-1]
    from ocp_toolbox.backends.globalization import EVENT_KEYS
    assert set(event) == {"event", "note", *EVENT_KEYS["lowest"]}
    assert event["returned"] == "descent" and event["compared"]["start"] == pytest.approx(first.pi)
    assert event["compared"]["descent"] == low.pi and "returned the descent's" in low.message
    # the nonmonotone descent, the third search, ends on the same minimum here
    assert event["compared"]["nonmonotone descent"] == pytest.approx(low.pi, rel=1e-8)


def test_lowest_keeps_the_start_minimum_when_the_descent_finds_the_same(one_link):
    """Before the first conjugate point (T = 3 s) both ends of the chain find the same minimum:
    ``lowest`` returns the one from the start, bit for bit the solution of ``auto``."""
    p = held(one_link, 3.0)
    first = ot.solve(p, backend="chfe", nodes=50)
    low = ot.solve(p, backend="chfe", nodes=50, globalization="lowest")
    assert low.pi == first.pi and (low.nodal["q"] == first.nodal["q"]).all()
    event = [e for e in low.info["globalization"]["events"] if e["event"] == "lowest"][-1]
    assert event["returned"] == "start"
