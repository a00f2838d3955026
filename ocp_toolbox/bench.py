"""Benchmarks: work-precision, scaling in nodes and DOF, and the cost of a Newton step.

Run ``ocp-toolbox bench [--quick] [--out results/bench]`` or ``python -m ocp_toolbox.bench``.
Every headline figure is a ratio or a slope measured side by side in one run (these machines
are noisy); absolute times are context only. Timings are medians of repeats and use
``Solution.solve_time_s`` (the solve alone: no build, no metrics).

Outputs (written atomically into ``--out``):

* ``work_precision.csv`` / ``.png`` — |PI − PI_ref| / PI_ref against solve time, every backend, on
  one_link T = 1 and two_link T = 1 and 5, over a ladder of resolutions. PI_ref is QHFE at a fine
  mesh (its error is below 1e-11 at the meshes used).
* ``scaling_nodes.csv`` / ``.png`` — CHFE and QHFE at N = 50…6400: total solve time and time per
  Newton iteration, with the fitted log-log slope.
* ``newton_limit.csv`` — at each N, one full Newton step (evaluation, assembly, factorization,
  solve, update) beside the factorization and solve of the same matrix alone, banded (LAPACK
  dgbsv) and sparse (SuperLU).
* ``scaling_dof.csv`` — build and solve time against n (1, 2, 3, 6) where URDF robots exist.
* ``head_to_head.csv`` — the fastest CHFE and collocation settings that reach a PI error of 1e-6
  on two_link, T = 1 (read off the work-precision ladders), timed again in alternation (41 CHFE
  solves, each after a collocation solve: 82 of those); the CHFE/collocation target is the ratio of these medians (default tolerances).
  Likewise the linearity target t(3200)/t(100) comes from 21 pairs of CHFE solves in alternation
  (``summary.json``, ``linear_scaling``). A third, context row: CHFE at the same N with every
  step exact (:data:`EXACT_LOOP_CHFE`), 41 more solves, each after a collocation solve too.
* ``summary.json`` — the targets with their measured values.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import codegen
from .api import solve, transcribe
from .backends import BACKENDS, clear_cache
from .config import load_problem
from .io import save_figure, write_json, write_text

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "studies" / "problems"

#: resolutions per backend and per second of horizon, coarse to fine, in steps of about 1.25
#: so that "the fastest run reaching an accuracy" is resolved equally finely for every backend
LADDERS = {
    "chfe": [10, 13, 16, 20, 25, 32, 40, 50, 64, 80, 100, 128, 160, 200, 256, 320],
    "qhfe": [4, 5, 6, 8, 10, 13, 16, 20, 25, 32, 40, 50, 64, 80],
    "collocation": [4, 5, 6, 8, 10, 13, 16, 20, 25, 32, 40, 50, 64, 80],
    "direct-shooting": [8, 10, 13, 16, 20, 25, 32, 40, 50, 64, 80],
    # indirect shooting's accuracy is set by its RK4 steps; its output samples (nodes), through
    # which the metrics see the solution, grow with them so they do not limit the PI
    "indirect-shooting": [{"nodes": k // 4, "steps": k} for k in (20, 40, 80, 160, 320, 640)],
}
QUICK_LADDERS = {name: ladder[:2] for name, ladder in LADDERS.items()}


def _median_solve(problem, backend, nodes, repeats, **kw):
    """Solve ``repeats`` times after an untimed warm-up that builds and waits for the compiled
    functions; the median solve time."""
    sol = solve(problem, backend=backend, nodes=nodes, **kw)
    from .equations import optimality_conditions
    optimality_conditions(problem.model, kw.get("control_form", "auto")).compiled("residual")
    sol = solve(problem, backend=backend, nodes=nodes, **kw)   # compiled code, if any, in use
    times = [sol.solve_time_s]
    for _ in range(repeats - 1):
        sol = solve(problem, backend=backend, nodes=nodes, **kw)
        times.append(sol.solve_time_s)
    return sol, float(np.median(times))


def work_precision(quick: bool, repeats: int) -> list[dict]:
    one = load_problem(PROBLEMS / "one_link.toml")
    two = load_problem(PROBLEMS / "two_link.toml")
    cases = [("one_link", one), ("two_link", two), ("two_link", two.with_horizon(5.0))]
    if quick:
        cases = cases[1:2]
    ladders = QUICK_LADDERS if quick else LADDERS
    rows = []
    for name, problem in cases:
        T = problem.T
        ref = solve(problem, backend="qhfe", nodes=int(200 * T))
        if not ref.converged:
            raise RuntimeError(f"reference QHFE solve failed for {name} T={T}: {ref.message}")
        for backend in BACKENDS:
            for rung in ladders.get(backend, [10, 20, 40]):
                # a rung is nodes per second, or a dict of per-second nodes and options
                rung = dict(rung) if isinstance(rung, dict) else {"nodes": rung}
                per_s = {k: max(1, int(round(v * T))) for k, v in rung.items()}
                nodes = per_s.pop("nodes")
                sol, t = _median_solve(problem, backend, nodes, repeats, **per_s)
                err = abs(sol.pi - ref.pi) / ref.pi if sol.converged else None
                rows.append({"problem": name, "T": T, "backend": backend, "nodes": nodes,
                             "options": " ".join(f"{k}={v}" for k, v in per_s.items()),
                             "converged": sol.converged, "status": sol.status_name,
                             "pi": sol.pi, "pi_ref": ref.pi, "pi_rel_error": err,
                             "iterations": sol.niter, "solve_time_s": t})
    return rows


def scaling_nodes(quick: bool, repeats: int) -> list[dict]:
    two = load_problem(PROBLEMS / "two_link.toml")
    Ns = [50, 100, 200] if quick else [50, 100, 200, 400, 800, 1600, 3200, 6400]
    rows = []
    for backend in ("chfe", "qhfe"):
        for N in Ns:
            sol, t = _median_solve(two, backend, N, repeats)
            # iterations + the start's linear solve
            rows.append({"backend": backend, "N": N, "converged": sol.converged,
                         "iterations": sol.niter, "solve_time_s": t,
                         "time_per_iteration_s": t / (sol.niter + 1)})
    return rows


def newton_limit(quick: bool, repeats: int) -> list[dict]:
    import scipy.linalg.lapack as lapack
    import scipy.sparse.linalg as spla
    two = load_problem(PROBLEMS / "two_link.toml")
    Ns = [100, 200] if quick else [25, 100, 400, 1600, 3200, 6400]
    rows = []
    for backend in ("chfe", "qhfe"):
        for N in Ns:
            reps = max(3, repeats) if N > 100 else max(101, repeats)   # small steps are noisy
            tr = transcribe(two, backend, N)
            sol = tr.solve(two)
            st = tr.st
            fields = [sol.nodal[k] for k in ("q", "dq", "ddq") if k in sol.nodal] + \
                     [sol.nodal[k] for k in ("u", "du", "ddu") if k in sol.nodal]
            X = np.stack(fields).transpose(2, 0, 1)

            def best(fn):
                ts = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    fn()
                    ts.append(time.perf_counter() - t0)
                return float(np.median(ts))

            with tr.workspace(two.T) as ws:
                xs = ws.scaled(X)
                t_step = best(lambda: ws.newton_step(xs))
                t_eval = best(lambda: ws.evaluate(xs, jacobian=True))
                point = ws.evaluate(xs, jacobian=True)
                r, jnz = point.F.copy(), ws.jnz.copy()
                t_assemble = best(lambda: ws.assemble(jnz))            # as the step does it
                ab = ws.assemble(jnz).reshape((st.ldab, st.n_free), order="F")
                copies = [np.array(ab, order="F") for _ in range(reps)]
                it = iter(copies)
                t_banded = best(lambda: lapack.dgbsv(st.kl, st.ku, next(it), r, overwrite_ab=1))
                A = ws.csc_matrix(jnz)
            t_splu = best(lambda: spla.splu(A).solve(r))
            bare = min(t_banded, t_splu)
            rows.append({"backend": backend, "N": N, "unknowns": st.n_free,
                         "bandwidth": f"{st.kl}+{st.ku}", "newton_step_s": t_step,
                         "evaluation_s": t_eval, "assembly_s": t_assemble,
                         "factor_solve_banded_s": t_banded, "factor_solve_splu_s": t_splu,
                         "step_over_bare": t_step / bare, "jit": tr.jit_status})
    return rows


def scaling_dof(quick: bool, repeats: int) -> list[dict]:
    """Build and CHFE solve time against n, for the problems that exist."""
    cases = [("one_link", PROBLEMS / "one_link.toml", {}),
             ("two_link", PROBLEMS / "two_link.toml", {}),
             ("double_pendulum", PROBLEMS / "double_pendulum.toml", {}),
             ("ur5", PROBLEMS / "ur5.toml", {})]
    if quick:
        cases = cases[:2]
    rows = []
    for name, path, over in cases:
        if not path.exists():
            continue
        try:
            problem = load_problem(path, overrides=over)
        except Exception as exc:  # a robot family that is not installed: say so, go on
            rows.append({"problem": name, "n": None, "error": str(exc)})
            continue
        with _empty_compile_cache():
            sol = solve(problem, backend="chfe")
        _, t = _median_solve(problem, "chfe", sol.nodes, repeats)
        rows.append({"problem": name, "n": problem.n, "nodes": sol.nodes,
                     "converged": sol.converged, "build_time_s": sol.build_time_s,
                     "solve_time_s": t, "control_form": sol.info.get("control_form")})
    return rows


@contextmanager
def _empty_compile_cache():
    """Cold conditions: no cached equations or transcriptions, an empty compile cache (a
    detached compile job may still be writing into it when the block ends: the directory is
    then left for the system to clean)."""
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as tmp:
        old = os.environ.get("OCP_TOOLBOX_CACHE")
        os.environ["OCP_TOOLBOX_CACHE"] = tmp
        try:
            _clear_all()
            yield
        finally:
            if old is None:
                os.environ.pop("OCP_TOOLBOX_CACHE")
            else:
                os.environ["OCP_TOOLBOX_CACHE"] = old
            _clear_all()


def _clear_all():
    from . import equations
    clear_cache()
    equations._CACHE.clear()
    codegen._LOADED.clear()


def build_times() -> dict:
    """two_link: cold build (empty compile cache) and a second solve in the same process."""
    two = load_problem(PROBLEMS / "two_link.toml")
    from .equations import optimality_conditions
    with _empty_compile_cache():
        first = solve(two, backend="chfe", nodes=60)
        oc = optimality_conditions(two.model)
        oc.compiled("residual")                      # wait for the background compiler
        compile_s = oc.compile_seconds()
        second = solve(two.with_horizon(2.0), backend="chfe", nodes=60)
        _clear_all()
        warm_disk = solve(two, backend="chfe", nodes=60)
    return {"build_cold_s": first.build_time_s, "background_compile_s": compile_s,
            "jit_second_solve": second.info.get("jit"),
            "build_second_solve_s": second.build_time_s,
            "second_solve_reused": bool(second.info.get("reused_transcription")),
            "build_with_disk_cache_s": warm_disk.build_time_s, "jit": first.info.get("jit")}


def fit_slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def _fastest(wp, backend, problem="two_link", T=1.0, tol=1e-6):
    """The work-precision row of ``backend`` that reaches ``tol`` in the least time."""
    ok = [r for r in wp if r["backend"] == backend and r["problem"] == problem and r["T"] == T
          and r["pi_rel_error"] is not None and r["pi_rel_error"] <= tol]
    return min(ok, key=lambda r: r["solve_time_s"]) if ok else None


def _speedup(wp, backend, tol) -> float | None:
    """Collocation's least time to a PI error <= tol over ``backend``'s (two_link, T = 1)."""
    a, b = _fastest(wp, backend, tol=tol), _fastest(wp, "collocation", tol=tol)
    return b["solve_time_s"] / a["solve_time_s"] if (a and b) else None


#: a context row of the head-to-head run, not part of the target: CHFE with every perturbation
#: step exact (``last_step = "newton"``, the paper's loop as written), against the default, whose
#: confirming last step reuses the factorized Newton matrix; same N, same tol, same PI
EXACT_LOOP_CHFE = ("chfe", {"last_step": "newton"})
EXACT_LOOP_LABEL = "chfe last_step=newton"


def _alternate(problem, runs: dict, order: list, rounds: int) -> tuple[dict, dict]:
    """Solve ``runs[label] = (backend, nodes, options)`` in the repeated ``order``, after an
    untimed warm-up of each; the solve times per label and the last solution of each."""
    for backend, nodes, opts in runs.values():
        _median_solve(problem, backend, nodes, 1, **opts)     # build, compiled code in use
    times = {label: [] for label in runs}
    last = {}
    for _ in range(rounds):
        for label in order:
            backend, nodes, opts = runs[label]
            last[label] = sol = solve(problem, backend=backend, nodes=nodes, **opts)
            times[label].append(sol.solve_time_s)
    return times, last


def _quartiles(times) -> dict:
    return {"solves": len(times), "median_solve_time_s": float(np.median(times)),
            "q1_solve_time_s": float(np.percentile(times, 25)),
            "q3_solve_time_s": float(np.percentile(times, 75))}


def head_to_head(wp, quick: bool) -> list[dict]:
    """The fastest setting of CHFE and of collocation that reaches PI error <= 1e-6 (two_link,
    T = 1), each at its default tolerances, timed in alternation, solve for solve, so that a slow
    phase of the machine hits both; plus CHFE at the same N with ``EXACT_LOOP_CHFE``.

    Their ladders are plain resolutions (no per-rung options)."""
    best = {b: _fastest(wp, b) for b in ("chfe", "collocation")}
    if any(r is None for r in best.values()):
        return []
    runs = {"chfe": ("chfe", best["chfe"]["nodes"], {}),
            "collocation": ("collocation", best["collocation"]["nodes"], {}),
            EXACT_LOOP_LABEL: (EXACT_LOOP_CHFE[0], best["chfe"]["nodes"], EXACT_LOOP_CHFE[1])}
    # every CHFE solve follows a collocation solve (and each collocation solve a CHFE one), so
    # the context row does not warm the caches for the target's row
    order = ["chfe", "collocation", EXACT_LOOP_LABEL, "collocation"]
    times, last = _alternate(load_problem(PROBLEMS / "two_link.toml"), runs, order,
                             3 if quick else 41)
    pi_ref = best["chfe"]["pi_ref"]
    return [{"backend": b, "label": label, "nodes": nodes,
             "options": " ".join(f"{k}={v}" for k, v in opts.items()),
             "converged": last[label].converged, "iterations": last[label].niter,
             "pi_rel_error": (abs(last[label].pi - pi_ref) / pi_ref
                              if last[label].converged else None),
             **_quartiles(times[label])}
            for label, (b, nodes, opts) in runs.items()]


def linear_scaling(quick: bool, small: int = 100, large: int = 3200) -> dict:
    """CHFE total solve time at N = ``small`` and ``large``, timed in alternation (21 pairs),
    for the linearity target; the scaling_nodes sweep times each N in its own block."""
    if quick:
        small, large = 50, 200
    runs = {N: ("chfe", N, {}) for N in (small, large)}
    times, _ = _alternate(load_problem(PROBLEMS / "two_link.toml"), runs, [small, large],
                          3 if quick else 21)
    return {"small": small, "large": large, "pairs": len(times[small]),
            "small_median_s": float(np.median(times[small])),
            "large_median_s": float(np.median(times[large])),
            "ratio": float(np.median(times[large]) / np.median(times[small]))}


def targets(nl, bt, hh, ls=None) -> list[dict]:
    out = []
    med = {r["label"]: r["median_solve_time_s"] for r in hh}
    ratio = med["chfe"] / med["collocation"] if {"chfe", "collocation"} <= med.keys() else None
    out.append({"target": "CHFE time / collocation time to PI error <= 1e-6 (two_link, T = 1)",
                "goal": "<= 0.1", "measured": ratio,
                "met": None if ratio is None else ratio <= 0.1})
    if EXACT_LOOP_LABEL in med and "collocation" in med:
        out.append({"target": "(context) the same with every CHFE step exact (last_step = newton)",
                    "goal": "-", "measured": med[EXACT_LOOP_LABEL] / med["collocation"],
                    "met": None})
    if ls is not None and (ls["small"], ls["large"]) == (100, 3200):
        lin = ls["ratio"]
        out.append({"target": "CHFE t(3200) / t(100), in alternation", "goal": "<= 40",
                    "measured": lin, "met": lin <= 40})
    for r in nl:
        if r["backend"] == "chfe" and r["N"] == 3200:
            out.append({"target": "CHFE Newton step / bare factorization+solve at N = 3200",
                        "goal": "<= 3", "measured": r["step_over_bare"],
                        "met": r["step_over_bare"] <= 3})
    out.append({"target": "two_link build time, empty compile cache [s]", "goal": "< 1",
                "measured": bt["build_cold_s"], "met": bt["build_cold_s"] < 1})
    out.append({"target": "second solve in the same process rebuilds nothing",
                "goal": "build 0 s", "measured": bt["build_second_solve_s"],
                "met": bt["second_solve_reused"] and bt["build_second_solve_s"] == 0})
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    write_text(path, buf.getvalue())


def _figures(out: Path, wp, sn) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cases = sorted({(r["problem"], r["T"]) for r in wp})
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4), squeeze=False)
    for ax, (name, T) in zip(axes[0], cases):
        for backend in dict.fromkeys(r["backend"] for r in wp):
            pts = [(r["solve_time_s"], r["pi_rel_error"]) for r in wp
                   if r["problem"] == name and r["T"] == T and r["backend"] == backend
                   and r["pi_rel_error"] is not None]
            if pts:
                x, y = zip(*pts)
                ax.loglog(x, np.maximum(y, 1e-16), "o-", label=backend)
        ax.set_title(f"{name}, T = {T:g} s")
        ax.set_xlabel("solve time [s]")
        ax.set_ylabel("relative PI error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "work_precision.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    for backend in ("chfe", "qhfe"):
        pts = [(r["N"], r["solve_time_s"], r["time_per_iteration_s"]) for r in sn
               if r["backend"] == backend]
        if pts:
            N, t, ti = map(np.array, zip(*pts))
            ax.loglog(N, t, "o-", label=f"{backend} total (slope {fit_slope(N, t):.2f})")
            ax.loglog(N, ti, "s--", label=f"{backend} per iteration (slope {fit_slope(N, ti):.2f})")
    ax.set_xlabel("N (elements)")
    ax.set_ylabel("time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "scaling_nodes.png", dpi=110)
    plt.close(fig)


def run(out: Path, quick: bool = False, repeats: int | None = None, log=print) -> dict:
    repeats = repeats or (1 if quick else 5)
    out = Path(out)
    t0 = time.perf_counter()
    log("build times ...")
    bt = build_times()
    log("work-precision ...")
    wp = work_precision(quick, repeats)
    log("scaling in nodes ...")
    sn = scaling_nodes(quick, repeats)
    log("Newton step against bare factorization ...")
    nl = newton_limit(quick, repeats)
    log("head to head at PI error <= 1e-6 ...")
    hh = head_to_head(wp, quick)
    log("linear scaling, N = 100 against 3200 in alternation ...")
    ls = linear_scaling(quick)
    log("scaling in DOF ...")
    sd = scaling_dof(quick, repeats)
    _write_csv(out / "work_precision.csv", wp)
    _write_csv(out / "scaling_nodes.csv", sn)
    _write_csv(out / "newton_limit.csv", nl)
    _write_csv(out / "scaling_dof.csv", sd)
    _write_csv(out / "head_to_head.csv", hh)
    _figures(out, wp, sn)
    slopes = {b: fit_slope([r["N"] for r in sn if r["backend"] == b],
                           [r["solve_time_s"] for r in sn if r["backend"] == b])
              for b in ("chfe", "qhfe")}
    speedups = {b: {f"{tol:g}": _speedup(wp, b, tol) for tol in (1e-6, 1e-8, 1e-10)}
                for b in ("chfe", "qhfe")}
    summary = {"quick": quick, "repeats": repeats, "build": bt, "node_slopes": slopes,
               "head_to_head": hh, "speedup_over_collocation": speedups,
               "linear_scaling": ls, "targets": targets(nl, bt, hh, ls),
               "wall_time_s": time.perf_counter() - t0,
               "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", "Measured by `ocp-toolbox bench" + (" --quick" if quick else "")
               + f"` ({repeats} repeats, median; {summary['machine']['cpus']} CPUs):\n\n```\n"
               + format_summary(summary) + "\n```\n")
    return summary


def format_summary(summary: dict) -> str:
    lines = ["target                                                         goal      measured   met"]
    for t in summary["targets"]:
        m = t["measured"]
        ms = "n/a" if m is None else (f"{m:.3g}" if isinstance(m, float) else str(m))
        met = {True: "yes", False: "NO", None: "n/a"}[t["met"]]
        lines.append(f"{t['target']:<62} {t['goal']:<9} {ms:<10} {met}")
    lines.append("log-log slope of total solve time in N: " +
                 ", ".join(f"{b} {s:.2f}" for b, s in summary["node_slopes"].items()))
    for r in summary.get("head_to_head", []):
        err = "n/a" if r["pi_rel_error"] is None else f"{r['pi_rel_error']:.2g}"
        lines.append(f"head to head: {r['backend']} N = {r['nodes']} {r['options']}".rstrip()
                     + f", {r['iterations']} iterations, PI error {err}: median {r['median_solve_time_s'] * 1e3:.3g} ms"
                     f" (quartiles {r['q1_solve_time_s'] * 1e3:.3g}-{r['q3_solve_time_s'] * 1e3:.3g} ms,"
                     f" {r['solves']} solves)")
    for b, sp in summary.get("speedup_over_collocation", {}).items():
        lines.append(f"{b}: collocation time / {b} time to PI error " + ", ".join(
            f"{tol}: {'n/a' if v is None else f'{v:.3g}'}" for tol, v in sp.items())
            + " (two_link, T = 1, work-precision ladders)")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ocp_toolbox.bench", description=__doc__.split("\n")[0])
    add_arguments(p)
    return run_args(p.parse_args(argv))


def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true", help="small meshes, one repeat (smoke test)")
    p.add_argument("--out", default="results/bench", help="output directory")
    p.add_argument("--repeats", type=int, help="timing repeats (median); default 5, quick 1")


def run_args(args) -> int:
    summary = run(Path(args.out), quick=args.quick, repeats=args.repeats,
                  log=lambda m: print(m, file=sys.stderr))
    print(format_summary(summary))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
