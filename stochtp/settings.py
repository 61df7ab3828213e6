"""One object for everything a solve can be tuned with: :class:`Settings`.

``st.solve``, ``st.mpc``, ``st.sweep`` and ``st.stationary`` take ``settings=st.Settings(...)``:
the options of IPOPT, of CasADi's ``nlpsol`` plugin and of Clarabel, the conic path's retry
ladder, the threshold at which ``method="auto"`` tries the reduced NLP first, the certificate
tolerance of that NLP, the tolerances of the a-posteriori check and of the checks of the data, the
memory limit, the bands of the numerical scaling, MPC's screen margin and the tolerances and lag
limits of ``st.stationary``.  Every field has a documented default (a constant of this module,
named in :class:`Settings`); unknown fields and unknown solver option names are a
:class:`~stochtp.ProblemError` raised before any solver runs.

The keywords ``solver_options=`` and ``casadi_options=`` are merged into the settings, over the field
of the method's solver (:func:`resolve_settings`), and their keys win.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import io
import math
import numbers
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .errors import ProblemError
from .ipopt_options import IPOPT_OPTIONS
from .lq import DEFAULT_CLARABEL, clarabel_settings

__all__ = ["Settings", "DEFAULT_SETTINGS", "METHOD_NAMES", "resolve_settings", "check_ipopt_options", "check_casadi_options",
           "CONIC_RETRIES", "MOMENT_FIRST_ABOVE", "CONIC_TIME", "GAIN_TOL", "CHECK_RTOL", "CHECK_CHANCE_RTOL",
           "CHECK_PROB_TOL", "FEASIBILITY_TOL", "CLOSED_FORM_RTOL", "MEMORY_FRACTION", "STATE_BAND", "INPUT_BAND",
           "COST_BAND", "ROW_BAND", "SCREEN_MARGIN", "STATIONARY_CLARABEL", "STATIONARY_ACTIVE_TOL",
           "STATIONARY_CHECK_TOL", "STATIONARY_LAG_TOL", "STATIONARY_LAGS", "STRUCTURED", "DEFAULT_IPOPT", "TIGHT_IPOPT"]

#: IPOPT options every NLP starts from: silent.
DEFAULT_IPOPT = {"print_level": 0, "sb": "yes"}

#: IPOPT options added where an NLP has chance constraints: a returned point must meet every
#: tightened constraint to 1e-9 of its scale (:func:`stochtp.checks.verify`), and IPOPT's default
#: relaxation of the bounds by 1e-8 and its tolerance of 1e-8 let the squared cone rows exceed
#: that; with these the optimum is within 1e-7 (relative) of the conic path's.
TIGHT_IPOPT = {"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 1e-12}

#: The solution methods of :func:`~stochtp.solve`, :func:`~stochtp.sweep`, :func:`~stochtp.mpc` and spec
#: files (``"auto"`` picks among them): the one list every layer validates a method name against.
METHOD_NAMES = ("conic", "pce", "moment", "structured", "ipm", "riccati")

#: Clarabel settings of the conic path's later attempts, after one that stopped short of its
#: tolerances (``AlmostSolved``, ``InsufficientProgress``): Clarabel's own defaults, then 1e-7.
#: Near the apex of a cone the primal residual can stall above the tolerance and then grow while
#: the gap keeps falling (measured on 1 of 80 random problems at N = 20, where 1e-7 met the
#: reference optimum to 2e-9); every answer is still held to the a-posteriori check's standard
#: (constraints to 1e-9 of their scale, the promised probabilities).
CONIC_RETRIES = ({"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8},
                 {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7})

#: ``auto`` tries the reduced (moment) NLP before the conic path where the conic path is predicted
#: to take longer than this many seconds (``benchmarks/bench_long.py``: the moment path wins on
#: the paper's examples from N ≈ 100 on, 14x at N = 200; it fails on the mass-spring-damper).
MOMENT_FIRST_ABOVE = 2.0

#: The conic path's time on a 2-core machine, ``a · rows^p`` seconds with ``rows`` the number of
#: cone rows (fluctuation outputs of every chance constraint and step), fitted in
#: ``benchmarks/bench_long.py`` (within a factor of 2 on the measured problems).
CONIC_TIME = (3.6e-6, 1.34)

#: Largest relative gain residual (``MomentTranscription.gain_residual``) accepted from the
#: reduced NLP: measured ≤ 7e-8 at its optima with tol = 1e-10 (its default with chance
#: constraints), ≤ 6e-4 with IPOPT's default tolerance, 0.63 at a spurious stationary point.
GAIN_TOL = 1e-6

#: Tolerances of the a-posteriori check (:func:`stochtp.checks.verify`): dynamics, initial and
#: causality residuals (relative); tightened chance constraints (relative to their scale); the
#: probability each side promises beyond its risk.
CHECK_RTOL, CHECK_CHANCE_RTOL, CHECK_PROB_TOL = 1e-6, 1e-9, 5e-7

#: Tolerance of the checks that the data alone decide infeasibility before any solver runs
#: (:func:`stochtp.checks.check_data_feasibility`, :func:`~stochtp.checks.check_parallel_feasibility`):
#: a violation by the initial law is relative to the row's scale, the noise of one step against a
#: band's width and two contradicting rows against the size of their bounds are relative too.
FEASIBILITY_TOL = 1e-9

#: An IPOPT stop at its *acceptable* level is compared with the closed form without chance
#: constraints: costs equal (or, with chance constraints, not below it) to this relative tolerance
#: (of ``max(1, |closed-form cost|)``).
CLOSED_FORM_RTOL = 1e-6

#: Share of the machine's physical memory that the coefficient arrays of one solve may take.
MEMORY_FRACTION = 0.5

#: Magnitudes inside [1/band, band] are left alone by the scaling (factor 1): states, inputs,
#: the cost, chance-constraint rows (:mod:`stochtp.scaling`).
STATE_BAND, INPUT_BAND, COST_BAND, ROW_BAND = 8.0, 8.0, 16.0, 2.0

#: MPC's explicit screen is conservative: a measured state whose unconstrained optimiser comes
#: within this margin (relative to ``max(1, |bound|)``) of a tightened bound goes to the OCP.
SCREEN_MARGIN = 1e-9

#: Clarabel settings of the stationary cone program (``st.stationary``): Clarabel's own, silent.
STATIONARY_CLARABEL = {"verbose": False}

#: ``st.stationary``: relative tolerance for calling a tightened constraint active (margin ≤ tol·scale).
STATIONARY_ACTIVE_TOL = 1e-6
#: ``st.stationary``: largest residual of an answer accepted (Lyapunov, steady-state, and the violation
#: of a tightened chance constraint relative to the scale of its row, ``max(1, |bounds|)``); also the
#: violation below which the unconstrained pair is taken as feasible.
STATIONARY_CHECK_TOL = 1e-9
#: ``st.stationary``: relative change of the cone program's cost below which doubling its lags stops
#: (or 10 times Clarabel's ``tol_gap_rel``, if larger).
STATIONARY_LAG_TOL = 1e-11
#: ``st.stationary``: free lags of the cone program, at least the first, at most the second.
STATIONARY_LAGS = (8, 4096)

#: Options of the structured interior-point method (``method="structured"``,
#: :mod:`stochtp.transcribe.structured`): its tolerance on the complementarity gap and the residuals,
#: its iteration limit, the share of an input's curvature above which an output's weight is iterated
#: as ``1/ν`` (the cone's apex), the backtracking on the residual norm, the initial weights (times
#: each output's natural scale), the most outputs (rows × steps) it takes on (its Newton systems are
#: dense in them), and the largest relative duality gap of an answer accepted.
STRUCTURED = {"tol": 1e-10, "max_iter": 100, "apex_switch": 0.9, "line_search": False, "retry_line_search": True,
              "initial_weight": 1e-2,
              "max_outputs": 4000, "gap_tol": 1e-7,
              "backtracks": 8, "neighbourhood": 10.0, "stall": 25,
              "first_above": 0.25, "min_states": 6, "time": (3.6e-8, 3.4e-8, 2.1e-5), "moment_time": (6.5e-6, 2.6e-4),
              "ipm_time": (3.5e-7, 5.7e-6, 0.16), "ipm_max_bytes": 2e9, "ipm_window_tol": 1e-7,
              "max_seconds": math.inf}

# field -> (default, kind); the order is the order of the documentation
_FIELDS: dict[str, tuple[Any, str]] = {
    "time_limit": (None, "time_limit"),
    "ipopt": (DEFAULT_IPOPT, "ipopt"),
    "ipopt_chance": (TIGHT_IPOPT, "ipopt"),
    "casadi": ({}, "casadi"),
    "clarabel": (DEFAULT_CLARABEL, "clarabel"),
    "conic_retries": (CONIC_RETRIES, "retries"),
    "clarabel_stationary": (STATIONARY_CLARABEL, "clarabel"),
    "moment_first_above": (MOMENT_FIRST_ABOVE, "threshold"),
    "conic_time": (CONIC_TIME, "pair"),
    "gain_tol": (GAIN_TOL, "positive"),
    "check_rtol": (CHECK_RTOL, "positive"),
    "check_chance_rtol": (CHECK_CHANCE_RTOL, "positive"),
    "check_prob_tol": (CHECK_PROB_TOL, "positive"),
    "feasibility_tol": (FEASIBILITY_TOL, "positive"),
    "closed_form_rtol": (CLOSED_FORM_RTOL, "positive"),
    "memory_fraction": (MEMORY_FRACTION, "fraction"),
    "state_band": (STATE_BAND, "band"),
    "input_band": (INPUT_BAND, "band"),
    "cost_band": (COST_BAND, "band"),
    "row_band": (ROW_BAND, "band"),
    "screen_margin": (SCREEN_MARGIN, "nonnegative"),
    "stationary_active_tol": (STATIONARY_ACTIVE_TOL, "positive"),
    "stationary_check_tol": (STATIONARY_CHECK_TOL, "positive"),
    "stationary_lag_tol": (STATIONARY_LAG_TOL, "positive"),
    "stationary_lags": (STATIONARY_LAGS, "lags"),
    "structured": (STRUCTURED, "structured"),
}
_MAPPINGS = frozenset(name for name, (_, kind) in _FIELDS.items()
                      if kind in ("ipopt", "casadi", "clarabel", "structured"))

IPOPT_REFERENCE = "https://coin-or.github.io/Ipopt/OPTIONS.html"


def _hint(key: str, names) -> str:
    close = difflib.get_close_matches(str(key), sorted(names), n=3)
    return f"; did you mean {', '.join(map(repr, close))}?" if close else ""


# --- solver option names ------------------------------------------------------------------------

@functools.cache
def _ipopt_knows(key: str) -> bool:
    """Whether the installed IPOPT registers an option ``key`` (for names of a newer IPOPT than the
    list of :mod:`stochtp.ipopt_options`): CasADi refuses an unknown name while building
    the solver ("No such IPOPT option"), and a known one with a value of the wrong type otherwise."""
    import casadi as ca

    x = ca.MX.sym("x")
    try:
        with _quiet_stdout():  # IPOPT prints its complaint about the probe's value itself
            ca.nlpsol("stochtp_probe", "ipopt", {"x": x, "f": x * x}, {"print_time": False, "ipopt": {key: 0}})
    except RuntimeError as exc:
        return "No such IPOPT option" not in str(exc)
    return True


@contextlib.contextmanager
def _quiet_stdout():
    """Silence file descriptor 1 (output of C libraries) for the duration of the block."""
    import os
    import sys

    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no real stdout: nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def check_ipopt_options(options: Mapping[str, Any], argname: str) -> None:
    """Raise :class:`~stochtp.ProblemError` naming ``argname`` and the first name of ``options`` that
    is not an IPOPT option (with the close matches); values are left to IPOPT.

    Examples
    --------
    >>> from stochtp.settings import check_ipopt_options
    >>> check_ipopt_options({"tol": 1e-8, "print_level": 0}, "solver_options")
    >>> try:
    ...     check_ipopt_options({"linear_solvr": "mumps"}, "solver_options")
    ... except ValueError as exc:
    ...     print(str(exc).split(" (")[0])
    solver_options: 'linear_solvr' is not an IPOPT option; did you mean 'linear_solver'?
    """
    for key in options:
        if not isinstance(key, str):
            raise ProblemError(f"{argname}: expected IPOPT option names (str), got {key!r}")
        if key in IPOPT_OPTIONS or _ipopt_knows(key):
            continue
        raise ProblemError(f"{argname}: {key!r} is not an IPOPT option{_hint(key, IPOPT_OPTIONS)} (IPOPT's "
                           f"options: {IPOPT_REFERENCE})")


@functools.lru_cache(maxsize=1)
def _casadi_names() -> frozenset[str]:
    """The option names of CasADi's ``nlpsol`` with the IPOPT plugin (from ``print_options`` of a
    tiny instance; empty when that output cannot be read, and the names are then not checked)."""
    import casadi as ca

    x = ca.MX.sym("x")
    solver = ca.nlpsol("stochtp_probe", "ipopt", {"x": x, "f": x * x}, {"print_time": False})
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        solver.print_options()
    return frozenset(re.findall(r'^> "([A-Za-z_][A-Za-z0-9_]*)"', out.getvalue(), flags=re.M))


def check_casadi_options(options: Mapping[str, Any], argname: str) -> None:
    """Raise :class:`~stochtp.ProblemError` naming ``argname`` and an option that CasADi's ``nlpsol``
    does not have (with the close matches), or ``"ipopt"``, whose options belong in
    :attr:`Settings.ipopt`."""
    names = _casadi_names() if options else frozenset()  # CasADi is asked only about a name given
    for key in options:
        if not isinstance(key, str):
            raise ProblemError(f"{argname}: expected CasADi option names (str), got {key!r}")
        if key == "ipopt":
            raise ProblemError(f"{argname}: IPOPT's options are not CasADi options here; give them as "
                               "Settings(ipopt={...}) (or solver_options= of an NLP method)")
        if names and key not in names:
            raise ProblemError(f"{argname}: {key!r} is not an option of CasADi's nlpsol{_hint(key, names)} "
                               f"(expected one of {sorted(names)})")


# --- the settings object ------------------------------------------------------------------------

def _mapping(value, name: str) -> dict:
    if not isinstance(value, Mapping):
        raise ProblemError(f"{name}: expected a dict of option name (str) -> value, got {value!r}")
    return dict(value)


def _merge(base: Mapping, update, name: str) -> dict:
    """``update`` over ``base``; a key set to ``None`` is removed (the solver's own default)."""
    out = dict(base)
    for key, value in _mapping(update, name).items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def _real(value, name: str, what: str, ok) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(float(value)) \
            or not ok(float(value)):
        raise ProblemError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def _checked(field: str, value):
    """The validated, read-only value of one field."""
    name = f"Settings.{field}"
    kind = _FIELDS[field][1]
    if kind == "ipopt":
        value = _mapping(value, name)
        check_ipopt_options(value, name)
        return MappingProxyType(value)
    if kind == "casadi":
        value = _mapping(value, name)
        check_casadi_options(value, name)
        return MappingProxyType(value)
    if kind == "clarabel":
        value = _mapping(value, name)
        if _freeze(value) != _freeze(_FIELDS[field][0]):  # the defaults are checked against Clarabel by the tests
            clarabel_settings(value, base=None, argname=name)
        return MappingProxyType(value)
    if kind == "structured":
        value = _mapping(value, name)
        for key, option in value.items():
            if key not in STRUCTURED:
                raise ProblemError(f"{name}: unknown option {key!r}{_hint(key, STRUCTURED)} (expected some of "
                                   f"{sorted(STRUCTURED)})")
            what = {"max_iter": "an integer ≥ 1", "max_outputs": "an integer ≥ 1", "backtracks": "an integer ≥ 1", "stall": "an integer ≥ 1",
                    "min_states": "an integer ≥ 1",
                    "line_search": "True or False", "retry_line_search": "True or False"}
            if key in ("max_iter", "max_outputs", "backtracks", "stall", "min_states"):
                if isinstance(option, bool) or not isinstance(option, numbers.Integral) or option < 1:
                    raise ProblemError(f"{name}[{key!r}]: expected {what[key]}, got {option!r}")
            elif key in ("line_search", "retry_line_search"):
                if not isinstance(option, bool):
                    raise ProblemError(f"{name}[{key!r}]: expected {what[key]}, got {option!r}")
            elif key == "time":
                if isinstance(option, (str, bytes)) or not hasattr(option, "__len__") or len(option) != 3:
                    raise ProblemError(f"{name}[{key!r}]: expected three numbers (a, b, c) ≥ 0, got {option!r}")
                for x in option:
                    _real(x, f"{name}[{key!r}]", "three finite numbers (a, b, c) ≥ 0", lambda v: 0 <= v < math.inf)
            elif key == "ipm_time":
                if isinstance(option, (str, bytes)) or not hasattr(option, "__len__") or len(option) != 3:
                    raise ProblemError(f"{name}[{key!r}]: expected three numbers (a, b, c) ≥ 0, got {option!r}")
                for x in option:
                    _real(x, f"{name}[{key!r}]", "three finite numbers (a, b, c) ≥ 0", lambda v: 0 <= v < math.inf)
            elif key == "moment_time":
                if isinstance(option, (str, bytes)) or not hasattr(option, "__len__") or len(option) != 2:
                    raise ProblemError(f"{name}[{key!r}]: expected two numbers (r, s) ≥ 0, got {option!r}")
                for x in option:
                    _real(x, f"{name}[{key!r}]", "two finite numbers (r, s) ≥ 0", lambda v: 0 <= v < math.inf)
            elif key == "first_above":
                _real(option, f"{name}[{key!r}]", "a number of seconds ≥ 0 (math.inf: never)", lambda x: x >= 0)
            elif key == "ipm_window_tol":
                _real(option, f"{name}[{key!r}]", "a number in [0, 1) (0: exact Newton steps)", lambda x: 0 <= x < 1)
            elif key == "max_seconds":
                _real(option, f"{name}[{key!r}]", "a number of seconds > 0 (math.inf: no limit)", lambda x: x > 0)
            else:
                _real(option, f"{name}[{key!r}]", "a positive finite number", lambda x: 0 < x < math.inf)
        return MappingProxyType(value)
    if kind == "retries":
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
            raise ProblemError(f"{name}: expected a sequence of dicts of Clarabel settings, got {value!r}")
        steps = []
        for i, step in enumerate(value):
            step = _mapping(step, f"{name}[{i}]")
            if _freeze(step) not in map(_freeze, _FIELDS[field][0]):  # a default rung: checked by the tests
                clarabel_settings(step, base=None, argname=f"{name}[{i}]")
            steps.append(MappingProxyType(step))
        return tuple(steps)
    if kind == "pair":
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
            raise ProblemError(f"{name}: expected a pair (a, p) of positive numbers, got {value!r}")
        return tuple(_real(v, name, "a pair (a, p) of positive finite numbers", lambda x: 0 < x < math.inf)
                     for v in value)
    if kind == "lags":
        what = "a pair (min, max) of integers with 1 ≤ min ≤ max"
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2 \
                or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) for v in value) \
                or not 1 <= int(value[0]) <= int(value[1]):
            raise ProblemError(f"{name}: expected {what}, got {value!r}")
        return (int(value[0]), int(value[1]))
    if kind == "time_limit":
        if value is None:
            return None
        return _real(value, name, "a positive number of seconds or None (no limit)", lambda x: x > 0)
    if kind == "threshold":
        return _real(value, name, "a number of seconds ≥ 0 (math.inf: never)", lambda x: x >= 0)
    if kind == "positive":
        return _real(value, name, "a positive finite number", lambda x: 0 < x < math.inf)
    if kind == "nonnegative":
        return _real(value, name, "a finite number ≥ 0", lambda x: 0 <= x < math.inf)
    if kind == "fraction":
        return _real(value, name, "a fraction in (0, 1]", lambda x: 0 < x <= 1)
    return _real(value, name, "a finite number > 1", lambda x: 1 < x < math.inf)  # band


