"""Covariant geometry of the configuration manifold, derived from M(q) and V(q) by AD.

The mass tensor M_ij(q) is the Riemannian metric of the configuration space (eq. 1). From it and
the potential V(q) this module builds, as CasADi ``SX`` expressions of one symbol ``q``:

* the Christoffel symbols of the first kind, eq. (3),
  Γ_ikl = ½ (∂M_ik/∂q^l + ∂M_il/∂q^k − ∂M_kl/∂q^i);
* those of the second kind, eq. (4), Γ^j_kl = M^ji Γ_ikl;
* the Riemann–Christoffel tensor, eq. (9),
  R^k_jil = ∂Γ^k_jl/∂q^i − ∂Γ^k_ji/∂q^l + Γ^m_jl Γ^k_mi − Γ^m_ji Γ^k_ml;
* the covariant Hessian of the potential, eq. (9), ∇_i∇_l V = ∂²V/∂q^l∂q^i − Γ^m_il ∂V/∂q^m.

Every derivative comes from CasADi; nothing is differentiated by hand. Tensors are numpy object
arrays of ``SX`` scalars, indexed in the order the paper writes the indices (``gamma2[j, k, l]``
is Γ^j_kl, ``riemann[k, j, i, l]`` is R^k_jil). Their size grows as n⁴, so for many joints the
Euler–Lagrange form of :mod:`ocp_toolbox.equations` avoids them.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from .models.base import RobotModel


def _tensor(shape) -> np.ndarray:
    return np.empty(shape, dtype=object)


class Geometry:
    """The metric, connection and curvature of a robot model.

    Parameters
    ----------
    model : RobotModel
        Supplies M(q) and V(q).

    Attributes
    ----------
    q : casadi.SX
        The configuration symbol (n x 1) every expression here depends on.
    M, M_inv : casadi.SX
        The mass tensor and its inverse (n x n).
    V : casadi.SX
        The potential.
    grad_V : casadi.SX
        ∇_i V = ∂V/∂q^i (n x 1).
    """

    def __init__(self, model: RobotModel):
        self.model = model
        self.n = n = model.dof
        self.q = ca.SX.sym("q", n)
        self.M = model.mass_matrix(self.q)
        self.V = model.potential(self.q)
        self.grad_V = ca.gradient(self.V, self.q)

    @cached_property
    def M_inv(self) -> ca.SX:
        return ca.solve(self.M, ca.SX.eye(self.n))

    @cached_property
    def dM(self) -> list[ca.SX]:
        """dM[k] = ∂M/∂q^k (n x n)."""
        n = self.n
        jac = ca.jacobian(ca.vec(self.M), self.q)
        return [ca.reshape(jac[:, k], n, n) for k in range(n)]

    @cached_property
    def christoffel_first(self) -> np.ndarray:
        """Γ_ikl, eq. (3); array ``[i, k, l]``."""
        n, dM = self.n, self.dM
        g = _tensor((n, n, n))
        for i in range(n):
            for k in range(n):
                for l in range(n):
                    g[i, k, l] = 0.5 * (dM[l][i, k] + dM[k][i, l] - dM[i][k, l])
        return g

    @cached_property
    def christoffel_second(self) -> np.ndarray:
        """Γ^j_kl = M^ji Γ_ikl, eq. (4); array ``[j, k, l]``."""
        n, g1, minv = self.n, self.christoffel_first, self.M_inv
        g = _tensor((n, n, n))
        for j in range(n):
            for k in range(n):
                for l in range(n):
                    g[j, k, l] = sum(minv[j, i] * g1[i, k, l] for i in range(n))
        return g

    @cached_property
    def christoffel_second_derivative(self) -> np.ndarray:
        """∂Γ^j_kl/∂q^m; array ``[j, k, l, m]``."""
        n, g2 = self.n, self.christoffel_second
        flat = ca.vertcat(*[g2[j, k, l] for j in range(n) for k in range(n) for l in range(n)])
        jac = ca.jacobian(flat, self.q)
        d = _tensor((n, n, n, n))
        for idx, (j, k, l) in enumerate(np.ndindex(n, n, n)):
            for m in range(n):
                d[j, k, l, m] = jac[idx, m]
        return d

    @cached_property
    def riemann(self) -> np.ndarray:
        """R^k_jil, eq. (9); array ``[k, j, i, l]``."""
        n, g2, dg = self.n, self.christoffel_second, self.christoffel_second_derivative
        r = _tensor((n, n, n, n))
        for k, j, i, l in np.ndindex(n, n, n, n):
            r[k, j, i, l] = (dg[k, j, l, i] - dg[k, j, i, l]
                             + sum(g2[m, j, l] * g2[k, m, i] - g2[m, j, i] * g2[k, m, l]
                                   for m in range(n)))
        return r

    @cached_property
    def covariant_hessian_V(self) -> np.ndarray:
        """∇_i∇_l V = ∂²V/∂q^l∂q^i − Γ^m_il ∂V/∂q^m, eq. (9); array ``[i, l]``."""
        n, g2 = self.n, self.christoffel_second
        hess = ca.hessian(self.V, self.q)[0]
        h = _tensor((n, n))
        for i, l in np.ndindex(n, n):
            h[i, l] = hess[i, l] - sum(g2[m, i, l] * self.grad_V[m] for m in range(n))
        return h

    # -- numeric evaluation (tests, diagnostics) ----------------------------------------------
    def _numeric(self, name: str, tensor: np.ndarray):
        flat = ca.vertcat(*[ca.SX(x) for x in tensor.ravel()])
        fun = ca.Function(name, [self.q], [flat])
        shape = tensor.shape

        def evaluate(q) -> np.ndarray:
            return np.array(fun(np.asarray(q, dtype=float))).reshape(shape)

        return evaluate

    @cached_property
    def christoffel_first_fn(self):
        """Numeric Γ_ikl(q) -> array (n, n, n)."""
        return self._numeric("christoffel_first", self.christoffel_first)

    @cached_property
    def christoffel_second_fn(self):
        """Numeric Γ^j_kl(q) -> array (n, n, n)."""
        return self._numeric("christoffel_second", self.christoffel_second)

    @cached_property
    def riemann_fn(self):
        """Numeric R^k_jil(q) -> array (n, n, n, n)."""
        return self._numeric("riemann", self.riemann)

    @cached_property
    def covariant_hessian_V_fn(self):
        """Numeric ∇_i∇_l V(q) -> array (n, n)."""
        return self._numeric("covariant_hessian_V", self.covariant_hessian_V)

    @cached_property
    def mass_matrix_fn(self):
        """Numeric M(q) -> array (n, n)."""
        fun = ca.Function("M", [self.q], [self.M])
        return lambda q: np.array(fun(np.asarray(q, dtype=float)))
