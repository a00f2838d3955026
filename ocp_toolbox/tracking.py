"""Closed-loop tracking of an optimal motion: the control scheme of Section V, in simulation.

A *plan* (q_h, u_h) on [0, T] — a :class:`~ocp_toolbox.solution.Solution` or a file written by
``ocp-toolbox solve --save`` — is fed to a simulated robot (the *plant*) by the controller of
Section V-A, sampled with a zero-order hold as on the paper's platform (2.5 ms).

Control law (Section V-A), at the sample instants t_k = k Δ, held on [t_k, t_k + Δ)::

    τ = ū_h + K_p q̃ + K_v q̃̇               0 ≤ t_k < T     (optimal reaching phase)
    τ = K_p' q̃ − K_v' q̇ + g(q)              T ≤ t_k < T + t_hold   (holding phase, q_h = q(T))
    τ_exp = τ + F̂_C sgn(q̇) + F̂_v q̇         when friction compensation is on

with q̃ = q_h − q and q, q̇ the plant's state measured at t_k (exactly: no noise or quantization).
The paper's switch "0 ≤ t ≤ T / t > T" is sampled by the interval a torque acts on: the sample
at t_k = T starts the holding phase.
g = ∇V is the gravity of the *controller's* model (the model the plan was computed with) and
F̂_C, F̂_v the controller's friction estimates. ū_h is the feed-forward held over the sample:

``feedforward = "average"`` (default)
    the mean of u_h over [t_k, t_k + Δ] (3-point Gauss–Legendre). Holding u_h(t_k) instead lags
    the feed-forward by Δ/2 on average, an O(Δ) torque error that the PD term has to fight;
    the interval mean leaves O(Δ²). ``tests/test_tracking.py`` measures both.
``feedforward = "sample"``
    u_h(t_k), what a platform that reads the torque table at the sample instants applies.

Plant (``[plant]``)
    M_p(q) q̈ + C_p q̇ + g_p(q) + F_v,p q̇ + F_C,p tanh(q̇/ε) = τ_exp + d(t)

    The rigid-body part comes from :func:`ocp_toolbox.equations.optimality_conditions` of the
    plant's model (``forward_dynamics``, which already contains its viscous friction F_v,p), so
    it works for every model kind. Parameter errors: ``mass_scale`` s_M and ``potential_scale``
    s_V give M_p = s_M M and V_p = s_V V (so g_p = s_V g); ``[plant.robot]`` replaces the base
    model by any robot table (built by :func:`ocp_toolbox.models.model_from_config`, same dof);
    the scales apply on top.

    Coulomb friction F_C sign(q̇) is discontinuous. The plant uses the smooth model
    F_C tanh(q̇/ε) with ε = ``coulomb_epsilon`` (default 1e-3 rad/s): it reaches 76 % of F_C
    at |q̇| = ε, three orders of magnitude below the peak joint speeds of the paper's
    experiments (2–7 rad/s), and at rest it behaves as a very stiff damper (slope F_C/ε), i.e.
    approximately as stiction: a net force F < F_C only lets the joint creep at
    ε artanh(F/F_C). The resulting ODE is stiff (time constant (M⁻¹)₂₂⁻¹ ε / F_C ≈ 2e-4 s for
    joint 2 of the 2-link arm with F_C = 0.5 N m), which is why the integrator is CVODES (BDF,
    variable order and step) or IDAS, never a fixed-step explicit rule.

    The disturbance d(t) (``[plant.disturbance]``) satisfies ‖d(t)‖₂ ≤ δ_d for all t
    (δ_d = ``bound``), by construction: ``"constant"`` d = δ_d e; ``"sine"``
    d = δ_d e sin(2π f t + φ); ``"random"`` (band-limited, seeded) d_i(t) = δ_d/√n Σ_j a_ij
    sin(2π f_ij t + φ_ij) with a_ij ≥ 0, Σ_j a_ij = 1, f_ij uniform in [0, f_max] and φ_ij
    uniform in [0, 2π), so |d_i| ≤ δ_d/√n. e is ``direction`` normalized (default (1,…,1)/√n).

Integration
    One sample interval is one call of a CasADi integrator (``"cvodes"`` default, or
    ``"idas"``; ``abstol``/``reltol`` default 1e-10) in normalized time s ∈ [0, 1]
    (t = t_k + h s) with the torques as parameters. The controller and the integrator form one
    CasADi function of (state, held torques) per sample, chained over all samples with
    ``mapaccum``: the whole closed loop runs in C++ without Python between samples. The same
    integrator accumulates the cost integrands as quadratures, so the PIs of the applied torques
    are integrated with the integrator's accuracy. If T is not a multiple of Δ, the sample
    interval that contains T is split at T with its torque held (so the quantities over [0, T]
    stay exact).

Measures (:meth:`TrackingResult.to_dict`, ``ocp-toolbox track --json``)
    * ``max_tracking_error`` — max over the sample instants t_k ∈ [0, T] of ‖q_h − q‖∞;
      ``rms_tracking_error`` — (mean over those instants and the joints of q̃²)^½;
    * ``final_error`` — ‖q(T) − q(T + t_hold)‖∞ (q_h(T) = qT);
    * ``pi_input`` — the PI (6) of the plan, ∫₀ᵀ ½ u_hᵀ M⁻¹ u_h dt (the Solution's ``pi``; for a
      plan read from a file, the same integral of the interpolated plan);
    * ``pi_applied`` — ∫₀ᵀ ½ τ_expᵀ M(q)⁻¹ τ_exp dt over the reaching phase [0, T] only, along
      the simulated q(t), with M the controller's model (the metric of ``pi_input``, so the two
      are comparable; it equals the plant's M unless parameter errors are simulated);
    * ``pi_applied_without_friction`` — the same for τ = τ_exp − (F̂_C sgn q̇ + F̂_v q̇), the
      torques with the friction-compensation term subtracted (Table 3, column 4);
    * ``pi_applied_hold`` and ``pi_applied_total`` — the applied PI over (T, T + t_hold] and
      over [0, T + t_hold].

    Why [0, T] for the Table-3 columns: the PI of u_h (column 5) is over [0, T], and the paper's
    column 4 (PI without compensation: 53.9, 75.1, 70.5) is smaller than the holding cost
    ½ g(qT)ᵀ M⁻¹ g(qT) of even a fraction of a second at qT (``pi_applied_hold`` / t_hold
    measures it; ``results/experiments/table3.csv``), so the paper's figures cannot include
    the holding phase.

Plans on file (:func:`save_plan`, :func:`load_plan`)
    ``.csv``: a header row ``t,q1..qn,dq1..dqn,ddq1..ddqn,u1..un`` and one row per sample;
    ``.npz``: arrays ``t`` (K,), ``q``, ``dq``, ``ddq``, ``u`` (n, K) plus metadata. Samples at
    t = 0, Δ, 2Δ, … and T. A plan read back is interpolated by cubic Hermite splines from
    (q, q̇) at the samples (error O(Δ⁴)), q̇ and q̈ by differentiating that spline, and u by a
    not-a-knot cubic spline through the samples (error O(Δ⁴) where u is smooth; the samples
    carry no u̇). Linear interpolation of u would be O(Δ²); with the cubic spline the PI of the
    2-link plan read back agrees to 1e-9 relative (``tests/test_tracking.py::test_plan_round_trip``). q̈ is stored for the hardware only.

Studies (``ocp-toolbox study FILE`` or ``ocp-toolbox track --study FILE``): :func:`run_experiments` (Table 3 in simulation,
``studies/experiments.toml``), :func:`run_disturbance_study` (Section V-B, ultimate bound against
δ_d, ``studies/disturbance.toml``) and :func:`run_friction_model_study` (friction in the plan's
model against online compensation, ``studies/friction_model.toml``).

Status codes of a :class:`TrackingResult`: 0 the simulation reached T + t_hold; 5 the
integrator failed (``message`` says at which sample; the measures then describe the part
simulated and ``pi_*`` are None).

References
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, IEEE Access 9, 104980–105001, 2021,
    Section V (control scheme, eq. 21–28, Table 3, Fig. 9).
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import io as _stdio
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from . import config as _config
from .equations import optimality_conditions
from .errors import ConfigError, InputError
from .io import atomic_path, save_figure, write_text
from .models.base import RobotModel
from .validate import (as_bool, as_float, as_int, as_str, as_vector, check_keys,
                       require_table)

#: the sample period of the paper's platform (Section V), s
DEFAULT_SAMPLE_TIME = 0.0025
#: velocity scale of the plant's smooth Coulomb friction F_C tanh(q̇/ε), rad/s
DEFAULT_COULOMB_EPSILON = 1e-3
PLAN_SUFFIXES = (".csv", ".npz")
INTEGRATORS = ("cvodes", "idas")
SHAPES = ("none", "constant", "sine", "random")
FEEDFORWARDS = ("average", "sample")

PLANT_KEYS = ("robot", "mass_scale", "potential_scale", "coulomb", "viscous", "coulomb_epsilon",
              "disturbance", "q0_offset", "v0_offset", "integrator", "abstol", "reltol")
DISTURBANCE_KEYS = ("shape", "bound", "frequency", "phase", "direction", "seed", "components",
                    "max_frequency")
CONTROLLER_KEYS = ("kp", "kv", "kp_hold", "kv_hold", "t_hold", "sample_time",
                   "friction_compensation", "coulomb", "viscous", "coulomb_epsilon",
                   "feedforward")


# =============================================================================================
# [plant] and [controller] tables
# =============================================================================================
def _scalar_or_vector(value, source, key, **kw) -> np.ndarray:
    """A number (kept as a 0-d array: it applies to every joint) or a list of numbers."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.array(as_float(value, source, key, **kw))
    vec = as_vector(value, source, key, None, **kw)
    if vec.size == 0:
        raise ConfigError("expected a number or a non-empty list of numbers", source, key)
    return vec


