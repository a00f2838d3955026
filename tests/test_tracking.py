"""Closed-loop tracking (Section V): ocp_toolbox.tracking, `ocp-toolbox track`, `solve --save`.

Tolerances and why:
* the nominal loop (exact plant) only differs from the plan by the zero-order hold: with the
  interval-mean feed-forward the error is O(Δ²) (measured 4.6e-6 rad at Δ = 2.5 ms), so the
  acceptance bound 1e-3 rad is loose and the rate test below is what pins the behaviour;
* the integrator runs at abstol = reltol = 1e-10, so two integrators agree to ~1e-8;
* Coulomb friction with compensation leaves a final error of a few 1e-3 rad (sign(q̇) is
  sampled; measured 2.1e-3 rad after 1 s), without compensation 4.1e-2 rad.
"""
import dataclasses
import json
import textwrap

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox import tracking as tr
from ocp_toolbox.backends import BACKENDS
from ocp_toolbox.cli import main
from ocp_toolbox.equations import optimality_conditions

from conftest import PROBLEMS

GAINS = {"controller.kp": [30.0, 30.0], "controller.kv": [7.0, 3.0]}
FRICTION = [2.0, 0.2]             # N m s/rad, assumed (as studies/friction_model.toml)
BACKEND_NAMES = list(BACKENDS)    # the backends registered when the tests are collected


@pytest.fixture(scope="module")
def two_link():
    return ot.load_problem(PROBLEMS / "two_link.toml", overrides=GAINS)


@pytest.fixture(scope="module")
def plan1(two_link):
    sol = ot.solve(two_link, backend="qhfe", nodes=60)
    assert sol.converged
    return sol, tr.Plan.from_solution(sol)


def run(problem, plan, **tables):
    """Simulate ``plan`` with the problem's tables updated by plant=..., controller=..."""
    t = {k: dict(v) for k, v in problem.tables.items()}
    for key, extra in tables.items():
        check = tr.validate_plant_table if key == "plant" else tr.validate_controller_table
        t[key] = dict(t.get(key, {"source": problem.source}),
                      **{k: v for k, v in check(extra, problem.source).items() if k != "source"})
    prob = dataclasses.replace(problem, tables=t)
    plant = tr.Plant.from_problem(prob)
    return tr.simulate(plan, prob.model, plant, tr.Controller.from_problem(prob, plant))


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


# -- the nominal loop --------------------------------------------------------------------------
def test_nominal_plant_tracks_experiment_1(two_link, plan1):
    sol, plan = plan1
    res = run(two_link, plan)
    m = res.metrics
    assert res.ok and res.t[-1] == pytest.approx(2.0) and res.sample_time == 0.0025
    assert m["max_tracking_error"] <= 1e-3
    assert abs(m["pi_applied"] / m["pi_input"] - 1) <= 0.01
    assert m["pi_input"] == sol.pi
    # no friction compensation, no friction: both applied PIs are the same integral
    assert m["pi_applied_without_friction"] == pytest.approx(m["pi_applied"], rel=1e-14)
    # the holding phase ends at rest at qT (PD + gravity compensation with the exact g)
    assert m["final_error"] < 1e-5


@pytest.mark.parametrize("feedforward, rate", [("average", 4.0), ("sample", 2.0)])
def test_zero_order_hold_error_rate(two_link, plan1, feedforward, rate):
    """The hold of u_h(t_k) lags by Δ/2: error O(Δ); the interval mean: O(Δ²)."""
    errs = [run(two_link, plan1[1], controller={"sample_time": dt, "feedforward": feedforward})
            .metrics["max_tracking_error"] for dt in (0.005, 0.0025, 0.00125)]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(np.abs(ratios / rate - 1) < 0.1), ratios


def test_integrators_agree(two_link, plan1):
    tabs = {"coulomb": [1.5, 0.5]}
    a = run(two_link, plan1[1], plant=dict(tabs, integrator="cvodes"),
            controller={"friction_compensation": True}).metrics
    b = run(two_link, plan1[1], plant=dict(tabs, integrator="idas"),
            controller={"friction_compensation": True}).metrics
    for key in ("max_tracking_error", "final_error", "pi_applied"):
        assert a[key] == pytest.approx(b[key], rel=1e-5, abs=1e-8), key


