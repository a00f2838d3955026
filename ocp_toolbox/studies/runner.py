"""The study runner: expand a study file into cases, run them in parallel, write the results.

:func:`run_study` does, in order:

1. parse and validate the study file (:func:`ocp_toolbox.studies.loader.load_study`; bad input
   raises ConfigError naming the file and key before anything runs);
2. read ``<out>/<study>/cases.csv`` if it exists (unless ``fresh``) and keep the rows of cases
   that are done — a case is done when its row has a final status (not ``error`` or
   ``unavailable``), its case id is still one of the study's, and the cases it starts from are
   done too; cases of known backends that are not installed are recorded as ``unavailable`` at
   once;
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

Before anything is written, bad input is refused (InputError, exit 2): ``--jobs`` below 1, a
scheduler that does not answer, an output directory that cannot be written (or lies under a
file), a ``cases.csv`` that cannot be read, and an output directory that holds the results of
another study file. A results directory belongs to the study file that wrote it (its path,
relative to the directory, in ``study.json``), so that two study files with the same name in
different folders never share or erase each other's rows.

Interrupts: SIGINT (Ctrl-C) and SIGTERM stop the study. The cases in flight are abandoned (their
worker processes are ended), every finished row is already in ``cases.csv``, and
:class:`StudyInterrupted` is raised with the number of rows saved; ``ocp-toolbox study`` prints
"interrupted: N cases saved, rerun to resume" and exits 130 (SIGINT) or 143 (SIGTERM). A second
signal during that cleanup ends the process at once, workers first. A rerun resumes and gives
the rows of a fresh run.
"""
from __future__ import annotations

import json
import os
import platform
import signal
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path


from ..errors import InputError
from ..io import check_output_path, discard_pending, write_json
from .executors import Executor, check_jobs, make_executor
from .kinds.common import study_path
from .results import FINAL_STATUSES, flag_extremals, read_cases, write_cases
from .schedule import Plan, plan, save_npz, save_start
from .loader import load_study
from .spec import StudySpec
from .worker import Task, _row, run_task


class StudyInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a study; ``saved`` rows are in ``cases.csv``."""

    def __init__(self, signum: int, saved: int = 0, outdir: Path | None = None):
        super().__init__(signum)
        self.signum, self.saved, self.outdir = signum, saved, outdir

    @property
    def exit_status(self) -> int:
        return 128 + self.signum

    def __str__(self) -> str:
        return f"interrupted: {self.saved} cases saved, rerun to resume"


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


class _Signals:
    """SIGINT/SIGTERM handlers for the run (main thread only): the first signal raises
    :class:`StudyInterrupted` where the runner waits; a second one, during the cleanup, ends
    the worker processes and the process at once, with the same line on stderr as the first
    would have printed (cases.csv is rewritten after each case, so the rows counted are saved)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.old: dict = {}
        self.received: int | None = None
        self.on_second = None          # set by the runner: end the workers at once
        self.saved = None              # set by the runner: the rows in cases.csv

    def _handler(self, signum, frame):
        if self.received is not None:          # a second Ctrl-C: no more waiting
            if self.on_second is not None:
                self.on_second()
            discard_pending()
            if self.saved is not None:
                line = f"ocp-toolbox: {StudyInterrupted(signum, self.saved())}\n"
                os.write(2, line.encode())
            os._exit(128 + signum)
        self.received = signum
        raise StudyInterrupted(signum)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self.old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)
        return False


@dataclass
class _Run:
    """The state of one run of a study (what :func:`run_study` threads through its steps)."""

    spec: StudySpec
    outdir: Path
    fresh: bool
    existing: list[dict]
    plan: Plan
    rows: dict = field(default_factory=dict)
    known: dict = field(default_factory=dict)          # start data by source case id
    status: dict = field(default_factory=dict)
    t0: float = 0.0
    load: float | None = None

    @property
    def csv_path(self) -> Path:
        return self.outdir / "cases.csv"

    def flush(self) -> list[dict]:
        order = {c.case_id: c.sort for c in self.spec.cases()}
        ordered = sorted(self.rows.values(), key=lambda r: order[r["case_id"]])
        for r in ordered:       # every row has the kind's columns, as when read back
            for c, _ in self.spec.kind_class.columns:
                r.setdefault(c, None)
        flag_extremals(ordered, self.spec.extremal_rtol)
        write_cases(self.csv_path, ordered, self.spec.kind_class.columns)
        return ordered

    def saved(self) -> int:
        return sum(1 for r in self.rows.values() if r["status"] in FINAL_STATUSES)


