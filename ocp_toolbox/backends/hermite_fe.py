"""Hermite time finite elements with the perturbation (Newton) method: CHFE and QHFE.

The method of Rojas-Quintero, Villalobos-Chin and Santibañez (IEEE Access 9, 2021), Sections
III–IV, Algorithms 1–2.

Discretization
    q_h and u_h are piecewise cubic (CHFE, eq. 12) or quintic (QHFE, eq. 13) Hermite functions on
    N uniform elements, h = T/N. The unknowns are the nodal values (a, b[, c]) of
    (q, q̇[, q̈]) and (x, y[, z]) of (u, u̇[, ü]) at the N + 1 nodes; the boundary values
    a_0 = q(0), b_0 = q̇(0), a_N = q(T), b_N = q̇(T) are fixed (Section IV-A). An initial-value
    problem fixes a_0, b_0 only and integrates the free motion (10a) with u = 0 (Section III-D).

Collocation (our choice; the paper collocates more points than unknowns and solves the
rectangular system by generalized inversion)
    * CHFE: the residuals of (10) at the 2 Gauss–Legendre points of every element. The system
      is square: 4nN equations for 4nN unknowns.
    * QHFE: the residuals at the 3 Gauss–Legendre points of every element, closed by the
      residuals at t = 0 (``quintic_closure = "start"``, default) or t = T (``"end"``). The
      system is square: 6nN + 2n equations and unknowns.

    Gauss collocation of a second-order system with s points per element is superconvergent: the
    measured errors of q and u decay as h^4 (CHFE) and h^6 (QHFE), against the paper's h^3.5 and
    h^4 (Table 2) with its over-determined, generalized-inverse system (``tests/test_convergence.py``
    and ``studies/convergence.toml`` measure our rates; no least-squares variant is implemented).

Iteration (Algorithm 2)
    The first iterate solves the system linearized about the rest state q = 0, q̇ = q̈ = 0,
    u = 0 (the paper's start, ``start = "linearized"``). Each further iteration is one
    perturbation step, eq. (14)–(15): the exact Newton step of the collocated system. Its
    Jacobian is assembled from the Jacobian of the point residual with respect to the jet
    z = (q, q̇, q̈, u, u̇, ü), obtained by CasADi's AD and evaluated for all collocation points
    in one mapped call, times the (constant) Hermite basis matrices. The banded (or sparse) matrix
    is factorized once per step. Iteration stops when ‖Δq‖ < ``tol`` in the paper's norm ‖·‖₃
    (CHFE) or ‖·‖₅ (QHFE) of Section III-B.

    The last perturbation (``last_step = "simplified"``, default): once the contraction of the
    last two steps, Θ = ‖Δq_k‖ / ‖Δq_k-1‖, predicts the next step below ``tol`` (Θ ‖Δq_k‖ < tol),
    that step is computed with the Newton matrix already factorized, J(x_k-1), instead of a new
    one: Δ̄ = -J(x_k-1)⁻¹ F(x_k), Deuflhard's simplified Newton correction. It differs from the
    exact step by a relative O(‖Δq_k‖) (about 1e-8 where it is taken), so the test ‖Δ̄q‖ < tol
    and the returned iterate are the exact loop's to rounding, at the cost of a residual
    evaluation and a triangular solve instead of a full step. If ‖Δ̄q‖ ≥ tol, the step is not
    taken and the exact step follows. ``last_step = "newton"`` takes every step exactly.

Options
    {options}

Status codes: 0 converged, 1 maximum iterations, 2 singular Newton matrix, 3 non-finite values
(see :mod:`ocp_toolbox.solution`).

References
    P. Deuflhard, *Newton Methods for Nonlinear Problems*, Springer, 2004, Sec. 2.1 (simplified
    Newton corrections for the convergence monitor and the termination test).
    J. A. Rojas-Quintero, J. Villalobos-Chin, V. Santibañez, "Optimal control of robotic systems
    using finite elements for time integration of covariant control equations," IEEE Access 9,
    104980–105001, 2021.
"""
from __future__ import annotations

import threading
import time
from contextlib import contextmanager

import numpy as np

from .. import hermite
from ..cache import Cache
from ..equations import optimality_conditions
from ..minimality import positive_definite, second_variation
from ..problem import Problem
from ..solution import Certificate, Lazy, Solution
from . import globalization
from .base import Backend, Callback, Option, document_options, jit_option
from .hfe_structure import build_structure
from .hfe_workspace import HFEWorkspace
from .newton import NewtonFailure, NewtonResult, StepTest, newton
from .newton import damping as damping_strategy
from .starts import check_start

