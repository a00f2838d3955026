"""The classical fourth-order Runge–Kutta method as CasADi expressions, for the shooting backends.

Written as expressions (not CasADi's ``integrator``) so that AD gives the exact derivatives of
the discrete map: direct shooting needs its first and second derivatives for IPOPT's exact
Hessian, and indirect shooting its sensitivities for Newton's method (explicit Runge–Kutta
methods commute with linearization, so the variational equations integrated by the same steps
are the derivative of the RK4 map).

References
    E. Hairer, S. P. Nørsett, G. Wanner, *Solving Ordinary Differential Equations I*, 2nd ed.,
    Springer 1993, Sec. II.1 (the classical Runge–Kutta method).
"""
from __future__ import annotations

from collections.abc import Callable


def rk4_step(rhs: Callable, x, s0: float, ds: float):
    """One RK4 step of dx/ds = rhs(x, s) from s0 to s0 + ds (any CasADi or NumPy type)."""
    k1 = rhs(x, s0)
    k2 = rhs(x + ds / 2 * k1, s0 + ds / 2)
    k3 = rhs(x + ds / 2 * k2, s0 + ds / 2)
    k4 = rhs(x + ds * k3, s0 + ds)
    return x + ds / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_steps(rhs: Callable, x, steps: int, s0: float = 0.0, length: float = 1.0):
    """``steps`` RK4 steps over [s0, s0 + length]; returns the states after every step."""
    ds = length / steps
    states = []
    for i in range(steps):
        x = rk4_step(rhs, x, s0 + i * ds, ds)
        states.append(x)
    return states
