"""What a worker process does: run one :class:`Task` (a group of dependent cases) in order.

Everything here is importable at module level and takes and returns plain data, so that it runs
the same in this process, in a spawned process (``ProcessPoolExecutor``) or on a dask worker.

A task holds cases that must run in one process, in order: a continuation chain (or a series
with ``stop_after_failures``), or the cases measured against one reference. A warm start's
source usually runs in another task: its solution travels as *start data* (the jet
q, q̇, q̈, u, u̇, ü on the source's breakpoints and their midpoints, rebuilt here as quintic
Hermite interpolants, exact at those points); see :func:`start_data`. Cases that were already
done in an earlier run are recomputed only when a pending case of the task needs their solution;
rows are returned for the pending ones only.

Nothing raises out of :func:`run_task`: a non-converged solve is a row with its status; an
exception in a case becomes a row with status ``error`` and the exception's message.
"""
from __future__ import annotations

import json
import time
import traceback
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from .fields import base_backend
from .kinds import kind_class
from .results import solution_columns
from .spec import Case, case_problem


@dataclass
class Task:
    cases: tuple[Case, ...]
    pending: frozenset[str]
    kind: str = "sweep"
    analysis: dict = field(default_factory=dict)
    samples: int = 0
    #: warm-start sources computed elsewhere: case id -> start data (None: did not converge)
    starts: dict = field(default_factory=dict)
    source_status: dict = field(default_factory=dict)
    #: case ids whose start data other tasks need
    export: frozenset = frozenset()

    @property
    def cost(self) -> float:
        """A rough cost estimate (for scheduling the longest tasks first)."""
        return sum((c.nodes or 50) * (1 + (c.T or 1) / 10) for c in self.cases)


def _row(case: Case, **values) -> dict:
    row = {"problem": case.problem, "backend": case.backend, "T": case.T, "nodes": case.nodes,
           "start": case.start, "qT": case.qT, "overrides": case.overrides, "role": case.role,
           "group": case.group, "case_id": case.case_id, "converged": False, "iterations": None,
           "substeps": None, "reached_T": None, "start_from": "", "message": ""}
    row.update(values)
    return row


def solution_row(case: Case, sol, **values) -> dict:
    """A case's row from its Solution: every key of ``sol.to_dict()``
    (:func:`~ocp_toolbox.studies.results.solution_columns`), the case's own columns beside."""
    cols = solution_columns(sol)
    cols.pop("problem", None)              # the case's name of it (the same problem)
    cols.pop("T", None)
    cols["nodes"] = int(case.nodes if case.nodes is not None else sol.nodes)
    if case.pi_tol is not None:          # a column only in the studies that sweep pi_tol
        cols["pi_tol"] = case.pi_tol
    row = _row(case, **cols)
    row.update(values)
    return row


def start_data(sol) -> dict:
    """What a warm-started case needs of a solution: its jet on the breakpoints and midpoints."""
    bp = np.asarray(sol.breakpoints, dtype=float)
    t = np.sort(np.concatenate([bp, 0.5 * (bp[:-1] + bp[1:])]))
    with np.errstate(all="ignore"):
        jet = sol.jet(t)
    return {"backend": sol.backend, "T": float(sol.T), "nodes": int(sol.nodes), "t": t,
            "jet": jet, "message": sol.message}


def solution_from_start(data: dict, problem):
    """A converged :class:`~ocp_toolbox.solution.Solution` rebuilt from :func:`start_data`."""
    from ..hermite import HermiteInterpolant
    from ..solution import Solution
    n = problem.n
    t, z = data["t"], np.asarray(data["jet"])
    q = HermiteInterpolant(5, t, z[:3 * n].reshape(3, n, t.size))
    u = HermiteInterpolant(5, t, z[3 * n:].reshape(3, n, t.size))
    return Solution(backend=data["backend"], problem=problem, status=0,
                    message=f"rebuilt from the start data of {data['backend']}", niter=0,
                    nodes=data["nodes"], t=t, q_traj=q, u_traj=u)


