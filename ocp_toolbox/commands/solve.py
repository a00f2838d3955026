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


def run(args) -> int:
    from ..api import solve
    from ..errors import InputError
    problem = load_from_args(args)
    if args.nodes is not None and args.nodes < 1:
        raise InputError(f"expected an integer >= 1, got {args.nodes}", "--nodes")
    callback = None
    if args.verbose:
        def callback(info):
            fields = "  ".join(f"{k} {v:.3e}" if isinstance(v, float) else f"{k} {v}"
                               for k, v in info.items())
            print(fields, file=sys.stderr)
    sol = solve(problem, backend=args.backend, nodes=args.nodes, callback=callback)
    if args.plot:
        from ..plotting import plot_solutions
        plot_solutions([sol], args.plot)
    if args.json:
        print_json(sol.to_dict())
    else:
        print(sol.summary())
    return 0 if sol.converged else 1
