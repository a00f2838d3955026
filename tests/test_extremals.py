"""The one extremal rule (ocp_toolbox.extremals) and the columns of Solution.to_dict() that
reach cases.csv without code: minimality decides the star when a row has it; the PI above the
lowest one found at the point is a separate column (pi_excess)."""
import pytest

from ocp_toolbox.extremals import RTOL, classify, flag, pick
from ocp_toolbox.studies.results import flag_extremals, read_cases, write_cases


def row(pi, minimality=None, T=5.0, converged=True):
    r = {"problem": "p", "T": T, "qT": None, "converged": converged, "pi": pi}
    if minimality is not None:
        r["minimality"] = minimality
    return r


@pytest.mark.parametrize("minimality, ratio, extremal", [
    ("not-a-minimum", 1.0, "non-min"),        # the lowest found, but its test says no
    ("not-a-minimum", 1.5, "non-min"),
    ("local-minimum", 1.0 + RTOL / 2, "min"),
    ("local-minimum", 1.5, "local-min"),      # another local minimum (IPOPT from some starts)
    ("unknown", 1.0 + RTOL / 2, "min"),
    ("unknown", 1.0 + 2 * RTOL, "non-min"),   # no test: above the lowest found is the rule
    (None, 1.0 + 2 * RTOL, "non-min"),        # a row without the column is "unknown"
])
def test_rule_table(minimality, ratio, extremal):
    assert classify(10.0 * ratio, 10.0, minimality) == extremal


def test_flag_keeps_lowest_found_apart_from_minimality():
    rows = [row(5.0), row(5.0 * 1.02, "local-minimum"), row(5.0 * 1.02, "not-a-minimum"),
            row(5.0, "not-a-minimum"), row(None, converged=False), row(9.0, T=6.0)]
    flag_extremals(rows, 1e-3)
    assert [r["extremal"] for r in rows] == ["min", "local-min", "non-min", "non-min", "", "min"]
    assert rows[1]["pi_excess"] == pytest.approx(0.02, rel=1e-12)
    assert rows[3]["pi_excess"] == 0.0 and rows[4]["pi_excess"] is None


def test_pick_prefers_the_first_on_the_lowest_extremal():
    assert pick([{"converged": True, "pi": 16.863}, {"converged": True, "pi": 17.309}]) == 0
    assert pick([{"converged": False, "pi": None}, {"converged": True, "pi": 5.7}]) == 1
    # within the tolerance the first is kept; a proven non-minimum is kept only if alone
    assert pick([{"converged": True, "pi": 5.6953}, {"converged": True, "pi": 5.69}]) == 0
    assert pick([{"converged": True, "pi": 5.0, "minimality": "not-a-minimum"},
                 {"converged": True, "pi": 5.2}]) == 1
    assert pick([{"converged": False, "pi": None}]) is None


def test_new_solution_keys_reach_cases_csv_typed(tmp_path):
    """Keys of Solution.to_dict() the table does not know get a column of their own, before
    message, and read back with their types."""
    rows = [dict(row(5.0, "local-minimum"), backend="chfe", nodes=20, start="cold",
                 status="converged", case_id="a", pi_error_estimate=3e-9, message="ok"),
            dict(row(7.0), backend="qhfe", nodes=20, start="cold", status="converged",
                 case_id="b", message="ok")]
    flag(rows)
    path = tmp_path / "cases.csv"
    write_cases(path, rows)
    header = path.read_text().splitlines()[0].split(",")
    assert header[-3:] == ["minimality", "pi_error_estimate", "message"]
    back = read_cases(path)
    assert back[0]["minimality"] == "local-minimum" and back[0]["pi_error_estimate"] == 3e-9
    assert back[1]["minimality"] is None and back[1]["pi_error_estimate"] is None


def test_estimates_widen_the_comparison_in_compare():
    """A coarse solve whose PI is 1 % low by its discretization error (estimate 1.1e-2, as
    chfe at N = 60 on two_link at T = 12 s) is no evidence that the accurate solutions lie on
    another extremal: with the estimates they are all "min"; a PI 4.7 times the lowest still
    is another local minimum."""
    rows = [{"converged": True, "pi": 2.4011536, "minimality": "unknown",
             "pi_error_estimate": 1.1e-2},
            {"converged": True, "pi": 2.4270053, "minimality": "local-minimum",
             "pi_error_estimate": 1.0e-7},
            {"converged": True, "pi": 11.334886, "minimality": "local-minimum",
             "pi_error_estimate": 9.6e-7}]
    flag(rows)
    assert [r["extremal"] for r in rows] == ["min", "local-min", "local-min"]
    flag(rows, estimates=True)
    assert [r["extremal"] for r in rows] == ["min", "min", "local-min"]
    assert rows[1]["pi_excess"] == pytest.approx(2.4270053 / 2.4011536 - 1)
