"""``ocp-toolbox bench``: work-precision, scaling and Newton-step benchmarks."""
from __future__ import annotations

NAME = "bench"
HELP = "run the benchmarks (work-precision, scaling in N and n, Newton step vs factorization)"


def add_arguments(p) -> None:
    from ..bench import add_arguments as add
    add(p)


def run(args) -> int:
    from ..bench import run_args
    return run_args(args)
