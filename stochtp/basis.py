"""Orthogonal polynomial families of the Wiener–Askey scheme, orthonormalised.

Each :class:`Family` describes one *standard germ* ``ζ`` and the polynomials that
are orthonormal under its law:

========== ============================ =========================================
family      germ ζ                       polynomials (scipy.special)
========== ============================ =========================================
hermite     N(0, 1)                      probabilists' Hermite ``He_n``
legendre    U[-1, 1]                     Legendre ``P_n``
laguerre    Gamma(α + 1, 1)              generalised Laguerre ``L_n^(α)``
jacobi      (1-ζ)^α (1+ζ)^β on [-1, 1]    Jacobi ``P_n^(α, β)``
========== ============================ =========================================

stochtp works in the *orthonormal* basis ``ψ_n`` with positive leading
coefficient, so ``E[X] = x_0`` and ``V[X] = Σ_{n≥1} x_n²``.  The paper (and
PolyChaos.jl by default) uses *monic* polynomials of a germ on PolyChaos' standard
support (``U[0, 1]`` for the uniform, ``Beta`` on ``[0, 1]`` for the beta law),
e.g. ``φ_1 = ξ - 0.5``.  Both are orthogonal, hence ``ψ_n = φ_n / ‖φ_n‖`` and a
monic coefficient is the orthonormal one divided by ``sqrt(monic_norm(n))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from .errors import ProblemError

__all__ = ["Family", "family"]


@dataclass(frozen=True)
class Family:
    """One orthonormal polynomial family and its standard germ.

    Parameters
    ----------
    name : {"hermite", "legendre", "laguerre", "jacobi"}
    alpha, beta : float
        Shape parameters (``laguerre`` uses ``alpha``; ``jacobi`` both).

    Examples
    --------
    >>> import numpy as np
    >>> from stochtp.basis import family
    >>> h = family("hermite")
    >>> np.round(h.evaluate(2, np.array([0.0, 1.0])), 6)
    array([[ 1.      ,  0.      , -0.707107],
           [ 1.      ,  1.      ,  0.      ]])
    """

    name: str
    alpha: float = 0.0
    beta: float = 0.0

    def __post_init__(self):
        if self.name not in _FAMILIES:
            raise ProblemError(f"family: expected one of {sorted(_FAMILIES)}, got {self.name!r}")
        if self.name in ("laguerre", "jacobi") and not (np.isfinite(self.alpha) and self.alpha > -1):
            raise ProblemError(f"family {self.name!r}: alpha must be > -1, got {self.alpha}")
        if self.name == "jacobi" and not (np.isfinite(self.beta) and self.beta > -1):
            raise ProblemError(f"family 'jacobi': beta must be > -1, got {self.beta}")

    # -- the germ -------------------------------------------------------------------------------
    @cached_property
    def germ(self):
        """The germ's law as a frozen :mod:`scipy.stats` distribution."""
        from scipy import stats  # only where germs are drawn or mapped

        if self.name == "hermite":
            return stats.norm()
        if self.name == "legendre":
            return stats.uniform(loc=-1.0, scale=2.0)
        if self.name == "laguerre":
            return stats.gamma(self.alpha + 1.0)
        # weight (1-ζ)^α (1+ζ)^β  <=>  (1+ζ)/2 ~ Beta(β+1, α+1)
        return stats.beta(self.beta + 1.0, self.alpha + 1.0, loc=-1.0, scale=2.0)

    @property
    def support(self) -> tuple[float, float]:
        """The interval the germ takes its values in."""
        return _SUPPORTS[self.name]

    def sample(self, size, rng: np.random.Generator) -> np.ndarray:
        """Draw germ values ``ζ`` of the given size."""
        return self.germ.rvs(size=size, random_state=rng)

    # -- polynomials ----------------------------------------------------------------------------
    def _squared_norm(self, n: np.ndarray) -> np.ndarray:
        """``E[p_n(ζ)²]`` of scipy's (non-normalised) polynomial ``p_n``."""
        n = np.asarray(n, dtype=float)
        if self.name == "hermite":
            return special.factorial(n)
        if self.name == "legendre":
            return 1.0 / (2.0 * n + 1.0)
        a, b = self.alpha, self.beta
        if self.name == "laguerre":
            return np.exp(special.gammaln(n + a + 1.0) - special.gammaln(n + 1.0) - special.gammaln(a + 1.0))
        log_h = lambda k: ((a + b + 1.0) * np.log(2.0) - np.log(2.0 * k + a + b + 1.0)  # noqa: E731
                           + special.gammaln(k + a + 1.0) + special.gammaln(k + b + 1.0)
                           - special.gammaln(k + a + b + 1.0) - special.gammaln(k + 1.0))
        # n = 0 with a + b = -1 needs the limit form of h_0
        h0 = (a + b + 1.0) * np.log(2.0) + special.betaln(a + 1.0, b + 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(n == 0, 0.0, log_h(np.maximum(n, 1.0)) - h0)
        return np.exp(out)

    def _log_abs_leading(self, n: np.ndarray) -> np.ndarray:
        """log |leading coefficient| of scipy's ``p_n`` in the germ variable ζ."""
        n = np.asarray(n, dtype=float)
        if self.name == "hermite":
            return np.zeros_like(n)
        if self.name == "legendre":
            return special.gammaln(2 * n + 1) - n * np.log(2.0) - 2 * special.gammaln(n + 1)
        if self.name == "laguerre":
            return -special.gammaln(n + 1)
        a, b = self.alpha, self.beta
        return (special.gammaln(2 * n + a + b + 1) - n * np.log(2.0) - special.gammaln(n + 1)
                - special.gammaln(n + a + b + 1))

    def _raw(self, n: int, z: np.ndarray) -> np.ndarray:
        if self.name == "hermite":
            return special.eval_hermitenorm(n, z)
        if self.name == "legendre":
            return special.eval_legendre(n, z)
        if self.name == "laguerre":
            return special.eval_genlaguerre(n, self.alpha, z)
        return special.eval_jacobi(n, self.alpha, self.beta, z)

    def _sign(self, n: int) -> float:
        # scipy's Laguerre polynomials have leading coefficient (-1)^n / n!
        return (-1.0) ** n if self.name == "laguerre" else 1.0

    def evaluate(self, degree: int, z: ArrayLike) -> np.ndarray:
        """Orthonormal polynomials ``ψ_0..ψ_degree`` at ``z``; shape ``z.shape + (degree+1,)``."""
        z = np.asarray(z, dtype=float)
        n = np.arange(degree + 1)
        scale = np.array([self._sign(k) for k in n]) / np.sqrt(self._squared_norm(n))
        return np.stack([self._raw(int(k), z) for k in n], axis=-1) * scale

    def quadrature(self, points: int) -> tuple[np.ndarray, np.ndarray]:
        """Gauss quadrature of the germ's law: nodes and weights summing to one."""
        if self.name == "hermite":
            x, w = special.roots_hermitenorm(points)
        elif self.name == "legendre":
            x, w = special.roots_legendre(points)
        elif self.name == "laguerre":
            x, w = special.roots_genlaguerre(points, self.alpha)
        else:
            x, w = special.roots_jacobi(points, self.alpha, self.beta)
        return x, w / w.sum()

    # -- the paper's monic convention -----------------------------------------------------------
    @property
    def paper_germ_scale(self) -> float:
        """``dζ/dξ`` between stochtp's germ ζ and PolyChaos' standard germ ξ."""
        # PolyChaos uses U[0, 1] (ζ = 2ξ - 1); the others share their germ with stochtp.
        return 2.0 if self.name == "legendre" else 1.0

    def monic_norm(self, n: ArrayLike) -> np.ndarray:
        """``⟨φ_n, φ_n⟩`` of the monic polynomial of degree n in PolyChaos' germ variable."""
        n = np.asarray(n, dtype=float)
        log_lead = (self._log_abs_leading(n) - 0.5 * np.log(self._squared_norm(n))
                    + n * np.log(self.paper_germ_scale))
        return np.exp(-2.0 * log_lead)

    def to_spec(self) -> dict:
        spec = {"family": self.name}
        if self.name in ("laguerre", "jacobi"):
            spec["alpha"] = float(self.alpha)
        if self.name == "jacobi":
            spec["beta"] = float(self.beta)
        return spec


_FAMILIES = ("hermite", "legendre", "laguerre", "jacobi")
_SUPPORTS = {"hermite": (-np.inf, np.inf), "legendre": (-1.0, 1.0), "laguerre": (0.0, np.inf), "jacobi": (-1.0, 1.0)}


def family(name: str, alpha: float = 0.0, beta: float = 0.0) -> Family:
    """Return the :class:`Family` called ``name`` (case-insensitive)."""
    if not isinstance(name, str):
        raise ProblemError(f"family: expected a string, got {type(name).__name__}")
    return Family(name.lower(), float(alpha), float(beta))