def test_horizon_off_the_sample_grid(two_link):
    """T = 1.001 s is not a multiple of 2.5 ms: the interval containing T is split."""
    prob = two_link.with_horizon(1.001)
    sol = ot.solve(prob, backend="qhfe", nodes=60)
    res = run(prob, tr.Plan.from_solution(sol))
    assert np.any(np.isclose(res.t, 1.001, rtol=0, atol=1e-15))
    assert res.metrics["max_tracking_error"] < 1e-4
    assert abs(res.metrics["pi_applied"] / sol.pi - 1) < 1e-4


# -- friction, parameter errors, initial errors ------------------------------------------------
def test_coulomb_friction_compensation(two_link, plan1):
    on = run(two_link, plan1[1], plant={"coulomb": [1.5, 0.5]},
             controller={"friction_compensation": True}).metrics
    off = run(two_link, plan1[1], plant={"coulomb": [1.5, 0.5]},
              controller={"friction_compensation": False}).metrics
    assert on["final_error"] <= 1e-2
    assert off["final_error"] > 2 * on["final_error"]
    assert off["max_tracking_error"] > 2 * on["max_tracking_error"]
    # compensation costs torque: Table 3's columns 3 > 4 ≈ 5
    assert on["pi_applied"] > on["pi_applied_without_friction"]
    assert on["pi_applied_without_friction"] == pytest.approx(on["pi_input"], rel=0.01)


def test_parameter_error_and_initial_offset(two_link, plan1):
    nominal = run(two_link, plan1[1]).metrics
    scaled = run(two_link, plan1[1], plant={"mass_scale": 1.05, "potential_scale": 0.95})
    plant = tr.Plant.from_problem(dataclasses.replace(two_link, tables={
        "plant": tr.validate_plant_table({"mass_scale": 1.05}, "x")}))
    q = np.array([0.3, 0.7])
    m_plant = np.array(optimality_conditions(plant.model).mass_matrix(q))
    m_model = np.array(optimality_conditions(two_link.model).mass_matrix(q))
    assert np.allclose(m_plant, 1.05 * m_model, rtol=1e-14)
    assert scaled.metrics["max_tracking_error"] > 10 * nominal["max_tracking_error"]
    assert scaled.metrics["max_tracking_error"] < 0.05       # the PD keeps it bounded
    off = run(two_link, plan1[1], plant={"q0_offset": [0.01, -0.01]}).metrics
    assert off["max_tracking_error"] == pytest.approx(0.01, rel=1e-12)   # at t = 0
    assert off["final_error"] < 1e-3                                    # corrected


def test_plant_robot_table(two_link, plan1):
    """[plant.robot] replaces the model; the exact same robot reproduces the nominal loop."""
    same = run(two_link, plan1[1], plant={"robot": {"model": "two_link",
                                                    "theta": [2.351, 0.084, 0.102, 38.465, 1.825]}})
    other = run(two_link, plan1[1], plant={"robot": {"model": "two_link",
                                                     "theta": [2.4, 0.09, 0.1, 38.0, 1.9]}})
    nominal = run(two_link, plan1[1])
    assert same.metrics["max_tracking_error"] == pytest.approx(
        nominal.metrics["max_tracking_error"], rel=1e-9)
    assert other.metrics["max_tracking_error"] > 10 * nominal.metrics["max_tracking_error"]


# -- Section V-B -------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", ["constant", "sine", "random"])
def test_disturbance_respects_its_bound(shape):
    d = tr.Disturbance(shape=shape, bound=2.0, frequency=3.0, seed=4)
    t = np.linspace(0, 10, 20001)
    norms = np.linalg.norm(d(t, 2), axis=0)
    assert norms.max() <= 2.0 * (1 + 1e-12)
    assert norms.max() > (1.99 if shape != "random" else 0.3)   # not trivially small


