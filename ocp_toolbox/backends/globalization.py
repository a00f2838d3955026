"""``globalization = "auto"``: the toolbox's cold strategy for the indirect backends.

The backends that solve the optimality conditions (10) — chfe, qhfe and indirect-shooting — use
Newton's method, which converges only from a start near an extremal and then to whichever
extremal that is. ``globalization = "none"`` is the paper's method as written: one Newton
iteration from the backend's start. ``"auto"`` (the default) chains, and stops at the first
certified local minimum:

1. **Newton from the backend's own start** (the paper's linearized system for the Hermite
   backends, the boundary cubic for shooting; or the start given), first with full steps, then
   with Armijo damping, each capped at :data:`FIRST_STEPS` steps and stopped early when the
   steps grow :data:`EARLY_DIVERGENCE` times. A converged result is accepted if the Jacobi test
   (:mod:`ocp_toolbox.minimality`) certifies it a local minimum. From the backend's own start
   the Armijo attempt is first tried on a *probe* (:func:`_probe`): the backend at the
   resolution of a pi_tol solve's first level (chfe 6, qhfe 3 elements per second;
   indirect-shooting 20 RK4 steps per second), when that is at least twice coarser than the
   backend's. It is skipped where the probe's iteration ran and did not converge: by the
   mesh-independence principle (Allgower et al. 1986) the same Newton iteration from the same
   start behaves alike on a finer discretization of the same problem. A probe that fails before
   its first step (RK4 unstable at its step) skips nothing. ``python studies/probe_check.py``
   compares the probe with the attempt on every cold auto case of the stiffness study
   (``results/probe_check/probe.md``): no attempt that converges is skipped. A given solution is
   not probed: projected on the probe's coarse mesh it is a worse start there than on the
   backend's.
2. **Descent on the effort** J[q] over quintic Hermite paths (:mod:`ocp_toolbox.backends.descent`)
   from the boundary cubic, on nested meshes of 2.5, 5, 10, 20 and 40 elements per second. A
   descent can only go downhill, so it heads for a minimum, never a saddle: a stationary point
   that is no minimum (the boundary cubic can be one, exactly: the constant path of the one-link
   arm held horizontal beyond its conjugate point) it leaves along a direction of negative
   curvature, and the note of the mesh counts those steps. From the second mesh on, the
   backend's Newton iteration polishes the path (u from the inverse dynamics along it) at the
   backend's own resolution, capped at :data:`POLISH_STEPS` steps; the first polished solution
   that the Jacobi test certifies is returned. On those meshes the descent first *pauses* where
   its Newton decrement falls below :data:`POLISH_PAUSE` · J_h while it crawls (that decrement
   no smaller than the smallest of the previous four:
   :func:`~ocp_toolbox.backends.descent.newton_descent`; a descent in Newton's local phase,
   whose decrements fall at every step, ends in a few more steps and is not paused), for a
   polish; only if that polish is not certified
   does the descent go on to :data:`DESCENT_TOL` on the same mesh, for a second polish. At long
   horizons the descent crawls along a curved valley of J_h (decrements that stall and rise
   again) long after its path lies in the polish's basin (``python studies/polish_pause.py``,
   results/polish_pause/: on two_link at T = 100 s the polish of the 1000-element path
   converges, to the same PI, from the paths of most of the descent's steps before
   DESCENT_TOL).
3. **More shooting segments** (indirect-shooting only): the finest descent path is polished by
   the same Newton iteration on K · 4, K · 16 and K · 64 segments (K the ``segments`` given, each
   segment keeping at least 8 RK4 steps), until one is certified. Single shooting's sensitivity
   grows like exp(λT): on ur5 and ur5_arm3 its integration blows up at T = 2 s from every start
   of the chain, and multiple shooting from the same path converges. The solution's
   ``info["segments"]`` says which K it came from; the build of the new transcription is part of
   the solve time. A given solution of the backend's own with more segments than the backend (a
   continuation in T from such a solution) is first continued on its segments, with full steps
   (:func:`_in_the_start_formulation`), before anything on K; a pi_tol level keeps the previous
   level's segments the same way (``IndirectShooting.continuation_options``).
4. Otherwise the run fails (status of the last attempt) and the message lists every attempt; a
   converged extremal that is not certified is returned as such (its ``minimality`` says so) when
   nothing better was found.

``"lowest"`` runs the same chain, but a minimum certified in step 1 does not end it: the descent
of step 2 runs too, then steps 2 and 3 again with a *nonmonotone* descent (the Armijo test
against the largest J_h of the last :data:`LOWEST_WINDOW` iterates:
:func:`~ocp_toolbox.backends.descent.newton_descent`), then the *excursion search*: the descent
on the first mesh from the boundary cubic with one turning joint taken once round (±2π) and
back over the first or last 30 % of the horizon or the whole of it
(:func:`~ocp_toolbox.backends.descent.excursion_screen`, 6 starts per joint), and, from each
joint's lowest start that ends more than :data:`EXCURSION_MARGIN` below the cubic's descent
there (lowest first: the order of the joints' leads is not that of the minima they lead to),
steps 2 and 3 again, with one mesh more (80 elements per second: its swings are fast) where
the Hermite backend has more elements than the finest mesh. Of the
certified minima found (from the start, the descent, the nonmonotone descent, the excursion
descent) the one of lowest PI is returned (an earlier one where they agree to 1e-9); the message
and the events ``screen`` and ``lowest`` say which. "auto" returns the
first certified local minimum, which need not be the lowest: on the one-link arm held horizontal
(q0 = qT = π/2 at rest) beyond its conjugate points Newton from the linearized start converges
to a certified minimum of PI 19.79 at T = 4 s (126.55 at 6 s), the descent to one of 4.1924
(0.34434) (``tests/test_saddle_start.py``); on ur5_arm3 at T = 10 s the monotone descent ends on
a certified minimum of PI 68.199 and the nonmonotone one on one of 29.248
(``tests/test_nonmonotone.py``); there the excursion search ends on one of 12.7346 at qhfe
N = 800 (``tests/test_excursions.py``; at N = 200 its polishes certify none), the lowest of the
nine distinct certified minima that ``python studies/excursion_starts.py`` finds from its 37
starts and the cold solves (results/lowest_minimum/excursions.md). The price is every search
on every solve (the screen: 6 coarse descents per joint). The nonmonotone
descent is not auto's own: it crosses curved valleys in fewer steps, but which basin it ends in
is no more predictable than the monotone one's, and with other windows it ended in poorer ones
(:data:`LOWEST_WINDOW`), so it is only compared. In a pi_tol solve the levels after the first
follow the previous level's extremal, and with ``"lowest"`` each also runs the searches again at
its resolution (the descents shared, the polishes new), all but the excursion search
(:func:`without_excursions` says why); a certified minimum lower than the one followed restarts
the ladder on it (:func:`~ocp_toolbox.backends.accuracy._rival_at_level`: ur5_arm3 at 10 s,
whose lower minimum the first levels are too coarse to certify). The excursion search runs
once more, alone (:func:`only_excursions`), at the level that meets pi_tol, and a lower
certified minimum restarts the ladder there too.

Why this chain, by measurement (two_link, the stiffness study's horizons, 40 elements per
second): Newton from the linearized start converges to the lowest minimum known up to T = 5 s
with full steps and to 8 s with Armijo damping, then diverges; continuation in T follows the
minimal branch to a fold at 6.36 s and the minimum at 7 s lies on another branch; the λ-homotopy
from the linearized system to the full one (natural continuation) stalls at a fold too. The
descent from the boundary cubic ended at the lowest minimum known at every horizon tried (5 …
100 s, and on one_link; not on ur5_arm3, whose lower minima from 2 s on,
``results/lowest_minimum/branch.md`` and ``excursions.md``, it misses), and the polish converges
once the descent's mesh resolves the motion: on two_link (chfe, the stiffness study's cold rows)
from the path of 5 elements per second up to 50 s and of 10 at 60 … 100 s (5 at 70 s), where the
free motion of the arm is chaotic and the basin of the minimum narrow. ``message`` and
``info["globalization"]`` say what was tried: its ``steps`` are the message's notes, its
``events`` the same as records (:data:`EVENT_KEYS`: each attempt's resolution, status, steps,
time and Jacobi verdict, each mesh's descent), which ``ocp-toolbox solve --json`` prints as
``globalization``; every Newton step of every attempt is in ``history`` with its ``phase``.
Within :func:`shared_descent` (the levels of a pi_tol solve) the descent of a problem runs once
and later solves polish its paths, and a Hermite level (``caps_descent``) whose polishes have
all failed descends no further than its own number of elements: the finer meshes are left to the
finer levels, which need them only if the coarser paths fail them too. (A level that found an
extremal not certified goes on, as a single solve does: a finer path can lead its polish to a
certified minimum.) This spares a failing coarse level the descents on meshes finer than its
own, which the converging level may not need. For the same reason such a level does not resume a
paused descent whose polish failed when its next mesh is finer than its own: a finer level
polishes the paused path first and resumes it only if that polish fails too (two_link at T = 100
s: level 1200 fails to polish the paused 1000-element path and leaves it, level 2400 converges
from it without a resume; ``tests/test_descent_pause.py``). Phase 1 too runs once per damping in
such a solve: an attempt from the backend's own start that did not converge on a coarser level
(or its probe) is not repeated on the finer ones, for the reason above, and the message says
where it failed.

References: E. L. Allgower, K. Böhmer, F. A. Potra, W. C. Rheinboldt, "A mesh-independence
principle for operator equations and their discretizations," SIAM J. Numer. Anal. 23 (1986),
pp. 160–169.

The strategy uses no other backend's solution: the descent is a minimization of the problem's own
cost, and the result is the backend's own discretization of (10), polished by its own Newton
iteration.
"""
from __future__ import annotations

