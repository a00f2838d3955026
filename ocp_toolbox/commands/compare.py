"""``ocp-toolbox compare``: every backend on one problem, in a table like the paper's Table 1."""
from __future__ import annotations

from ..cli import add_problem_arguments, check_backend_list, check_nodes, load_from_args, \
    print_json
from .solve import add_allow_large, add_pi_tol, check_pi_tol_flag

NAME = "compare"
HELP = "run every backend on one problem and tabulate PI, ‖fᵐ‖, ‖fᶜ‖, iterations and times"

#: a converged PI this much above the best one is flagged as another extremal
EXTREMAL_RTOL = 0.01


def add_arguments(p) -> None:
    add_problem_arguments(p)
    p.add_argument("--backends", help="comma-separated subset (default: all registered)")
    p.add_argument("--nodes", type=int, help="resolution for every backend (default: each "
                                             "backend's from the file, else its default)")
    add_pi_tol(p)
    p.add_argument("--json", action="store_true", help="print one JSON list of solve objects")
    add_allow_large(p)


def compare(problem, backends=None, nodes=None, pi_tol=None) -> list[dict]:
    """Solve ``problem`` with each backend; refused combinations are reported, not raised.

    Returns the ``Solution.to_dict()`` of every run (``status`` ``"refused"`` with the reason
    when a backend cannot treat the problem, e.g. torque bounds on an indirect method), with
    ``note`` set when a converged PI is more than 1 % above the best PI of the comparison.
    ``nodes`` and ``pi_tol`` are passed to every backend (see :func:`ocp_toolbox.solve`)."""
    from ..api import solve
    from ..backends import BACKENDS, backend_class
    from ..errors import InputError
    if backends is None:
        backends = list(BACKENDS)
    elif not isinstance(backends, (list, tuple)) or not backends:
        raise InputError(f"expected a non-empty list of backend names, got {backends!r}",
                         "<python>", "backends")
    classes = [backend_class(name, "<python>", "backends") for name in backends]
    rows = []
    for name, cls in zip(backends, classes):
        try:
            cls.check_problem(problem)
            if pi_tol is not None and cls.order_of_pi(
                    cls.resolve_options(problem.solver.options_for(name))) is None:
                raise InputError(f"no PI error estimate for pi_tol ({cls.no_estimate_reason()})",
                                 problem.source, "pi_tol")
        except InputError as exc:
            rows.append({"problem": problem.name, "backend": name, "status": "refused",
                         "converged": False, "pi": None, "f_m": None, "f_c": None,
                         "iterations": 0, "nodes": None, "T": problem.T, "build_time_s": 0.0,
                         "solve_time_s": 0.0, "message": exc.detail})
            continue
        rows.append(solve(problem, backend=name, nodes=nodes, pi_tol=pi_tol).to_dict())
    pis = [r["pi"] for r in rows if r["converged"] and r["pi"] is not None]
    best = min(pis) if pis else None
    for r in rows:
        r["note"] = ""
        if best is not None and r["converged"] and r["pi"] > best * (1 + EXTREMAL_RTOL):
            r["note"] = f"PI {r['pi'] / best:.3g}x the best: another extremal or a poorer optimum"
    return rows


def format_table(rows) -> str:
    f = lambda x, spec: "—" if x is None else format(x, spec)
    head = (f"{'backend':<18} {'status':<15} {'PI':>14} {'‖fᵐ‖':>10} {'‖fᶜ‖':>10} {'iter':>5} "
            f"{'nodes':>6} {'build [s]':>9} {'solve [s]':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['backend']:<18} {r['status']:<15} {f(r['pi'], '14.8f')} "
                     f"{f(r['f_m'], '10.2e')} {f(r['f_c'], '10.2e')} {r['iterations']:>5} "
                     f"{f(r['nodes'], '6d')} {r['build_time_s']:>9.3f} {r['solve_time_s']:>9.3f}")
    notes = [f"{r['backend']}: {r['note'] or r['message']}" for r in rows
             if r["note"] or not r["converged"]]
    return "\n".join(lines + ([""] + notes if notes else []))


def run(args) -> int:
    from ..guards import allow_large
    names = check_backend_list(args.backends)
    check_nodes(args.nodes)
    from ..backends import BACKENDS
    check_pi_tol_flag(args, names or list(BACKENDS))
    problem = load_from_args(args)
    with allow_large(args.allow_large):
        rows = compare(problem, names, args.nodes, args.pi_tol)
    if args.json:
        print_json(rows)
    else:
        print(problem.describe())
        print(format_table(rows))
    ran = [r for r in rows if r["status"] != "refused"]
    return 0 if ran and all(r["converged"] for r in ran) else 1
