"""Where indirect shooting fails, per damping and number of segments, and its integrators' cost.

    python studies/indirect_shooting_scan.py scan [DAMPING]   # -> results/indirect_shooting/scan_<DAMPING>.md
    python studies/indirect_shooting_scan.py bench            # -> results/indirect_shooting/integrators.md

``scan`` runs two_link (q(T) = (0.8, 1.0), the cold default start, ``globalization = "none"``:
the shooting iteration alone) over T = 1.0, 1.2, … 10 s, for K = 1, 4 and 16 segments, until three
consecutive failures, then refines by 0.05 s before the first failure; every converged PI is
compared with CHFE at N = 60 T to tell the minimum from another extremal. It takes 10-20 minutes
per damping on 2 cores. ``bench`` times a Newton iteration of RK4 and CVODES side by side, and RK4
on the interpreted and on the compiled right-hand sides (option ``jit``).
The stiffness study (``ocp-toolbox study studies/stiffness_limit.toml``) measures the longest
horizon of every backend, with and without globalization.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

import ocp_toolbox as ot
from ocp_toolbox.io import write_text

ROOT = Path(__file__).resolve().parent
PROBLEMS = ROOT / "problems"
OUT = ROOT.parent / "results" / "indirect_shooting"
BACKEND = "indirect-shooting"


def _chfe_minimum(problem, previous=None):
    """CHFE at N = 60 T from its linearized start, else continued from ``previous``."""
    N = int(round(60 * problem.T))
    sol = ot.solve(problem, backend="chfe", nodes=N)
    if not sol.converged and previous is not None:
        sol = ot.solve(problem, backend="chfe", nodes=N, start=previous)
    return sol if sol.converged else None


def scan_failure_horizon(segments=(1, 4, 16), T_values=None, refine=0.05, stop_after=3,
                         problem=None, verbose=True, nodes=None, **options):
    """Scan T for two_link (qT = (0.8, 1.0), cold default start) and find where shooting fails.

    For each K in ``segments``, T runs over ``T_values`` (default 1.0, 1.2, …, 10.0) until
    ``stop_after`` consecutive failures; the interval before the first failure is then refined
    with step ``refine``. Every converged PI is compared with CHFE at N = 60 T (cold, else
    continued along the scan) to tell the minimum from another extremal. ``nodes`` and
    ``options`` go to the backend (default: its defaults).

    Returns ``{K: {"first_failure": T or None, "rows": [...]}}``, each row a dict with T,
    status, niter, pi, chfe_pi, same_as_chfe, time_s, message. ``same_as_chfe`` uses
    |ΔPI| < 1e-4 PI: the discretization errors of both are below 1e-6 (CHFE: h⁴ at 60 elements
    per second; shooting: the output interpolant at long T), while distinct extremals differ by
    O(1) (e.g. 6.22 against 3.33 at T = 8.8 s).
    """
    problem = problem or ot.load_problem(PROBLEMS / "two_link.toml")
    if T_values is None:
        T_values = np.round(np.arange(1.0, 10.0 + 1e-9, 0.2), 6)
    chfe_cache: dict[float, object] = {}

    def chfe(T):
        if T not in chfe_cache:
            prev = [s for t, s in sorted(chfe_cache.items()) if t < T and s is not None]
            chfe_cache[T] = _chfe_minimum(problem.with_horizon(T), prev[-1] if prev else None)
        return chfe_cache[T]

    def run(K, T):
        t0 = time.perf_counter()
        sol = ot.solve(problem.with_horizon(float(T)), backend=BACKEND, segments=K,
                       nodes=nodes, **options)
        ref = chfe(float(T))
        row = {"K": K, "T": float(T), "status": sol.status, "niter": sol.niter, "pi": sol.pi,
               "chfe_pi": ref.pi if ref is not None else None,
               "u0": sol.info.get("u0"), "time_s": time.perf_counter() - t0,
               "message": sol.message}
        row["same_as_chfe"] = (None if sol.pi is None or row["chfe_pi"] is None
                               else abs(sol.pi - row["chfe_pi"]) < 1e-4 * row["chfe_pi"])
        if verbose:
            pi = "-" if sol.pi is None else f"{sol.pi:.8g}"
            ref_pi = "-" if row["chfe_pi"] is None else f"{row['chfe_pi']:.8g}"
            print(f"K={K:2d} T={T:5.2f} status={sol.status} it={sol.niter:2d} PI={pi:>12} "
                  f"CHFE={ref_pi:>12} same={row['same_as_chfe']} {row['time_s']:.1f}s | "
                  f"{sol.message[:90]}", flush=True)
        return row

    out = {}
    for K in segments:
        rows, misses = [], 0
        for T in T_values:
            rows.append(run(K, T))
            misses = misses + 1 if rows[-1]["status"] != 0 else 0
            if misses >= stop_after:
                break
        failed = [r["T"] for r in rows if r["status"] != 0]
        first = failed[0] if failed else None
        if first is not None and refine and first > T_values[0]:
            prev = max(r["T"] for r in rows if r["T"] < first)
            for T in np.round(np.arange(prev + refine, first - 1e-9, refine), 6):
                rows.append(run(K, T))
            failed = sorted(r["T"] for r in rows if r["status"] != 0)
            first = failed[0]
        out[K] = {"first_failure": first, "rows": sorted(rows, key=lambda r: r["T"])}
        if verbose:
            print(f"K={K}: first failure at T = {first}", flush=True)
    return out


def benchmark_integrators(T_values=(1.0, 5.0), segments=(1, 16), repeats=3) -> list[dict]:
    """Solve time per Newton iteration (best of ``repeats``) for RK4 and CVODES, two_link, with
    the shooting iteration alone (globalization none)."""
    problem = ot.load_problem(PROBLEMS / "two_link.toml")
    rows = []
    for T in T_values:
        for K in segments:
            for integrator in ("rk4", "cvodes"):
                p = problem.with_horizon(T)
                kw = dict(backend=BACKEND, segments=K, integrator=integrator, nodes=100,
                          globalization="none")
                ot.solve(p, **kw)                                        # build
                sols = [ot.solve(p, **kw) for _ in range(repeats)]
                best = min(s.solve_time_s for s in sols)
                s = sols[0]
                rows.append({"T": T, "K": K, "integrator": integrator, "status": s.status_name,
                             "iterations": s.niter, "best_s": best,
                             "per_iteration_ms": 1e3 * best / max(1, s.niter), "pi": s.pi})
    return rows


#: (problem, T, K) of the compiled-against-interpreted timing: two_link and the 3-joint arm,
#: single and multiple shooting, where the plain iteration converges
JIT_CASES = (("two_link", 1.0, 1), ("two_link", 5.0, 16), ("ur5_arm3", 1.0, 1),
             ("ur5_arm3", 1.0, 4))


def benchmark_jit(cases=JIT_CASES, repeats=3) -> list[dict]:
    """Wall time of ``ot.solve`` with RK4 (1000 steps, globalization none) on the interpreted
    right-hand sides (``jit = "off"``) and on the compiled ones, in alternation (medians of
    ``repeats`` pairs, by :func:`ocp_toolbox.bench.common.alternate`), after every background
    compiler is done: ``compile_s`` is the time waited for it, the build of the library on an
    empty cache (e.g. ``OCP_TOOLBOX_CACHE`` pointing to an empty directory), about 0 when it is
    found on disk (the table says which). ``same_pi``: the two PIs are equal to the last bit
    (None where a solve failed)."""
    from ocp_toolbox.api import transcribe
    from ocp_toolbox.bench.common import Outcome, alternate
    from ocp_toolbox.equations import optimality_conditions
    rows = []
    for name, T, K in cases:
        p = ot.load_problem(PROBLEMS / f"{name}.toml").with_horizon(T)
        kw = dict(backend=BACKEND, segments=K, steps=1000, nodes=100, globalization="none")
        t0 = time.perf_counter()
        jit = transcribe(p, **{k: v for k, v in kw.items() if k != "globalization"}
                         ).wait_compiled()
        compile_s = time.perf_counter() - t0
        optimality_conditions(p.model).compiled("residual")   # the metrics' library, untimed

        def solve(mode):
            def run():
                sol = ot.solve(p, jit=mode, **kw)
                return Outcome(sol.converged, sol.pi, sol.niter, sol.status_name,
                               sol.solve_time_s)
            return run
        outs = alternate({"off": solve("off"), "auto": solve("auto")}, ["off", "auto"],
                         repeats)
        walls = {mode: [o.wall_s for o in runs] for mode, runs in outs.items()}
        off, on = outs["off"][-1], outs["auto"][-1]
        rows.append({"problem": name, "T": T, "K": K, "status": on.status,
                     "iterations": on.iterations, "interpreted_s": float(np.median(walls["off"])),
                     "compiled_s": float(np.median(walls["auto"])),
                     "speedup": float(np.median(walls["off"]) / np.median(walls["auto"])),
                     "same_pi": on.pi == off.pi if on.converged and off.converged else None,
                     "compile_s": compile_s, "jit": jit})
        print(rows[-1], flush=True)
    return rows


def _cache_state() -> str:
    """Whether the compile cache held shooting libraries when the timing began."""
    from ocp_toolbox import codegen
    found = len(list(codegen.cache_dir().glob("shooting_rhs+*.so")))
    return ("the build: the compile cache held no shooting library at the start" if not found
            else f"loading: the compile cache held {found} shooting libraries at the start")


def _table(rows, columns) -> str:
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    fmt = lambda v: "—" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))
    return head + "".join("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |\n"
                          for r in rows)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = argv[0] if argv else "scan"
    note = f"<!-- generated by `python studies/indirect_shooting_scan.py {' '.join(argv)}` -->\n"
    if command == "bench":
        cache_state = _cache_state()
        jit = benchmark_jit()               # first: each of its builds is the process's first
        rows = benchmark_integrators()
        write_text(OUT / "integrators.md", note + _table(
            rows, ["T", "K", "integrator", "status", "iterations", "best_s", "per_iteration_ms",
                   "pi"]) + "\nRK4 on interpreted and on compiled right-hand sides (option `jit`; "
            "1000 steps, globalization none; `ot.solve` wall time, medians of 3 pairs in "
            f"alternation; compile_s: the wait for the compiler, {cache_state}):\n\n" + _table(
            jit, ["problem", "T", "K", "status", "iterations", "interpreted_s", "compiled_s",
                  "speedup", "same_pi", "compile_s", "jit"]))
        return 0
    damping = argv[1] if len(argv) > 1 else "armijo"
    result = scan_failure_horizon(damping=damping, globalization="none", nodes=100)
    text = note + f"damping = {damping!r}, globalization = 'none'\n\n"
    for K, res in result.items():
        text += f"### K = {K}: first failure at T = {res['first_failure']} s\n\n"
        text += _table(res["rows"], ["T", "status", "niter", "pi", "chfe_pi", "same_as_chfe",
                                     "time_s"]) + "\n"
    write_text(OUT / f"scan_{damping}.md", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
