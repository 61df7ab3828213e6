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


# --- a zero spread is a known value ---------------------------------------------------------------
def test_a_normal_with_zero_std_is_a_known_value():
    d = st.Normal(1.5, 0.0)
    assert d.family is None and d.coefficients.tolist() == [1.5] and d.degree == 0
    assert (d.mean, d.std, d.variance) == (1.5, 0.0, 0.0)
    assert np.all(d.sample(4, rng=0) == 1.5) and np.all(d.from_germ([-3.0, 2.0]) == 1.5)
    assert d == st.Normal(1.5, 0) and d.to_spec() == {"dist": "normal", "mean": 1.5, "std": 0.0}
    with pytest.raises(st.ProblemError, match="no density"):
        d.pdf(1.5)
    with pytest.raises(st.ProblemError, match="no scipy.stats law"):
        _ = d.law
    assert not vector_chaos([d], 1, "w").germs  # no germ: the basis of a problem does not grow


ZERO_SPREAD_METHODS = ("conic", "moment", "pce", "structured", "auto")


def _two_state(zero: bool, chance: bool):
    """A two-state problem with one component of X0 and one of W known; ``zero``: written as
    ``Normal(mean, 0)``, else as ``Deterministic(mean)``."""
    known = (lambda m: st.Normal(m, 0.0)) if zero else st.Deterministic
    rows = [st.Chance(state="x2", lower=-0.45, prob=0.8)] if chance else []
    return st.StochasticLQ([[1.1, 0.2], [0.0, 0.9]], [[1.0], [0.5]], x0=[known(1.0), st.Uniform(0.2, 0.6)],
                           w=[known(0.05), st.Normal(0.0, 0.1)], Q=np.eye(2), R=1.0, chance=rows,
                           state_names=["x1", "x2"], input_names=["u"])


@pytest.mark.parametrize("method", ZERO_SPREAD_METHODS)
def test_a_zero_std_solves_as_the_deterministic_value_with_chance_constraints(method):
    N = 10
    a, b = st.solve(_two_state(True, True), N, method=method), st.solve(_two_state(False, True), N, method=method)
    assert a.lifting.L == b.lifting.L == 1 + 1 + N  # the mean, X0's uniform germ, one germ per noise step
    assert a.cost == pytest.approx(b.cost, rel=1e-9)
    np.testing.assert_allclose(a.state_mean, b.state_mean, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(a.state_variance, b.state_variance, rtol=1e-8, atol=1e-10)
    assert a.stats["check"]["dynamics_residual"] < 1e-9


def test_the_constraint_binds_in_the_zero_spread_problem():
    # the agreement above is about a constrained optimum, not the unconstrained one
    free = st.solve(_two_state(True, False), 10)
    held = st.solve(_two_state(True, True), 10, method="conic")
    assert held.cost > free.cost * (1 + 1e-6)


@pytest.mark.parametrize("method", ("riccati", "conic", "moment", "pce", "auto"))
def test_a_zero_std_without_chance_constraints_matches_the_independent_recursion(method):
    from conftest import affine_riccati

    N, p = 10, _two_state(True, False)
    sol = st.solve(p, N, method=method)
    # X0 = (1, U[0.2, 0.6]), W = (0.05, N(0, 0.1²)): the recursion sees only the moments
    cost, xm, _, xv, _ = affine_riccati(p.A, p.B, p.E, p.Q, p.R, p.S, p.q, p.r, p.Qf, p.qf, N,
                                        np.array([1.0, 0.4]), np.diag([0.0, 0.4 ** 2 / 12]),
                                        np.array([0.05, 0.0]), np.diag([0.0, 0.01]))
    assert sol.cost == pytest.approx(cost, rel=1e-8)
    np.testing.assert_allclose(sol.state_mean, xm, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(sol.state_variance, xv, rtol=1e-7, atol=1e-9)
    assert sol.stats["check"]["dynamics_residual"] < 1e-9


@pytest.mark.parametrize("method", ("riccati", "conic", "moment"))
def test_a_multivariate_normal_with_a_zero_variance_direction(method):
    from conftest import affine_riccati

    N = 10
    v = np.array([0.3, -0.4])  # X0 ~ mean + v ζ: rank one
    x0 = st.MultivariateNormal([1.0, 0.5], np.outer(v, v))
    w = st.MultivariateNormal([0.0, 0.0], [[0.01, 0.0], [0.0, 0.0]])  # no noise on the second state
    p = st.StochasticLQ([[1.1, 0.2], [0.0, 0.9]], [[1.0], [0.5]], x0=x0, w=w, Q=np.eye(2), R=1.0)
    assert len(p.x0.germs) == 1 and len(p.noise(0).germs) == 1
    sol = st.solve(p, N, method=method)
    cost, xm, _, xv, _ = affine_riccati(p.A, p.B, p.E, p.Q, p.R, p.S, p.q, p.r, p.Qf, p.qf, N,
                                        np.array([1.0, 0.5]), np.outer(v, v), np.zeros(2),
                                        np.diag([0.01, 0.0]))
    assert sol.cost == pytest.approx(cost, rel=1e-8)
    np.testing.assert_allclose(sol.state_variance, xv, rtol=1e-7, atol=1e-9)
    # the same laws as independent scalars where the covariance is diagonal
    q = p.replace(x0=[st.Normal(1.0, 0.3), st.Deterministic(0.5)], w=[st.Normal(0.0, 0.1), st.Normal(0.0, 0.0)])
    r = p.replace(x0=st.MultivariateNormal([1.0, 0.5], [[0.09, 0.0], [0.0, 0.0]]))
    assert st.solve(q, N, method=method).cost == pytest.approx(st.solve(r, N, method=method).cost, rel=1e-9)
