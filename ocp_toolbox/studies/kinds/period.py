"""``kind = "period"``: the free oscillation of an initial-value problem (Section III-D).

Extra columns ``period``, ``period_exact``, ``period_error``: the measured period of the
solution (:func:`ocp_toolbox.metrics.oscillation_period`) against the exact period of the
pendulum q'' + ω² sin q = 0 (a one_link model). Writes ``period.png`` and ``table.md``.
``[analysis]``: ``component`` (0), ``center`` (0.0), ``fit_floor`` (1e-10). ``[paper]``:
``period``, ``period_nodes``, ``period_backend``, ``period_error``.
"""
from __future__ import annotations

import math

from ...errors import ConfigError
from ...validate import as_float, as_int, as_str
from .. import figures
from ..spec import entry_problem
from .base import StudyKind
from .common import fit_rate, fmt, fmt_e, header, md_table, write_table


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


class Period(StudyKind):
    name = "period"
    summary = "period of a free oscillation against the exact one (Section III-D): period.png"
    columns = (("period", "float"), ("period_exact", "float"), ("period_error", "float"))
    analysis_keys = ("component", "center", "fit_floor")
    paper_keys = ("period", "period_nodes", "period_backend", "period_error")

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        spec.analysis = {
            "component": as_int(analysis.get("component", 0), src, "analysis.component",
                                minimum=0),
            "center": as_float(analysis.get("center", 0.0), src, "analysis.center"),
            "fit_floor": as_float(analysis.get("fit_floor", 1e-10), src, "analysis.fit_floor",
                                  positive=True)}
        spec.paper = {}
        for key in ("period", "period_error"):
            if key in paper:
                spec.paper[key] = as_float(paper[key], src, f"paper.{key}")
        if "period_nodes" in paper:
            spec.paper["period_nodes"] = as_int(paper["period_nodes"], src, "paper.period_nodes",
                                                minimum=1)
        if "period_backend" in paper:
            spec.paper["period_backend"] = as_str(paper["period_backend"], src,
                                                  "paper.period_backend")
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

    @classmethod
    def measure(cls, case, sol, ref, analysis) -> dict:
        from ...metrics import oscillation_period
        exact = exact_period(sol.problem)
        if not sol.converged:
            return {"period_exact": exact}
        P = oscillation_period(sol, analysis.get("component", 0), analysis.get("center", 0.0))
        return {"period": P, "period_exact": exact, "period_error": P - exact}

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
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
        out = [header(spec, f"{spec.name}: oscillation period"),
               f"Exact period 4/ω·K(m), m = sin²(θ/2) (scipy.special.ellipk): "
               f"{fmt(exact, 17)} s.\n\n", paper_text,
               md_table(["backend", "N", "h [s]", "status", "period [s]", "period − exact [s]"],
                        body),
               f"\nFitted rate of |period error| ~ h^rate. Errors below {floor:g} are left out "
               f"of the fit (hollow in the figure): that is the level of the adaptive integrators' "
               f"tolerances, and a backend whose `nodes` does not set its accuracy (indirect "
               f"shooting: output intervals of CVODES) has no rate in h.\n\n",
               md_table(["problem", "backend", "rate"], rate_rows)]
        write_table(outdir, "".join(out))
        return summary
