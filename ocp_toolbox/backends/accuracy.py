"""A-posteriori estimates of the PI error, and solves to a requested PI tolerance (``pi_tol``).

Both rest on one fact: the PI (6) of every backend converges at a known order p in its
resolution R (elements or intervals N, or the RK4 ``steps`` of indirect shooting), measured
on the shipped arms (``results/bench/work_precision.csv``; ``tests/test_accuracy.py``):

=====================  ================================  ======================  ==========
backend                R                                 p (PI error ~ R^-p)     max_nodes
=====================  ================================  ======================  ==========
``chfe``               elements N                        4 (as q and u: h^4)     6400
``qhfe``               elements N                        6 (as q and u: h^6)     3200
``collocation``        intervals N                       2d (Legendre), 2d - 1   2000
                                                         (Radau)
``direct-shooting``    intervals N (``substeps`` fixed)  4 (RK4)                 2000
``indirect-shooting``  RK4 ``steps`` (``nodes``: output  4 (RK4); CVODES: none   64000
                       grid)
=====================  ================================  ======================  ==========

``max_nodes`` (the default of the largest R a pi_tol solve tries: the backend's
``max_resolution``) is a guard against a tolerance that cannot be met, not a measured limit;
the size guards (:mod:`ocp_toolbox.guards`) apply to every level as well. The first level of a
pi_tol solve is R_0 = max(first, ⌈per_second · T⌉) (the backend's ``pi_tol_start``): chfe
(6, 6/s), qhfe (3, 3/s), collocation (5, 5/s), direct-shooting (4, 4/s), indirect-shooting
(20, 20 steps/s). IPOPT's cold start finds a local minimum that depends on the mesh, and the
later levels keep it: for the two IPOPT backends these are the rates at which it finds the
minimum on every shipped problem at T = 1 … 10 s (measured: collocation at 3/s ends on another
extremal at one_link, T = 8 s, N = 24; direct shooting at 5/s at experiment 2, N = 15).

The estimate of a solution at a fixed resolution (``Solution.pi_error_estimate``)
    The backend solves the problem again at 2R, started from the solution itself, and
    ``pi_error_estimate = |J_R - J_2R| / (1 - 2^-p) / |J_2R|`` (Richardson's estimate of the
    coarser value's error). The finer solve is used, not a coarser one, because it needs no
    asymptotic regime: the estimate is at least (1 - e_2R/e_R) times the true error e_R, so it
    falls below a tenth of it only if the doubled resolution gains less than 10 %. That
    matters where the PI error is not monotone in R: on two_link at T = 10 s the optimal motion
    swings the second link to 2.7 rad and the two-point problem is badly conditioned (an error
    in q of 4e-3 at N = 82 collocation intervals, 0.58 rad at N = 40), so the local truncation
    errors, of either sign, are amplified by sensitivities that change with the mesh, and the
    PI error jumps from 8e-7 at N = 82 to 9.6e-6 at N = 83 long before the h^6 regime (N ≳ 160).
    Computed on first access; it costs one solve at 2R from a converged start (the Hermite
    backends: 1-3 Newton steps; IPOPT: a warm-started NLP twice the size; indirect shooting: a
    second transcription at 2 steps and 1-2 Newton iterations) and the PI of the finer
    solution. If that solve fails, ``pi_error_estimate`` is None and ``error_estimate_method``
    says why; also where it met its tolerance at its start (0 iterations) or stopped at IPOPT's
    acceptable level (:func:`unresolved`): its PI then does not resolve the discretization
    error.

The indicator (``Solution.error_estimate``)
    Per interval e of ``Solution.t`` (element, collocation or shooting interval, or output
    interval), the share of the estimate: |∫_e γ_R dt - ∫_e γ_ref dt| times the estimate's
    factor, divided by |J_ref|, with γ = ½ uᵀM⁻¹u the integrand of (6) and "ref" the finer (or,
    for ``pi_tol``, the previous level's) solution, integrated on the union of both meshes. The
    indicators add up to at least the factor times |J_R − J_ref| / |J_ref|, which is the estimate
    at a fixed resolution; a pi_tol estimate can be larger, where it takes the previous levels'
    prediction (:func:`level_estimate`). The large ones mark where to refine.

``pi_tol`` (:func:`solve_to_tolerance`)
    Uniform refinement on a sequence of levels R_0 = max(first, ⌈per_second · T⌉) (the
    backend's ``pi_tol_start``), R_1 = 2 R_0, then R_k+1 = R_k (est_k / (σ pi_tol))^(1/p),
    σ = :data:`SAFETY`, kept within [1.5 R_k, 4 R_k]; each level starts from the previous
    level's converged solution of the same backend (the first from ``start``; from the second
    level on, the globalizing backends run a single Newton iteration from it, see
    :func:`_continuation_options`, and the returned level's ``minimality`` is its Jacobi test,
    computed on first access and checked against the previous level's; with ``globalization =
    "lowest"`` each such level also runs the chain's searches at its own resolution, and where
    they certify a minimum lower by more than :data:`RIVAL_MARGIN` the ladder starts again on
    it, :func:`_rival_at_level`; these leave out the excursion search, which runs once more,
    alone, where the ladder first meets pi_tol and the screen found a start below the cubic,
    at that level's resolution (a Hermite backend's, where it certifies nothing, doubled up
    to the search's finest mesh: :func:`_final_search`): a lower certified minimum restarts
    the ladder at the resolution that found it, and if that ladder does not meet pi_tol the
    one that did is returned, with a note). With the
    level ratio r_k = R_k / R_k-1 and Δ_k = J_k - J_k-1, level k ≥ 2 has the estimate

        est_k = max(|Δ_k|, ρ_k |Δ_k-1|) / (r_k^q - 1) / |J_k|,

    ρ_k the ratio Δ_k / Δ_k-1 that order q predicts: the second term guards against two
    levels whose errors cancel by chance. q is the order p, or the lower order that the three
    levels show when Δ_k / Δ_k-1 is above ρ_k at order p (:func:`observed_order`): Richardson
    at an order the levels have not reached yet would underestimate the error.
    The first level k ≥ 2 with est_k ≤ pi_tol is returned, with ``pi_error_estimate = est_k``.
    A level that does not converge is left out and the next one doubles R (two failures in a
    row end the solve with the last failure; three before any level has converged, since a cold
    start's globalization can need a finer mesh than the first level's; the levels of one solve
    share their descent paths, :func:`~ocp_toolbox.backends.globalization.shared_descent`, so a
    failed level's descent is not run again, nor its start attempts that did not converge). A
    next level beyond ``max_nodes`` (default: the backend's ``max_resolution``) is replaced by
    ``max_nodes`` itself when that is at least
    :data:`LAST_RATIO` times the last level. When the next level would still exceed
    ``max_nodes``, or the size guards (:mod:`ocp_toolbox.guards`) refuse it,
    the solve ends in status 1 with the estimate reached; so does a level that met its
    tolerance at its start or stopped at IPOPT's acceptable level (pi_tol is then below what
    the solver's tolerance resolves). ``info["pi_tol"]`` and the message
    record the levels; ``solve_time_s`` and ``build_time_s`` are the totals over the levels,
    a level solved twice (its single Newton iteration failed) counting both solves.

References
    L. F. Richardson, "The deferred approach to the limit," Phil. Trans. R. Soc. A 226, 1927.
    U. Ascher, R. Mattheij, R. Russell, *Numerical Solution of Boundary Value Problems for ODEs*,
    SIAM 1995, Sec. 9.3 (error estimation and mesh selection, as in COLSYS).
    J. Kierzenka, L. F. Shampine, "A BVP solver based on residual control and the MATLAB PSE,"
    ACM TOMS 27, 2001 (scipy's ``solve_bvp``).
"""
from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Mapping
from contextlib import nullcontext
from typing import Any

