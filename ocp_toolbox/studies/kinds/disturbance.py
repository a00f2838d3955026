"""``kind = "disturbance"``: Section V-B in simulation, the ultimate bound of the tracking error
against the bound δ_d of an additive disturbance, ‖d(t)‖ ≤ δ_d.

Keys (besides the common ones of :mod:`ocp_toolbox.studies.kinds.tracking`): ``bounds`` (at
least two increasing δ_d, N m), ``window`` (default 1 s: the hold bound is max ‖x‖ over the
last ``window`` seconds of the holding phase), ``reach_from`` (default T/2: the reaching bound
is max ‖x‖ over [reach_from, T]), optionally ``T``, ``qT`` and ``t_hold``; the disturbance
shape comes from ``[plant.disturbance]``. One case per δ_d (the same plan each time). Writes
``bound.csv`` and ``bound.png``.
"""
from __future__ import annotations

import json

import numpy as np

from ...errors import ConfigError
from ...io import write_text
from ...validate import as_float, as_vector
from ..results import rows_to_csv
from .tracking import TrackingKind

BOUND_CSV = ["bound", "shape", "hold_bound", "reach_bound", "ratio_hold", "max_tracking_error",
             "final_error", "status"]


class DisturbanceBound(TrackingKind):
    name = "disturbance"
    summary = "ultimate bound of the tracking error against δ_d (Section V-B): bound.csv, .png"
    own_keys = ("T", "qT", "bounds", "window", "reach_from", "t_hold")
    columns = (("bound", "float"), ("shape", "str"), ("hold_bound", "float"),
               ("reach_bound", "float"), ("ratio_hold", "float"),
               ("max_tracking_error", "float"), ("final_error", "float"),
               ("simulation_status", "int"), ("tracking", "str"))

    @classmethod
    def check(cls, data, src, analysis) -> None:
        bounds = as_vector(data.get("bounds", []), src, "bounds", nonnegative=True)
        if bounds.size < 2 or np.any(np.diff(bounds) <= 0):
            raise ConfigError("expected at least two increasing disturbance bounds", src,
                              "bounds")
        analysis["bounds"] = bounds.tolist()
        for key in ("T", "window", "reach_from", "t_hold"):
            if key in data:
                analysis[key] = as_float(data[key], src, key, positive=key != "reach_from",
                                         nonnegative=key == "reach_from")
        if "qT" in data:
            analysis["qT"] = as_vector(data["qT"], src, "qT").tolist()
        window, t_hold = analysis.get("window", 1.0), analysis.get("t_hold")
        if t_hold is not None and window > t_hold:
            raise ConfigError(f"expected window <= t_hold = {t_hold:g} s, got {window:g}", src,
                              "window")
        if "t_hold" in analysis:
            ctrl = analysis.setdefault("tables", {}).setdefault("controller", {})
            ctrl["t_hold"] = analysis["t_hold"]

    @classmethod
    def case_points(cls, spec):
        a = spec.analysis
        changes = {}
        if "T" in a:
            changes["boundary.T"] = a["T"]
        if "qT" in a:
            changes["boundary.qT"] = list(a["qT"])
        return [("disturbance", changes, {"bound": b, "window": a.get("window", 1.0),
                                          "reach_from": a.get("reach_from")})
                for b in a["bounds"]]

    @classmethod
    def measure(cls, case, sol, ref, analysis) -> dict:
        from ...tracking.controller import Controller
        from ...tracking.plan import Plan
        from ...tracking.plant import Plant
        from ...tracking.simulate import disturbance_bound
        plan, cands = cls.plan(case, sol, analysis)
        out = dict(cls.plan_columns(plan), **cands)
        extra = json.loads(case.extra)
        out["bound"] = extra["bound"]
        if not plan.converged:
            return out
        problem = plan.problem
        plant = Plant.from_problem(problem)
        ctrl = Controller.from_problem(problem, plant)
        r = disturbance_bound(Plan.from_solution(plan), problem.model, plant, ctrl,
                              extra["bound"], extra["window"], extra["reach_from"])
        r["ratio_hold"] = (r["hold_bound"] / r["bound"] if r["bound"] > 0 and
                           r["hold_bound"] is not None else None)
        out.update({k: r[k] for k in ("shape", "hold_bound", "reach_bound", "ratio_hold",
                                      "max_tracking_error", "final_error")},
                   simulation_status=r["status"], tracking=r["message"])
        return out

    @classmethod
    def report(cls, spec, rows, outdir, samples_dir) -> dict:
        from ...plotting import plot_disturbance_bound
        a = spec.analysis
        table = [dict(r, status=r["simulation_status"]) for r in rows
                 if r.get("simulation_status") is not None]
        write_text(outdir / "bound.csv", rows_to_csv(table, BOUND_CSV))
        if table and a.get("plot", True):
            reach = ("reaching: [T/2, T]" if a.get("reach_from") is None
                     else f"reaching: [{a['reach_from']:g}, T]")
            plot_disturbance_bound(table, outdir / "bound.png", a.get("window", 1.0), reach,
                                   rows[0]["T"])
        return {"rows": [{k: t.get(k) for k in BOUND_CSV} for t in table]}
