"""``method="structured"``: the chain of interior-point runs, the apex rung and the polish, and the
feedback law with its certificate.

The chain (:func:`solve_structured`): a first run whose Newton steps use coarse Jacobians while far from
feasible; where it fails, the same run with every Jacobian at the method's truncation; then, if asked,
again with backtracking.  Each run after the first starts where the last one came closest to feasible.
Where a run fails, the policy of its best weights with the mean of its QP (:func:`_polished`) is
accepted if its certificate closes the gap.  Where every run fails, the apex rung (:func:`_apex_rung`)
holds the inputs whose weights ran away at the apex of their cones; then a fresh start whose weights do
not depend on the units of the outputs.

The answer is a :class:`~stochtp.transcribe.feedback.FeedbackLaw`, with the dual bound of
:func:`~stochtp.transcribe.structured.dual_bound`; no coefficient array of the PCE is formed.  The
solve runs BLAS on one thread.
"""

from __future__ import annotations

import time

import numpy as np

from ..._threads import one_blas_thread
from ...lifting import Lifting, lift
from ...problem import StochasticLQ
from ...settings import Settings, resolve_settings
from ..base import RawSolution
from ..feedback import FeedbackLaw
from .data import StructuredProblem, dual_bound
from .ipm import Failure, Iterate, interior_point
from .options import StructuredTuning

__all__ = ["solve_structured"]


def solve_structured(problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                     x0_mean: np.ndarray | None = None, settings: Settings | None = None) -> RawSolution:
    """Solve the chance-constrained problem by the structured interior-point method.

    Parameters
    ----------
    problem : StochasticLQ
        A problem with chance constraints.
    N : int
        The horizon.
    lifting : Lifting, optional
        The joint basis (default: ``lift(problem, N)``).
    x0_mean : (n,) array, optional
        Replaces the mean of ``X(0)``.
    settings : Settings, optional
        Whose ``structured`` options the method runs on (default ``Settings()``).

    Returns
    -------
    RawSolution
        A :class:`~stochtp.transcribe.base.RawSolution` in feedback form (``X``, ``U`` are ``None``)
        with status ``"Solved"``, its ``dual_bound`` set (:func:`dual_bound`); or, where the
        iteration does not converge, status ``"MaxIterations"``, ``"InsufficientProgress"``,
        ``"NumericalError"``, ``"TimeLimit"`` (after ``settings.structured.max_seconds``) or
        ``"TooLarge"`` (more outputs than ``settings.structured.max_outputs``) and no feedback law.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.transcribe.structured import solve_structured
    >>> p = st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    >>> raw = solve_structured(p, 40)
    >>> raw.status, raw.X is None
    ('Solved', True)
    """
    t0 = time.perf_counter()
    with one_blas_thread():
        try:
            return _solve_structured(problem, N, lifting, x0_mean=x0_mean, settings=settings)
        except np.linalg.LinAlgError:
            # a Riccati pass of the weights whose R + B'PB is singular (the weights of an infeasible
            # problem's outputs run away): the iteration's numerical failure, which auto moves on from
            return RawSolution(X=None, U=None, status="NumericalError", iterations=0,
                               solve_s=time.perf_counter() - t0, build_s=0.0)



