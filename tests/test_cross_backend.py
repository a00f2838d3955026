"""Every backend on the same problems: shipped ones plus seeded random boundary values and T.

Each backend runs at a resolution per second of horizon (``RATES``) and is compared with QHFE at
150 elements per second. At these resolutions the PI errors measured by the convergence tests are
far below the tolerance: CHFE ~ h^4 (h = 1/60 s: ~2e-8 relative on two_link), QHFE and Legendre
collocation of degree 3 ~ h^6, direct shooting's RK4 ~ (h/4)^4 (~2e-8), indirect shooting at
CVODES's 1e-12 tolerances. RTOL = 1e-6 leaves a factor of ~50 over the largest of these, and is
~1000 times smaller than the gap to another extremal of these problems (PI differences of 1e-3 and
more), so a backend that converges to another extremal, or reports convergence without having
solved, fails the test.
"""
import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends import BACKENDS

RATES = {"chfe": 60, "qhfe": 30, "collocation": 20, "direct-shooting": 40,
         "indirect-shooting": 60}
RTOL = 1e-6


def _cases():
    from conftest import PROBLEMS
    rng = np.random.default_rng(2026)
    out = []
    for name in ("one_link", "two_link"):
        base = ot.load_problem(PROBLEMS / f"{name}.toml")
        out.append((f"{name}-shipped", base))
        for k in range(3):
            T = float(rng.uniform(0.8, 5.0))
            qT = base.boundary.q0 + rng.uniform(-1.0, 1.0, base.n)
            out.append((f"{name}-random{k}-T{T:.2f}", base.with_boundary(T=T, qT=qT)))
    return out


CASES = _cases()


@pytest.mark.parametrize("label,problem", CASES, ids=[c[0] for c in CASES])
def test_every_backend_agrees_on_pi(label, problem):
    ref = ot.solve(problem, backend="qhfe", nodes=int(np.ceil(150 * problem.T)))
    assert ref.converged, ref.message
    failures = []
    for backend in BACKENDS:
        nodes = int(np.ceil(RATES.get(backend, 40) * problem.T))
        sol = ot.solve(problem, backend=backend, nodes=nodes)
        if not sol.converged:
            failures.append(f"{backend}: {sol.status_name} ({sol.message})")
            continue
        assert sol.metrics["boundary_error"] < 1e-6, (backend, sol.metrics["boundary_error"])
        rel = abs(sol.pi - ref.pi) / ref.pi
        assert rel < RTOL, (backend, sol.pi, ref.pi, rel)
    # on these short, smooth problems every backend converges from its default start
    assert not failures, failures
