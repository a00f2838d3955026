"""``kind = "sweep"``: the PI against T of every backend and start (Fig. 4).

Writes ``pi_vs_T.png`` (PI against T per problem) and ``table.md`` (the PI of every backend
and start at every T; the longest T each one solved; the paper's printed points and limits
beside them). ``[analysis]``: ``log_y`` (default true). ``[paper]``: ``points``
({label: [{T, pi, note}]}), ``limits`` ([{problem, solver, backend, T, note}]).
"""
from __future__ import annotations

from ...validate import as_bool
from .. import figures
from .base import StudyKind
from .common import (cell, cost_table, fmt, header, limits_section, md_table, nodes_text,
                     paper_limits_table, paper_points, series_name, series_of, series_split,
                     write_table)


class Sweep(StudyKind):
    name = "sweep"
    summary = "PI against T per backend and start (Fig. 4): pi_vs_T.png, table.md"
    analysis_keys = ("log_y",)
    paper_keys = ("points", "limits")

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        spec.analysis = {"log_y": as_bool(analysis.get("log_y", True), src, "analysis.log_y")}
        spec.paper = {}
        if "points" in paper:
            spec.paper["points"] = paper_points(paper["points"], src)
        if "limits" in paper:
            spec.paper["limits"] = paper_limits_table(paper["limits"], src)

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        panels = [(e.label, [r for r in rows if r["group"] == e.label]) for e in spec.problems]
        figures.pi_vs_T(panels, outdir / "pi_vs_T.png", spec.backends, spec.starts,
                        spec.paper.get("points"), spec.analysis.get("log_y", True),
                        split=series_split(spec))
        out = [header(spec, f"{spec.name}: PI against T" + (f" — {spec.description}"
                                                              if spec.description else ""))]
        summary = {}
        for e in spec.problems:
            grp = [r for r in rows if r["group"] == e.label]
            series = [(b, s, label, sel) for b in spec.backends for s in spec.starts
                      for label, sel in series_of(e, grp, b, s)]
            pts = {p["T"]: p["pi"] for p in spec.paper.get("points", {}).get(e.label, [])}
            head = (["T [s]"] + [series_name(b, s, label) for b, s, label, _ in series]
                    + (["paper"] if pts else []))
            body = []
            for T in e.T:
                line = [fmt(T, 4)]
                for *_, sel in series:
                    r = next((r for r in sel if abs(r["T"] - T) < 1e-9), None)
                    line.append(cell(r))
                if pts:
                    line.append(fmt(pts.get(T), 4) if T in pts else "")
                body.append(line)
            tested = ("; or not a minimum by its own second-order test"
                      if any(r.get("minimality") for r in grp) else "")
            out.append(f"#### {e.label}\n\nNodes: {nodes_text(spec, e)}. ✗ = not converged "
                       f"(status), ★ = converged to a non-minimal extremal (PI more than "
                       f"{100 * spec.extremal_rtol:g} % above the lowest PI found at that T"
                       f"{tested}), ☆ = a local minimum certified by its own second-order "
                       f"test, above the lowest PI found (another local minimum), "
                       f"n/a = backend not installed.\n\n")
            out.append(md_table(head, body))
            lim_text, lim = limits_section(spec, rows, e)
            out.append("\nLongest horizon solved on the minimal branch:\n\n" + lim_text + "\n")
            summary[e.label] = {"limits": lim, "pi": {
                series_name(b, s, label, "/"): {fmt(r["T"], 6): r["pi"] for r in sel
                                                if r["converged"]}
                for b, s, label, sel in series}}
        out.append(cost_table(spec, rows))
        write_table(outdir, "".join(out))
        return summary
