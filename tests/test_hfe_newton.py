"""The perturbation (Newton) iteration of the HFE backends, checked against independent
computations: the linearized start, the stopping norm, and the simplified last step."""
import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg

import ocp_toolbox as ot
from ocp_toolbox import hermite
from ocp_toolbox.api import transcribe


# the last flag: whether the converging step is the simplified one (at QHFE N = 20, T = 5 the
# step 1.6e-5 predicts 3.9e-8 > tol, and the exact step after it lands at 8.5e-11 < tol)
@pytest.mark.parametrize("backend, nodes, T, last", [("chfe", 60, 1.0, True),
                                                     ("qhfe", 20, 1.0, True),
                                                     ("chfe", 25, 5.0, True),
                                                     ("qhfe", 20, 5.0, False)])
def test_simplified_last_step_gives_the_exact_loops_solution(two_link, backend, nodes, T, last):
    problem = two_link.with_horizon(T)
    exact = ot.solve(problem, backend=backend, nodes=nodes, last_step="newton")
    fast = ot.solve(problem, backend=backend, nodes=nodes)
    assert exact.converged and fast.converged, (exact.message, fast.message)
    assert not any(e["simplified"] for e in exact.history)
    # only the confirming step may be simplified, and the count of steps is the exact loop's
    assert [e["simplified"] for e in fast.history] == [False] * (fast.niter - 1) + [last]
    assert fast.niter == exact.niter and ("simplified" in fast.message) == last
    # the returned iterates differ by O(‖Δq_k‖ ‖Δq_k+1‖) (below 1e-20 here) plus rounding
    for key in ("q", "dq", "u", "du"):
        np.testing.assert_allclose(fast.nodal[key], exact.nodal[key], rtol=0, atol=1e-11)
    assert abs(fast.pi - exact.pi) <= 1e-13 * exact.pi
    assert fast.info["final_residual_max"] < 1e-8


def test_simplified_last_step_on_the_free_motion(pendulum):
    exact = ot.solve(pendulum, backend="chfe", nodes=100, last_step="newton")
    fast = ot.solve(pendulum, backend="chfe", nodes=100)
    assert fast.converged and fast.niter == exact.niter
    np.testing.assert_allclose(fast.nodal["q"], exact.nodal["q"], rtol=0, atol=1e-11)


def test_simplified_correction_agrees_with_the_newton_step_to_first_order(two_link):
    """Δ̄ = -J(x_k-1)⁻¹F(x_k) against Δ = -J(x_k)⁻¹F(x_k): with J Lipschitz,
    ‖Δ̄ - Δ‖ ≤ c ‖x_k - x_k-1‖ ‖Δ‖, the fact the simplified termination test rests on."""
    problem = two_link.with_horizon(5.0)
    fe = transcribe(problem, "chfe", 25)
    tn = np.linspace(0, problem.T, fe.nodes + 1)
    with fe.workspace(problem.T) as ws:
        xs, _ = ws.start(problem, "linearized", tn)
        new_xs = ws.newton_step(xs)
        prev = ws.step_norm((new_xs - xs)[fe.st.free_idx])
        xs = new_xs
        ratios = []
        for _ in range(6):
            point = ws.evaluate(xs, jacobian=False)
            simplified = ws.simplified_direction(point)      # factors of J(x_k-1)
            new_xs = ws.newton_step(xs)                      # refactorizes at x_k
            exact = (new_xs - xs)[fe.st.free_idx]
            step = ws.step_norm(exact)
            if step < 1e-12:
                break
            diff = ws.step_norm(simplified - exact)
            ratios.append(diff / (prev * step))
            xs, prev = new_xs, step
    assert len(ratios) >= 4
    # c stays bounded along the iteration (measured 0.6-7.2 over six steps here; 20 leaves
    # room). A correction of zeroth order, ‖Δ̄ - Δ‖ ~ ‖Δ‖, would give ratios ~ 1/‖Δq_k-1‖,
    # above 200 in the last three steps (‖Δq_k-1‖ < 5e-3)
    assert max(ratios) < 20, ratios