import numpy as np

from ..errors import InputError
from ..problem import Problem
from ..solution import ErrorEstimate, Lazy, Solution
from .globalization import only_excursions, shared_descent

#: the tolerance when neither the call nor the problem file gives ``nodes`` or ``pi_tol``
DEFAULT_PI_TOL = 1e-6
#: the range of pi_tol: below 1e-12 the PI's quadrature and the solvers' tolerances in double
#: precision do not resolve it; above 0.1 it is not an accuracy requirement but a typing mistake
PI_TOL_MIN, PI_TOL_MAX = 1e-12, 1e-1
#: the next level aims at this fraction of pi_tol
SAFETY = 0.5
#: bounds of the ratio of two levels
MIN_RATIO, MAX_RATIO = 1.5, 4.0
#: a next level beyond max_nodes is replaced by max_nodes itself if that is at least this many
#: times the last level (so the ladder ends with the estimate the bound allows)
LAST_RATIO = 1.25
#: two PIs this close (relative) are one to rounding (:func:`unresolved`)
SAME_PI = 1e-13
#: the lowest order an estimate assumes (:func:`observed_order`)
MIN_ORDER = 1.0
#: parts of every mesh interval in the quadrature of a level's PI (:func:`quadrature_pi`)
LEVEL_SUBINTERVALS = 4
#: the 6-point Gauss-Legendre rule on [0, 1]: nodes, weights
_GAUSS6 = tuple(np.array(a) for a in (lambda x, w: ((x + 1) / 2, w / 2))(
    *np.polynomial.legendre.leggauss(6)))


# -- input ------------------------------------------------------------------------------------
def check_pi_tol(value: Any, source: str = "<python>", key: str = "pi_tol") -> float:
    """pi_tol as a float in [PI_TOL_MIN, PI_TOL_MAX]; an InputError naming ``key`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"expected a relative PI tolerance (a number), got "
                         f"{type(value).__name__} {value!r}", source, key)
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"expected a finite relative PI tolerance > 0, got {value}", source,
                         key)
    if not PI_TOL_MIN <= value <= PI_TOL_MAX:
        raise InputError(f"expected {PI_TOL_MIN:g} <= pi_tol <= {PI_TOL_MAX:g} (a relative PI "
                         f"error; below {PI_TOL_MIN:g} double precision and the solvers' "
                         f"tolerances do not resolve it), got {value:g}", source, key)
    return value


def check_max_nodes(value: Any, source: str = "<python>", key: str = "max_nodes") -> int:
    from ..validate import MAX_NODES
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or \
            not 1 <= value <= MAX_NODES:
        raise InputError(f"expected an integer 1 <= max_nodes <= {MAX_NODES:g}, got {value!r}",
                         source, key)
    return int(value)


def resolution_key(cls) -> str:
    """The name of what sets the accuracy: ``nodes``, or the backend's option (``steps``)."""
    return cls.resolution_option or "nodes"


