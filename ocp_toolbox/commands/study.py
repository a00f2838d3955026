"""``ocp-toolbox study``: run a study file (problems x backends x sweeps x starts)."""
from __future__ import annotations

NAME = "study"
HELP = "run a study file: sweeps of problems, backends and starts, with tables and figures"


def add_arguments(p) -> None:
    p.add_argument("study", metavar="STUDY.toml", help="study file (see ocp_toolbox.studies.spec)")
    p.add_argument("--out", default="results", metavar="DIR",
                   help="results directory; the study writes DIR/<study name>/ (default: results)")
    p.add_argument("--jobs", "-j", type=int, default=None, metavar="J",
                   help="worker processes (default: the number of CPUs; 1 = in this process)")
    p.add_argument("--fresh", action="store_true",
                   help="recompute every case (default: resume, skipping the cases already done)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a dask.distributed scheduler, e.g. tcp://host:8786 "
                        "(needs the [distributed] extra)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")


def run(args) -> int:
    """Exit 0 when every case ran (converged or not: a failure is a result), 1 when some case
    raised an error, 2 on bad input."""
    import sys
    from pathlib import Path
    from .. import tracking
    from ..config import read_toml
    from ..studies import run_study
    from ..studies.spec import load_study
    if read_toml(args.study).get("kind") in tracking.STUDY_KINDS:
        # closed-loop studies (Section V) have their own runner: one plan per experiment
        ignored = [flag for flag, value in (("--jobs", args.jobs), ("--fresh", args.fresh),
                                            ("--scheduler", args.scheduler)) if value]
        if ignored:
            print(f"ocp-toolbox: note: {', '.join(ignored)} do not apply to a tracking study",
                  file=sys.stderr)
        out_dir = None if args.out == "results" else Path(args.out) / Path(args.study).stem
        out = tracking.run_study(args.study, out_dir=out_dir)
        print(f"{Path(args.study).stem}: {len(out['rows'])} rows; wrote {', '.join(out['files'])}")
        return 0 if out["converged"] else 1
    spec = load_study(args.study)
    for b in spec.unregistered:
        print(f"ocp-toolbox: warning: {args.study}: backend {b!r} is not registered; its cases "
              f"are recorded as 'unavailable'", file=sys.stderr)
    res = run_study(spec, out=args.out, jobs=args.jobs, fresh=args.fresh,
                    scheduler=args.scheduler, progress=not args.quiet)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(res.counts.items()))
    files = sorted(p.name for p in res.outdir.iterdir() if p.is_file())
    print(f"{spec.name}: {len(res.rows)} cases ({res.run} run, {res.reused} reused): {counts}")
    print(f"wrote {res.outdir}/{{{','.join(files)}}} in {res.wall_time_s:.1f} s")
    return 1 if res.errors else 0
