"""Time-varying linear feedback on the PCE fluctuations: Riccati recursions and propagation.

When costs and chance constraints depend only on means and (co)variances, every
fluctuation basis function ``b ≥ 1`` obeys the same time-varying LQ problem from its
birth ``s_b`` on, so its optimal coefficients are ``u_b(k) = -K(k) x_b(k)`` with one gain
sequence ``K(k)`` shared by all of them.  This module holds the pieces the closed-form
(:mod:`~stochtp.transcribe.riccati`) and the reduced (:mod:`~stochtp.transcribe.moment`)
paths share: the Riccati recursions and the recovery of the full coefficient arrays.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..lifting import Lifting
from ..problem import StochasticLQ

__all__ = ["FeedbackLaw", "solve_small", "riccati_gains", "riccati_values", "affine_riccati", "affine_value", "stabilising_gain", "stabilising_gains",
           "fresh_covariances", "propagate_fluctuations", "coefficient_arrays"]


def solve_small(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``G⁻¹ rhs`` for the small matrices of a Riccati step: a division when ``G`` is 1 × 1 (one
    input), where :func:`numpy.linalg.solve`'s call overhead is most of a step's cost at long horizons."""
    if G.shape[0] == 1:
        g = G[0, 0]
        if g == 0 or not np.isfinite(g):
            raise np.linalg.LinAlgError("Singular matrix")
        return rhs / g
    return np.linalg.solve(G, rhs)


def riccati_gains(A, B, Q, R, S, Qf, N: int) -> np.ndarray:
    """Gains ``K(k)``, ``k = 0..N-1``, of ``min Σ x'Qx + u'Ru + 2x'Su + x(N)'Qf x(N)``.

    ``P(N) = Qf``; ``K = (R + B'PB)⁻¹(B'PA + S')``; ``P ← Q + A'PA − (A'PB + S)K``.
    ``Q``, ``R``, ``S`` are one matrix each or one per step (arrays ``(N, ·, ·)``).
    Returns an array ``(N, m, n)`` (``u = -K(k) x``).

    Examples
    --------
    >>> import numpy as np
    >>> K = riccati_gains(np.eye(1), np.eye(1), np.eye(1), np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)), 30)
    >>> round(float(K[0, 0, 0]), 6)  # the DARE gain (√5 − 1)/2 of x+ = x + u, Q = R = 1
    0.618034
    """
    n, m = B.shape
    Q, R, S = (np.broadcast_to(M, (N, *np.shape(M)[-2:])) for M in (Q, R, S))
    K = np.empty((N, m, n))
    P = np.array(Qf, dtype=float)
    for k in range(N - 1, -1, -1):
        BP = B.T @ P
        Hux = BP @ A + S[k].T
        K[k] = solve_small(R[k] + BP @ B, Hux)
        P = Q[k] + A.T @ P @ A - Hux.T @ K[k]
        P = 0.5 * (P + P.T)
    return K


def riccati_values(A, B, Q, R, S, Qf, N: int) -> np.ndarray:
    """The value matrices ``P(k)``, ``k = 0..N``, of the recursion of :func:`riccati_gains`
    (``P(N) = Qf``): the optimal cost from step ``k`` on of a state ``x`` is ``x'P(k)x``.
    Shape ``(N+1, n, n)``.

    Examples
    --------
    >>> import numpy as np
    >>> P = riccati_values(np.eye(1), np.eye(1), np.eye(1), np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)), 30)
    >>> round(float(P[0, 0, 0]), 6), float(P[-1, 0, 0])  # the DARE solution (1 + √5)/2; Qf
    (1.618034, 0.0)
    """
    n, m = B.shape
    Q, R, S = (np.broadcast_to(M, (N, *np.shape(M)[-2:])) for M in (Q, R, S))
    out = np.empty((N + 1, n, n))
    P = np.array(Qf, dtype=float)
    out[N] = P
    for k in range(N - 1, -1, -1):
        BP = B.T @ P
        Hux = BP @ A + S[k].T
        P = Q[k] + A.T @ P @ A - Hux.T @ solve_small(R[k] + BP @ B, Hux)
        P = 0.5 * (P + P.T)
        out[k] = P
    return out


