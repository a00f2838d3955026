"""``globalization = "lowest"`` against ``"auto"``: which certified minimum each returns, and at
what price.

On the one-link arm held horizontal (q0 = qT = π/2 at rest) the hold is an extremal, a local
minimum below the first conjugate point and a saddle beyond it; Newton from the linearized start
(chfe, qhfe) then converges to a certified local minimum that need not be the lowest, and
``auto`` returns it, while ``lowest`` also runs the descents and returns the lowest.
For each horizon and Hermite backend (chfe 12.5, qhfe 7.5 elements per second, at least 20 and
10): both modes' PI, verdict and which minimum ``lowest`` returned, the relative gap, and the
wall time of ``ot.solve(...).pi`` (median of 3 in alternation, after an untimed solve of each).
The same for two_link's stiffness-study boundary values at short horizons, where both modes
find the same minimum and the price is the descent alone; for the first three joints of the UR5
(ur5_arm3) and for two_link between other boundary values at long horizons, where ``lowest``'s
second, nonmonotone descent can end on a lower minimum than the monotone one.

The branch: the lower minimum of ur5_arm3 found by ``lowest`` at T = 12 s (qhfe, 20 elements
per second) followed by natural continuation in T
(:func:`ocp_toolbox.continuation.continue_in_T`: steps of 0.1 s without halving, each solve
started from the previous solution, ``globalization = "none"``) down to 2 s and up to 20 s,
with its PI and verdict at every whole second beside ``auto``'s cold solve there (the minimum
every cold solve of the stiffness study returns).

With ``pi_tol`` instead of N (ur5_arm3 at 10 s, the 6-joint UR5 at 2 s): what both modes
return at the default accuracy.

    python studies/lowest_minimum.py     # -> results/lowest_minimum/{lowest,branch}.{csv,md},
                                         #    pi_tol.csv
    python studies/lowest_minimum.py --pi-tol    # the pi_tol rows and lowest.md only; the
                                                 # fixed-N rows read from lowest.csv
"""
from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np                                         # noqa: E402

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.continuation import continue_in_T         # noqa: E402
from ocp_toolbox.io import read_csv, write_csv, write_text  # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "lowest_minimum"
PROBLEMS = ROOT / "studies" / "problems"
#: (label, problem file, boundary changes, horizons)
CASES = [("held one_link", "one_link.toml", {"q0": [math.pi / 2], "qT": [math.pi / 2]},
          (2.0, 3.0, 4.0, 5.0, 6.0, 8.0)),
         ("two_link", "two_link.toml", {}, (1.0, 3.0, 5.0)),
         ("ur5_arm3", "ur5_arm3.toml", {}, (5.0, 10.0, 12.0, 16.0, 20.0)),
         ("two_link, q0 = (0.42, 0.14), qT = (1.03, 0.17)", "two_link.toml",
          {"q0": [0.42, 0.14], "qT": [1.03, 0.17]}, (20.0, 40.0))]
#: the branch: (problem file, backend, elements per second, where it is found, step, ends)
BRANCH = ("ur5_arm3.toml", "qhfe", 20, 12.0, 0.1, (2.0, 20.0))
RATES = {"chfe": (12.5, 20), "qhfe": (7.5, 10)}
ROUNDS = 3


def _solve(p, backend, N, mode):
    t0 = time.perf_counter()
    sol = ot.solve(p, backend=backend, nodes=N, globalization=mode)
    sol.metrics["pi"]
    return time.perf_counter() - t0, sol


def cases() -> list[dict]:
    rows = []
    for label, file, changes, horizons in CASES:
        base = ot.load_problem(PROBLEMS / file)
        for T in horizons:
            p = base.with_boundary(T=T, **changes)
            for backend, (rate, least) in RATES.items():
                N = max(least, math.ceil(rate * T))
                sols = {m: _solve(p, backend, N, m)[1] for m in ("auto", "lowest")}
                times = {m: [] for m in sols}
                for _ in range(ROUNDS):
                    for m in sols:
                        dt, sols[m] = _solve(p, backend, N, m)
                        times[m].append(dt)
                a, b = sols["auto"], sols["lowest"]
                events = [e for e in b.info.get("globalization", {}).get("events", [])
                          if e["event"] == "lowest"]
                row = {"problem": label, "T": T, "backend": backend, "N": N}
                for m, s in sols.items():
                    row.update({f"status_{m}": s.status_name,
                                f"pi_{m}": s.metrics["pi"] if s.converged else None,
                                f"minimality_{m}": s.minimality if s.converged else "",
                                f"median_s_{m}": statistics.median(times[m])})
                row["returned"] = events[-1]["returned"] if events else "(no comparison)"
                row["gap"] = (row["pi_auto"] / row["pi_lowest"] - 1.0
                              if a.converged and b.converged else None)
                row["cost_ratio"] = row["median_s_lowest"] / row["median_s_auto"]
                rows.append(row)
                print(row, flush=True)
    return rows


