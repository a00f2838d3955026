"""The ``ocp-toolbox`` command.

Exit status: 0 when every requested solve converged, 1 when a backend did not converge (its
status and message are still printed), 2 on bad input (one line on stderr naming the file, the
key and what was expected).

Subcommands live in modules that define ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; :data:`COMMANDS` lists them.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys

from .errors import InputError

#: modules implementing subcommands (each: NAME, HELP, add_arguments, run)
COMMANDS = [
    "ocp_toolbox.commands.solve",
    "ocp_toolbox.commands.backends",
    "ocp_toolbox.commands.compare",
    "ocp_toolbox.commands.bench",
    "ocp_toolbox.commands.track",
    "ocp_toolbox.commands.study",
    "ocp_toolbox.commands.regress",
    "ocp_toolbox.commands.report",
    "ocp_toolbox.commands.reference",
]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2, as for every bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ocp-toolbox", description="Optimal control of robot manipulators: "
                     "one problem file, several backends.")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"ocp-toolbox {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        mod = importlib.import_module(name)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:   # --help, --version, or a usage error (status 2)
        return int(exc.code or 0)
    try:
        return int(args._run(args))
    except InputError as exc:
        print(f"ocp-toolbox: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover
        return 1


def add_problem_arguments(p: argparse.ArgumentParser) -> None:
    """PROBLEM and --set, shared by the commands that read a problem file."""
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key with a TOML value, e.g. --set boundary.T=5 "
                        "--set 'boundary.qT=[1.1, 1.2]' (repeatable)")


def load_from_args(args):
    from .config import load_problem, parse_override
    overrides = dict(parse_override(text) for text in args.overrides)
    return load_problem(args.problem, overrides=overrides)


def print_json(obj) -> None:
    print(json.dumps(obj, indent=None if isinstance(obj, dict) else 1))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
