"""The descent's pause: on a mesh the globalization polishes, the descent stops where it crawls
at a decrement below POLISH_PAUSE · J_h, the path is polished, and only if that polish is not
certified does the descent go on to DESCENT_TOL (:mod:`ocp_toolbox.backends.descent`,
:mod:`ocp_toolbox.backends.globalization`)."""
from __future__ import annotations

import math

import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends import descent, globalization
from ocp_toolbox.backends.descent import initial_path, mesh_sizes, newton_descent, refine, \
    resume

TOL = globalization.DESCENT_TOL


@pytest.fixture(scope="module")
def crawling(two_link):
    """two_link, T = 50 s, after the descent on its first two meshes (125 and 250 elements):
    on the third (500 elements) the decrement falls below 1e-5 J_h and rises again before the
    descent converges."""
    p = two_link.with_horizon(50.0)
    sizes = mesh_sizes(p.T)
    path = initial_path(p, sizes[0])
    for N in sizes[:2]:
        path = refine(path, N, TOL, 400)
    return path, sizes[2]


def test_the_descent_pauses_only_where_it_crawls(crawling):
    path, N = crawling
    whole = refine(path, N, TOL, 400)
    paused = refine(path, N, TOL, 400, pause=globalization.POLISH_PAUSE)
    lw, lp = whole.levels[-1], paused.levels[-1]
    assert lw.converged and not lw.paused
    assert lp.paused and not lp.converged and lp.iterations < lw.iterations
    assert TOL < lp.decrement / lp.J <= globalization.POLISH_PAUSE
    assert "(paused at a decrement of" in lp.describe()
    # a pause of 0 never triggers: the same iterates as without one, to the bit
    same = refine(path, N, TOL, 400, pause=0.0)
    assert (same.x == whole.x).all() and same.levels[-1].iterations == lw.iterations


def test_a_resumed_descent_ends_on_the_minimum_of_the_whole_one(crawling):
    """Resumed, the descent converges to the same minimum of J_h: within the decrement test's
    DESCENT_TOL · J_h (J_h − min ≈ decrement / 2 at the end); its steps count those before the
    pause once."""
    path, N = crawling
    whole = refine(path, N, TOL, 400).levels[-1]
    paused = refine(path, N, TOL, 400, pause=globalization.POLISH_PAUSE)
    done = resume(paused, TOL, 400)
    lv = done.levels[-1]
    assert lv.converged and not lv.paused and len(done.levels) == len(paused.levels)
    assert abs(lv.J - whole.J) <= TOL * whole.J
    assert lv.iterations >= paused.levels[-1].iterations
    assert "steps in all" in lv.describe(in_all=True)


def test_a_resume_does_not_evaluate_the_paused_point_again(crawling, monkeypatch):
    """The paused level keeps J_h and its derivatives at its last point; the resumed descent
    starts from them (one evaluation fewer than its steps) and ends on the same iterates as
    one that evaluates them again."""
    path, N = crawling
    paused = refine(path, N, TOL, 400, pause=globalization.POLISH_PAUSE)
    lp = paused.levels[-1]
    J, G, H = lp.point
    J2, G2, H2 = paused.effort.derivatives(paused.x)
    assert J == J2 and (G == G2).all() and (H == H2).all()
    calls = []
    real = type(paused.effort).derivatives
    monkeypatch.setattr(type(paused.effort), "derivatives",
                        lambda self, x: calls.append(1) or real(self, x))
    done = resume(paused, TOL, 400)
    steps = done.levels[-1].iterations - lp.iterations + 1      # the paused one counted once
    assert len(calls) == steps - 1 and done.levels[-1].point is None
    again, _ = newton_descent(paused.effort, paused.x, tol=TOL, max_iterations=400)
    assert (again == done.x).all()


def test_resume_keeps_the_step_budget_and_refuses_a_path_not_paused(crawling):
    path, N = crawling
    paused = refine(path, N, TOL, 400, pause=globalization.POLISH_PAUSE)
    budget = paused.levels[-1].iterations
    spent = resume(paused, TOL, budget)            # nothing left: the path as it was
    assert (spent.x == paused.x).all()
    assert not spent.levels[-1].converged and not spent.levels[-1].paused
    with pytest.raises(ValueError, match="not paused"):
        resume(spent, TOL, 400)


def test_a_monotone_descent_does_not_pause(crawling):
    """Where the decrement falls at every step once below POLISH_PAUSE · J_h (the 250-element
    mesh before the crawling one) there is no pause: the same iterates as without one."""
    path, _ = crawling
    before = path.levels[-1]
    p = path.effort.problem
    again = refine(initial_path(p, mesh_sizes(p.T)[0]), mesh_sizes(p.T)[0], TOL, 400)
    done = refine(again, before.N, TOL, 400, pause=globalization.POLISH_PAUSE)
    level = done.levels[-1]
    assert level.converged and not level.paused and level.iterations == before.iterations
    assert (done.x == path.x).all()


