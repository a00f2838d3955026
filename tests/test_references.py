"""The committed reference PIs (results/references.csv) and every backend against them.

The references come from two methods that are not the backends under test
(:mod:`ocp_toolbox.references`: solve_bvp with mesh halving and Richardson extrapolation, and a
Hermite–Simpson transcription with IPOPT and Richardson extrapolation); they agree to 5e-14 or
better on every case (``results/references.md``), far below the backends' errors here (1e-8 and
more), so a backend's error against them is its own discretization error.

Each backend runs at two resolutions N and 2N (N per second of horizon, ``CONVERGENCE``) and
must show (1) a relative PI error at N below the bound written next to it, and (2) the
observed order log2(e_N / e_2N) of its method: CHFE h⁴ and QHFE h⁶ (Gauss collocation of
(10)), Legendre collocation of degree 3 h⁶ (its quadrature order 2d), RK4 h⁴ (direct shooting
in h/substeps, indirect shooting in its RK4 step). The order test is what makes the references
matter: a reference off by more than about e_2N / 10 would bend the observed order, and the
errors at 2N are 1e-9 to 3e-7.
"""
import math

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox import references
from ocp_toolbox.cli import main
from ocp_toolbox.references.cases import all_cases

from conftest import PROBLEMS

REFS = references.load()

#: backend -> (options, N per second of horizon, order p, bound on the relative PI error at N)
#: The bounds are the largest error measured on the cases below at N, times 3 (the error
#: constants vary by a factor of ~3 between the arms and horizons, as measured):
CONVERGENCE = {
    # CHFE, h = 1/20 s: 3.8e-7 (one_link), 1.3e-6 (two_link T = 1), 1.2e-7 (two_link T = 2)
    "chfe": ({}, 20, 4, 4e-6),
    # QHFE, h = 1/5 s: 7.2e-7, 6.6e-6, 7.5e-6
    "qhfe": ({}, 5, 6, 2.5e-5),
    # collocation (Legendre, degree 3), h = 1/5 s: 8.9e-7, 1.8e-5, 2.2e-5
    "collocation": ({}, 5, 6, 7e-5),
    # direct shooting, 4 RK4 substeps, h = 1/10 s: 4.3e-7, 3.5e-6, 4.0e-6
    "direct-shooting": ({}, 10, 4, 1.2e-5),
    # indirect shooting, RK4 with h = 1/50 s, output on the same grid: 4.9e-7, 3.4e-6, 3.6e-6
    "indirect-shooting": ({"steps": None}, 50, 4, 1.1e-5),
}
#: window of the observed order around p: the coarse meshes are near the asymptotic range
#: (measured 3.96–4.13 for the h⁴ methods, 5.9–6.1 for the h⁶ ones on these cases)
ORDER_WINDOW = (-0.5, 1.0)
#: the shipped boundary values at T = 1 and 2 s and a seeded random problem of the file
CASES = ["one_link-T1", "two_link-T1", "two_link-T2", "one_link-random7"]


def relative_error(backend, problem, ref, nodes, options):
    opts = dict(options)
    if "steps" in opts:
        opts["steps"] = nodes                  # one RK4 step per output interval
    sol = ot.solve(problem, backend=backend, nodes=nodes, **opts)
    assert sol.converged, (backend, nodes, sol.message)
    return abs(sol.pi / ref - 1)


@pytest.mark.parametrize("backend", list(CONVERGENCE))
@pytest.mark.parametrize("case", CASES)
def test_backend_converges_to_the_reference_at_its_order(backend, case):
    ref = REFS[case]
    problem = ref.problem()
    options, rate, order, bound = CONVERGENCE[backend]
    N = math.ceil(rate * problem.T)
    coarse = relative_error(backend, problem, ref.pi, N, options)
    fine = relative_error(backend, problem, ref.pi, 2 * N, options)
    assert coarse < bound, (backend, case, N, coarse)
    observed = math.log2(coarse / fine)
    assert order + ORDER_WINDOW[0] < observed < order + ORDER_WINDOW[1], (
        backend, case, coarse, fine, observed)


@pytest.mark.parametrize("backend", ["chfe", "qhfe", "collocation", "direct-shooting"])
def test_backend_converges_to_the_reference_on_a_longer_random_problem(backend):
    """one_link-random7 above is short (T = 1.08 s); one_link-random2 has T = 3.7 s. Indirect
    shooting is left out: from its cubic start it converges there to another extremal (PI 1.64
    times the reference at 185 output intervals), which compare and the studies flag."""
    test_backend_converges_to_the_reference_at_its_order(backend, "one_link-random2")


def test_committed_file_covers_every_case_and_the_methods_agree():
    cases = all_cases(PROBLEMS)
    assert [c.case for c in cases] == list(REFS)
    for c in cases:
        r = REFS[c.case]
        assert (r.T, r.q0, r.v0, r.qT, r.vT) == (c.T, c.q0, c.v0, c.qT, c.vT), c.case
        assert r.status == "ok" and r.agreement <= references.AGREEMENT_GOAL, (c.case, r)
    # the converged value at T = 8 s, and the values the README quotes
    assert REFS["two_link-T8"].pi == pytest.approx(3.6449461, abs=5e-8)
    assert REFS["one_link-T1"].pi == pytest.approx(8.34153491, abs=5e-9)
    assert REFS["two_link-T1"].pi == pytest.approx(32.0009123, abs=5e-8)
    assert REFS["two_link-experiment2-T3"].pi == pytest.approx(16.8626858, abs=5e-8)


def test_reference_command_reproduces_the_committed_values(tmp_path, capsys):
    out = tmp_path / "quick.csv"
    assert main(["reference", "--quick", "--out", str(out)]) == 0
    quick = references.load(out)
    assert list(quick) == ["one_link-T1", "two_link-T1"]
    for case, r in quick.items():
        # the same computation on another run or machine differs by rounding only
        assert r.pi == pytest.approx(REFS[case].pi, rel=1e-12), case
    assert (tmp_path / "quick.md").read_text().startswith("# Reference PIs")
    assert "wrote" in capsys.readouterr().out


def test_reference_command_bad_input(tmp_path, capsys):
    assert main(["reference", "--quick"]) == 2          # would replace the full file
    assert "--out" in capsys.readouterr().err
    assert main(["reference", "--out", str(tmp_path / "refs.txt")]) == 2
    assert main(["reference", "--out", str(tmp_path / "missing" / "r.csv")]) == 2
    assert not list(tmp_path.iterdir())


def test_load_names_the_file_and_line_of_a_bad_cell(tmp_path):
    import csv
    with open(references.DEFAULT_FILE, encoding="utf-8") as f:
        rows = list(csv.reader(f))
    rows[2][rows[0].index("T")] = "two"
    bad = tmp_path / "r.csv"
    with open(bad, "w", encoding="utf-8", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    with pytest.raises(ot.InputError, match=r"r\.csv.*line 3"):
        references.load(bad)


def test_seed_records_the_extremals_it_found():
    """At T = 7 s the continuation in T stays on a branch with a higher PI; the reference is
    the minimum of the starts and the file says which start gave it."""
    import csv
    with open(references.DEFAULT_FILE, encoding="utf-8") as f:
        row = next(r for r in csv.DictReader(f) if r["case"] == "two_link-T7")
    found = dict(part.split(" ") for part in row["seed_candidates"].split("; "))
    assert float(found["continuation"]) > float(row["pi"]) * 1.005
    assert row["seed"].endswith("from cubic")
    assert float(row["pi"]) == pytest.approx(min(map(float, found.values())), rel=1e-8)
    assert np.isfinite(float(row["bvp_error_estimate"]))