def _error_message(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _solve(case: Case, T: float, start):
    from ..api import solve
    problem = case_problem(case) if T == case.T else case_problem(case).with_boundary(T=T)
    opts = json.loads(case.options or "{}")
    return solve(problem, backend=base_backend(case.backend), nodes=case.nodes_at(T),
                 start=start,
                 pi_tol=case.pi_tol, **opts)


def _continue(case: Case, prev):
    """Continuation in T from ``prev`` to ``case.T`` with the case's step control
    (:func:`ocp_toolbox.continuation.continue_in_T`)."""
    from ..continuation import continue_in_T
    return continue_in_T(lambda T, start: _solve(case, T, start), prev, case.T,
                         case.max_step, case.min_step)


def run_task(task: Task) -> dict:
    """Run the cases of ``task`` in order.

    Returns ``{"rows": [row per pending case], "samples": {case id: {"t", "q", "dq", "u"}},
    "starts": {exported case id: start data or None}, "status": {exported case id: status}}``.
    """
    kind = kind_class(task.kind)
    sols: dict[str, object] = {}          # case_id -> Solution (converged or not)
    status: dict[str, str] = {}           # case_id -> status
    chain_last: dict[str, object] = {}    # chain -> last converged Solution
    chain_stop: dict[str, str] = {}       # chain -> why it stopped
    rows, samples, exported = [], {}, {}
    fails: dict[str, int] = defaultdict(int)   # chain -> consecutive failures (stop_after)
    for case in task.cases:
        if case.stop_after and fails[case.chain] >= case.stop_after:
            row, sol = _row(case, status="skipped", message=(
                f"skipped after {fails[case.chain]} consecutive failures of this series at "
                f"shorter T (stop_after_failures = {case.stop_after})")), None
        else:
            row, sol = _run_case(case, task, sols, status, chain_last, chain_stop)
        status[case.case_id] = row["status"]
        if sol is not None:
            sols[case.case_id] = sol
        if case.chain and case.start == "continuation":
            if sol is not None and sol.converged:
                chain_last[case.chain] = sol
            elif case.chain not in chain_stop:
                chain_stop[case.chain] = (f"continuation chain stopped at T = {case.T:g} s "
                                          f"({row['status']}): {row['message'][:200]}")
        elif case.chain:
            fails[case.chain] = 0 if row["converged"] else fails[case.chain] + 1
        if case.case_id in task.pending:
            arrays = _measure(kind, task, case, sol, sols, row)
            if arrays is None and task.samples and sol is not None and sol.converged:
                t = np.linspace(0.0, sol.T, task.samples)
                arrays = {"t": t, "q": sol.q(t), "dq": sol.dq(t), "u": sol.u(t)}
            if arrays is not None:
                samples[case.case_id] = arrays
            rows.append(row)
        if case.case_id in task.export:
            ok = sol is not None and sol.converged
            exported[case.case_id] = start_data(sol) if ok else None
    return {"rows": rows, "samples": samples, "starts": exported,
            "status": {cid: status[cid] for cid in exported}}


def _measure(kind, task, case, sol, sols, row) -> dict | None:
    """The kind's columns into ``row``; returns the arrays it keeps ("samples"), if any."""
    if sol is None:
        return None
    try:
        ref = sols.get(case.reference) if case.reference else None
        values = dict(kind.measure(case, sol, ref, task.analysis))
        arrays = values.pop("samples", None)
        row.update(values)
        return arrays
    except Exception as exc:   # a measure must not lose the row
        row["message"] = f"{row['message']} [measure failed: {_error_message(exc)}]"
        return None


def _run_case(case, task, sols, status, chain_last, chain_stop):
    start_from = "cold"
    try:
        extra = {}
        if case.warm_from:
            src = sols.get(case.warm_from)
            if src is None and task.starts.get(case.warm_from) is not None:
                src = solution_from_start(task.starts[case.warm_from], case_problem(case))
            if src is None or not src.converged:
                why = status.get(case.warm_from) or task.source_status.get(case.warm_from,
                                                                           "missing")
                return _row(case, status="skipped", message=(
                    f"warm-start source {case.start[5:]} (cold, T = {case.T:g} s) did not "
                    f"converge ({why})")), None
            start = src
            start_from = f"{src.backend} (cold, T={src.T:g})"
        elif case.start == "continuation":
            if case.chain in chain_stop:
                return _row(case, status="skipped", message=chain_stop[case.chain]), None
            prev = chain_last.get(case.chain)
            start = None
            if prev is not None:
                t0 = time.perf_counter()
                run = _continue(case, prev)
                elapsed = time.perf_counter() - t0    # the solves, not the lazy answers below
                sol = run.solution
                extra = {"substeps": run.substeps, "reached_T": run.reached_T,
                         "start_from": f"T={prev.T:g} (continuation)"}
                row = solution_row(case, sol, **extra)
                if not sol.converged:
                    row["message"] = run.stalled + row["message"]
                    row["boundary_error"] = None      # it describes the stalled horizon
                row["continuation_time_s"] = elapsed
                return row, (sol if sol.converged else None)
        else:
            start = None
        sol = _solve(case, case.T, start)
        return solution_row(case, sol, start_from=start_from, **extra), sol
    except Exception as exc:   # noqa: BLE001 - recorded, never raised
        from ..errors import InputError
        st = "unsupported" if isinstance(exc, InputError) else "error"
        return _row(case, status=st, message=_error_message(exc), start_from=start_from), None