import contextvars
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from ..errors import InputError
from ..problem import Problem
from ..solution import Certificate, Lazy, Solution
from .base import Option, transcription
from .descent import excursion_screen, initial_path, mesh_sizes, refine, resume
from .starts import path_start

#: the option of every backend that solves the optimality conditions with Newton's method
OPTION = Option("globalization", "auto", "'auto': Newton from the start, then a descent on the "
                "effort polished by Newton, until the Jacobi test certifies a local minimum "
                "(ocp_toolbox.backends.globalization); 'lowest': as 'auto', but the descent "
                "runs on every solve, then a second, nonmonotone descent, then one from each "
                "joint's lowest excursion start (the joint once round and back) that screens "
                "below the cubic, and the lowest of the certified minima found is returned; "
                "'none': the single Newton iteration (the paper's method)", str,
                choices=("auto", "lowest", "none"))
#: the values of OPTION that run :func:`auto`
AUTO = ("auto", "lowest")

#: Newton steps allowed to each attempt of phase 1, and to each polish of phase 2
FIRST_STEPS, POLISH_STEPS = 20, 25
#: an attempt stops when its step grows this many times over its first (it is diverging), or
#: when three damped steps in a row are shorter than STALL_ALPHA (it is crawling)
EARLY_DIVERGENCE, STALL_ALPHA = 1e4, 1.0 / 64
#: descent: decrement tolerance and steps per mesh
DESCENT_TOL, DESCENT_STEPS = 1e-10, 400
#: the polish starts from the second mesh on
FIRST_POLISH_LEVEL = 1
#: on a mesh it polishes, the descent first pauses at a decrement of POLISH_PAUSE J_h for a
#: polish, and goes on to DESCENT_TOL only if that polish is not certified
POLISH_PAUSE = 1e-5
#: globalization = "lowest": the Armijo window of its second descent (nonmonotone, after the
#: monotone one; :func:`~ocp_toolbox.backends.descent.newton_descent`). 10, by ``python
#: studies/descent_window.py`` (results/descent_window/window.md): in auto's chain it ended on
#: the monotone descent's minimum or a lower one in all 137 solves (ur5_arm3 at 10-12 s: PI
#: 29.25 against 68.20), where windows of 5, 8, 15 and 20 ended on poorer ones at some horizons
LOWEST_WINDOW = 10
#: globalization = "lowest": the excursion search runs from each joint's lowest start whose
#: J_h on the first mesh is below the boundary cubic's descent there by more than this,
#: relative
EXCURSION_MARGIN = 1e-3
#: the Armijo window of auto's own descent: 1, the monotone test (``python
#: studies/descent_window.py`` runs the chain with others: results/descent_window/)
AUTO_WINDOW = 1
#: a polish whose PI exceeds the descent path's J_h this many times left the path's basin
#: (every converged polish of the committed studies is within 0.98 ... 1 + 1e-6 of its path's
#: J_h, the lowest from a 5-per-second path of two_link at T = 70 s: tests/test_saddle_start.py)
POLISH_BASIN = 1.1

