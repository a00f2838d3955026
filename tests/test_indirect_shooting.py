"""The indirect-shooting backend: shooting on the boundary-value problem (10).

Reference PIs are those of ``results/references.csv`` (see test_hfe.py). The tolerances are
set from measured errors at the defaults (nodes = 100 output intervals, RK4 with 10 steps each,
i.e. 1000 steps on [0, 1]): the PI differs from CVODES at 1e-12 by 2e-11 (two_link, T = 1) and
from the references by 3e-10 and 6e-10, below their printed precision (32.0009123 is ±1.6e-9
relative); ‖fᵐ‖, ‖fᶜ‖ are the O(h⁴) error of the quintic Hermite output interpolant
(two_link: 3.8e-8 and 5.5e-7 at h = 1/100 s).

The failure-horizon scan and the integrator timings are measurements, not tests: they live in
``studies/indirect_shooting_scan.py`` (``scan [DAMPING]``, ``bench``; results in
``results/indirect_shooting/``); ``python -m pytest -m slow`` runs the scan as a check.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox import cli, codegen
from ocp_toolbox.backends import clear_cache
from ocp_toolbox.config import load_problem
from ocp_toolbox.equations import optimality_conditions
from ocp_toolbox.metrics import oscillation_period

from conftest import PROBLEMS, study_script

PI_ONE_LINK_T1 = 8.34153491
PI_TWO_LINK_T1 = 32.0009123
EXACT_PERIOD = 2.0607891710026305
BACKEND = "indirect-shooting"
# nodes = 100 (the default output grid) keeps the fixed default steps = 1000 that these tests
# measure; without nodes, steps or pi_tol a solve meets pi_tol = 1e-6 (tests/test_accuracy.py)
#: two_link (qT = (0.8, 1.0)): single shooting from the cold start fails here with every
#: damping (scan_failure_horizon; with the default armijo damping every T from 5.0 to 10 s
#: fails), while CHFE and 16-segment shooting reach the minimum 5.6953 (results/references.csv)
T_SINGLE_FAILS = 5.0


@pytest.fixture(scope="module")
def two_link_T1(two_link):
    return ot.solve(two_link, backend=BACKEND, nodes=100)


@pytest.fixture(scope="module")
def chfe_long(two_link):
    """CHFE at N = 60 T where single shooting fails: the minimum, PI 5.6953."""
    sol = ot.solve(two_link.with_horizon(T_SINGLE_FAILS), backend="chfe",
                   nodes=int(60 * T_SINGLE_FAILS))
    assert sol.converged, sol.message
    return sol


# -- reference values -----------------------------------------------------------------------------
def test_one_link_reference(one_link):
    sol = ot.solve(one_link, backend=BACKEND, nodes=100)
    assert sol.converged, sol.message
    assert abs(sol.pi / PI_ONE_LINK_T1 - 1) < 1e-8
    assert sol.f_m < 1e-7 and sol.f_c < 1e-6          # measured 2.7e-9, 2.5e-8 (h = 1/100 s)
    assert sol.metrics["boundary_error"] <= 1e-9      # the Newton tolerance on q(T), q̇(T)


def test_two_link_reference(two_link_T1):
    sol = two_link_T1
    assert sol.converged, sol.message
    assert abs(sol.pi / PI_TWO_LINK_T1 - 1) < 1e-8
    assert sol.f_m < 1e-6 and sol.f_c < 1e-5          # measured 6.7e-8, 4.8e-7 (1000 steps)
    assert sol.metrics["boundary_error"] <= 1e-9
    assert sol.info["integrator"] == "rk4" and sol.info["segments"] == 1
    assert len(sol.info["u0"]) == 2 and len(sol.info["du0"]) == 2
    # q(0), q̇(0) are exact: they are not unknowns
    np.testing.assert_array_equal(sol.q(0.0), two_link_T1.problem.boundary.q0)


def test_newton_converges_quadratically(two_link_T1):
    res = [h["residual_norm"] for h in two_link_T1.history]
    assert len(res) == two_link_T1.niter
    # exact Jacobian (AD of the RK4 map): the last steps square the residual
    for a, b in zip(res[1:-1], res[2:]):
        assert b < 10 * a**2 or b < 1e-12


def test_cvodes_agrees_with_rk4(two_link, two_link_T1):
    cv = ot.solve(two_link, backend=BACKEND, integrator="cvodes")
    assert cv.converged, cv.message
    # RK4's PI error at 1000 steps: measured 2e-11 against CVODES at 1e-12
    assert abs(cv.pi / two_link_T1.pi - 1) < 1e-9
    np.testing.assert_allclose(cv.info["u0"], two_link_T1.info["u0"], rtol=1e-7)


def test_nodes_sets_the_output_grid_only(two_link, two_link_T1):
    """The interpolants pass through every RK4 step, so PI, ‖fᵐ‖ and ‖fᶜ‖ do not depend on
    nodes (with nodes = 1 they once gave PI 27.011 for 32.0009): identical to the last bit at
    nodes = 1, 7 and 100; nodes sets Solution.t only."""
    for nodes in (1, 7):
        sol = ot.solve(two_link, backend=BACKEND, nodes=nodes)
        assert sol.converged and sol.t.size == nodes + 1
        assert (sol.pi, sol.f_m, sol.f_c) == (two_link_T1.pi, two_link_T1.f_m, two_link_T1.f_c)
        np.testing.assert_allclose(sol.nodal["q"][:, -1], two_link_T1.nodal["q"][:, -1],
                                   atol=1e-12)


def test_residuals_fall_with_the_steps(two_link, two_link_T1):
    """‖fᵐ‖ and ‖fᶜ‖ of the interpolant through the RK4 steps fall as (T/steps)³: halving the
    step divides them by 8 (measured 8.00 and 8.00 from 500 to 1000 steps), while the PI
    moves by RK4's error (measured 3.2e-10)."""
    coarse = ot.solve(two_link, backend=BACKEND, steps=500)
    assert coarse.converged and two_link_T1.info["rk4_steps"] == 1000
    assert 7 < coarse.f_m / two_link_T1.f_m < 9 and 7 < coarse.f_c / two_link_T1.f_c < 9
    assert abs(coarse.pi / two_link_T1.pi - 1) < 1e-9


