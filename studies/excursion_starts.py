"""How many local minima ur5_arm3 has, and how low they go: descents from *excursion starts*.

Every cold solve of the toolbox descends from one start, the boundary cubic, and ends in the
basin that start lies in (``results/lowest_minimum/``: on ur5_arm3 auto ends on PI 68.20 from
3 s on, lowest's nonmonotone search on 29.25 at 10-12 s). To see what lies beyond, this study
starts the same descent from other paths: the boundary cubic with one joint j taken on an
excursion of amplitude a (a full or half turn, either sign) and back, over a window of the
horizon,

    q_j(t) = cubic_j(t) + a (1 − cos 2π s) / 2,   s = (t − t0) / (t1 − t0) in [0, 1],

so that q and q̇ keep their boundary values. Windows: the first and last 30 % of the horizon
(the turnpike of this arm, upright at shoulder_lift = −π/2, lies between) and the whole of it;
with the cubic itself, 37 starts per horizon.

From each start: the descent of the globalization (:mod:`ocp_toolbox.backends.descent`, monotone,
to its tolerance on each of its nested meshes of 2.5 … 40 elements per second), then qhfe at
:data:`RATE` elements per second from the finest path with ``globalization = "none"`` (Newton
alone: the polish) and its Jacobi test. Where that certifies no minimum (the descent can stop
short, after its steps, in a long valley where Newton's full steps diverge), collocation at the
same N from the descent's path (IPOPT, which descends too), then qhfe's Newton from collocation's
solution and its Jacobi test: every minimum listed is qhfe's own, certified. The distinct
certified minima found (PI equal to :data:`SAME` relative: one minimum) are listed with how many
starts reached each and the largest excursion of each joint from its boundary cubic. The lowest
is checked by collocation at the same N from it (IPOPT; its own reduced-Hessian test). Beside
them, the cold solves at the same N: ``auto``, and ``lowest`` with its excursion search (the
full turns of these starts, screened on the first mesh: :mod:`ocp_toolbox.backends.globalization`).

Position limits are not part of the problem (``ocp_toolbox.models.urdf``): the UR5's URDF limits
the elbow to ±π and the shoulder to ±2π, and the minima below may leave those ranges; the last
columns say where.

    python studies/excursion_starts.py [T ...]   # -> results/lowest_minimum/excursions.{csv,md}
                                                 #    (about 35 minutes)
    python studies/excursion_starts.py --reuse   # the starts' rows read from excursions.csv;
                                                 # the cold solves and the tables recomputed
"""
from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# two worker processes on two cores: one BLAS thread each
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np                                         # noqa: E402

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox.backends import descent                   # noqa: E402
from ocp_toolbox.backends.globalization import DESCENT_STEPS, DESCENT_TOL  # noqa: E402
from ocp_toolbox.backends.starts import boundary_cubic, path_start  # noqa: E402
from ocp_toolbox.io import read_csv, write_csv, write_text  # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "lowest_minimum"
PROBLEM = ROOT / "studies" / "problems" / "ur5_arm3.toml"
HORIZONS = tuple(float(a) for a in sys.argv[1:] if not a.startswith("--")) or (5.0, 10.0, 20.0)
#: qhfe elements per second of the polish (the fast swings of the lower minima need more than the
#: stiffness study's 20: at T = 10 s the 12.73 minimum is certified from 80 on)
RATE = 80
#: the excursions: those of lowest's excursion search (a full turn, either sign,
#: ``descent.EXCURSION_AMPLITUDES``) and half turns, over its windows
AMPLITUDES = descent.EXCURSION_AMPLITUDES + (-math.pi, math.pi)
WINDOWS = descent.EXCURSION_WINDOWS
#: two certified minima are one where their PIs agree to this, relative
SAME = 1e-6


def starts():
    yield None, 0.0, (0.0, 1.0)
    for j in range(3):
        for a in AMPLITUDES:
            for w in WINDOWS:
                yield j, a, w


def label(joint, amplitude, window) -> str:
    return "boundary cubic" if joint is None else descent.excursion_label(joint, amplitude,
                                                                           window)


