"""Study files (TOML) -> a validated :class:`StudySpec` and its list of :class:`Case` s.

A study file names problems, backends, sweeps and start strategies::

    name = "pi_vs_T"                 # default: the file's stem; results go to <out>/<name>/
    description = "Fig. 4"
    kind = "sweep"                   # the analysis: a name in ocp_toolbox.studies.kinds.KINDS
    backends = "all"                 # every registered backend, or a list of names
    starts = ["cold", "continuation", "warm:collocation"]
    backend_starts = { chfe = ["cold"] }   # a backend that runs only some of the starts
    extremal_rtol = 1e-3             # "non-min" when PI > (1 + rtol) x the best PI at that point
    stop_after_failures = { default = 0, indirect-shooting = 2 }   # or one integer; 0 = never
    samples = 0                      # > 0: keep q, q', u of converged cases on that many points

    [options.chfe]                   # backend options (validated by the backend)
    damping = "none"
    [options.indirect-shooting]      # an integer option may grow with T, as a nodes rule does:
    steps = { per_second = 100, min = 1000 }    # max(min, ceil(per_second · T)), at most max

    [continuation]                   # defaults for every [[problem]] (see below)
    max_step = 0.25                  # s; default: straight to the next T of the sweep
    min_step = 0.01                  # s; halve a failed step down to this (default: no halving)
    indirect-shooting = { min_step = 0.5 }      # per-backend step control

    [reference]                      # kind = "convergence": the "most converged" solution
    backend = "qhfe"
    nodes = 400

    [[problem]]
    file = "problems/two_link.toml"  # relative to the study file
    label = "two_link"               # default: the problem's name
    T = { start = 1, stop = 12, step = 1 }      # or a number, or a list of numbers and ranges
    qT = [[0.8, 1.0], [1.1, 1.2]]    # optional sweep of q(T)
    nodes = { per_second = 40, min = 60 }       # or an integer, or a list of integers (a sweep)
    # pi_tol = [1e-6, 1e-8]          # instead of nodes: each backend meets the PI tolerance
    #   (with neither: each backend's nodes of the problem file, else its default nodes; a
    #   study is a grid of fixed resolutions unless it asks for pi_tol, unlike ocp-toolbox
    #   solve, which takes the file's pi_tol or pi_tol = 1e-6)
    backend_nodes = { collocation = 100 }       # per-backend nodes, same forms
    overrides = { "robot.viscous_friction" = [0.1, 0.1] }   # dotted keys, as --set
    continuation = { max_step = 0.1 }

    [analysis]                       # kind-specific settings (see ocp_toolbox.studies.kinds)
    [paper]                          # the paper's numbers that the analysis prints beside ours

Start strategies
    ``cold``
        The backend's own default start (for the Hermite backends the paper's linearized
        system).
    ``continuation``
        Each T of the sweep starts from the converged solution at the previous T of the same
        backend, nodes rule and q(T), time-rescaled (``Solution.rescaled_jet``): a chain, run in
        order in one worker. The first T of a chain starts cold. A step that fails is halved
        (down to ``min_step``) and the intermediate horizons are solved on the way; if it still
        fails, the chain stops there and its later T's are recorded as ``skipped``.
    ``warm:BACKEND``
        From BACKEND's cold solution at the same T and q(T) (e.g. HFE polishing a collocation
        solution). The source case is added to the study if it is not already in it; BACKEND
        itself gets no ``warm:BACKEND`` cases (they would repeat its cold ones).

``stop_after_failures = K`` (> 0) runs the cold and warm cases of each series (problem, q(T),
backend, nodes, start) in sweep order, in one task, and records the rest of the series as
``skipped`` after K consecutive failures: a search policy for expensive failing backends. 0
(default) runs every case independently.

A backend name must be registered in ``ocp_toolbox.backends.BACKENDS`` or be a known optional
backend whose extra is not installed (:func:`ocp_toolbox.studies.fields.optional_backends`):
the cases of the latter are recorded with status ``unavailable``, with the ``pip install`` that
brings it, and are computed on the next run once it is installed. Any other name is an error.

The closed-loop kinds (``experiments``, ``disturbance``, ``friction_model``) have their own
top-level keys (one problem file, ``[[experiment]]`` tables, ``[plant]``, ``[controller]``):
see :mod:`ocp_toolbox.studies.kinds.tracking`. The kind decides the format
(:attr:`~ocp_toolbox.studies.kinds.base.StudyKind.file_format`); this module reads both.

Every error is a :class:`~ocp_toolbox.errors.ConfigError` naming the study file (or the problem
file) and the key.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError, InputError
from ..validate import as_float, as_int, as_str, as_vector, check_keys, require_table
from . import fields, problems
from .fields import NAME_RE, Continuation, NodesRule

_TOP_KEYS = ("name", "description", "kind", "backends", "starts", "backend_starts", "options",
             "extremal_rtol",
             "samples", "continuation", "stop_after_failures", "reference", "analysis", "paper",
             "problem")
_PROBLEM_KEYS = ("file", "label", "T", "qT", "nodes", "backend_nodes", "overrides",
                 "continuation", "pi_tol")


@dataclass(frozen=True)
class ProblemEntry:
    """One ``[[problem]]`` table."""

    index: int
    label: str
    file: Path
    name: str                      # the problem's own name
    problem_hash: str              # of the file's bytes and the overrides
    overrides: dict
    T: tuple[float, ...]
    qT: tuple[tuple[float, ...] | None, ...]
    nodes: Any                     # NodesRule | tuple[int, ...] | None (backend default)
    backend_nodes: dict
    continuation: Continuation
    is_ivp: bool
    pi_tol: tuple[float, ...] | None = None   # a sweep of PI tolerances instead of nodes


@dataclass(frozen=True)
class Case:
    """One solve of the study (and what its kind measures on it). Only plain data, so that it
    pickles to any worker."""

    case_id: str
    order: int
    group: str
    problem: str
    problem_file: str
    overrides: str                 # JSON of the dotted-key overrides ("" for none)
    backend: str
    T: float
    qT: tuple[float, ...] | None
    nodes: int | None
    nodes_rule: tuple | None       # (per_second, min, max) for continuation sub-steps
    start: str
    options: str                   # JSON of the backend options
    role: str = "case"             # "case" | "reference" | "warm-source"
    after: str | None = None       # continuation: the previous case of the chain
    warm_from: str | None = None   # warm:BACKEND: the source case
    reference: str | None = None   # convergence: the reference case
    chain: str | None = None
    max_step: float | None = None
    min_step: float | None = None
    stop_after: int = 0
    sort: tuple = ()               # display order (problem, q(T), backend, start, nodes, T)
    static_status: str | None = None      # "unavailable" / "unsupported": not run
    static_message: str = ""
    extra: str = ""                # JSON of a kind's own parameters of the case (tracking)
    pi_tol: float | None = None    # the PI tolerance the backend meets (nodes is then None)

    @property
    def deps(self) -> tuple[str, ...]:
        return tuple(d for d in (self.after, self.warm_from, self.reference) if d)

    def nodes_at(self, T: float) -> int | None:
        if self.nodes_rule is None:
            return self.nodes
        return NodesRule(None, *self.nodes_rule)(T)




@dataclass
class StudySpec:
    """A parsed study file; :meth:`cases` expands it (by its kind)."""

    name: str
    source: Path
    kind: str = "sweep"
    description: str = ""
    backends: tuple[str, ...] = ()
    starts: tuple[str, ...] = ("cold",)
    #: per backend, the subset of ``starts`` it runs (default: all of them)
    backend_starts: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    #: per backend, options that grow with T: {name: NodesRule} ({per_second, min, max})
    option_rules: dict = field(default_factory=dict)
    extremal_rtol: float = 1e-3
    samples: int = 0
    stop_after: dict = field(default_factory=dict)
    continuation: Continuation = Continuation()
    reference: tuple[str, int] | None = None
    analysis: dict = field(default_factory=dict)
    paper: dict = field(default_factory=dict)
    problems: tuple[ProblemEntry, ...] = ()
    #: known backends of the study that are not installed (their cases are ``unavailable``)
    unregistered: tuple[str, ...] = ()
    #: the results directory the file names (``out``, tracking kinds), else None
    out: Path | None = None
    #: the kind's class (:data:`ocp_toolbox.studies.kinds.KINDS`), set by the loader
    kind_class: Any = field(default=None, repr=False, compare=False)
    run_info: dict = field(default_factory=dict, repr=False)   # set by the runner
    _cases: list | None = field(default=None, repr=False)

    def _options_of(self, backend: str) -> dict:
        """The options and rules of ``backend``: a label such as ``NAME@variant`` inherits
        NAME's, and its own win."""
        from .fields import base_backend
        merged: dict = {}
        for b in ((base_backend(backend), backend) if "@" in backend else (backend,)):
            merged.update(self.options.get(b, {}))
            merged.update(self.option_rules.get(b, {}))
        return merged

    def options_at(self, backend: str, T: float) -> dict:
        """The options of ``backend`` at horizon ``T``, every rule evaluated there (a
        continuation sub-step between two T of the sweep uses its case's values)."""
        return {k: v(T) if isinstance(v, NodesRule) else v
                for k, v in self._options_of(backend).items()}

    def rules_of(self, backend: str) -> dict:
        """The options of ``backend`` that grow with T, {name: NodesRule}."""
        return {k: v for k, v in self._options_of(backend).items() if isinstance(v, NodesRule)}

    def cases(self) -> list[Case]:
        if self._cases is None:
            self._cases = self.kind_class.expand(self)
        return self._cases


