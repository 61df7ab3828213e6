"""``st.stationary``: the closed form where no tightened chance constraint binds, the cone program
and its polish otherwise, then the a-posteriori check of the answer."""

from __future__ import annotations

import time

import numpy as np

from ..errors import ProblemError, SolveError, UnboundedError
from ..lq import clarabel_settings, lyapunov, lyapunov_residual
from ..polynomial import PolynomialOCP
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .closed_form import _violated, check_stationary_data, riccati_pair, steady_state_qp
from .cone_program import _checked_conic, _conic_gain, _lags, _noise_factor, _Undecided
from .periodic import periodic_stationary
from .polish import _polish, _PolishFailed
from .polynomial import PolynomialStationary, stationary_polynomial
from .result import PeriodicStationary, Stationary, StationaryStats, stationary_stage_cost


def _solve_constrained(P: StochasticLQ, KT: np.ndarray, settings, violated: list[str],
                       options: Settings | None = None) -> Stationary:
    """The conic path: the cone program over adaptively many lags, then the exact answer.
    ``settings`` are Clarabel's; ``options`` (a :class:`~stochtp.Settings`) give the lag limits,
    the lag tolerance and the active tolerance of the answer."""
    t0 = time.perf_counter()
    options = resolve_settings(options)
    min_lags, max_lags = options.stationary.lags
    EL = _noise_factor(P)
    Wc = P.E @ P.noise(0).covariance @ P.E.T
    T = _lags(P.A - P.B @ KT, limits=(min_lags, max_lags))
    gap_tol = max(options.stationary.lag_tol, 10.0 * float(settings.tol_gap_rel))
    previous, polished, failure, solves, iterations = None, None, None, 0, 0
    while True:
        try:
            conic = _checked_conic(P, T, KT, EL, settings)
        except _Undecided as exc:
            if T >= max_lags:
                raise SolveError(f"the stationary cone program over {T} lags is infeasible while its relaxation "
                                 f"is not (Clarabel status {exc}): feasibility is undecided", status="undecided",
                                 iterations=iterations) from None
            T = min(2 * T, max_lags)
            continue
        solves += 1
        iterations += conic.iterations
        try:
            polished = _polish(P, conic, Wc)
            ref = max(1.0, abs(conic.cost))
            cost = stationary_stage_cost(P, polished.mean[:P.n], polished.mean[P.n:], polished.covariance,
                                         polished.gain)
            if conic.status == "Solved" and cost > conic.cost + 1e-6 * ref:
                raise _PolishFailed(f"the point of the optimality conditions costs {cost:.12g}, more than the "
                                    f"cone program's policy ({conic.cost:.12g})")
            break
        except _PolishFailed as exc:
            polished, failure = None, str(exc)
        settled = previous is not None and abs(previous - conic.cost) <= gap_tol * max(1.0, abs(conic.cost))
        if settled or T >= max_lags:
            break
        previous, T = conic.cost, min(2 * T, max_lags)
    stats = {"solver_status": conic.status, "iterations": iterations, "solves": solves, "lags": conic.lags,
             "conic_cost": conic.cost, "violated_by_unconstrained": list(violated)}
    if polished is not None:
        xbar, ubar = polished.mean[:P.n], polished.mean[P.n:]
        K, Sigma = polished.gain, polished.covariance
        stats["polish"] = {"converged": True, "newton_iterations": polished.iterations,
                           "residual": polished.residual, "active_set_rounds": polished.rounds}
        labels = {j: P.chance_rows[j].label for j in range(len(P.chance_rows))}
        stats["multipliers"] = {f"{labels[j]} ({side})": float(mu) for (j, side), mu in
                                sorted(polished.multipliers.items())}
        stats["variance_weights"] = {labels[j]: float(v) for j, v in sorted(polished.nu.items())}
        stats["deterministic_outputs"] = [labels[j] for j in polished.apex]
    else:
        if conic.status != "Solved":
            raise SolveError(f"the stationary cone program ended with Clarabel status {conic.status!r} and its "
                             f"multipliers give no exact optimum ({failure})", status=conic.status,
                             iterations=iterations)
        xbar, ubar = conic.mean[:P.n], conic.mean[P.n:]
        K = _conic_gain(P, conic, KT)
        Acl = P.A - P.B @ K
        if not max(abs(np.linalg.eigvals(Acl))) < 1:
            raise SolveError("the gain of the stationary cone program's policy does not stabilise A - BK",
                             status="check_failed", iterations=iterations)
        Sigma = lyapunov(Acl, Wc)
        stats["polish"] = {"converged": False, "reason": failure}
    stats["solve_s"] = time.perf_counter() - t0
    return Stationary(P, xbar, ubar, K, Sigma, method="conic", stats=StationaryStats(**stats),
                      tol=options.stationary.active_tol)


