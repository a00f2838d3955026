"""The Gauss points of the descent's J_h (``ocp_toolbox.backends.descent.DESCENT_POINTS``): the
cold ``auto`` solve (``ot.solve``, no start) with 4 points per element against 5, in alternation
(3 pairs, medians) after an untimed solve of each, on the cases of the bench's globalization
cost (two_link at T = 100 s) and a few shorter horizons; and whether both end on the same
certified minimum.

    python studies/descent_points.py      # -> results/descent_points/points.csv, points.md
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.backends import descent                   # noqa: E402
from ocp_toolbox.io import write_csv, write_text           # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "descent_points"
#: (problem, T, backend, N): N at 40 (chfe) and 20 (qhfe) elements per second, as the
#: stiffness study's auto rows
CASES = [("two_link", 100.0, "chfe", 4000), ("two_link", 100.0, "qhfe", 2000),
         ("two_link", 50.0, "chfe", 2000), ("two_link", 20.0, "qhfe", 400),
         ("two_link", 12.0, "chfe", 480), ("ur5_arm3", 20.0, "chfe", 800)]
POINTS = (4, 5)
PAIRS = 3


def _descent_steps(events) -> list[str]:
    """Steps per descent mesh from the chain's events: "372 steps", or for a paused mesh
    "55 steps (paused)", and "282 steps (paused at 166)" where the descent resumed."""
    per_mesh: dict[int, str] = {}
    for e in events:
        if e["event"] != "descent":
            continue
        steps = f"{e['steps']} steps" + (f" ({e['curvature_steps']} of negative curvature)"
                                         if e["curvature_steps"] else "")
        if e["resumed"] and e["N"] in per_mesh:
            per_mesh[e["N"]] = f"{steps} (paused at {per_mesh[e['N']].split(' steps')[0]})"
        else:
            per_mesh[e["N"]] = steps + (" (paused)" if e["paused"] else "")
    return list(per_mesh.values())


def _solve(p, backend, N, points):
    descent.DESCENT_POINTS = points
    t0 = time.perf_counter()
    sol = ot.solve(p, backend=backend, nodes=N)
    return time.perf_counter() - t0, sol


def main() -> None:
    rows = []
    keep = descent.DESCENT_POINTS
    try:
        for name, T, backend, N in CASES:
            p = ot.load_problem(ROOT / "studies" / "problems" / f"{name}.toml").with_horizon(T)
            sols = {k: _solve(p, backend, N, k)[1] for k in POINTS}     # builds everything
            times = {k: [] for k in POINTS}
            for _ in range(PAIRS):
                for k in POINTS:
                    dt, sols[k] = _solve(p, backend, N, k)
                    times[k].append(dt)
            row = {"problem": name, "T": T, "backend": backend, "N": N}
            for k in POINTS:
                s = sols[k]
                levels = _descent_steps(s.info.get("globalization", {}).get("events", []))
                row.update({f"status_{k}": s.status_name, f"pi_{k}": s.metrics["pi"],
                            f"minimality_{k}": s.minimality,
                            f"descent_steps_{k}": " + ".join(levels) or "none",
                            f"median_s_{k}": statistics.median(times[k])})
            row["ratio_4_to_5"] = row["median_s_4"] / row["median_s_5"]
            row["same_minimum"] = (row["status_4"] == row["status_5"] == "converged" and
                                   abs(row["pi_4"] / row["pi_5"] - 1) < 1e-8 and
                                   row["minimality_4"] == row["minimality_5"])
            rows.append(row)
            print(row, flush=True)
    finally:
        descent.DESCENT_POINTS = keep
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "points.csv", rows)
    write_report(rows)


def write_report(rows: list[dict]) -> None:
    """results/descent_points/points.md from the rows."""
    body = [[r["problem"], f"{r['T']:g}", r["backend"], r["N"], f"{r['pi_4']:.10g}",
             "yes" if r["same_minimum"] else "NO", r["descent_steps_4"], r["descent_steps_5"],
             f"{r['median_s_4']:.3f}", f"{r['median_s_5']:.3f}", f"{r['ratio_4_to_5']:.2f}"]
            for r in rows]
    write_text(OUT / "points.md", "\n".join([
        "# The descent's Gauss points: 4 against 5 per element", "",
        "Regenerate: `python studies/descent_points.py`. Cold `ot.solve` (globalization "
        f"auto), medians of {PAIRS} in alternation; descent steps per mesh.", "",
        md_table(["problem", "T [s]", "backend", "N", "PI (4)", "same minimum",
                  "descent steps (4)", "descent steps (5)", "time 4 [s]", "time 5 [s]",
                  "4 / 5"], body)]))


if __name__ == "__main__":
    main()
