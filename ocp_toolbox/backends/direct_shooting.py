"""Direct multiple shooting of the minimum-effort problem, solved by IPOPT.

Problem (transcribed, not its optimality conditions)
    minimize J = ∫₀ᵀ ½ u_i M^ij(q) u_j dt (eq. 6) subject to the motion equations (2) as
    x' = (q̇, q̈(q, q̇, u)) with x = (q, q̇) and q̈ from
    :attr:`~ocp_toolbox.equations.OptimalityConditions.forward_dynamics` (which includes viscous
    friction when the model has it), the boundary values, and optionally |u_i| ≤ torque_max_i.

Control parametrization
    ``nodes`` = N uniform shooting intervals, h = T/N. The control is a C¹ piecewise-cubic
    Hermite spline: its unknowns are u_k and the derivative u'_k = du/d(t/T) = T u̇ at the N + 1
    nodes. So u̇ is continuous and ü is piecewise linear (both exist for the metrics and the
    control equations (10b)); the derivative unknowns are scaled by T so that they do not depend
    on the horizon.

Integration
    On every interval the state and the cost are integrated together, x̃ = (q, q̇, J) with
    J' = γ(q, u) = ½ uᵀM⁻¹u, by M = ``substeps`` steps of the classical 4th-order Runge–Kutta
    method, written as CasADi expressions (one function of one interval, mapped over the N
    intervals with ``Function.map``). IPOPT thus gets the exact first and second derivatives of
    the discretized problem by AD; an adaptive integrator (CVODES) would give sensitivities that are
    only as accurate as its tolerance, at the price of second-order sensitivity sweeps for the
    exact Hessian. RK4 samples u at the step ends and midpoints, 2M + 1 points per interval; M = 1
    is refused because then the samples (2N + 1) do not determine the spline's 2N + 2
    coefficients: one spline mode is invisible to the integrator and the cost, and the u between
    the samples is arbitrary.

    IPOPT gets the NLP as stages (:mod:`ocp_toolbox.backends.nlp_structure`): stage k is the
    interval of z_k = [x_k; u_k; u'_k; u_{k+1}; u'_{k+1}; x_{k+1}] with the constants (h, 1/N),
    so that one compiled library serves every N (tuning: :mod:`ocp_toolbox.backends._ipopt`).
    For small arms the stage is one SX expression and its derivatives CasADi's AD of it. For
    larger ones (:data:`COMPOSED_ABOVE`) that expression's Hessian is too large to compile
    (hundreds of thousands of instructions for ur5_arm3, millions for the 6-joint ur5, beyond
    the JIT limit): the stage functions are then MX compositions of the right side f of one
    RK4 evaluation and of its AD derivatives ∂f/∂y and ∇²(νᵀf), with the exact Hessian by a
    second-order adjoint (:meth:`DirectShooting._composed_stage`), whose libraries compile in
    seconds. The stage values and derivatives agree with the expanded ones to rounding
    (``tests/test_nlp_structure.py``).

    The nodal states x_1 … x_{N−1} are unknowns; x_0 = (q0, v0) is substituted and the last
    continuity condition reads x̃_N(h) = (qT, vT). T and the boundary values are NLP parameters,
    so continuation in T reuses the solver (``Solution.build_time_s == 0``).

Torque bounds
    |u_i| ≤ torque_max_i is imposed where the integrator samples u: at the nodes (simple bounds on
    u_k) and at the interior Runge–Kutta stage times of every interval, t_k + (j / 2M) h,
    j = 1 … 2M − 1 (linear constraints on the spline coefficients), M = ``substeps``. The cubic
    may overshoot slightly between these points.

Trajectories (``Solution.q_traj``, ``u_traj``)
    q is the quintic Hermite interpolant (eq. 13's basis) of (q, q̇, q̈) at the Runge–Kutta
    step points, q̈ being the forward dynamics there; u is the control spline itself, so u̇ and ü
    are its exact derivatives. ``breakpoints`` are the step points (a refinement of the shooting
    intervals). ``info["nlp_cost"]`` is the integrated J of the NLP.

Accuracy (measured; ``tests/test_direct_backends.py``, README "Backends")
    The PI error decays as (h/M)^4 (RK4). The defaults N = 40, M = 4 give the reference PIs of
    the shipped problems at T = 1 s to 1e-9 (one_link) and 1.4e-8 (two_link); N · M ≥ 80 reaches
    1e-6. IPOPT returns a local minimum, and the shooting NLP has more of them than the
    collocation NLP: from the cubic start, N = 20 at T = 3 s, q(T) = (1.1, 1.2) ends at PI 17.309
    instead of 16.863 (README); start from a neighbouring solution when in doubt.

Options
    {options}

Minimality (``Solution.minimality``)
    As for ``collocation``: the inertia of the KKT matrix
    (:mod:`ocp_toolbox.backends.nlp_second_order`).

Status codes: as for ``collocation`` (:mod:`ocp_toolbox.backends._ipopt`): 0 converged,
1 maximum iterations, 2 error in step computation, 3 diverging iterates, 4 infeasible problem
detected, 5 other IPOPT failure; ``info["return_status"]`` is IPOPT's return_status.

References
    H. G. Bock, K. J. Plitt, "A multiple shooting algorithm for direct solution of optimal control
    problems," IFAC Proc. 17(2), 1984; J. A. E. Andersson et al., "CasADi," Math. Prog. Comp. 11,
    2019; A. Wächter, L. T. Biegler, Math. Prog. 106, 2006 (IPOPT).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .. import hermite
from ..equations import optimality_conditions
from ..problem import Problem
from .base import Option, document_options
from ._ipopt import IPOPT_OPTIONS, IpoptBackend, guess_jet
from .integrators import rk4_steps
from .nlp_structure import StageFunctions, StagedNLP


#: above this many instructions of the right side f = h (q̇, q̈, γ) of one RK4 evaluation
#: (two_link's has about 100, ur5_arm3's about 640, ur5's about 1 600), the stage functions are
#: composed of f's derivatives (:meth:`DirectShooting._composed_stage`). The stage expanded as
#: one SX expression of its 4M evaluations has a Hessian some 35-60 times larger than the
#: stage: beyond the JIT limit for ur5_arm3 and ur5, so interpreted, and slow to build
COMPOSED_ABOVE = 300


def _cubic_weights(s: np.ndarray, r=None):
    """Weights of (u_k, u'_k, u_{k+1}, u'_{k+1}) in u(t_k + s h), u' = du/d(t/T), h = T/N:
    (len s, 4), the derivative columns times r = 1/N (a number, or a CasADi symbol so that the
    stage functions do not depend on N)."""
    B = hermite.local_basis(3, s)                          # (len s, side, field)
    if r is None:
        return np.stack([B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1]], axis=1)
    W = ca.DM(_cubic_weights(s))
    return ca.horzcat(W[:, 0], W[:, 1] * r, W[:, 2], W[:, 3] * r)


class DirectShooting(IpoptBackend):
    """Direct multiple shooting + IPOPT (see the module docstring)."""

    name = "direct-shooting"
    summary = ("direct multiple shooting of min ∫½uᵀM⁻¹u, C¹ cubic-spline control, RK4 by AD, "
               "IPOPT with exact Hessian")
    default_nodes = 40
    nodes_meaning = "shooting intervals N (h = T/N), each with `substeps` RK4 steps"
    pi_order = 4
    pi_tol_start = (4, 4.0)
    options = (
        Option("substeps", 4, "RK4 steps per shooting interval (>= 2, see the docstring)", int,
               minimum=2, maximum=200, structural=True),
    ) + IPOPT_OPTIONS

    @classmethod
    def estimate(cls, problem, nodes, options):
        """Memory and time of the NLP: N intervals of 4n unknowns, each with M RK4 substeps whose
        expression graph and exact Hessian grow as M."""
        n, M = problem.n, options.get("substeps", 4)
        memory = 8.0 * nodes * (16 * n * n * 20 + 200 * n * M) + 8.0 * 4000 * n * M
        return memory, 1e-7 * nodes * M * n * n * 200 + 1e-4 * M * n * n

    def build(self, problem: Problem) -> None:
        n, N, M = self.model.dof, self.nodes, self.structure["substeps"]
        self.oc = optimality_conditions(self.model)
        self.n_gap = 2 * n * N
        self.nc = nc = 2 * n * (N + 1)            # controls (u_k, u'_k) per node, then states
        # interior RK4 stage times, where the torque bounds are imposed (see the docstring)
        self.s_bound = np.arange(1, 2 * M) / (2 * M)
        self.composed = self._rhs_function().n_instructions() > COMPOSED_ABOVE
        self.interval, self.interval_states, stage = self.cached_stages(self._stage_functions)
        self.set_nlp(self._staged(stage, nc + 2 * n * (N - 1)))
        self.finish_build()

    def _stage_functions(self):
        """The interval functions (:meth:`_rk4_interval`) and the stage functions of
        z = [x_k; u_k; u'_k; u_{k+1}; u'_{k+1}; x_{k+1}]: the continuity gap, the torque
        samples if bounded, the cost; none depends on N (r = 1/N is an input)."""
        n = self.model.dof
        interval, states = self._rk4_interval()
        if self.composed:
            return interval, states, self._composed_stage()
        z, h, r = ca.SX.sym("z", 8 * n), ca.SX.sym("h"), ca.SX.sym("r")
        xk, c, xn = z[:2 * n], z[2 * n:6 * n], z[6 * n:]
        xend, cost = interval(xk, c, h, r)
        g = [xend - xn]
        if self.has_bounds:
            Wb = _cubic_weights(self.s_bound, r)             # (S, 4)
            g.append(ca.vec(ca.reshape(c, n, 4) @ Wb.T))
        stage = StageFunctions.of("shooting_stage", z, ca.vertcat(h, r), ca.vertcat(*g), cost)
        return interval, states, stage

    def _stage_key(self) -> tuple:
        return super()._stage_key() + (("composed", self.composed),)

    def _rhs_function(self) -> ca.Function:
        """f(y, h) = h (q̇, q̈, γ) of one RK4 evaluation, y = (q, q̇, u)."""
        n, oc = self.model.dof, self.oc
        q, v, u, h = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("u", n), ca.SX.sym("h")
        return ca.Function("shooting_rhs", [ca.vertcat(q, v, u), h],
                           [h * ca.vertcat(v, oc.forward_dynamics(q, v, u),
                                           oc.cost_integrand(q, u))])

    def _composed_stage(self) -> StageFunctions:
        """The stage functions as MX compositions of three small SX functions of the right
        side f(y) = h (q̇, q̈, γ) of one RK4 evaluation, y = (q, q̇, u): f, (f, ∂f/∂y) and
        ∇²_yy(νᵀf). Every other operation of an interval (the RK4 combinations, u = C w(s) of the
        spline coefficients) is linear in z, so with D_e = dy_e/dz the total derivative of
        evaluation e's input (forward through the steps) and ν_e the adjoint of its output
        (backward from the Lagrangian μᵀx̃_end, μ = (λ, σ)), the exact stage Hessian is

            ∇²_zz (σ c + λᵀ g) = Σ_e D_eᵀ ∇²_yy(ν_eᵀ f)(y_e) D_e

        (A. Griewank, A. Walther, *Evaluating Derivatives*, 2nd ed., SIAM 2008, ch. 4 and 5:
        second-order adjoints; the forward D and the adjoints ν are the first-order sweeps).
        The derivatives of f come from CasADi's AD. Used where the stage expanded as one SX
        expression is large (:data:`COMPOSED_ABOVE`): its Hessian is then over the JIT limit and
        interpreted, while the three functions of f compile in seconds (module docstring)."""
        n, M = self.model.dof, self.structure["substeps"]
        rhs = self._rhs_function()
        y, hs = rhs.sx_in()
        f = rhs(y, hs)
        nu = ca.SX.sym("nu", 2 * n + 1)
        rhs_jac = ca.Function("shooting_rhs_jac", [y, hs], [f, ca.jacobian(f, y)])
        rhs_hess = ca.Function("shooting_rhs_hess", [y, hs, nu],
                               [ca.hessian(ca.dot(nu, f), y)[0]])
        z, s = ca.MX.sym("z", 8 * n), ca.MX.sym("s", 2)
        h, r = s[0], s[1]
        C, xn = ca.reshape(z[2 * n:6 * n], n, 4), z[6 * n:]
        lam, sigma = ca.MX.sym("lam", 2 * n + self._bound_rows()), ca.MX.sym("sigma")

        def u_at(sv):
            w = _cubic_weights(np.array([sv]), r)                         # (1, 4)
            return ca.mtimes(C, w.T), ca.horzcat(ca.MX(n, 2 * n), ca.kron(w, ca.MX.eye(n)))

        x0 = ca.vertcat(z[:2 * n], 0)
        X = rk4_steps(lambda x, sv: rhs(ca.vertcat(x[:2 * n], u_at(sv)[0]), h), x0, M)[-1]
        bounds = self._bounds_of(C, r)
        value = ca.Function("shooting_stage_value", [z, s],
                            [ca.vertcat(X[:2 * n] - xn, bounds), X[2 * n]])
        # the same steps on [x̃ | D], D = dx̃/d(x_k, c): each evaluation gives (f, ∂f/∂y D_e),
        # and is recorded, in the order of the steps, for the backward sweep
        evals = []

        def rhs_and_derivative(Y, sv):
            u, du = u_at(sv)
            ye, De = ca.vertcat(Y[:2 * n, 0], u), ca.vertcat(Y[:2 * n, 1:], du)
            k, A = rhs_jac(ye, h)
            evals.append((ye, De, A))
            return ca.horzcat(k, ca.mtimes(A, De))
        D0 = np.zeros((2 * n + 1, 6 * n))
        D0[:2 * n, :2 * n] = np.eye(2 * n)                 # x_k; the cost J starts at 0
        Y = rk4_steps(rhs_and_derivative, ca.horzcat(x0, ca.DM(D0)), M)[-1]
        D = Y[:, 1:]
        jac = ca.vertcat(ca.horzcat(D[:2 * n, :], -ca.MX.eye(2 * n)),
                         ca.jacobian(bounds, z))
        grad = ca.densify(ca.vertcat(D[2 * n, :].T, ca.MX(2 * n, 1)))
        # adjoints of the evaluations' outputs, backward through the steps of
        # :func:`~ocp_toolbox.backends.integrators.rk4_step` (k_j's input is x̃ + a_j ds k_j-1,
        # x̃' = x̃ + ds/6 (k_1 + 2 k_2 + 2 k_3 + k_4)); the bound rows are linear in z and add
        # nothing to the Hessian
        mu = ca.vertcat(lam[:2 * n], sigma)
        nus, ds = [None] * len(evals), 1.0 / M

        def rho(A, nu_e):                    # the adjoint x̃ receives from an evaluation's input
            return ca.vertcat(ca.mtimes(A[:, :2 * n].T, nu_e), 0)
        for i in reversed(range(M)):
            A = [evals[4 * i + j][2] for j in range(4)]
            n4 = ds / 6 * mu
            n3 = ds / 3 * mu + ds * rho(A[3], n4)
            n2 = ds / 3 * mu + ds / 2 * rho(A[2], n3)
            n1 = ds / 6 * mu + ds / 2 * rho(A[1], n2)
            nus[4 * i:4 * i + 4] = [n1, n2, n3, n4]
            mu = mu + rho(A[0], n1) + rho(A[1], n2) + rho(A[2], n3) + rho(A[3], n4)
        H = 0
        for (ye, De, _), nu_e in zip(evals, nus):
            H = H + ca.mtimes([De.T, rhs_hess(ye, h, nu_e), De])
        return StageFunctions(
            value, ca.Function("shooting_stage_grad", [z, s], [grad]),
            ca.Function("shooting_stage_jac", [z, s], [jac]),
            ca.Function("shooting_stage_hess", [z, s, lam, sigma],
                        [ca.diagcat(H, ca.MX(2 * n, 2 * n))]))

    def _bound_rows(self) -> int:
        return self.model.dof * self.s_bound.size if self.has_bounds else 0

    def _bounds_of(self, C, r):
        """The torque samples of the bound rows (none without bounds)."""
        if not self.has_bounds:
            return ca.MX(0, 1)
        return ca.vec(ca.mtimes(C, _cubic_weights(self.s_bound, r).T))

    def _staged(self, stage: StageFunctions, nw: int) -> StagedNLP:
        """The NLP as N stages (x_0, x_N from p; see
        :mod:`ocp_toolbox.backends.nlp_structure`)."""
        n, N = self.model.dof, self.nodes
        w = ca.MX.sym("w", nw)
        p, T, q0, v0, qT, vT = self.parameter_symbols()
        nodes = [nw + 1 + np.arange(2 * n)]                  # x_0 = (q0, v0) from p
        nodes += [self.nc + (m - 1) * 2 * n + np.arange(2 * n) for m in range(1, N)]
        nodes += [nw + 1 + 2 * n + np.arange(2 * n)]         # x_N = (qT, vT) from p
        Z = np.vstack([np.vstack(nodes[:-1]).T,
                       2 * n * np.arange(N)[None, :] + np.arange(4 * n)[:, None],
                       np.vstack(nodes[1:]).T])
        gap = self.n_gap // N
        R = [gap * np.arange(N)[None, :] + np.arange(gap)[:, None]]
        if self.has_bounds:
            nb = n * self.s_bound.size
            R.append(self.n_gap + nb * np.arange(N)[None, :] + np.arange(nb)[:, None])
        return StagedNLP(stage, Z, np.vstack(R), ca.vertcat(T / N, 1.0 / N), w, p)

    # -- one shooting interval: (x_k, spline coefficients, h, 1/N) -> (x(t_k+1), ∫γ), states --
    def _symbols(self):
        n = self.model.dof
        return ca.SX.sym("xk", 2 * n), ca.SX.sym("c", n, 4), ca.SX.sym("h"), ca.SX.sym("r")

    def _rhs(self, x, u, h):
        """d(q, q̇, J)/ds with s = (t − t_k)/h: h (q̇, forward dynamics (2), γ of eq. (6))."""
        n, oc = self.model.dof, self.oc
        q, v = x[:n], x[n:2 * n]
        return h * ca.vertcat(v, oc.forward_dynamics(q, v, u), oc.cost_integrand(q, u))

    def _rk4_interval(self):
        n, M = self.model.dof, self.structure["substeps"]
        xk, c, h, r = self._symbols()

        def u_at(s):
            return c @ _cubic_weights(np.array([s]), r).T

        steps = rk4_steps(lambda x, s: self._rhs(x, u_at(s), h), ca.vertcat(xk, 0), M)
        x = steps[-1]
        states = [xk] + [xs[:2 * n] for xs in steps]
        args = [xk, ca.vec(c), h, r]
        return (ca.Function("shooting_interval", args, [x[:2 * n], x[2 * n]]),
                ca.Function("shooting_states", args, [ca.horzcat(*states)]))

    def initial_guess(self, problem: Problem, start):
        N, T = self.nodes, problem.T
        tk = np.linspace(0.0, T, N + 1)
        z, label = guess_jet(problem, start, tk)
        Uc = np.concatenate([z[3], T * z[4]])                  # (2n, N+1)
        X = np.concatenate([z[0], z[1]])[:, 1:N]               # (2n, N-1)
        return np.concatenate([Uc.T.ravel(), X.T.ravel()]), label

    def torque_bounds(self, problem: Problem):
        n, N = self.model.dof, self.nodes
        lbx = np.full(self.nx, -np.inf)
        ubx = np.full(self.nx, np.inf)
        lbg, ubg = self.lbg0.copy(), self.ubg0.copy()
        if problem.torque_max is not None:
            tm = np.asarray(problem.torque_max, float)
            u_idx = (np.arange(N + 1)[:, None] * 2 * n + np.arange(n)[None, :])   # u_k entries
            lbx[u_idx] = -tm
            ubx[u_idx] = tm
            tb = np.tile(tm, self.s_bound.size * N)
            lbg[self.n_gap:], ubg[self.n_gap:] = -tb, tb
        # without torque_max the NLP has no bound rows (torque_max is structural)
        return lbx, ubx, lbg, ubg

    def trajectories(self, problem: Problem, x: np.ndarray) -> dict:
        n, N, M, T = self.model.dof, self.nodes, self.structure["substeps"], problem.T
        b = problem.boundary
        Uc = x[:self.nc].reshape(N + 1, 2 * n).T               # (2n, N+1)
        X = x[self.nc:].reshape(N - 1, 2 * n).T
        XK = np.hstack([np.concatenate([b.q0, b.v0])[:, None], X])
        tk = np.linspace(0.0, T, N + 1)
        u_nodal = np.stack([Uc[:n], Uc[n:] / T])              # (2, n, N+1): u, u̇
        u_traj = hermite.HermiteInterpolant(3, tk, u_nodal)
        C = np.vstack([Uc[:, :N], Uc[:, 1:]])
        S = np.asarray(self.interval_states.map(N)(XK, C, T / N, 1.0 / N))      # (2n, N (M+1))
        S = S.reshape(2 * n, N, M + 1)
        xs = np.concatenate([S[:, :, :M].reshape(2 * n, N * M),
                             np.concatenate([b.qT, b.vT])[:, None]], axis=1)
        tf = np.linspace(0.0, T, N * M + 1)
        with np.errstate(all="ignore"):
            a = np.asarray(self.oc.forward_dynamics.map(tf.size)(xs[:n], xs[n:], u_traj(tf, 0)))
        q_traj = hermite.HermiteInterpolant(5, tf, np.stack([xs[:n], xs[n:], a]))
        nodal = {"q": np.hstack([XK[:n], b.qT[:, None]]), "dq": np.hstack([XK[n:], b.vT[:, None]]),
                 "u": u_nodal[0], "du": u_nodal[1]}
        # each interval's end state is the last of its RK4 samples
        gaps = S[:, :, M] - np.hstack([X, np.concatenate([b.qT, b.vT])[:, None]])
        info = {"substeps": M, "integrator": "rk4",
                "control": "C1 cubic Hermite spline (u, du/dt at the nodes)",
                "max_continuity_gap": float(np.max(np.abs(gaps))) if gaps.size else 0.0}
        return {"t": tk, "q_traj": q_traj, "u_traj": u_traj, "breakpoints": tf, "nodal": nodal,
                "info": info}


__doc__ = document_options(__doc__, DirectShooting)
