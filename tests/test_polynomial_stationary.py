"""The stationary problem of a PolynomialOCP (``st.stationary`` at a memory cap): against the LQ
closed form, the finite-``K`` LQR recursion, the long-horizon OCP and bad input."""

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st
from stochtp.stationary import stationary_polynomial

sys.path.insert(0, str(Path(__file__).parent))
from helpers.polynomial import as_polynomial


def cstr_tracking():
    """Example 2's CSTR with quadratic state weights: the stationary variance enters the cost."""
    return st.examples.cstr().replace(Q=10.0 * np.eye(2), R=[[0.1]])


def finite_memory_reference(lq, K):
    """The stationary problem at memory ``K`` of linear dynamics, independently of stochtp's NLP:
    the mean is the LQ steady state, and the coefficients on the germs of ``W(k−1..k−K)`` are the
    impulse response ``Φx(0) = L``, ``Φx(i+1) = A Φx(i) + B Φu(i)`` of the ``K``-step LQR problem
    with zero terminal weight (the response at lag ``K + 1`` is dropped), ``L L' = Cov(W)``.
    Returns the stationary cost and the variances of the states and inputs."""
    A, B, Q, R = lq.A, lq.B, lq.Q, lq.R
    L = sla.cholesky(lq.noise(0).covariance, lower=True)
    P = [np.zeros_like(Q)]  # P[r]: the value of r remaining steps
    gains = [np.zeros((B.shape[1], A.shape[0]))]
    for _ in range(K):
        Pr = P[-1]
        G = np.linalg.solve(R + B.T @ Pr @ B, B.T @ Pr @ A)
        gains.append(G)
        P.append(Q + A.T @ Pr @ A - A.T @ Pr @ B @ G)
    # Φu(i) = −G Φx(i) with the gain of K − i remaining steps (that of r steps uses P[r − 1])
    Phi, Sx, Su = L, np.zeros_like(Q), np.zeros((B.shape[1], B.shape[1]))
    for i in range(K):
        Phu = -gains[K - i] @ Phi
        Sx, Su = Sx + Phi @ Phi.T, Su + Phu @ Phu.T
        Phi = A @ Phi + B @ Phu
    mean = st.stationary(lq)
    xbar, ubar = mean.state_mean, mean.input_mean
    det = xbar @ Q @ xbar + ubar @ R @ ubar + lq.q @ xbar + lq.r @ ubar
    return det + float(np.trace(L.T @ P[K] @ L)), np.diag(Sx), np.diag(Su), xbar, ubar


