"""Periodic turnpikes: the optimal periodic orbit of problems with periodic noise, against a
Lyapunov equation of the p-step map solved here, the middle of long finite horizons, the
closed-loop rate of the turnpike, and the period check."""

import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st
from stochtp.turnpike import RateFitWarning

CSTR_A = np.array([[0.76, 0.0], [0.12, 0.88]])

# a problem with unstable A, cross weights, a variance penalty and noise of period 3 whose means
# change with the phase (so the mean orbit is periodic too, not a steady state)
NORMAL_MEANS, NORMAL_STDS = [0.5, -0.3, 0.1], [0.2, 0.4, 0.3]
UNIFORM_BOUNDS = [(-0.1, 0.3), (0.0, 0.2), (-0.4, 0.1)]


def noise3(k):
    j = k % 3
    return [st.Normal(NORMAL_MEANS[j], NORMAL_STDS[j]), st.Uniform(*UNIFORM_BOUNDS[j])]


def noise2(k):
    if k % 2 == 0:
        return [st.Normal(0.4, 0.3), st.Uniform(-0.2, 0.2)]
    return [st.Normal(-0.2, 0.1), st.Uniform(0.0, 0.6)]


def problem(w):
    return st.StochasticLQ([[0.9, 0.3], [-0.2, 1.1]], [[0.0], [1.0]], x0=[st.Normal(1.0, 0.2), st.Uniform(-0.5, 0.5)],
                           w=w, Q=[[1.0, 0.0], [0.0, 0.5]], R=0.4, S=[[0.1], [0.0]], q=[0.3, -0.2], r=[0.1],
                           variance=[st.Variance(state="x1", weight=2.0)], state_names=["x1", "x2"],
                           input_names=["u"])


def dare_gain(p, variance_weight=2.0):
    """The LQR gain of the fluctuation weights (x1's variance penalty added to Q), from scipy."""
    Q = p.Q + variance_weight * np.diag([1.0, 0.0])
    X = sla.solve_discrete_are(p.A, p.B, Q, p.R, s=p.S)
    return np.linalg.solve(p.R + p.B.T @ X @ p.B, p.B.T @ X @ p.A + p.S.T)


def noise_covariance(k):
    """E Cov(W(k)) E' (E = I) of :func:`noise3`, from the laws' parameters."""
    lo, hi = UNIFORM_BOUNDS[k % 3]
    return np.diag([NORMAL_STDS[k % 3] ** 2, (hi - lo) ** 2 / 12])


@pytest.fixture(scope="module")
def orbit3():
    return st.stationary(problem(noise3), period=3)


@pytest.fixture(scope="module")
def cstr_orbit():
    return st.stationary(st.examples.cstr_periodic(), period=2)