def write_report(rows: list[dict], tol_rows: list[dict]) -> None:
    """results/lowest_minimum/lowest.md from the rows (fixed N, then pi_tol)."""
    def pi(r, m):
        return (f"{r[f'pi_{m}']:.8g} ({r[f'minimality_{m}']})" if r[f"pi_{m}"] is not None
                else r[f"status_{m}"])
    body = [[r["problem"], f"{r['T']:g}", r["backend"], r["N"], pi(r, "auto"), pi(r, "lowest"),
             r["returned"], "" if r["gap"] is None else f"{r['gap']:.3g}",
             f"{r['median_s_auto'] * 1e3:.1f}", f"{r['median_s_lowest'] * 1e3:.1f}",
             f"{r['cost_ratio']:.2f}"] for r in rows]
    text = "\n".join([
        "# globalization = \"lowest\" against \"auto\"", "",
        "Regenerate: `python studies/lowest_minimum.py`. `ot.solve(problem, backend, nodes, "
        "globalization=...)`, cold; gap: PI(auto) / PI(lowest) − 1; times: medians of "
        f"{ROUNDS} in alternation (wall time of the call and its PI).", "",
        md_table(["problem", "T [s]", "backend", "N", "auto: PI (verdict)",
                  "lowest: PI (verdict)", "lowest returned", "gap", "auto [ms]",
                  "lowest [ms]", "lowest / auto"], body), "",
        f"With `pi_tol = {PI_TOL:g}` and no N (the default accuracy): each level follows the "
        "previous level's extremal; with `lowest` it also runs the searches (all but the "
        "excursion search) at its own resolution, and the excursion search alone at the level "
        "that meets pi_tol (where it certifies nothing there, again at twice the elements, up "
        "to 80 per second); the ladder starts again where one certifies a lower minimum "
        "(restarted at; a level appears twice where the ladder restarted on it after meeting "
        "pi_tol there; not followed: a lower certified minimum whose restarted ladder did not "
        "meet pi_tol, so that the ladder that did was returned). Wall time of the call, once:",
        "", md_table(["problem", "T [s]", "backend", "mode", "status", "levels", "restarted at",
                      "PI (verdict)", "not followed", "time [s]"],
                     [[r["problem"], f"{r['T']:g}", r["backend"], r["mode"], r["status"],
                       r["levels"], r["restarted"], "" if r["pi"] is None else
                       f"{r['pi']:.8g} ({r['minimality']})",
                       "" if r.get("unmet_rival_pi") is None else f"{r['unmet_rival_pi']:.8g}",
                       f"{r['wall_s']:.2f}"] for r in tol_rows])])
    write_text(OUT / "lowest.md", text)


def branch() -> list[dict]:
    """The lower minimum of :data:`BRANCH` followed in T (module docstring), one row per whole
    second: the branch's PI and verdict, and auto's cold solve at the same N."""
    file, backend, rate, T0, step, (lo, hi) = BRANCH
    base = ot.load_problem(PROBLEMS / file)

    def at(T):
        return base.with_boundary(T=T), max(10, math.ceil(rate * T - 1e-9))
    def solve_at(T, previous):
        p, N = at(T)
        return ot.solve(p, backend=backend, nodes=N, start=previous, globalization="none")
    p, N = at(T0)
    first = ot.solve(p, backend=backend, nodes=N, globalization="lowest")
    found = {T0: first}
    for targets in (np.arange(T0 - 1, lo - 0.5, -1), np.arange(T0 + 1, hi + 0.5)):
        sol = first
        for T in targets:                  # the whole seconds, away from T0
            carried = continue_in_T(solve_at, sol, float(T), max_step=step)
            if not carried.converged:
                break
            sol = found[float(T)] = carried.solution
    rows = []
    for T in sorted(found):
        p, N = at(T)
        cold = ot.solve(p, backend=backend, nodes=N)
        b = found[T]
        rows.append({"problem": file.removesuffix(".toml"), "T": T, "backend": backend, "N": N,
                     "pi_branch": b.metrics["pi"], "minimality_branch": b.minimality,
                     "pi_auto": cold.metrics["pi"] if cold.converged else None,
                     "minimality_auto": cold.minimality if cold.converged else "",
                     "ratio": (cold.metrics["pi"] / b.metrics["pi"]
                               if cold.converged else None)})
        print(rows[-1], flush=True)
    return rows


