"""Independent reference PIs, computed by methods that are not the backends under test.

``ocp-toolbox reference`` writes ``results/references.csv`` (and ``references.md`` beside it):
for every case of :mod:`ocp_toolbox.references.cases`, the minimum-effort PI (eq. 6) by two
methods that share only the model expressions with the backends:

1. :mod:`ocp_toolbox.references.bvp` (the reference, column ``pi_bvp``): scipy's
   ``solve_bvp`` on the Euler–Lagrange two-point problem (10) with J as an extra state, then
   two mesh halvings and Richardson extrapolation;
2. :mod:`ocp_toolbox.references.hermite_simpson` (second opinion, ``pi_hs``): a Hermite–Simpson
   transcription of min J solved by IPOPT on three meshes, Richardson-extrapolated twice.

``pi`` is ``pi_bvp`` (``pi_hs`` if solve_bvp failed), ``agreement`` is |pi_bvp − pi_hs| / pi.

Seeding (long horizons have several extremals)
    Both methods start from the same direct solution: ``collocation`` with 20 intervals per
    second (used only as a seed) from each of its starts ``cubic`` and ``straight``, from the
    path of a descent on the effort J[q] (:mod:`ocp_toolbox.backends.descent`: a minimization
    that heads for minima, ``descent``), from the CHFE solution (its default globalization,
    ``chfe``: a seed only, whose extremal the two methods then compute on their own) and, in a
    sweep of T, from the previous T's seed time-rescaled (``continuation``). The seed with the smallest PI is used; ``seed`` names it
    and ``seed_candidates`` lists every candidate's PI, so the file says which extremal the
    reference is: the minimum that these starts found, not a proven global minimum.

Use :func:`load` to read the file and :meth:`Reference.problem` to rebuild a case.
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..api import solve
from ..errors import InputError
from ..io import write_text
from . import bvp, hermite_simpson
from .cases import Case, all_cases

#: the agreement between the two methods that a case must reach to be marked ``ok``
AGREEMENT_GOAL = 1e-9
SEED_INTERVALS_PER_S = 20
SEED_STARTS = ("cubic", "straight")

COLUMNS = ("case", "problem", "origin", "T", "q0", "v0", "qT", "vT", "pi", "pi_bvp", "pi_hs",
           "agreement", "status", "bvp_error_estimate", "bvp_order", "bvp_nodes",
           "hs_error_estimate", "hs_order", "hs_meshes", "seed", "seed_candidates", "settings")

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FILE = ROOT / "results" / "references.csv"
PROBLEMS = ROOT / "studies" / "problems"


def _descent_start(problem):
    """A start from the effort's descent on quintic Hermite paths (meshes up to 20 elements
    per second): u from the inverse dynamics along the path."""
    from ..backends.descent import initial_path, mesh_sizes, refine
    from ..backends.starts import path_start
    sizes = mesh_sizes(problem.T)[:4]
    path = initial_path(problem, sizes[0])
    for N in sizes:
        path = refine(path, N, 1e-10, 400)
    return path_start(problem, path.interpolant, "descent")


def _seed(problem, case: Case, previous) -> tuple:
    """(seed Solution, its label, the candidates' text) for ``case``."""
    nodes = SEED_INTERVALS_PER_S * max(1, math.ceil(problem.T - 1e-9))
    starts = [(s, s) for s in SEED_STARTS] + [("descent", _descent_start(problem))]
    hermite = solve(problem, backend="chfe", nodes=40 * max(1, math.ceil(problem.T - 1e-9)))
    if hermite.converged:        # its extremal, recomputed by the independent methods
        starts.append(("chfe", hermite))
    if previous is not None:
        starts.append(("continuation", previous))
    found = []
    for label, start in starts:
        sol = solve(problem, backend="collocation", nodes=nodes, start=start)
        found.append((label, sol))
    text = "; ".join(f"{label} {sol.pi:.10g}" if sol.converged else f"{label} failed"
                     for label, sol in found)
    ok = [(sol.pi, label, sol) for label, sol in found if sol.converged]
    if not ok:
        return None, f"collocation N={nodes}: no start converged", text
    best = min(pi for pi, _, _ in ok)
    # the first candidate within rounding of the minimum (equal PIs: the same extremal)
    _, label, sol = next(item for item in ok if item[0] <= best * (1 + 1e-9))
    return sol, f"collocation N={nodes} from {label}", text


def compute_case(case: Case, problems_dir: Path | str = PROBLEMS, previous=None):
    """The row of ``case`` and the seed Solution (for a continuation of the next T)."""
    problem = case.load(problems_dir)
    seed, seed_label, candidates = _seed(problem, case, previous)
    row = {"case": case.case, "problem": case.problem, "origin": case.origin, "T": case.T,
           "q0": Case.vector(case.q0), "v0": Case.vector(case.v0),
           "qT": Case.vector(case.qT), "vT": Case.vector(case.vT), "seed": seed_label,
           "seed_candidates": candidates,
           "settings": f"{bvp.SETTINGS} | {hermite_simpson.SETTINGS}"}
    if seed is None:
        return dict(row, status="no seed"), None
    b = bvp.extrapolated(problem, seed)
    h = hermite_simpson.extrapolated(problem, seed)
    pi = b["pi"] if b["success"] else (h["pi"] if h["success"] else float("nan"))
    agreement = abs(b["pi"] - h["pi"]) / abs(pi) if b["success"] and h["success"] else math.nan
    if not b["success"] or not h["success"]:
        status = "; ".join(f"{name} failed: {msg}" for name, ok, msg in
                           (("bvp", b["success"], b["message"]),
                            ("hs", h["success"], ", ".join(h["status"]))) if not ok)
    else:
        status = "ok" if agreement <= AGREEMENT_GOAL else "disagree"
    row.update(pi=pi, pi_bvp=b["pi"], pi_hs=h["pi"], agreement=agreement, status=status,
               bvp_error_estimate=b["error_estimate"] / abs(pi), bvp_order=b["observed_order"],
               bvp_nodes=" ".join(str(k) for k in b["nodes"]),
               hs_error_estimate=h["error_estimate"] / abs(pi), hs_order=h["observed_order"],
               hs_meshes=" ".join(str(k) for k in h["meshes"]))
    return row, seed


def compute(problems_dir: Path | str = PROBLEMS, quick: bool = False, progress=None) -> list:
    """Every row of the reference file (``progress(row)`` after each case)."""
    rows, seeds = [], {}
    for case in all_cases(problems_dir, quick):
        row, seed = compute_case(case, problems_dir, seeds.get(case.after))
        seeds[case.case] = seed
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows


def _cell(value) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return "" if value is None else str(value)


def to_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in COLUMNS])
    return buf.getvalue()


