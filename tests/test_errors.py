"""The typed errors keep their evidence across process boundaries: every field of every error type
survives pickling (a sweep on a process pool or a dask cluster pickles the errors of its points)."""

from __future__ import annotations

import pickle
from concurrent.futures import ProcessPoolExecutor

import pytest

import stochtp as st
from stochtp.errors import Certificate, ProblemError, SolveError
from stochtp.spec import SpecError
from stochtp.store import StoreError

SOLVE_FIELDS = ("status", "iterations", "horizon", "attempts", "certificate", "claim", "failed", "report")


def _infeasible_problem():
    # x0 = 6, x+ = 0.5 x + u with |u| ≤ 0.1, x ≥ 5 at every step: x(1) ≤ 3.1, so no policy exists; only
    # the solver finds it out (a certificate)
    return st.StochasticLQ(0.5, 1.0, x0=[6.0], w=[0.0], R=1.0,
                           chance=[st.Chance(input=0, lower=-0.1, upper=0.1), st.Chance(state=0, lower=5)])


def _raise_infeasible():
    st.solve(_infeasible_problem(), 4, method="pce")


def _round_trip(error):
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is type(error) and back is not error
    assert str(back) == str(error) and back.args == error.args
    return back


def test_a_certified_infeasible_error_keeps_its_certificate_claim_and_attempts():
    with pytest.raises(st.InfeasibleError) as info:
        _raise_infeasible()
    err = info.value
    assert isinstance(err.certificate, Certificate) and err.claim and len(err.attempts) == 2
    back = _round_trip(err)
    for name in SOLVE_FIELDS:
        assert getattr(back, name) == getattr(err, name), name
    assert back.certificate.constraint == 1 and back.certificate.side == "lower"
    assert [a.method for a in back.attempts] == ["pce", "conic"]


def test_an_error_raised_in_a_worker_process_arrives_with_its_evidence():
    with ProcessPoolExecutor(1) as pool:
        future = pool.submit(_raise_infeasible)
        with pytest.raises(st.InfeasibleError) as info:
            future.result()
    err = info.value
    assert err.status == "PrimalInfeasible" and err.horizon == 4
    assert err.certificate is not None and err.certificate.label == _infeasible_problem().chance_rows[1].label
    assert "Infeasible_Problem_Detected" in err.claim
    assert [(a.method, a.outcome) for a in err.attempts] == [("pce", "infeasible_claim"), ("conic", "infeasible")]


@pytest.mark.parametrize("cls", [SolveError, st.InfeasibleError, st.UnboundedError])
def test_every_field_of_a_solve_error_survives_pickling(cls):
    cert = Certificate(constraint=2, side="upper", step=7, weight=0.25, label="P[x ≤ 1] ≥ 0.9",
                       residual=1e-12, gap=-0.5)
    fields = dict(status="some_status", iterations=17, horizon=40,
                  attempts=[st.Attempt(method="conic", status="some_status", iterations=17, seconds=0.5,
                                       outcome="failed", message="")],
                  certificate=cert, claim="IPOPT said so", failed=("dynamics_residual",),
                  report={"dynamics_residual": 1.5})
    err = cls("what happened", **fields)
    err.note = "an attribute set after construction"
    back = _round_trip(err)
    for name, value in fields.items():
        assert getattr(back, name) == (tuple(value) if name == "failed" else value), name
    assert back.note == err.note


def test_a_solve_error_declares_its_fields_with_defaults():
    err = SolveError("no solver ran")
    assert (err.status, err.iterations, err.horizon) == ("unknown", None, None)
    assert err.attempts == [] and err.certificate is None and err.claim is None
    assert err.failed == () and err.report is None
    assert _round_trip(err).attempts == []


def test_a_check_failure_keeps_the_failed_residuals_and_the_report(monkeypatch):
    from stochtp import checks

    with pytest.raises(SolveError) as info:
        checks._raise_if_failed({"dynamics_residual": 0.5, "chance_violation": 0.0},
                                {"dynamics_residual": 1e-6, "chance_violation": 1e-9}, "Solved", 3, 10)
    back = _round_trip(info.value)
    assert back.status == "check_failed" and back.failed == ("dynamics_residual",)
    assert back.report == {"dynamics_residual": 0.5, "chance_violation": 0.0} and back.horizon == 10


def test_a_spec_error_keeps_its_message_and_where(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[system]\nA = 2.0\nB = 1.0\nx0 = [{dist = "uniform", low = 0.6, high = 1.4}]\n'
                    'w = [{dist = "normal", mean = 0.0, std = 0.5}]\n\n[cost]\nR = 1.0\n\n'
                    '[sweep]\nhorizons = [10]\nmethod = "conicc"\n', encoding="utf-8")
    with pytest.raises(SpecError) as info:
        st.load_spec(path)
    err = info.value
    assert err.key == "sweep.method" and err.line == 12
    back = _round_trip(err)
    assert (back.path, back.line, back.key, back.reason) == (err.path, err.line, err.key, err.reason)
    assert str(back).count(str(path)) == 1  # the location is not prefixed a second time


@pytest.mark.parametrize("cls", [ProblemError, StoreError])
def test_problem_and_store_errors_round_trip(cls):
    err = cls("x0: expected a list of 2 distributions, got 3")
    back = _round_trip(err)
    assert isinstance(back, ValueError)