def _affine_backward(problem: StochasticLQ, dist: np.ndarray, N: int, Qf_extra: np.ndarray | None = None,
                     linear: tuple[np.ndarray, np.ndarray] | None = None):
    """The backward pass of the mean's LQ problem (see :func:`affine_riccati`): the policy
    ``u = -K x - v`` of every step and the value function ``x'P x + 2p'x + c`` at ``k = 0``.

    Besides the recursions of ``P`` and ``p``, the constant obeys ``c ← c + d'P d + 2p'd − h_u'v``
    with ``h_u = B'(P d + p) + r/2`` and ``v = G⁻¹h_u`` (all at step ``k + 1``'s ``P``, ``p``), from
    ``c(N) = 0``.  ``linear = (q_x (N+1, n), r_u (N, m))`` adds per-step linear terms ``q_x(k)'x + r_u(k)'u``
    to the cost.  Returns ``K, v, G`` (``G = R + B'PB`` of every step) and ``(P, p, c)``.
    """
    P_, A, B = problem, problem.A, problem.B
    n, m = B.shape
    P = np.array(P_.Qf, dtype=float) + (0 if Qf_extra is None else Qf_extra)
    qx, ru = linear if linear is not None else (np.zeros((N + 1, n)), np.zeros((N, m)))
    pv = 0.5 * (P_.qf + qx[N])
    const = 0.0
    K = np.empty((N, m, n))
    v = np.empty((N, m))
    Gs = np.empty((N, m, m))
    for k in range(N - 1, -1, -1):
        BP = B.T @ P
        G = Gs[k] = P_.R + BP @ B
        Hux = BP @ A + P_.S.T
        nxt = P @ dist[k] + pv
        hu = B.T @ nxt + 0.5 * (P_.r + ru[k])
        hx = 0.5 * (P_.q + qx[k]) + A.T @ nxt
        sol = solve_small(G, np.concatenate([Hux, hu[:, None]], axis=1))
        K[k], v[k] = sol[:, :n], sol[:, n]
        const += float(dist[k] @ P @ dist[k] + 2 * pv @ dist[k] - hu @ v[k])
        P = P_.Q + A.T @ P @ A - Hux.T @ K[k]
        P = 0.5 * (P + P.T)
        pv = hx - Hux.T @ v[k]
    return K, v, Gs, (P, pv, const)


