"""Indirect (multiple) shooting on the two-point boundary-value problem (10).

The analogue of the paper's "NDSolve (Shooting)" reference solver (Rojas-Quintero et al. 2021,
Section IV, Table 1 and Fig. 4), with multiple shooting as an option.

Method
    The optimality conditions (10) are written as a first-order system in the state
    x = (q, q̇, u, u̇) (4n values):

    * (10a), the motion equations (2), give q̈ = ``forward_dynamics(q, q̇, u)``;
    * (10b), the control equations, are linear in ü with unit coefficient (f^c = ü + ...,
      checked symbolically at build time), so ü = −f^c(q, q̇, q̈, u, u̇, ü = 0).

    Both come from :func:`ocp_toolbox.equations.optimality_conditions` (nothing is derived by
    hand). The horizon is normalized: on segment k of K, τ = (t − t_k) K / T ∈ [0, 1] and
    dx/dτ = (T/K) f(x), so T is a *parameter* of the integrator and a sweep over T or over the
    boundary values reuses the same CasADi functions (``Solution.build_time_s == 0``).

    Unknowns: for K = 1 (single shooting) u(0) and u̇(0) (2n values; q(0), q̇(0) are given);
    for K > 1 also the full state x(t_k) at the start of segments k = 1 … K−1, 2n + 4n(K−1) in
    all. Equations: continuity x(t_k⁻) = x(t_k) at the K−1 interior segment starts, and the
    terminal conditions q(T) = qT, q̇(T) = vT. The system is square and is solved by Newton's
    method (dense LU; the block structure is assembled from the segment sensitivities).

Sensitivities
    S_k = ∂x(t_{k+1}⁻)/∂x(t_k) comes from the variational equations S' = (∂f/∂x) S (∂f/∂x by
    CasADi's AD), integrated together with x; all K segments are integrated in one mapped
    CasADi call. For RK4 this is exactly the derivative of the discrete RK4 map (explicit
    Runge–Kutta methods commute with linearization), so Newton converges quadratically to
    max|R| ~ 1e-14. With CVODES the same augmented system is integrated (in development this
    was several times cheaper than CasADi's own CVODES forward sensitivities).

Compiled right-hand sides (option ``jit``)
    With RK4 the steps call the right-hand side f and its variational equations as two CasADi
    functions of the model (``shooting_rhs``, ``shooting_sensitivity`` of
    :class:`~ocp_toolbox.equations.OptimalityConditions`), compiled to C in the background
    (:mod:`ocp_toolbox.codegen`, cached on disk) and used from the next attempt on; until then,
    without a compiler or with ``jit = "off"``, CasADi's interpreter evaluates them. The
    operations are the same either way, so are the iterates, to the last bit
    (``tests/test_indirect_shooting.py``); ``info["jit"]`` says which ran, and ``python
    studies/indirect_shooting_scan.py bench`` times both.

Integrators (option ``integrator``)
    ``"rk4"`` (default): the classical 4th-order Runge–Kutta method with fixed steps, written
    as CasADi expressions: ``steps`` (default 1000) steps over [0, T], rounded up to a whole
    number per segment (⌈steps / K⌉), whatever ``nodes`` is.
    ``"cvodes"``: SUNDIALS CVODES (BDF) with ``abstol`` = ``reltol`` = 1e-12 on the state and
    its sensitivities. RK4 is the default because its cost per Newton iteration is fixed, while
    CVODES's grows with T, K and with poor iterates that make (10) stiff; the two agree to the
    RK4 error (``tests/test_indirect_shooting.py``), and ``python
    studies/indirect_shooting_scan.py bench`` times them side by side.
    CVODES failures are reported with its own diagnosis and the time it reached.

Meaning of ``nodes``
    The number of uniform output intervals over [0, T] (default 100), rounded up to a multiple
    of ``segments``: ``Solution.t`` and ``Solution.nodal``. It sets the output resolution only;
    the PI, ‖fᵐ‖ and ‖fᶜ‖ do not depend on it. The integration error is set by ``steps`` (RK4,
    decaying as (T/steps)⁴) or by ``abstol``/``reltol`` (CVODES).

Trajectory callables
    The integration samples every segment at ⌈steps / K⌉ uniform points (the RK4 steps; for
    CVODES its output points). At every sample the integrated (q, q̇, u, u̇) are completed by q̈
    and ü from the right-hand side above (the exact derivatives of the integrated trajectory),
    and q_traj, u_traj are the quintic Hermite interpolants
    (:class:`ocp_toolbox.hermite.HermiteInterpolant`, degree 5) of (q, q̇, q̈) and (u, u̇, ü)
    through every sample, which are also the ``breakpoints``; the output nodal values are the
    interpolants at the output grid. :mod:`ocp_toolbox.metrics` then measures PI, ‖fᵐ‖ and ‖fᶜ‖
    of the shooting solution; the residuals fall as (T/steps)³ (``tests/test_indirect_shooting.py``
    measures it). At interior segment starts the samples are the unknowns x(t_k), which match
    the integrated x(t_k⁻) to ``tol``.

Starts (option ``start``)
    ``"cubic"`` (default): u(0), u̇(0) from ``inverse_dynamics`` along the cubic q_c(t) that
    meets the four boundary values (u̇ is the exact time derivative, by AD). For the double
    integrator q̈ = u with the cost ∫ u² this *is* the solution; the HFE "linearized" start has
    no shooting analogue. For K > 1 the states at t_1 … t_K−1 are then obtained by integrating
    (10) from x(0) through the segments, so that the first iterate is the single-shooting
    trajectory; where that integration fails, the cubic's state (q_c, q̇_c, u and u̇ from the
    inverse dynamics) is used and the propagation restarts there. ``"cubic_states"``: the
    cubic's state at every segment start, without propagation (a poorer start than the
    propagated one: ``studies/indirect_shooting_scan.py`` compares them). ``"zero"``:
    u(0) = u̇(0) = 0, propagated.
    A :class:`~ocp_toolbox.solution.Solution` of any backend may be passed instead: it is
    time-rescaled to this T (:meth:`Solution.rescaled_jet`) and sampled at the segment starts.

Newton iteration
    Stops when max|R| ≤ ``tol``, R the stacked continuity defects and terminal errors (rad,
    rad/s, N m, N m/s). Damping (option ``damping``):

    * ``"armijo"`` (default): halve the step until ½‖R‖² decreases by the Armijo factor
      (at most 30 halvings; a failed trial integration counts as no decrease);
    * ``"natural"``: Deuflhard's restricted natural monotonicity test on the simplified Newton
      correction (invariant to the scaling of the equations);
    * ``"none"``: full steps, as a plain shooting code does.

    With ``globalization = "auto"`` (the default) this iteration is the first attempt of
    :mod:`ocp_toolbox.backends.globalization`; where no attempt on the K segments given ends at
    a certified minimum, the chain polishes its finest descent path on 4K, 16K and 64K segments
    (:data:`SEGMENT_FACTORS`; ``info["segments"]`` says which K the solution has). ``"none"`` is
    the single iteration of a plain shooting code, on K segments. The longest horizon each
    setting reaches from the cold start, and which extremal it finds, are measured by
    ``ocp-toolbox study studies/stiffness_limit.toml`` (``results/stiffness_limit/``) and, per
    damping and number of segments, by ``python studies/indirect_shooting_scan.py scan``
    (``results/indirect_shooting/``).

Initial-value problems
    Without qT, vT the free motion (10a) with u = 0 is integrated from (q(0), q̇(0)) (no Newton
    iteration; ``segments`` is ignored).

Options
    {options}

Status codes: 0 terminal conditions met; 1 maximum number of Newton iterations; 2 singular
Newton matrix; 3 non-finite values (the integration blew up; the message gives the time);
5 CVODES failed, or the damping found no acceptable step. See :mod:`ocp_toolbox.solution`.
A failed run still returns the trajectory of its last accepted iterate (for diagnosis).

Indirect shooting has a small region of convergence for long horizons (the state transition
of (10) grows exponentially in T), and it may converge to an extremal of (10) that is not the
minimum. ``info`` records u(0), u̇(0) of the last accepted iterate (they identify the
extremal), the terminal and continuity errors, and ``history`` the residual norm, step, damping
factor and condition estimate of every iteration, so that a study can compare branches.

References
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, "Optimal control of robotic systems
    using finite elements for time integration of covariant control equations," IEEE Access 9,
    104980–105001, 2021.
    J. Stoer, R. Bulirsch, *Introduction to Numerical Analysis*, 3rd ed., Springer 2002, §7.3
    (shooting and multiple shooting).
    P. Deuflhard, *Newton Methods for Nonlinear Problems*, Springer 2004, §3.3 (natural
    monotonicity) and §7.1 (multiple shooting).
"""
from __future__ import annotations

