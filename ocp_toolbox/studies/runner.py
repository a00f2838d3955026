"""The study runner: expand a study file into cases, run them in parallel, write the results.

:func:`run_study` does, in order:

1. parse and validate the study file (:func:`ocp_toolbox.studies.spec.load_study`; bad input
   raises ConfigError naming the file and key before anything runs);
2. read ``<out>/<study>/cases.csv`` if it exists (unless ``fresh``) and keep the rows of cases
   that are done — a case is done when its row has a final status (not ``error`` or
   ``unavailable``), its case id is still one of the study's, and the cases it starts from are
   done too; cases of backends that are not registered are recorded as ``unavailable`` at once;
3. group the remaining cases into tasks — a continuation chain (or a series with
   ``stop_after_failures``) or the cases measured against one reference run in one task, in
   order; every other case is a task of its own — and run them with an
   :class:`~ocp_toolbox.studies.executors.Executor`, largest first. A warm-started case is
   submitted when its source has finished: the source's solution travels as start data (its
   jet on its breakpoints, :func:`~ocp_toolbox.studies.worker.start_data`), and is cached in
   ``<out>/<study>/starts/`` (git-ignored) so that a rerun does not recompute sources that are
   done. A progress line goes to stderr;
4. after every finished task rewrite ``cases.csv`` atomically (so an interrupted study resumes
   from there), and at the end write ``summary.json``, ``table.md`` and the figures of the
   study's kind (:mod:`ocp_toolbox.studies.kinds`).

A failed case is a row with its status and message; an exception in a case or in a worker is a
row with status ``error``; neither stops the study.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..io import atomic_path, write_json
from . import kinds
from .executors import Executor, make_executor
from .results import FINAL_STATUSES, flag_extremals, read_cases, write_cases
from .spec import Case, StudySpec, load_study
from .worker import Task, _row, run_task


@dataclass
class StudyResult:
    spec: StudySpec
    outdir: Path
    rows: list[dict]
    run: int
    reused: int
    wall_time_s: float

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = defaultdict(int)
        for r in self.rows:
            out[r["status"]] += 1
        return dict(out)

    @property
    def errors(self) -> int:
        return self.counts.get("error", 0)


class Progress:
    """One status line on stderr: rewritten in place on a terminal, else printed now and then."""

    def __init__(self, name: str, total: int, enabled: bool = True, stream=None):
        self.name, self.total, self.enabled = name, total, enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = self.failed = self.errors = 0
        self.t0 = time.perf_counter()
        self._last = -1.0

    def update(self, rows: list[dict]) -> None:
        self.done += len(rows)
        self.failed += sum(1 for r in rows if not r["converged"] and r["status"] != "error")
        self.errors += sum(1 for r in rows if r["status"] == "error")
        self._show()

    def _show(self, final: bool = False) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        line = (f"[{self.name}] {self.done}/{self.total} cases  {self.failed} not converged  "
                f"{self.errors} errors  {el:.0f} s")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final else ""))
            self.stream.flush()
        elif final or el - self._last >= 10 or self.done == self.total:
            self._last = el
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        self._show(final=True)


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

    def is_done(cid: str) -> bool:
        if cid not in done:
            r = old.get(cid)
            ok = r is not None and r.get("status") in FINAL_STATUSES
            if ok and spec.samples and r.get("converged") and cases[cid].role != "reference":
                ok = samples_dir is not None and (samples_dir / f"{cid}.npz").is_file()
            done[cid] = ok and all(is_done(d) for d in cases[cid].deps)
        return done[cid]

    reused = {cid: old[cid] for cid in cases if is_done(cid)}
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


def run_study(study: Path | str | StudySpec, out: Path | str = "results", jobs: int | None = None,
              fresh: bool = False, scheduler: str | None = None, progress: bool = True,
              executor: Executor | None = None) -> StudyResult:
    """Run a study file; see the module docstring. Returns a :class:`StudyResult`.

    Parameters
    ----------
    study : path or StudySpec
    out : path, default "results"
        Results go to ``<out>/<study name>/``.
    jobs : int, optional
        Worker processes (default: the number of CPUs); 1 runs in this process.
    fresh : bool
        Ignore existing results and recompute every case.
    scheduler : str, optional
        Address of a dask.distributed scheduler; overrides ``jobs``.
    executor : Executor, optional
        Use this executor instead (it is not closed).
    """
    t0 = time.perf_counter()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    spec = study if isinstance(study, StudySpec) else load_study(study)
    outdir = Path(out) / spec.name
    samples_dir, starts_dir = outdir / "samples", outdir / "starts"
    extra = kinds.extra_columns(spec.kind)
    csv_path = outdir / "cases.csv"
    existing = [] if fresh else read_cases(csv_path, extra)
    pl = plan(spec, existing, None if fresh else outdir)
    tasks = pl.tasks
    order = {c.case_id: c.sort for c in spec.cases()}
    rows: dict[str, dict] = {**pl.reused, **pl.static}
    n_pending = sum(len(t.pending) for t in tasks)
    known: dict[str, dict | None] = dict(pl.cached)         # start data by source case id
    status: dict[str, str] = {cid: r["status"] for cid, r in rows.items()}

    def flush():
        ordered = sorted(rows.values(), key=lambda r: order[r["case_id"]])
        flag_extremals(ordered, spec.extremal_rtol)
        write_cases(csv_path, ordered, extra)
        return ordered

    outdir.mkdir(parents=True, exist_ok=True)
    flush()
    bar = Progress(spec.name, n_pending, progress and n_pending > 0)
    log_dir = Path(tempfile.gettempdir()) / f"ocp-toolbox-{spec.name}-logs"
    ex = executor or (make_executor(jobs, scheduler, log_dir) if tasks else None)
    waiting = set(range(len(tasks)))

    def submit_ready():
        ready = [k for k in waiting if all(e in known for e in pl.externals[k])]
        for k in sorted(ready, key=lambda k: -tasks[k].cost):
            t = tasks[k]
            t.starts = {e: known[e] for e in pl.externals[k]}
            t.source_status = {e: status.get(e, "") for e in pl.externals[k]}
            waiting.discard(k)
            ex.submit(k, run_task, t)

    try:
        if tasks:
            submit_ready()
            while ex.pending:
                for k, result in ex.wait():
                    task = tasks[k]
                    if isinstance(result, BaseException):
                        msg = f"worker failed: {type(result).__name__}: {result}"
                        new = [_row(c, status="error", message=msg) for c in task.cases
                               if c.case_id in task.pending]
                        for cid in task.export:
                            known[cid] = None
                            status[cid] = "error"
                    else:
                        new = result["rows"]
                        for cid, arrays in result.get("samples", {}).items():
                            _save_npz(samples_dir / f"{cid}.npz", arrays)
                        for cid, data in result.get("starts", {}).items():
                            known[cid] = data
                            status[cid] = result["status"][cid]
                            if data is not None:
                                _save_start(starts_dir, cid, data)
                    for r in new:
                        rows[r["case_id"]] = r
                        status[r["case_id"]] = r["status"]
                    flush()
                    bar.update(new)
                submit_ready()
            for k in sorted(waiting):      # unreachable unless a source was never computed
                for c in tasks[k].cases:
                    if c.case_id in tasks[k].pending:
                        rows[c.case_id] = _row(c, status="error", message="internal: a "
                                               "warm-start source was never computed")
    finally:
        if ex is not None and executor is None:
            ex.close()
        bar.close()
    ordered = flush()
    keep = {r["case_id"] for r in ordered}
    _prune(samples_dir, keep)
    _prune(starts_dir, keep)
    wall = time.perf_counter() - t0
    result = StudyResult(spec, outdir, ordered, n_pending, len(pl.reused), wall)
    spec.run_info = {"cases_run": n_pending, "cases_reused": len(pl.reused),
                     "wall_time_s": round(wall, 1),
                     "workers": getattr(ex, "workers", 0) if ex is not None else 0,
                     "cpus": os.cpu_count(), "fresh": bool(fresh or not existing),
                     "load_average_at_start": None if load is None else round(load, 2)}
    if n_pending == 0:      # nothing computed: keep the timing of the run that computed them
        try:
            prev = json.loads((outdir / "summary.json").read_text()).get("last_computation")
            spec.run_info = prev or spec.run_info
        except (OSError, ValueError):
            pass
    analysis = kinds.report(spec, ordered, outdir, samples_dir)
    write_json(outdir / "summary.json", _summary(spec, result, ex, fresh, analysis))
    return result


def _save_npz(path: Path, arrays: dict) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def _save_start(starts_dir: Path, cid: str, data: dict) -> None:
    """Cache a warm-start source's start data (not a result: kept out of version control)."""
    ignore = starts_dir / ".gitignore"
    if not ignore.is_file():
        starts_dir.mkdir(parents=True, exist_ok=True)
        ignore.write_text("# warm-start cache of ocp-toolbox study (resumes); not results\n*\n")
    _save_npz(starts_dir / f"{cid}.npz", {"t": data["t"], "jet": data["jet"],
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


def _prune(directory: Path, keep: set[str]) -> None:
    if not directory.is_dir():
        return
    for p in directory.glob("*.npz"):
        if p.stem not in keep:
            p.unlink()


def _summary(spec, result: StudyResult, ex, fresh, analysis) -> dict:
    from ..backends import BACKENDS
    source = kinds.study_path(spec)
    return {
        "study": spec.name,
        "kind": spec.kind,
        "description": spec.description,
        "study_file": source,
        "command": f"ocp-toolbox study {source}" + (" --fresh" if fresh else ""),
        "generated_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
        "executor": getattr(ex, "name", "none"),
        "workers": getattr(ex, "workers", 0),
        "wall_time_s": round(result.wall_time_s, 2),
        "cases": len(result.rows),
        "cases_run": result.run,
        "cases_reused": result.reused,
        "status_counts": result.counts,
        "backends": list(spec.backends),
        "starts": list(spec.starts),
        "registered_backends": list(BACKENDS),
        "unregistered_backends": list(spec.unregistered),
        "extremal_rtol": spec.extremal_rtol,
        "last_computation": spec.run_info,
        "analysis": analysis,
    }
