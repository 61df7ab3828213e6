"""Solutions in feedback form: the closed-form and reduced paths return the policy
``U(k) = ū(k) − K(k)(X(k) − x̄(k))``, whose means, covariances, costs and moments are computed in
``O(N)`` from the gains; the coefficient arrays are built only when asked for.

Every view is compared with the same quantity computed from the coefficient arrays (sums of
squares of PCE coefficients, :func:`stochtp.lq.stage_costs`), the covariances with
scipy's Lyapunov solver, and a corrupted law must fail the a-posteriori check.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from helpers.problems import random_problem

import stochtp as st
from stochtp.lq import stage_costs
from stochtp.solution import Solution


def _from_arrays(sol: Solution) -> Solution:
    """The same answer as a coefficient-array solution (no feedback law)."""
    return Solution(sol.problem, sol.N, sol.lifting, sol.X.copy(), sol.U.copy(), status=sol.status, stats={})


def _assert_same_views(law: Solution, arr: Solution):
    scale = 1.0 + float(np.abs(arr.moments[["mean", "variance"]].to_numpy()).max())
    np.testing.assert_allclose(law.moments[["mean", "variance"]].to_numpy(),
                               arr.moments[["mean", "variance"]].to_numpy(), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(law.stage_costs, stage_costs(arr.problem, arr.X, arr.U), rtol=1e-11,
                               atol=1e-12 * (1 + abs(arr.cost)))
    assert law.cost == pytest.approx(arr.cost, rel=1e-11, abs=1e-12)
    for k in (0, law.N // 2, law.N):
        np.testing.assert_allclose(law.covariance(k), arr.covariance(k), rtol=0,
                                   atol=1e-12 * (1 + np.abs(arr.covariance(k)).max()))


@pytest.mark.parametrize("seed", range(0, 24, 3))
def test_the_closed_form_views_equal_those_of_the_coefficient_arrays(seed):
    problem, N = random_problem(seed)[:2]
    free = problem.replace(chance=(), variance=[st.Variance(state=0, weight=0.7)])
    sol = st.solve(free, 3 * N)
    assert sol.stats.method == "riccati" and sol.feedback is not None
    _assert_same_views(sol, _from_arrays(sol))


def test_the_reduced_path_views_equal_those_of_the_coefficient_arrays():
    problem = st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    sol = st.solve(problem, 60, method="moment")
    assert sol.feedback is not None
    arr = _from_arrays(sol)
    _assert_same_views(sol, arr)
    # and the answer is the conic path's
    ref = st.solve(problem, 60, method="conic")
    assert sol.cost == pytest.approx(ref.cost, rel=1e-7)


def test_the_covariance_in_the_middle_of_a_long_horizon_is_the_lyapunov_solution():
    # the turnpike of the fluctuations: the DARE gain and the stationary covariance of its loop
    p = st.examples.four_tank().replace(chance=())
    sol = st.solve(p, 400)
    Qt, Rt, St_ = p.fluctuation_weights
    P = sla.solve_discrete_are(p.A, p.B, Qt, Rt, s=St_)
    K = np.linalg.solve(Rt + p.B.T @ P @ p.B, p.B.T @ P @ p.A + St_.T)
    W = sol.lifting.initial[:, sol.lifting.birth == 1] @ sol.lifting.initial[:, sol.lifting.birth == 1].T
    Sigma = sla.solve_discrete_lyapunov(p.A - p.B @ K, W)
    np.testing.assert_allclose(sol.covariances[200], Sigma, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sol.covariance(200)[p.n:, p.n:], K @ Sigma @ K.T, rtol=1e-9, atol=1e-12)


def test_a_horizon_too_long_for_the_coefficient_arrays_is_solved_in_feedback_form():
    # N = 40 000: the arrays would need ~70 GiB; the moments, costs and covariances need none
    p = st.StochasticLQ([[0.9, 0.2], [0.0, 0.95]], [[0.0], [1.0]], x0=[st.Normal(1.0, 0.1), st.Normal(0.0, 0.1)],
                        w=[st.Normal(0, 0.05), st.Normal(0, 0.05)], Q=np.eye(2), R=[[1.0]], Qf=np.eye(2))
    N = 40_000
    sol = st.solve(p, N)
    P = sla.solve_discrete_are(p.A, p.B, p.Q, p.R)
    K = np.linalg.solve(p.R + p.B.T @ P @ p.B, p.B.T @ P @ p.A)
    Sigma = sla.solve_discrete_lyapunov(p.A - p.B @ K, 0.05 ** 2 * np.eye(2))
    np.testing.assert_allclose(sol.covariances[N // 2], Sigma, rtol=1e-9)
    # the stage cost at the turnpike: tr((Q + K'RK) Σ) with a zero mean
    assert sol.stage_costs[N // 2] == pytest.approx(float(np.trace((p.Q + K.T @ p.R @ K) @ Sigma)), rel=1e-9)
    assert sol.moments.shape == (3 * N + 2, 4)
    with pytest.raises(st.ProblemError, match=r"N: horizon N = 40000 needs .* GiB"):
        _ = sol.X


def test_a_corrupted_feedback_law_fails_the_check(monkeypatch):
    import dataclasses
    import importlib

    solve_module = importlib.import_module("stochtp.solve")

    true = solve_module.METHODS["riccati"].run

    def corrupted(problem, N, lifting, **kw):
        raw = true(problem, N, lifting, **kw)
        x = raw.feedback.x_mean.copy()
        x[3, 0] += 1e-3  # the mean no longer follows the dynamics
        raw.feedback = dataclasses.replace(raw.feedback, x_mean=x)
        return raw

    monkeypatch.setitem(solve_module.METHODS, "riccati", solve_module.METHODS["riccati"].replace(run=corrupted))
    with pytest.raises(st.SolveError, match=r"dynamics_residual = .* > 1e-06") as err:
        st.solve(st.examples.scalar_noise().replace(chance=()), 8)
    assert err.value.status == "check_failed"


def test_one_step_chaos_and_samples_come_from_the_gains_and_equal_the_arrays():
    problem, N = random_problem(5)[:2]
    free = problem.replace(chance=())
    sol = st.solve(free, 4 * N)
    k = 2 * N
    variable = free.state_names[0]
    x = np.linspace(-1.0, 1.0, 7)
    law = (sol.chaos(variable, k), sol.cdf(variable, k, x), sol.sample_arrays(40, seed=5),
           sol.chaos(free.input_names[0], k))
    arr = _from_arrays(sol)
    ref = (arr.chaos(variable, k), arr.cdf(variable, k, x), arr.sample_arrays(40, seed=5),
           arr.chaos(free.input_names[0], k))
    for a, b in ((law[0], ref[0]), (law[3], ref[3])):
        assert a.mean == pytest.approx(b.mean, abs=1e-12) and a.variance == pytest.approx(b.variance, rel=1e-12)
    np.testing.assert_allclose(law[1], ref[1], rtol=0, atol=1e-12)
    for a, b in zip(law[2], ref[2], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1 + np.abs(b).max()))
