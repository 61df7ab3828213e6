"""The compiled passes of the conic IPM over the per-step coefficient arrays.

Every array is flat in :class:`~.data.SOCPData`'s layout: step ``k``'s states are the row-major
``(n, L_k)`` block at ``x_off[k]``, its inputs the ``(m, L_k)`` block at ``u_off[k]``; column ``b`` is
basis function ``b`` (the mean first).  Each pass is one sweep over the steps, so a Newton solve costs a
few memory passes over the coefficients and no per-step interpreter overhead.

They are :class:`~stochtp._kernels.Kernel` objects: compiled by numba on their first call
(announced once), cached on disk, with one signature whatever their callers hand them.
"""

from __future__ import annotations

import numpy as np

from ..._kernels import Kernel, _jit


def simulate(A, B, initial, dist, tau, Lk, x_off, u_off, u, x):
    """``x ← X(u, τ)``: ``X_{k+1}[:, :L_k] = A X_k + B U_k`` (plus ``τ·dist_k`` on the mean), the basis
    functions born at ``k + 1`` entering at ``τ·initial``; ``X_0 = τ·initial[:, :L_0]``."""
    n, m = B.shape
    N = Lk.size - 1
    L0 = Lk[0]
    for i in range(n):
        x[x_off[0] + i * L0:x_off[0] + (i + 1) * L0] = tau * initial[i, :L0]
    tmp = np.empty(Lk[N])
    for k in range(N):
        L, Ln = Lk[k], Lk[k + 1]
        ox, on, ou = x_off[k], x_off[k + 1], u_off[k]
        t = tmp[:L]
        for i in range(n):
            t[:] = 0.0
            for j in range(n):
                a = A[i, j]
                if a != 0.0:
                    src = x[ox + j * L:ox + (j + 1) * L]
                    for b in range(L):
                        t[b] += a * src[b]
            for j in range(m):
                a = B[i, j]
                if a != 0.0:
                    src = u[ou + j * L:ou + (j + 1) * L]
                    for b in range(L):
                        t[b] += a * src[b]
            t[0] += tau * dist[k, i]
            row = on + i * Ln
            x[row:row + L] = t
            x[row + L:row + Ln] = tau * initial[i, L:Ln]

def outputs(gc, gd, grp_ptr, grp_idx, cone_of_group, cone_start, Lk, x_off, u_off, x, u, mean, body):
    """``mean[g] ← ȳ_g`` and the cone bodies ``r_g`` of ``c_g'X_k + d_g'U_k`` (``d`` absent at ``N``)."""
    n, m = gc.shape[1], gd.shape[1]
    N = Lk.size - 1
    for k in range(N + 1):
        L = Lk[k]
        for p in range(grp_ptr[k], grp_ptr[k + 1]):
            g = grp_idx[p]
            c = cone_of_group[g]
            acc = 0.0
            for i in range(n):
                acc += gc[g, i] * x[x_off[k] + i * L]
            if k < N:
                for j in range(m):
                    acc += gd[g, j] * u[u_off[k] + j * L]
            mean[g] = acc
            if c < 0:
                continue
            s0 = cone_start[c] - 1  # body entry of basis function b ≥ 1
            for b in range(1, L):
                body[s0 + b] = 0.0
            for i in range(n):
                w = gc[g, i]
                if w != 0.0:
                    src = x_off[k] + i * L
                    for b in range(1, L):
                        body[s0 + b] += w * x[src + b]
            if k < N:
                for j in range(m):
                    w = gd[g, j]
                    if w != 0.0:
                        src = u_off[k] + j * L
                        for b in range(1, L):
                            body[s0 + b] += w * u[src + b]


