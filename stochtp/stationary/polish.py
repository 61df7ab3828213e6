"""The exact stationary optimum from the cone program's active set and multipliers: Newton's method
on the optimality conditions with the DARE gain of the augmented joint weight."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..lq import dare, lyapunov
from ..problem import StochasticLQ
from .cone_program import _Conic
from .result import joint_covariance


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
                               else (r.upper if "upper" in act[j] else r.lower) for j, r in zip(self.rows, chance, strict=True)])
        self.half = np.array([0.5 * (r.upper - r.lower) if len(act[j]) == 2 else 1.0
                              for j, r in zip(self.rows, chance, strict=True)])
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
                K, X = _constrained_gain(P, _joint_weight(P, dict(zip(self.weighted, nu, strict=True))), self.apex)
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
        nu_of = dict(zip(self.weighted, nu, strict=True))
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
        W = _joint_weight(self.P, dict(zip(self.weighted, nu, strict=True)))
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
        nu0.update(zip(cond.weighted, nu, strict=True))
        pi0.update(zip(cond.rows, pi, strict=True))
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
            for side, _ in row.sides:
                if side in act.get(j, ()):
                    continue
                rel = row.margin(side, y, s) / row.scale
                if rel < -1e-12 and (worst is None or rel < worst[0]):
                    worst = (rel, j, side)
        if worst is not None:
            act.setdefault(worst[1], set()).add(worst[2])
            continue
        resid = float(np.abs(cond.residual(w)).max())
        return _Polished(z, K, Sigma, dict(zip(cond.weighted, nu, strict=True)), sorted(apex), mult, iterations, resid, rounds)
    raise _PolishFailed("the active set did not settle")
