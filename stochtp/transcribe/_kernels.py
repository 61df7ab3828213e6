"""Compiled inner loops: the passes of the structured path (:mod:`~stochtp.transcribe.structured`) and
the mean's affine passes of every method (:mod:`~stochtp.transcribe.feedback`).

Each is a recursion over the steps of the horizon whose steps are a few small matrix products: in
Python every product is a call of a few microseconds, which at ``n = 10`` and ``N = 400`` was most of
an iterate's time.  Compiled by numba (cached on disk after the first call); the small products
still go to BLAS through ``np.dot``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _solve_spd(G, rhs):
    """``G⁻¹ rhs`` for a small symmetric ``G``: Cholesky, or LU with partial pivoting where ``G`` is
    not positive definite to working precision.  Returns ``(X, ok)``; ``ok`` is False if ``G`` is
    singular (a zero pivot)."""
    m = G.shape[0]
    L = np.zeros((m, m))
    spd = True
    for j in range(m):
        s = G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            spd = False
            break
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            s = G[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    X = rhs.copy()
    cols = X.shape[1]
    if spd:
        for c in range(cols):
            for i in range(m):  # L y = b
                s = X[i, c]
                for k in range(i):
                    s -= L[i, k] * X[k, c]
                X[i, c] = s / L[i, i]
            for i in range(m - 1, -1, -1):  # L' x = y
                s = X[i, c]
                for k in range(i + 1, m):
                    s -= L[k, i] * X[k, c]
                X[i, c] = s / L[i, i]
        return X, True
    U = G.copy()
    for j in range(m):
        piv = j
        for i in range(j + 1, m):
            if abs(U[i, j]) > abs(U[piv, j]):
                piv = i
        if not (U[piv, j] != 0.0 and np.isfinite(U[piv, j])):
            return X, False
        if piv != j:
            for k in range(m):
                U[j, k], U[piv, k] = U[piv, k], U[j, k]
            for c in range(cols):
                X[j, c], X[piv, c] = X[piv, c], X[j, c]
        for i in range(j + 1, m):
            f = U[i, j] / U[j, j]
            for k in range(j, m):
                U[i, k] -= f * U[j, k]
            for c in range(cols):
                X[i, c] -= f * X[j, c]
    for c in range(cols):
        for i in range(m - 1, -1, -1):
            s = X[i, c]
            for k in range(i + 1, m):
                s -= U[i, k] * X[k, c]
            X[i, c] = s / U[i, i]
    return X, True


@njit(cache=True)
def weighted_riccati(AB, Wk, PN, W):
    """The backward Riccati pass of the fluctuations with the joint stage weights ``Wk`` (``(N + 1, n + m,
    n + m)``, of ``(x, u)``) and terminal weight ``PN``: ``M = [A B]'P[A B] + W(k)``, ``G = M_uu``,
    ``K = G⁻¹M_ux``, ``P ← M_xx − M_xu K``.  Returns ``(K, G, value, failed)``: ``value`` is
    ``Σ_k tr(P(k) W(k))``, ``failed`` the first step whose ``G`` is singular (−1 if none)."""
    n = PN.shape[0]
    N = Wk.shape[0] - 1
    m = AB.shape[1] - n
    K = np.empty((N, m, n))
    Gs = np.empty((N, m, m))
    P = PN.copy()
    value = np.sum(P * W[N])
    ABT = np.ascontiguousarray(AB.T)
    for k in range(N - 1, -1, -1):
        M = ABT @ (P @ AB) + Wk[k]
        Guu = np.ascontiguousarray(M[n:, n:])
        Gs[k] = Guu
        Kk, ok = _solve_spd(Guu, np.ascontiguousarray(M[n:, :n]))
        if not ok:
            return K, Gs, value, k
        K[k] = Kk
        P = M[:n, :n] - np.ascontiguousarray(M[:n, n:]) @ Kk
        P = 0.5 * (P + P.T)
        value += np.sum(P * W[k])
    return K, Gs, value, -1


@njit(cache=True)
def closed_loop_covariances(Acl, W):
    """``Σ(0) = W(0)``, ``Σ(k + 1) = A_cl(k) Σ(k) A_cl(k)' + W(k + 1)``, kept symmetric."""
    N = Acl.shape[0]
    n = W.shape[1]
    Sig = np.empty((N + 1, n, n))
    Sig[0] = W[0]
    for k in range(N):
        S = Acl[k] @ Sig[k] @ Acl[k].T + W[k + 1]
        Sig[k + 1] = 0.5 * (S + S.T)
    return Sig


