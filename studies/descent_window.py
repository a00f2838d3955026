"""The Armijo window of the descent (``ocp_toolbox.backends.globalization.AUTO_WINDOW``): the
monotone test (1, auto's) against nonmonotone ones, in auto's whole chain.

For each window M, every cold ``auto`` solve of chfe (40 elements per second) and qhfe (20) at
the horizons of the stiffness study (one_link and two_link to 100 s, ur5_arm3 to 20 s, the
study's minimum N) and of chfe on two_link between other boundary values (q0 = (0.42, 0.14),
qT = (1.03, 0.17): the issue's case for indirect shooting) at 1.95, 5, 10, 20 and 40 s: its PI
and verdict, and the descent's work (Σ steps × N over the meshes it descended). Against M = 1:
how many solves end on the same minimum (PI within 1e-6), on a lower or a higher one, and the
work. Its findings set the design: the nonmonotone descent is not auto's, but the second search
of ``globalization = "lowest"`` (``LOWEST_WINDOW``), whose minimum is compared with the
monotone one's.

    python studies/descent_window.py    # -> results/descent_window/{window.csv,window.md}
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.backends import globalization             # noqa: E402
from ocp_toolbox.io import write_csv, write_text           # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "descent_window"
PROBLEMS = ROOT / "studies" / "problems"
WINDOWS = (1, 5, 8, 10, 15, 20)
STIFFNESS_T = tuple(range(1, 13)) + (14, 16, 18, 20, 25, 30, 40, 50, 60, 70, 80, 90, 100)
#: (label, problem file, boundary changes, horizons, {backend: (per second, min N)})
CASES = [("one_link", "one_link.toml", {}, STIFFNESS_T, {"chfe": (40, 50), "qhfe": (20, 25)}),
         ("two_link", "two_link.toml", {}, STIFFNESS_T, {"chfe": (40, 60), "qhfe": (20, 30)}),
         ("ur5_arm3", "ur5_arm3.toml", {}, tuple(T for T in STIFFNESS_T if T <= 20),
          {"chfe": (40, 40), "qhfe": (20, 20)}),
         ("two_link, q0 = (0.42, 0.14), qT = (1.03, 0.17)", "two_link.toml",
          {"q0": [0.42, 0.14], "qT": [1.03, 0.17]}, (1.95, 5, 10, 20, 40),
          {"chfe": (40, 60)})]
#: two PIs within this relative distance are the same minimum
SAME = 1e-6


def run(window: int) -> list[dict]:
    keep = globalization.AUTO_WINDOW
    globalization.AUTO_WINDOW = window
    rows = []
    try:
        for label, file, changes, horizons, backends in CASES:
            base = ot.load_problem(PROBLEMS / file)
            for T in horizons:
                p = base.with_boundary(T=float(T), **changes)
                for backend, (rate, least) in backends.items():
                    N = max(least, math.ceil(rate * T - 1e-9))
                    t0 = time.perf_counter()
                    sol = ot.solve(p, backend=backend, nodes=N)
                    wall = time.perf_counter() - t0
                    events = (sol.info.get("globalization") or {}).get("events", [])
                    work = sum(e["steps"] * e["N"] for e in events
                               if e["event"] == "descent" and not e["reused"])
                    rows.append({"window": window, "problem": label, "T": float(T),
                                 "backend": backend, "N": N, "status": sol.status_name,
                                 "pi": sol.metrics["pi"] if sol.converged else None,
                                 "minimality": sol.minimality if sol.converged else "",
                                 "descent_work": work, "wall_s": wall})
    finally:
        globalization.AUTO_WINDOW = keep
    return rows


def compare(rows: list[dict]) -> tuple[list[list], list[list]]:
    """(summary rows per window, the solves whose minimum differs from the monotone one's)."""
    key = lambda r: (r["problem"], r["T"], r["backend"])           # noqa: E731
    mono = {key(r): r for r in rows if r["window"] == 1}
    summary, differ = [], []
    for w in WINDOWS:
        mine = [r for r in rows if r["window"] == w]
        same = lower = higher = other = 0
        for r in mine:
            m = mono[key(r)]
            if r["pi"] is None or m["pi"] is None:
                other += (r["pi"] is None) != (m["pi"] is None)
                same += r["pi"] is None and m["pi"] is None
                continue
            rel = r["pi"] / m["pi"] - 1.0
            if abs(rel) <= SAME:
                same += 1
                continue
            lower, higher = lower + (rel < 0), higher + (rel > 0)
            differ.append([w, r["problem"], f"{r['T']:g}", r["backend"], r["N"],
                           f"{m['pi']:.8g} ({m['minimality']})",
                           f"{r['pi']:.8g} ({r['minimality']})", f"{rel:+.3g}"])
        work = sum(r["descent_work"] for r in mine)
        work1 = sum(m["descent_work"] for m in mono.values())
        summary.append([w, len(mine), same, lower, higher, other,
                        f"{work / work1:.3f}" if work1 else "",
                        f"{sum(r['wall_s'] for r in mine):.1f}"])
    return summary, differ


def main() -> None:
    rows = []
    for w in WINDOWS:
        rows += run(w)
        print(f"window {w}: {sum(r['wall_s'] for r in rows if r['window'] == w):.1f} s",
              flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "window.csv", rows)
    summary, differ = compare(rows)
    text = "\n".join([
        "# The descent's Armijo window in auto's chain", "",
        "Regenerate: `python studies/descent_window.py`. Cold `ot.solve(problem, backend, "
        "nodes)` with `globalization.AUTO_WINDOW` = M (1: the monotone test, auto's); against "
        f"M = 1: the same minimum (PI within {SAME:g}), a lower or a higher one, a status "
        "that differs; the descent's work Σ steps × N over its meshes, and the wall time of "
        "the solves (one run, not alternated).", "",
        md_table(["M", "solves", "same minimum", "lower", "higher", "status differs",
                  "descent work / M = 1", "wall [s]"], summary), "",
        "Solves whose minimum differs from the monotone descent's:", "",
        md_table(["M", "problem", "T [s]", "backend", "N", "M = 1: PI (verdict)",
                  "M: PI (verdict)", "relative"], differ)])
    write_text(OUT / "window.md", text)


if __name__ == "__main__":
    main()
