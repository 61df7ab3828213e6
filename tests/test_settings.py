"""One settings object, ``st.Settings``: every field reaches the code that uses it, partial options
keep the defaults, the former keywords merge into it (and win), and unknown names are refused with
the close matches before any solver runs."""

import dataclasses
import pickle
import sys

import numpy as np
import pytest

import stochtp as st
from stochtp import settings as settings_module
from stochtp.settings import DEFAULT_SETTINGS, resolve_settings
from stochtp.store import StoreError
from stochtp.transcribe import pce as pce_module
from stochtp.transcribe.base import DEFAULT_CLARABEL, DEFAULT_IPOPT, TIGHT_IPOPT
from stochtp.transcribe.ipopt_options import IPOPT_OPTIONS

solve_module = sys.modules["stochtp.solve"]


@pytest.fixture
def captured_nlp_options(monkeypatch):
    """The options every NLP of the test is built with (as CasADi receives them)."""
    seen = []
    original = pce_module.nlpsol

    def capture(name, nlp, options):
        seen.append(options)
        return original(name, nlp, options)

    monkeypatch.setattr(pce_module, "nlpsol", capture)
    monkeypatch.setattr(sys.modules["stochtp.transcribe.moment"], "nlpsol", capture)
    return seen


def fresh(problem):
    """The same problem as a new object: nothing compiled for it is cached yet."""
    return problem.replace()


# --- the object --------------------------------------------------------------------------------

def test_defaults_are_the_documented_module_constants():
    s = st.Settings()
    assert s == DEFAULT_SETTINGS and repr(s) == "Settings()"
    assert dict(s.ipopt) == DEFAULT_IPOPT and dict(s.ipopt_chance) == TIGHT_IPOPT
    assert dict(s.clarabel) == DEFAULT_CLARABEL and dict(s.casadi) == {}
    assert [dict(r) for r in s.conic_retries] == list(solve_module.CONIC_RETRIES)
    assert (s.moment_first_above, s.conic_time, s.gain_tol) == (solve_module.MOMENT_FIRST_ABOVE,
                                                              solve_module.CONIC_TIME, solve_module.GAIN_TOL)
    scaling = sys.modules["stochtp.scaling"]
    assert (s.state_band, s.input_band, s.cost_band, s.row_band) == (
        scaling.STATE_BAND, scaling.INPUT_BAND, scaling.COST_BAND, scaling.ROW_BAND)
    assert (s.check_rtol, s.check_chance_rtol, s.check_prob_tol) == (1e-6, 1e-9, 5e-7)
    assert s.memory_fraction == sys.modules["stochtp.checks"].MEMORY_FRACTION
    # every field is documented with its default in the class docstring
    doc = st.Settings.__doc__
    for f in dataclasses.fields(st.Settings):
        assert f.name in doc, f.name


def test_partial_options_keep_the_defaults_and_none_removes_a_key():
    s = st.Settings(ipopt={"print_level": 5}, clarabel={"max_iter": 50})
    assert dict(s.ipopt) == {"print_level": 5, "sb": "yes"}
    assert dict(s.clarabel) == {**DEFAULT_CLARABEL, "max_iter": 50}
    assert "sb" not in st.Settings(ipopt={"sb": None}).ipopt
    # replace merges over the current value, not over the defaults
    r = s.replace(ipopt={"tol": 1e-9}, clarabel={"verbose": None})
    assert dict(r.ipopt) == {"print_level": 5, "sb": "yes", "tol": 1e-9}
    assert "verbose" not in r.clarabel and r.clarabel["max_iter"] == 50
    assert dict(st.Settings(ipopt={"sb": None}).replace(gain_tol=1e-5).ipopt) == {"print_level": 0}
    assert s.changed() == {"ipopt": {"print_level": 5, "sb": "yes"}, "clarabel": {**DEFAULT_CLARABEL, "max_iter": 50}}


