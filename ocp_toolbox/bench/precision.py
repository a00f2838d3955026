"""Work-precision: time against PI error, at fixed resolutions (the ladders of every method,
peers and the baseline included) and at requested tolerances (``pi_tol``, every backend that
has a PI error estimate)."""
from __future__ import annotations

import numpy as np

from .common import options_text, problem, reference_pi, rel_error, timed
from .methods import METHODS, TOOLBOX

#: (problem, T) of the ladders; ``--quick`` runs the first only
CASES = (("two_link", 1.0), ("one_link", 1.0), ("two_link", 5.0))
#: the requested tolerances of the pi_tol work-precision rows
PI_TOLS = (1e-4, 1e-6, 1e-8, 1e-10)
QUICK_PI_TOLS = (1e-6,)


def _rung_row(method, p, T, rung, repeats: int, ref: float) -> dict:
    """One rung: the median wall time of ``repeats`` timed calls after the warm-up."""
    nodes, opts = method.settings(T, rung)
    row = {"problem": p.name, "T": T, "method": method.label, "kind": method.kind,
           "backend": method.backend or "", "nodes": nodes,
           "options": options_text({k: v for k, v in opts.items()
                                    if k not in method.options})}
    try:
        call = method.caller(p, nodes, opts)
        outs = [timed(call) for _ in range(repeats)]
    except Exception as exc:          # a failure is a result: recorded, the ladder goes on
        return dict(row, converged=False, status=f"error: {type(exc).__name__}: {exc}")
    last = outs[-1]
    return dict(row, converged=last.converged, status=last.status, pi=last.pi, pi_ref=ref,
                pi_rel_error=rel_error(last.pi, ref) if last.converged else None,
                iterations=last.iterations,
                wall_s=float(np.median([o.wall_s for o in outs])),
                solve_time_s=(float(np.median([o.solve_time_s for o in outs]))
                              if last.solve_time_s is not None else None))


def ladders(quick: bool, repeats: int, log=print, methods=METHODS) -> list[dict]:
    """Every method's ladder on every case: one row per rung (``work_precision.csv``).

    ``wall_s`` is the median wall time of the public call (``ot.solve(...).pi``; the baseline's
    ``solve``), ``solve_time_s`` the backend's own solve time (a breakdown); the PI error is
    relative to ``results/references.csv``. A method that cannot run (a peer whose extra is
    not installed) gives one row with its reason."""
    rows = []
    for name, T in CASES[:1] if quick else CASES:
        p, ref = problem(name, T), reference_pi(name, T)
        for method in methods:
            skip = method.skip_reason()
            if skip:
                log(f"  {method.label}: {skip}")
                rows.append({"problem": name, "T": T, "method": method.label,
                             "kind": method.kind, "backend": method.backend or "",
                             "converged": False, "status": skip})
                continue
            for rung in method.rungs(quick):
                rows.append(_rung_row(method, p, T, rung, repeats, ref))
    return rows


#: ladder timings within this fraction of the fastest are not told apart: the block timings of
#: neighbouring rungs can come out in reverse order (the bench at 7d1f320 timed CHFE N = 40
#: below N = 25 on its ladder, and N = 40 was the slower one in alternation)
TIMING_NOISE = 0.25


def fastest(wp: list[dict], label: str, problem_name: str = "two_link", T: float = 1.0,
            tol: float = 1e-6) -> dict | None:
    """The ladder row of ``label`` that reaches a PI error <= ``tol`` in the least wall time:
    of the rows within :data:`TIMING_NOISE` of the least, the one with the fewest nodes (then
    the least time), so that noise does not pick a finer setting that costs more."""
    ok = [r for r in wp if r["method"] == label and r["problem"] == problem_name
          and r["T"] == T and r.get("pi_rel_error") is not None and r["pi_rel_error"] <= tol]
    if not ok:
        return None
    least = min(r["wall_s"] for r in ok)
    near = [r for r in ok if r["wall_s"] <= (1.0 + TIMING_NOISE) * least]
    return min(near, key=lambda r: (r["nodes"], r["wall_s"]))


def speedups(wp: list[dict], tols=(1e-6, 1e-8, 1e-10)) -> dict:
    """Per HFE backend: collocation's least wall time to each PI error over its own (two_link,
    T = 1, on the ladders)."""
    out = {}
    for label in ("chfe", "qhfe"):
        out[label] = {}
        for tol in tols:
            a, b = fastest(wp, label, tol=tol), fastest(wp, "collocation", tol=tol)
            out[label][f"{tol:g}"] = b["wall_s"] / a["wall_s"] if (a and b) else None
    return out


def tolerances(quick: bool, repeats: int) -> list[dict]:
    """``pi_tol`` solves of every toolbox backend (:func:`ocp_toolbox.backends.accuracy.
    work_precision`): wall time against the requested and the achieved tolerance
    (``work_precision_tol.csv``). The peers' ladders (``work_precision.csv``) are their
    work-precision curves: scipy-bvp has no PI error estimate, and a rockit pi_tol solve
    builds a new transcription per level (its NLP is built for one N), a cost of that
    wrapping, not of a method."""
    from .tolerance import work_precision
    rows = []
    for name, T in CASES[:1] if quick else CASES:
        p, ref = problem(name, T), reference_pi(name, T)
        for method in TOOLBOX:
            for tol in QUICK_PI_TOLS if quick else PI_TOLS:
                try:
                    rows += work_precision(p, [method.backend], [tol], ref, repeats=repeats)
                except Exception as exc:       # recorded, the sweep goes on
                    rows.append({"problem": name, "T": T, "backend": method.backend,
                                 "pi_tol": tol, "converged": False,
                                 "message": f"error: {type(exc).__name__}: {exc}"})
    for r in rows:
        r["met"] = r.get("achieved") is not None and r["achieved"] <= r["pi_tol"]
    return rows