def output_terms(gc, gd, grp_ptr, grp_idx, cone_of_group, cone_start, Lk, x_off, u_off, mean_w, body_w,
                 qx, ru):
    """``(qx, ru) ←`` the linear terms on the states and inputs of ``Σ_g mean_w_g ȳ_g + body_w'r``."""
    n, m = gc.shape[1], gd.shape[1]
    N = Lk.size - 1
    qx[:] = 0.0
    ru[:] = 0.0
    for k in range(N + 1):
        L = Lk[k]
        for p in range(grp_ptr[k], grp_ptr[k + 1]):
            g = grp_idx[p]
            c = cone_of_group[g]
            s0 = cone_start[c] - 1 if c >= 0 else 0
            for i in range(n):
                w = gc[g, i]
                if w == 0.0:
                    continue
                dst = x_off[k] + i * L
                qx[dst] += w * mean_w[g]
                if c >= 0:
                    for b in range(1, L):
                        qx[dst + b] += w * body_w[s0 + b]
            if k < N:
                for j in range(m):
                    w = gd[g, j]
                    if w == 0.0:
                        continue
                    dst = u_off[k] + j * L
                    ru[dst] += w * mean_w[g]
                    if c >= 0:
                        for b in range(1, L):
                            ru[dst + b] += w * body_w[s0 + b]


def adjoint(A, B, Lk, x_off, u_off, qx, ru, grad, lam):
    """``λ_N = qx_N``, ``λ_k = qx_k + A'λ_{k+1}[:, :L_k]`` and ``grad_k = ru_k + B'λ_{k+1}[:, :L_k]``."""
    n, m = B.shape
    N = Lk.size - 1
    lam[x_off[N]:x_off[N + 1]] = qx[x_off[N]:x_off[N + 1]]
    tmp = np.empty(Lk[N])
    for k in range(N - 1, -1, -1):
        L, Ln = Lk[k], Lk[k + 1]
        ox, on, ou = x_off[k], x_off[k + 1], u_off[k]
        t = tmp[:L]
        for i in range(n):
            t[:] = qx[ox + i * L:ox + (i + 1) * L]
            for r in range(n):
                a = A[r, i]
                if a != 0.0:
                    src = lam[on + r * Ln:on + r * Ln + L]
                    for b in range(L):
                        t[b] += a * src[b]
            lam[ox + i * L:ox + (i + 1) * L] = t
        for j in range(m):
            t[:] = ru[ou + j * L:ou + (j + 1) * L]
            for r in range(n):
                a = B[r, j]
                if a != 0.0:
                    src = lam[on + r * Ln:on + r * Ln + L]
                    for b in range(L):
                        t[b] += a * src[b]
            grad[ou + j * L:ou + (j + 1) * L] = t

def _quad_step(Q, R, S, X, U, ox, ou, L, lo, hi, gx, gu, tmp):
    """``gx = Q X + S U``, ``gu = S'X + R U`` on the columns ``[lo, hi)`` of one step's blocks; returns
    ``Σ X∘gx + U∘gu`` over them."""
    n, m = S.shape
    J = 0.0
    t = tmp[:hi - lo]
    for i in range(n + m):
        t[:] = 0.0
        for j in range(n):
            a = Q[i, j] if i < n else S[j, i - n]
            if a != 0.0:
                src = X[ox + j * L + lo:ox + j * L + hi]
                for b in range(hi - lo):
                    t[b] += a * src[b]
        for j in range(m):
            a = S[i, j] if i < n else R[i - n, j]
            if a != 0.0:
                src = U[ou + j * L + lo:ou + j * L + hi]
                for b in range(hi - lo):
                    t[b] += a * src[b]
        if i < n:
            own = X[ox + i * L + lo:ox + i * L + hi]
            gx[ox + i * L + lo:ox + i * L + hi] = t
        else:
            own = U[ou + (i - n) * L + lo:ou + (i - n) * L + hi]
            gu[ou + (i - n) * L + lo:ou + (i - n) * L + hi] = t
        for b in range(hi - lo):
            J += t[b] * own[b]
    return J

