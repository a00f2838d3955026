"""Peer: scipy's ``solve_bvp`` on the Euler–Lagrange two-point problem of min J.

A comparison backend (``peer = True``): it hands the optimality conditions (10) to an
established general-purpose BVP solver instead of solving them with the project's own method.

Problem
    The optimality conditions (10) of min J = ∫₀ᵀ ½ u_i M^ij(q) u_j dt (eq. 6) as a first-order
    system in y = (q, q̇, u, u̇, J), 4n + 1 components::

        q' = q̇,  q̇' = q̈(q, q̇, u),  u' = u̇,  u̇' = ü(q, q̇, q̈, u, u̇),  J' = γ(q, u)

    with q̈ the forward dynamics (10a)
    (:attr:`~ocp_toolbox.equations.OptimalityConditions.forward_dynamics`) and ü from the
    control equations (10b) (:attr:`~ocp_toolbox.equations.OptimalityConditions.f_control`,
    which is affine in ü with the identity as coefficient; ü is solved from it with CasADi, not
    by hand). The last component integrates the cost γ = ½ uᵀM⁻¹u, so the PI is also available
    as the nodal value J(T) (``info["pi_state"]``), which has the collocation's error control.
    Boundary conditions: q(0) = q0, q̇(0) = v0, q(T) = qT, q̇(T) = vT, J(0) = 0 (4n + 1). The
    right-hand side and its Jacobian ∂f/∂y are CasADi functions (AD), mapped over the mesh points;
    the boundary Jacobians are constant.

Method
    ``scipy.integrate.solve_bvp``: 4th-order collocation (the 3-point Lobatto IIIA / cubic
    Hermite–Simpson scheme) with a damped Newton method and mesh refinement by control of the
    relative residual of the collocation polynomial (Kierzenka & Shampine). The mesh is
    refined until that residual is below ``tol`` on every interval, or ``max_nodes`` is
    exceeded. Measured on the shipped problems at T = 1 s (``tests/test_peers.py``):
    tol = 1e-6 gives PI errors of about 1e-9 relative, tol = 1e-8 about 1e-12, on a few hundred
    to a few thousand nodes (tol = 1e-9: 2822 nodes on two_link). At tol = 1e-10 the residual
    estimate reaches rounding on two_link and the mesh grows to any max_nodes given (100 000
    tried) without converging, so ``tol`` is refused below :data:`MIN_TOL` = 1e-9.

``nodes``
    Intervals of the initial, uniform mesh (default 50) on which the start is sampled. The
    accuracy is set by ``tol``, not by ``nodes``: solve_bvp adds nodes where the residual is
    too large (``Solution.info["mesh_nodes"]`` is the final count, ``t`` the final mesh).

Starts
    A :class:`~ocp_toolbox.solution.Solution` passed as ``start`` (time-rescaled to this T); else
    the ``start`` option. ``"collocation"`` (default) solves the problem first with the
    ``collocation`` backend on :data:`SEED_INTERVALS_PER_S` intervals per second (its time
    counts in ``solve_time_s``; ``info["seed"]``): the direct-then-indirect practice for
    optimality conditions with several extremals (von Stryk & Bulirsch). ``"cubic"`` and
    ``"straight"`` are the guesses of the direct backends (q through the boundary values, u from
    the inverse dynamics (2) along it); from them solve_bvp reaches the minimum at T = 1 s, but
    on two_link at T = 3 s its mesh grows to ``max_nodes`` (status 1, ``tests/test_peers.py``),
    and elsewhere they can lead it to another extremal. J is started at the cumulative
    trapezoid integral of γ.

Trajectories
    q, q̇, u, u̇ are the components of solve_bvp's C¹ cubic spline (``sol.sol``); q̈ and ü are
    the derivatives of the q̇ and u̇ components. ``breakpoints`` are the final mesh.

Minimality
    solve_bvp converges to whichever extremal of (10) is near its start, as every indirect
    method does. ``Solution.minimality`` is the Jacobi test of the path
    (:func:`ocp_toolbox.minimality.certify_path`: the second variation on a quintic Hermite
    space of 40 elements per second through the spline, computed on first access). From the
    straight start, the one-link arm held horizontal for T = 2.9 s is such an extremal: a
    saddle of Morse index 1, its conjugate point near 1.81 s (``tests/test_peers.py``).

Accuracy
    ``tol`` sets the accuracy; the PI error has no order in a resolution, so there is no
    ``pi_tol``. ``Solution.pi_error_estimate`` (computed on first access) is the difference
    from the PI of a second solve at tol / 10 started from the solution, times
    1 / (1 - 1/6): measured against ``results/references.csv`` (one_link and two_link at
    T = 1, 5 and 10 s, tol = 1e-5 … 1e-8: ``results/peer_accuracy/table.md``, ``python
    studies/peer_accuracy.py``), the finer solve's PI error was 6.6 to 124 times smaller, the
    difference alone 0.85 to 0.99 times the true error, the estimate 1.02 to 1.19 times it.
    Below tol = 1e-8 the finer solve would be below :data:`MIN_TOL`: no estimate. Where the
    finer solve exceeds ``max_nodes`` (two_link at T = 10 s from tol = 1e-7) there is none
    either, and ``error_estimate_method`` says why. The Jacobi test is checked against the
    finer solve's (:func:`ocp_toolbox.backends.accuracy.against_finer`).

Options
    {options}

Status codes: 0 converged (solve_bvp's status 0), 1 ``max_nodes`` exceeded (solve_bvp's 1),
2 singular collocation Jacobian (solve_bvp's 2), 3 non-finite values, 5 other failures
(solve_bvp's 3: the boundary conditions not met to ``bc_tol``); solve_bvp's own status and
message are in ``info["return_status"]`` and ``message``.

References
    J. Kierzenka, L. F. Shampine, "A BVP solver based on residual control and the Matlab PSE,"
    ACM Trans. Math. Softw. 27(3), 299–316, 2001.
    U. Ascher, R. Mattheij, R. Russell, *Numerical Solution of Boundary Value Problems for
    Ordinary Differential Equations*, SIAM, 1995.
    P. Virtanen et al., "SciPy 1.0," Nature Methods 17, 261–272, 2020 (``solve_bvp``).
    O. von Stryk, R. Bulirsch, "Direct and indirect methods for trajectory optimization,"
    Annals of Operations Research 37, 357–373, 1992 (a direct solution as the start of an
    indirect method).
"""
from __future__ import annotations

