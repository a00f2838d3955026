"""Descent on the effort over Hermite paths: the phase of the globalization that heads for minima.

The perturbation method (and shooting) solve the optimality conditions (10) with Newton's method,
which converges to whatever extremal is near its start: at long horizons, from the paper's
linearized start, to none at all. The effort J[q] = ∫ ½ f(q)ᵀM⁻¹f(q) dt (:mod:`ocp_toolbox.effort`)
has the same extremals as its stationary points, and a *descent* method on it can only go
downhill: it ends at a local minimum, never at a saddle or a maximum. This module minimizes J_h
over quintic Hermite paths (C², so that u = f(q) is C⁰ and its derivatives needed by the
indirect backends exist) on a sequence of meshes, the result of each mesh starting the next; the
indirect backend then polishes the path as its own start (:mod:`ocp_toolbox.backends.globalization`).

One step, on a given mesh (Newton with a Levenberg shift, as in trust-region Newton methods):

    (H + μ I) Δ = −∇J_h,   x ← x + α Δ,

with H the exact Hessian (band storage), μ ≥ 0 the smallest shift of the sequence 0, 10⁻⁸ max H_ii,
4×, … that makes the banded Cholesky succeed (so Δ is a descent direction and negative curvature
is never followed uphill), and α from Armijo backtracking on J_h. μ shrinks tenfold after a full
step and grows fourfold otherwise. A mesh is done when the Newton decrement −∇J_hᵀΔ falls below
``tol`` · J_h, or after ``max_iterations`` steps.

Meshes: ``rates`` elements per second (default :data:`RATES`), each the bisection of the previous
one, so that the transfer of a path to the next mesh is exact (a quintic piece restricted to half
an element is a quintic Hermite piece). Measured on the 2-link arm, the path of the coarse meshes
already lies in the basin of the lowest minimum known, and the finer meshes sharpen it until the
Newton iteration of the indirect backend converges from it.

References
    J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006, §§ 3.4 (Newton
    with Hessian modification), 4 (trust regions), 3.1 (Armijo).
    S. G. Nash, "A multigrid approach to discretized optimization problems," Optimization Methods
    and Software 14, 2000 (coarse-to-fine optimization).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg.lapack

from ..effort import Effort
from ..hermite import HermiteInterpolant
from ..problem import Problem
from .starts import boundary_cubic

#: elements per second of the successive meshes (each the bisection of the previous)
RATES = (2.5, 5.0, 10.0, 20.0, 40.0)
#: Armijo constant and the largest number of halvings of a step
ARMIJO, HALVINGS = 1e-4, 40


@dataclass
class Level:
    """The outcome of the descent on one mesh."""

    N: int
    J: float
    iterations: int
    decrement: float
    converged: bool
    seconds: float = 0.0


@dataclass
class DescentPath:
    """The current path of a multilevel descent: the mesh, its unknowns and the levels done."""

    effort: Effort
    x: np.ndarray
    levels: list[Level] = field(default_factory=list)

    @property
    def interpolant(self) -> HermiteInterpolant:
        return self.effort.interpolant(self.x)

    def describe(self) -> str:
        return ", ".join(f"N = {lv.N}: {lv.iterations} steps, J = {lv.J:.6g}" for lv in self.levels)


def newton_descent(E: Effort, x: np.ndarray, tol: float = 1e-10,
                   max_iterations: int = 300) -> tuple[np.ndarray, Level]:
    """Minimize J_h on the mesh of ``E`` from ``x`` (see the module docstring)."""
    import time
    t0 = time.perf_counter()
    mu, J, dec, it = 0.0, math.nan, math.inf, 0
    converged = False
    with np.errstate(all="ignore"):
        for it in range(1, max_iterations + 1):
            J, G, H = E.derivatives(x)
            if not (math.isfinite(J) and np.all(np.isfinite(G)) and np.all(np.isfinite(H))):
                break
            dmax = float(np.max(np.abs(H[0]))) or 1.0
            while True:
                # in LAPACK's (Fortran) order, factorized in place: no copies by the wrapper
                shifted = np.array(H, order="F")
                shifted[0] += mu
                chol, info = scipy.linalg.lapack.dpbtrf(shifted, lower=1, overwrite_ab=1)
                if info == 0:
                    break
                mu = max(1e-8 * dmax, 4.0 * mu)
            dx, _ = scipy.linalg.lapack.dpbtrs(chol, -G, lower=1)
            dec = float(-G @ dx)
            if dec <= tol * abs(J):
                converged = True
                break
            alpha = 1.0
            for _ in range(HALVINGS):
                trial = E.retract(x, dx, alpha)
                Jt = E.value(trial)
                if Jt <= J - ARMIJO * alpha * dec:
                    break
                alpha *= 0.5
            else:
                break                       # no decrease: a stationary point to rounding
            x = trial
            mu = mu / 10.0 if alpha == 1.0 else 4.0 * mu
            if mu < 1e-10 * dmax:
                mu = 0.0
    return x, Level(E.st.N, J, it, dec, converged, time.perf_counter() - t0)


def transfer(E_from: Effort, x: np.ndarray, E_to: Effort) -> np.ndarray:
    """The path of ``E_from`` as unknowns of ``E_to`` (exact for a bisected quintic mesh)."""
    path = E_from.interpolant(x)
    t = np.linspace(0.0, E_to.T, E_to.st.N + 1)
    values = path.derivatives(t, tuple(range(E_to.st.nf)))        # (nf, n, N + 1)
    return E_to.from_nodal(values.transpose(2, 0, 1))


def initial_path(problem: Problem, N: int) -> DescentPath:
    """The boundary cubic (q, q̇, q̈ of the one cubic through the four boundary values) on the
    quintic mesh of N elements: the descent's start."""
    E = Effort(problem, N, 5)
    t = np.linspace(0.0, problem.T, N + 1)
    cubic = boundary_cubic(problem, t)[:3]                          # (3, n, N + 1)
    return DescentPath(E, E.from_nodal(cubic.transpose(2, 0, 1)))


def mesh_sizes(T: float, rates=RATES, minimum: int = 4) -> list[int]:
    """The nested meshes: N_0 = max(minimum, ⌈rates[0] T⌉), then doubled, one per rate."""
    first = max(minimum, math.ceil(rates[0] * T - 1e-9))
    return [first * 2 ** k for k in range(len(rates))]


def refine(path: DescentPath, N: int, tol: float, max_iterations: int) -> DescentPath:
    """Transfer the path to N elements and descend there."""
    E = path.effort if path.effort.st.N == N else Effort(path.effort.problem, N, 5)
    x = path.x if E is path.effort else transfer(path.effort, path.x, E)
    x, level = newton_descent(E, x, tol=tol, max_iterations=max_iterations)
    return DescentPath(E, x, path.levels + [level])