#: the descent paths of the enclosing :func:`shared_descent`, by (id of the problem, N), and
#: where its phase-1 attempts failed, by ("phase 1", id of the problem, damping, label)
_SHARED: contextvars.ContextVar[dict | None] = contextvars.ContextVar("ocp_toolbox_descent",
                                                                      default=None)


#: how globalization = "lowest" treats its excursion search: "with" (the default), "without"
#: (:func:`without_excursions`) or "only" (:func:`only_excursions`)
_EXCURSIONS: contextvars.ContextVar[str] = contextvars.ContextVar("ocp_toolbox_excursions",
                                                                 default="with")


@contextmanager
def without_excursions() -> Iterator[None]:
    """Within this context (in this thread), ``globalization = "lowest"`` leaves out its
    excursion search. The levels of a pi_tol ladder after the first use it
    (:func:`~ocp_toolbox.backends.accuracy._rival_at_level`): an excursion's fast swings are
    certified only far beyond the levels' own resolutions, so a restart on one came too late
    to finish within max_nodes, and a coarse level certified a minimum that the next did not
    keep (chfe on ur5_arm3 at 10 s, when the levels ran it). The ladder runs the excursion
    search once more where it meets pi_tol instead (:func:`only_excursions`)."""
    token = _EXCURSIONS.set("without")
    try:
        yield
    finally:
        _EXCURSIONS.reset(token)


@contextmanager
def only_excursions() -> Iterator[None]:
    """Within this context (in this thread), ``globalization = "lowest"`` runs its excursion
    search alone: no phase 1, no descent from the boundary cubic (whose J_h on the first mesh
    the screen is compared with comes from the enclosing :func:`shared_descent`, or is
    computed), and no cap on its meshes from the resolution, as the search is the last of its
    pi_tol ladder. Only where :func:`excursion_search_due` holds. The level where a pi_tol
    ladder meets its tolerance uses it (:func:`~ocp_toolbox.backends.accuracy.
    solve_to_tolerance`): the ladder's first level screens the excursion starts on a mesh that
    is as fine as the first descent mesh, but polishes their paths only up to its own
    resolution, too coarse for an excursion's swings (the 6-joint UR5 at 2 s: qhfe 6 elements,
    where 40 certify the excursion's minimum: ``tests/test_excursions.py``)."""
    token = _EXCURSIONS.set("only")
    try:
        yield
    finally:
        _EXCURSIONS.reset(token)


def excursions_enabled() -> bool:
    """Whether ``globalization = "lowest"`` runs its excursion search in this context."""
    return _EXCURSIONS.get() != "without"