def test_explicit_right_hand_side_solves_the_optimality_conditions(two_link):
    """q̈ and ü from the backend's ODE make the residuals of (10) vanish at any state."""
    from ocp_toolbox.api import transcribe
    tr = transcribe(two_link, BACKEND)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(8, 20)) * np.array([1, 1, 1, 1, 20, 20, 20, 20])[:, None]
    acc = np.asarray(tr.fun_acc.map(20)(x))
    z = np.vstack([x[:4], acc[:2], x[4:], acc[2:]])
    r = np.asarray(optimality_conditions(two_link.model).mapped("residual", 20)(z))
    assert np.max(np.abs(r)) < 1e-9 * max(1.0, np.max(np.abs(z)))


def test_euler_lagrange_form_gives_the_same_solution(two_link, two_link_T1):
    el = ot.solve(two_link, backend=BACKEND, nodes=100, control_form="euler_lagrange")
    assert el.converged and el.info["control_form"] == "euler_lagrange"
    assert abs(el.pi / two_link_T1.pi - 1) < 1e-10


# -- structure reuse, warm starts -----------------------------------------------------------------
def test_sweep_in_T_reuses_the_transcription(two_link):
    clear_cache()
    first = ot.solve(two_link, backend=BACKEND, nodes=100)
    second = ot.solve(two_link.with_horizon(1.2), backend=BACKEND, nodes=100)
    assert first.build_time_s > 0
    assert second.build_time_s == 0 and second.info["reused_transcription"]
    assert second.converged


def test_warm_start_from_chfe_where_the_cold_start_fails(two_link, chfe_long):
    p, chfe = two_link.with_horizon(T_SINGLE_FAILS), chfe_long
    warm = ot.solve(p, backend=BACKEND, nodes=100, start=chfe)
    assert warm.converged, warm.message
    assert warm.niter <= 3 and "chfe" in warm.info["start"]
    # the same extremal (the minimum): CHFE's PI error at N = 60 T is ~1e-8 (h^4)
    assert abs(warm.pi / chfe.pi - 1) < 1e-6


def test_warm_start_at_T1_needs_fewer_iterations(two_link, two_link_T1):
    chfe = ot.solve(two_link, backend="chfe", nodes=60)
    warm = ot.solve(two_link, backend=BACKEND, nodes=100, start=chfe)
    assert warm.converged and warm.niter < two_link_T1.niter
    assert abs(warm.pi / two_link_T1.pi - 1) < 1e-10


