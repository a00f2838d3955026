"""Covariant geometry and the optimality conditions against independent derivations."""
import casadi as ca
import numpy as np
import pytest

from ocp_toolbox.equations import coriolis_term, optimality_conditions
from ocp_toolbox.geometry import Geometry
from ocp_toolbox.models import OneLink, TwoLink

RNG = np.random.default_rng(20261212)
MODELS = [TwoLink(), TwoLink(theta=(3.1, 0.4, 0.7, 10.0, 4.0))]


def euler_lagrange_of_cost(model):
    """EL equations (7) of γ(q, q̇, q̈) = ½ f M⁻¹ f, f the left side of (2), by AD on a 4-jet.

    Returns a function of the q-jet (q, q⁽¹⁾, …, q⁽⁴⁾) giving (EL, u, u̇, ü) with u = f and its
    total time derivatives — an independent route to (10b)."""
    n = model.dof
    Q = [ca.SX.sym(f"q{k}", n) for k in range(5)]

    def D(expr):
        return sum(ca.jtimes(expr, Q[k], Q[k + 1]) for k in range(4))

    M, V = model.mass_matrix(Q[0]), model.potential(Q[0])
    f = M @ Q[2] + coriolis_term(M, Q[0], Q[1]) + ca.gradient(V, Q[0])
    gamma = 0.5 * ca.dot(f, ca.solve(M, f))
    el = D(D(ca.gradient(gamma, Q[2]))) - D(ca.gradient(gamma, Q[1])) + ca.gradient(gamma, Q[0])
    du = D(f)
    return ca.Function("el", Q, [el, f, du, D(du)])


@pytest.mark.parametrize("model", MODELS + [OneLink()], ids=lambda m: m.name)
def test_control_equations_equal_euler_lagrange_of_invariant_cost(model):
    el_fun = euler_lagrange_of_cost(model)
    cov = optimality_conditions(model, "covariant")
    lag = optimality_conditions(model, "euler_lagrange")
    n = model.dof
    for _ in range(5):
        jet = [RNG.normal(size=n) for _ in range(5)]
        el, u, du, ddu = [np.array(x).ravel() for x in el_fun(*jet)]
        z = np.concatenate(jet[:3] + [u, du, ddu])
        r_cov = np.array(cov.residual(z)).ravel()
        r_lag = np.array(lag.residual(z)).ravel()
        scale = max(1.0, np.abs(el).max())
        # motion residual vanishes because u was taken from (2)
        assert np.allclose(r_cov[:n], 0, atol=1e-12 * scale)
        # (10b) in tensor form equals the Euler-Lagrange equations (7) of the invariant cost
        np.testing.assert_allclose(r_cov[n:], el, rtol=1e-11, atol=1e-11 * scale)
        np.testing.assert_allclose(r_lag[n:], el, rtol=1e-11, atol=1e-11 * scale)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: str(m.theta))
def test_tensor_symmetries(model):
    g = Geometry(model)
    n = model.dof
    for _ in range(5):
        q = RNG.uniform(-np.pi, np.pi, n)
        g1, g2 = g.christoffel_first_fn(q), g.christoffel_second_fn(q)
        R = g.riemann_fn(q)
        M = g.mass_matrix_fn(q)
        H = g.covariant_hessian_V_fn(q)
        # torsion-free: symmetric lower indices
        np.testing.assert_allclose(g1, g1.transpose(0, 2, 1), atol=1e-13)
        np.testing.assert_allclose(g2, g2.transpose(0, 2, 1), atol=1e-13)
        # eq. (4) lowers back to eq. (3)
        np.testing.assert_allclose(np.einsum("ij,jkl->ikl", M, g2), g1, atol=1e-12)
        # R^k_jil is antisymmetric in (i, l)
        np.testing.assert_allclose(R, -R.transpose(0, 1, 3, 2), atol=1e-12)
        # lowered R_kjil = M_km R^m_jil: antisymmetric in (k, j), pair-symmetric, Bianchi
        Rl = np.einsum("km,mjil->kjil", M, R)
        np.testing.assert_allclose(Rl, -Rl.transpose(1, 0, 2, 3), atol=1e-12)
        np.testing.assert_allclose(Rl, Rl.transpose(2, 3, 0, 1), atol=1e-12)
        bianchi = R + R.transpose(0, 2, 3, 1) + R.transpose(0, 3, 1, 2)
        np.testing.assert_allclose(bianchi, 0, atol=1e-12)
        # the covariant Hessian of V is symmetric
        np.testing.assert_allclose(H, H.T, atol=1e-12)


def test_metric_compatibility_against_finite_differences():
    """∂M_ij/∂q^k = Γ_ikj + Γ_jki, checked with central differences of M."""
    model = TwoLink()
    g = Geometry(model)
    q = np.array([0.3, -1.1])
    eps = 1e-6
    g1 = g.christoffel_first_fn(q)
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = eps
        dM = (g.mass_matrix_fn(q + dq) - g.mass_matrix_fn(q - dq)) / (2 * eps)
        np.testing.assert_allclose(dM, g1[:, k, :] + g1[:, :, k].T, atol=1e-8)