def affine_value(problem: StochasticLQ, dist: np.ndarray, x0: np.ndarray, N: int,
                 linear: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """The optimal cost of the deterministic LQ problem of the *mean* of :func:`affine_riccati`
    from ``x0``, ``V(0, x0) = x0'P x0 + 2p'x0 + c``, from its value function alone (no trajectory);
    ``linear`` as in :func:`affine_riccati`."""
    _, _, _, (P, pv, const) = _affine_backward(problem, dist, N, linear=linear)
    x0 = np.asarray(x0, dtype=float)
    return float(x0 @ P @ x0 + 2 * pv @ x0 + const)


def affine_riccati(problem: StochasticLQ, dist: np.ndarray, x0: np.ndarray, N: int,
                   Qf_extra: np.ndarray | None = None,
                   linear: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The exact optimum of the deterministic LQ problem of the *mean*.

    ``x(k+1) = A x + B u + d(k)`` with stage cost ``x'Qx + u'Ru + 2x'Su + q'x + r'u`` and
    terminal ``x'Qf x + qf'x``.  The value function ``x'P x + 2p'x + const`` gives
    ``u = -K x - v`` with ``G = R + B'PB``, ``K = G⁻¹(B'PA + S')``,
    ``v = G⁻¹(B'(P d + p) + r/2)``.  ``Qf_extra`` adds to the terminal weight (used only
    to build stabilising initial guesses); ``linear = (q_x (N+1, n), r_u (N, m))`` adds per-step linear
    terms ``q_x(k)'x + r_u(k)'u`` (the structured method's multipliers).

    Returns the mean trajectory ``x (N+1, n)`` and ``u (N, m)``.
    """
    A, B = problem.A, problem.B
    n, m = B.shape
    K, v, _, _ = _affine_backward(problem, dist, N, Qf_extra, linear)
    x = np.empty((N + 1, n))
    u = np.empty((N, m))
    x[0] = x0
    for k in range(N):
        u[k] = -K[k] @ x[k] - v[k]
        x[k + 1] = A @ x[k] + B @ u[k] + dist[k]
    return x, u


def stabilising_gain(A, B, Q, R, S) -> tuple[np.ndarray, np.ndarray]:
    """A stabilising gain ``K`` (and its ``P``) from the DARE of the weights ``(Q, R, S)``.

    Where the DARE has no stabilising solution for these weights (e.g. an unobservable
    mode on the unit circle) a small multiple of the identity is added to ``Q``.

    Raises
    ------
    numpy.linalg.LinAlgError
        When ``(A, B)`` is not stabilisable.

    Examples
    --------
    >>> import numpy as np
    >>> K, P = stabilising_gain(np.array([[2.0]]), np.eye(1), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)))
    >>> round(float(K[0, 0]), 9), round(float(P[0, 0]), 9)  # the minimum-energy gain of x+ = 2x + u
    (1.5, 3.0)
    """
    n = A.shape[0]
    scale = max(1.0, float(np.abs(Q).max()), float(np.abs(R).max()))
    for eps in (0.0, 1e-8, 1e-5, 1e-2):
        try:
            P = sla.solve_discrete_are(A, B, Q + eps * scale * np.eye(n), R, s=S)
        except (np.linalg.LinAlgError, ValueError):
            continue
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)
        if np.all(np.isfinite(K)) and np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0 + 1e-9:
            return K, P
    raise np.linalg.LinAlgError("no stabilising gain found: (A, B) may not be stabilisable")



# Stabilising gains depend only on the problem's weights, not on the horizon: kept per problem
# (weakly) so that a sweep over horizons solves each DARE once.
_GAINS: "weakref.WeakKeyDictionary[StochasticLQ, tuple]" = weakref.WeakKeyDictionary()


def stabilising_gains(problem: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """``(K₀, P_mean)``: a stabilising DARE gain of the fluctuation weights and the DARE
    solution of the mean's weights (zeros where no stabilising solution exists), solved once per problem."""
    if problem not in _GAINS:
        n, m = problem.n, problem.m
        try:
            _, Pm = stabilising_gain(problem.A, problem.B, problem.Q, problem.R, problem.S)
        except np.linalg.LinAlgError:
            Pm = np.zeros((n, n))
        try:
            K0, _ = stabilising_gain(problem.A, problem.B, *problem.fluctuation_weights)
        except np.linalg.LinAlgError:
            K0 = np.zeros((m, n))
        _GAINS[problem] = (K0, Pm)
    return _GAINS[problem]


def fresh_covariances(lifting: Lifting) -> np.ndarray:
    """``W(k) = Σ_{b ≥ 1, s_b = k} x_b(s_b) x_b(s_b)'`` for ``k = 0..N``: ``W(0)`` is the
    covariance of ``X0``, ``W(k+1)`` that of ``E W(k)``.  Shape ``(N+1, n, n)``."""
    init = lifting.initial[:, 1:]
    n = init.shape[0]
    out = np.zeros((lifting.N + 1, n, n))
    np.add.at(out, lifting.birth[1:], np.einsum("ib,jb->bij", init, init))
    return out


def propagate_fluctuations(A, B, K: np.ndarray, lifting: Lifting, X: np.ndarray, U: np.ndarray) -> None:
    """Fill the fluctuation columns ``b ≥ 1`` of ``X``, ``U`` in place:
    ``x_b(s_b) = initial_b``, ``u_b(k) = -K(k) x_b(k)``, ``x_b(k+1) = (A − B K(k)) x_b(k)``.

    All basis functions alive at step ``k`` move together (one matrix product per step);
    those not yet born are zero.
    """
    lf = lifting
    N = lf.N
    X[lf.birth[1:], :, np.arange(1, lf.L)] = lf.initial[:, 1:].T
    alive = np.searchsorted(lf.birth, np.arange(N + 1), side="right")
    for k in range(N):
        a = alive[k]
        if a <= 1:
            continue
        xk = X[k, :, 1:a]
        U[k, :, 1:a] = -K[k] @ xk
        X[k + 1, :, 1:a] = A @ xk + B @ U[k, :, 1:a]


def coefficient_arrays(problem: StochasticLQ, lifting: Lifting, K: np.ndarray, x_mean: np.ndarray,
                       u_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense coefficient arrays ``X (N+1, n, L)``, ``U (N, m, L)`` from the mean trajectory
    and the fluctuation gains."""
    N, L = lifting.N, lifting.L
    X = np.zeros((N + 1, problem.n, L))
    U = np.zeros((N, problem.m, L))
    X[:, :, 0] = x_mean
    U[:, :, 0] = u_mean
    propagate_fluctuations(problem.A, problem.B, K, lifting, X, U)
    return X, U


@dataclass(frozen=True)
class FeedbackLaw:
    """A causal policy in feedback form: ``U(k) = ū(k) − K(k) (X(k) − x̄(k))``.

    The optimum of the closed-form and reduced paths has this form (the fluctuations of every
    basis function share the gains), so means, covariances and expected costs follow from
    ``O(N)`` recursions of ``n × n`` matrices; the coefficient arrays on the joint basis
    (``O(N · L)`` numbers, ``L`` growing with ``N``) are built only when asked for.

    Attributes
    ----------
    K : (N, m, n) array
        The gains.
    x_mean : (N+1, n) array
    u_mean : (N, m) array
    """

    K: np.ndarray
    x_mean: np.ndarray
    u_mean: np.ndarray

    def covariances(self, problem: StochasticLQ, lifting: Lifting) -> np.ndarray:
        """``Σ(k) = Cov X(k)``, ``k = 0..N``: ``Σ(k+1) = (A − B K) Σ(k) (A − B K)' + W(k+1)``."""
        N = self.K.shape[0]
        W = fresh_covariances(lifting)
        Sig = np.empty((N + 1, problem.n, problem.n))
        Sig[0] = W[0]
        for k in range(N):
            Acl = problem.A - problem.B @ self.K[k]
            Sig[k + 1] = Acl @ Sig[k] @ Acl.T + W[k + 1]
            Sig[k + 1] = 0.5 * (Sig[k + 1] + Sig[k + 1].T)
        return Sig

    def coefficients(self, problem: StochasticLQ, lifting: Lifting) -> tuple[np.ndarray, np.ndarray]:
        """The dense coefficient arrays ``X (N+1, n, L)``, ``U (N, m, L)``."""
        return coefficient_arrays(problem, lifting, self.K, self.x_mean, self.u_mean)

    def step_coefficients(self, problem: StochasticLQ, lifting: Lifting, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The coefficients of ``X(k)`` (``(n, L)``) and of ``U(k)`` (``(m, L)``, zeros at
        ``k = N``) alone: ``x_b(k) = Φ(k, s_b) x_b(s_b)`` with the closed-loop transition
        ``Φ(k, j) = (A − BK(k−1)) ⋯ (A − BK(j))``, in ``O(k n³ + n L)``."""
        N = self.K.shape[0]
        n, L = problem.n, lifting.L
        Phi = np.empty((k + 1, n, n))  # Φ(k, j), j = 0..k
        Phi[k] = np.eye(n)
        for j in range(k - 1, -1, -1):
            Phi[j] = Phi[j + 1] @ (problem.A - problem.B @ self.K[j])
        born = np.flatnonzero(lifting.birth[1:] <= k) + 1
        x = np.zeros((n, L))
        x[:, 0] = self.x_mean[k]
        x[:, born] = np.einsum("bij,jb->ib", Phi[lifting.birth[born]], lifting.initial[:, born])
        u = np.zeros((problem.m, L))
        if k < N:
            u[:, 0] = self.u_mean[k]
            u[:, born] = -self.K[k] @ x[:, born]
        return x, u

    def simulate(self, problem: StochasticLQ, lifting: Lifting,
                 basis_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(S, N+1, n)`` and inputs ``(S, N, m)`` of the closed loop at basis values
        ``(S, L)`` of the germs: the initial state and every noise realised from their chaos,
        then ``x(k+1) = A x + B u + E w(k)`` with ``u = ū − K (x − x̄)``; equal to the chaos
        evaluated at those germs (the policy is linear), in ``O(S (N n² + L))``."""
        N = self.K.shape[0]
        S = basis_values.shape[0]
        P = problem
        at0 = lifting.birth == 0
        x = np.empty((S, N + 1, P.n))
        u = np.empty((S, N, P.m))
        x[:, 0] = basis_values[:, at0] @ lifting.initial[:, at0].T
        for k in range(N):
            u[:, k] = self.u_mean[k] - (x[:, k] - self.x_mean[k]) @ self.K[k].T
            cols = lifting.time == k
            w = lifting.noise_mean[k] + basis_values[:, cols] @ lifting.noise_coef[:, cols].T
            x[:, k + 1] = x[:, k] @ P.A.T + u[:, k] @ P.B.T + w @ P.E.T
        return x, u

    def scaled(self, x: np.ndarray, u: np.ndarray) -> "FeedbackLaw":
        """The law in the variables ``X = x · X̃``, ``U = u · Ũ`` of the law ``self`` in ``X̃, Ũ``."""
        return FeedbackLaw(K=u[None, :, None] * self.K / x[None, None, :], x_mean=self.x_mean * x,
                           u_mean=self.u_mean * u)

    def output_moments(self, Sigma: np.ndarray, c: np.ndarray, d: np.ndarray,
                       steps) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of ``c'X(k) + d'U(k)`` at ``steps``."""
        steps = np.asarray(list(steps), dtype=int)
        N = self.K.shape[0]
        inner = steps < N
        mean = self.x_mean[steps] @ c
        mean[inner] += self.u_mean[steps[inner]] @ d
        g = np.broadcast_to(c, (steps.size, c.size)).copy()
        g[inner] -= np.einsum("kmn,m->kn", self.K[steps[inner]], d)
        var = np.einsum("kn,knl,kl->k", g, Sigma[steps], g)
        return mean, np.sqrt(np.maximum(var, 0.0))

    def stage_costs(self, problem: StochasticLQ, Sigma: np.ndarray) -> np.ndarray:
        """Expected stage costs ``k = 0..N-1`` and the terminal cost (the convention of
        :func:`stochtp.solution.stage_costs`), from the means and covariances."""
        P = problem
        x, u, K = self.x_mean, self.u_mean, self.K
        Sx = Sigma[:-1]
        KS = np.einsum("kmn,knl->kml", K, Sx)  # K Σ
        mean_part = (np.einsum("ki,ij,kj->k", x[:-1], P.Q, x[:-1]) + np.einsum("ki,ij,kj->k", u, P.R, u)
                     + 2 * np.einsum("ki,ij,kj->k", x[:-1], P.S, u) + x[:-1] @ P.q + u @ P.r)
        fluct = (np.einsum("ij,kji->k", P.Q, Sx) + np.einsum("ij,kjl,kil->k", P.R, KS, K)
                 - 2 * np.einsum("ij,kji->k", P.S, KS))
        var = np.zeros(len(mean_part))
        for c, d, w in P.variance_rows:
            g = c[None, :] - np.einsum("kmn,m->kn", K, d)
            var += w * np.einsum("kn,knl,kl->k", g, Sx, g)
        terminal = x[-1] @ P.Qf @ x[-1] + float(np.sum(P.Qf * Sigma[-1])) + x[-1] @ P.qf
        return np.concatenate([mean_part + fluct + var, [terminal]])