def test_disturbance_ultimate_bound_is_monotone(two_link, plan1):
    prob = dataclasses.replace(two_link, tables={
        "plant": tr.validate_plant_table({"disturbance": {"shape": "random", "seed": 1}}, "x"),
        "controller": tr.validate_controller_table(dict(kp=[30.0, 30.0], kv=[7.0, 3.0],
                                                        t_hold=1.5), "x")})
    plant = tr.Plant.from_problem(prob)
    rows = tr.disturbance_sweep(plan1[1], prob.model, plant,
                                tr.Controller.from_problem(prob, plant),
                                [0.0, 0.5, 1.0, 2.0], window=0.5)
    hold = np.array([r["hold_bound"] for r in rows])
    reach = np.array([r["reach_bound"] for r in rows])
    assert np.all(np.diff(hold) > 0) and np.all(np.diff(reach) > 0)
    assert hold[0] < 1e-4          # no disturbance: the nominal residual only
    # near the set point the loop is nearly linear: the bound grows in proportion to δ_d
    assert hold[3] / hold[1] == pytest.approx(4.0, rel=0.05)


# -- friction in the optimal-control model (10) ------------------------------------------------
@pytest.fixture(scope="module")
def friction_reference():
    prob = ot.load_problem(PROBLEMS / "two_link.toml",
                           overrides={"robot.viscous_friction": FRICTION, **GAINS})
    sol = ot.solve(prob, backend="qhfe", nodes=60)
    assert sol.converged
    return prob, sol


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_viscous_friction_every_backend(friction_reference, problems_dir, backend):
    """All backends (indirect ones through the Euler–Lagrange form of (10b), direct ones by
    minimizing J under (2) with F_v q̇) reach the same PI; friction changes it."""
    prob, ref = friction_reference
    sol = ot.solve(prob, backend=backend)
    assert sol.converged, sol.message
    assert sol.pi == pytest.approx(ref.pi, rel=1e-4)
    free = ot.solve(ot.load_problem(problems_dir / "two_link.toml"), backend=backend)
    assert abs(sol.pi / free.pi - 1) > 0.1


def test_friction_plan_is_optimal_for_the_friction_model(friction_reference, plan1, two_link):
    """J_F(q_F) <= J_F(q_0) and J_0(q_0) <= J_0(q_F): each plan is the better one for its own
    model (J_X(q) = PI of the torque that model X needs along the path q)."""
    prob_f, sol_f = friction_reference
    sol_0 = plan1[0]

    def cost(model, sol):
        oc = optimality_conditions(model)
        t = np.linspace(0, 1, 2001)
        u = np.asarray(oc.mapped("inverse_dynamics", t.size)(sol.q(t), sol.dq(t), sol.ddq(t)))
        g = np.asarray(oc.mapped("cost_integrand", t.size)(sol.q(t), u)).ravel()
        return float(np.sum((g[1:] + g[:-1]) / 2 * np.diff(t)))
    assert cost(prob_f.model, sol_f) < cost(prob_f.model, sol_0)
    assert cost(two_link.model, sol_0) < cost(two_link.model, sol_f)


def test_friction_in_plan_vs_online_compensation(friction_reference, plan1, two_link):
    prob_f, sol_f = friction_reference
    plant_tab = {"viscous": FRICTION}
    # A: friction-free plan, F_v q̇ compensated online (the default controller.viscous)
    a = run(two_link, plan1[1], plant=plant_tab, controller={"friction_compensation": True})
    # B: the plan contains F_v q̇_h: nothing left to compensate
    b = run(prob_f, tr.Plan.from_solution(sol_f), plant=plant_tab,
            controller={"friction_compensation": True})
    ctrl_b = tr.Controller.from_problem(prob_f, tr.Plant.from_problem(dataclasses.replace(
        prob_f, tables={"plant": tr.validate_plant_table(plant_tab, "x")})),
        tr.validate_controller_table({"kp": 30, "kv": 5}, "x"))
    assert np.all(ctrl_b.viscous == 0)
    assert b.metrics["max_tracking_error"] < 1e-4             # the plan is exact for the plant
    assert b.metrics["pi_applied"] < a.metrics["pi_applied"]
    assert b.metrics["pi_applied"] == pytest.approx(sol_f.pi, rel=1e-3)