@dataclasses.dataclass(frozen=True)
class Plan:
    """How :func:`ocp_toolbox.solve` runs: at a fixed ``nodes`` (pi_tol None) or to pi_tol."""

    nodes: int
    pi_tol: float | None
    max_nodes: int | None


def ivp_refusal(key: str) -> str:
    """Why an initial-value problem takes no pi_tol, and what to give instead (``key``)."""
    return f"an initial-value problem has no PI (6) for pi_tol to bound; give {key}"


def pi_tol_refusal(cls, problem: Problem, opts: Mapping) -> str | None:
    """Why pi_tol cannot choose the resolution of ``cls`` on ``problem`` with the full options
    ``opts`` (an initial-value problem; a PI error of no known order in a resolution), and
    what to give instead; None where it can. The API, ``compare`` and the CLI refuse with it."""
    key = resolution_key(cls)
    if problem.is_ivp:
        return ivp_refusal(key)
    if cls.order_of_pi(opts) is None:
        return (f"backend {cls.name!r} has no PI error estimate of known order in a resolution "
                f"with these options ({cls.no_estimate_reason()}), so pi_tol cannot choose one; "
                f"give {key} instead")
    return None


def plan(cls, problem: Problem, name: str, nodes, pi_tol, max_nodes, options: Mapping,
         opts: Mapping, source: str = "<python>") -> Plan:
    """The resolution rule of a solve (:func:`ocp_toolbox.solve`): the call's ``nodes`` (or
    ``steps``) or ``pi_tol`` first, else the problem file's, else pi_tol =
    :data:`DEFAULT_PI_TOL` (a fixed default resolution for a backend without a known order).
    Both in the call is refused, naming ``pi_tol``; for indirect shooting, whose ``nodes`` is
    the output grid, nodes with pi_tol is allowed and nodes alone keeps the fixed ``steps``."""
    key = resolution_key(cls)
    call_res = nodes if key == "nodes" else options.get(key)
    solver = problem.solver
    # where pi_tol and max_nodes came from: the call, else the file's [solver.<name>] or [solver]
    origin = {k: (source, k) if value is not None else
              (problem.source, f"solver.{name}.{k}" if name in per_backend else f"solver.{k}")
              for k, value, per_backend in (("pi_tol", pi_tol, solver.backend_pi_tol),
                                            ("max_nodes", max_nodes, solver.backend_max_nodes))}
    if max_nodes is None:
        max_nodes = solver.max_nodes_for(name)
    else:
        max_nodes = check_max_nodes(max_nodes, source)
    order = None if problem.is_ivp else cls.order_of_pi(opts)
    if pi_tol is not None and problem.is_ivp:
        raise InputError(pi_tol_refusal(cls, problem, opts), source, "pi_tol")
    if pi_tol is not None:
        pi_tol = check_pi_tol(pi_tol, source)
        if call_res is not None:
            raise InputError(f"give {key} (a fixed resolution) or pi_tol (the resolution chosen "
                             f"to meet it), not both", source, "pi_tol")
    elif call_res is None and nodes is None:
        # (for indirect shooting a given nodes, the output grid, also asks for the fixed
        # resolution: its steps, given or default)
        file_res = solver.nodes_for(name) if key == "nodes" else \
            (solver.options_for(name).get(key) or solver.nodes_for(name))
        file_tol = solver.pi_tol_for(name)
        if name in solver.backend_pi_tol or (file_res is None and file_tol is not None):
            pi_tol = file_tol
        elif file_res is None and order is not None:
            pi_tol = DEFAULT_PI_TOL
    if pi_tol is not None and order is None:
        raise InputError(pi_tol_refusal(cls, problem, opts), *origin["pi_tol"])
    if pi_tol is not None and max_nodes is not None:
        first = cls.effective_resolution(first_resolution(cls, problem.T), opts)
        if max_nodes < first:
            raise InputError(f"expected max_nodes >= {first}, the first level of a pi_tol "
                             f"solve with {cls.name!r} at T = {problem.T:g} s ({key} = {first}), "
                             f"got {max_nodes}", *origin["max_nodes"])
    if key != "nodes" or pi_tol is None:
        nodes = nodes if nodes is not None else (solver.nodes_for(name) or cls.default_nodes)
    return Plan(nodes=nodes, pi_tol=pi_tol, max_nodes=max_nodes)


# -- one solve at a resolution ----------------------------------------------------------------
def resolution_of(cls, nodes: int, opts: Mapping) -> int:
    """The resolution of a solve with ``nodes`` and ``opts``, as the backend runs it
    (:meth:`~ocp_toolbox.backends.base.Backend.effective_resolution`)."""
    key = cls.resolution_option
    return cls.effective_resolution(int(nodes if key is None else opts[key]), opts)


def at_resolution(cls, problem: Problem, nodes: int, opts: Mapping, resolution: int):
    """(transcription, options) of ``cls`` at ``resolution`` (nodes, or the resolution
    option)."""
    from .base import transcription
    opts = dict(opts)
    if cls.resolution_option is None:
        nodes = resolution
    else:
        opts[cls.resolution_option] = int(resolution)
    return transcription(cls, problem, nodes, opts), opts