import math
import threading
import time
import weakref

import casadi as ca
import numpy as np

from ..cache import Cache
from ..equations import optimality_conditions
from ..errors import InputError
from ..minimality import certify_path
from ..problem import Problem
from ..solution import ErrorEstimate, Lazy, Solution
from .accuracy import against_finer, detached
from .base import Backend, Callback, Option, document_options
from .starts import check_start

#: below this solve_bvp's residual estimate is rounding and the mesh grows without end
MIN_TOL = 1e-9
#: resolution of the default start, a collocation solution (Legendre, degree 3)
SEED_INTERVALS_PER_S = 10
#: the PI error estimate's finer solve is at tol / TOL_STEP; its PI error was at least
#: MIN_GAIN times smaller than the coarser solve's in every case measured (6.6 to 124 times;
#: module docstring), so the difference of the two PIs, times 1 / (1 - 1 / MIN_GAIN), bounds
#: the coarser error
TOL_STEP, MIN_GAIN = 10.0, 6.0

_SYSTEMS = Cache("Euler-Lagrange first-order systems (scipy-bvp)", maxsize=16)


class EulerLagrangeSystem:
    """The first-order system y' = f(y) of the optimality conditions, for solve_bvp.

    y = (q, q̇, u, u̇, J) with 4n + 1 components (see the module docstring). Use
    :func:`euler_lagrange_system`, which builds one per model and form.
    """

    def __init__(self, model, form: str = "euler_lagrange"):
        oc = optimality_conditions(model, form)
        self.n = n = oc.n
        self.m = 4 * n + 1
        self.oc = oc
        q, dq, u, du = oc.q_sym, oc.dq, oc.u, oc.du
        ddq = oc.forward_dynamics(q, dq, u)
        f_c = ca.substitute(oc.f_control, oc.ddq, ddq)
        # (10b) is affine in ü: ü = ü₀ - (∂f_c/∂ü)⁻¹ f_c(ü₀), exact for any ü₀ (here 0)
        d_ddu = ca.jacobian(f_c, oc.ddu)
        f_c0 = ca.substitute(f_c, oc.ddu, ca.SX.zeros(n))
        if not d_ddu.is_constant():
            raise InputError("the control equations are not linear in ü with a constant "
                             "coefficient", model.source, "solver.control_form")
        ddu = -ca.mtimes(ca.DM(np.linalg.inv(np.asarray(ca.DM(d_ddu)))), f_c0)
        J = ca.SX.sym("J")
        y = ca.vertcat(q, dq, u, du, J)
        f = ca.vertcat(dq, ddq, du, ddu, oc.cost_integrand(q, u))
        self.rhs = ca.Function("el_rhs", [y], [f], ["y"], ["f"])
        self.rhs_jacobian = ca.Function("el_rhs_jac", [y], [ca.jacobian(f, y)], ["y"], ["J"])
        self._maps: dict[tuple[str, int], ca.Function] = {}
        self._lock = threading.Lock()
        # constant boundary Jacobians of (q(0), q̇(0), q(T), q̇(T), J(0)) - values
        self.bc_a = np.zeros((self.m, self.m))
        self.bc_b = np.zeros((self.m, self.m))
        for i in range(2 * n):
            self.bc_a[i, i] = 1.0
            self.bc_b[2 * n + i, i] = 1.0
        self.bc_a[4 * n, 4 * n] = 1.0

    def _mapped(self, name: str, size: int) -> ca.Function:
        with self._lock:
            key = (name, size)
            if key not in self._maps:
                if len(self._maps) > 32:      # solve_bvp changes the mesh size a few times
                    self._maps.clear()
                self._maps[key] = getattr(self, name).map(size)
            return self._maps[key]

    def fun(self, x, Y) -> np.ndarray:
        """f(y) at every column of Y, (m, k) (solve_bvp's ``fun``)."""
        return np.asarray(self._mapped("rhs", Y.shape[1])(Y))

    def fun_jac(self, x, Y) -> np.ndarray:
        """∂f/∂y at every column of Y, (m, m, k) (solve_bvp's ``fun_jac``)."""
        k, m = Y.shape[1], self.m
        jac = np.asarray(self._mapped("rhs_jacobian", k)(Y))       # (m, m k), blocks per point
        return jac.reshape(m, k, m).transpose(0, 2, 1)

    def bc_functions(self, problem: Problem):
        """solve_bvp's ``bc`` and ``bc_jac`` for the problem's boundary values."""
        b, n = problem.boundary, self.n
        target = np.concatenate([b.q0, b.v0, b.qT, b.vT])

        def bc(ya, yb):
            return np.concatenate([ya[:2 * n], yb[:2 * n], ya[-1:]]) - np.r_[target, 0.0]

        return bc, (lambda ya, yb: (self.bc_a, self.bc_b))

    def start_values(self, problem: Problem, start, x):
        """Y (m, len x) sampled from a Solution or a named guess ("cubic", "straight"); and the
        start's label."""
        from ._ipopt import guess_jet
        z, label = guess_jet(problem, start, x)                  # q, q̇, q̈, u, u̇
        q, dq, u, du = z[0], z[1], z[3], z[4]
        gamma = np.asarray(self.oc.cost_integrand.map(x.size)(q, u)).ravel()
        from scipy.integrate import cumulative_trapezoid
        J = cumulative_trapezoid(gamma, x, initial=0.0)
        return np.vstack([q, dq, u, du, J]), label

    def solve(self, problem: Problem, x, Y, tol: float, bc_tol: float, max_nodes: int,
              verbose: int = 0):
        """scipy's solve_bvp on mesh ``x`` from ``Y``; returns its result object."""
        bc, bc_jac = self.bc_functions(problem)
        with np.errstate(all="ignore"):
            from scipy.integrate import solve_bvp
            return solve_bvp(self.fun, bc, x, Y, fun_jac=self.fun_jac, bc_jac=bc_jac, tol=tol,
                             bc_tol=bc_tol, max_nodes=max_nodes, verbose=verbose)

    def trajectories(self, result):
        """(q_traj, u_traj) callables ``(t, nu)`` from solve_bvp's cubic spline."""
        n, pp = self.n, result.sol
        dpp = pp.derivative()

        def part(lo):
            def traj(t, nu=0):
                t = np.atleast_1d(t)
                if nu == 0:
                    return pp(t)[lo:lo + n]
                if nu == 1:
                    return pp(t)[lo + n:lo + 2 * n]
                if nu == 2:
                    return dpp(t)[lo + n:lo + 2 * n]
                raise ValueError(f"derivative order {nu} not available (0..2)")
            return traj
        return part(0), part(2 * n)


