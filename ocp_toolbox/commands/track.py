"""``ocp-toolbox track``: plan, then simulate the closed loop of Section V (see
:mod:`ocp_toolbox.tracking`).

    ocp-toolbox track PROBLEM.toml [--backend B] [--nodes N] [--set KEY=VALUE]... [--plan FILE]
                      [--json] [--plot FILE]
    ocp-toolbox track --study STUDY.toml [--out DIR] [--json]

Exit status: 0 simulated, 1 the planner did not converge (or the integrator failed), 2 bad input
(also a ``--plot`` path that cannot be written, a plan for another horizon, a
``[controller] sample_time`` longer than T, or a number of samples that would be absurd: all
refused before computing), 130/143 when a ``--study`` is interrupted.
"""
from __future__ import annotations

import sys

from ..cli import load_from_args, print_json

NAME = "track"
HELP = "simulate the closed-loop tracking of an optimal motion (Section V)"


def add_arguments(p) -> None:
    p.add_argument("problem", metavar="PROBLEM.toml", nargs="?",
                   help="problem file with [controller] (kp, kv, ...) and optionally [plant]")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key with a TOML value, e.g. --set plant.coulomb="
                        "'[1.5, 0.5]' --set controller.friction_compensation=true (repeatable)")
    p.add_argument("--backend", help="planner backend (default: the file's solver.backend)")
    p.add_argument("--nodes", type=int, help="planner resolution (default: the file's)")
    p.add_argument("--plan", metavar="FILE",
                   help="track a plan saved by 'ocp-toolbox solve --save' (.csv or .npz) "
                        "instead of solving")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="FILE",
                   help="write Fig. 9's panels: q_h vs q, torques with and without friction "
                        "compensation vs u_h")
    p.add_argument("--study", metavar="STUDY.toml",
                   help="run a tracking study file (kind = experiments | disturbance | "
                        "friction_model), e.g. studies/experiments.toml")
    p.add_argument("--out", metavar="DIR", help="output directory of --study (default: the "
                                                "study file's 'out')")


def _run_study(args) -> int:
    from .. import tracking
    from ..errors import InputError
    from ..studies.runner import StudyInterrupted
    if args.problem or args.plan or args.plot:
        raise InputError("--study runs a study file on its own; give no PROBLEM.toml, "
                         "--plan or --plot with it", "--study")
    try:
        out = tracking.run_study(args.study, out_dir=args.out)
    except StudyInterrupted as exc:
        print(f"ocp-toolbox: {exc}", file=sys.stderr)
        return exc.exit_status
    if args.json:
        print_json({"kind": out["kind"], "converged": out["converged"],
                    "files": out["files"], "rows": out["rows"]})
    else:
        for row in out["rows"]:
            print("  ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}"
                            for k, v in row.items() if k != "message"))
        print("wrote " + ", ".join(out["files"]))
    return 0 if out["converged"] else 1


def run(args) -> int:
    from .. import tracking
    from ..errors import InputError
    from ..io import FIGURE_SUFFIXES, check_output_path
    if args.study:
        return _run_study(args)
    if not args.problem:
        raise InputError("expected PROBLEM.toml (or --study STUDY.toml)", "track")
    from ..cli import check_backend_name
    check_backend_name(args.backend, "--backend")
    if args.nodes is not None and args.nodes < 1:
        raise InputError(f"expected an integer >= 1, got {args.nodes}", "--nodes")
    if args.plot:       # a path that cannot be written is bad input: refuse before computing
        check_output_path(args.plot, FIGURE_SUFFIXES, key="--plot")
    problem = load_from_args(args)
    # check the plant and controller tables before spending time on the planner
    plant = tracking.Plant.from_problem(problem)
    controller = tracking.Controller.from_problem(problem, plant)
    plan = None
    if args.plan:
        for flag, value in (("--backend", args.backend), ("--nodes", args.nodes)):
            if value is not None:
                raise InputError(f"{flag} sets the planner, and --plan takes a plan instead of "
                                 "planning: give one or the other", flag)
        plan = tracking.load_plan(args.plan, n=problem.n)
        tracking.check_plan_fits(plan, problem)
    sol, res = tracking.track(problem, plan=plan, backend=args.backend, nodes=args.nodes,
                              plant=plant, controller=controller)
    if res is None:
        msg = f"the planner did not converge ({sol.status_name}): {sol.message}"
        if args.json:
            d = sol.to_dict()
            d.update(simulated=False, planner_message=sol.message)
            print_json(d)
        else:
            print(sol.summary())
        print(f"ocp-toolbox: {msg}; nothing tracked", file=sys.stderr)
        return 1
    if args.plot:
        tracking.plot_tracking([res], args.plot, [problem.name])
    if args.json:
        d = res.to_dict()
        if sol is not None:
            d.update(backend=sol.backend, nodes=sol.nodes, planner_status=sol.status_name,
                     planner_iterations=sol.niter)
        print_json(d)
    else:
        if sol is not None:
            print(sol.summary())
        print(res.summary())
    return 0 if res.ok else 1
