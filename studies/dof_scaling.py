"""Cost of the optimality conditions (10) as the number of joints n grows, and the speed of a CHFE
solve as the user pays it.

**Scaling** (default). The covariant form needs the Christoffel symbols and the Riemann tensor
explicitly (n³ and n⁴ components); the Euler–Lagrange form needs neither and, for URDF robots,
is built on the recursive Newton–Euler algorithm (see :mod:`ocp_toolbox.equations`). For each
robot and form this measures, in a fresh Python process (cold caches, so the build is timed from
scratch):

* ``t_equations_s``  building the symbolic expressions (``OptimalityConditions(model, form)``);
* ``t_functions_s``  creating the CasADi functions ``residual`` and ``residual_jacobian`` (the
  Jacobian of the point residual with respect to the jet, which CHFE/QHFE evaluate);
* their sizes: ``Function.n_instructions()`` (and ``n_nodes()`` of the Jacobian), plus M(q)'s;
* a CHFE solve of the robot's problem file at ``--nodes`` elements: the transcription build time
  (the equations are already built), the solve time, iterations, status and PI.

Cases: one_link (n = 1), two_link and two_link_urdf (n = 2, analytic and from the URDF),
ur5:3 .. ur5:5 (the first k joints of ur5.toml's UR5, the others locked at ur5.toml's start
values, the boundary values truncated) and ur5 (n = 6). A run that exceeds ``--timeout`` seconds
is recorded with status "timeout". Times are the minimum over ``--repeat`` (default 3) builds
and solves (the build of a fresh, uncached ``OptimalityConditions``; the CHFE transcription build
is timed once). CasADi functions are interpreted (``OCP_TOOLBOX_JIT=0``) unless ``--jit`` is
given, so that the numbers do not depend on a C compiler or on the compiled-code cache.

**Speed** (``--speed``, :func:`speed`). End-to-end wall time of ``ocp_toolbox.solve`` (CHFE,
``--nodes`` elements, default 60, T = ``--T``, default 1 s, the problem's default form) for
one_link, two_link, ur5_arm3 (3 joints) and ur5 (6 joints), each in three fresh processes:

* ``cold``: an empty compile cache (``OCP_TOOLBOX_CACHE`` a new directory): the first solve
  (``t_first_s``, interpreted while the compiler runs), the time until the compiled code is in
  use (``t_build_empty_cache_s``, from the start of the first solve; the compiler runs in a
  background thread), then ``--repeat`` solves with the compiled code (``t_solve_median_s``,
  ``t_solve_min_s``, and the backend's own ``solve_time_s`` median, ``t_newton_median_s``);
* ``disk``: the same, now filled, cache in a new process: the first solve
  (``t_first_disk_cache_s``), which loads the compiled code without compiling;
* ``interpreted``: ``OCP_TOOLBOX_JIT=0``, the machine without a compiler: the median of
  ``--repeat`` solves after one warm-up (``t_interpreted_median_s``).

**Compiler flags** (``--flags``, :func:`compile_flags`): gcc's time and the evaluation time of
the point Jacobian at -O0, -O1 and -O2 (the figures quoted in :mod:`ocp_toolbox.codegen`).

The load average before and after each case is recorded (``load_1min``): the machine may be
shared, so medians over many repeats are reported, and figures are comparable within one run.

Usage::

    python studies/dof_scaling.py                  # writes results/dof_scaling/dof_scaling.csv
    python studies/dof_scaling.py --cases ur5 --forms covariant --timeout 1200
    python studies/dof_scaling.py --speed --repeat 41 --out /tmp/speed     # writes speed.csv
    python studies/dof_scaling.py --flags --out /tmp/speed        # writes compile_flags.csv

The CSVs are written atomically (:func:`ocp_toolbox.io.write_text`); the table is also printed.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "studies" / "problems"
CASES = ("one_link", "two_link", "two_link_urdf", "ur5:3", "ur5:4", "ur5:5", "ur5")
FORMS = ("covariant", "euler_lagrange")
UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
COLUMNS = ("case", "n", "form", "status", "pi", "niter", "nodes", "t_equations_s",
           "t_functions_s", "t_chfe_build_s", "t_chfe_solve_s", "M_instructions",
           "residual_instructions", "jacobian_instructions", "jacobian_nodes", "jit")
SPEED_CASES = ("one_link", "two_link", "ur5_arm3", "ur5")
SPEED_COLUMNS = ("case", "n", "form", "nodes", "T", "status", "niter", "pi", "repeats",
                 "t_solve_median_s", "t_solve_min_s", "t_newton_median_s", "t_first_s",
                 "t_build_empty_cache_s", "compile_s", "t_first_disk_cache_s",
                 "t_interpreted_median_s", "t_interpreted_newton_median_s",
                 "jacobian_instructions", "bundle_instructions", "jit", "jit_disk",
                 "load_1min_before",
                 "load_1min_after")


def load_case(case: str):
    """The problem of a case name (see the module docstring)."""
    from ocp_toolbox.config import load_problem, problem_from_dict, read_toml
    if not case.startswith("ur5:"):
        return load_problem(PROBLEMS / f"{case}.toml")
    k = int(case.split(":")[1])
    path = PROBLEMS / "ur5.toml"
    data = read_toml(path)
    b = data["boundary"]
    data["robot"]["joints"] = list(UR5_JOINTS[:k])
    data["robot"]["locked"] = {name: b["q0"][i] for i, name in enumerate(UR5_JOINTS) if i >= k}
    for key in ("q0", "v0", "qT", "vT"):
        b[key] = b[key][:k]
    return problem_from_dict(data, source=f"{path} (first {k} joints)", base_dir=path.parent,
                             name=f"ur5_{k}")


def worker(case: str, form: str, nodes: int, repeat: int) -> dict:
    """One measurement (run in its own process by :func:`main`); times are the minimum over
    ``repeat`` builds / solves, which filters the noise of a shared machine."""
    import casadi as ca
    import ocp_toolbox as ot
    from ocp_toolbox.equations import OptimalityConditions, optimality_conditions

    problem = load_case(case)
    model = problem.model
    t_eq, t_fun = [], []
    for _ in range(repeat):      # uncached instances: each one is a build from scratch
        t0 = time.perf_counter()
        oc = OptimalityConditions(model, form)
        t1 = time.perf_counter()
        res, jac = oc.residual, oc.residual_jacobian
        t_eq.append(t1 - t0)
        t_fun.append(time.perf_counter() - t1)
    mfun = ca.Function("M", [oc.q_sym], [oc.geometry.M])
    optimality_conditions(model, form)           # the cached instance CHFE uses
    sols = [ot.solve(problem, backend="chfe", nodes=nodes, control_form=form)
            for _ in range(repeat)]              # the first builds the transcription
    sol = sols[0]
    return {
        "case": case, "n": model.dof, "form": oc.form, "status": sol.status_name,
        "pi": sol.pi, "niter": sol.niter, "nodes": nodes,
        "t_equations_s": min(t_eq), "t_functions_s": min(t_fun),
        "t_chfe_build_s": sol.build_time_s,
        "t_chfe_solve_s": min(s.solve_time_s for s in sols),
        "M_instructions": mfun.n_instructions(), "residual_instructions": res.n_instructions(),
        "jacobian_instructions": jac.n_instructions(), "jacobian_nodes": jac.n_nodes(),
        "jit": os.environ.get("OCP_TOOLBOX_JIT", "1"),
    }


def measure(case: str, form: str, nodes: int, timeout: float, jit: bool, repeat: int) -> dict:
    env = dict(os.environ)
    if not jit:
        env["OCP_TOOLBOX_JIT"] = "0"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", case, form,
           "--nodes", str(nodes), "--repeat", str(repeat)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                             cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"case": case, "form": form, "status": f"timeout (> {timeout:g} s)",
                "nodes": nodes, "jit": env.get("OCP_TOOLBOX_JIT", "1")}
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["?"])[-1]
        return {"case": case, "form": form, "status": f"error: {last}", "nodes": nodes}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _timed_solves(problem, nodes: int, repeats: int) -> tuple[list, list, object]:
    import ocp_toolbox as ot
    walls, newton, sol = [], [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = ot.solve(problem, backend="chfe", nodes=nodes)
        walls.append(time.perf_counter() - t0)
        newton.append(sol.solve_time_s)
    return walls, newton, sol


def speed_worker(case: str, mode: str, nodes: int, T: float, repeats: int) -> dict:
    """One process of :func:`speed`: ``mode`` is "cold", "disk" or "interpreted"."""
    import ocp_toolbox as ot
    from ocp_toolbox.equations import optimality_conditions
    problem = load_case(case).with_horizon(T)
    oc = optimality_conditions(problem.model)
    t0 = time.perf_counter()
    first = ot.solve(problem, backend="chfe", nodes=nodes)
    row = {"t_first_s": time.perf_counter() - t0, "jit_first": first.info.get("jit")}
    if mode == "disk":
        return row
    if mode == "cold":
        # wait for both background compilers: the Newton system's functions and the
        # effort's (the Jacobi test of the default globalization)
        oc.compiled("residual_jacobian")
        oc.compiled("effort_derivatives")
        row["t_build_empty_cache_s"] = time.perf_counter() - t0
        row["compile_s"] = oc.compile_seconds()
    ot.solve(problem, backend="chfe", nodes=nodes)   # warm-up: the evaluators in use
    walls, newton, sol = _timed_solves(problem, nodes, repeats)
    row.update({"case": case, "n": problem.n, "form": sol.info.get("control_form"),
                "nodes": nodes, "T": T, "status": sol.status_name, "niter": sol.niter,
                "pi": sol.pi, "repeats": repeats, "t_solve_median_s": statistics.median(walls),
                "t_solve_min_s": min(walls), "t_newton_median_s": statistics.median(newton),
                "jacobian_instructions": oc.residual_jacobian.n_instructions(),
                "bundle_instructions": sum(getattr(oc, h).n_instructions() for h in oc.HOT),
                "jit": sol.info.get("jit")})
    return row


def _run_worker(args: list, env: dict, timeout: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), *args]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                             cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"status": f"timeout (> {timeout:g} s)"}
    if out.returncode != 0:
        return {"status": f"error: {(out.stderr.strip().splitlines() or ['?'])[-1]}"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def speed(cases=SPEED_CASES, nodes: int = 60, T: float = 1.0, repeats: int = 41,
          timeout: float = 900.0) -> list[dict]:
    """End-to-end CHFE ``ocp_toolbox.solve`` times per case (module docstring, **Speed**):
    one row per case with the compiled median, the build on an empty cache, the first solve
    from the disk cache and the interpreted median. Each measurement runs in its own process."""
    rows = []
    for case in cases:
        load0 = os.getloadavg()[0]
        with tempfile.TemporaryDirectory(prefix="ocp-speed-") as tmp:
            env = dict(os.environ, OCP_TOOLBOX_CACHE=tmp, OCP_TOOLBOX_JIT="1")
            args = ["--speed-worker", case, "{mode}", "--nodes", str(nodes), "--T", str(T),
                    "--repeat", str(repeats)]
            run = {mode: _run_worker([a.format(mode=mode) for a in args],
                                     env if mode != "interpreted" else
                                     dict(env, OCP_TOOLBOX_JIT="0"), timeout)
                   for mode in ("cold", "disk", "interpreted")}
        row = dict(run["cold"])
        row.update(t_first_disk_cache_s=run["disk"].get("t_first_s"),
                   jit_disk=run["disk"].get("jit_first"),
                   t_interpreted_median_s=run["interpreted"].get("t_solve_median_s"),
                   t_interpreted_newton_median_s=run["interpreted"].get("t_newton_median_s"),
                   load_1min_before=load0, load_1min_after=os.getloadavg()[0])
        row.setdefault("case", case)
        rows.append(row)
        print("  ".join(f"{k}={_fmt(row.get(k))}" for k in SPEED_COLUMNS if k in row), flush=True)
    return rows


FLAG_COLUMNS = ("case", "function", "instructions", "flags", "t_compile_s", "t_eval_s", "points")


def compile_flags(case: str = "ur5", levels=("-O0", "-O1", "-O2"), points: int = 120,
                  repeats: int = 41) -> list[dict]:
    """gcc's time and the speed of the code per optimization level, for the point Jacobian of
    ``case`` (the figures of :mod:`ocp_toolbox.codegen`'s docstring): compile time of its C
    file alone, and the median time of one evaluation at ``points`` points (a mapped call)."""
    import casadi as ca
    import numpy as np
    from ocp_toolbox.codegen import compiler
    from ocp_toolbox.equations import optimality_conditions
    fun = optimality_conditions(load_case(case).model).residual_jacobian
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("rj.c", {"with_header": False})
        gen.add(fun)
        gen.generate(tmp + os.sep)
        for level in levels:
            lib = Path(tmp, f"rj{level}.so")
            t0 = time.perf_counter()
            subprocess.run([compiler(), level, "-fPIC", "-shared", str(Path(tmp, "rj.c")), "-o",
                            str(lib), "-lm"], check=True)
            t_compile = time.perf_counter() - t0
            mapped = ca.external(fun.name(), str(lib)).map(points)
            z = np.random.default_rng(0).uniform(-1, 1, (fun.nnz_in(0), points))
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                mapped(z)
                times.append(time.perf_counter() - t0)
            rows.append({"case": case, "function": fun.name(),
                         "instructions": fun.n_instructions(), "flags": level,
                         "t_compile_s": t_compile, "t_eval_s": statistics.median(times),
                         "points": points})
            print("  ".join(f"{k}={_fmt(rows[-1][k])}" for k in FLAG_COLUMNS), flush=True)
    return rows


def _write(rows: list[dict], columns, path: Path) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k)) for k in columns})
    from ocp_toolbox.io import write_text
    write_text(path, buf.getvalue())
    print(f"wrote {path}")


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.10g}" if abs(value) >= 1 else f"{value:.4g}"
    return "" if value is None else str(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=None,
                    help=f"default: {' '.join(CASES)} (with --speed: {' '.join(SPEED_CASES)})")
    ap.add_argument("--forms", nargs="+", default=list(FORMS), choices=FORMS)
    ap.add_argument("--nodes", type=int, default=None,
                    help="CHFE elements (default 40; with --speed 60)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run (default 900)")
    ap.add_argument("--repeat", type=int, default=None,
                    help="builds and solves per run; the minimum time is kept (default 3); with "
                         "--speed the solves of which the median is taken (default 41)")
    ap.add_argument("--jit", action="store_true", help="allow compiled CasADi functions")
    ap.add_argument("--speed", action="store_true", help="the end-to-end speed benchmark")
    ap.add_argument("--T", type=float, default=1.0, help="with --speed: the horizon (default 1)")
    ap.add_argument("--flags", action="store_true",
                    help="gcc time and code speed at -O0, -O1, -O2 (the first --cases, ur5)")
    ap.add_argument("--out", default=str(ROOT / "results" / "dof_scaling"),
                    help="output directory (default results/dof_scaling)")
    ap.add_argument("--worker", nargs=2, metavar=("CASE", "FORM"), help=argparse.SUPPRESS)
    ap.add_argument("--speed-worker", nargs=2, metavar=("CASE", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.speed_worker:
        print(json.dumps(speed_worker(*args.speed_worker, args.nodes or 60, args.T,
                                      args.repeat or 41)))
        return 0
    if args.worker:
        print(json.dumps(worker(*args.worker, args.nodes or 40, args.repeat or 3)))
        return 0
    if args.flags:
        rows = compile_flags((args.cases or ["ur5"])[0], repeats=args.repeat or 41)
        _write(rows, FLAG_COLUMNS, Path(args.out) / "compile_flags.csv")
        return 0
    if args.speed:
        rows = speed(args.cases or SPEED_CASES, args.nodes or 60, args.T, args.repeat or 41,
                     args.timeout)
        _write(rows, SPEED_COLUMNS, Path(args.out) / "speed.csv")
        return 0
    rows = []
    for case in args.cases or CASES:
        for form in args.forms:
            row = measure(case, form, args.nodes or 40, args.timeout, args.jit, args.repeat or 3)
            rows.append(row)
            print("  ".join(f"{k}={_fmt(row.get(k))}" for k in COLUMNS if k in row), flush=True)
    _write(rows, COLUMNS, Path(args.out) / "dof_scaling.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
