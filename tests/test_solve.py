"""The full causal PCE path against independent references: DARE/Lyapunov, Riccati, Monte Carlo,
scipy.optimize, and the paper's closed forms."""

import importlib

import numpy as np
import pytest
from conftest import closed_loop_covariance, lqr, realise_closed_loop
from scipy import optimize, stats

import stochtp as st

CSTR_A = np.array([[0.76, 0.0], [0.12, 0.88]])
CSTR_B = np.array([[0.005], [-0.005]])
W_UNIFORM = np.eye(2) * 0.2 ** 2 / 12  # variance of U[-0.1, 0.1]


def cstr_steady_state():
    """min q'x + r'u + u'Ru s.t. x = Ax + Bu, by its KKT system (independent of stochtp)."""
    q, r, R = np.array([1.0, 24.0]), np.array([-0.5]), np.array([[0.1]])
    n, m = 2, 1
    K = np.zeros((n + m + n, n + m + n))
    K[n:n + m, n:n + m] = 2 * R
    G = np.hstack([np.eye(n) - CSTR_A, -CSTR_B])
    K[:n + m, n + m:] = G.T
    K[n + m:, :n + m] = G
    sol = np.linalg.solve(K, np.concatenate([-q, -r, np.zeros(n)]))
    return sol[:n], sol[n:n + m]


def test_example1_middle_is_the_dare_stationary_pair(scalar_noise):
    K, _ = lqr(np.array([[2.0]]), np.array([[1.0]]), np.zeros((1, 1)), np.eye(1))
    assert np.isclose(K[0, 0], 1.5)
    var_x = closed_loop_covariance(np.array([[2.0]]), np.array([[1.0]]), K, np.array([[0.25]]))[0, 0]
    assert np.isclose(var_x, 1 / 3)
    sol = st.solve(scalar_noise, 40)
    m = sol.moments.set_index(["variable", "k"])
    assert abs(m.loc[("x", 20), "variance"] - var_x) < 1e-7
    assert abs(m.loc[("u", 20), "variance"] - K[0, 0] ** 2 * var_x) < 1e-7
    assert abs(m.loc[("x", 20), "mean"]) < 1e-5
    # no terminal cost: the control switches off and Var x(N) rises to the constraint's edge (2/3)²
    assert abs(m.loc[("x", 40), "variance"] - 4 / 9) < 1e-6
    assert abs(m.loc[("x", 40), "mean"]) + 3 * np.sqrt(m.loc[("x", 40), "variance"]) <= 2 + 1e-6


def test_cstr_middle_is_steady_state_and_lyapunov(cstr):
    xs, us = cstr_steady_state()
    P = closed_loop_covariance(CSTR_A, CSTR_B, np.zeros((1, 2)), W_UNIFORM)
    # the slow mode 0.88 sets the turnpike's rate: 0.88^100 ≈ 3e-6 in the middle of N = 200
    sol = st.solve(cstr, 200)
    k = 100
    np.testing.assert_allclose(sol.state_mean[k], xs, rtol=1e-4)
    np.testing.assert_allclose(sol.input_mean[k], us, rtol=1e-6)
    np.testing.assert_allclose(sol.covariance(k)[:2, :2], P, rtol=1e-8)
    # and the distance to the stationary mean shrinks as the horizon grows
    short = st.solve(cstr, 80)
    assert np.abs(short.state_mean[40] - xs).max() > 10 * np.abs(sol.state_mean[k] - xs).max()
    assert sol.input_variance[k, 0] < 1e-12  # no variance term: deterministic input


