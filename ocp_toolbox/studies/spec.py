"""Study files (TOML) -> a validated :class:`StudySpec` and its list of :class:`Case` s.

A study file names problems, backends, sweeps and start strategies::

    name = "pi_vs_T"                 # default: the file's stem; results go to <out>/<name>/
    description = "Fig. 4"
    kind = "sweep"                   # the analysis: sweep | stiffness | convergence | table |
                                     # trajectories | period (see ocp_toolbox.studies.kinds)
    backends = "all"                 # every registered backend, or a list of names
    starts = ["cold", "continuation", "warm:collocation"]
    extremal_rtol = 1e-3             # "non-min" when PI > (1 + rtol) x the best PI at that point
    stop_after_failures = { default = 0, indirect-shooting = 2 }   # or one integer; 0 = never
    samples = 0                      # > 0: keep q, q', u of converged cases on that many points

    [options.chfe]                   # backend options (validated by the backend)
    damping = "none"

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
backend, nodes, start) in sweep order, in one task, and records the rest of the series as ``skipped``
after K consecutive failures: a search policy for expensive failing backends. 0 (default) runs
every case independently.

A backend named in the file but not registered (yet) in ``ocp_toolbox.backends.BACKENDS`` does
not stop the study: its cases are recorded with status ``unavailable`` and are computed on the
next run once it is registered.

Every error is a :class:`~ocp_toolbox.errors.ConfigError` naming the study file (or the problem
file) and the key.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any


from ..errors import ConfigError, InputError
from ..validate import as_float, as_int, as_str, as_vector, check_keys, require_table

KINDS = ("sweep", "stiffness", "convergence", "table", "trajectories", "period")

_TOP_KEYS = ("name", "description", "kind", "backends", "starts", "options", "extremal_rtol",
             "samples", "continuation", "stop_after_failures", "reference", "analysis", "paper",
             "problem")
_PROBLEM_KEYS = ("file", "label", "T", "qT", "nodes", "backend_nodes", "overrides",
                 "continuation")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]*$")


# -- small value types ---------------------------------------------------------------------------
@dataclass(frozen=True)
class NodesRule:
    """``nodes`` as a function of T: a fixed integer, or ceil(per_second · T) clipped to
    [min, max]."""

    fixed: int | None = None
    per_second: float | None = None
    min: int = 1
    max: int | None = None

    def __call__(self, T: float) -> int:
        if self.fixed is not None:
            return self.fixed
        n = max(self.min, math.ceil(self.per_second * T - 1e-9))
        return n if self.max is None else min(n, self.max)

    def describe(self) -> str:
        if self.fixed is not None:
            return f"N = {self.fixed}"
        text = f"N = ceil({self.per_second:g}·T)"
        if self.min > 1:
            text = f"N = max({self.min}, ceil({self.per_second:g}·T))"
        if self.max is not None:
            text += f", at most {self.max}"
        return text

    def key(self):
        return None if self.fixed is not None else [self.per_second, self.min, self.max]


@dataclass(frozen=True)
class Continuation:
    """Step control of continuation in T; ``per_backend`` overrides it for some backends."""

    max_step: float | None = None
    min_step: float | None = None
    per_backend: tuple = ()         # ((backend, Continuation), ...)

    def for_backend(self, backend: str) -> "Continuation":
        for b, c in self.per_backend:
            if b == backend:
                return c
        return Continuation(self.max_step, self.min_step)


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


@dataclass(frozen=True)
class Case:
    """One solve of the study. Only plain data, so that it pickles to any worker."""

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

    @property
    def deps(self) -> tuple[str, ...]:
        return tuple(d for d in (self.after, self.warm_from, self.reference) if d)

    def nodes_at(self, T: float) -> int | None:
        if self.nodes_rule is None:
            return self.nodes
        return NodesRule(None, *self.nodes_rule)(T)


@dataclass
class StudySpec:
    """A parsed study file; :meth:`cases` expands it."""

    name: str
    source: Path
    kind: str = "sweep"
    description: str = ""
    backends: tuple[str, ...] = ()
    starts: tuple[str, ...] = ("cold",)
    options: dict = field(default_factory=dict)
    extremal_rtol: float = 1e-3
    samples: int = 0
    stop_after: dict = field(default_factory=dict)
    continuation: Continuation = Continuation()
    reference: tuple[str, int] | None = None
    analysis: dict = field(default_factory=dict)
    paper: dict = field(default_factory=dict)
    problems: tuple[ProblemEntry, ...] = ()
    unregistered: tuple[str, ...] = ()
    run_info: dict = field(default_factory=dict, repr=False)   # set by the runner
    _cases: list | None = field(default=None, repr=False)

    def cases(self) -> list[Case]:
        if self._cases is None:
            self._cases = _expand(self)
        return self._cases


# -- parsing -------------------------------------------------------------------------------------
def load_study(path: Path | str) -> StudySpec:
    """Read and validate a study file (problem files included); raise ConfigError on bad input."""
    from ..config import read_toml
    path = Path(path).resolve() if Path(path).exists() else Path(path)
    data = read_toml(path)
    return study_from_dict(data, path)


def study_from_dict(data: Mapping, path: Path) -> StudySpec:
    from ..backends import BACKENDS
    from . import kinds
    src = str(path)
    kind = data.get("kind", "sweep")
    if isinstance(kind, str) and kind not in KINDS:
        raise ConfigError(f"expected one of {', '.join(map(repr, KINDS))}, got {kind!r} (the "
                          f"tracking kinds experiments, disturbance and friction_model run from "
                          f"'ocp-toolbox study' and 'ocp-toolbox track --study' too)", src, "kind")
    check_keys(data, _TOP_KEYS, src, "")
    name = as_str(data.get("name", path.stem), src, "name")
    if not _NAME_RE.match(name):
        raise ConfigError(f"expected a name of letters, digits, '_', '-', '.', got {name!r}",
                          src, "name")
    description = as_str(data.get("description", ""), src, "description")
    kind = as_str(data.get("kind", "sweep"), src, "kind", choices=KINDS)

    backends = _backends(data.get("backends", "all"), src)
    starts = _starts(data.get("starts", ["cold"]), src)
    unregistered = sorted({b for b in backends if b not in BACKENDS}
                          | {s.split(":", 1)[1] for s in starts if s.startswith("warm:")
                             and s.split(":", 1)[1] not in BACKENDS})

    options = {}
    opt_table = require_table(data.get("options", {}), src, "options")
    for bname, table in opt_table.items():
        table = dict(require_table(table, src, f"options.{bname}"))
        if bname in BACKENDS:
            options[bname] = BACKENDS[bname].validate_options(table, src, f"options.{bname}")
        elif _NAME_RE.match(bname):
            options[bname] = table          # validated once the backend is registered
        else:
            raise ConfigError("expected a backend name", src, f"options.{bname}")

    rtol = as_float(data.get("extremal_rtol", 1e-3), src, "extremal_rtol", positive=True)
    stop_after = _stop_after(data.get("stop_after_failures", 0), src)
    samples = as_int(data.get("samples", 0), src, "samples", minimum=0)
    if samples == 1:
        raise ConfigError("expected 0 (none) or at least 2 sample points", src, "samples")
    cont = _continuation(data.get("continuation", {}), src, "continuation", Continuation())

    reference = None
    if "reference" in data:
        ref = require_table(data["reference"], src, "reference")
        check_keys(ref, ["backend", "nodes"], src, "reference")
        for key in ("backend", "nodes"):
            if key not in ref:
                raise ConfigError("missing key", src, f"reference.{key}")
        rb = as_str(ref["backend"], src, "reference.backend")
        if rb not in BACKENDS:
            raise ConfigError(f"unknown backend {rb!r}; expected one of: {', '.join(BACKENDS)}",
                              src, "reference.backend")
        reference = (rb, as_int(ref["nodes"], src, "reference.nodes", minimum=1))

    if "problem" not in data:
        raise ConfigError("missing [[problem]] tables (at least one: file = ...)", src, "problem")
    plist = data["problem"]
    if not isinstance(plist, list) or not plist:
        raise ConfigError("expected an array of tables [[problem]] with at least one entry",
                          src, "problem")
    entries = []
    for i, table in enumerate(plist):
        entries.append(_problem_entry(require_table(table, src, f"problem[{i}]"), i, src,
                                      path.parent, cont, backends, starts))
    labels = [e.label for e in entries]
    for i, lab in enumerate(labels):
        if labels.index(lab) != i:
            raise ConfigError(f"duplicate label {lab!r}: give each [[problem]] its own label",
                              src, f"problem[{i}].label")

    spec = StudySpec(name=name, source=path, kind=kind, description=description,
                     backends=tuple(backends), starts=tuple(starts), options=options,
                     extremal_rtol=rtol, samples=samples, continuation=cont,
                     stop_after=stop_after,
                     reference=reference, problems=tuple(entries),
                     unregistered=tuple(unregistered))
    spec.analysis = kinds.validate_analysis(kind, require_table(data.get("analysis", {}), src,
                                                                "analysis"), src)
    spec.paper = kinds.validate_paper(kind, require_table(data.get("paper", {}), src, "paper"),
                                      src)
    kinds.validate_spec(spec)
    spec.cases()           # expansion errors (e.g. a warm source with a nodes sweep) are input
    return spec


def _backends(value, src) -> list[str]:
    from ..backends import BACKENDS
    if value == "all":
        return list(BACKENDS)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError('expected "all" or a non-empty list of backend names', src, "backends")
    out = []
    for i, b in enumerate(value):
        b = as_str(b, src, f"backends[{i}]")
        if not _NAME_RE.match(b):
            raise ConfigError(f"expected a backend name, got {b!r}", src, f"backends[{i}]")
        if b in out:
            raise ConfigError(f"backend {b!r} listed twice", src, f"backends[{i}]")
        out.append(b)
    return out


def _starts(value, src) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError('expected a non-empty list of "cold", "continuation", "warm:BACKEND"',
                          src, "starts")
    out = []
    for i, s in enumerate(value):
        s = as_str(s, src, f"starts[{i}]")
        ok = s in ("cold", "continuation") or (s.startswith("warm:")
                                                and _NAME_RE.match(s[5:] or "-"))
        if not ok:
            raise ConfigError(f'expected "cold", "continuation" or "warm:BACKEND", got {s!r}',
                              src, f"starts[{i}]")
        if s in out:
            raise ConfigError(f"start {s!r} listed twice", src, f"starts[{i}]")
        out.append(s)
    return out


def _stop_after(value, src) -> dict:
    key = "stop_after_failures"
    if isinstance(value, Mapping):
        out = {}
        for b, v in value.items():
            if b != "default" and not _NAME_RE.match(b):
                raise ConfigError("expected 'default' or a backend name", src, f"{key}.{b}")
            out[b] = as_int(v, src, f"{key}.{b}", minimum=0)
        return out
    return {"default": as_int(value, src, key, minimum=0)}


def _continuation(value, src, key, default: Continuation) -> Continuation:
    """``{max_step, min_step}`` plus optional ``{BACKEND = {max_step, min_step}}`` tables."""
    table = dict(require_table(value, src, key))
    per = dict(default.per_backend)
    for b in [k for k, v in table.items() if isinstance(v, Mapping)]:
        if not _NAME_RE.match(b):
            raise ConfigError("expected max_step, min_step or a backend name", src, f"{key}.{b}")
        base = per.get(b, Continuation(default.max_step, default.min_step))
        per[b] = _continuation(table.pop(b), src, f"{key}.{b}", base)
    check_keys(table, ["max_step", "min_step"], src, key)
    mx = default.max_step
    mn = default.min_step
    if "max_step" in table:
        mx = as_float(table["max_step"], src, f"{key}.max_step", positive=True)
    if "min_step" in table:
        mn = as_float(table["min_step"], src, f"{key}.min_step", positive=True)
    if mx is not None and mn is not None and mn > mx:
        raise ConfigError(f"expected min_step <= max_step, got {mn} > {mx}", src,
                          f"{key}.min_step")
    return Continuation(mx, mn, tuple(sorted(per.items())))


def _values(value, src, key) -> tuple[float, ...]:
    """A number, a list of numbers, a range table {start, stop, step} (stop included), or a list
    mixing numbers and range tables."""
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError("expected at least one value", src, key)
    out: list[float] = []
    for i, item in enumerate(items):
        k = f"{key}[{i}]" if isinstance(value, list) else key
        if isinstance(item, Mapping):
            check_keys(item, ["start", "stop", "step"], src, k)
            for part in ("start", "stop", "step"):
                if part not in item:
                    raise ConfigError("missing key of a range {start, stop, step}", src,
                                      f"{k}.{part}")
            a = as_float(item["start"], src, f"{k}.start")
            b = as_float(item["stop"], src, f"{k}.stop")
            h = as_float(item["step"], src, f"{k}.step", positive=True)
            if b < a:
                raise ConfigError(f"expected stop >= start, got {b} < {a}", src, f"{k}.stop")
            count = int(math.floor((b - a) / h + 1e-9))
            if count > 100000:
                raise ConfigError(f"range has {count + 1} values; expected at most 100001",
                                  src, k)
            out.extend(round(a + j * h, 10) for j in range(count + 1))
        else:
            out.append(as_float(item, src, k))
    for i, v in enumerate(out):
        if v <= 0:
            raise ConfigError(f"expected horizons T > 0, got {v}", src, key)
    if len(set(out)) != len(out):
        raise ConfigError("the values repeat", src, key)
    return tuple(out)


def _nodes(value, src, key):
    """An integer, a list of integers (a sweep), or {per_second, min, max}."""
    if isinstance(value, Mapping):
        check_keys(value, ["per_second", "min", "max"], src, key)
        if "per_second" not in value:
            raise ConfigError("missing key of a nodes rule {per_second, min, max}", src,
                              f"{key}.per_second")
        ps = as_float(value["per_second"], src, f"{key}.per_second", positive=True)
        mn = as_int(value.get("min", 1), src, f"{key}.min", minimum=1)
        mx = None
        if "max" in value:
            mx = as_int(value["max"], src, f"{key}.max", minimum=mn)
        return NodesRule(None, ps, mn, mx)
    if isinstance(value, list):
        if not value:
            raise ConfigError("expected at least one integer", src, key)
        vals = tuple(as_int(v, src, f"{key}[{i}]", minimum=1) for i, v in enumerate(value))
        if len(set(vals)) != len(vals):
            raise ConfigError("the values repeat", src, key)
        return vals
    return NodesRule(fixed=as_int(value, src, key, minimum=1))


def _problem_entry(table, i, src, base, cont_default, backends, starts) -> ProblemEntry:
    from ..backends import BACKENDS
    from ..config import load_problem
    pre = f"problem[{i}]"
    check_keys(table, _PROBLEM_KEYS, src, pre)
    if "file" not in table:
        raise ConfigError("missing key (the problem file, relative to the study file)", src,
                          f"{pre}.file")
    rel = as_str(table["file"], src, f"{pre}.file")
    file = (base / rel).resolve()
    if not file.is_file():
        raise ConfigError(f"problem file not found: {file}", src, f"{pre}.file")
    overrides = dict(require_table(table.get("overrides", {}), src, f"{pre}.overrides"))
    try:
        problem = load_problem(file, overrides=overrides)
    except InputError as exc:
        raise ConfigError(f"{exc}", src, f"{pre}.file") from None
    label = as_str(table.get("label", problem.name), src, f"{pre}.label")
    if not _NAME_RE.match(label):
        raise ConfigError(f"expected a label of letters, digits, '_', '-', '.', got {label!r}",
                          src, f"{pre}.label")
    _PROBLEMS[_problem_key(file, overrides)] = problem
    digest = hashlib.sha1(file.read_bytes())
    digest.update(json.dumps(overrides, sort_keys=True).encode())
    from ..models.urdf import UrdfModel
    if isinstance(problem.model, UrdfModel):     # the robot's files are part of the problem
        digest.update(repr(problem.model.key).encode())
    T = _values(table["T"], src, f"{pre}.T") if "T" in table else (problem.T,)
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
    nodes = _nodes(table["nodes"], src, f"{pre}.nodes") if "nodes" in table else None
    bn = {}
    for b, v in require_table(table.get("backend_nodes", {}), src, f"{pre}.backend_nodes").items():
        if not _NAME_RE.match(b):
            raise ConfigError("expected a backend name", src, f"{pre}.backend_nodes.{b}")
        bn[b] = _nodes(v, src, f"{pre}.backend_nodes.{b}")
    cont = _continuation(table.get("continuation", {}), src, f"{pre}.continuation", cont_default)
    for b in backends:   # the problem's own solver table must suit every registered backend
        if b in BACKENDS:
            try:
                BACKENDS[b].resolve_options(problem.solver.options_for(b), str(file))
            except InputError as exc:
                raise ConfigError(str(exc), src, f"{pre}.file") from None
    return ProblemEntry(index=i, label=label, file=file, name=problem.name,
                        problem_hash=digest.hexdigest()[:16], overrides=overrides, T=T, qT=qT,
                        nodes=nodes, backend_nodes=bn, continuation=cont, is_ivp=problem.is_ivp)


# -- expansion -----------------------------------------------------------------------------------
def _hash(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _nodes_choices(entry: ProblemEntry, backend: str) -> list:
    """A list of NodesRule (one per nodes value of a sweep, or one rule)."""
    spec = entry.backend_nodes.get(backend, entry.nodes)
    if spec is None:
        return [None]
    if isinstance(spec, tuple):
        return [NodesRule(fixed=n) for n in spec]
    return [spec]


def _default_nodes(entry: ProblemEntry, backend: str) -> int | None:
    from ..backends import BACKENDS
    if backend not in BACKENDS:
        return None
    return entry_problem(entry).solver.nodes_for(backend) or BACKENDS[backend].default_nodes


#: loaded problems, keyed by file, overrides and the file's content (an edited file reloads)
_PROBLEMS: dict = {}


def _problem_key(file, overrides: dict) -> tuple:
    file = Path(file)
    return (str(file), json.dumps(overrides, sort_keys=True),
            hashlib.sha1(file.read_bytes()).hexdigest())


def _cached_problem(file, overrides: dict):
    from ..config import load_problem
    key = _problem_key(file, overrides)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = load_problem(file, overrides=overrides)
    return _PROBLEMS[key]


def entry_problem(entry: ProblemEntry):
    """The :class:`~ocp_toolbox.problem.Problem` of a study's ``[[problem]]`` entry."""
    return _cached_problem(entry.file, entry.overrides)


