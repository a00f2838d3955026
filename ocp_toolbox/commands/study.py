"""``ocp-toolbox study``: run a study file of any kind (problems x backends x sweeps x starts,
or the closed-loop kinds of Section V)."""
from __future__ import annotations

NAME = "study"
HELP = "run a study file: sweeps of problems, backends and starts, with tables and figures"


def add_arguments(p) -> None:
    p.add_argument("study", metavar="STUDY.toml", help="study file (see ocp_toolbox.studies.spec)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="results directory; the study writes DIR/<study name>/ (default: the "
                        "study file's 'out' when it has one, else results)")
    p.add_argument("--jobs", "-j", type=int, default=None, metavar="J",
                   help="worker processes (default: the number of CPUs; 1 = in this process)")
    p.add_argument("--fresh", action="store_true",
                   help="recompute every case (default: resume, skipping the cases already done)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a dask.distributed scheduler, e.g. tcp://host:8786 "
                        "(needs the [distributed] extra)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")


def run(args) -> int:
    """Exit 0 when every case ran (converged or not: a failure is a result; a closed-loop kind
    needs every plan to converge), 1 when some case raised an error, 2 on bad input, 130/143
    when interrupted by SIGINT/SIGTERM (the finished cases are kept: rerun to resume)."""
    import sys
    from ..studies import run_study
    from ..studies.fields import unavailable_message
    from ..studies.runner import StudyInterrupted
    from ..studies.loader import load_study
    try:
        spec = load_study(args.study)
        for b in spec.unregistered:
            print(f"ocp-toolbox: warning: {args.study}: {unavailable_message(b)}; its cases "
                  f"are recorded as 'unavailable'", file=sys.stderr)
        res = run_study(spec, out=args.out, jobs=args.jobs, fresh=args.fresh,
                        scheduler=args.scheduler, progress=not args.quiet)
    except StudyInterrupted as exc:
        print(f"ocp-toolbox: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:           # while the study file was being read: nothing ran
        print("ocp-toolbox: interrupted: 0 cases saved, rerun to resume", file=sys.stderr)
        return 130
    counts = ", ".join(f"{v} {k}" for k, v in sorted(res.counts.items()))
    files = sorted(p.name for p in res.outdir.iterdir() if p.is_file())
    print(f"{spec.name}: {len(res.rows)} cases ({res.run} run, {res.reused} reused): {counts}")
    print(f"wrote {res.outdir}/{{{','.join(files)}}} in {res.wall_time_s:.1f} s")
    return spec.kind_class.exit_status(res.rows)
