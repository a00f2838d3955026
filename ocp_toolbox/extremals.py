"""Which converged solutions are minima: the one extremal rule of the toolbox.

For long horizons the optimality conditions (10) have several extremals, and a backend can
converge to one that is not the minimum (an arm taking another number of swings). Every place
that compares converged solutions of one problem — the study tables (``extremal`` and
``pi_excess`` of ``cases.csv``), ``ocp-toolbox compare`` and the choice of a plan among starts in
:mod:`ocp_toolbox.tracking` — uses this rule, with one tolerance (``compare`` widens it by the
PI error estimates of the rows it compares: :func:`flag`).

Two pieces of evidence, kept apart:

* ``minimality`` of a Solution (``"local-minimum"``, ``"not-a-minimum"`` or ``"unknown"``), a
  test of the solution itself (second-order conditions). A row without it is ``"unknown"``.
* *lowest found*: ``pi_excess`` = PI / (lowest converged PI at the same point) − 1, where a
  point is one (problem, T, q(T)) — a comparison with the other solutions found.

=================  ==================================  ===========
minimality         PI against the lowest found          extremal
=================  ==================================  ===========
not-a-minimum      any                                  ``non-min``
local-minimum      ≤ (1 + rtol) × lowest                ``min``
local-minimum      > (1 + rtol) × lowest                ``local-min``
unknown / absent   ≤ (1 + rtol) × lowest                ``min``
unknown / absent   > (1 + rtol) × lowest                ``non-min``
(not converged)                                         ``""``
=================  ==================================  ===========

``non-min`` is the ★ of the tables; ``local-min`` is a proven local minimum above the lowest PI
found (another local minimum, as IPOPT finds from some starts). The default tolerance
:data:`RTOL` = 1e-3 lies above the discretization differences of the backends at the studies'
resolutions and below the closest distinct extremals seen (0.87 %, two_link at T = 7 s,
``results/pi_vs_T/table.md``); a study may set its own (``extremal_rtol``).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

#: relative PI difference above which two converged solutions are different extremals
RTOL = 1e-3
MINIMALITY = ("local-minimum", "not-a-minimum", "unknown")


def _pi(row) -> float | None:
    pi = row.get("pi") if row.get("converged") else None
    return float(pi) if pi is not None and math.isfinite(pi) else None


def classify(pi: float, lowest: float, minimality: str | None = None,
             rtol: float = RTOL) -> str:
    """The ``extremal`` of a converged PI, given the lowest PI found at its point (table above)."""
    minimality = minimality or "unknown"
    if minimality == "not-a-minimum":
        return "non-min"
    above = (pi / lowest - 1.0 if lowest > 0 else 0.0) > rtol
    if minimality == "local-minimum":
        return "local-min" if above else "min"
    return "non-min" if above else "min"


def flag(rows: Iterable[dict], rtol: float = RTOL,
         point: Callable[[dict], object] = lambda row: None, estimates: bool = False) -> None:
    """Set ``extremal`` and ``pi_excess`` in every row (dicts with ``converged``, ``pi`` and
    optionally ``minimality``), comparing the rows of one ``point(row)``.

    With ``estimates``, a row is above the lowest only by more than ``rtol`` plus the PI error
    estimates of both rows (``pi_error_estimate``; none counts as 0): a PI lower than another
    by less than their estimated errors is no evidence of a lower extremal. ``ocp-toolbox
    compare`` uses it, since its resolutions are the user's (a coarse one can put a PI below
    the others by its discretization error); the studies choose resolutions whose errors lie
    below ``rtol``."""
    rows = list(rows)
    best: dict = {}
    for r in rows:
        pi = _pi(r)
        if pi is not None and (point(r) not in best or pi < _pi(best[point(r)])):
            best[point(r)] = r
    for r in rows:
        pi = _pi(r)
        if pi is None:
            r["pi_excess"], r["extremal"] = None, ""
            continue
        low_row = best[point(r)]
        low = _pi(low_row)
        tol = rtol + (_estimate(r) + _estimate(low_row) if estimates else 0.0)
        r["pi_excess"] = pi / low - 1.0 if low > 0 else 0.0
        r["extremal"] = classify(pi, low, r.get("minimality"), tol)


def _estimate(row) -> float:
    try:
        est = float(row.get("pi_error_estimate"))
    except (TypeError, ValueError):          # none, or an empty CSV field
        return 0.0
    return est if math.isfinite(est) else 0.0


def pick(candidates: Sequence, rtol: float = RTOL) -> int | None:
    """The index of the candidate to keep among solutions of one problem: the first converged
    one that :func:`classify` calls ``min``; else the first ``local-min``; else the first
    converged one not proven ``not-a-minimum``; else the first converged one; None if none
    converged. ``candidates``: Solutions, or rows with ``converged``, ``pi`` (``minimality``)."""
    rows = [dict(c) if isinstance(c, dict) else
            {"converged": c.converged, "pi": c.pi, "minimality": getattr(c, "minimality", None)}
            for c in candidates]
    flag(rows, rtol)

    def rank(r):
        if not r["extremal"]:
            return 4
        if r["extremal"] != "non-min":
            return 0 if r["extremal"] == "min" else 1
        return 3 if r.get("minimality") == "not-a-minimum" else 2
    ranks = [rank(r) for r in rows]
    best = min(ranks, default=4)
    return None if best == 4 else ranks.index(best)
