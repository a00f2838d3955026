"""Accuracy you can ask for (issue 13): the PI error estimate of every Solution and pi_tol.

True errors are measured against ``results/references.csv`` (``ocp-toolbox reference``: scipy's
``solve_bvp`` on the Euler–Lagrange problem (10) with Richardson extrapolation, and a
Hermite–Simpson transcription solved by IPOPT as a second opinion; the two agree to 5e-14 on
every case used here), which none of the backends under test computed. Its cases are the shipped
arms at T = 1 … 10 s, experiment 2, and seeded random boundary values that no other test
contains.

A converged PI more than :data:`SAME_EXTREMAL` away from the reference is another extremal of
the problem (a local method from a cold start; ``results/references.csv`` lists the PIs its
seeds found), not a discretization error: such a case is counted apart, and on the shipped
problems there must be none. Indirect shooting is held to the targets where it converges
(two_link up to about 4 s from its cubic start). Every backend starts cold: the Hermite
backends' default ``globalization = "auto"`` reaches every horizon here from the paper's
linearized start (then a descent on the effort where Newton alone fails), with no other
backend's solution; every later level of a pi_tol solve starts from the previous level of the
same backend.

The default run checks a subset; ``pytest -m slow`` runs every case, backend and tolerance.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends import accuracy
from ocp_toolbox.config import problem_from_dict
from ocp_toolbox.errors import InputError
from ocp_toolbox.problem import SolverSettings

from conftest import ROOT, study_script  # noqa: E402

REFERENCES = ROOT / "results" / "references.csv"
BACKENDS = ("chfe", "qhfe", "collocation", "direct-shooting", "indirect-shooting")
#: a converged PI this far (relative) from the reference is on another extremal
SAME_EXTREMAL = 1e-3
#: the targets: pi_error_estimate is never below this fraction of the true error
UNDER = 0.1


def _references() -> dict:
    with REFERENCES.open(encoding="utf-8") as f:
        return {r["case"]: r for r in csv.DictReader(f)
                if r["status"] == "ok" and r["problem"] in ("one_link", "two_link")}


REFS = _references()
FAST_CASES = ("two_link-T1", "one_link-random7")


def problem_of(row):
    """The case's problem with an empty [solver] table (the shipped files give chfe nodes)."""
    overrides = {"boundary.T": float(row["T"])}
    for key in ("q0", "v0", "qT", "vT"):
        overrides[f"boundary.{key}"] = json.loads(row[key])
    p = ot.load_problem(ROOT / "studies" / "problems" / f"{row['problem']}.toml",
                        overrides=overrides)
    return dataclasses.replace(p, solver=SolverSettings())


def outcome(case, backend, pi_tol):
    """("met" | "other extremal" | "not converged", solution, true relative error)."""
    row = REFS[case]
    problem = problem_of(row)
    sol = ot.solve(problem, backend=backend, pi_tol=pi_tol)
    if not sol.converged:
        return "not converged", sol, None
    err = abs(sol.pi - float(row["pi"])) / float(row["pi"])
    return ("other extremal" if err > SAME_EXTREMAL else "met"), sol, err


def check(case, backend, pi_tol) -> str:
    what, sol, err = outcome(case, backend, pi_tol)
    tol = accuracy.DEFAULT_PI_TOL if pi_tol is None else pi_tol
    if what == "not converged":
        assert backend == "indirect-shooting", f"{case} {backend}: {sol.message}"
        return what
    shipped = REFS[case]["origin"] != "random" and not REFS[case]["origin"].startswith("random")
    assert what == "met" or not shipped, f"{case} {backend}: PI {sol.pi} is another extremal"
    if what == "met":
        assert sol.info["pi_tol"]["met"] and sol.info["pi_tol"]["pi_tol"] == tol
        assert err <= tol, f"{case} {backend} pi_tol {tol:g}: true error {err:.2e}"
        assert sol.pi_error_estimate >= UNDER * err, \
            f"{case} {backend}: estimate {sol.pi_error_estimate:.2e}, true error {err:.2e}"
    return what


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("pi_tol", [1e-6, 1e-8])
@pytest.mark.parametrize("case", FAST_CASES)
def test_pi_tol_is_met(case, backend, pi_tol):
    """True relative error <= pi_tol and the estimate >= a tenth of it (subset)."""
    assert check(case, backend, pi_tol) == "met"


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_pi_tol_is_met_on_every_reference_case(backend):
    """Every case of results/references.csv (shipped arms at T = 1..10 s, experiment 2, 16
    seeded random boundary values), pi_tol = 1e-6, 1e-8 and the default (neither nodes nor
    pi_tol: the Defaults target). Measured (this sweep, before it was a test): every case on
    the reference extremal met its tolerance; the smallest estimate / true error was 0.46
    (qhfe, two_link-random5)."""
    counts = {}
    for case in REFS:
        for pi_tol in (1e-6, 1e-8, None):
            what = check(case, backend, pi_tol)
            counts[what] = counts.get(what, 0) + 1
    assert counts.get("met", 0) >= (20 if backend == "indirect-shooting" else 80), counts


