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

import math
import time
import traceback
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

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


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _row(case: Case, **values) -> dict:
    row = {"problem": case.problem, "backend": case.backend, "T": case.T, "nodes": case.nodes,
           "start": case.start, "qT": case.qT, "overrides": case.overrides, "role": case.role,
           "group": case.group, "case_id": case.case_id, "converged": False, "iterations": None,
           "substeps": None, "reached_T": None, "start_from": "", "message": ""}
    row.update(values)
    return row


def solution_row(case: Case, sol, **values) -> dict:
    m = sol.metrics or {}
    row = _row(case, status=sol.status_name, converged=sol.converged, pi=_num(sol.pi),
               f_m=_num(sol.f_m), f_c=_num(sol.f_c), iterations=int(sol.niter),
               solve_time_s=float(sol.solve_time_s), build_time_s=float(sol.build_time_s),
               boundary_error=_num(m.get("boundary_error")),
               rms_torque=_num(m.get("rms_torque")) if sol.converged else None,
               message=sol.message,
               nodes=int(case.nodes if case.nodes is not None else sol.nodes))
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
                    nodes=data["nodes"], t=t, q_traj=q, u_traj=u,
                    metrics={"rebuilt": True})


def _error_message(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _solve(case: Case, T: float, start):
    from ..api import solve
    import json
    problem = case_problem(case) if T == case.T else case_problem(case).with_boundary(T=T)
    opts = json.loads(case.options or "{}")
    return solve(problem, backend=case.backend, nodes=case.nodes_at(T), start=start, **opts)


def _continue(case: Case, prev):
    """Natural-parameter continuation in T from ``prev`` to ``case.T`` with step halving.

    Returns (solution, substeps, reached_T, message_prefix). The step starts at ``max_step``
    (default: the whole way) and is halved after a failure until it would fall below
    ``min_step`` (default: no halving); after a success it doubles, but never beyond half the
    last step that failed (retrying a step size that just failed wastes a full solve)."""
    target = case.T
    T_cur, cur = prev.T, prev
    max_step = case.max_step or abs(target - T_cur)
    min_step = case.min_step or max_step
    step, substeps, cap = max_step, 0, max_step
    direction = 1.0 if target > T_cur else -1.0
    while True:
        remaining = abs(target - T_cur)
        last = remaining <= step * (1 + 1e-9)
        T_try = target if last else round(T_cur + direction * step, 12)
        sol = _solve(case, T_try, cur)
        if sol.converged:
            if last:
                return sol, substeps, target, ""
            cur, T_cur = sol, T_try
            substeps += 1
            step = min(cap, 2 * step)
            continue
        step /= 2
        cap = step
        if step < min_step * (1 - 1e-9):
            stalled = (f"continuation from T = {prev.T:g} s stalled at T = {T_try:.6g} s "
                       f"(last converged T = {T_cur:.6g} s, step {2 * step:.3g} s, min_step "
                       f"{min_step:g} s): ") if (case.min_step or substeps) else ""
            return sol, substeps, T_cur, stalled


def run_task(task: Task) -> dict:
    """Run the cases of ``task`` in order.

    Returns ``{"rows": [row per pending case], "samples": {case id: {"t", "q", "dq", "u"}},
    "starts": {exported case id: start data or None}, "status": {exported case id: status}}``.
    """
    from . import kinds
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
            try:
                if sol is not None:
                    ref = sols.get(case.reference) if case.reference else None
                    row.update(kinds.measure(task.kind, task.analysis, case, sol, ref))
            except Exception as exc:   # a measure must not lose the row
                row["message"] = f"{row['message']} [measure failed: {_error_message(exc)}]"
            if task.samples and sol is not None and sol.converged:
                t = np.linspace(0.0, sol.T, task.samples)
                samples[case.case_id] = {"t": t, "q": sol.q(t), "dq": sol.dq(t), "u": sol.u(t)}
            rows.append(row)
        if case.case_id in task.export:
            ok = sol is not None and sol.converged
            exported[case.case_id] = start_data(sol) if ok else None
    return {"rows": rows, "samples": samples, "starts": exported,
            "status": {cid: status[cid] for cid in exported}}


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
                sol, sub, reached, prefix = _continue(case, prev)
                extra = {"substeps": sub, "reached_T": reached,
                         "start_from": f"T={prev.T:g} (continuation)"}
                row = solution_row(case, sol, **extra)
                if not sol.converged:
                    row["message"] = prefix + row["message"]
                    row["boundary_error"] = None      # it describes the stalled horizon
                row["continuation_time_s"] = time.perf_counter() - t0
                return row, (sol if sol.converged else None)
        else:
            start = None
        sol = _solve(case, case.T, start)
        return solution_row(case, sol, start_from=start_from, **extra), sol
    except Exception as exc:   # noqa: BLE001 - recorded, never raised
        from ..errors import InputError
        st = "unsupported" if isinstance(exc, InputError) else "error"
        return _row(case, status=st, message=_error_message(exc), start_from=start_from), None