def _cubic_descent(problem: Problem, N: int):
    """The boundary cubic's descent on the first mesh of N elements, as auto's monotone search
    does it (shared within :func:`shared_descent`)."""
    return _descend(problem, initial_path(problem, N), N, None, window=AUTO_WINDOW,
                    origin="cubic")[0]


def _due_leads(screen, cubic_J: float) -> list:
    """The joints' leads of the ``screen`` (:class:`~ocp_toolbox.backends.descent.Screen`)
    whose J_h on the first mesh is below the cubic's by more than :data:`EXCURSION_MARGIN`,
    lowest first: the excursion search runs from each."""
    return [(o, lb) for o, lb in screen.leads if o.levels[0].J < (1.0 - EXCURSION_MARGIN) *
            cubic_J]


def excursion_mesh(problem: Problem) -> int:
    """Elements of the excursion search's finest mesh (the extra one, twice the finest of
    :func:`~ocp_toolbox.backends.descent.mesh_sizes`: 80 per second), where a Hermite backend
    with more elements descends to it."""
    return 2 * mesh_sizes(problem.T)[-1]


def excursion_search_due(problem: Problem) -> bool:
    """Whether ``globalization = "lowest"`` on ``problem`` runs its excursion search: the
    screen (:func:`~ocp_toolbox.backends.descent.excursion_screen`) found a start whose
    descent on the first mesh ends below the boundary cubic's. Both descents are those of the
    enclosing :func:`shared_descent` where a solve there computed them."""
    N = mesh_sizes(problem.T)[0]
    (screen, _), _ = _screen(problem, N)
    return bool(_due_leads(screen, _cubic_descent(problem, N).levels[0].J))


@contextmanager
def shared_descent() -> Iterator[None]:
    """Within this context (in this thread), auto solves of the same Problem object share
    their descent paths: the descent depends on the problem alone (its meshes on T, its start
    on the boundary values), not on the backend's resolution, so a second solve at another
    resolution would repeat the first one's bit for bit. A pi_tol solve uses it: a level whose
    polish fails leaves its descent to the next level, which polishes the same paths at its
    own resolution (its message says which meshes it reused). Nothing outlives the context."""
    token = _SHARED.set({})
    try:
        yield
    finally:
        _SHARED.reset(token)


def _descend(problem: Problem, path, N: int, pause: float | None = None, more: bool = False,
             window: int = 1, origin: str = "cubic"):
    """(the path refined on N elements, whether it was reused from :func:`shared_descent`):
    to the decrement ``pause`` if given, or, with ``more``, the paused ``path`` (on N
    elements) resumed to :data:`DESCENT_TOL`; ``window``: the descent's Armijo window;
    ``origin``: the start the descent came from (the boundary cubic, or the excursion search's
    label). The shared paths of N are the paused one and the resumed one, so that a later
    solve polishes the same paths in the same order."""
    return _shared((id(problem), N, window, origin) + (("resumed",) if more else ()), problem,
                   lambda: resume(path, DESCENT_TOL, DESCENT_STEPS) if more else
                   refine(path, N, DESCENT_TOL, DESCENT_STEPS, pause, window))


def _screen(problem: Problem, N: int):
    """(:func:`~ocp_toolbox.backends.descent.excursion_screen` on N elements and its seconds,
    whether it was reused from :func:`shared_descent`: it depends on the problem alone)."""
    def screen():
        t0 = time.perf_counter()
        return excursion_screen(problem, N, DESCENT_TOL, DESCENT_STEPS), \
            time.perf_counter() - t0
    return _shared(("excursion screen", id(problem), N), problem, screen)


def _shared(key: tuple, problem: Problem, compute: Callable[[], Any]) -> tuple[Any, bool]:
    """(``compute()``, False), kept under ``key`` in the enclosing :func:`shared_descent`; or
    (the value kept, True) where an earlier solve of the same ``problem`` computed it."""
    shared = _SHARED.get()
    hit = shared.get(key) if shared is not None else None
    if hit is not None and hit[0] is problem:
        return hit[1], True
    value = compute()
    if shared is not None:
        shared[key] = (problem, value)                 # the problem kept: its id stays its own
    return value, False


def _window_tag(window: int) -> str:
    """What the notes add for a descent with an Armijo ``window`` (nothing for the monotone)."""
    return "" if window == 1 else f" (nonmonotone, window {window})"


def _phase1_key(problem: Problem, damping: str, label: str) -> tuple:
    return ("phase 1", id(problem), damping, label)


def _earlier_failure(problem: Problem, damping: str, label: str) -> str | None:
    """Where phase 1 with this damping and start failed on a coarser level of the enclosing
    :func:`shared_descent` ("nodes = 600 (diverged)"), or None."""
    shared = _SHARED.get()
    hit = shared.get(_phase1_key(problem, damping, label)) if shared is not None else None
    return hit[1] if hit is not None and hit[0] is problem else None


def _record_failure(problem: Problem, damping: str, label: str, where: str, sol) -> None:
    shared = _SHARED.get()
    key = _phase1_key(problem, damping, label)
    if shared is not None and key not in shared:
        shared[key] = (problem, f"{where} ({sol.status_name})")


