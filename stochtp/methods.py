"""The solution methods of :func:`stochtp.solve`: one :class:`Method` object each, in :data:`METHODS`.

A method is what :func:`stochtp.solve` needs to know of a transcription: its name, the solver it runs
(whose options are a field of :class:`~stochtp.Settings`), whether it is convex (its certified infeasibility ends a chain),
whether it answers in feedback form (a :class:`~stochtp.transcribe.feedback.FeedbackLaw`, its coefficient
arrays built only when asked for, so no memory check), whether it takes a warm start, how to run it
(``problem, N, lifting`` → a :class:`~stochtp.transcribe.base.RawSolution`) and how to classify the raw
status it returns: a solution (checked a posteriori next) or a typed error (:class:`~stochtp.InfeasibleError`
with a certificate, :class:`~stochtp.UnboundedError`, :class:`~stochtp.SolveError`), which the chain records
as the :class:`~stochtp.Attempt` outcomes of :data:`stochtp.records.OUTCOMES`.

Adding a method is writing its transcription under ``stochtp/transcribe/`` and registering it here
(:func:`register`); ``docs/architecture.md`` shows how.

The NLP and conic transcriptions are cached per problem object (weakly) and keyed by horizon and the
settings they were built with (:func:`compiled`, :func:`compiled_conic`), so that re-solves (sweeps with
warm starts, closed-loop MPC) never rebuild.
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError, classify_status
from .lifting import Lifting
from .problem import StochasticLQ
from .settings import Settings, resolve_settings
from .transcribe.base import RawSolution
from .transcribe.conic import ConicTranscription
from .transcribe.moment import MomentTranscription
from .transcribe.pce import PCETranscription
from .transcribe.riccati import cost_magnitude, solve_riccati
from .transcribe.structured import solve_structured

__all__ = ["Method", "METHODS", "register", "compiled", "compiled_conic"]


@dataclass(frozen=True)
class Method:
    """One solution method of :func:`stochtp.solve`.

    Attributes
    ----------
    name : str
        What ``method=`` calls it.
    run : callable
        ``run(problem, N, lifting, *, x0_mean, settings, deadline[, warm])`` → :class:`RawSolution`;
        ``deadline`` is the :func:`time.perf_counter` time its solver stops at (``math.inf``: none).
    solver : str or None
        The solver it runs, the field of :class:`~stochtp.Settings` that holds its options
        (``"clarabel"``, ``"ipopt"``), ``None`` for none.
    convex : bool
        Its answer to a chance-constrained problem, and its infeasibility, are certified by a convex
        solver: an infeasibility it reports ends the chain.
    feedback : bool
        It returns a feedback law: means, covariances and costs in ``O(N)``, the coefficient arrays only
        when asked for (so the memory check of the arrays is not needed before it runs).
    warm_start : bool
        ``run`` takes ``warm=`` (a primal-dual point of an earlier solve).
    classify : callable
        ``classify(method, raw, problem, N)``: returns where ``raw`` is a solution to check, raises the
        typed error of any other status.
    """

    name: str
    run: Callable[..., RawSolution]
    solver: str | None
    classify: Callable[[Method, RawSolution, StochasticLQ, int], None]
    convex: bool = False
    feedback: bool = False
    warm_start: bool = False

    def outcome(self, raw: RawSolution, problem: StochasticLQ, N: int) -> None:
        """Classify ``raw``: return if it is a solution (the closed form's status ``"closed_form"``
        included), raise its typed error otherwise."""
        if raw.status != "closed_form":
            self.classify(self, raw, problem, N)

    def replace(self, **changes) -> Method:
        """This method with ``changes`` to its fields (e.g. another ``run``)."""
        return dataclasses.replace(self, **changes)


#: The methods by name; :func:`register` adds one.
METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add ``method`` to :data:`METHODS` (under ``method.name``, replacing one of that name)."""
    if not isinstance(method, Method):
        raise ProblemError(f"method: expected a stochtp.methods.Method, got {type(method).__name__}")
    METHODS[method.name] = method
    return method


# -- the cached transcriptions ------------------------------------------------------------------------
_COMPILED: weakref.WeakKeyDictionary[StochasticLQ, dict] = weakref.WeakKeyDictionary()

#: The fields of the settings an NLP transcription is built from (its cache key).
NLP_FIELDS = ("ipopt", "ipopt_chance", "casadi")

