"""The analyses a study can select with ``kind``: what each case measures beyond the common
columns, and which tables and figures the study writes.

=============  ==================================================================================
kind           writes (besides ``cases.csv`` and ``summary.json``)
=============  ==================================================================================
sweep          ``pi_vs_T.png`` (PI against T per problem, Fig. 4) and ``table.md`` (the PI of
               every backend and start at every T; the longest T each one solved; the paper's
               printed points and limits beside them)
stiffness      ``stiffness.png`` (which case converged where) and ``table.md`` (longest T on the
               minimal branch per backend and start, and what stopped it, beside the paper's
               limits)
convergence    extra columns ``err_q``, ``err_u`` (L2 over [0, T] against the ``[reference]``
               solution); ``convergence.png`` (Fig. 6) and ``table.md`` (fitted rates beside the
               paper's Table 2 and the expected ones)
table          ``table.md``: PI, ‖fᵐ‖, ‖fᶜ‖ per backend beside the paper's rows (Table 1)
trajectories   ``trajectories.png``: q and u at each T of the sweep (Fig. 5), for the lowest PI
               converged case of ``analysis.backend``; ``table.md`` says which case that is
period         extra columns ``period``, ``period_exact``, ``period_error`` (free oscillation of
               an initial-value problem, Section III-D); ``period.png`` and ``table.md``
=============  ==================================================================================

``[analysis]`` keys: ``sweep``: ``log_y`` (default true). ``convergence``: ``fit_floor``
(default 1e-11: errors below it are shown but not fitted, being at the roundoff floor) and
``expected`` (rates per backend and quantity). ``trajectories``: ``backend``. ``period``:
``component`` (0), ``center`` (0.0).

``[paper]`` keys: ``points`` ({label: [{T, pi}]}), ``limits`` ([{problem, solver, backend, T}]),
``rates`` ({backend: {q, u, f_m, f_c}}), ``rows`` ([{solver, backend, pi, f_m, f_c}]),
``true_pi`` and ``true_pi_source``, ``period``, ``period_nodes``, ``period_backend``,
``period_error``. A ``backend`` key ties a paper entry to our backend of the same method.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..validate import as_bool, as_float, as_int, as_str, check_keys, require_table

QUANTITIES = ("q", "u", "f_m", "f_c")

EXTRA_COLUMNS = {
    "convergence": [("err_q", "float"), ("err_u", "float")],
    "period": [("period", "float"), ("period_exact", "float"), ("period_error", "float")],
}


def extra_columns(kind: str) -> list:
    return EXTRA_COLUMNS.get(kind, [])


# -- validation ----------------------------------------------------------------------------------
def _rates_table(value, src, key) -> dict:
    out = {}
    for b, table in require_table(value, src, key).items():
        table = require_table(table, src, f"{key}.{b}")
        check_keys(table, QUANTITIES, src, f"{key}.{b}")
        out[b] = {q: as_float(v, src, f"{key}.{b}.{q}") for q, v in table.items()}
    return out


def _list_of_tables(value, src, key, allowed, required) -> list[dict]:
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


def validate_analysis(kind: str, table: Mapping, src: str) -> dict:
    table = dict(table)
    allowed = {"sweep": ["log_y"], "stiffness": [], "convergence": ["fit_floor", "expected"],
               "table": [], "trajectories": ["backend"],
               "period": ["component", "center", "fit_floor"]}[kind]
    check_keys(table, allowed, src, "analysis")
    out: dict = {}
    if kind == "sweep":
        out["log_y"] = as_bool(table.get("log_y", True), src, "analysis.log_y")
    elif kind == "convergence":
        out["fit_floor"] = as_float(table.get("fit_floor", 1e-11), src, "analysis.fit_floor",
                                    positive=True)
        out["expected"] = _rates_table(table.get("expected", {}), src, "analysis.expected")
    elif kind == "trajectories":
        if "backend" in table:
            out["backend"] = as_str(table["backend"], src, "analysis.backend")
    elif kind == "period":
        out["component"] = as_int(table.get("component", 0), src, "analysis.component",
                                  minimum=0)
        out["center"] = as_float(table.get("center", 0.0), src, "analysis.center")
        out["fit_floor"] = as_float(table.get("fit_floor", 1e-10), src, "analysis.fit_floor",
                                    positive=True)
    return out


def validate_paper(kind: str, table: Mapping, src: str) -> dict:
    table = dict(table)
    allowed = {"sweep": ["points", "limits"], "stiffness": ["limits"],
               "convergence": ["rates"], "table": ["rows", "true_pi", "true_pi_source"],
               "trajectories": [], "period": ["period", "period_nodes", "period_backend",
                                              "period_error"]}[kind]
    check_keys(table, allowed, src, "paper")
    out: dict = {}
    if "points" in table:
        pts = require_table(table["points"], src, "paper.points")
        out["points"] = {lab: _list_of_tables(v, src, f"paper.points.{lab}", ["T", "pi", "note"],
                                              ["T", "pi"]) for lab, v in pts.items()}
    if "limits" in table:
        out["limits"] = _list_of_tables(table["limits"], src, "paper.limits",
                                        ["problem", "solver", "backend", "T", "note"],
                                        ["problem", "solver", "T"])
    if "rates" in table:
        out["rates"] = _rates_table(table["rates"], src, "paper.rates")
    if "rows" in table:
        out["rows"] = _list_of_tables(table["rows"], src, "paper.rows",
                                      ["solver", "backend", "pi", "f_m", "f_c"], ["solver"])
    for key in ("true_pi", "period", "period_error"):
        if key in table:
            out[key] = as_float(table[key], src, f"paper.{key}")
    if "period_nodes" in table:
        out["period_nodes"] = as_int(table["period_nodes"], src, "paper.period_nodes", minimum=1)
    for key in ("true_pi_source", "period_backend"):
        if key in table:
            out[key] = as_str(table[key], src, f"paper.{key}")
    return out


def validate_spec(spec) -> None:
    src = str(spec.source)
    if spec.kind == "convergence" and spec.reference is None:
        raise ConfigError("kind = 'convergence' needs a [reference] table (backend, nodes)",
                          src, "reference")
    if spec.kind == "trajectories":
        if spec.samples == 0:
            spec.samples = 201
        b = spec.analysis.setdefault("backend", spec.backends[0])
        if b not in spec.backends:
            raise ConfigError(f"expected one of the study's backends ({', '.join(spec.backends)})"
                              f", got {b!r}", src, "analysis.backend")
    if spec.kind == "period":
        from .spec import entry_problem
        for e in spec.problems:
            p = entry_problem(e)
            if not p.is_ivp:
                raise ConfigError("kind = 'period' needs an initial-value problem (no qT, vT)",
                                  src, f"problem[{e.index}].file")
            if not hasattr(p.model, "omega"):
                raise ConfigError("kind = 'period' needs a one_link model (the exact period "
                                  "uses its omega)", src, f"problem[{e.index}].file")
            if spec.analysis["component"] >= p.n:
                raise ConfigError(f"expected a joint index < {p.n}", src, "analysis.component")


# -- per-case measures (run in the worker) ---------------------------------------------------------
def exact_period(problem) -> float:
    """Exact period of the free pendulum q'' + ω² sin q = 0 from q(0), q'(0):
    τ = 4/ω K(m), m = sin²(θ/2) = E / (2ω²), E = ½q'(0)² + ω²(1 − cos q(0)) (the amplitude θ
    from energy conservation); scipy.special.ellipk takes the parameter m. NaN if it rotates."""
    from scipy.special import ellipk
    w = float(problem.model.omega)
    q0, v0 = float(problem.boundary.q0[0]), float(problem.boundary.v0[0])
    m = (0.5 * v0 ** 2 + w ** 2 * (1 - math.cos(q0))) / (2 * w ** 2)
    if not 0 <= m < 1:
        return float("nan")
    return float(4 / w * ellipk(m))


def l2_difference(sol, ref, field: str) -> float:
    """(∫₀ᵀ |x_h − x*|² dt)^½ on the union of both meshes (metrics' Gauss quadrature)."""
    from ..metrics import quadrature_grid
    t, w = quadrature_grid(np.union1d(sol.breakpoints, ref.breakpoints), sol.T)
    a = sol.q(t) if field == "q" else sol.u(t)
    b = ref.q(t) if field == "q" else ref.u(t)
    return float(np.sqrt(np.sum(w * np.sum((a - b) ** 2, axis=0))))


def measure(kind: str, analysis: dict, case, sol, ref) -> dict:
    if kind == "convergence":
        if ref is None or not ref.converged or not sol.converged or case.role == "reference":
            return {}
        return {"err_q": l2_difference(sol, ref, "q"), "err_u": l2_difference(sol, ref, "u")}
    if kind == "period":
        from ..metrics import oscillation_period
        exact = exact_period(sol.problem)
        if not sol.converged:
            return {"period_exact": exact}
        P = oscillation_period(sol, analysis.get("component", 0), analysis.get("center", 0.0))
        return {"period": P, "period_exact": exact, "period_error": P - exact}
    return {}


# -- tables ----------------------------------------------------------------------------------------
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
        return text
    return f"✗ {_SHORT.get(r['status'], r['status'])}"


def series_rows(rows, backend, start):
    return sorted((r for r in rows if r["backend"] == backend and r["start"] == start and
                   r["role"] != "reference"), key=lambda r: r["T"])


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
        why = (f"non-minimal extremal (PI {excess_text(first_bad['pi_excess'])})"
               if first_bad["converged"] else first_bad["status"])
        out["first_failure"] = {"T": first_bad["T"], "why": why,
                                "converged": bool(first_bad["converged"]),
                                "reached_T": first_bad.get("reached_T"),
                                "message": (first_bad.get("message") or "")[:300]}
    return out


def _limit_text(lim: dict) -> tuple[str, str, str]:
    if not lim.get("available"):
        return "n/a", "n/a", "backend not registered"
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


def _paper_limits(paper, label):
    return [p for p in paper.get("limits", []) if p["problem"] == label]


def _nodes_text(spec, entry) -> str:
    from .spec import NodesRule
    parts = []
    for b in spec.backends:
        n = entry.backend_nodes.get(b, entry.nodes)
        if n is None:
            text = "the backend's default"
        elif isinstance(n, NodesRule):
            text = n.describe()
        else:
            text = "N ∈ {" + ", ".join(map(str, n)) + "}"
        parts.append(f"{b}: {text}")
    return "; ".join(parts)


def _limits_section(spec, rows, entry) -> tuple[str, dict]:
    lab = entry.label
    grp = [r for r in rows if r["group"] == lab]
    body, summary = [], {}
    for b in spec.backends:
        for s in spec.starts:
            sel = series_rows(grp, b, s)
            if not sel:            # e.g. warm:B for backend B itself: no such cases
                continue
            lim = limits(sel)
            summary[f"{b}/{s}"] = lim
            paper = [p for p in _paper_limits(spec.paper, lab) if p.get("backend") == b]
            ptxt = ", ".join(f"{p['T']:g} s ({p['solver']})" for p in paper) or ""
            reach, mx, why = _limit_text(lim)
            body.append([b, s, reach, mx, ptxt, why])
    text = md_table(["backend", "start", "solved every T up to [s]", "longest T solved [s]",
                     "paper", "what stopped it"], body)
    others = [p for p in _paper_limits(spec.paper, lab) if not p.get("backend") or
              p["backend"] not in spec.backends]
    if others:
        text += ("\nPaper limits without a counterpart here: " +
                 "; ".join(f"{p['solver']} {p['T']:g} s" for p in others) + ".\n")
    return text, summary


def study_path(spec) -> str:
    import os
    try:
        rel = os.path.relpath(spec.source)
    except ValueError:
        return str(spec.source)
    return rel if not rel.startswith("..") else str(spec.source)


def _header(spec, title) -> str:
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


# -- reports ---------------------------------------------------------------------------------------
def report(spec, rows: list[dict], outdir: Path, samples_dir: Path) -> dict:
    """Write the kind's tables and figures; return its part of summary.json."""
    return _REPORTS[spec.kind](spec, [r for r in rows], Path(outdir), Path(samples_dir))


def _report_sweep(spec, rows, outdir, samples_dir) -> dict:
    from . import figures
    panels = [(e.label, [r for r in rows if r["group"] == e.label]) for e in spec.problems]
    figures.pi_vs_T(panels, outdir / "pi_vs_T.png", spec.backends, spec.starts,
                    spec.paper.get("points"), spec.analysis.get("log_y", True))
    out = [_header(spec, f"{spec.name}: PI against T" + (f" — {spec.description}"
                                                          if spec.description else ""))]
    summary = {}
    for e in spec.problems:
        grp = [r for r in rows if r["group"] == e.label]
        series = [(b, s) for b in spec.backends for s in spec.starts]
        pts = {p["T"]: p["pi"] for p in spec.paper.get("points", {}).get(e.label, [])}
        head = ["T [s]"] + [f"{b} {s}" for b, s in series] + (["paper"] if pts else [])
        body = []
        for T in e.T:
            line = [fmt(T, 4)]
            for b, s in series:
                r = next((r for r in grp if r["backend"] == b and r["start"] == s and
                          abs(r["T"] - T) < 1e-9 and r["role"] != "reference"), None)
                line.append(cell(r))
            if pts:
                line.append(fmt(pts.get(T), 4) if T in pts else "")
            body.append(line)
        out.append(f"#### {e.label}\n\nNodes: {_nodes_text(spec, e)}. ✗ = not converged "
                   f"(status), ★ = converged to a non-minimal extremal (PI more than "
                   f"{100 * spec.extremal_rtol:g} % above the lowest PI found at that T), "
                   f"n/a = backend not registered.\n\n")
        out.append(md_table(head, body))
        lim_text, lim = _limits_section(spec, rows, e)
        out.append("\nLongest horizon solved on the minimal branch:\n\n" + lim_text + "\n")
        summary[e.label] = {"limits": lim, "pi": {
            f"{b}/{s}": {fmt(r["T"], 6): r["pi"] for r in series_rows(grp, b, s) if r["converged"]}
            for b, s in series}}
    out.append(cost_table(spec, rows))
    _write_table(outdir, "".join(out))
    return summary


def _report_stiffness(spec, rows, outdir, samples_dir) -> dict:
    from . import figures
    panels = [(e.label, [r for r in rows if r["group"] == e.label]) for e in spec.problems]
    figures.outcome_map(panels, outdir / "stiffness.png", spec.backends, spec.starts)
    out = [_header(spec, f"{spec.name}: longest horizon per backend and start")]
    summary = {}
    for e in spec.problems:
        text, lim = _limits_section(spec, rows, e)
        cont = e.continuation
        ctext = (f"continuation steps ≤ {cont.max_step:g} s, halved down to {cont.min_step:g} s"
                 if cont.max_step and cont.min_step else "continuation: straight to the next T")
        out.append(f"#### {e.label}\n\nT ∈ {{{', '.join(f'{t:g}' for t in e.T)}}} s. Nodes: "
                   f"{_nodes_text(spec, e)}; {ctext}. A T counts as solved when the case "
                   f"converged to the lowest PI found there (within "
                   f"{100 * spec.extremal_rtol:g} %).\n\n" + text + "\n")
        summary[e.label] = lim
    out.append(cost_table(spec, rows))
    _write_table(outdir, "".join(out))
    return summary


def fit_rate(h, e, floor) -> tuple[float, list[bool]]:
    h, e = np.asarray(h, float), np.asarray(e, float)
    used = np.isfinite(e) & (e > floor)
    if used.sum() < 2:
        return float("nan"), used.tolist()
    return float(np.polyfit(np.log(h[used]), np.log(e[used]), 1)[0]), used.tolist()


def _report_convergence(spec, rows, outdir, samples_dir) -> dict:
    from . import figures
    floor = spec.analysis["fit_floor"]
    expected = spec.analysis.get("expected", {})
    paper = spec.paper.get("rates", {})
    panels, summary, rate_rows, err_tables = [], {}, [], []
    for e in spec.problems:
        for b in spec.backends:
            sel = sorted((r for r in rows if r["group"] == e.label and r["backend"] == b and
                          r["role"] == "case"), key=lambda r: r["nodes"])
            if not sel or all(r["status"] == "unavailable" for r in sel):
                rate_rows.append([e.label, b, "n/a"] + ["n/a"] * 4 +
                                 [_rates_text(expected.get(b)), _rates_text(paper.get(b))])
                continue
            ok = [r for r in sel if r["converged"]]
            data, rates = {}, {}
            for q in QUANTITIES:
                col = {"q": "err_q", "u": "err_u"}.get(q, q)
                h = [r["T"] / r["nodes"] for r in ok]
                err = [r.get(col) if r.get(col) is not None else float("nan") for r in ok]
                rate, used = fit_rate(h, err, floor)
                data[q] = (h, err, used)
                rates[q] = rate
            panels.append((f"{e.label}, {b}", data, rates))
            failed = [r for r in sel if not r["converged"]]
            Ns = ", ".join(str(r["nodes"]) for r in ok)
            rate_rows.append([e.label, b, Ns] + [fmt(rates[q], 3) for q in QUANTITIES] +
                             [_rates_text(expected.get(b)), _rates_text(paper.get(b))])
            summary[f"{e.label}/{b}"] = {"nodes": [r["nodes"] for r in ok], "rates": rates,
                                         "not_converged": [r["nodes"] for r in failed],
                                         "errors": {q: data[q][1] for q in QUANTITIES},
                                         "fitted": {q: data[q][2] for q in QUANTITIES}}
            err_tables.append(f"\n{e.label}, {b}:\n\n" + md_table(
                ["N", "h [s]", "‖q*−q_h‖", "‖u*−u_h‖", "‖fᵐ‖", "‖fᶜ‖", "PI"],
                [[r["nodes"], fmt(r["T"] / r["nodes"], 4), fmt_e(r.get("err_q")),
                  fmt_e(r.get("err_u")), fmt_e(r["f_m"]), fmt_e(r["f_c"]), fmt(r["pi"], 10)]
                 for r in ok] + [[r["nodes"], fmt(r["T"] / r["nodes"], 4),
                                  f"✗ {r['status']}", "", "", "", ""] for r in failed]))
    figures.error_panels(panels, outdir / "convergence.png", "L2 error / residual norm")
    rb, rn = spec.reference
    ref_rows = [r for r in rows if r["role"] == "reference"]
    ref_text = "; ".join(f"{r['group']}: {r['status']}, PI = {fmt(r['pi'], 12)}"
                         for r in ref_rows)
    out = [_header(spec, f"{spec.name}: convergence rates (error ~ h^rate)"),
           f"Reference q*, u*: {rb} with N = {rn} ({ref_text}). Errors are L2 norms over "
           f"[0, T]; rates are least-squares slopes of log(error) against log(h) over the "
           f"meshes listed, leaving out errors below {floor:g} (the roundoff floor: below it "
           f"the curves bend and a fit would report the floor, not the method).\n\n",
           md_table(["problem", "backend", "N", "q", "u", "fᵐ", "fᶜ",
                     "expected (q/u/fᵐ/fᶜ)", "paper Table 2"], rate_rows),
           "\nErrors:\n", *err_tables]
    _write_table(outdir, "".join(out))
    return summary


def _rates_text(r) -> str:
    if not r:
        return ""
    return "/".join(fmt(r.get(q), 3) for q in QUANTITIES)


def _report_table(spec, rows, outdir, samples_dir) -> dict:
    paper_rows = spec.paper.get("rows", [])
    true_pi = spec.paper.get("true_pi")
    body, summary = [], {}
    used = set()
    for e in spec.problems:
        for b in spec.backends:
            for s in spec.starts:
                for r in series_rows([r for r in rows if r["group"] == e.label], b, s):
                    p = next((p for p in paper_rows if p.get("backend") == b), None)
                    if p is not None:
                        used.add(id(p))
                    rel = (r["pi"] / true_pi - 1) if (r["converged"] and true_pi) else None
                    body.append([b, s, r["nodes"], r["status"], fmt(r["pi"], 9), fmt_e(rel),
                                 fmt_e(r["f_m"]), fmt_e(r["f_c"]), r["iterations"] or "",
                                 p["solver"] if p else "", fmt(p.get("pi")) if p else "",
                                 fmt_e(p.get("f_m")) if p else "",
                                 fmt_e(p.get("f_c")) if p else ""])
                    summary[f"{e.label}/{b}/{s}"] = {k: r[k] for k in
                                                     ("status", "pi", "f_m", "f_c",
                                                      "iterations", "nodes", "T")}
    for p in paper_rows:
        if id(p) not in used:
            body.append(["", "", "", "", "", "", "", "", "", p["solver"], fmt(p.get("pi")),
                         fmt_e(p.get("f_m")), fmt_e(p.get("f_c"))])
    src = spec.paper.get("true_pi_source", "")
    out = [_header(spec, f"{spec.name}: " + (spec.description or "metrics per backend")),
           (f"PI − true: relative difference from the converged value {true_pi:.9g}"
            + (f" ({src})" if src else "") + ".\n\n") if true_pi else "",
           md_table(["backend", "start", "N", "status", "PI", "PI/true − 1", "‖fᵐ‖", "‖fᶜ‖",
                     "iterations", "paper solver", "paper PI", "paper ‖fᵐ‖", "paper ‖fᶜ‖"],
                    body)]
    _write_table(outdir, "".join(out))
    return summary


def _report_trajectories(spec, rows, outdir, samples_dir) -> dict:
    from . import figures
    backend = spec.analysis["backend"]
    out = [_header(spec, f"{spec.name}: trajectories ({backend}, lowest PI found per T)")]
    summary = {}
    for e in spec.problems:
        from .spec import entry_problem
        problem = entry_problem(e)
        curves, body = [], []
        for T in e.T:
            cand = [r for r in rows if r["group"] == e.label and r["backend"] == backend and
                    abs(r["T"] - T) < 1e-9 and r["converged"] and r["role"] != "reference"]
            allr = [r for r in rows if r["group"] == e.label and abs(r["T"] - T) < 1e-9]
            if not cand:
                why = ", ".join(sorted({f"{r['backend']} {r['start']}: {r['status']}"
                                        for r in allr if r["backend"] == backend}))
                body.append([fmt(T, 4), "none", "", "", "", why])
                summary[fmt(T, 6)] = None
                continue
            # a case on the lowest branch, in the study's order of starts; else the lowest PI
            on_min = [r for r in cand if r["extremal"] == "min"]
            best = (min(on_min, key=lambda r: spec.starts.index(r["start"])) if on_min else
                    min(cand, key=lambda r: r["pi"]))
            path = samples_dir / f"{best['case_id']}.npz"
            if path.is_file():
                with np.load(path) as z:
                    curves.append((f"T = {T:g} s ({best['start']}, PI = {best['pi']:.5g})",
                                   {k: z[k] for k in z.files}))
            lowest = min(r["pi"] for r in allr if r["converged"])
            body.append([fmt(T, 4), best["start"], best["nodes"], fmt(best["pi"], 7),
                         best["extremal"] + ("" if best["extremal"] == "min" else
                                             f" (lowest found {fmt(lowest, 7)})"),
                         ", ".join(sorted(f"{r['backend']} {r['start']}: {cell(r)}"
                                          for r in allr if r["role"] != "reference"))])
            summary[fmt(T, 6)] = {k: best[k] for k in ("backend", "start", "nodes", "pi",
                                                       "extremal", "case_id")}
        figures.trajectories(curves, outdir / f"trajectories_{e.label}.png"
                             if len(spec.problems) > 1 else outdir / "trajectories.png",
                             problem.model.joint_names)
        out.append(f"#### {e.label}\n\nNodes: {_nodes_text(spec, e)}.\n\n" + md_table(
            ["T [s]", "plotted start", "N", "PI", "extremal", "all cases at this T"], body))
    _write_table(outdir, "".join(out))
    return summary


def _report_period(spec, rows, outdir, samples_dir) -> dict:
    from . import figures
    panels, summary, body, rate_rows = [], {}, [], []
    exact = None
    floor = spec.analysis.get("fit_floor", 1e-10)
    for e in spec.problems:
        for b in spec.backends:
            sel = sorted((r for r in rows if r["group"] == e.label and r["backend"] == b),
                         key=lambda r: r["nodes"])
            ok = [r for r in sel if r["converged"] and r.get("period") is not None]
            if sel and all(r["status"] in ("unsupported", "unavailable") for r in sel):
                body.append([b, "", "", sel[0]["status"], "—", sel[0]["message"][:90]])
                rate_rows.append([e.label, b, "n/a"])
                continue
            for r in sel:
                exact = r.get("period_exact") or exact
                body.append([b, r["nodes"], fmt(r["T"] / r["nodes"], 4), r["status"],
                             fmt(r.get("period"), 14), fmt_e(r.get("period_error"))])
            if not ok:
                rate_rows.append([e.label, b, "n/a"])
                continue
            h = [r["T"] / r["nodes"] for r in ok]
            err = [abs(r["period_error"]) for r in ok]
            rate, used = fit_rate(h, err, floor)
            panels.append((f"{e.label}, {b}", {"|period error|": (h, err, used)},
                           {"|period error|": rate}))
            rate_rows.append([e.label, b, fmt(rate, 3) if math.isfinite(rate) else
                              f"— (every error below {floor:g})"])
            summary[f"{e.label}/{b}"] = {"nodes": [r["nodes"] for r in ok],
                                         "period": [r["period"] for r in ok],
                                         "error": [r["period_error"] for r in ok],
                                         "rate": rate, "fitted": used}
    figures.error_panels(panels, outdir / "period.png", "|period − exact| [s]")
    p = spec.paper
    paper_text = ""
    if "period" in p:
        paper_text = (f"Paper: {p['period']:.6g} s with {p.get('period_backend', '')} "
                      f"N = {p.get('period_nodes', '')}"
                      + (f", stated error {p['period_error']:.1e} s" if "period_error" in p
                         else "")
                      + (f"; its difference from the exact period is "
                         f"{p['period'] - exact:.2e} s" if exact else "") + ".\n\n")
    summary["exact_period"] = exact
    out = [_header(spec, f"{spec.name}: oscillation period"),
           f"Exact period 4/ω·K(m), m = sin²(θ/2) (scipy.special.ellipk): "
           f"{fmt(exact, 17)} s.\n\n", paper_text,
           md_table(["backend", "N", "h [s]", "status", "period [s]", "period − exact [s]"],
                    body),
           f"\nFitted rate of |period error| ~ h^rate. Errors below {floor:g} are left out "
           f"of the fit (hollow in the figure): that is the level of the adaptive integrators' "
           f"tolerances, and a backend whose `nodes` does not set its accuracy (indirect "
           f"shooting: output intervals of CVODES) has no rate in h.\n\n",
           md_table(["problem", "backend", "rate"], rate_rows)]
    _write_table(outdir, "".join(out))
    return summary


def _write_table(outdir: Path, text: str) -> None:
    from ..io import write_text
    write_text(outdir / "table.md", text)


_REPORTS = {"sweep": _report_sweep, "stiffness": _report_stiffness,
            "convergence": _report_convergence, "table": _report_table,
            "trajectories": _report_trajectories, "period": _report_period}