def solve_at(cls, problem: Problem, nodes: int, opts: Mapping, resolution: int, start,
             callback=None) -> Solution:
    """One solve of ``cls`` at ``resolution`` (nodes, or the resolution option)."""
    backend, opts = at_resolution(cls, problem, nodes, opts, resolution)
    return backend.solve_with(problem, opts, start, callback)


def solve_following(cls, problem: Problem, nodes: int, opts: Mapping, resolution: int,
                    start: Solution, callback=None) -> Solution:
    """:func:`solve_at` from a converged ``start``, on its extremal: a single Newton iteration
    where the backend globalizes (:func:`_continuation_options`), the full chain of ``opts``
    only if that fails."""
    continued = _continuation_options(cls, opts, start)
    sol = solve_at(cls, problem, nodes, continued, resolution, start, callback)
    if continued is not opts and not sol.converged:
        failed = sol
        sol = solve_at(cls, problem, nodes, opts, resolution, start, callback)
        # the caller waited for both solves: the times count the failed one too
        sol.solve_time_s += failed.solve_time_s
        sol.build_time_s += failed.build_time_s
        sol.info["continuation"] = (
            f"the single Newton iteration from the previous level: {failed.status_name} after "
            f"{failed.niter} iterations ({failed.solve_time_s:.3g} s); solved again with "
            f"globalization = {opts['globalization']!r}")
    return sol


def detached(sol: Solution, keep: tuple[str, ...] = ()) -> Solution:
    """A copy of a solution without its lazy annotations (a start that holds no workspace and
    does not refer back to ``sol``); of its ``info`` only the entries ``keep`` (what a
    continuation from it reads: the backend's ``continuation_info``)."""
    metrics = dict(sol.metrics) if sol.metrics.computed else None
    info = {k: sol.info[k] for k in keep if k in sol.info}
    return dataclasses.replace(sol, metrics=metrics, certificate=None, estimate=None,
                               nodal={k: np.array(v) for k, v in sol.nodal.items()},
                               history=[], info=info)


# -- estimates ----------------------------------------------------------------------------------
def interval_integrals(sol: Solution, other: Solution, edges: np.ndarray) -> np.ndarray:
    """∫_e (γ_sol - γ_other) dt for every interval e of ``edges``, on the union of the meshes."""
    from ..equations import optimality_conditions
    from ..metrics import quadrature_grid
    T = sol.T
    bp = np.union1d(np.union1d(sol.breakpoints, other.breakpoints), edges)
    t, w = quadrature_grid(bp, T)
    oc = optimality_conditions(sol.problem.model)
    with np.errstate(all="ignore"):
        g = [np.ravel(oc.map_eval("cost_integrand", s.q(t), s.u(t))) for s in (sol, other)]
    which = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, edges.size - 2)
    return np.bincount(which, weights=w * (g[0] - g[1]), minlength=edges.size - 1)


def quadrature_pi(sol: Solution) -> float:
    """The PI (6) of ``sol`` without the residuals of the full metrics (what a pi_tol level and
    an estimate need). A Hermite solution on a uniform mesh (the HFE backends, indirect
    shooting) gives the value ``sol.pi`` reports, by the same single compiled call
    (:func:`ocp_toolbox.metrics.pi_only`). Any other solution is integrated by a 6-point Gauss
    rule on each of :data:`LEVEL_SUBINTERVALS` equal parts of every interval between its
    breakpoints, which agrees with ``sol.pi`` (:mod:`ocp_toolbox.metrics`, at least 200
    intervals) to the rounding of the sums (``tests/test_accuracy.py`` holds the direct
    backends to 1e-13 relative)."""
    from ..equations import optimality_conditions
    from ..metrics import pi_only
    value = pi_only(sol)
    if value is not None:
        return value
    bp = np.asarray(sol.breakpoints, dtype=float)
    sub = LEVEL_SUBINTERVALS
    fine = np.r_[(bp[:-1, None] + np.diff(bp)[:, None] * np.arange(sub)[None, :] / sub).ravel(),
                 bp[-1]]
    h = np.diff(fine)[:, None]
    t = (fine[:-1, None] + h * _GAUSS6[0][None, :]).ravel()
    w = (h * _GAUSS6[1][None, :]).ravel()
    oc = optimality_conditions(sol.problem.model)
    with np.errstate(all="ignore"):
        gamma = oc.map_eval("cost_integrand", sol.q(t), sol.u(t))
    return float(np.sum(w * np.ravel(gamma)))


def indicator(sol: Solution, other: Solution, factor: float) -> np.ndarray:
    """Per interval of ``sol.t``: |∫_e γ_sol - ∫_e γ_other| · factor / |J_other|."""
    edges = np.asarray(sol.t, dtype=float)
    return np.abs(interval_integrals(sol, other, edges)) * factor / abs(quadrature_pi(other))


def _fixed_estimate(cls, problem: Problem, nodes: int, opts: dict, start: Solution) -> ErrorEstimate:
    p = cls.order_of_pi(opts)
    if problem.is_ivp:
        return ErrorEstimate(None, "none: an initial-value problem has no PI")
    if p is None:
        return ErrorEstimate(None, f"none: {cls.no_estimate_reason()}")
    key, R = resolution_key(cls), resolution_of(cls, nodes, opts)
    method = (f"Richardson against the solve at {key} = {2 * R} (twice {R}) from this "
              f"solution, order {p}")
    labels = {"resolution": f"{key} = {R}", "reference_resolution": f"{key} = {2 * R}"}
    try:
        fine = solve_following(cls, problem, nodes, opts, 2 * R, start)
    except InputError as exc:          # the size guards refuse the finer solve
        return ErrorEstimate(None, f"not estimated: {exc}")
    return against_finer(start, fine, 1.0 / (1.0 - 2.0 ** -p), method, **labels)