def stationary(problem: StochasticLQ | PolynomialOCP, *, settings: Settings | None = None,
               period: int | None = None, memory: int | None = None,
               degree: int | None = None) -> Stationary | PeriodicStationary | PolynomialStationary:
    """The optimal stationary pair of ``problem``, or its optimal ``period``-periodic orbit.

    Parameters
    ----------
    problem : StochasticLQ or PolynomialOCP
        With i.i.d. noise, or (with ``period``) noise whose law is periodic in ``k``.  A
        :class:`~stochtp.PolynomialOCP` is solved by
        :func:`~stochtp.stationary.polynomial.stationary_polynomial` (its ``memory`` and
        ``degree``; its options are then the IPOPT options of ``settings``).
    settings : Settings or dict, optional
        Its section ``stationary`` holds the Clarabel settings of the constrained case
        (``Settings(stationary={"clarabel": {"verbose": True}})``; by default Clarabel's own, silent),
        the tolerances and the lag limits; the defaults when omitted.
    period : int, optional
        The period ``p`` of the noise ``w(k)``: the answer is then the optimal ``p``-periodic
        orbit, a :class:`PeriodicStationary` (see :func:`periodic_stationary`).  The noise must
        be ``p``-periodic in law: the laws of ``W(k)`` and ``W(k + p)`` are compared for
        ``k = 0..2p-1`` (:func:`check_period`).  ``None`` (the default)
        asks for the stationary pair of i.i.d. noise.
    memory, degree : int, optional
        For a :class:`~stochtp.PolynomialOCP` only: the memory ``K`` and the degree cap of the
        chaos basis (the problem's by default).

    Returns
    -------
    Stationary or PeriodicStationary
        ``method="riccati"`` when the unconstrained pair (steady-state QP and DARE/Lyapunov)
        satisfies the tightened chance constraints, which makes it optimal; ``method="conic"``
        otherwise (the cone program and its exact refinement, see the module docstring).
        With ``period``, a :class:`PeriodicStationary` (``method="riccati"`` always).

    Raises
    ------
    ProblemError
        Non-i.i.d. noise without ``period`` (or noise that is not ``period``-periodic, or a bad
        ``period``), an unstabilisable ``(A, B)``, fluctuation weights that leave a unit-circle
        mode unobserved (no optimal gain exists), or bad ``settings``.
    InfeasibleError
        No stationary pair satisfies the tightened chance constraints: decided by the data (no
        steady state, or a band narrower than the noise of one step) or by Clarabel's
        certificate of primal infeasibility.
    UnboundedError
        The stage cost is unbounded below.
    SolveError
        Clarabel fails otherwise (``status`` is its status), or the answer fails the a-posteriori
        check.

    Examples
    --------
    Example 1: ``X̄ ~ N(0, 1/3)`` under ``K = 1.5``; the chance constraint is inactive.

    >>> import stochtp as st
    >>> s = st.stationary(st.examples.scalar_noise())
    >>> round(float(s.gain[0, 0]), 6), round(s.stage_cost, 6), s.active
    (1.5, 0.75, [])

    With the band ``[-1.6, 1.6]`` the constraint binds: ``3·std = 1.6``, so
    ``Var = 0.25 / (1 - (2 - K)²) = (1.6/3)²`` and ``K = 2 - sqrt(1 - 0.25·(3/1.6)²)``.

    >>> s = st.stationary(st.examples.scalar_noise(-1.6, 1.6))
    >>> s.method, round(float(s.gain[0, 0]), 6), abs(float(s.gain[0, 0]) - (2 - (1 - 0.25 * (3 / 1.6) ** 2) ** 0.5)) < 1e-9
    ('conic', 1.652015, True)

    Noise whose variance alternates between ``0.5²`` and ``1`` (without the chance constraint):
    the orbit has two phases.  With ``A - BK = 0.5``, ``Σ(0) = (1 + 0.25·0.25) / (1 - 0.5⁴)`` and
    ``Σ(1) = 0.25 Σ(0) + 0.25``.

    >>> p = st.examples.scalar_noise().replace(chance=(), w=lambda k: [st.Normal(0.0, 0.5 if k % 2 == 0 else 1.0)])
    >>> o = st.stationary(p, period=2)
    >>> o.period, [round(float(S[0, 0]), 12) for S in o.state_covariance]
    (2, [1.133333333333, 0.533333333333])
    """
    if isinstance(problem, PolynomialOCP):
        if period is not None:
            raise ProblemError(f"period: a PolynomialOCP has i.i.d. noise, no periodic orbit (got {period!r})")
        return stationary_polynomial(problem, memory, degree, settings)
    if memory is not None or degree is not None:
        raise ProblemError("memory/degree: these caps belong to the chaos basis of a PolynomialOCP; a "
                           "StochasticLQ's stationary pair has none")
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    P = problem
    options = resolve_settings(settings)
    settings = clarabel_settings(options.stationary.clarabel, base=None, argname="Settings.stationary['clarabel']")
    if period is not None:
        return periodic_stationary(P, period, settings=options)
    check_stationary_data(P)
    try:
        xbar, ubar = steady_state_qp(P)
    except UnboundedError:
        if not P.chance_rows:
            raise
        xbar = ubar = None  # the chance constraints may bound the mean: the cone program decides
    K, Sigma = riccati_pair(P)
    if xbar is not None:
        violated = _violated(P, xbar, ubar, K, Sigma, tol=options.stationary.check_tol)
        if not violated:
            out = Stationary(P, xbar, ubar, K, Sigma, method="riccati",
                             stats=StationaryStats(solver_status="closed_form"), tol=options.stationary.active_tol)
            out.stats = out.stats.replace(check=_residuals(P, out))
            if not out.stats.check["spectral_radius"] < 1:
                raise SolveError(f"the stationary Riccati gain does not stabilise A - BK (spectral radius "
                                 f"{out.stats.check['spectral_radius']:.6g})", status="not_stable")
            return out
    else:
        violated = ["the steady-state cost is unbounded below without them"]
    out = _solve_constrained(P, K, settings, violated, options)
    res = _residuals(P, out)
    out.stats = out.stats.replace(check=res)
    iters = out.stats.iterations
    if not res["spectral_radius"] < 1:
        raise SolveError(f"the stationary gain does not stabilise A - BK (spectral radius "
                         f"{res['spectral_radius']:.6g})", status="check_failed", iterations=iters)
    bad = [k for k in ("lyapunov_residual", "steady_state_residual", "chance_violation")
           if res[k] > options.stationary.check_tol]
    if bad:
        raise SolveError(f"the stationary pair ({out.stats.solver_status}, polish "
                         f"{'converged' if out.stats.polish['converged'] else 'failed'}) fails the a-posteriori "
                         "check: " + ", ".join(f"{k} = {res[k]:.3g}" for k in bad), status="check_failed",
                         iterations=iters)
    return out


def _residuals(P: StochasticLQ, s: Stationary) -> dict:
    Acl = s.closed_loop
    Wc = P.E @ P.noise(0).covariance @ P.E.T
    scale = 1.0 + float(np.abs(s.state_covariance).max())
    lyap = lyapunov_residual(Acl, s.state_covariance, Wc) / scale
    ss = float(np.abs(s.state_mean - P.A @ s.state_mean - P.B @ s.input_mean
                      - P.E @ P.noise(0).mean).max()) / (1.0 + float(np.abs(s.mean).max()))
    viol = 0.0
    for r in s.constraints.itertuples():
        row = P.chance_rows[r.constraint]
        viol = max(viol, -r.margin / row.scale)
    return {"spectral_radius": float(max(abs(np.linalg.eigvals(Acl)))), "lyapunov_residual": lyap,
            "steady_state_residual": ss, "chance_violation": viol}
