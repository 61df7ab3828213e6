"""Turnpike measures: bounded counts where there is a turnpike (rates against the closed-loop
eigenvalues computed here), a growing count where there is none (against the analytic 4^k
variance), coefficient distances against Monte Carlo on shared germs, and the fixed-noise
experiment against a re-simulation of the real system."""

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
from conftest import lqr

import stochtp as st

CSTR_A = np.array([[0.76, 0.0], [0.12, 0.88]])


@pytest.fixture(scope="module")
def example1_sweep():
    return st.sweep(st.examples.scalar_noise(), range(10, 61, 10))


@pytest.fixture(scope="module")
def cstr_sweep():
    return st.sweep(st.examples.cstr(), range(10, 81, 10))


def test_example1_counts_are_bounded_and_the_rate_is_the_closed_loop_eigenvalue(example1_sweep, scalar_noise):
    K, _ = lqr(np.array([[2.0]]), np.array([[1.0]]), np.zeros((1, 1)), np.eye(1))
    rho = abs(2.0 - K[0, 0])  # 0.5
    tp = st.turnpike(example1_sweep, st.stationary(scalar_noise), eps=1e-3)
    counts = tp.counts.set_index("N")["count"]
    assert list(tp.distances.columns) == ["N", "k", "distance"]
    assert list(tp.counts.columns) == ["N", "count", "steps"]
    assert (tp.counts["steps"] == tp.counts["N"] + 1).all()
    later = counts.loc[20:]
    assert later.max() - later.min() <= 1 and later.max() < 21
    assert tp.rate.turnpike and tp.rate.q == pytest.approx(rho, abs=0.05) and tp.rate.growth < 2
    d = tp.distances
    assert (d["distance"] <= tp.rate.C * (tp.rate.q ** d["k"] + tp.rate.q ** (d["N"] - d["k"])) * (1 + 1e-12)).all()
    # the middle of N = 60 sits on N(0, 1/3) with u = -1.5 x
    mid = tp.by_variable.query("N == 60 and k == 30").set_index("variable")["distance"]
    assert mid.max() < 1e-7
    # at k = N the variance is at the constraint's edge 4/9: distance |4/9 - 1/3|
    end = tp.distances.query("N == 60 and k == 60")["distance"].iloc[0]
    assert end == pytest.approx(4 / 9 - 1 / 3, rel=1e-6)


def test_cstr_counts_are_bounded_and_the_rate_is_the_slow_mode(cstr_sweep, cstr):
    rho = max(abs(np.linalg.eigvals(CSTR_A)))  # K = 0: open loop, 0.88
    tp = st.turnpike(cstr_sweep, st.stationary(cstr), eps=0.05)
    counts = tp.counts.set_index("N")["count"]
    later = counts.loc[50:]
    assert later.max() - later.min() <= 1 and later.max() < 51
    assert tp.rate.q == pytest.approx(rho, abs=0.03)
    w2 = st.turnpike(cstr_sweep, st.stationary(cstr), eps=0.05, metric="wasserstein2")
    assert w2.metric == "wasserstein2"
    later = w2.counts.set_index("N")["count"].loc[50:]
    assert later.max() - later.min() <= 1 and later.max() < 51


def test_without_its_chance_constraint_example1_has_no_turnpike():
    p = st.examples.scalar_noise().replace(chance=())
    s = st.stationary(p)
    assert s.gain[0, 0] == pytest.approx(1.5) and s.active == []
    horizons = [10, 15, 20, 25, 30]
    sw = st.sweep(p, horizons)
    # the finite-horizon optimum is u ≡ 0: Var x(k) = 4^k Var x0 + 0.25 (4^k - 1) / 3
    k = np.arange(21)
    var_ref = 4.0 ** k * (0.8 ** 2 / 12) + 0.25 * (4.0 ** k - 1) / 3
    np.testing.assert_allclose(sw[20].state_variance[:, 0], var_ref, rtol=1e-7)
    assert np.abs(sw[20].U).max() < 1e-8
    tp = st.turnpike(sw, s, eps=1e-3)
    counts = tp.counts.set_index("N")["count"]
    assert counts.is_monotonic_increasing and counts.is_unique
    assert (counts >= counts.index - 1).all()  # nearly every step is away from the turnpike
    # the symmetric bound fits the growth only with a constant that explodes with N
    assert not tp.rate.turnpike and tp.rate.growth > 1e6


