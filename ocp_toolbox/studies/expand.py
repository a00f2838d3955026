"""A solve study's cases: problems x q(T) x backends x nodes x starts over the sweep of T.

:func:`expand` turns a :class:`~ocp_toolbox.studies.spec.StudySpec` into its list of
:class:`~ocp_toolbox.studies.spec.Case` s, in a dependency order (every case after the cases it
starts from or is measured against):

* a ``[reference]`` case per T and q(T) (kind ``convergence``);
* per backend, nodes rule and start, a *series* over the T sweep: a continuation chain (each
  case ``after`` the previous one), or independent cold / warm cases (chained only for
  ``stop_after_failures``);
* a ``warm:BACKEND`` case's source: BACKEND's cold case at the same T (added with role
  ``warm-source`` when the study does not have it).

A case id is a hash of everything that determines its result: the problem's hash, backend, T,
q(T), nodes (and the nodes rule of a chain), start, options, step control and the ids of the
cases it starts from. A case of a backend that is not installed is ``unavailable`` and one
that its backend refuses ``unsupported``; both propagate to the cases that start from them.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import replace

from ..errors import ConfigError, InputError
from .fields import Continuation, NodesRule, base_backend, unavailable_message
from .spec import Case, ProblemEntry, StudySpec, entry_problem


def case_hash(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def nodes_choices(entry: ProblemEntry, backend: str) -> list:
    """A list of NodesRule (one per nodes value or PI tolerance of a sweep, or one rule;
    [None]: default). ``backend_nodes`` comes before the entry's ``pi_tol``."""
    if entry.pi_tol is not None and backend not in entry.backend_nodes and \
            base_backend(backend) not in entry.backend_nodes:
        return [NodesRule(pi_tol=tol) for tol in entry.pi_tol]
    spec = entry.backend_nodes.get(backend, entry.backend_nodes.get(base_backend(backend),
                                                                    entry.nodes))
    if spec is None:
        return [None]
    if isinstance(spec, tuple):
        return [NodesRule(fixed=n) for n in spec]
    return [spec]


def default_nodes(entry: ProblemEntry, backend: str) -> int | None:
    from ..backends import BACKENDS
    backend = base_backend(backend)
    if backend not in BACKENDS:
        return None
    return entry_problem(entry).solver.nodes_for(backend) or BACKENDS[backend].default_nodes


def static_status(entry: ProblemEntry, backend: str) -> tuple[str | None, str]:
    """("unavailable" | "unsupported" | None, why) of a backend on an entry's problem."""
    from ..backends import BACKENDS
    backend = base_backend(backend)
    if backend not in BACKENDS:
        return "unavailable", unavailable_message(backend)
    try:
        BACKENDS[backend].check_problem(entry_problem(entry))
    except InputError as exc:
        return "unsupported", exc.detail
    return None, ""


def propagate(case: Case, deps: list) -> Case:
    """A case whose start or reference cannot be computed is not run either."""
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