def _resize(value: np.ndarray | None, n: int, source: str, key: str,
            default: float | np.ndarray | None = None) -> np.ndarray:
    """Broadcast a validated number to n joints, or check a vector's length."""
    if value is None:
        value = default
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"expected a number or a vector of length {n} (one per joint), got "
                          f"length {arr.size}", source, key)
    return arr.copy()


def validate_plant_table(table: Mapping, source: str, base_dir: Path = Path(".")) -> dict:
    """Validate ``[plant]`` (registered in :data:`ocp_toolbox.config.EXTRA_SECTIONS`).

    Keys (all optional)
    -------------------
    robot : table
        A full robot table (as ``[robot]``) for the plant's base model; default: the problem's
        model (including its ``viscous_friction``).
    mass_scale : float > 0, default 1
        M_plant(q) = mass_scale · M_base(q).
    potential_scale : float >= 0, default 1
        V_plant(q) = potential_scale · V_base(q) (so g scales too).
    coulomb : number or n-vector >= 0, default 0
        Coulomb friction F_C of the plant, N m.
    viscous : number or n-vector >= 0, default: the base model's ``viscous_friction`` (or 0)
        Viscous friction F_v of the plant, N m s/rad.
    coulomb_epsilon : float > 0, default 1e-3
        ε of the smooth Coulomb model F_C tanh(q̇/ε), rad/s.
    disturbance : table
        ``shape`` ("none", "constant", "sine", "random"; default "none" — "constant" if only
        ``bound`` is given), ``bound`` δ_d >= 0 (N m; ‖d(t)‖₂ ≤ δ_d), ``frequency`` (Hz, sine,
        default 1), ``phase`` (rad, default 0), ``direction`` (number or n-vector, not all zero),
        ``seed`` (int, random, default 0), ``components`` (int >= 1, random, default 8),
        ``max_frequency`` (Hz, random, default 5).
    q0_offset, v0_offset : number or n-vector, default 0
        Initial-state error: the plant starts at q_h(0) + q0_offset, q̇_h(0) + v0_offset.
    integrator : "cvodes" | "idas", default "cvodes"
    abstol, reltol : float > 0, default 1e-10

    Vector lengths are checked against the model when the plant is built
    (:meth:`Plant.from_problem`), with the same file-and-key errors.
    """
    check_keys(table, PLANT_KEYS, source, "plant")
    out: dict[str, Any] = {"source": source}
    if "robot" in table:
        from .models import model_from_config
        robot = require_table(table["robot"], source, "plant.robot")
        try:
            out["robot"] = model_from_config(robot, source, Path(base_dir))
        except InputError as exc:
            key = exc.key if (exc.key or "").startswith("plant.") else \
                f"plant.{exc.key}" if exc.key else "plant.robot"
            raise type(exc)(exc.detail, exc.source, key) from None
    if "mass_scale" in table:
        out["mass_scale"] = as_float(table["mass_scale"], source, "plant.mass_scale",
                                     positive=True)
    if "potential_scale" in table:
        out["potential_scale"] = as_float(table["potential_scale"], source,
                                          "plant.potential_scale", nonnegative=True)
    for key in ("coulomb", "viscous"):
        if key in table:
            out[key] = _scalar_or_vector(table[key], source, f"plant.{key}", nonnegative=True)
    if "coulomb_epsilon" in table:
        out["coulomb_epsilon"] = as_float(table["coulomb_epsilon"], source,
                                          "plant.coulomb_epsilon", positive=True)
    for key in ("q0_offset", "v0_offset"):
        if key in table:
            out[key] = _scalar_or_vector(table[key], source, f"plant.{key}")
    if "integrator" in table:
        out["integrator"] = as_str(table["integrator"], source, "plant.integrator",
                                   choices=INTEGRATORS)
    for key in ("abstol", "reltol"):
        if key in table:
            out[key] = as_float(table[key], source, f"plant.{key}", positive=True)
    if "disturbance" in table:
        out["disturbance"] = _validate_disturbance(
            require_table(table["disturbance"], source, "plant.disturbance"), source)
    return out


def _validate_disturbance(table: Mapping, source: str) -> dict:
    sec = "plant.disturbance"
    check_keys(table, DISTURBANCE_KEYS, source, sec)
    out: dict[str, Any] = {}
    if "shape" in table:
        out["shape"] = as_str(table["shape"], source, f"{sec}.shape", choices=SHAPES)
    for key, kw in (("bound", {"nonnegative": True}), ("frequency", {"nonnegative": True}),
                    ("phase", {}), ("max_frequency", {"positive": True})):
        if key in table:
            out[key] = as_float(table[key], source, f"{sec}.{key}", **kw)
    if "direction" in table:
        d = _scalar_or_vector(table["direction"], source, f"{sec}.direction")
        if not np.any(d != 0):
            raise ConfigError("expected a direction that is not zero", source, f"{sec}.direction")
        out["direction"] = d
    if "seed" in table:
        out["seed"] = as_int(table["seed"], source, f"{sec}.seed", minimum=0)
    if "components" in table:
        out["components"] = as_int(table["components"], source, f"{sec}.components", minimum=1)
    if "shape" not in out:
        out["shape"] = "constant" if out.get("bound", 0.0) > 0 else "none"
    return out


def validate_controller_table(table: Mapping, source: str, base_dir: Path = Path(".")) -> dict:
    """Validate ``[controller]`` (registered in :data:`ocp_toolbox.config.EXTRA_SECTIONS`).

    Keys
    ----
    kp, kv : number or n-vector > 0, required for tracking
        The diagonal gains K_p (N m/rad) and K_v (N m s/rad) of Section V-A. There is no
        default: gains that suit one arm destabilize another at a 2.5 ms sample period.
    kp_hold, kv_hold : number or n-vector > 0, default kp, kv
        Gains of the holding phase (the paper allows them to differ).
    t_hold : float >= 0, default 1
        Duration of the holding phase after T, s.
    sample_time : float > 0, default 0.0025
        Controller sample period Δ, s (also the default of ``solve --save --sample``).
    friction_compensation : bool, default false
        Add F̂_C sgn(q̇) + F̂_v q̇ to the torque (Section V-A, τ_exp).
    coulomb : number or n-vector >= 0, default: the plant's Coulomb coefficients
        F̂_C, the compensator's estimate (the paper: previously identified values).
    viscous : number or n-vector >= 0, default: the plant's viscous friction not already in the
        plan's model, max(F_v,plant − F_v,model, 0)
        F̂_v. With friction in the optimal-control model the plan's u_h already contains F_v q̇_h,
        so by default only the remainder is compensated online.
    coulomb_epsilon : float >= 0, default 0
        sgn(v) = sign(v) when 0 (the paper's compensation), tanh(v/ε) otherwise.
    feedforward : "average" | "sample", default "average"
        How u_h is held over a sample (see the module docstring).
    """
    check_keys(table, CONTROLLER_KEYS, source, "controller")
    out: dict[str, Any] = {"source": source}
    for key in ("kp", "kv", "kp_hold", "kv_hold"):
        if key in table:
            out[key] = _scalar_or_vector(table[key], source, f"controller.{key}", positive=True)
    for key in ("coulomb", "viscous"):
        if key in table:
            out[key] = _scalar_or_vector(table[key], source, f"controller.{key}",
                                         nonnegative=True)
    if "t_hold" in table:
        out["t_hold"] = as_float(table["t_hold"], source, "controller.t_hold", nonnegative=True)
    if "sample_time" in table:
        out["sample_time"] = as_float(table["sample_time"], source, "controller.sample_time",
                                      positive=True)
    if "friction_compensation" in table:
        out["friction_compensation"] = as_bool(table["friction_compensation"], source,
                                               "controller.friction_compensation")
    if "coulomb_epsilon" in table:
        out["coulomb_epsilon"] = as_float(table["coulomb_epsilon"], source,
                                          "controller.coulomb_epsilon", nonnegative=True)
    if "feedforward" in table:
        out["feedforward"] = as_str(table["feedforward"], source, "controller.feedforward",
                                    choices=FEEDFORWARDS)
    return out


_config.EXTRA_SECTIONS.setdefault("plant", validate_plant_table)
_config.EXTRA_SECTIONS.setdefault("controller", validate_controller_table)


# =============================================================================================
# plant model, disturbance, plant, controller
# =============================================================================================
@dataclass(frozen=True)
class ScaledModel(RobotModel):
    """A model with M and V of ``base`` scaled: M = s_M M_base, V = s_V V_base.

    Works for every model kind, since it only uses :meth:`RobotModel.mass_matrix` and
    :meth:`RobotModel.potential`. Its own ``viscous_friction`` replaces the base model's.
    """

    base: RobotModel | None = None
    mass_scale: float = 1.0
    potential_scale: float = 1.0

    name = "scaled"

    @property
    def dof(self) -> int:
        return self.base.dof

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.base.joint_names

    def mass_matrix(self, q):
        return self.mass_scale * self.base.mass_matrix(q)

    def potential(self, q):
        return self.potential_scale * self.base.potential(q)

    def _parameter_key(self):
        return (self.base.key, float(self.mass_scale), float(self.potential_scale))