def _resolution(backend, opts) -> str:
    """What sets the backend's accuracy, as "nodes = 600" or "steps = 400"."""
    from .accuracy import resolution_key, resolution_of
    cls = type(backend)
    return f"{resolution_key(cls)} = {resolution_of(cls, backend.nodes, opts)}"


def _probe(backend, problem: Problem, opts):
    """(transcription, options) of the probe of the Armijo attempt (module docstring): the
    backend at the first resolution of a pi_tol solve, if that is at least twice coarser than
    its own, so that the probe costs at most about half the attempt it may spare; else None
    (also where the resolution does not set the accuracy: indirect shooting with CVODES)."""
    from .accuracy import at_resolution, first_resolution, resolution_of
    cls = type(backend)
    if cls.order_of_pi(opts) is None:
        return None
    coarse = first_resolution(cls, problem.T)
    if 2 * coarse > resolution_of(cls, backend.nodes, opts):
        return None
    try:
        return at_resolution(cls, problem, backend.nodes, opts, coarse)
    except InputError:                     # the size guards (more segments than steps, say)
        return None


def auto(backend, problem: Problem, opts: dict[str, Any], start,
         callback: Callable[[dict], None] | None) -> Solution:
    """Solve with the chain of the module docstring; ``backend`` provides ``attempt`` (one
    Newton solve), ``is_minimum`` (the quick Jacobi test: the second variation positive
    definite) and ``certify`` (the full test, which becomes the solution's lazy certificate),
    and optionally ``escalations`` (indirect shooting's segment counts) and ``caps_descent``
    (the Hermite backends: a failing pi_tol level descends no finer than its mesh)."""
    t0 = time.perf_counter()
    record = _Record(backend.name, callback, opts["globalization"])
    max_it = opts["max_iterations"]
    candidates: list[tuple[Solution, Certificate]] = []
    last = None
    # the backend's own start is the same on every mesh; a given solution, projected on a
    # coarser mesh, is a worse start there than on the finer one
    own_start = not isinstance(start, Solution)
    lowest = opts["globalization"] == "lowest"
    only = lowest and _EXCURSIONS.get() == "only"      # the excursion search alone
    best = None                    # with "lowest": the minimum certified in phase 1
    found = None if only else _in_the_start_formulation(backend, problem, opts, start, record,
                                                        max_it)
    if found is not None:
        variant, last = found
        done = record.check(variant, last, candidates)
        if done is not None:
            if not lowest:
                return record.finish(done, t0)
            best = done
    for damping in ("none", "armijo") if best is None and not only else ():
        label = f"Newton ({damping} damping) from {_start_label(start, opts)}"
        earlier = _earlier_failure(problem, damping, label) if own_start else None
        if earlier is not None:
            record.skip(label, f"it did not converge at {earlier} earlier in this solve")
            continue
        coarse = _probe(backend, problem, opts) if damping == "armijo" and own_start else None
        if coarse is not None:
            variant, vopts = coarse
            where = f"{_resolution(variant, vopts)}, the probe"
            probe = record.attempt(variant, problem, vopts, start, damping,
                                   min(FIRST_STEPS, max_it), f"{label} on {where}", probe=True)
            # a probe that failed before its first step (RK4 unstable at its step, say) says
            # nothing about the finer mesh
            if not probe.converged and probe.niter > 0:
                _record_failure(problem, damping, label, where, probe)
                record.skip(label, "as it did not converge on the probe")
                continue
        sol = record.attempt(backend, problem, opts, start, damping, min(FIRST_STEPS, max_it),
                             label)
        last = sol
        if own_start and not sol.converged and sol.niter > 0:      # it went astray
            _record_failure(problem, damping, label, _resolution(backend, opts), sol)
        done = record.check(backend, sol, candidates)
        if done is not None:
            if not lowest:
                return record.finish(done, t0)
            best = done
            break                              # compared with the descent's minimum
        if sol.converged:
            break                              # an extremal that is no minimum: descend
    sizes = mesh_sizes(problem.T)
    cap = backend.nodes if _SHARED.get() is not None and not only and \
        getattr(backend, "caps_descent", False) else None

    def capped(j: int, meshes=sizes) -> bool:
        """Whether this level leaves mesh j (and what follows) to the finer levels."""
        return cap is not None and j < len(meshes) and meshes[j] > cap and \
            j > FIRST_POLISH_LEVEL and not candidates

    def search(window: int, origin=None, origin_label: str = "cubic"):
        """Phase 2 (and 3) with the descent's Armijo ``window``, from the boundary cubic or
        from ``origin`` (the excursion screen's path, already descended on the first mesh,
        labelled ``origin_label``): (its first certified polish or None, the descent path);
        ``last`` becomes its last attempt."""
        nonlocal last
        path = initial_path(problem, sizes[0]) if origin is None else origin
        # an excursion's swings are fast: one mesh more where the backend resolves finer
        # than the finest (its polish needs the path about as fine as its own mesh)
        finer = origin is not None and getattr(backend, "caps_descent", False) and \
            backend.nodes > sizes[-1]
        meshes = sizes + [excursion_mesh(problem)] if finer else sizes
        tag = _window_tag(window) + ("" if origin is None else
                                     f" (from the excursion {origin_label})")
        deferred = False
        for k, N in enumerate(meshes):
            if capped(k, meshes):
                record.stop(f"no finer descent: every polish failed, and meshes finer than "
                            f"this level's {cap} elements are left to the finer levels")
                break
            polished = k >= FIRST_POLISH_LEVEL
            path, reused = _descend(problem, path, N, POLISH_PAUSE if polished else None,
                                    window=window, origin=origin_label)
            resumed, spent = False, path.levels[-1].seconds
            while True:
                lv = path.levels[-1]
                record.descent(lv, resumed, reused, spent)
                if not polished or (resumed and path.x is paused_x):
                    break                  # (resumed with no step left: polished already)
                seed = path_start(problem, path.interpolant, f"descent (N = {N}){tag}")
                sol = record.attempt(backend, problem, opts, seed, "none",
                                     min(POLISH_STEPS, max_it),
                                     f"Newton polish of the descent path (N = {N}"
                                     + (", paused" if lv.paused else "") + f"){tag}")
                last = sol
                done = record.check(backend, sol, candidates)
                if done is not None and not record.left_the_basin(done, lv.J, candidates):
                    return done, path
                if not lv.paused:
                    break
                if capped(k + 1, meshes):  # the resume, too, is left to the finer levels
                    record.stop(f"no resumed or finer descent: every polish failed, and the "
                                f"paused descent on N = {N} and meshes finer than this "
                                f"level's {cap} elements are left to the finer levels")
                    deferred = True
                    break
                paused_x, before = path.x, lv.seconds
                path, reused = _descend(problem, path, N, more=True, window=window,
                                        origin=origin_label)
                resumed, spent = True, path.levels[-1].seconds - before
            if deferred:
                break
        escalations = getattr(backend, "escalations", None)      # more shooting segments
        if escalations is not None:
            seed = path_start(problem, path.interpolant, f"descent (N = {meshes[-1]}){tag}")
            for variant, vopts, K in escalations(problem, opts):
                sol = record.attempt(variant, problem, vopts, seed, "none",
                                     min(POLISH_STEPS, max_it), f"Newton polish of the "
                                     f"descent path (N = {meshes[-1]}){tag} with {K} segments")
                last = sol
                done = record.check(variant, sol, candidates)
                if done is not None and not record.left_the_basin(done, path.levels[-1].J,
                                                                  candidates):
                    return done, path
        return None, path

    # with "lowest", every search has an entry: its certified minimum, or None
    found = {} if only else {"start": best} if lowest else {}
    path = None
    for window in () if only else (AUTO_WINDOW, LOWEST_WINDOW) if lowest else (AUTO_WINDOW,):
        done, searched = search(window)
        path = path or searched                # the first search's, for the notes below
        if not lowest and done is not None:
            return record.finish(done, t0)
        if lowest:
            found["descent" if window == 1 else "nonmonotone descent"] = done
    if lowest and excursions_enabled():
        (screen, spent), reused = _screen(problem, sizes[0])
        cubic = (path or _cubic_descent(problem, sizes[0])).levels[0].J
        leads = _due_leads(screen, cubic)
        if only and not leads:
            raise RuntimeError("only_excursions() where excursion_search_due() is False")
        record.screen(sizes[0], screen, cubic, leads, 0.0 if reused else spent, reused)
        for k, (origin, label) in enumerate(leads):     # each joint's lead, lowest first
            key = "excursion descent" + ("" if k == 0 else f" ({label})")
            found[key] = search(AUTO_WINDOW, origin, label)[0]
    if any(v is not None for v in found.values()):
        return record.finish(record.lowest_of(found), t0)
    if candidates:                              # converged, but not certified a minimum
        sol, cert = min(candidates, key=lambda c: c[0].metrics["pi"])
        return record.finish((sol, cert), t0)
    if only:                                    # the excursion search certified nothing
        return record.finish((last, None), t0, failed=True)
    finest = path.levels[-1]
    if getattr(backend, "escalations", None) is None and finest.converged and \
            not finest.saddle:
        record.stop(f"the descent converged (N = {finest.N} quintic elements, J_h = "
                    f"{finest.J:.8g}) and every polish failed: nodes = {backend.nodes} "
                    f"({backend.nodes / problem.T:.3g} per second) may be too coarse for "
                    f"T = {problem.T:g} s; give more nodes, or pi_tol")
    return record.finish((last, None), t0, failed=True)


