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
                    ``unsupported`` (the backend refuses the problem), ``unavailable`` (a known
                    backend whose optional extra is not installed)
converged           true / false
pi, f_m, f_c        eq. (6), (18), (19); empty unless converged
iterations          the backend's iteration count
solve_time_s        wall time of the solve [s]
qT                  q(T) when the study sweeps it (JSON), else empty (the problem file's)
overrides           dotted-key overrides of the problem file (JSON), else empty
extremal            ``min``, ``non-min`` (★) or ``local-min``: the extremal rule of
                    :mod:`ocp_toolbox.extremals` (from ``minimality`` when the row has it, else
                    from the PI against the lowest PI found at this (problem, T, q(T)) by any case
                    of the study, with ``extremal_rtol``); empty when not converged
pi_excess           lowest found: pi / lowest PI at this point − 1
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

Every other key of :meth:`Solution.to_dict() <ocp_toolbox.solution.Solution.to_dict>` (for
example ``minimality`` and ``pi_error_estimate``; not ``globalization``, whose notes are in the
message) is recorded too, in a column of its own before
``message``, without code here: a new key of the Solution appears in the table by itself. Such
columns are typed when read back from their text (empty, true/false, an integer, a number or a
string).

A ``cases.csv`` that cannot be read (not UTF-8, a header without the columns, a cell that does
not parse) is refused with a :class:`~ocp_toolbox.errors.ConfigError` naming the file, the line
and the column: a rerun never silently recomputes and overwrites a table it cannot read.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..extremals import flag
from ..io import number_or_text, write_text

#: status values that are a final outcome (a rerun would give the same)
SOLVER_STATUSES = ("converged", "max_iterations", "singular", "diverged", "infeasible", "failed")
FINAL_STATUSES = SOLVER_STATUSES + ("skipped", "unsupported")

_F, _I, _S, _B, _V, _AUTO = "float", "int", "str", "bool", "vector", "auto"
COLUMNS: list[tuple[str, str]] = [
    ("problem", _S), ("backend", _S), ("T", _F), ("nodes", _I), ("start", _S), ("status", _S),
    ("converged", _B), ("pi", _F), ("f_m", _F), ("f_c", _F), ("iterations", _I),
    ("solve_time_s", _F),
    ("qT", _V), ("overrides", _S), ("extremal", _S), ("pi_excess", _F),
    ("boundary_error", _F), ("rms_torque", _F), ("build_time_s", _F), ("substeps", _I),
    ("reached_T", _F), ("continuation_time_s", _F), ("start_from", _S), ("role", _S),
    ("group", _S), ("case_id", _S),
]
LAST = [("message", _S)]

#: keys of Solution.to_dict() that are not columns of their own: the status code is ``status``,
#: and the globalization's record is in ``message`` as its notes (its events carry wall times,
#: which would make every rerun's table differ)
_NOT_RECORDED = ("status_code", "globalization")


def solution_columns(sol) -> dict:
    """The columns of a row that describe a Solution: every key of ``sol.to_dict()`` (its
    ``status`` is the status name; ``status_code`` is not kept) plus ``rms_torque``."""
    d = {k: v for k, v in sol.to_dict().items() if k not in _NOT_RECORDED + ("backend",)}
    d["rms_torque"] = (_num(sol.metrics.get("rms_torque")) if sol.converged else None)
    return d


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def columns(extra: list[tuple[str, str]] = (), rows: list[dict] = ()) -> list[tuple[str, str]]:
    """The columns of ``cases.csv``: the common ones, a kind's ``extra``, then any other key
    the rows carry (new Solution keys, typed "auto"), then ``message``."""
    cols = COLUMNS + list(extra)
    known = {c for c, _ in cols} | {c for c, _ in LAST}
    more = sorted({k for r in rows for k in r if k not in known})
    return cols + [(k, _AUTO) for k in more] + LAST


def _fmt(value: Any, typ: str) -> str:
    if value is None:
        return ""
    if typ == _AUTO:
        typ = (_B if isinstance(value, bool) else _I if isinstance(value, int) else
               _F if isinstance(value, float) else _S)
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
    if typ == _AUTO:
        if text in ("true", "false"):
            return text == "true"
        return number_or_text(text)
    return text


def to_csv(rows: list[dict], extra=()) -> str:
    cols = columns(extra, rows)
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
    """Rows of an existing ``cases.csv`` (typed); [] if there is none. A file that cannot be
    read is refused (ConfigError naming the file, the line and the column)."""
    from ..config import read_text
    path = Path(path)
    if not path.exists():
        return []
    text = read_text(path, "results table")
    types = dict(columns(extra))
    reader = csv.DictReader(io.StringIO(text, newline=""))
    src = str(path)
    fix = "; repair or delete that row (its case is then recomputed), or rerun with --fresh"
    if reader.fieldnames is None or not {"case_id", "status"} <= set(reader.fieldnames):
        raise ConfigError("not a results table of ocp-toolbox study (no case_id, status "
                          f"columns){fix}", src, "header")
    rows = []
    try:
        for rec in reader:
            line = reader.line_num
            if None in rec or any(v is None for v in rec.values()):
                raise ConfigError(f"expected {len(reader.fieldnames)} cells{fix}", src,
                                  f"line {line}")
            row = {}
            for k, v in rec.items():
                try:
                    row[k] = _parse(v, types.get(k, _AUTO))
                except (ValueError, TypeError) as exc:
                    raise ConfigError(f"cannot read the {k} cell {v!r} ({exc}){fix}", src,
                                      f"line {line}") from None
            rows.append(row)
    except csv.Error as exc:
        raise ConfigError(f"not readable as CSV: {exc}{fix}", src, f"line {reader.line_num}")
    return rows


def point_key(row: dict) -> tuple:
    """Rows at one point of the problem space: same [[problem]] entry (its label: two files may
    share a problem name, a heavier arm's PI is no "poorer optimum" of a lighter one's), problem
    (and overrides), T and q(T)."""
    qT = row.get("qT")
    return (row.get("group") or "", row["problem"], row.get("overrides") or "",
            round(float(row["T"]), 9),
            None if qT is None else tuple(round(float(v), 12) for v in qT))


def flag_extremals(rows: list[dict], rtol: float) -> None:
    """Set ``extremal`` and ``pi_excess`` in place: :func:`ocp_toolbox.extremals.flag` over the
    rows of each point (:func:`point_key`)."""
    flag(rows, rtol, point_key)


def rows_to_csv(rows: list[dict], columns: list[str]) -> str:
    """A CSV of ``rows`` with the given columns, each value written by its type (numbers as
    ``repr``, None as an empty cell): the tables of the tracking kinds."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c), _AUTO) for c in columns])
    return buf.getvalue()