@dataclass(frozen=True, eq=False)
class Disturbance:
    """Additive disturbance d(t) of Section V-B with ‖d(t)‖₂ ≤ ``bound`` for all t.

    See the module docstring for the shapes. :meth:`coefficients` gives the representation
    d_i(t) = c_i + Σ_j A_ij sin(W_ij t + P_ij) used by the simulation.
    """

    shape: str = "none"
    bound: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0
    direction: np.ndarray | None = None
    seed: int = 0
    components: int = 8
    max_frequency: float = 5.0

    @property
    def terms(self) -> int:
        return self.components if self.shape == "random" else 1

    def coefficients(self, n: int):
        """(c (n,), A (n, K), W (n, K), P (n, K))."""
        K = self.terms
        c, A, W, P = np.zeros(n), np.zeros((n, K)), np.zeros((n, K)), np.zeros((n, K))
        if self.shape == "none" or self.bound == 0.0:
            return c, A, W, P
        e = np.ones(n) if self.direction is None else np.asarray(self.direction, float)
        e = np.broadcast_to(e, (n,)).astype(float)
        e = e / np.linalg.norm(e)
        if self.shape == "constant":
            c = self.bound * e
        elif self.shape == "sine":
            A[:, 0] = self.bound * e
            W[:, 0] = 2 * np.pi * self.frequency
            P[:, 0] = self.phase
        else:  # random, band-limited: |d_i| <= bound/sqrt(n), so ||d||_2 <= bound
            rng = np.random.default_rng(self.seed)
            weights = rng.dirichlet(np.ones(K), size=n)
            A = self.bound / math.sqrt(n) * weights
            W = 2 * np.pi * rng.uniform(0.0, self.max_frequency, (n, K))
            P = rng.uniform(0.0, 2 * np.pi, (n, K))
        return c, A, W, P

    def __call__(self, t, n: int) -> np.ndarray:
        """d(t), shape (n, len(t))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c, A, W, P = self.coefficients(n)
        return c[:, None] + np.einsum("ij,ijk->ik", A, np.sin(W[:, :, None] * t + P[:, :, None]))


@dataclass(frozen=True, eq=False)
class Plant:
    """The simulated robot: see :func:`validate_plant_table` for the options."""

    model: RobotModel
    coulomb: np.ndarray
    coulomb_epsilon: float = DEFAULT_COULOMB_EPSILON
    disturbance: Disturbance = field(default_factory=Disturbance)
    q0_offset: np.ndarray | None = None
    v0_offset: np.ndarray | None = None
    integrator: str = "cvodes"
    abstol: float = 1e-10
    reltol: float = 1e-10

    @property
    def viscous(self) -> np.ndarray:
        fv = self.model.viscous_friction
        return np.zeros(self.model.dof) if fv is None else np.asarray(fv, dtype=float)

    @classmethod
    def from_problem(cls, problem, table: Mapping | None = None) -> "Plant":
        """The plant described by ``problem.tables["plant"]`` (or ``table``); the exact model
        without friction or disturbance when there is none."""
        t = dict(problem.tables.get("plant", {}) if table is None else table)
        src = t.get("source", problem.source)
        model = problem.model
        n = model.dof
        base = t.get("robot", model)
        if base.dof != n:
            raise ConfigError(f"the plant's robot has {base.dof} joints, the problem's model "
                              f"{n}", src, "plant.robot")
        viscous = _resize(t.get("viscous"), n, src, "plant.viscous",
                          default=np.zeros(n) if base.viscous_friction is None
                          else np.asarray(base.viscous_friction, float))
        ms, ps = t.get("mass_scale", 1.0), t.get("potential_scale", 1.0)
        base_fv = np.zeros(n) if base.viscous_friction is None else np.asarray(
            base.viscous_friction, float)
        if ms == 1.0 and ps == 1.0 and np.array_equal(viscous, base_fv):
            plant_model = base
        else:
            plant_model = ScaledModel(base=base, mass_scale=ms, potential_scale=ps,
                                      viscous_friction=tuple(float(v) for v in viscous)
                                      if np.any(viscous) else None)
        dist = dict(t.get("disturbance", {}))
        if "direction" in dist:
            dist["direction"] = _resize(dist["direction"], n, src, "plant.disturbance.direction")
        return cls(model=plant_model,
                   coulomb=_resize(t.get("coulomb"), n, src, "plant.coulomb", default=0.0),
                   coulomb_epsilon=t.get("coulomb_epsilon", DEFAULT_COULOMB_EPSILON),
                   disturbance=Disturbance(**dist),
                   q0_offset=_resize(t.get("q0_offset"), n, src, "plant.q0_offset", 0.0),
                   v0_offset=_resize(t.get("v0_offset"), n, src, "plant.v0_offset", 0.0),
                   integrator=t.get("integrator", "cvodes"),
                   abstol=t.get("abstol", 1e-10), reltol=t.get("reltol", 1e-10))

    def with_disturbance(self, **changes) -> "Plant":
        return dataclasses.replace(self, disturbance=dataclasses.replace(self.disturbance,
                                                                         **changes))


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
        kp = _resize(t["kp"], n, src, "controller.kp")
        kv = _resize(t["kv"], n, src, "controller.kv")
        model_fv = (np.zeros(n) if problem.model.viscous_friction is None
                    else np.asarray(problem.model.viscous_friction, float))
        return cls(kp=kp, kv=kv,
                   kp_hold=_resize(t.get("kp_hold"), n, src, "controller.kp_hold", kp),
                   kv_hold=_resize(t.get("kv_hold"), n, src, "controller.kv_hold", kv),
                   t_hold=t.get("t_hold", 1.0),
                   sample_time=t.get("sample_time", DEFAULT_SAMPLE_TIME),
                   friction_compensation=t.get("friction_compensation", False),
                   coulomb=_resize(t.get("coulomb"), n, src, "controller.coulomb",
                                   plant.coulomb),
                   viscous=_resize(t.get("viscous"), n, src, "controller.viscous",
                                   np.maximum(plant.viscous - model_fv, 0.0)),
                   coulomb_epsilon=t.get("coulomb_epsilon", 0.0),
                   feedforward=t.get("feedforward", "average"))


def sample_time_of(problem, default: float = DEFAULT_SAMPLE_TIME) -> float:
    """The ``[controller] sample_time`` of a problem, else ``default``."""
    return float(problem.tables.get("controller", {}).get("sample_time", default))


# =============================================================================================
# plans
# =============================================================================================
_GAUSS3 = ((0.5 - math.sqrt(0.15), 0.5, 0.5 + math.sqrt(0.15)), (5 / 18, 8 / 18, 5 / 18))


class Plan:
    """A reference motion (q_h, u_h) on [0, T] for the controller.

    Build it with :meth:`from_solution` or :func:`load_plan`. ``q(t, nu)`` gives the ν-th
    derivative (ν = 0, 1, 2) and ``u(t)`` the torque, both (n, len(t)); times are clipped to
    [0, T].
    """

    def __init__(self, T: float, n: int, q_fun, u_fun, *, pi: float | None = None,
                 source: str = "", label: str = "", breakpoints=None):
        self.T = float(T)
        self.n = int(n)
        self._q = q_fun
        self._u = u_fun
        self.pi = pi
        self.source = source
        self.label = label
        self.breakpoints = (np.linspace(0.0, self.T, 201) if breakpoints is None
                            else np.asarray(breakpoints, dtype=float))

    @classmethod
    def from_solution(cls, sol) -> "Plan":
        return cls(sol.T, sol.problem.n, lambda t, nu: sol.q_traj(t, nu),
                   lambda t: sol.u_traj(t, 0), pi=sol.pi,
                   source=f"{sol.backend} solution of {sol.problem.name}",
                   label=f"{sol.problem.name} ({sol.backend}, N = {sol.nodes})",
                   breakpoints=sol.breakpoints)

    def _clip(self, t):
        return np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.T)

    def q(self, t, nu: int = 0) -> np.ndarray:
        return np.asarray(self._q(self._clip(t), nu), dtype=float).reshape(self.n, -1)

    def u(self, t) -> np.ndarray:
        return np.asarray(self._u(self._clip(t)), dtype=float).reshape(self.n, -1)

    def u_mean(self, t0, width: float) -> np.ndarray:
        """Mean of u_h over [t0, t0 + width] (3-point Gauss; u_h(T) beyond T), (n, len(t0))."""
        t0 = np.atleast_1d(np.asarray(t0, dtype=float))
        return sum(w * self.u(t0 + s * width) for s, w in zip(*_GAUSS3))

    def sample(self, dt: float) -> dict[str, np.ndarray]:
        """t = 0, dt, 2 dt, …, T (T always included) and q, q̇, q̈, u there."""
        t = sample_grid(self.T, dt)
        return {"t": t, "q": self.q(t, 0), "dq": self.q(t, 1), "ddq": self.q(t, 2),
                "u": self.u(t)}

    def performance_index(self, model: RobotModel) -> float:
        """∫₀ᵀ ½ u_hᵀ M(q_h)⁻¹ u_h dt of this plan (3-point Gauss on every breakpoint
        interval, refined to at least 400 intervals)."""
        bp = np.unique(np.r_[0.0, np.clip(self.breakpoints, 0, self.T), self.T])
        sub = max(1, math.ceil(400 / (bp.size - 1)))
        fine = np.r_[(bp[:-1, None] + np.diff(bp)[:, None] * np.arange(sub) / sub).ravel(),
                     self.T]
        h = np.diff(fine)
        t = np.concatenate([fine[:-1] + s * h for s in _GAUSS3[0]])
        w = np.concatenate([wi * h for wi in _GAUSS3[1]])
        oc = optimality_conditions(model)
        gamma = oc.map_eval("cost_integrand", self.q(t), self.u(t)).ravel()
        return float(np.sum(w * gamma))


def sample_grid(T: float, dt: float) -> np.ndarray:
    """0, dt, 2 dt, … up to T, with T appended unless it is (to 1e-9 dt) on the grid."""
    k = int(math.floor(T / dt + 1e-9))
    t = np.arange(k + 1) * dt
    if T - t[-1] > 1e-9 * dt:
        return np.r_[t, T]
    t[-1] = T      # T is on the grid: remove the rounding of k * dt
    return t


def check_plan_path(path, key: str = "--save") -> Path:
    path = Path(path)
    if path.suffix.lower() not in PLAN_SUFFIXES:
        raise InputError(f"unknown plan format {path.suffix or '(no ending)'!r}; expected a file "
                         f"ending in {' or '.join(PLAN_SUFFIXES)}", str(path), key)
    return path


def _plan_columns(n: int) -> list[str]:
    return (["t"] + [f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)]
            + [f"ddq{i + 1}" for i in range(n)] + [f"u{i + 1}" for i in range(n)])


def save_plan(plan, path, dt: float = DEFAULT_SAMPLE_TIME) -> dict[str, np.ndarray]:
    """Write a plan (a :class:`Plan` or a converged Solution) sampled every ``dt`` seconds.

    The format follows the file ending (``.csv`` or ``.npz``, see the module docstring); the
    write is atomic. Returns the samples. Raises InputError for another ending or a bad ``dt``.
    """
    path = check_plan_path(path)
    if not isinstance(plan, Plan):
        if not plan.converged:
            raise InputError(f"the solution did not converge ({plan.status_name}); a plan is "
                             "only written for a converged solution", str(path), "--save")
        plan = Plan.from_solution(plan)
    dt = as_float(dt, str(path), "--sample", positive=True)
    if dt > plan.T:
        raise InputError(f"expected a sample period <= T = {plan.T:g} s, got {dt:g}",
                         str(path), "--sample")
    s = plan.sample(dt)
    if path.suffix.lower() == ".csv":
        buf = _stdio.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(_plan_columns(plan.n))
        data = np.vstack([s["t"][None, :], s["q"], s["dq"], s["ddq"], s["u"]]).T
        for row in data:
            writer.writerow([repr(float(v)) for v in row])
        write_text(path, buf.getvalue())
    else:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=s["t"], q=s["q"], dq=s["dq"], ddq=s["ddq"], u=s["u"],
                         T=plan.T, sample_time=dt, pi=np.nan if plan.pi is None else plan.pi,
                         source=np.array(plan.source), label=np.array(plan.label))
    return s


def load_plan(path, n: int | None = None) -> Plan:
    """Read a plan written by :func:`save_plan` (``.csv`` or ``.npz``) and interpolate it:
    cubic Hermite in (q, q̇), cubic spline in u. ``n`` checks the number of joints."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline
    path = check_plan_path(path, "--plan")
    src = str(path)
    if not path.is_file():
        raise InputError("file not found" if not path.exists() else "not a file", src, "--plan")
    if path.suffix.lower() == ".csv":
        try:
            with path.open(newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read: {exc}", src, "--plan") from None
        if len(rows) < 3:
            raise InputError("expected a header row and at least two samples", src, "--plan")
        header = [h.strip() for h in rows[0]]
        m = len(header) - 1
        if m < 4 or m % 4 or header != _plan_columns(m // 4):
            raise InputError("expected the header t,q1..qn,dq1..dqn,ddq1..ddqn,u1..un, got "
                             f"{','.join(header)}", src, "--plan")
        try:
            data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float)
        except ValueError as exc:
            raise InputError(f"expected numbers: {exc}", src, "--plan") from None
        if data.ndim != 2 or data.shape[1] != len(header):
            raise InputError(f"expected {len(header)} columns in every row", src, "--plan")
        k = m // 4
        t, q, dq, ddq, u = (data[:, 0], data[:, 1:1 + k].T, data[:, 1 + k:1 + 2 * k].T,
                            data[:, 1 + 2 * k:1 + 3 * k].T, data[:, 1 + 3 * k:].T)
        label = path.stem
    else:
        try:
            with np.load(path, allow_pickle=False) as z:
                t, q, dq, ddq, u = (np.asarray(z[key], dtype=float)
                                    for key in ("t", "q", "dq", "ddq", "u"))
                label = str(z["label"]) if "label" in z else path.stem
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"not a plan file (arrays t, q, dq, ddq, u): {exc}", src,
                             "--plan") from None
        q, dq, ddq, u = (np.atleast_2d(a) for a in (q, dq, ddq, u))
    if t.ndim != 1 or t.size < 2 or any(a.shape != (q.shape[0], t.size) for a in (q, dq, ddq, u)):
        raise InputError("inconsistent array shapes: expected t (K,) and q, dq, ddq, u (n, K)",
                         src, "--plan")
    if not all(np.all(np.isfinite(a)) for a in (t, q, dq, ddq, u)):
        raise InputError("the plan contains non-finite values", src, "--plan")
    if abs(t[0]) > 1e-12 or np.any(np.diff(t) <= 0):
        raise InputError("expected times strictly increasing from t = 0", src, "--plan")
    if n is not None and q.shape[0] != n:
        raise InputError(f"the plan has {q.shape[0]} joints, the problem's model {n}", src,
                         "--plan")
    spline = CubicHermiteSpline(t, q.T, dq.T, axis=0)
    derivs = (spline, spline.derivative(1), spline.derivative(2))

    def q_fun(tt, nu):
        return derivs[nu](tt).T

    u_spline = CubicSpline(t, u.T, axis=0) if t.size >= 4 else None

    def u_fun(tt):
        if u_spline is None:
            return np.vstack([np.interp(tt, t, ui) for ui in u])
        return u_spline(tt).T

    return Plan(t[-1], q.shape[0], q_fun, u_fun, pi=None, source=src, label=label,
                breakpoints=t)


