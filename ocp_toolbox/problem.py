"""The problem object: a robot model, boundary values, a horizon T and constraints.

A :class:`Problem` is what every backend receives; it carries no method-specific state. The
solver preferences of a problem file (``[solver]``) travel with it as plain data, and a backend
reads its own options from them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConfigError
from .models.base import RobotModel
from .validate import MAX_POSITION, MAX_TORQUE, MAX_VELOCITY, as_horizon, as_vector


@dataclass(frozen=True)
class Boundary:
    """Boundary values of the two-point problem, or initial values only.

    Attributes
    ----------
    T : float
        The horizon (prescribed duration), > 0.
    q0, v0 : ndarray (n,)
        q(0) and q̇(0).
    qT, vT : ndarray (n,) or None
        q(T) and q̇(T); both None for an initial-value problem (Section III-D), which integrates
        the free motion, (10a) with u = 0.
    """

    T: float
    q0: np.ndarray
    v0: np.ndarray
    qT: np.ndarray | None = None
    vT: np.ndarray | None = None

    @property
    def is_ivp(self) -> bool:
        return self.qT is None

    def fixed_values(self) -> dict[str, np.ndarray]:
        out = {"q0": self.q0, "v0": self.v0}
        if not self.is_ivp:
            out.update(qT=self.qT, vT=self.vT)
        return out


@dataclass(frozen=True)
class SolverSettings:
    """The ``[solver]`` table: the default backend, nodes, pi_tol and per-backend options.

    ``options[backend]`` holds the options given for that backend, either at the top level of
    ``[solver]`` (they belong to ``backend``) or in a sub-table ``[solver.<backend>]``.
    """

    backend: str = "chfe"
    nodes: int | None = None
    options: dict[str, dict[str, Any]] = field(default_factory=dict)

    #: per-backend ``nodes`` given in ``[solver.<backend>]``
    backend_nodes: dict[str, int] = field(default_factory=dict)
    #: ``[solver] pi_tol`` (every backend without a resolution of its own in the file) and
    #: ``[solver] max_nodes``; per backend in ``[solver.<backend>]``
    pi_tol: float | None = None
    backend_pi_tol: dict[str, float] = field(default_factory=dict)
    max_nodes: int | None = None
    backend_max_nodes: dict[str, int] = field(default_factory=dict)

    def pi_tol_for(self, backend: str) -> float | None:
        """``[solver.<backend>] pi_tol``, else ``[solver] pi_tol``, else None."""
        return self.backend_pi_tol.get(backend, self.pi_tol)

    def max_nodes_for(self, backend: str) -> int | None:
        return self.backend_max_nodes.get(backend, self.max_nodes)

    def options_for(self, backend: str) -> dict[str, Any]:
        return dict(self.options.get(backend, {}))

    def nodes_for(self, backend: str) -> int | None:
        """``[solver.<backend>] nodes``; else ``[solver] nodes`` if ``backend`` is the file's
        ``solver.backend`` (top-level keys belong to it, as its options do); else None."""
        if backend in self.backend_nodes:
            return self.backend_nodes[backend]
        return self.nodes if backend == self.backend else None


@dataclass(frozen=True)
class Problem:
    """One optimal-control problem: minimize ∫ ½ uᵀ M(q)⁻¹ u dt (eq. 6) subject to (2).

    Attributes
    ----------
    model : RobotModel
    boundary : Boundary
    torque_max : ndarray (n,) or None
        Optional bounds |u_i| ≤ torque_max_i (direct backends only).
    solver : SolverSettings
    name : str
        A label (the problem file's stem).
    source : str
        Where the problem came from, for error messages.
    tables : dict
        Further validated tables of the file (e.g. ``plant``, ``controller``) for the tools that
        use them.
    overridden : tuple of str
        The dotted keys that the ``overrides`` of loading (``--set``) gave: a value refused
        later (by the size guards) is named by them.
    """

    model: RobotModel
    boundary: Boundary
    torque_max: np.ndarray | None = None
    solver: SolverSettings = field(default_factory=SolverSettings)
    name: str = "problem"
    source: str = "<python>"
    tables: dict[str, Any] = field(default_factory=dict)
    overridden: tuple[str, ...] = ()

    def __post_init__(self):
        n, src, b = self.model.dof, self.source, self.boundary
        as_horizon(b.T, src, "boundary.T")
        for key in ("q0", "v0", "qT", "vT"):
            value = getattr(b, key)
            if value is None:
                continue
            as_vector(value, src, f"boundary.{key}", n,
                      bound=MAX_POSITION if key[0] == "q" else MAX_VELOCITY)
        if (b.qT is None) != (b.vT is None):
            raise ConfigError("give both qT and vT (a two-point problem) or neither (an "
                              "initial-value problem)", src, "boundary")
        if self.torque_max is not None:
            as_vector(self.torque_max, src, "constraints.torque_max", n, positive=True,
                      bound=MAX_TORQUE)

    @property
    def n(self) -> int:
        return self.model.dof

    @property
    def T(self) -> float:
        return self.boundary.T

    @property
    def is_ivp(self) -> bool:
        return self.boundary.is_ivp

    def with_boundary(self, **changes) -> "Problem":
        """A copy with some boundary values changed, e.g. ``problem.with_boundary(T=5.0)``."""
        fields = ("T", "q0", "v0", "qT", "vT")
        for k in changes:
            if k not in fields:
                raise ConfigError(f"unknown boundary value {k!r}; expected one of: "
                                  f"{', '.join(fields)}", self.source, "boundary")
        arrays = {k: as_horizon(v, self.source, "boundary.T") if k == "T" else
                  None if v is None else as_vector(np.ravel(v) if isinstance(v, np.ndarray)
                                                   else v, self.source, f"boundary.{k}", self.n)
                  for k, v in changes.items()}
        return dataclasses.replace(self, boundary=dataclasses.replace(self.boundary, **arrays))

    def with_horizon(self, T: float) -> "Problem":
        return self.with_boundary(T=T)

    def describe(self) -> str:
        b = self.boundary
        parts = [f"{self.name}: {self.model.name} (n = {self.n}), T = {b.T:g} s, "
                 f"q0 = {np.round(b.q0, 6).tolist()}"]
        if not b.is_ivp:
            parts.append(f"qT = {np.round(b.qT, 6).tolist()}")
        else:
            parts.append("initial-value problem")
        return ", ".join(parts)
