"""Periodic orbits: the optimal ``p``-periodic laws of noise whose law is periodic in ``k``, without
binding chance constraints (the periodic mean orbit, the DARE gain and the periodic Lyapunov
equation)."""

from __future__ import annotations

import numpy as np

from ..distributions import VectorChaos
from ..errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from ..lq import closed_loop_covariances, lyapunov, lyapunov_residual
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .closed_form import _violated, check_stationary_data, riccati_gain
from .result import PeriodicStationary, StationaryStats


def _family_name(f) -> str:
    return repr(f.name) + (f" (alpha={f.alpha:g}, beta={f.beta:g})" if f.alpha or f.beta else "")


def _law_difference(a: VectorChaos, b: VectorChaos) -> str | None:
    """What differs between two noise laws (``None`` when their means, covariances, germ
    families and germ coefficients agree to rounding)."""
    scale = 1.0 + max([float(np.abs(a.mean).max(initial=0.0)), float(np.abs(b.mean).max(initial=0.0))]
                      + [float(np.abs(g.coefficients).max(initial=0.0)) for g in a.germs + b.germs])

    def close(x, y):
        return np.shape(x) == np.shape(y) and np.allclose(x, y, rtol=1e-10, atol=1e-12 * scale)

    if not close(a.mean, b.mean):
        return f"means {np.round(a.mean, 12).tolist()} and {np.round(b.mean, 12).tolist()}"
    if not close(a.covariance, b.covariance):
        return f"covariances {np.round(a.covariance, 12).tolist()} and {np.round(b.covariance, 12).tolist()}"
    if len(a.germs) != len(b.germs):
        return f"{len(a.germs)} and {len(b.germs)} germs"
    for i, (g, h) in enumerate(zip(a.germs, b.germs, strict=True)):
        if g.family != h.family:
            return f"germ {i}: families {_family_name(g.family)} and {_family_name(h.family)}"
        if g.component != h.component:
            return f"germ {i}: components {g.component} and {h.component}"
        if not close(g.coefficients, h.coefficients):
            return f"germ {i}: coefficients {np.round(g.coefficients, 12).tolist()} and " \
                   f"{np.round(h.coefficients, 12).tolist()}"
    return None


def check_period(P: StochasticLQ, period) -> int:
    """Check that the noise of ``P`` is ``period``-periodic in law and return the period.

    The laws of ``W(k)`` and ``W(k + period)`` are compared for ``k = 0..2·period-1``: their
    means, covariances, germ families and germ coefficients (i.i.d. noise is periodic with any
    period).

    Raises
    ------
    ProblemError
        ``period`` is not a positive integer, or the noise is not ``period``-periodic (the
        message names ``period``, the first step that differs and what differs).

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.stationary import check_period
    >>> check_period(st.examples.cstr_periodic(), 2)
    2
    >>> check_period(st.examples.cstr_periodic(), 3)
    Traceback (most recent call last):
    ...
    stochtp.errors.ProblemError: period: the noise is not 3-periodic: the laws of W(0) and W(3) differ (covariances [[0.003333333333, 0.0], [0.0, 0.003333333333]] and [[0.013333333333, 0.0], [0.0, 0.013333333333]])
    """
    if isinstance(period, (bool, np.bool_)) or not isinstance(period, (int, np.integer)) or period < 1:
        raise ProblemError(f"period: expected a positive integer (the period of the noise w(k)), got {period!r}")
    p = int(period)
    if P.iid:
        return p
    for k in range(2 * p):
        diff = _law_difference(P.noise(k), P.noise(k + p))
        if diff is not None:
            raise ProblemError(f"period: the noise is not {p}-periodic: the laws of W({k}) and W({k + p}) differ "
                               f"({diff})")
    return p