def results_dir(spec: StudySpec, out: Path | str | None = None) -> Path:
    """Where a study's results go: ``<out>/<name>``; without ``out``, the study file's own
    ``out`` (tracking kinds), else ``results/<name>``."""
    if out is None and spec.out is not None:
        return spec.out
    return Path("results" if out is None else out) / spec.name


def _owner_text(outdir: Path, spec: StudySpec) -> str:
    return Path(os.path.relpath(spec.source, outdir.resolve())).as_posix()


def claim(outdir: Path, spec: StudySpec) -> None:
    """Refuse a results directory that holds another study file's results (module docstring);
    a directory from before ``study.json`` is adopted when its summary names this file."""
    marker = outdir / "study.json"
    mine = Path(spec.source).resolve()
    if marker.is_file():
        try:
            owner = json.loads(marker.read_text(encoding="utf-8"))["study_file"]
        except (OSError, ValueError, KeyError, TypeError):
            raise InputError(f"{marker} is not readable; delete it if {outdir} holds this "
                             "study's results", str(marker)) from None
        theirs = (outdir.resolve() / owner).resolve()
    elif outdir.is_dir() and any(outdir.iterdir()):
        theirs = _legacy_owner(outdir, mine)
    else:
        return
    if theirs != mine:
        raise InputError(f"{outdir} holds the results of another study file ({theirs}); give "
                         f"this one another --out (or its own name = ...), or delete "
                         f"{outdir} to start over", str(spec.source), "--out")


