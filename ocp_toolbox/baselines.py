"""A competent user's own transcription, for the benchmark: CasADi Opti, Hermite–Simpson.

Not a backend. It is what a CasADi user who knows the tool writes in some fifty lines, so that
``ocp-toolbox bench`` can set the toolbox's tuned ``collocation`` beside it at equal accuracy
(issue 14: "fair, tuned baselines").

Transcription (Hermite–Simpson, separated form: Betts 2010, Sec. 4.6.6)
    N uniform intervals, h = T/N; unknowns x_k = (q_k, q̇_k) and u_k at the N + 1 nodes, the
    midpoint state x_m and the midpoint torque u_m of every interval. Constraints: the Hermite
    interpolation x_m = (x_k + x_{k+1})/2 + h/8 (f_k − f_{k+1}) and the Simpson defect
    x_{k+1} = x_k + h/6 (f_k + 4 f_m + f_{k+1}), f = (q̇, forward dynamics (2)); the boundary
    values. Cost: Simpson's rule of γ = ½ uᵀM⁻¹u (eq. 6). The PI is the NLP's cost (its error
    decays as h⁴).

What the user gives it (the choices a competent user makes, each the CasADi idiom): T and the
boundary values are ``opti.parameter`` s, so a sweep in T reuses one Opti; ``expand = True``
(the NLP as one SX graph); IPOPT with the exact Hessian and the toolbox's tolerance
(``tol = 1e-10``), quiet; the start is the toolbox's (the cubic through the boundary values, u
from the inverse dynamics), so both see the same start.

References
    J. T. Betts, *Practical Methods for Optimal Control and Estimation Using Nonlinear
    Programming*, 2nd ed., SIAM 2010, Sec. 4.6.6; J. A. E. Andersson et al., "CasADi," Math.
    Prog. Comp. 11, 2019 (Opti).
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .backends.starts import boundary_cubic, torque_along
from .equations import optimality_conditions
from .problem import Problem


class OptiHermiteSimpson:
    """The Opti transcription of ``problem``'s model with ``N`` intervals; :meth:`solve` takes
    any problem of the same model (another T, other boundary values) without a rebuild."""

    def __init__(self, problem: Problem, N: int, tol: float = 1e-10):
        self.N, self.n = N, n = int(N), problem.n
        self.oc = oc = optimality_conditions(problem.model)
        opti = self.opti = ca.Opti()
        X, U = opti.variable(2 * n, N + 1), opti.variable(n, N + 1)
        Xm, Um = opti.variable(2 * n, N), opti.variable(n, N)
        self.T, self.x0, self.xT = opti.parameter(), opti.parameter(2 * n), opti.parameter(2 * n)
        h = self.T / N

        def f(x, u):
            return ca.vertcat(x[n:, :], oc.forward_dynamics(x[:n, :], x[n:, :], u))

        fk, fm = f(X, U), f(Xm, Um)
        opti.subject_to(Xm == (X[:, :-1] + X[:, 1:]) / 2 + h / 8 * (fk[:, :-1] - fk[:, 1:]))
        opti.subject_to(X[:, 1:] == X[:, :-1] + h / 6 * (fk[:, :-1] + 4 * fm + fk[:, 1:]))
        opti.subject_to(X[:, 0] == self.x0)
        opti.subject_to(X[:, N] == self.xT)
        gk = oc.cost_integrand(X[:n, :], U)
        gm = oc.cost_integrand(Xm[:n, :], Um)
        opti.minimize(h / 6 * (ca.sum2(gk[:, :-1] + gk[:, 1:]) + 4 * ca.sum2(gm)))
        opti.solver("ipopt", {"expand": True, "print_time": False, "error_on_fail": False},
                    {"tol": tol, "print_level": 0, "sb": "yes"})
        self.vars = X, U, Xm, Um

    def solve(self, problem: Problem) -> dict:
        """Solve at ``problem``'s T and boundary values from the cubic start: the PI (the NLP's
        cost), IPOPT's iteration count and return status, and the wall time of the call."""
        t0 = time.perf_counter()
        b, N, n, opti = problem.boundary, self.N, self.n, self.opti
        X, U, Xm, Um = self.vars
        tk = np.linspace(0.0, problem.T, N + 1)
        tm = (tk[:-1] + tk[1:]) / 2
        for (x, u), t in (((X, U), tk), ((Xm, Um), tm)):
            path = boundary_cubic(problem, t)
            opti.set_initial(x, np.vstack([path[0], path[1]]))
            opti.set_initial(u, torque_along(self.oc, path)[0])
        opti.set_value(self.T, problem.T)
        opti.set_value(self.x0, np.concatenate([b.q0, b.v0]))
        opti.set_value(self.xT, np.concatenate([b.qT, b.vT]))
        sol = opti.solve_limited()          # a failure is a result (error_on_fail = False)
        stats = opti.stats()
        ok = bool(stats.get("success"))
        return {"pi": float(sol.value(opti.f)) if ok else None,
                "iterations": int(stats.get("iter_count", 0)),
                "return_status": str(stats.get("return_status")),
                "wall_time_s": time.perf_counter() - t0}