def test_gaussian_curvature_of_two_link_metric():
    """In 2-D, R_1212 = K det M, with K from the Brioschi formula (closed-form derivatives)."""
    model = TwoLink()
    g = Geometry(model)
    q = np.array([0.2, 0.9])
    R = g.riemann_fn(q)
    M = g.mass_matrix_fn(q)
    R1212 = np.einsum("m,m->", M[0], R[:, 1, 0, 1])
    # independent: Brioschi formula with E, F, G depending on q2 only
    t1, t2, t3 = model.theta[:3]
    c, s = np.cos(q[1]), np.sin(q[1])
    E, F, G = t1 + 2 * t2 * c, t3 + t2 * c, t3
    E2, F2, E22 = -2 * t2 * s, -t2 * s, -2 * t2 * c
    # Brioschi with u = q1, v = q2; every u-derivative vanishes and G is constant:
    # A = [[-E_vv/2, E_u/2, F_u - E_v/2], [F_v - G_u/2, E, F], [G_v/2, F, G]]
    # B = [[0, E_v/2, G_u/2], [E_v/2, E, F], [G_u/2, F, G]]
    Bm = np.array([[0.0, 0.5 * E2, 0.0], [0.5 * E2, E, F], [0.0, F, G]])
    A = np.array([[-0.5 * E22, 0.0, -0.5 * E2], [F2, E, F], [0.0, F, G]])
    K = (np.linalg.det(A) - np.linalg.det(Bm)) / (E * G - F**2) ** 2
    np.testing.assert_allclose(R1212, K * np.linalg.det(M), rtol=1e-9)


def test_one_link_is_flat():
    g = Geometry(OneLink())
    for q in RNG.uniform(-3, 3, 5):
        assert np.all(g.christoffel_first_fn([q]) == 0)
        assert np.all(g.christoffel_second_fn([q]) == 0)
        assert np.all(g.riemann_fn([q]) == 0)
        # ∇∇V = ∂²V = inertia ω² cos q
        m = OneLink()
        np.testing.assert_allclose(g.covariant_hessian_V_fn([q]),
                                   [[m.inertia * m.omega**2 * np.cos(q)]], rtol=1e-14)


def test_one_link_optimality_conditions_are_eq16():
    """(10) for one_link reduce to eq. (16): M(q̈ + ω² sin q) = u, ü + ω² u cos q = 0."""
    m = OneLink()
    oc = optimality_conditions(m)
    for z in RNG.normal(size=(5, 6)):
        q, dq, ddq, u, du, ddu = z
        r = np.array(oc.residual(z)).ravel()
        np.testing.assert_allclose(r[0], m.inertia * (ddq + m.omega**2 * np.sin(q)) - u,
                                   rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(r[1], ddu + m.omega**2 * u * np.cos(q), rtol=1e-13,
                                   atol=1e-13)


def test_motion_residual_matches_closed_form_two_link():
    """(10a) against the textbook two-link Coriolis terms h = −θ2 sin q2."""
    m = TwoLink()
    t1, t2, t3, t4, t5 = m.theta
    oc = optimality_conditions(m)
    for _ in range(5):
        q, dq, ddq, u = RNG.normal(size=(4, 2))
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        M = np.array([[t1 + 2 * t2 * c2, t3 + t2 * c2], [t3 + t2 * c2, t3]])
        C = np.array([-t2 * s2 * (2 * dq[0] * dq[1] + dq[1] ** 2), t2 * s2 * dq[0] ** 2])
        g = np.array([t4 * np.sin(q[0]) + t5 * np.sin(q[0] + q[1]), t5 * np.sin(q[0] + q[1])])
        z = np.concatenate([q, dq, ddq, u, np.zeros(4)])
        r = np.array(oc.residual(z)).ravel()[:2]
        np.testing.assert_allclose(r, M @ ddq + C + g - u, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name, rows", [("residual", (12,)), ("cost_integrand", (2, 2)),
                                        ("inverse_dynamics", (2, 2, 2)),
                                        ("residual_jacobian", (12,))])
def test_map_eval_gives_the_mapped_functions_numbers(name, rows):
    """The buffered evaluation returns exactly what the mapped Function returns, for dense
    outputs through the buffers and for the sparse Jacobian through CasADi's own call."""
    oc = optimality_conditions(TwoLink())
    args = [RNG.normal(size=(r, 37)) for r in rows]
    fast = oc.map_eval(name, *args)
    slow = oc.mapped(name, 37)(*args)
    fast = fast if isinstance(fast, tuple) else (fast,)
    slow = slow if isinstance(slow, (tuple, list)) else (slow,)
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow):
        assert np.array_equal(a, np.asarray(b))


def test_map_eval_rejects_mismatched_inputs():
    oc = optimality_conditions(TwoLink())
    with pytest.raises(ValueError, match="one number of points"):
        oc.map_eval("cost_integrand", np.zeros((2, 5)), np.zeros((2, 6)))
    with pytest.raises(RuntimeError):       # CasADi's own dimension check
        oc.map_eval("cost_integrand", np.zeros((3, 5)), np.zeros((2, 5)))
