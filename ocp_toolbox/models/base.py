"""The robot-model interface: a configuration space, a mass tensor M(q) and a potential V(q).

A model is the only place that knows a robot. Everything else (the covariant geometry, the
optimality conditions, the backends) is derived from :meth:`RobotModel.mass_matrix` and
:meth:`RobotModel.potential` by algorithmic differentiation, so a new robot is a new subclass and
nothing more.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ModelError


@dataclass(frozen=True)
class RobotModel:
    """Base class of robot models.

    Subclasses set :attr:`name`, :attr:`dof`, :attr:`joint_names` and implement
    :meth:`mass_matrix` and :meth:`potential` as CasADi ``SX`` expressions of ``q``.

    Attributes
    ----------
    viscous_friction : tuple of float, optional
        Viscous friction coefficients F_v, one per joint. When given, the motion equations gain the
        non-conservative force F_v q̇ (see :mod:`ocp_toolbox.equations`).
    """

    viscous_friction: tuple[float, ...] | None = field(default=None, kw_only=True)

    name = "model"
    source = "<python>"

    @property
    def dof(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"q{i + 1}" for i in range(self.dof))

    def mass_matrix(self, q: ca.SX) -> ca.SX:  # pragma: no cover - abstract
        """M_ij(q), the mass tensor of eq. (1): symmetric positive definite, n x n."""
        raise NotImplementedError

    def potential(self, q: ca.SX) -> ca.SX:  # pragma: no cover - abstract
        """V(q), the gravitational potential (a scalar)."""
        raise NotImplementedError

    @property
    def key(self) -> tuple:
        """A hashable identity of the model's structure and parameters.

        Two models with equal keys have the same equations, so the CasADi functions built for one
        are reused for the other (see :func:`ocp_toolbox.equations.optimality_conditions`).
        """
        key = self.__dict__.get("_key")
        if key is None:              # a frozen dataclass: computed once, kept beside its fields
            key = (type(self).__name__, self.viscous_friction) + self._parameter_key()
            object.__setattr__(self, "_key", key)
        return key

    def _parameter_key(self) -> tuple:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- checks -------------------------------------------------------------------------------
    def check(self, samples: int = 64, seed: int = 0) -> None:
        """Raise :class:`ModelError` unless M(q) is symmetric positive definite.

        Analytic models override :meth:`_check_parameters` with exact conditions; every model is
        also sampled at q = 0 and ``samples`` random configurations in [-pi, pi]^n. A singular
        configuration may lie off every sample: :meth:`check_states` checks given ones.
        """
        if self.dof < 1:
            raise ModelError("the model has no degree of freedom: expected at least one "
                             "actuated joint", self.source, "robot")
        self._check_parameters()
        if self.viscous_friction is not None:
            fv = np.asarray(self.viscous_friction, dtype=float)
            if fv.shape != (self.dof,):
                raise ModelError(
                    f"expected {self.dof} viscous-friction coefficients, got {fv.size}",
                    self.source, "robot.viscous_friction")
            if not np.all(np.isfinite(fv)) or np.any(fv < 0):
                raise ModelError("viscous-friction coefficients must be finite and >= 0, "
                                 f"got {list(fv)}", self.source, "robot.viscous_friction")
        mfun = self._mass_function()
        rng = np.random.default_rng(seed)
        configs = np.vstack([np.zeros(self.dof), rng.uniform(-np.pi, np.pi, (samples, self.dof))])
        for qs in configs:
            self._check_mass_at(mfun, qs, "robot", "; the parameters do not define a valid robot")

    def check_states(self, states: Mapping[str, np.ndarray | None]) -> None:
        """Raise :class:`ModelError` naming the key unless M(q) is finite, symmetric and positive
        definite at each configuration of ``states`` (``{key: q}``, e.g. the boundary states
        ``{"boundary.q0": q0, "boundary.qT": qT}``; None entries are skipped)."""
        mfun = self._mass_function()
        for key, qs in states.items():
            if qs is not None:
                self._check_mass_at(mfun, np.asarray(qs, dtype=float).reshape(-1), key,
                                    "; the robot is singular in this boundary state")

    def _mass_function(self) -> ca.Function:
        q = ca.SX.sym("q", self.dof)
        return ca.Function("M", [q], [self.mass_matrix(q)])

    def _check_mass_at(self, mfun, qs: np.ndarray, key: str, why: str) -> None:
        m = np.array(mfun(qs))
        where = f"q = {np.round(qs, 4).tolist()}"
        if not np.all(np.isfinite(m)):
            raise ModelError(f"M(q) is not finite at {where}", self.source, key)
        scale = np.abs(m).max()
        if not np.allclose(m, m.T, rtol=1e-12, atol=1e-12 * scale):
            raise ModelError(f"M(q) is not symmetric at {where}", self.source, key)
        smallest = np.linalg.eigvalsh(m).min()
        if smallest <= 1e-12 * max(1.0, scale):
            raise ModelError(f"the mass tensor M(q) is not positive definite at {where} "
                             f"(smallest eigenvalue {smallest:.3g}){why}", self.source, key)

    def _check_parameters(self) -> None:
        """Exact parameter conditions; the default has none beyond sampling."""
