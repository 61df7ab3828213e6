"""Closed-loop stochastic MPC: checked against the open-loop PCE solution, an independent
receding-horizon Riccati loop, the analytic stationary cost of the CSTR, and direct counts."""

import importlib
from concurrent.futures import ProcessPoolExecutor
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import scipy.linalg as sla

import stochtp as st

FOUR_TANK_X0 = [0.8, 0.5, 0.5, 0.5]


def _deterministic(problem, x):
    return problem.replace(x0=[st.Deterministic(float(v)) for v in x])


def _finite_horizon_gain(A, B, Q, R, Qf, N):
    """First gain K_0 of the finite-horizon LQ problem (backward Riccati recursion, numpy)."""
    P = Qf
    K = None
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return K


def _cstr_stationary():
    """The CSTR's optimal stationary pair, independently: the deterministic steady state
    min q'x + 0.1u² + r'u s.t. x = Ax + Bu, no fluctuation feedback (Q̃ = 0, R̃ = 0.1 ≻ 0
    so K = 0), and the open-loop Lyapunov covariance of the uniform noise."""
    P = st.examples.cstr()
    G = np.linalg.solve(np.eye(2) - P.A, P.B)          # x̄ = G ū
    lin = P.q @ G + P.r
    u = -lin / (2 * P.R[0, 0])
    x = G @ u
    W = np.diag([0.2 ** 2 / 12] * 2)                    # Var U[-0.1, 0.1]
    Sigma = sla.solve_discrete_lyapunov(P.A, W)
    cost = float(x @ P.q + u @ P.r + u @ P.R @ u + np.trace(P.Q @ Sigma))
    cov = np.zeros((3, 3))
    cov[:2, :2] = Sigma
    moments = pd.DataFrame({"variable": ["xA", "xB", "u"], "mean": [*x, *u],
                            "variance": [Sigma[0, 0], Sigma[1, 1], 0.0]})
    return SimpleNamespace(mean=np.concatenate([x, u]), covariance=cov, stage_cost=cost, moments=moments), Sigma


@pytest.mark.parametrize("screen, method", [(True, "pce"), (False, "pce"), (False, "moment"), (True, "auto"),
                                            (False, "auto"), (False, "conic")])