# -- the common format of the solve kinds ---------------------------------------------------
def solve_study(data: Mapping, path: Path, name: str, kind) -> StudySpec:
    """Parse the common format of the solve kinds (module docstring); ``kind``: its class,
    whose ``validate`` then checks the kind's own tables."""
    from ..backends import BACKENDS
    src = str(path)
    check_keys(data, _TOP_KEYS, src, "")
    description = as_str(data.get("description", ""), src, "description")
    backends = fields.backends(data.get("backends", "all"), src)
    starts = fields.starts(data.get("starts", ["cold"]), src)
    backend_starts = {}
    for bname, value in require_table(data.get("backend_starts", {}), src,
                                      "backend_starts").items():
        if bname not in backends:
            raise ConfigError(f"not one of the study's backends ({', '.join(backends)})", src,
                              f"backend_starts.{bname}")
        chosen = fields.starts(value, src)
        extra = [s for s in chosen if s not in starts]
        if extra:
            raise ConfigError(f"{extra[0]!r} is not one of the study's starts "
                              f"({', '.join(starts)})", src, f"backend_starts.{bname}")
        backend_starts[bname] = tuple(chosen)
    unregistered = sorted({b for b in backends if fields.base_backend(b) not in BACKENDS}
                          | {s[5:] for s in starts if s.startswith("warm:")
                             and s[5:] not in BACKENDS})
    options, option_rules = {}, {}
    for bname, table in require_table(data.get("options", {}), src, "options").items():
        fields.check_backend(bname, src, f"options.{bname}")
        table = dict(require_table(table, src, f"options.{bname}"))
        rules = {k: fields.nodes(v, src, f"options.{bname}.{k}")          # a NodesRule
                 for k, v in table.items() if isinstance(v, Mapping)}
        for k in rules:
            del table[k]
        if rules:
            option_rules[bname] = rules
        backend = BACKENDS.get(fields.base_backend(bname))
        if backend is not None:                              # else checked once it is installed
            for k, rule in rules.items():      # the option must take the rule's integers
                for n in {rule.min, rule.max} - {None}:
                    backend.validate_options({k: n}, src, f"options.{bname}")
            table = backend.validate_options(table, src, f"options.{bname}")
        options[bname] = table
    rtol = as_float(data.get("extremal_rtol", 1e-3), src, "extremal_rtol", positive=True)
    stop_after = fields.stop_after(data.get("stop_after_failures", 0), src)
    samples = as_int(data.get("samples", 0), src, "samples", minimum=0)
    if samples == 1:
        raise ConfigError("expected 0 (none) or at least 2 sample points", src, "samples")
    cont = fields.continuation(data.get("continuation", {}), src, "continuation",
                               Continuation())
    spec = StudySpec(name=name, source=path, kind=kind.name, kind_class=kind,
                     description=description,
                     backends=tuple(backends), starts=tuple(starts),
                     backend_starts=backend_starts, options=options,
                     option_rules=option_rules,
                     extremal_rtol=rtol, samples=samples, continuation=cont,
                     stop_after=stop_after, reference=_reference(data, src),
                     problems=_problem_entries(data, src, path.parent, cont, backends),
                     unregistered=tuple(unregistered))
    kind.validate(spec, *kind.tables(data, src))
    return spec