def _solve_structured(problem: StochasticLQ, N: int, lifting: Lifting | None, *, x0_mean, settings) -> RawSolution:
    settings = resolve_settings(settings)
    options = StructuredTuning.from_settings(settings)
    t0 = time.perf_counter()
    lf = lifting if lifting is not None else lift(problem, N)
    outputs = sum(len(r.steps(N)) for r in problem.chance_rows)
    if outputs > options.max_outputs:
        return RawSolution(X=None, U=None, status="TooLarge", iterations=0, solve_s=0.0,
                           build_s=time.perf_counter() - t0)
    data = StructuredProblem(problem, N, lf, x0_mean=x0_mean, options=options)
    build = time.perf_counter() - t0
    record: list = []
    t1 = time.perf_counter()
    deadline = t0 + options.max_seconds
    # the rungs (coarse start?, options): full Newton steps first (fast where they work), the first run
    # with coarse Jacobians while far from feasible; where it fails, the same run with every Jacobian at
    # options.forgotten; then, if asked, again with backtracking
    ladder = [(True, options), (False, options)]
    if options.retry_line_search and not options.line_search:
        ladder.append((False, options.replace(line_search=True)))
    restart = None
    for coarse_start, run_options in ladder:
        try:
            solved, iterations = interior_point(data, run_options, record, deadline=deadline,
                                                coarse_start=coarse_start, start=restart)
            break
        except Failure as exc:
            failure = exc
            if exc.status == "TimeLimit":
                return RawSolution(X=None, U=None, status=exc.status, iterations=len(record),
                                   solve_s=time.perf_counter() - t1, build_s=build)
            # the next rung starts where this one came closest (the run after the coarse one afresh)
            restart = None if coarse_start else exc.closest
            polished = None if exc.best is None else _polished(data, exc.best, settings)
            if polished is not None:
                law, bound, cost = polished
                if (cost - bound) / max(1.0, abs(cost)) <= options.gap_tol:
                    return RawSolution(X=None, U=None, status="Solved", iterations=len(record),
                                       solve_s=time.perf_counter() - t1, build_s=build, feedback=law,
                                       dual_bound=bound)
    else:
        failed = RawSolution(X=None, U=None, status=failure.status, iterations=len(record),
                             solve_s=time.perf_counter() - t1, build_s=build)
        try:
            solved = _apex_rung(data, options, record, failure.apex, deadline)
            if solved is None:  # a fresh start whose weights do not depend on the units of the outputs
                solved, _ = interior_point(data, options, record, deadline=deadline, free_curvature=True)
        except Failure as exc:
            if exc.status == "TimeLimit":
                failed.status = exc.status
            solved = None
        if solved is None:
            failed.iterations = len(record)
            return failed
        iterations = len(record)
    mu, nu = solved.mu, solved.nu
    shat = np.bincount(data.side_out, weights=data.side_sign * mu, minlength=data.p)
    x_mean, u_mean = data.mean_trajectory(shat)
    _, K, *_ = data.fluctuations(nu)
    law = FeedbackLaw(K=K, x_mean=x_mean, u_mean=u_mean)
    bound = dual_bound(data, mu, nu)
    return RawSolution(X=None, U=None, status="Solved", iterations=iterations, solve_s=time.perf_counter() - t1,
                       build_s=build, feedback=law, dual_bound=bound)


def _apex_rung(data: StructuredProblem, options: StructuredTuning, record: list, forced: np.ndarray | None,
               deadline: float) -> Iterate | None:
    """The inputs ``forced`` (whose weights ran away) held at the apex of their cones and the rest
    solved again, releasing every held output whose dual pair shows a nonzero optimal spread; the
    certificate decides whether the guess was right.  The solved iterate, or ``None`` where it fails;
    raises the :class:`~stochtp.transcribe.structured.ipm.Failure` of a time limit."""
    if forced is None or not forced.any():
        return None
    for _ in range(options.apex_rounds):
        try:
            solved, _ = interior_point(data, options.replace(line_search=True), record, deadline=deadline,
                                       forced=forced)
        except Failure as exc:
            if exc.status == "TimeLimit":
                raise
            return None
        # an output at the apex needs a dual pair with ‖ξ‖ = 2ν·std ≤ λΣμ; where that fails its
        # optimal spread is not zero: release it and solve again
        mu, nu = solved.mu, solved.nu
        v = data.fluctuations(nu)[0]
        need = 2.0 * nu * np.sqrt(np.maximum(v, 0.0))
        have = np.bincount(data.side_out, weights=data.side_lam * mu, minlength=data.p)
        release = forced & (need > (1.0 + options.release_tol) * have)
        if not release.any():
            return solved
        forced = forced & ~release
    return None


def _polished(data: StructuredProblem, best: Iterate, settings: Settings):
    """The policy of the weights ``best.nu`` with the mean of its QP (:meth:`StructuredProblem.polish_mean`):
    ``(law, dual bound, cost)``, or ``None``."""
    nu = best.nu
    v, K, *_, value = data.fluctuations(nu)
    out = data.polish_mean(np.sqrt(np.maximum(v, 0.0)), settings)
    if out is None:
        return None
    x, u, mu_qp = out
    law = FeedbackLaw(K=K, x_mean=x, u_mean=u)
    # the weights that the QP's multipliers ask for (t-stationarity λ Σμ = 2νσ), for the dual pair
    sigma = np.sqrt(np.maximum(v, 0.0))
    need = np.bincount(data.side_out, weights=data.side_lam * mu_qp, minlength=data.p)
    nu_dual = np.where(sigma > 0, need / (2 * np.maximum(sigma, 1e-300)), nu)
    bound = max(dual_bound(data, mu_qp, nu_dual), dual_bound(data, mu_qp, nu))
    return law, bound, data.mean_cost(x, u) + value - float(nu @ v)
