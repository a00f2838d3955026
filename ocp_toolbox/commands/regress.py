"""``ocp-toolbox regress``: check (or deliberately update) the golden PI values."""
from __future__ import annotations

import sys

NAME = "regress"
HELP = "recompute the golden PI values (results/reference_pi.csv); --update rewrites them"


def add_arguments(p) -> None:
    p.add_argument("--file", default="results/reference_pi.csv", metavar="CSV",
                   help="golden file (default: results/reference_pi.csv)")
    p.add_argument("--update", action="store_true",
                   help="recompute the golden file from the regression spec and rewrite it "
                        "(atomically), printing what changed")
    p.add_argument("--spec", metavar="TOML",
                   help="regression spec for --update (default: studies/regression.toml beside "
                        "the results directory)")
    p.add_argument("--problems", metavar="DIR",
                   help="directory of the problem files named in the golden file (default: "
                        "studies/problems beside the results directory)")
    p.add_argument("--quiet", "-q", action="store_true", help="print failures only")


def _check_inputs(args) -> None:
    """The golden file (readable UTF-8 text; writable with --update), the spec and the
    problems directory, before any solve."""
    from pathlib import Path

    from ..config import read_text
    from ..errors import ConfigError
    from ..io import check_output_path
    from ..studies import regression
    golden = Path(args.file)
    if args.update:
        check_output_path(golden, (".csv",), key="--file")
        if golden.exists():
            read_text(golden, "golden file")
            regression.read_golden(golden)
        spec = Path(args.spec) if args.spec else regression.default_spec_path(golden)
        read_text(spec, "regression spec")
        regression.load_spec(spec)
    else:
        if not golden.exists() and args.file == "results/reference_pi.csv":
            raise ConfigError("file not found: run 'ocp-toolbox regress' from the repository "
                              "root, or give the golden file with --file", args.file)
        read_text(golden, "golden file")
        regression.read_golden(golden)
    problems = Path(args.problems) if args.problems else regression.default_problems_dir(golden)
    if not problems.is_dir():
        raise ConfigError("the problems directory " + ("does not exist" if not problems.exists()
                          else "is not a directory") + " (give it with --problems)",
                          str(problems), "--problems" if args.problems else None)


def run(args) -> int:
    """Exit 0 when every golden PI is reproduced within its rtol, 1 on drift or a failed solve,
    2 on bad input."""
    from ..studies import regression
    _check_inputs(args)
    if args.update:
        rows, lines = regression.update(args.file, args.spec, args.problems)
        for line in lines:
            print(line)
        failed = sum(1 for x in lines if x.startswith(("kept", "left out")))
        print(f"wrote {args.file}: {len(rows)} golden PI values "
              f"({sum(1 for x in lines if x.startswith(('added', 'changed', 'removed')))} "
              f"changes)" + (f"; {failed} solves failed (their old rows kept)" if failed else ""),
              file=sys.stderr if failed else sys.stdout)
        return 1 if failed else 0

    def show(c):
        if not args.quiet or not c.ok:
            print(c.text(), flush=True)
    checks = regression.check(args.file, args.problems, progress=show)
    if not checks:
        print(f"{args.file}: no golden PI values to check", file=sys.stderr)
        return 1
    bad = [c for c in checks if not c.ok]
    print(f"{len(checks) - len(bad)}/{len(checks)} golden PI values reproduced"
          + (f"; {len(bad)} failed" if bad else ""), file=sys.stderr if bad else sys.stdout)
    return 1 if bad else 0
