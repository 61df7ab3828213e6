"""Every public function's bad-input path: a typed error whose message names the argument.

Each case is ``(call shown in the docs, thunk, error class, regex the message must match)``.
The regex always contains the argument's name and what was expected; ``CASES`` is also
the source of the table in ``docs/reliability.md`` (``benchmarks/reliability_table.py``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import stats

import stochtp as st
from stochtp.basis import family
from stochtp.checks import verify
from stochtp.problem import tightening_factor
from stochtp.scaling import problem_scaling
from stochtp.solve import check_horizon
from stochtp.validate import real_array, real_number


@dataclass(frozen=True)
class Case:
    call: str
    thunk: Callable[[], object]
    error: type
    match: str
    open_issue: str = ""  # a known gap (reported to the module's owner): expected to fail until fixed


def base(**kw):
    args = dict(x0=[st.Normal(0, 1)], w=[st.Normal(0, 1)], R=1.0)
    args.update(kw)
    A = args.pop("A", 0.5)
    B = args.pop("B", 1.0)
    E = args.pop("E", None)
    return st.StochasticLQ(A, B, E, **args)


def two(**kw):
    args = dict(A=np.eye(2) * 0.5, B=[[1.0], [0.5]], x0=[0.0, 0.0], w=[st.Normal(0, 0.1), st.Normal(0, 0.1)])
    args.update(kw)
    return base(**args)


def raising_noise(k):
    if k > 2:
        raise IndexError("no noise table beyond k = 2")
    return [st.Normal(0, 1)]


_SOL: dict = {}


def _loop():
    if "loop" not in _SOL:
        _SOL["loop"] = st.mpc(st.examples.scalar_noise(), 3, 4, runs=2, seed=0, progress=False)
    return _SOL["loop"]


def sol():
    if "s" not in _SOL:
        _SOL["s"] = st.solve(st.examples.scalar_noise(), 4)
    return _SOL["s"]


P = ProblemError = st.ProblemError
C = Case
CASES: list[Case] = [
    # --- StochasticLQ: shapes, numbers -----------------------------------------------------------
    C("StochasticLQ(A=[[1, 2, 3]], ...)", lambda: base(A=[[1, 2, 3]]), P, r"A: expected a square \(n, n\)"),
    C("StochasticLQ(A='abc', ...)", lambda: base(A="abc"), P, r"A: expected a numeric array"),
    C("StochasticLQ(A=[[1, 'a'], [0, 1]], ...)", lambda: base(A=[[1, "a"], [0, 1]]), P, r"A: expected a numeric array .*text"),
    C("StochasticLQ(A=[[1, 2], [3]], ...)", lambda: base(A=[[1, 2], [3]]), P, r"A: expected a numeric array .*ragged"),
    C("StochasticLQ(A=nan, ...)", lambda: base(A=float("nan")), P, r"A: expected finite numbers"),
    C("StochasticLQ(A=inf, ...)", lambda: base(A=float("inf")), P, r"A: expected finite numbers"),
    C("StochasticLQ(A=1j, ...)", lambda: base(A=1j), P, r"A: expected a numeric array .*complex"),
    C("StochasticLQ(A=True, ...)", lambda: base(A=True), P, r"A: expected a numeric array .*booleans"),
    C("StochasticLQ(A=[], ...)", lambda: base(A=[]), P, r"A: expected a square"),
    C("StochasticLQ(A=np.ones((2, 2, 2)), ...)", lambda: base(A=np.ones((2, 2, 2))), P, r"A: expected a square"),
    C("StochasticLQ(A=None, ...)", lambda: base(A=None), P, r"A: expected a numeric array"),
    C("StochasticLQ(A=eye(2), B=[1, 2, 3], ...)", lambda: two(B=[1, 2, 3]), P, r"B: expected shape \(n, m\) = \(2, m\)"),
    C("StochasticLQ(A=eye(2), B=ones((3, 1)), ...)", lambda: two(B=np.ones((3, 1))), P, r"B: expected shape \(n, m\) = \(2, m\)"),
    C("StochasticLQ(B='1', ...)", lambda: base(B="1"), P, r"B: expected a numeric array"),
    C("StochasticLQ(B=[[nan]], ...)", lambda: base(B=[[float("nan")]]), P, r"B: expected finite numbers"),
    C("StochasticLQ(B=[], ...)", lambda: base(B=[]), P, r"B: expected shape \(n, m\)"),
    C("StochasticLQ(A=0.5, E=eye(2), ...)", lambda: base(E=np.eye(2)), P, r"E: expected shape \(n, n_w\) = \(1, n_w\)"),
    C("StochasticLQ(A=eye(2), E=[1, 2, 3], ...)", lambda: two(E=[1, 2, 3]), P, r"E: expected shape \(n, n_w\) = \(2, n_w\)"),
    C("StochasticLQ(E='E', ...)", lambda: base(E="E"), P, r"E: expected a numeric array"),
    C("StochasticLQ(E=[[inf]], ...)", lambda: base(E=[[np.inf]]), P, r"E: expected finite numbers"),
    # --- costs --------------------------------------------------------------------------------------
    C("StochasticLQ(Q=[[-1]], ...)", lambda: base(Q=[[-1.0]]), P, r"Q: expected positive semidefinite"),
    C("StochasticLQ(A=eye(2), Q=[[1, 2], [0, 1]], ...)", lambda: two(Q=[[1, 2], [0, 1]]), P, r"Q: expected a symmetric matrix"),
    C("StochasticLQ(Q='1', ...)", lambda: base(Q="1"), P, r"Q: expected a numeric array"),
    C("StochasticLQ(A=0.5, Q=eye(2), ...)", lambda: base(Q=np.eye(2)), P, r"Q: expected shape \(1, 1\)"),
    C("StochasticLQ(Q=nan, ...)", lambda: base(Q=float("nan")), P, r"Q: expected finite numbers"),
    C("StochasticLQ(R=0, ...)", lambda: base(R=0.0), P, r"R: expected positive definite.*unbounded"),
    C("StochasticLQ(R=-1, ...)", lambda: base(R=-1.0), P, r"R: expected positive definite"),
    C("StochasticLQ(R=None, ...)", lambda: base(R=None), P, r"R: expected positive definite"),
    C("StochasticLQ(B=[[1, 1]], R=diag(1, 0), ...)", lambda: base(B=[[1.0, 1.0]], R=np.diag([1.0, 0.0])), P, r"R: expected positive definite"),
    C("StochasticLQ(R=[[1, 0]], ...)", lambda: base(R=[[1.0, 0.0]]), P, r"R: expected shape \(1, 1\)"),
    C("StochasticLQ(R='abc', ...)", lambda: base(R="abc"), P, r"R: expected a numeric array"),
    C("StochasticLQ(Q=1, S=2, R=1, ...)", lambda: base(Q=[[1.0]], S=[[2.0]]), P, r"\[\[Q, S\], \[S', R\]\] .*: expected positive semidefinite"),
    C("StochasticLQ(S=[1, 2], ...)", lambda: base(S=[1.0, 2.0]), P, r"S: expected shape \(1, 1\)"),
    C("StochasticLQ(q=[1, 2], ...)", lambda: base(q=[1.0, 2.0]), P, r"q: expected shape \(1,\)"),
    C("StochasticLQ(r='x', ...)", lambda: base(r="x"), P, r"r: expected a numeric array"),
    C("StochasticLQ(qf=[nan], ...)", lambda: base(qf=[float("nan")]), P, r"qf: expected finite numbers"),
    C("StochasticLQ(Qf=[[-2]], ...)", lambda: base(Qf=[[-2.0]]), P, r"Qf: expected positive semidefinite"),
    C("StochasticLQ(A=eye(2), Qf=[[1, 1], [0, 1]], ...)", lambda: two(Qf=[[1, 1], [0, 1]]), P, r"Qf: expected a symmetric"),
    # --- initial state and noise ------------------------------------------------------------------
    C("StochasticLQ(A=eye(2), x0=[Normal(0, 1)], ...)", lambda: two(x0=[st.Normal(0, 1)]), P, r"x0: expected 2 distributions"),
    C("StochasticLQ(A=eye(2), x0='ab', ...)", lambda: two(x0="ab"), P, r"x0: expected a list of 2 distributions"),
    C("StochasticLQ(x0={'mean': 0}, ...)", lambda: base(x0={"mean": 0}), P, r"x0: expected a list of 1 distributions"),
    C("StochasticLQ(x0=None, ...)", lambda: base(x0=None), P, r"x0: expected a list of 1 distributions"),
    C("StochasticLQ(x0=[True], ...)", lambda: base(x0=[True]), P, r"x0\[0\]: expected a stochtp distribution or a number"),
    C("StochasticLQ(x0=[nan], ...)", lambda: base(x0=[float("nan")]), P, r"x0\[0\]: expected a finite number"),
    C("StochasticLQ(x0=[scipy.stats.norm()], ...)", lambda: base(x0=[stats.norm()]), P, r"x0\[0\]: expected a stochtp distribution"),
    C("StochasticLQ(A=eye(2), x0=MultivariateNormal(zeros(3), eye(3)), ...)",
      lambda: two(x0=st.MultivariateNormal(np.zeros(3), np.eye(3))), P, r"x0: expected a MultivariateNormal of dimension 2, got 3"),
    C("StochasticLQ(A=eye(2), x0=ones((2, 2)), ...)", lambda: two(x0=np.ones((2, 2))), P, r"x0: expected 2 values or distributions"),
    C("StochasticLQ(w='noise', ...)", lambda: base(w="noise"), P, r"w: expected a list of 1 distributions"),
    C("StochasticLQ(A=eye(2), w=[Normal(0, 1)], ...)", lambda: two(w=[st.Normal(0, 1)]), P, r"w: expected 2 distributions"),
    C("StochasticLQ(A=eye(2), w=MultivariateNormal(0, 1), ...)", lambda: two(w=st.MultivariateNormal([0.0], [[1.0]])), P, r"w: expected a MultivariateNormal of dimension 2"),
    C("StochasticLQ(w=lambda: [...], ...)  # no step argument", lambda: base(w=lambda: [st.Normal(0, 1)]), P, r"w: the noise callable raised TypeError.* k = 0"),
    C("StochasticLQ(w=lambda k: [N(0,1), N(0,1)], ...)", lambda: base(w=lambda k: [st.Normal(0, 1)] * 2), P, r"w\(0\): expected 1 distributions"),
    C("StochasticLQ(w=lambda k: 'normal', ...)", lambda: base(w=lambda k: "normal"), P, r"w\(0\): the noise callable returned 'normal'"),
    C("StochasticLQ(w=lambda k: None, ...)", lambda: base(w=lambda k: None), P, r"w\(0\): expected a list of 1 distributions"),
    C("solve(StochasticLQ(w=<raises at k = 3>), 6)", lambda: st.solve(base(w=raising_noise), 6), P, r"w: the noise callable raised IndexError: no noise table beyond k = 2 at k = 3"),
    C("problem.noise(-1)", lambda: base(w=raising_noise).noise(-1), P, r"k: expected a step index >= 0"),
    # --- names -------------------------------------------------------------------------------------
    C("StochasticLQ(state_names=123, ...)", lambda: base(state_names=123), P, r"state_names: expected a sequence of 1 non-empty strings"),
    C("StochasticLQ(A=eye(2), state_names=['a', 'a'], ...)", lambda: two(state_names=["a", "a"]), P, r"state_names: names must be unique"),
    C("StochasticLQ(state_names=['a', 'b'], ...)", lambda: base(state_names=["a", "b"]), P, r"state_names: expected 1 non-empty strings"),
    C("StochasticLQ(state_names=[1], ...)", lambda: base(state_names=[1]), P, r"state_names: expected 1 non-empty strings"),
    C("StochasticLQ(state_names=[''], ...)", lambda: base(state_names=[""]), P, r"state_names: expected 1 non-empty strings"),
    C("StochasticLQ(input_names=['u', 'v'], ...)", lambda: base(input_names=["u", "v"]), P, r"input_names: expected 1 non-empty strings"),
    C("StochasticLQ(state_names=['a'], input_names=['a'], ...)", lambda: base(state_names=["a"], input_names=["a"]), P, r"state_names and input_names must not share"),
    # --- variance penalties --------------------------------------------------------------------------
    C("StochasticLQ(variance=5, ...)", lambda: base(variance=5), P, r"variance: expected a st.Variance or a list"),
    C("StochasticLQ(variance='x1', ...)", lambda: base(variance="x1"), P, r"variance: expected a st.Variance or a list"),
    C("StochasticLQ(variance=[1], ...)", lambda: base(variance=[1]), P, r"variance\[0\]: expected st.Variance"),
    C("StochasticLQ(variance=[Variance(state=0, input=0)], ...)", lambda: base(variance=[st.Variance(state=0, input=0)]), P, r"variance\[0\]: give exactly one of state=, input= or c=/d="),
    C("StochasticLQ(variance=[Variance(state=5)], ...)", lambda: base(variance=[st.Variance(state=5)]), P, r"variance\[0\].state: state index 5 out of range 0..0"),
    C("StochasticLQ(variance=[Variance(state='y')], ...)", lambda: base(variance=[st.Variance(state="y")]), P, r"variance\[0\].state: unknown state name 'y'"),
    C("StochasticLQ(variance=[Variance(c=[0])], ...)", lambda: base(variance=[st.Variance(c=[0.0])]), P, r"variance\[0\]: c and d are both zero"),
    C("StochasticLQ(variance=[Variance(c=[1, 2])], ...)", lambda: base(variance=[st.Variance(c=[1.0, 2.0])]), P, r"variance\[0\].c: expected shape \(1,\)"),
    C("Variance(state=0, weight=-1)", lambda: st.Variance(state=0, weight=-1), P, r"Variance weight: expected a finite number >= 0"),
    C("Variance(state=0, weight='1')", lambda: st.Variance(state=0, weight="1"), P, r"Variance weight: expected a finite number >= 0"),
    C("Variance(state=0, weight=nan)", lambda: st.Variance(state=0, weight=float("nan")), P, r"Variance weight: expected a finite number >= 0"),
    C("Variance(state=0, weight=True)", lambda: st.Variance(state=0, weight=True), P, r"Variance weight: expected a finite number >= 0"),
    # --- chance constraints ----------------------------------------------------------------------------
    C("Chance(state=0, upper=1, prob=1)", lambda: st.Chance(state=0, upper=1, prob=1.0), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("Chance(state=0, upper=1, prob=0)", lambda: st.Chance(state=0, upper=1, prob=0.0), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("Chance(state=0, upper=1, prob=-0.5)", lambda: st.Chance(state=0, upper=1, prob=-0.5), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("Chance(state=0, upper=1, prob=1.5)", lambda: st.Chance(state=0, upper=1, prob=1.5), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("Chance(state=0, upper=1, prob='0.8')", lambda: st.Chance(state=0, upper=1, prob="0.8"), P, r"Chance prob: expected a probability in \(0, 1\), got '0.8'"),
    C("Chance(state=0, upper=1, prob=nan)", lambda: st.Chance(state=0, upper=1, prob=float("nan")), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("Chance(state=0, lower=2, upper=1)", lambda: st.Chance(state=0, lower=2, upper=1), P, r"Chance: expected lower < upper, got lower=2, upper=1"),
    C("Chance(state=0, lower=1, upper=1)", lambda: st.Chance(state=0, lower=1, upper=1), P, r"Chance: expected lower < upper"),
    C("Chance(state=0)", lambda: st.Chance(state=0), P, r"Chance: give lower=, upper= or both"),
    C("Chance(state=0, upper=1, rule='chebyshev')", lambda: st.Chance(state=0, upper=1, rule="chebyshev"), P, r"Chance rule: expected one of \['cantelli', 'gaussian'\]"),
    C("Chance(state=0, upper=1, rule=3)", lambda: st.Chance(state=0, upper=1, rule=3), P, r"Chance rule: expected one of"),
    C("Chance(state=0, upper=inf)", lambda: st.Chance(state=0, upper=float("inf")), P, r"Chance upper: expected a finite number \(leave it None for no bound\)"),
    C("Chance(state=0, upper='2')", lambda: st.Chance(state=0, upper="2"), P, r"Chance upper: expected a finite number"),
    C("Chance(state=0, lower=[1])", lambda: st.Chance(state=0, lower=[1.0]), P, r"Chance lower: expected a finite number"),
    C("StochasticLQ(chance=[Chance(state=3, upper=1)], ...)", lambda: base(chance=[st.Chance(state=3, upper=1)]), P, r"chance\[0\].state: state index 3 out of range"),
    C("StochasticLQ(chance=[Chance(state=1.5, upper=1)], ...)", lambda: base(chance=[st.Chance(state=1.5, upper=1)]), P, r"chance\[0\].state: expected a state index or name"),
    C("StochasticLQ(chance=[Chance(state=True, upper=1)], ...)", lambda: base(chance=[st.Chance(state=True, upper=1)]), P, r"chance\[0\].state: expected a state index or name"),
    C("StochasticLQ(chance=[Chance(input='v', upper=1)], ...)", lambda: base(chance=[st.Chance(input="v", upper=1)]), P, r"chance\[0\].input: unknown input name 'v'"),
    C("StochasticLQ(chance=[Chance(c=[1, 1], upper=1)], ...)", lambda: base(chance=[st.Chance(c=[1.0, 1.0], upper=1)]), P, r"chance\[0\].c: expected shape \(1,\)"),
    C("StochasticLQ(chance='x <= 1', ...)", lambda: base(chance="x <= 1"), P, r"chance: expected a st.Chance or a list"),
    C("StochasticLQ(chance=[Variance(state=0)], ...)", lambda: base(chance=[st.Variance(state=0)]), P, r"chance\[0\]: expected st.Chance"),
    C("tightening_factor(0, 'cantelli')", lambda: tightening_factor(0.0, "cantelli"), P, r"risk: expected a probability in \(0, 1\)"),
    C("tightening_factor(0.1, 'markov')", lambda: tightening_factor(0.1, "markov"), P, r"rule: expected one of"),
    C("problem.replace(gamma=1)", lambda: base().replace(gamma=1), P, r"replace: unknown argument\(s\) \['gamma'\]"),
    # --- distributions -------------------------------------------------------------------------------------
    C("Normal(0, -1)", lambda: st.Normal(0, -1), P, r"Normal std: expected >= 0"),
    C("Normal('0', 1)", lambda: st.Normal("0", 1), P, r"Normal mean: expected a finite real number, got '0'"),
    C("Normal(nan, 1)", lambda: st.Normal(float("nan"), 1), P, r"Normal mean: expected a finite real number"),
    C("Normal(0, [1, 2])", lambda: st.Normal(0, [1, 2]), P, r"Normal std: expected a finite real number"),
    C("Uniform(1, 1)", lambda: st.Uniform(1, 1), P, r"Uniform: expected low < high"),
    C("Uniform(2, 1)", lambda: st.Uniform(2, 1), P, r"Uniform: expected low < high, got low=2.0, high=1.0"),
    C("Uniform('a', 1)", lambda: st.Uniform("a", 1), P, r"Uniform low: expected a finite real number"),
    C("Beta(0, 1)", lambda: st.Beta(0, 1), P, r"Beta: expected shapes a > 0 and b > 0"),
    C("Beta(1, -1)", lambda: st.Beta(1, -1), P, r"Beta: expected shapes a > 0 and b > 0"),
    C("Beta(1, 1, low=1, high=0)", lambda: st.Beta(1, 1, 1, 0), P, r"Beta: expected low < high"),
    C("Gamma(0)", lambda: st.Gamma(0), P, r"Gamma shape: expected > 0"),
    C("Gamma(1, scale=0)", lambda: st.Gamma(1, scale=0), P, r"Gamma scale: expected > 0"),
    C("Gamma(1, loc=inf)", lambda: st.Gamma(1, loc=float("inf")), P, r"Gamma loc: expected a finite real number"),
    C("Deterministic(nan)", lambda: st.Deterministic(float("nan")), P, r"Deterministic value: expected a finite real number"),
    C("Deterministic('x')", lambda: st.Deterministic("x"), P, r"Deterministic value: expected a finite real number"),
    C("Deterministic(True)", lambda: st.Deterministic(True), P, r"Deterministic value: expected a finite real number"),
    C("Chaos('fourier', [0, 1])", lambda: st.Chaos("fourier", [0, 1]), P, r"Chaos family: family: expected one of"),
    C("Chaos(3, [0, 1])", lambda: st.Chaos(3, [0, 1]), P, r"Chaos family: family: expected a string"),
    C("Chaos('hermite', [])", lambda: st.Chaos("hermite", []), P, r"Chaos coefficients: expected a non-empty 1-D sequence"),
    C("Chaos('hermite', ['a'])", lambda: st.Chaos("hermite", ["a"]), P, r"Chaos coefficients: expected a numeric array"),
    C("Chaos('hermite', [[0, 1], [1, 0]])", lambda: st.Chaos("hermite", [[0, 1], [1, 0]]), P, r"Chaos coefficients: expected a non-empty 1-D sequence"),
    C("Chaos('hermite', [0, nan])", lambda: st.Chaos("hermite", [0, float("nan")]), P, r"Chaos coefficients: expected finite numbers"),
    C("Chaos('laguerre', [0, 1], alpha=-2)", lambda: st.Chaos("laguerre", [0, 1], alpha=-2), P, r"Chaos family: family 'laguerre': alpha must be > -1"),
    C("Chaos('jacobi', [0, 1], beta=-1)", lambda: st.Chaos("jacobi", [0, 1], beta=-1), P, r"Chaos family: family 'jacobi': beta must be > -1"),
    C("Chaos('jacobi', [0, 1], alpha='a')", lambda: st.Chaos("jacobi", [0, 1], alpha="a"), P, r"Chaos alpha: expected a finite real number"),
    C("MultivariateNormal('ab', eye(2))", lambda: st.MultivariateNormal("ab", np.eye(2)), P, r"MultivariateNormal mean: expected a numeric array"),
    C("MultivariateNormal(zeros(2), eye(3))", lambda: st.MultivariateNormal(np.zeros(2), np.eye(3)), P, r"MultivariateNormal cov: expected shape \(2, 2\)"),
    C("MultivariateNormal(zeros(2), [[1, 1], [0, 1]])", lambda: st.MultivariateNormal(np.zeros(2), [[1, 1], [0, 1]]), P, r"MultivariateNormal cov: expected a symmetric matrix"),
    C("MultivariateNormal(zeros(2), [[1, 2], [2, 1]])", lambda: st.MultivariateNormal(np.zeros(2), [[1, 2], [2, 1]]), P, r"MultivariateNormal cov: expected positive semidefinite"),
    C("MultivariateNormal([0, nan], eye(2))", lambda: st.MultivariateNormal([0, float("nan")], np.eye(2)), P, r"MultivariateNormal mean: expected finite numbers"),
    C("MultivariateNormal([], [])", lambda: st.MultivariateNormal([], []), P, r"MultivariateNormal mean: expected a non-empty vector"),
    C("Normal(0, 1).sample(size=-1)", lambda: st.Normal(0, 1).sample(-1), P, r"size: expected None, a non-negative integer"),
    C("Uniform(0, 1).sample(size=1.5)", lambda: st.Uniform(0, 1).sample(1.5), P, r"size: expected None, a non-negative integer"),
    C("MultivariateNormal(zeros(2), eye(2)).sample(size='3')", lambda: st.MultivariateNormal(np.zeros(2), np.eye(2)).sample("3"), P, r"size: expected None"),
    C("family('fourier')", lambda: family("fourier"), P, r"family: expected one of"),
    C("real_number('1', 'std')", lambda: real_number("1", "std"), P, r"std: expected a finite real number, got '1'"),
    C("real_array([[1], [2, 3]], 'B', ...)", lambda: real_array([[1], [2, 3]], "B", "shape (2, 2)"), P, r"B: expected a numeric array \(shape \(2, 2\)\), got a ragged"),
    # --- solve -------------------------------------------------------------------------------------------------
    C("solve(problem, 0)", lambda: st.solve(base(), 0), P, r"N: expected a positive integer horizon, got 0"),
    C("solve(problem, -3)", lambda: st.solve(base(), -3), P, r"N: expected a positive integer horizon, got -3"),
    C("solve(problem, 2.5)", lambda: st.solve(base(), 2.5), P, r"N: expected a positive integer horizon, got 2.5"),
    C("solve(problem, '10')", lambda: st.solve(base(), "10"), P, r"N: expected a positive integer horizon, got '10'"),
    C("solve(problem, True)", lambda: st.solve(base(), True), P, r"N: expected a positive integer horizon, got True"),
    C("solve(problem, None)", lambda: st.solve(base(), None), P, r"N: expected a positive integer horizon, got None"),
    C("solve('cstr', 5)", lambda: st.solve("cstr", 5), P, r"problem: expected a st.StochasticLQ, got str"),
    C("solve(problem, 5, method='newton')", lambda: st.solve(base(), 5, method="newton"), P, r"method: expected 'auto' or one of"),
    C("solve(problem, 5, method=['pce'])", lambda: st.solve(base(), 5, method=["pce"]), P, r"method: expected 'auto' or one of"),
    C("solve(problem, 5, x0_mean=[1, 2])", lambda: st.solve(base(), 5, x0_mean=[1, 2]), P, r"x0_mean: expected a finite vector of shape \(1,\)"),
    C("solve(problem, 5, x0_mean=[nan])", lambda: st.solve(base(), 5, x0_mean=[float("nan")]), P, r"x0_mean: expected a finite vector"),
    C("solve(problem, 5, settings={'clarabel': 'tol=1e-9'})", lambda: st.solve(base(), 5, settings={"clarabel": "tol=1e-9"}), P, r"Settings.clarabel: expected a dict of option name \(str\) -> value"),
    C("solve(problem, 5, settings={'ipopt': {1: 2}})", lambda: st.solve(base(), 5, settings={"ipopt": {1: 2}}), P, r"Settings.ipopt: expected IPOPT option names \(str\)"),
    C("solve(problem, 5, settings={'casadi': [('expand', True)]})", lambda: st.solve(base(), 5, settings={"casadi": [("expand", True)]}), P, r"Settings.casadi: expected a dict"),
    C("solve(problem, 5, settings={'ipm': {'max_iter': 0}})", lambda: st.solve(base(), 5, settings={"ipm": {"max_iter": 0}}), P, r"Settings.ipm\['max_iter'\]: expected an integer ≥ 1, got 0"),
    C("solve(problem, 5, warm_start={'x': [0]})", lambda: st.solve(base(), 5, warm_start={"x": [0.0]}), P, r"warm_start: expected a dict with keys 'x', 'lam_g', 'lam_x'"),
    C("solve(problem, 5, method='pce', warm_start=<point of another horizon>)",
      lambda: st.solve(base(), 5, method="pce", warm_start=st.solve(base(), 3, method="pce").stats["warm"]), P,
      r"warm_start: expected 'x' of shape \(\d+,\) for this problem and horizon N = 5"),
    C("solve(problem, 5, check='yes')", lambda: st.solve(base(), 5, check="yes"), P, r"check: expected True or False"),
    C("solve(problem, 5, scaling=1)", lambda: st.solve(base(), 5, scaling=1), P, r"scaling: expected True or False"),
    C("check_horizon(0, 'horizons')", lambda: check_horizon(0, "horizons"), P, r"horizons: expected a positive integer horizon"),
    C("verify(problem, lifting, X[:-1], U)", lambda: verify(sol().problem, sol().lifting, sol().X[:-1], sol().U), P, r"X, U: expected shapes"),
    C("problem_scaling('cstr')", lambda: problem_scaling("cstr"), P, r"problem: expected a st.StochasticLQ, got str"),
    # --- the solution's methods --------------------------------------------------------------------------------------
    C("solution.covariance(-1)", lambda: sol().covariance(-1), P, r"k: expected an integer step in 0..4"),
    C("solution.covariance(9)", lambda: sol().covariance(9), P, r"k: expected an integer step in 0..4, got 9"),
    C("solution.covariance(1.5)", lambda: sol().covariance(1.5), P, r"k: expected an integer step"),
    C("solution.sample(0)", lambda: sol().sample(0), P, r"n: expected a positive number of samples"),
    C("solution.sample('a')", lambda: sol().sample("a"), P, r"n: expected a positive number of samples"),
    C("solution.sample_arrays(-1)", lambda: sol().sample_arrays(-1), P, r"n: expected a positive number of samples"),
    C("solution.simulate([1, 2], w)", lambda: sol().simulate([1.0, 2.0], np.zeros((4, 1))), P, r"x0: expected shape \(1,\)"),
    C("solution.simulate([1], zeros((2, 1)))", lambda: sol().simulate([1.0], np.zeros((2, 1))), P, r"w: expected shape \(4, 1\) \(one row per step\)"),
    C("solution.simulate([5], zeros((4, 1)))  # outside U[0.6, 1.4]", lambda: sol().simulate([5.0], np.zeros((4, 1))), P, r"x0: the realisation \[5.\] is outside the support"),
    C("solution.coefficient_frame('hermite')", lambda: sol().coefficient_frame("hermite"), P, r"convention: expected 'orthonormal' or 'monic'"),
    # --- sweeps, closed loop, files ----------------------------------------------------------------------------------
    C("sweep(problem, [])", lambda: st.sweep(base(), [], progress=False), P, r"horizons"),
    C("sweep(problem, [3, 0])", lambda: st.sweep(base(), [3, 0], progress=False), P, r"horizons: expected a positive integer"),
    C("sweep(problem, 10)", lambda: st.sweep(base(), 10, progress=False), P, r"horizons"),
    C("sweep('cstr', [3])", lambda: st.sweep("cstr", [3], progress=False), P, r"problem"),
    C("sweep(problem, [3], errors='ignore')", lambda: st.sweep(base(), [3], errors="ignore", progress=False), P, r"errors"),
    C("mpc(problem, 0, 5)", lambda: st.mpc(base(), 0, 5, progress=False), P, r"N"),
    C("mpc(problem, 3, 0)", lambda: st.mpc(base(), 3, 0, progress=False), P, r"steps"),
    C("mpc(problem, 3, 5, runs=0)", lambda: st.mpc(base(), 3, 5, runs=0, progress=False), P, r"runs"),
    C("mpc('cstr', 3, 5)", lambda: st.mpc("cstr", 3, 5, progress=False), P, r"problem"),
    C("sweep(problem, [3]).sample(10, seed=-1)", lambda: st.sweep(st.examples.scalar_noise(), [3], progress=False).sample(10, -1), P, r"seed: expected a non-negative integer"),
    C("mpc(problem, 3, 4).summarize(burn_in=9)", lambda: _loop().summarize(burn_in=9), P, r"burn_in: expected an integer step in 0..3"),
    C("mpc(problem, 3, 4).summarize(level=1.5)", lambda: _loop().summarize(level=1.5), P, r"level: expected a confidence level in \(0, 1\)"),
    C("plotting.closed_loop_trajectories('loop')", lambda: st.plotting.closed_loop_trajectories("loop"), P, r"closed_loop"),
    C("examples.motivating(x0='1')", lambda: st.examples.motivating(x0="1"), P, r"Deterministic value: expected a finite real number"),
    C("examples.scalar_noise(prob=2)", lambda: st.examples.scalar_noise(prob=2.0), P, r"Chance prob: expected a probability in \(0, 1\)"),
    C("examples.scalar_noise(lower=3)", lambda: st.examples.scalar_noise(lower=3.0), P, r"Chance: expected lower < upper"),
    C("examples.cstr_variance(gamma=-1)", lambda: st.examples.cstr_variance(gamma=-1.0), P, r"Variance weight: expected a finite number >= 0"),
    C("load_spec('missing.toml')", lambda: st.load_spec("/nonexistent/missing.toml"), P, r"missing.toml"),
    C("load_sweep('missing-dir')", lambda: st.load_sweep("/nonexistent/missing-dir"), P, r"missing-dir"),
]

#: Data whose answer is a typed *solve* outcome, decided before IPOPT runs.
INFEASIBLE_CASES: list[Case] = [
    C("solve(scalar_noise(lower=-2, upper=1.2), 5)  # X0 ~ U[0.6, 1.4] already violates it",
      lambda: st.solve(st.examples.scalar_noise(lower=-2.0, upper=1.2), 5), st.InfeasibleError,
      r"chance constraint 0 .* violated at k = 0 by the initial distribution alone"),
    C("solve(x+ = 2x + u + w, w ~ N(0, 0.5²), P[-0.5 ≤ x ≤ 0.5] ≥ 0.5, x0 = 0)",
      lambda: st.solve(st.examples.scalar_noise(lower=-0.5, upper=0.5, prob=0.5).replace(x0=[0.0]), 5),
      st.InfeasibleError, r"cannot hold at k = 1: the noise entering at that step alone"),
    C("solve(P[x ≥ 0.7] ≥ 0.8 and P[x ≤ 0.8] ≥ 0.8, w ~ N(0, 0.1²))",
      lambda: st.solve(base(x0=[0.75], w=[st.Normal(0, 0.1)], chance=[st.Chance(state=0, lower=0.7),
                                                                      st.Chance(state=0, upper=0.8)]), 4),
      st.InfeasibleError, r"chance constraints 0 .* and 1 .* contradict each other at k = 1"),
    C("solve(P[u ≥ 1] ≥ 0.8 and P[u ≤ 0.5] ≥ 0.8)",
      lambda: st.solve(base(chance=[st.Chance(input=0, lower=1.0), st.Chance(input=0, upper=0.5)]), 4),
      st.InfeasibleError, r"chance constraints 0 .* and 1 .* contradict each other at k = 0"),
]


def _run(case: Case):
    with pytest.raises(case.error, match=case.match) as info:
        case.thunk()
    return info.value


def _param(case: Case):
    marks = [pytest.mark.xfail(reason=case.open_issue, strict=True)] if case.open_issue else []
    return pytest.param(case, id=case.call, marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_bad_input_is_refused_with_a_named_argument(case, reliability_record):
    if case.open_issue:
        try:
            case.thunk()
        except Exception as exc:  # recorded as it is: the gap is the point
            reliability_record.setdefault("open_inputs", []).append(
                {"call": case.call, "error": type(exc).__name__, "message": str(exc), "issue": case.open_issue})
    err = _run(case)
    if case.error is P:
        assert isinstance(err, ValueError)  # ProblemError is a ValueError
    reliability_record.setdefault("bad_inputs", []).append(
        {"call": case.call, "error": type(err).__name__, "message": str(err)})


@pytest.mark.parametrize("case", INFEASIBLE_CASES, ids=[c.call for c in INFEASIBLE_CASES])
def test_data_infeasibility_is_typed_before_any_solve(case, reliability_record, monkeypatch):
    # the early checks must answer: IPOPT must not even be called
    solve_module = importlib.import_module("stochtp.solve")

    def no_solver(*args, **kwargs):
        raise AssertionError("the solver ran although the data decide infeasibility")

    monkeypatch.setattr(solve_module, "run_scaled", no_solver)
    err = _run(case)
    assert err.status.startswith("infeasible") and err.horizon is not None
    reliability_record.setdefault("infeasible_inputs", []).append(
        {"call": case.call, "error": type(err).__name__, "status": err.status, "message": str(err)})


# --- every solver outcome is classified -------------------------------------------------------------

def _corrupting(kind):
    """A solution method returning the true optimum with one defect, and 'Solve_Succeeded'."""
    from stochtp.methods import METHODS as methods

    true_pce = methods["pce"].run

    def method(problem, N, lifting, **kw):
        raw = true_pce(problem, N, lifting, **kw)
        if kind == "dynamics":
            raw.X[3, 0, 0] += 1e-4
        elif kind == "causality":
            raw.U[1, 0, lifting.birth > 1] = 1e-3  # U(1) sees W(1), W(2), …
        elif kind == "non_finite":
            raw.U[2, 0, 0] = np.nan
        raw.status = "Solve_Succeeded"
        return raw

    return method


OUTCOME = importlib.import_module("stochtp.solve")


@pytest.mark.parametrize("kind,status,match", [
    ("dynamics", "check_failed", r"dynamics_residual = .* > 1e-06"),
    ("causality", "check_failed", r"causality_residual = .* > 1e-06"),
    ("non_finite", "non_finite", r"non-finite coefficients"),
])
def test_a_corrupted_solution_is_never_returned_as_success(kind, status, match, monkeypatch, reliability_record):
    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=_corrupting(kind)))
    with pytest.raises(st.SolveError, match=match) as err:
        st.solve(st.examples.scalar_noise(), 6, method="pce")
    assert err.value.status == status and err.value.horizon == 6
    reliability_record.setdefault("outcomes", []).append(
        {"case": f"IPOPT says 'Solve_Succeeded', solution corrupted ({kind})", "error": type(err.value).__name__,
         "status": err.value.status, "message": str(err.value)})


def test_a_solution_violating_a_chance_constraint_is_refused(monkeypatch, reliability_record):
    # the optimum without the constraint: consistent dynamics and causality, same basis, but it
    # breaks P[-2 ≤ x ≤ 2] ≥ 0.8 near the end of the horizon
    free = st.solve(st.examples.scalar_noise().replace(chance=[]), 12, method="pce")
    true_pce = OUTCOME.METHODS["pce"].run

    def method(problem, N, lifting, **kw):
        raw = true_pce(problem, N, lifting, **kw)
        raw.X, raw.U = free.X.copy(), free.U.copy()
        return raw

    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=method))
    with pytest.raises(st.SolveError, match=r"chance_violation = .* > 1e-09") as err:
        st.solve(st.examples.scalar_noise(), 12, method="pce")
    assert err.value.status == "check_failed"
    # the probability the rule promises is broken too (Cantelli's bound exceeds the risk)
    assert "probability_shortfall" in err.value.failed
    reliability_record.setdefault("outcomes", []).append(
        {"case": "IPOPT says 'Solve_Succeeded', solution violates a chance constraint",
         "error": type(err.value).__name__, "status": err.value.status, "message": str(err.value)})


def _certificate_checks(err, N):
    """An InfeasibleError from the solver: proved by a verified Clarabel certificate."""
    cert = err.certificate
    assert err.status == "PrimalInfeasible" and err.horizon == N and err.iterations > 0
    assert 0 < cert.weight <= 1 and 0 <= cert.step <= N and cert.side in ("lower", "upper")
    assert cert.residual < 1e-6 and cert.gap < 0  # the Farkas conditions A'y ≈ 0, b'y < 0
    return cert


def test_ipopt_infeasibility_is_an_infeasible_error(reliability_record):
    # x0 = 6, x+ = 0.5x + u with |u| ≤ 0.1 (hard: deterministic), but x ≥ 5 at every step: x(1) ≤ 3.1.
    # No single constraint contradicts the data; only the solver can find that out.  IPOPT's report
    # of infeasibility is no proof (the NLP is not convex in general): the conic path certifies it.
    p = base(x0=[6.0], w=[0.0], chance=[st.Chance(input=0, lower=-0.1, upper=0.1), st.Chance(state=0, lower=5)])
    with pytest.raises(st.InfeasibleError, match=r"Clarabel returned 'PrimalInfeasible' with a verified "
                                                 r"infeasibility certificate") as err:
        st.solve(p, 4, method="pce")
    cert = _certificate_checks(err.value, 4)
    assert cert.constraint == 1 and cert.side == "lower" and cert.label == p.chance_rows[1].label  # x ≥ 5
    assert "Infeasible_Problem_Detected" in err.value.claim  # what IPOPT said
    runs = err.value.attempts
    assert [a.method for a in runs] == ["pce", "conic"]
    assert runs[0].status == "Infeasible_Problem_Detected" and runs[0].iterations > 0
    assert (runs[1].status, runs[1].outcome) == ("PrimalInfeasible", "infeasible")
    # the conic path alone (and "auto") gives the same certificate, in one run
    for method in ("conic", "auto"):
        with pytest.raises(st.InfeasibleError) as direct:
            st.solve(p, 4, method=method)
        assert direct.value.certificate.constraint == 1 and [a.method for a in direct.value.attempts] == ["conic"]
    reliability_record.setdefault("outcomes", []).append(
        {"case": "x ≥ 5 from x0 = 6 with |u| ≤ 0.1, x+ = 0.5x + u", "error": type(err.value).__name__,
         "status": err.value.status, "message": str(err.value)})


def test_an_unbounded_nlp_is_an_unbounded_error(reliability_record):
    """No accepted problem is unbounded: with R ≻ 0 and [[Q, S], [S', R]] ⪰ 0 the substitution
    v = u + R⁻¹S'x (lower triangular in time, invertible) gives stage costs ≥ v'Rv, so the cost
    is a strictly convex quadratic of the inputs (docs/reliability.md).  Bypassing validation
    (R = 0 with r ≠ 0: min Σ u) shows what IPOPT then reports, and that it is classified."""
    p = base(r=[1.0])
    object.__setattr__(p, "R", np.zeros((1, 1)))  # not possible through the constructor (nor after it)
    with pytest.raises(st.UnboundedError, match=r"IPOPT returned 'Diverging_Iterates'") as err:
        st.solve(p, 4, method="pce", scaling=False)
    assert err.value.status == "Diverging_Iterates"
    with pytest.raises(st.ProblemError, match=r"R: expected positive definite.*unbounded"):
        base(r=[1.0], R=0.0)
    reliability_record.setdefault("outcomes", []).append(
        {"case": "min Σ E[u] (R = 0 forced past validation)", "error": type(err.value).__name__,
         "status": err.value.status, "message": str(err.value)})


def test_an_exception_inside_the_solver_is_a_solve_error(monkeypatch, reliability_record):
    def method(problem, N, lifting, **kw):
        raise RuntimeError("Error in Function::call for 'stochtp_pce' [IpoptInterface]")

    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=method))
    with pytest.raises(st.SolveError, match=r"failed inside the solver") as err:
        st.solve(st.examples.scalar_noise(), 5, method="pce")
    assert err.value.status == "solver_exception" and isinstance(err.value.__cause__, RuntimeError)
    reliability_record.setdefault("outcomes", []).append(
        {"case": "an exception inside CasADi/IPOPT", "error": type(err.value).__name__,
         "status": err.value.status, "message": str(err.value)})


def _reporting(status, calls=None):
    """A solution method that runs the true full PCE NLP and reports ``status`` instead."""
    true_pce = OUTCOME.METHODS["pce"].run

    def method(problem, N, lifting, **kw):
        if calls is not None:
            calls.append(N)
        raw = true_pce(problem, N, lifting, **kw)
        raw.status = status
        return raw

    return method


def test_auto_solves_the_convex_problem_and_never_an_nlp(monkeypatch):
    p = st.examples.scalar_noise()
    calls = []
    monkeypatch.setitem(OUTCOME.METHODS, "moment", OUTCOME.METHODS["moment"].replace(run=_reporting("Restoration_Failed", calls)))
    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=_reporting("Restoration_Failed", calls)))
    sol = st.solve(p, 12)
    assert calls == []  # neither NLP ran
    assert sol.stats["method"] == "conic" and sol.status == "Solved"
    assert [(a.method, a.outcome) for a in sol.stats["attempts"]] == [("conic", "accepted")]
    assert "fallback" not in sol.stats and "polished" not in sol.stats
    assert sol.stats["check"]["chance_violation"] <= 1e-9
    for method in ("moment", "pce"):  # an explicit method is never replaced
        with pytest.raises(st.SolveError, match="Restoration_Failed") as err:
            st.solve(p, 12, method=method)
        assert type(err.value) is st.SolveError and err.value.status == "Restoration_Failed"
        assert [(a.method, a.outcome) for a in err.value.attempts] == [(method, "failed")]
    assert calls == [12, 12]


def test_an_nlp_claiming_a_feasible_problem_infeasible_is_contradicted(monkeypatch, reliability_record):
    # IPOPT's report of infeasibility on Example 1, which is feasible: the conic path solves it, so the
    # claim is refused as unproved, never raised as an InfeasibleError
    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=_reporting("Infeasible_Problem_Detected")))
    p = st.examples.scalar_noise()
    with pytest.raises(st.SolveError, match=r"reported 'Infeasible_Problem_Detected', but the problem is "
                                            r"feasible.*no proof") as err:
        st.solve(p, 12, method="pce")
    assert not isinstance(err.value, st.InfeasibleError)
    assert err.value.status == "Infeasible_Problem_Detected" and err.value.horizon == 12
    assert [(a.method, a.outcome) for a in err.value.attempts] == [("pce", "not_certified"),
                                                                         ("conic", "accepted")]
    assert st.solve(p, 12).success  # the problem is feasible indeed
    reliability_record.setdefault("outcomes", []).append(
        {"case": "IPOPT says 'Infeasible_Problem_Detected' on a feasible problem", "error": type(err.value).__name__,
         "status": err.value.status, "message": str(err.value)})


def test_statuses_map_to_their_error_classes():
    from stochtp.errors import classify_status

    assert classify_status("Solve_Succeeded") is None
    assert classify_status("Infeasible_Problem_Detected") is st.InfeasibleError
    assert classify_status("Diverging_Iterates") is st.UnboundedError
    for status in ("Maximum_Iterations_Exceeded", "Restoration_Failed", "Error_In_Step_Computation",
                   "Invalid_Number_Detected", "Not_Enough_Degrees_Of_Freedom", "User_Requested_Stop"):
        assert classify_status(status) is st.SolveError
    assert issubclass(st.InfeasibleError, st.SolveError) and issubclass(st.UnboundedError, st.SolveError)
    assert issubclass(st.ProblemError, ValueError)


def test_a_point_missing_only_a_chance_constraint_is_refused_not_re_solved(monkeypatch):
    true_pce = OUTCOME.METHODS["pce"].run
    calls = []

    def method(problem, N, lifting, **kw):
        calls.append(kw["settings"])
        raw = true_pce(problem, N, lifting, **kw)
        # widen X(N) on the germs U(N-1) sees, through U(N-1): dynamics and causality intact,
        # only λ·std of x(N) moves past the bound (x+ = 2x + u: B = 1)
        seen = np.flatnonzero(lifting.birth < N)[1:]
        delta = 0.01 * raw.X[N, :, seen]
        raw.X[N, :, seen] += delta
        raw.U[N - 1, :, seen] += delta
        return raw

    monkeypatch.setitem(OUTCOME.METHODS, "pce", OUTCOME.METHODS["pce"].replace(run=method))
    p = st.examples.scalar_noise()
    for options in (None, {"tol": 1e-8}):
        calls.clear()
        with pytest.raises(st.SolveError, match="chance_violation") as err:
            st.solve(p, 12, method="pce", settings=st.Settings(ipopt=options or {}))
        assert calls == [st.Settings(ipopt=options or {})]  # one run, with those options: no polishing re-solve
        assert "chance_violation" in err.value.failed and "dynamics_residual" not in err.value.failed
        assert err.value.status == "check_failed" and not isinstance(err.value, st.InfeasibleError)
        assert [(a.method, a.status, a.outcome) for a in err.value.attempts] == \
            [("pce", "check_failed", "failed")]
    # "auto" never calls the NLP: the conic path answers, inside the constraint
    calls.clear()
    sol = st.solve(p, 12)
    assert calls == [] and sol.stats["method"] == "conic" and sol.stats["check"]["chance_violation"] <= 1e-9
