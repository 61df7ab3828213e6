"""``st.solve``: pick a method, run it, check the answer, wrap it in a :class:`Solution`."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from .checks import basis_size, check_data_feasibility, check_memory, check_solve_options, verify, verify_feedback
from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from .lifting import Lifting, lift
from .lq import stage_costs
from .methods import METHODS
from .polynomial import PolynomialOCP
from .problem import StochasticLQ
from .records import Attempt, SolverStats
from .scaling import problem_scaling, run_scaled
from .settings import Settings, resolve_settings
from .solution import Solution
from .transcribe.base import RawSolution
from .transcribe.riccati import solve_riccati
from .transcribe.socp.method import causal_coefficients, ipm_bytes
from .transcribe.structured import memory_steps

__all__ = ["solve", "Attempt", "MIN_BUDGET"]


def check_horizon(N, argname: str = "N") -> int:
    """Validate a horizon: a positive integer."""
    if isinstance(N, (bool, np.bool_)) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ProblemError(f"{argname}: expected a positive integer horizon, got {N!r}")
    return int(N)


#: Solver outcomes after which the chain tries its next step (anything else is final).
RETRY_STATUSES = frozenset({"AlmostSolved", "InsufficientProgress", "NumericalError", "MaxIterations",
                            "check_failed"})


def _resolved_method(problem: StochasticLQ, method: str) -> str:
    """The method a call's first conic or closed-form run uses ("auto" resolved)."""
    return ("riccati" if not problem.chance_rows else "conic") if method == "auto" else method


@functools.lru_cache(maxsize=64)
def _conic_ladder(settings: Settings) -> tuple[Settings, ...]:
    """The settings of the conic path's runs: ``settings``, then each step of its ``conic_retries``
    applied over its ``clarabel``."""
    return (settings, *(settings.replace(clarabel=step) for step in settings.conic_retries))


@dataclass(frozen=True)
class _Step:
    """One step of a call's chain: the method, its settings, its predicted time and its budget, the
    seconds from its own start after which it is stopped (``math.inf``: none but the call's
    ``Settings.time_limit``)."""

    method: str
    settings: Settings
    predicted: float = math.nan
    budget: float = math.inf


#: ``auto``'s smallest budget, in seconds from its own start, of an attempt before the conic path.
MIN_BUDGET = 0.5



def _chain(problem: StochasticLQ, N: int, method: str, settings: Settings) -> tuple[_Step, ...]:
    """The solver runs a call makes, in order.

    ``"auto"`` is the closed form without chance constraints and the convex SOCP with them (its
    certificates decide infeasibility, so no other method runs after it).  The conic path retries
    with the steps of ``settings.conic_retries`` applied over ``settings.clarabel`` (by default
    looser tolerances) when a run stalls short of its
    tolerances or fails the check; with ``conic_retries=()`` it runs once.

    Before the conic path, ``auto`` runs the methods predicted faster than it
    (:func:`structured_seconds`, :func:`ipm_seconds`, :func:`moment_seconds`, :func:`conic_seconds`),
    the one predicted faster first: ``structured`` where the conic path is predicted to take more than
    ``settings.auto.structured_first_above`` seconds (with fewer than ``settings.auto.structured_min_states``
    states, more than ``settings.auto.moment_first_above``), ``moment`` where it is predicted to take more
    than ``settings.auto.moment_first_above``, and ``ipm`` wherever it is predicted faster and its arrays fit
    (:func:`ipm_bytes`, ``settings.ipm.max_bytes``).  ``ipm`` is convex,
    so its answer (a solution or a certified infeasibility) ends the chain.  Each of them is stopped
    once it has run for the predicted time of the cheapest method after it (at least
    :data:`MIN_BUDGET`): an attempt predicted much cheaper than what follows runs until it converges or
    fails by its own tests, and each attempt before the method that answers takes at most about that
    method's predicted time, so that with one failed attempt before it the chain costs at most about
    twice the method that answers, plus :data:`MIN_BUDGET`.
    """
    name = _resolved_method(problem, method)
    if name != "conic":
        return (_Step(name, settings),)
    conic = tuple(_Step("conic", s) for s in _conic_ladder(settings))
    if method != "auto":
        return conic
    predicted = conic_seconds(problem, N, settings)
    fits = ipm_bytes(problem, N) <= settings.ipm.max_bytes
    candidates = [("ipm", ipm_seconds(problem, N, settings))] if fits else []
    # with few states the structured method is slower than the reduced NLP and no faster than the
    # conic path below long horizons (benchmarks/bench_scale.py): there it runs only with the NLP
    policy = settings.auto
    few_states = problem.n < policy.structured_min_states
    if predicted > (policy.moment_first_above if few_states else policy.structured_first_above):
        candidates.append(("structured", structured_seconds(problem, N, settings)))
    if predicted > policy.moment_first_above:
        candidates.append(("moment", moment_seconds(problem, N, settings)))
    first = sorted((c for c in candidates if c[1] < predicted), key=lambda item: item[1])
    later = [t for _, t in first[1:]] + [predicted]
    steps = tuple(_Step(m, settings, t, max(min(later[i:]), MIN_BUDGET)) for i, (m, t) in enumerate(first))
    # where every run of the conic path stops short (a numerical error, its iteration limit), the other
    # convex method: the structured conic IPM, if it has not run already
    rescue = () if any(m == "ipm" for m, _ in first) or not fits else (_Step("ipm", settings),)
    return (*steps, *conic, *rescue)