# -- failures are results -------------------------------------------------------------------------
def test_single_shooting_fails_honestly_through_the_cli(capsys):
    code = cli.main(["solve", str(PROBLEMS / "two_link.toml"), "--backend", BACKEND,
                     "--set", f"boundary.T={T_SINGLE_FAILS}",
                     "--set", "solver.indirect-shooting.globalization=none", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["converged"] is False and out["pi"] is None and out["status_code"] != 0
    assert "terminal conditions not met" in out["message"]
    assert "q(T)" in out["message"]


def test_non_convergence_is_reported_with_history(two_link):
    sol = ot.solve(two_link.with_horizon(T_SINGLE_FAILS), backend=BACKEND, nodes=100,
                   max_iterations=5, globalization="none")
    assert sol.status == 1 and not sol.converged
    assert sol.niter == 5 and len(sol.history) == 5
    assert "after 5 Newton iterations" in sol.message
    assert sol.pi is None and sol.f_m is None
    assert sol.info["terminal_q_error"] > 1e-9 or sol.info["terminal_dq_error"] > 1e-9


def test_full_newton_steps_blow_up_and_say_so(two_link):
    # measured: undamped single shooting first fails at T = 2.95 s (the paper's NDSolve: 2.8 s)
    # by blowing up; 3.4 s is past the edge (3.2 s converges again, 3.4 … 10 s all fail)
    sol = ot.solve(two_link.with_horizon(3.4), backend=BACKEND, nodes=100, damping="none",
                   globalization="none")
    assert sol.status == 3, sol.message
    assert "blew up" in sol.message and sol.pi is None


def test_multiple_shooting_reaches_the_minimum_where_single_shooting_fails(two_link, chfe_long):
    multi = ot.solve(two_link.with_horizon(T_SINGLE_FAILS), backend=BACKEND, nodes=100,
                     segments=16)
    assert multi.converged, multi.message
    assert multi.info["unknowns"] == 4 + 8 * 15 and multi.info["output_intervals"] == 112
    assert "propagated" in multi.info["start"]
    # the same extremal as CHFE (the minimum); CHFE's h^4 error at N = 60 T is ~1e-7
    assert abs(multi.pi / chfe_long.pi - 1) < 1e-6
    assert multi.metrics["boundary_error"] <= 1e-9


def test_auto_adds_segments_where_single_shooting_blows_up():
    """ur5_arm3, T = 2 s: single shooting's integration blows up from every start of the auto
    chain (its two Newton attempts and the polish of every descent level); the chain then
    polishes the finest descent path on 4 segments, which converges to the certified minimum.
    With globalization = "none" the backend stays single shooting and fails."""
    p = load_problem(PROBLEMS / "ur5_arm3.toml", overrides={"boundary.T": 2.0})
    sol = ot.solve(p, backend=BACKEND, nodes=20, steps=200)
    assert sol.converged, sol.message
    assert sol.info["segments"] == 4 and sol.minimality == "local-minimum"
    assert "Newton polish of the descent path (N = 80): diverged" in sol.message
    assert "Newton polish of the descent path (N = 80) with 4 segments: converged" in sol.message
    # measured 2e-8 (RK4 at h = 10 ms against QHFE at h = 50 ms, both O(h⁴)-accurate or better);
    # another extremal would differ by more than 1e-3
    qhfe = ot.solve(p, backend="qhfe", nodes=40)
    assert qhfe.converged and abs(sol.pi / qhfe.pi - 1) < 1e-6
    single = ot.solve(p, backend=BACKEND, nodes=20, steps=200, globalization="none")
    assert not single.converged and single.info["segments"] == 1 and single.pi is None
    # the Armijo attempt's probe (40 RK4 steps) failed before its first step: that says
    # nothing about 200 steps, so the attempt is made there too
    steps = sol.info["globalization"]["steps"]
    assert steps[1].startswith("Newton (armijo damping) from the cubic start on steps = 40, "
                               "the probe: diverged after 0 steps")
    assert steps[2].startswith("Newton (armijo damping) from the cubic start: diverged")


@pytest.fixture(scope="module")
def ur5_arm3_pi_tol():
    """ur5_arm3, T = 3 s, the default solve (pi_tol = 1e-6): its first level (60 RK4 steps)
    ends on 4 segments, where single shooting's integration blows up from every start."""
    p = load_problem(PROBLEMS / "ur5_arm3.toml", overrides={"boundary.T": 3.0})
    sol = ot.solve(p, backend=BACKEND)
    assert sol.converged, sol.message
    return p, sol


def test_pi_tol_levels_continue_on_the_segments_of_the_previous_level(ur5_arm3_pi_tol):
    """The finer levels start from the previous level's solution on its 4 segments: their
    single Newton iteration converges (2 steps each, measured). On K = 1 it ran 50 iterations
    without converging and each level was solved again with the whole auto chain (0.7 s
    each, against 0.06 s for the first level), to the same PI to 1e-13."""
    _, sol = ur5_arm3_pi_tol
    levels = sol.info["pi_tol"]["levels"]
    assert sol.info["segments"] == 4 and len(levels) >= 2
    assert sol.info["pi_tol"]["met"] and sol.minimality == "local-minimum"
    for level in levels[1:]:
        assert level["status"] == "converged" and "continuation" not in level, level
        assert level["iterations"] <= 5
    # the detached start of the lazy finer solve keeps the segments too
    from ocp_toolbox.backends.accuracy import detached
    from ocp_toolbox.backends.indirect_shooting import IndirectShooting
    assert detached(sol, IndirectShooting.continuation_info).info == {"segments": 4}


def test_auto_from_a_solution_on_more_segments_starts_on_them(ur5_arm3_pi_tol):
    """An auto solve from a 4-segment solution of a neighbouring horizon (a continuation in
    T) tries Newton on those 4 segments first; it converges, and nothing on K = 1 is tried."""
    p, sol = ur5_arm3_pi_tol
    nxt = ot.solve(p.with_horizon(3.1), backend=BACKEND, steps=180, start=sol)
    steps = nxt.info["globalization"]["steps"]
    assert nxt.converged and nxt.info["segments"] == 4 and nxt.minimality == "local-minimum"
    assert steps[0].startswith("Newton (none damping) from the given start (indirect-shooting) "
                               "with its segments = 4: converged")
    assert len(steps) == 2 and steps[1] == "  Jacobi test: positive definite"


def test_the_armijo_attempt_is_probed_with_fewer_steps(two_link, monkeypatch):
    """two_link, T = 10 s, 1000 RK4 steps: the Armijo attempt from the cubic start runs first
    with the 200 steps of a pi_tol solve's first level, fails there, and is skipped with 1000;
    the solve ends where it ends without the probe, to the bit."""
    from ocp_toolbox.backends import globalization
    p = two_link.with_horizon(10.0)
    sol = ot.solve(p, backend=BACKEND, nodes=100, steps=1000)
    steps = sol.info["globalization"]["steps"]
    assert sol.converged and sol.minimality == "local-minimum"
    assert steps[1].startswith("Newton (armijo damping) from the cubic start on steps = 200, "
                               "the probe: failed after ")
    assert steps[2] == ("Newton (armijo damping) from the cubic start: skipped, as it did not "
                        "converge on the probe")
    monkeypatch.setattr(globalization, "_probe", lambda backend, problem, opts: None)
    plain = ot.solve(p, backend=BACKEND, nodes=100, steps=1000)
    assert plain.pi == sol.pi and not any("probe" in x for x in
                                          plain.info["globalization"]["steps"])


def test_added_segments_keep_their_steps_and_obey_the_size_guards(two_link, monkeypatch):
    """The segment counts auto may add are K·4, K·16, K·64 while every segment keeps at least
    8 RK4 steps, and none that the size guards refuse."""
    from ocp_toolbox.backends.base import transcription
    from ocp_toolbox.backends.indirect_shooting import IndirectShooting
    opts = IndirectShooting.resolve_options({"steps": 200})
    single = transcription(IndirectShooting, two_link, 100, opts)
    added = list(single.escalations(two_link, opts))
    assert [K for *_, K in added] == [4, 16]                        # 64 · 8 > 200 steps
    variant, vopts, _ = added[0]
    assert variant.K == 4 and vopts["segments"] == 4 and variant.nodes == 100
    # steps = 240 (structures not built yet): 4 segments need 69 kB by the backend's estimate,
    # 16 segments 333 kB
    opts = IndirectShooting.resolve_options({"steps": 240})
    single = transcription(IndirectShooting, two_link, 100, opts)
    monkeypatch.setenv("OCP_TOOLBOX_MAX_MEMORY", "100k")
    assert [K for *_, K in single.escalations(two_link, opts)] == [4]


def test_cvodes_failure_is_reported_with_its_diagnosis(two_link, capfd):
    # full steps from the cold start: the second iterate is violent enough that CVODES gives
    # up (max_num_steps lowered from 10000 to keep the test short: same failure, earlier t)
    sol = ot.solve(two_link.with_horizon(T_SINGLE_FAILS), backend=BACKEND, integrator="cvodes",
                   damping="none", max_num_steps=1000, globalization="none")
    assert sol.status == 5 and sol.pi is None
    assert "CVODES" in sol.message and " at t = " in sol.message
    # SUNDIALS' report and CasADi's input dump are captured, not printed
    assert "Input 0" not in capfd.readouterr().err


# -- input checks ---------------------------------------------------------------------------------
def test_torque_bounds_are_refused():
    p = ot.load_problem(PROBLEMS / "two_link.toml",
                        overrides={"constraints.torque_max": [50.0, 50.0]})
    with pytest.raises(ot.InputError, match="torque_max"):
        ot.solve(p, backend=BACKEND)


def test_bad_options_are_refused(two_link):
    with pytest.raises(ot.InputError, match="integrator"):
        ot.solve(two_link, backend=BACKEND, integrator="euler")
    with pytest.raises(ot.InputError, match="segments"):
        ot.solve(two_link, backend=BACKEND, segments=0)
    with pytest.raises(ot.InputError, match="start"):
        ot.solve(two_link, backend=BACKEND, start="linearized")


# -- initial-value problem ------------------------------------------------------------------------
def test_pendulum_free_motion(pendulum):
    p = pendulum
    sol = ot.solve(p, backend=BACKEND)
    assert sol.converged and sol.niter == 0
    assert sol.pi is None and sol.f_c is None
    # RK4 with 1000 steps on 2.5 s: measured period error 6e-11
    assert abs(oscillation_period(sol) - EXACT_PERIOD) < 1e-9


# -- the failure-horizon scan (slow) -------------------------------------------------------------
@pytest.mark.slow
def test_failure_horizon_scan():
    """The scan of studies/indirect_shooting_scan.py: every converged run reports a PI, every
    failed one none; multiple shooting reaches at least as far as single shooting."""
    result = study_script("indirect_shooting_scan").scan_failure_horizon(verbose=False)
    for K, res in result.items():
        for row in res["rows"]:
            assert (row["pi"] is None) == (row["status"] != 0)
    first = {K: res["first_failure"] or np.inf for K, res in result.items()}
    assert first[16] >= first[1]


def test_an_accepted_full_step_is_not_integrated_again(two_link, monkeypatch):
    """After a full step, the next full trial carries its sensitivities, and when it is accepted
    it becomes the iterate: at T = 1 with K = 1 (all steps full) only the first line-search
    trial integrates the states alone; every other integration also gives the Jacobian."""
    from ocp_toolbox.api import transcribe
    tr = transcribe(two_link, BACKEND)
    calls = []
    integrate = tr._integrate
    monkeypatch.setattr(tr, "_integrate", lambda w, p, what, sens, *buffers:
                        calls.append(sens) or integrate(w, p, what, sens, *buffers))
    sol = tr.solve(two_link, globalization="none")
    assert sol.converged and all(h["alpha"] == 1.0 for h in sol.history)
    # the first iteration's trial alone integrates the states only (before: every iteration's)
    assert calls.count(False) == 1
    # with sensitivities: the start, the iterate of iteration 1 and the trials 2…niter
    assert calls.count(True) == sol.niter + 1


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_right_hand_sides_integrate_the_same_iteration(two_link, monkeypatch):
    """With jit = "auto" the RK4 steps call the compiled right-hand sides of (10) once the
    background compiler is done (``info["jit"]`` says which), and the iteration is the one the
    interpreter runs: the same operations in the same order (the compiler does not contract
    them, :data:`ocp_toolbox.codegen.FLAGS`), so the same iterates, to the last bit."""
    from ocp_toolbox.api import transcribe
    for var in ("OCP_TOOLBOX_JIT", "OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS"):
        monkeypatch.delenv(var, raising=False)
    p = two_link.with_horizon(1.5)
    fixed = {"nodes": 100, "steps": 1000, "globalization": "none"}
    off = ot.solve(p, backend=BACKEND, jit="off", **fixed)
    assert transcribe(p, BACKEND, nodes=100, steps=1000).wait_compiled().startswith("compiled")
    on = ot.solve(p, backend=BACKEND, **fixed)
    assert off.info["jit"] == "off" and on.info["jit"].startswith("compiled")
    assert on.converged and off.converged and on.niter == off.niter
    assert on.info["u0"] == off.info["u0"] and on.info["du0"] == off.info["du0"]
    assert on.pi == off.pi
    # the free motion and CVODES keep CasADi's own evaluation, and say so
    assert "not compiled" in ot.solve(p, backend=BACKEND, integrator="cvodes", steps=50,
                                      globalization="none").info["jit"]


def test_the_solutions_nodes_are_the_output_intervals_it_has(two_link):
    """nodes is rounded up to a multiple of segments: with 4 segments and nodes = 7 the
    solution has 8 output intervals, and said nodes = 7."""
    sol = ot.solve(two_link, backend="indirect-shooting", segments=4, nodes=7)
    assert sol.converged and sol.nodes == 8 == sol.info["output_intervals"] == len(sol.t) - 1