def euler_lagrange_system(model, form: str = "euler_lagrange") -> EulerLagrangeSystem:
    """The (cached) first-order system of ``model``'s optimality conditions."""
    return _SYSTEMS.get((model.key, form), lambda: EulerLagrangeSystem(model, form))


_STATUS = {0: 0, 1: 1, 2: 2, 3: 5}


class ScipyBVP(Backend):
    """Peer: scipy's solve_bvp on the Euler–Lagrange two-point problem (module docstring)."""

    name = "scipy-bvp"
    summary = ("peer: scipy.integrate.solve_bvp (4th-order collocation, residual control) on "
               "the Euler-Lagrange two-point problem (10)")
    peer = True
    requires = None           # scipy is a dependency of the toolbox
    default_nodes = 50
    nodes_meaning = ("intervals of the initial uniform mesh; solve_bvp refines it until the "
                     "residual is below `tol` (the accuracy is set by `tol`)")
    options = (
        Option("tol", 1e-6, f"solve_bvp's tol: relative residual of the collocation "
               f"polynomial (>= {MIN_TOL:g}); sets the accuracy", float, positive=True,
               minimum=MIN_TOL),
        Option("bc_tol", 1e-10, "solve_bvp's bc_tol: absolute residual of the boundary values",
               float, positive=True),
        Option("max_nodes", 10000, "solve_bvp's max_nodes: mesh size at which it gives up",
               int, minimum=2),
        Option("start", "collocation", "initial guess without a start solution: a coarse "
               "collocation solution (SEED_INTERVALS_PER_S intervals per second), or the cubic "
               "q(t) through the boundary values or the straight line with u from (2)", str,
               choices=("collocation", "cubic", "straight")),
        Option("control_form", "euler_lagrange", "form of the control equations (10b)", str,
               choices=("euler_lagrange", "covariant", "auto"), structural=True),
        Option("verbose", False, "print solve_bvp's progress (verbose = 2)", bool),
    )

    size_options = ("max_nodes",)

    @classmethod
    def estimate(cls, problem, nodes, options):
        """Memory and time of solve_bvp on a mesh of up to max(nodes, max_nodes) points of the
        4n states: its sparse Jacobian's blocks and their LU, some 30 iterations."""
        mesh, ny = max(nodes, options.get("max_nodes", 10000)), 4 * problem.n
        return 8.0 * mesh * ny * ny * 20, 30 * 2e-8 * mesh * ny ** 3

    @classmethod
    def no_estimate_reason(cls) -> str:
        return ("its accuracy is set by its option tol, solve_bvp's residual tolerance, not by "
                "a resolution")

    def build(self, problem: Problem) -> None:
        self.system = euler_lagrange_system(self.model, self.structure["control_form"])

    @staticmethod
    def _seed(problem: Problem, info: dict):
        """The default start: a coarse collocation solution (its time counts in this solve)."""
        from .base import transcription
        from .collocation import Collocation
        nodes = SEED_INTERVALS_PER_S * max(1, math.ceil(problem.T - 1e-9))
        options = Collocation.resolve_options(problem.solver.options_for("collocation"))
        seed = transcription(Collocation, problem, nodes, options).solve(problem)
        info["seed"] = {"backend": "collocation", "nodes": nodes, "status": seed.status_name,
                        "pi": seed.pi}
        # an unconverged seed is still a guess; the cubic would be the alternative
        return seed

    def run(self, problem: Problem, opts, start, callback: Callback | None) -> Solution:
        t0 = time.perf_counter()
        sys_ = self.system
        x = np.linspace(0.0, problem.T, self.nodes + 1)
        info: dict = {}
        start = check_start(start, problem, ("collocation", "cubic", "straight"), opts["start"])
        if start == "collocation":
            start = self._seed(problem, info)
        Y, label = sys_.start_values(problem, start, x)
        if "seed" in info:
            label = f"collocation solution, N = {info['seed']['nodes']}"
        res = sys_.solve(problem, x, Y, opts["tol"], opts["bc_tol"], opts["max_nodes"],
                         2 if opts["verbose"] else 0)
        status = _STATUS.get(int(res.status), 5)
        if status == 0 and not np.all(np.isfinite(res.y)):
            status = 3
        worst = float(np.max(res.rms_residuals)) if res.rms_residuals.size else float("nan")
        info.update({"start": label, "return_status": int(res.status),
                     "mesh_nodes": int(res.x.size),
                     "max_rms_residual": worst, "pi_state": float(res.y[-1, -1]),
                     "tol": opts["tol"], "peer": "scipy.integrate.solve_bvp"})
        history = [{"iteration": int(res.niter), "mesh_nodes": int(res.x.size),
                    "max_rms_residual": worst}]
        if callback is not None:
            callback(dict(history[0], backend=self.name))
        q_traj, u_traj = sys_.trajectories(res)
        message = (f"solve_bvp: {res.message} ({res.x.size} mesh nodes, max relative residual "
                   f"{worst:.1e}, tol = {opts['tol']:g}; start: {label})")
        sol = Solution(backend=self.name, problem=problem, status=status, message=message,
                       niter=int(res.niter), nodes=self.nodes, t=res.x, q_traj=q_traj,
                       u_traj=u_traj, breakpoints=res.x,
                       nodal={"q": res.y[:self.model.dof],
                              "dq": res.y[self.model.dof:2 * self.model.dof]},
                       history=history, solve_time_s=time.perf_counter() - t0, info=info)
        sol.certificate = Lazy(lambda: certify_path(sol))      # computed on first access
        if status == 0:
            # by a weak reference, so that the estimate does not keep the solution alive
            ref = weakref.ref(sol)
            sol.estimate = Lazy(lambda: self._estimate(problem, opts, detached(ref())))
        return sol

    def _estimate(self, problem: Problem, opts, sol: Solution) -> ErrorEstimate:
        """The PI error estimate of a converged ``sol`` against a solve at tol / TOL_STEP
        (module docstring, "Accuracy")."""
        tol = opts["tol"] / TOL_STEP
        if tol < MIN_TOL:
            return ErrorEstimate(None, f"not estimated: the finer solve's tol = {tol:g} would "
                                       f"be below {MIN_TOL:g}, where solve_bvp's residual is "
                                       "rounding")
        fine = self.solve_with(problem, {**opts, "tol": tol}, start=sol)
        factor = 1.0 / (1.0 - 1.0 / MIN_GAIN)
        return against_finer(sol, fine, factor, f"the difference from the solve at tol = "
                             f"{tol:g} from this solution, times {factor:.2g} "
                             "(ocp_toolbox.backends.scipy_bvp, Accuracy)",
                             f"tol = {opts['tol']:g}", f"tol = {tol:g}")


__doc__ = document_options(__doc__, ScipyBVP)
