"""The two calls most users need: :func:`load_problem` (re-exported) and :func:`solve`."""
from __future__ import annotations

from typing import Any

from .backends import backend_class, transcription
from .backends.base import Callback
from .errors import InputError
from .problem import Problem
from .solution import Solution


def resolve(problem: Problem, backend: str | None = None, nodes: int | None = None,
            **options: Any):
    """The backend class, resolution and full options that :func:`solve` would use."""
    name = problem.solver.backend if backend is None else backend   # "" is a mistake
    cls = backend_class(name)
    opts = problem.solver.options_for(name)
    opts.update(options)
    opts = cls.resolve_options(opts, "<python>")
    if nodes is None:
        nodes = problem.solver.nodes_for(name) or cls.default_nodes
    if isinstance(nodes, bool) or not isinstance(nodes, int) or nodes < 1:
        raise InputError(f"expected an integer >= 1, got {nodes!r}", "<python>", "solver.nodes")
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
        The resolution (what it counts depends on the backend; see ``ocp-toolbox backends``).
        Default: the problem file's, else the backend's default.
    start : Solution or str, optional
        A solution (of any backend, any T) to start from, time-rescaled to this T; or the name
        of one of the backend's own starts.
    callback : callable, optional
        Called with a dict after every iteration (verbose output, logging).
    **options
        Backend options, overriding the problem file's.

    The call never raises because a backend did not converge: check ``solution.converged``,
    ``status`` and ``message``. Bad input raises :class:`~ocp_toolbox.errors.InputError`.
    """
    cls, nodes, opts = resolve(problem, backend, nodes, **options)
    return transcription(cls, problem, nodes, opts).solve_with(problem, opts, start, callback)