def _freeze(value):
    if isinstance(value, Mapping):
        return tuple(sorted((k, repr(v)) for k, v in value.items()))
    if isinstance(value, tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _plain(value):
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True, init=False, eq=False, repr=False)
class Settings:
    """Everything a solve can be tuned with, in one immutable object.

    ``st.Settings(**fields)``: every field is optional and keyword-only.  A dictionary field given
    here is merged over its default, so the defaults a caller does not name stay (a key set to
    ``None`` is removed, leaving the solver's own default); the other fields replace their default.
    Unknown fields, unknown IPOPT, CasADi or Clarabel option names and values of the wrong kind are
    a :class:`~stochtp.ProblemError` that names them (with the close matches, and the valid ones).

    Parameters
    ----------
    time_limit : float or None, default ``None``
        Seconds for the whole of one :func:`stochtp.solve` call (each point of a sweep, each OCP of
        ``st.mpc``), every attempt of ``auto``'s chain and the conic path's retries included; ``None``
        sets no limit.  The remaining time is passed down to each solver run (IPOPT is stopped between
        iterations, Clarabel gets its ``time_limit``, the structured method its ``max_seconds``); when it
        runs out the call raises a :class:`~stochtp.SolveError` with status ``"time_limit"`` whose message
        and ``attempts`` list every attempt made.  Building a transcription, a solver's setup and an
        iteration under way are not interrupted, and an answer that arrives is returned.
    ipopt : dict, default ``{"print_level": 0, "sb": "yes"}``
        IPOPT options of every NLP (``method="pce"``, ``"moment"``, and ``auto``'s moment attempt),
        applied last: over the options each NLP sets for its structure (e.g. ``hessian_constant``
        for a QP, ``mumps_pivot_order``) and over ``ipopt_chance``.  The names are checked against
        IPOPT's (:data:`stochtp.ipopt_options.IPOPT_OPTIONS`, then the installed IPOPT).
        Default: :data:`DEFAULT_IPOPT` (silent).
    ipopt_chance : dict, default ``{"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 1e-12}``
        IPOPT options added where an NLP has chance constraints, so that its optimum meets the
        a-posteriori check (:data:`TIGHT_IPOPT`).
    casadi : dict, default ``{}``
        Options of CasADi's ``nlpsol`` (e.g. ``{"expand": True}``), applied over stochtp's
        (``print_time=False``, the derivatives it writes out).  ``"ipopt"`` is refused: IPOPT's options
        are the field ``ipopt``.
    clarabel : dict, default ``{"verbose": False, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "tol_ktratio": 1e-8, "max_iter": 200}``
        Clarabel settings of the conic path (``method="conic"``, ``auto`` with chance constraints,
        the OCPs of ``st.mpc``), over Clarabel's own defaults
        (:data:`stochtp.lq.DEFAULT_CLARABEL`).
    conic_retries : sequence of dicts, default ``CONIC_RETRIES`` (tolerances ``1e-8``, then ``1e-7``)
        The conic path's ladder: after a run that stops short of its tolerances (``AlmostSolved``,
        ``InsufficientProgress``, ``NumericalError``, ``MaxIterations``) or whose answer fails the
        check, it runs again with each of these dicts applied over ``clarabel``, in order.  ``()``
        runs the conic path once.  Default: :data:`CONIC_RETRIES`.
    clarabel_stationary : dict, default ``{"verbose": False}``
        Clarabel settings of the stationary cone program of ``st.stationary`` (over Clarabel's own
        defaults, :data:`STATIONARY_CLARABEL`).
    moment_first_above : float, default ``2.0``
        ``method="auto"`` with chance constraints runs the reduced ``moment`` NLP before the conic path
        where the conic path's predicted time exceeds this many seconds (:data:`MOMENT_FIRST_ABOVE`);
        ``math.inf`` never does.  Its budget is the predicted time of what follows it
        (:func:`stochtp.solve`).
    conic_time : (float, float), default ``(3.6e-6, 1.34)``
        ``(a, p)`` of the conic path's predicted time ``a · rows^p`` seconds, ``rows`` the number of cone
        rows (:data:`CONIC_TIME`, fitted in ``benchmarks/bench_long.py``).
    gain_tol : float, default ``1e-6``
        Largest relative residual of the reduced NLP's gain certificate accepted
        (:data:`GAIN_TOL`); a larger one is a ``SolveError`` with status ``check_failed``.
    check_rtol : float, default ``1e-6``
        Relative tolerance of the a-posteriori check on the dynamics, initial and causality
        residuals (:data:`CHECK_RTOL`).
    check_chance_rtol : float, default ``1e-9``
        Tolerance of the check on the tightened chance constraints, relative to each constraint's
        scale (:data:`CHECK_CHANCE_RTOL`).
    check_prob_tol : float, default ``5e-7``
        How far the probability a side promises may fall short of its risk (:data:`CHECK_PROB_TOL`).
    feasibility_tol : float, default ``1e-9``
        Tolerance of the checks, before any solver runs, that the data alone make the tightened chance
        constraints infeasible (:func:`stochtp.checks.check_data_feasibility` and
        :func:`~stochtp.checks.check_parallel_feasibility`, :data:`FEASIBILITY_TOL`): how far, relative to
        the constraint's scale, the initial law may violate a state constraint at ``k = 0``, the noise of
        one step may exceed a band's half-width, and two rows on one output may contradict each other
        before an ``InfeasibleError`` is raised.
    closed_form_rtol : float, default ``1e-6``
        An IPOPT stop at its acceptable level (``Solved_To_Acceptable_Level``) is compared with the closed
        form without chance constraints; its cost may differ from it (with chance constraints: fall below
        it) by this much, relative to ``max(1, |closed-form cost|)``, before the answer is a ``SolveError``
        with status ``check_failed`` (:data:`CLOSED_FORM_RTOL`).
    memory_fraction : float, default ``0.5``
        Share of physical memory the coefficient arrays of one solve may take before the horizon is
        refused (:data:`MEMORY_FRACTION`).
    state_band, input_band, cost_band, row_band : float, defaults ``8.0``, ``8.0``, ``16.0``, ``2.0``
        The scaling (``scaling=True``) leaves magnitudes inside ``[1/band, band]`` of the states, the
        inputs, the cost and the chance-constraint rows alone (:data:`STATE_BAND`, ...).
    screen_margin : float, default ``1e-9``
        ``st.mpc``'s explicit screen sends a measured state to the OCP when the unconstrained optimiser
        comes within this margin of a tightened bound, relative to ``max(1, |bound|)``
        (:data:`SCREEN_MARGIN`); ``0`` screens exactly.
    stationary_active_tol : float, default ``1e-6``
        ``st.stationary`` calls a side of a tightened chance constraint active (``Stationary.active``,
        the ``active`` column of ``constraints``) when its margin is at most this times the row's scale
        (:data:`STATIONARY_ACTIVE_TOL`).
    stationary_check_tol : float, default ``1e-9``
        Largest a-posteriori residual of a stationary answer accepted (``lyapunov_residual``,
        ``steady_state_residual``, ``chance_violation``, relative); the unconstrained pair is taken as
        feasible, and so optimal, when it violates no tightened chance constraint by more than this
        times the row's scale (:data:`STATIONARY_CHECK_TOL`).
    stationary_lag_tol : float, default ``1e-11``
        ``st.stationary`` doubles the free lags of its cone program until the cost changes by less than
        this (relative; or 10 times Clarabel's ``tol_gap_rel``, if larger) (:data:`STATIONARY_LAG_TOL`).
    stationary_lags : (int, int), default ``(8, 4096)``
        ``(min, max)`` free lags of ``st.stationary``'s cone program: the number chosen from the
        spectral radius of the closed loop is at least ``min``, and doubling stops at ``max``
        (:data:`STATIONARY_LAGS`).
    structured : dict, default ``STRUCTURED``
        Options of the structured interior-point method (``method="structured"``, and ``auto``'s attempt
        where the conic path is predicted slow): ``tol`` (``1e-10``: the relative infeasibility it
        iterates to, and a tenth of ``gap_tol`` on the duality gap), ``gap_tol`` (``1e-7``: the largest
        duality gap, relative to ``max(1, |cost|)``, of an answer accepted; a larger one is status
        ``check_failed``), ``max_iter`` (``100``), ``stall`` (``25``: iterations without progress before it
        stops, status ``InsufficientProgress``), ``line_search`` (``False``: full Newton steps) and
        ``retry_line_search`` (``True``: where the first run does not converge, a second one from its least
        infeasible iterate, with backtracking: ``backtracks`` halvings (``8``) within the ``neighbourhood``
        (``10``) of the residual-to-gap ratio of its start), ``apex_switch`` (``0.9``:
        an input output whose weight exceeds this share of its curvature is iterated in ``1/ν``),
        ``initial_weight`` (``1e-2``, times each output's natural scale), ``max_outputs`` (``4000``: above that many
        constrained outputs it declines, status ``TooLarge``), ``first_above`` (``0.25``: ``auto`` runs it
        where the conic path is predicted to take longer, in seconds; ``math.inf`` never), ``min_states``
        (``6``: with fewer states ``auto`` runs it only at long horizons, with the reduced NLP), ``max_seconds``
        (``math.inf``: the wall time after which it stops, status ``TimeLimit``; ``auto`` gives its attempt the
        smaller of this and the budget of its chain, :func:`stochtp.solve`), and the time
        models ``auto`` orders its attempts by and budgets them with: ``time`` (``(3.6e-8, 3.4e-8, 2.1e-5)``, seconds
        ``a·p·w² + b·N·n³ + c·N`` for ``p`` constrained outputs in a band ``w`` of them,
        :func:`stochtp.solve.structured_seconds`)
        ``moment_time`` (``(6.5e-6, 2.6e-4)``, seconds ``r·N·n⁴ + s·N`` of the reduced NLP,
        :func:`stochtp.solve.moment_seconds`), fitted in ``benchmarks/bench_scale.py``, and
        ``ipm_time`` (``(3.5e-7, 5.7e-6, 0.16)``, seconds ``a·W + b·p² + c`` of ``method="ipm"`` with ``W``
        the work of one pass over its coefficients and ``p`` the constrained outputs,
        :func:`stochtp.solve.ipm_seconds`, fitted on the family's runs of ``benchmarks/bench_fastpath.py``; ``ipm_max_bytes`` (``2e9``: ``method="ipm"`` declines, status
        ``TooLarge``, where its arrays are predicted to take more memory, :func:`stochtp.solve.ipm_bytes`,
        and ``auto`` does not run it), ``ipm_window_tol`` (``1e-7``: the window of its Schur complement, the
        steps over which an output's Green's matrix stays above this fraction of its largest, the rest made up
        for by refinement; ``0``: exact Newton steps)
        (:data:`STRUCTURED`).

    Examples
    --------
    >>> import stochtp as st
    >>> s = st.Settings(ipopt={"print_level": 5}, conic_retries=())
    >>> dict(s.ipopt)                      # merged over the default: "sb" stays
    {'print_level': 5, 'sb': 'yes'}
    >>> s
    Settings(ipopt={'print_level': 5, 'sb': 'yes'}, conic_retries=())
    >>> s.replace(ipopt={"tol": 1e-9}).ipopt["print_level"]   # replace merges over the current value
    5
    >>> sol = st.solve(st.examples.scalar_noise(), 10, settings=st.Settings(clarabel={"max_iter": 100}))
    >>> sol.stats["method"]
    'conic'
    >>> try:
    ...     st.Settings(gain_tolerance=1e-5)
    ... except st.ProblemError as exc:
    ...     print(str(exc).split(" (")[0])
    Settings: unknown field 'gain_tolerance'; did you mean 'gain_tol'?
    """

    time_limit: float | None
    ipopt: Mapping[str, Any]
    ipopt_chance: Mapping[str, Any]
    casadi: Mapping[str, Any]
    clarabel: Mapping[str, Any]
    conic_retries: tuple[Mapping[str, Any], ...]
    clarabel_stationary: Mapping[str, Any]
    moment_first_above: float
    conic_time: tuple[float, float]
    gain_tol: float
    check_rtol: float
    check_chance_rtol: float
    check_prob_tol: float
    feasibility_tol: float
    closed_form_rtol: float
    memory_fraction: float
    state_band: float
    input_band: float
    cost_band: float
    row_band: float
    screen_margin: float
    stationary_active_tol: float
    stationary_check_tol: float
    stationary_lag_tol: float
    stationary_lags: tuple[int, int]
    structured: Mapping[str, Any]

    def __init__(self, **fields: Any):
        _check_names(fields, "Settings")
        values = {}
        for name, (default, _) in _FIELDS.items():
            if name not in fields:
                values[name] = default
            elif name in _MAPPINGS:
                values[name] = _merge(default, fields[name], f"Settings.{name}")
            else:
                values[name] = fields[name]
        self._set(values)

    def _set(self, values: dict) -> None:
        for name in _FIELDS:
            object.__setattr__(self, name, _checked(name, values[name]))

    @classmethod
    def _make(cls, values: dict) -> Settings:
        """A settings object of exactly these field values (no merge over the defaults)."""
        out = object.__new__(cls)
        out._set({**{n: d for n, (d, _) in _FIELDS.items()}, **values})
        return out

    def replace(self, **changes: Any) -> Settings:
        """A copy with ``changes``: a dictionary field merged over its current value (``None`` removes
        a key), any other field replaced.

        Examples
        --------
        >>> import stochtp as st
        >>> s = st.Settings(clarabel={"verbose": True}).replace(clarabel={"max_iter": 50}, gain_tol=1e-5)
        >>> s.clarabel["verbose"], s.clarabel["max_iter"], s.gain_tol
        (True, 50, 1e-05)
        """
        _check_names(changes, "Settings.replace")
        values = self.as_dict()
        for name, value in changes.items():
            values[name] = _merge(getattr(self, name), value, f"Settings.{name}") if name in _MAPPINGS else value
        return Settings._make(values)

    def as_dict(self) -> dict:
        """The fields as plain data (dicts and lists)."""
        return {name: _plain(getattr(self, name)) for name in _FIELDS}

    def changed(self) -> dict:
        """The fields that differ from their defaults, as plain data."""
        return {name: value for name, value in self.as_dict().items()
                if _freeze(getattr(self, name)) != _freeze(getattr(DEFAULT_SETTINGS, name))}

    def key(self, *names: str) -> tuple:
        """A hashable key of the fields ``names`` (all by default), for caches."""
        return tuple((name, _freeze(getattr(self, name))) for name in (names or _FIELDS))

    def __eq__(self, other) -> bool:
        return isinstance(other, Settings) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        changed = self.changed() if "DEFAULT_SETTINGS" in globals() else {}
        return "Settings(" + ", ".join(f"{k}={_freeze_repr(getattr(self, k))}" for k in changed) + ")"

    def __reduce__(self):
        return (Settings._make, (self.as_dict(),))


