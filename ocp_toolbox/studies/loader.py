"""The one loader of study files: the file's ``kind`` names its class
(:data:`ocp_toolbox.studies.kinds.KINDS`), and the class's format decides how it is read (the
common format of :mod:`ocp_toolbox.studies.spec`, or a kind's own, e.g. the closed-loop kinds
of :mod:`ocp_toolbox.studies.kinds.tracking`)."""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ..errors import ConfigError
from ..validate import as_str
from .fields import NAME_RE
from .kinds import kind_class
from .spec import StudySpec, solve_study


def load_study(path: Path | str) -> StudySpec:
    """Read and validate a study file of any kind (problem files included); raise ConfigError
    on bad input."""
    from ..config import read_toml
    path = Path(path).resolve() if Path(path).exists() else Path(path)
    data = read_toml(path)
    return study_from_dict(data, path)


def study_from_dict(data: Mapping, path: Path) -> StudySpec:
    """Validate a parsed study file: the kind names the format and checks its own tables."""
    src = str(path)
    kind = kind_class(data.get("kind", "sweep"), src)
    name = as_str(data.get("name", path.stem), src, "name")
    if not NAME_RE.match(name):
        raise ConfigError(f"expected a name of letters, digits, '_', '-', '.', got {name!r}",
                          src, "name")
    spec = (kind.parse(data, path, name) if kind.file_format == "tracking"
            else solve_study(data, path, name, kind))
    spec.cases()           # expansion errors (e.g. a warm source with a nodes sweep) are input
    return spec