#: the a-posteriori check's margin: the correction at the returned iterate must be below this
#: many times tol, or the attainable accuracy at a rounding floor (:meth:`HermiteFE.residual_check`)
CHECK_FACTOR = 2.0

_COMMON_OPTIONS = (
    Option("tol", 1e-10, "stop when the perturbation ‖Δq‖₃ (CHFE) or ‖Δq‖₅ (QHFE) is below this, "
           "or when the steps stall at a rounding floor above it (ocp_toolbox.backends.newton; "
           "info['rounding_floor'] then gives it)",
           float, positive=True, maximum=1e-3),
    Option("max_iterations", 50, "maximum number of perturbation (Newton) steps", int, minimum=1,
           maximum=100000),
    Option("start", "linearized", "initial iterate: the system linearized about q = 0 (the "
           "paper's), or a straight line", str, choices=("linearized", "straight")),
    Option("last_step", "simplified", "'simplified': the last, confirming perturbation reuses the "
           "factorized Newton matrix once the contraction predicts it below tol; 'newton': every "
           "step exact", str, choices=("simplified", "newton")),
    Option("damping", "none", "'armijo': backtracking on the residual norm; 'none': full steps "
           "(with globalization = 'auto', the first attempt's)", str, choices=("none", "armijo")),
    globalization.OPTION,
    Option("linear_solver", "banded", "LAPACK banded LU or SuperLU", str,
           choices=("banded", "splu")),
    Option("control_form", "auto", "form of the control equations (10b)", str,
           choices=("auto", "covariant", "euler_lagrange"), structural=True),
    jit_option("point functions"),
)


