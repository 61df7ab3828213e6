"""The optimal stationary pair of a stochastic LQ problem.

The stationary problem minimises the stage cost over stationary joint distributions of
``(X, U)``: ``X⁺ = A X + B U + E W`` with ``W`` independent of ``(X, U)`` and ``X⁺``
distributed like ``X``, subject to the problem's (tightened) chance constraints and
variance penalties.  For linear dynamics the cost and the constraints see only the mean
``(x̄, ū)`` and the covariance of ``(X, U)``.  Extra input randomness, or a dependence on
older noise, never helps: for any stationary linear policy the static gain
``K = -Σ_ux Σ⁻¹`` gives a smaller state covariance and no larger output variances.  So the
optimum is a constant linear feedback on the fluctuations, ``U - ū = -K (X - x̄)``:

.. math::

    \\bar X = \\bar x + \\sum_{i \\ge 0} (A - BK)^i E \\,(W(-1-i) - \\mathbb E W),
    \\qquad \\Sigma = (A-BK) \\Sigma (A-BK)' + E \\,\\mathrm{Cov}(W) E'.

The mean and the fluctuations couple only through the chance constraints.

* Without active chance constraints they separate (``method="riccati"``): the mean is the
  deterministic steady-state problem (an equality-constrained QP, solved through its KKT
  system) and ``K`` is the LQR gain of the fluctuation weights ``(Q̃, R̃, S̃)`` (DARE), ``Σ``
  its closed-loop Lyapunov solution.
* When that pair violates a tightened chance constraint (``method="conic"``), the problem is
  solved in its convex system-level form.  With ``L_w L_w' = Cov(W)`` and white ``ξ``, a
  stationary linear policy is its impulse response
  ``X(k) - x̄ = Σ_i Φx(i) L_w ξ(k-1-i)``, ``U(k) - ū = Σ_i Φu(i) L_w ξ(k-1-i)`` with
  ``Φx(0) = E`` and ``Φx(i+1) = A Φx(i) + B Φu(i)``; the cost is a convex quadratic in
  ``(x̄, ū, Φu)`` and each tightened side ``mean ± λ·std`` a second-order cone, the std of
  ``c'X + d'U`` being ``‖[(c'Φx(i) + d'Φu(i)) L_w]_i‖₂``.  The first ``T`` lags are free and
  the later ones follow the unconstrained gain, ``Φu(i) = -K_T Φx(i)`` for ``i ≥ T``, whose
  cost and variances are exact quadratic forms in ``Φx(T)`` (discrete Lyapunov equations):
  a second-order cone program over a class of feasible policies, solved by Clarabel.
  ``T`` comes from the spectral radius of ``A - B K_T``.

  A certificate of infeasibility is sought for the relaxation that leaves the lags from ``T``
  on out of the variances (every stationary policy satisfies it), so an ``InfeasibleError``
  is a proof; when only the restriction is infeasible, ``T`` is doubled.

  The cone program's active set and multipliers then make the answer exact.  With weights
  ``ν`` on the active output variances the optimal gain is the DARE gain of the fluctuation
  weights augmented by ``ν g g'`` in the joint ``(x, u)`` space (``g = (c, d)``), and the
  mean solves the steady-state QP with the active sides as equalities.  Newton's method on
  these conditions, in the mean, its multipliers ``μ`` and ``ν`` (one weight per active row),
  makes ``2·std·ν = λ·μ`` hold (or, for a row with both sides active, ``λ·std`` equal to its
  half-width), adjusting the active set until ``μ ≥ 0`` and every other side holds.  A row
  whose weight diverges has a deterministic output at the optimum (the apex of its cone, e.g.
  an input pinned at its bound): its fluctuation is then constrained to vanish in the Riccati
  equation, and the cone's dual condition is checked.  The result satisfies the optimality
  conditions of the convex problem to rounding (the multipliers are in ``Stationary.stats``)
  and ``Σ`` is the Lyapunov solution of the returned gain.  Should the refinement fail, the
  gain ``-Σ_ux Σ⁻¹`` of the cone program's policy is returned after the lags were doubled
  until its cost settled; the a-posteriori check decides whether it is accepted.

Noise whose law is periodic in ``k`` (``w(k)`` and ``w(k + p)`` equal in law) has no stationary
pair but an optimal ``p``-periodic orbit, one law per phase (``st.stationary(problem,
period=p)``, :func:`periodic_stationary`, a :class:`PeriodicStationary`).  Without binding
chance constraints the mean orbit is the periodic solution of the deterministic problem with
the disturbance ``E E[W(k)]`` (a linear KKT system over one period), the gain is the DARE gain
``K`` above (time-invariant, as the weights are) and the covariances solve the periodic
Lyapunov equation ``Σ(k+1) = (A-BK) Σ(k) (A-BK)' + E Cov(W(k)) E'``, through the Lyapunov
equation of the monodromy matrix ``(A-BK)^p``.  Periodic orbits with binding chance
constraints, whose optimal gains are periodic too, are not supported yet.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import ArrayLike

from .density import ScalarChaos
from .distributions import VectorChaos
from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from .problem import StochasticLQ
from .settings import (STATIONARY_ACTIVE_TOL, STATIONARY_CHECK_TOL, STATIONARY_LAG_TOL, STATIONARY_LAGS, Settings,
                       resolve_settings)
from .lq import clarabel_settings, closed_loop_covariances, dare, lyapunov, lyapunov_residual, solve_clarabel

__all__ = ["Stationary", "ActiveConstraint", "stationary", "PeriodicStationary", "StationaryPhase",
           "periodic_stationary", "check_period"]

# The defaults of the fields ``stationary_*`` of :class:`~stochtp.Settings`, importable here as
# before (the code reads the settings object of the call).
#: Relative tolerance for calling a tightened constraint active (margin ≤ tol·scale):
#: ``Settings.stationary_active_tol``.
ACTIVE_TOL = STATIONARY_ACTIVE_TOL
#: Largest violation of a tightened chance constraint accepted in an answer, relative to the
#: scale of its row (``max(1, |bounds|)``), and largest Lyapunov and steady-state residual:
#: ``Settings.stationary_check_tol``.
CHECK_TOL = STATIONARY_CHECK_TOL
#: Relative change of the cone program's cost below which doubling its lags stops:
#: ``Settings.stationary_lag_tol``.
LAG_TOL = STATIONARY_LAG_TOL
#: Lags of the cone program: at least this many, at most ``MAX_LAGS``: ``Settings.stationary_lags``.
MIN_LAGS, MAX_LAGS = STATIONARY_LAGS


@dataclass(frozen=True)
class ActiveConstraint:
    """One side of a chance constraint that binds at the stationary optimum."""

    index: int  #: position in ``problem.chance``
    side: str  #: ``"lower"`` or ``"upper"``
    label: str  #: e.g. ``"P[-1.6 ≤ x ≤ 1.6] ≥ 0.8"``

    def __str__(self) -> str:
        return f"{self.label} ({self.side})"


class _StationaryLaw:
    """The law of a stationary pair ``(X, U)`` with ``U - ū = -K (X - x̄)``: its moments, its
    chance constraints and its chaos over the past noise (the shared part of :class:`Stationary`
    and :class:`StationaryPhase`)."""

    def __init__(self, problem: StochasticLQ, xbar, ubar, K, Sigma, *, method: str, stats: dict,
                 tol: float = ACTIVE_TOL):
        self.problem = problem
        self.state_mean = np.asarray(xbar, dtype=float).reshape(problem.n)
        self.input_mean = np.asarray(ubar, dtype=float).reshape(problem.m)
        self.gain = np.asarray(K, dtype=float).reshape(problem.m, problem.n)
        S = np.asarray(Sigma, dtype=float).reshape(problem.n, problem.n)
        self.state_covariance = 0.5 * (S + S.T)
        self.method = method
        self.stats = dict(stats)
        self._tol = tol

    # -- moments -----------------------------------------------------------------------------
    @property
    def closed_loop(self) -> np.ndarray:
        """``A - B K``."""
        return self.problem.A - self.problem.B @ self.gain

    @property
    def mean(self) -> np.ndarray:
        """Mean of ``(X, U)``: ``(x̄, ū)``, shape (n + m,)."""
        return np.concatenate([self.state_mean, self.input_mean])

    @property
    def covariance(self) -> np.ndarray:
        """Joint covariance of ``(X, U)``: ``[[Σ, -ΣK'], [-KΣ, KΣK']]``."""
        return joint_covariance(self.state_covariance, self.gain)

    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``variable, mean, variance`` (states then inputs): the columns of
        :attr:`stochtp.Solution.moments` without ``k``, the law being the same at every step."""
        return pd.DataFrame({"variable": list(self.problem.variables), "mean": self.mean,
                             "variance": np.diag(self.covariance).copy()})

    @cached_property
    def stage_cost(self) -> float:
        """``E[x'Qx + u'Ru + 2x'Su + q'x + r'u] + Σ weight·V[c'x + d'u]`` at stationarity."""
        return stationary_stage_cost(self.problem, self.state_mean, self.input_mean, self.state_covariance,
                                     self.gain)

    # -- constraints -------------------------------------------------------------------------
    @cached_property
    def constraints(self) -> pd.DataFrame:
        """Per chance constraint and side: ``constraint, side, label, mean, std, tightening,
        bound, margin, active`` (``margin`` = distance of ``mean ± λ·std`` inside the bound)."""
        rows = []
        for row in self.problem.chance_rows:
            mean, std = self._output_moments(row.c, row.d)
            for side, bound in row.sides:
                margin = row.margin(side, mean, std)
                rows.append({"constraint": row.index, "side": side, "label": row.label, "mean": mean,
                             "std": std, "tightening": row.tightening, "bound": bound, "margin": margin,
                             "active": bool(margin <= self._tol * row.scale)})
        cols = ["constraint", "side", "label", "mean", "std", "tightening", "bound", "margin", "active"]
        return pd.DataFrame(rows, columns=cols)

    @cached_property
    def active(self) -> list[ActiveConstraint]:
        """The chance-constraint sides that bind at the optimum."""
        f = self.constraints
        return [ActiveConstraint(int(r.constraint), str(r.side), str(r.label))
                for r in f.itertuples() if r.active]

    def _output_moments(self, c: np.ndarray, d: np.ndarray) -> tuple[float, float]:
        cd = np.concatenate([c, d])
        return float(cd @ self.mean), float(np.sqrt(max(cd @ self.covariance @ cd, 0.0)))

    # -- the infinite PCE --------------------------------------------------------------------
    def _lag_step(self, i: int) -> int:
        """The step ``j`` whose law ``problem.noise(j)`` is the law of ``W(-1-i)``."""
        return 0

    @cached_property
    def truncation(self) -> int:
        """Number of past noise steps kept: the remainder ``Acl^T Σ Acl'^T`` of the series
        is below 1e-12 of the variance (trace)."""
        return truncation_length(self.closed_loop, self.state_covariance)

    def _output_row(self, variable) -> tuple[np.ndarray, np.ndarray, str]:
        """``(c, d, name)`` of a state or input given by name."""
        c, d = self.problem.output(variable)
        return c, d, variable

    def chaos(self, variable: str) -> ScalarChaos:
        """The (truncated) stationary chaos of one state or input, a :class:`ScalarChaos`.

        ``c'X̄ + d'Ū = c'x̄ + d'ū + Σ_i (c - K'd)' Acl^i E (W(-1-i) - E W)``.
        """
        c, d, _ = self._output_row(variable)
        return self._output_chaos(c, d)

    def _output_chaos(self, c, d) -> ScalarChaos:
        row = c - self.gain.T @ d  # X̄ - x̄ enters c'X + d'U through c - K'd
        families, coefs = [], []
        powers = _closed_loop_rows(row, self.closed_loop, self.truncation) @ self.problem.E  # (T, n_w)
        for i in range(self.truncation):
            noise: VectorChaos = self.problem.noise(self._lag_step(i))
            for g in noise.germs:
                a = powers[i] @ g.coefficients
                if np.any(a != 0):
                    families.append(g.family)
                    coefs.append(a)
        mean = float(c @ self.state_mean + d @ self.input_mean)
        return ScalarChaos(mean, tuple(families), tuple(coefs))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> pd.DataFrame:
        """``n`` draws of the stationary pair from its PCE: frame ``sample, variable, value``.

        Each draw uses ``truncation`` past noise steps, sampled through their germs (so
        non-Gaussian noise keeps its law).
        """
        X, U = self.sample_arrays(n, seed)
        P = self.problem
        V = np.hstack([X, U])
        return pd.DataFrame({"sample": np.repeat(np.arange(n), P.n + P.m),
                             "variable": np.tile(np.asarray(P.variables, dtype=object), n),
                             "value": V.ravel()})

    def sample_arrays(self, n: int, seed: int | np.random.Generator | None = None):
        """Draws as arrays: states ``(n, n_x)`` and inputs ``(n, n_u)``."""
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ProblemError(f"n: expected a positive number of samples, got {n!r}")
        rng = np.random.default_rng(seed)
        P, T = self.problem, self.truncation
        steps = np.array([self._lag_step(i) for i in range(T)])
        # fluctuations of W(-1-i), i = 0..T-1: (n, T, n_w)
        dw = np.zeros((n, T, P.nw))
        for step in np.unique(steps):
            lags = np.flatnonzero(steps == step)
            for g in P.noise(int(step)).germs:
                z = g.family.sample((n, lags.size), rng)
                dw[:, lags] += g.family.evaluate(g.degree, z)[..., 1:] @ g.coefficients.T
        powers = np.stack(_closed_loop_powers(self.closed_loop, T))  # (T, n, n)
        dx = np.einsum("tij,jw,stw->si", powers, P.E, dw)
        X = self.state_mean + dx
        U = self.input_mean - dx @ self.gain.T
        return X, U

    def pdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Density of one stationary state or input at ``x`` (exact for degree-1 noise; see
        :mod:`stochtp.density`)."""
        return self.chaos(variable).pdf(x)

    def cdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Distribution function of one stationary state or input at ``x``."""
        return self.chaos(variable).cdf(x)

    def probability(self, variable: str, lower: float | None = None, upper: float | None = None) -> float:
        """``P[lower ≤ variable ≤ upper]`` under the stationary distribution."""
        return self.chaos(variable).probability(lower, upper)


