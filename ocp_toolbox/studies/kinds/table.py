"""``kind = "table"``: PI, ‖fᵐ‖, ‖fᶜ‖ per backend beside the paper's rows (Table 1).

Writes ``table.md``. ``[paper]``: ``rows`` ([{solver, backend, pi, f_m, f_c}]), ``true_pi`` and
``true_pi_source`` (the converged value the relative differences are taken from). A ``backend``
key ties a paper row to our backend of the same method.
"""
from __future__ import annotations

from ...validate import as_float, as_str
from .base import StudyKind
from .common import (fmt, fmt_e, header, list_of_tables, md_table, series_name, series_of,
                     start_name, write_table)


class Table(StudyKind):
    name = "table"
    summary = "PI, ‖fᵐ‖, ‖fᶜ‖ per backend beside the paper's rows (Table 1): table.md"
    paper_keys = ("rows", "true_pi", "true_pi_source")

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        spec.analysis, spec.paper = {}, {}
        if "rows" in paper:
            spec.paper["rows"] = list_of_tables(paper["rows"], src, "paper.rows",
                                                ["solver", "backend", "pi", "f_m", "f_c"],
                                                ["solver"])
        if "true_pi" in paper:
            spec.paper["true_pi"] = as_float(paper["true_pi"], src, "paper.true_pi")
        if "true_pi_source" in paper:
            spec.paper["true_pi_source"] = as_str(paper["true_pi_source"], src,
                                                  "paper.true_pi_source")

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        paper_rows = spec.paper.get("rows", [])
        true_pi = spec.paper.get("true_pi")
        body, summary = [], {}
        used = set()
        for e in spec.problems:
            grp = [r for r in rows if r["group"] == e.label]
            for b in spec.backends:
                for s in spec.starts:
                    for label, sel in series_of(e, grp, b, s):
                        for r in sel:
                            p = next((p for p in paper_rows if p.get("backend") == b), None)
                            if p is not None:
                                used.add(id(p))
                            rel = ((r["pi"] / true_pi - 1) if (r["converged"] and true_pi)
                                   else None)
                            body.append([b, start_name(s, label), r["nodes"],
                                         r["status"], fmt(r["pi"], 9), fmt_e(rel),
                                         fmt_e(r["f_m"]), fmt_e(r["f_c"]), r["iterations"] or "",
                                         p["solver"] if p else "", fmt(p.get("pi")) if p else "",
                                         fmt_e(p.get("f_m")) if p else "",
                                         fmt_e(p.get("f_c")) if p else ""])
                            summary[f"{e.label}/{series_name(b, s, label, '/')}"] = {
                                k: r[k] for k in ("status", "pi", "f_m", "f_c", "iterations",
                                                  "nodes", "T")}
        for p in paper_rows:
            if id(p) not in used:
                body.append(["", "", "", "", "", "", "", "", "", p["solver"], fmt(p.get("pi")),
                             fmt_e(p.get("f_m")), fmt_e(p.get("f_c"))])
        src = spec.paper.get("true_pi_source", "")
        out = [header(spec, f"{spec.name}: " + (spec.description or "metrics per backend")),
               (f"PI − true: relative difference from the converged value {true_pi:.9g}"
                + (f" ({src})" if src else "") + ".\n\n") if true_pi else "",
               md_table(["backend", "start", "N", "status", "PI", "PI/true − 1", "‖fᵐ‖", "‖fᶜ‖",
                         "iterations", "paper solver", "paper PI", "paper ‖fᵐ‖", "paper ‖fᶜ‖"],
                        body)]
        write_table(outdir, "".join(out))
        return summary
