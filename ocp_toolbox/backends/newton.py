"""One Newton driver for every backend that solves a square nonlinear system F(x) = 0.

The Hermite backends solve the collocated optimality conditions (10) by the perturbation method,
eq. (14)–(15), whose steps are Newton steps; indirect shooting solves the shooting equations
(continuity and terminal conditions) by Newton's method. Both, and the globalization strategies
built on them (:mod:`ocp_toolbox.backends.globalization`), run this one loop, shaped like
Crocoddyl's ``SolverAbstract::solve``:

* the backend supplies a :class:`System`, its per-solve workspace: ``evaluate`` (F, and the
  Jacobian when asked), ``compute_direction`` (the Newton step −J⁻¹F, keeping the factors),
  ``simplified_direction`` (−J⁻¹F at a new point with the factors kept: Deuflhard's simplified
  Newton correction), ``step_norm`` and ``retract`` (x + αΔx);
* a :class:`Damping` strategy chooses the step length (``try_step``): :class:`FullStep` (the
  paper's), :class:`Armijo` (backtracking on ½‖F‖²) or :class:`NaturalMonotonicity`
  (Deuflhard's restricted monotonicity test, invariant to the scaling of the equations);
* a stopping criterion ends the loop: :class:`StepTest` (‖Δx‖ < tol after a step, the
  perturbation method's test) or :class:`ResidualTest` (max|F| ≤ tol at an iterate).

The rounding floor of the step test. Near a solution the computed correction is
J⁻¹(F + δF), with δF the rounding of the residual, so ‖Δx‖ cannot fall below about
‖J⁻¹‖ ‖δF‖, which grows with the condition of J: for the Hermite backends with N and T (two_link
at T = 100 s on 8000 cubic elements, from the solution on 4000: steps of a few 1e-10 in ‖·‖₃
after the quadratic phase, against the default tol = 1e-10; ``tests/test_newton_driver.py``).
Below that floor the steps are noise and ‖Δx‖ < tol is met or not by chance. The driver
therefore also stops (converged, status 0) when the full steps have contracted quadratically
into :data:`FLOOR_BAND` · tol (a contraction Θ = ‖Δ_k‖/‖Δ_k−1‖ ≤ :data:`FLOOR_QUADRATIC` on
entering it) and then stop contracting (Θ ≥ :data:`FLOOR_STAGNATION`) while still inside it:
Newton's method contracts quadratically there unless rounding dominates (Deuflhard 2004,
Sec. 2.1, on termination and the attainable accuracy; MINPACK's hybrd reports the same
situation as info = 3, "xtol is too small"). The message says so and gives the attainable
accuracy, the larger of the last two steps (:attr:`NewtonResult.floor`); a linearly converging
iteration (a singular Jacobian, Θ ≈ ½) never shows the quadratic contraction and is not
stopped this way. The same test applied to the correction that a backend's a-posteriori check
computes at the returned iterate (:meth:`StepTest.floor_at_check`) recognizes an iteration that
met ‖Δx‖ < tol by chance at the floor, its correction then above 2 tol (two_link at T = 100 s
on 4800 elements from the solution on 2400, a step of a pi_tol ladder;
``tests/test_newton_driver.py``).

Every failure is a :class:`NewtonFailure` with a status code of
:mod:`ocp_toolbox.solution` (2 singular, 3 diverged, 5 damping failed); the loop never raises it
to the caller but returns a :class:`NewtonResult` with the status, the message, the iterations
and the history (one dict per step: ``iteration``, ``residual_norm`` at the point where the step
was computed, ``step_norm`` of the step taken, ``alpha``, ``simplified``, and the system's own
``extras``).

Divergence (status 3): a non-finite value, or a step that exceeds :data:`DIVERGENCE_FACTOR`
times the larger of 1 and the first step: the iterates of the perturbation method can grow
without bound (steps of 1e35 rad) long before they overflow. When the iteration limit is reached
with steps that grew (the last above 1e3 times the smallest), the status is 3 too.

References
    P. Deuflhard, *Newton Methods for Nonlinear Problems*, Springer, 2004: Sec. 2.1 (simplified
    corrections, termination), Sec. 3.3 (natural monotonicity test).
    C. T. Kelley, *Solving Nonlinear Equations with Newton's Method*, SIAM, 2003, ch. 1.6
    (Armijo rule).
    C. Mastalli et al., "Crocoddyl: an efficient and versatile framework for multi-contact optimal
    control," ICRA 2020 (the solver template).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

#: a step this many times above max(1, first step) is divergence (status 3)
DIVERGENCE_FACTOR = 1e12
#: halvings tried by the line searches
MAX_HALVINGS = 30
#: the rounding floor of a step test (module docstring): the band above tol, the contraction
#: that shows the quadratic phase on entering it, and the contraction that no longer does
FLOOR_BAND, FLOOR_QUADRATIC, FLOOR_STAGNATION = 10.0, 0.1, 0.5


class NewtonFailure(Exception):
    """A Newton iteration that cannot go on: ``status`` (see :mod:`ocp_toolbox.solution`) and
    ``message`` say why."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass
class Point:
    """An evaluated iterate: x, F(x), and whether the system holds J(x) for it."""

    x: np.ndarray
    F: np.ndarray
    has_jacobian: bool
    data: Any = None          # what the system needs besides F (e.g. a shooting trajectory)


class System(Protocol):
    """The per-solve workspace a backend gives the driver."""

    def evaluate(self, x: np.ndarray, jacobian: bool) -> Point:
        """F at x (and the Jacobian, held for :meth:`compute_direction`, if ``jacobian``)."""

    def compute_direction(self, point: Point) -> np.ndarray:
        """−J(x)⁻¹F(x) for an evaluated point with its Jacobian; factors are kept."""

    def simplified_direction(self, point: Point) -> np.ndarray | None:
        """−J(x_prev)⁻¹F(point) with the kept factors, or None when there are none."""

    def step_norm(self, dx: np.ndarray) -> float:
        """The norm the stopping test and the history use."""

    def residual_norm(self, point: Point) -> float:
        """max|F|, for messages and the residual test."""

    def retract(self, x: np.ndarray, dx: np.ndarray, alpha: float) -> np.ndarray:
        """x + α Δx (a new array)."""


def _merit(point: Point) -> float:
    return 0.5 * float(point.F @ point.F)


# -- damping strategies ------------------------------------------------------------------------
class Damping:
    """How long a step to take along the Newton direction (Crocoddyl's ``tryStep``).

    :meth:`try_step` returns (α, the evaluated trial point or None); it raises NewtonFailure(5)
    when no acceptable step is found."""

    name = "damping"
    #: whether the full trial should be evaluated with its Jacobian (worth it where evaluating
    #: F alone costs a large part of F and J together, as in shooting; set by the system)
    jacobian_with_full_trial = False

    def try_step(self, system: System, point: Point, dx: np.ndarray,
                 full_before: bool) -> tuple[float, Point | None]:
        raise NotImplementedError

    def _search(self, system, point, dx, full_before, accept) -> tuple[float, Point | None]:
        alpha = 1.0
        for _ in range(MAX_HALVINGS + 1):
            with_jac = (full_before and alpha == 1.0
                        and getattr(system, "jacobian_with_full_trial", False))
            try:
                trial = system.evaluate(system.retract(point.x, dx, alpha), jacobian=with_jac)
            except NewtonFailure:
                trial = None
            if trial is not None and np.isfinite(trial.F).all() and accept(trial, alpha):
                return alpha, trial
            alpha *= 0.5
        raise NewtonFailure(5, self.failure_text)

    failure_text = "the damping found no acceptable step"


class FullStep(Damping):
    """The full Newton step, α = 1 (the paper's perturbation step)."""

    name = "none"

    def try_step(self, system, point, dx, full_before):
        return 1.0, None


class Armijo(Damping):
    """Halve α until ½‖F(x + αΔx)‖² ≤ (1 − 10⁻⁴ α) ½‖F(x)‖² (at most 30 halvings); a trial
    that cannot be evaluated counts as no decrease."""

    name = "armijo"
    failure_text = (f"line search failed (no decrease of ½‖F‖² along the Newton direction in "
                    f"{MAX_HALVINGS} halvings)")

    def try_step(self, system, point, dx, full_before):
        f0 = _merit(point)
        return self._search(system, point, dx, full_before,
                            lambda trial, alpha: _merit(trial) <= (1 - 1e-4 * alpha) * f0)