def _reference(data: Mapping, src: str) -> tuple[str, int] | None:
    from ..backends import BACKENDS
    if "reference" not in data:
        return None
    ref = require_table(data["reference"], src, "reference")
    check_keys(ref, ["backend", "nodes"], src, "reference")
    for key in ("backend", "nodes"):
        if key not in ref:
            raise ConfigError("missing key", src, f"reference.{key}")
    rb = as_str(ref["backend"], src, "reference.backend")
    if rb not in BACKENDS:
        raise ConfigError(f"unknown backend {rb!r}; expected one of: {', '.join(BACKENDS)}",
                          src, "reference.backend")
    return rb, as_int(ref["nodes"], src, "reference.nodes", minimum=1)


def _problem_entries(data, src, base, cont, backends) -> tuple:
    if "problem" not in data:
        raise ConfigError("missing [[problem]] tables (at least one: file = ...)", src, "problem")
    plist = data["problem"]
    if not isinstance(plist, list) or not plist:
        raise ConfigError("expected an array of tables [[problem]] with at least one entry",
                          src, "problem")
    entries = [_problem_entry(require_table(t, src, f"problem[{i}]"), i, src, base, cont,
                              backends) for i, t in enumerate(plist)]
    labels = [e.label for e in entries]
    for i, lab in enumerate(labels):
        if labels.index(lab) != i:
            raise ConfigError(f"duplicate label {lab!r}: give each [[problem]] its own label",
                              src, f"problem[{i}].label")
    return tuple(entries)


