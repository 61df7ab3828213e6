"""API consistency: one spelling per notion, the old spelling kept with a DeprecationWarning."""

import warnings

import numpy as np
import pandas as pd
import pytest

import stochtp as st
from stochtp.density import DensityApproximationWarning
from stochtp.problem import problem_from_dict
from stochtp.spec import SpecError, parse_spec

SCALAR_SPEC = """
[system]
A = 2.0
B = 1.0
x0 = [{dist = "uniform", low = 0.6, high = 1.4}]
w = [{dist = "normal", mean = 0.0, std = 0.5}]
[cost]
R = 1.0
[sweep]
horizons = [6]
"""


def _line_of(text: str, marker: str = "#<-") -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if marker in line)


@pytest.fixture(scope="module")
def grid_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid")
    live = st.sweep(st.examples.cstr_variance(), [5, 8], grid={"gamma": [0.0, 1e2]}, store=path, progress=False)
    return path, live


# 1. Chaos(family=...) ---------------------------------------------------------------------------

def test_chaos_takes_family_as_in_its_docstring_and_repr():
    w = st.Chaos(family="hermite", coefficients=[0, 1])
    assert w.family.name == "hermite" and w.variance == 1.0
    assert repr(w) == "Chaos(family='hermite', coefficients=[0.0, 1.0])"
    assert eval(repr(w), {"Chaos": st.Chaos}) == w
    assert st.Chaos("hermite", [0, 1]) == w  # positional
    lag = st.Chaos(family="laguerre", coefficients=[1.0, 0.5], alpha=2.0)
    assert st.Chaos(family=lag.family, coefficients=[1.0, 0.5]) == lag


def test_chaos_needs_a_family():
    with pytest.raises(st.ProblemError, match="Chaos family: missing"):
        st.Chaos(coefficients=[0, 1])
    with pytest.raises(TypeError, match="family_name"):
        st.Chaos(family_name="legendre", coefficients=[0.0, 0.3])


# 2. Sweep.sample(n) without a seed ----------------------------------------------------------------

def test_sweep_sample_seed_is_optional_like_solution_sample():
    sw = st.sweep(st.examples.scalar_noise(), [3, 5], progress=False)
    a, b = sw.sample(4), sw.sample(4)
    assert list(a.columns) == ["N", "sample", "k", "variable", "value"] and len(a) == len(b)
    assert not a.equals(b)  # fresh entropy when no seed is given
    assert sw.sample(4, seed=7).equals(sw.sample(4, 7))
    assert sw.sample(4, np.random.default_rng(3)).equals(sw.sample(4, np.random.default_rng(3)))
    with pytest.raises(st.ProblemError, match="seed"):
        sw.sample(4, seed=-1)
    assert len(sw[3].sample(4)) == len(sw[3].sample(4, seed=None))


# 3. state_names / input_names in specs --------------------------------------------------------------

def test_spec_accepts_the_constructor_names_of_states_and_inputs():
    long = parse_spec(SCALAR_SPEC.replace("B = 1.0", 'B = 1.0\nstate_names = ["x"]\ninput_names = ["u"]'))
    short = parse_spec(SCALAR_SPEC.replace("B = 1.0", 'B = 1.0\nstates = ["x"]\ninputs = ["u"]'))
    assert long.problem.state_names == ("x",) and long.problem.input_names == ("u",)
    assert long.problem.spec_hash() == short.problem.spec_hash()
    spec = st.examples.cstr().to_spec()
    names = {"states": spec.pop("state_names"), "inputs": spec.pop("input_names")}
    assert problem_from_dict({**spec, **names}).spec_hash() == st.examples.cstr().spec_hash()


def test_spec_refuses_both_spellings_of_a_name_list():
    text = SCALAR_SPEC.replace("B = 1.0", 'B = 1.0\nstates = ["x"]\nstate_names = ["y"]  #<-')
    with pytest.raises(SpecError, match="states or state_names, not both") as info:
        parse_spec(text, "both.toml")
    assert info.value.line == _line_of(text) and info.value.key == "system.state_names"
    text = SCALAR_SPEC.replace("B = 1.0", 'B = 1.0\nstate_names = ["x", "y"]  #<-')
    with pytest.raises(SpecError, match="1 non-empty strings") as info:
        parse_spec(text)
    assert info.value.line == _line_of(text) and info.value.key == "system.state_names"


