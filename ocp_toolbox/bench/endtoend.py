"""End-to-end timing of the public call, in alternation: the head-to-head at a PI error of
1e-6 (at a repeated T and in a sweep in T), the share of the Solution and its metrics in a
CHFE call, and CHFE's scaling from N = 100 to 3200."""
from __future__ import annotations

import numpy as np

from ..io import number_or_text
from .common import Outcome, alternate, options_text, problem, quartiles, reference_pi, \
    rel_error
from .methods import BY_LABEL
from .precision import fastest

#: the methods of the head-to-head: each at its fastest ladder setting reaching the PI error
HEAD_TO_HEAD = ("chfe", "collocation", "opti hermite-simpson (baseline)",
                "rockit collocation (peer)", "rockit multiple-shooting (peer)", "scipy-bvp (peer)")
ROCKIT = ("rockit collocation (peer)", "rockit multiple-shooting (peer)")
#: a context row, not part of a target: CHFE with every perturbation step exact
#: (``last_step = "newton"``, the paper's loop as written) at the same N
EXACT_LOOP_LABEL = "chfe last_step=newton"
EXACT_LOOP_OPTIONS = {"last_step": "newton"}
#: a context row of the repeated-T head-to-head: the CHFE call timed right after a CHFE call
#: (as in a user's loop of CHFE solves) instead of right after a collocation call
AFTER_CHFE_LABEL = "chfe right after chfe"
#: the sweep: T = SWEEP_T0 + SWEEP_DT k in round k
#: (a step of 0.001 changes every per-T quantity, as a larger one would, while the settings
#: chosen at T = 1 keep their PI error below 1e-6: at T = 1.4, CHFE at N = 25 and collocation
#: at N = 10 are at 1.3e-6 and 2.3e-6, measured)
SWEEP_T0, SWEEP_DT = 1.0, 0.001
#: the accuracy at which the head-to-head compares the methods
TOL = 1e-6


def _order(labels) -> list:
    """One round: each CHFE solve follows a collocation solve (so the CHFE rows see the same
    cache state as in the former benchmark, and collocation is timed twice per round), the
    other methods in between; the context row of a CHFE call right after a CHFE call, if
    timed, follows the first."""
    others = [lb for lb in labels
              if lb not in ("chfe", "collocation", EXACT_LOOP_LABEL, AFTER_CHFE_LABEL)]
    order = ["collocation", "chfe", AFTER_CHFE_LABEL, *others, "collocation", EXACT_LOOP_LABEL]
    return [lb for lb in order if lb in labels]


