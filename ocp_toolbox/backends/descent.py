"""Descent on the effort over Hermite paths: the phase of the globalization that heads for minima.

The perturbation method (and shooting) solve the optimality conditions (10) with Newton's method,
which converges to whatever extremal is near its start: at long horizons, from the paper's
linearized start, to none at all. The effort J[q] = ∫ ½ f(q)ᵀM⁻¹f(q) dt (:mod:`ocp_toolbox.effort`)
has the same extremals as its stationary points, and a *descent* method on it can only go
downhill: it ends at a local minimum, never at a saddle or a maximum. This module minimizes J_h
over quintic Hermite paths (C², so that u = f(q) is C⁰ and its derivatives needed by the
indirect backends exist) on a sequence of meshes, the result of each mesh starting the next; the
indirect backend then polishes the path as its own start (:mod:`ocp_toolbox.backends.globalization`).

One step, on a given mesh (Newton with a Levenberg shift, as in trust-region Newton methods):

    (H + μ I) Δ = −∇J_h,   x ← x + α Δ,

with H the exact Hessian (band storage), μ ≥ 0 the smallest shift of the sequence 0, 10⁻⁸ max H_ii,
4×, … that makes the banded Cholesky succeed (so Δ is a descent direction and negative curvature
is never followed uphill), and α from Armijo backtracking on J_h. μ shrinks tenfold after a full
step and grows fourfold otherwise. A mesh is done when the Newton decrement −∇J_hᵀΔ falls below
``tol`` · J_h with H itself positive definite, or after ``max_iterations`` steps. It can also
*pause* at a looser decrement, ``pause`` · J_h, where it crawls: where that decrement is no
smaller than the smallest of the previous :data:`CRAWL` (near a nondegenerate minimum Newton's
decrements fall at every step, quadratically in the end; one that rises again comes from a
descent along a curved valley, which can take hundreds of steps), to :func:`resume` later;
the globalization polishes a paused path first.

A small decrement with μ > 0 is no minimum if H is not positive definite: at a stationary point
of J_h that is a saddle ∇J_h ≈ 0, so Δ ≈ 0 whatever μ (the boundary cubic of the one-link arm
held horizontal beyond its conjugate point, a constant path, is such a saddle exactly). There
the step is one of **negative curvature** (Nocedal & Wright § 3.4, Moré & Sorensen 1979): d the
unit eigenvector of the smallest eigenvalue λ of H (inverse iteration, its shift bracketed by
banded Cholesky factors: :func:`_smallest_eigenpair`), signed so that ∇J_hᵀd ≤ 0, and
x ← x + α d. The first α is the quadratic model's scale, α₀ = √(2 J_h / |λ|), where
½ α² |λ| = J_h (the model would take J_h to zero); α is halved until the curvilinear Armijo
condition J_h(x + α d) ≤ J_h + c (α ∇J_hᵀd + ½ α² λ) holds (c the Armijo constant) with a
decrease above ``tol`` · J_h, then doubled while J_h keeps falling. The same search runs along
−d (where ∇J_h ≈ 0 the sign of ∇J_hᵀd is rounding, and both halves of the line go downhill)
and the lower of the two points is taken; the Newton descent goes on from it. An eigenvalue
above −:data:`NEGATIVE_CURVATURE` · max H_ii is rounding (H semidefinite). If no α decreases
J_h, the mesh ends as converged and its :class:`Level` is marked ``saddle``. The extra work (a
Cholesky factor of H unshifted; if that fails, the eigenpair and the line searches) is done
only where the decrement test passes with μ > 0, and the iterates are those without this step
wherever it is not taken.

With ``window`` = M > 1 the Armijo test is *nonmonotone* (Grippo, Lampariello & Lucidi 1986):
J_h(x + α Δ) ≤ max(J_h of the last M iterates) − c α (−∇J_hᵀΔ), which lets full Newton steps
cross a curved valley that the monotone test zigzags along (``tests/test_nonmonotone.py``; in
the globalization's chain, over the stiffness study's horizons, M = 10 halves the descent's
work: ``python studies/descent_window.py``). It is no longer a descent step by step, so it may
end in another basin than the monotone descent, lower or higher (windows of 5, 8, 15 and 20
ended in poorer minima at some horizons there): the globalization uses it only as a second
search (``globalization = "lowest"``) whose minimum is compared with the monotone one's. M = 1
is the monotone test.

Excursion starts (:func:`excursion_path`, :func:`excursion_screen`): every other descent starts
from the boundary cubic and ends in a basin next to it; on an arm under gravity at long horizons
the lower minima can swing a joint through a full turn (ur5_arm3, ``python
studies/excursion_starts.py``), which no descent from the cubic reaches. ``globalization =
"lowest"`` screens such starts, the cubic with one joint once round and back, by a descent on
the first mesh each, and goes on from each joint's lowest (:class:`Screen`).

Meshes: ``rates`` elements per second (default :data:`RATES`), each the bisection of the previous
one, so that the transfer of a path to the next mesh is exact (a quintic piece restricted to half
an element is a quintic Hermite piece). Measured on the 2-link arm, the path of the coarse meshes
already lies in the basin of the lowest minimum known, and the finer meshes sharpen it until the
Newton iteration of the indirect backend converges from it.

References
    J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006, §§ 3.4 (Newton
    with Hessian modification, directions of negative curvature), 4 (trust regions), 3.1
    (Armijo).
    J. J. Moré, D. C. Sorensen, "On the use of directions of negative curvature in a modified
    Newton method," Mathematical Programming 16, 1979 (the curvilinear Armijo condition).
    L. Grippo, F. Lampariello, S. Lucidi, "A nonmonotone line search technique for Newton's
    method," SIAM J. Numer. Anal. 23 (1986), pp. 707–716.
    S. G. Nash, "A multigrid approach to discretized optimization problems," Optimization Methods
    and Software 14, 2000 (coarse-to-fine optimization).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg.blas
import scipy.linalg.lapack

from ..effort import Effort
from ..hermite import HermiteInterpolant
from ..problem import Problem
from .starts import boundary_cubic

#: elements per second of the successive meshes (each the bisection of the previous)
RATES = (2.5, 5.0, 10.0, 20.0, 40.0)
#: Gauss points per element of the descent's J_h: 4, the fewest that integrate the leading
#: term ½ q̈ᵀM q̈ (M frozen, degree 6 on a quintic) exactly; the effort's default nf + 2 = 5,
#: which the second-variation test keeps, evaluates a quarter more points per step. The
#: descent paths differ (chiefly on the coarse meshes), the minima they lead to do not: the
#: studies regenerated with 4 points (commit 02dd76c) kept every case's status, PI, extremal
#: and minimality, and the cold solves of ``python studies/descent_points.py``
#: (results/descent_points/) end on the same certified minima with 4 as with 5
DESCENT_POINTS = 4
#: Armijo constant and the largest number of halvings of a step
ARMIJO, HALVINGS = 1e-4, 40
#: an eigenvalue of H below −NEGATIVE_CURVATURE · max H_ii is negative curvature, not rounding
#: (the negative mode of the held arm at T = 2.5 s: −1.2e-2 max H_ii on 7 elements, −2.4e-7 on
#: 112; the ratio falls like h⁴: tests/test_saddle_start.py)
NEGATIVE_CURVATURE = 1e-12
#: a descent crawls where its decrement is no smaller than the smallest of the previous CRAWL
CRAWL = 4
#: doublings of a negative-curvature step whose first trial decreased J_h
EXPANSIONS = 8
#: the smallest eigenvalue of H is bracketed to this relative width before the inverse
#: iteration, which then takes at most INVERSE_ITERATIONS solves
BRACKET, INVERSE_ITERATIONS = 1e-3, 20


@dataclass
class Level:
    """The outcome of the descent on one mesh."""

    N: int
    J: float
    iterations: int
    decrement: float
    converged: bool
    seconds: float = 0.0
    #: negative-curvature steps taken (from stationary points of J_h that are no minimum)
    curvature_steps: int = 0
    #: the mesh ended on a stationary point whose Hessian has negative curvature that no step
    #: along it could use (a saddle to rounding)
    saddle: bool = False
    #: the descent stopped at its ``pause`` decrement (:func:`newton_descent`); :func:`resume`
    #: goes on
    paused: bool = False
    #: (J_h, gradient, Hessian) at the paused point, for :func:`resume` (None unless paused)
    point: tuple | None = field(default=None, repr=False, compare=False)
    #: the Armijo test's window (1: monotone; :func:`newton_descent`)
    window: int = 1

    def describe(self, in_all: bool = False) -> str:
        """The level as the globalization's notes give it (after "N = …: "); ``in_all`` for
        a resumed descent, whose steps include those before its pause."""
        state = "" if self.converged else (" (paused at a decrement of "
                                           f"{self.decrement / abs(self.J):.1e} J_h)"
                                           if self.paused else " (not converged)")
        return (f"{self.iterations} steps" + (" in all" if in_all else "")
                + (f" ({self.curvature_steps} of negative curvature)" if self.curvature_steps
                   else "")
                + f", J_h = {self.J:.8g}" + state
                + (", ended on a saddle" if self.saddle else ""))


@dataclass
class DescentPath:
    """The current path of a multilevel descent: the mesh, its unknowns and the levels done."""

    effort: Effort
    x: np.ndarray
    levels: list[Level] = field(default_factory=list)

    @property
    def interpolant(self) -> HermiteInterpolant:
        return self.effort.interpolant(self.x)


def newton_descent(E: Effort, x: np.ndarray, tol: float = 1e-10,
                   max_iterations: int = 300,
                   pause: float | None = None,
                   first: tuple | None = None, window: int = 1) -> tuple[np.ndarray, Level]:
    """Minimize J_h on the mesh of ``E`` from ``x`` (see the module docstring). With ``pause``
    (> ``tol``), stop at the first point where the descent crawls with a decrement below
    ``pause`` · J_h (no smaller than the smallest of the previous :data:`CRAWL`), before any
    test of its curvature: the :class:`Level` is then ``paused`` (not converged), holds the
    derivatives there (``point``), and :func:`resume` goes on from it. ``first``: (J_h,
    gradient, Hessian) at ``x``, already evaluated (read, not written). ``window``: the
    Armijo test against the largest J_h of the last ``window`` iterates (module docstring; 1,
    the monotone test, compares with the current J_h)."""
    import time
    t0 = time.perf_counter()
    mu, J, dec, it, recent = 0.0, math.nan, math.inf, 0, []
    lately: list[float] = []                 # J_h of the last ``window`` iterates
    converged, curvature_steps, saddle, paused = False, 0, False, False
    with np.errstate(all="ignore"):
        for it in range(1, max_iterations + 1):
            J, G, H = E.derivatives(x) if first is None else first
            first = None
            if not (math.isfinite(J) and np.all(np.isfinite(G)) and np.all(np.isfinite(H))):
                break
            dmax = float(np.max(np.abs(H[0]))) or 1.0
            while (chol := _factor(H, mu)) is None:
                mu = max(1e-8 * dmax, 4.0 * mu)
            dx, _ = scipy.linalg.lapack.dpbtrs(chol, -G, lower=1)
            dec = float(-G @ dx)
            # a pause only where the descent crawls (module docstring)
            if pause is not None and tol * abs(J) < dec <= pause * abs(J) and recent and \
                    dec >= min(recent):
                paused = True
                break
            recent = recent[1 - CRAWL:] + [dec]
            lately = (lately + [J])[-window:]
            ref = J if window == 1 else max(lately)
            if dec <= tol * abs(J):
                if mu > 0.0:                # stationary, but is H positive definite?
                    step, saddle = _negative_curvature(E, x, J, G, H, mu, chol, dmax,
                                                         tol)
                    if step is not None:
                        (x, J), curvature_steps, saddle = step, curvature_steps + 1, False
                        continue
                converged = True
                break
            alpha = 1.0
            for _ in range(HALVINGS):
                trial = E.retract(x, dx, alpha)
                Jt = E.value(trial)
                if Jt <= ref - ARMIJO * alpha * dec:
                    break
                alpha *= 0.5
            else:
                break                       # no decrease: a stationary point to rounding
            x = trial
            mu = mu / 10.0 if alpha == 1.0 else 4.0 * mu
            if mu < 1e-10 * dmax:
                mu = 0.0
    return x, Level(E.st.N, J, it, dec, converged, time.perf_counter() - t0, curvature_steps,
                    saddle, paused, (J, G, H) if paused else None, window)


def _factor(H: np.ndarray, shift: float):
    """The banded Cholesky factor of H + shift I, or None where it is not positive definite
    (in LAPACK's Fortran order, factorized in place: no copies by the wrapper)."""
    shifted = np.array(H, order="F")
    shifted[0] += shift
    chol, info = scipy.linalg.lapack.dpbtrf(shifted, lower=1, overwrite_ab=1)
    return chol if info == 0 else None


def _smallest_eigenpair(H: np.ndarray, mu: float, chol: np.ndarray, dmax: float):
    """(λ, d): the smallest eigenvalue of H (band storage) and its unit eigenvector, given the
    factor ``chol`` of H + μ I; None if H is positive definite or its smallest eigenvalue is
    above −:data:`NEGATIVE_CURVATURE` · ``dmax`` (rounding). −λ is bracketed between shifts
    whose banded Cholesky fails and succeeds (μ/16ᵏ, then geometric bisection), to a relative
    width of :data:`BRACKET`; then the inverse iteration with the factor of H + μ⁺ I (μ⁺ the
    upper end) gains a factor BRACKET · |λ| / (the gap to the next eigenvalue) per solve. All in
    O(n kd²): LAPACK's dsbevx (``scipy.linalg.eig_banded``) costs O(n² kd) and an n × n matrix,
    4.6 GB at the n = 24 000 of two_link at T = 100 s on 40 elements per second."""
    if _factor(H, 0.0) is not None:
        return None                         # μ was a leftover of earlier steps
    lo, hi = 0.0, mu
    while hi > NEGATIVE_CURVATURE * dmax:
        if lo > 0.0 and hi <= (1.0 + BRACKET) * lo:
            break
        mid = math.sqrt(lo * hi) if lo > 0.0 else hi / 16.0
        factor = _factor(H, mid)
        if factor is None:
            lo = mid
        else:
            hi, chol = mid, factor
    else:
        return None                         # semidefinite to rounding
    v = np.random.default_rng(0).standard_normal(H.shape[1])
    v /= np.linalg.norm(v)
    for _ in range(INVERSE_ITERATIONS):
        w, _ = scipy.linalg.lapack.dpbtrs(chol, v, lower=1)
        w /= np.linalg.norm(w)
        done = abs(abs(float(w @ v)) - 1.0) <= 1e-14
        v = w
        if done:
            break
    lam = float(v @ scipy.linalg.blas.dsbmv(H.shape[0] - 1, 1.0, H, v, lower=1))
    return lam, v


def _negative_curvature(E: Effort, x: np.ndarray, J: float, G: np.ndarray, H: np.ndarray,
                        mu: float, chol: np.ndarray, dmax: float, tol: float):
    """At a point that passed the decrement test with the factor of H + μ I (μ > 0): ((the
    point after a negative-curvature step, its J_h), True) if H has negative curvature that
    decreases J_h, (None, True) if it has but no step along it decreases J_h, (None, False) if
    H is positive definite or semidefinite to rounding (module docstring)."""
    found = _smallest_eigenpair(H, mu, chol, dmax)
    if found is None:
        return None, False
    lam, d = found
    if not lam < 0.0:
        return None, True                   # not positive definite, but no direction found
    slope = float(G @ d)
    if slope > 0.0:
        d, slope = -d, -slope
    first = math.sqrt(2.0 * max(abs(J), tol) / -lam)

    def search(d, slope):
        """(the point, its J_h) of the line search along d, or None."""
        def trial(alpha):
            point = E.retract(x, d, alpha)
            Jt = E.value(point)
            model = alpha * slope + 0.5 * alpha * alpha * lam
            ok = math.isfinite(Jt) and Jt <= J + ARMIJO * model and J - Jt > tol * abs(J)
            return ok, point, Jt

        alpha = first
        for k in range(HALVINGS):
            ok, point, Jt = trial(alpha)
            if ok:
                break
            alpha *= 0.5
        else:
            return None
        if k == 0:                          # the first trial decreased J_h: expand
            for _ in range(EXPANSIONS):
                ok, wider, Jw = trial(2.0 * alpha)
                if not ok or Jw >= Jt:
                    break
                alpha, point, Jt = 2.0 * alpha, wider, Jw
        return point, Jt

    # −d too: where ∇J_h ≈ 0 its sign is rounding, and both halves of the line are downhill
    found = [f for f in (search(d, slope), search(-d, -slope)) if f is not None]
    if not found:
        return None, True                   # negative curvature, but no decrease along it
    return min(found, key=lambda f: f[1]), True


def transfer(E_from: Effort, x: np.ndarray, E_to: Effort) -> np.ndarray:
    """The path of ``E_from`` as unknowns of ``E_to`` (exact for a bisected quintic mesh)."""
    path = E_from.interpolant(x)
    t = np.linspace(0.0, E_to.T, E_to.st.N + 1)
    values = path.derivatives(t, tuple(range(E_to.st.nf)))        # (nf, n, N + 1)
    return E_to.from_nodal(values.transpose(2, 0, 1))


def _cubic_mesh(problem: Problem, N: int):
    """(the Effort of the quintic mesh of N elements, its nodes, the boundary cubic's q, q̇, q̈
    there, shape (3, n, N + 1))."""
    E = Effort(problem, N, 5, DESCENT_POINTS)
    t = np.linspace(0.0, problem.T, N + 1)
    return E, t, boundary_cubic(problem, t)[:3]


def initial_path(problem: Problem, N: int) -> DescentPath:
    """The boundary cubic (q, q̇, q̈ of the one cubic through the four boundary values) on the
    quintic mesh of N elements: the descent's start."""
    E, _, cubic = _cubic_mesh(problem, N)
    return DescentPath(E, E.from_nodal(cubic.transpose(2, 0, 1)))


def revolute_joints(problem: Problem) -> list[int]:
    """The indices of the joints that turn (every joint but a URDF model's prismatic ones)."""
    tree = getattr(problem.model, "tree", None)
    if tree is None:
        return list(range(problem.n))
    return sorted(j["v"] for j in tree if j["kind"] != "prismatic")


def excursion_path(problem: Problem, N: int, joint: int, amplitude: float,
                   window: tuple[float, float], mesh=None) -> DescentPath:
    """The boundary cubic on the quintic mesh of N elements with joint ``joint`` taken on an
    excursion of ``amplitude`` (rad) and back over ``window`` (fractions of T):
    q_j += a (1 − cos 2π s) / 2, s = (t − t0) / (t1 − t0) clipped to [0, 1]; q and q̇ keep
    their boundary values (a start of the excursion search, :func:`excursion_screen`).
    ``mesh``: :func:`_cubic_mesh` of (problem, N), where the caller has it already."""
    E, t, cubic = mesh or _cubic_mesh(problem, N)
    c = cubic.copy()
    t0, t1 = window[0] * problem.T, window[1] * problem.T
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    inside = (s > 0.0) & (s < 1.0)
    phase, w = 2.0 * math.pi * s, t1 - t0
    c[0, joint] += amplitude * (1.0 - np.cos(phase)) / 2.0
    c[1, joint] += amplitude * math.pi / w * np.sin(phase)
    c[2, joint] += amplitude * 2.0 * math.pi ** 2 / w ** 2 * np.cos(phase) * inside
    return DescentPath(E, E.from_nodal(c.transpose(2, 0, 1)))


def excursion_label(joint: int, amplitude: float, window: tuple[float, float]) -> str:
    """How the notes name an excursion start: "joint 2 -2π over 0-0.3 T"."""
    return (f"joint {joint + 1} {'+' if amplitude > 0 else '-'}{abs(amplitude) / math.pi:g}π "
            f"over {window[0]:g}-{window[1]:g} T")


#: the excursion search's starts (:func:`excursion_screen`): each turning joint once round
#: (either sign) and back, over the first or the last EXCURSION_SHARE of the horizon or the
#: whole of it
EXCURSION_AMPLITUDES = (-2.0 * math.pi, 2.0 * math.pi)
EXCURSION_SHARE = 0.3
EXCURSION_WINDOWS = ((0.0, EXCURSION_SHARE), (1.0 - EXCURSION_SHARE, 1.0), (0.0, 1.0))


@dataclass
class Screen:
    """The outcome of :func:`excursion_screen`: every start's (label, J_h) (``seen``), and per
    turning joint the descended path of its lowest start with its label (``leads``, lowest J_h
    first; joints whose descents all ended non-finite have none)."""

    seen: list[tuple[str, float]]
    leads: list[tuple[DescentPath, str]]

    @property
    def best(self) -> tuple[DescentPath | None, str | None]:
        """The lowest start's (path, label), or (None, None)."""
        return self.leads[0] if self.leads else (None, None)


def excursion_screen(problem: Problem, N: int, tol: float, max_iterations: int) -> Screen:
    """The excursion search's screen: the descent on N elements (to ``tol``, at most
    ``max_iterations`` steps) from every :func:`excursion_path` of :data:`EXCURSION_AMPLITUDES`
    and :data:`EXCURSION_WINDOWS` of every turning joint (:class:`Screen`: every start's J_h,
    and each joint's lowest path, its level the only one). A descent on a coarse mesh is
    cheap, and where its J_h is far below the boundary cubic's the finer meshes can keep the
    order (ur5_arm3 at T = 10 s: the shoulder's excursion over the first 30 % descends to
    J_h = 21.68 on 25 elements, the cubic to 68.20, in the messages of
    results/stiffness_limit/cases.csv; the chain from it ends on a minimum of PI 12.73 at qhfe
    N = 800: results/lowest_minimum/excursions.md). The order of the joints' leads is not
    that of their minima (ur5_arm3 at 5 s: the elbow's lead, J_h 31.87 on 13 elements, ends
    on PI 29.25, the shoulder's, 55.67, on 13.12 at qhfe N = 400: the stiffness study's
    messages and ``tests/test_excursions.py``), so the search follows each joint's."""
    mesh = _cubic_mesh(problem, N)
    seen, leads = [], []
    for j in revolute_joints(problem):
        lead = None
        for a in EXCURSION_AMPLITUDES:
            for w in EXCURSION_WINDOWS:
                start = excursion_path(problem, N, j, a, w, mesh)
                x, level = newton_descent(start.effort, start.x, tol=tol,
                                          max_iterations=max_iterations)
                label = excursion_label(j, a, w)
                seen.append((label, float(level.J)))
                if math.isfinite(level.J) and (lead is None or level.J < lead[0].levels[0].J):
                    lead = (DescentPath(start.effort, x, [level]), label)
        if lead is not None:
            leads.append(lead)
    leads.sort(key=lambda lead: lead[0].levels[0].J)
    return Screen(seen, leads)


def mesh_sizes(T: float, rates=RATES, minimum: int = 4) -> list[int]:
    """The nested meshes: N_0 = max(minimum, ⌈rates[0] T⌉), then doubled, one per rate."""
    first = max(minimum, math.ceil(rates[0] * T - 1e-9))
    return [first * 2 ** k for k in range(len(rates))]


def refine(path: DescentPath, N: int, tol: float, max_iterations: int,
           pause: float | None = None, window: int = 1) -> DescentPath:
    """Transfer the path to N elements and descend there (to ``pause``, if given, with the
    Armijo test's ``window``: :func:`newton_descent`)."""
    E = path.effort if path.effort.st.N == N else Effort(path.effort.problem, N, 5,
                                                          DESCENT_POINTS)
    x = path.x if E is path.effort else transfer(path.effort, path.x, E)
    x, level = newton_descent(E, x, tol=tol, max_iterations=max_iterations, pause=pause,
                              window=window)
    return DescentPath(E, x, path.levels + [level])


def resume(path: DescentPath, tol: float, max_iterations: int) -> DescentPath:
    """Go on with a paused descent on its mesh, to ``tol``, within what is left of its
    ``max_iterations`` steps, with the same Armijo window (which starts afresh from the
    paused point); its last level becomes the whole descent on that mesh."""
    last = path.levels[-1]
    if not last.paused:
        raise ValueError("resume: the path's last descent is not paused")
    # the paused point's iteration goes on from its derivatives (and is counted once)
    left = max_iterations - last.iterations + 1
    if left <= 1:
        whole = dataclasses.replace(last, paused=False, point=None)
        return DescentPath(path.effort, path.x, path.levels[:-1] + [whole])
    x, more = newton_descent(path.effort, path.x, tol=tol, max_iterations=left,
                             first=last.point, window=last.window)
    whole = dataclasses.replace(more, iterations=last.iterations + more.iterations - 1,
                                seconds=last.seconds + more.seconds,
                                curvature_steps=last.curvature_steps + more.curvature_steps)
    return DescentPath(path.effort, x, path.levels[:-1] + [whole])