# =============================================================================================
# simulation
# =============================================================================================
_STEP_CACHE: dict[tuple, ca.Function] = {}
_MAP_CACHE: dict[tuple, ca.Function] = {}


def _step_function(plant: Plant, ctrl_model: RobotModel, K: int) -> ca.Function:
    """One controller sample: (acc, r, th) -> (acc_next, quad).

    acc = [q, q̇, τ_exp, τ] (the state and the torques held), r = [q_h, q̇_h, ū_h, k_p, k_v,
    σ (hold), update, t_k, h] per sample, th = [F̂_C, F̂_v, comp on, ε_c, F_C plant, ε_plant,
    c, A, W, P] constant; quad = [∫ ½ τ_expᵀ M⁻¹ τ_exp, ∫ ½ τᵀ M⁻¹ τ] over the sample.
    """
    n = ctrl_model.dof
    key = (plant.model.key, ctrl_model.key, n, K, plant.integrator, plant.abstol, plant.reltol)
    if key in _STEP_CACHE:
        return _STEP_CACHE[key]
    oc_p = optimality_conditions(plant.model)
    oc_c = optimality_conditions(ctrl_model)
    # --- plant ODE over one sample, normalized time s in [0, 1]
    x = ca.SX.sym("x", 2 * n)
    s = ca.SX.sym("s")
    pp = ca.SX.sym("pp", 2 * n + 2 + n + 1 + n + 3 * n * K)
    tau_exp, tau = pp[:n], pp[n:2 * n]
    t0, h = pp[2 * n], pp[2 * n + 1]
    o = 2 * n + 2
    fc, eps = pp[o:o + n], pp[o + n]
    o += n + 1
    c = pp[o:o + n]
    o += n
    A = ca.reshape(pp[o:o + n * K], n, K)
    W = ca.reshape(pp[o + n * K:o + 2 * n * K], n, K)
    P = ca.reshape(pp[o + 2 * n * K:o + 3 * n * K], n, K)
    t = t0 + h * s
    d = c + ca.sum2(A * ca.sin(W * t + P))
    q, dq = x[:n], x[n:]
    ddq = oc_p.forward_dynamics(q, dq, tau_exp + d - fc * ca.tanh(dq / eps))
    quad = ca.vertcat(oc_c.cost_integrand(q, tau_exp), oc_c.cost_integrand(q, tau))
    dae = {"x": x, "t": s, "p": pp, "ode": h * ca.vertcat(dq, ddq), "quad": h * quad}
    integ = ca.integrator("plant", plant.integrator, dae, 0.0, 1.0,
                          {"abstol": plant.abstol, "reltol": plant.reltol,
                           "max_num_steps": 100000})
    # --- controller (Section V-A) and one sample
    acc = ca.MX.sym("acc", 4 * n)
    r = ca.MX.sym("r", 5 * n + 4)
    th = ca.MX.sym("th", 4 * n + 3 + 3 * n * K)
    xq, xdq = acc[:n], acc[n:2 * n]
    qh, dqh, uff, kp, kv = (r[i * n:(i + 1) * n] for i in range(5))
    sigma, update, tk, hk = r[5 * n], r[5 * n + 1], r[5 * n + 2], r[5 * n + 3]
    fc_hat, fv_hat, comp_on, eps_c = th[:n], th[n:2 * n], th[2 * n], th[2 * n + 1]
    law = uff + kp * (qh - xq) + kv * (dqh - xdq) + sigma * oc_c.gravity(xq)
    sgn = ca.if_else(eps_c > 0, ca.tanh(xdq / ca.fmax(eps_c, 1e-300)), ca.sign(xdq))
    comp = comp_on * (fc_hat * sgn + fv_hat * xdq)
    new_exp, new_tau = law + comp, law
    held_exp = ca.if_else(update > 0.5, new_exp, acc[2 * n:3 * n])
    held_tau = ca.if_else(update > 0.5, new_tau, acc[3 * n:4 * n])
    res = integ(x0=acc[:2 * n], p=ca.vertcat(held_exp, held_tau, tk, hk, th[2 * n + 2:]))
    fun = ca.Function("tracking_step", [acc, r, th],
                      [ca.vertcat(res["xf"], held_exp, held_tau), res["qf"]],
                      ["acc", "r", "th"], ["acc_next", "quad"])
    _STEP_CACHE[key] = fun
    return fun


