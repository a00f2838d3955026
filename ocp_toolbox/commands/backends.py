"""``ocp-toolbox backends``: the registered backends and their documented options."""
from __future__ import annotations

NAME = "backends"
HELP = "list the backends and their options"


def add_arguments(p) -> None:
    p.add_argument("name", nargs="?", help="show one backend only")


def run(args) -> int:
    from ..backends import BACKENDS, backend_class
    from ..cli import check_backend_name
    names = list(BACKENDS) if args.name is None else [check_backend_name(args.name, "NAME")]
    for name in names:
        cls = backend_class(name)
        flags = []
        if cls.supports_bounds:
            flags.append("torque bounds")
        if cls.supports_ivp:
            flags.append("initial-value problems")
        print(f"{cls.name}: {cls.summary}")
        print(f"  nodes = {cls.nodes_meaning} (default {cls.default_nodes})"
              + (f"; supports {', '.join(flags)}" if flags else ""))
        for o in cls.options:
            print(f"  {o.describe()}")
        print(f"  {_accuracy_line(cls)}")
    return 0


def _accuracy_line(cls) -> str:
    """pi_tol and max_nodes, which every backend takes beside its options (``ot.solve``,
    ``--pi-tol``, ``[solver] pi_tol`` and ``max_nodes``), as they apply with the defaults."""
    from ..backends.accuracy import DEFAULT_PI_TOL, PI_TOL_MAX, PI_TOL_MIN, resolution_key
    key = resolution_key(cls)
    if cls.order_of_pi({o.name: o.default for o in cls.options}) is None:
        return f"pi_tol : none ({cls.no_estimate_reason()}); give {key}"
    cap = "" if "max_nodes" in cls.option_map() else (
        f"; max_nodes : int, default {cls.max_resolution}: the largest {key} it tries")
    return (f"pi_tol : float, {PI_TOL_MIN:g} <= pi_tol <= {PI_TOL_MAX:g}, default "
            f"{DEFAULT_PI_TOL:g} when no {key} is given: the relative PI error to meet, "
            f"{key} refined until the estimate is below it{cap}")
