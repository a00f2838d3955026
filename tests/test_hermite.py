"""Hermite bases, eq. (11)-(13), and the superconvergence of Fig. 2a."""
import numpy as np
import pytest

from ocp_toolbox.hermite import (HermiteInterpolant, fields, hfe_norm, local_basis,
                                 reference_basis)


@pytest.mark.parametrize("degree", [3, 5])
def test_nodal_interpolation_properties(degree):
    """Field k's shape function has k-th derivative 1 at its node, all else 0 at both nodes."""
    nf = fields(degree)
    for side, s in ((0, 0.0), (1, 1.0)):
        for nu in range(nf):
            vals = local_basis(degree, [s], nu)[0]          # (2, nf)
            expect = np.zeros((2, nf))
            expect[side, nu] = 1.0
            np.testing.assert_allclose(vals, expect, atol=1e-14)
            other = local_basis(degree, [1.0 - s], nu)[0]
            assert abs(other[side]).max() < 1e-14


def test_reference_functions_match_the_paper():
    t = np.array([-0.7, -0.2, 0.3, 0.9])
    a = np.abs(t)
    cubic = reference_basis(3, t)
    np.testing.assert_allclose(cubic[:, 0], (1 - a) ** 2 * (1 + 2 * a))
    np.testing.assert_allclose(cubic[:, 1], t * (1 - a) ** 2)
    quintic = reference_basis(5, t)
    np.testing.assert_allclose(quintic[:, 0], (1 - a) ** 3 * (1 + 3 * a + 6 * t**2))
    np.testing.assert_allclose(quintic[:, 1], t * (1 - a) ** 3 * (1 + 3 * a))
    np.testing.assert_allclose(quintic[:, 2], 0.5 * t**2 * (1 - a) ** 3)
    assert np.all(reference_basis(5, [-1.5, 1.2]) == 0)


def test_derivatives_against_finite_differences():
    s = np.linspace(0.05, 0.95, 7)
    eps = 1e-6
    for degree in (3, 5):
        for nu in (1, 2):
            fd = (local_basis(degree, s + eps, nu - 1) - local_basis(degree, s - eps, nu - 1)) \
                / (2 * eps)
            np.testing.assert_allclose(local_basis(degree, s, nu), fd, atol=1e-7)


@pytest.mark.parametrize("degree,slope", [(3, 4.0), (5, 6.0)])
def test_superconvergence_of_sin_interpolation(degree, slope):
    """Fig. 2a: ‖e‖₃ ~ h⁴ (cubic) and ‖e‖₅ ~ h⁶ (quintic) for q = sin t.

    Smooth interpolation error: cubic e = O(h⁴), ė = O(h³); quintic e = O(h⁶), ė = O(h⁵),
    ë = O(h⁴), so both weighted norms decay at 4 and 6; the fitted slope over N = 8…128 is
    within 0.05 of the asymptotic value."""
    T = 2 * np.pi
    Ns = np.array([8, 16, 32, 64, 128])
    exact = [np.sin, np.cos, lambda t: -np.sin(t)]
    errs = []
    for N in Ns:
        tn = np.linspace(0, T, N + 1)
        nodal = np.stack([exact[k](tn) for k in range(fields(degree))])[:, None, :]
        interp = HermiteInterpolant(degree, tn, nodal)
        e = lambda t, nu: interp(t, nu) - exact[nu](t)[None, :]
        errs.append(hfe_norm(e, tn, degree, T / N))
    fitted = np.polyfit(np.log(T / Ns), np.log(errs), 1)[0]
    assert abs(fitted - slope) < 0.05, fitted


def test_interpolant_shapes_and_vector_values():
    tn = np.linspace(0, 1, 5)
    nodal = np.random.default_rng(0).normal(size=(2, 3, 5))
    f = HermiteInterpolant(3, tn, nodal)
    out = f(np.linspace(0, 1, 11))
    assert out.shape == (3, 11)
    np.testing.assert_allclose(f(tn, 0), nodal[0], atol=1e-14)
    np.testing.assert_allclose(f(tn, 1), nodal[1], atol=1e-13)
    with pytest.raises(ValueError):
        HermiteInterpolant(4, tn, nodal)
