"""Shared plumbing of the direct backends that solve an NLP with IPOPT through CasADi.

:class:`IpoptBackend` holds everything the direct transcriptions (``collocation``,
``direct-shooting``) have in common; a subclass only builds its NLP and turns the optimal
decision vector back into trajectories.

The NLP
    A subclass's :meth:`IpoptBackend.build` calls :meth:`IpoptBackend.set_nlp` with its NLP as
    stages (:class:`~ocp_toolbox.backends.nlp_structure.StagedNLP`: one small SX function of
    one interval, mapped over the intervals, and the index map of its unknowns) in terms of
    the parameter vector ``p = [T, q0, v0, qT, vT]`` (:meth:`IpoptBackend.parameter_symbols`).
    The horizon and the boundary values are therefore NLP *parameters*: a sweep over T or over
    boundary values reuses one ``nlpsol`` (``Solution.build_time_s == 0``). The torque bounds
    ``|u_i| <= torque_max_i`` are run-time inputs too: simple bounds ``lbx``/``ubx`` on the
    decision variables that *are* torques, or ``lbg``/``ubg`` of linear constraints on torques
    interpolated from them, so that IPOPT's barrier treats them directly and a change of
    ``torque_max`` does not rebuild either. Derivatives (gradient, constraint Jacobian and the
    exact Hessian of the Lagrangian) are CasADi's AD of each stage, assembled by a constant
    scatter and given to IPOPT as its ``grad_f``, ``jac_g`` and ``hess_lag`` functions.

Tuning (issue 14). The figures: ``python studies/ipopt_tuning.py`` (``results/ipopt_tuning/
table.md``: each setting against the shipped one on the same NLP, two_link from the cubic
start, solved in alternation, shuffled each round, medians; :func:`ocp_toolbox.baselines.
tuning_benchmark`).
    * Stage derivatives instead of CasADi's derivatives of the mapped MX graph (the former
      setting), compiled: 1.8-2.0 times faster for collocation at T = 1 s, N = 10 to 1000,
      7 times for direct shooting at N = 20, with the same iterates (the same iterations and
      costs in the table).
    * ``expand = True`` (the whole NLP as SX) costs 1.1 times the shipped solve for
      collocation and 4.7 times for direct shooting, and its creation grows superlinearly
      with N (SX sparsity propagation over the whole NLP): from 0.04 s at N = 10 to 7 s at
      N = 1000 for collocation and 1.6 s at N = 20 for direct shooting, against 1-2 ms for a
      further solver of the staged transcription: rejected.
    * CasADi's ``jit`` of the whole NLP (seconds of compilation per N) is not used. The stage
      functions, which do not depend on N, are compiled once, in a background thread
      (:mod:`ocp_toolbox.codegen`, cached on disk under a content key, so that a later process
      loads them before its first solve; interpreted until then, identical results): the
      table's "stage derivatives, interpreted" rows are 1.2 times the compiled solve for
      collocation and 4.4 times for direct shooting. The direct-shooting stage Hessian (RK4)
      of two_link compiles apart from its value, gradient and Jacobian; for larger arms
      (ur5_arm3, ur5) the expanded Hessian is beyond the JIT limit, and direct shooting
      composes its stage functions of the right side's derivatives instead, which compile in
      seconds (:mod:`ocp_toolbox.backends.direct_shooting`, "Integration").
    * ``no_nlp_grad`` and ``calc_lam_p = False``: the base class's multiplier recomputation,
      never used, is not built (it would need AD of the whole graph).
    * IPOPT options, each on top of the shipped setting: at T = 1 s, N <= 40,
      ``mumps_scaling 0``, ``fast_step_computation`` and ``mumps_pivot_order 0`` save 5-17 %
      with the same iterates; ``constr_mult_init_max 0`` and ``mu_strategy adaptive`` are
      within 7 % either way (the NLP has no inequalities unless bounded, so the barrier
      strategy does not matter). None holds up: at N = 1000 ``mumps_scaling 0`` costs 1.8
      times the shipped solve and the others 0.95-1.4 times (three rounds), and at T = 50 s,
      N = 500 the options change the path of collocation's iterates and the extremal it
      lands on (PI 2.99 shipped; 3.53, 6.64 and 0.575 with ``fast_step_computation``,
      ``mumps_pivot_order 0`` and ``constr_mult_init_max 0``), and ``constr_mult_init_max 0``
      takes direct shooting 110 iterations against 81. ``hessian_approximation
      limited-memory`` takes 50-62 iterations against 4 (20-25 times slower) and fails on
      direct shooting (500 iterations). So IPOPT's defaults stay, and with them the accuracy.
    * Warm starts stay primal (a ``start`` Solution of any backend carries no NLP
      multipliers for IPOPT's ``warm_start_init_point``).

Solver creation
    One ``nlpsol("ipopt")`` per transcription and per set of IPOPT settings (tol, max_iterations,
    verbose): IPOPT options are fixed when CasADi creates the solver, so changing
    ``tol`` creates (and caches) a second solver; everything else is reused. Output is quiet
    (``print_level 0``, ``print_time false``, ``sb yes``) unless ``verbose = true``.

Status (``Solution.status``) from IPOPT's ``return_status`` (``solver.stats()``, kept verbatim in
``info["return_status"]`` and quoted in ``message``):

=========================================================  =====================================
``Solve_Succeeded``                                        0 converged
``Solved_To_Acceptable_Level``                             0 if ``acceptable = true`` (default),
                                                           else 5
``Infeasible_Problem_Detected``                            4 infeasible
``Maximum_Iterations_Exceeded``, ``Maximum_CpuTime_...``   1 maximum iterations
``Error_In_Step_Computation``                              2 singular KKT system
``Diverging_Iterates``, ``Invalid_Number_Detected``        3 diverged
anything else (``Restoration_Failed``, ...)                5 other failure
=========================================================  =====================================

"Acceptable" counts as converged by default because IPOPT returns it only when its acceptable
tolerances held for 15 consecutive iterations (typically the requested ``tol`` is below the
round-off floor); the acceptable constraint violation is tightened from IPOPT's 1e-2 to
:data:`ACCEPTABLE_CONSTR_VIOL` (1e-6, absolute), so such a point still satisfies the motion
equations and boundary values to 1e-6 before a PI is reported. But IPOPT's acceptable dual
infeasibility is 1e10 by default: an acceptable point can be an iteration that crawled, far
from stationary, and then neither its PI nor its second-order test is the extremal's. So an
acceptable point is solved once more, by IPOPT from that point (a primal warm start, as a
user's restart is); the restart's status is the solve's, unless it fails, in which case the
acceptable point is kept (the message says both; ``info["acceptable_restart"]`` has the two
iteration counts and the acceptable point's NLP cost). In the committed studies this happens
once, on one_link, direct shooting, T = 100 s, N = 1000 from the cubic
(``results/stiffness_limit``, the row's message): the acceptable point's cost is 9e-4 above
the extremal's, and the restart's solution is certified a local minimum at N and 2N
(``tests/test_direct_backends.py``, slow, holds both).

Starts
    ``start`` may be a :class:`~ocp_toolbox.solution.Solution` of any backend at any T: its
    time-rescaled jet :meth:`~ocp_toolbox.solution.Solution.rescaled_jet` is sampled on the
    backend's grid (primal warm start; IPOPT estimates the multipliers). Otherwise the ``start``
    option: ``"cubic"`` (default) is the cubic polynomial q(t) matching q0, v0, qT, vT, with u
    from the inverse dynamics (2) along it; ``"straight"`` is the straight line from q0 to qT at
    constant speed, u again from (2).

The callback, if given, is called after the solve with one dict per IPOPT iteration (from
``solver.stats()["iterations"]``: objective, primal and dual infeasibility, barrier parameter).
"""
from __future__ import annotations

