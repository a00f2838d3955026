"""``ocp-toolbox bench``: work-precision, scaling and Newton-step benchmarks."""
from __future__ import annotations

NAME = "bench"
HELP = "run the benchmarks (work-precision, scaling in N and n, Newton step vs factorization)"

#: the files ``ocp_toolbox.bench.run`` writes into --out (checked before it starts)
OUTPUTS = ("work_precision.csv", "scaling_nodes.csv", "newton_limit.csv", "scaling_dof.csv",
           "head_to_head.csv", "work_precision.png", "scaling_nodes.png", "summary.json",
           "summary.md")
#: more repeats than this is a typing mistake (each one repeats every timed solve)
MAX_REPEATS = 1000


def add_arguments(p) -> None:
    from ..bench import add_arguments as add
    add(p)


def run(args) -> int:
    from pathlib import Path

    from ..bench import run_args
    from ..errors import InputError
    from ..io import check_output_path
    if args.repeats is not None and not 1 <= args.repeats <= MAX_REPEATS:
        raise InputError(f"expected an integer 1 <= R <= {MAX_REPEATS}, got {args.repeats}",
                         "--repeats")
    out = check_output_path(args.out, key="--out", directory=True)
    if out.is_dir():
        for name in OUTPUTS:
            check_output_path(Path(out) / name, key="--out")
    return run_args(args)