# 4. Normal.mean / Normal.std -------------------------------------------------------------------------

def test_normal_parameters_are_mean_and_std_like_uniform_low_high():
    d = st.Normal(1.5, 0.25)
    assert (d.mean, d.std) == (1.5, 0.25)
    assert d.to_spec() == {"dist": "normal", "mean": 1.5, "std": 0.25}
    tiny = st.Normal(0.0, 1e-170)  # the parameter exactly, not sqrt(std²) (which underflows)
    assert tiny.std == 1e-170
    assert not hasattr(d, "mean_") and not hasattr(d, "std_")


def test_the_scaled_path_rebuilds_the_normal_laws():
    p = st.StochasticLQ(1.0, 1.0, x0=[st.Normal(1e3, 2e2)], w=[st.Normal(0.0, 1e2)], Q=1.0, R=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = st.solve(p, 4)
    assert sol.success
    # the state's mean and variance at k = 0 are the law's, whatever the scaling
    assert sol.state_mean[0, 0] == pytest.approx(1e3, rel=1e-9)
    assert sol.state_variance[0, 0] == pytest.approx(4e4, rel=1e-9)


# 5. ClosedLoop.moments is a property ----------------------------------------------------------------

@pytest.fixture(scope="module")
def closed_loop():
    return st.mpc(st.examples.scalar_noise(), 6, 4, runs=5, seed=0, progress=False)


def test_closed_loop_moments_is_a_property_like_solution_moments(closed_loop):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        mom = closed_loop.moments
        closed_loop.compare()
        st.plotting.closed_loop_trajectories(closed_loop)
    assert isinstance(mom, pd.DataFrame)
    assert list(mom.columns) == ["k", "variable", "mean", "variance", "runs"]
    assert len(mom) == 5 + 4  # x at k = 0..4, u at k = 0..3
    mom["extra"] = 1.0  # a new frame at each access: changing one changes nothing else
    assert "extra" not in closed_loop.moments.columns


def test_moments_frames_share_one_column_vocabulary(closed_loop):
    core = ["variable", "mean", "variance"]
    problem = st.examples.scalar_noise()
    assert list(st.solve(problem, 6).moments.columns) == ["k", *core]
    assert list(closed_loop.moments.columns) == ["k", *core, "runs"]
    assert list(closed_loop.compare().moments.columns) == ["k", *core, "runs", "stationary_mean",
                                                            "stationary_variance"]
    assert list(st.stationary(problem).moments.columns) == core
    periodic = problem.replace(chance=(), w=lambda k: [st.Normal(0.0, 0.5 if k % 2 == 0 else 1.0)])
    assert list(st.stationary(periodic, period=2).moments.columns) == ["phase", *core]
    # the closed loop's columns hold the ensemble's moments (numpy over the runs)
    mom = closed_loop.moments.query("variable == 'x'")
    x = closed_loop.states[:, :, 0]
    np.testing.assert_allclose(mom["mean"], x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(mom["variance"], x.var(axis=0, ddof=1), rtol=1e-12)
    assert (mom["runs"].to_numpy() == closed_loop.runs).all()


def test_closed_loop_moments_is_a_plain_frame(closed_loop):
    assert type(closed_loop.moments) is pd.DataFrame
    with pytest.raises(TypeError):
        closed_loop.moments()


# 6. Sweep keys -----------------------------------------------------------------------------------

def test_a_wrong_sweep_key_names_the_valid_keys(grid_store):
    _, sw = grid_store
    with pytest.raises(KeyError, match=r"indexed by tuples \(N, gamma\).*\(5, 0\.0\)") as info:
        sw[20]
    assert "sw[5, 0.0]" in str(info.value)
    with pytest.raises(KeyError, match=r"no point \(5, 3\.0\).*valid keys"):
        sw[5, 3.0]
    with pytest.raises(KeyError, match="valid keys"):
        sw[[5]]  # unhashable: still a KeyError
    assert sw[5, 0.0] is sw.solutions[(5, 0.0)]
    plain = st.sweep(st.examples.scalar_noise(), [3, 4], progress=False)
    with pytest.raises(KeyError, match=r"valid keys N: 3, 4"):
        plain[20]
    with pytest.raises(KeyError, match="without a grid is indexed by the horizon N alone"):
        plain[3, 1.0]


# 7. load_sweep of a grid store ---------------------------------------------------------------------

def test_a_loaded_grid_sweep_carries_its_problems(grid_store):
    path, live = grid_store
    loaded = st.load_sweep(path)
    assert loaded.problem is not None
    assert loaded.problem.spec_hash() == live.problem.spec_hash() == st.examples.cstr_variance().spec_hash()
    for key, sol in live.solutions.items():
        assert loaded[key].problem.spec_hash() == sol.problem.spec_hash()
    one_point = {N: loaded[N, 1e2] for N in loaded.horizons}
    tp = st.turnpike(one_point)
    assert tp.max_count >= 0


# 8. one DensityApproximationWarning per constraint report -----------------------------------------------

def test_constraint_report_warns_once():
    sol = st.solve(st.examples.four_tank(), 4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # the usual display: one per distinct message and place
        rep = sol.constraint_report(n_samples=500)
    approx = [w for w in caught if issubclass(w.category, DensityApproximationWarning)]
    assert len(approx) == 1, [str(w.message) for w in approx]
    assert approx[0].filename == __file__  # points at the caller
    assert f"{int((rep['method'] == 'kde').sum())} of {len(rep)} rows" in str(approx[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DensityApproximationWarning)
        st.solve(st.examples.scalar_noise(), 6).constraint_report(n_samples=200)  # exact: no warning


# 9. [[variance]] needs its weight ----------------------------------------------------------------------

def test_a_variance_table_without_weight_is_refused():
    text = SCALAR_SPEC + "[[variance]]  #<-\nstate = 0\n"
    with pytest.raises(SpecError, match="missing") as info:
        parse_spec(text, "w.toml")
    assert info.value.key == "variance[0].weight" and info.value.line == _line_of(text)
    assert str(info.value).startswith(f"w.toml:{info.value.line}: variance[0].weight: missing")
    assert parse_spec(text.replace("state = 0", "state = 0\nweight = 2.0")).problem.variance_rows[0][2] == 2.0


# 10. precise key paths inside a distribution ---------------------------------------------------------------

@pytest.mark.parametrize("old, new, key, words", [
    ('x0 = [{dist = "uniform", low = 0.6, high = 1.4}]', 'x0 = [{dist = "normal", mean = 1.0, std = -0.1}]  #<-',
     "system.x0[0].std", "expected >= 0"),
    ('w = [{dist = "normal", mean = 0.0, std = 0.5}]', 'w = [{dist = "gamma", shape = 2.0, scale = 0.0}]  #<-',
     "system.w[0].scale", "expected > 0"),
    ('x0 = [{dist = "uniform", low = 0.6, high = 1.4}]', 'x0 = [{dist = "uniform", low = 1.6, high = 1.4}]  #<-',
     "system.x0[0]", "low < high"),
    ('x0 = [{dist = "uniform", low = 0.6, high = 1.4}]', 'x0 = {dist = "mvnormal", mean = [0.0], cov = [[-1.0]]}  #<-',
     "system.x0.cov", "positive semidefinite"),
])
def test_an_error_inside_a_distribution_names_its_key_path(old, new, key, words):
    text = SCALAR_SPEC.replace(old, new)
    with pytest.raises(SpecError, match=words) as info:
        parse_spec(text, "d.toml")
    assert info.value.key == key and info.value.line == _line_of(text)
    assert str(info.value).startswith(f"d.toml:{info.value.line}: {key}: ")


def test_problem_from_dict_names_the_key_path_too():
    spec = st.examples.scalar_noise().to_spec()
    spec["w"] = [{"dist": "normal", "mean": 0.0, "std": -1.0}]
    with pytest.raises(st.ProblemError, match=r"^w\[0\]\.std: expected >= 0"):
        problem_from_dict(spec)


# 11. Solution.simulate goes through the problem's validated noise -----------------------------------------

_MONOTONE = st.Chaos("legendre", [0.0, 0.5, 0.05])  # increasing on [-1, 1]: invertible


def _noise_problem(noise):
    # of order one: solved as given (no rescaled copy of the problem)
    return st.StochasticLQ(0.5, 1.0, x0=[st.Normal(0.0, 0.5)], w=noise, Q=1.0, R=1.0)


def test_simulate_calls_the_noise_callable_through_the_problem():
    calls = []

    def once(k):  # a stream: a second call for the same step is an error of the caller
        if k in calls:
            raise RuntimeError(f"step {k} asked twice")
        calls.append(k)
        return [_MONOTONE]

    sol = st.solve(_noise_problem(once), 3)
    traj = sol.simulate([0.05], [[0.02], [0.1], [-0.03]])
    assert set(calls) >= {0, 1, 2} and len(set(calls)) == len(calls)
    assert list(traj.columns) == ["k", "variable", "value"]
    w = traj.pivot(index="k", columns="variable", values="value")
    assert w.loc[1, "x1"] == pytest.approx(0.5 * 0.05 + w.loc[0, "u1"] + 0.02)


def test_simulate_maps_a_generator_of_distributions_to_germs():
    def gen(k):
        return (d for d in [_MONOTONE])

    sol = st.solve(_noise_problem(gen), 3)
    ref = st.solve(_noise_problem(lambda k: [_MONOTONE]), 3)
    w = [[0.02], [0.1], [-0.03]]
    pd.testing.assert_frame_equal(sol.simulate([0.05], w), ref.simulate([0.05], w))


def test_a_noise_callable_that_fails_later_is_a_problem_error_naming_it():
    def bad(k):
        if k >= 2:
            raise ValueError("no data for this step")
        return [_MONOTONE]

    with pytest.raises(st.ProblemError, match=r"^w: the noise callable raised ValueError.*at k = 2"):
        st.solve(_noise_problem(bad), 3)


# 10. typed records of what a call did ------------------------------------------------------------------

def test_the_stats_of_every_result_are_typed_read_only_records(closed_loop):
    import dataclasses

    problem = st.examples.scalar_noise()
    sol, stat = st.solve(problem, 6), st.stationary(problem)
    assert isinstance(sol.stats, st.SolverStats)
    assert isinstance(stat.stats, st.StationaryStats) and isinstance(closed_loop.stats, st.ClosedLoopStats)
    for record in (sol.stats, stat.stats, closed_loop.stats):
        with pytest.raises(dataclasses.FrozenInstanceError):
            record.solve_s = 1.0
        assert isinstance(record.as_dict(), dict)
    # no chance constraint binds here: the closed form, whose check holds the spectral radius of
    # A - BK = 2 - 1.5
    assert stat.gain[0, 0] == pytest.approx(1.5)
    assert stat.stats.solver_status == "closed_form" and stat.stats.check["spectral_radius"] == pytest.approx(0.5)
    assert closed_loop.stats.as_dict()["builds"] == closed_loop.stats.builds >= 1
    assert closed_loop.stats.wall_s == closed_loop.summary.loc[0, "wall_s"]


def test_one_vocabulary_of_constraint_frames(closed_loop):
    problem = st.examples.scalar_noise()
    lead = ["constraint", "label", "side", "bound", "mean", "std", "tightening", "margin", "prob"]
    assert list(st.stationary(problem).constraints.columns) == [*lead, "active"]
    rep = st.solve(problem, 4).constraint_report(n_samples=100)
    assert list(rep.columns[:10]) == [*lead[:2], "k", *lead[2:]]
    v = closed_loop.violations()
    assert {"constraint", "label", "k", "prob", "ci_low", "ci_high"} <= set(v.columns)
    assert list(closed_loop.summary.columns[:6]) == ["N", "steps", "runs", "completed", "burn_in", "cost"]
    assert len(closed_loop.summary) == 1 and isinstance(closed_loop.stage_costs, np.ndarray)
