"""``ocp-toolbox bench``: what a user pays for a solve (end to end, first call, sweeps in T),
against tuned baselines and peers, with the targets of issues 14, 12 and 13."""
from __future__ import annotations

NAME = "bench"
HELP = ("run the benchmarks: end-to-end times against collocation, the Opti baseline and the "
        "peers, work-precision, scaling in N and n, first-call and cost targets")
#: more repeats than this is a typing mistake (each one repeats every timed solve)
MAX_REPEATS = 1000


def add_arguments(p) -> None:
    from ..bench import add_arguments as add
    add(p)


def run(args) -> int:
    from pathlib import Path

    from ..bench import OUTPUTS, run_args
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