# -- the measurements behind the direct backends' tuning (for ocp-toolbox bench) -------------------
#: the settings timed against the shipped one, solver for solver on one NLP (see the docstring of
#: :mod:`ocp_toolbox.backends._ipopt`, "Tuning"): CasADi's own derivatives of the mapped MX
#: graph (the former setting), the same expanded to SX, the stage derivatives interpreted,
#: and IPOPT options, each on top of the shipped setting
TUNING_VARIANTS = {
    "casadi derivatives (MX)": ("auto", {}),
    "casadi derivatives, expand": ("auto", {"expand": True}),
    "stage derivatives, interpreted": ("interpreted", {}),
    "shipped": ("shipped", {}),
    "mumps_scaling 0": ("shipped", {"ipopt.mumps_scaling": 0,
                                    "ipopt.mumps_permuting_scaling": 0}),
    "fast_step_computation": ("shipped", {"ipopt.fast_step_computation": "yes"}),
    "constr_mult_init_max 0": ("shipped", {"ipopt.constr_mult_init_max": 0}),
    "mumps_pivot_order 0 (AMD)": ("shipped", {"ipopt.mumps_pivot_order": 0}),
    "mu_strategy adaptive": ("shipped", {"ipopt.mu_strategy": "adaptive"}),
    "limited-memory Hessian": ("shipped", {"ipopt.hessian_approximation": "limited-memory"}),
}


def tuning_benchmark(problem: Problem, backend: str = "collocation", nodes: int = 10,
                     rounds: int = 41, variants: dict | None = None) -> list[dict]:
    """Each setting of :data:`TUNING_VARIANTS` on the same NLP and start, solved in
    alternation ``rounds`` times (after an untimed solve each; the order shuffled in every
    round, with a fixed seed): median wall and process times of the IPOPT call, its creation
    time, iterations, return status and cost."""
    import os
    from .api import transcribe
    from .backends._ipopt import NLPSOL_OPTIONS, ipopt_options
    tr = transcribe(problem, backend=backend, nodes=nodes)
    tr.wait_compiled()
    x0, _ = tr.initial_guess(problem, "cubic")
    lbx, ubx, lbg, ubg = tr.torque_bounds(problem)
    args = dict(x0=x0, p=tr.parameter_values(problem), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    base = ipopt_options(tr.defaults)
    solvers, created = {}, {}
    for label, (derivatives, extra) in (variants or TUNING_VARIANTS).items():
        staged = tr.current_nlp() if derivatives == "shipped" else tr.staged
        opts = {**base, **(NLPSOL_OPTIONS if derivatives != "auto" else {}), **extra}
        if derivatives != "auto":
            opts.update(staged.functions)
        t0 = time.perf_counter()
        solvers[label] = ca.nlpsol(f"tuning_{len(solvers)}", "ipopt", staged.nlp(), opts)
        created[label] = time.perf_counter() - t0
        solvers[label](**args)
    wall = {k: [] for k in solvers}
    cpu = {k: [] for k in solvers}
    last = {}
    # a solve right after a heavier one runs with colder caches: in a fixed order every
    # setting after the heavy ones looked faster than the shipped one, which followed them
    order, rng = list(solvers), np.random.default_rng(20261225)
    for _ in range(rounds):
        rng.shuffle(order)
        for label in order:
            solver = solvers[label]
            c0, t0 = time.process_time(), time.perf_counter()
            out = solver(**args)
            wall[label].append(time.perf_counter() - t0)
            cpu[label].append(time.process_time() - c0)
            last[label] = (float(out["f"]), solver.stats())
    load = os.getloadavg()[0]
    return [{"backend": backend, "problem": problem.name, "T": problem.T, "nodes": nodes,
             "setting": label, "creation_s": created[label],
             "median_wall_s": float(np.median(wall[label])),
             "median_cpu_s": float(np.median(cpu[label])), "solves": rounds,
             "iterations": int(last[label][1].get("iter_count", -1)),
             "return_status": str(last[label][1].get("return_status")),
             "cost": last[label][0], "jit": tr.wait_compiled(), "load_average": load}
            for label in solvers]


def head_to_head(problem: Problem, collocation_nodes: int = 10, opti_nodes: int = 40,
                 rounds: int = 41) -> list[dict]:
    """The public ``ot.solve`` of the tuned ``collocation`` against :class:`OptiHermiteSimpson`'s
    :meth:`~OptiHermiteSimpson.solve`, each the whole call from the cubic start, in
    alternation (after an untimed solve each): median wall times, iterations and PIs.

    The defaults are the settings at which both reach a PI error of 1e-6 on two_link at T = 1
    (collocation: N = 10, degree 3; Hermite–Simpson: its error is 1.4e-6 at N = 32, h⁴)."""
    from .api import solve, transcribe
    transcribe(problem, backend="collocation", nodes=collocation_nodes).wait_compiled()
    opti = OptiHermiteSimpson(problem, opti_nodes)
    runs = {"collocation": lambda: solve(problem, backend="collocation",
                                         nodes=collocation_nodes),
            "opti hermite-simpson": lambda: opti.solve(problem)}
    for run in runs.values():
        run()
    times = {k: [] for k in runs}
    last = {}
    for _ in range(rounds):
        for label, run in runs.items():
            t0 = time.perf_counter()
            last[label] = run()
            times[label].append(time.perf_counter() - t0)
    sol, hs = last["collocation"], last["opti hermite-simpson"]
    return [{"method": "collocation", "nodes": collocation_nodes, "pi": sol.pi,
             "iterations": sol.niter, "median_wall_s": float(np.median(times["collocation"])),
             "solves": rounds},
            {"method": "opti hermite-simpson", "nodes": opti_nodes, "pi": hs["pi"],
             "iterations": hs["iterations"],
             "median_wall_s": float(np.median(times["opti hermite-simpson"])),
             "solves": rounds}]
