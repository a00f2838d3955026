"""Scaling in N of the Hermite backends, and one Newton step against the bare factorization
and solve of its matrix (breakdowns of the end-to-end figures)."""
from __future__ import annotations

import time

import numpy as np

from .common import problem, timed
from .methods import BY_LABEL

NODES = (50, 100, 200, 400, 800, 1600, 3200, 6400)
QUICK_NODES = (50, 100, 200)


def scaling_nodes(quick: bool, repeats: int) -> list[dict]:
    """CHFE and QHFE on two_link, T = 1, at N = 50…6400: the median wall time of the public
    call (``ot.solve(...).pi``), the backend's solve time and the time per Newton iteration."""
    two = problem("two_link", 1.0)
    rows = []
    for backend in ("chfe", "qhfe"):
        for N in QUICK_NODES if quick else NODES:
            call = BY_LABEL[backend].caller(two, N, {})
            outs = [timed(call) for _ in range(repeats)]
            t = float(np.median([o.solve_time_s for o in outs]))
            last = outs[-1]
            rows.append({"backend": backend, "N": N, "converged": last.converged,
                         "iterations": last.iterations,
                         "wall_s": float(np.median([o.wall_s for o in outs])),
                         "solve_time_s": t,
                         # iterations + the start's linear solve
                         "time_per_iteration_s": t / (last.iterations + 1)})
    return rows


def _median_time(fn, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _step_parts(tr, two, sol, reps: int) -> dict:
    """The step, its evaluation and assembly, and the banded and sparse factorization + solve
    of its matrix, each timed alone, in alternation: one of each per round, ``reps`` rounds,
    medians (so that a slow phase of the machine hits the step and its parts alike)."""
    import scipy.linalg.lapack as lapack
    import scipy.sparse.linalg as spla
    st = tr.st
    fields = [sol.nodal[k] for k in ("q", "dq", "ddq") if k in sol.nodal] + \
             [sol.nodal[k] for k in ("u", "du", "ddu") if k in sol.nodal]
    X = np.stack(fields).transpose(2, 0, 1)
    with tr.workspace(two.T) as ws:
        xs = ws.scaled(X)
        point = ws.evaluate(xs, jacobian=True)
        r, jnz = point.F.copy(), ws.jnz.copy()
        ab = np.array(ws.assemble(jnz).reshape((st.ldab, st.n_free), order="F"), order="F")
        A = ws.csc_matrix(jnz)
        parts = {"newton_step_s": lambda: ws.newton_step(xs),
                 "evaluation_s": lambda: ws.evaluate(xs, jacobian=True),
                 "assembly_s": lambda: ws.assemble(jnz),                 # as the step does
                 "factor_solve_banded_s": lambda: lapack.dgbsv(
                     st.kl, st.ku, np.array(ab, order="F"), r, overwrite_ab=1),
                 "factor_solve_splu_s": lambda: spla.splu(A).solve(r)}
        times = {k: [] for k in parts}
        for _ in range(reps):
            for k, fn in parts.items():
                times[k].append(_median_time(fn, 1))
    return {k: float(np.median(v)) for k, v in times.items()}


def newton_limit(quick: bool, repeats: int) -> list[dict]:
    """At each N, one full Newton step (evaluation, assembly, factorization, solve, update)
    beside the factorization and solve of the same matrix alone, banded (LAPACK dgbsv) and
    sparse (SuperLU)."""
    from ..api import transcribe
    two = problem("two_link", 1.0)
    rows = []
    for backend in ("chfe", "qhfe"):
        for N in (100, 200) if quick else (25, 100, 400, 1600, 3200, 6400):
            reps = max(3, repeats) if N > 100 else max(101, repeats)   # small steps are noisy
            BY_LABEL[backend].caller(two, N, {})                       # compiled code in use
            tr = transcribe(two, backend, N)
            sol = tr.solve(two)
            parts = _step_parts(tr, two, sol, reps)
            bare = min(parts["factor_solve_banded_s"], parts["factor_solve_splu_s"])
            rows.append({"backend": backend, "N": N, "unknowns": tr.st.n_free,
                         "bandwidth": f"{tr.st.kl}+{tr.st.ku}", **parts,
                         "step_over_bare": parts["newton_step_s"] / bare,
                         "jit": tr.jit_status})
    return rows