def test_defaults_are_pi_tol_1e6():
    """Neither nodes nor pi_tol, nowhere: pi_tol = 1e-6 (the shipped files give nodes)."""
    row = REFS["two_link-T3"]
    for backend in ("chfe", "collocation"):
        sol = ot.solve(problem_of(row), backend=backend)
        assert sol.info["pi_tol"]["pi_tol"] == 1e-6 and sol.info["pi_tol"]["met"]
        assert abs(sol.pi / float(row["pi"]) - 1) <= 1e-6
    # the problem file's nodes: the fixed resolution it gives (chfe, nodes = 60)
    shipped = ot.load_problem(ROOT / "studies" / "problems" / "two_link.toml")
    fixed = ot.solve(shipped)
    assert fixed.nodes == 60 and "pi_tol" not in fixed.info
    # ... but only for the file's backend: collocation has no nodes there
    assert ot.solve(shipped, backend="collocation").info["pi_tol"]["pi_tol"] == 1e-6


# -- the estimate at a fixed resolution ----------------------------------------------------------
COARSE = {"chfe": {"nodes": 10}, "qhfe": {"nodes": 4}, "collocation": {"nodes": 5},
          "direct-shooting": {"nodes": 8}, "indirect-shooting": {"steps": 50}}


@pytest.mark.parametrize("backend", BACKENDS)
def test_estimate_at_a_fixed_resolution(backend):
    """Richardson against the solve at twice the resolution: on two_link at T = 1 s (errors
    1e-7..1e-5, in the asymptotic regime) within 30 % of the true error; computed only when
    asked; the indicator has one entry per interval of Solution.t and sums to the estimate
    or more."""
    row = REFS["two_link-T1"]
    sol = ot.solve(problem_of(row), backend=backend, **COARSE[backend])
    assert sol.converged and "pi_tol" not in sol.info
    assert not sol.estimate.computed
    err = abs(sol.pi / float(row["pi"]) - 1)
    est = sol.pi_error_estimate
    assert sol.estimate.computed and "Richardson" in sol.error_estimate_method
    assert 0.7 * err <= est <= 1.3 * err, (est, err)
    ind = sol.error_estimate
    assert ind.shape == (sol.t.size - 1,) and np.all(ind >= 0)
    assert ind.sum() >= 0.999 * est
    assert sol.to_dict()["pi_error_estimate"] == est


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_fixed_estimate_on_every_reference_case(backend):
    """The estimate at a resolution proportional to T (errors about 1e-9..1e-4) is never
    below a tenth of the true error, where the error is above the solvers' floor (1e-10)."""
    per_second = {"chfe": 8, "qhfe": 4, "collocation": 5, "direct-shooting": 6,
                  "indirect-shooting": 40}[backend]
    key = accuracy.resolution_key(ot.backends.BACKENDS[backend])
    checked = 0
    for case, row in REFS.items():
        problem = problem_of(row)
        R = max(4, math.ceil(per_second * problem.T))
        sol = ot.solve(problem, backend=backend, **{key: R})
        if not sol.converged:
            continue
        err = abs(sol.pi / float(row["pi"]) - 1)
        if err > SAME_EXTREMAL or err < 1e-10 or sol.pi_error_estimate is None:
            continue
        assert sol.pi_error_estimate >= UNDER * err, (case, sol.pi_error_estimate, err)
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("backend, nodes", [("chfe", 20), ("qhfe", 4), ("indirect-shooting", 20),
                                           ("collocation", 10), ("direct-shooting", 12)])