def _sweep_errors(p0, outcomes: dict, order: list, rounds: int) -> dict:
    """Per label, the largest relative PI error at the first, middle and last T of the sweep,
    against QHFE at 400 elements per second (its error there is below 1e-12)."""
    from ..api import solve
    worst = {label: 0.0 for label in outcomes}
    for k in sorted({0, rounds // 2, rounds - 1}):
        p = p0.with_horizon(SWEEP_T0 + SWEEP_DT * k)
        ref = solve(p, backend="qhfe", nodes=max(200, int(400 * p.T))).pi
        for label, outs in outcomes.items():
            o = outs[k * order.count(label)]             # the first call of round k
            err = rel_error(o.pi, ref) if o.converged else None
            worst[label] = None if err is None or worst[label] is None else max(worst[label],
                                                                                   err)
    return worst


def head_to_head(wp: list[dict], quick: bool, sweep: bool = False,
                 rounds: int | None = None) -> list[dict]:
    """The fastest ladder setting of each method of :data:`HEAD_TO_HEAD` that reaches a PI
    error <= 1e-6 on two_link, T = 1 (plus the CHFE context row at the same N), each timed as
    the public call in alternation, call for call, so that a slow phase of the machine hits
    every method: ``rounds`` rounds (41; quick 3), T = 1 in every round or, with ``sweep``,
    T = 1 + 0.001 k in round k (:data:`SWEEP_DT`; no per-T cache is ever reused). Methods without a setting
    reaching 1e-6, or that cannot run, get a row saying so."""
    rounds = rounds or (3 if quick else 41)
    p0 = problem("two_link", 1.0)
    runs, rows = {}, []
    for label in HEAD_TO_HEAD:
        best = fastest(wp, label, tol=TOL)
        if best is None:
            rows.append({"label": label, "kind": BY_LABEL[label].kind,
                         "status": f"no setting on the ladder reached a PI error <= {TOL:g}"})
            continue
        method = BY_LABEL[label]
        nodes, opts = method.settings(1.0, _rung_of(best))
        runs[label] = (method, nodes, opts)
    if "chfe" in runs:
        m, nodes, opts = runs["chfe"]
        runs[EXACT_LOOP_LABEL] = (m, nodes, {**opts, **EXACT_LOOP_OPTIONS})
        if not sweep:      # in a sweep the second call would find the first's per-T data
            runs[AFTER_CHFE_LABEL] = (m, nodes, opts)
    calls = {label: m.caller(p0, nodes, opts) for label, (m, nodes, opts) in runs.items()}
    args = [p0.with_horizon(SWEEP_T0 + SWEEP_DT * k) for k in range(rounds)] if sweep else None
    order = _order(list(calls))
    outcomes = alternate(calls, order, rounds, args)
    if sweep:
        errors = _sweep_errors(p0, outcomes, order, rounds)
    else:
        ref = reference_pi("two_link", 1.0)
        errors = {lb: rel_error(o[-1].pi, ref) if o[-1].converged else None
                  for lb, o in outcomes.items()}
    for label, (m, nodes, opts) in runs.items():
        outs = outcomes[label]
        rows.append({"label": label, "kind": m.kind, "backend": m.backend or "",
                     "nodes": nodes, "options": options_text(opts),
                     "T": (f"{SWEEP_T0:g} + {SWEEP_DT:g} k, k = 0..{rounds - 1}" if sweep
                           else "1"),
                     "solves": len(outs), "converged": all(o.converged for o in outs),
                     "iterations": outs[-1].iterations, "pi_rel_error": errors[label],
                     **quartiles([o.wall_s for o in outs]),
                     **quartiles([o.solve_time_s for o in outs], "solve_time")})
    return rows


def _rung_of(row: dict) -> dict:
    """The ladder rung (per-second settings) of a two_link, T = 1 ladder row."""
    rung = {"nodes": row["nodes"]}
    for part in (row.get("options") or "").split():
        key, value = part.split("=", 1)
        rung[key] = number_or_text(value)
    return rung


def median_of(rows: list[dict], label: str) -> float | None:
    return next((r.get("median_wall_s") for r in rows if r["label"] == label), None)


def ratios(rows: list[dict]) -> dict:
    """CHFE's median wall time over each other method's, over the best rockit method, and
    over its own right after a CHFE call (how much the call after another method's pays)."""
    chfe = median_of(rows, "chfe")
    out = {}
    for label in HEAD_TO_HEAD[1:] + (EXACT_LOOP_LABEL,):
        other = median_of(rows, label)
        out[label] = (chfe / other if label != EXACT_LOOP_LABEL else other / chfe) \
            if chfe and other else None
    again = median_of(rows, AFTER_CHFE_LABEL)
    out[AFTER_CHFE_LABEL] = chfe / again if chfe and again else None
    rock = [median_of(rows, lb) for lb in ROCKIT if median_of(rows, lb)]
    out["best rockit"] = chfe / min(rock) if chfe and rock else None
    coll, opti = median_of(rows, "collocation"), median_of(rows, HEAD_TO_HEAD[2])
    out["collocation / opti"] = coll / opti if coll and opti else None
    return out


def metrics_share(quick: bool, nodes: int = 25, rounds: int | None = None) -> list[dict]:
    """CHFE at N = ``nodes`` on two_link, the public call with and without reading the PI
    (the metrics are computed on first access), in alternation, at T = 1 and in a T sweep:
    the share of the call outside the backend's solve (the Solution and its metrics:
    1 - solve_time_s / wall, the target's measure) and the metrics' own share (1 - wall
    without / wall with)."""
    from ..api import solve
    rounds = rounds or (5 if quick else 101)
    p0 = problem("two_link", 1.0)

    def read(p=p0):
        sol = solve(p, backend="chfe", nodes=nodes)
        return Outcome(sol.converged, sol.pi, sol.niter, sol.status_name, sol.solve_time_s)

    def unread(p=p0, shift=0.0):
        sol = solve(p.with_horizon(p.T + shift) if shift else p, backend="chfe", nodes=nodes)
        return Outcome(sol.converged, None, sol.niter, sol.status_name, sol.solve_time_s)

    BY_LABEL["chfe"].caller(p0, nodes, {})              # warm-up, compiled code in use
    rows = []
    for sweep in (False, True):
        args = [p0.with_horizon(SWEEP_T0 + SWEEP_DT * k) for k in range(rounds)] \
            if sweep else None
        # in the sweep the call without the PI solves at T + SWEEP_DT / 2, a horizon of its own:
        # at the T of the call before it, it would find that call's per-T data cached
        without = (lambda p: unread(p, SWEEP_DT / 2)) if sweep else unread
        outs = alternate({"with": read, "without": without}, ["with", "without"], rounds, args)
        wall = {k: float(np.median([o.wall_s for o in v])) for k, v in outs.items()}
        solve_s = float(np.median([o.solve_time_s for o in outs["with"]]))
        rows.append({"T": "sweep" if sweep else "repeated", "nodes": nodes, "solves": rounds,
                     "median_wall_with_pi_s": wall["with"],
                     "median_wall_without_pi_s": wall["without"],
                     "median_solve_time_s": solve_s,
                     "share_outside_solve": 1.0 - solve_s / wall["with"],
                     "share_metrics": 1.0 - wall["without"] / wall["with"]})
    return rows


def linear_scaling(quick: bool, small: int = 100, large: int = 3200) -> dict:
    """CHFE end-to-end (``ot.solve(...).pi``) at N = ``small`` and ``large``, in alternation
    (21 pairs; quick: N = 50 and 200, 3 pairs): the ratio of the median wall times, and of the
    backend's solve times (a breakdown)."""
    if quick:
        small, large = 50, 200
    p0 = problem("two_link", 1.0)
    calls = {N: BY_LABEL["chfe"].caller(p0, N, {}) for N in (small, large)}
    outs = alternate(calls, [small, large], 3 if quick else 21)
    wall = {N: float(np.median([o.wall_s for o in outs[N]])) for N in calls}
    solve_s = {N: float(np.median([o.solve_time_s for o in outs[N]])) for N in calls}
    return {"small": small, "large": large, "pairs": len(outs[small]),
            "small_median_wall_s": wall[small], "large_median_wall_s": wall[large],
            "ratio": wall[large] / wall[small],
            "small_median_solve_time_s": solve_s[small],
            "large_median_solve_time_s": solve_s[large],
            "solve_time_ratio": solve_s[large] / solve_s[small]}
