"""One object for everything a solve can be tuned with: :class:`Settings`.

``st.solve``, ``st.mpc``, ``st.sweep``, ``st.stationary`` and ``st.dissipativity`` take
``settings=st.Settings(...)``, and nothing else tunes them.  At its top level are the call's time
limit and memory share and the options of the solvers (IPOPT, CasADi's ``nlpsol``, Clarabel and the
conic path's retry ladder); the rest is in typed sections, one per part of the package:

=================  =============================  ==============================================
field              section                        what it tunes
=================  =============================  ==============================================
``ipm``            :class:`IPMOptions`            ``method="ipm"``, the structured conic IPM
``structured``     :class:`StructuredOptions`     ``method="structured"``, the reduced IPM
``auto``           :class:`AutoOptions`           which method ``auto`` tries first, its budgets
``check``          :class:`CheckOptions`          the a-posteriori check and the data checks
``scaling``        :class:`ScalingOptions`        the bands of the numerical scaling
``stationary``     :class:`StationaryOptions`     ``st.stationary``
``mpc``            :class:`MPCOptions`            ``st.mpc``: its screen, its softened steps
``dissipativity``  :class:`DissipativityOptions`  ``st.dissipativity``
=================  =============================  ==============================================

Each option is declared once, as a field of its section (its default, its meaning and its check);
the sections' docstrings are written from those declarations.  Unknown names and values of the wrong
kind are a :class:`~stochtp.ProblemError` raised before any solver runs.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import textwrap
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

from .errors import ProblemError
from .solver_names import check_casadi_names, check_clarabel_settings, check_ipopt_names
from .solver_names import hint as _hint

__all__ = ["Settings", "DEFAULT_SETTINGS", "METHOD_NAMES", "SECTIONS", "resolve_settings", "IPMOptions",
           "StructuredOptions", "AutoOptions", "CheckOptions", "ScalingOptions", "StationaryOptions",
           "MPCOptions", "DissipativityOptions", "DEFAULT_IPOPT", "TIGHT_IPOPT", "DEFAULT_CLARABEL"]

#: IPOPT options every NLP starts from: silent.
DEFAULT_IPOPT = {"print_level": 0, "sb": "yes"}

#: IPOPT options added where an NLP has chance constraints: a returned point must meet every
#: tightened constraint to 1e-9 of its scale (:func:`stochtp.checks.verify`), and IPOPT's default
#: relaxation of the bounds by 1e-8 and its tolerance of 1e-8 let the squared cone rows exceed
#: that; with these the optimum is within 1e-7 (relative) of the conic path's.
TIGHT_IPOPT = {"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 1e-12}

#: Clarabel settings every conic solve starts from: silent, and tolerances that put the
#: optimum within 1e-7 (relative) of the exact one (the defaults of 1e-8 leave ~1e-6 on
#: badly scaled problems; measured in ``benchmarks/bench_robust.py``).
DEFAULT_CLARABEL = {"verbose": False, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9,
                    "tol_ktratio": 1e-8, "max_iter": 200}

#: The solution methods of :func:`~stochtp.solve`, :func:`~stochtp.sweep`, :func:`~stochtp.mpc` and spec
#: files (``"auto"`` picks among them): the one list every layer validates a method name against.
METHOD_NAMES = ("conic", "pce", "moment", "structured", "ipm", "riccati")

# --- the checks of one value ----------------------------------------------------------------------
# Each returns the validated, read-only value, or raises a ProblemError naming the option.

Check = Callable[[Any, str], Any]


def _real(value, name: str, what: str, ok) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(float(value)) \
            or not ok(float(value)):
        raise ProblemError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def _number(what: str, ok) -> Check:
    def check(value, name):
        return _real(value, name, what, ok)
    return check


_positive = _number("a positive finite number", lambda x: 0 < x < math.inf)
_nonnegative = _number("a finite number ≥ 0", lambda x: 0 <= x < math.inf)
_fraction = _number("a fraction in (0, 1]", lambda x: 0 < x <= 1)
_band = _number("a finite number > 1", lambda x: 1 < x < math.inf)
_threshold = _number("a number of seconds ≥ 0 (math.inf: never)", lambda x: x >= 0)
_seconds = _number("a number of seconds > 0 (math.inf: no limit)", lambda x: x > 0)
_window = _number("a number in [0, 1) (0: exact Newton steps)", lambda x: 0 <= x < 1)


def _integer(value, name):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ProblemError(f"{name}: expected an integer ≥ 1, got {value!r}")
    return int(value)


def _flag(value, name):
    if not isinstance(value, bool):
        raise ProblemError(f"{name}: expected True or False, got {value!r}")
    return value


def _optional(check: Check, what: str) -> Check:
    def optional(value, name):
        if value is None:
            return None
        try:
            return check(value, name)
        except ProblemError:
            raise ProblemError(f"{name}: expected {what}, got {value!r}") from None
    return optional


def _numbers(letters: str, ok=lambda x: 0 <= x < math.inf, kind: str = "≥ 0") -> Check:
    """A tuple of ``len(letters)`` finite numbers (the coefficients of a time model)."""
    k = len(letters)
    what = f"{k} finite numbers ({', '.join(letters)}) {kind}"

    def check(value, name):
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) != k:
            raise ProblemError(f"{name}: expected {what}, got {value!r}")
        return tuple(_real(v, name, what, ok) for v in value)
    return check


def _lags(value, name):
    what = "a pair (min, max) of integers with 1 ≤ min ≤ max"
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2 \
            or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) for v in value) \
            or not 1 <= int(value[0]) <= int(value[1]):
        raise ProblemError(f"{name}: expected {what}, got {value!r}")
    return (int(value[0]), int(value[1]))


def _options(value, name: str) -> dict:
    if not isinstance(value, Mapping):
        raise ProblemError(f"{name}: expected a dict of option name (str) -> value, got {value!r}")
    return dict(value)


def _ipopt(value, name):
    value = _options(value, name)
    check_ipopt_names(value, name)
    return MappingProxyType(value)


def _casadi(value, name):
    value = _options(value, name)
    check_casadi_names(value, name)
    return MappingProxyType(value)


def _clarabel(*defaults: Mapping) -> Check:
    """Clarabel settings; ``defaults`` are not asked of Clarabel (the tests check them), so that the
    default settings import nothing."""
    known = [_freeze(d) for d in defaults]

    def check(value, name):
        value = _options(value, name)
        if _freeze(value) not in known:
            check_clarabel_settings(value, name)
        return MappingProxyType(value)
    return check


def _retries(value, name):
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
        raise ProblemError(f"{name}: expected a sequence of dicts of Clarabel settings, got {value!r}")
    return tuple(_clarabel(*_CONIC_RETRIES)(step, f"{name}[{i}]") for i, step in enumerate(value))


def _merge(base: Mapping, update, name: str) -> dict:
    """``update`` over ``base``; a key set to ``None`` is removed (the solver's own default)."""
    out = dict(base)
    for key, value in _options(update, name).items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def _freeze(value):
    if isinstance(value, _Options):
        return tuple((f.name, _freeze(getattr(value, f.name))) for f in dataclasses.fields(value))
    if isinstance(value, Mapping):
        return tuple(sorted((k, repr(v)) for k, v in value.items()))
    if isinstance(value, (tuple, list)):
        return tuple(_freeze(v) for v in value)
    return value


def _plain(value):
    if isinstance(value, _Options):
        return value.as_dict()
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _show(value) -> str:
    if isinstance(value, float) and math.isinf(value):
        return "math.inf" if value > 0 else "-math.inf"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k!r}: {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, tuple):
        return "(" + ", ".join(_show(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    return repr(value)


# --- one declaration per option -------------------------------------------------------------------

def option(default, kind: str, doc: str, check: Check, *, merge: bool = False):
    """A field of a section: its ``default``, its ``kind`` and meaning as the docstring shows them, and
    the ``check`` of a value.  ``merge``: a dict given for it is merged over its current value."""
    metadata = {"kind": kind, "doc": doc, "check": check, "merge": merge, "default": default}
    if isinstance(default, Mapping):
        return field(default_factory=lambda: MappingProxyType(dict(default)), metadata=metadata)
    return field(default=default, metadata=metadata)


def section(cls: type[_Options], doc: str):
    """A field of :class:`Settings` that holds the section ``cls``."""
    return field(default_factory=cls, metadata={"kind": f"{cls.__name__} or dict", "doc": doc, "section": cls,
                                                "merge": False, "default": None})


def _parameters(cls) -> str:
    """The numpydoc ``Parameters`` section of ``cls``, from its fields' declarations."""
    lines = ["Parameters", "----------"]
    for f in dataclasses.fields(cls):
        meta = f.metadata
        head = f"{f.name} : {meta['kind']}"
        if "section" not in meta:
            head += f", default ``{_show(meta['default'])}``"
        lines.append(head)
        lines += textwrap.wrap(meta["doc"], 100, initial_indent="    ", subsequent_indent="    ",
                               break_on_hyphens=False, break_long_words=False)
    return "\n".join(lines)


def _documented(cls):
    """``cls`` with the ``Parameters`` of its fields appended to its docstring (after the summary)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    summary, sep, rest = doc.partition("\n\nExamples\n--------")
    cls.__doc__ = summary.rstrip() + "\n\n" + _parameters(cls) + ("\n\nExamples\n--------" + rest if sep else "") + "\n"
    return cls


class _Options:
    """What every section shares: validation, merging and plain data."""

    _name: ClassVar[str]

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, f.metadata["check"](getattr(self, f.name), self._where(f.name)))

    @classmethod
    def _where(cls, key: str) -> str:
        return f"Settings.{cls._name}[{key!r}]"

    @classmethod
    def _names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def merged(self, update) -> _Options:
        """A copy with ``update`` (a dict of some of its options, or a whole section) over its values."""
        cls = type(self)
        if isinstance(update, cls):
            return update
        if not isinstance(update, Mapping):
            raise ProblemError(f"Settings.{cls._name}: expected a dict of its options (or a "
                               f"st.settings.{cls.__name__}), got {update!r}")
        names = cls._names()
        for key in update:
            if key not in names:
                raise ProblemError(f"Settings.{cls._name}: unknown option {key!r}{_hint(key, names)} (the options "
                                   f"are {', '.join(names)})")
        values = {}
        for f in dataclasses.fields(cls):
            value = getattr(self, f.name)
            if f.name in update:
                new = update[f.name]
                value = _merge(value, new, self._where(f.name)) if f.metadata["merge"] else new
            values[f.name] = value
        return cls(**values)

    def as_dict(self) -> dict:
        """The options as plain data (dicts and lists)."""
        return {name: _plain(getattr(self, name)) for name in self._names()}

    def changed(self) -> dict:
        """The options that differ from their defaults, as plain data."""
        default = type(self)()
        return {name: _plain(getattr(self, name)) for name in self._names()
                if _freeze(getattr(self, name)) != _freeze(getattr(default, name))}

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and _freeze(self) == _freeze(other)

    def __hash__(self) -> int:
        return hash(_freeze(self))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(" + ", ".join(f"{k}={_show(getattr(self, k))}" for k in self.changed()) + ")"


_FROZEN = dict(frozen=True, kw_only=True, eq=False, repr=False)


# --- the sections ---------------------------------------------------------------------------------

@_documented
@dataclass(**_FROZEN)
class IPMOptions(_Options):
    """Options of ``method="ipm"``, the structured conic interior-point method
    (:mod:`stochtp.transcribe.socp`), and of ``auto``'s attempt with it."""

    _name: ClassVar[str] = "ipm"
    max_iter: int = option(100, "int", "Its iteration limit (status ``MaxIterations``).", _integer)
    tol_feas: float = option(1e-8, "float", "Relative primal and dual residual of its stopping test.", _positive)
    tol_gap: float = option(1e-8, "float", "Relative duality gap of its stopping test.", _positive)
    window_tol: float = option(
        1e-7, "float", "The window of its Schur complement: the steps over which an output's Green's matrix "
        "stays above this fraction of its largest, the rest made up for by refinement; ``0``: exact Newton "
        "steps.", _window)
    max_bytes: float = option(
        2e9, "float", "It declines (status ``TooLarge``), and ``auto`` does not run it, where its arrays are "
        "predicted to take more bytes than this (:func:`stochtp.transcribe.socp.method.ipm_bytes`).", _positive)
    max_seconds: float = option(
        math.inf, "float", "The wall time after which it stops (status ``TimeLimit``); ``auto`` gives its "
        "attempt the smaller of this and the budget of its chain.", _seconds)


@_documented
@dataclass(**_FROZEN)
class StructuredOptions(_Options):
    """Options of ``method="structured"``, the reduced structured interior-point method
    (:mod:`stochtp.transcribe.structured`), and of ``auto``'s attempt with it."""

    _name: ClassVar[str] = "structured"
    tol: float = option(1e-10, "float", "The relative infeasibility it iterates to, and a tenth of ``gap_tol`` "
                        "on the duality gap.", _positive)
    gap_tol: float = option(1e-7, "float", "The largest duality gap, relative to ``max(1, |cost|)``, of an "
                            "answer accepted; a larger one is status ``check_failed``.", _positive)
    max_iter: int = option(100, "int", "Its iteration limit.", _integer)
    stall: int = option(25, "int", "Iterations without progress before it stops (status "
                        "``InsufficientProgress``).", _integer)
    line_search: bool = option(False, "bool", "Backtrack on the residual norm from the first run on; "
                               "``False``: full Newton steps.", _flag)
    retry_line_search: bool = option(True, "bool", "Where the first run does not converge, a second one from "
                                     "its least infeasible iterate, with backtracking.", _flag)
    backtracks: int = option(8, "int", "Halvings of a step in the backtracking.", _integer)
    neighbourhood: float = option(10.0, "float", "The backtracking keeps the ratio of residual to gap within "
                                  "this factor of its start's.", _positive)
    apex_switch: float = option(0.9, "float", "An input output whose weight exceeds this share of its curvature "
                                "is iterated in ``1/ν`` (the apex of its cone).", _positive)
    initial_weight: float = option(1e-2, "float", "The initial weights, times each output's natural scale.",
                                   _positive)
    max_outputs: int = option(4000, "int", "Above this many constrained outputs (rows × steps) it declines, "
                              "status ``TooLarge`` (its Newton systems are dense in them).", _integer)
    max_seconds: float = option(math.inf, "float", "The wall time after which it stops (status "
                                "``TimeLimit``); ``auto`` gives its attempt the smaller of this and the budget "
                                "of its chain.", _seconds)


@_documented
@dataclass(**_FROZEN)
class AutoOptions(_Options):
    """``method="auto"``'s policy: which method it tries first where there are chance constraints, and the
    time models it orders its attempts by and budgets them with (:func:`stochtp.solve`)."""

    _name: ClassVar[str] = "auto"
    moment_first_above: float = option(
        2.0, "float", "The reduced ``moment`` NLP runs before the conic path where the conic path's predicted "
        "time exceeds this many seconds (``benchmarks/bench_long.py``: it wins on the paper's examples from "
        "N ≈ 100 on); ``math.inf`` never.", _threshold)
    structured_first_above: float = option(
        0.25, "float", "The structured method runs before the conic path where the conic path is predicted to "
        "take longer than this many seconds; ``math.inf`` never.", _threshold)
    structured_min_states: int = option(
        6, "int", "With fewer states the structured method runs only where the reduced NLP would "
        "(``moment_first_above``).", _integer)
    conic_time: tuple[float, float] = option(
        (3.6e-6, 1.34), "(float, float)", "``(a, p)`` of the conic path's predicted time ``a · rows^p`` "
        "seconds, ``rows`` the number of cone rows (fitted in ``benchmarks/bench_long.py``).",
        _numbers("ap", lambda x: 0 < x < math.inf, "> 0"))
    structured_time: tuple[float, float, float] = option(
        (3.6e-8, 3.4e-8, 2.1e-5), "(float, float, float)", "``(a, b, c)`` of the structured method's predicted "
        "time ``a·p·w² + b·N·n³ + c·N`` seconds for ``p`` constrained outputs in a band ``w`` of them "
        "(:func:`stochtp.solve.structured_seconds`, fitted in ``benchmarks/bench_scale.py``).", _numbers("abc"))
    moment_time: tuple[float, float] = option(
        (6.5e-6, 2.6e-4), "(float, float)", "``(r, s)`` of the reduced NLP's predicted time ``r·N·n⁴ + s·N`` "
        "seconds (:func:`stochtp.solve.moment_seconds`, fitted in ``benchmarks/bench_scale.py``).",
        _numbers("rs"))
    ipm_time: tuple[float, float, float] = option(
        (3.5e-7, 5.7e-6, 0.16), "(float, float, float)", "``(a, b, c)`` of ``method=\"ipm\"``'s predicted "
        "time ``a·W + b·p² + c`` seconds, ``W`` the work of one pass over its coefficients and ``p`` the "
        "constrained outputs (:func:`stochtp.solve.ipm_seconds`, fitted in "
        "``benchmarks/bench_fastpath.py``).", _numbers("abc"))
    ipm_compile_time: float = option(
        16.0, "float", "Seconds added to ``ipm``'s predicted time where its kernels are neither compiled in "
        "this process nor in numba's disk cache (the first solve after installing; "
        "``benchmarks/bench_startup.py``).", _nonnegative)
    structured_compile_time: float = option(
        5.0, "float", "The same for the structured method's kernels.", _nonnegative)


@_documented
@dataclass(**_FROZEN)
class CheckOptions(_Options):
    """Tolerances of the a-posteriori check of an answer (:func:`stochtp.checks.verify`) and of the checks
    of the data before any solver runs."""

    _name: ClassVar[str] = "check"
    rtol: float = option(1e-6, "float", "Relative tolerance on the dynamics, initial and causality residuals.",
                         _positive)
    chance_rtol: float = option(1e-9, "float", "Tolerance on the tightened chance constraints, relative to each "
                                "constraint's scale.", _positive)
    prob_tol: float = option(5e-7, "float", "How far the probability a side promises may fall short of its "
                             "risk.", _positive)
    feasibility_tol: float = option(
        1e-9, "float", "Tolerance of the checks that the data alone make the tightened chance constraints "
        "infeasible (:func:`stochtp.checks.check_data_feasibility`, "
        ":func:`~stochtp.checks.check_parallel_feasibility`): how far, relative to the constraint's scale, the "
        "initial law may violate a state constraint at ``k = 0``, the noise of one step may exceed a band's "
        "half-width, and two rows on one output may contradict each other before an ``InfeasibleError`` is "
        "raised.", _positive)
    closed_form_rtol: float = option(
        1e-6, "float", "An IPOPT stop at its acceptable level is compared with the closed form without chance "
        "constraints: its cost may differ from it (with chance constraints: fall below it) by this much, "
        "relative to ``max(1, |closed-form cost|)``, before it is a ``SolveError`` with status "
        "``check_failed``.", _positive)
    gain_tol: float = option(
        1e-6, "float", "Largest relative residual of the reduced NLP's gain certificate accepted (measured ≤ "
        "7e-8 at its optima, 0.63 at a spurious stationary point); a larger one is status ``check_failed``.",
        _positive)


@_documented
@dataclass(**_FROZEN)
class ScalingOptions(_Options):
    """The bands of the numerical scaling (``scaling=True``, :mod:`stochtp.scaling`): magnitudes inside
    ``[1/band, band]`` are left alone (factor 1)."""

    _name: ClassVar[str] = "scaling"
    state_band: float = option(8.0, "float", "The band of the states.", _band)
    input_band: float = option(8.0, "float", "The band of the inputs.", _band)
    cost_band: float = option(16.0, "float", "The band of the cost.", _band)
    row_band: float = option(2.0, "float", "The band of the chance-constraint rows.", _band)


@_documented
@dataclass(**_FROZEN)
class StationaryOptions(_Options):
    """Options of ``st.stationary``: the cone program's solver and lags, and its tolerances."""

    _name: ClassVar[str] = "stationary"
    clarabel: Mapping[str, Any] = option(
        {"verbose": False}, "dict", "Clarabel settings of the stationary cone program, over Clarabel's own "
        "defaults (a dict given is merged over this one; a key set to ``None`` is removed).",
        _clarabel({"verbose": False}), merge=True)
    active_tol: float = option(1e-6, "float", "A side of a tightened chance constraint is active "
                               "(``Stationary.active``) when its margin is at most this times the row's scale.",
                               _positive)
    check_tol: float = option(
        1e-9, "float", "Largest a-posteriori residual of an answer accepted (Lyapunov, steady state, the "
        "violation of a tightened chance constraint relative to its row's scale); the unconstrained pair is "
        "taken as feasible, and so optimal, when it violates no constraint by more.", _positive)
    lag_tol: float = option(1e-11, "float", "The free lags of the cone program are doubled until its cost "
                            "changes by less than this (relative; or 10 times Clarabel's ``tol_gap_rel``, if "
                            "larger).", _positive)
    lags: tuple[int, int] = option((8, 4096), "(int, int)", "``(min, max)`` free lags of the cone program: the "
                                   "number chosen from the spectral radius of the closed loop is at least "
                                   "``min``, and doubling stops at ``max``.", _lags)


@_documented
@dataclass(**_FROZEN)
class MPCOptions(_Options):
    """Options of the closed loop of ``st.mpc``."""

    _name: ClassVar[str] = "mpc"
    screen_margin: float = option(
        1e-9, "float", "The explicit screen sends a measured state to the OCP when the unconstrained optimiser "
        "comes within this margin of a tightened bound, relative to ``max(1, |bound|)``; ``0`` screens "
        "exactly.", _nonnegative)
    soften: float | None = option(
        1e4, "float or None", "The exact-penalty weight ``ρ`` of softened steps, in the cost's units per unit "
        "of a constraint's output (the softened SOCP adds ``ρ·Σt`` for the slacks ``t`` of the tightened "
        "cones).  A step whose OCP is proved infeasible from the measured state applies the first input of "
        "the softened SOCP instead (``path`` 2, a row of ``ClosedLoop.softened``) and the run goes on; "
        "``None`` stops the run there (a row of ``ClosedLoop.failures``).  The penalty is exact (the softened "
        "optimum is the hard one wherever that exists) once ``ρ`` exceeds the largest multiplier of the "
        "tightened cones, the marginal cost of moving a bound by one unit.  ``1e4`` leaves two to three "
        "orders of magnitude above the multipliers of problems stated in order-one units (measured at the "
        "re-solved steps of closed loops: at most 4 for ``examples.scalar_noise``, 43 for "
        "``examples.four_tank`` with a binding level bound, 13 for a mass–spring–damper at its position "
        "bound), so that at an infeasible step the violation outweighs the cost and the softened input is "
        "close to the least-violation one; larger weights only worsen the conditioning of the softened SOCP.  "
        "Scale it with the cost for problems whose costs are far from order one.",
        _optional(_positive, "a positive finite penalty weight or None"))


@_documented
@dataclass(**_FROZEN)
class DissipativityOptions(_Options):
    """Options of ``st.dissipativity``'s certificate."""

    _name: ClassVar[str] = "dissipativity"
    tol: float = option(1e-9, "float", "Relative tolerance of definiteness and of the PBH rank test.", _positive)
    alpha_fraction: float = option(0.9, "float", "The augmented storage keeps at least this fraction of the "
                                   "largest attainable ``α``.", _number("a fraction in (0, 1)",
                                                                           lambda x: 0 < x < 1))


#: The sections of :class:`Settings`, by field name.
SECTIONS: dict[str, type[_Options]] = {cls._name: cls for cls in (
    IPMOptions, StructuredOptions, AutoOptions, CheckOptions, ScalingOptions, StationaryOptions, MPCOptions,
    DissipativityOptions)}

#: The ladder's defaults (tolerances 1e-8, then 1e-7), see ``Settings.conic_retries``.
_CONIC_RETRIES = ({"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8},
                  {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7})


def _time_limit(value, name):
    if value is None:
        return None
    return _real(value, name, "a positive number of seconds or None (no limit)", lambda x: x > 0)


# --- the settings object ------------------------------------------------------------------------

@_documented
@dataclass(frozen=True, init=False, eq=False, repr=False)
class Settings:
    """Everything a solve can be tuned with, in one immutable object.

    ``st.Settings(**fields)``: every field is optional and keyword-only.  A section (``ipm``,
    ``structured``, ``auto``, ``check``, ``scaling``, ``stationary``, ``mpc``, ``dissipativity``) is given
    as a dict of some of its options, merged over its defaults, or as a whole section object; a dict of
    solver options is merged over its default, so the defaults a caller does not name stay (a key set to
    ``None`` is removed, leaving the solver's own default); the other fields replace their default.
    Unknown fields and options, unknown IPOPT, CasADi or Clarabel option names and values of the wrong
    kind are a :class:`~stochtp.ProblemError` that names them (with the close matches).

    Examples
    --------
    >>> import stochtp as st
    >>> s = st.Settings(ipopt={"print_level": 5}, ipm={"max_iter": 50})
    >>> dict(s.ipopt)                      # merged over the default: "sb" stays
    {'print_level': 5, 'sb': 'yes'}
    >>> s.ipm.max_iter, s.ipm.tol_feas
    (50, 1e-08)
    >>> s
    Settings(ipopt={'print_level': 5, 'sb': 'yes'}, ipm={'max_iter': 50})
    >>> s.replace(ipm={"tol_gap": 1e-9}).ipm   # replace merges over the current value
    IPMOptions(max_iter=50, tol_gap=1e-09)
    >>> sol = st.solve(st.examples.scalar_noise(), 10, settings=st.Settings(clarabel={"max_iter": 100}))
    >>> sol.stats["method"]
    'conic'
    >>> try:
    ...     st.Settings(ipm={"window": 0.0})
    ... except st.ProblemError as exc:
    ...     print(str(exc).split(" (")[0])
    Settings.ipm: unknown option 'window'; did you mean 'window_tol'?
    """

    time_limit: float | None = option(
        None, "float or None", "Seconds for the whole of one :func:`stochtp.solve` call (each point of a "
        "sweep, each OCP of ``st.mpc``), every attempt of ``auto``'s chain and the conic path's retries "
        "included; ``None`` sets no limit.  The remaining time is passed down to each solver run; when it runs "
        "out the call raises a :class:`~stochtp.SolveError` with status ``\"time_limit\"`` whose ``attempts`` "
        "list every attempt made.  Building a transcription, a solver's setup and an iteration under way are "
        "not interrupted.", _time_limit)
    memory_fraction: float = option(0.5, "float", "Share of physical memory the coefficient arrays of one solve "
                                    "may take before the horizon is refused.", _fraction)
    ipopt: Mapping[str, Any] = option(
        DEFAULT_IPOPT, "dict", "IPOPT options of every NLP (``method=\"pce\"``, ``\"moment\"``, ``auto``'s "
        "moment attempt, a polynomial problem's), applied last: over the options each NLP sets for its "
        "structure and over ``ipopt_chance``.  The names are checked against IPOPT's.", _ipopt, merge=True)
    ipopt_chance: Mapping[str, Any] = option(
        TIGHT_IPOPT, "dict", "IPOPT options added where an NLP has chance constraints, so that its optimum "
        "meets the a-posteriori check.", _ipopt, merge=True)
    casadi: Mapping[str, Any] = option(
        {}, "dict", "Options of CasADi's ``nlpsol`` (e.g. ``{\"expand\": True}``), over stochtp's "
        "(``print_time=False``, the derivatives it writes out); ``\"ipopt\"`` is refused: IPOPT's options are "
        "the field ``ipopt``.", _casadi, merge=True)
    clarabel: Mapping[str, Any] = option(
        DEFAULT_CLARABEL, "dict", "Clarabel settings of the conic path (``method=\"conic\"``, ``auto`` with "
        "chance constraints, the OCPs of ``st.mpc``), over Clarabel's own defaults.", _clarabel(DEFAULT_CLARABEL),
        merge=True)
    conic_retries: tuple[Mapping[str, Any], ...] = option(
        _CONIC_RETRIES, "sequence of dicts", "The conic path's ladder: after a run that stops short of its "
        "tolerances (``AlmostSolved``, ``InsufficientProgress``, ``NumericalError``, ``MaxIterations``) or "
        "whose answer fails the check, it runs again with each of these dicts applied over ``clarabel``, in "
        "order (near the apex of a cone the primal residual can stall above the tolerance while the gap keeps "
        "falling); ``()`` runs the conic path once.", _retries)
    ipm: IPMOptions = section(IPMOptions, "Options of ``method=\"ipm\"``.")
    structured: StructuredOptions = section(StructuredOptions, "Options of ``method=\"structured\"``.")
    auto: AutoOptions = section(AutoOptions, "``method=\"auto\"``'s thresholds and time models.")
    check: CheckOptions = section(CheckOptions, "Tolerances of the a-posteriori check and of the data checks.")
    scaling: ScalingOptions = section(ScalingOptions, "The bands of the numerical scaling.")
    stationary: StationaryOptions = section(StationaryOptions, "Options of ``st.stationary``.")
    mpc: MPCOptions = section(MPCOptions, "Options of ``st.mpc``.")
    dissipativity: DissipativityOptions = section(DissipativityOptions, "Options of ``st.dissipativity``.")

    def __init__(self, **fields: Any):  # its signature: the fields, keyword-only (set below the class)
        _check_names(fields, "Settings")
        self._set({name: _default(name) for name in _NAMES}, fields)

    def _set(self, base: dict, changes: Mapping) -> None:
        for f in dataclasses.fields(Settings):
            name, value = f.name, base[f.name]
            where = f"Settings.{name}"
            if "section" in f.metadata:
                value = value if name not in changes else value.merged(changes[name])
            else:
                if name in changes:
                    value = _merge(value, changes[name], where) if f.metadata["merge"] else changes[name]
                value = f.metadata["check"](value, where)
            object.__setattr__(self, name, value)

    @classmethod
    def _make(cls, values: dict) -> Settings:
        """A settings object of exactly these field values (plain data, as :meth:`as_dict` gives; no merge
        over the defaults)."""
        out = object.__new__(cls)
        base = {name: _default(name) for name in _NAMES}
        for name, value in values.items():
            section_cls = SECTIONS.get(name)
            base[name] = section_cls(**value) if section_cls is not None and isinstance(value, Mapping) else value
        out._set(base, {})
        return out

    def replace(self, **changes: Any) -> Settings:
        """Return a copy with some fields changed.

        A section or a dictionary field is merged over its current value (``None`` removes a key of a
        dictionary); any other field is replaced.

        Parameters
        ----------
        **changes
            New values of fields, by name, as :class:`Settings` takes them.

        Returns
        -------
        Settings
            The copy; the fields not named are this object's.

        Examples
        --------
        >>> import stochtp as st
        >>> s = st.Settings(clarabel={"verbose": True}).replace(clarabel={"max_iter": 50}, check={"gain_tol": 1e-5})
        >>> s.clarabel["verbose"], s.clarabel["max_iter"], s.check.gain_tol
        (True, 50, 1e-05)
        """
        _check_names(changes, "Settings.replace")
        out = object.__new__(Settings)
        out._set({name: getattr(self, name) for name in _NAMES}, changes)
        return out

    def as_dict(self) -> dict:
        """The fields as plain data (nested dicts and lists), the sections as dicts of their options."""
        return {name: _plain(getattr(self, name)) for name in _NAMES}

    def changed(self) -> dict:
        """The fields that differ from their defaults, as plain data: of a section, the options that differ."""
        out = {}
        for name in _NAMES:
            value = getattr(self, name)
            if name in SECTIONS:
                if value.changed():
                    out[name] = value.changed()
            elif _freeze(value) != _freeze(_default(name)):
                out[name] = _plain(value)
        return out

    def key(self, *names: str) -> tuple:
        """Return a hashable key of some fields, for caches.

        Parameters
        ----------
        *names : str
            The fields the key is made of (all of them where none is named).

        Returns
        -------
        tuple
            ``(name, frozen value)`` pairs, equal for settings whose named fields are equal.
        """
        return tuple((name, _freeze(getattr(self, name))) for name in (names or _NAMES))

    def __eq__(self, other) -> bool:
        return isinstance(other, Settings) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        def shown(name, value):
            if name in SECTIONS:
                return "{" + ", ".join(f"{k!r}: {_show(getattr(value, k))}" for k in value.changed()) + "}"
            return _show(value)
        return "Settings(" + ", ".join(f"{k}={shown(k, getattr(self, k))}" for k in self.changed()) + ")"

    def __reduce__(self):
        return (Settings._make, (self.as_dict(),))


_NAMES = tuple(f.name for f in dataclasses.fields(Settings))
# what ``Settings(...)`` takes, for help() and the documentation: every field, keyword-only, its default
Settings.__init__.__signature__ = inspect.Signature(
    [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    + [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=None if "section" in f.metadata
                         else f.metadata["default"], annotation=f.type) for f in dataclasses.fields(Settings)])


def _default(name: str):
    meta = Settings.__dataclass_fields__[name].metadata
    if "section" in meta:
        return meta["section"]()
    return meta["default"]


def _check_names(fields: Mapping, where: str) -> None:
    for key in fields:
        if key not in _NAMES:
            raise ProblemError(f"{where}: unknown field {key!r}{_hint(key, _NAMES)} (the fields are "
                               f"{', '.join(_NAMES)})")


#: The defaults: ``Settings()``.
DEFAULT_SETTINGS = Settings()


def resolve_settings(settings: Settings | Mapping[str, Any] | None) -> Settings:
    """The settings of a call: ``settings`` itself, ``Settings(**settings)`` of a dict of its fields, or the
    defaults for ``None``.

    Raises :class:`~stochtp.ProblemError` naming ``settings`` for any other type.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.settings import resolve_settings
    >>> resolve_settings({"ipm": {"max_iter": 50}}).ipm.max_iter
    50
    >>> resolve_settings(None) == st.Settings()
    True
    """
    if settings is None:
        return DEFAULT_SETTINGS
    if isinstance(settings, Settings):
        return settings
    if isinstance(settings, Mapping):
        return Settings(**settings)
    raise ProblemError(f"settings: expected a st.Settings (or a dict of its fields), got "
                       f"{type(settings).__name__}")
