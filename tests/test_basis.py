"""Orthonormal families against independent numerical integration (scipy.integrate)."""

import numpy as np
import pytest
from scipy import integrate

from stochtp.basis import family

FAMILIES = [family("hermite"), family("legendre"), family("laguerre", alpha=1.5),
            family("jacobi", alpha=0.5, beta=2.0), family("jacobi", alpha=-0.5, beta=-0.5)]


@pytest.mark.parametrize("fam", FAMILIES, ids=lambda f: f"{f.name}-{f.alpha}-{f.beta}")
def test_orthonormal_under_germ_law(fam):
    lo, hi = fam.support
    deg = 4
    gram = np.empty((deg + 1, deg + 1))
    for i in range(deg + 1):
        for j in range(deg + 1):
            f = lambda z, i=i, j=j: fam.evaluate(deg, z)[i] * fam.evaluate(deg, z)[j] * fam.germ.pdf(z)  # noqa: E731
            gram[i, j] = integrate.quad(f, lo, hi, limit=200)[0]
    np.testing.assert_allclose(gram, np.eye(deg + 1), atol=1e-7)


@pytest.mark.parametrize("fam", FAMILIES, ids=lambda f: f.name)
def test_quadrature_integrates_polynomials(fam):
    x, w = fam.quadrature(6)
    assert np.isclose(w.sum(), 1.0)
    # E[ψ_3 ψ_5] = 0 and E[ψ_5²] = 1 need exactness up to degree 10 (6 nodes give 11)
    vals = fam.evaluate(5, x)
    assert abs(np.sum(w * vals[:, 3] * vals[:, 5])) < 1e-10
    assert np.isclose(np.sum(w * vals[:, 5] ** 2), 1.0)


def test_positive_leading_coefficient():
    for fam in FAMILIES:
        z = np.array([1e3]) if fam.support[1] > 1e3 else np.array([fam.support[1] - 1e-9])
        psi = fam.evaluate(3, z)[0]
        assert np.all(psi[1:] > 0), fam


def test_monic_norms_match_polychaos_convention():
    # PolyChaos: φ1 = ξ - 0.5 with ξ ~ U[0, 1] has ⟨φ1, φ1⟩ = 1/12; monic Hermite He_n has n!
    assert np.isclose(family("legendre").monic_norm(1), 1 / 12)
    assert np.isclose(family("legendre").monic_norm(2), 1 / 180)  # (ξ² - ξ + 1/6) on U[0,1]
    np.testing.assert_allclose(family("hermite").monic_norm([1, 2, 3]), [1, 2, 6])
    # monic Laguerre (α = 0): L1 = x - 1 under Exp(1) has variance 1, L2 = x² - 4x + 2 has 4
    np.testing.assert_allclose(family("laguerre").monic_norm([1, 2]), [1, 4])


def test_bad_family():
    with pytest.raises(ValueError, match="family"):
        family("chebyshev")
    with pytest.raises(ValueError, match="alpha"):
        family("laguerre", alpha=-2)
