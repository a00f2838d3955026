"""``ocp-toolbox report``: copy the studies' tables into the generated blocks of a README."""
from __future__ import annotations

NAME = "report"
HELP = "refresh the generated tables of results/README.md from the studies' table.md files"


def add_arguments(p) -> None:
    p.add_argument("--readme", default="results/README.md", metavar="FILE",
                   help="the README with <!-- BEGIN path --> ... <!-- END path --> blocks "
                        "(default: results/README.md)")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 if a block differs from its file")


def run(args) -> int:
    from ..studies import report
    if args.check:
        stale = report.stale_blocks(args.readme)
        for path in stale:
            print(f"out of date: {path}")
        print(f"{args.readme}: {len(report.blocks(args.readme)) - len(stale)} of "
              f"{len(report.blocks(args.readme))} generated blocks up to date")
        return 1 if stale else 0
    changed = report.refresh(args.readme)
    print(f"{args.readme}: refreshed {len(changed)} block(s)" +
          (": " + ", ".join(changed) if changed else ""))
    return 0
