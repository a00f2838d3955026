"""``kind = "convergence"``: errors against h and the fitted convergence rates (Fig. 6, Table 2).

Extra columns ``err_q``, ``err_u``: L2 norms over [0, T] of q_h − q*, u_h − u* against the
``[reference]`` solution (required). Writes ``convergence.png`` and ``table.md`` (fitted rates
beside the paper's Table 2 and the expected ones). ``[analysis]``: ``fit_floor`` (default
1e-11: errors below it are shown but not fitted, being at the roundoff floor) and ``expected``
({backend: {q, u, f_m, f_c}}). ``[paper]``: ``rates`` (the same form).
"""
from __future__ import annotations

import numpy as np

from ...errors import ConfigError
from ...validate import as_float
from .. import figures
from .base import StudyKind
from .common import (QUANTITIES, fit_rate, fmt, fmt_e, header, md_table, rates_table,
                     write_table)


def l2_difference(sol, ref, field: str) -> float:
    """(∫₀ᵀ |x_h − x*|² dt)^½ on the union of both meshes (metrics' Gauss quadrature)."""
    from ...metrics import quadrature_grid
    t, w = quadrature_grid(np.union1d(sol.breakpoints, ref.breakpoints), sol.T)
    a = sol.q(t) if field == "q" else sol.u(t)
    b = ref.q(t) if field == "q" else ref.u(t)
    return float(np.sqrt(np.sum(w * np.sum((a - b) ** 2, axis=0))))


def rates_text(r) -> str:
    if not r:
        return ""
    return "/".join(fmt(r.get(q), 3) for q in QUANTITIES)


class Convergence(StudyKind):
    name = "convergence"
    summary = "errors against h and fitted rates (Fig. 6, Table 2): convergence.png, table.md"
    columns = (("err_q", "float"), ("err_u", "float"))
    analysis_keys = ("fit_floor", "expected")
    paper_keys = ("rates",)

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        if spec.reference is None:
            raise ConfigError("kind = 'convergence' needs a [reference] table (backend, nodes)",
                              src, "reference")
        spec.analysis = {
            "fit_floor": as_float(analysis.get("fit_floor", 1e-11), src, "analysis.fit_floor",
                                  positive=True),
            "expected": rates_table(analysis.get("expected", {}), src, "analysis.expected")}
        spec.paper = {"rates": rates_table(paper["rates"], src, "paper.rates")} \
            if "rates" in paper else {}

    @classmethod
    def measure(cls, case, sol, ref, analysis) -> dict:
        if ref is None or not ref.converged or not sol.converged or case.role == "reference":
            return {}
        return {"err_q": l2_difference(sol, ref, "q"), "err_u": l2_difference(sol, ref, "u")}

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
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
                                     [rates_text(expected.get(b)), rates_text(paper.get(b))])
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
                                 [rates_text(expected.get(b)), rates_text(paper.get(b))])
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
        out = [header(spec, f"{spec.name}: convergence rates (error ~ h^rate)"),
               f"Reference q*, u*: {rb} with N = {rn} ({ref_text}). Errors are L2 norms over "
               f"[0, T]; rates are least-squares slopes of log(error) against log(h) over the "
               f"meshes listed, leaving out errors below {floor:g} (the roundoff floor: below it "
               f"the curves bend and a fit would report the floor, not the method).\n\n",
               md_table(["problem", "backend", "N", "q", "u", "fᵐ", "fᶜ",
                         "expected (q/u/fᵐ/fᶜ)", "paper Table 2"], rate_rows),
               "\nErrors:\n", *err_tables]
        write_table(outdir, "".join(out))
        return summary