def _same(a: float, b: float) -> bool:
    """Two PIs equal to rounding."""
    return abs(a - b) <= SAME_PI * abs(b)


def unresolved(fine: Solution, fine_pi: float,
               coarser: list[tuple[Solution, float]]) -> tuple[str, str] | None:
    """Why the PI of the finer solve ``fine`` does not resolve its difference from the coarser
    solves ``coarser`` ((solution, PI) pairs): (a phrase after "the solve at R ...", the advice
    to add), or None; one rule for the estimate at a fixed resolution and for a pi_tol level:

    * it met its tolerance at its start (0 iterations): its PI is the coarser extremal
      evaluated again (indirect shooting on two_link at T = 1 s at its default steps, direct
      shooting at N = 160: ``tests/test_accuracy.py``). Not where every coarser solve too
      stopped at its start with the same PI: the start is then an extremal at every resolution
      (the one-link arm held horizontal from the straight start, a constant path every mesh
      represents exactly);
    * it stopped at IPOPT's acceptable level, short of its ``tol``, even after the restart from
      that point (:mod:`~ocp_toolbox.backends._ipopt`): its PI is resolved to the acceptable
      tolerances only, and it can agree with the coarser levels far more closely than it is
      accurate (rockit on two_link at T = 1 s with pi_tol = 1e-11: the level N = 512 "met" the
      tolerance with an estimate about a thousandth of its true error;
      ``tests/test_peers.py``)."""
    if fine.niter == 0 and not all(c.niter == 0 and _same(pi, fine_pi) for c, pi in coarser):
        return "met its tolerance at its start (0 iterations)", "; tighten tol"
    if fine.info.get("return_status") == "Solved_To_Acceptable_Level":
        return "stopped at IPOPT's acceptable level, short of its tol", ""
    return None


def against_finer(sol: Solution, fine: Solution, factor: float, method: str, resolution: str,
                  reference_resolution: str) -> ErrorEstimate:
    """The estimate of ``sol`` from a more accurate solve ``fine`` of the same problem:
    ``factor`` |J - J_fine| / |J_fine|, with its indicator; none, saying why, where ``fine``
    did not converge. ``resolution`` and ``reference_resolution`` name both (for the check of
    the minimality verdict against ``fine``'s)."""
    labels = {"resolution": resolution, "reference_resolution": reference_resolution}
    fine_pi = quadrature_pi(fine) if fine.converged else float("nan")
    if not fine_pi or not math.isfinite(fine_pi):
        return ErrorEstimate(None, f"not estimated: the solve at {reference_resolution} did "
                                   f"not converge ({fine.message})", reference=fine, **labels)
    why = unresolved(fine, fine_pi, [(sol, quadrature_pi(sol))])
    if why is not None:
        return ErrorEstimate(None, f"not estimated: the solve at {reference_resolution} "
                                   f"{why[0]}, so the discretization error is below what the "
                                   f"solver's tolerance resolves{why[1]}",
                             reference=fine, **labels)
    est = abs(quadrature_pi(sol) - fine_pi) * factor / abs(fine_pi)
    return ErrorEstimate(est, method, indicator(sol, fine, factor), reference=fine, **labels)


def attach_estimate(cls, problem: Problem, nodes: int, opts: Mapping, sol: Solution) -> None:
    """Give a converged fixed-resolution solution its lazy estimate (module docstring)."""
    if sol.status != 0 or sol.estimate is not None:
        return
    # detached when asked (the copy costs a call that does not ask); by a weak reference, so
    # that the estimate does not keep the solution alive
    ref, opts = weakref.ref(sol), dict(opts)
    sol.estimate = Lazy(lambda: _fixed_estimate(cls, problem, nodes, opts,
                                                detached(ref(), cls.continuation_info)))


# -- pi_tol -----------------------------------------------------------------------------------
@dataclasses.dataclass
class _Level:
    resolution: int
    sol: Solution
    estimate: float | None = None
    pi: float | None = None          # quadrature_pi of a converged level

    def record(self) -> dict:
        s = self.sol
        out = {"resolution": self.resolution, "status": s.status_name,
               "pi": self.pi, "estimate": self.estimate,
               "iterations": s.niter, "solve_time_s": s.solve_time_s,
               "build_time_s": s.build_time_s}
        if "continuation" in s.info:
            out["continuation"] = s.info["continuation"]
        return out


def level_estimate(levels: list[_Level], p: int) -> tuple[float, float]:
    """(est_k, the factor 1 / (r_k^q - 1)) of the last of three or more converged levels, q the
    order of the estimate (:func:`observed_order`)."""
    a, b, c = levels[-3:]
    Ra, Rb, Rc = (float(x.resolution) for x in (a, b, c))
    d_prev, d_last = b.pi - a.pi, c.pi - b.pi
    q = observed_order(Ra, Rb, Rc, d_prev, d_last, p)
    rho = _ratio(Ra, Rb, Rc, q)                               # Δ_k / Δ_k-1 at order q
    factor = 1.0 / ((Rc / Rb) ** q - 1.0)
    return max(abs(d_last), rho * abs(d_prev)) * factor / abs(c.pi), factor