def test_a_levels_pi_is_the_pi_the_solution_reports(backend, nodes):
    """The PI a pi_tol level and an estimate use: for a Hermite solution on a uniform mesh the
    very value of ``sol.pi``; for the direct backends a quadrature of its own (6-point Gauss
    on quarters of every mesh interval, against the metrics' grid): both are exact to far
    below 1e-13 on a piecewise-smooth integrand, so they differ by the rounding of sums of
    10³ terms, 1e-13 relative at most."""
    from ocp_toolbox.backends.accuracy import quadrature_pi
    sol = ot.solve(problem_of(REFS["two_link-T3"]), backend=backend, nodes=nodes)
    assert sol.converged, sol.message
    if backend in ("chfe", "qhfe", "indirect-shooting"):
        assert quadrature_pi(sol) == sol.pi
    else:
        assert quadrature_pi(sol) == pytest.approx(sol.pi, rel=1e-13, abs=0)


def test_the_estimate_of_a_failed_run_is_none():
    row = REFS["two_link-T1"]
    sol = ot.solve(problem_of(row), backend="chfe", nodes=20, max_iterations=1)
    assert not sol.converged
    assert sol.pi_error_estimate is None and sol.error_estimate is None


def test_no_estimate_with_cvodes():
    """indirect shooting with CVODES: steps set no accuracy, so no default pi_tol, no
    estimate, and pi_tol is refused."""
    p = problem_of(REFS["two_link-T1"])
    sol = ot.solve(p, backend="indirect-shooting", integrator="cvodes")
    assert sol.converged and "pi_tol" not in sol.info
    assert sol.pi_error_estimate is None and "abstol" in sol.error_estimate_method
    with pytest.raises(InputError, match="no PI error estimate"):
        ot.solve(p, backend="indirect-shooting", integrator="cvodes", pi_tol=1e-8)


# -- pi_tol: the levels, the guard, the precedence -------------------------------------------------
def test_levels_start_from_the_previous_level():
    sol = ot.solve(problem_of(REFS["two_link-T1"]), backend="chfe", pi_tol=1e-8)
    levels = sol.info["pi_tol"]["levels"]
    assert len(levels) >= 3 and [lv["resolution"] for lv in levels][:2] == [6, 12]
    assert sol.nodes == levels[-1]["resolution"]
    assert "start: solution of chfe" in sol.message and "pi_tol = 1e-08 met" in sol.message
    assert sol.solve_time_s >= sum(lv["solve_time_s"] for lv in levels) * 0.999


def test_a_level_solved_twice_counts_both_solves(monkeypatch):
    """A level that starts from the previous level's solution runs a single Newton iteration
    first; where that fails, the level is solved again with the full chain, and the caller has
    waited for both: the level's times, and the solution's, include the failed solve (before,
    only the second was counted)."""
    from ocp_toolbox.backends import accuracy
    real, seen = accuracy.solve_at, []

    def first_continuation_fails(cls, problem, nodes, opts, resolution, start, callback=None):
        sol = real(cls, problem, nodes, opts, resolution, start, callback)
        seen.append(opts["globalization"])
        if opts["globalization"] == "none" and seen.count("none") == 1:
            sol = dataclasses.replace(sol, status=1, message="made to fail", solve_time_s=5.0)
        return sol
    monkeypatch.setattr(accuracy, "solve_at", first_continuation_fails)
    sol = ot.solve(problem_of(REFS["two_link-T1"]), backend="chfe", pi_tol=1e-6)
    assert sol.converged and seen[:3] == ["auto", "none", "auto"]
    retried = sol.info["pi_tol"]["levels"][1]
    assert retried["status"] == "converged" and retried["solve_time_s"] >= 5.0
    assert "max_iterations after" in retried["continuation"]
    assert sol.solve_time_s >= 5.0 + sum(lv["solve_time_s"] for lv in
                                         sol.info["pi_tol"]["levels"][2:])


