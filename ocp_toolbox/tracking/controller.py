"""The controller of Section V-A, built from a problem's ``[controller]`` table
(:func:`~ocp_toolbox.tracking.tables.validate_controller_table`).

Control law, at the sample instants t_k = k Δ, held on [t_k, t_k + Δ)::

    τ = ū_h + K_p q̃ + K_v q̃̇               0 ≤ t_k < T     (optimal reaching phase)
    τ = K_p' q̃ − K_v' q̇ + g(q)              T ≤ t_k < T + t_hold   (holding phase, q_h = q(T))
    τ_exp = τ + F̂_C sgn(q̇) + F̂_v q̇         when friction compensation is on

with q̃ = q_h − q and q, q̇ the plant's state measured at t_k (exactly: no noise or quantization).
The paper's switch "0 ≤ t ≤ T / t > T" is sampled by the interval a torque acts on: the sample at
t_k = T starts the holding phase. g = ∇V is the gravity of the *controller's* model (the model
the plan was computed with) and F̂_C, F̂_v the controller's friction estimates. ū_h is the
feed-forward held over the sample:

``feedforward = "average"`` (default)
    the mean of u_h over [t_k, t_k + Δ] (3-point Gauss–Legendre). Holding u_h(t_k) instead lags
    the feed-forward by Δ/2 on average, an O(Δ) torque error that the PD term has to fight; the
    interval mean leaves O(Δ²). ``tests/test_tracking.py`` measures both.
``feedforward = "sample"``
    u_h(t_k), what a platform that reads the torque table at the sample instants applies.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .plant import Plant
from .tables import DEFAULT_SAMPLE_TIME, per_joint


@dataclass(frozen=True, eq=False)
class Controller:
    """The controller of Section V-A: see :func:`validate_controller_table`."""

    kp: np.ndarray
    kv: np.ndarray
    kp_hold: np.ndarray
    kv_hold: np.ndarray
    t_hold: float = 1.0
    sample_time: float = DEFAULT_SAMPLE_TIME
    friction_compensation: bool = False
    coulomb: np.ndarray | None = None
    viscous: np.ndarray | None = None
    coulomb_epsilon: float = 0.0
    feedforward: str = "average"

    @classmethod
    def from_problem(cls, problem, plant: Plant, table: Mapping | None = None) -> "Controller":
        t = dict(problem.tables.get("controller", {}) if table is None else table)
        src = t.get("source", problem.source)
        n = problem.n
        for key in ("kp", "kv"):
            if key not in t:
                raise ConfigError("missing key: the controller's gains have no default (give "
                                  "a number or one value per joint)", src, f"controller.{key}")
        kp = per_joint(t["kp"], n, src, "controller.kp")
        kv = per_joint(t["kv"], n, src, "controller.kv")
        model_fv = (np.zeros(n) if problem.model.viscous_friction is None
                    else np.asarray(problem.model.viscous_friction, float))
        dt = t.get("sample_time", DEFAULT_SAMPLE_TIME)
        if dt > problem.T:      # as `solve --sample` refuses it: no sample would fall in [0, T)
            raise ConfigError(f"expected a sample period <= T = {problem.T:g} s (boundary.T), "
                              f"got {dt:g} s", src, "controller.sample_time")
        ctrl = cls(kp=kp, kv=kv,
                   kp_hold=per_joint(t.get("kp_hold"), n, src, "controller.kp_hold", kp),
                   kv_hold=per_joint(t.get("kv_hold"), n, src, "controller.kv_hold", kv),
                   t_hold=t.get("t_hold", 1.0),
                   sample_time=dt,
                   friction_compensation=t.get("friction_compensation", False),
                   coulomb=per_joint(t.get("coulomb"), n, src, "controller.coulomb",
                                   plant.coulomb),
                   viscous=per_joint(t.get("viscous"), n, src, "controller.viscous",
                                   np.maximum(plant.viscous - model_fv, 0.0)),
                   coulomb_epsilon=t.get("coulomb_epsilon", 0.0),
                   feedforward=t.get("feedforward", "average"))
        ctrl.check_size(problem.T, n, plant.disturbance.terms, src)
        return ctrl

    def check_size(self, T: float, n: int, terms: int = 1, source: str = "<python>") -> None:
        """Refuse at once a simulation of [0, T + t_hold] with an absurd number of samples
        (``t_hold`` = 1e6 s, ``sample_time`` = 1e-9 s): :func:`ocp_toolbox.guards.check_size`
        with the memory the samples hold (inputs, outputs and the result's arrays, about
        (24 n + 12 + 3 n·terms) floats a sample) and a generous 2 ms of integration a sample."""
        from .plan import check_samples
        key = "controller.t_hold" if self.t_hold > 100 * T else "controller.sample_time"
        check_samples(T + self.t_hold, self.sample_time, source, key,
                      8.0 * (24 * n + 12 + 3 * n * terms), 2e-3)


def sample_time_of(problem, default: float = DEFAULT_SAMPLE_TIME) -> float:
    """The ``[controller] sample_time`` of a problem, else ``default``."""
    return float(problem.tables.get("controller", {}).get("sample_time", default))