def problem_file(table: Mapping, key: str, src: str, base: Path, section: str = "") -> Path:
    """The problem file named by ``table[key]``, relative to the study file's directory."""
    where = f"{section}.{key}" if section else key
    if key not in table:
        raise ConfigError("missing key (the problem file, relative to the study file)", src,
                          where)
    file = (base / as_str(table[key], src, where)).resolve()
    if not file.is_file():
        raise ConfigError(f"problem file not found: {file}", src, where)
    return file


def _problem_entry(table, i, src, base, cont_default, backends) -> ProblemEntry:
    from ..backends import BACKENDS
    pre = f"problem[{i}]"
    check_keys(table, _PROBLEM_KEYS, src, pre)
    file = problem_file(table, "file", src, base, pre)
    overrides = dict(require_table(table.get("overrides", {}), src, f"{pre}.overrides"))
    try:
        problem = problems.load(file, overrides)
    except InputError as exc:
        if exc.key in overrides:        # the study's override, not the problem file, is wrong
            raise ConfigError(f"{exc.detail} (overriding {exc.key} of {file.name})", src,
                              f'{pre}.overrides."{exc.key}"') from None
        raise ConfigError(f"{exc}", src, f"{pre}.file") from None
    label = as_str(table.get("label", problem.name), src, f"{pre}.label")
    if not NAME_RE.match(label):
        raise ConfigError(f"expected a label of letters, digits, '_', '-', '.', got {label!r}",
                          src, f"{pre}.label")
    T = fields.values(table["T"], src, f"{pre}.T") if "T" in table else (problem.T,)
    qT: tuple = (None,)
    if "qT" in table:
        if problem.is_ivp:
            raise ConfigError("an initial-value problem has no q(T) to sweep", src, f"{pre}.qT")
        raw = table["qT"]
        if not isinstance(raw, list) or not raw:
            raise ConfigError("expected a list of q(T) vectors, e.g. [[0.8, 1.0]]", src,
                              f"{pre}.qT")
        qT = tuple(tuple(as_vector(v, src, f"{pre}.qT[{j}]", problem.n).tolist())
                   for j, v in enumerate(raw))
    nodes = fields.nodes(table["nodes"], src, f"{pre}.nodes") if "nodes" in table else None
    pi_tol = fields.pi_tols(table["pi_tol"], src, f"{pre}.pi_tol") if "pi_tol" in table \
        else None
    if pi_tol is not None and nodes is not None:
        raise ConfigError("give nodes (a fixed resolution) or pi_tol (the resolution each "
                          "backend chooses to meet it), not both", src, f"{pre}.pi_tol")
    bn = {}
    for b, v in require_table(table.get("backend_nodes", {}), src, f"{pre}.backend_nodes").items():
        fields.check_backend(b, src, f"{pre}.backend_nodes.{b}")
        bn[b] = fields.nodes(v, src, f"{pre}.backend_nodes.{b}")
    cont = fields.continuation(table.get("continuation", {}), src, f"{pre}.continuation",
                               cont_default)
    for b in map(fields.base_backend, backends):   # the problem's solver table must suit
        if b in BACKENDS:                            # every registered backend
            try:
                BACKENDS[b].resolve_options(problem.solver.options_for(b), str(file))
            except InputError as exc:
                raise ConfigError(str(exc), src, f"{pre}.file") from None
    return ProblemEntry(index=i, label=label, file=file, name=problem.name,
                        problem_hash=problems.problem_hash(file, overrides, problem),
                        overrides=overrides, T=T, qT=qT, nodes=nodes, backend_nodes=bn,
                        continuation=cont, is_ivp=problem.is_ivp, pi_tol=pi_tol)


# -- the problems of entries and cases -----------------------------------------------------------
def entry_problem(entry: ProblemEntry):
    """The :class:`~ocp_toolbox.problem.Problem` of a study's ``[[problem]]`` entry."""
    return problems.load(entry.file, entry.overrides)


def case_problem(case: Case):
    """The :class:`~ocp_toolbox.problem.Problem` of a case (T and q(T) applied)."""
    p = problems.load(case.problem_file, json.loads(case.overrides or "{}"))
    changes = {"T": case.T}
    if case.qT is not None:
        changes["qT"] = list(case.qT)
    return p.with_boundary(**changes)