@dataclass
class TrackingResult:
    """A closed-loop simulation (see the module docstring for the measures).

    Attributes
    ----------
    t : ndarray (K + 1,)
        Sample instants from 0 to T + t_hold (T included).
    q, dq : ndarray (n, K + 1)
        The plant's state at those instants.
    q_ref, dq_ref : ndarray (n, K + 1)
        q_h, q̇_h there (q(T) and 0 in the holding phase).
    tau_exp, tau, u_ff : ndarray (n, K)
        Applied torque, torque without the friction-compensation term and the feed-forward
        held on [t_k, t_k+1) (u_ff = 0 in the holding phase).
    T, t_hold, sample_time : float
    status : int, message : str
        0 simulated to the end, 5 integrator failure.
    pi_input : float or None
    metrics : dict
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_ref: np.ndarray
    dq_ref: np.ndarray
    tau_exp: np.ndarray
    tau: np.ndarray
    u_ff: np.ndarray
    quad: np.ndarray
    T: float
    t_hold: float
    sample_time: float
    status: int = 0
    message: str = ""
    pi_input: float | None = None
    plan: Plan | None = field(default=None, repr=False)
    metrics: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.metrics:
            self.metrics = self._measure()

    @property
    def ok(self) -> bool:
        return self.status == 0

    def state_error(self) -> np.ndarray:
        """x = [q̃; q̃̇] at every sample instant, (2n, K + 1)."""
        return np.vstack([self.q_ref - self.q, self.dq_ref - self.dq])

    def max_state_norm(self, t_from: float, t_to: float | None = None) -> float:
        """max ‖x(t_k)‖₂ over the sample instants in [t_from, t_to] (Section V-B, eq. 25, 28)."""
        t_to = self.t[-1] if t_to is None else t_to
        sel = (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)
        if not np.any(sel):
            return float("nan")
        return float(np.max(np.linalg.norm(self.state_error()[:, sel], axis=0)))

    def _measure(self) -> dict:
        reach = self.t <= self.T + 1e-12
        err = (self.q_ref - self.q)[:, reach]
        starts = self.t[:-1][: self.quad.shape[1]]
        in_reach = starts < self.T - 1e-12
        ok = self.ok
        final = (float(np.max(np.abs(self.q_ref[:, -1] - self.q[:, -1])))
                 if ok else None)
        out = {
            "max_tracking_error": float(np.max(np.abs(err))),
            "rms_tracking_error": float(np.sqrt(np.mean(err ** 2))),
            "max_velocity_error": float(np.max(np.abs((self.dq_ref - self.dq)[:, reach]))),
            "error_at_T": float(np.max(np.abs(err[:, -1]))),
            "final_error": final,
            "pi_input": self.pi_input,
            "pi_applied": float(np.sum(self.quad[0, in_reach])) if ok else None,
            "pi_applied_without_friction": float(np.sum(self.quad[1, in_reach])) if ok else None,
            "pi_applied_hold": float(np.sum(self.quad[0, ~in_reach])) if ok else None,
            "pi_applied_total": float(np.sum(self.quad[0])) if ok else None,
            "max_torque": float(np.max(np.abs(self.tau_exp))) if self.tau_exp.size else 0.0,
        }
        return out

    def to_dict(self) -> dict:
        def num(v):
            if v is None:
                return None
            v = float(v)
            return v if math.isfinite(v) else None
        d = {k: num(v) for k, v in self.metrics.items()}
        d.update({"T": self.T, "t_hold": self.t_hold, "sample_time": self.sample_time,
                  "samples": int(self.t.size - 1), "status_code": self.status,
                  "simulated": self.ok, "message": self.message,
                  "plan": None if self.plan is None else self.plan.source})
        return d

    def summary(self) -> str:
        m = self.metrics
        fmt = lambda v: "n/a" if v is None else f"{v:.6g}"
        return "\n".join([
            f"tracking: T = {self.T:g} s + hold {self.t_hold:g} s, sample {self.sample_time:g} s"
            f" ({self.t.size - 1} samples): {self.message}",
            f"max |q_h - q| on [0, T] = {fmt(m['max_tracking_error'])} rad   rms = "
            f"{fmt(m['rms_tracking_error'])} rad   final |qT - q| = {fmt(m['final_error'])} rad",
            f"PI input u_h = {fmt(m['pi_input'])}   PI applied [0, T] = {fmt(m['pi_applied'])}"
            f"   without friction compensation = {fmt(m['pi_applied_without_friction'])}",
            f"PI applied over the hold = {fmt(m['pi_applied_hold'])}   max |tau| = "
            f"{fmt(m['max_torque'])} N m"])


def simulate(plan: Plan, model: RobotModel, plant: Plant, controller: Controller) -> TrackingResult:
    """Simulate the closed loop of Section V-A on [0, T + t_hold].

    Parameters
    ----------
    plan : Plan
        The reference (q_h, u_h) on [0, T].
    model : RobotModel
        The controller's model: g(q) of the holding phase, and the M of the PIs.
    plant : Plant
    controller : Controller

    The plan's PI (``pi_input`` of the result) is ``plan.pi``, else :meth:`Plan.performance_index`.
    Returns a :class:`TrackingResult`; an integrator failure gives status 5 (never raises).
    """
    n = model.dof
    if plan.n != n or plant.model.dof != n:
        raise InputError(f"the plan has {plan.n} joints, the model {n}, the plant "
                         f"{plant.model.dof}", "<python>", "plan")
    T, dt, t_hold = plan.T, controller.sample_time, controller.t_hold
    grid = sample_grid(T + t_hold, dt)
    near = np.argmin(np.abs(grid - T))
    if abs(grid[near] - T) > 1e-9 * dt:   # split the sample interval that contains T
        grid = np.sort(np.r_[grid, T])
    else:
        grid[near] = T
    starts, h = grid[:-1], np.diff(grid)
    on_sample = np.abs(starts / dt - np.round(starts / dt)) < 1e-9
    update = on_sample.astype(float)          # starts[0] = 0 is a sample
    # the torque of sample t_k acts on [t_k, t_k + Δ): the reaching law while that interval
    # lies in [0, T] (t_k < T), the holding law from t_k = T on — the switch of the
    # continuous-time law at T, sampled. (Holding u_h(T) over [T, T + Δ] would apply the
    # plan's acceleration M q̈_h(T) ≠ 0 past T and start a transient of the holding phase.)
    reach = starts < T - 1e-9 * dt
    qT = plan.q(T)[:, 0]
    qh = np.where(reach, plan.q(starts), qT[:, None])
    dqh = np.where(reach, plan.q(starts, 1), 0.0)
    if controller.feedforward == "average":
        uff = plan.u_mean(starts, dt)
    else:
        uff = plan.u(starts)
    uff = np.where(reach, uff, 0.0)
    kp = np.where(reach, controller.kp[:, None], controller.kp_hold[:, None])
    kv = np.where(reach, controller.kv[:, None], controller.kv_hold[:, None])
    R = np.vstack([qh, dqh, uff, kp, kv, (~reach)[None, :].astype(float), update[None, :],
                   starts[None, :], h[None, :]])
    c, A, W, P = plant.disturbance.coefficients(n)
    K = plant.disturbance.terms
    th = np.r_[controller.coulomb, controller.viscous, float(controller.friction_compensation),
               controller.coulomb_epsilon, plant.coulomb, plant.coulomb_epsilon, c,
               A.ravel(order="F"), W.ravel(order="F"), P.ravel(order="F")]
    x0 = np.r_[plan.q(0.0)[:, 0] + plant.q0_offset, plan.q(0.0, 1)[:, 0] + plant.v0_offset]
    acc0 = np.r_[x0, np.zeros(2 * n)]
    step = _step_function(plant, model, K)
    steps = starts.size
    status, message = 0, f"simulated to t = {grid[-1]:g} s"
    try:
        mkey = (id(step), steps)
        if mkey not in _MAP_CACHE:
            if len(_MAP_CACHE) > 32:
                _MAP_CACHE.clear()
            _MAP_CACHE[mkey] = (step, step.mapaccum("tracking", steps))
        accs, quads = _MAP_CACHE[mkey][1](acc0, R, np.tile(th[:, None], (1, steps)))
        accs, quads = np.array(accs), np.array(quads)
    except RuntimeError:
        accs, quads, status, message = _simulate_stepwise(step, acc0, R, th)
    if accs.shape[1] and not np.all(np.isfinite(accs)):
        bad = int(np.argmax(~np.all(np.isfinite(accs), axis=0)))
        accs, quads = accs[:, :bad], quads[:, :bad]
        status, message = 5, f"non-finite plant state after sample {bad} (t = {starts[bad]:g} s)"
    m = accs.shape[1]
    xs = np.hstack([x0[:, None], accs[:2 * n]])
    qh_all = np.hstack([qh[:, :m], qT[:, None] if m == steps else qh[:, m:m + 1]])
    dqh_all = np.hstack([dqh[:, :m], np.zeros((n, 1)) if m == steps else dqh[:, m:m + 1]])
    if m == steps and T + t_hold == T:  # no holding phase: the last point is q_h(T)
        dqh_all[:, -1] = plan.q(T, 1)[:, 0]
    pi_input = plan.pi if plan.pi is not None else plan.performance_index(model)
    return TrackingResult(t=grid[:m + 1], q=xs[:n], dq=xs[n:], q_ref=qh_all, dq_ref=dqh_all,
                          tau_exp=accs[2 * n:3 * n], tau=accs[3 * n:], u_ff=uff[:, :m],
                          quad=quads, T=T, t_hold=t_hold, sample_time=dt, status=status,
                          message=message, pi_input=pi_input, plan=plan)


def _simulate_stepwise(step, acc0, R, th):
    """Fallback after an integrator error: sample by sample, to report where it failed."""
    accs, quads, acc = [], [], acc0
    for k in range(R.shape[1]):
        try:
            acc, qd = step(acc, R[:, k], th)
        except RuntimeError as exc:
            msg = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else "error"
            return (np.array(accs).T.reshape(acc0.size, -1), np.array(quads).T.reshape(2, -1),
                    5, f"the integrator failed in sample {k} (t = {R[-2, k]:g} s): {msg}")
        acc = np.array(acc).ravel()
        accs.append(acc)
        quads.append(np.array(qd).ravel())
    return np.array(accs).T, np.array(quads).T, 0, "simulated (sample by sample)"


def track(problem, plan: Plan | None = None, backend: str | None = None,
          nodes: int | None = None, plant: Plant | None = None,
          controller: Controller | None = None, **options):
    """Plan (or take ``plan``) and simulate: returns ``(solution or None, result or None)``.

    The plant and controller come from the problem's ``[plant]`` and ``[controller]`` tables
    unless given. When the planner does not converge the result is None (a plan that does not
    solve the problem is not tracked).
    """
    from .api import solve
    plant = plant or Plant.from_problem(problem)
    controller = controller or Controller.from_problem(problem, plant)
    sol = None
    if plan is None:
        sol = solve(problem, backend=backend, nodes=nodes, **options)
        if not sol.converged:
            return sol, None
        plan = Plan.from_solution(sol)
    elif plan.n != problem.n:
        raise InputError(f"the plan has {plan.n} joints, the problem's model {problem.n}",
                         plan.source, "--plan")
    return sol, simulate(plan, problem.model, plant, controller)


# =============================================================================================
# figures
# =============================================================================================
def plot_tracking(results: Sequence[TrackingResult], path, titles: Sequence[str] | None = None):
    """Fig. 9's panels for each result (one row each): q_h vs q; τ_exp vs u_h (with friction
    compensation); τ vs u_h (compensation subtracted). Written atomically."""
    from .plotting import plt
    rows = len(results)
    fig, axes = plt.subplots(rows, 3, figsize=(13, 3.2 * rows), squeeze=False)
    for i, res in enumerate(results):
        n = res.q.shape[0]
        tt = np.linspace(0.0, res.T, 400)
        u_plan = res.plan.u(tt) if res.plan is not None else None
        steps_t = np.r_[res.t[:res.tau.shape[1]], res.t[res.tau.shape[1]]]
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for j in range(n):
            col = colors[j % len(colors)]
            axes[i, 0].plot(res.t, res.q_ref[j], "--", color=col, label=f"q_h{j + 1}")
            axes[i, 0].plot(res.t, res.q[j], color=col, lw=0.9, label=f"q{j + 1}")
            for ax, tau, name in ((axes[i, 1], res.tau_exp, "τ_exp"), (axes[i, 2], res.tau, "τ")):
                ax.stairs(tau[j], steps_t, baseline=None, color=col, lw=0.9,
                          label=f"{name}{j + 1}")
                if u_plan is not None:
                    ax.plot(tt, u_plan[j], "--", color=col, label=f"u_h{j + 1}")
        title = titles[i] if titles else f"T = {res.T:g} s"
        axes[i, 0].set_title(f"{title}: position", fontsize=8)
        axes[i, 1].set_title(f"{title}: torque with friction compensation", fontsize=8)
        axes[i, 2].set_title(f"{title}: torque without friction compensation", fontsize=8)
        axes[i, 0].set_ylabel("q [rad]")
        axes[i, 1].set_ylabel("τ [N m]")
        for ax in axes[i]:
            ax.axvline(res.T, color="0.6", lw=0.7)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


# =============================================================================================
# studies: Table 3, Section V-B, friction in the model
# =============================================================================================
STUDY_KINDS = ("experiments", "disturbance", "friction_model")
_STUDY_KEYS = {
    "common": ("kind", "name", "description", "problem", "backend", "nodes", "out",
               "continuation_start", "continuation_step", "plant", "controller"),
    "experiments": ("experiment", "compare_without_compensation"),
    "disturbance": ("T", "qT", "bounds", "window", "reach_from", "t_hold"),
    "friction_model": ("experiment", "viscous"),
}
_EXPERIMENT_KEYS = ("name", "T", "qT", "q0", "v0", "vT", "paper", "reference_pi")


def load_study(path) -> dict:
    """Read and check a tracking study file (``kind`` = experiments | disturbance |
    friction_model). Relative paths in it are relative to the file's directory."""
    path = Path(path)
    data = _config.read_toml(path)
    src = str(path)
    kind = as_str(data.get("kind", ""), src, "kind", choices=STUDY_KINDS)
    check_keys(data, _STUDY_KEYS["common"] + _STUDY_KEYS[kind], src, "")
    if "problem" not in data:
        raise ConfigError("missing key: the problem file of the study", src, "problem")
    study = dict(data)
    study["source"] = src
    robot = data.get("plant", {}).get("robot") if isinstance(data.get("plant"), Mapping) else None
    if isinstance(robot, Mapping) and isinstance(robot.get("path"), str):
        # relative to the study file, also once merged into the problem file's [plant]
        study["plant"] = dict(data["plant"], robot=dict(
            robot, path=str((path.parent / robot["path"]).resolve())))
    study["problem"] = (path.parent / as_str(data["problem"], src, "problem")).resolve()
    if not study["problem"].is_file():
        raise ConfigError(f"problem file {study['problem']} not found", src, "problem")
    if "out" in data:
        study["out"] = Path(os.path.normpath(path.parent / as_str(data["out"], src, "out")))
    if "backend" in data:
        from .backends import backend_class
        backend_class(as_str(data["backend"], src, "backend"), src, "backend")
    if "nodes" in data:
        as_int(data["nodes"], src, "nodes", minimum=1)
    for key in ("continuation_start", "continuation_step"):
        if key in data:
            as_float(data[key], src, key, positive=True)
    for key, fn in (("plant", validate_plant_table), ("controller", validate_controller_table)):
        if key in data:
            fn(require_table(data[key], src, key), src, path.parent)   # errors name the study
    if kind in ("experiments", "friction_model"):
        exps = data.get("experiment")
        if not isinstance(exps, list) or not exps:
            raise ConfigError("expected at least one [[experiment]] table", src, "experiment")
        for i, e in enumerate(exps):
            sec = f"experiment[{i}]"
            e = require_table(e, src, sec)
            check_keys(e, _EXPERIMENT_KEYS, src, sec)
            if "T" not in e:
                raise ConfigError("missing key", src, f"{sec}.T")
            as_float(e["T"], src, f"{sec}.T", positive=True)
            for key in ("qT", "q0", "v0", "vT"):
                if key in e:
                    as_vector(e[key], src, f"{sec}.{key}")
            if "paper" in e:
                paper = require_table(e["paper"], src, f"{sec}.paper")
                for key, val in paper.items():
                    as_float(val, src, f"{sec}.paper.{key}")
            if "reference_pi" in e:
                as_float(e["reference_pi"], src, f"{sec}.reference_pi", positive=True)
    if kind == "disturbance":
        bounds = as_vector(data.get("bounds", []), src, "bounds", nonnegative=True)
        if bounds.size < 2 or np.any(np.diff(bounds) <= 0):
            raise ConfigError("expected at least two increasing disturbance bounds", src,
                              "bounds")
        for key in ("T", "window", "reach_from", "t_hold"):
            if key in data:
                as_float(data[key], src, key, positive=key != "reach_from",
                         nonnegative=key == "reach_from")
    if kind == "friction_model":
        if "viscous" not in data:
            raise ConfigError("missing key: the plant's viscous friction F_v", src, "viscous")
        as_vector(data["viscous"], src, "viscous", nonnegative=True)
    return study


