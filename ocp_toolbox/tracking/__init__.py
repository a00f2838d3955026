"""Closed-loop tracking of an optimal motion: the control scheme of Section V, in simulation.

A *plan* (q_h, u_h) on [0, T] — a :class:`~ocp_toolbox.solution.Solution` or a file written by
``ocp-toolbox solve --save`` — is fed to a simulated robot (the *plant*) by the controller of
Section V-A, sampled with a zero-order hold as on the paper's platform (2.5 ms).

One concept a module:

* :mod:`.tables` — the ``[plant]`` and ``[controller]`` tables of a problem file (keys,
  defaults, checks; declared in :data:`ocp_toolbox.config.SECTIONS`);
* :mod:`.plant` — the simulated robot: model and parameter errors, friction, disturbance;
* :mod:`.controller` — the control law of Section V-A and its gains;
* :mod:`.plan` — :class:`Plan`, the reference motion, and its CSV/NPZ files;
* :mod:`.simulate` — the closed loop (:func:`simulate`, :func:`track`, the disturbance sweep);
* :mod:`.result` — :class:`TrackingResult` and its measures (``track --json``);
* :mod:`.planning` — the plan from the cold start and by continuation in T, the better kept.

Figures: :func:`ocp_toolbox.plotting.plot_tracking` (Fig. 9). Studies (Table 3 in simulation,
Section V-B, friction in the model) are kinds of the one study runner
(:mod:`ocp_toolbox.studies.kinds`): ``ocp-toolbox study studies/experiments.toml``;
:func:`run_study` and the ``run_*`` functions below run them from Python.

References
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, IEEE Access 9, 104980–105001, 2021,
    Section V (control scheme, eq. 21–28, Table 3, Fig. 9).
"""
from __future__ import annotations

from .controller import Controller, sample_time_of
from .plan import Plan, check_plan_path, load_plan, sample_grid, save_plan
from .planning import plan_best_of, plan_by_continuation
from .plant import Disturbance, Plant, ScaledModel
from .result import TrackingResult
from .simulate import check_plan_fits, disturbance_bound, disturbance_sweep, simulate, track
from .tables import (CONTROLLER_KEYS, DEFAULT_COULOMB_EPSILON, DEFAULT_SAMPLE_TIME,
                     DISTURBANCE_KEYS, FEEDFORWARDS, INTEGRATORS, PLAN_SUFFIXES, PLANT_KEYS,
                     SHAPES, validate_controller_table, validate_plant_table)

#: the study kinds of closed-loop tracking (classes in ocp_toolbox.studies.kinds)
STUDY_KINDS = ("experiments", "disturbance", "friction_model")


def plot_tracking(results, path, titles=None) -> None:
    """Fig. 9's panels (:func:`ocp_toolbox.plotting.plot_tracking`)."""
    from ..plotting import plot_tracking as plot
    plot(results, path, titles)


def load_study(path):
    """Read and check a tracking study file: :func:`ocp_toolbox.studies.load_study`."""
    from ..studies.loader import load_study as load
    return load(path)


def run_study(path, out_dir=None, plot: bool = True, **kwargs) -> dict:
    """Run a tracking study file (any kind of :data:`STUDY_KINDS`) with the study runner.

    ``out_dir``: where its files go (default: the study file's ``out``, else
    ``results/<study name>``). Returns ``{"kind", "rows", "converged", "files"}``: the rows of
    the kind's table (``table3.csv``, ``bound.csv``, ``comparison.csv``)."""
    from ..studies.runner import run_tracking_study
    return run_tracking_study(path, out_dir, plot=plot, **kwargs)


def run_experiments(study, out_dir=None, plot: bool = True) -> dict:
    """Table 3 in simulation (``kind = "experiments"``): :func:`run_study`."""
    return run_study(study, out_dir, plot)


def run_disturbance_study(study, out_dir=None, plot: bool = True) -> dict:
    """Section V-B in simulation (``kind = "disturbance"``): :func:`run_study`."""
    return run_study(study, out_dir, plot)


def run_friction_model_study(study, out_dir=None) -> dict:
    """Friction in the model against online compensation (``kind = "friction_model"``):
    :func:`run_study`."""
    return run_study(study, out_dir)


__all__ = ["Controller", "Disturbance", "Plan", "Plant", "ScaledModel", "TrackingResult",
           "simulate", "track", "disturbance_sweep", "disturbance_bound", "check_plan_fits",
           "plan_by_continuation", "plan_best_of", "save_plan", "load_plan", "check_plan_path",
           "sample_grid", "sample_time_of", "validate_plant_table", "validate_controller_table",
           "plot_tracking", "load_study", "run_study", "run_experiments",
           "run_disturbance_study", "run_friction_model_study", "STUDY_KINDS",
           "DEFAULT_SAMPLE_TIME", "DEFAULT_COULOMB_EPSILON", "PLAN_SUFFIXES", "INTEGRATORS",
           "SHAPES", "FEEDFORWARDS", "PLANT_KEYS", "DISTURBANCE_KEYS", "CONTROLLER_KEYS"]
