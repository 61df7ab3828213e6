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

from ... import _kernels
from ..._kernels import Kernel, _jit


def _add_rows(t, coeffs, arr, start, stride, sign):
    """``t += sign·Σ_j coeffs[j]·arr[start + j·stride : start + j·stride + len(t)]``: a combination of the
    rows of one step's block (every pass below is made of these)."""
    w = t.size
    for j in range(coeffs.size):
        a = sign * coeffs[j]
        if a != 0.0:
            src = arr[start + j * stride:start + j * stride + w]
            for b in range(w):
                t[b] += a * src[b]


def _axpy(t, a, v):
    """``t += a·v``."""
    if a != 0.0:
        for b in range(t.size):
            t[b] += a * v[b]


def simulate(A, B, initial, dist, tau, Lk, x_off, u_off, u, x):
    """``x ← X(u, τ)``: ``X_{k+1}[:, :L_k] = A X_k + B U_k`` (plus ``τ·dist_k`` on the mean), the basis
    functions born at ``k + 1`` entering at ``τ·initial``; ``X_0 = τ·initial[:, :L_0]``."""
    n = A.shape[0]
    N = Lk.size - 1
    L0 = Lk[0]
    for i in range(n):
        x[x_off[0] + i * L0:x_off[0] + (i + 1) * L0] = tau * initial[i, :L0]
    tmp = np.empty(Lk[N])
    for k in range(N):
        L, Ln = Lk[k], Lk[k + 1]
        t = tmp[:L]
        for i in range(n):
            t[:] = 0.0
            _add_rows(t, A[i], x, x_off[k], L, 1.0)
            _add_rows(t, B[i], u, u_off[k], L, 1.0)
            t[0] += tau * dist[k, i]
            row = x_off[k + 1] + i * Ln
            x[row:row + L] = t
            x[row + L:row + Ln] = tau * initial[i, L:Ln]


def outputs(gc, gd, grp_ptr, grp_idx, cone_of_group, cone_start, Lk, x_off, u_off, x, u, mean, body):
    """``mean[g] ← ȳ_g`` and the cone bodies ``r_g`` of ``c_g'X_k + d_g'U_k`` (``d`` absent at ``N``)."""
    N = Lk.size - 1
    tmp = np.empty(Lk[N])
    for k in range(N + 1):
        L = Lk[k]
        y = tmp[:L]  # the group's output on every basis function born by k
        for p in range(grp_ptr[k], grp_ptr[k + 1]):
            g = grp_idx[p]
            y[:] = 0.0
            _add_rows(y, gc[g], x, x_off[k], L, 1.0)
            if k < N:
                _add_rows(y, gd[g], u, u_off[k], L, 1.0)
            mean[g] = y[0]
            c = cone_of_group[g]
            if c >= 0:
                body[cone_start[c]:cone_start[c] + L - 1] = y[1:]


def output_terms(gc, gd, grp_ptr, grp_idx, cone_of_group, cone_start, Lk, x_off, u_off, mean_w, body_w,
                 qx, ru):
    """``(qx, ru) ←`` the linear terms on the states and inputs of ``Σ_g mean_w_g ȳ_g + body_w'r``."""
    n, m = gc.shape[1], gd.shape[1]
    N = Lk.size - 1
    qx[:] = 0.0
    ru[:] = 0.0
    tmp = np.empty(Lk[N])
    for k in range(N + 1):
        L = Lk[k]
        f = tmp[:L]  # the group's weights on its output's basis functions
        for p in range(grp_ptr[k], grp_ptr[k + 1]):
            g = grp_idx[p]
            c = cone_of_group[g]
            f[:] = 0.0
            f[0] = mean_w[g]
            if c >= 0:
                f[1:] = body_w[cone_start[c]:cone_start[c] + L - 1]
            for i in range(n):
                _axpy(qx[x_off[k] + i * L:x_off[k] + (i + 1) * L], gc[g, i], f)
            if k < N:
                for j in range(m):
                    _axpy(ru[u_off[k] + j * L:u_off[k] + (j + 1) * L], gd[g, j], f)


def adjoint(A, B, Lk, x_off, u_off, qx, ru, grad, lam):
    """``λ_N = qx_N``, ``λ_k = qx_k + A'λ_{k+1}[:, :L_k]`` and ``grad_k = ru_k + B'λ_{k+1}[:, :L_k]``."""
    n, m = B.shape
    N = Lk.size - 1
    lam[x_off[N]:x_off[N + 1]] = qx[x_off[N]:x_off[N + 1]]
    tmp = np.empty(Lk[N])
    for k in range(N - 1, -1, -1):
        L, Ln = Lk[k], Lk[k + 1]
        ox, ou = x_off[k], u_off[k]
        t = tmp[:L]
        for i in range(n):
            t[:] = qx[ox + i * L:ox + (i + 1) * L]
            _add_rows(t, A[:, i], lam, x_off[k + 1], Ln, 1.0)
            lam[ox + i * L:ox + (i + 1) * L] = t
        for j in range(m):
            t[:] = ru[ou + j * L:ou + (j + 1) * L]
            _add_rows(t, B[:, j], lam, x_off[k + 1], Ln, 1.0)
            grad[ou + j * L:ou + (j + 1) * L] = t


