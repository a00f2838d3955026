"""The reference method: scipy's solve_bvp on the Euler–Lagrange two-point problem, with
mesh halving and Richardson extrapolation.

Method
    The optimality conditions (10) as the first-order system in y = (q, q̇, u, u̇, J) of
    :class:`~ocp_toolbox.backends.scipy_bvp.EulerLagrangeSystem` (q̈ from the forward dynamics,
    ü from the Euler–Lagrange form of the control equations, J' = γ: the cost is integrated as
    an extra state, so J(T) carries the collocation's accuracy and needs no separate
    quadrature). Steps:

    1. ``solve_bvp`` from the seed (a direct solution) sampled on :data:`INITIAL_INTERVALS`
       uniform intervals, with residual control at ``tol`` = :data:`ADAPTIVE_TOL`; it refines
       the mesh where the solution needs it.
    2. :data:`HALVINGS` times: every interval of that final mesh is halved and solve_bvp is run
       again on the halved mesh from the previous solution, with ``max_nodes`` equal to the
       mesh size, so that the mesh is exactly the halved one (a run that would add nodes fails
       the case).
    3. solve_bvp's 3-point Lobatto IIIA collocation is symmetric: on a fixed mesh family the
       nodal error of J(T) expands in h⁴, h⁶, … . With J₀, J₁, J₂ on the three meshes,
       R_k = J_k + (J_k − J_k−1)/15; the reference is R₂ and |R₂ − R₁| its error estimate. The
       observed order log₂((J₀ − J₁)/(J₁ − J₂)) is recorded (4 expected).

    Measured: the observed order is 4.00 on every case of ``results/references.csv`` and the
    error estimates are ~1e-14 relative (``bvp_error_estimate``).
"""
from __future__ import annotations

import numpy as np

from ..backends.scipy_bvp import euler_lagrange_system
from ..problem import Problem

ADAPTIVE_TOL = 1e-6
BC_TOL = 1e-12
HALVINGS = 2
INITIAL_INTERVALS = 100
MAX_NODES = 200000
FORM = "euler_lagrange"

SETTINGS = (f"solve_bvp tol={ADAPTIVE_TOL:g} bc_tol={BC_TOL:g} from {INITIAL_INTERVALS} "
            f"intervals, then {HALVINGS} mesh halvings, Richardson at order 4; (10b) in the "
            f"{FORM} form; J integrated as a state")


def halve(x: np.ndarray) -> np.ndarray:
    """The mesh with every interval halved."""
    return np.sort(np.concatenate([x, 0.5 * (x[:-1] + x[1:])]))


def extrapolated(problem: Problem, seed) -> dict:
    """The reference PI of ``problem`` from the Solution ``seed`` (module docstring)."""
    system = euler_lagrange_system(problem.model, FORM)
    x = np.linspace(0.0, problem.T, INITIAL_INTERVALS + 1)
    Y, _ = system.start_values(problem, seed, x)
    res = system.solve(problem, x, Y, ADAPTIVE_TOL, BC_TOL, MAX_NODES)
    out = {"success": False, "pi": float("nan"), "error_estimate": float("nan"),
           "observed_order": float("nan"), "nodes": [int(res.x.size)], "values": [],
           "message": f"solve_bvp: {res.message}"}
    if res.status != 0:
        return out
    values = [float(res.y[-1, -1])]
    for _ in range(HALVINGS):
        x = halve(res.x)
        res = system.solve(problem, x, res.sol(x), ADAPTIVE_TOL, BC_TOL, x.size)
        out["nodes"].append(int(res.x.size))
        if res.status != 0 or res.x.size != x.size:
            out["message"] = f"solve_bvp on the halved mesh: {res.message}"
            return out
        values.append(float(res.y[-1, -1]))
    J = np.array(values)
    R = J[1:] + (J[1:] - J[:-1]) / 15.0
    d = np.diff(J)
    out.update(success=True, pi=float(R[-1]), error_estimate=float(abs(R[-1] - R[-2])),
               observed_order=float(np.log2(abs(d[0] / d[1]))) if d[1] != 0 else float("inf"),
               values=values, message="converged", solution=res)
    return out