def test_auto_polishes_the_paused_path_first(two_link):
    """two_link, T = 100 s, chfe at 20 elements per second: the descent on 1000 elements
    pauses where it crawls, long before its end (results/polish_pause/pause.md), and the
    polish of that path is certified; the chain without the pause ends on the same certified
    minimum, to the polish's tolerance."""
    p = two_link.with_horizon(100.0)
    sol = ot.solve(p, backend="chfe", nodes=2000)
    assert sol.converged and sol.minimality == "local-minimum"
    steps = sol.info["globalization"]["steps"]
    assert steps[-3].startswith("descent on J over quintic Hermite paths, N = 1000: ")
    assert "(paused at a decrement of" in steps[-3]
    assert steps[-2].startswith("Newton polish of the descent path (N = 1000, paused): "
                                "converged")
    _check_events(sol)
    old = globalization.POLISH_PAUSE
    try:
        globalization.POLISH_PAUSE = None
        ref = ot.solve(p, backend="chfe", nodes=2000)
    finally:
        globalization.POLISH_PAUSE = old
    assert ref.converged and ref.minimality == "local-minimum" and "paused" not in ref.message
    assert math.isclose(sol.pi, ref.pi, rel_tol=1e-12)


def _check_events(sol):
    """info["globalization"]["events"] against the notes and the solve: one event per note,
    in order, with the fields of EVENT_KEYS; the attempts' phases are those of ``history``,
    their steps its steps; the descents' steps and J_h those of their notes; the times add up
    to no more than the solve's."""
    record = sol.info["globalization"]
    events, notes = record["events"], record["steps"]
    assert [e["note"] for e in events] == notes
    for e in events:
        assert set(e) == {"event", "note", *globalization.EVENT_KEYS[e["event"]]}, e
    attempts = [e for e in events if e["event"] == "attempt"]
    assert len(attempts) == record["attempts"]
    for e in attempts:
        steps = [h for h in sol.history if h["phase"] == e["phase"]]
        assert len(steps) == e["iterations"] and e["seconds"] > 0.0
        assert e["resolution"].startswith("nodes = ")
        assert (e["jacobi"] is not None) == (e["status"] == "converged" and not e["probe"])
    for e in events:
        if e["event"] == "descent":
            assert f"N = {e['N']}" in e["note"] and f"{e['steps']} steps" in e["note"]
            assert f"J_h = {e['J_h']:.8g}" in e["note"] and e["paused"] == ("paused" in e["note"])
    spent = sum(e["seconds"] + (e.get("jacobi_seconds") or 0.0) for e in events
                if "seconds" in e)
    assert 0.5 * sol.solve_time_s < spent <= sol.solve_time_s
    certified = [e for e in attempts if e["jacobi"] == "positive definite"]
    assert certified and certified[-1] is attempts[-1]      # the returned one is the last


def _failing(p, nodes):
    return ot.solve(p, backend="chfe", nodes=nodes)


def test_a_paused_polish_that_fails_resumes_the_descent(two_link, monkeypatch):
    """With one polish step allowed every polish fails (two_link, T = 50 s): after the
    paused one on 500 elements the descent goes on on the same mesh (its note says "resumed"
    and counts its steps in all), and the resumed path is polished before the next mesh."""
    monkeypatch.setattr(globalization, "POLISH_STEPS", 1)
    sol = _failing(two_link.with_horizon(50.0), 400)
    steps = sol.info["globalization"]["steps"]
    i = next(k for k, s in enumerate(steps) if "(paused at a decrement of" in s)
    assert steps[i].startswith("descent on J over quintic Hermite paths, N = 500: ")
    assert steps[i + 1].startswith("Newton polish of the descent path (N = 500, paused): "
                                   "max_iterations")
    assert steps[i + 2].startswith("descent on J over quintic Hermite paths, N = 500, "
                                   "resumed: ") and "steps in all" in steps[i + 2]
    assert steps[i + 3].startswith("Newton polish of the descent path (N = 500): "
                                   "max_iterations")
    assert steps[i + 4].startswith("descent on J over quintic Hermite paths, N = 1000: ")
    assert not sol.converged and sol.status == 1
    events = sol.info["globalization"]["events"]
    assert [e["note"] for e in events] == steps
    paused, resumed = events[i], events[i + 2]
    assert paused["paused"] and not paused["resumed"] and paused["N"] == resumed["N"] == 500
    assert resumed["resumed"] and not resumed["paused"] and resumed["steps"] > paused["steps"]
    assert all(e["status"] == "max_iterations" for e in events[i + 1:i + 4:2])


