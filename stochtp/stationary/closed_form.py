"""The stationary pair without binding chance constraints: the checks of the data, the mean's
steady-state QP, the DARE gain of the fluctuation weights and its Lyapunov covariance, and which
tightened constraints that pair violates."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from ..lq import dare, lyapunov
from ..problem import StochasticLQ
from .result import joint_covariance


def _unit_circle_modes(A: np.ndarray, M: np.ndarray, *, controllability: bool, tol: float = 1e-9):
    """Eigenvalues ``λ`` of ``A`` that the PBH test finds uncontrollable through ``M``
    (``rank [A - λI, M] < n``, for ``|λ| ≥ 1``: not stabilisable) or unobservable through ``M``
    (``rank [A - λI; M] < n``, for ``|λ| = 1``: the DARE has no stabilising solution)."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        mod = abs(lam)
        if controllability and mod < 1 - tol:
            continue
        if not controllability and abs(mod - 1) > tol:
            continue
        Al = A - lam * np.eye(n)
        pencil = np.hstack([Al, M]) if controllability else np.vstack([Al, M])
        sv = np.linalg.svd(pencil, compute_uv=False)
        if np.sum(sv > 1e-9 * max(1.0, sv[0])) < n:
            bad.append(complex(lam))
    return bad


def _fmt(lams) -> str:
    return ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z:.6g}" for z in lams)


def check_stationary_data(P: StochasticLQ, period: int | None = None) -> None:
    """Raise for problems without an optimal stationary pair (or, with ``period``, periodic orbit)
    that the data decide; ``period`` is the checked period of the noise (:func:`check_period`)."""
    if period is None and not P.iid:
        raise ProblemError("problem: the stationary pair needs i.i.d. noise; this problem's w is a "
                           "callable k -> list (non-i.i.d.), which has no stationary distribution in general "
                           "(for p-periodic noise, st.stationary(problem, period=p) gives the periodic orbit)")
    bad = _unit_circle_modes(P.A, P.B, controllability=True)
    if bad:
        raise ProblemError(f"(A, B) is not stabilisable: the mode(s) λ = {_fmt(bad)} with |λ| ≥ 1 are "
                           "uncontrollable, so no feedback makes the stationary distribution exist")
    # detectability of the fluctuation cost with the cross term removed (the DARE's own pair)
    Qt, Rt, St = P.fluctuation_weights
    Rinv_St = np.linalg.solve(Rt, St.T)
    Ah = P.A - P.B @ Rinv_St
    Qh = Qt - St @ Rinv_St
    ev, V = np.linalg.eigh(0.5 * (Qh + Qh.T))
    seen = ev > 1e-12 * max(1.0, float(ev.max()))
    C = (V[:, seen] * np.sqrt(ev[seen])).T if seen.any() else np.zeros((1, P.n))  # Qh = C'C
    bad = _unit_circle_modes(Ah, C, controllability=False)
    if bad:
        raise ProblemError(f"(A - B R̃⁻¹S̃', Q̃ - S̃R̃⁻¹S̃') is not detectable: the mode(s) λ = {_fmt(bad)} on the "
                           "unit circle are unobserved by the fluctuation cost, so the infimum over "
                           "stabilising gains is approached only as the closed loop loses stability and "
                           "no optimal stationary gain exists")
    # noise entering at every step bounds every state output's variance from below
    for step in range(1 if period is None else period):
        Wcov = P.E @ P.noise(step).covariance @ P.E.T
        at = "" if period is None else f" at phase {(step + 1) % period} (of period {period})"
        for row in P.chance_rows:
            if row.involves_input or not row.two_sided:
                continue
            std_min = float(np.sqrt(max(row.c @ Wcov @ row.c, 0.0)))
            if 2 * row.tightening * std_min > (row.upper - row.lower) * (1 + 1e-9):
                raise InfeasibleError(
                    f"stationary problem infeasible: chance constraint {row.index} ({row.label}) needs "
                    f"λ·std ≤ {(row.upper - row.lower) / 2:.6g}, but the noise of one step alone gives "
                    f"std {std_min:.6g}{at} (λ = {row.tightening:.6g})", status="infeasible_noise")


def steady_state_qp(P: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic steady-state problem ``min x'Qx + u'Ru + 2x'Su + q'x + r'u`` s.t.
    ``x = A x + B u + E w̄``, solved through its KKT system.

    Raises
    ------
    InfeasibleError
        No steady state exists for the mean noise.
    UnboundedError
        The cost is unbounded below on the steady states.
    """
    n, m = P.n, P.m
    H = 2 * np.block([[P.Q, P.S], [P.S.T, P.R]])
    g = np.concatenate([P.q, P.r])
    G = np.hstack([np.eye(n) - P.A, -P.B])
    h = P.E @ P.noise(0).mean
    KKT = np.block([[H, G.T], [G, np.zeros((n, n))]])
    rhs = np.concatenate([-g, h])
    sol, *_ = np.linalg.lstsq(KKT, rhs, rcond=None)
    scale = 1.0 + float(np.abs(rhs).max())
    z = sol[:n + m]
    if np.abs(G @ z - h).max() > 1e-9 * scale:
        raise InfeasibleError(f"stationary problem infeasible: no steady state x̄ = A x̄ + B ū + E w̄ exists "
                              f"for the mean noise E w̄ = {h.tolist()}", status="infeasible_steady_state")
    if np.abs(KKT @ sol - rhs).max() > 1e-9 * scale * (1 + np.abs(sol).max()):
        Z = sla.null_space(G)
        raise UnboundedError("stationary problem unbounded: the steady-state cost decreases without bound "
                             f"along the steady states (x̄, ū) in the direction {np.round(Z[:, 0], 6).tolist()} "
                             "(a linear cost on a direction that the quadratic cost does not see)",
                             status="unbounded_steady_state")
    return z[:n], z[n:]


def riccati_gain(P: StochasticLQ) -> np.ndarray:
    """LQR gain ``K`` (m, n) of the fluctuation weights (DARE with cross term)."""
    try:
        return dare(P.A, P.B, *P.fluctuation_weights)[0]
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SolveError(f"the stationary Riccati equation has no stabilising solution: {exc}",
                         status="dare_failed") from None


def riccati_pair(P: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain of the fluctuation weights (DARE with cross term) and its Lyapunov covariance."""
    K = riccati_gain(P)
    Acl = P.A - P.B @ K
    return K, lyapunov(Acl, P.E @ P.noise(0).covariance @ P.E.T)


def _violated(P: StochasticLQ, xbar, ubar, K, Sigma, tol: float) -> list[str]:
    mean = np.concatenate([xbar, ubar])
    cov = joint_covariance(Sigma, K)
    out = []
    for row in P.chance_rows:
        cd = np.concatenate([row.c, row.d])
        y, std = float(cd @ mean), float(np.sqrt(max(cd @ cov @ cd, 0.0)))
        for side, _ in row.sides:
            if row.margin(side, y, std) < -tol * row.scale:
                out.append(f"{row.label} ({side})")
    return out