def test_unreachable_tolerance_ends_in_status_1():
    """max_nodes bounds the levels: status 1, the estimate reached, no PI, no hang."""
    p = problem_of(REFS["two_link-T1"])
    sol = ot.solve(p, backend="chfe", pi_tol=1e-12, max_nodes=100)
    assert sol.status == 1 and sol.pi is None and sol.pi_error_estimate is None
    assert "pi_tol = 1e-12 not met" in sol.message and "max_nodes = 100" in sol.message
    assert sol.info["pi_tol"]["met"] is False and sol.info["pi_tol"]["estimate"] > 1e-12


def test_the_last_level_is_max_nodes_itself():
    """A next level beyond max_nodes becomes max_nodes when that is at least LAST_RATIO times
    the last level: chfe on two_link, T = 1, pi_tol = 1e-8 climbs 6, 12, 48, 83 unbounded; with
    max_nodes = 70 its last level is 70 (>= 1.25 x 48), where the estimate is below 1e-8; with
    max_nodes = 55 (< 1.25 x 48) it stops at 48, not met."""
    p = problem_of(REFS["two_link-T1"])
    levels = lambda s: [lv["resolution"] for lv in s.info["pi_tol"]["levels"]]  # noqa: E731
    free = ot.solve(p, backend="chfe", pi_tol=1e-8)
    assert free.converged and levels(free) == [6, 12, 48, 83]
    capped = ot.solve(p, backend="chfe", pi_tol=1e-8, max_nodes=70)
    assert capped.converged and levels(capped) == [6, 12, 48, 70]
    assert capped.pi_error_estimate <= 1e-8 and "met at nodes = 70" in capped.message
    low = ot.solve(p, backend="chfe", pi_tol=1e-8, max_nodes=55)
    assert low.status == 1 and levels(low) == [6, 12, 48]
    assert "exceeds max_nodes = 55" in low.message


