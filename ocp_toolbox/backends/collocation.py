"""Direct orthogonal collocation of the minimum-effort problem, solved by IPOPT.

Problem (transcribed, not its optimality conditions)
    minimize J = ∫₀ᵀ ½ u_i M^ij(q) u_j dt (eq. 6) subject to the motion equations (2),
    M q̈ + Γ q̇ q̇ + ∇V (+ F_v q̇) = u, written as x' = (q̇, M⁻¹(u − …)) with x = (q, q̇) through
    :attr:`~ocp_toolbox.equations.OptimalityConditions.forward_dynamics`, the boundary values
    q(0) = q0, q̇(0) = v0, q(T) = qT, q̇(T) = vT, and optionally |u_i| ≤ torque_max_i.

Discretization
    ``nodes`` = N uniform intervals, h = T/N. On interval k the state x is the polynomial of
    degree d (``degree``) through x_k at the interval start (τ = 0) and the d collocation points
    τ_1 … τ_d of the ``scheme`` (Gauss–Legendre or Radau IIA, from ``casadi.collocation_points``);
    the motion equations hold at the collocation points, and continuity x_{k+1} = x_k(τ = 1)
    links the intervals. The control unknowns are u at the collocation points; within an interval
    u is the polynomial of degree d − 1 through them (so u is smooth per interval and may jump at
    interval boundaries). The cost is the collocation quadrature h Σ_j w_j γ(q_kj, u_kj)
    (Gauss or Radau weights). The collocation equations and the cost are one CasADi function of
    one interval, mapped over the N intervals (``Function.map``).

    The NLP is handed to IPOPT as stages (:mod:`ocp_toolbox.backends.nlp_structure`): stage k
    is that interval function of z_k = [x_k; W[:, k]], and the gradient, Jacobian and Hessian
    of the Lagrangian are its AD, assembled (tuning and its measurements:
    :mod:`ocp_toolbox.backends._ipopt`).

    q0, v0 fix x_0; qT, vT enter as the equality x_N = (qT, vT). T and the boundary values are
    NLP parameters and the torque bounds are simple bounds on the control unknowns, so a sweep in
    T (or in boundary values, or in torque_max) reuses the solver. The torque bounds hold at the
    collocation points (the polynomial u may overshoot them slightly in between).

Trajectories (``Solution.q_traj``, ``u_traj``)
    q(t) is the q-part of the state polynomial, q̇(t) its v-part (equal to dq/dt at the
    collocation points, and exactly v0, vT at the ends), q̈(t) the time derivative of the
    v-part (equal to the forward dynamics at the collocation points); u, u̇, ü are the
    per-interval control polynomial and its derivatives. ``breakpoints`` are the interval
    boundaries, so :mod:`ocp_toolbox.metrics` integrates each polynomial piece by Gauss
    quadrature. ``info["nlp_cost"]`` is the NLP's own quadrature of J.

Accuracy (measured; ``tests/test_direct_backends.py``, README "Backends")
    The PI error decays as h^(2d) with Gauss–Legendre points and h^(2d−1) with Radau points (the
    orders of the collocation quadrature). The defaults (Legendre, d = 3, N = 40) give the
    reference PIs of the shipped problems at T = 1 s to their rounding (< 1e-9 relative); degree 3
    reaches 1e-6 from N = 10 (Legendre) or N = 20 (Radau). The motion residual ‖fᵐ‖ (18) off the
    collocation points is O(h^d); ‖fᶜ‖ (19) involves ü of the degree d − 1 control polynomial
    and converges slowly: it is a diagnostic here, not a measure of the transcription's accuracy.
    Like any local NLP method, IPOPT returns a local minimum; for long horizons (several
    extremals, ``results/stiffness_limit/``) start from a neighbouring solution.
    ``Solution.minimality`` says whether the NLP's solution is a strict local minimum
    (:mod:`ocp_toolbox.backends.nlp_second_order`).

Options
    {options}

Minimality (``Solution.minimality``)
    The reduced Hessian of the NLP's Lagrangian on the null space of the active constraints,
    by the inertia of the KKT matrix (:mod:`ocp_toolbox.backends.nlp_second_order`): 0.5 s at
    N = 1000 on two_link (22 000 unknowns, 16 000 constraints).

Status codes: 0 converged, 1 IPOPT's maximum iterations, 2 error in step computation (singular
KKT system), 3 diverging iterates / invalid numbers, 4 infeasible problem detected, 5 other
IPOPT failures; ``info["return_status"]`` holds IPOPT's return_status (see
:mod:`ocp_toolbox.backends._ipopt`).

References
    L. T. Biegler, *Nonlinear Programming*, SIAM 2010, ch. 10 (direct collocation);
    J. A. E. Andersson et al., "CasADi," Math. Prog. Comp. 11, 2019;
    A. Wächter, L. T. Biegler, "On the implementation of an interior-point filter line-search
    algorithm for large-scale nonlinear programming," Math. Prog. 106, 2006 (IPOPT).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.polynomial import Polynomial
import scipy.sparse as sps

from ..equations import optimality_conditions
from ..problem import Problem
from .base import Option, document_options
from ._ipopt import IPOPT_OPTIONS, IpoptBackend, guess_jet
from .nlp_structure import StageFunctions, StagedNLP

if TYPE_CHECKING:   # scipy.interpolate costs 0.5 s to import: only when a solution is built
    from scipy.interpolate import PPoly


def collocation_coefficients(degree: int, scheme: str):
    """Points and matrices of one interval on the reference τ ∈ [0, 1].

    Returns ``tau`` (d + 1 points, τ_0 = 0), ``C`` (d + 1, d) with C[r, j] = L_r'(τ_j),
    ``D`` (d + 1) with D[r] = L_r(1), and the quadrature weights ``w`` (d) of the collocation
    points, w_j = ∫₀¹ ℓ_j, where L are the Lagrange polynomials on τ_0 … τ_d and ℓ those on
    τ_1 … τ_d.
    """
    tau = np.r_[0.0, ca.collocation_points(degree, scheme)]
    d = degree
    C = np.zeros((d + 1, d))
    D = np.zeros(d + 1)
    for r in range(d + 1):
        L = _lagrange(tau, r)
        D[r] = L(1.0)
        C[r] = L.deriv()(tau[1:])
    w = np.array([_lagrange(tau[1:], j).integ()(1.0) for j in range(d)])
    return tau, C, D, w


def _lagrange(points, r) -> Polynomial:
    others = np.delete(points, r)
    if others.size == 0:          # one point: the constant 1 (degree = 1)
        return Polynomial([1.0])
    return Polynomial.fromroots(others) / np.prod(points[r] - others)


def _ppoly(values: np.ndarray, tau: np.ndarray, t_breaks: np.ndarray) -> PPoly:
    """Piecewise polynomials through ``values`` (N, len tau, n) at t_k + τ h."""
    N, m, n = values.shape
    h = np.diff(t_breaks)
    V = np.vander(tau, m, increasing=True)                       # V[r, p] = τ_r^p
    a = np.linalg.solve(V, values.transpose(1, 0, 2).reshape(m, -1)).reshape(m, N, n)
    a = a / h[None, :, None] ** np.arange(m)[:, None, None]        # powers of (t − t_k)
    from scipy.interpolate import PPoly
    return PPoly(a[::-1], t_breaks, extrapolate=True)


class _Piecewise:
    """(t, nu) -> d^ν/dt^ν of piecewise polynomials; ``pieces[nu] = (PPoly, derivative order)``."""

    def __init__(self, pieces: dict[int, tuple[PPoly, int]]):
        self.funcs = {nu: (pp.derivative(k) if k else pp) for nu, (pp, k) in pieces.items()}

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        if nu not in self.funcs:
            raise ValueError(f"derivative order {nu} not available (0..{max(self.funcs)})")
        return np.asarray(self.funcs[nu](np.atleast_1d(t))).T


class Collocation(IpoptBackend):
    """Direct orthogonal collocation + IPOPT (see the module docstring)."""

    name = "collocation"
    summary = ("direct orthogonal collocation (Gauss-Legendre or Radau) of min ∫½uᵀM⁻¹u, "
               "IPOPT with exact Hessian")
    default_nodes = 40
    nodes_meaning = "collocation intervals N (h = T/N), each with `degree` points"
    pi_tol_start = (5, 5.0)
    options = (
        Option("scheme", "legendre", "collocation points: Gauss-Legendre or Radau IIA", str,
               choices=("legendre", "radau"), structural=True),
        Option("degree", 3, "degree of the state polynomial = collocation points per interval "
               "(CasADi's collocation points exist up to degree 9)", int, minimum=1, maximum=9,
               structural=True),
    ) + IPOPT_OPTIONS

    @classmethod
    def order_of_pi(cls, options) -> int:
        """The order of the collocation quadrature: 2d (Gauss-Legendre), 2d - 1 (Radau)."""
        d = int(options["degree"])
        return 2 * d if options["scheme"] == "legendre" else 2 * d - 1

    @classmethod
    def estimate(cls, problem, nodes, options):
        """Memory and time of the NLP: N intervals of 3nd + 2n unknowns and 2n(d + 1)
        constraints; MUMPS' factors of the KKT matrix (banded in time) dominate."""
        n, d = problem.n, options.get("degree", 3)
        block = 3 * n * d + 2 * n + 2 * n * (d + 1)
        memory = 8.0 * nodes * block * block * 20
        return memory, 2e-8 * nodes * block ** 3 * 50         # some 50 IPOPT iterations

    def build(self, problem: Problem) -> None:
        n, N, d = self.model.dof, self.nodes, self.structure["degree"]
        self.oc = optimality_conditions(self.model)
        self.tau, C, D, w = collocation_coefficients(d, self.structure["scheme"])
        # decision matrix W: one column per interval = [x at τ_1..τ_d, u at τ_1..τ_d, x_{k+1}]
        self.nxc, self.nuc = 2 * n * d, n * d
        self.nw = nw = self.nxc + self.nuc + 2 * n
        self.interval, stage = self.cached_stages(lambda: self._stage_functions(C, D, w))
        idx = np.arange(nw * N).reshape(N, nw)                 # x index of W[row, k]
        self.u_index = idx[:, self.nxc:self.nxc + self.nuc]    # (N, n d), u fastest over joints
        self.set_nlp(self._staged(stage))
        self.finish_build()

    def _stage_functions(self, C, D, w):
        """The interval function (x_k, collocation states, controls, x_{k+1}, h) -> (collocation
        and continuity residuals, cost) and the stage functions of z = [x_k; W[:, k]]; they do
        not depend on N."""
        n, d, oc = self.model.dof, self.structure["degree"], self.oc
        xk = ca.SX.sym("xk", 2 * n)
        xc = ca.SX.sym("xc", 2 * n, d)
        uc = ca.SX.sym("uc", n, d)
        xn = ca.SX.sym("xn", 2 * n)
        h = ca.SX.sym("h")
        xall = ca.horzcat(xk, xc)
        dx = xall @ ca.DM(C)                                   # dx/dτ at the collocation points
        res, cost = [], 0
        for j in range(d):
            q, v, u = xc[:n, j], xc[n:, j], uc[:, j]
            res.append(dx[:, j] - h * ca.vertcat(v, oc.forward_dynamics(q, v, u)))
            cost += w[j] * oc.cost_integrand(q, u)
        interval = ca.Function("collocation_interval",
                               [xk, ca.vec(xc), ca.vec(uc), xn, h],
                               [ca.vertcat(*res, xall @ ca.DM(D) - xn), h * cost])
        z = ca.SX.sym("z", 2 * n + self.nw)
        o = 2 * n
        g, c = interval(z[:o], z[o:o + self.nxc], z[o + self.nxc:o + self.nxc + self.nuc],
                        z[-2 * n:], h)
        return interval, StageFunctions.of("collocation_stage", z, h, g, c)

    def _staged(self, stage: StageFunctions) -> StagedNLP:
        """The NLP as N stages z_k = [x_k; W[:, k]] (x_0 = (q0, v0) from p) and the linear rows
        x_N = (qT, vT) (see :mod:`ocp_toolbox.backends.nlp_structure`)."""
        n, N, nw = self.model.dof, self.nodes, self.nw
        ng = stage.value.size1_out(0)                          # rows of one stage
        W = ca.MX.sym("W", nw * N)
        p, T, q0, v0, qT, vT = self.parameter_symbols()
        last = np.arange(nw - 2 * n, nw)                        # rows of x_{k+1} in W[:, k]
        xk = np.vstack([nw * N + 1 + np.arange(2 * n)]          # x_0 = (q0, v0) from p
                       + [(k - 1) * nw + last for k in range(1, N)]).T
        Z = np.vstack([xk, nw * np.arange(N)[None, :] + np.arange(nw)[:, None]])
        R = ng * np.arange(N)[None, :] + np.arange(ng)[:, None]
        E = sps.csr_matrix((np.ones(2 * n), (np.arange(2 * n), (N - 1) * nw + last)),
                           shape=(2 * n, nw * N))
        linear = (E, ca.vertcat(qT, vT), N * ng + np.arange(2 * n))
        return StagedNLP(stage, Z, R, T / N, W, p, linear)

    # -- times of the unknowns ------------------------------------------------------------------
    def _grid(self, T: float):
        N = self.nodes
        tk = np.linspace(0.0, T, N + 1)
        tc = tk[:-1, None] + (T / N) * self.tau[None, 1:]      # (N, d)
        return tk, tc

    def initial_guess(self, problem: Problem, start):
        n, N, d = self.model.dof, self.nodes, self.structure["degree"]
        tk, tc = self._grid(problem.T)
        z, label = guess_jet(problem, start, np.concatenate([tc.ravel(), tk[1:]]))  # one pass
        zc, zn = z[:, :, :N * d], z[:, :, N * d:]
        W = np.zeros((N, self.nw))
        xc = np.concatenate([zc[0], zc[1]]).reshape(2 * n, N, d)      # (2n, N, d)
        W[:, :self.nxc] = xc.transpose(1, 2, 0).reshape(N, -1)
        uc = zc[3].reshape(n, N, d).transpose(1, 2, 0)                  # (N, d, n)
        W[:, self.nxc:self.nxc + self.nuc] = uc.reshape(N, -1)
        W[:, -2 * n:] = np.concatenate([zn[0], zn[1]]).T
        return W.ravel(), label

    def torque_bounds(self, problem: Problem):
        lbx = np.full(self.nx, -np.inf)
        ubx = np.full(self.nx, np.inf)
        if problem.torque_max is not None:
            tm = np.tile(np.asarray(problem.torque_max, float), self.structure["degree"])
            lbx[self.u_index] = -tm
            ubx[self.u_index] = tm
        return lbx, ubx, self.lbg0, self.ubg0

    def trajectories(self, problem: Problem, x: np.ndarray) -> dict:
        n, N, d = self.model.dof, self.nodes, self.structure["degree"]
        b = problem.boundary
        W = x.reshape(N, self.nw)
        xc = W[:, :self.nxc].reshape(N, d, 2 * n)
        uc = W[:, self.nxc:self.nxc + self.nuc].reshape(N, d, n)
        xn = W[:, -2 * n:]
        xk = np.vstack([np.concatenate([b.q0, b.v0]), xn[:-1]])
        tk, tc = self._grid(problem.T)
        states = np.concatenate([xk[:, None, :], xc], axis=1)            # (N, d+1, 2n)
        qp = _ppoly(states[..., :n], self.tau, tk)
        vp = _ppoly(states[..., n:], self.tau, tk)
        up = _ppoly(uc, self.tau[1:], tk)
        q_traj = _Piecewise({0: (qp, 0), 1: (vp, 0), 2: (vp, 1)})
        u_traj = _Piecewise({0: (up, 0), 1: (up, 1), 2: (up, 2)})
        x_nodes = np.vstack([xk, xn[-1:]])
        nodal = {"q": x_nodes[:, :n].T, "dq": x_nodes[:, n:].T}
        info = {"scheme": self.structure["scheme"], "degree": d,
                "control": f"polynomial of degree {d - 1} per interval through u at the "
                           "collocation points",
                "t_collocation": tc.ravel(), "u_collocation": uc.reshape(-1, n).T}
        return {"t": tk, "q_traj": q_traj, "u_traj": u_traj, "breakpoints": tk, "nodal": nodal,
                "info": info}


__doc__ = document_options(__doc__, Collocation)
