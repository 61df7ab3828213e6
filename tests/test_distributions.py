"""Distributions: chaos coefficients against scipy.stats moments, Monte Carlo and closed forms."""

import numpy as np
import pytest
from scipy import stats

import stochtp as st
from stochtp.distributions import distribution_from_spec, vector_chaos

LAWS = [
    (st.Normal(1.0, 0.5), stats.norm(1.0, 0.5)),
    (st.Uniform(0.6, 1.4), stats.uniform(0.6, 0.8)),
    (st.Beta(2.0, 5.0, low=-1.0, high=3.0), stats.beta(2.0, 5.0, loc=-1.0, scale=4.0)),
    (st.Gamma(3.0, scale=0.5, loc=1.0), stats.gamma(3.0, loc=1.0, scale=0.5)),
]


@pytest.mark.parametrize("dist,law", LAWS, ids=lambda v: type(v).__name__)
def test_degree_one_chaos_reproduces_the_law(dist, law):
    assert dist.degree == 1
    assert np.isclose(dist.mean, law.mean()) and np.isclose(dist.variance, law.var())
    # the chaos evaluated at germ samples has the law's distribution (KS test)
    x = dist.sample(20000, rng=1)
    assert stats.kstest(x, law.cdf).pvalue > 1e-3
    # the germ map inverts the chaos
    z = dist.family.sample(50, np.random.default_rng(2))
    np.testing.assert_allclose(dist.to_germ(dist.from_germ(z)), z, atol=1e-10)


def test_chaos_quadratic_hermite_noise_closed_form():
    w = st.Chaos("hermite", [0.05, 0.05, 0.05 * np.sqrt(2)])
    xi = np.random.default_rng(0).standard_normal(200_000)
    # orthonormal ψ2 = (ξ² - 1)/√2, so the chaos is 0.05(ξ + ξ²) exactly
    np.testing.assert_allclose(w.from_germ(xi), 0.05 * (xi + xi ** 2), atol=1e-12)
    assert np.isclose(w.mean, 0.05) and np.isclose(w.variance, 0.0025 * 3)


def test_multivariate_normal_covariance():
    cov = np.array([[1.0, 0.3], [0.3, 0.5]])
    vc = st.MultivariateNormal([0.0, 1.0], cov).chaos()
    np.testing.assert_allclose(vc.covariance, cov, atol=1e-14)


def test_vector_chaos_skips_deterministic_components():
    vc = vector_chaos([st.Deterministic(2.0), st.Normal(0, 1)], 2, "x0")
    assert len(vc.germs) == 1 and vc.germs[0].component == 1
    np.testing.assert_allclose(vc.mean, [2.0, 0.0])


@pytest.mark.parametrize("make,match", [
    (lambda: st.Normal(0, -1), "std"),
    (lambda: st.Uniform(1, 1), "low < high"),
    (lambda: st.Uniform(2, 1), "low < high"),
    (lambda: st.Beta(-1, 2), "shapes"),
    (lambda: st.Gamma(0), "shape"),
    (lambda: st.Gamma(1, scale=-1), "scale"),
    (lambda: st.Normal(float("nan"), 1), "finite"),
    (lambda: st.Chaos("hermit", [0, 1]), "family"),
    (lambda: st.Chaos("hermite", []), "coefficients"),
    (lambda: st.MultivariateNormal([0, 0], [[1, 2], [2, 1]]), "semidefinite"),
    (lambda: st.MultivariateNormal([0, 0], [[1, 0]]), "shape"),
    (lambda: distribution_from_spec({"dist": "normal", "mean": 0, "sd": 1}), "unknown key"),
    (lambda: distribution_from_spec({"dist": "normal", "mean": "a", "std": 1}), "number"),
    (lambda: distribution_from_spec({"dist": "lognormal"}), "dist"),
])
def test_bad_parameters_raise_problem_error(make, match):
    with pytest.raises(st.ProblemError, match=match):
        make()


def test_spec_round_trip():
    for dist, _ in LAWS:
        assert distribution_from_spec(dist.to_spec()) == dist