def cost_terms(Qm, Rm, Sm, Qt, Rt, St, Qf, q_lin, r_lin, qf_lin, tau, Lk, x_off, u_off, x, u, qx, ru):
    """``(qx, ru) ←`` the cost's partial derivatives; returns the cost ``J`` (the mean column weighed by
    the mean's weights, the others by the fluctuations', the linear terms scaled by ``τ``)."""
    n, m = St.shape
    N = Lk.size - 1
    tmp = np.empty(Lk[N])
    J = 0.0
    for k in range(N):
        L, ox, ou = Lk[k], x_off[k], u_off[k]
        J += _quad_step(Qm, Rm, Sm, x, u, ox, ou, L, 0, 1, qx, ru, tmp)
        J += _quad_step(Qt, Rt, St, x, u, ox, ou, L, 1, L, qx, ru, tmp)
        for i in range(n):
            J += tau * q_lin[i] * x[ox + i * L]
        for j in range(m):
            J += tau * r_lin[j] * u[ou + j * L]
        qx[ox:ox + n * L] *= 2.0
        ru[ou:ou + m * L] *= 2.0
        for i in range(n):
            qx[ox + i * L] += tau * q_lin[i]
        for j in range(m):
            ru[ou + j * L] += tau * r_lin[j]
    L, ox = Lk[N], x_off[N]
    t = tmp[:L]
    for i in range(n):
        t[:] = 0.0
        for j in range(n):
            a = Qf[i, j]
            if a != 0.0:
                src = x[ox + j * L:ox + (j + 1) * L]
                for b in range(L):
                    t[b] += a * src[b]
        own = x[ox + i * L:ox + (i + 1) * L]
        for b in range(L):
            J += t[b] * own[b]
        qx[ox + i * L:ox + (i + 1) * L] = 2.0 * t
        J += tau * qf_lin[i] * x[ox + i * L]
        qx[ox + i * L] += tau * qf_lin[i]
    return J

