"""One settings object, ``st.Settings``: every option is declared once (its default, its check, its
documentation), every field reaches the code that uses it, partial options keep the defaults, and
unknown names are refused with the close matches before any solver runs."""

import dataclasses
import importlib
import math
import pickle
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import stochtp as st
from stochtp import settings as settings_module
from stochtp import solver_names
from stochtp.ipopt_options import IPOPT_OPTIONS
from stochtp.lifting import lift
from stochtp.settings import DEFAULT_CLARABEL, DEFAULT_IPOPT, DEFAULT_SETTINGS, SECTIONS, TIGHT_IPOPT, resolve_settings
from stochtp.store import StoreError
from stochtp.transcribe import pce as pce_module

solve_module = importlib.import_module("stochtp.solve")
checks_module = importlib.import_module("stochtp.checks")
stationary_pair = importlib.import_module("stochtp.stationary.pair")


@pytest.fixture
def captured_nlp_options(monkeypatch):
    """The options every NLP of the test is built with (as CasADi receives them)."""
    seen = []
    original = pce_module.nlpsol

    def capture(name, nlp, options):
        seen.append(options)
        return original(name, nlp, options)

    monkeypatch.setattr(pce_module, "nlpsol", capture)
    monkeypatch.setattr(importlib.import_module("stochtp.transcribe.moment"), "nlpsol", capture)
    return seen


def fresh(problem):
    """The same problem as a new object: nothing compiled for it is cached yet."""
    return problem.replace()


# --- the object --------------------------------------------------------------------------------