class Stationary(_StationaryLaw):
    """The optimal stationary pair of a problem (see :func:`stationary`).

    Attributes
    ----------
    problem : StochasticLQ
    state_mean, input_mean : ndarray
        ``x̄`` (n,) and ``ū`` (m,).
    gain : ndarray
        ``K`` (m, n): ``U - ū = -K (X - x̄)``.
    state_covariance : ndarray
        ``Σ`` (n, n).
    stage_cost : float
        The optimal stationary stage cost (expected cost plus variance penalties).
    active : list of ActiveConstraint
        The chance-constraint sides that bind (empty when none does).
    method : str
        ``"riccati"`` (steady-state QP + DARE/Lyapunov: no chance constraint binds) or
        ``"conic"`` (the cone program and its exact refinement).
    stats : dict
        ``status`` (``"closed_form"`` or Clarabel's status of the last cone program),
        ``iterations`` and the a-posteriori residuals (``spectral_radius``,
        ``lyapunov_residual``, ``steady_state_residual``, ``chance_violation``).  For
        ``"conic"`` also: ``lags`` (free lags of the last cone program), ``solves``,
        ``conic_cost`` (its cost, an upper bound), ``polish`` (``converged``, Newton iterations and
        residual, or the ``reason`` it failed), ``multipliers`` (``"label (side)" -> μ`` of the
        binding sides), ``variance_weights`` (``label -> ν``), ``deterministic_outputs`` (rows
        whose output has zero variance at the optimum), ``violated_by_unconstrained`` and
        ``solve_s``.
    """

    def __repr__(self) -> str:
        act = ", ".join(map(str, self.active)) or "none"
        return (f"Stationary(method={self.method!r}, stage_cost={self.stage_cost:.6g}, "
                f"mean={np.round(self.mean, 6).tolist()}, active=[{act}])")


