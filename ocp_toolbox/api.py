"""The two calls most users need: :func:`load_problem` (re-exported) and :func:`solve`."""
from __future__ import annotations

from typing import Any

import numpy as np

from . import interrupts
from .backends import backend_class, transcription
from .backends.base import Callback
from .config import by_override
from .errors import InputError
from .problem import Problem
from .solution import Solution


def resolve(problem: Problem, backend: str | None = None, nodes: int | None = None,
            **options: Any):
    """The backend class, resolution and full options that :func:`solve` would use at a
    fixed resolution (``nodes``, else the problem file's, else the backend's default)."""
    _check_arguments(problem, None)
    name = problem.solver.backend if backend is None else backend   # "" is a mistake
    cls = backend_class(name)
    opts = problem.solver.options_for(name)
    opts.update(options)
    opts = cls.resolve_options(opts, "<python>")
    nodes = _integer(nodes)
    if nodes is None:
        nodes = problem.solver.nodes_for(name) or cls.default_nodes
    _check_nodes(nodes)
    cls.check_problem(problem)
    return cls, int(nodes), opts


def transcribe(problem: Problem, backend: str | None = None, nodes: int | None = None,
               **options: Any):
    """The backend object that :func:`solve` would use: the cached transcription of the
    problem's structure (built on first use). Its :meth:`~Backend.solve` takes the per-solve
    options; benchmarks and tests use it to drive a backend's workspace directly."""
    cls, nodes, opts = resolve(problem, backend, nodes, **options)
    return transcription(cls, problem, nodes, opts)


def solve(problem: Problem, backend: str | None = None, nodes: int | None = None,
          start: Solution | str | None = None, callback: Callback | None = None,
          pi_tol: float | None = None, max_nodes: int | None = None,
          **options: Any) -> Solution:
    """Solve ``problem`` with one backend and return its :class:`~ocp_toolbox.solution.Solution`.

    Parameters
    ----------
    problem : Problem
        From :func:`ocp_toolbox.load_problem` or built in code.
    backend : str, optional
        A name in ``ocp_toolbox.backends.BACKENDS``; default: the problem file's
        ``solver.backend``.
    nodes : int, optional
        A fixed resolution (what it counts depends on the backend; see ``ocp-toolbox
        backends``). For indirect shooting it sets the output grid only; its accuracy is set
        by the option ``steps``.
    start : Solution or str, optional
        A solution (of any backend, any T) to start from, time-rescaled to this T; or the name
        of one of the backend's own starts.
    callback : callable, optional
        Called with a dict after every iteration (verbose output, logging).
    pi_tol : float, optional
        The relative PI error to meet, 1e-12 <= pi_tol <= 0.1: the backend refines its
        resolution until its estimate is below it (:mod:`ocp_toolbox.backends.accuracy`).
        Giving it and ``nodes`` (indirect shooting: ``steps``) is refused.
    max_nodes : int, optional
        The largest resolution a pi_tol solve tries (default: the problem file's
        ``[solver] max_nodes``, else the backend's ``max_resolution``); beyond it the solve
        ends in status 1. For a backend with an option of that name (scipy-bvp: solve_bvp's
        mesh cap) it is that option.
    **options
        Backend options, overriding the problem file's.

    Resolution: the call's ``nodes`` (``steps``) or ``pi_tol``, else the problem file's
    (``[solver.<backend>]`` before ``[solver]``), else ``pi_tol = 1e-6``. A solution at a
    fixed resolution has its error estimate too, computed on first access
    (``solution.pi_error_estimate``).

    The call never raises because a backend did not converge: check ``solution.converged``,
    ``status`` and ``message``. Bad input raises :class:`~ocp_toolbox.errors.InputError`.
    """
    with interrupts.guard():       # the build too: a Ctrl-C that CasADi caught ends the call
        try:
            return _solve(problem, backend, _integer(nodes), start, callback, pi_tol,
                          _integer(max_nodes), options)
        except InputError as exc:
            raise _attributed(exc, problem, nodes, start, options) from None


def _attributed(exc: InputError, problem, nodes, start, options) -> InputError:
    """``exc`` named by what gave the value it refuses when that is not the problem file itself
    (the size guards and the option checks name the problem's file): the call's argument, or
    an override of loading (``--set``; a solver key may be set at the top of ``[solver]`` or in
    the backend's own table)."""
    if not isinstance(problem, Problem) or exc.source != problem.source or not exc.key:
        return exc
    given = {f"solver.{k}" for k in options}
    given |= {key for key, arg in (("solver.nodes", nodes), ("start", start)) if arg is not None}
    if exc.key in given:
        return type(exc)(exc.detail, "<python>", exc.key)
    return by_override(exc, problem.overridden)


def _check_arguments(problem, callback) -> None:
    if not isinstance(problem, Problem):
        hint = " (a path: load it with ot.load_problem first)" \
            if isinstance(problem, (str, bytes)) or hasattr(problem, "__fspath__") else ""
        raise InputError(f"expected a Problem{hint}, got {type(problem).__name__} {problem!r}",
                         "<python>", "problem")
    if callback is not None and not callable(callback):
        raise InputError(f"expected a callable taking one dict per iteration, or None; got "
                         f"{type(callback).__name__} {callback!r}", "<python>", "callback")


def _solve(problem, backend, nodes, start, callback, pi_tol, max_nodes, options) -> Solution:
    from .backends import accuracy
    _check_arguments(problem, callback)
    name = problem.solver.backend if backend is None else backend   # "" is a mistake
    cls = backend_class(name)
    if max_nodes is not None and "max_nodes" in cls.option_map():
        # the backend's own option of that name (scipy-bvp: solve_bvp's mesh cap)
        options, max_nodes = {**options, "max_nodes": max_nodes}, None
    given = problem.solver.options_for(name)
    given.update(options)
    opts = cls.resolve_options(given, "<python>")
    plan = accuracy.plan(cls, problem, name, nodes, pi_tol, max_nodes, options, opts)
    if plan.nodes is not None:
        _check_nodes(plan.nodes)
    cls.check_problem(problem)
    if plan.pi_tol is not None:
        return accuracy.solve_to_tolerance(cls, problem, plan.nodes, opts, plan.pi_tol,
                                           plan.max_nodes, start, callback)
    sol = transcription(cls, problem, plan.nodes, opts).solve_with(problem, opts, start,
                                                                   callback)
    accuracy.attach_estimate(cls, problem, plan.nodes, opts, sol)
    return sol


def _check_nodes(nodes) -> None:
    if isinstance(nodes, bool) or not isinstance(nodes, (int, np.integer)) or nodes < 1:
        raise InputError(f"expected an integer >= 1, got {nodes!r}", "<python>", "solver.nodes")


def _integer(nodes):
    """A NumPy integer as a Python int (as every integer option takes it); anything else as
    given, for the checks to judge."""
    return int(nodes) if isinstance(nodes, np.integer) else nodes
