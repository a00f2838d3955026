"""Measurements of ``pi_tol`` for the benchmarks (issue 13): what a pi_tol solve costs against
the smallest fixed resolution that meets the same tolerance, and the work-precision rows.

They solve through the public :func:`ocp_toolbox.solve`, as a user does; the method of the
estimates and of the refinement is in :mod:`ocp_toolbox.backends.accuracy`.
"""
from __future__ import annotations

import time

import numpy as np

from ..api import solve
from ..backends import backend_class
from ..backends.accuracy import resolution_key
from ..problem import Problem
from ..solution import Solution


def smallest_uniform(problem: Problem, backend: str, pi_tol: float, reference_pi: float,
                     limit: int | None = None, **options) -> int | None:
    """The smallest resolution R (nodes, or indirect shooting's steps), on a grid of ratio
    about 1.05 from R = 1, whose fixed-resolution solve meets pi_tol against ``reference_pi``;
    None if none up to ``limit`` (default: the backend's ``max_resolution``)."""
    cls = backend_class(backend)
    key = resolution_key(cls)
    R, limit = 1, limit or cls.max_resolution
    while R <= limit:
        sol = solve(problem, backend=backend, **{key: R}, **options)
        if sol.converged and abs(sol.pi - reference_pi) <= pi_tol * abs(reference_pi):
            return R
        R = max(R + 1, int(R * 1.05))
    return None


def _timed(run, repeats: int) -> tuple[float, Solution]:
    times, sol = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = run()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), sol


def pi_tol_cost(problem: Problem, backend: str, pi_tol: float, reference_pi: float,
                repeats: int = 5, **options) -> dict:
    """The cost target of issue 13: the median wall time of a pi_tol solve against that of a
    fixed solve (from the backend's own start) at the smallest uniform resolution that meets
    the same tolerance (:func:`smallest_uniform`), each after one untimed run (transcriptions
    built), timed ``repeats`` times in alternation."""
    key = resolution_key(backend_class(backend))
    R = smallest_uniform(problem, backend, pi_tol, reference_pi, **options)
    adaptive = lambda: solve(problem, backend=backend, pi_tol=pi_tol, **options)   # noqa: E731
    uniform = (lambda: solve(problem, backend=backend, **{key: R}, **options))      # noqa: E731
    adaptive()
    t_pi, t_uni, sol = [], [], None
    for _ in range(repeats):
        a, sol = _timed(adaptive, 1)
        t_pi.append(a)
        if R is not None:
            t_uni.append(_timed(uniform, 1)[0])
    rec = sol.info.get("pi_tol", {})
    out = {"problem": problem.name, "T": problem.T, "backend": backend, "pi_tol": pi_tol,
           "converged": sol.converged, "resolution_key": key,
           "levels": [lv["resolution"] for lv in rec.get("levels", [])],
           "achieved": (abs(sol.pi - reference_pi) / abs(reference_pi) if sol.converged
                        else None),
           "estimate": sol.pi_error_estimate, "time_pi_tol_s": float(np.median(t_pi)),
           "smallest_uniform": R, "time_uniform_s": float(np.median(t_uni)) if t_uni else None}
    out["ratio"] = (out["time_pi_tol_s"] / out["time_uniform_s"] if out["time_uniform_s"]
                    else None)
    return out


def work_precision(problem: Problem, backends, tolerances, reference_pi: float,
                   repeats: int = 3, **options) -> list[dict]:
    """Per backend and requested pi_tol: the median wall time of the pi_tol solve (after one
    untimed run), the achieved relative error against ``reference_pi``, the estimate and the
    resolution reached; one dict per (backend, pi_tol), for the work-precision benchmark."""
    rows = []
    for backend in backends:
        key = resolution_key(backend_class(backend))
        for tol in tolerances:
            run = lambda: solve(problem, backend=backend, pi_tol=tol, **options)  # noqa: E731
            run()
            seconds, sol = _timed(run, repeats)
            rows.append({"problem": problem.name, "T": problem.T, "backend": backend,
                         "pi_tol": tol, "converged": sol.converged, "resolution_key": key,
                         "resolution": sol.info.get("pi_tol", {}).get("levels", [{}])[-1]
                         .get("resolution"),
                         "achieved": (abs(sol.pi - reference_pi) / abs(reference_pi)
                                      if sol.converged else None),
                         "estimate": sol.pi_error_estimate, "time_s": seconds,
                         "message": sol.message})
    return rows
