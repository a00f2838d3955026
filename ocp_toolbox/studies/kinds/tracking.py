"""What the closed-loop kinds (``experiments``, ``disturbance``, ``friction_model``) share: their
file format, their cases and the plan each case tracks.

A tracking study file names one problem file and how to plan and track on it::

    kind = "experiments"               # or "disturbance", "friction_model"
    description = "..."
    problem = "problems/two_link.toml" # relative to the study file
    backend = "qhfe"                   # the planner (default: the problem's solver.backend)
    nodes = 60                         # its resolution (default: the problem's)
    continuation_start = 1.0           # also plan by continuation in T from this horizon ...
    continuation_step = 0.05           # ... in steps <= this; the better plan is tracked
    out = "../results/experiments"     # results directory, relative to the study file
                                       # (default: <--out>/<name>)
    [plant]                            # merged over the problem file's [plant] (sub-tables
    [controller]                       # key by key), then validated as there
    ... the kind's own keys ([[experiment]] tables, bounds, viscous: see each kind)

Each case of such a study is one plan and what is tracked on it; its problem is the problem
file with the merged ``[plant]``/``[controller]`` tables and the case's boundary values as
overrides, so that the case id follows every table the case uses. The plan is the better of the
cold start and the continuation in T (:func:`ocp_toolbox.tracking.plan_best_of`'s rule,
:func:`ocp_toolbox.extremals.pick`); the row's status and PI are that plan's.
"""
from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...errors import ConfigError, InputError
from ...validate import as_float, as_int, as_str, as_vector, check_keys, require_table
from ..results import solution_columns
from ..spec import Case, StudySpec, problem_file
from .base import StudyKind

COMMON_KEYS = ("kind", "name", "description", "problem", "backend", "nodes", "out",
               "continuation_start", "continuation_step", "plant", "controller")
EXPERIMENT_KEYS = ("name", "T", "qT", "q0", "v0", "vT", "paper", "reference_pi")


def merged_tables(problem_data: Mapping, study: Mapping) -> dict:
    """The problem file's [plant] and [controller] with the study's keys over them (one level of
    sub-tables merged key by key, as [plant.disturbance])."""
    out = {}
    for key in ("plant", "controller"):
        base = copy.deepcopy(dict(problem_data.get(key, {})))
        for k, v in dict(study.get(key, {})).items():
            base[k] = ({**base[k], **v} if isinstance(v, Mapping) and
                       isinstance(base.get(k), Mapping) else v)
        if base or key in study:
            out[key] = base
    return out


def check_experiments(data: Mapping, src: str) -> list[dict]:
    """The ``[[experiment]]`` tables: name, T, qT, q0, v0, vT, paper = {...}, reference_pi."""
    exps = data.get("experiment")
    if not isinstance(exps, list) or not exps:
        raise ConfigError("expected at least one [[experiment]] table", src, "experiment")
    out = []
    for i, e in enumerate(exps):
        sec = f"experiment[{i}]"
        e = dict(require_table(e, src, sec))
        check_keys(e, EXPERIMENT_KEYS, src, sec)
        if "T" not in e:
            raise ConfigError("missing key", src, f"{sec}.T")
        e["T"] = as_float(e["T"], src, f"{sec}.T", positive=True)
        for key in ("qT", "q0", "v0", "vT"):
            if key in e:
                e[key] = as_vector(e[key], src, f"{sec}.{key}").tolist()
        if "paper" in e:
            paper = require_table(e["paper"], src, f"{sec}.paper")
            e["paper"] = {k: as_float(v, src, f"{sec}.paper.{k}") for k, v in paper.items()}
        if "reference_pi" in e:
            e["reference_pi"] = as_float(e["reference_pi"], src, f"{sec}.reference_pi",
                                         positive=True)
        e["name"] = str(e.get("name", i + 1))
        e["index"] = i
        out.append(e)
    return out