# -- long horizons: the minimal extremal -------------------------------------------------------
def test_experiments_2_and_3_plans(two_link):
    p2 = two_link.with_boundary(T=3.0, qT=[1.1, 1.2])
    best, cands = tr.plan_best_of(p2, "qhfe", 60, 1.0, 0.05)
    assert best.pi == pytest.approx(16.86269, rel=1e-5)     # results/reference_pi.csv
    assert dict(cands)["continuation"].pi > best.pi * 1.01   # another extremal (17.309)
    p3 = two_link.with_horizon(5.0)
    sol = tr.plan_by_continuation(p3, "qhfe", 60, 1.0, 0.05)
    assert sol.converged and sol.pi == pytest.approx(5.6953, rel=2e-5)


def test_experiments_study(tmp_path, problems_dir):
    study = tmp_path / "exp.toml"
    study.write_text(textwrap.dedent(f"""
        kind = "experiments"
        problem = "{(problems_dir / 'two_link.toml').as_posix()}"
        backend = "qhfe"
        nodes = 40
        [plant]
        coulomb = [1.5, 0.5]
        [controller]
        kp = [30.0, 30.0]
        kv = [7.0, 3.0]
        friction_compensation = true
        [[experiment]]
        name = "1"
        T = 1.0
        qT = [0.8, 1.0]
        paper = {{ pi_applied = 174.264 }}
    """))
    out = tmp_path / "out"
    code = main(["track", "--study", str(study), "--out", str(out)])
    assert code == 0
    rows = (out / "table3.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert len(rows) == 2 and {"pi_input", "pi_applied", "pi_applied_without_friction",
                               "final_error", "paper_pi_applied"} <= set(header)
    row = dict(zip(header, rows[1].split(",")))
    assert float(row["final_error"]) <= 1e-2
    assert float(row["pi_applied"]) > float(row["pi_applied_without_friction"])
    assert (out / "table3.md").is_file() and (out / "fig9.png").stat().st_size > 0


# -- CLI, plans on file ------------------------------------------------------------------------
def test_track_cli_json_and_plot(tmp_path, capsys, problems_dir):
    fig = tmp_path / "fig9.png"
    code, out, err = cli(capsys, "track", problems_dir / "two_link.toml", "--backend", "qhfe",
                         "--set", "controller.kp=[30, 30]", "--set", "controller.kv=[7, 3]",
                         "--set", "plant.coulomb=[1.5, 0.5]",
                         "--set", "controller.friction_compensation=true", "--json",
                         "--plot", fig)
    assert code == 0, err
    d = json.loads(out)
    for key in ("max_tracking_error", "final_error", "pi_input", "pi_applied",
                "pi_applied_without_friction", "rms_tracking_error"):
        assert isinstance(d[key], float), key
    assert d["final_error"] <= 1e-2 and fig.stat().st_size > 0


def test_track_exit_1_when_the_planner_fails(capsys, problems_dir):
    code, out, err = cli(capsys, "track", problems_dir / "two_link.toml", "--set",
                         "boundary.T=5", "--set", "solver.max_iterations=1",
                         "--set", "controller.kp=30", "--set", "controller.kv=5")
    assert code == 1 and "did not converge" in err


def test_plan_round_trip(tmp_path, capsys, problems_dir, two_link, plan1):
    sol, plan = plan1
    t_mid = np.linspace(0.00125, 0.99875, 400)
    base = run(two_link, plan).metrics
    for ext in ("csv", "npz"):
        path = tmp_path / f"plan.{ext}"
        code, _, err = cli(capsys, "solve", problems_dir / "two_link.toml", "--backend", "qhfe",
                           "--nodes", "60", "--save", path)
        assert code == 0, err
        loaded = tr.load_plan(path, n=2)
        t = np.arange(401) * 0.0025
        assert loaded.T == 1.0
        assert np.allclose(loaded.q(t), sol.q(t), rtol=0, atol=1e-14)
        # between samples: cubic Hermite in (q, q̇), O(Δ⁴); cubic spline in u
        assert np.max(np.abs(loaded.q(t_mid) - sol.q(t_mid))) < 1e-9
        assert np.max(np.abs(loaded.u(t_mid) - sol.u(t_mid))) < 1e-5
        assert loaded.performance_index(two_link.model) == pytest.approx(sol.pi, rel=1e-9)
        res = run(two_link, loaded).metrics
        assert res["max_tracking_error"] == pytest.approx(base["max_tracking_error"], rel=1e-3)
        code, out, err = cli(capsys, "track", problems_dir / "two_link.toml", "--plan", path,
                             "--set", "controller.kp=[30, 30]", "--set", "controller.kv=[7, 3]",
                             "--json")
        assert code == 0, err
        assert json.loads(out)["pi_input"] == pytest.approx(sol.pi, rel=1e-9)
    header = (tmp_path / "plan.csv").read_text().splitlines()[0]
    assert header == "t,q1,q2,dq1,dq2,ddq1,ddq2,u1,u2"
    # --sample sets the spacing, T is always the last sample
    code, _, _ = cli(capsys, "solve", problems_dir / "two_link.toml", "--save",
                     tmp_path / "c.npz", "--sample", 0.003)
    z = np.load(tmp_path / "c.npz")
    assert code == 0 and z["t"][1] == pytest.approx(0.003) and z["t"][-1] == 1.0