def structured_seconds(problem: StochasticLQ, N: int, settings: Settings | None = None) -> float:
    """The predicted time of ``method="structured"``: ``a·p·w² + b·N·n³ + c·N`` with ``p`` the
    constrained outputs (rows × steps), ``w = min(p, R·(memory + 1))`` the band of its Newton systems
    (``R`` distinct constrained outputs per step, the closed loop's memory
    :func:`~stochtp.transcribe.structured.memory_steps`), the Riccati passes and the per-step
    overhead; ``(a, b, c)`` is ``settings.auto.structured_time``; plus ``settings.auto.structured_compile_time``
    where its kernels are not compiled yet."""
    a, b, c = resolve_settings(settings).auto.structured_time
    p = sum(len(r.steps(N)) for r in problem.chance_rows)
    outputs = len({(tuple(r.c), tuple(r.d)) for r in problem.chance_rows})
    w = min(float(p), outputs * (memory_steps(problem) + 1.0))
    return float(a * p * w ** 2 + b * N * problem.n ** 3 + c * N) + _compile_seconds("structured", settings)


def _compile_seconds(method: str, settings: Settings | None = None) -> float:
    """``settings.auto``'s compile time of ``method`` (``"ipm"`` or ``"structured"``), in the share of its
    kernels that are neither compiled in this process nor cached on disk (0 once all of them are; a kernel
    the method has not needed yet, such as the band factorisation of a small problem, costs its share)."""
    from . import _kernels

    if method == "ipm":
        from .transcribe.socp import _compiled

        kernels = _compiled.KERNELS
    else:
        kernels = _kernels.KERNELS
    missing = sum(not k.ready() for k in kernels)
    return missing / len(kernels) * getattr(resolve_settings(settings).auto, f"{method}_compile_time")


def ipm_seconds(problem: StochasticLQ, N: int, settings: Settings | None = None) -> float:
    """The predicted time of ``method="ipm"``: ``a·W + b·p² + c`` with ``W = n(n + m)·Σ_k L_k`` the work of
    one pass over its coefficients (``L_k`` the basis functions born by step ``k``), ``p`` the constrained
    outputs (rows × steps: its Schur complement is formed and factored in them) and a constant;
    ``(a, b, c)`` is ``settings.auto.ipm_time``; plus ``settings.auto.ipm_compile_time`` where its
    kernels are not compiled yet."""
    a, b, c = resolve_settings(settings).auto.ipm_time
    work = problem.n * (problem.n + problem.m) * causal_coefficients(problem, N)
    outputs = sum(len(r.steps(N)) for r in problem.chance_rows)
    return float(a * work + b * outputs ** 2 + c) + _compile_seconds("ipm", settings)


def moment_seconds(problem: StochasticLQ, N: int, settings: Settings | None = None) -> float:
    """The predicted time of ``method="moment"``: ``r·N·n⁴ + s·N`` (its Jacobian has about ``n⁴``
    nonzeros per step; ``s`` the per-step cost of the rest) with ``(r, s)`` =
    ``settings.auto.moment_time``."""
    r, s = resolve_settings(settings).auto.moment_time
    return float(r * N * problem.n ** 4 + s * N)


