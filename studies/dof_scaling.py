"""Cost of the optimality conditions (10) as the number of joints n grows, for both forms of (10b).

The covariant form needs the Christoffel symbols and the Riemann tensor explicitly (n³ and n⁴
components); the Euler–Lagrange form needs neither (see :mod:`ocp_toolbox.equations`). For each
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
is timed once).

CasADi functions are interpreted (``OCP_TOOLBOX_JIT=0``) unless ``--jit`` is given, so that the
numbers do not depend on a C compiler or on the compiled-code cache.

Usage::

    python studies/dof_scaling.py                  # writes results/dof_scaling/dof_scaling.csv
    python studies/dof_scaling.py --cases ur5 --forms covariant --timeout 1200

The CSV is written atomically (:func:`ocp_toolbox.io.write_text`); the table is also printed.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import subprocess
import sys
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


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.10g}" if abs(value) >= 1 else f"{value:.4g}"
    return "" if value is None else str(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--forms", nargs="+", default=list(FORMS), choices=FORMS)
    ap.add_argument("--nodes", type=int, default=40, help="CHFE elements (default 40)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run (default 900)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="builds and solves per run; the minimum time is kept (default 3)")
    ap.add_argument("--jit", action="store_true", help="allow compiled CasADi functions")
    ap.add_argument("--out", default=str(ROOT / "results" / "dof_scaling"),
                    help="output directory (default results/dof_scaling)")
    ap.add_argument("--worker", nargs=2, metavar=("CASE", "FORM"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(*args.worker, args.nodes, args.repeat)))
        return 0
    rows = []
    for case in args.cases:
        for form in args.forms:
            row = measure(case, form, args.nodes, args.timeout, args.jit, args.repeat)
            rows.append(row)
            print("  ".join(f"{k}={_fmt(row.get(k))}" for k in COLUMNS if k in row), flush=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k)) for k in COLUMNS})
    from ocp_toolbox.io import write_text
    out = Path(args.out) / "dof_scaling.csv"
    write_text(out, buf.getvalue())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