def test_cstr_variance_uses_the_lqr_of_the_penalty(cstr_variance):
    K, _ = lqr(CSTR_A, CSTR_B, np.diag([1e4, 0.0]), np.array([[0.1]]))
    Sigma = closed_loop_covariance(CSTR_A, CSTR_B, K, W_UNIFORM)
    xs, us = cstr_steady_state()
    sol = st.solve(cstr_variance, 200)
    k = 100
    cov = sol.covariance(k)
    np.testing.assert_allclose(cov[:2, :2], Sigma, rtol=1e-7)
    np.testing.assert_allclose(cov[2, 2], (K @ Sigma @ K.T)[0, 0], rtol=1e-7)
    np.testing.assert_allclose(sol.state_mean[k], xs, rtol=1e-4)
    # variance penalty narrows xA and widens xB and u (the paper's observation)
    plain = st.solve(st.examples.cstr(), 200).covariance(k)
    assert cov[0, 0] < plain[0, 0] and cov[1, 1] > plain[1, 1] and cov[2, 2] > plain[2, 2]


def riccati_lqg_cost(A, B, E, Q, R, Qf, mu0, Sigma0, Wcov, N):
    """Finite-horizon LQG optimal cost by the backward Riccati recursion (full state information)."""
    P = Qf
    noise = 0.0
    for _ in range(N):
        noise += np.trace(P @ E @ Wcov @ E.T)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return mu0 @ P @ mu0 + np.trace(P @ Sigma0) + noise


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gaussian_problem_matches_classical_lqg(seed):
    rng = np.random.default_rng(seed)
    n, m, N = 3, 2, 15
    A = rng.normal(size=(n, n)) * 0.7
    B = rng.normal(size=(n, m))
    E = rng.normal(size=(n, 2))
    Q = np.diag(rng.uniform(0.5, 2, n))
    R = np.diag(rng.uniform(0.5, 2, m))
    mu0 = rng.normal(size=n)
    cov0 = np.diag(rng.uniform(0.1, 0.5, n))
    prob = st.StochasticLQ(A, B, E, x0=st.MultivariateNormal(mu0, cov0), w=[st.Normal(0, 0.3), st.Normal(0, 0.6)],
                           Q=Q, R=R, Qf=2 * Q)
    ref = riccati_lqg_cost(A, B, E, Q, R, 2 * Q, mu0, cov0, np.diag([0.09, 0.36]), N)
    sol = st.solve(prob, N, method="pce")
    assert np.isclose(sol.cost, ref, rtol=1e-7)


def test_motivating_example_against_scipy():
    N = 8
    sol = st.solve(st.examples.motivating(), N)

    # independent: in the states, u(k) = x(k+1) - 2x(k) makes it a bound-constrained least-squares
    # problem  min ||D x - b||²  s.t. -2 ≤ x(1..N) ≤ 2  (scipy.optimize.lsq_linear)
    D = np.eye(N) - 2 * np.eye(N, k=-1)
    b = np.zeros(N)
    b[0] = 2.0  # u(0) = x(1) - 2·x0
    ref = optimize.lsq_linear(D, b, bounds=(-2, 2), tol=1e-14, lsmr_tol="auto", method="bvls")
    assert ref.success
    assert np.isclose(sol.cost, 2 * ref.cost, rtol=1e-7)  # lsq_linear reports ½||r||²
    np.testing.assert_allclose(sol.state_mean[1:, 0], ref.x, atol=1e-6)
    assert np.all(sol.state_variance < 1e-20)


@pytest.mark.parametrize("make,N", [(st.examples.scalar_noise, 12), (st.examples.cstr_variance, 30)])
def test_pce_moments_match_monte_carlo_of_the_real_system(make, N):
    sol = st.solve(make(), N)
    n_s = 40_000
    x, u = realise_closed_loop(sol, n_s, seed=7)
    z = 4.5  # two-sided bound per comparison; all comparisons together fail with prob < 1e-3
    for Vs, mean, var in ((x, sol.state_mean, sol.state_variance), (u, sol.input_mean, sol.input_variance)):
        emp_mean, emp_var = Vs.mean(axis=0), Vs.var(axis=0, ddof=1)
        sd = np.sqrt(var / n_s)
        assert np.all(np.abs(emp_mean - mean) <= z * sd + 1e-12)
        m4 = ((Vs - emp_mean) ** 4).mean(axis=0)
        sd_var = np.sqrt(np.maximum(m4 - emp_var ** 2, 0) / n_s)
        assert np.all(np.abs(emp_var - var) <= z * sd_var + 1e-12)


