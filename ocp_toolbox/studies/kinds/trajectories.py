"""``kind = "trajectories"``: q and u at each T of the sweep (Fig. 5).

For each T, the lowest-PI converged case of ``analysis.backend`` (default: the study's first
backend), on the minimal branch when one is, in the study's order of starts. Writes
``trajectories.png`` (``trajectories_<label>.png`` for several problems) and ``table.md`` (which
case that is, and every case at that T). Keeps ``samples`` (default 201) points of every
converged case in ``samples/<case id>.npz``.
"""
from __future__ import annotations

import numpy as np

from ...errors import ConfigError
from ...validate import as_str
from .. import figures
from ..spec import entry_problem
from .base import StudyKind
from .common import cell, fmt, header, md_table, nodes_text, write_table


class Trajectories(StudyKind):
    name = "trajectories"
    summary = "q and u at each T of the sweep (Fig. 5): trajectories.png, table.md"
    analysis_keys = ("backend",)

    @classmethod
    def validate(cls, spec, analysis, paper) -> None:
        src = str(spec.source)
        spec.paper = {}
        if spec.samples == 0:
            spec.samples = 201
        b = (as_str(analysis["backend"], src, "analysis.backend") if "backend" in analysis
             else spec.backends[0])
        if b not in spec.backends:
            raise ConfigError(f"expected one of the study's backends ({', '.join(spec.backends)})"
                              f", got {b!r}", src, "analysis.backend")
        spec.analysis = {"backend": b}

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        backend = spec.analysis["backend"]
        out = [header(spec, f"{spec.name}: trajectories ({backend}, lowest PI found per T)")]
        summary = {}
        for e in spec.problems:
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
            out.append(f"#### {e.label}\n\nNodes: {nodes_text(spec, e)}.\n\n" + md_table(
                ["T [s]", "plotted start", "N", "PI", "extremal", "all cases at this T"], body))
        write_table(outdir, "".join(out))
        return summary
