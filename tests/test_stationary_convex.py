"""The optimal stationary pair through the activation of chance constraints: the convex path
against the optimality conditions recomputed here with scipy (DARE, Lyapunov, the KKT system of
the mean), closed forms, the middles of long finite horizons, and infeasibility certificates.

The running example is a mass-spring-damper with an actuator lag whose position bound
``P[-pmax ≤ p ≤ 1.5] ≥ 0.9`` tightens from inactive to strongly active."""


import numpy as np
import pytest
import scipy.linalg as sla
from helpers.problems import msd, msd_problem

import stochtp as st

PMAX = (0.2, 0.15, 0.12, 0.11, 0.108, 0.105, 0.1, 0.09, 0.07, 0.05, 0.03, 0.01)


def horizon(p, N):
    """A finite-horizon reference for problems with chance constraints: the conic path."""
    return st.solve(p, N, method="conic")


def random_problem(seed):
    """n = 2..4 states, m = 1..2 inputs, A scaled to spectral radius 0.5..1.2; a two-sided state
    constraint, a one-sided one and an input constraint (one- or two-sided), each placed at
    0.85..1.05 of the extent ``mean ± λ·std`` of the unconstrained pair: near activation."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(2, 5)), int(rng.integers(1, 3))
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.5, 1.2) / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    L = rng.normal(size=(n, n))
    Q, R = L @ L.T / n * rng.uniform(0.1, 2.0), np.diag(rng.uniform(0.1, 1.0, m))
    q, r = rng.normal(size=n) * rng.uniform(0, 1), rng.normal(size=m) * rng.uniform(0, 0.5)
    w = [st.Normal(0.0, float(s)) for s in rng.uniform(0.05, 0.3, n)]
    base = st.StochasticLQ(A, B, x0=[st.Normal(0.0, 0.01)] * n, w=w, Q=Q, R=R, q=q, r=r)
    free = st.stationary(base)
    mean, sd = free.mean, np.sqrt(np.diag(free.covariance))
    f = rng.uniform(0.85, 1.05, 3)
    i, k = int(rng.integers(n)), n + int(rng.integers(m))
    j = (i + 1) % n
    two = st.Chance(state=i, lower=-1.0, upper=1.0, prob=0.9).tightening
    one = st.Chance(state=j, upper=1.0, prob=0.85).tightening
    chance = [st.Chance(state=i, lower=mean[i] - two * sd[i] * f[0], upper=mean[i] + 1.3 * two * sd[i] * f[0],
                        prob=0.9),
              st.Chance(state=j, upper=mean[j] + one * sd[j] * f[1], prob=0.85)]
    if rng.uniform() < 0.5:
        lam = st.Chance(input=0, lower=-1.0, upper=1.0, prob=0.8).tightening
        chance.append(st.Chance(input=k - n, lower=mean[k] - lam * sd[k] * f[2],
                                upper=mean[k] + 1.1 * lam * sd[k] * f[2], prob=0.8))
    else:
        lam = st.Chance(input=0, lower=-1.0, prob=0.8).tightening
        chance.append(st.Chance(input=k - n, lower=mean[k] - lam * sd[k] * f[2], prob=0.8))
    return base.replace(chance=chance, x0=[st.Normal(float(v), 0.01) for v in free.state_mean]), free


def tightened(p, factor):
    """The problem with every two-sided band scaled by ``factor`` about its centre and every
    one-sided bound moved inwards by ``(1 - factor)·10⁻²``."""
    out = []
    for ch in p.chance:
        if ch.two_sided:
            mid, half = 0.5 * (ch.lower + ch.upper), 0.5 * (ch.upper - ch.lower)
            lower, upper = mid - factor * half, mid + factor * half
        else:
            shift = (1.0 - factor) * 1e-2
            lower = None if ch.lower is None else ch.lower + shift
            upper = None if ch.upper is None else ch.upper - shift
        out.append(st.Chance(state=ch.state, input=ch.input, c=ch.c, d=ch.d, lower=lower, upper=upper, prob=ch.prob))
    return p.replace(chance=out)


def loosened(p, by=10.0):
    """Every bound moved outwards by ``by``."""
    return p.replace(chance=[st.Chance(state=ch.state, input=ch.input, c=ch.c, d=ch.d,
                                       lower=None if ch.lower is None else ch.lower - by,
                                       upper=None if ch.upper is None else ch.upper + by, prob=ch.prob)
                             for ch in p.chance])


def satisfies(p, pair):
    """Whether the pair ``pair`` (a Stationary of another problem) satisfies the tightened
    constraints of ``p`` (to 1e-9 of each row's scale)."""
    on_p = st.Stationary(p, pair.state_mean, pair.input_mean, pair.gain, pair.state_covariance,
                         method=pair.method)
    f = on_p.constraints
    return bool((f["margin"] >= -1e-9 * np.maximum(1.0, f["bound"].abs())).all())


def moments_gap(sol, s, k):
    """Largest gap of the means and variances of every state and input at step ``k``."""
    n = s.problem.n
    var = np.diag(s.covariance)
    return (max(np.abs(sol.state_mean[k] - s.state_mean).max(), np.abs(sol.input_mean[k] - s.input_mean).max()),
            max(np.abs(sol.state_variance[k] - var[:n]).max(), np.abs(sol.input_variance[k] - var[n:]).max()))


def check_optimality_conditions(s, rtol=1e-9):
    """Recompute, with scipy and the reported multipliers, the conditions that make the pair
    optimal: ``K`` is the DARE gain of the weights augmented by ``ν g g'``; ``ν = λ(μ_l + μ_u)/(2 std)``;
    ``Σ`` is the Lyapunov solution of ``K``; the mean solves the KKT system of the steady-state
    QP with the multipliers ``μ ≥ 0``; every active side holds with equality, every other one."""
    P = s.problem
    n, m = P.n, P.m
    Acl = P.A - P.B @ s.gain
    assert max(abs(np.linalg.eigvals(Acl))) < 1
    Sigma = sla.solve_discrete_lyapunov(Acl, P.E @ P.noise(0).covariance @ P.E.T)
    np.testing.assert_allclose(s.state_covariance, Sigma, rtol=1e-10, atol=1e-14 * np.abs(Sigma).max())
    mult = {key: mu for key, mu in s.stats.multipliers.items()}
    weights = s.stats.variance_weights
    frame = s.constraints
    Qt, Rt, St = (M.copy() for M in P.fluctuation_weights)
    pi = np.zeros(n + m)
    for row in P.chance_rows:
        g = np.concatenate([row.c, row.d])
        mus = {side: mult.get(f"{row.label} ({side})", 0.0) for side, _ in row.sides}
        assert all(mu >= -1e-12 for mu in mus.values())
        pi += (mus.get("upper", 0.0) - mus.get("lower", 0.0)) * g
        here = frame[frame["constraint"] == row.index]
        for r in here.itertuples():
            assert r.margin >= -1e-12 * max(1.0, abs(r.bound))
            if mus.get(r.side, 0.0) > 0:
                assert abs(r.margin) <= 1e-12 * max(1.0, abs(r.bound))
        if row.label in weights:
            nu = weights[row.label]
            std = float(here["std"].iloc[0])
            assert nu == pytest.approx(row.tightening * sum(mus.values()) / (2 * std), rel=rtol)
            Qt += nu * np.outer(row.c, row.c)
            Rt += nu * np.outer(row.d, row.d)
            St += nu * np.outer(row.c, row.d)
    if not s.stats.deterministic_outputs:
        X = sla.solve_discrete_are(P.A, P.B, Qt, Rt, s=St)
        K = np.linalg.solve(Rt + P.B.T @ X @ P.B, P.B.T @ X @ P.A + St.T)
        np.testing.assert_allclose(s.gain, K, rtol=rtol, atol=rtol * np.abs(K).max())
    # the mean: 2 M z + (q, r) + G'η + Σ π g = 0 for some η, G = [I - A, -B]
    M = np.block([[P.Q, P.S], [P.S.T, P.R]])
    G = np.hstack([np.eye(n) - P.A, -P.B])
    grad = 2 * M @ s.mean + np.concatenate([P.q, P.r]) + pi
    eta = np.linalg.lstsq(G.T, -grad, rcond=None)[0]
    assert np.abs(grad + G.T @ eta).max() <= 1e-9 * (1 + np.abs(grad).max())


@pytest.fixture(scope="module")
def scan():
    return {(pmax, chance): st.stationary(msd_problem(pmax, chance)) for chance in (("p",), ("u", "p"))
            for pmax in PMAX}


def test_the_pmax_scan_solves_at_every_bound_and_the_cost_falls_as_it_loosens(scan):
    for chance in (("p",), ("u", "p")):
        free = st.stationary(msd_problem(chance=()))
        costs = []
        for pmax in sorted(PMAX):
            s = scan[(pmax, chance)]
            p = s.problem
            # the unconstrained pair is optimal exactly when it satisfies the tightened bound
            feasible = satisfies(p, free)
            assert s.method == ("riccati" if feasible else "conic"), (pmax, chance)
            if not feasible:
                assert s.stats.polish["converged"] and s.stats.solver_status in ("Solved", "AlmostSolved")
                assert any(a.index == len(chance) - 1 and a.side == "lower" for a in s.active)
                check_optimality_conditions(s)
            assert s.stats.check["chance_violation"] <= 1e-12
            assert s.stats.check["spectral_radius"] < 1
            assert s.stage_cost >= free.stage_cost * (1 - 1e-12)
            costs.append(s.stage_cost)
        # a looser bound never costs more; every active one strictly more than the next looser
        assert all(b <= a * (1 + 1e-12) for a, b in zip(costs, costs[1:], strict=False))
    # the bound binds between 0.11 (free) and 0.108 (active), as λ·std of the free position says
    lam = msd_problem(chance=("p",)).chance_rows[0].tightening
    edge = lam * np.sqrt(free.state_covariance[0, 0]) - free.state_mean[0]
    assert 0.108 < edge < 0.11
    assert scan[(0.11, ("p",))].method == "riccati" and scan[(0.108, ("p",))].method == "conic"
    # with both constraints the input band binds as well once the position is pushed hard
    for pmax in (0.07, 0.05, 0.01):
        assert {(a.index, a.side) for a in scan[(pmax, ("u", "p"))].active} == {(0, "upper"), (1, "lower")}


def test_the_unconstrained_pair_is_the_dare_gain_and_its_lyapunov_covariance(scan):
    A, B = msd()
    s = scan[(0.2, ("p",))]
    assert s.method == "riccati" and s.active == []
    X = sla.solve_discrete_are(A, B, np.diag([10.0, 1.0, 0.0]), np.array([[0.1]]))
    K = np.linalg.solve(0.1 + B.T @ X @ B, B.T @ X @ A)
    W = np.diag([0.01, 0.02, 0.01]) ** 2
    np.testing.assert_allclose(s.gain, K, rtol=1e-10)
    np.testing.assert_allclose(s.state_covariance, sla.solve_discrete_lyapunov(A - B @ K, W), rtol=1e-10)
    np.testing.assert_allclose(s.mean, 0.0, atol=1e-14)


@pytest.mark.parametrize("pmax", [0.2, 0.108, 0.09, 0.05])
def test_the_pmax_scan_is_the_middle_of_long_horizons_from_the_stationary_law(scan, pmax):
    """Started in the claimed stationary law, the optimal finite-horizon solution leaves it only
    towards the terminal cost; a wrong pair would be left from the start (at the closed loop's
    rate 0.8 per step), so the middle would sit at the distance between the two pairs.  (The
    leaving arc reaches 1e-6 about 40 steps before the end.)"""
    s = scan[(pmax, ("p",))]
    p = s.problem.replace(x0=st.MultivariateNormal(s.state_mean, s.state_covariance))
    N = 80
    sol = horizon(p, N)
    for k in (10, 20):
        dmean, dvar = moments_gap(sol, s, k)
        assert dmean < 1e-6 and dvar < 1e-6, (k, dmean, dvar)
        assert sol.stage_costs[k] == pytest.approx(s.stage_cost, rel=1e-7)


@pytest.mark.slow
def test_the_middle_of_a_long_horizon_from_the_given_initial_law(scan):
    """The original initial law (position 1, far from the bound): the entering arc is longer than
    the leaving one, so the turnpike is closest past the middle."""
    s = scan[(0.1, ("p",))]
    N = 120
    sol = horizon(s.problem, N)
    dmean, dvar = moments_gap(sol, s, 72)
    assert dmean < 1e-6 and dvar < 1e-7
    # and the gap shrinks towards the middle at the turnpike rate
    assert moments_gap(sol, s, 40)[0] > 100 * dmean


def test_a_band_narrower_than_one_step_of_noise_is_infeasible():
    p = msd_problem(chance=()).replace(chance=[st.Chance(state=0, lower=-0.02, upper=0.02, prob=0.9)])
    with pytest.raises(st.InfeasibleError, match="noise of one step"):
        st.stationary(p)


def test_an_input_band_below_the_least_input_variance_has_a_certificate():
    """x+ = 2x + u + w: every stabilising gain has Var u ≥ 0.75 (at K = 1.5, the LQR gain of
    u² alone), so P[|u| ≤ b] ≥ 0.8 (λ = 3) is infeasible for b < 3·sqrt(0.75) = 2.598."""
    def problem(b):
        return st.StochasticLQ(2.0, 1.0, x0=[st.Normal(0, 0.1)], w=[st.Normal(0, 0.5)], R=1.0,
                               chance=[st.Chance(input=0, lower=-b, upper=b, prob=0.8)],
                               state_names=["x"], input_names=["u"])

    for b in (2.0, 2.59):
        with pytest.raises(st.InfeasibleError, match=r"P\[-\S+ ≤ u ≤ \S+\]") as info:
            st.stationary(problem(b))
        assert info.value.status == "PrimalInfeasible"
    s = st.stationary(problem(2.6))
    assert s.method == "riccati" and s.gain[0, 0] == pytest.approx(1.5, rel=1e-12)


def test_an_input_bound_that_forces_a_deterministic_input():
    """x+ = 0.9x + u + w, ℓ = x² - 10x + 0.1u², P[u ≤ b] ≥ 0.9: the mean wants ū ≈ 0.53, so a
    low bound pins ū = b and the input fluctuation to zero (the apex of the cone): K = 0,
    x̄ = 10b, Var x = σ²/(1 - 0.81).  Above b ≈ 0.497 the input keeps some feedback."""
    def problem(b):
        return st.StochasticLQ(0.9, 1.0, x0=[st.Normal(0, 0.1)], w=[st.Normal(0, 0.1)], Q=1.0, q=[-10.0],
                               R=0.1, chance=[st.Chance(input=0, upper=b, prob=0.9)])

    costs = []
    for b in np.linspace(0.3, 0.56, 14):
        s = st.stationary(problem(float(b)))
        assert s.method == "conic" and s.stats.polish["converged"]
        if b < 0.49:
            vx = 0.01 / (1 - 0.81)
            assert s.gain[0, 0] == 0.0 and s.stats.deterministic_outputs == [s.problem.chance_rows[0].label]
            assert s.stage_cost == pytest.approx((10 * b) ** 2 + vx - 100 * b + 0.1 * b ** 2, rel=1e-12)
            assert s.state_covariance[0, 0] == pytest.approx(vx, rel=1e-12)
        if b > 0.5:
            assert s.gain[0, 0] > 0 and not s.stats.deterministic_outputs
            check_optimality_conditions(s)
        assert s.stats.check["chance_violation"] <= 1e-12
        costs.append(s.stage_cost)
    assert all(b < a for a, b in zip(costs, costs[1:], strict=False))


#: n = 2..4, m = 1..2, A unstable for 21, 23, 27, 30; active at the optimum: one side of the
#: two-sided state band (all but 32), the one-sided state bound (all), one side of a two-sided
#: input band (9, 14, 27, 32) or both (21), a one-sided input bound (23).
SEEDS = [9, 14, 21, 23, 27, 30, 32]


@pytest.mark.parametrize("seed", SEEDS)
def test_random_problems_near_activation(seed):
    p, free = random_problem(seed)
    s = st.stationary(p)
    assert s.method == "conic" and s.active and s.stats.polish["converged"]
    check_optimality_conditions(s)
    assert s.stats.check["chance_violation"] <= 1e-12
    # dearer than the unconstrained pair (which violates the bounds), no dearer than the optimum
    # of tighter bounds (feasible here)
    assert not satisfies(p, free)
    assert s.stage_cost >= free.stage_cost - 1e-12 * abs(free.stage_cost)
    tight = st.stationary(tightened(p, 0.99))
    assert satisfies(p, tight) and s.stage_cost < tight.stage_cost
    # bounds loose enough for the unconstrained pair give it back, at its cost
    loose = st.stationary(loosened(p))
    assert loose.method == "riccati" and loose.stage_cost == pytest.approx(free.stage_cost, rel=1e-12)
    # the middle of a long horizon started in the stationary law
    q = p.replace(x0=st.MultivariateNormal(s.state_mean, s.state_covariance))
    sol = horizon(q, 50)
    dmean, dvar = moments_gap(sol, s, 15)
    # the conic optimum of the horizon is accurate to ~1e-9 in cost, so its coefficients (and
    # moments) only to about the square root of that: 5e-6, not the stationary pair's 1e-12
    assert dmean < 5e-6 and dvar < 5e-6, (dmean, dvar)
    assert sol.stage_costs[15] == pytest.approx(s.stage_cost, rel=1e-6)


def test_a_linear_cost_along_the_steady_states_bounded_only_by_a_chance_constraint():
    """x+ = x + u + w with the cost x̄ + E u² + V[x]: every x̄ is a steady state; P[x ≥ -2] ≥ 0.8
    bounds the mean below (the optimum sits on it), P[x ≤ 2] ≥ 0.8 does not."""
    p = st.StochasticLQ(1.0, 1.0, x0=[st.Normal(0, 1)], w=[st.Normal(0, 1)], R=1.0, q=[1.0],
                        variance=[st.Variance(state=0, weight=1.0)], chance=[st.Chance(state=0, lower=-2.0, prob=0.8)])
    with pytest.raises(st.UnboundedError):
        st.stationary(p.replace(chance=()))
    s = st.stationary(p)
    assert s.method == "conic" and [(a.index, a.side) for a in s.active] == [(0, "lower")]
    # the mean's multiplier is the slope of the cost along the steady states
    assert s.stats.multipliers["P[-2 ≤ x1] ≥ 0.8 (lower)"] == pytest.approx(1.0, rel=1e-12)
    check_optimality_conditions(s)
    with pytest.raises(st.UnboundedError, match="unbounded") as info:
        st.stationary(p.replace(chance=[st.Chance(state=0, upper=2.0, prob=0.8)]))
    assert info.value.status == "DualInfeasible"