@njit(cache=True)
def green_pass(chat, c, d, B, Acl, G_inv, Sig, with_spread, forgotten, top):
    """The backward pass of :meth:`StructuredProblem._green` over ``β`` and ``α`` held by rows
    (``beta[i]`` is ``β_i(l)'``).  Returns ``(store, cap, band)``: ``store[i, cap + e]`` is entry
    ``(i, i + e)`` of the sum over the steps."""
    N, R, n = chat.shape[0], chat.shape[1], chat.shape[2]
    m = d.shape[1]
    total = (N + 1) * R
    cap = min(4 * R, total)
    store = np.zeros((total, 2 * cap + 1))
    beta = np.zeros((total, n))
    alpha = np.zeros((total, m))
    beta[N * R:] = c
    band = 0
    hi = R
    for step in range(N - 1, -1, -1):
        lo, nxt = step * R, step * R + R
        live = beta[nxt:nxt + hi]
        alpha[nxt:nxt + hi] = live @ B
        beta[nxt:nxt + hi] = live @ Acl[step]
        alpha[lo:nxt] = d
        beta[lo:nxt] = chat[step]
        width = R + hi
        a_l = alpha[lo:lo + width]
        b_l = beta[lo:lo + width]
        block = (a_l @ G_inv[step]) @ a_l.T
        if with_spread:
            block *= (b_l @ Sig[step]) @ b_l.T
        band = max(band, width - 1)
        if width - 1 > cap:
            wider = max(width - 1, min(2 * cap, total))
            grown = np.zeros((total, 2 * wider + 1))
            grown[:, wider - cap:wider + cap + 1] = store
            store, cap = grown, wider
        for i in range(width):
            row = lo + i
            for j in range(width):
                store[row, cap + j - i] += block[i, j]
        # forget the outputs whose influence has decayed below `forgotten` of its start
        last = -1
        for j in range(width):
            sb = 0.0
            for i in range(n):
                sb += b_l[j, i] * b_l[j, i]
            sa = 0.0
            for i in range(m):
                sa += a_l[j, i] * a_l[j, i]
            if np.sqrt(sb) + np.sqrt(sa) > forgotten * top[lo + j]:
                last = j
        hi = max(last + 1 if last >= 0 else R, R)
    return store, cap, band