# --- helpers -----------------------------------------------------------------------------------

def joint_covariance(Sigma: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``Cov(X, U)`` for ``U - ū = -K (X - x̄)``."""
    SK = Sigma @ K.T
    return np.block([[Sigma, -SK], [-SK.T, K @ SK]])


def stationary_stage_cost(P: StochasticLQ, xbar, ubar, Sigma, K) -> float:
    """Stage cost of a stationary pair: mean part plus ``tr(W̃ Cov(X, U))``."""
    Qt, Rt, St = P.fluctuation_weights
    W = np.block([[Qt, St], [St.T, Rt]])
    mean = xbar @ P.Q @ xbar + ubar @ P.R @ ubar + 2 * xbar @ P.S @ ubar + P.q @ xbar + P.r @ ubar
    return float(mean + np.sum(W * joint_covariance(Sigma, K)))


def _closed_loop_powers(Acl: np.ndarray, T: int) -> list[np.ndarray]:
    out, M = [], np.eye(Acl.shape[0])
    for _ in range(T):
        out.append(M)
        M = Acl @ M
    return out


def _closed_loop_rows(row: np.ndarray, Acl: np.ndarray, T: int) -> np.ndarray:
    """``row' Acl^i`` for i = 0..T-1, shape (T, n)."""
    out = np.empty((T, Acl.shape[0]))
    v = row.astype(float)
    for i in range(T):
        out[i] = v
        v = v @ Acl
    return out


def truncation_length(Acl: np.ndarray, Sigma: np.ndarray, rel: float = 1e-12, cap: int = 100_000) -> int:
    """Smallest ``T`` with ``tr(Acl^T Σ Acl'^T) ≤ rel·tr(Σ)`` (the remainder of the series)."""
    total = float(np.trace(Sigma))
    if total <= 0:
        return 1
    M, T = Sigma.copy(), 0
    while float(np.trace(M)) > rel * total:
        M = Acl @ M @ Acl.T
        T += 1
        if T > cap:
            raise SolveError(f"the stationary series does not converge within {cap} terms "
                             f"(spectral radius of A - BK = {max(abs(np.linalg.eigvals(Acl))):.6g})",
                             status="not_stable")
    return max(T, 1)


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


def _violated(P: StochasticLQ, xbar, ubar, K, Sigma, tol=CHECK_TOL) -> list[str]:
    mean = np.concatenate([xbar, ubar])
    cov = joint_covariance(Sigma, K)
    out = []
    for row in P.chance_rows:
        cd = np.concatenate([row.c, row.d])
        y, std = float(cd @ mean), float(np.sqrt(max(cd @ cov @ cd, 0.0)))
        for side, b in row.sides:
            if row.margin(side, y, std) < -tol * row.scale:
                out.append(f"{row.label} ({side})")
    return out


# --- the convex (system-level) stationary problem ---------------------------------------------

def _noise_factor(P: StochasticLQ) -> np.ndarray:
    """``E L_w`` with ``L_w L_w' = Cov(W)`` on the directions of nonzero variance, shape (n, r)."""
    W = P.noise(0).covariance
    ev, V = np.linalg.eigh(0.5 * (W + W.T))
    top = float(ev.max()) if ev.size else 0.0
    keep = ev > 1e-14 * top if top > 0 else np.zeros(ev.shape, dtype=bool)
    return P.E @ (V[:, keep] * np.sqrt(ev[keep]))


def _lags(Acl: np.ndarray, rel: float = 1e-10, limits: tuple[int, int] = STATIONARY_LAGS) -> int:
    """Free lags of the cone program: the tail of ``A - B K_T`` decays to ``rel`` (in variance),
    within ``limits = (min, max)`` (``Settings.stationary_lags``)."""
    lo, hi = limits
    rho = float(max(abs(np.linalg.eigvals(Acl))))
    if rho < 1e-3:
        return lo
    return int(min(max(int(np.ceil(np.log(rel) / (2.0 * np.log(rho)))), lo), hi))


def _psd_factor(G: np.ndarray) -> np.ndarray:
    """``F`` with ``F'F = G`` for a symmetric positive semidefinite ``G`` (rows of zero dropped)."""
    ev, V = np.linalg.eigh(0.5 * (G + G.T))
    top = float(ev.max()) if ev.size else 0.0
    keep = ev > 1e-15 * top if top > 0 else np.zeros(ev.shape, dtype=bool)
    return (V[:, keep] * np.sqrt(ev[keep])).T


@dataclass
class _Conic:
    """The answer of the cone program over ``lags`` free lags."""

    lags: int
    status: str
    iterations: int
    cost: float
    mean: np.ndarray  #: (x̄, ū)
    covariance: np.ndarray  #: Cov(X, U) of its policy (the tail included)
    std: np.ndarray  #: per chance row
    multipliers: dict  #: (row, side) -> μ ≥ 0 of ``mean ± λ·std`` within the bound
    margins: dict  #: (row, side) -> margin of that side under the policy
    certificate: np.ndarray  #: Clarabel's dual (a Farkas certificate when infeasible)
    side_rows: list  #: (row, side) per nonnegative-cone row, in order
    n_eq: int  #: number of equality rows before them


def _solve_conic(P: StochasticLQ, T: int, KT: np.ndarray, EL: np.ndarray, settings, *,
                 relaxed: bool = False) -> _Conic:
    """The stationary problem over policies with ``T`` free impulse-response lags followed by the
    gain ``KT``, as a second-order cone program for Clarabel: a restriction of the stationary
    problem.  With ``relaxed`` the lags from ``T`` on are left out of the output variances
    instead, a relaxation (used to prove infeasibility).

    Variables: ``(x̄, ū)``, ``Ψ(i) = [Φx(i); Φu(i)] L_w`` for ``i < T`` (column-major), ``Φx(T) L_w``
    and one std bound ``σ_j`` per chance row.  Cones: the steady state and the impulse-response
    recursion (zero cone), ``b_u - g'z̄ - λσ_j ≥ 0`` / ``g'z̄ - b_l - λσ_j ≥ 0`` (nonnegative), and
    ``(σ_j, [g'Ψ(i)]_i, F_j Φx(T) L_w) ∈ SOC`` with ``F_j'F_j`` the tail's variance form.
    """
    n, m, r = P.n, P.m, EL.shape[1]
    nz = n + m
    rows = P.chance_rows
    blk = nz * r
    o_tail = nz + T * blk
    o_sig = o_tail + n * r
    nv = o_sig + len(rows)
    Qt, Rt, St = P.fluctuation_weights
    W = np.block([[Qt, St], [St.T, Rt]])
    AclT = P.A - P.B @ KT
    Lx = np.vstack([np.eye(n), -KT])
    Gtail = sla.solve_discrete_lyapunov(AclT.T, Lx.T @ W @ Lx)

    blocks = [sp.csc_matrix(2.0 * np.block([[P.Q, P.S], [P.S.T, P.R]]))]
    if r:
        blocks += [sp.kron(sp.identity(T * r), sp.csc_matrix(2.0 * W)),
                   sp.kron(sp.identity(r), sp.csc_matrix(Gtail + Gtail.T))]
    blocks.append(sp.csc_matrix((len(rows), len(rows))))
    Pm = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
    q = np.zeros(nv)
    q[:n], q[n:nz] = P.q, P.r

    ri, ci, vi, bb = [], [], [], []

    def put(rr, cc, vv):
        rr, cc = np.broadcast_arrays(rr, cc)
        ri.append(np.ravel(rr))
        ci.append(np.ravel(cc))
        vi.append(np.ravel(np.broadcast_to(vv, rr.shape)))

    # steady state (I - A) x̄ - B ū = E w̄
    Gss = np.hstack([np.eye(n) - P.A, -P.B])
    rr, cc = np.indices(Gss.shape)
    put(rr, cc, Gss)
    bb.append(P.E @ P.noise(0).mean)
    row0 = n
    if r:
        # Φx(0) L_w = E L_w
        k, a = np.divmod(np.arange(n * r), n)
        put(row0 + np.arange(n * r), nz + k * nz + a, 1.0)
        bb.append(EL.ravel(order="F"))
        row0 += n * r
        # Φx(i+1) - A Φx(i) - B Φu(i) = 0 for i = 0..T-1 (Φx(T) is the tail's variable)
        D = sp.coo_matrix(sp.kron(sp.identity(r), sp.csc_matrix(-np.hstack([P.A, P.B]))))
        Sx = sp.coo_matrix(sp.kron(sp.identity(r), sp.csc_matrix(np.eye(n, nz))))
        i = np.arange(T)[:, None]
        put(row0 + i * n * r + D.row, nz + i * blk + D.col, np.broadcast_to(D.data, (T, D.nnz)))
        i = np.arange(T - 1)[:, None]
        put(row0 + i * n * r + Sx.row, nz + (i + 1) * blk + Sx.col, np.broadcast_to(Sx.data, (T - 1, Sx.nnz)))
        put(row0 + (T - 1) * n * r + np.arange(n * r), o_tail + np.arange(n * r), 1.0)
        bb.append(np.zeros(T * n * r))
        row0 += T * n * r
    n_eq = row0
    cones = [("zero", n_eq)]

    side_rows = []
    for j, row in enumerate(rows):
        g = np.concatenate([row.c, row.d])
        for side, bound in row.sides:
            sign = 1.0 if side == "upper" else -1.0
            put(row0, np.arange(nz), sign * g)
            put(row0, o_sig + j, row.tightening)
            bb.append([sign * bound])
            side_rows.append((j, side))
            row0 += 1
    cones.append(("nonnegative", len(side_rows)))

    for j, row in enumerate(rows):
        g = np.concatenate([row.c, row.d])
        start = row0
        put(row0, o_sig + j, -1.0)
        row0 += 1
        if r:
            idx = np.arange(T * r)[:, None]  # (lag, column) pairs: Ψ(i)[:, k] sits at nz + (i r + k) nz
            put(row0 + idx, nz + idx * nz + np.arange(nz), -g)
            row0 += T * r
            F = _psd_factor(sla.solve_discrete_lyapunov(AclT.T, np.outer(*(2 * [row.c - KT.T @ row.d]))))
            if relaxed:
                F = F[:0]
            nf = F.shape[0]
            rr, cc = np.indices(F.shape)
            for k in range(r):
                put(row0 + k * nf + rr, o_tail + k * n + cc, -F)
            row0 += r * nf
        bb.append(np.zeros(row0 - start))
        cones.append(("soc" if row0 - start >= 2 else "nonnegative", row0 - start))

    vals = np.concatenate(vi)
    nonzero = vals != 0
    Am = sp.csc_matrix((vals[nonzero], (np.concatenate(ri)[nonzero], np.concatenate(ci)[nonzero])),
                       shape=(row0, nv))
    b = np.concatenate([np.ravel(x) for x in bb]).astype(float)
    solution = solve_clarabel(Pm, q, Am, b, cones, settings)
    x, z = solution.x, solution.z

    C = np.zeros((nz, nz))
    if r and x.size == nv:
        psi = x[nz:o_tail].reshape(T, r, nz)  # psi[i, k] = Ψ(i)[:, k]
        C = np.einsum("ika,ikb->ab", psi, psi)
        tail = x[o_tail:o_sig].reshape(r, n).T
        C += Lx @ sla.solve_discrete_lyapunov(AclT, tail @ tail.T) @ Lx.T
    mean = x[:nz] if x.size == nv else np.full(nz, np.nan)
    std = np.array([np.sqrt(max(float(g @ C @ g), 0.0))
                    for g in (np.concatenate([row.c, row.d]) for row in rows)])
    mult = {key: max(float(z[n_eq + i]), 0.0) if z.size == row0 else np.nan for i, key in enumerate(side_rows)}
    margins = {(j, side): row.margin(side, float(np.concatenate([row.c, row.d]) @ mean), float(std[j]))
               for j, row in enumerate(rows) for side, _ in row.sides}
    return _Conic(T, solution.status, solution.iterations, solution.objective, mean,
                  0.5 * (C + C.T), std, mult, margins, z, side_rows, n_eq)


#: Clarabel statuses whose last iterate starts the exact refinement: it ended at (or near) its best
#: point.  An answer from any of them must still pass the optimality conditions; the limits that
#: the settings impose (``MaxIterations``, ``MaxTime``) are reported as they are.
_STARTS = ("Solved", "AlmostSolved", "InsufficientProgress", "NumericalError")


class _Undecided(Exception):
    """The restricted cone program is infeasible, its relaxation is not: more lags decide."""


def _checked_conic(P: StochasticLQ, T: int, KT, EL, settings) -> _Conic:
    """Solve the cone program and classify Clarabel's outcome.

    Infeasibility of the restriction (the tail fixed to ``KT``) proves nothing about the
    stationary problem; it is proved by a certificate for the relaxation (the tail left out of
    the variances), which every stationary policy's first ``T`` lags satisfy.  Unboundedness of
    the restriction proves it for the stationary problem.
    """
    res = _solve_conic(P, T, KT, EL, settings)
    if res.status == "PrimalInfeasible":
        rel = _solve_conic(P, T, KT, EL, settings, relaxed=True)
        if rel.status != "PrimalInfeasible":
            raise _Undecided(rel.status)
        z = rel.certificate[rel.n_eq:rel.n_eq + len(rel.side_rows)]
        weight = np.abs(z)
        involved = sorted({j for (j, _), w in zip(rel.side_rows, weight) if w > 1e-6 * max(weight.max(), 1e-300)})
        labels = ", ".join(f"{P.chance_rows[j].label}" for j in involved) or "the tightened chance constraints"
        raise InfeasibleError(f"stationary problem infeasible: no stationary pair satisfies {labels} (Clarabel "
                              f"returned a certificate of primal infeasibility for the relaxation over the first "
                              f"{T} lags of the noise)", status=rel.status, iterations=res.iterations + rel.iterations)
    if res.status == "DualInfeasible":
        raise UnboundedError("stationary problem unbounded: the stage cost decreases without bound over the "
                             "stationary pairs that satisfy the tightened chance constraints (Clarabel returned a "
                             "certificate of dual infeasibility)", status=res.status, iterations=res.iterations)
    if res.status not in _STARTS or not np.all(np.isfinite(res.mean)):
        raise SolveError(f"the stationary cone program failed: Clarabel returned {res.status!r} after "
                         f"{res.iterations} iterations ({T} lags)", status=res.status, iterations=res.iterations)
    return res


# --- the exact answer from the multipliers ------------------------------------------------------

class _PolishFailed(Exception):
    """The refinement did not reach a point that satisfies the optimality conditions."""


class _DropRow(Exception):
    """A row of the active set does not bind (its weight falls to zero)."""

    def __init__(self, row: int):
        super().__init__(row)
        self.row = row


class _ToApex(Exception):
    """A row's variance weight diverges: its output is deterministic at the optimum."""

    def __init__(self, row: int):
        super().__init__(row)
        self.row = row


@dataclass
class _Polished:
    mean: np.ndarray
    gain: np.ndarray
    covariance: np.ndarray
    nu: dict  #: row -> variance weight ν (rows with a deterministic output excluded)
    apex: list  #: rows whose output is deterministic at the optimum
    multipliers: dict  #: (row, side) -> μ ≥ 0
    iterations: int
    residual: float
    rounds: int


def _joint_weight(P: StochasticLQ, nu: dict) -> np.ndarray:
    """``W̃ + Σ_j ν_j g_j g_j'`` in the joint ``(x, u)`` space."""
    Qt, Rt, St = P.fluctuation_weights
    W = np.block([[Qt, St], [St.T, Rt]])
    for j, v in nu.items():
        g = np.concatenate([P.chance_rows[j].c, P.chance_rows[j].d])
        W = W + v * np.outer(g, g)
    return W


def _constrained_gain(P: StochasticLQ, W: np.ndarray, apex: list) -> tuple[np.ndarray, np.ndarray]:
    """The LQR gain ``K`` and value matrix ``X`` of the joint weight ``W`` when the fluctuations
    of the outputs ``apex`` vanish: ``c'ΔX + d'ΔU = 0``, i.e. ``ΔU = T ΔX + N v`` with
    ``T = -D⁺C`` and ``N`` a basis of the null space of ``D``."""
    n = P.n
    if not apex:
        return dare(P.A, P.B, W[:n, :n], W[n:, n:], W[:n, n:])
    D = np.array([P.chance_rows[j].d for j in apex])
    C = np.array([P.chance_rows[j].c for j in apex])
    if np.linalg.matrix_rank(D) < len(apex):
        raise _PolishFailed("the outputs whose fluctuations vanish cannot be set by the inputs")
    Tx = -np.linalg.pinv(D) @ C
    N = sla.null_space(D)
    Mx = np.vstack([np.eye(n), Tx])
    Mv = np.vstack([np.zeros((n, N.shape[1])), N])
    Ar = P.A + P.B @ Tx
    Qr, Sr, Rr = Mx.T @ W @ Mx, Mx.T @ W @ Mv, Mv.T @ W @ Mv
    if N.shape[1] == 0:
        if not max(abs(np.linalg.eigvals(Ar))) < 1:
            raise _PolishFailed("the fluctuations of the outputs cannot vanish under a stabilising gain")
        return -Tx, sla.solve_discrete_lyapunov(Ar.T, Qr)
    Br = P.B @ N
    Kv, X = dare(Ar, Br, Qr, Rr, Sr)
    return -Tx + N @ Kv, X


def _nu_scale(P: StochasticLQ, j: int) -> float:
    """A natural size of the variance weight of row ``j``: ``‖W̃‖ / ‖g‖²``."""
    row = P.chance_rows[j]
    g = np.concatenate([row.c, row.d])
    return float(np.linalg.norm(_joint_weight(P, {}), 2)) / float(g @ g)


class _Conditions:
    """The optimality conditions of the stationary problem with the sides ``act`` (row -> its
    active sides) binding, as a square nonlinear system in ``w = (z, η, π, t)``:

    * the mean's KKT: ``H z + f + G'η + Σ_j π_j g_j = 0``, ``G z = h`` (``G z = h`` the steady
      state, ``π_j = μ_upper - μ_lower`` the multipliers of row ``j``);
    * per active row, ``g_j'z = b_u - λ s_j``, ``b_l + λ s_j`` or ``(b_l + b_u)/2`` (both sides);
    * per active row, ``2 s_j ν_j = λ μ_j`` (one side), or ``λ s_j = (b_u - b_l)/2`` (both
      sides), where ``ν_j = t_j·‖W̃‖/‖g_j‖²`` weighs the row's variance in the Riccati equation
      whose gain gives the stds ``s``.

    The rows in ``apex`` have a deterministic output at the optimum (``s_j = 0``, the apex of
    their cone): they carry no weight ``t``, their fluctuation is constrained to vanish in the
    Riccati equation instead, and the cone's dual condition ``‖y_j‖ ≤ λ μ_j`` on the multiplier
    ``y_j`` of that constraint is checked at the root (:meth:`apex_duals`).

    A root with ``μ ≥ 0`` at which the other sides hold (and the apex duals fit) satisfies the
    optimality conditions of the convex stationary problem: the gain minimises the Lagrangian
    over all policies, the mean minimises it over the steady states, and complementarity holds.
    """

    def __init__(self, P: StochasticLQ, Wc: np.ndarray, act: dict, apex: set):
        self.P, self.Wc = P, Wc
        self.rows = sorted(act)
        self.apex = [j for j in self.rows if j in apex]
        self.free = np.array([j not in apex for j in self.rows], dtype=bool)
        self.weighted = [j for j in self.rows if j not in apex]
        n, m = P.n, P.m
        self.n, self.nz, self.p, self.q = n, n + m, len(self.rows), len(self.weighted)
        self.H = 2 * np.block([[P.Q, P.S], [P.S.T, P.R]])
        self.f = np.concatenate([P.q, P.r])
        self.G = np.hstack([np.eye(n) - P.A, -P.B])
        self.h = P.E @ P.noise(0).mean
        chance = [P.chance_rows[j] for j in self.rows]
        self.g = np.array([np.concatenate([r.c, r.d]) for r in chance]).reshape(self.p, self.nz)
        self.lam = np.array([r.tightening for r in chance])
        self.scale = np.array([r.scale for r in chance])
        self.both = np.array([len(act[j]) == 2 for j in self.rows], dtype=bool)
        self.sign = np.array([0.0 if len(act[j]) == 2 else (1.0 if "upper" in act[j] else -1.0)
                              for j in self.rows])
        self.bound = np.array([0.5 * (r.lower + r.upper) if len(act[j]) == 2
                               else (r.upper if "upper" in act[j] else r.lower) for j, r in zip(self.rows, chance)])
        self.half = np.array([0.5 * (r.upper - r.lower) if len(act[j]) == 2 else 1.0
                              for j, r in zip(self.rows, chance)])
        self.nu_scale = np.array([_nu_scale(P, j) for j in self.weighted])
        self.c1 = self.c2 = 1.0
        self.c4 = np.ones(self.q)
        self._cache: dict = {}

    def fluctuation(self, t: np.ndarray):
        """``(K, X, Σ, s, ν)`` of the Riccati gain with the weights ``ν = t·scale``."""
        key = t.tobytes()
        if key not in self._cache:
            P = self.P
            if np.any(t < 0):
                raise _PolishFailed("a variance weight is negative")
            nu = t * self.nu_scale
            try:
                K, X = _constrained_gain(P, _joint_weight(P, dict(zip(self.weighted, nu))), self.apex)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise _PolishFailed(f"the augmented Riccati equation failed: {exc}") from None
            Acl = P.A - P.B @ K
            if not max(abs(np.linalg.eigvals(Acl))) < 1:
                raise _PolishFailed("the augmented Riccati gain does not stabilise A - BK")
            Sigma = lyapunov(Acl, self.Wc)
            C = joint_covariance(Sigma, K)
            s = np.sqrt(np.maximum(np.einsum("ia,ab,ib->i", self.g, C, self.g), 0.0))
            if np.any(s[self.free] <= 0):
                raise _ToApex(self.rows[int(np.argmin(np.where(self.free, s, np.inf)))])
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = (K, X, Sigma, s, nu)
        return self._cache[key]

    def split(self, w: np.ndarray):
        nz, n, p = self.nz, self.n, self.p
        return w[:nz], w[nz:nz + n], w[nz + n:nz + n + p], w[nz + n + p:]

    def residual(self, w: np.ndarray) -> np.ndarray:
        z, eta, pi, t = self.split(w)
        s, nu = self.fluctuation(t)[3:]
        R1 = (self.H @ z + self.f + self.G.T @ eta + self.g.T @ pi) / self.c1
        R2 = (self.G @ z - self.h) / self.c2
        rhs = np.where(self.both | ~self.free, self.bound, self.bound - self.sign * self.lam * s)
        R3 = (self.g @ z - rhs) / self.scale
        fr = self.free
        R4 = np.where(self.both[fr], self.lam[fr] * s[fr] / self.half[fr] - 1.0,
                      (self.sign[fr] * self.lam[fr] * pi[fr] - 2 * s[fr] * nu) / self.c4)
        return np.concatenate([R1, R2, R3, R4])

    def jacobian(self, w: np.ndarray, R: np.ndarray) -> np.ndarray:
        nz, n, p, q = self.nz, self.n, self.p, self.q
        o2, o3, o4 = nz, nz + n, nz + n + p
        t = w[o4:]
        J = np.zeros((len(w), len(w)))
        J[:o2, :nz], J[:o2, o2:o3], J[:o2, o3:o4] = self.H / self.c1, self.G.T / self.c1, self.g.T / self.c1
        J[o2:o3, :nz] = self.G / self.c2
        J[o3:o4, :nz] = self.g / self.scale[:, None]
        fr = self.free
        J[o4:, o3:o4][:, fr] = np.diag(np.where(self.both[fr], 0.0, self.sign[fr] * self.lam[fr] / self.c4))
        for c in range(q):
            # forward differences, relative in t; a longer step where the residual is flat to
            # rounding (a weight that tends to infinity, where the residual falls like 1/ν²)
            for rel in (1e-7, 1e-5, 1e-3, 1e-1):
                step = rel * max(t[c], 1e-300)
                trial = w.copy()
                trial[o4 + c] += step
                dR = self.residual(trial)[o3:] - R[o3:]
                if np.abs(dR).max() > 1e-10:
                    break
            J[o3:, o4 + c] = dR / step
        return J

    def start(self, z0, pi0, nu0) -> np.ndarray:
        z0 = np.asarray(z0, dtype=float)
        pi0 = np.asarray(pi0, dtype=float).reshape(self.p)
        t0 = np.maximum(np.asarray(nu0, dtype=float).reshape(self.q) / self.nu_scale, 1e-12)
        eta0 = np.linalg.lstsq(self.G.T, -(self.H @ z0 + self.f + self.g.T @ pi0), rcond=None)[0]
        size = 1.0 + float(np.abs(z0).max())
        self.c1 = 1.0 + float(np.abs(self.f).max(initial=0.0)) + float(np.abs(self.H).max()) * size
        self.c2 = 1.0 + float(np.abs(self.h).max(initial=0.0)) + float(np.abs(self.G).max()) * size
        s, nu = self.fluctuation(t0)[3:]
        fr = self.free
        self.c4 = np.maximum(np.maximum(self.lam[fr] * np.abs(pi0[fr]), 2 * s[fr] * nu), 1e-300)
        return np.concatenate([z0, eta0, pi0, t0])

    def solve(self, w: np.ndarray, tol: float = 1e-12, loose: float = 1e-10, max_iter: int = 100):
        """Newton's method.  A weight moves at most to a tenth of its value towards zero per step
        (the row is dropped once its weight is negligible, and goes to the apex once its weight
        is huge); a full step is taken when it does not raise the residual much above the best
        one so far, else the step is backtracked."""
        o4 = self.nz + self.n + self.p
        R = self.residual(w)
        best = (float(np.abs(R).max()), w)
        for it in range(max_iter):
            if np.abs(R).max() <= tol:
                return w, it
            J = self.jacobian(w, R)
            try:
                d = np.linalg.solve(J, -R)
            except np.linalg.LinAlgError:
                d = np.linalg.lstsq(J, -R, rcond=None)[0]
            if not np.all(np.isfinite(d)):
                raise _PolishFailed("the Newton system of the optimality conditions is singular")
            t, dt = w[o4:], d[o4:]
            shrink = dt < 0
            top = min(1.0, float(np.min(0.9 * t[shrink] / -dt[shrink]))) if shrink.any() else 1.0
            alpha, norm, accepted = top, float(np.linalg.norm(R)), False
            while alpha >= top / 256:
                trial = w + alpha * d
                try:
                    Rt = self.residual(trial)
                except (_PolishFailed, _ToApex):
                    alpha /= 2
                    continue
                nt = float(np.linalg.norm(Rt))
                if nt < (1 - 1e-4 * alpha) * norm or (alpha == top and np.abs(Rt).max() < 1e3 * max(best[0], tol)):
                    accepted = True
                    break
                alpha /= 2
            if not accepted:
                break
            w, R = trial, Rt
            if np.abs(R).max() < best[0]:
                best = (float(np.abs(R).max()), w)
            t = w[o4:]
            if np.any(t < 1e-14):
                raise _DropRow(self.weighted[int(np.argmin(t))])
            huge = (t > 1e8) & ~self.both[self.free]
            if huge.any() and best[0] > tol:
                raise _ToApex(self.weighted[int(np.argmax(np.where(huge, t, -np.inf)))])
            if np.any(t > 1e14):
                break
        if best[0] <= loose:
            return best[1], max_iter
        raise _PolishFailed(f"Newton's method on the optimality conditions stops at residual {best[0]:.3g}")

    def multipliers(self, w: np.ndarray) -> dict:
        """``(row, side) -> μ`` at ``w``."""
        _, _, pi, t = self.split(w)
        s, nu = self.fluctuation(t)[3:]
        nu_of = dict(zip(self.weighted, nu))
        out = {}
        for k, j in enumerate(self.rows):
            if self.both[k]:
                total = 2 * s[k] * nu_of[j] / self.lam[k]
                out[(j, "upper")], out[(j, "lower")] = 0.5 * (total + pi[k]), 0.5 * (total - pi[k])
            else:
                out[(j, "upper" if self.sign[k] > 0 else "lower")] = float(self.sign[k] * pi[k])
        return out

    def apex_duals(self, w: np.ndarray) -> dict:
        """``row -> (‖y_j‖, λ_j μ_j)`` for the rows at the apex.  With ``ΔU = -K ΔX`` optimal for
        the constrained Riccati problem and its value matrix ``X``, the multiplier of
        ``c'Ψx(i) + d'Ψu(i) = 0`` is ``y(i) = Γ Ψx(i)`` with
        ``D'Γ = -2 (B'X(A - BK) + W_ux - W_uu K)``, so ``‖y‖² = Γ Σ Γ'``."""
        if not self.apex:
            return {}
        n = self.n
        _, _, pi, t = self.split(w)
        K, X, Sigma, _, nu = self.fluctuation(t)
        W = _joint_weight(self.P, dict(zip(self.weighted, nu)))
        Mq = self.P.B.T @ X @ (self.P.A - self.P.B @ K) + W[n:, :n] - W[n:, n:] @ K
        D = np.array([self.P.chance_rows[j].d for j in self.apex])
        Gam = -2 * np.linalg.lstsq(D.T, Mq, rcond=None)[0]
        out = {}
        for k, j in enumerate(self.rows):
            if j in self.apex:
                i = self.apex.index(j)
                y = float(np.sqrt(max(Gam[i] @ Sigma @ Gam[i], 0.0)))
                out[j] = (y, float(self.lam[k] * self.sign[k] * pi[k]))
        return out


def _polish(P: StochasticLQ, conic: _Conic, Wc: np.ndarray) -> _Polished:
    """The exact optimum from the cone program's active set and multipliers: Newton's method on
    the optimality conditions, adjusting the active set (and the rows at the apex of their
    cone) until the multipliers are nonnegative, the apex duals fit and the other sides hold."""
    rows = P.chance_rows
    # active: a multiplier that is large against the side's margin (both relative to their scale)
    mu_max = max(conic.multipliers.values(), default=0.0)
    act: dict[int, set] = {}
    for (j, side), mu in conic.multipliers.items():
        margin = conic.margins[(j, side)] / rows[j].scale
        if mu_max > 0 and mu > 1e-9 * mu_max and mu / mu_max > margin:
            act.setdefault(j, set()).add(side)
    apex: set = set()
    nu0, pi0 = {}, {}
    for j, row in enumerate(rows):
        up, low = conic.multipliers.get((j, "upper"), 0.0), conic.multipliers.get((j, "lower"), 0.0)
        pi0[j] = up - low
        if conic.std[j] > 0 and up + low > 0:
            nu0[j] = row.tightening * (up + low) / (2.0 * conic.std[j])
    z0 = conic.mean
    seen, iterations = set(), 0
    for rounds in range(1, 4 * sum(len(r.sides) for r in rows) + 5):
        key = (frozenset((j, s) for j, ss in act.items() for s in ss), frozenset(apex))
        if key in seen:
            raise _PolishFailed("the active set cycles")
        seen.add(key)
        cond = _Conditions(P, Wc, act, apex)
        try:
            w, its = cond.solve(cond.start(z0, [pi0.get(j, 0.0) for j in cond.rows],
                                           [nu0.get(j, 1e-3 * _nu_scale(P, j)) for j in cond.weighted]))
        except _DropRow as drop:
            del act[drop.row]
            continue
        except _ToApex as to:
            if not np.any(rows[to.row].d) or len(act[to.row]) == 2:
                raise _PolishFailed(f"{rows[to.row].label}: the variance weight diverges") from None
            apex.add(to.row)
            continue
        iterations += its
        z, _, pi, t = cond.split(w)
        K, _, Sigma, _, nu = cond.fluctuation(t)
        mult = cond.multipliers(w)
        nu0.update(zip(cond.weighted, nu))
        pi0.update(zip(cond.rows, pi))
        z0 = z
        scale = 1.0 + max((abs(v) for v in mult.values()), default=0.0)
        negative = [(mu, key) for key, mu in mult.items() if mu < -1e-9 * scale]
        if negative:
            _, (j, side) = min(negative)
            act[j].discard(side)
            if not act[j]:
                del act[j]
                apex.discard(j)
            continue
        loose = [j for j, (y, lm) in cond.apex_duals(w).items() if y > lm * (1 + 1e-8) + 1e-12 * scale]
        if loose:  # the output should keep some variance: back to a finite weight
            apex.discard(loose[0])
            nu0[loose[0]] = 1e6 * _nu_scale(P, loose[0])
            continue
        C = joint_covariance(Sigma, K)
        worst = None
        for j, row in enumerate(rows):
            g = np.concatenate([row.c, row.d])
            y, s = float(g @ z), float(np.sqrt(max(g @ C @ g, 0.0)))
            for side, bound in row.sides:
                if side in act.get(j, ()):
                    continue
                rel = row.margin(side, y, s) / row.scale
                if rel < -1e-12 and (worst is None or rel < worst[0]):
                    worst = (rel, j, side)
        if worst is not None:
            act.setdefault(worst[1], set()).add(worst[2])
            continue
        resid = float(np.abs(cond.residual(w)).max())
        return _Polished(z, K, Sigma, dict(zip(cond.weighted, nu)), sorted(apex), mult, iterations, resid, rounds)
    raise _PolishFailed("the active set did not settle")


def _conic_gain(P: StochasticLQ, conic: _Conic, KT: np.ndarray) -> np.ndarray:
    """The static gain ``-Σ_ux Σ⁻¹`` of the cone program's policy (``KT`` on the directions the
    noise does not excite)."""
    n = P.n
    Sxx, Sux = conic.covariance[:n, :n], conic.covariance[n:, :n]
    return KT - (Sux + KT @ Sxx) @ np.linalg.pinv(Sxx, rcond=1e-12, hermitian=True)


def _solve_constrained(P: StochasticLQ, KT: np.ndarray, settings, violated: list[str],
                       options: Settings | None = None) -> Stationary:
    """The conic path: the cone program over adaptively many lags, then the exact answer.
    ``settings`` are Clarabel's; ``options`` (a :class:`~stochtp.Settings`) give the lag limits,
    the lag tolerance and the active tolerance of the answer."""
    t0 = time.perf_counter()
    options = resolve_settings(options)
    min_lags, max_lags = options.stationary_lags
    EL = _noise_factor(P)
    Wc = P.E @ P.noise(0).covariance @ P.E.T
    T = _lags(P.A - P.B @ KT, limits=(min_lags, max_lags))
    gap_tol = max(options.stationary_lag_tol, 10.0 * float(settings.tol_gap_rel))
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
    stats = {"status": conic.status, "iterations": iterations, "solves": solves, "lags": conic.lags,
             "conic_cost": conic.cost, "violated_by_unconstrained": violated}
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
    return Stationary(P, xbar, ubar, K, Sigma, method="conic", stats=stats, tol=options.stationary_active_tol)


def stationary(problem: StochasticLQ, *, settings: Settings | None = None, solver_options: dict | None = None,
               period: int | None = None) -> Stationary | PeriodicStationary:
    """The optimal stationary pair of ``problem``, or its optimal ``period``-periodic orbit.

    Parameters
    ----------
    problem : StochasticLQ
        With i.i.d. noise, or (with ``period``) noise whose law is periodic in ``k``.
    settings : Settings or dict, optional
        Its field ``clarabel_stationary`` holds the Clarabel settings of the constrained case (by
        default Clarabel's own, silent); ``stationary_active_tol``, ``stationary_check_tol``,
        ``stationary_lag_tol`` and ``stationary_lags`` the tolerances and the lag limits; the
        defaults when omitted.
    solver_options : dict, optional
        Clarabel settings for the constrained case, by name (the attributes of
        ``clarabel.DefaultSettings()``, e.g. ``{"verbose": True}`` or ``{"max_iter": 50}``), merged
        into ``settings.clarabel_stationary`` (their keys win).  Unknown names raise a
        :class:`ProblemError`.
    period : int, optional
        The period ``p`` of the noise ``w(k)``: the answer is then the optimal ``p``-periodic
        orbit, a :class:`PeriodicStationary` (see :func:`periodic_stationary`).  The noise must
        be ``p``-periodic in law: the laws of ``W(k)`` and ``W(k + p)`` are compared for
        ``k = 0..2p-1`` (:func:`check_period`).  ``None`` (the default)
        asks for the stationary pair of i.i.d. noise.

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
        mode unobserved (no optimal gain exists), or bad ``solver_options``.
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
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ProblemError(f"solver_options: expected a dict of Clarabel settings, got "
                           f"{type(solver_options).__name__}")
    P = problem
    options = resolve_settings(settings, solver="clarabel_stationary", solver_options=solver_options)
    settings = clarabel_settings(options.clarabel_stationary, base=None, argname="Settings.clarabel_stationary")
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
        violated = _violated(P, xbar, ubar, K, Sigma, tol=options.stationary_check_tol)
        if not violated:
            out = Stationary(P, xbar, ubar, K, Sigma, method="riccati",
                             stats={"status": "closed_form", "iterations": 0}, tol=options.stationary_active_tol)
            out.stats.update(_residuals(P, out))
            if not out.stats["spectral_radius"] < 1:
                raise SolveError(f"the stationary Riccati gain does not stabilise A - BK (spectral radius "
                                 f"{out.stats['spectral_radius']:.6g})", status="not_stable")
            return out
    else:
        violated = ["the steady-state cost is unbounded below without them"]
    out = _solve_constrained(P, K, settings, violated, options)
    res = _residuals(P, out)
    out.stats.update(res)
    iters = out.stats["iterations"]
    if not res["spectral_radius"] < 1:
        raise SolveError(f"the stationary gain does not stabilise A - BK (spectral radius "
                         f"{res['spectral_radius']:.6g})", status="check_failed", iterations=iters)
    bad = [k for k in ("lyapunov_residual", "steady_state_residual", "chance_violation")
           if res[k] > options.stationary_check_tol]
    if bad:
        raise SolveError(f"the stationary pair ({out.stats['status']}, polish "
                         f"{'converged' if out.stats['polish']['converged'] else 'failed'}) fails the a-posteriori "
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


# --- periodic orbits ---------------------------------------------------------------------------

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
    for i, (g, h) in enumerate(zip(a.germs, b.germs)):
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
    >>> from stochtp.stationary import periodic_lyapunov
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


class StationaryPhase(_StationaryLaw):
    """One phase of a :class:`PeriodicStationary` orbit: the law of ``(X(k), U(k))`` at the
    steps ``k ≡ phase (mod period)``.

    It has the moments, chance-constraint frame, chaos, samples and densities of
    :class:`Stationary`, with the periodic noise: ``X(k) - x̄(phase) =
    Σ_i (A-BK)^i E (W(k-1-i) - E W(k-1-i))``.  Its ``stage_cost`` is the expected stage cost at
    this phase.  It is not a :class:`Stationary` (whose consumers assume time-invariant laws).

    Attributes
    ----------
    phase, period : int
    orbit : PeriodicStationary
    problem, state_mean, input_mean, gain, state_covariance, method, stats
        As in :class:`Stationary`, for this phase.
    """

    def __init__(self, orbit: "PeriodicStationary", phase: int, xbar, ubar, K, Sigma, *, tol: float = ACTIVE_TOL):
        super().__init__(orbit.problem, xbar, ubar, K, Sigma, method=orbit.method,
                         stats={"status": "closed_form", "phase": int(phase), "period": orbit.period}, tol=tol)
        self.orbit = orbit
        self.phase = int(phase)
        self.period = orbit.period

    def _lag_step(self, i: int) -> int:
        return (self.phase - 1 - i) % self.period

    @cached_property
    def truncation(self) -> int:
        """Number of past noise steps kept (as :attr:`Stationary.truncation`, for the largest
        covariance of the orbit)."""
        return max(truncation_length(self.closed_loop, S) for S in self.orbit.state_covariance)

    def __repr__(self) -> str:
        return (f"StationaryPhase(phase={self.phase}, period={self.period}, stage_cost={self.stage_cost:.6g}, "
                f"mean={np.round(self.mean, 6).tolist()})")


class PeriodicStationary:
    """The optimal periodic orbit of a problem with periodic noise (see :func:`periodic_stationary`).

    The orbit is ``period`` laws, one per phase: ``(X(k), U(k))`` for ``k ≡ j (mod period)``
    has the mean ``(x̄(j), ū(j))`` and the state covariance ``Σ(j)``, with the time-invariant
    fluctuation gain ``U - ū(j) = -K (X - x̄(j))``.

    Attributes
    ----------
    problem : StochasticLQ
    period : int
    phases : tuple of StationaryPhase
        One per phase (``at(k)`` picks phase ``k mod period``).
    state_mean, input_mean : ndarray
        ``x̄(j)`` (period, n) and ``ū(j)`` (period, m).
    gain : ndarray
        ``K`` per phase, (period, m, n) (all equal: the DARE gain).
    state_covariance : ndarray
        ``Σ(j)``, (period, n, n).
    stage_cost : float
        The average stage cost over one period (expected cost plus variance penalties).
    method : str
        ``"riccati"``: the periodic KKT system, the DARE and the periodic Lyapunov equation.
    stats : dict
        ``status`` (``"closed_form"``), ``iterations`` (0), ``period`` and the a-posteriori
        residuals ``spectral_radius`` (of ``A - BK``), ``monodromy_spectral_radius`` (of
        ``(A - BK)^period``), ``lyapunov_residual``, ``steady_state_residual`` (of the periodic
        mean dynamics) and ``chance_violation``.
    """

    def __init__(self, problem: StochasticLQ, period: int, xbar, ubar, K, Sigma, *, stats: dict,
                 tol: float = ACTIVE_TOL):
        p, n, m = int(period), problem.n, problem.m
        self.problem = problem
        self.period = p
        self.method = "riccati"
        self.stats = dict(stats)
        xbar = np.asarray(xbar, dtype=float).reshape(p, n)
        ubar = np.asarray(ubar, dtype=float).reshape(p, m)
        Sigma = np.asarray(Sigma, dtype=float).reshape(p, n, n)
        K = np.asarray(K, dtype=float).reshape(m, n)
        self.phases = tuple(StationaryPhase(self, j, xbar[j], ubar[j], K, Sigma[j], tol=tol) for j in range(p))

    def at(self, k: int) -> StationaryPhase:
        """The phase of step ``k``: ``phases[k mod period]``."""
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise ProblemError(f"k: expected an integer step, got {k!r}")
        return self.phases[int(k) % self.period]

    # -- per-phase arrays ---------------------------------------------------------------------
    @property
    def state_mean(self) -> np.ndarray:
        return np.stack([ph.state_mean for ph in self.phases])

    @property
    def input_mean(self) -> np.ndarray:
        return np.stack([ph.input_mean for ph in self.phases])

    @property
    def gain(self) -> np.ndarray:
        return np.stack([ph.gain for ph in self.phases])

    @property
    def state_covariance(self) -> np.ndarray:
        return np.stack([ph.state_covariance for ph in self.phases])

    @property
    def mean(self) -> np.ndarray:
        """Means of ``(X, U)`` per phase, (period, n + m)."""
        return np.stack([ph.mean for ph in self.phases])

    @property
    def covariance(self) -> np.ndarray:
        """Joint covariances of ``(X, U)`` per phase, (period, n + m, n + m)."""
        return np.stack([ph.covariance for ph in self.phases])

    @property
    def closed_loop(self) -> np.ndarray:
        """``A - B K`` (time-invariant)."""
        return self.phases[0].closed_loop

    @property
    def monodromy(self) -> np.ndarray:
        """``(A - B K)^period``: the map of the fluctuations over one period."""
        return np.linalg.matrix_power(self.closed_loop, self.period)

    # -- frames and costs ---------------------------------------------------------------------
    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``phase, variable, mean, variance`` (per phase: states then inputs): the
        columns of :attr:`stochtp.Solution.moments`, with the phase ``k mod period`` in the place of
        ``k``."""
        frames = [ph.moments.assign(phase=ph.phase) for ph in self.phases]
        return pd.concat(frames, ignore_index=True)[["phase", "variable", "mean", "variance"]]

    @cached_property
    def stage_costs(self) -> np.ndarray:
        """The expected stage cost of each phase, (period,)."""
        return np.array([ph.stage_cost for ph in self.phases])

    @cached_property
    def stage_cost(self) -> float:
        """The average stage cost over one period."""
        return float(self.stage_costs.mean())

    @cached_property
    def constraints(self) -> pd.DataFrame:
        """:attr:`Stationary.constraints` per phase, with a first column ``phase``."""
        frames = [ph.constraints.assign(phase=ph.phase) for ph in self.phases]
        out = pd.concat(frames, ignore_index=True)
        return out[["phase"] + [c for c in out.columns if c != "phase"]]

    @cached_property
    def active(self) -> list[tuple[int, ActiveConstraint]]:
        """``(phase, side)`` of the chance-constraint sides at their bound (within the
        tolerance ``Settings.stationary_active_tol``, :data:`ACTIVE_TOL` by default)."""
        return [(ph.phase, a) for ph in self.phases for a in ph.active]

    def __repr__(self) -> str:
        return (f"PeriodicStationary(period={self.period}, method={self.method!r}, "
                f"stage_cost={self.stage_cost:.6g}, mean={np.round(self.mean, 6).tolist()})")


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
        Its fields ``stationary_active_tol`` and ``stationary_check_tol`` are the tolerances of the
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
                             stats={"status": "closed_form", "iterations": 0, "period": p},
                             tol=options.stationary_active_tol)
    violated = [f"{label} at phase {j}" for j in range(p)
                for label in _violated(P, xbar[j], ubar[j], K, Sigma[j], tol=options.stationary_check_tol)]
    if violated:
        raise _binding_unsupported("the unconstrained periodic orbit violates the tightened chance "
                                   "constraint(s) " + ", ".join(violated))
    res = _periodic_residuals(P, out)
    out.stats.update(res)
    bad = [k for k in ("lyapunov_residual", "steady_state_residual") if res[k] > options.stationary_check_tol]
    if bad:
        raise SolveError("the periodic orbit fails the a-posteriori check: "
                         + ", ".join(f"{k} = {res[k]:.3g}" for k in bad), status="check_failed")
    return out