def test_covariances_solve_the_two_step_lyapunov_equation(cstr_orbit):
    # CSTR: Q = 0 and A stable, so K = 0; the covariance entering alternates U[±0.1]² / U[±0.2]²
    W0, W1 = np.eye(2) * 0.2 ** 2 / 12, np.eye(2) * 0.4 ** 2 / 12
    Acl = CSTR_A - np.array([[0.005], [-0.005]]) @ cstr_orbit.gain[0]
    S0 = sla.solve_discrete_lyapunov(Acl @ Acl, Acl @ W0 @ Acl.T + W1)
    S1 = Acl @ S0 @ Acl.T + W0
    assert np.allclose(cstr_orbit.gain, 0.0, atol=1e-12)
    np.testing.assert_allclose(cstr_orbit.state_covariance[0], S0, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(cstr_orbit.state_covariance[1], S1, rtol=1e-12, atol=1e-15)
    assert not np.allclose(S0, S1, rtol=0.1)  # the phases differ


def test_covariances_and_gain_against_scipy_for_period_three(orbit3):
    p = orbit3.problem
    K = dare_gain(p)
    Acl = p.A - p.B @ K
    W = [noise_covariance(j) for j in range(3)]
    S0 = sla.solve_discrete_lyapunov(np.linalg.matrix_power(Acl, 3),
                                     Acl @ Acl @ W[0] @ Acl.T @ Acl.T + Acl @ W[1] @ Acl.T + W[2])
    S1 = Acl @ S0 @ Acl.T + W[0]
    S2 = Acl @ S1 @ Acl.T + W[1]
    for j, S in enumerate((S0, S1, S2)):
        np.testing.assert_allclose(orbit3.gain[j], K, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(orbit3.state_covariance[j], S, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(orbit3.at(j + 3).state_covariance, S, rtol=1e-10, atol=1e-14)
    # a phase's chaos over the periodic past noise has the phase's variance
    for j in range(3):
        assert orbit3.at(j).chaos("x2").variance == pytest.approx(orbit3.state_covariance[j][1, 1], rel=1e-10)
    assert list(orbit3.moments.columns) == ["phase", "variable", "mean", "variance"]
    assert orbit3.moments.shape[0] == 3 * 3


@pytest.mark.parametrize("w, period, N", [(noise3, 3, 120), (noise2, 2, 121)])
def test_mean_orbit_is_the_middle_of_a_long_horizon(w, period, N):
    p = problem(w)
    orbit = st.stationary(p, period=period)
    sol = st.solve(p, N, method="riccati")
    for k in range(N // 2 - period, N // 2 + period):
        ph = orbit.at(k)
        assert ph.phase == k % period
        np.testing.assert_allclose(sol.state_mean[k], ph.state_mean, rtol=0, atol=1e-8)
        np.testing.assert_allclose(sol.input_mean[k], ph.input_mean, rtol=0, atol=1e-8)
        np.testing.assert_allclose(sol.covariance(k), ph.covariance, rtol=0, atol=1e-8)
    # a genuinely periodic mean, and the average of the stage costs over one period in the middle
    assert np.ptp(orbit.state_mean[:, 0]) > 0.1
    mid = sol.stage_costs[N // 2:N // 2 + period]
    assert float(np.mean(mid)) == pytest.approx(orbit.stage_cost, rel=1e-8)


def test_cstr_mean_orbit_and_variances_in_the_middle_of_a_long_horizon(cstr_orbit):
    N = 400
    sol = st.solve(st.examples.cstr_periodic(), N, method="riccati")
    for k in (N // 2, N // 2 + 1):
        np.testing.assert_allclose(sol.state_mean[k], cstr_orbit.at(k).state_mean, rtol=0, atol=1e-8)
        np.testing.assert_allclose(sol.state_variance[k], np.diag(cstr_orbit.state_covariance[k % 2]),
                                   rtol=0, atol=1e-10)


def test_finite_horizons_approach_the_phase_at_the_closed_loop_rate(cstr_orbit, orbit3):
    rho = max(abs(np.linalg.eigvals(CSTR_A)))  # 0.88 (K = 0)
    tp = st.turnpike(st.sweep(st.examples.cstr_periodic(), [40, 80, 120], progress=False), cstr_orbit, eps=1e-2)
    assert tp.rate.turnpike and tp.rate.q == pytest.approx(rho, abs=0.01)
    counts = tp.counts.set_index("N")["count"]
    assert counts[120] == counts[80]
    # in the middle of a long horizon the distance to the own phase vanishes (0.88^200 · C), to the
    # other phase and to the i.i.d. pair it does not
    sols = {400: st.solve(st.examples.cstr_periodic(), 400)}

    def distances(stationary, **kw):  # one horizon: only the distances are used, not the rate
        with pytest.warns(RateFitWarning, match="single horizon"):
            return st.turnpike(sols, stationary, eps=1e-2, **kw).distances.set_index("k")["distance"]

    d = distances(cstr_orbit)
    assert d[200] < 1e-9 and d[201] < 1e-9
    swapped = st.stationary(st.examples.cstr().replace(w=lambda k: st.examples._cstr_periodic_noise(k + 1)),
                            period=2)  # the phases exchanged
    assert distances(swapped)[200] > 1e-3
    iid = st.stationary(st.examples.cstr())  # the U[±0.1] pair: no turnpike of this problem
    assert distances(iid)[200] > 1e-3
    w2 = distances(cstr_orbit, metric="wasserstein2")
    assert w2[200] < 1e-6
    # the period-3 problem: its variance penalty reaches only the fluctuations, whose covariances
    # converge at ρ(A - BK)² (0.22); the means converge at the rate of the LQR gain of (Q, R, S) (0.52)
    p = orbit3.problem
    rho_fluct = max(abs(np.linalg.eigvals(p.A - p.B @ dare_gain(p))))
    rho_mean = max(abs(np.linalg.eigvals(p.A - p.B @ dare_gain(p, variance_weight=0.0))))
    assert rho_fluct ** 2 < rho_mean
    tp3 = st.turnpike({N: st.solve(p, N) for N in (30, 45, 60)}, orbit3, eps=1e-6)
    assert tp3.rate.turnpike and tp3.rate.q == pytest.approx(rho_mean, abs=0.02)


def test_the_period_is_checked(scalar_noise):
    growing = scalar_noise.replace(w=lambda k: [st.Normal(0.0, 0.5 + 0.1 * k)])
    with pytest.raises(st.ProblemError, match="period"):
        st.stationary(growing, period=2)
    with pytest.raises(st.ProblemError, match="period"):
        st.stationary(problem(noise3), period=2)
    # same mean and variance, different germ families: not periodic in law
    families = scalar_noise.replace(w=lambda k: [st.Normal(0.0, 0.5) if k % 4 == 3 else st.Uniform(-0.5 * 3 ** 0.5, 0.5 * 3 ** 0.5)])
    with pytest.raises(st.ProblemError, match="period: the noise is not 2-periodic.*W\\(1\\) and W\\(3\\).*famil"):
        st.stationary(families, period=2)
    assert st.stationary(families, period=4).period == 4
    # only the mean changes after the first period
    late = scalar_noise.replace(w=lambda k: [st.Normal(0.0 if k < 2 else 0.1, 0.5)])
    with pytest.raises(st.ProblemError, match="period.*means"):
        st.stationary(late, period=2)
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(st.ProblemError, match="period"):
            st.stationary(problem(noise3), period=bad)
    with pytest.raises(st.ProblemError, match="i.i.d"):
        st.stationary(problem(noise3))


def test_iid_noise_gives_constant_phases(scalar_noise):
    s = st.stationary(scalar_noise)
    o = st.stationary(scalar_noise, period=2)
    for ph in o.phases:
        np.testing.assert_allclose(ph.covariance, s.covariance, rtol=1e-12)
        np.testing.assert_allclose(ph.mean, s.mean, atol=1e-12)
    assert o.stage_cost == pytest.approx(s.stage_cost, rel=1e-12)


def test_binding_chance_constraints_are_not_supported(scalar_noise):
    # K = 1.5, A - BK = 0.5: std 0.5/0.6 alternating gives Σ(0) = (0.36 + 0.0625) / (15/16) = 0.4507,
    # so 3·std = 2.014 violates the band ±1.9 (which one step of noise alone, 3·0.6, does not)
    alternating = scalar_noise.replace(w=lambda k: [st.Normal(0.0, 0.5 if k % 2 == 0 else 0.6)])
    with pytest.raises(st.SolveError, match="binding chance constraints are not supported") as err:
        st.stationary(alternating.replace(chance=[st.Chance(state="x", lower=-1.9, upper=1.9, prob=0.8)]),
                      period=2)
    assert err.value.status == "not_supported" and "phase 0" in str(err.value)
    alternating = alternating.replace(chance=[st.Chance(state="x", lower=-2.1, upper=2.1, prob=0.8)])
    o = st.stationary(alternating, period=2)  # the band ±2.1 holds
    assert o.stats.check["chance_violation"] == 0.0 and o.active == []
    assert o.state_covariance[0][0, 0] == pytest.approx(0.4225 * 16 / 15, rel=1e-12)
    with pytest.raises(st.ProblemError, match="l2"):
        st.turnpike(st.solve(alternating, 10), o, metric="l2")
