"""The PI error estimates of the peers, against independent PIs.

    python studies/peer_accuracy.py [--out results/peer_accuracy]

* scipy-bvp (``ocp_toolbox/backends/scipy_bvp.py``, "Accuracy"): its accuracy is ``tol``, so its
  estimate is the difference from its solve at tol / 10 started from the solution, times
  1 / (1 - 1 / MIN_GAIN). For the cases of ``results/references.csv`` listed in
  :data:`BVP_CASES` and every tol of :data:`BVP_TOLS`: the true error of both solves, the gain
  (coarse error over fine error, which the factor assumes at least MIN_GAIN), the difference
  over the true error, and the estimate over the true error (at least 1 where it bounds it).
* rockit (``ocp_toolbox/backends/rockit_peer.py``, "Accuracy"): Richardson at its order in N.
  ``pi_tol = 1e-6`` solves on the problems and horizons of :data:`ROCKIT_CASES`, against the
  references (``results/references.csv`` where it has the case, else QHFE at pi_tol = 1e-8),
  at the default first level and, where the default ends on another extremal, at the first
  levels of :data:`FIRST_LEVELS`.

Writes ``scipy_bvp.csv``, ``rockit.csv`` and ``table.md`` (atomically).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import ocp_toolbox as ot
from ocp_toolbox import references
from ocp_toolbox.backends import rockit_peer, scipy_bvp
from ocp_toolbox.backends.accuracy import quadrature_pi
from ocp_toolbox.io import write_csv, write_text

ROOT = Path(__file__).resolve().parent
BVP_CASES = ("one_link-T1", "one_link-T5", "one_link-T10", "two_link-T1", "two_link-T5",
             "two_link-T10")
BVP_TOLS = (1e-5, 1e-6, 1e-7, 1e-8)
ROCKIT_CASES = {"one_link": range(1, 11), "two_link": range(1, 11), "ur5_arm3": range(1, 11),
                "double_pendulum": range(1, 6)}
#: first levels (intervals, per second) tried where the default first level ends elsewhere
FIRST_LEVELS = ((5, 5.0), (8, 8.0), (10, 10.0))
#: a PI this far above the reference is another extremal
EXTREMAL_RTOL = 1e-3
BVP_FIELDS = ["case", "tol", "status", "mesh_nodes", "fine_status", "fine_mesh_nodes", "error",
              "fine_error", "gain", "difference_over_error", "estimate", "estimate_over_error"]
ROCKIT_FIELDS = ["problem", "T", "first_level", "status", "nodes", "levels", "reference",
                 "reference_from", "pi", "error", "estimate", "estimate_over_error",
                 "minimality", "seconds"]


def _problem(case: str):
    name, T = case.split("-T")
    return ot.load_problem(ROOT / "problems" / f"{name}.toml").with_horizon(float(T))


def scipy_bvp_rows(refs) -> list[dict]:
    rows = []
    for case in BVP_CASES:
        problem, ref = _problem(case), refs[case].pi
        for tol in BVP_TOLS:
            sol = ot.solve(problem, backend="scipy-bvp", tol=tol)
            row = {"case": case, "tol": tol, "status": sol.status_name,
                   "mesh_nodes": sol.info.get("mesh_nodes", "")}
            if sol.converged:
                fine = ot.solve(problem, backend="scipy-bvp",
                                tol=tol / scipy_bvp.TOL_STEP, start=sol)
                err = abs(quadrature_pi(sol) / ref - 1)
                row.update(fine_status=fine.status_name,
                           fine_mesh_nodes=fine.info.get("mesh_nodes", ""), error=err,
                           estimate=sol.pi_error_estimate)
                if fine.converged:
                    fine_err = abs(quadrature_pi(fine) / ref - 1)
                    diff = abs(quadrature_pi(sol) - quadrature_pi(fine)) / abs(quadrature_pi(fine))
                    row.update(fine_error=fine_err, gain=err / fine_err if fine_err else math.inf,
                               difference_over_error=diff / err)
                if sol.pi_error_estimate is not None:
                    row["estimate_over_error"] = sol.pi_error_estimate / err
            rows.append(row)
            print(row, flush=True)
    return rows


def _rockit_solve(problem, first) -> tuple:
    saved = rockit_peer.Rockit.pi_tol_start
    rockit_peer.Rockit.pi_tol_start = first
    try:
        t0 = time.perf_counter()
        sol = ot.solve(problem, backend="rockit", pi_tol=1e-6)
        return sol, time.perf_counter() - t0
    finally:
        rockit_peer.Rockit.pi_tol_start = saved


def rockit_rows(refs) -> list[dict]:
    rows = []
    for name, horizons in ROCKIT_CASES.items():
        p0 = ot.load_problem(ROOT / "problems" / f"{name}.toml")
        for T in horizons:
            problem = p0.with_horizon(float(T))
            case = f"{name}-T{T}"
            if case in refs:
                ref, source = refs[case].pi, "references.csv"
            else:
                ref, source = ot.solve(problem, backend="qhfe", pi_tol=1e-8).pi, "qhfe pi_tol 1e-8"
            firsts = [rockit_peer.Rockit.pi_tol_start]
            k = 0
            while k < len(firsts):
                sol, seconds = _rockit_solve(problem, firsts[k])
                err = abs(sol.pi / ref - 1) if sol.converged else None
                est = sol.pi_error_estimate if sol.converged else None
                levels = sol.info.get("pi_tol", {}).get("levels", [])
                rows.append({
                    "problem": name, "T": T, "first_level": f"{firsts[k][0]}, {firsts[k][1]:g}/s",
                    "status": sol.status_name, "nodes": sol.nodes,
                    "levels": " ".join(str(lv["resolution"]) for lv in levels),
                    "reference": ref, "reference_from": source,
                    "pi": sol.pi if sol.converged else "", "error": err if err is not None else "",
                    "estimate": est if est is not None else "",
                    "estimate_over_error": est / err if est and err else "",
                    "minimality": sol.minimality, "seconds": round(seconds, 2)})
                print(rows[-1], flush=True)
                if k == 0 and err is not None and err > EXTREMAL_RTOL:
                    firsts += list(FIRST_LEVELS)
                k += 1
    return rows


def _range(values, fmt="{:.2g}") -> str:
    vals = [v for v in values if v not in ("", None)]
    return f"{fmt.format(min(vals))} … {fmt.format(max(vals))}" if vals else "—"


def markdown(bvp: list[dict], rk: list[dict]) -> str:
    out = ["<!-- generated by `python studies/peer_accuracy.py`; do not edit -->",
           "### scipy-bvp: the estimate against a solve at tol / 10", "",
           f"Cases {', '.join(BVP_CASES)}; tol {', '.join(f'{t:g}' for t in BVP_TOLS)}. "
           "error: relative PI error against results/references.csv; gain: the solve's error "
           "over the finer solve's; estimate / error >= 1 where the estimate bounds the error.",
           "", "| case | tol | status | mesh | error | fine error | gain | difference / error "
           "| estimate / error |", "|---|---|---|---|---|---|---|---|---|"]
    f = lambda v, spec=".2e": format(v, spec) if isinstance(v, float) else str(v or "—")
    for r in bvp:
        out.append(f"| {r['case']} | {r['tol']:g} | {r['status']}"
                   f"{'' if r.get('fine_status', 'converged') == 'converged' else ' (finer: ' + r['fine_status'] + ')'}"
                   f" | {r['mesh_nodes']} | {f(r.get('error'))} | {f(r.get('fine_error'))} | "
                   f"{f(r.get('gain'), '.3g')} | {f(r.get('difference_over_error'), '.3g')} | "
                   f"{f(r.get('estimate_over_error'), '.3g')} |")
    out += ["", f"Gain {_range([r.get('gain') for r in bvp], '{:.3g}')}; difference / error "
            f"{_range([r.get('difference_over_error') for r in bvp], '{:.3g}')}; estimate / "
            f"error {_range([r.get('estimate_over_error') for r in bvp], '{:.3g}')}.", "",
            "### rockit: pi_tol = 1e-6", "",
            "Reference: results/references.csv where it has the case, else QHFE at pi_tol = "
            f"1e-8. A PI more than {EXTREMAL_RTOL:g} above the reference is another extremal; "
            "there the first levels " + ", ".join(f"({a}, {b:g}/s)" for a, b in FIRST_LEVELS)
            + " are tried too.", "",
            "| problem | T [s] | first level | status | levels | error | estimate / error | "
            "minimality | time [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rk:
        other = r["error"] != "" and r["error"] > EXTREMAL_RTOL
        error = f"another extremal: PI {r['pi'] / r['reference']:.3g}x" if other else f(r["error"])
        ratio = "—" if other else f(r["estimate_over_error"], ".3g")
        out.append(f"| {r['problem']} | {r['T']} | {r['first_level']} | {r['status']} | "
                   f"{r['levels']} | {error} | {ratio} | {r['minimality']} | {r['seconds']} |")
    same = [r for r in rk if r["error"] != "" and r["error"] <= EXTREMAL_RTOL]
    other = [r for r in rk if r["error"] != "" and r["error"] > EXTREMAL_RTOL]
    out += ["", f"On the reference's extremal ({len(same)} solves): error "
            f"{_range([r['error'] for r in same])}, estimate / error "
            f"{_range([r['estimate_over_error'] for r in same], '{:.3g}')}. On another extremal: "
            + (", ".join(f"{r['problem']} T = {r['T']} s at ({r['first_level']}) PI "
                         f"{r['pi'] / r['reference']:.3g}x" for r in other) or "none") + "."]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT.parent / "results" / "peer_accuracy"))
    args = ap.parse_args(argv)
    refs = references.load()
    bvp = scipy_bvp_rows(refs)
    rk = rockit_rows(refs)
    out = Path(args.out)
    write_csv(out / "scipy_bvp.csv", bvp, BVP_FIELDS)
    write_csv(out / "rockit.csv", rk, ROCKIT_FIELDS)
    write_text(out / "table.md", markdown(bvp, rk))
    return 0


if __name__ == "__main__":
    sys.exit(main())
