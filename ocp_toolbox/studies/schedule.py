"""Which cases of a study run, and how they are grouped into tasks (the runner's plan).

A case is *done* when the ``cases.csv`` of an earlier run has a final row for it (not
``error`` or ``unavailable``), its case id is still one of the study's, the samples the study
keeps are on disk, and the cases it starts from are done too. The rest runs: the pending cases,
the cases of their continuation chains and references, and the warm-start sources whose
solution is neither computed now nor in the start cache (``<out>/<study>/starts/``). Cases
linked by ``after`` (chains) or ``reference`` run in one task, in dependency order.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import atomic_path
from .results import FINAL_STATUSES
from .spec import Case, StudySpec
from .worker import Task, _row


def _components(cases: dict[str, Case], ids: set[str]) -> list[list[str]]:
    """Cases that must run in one task: linked by ``after`` (chains) or ``reference``."""
    parent = {i: i for i in ids}

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    for i in ids:
        for d in (cases[i].after, cases[i].reference):
            if d in ids:
                parent[find(i)] = find(d)
    groups: dict[str, list[str]] = defaultdict(list)
    for i in ids:
        groups[find(i)].append(i)
    # the expansion adds every case after its starts: ``order`` is a dependency order
    return [sorted(g, key=lambda c: cases[c].order) for g in groups.values()]


@dataclass
class Plan:
    reused: dict[str, dict]            # rows kept from an earlier run
    static: dict[str, dict]            # rows that need no run (unavailable, unsupported, ...)
    tasks: list[Task]
    externals: list[set[str]]          # per task: warm sources computed by other tasks / cached
    cached: dict[str, dict | None]     # start data of done sources, from the cache on disk


def plan(spec: StudySpec, existing: list[dict], outdir: Path | None = None) -> Plan:
    """Which rows are reused, which cases run, grouped into which tasks."""
    cases = {c.case_id: c for c in spec.cases()}
    old = {r.get("case_id"): r for r in existing if r.get("case_id") in cases}
    samples_dir = outdir / "samples" if outdir else None
    starts_dir = outdir / "starts" if outdir else None
    done: dict[str, bool] = {}
    keeps = spec.samples or spec.kind_class.keeps_samples

    def is_done(cid: str) -> bool:
        if cid not in done:
            r = old.get(cid)
            ok = r is not None and r.get("status") in FINAL_STATUSES
            if ok and keeps and r.get("converged") and cases[cid].role != "reference":
                ok = samples_dir is not None and (samples_dir / f"{cid}.npz").is_file()
            done[cid] = ok and all(is_done(d) for d in cases[cid].deps)
        return done[cid]

    # a reused row takes its entry's current label (the label is no part of the case id, and
    # the tables select rows by it: a renamed [[problem]] label left its tables empty)
    reused = {cid: {**old[cid], "group": cases[cid].group} for cid in cases if is_done(cid)}
    static, pending = {}, []
    for cid, c in cases.items():
        if cid in reused:
            continue
        if c.static_status:
            static[cid] = _row(c, status=c.static_status, message=c.static_message)
        else:
            pending.append(cid)
    # what must run: the pending cases, the cases of their chains and references, and warm
    # sources whose solution is neither computed now nor in the cache
    need, cached, stack = set(), {}, list(pending)
    while stack:
        cid = stack.pop()
        if cid in need:
            continue
        need.add(cid)
        c = cases[cid]
        stack.extend(d for d in (c.after, c.reference) if d)
        w = c.warm_from
        if w and w not in need:
            if w in reused and not reused[w].get("converged"):
                cached[w] = None
            elif w in reused and starts_dir is not None and \
                    (data := _load_start(starts_dir / f"{w}.npz")) is not None:
                cached[w] = data
            elif w not in static:
                stack.append(w)
    task_of = {}
    comps = _components(cases, need)
    for k, comp in enumerate(comps):
        for cid in comp:
            task_of[cid] = k
    dependents = defaultdict(set)
    for cid in need:
        w = cases[cid].warm_from
        if w:
            dependents[w].add(cid)
    tasks, externals = [], []
    for k, comp in enumerate(comps):
        ext = {cases[c].warm_from for c in comp if cases[c].warm_from and
               task_of.get(cases[c].warm_from) != k and cases[c].warm_from not in static}
        export = frozenset(c for c in comp if any(task_of.get(d) != k for d in dependents[c]))
        tasks.append(Task(cases=tuple(cases[c] for c in comp),
                          pending=frozenset(c for c in comp if c in pending), kind=spec.kind,
                          analysis=spec.analysis, samples=spec.samples, export=export))
        externals.append(ext)
    return Plan(reused, static, tasks, externals, cached)


def save_npz(path: Path, arrays: dict) -> None:
    """Write arrays to an ``.npz`` atomically (compressed)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def save_start(starts_dir: Path, cid: str, data: dict) -> None:
    """Cache a warm-start source's start data (not a result: kept out of version control)."""
    ignore = starts_dir / ".gitignore"
    if not ignore.is_file():
        starts_dir.mkdir(parents=True, exist_ok=True)
        ignore.write_text("# warm-start cache of ocp-toolbox study (resumes); not results\n*\n")
    save_npz(starts_dir / f"{cid}.npz", {"t": data["t"], "jet": data["jet"],
                                          "T": data["T"], "nodes": data["nodes"],
                                          "backend": data["backend"],
                                          "message": data.get("message", "")})


def _load_start(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            return {"t": z["t"], "jet": z["jet"], "T": float(z["T"]), "nodes": int(z["nodes"]),
                    "backend": str(z["backend"]), "message": str(z["message"])}
    except (OSError, ValueError, KeyError):
        return None