import threading
import time

import casadi as ca
import numpy as np

from .. import codegen
from ..cache import Cache, cache, digest
from ..equations import class_sources, optimality_conditions, source_digest
from ..problem import Problem
from ..solution import Lazy, Solution
from . import integrators, nlp_structure
from .base import Backend, Callback, Option
from .nlp_second_order import certify
from .nlp_structure import StagedNLP
from .starts import boundary_cubic, check_start, straight_line, torque_along

#: IPOPT's linear solver (MUMPS) keeps process-wide state and is not re-entrant, and
#: ``solver.stats()`` belongs to the last call: IPOPT solves in one process run one at a time
#: (threads wait here; use processes, as ``ocp-toolbox study`` does, to run them in parallel)
IPOPT_LOCK = threading.Lock()

#: absolute constraint violation allowed at an IPOPT "acceptable" point (IPOPT's default is 1e-2)
ACCEPTABLE_CONSTR_VIOL = 1e-6

IPOPT_OPTIONS = (
    Option("tol", 1e-10, "IPOPT's convergence tolerance (tol) on the scaled NLP error", float,
           positive=True, maximum=1e-4),
    Option("max_iterations", 500, "IPOPT's maximum number of iterations (max_iter)", int,
           minimum=1, maximum=100000),
    Option("acceptable", True, "count IPOPT's Solved_To_Acceptable_Level as converged", bool),
    Option("verbose", False, "print IPOPT's iteration log (print_level 5) and timings", bool),
    Option("start", "cubic", "initial guess without a start solution: the cubic q(t) through "
           "the boundary values or the straight line, u from the inverse dynamics (2)", str,
           choices=("cubic", "straight")),
)