class TrackingKind(StudyKind):
    """Base of the closed-loop kinds: the format above; subclasses add ``own_keys``,
    ``check`` (their keys into ``spec.analysis``) and ``case_points``."""

    file_format = "tracking"
    own_keys: tuple[str, ...] = ()

    # -- the file -------------------------------------------------------------------------------
    @classmethod
    def parse(cls, data: Mapping, path: Path, name: str):
        from ...backends import BACKENDS, backend_class
        src = str(path)
        check_keys(data, COMMON_KEYS + cls.own_keys, src, "")
        description = as_str(data.get("description", ""), src, "description")
        file = problem_file(data, "problem", src, path.parent)
        study = cls._study_tables(data, src, path.parent)
        from ...config import read_toml
        base = read_toml(file)
        backend = as_str(data.get("backend", base.get("solver", {}).get("backend", "chfe")),
                         src, "backend")
        backend_class(backend, src, "backend")
        analysis = {"file": str(file), "tables": merged_tables(base, study),
                    "study_tables": sorted(study), "backend": backend}
        if "nodes" in data:
            analysis["nodes"] = as_int(data["nodes"], src, "nodes", minimum=1)
        for key in ("continuation_start", "continuation_step"):
            if key in data:
                analysis[key] = as_float(data[key], src, key, positive=True)
        cls.check(data, src, analysis)
        out = (Path(os.path.normpath(path.parent / as_str(data["out"], src, "out")))
               if "out" in data else None)
        spec = StudySpec(name=name, source=path, kind=cls.name, kind_class=cls,
                         description=description,
                         backends=(backend,), starts=("cold",), analysis=analysis, out=out)
        problem = cls.case_problem(spec, {})
        analysis["nodes"] = (analysis.get("nodes") or problem.solver.nodes_for(backend)
                             or BACKENDS[backend].default_nodes)
        analysis["setup"] = cls.describe_setup(spec, problem)
        return spec

    @classmethod
    def _study_tables(cls, data, src, base_dir: Path) -> dict:
        """The study's [plant]/[controller], checked with errors naming the study file; a
        [plant.robot] path made absolute (it is relative to the study file)."""
        from ...tracking.tables import validate_controller_table, validate_plant_table
        study = {}
        for key, check in (("plant", validate_plant_table),
                           ("controller", validate_controller_table)):
            if key in data:
                table = dict(require_table(data[key], src, key))
                robot = table.get("robot")
                if isinstance(robot, Mapping) and isinstance(robot.get("path"), str):
                    table["robot"] = dict(robot, path=str((base_dir / robot["path"]).resolve()))
                check(table, src, base_dir)
                study[key] = table
        return study

    @classmethod
    def check(cls, data: Mapping, src: str, analysis: dict) -> None:
        """Check the kind's own keys into ``analysis``."""

    # -- cases ------------------------------------------------------------------------------------
    @classmethod
    def case_points(cls, spec) -> list[tuple[str, dict, dict]]:
        """(group, boundary and model overrides, extra parameters) of every case."""
        raise NotImplementedError

    @classmethod
    def overrides(cls, spec, changes: Mapping) -> dict:
        over = {k: copy.deepcopy(v) for k, v in spec.analysis["tables"].items()}
        over.update(changes)
        return over

    @classmethod
    def case_problem(cls, spec, changes: Mapping):
        """The problem of a case, its tables checked against the model (the study's tables
        name the study file in errors)."""
        import dataclasses
        from ...tracking.controller import Controller
        from ...tracking.plant import Plant
        from .. import problems
        src = str(spec.source)
        try:
            problem = problems.load(spec.analysis["file"], cls.overrides(spec, changes))
        except InputError as exc:
            raise ConfigError(str(exc), src, "problem") from None
        tables = dict(problem.tables)
        for key in spec.analysis["study_tables"]:
            if key in tables:
                tables[key] = dict(tables[key], source=src)
        problem = dataclasses.replace(problem, tables=tables)
        plant = Plant.from_problem(problem)
        Controller.from_problem(problem, plant)
        return problem

    @classmethod
    def expand(cls, spec) -> list:
        from ..expand import case_hash
        from ..problems import problem_hash
        a = spec.analysis
        cases = []
        for i, (group, changes, extra) in enumerate(cls.case_points(spec)):
            problem = cls.case_problem(spec, changes)
            over = cls.overrides(spec, changes)
            extra = dict(extra, continuation=[a.get("continuation_start"),
                                              a.get("continuation_step")])
            qT = None if problem.is_ivp else tuple(float(v) for v in problem.boundary.qT)
            ident = [problem_hash(a["file"], over, problem), a["backend"], problem.T, qT,
                     a["nodes"], "cold", {}, extra]
            cases.append(Case(case_id=case_hash(ident), order=i, group=group,
                              problem=problem.name, problem_file=a["file"],
                              overrides=json.dumps(over, sort_keys=True), backend=a["backend"],
                              T=float(problem.T), qT=qT, nodes=a["nodes"], nodes_rule=None,
                              start="cold", options="{}", sort=(i,),
                              extra=json.dumps(extra, sort_keys=True)))
        return cases

    # -- in the worker ----------------------------------------------------------------------------
    @classmethod
    def plan(cls, case, cold, analysis: dict):
        """(the plan's Solution, {"plan_start", "pi_cold", "pi_continuation"}): the better of
        the cold solve and the continuation in T."""
        from ...tracking.planning import candidates_row, plan_by_continuation
        from ...extremals import pick
        cands = [("cold", cold)]
        T0, step = analysis.get("continuation_start"), analysis.get("continuation_step")
        if T0 is not None and step is not None and cold.T > T0 + 1e-12:
            cands.append(("continuation", plan_by_continuation(
                cold.problem, case.backend, case.nodes, T0, step)))
        best = pick([c for _, c in cands])
        sol = cands[best if best is not None else -1][1]
        return sol, candidates_row(sol, cands)

    @classmethod
    def plan_columns(cls, sol) -> dict:
        """The row's columns of the plan's Solution (status, PI, iterations, ...)."""
        cols = solution_columns(sol)
        for key in ("problem", "T", "nodes"):
            cols.pop(key, None)
        return cols

    # -- tables -----------------------------------------------------------------------------------
    @classmethod
    def describe_setup(cls, spec, problem) -> str:
        from ...tracking.controller import Controller
        from ...tracking.plant import Plant
        plant = Plant.from_problem(problem)
        ctrl = Controller.from_problem(problem, plant)
        fmt = lambda a: "(" + ", ".join(f"{v:g}" for v in np.atleast_1d(a)) + ")"
        a = spec.analysis
        return (f"Model {problem.model.name}; planner {a['backend']} (nodes {a['nodes']}); plant "
                f"Coulomb F_C = {fmt(plant.coulomb)} N m (tanh, ε = {plant.coulomb_epsilon:g} "
                f"rad/s), viscous F_v = {fmt(plant.viscous)} N m s/rad; controller Kp = "
                f"{fmt(ctrl.kp)}, Kv = {fmt(ctrl.kv)}, sample {ctrl.sample_time:g} s, hold "
                f"{ctrl.t_hold:g} s, friction compensation "
                f"{'on' if ctrl.friction_compensation else 'off'} (F̂_C = {fmt(ctrl.coulomb)}, "
                f"F̂_v = {fmt(ctrl.viscous)}), feed-forward {ctrl.feedforward}.")

    @classmethod
    def exit_status(cls, rows: list[dict]) -> int:
        """1 when a plan did not converge or a case raised an error (nothing tracked there)."""
        return 1 if any(not r["converged"] for r in rows) else 0

    @staticmethod
    def boundary_changes(e: Mapping) -> dict:
        """The overrides of an [[experiment]]'s boundary values."""
        out = {"boundary.T": float(e["T"])}
        for key in ("qT", "q0", "v0", "vT"):
            if key in e:
                out[f"boundary.{key}"] = list(e[key])
        return out