def to_markdown(rows, csv_name: str, quick: bool, command: str = "") -> str:
    done = [r for r in rows if r.get("status") == "ok"]
    worst = max((r["agreement"] for r in done), default=math.nan)
    lines = [
        "# Reference PIs (independent of the backends under test)", "",
        f"Regenerate: `{command or 'ocp-toolbox reference'}` (values in `{csv_name}`; "
        "methods in `ocp_toolbox/references/`).", "",
        "* `pi_bvp` (the reference): scipy's solve_bvp on the Euler-Lagrange two-point problem "
        "(10), J integrated as a state, two mesh halvings and Richardson extrapolation.",
        "* `pi_hs` (second opinion): Hermite-Simpson transcription of min J, IPOPT, Richardson "
        "extrapolation over the meshes N, 2N, 4N.",
        "* Both start from the same collocation solution (used only as a seed; `seed`): the "
        "smallest PI among the starts listed in `seed_candidates`.", "",
        f"{len(done)} of {len(rows)} cases agree to {AGREEMENT_GOAL:g} or better; the largest "
        f"relative disagreement between the two methods is {worst:.1e}.", "",
        *_extremals(rows), "",
        "`bvp_order` and `hs_order` are the orders observed on the unextrapolated values "
        "(4 expected); `bvp_error_estimate` and `hs_error_estimate` (relative) are the last "
        "Richardson corrections.", "",
        "| case | T [s] | q0 | qT | PI | agreement | order bvp / hs | seed | status |",
        "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pi = r.get("pi")
        lines.append(
            f"| {r['case']} | {r['T']:g} | {r['q0']} | {r['qT']} | "
            f"{'—' if pi is None or math.isnan(pi) else format(pi, '.12g')} | "
            f"{_fmt(r.get('agreement'), '.1e')} | {_fmt(r.get('bvp_order'), '.2f')} / "
            f"{_fmt(r.get('hs_order'), '.2f')} | {r['seed']} | {r['status']} |")
    return "\n".join(lines) + "\n"


def _extremals(rows) -> list[str]:
    """One line naming the cases whose seeds found different extremals."""
    several = []
    for r in rows:
        pis = [float(part.rsplit(" ", 1)[1]) for part in r.get("seed_candidates", "").split("; ")
               if part and not part.endswith("failed")]
        if len(pis) > 1 and max(pis) > min(pis) * (1 + 1e-6):
            several.append(f"{r['case']} ({', '.join(f'{p:.6g}' for p in sorted(set(pis)))})")
    if not several:
        return ["Every seed of every case converged to the same extremal."]
    return [f"Different starts found different extremals (PIs of the seeds) in {len(several)} "
            f"cases: {'; '.join(several)}. The reference is the smallest."]


def _fmt(x, spec) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def write(rows, out: Path | str, quick: bool = False, command: str = "") -> tuple[Path, Path]:
    """``out`` (CSV) and the markdown summary beside it (same stem, ``.md``), atomically;
    ``command`` is the command line quoted in the summary."""
    out = Path(out)
    md = out.with_suffix(".md")
    write_text(out, to_csv(rows))
    write_text(md, to_markdown(rows, out.name, quick, command))
    return out, md


@dataclass(frozen=True)
class Reference:
    """One row of the reference file."""

    case: str
    problem_name: str
    T: float
    q0: tuple
    v0: tuple
    qT: tuple
    vT: tuple
    pi: float
    agreement: float
    status: str

    def problem(self, problems_dir: Path | str = PROBLEMS):
        """The case as a Problem (the shipped file with these boundary values)."""
        return Case(self.case, self.problem_name, "", self.T, self.q0, self.v0, self.qT,
                    self.vT).load(problems_dir)


def load(path: Path | str = DEFAULT_FILE) -> dict[str, Reference]:
    """The reference file as ``{case: Reference}``; an InputError names a malformed cell."""
    from ..config import read_text
    path = Path(path)
    out = {}
    for i, r in enumerate(csv.DictReader(io.StringIO(read_text(path))), start=2):
        try:
            vec = lambda key: tuple(float(v) for v in json.loads(r[key]))
            out[r["case"]] = Reference(r["case"], r["problem"], float(r["T"]), vec("q0"),
                                       vec("v0"), vec("qT"), vec("vT"),
                                       float(r["pi"] or "nan"),
                                       float(r["agreement"] or "nan"), r["status"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"line {i}: expected the columns {', '.join(COLUMNS)} with "
                             f"numbers and JSON lists ({exc})", str(path)) from None
    return out


__all__ = ["AGREEMENT_GOAL", "COLUMNS", "Reference", "compute", "compute_case", "load",
           "to_csv", "to_markdown", "write"]