def _freeze_repr(value) -> str:
    if isinstance(value, Mapping):
        return repr(dict(value))
    if isinstance(value, tuple):
        return "(" + ", ".join(_freeze_repr(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    return repr(value)


def _check_names(fields: Mapping, where: str) -> None:
    for key in fields:
        if key not in _FIELDS:
            raise ProblemError(f"{where}: unknown field {key!r}{_hint(key, _FIELDS)} (the fields are "
                               f"{', '.join(_FIELDS)})")


#: The defaults: ``Settings()``.
DEFAULT_SETTINGS = Settings()

#: Which field of the settings the ``solver_options=`` keyword of each solver fills.
_SOLVER_FIELDS = {"ipopt": "ipopt", "clarabel": "clarabel", "clarabel_stationary": "clarabel_stationary"}


def resolve_settings(settings: Settings | Mapping[str, Any] | None, *, solver: str | None = None,
                     solver_options: Mapping[str, Any] | None = None,
                     casadi_options: Mapping[str, Any] | None = None) -> Settings:
    """The settings of a call: ``settings`` (a :class:`Settings`, a dict of its fields, or ``None`` for
    the defaults) with the keywords merged in, whose keys win: ``solver_options`` into the
    field ``solver`` (``"ipopt"``, ``"clarabel"`` or ``"clarabel_stationary"``; ``None``: a method
    without a solver, the options are not used) and ``casadi_options`` into ``casadi``.

    Raises :class:`~stochtp.ProblemError` naming ``settings``, ``solver_options`` or
    ``casadi_options`` for a wrong type or an unknown option name.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.settings import resolve_settings
    >>> s = resolve_settings(st.Settings(ipopt={"tol": 1e-8}), solver="ipopt", solver_options={"tol": 1e-9})
    >>> s.ipopt["tol"], s.ipopt["sb"]      # the keyword wins, the defaults stay
    (1e-09, 'yes')
    """
    if settings is None:
        out = DEFAULT_SETTINGS
    elif isinstance(settings, Settings):
        out = settings
    elif isinstance(settings, Mapping):
        out = Settings(**settings)
    else:
        raise ProblemError(f"settings: expected a st.Settings (or a dict of its fields), got "
                           f"{type(settings).__name__}")
    changes = {}
    if solver_options is not None:
        options = _mapping(solver_options, "solver_options")
        if options and solver is not None:
            if solver == "ipopt":
                check_ipopt_options(options, "solver_options")
            else:
                clarabel_settings(options, base=None, argname="solver_options")
            changes[_SOLVER_FIELDS[solver]] = options
    if casadi_options is not None:
        options = _mapping(casadi_options, "casadi_options")
        if options:
            check_casadi_options(options, "casadi_options")
            changes["casadi"] = options
    return out.replace(**changes) if changes else out
