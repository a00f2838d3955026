"""What the study kinds share: table cells and Markdown tables, the header of a ``table.md``,
the longest-horizon analysis, the paper's tables in study files and rate fits.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from ...validate import as_float, as_str, check_keys, require_table

QUANTITIES = ("q", "u", "f_m", "f_c")


def rates_table(value, src, key) -> dict:
    out = {}
    for b, table in require_table(value, src, key).items():
        table = require_table(table, src, f"{key}.{b}")
        check_keys(table, QUANTITIES, src, f"{key}.{b}")
        out[b] = {q: as_float(v, src, f"{key}.{b}.{q}") for q, v in table.items()}
    return out


def list_of_tables(value, src, key, allowed, required) -> list[dict]:
    if not isinstance(value, list):
        raise ConfigError("expected an array of tables", src, key)
    out = []
    for i, t in enumerate(value):
        t = dict(require_table(t, src, f"{key}[{i}]"))
        check_keys(t, allowed, src, f"{key}[{i}]")
        for r in required:
            if r not in t:
                raise ConfigError("missing key", src, f"{key}[{i}].{r}")
        for k, v in t.items():
            if k in ("solver", "backend", "problem", "note"):
                as_str(v, src, f"{key}[{i}].{k}")
            else:
                as_float(v, src, f"{key}[{i}].{k}")
        out.append(t)
    return out



def md_table(headers, rows) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def fmt(x, digits=7) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}g}"


def fmt_e(x) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.2e}"


_SHORT = {"max_iterations": "max it", "diverged": "diverged", "singular": "singular",
          "infeasible": "infeasible", "failed": "failed", "error": "ERROR", "skipped": "skipped",
          "unsupported": "unsupported", "unavailable": "n/a"}


def excess_text(excess: float) -> str:
    """How far above the lowest PI: '+0.87 %' or '13.6× the lowest'."""
    if excess is None:
        return ""
    return f"+{100 * excess:.2g} %" if excess < 1 else f"{1 + excess:.3g}× the lowest"


def cell(r: dict | None) -> str:
    """A table cell for one case: its PI, or why there is none."""
    if r is None:
        return ""
    if r["converged"]:
        text = fmt(r["pi"])
        if r.get("extremal") == "non-min":
            text += f" ★ ({excess_text(r['pi_excess'])})"
        elif r.get("extremal") == "local-min":      # a proven local minimum above the lowest
            text += f" ☆ ({excess_text(r['pi_excess'])})"
        return text
    return f"✗ {_SHORT.get(r['status'], r['status'])}"


def series_rows(rows, backend, start):
    return sorted((r for r in rows if r["backend"] == backend and r["start"] == start and
                   r["role"] != "reference"), key=lambda r: r["T"])


def series_of(entry, rows, backend, start) -> list[tuple[str, list[dict]]]:
    """The series of one backend and start in one ``[[problem]]`` entry: (label, its rows sorted
    by T) for each value of the axes the entry sweeps besides T (its list of q(T), a list of
    nodes or of pi_tol), the label naming them ("N = 40", "q(T) = (1.1, 1.2), pi_tol = 1e-08");
    one series labelled "" where the entry sweeps none. Tables and figures that took the first
    row of a T for the series showed one value of each such axis and hid the others."""
    from ..expand import nodes_choices
    sel = series_rows(rows, backend, start)
    rules = [r for r in nodes_choices(entry, backend) if r is not None]
    keys = []
    if len(entry.qT) > 1:
        keys.append(lambda r: "q(T) = " + ("(" + ", ".join(f"{v:g}" for v in r["qT"]) + ")"
                                           if r.get("qT") is not None else "the file's"))
    if len(rules) > 1 and rules[0].pi_tol is not None:
        keys.append(lambda r: f"pi_tol = {r.get('pi_tol'):g}")
    elif len(rules) > 1:
        keys.append(lambda r: f"N = {r['nodes']}")
    if not keys:
        return [("", sel)]
    out: dict[str, list[dict]] = {}
    for r in sel:
        out.setdefault(", ".join(k(r) for k in keys), []).append(r)
    return list(out.items())


def series_split(spec):
    """``split(label, rows, backend, start)`` for the figures
    (:func:`~ocp_toolbox.studies.figures.pi_vs_T`): :func:`series_of` in the entry of that
    label."""
    entries = {e.label: e for e in spec.problems}
    return lambda label, rows, backend, start: series_of(entries[label], rows, backend, start)


def start_name(start: str, label: str) -> str:
    """"cold" or, for one of several series (:func:`series_of`), "cold (N = 40)"."""
    return start + (f" ({label})" if label else "")


def series_name(backend: str, start: str, label: str, sep: str = " ") -> str:
    """"chfe cold" or, for one of several series (:func:`series_of`), "chfe cold (N = 40)"."""
    return f"{backend}{sep}{start_name(start, label)}"


def limits(sel: list[dict]) -> dict:
    """Longest T on the minimal branch for one (problem, backend, start) series."""
    if not sel or all(r["status"] == "unavailable" for r in sel):
        return {"available": False}
    good = [r["T"] for r in sel if r["converged"] and r["extremal"] == "min"]
    reach = 0.0
    first_bad = None
    for r in sel:
        if r["converged"] and r["extremal"] == "min":
            reach = r["T"]
        else:
            first_bad = r
            break
    out = {"available": True, "reach": reach or None, "max_solved": max(good) if good else None,
           "solved": len(good), "of": len(sel),
           "non_min_T": [r["T"] for r in sel if r["converged"] and r["extremal"] == "non-min"]}
    if first_bad is not None:
        what = ("another local minimum" if first_bad.get("extremal") == "local-min"
                else "non-minimal extremal")
        why = (f"{what} (PI {excess_text(first_bad['pi_excess'])})"
               if first_bad["converged"] else first_bad["status"])
        out["first_failure"] = {"T": first_bad["T"], "why": why,
                                "converged": bool(first_bad["converged"]),
                                "reached_T": first_bad.get("reached_T"),
                                "message": (first_bad.get("message") or "")[:300]}
    return out


def limit_text(lim: dict) -> tuple[str, str, str]:
    if not lim.get("available"):
        return "n/a", "n/a", "backend not installed"
    reach = fmt(lim["reach"], 4) if lim["reach"] else "none"
    mx = fmt(lim["max_solved"], 4) if lim["max_solved"] else "none"
    ff = lim.get("first_failure")
    if ff is None:
        why = "solved every T of the sweep"
    else:
        why = f"T = {ff['T']:g} s: {ff['why']}"
        if ff.get("reached_T") and not ff.get("converged") and ff["why"] != "skipped":
            why += f" (continuation stalled after T = {ff['reached_T']:.4g} s)"
    if lim.get("non_min_T"):
        why += "; non-minimal extremal at T = " + ", ".join(f"{t:g}" for t in lim["non_min_T"])
    return reach, mx, why


def paper_limits(paper, label):
    return [p for p in paper.get("limits", []) if p["problem"] == label]


def nodes_text(spec, entry) -> str:
    from ..fields import NodesRule, base_backend
    parts = []
    for b in spec.backends:
        n = entry.backend_nodes.get(b, entry.backend_nodes.get(base_backend(b), entry.nodes))
        if n is None:
            text = "the backend's default"
        elif isinstance(n, NodesRule):
            text = n.describe()
        else:
            text = "N ∈ {" + ", ".join(map(str, n)) + "}"
        text += "".join(f", {r.describe(k)}" for k, r in sorted(spec.rules_of(b).items()))
        parts.append(f"{b}: {text}")
    return "; ".join(parts)


def limits_section(spec, rows, entry) -> tuple[str, dict]:
    lab = entry.label
    grp = [r for r in rows if r["group"] == lab]
    body, summary = [], {}
    for b in spec.backends:
        for s in spec.starts:
            for label, sel in series_of(entry, grp, b, s):
                if not sel:        # e.g. warm:B for backend B itself: no such cases
                    continue
                lim = limits(sel)
                summary[series_name(b, s, label, "/")] = lim
                paper = [p for p in paper_limits(spec.paper, lab) if p.get("backend") == b]
                ptxt = ", ".join(f"{p['T']:g} s ({p['solver']})" for p in paper) or ""
                reach, mx, why = limit_text(lim)
                body.append([b, start_name(s, label), reach, mx, ptxt, why])
    text = md_table(["backend", "start", "solved every T up to [s]", "longest T solved [s]",
                     "paper", "what stopped it"], body)
    others = [p for p in paper_limits(spec.paper, lab) if not p.get("backend") or
              p["backend"] not in spec.backends]
    if others:
        text += ("\nPaper limits without a counterpart here: " +
                 "; ".join(f"{p['solver']} {p['T']:g} s" for p in others) + ".\n")
    return text, summary


def study_path(spec) -> str:
    """The study file as a user would type it: relative to the working directory when below
    it, else absolute."""
    try:
        rel = os.path.relpath(spec.source)
    except ValueError:
        return str(spec.source)
    return rel if not rel.startswith("..") else str(spec.source)


def header(spec, title) -> str:
    info = spec.run_info or {}
    run = ""
    if info:
        run = (f"Regenerate: `ocp-toolbox study {study_path(spec)}` (resumes; add `--fresh` to "
               f"recompute everything). Last run: {info['cases_run']} cases computed in "
               f"{info['wall_time_s']:.0f} s wall time with {info['workers']} worker(s) on a "
               f"{info['cpus']}-CPU machine"
               + (f" (load average {info['load_average_at_start']:g} when it started: other "
                  f"work shared the CPUs)" if (info.get('load_average_at_start') or 0) >
                  0.5 * info['cpus'] else "")
               + (f", {info['cases_reused']} reused from an earlier run"
                  if info['cases_reused'] else "") + ".\n\n")
    return (f"<!-- generated by `ocp-toolbox study {study_path(spec)}`; do not edit -->\n"
            f"### {title}\n\n{run}")


def cost_table(spec, rows) -> str:
    """Cases, converged cases and total solve time per backend (what the study's time is)."""
    body = []
    for b in spec.backends:
        sel = [r for r in rows if r["backend"] == b]
        if not sel:
            continue
        t = sum((r.get("continuation_time_s") or r.get("solve_time_s") or 0.0) +
                (r.get("build_time_s") or 0.0) for r in sel)
        body.append([b, len(sel), sum(1 for r in sel if r["converged"]),
                     sum(1 for r in sel if r["status"] == "unavailable"), f"{t:.1f}"])
    return ("\nComputing time per backend (sum over its cases of build + solve time, "
            "continuation sub-steps included):\n\n" +
            md_table(["backend", "cases", "converged", "unavailable", "time [s]"], body))


def md_table_of(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """A Markdown table of ``rows`` with ``columns`` = [(key, header, format spec)]; a missing
    or non-finite value is "n/a" (the tables of the tracking kinds)."""
    body = []
    for r in rows:
        cells = []
        for key, _, spec in columns:
            v = r.get(key)
            cells.append("n/a" if v is None or (isinstance(v, float) and not math.isfinite(v))
                         else (format(v, spec) if spec else str(v)))
        body.append(cells)
    return md_table([c[1] for c in columns], body)


def fit_rate(h, e, floor) -> tuple[float, list[bool]]:
    """Least-squares slope of log(e) against log(h) over the errors above ``floor``."""
    h, e = np.asarray(h, float), np.asarray(e, float)
    used = np.isfinite(e) & (e > floor)
    if used.sum() < 2:
        return float("nan"), used.tolist()
    return float(np.polyfit(np.log(h[used]), np.log(e[used]), 1)[0]), used.tolist()


def write_table(outdir: Path, text: str) -> None:
    from ...io import write_text
    write_text(Path(outdir) / "table.md", text)


def paper_points(table, src) -> dict:
    """``[paper.points]``: {label: [{T, pi, note}]}."""
    pts = require_table(table, src, "paper.points")
    return {lab: list_of_tables(v, src, f"paper.points.{lab}", ["T", "pi", "note"], ["T", "pi"])
            for lab, v in pts.items()}


def paper_limits_table(value, src) -> list[dict]:
    """``[[paper.limits]]``: [{problem, solver, backend, T, note}]."""
    return list_of_tables(value, src, "paper.limits",
                          ["problem", "solver", "backend", "T", "note"], ["problem", "solver", "T"])