class _Expansion:
    """The cases of one spec, added in dependency order (see the module docstring)."""

    def __init__(self, spec: StudySpec):
        self.spec = spec
        self.cases: dict[str, Case] = {}
        self.display: dict[str, tuple] = {}
        self.bindex = {b: i for i, b in enumerate(spec.backends)}
        self.sindex = {s: i for i, s in enumerate(spec.starts)}

    def add(self, case: Case) -> Case:
        if case.case_id in self.cases:
            old = self.cases[case.case_id]
            if old.group != case.group and "case" == old.role == case.role:
                # two entries that pose the same problem: each gets its own rows (a row has
                # one label, and the tables select rows by label)
                return self.add(replace(case, case_id=case_hash([case.case_id, "group",
                                                                 case.group])))
            if old.role != "case" and case.role == "case":
                self.cases[case.case_id] = replace(case, order=old.order)
            return self.cases[case.case_id]
        case = replace(case, order=len(self.cases))
        self.cases[case.case_id] = case
        return case

    def stop_after(self, backend: str) -> int:
        rule = self.spec.stop_after
        return rule.get(backend, rule.get(base_backend(backend), rule.get("default", 0)))

    def make(self, entry, backend, T, qT, rule, start, role="case", after=None,
             warm_from=None, reference=None, chain=None, dep_ids=()) -> Case:
        nodes = rule(T) if rule is not None else default_nodes(entry, backend)
        opts = self.spec.options_at(backend, T)
        cont = (entry.continuation.for_backend(backend) if start == "continuation"
                else Continuation())
        stop = 0 if start == "continuation" or chain is None else self.stop_after(backend)
        ident = [entry.problem_hash, backend, T, qT, nodes,
                 rule.key() if (rule is not None and start == "continuation") else None,
                 start, opts, [cont.max_step, cont.min_step], list(dep_ids)]
        if stop:
            ident.append(["stop_after", stop])
        pi_tol = rule.pi_tol if rule is not None else None
        if pi_tol is not None:          # (the ids of fixed-resolution cases stay as they were)
            ident.append(["pi_tol", pi_tol])
        static, msg = static_status(entry, backend)
        return Case(case_id=case_hash(ident), order=0, group=entry.label, problem=entry.name,
                    problem_file=str(entry.file),
                    overrides=json.dumps(entry.overrides, sort_keys=True) if entry.overrides
                    else "",
                    backend=backend, T=float(T), qT=qT, nodes=nodes,
                    nodes_rule=(tuple(rule.key()) if rule is not None and rule.fixed is None
                                and pi_tol is None else None), pi_tol=pi_tol,
                    start=start, options=json.dumps(opts, sort_keys=True), role=role,
                    after=after, warm_from=warm_from, reference=reference, chain=chain,
                    max_step=cont.max_step, min_step=cont.min_step, stop_after=stop,
                    static_status=static, static_message=msg)

    def chain_series(self, entry, qT, backend, rule, refs) -> list[Case]:
        """A continuation chain over the T sweep: each T starts from the previous one."""
        chain = case_hash([entry.label, qT, backend, rule.key() if rule else None,
                           rule and rule.fixed])
        out, prev = [], None
        for T in entry.T:
            ref = refs.get(T)
            deps = [d.case_id for d in (prev, ref) if d is not None]
            c = self.make(entry, backend, T, qT, rule, "continuation",
                          after=prev.case_id if prev else None,
                          reference=ref.case_id if ref else None, chain=chain, dep_ids=deps)
            prev = self.add(propagate(c, [prev, ref]))
            out.append(prev)
        return out

    def warm_source(self, entry, qT, start, T, cold) -> Case:
        sb = start[5:]
        srules = nodes_choices(entry, sb)
        if len(srules) != 1:
            swept = "pi_tol" if srules[0] is not None and srules[0].pi_tol is not None \
                else "nodes"
            raise ConfigError(f"start {start!r} needs one nodes value or rule for {sb!r}, not a "
                              f"sweep: set backend_nodes.{sb}", str(self.spec.source),
                              f"problem[{entry.index}].{swept}")
        src = cold.get((sb, T, srules[0]))
        if src is None:
            src = self.add(self.make(entry, sb, T, qT, srules[0], "cold", role="warm-source"))
        return src

    def independent_series(self, entry, qT, backend, rule, start, refs, cold) -> list[Case]:
        """Cold or warm cases over the T sweep, chained only for ``stop_after_failures``."""
        chain = (case_hash([entry.label, qT, backend, rule.key() if rule else None,
                            rule and rule.fixed, start]) if self.stop_after(backend) else None)
        out, prev = [], None
        for T in entry.T:
            ref = refs.get(T)
            src = self.warm_source(entry, qT, start, T, cold) if start.startswith("warm:") \
                else None
            deps = [d.case_id for d in (src, ref) if d is not None]
            c = self.make(entry, backend, T, qT, rule, start,
                          warm_from=src.case_id if src else None,
                          reference=ref.case_id if ref else None, dep_ids=deps,
                          chain=chain, after=prev.case_id if prev else None)
            c = self.add(propagate(c, [src, ref]))
            if start == "cold":
                cold[(backend, T, rule)] = c
            prev = c if chain else None
            out.append(c)
        return out

    def sort_key(self, c: Case, entry, qi) -> tuple:
        role = {"reference": 0, "case": 1, "warm-source": 2}[c.role]
        return (entry.index, qi, role, self.bindex.get(c.backend, len(self.bindex)),
                self.sindex.get(c.start, len(self.sindex)), c.nodes or 0, c.T)

    def point(self, entry, qi, qT) -> None:
        """Every case at one problem entry and q(T)."""
        spec = self.spec
        refs = {}
        if spec.reference is not None:
            rb, rn = spec.reference
            for T in entry.T:
                refs[T] = self.add(self.make(entry, rb, T, qT, NodesRule(fixed=rn), "cold",
                                             role="reference"))
        cold: dict[tuple, Case] = {}
        # pass 1: cold and continuation series; pass 2: warm starts (their sources exist)
        for warm_pass in (False, True):
            for backend in spec.backends:
                for rule in nodes_choices(entry, backend):
                    for start in spec.backend_starts.get(backend, spec.starts):
                        if start.startswith("warm:") != warm_pass or start == f"warm:{backend}":
                            continue           # (warm:B for B itself repeats its cold cases)
                        series = (self.chain_series(entry, qT, backend, rule, refs)
                                  if start == "continuation" else
                                  self.independent_series(entry, qT, backend, rule, start,
                                                          refs, cold))
                        for c in series:
                            self.display.setdefault(c.case_id, self.sort_key(c, entry, qi))
        for c in self.cases.values():
            self.display.setdefault(c.case_id, self.sort_key(c, entry, qi))

    def run(self) -> list[Case]:
        for entry in self.spec.problems:
            for qi, qT in enumerate(entry.qT):
                self.point(entry, qi, qT)
        out = sorted(self.cases.values(), key=lambda c: c.order)
        return [replace(c, sort=self.display[c.case_id]) for c in out]


def expand(spec: StudySpec) -> list[Case]:
    """The cases of a solve study, in dependency order (module docstring)."""
    return _Expansion(spec).run()
