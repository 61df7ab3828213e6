"""Validation at the door and the tightening factors."""

import numpy as np
import pytest

import stochtp as st


def base(**kw):
    args = dict(x0=[st.Normal(0, 1)], w=[st.Normal(0, 1)], R=1.0)
    args.update(kw)
    A = args.pop("A", 0.5)
    B = args.pop("B", 1.0)
    return st.StochasticLQ(A, B, **args)


def test_paper_tightening_is_three():
    assert np.isclose(st.Chance(state=0, lower=-2, upper=2, prob=0.8).tightening, 3.0)
    # one-sided takes all the risk: sqrt(p/(1-p))
    assert np.isclose(st.Chance(state=0, upper=2, prob=0.8).tightening, 2.0)
    # Gaussian rule: the normal quantile of the per-side risk
    assert np.isclose(st.Chance(state=0, lower=-1, upper=1, prob=0.9, rule="gaussian").tightening, 1.6448536, atol=1e-6)


def test_names_resolve(cstr):
    p = cstr.replace(chance=[st.Chance(state="xB", upper=0.5, prob=0.9)],
                     variance=[st.Variance(input="u", weight=2.0)])
    row = p.chance_rows[0]
    np.testing.assert_array_equal(row.c, [0, 1])
    assert not row.involves_input and row.steps(5) == range(6)
    Qt, Rt, St = p.fluctuation_weights
    assert np.isclose(Rt[0, 0], 0.1 + 2.0)


@pytest.mark.parametrize("kw,match", [
    (dict(A=[[1, 2, 3]]), "A: expected a square"),
    (dict(A=[[1, 0], [0, 1]], B=[1, 2, 3]), "B"),
    (dict(A=[[1, 0], [0, 1]], B=[[1], [0]], x0=[st.Normal(0, 1)]), "x0: expected 2"),
    (dict(E=[[1.0, 0.0], [0.0, 1.0]]), "E"),
    (dict(R=0.0), "R: expected positive definite"),
    (dict(R=-1.0), "R"),
    (dict(Q=[[-1.0]]), "Q: expected positive semidefinite"),
    (dict(Q=[[1.0]], S=[[2.0]]), r"\[\[Q, S\]"),
    (dict(A=float("nan")), "A"),
    (dict(q=[1.0, 2.0]), "q: expected shape"),
    (dict(chance=[st.Chance(state=3, upper=1)]), "state index 3 out of range"),
    (dict(chance=[st.Chance(state="y", upper=1)]), "unknown state name"),
    (dict(variance=[st.Variance(state=0, input=0)]), "exactly one"),
    (dict(state_names=["a", "b"]), "state_names"),
    (dict(state_names=["a"], input_names=["a"]), "share"),
    (dict(w="noise"), "w"),
])
def test_bad_problem_raises(kw, match):
    with pytest.raises(st.ProblemError, match=match):
        base(**kw)


@pytest.mark.parametrize("kw,match", [
    (dict(prob=1.0), "prob"), (dict(prob=0.0), "prob"), (dict(prob=-0.5), "prob"),
    (dict(lower=2, upper=1), "lower < upper"), (dict(lower=None, upper=None), "lower=, upper="),
    (dict(rule="chebyshev"), "rule"), (dict(upper=float("inf")), "finite"),
])
def test_bad_chance_raises(kw, match):
    args = dict(state=0, lower=-1, upper=1, prob=0.8)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        st.Chance(**args)


def test_bad_variance_weight():
    with pytest.raises(ValueError, match="weight"):
        st.Variance(state=0, weight=-1)


def test_problem_is_immutable_and_hashable(cstr):
    with pytest.raises(ValueError):
        cstr.A[0, 0] = 1.0
    assert cstr.spec_hash() == st.examples.cstr().spec_hash()
    assert cstr.spec_hash() != st.examples.cstr_variance().spec_hash()


def test_pickle_round_trip_through_spec(cstr_variance):
    import pickle

    p = pickle.loads(pickle.dumps(cstr_variance))
    assert p.spec_hash() == cstr_variance.spec_hash()
