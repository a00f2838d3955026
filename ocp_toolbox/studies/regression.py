"""Golden PI values: ``results/reference_pi.csv`` and the check behind ``ocp-toolbox regress``.

The golden file has the columns ``problem, backend, T, qT, nodes, pi, rtol``: ``problem`` names a
file ``<problems>/<problem>.toml`` (default ``studies/problems`` beside the ``results``
directory), ``qT`` is empty (the problem file's q(T)) or a JSON list, ``nodes`` is the
backend's resolution, ``pi`` the value computed from the cold start, and ``rtol`` the allowed
relative drift, set per backend in the regression spec ``studies/regression.toml`` with its
justification.

:func:`check` recomputes every row and reports drift beyond ``rtol``; :func:`update` rewrites
the file (atomically) from the spec — every point of the spec times every registered backend —
and says what changed. A row whose solve does not converge is a failure of the check; at update
time such a point keeps its previous row (or is left out when it had none), and ``ocp-toolbox
regress --update`` exits 1: a backend that broke cannot erase its own golden values. A check of
a file without rows fails too.
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from ..io import write_text
from ..validate import as_float, as_int, as_str, as_vector, check_keys, require_table

COLUMNS = ("problem", "backend", "T", "qT", "nodes", "pi", "rtol")


@dataclass(frozen=True)
class Golden:
    problem: str
    backend: str
    T: float
    qT: tuple[float, ...] | None
    nodes: int
    pi: float
    rtol: float

    @property
    def key(self) -> tuple:
        return (self.problem, self.backend, round(self.T, 9),
                None if self.qT is None else tuple(round(v, 12) for v in self.qT), self.nodes)

    def label(self) -> str:
        q = "" if self.qT is None else f" qT={list(self.qT)}"
        return f"{self.problem} {self.backend} T={self.T:g}{q} N={self.nodes}"


@dataclass
class Check:
    golden: Golden
    pi: float | None
    status: str
    message: str = ""

    @property
    def rel(self) -> float | None:
        if self.pi is None:
            return None
        return abs(self.pi / self.golden.pi - 1.0)

    @property
    def ok(self) -> bool:
        return self.pi is not None and self.rel <= self.golden.rtol

    def text(self) -> str:
        g = self.golden
        if self.pi is None:
            return f"FAIL  {g.label()}: {self.status}: {self.message}"
        word = "ok   " if self.ok else "DRIFT"
        return (f"{word} {g.label()}: PI {self.pi:.12g} (golden {g.pi:.12g}, |rel| "
                f"{self.rel:.1e} {'<=' if self.ok else '>'} rtol {g.rtol:g})")


# -- the golden file -------------------------------------------------------------------------------
def read_golden(path: Path | str) -> list[Golden]:
    from ..config import read_text
    path = Path(path)
    src = str(path)
    text = read_text(path, "golden file")        # one line for a missing or non-UTF-8 file
    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ConfigError(f"expected the columns {', '.join(COLUMNS)}, got "
                              f"{', '.join(reader.fieldnames or ())}", src, "header")
        out = []
        for i, rec in enumerate(reader, start=2):
            key = f"line {i}"
            try:
                qT = tuple(json.loads(rec["qT"])) if rec["qT"] else None
                out.append(Golden(problem=as_str(rec["problem"], src, f"{key}.problem"),
                                  backend=as_str(rec["backend"], src, f"{key}.backend"),
                                  T=as_float(float(rec["T"]), src, f"{key}.T", positive=True),
                                  qT=None if qT is None else
                                  tuple(as_vector(list(qT), src, f"{key}.qT").tolist()),
                                  nodes=as_int(int(rec["nodes"]), src, f"{key}.nodes", minimum=1),
                                  pi=as_float(float(rec["pi"]), src, f"{key}.pi", positive=True),
                                  rtol=as_float(float(rec["rtol"]), src, f"{key}.rtol",
                                                positive=True)))
            except (ValueError, TypeError, json.JSONDecodeError) as exc:
                if isinstance(exc, ConfigError):
                    raise
                raise ConfigError(f"cannot read the row: {exc}", src, key) from None
    return out


def to_csv(rows: list[Golden]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for g in rows:
        w.writerow([g.problem, g.backend, repr(float(g.T)),
                    "" if g.qT is None else json.dumps([float(v) for v in g.qT]), g.nodes,
                    repr(float(g.pi)), repr(float(g.rtol))])
    return buf.getvalue()


def write_golden(path: Path | str, rows: list[Golden]) -> None:
    write_text(path, to_csv(rows))


def default_problems_dir(golden_path: Path | str) -> Path:
    return Path(golden_path).resolve().parent.parent / "studies" / "problems"


def default_spec_path(golden_path: Path | str) -> Path:
    return Path(golden_path).resolve().parent.parent / "studies" / "regression.toml"


# -- computing -----------------------------------------------------------------------------------
def solve_row(problem: str, backend: str, T: float, qT, nodes: int, problems_dir: Path):
    from ..api import solve
    from ..config import load_problem
    p = load_problem(Path(problems_dir) / f"{problem}.toml")
    changes = {"T": T}
    if qT is not None:
        changes["qT"] = list(qT)
    return solve(p.with_boundary(**changes), backend=backend, nodes=nodes)


def check_row(g: Golden, problems_dir: Path | str) -> Check:
    from ..backends import BACKENDS
    if g.backend not in BACKENDS:
        from .fields import optional_backends, unavailable_message
        why = (unavailable_message(g.backend) if g.backend in optional_backends() else
               f"backend {g.backend!r} is not registered")
        return Check(g, None, "unavailable", f"{why}; update the golden file deliberately "
                     "(ocp-toolbox regress --update)")
    try:
        sol = solve_row(g.problem, g.backend, g.T, g.qT, g.nodes, Path(problems_dir))
    except Exception as exc:   # noqa: BLE001 - reported as a failure
        return Check(g, None, "error", f"{type(exc).__name__}: {exc}")
    if not sol.converged:
        return Check(g, None, sol.status_name, sol.message)
    return Check(g, float(sol.pi), "converged")


def check(path: Path | str, problems_dir: Path | str | None = None,
          progress=None) -> list[Check]:
    """Recompute every golden row; ``progress(check)`` is called after each."""
    rows = read_golden(path)
    problems_dir = Path(problems_dir) if problems_dir else default_problems_dir(path)
    out = []
    for g in rows:
        c = check_row(g, problems_dir)
        out.append(c)
        if progress:
            progress(c)
    return out


# -- the spec and --update -------------------------------------------------------------------------
@dataclass
class RegressionSpec:
    source: Path
    backends: tuple[str, ...]
    points: list[tuple[str, float, tuple | None]]
    nodes: dict
    rtol: dict

    def nodes_for(self, backend: str, T: float) -> int:
        return self.nodes.get(backend, self.nodes["default"])(T)

    def rtol_for(self, backend: str) -> float:
        return self.rtol.get(backend, self.rtol["default"])


def load_spec(path: Path | str) -> RegressionSpec:
    """``studies/regression.toml``: points, nodes rules and rtol per backend."""
    from ..config import read_toml
    from . import fields
    path = Path(path)
    src = str(path)
    data = read_toml(path)
    check_keys(data, ["description", "backends", "nodes", "rtol", "point"], src, "")
    backends = fields.backends(data.get("backends", "all"), src)
    nodes = {}
    for b, v in require_table(data.get("nodes", {}), src, "nodes").items():
        if b != "default":
            fields.check_backend(b, src, f"nodes.{b}")
        rule = fields.nodes(v, src, f"nodes.{b}")
        if isinstance(rule, tuple):
            raise ConfigError("expected one integer or a rule {per_second, min, max}", src,
                              f"nodes.{b}")
        nodes[b] = rule
    if "default" not in nodes:
        raise ConfigError("missing key", src, "nodes.default")
    rtol = {b: as_float(v, src, f"rtol.{b}", positive=True)
            for b, v in require_table(data.get("rtol", {}), src, "rtol").items()}
    if "default" not in rtol:
        raise ConfigError("missing key", src, "rtol.default")
    points = []
    raw = data.get("point", [])
    if not isinstance(raw, list) or not raw:
        raise ConfigError("expected [[point]] tables {problem, T, qT}", src, "point")
    for i, t in enumerate(raw):
        t = require_table(t, src, f"point[{i}]")
        check_keys(t, ["problem", "T", "qT"], src, f"point[{i}]")
        for k in ("problem", "T"):
            if k not in t:
                raise ConfigError("missing key", src, f"point[{i}].{k}")
        pname = as_str(t["problem"], src, f"point[{i}].problem")
        T = as_float(t["T"], src, f"point[{i}].T", positive=True)
        qT = tuple(as_vector(t["qT"], src, f"point[{i}].qT").tolist()) if "qT" in t else None
        points.append((pname, T, qT))
    return RegressionSpec(path, tuple(backends), points, nodes, rtol)


def update(path: Path | str, spec_path: Path | str | None = None,
           problems_dir: Path | str | None = None, progress=None) -> tuple[list[Golden], list[str]]:
    """Recompute the golden file from the spec and write it; return (rows, change lines)."""
    from ..backends import BACKENDS
    path = Path(path)
    spec = load_spec(spec_path or default_spec_path(path))
    problems_dir = Path(problems_dir) if problems_dir else default_problems_dir(path)
    old = {g.key: g for g in read_golden(path)} if path.is_file() else {}
    rows, lines = [], []
    for pname, T, qT in spec.points:
        for b in spec.backends:
            if b not in BACKENDS:
                lines.append(f"skipped  {pname} {b} T={T:g}: backend not installed")
                continue
            n = spec.nodes_for(b, T)
            sol = solve_row(pname, b, T, qT, n, problems_dir)
            g = Golden(pname, b, float(T), qT, int(n), float(sol.pi) if sol.converged else
                       math.nan, spec.rtol_for(b))
            prev = old.pop(g.key, None)
            if not sol.converged:
                # a backend that broke must not erase its own goldens: the old row stays
                what = "kept    " if prev is not None else "left out"
                lines.append(f"{what} {g.label()}: the solve failed, {sol.status_name}: "
                             f"{sol.message[:160]}")
                if prev is not None:
                    rows.append(prev)
                continue
            if prev is None:
                lines.append(f"added    {g.label()}: PI {g.pi:.12g} (rtol {g.rtol:g})")
            elif prev.pi != g.pi or prev.rtol != g.rtol:
                rt = f", rtol {prev.rtol:g} -> {g.rtol:g}" if prev.rtol != g.rtol else ""
                lines.append(f"changed  {g.label()}: PI {prev.pi:.12g} -> {g.pi:.12g} "
                             f"(rel {abs(g.pi / prev.pi - 1):.1e}){rt}")
            rows.append(g)
            if progress:
                progress(g)
    for g in old.values():
        lines.append(f"removed  {g.label()}")
    write_golden(path, rows)
    return rows, lines
