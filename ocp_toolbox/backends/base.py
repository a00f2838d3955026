"""The small interface every backend implements, and the options it declares.

A backend is a *method* object in rockit's sense: it transcribes a problem and solves it, and
knows nothing about the study that calls it. To add one, subclass :class:`Backend`, declare its
:class:`Option` s, implement :meth:`Backend.build` and :meth:`Backend.solve`, and add one line to
``ocp_toolbox.backends.BACKENDS``.

Transcriptions are cached per *structure* (:meth:`Backend.structure_key`: the model, the
resolution and the options that shape the discretization), so a sweep over T or boundary values
builds its CasADi functions once; ``Solution.build_time_s`` is 0 when a transcription was reused.

A transcription is immutable once built (Crocoddyl's model/data split): the options of one solve
(tolerances, damping, start, ...) are passed to :meth:`Backend.solve`, and every buffer a solve
writes lives in a per-solve workspace, so one cached transcription serves any number of
concurrent solves (threads) with results bit-identical to serial ones.

The converged invariant: a backend's status 0 stands only if the boundary conditions hold to
:data:`BOUNDARY_TOL` and the backend's own residual check (:meth:`Backend.residual_check`)
passes; otherwise the status becomes 5 with the reason (a wrong "converged" is the worst
result a solver can give).
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import threading
from types import MappingProxyType

from .. import guards, interrupts
from ..cache import cache
from ..errors import ConfigError, InputError
from ..problem import Problem
from ..solution import Solution
from ..environment import check_environment
from ..validate import as_bool, as_float, as_int, as_str

#: a converged solution meets every boundary value to this (rad, rad/s)
BOUNDARY_TOL = 1e-8


@dataclass(frozen=True)
class Option:
    """A documented backend option with its default and its check."""

    name: str
    default: Any
    doc: str
    kind: type = float
    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    positive: bool = False
    #: part of the transcription's structure (a change rebuilds the CasADi functions)
    structural: bool = False

    def validate(self, value: Any, source: str, key: str) -> Any:
        if self.kind is float:
            value = as_float(value, source, key, positive=self.positive)
        elif self.kind is int:
            value = as_int(value, source, key, minimum=self.minimum)
        elif self.kind is bool:
            value = as_bool(value, source, key)
        elif self.kind is str:
            value = as_str(value, source, key, choices=self.choices)
        if self.minimum is not None and self.kind is float and value < self.minimum:
            raise ConfigError(f"expected a number >= {self.minimum:g}, got {value:g}", source, key)
        if self.maximum is not None and self.kind in (int, float) and value > self.maximum:
            raise ConfigError(f"expected a number <= {self.maximum:g}, got {value:g}"
                              + (f" ({self.doc})" if self.kind is float else ""), source, key)
        return value

    def signature(self) -> str:
        """``name : kind, default value[, range]`` (the first line of its documentation)."""
        if self.choices:
            kind = "{" + ", ".join(map(repr, self.choices)) + "}"
        else:
            kind = self.kind.__name__
        lo = "0 < " if self.positive else (f"{self.minimum:g} <= " if self.minimum is not None
                                           else "")
        hi = f" <= {self.maximum:g}" if self.maximum is not None else ""
        extra = f", {lo}{self.name}{hi}" if (lo or hi) else ""
        structural = ", structural" if self.structural else ""
        return f"{self.name} : {kind}, default {self.default!r}{extra}{structural}"

    def describe(self) -> str:
        """The option's line in ``ocp-toolbox backends``."""
        return f"{self.signature()}: {self.doc}"


def _elsewhere(key: str, backend: str, section: str, source: str) -> str:
    """A hint when ``key`` is an option of other backends (in a file: where their options go)."""
    if section != "solver":
        return ""
    from . import BACKENDS
    owners = [name for name, cls in BACKENDS.items()
              if name != backend and any(o.name == key for o in cls.options)]
    if not owners:
        return ""
    where = "" if source == "<python>" else (
        f": the options of a backend other than solver.backend go in its own table, e.g. "
        f"solver.{owners[0]}.{key}")
    return f" ({key!r} is an option of {', '.join(map(repr, owners))}{where})"


