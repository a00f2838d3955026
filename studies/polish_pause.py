"""The descent's pause (``ocp_toolbox.backends.globalization.POLISH_PAUSE``): where the polish
converges from along a crawling descent, and what the pause saves.

1. ``snapshots``: two_link at T = 100 s, the descent of the chain (2.5 and 5 elements per
   second to DESCENT_TOL), then on 1000 elements stopped after k steps for several k; from
   each path, the polish of the chain (chfe, N = 4000, full Newton steps, POLISH_STEPS, the
   chain's early-divergence test), its outcome and PI. Which paths lie in the polish's basin,
   against the decrement the descent had there.
2. ``cost``: the cold ``auto`` solve (``ot.solve``, no start) with the pause and without it
   (POLISH_PAUSE = None), in alternation (3 rounds, medians, after an untimed solve of each),
   on two_link at the stiffness study's resolutions (chfe 40, qhfe 20 elements per second),
   and whether both end on the same certified minimum.

    python studies/polish_pause.py      # -> results/polish_pause/{snapshots,cost}.csv, pause.md
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.backends import descent, globalization    # noqa: E402
from ocp_toolbox.backends.starts import path_start         # noqa: E402
from ocp_toolbox.io import write_csv, write_text           # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "polish_pause"
SNAPSHOT_T, SNAPSHOT_BACKEND, SNAPSHOT_NODES = 100.0, "chfe", 4000
#: steps of the descent on 1000 elements after which its path is polished
SNAPSHOT_STEPS = (5, 10, 20, 30, 40, 55, 80, 120, 160, 400)
COST_T = (10.0, 20.0, 50.0, 70.0, 100.0)
RATES = {"chfe": 40, "qhfe": 20}
ROUNDS = 3


def _problem(T: float):
    return ot.load_problem(ROOT / "studies" / "problems" / "two_link.toml").with_horizon(T)


def _polish(p, path, N):
    """The chain's polish of ``path``: globalization._Record.attempt, as auto calls it."""
    from ocp_toolbox.api import resolve, transcribe
    _, _, opts = resolve(p, SNAPSHOT_BACKEND, SNAPSHOT_NODES)
    seed = path_start(p, path.interpolant, f"descent (N = {N})")
    return globalization._Record(SNAPSHOT_BACKEND, None).attempt(
        transcribe(p, SNAPSHOT_BACKEND, SNAPSHOT_NODES), p, opts, seed, "none",
        min(globalization.POLISH_STEPS, opts["max_iterations"]), "polish")


def snapshots() -> list[dict]:
    p = _problem(SNAPSHOT_T)
    sizes = descent.mesh_sizes(p.T)
    path = descent.initial_path(p, sizes[0])
    for N in sizes[:2]:
        path = descent.refine(path, N, globalization.DESCENT_TOL, globalization.DESCENT_STEPS)
    N = sizes[2]
    E = descent.Effort(p, N, 5, descent.DESCENT_POINTS)
    x = descent.transfer(path.effort, path.x, E)
    rows, done = [], 0
    for k in SNAPSHOT_STEPS:
        x, lv = descent.newton_descent(E, x, globalization.DESCENT_TOL, k - done)
        done += lv.iterations
        sol = _polish(p, descent.DescentPath(E, x), N)
        rows.append({"T": p.T, "N_descent": N, "descent_steps": done,
                     "descent_converged": lv.converged, "J_h": lv.J,
                     "decrement_over_J": lv.decrement / abs(lv.J),
                     "polish": f"{SNAPSHOT_BACKEND} N = {SNAPSHOT_NODES}",
                     "polish_status": sol.status_name, "polish_steps": sol.niter,
                     "polish_pi": sol.metrics["pi"] if sol.converged else None})
        print(rows[-1], flush=True)
        if lv.converged:
            break
    return rows


def _solve(p, backend, N, pause):
    globalization.POLISH_PAUSE = pause
    t0 = time.perf_counter()
    sol = ot.solve(p, backend=backend, nodes=N)
    sol.metrics["pi"]
    return time.perf_counter() - t0, sol


def cost() -> list[dict]:
    rows = []
    keep = globalization.POLISH_PAUSE
    variants = {"pause": keep, "none": None}
    try:
        for T in COST_T:
            p = _problem(T)
            for backend, rate in RATES.items():
                N = int(rate * T)
                sols = {k: _solve(p, backend, N, v)[1] for k, v in variants.items()}
                times = {k: [] for k in variants}
                for _ in range(ROUNDS):
                    for k, v in variants.items():
                        dt, sols[k] = _solve(p, backend, N, v)
                        times[k].append(dt)
                row = {"problem": "two_link", "T": T, "backend": backend, "N": N}
                for k in variants:
                    s = sols[k]
                    events = s.info.get("globalization", {}).get("events", [])
                    row.update({f"status_{k}": s.status_name, f"pi_{k}": s.metrics["pi"],
                                f"minimality_{k}": s.minimality,
                                f"attempts_{k}": s.info.get("globalization", {}).get(
                                    "attempts"),
                                f"paused_{k}": sum(e["event"] == "descent" and e["paused"]
                                                   for e in events),
                                f"median_s_{k}": statistics.median(times[k])})
                row["ratio"] = row["median_s_pause"] / row["median_s_none"]
                row["same_minimum"] = (row["status_pause"] == row["status_none"] == "converged"
                                       and abs(row["pi_pause"] / row["pi_none"] - 1) < 1e-8
                                       and row["minimality_pause"] == row["minimality_none"])
                rows.append(row)
                print(row, flush=True)
    finally:
        globalization.POLISH_PAUSE = keep
    return rows


def main() -> None:
    snap, costs = snapshots(), cost()
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "snapshots.csv", snap)
    write_csv(OUT / "cost.csv", costs)
    write_report(snap, costs)


def write_report(snap: list[dict], costs: list[dict]) -> None:
    """results/polish_pause/pause.md from the rows of both parts."""
    where = [[f"{r['descent_steps']}{' (converged)' if r['descent_converged'] else ''}",
              f"{r['J_h']:.9g}", f"{r['decrement_over_J']:.2g}", r["polish_status"],
              r["polish_steps"], "" if r["polish_pi"] is None else f"{r['polish_pi']:.12g}"]
             for r in snap]
    spent = [[f"{r['T']:g}", r["backend"], r["N"], f"{r['pi_pause']:.10g}",
              "yes" if r["same_minimum"] else "NO", r["paused_pause"],
              f"{r['median_s_pause']:.3f}", f"{r['median_s_none']:.3f}", f"{r['ratio']:.2f}"]
             for r in costs]
    text = "\n".join([
        "# The descent's pause before DESCENT_TOL", "",
        "Regenerate: `python studies/polish_pause.py`.", "",
        f"## Where the polish converges from (two_link, T = {SNAPSHOT_T:g} s)", "",
        f"The descent on {snap[0]['N_descent']} quintic elements, stopped after k steps; the "
        f"chain's polish ({snap[0]['polish']}) from each path.", "",
        md_table(["descent steps", "J_h", "decrement / J_h", "polish", "polish steps", "PI"],
                 where),
        "## Cost of the cold auto solve, with the pause and without", "",
        f"`ot.solve(...)` with no start, medians of {ROUNDS} in alternation; paused: how many "
        "paused descents the chain polished.", "",
        md_table(["T [s]", "backend", "N", "PI", "same minimum", "paused", "time with [s]",
                  "time without [s]", "with / without"], spent)])
    write_text(OUT / "pause.md", text)


if __name__ == "__main__":
    main()