def conic_seconds(problem: StochasticLQ, N: int, settings: Settings | None = None) -> float:
    """The predicted time of the conic path on ``problem`` over ``N``: ``a · rows^p`` with ``(a, p)``
    ``settings.auto.conic_time``."""
    if not problem.chance_rows:
        return 0.0
    L0 = basis_size(problem, 0)
    grow = basis_size(problem, 1) - L0 if problem.iid else (basis_size(problem, N) - L0) / max(N, 1)
    rows = len(problem.chance_rows) * (N + 1) * (L0 + grow * N / 2)
    a, p = resolve_settings(settings).auto.conic_time
    return float(a * rows ** p)


def solve(problem: StochasticLQ, N: int, *, method: str = "auto", settings: Settings | None = None,
          x0_mean=None, warm_start: dict | None = None, check: bool = True, scaling: bool = True) -> Solution:
    """Solve the stochastic LQ problem over horizon ``N``.

    ``settings.time_limit`` (seconds) bounds the whole call: the remaining time is passed down to each
    solver run, and when it runs out the call raises a :class:`SolveError` with status
    ``"time_limit"`` that lists every attempt made.

    Parameters
    ----------
    problem : StochasticLQ or PolynomialOCP
        The problem (a :class:`~stochtp.PolynomialOCP` is solved by its Galerkin transcription, and
        returns a :class:`~stochtp.PolynomialSolution`).
    N : int
        Horizon (positive integer).
    method : {"auto", "conic", "ipm", "pce", "moment", "riccati", "structured"}
        ``"conic"`` is the causal PCE problem as the convex second-order cone program it
        is, solved by Clarabel (the reference, with certificates); ``"pce"`` the same problem
        as an IPOPT NLP; ``"moment"`` the reduced NLP in means, gains and variances;
        ``"structured"`` the same convex problem by an interior-point method on the cone weights
        whose every step is Riccati passes (:mod:`stochtp.transcribe.structured`; each answer
        certified by its duality gap); ``"ipm"`` the convex SOCP itself by a conic interior-point
        method whose Newton steps are Riccati passes (:mod:`stochtp.transcribe.socp`; infeasibility
        certified); ``"riccati"`` the closed form without chance constraints.
        ``"auto"`` is ``"riccati"`` without chance constraints and ``"conic"`` with them, preceded by
        the methods predicted faster than the conic path (:func:`conic_seconds`), the one predicted
        faster first: ``"ipm"`` (:func:`ipm_seconds`, where its arrays fit in
        ``settings.ipm.max_bytes``), ``"structured"`` (:func:`structured_seconds`; with at
        least ``settings.auto.structured_min_states`` states, where the conic path is predicted to take
        more than ``settings.auto.structured_first_above`` seconds) and, at long horizons, where that
        prediction exceeds ``settings.auto.moment_first_above``, ``"moment"`` (:func:`moment_seconds`; with
        fewer states, ``"structured"`` too only there).  Each attempt before the conic path is stopped once the call has taken
        the predicted time of the cheapest method after it (at least :data:`MIN_BUDGET` seconds), so that
        an attempt predicted much cheaper runs until it converges or fails by its own tests, and the
        time spent before the method that answers is about that method's own; an answer is accepted only
        when certified (the duality gap, the gain certificate, the a-posteriori check).
    settings : Settings or dict, optional
        Solver options (``Settings(clarabel={"verbose": True})`` for the conic path,
        ``Settings(ipopt={"print_level": 5})`` for the NLPs), the retry ladder, thresholds and
        tolerances (:class:`~stochtp.Settings`, or a dict of its fields); the defaults when omitted.
    x0_mean : array_like, optional
        Replace the mean of ``X(0)`` (the problem's parameter; used by closed-loop MPC).
    warm_start : dict, optional
        A primal-dual point from an earlier solve of the same NLP (``Solution.stats["warm"]``).
    check : bool
        Verify the solution a posteriori (dynamics, causality, constraints, probabilities).
    scaling : bool
        Solve the problem in scaled variables (powers of two chosen from the data, see
        :mod:`stochtp.scaling`) and map the solution back; a no-op for well-scaled data.

    Returns
    -------
    Solution
        ``sol.stats["attempts"]`` lists every solver run of this call (:class:`Attempt`).

    Raises
    ------
    ProblemError
        Bad arguments, or a horizon whose coefficient arrays would not fit in memory.
    InfeasibleError
        The data violate a tightened chance constraint, or a convex solver's certificate
        proves that no causal policy satisfies them (``exc.certificate`` names the
        constraint and step it weighs most).
    UnboundedError
        The cost is unbounded below (a dual certificate).
    SolveError
        Any other failure, with the solver's status (``"time_limit"`` where ``settings.time_limit`` ran
        out) and ``attempts``.

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 24)
    >>> sol.success, round(float(sol.state_variance[12, 0]), 4)  # the turnpike: Var x → 1/3
    (True, 0.3333)
    """
    t_start = time.perf_counter()
    if isinstance(problem, PolynomialOCP):
        from .transcribe.galerkin import solve_galerkin

        if x0_mean is not None:
            raise ProblemError("x0_mean: not supported for a PolynomialOCP (give x0= to the problem)")
        return solve_galerkin(problem, check_horizon(N), method=method, settings=settings,
                              warm_start=warm_start)
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    N = check_horizon(N)
    if not isinstance(method, str) or (method != "auto" and method not in METHODS):
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    check_solve_options(warm_start, check, scaling)
    settings = resolve_settings(settings)
    if x0_mean is not None:
        x0_mean = np.atleast_1d(np.asarray(x0_mean, dtype=float))
        if x0_mean.shape != (problem.n,) or not np.all(np.isfinite(x0_mean)):
            raise ProblemError(f"x0_mean: expected a finite vector of shape ({problem.n},), got {x0_mean}")
    chain = _chain(problem, N, method, settings)
    if not METHODS[chain[0].method].feedback:
        check_memory(problem, N, settings.memory_fraction)  # these build the O(N·L) coefficient arrays
    lifting = lift(problem, N)
    check_data_feasibility(problem, lifting, x0_mean, settings=settings)
    limit = settings.time_limit
    hard = t_start + limit if limit is not None else math.inf
    run = dict(x0_mean=x0_mean, settings=settings, warm_start=warm_start, check=check, scaling=scaling)
    attempts: list[Attempt] = []
    for step, planned in enumerate(chain):
        name = planned.method
        last = step + 1 == len(chain)
        now = time.perf_counter()
        if now >= hard:
            raise _out_of_time(N, limit, now - t_start, attempts)
        deadline = min(hard, now + planned.budget)
        if step and not METHODS[name].feedback:
            check_memory(problem, N, settings.memory_fraction)
        try:
            sol = _attempt(name, problem, N, lifting, {**run, "settings": planned.settings}, attempts,
                           deadline=deadline, hard=hard)
        except InfeasibleError as exc:
            if METHODS[name].convex or not problem.chance_rows:
                raise
            # a non-convex solver giving up is no proof: the convex problem decides (next in the
            # chain, or run now)
            if not last:
                attempts[-1] = dataclasses.replace(attempts[-1], outcome="infeasible_claim")
                continue
            _certify(problem, N, lifting, run, attempts, exc, hard=hard, t_start=t_start, limit=limit)
            raise AssertionError("unreachable") from exc  # _certify always raises
        except SolveError as exc:
            if attempts[-1].outcome == "time_limit":
                raise _out_of_time(N, limit, time.perf_counter() - t_start, attempts) from exc
            # a convex method's answer ends the chain, its failure does not: stopped short (a retry
            # status) or at auto's budget, the next method runs
            if not last and (exc.status in RETRY_STATUSES or not METHODS[name].convex
                             or attempts[-1].outcome == "budget"):
                continue
            raise
        sol.stats = sol.stats.replace(attempts=tuple(attempts))
        return sol
    raise AssertionError("unreachable")  # the chain's last step has no budget of its own, and raises