@pytest.mark.parametrize("name", ["scalar_noise", "four_tank"])
def test_first_input_equals_open_loop_solution(name, screen, method):
    problem = getattr(st.examples, name)()
    x = [1.3] if name == "scalar_noise" else FOUR_TANK_X0
    open_loop = st.solve(_deterministic(problem, x), 10, method="pce")
    cl = st.mpc(problem, 10, 1, x0=x, progress=False, screen=screen, method=method)
    np.testing.assert_allclose(cl.inputs[0, 0], open_loop.U[0, :, 0], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(cl.states[0, 1], problem.A @ np.asarray(x) + problem.B @ cl.inputs[0, 0]
                               + problem.E @ cl.noise[0, 0], rtol=1e-10)


@pytest.mark.parametrize("screen", [True, False])
def test_noise_free_closed_loop_is_deterministic_mpc(screen):
    # four tanks without noise: the ±2 chance constraints stay inactive from (1, 1, 1, 1)
    problem = st.examples.four_tank().replace(w=[st.Deterministic(0.0)] * 4)
    N, steps = 10, 12
    cl = st.mpc(problem, N, steps, runs=2, seed=0, progress=False, screen=screen)
    K = _finite_horizon_gain(problem.A, problem.B, problem.Q, problem.R, problem.Qf, N)
    x = np.ones(4)
    for k in range(steps):
        u = -K @ x
        np.testing.assert_allclose(cl.inputs[:, k], np.tile(u, (2, 1)), rtol=1e-6, atol=1e-8)
        x = problem.A @ x + problem.B @ u
        np.testing.assert_allclose(cl.states[:, k + 1], np.tile(x, (2, 1)), rtol=1e-6, atol=1e-8)
    assert (cl.path == (0 if screen else 1)).all()


def test_explicit_screening_agrees_with_the_nlp_where_constraints_bind():
    # x1 ≤ 1 binds in some steps and not in others, so both paths are taken
    problem = st.examples.four_tank().replace(chance=[st.Chance(state="x1", upper=1.0, prob=0.9)])
    a = st.mpc(problem, 10, 15, runs=3, seed=2, x0=FOUR_TANK_X0, progress=False, screen=True)
    b = st.mpc(problem, 10, 15, runs=3, seed=2, x0=FOUR_TANK_X0, progress=False, screen=False)
    assert (a.path == 0).any() and (a.path == 1).any()
    np.testing.assert_allclose(a.states, b.states, atol=1e-6)
    np.testing.assert_array_equal(a.noise, b.noise)


def test_results_do_not_depend_on_the_lockstep_blocks(monkeypatch):

    mpc_module = importlib.import_module("stochtp.mpc.runner")
    problem = st.examples.four_tank().replace(chance=[st.Chance(state="x1", upper=1.0, prob=0.9)])
    kw = dict(runs=5, seed=9, x0=[st.Uniform(0.5, 0.9)] + [st.Uniform(0.0, 0.5)] * 3, progress=False)
    whole = st.mpc(problem, 10, 6, **kw)
    monkeypatch.setattr(mpc_module, "_LOCKSTEP", 2)
    blocks = st.mpc(problem, 10, 6, **kw)
    assert (whole.path == 1).any() and (whole.path == 0).any()
    np.testing.assert_array_equal(whole.states, blocks.states)
    np.testing.assert_array_equal(whole.path, blocks.path)


@pytest.mark.parametrize("method", ["pce", "moment"])
def test_nlp_is_built_once_and_re_solved(monkeypatch, method):
    from stochtp.transcribe import moment, pce

    calls = []
    for cls in (pce.PCETranscription, moment.MomentTranscription):
        original = cls.__init__

        def counting(self, problem, N, *a, _original=original, _cls=cls, **kw):
            calls.append((_cls.__name__, N))
            _original(self, problem, N, *a, **kw)

        monkeypatch.setattr(cls, "__init__", counting)
    cl = st.mpc(st.examples.scalar_noise(), 8, 6, runs=3, seed=4, progress=False, screen=False, method=method)
    name = {"pce": "PCETranscription", "moment": "MomentTranscription"}[method]
    assert calls == [(name, 8)]             # one build for 3 runs × 6 steps
    assert cl.stats.builds == 1 and (cl.path == 1).all() and len(cl.failures) == 0


def test_cstr_closed_loop_cost_approaches_the_stationary_stage_cost():
    stationary, Sigma = _cstr_stationary()
    x_bar = stationary.mean[:2]
    gaps, halves = {}, {}
    for N in (3, 10, 40):
        cl = st.mpc(st.examples.cstr(), N, 150, runs=400, seed=11, x0=x_bar, progress=False)
        cmp = cl.compare(stationary, burn_in=30).cost.iloc[0]
        gaps[N] = abs(cmp["gap"])
        halves[N] = (cmp["ci_high"] - cmp["ci_low"]) / 2
        assert cmp["stationary"] == pytest.approx(stationary.stage_cost)
    # short horizons leave the turnpike too early: the gap is significant; long ones are within the CI
    assert gaps[3] > halves[3]
    assert gaps[40] < halves[40]
    assert gaps[40] < gaps[10] < gaps[3]
    # the distribution settles on the stationary one: W2 from sqrt(tr Σ) (a point mass at x̄) to ~0
    d = cl.compare(stationary).distance
    assert d.loc[0, "wasserstein2"] == pytest.approx(np.sqrt(np.trace(Sigma)), rel=1e-6)
    late = d[d["k"] >= 60]["wasserstein2"]
    assert late.max() < 0.15 * np.sqrt(np.trace(Sigma))


def test_violation_frequencies_next_to_the_promised_probability():
    problem = st.examples.scalar_noise()
    cl = st.mpc(problem, 8, 10, runs=30, seed=5, progress=False)
    v = cl.violations()
    assert list(v.columns) == ["constraint", "label", "k", "runs", "violations", "frequency", "ci_low", "ci_high",
                               "prob"]
    np.testing.assert_allclose(v["prob"], 0.8)
    assert list(v["k"]) == list(range(11))           # a state constraint: k = 0..steps
    # direct count from the trajectories frame
    x = cl.trajectories.query("variable == 'x'")
    direct = x.assign(bad=(x["value"] < -2) | (x["value"] > 2)).groupby("k")["bad"].mean()
    np.testing.assert_allclose(v.set_index("k")["frequency"], direct.reindex(v["k"]).to_numpy())
    assert (v["ci_low"] <= v["frequency"]).all() and (v["frequency"] <= v["ci_high"]).all()
    # the tightened OCP guarantees P[violation | x(k-1)] ≤ 0.2, so no step may be significantly above
    assert (v["ci_low"] <= 1 - v["prob"]).all()


def test_infeasible_measured_state_is_recorded_and_other_runs_kept():
    problem = st.examples.scalar_noise()
    cl = st.mpc(problem, 6, 8, runs=12, seed=7, x0=[st.Uniform(1.0, 2.6)], progress=False, settings=st.Settings(mpc={"soften": None}))
    x = cl.states[:, :, 0]
    # a deterministic state outside [-2, 2] is the only way the OCP of this problem is infeasible
    expected = set()
    for run in range(cl.runs):
        outside = np.flatnonzero(np.abs(x[run]) > 2)
        if outside.size:
            expected.add((run, int(outside[0])))
    got = set(zip(cl.failures["run"], cl.failures["k"], strict=True))
    assert got == expected and len(got) >= 2
    assert set(cl.failures["status"]) == {"infeasible_initial"}
    assert set(cl.failures["error"]) == {"InfeasibleError"}
    ok = ~np.isin(np.arange(cl.runs), cl.failures["run"])
    assert ok.sum() >= 2 and np.isfinite(cl.inputs[ok]).all()
    assert cl.summary.loc[0, "completed"] == ok.sum() and cl.summary.loc[0, "runs"] == cl.runs
    for run, k in got:
        assert np.isnan(cl.inputs[run, k:]).all() and np.isfinite(cl.inputs[run, :k]).all()
    assert cl.softened.empty and not (cl.path == 2).any()


def test_measured_state_outside_a_state_constraint_is_softened_by_default():
    # the same runs as above: by default the steps that stopped them are softened instead
    problem = st.examples.scalar_noise()
    kw = dict(runs=12, seed=7, x0=[st.Uniform(1.0, 2.6)], progress=False)
    stopped = st.mpc(problem, 6, 8, settings=st.Settings(mpc={"soften": None}), **kw)
    cl = st.mpc(problem, 6, 8, **kw)
    assert cl.failures.empty and cl.completed.all() and cl.stats.soften == 1e4
    first = set(zip(stopped.failures["run"], stopped.failures["k"], strict=True))
    got = set(zip(cl.softened["run"], cl.softened["k"], strict=True))
    assert first <= got
    assert set(cl.softened["status"]) == {"infeasible_initial"}
    assert (cl.softened["constraint"] == 0).all() and (cl.softened["step"] == 0).all()
    # a softened step is exactly a measured state beyond |x| <= 2
    x = cl.states[:, :-1, 0]
    np.testing.assert_array_equal(cl.path == 2, np.abs(x) > 2)
    # each run is identical to its stopped counterpart up to the step where that one stopped
    for run, k in first:
        np.testing.assert_array_equal(cl.states[run, :k + 1], stopped.states[run, :k + 1])
    assert cl.summary.loc[0, "softened"] == len(cl.softened) == int((cl.path == 2).sum())


def test_a_softened_step_reports_how_far_the_measured_state_violates_each_constraint():
    # measured states beyond |x| <= 2: the softened SOCP leaves the measured state's own constraint out
    # (no input changes it), so its slacks stay small; the violation is read off the state itself
    problem = st.examples.scalar_noise()
    cl = st.mpc(problem, 6, 8, runs=12, seed=7, x0=[st.Uniform(1.0, 2.6)], progress=False)
    sv, detail = cl.softened, cl.softening
    assert len(sv) > 3 and len(detail) == len(sv) * len(problem.chance)  # one constraint
    x = cl.states[sv["run"].to_numpy(), sv["k"].to_numpy(), 0]
    assert (np.abs(x) > 2).all()
    np.testing.assert_allclose(sv["violation"], np.abs(x) - 2.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(detail["measured"], x, rtol=0, atol=0)
    np.testing.assert_allclose(detail["violation"], np.abs(x) - 2.0, rtol=0, atol=1e-12)
    assert (detail["label"] == problem.chance_rows[0].label).all()
    assert sv["violation"].max() > 0.1 and sv["violation"].max() > 1e3 * sv["slack"].max()
    assert (sv["slack_sum"] >= sv["slack"]).all() and (detail["slack"] <= detail["slack_sum"]).all()
    np.testing.assert_allclose(sv["slack_sum"], detail.groupby(["run", "k"])["slack_sum"].sum().to_numpy())


def test_the_softening_used_shows_in_the_slacks_when_the_constraint_cannot_be_met_later():
    # x+ = 2x + u + w with |u| <= 0.5 and |x| <= 2: from x = 1.9 no input keeps the mean within the
    # tightened bound, so the softened solve must use its slacks on later steps
    p = st.StochasticLQ(2.0, 1.0, x0=[1.9], w=[st.Normal(0, 0.1)], R=1.0,
                        chance=[st.Chance(state=0, lower=-2, upper=2, prob=0.8),
                                st.Chance(input=0, lower=-0.5, upper=0.5, prob=0.8)])
    cl = st.mpc(p, 6, 1, runs=1, seed=0, x0=[1.9], progress=False)
    row = cl.softened.iloc[0]
    assert cl.path[0, 0] == 2 and row["violation"] == 0.0  # inside its bounds, but doomed
    detail = cl.softening.set_index("constraint")
    assert np.isnan(detail.loc[1, "measured"]) and np.isnan(detail.loc[1, "violation"])
    assert detail.loc[0, "measured"] == 1.9 and detail.loc[0, "violation"] == 0.0
    # x(1) = 3.8 + u(0) + w with std 0.1 and λ = 3 (Cantelli, 0.1 a side): E x(1) + 0.3 ≤ 2 + t_x needs
    # t_x ≥ 2.1 + u(0), and u(0) ≥ -0.5 - t_u, so the slacks of x(1) and u(0) add up to at least 1.6
    assert row["slack_sum"] >= 1.6 - 1e-6 and row["slack"] <= row["slack_sum"]
    assert detail["slack_sum"].sum() == pytest.approx(row["slack_sum"], rel=1e-12)


def test_reproducible_by_seed_across_executors():
    problem = st.examples.four_tank()
    kw = dict(runs=6, seed=123, x0=st.examples.FOUR_TANK_MPC["x0"], progress=False)
    serial = st.mpc(problem, 10, 5, **kw)
    with ProcessPoolExecutor(max_workers=2) as pool:
        parallel = st.mpc(problem, 10, 5, executor=pool, chunks=3, **kw)
    np.testing.assert_array_equal(serial.states, parallel.states)
    np.testing.assert_array_equal(serial.inputs, parallel.inputs)
    assert 1 <= parallel.stats.builds <= 2 and serial.stats.builds == 1  # once per worker process
    again = st.mpc(problem, 10, 5, **{**kw, "seed": np.random.SeedSequence(123)})
    np.testing.assert_array_equal(again.states, serial.states)   # an int seed is its SeedSequence
    other = st.mpc(problem, 10, 5, **{**kw, "seed": 124})
    assert not np.allclose(other.states, serial.states)
    # each run drew its own initial state from U[-1, 1]
    x0 = serial.states[:, 0]
    assert np.all(np.abs(x0) <= 1) and np.unique(x0[:, 0]).size == 6
    traj = serial.trajectories
    np.testing.assert_array_equal(
        traj.query("variable == 'u2'").pivot(index="run", columns="k", values="value").to_numpy(),
        serial.inputs[:, :, 1])


def test_initial_states_follow_the_given_law():
    mean, cov = np.array([0.3, -0.2]), np.array([[0.04, 0.01], [0.01, 0.09]])
    cl = st.mpc(st.examples.cstr(), 5, 1, runs=2000, seed=8, x0=st.MultivariateNormal(mean, cov),
                progress=False)
    x0 = cl.states[:, 0]
    se = np.sqrt(np.diag(cov) / x0.shape[0])
    assert np.all(np.abs(x0.mean(axis=0) - mean) < 4 * se)
    # sample covariance: each entry within 4 standard errors (Wishart: Var s_ij = (σ_ij² + σ_ii σ_jj) / n)
    se_cov = np.sqrt((cov ** 2 + np.outer(np.diag(cov), np.diag(cov))) / x0.shape[0])
    assert np.all(np.abs(np.cov(x0, rowvar=False) - cov) < 4 * se_cov)
    # a fixed x0 is the same in every run
    fixed = st.mpc(st.examples.cstr(), 5, 1, runs=3, seed=8, x0=mean, progress=False)
    np.testing.assert_array_equal(fixed.states[:, 0], np.tile(mean, (3, 1)))


def test_compare_against_independent_stationary():
    stationary, Sigma = _cstr_stationary()
    cl = st.mpc(st.examples.cstr(), 20, 30, runs=50, seed=1, x0=stationary.mean[:2], progress=False)
    cmp = cl.compare(stationary)
    mom = cmp.moments.query("variable == 'xB' and k == 30").iloc[0]
    Xk = cl.states[:, 30, 1]
    assert mom["mean"] == pytest.approx(Xk.mean()) and mom["variance"] == pytest.approx(Xk.var(ddof=1))
    assert mom["stationary_variance"] == pytest.approx(Sigma[1, 1])
    # at k = 0 every run sits at x̄ and applies the same u(0) (N = 20: not yet ū): a point mass
    # against the stationary law, W2² = tr Σ + (u(0) - ū)²
    du = cl.inputs[0, 0, 0] - stationary.mean[2]
    assert np.all(cl.inputs[:, 0, 0] == cl.inputs[0, 0, 0]) and abs(du) > 1e-3
    d0 = cmp.distance.iloc[0]
    assert d0["moments"] == pytest.approx(max(Sigma.diagonal().max(), abs(du)), rel=1e-9)
    assert d0["wasserstein2"] == pytest.approx(np.sqrt(np.trace(Sigma) + du ** 2), rel=1e-9)
    fig = st.plotting.closed_loop_trajectories(cl, stationary=stationary, variables=["xB", "u"])
    assert len(fig.axes) == 3
    assert fig.axes[-1].get_lines()[0].get_ydata()[5] == pytest.approx(cmp.distance.loc[5, "wasserstein2"])


def test_compare_defaults_to_st_stationary():
    independent, _ = _cstr_stationary()
    cl = st.mpc(st.examples.cstr(), 20, 30, runs=20, seed=3, progress=False)
    default, given = cl.compare(burn_in=10), cl.compare(independent, burn_in=10)
    assert default.cost.loc[0, "stationary"] == pytest.approx(independent.stage_cost, rel=1e-9)
    np.testing.assert_allclose(default.distance["wasserstein2"], given.distance["wasserstein2"], rtol=1e-6)


def test_bad_inputs():
    p = st.examples.scalar_noise()
    with pytest.raises(st.ProblemError, match="steps"):
        st.mpc(p, 5, 0, progress=False)
    with pytest.raises(st.ProblemError, match="steps"):
        st.mpc(p, 5, 2.5, progress=False)
    with pytest.raises(st.ProblemError, match="runs"):
        st.mpc(p, 5, 3, runs=0, progress=False)
    with pytest.raises(st.ProblemError, match="N"):
        st.mpc(p, 0, 3, progress=False)
    with pytest.raises(st.ProblemError, match="problem"):
        st.mpc("cstr", 5, 3, progress=False)
    with pytest.raises(st.ProblemError, match="x0"):
        st.mpc(p, 5, 3, x0=[1.0, 2.0], progress=False)
    with pytest.raises(st.ProblemError, match="x0"):
        st.mpc(st.examples.cstr(), 5, 3, x0=[np.nan, 0.0], progress=False)
    with pytest.raises(st.ProblemError, match="x0"):
        st.mpc(st.examples.cstr(), 5, 3, x0=[st.Normal(0, 1)], progress=False)
    with pytest.raises(st.ProblemError, match="method"):
        st.mpc(p, 5, 3, method="simplex", progress=False)
    with pytest.raises(st.ProblemError, match="executor"):
        st.mpc(p, 5, 3, executor=4, progress=False)
    with pytest.raises(st.ProblemError, match="chunks"):
        st.mpc(p, 5, 3, chunks=0, progress=False)
    for bad in (0.0, -1.0, np.inf, np.nan, True, "1e4"):
        with pytest.raises(st.ProblemError, match="soften"):
            st.mpc(p, 5, 3, settings={"mpc": {"soften": bad}}, progress=False)
    with pytest.raises(TypeError):
        st.mpc(p, 5, 3, 2)  # everything after steps is keyword-only
    periodic = p.replace(w=lambda k: [st.Normal(0.0, 0.5 if k % 2 else 0.2)])
    with pytest.raises(st.ProblemError, match="i.i.d."):
        st.mpc(periodic, 5, 3, progress=False)
    cl = st.mpc(p, 5, 3, runs=2, seed=0, progress=False)
    with pytest.raises(st.ProblemError, match="burn_in"):
        cl.summarize(burn_in=3)
    with pytest.raises(st.ProblemError, match="level"):
        cl.summarize(level=1.5)
    with pytest.raises(st.ProblemError, match="stationary"):
        cl.compare(stationary=object())
    with pytest.raises(st.ProblemError, match="variables"):
        st.plotting.closed_loop_trajectories(cl, variables=["z"])


def _interval_free(cl, burn_in=0):
    """Summary, compare and moments of a closed loop, with every warning an error."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return cl.summary, cl.summarize(burn_in=burn_in, level=0.9), cl.compare(burn_in=burn_in), cl.moments


def test_a_single_run_has_nan_intervals_and_no_warning():
    cl = st.mpc(st.examples.cstr(), 10, 5, runs=1, seed=1, progress=False)
    summary, summarized, cmp, mom = _interval_free(cl, burn_in=2)
    for s in (summary, summarized):
        assert len(s) == 1
        row = s.iloc[0]
        assert row["completed"] == 1 and np.isfinite(row["cost"])
        assert np.isnan([row["std_error"], row["ci_low"], row["ci_high"]]).all()
    # the realised stage costs by hand: x'Qx + u'Ru (+ 2x'Su, q'x, r'u of the reactor)
    P = cl.problem
    X, U = cl.states[0, :-1], cl.inputs[0]
    ell = [x @ P.Q @ x + u @ P.R @ u + 2 * x @ P.S @ u + P.q @ x + P.r @ u for x, u in zip(X, U, strict=True)]
    np.testing.assert_allclose(cl.stage_costs[0], ell, rtol=1e-12)
    assert summary.loc[0, "cost"] == pytest.approx(np.mean(ell))
    c = cmp.cost.iloc[0]
    assert np.isfinite(c["closed_loop"]) and np.isnan([c["ci_low"], c["ci_high"]]).all() and not c["within_ci"]
    assert mom["variance"].isna().all() and np.isfinite(mom["mean"]).all() and (mom["runs"] == 1).all()
    assert cmp.distance[["moments", "wasserstein2"]].isna().all().all()


@pytest.mark.parametrize("seed, completed", [(1, 1), (0, 0)])
def test_one_or_no_completed_run_has_nan_intervals_and_no_warning(seed, completed):
    # starts beyond the bound x <= 2 make the OCP infeasible there: those runs stop at k = 0
    cl = st.mpc(st.examples.scalar_noise(), 6, 4, runs=3, seed=seed, x0=[st.Uniform(1.5, 2.6)], progress=False,
                settings=st.Settings(mpc={"soften": None}))
    assert cl.completed.sum() == completed and len(cl.failures) == 3 - completed
    summary, _, cmp, mom = _interval_free(cl)
    row = summary.iloc[0]
    assert row["completed"] == completed and np.isnan([row["std_error"], row["ci_low"], row["ci_high"]]).all()
    assert np.isfinite(row["cost"]) == bool(completed)
    assert np.isnan(cmp.cost.loc[0, ["ci_low", "ci_high"]].to_numpy(float)).all()
    alive = mom["runs"].to_numpy()
    assert mom["variance"][alive < 2].isna().all() and mom["mean"][alive == 0].isna().all()
    assert np.isfinite(mom["variance"][alive >= 2]).all()


def test_every_run_stopped_with_a_variance_penalty_gives_nan_and_no_warning():
    base = st.mpc(st.examples.cstr_variance(), 10, 4, runs=2, seed=2, progress=False)
    X, U = base.states.copy(), base.inputs.copy()
    X[:, 3:], U[:, 2:] = np.nan, np.nan  # both runs stopped at k = 2
    cl = st.ClosedLoop(base.problem, base.N, base.steps, X, U, base.noise, base.solve_s, base.path,
                       base.iterations, [{"run": r, "k": 2, "status": "infeasible_initial",
                                          "error": "InfeasibleError", "message": ""} for r in range(2)],
                       base.stats)
    summary, _, cmp, mom = _interval_free(cl)
    assert summary.loc[0, "completed"] == 0 and summary[["cost", "std_error", "ci_low"]].isna().all().all()
    assert np.isnan(cl.stage_costs[:, 2:]).all() and np.isfinite(cl.stage_costs[:, :2]).all()
    assert mom.query("k >= 3")[["mean", "variance"]].isna().all().all()
    assert np.isnan(cmp.cost.loc[0, "closed_loop"])


# --- the explicit screen is the transcription's public method ---------------------------------------

def test_the_explicit_screen_is_the_unconstrained_optimum_and_its_constraint_moments():
    from stochtp.transcribe.conic import ConicTranscription

    P = _deterministic(st.examples.cstr(), st.examples.cstr().x0.mean)
    N = 12
    qp = ConicTranscription(P, N)
    screen = qp.explicit_screen()
    free = P.replace(chance=())
    rng = np.random.default_rng(3)
    for x in rng.normal(0.5, 0.3, size=(3, P.n)):
        ref = st.solve(free, N, method="riccati", x0_mean=x)
        np.testing.assert_allclose(screen.u0 + screen.u_p @ x, ref.U[0, :, 0], rtol=0, atol=1e-10)
        for g, (row, k) in enumerate(qp.groups):  # each chance constraint and step, on the free optimum
            y = row.c @ ref.X[k] + (row.d @ ref.U[k] if k < N else 0.0)
            assert screen.mean0[g] + screen.mean_p[g] @ x == pytest.approx(y[0], abs=1e-10)
            var = screen.var0[g] + screen.var_p[g] @ x + x @ screen.var_pp[g] @ x
            assert var == pytest.approx(float(np.sum(y[1:] ** 2)), rel=1e-9, abs=1e-14)
            assert screen.tightening[g] == row.tightening
            assert (screen.lower[g], screen.upper[g]) == (row.lower if row.lower is not None else -np.inf,
                                                          row.upper if row.upper is not None else np.inf)


def test_mpc_reads_the_transcription_only_through_its_screen():
    import ast
    from pathlib import Path

    used = {n.attr for path in sorted((Path(st.__file__).parent / "mpc").glob("*.py"))
            for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(n, ast.Attribute)}
    internals = {"Aeq", "beq", "Bp", "H", "Cp", "M", "m0", "Mp", "r0", "Ssum", "uidx", "xidx", "groups",
                 "group_rows", "nz", "bounds"}
    assert not used & internals, sorted(used & internals)
    assert "explicit_screen" in used