def _in_the_start_formulation(backend, problem: Problem, opts, start, record, max_it):
    """From a given solution whose formulation the backend must keep
    (:meth:`~ocp_toolbox.backends.base.Backend.continuation_options`: indirect shooting's
    segments, where step 3 added them to an earlier pi_tol level or to the previous horizon of
    a continuation), one Newton attempt with full steps in that formulation, before anything
    in the backend's own; (the transcription, the attempt's Solution), or None where it does
    not apply. Single shooting's integration from such a start blows up as it did where the
    segments were added (ur5 and ur5_arm3 at T = 2-6 s: every attempt of the chain on K = 1
    fails again), and the K-segment system has the same solution, the same RK4 steps only cut
    at the segment ends."""
    if not isinstance(start, Solution):
        return None
    kept = type(backend).continuation_options(opts, start)
    if kept is opts:
        return None
    try:
        variant = transcription(type(backend), problem, backend.nodes, kept)
    except InputError:                     # the size guards
        return None
    changed = ", ".join(f"{k} = {v}" for k, v in kept.items() if opts.get(k) != v)
    return variant, record.attempt(
        variant, problem, kept, start, "none", min(FIRST_STEPS, max_it),
        f"Newton (none damping) from {_start_label(start, opts)} with its {changed}")


def _start_label(start, opts) -> str:
    if isinstance(start, Solution):
        return f"the given start ({start.backend})"
    return f"the {start or opts['start']} start"