def test_causality_structural_and_pathwise(scalar_noise):
    N = 10
    sol = st.solve(scalar_noise, N)
    lf = sol.lifting
    for k in range(N + 1):
        future = lf.birth > k
        assert np.all(sol.X[k][:, future] == 0)
        if k < N:
            assert np.all(sol.U[k][:, future] == 0)
    # pathwise: changing the noise from step j on leaves U(0..j) unchanged
    rng = np.random.default_rng(3)
    w = rng.normal(0, 0.5, (N, 1))
    w2 = w.copy()
    w2[5:] += 1.0
    a = sol.simulate([1.1], w).query("variable == 'u'")["value"].to_numpy()
    b = sol.simulate([1.1], w2).query("variable == 'u'")["value"].to_numpy()
    np.testing.assert_array_equal(a[:6], b[:6])
    assert np.any(a[6:] != b[6:])


def test_paper_monic_initial_coefficient(scalar_noise):
    sol = st.solve(scalar_noise, 3)
    coef = sol.coefficient_frame("monic").query("variable == 'x' and k == 0").set_index("basis")["value"]
    # the paper: x00 = (0.6 + 1.4)/2 and x01 = 1.4 - 0.6 on φ1 = ξ - 0.5
    assert np.isclose(coef[0], 1.0) and np.isclose(coef[1], 0.8)
    basis = sol.basis
    assert len(basis) == 1 + 1 + 3
    assert list(basis["source"]) == ["mean", "x0", "w", "w", "w"]
    assert list(basis["time"].iloc[2:]) == [0, 1, 2]


def test_frames_are_tidy(cstr):
    sol = st.solve(cstr, 10)
    assert list(sol.moments.columns) == ["k", "variable", "mean", "variance"]
    assert len(sol.moments) == 11 * 2 + 10
    assert list(sol.coefficients.columns) == ["k", "variable", "basis", "value"]
    # the variance is the sum of squares of the non-mean coefficients
    c = sol.coefficients.query("basis > 0").assign(sq=lambda f: f.value ** 2).groupby(["variable", "k"]).sq.sum()
    m = sol.moments.set_index(["variable", "k"]).variance
    np.testing.assert_allclose(c.reindex(m.index).fillna(0), m, atol=1e-14)


def test_initial_violation_is_infeasible_before_any_solve():
    p = st.examples.scalar_noise(lower=-2.0, upper=1.2)
    with pytest.raises(st.InfeasibleError, match=r"chance constraint 0 .* k = 0") as err:
        st.solve(p, 5)
    assert err.value.status == "infeasible_initial"


def test_noise_exceeding_a_two_sided_budget_is_infeasible():
    p = st.examples.scalar_noise(lower=-0.5, upper=0.5, prob=0.5)
    p = p.replace(x0=[st.Deterministic(0.0)])
    with pytest.raises(st.InfeasibleError, match="k = 1"):
        st.solve(p, 5)


def test_ipopt_failure_raises_with_status(scalar_noise):
    with pytest.raises(st.SolveError) as err:
        st.solve(scalar_noise, 20, method="pce", settings=st.Settings(ipopt={"max_iter": 1}))
    assert err.value.status == "Maximum_Iterations_Exceeded"
    assert err.value.horizon == 20 and err.value.iterations > 0  # the solver ran and its count is carried


def test_ipopt_is_silent(capfd, cstr):
    st.solve(cstr, 7)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_bad_solve_arguments(cstr):
    for N in (0, -3, 2.5, "10", True):
        with pytest.raises(st.ProblemError, match="N: expected a positive integer"):
            st.solve(cstr, N)
    with pytest.raises(st.ProblemError, match="method"):
        st.solve(cstr, 5, method="newton")
    with pytest.raises(st.ProblemError, match="problem"):
        st.solve("cstr", 5)


