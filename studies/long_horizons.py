"""Long horizons at the accuracy a user asks for: each indirect backend, cold, with the default
``pi_tol = 1e-6`` and no resolution given, against the lowest minimum known.

    python studies/long_horizons.py [--quick] [--out results/long_horizons]

For every (problem, backend, T) of :data:`CASES` the public call ``ot.solve(problem,
backend=..., pi_tol=1e-6)`` runs once in this process (the transcriptions of other cases may be
cached, as in a user's session; compiled code comes from the disk cache). The table gives its
wall time, status, the levels of the pi_tol ladder, the PI, its estimated error, the minimality
verdict, and the relative difference to the reference PI at that T from the committed stiffness
study (``results/stiffness_limit/cases.csv``): among its certified local minima on the same
extremal as the call's (PI within :data:`SAME_EXTREMAL`), the case with the smallest PI error
estimate (a cold start first between two solves of one discretization). (The lowest PI itself
can be a coarse discretization's, below the minimum: collocation at 10 intervals per second,
4e-6 below at T = 100 s.) Beside it, whether that extremal is the lowest the study found there
(``extremal = min``, :mod:`ocp_toolbox.extremals`): on ur5_arm3 at 10 s the ``lowest`` rows end
on a minimum 2.33 times lower than the one the auto calls find. Writes ``pi_tol.csv`` and
``pi_tol.md`` (atomically).

``--quick`` runs the cases with T <= 20 s only.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

import ocp_toolbox as ot
from ocp_toolbox.io import write_text

ROOT = Path(__file__).resolve().parent
#: (problem, backend, T): the stiffness study's longest horizons on each robot
CASES = [(prob, backend, T)
         for prob, horizons in (("one_link", (50.0, 100.0)), ("two_link", (20.0, 50.0, 100.0)),
                                ("ur5_arm3", (10.0, 20.0)))
         for backend in ("chfe", "qhfe", "indirect-shooting")
         for T in horizons]
PI_TOL = 1e-6
#: two PIs this close (relative) are one extremal (the stiffness study's extremal_rtol)
SAME_EXTREMAL = 1e-3
FIELDS = ["problem", "backend", "T", "status", "wall_s", "levels", "pi", "pi_error_estimate",
          "minimality", "reference_pi", "reference", "rel_to_reference", "lowest_pi",
          "on_lowest", "message"]


def references() -> dict:
    """(problem, T) -> the certified local minima of the committed stiffness study that have an
    error estimate, as ((estimate, warm, PI), "backend N = ... (start), estimate ...",
    lowest found) sorted by :func:`_before` (module docstring)."""
    import functools
    found: dict = {}
    with open(ROOT.parent / "results" / "stiffness_limit" / "cases.csv", newline="") as f:
        for r in csv.DictReader(f):
            if r["minimality"] != "local-minimum" or not r["pi_error_estimate"]:
                continue
            key, est = (r["problem"], float(r["T"])), float(r["pi_error_estimate"])
            rank = (est, r["start"] != "cold", float(r["pi"]))
            found.setdefault(key, []).append(
                (rank, f"{r['backend']} N = {r['nodes']} ({r['start']}), estimate {est:.1e}",
                 r["extremal"] == "min"))
    order = functools.cmp_to_key(lambda a, b: -1 if _before(a[0], b[0]) else
                                 1 if _before(b[0], a[0]) else 0)
    return {key: sorted(v, key=order) for key, v in found.items()}


def reference(candidates: list, pi: float | None = None) -> tuple[float | None, str]:
    """(PI, which) of the best-ranked candidate on the extremal of ``pi`` (within
    :data:`SAME_EXTREMAL`), or on the lowest extremal found if ``pi`` is None; (None, "")
    if there is none."""
    for rank, which, lowest in candidates:
        if (lowest if pi is None else abs(rank[2] / pi - 1.0) <= SAME_EXTREMAL):
            return rank[2], which
    return None, ""


def _before(a: tuple, b: tuple) -> bool:
    """Whether reference candidate ``a`` = (estimate, warm, PI) ranks before ``b``: the smaller
    estimate; but two PIs equal to 1e-12 are the same discretization solved from two starts
    onto the same extremal, whose estimates differ only by their check solves (1e-5 relative
    at T = 100 s), and then the cold start ranks first, so that the choice does not follow
    the last bits of a rerun."""
    if abs(a[2] - b[2]) <= 1e-12 * abs(b[2]):
        return a[1] < b[1]
    return a[0] < b[0]


def run_case(prob: str, backend: str, T: float, best: dict) -> dict:
    problem = ot.load_problem(ROOT / "problems" / f"{prob}.toml").with_horizon(T)
    t0 = time.perf_counter()
    sol = ot.solve(problem, backend=backend, pi_tol=PI_TOL)
    pi, est, verdict = sol.pi, sol.pi_error_estimate, sol.minimality
    wall = time.perf_counter() - t0       # the call, and the PI and estimate it reports
    levels = " ".join(str(lv["resolution"]) + ("" if lv["status"] == "converged" else
                                               f"({lv['status']})")
                      for lv in sol.info.get("pi_tol", {}).get("levels", []))
    candidates = best.get((prob, T), [])
    ref, which = reference(candidates, pi) if pi is not None else (None, "")
    rel = None if pi is None or ref is None else pi / ref - 1.0
    lowest, _ = reference(candidates)
    return {"problem": prob, "backend": backend, "T": T, "status": sol.status_name,
            "wall_s": wall, "levels": levels, "pi": pi, "pi_error_estimate": est,
            "minimality": verdict, "reference_pi": ref, "reference": which,
            "rel_to_reference": rel, "lowest_pi": lowest,
            "on_lowest": (None if pi is None or lowest is None else
                          abs(pi / lowest - 1.0) <= SAME_EXTREMAL),
            "message": sol.message if not sol.converged else ""}


def _fmt(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def markdown(rows: list[dict]) -> str:
    out = ["Long horizons at the default accuracy: `ot.solve(problem, backend=..., "
           f"pi_tol={PI_TOL:g})`, cold, no resolution given (`python studies/long_horizons.py`). "
           "reference: the certified local minimum of results/stiffness_limit/cases.csv on the "
           f"call's extremal (PI within {SAME_EXTREMAL:g}) at that T with the smallest PI error "
           "estimate; lowest: the best-resolved certified minimum on the lowest extremal the "
           "study found there.", "",
           "| problem | backend | T [s] | status | wall [s] | levels | PI | estimate | minimality "
           "| PI / reference − 1 | reference | lowest PI | on the lowest |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['problem']} | {r['backend']} | {r['T']:g} | {r['status']} | "
                   f"{r['wall_s']:.2f} | {r['levels']} | {_fmt(r['pi'], '.10g')} | "
                   f"{_fmt(r['pi_error_estimate'], '.1e')} | {r['minimality']} | "
                   f"{_fmt(r['rel_to_reference'], '.1e')} | {r['reference'] or '—'} | "
                   f"{_fmt(r['lowest_pi'], '.10g')} | "
                   + ("—" if r["on_lowest"] is None else "yes" if r["on_lowest"] else "**no**")
                   + " |")
    failed = [r for r in rows if r["message"]]
    if failed:
        out += ["", "Not converged:"] + [f"- {r['problem']} {r['backend']} T = {r['T']:g}: "
                                        f"{r['message'][:300]}" for r in failed]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the cases with T <= 20 s only")
    ap.add_argument("--out", default=str(ROOT.parent / "results" / "long_horizons"))
    args = ap.parse_args(argv)
    best = references()
    rows = []
    for prob, backend, T in CASES:
        if args.quick and T > 20.0:
            continue
        row = run_case(prob, backend, T, best)
        rows.append(row)
        print(f"{prob} {backend} T = {T:g}: {row['status']}, {row['wall_s']:.2f} s, PI "
              f"{_fmt(row['pi'], '.10g')}, {row['minimality']}", flush=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "pi_tol.csv", buf.getvalue())
    write_text(out / "pi_tol.md", markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
