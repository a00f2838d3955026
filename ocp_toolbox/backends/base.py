"""The small interface every backend implements, and the options it declares.

A backend is a *method* object in rockit's sense: it transcribes a problem and solves it, and
knows nothing about the study that calls it. To add one, subclass :class:`Backend`, declare its
:class:`Option` s, implement :meth:`Backend.build` and :meth:`Backend.solve`, and add one line to
``ocp_toolbox.backends.BACKENDS``.

Transcriptions are cached per *structure* (:meth:`Backend.structure_key`: the model, the
resolution and the options that shape the discretization), so a sweep over T or boundary values
builds its CasADi functions once; ``Solution.build_time_s`` is 0 when a transcription was reused.
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ..errors import ConfigError, InputError
from ..problem import Problem
from ..solution import Solution
from ..validate import as_bool, as_float, as_int, as_str


@dataclass(frozen=True)
class Option:
    """A documented backend option with its default and its check."""

    name: str
    default: Any
    doc: str
    kind: type = float
    choices: tuple | None = None
    minimum: float | None = None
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
            raise ConfigError(f"expected a number >= {self.minimum}, got {value}", source, key)
        return value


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

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    options: ClassVar[tuple[Option, ...]] = ()
    default_nodes: ClassVar[int] = 50
    nodes_meaning: ClassVar[str] = "mesh intervals"
    supports_bounds: ClassVar[bool] = False
    supports_ivp: ClassVar[bool] = False

    def __init__(self, problem: Problem, nodes: int, options: Mapping[str, Any]):
        self.nodes = int(nodes)
        self.opts = dict(options)
        self.model = problem.model
        self.is_ivp = problem.is_ivp
        self.has_bounds = problem.torque_max is not None
        start = time.perf_counter()
        self.build(problem)
        self.build_time_s = time.perf_counter() - start
        self._solves = 0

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
                                  f"{expected}", source, f"{section}.{key}")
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
    def run(self, problem: Problem, start: Solution | str | None,
            callback: Callback | None) -> Solution:
        """Solve ``problem`` (same structure as built); never raise on non-convergence."""

    def solve(self, problem: Problem, start: Solution | str | None = None,
              callback: Callback | None = None) -> Solution:
        sol = self.run(problem, start, callback)
        sol.build_time_s = self.build_time_s if self._solves == 0 else 0.0
        sol.info.setdefault("reused_transcription", self._solves > 0)
        self._solves += 1
        return sol


_TRANSCRIPTIONS: "OrderedDict[tuple, Backend]" = OrderedDict()
_MAX_CACHED = 64


def transcription(cls: type[Backend], problem: Problem, nodes: int,
                  options: Mapping[str, Any]) -> Backend:
    """The cached transcription of ``problem``'s structure, built on first use."""
    key = cls.structure_key(problem, nodes, options)
    tr = _TRANSCRIPTIONS.get(key)
    if tr is None:
        tr = cls(problem, nodes, options)
        _TRANSCRIPTIONS[key] = tr
        if len(_TRANSCRIPTIONS) > _MAX_CACHED:
            _TRANSCRIPTIONS.popitem(last=False)
    else:
        _TRANSCRIPTIONS.move_to_end(key)
        tr.opts = dict(options)
    return tr


def clear_cache() -> None:
    """Forget every cached transcription (benchmarks use it to time cold builds)."""
    _TRANSCRIPTIONS.clear()
