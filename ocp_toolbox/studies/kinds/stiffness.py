"""``kind = "stiffness"``: the longest horizon each backend and start solves on the minimal branch.

Writes ``stiffness.png`` (which case converged where) and ``table.md`` (longest T on the
minimal branch per backend and start, and what stopped it, beside the paper's limits). A T
counts as solved when its case converged to the lowest PI found there (the extremal rule of
:mod:`ocp_toolbox.extremals`). ``[paper]``: ``limits``.
"""
from __future__ import annotations

from .. import figures
from .base import StudyKind
from .common import (cost_table, header, limits_section, nodes_text, paper_limits_table,
                     series_split, write_table)


class Stiffness(StudyKind):
    name = "stiffness"
    summary = "longest T solved per backend and start: stiffness.png, table.md"
    paper_keys = ("limits",)

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        spec.analysis = {}
        spec.paper = ({"limits": paper_limits_table(paper["limits"], src)}
                      if "limits" in paper else {})

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        panels = [(e.label, [r for r in rows if r["group"] == e.label]) for e in spec.problems]
        figures.outcome_map(panels, outdir / "stiffness.png", spec.backends, spec.starts,
                            split=series_split(spec))
        out = [header(spec, f"{spec.name}: longest horizon per backend and start")]
        summary = {}
        for e in spec.problems:
            text, lim = limits_section(spec, rows, e)
            cont = e.continuation
            ctext = (f"continuation steps ≤ {cont.max_step:g} s, halved down to {cont.min_step:g} s"
                     if cont.max_step and cont.min_step else "continuation: straight to the next T")
            out.append(f"#### {e.label}\n\nT ∈ {{{', '.join(f'{t:g}' for t in e.T)}}} s. Nodes: "
                       f"{nodes_text(spec, e)}; {ctext}. A T counts as solved when the case "
                       f"converged to the lowest PI found there (within "
                       f"{100 * spec.extremal_rtol:g} %).\n\n" + text + "\n")
            summary[e.label] = lim
        out.append(cost_table(spec, rows))
        write_table(outdir, "".join(out))
        return summary
