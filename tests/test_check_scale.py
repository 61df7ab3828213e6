"""The a-posteriori check judges residuals against the problem's scale: states that the solution
leaves at zero (round-off for their own size) do not make a feasible answer fail, and a wrong
answer still fails.

The problems are chains of tanks whose input cannot reach the constrained, noisy tank within the
horizon, so the optimum is ``U = 0`` and its cost follows by hand from the variances the noise
alone gives."""

import numpy as np
import pytest

import stochtp as st
from stochtp.checks import verify, verify_feedback

SIGMA = 0.04  # std of the noise into the last tank


def tanks(bound: float) -> st.StochasticLQ:
    """Four tanks in series, input into the first, noise into the last, a band on the last."""
    a = 0.15
    A = np.array([[1 - a, 0, 0, 0], [a, 1 - a, 0, 0], [0, a, 1 - a, 0], [0, 0, a, 1.0]])
    return st.StochasticLQ(A, [[0.1], [0], [0], [0]], [[0], [0], [0], [1.0]], x0=[st.Deterministic(0.0)] * 4,
                           w=[st.Normal(0, SIGMA)], Q=np.diag([.1, .1, .1, 1.]), R=0.1,
                           chance=[st.Chance(state=3, lower=-bound, upper=bound, prob=0.9)])


def tanks_cost(N: int) -> float:
    """``Σ_{k<N} E[h4(k)²]`` with ``h4(k) = Σ_{j<k} w(j)``: ``Σ_k k σ²`` (the weight of tank 4 is one)."""
    return sum(k * SIGMA ** 2 for k in range(N))


CHAIN_X0 = (0.1, 0.03)  # mean and std of the last tank at k = 0
CHAIN_W = 0.05
CHAIN_QF = 2.0


def chain() -> st.StochasticLQ:
    """Three tanks; the last starts uncertain, takes the noise and has a band and a terminal weight."""
    a = 0.2
    A = np.array([[1 - a, 0, 0], [a, 1 - a, 0], [0, a, 1.0]])
    x0 = [st.Deterministic(0.0), st.Deterministic(0.0), st.Normal(*CHAIN_X0)]
    return st.StochasticLQ(A, [[0.1], [0], [0]], [[0], [0], [1.0]], x0=x0, w=[st.Normal(0, CHAIN_W)],
                           Q=np.diag([.1, .1, 1.]), Qf=np.diag([0, 0, CHAIN_QF]), R=0.1,
                           chance=[st.Chance(state=2, lower=-0.6, upper=0.6, prob=0.9)])


def chain_cost(N: int) -> float:
    """``E[x3(k)²] = m² + s² + k σ²``, weight one for ``k < N`` and ``Qf`` at ``N``."""
    m, s = CHAIN_X0
    second = [m ** 2 + s ** 2 + k * CHAIN_W ** 2 for k in range(N + 1)]
    return sum(second[:N]) + CHAIN_QF * second[N]


CASES = [(tanks(0.3), 2, tanks_cost(2)), (tanks(0.6), 3, tanks_cost(3)), (chain(), 2, chain_cost(2))]
IDS = ["tanks-N2", "tanks-N3", "chain-N2"]


def test_the_closed_forms_are_the_ones_of_the_issue():
    # Var of tank 4 at k = 1 is σ², and N = 3 adds 2σ²
    assert tanks_cost(2) == pytest.approx(0.0016, rel=1e-12)
    assert tanks_cost(3) == pytest.approx(0.0048, rel=1e-12)


@pytest.mark.parametrize("method", ["conic", "pce", "moment", "structured", "auto"])
@pytest.mark.parametrize("problem, N, cost", CASES, ids=IDS)
def test_an_unreached_state_is_no_check_failure(problem, N, cost, method):
    sol = st.solve(problem, N, method=method)
    assert sol.cost == pytest.approx(cost, rel=1e-7, abs=1e-12)
    # U = 0 to the solvers' accuracy (the reduced NLP's gains to its gain tolerance)
    assert np.abs(sol.input_mean).max() < 1e-7 and np.sqrt(sol.input_variance).max() < 1e-3 * SIGMA
    assert sol.stats["check"]["dynamics_residual"] <= 1e-9


