"""The staged NLP of the direct backends and their tuning (issue 14, "fair, tuned baselines").

The derivatives IPOPT is given (gradient, constraint Jacobian, Hessian of the Lagrangian,
assembled from per-stage AD) must be CasADi's own derivatives of the same NLP: checked at
random points, to rounding (measured: 4e-16 on the Hessian, 1.3e-15 on the Jacobian).
"""
import dataclasses
import json
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.api import transcribe
from ocp_toolbox.backends.nlp_structure import StagedNLP

from conftest import PROBLEMS

DIRECT = ("collocation", "direct-shooting")


def _dense(m):
    return np.asarray(ca.densify(m), float)


@pytest.mark.parametrize("backend,nodes", [("collocation", 7), ("direct-shooting", 6)])
@pytest.mark.parametrize("bounded", [False, True])
def test_stage_derivatives_are_casadis(two_link, backend, nodes, bounded):
    p = dataclasses.replace(two_link, torque_max=np.array([10.0, 10.0])) if bounded else two_link
    H1, H0 = _against_casadi(transcribe(p, backend=backend, nodes=nodes), p)
    assert H1.nnz() == ca.triu(H0).nnz()          # no structural entry more than CasADi's


@pytest.mark.parametrize("bounded", [False, True])
def test_composed_shooting_stage_derivatives_are_casadis(two_link, bounded, monkeypatch):
    """The composed stage functions of direct shooting (those of ur5_arm3 and ur5, whose stage
    expanded as one SX expression is too large to compile) forced on two_link: the NLP's
    derivatives are CasADi's own to rounding (measured 3e-16 relative on the stage Hessian).
    The composed Hessian block of (x_k, u_k, u'_k, u_k+1, u'_k+1) is dense, so its pattern holds
    CasADi's and may be larger."""
    from ocp_toolbox.backends import clear_cache, direct_shooting
    monkeypatch.setattr(direct_shooting, "COMPOSED_ABOVE", 0)
    clear_cache()                                 # the transcriptions built with the SX stage
    try:
        p = dataclasses.replace(two_link, torque_max=np.array([10.0, 10.0])) if bounded \
            else two_link
        tr = transcribe(p, backend="direct-shooting", nodes=6)
        assert tr.composed and tr.staged.stage.hess.is_a("MXFunction")
        H1, H0 = _against_casadi(tr, p)
        assert set(zip(*ca.triu(H0).sparsity().get_triplet())) <= \
            set(zip(*H1.sparsity().get_triplet()))
    finally:
        clear_cache()


def test_large_models_compose_the_shooting_stage():
    """ur5_arm3's stage: composed, and the size its library is judged by counts the right
    side's derivatives that it calls (the composed functions' own MX instructions do not)."""
    from ocp_toolbox import codegen
    p = ot.load_problem(PROBLEMS / "ur5_arm3.toml")
    tr = transcribe(p, backend="direct-shooting", nodes=4)
    two = transcribe(ot.load_problem(PROBLEMS / "two_link.toml"), backend="direct-shooting",
                     nodes=4)
    assert tr.composed and not two.composed
    hess = tr.staged.stage.hess
    assert codegen.instructions([hess]) > hess.n_instructions() + 5000    # f's Hessian: 5 062


def _against_casadi(tr, p):
    """Compare the staged NLP's functions with CasADi's own derivatives of the same NLP at a
    random point; (the staged Hessian, CasADi's)."""
    reference = ca.nlpsol("reference", "ipopt", tr.nlp, {"ipopt.print_level": 0,
                                                        "print_time": False})
    mine = tr.staged.functions
    rng = np.random.default_rng(0)
    x, lam = rng.normal(size=tr.nx), rng.normal(size=tr.ng)
    pv = tr.parameter_values(p)
    H0 = reference.get_function("nlp_hess_l")(x, pv, 1.3, lam)
    H1 = mine["hess_lag"](x, pv, 1.3, lam)
    assert H1.sparsity().is_triu()
    np.testing.assert_allclose(_dense(H1), _dense(ca.triu(H0)), atol=1e-14, rtol=0)
    np.testing.assert_allclose(_dense(mine["jac_g"](x, pv)[1]),
                               _dense(reference.get_function("nlp_jac_g")(x, pv)[1]),
                               atol=1e-13, rtol=0)
    np.testing.assert_allclose(_dense(mine["grad_f"](x, pv)[1]),
                               _dense(reference.get_function("nlp_grad_f")(x, pv)[1]),
                               atol=1e-14, rtol=0)
    return H1, H0


