"""The simulated robot of Section V (the *plant*): its model, friction, disturbance and initial
errors, built from a problem's ``[plant]`` table
(:func:`~ocp_toolbox.tracking.tables.validate_plant_table`).

Plant::

    M_p(q) q̈ + C_p q̇ + g_p(q) + F_v,p q̇ + F_C,p tanh(q̇/ε) = τ_exp + d(t)

The rigid-body part comes from :func:`ocp_toolbox.equations.optimality_conditions` of the
plant's model (``forward_dynamics``, which already contains its viscous friction F_v,p), so it
works for every model kind. Parameter errors: ``mass_scale`` s_M and ``potential_scale`` s_V
give M_p = s_M M and V_p = s_V V (so g_p = s_V g); ``[plant.robot]`` replaces the base model by
any robot table (built by :func:`ocp_toolbox.models.model_from_config`, same dof); the scales
apply on top.

Coulomb friction F_C sign(q̇) is discontinuous. The plant uses the smooth model F_C tanh(q̇/ε)
with ε = ``coulomb_epsilon`` (default 1e-3 rad/s): it reaches 76 % of F_C at |q̇| = ε, three
orders of magnitude below the peak joint speeds of the paper's experiments (2–7 rad/s), and at
rest it behaves as a very stiff damper (slope F_C/ε), i.e. approximately as stiction: a net
force F < F_C only lets the joint creep at ε artanh(F/F_C). The resulting ODE is stiff (time
constant (M⁻¹)₂₂⁻¹ ε / F_C ≈ 2e-4 s for joint 2 of the 2-link arm with F_C = 0.5 N m), which is
why the integrator is CVODES (BDF, variable order and step) or IDAS, never a fixed-step
explicit rule.

The disturbance d(t) (``[plant.disturbance]``) satisfies ‖d(t)‖₂ ≤ δ_d for all t (δ_d =
``bound``), by construction: ``"constant"`` d = δ_d e; ``"sine"`` d = δ_d e sin(2π f t + φ);
``"random"`` (band-limited, seeded) d_i(t) = δ_d/√n Σ_j a_ij sin(2π f_ij t + φ_ij) with
a_ij ≥ 0, Σ_j a_ij = 1, f_ij uniform in [0, f_max] and φ_ij uniform in [0, 2π), so
|d_i| ≤ δ_d/√n. e is ``direction`` normalized (default (1,…,1)/√n).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..models.base import RobotModel
from .tables import DEFAULT_COULOMB_EPSILON, per_joint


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
        viscous = per_joint(t.get("viscous"), n, src, "plant.viscous",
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
            dist["direction"] = per_joint(dist["direction"], n, src, "plant.disturbance.direction")
        return cls(model=plant_model,
                   coulomb=per_joint(t.get("coulomb"), n, src, "plant.coulomb", default=0.0),
                   coulomb_epsilon=t.get("coulomb_epsilon", DEFAULT_COULOMB_EPSILON),
                   disturbance=Disturbance(**dist),
                   q0_offset=per_joint(t.get("q0_offset"), n, src, "plant.q0_offset", 0.0),
                   v0_offset=per_joint(t.get("v0_offset"), n, src, "plant.v0_offset", 0.0),
                   integrator=t.get("integrator", "cvodes"),
                   abstol=t.get("abstol", 1e-10), reltol=t.get("reltol", 1e-10))

    def with_disturbance(self, **changes) -> "Plant":
        return dataclasses.replace(self, disturbance=dataclasses.replace(self.disturbance,
                                                                         **changes))