def write_branch(rows: list[dict]) -> None:
    file, backend, rate, T0, step, (lo, hi) = BRANCH
    body = [[f"{r['T']:g}", r["N"], f"{r['pi_branch']:.8g} ({r['minimality_branch']})",
             "" if r["pi_auto"] is None else f"{r['pi_auto']:.8g} ({r['minimality_auto']})",
             "" if r["ratio"] is None else f"{r['ratio']:.3f}"] for r in rows]
    text = "\n".join([
        f"# The lower minimum of {file.removesuffix('.toml')}, followed in T", "",
        "Regenerate: `python studies/lowest_minimum.py`. Found by `globalization = \"lowest\"` "
        f"at T = {T0:g} s ({backend}, {rate} elements per second), followed by natural "
        f"continuation in steps of {step:g} s to {lo:g} and {hi:g} s (`globalization = "
        "\"none\"`, each solve from the previous one); auto: the cold solve at the same N.",
        "", md_table(["T [s]", "N", "branch: PI (verdict)", "auto, cold: PI (verdict)",
                      "auto / branch"], body)])
    write_text(OUT / "branch.md", text)


#: the pi_tol solves: (problem file, T, backends)
PI_TOL_CASES = (("ur5_arm3.toml", 10.0, ("chfe", "qhfe")), ("ur5_arm3.toml", 20.0, ("qhfe",)),
                ("ur5.toml", 2.0, ("chfe", "qhfe")))
PI_TOL = 1e-6


def pi_tol_rows() -> list[dict]:
    """``ot.solve(problem, backend, pi_tol=1e-6, globalization=...)`` without nodes, for both
    modes: each level follows the previous one's extremal, and with lowest also runs the
    searches at its own resolution, restarting the ladder on a lower certified minimum."""
    rows = []
    for file, T, backends in PI_TOL_CASES:
        p = ot.load_problem(PROBLEMS / file).with_boundary(T=T)
        for backend in backends:
            for mode in ("auto", "lowest"):
                t0 = time.perf_counter()
                sol = ot.solve(p, backend=backend, pi_tol=PI_TOL, globalization=mode)
                pi = sol.metrics["pi"] if sol.converged else None
                wall = time.perf_counter() - t0
                ladder = sol.info.get("pi_tol", {})
                levels = ladder.get("levels", [])
                rows.append({"problem": file.removesuffix(".toml"), "T": T, "backend": backend,
                             "mode": mode, "status": sol.status_name,
                             "levels": " ".join(str(lv["resolution"]) for lv in levels),
                             "restarted": ", ".join(f"{ladder['resolution']} = {R}"
                                                   for R in ladder.get("restarted_at", [])),
                             "pi": pi, "minimality": sol.minimality if sol.converged else "",
                             "unmet_rival_pi": ladder.get("unmet_rival", {}).get("pi"),
                             "wall_s": wall})
                print(rows[-1], flush=True)
    return rows


def main(pi_tol_only: bool = False) -> None:
    """Every table; ``pi_tol_only``: the pi_tol rows and lowest.md, with the fixed-N rows of the
    committed lowest.csv (those solves run no ladder, so nothing in them depends on it)."""
    OUT.mkdir(parents=True, exist_ok=True)
    if pi_tol_only:
        rows = read_csv(OUT / "lowest.csv", text=("problem", "backend"))
    else:
        rows = cases()
        write_csv(OUT / "lowest.csv", rows)
    tol_rows = pi_tol_rows()
    write_csv(OUT / "pi_tol.csv", tol_rows)
    write_report(rows, tol_rows)
    if pi_tol_only:
        return
    rows = branch()
    write_csv(OUT / "branch.csv", rows)
    write_branch(rows)


if __name__ == "__main__":
    main(pi_tol_only="--pi-tol" in sys.argv[1:])