def test_defaults_are_the_declared_ones():
    s = st.Settings()
    assert s == DEFAULT_SETTINGS and repr(s) == "Settings()" and s.changed() == {}
    assert dict(s.ipopt) == DEFAULT_IPOPT and dict(s.ipopt_chance) == TIGHT_IPOPT
    assert dict(s.clarabel) == DEFAULT_CLARABEL and dict(s.casadi) == {}
    assert [dict(r) for r in s.conic_retries] == [{"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8},
                                                  {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}]
    assert (s.auto.moment_first_above, s.auto.conic_time, s.check.gain_tol) == (2.0, (3.6e-6, 1.34), 1e-6)
    assert (s.scaling.state_band, s.scaling.input_band, s.scaling.cost_band, s.scaling.row_band) == (8, 8, 16, 2)
    assert (s.check.rtol, s.check.chance_rtol, s.check.prob_tol) == (1e-6, 1e-9, 5e-7)
    assert s.memory_fraction == 0.5 and s.time_limit is None
    assert (s.check.feasibility_tol, s.check.closed_form_rtol, s.mpc.screen_margin) == (1e-9, 1e-6, 1e-9)
    assert (s.stationary.active_tol, s.stationary.check_tol, s.stationary.lag_tol, s.stationary.lags) == (
        1e-6, 1e-9, 1e-11, (8, 4096))
    assert (s.mpc.soften, s.dissipativity.tol, s.dissipativity.alpha_fraction) == (1e4, 1e-9, 0.9)
    assert (s.ipm.max_iter, s.ipm.window_tol, s.ipm.max_bytes) == (100, 1e-7, 2e9)
    assert (s.structured.tol, s.structured.max_outputs, s.auto.structured_first_above) == (1e-10, 4000, 0.25)


def _documented_fields(cls):
    """The names of the ``Parameters`` entries of ``cls``'s docstring."""
    doc = cls.__doc__.split("Parameters\n----------\n")[1].split("\n\n")[0]
    return [line.split(" : ")[0] for line in doc.splitlines() if line and not line.startswith(" ")]


@pytest.mark.parametrize("cls", [st.Settings, *SECTIONS.values()], ids=lambda c: c.__name__)
def test_every_option_is_declared_once_and_documented_from_its_declaration(cls):
    # the docstring's Parameters are the fields, in order, each with its default and its meaning
    fields = dataclasses.fields(cls)
    assert _documented_fields(cls) == [f.name for f in fields]
    for f in fields:
        assert "section" in f.metadata or callable(f.metadata["check"]), f.name
        assert " ".join(f.metadata["doc"].split()) in " ".join(cls.__doc__.split()), f.name
    # the sections are the fields of Settings that hold them, and the API reference shows each one
    assert [f.name for f in dataclasses.fields(st.Settings) if "section" in f.metadata] == list(SECTIONS)
    api = (Path(__file__).resolve().parent.parent / "docs" / "api.md").read_text(encoding="utf-8")
    if cls is not st.Settings:
        assert f"   settings.{cls.__name__}\n" in api


def test_the_default_solver_settings_are_valid_for_the_installed_solvers():
    # Settings() does not ask Clarabel or IPOPT about its own defaults (nothing is imported for it):
    # they are checked here
    from stochtp.lq import clarabel_settings
    from stochtp.solver_names import check_ipopt_names, clarabel_names

    s = st.Settings()
    for name, options in (("clarabel", s.clarabel), ("stationary", s.stationary.clarabel)):
        assert set(options) <= clarabel_names()
        clarabel_settings(options, base=None, argname=name)
    for i, step in enumerate(s.conic_retries):
        clarabel_settings(step, base=None, argname=f"conic_retries[{i}]")
    for name in ("ipopt", "ipopt_chance"):
        check_ipopt_names(getattr(s, name), name)
    solver_names.check_casadi_names(s.casadi, "casadi")


def test_a_changed_value_of_a_default_key_is_still_checked():
    with pytest.raises(st.ProblemError, match="Settings.clarabel"):
        st.Settings(clarabel={"max_iter": "many"})
    with pytest.raises(st.ProblemError, match=r"Settings.conic_retries\[0\]"):
        st.Settings(conic_retries=[{"tol_gap_abs": "small"}])


def test_partial_options_keep_the_defaults_and_none_removes_a_key():
    s = st.Settings(ipopt={"print_level": 5}, clarabel={"max_iter": 50})
    assert dict(s.ipopt) == {"print_level": 5, "sb": "yes"}
    assert dict(s.clarabel) == {**DEFAULT_CLARABEL, "max_iter": 50}
    assert "sb" not in st.Settings(ipopt={"sb": None}).ipopt
    # replace merges over the current value, not over the defaults
    r = s.replace(ipopt={"tol": 1e-9}, clarabel={"verbose": None})
    assert dict(r.ipopt) == {"print_level": 5, "sb": "yes", "tol": 1e-9}
    assert "verbose" not in r.clarabel and r.clarabel["max_iter"] == 50
    assert dict(st.Settings(ipopt={"sb": None}).replace(check={"gain_tol": 1e-5}).ipopt) == {"print_level": 0}
    assert s.changed() == {"ipopt": {"print_level": 5, "sb": "yes"}, "clarabel": {**DEFAULT_CLARABEL, "max_iter": 50}}


def test_a_section_is_merged_over_its_defaults_and_replace_merges_over_the_current_value():
    s = st.Settings(ipm={"max_iter": 50}, auto={"ipm_time": (1e-7, 1e-6, 0.1)})
    assert (s.ipm.max_iter, s.ipm.tol_feas, s.ipm.window_tol) == (50, 1e-8, 1e-7)
    assert s.auto.ipm_time == (1e-7, 1e-6, 0.1) and s.auto.conic_time == (3.6e-6, 1.34)
    r = s.replace(ipm={"tol_gap": 1e-9}, auto={"ipm_time": [2e-7, 1e-6, 0.1]})
    assert (r.ipm.max_iter, r.ipm.tol_gap, r.auto.ipm_time) == (50, 1e-9, (2e-7, 1e-6, 0.1))
    assert s.ipm.tol_gap == 1e-8  # the original is unchanged
    assert s.changed() == {"ipm": {"max_iter": 50}, "auto": {"ipm_time": [1e-7, 1e-6, 0.1]}}
    assert repr(s) == "Settings(ipm={'max_iter': 50}, auto={'ipm_time': (1e-07, 1e-06, 0.1)})"
    assert repr(s.ipm) == "IPMOptions(max_iter=50)"
    # a whole section object replaces the section
    section = settings_module.IPMOptions(max_iter=7)
    assert st.Settings(ipm=section).ipm is section and r.replace(ipm=section).ipm.tol_gap == 1e-8
    # a dict inside a section is merged too (None removes a key)
    t = st.Settings(stationary={"clarabel": {"max_iter": 5}}).replace(stationary={"clarabel": {"verbose": None}})
    assert dict(t.stationary.clarabel) == {"max_iter": 5}
    # a section is read by attribute: one way to read an option
    assert s.ipm.max_iter == 50 and not isinstance(s.ipm, Mapping)
    with pytest.raises(TypeError):
        s.ipm["max_iter"]
    # a dict of the sections' plain data is a Settings
    assert resolve_settings(s.as_dict()) == st.Settings._make(s.as_dict()) == s


def test_every_section_and_field_kind_is_validated_by_name():
    cases = [
        ({"ipm": {"max_iter": 0}}, r"Settings.ipm\['max_iter'\]: expected an integer ≥ 1, got 0"),
        ({"ipm": {"max_iter": 2.5}}, r"Settings.ipm\['max_iter'\]: expected an integer"),
        ({"ipm": {"window_tol": 1.0}}, r"Settings.ipm\['window_tol'\]: expected a number in \[0, 1\)"),
        ({"ipm": {"max_seconds": 0}}, r"Settings.ipm\['max_seconds'\]: expected a number of seconds > 0"),
        ({"ipm": {"max_iters": 5}}, r"Settings.ipm: unknown option 'max_iters'; did you mean 'max_iter'"),
        ({"ipm": 5}, r"Settings.ipm: expected a dict of its options \(or a st.settings.IPMOptions\), got 5"),
        ({"ipm": settings_module.StructuredOptions()}, r"Settings.ipm: expected a dict of its options"),
        ({"structured": {"line_search": 1}}, r"Settings.structured\['line_search'\]: expected True or False"),
        ({"structured": {"gap_tol": -1.0}}, r"Settings.structured\['gap_tol'\]: expected a positive finite"),
        ({"structured": {"first_above": 1.0}}, r"Settings.structured: unknown option 'first_above'"),
        ({"auto": {"structured_first_above": -1}}, r"Settings.auto\['structured_first_above'\]: expected a "
                                                    r"number of seconds ≥ 0"),
        ({"auto": {"structured_time": (1.0, 2.0)}}, r"Settings.auto\['structured_time'\]: expected 3 finite"),
        ({"auto": {"moment_time": (1.0, -2.0)}}, r"Settings.auto\['moment_time'\]: expected 2 finite numbers"),
        ({"auto": {"conic_time": (1e-6, 0.0)}}, r"Settings.auto\['conic_time'\]: expected 2 finite numbers "
                                                r"\(a, p\) > 0"),
        ({"auto": {"structured_min_states": True}}, r"Settings.auto\['structured_min_states'\]"),
        ({"check": {"rtol": float("nan")}}, r"Settings.check\['rtol'\]: expected a positive finite number"),
        ({"check": {"gain_tol": "1e-6"}}, r"Settings.check\['gain_tol'\]"),
        ({"scaling": {"row_band": 1.0}}, r"Settings.scaling\['row_band'\]: expected a finite number > 1"),
        ({"stationary": {"clarabel": {"verbos": True}}}, r"Settings.stationary\['clarabel'\]: 'verbos' .*'verbose'"),
        ({"stationary": {"clarabel": 3}}, r"Settings.stationary\['clarabel'\]: expected a dict"),
        ({"stationary": {"lags": (16, 8)}}, r"Settings.stationary\['lags'\]: .*1 ≤ min ≤ max"),
        ({"mpc": {"soften": 0.0}}, r"Settings.mpc\['soften'\]: expected a positive finite penalty weight or None"),
        ({"mpc": {"screen_margin": -1.0}}, r"Settings.mpc\['screen_margin'\]: expected a finite number ≥ 0"),
        ({"dissipativity": {"alpha_fraction": 1.0}}, r"Settings.dissipativity\['alpha_fraction'\]: expected a "
                                                     r"fraction in \(0, 1\)"),
        ({"dissipativity": {"tol": 0}}, r"Settings.dissipativity\['tol'\]"),
        ({"time_limit": 0}, r"Settings.time_limit: expected a positive number of seconds or None"),
    ]
    for fields, message in cases:
        with pytest.raises(st.ProblemError, match=message):
            st.Settings(**fields)
        with pytest.raises(st.ProblemError, match=message):
            st.Settings().replace(**fields)
    with pytest.raises(st.ProblemError, match=r"Settings.ipm\['max_iter'\]"):
        settings_module.IPMOptions(max_iter=-1)
    # the sections are immutable and hashable
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_SETTINGS.ipm.max_iter = 3
    assert hash(settings_module.IPMOptions(max_iter=7)) == hash(st.Settings(ipm={"max_iter": 7}).ipm)


def test_settings_are_immutable_hashable_and_pickle():
    s = st.Settings(ipopt={"tol": 1e-9}, conic_retries=({"tol_feas": 1e-7},), check={"gain_tol": 1e-5},
                    stationary={"clarabel": {"max_iter": 5}, "lags": (4, 8)}, mpc={"soften": None})
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.check = None
    with pytest.raises(TypeError):
        s.ipopt["tol"] = 1.0
    with pytest.raises(TypeError):
        s.conic_retries[0]["tol_feas"] = 1.0
    back = pickle.loads(pickle.dumps(s))
    assert back == s and hash(back) == hash(s) and back.as_dict() == s.as_dict()
    assert back.mpc.soften is None and back.stationary.lags == (4, 8) and back.stationary.clarabel["max_iter"] == 5
    assert s != st.Settings(ipopt={"tol": 1e-8}, conic_retries=({"tol_feas": 1e-7},), check={"gain_tol": 1e-5})
    assert s != s.replace(check={"gain_tol": 1e-4}) and s == s.replace(check={"gain_tol": 1e-5})
    assert s.key("check") != DEFAULT_SETTINGS.key("check") and s.key("ipm") == DEFAULT_SETTINGS.key("ipm")
    assert len({s, back, st.Settings()}) == 2


def test_unknown_fields_are_named_with_the_valid_ones():
    with pytest.raises(st.ProblemError, match=r"Settings: unknown field 'chek'; did you mean "
                                              r"'check'\?") as info:
        st.Settings(chek={"gain_tol": 1e-5})
    for name in ("ipopt", "clarabel", "conic_retries", *SECTIONS):
        assert name in str(info.value)
    with pytest.raises(st.ProblemError, match="Settings.replace: unknown field 'ipopt_options'"):
        st.Settings().replace(ipopt_options={})
    with pytest.raises(st.ProblemError, match="Settings: unknown field 'gain_tol'"):
        st.Settings(gain_tol=1e-5)
    assert issubclass(st.ProblemError, ValueError)


@pytest.mark.parametrize("fields, message", [
    (dict(ipopt={"max_itr": 10}), r"Settings.ipopt: 'max_itr' is not an IPOPT option; did you mean 'max_iter'"),
    (dict(ipopt_chance={"constr_viol_tolerance": 1e-9}), r"Settings.ipopt_chance: 'constr_viol_tolerance' .*'constr_viol_tol'"),
    (dict(ipopt={"zzqqxx": 1}), r"'zzqqxx' is not an IPOPT option \(IPOPT's options: https://coin-or"),
    (dict(clarabel={"tol_gap": 1e-9}), r"Settings.clarabel: 'tol_gap' is not a Clarabel setting; did you mean 'tol_gap_rel'"),
    (dict(clarabel={"max_iter": "many"}), r"Settings.clarabel: Clarabel setting 'max_iter' cannot be 'many'"),
    (dict(conic_retries=({"tol_feas": 1e-7}, {"tolfeas": 1e-6})), r"Settings.conic_retries\[1\]: 'tolfeas' .*'tol_feas'"),
    (dict(conic_retries={"tol_feas": 1e-7}), r"Settings.conic_retries: expected a sequence of dicts"),
    (dict(casadi={"expnd": True}), r"Settings.casadi: 'expnd' is not an option of CasADi's nlpsol; did you mean 'expand'"),
    (dict(casadi={"ipopt": {"tol": 1e-8}}), r"Settings.casadi: IPOPT's options are not CasADi options here"),
    (dict(ipopt="tol=1e-8"), r"Settings.ipopt: expected a dict of option name \(str\) -> value"),
    (dict(ipopt={3: 1}), r"Settings.ipopt: expected IPOPT option names \(str\), got 3"),
    (dict(check={"gain_tol": 0.0}), r"Settings.check\['gain_tol'\]: expected a positive finite number, got 0.0"),
    (dict(check={"rtol": float("nan")}), r"Settings.check\['rtol'\]: expected a positive finite number"),
    (dict(auto={"moment_first_above": -1}), r"Settings.auto\['moment_first_above'\]: expected a number of seconds ≥ 0"),
    (dict(auto={"moment_first_above": True}), r"Settings.auto\['moment_first_above'\]"),
    (dict(auto={"conic_time": (1e-6,)}), r"Settings.auto\['conic_time'\]: expected 2 finite numbers"),
    (dict(auto={"conic_time": (1e-6, -1.0)}), r"Settings.auto\['conic_time'\]: expected 2 finite numbers \(a, p\) > 0"),
    (dict(memory_fraction=2.0), r"Settings.memory_fraction: expected a fraction in \(0, 1\]"),
    (dict(scaling={"state_band": 1.0}), r"Settings.scaling\['state_band'\]: expected a finite number > 1"),
    (dict(check={"feasibility_tol": 0.0}), r"Settings.check\['feasibility_tol'\]: expected a positive finite number, got 0.0"),
    (dict(check={"feasibility_tol": "1e-9"}), r"Settings.check\['feasibility_tol'\]: expected a positive finite number"),
    (dict(check={"closed_form_rtol": -1e-6}), r"Settings.check\['closed_form_rtol'\]: expected a positive finite number"),
    (dict(check={"closed_form_rtol": float("inf")}), r"Settings.check\['closed_form_rtol'\]: expected a positive finite"),
    (dict(mpc={"screen_margin": -1e-9}), r"Settings.mpc\['screen_margin'\]: expected a finite number ≥ 0, got -1e-09"),
    (dict(mpc={"screen_margin": float("nan")}), r"Settings.mpc\['screen_margin'\]: expected a finite number ≥ 0"),
    (dict(stationary={"active_tol": 0}), r"Settings.stationary\['active_tol'\]: expected a positive finite number"),
    (dict(stationary={"check_tol": True}), r"Settings.stationary\['check_tol'\]: expected a positive finite number"),
    (dict(stationary={"lag_tol": float("nan")}), r"Settings.stationary\['lag_tol'\]: expected a positive finite number"),
    (dict(stationary={"lags": (8,)}), r"Settings.stationary\['lags'\]: expected a pair \(min, max\) of integers"),
    (dict(stationary={"lags": (0, 16)}), r"Settings.stationary\['lags'\]: expected a pair \(min, max\) of integers "
                                         r"with 1 ≤ min ≤ max, got \(0, 16\)"),
    (dict(stationary={"lags": (32, 16)}), r"Settings.stationary\['lags'\]: .*1 ≤ min ≤ max"),
    (dict(stationary={"lags": (8.5, 16)}), r"Settings.stationary\['lags'\]: expected a pair"),
    (dict(stationary={"lags": "8,16"}), r"Settings.stationary\['lags'\]: expected a pair"),
])
def test_bad_fields_are_refused_by_name(fields, message):
    with pytest.raises(st.ProblemError, match=message):
        st.Settings(**fields)


def test_the_ipopt_option_list_is_what_ipopt_knows():
    # a sample of the list (every 10th name) is known to the installed IPOPT, and a made-up name is not
    names = sorted(IPOPT_OPTIONS)[::10]
    assert all(solver_names._ipopt_knows(name) for name in names)
    assert not solver_names._ipopt_knows("zzqqxx_not_an_option")
    assert {"tol", "max_iter", "print_level", "sb", "linear_solver", "mumps_pivot_order"} <= IPOPT_OPTIONS


def test_a_name_missing_from_the_list_is_asked_of_the_installed_ipopt(monkeypatch):
    monkeypatch.setattr(solver_names, "IPOPT_OPTIONS", IPOPT_OPTIONS - {"acceptable_tol"})
    solver_names._ipopt_knows.cache_clear()
    assert st.Settings(ipopt={"acceptable_tol": 1e-7}).ipopt["acceptable_tol"] == 1e-7
    with pytest.raises(st.ProblemError, match="acceptable_tols"):
        st.Settings(ipopt={"acceptable_tols": 1e-7})
    solver_names._ipopt_knows.cache_clear()


# --- unknown IPOPT options never reach CasADi ---------------------------------------------------

@pytest.mark.parametrize("method", ["pce", "moment"])
def test_an_unknown_ipopt_option_is_refused_before_casadi(scalar_noise, method, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("CasADi saw the options")

    monkeypatch.setattr(pce_module, "nlpsol", refuse)
    monkeypatch.setattr(importlib.import_module("stochtp.transcribe.moment"), "nlpsol", refuse)
    with pytest.raises(st.ProblemError, match=r"^Settings.ipopt: 'print_levl' is not an IPOPT option; "
                                              r"did you mean 'print_level'"):
        st.solve(fresh(scalar_noise), 6, method=method, settings={"ipopt": {"print_levl": 3}})
    with pytest.raises(st.ProblemError, match=r"^Settings.ipopt: 'linear_solvr' .*'linear_solver'"):
        st.solve(fresh(scalar_noise), 6, method=method, settings=st.Settings(ipopt={"linear_solvr": "mumps"}))
    with pytest.raises(st.ProblemError, match=r"^Settings.casadi: 'expnd' .*'expand'"):
        st.solve(fresh(scalar_noise), 6, method=method, settings={"casadi": {"expnd": True}})


def test_an_unknown_clarabel_setting_is_refused_before_clarabel(scalar_noise):
    with pytest.raises(st.ProblemError, match=r"^Settings.clarabel: 'max_iters' is not a Clarabel setting; did "
                                              r"you mean 'max_iter'"):
        st.solve(scalar_noise, 6, settings={"clarabel": {"max_iters": 3}})
    with pytest.raises(st.ProblemError, match=r"^Settings.stationary\['clarabel'\]: 'max_iters' .*Clarabel"):
        st.stationary(scalar_noise, settings={"stationary": {"clarabel": {"max_iters": 3}}})
    with pytest.raises(st.ProblemError, match=r"^Settings.clarabel: 'tol' is not a Clarabel setting"):
        st.mpc(scalar_noise, 5, 2, settings={"clarabel": {"tol": 1e-8}}, progress=False)


def test_a_wrongly_typed_ipopt_value_is_a_problem_error_not_a_solver_failure(scalar_noise):
    with pytest.raises(st.ProblemError, match="CasADi refused the options of the NLP"):
        st.solve(fresh(scalar_noise), 6, method="pce", settings=st.Settings(ipopt={"tol": "tight"}))


# --- the settings reach the code that uses them ---------------------------------------------------

def test_nlp_options_are_merged_not_replaced(scalar_noise, captured_nlp_options):
    # with chance constraints: the structure's options, ipopt_chance, then ipopt (the user's keys win)
    st.solve(fresh(scalar_noise), 6, method="pce", settings=st.Settings(ipopt={"tol": 1e-9, "max_iter": 500}))
    ip = captured_nlp_options[-1]["ipopt"]
    assert ip == {"mumps_pivot_order": 0, "jac_c_constant": "yes", "tol": 1e-9, "constr_viol_tol": 1e-10,
                  "bound_relax_factor": 1e-12, "print_level": 0, "sb": "yes", "max_iter": 500}
    # ipopt wins over ipopt_chance's same key; the other keys of both stay
    st.solve(fresh(scalar_noise), 6, method="moment", settings=st.Settings(ipopt={"tol": 1e-9, "max_iter": 400},
                                                                            ipopt_chance={"constr_viol_tol": 1e-9}))
    ip = captured_nlp_options[-1]["ipopt"]
    assert (ip["tol"], ip["max_iter"], ip["constr_viol_tol"], ip["sb"]) == (1e-9, 400, 1e-9, "yes")
    assert ip["bound_relax_factor"] == 1e-12  # the default of ipopt_chance that was not named
    # CasADi options over stochtp's own
    st.solve(fresh(scalar_noise), 6, method="pce", settings=st.Settings(casadi={"print_time": True}))
    opts = captured_nlp_options[-1]
    assert opts["print_time"] is True and "grad_f" in opts


def test_clarabel_settings_are_merged_over_the_defaults(scalar_noise):
    p = fresh(scalar_noise)
    st.solve(p, 8, settings=st.Settings(clarabel={"max_iter": 150}))
    (socp,) = [v for k, v in importlib.import_module("stochtp.methods")._COMPILED[p].items() if k[0] == "conic"]
    assert socp.clarabel.max_iter == 150 and socp.clarabel.tol_gap_abs == 1e-9  # the given key, the defaults


def test_the_conic_retry_ladder_is_the_settings_one(scalar_noise):
    stalled = st.Settings(clarabel={"max_iter": 1})
    with pytest.raises(st.SolveError) as info:
        st.solve(scalar_noise, 8, method="conic", settings=stalled)
    assert [(a.method, a.status) for a in info.value.attempts] == [("conic", "MaxIterations")] * 3
    with pytest.raises(st.SolveError) as info:
        st.solve(scalar_noise, 8, method="conic", settings=stalled.replace(conic_retries=()))
    assert len(info.value.attempts) == 1
    # auto: where every run of the ladder stops short, the other convex method answers
    rescued = st.solve(scalar_noise, 8, settings=stalled)
    assert [(a.method, a.status) for a in rescued.stats["attempts"]] == [("conic", "MaxIterations")] * 3 + \
        [("ipm", "Solved")]
    assert rescued.cost == pytest.approx(st.solve(scalar_noise, 8).cost, rel=1e-8)
    sol = st.solve(scalar_noise, 8, settings=stalled.replace(conic_retries=({"max_iter": 200},)))
    assert [(a.status, a.outcome) for a in sol.stats["attempts"]] == [("MaxIterations", "failed"),
                                                                            ("Solved", "accepted")]
    ref = st.solve(scalar_noise, 8)
    np.testing.assert_allclose(sol.X, ref.X, rtol=0, atol=1e-12)


def test_auto_reads_its_thresholds_from_the_settings(scalar_noise, monkeypatch):
    assert [a.method for a in st.solve(scalar_noise, 30).stats["attempts"]] == ["conic"]
    # a long horizon by the threshold: the structured method first (predicted faster than the reduced
    # NLP, stochtp.solve.structured_seconds and moment_seconds), which does not converge on this unstable
    # problem without state cost (tests/test_structured.py), then the reduced NLP answers (given budgets
    # above the time each takes here)
    assert solve_module.structured_seconds(scalar_noise, 30) < solve_module.moment_seconds(scalar_noise, 30)
    monkeypatch.setattr(solve_module, "MIN_BUDGET", 600.0)
    first = st.solve(scalar_noise, 30, settings=st.Settings(auto={"moment_first_above": 0.0}))
    assert [(a.method, a.outcome) for a in first.stats["attempts"]] == [("structured", "failed"),
                                                                              ("moment", "accepted")]
    # the conic path predicted at ~0 s: no method is predicted faster, and it runs alone
    monkeypatch.setattr(solve_module, "MIN_BUDGET", 0.0)
    hurried = st.solve(scalar_noise, 30, settings=st.Settings(auto={"moment_first_above": 0.0,
                                                                    "conic_time": (1e-30, 1.0)}))
    assert [(a.method, a.status, a.outcome) for a in hurried.stats["attempts"]] == [("conic", "Solved", "accepted")]
    assert solve_module.conic_seconds(scalar_noise, 30, st.Settings(auto={"conic_time": (2.0, 1.0)})) == \
        pytest.approx(2.0 * solve_module.conic_seconds(scalar_noise, 30, st.Settings(auto={"conic_time": (1.0, 1.0)})))


def test_the_gain_certificate_tolerance_is_the_settings_one(scalar_noise):
    sol = st.solve(scalar_noise, 12, method="moment")
    residual = sol.stats["check"]["gain_residual"]
    assert 0 < residual <= DEFAULT_SETTINGS.check.gain_tol
    with pytest.raises(st.SolveError, match="not the optimal gains") as info:
        st.solve(scalar_noise, 12, method="moment", settings=st.Settings(check={"gain_tol": residual / 10}))
    assert info.value.status == "check_failed"
    assert DEFAULT_SETTINGS.check.gain_tol == 1e-6  # the default, not changed


def test_the_check_tolerances_are_the_settings_ones(scalar_noise):
    sol = st.solve(scalar_noise, 8)
    dyn = sol.stats["check"]["dynamics_residual"]
    assert 0 < dyn <= 1e-6
    with pytest.raises(st.SolveError, match="dynamics_residual") as info:
        st.solve(scalar_noise, 8, settings=st.Settings(check={"rtol": dyn / 10}, conic_retries=()))
    assert info.value.status == "check_failed" and info.value.failed == ("dynamics_residual",)
    verify = importlib.import_module("stochtp.checks").verify
    with pytest.raises(st.SolveError, match="dynamics_residual"):
        verify(sol.problem, sol.lifting, sol.X, sol.U, settings=st.Settings(check={"rtol": dyn / 10}))
    assert verify(sol.problem, sol.lifting, sol.X, sol.U, rtol=dyn * 10,
                  settings=st.Settings(check={"rtol": dyn / 10}))["dynamics_residual"] == dyn  # the argument wins


def test_the_scaling_bands_and_the_memory_limit_are_the_settings_ones():
    p = st.StochasticLQ(2.0, 1e-3, x0=[st.Uniform(6e-4, 1.4e-3)], w=[st.Normal(0, 5e-4)], R=1.0,
                        chance=[st.Chance(state=0, lower=-2e-3, upper=2e-3)])
    scaled = st.solve(p, 10)
    wide = st.solve(p, 10, settings=st.Settings(scaling={"state_band": 1e4, "input_band": 1e4, "row_band": 1e4}))
    assert scaled.stats["scaling"]["x"] == [2.0 ** -9] and wide.stats["scaling"]["x"] == [1.0]
    assert wide.stats["scaling"]["u"] == [1.0]
    # the same problem, solved in its own units (less accurately: what the scaling is for)
    assert wide.cost == pytest.approx(scaled.cost, rel=1e-4)
    with pytest.raises(st.ProblemError, match="N: horizon N = 10 needs"):
        st.solve(p, 10, settings=st.Settings(memory_fraction=1e-15))


def test_stationary_and_mpc_and_sweep_take_the_settings(scalar_noise, tmp_path):
    binding = st.examples.scalar_noise(-1.6, 1.6)
    with pytest.raises(st.SolveError) as info:
        st.stationary(binding, settings=st.Settings(stationary={"clarabel": {"max_iter": 1}}))
    assert info.value.status == "MaxIterations"
    s = st.stationary(binding, settings=st.Settings(stationary={"clarabel": {"max_iter": 100}}))
    assert s.stats.solver_status == "Solved"
    # every re-solve of the closed loop with a Clarabel that may not iterate fails, the softened one too
    cl = st.mpc(scalar_noise, 6, 2, runs=2, seed=0, screen=False, progress=False, method="conic",
                settings=st.Settings(clarabel={"max_iter": 1}, conic_retries=()))
    assert len(cl.failures) == 2 and set(cl.failures["status"]) == {"MaxIterations"}
    assert st.mpc(scalar_noise, 6, 2, runs=2, seed=0, screen=False, progress=False).failures.empty
    # a sweep solves every point with them, and its store records them
    sw = st.sweep(scalar_noise, [4, 6], method="conic", settings=st.Settings(clarabel={"max_iter": 1}, conic_retries=()),
                  errors="record", progress=False)
    assert set(sw.summary["status"]) == {"MaxIterations"}
    st.sweep(scalar_noise, [4], store=tmp_path, progress=False, settings=st.Settings(check={"gain_tol": 1e-5}))
    with pytest.raises(StoreError, match="settings"):
        st.sweep(scalar_noise, [4], store=tmp_path, progress=False)
    again = st.sweep(scalar_noise, [4], store=tmp_path, progress=False, settings={"check": {"gain_tol": 1e-5}})
    assert again.loaded == {4}


def test_settings_of_the_wrong_type_are_refused(scalar_noise):
    with pytest.raises(st.ProblemError, match="settings: expected a st.Settings"):
        st.solve(scalar_noise, 5, settings=3)
    with pytest.raises(st.ProblemError, match="Settings: unknown field 'tol'"):
        st.solve(scalar_noise, 5, settings={"tol": 1e-8})
    with pytest.raises(st.ProblemError, match="settings: expected a st.Settings"):
        st.mpc(scalar_noise, 5, 2, settings="fast", progress=False)
    # a dict of fields is a Settings
    assert resolve_settings({"check": {"gain_tol": 1e-5}}) == st.Settings(check={"gain_tol": 1e-5})


# --- the tolerances that were module constants ----------------------------------------------------

def test_the_data_feasibility_tolerance_is_the_settings_one(scalar_noise):
    # X(0) = 2 + 1e-8 against the bound 2 (scale 2): 5e-9 of the scale outside it
    p = scalar_noise.replace(x0=[st.Deterministic(2.0 + 1e-8)])
    lifting = lift(p, 4)
    with pytest.raises(st.InfeasibleError, match="at k = 0 by the initial distribution alone"):
        checks_module.check_data_feasibility(p, lifting)
    checks_module.check_data_feasibility(p, lifting, settings=st.Settings(check={"feasibility_tol": 1e-8}))
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(p, 4)
    assert info.value.status == "infeasible_initial"
    # with a looser tolerance the data check lets it through, and the solver decides
    with pytest.raises(st.SolveError) as info:
        st.solve(p, 4, settings=st.Settings(check={"feasibility_tol": 1e-8}))
    assert info.value.status != "infeasible_initial"
    # the explicit argument wins over the settings
    with pytest.raises(st.InfeasibleError):
        checks_module.check_data_feasibility(p, lifting, tol=1e-9, settings=st.Settings(check={"feasibility_tol": 1e-8}))


def test_the_parallel_feasibility_tolerance_is_the_settings_one(scalar_noise):
    # x ≥ 0.5 and x ≤ 3.5 - 1e-8, each at λ = 3 with the fresh noise's std 0.5: the mean would have to lie
    # in [2, 2 - 1e-8], empty by 5e-9 of its size
    p = scalar_noise.replace(x0=[st.Deterministic(2.0)], chance=[st.Chance(state="x", lower=0.5, prob=0.9),
                                                                  st.Chance(state="x", upper=3.5 - 1e-8, prob=0.9)])
    lifting = lift(p, 3)
    with pytest.raises(st.InfeasibleError, match="contradict each other at k = 1") as info:
        checks_module.check_parallel_feasibility(p, lifting)
    assert info.value.status == "infeasible_constraints"
    with pytest.raises(st.InfeasibleError, match="contradict each other"):
        checks_module.check_data_feasibility(p, lifting)  # which passes its tolerance on
    loose = st.Settings(check={"feasibility_tol": 1e-8})
    checks_module.check_parallel_feasibility(p, lifting, settings=loose)
    checks_module.check_data_feasibility(p, lifting, settings=loose)


def test_the_closed_form_tolerance_is_the_settings_one(scalar_noise):
    # a point that is not the optimum of the problem without chance constraints: the constrained optimum
    binding = st.examples.scalar_noise(-1.6, 1.6).replace(x0=[st.Deterministic(0.0)])
    sol = st.solve(binding, 8)
    free = binding.replace(chance=())
    raw = SimpleNamespace(X=sol.X, U=sol.U, feedback=None, iterations=7)
    ref = st.solve(free, 8).cost
    gap = abs(sol.cost - ref) / max(1.0, abs(ref))
    assert gap > 1e-6
    with pytest.raises(st.SolveError, match="acceptable level") as info:
        solve_module._check_against_closed_form(free, 8, sol.lifting, raw, None)
    assert info.value.status == "check_failed"
    got = solve_module._check_against_closed_form(free, 8, sol.lifting, raw, None,
                                                  st.Settings(check={"closed_form_rtol": 2 * gap}))
    assert got == pytest.approx(ref, rel=1e-12)
    with pytest.raises(st.SolveError):
        solve_module._check_against_closed_form(free, 8, sol.lifting, raw, None, st.Settings(check={"closed_form_rtol": gap / 2}))


def test_an_acceptable_ipopt_stop_is_held_to_the_settings_tolerance(scalar_noise, monkeypatch):
    # IPOPT reporting its acceptable level (simulated) on the problem without chance constraints, at a point
    # whose cost is 1e-7 (relative to max(1, |cost|)) off the closed form (simulated)
    free = fresh(scalar_noise).replace(chance=())
    original, costs = solve_module.run_scaled, solve_module.stage_costs

    def acceptable(*args, **kwargs):
        return dataclasses.replace(original(*args, **kwargs), status="Solved_To_Acceptable_Level")

    def off(problem, X, U):
        out = costs(problem, X, U)
        return out + 1e-7 * max(1.0, abs(float(out.sum()))) / out.size

    monkeypatch.setattr(solve_module, "run_scaled", acceptable)
    monkeypatch.setattr(solve_module, "stage_costs", off)
    sol = st.solve(free, 6, method="pce")
    assert sol.status == "Solved_To_Acceptable_Level" and "closed_form_cost" in sol.stats["check"]
    with pytest.raises(st.SolveError, match="acceptable level") as info:
        st.solve(free, 6, method="pce", settings=st.Settings(check={"closed_form_rtol": 1e-8}))
    assert info.value.status == "check_failed"


def test_the_mpc_screen_margin_is_the_settings_one(scalar_noise):
    mpc_module = importlib.import_module("stochtp.mpc.controller")
    # four tanks without noise: the ±2 chance constraints stay inactive, every step passes the screen
    problem = st.examples.four_tank().replace(w=[st.Deterministic(0.0)] * 4)
    default = st.mpc(problem, 10, 4, runs=2, seed=0, progress=False)
    assert (default.path == mpc_module.EXPLICIT).all()
    # a margin wider than the band: no explicit input passes the screen, every step is re-solved
    wide = st.mpc(problem, 10, 4, runs=2, seed=0, progress=False, settings=st.Settings(mpc={"screen_margin": 10.0}))
    assert (wide.path == mpc_module.RESOLVED).all()
    # the same closed loop: the explicit inputs were the optima
    np.testing.assert_allclose(wide.inputs, default.inputs, rtol=1e-6, atol=1e-8)
    # the screen holds the margin of the settings, relative to max(1, |bound|) = 2
    ctrl = mpc_module._Controller(scalar_noise, 6, method="auto", screen=True, soften=None,
                                  settings=st.Settings(mpc={"screen_margin": 1e-3}))
    ctrl.explicit_inputs(np.zeros((1, 1)))
    np.testing.assert_allclose(ctrl.explicit.margin, 2e-3)


def test_the_stationary_active_and_check_tolerances_are_the_settings_ones(scalar_noise, monkeypatch):
    s = st.stationary(scalar_noise)
    f = s.constraints
    assert s.active == [] and not f["active"].any()
    slack = float((f["margin"] / 2.0).min())  # relative to the row's scale max(1, |bounds|) = 2
    near = st.stationary(scalar_noise, settings=st.Settings(stationary={"active_tol": 2 * slack}))
    assert [a.side for a in near.active] == ["lower", "upper"] and near.method == "riccati"
    # a band 1e-8 narrower than the unconstrained pair's 3·std: violated by 5e-9 of the scale
    width = 2.0 - float(f["margin"].min())
    p = scalar_noise.replace(chance=[st.Chance(state="x", lower=-(width - 1e-8), upper=width - 1e-8)])
    assert st.stationary(p).method == "conic"
    loose = st.stationary(p, settings=st.Settings(stationary={"check_tol": 1e-8}))
    assert loose.method == "riccati" and 0 < loose.stats.check["chance_violation"] <= 1e-8
    # the a-posteriori check of the answer reads the same field: a Lyapunov residual of 5e-9 (simulated)
    original = stationary_pair._residuals
    monkeypatch.setattr(stationary_pair, "_residuals",
                        lambda P, out: {**original(P, out), "lyapunov_residual": 5e-9})
    with pytest.raises(st.SolveError, match="fails the a-posteriori check: lyapunov_residual = 5e-09") as info:
        st.stationary(p)
    assert info.value.status == "check_failed"
    assert st.stationary(p, settings=st.Settings(stationary={"check_tol": 1e-8})).stats.check["lyapunov_residual"] == 5e-9


def test_the_stationary_lags_are_the_settings_ones(monkeypatch):
    binding = st.examples.scalar_noise(-1.6, 1.6)
    s = st.stationary(binding)
    assert s.method == "conic" and 8 <= s.stats.lags < 24
    more = st.stationary(binding, settings=st.Settings(stationary={"lags": (24, 64)}))
    assert more.stats.lags == 24
    np.testing.assert_allclose(more.gain, s.gain, rtol=1e-9)
    # without the exact refinement the lags double until the cost settles (stationary.lag_tol) or reach the
    # largest number (stationary.lags[1]); a cost that keeps moving by 1e-4/T shows which one stops it
    seen = []
    original = stationary_pair._checked_conic

    def drifting(P, T, *args):
        seen.append(T)
        out = original(P, T, *args)
        return dataclasses.replace(out, cost=out.cost * (1 + 1e-4 / T))

    def no_polish(*args):
        raise stationary_pair._PolishFailed("switched off by the test")

    monkeypatch.setattr(stationary_pair, "_checked_conic", drifting)
    monkeypatch.setattr(stationary_pair, "_polish", no_polish)

    def lags(**fields):
        seen.clear()
        try:
            st.stationary(binding, settings=st.Settings(stationary=fields))
        except st.SolveError:
            pass  # the cone program's own gain may fail the check: only the lags it ran matter here
        return list(seen)

    assert lags(lags=(24, 192)) == [24, 48, 96, 192]
    assert lags(lags=(24, 192), lag_tol=1e-3) == [24, 48]
    assert lags(lags=(24, 60)) == [24, 48, 60]


# --- the sections reach the code that reads them -------------------------------------------------

def test_the_ipm_options_reach_the_ipm(scalar_noise):
    with pytest.raises(st.SolveError) as info:
        st.solve(scalar_noise, 12, method="ipm", settings=st.Settings(ipm={"max_iter": 1}))
    assert info.value.status == "MaxIterations" and info.value.attempts[-1].iterations == 1
    assert st.solve(scalar_noise, 12, method="ipm").stats["iterations"] > 1


def test_mpc_soften_none_stops_a_run_at_an_infeasible_step():
    # starts beyond the bound x ≤ 2: softened by default, stopped with Settings(mpc={"soften": None})
    kw = dict(runs=4, seed=7, x0=[st.Uniform(1.0, 2.6)], progress=False)
    softened = st.mpc(st.examples.scalar_noise(), 6, 4, **kw)
    stopped = st.mpc(st.examples.scalar_noise(), 6, 4, settings=st.Settings(mpc={"soften": None}), **kw)
    assert softened.failures.empty and len(softened.softened) >= 1 and softened.stats.soften == 1e4
    assert len(stopped.failures) >= 1 and stopped.softened.empty and stopped.stats.soften is None
    cheap = st.mpc(st.examples.scalar_noise(), 6, 4, settings=st.Settings(mpc={"soften": 10.0}), **kw)
    assert cheap.stats.soften == 10.0


def test_the_dissipativity_options_are_honoured():
    # the unstable mode λ = 2 is seen only through Q's eigenvalue 1e-3: a tolerance above it hides it
    p = st.StochasticLQ(np.diag([2.0, 0.5]), np.eye(2), x0=[st.Normal(0, 1)] * 2, w=[st.Normal(0, 0.1)] * 2,
                        Q=np.diag([1e-3, 1.0]), R=np.eye(2))
    assert st.dissipativity(p).strict
    blind = st.dissipativity(p, settings=st.Settings(dissipativity={"tol": 1e-2}))
    assert not blind.strict and "λ = 2" in blind.reason
    # the CSTR (Q = 0) is strict through a Lyapunov term keeping alpha_fraction of the largest α
    cstr = st.examples.cstr()
    full, third = (st.dissipativity(cstr, settings={"dissipativity": {"alpha_fraction": f}}).alpha for f in (0.9, 0.3))
    assert full == pytest.approx(st.dissipativity(cstr).alpha) and third < 0.5 * full


def _toml(table: dict, prefix: str = "settings") -> str:
    """``table`` as TOML text: its plain values under ``[prefix]``, its sub-tables as ``[prefix.name]``."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, float) and math.isinf(v):
            return "inf"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)
    plain = {k: v for k, v in table.items() if not (isinstance(v, dict) and k in SECTIONS) and v is not None}
    out = [f"[{prefix}]", *(f"{k} = {value(v)}" for k, v in plain.items())]
    for name, sub in table.items():
        if isinstance(sub, dict) and name in SECTIONS:
            out += ["", f"[{prefix}.{name}]", *(f"{k} = {value(v)}" for k, v in sub.items() if v is not None)]
    return "\n".join(out) + "\n"


SPEC = """
[system]
A = 2.0
B = 1.0
x0 = [{ dist = "normal", mean = 0.0, std = 0.5 }]
w = [{ dist = "normal", mean = 0.0, std = 0.5 }]

[cost]
R = 1.0

[sweep]
horizons = [4]
"""


def test_the_settings_tables_of_a_spec_file_round_trip():
    from stochtp.spec import parse_spec

    assert parse_spec(SPEC).settings == DEFAULT_SETTINGS
    s = st.Settings(time_limit=60.0, clarabel={"max_iter": 400}, conic_retries=({"tol_feas": 1e-7},),
                    ipm={"max_iter": 50, "max_seconds": math.inf}, auto={"ipm_time": (1e-7, 1e-6, 0.1)},
                    stationary={"clarabel": {"max_iter": 5}, "lags": (4, 8)}, structured={"line_search": True})
    text = SPEC + "\n" + _toml(s.as_dict())
    assert "[settings.ipm]" in text and "[settings.auto]" in text
    assert parse_spec(text).settings == s
    # the changed options alone give the same settings
    assert parse_spec(SPEC + "\n" + _toml(s.changed())).settings == s
    # an error names the file's line of the key
    bad = SPEC + "\n[settings]\ntime_limit = 5.0\n\n[settings.ipm]\nmax_iter = 0\n"
    line = bad.splitlines().index("max_iter = 0") + 1
    with pytest.raises(st.ProblemError, match=rf"^<spec>:{line}: settings.ipm.max_iter: Settings.ipm\['max_iter'\]: "
                                              r"expected an integer ≥ 1, got 0"):
        parse_spec(bad)
    with pytest.raises(st.ProblemError, match=r"settings.chek: Settings: unknown field 'chek'; did you mean 'check'"):
        parse_spec(SPEC + "\n[settings.chek]\nrtol = 1e-6\n")
    with pytest.raises(st.ProblemError, match=r"Settings.auto: unknown option 'conic'"):
        parse_spec(SPEC + "\n[settings]\nauto = { conic = 1.0 }\n")
