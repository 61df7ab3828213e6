"""Closed-loop MPC through the convex path: the explicit screen and the re-solves are the
conic optimum, and steps whose OCP is proved infeasible are softened instead of ending
the run.  The plant is a mass–spring–damper with a first-order actuator, whose position
bound the closed loop reaches often enough for all three paths to be taken."""

import importlib

import numpy as np
import pytest
from helpers.problems import msd_problem

import stochtp as st
from stochtp.methods import compiled_conic

mpc_module = importlib.import_module("stochtp.mpc.controller")

N, STEPS = 15, 40


def problem(pmax=0.3):
    return msd_problem(pmax)


def deterministic(P):
    """The OCP the controller solves: the problem from a deterministic (measured) state."""
    return P.replace(x0=[st.Deterministic(float(v)) for v in P.x0.mean])


def hard_solve(ocp, x):
    """``st.solve`` as the controller calls it (its own retries included)."""
    return st.solve(ocp, N, x0_mean=x)


@pytest.fixture(scope="module")
def loop():
    return st.mpc(problem(), N, STEPS, runs=8, seed=1, progress=False)


def test_closed_loop_has_no_failures_and_takes_every_path(loop):
    assert loop.failures.empty and loop.completed.all()
    assert loop.stats.method == "auto" and loop.stats.soften == 1e4
    assert set(np.unique(loop.path)) == {0, 1, 2}
    sv = loop.softened
    assert list(sv.columns) == ["run", "k", "status", "constraint", "step", "slack", "slack_sum", "violation"]
    np.testing.assert_array_equal(np.sort(np.flatnonzero((loop.path == 2).ravel())),
                                  np.sort(sv["run"].to_numpy() * STEPS + sv["k"].to_numpy()))
    # the position bound is what the noise defeats, somewhere in the horizon, by a little
    assert set(sv["status"]) <= {"PrimalInfeasible", "AlmostPrimalInfeasible", "infeasible_initial"}
    assert (sv["constraint"] == 1).all() and sv["step"].between(0, N).all()
    assert (sv["slack"] > 0).all() and (sv["slack"] < 0.1).all()
    # the measured state's own violation of the position bound, read off the states
    row = problem().chance_rows[1]
    y = np.einsum("rki,i->rk", loop.states[:, :-1], row.c)[sv["run"], sv["k"]]
    beyond = np.maximum.reduce([np.zeros_like(y), (row.lower - y) if row.lower is not None else 0 * y,
                                (y - row.upper) if row.upper is not None else 0 * y])
    np.testing.assert_allclose(sv["violation"], beyond, rtol=0, atol=1e-12)
    assert ((sv["violation"] > 0) == (sv["status"] == "infeasible_initial")).all()
    t = loop.summary.iloc[0]
    assert (t["explicit"], t["nlp"], t["softened"], t["failures"]) == (
        (loop.path == 0).sum(), (loop.path == 1).sum(), (loop.path == 2).sum(), 0)


def test_without_softening_the_same_runs_stop(loop):
    stopped = st.mpc(problem(), N, STEPS, runs=8, seed=1, progress=False, settings=st.Settings(mpc={"soften": None}))
    assert stopped.softened.empty and not stopped.failures.empty
    first = loop.softened.groupby("run")["k"].min()
    assert dict(zip(stopped.failures["run"], stopped.failures["k"], strict=True)) == first.to_dict()
    assert set(stopped.failures["error"]) == {"InfeasibleError"}
    for run, k in first.items():  # identical up to the first softened step
        np.testing.assert_array_equal(stopped.states[run, :k + 1], loop.states[run, :k + 1])
        assert np.isnan(stopped.inputs[run, k:]).all()


def test_explicit_and_re_solved_inputs_are_the_conic_optimum(loop):
    ocp = deterministic(problem())
    for code in (0, 1):
        runs, ks = np.nonzero(loop.path == code)
        pick = np.linspace(0, runs.size - 1, 4).astype(int)
        for run, k in zip(runs[pick], ks[pick], strict=True):
            x = loop.states[run, k]
            ref = st.solve(ocp, N, method="conic", x0_mean=x).U[0, :, 0]
            np.testing.assert_allclose(loop.inputs[run, k], ref, rtol=0, atol=1e-7)


def test_softened_input_is_the_soft_optimum(loop):
    ocp = deterministic(problem())
    soft, _ = compiled_conic(ocp, N, soft=1e4)
    for run, k, slack in loop.softened[["run", "k", "slack"]].head(3).itertuples(index=False):
        raw = soft.solve(loop.states[run, k])
        np.testing.assert_allclose(loop.inputs[run, k], raw.U[0, :, 0], rtol=0, atol=1e-12)
        assert slack == pytest.approx(raw.slack.max(), rel=1e-9)
        with pytest.raises(st.InfeasibleError) as info:
            hard_solve(ocp, loop.states[run, k])
        assert info.value.certificate.constraint == 1