class NaturalMonotonicity(Damping):
    """Deuflhard's restricted natural monotonicity test: accept α when the simplified Newton
    correction −J(x)⁻¹F(x + αΔx) is shorter than (1 − α/2) ‖Δx‖ (Euclidean norms of the
    unknowns); it does not depend on the scaling of the equations."""

    name = "natural"
    failure_text = (f"damping failed (the natural monotonicity test was not met in "
                    f"{MAX_HALVINGS} halvings)")

    def try_step(self, system, point, dx, full_before):
        norm0 = float(np.linalg.norm(dx))

        def accept(trial, alpha):
            bar = system.simplified_direction(trial)
            return bar is not None and float(np.linalg.norm(bar)) <= (1 - 0.5 * alpha) * norm0
        return self._search(system, point, dx, full_before, accept)


DAMPINGS: dict[str, type[Damping]] = {"none": FullStep, "armijo": Armijo,
                                      "natural": NaturalMonotonicity}


def damping(name: str) -> Damping:
    return DAMPINGS[name]()


# -- stopping criteria -------------------------------------------------------------------------
@dataclass(frozen=True)
class StepTest:
    """Converged after a step whose norm is below ``tol`` (the perturbation method's test)."""

    tol: float
    what: str = "‖Δx‖"

    needs_point = False

    def at_point(self, system, point) -> bool:
        return False

    def after_step(self, step: float) -> bool:
        return step < self.tol

    def at_floor(self, history: list[dict], check: bool = False) -> float | None:
        """The attainable accuracy when the last steps show the rounding floor (module
        docstring): undamped steps inside FLOOR_BAND · tol, entered by an exact step with a
        contraction of at most FLOOR_QUADRATIC over the exact step before it, the last of them
        contracting by less than FLOOR_STAGNATION; else None. Inside the band a simplified
        correction (with the last factors) counts as a step: at the floor it is noise of
        the same size (see :meth:`floor_at_check`)."""
        band = FLOOR_BAND * self.tol
        k = len(history) - 1
        if k < 1 or history[k]["step_norm"] < FLOOR_STAGNATION * history[k - 1]["step_norm"]:
            return None
        j = k
        while j >= 1 and history[j - 1]["step_norm"] < band:
            j -= 1                                 # back to the first step inside the band
        if j == 0:
            return self._started_at_floor(history, band) if check else None
        if k < 2 or j == k:
            return None
        inside = history[j:k + 1]
        if any(e["alpha"] != 1.0 for e in history[j - 1:k + 1]) or \
                any(e["simplified"] for e in history[j - 1:j + 1]) or \
                any(not e["step_norm"] < band for e in inside):
            return None
        if history[j]["step_norm"] > FLOOR_QUADRATIC * history[j - 1]["step_norm"]:
            return None
        return max(history[k - 1]["step_norm"], history[k]["step_norm"])

    @staticmethod
    def _started_at_floor(history: list[dict], band: float) -> float | None:
        """At the a-posteriori check of an iteration that met the step test with every step,
        the first (exact, full) one included, inside the band, and whose correction at the
        returned iterate does not contract: it started at the floor (from a solution that
        stopped there), where it cannot show the quadratic phase, and met ‖Δx‖ < tol by chance.
        The attainable accuracy is the larger of the last step and the correction. (Measured:
        two_link at T = 100 s on 4000 elements, started from auto's solution: a first step
        below tol, a correction of 2.04e-10 > 2 tol; the solve was "not converged" and the
        chain ran its whole descent. ``tests/test_newton_driver.py``.) Not during the
        iteration: there, steps inside the band that never showed a quadratic entry may be a
        linear convergence."""
        if history[0]["simplified"] or any(e["alpha"] != 1.0 for e in history) or \
                any(not e["step_norm"] < band for e in history):
            return None
        return max(history[-2]["step_norm"], history[-1]["step_norm"])

    def floor_at_check(self, history: list[dict], correction: float) -> float | None:
        """The attainable accuracy that the a-posteriori check of a converged iteration
        reveals: ``correction``, the Newton correction at the returned iterate with the last
        factors, taken as one more (simplified) step of ``history``, shows the rounding floor
        by :meth:`at_floor`. The iteration met ‖Δx‖ < tol by chance there, and the correction
        is noise of the floor's size, not a sign that it did not converge."""
        if not math.isfinite(correction):
            return None
        return self.at_floor(history + [{"step_norm": correction, "alpha": 1.0,
                                         "simplified": True}], check=True)


