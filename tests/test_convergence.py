"""Refinement study (Section IV-D): convergence rates of CHFE and QHFE.

q* and u* come from QHFE with N = 400 (its error there, ~1e-12, is far below the coarse errors).
Errors are L2 norms over [0, T]. Gauss collocation with 2 (cubic) and 3+1 (quintic) points is
superconvergent: expected rates h^4 and h^6 for q, u and PI; the residual norms (18)-(19) are
set by the polynomial degree of q̈ and ü, h^2 (cubic) and h^4 (quintic). The fitted slopes must be
within 0.25 of these (the paper measured 3.5/3 for CHFE and 4/4 for QHFE, Table 2)."""
import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.hermite import gauss_points

RATES = {"chfe": {"q": 4, "u": 4, "f_m": 2, "f_c": 2},
         "qhfe": {"q": 6, "u": 6, "f_m": 4, "f_c": 4}}
# The finest N keeps the errors above ~1e-11: below that the roundoff floor of the collocation
# system (~1e-12 for u of size 10; its condition number grows as h^-2) bends the curve.
# two_link's QHFE is pre-asymptotic at N = 5 (slope 7.4 from 5 to 10), so it starts at 8.
MESHES = {("chfe", "one_link"): [10, 20, 40, 80], ("chfe", "two_link"): [10, 20, 40, 80],
          ("qhfe", "one_link"): [5, 10, 20, 40], ("qhfe", "two_link"): [8, 16, 32, 64]}


@pytest.mark.parametrize("robot", ["one_link", "two_link"])
@pytest.mark.parametrize("backend", ["chfe", "qhfe"])
def test_convergence_rates(robot, backend):
    from conftest import PROBLEMS
    p = ot.load_problem(PROBLEMS / f"{robot}.toml")
    ref = ot.solve(p, backend="qhfe", nodes=400)
    t, w = gauss_points(np.linspace(0, p.T, 401), 8)
    Ns, expected = MESHES[backend, robot], RATES[backend]
    errs = {k: [] for k in expected}
    for N in Ns:
        s = ot.solve(p, backend=backend, nodes=N)
        assert s.converged
        errs["q"].append(np.sqrt(np.sum(w * np.sum((s.q(t) - ref.q(t)) ** 2, 0))))
        errs["u"].append(np.sqrt(np.sum(w * np.sum((s.u(t) - ref.u(t)) ** 2, 0))))
        errs["f_m"].append(s.f_m)
        errs["f_c"].append(s.f_c)
    h = np.log(p.T / np.array(Ns))
    for key, rate in expected.items():
        fitted = np.polyfit(h, np.log(errs[key]), 1)[0]
        assert abs(fitted - rate) < 0.25, (key, fitted)
