"""What every benchmark family shares: problems and references, timing in alternation, the
machine load, cold caches and CSV output."""
from __future__ import annotations

import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np


ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "studies" / "problems"


def source_revision() -> str:
    """The commit of the measured source: ``git`` at the package's checkout, abbreviated, with
    "+ local changes" when ``ocp_toolbox/`` differs from it (the numbers then belong to no
    commit); "unknown" outside a git checkout or without git."""
    import subprocess

    def git(*args) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        commit = git("rev-parse", "--short=7", "HEAD")
        dirty = git("status", "--porcelain", "--", "ocp_toolbox")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{commit} + local changes" if dirty else commit


def problem(name: str, T: float | None = None):
    """A shipped problem file (``studies/problems/<name>.toml``), at horizon ``T`` if given."""
    from ..config import load_problem
    p = load_problem(PROBLEMS / f"{name}.toml")
    return p if T is None or T == p.T else p.with_horizon(T)


def reference_pi(name: str, T: float) -> float:
    """The independent reference PI of a shipped problem at T (``results/references.csv``:
    scipy's solve_bvp with Richardson, checked by a Hermite–Simpson NLP)."""
    from .. import references
    refs = references.load()
    key = f"{name}-T{T:g}"
    if key not in refs:
        raise KeyError(f"no reference for {key} in {references.DEFAULT_FILE}")
    return refs[key].pi


def rel_error(pi, ref: float) -> float | None:
    return None if pi is None or not np.isfinite(pi) else abs(pi - ref) / abs(ref)


@dataclass
class Outcome:
    """What one timed call returned: convergence, PI, iterations, status, the backend's own
    ``solve_time_s`` (a breakdown of the wall time) and the wall time of the call."""

    converged: bool
    pi: float | None
    iterations: int
    status: str
    solve_time_s: float | None
    wall_s: float = float("nan")
    #: the call ran the globalization's descent (its events say so)
    descended: bool = False


def timed(call: Callable[[], Outcome]) -> Outcome:
    t0 = time.perf_counter()
    out = call()
    out.wall_s = time.perf_counter() - t0
    return out


def quartiles(times, prefix: str = "wall") -> dict:
    """Median and quartiles of ``times`` [s], keys ``median_<prefix>_s``, ``q1_…``, ``q3_…``."""
    t = np.asarray([x for x in times if x is not None], dtype=float)
    if t.size == 0:
        return {f"median_{prefix}_s": None}
    return {f"median_{prefix}_s": float(np.median(t)),
            f"q1_{prefix}_s": float(np.percentile(t, 25)),
            f"q3_{prefix}_s": float(np.percentile(t, 75))}


def alternate(calls: dict, order: list, rounds: int, arguments=None) -> dict:
    """Call ``calls[label](arg)`` in the repeated ``order``, ``rounds`` times; in round k the
    argument is ``arguments[k]`` (None: no argument, a repeated problem). A label may appear
    more than once per round. Returns the Outcomes per label, in call order."""
    out = {label: [] for label in calls}
    for k in range(rounds):
        arg = None if arguments is None else arguments[k]
        for label in order:
            call = calls[label]
            out[label].append(timed(call if arg is None else (lambda: call(arg))))
    return out


class Load:
    """The 1-minute load average at the start and end of each benchmark family: the machine
    may be shared, and a ratio measured in alternation is comparable, an absolute time less."""

    def __init__(self):
        self.families: dict[str, list[float]] = {}
        self.seconds: dict[str, float] = {}

    @contextmanager
    def family(self, name: str):
        before, t0 = os.getloadavg()[0], time.perf_counter()
        try:
            yield
        finally:
            self.families[name] = [before, os.getloadavg()[0]]
            self.seconds[name] = time.perf_counter() - t0

    def record(self) -> dict:
        values = [v for pair in self.families.values() for v in pair]
        return {"cpus": os.cpu_count(), "load_1min": self.families,
                "load_1min_max": max(values) if values else None,
                "family_wall_s": self.seconds}


@contextmanager
def compile_cache(path):
    """The compile cache in directory ``path`` (``OCP_TOOLBOX_CACHE``), with nothing the
    process built before (equations, transcriptions, loaded libraries) and nothing after."""
    old = os.environ.get("OCP_TOOLBOX_CACHE")
    os.environ["OCP_TOOLBOX_CACHE"] = str(path)
    try:
        clear_all()
        yield Path(path)
    finally:
        if old is None:
            os.environ.pop("OCP_TOOLBOX_CACHE")
        else:
            os.environ["OCP_TOOLBOX_CACHE"] = old
        clear_all()


@contextmanager
def empty_compile_cache():
    """Cold conditions: :func:`compile_cache` in a new directory (a detached compile job may
    still be writing into it when the block ends: the directory is then left for the system
    to clean)."""
    with tempfile.TemporaryDirectory(prefix="ocp-bench-", ignore_cleanup_errors=True) as tmp:
        with compile_cache(tmp) as path:
            yield path


def clear_all() -> None:
    """Forget everything the process built (equations, transcriptions, loaded libraries)."""
    from .. import cache
    from ..backends import clear_cache
    clear_cache()
    cache.clear()


def wait_compiled(problem, backend: str, nodes: int, options: dict) -> None:
    """Wait for the background compilers of ``backend``'s transcription: the direct
    backends' stage functions (``wait_compiled``) and the point functions of the optimality
    conditions and of the effort (the indirect backends)."""
    from ..api import transcribe
    from ..equations import optimality_conditions
    tr = transcribe(problem, backend=backend, nodes=nodes, **options)
    if hasattr(tr, "wait_compiled"):
        tr.wait_compiled()
    if backend in ("chfe", "qhfe", "indirect-shooting"):
        oc = optimality_conditions(problem.model, options.get("control_form", "auto"))
        oc.compiled("residual")
        oc.compiled("effort")         # the globalization's and the Jacobi test's library


def fit_slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def options_text(opts: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in opts.items())