def limits(p) -> list[tuple[float, float]]:
    """The URDF's position limits (lower, upper) of each joint of ``p``, in q's order."""
    pm = p.model.pin_model
    by_v = {j["v"]: j["idx_q"] for j in p.model.tree}
    return [(float(pm.lowerPositionLimit[by_v[k]]), float(pm.upperPositionLimit[by_v[k]]))
            for k in range(p.n)]


def one(args, keep: bool = False):
    T, joint, amplitude, window = args
    p = ot.load_problem(PROBLEM).with_boundary(T=T)
    t0 = time.perf_counter()
    sizes = descent.mesh_sizes(T)
    path = descent.initial_path(p, sizes[0]) if joint is None else \
        descent.excursion_path(p, sizes[0], joint, amplitude, window)
    for N in sizes:
        path = descent.refine(path, N, DESCENT_TOL, DESCENT_STEPS)
    N = int(RATE * T)
    seed = path_start(p, path.interpolant, f"descent (N = {sizes[-1]}) from an excursion")
    sol = ot.solve(p, backend="qhfe", nodes=N, start=seed, globalization="none",
                   max_iterations=60)
    via = "qhfe"
    if sol.minimality != "local-minimum":
        # the descent may stop short in a long valley (DESCENT_STEPS) where Newton's full
        # steps diverge: IPOPT from the path, then qhfe's Newton from IPOPT's minimum
        direct = ot.solve(p, backend="collocation", nodes=N, start=seed)
        if direct.converged:
            again = ot.solve(p, backend="qhfe", nodes=N, start=direct, globalization="none",
                             max_iterations=60)
            if again.converged:
                sol, via = again, "collocation, then qhfe"
    row = {"T": T, "start": label(joint, amplitude, window), "N": N,
           "J_h": float(path.levels[-1].J), "via": via, "status": sol.status_name,
           "pi": sol.pi if sol.converged else None, "minimality": sol.minimality,
           "seconds": round(time.perf_counter() - t0, 2), **describe(p, sol)}
    return (row, sol) if keep else row


def describe(p, sol) -> dict:
    """The largest excursion of each joint from the boundary cubic, its range, and whether the
    motion stays within the URDF's limits (nothing where ``sol`` did not converge)."""
    if not sol.converged:
        return {}
    tt = np.linspace(0.0, p.T, 40 * int(p.T) + 1)
    q, cubic = sol.q(tt), boundary_cubic(p, tt)[0]
    row = {f"excursion_{k + 1}": float(np.max(np.abs(q[k] - cubic[k]))) for k in range(3)}
    row.update({f"range_{k + 1}": f"{q[k].min():.2f} … {q[k].max():.2f}" for k in range(3)})
    row["within_limits"] = bool(all(lo <= q[k].min() and q[k].max() <= hi
                                    for k, (lo, hi) in enumerate(limits(p))))
    return row


FIELDS = ["T", "start", "N", "J_h", "via", "status", "pi", "minimality", "seconds",
          "excursion_1", "excursion_2", "excursion_3", "range_1", "range_2", "range_3",
          "within_limits"]
#: the rows of excursions.csv that are not starts
COLD = ("auto (cold)", "lowest (cold)")


def _read_starts() -> list[dict]:
    """The starts' rows of excursions.csv, typed as :func:`one` returns them."""
    rows = read_csv(OUT / "excursions.csv", text=("start", "via", "status", "minimality",
                                                  "range_1", "range_2", "range_3"))
    rows = [r for r in rows if r["start"] not in COLD and
            not r["start"].startswith("collocation")]
    for r in rows:
        if r["within_limits"] is not None:
            r["within_limits"] = r["within_limits"] == "True"
    return rows