@pytest.mark.parametrize("args, words", [
    (["--save", "plan.txt"], ["plan.txt", "[--save]", "unknown plan format"]),
    (["--save", "plan.csv", "--sample", "0"], ["--sample", "0 < DT"]),
    (["--sample", "0.01"], ["--sample", "needs --save"]),
])
def test_save_bad_input(tmp_path, capsys, problems_dir, args, words):
    args = [str(tmp_path / a) if a.startswith("plan") else a for a in args]
    code, _, err = cli(capsys, "solve", problems_dir / "two_link.toml", *args)
    assert code == 2 and all(w in err for w in words), err
    assert len(err.strip().splitlines()) == 1


def test_bad_plan_file(tmp_path, capsys, problems_dir):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x1\n0,1\n1,2\n")
    code, _, err = cli(capsys, "track", problems_dir / "two_link.toml", "--plan", bad,
                       "--set", "controller.kp=1", "--set", "controller.kv=1")
    assert code == 2 and "bad.csv" in err and "[--plan]" in err and "header" in err


TRACK_BAD = {
    # table text appended to the good file: (text, key in the message, words)
    "unknown plant key": ("[plant]\nmass = 2.0\n", "[plant.mass]", "unknown key"),
    "unknown controller key": ("[controller]\nkp = 30\nkv = 5\nki = 1\n", "[controller.ki]",
                               "unknown key"),
    "wrong length": ("[plant]\ncoulomb = [1.5, 0.5, 0.1]\n", "[plant.coulomb]", "length 2"),
    "non-finite": ("[plant]\nmass_scale = nan\n", "[plant.mass_scale]", "finite"),
    "negative friction": ("[plant]\nviscous = [-1.0, 0.0]\n", "[plant.viscous]", ">= 0"),
    "gain not positive": ("[controller]\nkp = [30, 0]\nkv = 5\n", "[controller.kp]", "> 0"),
    "missing gain": ("[controller]\nkp = 30\n", "[controller.kv]", "missing key"),
    "bad shape": ("[plant.disturbance]\nshape = \"square\"\nbound = 1.0\n",
                  "[plant.disturbance.shape]", "expected one of"),
    "bad direction": ("[plant.disturbance]\nbound = 1.0\ndirection = [0, 0]\n",
                      "[plant.disturbance.direction]", "not zero"),
    "bad plant robot": ("[plant.robot]\nmodel = \"two_link\"\ntheta = [1, 2, 3]\n",
                        "[plant.robot.theta]", "length 5"),
    "bad feedforward": ("[controller]\nkp = 30\nkv = 5\nfeedforward = \"hold\"\n",
                        "[controller.feedforward]", "expected one of"),
    "bad type": ("[controller]\nkp = 30\nkv = 5\nfriction_compensation = 1\n",
                 "[controller.friction_compensation]", "true or false"),
}


@pytest.mark.parametrize("case", TRACK_BAD)
def test_track_bad_tables(tmp_path, capsys, problems_dir, case):
    text, key, words = TRACK_BAD[case]
    # the shipped file without its [controller] table (the last table: the gains of Section V)
    good = (problems_dir / "two_link.toml").read_text().split("\n[controller]")[0]
    if "[controller]" not in text:
        text += "[controller]\nkp = 30\nkv = 5\n"
    path = tmp_path / "p.toml"
    path.write_text(good + "\n" + text)
    code, _, err = cli(capsys, "track", path)
    assert code == 2, err
    assert str(path) in err and key in err and words in err, err
    assert len(err.strip().splitlines()) == 1