def test_settings_are_immutable_hashable_and_pickle():
    s = st.Settings(ipopt={"tol": 1e-9}, conic_retries=({"tol_feas": 1e-7},), gain_tol=1e-5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.gain_tol = 1.0
    with pytest.raises(TypeError):
        s.ipopt["tol"] = 1.0
    with pytest.raises(TypeError):
        s.conic_retries[0]["tol_feas"] = 1.0
    back = pickle.loads(pickle.dumps(s))
    assert back == s and hash(back) == hash(s) and back.as_dict() == s.as_dict()
    assert s != st.Settings(ipopt={"tol": 1e-8}, conic_retries=({"tol_feas": 1e-7},), gain_tol=1e-5)
    assert len({s, back, st.Settings()}) == 2


def test_unknown_fields_are_named_with_the_valid_ones():
    with pytest.raises(st.ProblemError, match=r"Settings: unknown field 'gain_tolerance'; did you mean "
                                              r"'gain_tol'\?") as info:
        st.Settings(gain_tolerance=1e-5)
    for name in ("ipopt", "clarabel", "conic_retries", "check_prob_tol", "row_band"):
        assert name in str(info.value)
    with pytest.raises(st.ProblemError, match="Settings.replace: unknown field 'ipopt_options'"):
        st.Settings().replace(ipopt_options={})
    assert issubclass(st.ProblemError, ValueError)


@pytest.mark.parametrize("fields, message", [
    (dict(ipopt={"max_itr": 10}), r"Settings.ipopt: 'max_itr' is not an IPOPT option; did you mean 'max_iter'"),
    (dict(ipopt_chance={"constr_viol_tolerance": 1e-9}), r"Settings.ipopt_chance: 'constr_viol_tolerance' .*'constr_viol_tol'"),
    (dict(ipopt={"zzqqxx": 1}), r"'zzqqxx' is not an IPOPT option \(IPOPT's options: https://coin-or"),
    (dict(clarabel={"tol_gap": 1e-9}), r"Settings.clarabel: 'tol_gap' is not a Clarabel setting; did you mean 'tol_gap_rel'"),
    (dict(clarabel={"max_iter": "many"}), r"Settings.clarabel: Clarabel setting 'max_iter' cannot be 'many'"),
    (dict(conic_retries=({"tol_feas": 1e-7}, {"tolfeas": 1e-6})), r"Settings.conic_retries\[1\]: 'tolfeas' .*'tol_feas'"),
    (dict(conic_retries={"tol_feas": 1e-7}), r"Settings.conic_retries: expected a sequence of dicts"),
    (dict(clarabel_stationary={"verbos": True}), r"Settings.clarabel_stationary: 'verbos' .*'verbose'"),
    (dict(casadi={"expnd": True}), r"Settings.casadi: 'expnd' is not an option of CasADi's nlpsol; did you mean 'expand'"),
    (dict(casadi={"ipopt": {"tol": 1e-8}}), r"Settings.casadi: IPOPT's options are not CasADi options here"),
    (dict(ipopt="tol=1e-8"), r"Settings.ipopt: expected a dict of option name \(str\) -> value"),
    (dict(ipopt={3: 1}), r"Settings.ipopt: expected IPOPT option names \(str\), got 3"),
    (dict(gain_tol=0.0), r"Settings.gain_tol: expected a positive finite number, got 0.0"),
    (dict(check_rtol=float("nan")), r"Settings.check_rtol: expected a positive finite number"),
    (dict(moment_first_above=-1), r"Settings.moment_first_above: expected a number of seconds ≥ 0"),
    (dict(moment_first_above=True), r"Settings.moment_first_above"),
    (dict(conic_time=(1e-6,)), r"Settings.conic_time: expected a pair"),
    (dict(conic_time=(1e-6, -1.0)), r"Settings.conic_time: expected a pair \(a, p\) of positive finite numbers"),
    (dict(memory_fraction=2.0), r"Settings.memory_fraction: expected a fraction in \(0, 1\]"),
    (dict(state_band=1.0), r"Settings.state_band: expected a finite number > 1"),
])
def test_bad_fields_are_refused_by_name(fields, message):
    with pytest.raises(st.ProblemError, match=message):
        st.Settings(**fields)


def test_the_ipopt_option_list_is_what_ipopt_knows():
    # a sample of the list (every 10th name) is known to the installed IPOPT, and a made-up name is not
    names = sorted(IPOPT_OPTIONS)[::10]
    assert all(settings_module._ipopt_knows(name) for name in names)
    assert not settings_module._ipopt_knows("zzqqxx_not_an_option")
    assert {"tol", "max_iter", "print_level", "sb", "linear_solver", "mumps_pivot_order"} <= IPOPT_OPTIONS


def test_a_name_missing_from_the_list_is_asked_of_the_installed_ipopt(monkeypatch):
    monkeypatch.setattr(settings_module, "IPOPT_OPTIONS", IPOPT_OPTIONS - {"acceptable_tol"})
    settings_module._ipopt_knows.cache_clear()
    assert st.Settings(ipopt={"acceptable_tol": 1e-7}).ipopt["acceptable_tol"] == 1e-7
    with pytest.raises(st.ProblemError, match="acceptable_tols"):
        st.Settings(ipopt={"acceptable_tols": 1e-7})
    settings_module._ipopt_knows.cache_clear()


# --- unknown IPOPT options never reach CasADi ---------------------------------------------------

@pytest.mark.parametrize("method", ["pce", "moment"])
def test_an_unknown_ipopt_option_is_refused_before_casadi(scalar_noise, method, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("CasADi saw the options")

    monkeypatch.setattr(pce_module, "nlpsol", refuse)
    monkeypatch.setattr(sys.modules["stochtp.transcribe.moment"], "nlpsol", refuse)
    with pytest.raises(st.ProblemError, match=r"^solver_options: 'print_levl' is not an IPOPT option; "
                                              r"did you mean 'print_level'"):
        st.solve(fresh(scalar_noise), 6, method=method, solver_options={"print_levl": 3})
    with pytest.raises(st.ProblemError, match=r"^Settings.ipopt: 'linear_solvr' .*'linear_solver'"):
        st.solve(fresh(scalar_noise), 6, method=method, settings=st.Settings(ipopt={"linear_solvr": "mumps"}))
    with pytest.raises(st.ProblemError, match=r"^casadi_options: 'expnd' .*'expand'"):
        st.solve(fresh(scalar_noise), 6, method=method, casadi_options={"expnd": True})


def test_an_unknown_clarabel_setting_is_refused_before_clarabel(scalar_noise):
    with pytest.raises(st.ProblemError, match=r"^solver_options: 'max_iters' is not a Clarabel setting; did "
                                              r"you mean 'max_iter'"):
        st.solve(scalar_noise, 6, solver_options={"max_iters": 3})
    with pytest.raises(st.ProblemError, match=r"^solver_options: 'max_iters' .*Clarabel"):
        st.stationary(scalar_noise, solver_options={"max_iters": 3})
    with pytest.raises(st.ProblemError, match=r"^solver_options: 'tol' is not a Clarabel setting"):
        st.mpc(scalar_noise, 5, 2, solver_options={"tol": 1e-8}, progress=False)


def test_a_wrongly_typed_ipopt_value_is_a_problem_error_not_a_solver_failure(scalar_noise):
    with pytest.raises(st.ProblemError, match="CasADi refused the options of the NLP"):
        st.solve(fresh(scalar_noise), 6, method="pce", solver_options={"tol": "tight"})


# --- the settings reach the code that uses them ---------------------------------------------------

def test_nlp_options_are_merged_not_replaced(scalar_noise, captured_nlp_options):
    # with chance constraints: the structure's options, ipopt_chance, then ipopt (the user's keys win)
    st.solve(fresh(scalar_noise), 6, method="pce", solver_options={"tol": 1e-9, "max_iter": 500})
    ip = captured_nlp_options[-1]["ipopt"]
    assert ip == {"mumps_pivot_order": 0, "jac_c_constant": "yes", "tol": 1e-9, "constr_viol_tol": 1e-10,
                  "bound_relax_factor": 1e-12, "print_level": 0, "sb": "yes", "max_iter": 500}
    # the keyword wins over the settings object's same key; the object's other keys stay
    st.solve(fresh(scalar_noise), 6, method="moment", settings=st.Settings(ipopt={"tol": 1e-7, "max_iter": 400},
                                                                            ipopt_chance={"constr_viol_tol": 1e-9}),
             solver_options={"tol": 1e-10})
    ip = captured_nlp_options[-1]["ipopt"]
    assert (ip["tol"], ip["max_iter"], ip["constr_viol_tol"], ip["sb"]) == (1e-10, 400, 1e-9, "yes")
    assert ip["bound_relax_factor"] == 1e-12  # the default of ipopt_chance that was not named
    # CasADi options over stochtp's own
    st.solve(fresh(scalar_noise), 6, method="pce", settings=st.Settings(casadi={"print_time": True}))
    opts = captured_nlp_options[-1]
    assert opts["print_time"] is True and "grad_f" in opts


def test_clarabel_settings_are_merged_and_the_keyword_wins(scalar_noise):
    a = st.solve(fresh(scalar_noise), 8, solver_options={"max_iter": 150})
    b = st.solve(fresh(scalar_noise), 8, settings=st.Settings(clarabel={"max_iter": 150}))
    np.testing.assert_array_equal(a.X, b.X)
    p = fresh(scalar_noise)
    st.solve(p, 8, settings=st.Settings(clarabel={"max_iter": 1, "verbose": False}), solver_options={"max_iter": 150})
    (socp,) = [v for k, v in solve_module._COMPILED[p].items() if k[0] == "conic"]
    assert socp.clarabel.max_iter == 150 and socp.clarabel.tol_gap_abs == 1e-9  # the keyword, the defaults


def test_the_conic_retry_ladder_is_the_settings_one(scalar_noise):
    stalled = st.Settings(clarabel={"max_iter": 1})
    with pytest.raises(st.SolveError) as info:
        st.solve(scalar_noise, 8, settings=stalled)
    assert [(a["method"], a["status"]) for a in info.value.attempts] == [("conic", "MaxIterations")] * 3
    with pytest.raises(st.SolveError) as info:
        st.solve(scalar_noise, 8, settings=stalled.replace(conic_retries=()))
    assert len(info.value.attempts) == 1
    sol = st.solve(scalar_noise, 8, settings=stalled.replace(conic_retries=({"max_iter": 200},)))
    assert [(a["status"], a["outcome"]) for a in sol.stats["attempts"]] == [("MaxIterations", "failed"),
                                                                            ("Solved", "accepted")]
    ref = st.solve(scalar_noise, 8)
    np.testing.assert_allclose(sol.X, ref.X, rtol=0, atol=1e-12)


def test_auto_reads_its_thresholds_from_the_settings(scalar_noise):
    assert [a["method"] for a in st.solve(scalar_noise, 30).stats["attempts"]] == ["conic"]
    first = st.solve(scalar_noise, 30, settings=st.Settings(moment_first_above=0.0))
    assert [a["method"] for a in first.stats["attempts"]] == ["moment"]
    # a predicted conic time of ~0 s: the moment NLP's wall-time limit stops it, the conic path answers
    hurried = st.solve(scalar_noise, 30, settings=st.Settings(moment_first_above=0.0, conic_time=(1e-30, 1.0)))
    assert [(a["method"], a["outcome"]) for a in hurried.stats["attempts"]] == [("moment", "failed"),
                                                                                ("conic", "accepted")]
    assert hurried.stats["attempts"][0]["status"] == "Maximum_WallTime_Exceeded"
    assert solve_module.conic_seconds(scalar_noise, 30, st.Settings(conic_time=(2.0, 1.0))) == pytest.approx(
        2.0 * solve_module.conic_seconds(scalar_noise, 30, st.Settings(conic_time=(1.0, 1.0))))


def test_the_gain_certificate_tolerance_is_the_settings_one(scalar_noise):
    sol = st.solve(scalar_noise, 12, method="moment")
    residual = sol.stats["check"]["gain_residual"]
    assert 0 < residual <= solve_module.GAIN_TOL
    with pytest.raises(st.SolveError, match="not the optimal gains") as info:
        st.solve(scalar_noise, 12, method="moment", settings=st.Settings(gain_tol=residual / 10))
    assert info.value.status == "check_failed"
    assert solve_module.GAIN_TOL == 1e-6  # the module constant is the default, not changed


def test_the_check_tolerances_are_the_settings_ones(scalar_noise):
    sol = st.solve(scalar_noise, 8)
    dyn = sol.stats["check"]["dynamics_residual"]
    assert 0 < dyn <= 1e-6
    with pytest.raises(st.SolveError, match="dynamics_residual") as info:
        st.solve(scalar_noise, 8, settings=st.Settings(check_rtol=dyn / 10, conic_retries=()))
    assert info.value.status == "check_failed" and info.value.failed == ("dynamics_residual",)
    verify = sys.modules["stochtp.checks"].verify
    with pytest.raises(st.SolveError, match="dynamics_residual"):
        verify(sol.problem, sol.lifting, sol.X, sol.U, settings=st.Settings(check_rtol=dyn / 10))
    assert verify(sol.problem, sol.lifting, sol.X, sol.U, rtol=dyn * 10,
                  settings=st.Settings(check_rtol=dyn / 10))["dynamics_residual"] == dyn  # the argument wins


def test_the_scaling_bands_and_the_memory_limit_are_the_settings_ones():
    p = st.StochasticLQ(2.0, 1e-3, x0=[st.Uniform(6e-4, 1.4e-3)], w=[st.Normal(0, 5e-4)], R=1.0,
                        chance=[st.Chance(state=0, lower=-2e-3, upper=2e-3)])
    scaled = st.solve(p, 10)
    wide = st.solve(p, 10, settings=st.Settings(state_band=1e4, input_band=1e4, row_band=1e4))
    assert scaled.stats["scaling"]["x"] == [2.0 ** -9] and wide.stats["scaling"]["x"] == [1.0]
    assert wide.stats["scaling"]["u"] == [1.0]
    # the same problem, solved in its own units (less accurately: what the scaling is for)
    assert wide.cost == pytest.approx(scaled.cost, rel=1e-4)
    with pytest.raises(st.ProblemError, match="N: horizon N = 10 needs"):
        st.solve(p, 10, settings=st.Settings(memory_fraction=1e-15))


def test_stationary_and_mpc_and_sweep_take_the_settings(scalar_noise, tmp_path):
    binding = st.examples.scalar_noise(-1.6, 1.6)
    with pytest.raises(st.SolveError) as info:
        st.stationary(binding, settings=st.Settings(clarabel_stationary={"max_iter": 1}))
    assert info.value.status == "MaxIterations"
    # the keyword wins over the settings object
    s = st.stationary(binding, settings=st.Settings(clarabel_stationary={"max_iter": 1}),
                      solver_options={"max_iter": 100})
    assert s.stats["status"] == "Solved"
    # every re-solve of the closed loop with a Clarabel that may not iterate fails, the softened one too
    cl = st.mpc(scalar_noise, 6, 2, runs=2, seed=0, screen=False, progress=False,
                settings=st.Settings(clarabel={"max_iter": 1}, conic_retries=()))
    assert len(cl.failures) == 2 and set(cl.failures["status"]) == {"MaxIterations"}
    assert st.mpc(scalar_noise, 6, 2, runs=2, seed=0, screen=False, progress=False).failures.empty
    # a sweep solves every point with them, and its store records them
    sw = st.sweep(scalar_noise, [4, 6], settings=st.Settings(clarabel={"max_iter": 1}, conic_retries=()),
                  errors="record", progress=False)
    assert set(sw.summary["status"]) == {"MaxIterations"}
    st.sweep(scalar_noise, [4], store=tmp_path, progress=False, settings=st.Settings(gain_tol=1e-5))
    with pytest.raises(StoreError, match="settings"):
        st.sweep(scalar_noise, [4], store=tmp_path, progress=False)
    again = st.sweep(scalar_noise, [4], store=tmp_path, progress=False, settings={"gain_tol": 1e-5})
    assert again.loaded == {4}


def test_settings_of_the_wrong_type_are_refused(scalar_noise):
    with pytest.raises(st.ProblemError, match="settings: expected a st.Settings"):
        st.solve(scalar_noise, 5, settings=3)
    with pytest.raises(st.ProblemError, match="Settings: unknown field 'tol'"):
        st.solve(scalar_noise, 5, settings={"tol": 1e-8})
    with pytest.raises(st.ProblemError, match="settings: expected a st.Settings"):
        st.mpc(scalar_noise, 5, 2, settings="fast", progress=False)
    # a dict of fields is a Settings
    assert resolve_settings({"gain_tol": 1e-5}) == st.Settings(gain_tol=1e-5)
