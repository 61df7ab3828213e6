"""The Newton system of the conic interior-point method, solved by Riccati passes.

With the slacks eliminated, each Newton step solves ``(P + A'H⁻¹A) Δv = ρ`` (``H = W'W``, the
Nesterov–Todd scalings), i.e. minimises ``½ Δv'(P + A'H⁻¹A)Δv − ρ'Δv``.  For a second-order cone
with scaling point ``w̄`` (``w̄'Jw̄ = 1``) and size ``η``,

``H⁻¹ = η⁻² (2 ŵŵ' − J)``, ``ŵ = J w̄``, ``J = diag(1, −I)``,

so the cone ``(t_g, λ r_g)`` adds ``½ η⁻² (λ²‖Δr‖² − Δt² + 2 (w̄₀Δt − λ w̄₁'Δr)²)``.  Its first part
weighs every fluctuation basis function's output by the same ``ν_g = λ²/η²``: with the cost's
weights, one time-varying LQ problem shared by all of them, factored by **one Riccati pass**
(:class:`Riccati`).  The rest is low-rank: per cone the scalar ``φ_g = λ w̄₁'Δr_g`` and the spread
``Δt_g``, per side the mean output ``Δȳ_g`` (the mean's LQ is factored once).  Eliminating the base
LQ leaves a dense system in the ``G + C`` outputs ``(Δȳ, φ)``, whose matrix is
``blockdiag(S_mean, S_φ)`` — the outputs' responses to forces on each other:

``S_φ[g, h] = λ_g λ_h Σ_l (α_g(l)' G_l⁻¹ α_h(l)) · Σ_{b born ≤ l} w̄₁[g, b] w̄₁[h, b]``,

``α_g(l)`` how the innovation ``v(l) = u(l) + K(l)x(l)`` of step ``l`` moves output ``g`` under the
closed loop, ``G_l = R + B'P(l+1)B``: the sum over the basis functions of their Green's matrices,
each started at its birth (:meth:`KKT.factor`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lu_factor, lu_solve
from scipy.linalg.lapack import dgbtrf, dgbtrs
from scipy.sparse import csr_matrix

from .data import SOCPData

__all__ = ["Riccati", "KKT"]


class Riccati:
    """The backward Riccati pass of the LQ problem ``min ½ Σ_k [x;u]'(W + Σ_r w_r g_r g_r')[x;u] + ½ x_N'
    W_N x_N`` (``W`` of size n + m, the rank-one weights ``w_r g_r g_r'`` of rows ``r`` at steps
    ``steps_r < N``) and its gains, closed loops and innovation weights ``G_k = W_uu + B'P B``.

    ``G_k`` is positive definite in exact arithmetic (the cost's and the cones' weights); where rounding
    under the large weights of active cones near the optimum or of an infeasible problem's vanishing
    ``τ`` costs it that, its factorisation is regularised dynamically
    (:func:`~._compiled.riccati_factor`).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, W: np.ndarray, WN: np.ndarray, steps: np.ndarray,
                 rows: np.ndarray, weights: np.ndarray):
        from ._compiled import riccati_factor

        n, m = A.shape[0], B.shape[1]
        N = W.shape[0]
        self.K = np.empty((N, m, n))
        self.Acl = np.empty((N, n, n))
        self.Ginv = np.empty((N, m, m))
        order = np.argsort(steps, kind="stable")
        ptr = np.searchsorted(steps[order], np.arange(N + 1)).astype(np.int64)
        self.regularised = riccati_factor(A, B, W, WN, ptr, np.ascontiguousarray(rows[order]),
                                          np.ascontiguousarray(weights[order]), self.K, self.Acl, self.Ginv)
        self.N = N

    def solve(self, d: SOCPData, qx: np.ndarray, ru: np.ndarray, lo: int, cap: int, x: np.ndarray,
              u: np.ndarray):
        """``argmin ½ Σ [x;u]'W[x;u] + Σ qx'x + ru'u`` from ``x = 0`` at each column's birth, for the
        columns ``[lo, min(L_k, cap))`` of the flat arrays; writes them into ``x`` and ``u``."""
        from ._compiled import riccati_solve

        riccati_solve(d.A, d.B, self.K, self.Acl, self.Ginv, d.Lk, d.x_off, d.u_off, int(lo), int(cap),
                      qx, ru, x, u, np.empty_like(ru))


