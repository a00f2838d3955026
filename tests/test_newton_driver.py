"""The one Newton driver (ocp_toolbox.backends.newton) on small systems whose behaviour is known:
quadratic convergence, linear convergence at a singular root, and a rounding floor above tol."""
import math

import numpy as np
import pytest

from ocp_toolbox.backends.newton import FLOOR_BAND, Point, StepTest, newton


class Scalar:
    """F(x) = f(x) + noise_k on one unknown, J = f'(x); ``noise`` alternates in sign at every
    evaluation, a deterministic stand-in for the rounding of a residual."""

    def __init__(self, f, df, noise=0.0):
        self.f, self.df, self.noise, self.k = f, df, noise, 0
        self.factor = None

    def evaluate(self, x, jacobian):
        self.k += 1
        F = np.array([self.f(x[0]) + self.noise * (-1) ** self.k])
        if jacobian:
            self.factor = self.df(x[0])
        return Point(x, F, jacobian)

    def compute_direction(self, point):
        return -point.F / self.factor

    def simplified_direction(self, point):
        return None if self.factor is None else -point.F / self.factor

    def step_norm(self, dx):
        return float(abs(dx[0]))

    def residual_norm(self, point):
        return float(abs(point.F).max())

    def retract(self, x, dx, alpha):
        return x + alpha * dx


def test_quadratic_convergence_stops_on_the_step_test():
    sol = newton(Scalar(lambda x: x * x - 2.0, lambda x: 2.0 * x), np.array([1.0]),
                 StepTest(1e-12), max_iterations=20)
    assert sol.converged and sol.floor is None and "< tol" in sol.message
    assert abs(sol.x[0] - math.sqrt(2.0)) < 1e-15


def test_a_rounding_floor_above_tol_ends_the_iteration_as_converged():
    """Residual noise ±3e-10 on F = x² − 2 (J ≈ 2.83): the steps contract quadratically and
    then alternate at 2 · 3e-10 / 2.83 ≈ 2.1e-10, above tol = 1e-10 and inside FLOOR_BAND tol.
    Without the floor test the iteration would run to max_iterations; with it, it stops there,
    says so, and the returned iterate is as accurate as the noise allows (3e-10 / 2.83)."""
    noise = 3e-10
    sys_ = Scalar(lambda x: x * x - 2.0, lambda x: 2.0 * x, noise)
    sol = newton(sys_, np.array([1.0]), StepTest(1e-10), max_iterations=50)
    assert sol.converged and sol.floor is not None
    steps = [e["step_norm"] for e in sol.history]
    assert steps[-1] >= 1e-10 and steps[-2] < FLOOR_BAND * 1e-10
    assert sol.floor == max(steps[-2:]) and sol.niter < 10
    assert "at the rounding floor, above tol = 1e-10" in sol.message
    assert "attainable accuracy" in sol.message
    assert abs(sol.x[0] - math.sqrt(2.0)) < 1.5 * noise / (2 * math.sqrt(2.0))


def test_a_floor_far_above_tol_is_not_taken_for_convergence():
    """The same noise with tol = 1e-13: the floor is 2100 tol, outside FLOOR_BAND tol, so the
    iteration is not converged (status 1 at max_iterations): the band bounds what the floor
    test can accept."""
    sys_ = Scalar(lambda x: x * x - 2.0, lambda x: 2.0 * x, 3e-10)
    sol = newton(sys_, np.array([1.0]), StepTest(1e-13), max_iterations=30)
    assert sol.status == 1 and sol.floor is None


def test_linear_convergence_at_a_singular_root_is_not_a_floor():
    """F = x² at its double root: Newton halves x every step (Θ = ½, never quadratic), so the
    floor test does not stop it; it converges on the step test itself."""
    sol = newton(Scalar(lambda x: x * x, lambda x: 2.0 * x), np.array([1.0]), StepTest(1e-10),
                 max_iterations=60)
    assert sol.converged and sol.floor is None and "< tol" in sol.message
    thetas = [b["step_norm"] / a["step_norm"] for a, b in zip(sol.history, sol.history[1:])]
    assert all(t == pytest.approx(0.5) for t in thetas)


def _history(steps, alphas=None):
    alphas = alphas or [1.0] * len(steps)
    return [{"step_norm": s, "alpha": a, "simplified": False} for s, a in zip(steps, alphas)]


@pytest.mark.parametrize("steps, alphas, floor", [
    ([1e-3, 3e-8, 2.5e-10, 2.0e-10], None, 2.5e-10),       # quadratic entry, then stagnation
    ([1e-3, 3e-8, 2.5e-10, 1.1e-10, 1.05e-10], None, 1.1e-10),
    ([1e-3, 3e-8, 2.5e-10, 1.0e-10], None, None),          # still contracting (Θ = 0.4)
    ([1e-3, 3e-8, 2.5e-10, 2.0e-10], [1, 1, 0.5, 1], None),  # a damped step inside
    ([5e-10, 2.5e-10, 2.0e-10], None, None),               # no entry into the band was seen
    ([1e-3, 5e-10, 4e-10], None, 5e-10),
    ([1e-3, 3e-9, 2.5e-9, 2.0e-9], None, None),            # the band is 10 tol: 3e-9 is out
])
def test_the_floor_needs_a_quadratic_entry_and_then_stagnation(steps, alphas, floor):
    assert StepTest(1e-10).at_floor(_history(steps, alphas)) == floor


def _entry(step, simplified=False):
    return {"step_norm": step, "alpha": 1.0, "simplified": simplified}


