"""``st.solve``: pick a method, run it, check the answer, wrap it in a :class:`Solution`."""

from __future__ import annotations

import weakref
from functools import partial
from typing import Callable

import numpy as np

from .checks import check_data_feasibility, check_solve_options, verify
from .errors import ProblemError, SolveError, classify_status
from .lifting import Lifting, lift
from .problem import StochasticLQ
from .scaling import problem_scaling, run_scaled
from .solution import Solution, stage_costs
from .transcribe.moment import MomentTranscription
from .transcribe.pce import PCETranscription, RawSolution
from .transcribe.riccati import solve_riccati

__all__ = ["solve", "METHODS", "check_horizon", "compiled"]


def check_horizon(N, argname: str = "N") -> int:
    """Validate a horizon: a positive integer."""
    if isinstance(N, (bool, np.bool_)) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ProblemError(f"{argname}: expected a positive integer horizon, got {N!r}")
    return int(N)


# Compiled NLPs, kept per problem object (weakly) and keyed by horizon and options, so that
# re-solves (sweeps with warm starts, closed-loop MPC) never rebuild.
_COMPILED: "weakref.WeakKeyDictionary[StochasticLQ, dict]" = weakref.WeakKeyDictionary()


def _options_key(ipopt_options: dict | None, casadi_options: dict | None) -> tuple:
    def freeze(d):
        return tuple(sorted((k, repr(v)) for k, v in (d or {}).items()))

    return freeze(ipopt_options), freeze(casadi_options)


#: The NLP transcriptions that ``compiled`` caches, by method name.
TRANSCRIPTIONS = {"pce": PCETranscription, "moment": MomentTranscription}


def compiled(problem: StochasticLQ, N: int, ipopt_options: dict | None = None,
             casadi_options: dict | None = None, lifting: Lifting | None = None,
             kind: str = "pce") -> tuple[PCETranscription | MomentTranscription, bool]:
    """The (cached) transcription ``kind`` ("pce" full PCE, "moment" reduced) of ``problem``
    over horizon ``N``, and whether it was built by this call."""
    if kind not in TRANSCRIPTIONS:
        raise ProblemError(f"kind: expected one of {sorted(TRANSCRIPTIONS)}, got {kind!r}")
    per_problem = _COMPILED.setdefault(problem, {})
    key = (N, *_options_key(ipopt_options, casadi_options)) if kind == "pce" else \
        (kind, N, *_options_key(ipopt_options, casadi_options))
    built = key not in per_problem
    if built:
        per_problem[key] = TRANSCRIPTIONS[kind](problem, N, lifting=lifting, ipopt_options=ipopt_options,
                                                casadi_options=casadi_options)
    return per_problem[key], built


def _solve_nlp(kind: str, problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, solver_options,
               casadi_options, warm) -> RawSolution:
    """Re-solve the cached NLP (``kind`` "pce" or "moment") of ``problem`` over ``N``."""
    nlp, built = compiled(problem, N, solver_options, casadi_options, lifting, kind=kind)
    if warm is not None and kind == "pce":
        sizes = {"x": nlp.nz, "lam_x": nlp.nz, "lam_g": len(nlp.lbg)}
        for key, size in sizes.items():
            if np.shape(warm[key]) != (size,):
                raise ProblemError(f"warm_start: expected {key!r} of shape ({size},) for this problem and "
                                   f"horizon N = {N}, got {np.shape(warm[key])}")
    raw = nlp.solve(x0_mean, warm=warm)
    if not built:
        raw.build_s = 0.0
    return raw


def _solve_riccati(problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, solver_options, casadi_options,
                   warm) -> RawSolution:
    return solve_riccati(problem, N, lifting, x0_mean=x0_mean)


#: The solution methods: name -> callable(problem, N, lifting, **kw) -> RawSolution.
METHODS: dict[str, Callable[..., RawSolution]] = {"pce": partial(_solve_nlp, "pce"),
                                                  "moment": partial(_solve_nlp, "moment"),
                                                  "riccati": _solve_riccati}


def _auto_method(problem: StochasticLQ) -> str:
    for name in ("riccati", "moment"):
        if name in METHODS and (name != "riccati" or not problem.chance_rows):
            return name
    return "pce"