def _study_problem(study: Mapping, overrides: Mapping | None = None):
    """The study's problem file, with the study's [plant]/[controller] merged over its own."""
    data = _config.read_toml(study["problem"])
    data = _config.apply_overrides(data, overrides)
    merged_from_study = False
    for key in ("plant", "controller"):
        if key in study:
            base = copy.deepcopy(data.get(key, {}))
            for k, v in study[key].items():
                if isinstance(v, Mapping) and isinstance(base.get(k), Mapping):
                    base[k] = {**base[k], **v}
                else:
                    base[k] = v
            data[key] = base
            merged_from_study = True
    problem = _config.problem_from_dict(data, source=str(study["problem"]),
                                        base_dir=Path(study["problem"]).parent,
                                        name=Path(study["problem"]).stem)
    if merged_from_study:  # vector-length errors then name the study file
        tables = dict(problem.tables)
        for key in ("plant", "controller"):
            if key in tables and key in study:
                tables[key] = dict(tables[key], source=study["source"])
        problem = dataclasses.replace(problem, tables=tables)
    return problem


def plan_by_continuation(problem, backend: str | None = None, nodes: int | None = None,
                         T_start: float | None = None, step: float | None = None, **options):
    """Solve ``problem``, marching the horizon from ``T_start`` to T in steps <= ``step``, each
    solve started from the previous solution (time-rescaled); the minimal branch of the
    extremals is followed this way (see shared/reference/README.md). Damped Newton steps
    (``damping = "armijo"``) are used for the backends that have the option.

    Returns the last Solution; if a step fails, that failed Solution, with
    ``info["continuation_failed_at"]`` set.
    """
    from .api import resolve, solve
    T = problem.T
    if T_start is None or step is None or T <= T_start + 1e-12:
        return solve(problem, backend=backend, nodes=nodes, **options)
    cls, _, _ = resolve(problem, backend, nodes, **options)
    if "damping" in cls.option_map() and "damping" not in options:
        options = dict(options, damping="armijo")
    Ts = np.linspace(T_start, T, int(math.ceil((T - T_start) / step - 1e-9)) + 1)
    sol = None
    for Ti in Ts:
        sol = solve(problem.with_horizon(float(Ti)), backend=backend, nodes=nodes, start=sol,
                    **options)
        if not sol.converged:
            sol.info["continuation_failed_at"] = float(Ti)
            return sol
    sol.info["continuation"] = {"T_start": float(T_start), "steps": int(Ts.size - 1)}
    return sol


