"""Compiled inner loops: the twin of :mod:`stochtp.lq` (the Riccati pass with joint per-step weights, the
closed-loop covariance recursion), the passes of the structured path (:mod:`~stochtp.transcribe.structured`)
and the mean's affine passes of every method (:mod:`~stochtp.transcribe.feedback`).

Each is a recursion over the steps of the horizon whose steps are a few small matrix products: in
Python every product is a call of a few microseconds, which at ``n = 10`` and ``N = 400`` was most of
an iterate's time.  The small products still go to BLAS through ``np.dot``.

numba compiles a kernel on its first call, not when this module is imported (numba itself is imported
then), and caches it on disk: the first process after installing compiles (several seconds, announced
once by a warning of the ``stochtp`` logger), every later one loads the cache (a few tenths of a second).  What makes a
compilation long is kept out of the kernels: an array assigned to a slice (numba compiles the
formatting of its shape-mismatch error, seconds on its own) is written element by element, and the
arguments a kernel only reads are passed as read-only C-contiguous arrays, so that each kernel is
compiled for one type signature whatever its callers hand it (a writeable and a read-only array are
two signatures to numba).
"""

from __future__ import annotations

import functools
import logging
import threading

import numpy as np

__all__ = ["weighted_riccati", "closed_loop_covariances", "green_pass", "newton_band", "backward_affine",
           "forward_affine", "Kernel", "KERNELS", "ready"]

_LOG = logging.getLogger("stochtp")