@pytest.fixture
def descended(monkeypatch):
    """The meshes (elements) the globalization descends on, in call order."""
    from ocp_toolbox.backends import globalization
    calls = []
    real = globalization.refine
    monkeypatch.setattr(globalization, "refine",
                        lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    return calls


def test_levels_share_the_descent(descended):
    """Inside shared_descent a second auto solve of the same problem at another resolution
    polishes the first one's descent paths instead of descending again, and ends where a solve
    with its own descent ends, to the bit (two_link, T = 10 s: the linearized start diverges,
    the descent meshes are N = 25 and 50)."""
    from ocp_toolbox.backends import globalization
    p = problem_of(REFS["two_link-T1"]).with_horizon(10.0)
    alone = ot.solve(p, backend="chfe", nodes=200)
    descended.clear()
    with globalization.shared_descent():
        first = ot.solve(p, backend="chfe", nodes=100)
        second = ot.solve(p, backend="chfe", nodes=200)
    assert first.converged and second.converged and descended == [25, 50]
    assert "reused from an earlier level" in second.message
    assert "reused" not in first.message
    assert second.pi == alone.pi
    ot.solve(p, backend="chfe", nodes=200)                 # outside: its own descent again
    assert descended == [25, 50, 25, 50]


def test_levels_skip_the_start_attempts_that_failed_on_a_coarser_level():
    """Inside shared_descent phase 1 runs once per damping: a finer level does not repeat the
    Newton attempts from the same start that did not converge on a coarser one (two_link,
    T = 10 s: from the linearized start full steps diverge and Armijo steps run out on 100
    nodes, too few for a probe), says so, and ends where a solve that makes them ends, to the
    bit; outside the context no solve skips them for another's sake."""
    from ocp_toolbox.backends import globalization
    p = problem_of(REFS["two_link-T1"]).with_horizon(10.0)
    alone = ot.solve(p, backend="chfe", nodes=200)
    with globalization.shared_descent():
        first = ot.solve(p, backend="chfe", nodes=100)
        second = ot.solve(p, backend="chfe", nodes=200)
    steps = second.info["globalization"]["steps"]
    assert first.converged and second.converged and second.pi == alone.pi
    assert steps[:2] == [
        "Newton (none damping) from the linearized start: skipped, it did not converge at "
        "nodes = 100 (diverged) earlier in this solve",
        "Newton (armijo damping) from the linearized start: skipped, it did not converge at "
        "nodes = 100 (max_iterations) earlier in this solve"]
    assert second.info["globalization"]["attempts"] == 1
    assert [e["phase"] for e in second.history] == ["attempt 1"] * second.niter
    assert first.info["globalization"]["attempts"] == 3 and "skipped" not in first.message
    assert "earlier in this solve" not in alone.message        # (its probe: 60 nodes)


def test_a_failing_level_descends_no_finer_than_itself(descended):
    """Inside shared_descent (a pi_tol ladder) a Hermite level whose polishes all fail stops
    the descent at its own number of elements and leaves the finer meshes to the finer levels;
    a single solve descends on every mesh before it gives up (two_link, T = 10 s, 8 elements:
    too coarse for any polish; the meshes are 25, 50, 100, 200 and 400 elements)."""
    from ocp_toolbox.backends import globalization
    p = problem_of(REFS["two_link-T1"]).with_horizon(10.0)
    with globalization.shared_descent():
        level = ot.solve(p, backend="chfe", nodes=8)
    assert not level.converged and descended == [25, 50]
    assert "no finer descent: every polish failed, and meshes finer than this level's 8 " \
           "elements are left to the finer levels" in level.message
    alone = ot.solve(p, backend="chfe", nodes=8)
    assert not alone.converged and descended == [25, 50, 25, 50, 100, 200, 400]
    assert "no finer descent" not in alone.message


@pytest.mark.slow
def test_a_long_horizon_pi_tol_solve_reuses_its_failed_levels_descent(descended):
    """two_link, T = 100 s, pi_tol = 1e-6 (the default accuracy): levels 600 and 1200 fail
    (too coarse for the motion), the second without descending again (each descent mesh runs
    once in the whole solve, and none finer than the failing levels: 2000 and 4000 are never
    needed); 2400, 4800 and 6400 (max_resolution) converge, and the estimate at
    6400 meets the tolerance on the lowest minimum known (results/stiffness_limit/cases.csv,
    qhfe at N = 2000: 0.2867714583)."""
    p = problem_of(REFS["two_link-T1"]).with_horizon(100.0)
    sol = ot.solve(p, backend="chfe", pi_tol=1e-6)
    levels = sol.info["pi_tol"]["levels"]
    assert [lv["resolution"] for lv in levels] == [600, 1200, 2400, 4800, 6400]
    assert [lv["status"] for lv in levels[:2]] == ["diverged", "diverged"]
    assert descended == [250, 500, 1000]
    assert sol.converged and sol.minimality == "local-minimum"
    assert sol.pi_error_estimate <= 1e-6
    assert abs(sol.pi / 0.2867714583 - 1) < 1e-6


def test_size_guards_end_a_pi_tol_solve(monkeypatch):
    monkeypatch.setenv("OCP_TOOLBOX_MAX_MEMORY", "3M")
    sol = ot.solve(problem_of(REFS["two_link-T1"]), backend="chfe", pi_tol=1e-12)
    assert sol.status == 1 and "refused by the size guards" in sol.message


def _problem(solver: dict):
    data = {"robot": {"model": "two_link", "theta": [2.351, 0.084, 0.102, 38.465, 1.825]},
            "boundary": {"T": 1.0, "q0": [0, 0], "v0": [0, 0], "qT": [0.8, 1.0],
                         "vT": [0, 0]},
            "solver": solver}
    return problem_from_dict(data, source="p.toml")


def test_precedence_of_nodes_and_pi_tol():
    plan = lambda p, b, **kw: accuracy.plan(  # noqa: E731
        ot.backends.BACKENDS[b], p, b, kw.pop("nodes", None), kw.pop("pi_tol", None), None,
        kw, ot.backends.BACKENDS[b].resolve_options({**p.solver.options_for(b), **kw}))
    p = _problem({"backend": "chfe", "pi_tol": 1e-8, "collocation": {"nodes": 30}})
    assert plan(p, "chfe").pi_tol == 1e-8                   # [solver] pi_tol
    assert plan(p, "qhfe").pi_tol == 1e-8                   # ... for every backend
    assert plan(p, "collocation") == accuracy.Plan(30, None, None)   # its own nodes first
    assert plan(p, "chfe", nodes=20) == accuracy.Plan(20, None, None)  # the call first
    p = _problem({"backend": "chfe", "nodes": 40, "qhfe": {"pi_tol": 1e-9}})
    assert plan(p, "chfe") == accuracy.Plan(40, None, None)
    assert plan(p, "chfe", pi_tol=1e-7).pi_tol == 1e-7      # the call's pi_tol first
    assert plan(p, "qhfe").pi_tol == 1e-9
    assert plan(p, "collocation").pi_tol == accuracy.DEFAULT_PI_TOL
    # indirect shooting: nodes is the output grid, steps the resolution
    assert plan(p, "indirect-shooting", nodes=7, pi_tol=1e-8) == accuracy.Plan(7, 1e-8, None)
    with pytest.raises(InputError, match=r"\[pi_tol\]: give steps"):
        plan(p, "indirect-shooting", steps=500, pi_tol=1e-8)
    with pytest.raises(InputError, match=r"\[pi_tol\]: give nodes"):
        ot.solve(p, backend="qhfe", nodes=8, pi_tol=1e-8)


@pytest.mark.parametrize("value", [0, -1e-8, float("nan"), float("inf"), 0.5, 1e-13, "1e-8",
                                   True])
def test_bad_pi_tol_from_python(value):
    p = problem_of(REFS["two_link-T1"])
    with pytest.raises(InputError, match=r"\[pi_tol\]"):
        ot.solve(p, backend="chfe", pi_tol=value)


def test_bad_max_nodes_from_python():
    with pytest.raises(InputError, match=r"\[max_nodes\]"):
        ot.solve(problem_of(REFS["two_link-T1"]), backend="chfe", pi_tol=1e-8, max_nodes=0)


def test_max_nodes_below_the_first_level_is_refused_naming_its_source():
    """chfe's first pi_tol level at T = 1 s is nodes = 6: a cap below it cannot be met by any
    level (it used to end in an IndexError after no level ran)."""
    p = problem_of(REFS["two_link-T1"])
    with pytest.raises(InputError, match=r"<python> \[max_nodes\]: expected max_nodes >= 6"):
        ot.solve(p, backend="chfe", pi_tol=1e-8, max_nodes=5)
    file_problem = dataclasses.replace(p, solver=SolverSettings(max_nodes=5))   # [solver]
    with pytest.raises(InputError, match=r"\[solver.max_nodes\]: expected max_nodes >= 6"):
        ot.solve(file_problem, backend="chfe", pi_tol=1e-6)
    assert ot.solve(p, backend="chfe", pi_tol=1e-6, max_nodes=6).status == 1  # one level


def test_indirect_shooting_levels_are_the_steps_it_runs():
    """RK4 steps are rounded up to a whole number per segment: on 64 segments steps = 20 and
    40 both run 64 steps, and the estimate from those two levels was exactly 0 (pi_tol "met"
    with a true error 127 times pi_tol). The levels and the fixed-resolution estimate now
    compare the steps run."""
    row = REFS["two_link-T1"]
    p, ref = problem_of(row), float(row["pi"])
    sol = ot.solve(p, backend="indirect-shooting", segments=64, pi_tol=1e-8)
    levels = [lv["resolution"] for lv in sol.info["pi_tol"]["levels"]]
    assert levels[0] == 64 and all(b > a and b % 64 == 0 for a, b in zip(levels, levels[1:]))
    err = abs(sol.pi - ref) / ref
    assert sol.converged and err <= 1e-8 and sol.pi_error_estimate >= UNDER * err
    fixed = ot.solve(p, backend="indirect-shooting", segments=64, steps=10)
    err = abs(fixed.pi - ref) / ref                       # 64 steps: 1.3e-6
    assert err > 1e-7 and 0.5 * err <= fixed.pi_error_estimate <= 2.0 * err
    assert "steps = 128 (twice 64)" in fixed.error_estimate_method


# -- studies and benchmarks ------------------------------------------------------------------------
def test_pi_tol_is_a_study_sweep_axis(tmp_path):
    from ocp_toolbox.studies.loader import load_study
    problem = ROOT / "studies" / "problems" / "two_link.toml"
    (tmp_path / "s.toml").write_text(f'backends = ["chfe", "collocation"]\n[[problem]]\n'
                                     f'file = "{problem}"\nT = [1.0, 2.0]\n'
                                     f'pi_tol = [1e-6, 1e-8]\nbackend_nodes = '
                                     f'{{ collocation = 20 }}\n', encoding="utf-8")
    cases = load_study(tmp_path / "s.toml").cases()
    chfe = [c for c in cases if c.backend == "chfe"]
    assert sorted((c.T, c.pi_tol) for c in chfe) == [(1.0, 1e-8), (1.0, 1e-6), (2.0, 1e-8),
                                                      (2.0, 1e-6)]
    assert all(c.nodes is None for c in chfe) and len({c.case_id for c in chfe}) == 4
    colloc = [c for c in cases if c.backend == "collocation"]   # backend_nodes first
    assert [(c.nodes, c.pi_tol) for c in colloc] == [(20, None), (20, None)]
    (tmp_path / "bad.toml").write_text(f'backends = ["chfe"]\n[[problem]]\nfile = "{problem}"\n'
                                       f'nodes = 20\npi_tol = 1e-8\n', encoding="utf-8")
    with pytest.raises(InputError, match=r"\[problem\[0\]\.pi_tol\]: give nodes"):
        load_study(tmp_path / "bad.toml")


def test_bench_functions():
    from ocp_toolbox.bench import tolerance
    p = problem_of(REFS["one_link-T1"])
    ref = float(REFS["one_link-T1"]["pi"])
    # results/bench/work_precision.csv: 2.8e-6 at N = 4, 7.2e-7 at N = 5
    assert tolerance.smallest_uniform(p, "qhfe", 1e-6, ref) == 5
    cost = tolerance.pi_tol_cost(p, "qhfe", 1e-6, ref, repeats=1)
    assert cost["converged"] and cost["achieved"] <= 1e-6 and cost["ratio"] > 0
    rows = tolerance.work_precision(p, ["chfe"], [1e-6, 1e-8], ref, repeats=1)
    assert [r["pi_tol"] for r in rows] == [1e-6, 1e-8]
    assert all(r["converged"] and r["achieved"] <= r["pi_tol"] for r in rows)


def test_the_estimate_takes_the_order_the_levels_show():
    """observed_order on the levels of indirect shooting at two_link-random3 (T = 7.59 s, RK4
    steps 152, 304, 496; their PIs and the reference from a run of this suite): the errors
    shrink at orders 3.2 and 3.7, not 4, and Richardson at order 4 gives 0.84 of the last
    level's error, below it; at the order the differences show (3.1) the estimate is above
    it. Levels converging at order 4 or faster, or oscillating, keep p."""
    from ocp_toolbox.backends.accuracy import _Level, level_estimate, observed_order
    R = (152.0, 304.0, 496.0)
    J = (2.093125419290562, 2.0930143318740795, 2.093002945302945)
    ref = float(REFS["two_link-random3"]["pi"])
    err = [j - ref for j in J]
    assert math.log2(err[0] / err[1]) == pytest.approx(3.19, abs=0.01)
    assert math.log(err[1] / err[2]) / math.log(R[2] / R[1]) == pytest.approx(3.69, abs=0.01)
    q = observed_order(*R, J[1] - J[0], J[2] - J[1], 4)
    assert q == pytest.approx(3.11, abs=0.01)
    levels = [_Level(int(r), None, pi=j) for r, j in zip(R, J)]
    est, _ = level_estimate(levels, 4)
    true = err[2] / ref
    assert est / true == pytest.approx(1.42, abs=0.01)
    # at order 4 (the former estimate): below the true error
    rho = (R[1] ** -4 - R[2] ** -4) / (R[0] ** -4 - R[1] ** -4)
    at_p = max(abs(J[2] - J[1]), rho * abs(J[1] - J[0])) / ((R[2] / R[1]) ** 4 - 1) / J[2]
    assert at_p / true == pytest.approx(0.84, abs=0.01)
    # exact order-4 differences, and oscillating ones, keep p
    d = [r ** -4 for r in R]
    assert observed_order(*R, d[1] - d[0], d[2] - d[1], 4) == 4.0
    assert observed_order(*R, 1e-4, -1e-5, 4) == 4.0


def test_the_long_horizon_reference_is_the_best_resolved_minimum():
    """studies/long_horizons.py compares with the certified minimum of the lowest extremal with
    the smallest error estimate, not with the lowest PI: collocation's at T = 100 s (N = 1000)
    lies 4e-6 below the minimum, discretization error."""
    study = study_script("long_horizons")
    refs = study.references()
    pi, which = study.reference(refs[("two_link", 100.0)], 0.2867715)
    assert which.startswith("qhfe") and abs(pi / 0.2867714583 - 1) < 1e-9, which
    assert study.reference(refs[("two_link", 100.0)]) == (pi, which)     # the lowest too
    # ur5_arm3 at 10 s: the call's extremal (PI 68.2) has its own reference, below the
    # lowest found (PI 29.25, the lowest rows')
    mine, _ = study.reference(refs[("ur5_arm3", 10.0)], 68.2)
    low, _ = study.reference(refs[("ur5_arm3", 10.0)])
    assert abs(mine / 68.199 - 1) < 1e-4 and abs(low / 29.248 - 1) < 1e-4
    # two solves of one discretization (PIs equal to 1e-12): the cold one, whatever the last
    # bits of their estimates; different discretizations: the smaller estimate
    assert "(cold)" in which, which
    warm = (2.5483297e-9, True, 0.28677145825607553)
    cold = (2.5483761e-9, False, 0.2867714582560803)
    assert study._before(cold, warm) and not study._before(warm, cold)
    assert study._before((1e-9, True, 0.2867714), cold)
    rows = list(csv.DictReader(open(ROOT / "results" / "stiffness_limit" / "cases.csv")))
    lowest = min(float(r["pi"]) for r in rows if r["problem"] == "two_link" and r["T"] == "100.0"
                 and r["converged"] == "true" and r["minimality"] == "local-minimum")
    assert lowest < pi * (1 - 1e-6)


@pytest.mark.slow
def test_long_horizons_at_the_default_accuracy(tmp_path):
    """The study's quick run (T <= 20 s): every call converges to a certified minimum within the
    tolerance asked of the reference."""
    assert study_script("long_horizons").main(["--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "pi_tol.csv")))
    assert len(rows) == 9
    for r in rows:
        assert r["status"] == "converged" and r["minimality"] == "local-minimum", r
        assert abs(float(r["rel_to_reference"])) <= 1e-6, r


def test_a_finer_solve_that_does_not_move_gives_no_estimate():
    """Below the solvers' tolerances the solve at 2R from the solution meets its tolerance at
    once (0 iterations) and its PI is the coarser extremal's evaluated again: indirect shooting
    at its default steps = 1000 estimated 1/10 of the true 2.1e-11, direct shooting at N = 160
    exactly 0. No estimate then, saying why; one that moves is still an estimate."""
    p = problem_of(REFS["two_link-T1"])
    for backend, kwargs in (("indirect-shooting", {"nodes": 50}), ("direct-shooting",
                                                                    {"nodes": 160})):
        sol = ot.solve(p, backend=backend, **kwargs)
        assert sol.converged and sol.pi_error_estimate is None
        assert "met its tolerance at its start (0 iterations)" in sol.error_estimate_method
    assert ot.solve(p, backend="direct-shooting", nodes=40).pi_error_estimate > 0


def test_pi_tol_below_what_the_solver_resolves_is_not_met():
    """indirect shooting, pi_tol = 1e-10: the level at 960 steps took 0 iterations from 640's
    and was accepted with the 640-step PI (true error 1.2e-10 > pi_tol); now status 1."""
    row = REFS["two_link-T1"]
    sol = ot.solve(problem_of(row), backend="indirect-shooting", pi_tol=1e-10)
    assert sol.status == 1 and sol.pi is None
    assert "met its tolerance at its start (0 iterations)" in sol.message