def plan_best_of(problem, backend: str | None = None, nodes: int | None = None,
                 T_start: float | None = None, step: float | None = None, **options):
    """Solve from the backend's own start ("cold") and, when ``T_start``/``step`` are given,
    by continuation in T (:func:`plan_by_continuation`); return the converged solution with the
    smallest PI and the list of all candidates ``[(start, Solution), ...]``.

    For long horizons (10) has several extremals and neither start is safe alone: on the 2-link
    arm, continuation from T = 1 s to T = 3 s with qT = (1.1, 1.2) ends on an extremal with PI
    17.309 while the cold start finds the minimum 16.863 (``results/experiments/table3.csv``
    lists both). The best of the two is an upper bound of the minimum, not a proof of it.
    """
    from .api import solve
    cands = [("cold", solve(problem, backend=backend, nodes=nodes, **options))]
    if T_start is not None and step is not None and problem.T > T_start + 1e-12:
        cands.append(("continuation", plan_by_continuation(problem, backend, nodes, T_start,
                                                           step, **options)))
    best = None
    for _, c in cands:   # the first converged one, unless a later one is lower by > 1e-8
        if c.converged and (best is None or c.pi < best.pi * (1 - 1e-8)):
            best = c
    return (best if best is not None else cands[-1][1]), cands


def _experiment_problem(problem, e: Mapping, source: str = "<study>"):
    changes = {"T": float(e["T"])}
    for key in ("qT", "q0", "v0", "vT"):
        if key in e:
            changes[key] = as_vector(e[key], source, f"experiment.{key}", problem.n)
    return problem.with_boundary(**changes)


def _candidates(best, cands) -> dict:
    """Which start gave the plan, and the PI each start reached (None: not converged)."""
    out = {"plan_start": next(name for name, c in cands if c is best)}
    for name, c in cands:
        out[f"pi_{name}"] = c.pi if c.converged else None
    return out


def _md_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    head = "| " + " | ".join(c[1] for c in columns) + " |\n"
    head += "|" + "|".join("---" for _ in columns) + "|\n"
    body = ""
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key)
            cells.append("n/a" if v is None or (isinstance(v, float) and not math.isfinite(v))
                         else (format(v, fmt) if fmt else str(v)))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def _write_csv(path, rows: list[dict], columns: list[str]) -> None:
    buf = _stdio.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r.get(c) is None else (repr(float(r[c])) if isinstance(
            r[c], (float, np.floating)) else r[c]) for c in columns])
    write_text(path, buf.getvalue())


def run_experiments(study, out_dir=None, plot: bool = True) -> dict:
    """Section V-C's experiments in simulation: a Table-3-like table.

    For every ``[[experiment]]`` (T, qT, …) of the study: plan with the study's backend (by
    continuation in T from ``continuation_start`` when given), simulate with the study's plant
    and controller, and, when ``compare_without_compensation`` (default true), once more with
    the friction compensation switched off. Writes ``table3.csv``, ``table3.md`` and (``plot``)
    ``fig9.png`` in ``out_dir`` (default: the study's ``out``), atomically.

    Returns ``{"rows": [...], "converged": bool, "files": [...]}``.
    """
    study = load_study(study) if not isinstance(study, Mapping) else study
    base = _study_problem(study)
    plant = Plant.from_problem(base)
    ctrl = Controller.from_problem(base, plant)
    rows, results, titles = [], [], []
    all_ok = True
    for i, e in enumerate(study["experiment"]):
        name = str(e.get("name", i + 1))
        prob = _experiment_problem(base, e, study['source'])
        sol, cands = plan_best_of(prob, study.get("backend"), study.get("nodes"),
                                  study.get("continuation_start"),
                                  study.get("continuation_step"))
        paper = e.get("paper", {})
        row = {"experiment": name, "T": prob.T, "qT": " ".join(f"{v:g}" for v in prob.boundary.qT),
               "backend": sol.backend, "nodes": sol.nodes, "plan_status": sol.status_name,
               "reference_pi_input": e.get("reference_pi"),
               "paper_pi_input": paper.get("pi_input"),
               "paper_pi_applied": paper.get("pi_applied"),
               "paper_pi_applied_without_friction": paper.get("pi_applied_without_friction")}
        row.update(_candidates(sol, cands))
        if not sol.converged:
            all_ok = False
            row["message"] = sol.message
            rows.append(row)
            continue
        plan = Plan.from_solution(sol)
        res = simulate(plan, prob.model, plant, ctrl)
        m = res.metrics
        row.update({k: m[k] for k in ("pi_input", "pi_applied", "pi_applied_without_friction",
                                      "pi_applied_hold", "max_tracking_error",
                                      "rms_tracking_error", "final_error", "max_torque")})
        if study.get("compare_without_compensation", True):
            # with compensation already off, the comparison run is this one
            off = simulate(plan, prob.model, plant, dataclasses.replace(
                ctrl, friction_compensation=False)) if ctrl.friction_compensation else res
            for k in ("max_tracking_error", "final_error", "pi_applied"):
                row[f"{k}_no_compensation"] = off.metrics[k]
        row["message"] = res.message
        rows.append(row)
        results.append(res)
        titles.append(f"Experiment {name} (T = {prob.T:g} s)")
    out = Path(out_dir) if out_dir is not None else Path(study.get("out", "results/experiments"))
    cols = ["experiment", "T", "qT", "backend", "nodes", "plan_status", "plan_start",
            "pi_cold", "pi_continuation", "pi_input",
            "reference_pi_input", "paper_pi_input", "pi_applied", "paper_pi_applied",
            "pi_applied_without_friction", "paper_pi_applied_without_friction",
            "pi_applied_hold", "max_tracking_error", "rms_tracking_error", "final_error",
            "max_tracking_error_no_compensation", "final_error_no_compensation",
            "pi_applied_no_compensation", "max_torque"]
    _write_csv(out / "table3.csv", rows, cols)
    md = [f"# Table 3 in simulation ({study['source']})", "",
          _describe_setup(base, plant, ctrl, study), "",
          _md_table(rows, [("experiment", "exp.", ""), ("T", "T [s]", "g"),
                           ("qT", "q(T) [rad]", ""),
                           ("pi_input", "PI u_h (ours)", ".6g"),
                           ("reference_pi_input", "PI u_h (reference)", ".6g"),
                           ("plan_start", "start", ""),
                           ("pi_continuation", "PI by continuation", ".6g"),
                           ("paper_pi_input", "PI u_h (paper)", ".6g"),
                           ("pi_applied", "PI applied, with comp. [0,T]", ".6g"),
                           ("paper_pi_applied", "(paper)", ".6g"),
                           ("pi_applied_without_friction", "PI without comp. term", ".6g"),
                           ("paper_pi_applied_without_friction", "(paper)", ".6g"),
                           ("max_tracking_error", "max ‖q̃‖∞ [rad]", ".3g"),
                           ("final_error", "final ‖q̃‖∞ [rad]", ".3g"),
                           ("final_error_no_compensation", "final, comp. off [rad]", ".3g")]),
          "PI applied: ∫₀ᵀ ½ τ_expᵀ M⁻¹ τ_exp dt over the reaching phase [0, T] (see "
          "ocp_toolbox/tracking.py). The paper's row 1 (36.421) is not reproduced by any "
          "method; 32.0009 is the minimum (shared/reference/README.md). The paper's applied "
          "PIs come from hardware with unknown friction and gains and are quoted for the "
          "trend only.", ""]
    write_text(out / "table3.md", "\n".join(md))
    files = [str(out / "table3.csv"), str(out / "table3.md")]
    if plot and results:
        plot_tracking(results, out / "fig9.png", titles)
        files.append(str(out / "fig9.png"))
    return {"rows": rows, "converged": all_ok, "files": files}


def _describe_setup(problem, plant: Plant, ctrl: Controller, study) -> str:
    fmt = lambda a: "(" + ", ".join(f"{v:g}" for v in np.atleast_1d(a)) + ")"
    return (f"Model {problem.model.name}; planner {study.get('backend', problem.solver.backend)}"
            f" (nodes {study.get('nodes', problem.solver.nodes)}); plant Coulomb F_C = "
            f"{fmt(plant.coulomb)} N m (tanh, ε = {plant.coulomb_epsilon:g} rad/s), viscous "
            f"F_v = {fmt(plant.viscous)} N m s/rad; controller Kp = {fmt(ctrl.kp)}, Kv = "
            f"{fmt(ctrl.kv)}, sample {ctrl.sample_time:g} s, hold {ctrl.t_hold:g} s, friction "
            f"compensation {'on' if ctrl.friction_compensation else 'off'} (F̂_C = "
            f"{fmt(ctrl.coulomb)}, F̂_v = {fmt(ctrl.viscous)}), feed-forward {ctrl.feedforward}.")


