"""``ocp-toolbox report``: copy the studies' tables into the generated blocks of a README."""
from __future__ import annotations

NAME = "report"
HELP = ("refresh the generated tables of results/README.md (or of --readme README.md) from the "
        "files the studies and the benchmark write")


def add_arguments(p) -> None:
    p.add_argument("--readme", default="results/README.md", metavar="FILE",
                   help="the README with <!-- BEGIN path --> ... <!-- END path --> blocks "
                        "(default: results/README.md)")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 if a block differs from its file")


def _check_inputs(readme: str, write: bool) -> None:
    """The README and every block's file exist and are UTF-8 text; the README is writable when
    it is to be refreshed. Checked before anything is read as text or written."""
    from pathlib import Path

    from ..config import read_text
    from ..errors import ConfigError
    from ..io import check_output_path
    from ..studies import report
    path = Path(readme)
    if not path.exists() and readme == "results/README.md":
        raise ConfigError("file not found: run 'ocp-toolbox report' from the repository root, "
                          "or give the README with --readme", readme)
    read_text(path, "README file")
    if write:
        check_output_path(path, key="--readme")
    from ..studies import highlights
    root = report.repository_root(path)
    for block in report.blocks(path):
        if block == highlights.PATH:
            continue                  # generated from the studies' summaries by this command
        src = root / block
        if not src.exists():
            raise ConfigError(f"the block's file {src} does not exist (run the study that "
                              "writes it)", readme, block)
        read_text(src, "table file")


def _highlights(readme: str, check: bool) -> list[str]:
    """Regenerate results/highlights.md from the studies' summaries when the README has a
    block for it; with ``check``, only say whether it is out of date."""
    from pathlib import Path

    from ..studies import highlights, report
    if highlights.PATH not in report.blocks(readme):
        return []
    root = report.repository_root(Path(readme))
    if check:
        path = root / highlights.PATH
        fresh = path.is_file() and path.read_text(encoding="utf-8") == highlights.render(root)
        return [] if fresh else [highlights.PATH]
    highlights.write(root)
    return []


def run(args) -> int:
    from ..studies import report
    _check_inputs(args.readme, write=not args.check)
    stale_highlights = _highlights(args.readme, args.check)
    if args.check:
        stale = stale_highlights + report.stale_blocks(args.readme)
        for path in stale:
            print(f"out of date: {path}")
        print(f"{args.readme}: {len(report.blocks(args.readme)) - len(stale)} of "
              f"{len(report.blocks(args.readme))} generated blocks up to date")
        return 1 if stale else 0
    changed = report.refresh(args.readme)
    print(f"{args.readme}: refreshed {len(changed)} block(s)" +
          (": " + ", ".join(changed) if changed else ""))
    return 0