def test_sweep_frames_and_turnpike(scalar_noise):
    sw = st.sweep(scalar_noise, [12, 24])
    assert list(sw.summary.columns) == ["N", "cost", "status", "iterations", "build_s", "solve_s"]
    assert set(sw.moments["N"]) == {12, 24} and "N" in sw.coefficients
    mid = sw.moments.query("variable == 'x'").groupby("N").apply(
        lambda f: f.set_index("k").variance.loc[f.k.max() // 2], include_groups=False)
    assert np.all(np.abs(mid - 1 / 3) < 1e-3)
    with pytest.raises(st.ProblemError, match="horizons"):
        st.sweep(scalar_noise, [])
    with pytest.raises(st.ProblemError, match="horizons"):
        st.sweep(scalar_noise, [3, 0])


def test_non_iid_noise_periodic():
    # noise std alternating between 0.1 and 0.3: the variance of x(1) is E² V[w(0)] under any causal input
    p = st.StochasticLQ(0.5, 1.0, x0=[st.Deterministic(0.0)], w=lambda k: [st.Normal(0, 0.1 if k % 2 == 0 else 0.3)],
                        Q=1.0, R=1.0)
    sol = st.solve(p, 6)
    assert np.isclose(sol.state_variance[1, 0], 0.01) and np.isclose(sol.state_variance[2, 0] > 0.09, True)


def test_chaos_noise_solution_matches_monte_carlo():
    w = st.Chaos("hermite", [0.0, 0.05, 0.05 * np.sqrt(2)])
    p = st.StochasticLQ(1.1, 1.0, x0=[st.Normal(1.0, 0.1)], w=[w], Q=1.0, R=0.5,
                        chance=[st.Chance(state=0, upper=1.5, prob=0.9)])
    sol = st.solve(p, 8)
    x, _ = realise_closed_loop(sol, 50_000, seed=11)
    assert stats.ttest_1samp(x[:, 8, 0], sol.state_mean[8, 0]).pvalue > 1e-4


def test_a_wrong_acceptable_stop_is_not_returned_as_success():
    # Example 1 without its constraint: min Σ E[u²] ≥ 0 and u ≡ 0 attains 0, so the optimum is 0; at
    # N = 40 the state coefficients reach 2^40, and with IPOPT's default least-squares estimate of the
    # initial multipliers (stochtp skips it for these QPs) IPOPT stops at its "acceptable" level far from it
    p = st.examples.scalar_noise().replace(chance=())
    with pytest.raises(st.SolveError, match="acceptable level") as err:
        st.solve(p, 40, method="pce", settings=st.Settings(ipopt={"constr_mult_init_max": 1000.0}))
    assert err.value.status == "check_failed" and err.value.horizon == 40
    assert st.solve(p, 40, method="pce").cost == pytest.approx(0.0, abs=1e-12)
    assert st.solve(p, 40).cost == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("method", ["pce", "moment"])
def test_an_unavailable_linear_solver_is_a_typed_error_with_zero_iterations(scalar_noise, method):
    # MA27 is a valid IPOPT option whose library is absent from the default IPOPT build: IPOPT stops
    # with Invalid_Option before its first iteration (CasADi then reports an uninitialised count)
    try:
        st.solve(scalar_noise, 6, method=method, settings=st.Settings(ipopt={"linear_solver": "ma27"}))
    except st.SolveError as err:
        assert err.status == "Invalid_Option" and err.iterations == 0
        assert "after 0 iterations" in str(err)
    else:
        pytest.skip("this IPOPT build has the HSL library")


# --- the conic objective's scale from the closed form's value functions ------------------------------

def _old_cost_magnitude(problem, N, lifting, x0_mean=None):
    """The former computation: the closed form's coefficient arrays and their summed stage costs."""
    from stochtp.lq import stage_costs
    from stochtp.transcribe.riccati import solve_riccati

    free = problem.replace(chance=())
    ref = solve_riccati(free, N, lifting, x0_mean=x0_mean)
    J = abs(float(stage_costs(free, ref.X, ref.U).sum()))
    return J if np.isfinite(J) and J > 1e-12 else 1.0


def _value_function_problems():
    rng = np.random.default_rng(7)
    A = np.array([[1.1, 0.3], [-0.2, 0.9]])
    B = np.array([[0.5, 0.0], [0.2, 1.0]])
    S = np.array([[0.1, -0.05], [0.0, 0.2]])
    full = st.StochasticLQ(A, B, np.array([[1.0], [0.5]]), x0=st.MultivariateNormal([1.0, -0.5], [[0.2, 0.05], [0.05, 0.1]]),
                           w=[st.Uniform(0.1, 0.5)], Q=np.diag([1.0, 2.0]), R=np.diag([0.5, 1.5]), S=S,
                           q=[0.3, -0.2], r=[0.1, 0.4], Qf=np.diag([3.0, 1.0]), qf=[-1.0, 0.5],
                           variance=[st.Variance(state=0, weight=2.0), st.Variance(c=[1.0, 1.0], d=[0.0, 1.0], weight=0.5)],
                           chance=[st.Chance(state=0, upper=3.0, prob=0.9)])
    periodic = st.StochasticLQ(0.8, 1.0, x0=[st.Beta(2.0, 3.0, -1.0, 2.0)],
                               w=lambda k: [st.Normal(0.2 if k % 2 else -0.1, 0.1 + 0.05 * (k % 3))],
                               Q=1.0, R=0.3, q=[0.5], r=[-0.2], qf=[1.0])
    random = st.StochasticLQ(rng.normal(size=(3, 3)) * 0.6, rng.normal(size=(3, 1)), x0=[st.Normal(0.5, 0.3)] * 3,
                             w=[st.Gamma(2.0, 0.1)] * 3, Q=np.eye(3), R=[[0.2]], q=rng.normal(size=3),
                             qf=rng.normal(size=3), Qf=2 * np.eye(3))
    return [(full, 12, None), (full, 30, [0.3, 2.0]), (periodic, 9, None), (random, 20, [1.0, -1.0, 0.0]),
            (st.examples.cstr_variance(), 25, None), (st.examples.scalar_noise(), 15, [3.0])]


@pytest.mark.parametrize("case", range(6))
def test_cost_magnitude_is_the_closed_form_cost_without_its_arrays(case):
    from stochtp.lifting import lift
    from stochtp.transcribe.riccati import cost_magnitude

    problem, N, x0 = _value_function_problems()[case]
    lifting = lift(problem, N)
    x0 = None if x0 is None else np.asarray(x0, dtype=float)
    old = _old_cost_magnitude(problem, N, lifting, x0)
    assert cost_magnitude(problem, N, lifting, x0) == pytest.approx(old, rel=1e-11, abs=1e-14)


def test_cost_magnitude_builds_no_coefficient_array(monkeypatch):

    from stochtp.lifting import lift
    from stochtp.transcribe.riccati import cost_magnitude

    def refuse(*args, **kwargs):
        raise AssertionError("the coefficient arrays were built")

    problem, N, _ = _value_function_problems()[0]
    lifting = lift(problem, N)
    expected = _old_cost_magnitude(problem, N, lifting)
    assert expected > 1.0
    monkeypatch.setattr(importlib.import_module("stochtp.solve"), "solve_riccati", refuse)
    monkeypatch.setattr(importlib.import_module("stochtp.methods"), "solve_riccati", refuse)
    monkeypatch.setattr(importlib.import_module("stochtp.transcribe.riccati"), "coefficient_arrays", refuse)
    assert cost_magnitude(problem, N, lifting) == pytest.approx(expected, rel=1e-11)
    # the conic path uses it: solving the problem builds no closed-form arrays either
    assert st.solve(problem, N, method="conic").stats["method"] == "conic"