class HermiteFE(Backend):
    """Shared implementation of CHFE and QHFE (see the module docstring).

    Internally the unknowns are the *scaled* nodal values x̃ = (a, h b, h² c, x, h y, h² z) of
    eq. (12)–(13), which makes the element basis independent of h. The transcription holds what
    depends only on the structure (model, N, degree), built once and never written to by a solve:
    the compiled point functions, mapped over all collocation points, and the linear operators of
    :mod:`~ocp_toolbox.backends.hfe_structure`. A solve takes a workspace
    (:class:`~ocp_toolbox.backends.hfe_workspace.HFEWorkspace`) from a pool; a Newton step is
    then one mapped evaluation, two sparse products and one banded LU, run by the one Newton
    driver (:func:`~ocp_toolbox.backends.newton.newton`).
    """

    degree = 3
    default_nodes = 50
    #: globalization: inside a pi_tol solve a failing level descends no finer than its own mesh
    caps_descent = True
    nodes_meaning = "finite elements N (h = T/N; N + 1 nodes)"
    max_resolution = 6400
    supports_ivp = True
    starts = ("linearized", "straight")

    # -- structure ----------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        self.oc = optimality_conditions(self.model, self.structure["control_form"])
        self.jit = self.structure["jit"] == "auto"
        rj1 = self.oc.motion_jacobian if self.is_ivp else self.oc.residual_jacobian
        r1 = self.oc.motion_residual if self.is_ivp else self.oc.residual
        self.fun_rj1 = rj1
        self._rj_name, self._r_name = rj1.name(), r1.name()
        self.st = build_structure(self.model.dof, self.nodes, self.degree, self.is_ivp,
                                  rj1.sparsity_out(1).get_triplet(),
                                  self.structure.get("quintic_closure", "start"))
        rbar, jbar = (np.asarray(a) for a in rj1(np.zeros(6 * self.model.dof)))
        jr, jc = rj1.sparsity_out(1).get_triplet()
        #: r̄, dense J̄ and J̄'s nonzeros tiled over the points, at the rest state
        self.linearization = (rbar.ravel(), jbar, np.tile(jbar[np.asarray(jr), np.asarray(jc)],
                                                          self.st.P))
        #: the rest-state Newton matrix's factors per (h, linear solver), for the linearized
        #: start: 16 horizons, fewer where their band storage would exceed 64 MB in all
        entry = 8.0 * self.st.ldab * self.st.n_free
        self.start_factors = Cache(f"{self.name} linearized-start factors",
                                   maxsize=max(1, min(16, int(64e6 // entry))))
        self._maps = None
        self._maps_lock = threading.Lock()
        self._pool: list[HFEWorkspace] = []
        self._pool_lock = threading.Lock()
        self.point_functions()

    @classmethod
    def estimate(cls, problem, nodes, options):
        n, nf = problem.n, hermite.fields(cls.degree)
        unknowns = (nodes + 1) * 2 * nf * n
        band = 2 * (2 * nf * 2 * n) + 2 * nf * n          # ldab, about 3 (kl + ku) + 1
        jac = 2 * n * 6 * n * (nf + 1) * nodes            # point-Jacobian nonzeros (dense bound)
        # bytes: band storage, Jacobian buffers, the sparse operators (about 20 entries a row)
        memory = 8.0 * (unknowns * band + 4 * jac + 40 * unknowns)
        return memory, 2e-7 * unknowns * band * 10        # a few dozen LU passes

    def point_functions(self):
        """(function, mapped residual-and-Jacobian, mapped residual): the compiled versions as
        soon as they are ready (option ``jit``), the interpreted ones until then, with
        identical results. Only ever replaced by the compiled equivalent."""
        oc, P = self.oc, self.st.P
        rj = oc.hot(self._rj_name) if self.jit else getattr(oc, self._rj_name)
        maps = self._maps
        if maps is None or maps[0] is not rj:
            with self._maps_lock:
                if self._maps is None or self._maps[0] is not rj:
                    self._maps = (rj, oc.mapped(self._rj_name, P, self.jit),
                                  oc.mapped(self._r_name, P, self.jit))
                maps = self._maps
        return maps

    @property
    def jit_status(self) -> str:
        return self.oc.jit_status(self._rj_name) if self.jit else "off"

    @contextmanager
    def workspace(self, T: float, linear_solver: str = "banded"):
        """A per-solve workspace for horizon T (from the pool, or new), returned to the pool
        afterwards."""
        maps = self.point_functions()
        with self._pool_lock:
            ws = self._pool.pop() if self._pool else None
        if ws is None or ws.maps is not maps:
            ws = HFEWorkspace(self, maps)
        ws.linear_solver = linear_solver
        ws.set_horizon(T)
        try:
            yield ws
        finally:
            ws.factors = None
            with self._pool_lock:
                if len(self._pool) < 8:
                    self._pool.append(ws)

    # -- solve --------------------------------------------------------------------------------
    def run(self, problem: Problem, opts, start, callback: Callback | None) -> Solution:
        if opts["globalization"] in globalization.AUTO and not self.is_ivp:
            return globalization.auto(self, problem, opts, start, callback)
        sol = self.attempt(problem, opts, start, callback=callback)
        if sol.converged and not self.is_ivp:   # a free motion has no cost to minimize
            sol.certificate = Lazy(lambda: self.certify(sol))
        return sol

    def _path(self, sol: Solution) -> np.ndarray:
        keys = ("q", "dq", "ddq")[:self.st.nf]
        return np.stack([sol.nodal[k] for k in keys]).transpose(2, 0, 1)

    def certify(self, sol: Solution) -> Certificate:
        """The Jacobi test of a converged solution on this transcription's own Hermite space
        (:func:`ocp_toolbox.minimality.second_variation`)."""
        return second_variation(sol.problem, self._path(sol), self.st.N, self.degree)

    def is_minimum(self, sol: Solution) -> bool:
        """The quick form of :meth:`certify` (positive definiteness only)."""
        return positive_definite(sol.problem, self._path(sol), self.st.N, self.degree)

    def attempt(self, problem: Problem, opts, start, *, damping: str | None = None,
                max_iterations: int | None = None, callback: Callback | None = None,
                **limits) -> Solution:
        """One perturbation (Newton) iteration from ``start`` (Algorithm 2), with the options
        ``opts`` except where the arguments override them; ``limits`` go to the driver
        (``divergence_factor``, ``stall_alpha``)."""
        t0 = time.perf_counter()
        st = self.st
        start = check_start(start, problem, self.starts, opts["start"])
        tn = np.linspace(0.0, problem.T, st.N + 1)
        on_step = None if callback is None else (lambda e: callback(dict(e, backend=self.name)))
        test = StepTest(opts["tol"], "‖Δq‖")
        with self.workspace(problem.T, opts["linear_solver"]) as ws, np.errstate(all="ignore"):
            start_kind, result = "", None
            try:
                x0, start_kind = ws.start(problem, start, tn)
            except NewtonFailure as fail:      # a singular linearized system: a result
                result = NewtonResult(None, fail.status, fail.message, 0, [])
            if result is None:
                result = newton(ws, x0, test,
                                damping_strategy=damping_strategy(damping or opts["damping"]),
                                max_iterations=max_iterations or opts["max_iterations"],
                                simplified_last=opts["last_step"] == "simplified",
                                callback=on_step, step_word="perturbation step", **limits)
            xs = result.x
            final_res, final_corr = float("nan"), float("nan")
            if xs is not None and np.isfinite(xs).all():
                end = ws.evaluate(xs, jacobian=False)
                final_res = ws.residual_norm(end)
                bar = ws.simplified_direction(end)
                if bar is not None and np.isfinite(bar).all():
                    final_corr = ws.step_norm(bar)
            X = ws.nodal(xs) if xs is not None else ws.boundary_nodal(problem)
        floor, message = result.floor, result.message
        if result.converged and floor is None and not final_corr < CHECK_FACTOR * opts["tol"]:
            floor = test.floor_at_check(result.history, final_corr)
            if floor is not None:
                message += (f"; the correction at the returned iterate, {final_corr:.3e}, is "
                            f"at the rounding floor: attainable accuracy {floor:.2e}")
        message += f" (start: {start_kind})" if start_kind else ""
        sol = self._solution(problem, X, tn, result.status, message, result.niter,
                             result.history, time.perf_counter() - t0, final_res, start_kind,
                             opts)
        sol.info["final_correction"] = final_corr
        if floor is not None:
            sol.info["rounding_floor"] = floor
        return sol

    def residual_check(self, sol: Solution, opts) -> str | None:
        """Status 0 needs the Newton correction at the returned iterate, computed with the last
        factors, below 2 tol too (Deuflhard's a-posteriori check of the termination test; the
        factor 2 absorbs the rounding of a correction at the floor of the iteration, where
        both are noise of the size of tol). An iteration stopped at the rounding floor
        (:mod:`ocp_toolbox.backends.newton`), or whose correction at the returned iterate
        shows that floor (:meth:`StepTest.floor_at_check`), is held to 2 × its attainable
        accuracy instead."""
        corr = sol.info.get("final_correction", float("nan"))
        floor = sol.info.get("rounding_floor")
        bound, what = (CHECK_FACTOR * opts["tol"], f"{CHECK_FACTOR:g} tol") if floor is None \
            else (CHECK_FACTOR * floor, f"{CHECK_FACTOR:g} × the attainable accuracy")
        if not corr < bound:
            return (f"the Newton correction at the returned iterate is {corr:.3e}, not below "
                    f"{what} = {bound:.3g}")
        return None

    def _solution(self, problem, X, tn, status, message, niter, history, solve_time,
                  final_res, start_kind, opts) -> Solution:
        nf, st = self.st.nf, self.st
        q_nodal = X[:, :nf].transpose(1, 2, 0)          # (nf, n, N+1)
        q_traj = hermite.HermiteInterpolant(self.degree, tn, q_nodal)
        nodal = {"q": q_nodal[0], "dq": q_nodal[1]}
        if nf == 3:
            nodal["ddq"] = q_nodal[2]
        u_traj = None
        if st.uf:
            u_nodal = X[:, nf:].transpose(1, 2, 0)
            u_traj = hermite.HermiteInterpolant(self.degree, tn, u_nodal)
            nodal.update(u=u_nodal[0], du=u_nodal[1])
            if nf == 3:
                nodal["ddu"] = u_nodal[2]
        info = {
            "degree": self.degree,
            "collocation": ("2 Gauss points per element" if self.degree == 3 else
                            f"3 Gauss points per element + end point "
                            f"({self.structure.get('quintic_closure', 'start')})"),
            "control_form": self.oc.form,
            "linear_solver": opts["linear_solver"],
            "bandwidth": (st.kl, st.ku),
            "unknowns": st.n_free,
            "final_residual_max": final_res,
            "start": start_kind,
            "jit": self.jit_status,
        }
        return Solution(backend=self.name, problem=problem, status=status, message=message,
                        niter=niter, nodes=self.nodes, t=tn, q_traj=q_traj, u_traj=u_traj,
                        nodal=nodal, history=history, solve_time_s=solve_time, info=info)


class CHFE(HermiteFE):
    """Cubic Hermite finite elements + perturbation (CHFE/Perturbation)."""

    name = "chfe"
    summary = "cubic Hermite time finite elements + perturbation (Newton), Gauss collocation"
    degree = 3
    pi_order = 4
    pi_tol_start = (6, 6.0)
    options = _COMMON_OPTIONS


class QHFE(HermiteFE):
    """Quintic Hermite finite elements + perturbation (QHFE/Perturbation)."""

    name = "qhfe"
    summary = "quintic Hermite time finite elements + perturbation (Newton), Gauss collocation"
    degree = 5
    pi_order = 6
    pi_tol_start = (3, 3.0)
    max_resolution = 3200
    options = _COMMON_OPTIONS + (
        Option("quintic_closure", "start", "where the 2n closing equations of the quintic "
               "system are collocated: t = 0 or t = T", str, choices=("start", "end"),
               structural=True),
    )


__doc__ = document_options(__doc__, CHFE, QHFE)