_STATUS = {
    "Solve_Succeeded": 0,
    "Infeasible_Problem_Detected": 4,
    "Maximum_Iterations_Exceeded": 1,
    "Maximum_CpuTime_Exceeded": 1,
    "Maximum_WallTime_Exceeded": 1,
    "Error_In_Step_Computation": 2,
    "Diverging_Iterates": 3,
    "Invalid_Number_Detected": 3,
}


def map_status(return_status: str, acceptable: bool = True) -> int:
    """The :class:`~ocp_toolbox.solution.Solution` status code of an IPOPT return_status."""
    if return_status == "Solved_To_Acceptable_Level":
        return 0 if acceptable else 5
    return _STATUS.get(return_status, 5)


def ipopt_options(opts: dict) -> dict:
    """The ``nlpsol`` options dict for the shared IPOPT settings in ``opts``."""
    verbose = bool(opts["verbose"])
    return {
        "ipopt.tol": float(opts["tol"]),
        "ipopt.max_iter": int(opts["max_iterations"]),
        "ipopt.acceptable_constr_viol_tol": ACCEPTABLE_CONSTR_VIOL,
        "ipopt.print_level": 5 if verbose else 0,
        "ipopt.sb": "yes",
        "print_time": verbose,
        "show_eval_warnings": verbose,
        # a failed solve is a result, not an exception (see the status table)
        "error_on_fail": False,
    }


#: the stage functions and their compiled versions, per model and structure (not per N)
STAGES = cache("direct-backend stage functions", maxsize=32)
COMPILED_STAGES = cache("direct-backend compiled stage functions", maxsize=32)

#: nlpsol settings beside IPOPT's own (see the module docstring, "Tuning")
NLPSOL_OPTIONS = {
    # the parameters' multipliers are never used: skip the extra sweep that computes them
    "calc_lam_p": False,
    # nor the AD of the whole NLP graph for the base class's multiplier recomputation
    "no_nlp_grad": True,
}

STARTS = ("cubic", "straight")


def guess_jet(problem: Problem, start, t: np.ndarray) -> tuple[np.ndarray, str]:
    """(q, q̇, q̈, u, u̇), each (n, len t), of the initial guess at times ``t`` for a checked
    ``start`` (a Solution, ``"cubic"`` or ``"straight"``); and its label."""
    n, T = problem.n, problem.T
    t = np.asarray(t, dtype=float)
    if isinstance(start, Solution):
        z = start.rescaled_jet(t, T).reshape(6, n, t.size)
        return z[[0, 1, 2, 3, 4]], f"solution of {start.backend} (T = {start.T:g} s, rescaled)"
    if start == "cubic":
        path, label = boundary_cubic(problem, t), "cubic through the boundary values"
    else:
        path, label = straight_line(problem, t), "straight line"
    u, du = torque_along(optimality_conditions(problem.model), path)
    return np.stack([path[0], path[1], path[2], u, du]), label


