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
    return 0