def test_the_check_after_a_lucky_step_test_shows_the_floor():
    """A sequence as measured once on two_link at T = 100 s, 4800 cubic elements, from the
    solution on 2400 (the solve :func:`test_a_ladder_step_at_the_rounding_floor` repeats):
    exact steps 2.41e-7 and 1.58e-10 (quadratic entry into the band), a simplified step of
    9.59e-11 < tol ends the iteration, and the correction at the returned iterate is
    2.77e-10 > 2 tol: noise at the floor, whose size it is."""
    test = StepTest(1e-10)
    history = [_entry(7.3e-1), _entry(3.1e-4), _entry(2.41e-7), _entry(1.578e-10),
               _entry(9.589e-11, simplified=True)]
    # the steps show the floor already, but the driver's step test was met first
    assert test.at_floor(history) == 1.578e-10
    assert test.floor_at_check(history, 2.774e-10) == 2.774e-10
    assert test.floor_at_check(history, 1e-13) is None          # still contracting
    assert test.floor_at_check(history, 2e-9) is None           # outside the band (10 tol)
    assert test.floor_at_check(history, math.nan) is None
    # entered the band by a simplified step: no exact step showed the quadratic phase
    entered = [_entry(1e-3), _entry(3e-8), _entry(5e-11, simplified=True)]
    assert test.floor_at_check(entered, 3e-10) is None


def test_a_start_at_the_floor_is_recognized_at_the_check():
    """Started from a solution that stopped at the floor (two_link at T = 100 s, 4000 cubic
    elements, from auto's solution: one step of 9.4e-12 < tol, then a correction of 2.04e-10 at
    the check): the iteration could not show a quadratic entry into the band, and the check
    called it not converged, so a warm start ran auto's whole descent (1.9 s, not 24 ms)."""
    test = StepTest(1e-10)
    assert test.floor_at_check([_entry(9.359e-12)], 2.039e-10) == 2.039e-10
    assert test.floor_at_check([_entry(9.359e-12)], 5e-13) is None      # contracting
    assert test.floor_at_check([_entry(9.359e-12)], 2e-9) is None       # outside the band
    assert test.floor_at_check([_entry(2e-9), _entry(9e-10)], 8e-10) is None   # a slow entry
    damped = [{"step_norm": 9e-11, "alpha": 0.5, "simplified": False}]
    assert test.floor_at_check(damped, 2e-10) is None
    # during the iteration the same steps are no floor (they may converge linearly)
    assert test.at_floor([_entry(5e-10), _entry(4e-10)]) is None


@pytest.mark.slow
def test_a_warm_start_from_a_long_horizon_solution_is_one_step(two_link):
    """The bench's warm solve (globalization_cost): auto at T = 100 s, then the same call from
    its solution converges in at most 2 steps, without a descent."""
    import ocp_toolbox as ot
    p = two_link.with_horizon(100.0)
    cold = ot.solve(p, backend="chfe", nodes=4000)
    warm = ot.solve(p, backend="chfe", nodes=4000, start=cold)
    assert warm.converged and warm.niter <= 2, warm.message
    assert not any(n.startswith("descent") for n in warm.info["globalization"]["steps"])
    assert abs(warm.pi / cold.pi - 1) < 1e-12


@pytest.mark.slow
def test_a_ladder_step_at_the_rounding_floor(two_link):
    """two_link at T = 100 s on 4800 cubic elements from the solution on 2400, a step of the
    pi_tol = 1e-6 ladder: converged. Its last steps are noise of a few 1e-10 in ‖·‖₃, so
    whether ‖Δq‖ < tol is met there is chance; the a-posteriori check then passes or finds
    the floor (StepTest.floor_at_check), and never refuses the solve. The PI is as accurate as
    4800 elements give: the error at 2400, over 2⁴ (CHFE's order), with a margin of 2."""
    import ocp_toolbox as ot
    p = two_link.with_horizon(100.0)
    coarse = ot.solve(p, backend="chfe", nodes=2400)
    assert coarse.converged
    fine = ot.solve(p, backend="chfe", nodes=4800, start=coarse, globalization="none")
    assert fine.converged, fine.message
    floor = fine.info.get("rounding_floor")
    assert floor is None or 1e-10 < floor < FLOOR_BAND * 1e-10
    lowest = 0.2867714583                      # qhfe at N = 2000, estimate 2.5e-9
    assert abs(fine.pi / lowest - 1) < 2 * abs(coarse.pi / lowest - 1) / 2 ** 4


@pytest.mark.slow
def test_the_floor_of_a_long_horizon(two_link):
    """two_link at T = 100 s on 8000 cubic elements, started from the solution on 4000: the
    perturbation steps contract quadratically, then stall at a few 1e-10, above tol = 1e-10
    (the figure the module docstring of ocp_toolbox.backends.newton quotes). The solve is
    converged at the floor, and its PI is as accurate as 8000 elements give: the estimate at
    4000 is 1.27e-7 (results/stiffness_limit/cases.csv), so 1.27e-7 / 2⁴ ≈ 8e-9 at 8000
    against the lowest minimum known, 0.2867714583 (qhfe at N = 2000, estimate 2.5e-9)."""
    import ocp_toolbox as ot
    p = two_link.with_horizon(100.0)
    coarse = ot.solve(p, backend="chfe", nodes=4000)
    assert coarse.converged and coarse.minimality == "local-minimum"
    fine = ot.solve(p, backend="chfe", nodes=8000, start=coarse, globalization="none")
    assert fine.converged and "at the rounding floor" in fine.message
    floor = fine.info["rounding_floor"]
    assert 1e-10 < floor < FLOOR_BAND * 1e-10
    steps = [e["step_norm"] for e in fine.history]
    assert min(b / a for a, b in zip(steps, steps[1:])) <= 0.1     # the quadratic phase
    assert abs(fine.pi / 0.2867714583 - 1) < 1e-8