class _Factored:
    """An LU factorisation of a square matrix, in LAPACK's band storage where its half-bandwidth (the
    entries above ``1e-14`` of the largest) is under a third of its order, else dense."""

    def __init__(self, M: np.ndarray):
        q = M.shape[0]
        big = np.abs(M) > 1e-14 * max(float(np.abs(M).max()), 1e-300) if q else np.zeros((0, 0), bool)
        i, j = np.nonzero(big)
        kl = int(np.max(i - j, initial=0))
        ku = int(np.max(j - i, initial=0))
        self.q = q
        if q and max(kl, ku) < q / 3:
            ab = np.zeros((2 * kl + ku + 1, q), order="F")
            for e in range(-kl, ku + 1):  # diagonal e of M at row kl + ku − e
                r = np.arange(max(0, -e), min(q, q - e))
                ab[kl + ku - e, r + e] = M[r, r + e]
            lub, piv, info = dgbtrf(ab, kl, ku)
            if info > 0:
                raise np.linalg.LinAlgError(f"singular Schur complement (pivot {info})")
            self.band = (lub, piv, kl, ku)
        else:
            self.band = None
            self.lu = lu_factor(M) if q else None

    def solve(self, b: np.ndarray) -> np.ndarray:
        if not self.q:
            return b.copy()
        if self.band is not None:
            lub, piv, kl, ku = self.band
            x, info = dgbtrs(lub, kl, ku, b, piv)
            return x
        return lu_solve(self.lu, b)


def _stage_weights(Qw, Rw, Sw, N):
    W = np.block([[Qw, Sw], [Sw.T, Rw]])
    return np.repeat(2.0 * W[None], N, axis=0)