#: The NLP transcriptions that ``compiled`` caches, by method name.
TRANSCRIPTIONS = {"pce": PCETranscription, "moment": MomentTranscription}


def compiled(problem: StochasticLQ, N: int, lifting: Lifting | None = None, kind: str = "pce",
             settings: Settings | None = None) -> tuple[PCETranscription | MomentTranscription, bool]:
    """The (cached) transcription ``kind`` ("pce" full PCE, "moment" reduced) of ``problem``
    over horizon ``N``, and whether it was built by this call.  Its IPOPT and CasADi options are
    those of ``settings``."""
    if kind not in TRANSCRIPTIONS:
        raise ProblemError(f"kind: expected one of {sorted(TRANSCRIPTIONS)}, got {kind!r}")
    settings = resolve_settings(settings)
    per_problem = _COMPILED.setdefault(problem, {})
    key = (kind, N, settings.key(*NLP_FIELDS))
    built = key not in per_problem
    if built:
        per_problem[key] = TRANSCRIPTIONS[kind](problem, N, lifting=lifting, settings=settings)
    return per_problem[key], built


def compiled_conic(problem: StochasticLQ, N: int, lifting: Lifting | None = None, soft: float | None = None,
                   settings: Settings | None = None) -> tuple[ConicTranscription, bool]:
    """The (cached) conic transcription of ``problem`` over ``N``, and whether this call built it.
    Its Clarabel settings are ``settings.clarabel``."""
    settings = resolve_settings(settings)
    per_problem = _COMPILED.setdefault(problem, {})
    key = ("conic", N, settings.key("clarabel"), soft)
    built = key not in per_problem
    if built:
        per_problem[key] = ConicTranscription(problem, N, lifting=lifting, soft=soft, settings=settings)
    return per_problem[key], built


# -- running a method ---------------------------------------------------------------------------------
def _remaining(deadline: float) -> float:
    """Seconds left until ``deadline`` (at least a millisecond: the solver then stops at once)."""
    return max(deadline - time.perf_counter(), 1e-3)


def _until(settings: Settings, deadline: float, section: str) -> Settings:
    """``settings`` with the wall time ``max_seconds`` of its ``section`` (``"structured"``, ``"ipm"``) cut at
    ``deadline``."""
    if not math.isfinite(deadline):
        return settings
    limit = min(float(getattr(settings, section).max_seconds), _remaining(deadline))
    return settings.replace(**{section: {"max_seconds": limit}})


def _solve_nlp(kind: str, problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings,
               warm, deadline: float = math.inf) -> RawSolution:
    """Re-solve the cached NLP (``kind`` "pce" or "moment") of ``problem`` over ``N``, IPOPT stopped at the
    first iteration after ``deadline`` (a :func:`time.perf_counter` time)."""
    nlp, built = compiled(problem, N, lifting=lifting, kind=kind, settings=settings)
    if warm is not None and kind == "pce":
        sizes = {"x": nlp.nz, "lam_x": nlp.nz, "lam_g": len(nlp.lbg)}
        for key, size in sizes.items():
            if np.shape(warm[key]) != (size,):
                raise ProblemError(f"warm_start: expected {key!r} of shape ({size},) for this problem and "
                                   f"horizon N = {N}, got {np.shape(warm[key])}")
    raw = nlp.solve(x0_mean, warm=warm, deadline=deadline)
    if not built:
        raw.build_s = 0.0
    return raw


def _solve_riccati(problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings | None = None,
                   deadline: float = math.inf) -> RawSolution:
    return solve_riccati(problem, N, lifting, x0_mean=x0_mean, coefficients=False)


def _solve_structured(problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings,
                      deadline: float = math.inf) -> RawSolution:
    return solve_structured(problem, N, lifting, x0_mean=x0_mean, settings=_until(settings, deadline, "structured"))


def _solve_ipm(problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings,
               deadline: float = math.inf) -> RawSolution:
    from .transcribe.socp.method import solve_ipm

    return solve_ipm(problem, N, lifting, x0_mean=x0_mean, settings=_until(settings, deadline, "ipm"))


def _solve_conic(problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings,
                 deadline: float = math.inf) -> RawSolution:
    socp, built = compiled_conic(problem, N, lifting=lifting, settings=settings)
    scale = cost_magnitude(problem, N, lifting, x0_mean)
    raw = socp.solve(x0_mean, cost_scale=scale, time_limit=_remaining(deadline) if math.isfinite(deadline) else None)
    if not built:
        raw.build_s = 0.0
    return raw