def _ratio(Ra: float, Rb: float, Rc: float, q: float) -> float:
    return (Rb ** -q - Rc ** -q) / (Ra ** -q - Rb ** -q)


def observed_order(Ra: float, Rb: float, Rc: float, d_prev: float, d_last: float,
                   p: int) -> float:
    """The order of the estimate: p, or the order q < p that three levels show when their
    differences shrink more slowly than order p predicts (Δ_k / Δ_k-1 = ρ(q), same sign;
    bounded below by :data:`MIN_ORDER`). Before the asymptotic regime the PI can converge
    more slowly than the method's order (indirect shooting on two_link-random3, T = 7.59 s:
    RK4 levels 152, 304, 496 with errors in the ratios 9.2 and 6.1, orders 3.2 and 3.7; the
    differences give q = 3.1), and Richardson at order p then underestimates the error (0.84
    of it there, 1.42 at q; ``tests/test_accuracy.py`` checks these numbers)."""
    if d_prev == 0.0 or d_last / d_prev <= _ratio(Ra, Rb, Rc, p):
        return float(p)                        # as fast as order p, or oscillating: order p
    observed = d_last / d_prev
    if observed >= _ratio(Ra, Rb, Rc, MIN_ORDER):
        return MIN_ORDER
    from scipy.optimize import brentq      # 0.2 s to import: not on every import
    return float(brentq(lambda q: _ratio(Ra, Rb, Rc, q) - observed, MIN_ORDER, float(p)))


def two_level_estimate(levels: list[_Level], p: int) -> float:
    a, b = levels[-2:]
    r = b.resolution / a.resolution
    return abs(b.pi - a.pi) / (r ** p - 1.0) / abs(b.pi)


def next_resolution(R: int, est: float | None, pi_tol: float, p: int) -> int:
    if est is None or not math.isfinite(est):
        return 2 * R
    ratio = (max(est, 1e-300) / (SAFETY * pi_tol)) ** (1.0 / p)
    return int(math.ceil(R * min(MAX_RATIO, max(MIN_RATIO, ratio))))


def first_resolution(cls, T: float) -> int:
    first, per_second = cls.pi_tol_start
    return max(int(first), int(math.ceil(per_second * T - 1e-9)))


def solve_to_tolerance(cls, problem: Problem, nodes: int, opts: Mapping, pi_tol: float,
                       max_nodes: int | None, start=None, callback=None) -> Solution:
    """Solve ``problem`` with ``cls`` at the resolutions the module docstring describes until
    the PI estimate is below ``pi_tol``; ``max_nodes`` bounds the resolution (status 1)."""
    p = cls.order_of_pi(opts)
    limit = max_nodes or cls.max_resolution
    key = resolution_key(cls)
    levels: list[_Level] = []
    good: list[_Level] = []
    R, prev, failures, stop = first_resolution(cls, problem.T), start, 0, ""
    restarts: list[str] = []            # globalization = "lowest": where the ladder restarted
    final_searched = False              # lowest: the excursion search at the level meeting pi_tol
    met = None                          # lowest: (levels, good, factor, restarts) of the ladder
                                        # met before that search's restart: their numbers, and
                                        # the good levels
    with shared_descent():
        while True:
            R = cls.effective_resolution(R, opts)      # > the last level's: R grew from it
            if R > limit and levels and limit >= LAST_RATIO * levels[-1].resolution and \
                    cls.effective_resolution(limit, opts) <= limit:
                R = limit                  # the last level the bound allows
            if R > limit:
                stop = f"the next level, {key} = {R}, exceeds max_nodes = {limit}"
                break
            try:
                if good:
                    # on the excursion search's rival, a level the single Newton iteration
                    # cannot reach is solved again by that search alone, not by the chain
                    with only_excursions() if met is not None else nullcontext():
                        sol = solve_following(cls, problem, nodes, opts, R, prev, callback)
                else:
                    sol = solve_at(cls, problem, nodes, opts, R, prev, callback)
                if good and opts.get("globalization") == "lowest" and sol.converged:
                    rival, note = _rival_at_level(cls, problem, nodes, opts, R, sol, start,
                                                  callback)
                    if note is not None:    # another extremal: the ladder starts again on it
                        good = []
                        restarts.append((R, note))
                        sol, rival = rival, sol
                    _count_in(sol, rival)   # the level is one solution: both solves' times
            except InputError as exc:      # the size guards
                if not levels:
                    raise
                stop = f"the next level, {key} = {R}, is refused by the size guards ({exc.detail})"
                break
            level = _Level(R, sol)
            levels.append(level)
            if sol.converged:
                level.pi = quadrature_pi(sol)
            if not sol.converged or not level.pi or not math.isfinite(level.pi):
                failures += 1
                if failures == (2 if good else 3):
                    stop = f"{'two' if good else 'three'} levels in a row did not converge"
                    break
                R = 2 * R
                continue
            if met is not None and good and \
                    abs(level.pi - good[-1].pi) > RIVAL_MARGIN * abs(good[-1].pi):
                # the single Newton iteration from the rival failed and the excursion search,
                # solved again, ended on another extremal: the rival's ladder ends there
                stop = (f"the level {key} = {R} is on another extremal, of PI {level.pi:.8g} "
                        f"against {good[-1].pi:.8g}")
                break
            why = unresolved(sol, level.pi, [(lv.sol, lv.pi) for lv in good])
            if why is not None:         # the levels no longer differ by their discretization
                stop = (f"the level {key} = {R} {why[0]}: pi_tol = {pi_tol:g} is below what "
                        f"the solver's tolerance resolves{why[1]}")
                break
            failures, prev = 0, sol
            good.append(level)
            if len(good) >= 3:
                level.estimate, factor = level_estimate(good, p)
                if level.estimate <= pi_tol:
                    if not final_searched and _final_search_due(problem, opts):
                        final_searched = True
                        found = _final_search(cls, problem, nodes, opts, R, sol, limit,
                                              start, callback)
                        if found is not None:   # the ladder starts again on the rival
                            rival, note, at = found
                            met = (len(levels), good, factor, len(restarts))
                            restarts.append((at, note))
                            level = _Level(at, rival)
                            level.pi = quadrature_pi(rival)
                            levels.append(level)
                            good, prev, R = [level], rival, 2 * at
                            continue
                    return _finish(levels, good, p, pi_tol, limit, key, factor, "",
                                   _finer(cls, problem, nodes, opts, R, level.sol), restarts)
            elif len(good) == 2:
                level.estimate = two_level_estimate(good, p)
            R = 2 * R if len(good) < 2 else next_resolution(R, level.estimate, pi_tol, p)
    if met is not None:        # the rival's ladder did not meet pi_tol: the one that met
        n, m_good, factor, n_restarts = met
        rival_levels = levels[n:]                   # the caller waited for them too
        first = rival_levels[0]                     # the rival's level
        tried = ", ".join(str(lv.resolution) for lv in rival_levels)
        sol = _finish(levels[:n], m_good, p, pi_tol, limit, key, factor, "",
                      _finer(cls, problem, nodes, opts, levels[n - 1].resolution,
                             levels[n - 1].sol), restarts[:n_restarts])
        sol.solve_time_s += sum(lv.sol.solve_time_s for lv in rival_levels)
        sol.build_time_s += sum(lv.sol.build_time_s for lv in rival_levels)
        sol.message += (f"; lowest: the excursion search at {key} = {first.resolution} found "
                        f"a certified minimum of PI {first.pi:.8g}, whose ladder did not meet "
                        f"pi_tol ({stop}; levels {key} = {tried}): returned the one that did")
        sol.info["pi_tol"]["unmet_rival"] = {
            "resolution": first.resolution, "pi": first.pi, "stop": stop,
            "levels": [lv.record() for lv in rival_levels]}
        return sol
    return _finish(levels, good, p, pi_tol, limit, key, None, stop, restarts=restarts)


