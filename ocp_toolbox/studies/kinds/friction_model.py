"""``kind = "friction_model"``: friction in the optimal-control model against online
compensation (the paper's closing hypothesis, Section V-C).

For every ``[[experiment]]``, with a plant that has the viscous friction F_v = ``viscous``
(plus the study's ``[plant]`` table), two cases:

* A: the plan ignores friction (the problem's model); the controller compensates F_v q̇ online;
* B: the plan includes it (``robot.viscous_friction = F_v``, so u_h contains F_v q̇_h); the
  controller compensates no viscous friction (the default rule of ``controller.viscous``).

Reports the PI of both plans and of the applied torques over [0, T]. Since the applied torque of
A is (up to tracking errors) a feasible torque of the friction-aware problem,
``pi_applied_B <= pi_applied_A`` is expected. Writes ``comparison.csv`` and ``comparison.md``.
"""
from __future__ import annotations

from ...errors import ConfigError
from ...io import write_text
from ...validate import as_vector
from ..results import rows_to_csv
from .common import md_table_of, study_path
from .tracking import TrackingKind, check_experiments

_MEASURED = ("pi_input", "pi_applied", "max_tracking_error", "final_error")
COMPARISON = ["experiment", "T", "qT", "plan_status_A", "plan_start_A", "pi_input_A",
              "pi_applied_A", "max_tracking_error_A", "final_error_A", "plan_status_B",
              "plan_start_B", "pi_input_B", "pi_applied_B", "max_tracking_error_B",
              "final_error_B", "saving_percent"]
_MD = [("experiment", "exp.", ""), ("T", "T [s]", "g"), ("qT", "q(T)", ""),
       ("pi_input_A", "PI u_h, A", ".6g"), ("pi_applied_A", "PI applied, A", ".6g"),
       ("pi_input_B", "PI u_h, B", ".6g"), ("pi_applied_B", "PI applied, B", ".6g"),
       ("saving_percent", "saving [%]", ".3g"),
       ("max_tracking_error_A", "max ‖q̃‖∞ A", ".3g"),
       ("max_tracking_error_B", "max ‖q̃‖∞ B", ".3g")]


class FrictionModel(TrackingKind):
    name = "friction_model"
    summary = "friction in the plan against online compensation: comparison.csv, .md"
    own_keys = ("experiment", "viscous")
    columns = (("experiment", "str"), ("variant", "str"), ("plan_start", "str"),
               ("pi_cold", "float"), ("pi_continuation", "float")) + \
        tuple((k, "float") for k in _MEASURED if k != "pi_input") + \
        (("pi_input", "float"), ("tracking", "str"))

    @classmethod
    def check(cls, data, src, analysis) -> None:
        analysis["experiments"] = check_experiments(data, src)
        if "viscous" not in data:
            raise ConfigError("missing key: the plant's viscous friction F_v", src, "viscous")
        fv = as_vector(data["viscous"], src, "viscous", nonnegative=True).tolist()
        analysis["viscous"] = fv
        plant = analysis.setdefault("tables", {}).setdefault("plant", {})
        plant["viscous"] = fv
        if "plant" not in analysis["study_tables"]:
            analysis["study_tables"] = sorted(analysis["study_tables"] + ["plant"])

    @classmethod
    def case_points(cls, spec):
        fv = spec.analysis["viscous"]
        out = []
        for e in spec.analysis["experiments"]:
            for variant in ("A", "B"):
                changes = cls.boundary_changes(e)
                if variant == "B":
                    changes["robot.viscous_friction"] = fv
                out.append((f"{e['name']}/{variant}", changes,
                            {"experiment": e["name"], "variant": variant}))
        return out

    @classmethod
    def measure(cls, case, sol, ref, analysis) -> dict:
        from ...tracking.controller import Controller
        from ...tracking.plan import Plan
        from ...tracking.plant import Plant
        from ...tracking.simulate import simulate
        plan, cands = cls.plan(case, sol, analysis)
        experiment, variant = case.group.split("/")
        out = dict(cls.plan_columns(plan), experiment=experiment, variant=variant, **cands)
        if not plan.converged:
            return out
        problem = plan.problem
        plant = Plant.from_problem(problem)
        res = simulate(Plan.from_solution(plan), problem.model, plant,
                       Controller.from_problem(problem, plant))
        out.update({k: res.metrics[k] for k in _MEASURED}, tracking=res.message)
        return out

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        table = []
        for e in spec.analysis["experiments"]:
            row = {"experiment": e["name"], "T": float(e["T"])}
            for r in rows:
                if r.get("experiment") != e["name"]:
                    continue
                tag = r["variant"]
                row["qT"] = " ".join(f"{v:g}" for v in r["qT"] or ())
                row[f"plan_status_{tag}"] = r["status"]
                row[f"plan_start_{tag}"] = r.get("plan_start")
                if r["converged"]:
                    for k in _MEASURED:
                        row[f"{k}_{tag}"] = r.get(k)
            if row.get("pi_applied_A") and row.get("pi_applied_B") is not None:
                row["saving_percent"] = 100.0 * (1.0 - row["pi_applied_B"] / row["pi_applied_A"])
            table.append(row)
        write_text(outdir / "comparison.csv", rows_to_csv(table, COMPARISON))
        md = [f"# Friction in the model vs online compensation ({study_path(spec)})", "",
              f"Plant viscous friction F_v = {[float(v) for v in spec.analysis['viscous']]} "
              "N m s/rad (assumed). A: plan without friction, F_v q̇ compensated online. B: plan "
              "with F_v in the motion equations (10a) and the Euler–Lagrange control equations, "
              "no online viscous compensation. " + spec.analysis["setup"], "",
              md_table_of(table, _MD), ""]
        write_text(outdir / "comparison.md", "\n".join(md))
        return {"rows": [{k: t.get(k) for k in COMPARISON} for t in table]}