def case_problem(case: Case):
    """The :class:`~ocp_toolbox.problem.Problem` of a case (T and q(T) applied)."""
    p = _cached_problem(case.problem_file, json.loads(case.overrides or "{}"))
    changes = {"T": case.T}
    if case.qT is not None:
        changes["qT"] = list(case.qT)
    return p.with_boundary(**changes)


def _expand(spec: StudySpec) -> list[Case]:
    from ..backends import BACKENDS
    cases: dict[str, Case] = {}
    order = [0]

    def add(case: Case) -> Case:
        if case.case_id in cases:
            old = cases[case.case_id]
            if old.role != "case" and case.role == "case":
                cases[case.case_id] = replace(case, order=old.order)
            return cases[case.case_id]
        case = replace(case, order=order[0])
        order[0] += 1
        cases[case.case_id] = case
        return case

    def make(entry, backend, T, qT, rule, start, role="case", after=None, warm_from=None,
             reference=None, chain=None, dep_ids=()):
        nodes = rule(T) if rule is not None else _default_nodes(entry, backend)
        opts = spec.options.get(backend, {})
        cont = (entry.continuation.for_backend(backend) if start == "continuation"
                else Continuation())
        stop = 0 if start == "continuation" or chain is None else \
            spec.stop_after.get(backend, spec.stop_after.get("default", 0))
        ident = [entry.problem_hash, backend, T, qT, nodes,
                 rule.key() if (rule is not None and start == "continuation") else None,
                 start, opts, [cont.max_step, cont.min_step], list(dep_ids)]
        if stop:
            ident.append(["stop_after", stop])
        static, msg = None, ""
        if backend not in BACKENDS:
            static = "unavailable"
            msg = (f"backend {backend!r} is not registered in ocp_toolbox.backends.BACKENDS "
                   f"(registered: {', '.join(BACKENDS)})")
        else:
            try:
                BACKENDS[backend].check_problem(entry_problem(entry))
            except InputError as exc:
                static, msg = "unsupported", exc.detail
        return Case(case_id=_hash(ident), order=0, group=entry.label, problem=entry.name,
                    problem_file=str(entry.file),
                    overrides=json.dumps(entry.overrides, sort_keys=True) if entry.overrides
                    else "",
                    backend=backend, T=float(T), qT=qT, nodes=nodes,
                    nodes_rule=(tuple(rule.key()) if rule is not None and rule.fixed is None
                                else None),
                    start=start, options=json.dumps(opts, sort_keys=True), role=role,
                    after=after, warm_from=warm_from, reference=reference, chain=chain,
                    max_step=cont.max_step, min_step=cont.min_step, stop_after=stop,
                    static_status=static,
                    static_message=msg)

    def propagate(case: Case, deps: list[Case]) -> Case:
        """A case whose start or reference cannot be computed is unavailable too."""
        if case.static_status:
            return case
        for d in deps:
            if d is not None and d.static_status:
                what = ("warm-start source" if d.case_id == case.warm_from else
                        "reference" if d.case_id == case.reference else "previous case")
                return replace(case, static_status=d.static_status if d.static_status ==
                               "unavailable" else "skipped",
                               static_message=f"{what} ({d.backend}, T = {d.T:g}) is "
                               f"{d.static_status}: {d.static_message}")
        return case

    def _series(entry, qT, backend, rule, start, refs, cold) -> list[Case]:
        """The cases of one series (one backend, nodes rule and start over the T sweep)."""
        out = []
        prev = None
        if start == "continuation":
            chain = _hash([entry.label, qT, backend, rule.key() if rule else None,
                           rule and rule.fixed])
            for T in entry.T:
                ref = refs.get(T)
                deps = [d.case_id for d in (prev, ref) if d is not None]
                c = make(entry, backend, T, qT, rule, start, after=prev.case_id if prev else None,
                         reference=ref.case_id if ref else None, chain=chain, dep_ids=deps)
                prev = add(propagate(c, [prev, ref]))
                out.append(prev)
            return out
        stop = spec.stop_after.get(backend, spec.stop_after.get("default", 0))
        chain = (_hash([entry.label, qT, backend, rule.key() if rule else None,
                        rule and rule.fixed, start]) if stop else None)
        for T in entry.T:
            ref = refs.get(T)
            src = None
            if start.startswith("warm:"):
                sb = start[5:]
                srules = _nodes_choices(entry, sb)
                if len(srules) != 1:
                    raise ConfigError(f"start {start!r} needs one nodes value or rule for {sb!r}, "
                                      f"not a sweep: set backend_nodes.{sb}", str(spec.source),
                                      f"problem[{entry.index}].nodes")
                src = cold.get((sb, T, srules[0]))
                if src is None:
                    src = add(make(entry, sb, T, qT, srules[0], "cold", role="warm-source"))
            deps = [d.case_id for d in (src, ref, prev) if d is not None]
            c = make(entry, backend, T, qT, rule, start, warm_from=src.case_id if src else None,
                     reference=ref.case_id if ref else None, dep_ids=[d for d in deps if
                                                                        d != (prev.case_id if
                                                                              prev else None)],
                     chain=chain, after=prev.case_id if prev else None)
            c = add(propagate(c, [src, ref]))
            if start == "cold":
                cold[(backend, T, rule)] = c
            prev = c if chain else None
            out.append(c)
        return out

    bindex = {b: i for i, b in enumerate(spec.backends)}
    sindex = {st: i for i, st in enumerate(spec.starts)}

    def sort_key(c: Case, entry, qi) -> tuple:
        role = {"reference": 0, "case": 1, "warm-source": 2}[c.role]
        return (entry.index, qi, role, bindex.get(c.backend, len(bindex)),
                sindex.get(c.start, len(sindex)), c.nodes or 0, c.T)

    display: dict[str, tuple] = {}
    for entry in spec.problems:
        for qi, qT in enumerate(entry.qT):
            refs = {}
            if spec.reference is not None:
                rb, rn = spec.reference
                for T in entry.T:
                    refs[T] = add(make(entry, rb, T, qT, NodesRule(fixed=rn), "cold",
                                       role="reference"))
            cold: dict[tuple, Case] = {}
            # pass 1: cold and continuation series; pass 2: warm starts (their sources exist)
            for pass_ in (1, 2):
                for backend in spec.backends:
                    for rule in _nodes_choices(entry, backend):
                        for start in spec.starts:
                            if (pass_ == 1) == start.startswith("warm:"):
                                continue
                            if start == f"warm:{backend}":    # its own cold solution: no-op
                                continue
                            series = _series(entry, qT, backend, rule, start, refs, cold)
                            for c in series:
                                display.setdefault(c.case_id, sort_key(c, entry, qi))
            for c in cases.values():
                display.setdefault(c.case_id, sort_key(c, entry, qi))
    out = sorted(cases.values(), key=lambda c: c.order)
    return [replace(c, sort=display[c.case_id]) for c in out]
