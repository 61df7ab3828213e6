"""Time-varying linear feedback on the PCE fluctuations: Riccati recursions and propagation.

When costs and chance constraints depend only on means and (co)variances, every
fluctuation basis function ``b ≥ 1`` obeys the same time-varying LQ problem from its
birth ``s_b`` on, so its optimal coefficients are ``u_b(k) = -K(k) x_b(k)`` with one gain
sequence ``K(k)`` shared by all of them.  This module holds the pieces the closed-form
(:mod:`~stochtp.transcribe.riccati`) and the reduced (:mod:`~stochtp.transcribe.moment`)
paths share: the mean's affine passes, the stabilising gains and the recovery of the full coefficient arrays.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .._kernels import backward_affine, forward_affine
from ..lifting import Lifting
from ..lq import closed_loop_covariances, riccati_pass, stabilising_dare
from ..problem import StochasticLQ

__all__ = ["FeedbackLaw", "mean_pass", "affine_riccati", "affine_value", "stabilising_gains", "fresh_covariances",
           "propagate_fluctuations", "coefficient_arrays"]


# The mean's Riccati pass depends on the problem, the horizon and the terminal weight only, not on
# the linear terms: kept per problem (weakly, the last few horizons) for the structured method's
# mean passes, two per iteration with new linear terms each.
_MEAN_PASSES: weakref.WeakKeyDictionary[StochasticLQ, dict] = weakref.WeakKeyDictionary()
_MEAN_PASSES_KEPT = 4


def mean_pass(problem: StochasticLQ, N: int, Qf_extra: np.ndarray | None):
    """``(K, G, P, A − BK)`` of the mean's weights (:func:`~stochtp.lq.riccati_pass`), computed once per
    problem, horizon and ``Qf_extra``."""
    key = (N, None if Qf_extra is None else np.asarray(Qf_extra, dtype=float).tobytes())
    passes = _MEAN_PASSES.setdefault(problem, {})
    if key not in passes:
        P_ = problem
        Qf = np.array(P_.Qf, dtype=float) + (0 if Qf_extra is None else Qf_extra)
        K, G, P = riccati_pass(P_.A, P_.B, P_.Q, P_.R, P_.S, Qf, N)
        Acl = P_.A[None] - np.einsum("ij,kjl->kil", P_.B, K)
        if len(passes) >= _MEAN_PASSES_KEPT:
            del passes[next(iter(passes))]
        for M in (K, G, P, Acl):
            M.setflags(write=False)  # shared by every caller
        passes[key] = (K, G, P, Acl)
    return passes[key]


def _affine_backward(problem: StochasticLQ, dist: np.ndarray, N: int, Qf_extra: np.ndarray | None = None,
                     linear: tuple[np.ndarray, np.ndarray] | None = None):
    """The backward pass of the mean's LQ problem (see :func:`affine_riccati`): the policy
    ``u = -K x - v`` of every step and the value function ``x'P x + 2p'x + c`` at ``k = 0``.

    ``K``, ``G = R + B'PB`` and ``P`` are the mean's Riccati pass (:func:`mean_pass`).  With
    ``n = P(k+1) d(k) + p(k+1)`` and ``h_u = B'n + (r + r_u(k))/2``: ``v = G⁻¹h_u``,
    ``p(k) = (q + q_x(k))/2 + A'n − K'h_u = (A − BK)'n + (q + q_x(k))/2 − K'(r + r_u(k))/2`` (as
    ``B'PA + S' = G K``), and the constant obeys ``c ← c + d'P d + 2p'd − h_u'v`` from ``c(N) = 0``.
    ``linear = (q_x (N+1, n), r_u (N, m))`` adds per-step linear terms ``q_x(k)'x + r_u(k)'u`` to the
    cost.  Returns ``K, v, G`` and ``(P(0), p(0), c(0))``.
    """
    P_, B = problem, problem.B
    n, m = B.shape
    K, Gs, Ps, Acl = mean_pass(problem, N, Qf_extra)
    qx, ru = linear if linear is not None else (np.zeros((N + 1, n)), np.zeros((N, m)))
    rr = 0.5 * (P_.r + ru)  # (N, m)
    Pd = np.einsum("kij,kj->ki", Ps[1:], dist)  # P(k+1) d(k)
    offset = 0.5 * (P_.q + qx[:N]) - np.einsum("kji,kj->ki", K, rr)
    pv = backward_affine(Acl, np.stack([Pd, offset]), 0.5 * (P_.qf + qx[N]))
    nxt = Pd + pv[1:]
    hu = nxt @ B + rr
    v = hu / Gs[:, 0, 0, None] if m == 1 else np.linalg.solve(Gs, hu[:, :, None])[:, :, 0]
    const = float(np.einsum("ki,ki->", dist, Pd) + 2.0 * np.einsum("ki,ki->", pv[1:], dist)
                  - np.einsum("ki,ki->", hu, v))
    return K, v, Gs, (Ps[0], pv[0], const)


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
    B = problem.B
    K, v, _, _ = _affine_backward(problem, dist, N, Qf_extra, linear)
    Acl = mean_pass(problem, N, Qf_extra)[3]
    offset = dist - v @ B.T  # x(k+1) = (A − BK) x(k) − B v(k) + d(k)
    x = forward_affine(Acl, offset, np.asarray(x0, dtype=float))
    u = -np.einsum("kij,kj->ki", K, x[:N]) - v
    return x, u


# Stabilising gains depend only on the problem's weights, not on the horizon: kept per problem
# (weakly) so that a sweep over horizons solves each DARE once.
_GAINS: weakref.WeakKeyDictionary[StochasticLQ, tuple] = weakref.WeakKeyDictionary()


def stabilising_gains(problem: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """``(K₀, P_mean)``: a stabilising DARE gain of the fluctuation weights and the DARE
    solution of the mean's weights (zeros where no stabilising solution exists), solved once per problem."""
    if problem not in _GAINS:
        n, m = problem.n, problem.m
        try:
            _, Pm = stabilising_dare(problem.A, problem.B, problem.Q, problem.R, problem.S)
        except np.linalg.LinAlgError:
            Pm = np.zeros((n, n))
        try:
            K0, _ = stabilising_dare(problem.A, problem.B, *problem.fluctuation_weights)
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
    # one Gram matrix per step of the basis functions born there (not one n × n outer product per
    # basis function: (L, n, n) numbers, 1 GB at n = 50, N = 1000)
    order = np.argsort(lifting.birth[1:], kind="stable")
    birth, init = lifting.birth[1:][order], init[:, order]
    bounds = np.searchsorted(birth, np.arange(lifting.N + 2))
    for k in np.flatnonzero(np.diff(bounds)):
        born = init[:, bounds[k]:bounds[k + 1]]
        out[k] = born @ born.T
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
        return closed_loop_covariances(problem.A[None] - np.matmul(problem.B, self.K), fresh_covariances(lifting))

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

    def scaled(self, x: np.ndarray, u: np.ndarray) -> FeedbackLaw:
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
        :func:`stochtp.lq.stage_costs`), from the means and covariances."""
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
