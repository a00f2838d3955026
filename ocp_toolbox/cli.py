"""The ``ocp-toolbox`` command.

Exit status: 0 when every requested solve converged, 1 when a backend did not converge (its
status and message are still printed), 2 on bad input (one line on stderr naming the file, the
key and what was expected; also a bad value of one of the project's environment variables,
checked before any command runs, and an output file that could not be written), 130 when
interrupted (Ctrl-C), 143 on SIGTERM. :func:`entry` is the program (console script and
``python -m ocp_toolbox.cli``); :func:`main` returns the status without ending the process.

Subcommands live in modules that define ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; :data:`COMMANDS` lists them.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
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
        from .environment import check_environment
        check_environment()
        return int(args._run(args))
    except InputError as exc:
        print(f"ocp-toolbox: error: {_named_by_flag(exc, args)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ocp-toolbox: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        if exc.filename is None or isinstance(exc, BrokenPipeError):
            raise
        # a file that could not be written after the checks (disk full, a directory that
        # went away): one line, and the atomic writes left nothing half-written
        print(f"ocp-toolbox: error: {exc.filename}: cannot write: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover
        return 1


#: keys of the Python API's arguments that a command's flags give: (flag, argparse dest)
_FLAGS = {"solver.nodes": ("--nodes", "nodes"), "pi_tol": ("--pi-tol", "pi_tol")}


def _named_by_flag(exc: InputError, args) -> InputError:
    """An error about an argument that the command passed to the API from a flag the user gave
    (``<python> [solver.nodes]``), named by that flag (``--nodes``)."""
    flag, dest = _FLAGS.get(exc.key, (None, None))
    if exc.source == "<python>" and flag and getattr(args, dest, None) is not None:
        return type(exc)(exc.detail, flag)
    return exc


def add_problem_arguments(p: argparse.ArgumentParser) -> None:
    """PROBLEM and --set, shared by the commands that read a problem file."""
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key with a TOML value, e.g. --set boundary.T=5 "
                        "--set 'boundary.qT=[1.1, 1.2]' (repeatable)")


def check_backend_name(name: str | None, flag: str) -> str | None:
    """A backend name given on the command line (None: the problem file's), or an InputError:
    an empty name is a mistake, not a request for the default."""
    if name is None:
        return None
    from .backends import backend_class
    if not name.strip():
        raise InputError(f"expected a backend name (see 'ocp-toolbox backends'), got {name!r}",
                         flag)
    backend_class(name, flag, "")
    return name


def check_backend_list(text: str | None, flag: str = "--backends") -> list[str] | None:
    """``"chfe,qhfe"`` -> ``["chfe", "qhfe"]`` (None: every backend); empty names, repeats
    and unknown names are refused."""
    if text is None:
        return None
    names = [b.strip() for b in text.split(",")]
    if not any(names):
        raise InputError(f"expected a comma-separated list of backend names (see 'ocp-toolbox "
                         f"backends'), got {text!r}", flag)
    if not all(names):
        raise InputError(f"an empty backend name in {text!r}; expected names separated by "
                         "single commas", flag)
    for b in names:
        check_backend_name(b, flag)
    twice = sorted({b for b in names if names.count(b) > 1})
    if twice:
        raise InputError(f"backends listed twice: {', '.join(twice)}", flag)
    return names


def check_nodes(nodes: int | None, flag: str = "--nodes") -> None:
    from .validate import MAX_NODES
    if nodes is not None and not 1 <= nodes <= MAX_NODES:
        raise InputError(f"expected an integer 1 <= N <= {MAX_NODES:g}, got {nodes}", flag)


def load_from_args(args):
    from .config import load_problem, parse_override
    overrides = dict(parse_override(text) for text in args.overrides)
    return load_problem(args.problem, overrides=overrides)


def print_json(obj) -> None:
    print(json.dumps(obj, indent=None if isinstance(obj, dict) else 1))


#: the statuses of an interrupted command (SIGINT, SIGTERM)
INTERRUPTED = (130, 143)


def entry() -> None:
    """The program: exit with :func:`main`'s status. After an interrupt the process ends at once,
    without Python's finalization: the finalization restores the default signal handlers, so a
    second Ctrl-C during it (one second after the first, in a measured CI run) killed the process
    by the signal, not with the status and message already printed. Every file is written by
    then (atomically), and the workers are ended; stdout and stderr are flushed first."""
    status = main()
    if status in INTERRUPTED:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):   # pragma: no cover - a closed pipe
                pass
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":  # pragma: no cover
    entry()