class IpoptBackend(Backend):
    """Base class of the IPOPT backends (see the module docstring).

    Subclasses implement :meth:`build` (ending with :meth:`set_nlp`), :meth:`initial_guess`,
    :meth:`torque_bounds` and :meth:`trajectories`.
    """

    supports_bounds = True
    supports_ivp = False

    # -- NLP ----------------------------------------------------------------------------------
    def parameter_symbols(self):
        """MX symbols (p, T, q0, v0, qT, vT) of the parameter vector p = [T, q0, v0, qT, vT]."""
        n = self.model.dof
        p = ca.MX.sym("p", 1 + 4 * n)
        return (p, p[0], p[1:1 + n], p[1 + n:1 + 2 * n], p[1 + 2 * n:1 + 3 * n],
                p[1 + 3 * n:1 + 4 * n])

    @staticmethod
    def parameter_values(problem: Problem) -> np.ndarray:
        b = problem.boundary
        return np.concatenate([[b.T], b.q0, b.v0, b.qT, b.vT])

    def cached_stages(self, build):
        """``build()`` (the stage functions, which depend on the model and the structural
        options, not on N) once per process for every N (:data:`STAGES`)."""
        return STAGES.get(self._stage_key(), build)

    def _stage_key(self) -> tuple:
        return (self.name, self.model.key, tuple(sorted(self.structure.items())),
                self.has_bounds)

    def set_nlp(self, staged: StagedNLP, lbg=None, ubg=None) -> None:
        """Register the NLP (its stage structure); ``lbg``/``ubg`` are the constant constraint
        bounds (default: equalities). Starts compiling the stage functions in the background
        (see the module docstring, "Tuning")."""
        self.staged = staged
        self.nlp = staged.nlp()
        self.nx, self.ng = staged.nw, staged.ng
        zeros = np.zeros(self.ng)
        self.lbg0 = zeros if lbg is None else np.asarray(lbg, float)
        self.ubg0 = zeros if ubg is None else np.asarray(ubg, float)
        self._solvers = Cache(f"{self.name} nlpsol", maxsize=8)
        self._jit = {"staged": None, "status": "interpreted (compilation pending)"}
        self._jit_thread = None
        ready = COMPILED_STAGES.peek(self._stage_key())
        bundles = None
        if ready is None:
            # on disk from an earlier process: a file test and a dlopen, no code generation
            # (the bundles are named by a content key, not by their C source), so that the
            # first solve of a process is compiled too, not interpreted while a thread fetches
            # the same libraries
            bundles = self._stage_bundles()
            ready = self._load_stages(bundles)
            if ready is not None:
                COMPILED_STAGES.put(self._stage_key(), ready)
        if ready is not None:
            # also: compiled for another N of this structure (a pi_tol level, a sweep in N);
            # ``staged`` stays the interpreted NLP (the one with derivatives)
            self._use_compiled(*ready)
            return
        self._jit_thread = threading.Thread(target=self._compile, args=(bundles,),
                                            name="ocp-jit-nlp", daemon=True)
        self._jit_thread.start()

    def _compile(self, bundles: list[codegen.Bundle]) -> None:
        # two libraries: a Hessian over the instruction limit leaves the others compiled
        self._use_compiled(*COMPILED_STAGES.get(
            self._stage_key(), lambda: self._collect([(b, b.build()) for b in bundles])))

    def _stage_bundles(self) -> list[codegen.Bundle]:
        """The two libraries of the stage functions (value, gradient and Jacobian; Hessian),
        named by a content key: the equations' key (model, form, their source), the stage key
        and the source of the modules that build the stage expressions. A stale library is
        still caught on loading (:mod:`ocp_toolbox.codegen` checks its values)."""
        funs = self.staged.stage.bundle()
        files = tuple(sorted(set(class_sources(type(self)))
                             | {nlp_structure.__file__, integrators.__file__}))
        key = digest("ipopt stage", self.oc.key, repr(self._stage_key()[2:]), self.name,
                     source_digest(files))
        return [codegen.Bundle(part, f"{key}-{i}") for i, part in
                enumerate((funs[:3], funs[3:]))]

    def _load_stages(self, bundles: list[codegen.Bundle]) -> tuple[dict, str] | None:
        """(compiled functions, status) if every stage library is on disk (or compilation is
        not possible: then the interpreted functions), else None."""
        found = []
        for bundle in bundles:
            result = bundle.load()
            if result is None:
                return None
            found.append((bundle, result))
        return self._collect(found)

    @staticmethod
    def _collect(found) -> tuple[dict, str]:
        compiled, status = {}, []
        for bundle, result in found:
            compiled.update({f.name(): result[f.name()] for f in bundle.points
                             if result[f.name()] is not f})
            status.append(codegen.status(bundle.key, bundle.points[-1].name()))
        return compiled, "; ".join(status)

    def _use_compiled(self, compiled: dict, status: str) -> None:
        if compiled:
            self._jit["staged"] = self.staged.with_functions(compiled)
        self._jit["status"] = status

    def wait_compiled(self) -> str:
        """Wait for the background compilation of the stage functions; how they are provided
        (compiled, cached or interpreted, with the reason: :func:`codegen.status`)."""
        if self._jit_thread is not None:
            self._jit_thread.join()
        return self._jit["status"]

    def current_nlp(self) -> StagedNLP:
        """The compiled stage functions once they are ready, the interpreted ones until then
        (identical results)."""
        return self._jit["staged"] or self.staged

    def solver(self, opts) -> tuple[ca.Function, float]:
        """The ``nlpsol`` for the IPOPT settings in ``opts`` (cached per setting: IPOPT's
        options are fixed when CasADi creates it), and its creation time (0 when reused)."""
        staged = self.current_nlp()
        key = (staged.compiled,) + tuple(sorted(ipopt_options(opts).items()))
        created = []

        def build():
            t0 = time.perf_counter()
            name = self.name.replace("-", "_") + "_ipopt"       # a valid CasADi name
            solver = ca.nlpsol(name, "ipopt", staged.nlp(),
                               {**ipopt_options(opts), **NLPSOL_OPTIONS,
                                **staged.functions})
            created.append(time.perf_counter() - t0)
            return solver
        solver = self._solvers.get(key, build)
        return solver, (created[0] if created else 0.0)

    def finish_build(self) -> None:
        """Create the default solver during the build, so that its cost counts as build time."""
        self.solver(self.defaults)

    # -- subclass hooks -----------------------------------------------------------------------
    def initial_guess(self, problem: Problem, start) -> tuple[np.ndarray, str]:
        """The decision vector x0 and a label of where it came from."""
        raise NotImplementedError

    def torque_bounds(self, problem: Problem):
        """(lbx, ubx, lbg, ubg) for the current ``problem.torque_max`` (None: unbounded)."""
        raise NotImplementedError

    def trajectories(self, problem: Problem, x: np.ndarray) -> dict:
        """Solution fields (t, q_traj, u_traj, breakpoints, nodal, info) from the optimum x."""
        raise NotImplementedError

    # -- solve --------------------------------------------------------------------------------
    def run(self, problem: Problem, opts, start, callback: Callback | None) -> Solution:
        t0 = time.perf_counter()
        solver, setup = self.solver(opts)
        start = check_start(start, problem, STARTS, opts["start"])
        x0, start_kind = self.initial_guess(problem, start)
        lbx, ubx, lbg, ubg = self.torque_bounds(problem)
        p = self.parameter_values(problem)
        info: dict = {"start": start_kind, "unknowns": self.nx, "constraints": self.ng,
                      "solver_setup_s": setup, "jit": self._jit["status"]}
        history: list[dict] = []
        multipliers = None
        restart = ""
        args = dict(p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        try:
            with IPOPT_LOCK:
                res = solver(x0=x0, **args)
                stats = solver.stats()
                return_status = str(stats.get("return_status", "unknown"))
                niter = int(stats.get("iter_count", 0))
                history = ipopt_history(stats)
                if return_status == "Solved_To_Acceptable_Level":
                    # acceptable is not stationary (module docstring): once more from there
                    res, return_status, more, record = _restart(solver, res, niter, args)
                    info["acceptable_restart"] = record
                    history += more
                    niter += record["restart"]
                    restart = restart_note(record)
            x = np.asarray(res["x"]).ravel()
            multipliers = (np.asarray(res["lam_g"]).ravel(), np.asarray(res["lam_x"]).ravel())
            info["nlp_cost"] = float(res["f"])
            g = np.asarray(res["g"]).ravel()
            viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
            info["constraint_violation"] = float(np.max(viol)) if viol.size else 0.0
        except RuntimeError as exc:   # an evaluation error inside CasADi/IPOPT
            x, return_status, niter = x0, f"exception: {exc}".splitlines()[0], 0
        info["return_status"] = return_status
        status = map_status(return_status, opts["acceptable"])
        if status == 0 and not np.all(np.isfinite(x)):
            status = 3
        if callback is not None:
            for entry in history:
                callback(dict(entry, backend=self.name))
        message = (f"IPOPT: {return_status} after {niter} iterations"
                   f" (tol = {opts['tol']:g}; start: {start_kind}{restart})")
        if "constraint_violation" in info:
            message += f", max constraint violation {info['constraint_violation']:.1e}"
        fields = self.trajectories(problem, x)
        info.update(fields.pop("info", {}))
        solve_time = time.perf_counter() - t0
        certificate = None
        if status == 0 and multipliers is not None:
            bounds = (lbx, ubx, lbg, ubg)
            certificate = Lazy(lambda: certify(self, problem, x, *multipliers, bounds))
        return Solution(backend=self.name, problem=problem, status=status, message=message,
                        niter=niter, nodes=self.nodes, history=history,
                        solve_time_s=solve_time, info=info, certificate=certificate, **fields)


def _restart(solver, res: dict, niter: int, args: dict):
    """IPOPT once more from the acceptable point ``res`` (reached after ``niter`` iterations;
    call under IPOPT_LOCK): :func:`restart_acceptable` with the NLP solver."""
    def again():
        out = solver(x0=res["x"], **args)
        return out, solver.stats(), bool(np.all(np.isfinite(np.asarray(out["x"]))))
    return restart_acceptable(again, res, float(res["f"]), niter)


def restart_acceptable(again, acceptable, cost: float, niter: int):
    """The solve once more from an acceptable point (module docstring): ``again()`` runs it and
    returns (its result, its IPOPT stats, whether its result is finite); ``acceptable`` is the
    acceptable point's result, of NLP cost ``cost``, reached after ``niter`` iterations. Returns
    the result kept, its return_status, the restart's history records (numbered on from
    ``niter``) and the record of ``info["acceptable_restart"]`` (both iteration counts, the
    restart's return_status, the acceptable point's NLP cost, whether it was kept). The
    restart's result is kept unless it failed (an evaluation error included), else the
    acceptable point."""
    record = {"first": niter, "restart": 0, "acceptable_cost": cost, "kept": True}
    try:
        result, stats, finite = again()
        record.update(return_status=str(stats.get("return_status", "unknown")),
                      restart=int(stats.get("iter_count", 0)))
        # its iteration 0 is the acceptable point, the last record of the first run
        history = [dict(e, iteration=niter + e["iteration"], restart=True)
                   for e in ipopt_history(stats)[1:]]
        record["kept"] = map_status(record["return_status"]) != 0 or not finite
    except RuntimeError as exc:   # an evaluation error inside CasADi/IPOPT
        record["return_status"], history = f"exception: {exc}".splitlines()[0], []
    if record["kept"]:
        return acceptable, "Solved_To_Acceptable_Level", history, record
    return result, record["return_status"], history, record


def restart_note(record: dict) -> str:
    """What the message says of a restart (:func:`_restart`'s record)."""
    return (f"; Solved_To_Acceptable_Level after {record['first']}, restarted from that point: "
            f"{record['return_status']} after {record['restart']}"
            + (", the acceptable point kept" if record["kept"] else ""))


def ipopt_history(stats: dict) -> list[dict]:
    """One dict per IPOPT iteration from a solve's ``stats()`` (the ``history`` of a
    Solution, and what the callback receives)."""
    it = stats.get("iterations") or {}
    keys = [k for k in ("obj", "inf_pr", "inf_du", "mu", "alpha_pr", "alpha_du") if k in it]
    if not keys:
        return []
    names = {"obj": "objective", "inf_pr": "primal_infeasibility",
             "inf_du": "dual_infeasibility", "mu": "barrier", "alpha_pr": "alpha",
             "alpha_du": "alpha_dual"}
    return [dict({"iteration": i}, **{names[k]: float(it[k][i]) for k in keys})
            for i in range(len(it[keys[0]]))]
