"""``ocp-toolbox solve``: one problem, one backend."""
from __future__ import annotations

import math
import sys

from ..cli import add_problem_arguments, check_backend_name, check_nodes, load_from_args, \
    print_json

NAME = "solve"
HELP = "solve a problem file with one backend"

#: rough cost of one value of a saved plan: the sampled arrays and their temporaries, the text
#: of the CSV (or the npz buffer) and its copy; and the time to evaluate and format it
PLAN_BYTES_PER_VALUE = 100
PLAN_SECONDS_PER_VALUE = 1e-6


def add_arguments(p) -> None:
    add_problem_arguments(p)
    p.add_argument("--backend", help="backend name (default: the file's solver.backend); see "
                                     "'ocp-toolbox backends'")
    p.add_argument("--nodes", type=int, help="a fixed resolution (default: the file's "
                                             "solver.nodes, else --pi-tol's rule)")
    add_pi_tol(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="FILE", help="write q, q̇ and u against t (PNG, PDF, SVG)")
    p.add_argument("--verbose", "-v", action="store_true",
                   help="print every iteration on stderr")
    p.add_argument("--save", metavar="FILE",
                   help="write the plan (t, q, q̇, q̈, u) for hardware or 'track --plan': .csv "
                        "(header row) or .npz, by the file ending")
    p.add_argument("--sample", type=float, metavar="DT",
                   help="sample period of --save, s (default: [controller] sample_time, else "
                        "0.0025)")
    add_allow_large(p)


def add_pi_tol(p) -> None:
    p.add_argument("--pi-tol", type=float, metavar="TOL",
                   help="the relative PI error to meet (1e-12 ... 0.1): the resolution is "
                        "refined until the backend's estimate is below it (default without "
                        "--nodes and without nodes or pi_tol in the file: 1e-6)")


def check_pi_tol_flag(args, backends) -> None:
    """--pi-tol checked (a number in range, and not with a --nodes that sets the accuracy of
    one of ``backends``) before the problem is read."""
    if args.pi_tol is None:
        return
    from ..backends import BACKENDS, accuracy
    from ..errors import InputError
    accuracy.check_pi_tol(args.pi_tol, "--pi-tol", "")
    if args.nodes is not None and any(BACKENDS[b].resolution_option is None for b in backends):
        raise InputError("give --nodes (a fixed resolution) or --pi-tol (the resolution chosen "
                         "to meet it), not both", "--pi-tol")


def add_allow_large(p) -> None:
    p.add_argument("--allow-large", action="store_true",
                   help="run even when a size guard estimates more memory or time than its "
                        "limit (OCP_TOOLBOX_MAX_MEMORY, OCP_TOOLBOX_MAX_SECONDS)")


def check_plan_size(problem, dt: float, source: str, key: str) -> None:
    """Refuse at once a plan of absurd size: T / dt samples of 1 + 4 n columns."""
    from ..guards import check_size
    samples = math.floor(problem.T / dt) + 2
    values = samples * (1 + 4 * problem.n)
    check_size(f"sampling T = {problem.T:g} s every {dt:g} s ({samples:.3g} samples of "
               f"{1 + 4 * problem.n} columns)", memory=values * PLAN_BYTES_PER_VALUE,
               seconds=values * PLAN_SECONDS_PER_VALUE, source=source, key=key)


def _check_outputs(args) -> None:
    """Every output path, before the problem is read and anything is computed."""
    from ..errors import InputError
    from ..io import FIGURE_SUFFIXES, check_output_path
    if args.plot is not None:
        check_output_path(args.plot, FIGURE_SUFFIXES, key="--plot")
    if args.save is not None:
        from ..tracking import PLAN_SUFFIXES, check_plan_path
        check_plan_path(args.save)
        check_output_path(args.save, PLAN_SUFFIXES, key="--save")
    elif args.sample is not None:
        raise InputError("--sample needs --save FILE", "--sample")


def run(args) -> int:
    from ..guards import allow_large
    with allow_large(args.allow_large):
        return _run(args)


def _check_solver_overrides(args, backend: str | None, problem) -> None:
    """Refuse ``--set solver.KEY=…`` (an option of the file's backend, config's [solver]) with a
    ``--backend`` other than the file's: the solve would run without it, silently."""
    from ..backends import BACKENDS
    from ..config import SOLVER_SETTINGS, parse_override
    from ..errors import InputError
    mine = problem.solver.backend
    if backend is None or backend == mine:
        return
    for text in args.overrides:
        key, _ = parse_override(text)
        parts = key.split(".")
        if len(parts) >= 2 and parts[0] == "solver" and parts[1] not in SOLVER_SETTINGS and \
                parts[1] not in BACKENDS:
            rest = ".".join(parts[1:])
            raise InputError(f"solver.{rest} is an option of the file's backend ({mine}), not "
                             f"of --backend {backend}: give --set solver.{backend}.{rest}=… "
                             f"(or --set solver.backend='\"{backend}\"')", "--set", key)


def _run(args) -> int:
    from ..api import solve
    from ..errors import InputError
    backend = check_backend_name(args.backend, "--backend")
    check_nodes(args.nodes)
    _check_outputs(args)
    problem = load_from_args(args)
    _check_solver_overrides(args, backend, problem)
    check_pi_tol_flag(args, [backend or problem.solver.backend])
    if args.save:
        from ..tracking import sample_time_of
        if args.sample is not None:
            if not (0 < args.sample <= problem.T):
                raise InputError(f"expected a sample period 0 < DT <= T = {problem.T:g} s, got "
                                 f"{args.sample:g}", "--sample")
            check_plan_size(problem, args.sample, args.save, "--sample")
        else:
            dt = sample_time_of(problem)
            if dt > problem.T:
                raise InputError(f"expected a sample period <= T = {problem.T:g} s for --save, "
                                 f"got {dt:g}", problem.source, "controller.sample_time")
            check_plan_size(problem, dt, problem.source, "controller.sample_time")
    callback = None
    if args.verbose:
        def callback(info):
            fields = "  ".join(f"{k} {v:.3e}" if isinstance(v, float) else f"{k} {v}"
                               for k, v in info.items())
            print(fields, file=sys.stderr)
    sol = solve(problem, backend=backend, nodes=args.nodes, callback=callback,
                pi_tol=args.pi_tol)
    if args.save:
        from ..tracking import sample_time_of, save_plan
        if sol.converged:
            dt = args.sample if args.sample is not None else sample_time_of(problem)
            save_plan(sol, args.save, dt)
        else:
            print(f"ocp-toolbox: not converged ({sol.status_name}); {args.save} not written",
                  file=sys.stderr)
    if args.plot:
        from ..plotting import plot_solutions
        plot_solutions([sol], args.plot)
    if args.json:
        print_json(sol.to_dict())
    else:
        print(sol.summary())
    return 0 if sol.converged else 1