@pytest.mark.parametrize("backend", DIRECT)
def test_compiled_stage_functions_change_nothing(two_link, backend):
    """The compiled stage functions (when a compiler is there) give the interpreted results
    bit for bit: the same PI, and a solve with the interpreted ones agrees exactly."""
    tr = transcribe(two_link, backend=backend, nodes=10)
    status = tr.wait_compiled()
    assert status.startswith(("compiled", "interpreted"))
    sol = ot.solve(two_link, backend=backend, nodes=10)
    interp = StagedNLP(*tr.staged._args)
    solver = ca.nlpsol("interp", "ipopt", interp.nlp(),
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10,
                        "ipopt.sb": "yes", **interp.functions})
    x0, _ = tr.initial_guess(two_link, "cubic")
    lbx, ubx, lbg, ubg = tr.torque_bounds(two_link)
    res = solver(x0=x0, p=tr.parameter_values(two_link), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    assert float(res["f"]) == pytest.approx(sol.info["nlp_cost"], rel=1e-13)


@pytest.mark.parametrize("backend", DIRECT)
def test_a_new_N_solves_compiled_from_its_first_solve(two_link, backend):
    """Once the stage functions of a structure are compiled, a transcription at another N (a
    pi_tol level, a sweep in N) is built with them: its first solve is compiled too. (It ran
    interpreted while its own background thread fetched the same library.)"""
    status = transcribe(two_link, backend=backend, nodes=10).wait_compiled()
    if not status.startswith("compiled"):
        pytest.skip(f"no compiled stage functions here: {status}")
    tr = transcribe(two_link, backend=backend, nodes=13)
    assert tr.current_nlp().compiled
    sol = ot.solve(two_link, backend=backend, nodes=13)
    assert sol.converged and sol.info["jit"].startswith("compiled")


FRESH_PROCESS = """
import json, sys
import ocp_toolbox as ot
p = ot.load_problem(sys.argv[1])
s = ot.solve(p, backend=sys.argv[2], nodes=11)
print(json.dumps({"converged": s.converged, "jit": s.info["jit"]}))
"""


@pytest.mark.parametrize("backend", DIRECT)
def test_a_fresh_process_solves_compiled_from_its_first_solve(two_link, backend):
    """The stage libraries on disk are found by a content key, without generating their C
    source: the first solve of a new process is compiled, not interpreted while a thread
    fetches them."""
    status = transcribe(two_link, backend=backend, nodes=10).wait_compiled()
    if not status.startswith("compiled"):
        pytest.skip(f"no compiled stage functions here: {status}")
    proc = subprocess.run([sys.executable, "-c", FRESH_PROCESS,
                           str(PROBLEMS / "two_link.toml"), backend],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["converged"]
    assert out["jit"].startswith("compiled, cached"), out["jit"]


def test_shooting_stage_does_not_depend_on_N(two_link):
    # one compiled library serves every N: the stage functions are the same functions
    a = transcribe(two_link, backend="direct-shooting", nodes=10).staged.stage
    b = transcribe(two_link, backend="direct-shooting", nodes=17).staged.stage
    for fa, fb in zip(a.bundle(), b.bundle()):
        assert str(fa) == str(fb) and fa.n_instructions() == fb.n_instructions()
        assert fa.serialize() == fb.serialize()


# -- the competent user's baseline -----------------------------------------------------------------
def test_opti_hermite_simpson_baseline(two_link):
    from ocp_toolbox.baselines import OptiHermiteSimpson
    ref = 32.0009123                                  # two_link T = 1 (README)
    errors = []
    for N in (10, 20):
        out = OptiHermiteSimpson(two_link, N).solve(two_link)
        assert out["return_status"] == "Solve_Succeeded"
        errors.append(abs(out["pi"] / ref - 1))
    # Hermite-Simpson is 4th order (measured errors 1.50e-4 and 9.4e-6: ratio 16.0)
    assert np.log2(errors[0] / errors[1]) == pytest.approx(4.0, abs=0.2)
    # at N = 40 it reaches the 1e-6 of the head-to-head (measured 5.9e-7), and it reuses
    # itself at another T (parameters, no rebuild)
    opti = OptiHermiteSimpson(two_link, 40)
    assert abs(opti.solve(two_link)["pi"] / ref - 1) < 1e-6
    three = opti.solve(two_link.with_horizon(3.0))
    assert three["return_status"] == "Solve_Succeeded"
    # collocation's PI at T = 3 (the stiffness study's); h = 0.075 here: measured 5.1e-5 off
    assert three["pi"] == pytest.approx(9.36145558, rel=1e-4)


def test_head_to_head_and_tuning_benchmark_run(two_link):
    from ocp_toolbox.baselines import TUNING_VARIANTS, head_to_head, tuning_benchmark
    rows = head_to_head(two_link, rounds=1)
    assert [r["method"] for r in rows] == ["collocation", "opti hermite-simpson"]
    for r in rows:
        assert abs(r["pi"] / 32.0009123 - 1) < 1e-6 and r["median_wall_s"] > 0
    picked = {k: TUNING_VARIANTS[k] for k in ("casadi derivatives (MX)", "shipped")}
    rows = tuning_benchmark(two_link, "collocation", 10, rounds=1, variants=picked)
    assert [r["setting"] for r in rows] == list(picked)
    # the former setting and the shipped one solve the same NLP to the same cost
    assert rows[0]["cost"] == pytest.approx(rows[1]["cost"], rel=1e-13)
    assert all(r["return_status"] == "Solve_Succeeded" for r in rows)