def test_bad_override_names_the_set(capsys, problems_dir):
    code, _, err = cli(capsys, "track", problems_dir / "two_link.toml",
                       "--set", "plant.coulomb_epsilon=0")
    assert code == 2 and "--set plant.coulomb_epsilon" in err and "> 0" in err


@pytest.mark.parametrize("text, key, words", [
    ('kind = "table3"\n', "[kind]", "expected one of"),
    ('kind = "experiments"\nproblem = "PROBLEM"\nbackend = "qhfe"\ngains = 3\n', "[gains]",
     "unknown key"),
    ('kind = "experiments"\nproblem = "PROBLEM"\n[plant]\ncoulomb = -1\n', "[plant.coulomb]",
     ">= 0"),
    ('kind = "disturbance"\nproblem = "PROBLEM"\nbounds = [1.0, 0.5]\n', "[bounds]",
     "increasing"),
])
def test_bad_study_file(tmp_path, capsys, problems_dir, text, key, words):
    path = tmp_path / "study.toml"
    path.write_text(text.replace("PROBLEM", (problems_dir / "two_link.toml").as_posix()))
    code, _, err = cli(capsys, "track", "--study", path)
    assert code == 2 and str(path) in err and key in err and words in err, err


def test_study_plant_robot_path_is_relative_to_the_study(tmp_path, problems_dir):
    """A study's [plant.robot] path is resolved against the study file's directory, both when
    the study is checked and when its plant is built over the problem file's tables."""
    import shutil
    (tmp_path / "robots2").mkdir()
    shutil.copy(problems_dir.parent / "robots" / "two_link_arm.urdf", tmp_path / "robots2")
    (tmp_path / "sub").mkdir()
    study = tmp_path / "sub" / "exp.toml"
    study.write_text(textwrap.dedent(f"""
        kind = "experiments"
        problem = "{(problems_dir / 'two_link.toml').as_posix()}"
        [plant.robot]
        model = "urdf"
        path = "../robots2/two_link_arm.urdf"
        [controller]
        kp = [30.0, 30.0]
        kv = [7.0, 3.0]
        [[experiment]]
        T = 1.0
    """))
    from ocp_toolbox.studies.spec import case_problem
    loaded = tr.load_study(study)
    problem = case_problem(loaded.cases()[0])       # the problem a worker builds
    plant = tr.Plant.from_problem(problem)
    assert problem.tables["plant"]["robot"].dof == 2
    assert plant.model.dof == 2 and plant.model.name == "urdf"


@pytest.mark.parametrize("name", ["one_link", "two_link", "two_link_urdf"])
def test_track_runs_on_the_shipped_problems(capsys, problems_dir, name):
    """README: `ocp-toolbox track studies/problems/two_link.toml` — the shipped problems carry
    Section V's gains; with the exact plant the loop tracks the plan to the hold's O(Δ²)."""
    code, out, err = cli(capsys, "track", problems_dir / f"{name}.toml", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["simulated"] and d["max_tracking_error"] < 1e-4 and d["sample_time"] == 0.0025


def test_step_functions_are_cached_by_content(two_link, plan1):
    """Two equal plants built separately share one compiled sample function (the cache is
    keyed by the models' content, not by object identity); another plant gets its own."""
    from ocp_toolbox.tracking.simulate import _step_function
    a = tr.Plant.from_problem(two_link)
    b = tr.Plant.from_problem(dataclasses.replace(two_link))
    other = tr.Plant.from_problem(dataclasses.replace(two_link, tables={
        "plant": tr.validate_plant_table({"mass_scale": 1.05}, "x")}))
    assert a is not b
    assert _step_function(a, two_link.model, 1) is _step_function(b, two_link.model, 1)
    assert _step_function(other, two_link.model, 1) is not _step_function(a, two_link.model, 1)


def test_a_plan_for_another_horizon_is_refused(plan1, two_link):
    with pytest.raises(ot.InputError, match="plan's horizon is T = 1 s"):
        tr.track(two_link.with_horizon(2.0), plan=plan1[1])