#: the fields of the events in ``info["globalization"]["events"]``, by kind of event (every
#: event also has ``event``, its kind, and ``note``, its line of ``info["globalization"]
#: ["steps"]``, which the message joins); ``seconds`` are wall times of this solve
EVENT_KEYS: dict[str, tuple[str, ...]] = {
    # one Newton attempt: its label in the notes, the ``phase`` of its steps in ``history``,
    # its damping and resolution ("nodes = 600"), whether it is phase 1's probe, its status
    # and steps, the Jacobi test of a converged one ("positive definite", the quick test that
    # accepted it, or the full test's verdict) and its time, and whether its certified PI
    # left the descent path's basin
    "attempt": ("label", "phase", "damping", "resolution", "probe", "status", "iterations",
                "seconds", "jacobi", "jacobi_seconds", "left_basin"),
    "skipped": ("label", "reason"),        # a phase-1 attempt not run, and why
    # the descent on one mesh (:class:`~ocp_toolbox.backends.descent.Level`): ``steps`` counts
    # the whole descent on the mesh (a resumed one's include those before its pause),
    # ``seconds`` what this solve spent on the event (0 when reused from an earlier level of a
    # pi_tol solve, the part after the pause when resumed)
    "descent": ("N", "steps", "J_h", "decrement", "converged", "paused", "resumed", "reused",
                "curvature_steps", "saddle", "seconds", "window"),
    "jacobi": ("verdict",),               # the note of the attempt's test
    "left_basin": ("pi", "J_h"),          # the attempt before it left the path's basin
    # globalization = "lowest": the PI of every search's certified minimum, by source ("start",
    # "descent", "nonmonotone descent", and "excursion descent" where the excursion screen
    # started that search from its lowest start, "excursion descent (<label>)" from another
    # joint's lead; None where it certified none), and the source of the one returned
    "lowest": ("compared", "returned"),
    # globalization = "lowest": the excursion screen on the first mesh (its number of starts,
    # the label and J_h of the lowest, the boundary cubic's J_h there, whether the search ran,
    # the labels of the joints' leads it followed, lowest first, the seconds this solve spent
    # on it: 0 when reused)
    "screen": ("N", "starts", "best", "J_h", "cubic_J_h", "searched", "followed", "seconds"),
    "stop": (),                           # why the chain ended without a minimum
}