def disturbance_sweep(plan: Plan, model: RobotModel, plant: Plant, controller: Controller,
                      bounds: Sequence[float], window: float = 1.0,
                      reach_from: float | None = None) -> list[dict]:
    """The ultimate bound of the state error x = [q̃; q̃̇] against the disturbance bound δ_d.

    For each δ_d in ``bounds`` the closed loop is simulated with the plant's disturbance shape
    scaled to that bound, and two measured bounds are reported (Section V-B):

    * ``hold_bound`` — max ‖x(t_k)‖₂ over the last ``window`` seconds of the holding phase,
      [T + t_hold − window, T + t_hold] (the set of eq. 28);
    * ``reach_bound`` — max ‖x(t_k)‖₂ over [reach_from, T] (eq. 25; default reach_from = T/2).
    """
    T, t_end = plan.T, plan.T + controller.t_hold
    if window > controller.t_hold:
        raise InputError(f"expected window <= t_hold = {controller.t_hold:g} s, got {window:g}",
                         "<python>", "window")
    reach_from = 0.5 * T if reach_from is None else reach_from
    shape = plant.disturbance.shape if plant.disturbance.shape != "none" else "constant"
    rows = []
    for delta in bounds:
        p = plant.with_disturbance(shape=shape, bound=float(delta))
        res = simulate(plan, model, p, controller)
        rows.append({"bound": float(delta), "shape": shape,
                     "hold_bound": res.max_state_norm(t_end - window, t_end) if res.ok else None,
                     "reach_bound": res.max_state_norm(reach_from, T) if res.ok else None,
                     "max_tracking_error": res.metrics["max_tracking_error"],
                     "final_error": res.metrics["final_error"],
                     "status": res.status, "message": res.message})
    return rows


def run_disturbance_study(study, out_dir=None, plot: bool = True) -> dict:
    """Section V-B in simulation: writes ``bound.csv`` and ``bound.png`` (atomically).

    The study file gives ``bounds`` (δ_d values, N m), ``window`` (default 1 s),
    ``reach_from`` (default T/2), optionally ``T``, ``qT``, ``t_hold`` and the disturbance shape
    in ``[plant.disturbance]``.
    """
    study = load_study(study) if not isinstance(study, Mapping) else study
    overrides = {}
    if "T" in study:
        overrides["boundary.T"] = float(study["T"])
    if "qT" in study:
        overrides["boundary.qT"] = list(study["qT"])
    if "t_hold" in study:
        overrides["controller.t_hold"] = float(study["t_hold"])
    prob = _study_problem(study, overrides)
    plant = Plant.from_problem(prob)
    ctrl = Controller.from_problem(prob, plant)
    sol, _ = plan_best_of(prob, study.get("backend"), study.get("nodes"),
                          study.get("continuation_start"), study.get("continuation_step"))
    out = Path(out_dir) if out_dir is not None else Path(study.get("out", "results/disturbance"))
    if not sol.converged:
        return {"rows": [], "converged": False, "files": [], "message": sol.message}
    plan = Plan.from_solution(sol)
    rows = disturbance_sweep(plan, prob.model, plant, ctrl, study["bounds"],
                             float(study.get("window", 1.0)), study.get("reach_from"))
    for r in rows:
        r["ratio_hold"] = r["hold_bound"] / r["bound"] if r["bound"] > 0 and r["hold_bound"] \
            is not None else None
    _write_csv(out / "bound.csv", rows, ["bound", "shape", "hold_bound", "reach_bound",
                                         "ratio_hold", "max_tracking_error", "final_error",
                                         "status"])
    files = [str(out / "bound.csv")]
    if plot:
        from .plotting import plt
        fig, ax = plt.subplots(figsize=(6, 4))
        b = np.array([r["bound"] for r in rows])
        for key, label in (("hold_bound", f"holding: last {study.get('window', 1.0):g} s"),
                           ("reach_bound", "reaching: [T/2, T]" if "reach_from" not in study
                            else f"reaching: [{study['reach_from']:g}, T]")):
            ax.plot(b, [np.nan if r[key] is None else r[key] for r in rows], "o-", label=label)
        ax.set_xlabel("disturbance bound δ_d [N m]")
        ax.set_ylabel("max ‖x‖₂, x = [q̃; q̃̇]")
        ax.set_title(f"Section V-B: ultimate bound vs δ_d ({rows[0]['shape']}), T = "
                     f"{prob.T:g} s", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, out / "bound.png", dpi=120)
        plt.close(fig)
        files.append(str(out / "bound.png"))
    return {"rows": rows, "converged": True, "files": files}


def run_friction_model_study(study, out_dir=None) -> dict:
    """Friction in the optimal-control model vs online compensation (Section V-C's hypothesis).

    For every experiment, with a plant that has the viscous friction F_v = ``viscous`` (plus the
    study's [plant] table):

    * plan A ignores friction (the problem's model); the controller compensates F_v q̇ online;
    * plan B includes it (``robot.viscous_friction = F_v``, so u_h contains F_v q̇_h); the
      controller compensates no viscous friction (the default rule of ``controller.viscous``).

    Reports the PI of both plans and of the applied torques over [0, T]. Since the applied
    torque of A is (up to tracking errors) a feasible torque of the friction-aware problem,
    ``pi_applied_B <= pi_applied_A`` is expected. Writes ``comparison.csv`` and ``.md``.
    """
    study = load_study(study) if not isinstance(study, Mapping) else study
    fv = list(np.asarray(study["viscous"], dtype=float))
    plant_tab = dict(study.get("plant", {}), viscous=fv)
    st = dict(study, plant=plant_tab)
    prob_a = _study_problem(st)
    prob_b = _study_problem(st, {"robot.viscous_friction": fv})
    plant_a, plant_b = Plant.from_problem(prob_a), Plant.from_problem(prob_b)
    ctrl_a = Controller.from_problem(prob_a, plant_a)
    ctrl_b = Controller.from_problem(prob_b, plant_b)
    rows, all_ok = [], True
    for i, e in enumerate(study["experiment"]):
        name = str(e.get("name", i + 1))
        row = {"experiment": name, "T": float(e["T"])}
        for tag, prob, plant, ctrl in (("A", prob_a, plant_a, ctrl_a),
                                       ("B", prob_b, plant_b, ctrl_b)):
            p = _experiment_problem(prob, e, study['source'])
            row["qT"] = " ".join(f"{v:g}" for v in p.boundary.qT)
            sol, cands = plan_best_of(p, study.get("backend"), study.get("nodes"),
                                      study.get("continuation_start"),
                                      study.get("continuation_step"))
            row[f"plan_status_{tag}"] = sol.status_name
            row[f"plan_start_{tag}"] = _candidates(sol, cands)["plan_start"]
            if not sol.converged:
                all_ok = False
                continue
            res = simulate(Plan.from_solution(sol), p.model, plant, ctrl)
            for k in ("pi_input", "pi_applied", "max_tracking_error", "final_error"):
                row[f"{k}_{tag}"] = res.metrics[k]
        if row.get("pi_applied_A") and row.get("pi_applied_B") is not None:
            row["saving_percent"] = 100.0 * (1.0 - row["pi_applied_B"] / row["pi_applied_A"])
        rows.append(row)
    out = Path(out_dir) if out_dir is not None else Path(study.get("out",
                                                                   "results/friction_model"))
    cols = ["experiment", "T", "qT", "plan_status_A", "plan_start_A", "pi_input_A",
            "pi_applied_A", "max_tracking_error_A", "final_error_A", "plan_status_B",
            "plan_start_B", "pi_input_B",
            "pi_applied_B", "max_tracking_error_B", "final_error_B", "saving_percent"]
    _write_csv(out / "comparison.csv", rows, cols)
    md = [f"# Friction in the model vs online compensation ({study['source']})", "",
          f"Plant viscous friction F_v = {[float(v) for v in fv]} N m s/rad (assumed). "
          "A: plan without friction, "
          "F_v q̇ compensated online. B: plan with F_v in the motion equations (10a) and the "
          "Euler–Lagrange control equations, no online viscous compensation. "
          + _describe_setup(prob_a, plant_a, ctrl_a, study), "",
          _md_table(rows, [("experiment", "exp.", ""), ("T", "T [s]", "g"), ("qT", "q(T)", ""),
                           ("pi_input_A", "PI u_h, A", ".6g"),
                           ("pi_applied_A", "PI applied, A", ".6g"),
                           ("pi_input_B", "PI u_h, B", ".6g"),
                           ("pi_applied_B", "PI applied, B", ".6g"),
                           ("saving_percent", "saving [%]", ".3g"),
                           ("max_tracking_error_A", "max ‖q̃‖∞ A", ".3g"),
                           ("max_tracking_error_B", "max ‖q̃‖∞ B", ".3g")]), ""]
    write_text(out / "comparison.md", "\n".join(md))
    return {"rows": rows, "converged": all_ok,
            "files": [str(out / "comparison.csv"), str(out / "comparison.md")]}


def run_study(path, out_dir=None, plot: bool = True) -> dict:
    """Run a tracking study file of any kind (see :data:`STUDY_KINDS`)."""
    study = load_study(path)
    kind = study["kind"]
    if kind == "experiments":
        out = run_experiments(study, out_dir, plot)
    elif kind == "disturbance":
        out = run_disturbance_study(study, out_dir, plot)
    else:
        out = run_friction_model_study(study, out_dir)
    out["kind"] = kind
    return out