def _quad_step(Q, R, S, X, U, ox, ou, L, lo, hi, gx, gu, tmp):
    """``gx = Q X + S U``, ``gu = S'X + R U`` on the columns ``[lo, hi)`` of one step's blocks; returns
    ``Σ X∘gx + U∘gu`` over them."""
    n, m = S.shape
    J = 0.0
    t = tmp[:hi - lo]
    for i in range(n):
        t[:] = 0.0
        _add_rows(t, Q[i], X, ox + lo, L, 1.0)
        _add_rows(t, S[i], U, ou + lo, L, 1.0)
        gx[ox + i * L + lo:ox + i * L + hi] = t
        J += np.dot(t, X[ox + i * L + lo:ox + i * L + hi])
    for i in range(m):
        t[:] = 0.0
        _add_rows(t, S[:, i], X, ox + lo, L, 1.0)
        _add_rows(t, R[i], U, ou + lo, L, 1.0)
        gu[ou + i * L + lo:ou + i * L + hi] = t
        J += np.dot(t, U[ou + i * L + lo:ou + i * L + hi])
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
        qx[ox:ox + n * L] *= 2.0
        ru[ou:ou + m * L] *= 2.0
        for i in range(n):
            J += tau * q_lin[i] * x[ox + i * L]
            qx[ox + i * L] += tau * q_lin[i]
        for j in range(m):
            J += tau * r_lin[j] * u[ou + j * L]
            ru[ou + j * L] += tau * r_lin[j]
    L, ox = Lk[N], x_off[N]
    t = tmp[:L]
    for i in range(n):
        t[:] = 0.0
        _add_rows(t, Qf[i], x, ox, L, 1.0)
        J += np.dot(t, x[ox + i * L:ox + (i + 1) * L]) + tau * qf_lin[i] * x[ox + i * L]
        qx[ox + i * L:ox + (i + 1) * L] = 2.0 * t
        qx[ox + i * L] += tau * qf_lin[i]
    return J


def _mul(X, Y, transpose_x):
    """``X Y`` (or ``X'Y``) of small matrices by loops: numba compiles these far faster than its BLAS
    path, and at these sizes they run as fast."""
    if transpose_x:
        b, a = X.shape
    else:
        a, b = X.shape
    c = Y.shape[1]
    Z = np.zeros((a, c))
    for i in range(a):
        for k in range(b):
            x = X[k, i] if transpose_x else X[i, k]
            if x != 0.0:
                for j in range(c):
                    Z[i, j] += x * Y[k, j]
    return Z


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
    AB = np.zeros((n, n + m))
    for i in range(n):
        for j in range(n):
            AB[i, j] = A[i, j]
        for j in range(m):
            AB[i, n + j] = B[i, j]
    P = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (WN[i, j] + WN[j, i])
    Lc = np.zeros((m, m))
    eye = np.zeros((m, m))
    for i in range(m):
        eye[i, i] = 1.0
    G = np.zeros((m, m))
    Mux = np.zeros((m, n))
    IK = np.zeros((n + m, n))
    for i in range(n):
        IK[i, i] = 1.0
    Wk = np.zeros((n + m, n + m))
    replaced = 0
    for k in range(N - 1, -1, -1):
        for i in range(n + m):
            for j in range(n + m):
                Wk[i, j] = W[k, i, j]
        M = Wk + _mul(AB, _mul(P, AB, False), True)
        for r in range(row_ptr[k], row_ptr[k + 1]):
            w = row_w[r]
            for i in range(n + m):
                for j in range(n + m):
                    M[i, j] += w * row_vec[r, i] * row_vec[r, j]
        for i in range(m):
            for j in range(m):
                G[i, j] = 0.5 * (M[n + i, n + j] + M[n + j, n + i])
            for j in range(n):
                Mux[i, j] = M[n + i, j]
        replaced += _cholesky(G, Lc, 1e-14, 1e-8)
        Kk = _cholesky_solve(Lc, Mux)
        Gi = _cholesky_solve(Lc, eye)
        Ak = A - _mul(B, Kk, False)
        for i in range(m):
            for j in range(n):
                K[k, i, j] = Kk[i, j]
                IK[n + i, j] = -Kk[i, j]
            for j in range(m):
                Ginv[k, i, j] = Gi[i, j]
        for i in range(n):
            for j in range(n):
                Acl[k, i, j] = Ak[i, j]
        P = _mul(IK, _mul(Wk, IK, False), True) + _mul(Ak, _mul(P, Ak, False), True)
        for r in range(row_ptr[k], row_ptr[k + 1]):
            w = row_w[r]
            v = np.empty(n)
            for i in range(n):
                acc = row_vec[r, i]
                for j in range(m):
                    acc -= Kk[j, i] * row_vec[r, n + j]
                v[i] = acc
            for i in range(n):
                for j in range(n):
                    P[i, j] += w * v[i] * v[j]
        for i in range(n):
            for j in range(i + 1, n):
                s = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = s
                P[j, i] = s
    return replaced


