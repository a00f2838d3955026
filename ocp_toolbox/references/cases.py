"""The cases of ``results/references.csv``: shipped problems and seeded random boundary values.

* one_link and two_link (``studies/problems/*.toml``) at T = 1, 2, …, 10 s with their shipped
  boundary values;
* two_link's experiment 2, q(T) = (1.1, 1.2) at T = 3 s;
* :data:`RANDOM_CASES` seeded random rest-to-rest problems per robot: q0 uniform in
  [−1, 1] rad per joint, qT = q0 + a uniform move in [−1.2, 1.2] rad, T uniform in [1, 10] s
  (rounded to 3 decimals in q, 2 in T, so the file states them exactly);
* the 3-joint ``ur5_arm3`` problem at its T = 2 s.

``--quick`` keeps the shipped one_link and two_link problems at T = 1 s.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import load_problem
from ..problem import Problem

RANDOM_CASES = 8
RANDOM_SEED = {"one_link": 1301, "two_link": 1302}
HORIZONS = tuple(float(T) for T in range(1, 11))


@dataclass(frozen=True)
class Case:
    """One reference problem: a shipped problem file with these boundary values."""

    case: str
    problem: str
    origin: str
    T: float
    q0: tuple
    v0: tuple
    qT: tuple
    vT: tuple
    #: the case whose seed is continued in T (the previous T of a sweep), or ""
    after: str = ""

    def load(self, problems_dir: Path | str) -> Problem:
        base = load_problem(Path(problems_dir) / f"{self.problem}.toml")
        return base.with_boundary(T=self.T, q0=self.q0, v0=self.v0, qT=self.qT, vT=self.vT)

    @staticmethod
    def vector(values) -> str:
        return json.dumps([float(v) for v in values])


def _floats(values) -> tuple:
    return tuple(float(v) for v in values)


def _shipped(name: str, problems_dir: Path, horizons) -> list[Case]:
    b = load_problem(problems_dir / f"{name}.toml").boundary
    out, prev = [], ""
    for T in horizons:
        c = Case(f"{name}-T{T:g}", name, "shipped", float(T), _floats(b.q0), _floats(b.v0),
                 _floats(b.qT), _floats(b.vT), after=prev)
        out.append(c)
        prev = c.case
    return out


def _random(name: str, n: int) -> list[Case]:
    rng = np.random.default_rng(RANDOM_SEED[name])
    out = []
    for k in range(RANDOM_CASES):
        q0 = np.round(rng.uniform(-1.0, 1.0, n), 3)
        qT = np.round(q0 + rng.uniform(-1.2, 1.2, n), 3)
        T = round(float(rng.uniform(1.0, 10.0)), 2)
        zero = (0.0,) * n
        out.append(Case(f"{name}-random{k}", name, f"random (seed {RANDOM_SEED[name]})", T,
                        _floats(q0), zero, _floats(qT), zero))
    return out


def all_cases(problems_dir: Path | str, quick: bool = False) -> list[Case]:
    """Every case of the reference file (or the quick subset), in file order."""
    d = Path(problems_dir)
    if quick:
        return _shipped("one_link", d, (1.0,)) + _shipped("two_link", d, (1.0,))
    two = load_problem(d / "two_link.toml").boundary
    experiment2 = Case("two_link-experiment2-T3", "two_link", "experiment 2 (qT = (1.1, 1.2))",
                       3.0, _floats(two.q0), _floats(two.v0), (1.1, 1.2), _floats(two.vT))
    ur5 = load_problem(d / "ur5_arm3.toml").boundary
    return (_shipped("one_link", d, HORIZONS) + _shipped("two_link", d, HORIZONS)
            + [experiment2] + _random("one_link", 1) + _random("two_link", 2)
            + [Case("ur5_arm3-T2", "ur5_arm3", "shipped", float(ur5.T), _floats(ur5.q0),
                    _floats(ur5.v0), _floats(ur5.qT), _floats(ur5.vT))])
