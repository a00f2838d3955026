"""Every command README.md shows runs as shown, on the shipped files (issue 16).

The commands are the lines of README.md's code blocks that start with ``ocp-toolbox`` and name
files rather than placeholders (a synopsis such as ``ocp-toolbox solve PROBLEM.toml [--nodes
N]`` documents the syntax; the concrete lines are the ones a user copies). Each runs through the
CLI's ``main`` in a copy of the repository's ``studies/`` and ``results/`` (so nothing in the
checkout is written) and must exit as README.md says (0, or 1 where it says the example does
not converge). The long ones (a whole study, the benchmark, the references) are checked in the
default run by loading their inputs, and run whole under ``-m slow``.
"""
from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from ocp_toolbox.cli import build_parser, main

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: words that mark a synopsis line, not a command to copy
PLACEHOLDERS = re.compile(r"\b(PROBLEM|STUDY|FILE|NAME|DIR|KEY|VALUE|TOL|ADDRESS|PLAN|DT|N|J|"
                          r"TAG)\b|\[|\.\.\.|…")
#: subcommands that take minutes: loaded in the default run, run whole under -m slow
LONG = {"study", "bench", "reference", "regress"}


def readme_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S)
    blocks += re.findall(r"((?:^    .*\n)+)", text, flags=re.M)
    out = []
    for block in blocks:
        for line in block.splitlines():
            line = line.strip().removeprefix("$ ").split("  #")[0].split(" # ")[0].strip()
            for part in line.split("&&"):          # a command, or commands chained by &&
                part = part.strip()
                if part.startswith("ocp-toolbox ") and not PLACEHOLDERS.search(part):
                    out.append(part)
    return list(dict.fromkeys(out))


COMMANDS = readme_commands()


def test_readme_shows_commands_to_copy():
    assert len(COMMANDS) >= 10, COMMANDS
    subcommands = {shlex.split(c)[1] for c in COMMANDS}
    assert {"solve", "compare", "backends", "track", "study"} <= subcommands, subcommands


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    """A copy of the shipped studies and results to run in."""
    for d in ("studies", "results"):
        shutil.copytree(ROOT / d, tmp_path / d)
    shutil.copy(README, tmp_path / "README.md")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _expected_exit(command: str) -> int:
    """README.md marks an example that does not converge with '# exit 1'."""
    for line in README.read_text(encoding="utf-8").splitlines():
        code, _, comment = line.strip().partition("#")
        if code.strip().endswith(command) and comment.strip() == "exit 1":
            return 1
    return 0


@pytest.mark.parametrize("command", [c for c in COMMANDS if shlex.split(c)[1] not in LONG])
def test_readme_command_runs_as_shown(workspace, command, capsys):
    code = main(shlex.split(command)[1:])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    assert code == _expected_exit(command), f"{command}: exit {code}\n{out.err}{out.out[-2000:]}"


@pytest.mark.parametrize("command", [c for c in COMMANDS if shlex.split(c)[1] in LONG])
def test_long_readme_command_parses_and_finds_its_inputs(workspace, command):
    args = build_parser().parse_args(shlex.split(command)[1:])
    if args.command == "study":
        from ocp_toolbox.studies.loader import load_study
        load_study(args.study)
    for value in vars(args).values():
        if isinstance(value, str) and value.endswith(".toml"):
            assert Path(value).is_file(), value


@pytest.mark.slow
@pytest.mark.parametrize("command", [c for c in COMMANDS if shlex.split(c)[1] in LONG])
def test_long_readme_command_runs_as_shown(workspace, command, capsys):
    code = main(shlex.split(command)[1:])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    assert code == _expected_exit(command), f"{command}: exit {code}\n{out.err}"