def _out_of_time(N: int, limit: float, elapsed: float, attempts: list[Attempt]) -> SolveError:
    """The :class:`SolveError` (status ``"time_limit"``) of a call whose ``Settings.time_limit`` ran out;
    its message and ``attempts`` list every attempt made."""
    made = "; ".join(map(str, attempts)) if attempts else "none"
    error = SolveError(f"solve of horizon N = {N}: the time limit of {limit:g} s (Settings.time_limit) ran out "
                       f"after {elapsed:.3g} s without an answer; attempts: {made}", status="time_limit",
                       iterations=attempts[-1].iterations if attempts else None, horizon=N)
    error.attempts = list(attempts)
    return error


def _attempt(name: str, problem: StochasticLQ, N: int, lifting: Lifting, run: dict,
             attempts: list[Attempt], *, deadline: float = math.inf, hard: float = math.inf) -> Solution:
    """Run one method until ``deadline`` (a :func:`time.perf_counter` time; ``hard`` that of the call's
    ``Settings.time_limit``), record it in ``attempts`` and return its checked solution (or raise).

    A method that runs its solver more than once (the reduced NLP's restarts) adds one attempt per
    run before its last, with outcome ``"restarted"``.  A run that fails at or past the deadline has
    outcome ``"time_limit"`` where the deadline is the call's and ``"budget"`` where it is ``auto``'s
    budget of the attempt."""
    t0 = time.perf_counter()
    budget = deadline - t0 if math.isfinite(deadline) else None
    inner: list[dict] = []

    def restarts() -> str:
        for r in inner[:-1]:
            attempts.append(Attempt(name, r["status"], int(r["iterations"]), float(r["seconds"]), "restarted",
                                    f"{r['form']} from the {r['start']}", budget=budget))
        return f"{inner[-1]['form']} from the {inner[-1]['start']}" if inner else ""

    try:
        sol = _run_method(name, problem, N, lifting, inner=inner, deadline=deadline, **run)
    except SolveError as exc:
        outcome = ("infeasible" if isinstance(exc, InfeasibleError) else
                   "unbounded" if isinstance(exc, UnboundedError) else "failed")
        if outcome == "failed" and time.perf_counter() >= deadline:
            # stopped at its deadline (TimeLimit, MaxTime, User_Requested_Stop, or Clarabel's AlmostSolved
            # for an iterate near its tolerances when the time ran out), or failing past it
            outcome = "time_limit" if deadline >= hard else "budget"
        restarts()
        attempts.append(Attempt(name, exc.status, int(exc.iterations or 0), time.perf_counter() - t0, outcome,
                                str(exc), budget=budget))
        exc.attempts = list(attempts)
        raise
    last = restarts()
    attempts.append(Attempt(name, sol.status, int(sol.stats.get("iterations") or 0), time.perf_counter() - t0,
                            "accepted", last, budget=budget))
    return sol


