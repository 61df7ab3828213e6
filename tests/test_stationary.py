"""The optimal stationary pair against independent references: DARE/Lyapunov, the KKT system of
the steady-state QP, the closed form of Example 1 with a binding constraint, long finite horizons
and a Monte Carlo simulation of the real closed loop."""


import numpy as np
import pytest
from conftest import closed_loop_covariance, lqr
from scipy import stats

import stochtp as st

CSTR_A = np.array([[0.76, 0.0], [0.12, 0.88]])
CSTR_B = np.array([[0.005], [-0.005]])
W_UNIFORM = np.eye(2) * 0.2 ** 2 / 12  # covariance of two independent U[-0.1, 0.1]


def cstr_steady_state():
    """min q'x + r'u + u'Ru s.t. x = Ax + Bu, by its KKT system."""
    q, r, R = np.array([1.0, 24.0]), np.array([-0.5]), np.array([[0.1]])
    G = np.hstack([np.eye(2) - CSTR_A, -CSTR_B])
    KKT = np.zeros((5, 5))
    KKT[2, 2] = 2 * R[0, 0]
    KKT[:3, 3:] = G.T
    KKT[3:, :3] = G
    z = np.linalg.solve(KKT, np.concatenate([-q, -r, np.zeros(2)]))
    xs, us = z[:2], z[2:3]
    return xs, us, float(q @ xs + r @ us + us @ R @ us)


def horizon(p, N):
    """A finite-horizon reference for problems with chance constraints: the conic path."""
    return st.solve(p, N, method="conic")


def binding_example(bound=1.6):
    """Example 1 with tighter bounds (and an initial state inside them)."""
    return st.examples.scalar_noise(-bound, bound).replace(x0=[st.Uniform(0.6, 1.0)])


def binding_closed_form(bound, lam=3.0, sw2=0.25):
    """x+ = (2-K)x + w: Var = σ²/(1-(2-K)²) must be ≤ (b/λ)²; the cost K²·Var falls with K
    towards K = 1.5, so the optimum sits on the constraint."""
    vmax = (bound / lam) ** 2
    K = 2.0 - np.sqrt(1.0 - sw2 / vmax)
    return K, vmax, K ** 2 * vmax


