"""``ocp-toolbox solve``: one problem, one backend."""
from __future__ import annotations

import sys

from ..cli import add_problem_arguments, load_from_args, print_json

NAME = "solve"
HELP = "solve a problem file with one backend"


def add_arguments(p) -> None:
    add_problem_arguments(p)
    p.add_argument("--backend", help="backend name (default: the file's solver.backend); see "
                                     "'ocp-toolbox backends'")
    p.add_argument("--nodes", type=int, help="resolution (default: the file's solver.nodes)")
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


def run(args) -> int:
    from ..api import solve
    from ..errors import InputError
    problem = load_from_args(args)
    if args.save:
        from ..tracking import check_plan_path
        check_plan_path(args.save)          # a bad ending is bad input: fail before solving
        if args.sample is not None and not (0 < args.sample <= problem.T):
            raise InputError(f"expected a sample period 0 < DT <= T = {problem.T:g} s, got "
                             f"{args.sample:g}", "--sample")
    elif args.sample is not None:
        raise InputError("--sample needs --save FILE", "--sample")
    if args.nodes is not None and args.nodes < 1:
        raise InputError(f"expected an integer >= 1, got {args.nodes}", "--nodes")
    callback = None
    if args.verbose:
        def callback(info):
            fields = "  ".join(f"{k} {v:.3e}" if isinstance(v, float) else f"{k} {v}"
                               for k, v in info.items())
            print(fields, file=sys.stderr)
    sol = solve(problem, backend=args.backend, nodes=args.nodes, callback=callback)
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