# -- classifying its outcome --------------------------------------------------------------------------
#: What the structured method's statuses other than ``"Solved"`` mean.
_STRUCTURED_FAILURES = {
    "TooLarge": "declined: more constrained outputs than Settings.structured.max_outputs",
    "MaxIterations": "stopped at its iteration limit", "NumericalError": "met a numerical error",
    "TimeLimit": "stopped at its time limit (Settings.structured.max_seconds, or the call's budget)"}


def _classify_structured(method: Method, raw: RawSolution, problem: StochasticLQ, N: int) -> None:
    if raw.status == "Solved":
        return
    raise SolveError(f"structured solve of horizon N = {N} {_STRUCTURED_FAILURES.get(raw.status, 'failed')} "
                     f"(status {raw.status!r} after {raw.iterations} iterations)", status=raw.status,
                     iterations=raw.iterations, horizon=N)


def _classify_convex(solver: str, accepted: frozenset, method: Method, raw: RawSolution, problem: StochasticLQ,
                     N: int) -> None:
    """A convex solver's outcome: ``accepted`` statuses are solutions, a verified certificate an
    :class:`InfeasibleError`, ``DualInfeasible`` an :class:`UnboundedError`, anything else a failure."""
    if raw.status in accepted:
        return
    cert = raw.certificate
    if cert is not None:
        # the solve ran on the scaled problem: the label of the user's own constraint
        cert = dataclasses.replace(cert, label=problem.chance_rows[cert.constraint].label)
        raise InfeasibleError(
            f"the tightened chance constraints of horizon N = {N} admit no causal policy: {solver} returned "
            f"{raw.status!r} with a verified infeasibility certificate, which weighs most {cert}",
            status=raw.status, iterations=raw.iterations, horizon=N, certificate=cert)
    if raw.status == "DualInfeasible":
        raise UnboundedError(f"the cost of horizon N = {N} is unbounded below: {solver} returned "
                             f"{raw.status!r} (a dual infeasibility certificate)", status=raw.status,
                             iterations=raw.iterations, horizon=N)
    raise SolveError(f"{method.name} solve of horizon N = {N} failed: {solver} returned {raw.status!r} after "
                     f"{raw.iterations} iterations", status=raw.status, iterations=raw.iterations, horizon=N)


def _classify_ipm(method: Method, raw: RawSolution, problem: StochasticLQ, N: int) -> None:
    """The structured conic IPM's outcome: declined where its arrays would not fit, else a convex
    solver's."""
    if raw.status == "TooLarge":
        from .transcribe.socp.method import ipm_bytes

        raise SolveError(f"ipm solve of horizon N = {N} declined: its arrays would take about "
                         f"{ipm_bytes(problem, N) / 1e9:.3g} GB, more than Settings.ipm['max_bytes']",
                         status=raw.status, iterations=0, horizon=N)
    _classify_convex("the structured conic IPM", frozenset({"Solved", "AlmostSolved"}), method, raw, problem, N)


def _classify_nlp(method: Method, raw: RawSolution, problem: StochasticLQ, N: int) -> None:
    """IPOPT's outcome, by :func:`~stochtp.errors.classify_status`."""
    error = classify_status(raw.status)
    if error is not None:
        why = " (stopped at the call's deadline)" if raw.status == "User_Requested_Stop" else ""
        raise error(f"{method.name} solve of horizon N = {N} failed: IPOPT returned {raw.status!r} after "
                    f"{raw.iterations} iterations{why}", status=raw.status, iterations=raw.iterations, horizon=N)


register(Method("conic", _solve_conic, solver="clarabel", convex=True,
                classify=partial(_classify_convex, "Clarabel", frozenset({"Solved"}))))
register(Method("pce", partial(_solve_nlp, "pce"), solver="ipopt", warm_start=True, classify=_classify_nlp))
register(Method("moment", partial(_solve_nlp, "moment"), solver="ipopt", feedback=True, warm_start=True,
                classify=_classify_nlp))
register(Method("riccati", _solve_riccati, solver=None, feedback=True, classify=_classify_nlp))
register(Method("structured", _solve_structured, solver=None, feedback=True, classify=_classify_structured))
register(Method("ipm", _solve_ipm, solver=None, convex=True, classify=_classify_ipm))