def jit_option(what: str) -> Option:
    """The ``jit`` option of a backend whose ``what`` (point functions, right-hand sides) the
    background compiler of :mod:`ocp_toolbox.codegen` provides."""
    return Option("jit", "auto", f"'auto': compile the {what} to C (cached on disk; falls back "
                  "to CasADi's interpreter without a compiler); 'off': interpret", str,
                  choices=("auto", "off"), structural=True)


def options_section(options: tuple[Option, ...], indent: str = "    ") -> str:
    """The numpydoc-style list of ``options``, generated from their declarations (written once:
    the docstrings and ``ocp-toolbox backends`` show the same text). A *structural* option shapes
    the transcription: a change builds (and caches) another one."""
    import textwrap
    lines = []
    for o in options:
        lines.append(indent + o.signature())
        lines += textwrap.wrap(o.doc[:1].upper() + o.doc[1:] + ".", width=92,
                               initial_indent=indent * 2, subsequent_indent=indent * 2)
    return "\n".join(lines)


def document_options(doc: str | None, *classes: type["Backend"]) -> str | None:
    """A module docstring with its ``{options}`` placeholder replaced by the generated option
    list of ``classes`` (options they share are listed once)."""
    if doc is None or "{options}" not in doc:
        return doc
    seen, options = set(), []
    for cls in classes:
        for o in cls.options:
            if o.name not in seen:
                seen.add(o.name)
                options.append(o)
    text = options_section(tuple(options)).lstrip()
    only = [f"``{o.name}`` ({cls.name} only)" for cls in classes for o in cls.options
            if len(classes) > 1 and not all(o in c.options for c in classes)]
    if only:
        text += "\n\n    Not shared: " + ", ".join(dict.fromkeys(only)) + "."
    return doc.replace("{options}", text, 1)


Callback = Callable[[dict], None]


