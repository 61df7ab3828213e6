"""Every solver run of a solve is an :class:`stochtp.Attempt`: in ``sol.stats``, on errors, in sweeps, in
stores (as plain JSON), in closed-loop failures and in the command line's report."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

import stochtp as st
from stochtp.cli import main

ROOT = Path(__file__).resolve().parents[1]


def drifting() -> st.StochasticLQ:
    """Infeasible only through the dynamics: the noise's mean pushes ``x`` past its bound by more than
    the bounded input can take back (no check of the data alone sees it; the conic path certifies it)."""
    return st.StochasticLQ(1.0, 1.0, x0=[st.Deterministic(0.5)], w=[st.Normal(0.3, 0.01)], R=1.0,
                           chance=[st.Chance(state=0, upper=0.6, prob=0.9),
                                   st.Chance(input=0, lower=-0.1, upper=0.1, prob=0.9)])


def test_attempts_are_attempt_objects(scalar_noise):
    sol = st.solve(scalar_noise, 8)
    (a,) = sol.stats.attempts
    assert isinstance(a, st.Attempt) and sol.stats["attempts"] == [a]
    assert (a.method, a.status, a.outcome) == ("conic", "Solved", "accepted")
    assert a.iterations == sol.stats.iterations > 0 and a.seconds > 0
    with pytest.raises(st.InfeasibleError) as err:
        st.solve(drifting(), 3)
    assert [(r.method, r.outcome) for r in err.value.attempts] == [("conic", "infeasible")]
    assert all(isinstance(r, st.Attempt) for r in err.value.attempts)


def test_an_attempt_round_trips_through_json_and_refuses_other_fields():
    a = st.Attempt("structured", "TimeLimit", 12, 0.25, "budget", "stopped", budget=0.5)
    assert st.Attempt.from_dict(json.loads(json.dumps(a.as_dict()))) == a
    assert st.Attempt.from_dict(a) is a
    with pytest.raises(st.ProblemError, match="unknown"):
        st.Attempt.from_dict({**a.as_dict(), "colour": "red"})
    with pytest.raises(st.ProblemError, match="missing"):
        st.Attempt.from_dict({"method": "conic"})
    frame = st.Attempt.frame([a, a.as_dict()])
    assert list(frame.columns) == ["method", "status", "iterations", "seconds", "outcome", "message", "budget"]
    assert frame["method"].tolist() == ["structured"] * 2 and frame["budget"].tolist() == [0.5, 0.5]


def test_an_error_keeps_its_attempts_across_processes():
    with pytest.raises(st.InfeasibleError) as err:
        st.solve(drifting(), 3)
    back = pickle.loads(pickle.dumps(err.value))
    assert type(back) is st.InfeasibleError and back.attempts == err.value.attempts
    assert back.certificate == err.value.certificate and back.status == err.value.status


def test_a_store_writes_attempts_as_json_and_reads_them_back(tmp_path):
    p = st.examples.scalar_noise()
    sw = st.sweep(p, [4, 6], store=tmp_path, progress=False)
    failed_store = tmp_path / "failed"
    bad = st.sweep(drifting(), [3], store=failed_store, errors="record", progress=False)
    manifest = json.loads((failed_store / "manifest.json").read_text())
    runs = manifest["points"]["N=3"]["runs"]
    assert [(r["method"], r["outcome"]) for r in runs] == [("conic", "infeasible")]
    back = st.load_sweep(tmp_path)
    for N in (4, 6):
        assert back[N].stats.attempts == sw[N].stats.attempts
        assert all(isinstance(a, st.Attempt) for a in back[N].stats.attempts)
    again = st.load_sweep(failed_store)
    assert again.failures[3].attempts == bad.failures[3].attempts
    assert isinstance(again.failures[3].attempts[0], st.Attempt)
    frame = back.attempts
    assert frame[["N", "attempt", "method", "outcome"]].values.tolist() == [[4, 0, "conic", "accepted"],
                                                                            [6, 0, "conic", "accepted"]]
    assert again.attempts[["N", "method", "outcome"]].values.tolist() == [[3, "conic", "infeasible"]]


def test_a_closed_loop_failure_lists_the_attempts_of_its_solve():
    problem = st.StochasticLQ(1.0, 1.0, x0=[st.Deterministic(0.0)], w=[st.Normal(0.0, 0.1)], R=1.0,
                              chance=[st.Chance(state=0, lower=-1.0, upper=1.0, prob=0.9)])
    settings = st.Settings(clarabel={"max_iter": 1}, conic_retries=(), mpc={"soften": None})
    cl = st.mpc(problem, 4, 2, method="conic", screen=False, settings=settings, progress=False)
    assert len(cl.failures) == 1 and "attempts" in cl.failures.columns
    (a,) = cl.failures.iloc[0]["attempts"]
    assert isinstance(a, st.Attempt) and (a.method, a.status, a.outcome) == ("conic", "MaxIterations", "failed")


def test_the_command_line_reports_the_runs_of_a_failed_point(tmp_path, capsys):
    text = (ROOT / "examples" / "scalar_chance.toml").read_text()
    # x0 = 0.5, w ~ N(0.3, 0.01), x ≤ 0.6, |u| ≤ 0.1: only the conic certificate shows it infeasible
    text = text.replace('x0 = [{dist = "uniform", low = 0.6, high = 1.4}]', 'x0 = [{dist = "deterministic", value = 0.5}]')
    text = text.replace('w = [{dist = "normal", mean = 0.0, std = 0.5}]', 'w = [{dist = "normal", mean = 0.3, std = 0.01}]')
    text = text.replace("A = 2.0", "A = 1.0").replace("lower = -2.0\n", "").replace("upper = 2.0", "upper = 0.6")
    text = text.replace("[sweep]", '[[chance]]\ninput = "u"\nlower = -0.1\nupper = 0.1\nprob = 0.9\n\n[sweep]')
    text = text.replace("horizons = [6, 12, 24]", "horizons = [3]").replace("prob = [0.7, 0.8]", "prob = [0.9]")
    spec = tmp_path / "drift.toml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "InfeasibleError" in err and "solver runs: conic (PrimalInfeasible" in err and "infeasible" in err
    assert np.isnan(st.load_sweep(tmp_path / "out").summary["cost"]).all()