def solve(problem: StochasticLQ, N: int, *, method: str = "auto", solver_options: dict | None = None,
          casadi_options: dict | None = None, x0_mean=None, warm_start: dict | None = None,
          check: bool = True, scaling: bool = True) -> Solution:
    """Solve the stochastic LQ problem over horizon ``N``.

    Parameters
    ----------
    problem : StochasticLQ
    N : int
        Horizon (positive integer).
    method : {"auto", "pce", "moment", "riccati"}
        ``"pce"`` is the full causal PCE NLP; ``"auto"`` picks the fastest exact path.
    solver_options : dict, optional
        IPOPT options (e.g. ``{"print_level": 5}`` to see IPOPT's output).
    casadi_options : dict, optional
        CasADi ``nlpsol`` plugin options.
    x0_mean : array_like, optional
        Replace the mean of ``X(0)`` (the NLP's parameter; used by closed-loop MPC).
    warm_start : dict, optional
        A primal-dual point from an earlier solve of the same NLP (``Solution.stats["warm"]``).
    check : bool
        Verify the solution a posteriori (dynamics, causality, constraints).
    scaling : bool
        Solve the problem in scaled variables (powers of two chosen from the data, see
        :mod:`stochtp.scaling`) and map the solution back; a no-op for well-scaled data.

    Returns
    -------
    Solution

    Raises
    ------
    ProblemError
        Bad arguments.
    InfeasibleError
        The data violate a tightened chance constraint, or IPOPT detects infeasibility.
    SolveError
        Any other failure, with IPOPT's status.

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 24)
    >>> sol.success, round(float(sol.state_variance[12, 0]), 4)  # the turnpike: Var x → 1/3
    (True, 0.3333)
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    N = check_horizon(N)
    if not isinstance(method, str):
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    name = _auto_method(problem) if method == "auto" else method
    if name not in METHODS:
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    check_solve_options(solver_options, casadi_options, warm_start, check, scaling)
    if x0_mean is not None:
        x0_mean = np.atleast_1d(np.asarray(x0_mean, dtype=float))
        if x0_mean.shape != (problem.n,) or not np.all(np.isfinite(x0_mean)):
            raise ProblemError(f"x0_mean: expected a finite vector of shape ({problem.n},), got {x0_mean}")
    lifting = lift(problem, N)
    check_data_feasibility(problem, lifting, x0_mean)
    run = dict(x0_mean=x0_mean, solver_options=solver_options, casadi_options=casadi_options,
               warm_start=warm_start, check=check, scaling=scaling)
    try:
        return _polished(name, problem, N, lifting, run)
    except SolveError as exc:
        # "auto" promises an answer whenever the full PCE NLP has one: a faster path that fails
        # hands over to it (a warm start belongs to the failed path's NLP, so none is passed)
        if method != "auto" or name == "pce" or warm_start is not None:
            raise
        sol = _polished("pce", problem, N, lifting, run)
        sol.stats["fallback"] = {"method": name, "status": exc.status, "message": str(exc)}
        return sol


#: Largest relative gain residual (:meth:`MomentTranscription.gain_residual`) accepted from the
#: reduced NLP: measured ≤ 6e-4 at its optima with IPOPT's default tolerance (≤ 7e-8 with tol = 1e-10),
#: 0.63 at a spurious stationary point
GAIN_TOL = 1e-2

#: IPOPT options of the re-solve of a point that misses a chance constraint only at the apex: a
#: tight tolerance and no relaxation of the constraint bounds (IPOPT relaxes them by 1e-8, which in
#: the squared form λ²V ≤ gap² lets λ·std reach 1e-4 where the gap vanishes)
POLISH = {"tol": 1e-10, "bound_relax_factor": 0.0}


def _polished(name: str, problem: StochasticLQ, N: int, lifting: Lifting, run: dict) -> Solution:
    """Run a method; if its answer fails the a-posteriori check on the chance constraints alone
    (the optimum at the apex of a cone, mean on the bound and std forced to zero, where the
    squared form meets λ·std only to the square root of IPOPT's tolerance), solve once more with
    a tight tolerance before giving up."""
    try:
        return _run_method(name, problem, N, lifting, **run)
    except SolveError as exc:
        only_chance = exc.status == "check_failed" and getattr(exc, "failed", ()) == ("chance_violation",)
        options = dict(run["solver_options"] or {})
        if not only_chance or set(POLISH) & set(options) or name == "riccati":
            raise
        options.update(POLISH)
        sol = _run_method(name, problem, N, lifting, **{**run, "solver_options": options})
        sol.stats["polished"] = {**POLISH, "first": str(exc)}
        return sol


def _run_method(name: str, problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, solver_options,
                casadi_options, warm_start, check, scaling) -> Solution:
    """Run one method, classify its outcome, check the answer a posteriori."""
    try:
        raw = run_scaled(METHODS[name], problem, N, lifting, x0_mean=x0_mean, scaling=scaling,
                         solver_options=solver_options, casadi_options=casadi_options, warm=warm_start)
    except (SolveError, ProblemError):
        raise
    except RuntimeError as exc:  # an error inside CasADi/IPOPT: report it as a failed solve
        raise SolveError(f"{name} solve of horizon N = {N} failed inside the solver: {exc}",
                         status="solver_exception", horizon=N) from exc
    error = classify_status(raw.status) if raw.status != "closed_form" else None
    if error is not None:
        raise error(f"{name} solve of horizon N = {N} failed: IPOPT returned {raw.status!r} after "
                    f"{raw.iterations} iterations", status=raw.status, iterations=raw.iterations, horizon=N)
    if not (np.all(np.isfinite(raw.X)) and np.all(np.isfinite(raw.U))):
        raise SolveError(f"{name} solve of horizon N = {N} returned non-finite coefficients",
                         status="non_finite", iterations=raw.iterations, horizon=N)
    stats = {"method": name, "iterations": raw.iterations, "build_s": raw.build_s, "solve_s": raw.solve_s,
             "warm": raw.warm}
    if scaling:
        stats["scaling"] = problem_scaling(problem).as_dict()
    if check:
        stats["check"] = verify(problem, lifting, raw.X, raw.U, x0_mean=x0_mean, status=raw.status,
                                iterations=raw.iterations)
        if raw.status == "Solved_To_Acceptable_Level":
            stats["check"]["closed_form_cost"] = _check_against_closed_form(problem, N, lifting, raw, x0_mean)
        if raw.gain_residual is not None:
            stats["check"]["gain_residual"] = raw.gain_residual
            if not raw.gain_residual <= GAIN_TOL:
                raise SolveError(
                    f"{name} solve of horizon N = {N}: IPOPT reported {raw.status!r}, but the gains of this "
                    f"point are not the optimal gains of the full PCE problem at its multipliers (relative "
                    f"residual {raw.gain_residual:.3g} > {GAIN_TOL:g}): a stationary point of the reduced, "
                    "non-convex NLP that is not the optimum; method='pce' (or 'auto') solves the convex full "
                    "NLP", status="check_failed", iterations=raw.iterations, horizon=N)
    return Solution(problem, N, lifting, raw.X, raw.U, status=raw.status, stats=stats)


def _check_against_closed_form(problem: StochasticLQ, N: int, lifting: Lifting, raw: RawSolution,
                               x0_mean) -> float:
    """An IPOPT stop at its *acceptable* level is checked against the exact closed form of the
    problem without its chance constraints: equal costs when there are none, and never below it
    when there are (a constrained optimum cannot beat the unconstrained one).  Returns the
    closed-form cost; raises :class:`SolveError` when the solution contradicts it."""
    free = problem.replace(chance=()) if problem.chance_rows else problem
    ref = solve_riccati(free, N, lifting, x0_mean=x0_mean)
    cost = float(stage_costs(problem, raw.X, raw.U).sum())
    ref_cost = float(stage_costs(free, ref.X, ref.U).sum())
    tol = 1e-6 * max(1.0, abs(ref_cost))
    wrong = abs(cost - ref_cost) > tol if not problem.chance_rows else cost < ref_cost - tol
    if wrong:
        raise SolveError(
            f"IPOPT stopped at its acceptable level (horizon N = {N}) with cost {cost:.10g}, which the exact "
            f"closed form without chance constraints contradicts (cost {ref_cost:.10g}): the NLP is too badly "
            f"conditioned for this horizon", status="check_failed", iterations=raw.iterations, horizon=N)
    return ref_cost
