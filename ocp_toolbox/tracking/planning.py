"""Planning a motion to track: the optimal control from two starts, the better one kept.

For long horizons the optimality conditions (10) have several extremals and neither start is
safe alone: on the 2-link arm, continuation from T = 1 s to T = 3 s with qT = (1.1, 1.2) ends on
an extremal with PI 17.309 while the cold start finds the minimum 16.863
(``results/experiments/table3.csv`` lists both). The better of the two
(:func:`ocp_toolbox.extremals.pick`) is an upper bound of the minimum, not a proof of it.
"""
from __future__ import annotations

import math

from ..continuation import continue_in_T
from ..extremals import pick


def plan_by_continuation(problem, backend: str | None = None, nodes: int | None = None,
                         T_start: float | None = None, step: float | None = None, **options):
    """Solve ``problem``, marching the horizon from ``T_start`` to T in steps of at most
    ``step`` (:func:`ocp_toolbox.continuation.continue_in_T`, no step halving), each solve
    started from the previous solution (time-rescaled); small steps follow one branch of the
    extremals. Damped Newton steps (``damping = "armijo"``) are used for the backends that have
    the option.

    Returns the last Solution; if a step fails, that failed Solution, with
    ``info["continuation_failed_at"]`` set; on success ``info["continuation"]`` =
    ``{"T_start", "steps"}``.
    """
    from ..api import resolve, solve
    T = problem.T
    if T_start is None or step is None or T <= T_start + 1e-12:
        return solve(problem, backend=backend, nodes=nodes, **options)
    cls, _, _ = resolve(problem, backend, nodes, **options)
    if "damping" in cls.option_map() and "damping" not in options:
        options = dict(options, damping="armijo")

    def solve_at(Ti, previous):
        return solve(problem.with_horizon(float(Ti)), backend=backend, nodes=nodes,
                     start=previous, **options)
    first = solve_at(T_start, None)
    if not first.converged:
        first.info["continuation_failed_at"] = float(T_start)
        return first
    # steps of (T - T_start) / k <= step: the same horizons whatever the rounding of T / step
    k = int(math.ceil((T - T_start) / step - 1e-9))
    run = continue_in_T(solve_at, first, T, max_step=(T - T_start) / k)
    sol = run.solution
    if not run.converged:
        sol.info["continuation_failed_at"] = float(run.failed_at)
        return sol
    sol.info["continuation"] = {"T_start": float(T_start), "steps": run.substeps + 1}
    return sol


def plan_best_of(problem, backend: str | None = None, nodes: int | None = None,
                 T_start: float | None = None, step: float | None = None, **options):
    """Solve from the backend's own start ("cold") and, when ``T_start``/``step`` are given,
    by continuation in T (:func:`plan_by_continuation`); return the solution that
    :func:`ocp_toolbox.extremals.pick` keeps (the first on the lowest extremal found) and the
    list of all candidates ``[(start, Solution), ...]``. See the module docstring.
    """
    from ..api import solve
    cands = [("cold", solve(problem, backend=backend, nodes=nodes, **options))]
    if T_start is not None and step is not None and problem.T > T_start + 1e-12:
        cands.append(("continuation", plan_by_continuation(problem, backend, nodes, T_start,
                                                           step, **options)))
    best = pick([c for _, c in cands])
    return cands[best if best is not None else -1][1], cands


def candidates_row(best, cands) -> dict:
    """Which start gave the plan, and the PI each start reached (None: not converged)."""
    out = {"plan_start": next(name for name, c in cands if c is best)}
    for name, c in cands:
        out[f"pi_{name}"] = c.pi if c.converged else None
    return out