class _Record:
    """The attempts of one auto solve: their events (:data:`EVENT_KEYS`, each with its note,
    the text the message joins), their history, the callback."""

    def __init__(self, name: str, callback, strategy: str = "auto"):
        self.name, self.callback, self.strategy = name, callback, strategy
        self.events: list[dict[str, Any]] = []
        self._event_of: dict[int, tuple[Solution, dict]] = {}    # the attempts' events
        self.history: list[dict] = []
        self.attempts = 0

    def note(self, text: str, event: str, **fields) -> dict[str, Any]:
        entry = {"event": event, **fields, "note": text}
        self.events.append(entry)
        return entry

    def skip(self, label: str, reason: str) -> None:
        self.note(f"{label}: skipped, {reason}", "skipped", label=label, reason=reason)

    def stop(self, text: str) -> None:
        self.note(text, "stop")

    def descent(self, level, resumed: bool, reused: bool, seconds: float) -> None:
        """The note and event of the descent on one mesh; ``seconds`` is what this solve spent
        on it (0 when reused, the time after the pause when resumed)."""
        self.note(f"descent on J over quintic Hermite paths, N = {level.N}"
                  + _window_tag(level.window)
                  + (", resumed" if resumed else "") + ": "
                  + ("reused from an earlier level of this solve, " if reused else "")
                  + level.describe(in_all=resumed), "descent",
                  N=level.N, steps=level.iterations, J_h=float(level.J),
                  decrement=float(level.decrement), converged=level.converged,
                  paused=level.paused, resumed=resumed, reused=reused,
                  curvature_steps=level.curvature_steps, saddle=level.saddle,
                  seconds=0.0 if reused else float(seconds), window=level.window)

    def screen(self, N: int, screen, cubic: float, followed: list, seconds: float,
               reused: bool) -> None:
        """The note and event of the excursion screen on N elements (a
        :class:`~ocp_toolbox.backends.descent.Screen`): its lowest path against the cubic's
        J_h there, and the joints' leads (path, label) the search follows
        (:func:`_due_leads`)."""
        origin, label = screen.best
        J = None if origin is None else float(origin.levels[0].J)
        leads = ", ".join(f"{lb} (J_h = {o.levels[0].J:.8g})" for o, lb in followed)
        self.note(f"excursion screen on N = {N}: "
                  + ("reused from an earlier level of this solve, " if reused else "")
                  + f"{len(screen.seen)} starts descended"
                  + (f", the lowest J_h = {J:.8g} ({label})" if J is not None else
                     ", none finite")
                  + f" against the cubic's {cubic:.8g}: "
                  + (f"searched from {leads}" if followed else "not searched"), "screen",
                  N=N, starts=len(screen.seen), best=label, J_h=J, cubic_J_h=float(cubic),
                  searched=bool(followed), followed=[lb for _, lb in followed],
                  seconds=float(seconds))

    def attempt(self, backend, problem, opts, start, damping, max_it, label,
                probe: bool = False) -> Solution:
        self.attempts += 1
        phase = f"attempt {self.attempts}"

        def on_step(entry):
            entry = dict(entry, phase=phase)
            self.history.append(entry)
            if self.callback is not None:
                self.callback(dict(entry, backend=self.name))
        t0 = time.perf_counter()
        sol = backend.attempt(problem, opts, start, damping=damping, max_iterations=max_it,
                              callback=on_step, divergence_factor=EARLY_DIVERGENCE,
                              stall_alpha=STALL_ALPHA)
        backend.enforce_invariant(sol, opts)
        self.note(f"{label}: {sol.status_name} after {sol.niter} steps"
                  + ("" if sol.converged else f" ({_short(sol.message)})"), "attempt",
                  label=label, phase=phase, damping=damping,
                  resolution=_resolution(backend, opts), probe=probe,
                  status=sol.status_name, iterations=sol.niter,
                  seconds=time.perf_counter() - t0, jacobi=None, jacobi_seconds=None,
                  left_basin=False)
        self._event_of[id(sol)] = (sol, self.events[-1])
        return sol

    def check(self, backend, sol, candidates):
        """(sol, certificate) if ``sol`` is a certified minimum, else None (kept if converged)."""
        if not sol.converged:
            return None
        t0 = time.perf_counter()
        if backend.is_minimum(sol):
            verdict, cert = "positive definite", None
        else:
            cert = backend.certify(sol)
            verdict = cert.verdict
        self._event_of[id(sol)][1].update(jacobi=verdict,
                                          jacobi_seconds=time.perf_counter() - t0)
        self.note(f"  Jacobi test: {verdict}", "jacobi", verdict=verdict)
        if cert is None:
            sol.certificate = Lazy(lambda: backend.certify(sol))
            return sol, None
        if cert.verdict == "local-minimum":
            return sol, cert
        candidates.append((sol, cert))
        return None

    def lowest_of(self, found: dict):
        """With ``globalization = "lowest"``: of the certified minima ``found`` (by source, in
        the order searched: "start" from phase 1, "descent", "nonmonotone descent",
        "excursion descent" and "excursion descent (<label>)" from the joints' leads where it
        ran; None where a search certified none), the one of
        lowest PI (an earlier one where they are equal to 1e-9, the same minimum), with a note
        and an event ``lowest`` that list every search."""
        pis = {k: None if v is None else float(v[0].metrics["pi"]) for k, v in found.items()}
        chosen = None
        for k, pi in pis.items():
            if pi is not None and (chosen is None or pi < pis[chosen] * (1.0 - 1e-9)):
                chosen = k
        self.note("lowest: " + ", ".join(
            f"the {k}'s certified minimum has PI {v:.8g}" if v is not None else
            f"the {k} certified none" for k, v in pis.items())
            + f": returned the {chosen}'s", "lowest", compared=pis, returned=chosen)
        return found[chosen]

    def left_the_basin(self, done, J_h: float, candidates) -> bool:
        """Whether the certified polish ``done`` = (solution, certificate) ended on a minimum
        of a PI above :data:`POLISH_BASIN` times the descent path's J_h: Newton's iteration
        went from the path to another, poorer extremal (indirect shooting on the held one-link
        arm at T = 4 s with 160 RK4 steps: PI 19.79 from a path of J_h = 4.19,
        ``tests/test_saddle_start.py``). It is kept as a candidate and the chain goes on."""
        pi = done[0].metrics["pi"]
        if not pi > POLISH_BASIN * J_h:
            return False
        self._event_of[id(done[0])][1]["left_basin"] = True
        self.note(f"  PI {pi:.8g} is {pi / J_h:.3g} times the descent path's J_h: the polish "
                  "left its basin (kept as a candidate)", "left_basin", pi=float(pi),
                  J_h=float(J_h))
        candidates.append(done)
        return True

    def finish(self, chosen, t0, failed: bool = False) -> Solution:
        sol, cert = chosen
        if cert is not None:
            sol.certificate = Lazy.of(cert)
        sol.history = self.history
        notes = [e["note"] for e in self.events]
        sol.info["globalization"] = {"strategy": self.strategy, "attempts": self.attempts,
                                     "steps": notes, "events": [dict(e) for e in self.events]}
        outcome = "no attempt converged" if failed else "returned the last converged attempt"
        head = "; ".join(notes)
        sol.message = f"{sol.message} [auto: {head}{'; ' + outcome if failed else ''}]"
        sol.solve_time_s = time.perf_counter() - t0
        return sol


def _short(message: str, limit: int = 90) -> str:
    first = message.split(" (start:")[0]
    return first if len(first) <= limit else first[:limit - 1] + "…"