def riccati_solve(A, B, K, Acl, Ginv, Lk, x_off, u_off, lo, cap, qx, ru, x, u, kff):
    """``argmin ½ Σ [x;u]'W[x;u] + Σ qx'x + ru'u`` with ``x = 0`` at each column's birth, for the
    columns ``[lo, min(L_k, cap))`` of every step (the factors of :func:`riccati_factor`); writes
    those columns of ``x`` and ``u``.  ``kff`` (``u``'s layout) is a work array."""
    n, m = B.shape
    N = Lk.size - 1
    top = max(min(Lk[N], cap) - lo, 0)
    p = np.zeros(n * top)  # the costate p_{k+1} on the columns alive at k + 1, row-major (n, w_{k+1})
    pn = np.zeros(n * top)
    g = np.zeros(m * top)
    t = np.empty(top)
    for i in range(n):
        p[i * top:(i + 1) * top] = qx[x_off[N] + i * Lk[N] + lo:x_off[N] + i * Lk[N] + lo + top]
    wp = top
    # backward: p_k = qx_k + A_cl'p_{k+1} − K'r_k, feedforwards G⁻¹(r_k + B'p_{k+1})
    for k in range(N - 1, -1, -1):
        L = Lk[k]
        w = max(min(L, cap) - lo, 0)
        ox, ou = x_off[k] + lo, u_off[k] + lo
        for j in range(m):
            gj = g[j * w:(j + 1) * w]
            gj[:] = ru[ou + j * L:ou + j * L + w]
            _add_rows(gj, B[:, j], p, 0, wp, 1.0)
        for j in range(m):
            tw = t[:w]
            tw[:] = 0.0
            _add_rows(tw, Ginv[k, j], g, 0, w, 1.0)
            kff[ou + j * L:ou + j * L + w] = tw
        for i in range(n):
            q = pn[i * w:(i + 1) * w]
            q[:] = qx[ox + i * L:ox + i * L + w]
            _add_rows(q, Acl[k, :, i], p, 0, wp, 1.0)
            _add_rows(q, K[k, :, i], ru, ou, L, -1.0)
        p, pn, wp = pn, p, w
    # forward: x_k from zero at birth, u_k = −K_k x_k − kff_k
    L0 = Lk[0]
    w0 = max(min(L0, cap) - lo, 0)
    for i in range(n):
        x[x_off[0] + i * L0 + lo:x_off[0] + i * L0 + lo + w0] = 0.0
    for k in range(N):
        L, Ln = Lk[k], Lk[k + 1]
        w, wn = max(min(L, cap) - lo, 0), max(min(Ln, cap) - lo, 0)
        ox, ou, on = x_off[k] + lo, u_off[k] + lo, x_off[k + 1] + lo
        tw = t[:w]
        for j in range(m):
            tw[:] = 0.0
            _add_rows(tw, K[k, j], x, ox, L, 1.0)
            u[ou + j * L:ou + j * L + w] = -tw - kff[ou + j * L:ou + j * L + w]
        for i in range(n):
            tw[:] = 0.0
            _add_rows(tw, A[i], x, ox, L, 1.0)
            _add_rows(tw, B[i], u, ou, L, 1.0)
            x[on + i * Ln:on + i * Ln + w] = tw
            x[on + i * Ln + w:on + i * Ln + wn] = 0.0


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


#: Compiled functions the kernels call (compiled with the first kernel): this module's own, and the
#: factorisation of :mod:`stochtp._kernels`.
_HELPERS = ("_axpy", "_add_rows", "_quad_step", "_mul")
_SHARED = ("_cholesky", "_cholesky_solve")


class _Kernel(Kernel):
    """A kernel of this module: its helpers are compiled before it."""

    @property
    def dispatcher(self):
        if self._dispatcher is None:
            jit = _jit()  # compiles stochtp._kernels' helpers
            module = globals()
            for name in _HELPERS:
                if not hasattr(module[name], "py_func"):
                    module[name] = jit(module[name])
            for name in _SHARED:
                module[name] = getattr(_kernels, name)
            self._dispatcher = jit(self.py_func)
        return self._dispatcher


_cholesky = _kernels._cholesky
_cholesky_solve = _kernels._cholesky_solve


simulate = _Kernel(simulate, writes=(9,))
outputs = _Kernel(outputs, writes=(11, 12))
output_terms = _Kernel(output_terms, writes=(11, 12))
adjoint = _Kernel(adjoint, writes=(7, 8))
cost_terms = _Kernel(cost_terms, writes=(16, 17))
riccati_factor = _Kernel(riccati_factor, writes=(7, 8, 9))
riccati_solve = _Kernel(riccati_solve, writes=(12, 13, 14))
add_hadamard_block = _Kernel(add_hadamard_block, writes=(0,))

#: Every kernel of the conic IPM (:func:`stochtp._kernels.ready` of these: whether its first solve compiles).
KERNELS = (simulate, outputs, output_terms, adjoint, cost_terms, riccati_factor, riccati_solve, add_hadamard_block)
