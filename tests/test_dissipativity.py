"""Dissipativity: the storage identity on random causal policies against a quadratic form built
here from scipy's Riccati and Lyapunov solutions, α and P against closed forms and an independent
semidefinite program, the coupled L² distance against Monte Carlo and the Gaussian W2, the
certified count against the measured one, the L² rate against the closed-loop eigenvalue, and
the verdicts."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st
from stochtp import plotting
from stochtp.metrics import gaussian_w2
from stochtp.solution import Solution
from stochtp.turnpike import RateFitWarning

# --- problems ------------------------------------------------------------------------------------

def generalized_scalar():
    """x+ = 1.2x + u + w with a cross term, linear terms, a variance penalty, a terminal cost and
    noise with a mean; Gaussian throughout."""
    return st.StochasticLQ(1.2, 1.0, x0=[st.Normal(0.5, 0.3)], w=[st.Normal(0.1, 0.2)], Q=1.0, R=0.5,
                           S=0.3, q=0.4, r=-0.2, Qf=2.0, qf=0.3, variance=[st.Variance(state=0, weight=0.7)])


def generalized_planar():
    """Two states, one input, non-Gaussian noise; Q is singular (so is [[Q, S], [S', R]]), the
    variance penalty makes the fluctuation weights definite."""
    return st.StochasticLQ([[0.9, 0.3], [-0.2, 1.1]], [[0.5], [1.0]], [[1.0, 0.0], [0.3, 0.5]],
                           x0=[st.Uniform(0.0, 1.0), st.Normal(0.2, 0.1)],
                           w=[st.Uniform(-0.2, 0.4), st.Normal(0.1, 0.3)],
                           Q=[[1.0, 0.0], [0.0, 0.0]], R=[[0.4]], S=[[0.1], [0.0]], q=[0.3, -0.5], r=[0.2],
                           Qf=np.eye(2), variance=[st.Variance(state=1, weight=0.5)])


@pytest.fixture(scope="module")
def planar():
    return generalized_planar()


@pytest.fixture(scope="module")
def scalar():
    return generalized_scalar()


# --- references computed here --------------------------------------------------------------------

def reference_pair(p):
    """(x̄, ū, K, Σ, P) from the steady-state KKT system, scipy's DARE and Lyapunov solvers."""
    n, m = p.n, p.m
    Qt, Rt, St = p.fluctuation_weights
    P = sla.solve_discrete_are(p.A, p.B, Qt, Rt, s=St)
    K = np.linalg.solve(Rt + p.B.T @ P @ p.B, p.B.T @ P @ p.A + St.T)
    Acl = p.A - p.B @ K
    Sigma = sla.solve_discrete_lyapunov(Acl, p.E @ p.noise(0).covariance @ p.E.T)
    H = np.block([[p.Q, p.S], [p.S.T, p.R]])
    G = np.hstack([np.eye(n) - p.A, -p.B])
    kkt = np.block([[2 * H, G.T], [G, np.zeros((n, n))]])
    z = np.linalg.solve(kkt, np.concatenate([-np.concatenate([p.q, p.r]), p.E @ p.noise(0).mean]))
    return z[:n], z[n:n + m], K, Sigma, P


def coupled_reference(sol, xbar, ubar, K, Sigma):
    """Coefficients of X^s, U^s on the solution's basis, term by term from the series, and the
    covariance of the part from before time 0."""
    p, lf, N = sol.problem, sol.lifting, sol.N
    Acl = p.A - p.B @ K
    Xs = np.zeros_like(sol.X)
    Xs[:, :, 0] = xbar
    for b in np.flatnonzero(lf.source == "w"):
        j = lf.time[b]
        Ew = p.E @ lf.noise_coef[:, b]
        for k in range(j + 1, N + 1):
            Xs[k, :, b] = np.linalg.matrix_power(Acl, k - 1 - j) @ Ew
    Us = np.zeros_like(sol.U)
    Us[:, :, 0] = ubar
    for k in range(N):
        Us[k, :, 1:] = -K @ Xs[k, :, 1:]
    pre = [np.linalg.matrix_power(Acl, k) @ Sigma @ np.linalg.matrix_power(Acl, k).T for k in range(N + 1)]
    return Xs, Us, np.array(pre)


def deviation_form(sol, xbar, ubar, K, Sigma):
    """E[δz]'H E[δz] + E[δz̃' W̃ δz̃] and ‖δz‖²_L2 per step k < N."""
    p = sol.problem
    Qt, Rt, St = p.fluctuation_weights
    H = np.block([[p.Q, p.S], [p.S.T, p.R]])
    Wt = np.block([[Qt, St], [St.T, Rt]])
    Xs, Us, pre = coupled_reference(sol, xbar, ubar, K, Sigma)
    G = np.vstack([np.eye(p.n), -K])
    form, dev = [], []
    for k in range(sol.N):
        dz = np.vstack([sol.X[k] - Xs[k], sol.U[k] - Us[k]])
        C = G @ pre[k] @ G.T
        form.append(dz[:, 0] @ H @ dz[:, 0] + np.einsum("ib,ij,jb->", dz[:, 1:], Wt, dz[:, 1:]) + np.sum(Wt * C))
        dev.append(np.sum(dz ** 2) + np.trace(C))
    return np.array(form), np.array(dev)


def random_causal(sol, rng, scale=1.0):
    """A Solution of the same problem with random causal input coefficients and the states that
    the dynamics give them."""
    lf, N = sol.lifting, sol.N
    causal = lf.birth[None, None, :] <= np.arange(N)[:, None, None]
    U = scale * rng.normal(size=sol.U.shape) * causal
    return propagate(sol, U)


def propagate(sol, U):
    p, lf, N = sol.problem, sol.lifting, sol.N
    X = np.zeros_like(sol.X)
    X[0][:, lf.birth == 0] = lf.initial[:, lf.birth == 0]
    for k in range(N):
        X[k + 1] = p.A @ X[k] + p.B @ U[k]
        X[k + 1][:, 0] += p.E @ lf.noise_mean[k]
        born = lf.birth == k + 1
        X[k + 1][:, born] += lf.initial[:, born]
    return Solution(p, N, lf, X, U, status="closed_form", stats={})


# --- the storage identity -------------------------------------------------------------------------

@pytest.mark.parametrize("make", [generalized_scalar, generalized_planar, st.examples.cstr_variance])
def test_rotated_cost_is_the_quadratic_form_of_the_deviation_for_random_causal_policies(make):
    p = make()
    d = st.dissipativity(p)
    xbar, ubar, K, Sigma, _ = reference_pair(p)
    rng = np.random.default_rng(7)
    sol = st.solve(p, 9)
    np.testing.assert_allclose(propagate(sol, sol.U).X, sol.X, atol=1e-10)  # the helper is the dynamics
    for policy in [sol] + [random_causal(sol, rng, s) for s in (0.1, 1.0, 10.0)]:
        rot = d.rotated(policy)
        lam = d.storage(policy)["storage"].to_numpy()
        form, dev = deviation_form(policy, xbar, ubar, K, Sigma)
        scale = np.abs(policy.stage_costs).max() + abs(d.stationary.stage_cost)
        np.testing.assert_allclose(rot["rotated"], form, rtol=1e-10, atol=1e-10 * scale)
        np.testing.assert_allclose(rot["deviation"], dev, rtol=1e-10)
        # summed: J_N - Nℓ^s + λ(0) - λ(N), J_N without the terminal cost
        J = policy.stage_costs[:-1].sum()
        total = J - policy.N * d.stationary.stage_cost + lam[0] - lam[-1]
        assert form.sum() == pytest.approx(total, rel=1e-10, abs=1e-10 * scale)
        assert policy.cost - policy.stage_costs[-1] == pytest.approx(J, rel=1e-12)
        # the strict certificate: augmented rotated cost ≥ α ‖δz‖²
        assert (rot["rotated"] >= -1e-10 * scale).all()
        assert d.strict
        assert (rot["augmented"] >= d.alpha * dev - 1e-9 * scale).all()
        assert d.supply(policy) == pytest.approx(rot["augmented"].sum(), rel=1e-9, abs=1e-9 * scale)


def test_the_storage_is_the_stated_formula():
    """λ(k, X) = -μ'(E X - x̄) - 2 E[(X - X^s)' P (X^s - x̄)], by Monte Carlo on the coupled
    process (shared noise; the stationary part before time 0 drawn independently)."""
    p = st.examples.scalar_noise()
    d = st.dissipativity(p)
    sol = st.solve(p, 8)
    lf = sol.lifting
    rng = np.random.default_rng(3)
    n = 200_000
    germs = [g.family.sample(n, rng) for g in lf.germs]
    X = np.einsum("kib,sb->ski", sol.X, lf.germ_values(germs))[:, :, 0]
    w = np.column_stack([0.5 * z for z, t in zip(germs, lf.germ_time, strict=True) if t >= 0])  # W(j) = 0.5 ξ_j
    s = d.stationary
    acl = float(s.closed_loop[0, 0])
    xs = np.empty_like(X)
    xs[:, 0] = rng.normal(0.0, np.sqrt(s.state_covariance[0, 0]), n)
    for k in range(sol.N):
        xs[:, k + 1] = acl * xs[:, k] + w[:, k]
    mc = -d.multiplier[0] * X.mean(axis=0) - 2 * d.P[0, 0] * np.mean((X - xs) * xs, axis=0)
    np.testing.assert_allclose(d.storage(sol)["storage"], mc, atol=0.03)
    # and the L² distance of the same coupling
    np.testing.assert_allclose(d.distance(sol)["state_l2"] ** 2, np.mean((X - xs) ** 2, axis=0), rtol=0.02)


# --- α, P and μ -----------------------------------------------------------------------------------

def test_alpha_P_and_the_multiplier_of_a_definite_cost_against_closed_forms(scalar):
    p = scalar
    d = st.dissipativity(p)
    Qt, Rt, St = (float(M[0, 0]) for M in p.fluctuation_weights)
    a, b = 1.2, 1.0
    # scalar DARE: (R + b²P)(P - a²P - Q) + (abP + S)² = 0, the stabilising root
    c2 = b ** 2
    c1 = Rt * (1 - a ** 2) - b ** 2 * Qt + 2 * a * b * St
    c0 = -Rt * Qt + St ** 2
    roots = np.roots([c2, c1, c0]).real
    gains = (a * b * roots + St) / (Rt + b ** 2 * roots)
    P = float(roots[np.abs(a - b * gains) < 1][0])
    assert d.P[0, 0] == pytest.approx(P, rel=1e-10)
    assert d.stationary.gain[0, 0] == pytest.approx((a * b * P + St) / (Rt + b ** 2 * P), rel=1e-10)
    H = np.array([[1.0, 0.3], [0.3, 0.5]])
    assert d.strict and d.alpha == pytest.approx(np.linalg.eigvalsh(H).min(), rel=1e-12)
    assert all(np.all(Y == 0) for Y in d.lyapunov)
    # ∇ℓ(x̄, ū) = ((1 - a)μ, -bμ): from the input row
    xbar, ubar = d.stationary.state_mean[0], d.stationary.input_mean[0]
    assert d.multiplier[0] == pytest.approx(-(2 * 0.5 * ubar + 2 * 0.3 * xbar - 0.2) / b, rel=1e-10)
    assert (1 - a) * d.multiplier[0] == pytest.approx(2 * xbar + 2 * 0.3 * ubar + 0.4, rel=1e-10)


def _best_alpha_sdp(M, A, B):
    cp = pytest.importorskip("cvxpy")
    n, m = B.shape
    Y = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    AB = np.hstack([A, B])
    top = cp.bmat([[Y, np.zeros((n, m))], [np.zeros((m, n)), np.zeros((m, m))]])
    T = M + top - AB.T @ Y @ AB
    prob = cp.Problem(cp.Maximize(t), [0.5 * (T + T.T) - t * np.eye(n + m) >> 0, Y >> 0])
    prob.solve(solver="CLARABEL")
    return float(t.value)


@pytest.mark.parametrize("make", [st.examples.cstr, generalized_planar])
def test_alpha_of_a_semidefinite_cost_is_a_verified_near_optimal_lyapunov_certificate(make):
    p = make()
    d = st.dissipativity(p)
    assert d.strict
    Qt, Rt, St = p.fluctuation_weights
    AB = np.hstack([p.A, p.B])
    alphas = []
    for M, Y in zip((np.block([[p.Q, p.S], [p.S.T, p.R]]), np.block([[Qt, St], [St.T, Rt]])), d.lyapunov, strict=True):
        assert np.linalg.eigvalsh(Y).min() >= -1e-12  # storage bounded below
        T = M + np.block([[Y, np.zeros((p.n, p.m))], [np.zeros((p.m, p.n + p.m))]]) - AB.T @ Y @ AB
        lam = np.linalg.eigvalsh(0.5 * (T + T.T)).min()
        definite = np.linalg.eigvalsh(M).min() > 1e-9
        assert np.all(Y == 0) == definite
        best = _best_alpha_sdp(M, p.A, p.B)
        assert lam > 0 and 0.9 * best * (1 - 1e-5) <= lam <= best * (1 + 1e-6)
        alphas.append(lam)
    assert d.alpha == pytest.approx(min(alphas), rel=1e-12)
    if make is st.examples.cstr:
        assert d.alpha <= 0.1  # the input block R - B'YB of T stays below R = 0.1
    np.testing.assert_allclose(d.P, reference_pair(p)[4], rtol=1e-10, atol=1e-12)


# --- distances ----------------------------------------------------------------------------------

def test_w2_between_the_gaussian_laws_is_below_the_coupled_l2(scalar):
    d = st.dissipativity(scalar)
    s = d.stationary
    for N in (5, 20):
        sol = st.solve(scalar, N)
        f = d.distance(sol)
        assert list(f["k"]) == list(range(N + 1))
        for k in range(N + 1):
            dim = 2 if k < N else 1
            mean = np.concatenate([sol.state_mean[k], sol.input_mean[k]]) if k < N else sol.state_mean[k]
            w2 = gaussian_w2(mean, sol.covariance(k), s.mean[:dim], s.covariance[:dim, :dim])
            # the Bures formula takes a square root of a difference of traces: absolute rounding
            # of the order sqrt(1e-16 · trace)
            tol = np.sqrt(1e-14 * (np.trace(sol.covariance(k)) + np.trace(s.covariance[:dim, :dim])))
            assert w2 <= f["l2"].iloc[k] + tol
            assert f["w2_lower"].iloc[k] == pytest.approx(w2, rel=1e-9, abs=tol)
            assert f["w2_lower"].iloc[k] <= f["l2"].iloc[k]
        np.testing.assert_array_equal(f["w2_bound"], f["l2"])
        # the joint distance splits into state and input parts
        np.testing.assert_allclose(f["l2"][:N] ** 2, f["state_l2"][:N] ** 2 + f["input_l2"][:N] ** 2, rtol=1e-12)
        # at k = 0 the optimum has no pre-time part: ‖X0 - X^s(0)‖² = (E X0 - x̄)² + Var X0 + Σ
        assert f["state_l2"].iloc[0] ** 2 == pytest.approx(
            (0.5 - s.state_mean[0]) ** 2 + 0.09 + s.state_covariance[0, 0], rel=1e-12)
    pb = d.probability_bound(sol, 0.1)
    np.testing.assert_allclose(pb["probability"], np.minimum(1, f["state_l2"] ** 2 / 0.01))


@pytest.mark.parametrize("make, horizons, eps", [(generalized_scalar, (10, 20, 40), 0.05),
                                                 (st.examples.cstr, (20, 40, 80), 0.05),
                                                 (generalized_planar, (10, 30), 0.1)])
def test_the_measured_count_is_below_the_certified_bound(make, horizons, eps):
    p = make()
    d = st.dissipativity(p)
    bounds = []
    for N in horizons:
        sol = st.solve(p, N)
        count = int((d.distance(sol)["state_l2"] > eps).sum())
        bound = d.bound(sol, eps)
        rot = d.rotated(sol)
        assert bound == int(np.floor(rot["augmented"].sum() / (d.alpha * eps ** 2) * (1 + 1e-12))) + 1
        assert count <= bound
        joint = int((rot["deviation"] > eps ** 2).sum())  # ‖δz(k)‖ > eps, k < N
        assert joint * d.alpha * eps ** 2 <= rot["augmented"].sum() * (1 + 1e-12)
        bounds.append(bound)
    # the supply converges with N: a bound independent of the horizon
    assert max(bounds) <= 1.05 * min(bounds)


def test_the_l2_turnpike_decays_at_the_closed_loop_spectral_radius(scalar):
    # without a variance penalty mean and fluctuation share the closed loop A - BK
    plain = scalar.replace(variance=())
    s = st.stationary(plain)
    rho = abs(float(s.closed_loop[0, 0]))
    tp = st.turnpike(st.sweep(plain, range(10, 41, 10), progress=False), s, eps=1e-3, metric="l2")
    assert tp.metric == "l2" and tp.rate.turnpike
    assert tp.rate.q == pytest.approx(rho, rel=0.03)
    # with one, the fluctuation decays at A - BK (K of Q̃ = Q + 0.7) and the mean at A - BK_m, the
    # closed loop of the LQR gain of (Q, R, S): the slower one sets the rate
    s = st.stationary(scalar)
    _, _, Km, _, _ = reference_pair(plain)
    rho_fl, rho_mean = abs(float(s.closed_loop[0, 0])), abs(1.2 - float(Km[0, 0]))
    assert rho_mean > 1.2 * rho_fl
    sw = st.sweep(scalar, range(10, 41, 10), progress=False)
    tp = st.turnpike(sw, s, eps=1e-3, metric="l2")
    assert tp.rate.q == pytest.approx(max(rho_fl, rho_mean), rel=0.03)
    d = st.dissipativity(scalar)
    f = d.distance(sw[40])
    np.testing.assert_allclose(tp.distances.query("N == 40")["distance"], f["l2"], rtol=1e-12)
    # per variable: the states' and inputs' squared L² distances add up to the joint one
    by = tp.by_variable.query("N == 40 and k < 40").groupby("k")["distance"].apply(lambda v: np.sum(v ** 2))
    np.testing.assert_allclose(by.to_numpy(), f["l2"][:40] ** 2, rtol=1e-12)

    cstr = st.examples.cstr()
    rho = max(abs(np.linalg.eigvals(st.stationary(cstr).closed_loop)))  # K = 0: 0.88
    tp = st.turnpike(st.sweep(cstr, range(10, 81, 10), progress=False), eps=0.05, metric="l2")
    assert tp.rate.q == pytest.approx(rho, rel=0.03)
    later = tp.counts.set_index("N")["count"].loc[40:]
    assert later.max() - later.min() <= 1


# --- verdicts -------------------------------------------------------------------------------------

def test_verdicts():
    d = st.dissipativity(st.examples.cstr())
    assert d.strict and d.alpha > 0 and d.applies and d.reason == ""
    assert np.linalg.eigvalsh(d.lyapunov[0]).max() > 0  # Q = 0: strict only through the Lyapunov term

    p = st.examples.scalar_noise().replace(chance=())
    d = st.dissipativity(p)
    assert not d.strict and d.alpha is None and d.applies
    assert "λ = 2" in d.reason
    sol = st.solve(p, 12)
    with pytest.raises(st.ProblemError, match="not strictly dissipative"):
        d.bound(sol, 0.1)
    # u ≡ 0: the rotated cost is E[δu²] = K² Var X^s = 0.75 per step while δx grows like 2^k
    rot = d.rotated(sol)
    np.testing.assert_allclose(rot["rotated"], 0.75, rtol=1e-9)
    l2 = d.distance(sol)["state_l2"].to_numpy()
    assert l2[-1] / l2[-2] == pytest.approx(2.0, rel=1e-3)


def test_a_binding_stationary_constraint_is_reported():
    p = st.examples.scalar_noise(-1.7, 1.7)
    d = st.dissipativity(p)
    assert d.stationary.active and not d.applies and "bind" in d.reason
    assert d.reference.active == [] and d.reference.gain[0, 0] == pytest.approx(1.5)
    sol = st.solve(p, 10)
    with pytest.raises(st.ProblemError, match="bind at the stationary optimum"):
        d.bound(sol, 0.1)
    # the identity still holds against the unconstrained pair, and the distance is to the real turnpike
    xbar, ubar, K, Sigma, _ = reference_pair(p.replace(chance=()))
    form, _ = deviation_form(sol, xbar, ubar, K, Sigma)
    np.testing.assert_allclose(d.rotated(sol)["rotated"], form, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.distance(sol)["l2"], st.l2_distance(sol, d.stationary)["l2"])


def test_bad_input():
    p = st.examples.cstr()
    d = st.dissipativity(p)
    with pytest.raises(st.ProblemError, match="problem"):
        st.dissipativity("cstr")
    with pytest.raises(st.ProblemError, match="different problem"):
        d.rotated(st.solve(st.examples.cstr_variance(), 5))
    with pytest.raises(st.ProblemError, match="eps"):
        d.bound(st.solve(p, 5), 0.0)
    with pytest.raises(st.ProblemError, match="stationary"):
        st.dissipativity(p, st.stationary(st.examples.cstr_variance()))
    with pytest.raises(st.ProblemError, match="metric"):
        st.turnpike([st.solve(p, 5)], metric="L2")


def test_the_dissipation_figure_draws_the_frames():
    p = st.examples.cstr()
    d, sol = st.dissipativity(p), st.solve(p, 15)
    ax = plotting.dissipation(d, sol)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["rotated cost"].get_ydata(), d.rotated(sol)["rotated"])
    storage = [ln for name, ln in lines.items() if name.startswith("storage")]
    np.testing.assert_allclose(storage[0].get_ydata(), d.storage(sol)["storage"])
    assert len(storage[0].get_xdata()) == 16
    with pytest.raises(st.ProblemError, match="Dissipativity"):
        plotting.dissipation("d", sol)


def test_turnpike_counts_carry_the_certified_bound_and_the_plot_draws_it():
    p = st.examples.cstr()
    sols = {N: st.solve(p, N) for N in (20, 40)}
    tp = st.turnpike(sols, eps=0.05, metric="l2")
    d = st.dissipativity(p)
    for row in tp.counts.itertuples():
        assert row.count <= row.certified_bound == d.bound(sols[row.N], 0.05)
        # the count itself, from the distance of the coupled process independently of turnpike()
        assert row.count == int((d.distance(sols[row.N])["l2"] > 0.05).sum())
    ax = st.plotting.turnpike_count(tp.counts)
    assert len(ax.lines) == 2 and "certified bound" in [t.get_text() for t in ax.get_legend().get_texts()]
    # no certificate: not strictly dissipative (the mode λ = 2 of Example 1 is invisible to its cost)
    q = st.examples.scalar_noise().replace(chance=())
    with pytest.warns(RateFitWarning, match="single horizon"):
        tq = st.turnpike({10: st.solve(q, 10)}, eps=0.05, metric="l2")
    assert tq.counts["certified_bound"].isna().all()
