"""What the first call costs: the build in a fresh process state, ``ocp-toolbox solve --json``
as a process (warm disk cache, empty compile cache), and the n-DOF speed in fresh processes
(``studies/dof_scaling.py``'s :func:`speed`: the 6-joint UR5 targets)."""
from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from .common import PROBLEMS, ROOT, clear_all, compile_cache, empty_compile_cache, problem
from .methods import BY_LABEL


def build_times() -> dict:
    """two_link: cold build (empty compile cache) and a second solve in the same process."""
    from ..api import solve
    from ..equations import optimality_conditions
    two = problem("two_link", 1.0)
    with empty_compile_cache():
        first = solve(two, backend="chfe", nodes=60)
        oc = optimality_conditions(two.model)
        oc.compiled("residual")                      # wait for the background compiler
        compile_s = oc.compile_seconds()
        second = solve(two.with_horizon(2.0), backend="chfe", nodes=60)
        clear_all()
        warm_disk = solve(two, backend="chfe", nodes=60)
    return {"build_cold_s": first.build_time_s, "background_compile_s": compile_s,
            "jit_second_solve": second.info.get("jit"),
            "build_second_solve_s": second.build_time_s,
            "second_solve_reused": bool(second.info.get("reused_transcription")),
            "build_with_disk_cache_s": warm_disk.build_time_s, "jit": first.info.get("jit")}


@contextlib.contextmanager
def _this_code_first():
    """Child processes import this checkout's ocp_toolbox (``PYTHONPATH``), as the bench does."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([old] if old else []))
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = old


def _process(args: list, cache: str, timeout: float = 600.0) -> dict:
    """Wall time of one ``python args...`` process with ``OCP_TOOLBOX_CACHE = cache``, and the
    JSON object it printed last (if any)."""
    env = dict(os.environ, OCP_TOOLBOX_CACHE=cache)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=timeout)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["?"])[-1]
        return {"wall_s": wall, "error": f"exit {out.returncode}: {last}"}
    try:
        return {"wall_s": wall, "json": json.loads(out.stdout)}
    except ValueError:
        return {"wall_s": wall}


def cli_first_call(quick: bool, nodes: int = 25, repeats: int | None = None) -> list[dict]:
    """``ocp-toolbox solve two_link.toml --backend chfe --nodes N --json`` as a process
    (``python -m ocp_toolbox.cli``, cold process), with the compile cache filled (the
    user's second session) and empty (the first session: the compiler runs in a background
    thread and the first solve is interpreted); and ``python -c "import ocp_toolbox"`` (the
    process start and the imports, a breakdown). Median wall time of ``repeats`` processes
    (5; quick 1)."""
    repeats = repeats or (1 if quick else 5)
    two = problem("two_link", 1.0)
    solve_args = ["-m", "ocp_toolbox.cli", "solve", str(PROBLEMS / "two_link.toml"),
                  "--backend", "chfe", "--nodes", str(nodes), "--json"]
    modes = {"import only": ["-c", "import ocp_toolbox"],
             "solve --json, warm disk cache": solve_args,
             "solve --json, empty compile cache": solve_args}
    rows = []
    with _this_code_first(), tempfile.TemporaryDirectory(prefix="ocp-bench-disk-",
                                                         ignore_cleanup_errors=True) as disk:
        with compile_cache(disk):
            BY_LABEL["chfe"].caller(two, nodes, {})      # compiles into the new cache
        for mode, args in modes.items():
            runs = []
            for _ in range(repeats):
                if "empty" in mode:
                    with tempfile.TemporaryDirectory(prefix="ocp-bench-empty-",
                                                     ignore_cleanup_errors=True) as empty:
                        runs.append(_process(args, empty))
                else:
                    runs.append(_process(args, disk))
            js = runs[-1].get("json") or {}
            rows.append({"mode": mode, "command": "python " + " ".join(
                             a if " " not in a else repr(a) for a in args),
                         "processes": repeats,
                         "median_wall_s": float(np.median([r["wall_s"] for r in runs])),
                         "min_wall_s": float(min(r["wall_s"] for r in runs)),
                         "status": runs[-1].get("error") or js.get("status", "ok"),
                         "pi": js.get("pi"), "build_time_s": js.get("build_time_s"),
                         "solve_time_s": js.get("solve_time_s")})
    return rows


def _dof_scaling():
    """``studies/dof_scaling.py`` as a module (it is a script, not part of the package)."""
    path = ROOT / "studies" / "dof_scaling.py"
    spec = importlib.util.spec_from_file_location("ocp_bench_dof_scaling", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def dof_speed(quick: bool, repeats: int | None = None) -> list[dict]:
    """CHFE end-to-end against n in fresh processes (:func:`studies.dof_scaling.speed`):
    one_link, two_link, ur5_arm3 and the 6-joint UR5 at N = 60, T = 1 (41 solves each;
    quick: one_link at N = 10, 2 solves), each with the compiled median, the build on an
    empty compile cache, the first solve from the disk cache and the interpreted median
    (``OCP_TOOLBOX_JIT=0``: the machine without a compiler)."""
    mod = _dof_scaling()
    with _this_code_first(), contextlib.redirect_stdout(sys.stderr):   # its progress lines
        if quick:
            return mod.speed(cases=("one_link",), nodes=10, repeats=repeats or 2, timeout=300.0)
        return mod.speed(repeats=repeats or 41)
