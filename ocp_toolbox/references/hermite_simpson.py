"""Second opinion: Hermite–Simpson direct transcription, IPOPT, Richardson extrapolation.

Method
    min J subject to the motion equations (2) as x' = F(x, u), x = (q, q̇), F from
    :attr:`~ocp_toolbox.equations.OptimalityConditions.forward_dynamics`, transcribed by the
    separated Hermite–Simpson scheme (the 3-point Lobatto IIIA collocation) on N uniform
    intervals, h = T/N. Unknowns: x and u at the N + 1 nodes and the N midpoints. On interval k,
    with F_k = F(x_k, u_k) and the midpoint values x_m, u_m::

        x_m = ½ (x_k + x_k+1) + h/8 (F_k − F_k+1)                 (Hermite interpolation)
        x_k+1 − x_k = h/6 (F_k + 4 F(x_m, u_m) + F_k+1)           (Simpson quadrature)
        J_N = Σ_k h/6 (γ_k + 4 γ_m + γ_k+1),   γ = ½ uᵀ M⁻¹(q) u

    with x_0 = (q0, v0), x_N = (qT, vT). One CasADi function of one interval, mapped over the
    N intervals; IPOPT with the exact Hessian (CasADi AD), tol = :data:`IPOPT_TOL`.

Why it is independent of the backends under test
    It shares with them only the model expressions (M, V, the forward dynamics and γ of
    :mod:`ocp_toolbox.equations`). Its scheme is none of theirs: ``collocation`` uses
    Gauss–Legendre or Radau points with u only at the collocation points, ``direct-shooting``
    RK4 on a cubic-spline torque; the Hermite backends and indirect shooting solve the
    optimality conditions instead. Its transcription, quadrature and extrapolation are written
    here.

Richardson extrapolation
    The discrete optimum of this symmetric scheme has an error expansion in even powers,
    J_N = J + c₄ h⁴ + c₆ h⁶ + …; the ladder N, 2N, 4N is extrapolated twice,
    R₁(N) = J_2N + (J_2N − J_N)/15 and R₂ = R₁(2N) + (R₁(2N) − R₁(N))/63. The observed order
    log₂((J_N − J_2N)/(J_2N − J_4N)) is recorded (4 expected) and |R₂ − R₁(2N)| is the error
    estimate of the extrapolated value.
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..cache import Cache
from ..equations import optimality_conditions
from ..problem import Problem

IPOPT_TOL = 1e-12
#: absolute constraint violation at which IPOPT may stop: the PI error of an iterate is about
#: the multipliers times the violation, so it is held far below the 1e-12 scale of the PI
IPOPT_CONSTR_VIOL = 1e-14

SETTINGS = (f"Hermite-Simpson N = 50 per s (whole seconds), 2N, 4N, IPOPT tol={IPOPT_TOL:g} "
            f"constr_viol_tol={IPOPT_CONSTR_VIOL:g}, Richardson at orders 4 and 6")

_SOLVERS = Cache("Hermite-Simpson reference NLPs", maxsize=32)


def _build(model, N: int):
    oc = optimality_conditions(model)
    n = oc.n
    xk, xn, xm = (ca.SX.sym(s, 2 * n) for s in ("xk", "xn", "xm"))
    uk, un, um = (ca.SX.sym(s, n) for s in ("uk", "un", "um"))
    h = ca.SX.sym("h")

    def F(x, u):
        return ca.vertcat(x[n:], oc.forward_dynamics(x[:n], x[n:], u))
    Fk, Fn, Fm = F(xk, uk), F(xn, un), F(xm, um)
    res = ca.vertcat(xm - 0.5 * (xk + xn) - h / 8 * (Fk - Fn),
                     xn - xk - h / 6 * (Fk + 4 * Fm + Fn))
    g = oc.cost_integrand
    cost = h / 6 * (g(xk[:n], uk) + 4 * g(xm[:n], um) + g(xn[:n], un))
    interval = ca.Function("hs_interval", [xk, uk, xm, um, xn, un, h], [res, cost])
    # W: one column per node (x, u) and one per midpoint (x_m, u_m)
    X = ca.MX.sym("X", 3 * n, N + 1)
    Mid = ca.MX.sym("Mid", 3 * n, N)
    p = ca.MX.sym("p", 1 + 4 * n)
    R, C = interval.map(N)(X[:2 * n, :-1], X[2 * n:, :-1], Mid[:2 * n, :], Mid[2 * n:, :],
                           X[:2 * n, 1:], X[2 * n:, 1:], p[0] / N)
    gs = ca.vertcat(ca.vec(R), X[:2 * n, 0] - p[1:1 + 2 * n], X[:2 * n, N] - p[1 + 2 * n:])
    nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(Mid)), "p": p, "f": ca.sum2(C), "g": gs}
    opts = {"ipopt.tol": IPOPT_TOL, "ipopt.constr_viol_tol": IPOPT_CONSTR_VIOL,
            "ipopt.max_iter": 1000, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "print_time": False, "error_on_fail": False}
    return ca.nlpsol(f"hs_reference_{N}", "ipopt", nlp, opts), gs.numel()


def solve(problem: Problem, seed, N: int) -> dict:
    """The Hermite–Simpson optimum J_N, started from the Solution ``seed`` (any T)."""
    solver, ng = _SOLVERS.get((problem.model.key, N), lambda: _build(problem.model, N))
    n, b, T = problem.n, problem.boundary, problem.T
    t = np.linspace(0.0, T, N + 1)
    tm = 0.5 * (t[:-1] + t[1:])

    def columns(tt):
        z = seed.rescaled_jet(tt, T).reshape(6, n, tt.size)
        return np.vstack([z[0], z[1], z[3]])               # q, q̇, u
    x0 = np.concatenate([columns(t).ravel(order="F"), columns(tm).ravel(order="F")])
    p = np.concatenate([[T], b.q0, b.v0, b.qT, b.vT])
    t0 = time.perf_counter()
    res = solver(x0=x0, p=p, lbg=0, ubg=0)
    stats = solver.stats()
    return {"N": N, "pi": float(res["f"]), "return_status": stats["return_status"],
            "success": bool(stats["success"]), "iterations": int(stats["iter_count"]),
            "seconds": time.perf_counter() - t0,
            "violation": float(np.max(np.abs(np.asarray(res["g"])))) if ng else 0.0}


def ladder(T: float) -> tuple[int, int, int]:
    """Meshes N, 2N, 4N with N = 50 per second of horizon (rounded up to whole seconds), so
    that the coarsest mesh is in the asymptotic range (h⁴ observed) on the shipped robots."""
    base = 50 * max(1, math.ceil(T - 1e-9))
    return base, 2 * base, 4 * base


def extrapolated(problem: Problem, seed) -> dict:
    """Richardson-extrapolated Hermite–Simpson PI over :func:`ladder` (module docstring)."""
    runs = [solve(problem, seed, N) for N in ladder(problem.T)]
    J = np.array([r["pi"] for r in runs])
    ok = all(r["success"] for r in runs)
    R1 = J[1:] + (J[1:] - J[:-1]) / 15.0
    R2 = R1[1] + (R1[1] - R1[0]) / 63.0
    d = np.diff(J)
    order = float(np.log2(abs(d[0] / d[1]))) if d[1] != 0 else float("nan")
    return {"pi": float(R2), "success": ok, "error_estimate": float(abs(R2 - R1[1])),
            "observed_order": order, "meshes": [r["N"] for r in runs],
            "values": J.tolist(), "iterations": [r["iterations"] for r in runs],
            "status": [r["return_status"] for r in runs],
            "seconds": float(sum(r["seconds"] for r in runs))}