def _certify(problem: StochasticLQ, N: int, lifting: Lifting, run: dict, attempts: list[Attempt],
             claim: InfeasibleError, *, hard: float = math.inf, t_start: float = 0.0, limit: float | None = None):
    """An NLP reported infeasibility: solve the convex problem, which either certifies it
    (:class:`InfeasibleError` with the certificate) or contradicts it (:class:`SolveError`)."""
    conic_run = {**run, "warm_start": None}
    claim_at = len(attempts) - 1
    attempts[claim_at] = dataclasses.replace(attempts[claim_at], outcome="infeasible_claim")
    if time.perf_counter() >= hard:
        raise _out_of_time(N, limit, time.perf_counter() - t_start, attempts) from claim
    try:
        _attempt("conic", problem, N, lifting, conic_run, attempts, deadline=hard, hard=hard)
    except SolveError as exc:
        if isinstance(exc, InfeasibleError):
            exc.claim = str(claim)
        if attempts[-1].outcome == "time_limit":
            raise _out_of_time(N, limit, time.perf_counter() - t_start, attempts) from exc
        raise
    attempts[claim_at] = dataclasses.replace(attempts[claim_at], outcome="not_certified")
    raise SolveError(f"{attempts[0].method} solve of horizon N = {N} reported {claim.status!r}, but the "
                     "problem is feasible: the convex SOCP (method='conic') solves it; a non-convex solver's "
                     "report of infeasibility is no proof", status=claim.status,
                     iterations=claim.iterations, horizon=N, attempts=list(attempts))