#: ``globalization = "lowest"`` in a ladder: a level's own search replaces the extremal followed
#: from the previous level when its certified minimum is lower by more than this (relative)
RIVAL_MARGIN = 1e-3


def _rival_at_level(cls, problem: Problem, nodes: int, opts: Mapping, R: int,
                    followed: Solution, start, callback,
                    final: bool = False) -> tuple[Solution, str | None]:
    """``globalization = "lowest"`` at a level after the first: the searches of the chain run
    again at this level's resolution R (their descents are shared with the earlier levels, so
    only the polishes and the tests are new), from the solve's own ``start``, all but the
    excursion search (:func:`~ocp_toolbox.backends.globalization.without_excursions`); with
    ``final`` (the ladder met pi_tol on ``followed``), the excursion search alone
    (:func:`~ocp_toolbox.backends.globalization.only_excursions`). (the search's solution, the
    note of the restart where it is a certified minimum lower than ``followed`` by more than
    :data:`RIVAL_MARGIN`, one the coarser levels could not resolve, else None); the caller
    counts the times (:func:`_count_in`)."""
    from .globalization import only_excursions, without_excursions
    with only_excursions() if final else without_excursions():      # (why: their docstrings)
        rival = solve_at(cls, problem, nodes, opts, R, start, callback)
    a = quadrature_pi(followed)
    b = quadrature_pi(rival) if rival.converged else math.nan
    if not (b < a * (1.0 - RIVAL_MARGIN) and rival.minimality == "local-minimum"):
        return rival, None
    search = "the excursion search after the ladder met pi_tol" if final else \
        "this level's search"
    return rival, (f"{resolution_key(cls)} = {R}: {search} found a certified "
                   f"minimum of PI {b:.8g} below the one followed from the coarser levels "
                   f"({a:.8g}); the ladder starts again on it")


def _count_in(sol: Solution, other: Solution) -> None:
    """Add the times of ``other``, a solve the caller waited for that is no level of its own,
    to ``sol``'s."""
    sol.solve_time_s += other.solve_time_s
    sol.build_time_s += other.build_time_s