def test_levels_share_the_paused_and_the_resumed_paths(two_link, monkeypatch):
    """Inside shared_descent a second solve polishes the first one's paused path, then its
    resumed one, without descending again, and its notes are those of a solve alone but for
    saying what it reused."""
    calls = []
    real_refine, real_resume = globalization.refine, globalization.resume
    monkeypatch.setattr(globalization, "refine",
                        lambda *a, **k: calls.append(("refine", a[1])) or real_refine(*a, **k))
    monkeypatch.setattr(globalization, "resume",
                        lambda *a, **k: calls.append(("resume",)) or real_resume(*a, **k))
    monkeypatch.setattr(globalization, "POLISH_STEPS", 1)
    p = two_link.with_horizon(50.0)
    with globalization.shared_descent():          # (a failing level descends to its N)
        _failing(p, 2000)
        mark = len(calls)
        second = _failing(p, 1000)
    assert ("resume",) in calls[:mark] and calls[mark:] == []       # every path reused
    with globalization.shared_descent():
        alone = _failing(p, 1000)
    reused = "reused from an earlier level of this solve, "
    got = [s for s in second.info["globalization"]["steps"] if s.startswith("descent")]
    want = [s for s in alone.info["globalization"]["steps"] if s.startswith("descent")]
    assert [s.replace(reused, "") for s in got] == want and all(reused in s for s in got)
    assert any("resumed" in s for s in want) and len(want) == 5


def test_the_globalization_docstring_gives_the_committed_polish_resolutions():
    """ocp_toolbox.backends.globalization says from which descent mesh the polish converges
    on two_link (chfe, the stiffness study's cold rows): 5 elements per second up to 50 s,
    10 at 60 ... 100 s but 5 at 70 s. Read from results/stiffness_limit/cases.csv."""
    import csv
    import re

    from conftest import ROOT
    rates = {}
    with open(ROOT / "results" / "stiffness_limit" / "cases.csv", newline="",
              encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            if (row["problem"], row["backend"], row["start"]) != ("two_link", "chfe", "cold"):
                continue
            polished = re.findall(r"Newton polish of the descent path \(N = (\d+)[^;]*?: "
                                  r"converged", row["message"])
            if polished:
                T = float(row["T"])
                rates[T] = round(int(polished[-1]) / T / 2.5) * 2.5  # ceil(2.5 T) 2^k / T
    assert min(rates) <= 10.0 and max(rates) == 100.0
    assert rates == {T: (5.0 if T <= 50.0 or T == 70.0 else 10.0) for T in rates}
    assert "from the path of 5 elements per second up to 50 s and of 10 at 60 … 100 s " \
           "(5 at 70 s)" in " ".join(globalization.__doc__.split())


def test_a_resume_with_no_step_left_is_not_polished_again(two_link, monkeypatch):
    """A paused descent whose step budget is spent resumes to the same path: the chain notes
    it and goes on to the next mesh without polishing that path a second time."""
    monkeypatch.setattr(globalization, "POLISH_STEPS", 1)
    monkeypatch.setattr(globalization, "resume",
                        lambda path, tol, steps: resume(path, tol, path.levels[-1].iterations))
    steps = _failing(two_link.with_horizon(50.0), 400).info["globalization"]["steps"]
    i = next(k for k, s in enumerate(steps) if "(paused at a decrement of" in s)
    assert steps[i + 2].startswith("descent on J over quintic Hermite paths, N = 500, "
                                   "resumed: ") and "(not converged)" in steps[i + 2]
    assert steps[i + 3].startswith("descent on J over quintic Hermite paths, N = 1000: ")


def test_a_failing_level_leaves_the_resume_to_the_finer_levels(two_link, monkeypatch):
    """Inside shared_descent (a pi_tol ladder), two_link at T = 100 s: the level of 1200
    elements fails to polish the paused 1000-element path, and its next mesh (2000) is finer
    than itself, so it neither resumes that descent nor descends further; the level of 2400
    polishes the same paused path (reused) and converges on the certified minimum without a
    resume. A single solve of 1200 elements resumes the descent before it goes on."""
    resumes = []
    real_resume = globalization.resume
    monkeypatch.setattr(globalization, "resume",
                        lambda *a, **k: resumes.append(a[0].effort.st.N) or real_resume(*a, **k))
    p = two_link.with_horizon(100.0)
    with globalization.shared_descent():
        coarse = ot.solve(p, backend="chfe", nodes=1200)
        fine = ot.solve(p, backend="chfe", nodes=2400)
    assert resumes == []
    notes = coarse.info["globalization"]["steps"]
    assert not coarse.converged
    assert notes[-1] == ("no resumed or finer descent: every polish failed, and the paused "
                         "descent on N = 1000 and meshes finer than this level's 1200 elements "
                         "are left to the finer levels")
    assert notes[-2].startswith("Newton polish of the descent path (N = 1000, paused): diverged")
    assert not any("resumed" in n for n in notes[:-1])
    assert fine.converged and fine.minimality == "local-minimum"
    steps = fine.info["globalization"]["steps"]
    assert steps[-3].startswith("descent on J over quintic Hermite paths, N = 1000: reused from "
                                "an earlier level of this solve, ")
    assert "(paused at a decrement of" in steps[-3]
    assert steps[-2].startswith("Newton polish of the descent path (N = 1000, paused): converged")
    alone = ot.solve(p, backend="chfe", nodes=1200)
    assert not alone.converged and resumes[:1] == [1000]
    assert any(n.startswith("descent on J over quintic Hermite paths, N = 1000, resumed: ")
               for n in alone.info["globalization"]["steps"])