import math
import re
import threading
import time

import casadi as ca
import numpy as np

from .. import hermite
from ..equations import optimality_conditions
from ..errors import InputError
from ..minimality import certify_path, path_space, positive_definite
from ..problem import Problem
from ..solution import Certificate, Lazy, Solution
from . import globalization
from .base import Backend, Callback, Option, document_options, jit_option, transcription
from .buffers import BufferedCall, call
from .integrators import rk4_step
from .newton import NewtonFailure, ResidualTest, newton
from .newton import damping as damping_strategy
from .shooting_system import ShootingSystem, captured_stderr, first_line, iterations
from .starts import boundary_cubic, check_start, torque_along


#: ``globalization = "auto"``: the numbers of segments tried, as multiples of the given K, when
#: no attempt with K ends at a certified minimum (single shooting's sensitivity grows like
#: exp(λT); K segments divide the exponent by K)
SEGMENT_FACTORS = (4, 16, 64)
#: the fewest RK4 steps per segment an escalation keeps
MIN_SEGMENT_STEPS = 8


def _per_segment(count: int, K: int) -> int:
    """``count`` rounded up to a whole, positive number per segment of K (RK4 steps, output
    intervals)."""
    return K * max(1, math.ceil(int(count) / K))


class IndirectShooting(Backend):
    """Indirect single/multiple shooting on (10) (see the module docstring)."""

    name = "indirect-shooting"
    summary = "indirect single/multiple shooting on the optimality conditions (10), Newton"
    default_nodes = 100
    nodes_meaning = ("output intervals over [0, T] (rounded up to a multiple of segments); "
                     "the RK4 steps are set by the option steps")
    supports_bounds = False
    supports_ivp = True
    pi_order = 4                        # RK4, in steps
    resolution_option = "steps"
    pi_tol_start = (20, 20.0)
    max_resolution = 64000
    options = (
        Option("segments", 1, "number of shooting segments K (1 = single shooting)", int,
               minimum=1, maximum=100000, structural=True),
        Option("integrator", "rk4", "fixed-step RK4 or CVODES (adaptive BDF)", str,
               choices=("cvodes", "rk4"), structural=True),
        Option("abstol", 1e-12, "CVODES absolute tolerance", float, positive=True,
               maximum=1e-3, structural=True),
        Option("reltol", 1e-12, "CVODES relative tolerance", float, positive=True,
               maximum=1e-3, structural=True),
        Option("max_num_steps", 10000, "CVODES steps allowed between two samples", int,
               minimum=1, maximum=10**8, structural=True),
        Option("steps", 1000, "RK4 steps over [0, T] (CVODES: output samples), rounded up to a "
               "whole number per segment; they set the accuracy", int, minimum=1, maximum=10**8,
               structural=True),
        Option("tol", 1e-9, "stop when max|continuity defects, q(T) − qT, q̇(T) − vT| ≤ tol "
               "(at most 1e-8: a converged solution meets its boundary values to 1e-8)",
               float, positive=True, maximum=1e-8),
        Option("max_iterations", 50, "maximum number of Newton iterations", int, minimum=1,
               maximum=100000),
        Option("damping", "armijo", "'armijo': backtracking on ½‖R‖²; 'natural': Deuflhard's "
               "natural monotonicity test; 'none': full steps", str,
               choices=("armijo", "natural", "none")),
        globalization.OPTION,
        Option("start", "cubic", "initial guess: u(0), u̇(0) from the inverse dynamics along the "
               "boundary cubic, propagated through the segments; 'cubic_states': the cubic at "
               "every segment start; 'zero': u(0) = u̇(0) = 0, propagated", str,
               choices=("cubic", "cubic_states", "zero")),
        Option("control_form", "auto", "form of the control equations (10b)", str,
               choices=("auto", "covariant", "euler_lagrange"), structural=True),
        jit_option("right-hand sides of (10) and their variational equations (RK4)"),
    )

    @classmethod
    def order_of_pi(cls, options) -> int | None:
        return cls.pi_order if options["integrator"] == "rk4" else None

    @classmethod
    def no_estimate_reason(cls) -> str:
        return "with integrator = 'cvodes' the error is set by abstol and reltol, not by steps"

    continuation_info = ("segments",)

    @classmethod
    def continuation_options(cls, options, start):
        """On the segments of ``start`` where it has more than ``options`` (the auto chain
        added them): single shooting from a start on which its integration blew up blows up
        again (ur5_arm3 at T = 3 s: it reached its iteration limit, where the start's 4
        segments converge in a few steps; ``tests/test_indirect_shooting.py``), and the
        K-segment system has the same solution, its RK4 steps only cut at the segment ends.
        Kept only while every segment has :data:`MIN_SEGMENT_STEPS` steps."""
        K = start.info.get("segments", 1) if isinstance(start, Solution) and \
            start.backend == cls.name else 1
        if isinstance(K, int) and K > options["segments"] and \
                K * MIN_SEGMENT_STEPS <= options["steps"]:
            return {**options, "segments": K}
        return options

    @classmethod
    def effective_resolution(cls, resolution, options):
        """RK4 steps are rounded up to a whole number per segment: ``steps = 20`` on 64
        segments runs 64 steps (and so does 40: one estimate from both would be 0)."""
        return _per_segment(resolution, options.get("segments", 1))

    @classmethod
    def estimate(cls, problem, nodes, options):
        """Memory and time: 4n states and their (4n)² sensitivities at every RK4 step of the
        output, K segments of unknowns (a dense LU of 4nK), and some 30 Newton iterations."""
        nx, K = 4 * problem.n, options.get("segments", 1)
        steps = max(options.get("steps", 1000), nodes)
        memory = 8.0 * (steps * nx * 3 + K * nx * nx * 3 + (nx * K) ** 2 * 2)
        seconds = 30 * (1e-7 * steps * nx * nx * nx + 1e-10 * (nx * K) ** 3)
        return memory, seconds

    # -- structure ----------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        n = self.model.dof
        self.oc = oc = optimality_conditions(self.model, self.structure["control_form"])
        K = 1 if self.is_ivp else self.structure["segments"]
        self.K = K
        # the samples of a segment are its RK4 steps (CVODES: its output points), ⌈steps / K⌉
        # of them whatever nodes is: nodes sets the output grid only, not the PI (metrics)
        self.samples = _per_segment(self.structure["steps"], K)
        self.m = m = self.samples // K                                # samples per segment
        self.intervals = _per_segment(self.nodes, K)                  # output intervals
        self.substeps = 1                                             # RK4 steps per sample
        self.integrator_name = self.structure["integrator"]
        rk4 = self.integrator_name == "rk4"
        #: the RK4 steps call the compiled right-hand sides of (10) once they are ready
        self.jit = self.structure["jit"] == "auto" and rk4 and not self.is_ivp
        Tp = ca.SX.sym("T")
        if self.is_ivp:
            q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
            x = ca.vertcat(q, dq)
            ddq = oc.forward_dynamics(q, dq, ca.SX.zeros(n))
            self.nx, self.nw = x.numel(), 0
            self.fun_acc = ca.Function("acceleration", [x], [ddq])     # q̈ at a state
            self.fun_acc_map = self.fun_acc.map(self.samples + 1)      # at every sample
            c = ca.SX.sym("c")
            free = ca.Function("free_motion", [x, c], [c * ca.vertcat(dq, ddq)])
            self.seg = (self._rk4_segment(free, self.nx) if rk4 else
                        self._cvodes_segment(x, Tp, free(x, Tp / K)))
            self.fun_shoot = self.seg.map(K)
            return
        x, rhs = oc.shooting_system                   # x = (q, q̇, u, u̇), dx/dt from (10)
        self.nx = nx = x.numel()
        self.fun_acc = ca.Function("acceleration", [x],               # (q̈, ü) at a state
                                   [ca.vertcat(rhs[n:2 * n], rhs[3 * n:])])
        self.fun_acc_map = self.fun_acc.map(self.samples + 1)
        # shooting unknowns: u(0), u̇(0), then the full state at the start of segments 1 … K−1
        self.nw = 2 * n + 4 * n * (K - 1)
        if rk4:
            self._rhs_used = None
            self._rhs_lock = threading.Lock()
            self._refresh()
            return
        # CVODES: the right-hand sides as expressions of its own integrators. The variational
        # equations S' = (∂ode/∂x) S are integrated with the state; CVODES controls the error
        # of S too, so its x differs from a plain run at the tolerance level: the augmented
        # run serves everywhere, for one consistent R(w)
        self.seg = self._cvodes_segment(x, Tp, oc.shooting_rhs(x, Tp / K))
        S = ca.SX.sym("S", nx, nx)
        xa = ca.vertcat(x, ca.vec(S))
        seg_aug = self._cvodes_segment(xa, Tp, oc.shooting_sensitivity(xa, Tp / K))
        self.fun_shoot_sens, self.fun_shoot = self._sensitivity_maps(seg_aug, None)

    def _sensitivity_maps(self, seg_aug: ca.Function, seg: ca.Function | None):
        """(X0, T) -> (samples of x, S_k) and (X0, T) -> samples of x over the K segments, from
        the augmented segment (x, vec S) and the plain one (None: the augmented one's x)."""
        nx, K = self.nx, self.K
        xm, Tm = ca.MX.sym("x0", nx), ca.MX.sym("T")
        XA = seg_aug(ca.vertcat(xm, ca.vec(ca.DM.eye(nx))), Tm)   # (nx + nx², m)
        XS, S_end = XA[:nx, :], ca.reshape(XA[nx:, -1], nx, nx)
        sens = ca.Function("segment_sensitivity", [xm, Tm], [XS, S_end]).map(K)
        plain = seg.map(K) if seg is not None else \
            ca.Function("segment_states", [xm, Tm], [XS]).map(K)
        return sens, plain

    def _refresh(self) -> None:
        """(RK4) Build the segment integrators on the right-hand sides of (10) as fast as they
        are available now (:meth:`OptimalityConditions.hot`: compiled once the background
        compiler is done, interpreted until then, the same values either way), and build them
        again when that changes. The variational equations S' = (∂ode/∂x) S (Jacobian by AD)
        are integrated with the state by the same RK4 steps: cheaper here than CasADi's
        CVODES forward sensitivities, and exactly the derivative of the discrete RK4 map (RK
        methods commute with linearization)."""
        get = self.oc.hot if self.jit else lambda name: getattr(self.oc, name)
        funs = (get("shooting_rhs"), get("shooting_sensitivity"))
        if funs == self._rhs_used:             # casadi.Function compares by identity
            return
        with self._rhs_lock:
            if funs == self._rhs_used:
                return
            seg = self._rk4_segment(funs[0], self.nx)
            sens, plain = self._sensitivity_maps(
                self._rk4_segment(funs[1], self.nx + self.nx ** 2), seg)
            # a solve that began on the previous functions keeps its buffers on them
            self.seg, self.fun_shoot_sens, self.fun_shoot = seg, sens, plain
            self._rhs_used = funs

    @property
    def jit_status(self) -> str:
        """How the right-hand sides are provided now (:meth:`OptimalityConditions.jit_status`),
        or why they are not compiled."""
        if self.jit:
            return self.oc.jit_status("shooting_sensitivity")
        return "off" if self.structure["jit"] == "off" else \
            f"interpreted ({'the free motion' if self.is_ivp else 'CVODES'} is not compiled)"

    def wait_compiled(self) -> str:
        """Wait for the background compiler of the right-hand sides and integrate on them from
        now on; returns :attr:`jit_status`."""
        if self.jit:
            self.oc.compiled("shooting_sensitivity")
            self._refresh()
        return self.jit_status

    def _rk4_segment(self, rhs: ca.Function, size: int) -> ca.Function:
        """(x0, T) -> the states at the m output samples of one segment: ``substeps`` RK4
        steps per sample of dx/dτ = rhs(x, T/K)."""
        m, s = self.m, self.substeps
        xm, cm = ca.MX.sym("x", size), ca.MX.sym("c")
        step = ca.Function("rk4_step", [xm, cm],
                           [rk4_step(lambda xx, _: rhs(xx, cm), xm, 0.0, 1.0 / (m * s))])
        interval = step.fold(s)                                   # s steps, c repeated
        one = ca.Function("rk4_interval", [xm, cm], [interval(xm, ca.repmat(cm, 1, s))])
        acc = one.mapaccum("rk4_segment", m)                      # all m output samples
        Tm = ca.MX.sym("T")
        return ca.Function("segment", [xm, Tm], [acc(xm, ca.repmat(Tm / self.K, 1, m))],
                           ["x0", "p"], ["xf"])

    def _cvodes_segment(self, x, Tp, ode) -> ca.Function:
        """(x0, T) -> the states at the m output samples τ_j = j/m, j = 1 … m, of one segment,
        by CVODES on dx/dτ = ``ode`` (an expression of x and the parameter T)."""
        grid = np.linspace(0.0, 1.0, self.m + 1)[1:]
        opts = {"abstol": self.structure["abstol"], "reltol": self.structure["reltol"],
                "max_num_steps": self.structure["max_num_steps"], "show_eval_warnings": False}
        F = ca.integrator("cvodes_segment", "cvodes", {"x": x, "p": Tp, "ode": ode}, 0.0, grid,
                          opts)
        xm, Tm = ca.MX.sym("x", x.numel()), ca.MX.sym("T")
        return ca.Function("segment", [xm, Tm], [F(x0=xm, p=Tm)["xf"]], ["x0", "p"], ["xf"])

    # -- helpers ------------------------------------------------------------------------------
    @staticmethod
    def _params(problem: Problem) -> np.ndarray:
        b = problem.boundary
        n = problem.n
        qT = b.qT if b.qT is not None else np.zeros(n)
        vT = b.vT if b.vT is not None else np.zeros(n)
        return np.concatenate([[b.T], b.q0, b.v0, qT, vT])

    def _segment_times(self, T: float) -> np.ndarray:
        return T * np.arange(self.K) / self.K

    starts = ("cubic", "cubic_states", "zero")

    def _start(self, problem: Problem, start) -> tuple[np.ndarray, str]:
        """The unknowns w from a checked start: a Solution or a named start."""
        n, K = problem.n, self.K
        tk = self._segment_times(problem.T)
        if isinstance(start, Solution):
            z = start.rescaled_jet(tk, problem.T).reshape(6, n, K)
            X = np.vstack([z[0], z[1], z[3], z[4]])
            return self._unknowns(X), (f"solution of {start.backend} (T = {start.T:g} s, "
                                       "rescaled)")
        path = boundary_cubic(problem, tk)
        u, du = torque_along(self.oc, path)
        if start == "zero":
            u[:, 0], du[:, 0] = 0.0, 0.0
        X = np.vstack([path[0], path[1], u, du])                    # (4n, K)
        label = {"cubic": "inverse dynamics along the boundary cubic",
                 "cubic_states": "the boundary cubic and its inverse dynamics at every "
                                 "segment start",
                 "zero": "u(0) = u̇(0) = 0"}[start]
        if start != "cubic_states" and K > 1:
            X, restarts = self._propagate(X, problem.T)
            label += (", propagated through the segments"
                      + (f" (restarted from the cubic at {restarts} segment starts)"
                         if restarts else ""))
        return self._unknowns(X), label

    def _unknowns(self, X: np.ndarray) -> np.ndarray:
        """w from the segment-start states X (4n, K): u(0), u̇(0), then x(t_1), …, x(t_K−1)."""
        n = self.model.dof
        return np.concatenate([X[2 * n:, 0], X[:, 1:].T.ravel()])

    def _propagate(self, X: np.ndarray, T: float) -> tuple[np.ndarray, int]:
        """Replace the states at t_1 … t_K−1 by the integration of (10) from the previous
        segment start, so that the first iterate is the single-shooting trajectory (zero
        continuity defects). Where that integration fails, the given state is kept."""
        X = X.copy()
        restarts = 0
        for k in range(1, self.K):
            try:
                if self.integrator_name == "cvodes":
                    with captured_stderr():
                        xe = call(self.seg, X[:, k - 1], T)[0][:, -1]
                else:
                    xe = call(self.seg, X[:, k - 1], T)[0][:, -1]
            except RuntimeError:
                xe = np.full(self.nx, np.nan)
            if np.all(np.isfinite(xe)):
                X[:, k] = xe
            else:
                restarts += 1
        return X, restarts

    # -- evaluation ---------------------------------------------------------------------------
    def _segment_starts(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """X0 (nx, K): the state at every segment start, from the unknowns and q(0), q̇(0)."""
        n = self.model.dof
        first = np.concatenate([p[1:1 + 2 * n], w[:2 * n]])
        if self.is_ivp:
            return p[1:1 + 2 * n].reshape(-1, 1)
        return np.column_stack([first] + list(w[2 * n:].reshape(self.K - 1, self.nx)))

    def _integrate(self, w, p, what: str, sensitivities: bool, calls=None):
        """Integrate all segments: (X0, XS[, S]); raises NewtonFailure. ``calls`` maps
        ``sensitivities`` to the solve's own :class:`BufferedCall` (a fresh one without)."""
        X0 = self._segment_starts(w, p)
        Trow = np.full((1, self.K), p[0])
        fun = self.fun_shoot_sens if sensitivities else self.fun_shoot
        call = (calls or {}).get(sensitivities) or BufferedCall(fun)
        log: list[str] = []
        try:
            if self.integrator_name == "cvodes":
                with captured_stderr() as log:
                    out = call(X0, Trow)
            else:
                out = call(X0, Trow)
        except RuntimeError as exc:
            raise NewtonFailure(5, f"{self._integrator_label()} failed while {what}: "
                                      f"{self._cvodes_reason(exc, log, p[0])}") from None
        if not all(np.all(np.isfinite(o)) for o in out):
            raise NewtonFailure(3, f"non-finite values while {what} (the integration of "
                                      f"(10) blew up{self._blowup_time(out[0], p[0])})")
        return [X0] + out

    def _blowup_time(self, XS, T) -> str:
        bad = ~np.all(np.isfinite(XS), axis=0)
        if not np.any(bad):
            return ""
        j = int(np.argmax(bad)) + 1                    # samples start at t_1
        return f" before t = {T * j / self.samples:.4g} s"

    def _residual(self, X0, XS, p) -> np.ndarray:
        """Continuity defects (segment-major) and the terminal errors q(T) − qT, q̇(T) − vT."""
        n, K, m = self.model.dof, self.K, self.m
        ends = XS[:, m - 1::m]
        target = p[1 + 2 * n:1 + 4 * n]
        return np.concatenate([(ends[:, :K - 1] - X0[:, 1:]).T.ravel(),
                               ends[:2 * n, K - 1] - target])

    def _jacobian(self, S) -> np.ndarray:
        """∂R/∂w, assembled from the segment sensitivities S_k = ∂x_k(end)/∂x_k(start)."""
        n, K, nx = self.model.dof, self.K, self.nx
        S = S.reshape(nx, K, nx).transpose(1, 0, 2)                    # (K, nx, nx)
        J = np.zeros((nx * (K - 1) + 2 * n, self.nw))

        def cols(k):
            return slice(0, 2 * n) if k == 0 else slice(2 * n + nx * (k - 1), 2 * n + nx * k)

        def block(k):
            return S[0][:, 2 * n:] if k == 0 else S[k]
        for k in range(K - 1):
            rows = slice(nx * k, nx * (k + 1))
            J[rows, cols(k)] = block(k)
            J[rows, cols(k + 1)] -= np.eye(nx)
        J[-2 * n:, cols(K - 1)] = block(K - 1)[:2 * n]
        return J

    def _integrator_label(self) -> str:
        if self.integrator_name == "cvodes":
            return f"CVODES (abstol {self.structure['abstol']:g}, reltol {self.structure['reltol']:g})"
        return f"RK4 ({self.samples * self.substeps} steps)"

    # -- Newton -------------------------------------------------------------------------------
    def run(self, problem: Problem, opts, start, callback: Callback | None) -> Solution:
        if opts["globalization"] in globalization.AUTO and not self.is_ivp:
            return globalization.auto(self, problem, opts, start, callback)
        sol = self.attempt(problem, opts, start, callback=callback)
        if sol.converged and not self.is_ivp:
            sol.certificate = Lazy(lambda: self.certify(sol))
        return sol

    def escalations(self, problem: Problem, opts):
        """The transcriptions with more segments that the ``"auto"`` globalization polishes
        the descent's path with when no attempt with this K ended at a certified minimum:
        K · :data:`SEGMENT_FACTORS`, while every segment keeps at least
        :data:`MIN_SEGMENT_STEPS` RK4 steps (CVODES: output samples). Yields (transcription,
        options, K); a size the guard refuses ends the sequence."""
        steps = self.structure["steps"]
        for factor in SEGMENT_FACTORS:
            K = self.K * factor
            if K * MIN_SEGMENT_STEPS > steps or K > self.option_map()["segments"].maximum:
                return
            options = {**opts, "segments": K}
            try:
                variant = transcription(type(self), problem, self.nodes, options)
            except InputError:
                return
            yield variant, options, K

    @staticmethod
    def certify(sol: Solution) -> Certificate:
        """The Jacobi test of a converged solution on a quintic Hermite space through its
        integrated samples (:func:`ocp_toolbox.minimality.certify_path`)."""
        return certify_path(sol)

    @staticmethod
    def is_minimum(sol: Solution) -> bool:
        """The quick form of :meth:`certify` (positive definiteness only)."""
        X, N = path_space(sol)
        return positive_definite(sol.problem, X, N, 5)

    def attempt(self, problem: Problem, opts, start, *, damping: str | None = None,
                max_iterations: int | None = None, callback: Callback | None = None,
                **limits) -> Solution:
        """One Newton iteration on the shooting equations from ``start``, with the options
        ``opts`` except where the arguments override them; ``limits`` go to the driver."""
        t0 = time.perf_counter()
        p = self._params(problem)
        if self.is_ivp:
            status, traj = 0, None
            message = ("free motion (10a) with u = 0 integrated (initial-value problem; "
                       f"{self._integrator_label()})")
            try:
                traj = self._integrate(np.zeros(0), p, "integrating the free motion", False)
            except NewtonFailure as fail:
                status, message = fail.status, fail.message
            return self._finish(problem, traj, np.zeros(0), status, message, 0, [], t0, {})
        if self.integrator_name == "rk4":
            self._refresh()                     # the compiled right-hand sides, once ready
        start = check_start(start, problem, self.starts, opts["start"])
        w, start_kind = self._start(problem, start)
        system = ShootingSystem(self, p)
        on_step = None if callback is None else (lambda e: callback(dict(e, backend=self.name)))
        with np.errstate(all="ignore"):
            result = newton(system, w, ResidualTest(opts["tol"], "max|R|"),
                            damping_strategy=damping_strategy(damping or opts["damping"]),
                            max_iterations=max_iterations or opts["max_iterations"],
                            callback=on_step, step_word="Newton iteration",
                            extras=system.extras, **limits)
        last = result.point             # the last iterate, integrated with its Jacobian
        R = last.F if last is not None else None
        iters = iterations(result.niter)
        if result.status == 0:
            message = f"terminal conditions met: {result.message}"
        elif result.status == 1 or (result.status == 3 and "maximum number" in result.message):
            message = (f"terminal conditions not met after {iters} (the maximum): "
                       f"{self._defects(R)}")
        else:
            tail = f"; last accepted iterate: {self._defects(R)}" if R is not None else ""
            message = f"terminal conditions not met: {result.message}, after {iters}{tail}"
        message += (f" (start: {start_kind}; {self.K} segment{'s' if self.K > 1 else ''}, "
                    f"{self._integrator_label()})")
        extra = {"start": start_kind}
        if system.initial_residual is not None:
            extra["initial_residual"] = system.initial_residual
        if R is not None:
            extra.update(self._defect_values(R))
        traj = last.data[0] if last is not None else None
        w_good = last.x if last is not None else w
        return self._finish(problem, traj, w_good, result.status, message, result.niter,
                            result.history, t0, extra)

    def _defect_values(self, R) -> dict:
        n = self.model.dof
        term, cont = R[-2 * n:], R[:-2 * n]
        return {"terminal_q_error": float(np.max(np.abs(term[:n]))),
                "terminal_dq_error": float(np.max(np.abs(term[n:]))),
                "continuity_defect": float(np.max(np.abs(cont))) if cont.size else 0.0}

    def _defects(self, R) -> str:
        d = self._defect_values(R)
        out = (f"max|q(T) − qT| = {d['terminal_q_error']:.3e}, max|q̇(T) − vT| = "
               f"{d['terminal_dq_error']:.3e}")
        if self.K > 1:
            out += f", max continuity defect = {d['continuity_defect']:.3e}"
        return out

    # -- the Solution -------------------------------------------------------------------------
    def _finish(self, problem, traj, w, status, message, niter, history, t0, extra) -> Solution:
        n, K, m, T = problem.n, self.K, self.m, problem.T
        Ns = K * m
        ts = np.linspace(0.0, T, Ns + 1)                  # every sample (RK4 step)
        if traj is not None:
            X0, XS = traj[0], traj[1].reshape(self.nx, K, m)
            # segment starts (the unknowns) at t_k, then the integrated samples
            X = np.empty((self.nx, Ns + 1))
            for k in range(K):
                X[:, k * m] = X0[:, k]
                X[:, k * m + 1:(k + 1) * m + 1] = XS[:, k]
            A = call(self.fun_acc_map, X)[0]
        else:   # nothing was integrated: no trajectory to report
            X = np.full((self.nx, Ns + 1), np.nan)
            A = np.full((self.nx // 2, Ns + 1), np.nan)
        # the interpolants pass through every sample; nodes sets only the output grid t
        t = np.linspace(0.0, T, self.intervals + 1)
        q_traj = hermite.HermiteInterpolant(5, ts, np.stack([X[:n], X[n:2 * n], A[:n]]))
        nodal = dict(zip(("q", "dq", "ddq"), q_traj.derivatives(t)))
        u_traj = None
        info = {"segments": K, "integrator": self.integrator_name, "jit": self.jit_status,
                "control_form": self.oc.form, "output_intervals": self.intervals,
                "samples": Ns, "unknowns": self.nw}
        if self.integrator_name == "rk4":
            info["rk4_steps"] = Ns * self.substeps
        if not self.is_ivp:
            u_traj = hermite.HermiteInterpolant(5, ts, np.stack([X[2 * n:3 * n], X[3 * n:],
                                                                 A[n:]]))
            nodal.update(zip(("u", "du", "ddu"), u_traj.derivatives(t)))
            # u(0), u̇(0) of the last accepted iterate identify the extremal of (10) found
            info["u0"] = w[:n].tolist()
            info["du0"] = w[n:2 * n].tolist()
        info.update(extra)
        return Solution(backend=self.name, problem=problem, status=status, message=message,
                        niter=niter, nodes=self.intervals, t=t, q_traj=q_traj, u_traj=u_traj,
                        breakpoints=ts, nodal=nodal, history=history,
                        solve_time_s=time.perf_counter() - t0, info=info)

    def _cvodes_reason(self, exc: Exception, log: list, T: float) -> str:
        """CVODES's own diagnosis ("At t = τ, ...") in physical time, else CasADi's error."""
        text = "".join(log)
        match = re.search(r"At t = ([-+0-9.eE]+),? (.*)", text)
        flag = re.search(r'returned "(\w+)"', str(exc))
        flag = flag.group(1) if flag else first_line(exc)
        if not match:
            return flag
        tau = float(match.group(1))
        where = (f"t = {tau * T:.4g} s" if self.K == 1 else
                 f"τ = {tau:.4g} of a segment (t = t_k + {tau * T / self.K:.4g} s)")
        return f"{flag} at {where}: {match.group(2).strip()}"


__doc__ = document_options(__doc__, IndirectShooting)
