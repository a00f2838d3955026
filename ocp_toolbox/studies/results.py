"""The results table of a study: ``cases.csv``, one row per case.

Columns (in this order; a kind may append its own, e.g. ``err_q`` for ``convergence``):

==================  ================================================================================
problem             the problem's name
backend             registry name
T                   horizon [s]
nodes               the backend's resolution (see ``ocp-toolbox backends``)
start               ``cold``, ``continuation`` or ``warm:BACKEND``
status              ``converged`` or a failure (``max_iterations``, ``singular``, ``diverged``,
                    ``infeasible``, ``failed``; :mod:`ocp_toolbox.solution`), or ``error`` (an
                    exception, message kept), ``skipped`` (its start could not be computed),
                    ``unsupported`` (the backend refuses the problem), ``unavailable`` (the backend
                    is not registered)
converged           true / false
pi, f_m, f_c        eq. (6), (18), (19); empty unless converged
iterations          the backend's iteration count
solve_time_s        wall time of the solve [s]
qT                  q(T) when the study sweeps it (JSON), else empty (the problem file's)
overrides           dotted-key overrides of the problem file (JSON), else empty
extremal            ``min``: converged with a PI within ``extremal_rtol`` of the lowest PI found at
                    this (problem, T, q(T)) by any case of the study; ``non-min``: converged to a
                    clearly higher PI (another extremal); empty when not converged
pi_excess           pi / lowest PI − 1
boundary_error      largest violation of the boundary values (also for non-converged cases)
rms_torque          (∫|u|² dt / T)^½ (Section IV-B)
build_time_s        transcription build time (0 when reused)
substeps            continuation: intermediate horizons solved on the way to this T
reached_T           continuation: the last horizon that converged on the way to this T
continuation_time_s continuation: wall time of all solves on the way to this T [s]
start_from          what the start was (``cold``, ``T=3 (continuation)``, ``collocation``, ...)
role                ``case``; ``reference`` (convergence) or ``warm-source`` (added as a start)
group               the ``[[problem]]`` label
case_id             stable id: a hash of the case's inputs and of its starts' ids
message             the backend's message (why it stopped), or the error
==================  ================================================================================
"""
from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from ..io import write_text

#: status values that are a final outcome (a rerun would give the same)
SOLVER_STATUSES = ("converged", "max_iterations", "singular", "diverged", "infeasible", "failed")
FINAL_STATUSES = SOLVER_STATUSES + ("skipped", "unsupported")

_F, _I, _S, _B, _V = "float", "int", "str", "bool", "vector"
COLUMNS: list[tuple[str, str]] = [
    ("problem", _S), ("backend", _S), ("T", _F), ("nodes", _I), ("start", _S), ("status", _S),
    ("converged", _B), ("pi", _F), ("f_m", _F), ("f_c", _F), ("iterations", _I),
    ("solve_time_s", _F),
    ("qT", _V), ("overrides", _S), ("extremal", _S), ("pi_excess", _F),
    ("boundary_error", _F), ("rms_torque", _F), ("build_time_s", _F), ("substeps", _I),
    ("reached_T", _F), ("continuation_time_s", _F), ("start_from", _S), ("role", _S), ("group", _S), ("case_id", _S),
]
LAST = [("message", _S)]


def columns(extra: list[tuple[str, str]] = ()) -> list[tuple[str, str]]:
    return COLUMNS + list(extra) + LAST


def _fmt(value: Any, typ: str) -> str:
    if value is None:
        return ""
    if typ == _F:
        value = float(value)
        return "" if not math.isfinite(value) else repr(value)
    if typ == _I:
        return str(int(value))
    if typ == _B:
        return "true" if value else "false"
    if typ == _V:
        return json.dumps([float(v) for v in value])
    return str(value)


def _parse(text: str, typ: str) -> Any:
    if text == "":
        return None if typ != _S else ""
    if typ == _F:
        return float(text)
    if typ == _I:
        return int(text)
    if typ == _B:
        return text == "true"
    if typ == _V:
        return tuple(json.loads(text))
    return text


def to_csv(rows: list[dict], extra=()) -> str:
    cols = columns(extra)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c for c, _ in cols])
    for row in rows:
        w.writerow([_fmt(row.get(c), t) for c, t in cols])
    return buf.getvalue()


def write_cases(path: Path | str, rows: list[dict], extra=()) -> None:
    """Write ``cases.csv`` atomically."""
    write_text(path, to_csv(rows, extra))


def read_cases(path: Path | str, extra=()) -> list[dict]:
    """Rows of an existing ``cases.csv`` (typed); [] if there is none or it is unreadable."""
    path = Path(path)
    if not path.is_file():
        return []
    types = dict(columns(extra))
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = []
            for rec in reader:
                rows.append({k: _parse(v or "", types.get(k, _S)) for k, v in rec.items()
                             if k is not None})
            return rows
    except (OSError, ValueError, csv.Error):
        return []


def point_key(row: dict) -> tuple:
    """Rows at one point of the problem space: same problem (and overrides), T and q(T)."""
    qT = row.get("qT")
    return (row["problem"], row.get("overrides") or "", round(float(row["T"]), 9),
            None if qT is None else tuple(round(float(v), 12) for v in qT))


def flag_extremals(rows: list[dict], rtol: float) -> None:
    """Set ``extremal`` and ``pi_excess`` in place (see the module docstring)."""
    best: dict[tuple, float] = defaultdict(lambda: math.inf)
    for r in rows:
        if r.get("converged") and r.get("pi") is not None and math.isfinite(r["pi"]):
            k = point_key(r)
            best[k] = min(best[k], r["pi"])
    for r in rows:
        if r.get("converged") and r.get("pi") is not None and math.isfinite(r["pi"]):
            b = best[point_key(r)]
            excess = r["pi"] / b - 1.0 if b > 0 else 0.0
            r["pi_excess"] = excess
            r["extremal"] = "non-min" if excess > rtol else "min"
        else:
            r["pi_excess"] = None
            r["extremal"] = ""