def _cholesky(G, Lc, eps, delta):
    """``G = Lc Lc'`` (lower) with dynamic regularisation, as Clarabel's LDL does: a pivot at or below
    ``eps`` times its diagonal entry is replaced by ``delta`` times it (``delta`` times the largest
    diagonal entry where that is not positive).  Returns how many were."""
    m = G.shape[0]
    replaced = 0
    top = 1e-300
    for j in range(m):
        top = max(top, abs(G[j, j]))
    for j in range(m):
        s = G[j, j]
        own = G[j, j] if G[j, j] > 0.0 else top
        for p in range(j):
            s -= Lc[j, p] * Lc[j, p]
        if not s > eps * own:
            s = delta * own
            replaced += 1
        Lc[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            s = G[i, j]
            for p in range(j):
                s -= Lc[i, p] * Lc[j, p]
            Lc[i, j] = s / Lc[j, j]
        for i in range(j):
            Lc[i, j] = 0.0
    return replaced


def _chol_solve(Lc, R):
    """``(Lc Lc')⁻¹ R`` by forward and back substitution (backward stable, unlike an explicit
    inverse)."""
    m, c = R.shape
    X = R.copy()
    for col in range(c):
        for i in range(m):
            s = X[i, col]
            for p in range(i):
                s -= Lc[i, p] * X[p, col]
            X[i, col] = s / Lc[i, i]
        for i in range(m - 1, -1, -1):
            s = X[i, col]
            for p in range(i + 1, m):
                s -= Lc[p, i] * X[p, col]
            X[i, col] = s / Lc[i, i]
    return X


def riccati_factor(A, B, W, WN, row_ptr, row_vec, row_w, K, Acl, Ginv):
    """The backward Riccati pass of ``min ½ Σ_k [x;u]'(W_k + Σ_r w_r g_r g_r')[x;u] + ½ x_N'W_N x_N``,
    the rank-one weights ``w_r g_r g_r'`` of step ``k`` at ``row_ptr[k]:row_ptr[k + 1]``: writes the gains
    ``K_k``, closed loops ``A − B K_k`` and ``G_k⁻¹``, ``G_k = W_uu + Σ w_r d_r d_r' + B'P_{k+1}B``.

    The cost-to-go is updated in Joseph's form, ``P_k = [I; −K]'W_k[I; −K] + Σ_r w_r (c_r − K'd_r)(c_r −
    K'd_r)' + A_cl'P_{k+1}A_cl``, so that the weights of cones near their apex (``w_r`` of order
    ``1/η²``, unbounded) do not cancel against themselves in ``P``.  ``G_k`` is factored with dynamic
    regularisation: a pivot at or below ``1e-14`` of its own diagonal entry (every digit lost) is replaced
    by ``1e-8`` of it, which the refinement of each solve against the exact operators makes up for;
    returns how many pivots were replaced."""
    n, m = B.shape
    N = W.shape[0]
    AB = np.hstack((A, B))
    P = 0.5 * (WN + WN.T)
    Lc = np.zeros((m, m))
    eye = np.eye(m)
    IK = np.zeros((n + m, n))
    for i in range(n):
        IK[i, i] = 1.0
    replaced = 0
    for k in range(N - 1, -1, -1):
        M = W[k] + AB.T @ P @ AB
        for r in range(row_ptr[k], row_ptr[k + 1]):
            g = row_vec[r]
            w = row_w[r]
            for i in range(n + m):
                for j in range(n + m):
                    M[i, j] += w * g[i] * g[j]
        G = 0.5 * (M[n:, n:] + M[n:, n:].T)
        replaced += _cholesky(G, Lc, 1e-14, 1e-8)
        Kk = _chol_solve(Lc, np.ascontiguousarray(M[n:, :n]))
        Gi = _chol_solve(Lc, eye)
        K[k] = Kk
        Ak = A - B @ Kk
        Acl[k] = Ak
        Ginv[k] = Gi
        IK[n:, :] = -Kk
        P = IK.T @ W[k] @ IK + Ak.T @ P @ Ak
        for r in range(row_ptr[k], row_ptr[k + 1]):
            g = row_vec[r]
            w = row_w[r]
            v = np.empty(n)
            for i in range(n):
                acc = g[i]
                for j in range(m):
                    acc -= Kk[j, i] * g[n + j]
                v[i] = acc
            for i in range(n):
                for j in range(n):
                    P[i, j] += w * v[i] * v[j]
        P = 0.5 * (P + P.T)
    return replaced


def riccati_solve(A, B, K, Acl, Ginv, Lk, x_off, u_off, lo, cap, qx, ru, x, u, kff):
    """``argmin ½ Σ [x;u]'W[x;u] + Σ qx'x + ru'u`` with ``x = 0`` at each column's birth, for the
    columns ``[lo, min(L_k, cap))`` of every step (the factors of :func:`riccati_factor`); writes
    those columns of ``x`` and ``u``.  ``kff`` (``u``'s layout) is a work array."""
    n, m = B.shape
    N = Lk.size - 1
    top = max(min(Lk[N], cap) - lo, 0)
    p = np.zeros((n, top))  # the costate p_{k+1} on the columns alive at k + 1
    pn = np.zeros((n, top))
    g = np.zeros((m, top))
    t = np.empty(top)
    for i in range(n):
        p[i, :top] = qx[x_off[N] + i * Lk[N] + lo:x_off[N] + i * Lk[N] + lo + top]
    # backward: p_k = qx_k + A_cl'p_{k+1} − K'r_k, feedforwards G⁻¹(r_k + B'p_{k+1})
    for k in range(N - 1, -1, -1):
        L = Lk[k]
        w = max(min(L, cap) - lo, 0)
        ox, ou = x_off[k], u_off[k]
        for j in range(m):
            gj = g[j, :w]
            gj[:] = ru[ou + j * L + lo:ou + j * L + lo + w]
            for r in range(n):
                a = B[r, j]
                if a != 0.0:
                    pr = p[r, :w]
                    for b in range(w):
                        gj[b] += a * pr[b]
        for j in range(m):
            t[:w] = 0.0
            for i in range(m):
                a = Ginv[k, j, i]
                gi = g[i, :w]
                for b in range(w):
                    t[b] += a * gi[b]
            kff[ou + j * L + lo:ou + j * L + lo + w] = t[:w]
        for i in range(n):
            q = pn[i, :w]
            q[:] = qx[ox + i * L + lo:ox + i * L + lo + w]
            for r in range(n):
                a = Acl[k, r, i]
                if a != 0.0:
                    pr = p[r, :w]
                    for b in range(w):
                        q[b] += a * pr[b]
            for j in range(m):
                a = K[k, j, i]
                if a != 0.0:
                    rj = ru[ou + j * L + lo:ou + j * L + lo + w]
                    for b in range(w):
                        q[b] -= a * rj[b]
        p, pn = pn, p
    # forward: x_k from zero at birth, u_k = −K_k x_k − kff_k
    L0 = Lk[0]
    w0 = max(min(L0, cap) - lo, 0)
    for i in range(n):
        x[x_off[0] + i * L0 + lo:x_off[0] + i * L0 + lo + w0] = 0.0
    for k in range(N):
        L, Ln = Lk[k], Lk[k + 1]
        w, wn = max(min(L, cap) - lo, 0), max(min(Ln, cap) - lo, 0)
        ox, ou, on = x_off[k], u_off[k], x_off[k + 1]
        tw = t[:w]
        for j in range(m):
            tw[:] = kff[ou + j * L + lo:ou + j * L + lo + w]
            for i in range(n):
                a = K[k, j, i]
                if a != 0.0:
                    xi = x[ox + i * L + lo:ox + i * L + lo + w]
                    for b in range(w):
                        tw[b] += a * xi[b]
            u[ou + j * L + lo:ou + j * L + lo + w] = -tw
        for i in range(n):
            tw[:] = 0.0
            for r in range(n):
                a = A[i, r]
                if a != 0.0:
                    xr = x[ox + r * L + lo:ox + r * L + lo + w]
                    for b in range(w):
                        tw[b] += a * xr[b]
            for j in range(m):
                a = B[i, j]
                if a != 0.0:
                    uj = u[ou + j * L + lo:ou + j * L + lo + w]
                    for b in range(w):
                        tw[b] += a * uj[b]
            x[on + i * Ln + lo:on + i * Ln + lo + w] = tw
            x[on + i * Ln + lo + w:on + i * Ln + lo + wn] = 0.0

def add_hadamard_block(out, T, Y, Omega, lo, hi):
    """``out[lo:hi, lo:hi] += (T Y') ∘ Ω[lo:hi, lo:hi]`` for ``T``, ``Y`` of shape ``(C, m)``, formed on
    the upper triangle and mirrored (the block is symmetric)."""
    m = T.shape[1]
    for i in range(lo, hi):
        for j in range(i, hi):
            acc = 0.0
            for k in range(m):
                acc += T[i, k] * Y[j, k]
            v = acc * Omega[i, j]
            out[i, j] += v
            if j != i:
                out[j, i] += v


#: Compiled functions the kernels call (compiled with the first kernel).
_HELPERS = ("_quad_step", "_cholesky", "_chol_solve")


class _Kernel(Kernel):
    """A kernel of this module: its helpers are compiled before it."""

    @property
    def dispatcher(self):
        if self._dispatcher is None:
            jit = _jit()
            module = globals()
            for name in _HELPERS:
                if not hasattr(module[name], "py_func"):
                    module[name] = jit(module[name])
            self._dispatcher = jit(self.py_func)
        return self._dispatcher


simulate = _Kernel(simulate, writes=(9,))
outputs = _Kernel(outputs, writes=(11, 12))
output_terms = _Kernel(output_terms, writes=(11, 12))
adjoint = _Kernel(adjoint, writes=(7, 8))
cost_terms = _Kernel(cost_terms, writes=(16, 17))
riccati_factor = _Kernel(riccati_factor, writes=(7, 8, 9))
riccati_solve = _Kernel(riccati_solve, writes=(12, 13, 14))
add_hadamard_block = _Kernel(add_hadamard_block, writes=(0,))