def _run_method(name: str, problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, settings: Settings,
                warm_start, check, scaling, inner: list | None = None, deadline: float = math.inf) -> Solution:
    """Run one method with ``settings`` until ``deadline`` (a :func:`time.perf_counter` time), classify
    its outcome, check the answer a posteriori; the solver runs inside the method are added to ``inner``."""
    method = METHODS[name]
    warm = {"warm": warm_start} if method.warm_start else {}
    try:
        raw = run_scaled(method.run, problem, N, lifting, x0_mean=x0_mean, scaling=scaling, settings=settings,
                         solver=method.solver, deadline=deadline, **warm)
    except (SolveError, ProblemError):
        raise
    except RuntimeError as exc:  # an error inside CasADi/IPOPT: report it as a failed solve
        raise SolveError(f"{name} solve of horizon N = {N} failed inside the solver: {exc}",
                         status="solver_exception", horizon=N) from exc
    if inner is not None and raw.runs:
        inner.extend(raw.runs)
    method.outcome(raw, problem, N)
    law = raw.feedback
    arrays = (law.K, law.x_mean, law.u_mean) if law is not None and raw.X is None else (raw.X, raw.U)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise SolveError(f"{name} solve of horizon N = {N} returned non-finite coefficients",
                         status="non_finite", iterations=raw.iterations, horizon=N)
    if law is not None and raw.X is None:  # the law itself: moments in O(N), arrays on demand
        sol = Solution(problem, N, lifting, status=raw.status, stats={}, feedback=law)
    stats = {"method": name, "solver_status": raw.status, "iterations": raw.iterations, "build_s": raw.build_s,
             "solve_s": raw.solve_s, "warm": raw.warm}
    if scaling:
        stats["scaling"] = problem_scaling(problem, settings, solver=method.solver).as_dict()
    if check:
        if law is not None and raw.X is None:
            stats["check"] = verify_feedback(problem, lifting, law, sol.covariances, x0_mean=x0_mean,
                                             status=raw.status, iterations=raw.iterations, settings=settings)
        else:
            stats["check"] = verify(problem, lifting, raw.X, raw.U, x0_mean=x0_mean, status=raw.status,
                                    iterations=raw.iterations, settings=settings)
        if raw.status == "Solved_To_Acceptable_Level":
            stats["check"]["closed_form_cost"] = _check_against_closed_form(problem, N, lifting, raw, x0_mean,
                                                                            settings)
        if raw.dual_bound is not None:
            cost = sol.cost
            gap = (cost - raw.dual_bound) / max(1.0, abs(cost))
            stats["check"]["duality_gap"] = gap
            if not gap <= settings.structured.gap_tol:
                raise SolveError(
                    f"{name} solve of horizon N = {N}: its answer costs {cost:.10g}, but the dual bound of its "
                    f"multipliers is {raw.dual_bound:.10g} (relative gap {gap:.3g} > "
                    f"{settings.structured.gap_tol:g}): not certified optimal", status="check_failed",
                    iterations=raw.iterations, horizon=N)
        if raw.gain_residual is not None:
            stats["check"]["gain_residual"] = raw.gain_residual
            if not raw.gain_residual <= settings.check.gain_tol:
                raise SolveError(
                    f"{name} solve of horizon N = {N}: IPOPT reported {raw.status!r}, but the gains of this "
                    f"point are not the optimal gains of the full PCE problem at its multipliers (relative "
                    f"residual {raw.gain_residual:.3g} > {settings.check.gain_tol:g}): a stationary point of the reduced, "
                    "non-convex NLP that is not the optimum; method='conic' (or 'auto') solves the convex "
                    "problem", status="check_failed", iterations=raw.iterations, horizon=N)
    if law is not None and raw.X is None:
        # the checked solution itself: its covariances and stage costs are computed once
        sol.stats = SolverStats.from_mapping(stats)
        return sol
    return Solution(problem, N, lifting, raw.X, raw.U, status=raw.status, stats=stats)


def _check_against_closed_form(problem: StochasticLQ, N: int, lifting: Lifting, raw: RawSolution,
                               x0_mean, settings: Settings | None = None) -> float:
    """An IPOPT stop at its *acceptable* level is checked against the exact closed form of the
    problem without its chance constraints: equal costs when there are none, and never below it
    when there are (a constrained optimum cannot beat the unconstrained one), to the relative
    tolerance ``settings.check.closed_form_rtol``.  Returns
    the closed-form cost; raises :class:`SolveError` when the solution contradicts it."""
    free = problem.replace(chance=()) if problem.chance_rows else problem
    ref = solve_riccati(free, N, lifting, x0_mean=x0_mean, coefficients=False)
    if raw.X is None:
        cost = float(raw.feedback.stage_costs(problem, raw.feedback.covariances(problem, lifting)).sum())
    else:
        cost = float(stage_costs(problem, raw.X, raw.U).sum())
    law = ref.feedback
    ref_cost = float(law.stage_costs(free, law.covariances(free, lifting)).sum())
    tol = resolve_settings(settings).check.closed_form_rtol * max(1.0, abs(ref_cost))
    wrong = abs(cost - ref_cost) > tol if not problem.chance_rows else cost < ref_cost - tol
    if wrong:
        raise SolveError(
            f"IPOPT stopped at its acceptable level (horizon N = {N}) with cost {cost:.10g}, which the exact "
            f"closed form without chance constraints contradicts (cost {ref_cost:.10g}): the NLP is too badly "
            f"conditioned for this horizon", status="check_failed", iterations=raw.iterations, horizon=N)
    return ref_cost