def main(reuse: bool = False) -> None:
    """Every start at every horizon (two processes), then the tables; ``reuse``: the starts'
    rows from excursions.csv, only the cold solves and the tables recomputed."""
    if reuse:
        rows = [r for r in _read_starts() if r["T"] in HORIZONS]
    else:
        jobs = [(T, *st) for T in HORIZONS for st in starts()]
        with ProcessPoolExecutor(2) as pool:
            rows = list(pool.map(one, jobs))
    args_of = {label(*st): st for st in starts()}
    out, lines = [], []
    for T in HORIZONS:
        p = ot.load_problem(PROBLEM).with_boundary(T=T)
        mine = [r for r in rows if r["T"] == T]
        N = mine[0]["N"]
        auto = ot.solve(p, backend="qhfe", nodes=N)
        low = ot.solve(p, backend="qhfe", nodes=N, globalization="lowest")
        events = low.info["globalization"]["events"]
        screen = [e for e in events if e["event"] == "screen"]
        returned = [e for e in events if e["event"] == "lowest"]
        cold = {name: (sol, {"T": T, "start": name, "N": N, "via": "qhfe",
                             "status": sol.status_name, "pi": sol.pi,
                             "minimality": sol.minimality, **describe(p, sol)})
                for name, sol in zip(COLD, (auto, low))}
        minima: list[dict] = []
        for r in sorted((r for r in mine + [c[1] for c in cold.values()]
                         if r["minimality"] == "local-minimum"), key=lambda r: r["pi"]):
            if minima and abs(r["pi"] / minima[-1]["pi"] - 1) <= SAME:
                minima[-1]["from"].append(r["start"])
            else:
                minima.append({**r, "from": [r["start"]]})
        best = minima[0]
        first = best["from"][0]
        sol = cold[first][0] if first in cold else one((T, *args_of[first]), keep=True)[1]
        check = ot.solve(p, backend="collocation", nodes=N, start=sol)
        n_starts = sum(m not in COLD for m in best["from"])
        lines += [f"## T = {T:g} s (qhfe N = {N})", "",
                  f"auto, cold: PI {auto.pi:.8g} ({auto.minimality}). lowest, cold: PI "
                  f"{low.pi:.8g} ({low.minimality}; returned the "
                  f"{returned[-1]['returned'] if returned else '?'}'s; its screen's lowest "
                  f"start: {screen[0]['best'] if screen else '-'}). Starts: {len(mine)}; "
                  f"polish converged from {sum(r['status'] == 'converged' for r in mine)}, "
                  f"certified from {sum(r['minimality'] == 'local-minimum' for r in mine)}; "
                  f"distinct certified minima, with auto's and lowest's: {len(minima)}. The "
                  f"lowest, {best['pi']:.8g} (from {n_starts} starts"
                  + (", lowest" if "lowest (cold)" in best["from"] else "")
                  + f"), is {auto.pi / best['pi']:.3g} times below auto's; collocation "
                  f"N = {N} from it: PI {check.pi:.8g} ({check.minimality}), relative "
                  f"difference {abs(check.pi / best['pi'] - 1):.1e}.", "",
                  md_table(["PI", "starts reaching it", "first such start", "auto", "lowest",
                            "polished by",
                            "largest excursion from the cubic (joints 1, 2, 3) [rad]",
                            "joint ranges", "within the URDF limits"],
                           [[f"{m['pi']:.8g}", sum(x not in COLD for x in m["from"]),
                             next((x for x in m["from"] if x not in COLD), "—"),
                             "yes" if "auto (cold)" in m["from"] else "",
                             "yes" if "lowest (cold)" in m["from"] else "", m["via"],
                             ", ".join(f"{m[f'excursion_{k}']:.2f}" for k in (1, 2, 3)),
                             "; ".join(m[f"range_{k}"] for k in (1, 2, 3)),
                             "yes" if m["within_limits"] else "no"] for m in minima]), ""]
        out += mine + [c[1] for c in cold.values()]
        out.append({"T": T, "start": "collocation from the lowest", "N": N,
                    "status": check.status_name, "pi": check.pi,
                    "minimality": check.minimality})
    write_csv(OUT / "excursions.csv", out, FIELDS)
    head = ["# ur5_arm3: the local minima reached from excursion starts", "",
            "Regenerate: `python studies/excursion_starts.py` (the method: its docstring). "
            "Each start: the boundary cubic with one joint taken on an excursion (±π or ±2π "
            "and back) over the first 30 %, the last 30 % or the whole horizon; the descent "
            f"of the globalization from it, then qhfe at {RATE} elements per second "
            "(globalization none) and its Jacobi test; where that certifies no minimum, "
            "collocation from the descent's path, then qhfe from collocation's solution. "
            "Only certified minima are listed, with those of the cold solves (auto, and "
            "lowest with its excursion search) at the same N; every outcome is in "
            "excursions.csv.", ""]
    write_text(OUT / "excursions.md", "\n".join(head + lines))


if __name__ == "__main__":
    main(reuse="--reuse" in sys.argv[1:])