@dataclass(frozen=True)
class ResidualTest:
    """Converged at an iterate whose residual max|F| is at most ``tol``."""

    tol: float
    what: str = "max|F|"

    needs_point = True

    def at_point(self, system, point) -> bool:
        return system.residual_norm(point) <= self.tol

    def after_step(self, step: float) -> bool:
        return False

    def at_floor(self, history: list[dict], check: bool = False) -> float | None:
        return None


@dataclass
class NewtonResult:
    """What :func:`newton` returns (it never raises on non-convergence)."""

    x: np.ndarray | None
    status: int
    message: str
    niter: int
    history: list[dict] = field(default_factory=list)
    point: Point | None = None          # the last iterate evaluated with its Jacobian, if any
    #: the attainable accuracy when the iteration stopped at the rounding floor, else None
    floor: float | None = None

    @property
    def converged(self) -> bool:
        return self.status == 0


def _plural(k: int, word: str) -> str:
    return f"{k} {word}{'' if k == 1 else 's'}"


def newton(system: System, x0: np.ndarray, test, *, damping_strategy: Damping | None = None,
           max_iterations: int = 50, simplified_last: bool = False,
           callback: Callable[[dict], None] | None = None, step_word: str = "Newton step",
           extras: Callable[[Point], dict] | None = None,
           divergence_factor: float = DIVERGENCE_FACTOR,
           stall_alpha: float | None = None) -> NewtonResult:
    """Newton's method on ``system`` from ``x0`` until ``test`` holds.

    The stopping test of a :class:`StepTest` applies to the undamped correction ‖Δx‖ (a short
    damped step is no sign of convergence). ``simplified_last`` (with a :class:`StepTest`): once
    the contraction of the last two full steps, Θ = ‖Δ_k‖/‖Δ_k−1‖, predicts the next step below
    tol (‖Δ_k‖² < tol ‖Δ_k−1‖), that step is first tried as the simplified correction
    −J(x_k−1)⁻¹F(x_k) with the factors already computed; it is taken, and ends the iteration,
    only if its norm is below tol, else the exact step follows (Deuflhard 2004, Sec. 2.1).
    ``extras(point)`` adds entries to each history record; a step above ``divergence_factor``
    times max(1, the first step) ends the iteration as diverged (status 3); with
    ``stall_alpha``, three damped steps in a row with α below it end it as stalled (status 5:
    a damped Newton crawling, far from an extremal)."""
    strategy = damping_strategy or FullStep()
    run = _Run(system, test, history=[], callback=callback, step_word=step_word,
               divergence_factor=divergence_factor)
    x = np.asarray(x0, dtype=float)
    ready, point = None, None
    prev, try_simplified = None, False
    try:
        if not np.isfinite(x).all():
            raise NewtonFailure(3, "the start contains non-finite values")
        while True:
            if run.niter >= max_iterations and not test.needs_point:
                return run.limit(x, point, max_iterations, None)
            if try_simplified:
                done = run.simplified(x)
                if done is not None:
                    return done
            point = ready if ready is not None and ready.has_jacobian else \
                system.evaluate(x, jacobian=True)
            ready = None
            res = system.residual_norm(point)
            if test.at_point(system, point):
                return run.result(x, 0, run.converged_text(res, False), point)
            if run.niter >= max_iterations:
                return run.limit(x, point, max_iterations, res)
            if not math.isfinite(res):
                raise NewtonFailure(3, f"non-finite residual at iteration {run.niter + 1}")
            dx = system.compute_direction(point)
            if not np.isfinite(dx).all():
                raise NewtonFailure(3, f"non-finite Newton step at iteration {run.niter + 1}")
            full_before = bool(run.history) and run.history[-1]["alpha"] == 1.0
            try:
                alpha, trial = strategy.try_step(system, point, dx, full_before)
            except NewtonFailure as fail:
                raise NewtonFailure(fail.status, f"{fail.message} at iteration {run.niter + 1}")
            x = trial.x if trial is not None else system.retract(point.x, dx, alpha)
            ready = trial
            correction = system.step_norm(dx)
            step = correction if alpha == 1.0 else system.step_norm(alpha * dx)
            run.step(res, step, alpha, extras(point) if extras else {})
            if stall_alpha is not None and len(run.history) >= 3 and \
                    all(e["alpha"] < stall_alpha for e in run.history[-3:]):
                raise NewtonFailure(5, f"the damped iteration stalled (α < {stall_alpha:g} for "
                                       f"three steps) at iteration {run.niter}")
            if test.after_step(correction):
                return run.result(x, 0, run.converged_text(correction, False), point)
            floor = test.at_floor(run.history)
            if floor is not None:
                return run.result(x, 0, run.floor_text(floor), point, floor)
            try_simplified = (simplified_last and isinstance(test, StepTest) and alpha == 1.0
                              and prev is not None and step < prev
                              and step * step < test.tol * prev)
            prev = step
    except NewtonFailure as fail:
        return run.result(x if np.isfinite(x).all() else None, fail.status, fail.message,
                          point)


