"""What a study kind is: one class with its columns, its checks, its measures and its report.

A kind subclasses :class:`StudyKind` in a module of its own and is registered with one line in
:data:`ocp_toolbox.studies.kinds.KINDS`. The runner (:mod:`ocp_toolbox.studies.runner`) and the
worker (:mod:`ocp_toolbox.studies.worker`) call it at four points:

``validate(spec, analysis, paper)``
    at load time, after the common keys are parsed: check the kind's ``[analysis]`` and
    ``[paper]`` tables (their keys already checked against ``analysis_keys`` and
    ``paper_keys``) and store them in ``spec.analysis`` / ``spec.paper`` (ConfigError naming
    file and key).
``measure(case, sol, ref, analysis)``
    in the worker, after each case is solved: the kind's columns of the case's row (and
    ``"samples"``: arrays to keep in ``samples/<case id>.npz``).
``report(spec, rows, outdir, samples_dir)``
    after the run: write the kind's tables and figures; return its part of ``summary.json``.
``columns``
    the kind's columns of ``cases.csv`` (name, type), after the common ones.

A kind with its own file format (``file_format = "tracking"``) also parses the file
(``parse``) and expands it into cases (``expand``); the solve kinds share the common format of
:mod:`ocp_toolbox.studies.spec` and the expansion of :mod:`ocp_toolbox.studies.expand`.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

from ...validate import check_keys, require_table
from ..expand import expand


class StudyKind:
    """Base class of study kinds (module docstring). Class attributes:

    name : str
        The ``kind = ...`` of study files.
    summary : str
        What the kind writes (one line, for the docs).
    columns : tuple of (name, type)
        Extra ``cases.csv`` columns; type "float", "int", "str", "bool" or "vector".
    analysis_keys, paper_keys : tuple of str
        The keys its ``[analysis]`` and ``[paper]`` tables accept.
    file_format : "solve" | "tracking"
    keeps_samples : bool
        Its measure returns ``"samples"`` for every converged case (a rerun recomputes a case
        whose samples file is missing).
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    columns: ClassVar[tuple[tuple[str, str], ...]] = ()
    analysis_keys: ClassVar[tuple[str, ...]] = ()
    paper_keys: ClassVar[tuple[str, ...]] = ()
    file_format: ClassVar[str] = "solve"
    keeps_samples: ClassVar[bool] = False

    @classmethod
    def tables(cls, data: Mapping, src: str) -> tuple[dict, dict]:
        """The ``[analysis]`` and ``[paper]`` tables of a study file, their keys checked."""
        out = []
        for key, allowed in (("analysis", cls.analysis_keys), ("paper", cls.paper_keys)):
            table = dict(require_table(data.get(key, {}), src, key))
            check_keys(table, allowed, src, key)
            out.append(table)
        return out[0], out[1]

    @classmethod
    def validate(cls, spec, analysis: dict, paper: dict) -> None:
        """Check and store the kind's tables (default: it has none)."""
        spec.analysis, spec.paper = {}, {}

    @classmethod
    def expand(cls, spec) -> list:
        return expand(spec)

    @classmethod
    def measure(cls, case, sol, ref, analysis: dict) -> dict:
        """The kind's columns of one case's row (in the worker); default none."""
        return {}

    @classmethod
    def report(cls, spec, rows: list[dict], outdir: Path, samples_dir: Path) -> dict:
        """Write the kind's tables and figures into ``outdir``; return its summary."""
        raise NotImplementedError

    @classmethod
    def exit_status(cls, rows: list[dict]) -> int:
        """The command's exit status: 1 when a case raised an error, else 0 (a case that did
        not converge is a result)."""
        return 1 if any(r["status"] == "error" for r in rows) else 0