def test_soft_solve_is_the_hard_solve_where_that_is_feasible(loop):
    # exact penalty: at feasible states, also where the position bound binds, nothing changes
    ocp = deterministic(problem())
    soft, _ = compiled_conic(ocp, N, soft=1e4)
    hard, _ = compiled_conic(ocp, N)
    runs, ks = np.nonzero(loop.path == 1)
    for i in np.linspace(0, runs.size - 1, 4).astype(int):
        x = loop.states[runs[i], ks[i]]
        ref, h, raw = st.solve(ocp, N, method="conic", x0_mean=x), hard.solve(x), soft.solve(x)
        assert raw.status == h.status == "Solved" and raw.slack.max() < 1e-9
        assert raw.objective == pytest.approx(h.objective, rel=1e-8)
        np.testing.assert_allclose(raw.U[0, :, 0], ref.U[0, :, 0], rtol=0, atol=1e-7)
        # the whole policy to the accuracy the solver has on it: the coefficients of late, lightly
        # weighted fluctuations differ by ~1e-6 between two solves of the hard problem already
        # (scaled and unscaled), and by as much between the soft and the hard one
        np.testing.assert_allclose(raw.U, ref.U, rtol=0, atol=1e-4)
        np.testing.assert_allclose(raw.X, ref.X, rtol=0, atol=1e-4)


@pytest.mark.parametrize("x, status", [([0.0, -2.0, 0.0], "PrimalInfeasible"),
                                       ([-1.0, 0.0, 0.0], "infeasible_initial")])
def test_infeasible_measured_state_is_softened_and_the_run_goes_on(x, status):
    P = problem()
    # moving fast towards the bound (no input stops it in time), or already far beyond it
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(deterministic(P), N, x0_mean=x)
    assert info.value.status == status
    cl = st.mpc(P, N, STEPS, runs=1, seed=3, x0=x, progress=False)
    assert cl.failures.empty and cl.completed.all()
    assert (cl.path[:, 0] == 2).all()
    row = cl.softened.query("k == 0")
    assert list(row["run"]) == [0] and set(row["status"]) == {status} and (row["constraint"] == 1).all()
    cert = info.value.certificate if status == "PrimalInfeasible" else None
    assert (row["step"] == (cert.step if cert else 0)).all()
    # the first input is the soft optimum; the loop then brings the mass back: the softened steps are
    # a prefix of each run, along which the largest slack shrinks, then the OCP is feasible again
    ref = compiled_conic(deterministic(P), N, soft=1e4)[0].solve(np.asarray(x, dtype=float)).U[0, :, 0]
    np.testing.assert_allclose(cl.inputs[0, 0], ref, rtol=0, atol=1e-12)
    soft = cl.path[0] == 2
    last = int(np.flatnonzero(soft)[-1])
    assert soft[:last + 1].all() and not soft[last + 1:].any() and 0 < last < STEPS - 10
    slack = cl.softened["slack"].to_numpy()
    assert slack[-1] < slack[0]
    assert cl.path[0, -1] == 0  # back where no constraint binds
    # without softening the run stops at that step
    stopped = st.mpc(P, N, 3, runs=2, seed=3, x0=x, progress=False, settings=st.Settings(mpc={"soften": None}))
    f = stopped.failures
    assert list(f["run"]) == [0, 1] and list(f["k"]) == [0, 0] and set(f["status"]) == {status}
    assert (stopped.path == -1).all() and np.isnan(stopped.inputs).all() and stopped.softened.empty


def test_conic_path_builds_no_nlp(monkeypatch):
    from stochtp.transcribe import pce

    def refuse(*a, **kw):
        raise AssertionError("the conic path must not build the CasADi NLP")

    monkeypatch.setattr(pce.PCETranscription, "__init__", refuse)
    cl = st.mpc(problem(), N, 10, runs=2, seed=1, x0=[0.3, 0.0, 0.0], progress=False)
    assert cl.failures.empty and (cl.path == 0).any() and (cl.path == 1).any()
    # the screen shares the transcription of the re-solves
    assert cl.stats.builds == 1


def test_softened_runs_do_not_depend_on_the_executor(loop):
    from concurrent.futures import ProcessPoolExecutor

    serial = st.mpc(problem(), N, 8, runs=4, seed=1, progress=False)
    with ProcessPoolExecutor(max_workers=2) as pool:
        parallel = st.mpc(problem(), N, 8, runs=4, seed=1, progress=False, executor=pool, chunks=2)
    assert not serial.softened.empty
    np.testing.assert_array_equal(serial.states, parallel.states)
    np.testing.assert_array_equal(serial.path, parallel.path)
    assert serial.softened.equals(parallel.softened)


def test_a_state_on_the_boundary_of_feasibility_is_softened_not_a_dead_run():
    # measured in the 1000 x 50 run: from this state the conic OCP stalls at every tolerance, with
    # neither an optimum nor a certificate; the softened SOCP decides, and its slack is tiny
    x = np.array([0.61479656, -1.05288682, 0.59138821])
    with pytest.raises(st.SolveError) as err:
        st.solve(deterministic(problem()), N, x0_mean=x)
    assert not isinstance(err.value, st.InfeasibleError) and err.value.status in mpc_module._STALLED
    cl = st.mpc(problem(), N, 1, runs=1, x0=x, progress=False)
    assert cl.failures.empty and cl.path[0, 0] == 2
    row = cl.softened.iloc[0]
    assert row["status"] in mpc_module._STALLED and (row["constraint"], row["step"]) == (-1, -1)
    assert 0 <= row["slack"] < 1e-3
    # without softening the run stops there, with the solver's status
    hard = st.mpc(problem(), N, 1, runs=1, x0=x, progress=False, settings=st.Settings(mpc={"soften": None}))
    assert len(hard.failures) == 1 and hard.failures.iloc[0]["status"] in mpc_module._STALLED