def test_a_rate_from_a_single_horizon_warns_and_keeps_the_fit(example1_sweep, scalar_noise):
    from stochtp.turnpike import RateFitWarning, fit_rate

    s = st.stationary(scalar_noise)
    with pytest.warns(RateFitWarning, match="several horizons") as caught:
        one = st.turnpike({40: example1_sweep[40]}, s, eps=1e-3)
    assert len(caught) == 1 and issubclass(RateFitWarning, UserWarning)
    assert caught[0].filename == __file__  # reported at the caller, not inside stochtp
    assert one.rate == fit_rate(one.distances) and 0 < one.rate.q < 1
    assert one.counts["N"].tolist() == [40]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RateFitWarning)
        several = st.turnpike({N: example1_sweep[N] for N in (20, 40)}, s, eps=1e-3)
    assert several.rate.depths > 0


def test_gaussian_w2_against_the_commuting_closed_form():
    from stochtp.metrics import gaussian_w2

    m1, m2 = np.array([0.0, 1.0]), np.array([0.5, -1.0])
    C1, C2 = np.diag([1.0, 4.0]), np.diag([0.25, 1.0])
    ref = np.sqrt(np.sum((m1 - m2) ** 2) + np.sum((np.sqrt(np.diag(C1)) - np.sqrt(np.diag(C2))) ** 2))
    assert gaussian_w2(m1, C1, m2, C2) == pytest.approx(ref, rel=1e-12)
    # a rotated pair: W2 is invariant under a common rotation
    R = sla.expm(np.array([[0.0, -0.7], [0.7, 0.0]]))
    assert gaussian_w2(R @ m1, R @ C1 @ R.T, R @ m2, R @ C2 @ R.T) == pytest.approx(ref, rel=1e-10)


def test_coefficient_distance_is_the_pathwise_l2_distance(scalar_noise):
    a, b = st.solve(scalar_noise, 20), st.solve(scalar_noise, 40)
    d = st.coefficient_distance(a, b)
    assert list(d.columns) == ["k", "variable", "distance"]
    x = d.query("variable == 'x'").set_index("k")["distance"]
    assert x.loc[10] < 1e-3 and x.loc[20] > 0.1  # together on the turnpike, apart at a's end
    # Monte Carlo on shared germs: the RMS of X_a(k) - X_b(k) realised on the same draws
    rng = np.random.default_rng(8)
    n = 40_000
    germs = [g.family.sample(n, rng) for g in b.lifting.germs]
    phi_b = b.lifting.germ_values(germs)
    phi_a = a.lifting.germ_values(germs[:len(a.lifting.germs)])
    for k in (5, 15, 20):
        diff = phi_a @ a.X[k, 0] - phi_b @ b.X[k, 0]
        rms = np.sqrt(np.mean(diff ** 2))
        se = np.std(diff ** 2) / np.sqrt(n) / (2 * max(rms, 1e-12))
        assert abs(rms - x.loc[k]) < 5 * se + 1e-9
    assert d.attrs["l2"] == pytest.approx(np.sqrt((d["distance"] ** 2).sum()))
    with pytest.raises(st.ProblemError, match="do not share"):
        st.coefficient_distance(a, st.solve(scalar_noise.replace(x0=[st.Uniform(0.5, 1.5)]), 20))
    with pytest.raises(st.ProblemError, match="Solution"):
        st.coefficient_distance(a, "b")


