"""``ocp-toolbox reference``: recompute the independent reference PIs (results/references.csv)."""
from __future__ import annotations

import time

NAME = "reference"
HELP = ("recompute the reference PIs with two methods independent of the backends (solve_bvp "
        "with Richardson, Hermite-Simpson + IPOPT with Richardson); writes the CSV and a "
        "markdown summary beside it")

DEFAULT_OUT = "results/references.csv"


def add_arguments(p) -> None:
    p.add_argument("--out", metavar="CSV", help=f"output file (default: {DEFAULT_OUT}; the "
                   "summary goes to the same name with .md)")
    p.add_argument("--quick", action="store_true",
                   help="only one_link and two_link at T = 1 s (needs --out, so as not to "
                        "replace the full file)")
    p.add_argument("--problems", metavar="DIR",
                   help="directory of the shipped problem files (default: studies/problems of "
                        "the repository)")


def run(args) -> int:
    """Exit 0 when every case was computed and the two methods agree to AGREEMENT_GOAL,
    1 otherwise (the file is written either way), 2 on bad input."""
    from .. import references
    from ..errors import InputError
    from ..io import check_output_path
    if args.quick and args.out is None:
        raise InputError("--quick computes 2 of the cases; give --out FILE so as not to replace "
                         f"{DEFAULT_OUT}", "--quick")
    out = check_output_path(args.out or DEFAULT_OUT, (".csv",), key="--out")
    problems = args.problems or references.PROBLEMS
    t0 = time.perf_counter()

    def show(row):
        pi = row.get("pi")
        print(f"{row['case']:<26} T = {row['T']:<5g} PI = "
              f"{'—' if pi is None else format(pi, '.13g'):<16} agreement "
              f"{row.get('agreement', float('nan')):.1e}  {row['status']}  ({row['seed']})",
              flush=True)
    rows = references.compute(problems, quick=args.quick, progress=show)
    command = "ocp-toolbox reference" + (" --quick" if args.quick else "") + (
        f" --out {args.out}" if args.out else "")
    csv_path, md_path = references.write(rows, out, quick=args.quick, command=command)
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"wrote {csv_path} and {md_path}: {len(rows)} cases, {len(bad)} not ok "
          f"({time.perf_counter() - t0:.0f} s)")
    return 1 if bad else 0
