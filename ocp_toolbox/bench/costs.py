"""The cost targets of issues 12 and 13: a globalized cold solve against a warm-started one at
T = 100 s, and a ``pi_tol`` solve against a solve at the smallest uniform resolution that meets
the same tolerance."""
from __future__ import annotations

import numpy as np

from .common import Outcome, alternate, problem, reference_pi, wait_compiled
from .methods import TOOLBOX

#: issue 12: (backend, N) at T = 100 s on two_link (N = 40 T for CHFE, 20 T for QHFE)
GLOBALIZATION_CASES = (("chfe", 4000), ("qhfe", 2000))
GLOBALIZATION_T = 100.0
#: --quick: the same at T = 10 s (not the target's conditions)
QUICK_GLOBALIZATION_T = 10.0
#: issue 13: the tolerances of the pi_tol cost
PI_TOL_COST_TOLS = (1e-6, 1e-8)


def _call(p, backend: str, nodes: int, **kw):
    from ..api import solve

    def call():
        sol = solve(p, backend=backend, nodes=nodes, **kw)
        events = sol.info.get("globalization", {}).get("events", [])
        return Outcome(sol.converged, sol.pi, sol.niter, sol.status_name, sol.solve_time_s,
                       descended=any(e["event"] == "descent" for e in events))
    return call


def globalization_cost(quick: bool, repeats: int | None = None) -> list[dict]:
    """Per (backend, N) of :data:`GLOBALIZATION_CASES` on two_link at T = 100 s: the public
    call (``ot.solve(...).pi``) with no start (``globalization = "auto"``, the default)
    against the same call started from the converged solution of the first, in alternation
    (3 pairs; quick: T = 10 s, N / 10, 1 pair) after an untimed cold solve that builds
    everything and gives the start. Context: the warm start with ``globalization =
    "none"`` (the paper's single Newton iteration), timed in the same rounds."""
    from ..api import solve
    T = QUICK_GLOBALIZATION_T if quick else GLOBALIZATION_T
    repeats = repeats or (1 if quick else 3)
    p = problem("two_link", T)
    rows = []
    for backend, N in GLOBALIZATION_CASES:
        N = int(N * T / GLOBALIZATION_T)
        try:
            start = solve(p, backend=backend, nodes=N)
            wait_compiled(p, backend, N, {})
            calls = {"auto": _call(p, backend, N),
                     "warm": _call(p, backend, N, start=start),
                     "warm none": _call(p, backend, N, start=start, globalization="none")}
            outs = alternate(calls, list(calls), repeats)
        except Exception as exc:       # a failure is a result: recorded
            rows.append({"backend": backend, "N": N, "T": T,
                         "status": f"error: {type(exc).__name__}: {exc}"})
            continue
        med = {k: float(np.median([o.wall_s for o in v])) for k, v in outs.items()}
        rows.append({"backend": backend, "N": N, "T": T, "pairs": repeats,
                     "status": outs["auto"][-1].status,
                     "converged": all(o.converged for v in outs.values() for o in v),
                     "iterations_auto": outs["auto"][-1].iterations,
                     "iterations_warm": outs["warm"][-1].iterations,
                     # a warm solve that ran auto's descent is no warm solve (target invalid)
                     "warm_ran_chain": any(o.descended for o in outs["warm"]),
                     "pi_auto": outs["auto"][-1].pi, "pi_warm": outs["warm"][-1].pi,
                     "median_wall_auto_s": med["auto"], "median_wall_warm_s": med["warm"],
                     "median_wall_warm_none_s": med["warm none"],
                     "ratio": med["auto"] / med["warm"],
                     "ratio_to_warm_none": med["auto"] / med["warm none"],
                     "message_auto": start.message})
    return rows


def pi_tol_costs(quick: bool, repeats: int | None = None) -> list[dict]:
    """Per toolbox backend and pi_tol of :data:`PI_TOL_COST_TOLS`, two_link at T = 1 s:
    :func:`ocp_toolbox.bench.tolerance.pi_tol_cost` (the pi_tol solve against a solve at
    the smallest uniform resolution meeting the same tolerance against
    ``results/references.csv``, medians of 15 in alternation; quick 1: 5 were too few for
    the direct backends' solves of a few milliseconds, whose ratio crossed the goal from one
    run to the next). Not the peers: scipy-bvp has no PI error estimate, and rockit builds a
    new transcription per level (:func:`ocp_toolbox.bench.precision.tolerances`)."""
    from .tolerance import pi_tol_cost
    repeats = repeats or (1 if quick else 15)
    p, ref = problem("two_link", 1.0), reference_pi("two_link", 1.0)
    rows = []
    for method in TOOLBOX:
        for tol in PI_TOL_COST_TOLS:
            try:
                row = pi_tol_cost(p, method.backend, tol, ref, repeats=repeats)
            except Exception as exc:   # recorded: a measurement blocked by another module
                row = {"problem": p.name, "T": p.T, "backend": method.backend, "pi_tol": tol,
                       "error": f"{type(exc).__name__}: {exc}"}
            row["levels"] = " ".join(str(v) for v in row.get("levels", []))
            rows.append(row)
    return rows
