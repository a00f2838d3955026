"""``kind = "experiments"``: Section V-C's experiments in simulation, a Table-3-like table.

For every ``[[experiment]]`` (``T``, ``qT``, ``q0``, ``v0``, ``vT``, ``paper = {pi_input,
pi_applied, pi_applied_without_friction}``, ``reference_pi``) of the study: plan with the
study's backend (the better of the cold start and continuation in T from
``continuation_start``), simulate with the study's plant and controller and, when
``compare_without_compensation`` (default true), once more with the friction compensation
switched off. Writes ``table3.csv``, ``table3.md`` and ``fig9.png`` (Fig. 9's panels; the
traces are kept in ``samples/``). File format: :mod:`ocp_toolbox.studies.kinds.tracking`.
"""
from __future__ import annotations

import dataclasses
import json

from ...io import write_text
from ...validate import as_bool
from ..results import rows_to_csv
from .common import md_table_of, study_path
from .tracking import TrackingKind, check_experiments

_MEASURED = ("pi_input", "pi_applied", "pi_applied_without_friction", "pi_applied_hold",
             "max_tracking_error", "rms_tracking_error", "final_error", "max_torque")
_OFF = ("max_tracking_error", "final_error", "pi_applied")
TABLE3 = ["experiment", "T", "qT", "backend", "nodes", "plan_status", "plan_start",
          "pi_cold", "pi_continuation", "pi_input", "reference_pi_input", "paper_pi_input",
          "pi_applied", "paper_pi_applied", "pi_applied_without_friction",
          "paper_pi_applied_without_friction", "pi_applied_hold", "max_tracking_error",
          "rms_tracking_error", "final_error", "max_tracking_error_no_compensation",
          "final_error_no_compensation", "pi_applied_no_compensation", "max_torque"]
_MD = [("experiment", "exp.", ""), ("T", "T [s]", "g"), ("qT", "q(T) [rad]", ""),
       ("pi_input", "PI u_h (ours)", ".6g"), ("reference_pi_input", "PI u_h (reference)", ".6g"),
       ("plan_start", "start", ""), ("pi_continuation", "PI by continuation", ".6g"),
       ("paper_pi_input", "PI u_h (paper)", ".6g"),
       ("pi_applied", "PI applied, with comp. [0,T]", ".6g"),
       ("paper_pi_applied", "(paper)", ".6g"),
       ("pi_applied_without_friction", "PI without comp. term", ".6g"),
       ("paper_pi_applied_without_friction", "(paper)", ".6g"),
       ("max_tracking_error", "max ‖q̃‖∞ [rad]", ".3g"),
       ("final_error", "final ‖q̃‖∞ [rad]", ".3g"),
       ("final_error_no_compensation", "final, comp. off [rad]", ".3g")]


class Experiments(TrackingKind):
    name = "experiments"
    summary = "Table 3 in simulation (Section V-C): table3.csv, table3.md, fig9.png"
    own_keys = ("experiment", "compare_without_compensation")
    columns = (("experiment", "str"), ("plan_start", "str"), ("pi_cold", "float"),
               ("pi_continuation", "float")) + tuple((k, "float") for k in _MEASURED) + \
        tuple((f"{k}_no_compensation", "float") for k in _OFF) + (("tracking", "str"),)
    keeps_samples = True

    @classmethod
    def check(cls, data, src, analysis) -> None:
        analysis["experiments"] = check_experiments(data, src)
        analysis["compare_without_compensation"] = as_bool(
            data.get("compare_without_compensation", True), src, "compare_without_compensation")

    @classmethod
    def case_points(cls, spec):
        return [(e["name"], cls.boundary_changes(e),
                 {"experiment": e["name"],
                  "compare": spec.analysis["compare_without_compensation"]})
                for e in spec.analysis["experiments"]]

    @classmethod
    def measure(cls, case, sol, ref, analysis) -> dict:
        from ...tracking.controller import Controller
        from ...tracking.plan import Plan
        from ...tracking.plant import Plant
        from ...tracking.simulate import simulate
        plan, cands = cls.plan(case, sol, analysis)
        out = dict(cls.plan_columns(plan), experiment=case.group, **cands)
        if not plan.converged:
            return out
        problem = plan.problem
        plant = Plant.from_problem(problem)
        ctrl = Controller.from_problem(problem, plant)
        p = Plan.from_solution(plan)
        res = simulate(p, problem.model, plant, ctrl)
        out.update({k: res.metrics[k] for k in _MEASURED}, tracking=res.message)
        if json.loads(case.extra)["compare"]:
            # with compensation already off, the comparison run is this one
            off = simulate(p, problem.model, plant, dataclasses.replace(
                ctrl, friction_compensation=False)) if ctrl.friction_compensation else res
            out.update({f"{k}_no_compensation": off.metrics[k] for k in _OFF})
        out["samples"] = res.trace()
        return out

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        from ...plotting import plot_tracking
        exps = {e["name"]: e for e in spec.analysis["experiments"]}
        table, traces, titles = [], [], []
        for r in rows:
            e = exps.get(r["group"], {})
            paper = e.get("paper", {})
            table.append(dict(
                r, qT=" ".join(f"{v:g}" for v in r["qT"] or ()), plan_status=r["status"],
                reference_pi_input=e.get("reference_pi"), paper_pi_input=paper.get("pi_input"),
                paper_pi_applied=paper.get("pi_applied"),
                paper_pi_applied_without_friction=paper.get("pi_applied_without_friction")))
            path = samples_dir / f"{r['case_id']}.npz"
            if r["converged"] and path.is_file():
                import numpy as np
                with np.load(path) as z:
                    traces.append({k: z[k] for k in z.files})
                titles.append(f"Experiment {r['group']} (T = {r['T']:g} s)")
        write_text(outdir / "table3.csv", rows_to_csv(table, TABLE3))
        md = [f"# Table 3 in simulation ({study_path(spec)})", "", spec.analysis["setup"], "",
              md_table_of(table, _MD),
              "PI applied: ∫₀ᵀ ½ τ_expᵀ M⁻¹ τ_exp dt over the reaching phase [0, T] (see "
              "ocp_toolbox/tracking/result.py). The paper's row 1 (36.421) is not reproduced by "
              "any method: every backend here finds 32.0009 (results/reference_pi.csv). The "
              "paper's applied PIs come from hardware with unknown friction and gains and are "
              "quoted for the trend only.", ""]
        write_text(outdir / "table3.md", "\n".join(md))
        if traces and spec.analysis.get("plot", True):
            plot_tracking(traces, outdir / "fig9.png", titles)
        return {"rows": [{k: t.get(k) for k in TABLE3} for t in table]}