def _legacy_owner(outdir: Path, mine: Path) -> Path | None:
    try:
        recorded = json.loads((outdir / "summary.json").read_text(encoding="utf-8"))[
            "study_file"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    for base in (Path.cwd(), outdir.resolve().parent.parent):
        if (base / recorded).resolve() == mine:
            return mine
    return (Path.cwd() / recorded).resolve()


def _mark(outdir: Path, spec: StudySpec) -> None:
    write_json(outdir / "study.json", {"study_file": _owner_text(outdir, spec),
                                       "name": spec.name, "kind": spec.kind})


def _check_sizes(spec, pl) -> None:
    """The size guards (:mod:`ocp_toolbox.guards`) for every case to run, before anything is
    written: a resolution refused there is bad input of the study file, not a result (saved as
    "unsupported", it became permanent, whatever limits a later run had). The options are
    those the case's solve will use (:func:`ocp_toolbox.api.resolve`: the problem file's
    ``[solver.<backend>]`` table under the case's own)."""
    from ..api import resolve
    from ..errors import ConfigError, InputError
    from .fields import base_backend
    from .spec import case_problem
    for task in pl.tasks:
        for case in task.cases:
            if case.case_id not in task.pending or case.nodes_at(case.T) is None:
                continue
            problem = case_problem(case)
            try:
                cls, nodes, opts = resolve(problem, base_backend(case.backend),
                                           case.nodes_at(case.T),
                                           **json.loads(case.options or "{}"))
                cls.check_size(problem, nodes, opts)
            except InputError as exc:
                raise ConfigError(f"{case.backend} at T = {case.T:g} s: {exc.detail}",
                                  str(spec.source), "nodes") from None


def _prepare(spec, outdir: Path, fresh: bool) -> _Run:
    """Everything that can refuse the run, before anything is written."""
    check_output_path(outdir, key="--out", directory=True)
    claim(outdir, spec)
    existing = [] if fresh else read_cases(outdir / "cases.csv", spec.kind_class.columns)
    pl = plan(spec, existing, None if fresh else outdir)
    _check_sizes(spec, pl)
    run = _Run(spec, outdir, fresh, existing, pl, rows={**pl.reused, **pl.static},
               known=dict(pl.cached), t0=time.perf_counter(),
               load=os.getloadavg()[0] if hasattr(os, "getloadavg") else None)
    run.status = {cid: r["status"] for cid, r in run.rows.items()}
    return run


def _submit_ready(run: _Run, ex: Executor, waiting: set[int]) -> None:
    tasks, pl = run.plan.tasks, run.plan
    ready = [k for k in waiting if all(e in run.known for e in pl.externals[k])]
    for k in sorted(ready, key=lambda k: -tasks[k].cost):
        t = tasks[k]
        t.starts = {e: run.known[e] for e in pl.externals[k]}
        t.source_status = {e: run.status.get(e, "") for e in pl.externals[k]}
        waiting.discard(k)
        ex.submit(k, run_task, t)


def _collect(run: _Run, task: Task, result) -> list[dict]:
    """The rows of a finished task (and what it exports to warm-started tasks)."""
    samples_dir, starts_dir = run.outdir / "samples", run.outdir / "starts"
    if isinstance(result, BaseException):
        msg = f"worker failed: {type(result).__name__}: {result}"
        new = [_row(c, status="error", message=msg) for c in task.cases
               if c.case_id in task.pending]
        for cid in task.export:
            run.known[cid] = None
            run.status[cid] = "error"
    else:
        new = result["rows"]
        for cid, arrays in result.get("samples", {}).items():
            save_npz(samples_dir / f"{cid}.npz", arrays)
        for cid, data in result.get("starts", {}).items():
            run.known[cid] = data
            run.status[cid] = result["status"][cid]
            if data is not None:
                save_start(starts_dir, cid, data)
    for r in new:
        run.rows[r["case_id"]] = r
        run.status[r["case_id"]] = r["status"]
    return new


def _execute(run: _Run, ex: Executor, bar: Progress, sig: _Signals) -> None:
    tasks = run.plan.tasks
    waiting = set(range(len(tasks)))
    _submit_ready(run, ex, waiting)
    while ex.pending:
        for k, result in ex.wait():
            if sig.received is not None:
                # a signal whose exception C++ code caught (CasADi ends IPOPT as a failure):
                # the case was interrupted, not failed, and is not saved
                raise StudyInterrupted(sig.received)
            new = _collect(run, tasks[k], result)
            run.flush()
            bar.update(new)
        _submit_ready(run, ex, waiting)
    for k in sorted(waiting):      # unreachable unless a source was never computed
        for c in tasks[k].cases:
            if c.case_id in tasks[k].pending:
                run.rows[c.case_id] = _row(c, status="error", message="internal: a "
                                           "warm-start source was never computed")


def run_study(study: Path | str | StudySpec, out: Path | str | None = None,
              jobs: int | None = None, fresh: bool = False, scheduler: str | None = None,
              progress: bool = True, executor: Executor | None = None) -> StudyResult:
    """Run a study file of any kind; see the module docstring. Returns a :class:`StudyResult`.

    Parameters
    ----------
    study : path or StudySpec
    out : path, optional
        Results go to ``<out>/<study name>/``; default: the study file's ``out`` when it has
        one (tracking kinds), else ``results/<study name>/``.
    jobs : int, optional
        Worker processes (default: the number of CPUs); 1 runs in this process.
    fresh : bool
        Ignore existing results and recompute every case.
    scheduler : str, optional
        Address of a dask.distributed scheduler; overrides ``jobs``.
    executor : Executor, optional
        Use this executor instead (it is not closed).

    Raises InputError before anything is written (module docstring) and
    :class:`StudyInterrupted` on SIGINT/SIGTERM.
    """
    spec = study if isinstance(study, StudySpec) else load_study(study)
    return _run(spec, results_dir(spec, out), jobs, fresh, scheduler, progress, executor)


def _stop(exc: KeyboardInterrupt, run: _Run) -> StudyInterrupted:
    """The StudyInterrupted to raise for a signal (or a Ctrl-C that found no handler)."""
    stop = exc if isinstance(exc, StudyInterrupted) else StudyInterrupted(signal.SIGINT)
    stop.saved, stop.outdir = run.saved(), run.outdir
    return stop


def _run(spec, outdir, jobs, fresh, scheduler, progress, executor) -> StudyResult:
    check_jobs(jobs)
    run = _prepare(spec, outdir, fresh)
    tasks = run.plan.tasks
    log_dir = Path(tempfile.gettempdir()) / f"ocp-toolbox-{spec.name}-logs"
    ex = executor or (make_executor(jobs, scheduler, log_dir) if tasks or scheduler else None)
    own = executor is None and ex is not None
    n_pending = sum(len(t.pending) for t in tasks)
    bar = Progress(spec.name, n_pending, progress and n_pending > 0)
    with _Signals() as sig:
        sig.on_second, sig.saved = getattr(ex, "kill", None), run.saved
        try:
            outdir.mkdir(parents=True, exist_ok=True)
            _mark(outdir, spec)
            run.flush()
            if tasks:
                _execute(run, ex, bar, sig)
        except KeyboardInterrupt as exc:      # StudyInterrupted, or a Ctrl-C without handler
            stop = _stop(exc, run)
            if own:
                ex.close(kill=True)
                own = False
            _report_saved(run)
            raise stop from None
        finally:
            if own:
                ex.close()
            bar.close()
        try:                                  # every row is saved: only the report is left
            return _finish(run, ex, n_pending)
        except KeyboardInterrupt as exc:
            raise _stop(exc, run) from None


def _report_saved(run: _Run) -> None:
    """After an interrupt: the report of the rows saved, marked ``"interrupted": true`` in
    summary.json (the previous run's summary.json and table.md would contradict the new
    cases.csv); where the kind cannot report on part of its cases, those two files are removed
    rather than left stale."""
    computed = sum(1 for cid in run.rows if cid not in run.plan.reused
                   and cid not in run.plan.static)
    try:
        _finish(run, None, computed, interrupted=True)
    except Exception:               # noqa: BLE001 - a partial report is optional, staleness not
        for name in ("summary.json", "table.md"):
            (run.outdir / name).unlink(missing_ok=True)


def _finish(run: _Run, ex, n_pending: int, interrupted: bool = False) -> StudyResult:
    spec, outdir = run.spec, run.outdir
    ordered = run.flush()
    keep = {r["case_id"] for r in ordered}
    _prune(outdir / "samples", keep)
    _prune(outdir / "starts", keep)
    wall = time.perf_counter() - run.t0
    result = StudyResult(spec, outdir, ordered, n_pending, len(run.plan.reused), wall)
    spec.run_info = {"cases_run": n_pending, "cases_reused": len(run.plan.reused),
                     "wall_time_s": round(wall, 1),
                     "workers": getattr(ex, "workers", 0) if ex is not None else 0,
                     "cpus": os.cpu_count(), "fresh": bool(run.fresh or not run.existing),
                     "load_average_at_start": None if run.load is None else round(run.load, 2)}
    if n_pending == 0:      # nothing computed: keep the timing of the run that computed them
        try:
            prev = json.loads((outdir / "summary.json").read_text()).get("last_computation")
            spec.run_info = prev or spec.run_info
        except (OSError, ValueError):
            pass
    analysis = spec.kind_class.report(spec, ordered, outdir, outdir / "samples")
    summary = _summary(spec, result, ex, run.fresh, analysis)
    if interrupted:
        summary["interrupted"] = (f"the run was interrupted with {len(ordered)} of "
                                  f"{len(spec.cases())} cases saved: rerun to complete")
    write_json(outdir / "summary.json", summary)
    return result


def run_tracking_study(path, out_dir=None, plot: bool = True, **kwargs) -> dict:
    """Run a closed-loop study file into ``out_dir`` (default: its ``out``, else
    ``results/<name>``); returns ``{"kind", "rows", "converged", "files"}`` with the rows of
    the kind's table (what ``ocp-toolbox track --study`` prints)."""
    spec = load_study(path)
    spec.analysis["plot"] = bool(plot)
    outdir = Path(out_dir) if out_dir is not None else results_dir(spec)
    kwargs.setdefault("progress", False)
    res = _run(spec, outdir, kwargs.get("jobs"), kwargs.get("fresh", False),
               kwargs.get("scheduler"), kwargs["progress"], kwargs.get("executor"))
    summary = json.loads((outdir / "summary.json").read_text(encoding="utf-8"))
    files = sorted(str(p) for p in outdir.iterdir() if p.is_file() and p.suffix != ".json"
                   and p.name != "cases.csv")
    return {"kind": spec.kind, "rows": summary["analysis"].get("rows", []),
            "converged": spec.kind_class.exit_status(res.rows) == 0, "files": files,
            "result": res}


def _prune(directory: Path, keep: set[str]) -> None:
    if not directory.is_dir():
        return
    for p in directory.glob("*.npz"):
        if p.stem not in keep:
            p.unlink()


def _summary(spec, result: StudyResult, ex, fresh, analysis) -> dict:
    from ..backends import BACKENDS
    source = study_path(spec)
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