def _final_search(cls, problem: Problem, nodes: int, opts: Mapping, R: int, met: Solution,
                  limit: int, start, callback) -> tuple[Solution, str, int] | None:
    """The excursion search after the ladder met pi_tol on ``met`` at level R
    (:func:`_rival_at_level` with ``final``): at R, and on a Hermite backend where it finds
    nothing lower and the search from one of the joints' leads certified nothing, again at
    twice the resolution, up to the elements of the search's finest mesh
    (:func:`~ocp_toolbox.backends.globalization.excursion_mesh`) and max_nodes: an excursion's
    minimum can be a saddle of the coarser discretizations (ur5_arm3 at 10 s: chfe at 400
    elements, qhfe at 200, where 800 certify it: ``tests/test_excursions.py``). (the rival, the
    note of the restart, its resolution), or None; the searches that found nothing lower count
    in ``met``'s times."""
    from .globalization import excursion_mesh
    fine = excursion_mesh(problem) if getattr(cls, "caps_descent", False) else R
    while True:
        rival, note = _rival_at_level(cls, problem, nodes, opts, R, met, start, callback,
                                      final=True)
        if note is not None:
            return rival, note, R
        _count_in(met, rival)
        finer = cls.effective_resolution(2 * R, opts)
        if not _lead_unresolved(rival) or R >= fine or finer > limit:
            return None
        R = finer


def _lead_unresolved(sol: Solution) -> bool:
    """Whether the excursion search of ``sol`` (a solve within ``only_excursions``) certified
    nothing from one of the joints' leads (or nothing at all)."""
    events = (sol.info.get("globalization") or {}).get("events", [])
    compared = next((e["compared"] for e in reversed(events) if e["event"] == "lowest"), None)
    return compared is None or any(v is None for v in compared.values())


def _final_search_due(problem: Problem, opts: Mapping) -> bool:
    """Whether the ladder, where it meets pi_tol, runs lowest's excursion search at that level
    (:func:`_rival_at_level` with ``final``)."""
    from .globalization import excursion_search_due, excursions_enabled
    return opts.get("globalization") == "lowest" and excursions_enabled() and \
        excursion_search_due(problem)


def _continuation_options(cls, opts: Mapping, start: Solution) -> Mapping:
    """The options of a level that starts from the previous level's converged solution: a
    single Newton iteration (``globalization = "none"``) where the backend globalizes. That start
    lies in the basin of the extremal the first level found (certified there, or reported as no
    minimum), so the chain of :mod:`~ocp_toolbox.backends.globalization` would stop at its first
    step anyway, after a Jacobi test that only the returned level needs; the returned level's
    ``minimality`` is the full test, computed on first access (and checked against the
    previous level's, :func:`ocp_toolbox.solution.resolution_check`). A level that fails this
    way is solved again with ``opts``. The backend keeps what the start's formulation needs
    (:meth:`~ocp_toolbox.backends.base.Backend.continuation_options`)."""
    from .globalization import AUTO
    if opts.get("globalization") in AUTO:
        return cls.continuation_options({**opts, "globalization": "none"}, start)
    return opts


def _finer(cls, problem: Problem, nodes: int, opts: Mapping, R: int, sol: Solution) -> Lazy:
    """The solve at 2R from ``sol`` (detached), on first access; None if it is refused by the
    size guards or does not converge (the tie-breaker of ``ErrorEstimate.finer``)."""
    ref, opts = weakref.ref(sol), dict(opts)

    def solve():
        try:
            fine = solve_following(cls, problem, nodes, opts, 2 * R,
                                   detached(ref(), cls.continuation_info))
        except InputError:
            return None
        return fine if fine.converged else None
    return Lazy(solve)


def _finish(levels, good, p, pi_tol, limit, key, factor, stop, finer=None,
            restarts=()) -> Solution:
    """The last level's Solution with the record of all levels (module docstring); with
    ``restarts``, (resolution, note) where a level's own search found a lower certified
    minimum and the ladder started again on it (``globalization = "lowest"``), those too."""
    last = levels[-1]
    sol = last.sol
    tried = ", ".join(str(lv.resolution) + ("" if lv.sol.converged else " (failed)")
                      for lv in levels)
    record = {"pi_tol": pi_tol, "order": p, "resolution": key, "max_nodes": limit,
              "levels": [lv.record() for lv in levels]}
    sol.solve_time_s = sum(lv.sol.solve_time_s for lv in levels)
    sol.build_time_s = sum(lv.sol.build_time_s for lv in levels)
    est = good[-1].estimate if good else None
    if factor is not None:
        method = f"Richardson over the levels {key} = {tried}, order {p}"
        mine, prev = detached(sol), detached(good[-2].sol)   # the indicator: when asked
        reference = good[-2].sol                # its certificate: the minimality check's
        labels = {"resolution": f"{key} = {last.resolution}",
                  "reference_resolution": f"{key} = {good[-2].resolution}",
                  "finer": finer, "finer_resolution": f"{key} = {2 * last.resolution}"}
        sol.estimate = Lazy(lambda: ErrorEstimate(est, method, indicator(mine, prev, factor),
                                                  reference=reference, **labels))
        sol.message += (f"; pi_tol = {pi_tol:g} met at {key} = {last.resolution} (estimate "
                        f"{est:.2e}; levels {key} = {tried})")
        record["met"] = True
    else:
        record["met"] = False
        reached = f"estimate reached {est:.2e} at {key} = {good[-1].resolution}" \
            if est is not None else "no estimate reached"
        why = stop
        if sol.converged:
            sol.status = 1
            sol.estimate = None
        sol.message = (f"pi_tol = {pi_tol:g} not met: {why}; {reached} (levels {key} = "
                       f"{tried}); last level: {sol.message}")
    record["estimate"] = est
    if restarts:
        record["restarts"] = [note for _, note in restarts]
        record["restarted_at"] = [R for R, _ in restarts]
        sol.message += "; lowest: " + "; ".join(record["restarts"])
    sol.info["pi_tol"] = record
    return sol
