"""``globalization = "lowest"`` against ``"auto"``: which certified minimum each returns, and at
what price.

On the one-link arm held horizontal (q0 = qT = π/2 at rest) the hold is an extremal, a local
minimum below the first conjugate point and a saddle beyond it; Newton from the linearized start
(chfe, qhfe) then converges to a certified local minimum that need not be the lowest, and
``auto`` returns it, while ``lowest`` also runs the descent and returns the lower of the two.
For each horizon and Hermite backend (chfe 12.5, qhfe 7.5 elements per second, at least 20 and
10): both modes' PI, verdict and which minimum ``lowest`` returned, the relative gap, and the
wall time of ``ot.solve(...).pi`` (median of 3 in alternation, after an untimed solve of each).
The same for two_link's stiffness-study boundary values at short horizons, where both modes
find the same minimum and the price is the descent alone.

    python studies/lowest_minimum.py     # -> results/lowest_minimum/{lowest.csv,lowest.md}
"""
from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.io import write_csv, write_text           # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "lowest_minimum"
PROBLEMS = ROOT / "studies" / "problems"
#: (label, problem file, boundary changes, horizons)
CASES = [("held one_link", "one_link.toml", {"q0": [math.pi / 2], "qT": [math.pi / 2]},
          (2.0, 3.0, 4.0, 5.0, 6.0, 8.0)),
         ("two_link", "two_link.toml", {}, (1.0, 3.0, 5.0))]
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


def write_report(rows: list[dict]) -> None:
    """results/lowest_minimum/lowest.md from the rows."""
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
                  "lowest [ms]", "lowest / auto"], body)])
    write_text(OUT / "lowest.md", text)


def main() -> None:
    rows = cases()
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "lowest.csv", rows)
    write_report(rows)


if __name__ == "__main__":
    main()
