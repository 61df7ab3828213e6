"""Exact densities of scalar chaos against closed forms computed here, numerical convolution
(scipy.integrate), and KS tests on 10⁵ draws made directly from scipy.stats laws."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from scipy import integrate, stats

import stochtp as st
from stochtp.basis import family
from stochtp.density import DensityApproximationWarning, ScalarChaos

H, L = family("hermite"), family("legendre")
G2 = family("laguerre", alpha=1.0)  # Gamma(2, 1) germ
J = family("jacobi", alpha=1.0, beta=2.0)  # (1+ζ)/2 ~ Beta(3, 2)


def uniform_plus_normal_pdf(x, m, h, s):
    """Density of m + U[-h, h] + N(0, s²): (Φ((x-m+h)/s) - Φ((x-m-h)/s)) / 2h."""
    return (stats.norm.cdf((x - m + h) / s) - stats.norm.cdf((x - m - h) / s)) / (2 * h)


def test_uniform_plus_normal_matches_the_closed_form_both_ways():
    m, h, s = 0.3, 0.8, 0.25
    y = ScalarChaos(m, (L, H), ([h / np.sqrt(3)], [s]))
    x = np.linspace(-2, 2.5, 901)
    ref = uniform_plus_normal_pdf(x, m, h, s)
    peak = ref.max()
    assert y.method == "uniform+normal"
    assert np.abs(y.pdf(x) - ref).max() < 1e-6 * peak
    assert np.abs(y.pdf(x, method="inversion") - ref).max() < 1e-6 * peak
    ref_cdf = np.array([integrate.quad(uniform_plus_normal_pdf, -10, v, args=(m, h, s))[0] for v in x[::30]])
    np.testing.assert_allclose(y.cdf(x[::30]), ref_cdf, atol=1e-9)
    np.testing.assert_allclose(y.cdf(x[::30], method="inversion"), ref_cdf, atol=1e-7)
    assert y.probability(-1, 1) == pytest.approx(ref_cdf[0] * 0 + integrate.quad(
        uniform_plus_normal_pdf, -1, 1, args=(m, h, s))[0], abs=1e-9)


def test_sum_of_two_uniforms_is_the_trapezoid():
    h1, h2 = 0.5, 0.2
    y = ScalarChaos(0.0, (L, L), ([h1 / np.sqrt(3)], [-h2 / np.sqrt(3)]))
    assert y.method == "uniform-sum"
    x = np.linspace(-1, 1, 801)
    # convolution of U[-h1,h1] and U[-h2,h2]: flat 1/(2h1) on |x| ≤ h1-h2, linear to 0 at h1+h2
    ref = np.clip((h1 + h2 - np.abs(x)) / (4 * h1 * h2), 0, 1 / (2 * h1))
    np.testing.assert_allclose(y.pdf(x), ref, atol=1e-12)
    assert y.cdf(0.0) == pytest.approx(0.5, abs=1e-13)
    assert y.probability(-0.3, 0.3) == pytest.approx(0.6, abs=1e-12)  # inside the flat part


def test_gamma_plus_normal_matches_numerical_convolution():
    y = ScalarChaos(0.0, (G2, H), ([1.0], [0.3]))  # (Z - 2)/√2 + N(0, 0.09), Z ~ Gamma(2)
    assert y.method == "inversion" and y.exact

    def ref(v):
        f = lambda z: stats.gamma.pdf(z, 2) * stats.norm.pdf(v - (z - 2) / np.sqrt(2), 0, 0.3)  # noqa: E731
        return integrate.quad(f, 0, 80, points=[2.0], limit=400)[0]

    x = np.array([-1.6, -1.2, -0.8, -0.3, 0.0, 0.7, 2.0, 5.0])
    vals = np.array([ref(v) for v in x])
    assert np.abs(y.pdf(x) - vals).max() < 1e-6 * vals.max()
    grid = np.linspace(-3, 35, 20001)
    assert np.trapezoid(y.pdf(grid), grid) == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("case", ["gamma+normal", "beta+uniform", "uniform series", "beta"])
def test_densities_integrate_to_one_and_match_1e5_draws(case):
    rng = np.random.default_rng(11)
    n = 100_000
    if case == "gamma+normal":
        y = ScalarChaos(0.5, (G2, H), ([1.0], [0.3]))
        draws = 0.5 + (rng.gamma(2.0, size=n) - 2) / np.sqrt(2) + rng.normal(0, 0.3, n)
    elif case == "beta+uniform":
        y = ScalarChaos(0.0, (J, L), ([1.0], [0.5]))
        b = stats.beta(3, 2, loc=-1, scale=2)
        draws = (b.rvs(n, random_state=rng) - b.mean()) / b.std() + rng.uniform(-0.5 * 3 ** 0.5, 0.5 * 3 ** 0.5, n)
    elif case == "uniform series":  # the stationary xA of the CSTR: Σ 0.76^i U[-0.1, 0.1]
        y = ScalarChaos(0.0, (L,) * 60, tuple([0.1 * 0.76 ** i / np.sqrt(3)] for i in range(60)))
        draws = rng.uniform(-0.1, 0.1, (n, 60)) @ (0.76 ** np.arange(60))
    else:
        y = ScalarChaos(1.0, (J,), ([-0.4],))
        b = stats.beta(3, 2, loc=-1, scale=2)
        draws = 1.0 - 0.4 * (b.rvs(n, random_state=rng) - b.mean()) / b.std()
    lo, hi = draws.min() - 2, draws.max() + 15  # the gamma's tail is long
    grid = np.linspace(lo, hi, 80001)
    assert np.trapezoid(y.pdf(grid), grid) == pytest.approx(1.0, abs=1e-6)
    assert stats.kstest(draws, y.cdf).pvalue > 1e-3
    # a histogram of the draws agrees with the density within 5 standard errors per bin
    counts, edges = np.histogram(draws, bins=40)
    probs = np.diff(y.cdf(edges))
    assert np.all(np.abs(counts - n * probs) < 5 * np.sqrt(n * probs * (1 - probs)) + 5)


def test_all_gaussian_is_normal_and_single_germ_is_its_law():
    y = ScalarChaos(1.0, (H, H), ([0.3], [0.4]))
    assert y.method == "normal"
    x = np.linspace(-1, 3, 9)
    np.testing.assert_allclose(y.pdf(x), stats.norm.pdf(x, 1.0, 0.5), rtol=1e-13)
    np.testing.assert_allclose(y.pdf(x, method="inversion"), stats.norm.pdf(x, 1.0, 0.5), atol=1e-9)
    u = st.Uniform(0.6, 1.4)
    z = ScalarChaos(u.mean, (u.family,), (u.coefficients[1:],))
    assert z.method == "germ"
    np.testing.assert_allclose(z.pdf(x), stats.uniform(0.6, 0.8).pdf(x), atol=1e-13)
    g = st.Gamma(3.0, scale=0.5, loc=1.0)
    np.testing.assert_allclose(ScalarChaos(g.mean, (g.family,), (g.coefficients[1:],)).cdf(x),
                               stats.gamma(3.0, loc=1.0, scale=0.5).cdf(x), atol=1e-13)


def test_degree_two_chaos_one_germ_is_exact_by_change_of_variables():
    w = st.Chaos("hermite", [0.05, 0.05, 0.05 * 2 ** 0.5])  # 0.05 (ξ + ξ²)
    y = np.linspace(-0.2, 1.0, 301)
    disc = 1 + 4 * y / 0.05
    ref = np.zeros_like(y)
    ok = disc > 0
    for sign in (1, -1):
        xi = (-1 + sign * np.sqrt(disc[ok])) / 2
        ref[ok] += stats.norm.pdf(xi) / np.abs(0.05 * (1 + 2 * xi))
    np.testing.assert_allclose(w.pdf(y), ref, rtol=1e-9)
    chaos = ScalarChaos(w.mean, (w.family,), (w.coefficients[1:],))
    assert chaos.method == "roots" and chaos.exact
    draws = 0.05 * (lambda xi: xi + xi ** 2)(np.random.default_rng(2).normal(size=100_000))
    assert stats.kstest(draws, chaos.cdf).pvalue > 1e-3


def test_several_degree_two_germs_fall_back_to_kde_and_say_so():
    y = ScalarChaos(0.0, (H, H), ([0.3, 0.2], [0.1, 0.4]))
    assert y.method == "kde" and not y.exact
    with pytest.warns(DensityApproximationWarning, match="kernel density"):
        vals = y.pdf(np.linspace(-3, 6, 3001))
    assert np.trapezoid(vals, np.linspace(-3, 6, 3001)) == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(st.ProblemError, match="degree-one"):
        y.pdf(0.0, method="inversion")


def test_solution_densities_match_samples_and_integrate_to_one(scalar_noise, cstr):
    sol = st.solve(scalar_noise, 24)
    x = np.linspace(-4, 4, 8001)
    for k in (0, 1, 12, 24):
        assert np.trapezoid(sol.pdf("x", k, x), x) == pytest.approx(1.0, abs=1e-6)
    X, U = sol.sample_arrays(100_000, seed=4)
    assert stats.kstest(X[:, 12, 0], lambda v: sol.cdf("x", 12, v)).pvalue > 1e-3
    assert stats.kstest(U[:, 5, 0], lambda v: sol.cdf("u", 5, v)).pvalue > 1e-3
    # k = 0 is the uniform initial state itself
    np.testing.assert_allclose(sol.pdf("x", 0, x), stats.uniform(0.6, 0.8).pdf(x), atol=1e-12)
    c = st.solve(cstr, 40)
    X, _ = c.sample_arrays(100_000, seed=5)
    for k in (2, 20):
        assert c.chaos("xB", k).method == "inversion"
        assert stats.kstest(X[:, k, 1], lambda v, k=k: c.cdf("xB", k, v)).pvalue > 1e-3


def test_constraint_report_exact_probability_is_above_prob_and_matches_monte_carlo(scalar_noise):
    sol = st.solve(scalar_noise, 24)
    rep = sol.constraint_report(n_samples=20_000, seed=7, confidence=0.999)
    # the two sides of P[-2 ≤ x(k) ≤ 2] at each k = 0..24
    assert list(rep["k"]) == [k for k in range(25) for _ in range(2)]
    assert list(rep["side"]) == ["lower", "upper"] * 25 and list(rep["bound"]) == [-2.0, 2.0] * 25
    assert list(rep.columns[:10]) == ["constraint", "label", "k", "side", "bound", "mean", "std", "tightening",
                                      "margin", "prob"]
    # the margin of each side from the moments: 2 - (mean + 3 std) and (mean - 3 std) + 2
    lam = 3.0  # the two-sided tightening sqrt((1 + p) / (1 - p)) at p = 0.8
    expect = np.where(rep["side"] == "upper", 2 - rep["mean"] - lam * rep["std"], rep["mean"] - lam * rep["std"] + 2)
    np.testing.assert_allclose(rep["margin"], expect, atol=1e-12)
    assert (rep["margin"] >= -1e-7).all()
    # Cantelli's tightening is distribution-free: the real probability is at least prob
    assert (rep["exact"] >= rep["prob"]).all()
    # the constraint binds at k = N (Var x(N) = 4/9 at the edge): mean + 3·std = 2
    assert rep.iloc[-1]["std"] == pytest.approx(2 / 3, rel=1e-6)
    assert rep.iloc[-1]["exact"] == pytest.approx(2 * stats.norm.cdf(3.0) - 1, abs=1e-6)
    inside = (rep["exact"] >= rep["ci_low"]) & (rep["exact"] <= rep["ci_high"])
    assert inside.sum() >= len(rep) - 2  # one step's two rows
    assert ((rep["ci_low"] <= rep["mc"]) & (rep["mc"] <= rep["ci_high"])).all()


def test_bad_density_inputs(scalar_noise):
    sol = st.solve(scalar_noise, 6)
    with pytest.raises(st.ProblemError, match="variable"):
        sol.pdf("y", 0, 0.0)
    with pytest.raises(st.ProblemError, match="k: expected"):
        sol.pdf("x", 7, 0.0)
    with pytest.raises(st.ProblemError, match="k: expected"):
        sol.cdf("u", 6, 0.0)  # inputs stop at N - 1
    with pytest.raises(st.ProblemError, match="k: expected"):
        sol.probability("x", -1, 0, 1)
    with pytest.raises(st.ProblemError, match="lower"):
        sol.probability("x", 2, 1.0, 0.0)
    with pytest.raises(st.ProblemError, match="confidence"):
        sol.constraint_report(confidence=1.5)
    with pytest.raises(st.ProblemError, match="n:"):
        sol.constraint_report(n_samples=0)
    with pytest.raises(st.ProblemError, match="one coefficient vector per germ"):
        ScalarChaos(0.0, (H, L), ([1.0],))
    with pytest.raises(st.ProblemError, match="no density"):
        ScalarChaos(1.0).pdf(0.0)
    assert ScalarChaos(1.0).probability(0.0, 2.0) == 1.0
    with pytest.raises(st.ProblemError, match="method"):
        ScalarChaos(0.0, (H,), ([1.0],)).pdf(0.0, method="fft")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ScalarChaos(0.0, (L, H), ([1.0], [0.1])).pdf(0.0)  # exact paths never warn


@settings(max_examples=25, deadline=None)
@given(m=hs.floats(-5, 5), h=hs.floats(0.05, 3.0), s=hs.floats(0.02, 2.0), sign=hs.sampled_from([1.0, -1.0]))
def test_inversion_matches_the_uniform_normal_closed_form_for_any_scales(m, h, s, sign):
    y = ScalarChaos(m, (H, L), ([s], [sign * h / np.sqrt(3)]))
    x = m + np.linspace(-(h + 5 * s), h + 5 * s, 201)
    ref = uniform_plus_normal_pdf(x, m, h, s)
    assert np.abs(y.pdf(x, method="inversion") - ref).max() < 1e-6 * ref.max()
    F = y.cdf(x, method="inversion")
    assert np.all(np.diff(F) >= -1e-9) and F[0] < 1e-5 and F[-1] > 1 - 1e-5