@pytest.mark.parametrize("problem, N, cost", CASES, ids=IDS)
def test_the_closed_form_without_the_band_has_the_same_cost(problem, N, cost):
    free = problem.replace(chance=())
    sol = st.solve(free, N, method="riccati")
    assert sol.cost == pytest.approx(cost, rel=1e-12)
    assert st.solve(free, N).stats["method"] == "riccati"


@pytest.fixture(scope="module")
def conic_tanks():
    return st.solve(tanks(0.6), 3, method="conic")


@pytest.mark.parametrize("state, k", [(0, 1), (2, 2), (3, 3)])
def test_a_wrong_state_still_fails_the_check(conic_tanks, state, k):
    sol = conic_tanks
    X, U = sol.X.copy(), sol.U.copy()
    X[k, state, 0] += 1e-5 * SIGMA  # a mean off by 1e-5 of the problem's size
    with pytest.raises(st.SolveError, match="dynamics_residual") as err:
        verify(sol.problem, sol.lifting, X, U)
    assert err.value.status == "check_failed" and "dynamics_residual" in err.value.failed
    assert err.value.report["dynamics_residual"] > 1e-6


def test_a_wrong_input_and_a_peek_at_the_future_fail_the_check(conic_tanks):
    sol = conic_tanks
    X, U = sol.X.copy(), sol.U.copy()
    U[0, 0, 0] = 1e-4  # an input the states do not show
    with pytest.raises(st.SolveError, match="dynamics_residual"):
        verify(sol.problem, sol.lifting, X, U)
    X, U = sol.X.copy(), sol.U.copy()
    future = int(np.flatnonzero(sol.lifting.birth > 1)[0])
    X[1, 1, future] = 1e-4 * SIGMA  # tank 2 at k = 1 depends on noise not yet realised
    with pytest.raises(st.SolveError, match="causality_residual") as err:
        verify(sol.problem, sol.lifting, X, U)
    assert err.value.failed == ("causality_residual",) or "causality_residual" in err.value.failed


def test_round_off_in_an_unreached_state_passes(conic_tanks):
    sol = conic_tanks
    X, U = sol.X.copy(), sol.U.copy()
    X[1:, :3] += 1e-30  # round-off in the tanks the input and noise do not reach
    assert verify(sol.problem, sol.lifting, X, U)["dynamics_residual"] < 1e-12


def test_a_wrong_feedback_law_fails_the_check():
    problem = tanks(0.6)
    sol = st.solve(problem, 3, method="moment")
    law = sol.feedback
    assert law is not None
    x_mean = law.x_mean.copy()
    x_mean[2, 1] += 1e-5 * SIGMA  # tank 2's mean, which no term drives
    wrong = type(law)(K=law.K, x_mean=x_mean, u_mean=law.u_mean)
    with pytest.raises(st.SolveError, match="dynamics_residual"):
        verify_feedback(problem, sol.lifting, wrong, sol.covariances)
    assert verify_feedback(problem, sol.lifting, law, sol.covariances)["dynamics_residual"] < 1e-9


def test_a_pinned_input_at_a_zero_bound_passes_and_a_violation_of_it_still_fails():
    """An input held at 0 by ``u ≤ 0`` and ``u ≥ 0``: its mean and std are round-off, which the check
    measures against the output's size at the problem's scale, not against themselves; moving its mean
    past the bound by 1e-6 of that size still fails."""
    from helpers.family import member

    from stochtp.checks import verify

    m = member("pinned-900-N12")
    sol = st.solve(m.problem, m.N, method="conic")
    row = next(r for r in sol.problem.chance_rows if r.involves_input and r.upper == 0.0)
    i = int(np.flatnonzero(row.d)[0])
    assert np.abs(sol.U[:, i, :]).max() < 1e-8  # pinned
    verify(sol.problem, sol.lifting, sol.X, sol.U)
    U, X = sol.U.copy(), sol.X.copy()
    delta = 1e-6 * max(1.0, float(np.abs(sol.U).max()))
    U[-1, i, 0] += delta  # the last input's mean past its bound, the last state moved with it
    X[-1, :, 0] += sol.problem.B[:, i] * delta
    report = verify(sol.problem, sol.lifting, sol.X, sol.U)
    assert report["dynamics_residual"] < 1e-9
    with pytest.raises(st.SolveError, match="chance_violation"):
        verify(sol.problem, sol.lifting, X, U)
