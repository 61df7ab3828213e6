"""The band linear algebra of the structured method: a square matrix stored by its band
(:class:`BandMatrix`) and the Newton system of one iterate (:class:`NewtonSystem`).

The closed loop forgets an output after a number of steps, so the Green's matrices of the method
vanish beyond a band from their diagonals; with the Newton system's unknowns interleaved per output
its matrix is a band matrix too, factored by LAPACK's ``gbtrf`` (or densely where the band is wide).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import LinAlgWarning, lu_factor, lu_solve
from scipy.linalg.lapack import dgbtrf, dgbtrs

from ..._kernels import newton_band

__all__ = ["BandMatrix", "NewtonSystem"]


class BandMatrix:
    """A square matrix that vanishes beyond ``band`` from its diagonal, stored by rows.

    ``rows[i, band + e]`` is its entry ``(i, i + e)`` (zero where ``i + e`` is outside).  Holds
    ``p·(2·band + 1)`` numbers instead of ``p²``; ``M @ x`` is one pass over them.

    Parameters
    ----------
    rows : ndarray
        The band by rows, shape ``(p, 2·band + 1)``; kept as the attribute ``rows`` (``p``,
        ``band`` and ``shape`` follow from its shape).

    Examples
    --------
    >>> import numpy as np
    >>> X = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 2.0]])
    >>> M = BandMatrix.from_dense(X, 1)
    >>> M @ np.ones(3), np.array_equal(M.toarray(), X)
    (array([3., 4., 3.]), True)
    """

    def __init__(self, rows: np.ndarray):
        self.rows = rows
        self.p = rows.shape[0]
        self.band = (rows.shape[1] - 1) // 2
        self.shape = (self.p, self.p)

    @classmethod
    def from_dense(cls, X: np.ndarray, band: int) -> BandMatrix:
        """Build the band of a dense matrix (its entries beyond ``band`` are dropped).

        Parameters
        ----------
        X : ndarray
            A square matrix, shape ``(p, p)``.
        band : int
            The offset from the diagonal beyond which entries are dropped.

        Returns
        -------
        BandMatrix
            The band of ``X``.
        """
        p = X.shape[0]
        rows = np.zeros((p, 2 * band + 1))
        for e in range(-band, band + 1):
            i = np.arange(max(0, -e), min(p, p - e))
            rows[i, band + e] = X[i, i + e]
        return cls(rows)

    def _shifted(self, x: np.ndarray) -> np.ndarray:
        """``S[i, band + e] = x[i + e]`` (zero outside), a read-only view of a padded copy."""
        b = self.band
        pad = np.zeros(self.p + 2 * b)
        pad[b:b + self.p] = x
        return np.lib.stride_tricks.as_strided(pad, shape=(self.p, 2 * b + 1), strides=(8, 8), writeable=False)

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", self.rows, self._shifted(np.asarray(x, dtype=float)))

    def scaled(self, factor: float) -> BandMatrix:
        """Return ``factor · M``.

        Parameters
        ----------
        factor : float
            The scalar factor.

        Returns
        -------
        BandMatrix
            The scaled matrix, of the same band.
        """
        return BandMatrix(self.rows * factor)

    def scale_columns(self, J: np.ndarray) -> BandMatrix:
        """Return ``M · diag(J)``.

        Parameters
        ----------
        J : ndarray
            The column factors, shape ``(p,)``.

        Returns
        -------
        BandMatrix
            The matrix with its columns scaled, of the same band.
        """
        return BandMatrix(self.rows * self._shifted(J))

    def toarray(self) -> np.ndarray:
        """Return the dense matrix.

        Returns
        -------
        ndarray
            Shape ``(p, p)``, zero beyond the band.
        """
        X = np.zeros((self.p, self.p))
        for e in range(-self.band, self.band + 1):
            i = np.arange(max(0, -e), min(self.p, self.p - e))
            X[i, i + e] = self.rows[i, self.band + e]
        return X



class NewtonSystem:
    """The Newton matrix of one iterate, factored once and solved for several right-hand sides.

    The matrix is ``[[I + diag(a) G, diag(r12) K], [diag(r21) G, diag(r22) K + diag(e2)]]`` with
    ``K = H diag(J) + diag(b)``, the rows ``fixed`` of its second block replaced by identity rows.

    ``G`` and ``H`` (symmetric) vanish beyond the offset ``band`` from their diagonals (the closed loop forgets an
    output: :meth:`~stochtp.transcribe.structured.StructuredProblem._green`), so with the unknowns interleaved per output,
    ``(dŝ_1, dθ_1, dŝ_2, …)``, the matrix is a band matrix of half-bandwidth ``2·band + 1``, its rows
    equilibrated before LAPACK's ``gbtrf`` factors it (:func:`~stochtp._kernels.newton_band`).  It is
    factored densely instead where that half-bandwidth is not below ``band_fraction`` of its order
    (:attr:`~stochtp.transcribe.structured.StructuredTuning.band_fraction`).

    Parameters
    ----------
    G, H : BandMatrix
        The Green's matrices of the means and of the variances (``H`` symmetric), of the same band.
    J : ndarray
        The column factors of ``H`` in ``K = H diag(J) + diag(b)``, shape ``(p,)``.
    band : int
        The band of ``G`` and ``H``.
    a, r12, r21, r22 : ndarray
        The row factors of the blocks, shape ``(p,)`` each.
    b : ndarray
        The diagonal of ``K`` added to ``H diag(J)``, shape ``(p,)``.
    e2 : ndarray
        The diagonal added to the second block row's second block, shape ``(p,)``.
    fixed : ndarray of bool
        The rows of the second block replaced by identity rows, shape ``(p,)``.
    buffer : ndarray, optional
        Storage for the band matrix, reused across iterates (the previous system's ``buffer``).
    band_fraction : float
        The matrix is factored densely where its half-bandwidth is not below this fraction of its
        order.
    """

    def __init__(self, G: BandMatrix, H: BandMatrix, J, band, a, r12, r21, r22, b, e2, fixed,
                 buffer: np.ndarray | None = None, *, band_fraction: float):
        p = G.p
        self.p = p
        half = 2 * band + 1
        self.banded = half < band_fraction * 2 * p
        if not self.banded:
            M = np.empty((2 * p, 2 * p))
            G, HJ = G.toarray(), H.toarray() * J[None, :]
            np.multiply(G, a[:, None], out=M[:p, :p])
            M[:p, :p][np.diag_indices(p)] += 1.0
            np.multiply(HJ, r12[:, None], out=M[:p, p:])
            M[:p, p:][np.diag_indices(p)] += r12 * b
            np.multiply(G, r21[:, None], out=M[p:, :p])
            np.multiply(HJ, r22[:, None], out=M[p:, p:])
            M[p:, p:][np.diag_indices(p)] += r22 * b + e2
            rows = p + np.flatnonzero(fixed)
            M[rows, :] = 0.0
            M[rows, rows] = 1.0
            with warnings.catch_warnings():
                # an ill-conditioned Newton system: a numerical failure of this run, not a warning
                warnings.simplefilter("error", LinAlgWarning)
                try:
                    self.lu = lu_factor(M, check_finite=False, overwrite_a=True)
                except LinAlgWarning as exc:
                    raise np.linalg.LinAlgError(str(exc)) from None
            return
        kl = ku = half
        ab, self.scale = newton_band(G.rows, H.rows, J, a, r12, r21, r22, b, e2, fixed, kl, ku,
                                     buffer if buffer is not None else np.empty((0, 0)).T)
        self.buffer = ab  # overwritten by its factors; free for the next iterate's matrix
        lu, piv, info = dgbtrf(ab, kl, ku, overwrite_ab=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular Newton system (gbtrf info {info})")
        self.lu, self.piv, self.kl, self.ku = lu, piv, kl, ku

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve the system for one right-hand side.

        Parameters
        ----------
        rhs : ndarray
            The right-hand side, shape ``(2p,)``, its two blocks stacked (not interleaved).

        Returns
        -------
        ndarray
            The solution ``(dŝ, dθ)``, shape ``(2p,)``, stacked the same way.
        """
        p = self.p
        if not self.banded:
            return lu_solve(self.lu, rhs, check_finite=False)
        y = np.empty(2 * p)
        y[0::2], y[1::2] = rhs[:p], rhs[p:]
        y *= self.scale
        x, info = dgbtrs(self.lu, self.kl, self.ku, y, self.piv)
        if info != 0:
            raise np.linalg.LinAlgError(f"band solve failed (gbtrs info {info})")
        return np.concatenate([x[0::2], x[1::2]])