def _cholesky(G, L, eps, delta):
    """``G = L L'`` (lower) for a small symmetric ``G``, with Clarabel's dynamic regularisation: a pivot
    at or below ``eps`` times its diagonal entry (every digit of it lost) is replaced by ``delta`` times
    it (times the largest diagonal entry where that is not positive).  Returns how many pivots were
    replaced; with ``delta ≤ 0`` none is, and ``-1`` says that ``G`` is not positive definite to working
    precision."""
    m = G.shape[0]
    replaced = 0
    top = 1e-300
    for j in range(m):
        top = max(top, abs(G[j, j]))
    for j in range(m):
        s = G[j, j]
        own = G[j, j] if G[j, j] > 0.0 else top
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > eps * own:
            if not delta > 0.0:
                return -1
            s = delta * own
            replaced += 1
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            s = G[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return replaced


def _cholesky_solve(L, R):
    """``(L L')⁻¹ R`` by forward and back substitution (backward stable, unlike an explicit inverse)."""
    m, c = R.shape
    X = R.copy()
    for col in range(c):
        for i in range(m):
            s = X[i, col]
            for p in range(i):
                s -= L[i, p] * X[p, col]
            X[i, col] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = X[i, col]
            for p in range(i + 1, m):
                s -= L[p, i] * X[p, col]
            X[i, col] = s / L[i, i]
    return X


def _solve_spd(G, rhs):
    """``G⁻¹ rhs`` for a small symmetric ``G``: Cholesky, or LU with partial pivoting where ``G`` is
    not positive definite to working precision.  Returns ``(X, ok)``; ``ok`` is False if ``G`` is
    singular (a zero pivot)."""
    m = G.shape[0]
    L = np.zeros((m, m))
    if _cholesky(G, L, 0.0, 0.0) == 0:
        return _cholesky_solve(L, rhs), True
    X = rhs.copy()
    cols = X.shape[1]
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


def _trace_product(P, W):
    """``Σ_ij P_ij W_ij``, summed in the order of ``np.sum(P * W)``."""
    s = 0.0
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            s += P[i, j] * W[i, j]
    return s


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
    value = _trace_product(P, W[N])
    ABT = np.ascontiguousarray(AB.T)
    Guu = np.empty((m, m))
    Mux = np.empty((m, n))
    Mxu = np.empty((n, m))
    for k in range(N - 1, -1, -1):
        M = ABT @ (P @ AB)
        for i in range(n + m):
            for j in range(n + m):
                M[i, j] += Wk[k, i, j]
        for i in range(m):
            for j in range(m):
                Guu[i, j] = M[n + i, n + j]
                Gs[k, i, j] = M[n + i, n + j]
            for j in range(n):
                Mux[i, j] = M[n + i, j]
        Kk, ok = _solve_spd(Guu, Mux)
        if not ok:
            return K, Gs, value, k
        for i in range(m):
            for j in range(n):
                K[k, i, j] = Kk[i, j]
        for i in range(n):
            for j in range(m):
                Mxu[i, j] = M[i, n + j]
        T = Mxu @ Kk
        for i in range(n):
            for j in range(n):
                P[i, j] = M[i, j] - T[i, j]
        for i in range(n):
            for j in range(i + 1, n):
                s = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = s
                P[j, i] = s
        value += _trace_product(P, W[k])
    return K, Gs, value, -1


def closed_loop_covariances(Acl, W):
    """``Σ(0) = W(0)``, ``Σ(k + 1) = A_cl(k) Σ(k) A_cl(k)' + W(k + 1)``, kept symmetric."""
    N = Acl.shape[0]
    n = W.shape[1]
    Sig = np.empty((N + 1, n, n))
    for i in range(n):
        for j in range(n):
            Sig[0, i, j] = W[0, i, j]
    for k in range(N):
        S = Acl[k] @ Sig[k] @ Acl[k].T
        for i in range(n):
            for j in range(n):
                Sig[k + 1, i, j] = 0.5 * ((S[i, j] + W[k + 1, i, j]) + (S[j, i] + W[k + 1, j, i]))
    return Sig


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
    for i in range(R):
        for j in range(n):
            beta[N * R + i, j] = c[i, j]
    band = 0
    hi = R
    for step in range(N - 1, -1, -1):
        lo, nxt = step * R, step * R + R
        live = beta[nxt:nxt + hi]
        la = live @ B
        lb = live @ Acl[step]
        for i in range(live.shape[0]):
            for j in range(m):
                alpha[nxt + i, j] = la[i, j]
            for j in range(n):
                beta[nxt + i, j] = lb[i, j]
        for i in range(R):
            for j in range(m):
                alpha[lo + i, j] = d[i, j]
            for j in range(n):
                beta[lo + i, j] = chat[step, i, j]
        width = R + hi
        a_l = alpha[lo:lo + width]
        b_l = beta[lo:lo + width]
        block = (a_l @ G_inv[step]) @ a_l.T
        if with_spread:
            spread = (b_l @ Sig[step]) @ b_l.T
            for i in range(width):
                for j in range(width):
                    block[i, j] *= spread[i, j]
        band = max(band, width - 1)
        if width - 1 > cap:
            wider = max(width - 1, min(2 * cap, total))
            grown = np.zeros((total, 2 * wider + 1))
            for i in range(total):
                for j in range(2 * cap + 1):
                    grown[i, wider - cap + j] = store[i, j]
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


def newton_band(G_rows, H_rows, J, a, r12, r21, r22, b, e2, fixed, kl, ku, out):
    """The Newton matrix of :class:`~stochtp.transcribe.structured.linalg.NewtonSystem`, its unknowns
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
        for r in range(kl, ab.shape[0]):
            ab[r, cs] = 0.0
            ab[r, ct] = 0.0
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


def backward_affine(Acl, b, last):
    """``p(N) = last``, ``p(k) = A_cl(k)'(b(k) + p(k + 1)) + c(k)`` for ``b = (b(k), c(k))`` stacked as
    ``(2, N, n)``: the linear part of the mean's value function (:func:`~stochtp.transcribe.feedback._affine_backward`)."""
    N, n = Acl.shape[0], Acl.shape[1]
    p = np.empty((N + 1, n))
    for i in range(n):
        p[N, i] = last[i]
    for k in range(N - 1, -1, -1):
        for i in range(n):
            s = b[1, k, i]
            for j in range(n):
                s += Acl[k, j, i] * (b[0, k, j] + p[k + 1, j])
            p[k, i] = s
    return p


def forward_affine(Acl, offset, x0):
    """``x(0) = x0``, ``x(k + 1) = A_cl(k) x(k) + offset(k)``."""
    N, n = Acl.shape[0], Acl.shape[1]
    x = np.empty((N + 1, n))
    for i in range(n):
        x[0, i] = x0[i]
    for k in range(N):
        for i in range(n):
            s = offset[k, i]
            for j in range(n):
                s += Acl[k, i, j] * x[k, j]
            x[k + 1, i] = s
    return x


# --- compiled on first call ---------------------------------------------------------------------------

#: Compiled functions the kernels call (numba resolves them when it compiles a kernel).
_HELPERS = ("_cholesky", "_cholesky_solve", "_solve_spd", "_trace_product")

_LOCK = threading.Lock()
_JIT = None


def _announcer(listener_class):
    """A numba event listener (a subclass of ``listener_class``, numba's ``Listener``) that logs one
    warning, the first time in this process that numba compiles one of these kernels; numba loads them
    from its cache otherwise, and then sends no event."""

    class Announcer(listener_class):
        announced = False

        def on_start(self, event):
            dispatcher = event.data["dispatcher"]
            if self.announced or not str(getattr(dispatcher.py_func, "__module__", "")).startswith("stochtp."):
                return
            self.announced = True
            where = getattr(getattr(dispatcher, "stats", None), "cache_path", None)
            _LOG.warning("stochtp: numba is compiling stochtp's kernels, once after installing or upgrading "
                         "(several seconds)%s", f"; they are cached in {where}" if where else "")

        def on_end(self, event):
            pass

    return Announcer()


def _jit():
    """numba's ``njit(cache=True)``, numba imported and the helpers compiled-on-demand on first use."""
    global _JIT
    with _LOCK:
        if _JIT is None:
            from numba import njit  # only where a compiled kernel runs
            from numba.core import event

            event.register("numba:compile", _announcer(event.Listener))
            jit = njit(cache=True)
            module = globals()
            for name in _HELPERS:
                module[name] = jit(module[name])
            _JIT = jit
    return _JIT


def _read_only(a):
    """``a`` as a read-only C-contiguous array (a view where it already is C-contiguous)."""
    if not isinstance(a, np.ndarray):
        return a
    a = np.ascontiguousarray(a)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


class Kernel:
    """A kernel compiled by numba on its first call.

    Parameters
    ----------
    py_func : callable
        The kernel in Python (numba's dialect), as :attr:`py_func`.
    writes : sequence of int
        The positions of the arguments it writes into; every other array argument is read only and
        is handed over as a read-only C-contiguous array, one compiled signature for all callers.
    """

    def __init__(self, py_func, writes=()):
        self.py_func = py_func
        self.writes = frozenset(writes)
        self._dispatcher = None
        functools.update_wrapper(self, py_func)

    @property
    def dispatcher(self):
        """numba's dispatcher of the kernel (created, not compiled, on first access)."""
        if self._dispatcher is None:
            self._dispatcher = _jit()(self.py_func)
        return self._dispatcher

    def prepare(self, args: tuple) -> tuple:
        return tuple(a if i in self.writes else _read_only(a) for i, a in enumerate(args))

    def ready(self) -> bool:
        """Whether a call runs without compiling: the kernel is compiled in this process, or numba's
        disk cache holds it for the current source (numba's index of cached signatures is empty where
        the source changed).  A cache numba cannot read counts as not ready, which only makes
        ``auto`` predict the compilation's time."""
        dispatcher = self.dispatcher
        if dispatcher.signatures:
            return True
        try:
            return bool(dispatcher._cache._cache_file._load_index())
        except (AttributeError, OSError, EOFError, ValueError):
            return False

    def __call__(self, *args):
        return self.dispatcher(*self.prepare(args))

    def __repr__(self) -> str:
        return f"<stochtp kernel {self.py_func.__name__}>"


class _NewtonBand(Kernel):
    """:func:`newton_band`, whose buffer ``out`` is used only where it has the band's shape: any other
    is replaced by a Fortran-ordered one of a shape the band never has (its column count ``2p`` is
    even), so the kernel is compiled once, for a Fortran-ordered buffer."""

    def prepare(self, args: tuple) -> tuple:
        args = super().prepare(args)
        G_rows, kl, ku, out = args[0], args[10], args[11], args[12]
        if out.shape != (2 * kl + ku + 1, 2 * G_rows.shape[0]):
            args = args[:12] + (np.empty((2, 3), order="F"),)
        return args


weighted_riccati = Kernel(weighted_riccati)
closed_loop_covariances = Kernel(closed_loop_covariances)
green_pass = Kernel(green_pass)
newton_band = _NewtonBand(newton_band, writes=(12,))
backward_affine = Kernel(backward_affine)
forward_affine = Kernel(forward_affine)

#: Every kernel of this module (the reduced structured method runs all of them).
KERNELS = (weighted_riccati, closed_loop_covariances, green_pass, newton_band, backward_affine, forward_affine)


def ready(kernels=KERNELS) -> bool:
    """Whether every one of ``kernels`` runs without compiling (:meth:`Kernel.ready`)."""
    return all(k.ready() for k in kernels)