def periodic_mean_orbit(P: StochasticLQ, period: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``period``-periodic solution of the deterministic problem with the mean noise.

    Minimises ``Σ_j x̄(j)'Q x̄(j) + ū(j)'R ū(j) + 2 x̄(j)'S ū(j) + q'x̄(j) + r'ū(j)`` over one
    period subject to ``x̄((j+1) mod p) = A x̄(j) + B ū(j) + E E[W(j)]`` for ``j = 0..p-1``,
    through its KKT system (for ``p = 1`` the steady-state QP of :func:`steady_state_qp`).

    Returns
    -------
    xbar, ubar : ndarray
        Shapes ``(p, n)`` and ``(p, m)``.

    Raises
    ------
    InfeasibleError
        No periodic orbit exists for the mean noise.
    UnboundedError
        The average cost is unbounded below on the periodic orbits.
    """
    n, m, p = P.n, P.m, int(period)
    nz = n + m
    Hs = 2 * np.block([[P.Q, P.S], [P.S.T, P.R]])
    H = np.kron(np.eye(p), Hs)
    g = np.tile(np.concatenate([P.q, P.r]), p)
    G = np.zeros((p * n, p * nz))
    h = np.empty(p * n)
    for j in range(p):
        r = slice(j * n, (j + 1) * n)
        nxt = (j + 1) % p
        G[r, nxt * nz:nxt * nz + n] += np.eye(n)
        G[r, j * nz:j * nz + n] -= P.A
        G[r, j * nz + n:(j + 1) * nz] -= P.B
        h[r] = P.E @ P.noise(j).mean
    KKT = np.block([[H, G.T], [G, np.zeros((p * n, p * n))]])
    rhs = np.concatenate([-g, h])
    sol, *_ = np.linalg.lstsq(KKT, rhs, rcond=None)
    scale = 1.0 + float(np.abs(rhs).max())
    z = sol[:p * nz]
    if np.abs(G @ z - h).max() > 1e-9 * scale:
        raise InfeasibleError(f"periodic problem infeasible: no {p}-periodic orbit x̄(k+1) = A x̄(k) + B ū(k) + "
                              f"E w̄(k) exists for the mean noise", status="infeasible_steady_state")
    if np.abs(KKT @ sol - rhs).max() > 1e-9 * scale * (1 + np.abs(sol).max()):
        raise UnboundedError(f"periodic problem unbounded: the average cost decreases without bound along the "
                             f"{p}-periodic orbits (a linear cost on a direction that the quadratic cost does "
                             "not see)", status="unbounded_steady_state")
    Z = z.reshape(p, nz)
    return Z[:, :n].copy(), Z[:, n:].copy()


def periodic_lyapunov(Acl: np.ndarray, Wcs) -> np.ndarray:
    """The periodic solution of ``Σ(j+1) = Acl Σ(j) Acl' + Wc(j)``, ``Σ(p) = Σ(0)``.

    ``Σ(0)`` solves the Lyapunov equation of the monodromy matrix ``Φ = Acl^p``,
    ``Σ(0) = Φ Σ(0) Φ' + Σ_j Acl^(p-1-j) Wc(j) Acl'^(p-1-j)``
    (:func:`scipy.linalg.solve_discrete_lyapunov`), the other phases follow by propagation.

    Parameters
    ----------
    Acl : (n, n) ndarray
        A stable closed-loop matrix.
    Wcs : sequence of (n, n) ndarray
        ``Wc(0..p-1)``, the covariance entering at each phase (``E Cov(W(j)) E'``).

    Returns
    -------
    ndarray
        ``Σ(0..p-1)``, shape ``(p, n, n)``.

    Examples
    --------
    >>> import numpy as np
    >>> from stochtp.stationary.periodic import periodic_lyapunov
    >>> S = periodic_lyapunov(np.array([[0.5]]), [np.array([[0.25]]), np.array([[1.0]])])
    >>> np.round(S[:, 0, 0], 12).tolist()
    [1.133333333333, 0.533333333333]
    """
    Wcs = [np.asarray(W, dtype=float) for W in Wcs]
    p = len(Wcs)
    steps = np.broadcast_to(Acl, (p, *Acl.shape))
    forced = closed_loop_covariances(steps, np.stack([np.zeros_like(Acl, dtype=float), *Wcs]))[-1]  # Σ(p), Σ(0) = 0
    S0 = lyapunov(np.linalg.matrix_power(Acl, p), forced)
    return closed_loop_covariances(steps[:-1], np.stack([S0, *Wcs[:-1]]))


def _periodic_residuals(P: StochasticLQ, o: PeriodicStationary) -> dict:
    Acl, p = o.closed_loop, o.period
    S, xb, ub = o.state_covariance, o.state_mean, o.input_mean
    scale = 1.0 + float(np.abs(S).max())
    mscale = 1.0 + float(np.abs(o.mean).max())
    lyap = ss = viol = 0.0
    for j in range(p):
        nxt = (j + 1) % p
        Wc = P.E @ P.noise(j).covariance @ P.E.T
        lyap = max(lyap, lyapunov_residual(Acl, S[j], Wc, S[nxt]) / scale)
        ss = max(ss, float(np.abs(xb[nxt] - P.A @ xb[j] - P.B @ ub[j] - P.E @ P.noise(j).mean).max()) / mscale)
    for r in o.constraints.itertuples():
        viol = max(viol, -r.margin / P.chance_rows[r.constraint].scale)
    return {"spectral_radius": float(max(abs(np.linalg.eigvals(Acl)))),
            "monodromy_spectral_radius": float(max(abs(np.linalg.eigvals(o.monodromy)))),
            "lyapunov_residual": lyap, "steady_state_residual": ss, "chance_violation": viol}


def _binding_unsupported(reason: str) -> SolveError:
    return SolveError(f"{reason}; periodic orbits with binding chance constraints are not supported yet (their "
                      "optimal gains are periodic too)", status="not_supported")


def periodic_stationary(problem: StochasticLQ, period: int, *, settings: Settings | None = None) -> PeriodicStationary:
    """The optimal ``period``-periodic orbit of a problem with periodic noise.

    The orbit minimises the average stage cost over one period among the ``period``-periodic
    laws of ``(X, U)`` with ``X(k+1) = A X(k) + B U(k) + E W(k)``.  Without binding chance
    constraints the mean and the fluctuations separate:

    * the mean orbit is the periodic solution of the deterministic problem with the disturbance
      ``E E[W(k)]`` (:func:`periodic_mean_orbit`, a linear KKT system);
    * the fluctuation gain is the DARE gain ``K`` of the fluctuation weights, time-invariant as
      the weights are (the LQR gain does not depend on the noise covariance);
    * the covariances solve the periodic Lyapunov equation
      ``Σ(k+1) = (A-BK) Σ(k) (A-BK)' + E Cov(W(k)) E'`` (:func:`periodic_lyapunov`).

    Periodic orbits with binding chance constraints (where the optimal gains are periodic too)
    are not supported yet: when the unconstrained orbit violates a tightened chance constraint
    at some phase, a :class:`SolveError` with ``status="not_supported"`` is raised.

    Parameters
    ----------
    problem : StochasticLQ
        Noise ``w(k)`` whose law has period ``period`` (checked by :func:`check_period`).
    period : int
        The period ``p ≥ 1``.
    settings : Settings or dict, optional
        Its options ``stationary.active_tol`` and ``stationary.check_tol`` are the tolerances of the
        active sides, of the test for a binding constraint and of the a-posteriori check; the
        defaults when omitted.

    Returns
    -------
    PeriodicStationary
        Phase ``j`` is the law at the steps ``k ≡ j (mod p)``; ``st.turnpike`` measures the
        distance of step ``k`` to the phase ``k mod p``.

    Raises
    ------
    ProblemError
        A bad or wrong ``period`` (noise not ``period``-periodic), an unstabilisable
        ``(A, B)`` or undetectable fluctuation weights.
    InfeasibleError
        No periodic mean orbit exists, or a band is narrower than the noise of one step.
    UnboundedError
        The average cost is unbounded below (without chance constraints).
    SolveError
        ``status="not_supported"``: a tightened chance constraint would bind (or the average cost
        is unbounded below without the chance constraints); otherwise a failed a-posteriori
        check.

    Examples
    --------
    The paper's CSTR with noise alternating between ``U[±0.1]`` and ``U[±0.2]``: the mean
    noise is zero, so the mean orbit is the steady state, while the variances alternate.  Here
    ``K = 0`` and ``xA`` evolves alone (``A₁₁ = 0.76``), so its variance at phase 0 is
    ``(0.2²/3 + 0.76²·0.1²/3) / (1 - 0.76⁴)``.

    >>> import stochtp as st
    >>> o = st.stationary(st.examples.cstr_periodic(), period=2)
    >>> o.moments.query("variable == 'xA'")[["phase", "variance"]].round(6).to_numpy().tolist()
    [[0.0, 0.022898], [1.0, 0.016559]]
    >>> round((0.2 ** 2 / 3 + 0.76 ** 2 * 0.1 ** 2 / 3) / (1 - 0.76 ** 4), 6)
    0.022898
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    P = problem
    options = resolve_settings(settings)
    p = check_period(P, period)
    check_stationary_data(P, period=p)
    try:
        xbar, ubar = periodic_mean_orbit(P, p)
    except UnboundedError:
        if not P.chance_rows:
            raise
        raise _binding_unsupported("the periodic mean orbit's cost is unbounded below without the chance "
                                   "constraints, which then bind") from None
    K = riccati_gain(P)
    Acl = P.A - P.B @ K
    rho = float(max(abs(np.linalg.eigvals(Acl))))
    if not rho < 1:
        raise SolveError(f"the stationary Riccati gain does not stabilise A - BK (spectral radius {rho:.6g})",
                         status="not_stable")
    Sigma = periodic_lyapunov(Acl, [P.E @ P.noise(j).covariance @ P.E.T for j in range(p)])
    out = PeriodicStationary(P, p, xbar, ubar, K, Sigma,
                             stats=StationaryStats(solver_status="closed_form", period=p),
                             tol=options.stationary.active_tol)
    violated = [f"{label} at phase {j}" for j in range(p)
                for label in _violated(P, xbar[j], ubar[j], K, Sigma[j], tol=options.stationary.check_tol)]
    if violated:
        raise _binding_unsupported("the unconstrained periodic orbit violates the tightened chance "
                                   "constraint(s) " + ", ".join(violated))
    res = _periodic_residuals(P, out)
    out.stats = out.stats.replace(check=res)
    bad = [k for k in ("lyapunov_residual", "steady_state_residual") if res[k] > options.stationary.check_tol]
    if bad:
        raise SolveError("the periodic orbit fails the a-posteriori check: "
                         + ", ".join(f"{k} = {res[k]:.3g}" for k in bad), status="check_failed")
    return out