def test_linear_fixed_point_is_the_finite_memory_lqr_problem():
    lq = cstr_tracking()
    p = as_polynomial(lq)
    for K in (1, 3, 7):
        s = st.stationary(p, memory=K)
        cost, vx, vu, xbar, ubar = finite_memory_reference(lq, K)
        assert s.memory == K and s.degree == 1 and s.problem.memory == K
        assert s.cost == pytest.approx(cost, rel=1e-7, abs=1e-9)
        np.testing.assert_allclose(s.state_variance, vx, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(s.input_variance, vu, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(s.state_mean, xbar, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(s.input_mean, ubar, rtol=1e-7, atol=1e-10)
        assert list(s.moments.columns) == ["variable", "mean", "variance"]
        assert list(s.moments["variable"]) == ["xA", "xB", "u"]


def test_linear_stationary_chaos_converges_in_the_memory_to_the_lq_closed_form():
    """The error of the truncated impulse response decays like ρ^(2K), ρ = 0.88 the spectral radius
    of the closed loop: at K = 100 it is below 1e-10 of the variances."""
    lq = cstr_tracking()
    ref = st.stationary(lq)
    assert ref.method == "riccati"
    p = as_polynomial(lq)
    want = ref.moments.set_index("variable")
    errors = []
    for K in (5, 20, 50, 100):
        s = st.stationary(p, memory=K)
        got = s.moments.set_index("variable")
        errors.append(max(abs(s.cost - ref.stage_cost),
                          float(np.max(np.abs(got["variance"] - want["variance"]))),
                          float(np.max(np.abs(got["mean"] - want["mean"])))))
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 1e-7, errors


def _bench():
    from conftest import load_script

    return load_script(Path(__file__).resolve().parents[1] / "benchmarks" / "bench_nonlinear.py", "bench_nonlinear")


def test_reactor_stationary_cost_is_the_turnpike_of_the_long_horizon_ocp():
    """The Van de Vusse reactor at degree 2 and memory 3 against the OCP of the same lifted map over
    N = 80 steps.  From X0's mean (0.4, 0.1) the OCP's stage cost takes about 40 steps to settle
    (its excess shrinks by a factor of about 0.6 a step), so at N = 60 the middle is still in the
    transient; at N = 80 the steps 35..45 are on the turnpike.  There the OCP's stage cost is the
    stationary optimum plus a term of first order in the distance from the turnpike (the
    multiplier of the dynamics times the change of the state over the step, which may be of
    either sign): the tolerance is how much the OCP's stage cost itself changes over the window."""
    bench = _bench()
    p = bench.reactor(2, 3)
    s = st.stationary(p)
    assert s.memory == 3 and s.degree == 2
    sol = st.solve(p, 80)
    middle = sol.stage_costs[35:46]
    drift = float(middle.max() - middle.min())
    assert drift < 1e-4 * middle.mean()  # the window is on the turnpike
    assert s.cost <= middle.max()
    assert abs(s.cost - middle.mean()) <= drift
    mid = sol.moments.query("k == 40").set_index("variable")
    got = s.moments.set_index("variable")
    np.testing.assert_allclose(got["mean"], mid.loc[got.index, "mean"], rtol=1e-4)
    np.testing.assert_allclose(got["variance"], mid.loc[got.index, "variance"], rtol=1e-4)
    # the tightened chance constraint of the OCP holds at the stationary law: P[x2 ≥ 0.06] ≥ 0.9
    row = p.chance_rows[0]
    m, sd = got.loc["x2", "mean"], np.sqrt(got.loc["x2", "variance"])
    assert m - row.tightening * sd >= 0.06 - 1e-8
    assert np.all(s.truncation >= 0)


def test_bad_input_names_the_argument():
    p = as_polynomial(st.examples.scalar_noise())
    with pytest.raises(st.ProblemError, match=r"^memory: the stationary problem needs a memory cap"):
        st.stationary(p)
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(st.ProblemError, match=r"^memory: expected a positive integer"):
            st.stationary(p, memory=bad)
    with pytest.raises(st.ProblemError, match=r"^degree: expected a positive integer"):
        st.stationary(p, memory=2, degree=0)
    with pytest.raises(st.ProblemError, match=r"^period: a PolynomialOCP has i.i.d. noise"):
        st.stationary(p, memory=2, period=2)
    with pytest.raises(st.ProblemError, match=r"^memory/degree: these caps belong"):
        st.stationary(st.examples.scalar_noise(), memory=2)
    with pytest.raises(st.ProblemError, match=r"^problem: expected a st.PolynomialOCP"):
        stationary_polynomial(st.examples.scalar_noise())
    with pytest.raises(st.ProblemError, match=r"^Settings.ipopt: expected a dict"):
        st.stationary(p, memory=2, settings={"ipopt": 3})


def test_failures_are_typed_with_the_ipopt_status():
    """Var[X] ≥ Var[W] = 1 at any stationary law, while the band asks for λ·std ≤ 0.1."""
    p = st.PolynomialOCP(lambda x, u, w, th: 0.5 * x + u + w, x0=st.Normal(0, 0.1), w=st.Normal(0, 1.0),
                         stage_cost=lambda x, u: u[0] ** 2, degree=1, memory=2,
                         chance=st.Chance(state=0, lower=-0.1, upper=0.1, prob=0.9))
    with pytest.raises(st.InfeasibleError) as info:
        st.stationary(p)
    assert info.value.status == "Infeasible_Problem_Detected"
    assert info.value.attempts[0].outcome == "infeasible_claim"
