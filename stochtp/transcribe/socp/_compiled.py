"""The compiled inner loop of :meth:`~stochtp.transcribe.socp.kkt.KKT._phi_green` (numba, cached on disk)."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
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