class KKT:
    """The Newton systems of one problem: the mean's LQ factored once, the fluctuations' per iterate.

    Parameters
    ----------
    data : SOCPData
    window_tol : float
        The Schur complement's window (:meth:`_phi_green`): the steps over which an output's Green's
        matrix stays above this fraction of its largest; ``0`` forms it whole (an exact Newton step).
    """

    def __init__(self, data: SOCPData, window_tol: float = 1e-7):
        self.d = d = data
        self.window_tol = float(window_tol)
        N = d.N
        self.Wmean = _stage_weights(*d.mean_weights, N)
        self.Wfl = _stage_weights(*d.fluct_weights, N)
        self.WNfl = 2.0 * d.Qf
        # the groups' output rows g = (c, d) per step, for the cone weights
        self.g_vec = np.concatenate([d.g_c, d.g_d], axis=1)
        order = np.argsort(d.g_step, kind="stable")
        perm = []
        for g in order:
            perm.append(g)
            if d.cone_of_group[g] >= 0:
                perm.append(d.G + d.cone_of_group[g])
        self.perm = np.array(perm, dtype=int)

    # -- Green's matrices ---------------------------------------------------------------------
    def _alphas(self, ric: Riccati, steps, c, dd):
        """``T[l]``: the rows ``α_g(l)'`` (m,) of the outputs at or after ``l`` (all outputs; zero
        rows for the outputs before ``l``), as an ``(N, outputs, m)`` array."""
        d = self.d
        N, B = d.N, d.B
        q = steps.size
        T = np.zeros((N, q, d.m))
        beta = np.zeros((d.n, q))
        for j in range(N, -1, -1):
            here = np.flatnonzero(steps == j)
            if here.size:
                if j < N:
                    beta[:, here] = (c[here] - dd[here] @ ric.K[j]).T
                else:
                    beta[:, here] = c[here].T
            if j == 0:
                break
            # α_g(j − 1) = B'β_g(j), then β_g(j − 1) = A_cl(j − 1)'β_g(j)
            T[j - 1] = (B.T @ beta).T
            beta = ric.Acl[j - 1].T @ beta
            at = np.flatnonzero(steps == j - 1)
            if at.size:
                T[j - 1, at] = dd[at]
        return T

    def _mean_green(self, ric: Riccati) -> np.ndarray:
        """The mean's ``S = Σ_j T_j G_j⁻¹ T_j'`` over the groups: ``T_j`` vanishes on the outputs
        before ``j``, so it is one product of ``(G, N·m)`` factors."""
        d = self.d
        T = self._alphas(ric, d.g_step, d.g_c, d.g_d)
        L = np.linalg.cholesky(ric.Ginv)  # (N, m, m): G_j⁻¹ = L_j L_j'
        F = np.matmul(T, L).transpose(1, 0, 2).reshape(d.G, -1)
        return F @ F.T

    def _phi_green(self, ric: Riccati, lw1: np.ndarray) -> np.ndarray:
        """``S_φ = Σ_j (T_j G_j⁻¹ T_j') ∘ Ω_j`` with ``Ω_j[g, h] = Σ_{b ≥ 1 born ≤ j} lw1[g, b] lw1[h, b]``.

        The cones are ordered by step.  ``T_j[g]`` (how the innovation of step ``j`` moves output ``g``)
        fades as ``k_g − j`` grows where the closed loop forgets; each step's term is formed only on the
        outputs within the window ``W`` of steps where some ``‖T_j[g]‖`` is above ``window_tol`` of its largest
        (the refinement of each solve against the exact operators makes up for what is dropped).  Ω's
        rows are formed when an output enters the window (one product over the basis functions born
        so far), then updated by each step's births."""
        from ._compiled import add_hadamard_block

        d = self.d
        N, C = d.N, d.C
        steps = d.g_step[d.cone_group]
        cg = d.cone_group
        T = self._alphas(ric, steps, d.g_c[cg], d.g_d[cg])  # (N, C, m)
        size = np.linalg.norm(T, axis=2)  # (N, C)
        top = size.max(axis=0)
        seen = size >= self.window_tol * np.maximum(top, 1e-300)[None, :]
        first = np.where(seen.any(axis=0), seen.argmax(axis=0), steps)
        window = int(np.max(steps - first)) if C else 0
        Lk = d.Lk
        births = d.lifting.birth
        # λ w̄₁ of every cone as a (C, L) matrix: column b is basis function b (zero where not born)
        Wmat = np.zeros((C, int(Lk[-1])))
        for c in range(C):
            s0, ln = d.cone_start[c], d.cone_len[c]
            Wmat[c, 1:1 + ln] = lw1[s0:s0 + ln]
        out = np.zeros((C, C))
        Omega = np.zeros((C, C))
        lo_prev, hi_prev = 0, 0
        for j in range(N):
            lo = int(np.searchsorted(steps, j))
            hi = int(np.searchsorted(steps, j + window, side="right"))
            if lo >= hi:
                continue
            born = np.flatnonzero(births == j)
            born = born[born >= 1]
            old_lo, old_hi = max(lo, lo_prev), min(hi, hi_prev)
            if born.size and old_hi > old_lo:  # the births of step j on the outputs already in the window
                Wb = Wmat[old_lo:old_hi][:, born]
                Omega[old_lo:old_hi, old_lo:old_hi] += Wb @ Wb.T
            new_lo = max(lo, hi_prev)
            if hi > new_lo:  # outputs entering the window: every basis function born by step j
                cols = slice(1, int(Lk[j]))
                # (window, L) @ (L, entrants): the long operand first (the other order leaves BLAS)
                block = Wmat[lo:hi, cols] @ Wmat[new_lo:hi, cols].T
                Omega[lo:hi, new_lo:hi] = block
                Omega[new_lo:hi, lo:hi] = block.T
            lo_prev, hi_prev = lo, hi
            add_hadamard_block(out, T[j], T[j] @ ric.Ginv[j], Omega, lo, hi)
        self.window = window
        return out

    def _riccati(self, W: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> Riccati:
        """The Riccati pass of the stage weights ``W`` plus ``weights`` on the outputs of ``groups``
        (those of step ``N`` in the terminal weight)."""
        d = self.d
        N, n = d.N, d.n
        g = self.g_vec[groups]
        steps = d.g_step[groups]
        last = steps == N
        WN = self.WNfl + (weights[last, None, None] * g[last, :n, None] * g[last, None, :n]).sum(axis=0)
        return Riccati(d.A, d.B, W, WN, steps[~last], g[~last], weights[~last])

    # -- one iterate ----------------------------------------------------------------------------
    def factor(self, eta: np.ndarray, w0: np.ndarray, w1: np.ndarray, dside: np.ndarray):
        """Factor the Newton system at the scalings: cones' ``η`` (C,), ``w̄₀`` (C,), ``w̄₁`` (flat
        bodies); sides' ``z/s`` (S,)."""
        d = self.d
        self.eta, self.w0, self.w1, self.dside = eta, w0, w1, dside
        nu = (d.cone_lam / eta) ** 2
        self.fl = self._riccati(self.Wfl, d.cone_group, nu)
        # the sides' weights z/s on the mean outputs: the mean's own identity part
        self.mean = self._riccati(self.Wmean, d.side_group, dside)
        self.S_mean = self._mean_green(self.mean)
        self.lw1 = w1 * np.repeat(d.cone_lam, d.cone_len)  # λ_c w̄₁ per cone body
        self.S_phi = self._phi_green(self.fl, self.lw1) if d.C else np.zeros((0, 0))
        # the coupling: per group (Δȳ), per cone (φ, Δt)
        G, C = d.G, d.C
        has = d.side_cone >= 0
        Dsig = np.bincount(d.side_cone[has], weights=dside[has] * d.side_sign[has], minlength=C)
        Dcone = np.bincount(d.side_cone[has], weights=dside[has], minlength=C)
        e2 = eta ** -2
        self.Ftt = e2 * (2.0 * w0 ** 2 - 1.0) + Dcone
        Fmt = Dsig  # (cone) between Δȳ of its group and Δt
        Fpt = -2.0 * e2 * w0  # between φ and Δt
        self.Fmt, self.Fpt = Fmt, Fpt
        # F̃ = F_cc − F_ct F_tt⁻¹ F_tc, sparse: per cone its group's Δȳ and its φ (the sides' Δȳ² terms are
        # in the mean's Riccati pass, so F̃ has no Δȳ diagonal of its own)
        gi = d.cone_group
        ci = G + np.arange(C)
        rows = np.concatenate([ci, gi, ci, gi, ci])
        cols = np.concatenate([ci, gi, ci, ci, gi])
        vals = np.concatenate([np.full(C, 2.0) * e2, -Fmt ** 2 / self.Ftt, -Fpt ** 2 / self.Ftt,
                               -Fmt * Fpt / self.Ftt, -Fmt * Fpt / self.Ftt])
        Ft = csr_matrix((vals, (rows, cols)), shape=(G + C, G + C))
        self.Ftilde = Ft
        # I + F̃S with S = blockdiag(S_mean, S_φ), ordered by step (each group's Δȳ, then its cone's φ):
        # where the closed loops forget, a band matrix
        M = np.empty((G + C, G + C))
        M[:, :G] = Ft[:, :G] @ self.S_mean
        M[:, G:] = Ft[:, G:] @ self.S_phi
        M[np.arange(G + C), np.arange(G + C)] += 1.0
        Mp = M[np.ix_(self.perm, self.perm)]
        self.schur = _Factored(Mp)

    def base_solve(self, qx: np.ndarray, ru: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``argmin ½Δv'M₀Δv + qx'Δx + ru'Δu`` (flat layouts), ``M₀`` the cost plus the cones'
        identity parts; ``Δx`` zero at each basis function's birth."""
        d = self.d
        x = np.empty_like(qx)
        u = np.empty_like(ru)
        self.mean.solve(d, qx, ru, 0, 1, x, u)
        self.fl.solve(d, qx, ru, 1, int(d.Lk[-1]), x, u)
        return x, u

    def couplings(self, x: np.ndarray, u: np.ndarray, outputs=None) -> np.ndarray:
        """``(Δȳ (G), φ (C))`` of a direction (from its ``outputs``, :meth:`SOCPData.outputs`, if given)."""
        d = self.d
        mean, body = d.outputs(x, u) if outputs is None else outputs
        phi = np.add.reduceat(self.lw1 * body, d.cone_start) if d.C else np.zeros(0)
        if d.C:
            phi[d.cone_len == 0] = 0.0
        return np.concatenate([mean, phi])

    def solve(self, qx: np.ndarray, ru: np.ndarray, rt: np.ndarray):
        """``Δv = argmin ½Δv'MΔv − ρ'Δv`` for ``ρ`` given as linear terms ``(qx, ru)`` on the states
        and inputs and ``rt`` on the spreads.  Returns ``(Δx, Δu, Δt)`` and the outputs of ``(Δx, Δu)``."""
        d = self.d
        G, C = d.G, d.C
        x0, u0 = self.base_solve(-qx, -ru)
        y0 = self.couplings(x0, u0)
        h = np.zeros(G + C)
        if C:
            np.add.at(h, d.cone_group, self.Fmt * rt / self.Ftt)
            h[G:] += self.Fpt * rt / self.Ftt
        pi = np.empty(G + C)
        pi[self.perm] = self.schur.solve((self.Ftilde @ y0 + h)[self.perm])
        bw = np.repeat(pi[G:], d.cone_len) * self.lw1 if C else np.zeros(0)
        cx, cu = d.output_terms(pi[:G], bw)
        x1, u1 = self.base_solve(cx, cu)
        x, u = x0 + x1, u0 + u1
        outputs = d.outputs(x, u)
        c = self.couplings(x, u, outputs)
        dt = np.zeros(C)
        if C:
            dt = (rt - self.Fmt * c[d.cone_group] - self.Fpt * c[G:]) / self.Ftt
        return x, u, dt, outputs