class Backend(ABC):
    """Base class of backends.

    Class attributes
    ----------------
    name : str
        Registry name (``"chfe"``, ``"collocation"``, ...).
    summary : str
        One line for ``ocp-toolbox backends`` and the README.
    options : tuple of Option
    default_nodes : int
        Resolution used when neither the call nor the problem file gives ``nodes``.
    nodes_meaning : str
        What ``nodes`` counts for this backend.
    supports_bounds : bool
        Whether ``[constraints] torque_max`` is honoured (otherwise it is refused).
    supports_ivp : bool
        Whether initial-value problems (no qT, vT) are accepted.
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.options and cls.__doc__ and "\nOptions\n" not in cls.__doc__:
            cls.__doc__ = (cls.__doc__.rstrip() + "\n\n    Options\n    -------\n"
                           + options_section(cls.options, "    "))

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    options: ClassVar[tuple[Option, ...]] = ()
    default_nodes: ClassVar[int] = 50
    nodes_meaning: ClassVar[str] = "mesh intervals"
    supports_bounds: ClassVar[bool] = False
    supports_ivp: ClassVar[bool] = False
    #: the order p of the PI's error in the resolution, ~ R^-p (None: unknown; see
    #: :mod:`~ocp_toolbox.backends.accuracy`, which estimates the error and meets pi_tol)
    pi_order: ClassVar[int | None] = None
    #: the option that sets the accuracy (None: ``nodes``)
    resolution_option: ClassVar[str | None] = None
    #: the first resolution of a pi_tol solve: max(first, ceil(per_second * T))
    pi_tol_start: ClassVar[tuple[int, float]] = (4, 4.0)
    #: the default of ``max_nodes``, the largest resolution a pi_tol solve tries
    max_resolution: ClassVar[int] = 2000

    def __init__(self, problem: Problem, nodes: int, options: Mapping[str, Any]):
        self.nodes = int(nodes)
        #: the structural options this transcription was built for (read-only)
        self.structure = MappingProxyType({o.name: options.get(o.name, o.default)
                                           for o in self.options if o.structural})
        self.defaults = MappingProxyType({o.name: o.default for o in self.options})
        self.model = problem.model
        self.is_ivp = problem.is_ivp
        self.has_bounds = problem.torque_max is not None
        start = time.perf_counter()
        self.build(problem)
        self.build_time_s = time.perf_counter() - start
        self._first_solve = threading.Lock()
        self._solved_once = False

    # -- options ------------------------------------------------------------------------------
    @classmethod
    def option_map(cls) -> dict[str, Option]:
        return {o.name: o for o in cls.options}

    @classmethod
    def validate_options(cls, table: Mapping[str, Any], source: str = "<python>",
                         section: str = "solver") -> dict[str, Any]:
        """Check the given options (unknown names and bad values raise); no defaults added."""
        spec = cls.option_map()
        out = {}
        for key, value in table.items():
            if key not in spec:
                expected = ", ".join(sorted(spec)) or "(none)"
                raise ConfigError(f"unknown option for backend {cls.name!r}; expected one of: "
                                  f"{expected}{_elsewhere(key, cls.name, section, source)}",
                                  source, f"{section}.{key}")
            out[key] = spec[key].validate(value, source, f"{section}.{key}")
        return out

    @classmethod
    def resolve_options(cls, given: Mapping[str, Any], source: str = "<python>") -> dict:
        """Validated options with every default filled in."""
        opts = {o.name: o.default for o in cls.options}
        opts.update(cls.validate_options(given, source))
        return opts

    @classmethod
    def structure_key(cls, problem: Problem, nodes: int, options: Mapping[str, Any]) -> tuple:
        structural = tuple((o.name, options[o.name]) for o in cls.options if o.structural)
        return (cls.name, problem.model.key, int(nodes), problem.is_ivp,
                problem.torque_max is not None) + structural

    #: per-solve options that :meth:`estimate` reads besides the structural ones (a refusal
    #: names them; a backend with any is checked at every solve, not only when built)
    size_options: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def estimate(cls, problem: Problem, nodes: int, options: Mapping[str, Any]) -> tuple[float, float]:
        """(memory in bytes, seconds) that a build and a solve at this size need, roughly;
        :func:`check_size` refuses absurd sizes with it before anything is built. The default
        counts nothing; every backend overrides it."""
        return 0.0, 0.0

    @classmethod
    def check_size(cls, problem: Problem, nodes: int, options: Mapping[str, Any]) -> None:
        """Refuse, before anything is built, a size whose estimate exceeds the guards' limits;
        the message names ``nodes`` and every structural option set away from its default."""
        memory, seconds = cls.estimate(problem, nodes, options)
        sizes = [f"nodes = {nodes}"] + [f"{o.name} = {options[o.name]}" for o in cls.options
                                         if (o.structural or o.name in cls.size_options)
                                         and o.name in options
                                         and options[o.name] != o.default
                                         and o.kind in (int, float)]
        key = "solver.nodes" if len(sizes) == 1 else f"solver.{sizes[-1].split(' =')[0]}"
        guards.check_size(f"backend {cls.name!r} with {', '.join(sizes)}", memory=memory,
                          seconds=seconds, source=problem.source, key=key)

    @classmethod
    def order_of_pi(cls, options: Mapping[str, Any]) -> int | None:
        """The order p of the PI's error with these (full) options; None: no estimate."""
        return cls.pi_order

    @classmethod
    def effective_resolution(cls, resolution: int, options: Mapping[str, Any]) -> int:
        """The resolution a solve at ``resolution`` (nodes, or the resolution option) really
        has with these options: the Richardson estimate and the pi_tol levels compare these,
        so that two requests the backend rounds to the same one are not taken for two."""
        return int(resolution)

    @classmethod
    def no_estimate_reason(cls) -> str:
        return "its PI error has no known order in a resolution"

    #: the entries of a solution's ``info`` that :meth:`continuation_options` reads (a start
    #: detached from its solution keeps them)
    continuation_info: tuple[str, ...] = ()

    @classmethod
    def continuation_options(cls, options: Mapping[str, Any], start) -> Mapping[str, Any]:
        """The (full) options of a single Newton iteration that continues from ``start``, a
        converged solution of a neighbouring problem or resolution, on its extremal (a pi_tol
        level from the previous one): ``options`` themselves unless the backend's formulation
        of the start must be kept (indirect shooting's segments)."""
        return options

    @classmethod
    def check_problem(cls, problem: Problem) -> None:
        """Refuse problems this backend cannot treat, with a clear error."""
        if problem.torque_max is not None and not cls.supports_bounds:
            raise InputError(f"backend {cls.name!r} solves the optimality conditions (10), which "
                             "do not support torque bounds; use a direct backend (collocation, "
                             "direct-shooting) or remove [constraints] torque_max",
                             problem.source, "constraints.torque_max")
        if problem.is_ivp and not cls.supports_ivp:
            raise InputError(f"backend {cls.name!r} needs a two-point problem: give "
                             "boundary.qT and boundary.vT", problem.source, "boundary")

    # -- work ---------------------------------------------------------------------------------
    @abstractmethod
    def build(self, problem: Problem) -> None:
        """Build the transcription (CasADi functions, sparsity) for this structure."""

    @abstractmethod
    def run(self, problem: Problem, opts: Mapping[str, Any], start: Solution | str | None,
            callback: Callback | None) -> Solution:
        """Solve ``problem`` (same structure as built) with the full options ``opts``; never
        raise on non-convergence, never write to ``self``."""

    def residual_check(self, sol: Solution, opts: Mapping[str, Any]) -> str | None:
        """Why a status-0 run of this backend does not meet its stated tolerance, or None."""
        return None

    def solve(self, problem: Problem, start: Solution | str | None = None,
              callback: Callback | None = None, **options: Any) -> Solution:
        """Solve with this transcription; ``options`` override the backend's defaults (they
        must not change its structure)."""
        opts = dict(self.defaults)
        opts.update(self.validate_options(options) if options else {})
        return self.solve_with(problem, opts, start, callback)

    def solve_with(self, problem: Problem, opts: Mapping[str, Any],
                   start: Solution | str | None = None,
                   callback: Callback | None = None) -> Solution:
        """:meth:`solve` with the full, validated options ``opts`` (as :func:`api.resolve`
        gives them)."""
        for name, value in self.structure.items():
            if opts[name] != value:
                raise InputError(f"option {name} = {opts[name]!r} changes the structure this "
                                 f"transcription was built for ({value!r})", problem.source,
                                 f"solver.{name}")
        with interrupts.guard():       # a Ctrl-C that CasADi caught ends the call all the same
            sol = self.run(problem, opts, start, callback)
        with self._first_solve:
            first, self._solved_once = not self._solved_once, True
        sol.build_time_s = self.build_time_s if first else 0.0
        sol.info.setdefault("reused_transcription", not first)
        return self.enforce_invariant(sol, opts)

    def enforce_invariant(self, sol: Solution, opts) -> Solution:
        """Status 0 stands only if the boundary values hold to BOUNDARY_TOL and the backend's
        residual check passes; otherwise status 5 with the reason (idempotent)."""
        if sol.status == 0 and not sol.info.get("invariant_checked"):
            why = self._invariant(sol, opts)
            if why is not None:
                sol.status = 5
                sol.message = f"not converged: {why} (the backend's test said: {sol.message})"
            sol.info["invariant_checked"] = True
        return sol

    def _invariant(self, sol: Solution, opts) -> str | None:
        err = sol.metrics.get("boundary_error")
        if err is None or not err <= BOUNDARY_TOL:
            return (f"the boundary conditions are violated by {err:.3e} > {BOUNDARY_TOL:g}"
                    if err is not None else "the boundary error could not be evaluated")
        return self.residual_check(sol, opts)


_TRANSCRIPTIONS = cache("transcriptions", maxsize=64)


def transcription(cls: type[Backend], problem: Problem, nodes: int,
                  options: Mapping[str, Any]) -> Backend:
    """The cached transcription of ``problem``'s structure, built on first use (after the size
    guard); keyed by content (the model's key, the resolution, the structural options)."""
    key = cls.structure_key(problem, nodes, options)
    per_solve = bool(cls.size_options)  # sizes of per-solve options: checked at every call
    if per_solve:
        cls.check_size(problem, nodes, options)

    def build():
        check_environment()    # a bad OCP_TOOLBOX_* value: refused here, not in the JIT thread
        if not per_solve:
            cls.check_size(problem, nodes, options)
        return cls(problem, nodes, options)
    return _TRANSCRIPTIONS.get(key, build)


def clear_cache() -> None:
    """Forget every cached transcription (benchmarks use it to time cold builds)."""
    _TRANSCRIPTIONS.clear()