@dataclass
class _Run:
    """The bookkeeping of one :func:`newton` call: history, divergence watch, messages."""

    system: Any
    test: Any
    history: list
    callback: Any
    step_word: str
    divergence_factor: float = DIVERGENCE_FACTOR
    niter: int = 0
    first_step: float | None = None
    smallest: float = math.inf

    def step(self, res, step, alpha, extra, simplified=False) -> None:
        self.niter += 1
        _record(self.history, self.callback, self.niter, res, step, alpha, simplified, extra)
        if not math.isfinite(step):
            raise NewtonFailure(3, f"non-finite step norm at iteration {self.niter}")
        if self.first_step is None:
            self.first_step = step
        self.smallest = min(self.smallest, step)
        if step > self.divergence_factor * max(1.0, self.first_step):
            raise NewtonFailure(3, f"the iteration diverged: the step norm grew to {step:.3e} "
                                   f"at iteration {self.niter} (first step "
                                   f"{self.first_step:.3e})")

    def simplified(self, x) -> NewtonResult | None:
        trial = self.system.evaluate(x, jacobian=False)
        bar = self.system.simplified_direction(trial)
        if bar is None or not np.isfinite(bar).all():
            return None
        step = self.system.step_norm(bar)
        if not self.test.after_step(step):
            return None
        x = self.system.retract(x, bar, 1.0)
        self.step(self.system.residual_norm(trial), step, 1.0, {}, simplified=True)
        return self.result(x, 0, self.converged_text(step, True), None)

    def limit(self, x, point, max_iterations, res) -> NewtonResult:
        grew = bool(self.history) and \
            self.history[-1]["step_norm"] > 1e3 * max(self.smallest, 1e-300)
        last = self.history[-1]["step_norm"] if self.history else float("nan")
        if res is None and self.history:
            res = self.history[-1]["residual_norm"]
        what = self.test.what if isinstance(self.test, StepTest) else "‖Δx‖"
        text = (f"maximum number of iterations ({max_iterations}) reached: last {what} = "
                f"{last:.3e}" + (f" > tol = {self.test.tol:g}"
                                 if isinstance(self.test, StepTest) else ""))
        if grew:
            text = (f"the iteration diverged: the steps grew from {self.smallest:.3e} to "
                    f"{last:.3e}; {text}")
        if res is not None:
            text += f", residual max|F| = {res:.3e}" + (
                f" > tol = {self.test.tol:g}" if isinstance(self.test, ResidualTest) else "")
        return self.result(x, 3 if grew else 1, text, point)

    def converged_text(self, value, simplified) -> str:
        how = ", the last a simplified Newton step" if simplified else ""
        rel = "<" if isinstance(self.test, StepTest) else "<="
        return (f"{self.test.what} = {value:.3e} {rel} tol = {self.test.tol:g} after "
                f"{_plural(self.niter, self.step_word)}{how}")

    def floor_text(self, floor) -> str:
        h = self.history
        return (f"{self.test.what} = {h[-1]['step_norm']:.3e} after "
                f"{_plural(self.niter, self.step_word)}: at the rounding floor, above tol = "
                f"{self.test.tol:g} (the steps contracted quadratically to within "
                f"{FLOOR_BAND:g} tol, then stalled: Θ = "
                f"{h[-1]['step_norm'] / h[-2]['step_norm']:.2f}); "
                f"attainable accuracy {floor:.2e}")

    def result(self, x, status, message, point, floor=None) -> NewtonResult:
        return NewtonResult(x, status, message, self.niter, self.history, point, floor)


def _record(history, callback, it, res, step, alpha, simplified, extra) -> None:
    entry = {"iteration": it, "residual_norm": res, "step_norm": step, "alpha": alpha,
             "simplified": simplified}
    entry.update(extra)
    history.append(entry)
    if callback is not None:
        callback(dict(entry))
