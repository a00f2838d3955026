"""The paper's two analytic arms.

``OneLink`` is eq. (16): M (q̈ + ω² sin q) = u, i.e. M(q) = inertia and
V(q) = inertia ω² (1 − cos q). With ``inertia`` arbitrary and u = 0 it is also the pendulum of
Section III-D.

``OneLink``'s defaults are the paper's arm of eq. (16)–(17): inertia = 1.384 kg m² (the one
component of the mass tensor) and ω = 2.609 s⁻¹.

``TwoLink`` is the direct-drive arm of the paper's reference [39] (the CICESE arm of Kelly,
Santibáñez and Loría, *Control of Robot Manipulators in Joint Space*, Springer 2005), in base
parameters θ = (θ1..θ5)::

    M(q) = [[θ1 + 2 θ2 cos q2, θ3 + θ2 cos q2],
            [θ3 + θ2 cos q2,   θ3           ]]
    V(q) = θ4 (1 − cos q1) + θ5 (1 − cos(q1 + q2))      (so that ∇V is the gravity torque)

with q1 measured from the downward vertical and q2 relative to link 1. The defaults are the
paper's θ = (2.351, 0.084, 0.102, 38.465, 1.825): θ1..θ3 in kg m², θ4, θ5 in N m. In terms of
link masses m1, m2, link-1 length l1, centre-of-mass distances lc1, lc2 and moments of inertia
I1, I2 about the centres of mass: θ1 = m1 lc1² + m2 (l1² + lc2²) + I1 + I2, θ2 = m2 l1 lc2,
θ3 = m2 lc2² + I2, θ4 = (m1 lc1 + m2 l1) g, θ5 = m2 lc2 g (``studies/robots/two_link_arm.urdf``
is this arm as a URDF).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ModelError
from .base import RobotModel


@dataclass(frozen=True)
class OneLink(RobotModel):
    """One-link arm (pendulum) of eq. (16): M = ``inertia``, V = inertia ω² (1 − cos q)."""

    inertia: float = 1.384
    omega: float = 2.609

    name = "one_link"

    @property
    def dof(self) -> int:
        return 1

    @property
    def joint_names(self) -> tuple[str, ...]:
        return ("q",)

    def mass_matrix(self, q):
        return ca.SX(np.array([[self.inertia]]))

    def potential(self, q):
        return self.inertia * self.omega**2 * (1 - ca.cos(q[0]))

    def _parameter_key(self):
        return (float(self.inertia), float(self.omega))

    def _check_parameters(self):
        for key, value in (("inertia", self.inertia), ("omega", self.omega)):
            if not np.isfinite(value):
                raise ModelError(f"expected a finite number, got {value}", self.source,
                                 f"robot.{key}")
        if self.inertia <= 0:
            raise ModelError(
                f"the mass tensor M = inertia must be positive definite: expected inertia > 0, "
                f"got {self.inertia}", self.source, "robot.inertia")
        if self.omega < 0:
            raise ModelError(f"expected omega >= 0, got {self.omega}", self.source, "robot.omega")


@dataclass(frozen=True)
class TwoLink(RobotModel):
    """Two-link direct-drive arm in base parameters θ = (θ1, …, θ5)."""

    theta: tuple[float, float, float, float, float] = (2.351, 0.084, 0.102, 38.465, 1.825)

    name = "two_link"

    @property
    def dof(self) -> int:
        return 2

    def mass_matrix(self, q):
        t1, t2, t3, _, _ = self.theta
        c2 = ca.cos(q[1])
        return ca.vertcat(ca.horzcat(t1 + 2 * t2 * c2, t3 + t2 * c2),
                          ca.horzcat(t3 + t2 * c2, t3))

    def potential(self, q):
        _, _, _, t4, t5 = self.theta
        return t4 * (1 - ca.cos(q[0])) + t5 * (1 - ca.cos(q[0] + q[1]))

    def _parameter_key(self):
        return tuple(float(t) for t in self.theta)

    def _check_parameters(self):
        th = np.asarray(self.theta, dtype=float)
        if th.shape != (5,):
            raise ModelError(f"expected 5 base parameters [t1, t2, t3, t4, t5], got {th.size}",
                             self.source, "robot.theta")
        if not np.all(np.isfinite(th)):
            raise ModelError(f"expected finite numbers, got {th.tolist()}", self.source,
                             "robot.theta")
        t1, t2, t3 = th[:3]
        # M is positive definite for every q2 iff M22 > 0 and min over cos q2 of det M > 0:
        # det M = t1 t3 - t3^2 - t2^2 cos^2 q2 is smallest at cos^2 q2 = 1.
        if not (t3 > 0 and t1 - 2 * abs(t2) > 0 and t1 * t3 - t3**2 - t2**2 > 0):
            raise ModelError(
                "the parameters make the mass tensor M(q) not positive definite: expected "
                "t3 > 0, t1 > 2|t2| and t1 t3 - t3^2 - t2^2 > 0, "
                f"got theta = {th.tolist()}", self.source, "robot.theta")