@njit(cache=True)
def newton_band(G_rows, H_rows, J, a, r12, r21, r22, b, e2, fixed, kl, ku, out):
    """The Newton matrix of :class:`~stochtp.transcribe.structured._NewtonSystem`, its unknowns
    interleaved per output and each row divided by its largest entry, in LAPACK's band storage for
    ``gbtrf``.

    Entry ``(r, c)`` is at ``ab[kl + ku + r − c, c]``, Fortran-ordered so that each column is
    contiguous (the top ``kl`` rows, the room for the fill of the pivoting, are left unset).  ``G`` and
    ``H`` are symmetric, so column ``j`` of either is row ``j`` of its band storage.  The rows'
    equilibration makes partial pivoting swap fewer rows, so less fill (n = 10, N = 400: 8 against
    12 ms, and a residual 10 times smaller).  Returns ``(ab, scale)``: ``scale[r]`` multiplies row
    ``r`` (and so the right-hand side).  Written into ``out`` where it has the shape (a buffer kept
    across iterates: a fresh one costs its first touch of every page)."""
    p = G_rows.shape[0]
    bg = (G_rows.shape[1] - 1) // 2
    bh = (H_rows.shape[1] - 1) // 2
    if out.shape == (2 * kl + ku + 1, 2 * p):
        ab = out
    else:
        ab = np.empty((2 * p, 2 * kl + ku + 1)).T  # Fortran order
    on = kl + ku
    scale = np.empty(2 * p)
    for i in range(p):  # the largest entry of rows 2i and 2i + 1
        top, bottom = 0.0, 0.0
        for e in range(max(-bg, -i), min(bg, p - 1 - i) + 1):
            g = G_rows[i, bg + e]
            top = max(top, abs(a[i] * g + (1.0 if e == 0 else 0.0)))
            bottom = max(bottom, abs(r21[i] * g))
        for e in range(max(-bh, -i), min(bh, p - 1 - i) + 1):
            k = H_rows[i, bh + e] * J[i + e] + (b[i] if e == 0 else 0.0)
            top = max(top, abs(r12[i] * k))
            bottom = max(bottom, abs(r22[i] * k + (e2[i] if e == 0 else 0.0)))
        if fixed[i]:
            bottom = 1.0
        scale[2 * i] = 1.0 / top if top > 0.0 else 1.0
        scale[2 * i + 1] = 1.0 / bottom if bottom > 0.0 else 1.0
    for j in range(p):
        cs, ct = 2 * j, 2 * j + 1  # the columns of dŝ_j and dθ_j
        ab[kl:, cs] = 0.0
        ab[kl:, ct] = 0.0
        for i in range(max(0, j - bg), min(p, j + bg + 1)):
            g = G_rows[j, bg + i - j]
            ab[on + 2 * i - cs, cs] = scale[2 * i] * (a[i] * g + (1.0 if i == j else 0.0))
            if not fixed[i]:
                ab[on + 2 * i + 1 - cs, cs] = scale[2 * i + 1] * r21[i] * g
        for i in range(max(0, j - bh), min(p, j + bh + 1)):
            k = H_rows[j, bh + i - j] * J[j]
            if i == j:
                k += b[j]
            ab[on + 2 * i - ct, ct] = scale[2 * i] * r12[i] * k
            if not fixed[i]:
                ab[on + 2 * i + 1 - ct, ct] = scale[2 * i + 1] * (r22[i] * k + (e2[i] if i == j else 0.0))
        if fixed[j]:
            ab[on, ct] = scale[2 * j + 1]
    return ab, scale


@njit(cache=True)
def backward_affine(Acl, b, last):
    """``p(N) = last``, ``p(k) = A_cl(k)'(b(k) + p(k + 1)) + c(k)`` for ``b = (b(k), c(k))`` stacked as
    ``(2, N, n)``: the linear part of the mean's value function (:func:`~stochtp.transcribe.feedback._affine_backward`)."""
    N, n = Acl.shape[0], Acl.shape[1]
    p = np.empty((N + 1, n))
    p[N] = last
    for k in range(N - 1, -1, -1):
        for i in range(n):
            s = b[1, k, i]
            for j in range(n):
                s += Acl[k, j, i] * (b[0, k, j] + p[k + 1, j])
            p[k, i] = s
    return p


@njit(cache=True)
def forward_affine(Acl, offset, x0):
    """``x(0) = x0``, ``x(k + 1) = A_cl(k) x(k) + offset(k)``."""
    N, n = Acl.shape[0], Acl.shape[1]
    x = np.empty((N + 1, n))
    x[0] = x0
    for k in range(N):
        for i in range(n):
            s = offset[k, i]
            for j in range(n):
                s += Acl[k, i, j] * x[k, j]
            x[k + 1, i] = s
    return x
