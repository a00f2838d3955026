"""``ocp-toolbox compare``: every backend on one problem, in a table like the paper's Table 1."""
from __future__ import annotations

from ..cli import add_problem_arguments, check_backend_list, check_nodes, load_from_args, \
    print_json
from ..extremals import flag
from .solve import add_allow_large, add_pi_tol, check_pi_tol_flag

NAME = "compare"
HELP = ("run every backend on one problem and tabulate PI, its error estimate, minimality, "
        "‖fᵐ‖, ‖fᶜ‖, iterations and times")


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
    when a backend cannot treat the problem, e.g. torque bounds on an indirect method), with the
    toolbox's one extremal rule applied (:func:`ocp_toolbox.extremals.flag`, with the PI error
    estimates widening its tolerance): ``pi_excess`` (PI over the lowest converged PI, minus 1),
    ``extremal`` (``min``, ``local-min`` or ``non-min``, from the solution's own minimality
    test and that comparison) and ``note``,
    which says why a converged row is not the minimum, or that its minimality is unknown.
    ``nodes`` and ``pi_tol`` are passed to every backend (see :func:`ocp_toolbox.solve`)."""
    from ..api import solve
    from ..backends import BACKENDS, backend_class
    from ..backends.accuracy import pi_tol_refusal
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
            why = None if pi_tol is None else pi_tol_refusal(
                cls, problem, cls.resolve_options(problem.solver.options_for(name)))
            if why is not None:
                raise InputError(why, problem.source, "pi_tol")
        except InputError as exc:
            rows.append({"problem": problem.name, "backend": name, "status": "refused",
                         "converged": False, "pi": None, "f_m": None, "f_c": None,
                         "iterations": 0, "nodes": None, "T": problem.T, "build_time_s": 0.0,
                         "solve_time_s": 0.0, "message": exc.detail})
            continue
        rows.append(solve(problem, backend=name, nodes=nodes, pi_tol=pi_tol).to_dict())
    flag(rows, estimates=True)
    for r in rows:
        r["note"] = _note(r)
    return rows


def _note(row: dict) -> str:
    """Why a converged row is not the minimum of the comparison, or that its test could not
    tell; "" for a certified minimum at the lowest PI (and for rows that did not converge: the
    table gives their message)."""
    kind, verdict = row.get("extremal"), row.get("minimality")
    detail = row.get("minimality_detail")
    ratio = 1.0 + (row.get("pi_excess") or 0.0)
    if not kind:
        return ""
    if verdict == "not-a-minimum":
        return f"not a minimum: {detail}"
    if kind == "local-min":
        return f"another local minimum: PI {ratio:.4g}x the lowest found"
    if kind == "non-min":
        return (f"PI {ratio:.4g}x the lowest found and its minimality unknown ({detail}): "
                "another extremal or a poorer optimum")
    return f"minimality unknown: {detail}" if verdict == "unknown" else ""


def format_table(rows) -> str:
    """The text table of :func:`compare`'s rows: PI with its relative error estimate
    (``err. est.``; — where the backend has none), the minimality verdict, ‖fᵐ‖, ‖fᶜ‖,
    iterations, resolution and times; then a note per row that is not a certified minimum at
    the lowest PI."""
    def f(x, spec):             # "—" for a missing value, in the column's width
        return format(x, spec) if x is not None else "—".rjust(int(spec.split(".")[0].rstrip("d")))
    head = (f"{'backend':<18} {'status':<15} {'PI':>14} {'err. est.':>9} {'minimality':<13} "
            f"{'‖fᵐ‖':>10} {'‖fᶜ‖':>10} {'iter':>5} {'nodes':>6} {'build [s]':>9} "
            f"{'solve [s]':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        # an initial-value problem has no PI: nothing to minimize, no verdict
        verdict = r.get("minimality") if r["converged"] and r["pi"] is not None else None
        lines.append(f"{r['backend']:<18} {r['status']:<15} {f(r['pi'], '14.8f')} "
                     f"{f(r.get('pi_error_estimate'), '9.1e')} {verdict or '—':<13} "
                     f"{f(r['f_m'], '10.2e')} {f(r['f_c'], '10.2e')} {r['iterations']:>5} "
                     f"{f(r['nodes'], '6d')} {r['build_time_s']:>9.3f} {r['solve_time_s']:>9.3f}")
    notes = [f"{r['backend']}: {r.get('note') or r['message']}" for r in rows
             if r.get("note") or not r["converged"]]
    return "\n".join(lines + ([""] + notes if notes else []))


def run(args) -> int:
    from ..guards import allow_large
    names = check_backend_list(args.backends)
    check_nodes(args.nodes)
    from ..backends import BACKENDS
    check_pi_tol_flag(args, names or list(BACKENDS))
    problem = load_from_args(args)
    if args.pi_tol is not None and problem.is_ivp:
        from ..backends.accuracy import ivp_refusal
        from ..errors import InputError
        raise InputError(ivp_refusal("--nodes"), "--pi-tol")
    with allow_large(args.allow_large):
        rows = compare(problem, names, args.nodes, args.pi_tol)
    if args.json:
        print_json(rows)
    else:
        print(problem.describe())
        print(format_table(rows))
    ran = [r for r in rows if r["status"] != "refused"]
    return 0 if ran and all(r["converged"] for r in ran) else 1