def test_fixed_noise_experiment_replays_one_noise_sequence(cstr, cstr_sweep):
    f = st.fixed_noise_experiment(cstr, [40, 60, 80], 3, seed=1, solutions=cstr_sweep)
    assert list(f.columns) == ["N", "run", "k", "variable", "value"]
    w = np.asarray(f.attrs["noise"])
    x0 = np.asarray(f.attrs["x0"])
    assert w.shape == (80, 2) and x0.shape == (3, 2)
    assert np.all(np.abs(w) <= 0.1)
    # re-simulate the real system with the recorded inputs and noise
    B = np.array([0.005, -0.005])
    for N, run in ((40, 0), (80, 2)):
        tr = f.query("N == @N and run == @run").pivot(index="k", columns="variable", values="value")
        x = x0[run].copy()
        for k in range(N):
            np.testing.assert_allclose(tr.loc[k, ["xA", "xB"]].to_numpy(float), x, rtol=1e-10, atol=1e-12)
            x = CSTR_A @ x + B * tr.loc[k, "u"] + w[k]
    # the input is deterministic (K = 0), so two initial states of one horizon stay A^k apart
    tr = f.query("N == 80").pivot(index="k", columns=["run", "variable"], values="value")
    for k in (0, 10, 40):
        gap = tr.loc[k, 0][["xA", "xB"]].to_numpy(float) - tr.loc[k, 1][["xA", "xB"]].to_numpy(float)
        np.testing.assert_allclose(gap, np.linalg.matrix_power(CSTR_A, k) @ (x0[0] - x0[1]), atol=1e-9)
    # different initial states and horizons meet on one noise-driven orbit in the middle
    xb = f.query("variable == 'xB'").pivot(index="k", columns=["N", "run"], values="value")
    spread = np.ptp(xb.loc[:40].to_numpy(), axis=1)
    assert spread[30] < 0.1 * spread[0]
    zipped = st.fixed_noise_experiment(cstr, [40, 60], [[0.5, 0.8], [0.4, 0.9]], seed=1, pairing="zip",
                                       solutions=cstr_sweep)
    assert sorted(zipped.groupby(["N", "run"]).groups) == [(40, 0), (60, 1)]
    np.testing.assert_array_equal(np.asarray(zipped.attrs["noise"]), w[:60])


def test_bad_turnpike_inputs(example1_sweep, scalar_noise, cstr):
    s = st.stationary(scalar_noise)
    for eps in (0, -1e-3, float("nan"), "1e-3", True):
        with pytest.raises(st.ProblemError, match="eps"):
            st.turnpike(example1_sweep, s, eps=eps)
    with pytest.raises(st.ProblemError, match="metric"):
        st.turnpike(example1_sweep, s, metric="kl")
    with pytest.raises(st.ProblemError, match="sweep"):
        st.turnpike(42, s)
    with pytest.raises(st.ProblemError, match="sweep"):
        st.turnpike({}, s)
    gridded = st.sweep(scalar_noise, [6], grid={"prob": [0.7, 0.8]}, progress=False)
    with pytest.raises(st.ProblemError, match="grid"):
        st.turnpike(gridded, s)
    with pytest.raises(st.ProblemError, match="different problems"):
        st.turnpike([example1_sweep[10], st.solve(scalar_noise.replace(R=2.0), 20)], s)
    with pytest.raises(st.ProblemError, match="variables"):
        st.turnpike(example1_sweep, st.stationary(cstr))
    with pytest.raises(st.ProblemError, match="stationary"):
        st.turnpike(example1_sweep, "stationary")
    with pytest.raises(st.ProblemError, match="pairing"):
        st.fixed_noise_experiment(cstr, [10], 1, pairing="all")
    with pytest.raises(st.ProblemError, match="one initial state per horizon"):
        st.fixed_noise_experiment(cstr, [10, 20], 3, pairing="zip")
    with pytest.raises(st.ProblemError, match="x0s"):
        st.fixed_noise_experiment(cstr, [10], np.zeros((2, 3)))
    with pytest.raises(st.ProblemError, match="x0s"):
        st.fixed_noise_experiment(cstr, [10], 0)
    with pytest.raises(st.ProblemError, match="horizons"):
        st.fixed_noise_experiment(cstr, [], 1)
    with pytest.raises(st.ProblemError, match="problem"):
        st.fixed_noise_experiment("cstr", [10], 1)