def test_example1_is_the_dare_lyapunov_pair(scalar_noise):
    K, _ = lqr(np.array([[2.0]]), np.array([[1.0]]), np.zeros((1, 1)), np.eye(1))
    Sx = closed_loop_covariance(np.array([[2.0]]), np.array([[1.0]]), K, np.array([[0.25]]))
    s = st.stationary(scalar_noise)
    assert s.method == "riccati" and s.active == []
    np.testing.assert_allclose(s.gain, K, rtol=1e-12)
    np.testing.assert_allclose(s.gain, [[1.5]], rtol=1e-12)
    np.testing.assert_allclose(s.state_covariance, Sx, rtol=1e-12)
    np.testing.assert_allclose(s.covariance, [[1 / 3, -0.5], [-0.5, 0.75]], rtol=1e-12)
    np.testing.assert_allclose(s.mean, [0.0, 0.0], atol=1e-14)
    assert s.stage_cost == pytest.approx(0.75, rel=1e-12)
    m = s.moments.set_index("variable")
    assert list(s.moments.columns) == ["variable", "mean", "variance"]
    assert m.loc["x", "variance"] == pytest.approx(1 / 3) and m.loc["u", "variance"] == pytest.approx(0.75)
    # the constraint is inactive: 3·sqrt(1/3) < 2
    assert not s.constraints["active"].any()
    np.testing.assert_allclose(s.constraints["margin"], 2 - 3 * np.sqrt(1 / 3), rtol=1e-12)
    # Gaussian noise: the stationary density is N(0, 1/3)
    x = np.linspace(-2, 2, 41)
    np.testing.assert_allclose(s.pdf("x", x), stats.norm.pdf(x, 0, np.sqrt(1 / 3)), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(s.cdf("u", x), stats.norm.cdf(x, 0, np.sqrt(0.75)), atol=1e-12)
    assert s.probability("x", -2, 2) == pytest.approx(stats.norm.cdf(2 * np.sqrt(3)) * 2 - 1, abs=1e-12)


def test_example1_samples_follow_the_infinite_pce(scalar_noise):
    s = st.stationary(scalar_noise)
    # remainder 0.5^(2T)·(1/3) ≤ 1e-12·(1/3)
    assert 0.25 ** s.truncation <= 1e-12 < 0.25 ** (s.truncation - 1)
    n = 100_000
    frame = s.sample(n, seed=1)
    assert list(frame.columns) == ["sample", "variable", "value"]
    x = frame.query("variable == 'x'")["value"].to_numpy()
    u = frame.query("variable == 'u'")["value"].to_numpy()
    np.testing.assert_allclose(u, -1.5 * x, rtol=1e-12)
    assert abs(x.mean()) < 4 * np.sqrt(1 / 3 / n)
    # variance within 4 standard errors (Var of the sample variance of a normal: 2σ⁴/n)
    assert abs(x.var() - 1 / 3) < 4 * np.sqrt(2 / n) / 3
    assert stats.kstest(x, stats.norm(0, np.sqrt(1 / 3)).cdf).pvalue > 1e-3
    same = s.sample(10, seed=5)["value"].to_numpy()
    np.testing.assert_array_equal(same, s.sample(10, seed=5)["value"].to_numpy())


def test_cstr_is_the_steady_state_and_open_loop_lyapunov(cstr):
    xs, us, mean_cost = cstr_steady_state()
    P = closed_loop_covariance(CSTR_A, CSTR_B, np.zeros((1, 2)), W_UNIFORM)
    s = st.stationary(cstr)
    np.testing.assert_allclose(s.state_mean, xs, rtol=1e-10)
    np.testing.assert_allclose(s.input_mean, us, rtol=1e-10)
    np.testing.assert_allclose(s.gain, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.state_covariance, P, rtol=1e-10)
    assert s.covariance[2, 2] == pytest.approx(0.0, abs=1e-14)
    assert s.stage_cost == pytest.approx(mean_cost, rel=1e-10)


def test_cstr_density_matches_a_simulation_of_the_real_system(cstr):
    """The stationary law of xA (a series of uniforms, inverted from its characteristic
    function) against 2·10⁴ independent chains of x+ = A x + B ū + w run for 150 steps."""
    s = st.stationary(cstr)
    rng = np.random.default_rng(3)
    x = np.tile(s.state_mean, (20_000, 1))
    for _ in range(150):  # 0.88^150 ≈ 5e-9
        x = x @ CSTR_A.T + (CSTR_B @ s.input_mean) + rng.uniform(-0.1, 0.1, size=x.shape)
    chaos = s.chaos("xA")
    assert chaos.method == "inversion" and chaos.exact
    assert stats.kstest(x[:, 0], lambda v: s.cdf("xA", v)).pvalue > 1e-3
    assert stats.kstest(x[:, 1], lambda v: s.cdf("xB", v)).pvalue > 1e-3
    grid = np.linspace(s.state_mean[0] - 0.6, s.state_mean[0] + 0.6, 4001)
    assert np.trapezoid(s.pdf("xA", grid), grid) == pytest.approx(1.0, abs=1e-8)


def test_example3_uses_the_lqr_of_the_variance_penalty(cstr_variance):
    gamma = 1e4
    K, _ = lqr(CSTR_A, CSTR_B, np.diag([gamma, 0.0]), np.array([[0.1]]))
    Sigma = closed_loop_covariance(CSTR_A, CSTR_B, K, W_UNIFORM)
    xs, us, mean_cost = cstr_steady_state()
    s = st.stationary(cstr_variance)
    np.testing.assert_allclose(s.gain, K, rtol=1e-8)
    np.testing.assert_allclose(s.state_covariance, Sigma, rtol=1e-8)
    np.testing.assert_allclose(s.state_mean, xs, rtol=1e-10)
    fluct = gamma * Sigma[0, 0] + 0.1 * (K @ Sigma @ K.T)[0, 0]
    assert s.stage_cost == pytest.approx(mean_cost + fluct, rel=1e-9)


def test_binding_chance_constraint_closed_form_and_long_horizons():
    K, vmax, cost = binding_closed_form(1.6)
    p = binding_example(1.6)
    s = st.stationary(p)
    assert s.method == "conic"
    assert {(a.index, a.side) for a in s.active} == {(0, "lower"), (0, "upper")}
    assert s.gain[0, 0] == pytest.approx(K, rel=1e-6)
    assert s.state_covariance[0, 0] == pytest.approx(vmax, rel=1e-7)
    assert s.stage_cost == pytest.approx(cost, rel=1e-6)
    assert s.stage_cost > 0.75  # dearer than the unconstrained pair
    for N in (40, 60):
        sol = horizon(p, N)
        k = N // 2
        C = sol.covariance(k)
        assert C[0, 0] == pytest.approx(s.covariance[0, 0], rel=1e-6)
        assert C[1, 1] == pytest.approx(s.covariance[1, 1], rel=1e-6)
        assert -C[0, 1] / C[0, 0] == pytest.approx(s.gain[0, 0], rel=1e-6)
        assert sol.stage_costs[k] == pytest.approx(s.stage_cost, rel=1e-6)


def test_degenerate_binding_constraint_forces_deadbeat():
    """Bounds ±1.5: λ·std of one step of noise fills the band, only K = 2 (Var x = 0.25) fits."""
    p = binding_example(1.5)
    s = st.stationary(p)
    assert s.gain[0, 0] == pytest.approx(2.0, abs=1e-3)
    assert s.state_covariance[0, 0] == pytest.approx(0.25, rel=1e-6)
    assert len(s.active) == 2
    sol = horizon(p, 40)
    C = sol.covariance(20)
    assert C[0, 0] == pytest.approx(0.25, rel=1e-6)
    assert -C[0, 1] / C[0, 0] == pytest.approx(s.gain[0, 0], abs=1e-3)


def test_stationary_is_the_limit_of_finite_horizon_middles(cstr):
    s = st.stationary(cstr)
    dist = []
    for N in (20, 40, 80, 160):
        sol = st.solve(cstr, N)
        k = N // 2
        dist.append(np.abs(sol.state_mean[k] - s.state_mean).max()
                    + np.abs(sol.covariance(k)[:2, :2] - s.state_covariance).max())
    # the slow mode 0.88 sets the rate: the middle of N lies 0.88^(N/2) from the turnpike
    for a, b, dN in zip(dist, dist[1:], (20, 40, 80), strict=False):
        assert a / b > 0.5 * 0.88 ** (-dN / 2)
    assert dist[-1] < 1e-4


def test_infeasible_stationary_problems():
    with pytest.raises(st.InfeasibleError, match="noise of one step"):
        st.stationary(st.examples.scalar_noise(-1.4, 1.4))
    # contradictory one-sided constraints on the mean: Clarabel's certificate proves infeasibility
    p = st.StochasticLQ(2.0, 1.0, x0=[st.Normal(0, 0.1)], w=[st.Normal(0, 0.5)], R=1.0,
                        chance=[st.Chance(state=0, lower=1.0, prob=0.8), st.Chance(state=0, upper=-1.0, prob=0.8)])
    with pytest.raises(st.InfeasibleError, match=r"P\[1 ≤ x1\] ≥ 0.8, P\[x1 ≤ -1\] ≥ 0.8") as info:
        st.stationary(p)
    assert info.value.status == "PrimalInfeasible"


def test_unbounded_stationary_problem():
    # x+ = x + u + w: every x̄ is a steady state with ū = 0, and the linear cost q·x̄ has no floor
    # (the variance penalty makes the fluctuation part well posed)
    p = st.StochasticLQ(1.0, 1.0, x0=[st.Normal(0, 1)], w=[st.Normal(0, 1)], R=1.0, q=[1.0],
                        variance=[st.Variance(state=0, weight=1.0)])
    with pytest.raises(st.UnboundedError, match="unbounded"):
        st.stationary(p)


def test_unstabilisable_and_undetectable_pairs():
    p = st.StochasticLQ([[2.0, 0.0], [0.0, 0.5]], [[0.0], [1.0]], x0=[0.0, 0.0],
                        w=[st.Normal(0, 1), st.Normal(0, 1)], R=1.0)
    with pytest.raises(st.ProblemError, match=r"not stabilisable.*λ = 2"):
        st.stationary(p)
    # integrator with no state cost: K → 0 lowers the cost, but K = 0 has no stationary law
    p = st.StochasticLQ(1.0, 1.0, x0=[0.0], w=[st.Normal(0, 1)], R=1.0)
    with pytest.raises(st.ProblemError, match="not detectable"):
        st.stationary(p)


def test_bad_inputs(scalar_noise):
    with pytest.raises(st.ProblemError, match="problem"):
        st.stationary("scalar_noise")
    periodic = scalar_noise.replace(w=lambda k: [st.Normal(0.0, 0.5 + 0.1 * (k % 2))])
    with pytest.raises(st.ProblemError, match="i.i.d"):
        st.stationary(periodic)
    s = st.stationary(scalar_noise)
    with pytest.raises(st.ProblemError, match="variable"):
        s.pdf("y", 0.0)
    with pytest.raises(st.ProblemError, match="variable"):
        s.cdf(0, 0.0)
    with pytest.raises(st.ProblemError, match="n:"):
        s.sample(0)


def test_the_cone_program_is_silent_and_reports_clarabel_failures(capfd):
    p = binding_example(1.6)
    s = st.stationary(p)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert s.stats.solver_status == "Solved" and s.stats.polish["converged"]
    with pytest.raises(st.SolveError) as info:
        st.stationary(p, settings={"stationary": {"clarabel": {"max_iter": 1}}})
    assert info.value.status == "MaxIterations" and info.value.iterations == 1
    with pytest.raises(st.ProblemError, match=r"Settings.stationary\['clarabel'\].*'bogus_option'"):
        st.stationary(p, settings={"stationary": {"clarabel": {"bogus_option": 1}}})
    with pytest.raises(st.ProblemError, match=r"Settings.stationary\['clarabel'\].*max_iter"):
        st.stationary(p, settings={"stationary": {"clarabel": {"max_iter": "many"}}})
    with pytest.raises(st.ProblemError, match=r"Settings.stationary\['clarabel'\]: expected a dict"):
        st.stationary(p, settings={"stationary": {"clarabel": ["max_iter", 1]}})
    # the settings reach Clarabel: its own log when asked for
    st.stationary(p, settings={"stationary": {"clarabel": {"verbose": True}}})
    assert "Clarabel" in capfd.readouterr().out


def test_finite_horizon_densities_approach_the_stationary_density(scalar_noise, cstr):
    """The turnpike in the distributions: the exact density in the middle of long horizons
    against the stationary one (Example 1: Gaussian; the CSTR: series of uniforms)."""
    s = st.stationary(scalar_noise)
    x = np.linspace(-2.5, 2.5, 501)
    ref = s.pdf("x", x)
    assert np.abs(st.solve(scalar_noise, 50).pdf("x", 25, x) - ref).max() < 1e-6 * ref.max()
    sc = st.stationary(cstr)
    grid = sc.state_mean[1] + np.linspace(-0.5, 0.5, 1001)
    ref = sc.pdf("xB", grid)
    gaps = [np.abs(st.solve(cstr, N).pdf("xB", N // 2, grid) - ref).max() / ref.max() for N in (40, 80, 160)]
    assert gaps[0] > 5 * gaps[1] > 25 * gaps[2] and gaps[2] < 1e-3


def test_cross_term_and_input_variance_penalty_against_riccati_iteration():
    """S ≠ 0 and a penalty on V[x1 - 0.5 u]: the DARE with cross term against the backward
    Riccati recursion iterated to convergence, and against the middle of a long horizon."""
    A = np.array([[1.1, 0.3], [0.0, 0.7]])
    B = np.array([[0.0], [1.0]])
    Q, R, S = np.diag([1.0, 0.5]), np.array([[0.4]]), np.array([[0.1], [0.2]])
    c, d, wgt = np.array([1.0, 0.0]), np.array([-0.5]), 2.0
    p = st.StochasticLQ(A, B, x0=[st.Normal(1.0, 0.1), st.Normal(0.0, 0.1)],
                        w=[st.Normal(0, 0.2), st.Uniform(-0.3, 0.3)], Q=Q, R=R, S=S, q=[0.3, -0.1], variance=[st.Variance(c=c, d=d, weight=wgt)])
    Qt, Rt, St_ = Q + wgt * np.outer(c, c), R + wgt * np.outer(d, d), S + wgt * np.outer(c, d)
    P = np.zeros((2, 2))
    for _ in range(2000):
        P = Qt + A.T @ P @ A - (A.T @ P @ B + St_) @ np.linalg.solve(Rt + B.T @ P @ B, B.T @ P @ A + St_.T)
    K = np.linalg.solve(Rt + B.T @ P @ B, B.T @ P @ A + St_.T)
    Wc = np.diag([0.2 ** 2, 0.6 ** 2 / 12])
    Sigma = closed_loop_covariance(A, B, K, Wc)
    s = st.stationary(p)
    np.testing.assert_allclose(s.gain, K, rtol=1e-9)
    np.testing.assert_allclose(s.state_covariance, Sigma, rtol=1e-9)
    sol = st.solve(p, 100)  # the mean's turnpike rate is about 0.7: 0.7^50 ≈ 2e-8
    np.testing.assert_allclose(sol.covariance(50), s.covariance, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(sol.state_mean[50], s.state_mean, rtol=1e-6, atol=1e-7)
    assert sol.stage_costs[50] == pytest.approx(s.stage_cost, rel=1e-6)


@pytest.mark.slow
def test_binding_constraint_in_two_dimensions_is_the_limit_of_long_horizons(cstr_variance):
    """Example 3 with P[xB ≥ -0.35] ≥ 0.8 (one-sided, λ = 2): the constrained stationary pair moves the
    mean and bends the gain; the middles of N = 80, 160 approach it at the slow rate 0.88^(N/2)."""
    p = cstr_variance.replace(chance=[st.Chance(state="xB", lower=-0.35, prob=0.8)])
    s = st.stationary(p)
    assert s.method == "conic" and [(a.index, a.side) for a in s.active] == [(0, "lower")]
    row = s.constraints.iloc[0]
    assert row["mean"] - 2.0 * row["std"] == pytest.approx(-0.35, abs=1e-7)
    free = st.stationary(cstr_variance)
    assert s.stage_cost > free.stage_cost
    gaps = []
    for N in (80, 160):
        sol = horizon(p, N)
        k = N // 2
        mean = np.concatenate([sol.state_mean[k], sol.input_mean[k]])
        gaps.append(max(np.abs(mean - s.mean).max(), np.abs(sol.covariance(k) - s.covariance).max()
                        / np.abs(s.covariance).max()))
        assert sol.stage_costs[k] == pytest.approx(s.stage_cost, rel=10 * 0.88 ** (N / 2))
    assert gaps[0] > 20 * gaps[1] and gaps[1] < 2e-3