def test_linearized_start_solves_the_linearized_system(two_link):
    """The start (Algorithm 2, lines 2-3), against the linearized collocation system
    assembled and solved here with SuperLU."""
    problem = two_link.with_horizon(2.0)
    fe = transcribe(problem, "qhfe", 12)
    st = fe.st
    with fe.workspace(problem.T) as ws:
        xs, kind = ws.start(problem, "linearized", np.linspace(0, problem.T, fe.nodes + 1))
        scale, dz = ws.scale(), ws.dz
        X = ws.nodal(xs)
    assert kind.startswith("linearized")
    rbar, jbar = (np.asarray(a) for a in fe.fun_rj1(np.zeros(6 * problem.n)))
    jet = scipy.sparse.diags(np.tile(dz, st.P)) @ st.jet_op      # x̃ -> z at every point
    lin = scipy.sparse.kron(scipy.sparse.identity(st.P), jbar) @ jet   # ∂F_lin/∂x̃
    b = xs.copy()
    b[st.free_idx] = 0.0                                         # the boundary values alone
    rhs = -(np.tile(rbar.ravel(), st.P) + lin @ b)
    free = scipy.sparse.linalg.spsolve(lin[:, st.free_idx].tocsc(), rhs)
    np.testing.assert_allclose(xs[st.free_idx], free, rtol=1e-10, atol=1e-12)
    # the boundary values are imposed (scaled: a = q, h b = h q̇)
    np.testing.assert_allclose(X, (xs / scale).reshape(fe.nodes + 1, st.F, problem.n))
    bv = problem.boundary
    np.testing.assert_allclose(X[[0, -1], 0], [bv.q0, bv.qT], atol=1e-14)
    np.testing.assert_allclose(X[[0, -1], 1], [bv.v0, bv.vT], atol=1e-13)


@pytest.mark.parametrize("linear_solver", ["banded", "splu"])
def test_linearized_start_does_not_depend_on_the_solves_before_it(two_link, linear_solver):
    """The rest-state factors are kept per h and the last start per h too: a solve gives the
    same bits first, after a solve of other boundary values at its h, and after other h."""
    a = two_link.with_horizon(1.7)
    b = a.with_boundary(qT=np.asarray(a.boundary.qT) + 0.1)
    other_h = a.with_horizon(1.9)

    def run(problem):
        sol = ot.solve(problem, backend="chfe", nodes=34, linear_solver=linear_solver)
        assert sol.converged, sol.message
        return {k: v.tobytes() for k, v in sol.nodal.items()}
    first = run(a)
    run(b)
    assert run(a) == first
    run(other_h)
    run(b)
    assert run(a) == first


@pytest.mark.parametrize("backend", ["chfe", "qhfe"])
def test_step_norm_is_the_papers_norm(two_link, backend):
    """‖Δq‖₃ (CHFE) or ‖Δq‖₅ (QHFE), Section III-B, as (∫ Σ_ν<nf (h^ν d^ν Δq/dt^ν)² dt)^½ with
    the derivatives scaled by h as the unknowns are, integrated here on the Hermite interpolant
    of a random increment with 10 Gauss points per element (exact for its degree)."""
    fe = transcribe(two_link, backend, 8)
    st = fe.st
    h = two_link.T / fe.nodes
    rng = np.random.default_rng(3)
    dx = rng.standard_normal(st.n_free)
    full = np.zeros(st.n_dofs)
    full[st.free_idx] = dx
    with fe.workspace(two_link.T) as ws:
        X = ws.nodal(full)
        norm = ws.step_norm(dx)
    tn = np.linspace(0, two_link.T, fe.nodes + 1)
    dq = hermite.HermiteInterpolant(fe.degree, tn, X[:, :st.nf].transpose(1, 2, 0))
    t, w = hermite.gauss_points(tn, 10)
    vals = dq.derivatives(t, tuple(range(st.nf)))
    integrand = sum((h ** nu * np.asarray(vals[nu])) ** 2 for nu in range(st.nf)).sum(axis=0)
    assert norm == pytest.approx(np.sqrt(np.sum(w * integrand)), rel=1e-12)
