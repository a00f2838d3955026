"""Natural-parameter continuation in the horizon T: the one implementation of the toolbox.

A solution at T₀ is carried to a target T by solving at intermediate horizons, each solve
started from the previous converged solution time-rescaled (``Solution.rescaled_jet``, what
``solve(..., start=sol)`` does). For long horizons the optimality conditions have several
extremals; small steps follow one branch of them (the minimal one, when started on it), where a
cold start at the target may land on another.

Step control (:func:`continue_in_T`): the step starts at ``max_step`` (default: the whole way)
and is halved after a failure until it would fall below ``min_step`` (default ``max_step``: no
halving); after a success it doubles, but never beyond half the last step that failed
(retrying a step size that just failed wastes a full solve). The continuation stops at the
first failure it cannot halve away.

Used by the studies' ``continuation`` start (:mod:`ocp_toolbox.studies.worker`) and by the
tracking planner (:func:`ocp_toolbox.tracking.plan_by_continuation`).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .solution import Solution


@dataclass
class Continued:
    """What :func:`continue_in_T` did.

    Attributes
    ----------
    solution : Solution
        At the target when ``converged``; else the failed solve at ``failed_at``.
    substeps : int
        Intermediate horizons solved (the target not counted).
    reached_T : float
        The last horizon that converged (the target when ``converged``).
    failed_at : float or None
        The horizon whose solve failed last.
    stalled : str
        Why it stopped, as a message prefix ("" on success, or when no step was halved and
        none taken).
    """

    solution: Solution
    substeps: int
    reached_T: float
    failed_at: float | None = None
    stalled: str = ""

    @property
    def converged(self) -> bool:
        return self.solution.converged


def continue_in_T(solve_at: Callable[[float, Solution], Solution], start: Solution,
                  target: float, max_step: float | None = None,
                  min_step: float | None = None) -> Continued:
    """Carry the converged solution ``start`` (at ``start.T``) to the horizon ``target``.

    ``solve_at(T, previous)`` solves at horizon T started from ``previous``. See the module
    docstring for the step control. Returns a :class:`Continued`.
    """
    T_cur, cur = start.T, start
    max_step = max_step or abs(target - T_cur)
    floor = min_step or max_step
    step, substeps, cap = max_step, 0, max_step
    direction = 1.0 if target > T_cur else -1.0
    while True:
        last = abs(target - T_cur) <= step * (1 + 1e-9)
        T_try = target if last else round(T_cur + direction * step, 12)
        sol = solve_at(T_try, cur)
        if sol.converged:
            if last:
                return Continued(sol, substeps, target)
            cur, T_cur = sol, T_try
            substeps += 1
            step = min(cap, 2 * step)
            continue
        step /= 2
        cap = step
        if step < floor * (1 - 1e-9):
            stalled = (f"continuation from T = {start.T:g} s stalled at T = {T_try:.6g} s "
                       f"(last converged T = {T_cur:.6g} s, step {2 * step:.3g} s, min_step "
                       f"{floor:g} s): ") if (min_step or substeps) else ""
            return Continued(sol, substeps, T_cur, T_try, stalled)
