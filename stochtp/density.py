"""Exact densities of scalar polynomial chaos expansions.

A scalar output of a stochtp solution is ``Y = m + Σ_j Σ_d a_{j,d} ψ_d(ζ_j)`` with
independent standard germs ``ζ_j``.  When every germ enters with degree one, ``Y`` is a
sum of independent scaled germs (Gaussian, uniform, beta, gamma …) and its law is exact:

============================== ===========================================================
case                            method (``ScalarChaos.method``)
============================== ===========================================================
only Gaussian germs             ``"normal"``: closed form
one germ                        ``"germ"``: the germ's scaled :mod:`scipy.stats` law
one uniform germ + Gaussians    ``"uniform+normal"``: closed-form convolution with normal CDFs
≤ 8 uniform germs               ``"uniform-sum"``: closed-form piecewise polynomial
                                (inclusion–exclusion over the corners of the box)
anything else of degree one     ``"inversion"``: the product of the germs' characteristic
                                functions inverted by its Fourier series on a window that
                                holds the support (the trapezoidal rule on the Gil-Pelaez /
                                inversion integrals; by Poisson summation its only errors
                                are the mass outside the window and the truncated series,
                                both kept below 1e-8 of the peak)
============================== ===========================================================

A chaos of degree > 1 in a single germ is still exact (``"roots"``: the change of
variables over the real roots of ``p(ζ) = y``).  Several germs with a degree > 1 fall
back to an **approximation**: a Gaussian kernel density estimate
(:class:`scipy.stats.gaussian_kde`) of 20 000 draws of the chaos (``"kde"``), flagged by
``ScalarChaos.exact == False`` and a :class:`DensityApproximationWarning`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property
from math import factorial

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from .basis import Family
from .errors import ProblemError

__all__ = ["ScalarChaos", "DensityApproximationWarning", "chaos_pdf", "pdf", "cdf", "probability",
           "METHODS"]

#: The exact methods and the approximation, in the order they are tried.
#: Gauss–Legendre rule on [-1, 1] for averages over a uniform part narrower than the Gaussian one
#: (exact to ~1e-15 for the smooth integrands φ and Φ over an interval of at most two std).
_GL_NODES = np.polynomial.legendre.leggauss(20)

METHODS = ("normal", "germ", "uniform+normal", "uniform-sum", "inversion", "roots", "kde")

_KDE_DRAWS = 20_000
_MAX_SERIES = 1 << 18  # terms of the Fourier series before giving up on the accuracy target
_DIRECT_LIMIT = 2_000_000  # terms × points above which the series is summed by FFT
_REL_TOL = 1e-8  # target of the inversion relative to the peak (the tests ask 1e-6)


class DensityApproximationWarning(UserWarning):
    """A density that is not exact.

    It is a kernel density estimate, or an inversion that did not reach its accuracy target.
    """


@dataclass(frozen=True, eq=False)
class ScalarChaos:
    """A scalar chaos ``Y = mean + Σ_j Σ_d coefficients[j][d-1] ψ_d(ζ_j)`` with independent germs.

    Parameters
    ----------
    mean : float
        The constant term, the mean of ``Y``.
    families : sequence of Family
        The law of each germ ``ζ_j``.
    coefficients : sequence of array_like
        Per germ, the coefficients on its orthonormal ``ψ_1, ψ_2, …``.

    Examples
    --------
    ``U[-1, 1] + N(0, 0.5²)`` (the Legendre ``ψ_1 = √3 ζ``):

    >>> import numpy as np
    >>> from stochtp.basis import family
    >>> from stochtp.density import ScalarChaos
    >>> y = ScalarChaos(0.0, (family("legendre"), family("hermite")), ([1 / np.sqrt(3)], [0.5]))
    >>> y.method, round(float(y.cdf(0.0)), 12), round(y.probability(-1, 1), 6)
    ('uniform+normal', 0.5, 0.800532)
    """

    mean: float
    families: tuple = ()
    coefficients: tuple = ()
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        fams, coefs = tuple(self.families), tuple(np.atleast_1d(np.asarray(c, dtype=float))
                                                   for c in self.coefficients)
        if len(fams) != len(coefs):
            raise ProblemError(f"coefficients: expected one coefficient vector per germ "
                               f"({len(fams)}), got {len(coefs)}")
        if not all(isinstance(f, Family) for f in fams):
            raise ProblemError("families: expected stochtp.basis.Family objects")
        if not np.isfinite(self.mean) or not all(np.all(np.isfinite(c)) for c in coefs):
            raise ProblemError("ScalarChaos: mean and coefficients must be finite")
        object.__setattr__(self, "mean", float(self.mean))
        object.__setattr__(self, "families", fams)
        object.__setattr__(self, "coefficients", coefs)

    # -- moments -----------------------------------------------------------------------------
    @property
    def variance(self) -> float:
        """The variance of ``Y``, the sum of the squared coefficients."""
        return float(sum(np.sum(c ** 2) for c in self.coefficients))

    @property
    def std(self) -> float:
        """The standard deviation of ``Y``."""
        return float(np.sqrt(self.variance))

    @cached_property
    def _terms(self) -> list[tuple[Family, np.ndarray]]:
        """Germs that enter (nonzero coefficients), trailing zero degrees dropped."""
        out = []
        for f, c in zip(self.families, self.coefficients, strict=True):
            nz = np.flatnonzero(c)
            if nz.size:
                out.append((f, c[:nz[-1] + 1]))
        return out

    @property
    def degree(self) -> int:
        """Largest degree with a nonzero coefficient (0 for a constant)."""
        return max((c.size for _, c in self._terms), default=0)

    @property
    def is_affine(self) -> bool:
        """Whether every germ enters with degree one (a sum of independent scaled germs)."""
        return self.degree <= 1

    # -- method selection --------------------------------------------------------------------
    @cached_property
    def _split(self) -> tuple[float, list[tuple[Family, float]]]:
        """Variance of the Gaussian part and the non-Gaussian degree-one terms ``(family, a)``."""
        s2, other = 0.0, []
        for f, c in self._terms:
            if f.name == "hermite":
                s2 += float(c[0] ** 2)
            else:
                other.append((f, float(c[0])))
        return s2, other

    @cached_property
    def method(self) -> str:
        """How the density is computed (see the module docstring)."""
        if not self._terms:
            return "constant"
        if not self.is_affine:
            return "roots" if len(self._terms) == 1 else "kde"
        s2, other = self._split
        if not other:
            return "normal"
        if len(self._terms) == 1:
            return "germ"
        if len(other) == 1 and other[0][0].name == "legendre":
            return "uniform+normal"
        if s2 == 0 and len(other) <= 8 and all(f.name == "legendre" for f, _ in other):
            return "uniform-sum"
        return "inversion"

    @property
    def exact(self) -> bool:
        """``False`` when the density is the kernel density estimate (or a capped inversion)."""
        if self.method == "kde":
            return False
        if self.method == "inversion":
            return self._series()["converged"]
        return True

    # -- sampling and characteristic function ------------------------------------------------
    def sample(self, size: int, seed: int | np.random.Generator | None = None) -> np.ndarray:
        """Draw ``Y`` through its germs.

        Parameters
        ----------
        size : int
            The number of draws.
        seed : int or numpy.random.Generator, optional
            The seed of the draws (or the generator to draw with); fresh entropy when omitted.

        Returns
        -------
        numpy.ndarray
            ``size`` independent draws of ``Y``.
        """
        rng = np.random.default_rng(seed)
        out = np.full(size, self.mean)
        for f, c in self._terms:
            z = f.sample(size, rng)
            out += f.evaluate(c.size, z)[:, 1:] @ c
        return out

    def characteristic_function(self, t: ArrayLike) -> np.ndarray:
        """Evaluate the characteristic function ``E[exp(i t Y)]`` (degree-one chaos only).

        Parameters
        ----------
        t : array_like
            The arguments.

        Returns
        -------
        numpy.ndarray
            Complex values, of the shape of ``t``.

        Raises
        ------
        ProblemError
            The chaos is of degree above one.
        """
        self._require_affine("characteristic_function")
        t = np.asarray(t, dtype=float)
        out = np.exp(1j * t * self.mean)
        for f, c in self._terms:
            out = out * _term_cf(f, c[0], t)
        return out

    def _require_affine(self, what):
        if not self.is_affine:
            raise ProblemError(f"{what}: defined here for degree-one chaos only (degree {self.degree})")

    # -- density and distribution --------------------------------------------------------------
    def pdf(self, x: ArrayLike, *, method: str | None = None) -> np.ndarray:
        """Evaluate the density at ``x``.

        Parameters
        ----------
        x : array_like
            The points.
        method : str, optional
            Force ``"inversion"`` (degree-one chaos) or ``"kde"``; by default the exact
            closed form when there is one (see :attr:`method`).

        Returns
        -------
        numpy.ndarray
            The density, of the shape of ``x``.
        """
        from scipy import stats  # only where a density is computed

        x = np.asarray(x, dtype=float)
        m = self._pick(method)
        if m == "normal":
            return stats.norm.pdf(x, self.mean, self.std)
        if m == "germ":
            f, a = self._split[1][0]
            return _term_law_pdf(f, a, x - self.mean)
        if m == "uniform+normal":
            s, h = self._uniform_normal()
            y = x - self.mean
            if h < s:  # Φ(b) - Φ(a) cancels for a narrow uniform part: average φ over [y-h, y+h]
                t, w = _GL_NODES
                return (stats.norm.pdf((y[..., None] + h * t) / s) @ w) / (2 * s)
            # upper tail through the survival function, so that no difference of values near 1 is taken
            a, b = (np.abs(y) - h) / s, (np.abs(y) + h) / s
            return (special.ndtr(-a) - special.ndtr(-b)) / (2 * h)
        if m == "uniform-sum":
            return self._uniform_sum(x, cumulative=False)
        if m == "inversion":
            return self._inversion(x, cumulative=False)
        if m == "roots":
            return self._roots(x, cumulative=False)
        return self._kde().evaluate(x.ravel()).reshape(x.shape)

    def cdf(self, x: ArrayLike, *, method: str | None = None) -> np.ndarray:
        """Evaluate the distribution function ``P[Y ≤ x]``.

        Parameters
        ----------
        x : array_like
            The points.
        method : str, optional
            Force ``"inversion"`` (degree-one chaos) or ``"kde"``; by default the exact
            closed form when there is one (see :attr:`method`).

        Returns
        -------
        numpy.ndarray
            ``P[Y ≤ x]``, of the shape of ``x`` (a step for a constant).
        """
        from scipy import stats

        x = np.asarray(x, dtype=float)
        if self.method == "constant":
            return (x >= self.mean).astype(float)
        m = self._pick(method)
        if m == "normal":
            return stats.norm.cdf(x, self.mean, self.std)
        if m == "germ":
            f, a = self._split[1][0]
            return _term_law_cdf(f, a, x - self.mean)
        if m == "uniform+normal":
            s, h = self._uniform_normal()
            y = x - self.mean
            if h < s:  # average Φ over [y-h, y+h] (the closed form below cancels for small h)
                t, w = _GL_NODES
                return np.clip((special.ndtr((y[..., None] + h * t) / s) @ w) / 2, 0.0, 1.0)
            G = lambda z: z * special.ndtr(z) + stats.norm.pdf(z)  # noqa: E731  (∫Φ = zΦ + φ)
            return np.clip(s / (2 * h) * (G((y + h) / s) - G((y - h) / s)), 0.0, 1.0)
        if m == "uniform-sum":
            return np.clip(self._uniform_sum(x, cumulative=True), 0.0, 1.0)
        if m == "inversion":
            return np.clip(self._inversion(x, cumulative=True), 0.0, 1.0)
        if m == "roots":
            return self._roots(x, cumulative=True)
        kde = self._kde()
        return np.array([kde.integrate_box_1d(-np.inf, v) for v in x.ravel()]).reshape(x.shape)

    def probability(self, lower: float | None = None, upper: float | None = None, *,
                    method: str | None = None) -> float:
        """Compute ``P[lower ≤ Y ≤ upper]`` (an indicator for a constant).

        Parameters
        ----------
        lower : float, optional
            The lower bound; minus infinity when omitted.
        upper : float, optional
            The upper bound; infinity when omitted.
        method : str, optional
            Force ``"inversion"`` (degree-one chaos) or ``"kde"``; by default the exact
            closed form when there is one (see :attr:`method`).

        Returns
        -------
        float
            The probability, in [0, 1].

        Raises
        ------
        ProblemError
            Neither bound is given, or ``lower > upper``.
        """
        if lower is None and upper is None:
            raise ProblemError("probability: give lower=, upper= or both")
        if lower is not None and upper is not None and not float(lower) <= float(upper):
            raise ProblemError(f"probability: expected lower ≤ upper, got {lower} > {upper}")
        if self.method == "constant":
            inside = (lower is None or self.mean >= float(lower)) and (upper is None or self.mean <= float(upper))
            return float(inside)
        hi = 1.0 if upper is None else float(self.cdf(float(upper), method=method))
        lo = 0.0 if lower is None else float(self.cdf(float(lower), method=method))
        return float(min(max(hi - lo, 0.0), 1.0))

    def _pick(self, method: str | None) -> str:
        if self.method == "constant":
            raise ProblemError("the chaos is deterministic (zero variance): it has no density")
        if method is None:
            m = self.method
        elif method == "inversion":
            self._require_affine("method='inversion'")
            m = method
        elif method == "kde" or method == self.method:
            m = method
        else:
            raise ProblemError(f"method: expected None, 'inversion', 'kde' or {self.method!r}, got {method!r}")
        if m == "kde" and "kde_warned" not in self._cache:
            warnings.warn("density of a chaos of degree > 1 in several germs: a Gaussian kernel density "
                          f"estimate of {_KDE_DRAWS} draws is used (not exact)", DensityApproximationWarning,
                          stacklevel=3)
            self._cache["kde_warned"] = True
        return m

    # -- the individual methods ------------------------------------------------------------------
    def _uniform_normal(self) -> tuple[float, float]:
        s2, other = self._split
        return float(np.sqrt(s2)), abs(other[0][1]) * np.sqrt(3.0)

    def _uniform_sum(self, x: np.ndarray, cumulative: bool) -> np.ndarray:
        """``Σ U[-h_j, h_j]``: ``f = Σ_ε (Πε) (x + ε·h)_+^{n-1} / ((n-1)! Π 2h_j)``."""
        h = np.array([abs(a) * np.sqrt(3.0) for _, a in self._split[1]])
        n = h.size
        y = (x - self.mean)[..., None]
        signs = np.array(np.meshgrid(*[[1.0, -1.0]] * n, indexing="ij")).reshape(n, -1).T  # (2^n, n)
        shifts = signs @ h
        weight = np.prod(signs, axis=1)
        p = n if cumulative else n - 1
        base = np.maximum(y + shifts, 0.0)
        terms = base ** p if p > 0 else (y + shifts > 0).astype(float)
        out = (terms @ weight) / (factorial(p) * np.prod(2 * h))
        span = h.sum()
        yv = x - self.mean
        if cumulative:
            return np.where(yv <= -span, 0.0, np.where(yv >= span, 1.0, out))
        return np.where(np.abs(yv) >= span, 0.0, np.maximum(out, 0.0))

    def _window(self) -> tuple[float, float]:
        """Half-width ``R`` around the mean that holds the support (up to 1e-15 of the mass)."""
        s2, other = self._split
        R = 12.0 * np.sqrt(s2)
        for f, a in other:
            g = f.germ
            mu, sd = g.mean(), g.std()
            lo, hi = g.support()
            lo = lo if np.isfinite(lo) else g.ppf(1e-16)
            hi = hi if np.isfinite(hi) else g.isf(1e-16)
            R += abs(a) / sd * max(mu - lo, hi - mu)
        return float(R), 2.2 * float(R)

    def _series(self) -> dict:
        """The Fourier series of the density on the window: ``h``, ``φ(nh)``, ``n = 0..M``."""
        if "series" in self._cache:
            return self._cache["series"]
        R, P = self._window()
        h = 2 * np.pi / P
        tol = _REL_TOL * 0.25 / self.std * np.pi  # absolute tolerance on the tail ∫|φ|
        centred = ScalarChaos(0.0, self.families, self.coefficients)
        blocks, M, converged = [], 0, False
        block = 1024
        while M < _MAX_SERIES:
            n = np.arange(M, M + block)
            phi = centred.characteristic_function(n * h)
            blocks.append(phi)
            M += block
            T = M * h
            # tail of ∫|φ| beyond T: bounded by T·max|φ| over the last half for decays ≥ t^-2
            half = np.abs(np.concatenate(blocks)[M // 2:]).max()
            if half * T < tol:
                converged = True
                break
            block *= 2
        phi = np.concatenate(blocks)
        if not converged:
            warnings.warn(f"characteristic-function inversion stopped at {M} terms before reaching the "
                          f"accuracy target {_REL_TOL:g} of the peak", DensityApproximationWarning,
                          stacklevel=4)
        # drop the negligible tail
        big = np.flatnonzero(np.abs(phi) > tol * 1e-3 / max(T, 1.0))
        last = int(big[-1]) + 1 if big.size else 1
        out = {"h": h, "phi": phi[:last], "R": R, "P": P, "converged": converged}
        self._cache["series"] = out
        return out

    def _inversion(self, x: np.ndarray, cumulative: bool) -> np.ndarray:
        s = self._series()
        h, phi, R, P = s["h"], s["phi"], s["R"], s["P"]
        y = (x - self.mean).ravel()
        lo = -P / 2
        if phi.size * y.size > _DIRECT_LIMIT:
            out = self._inversion_grid(cumulative)(y)
        else:
            n = np.arange(1, phi.size)
            out = np.empty(y.size)
            chunk = max(1, int(4e6 // max(phi.size, 1)))
            for i in range(0, y.size, chunk):
                yy = y[i:i + chunk, None]
                if cumulative:
                    # ∫_{lo}^{y} of the periodised density, term by term
                    e = (np.exp(-1j * n * h * yy) - np.exp(-1j * n * h * lo)) / (-1j * n * h)
                    out[i:i + chunk] = h / np.pi * ((yy[:, 0] - lo) / 2 + np.real(e @ phi[1:]))
                else:
                    out[i:i + chunk] = h / np.pi * (0.5 + np.real(np.exp(-1j * n * h * yy) @ phi[1:]))
        out = out.reshape(np.shape(x))
        yv = np.reshape(y, np.shape(x))
        if cumulative:
            return np.where(yv <= -R, 0.0, np.where(yv >= R, 1.0, out))
        return np.where(np.abs(yv) >= R, 0.0, np.maximum(out, 0.0))

    def _inversion_grid(self, cumulative: bool):
        """The series summed by FFT on a grid 16× finer than its shortest wave, interpolated by a
        cubic spline (used when the direct sum would be large)."""
        key = "grid_cdf" if cumulative else "grid_pdf"
        if key in self._cache:
            return self._cache[key]
        s = self._series()
        h, phi, P = s["h"], s["phi"], s["P"]
        M = phi.size
        nfft = 1 << int(np.ceil(np.log2(16 * M)))
        lo = -P / 2
        n = np.arange(1, M)
        c = np.zeros(nfft, dtype=complex)
        grid = lo + np.arange(nfft) * (P / nfft)
        if cumulative:
            c[1:M] = phi[1:] * np.exp(-1j * n * h * lo) / (-1j * n * h)
            const = np.real(np.sum(c[1:M]))
            vals = h / np.pi * ((grid - lo) / 2 + np.real(np.fft.fft(c)) - const)
        else:
            c[1:M] = phi[1:] * np.exp(-1j * n * h * lo)
            vals = h / np.pi * (0.5 + np.real(np.fft.fft(c)))
        from scipy import interpolate

        spline = interpolate.CubicSpline(grid, vals)
        self._cache[key] = spline
        return spline

    @cached_property
    def _poly(self):
        f, c = self._terms[0]
        d = c.size
        nodes, _ = f.quadrature(d + 1)
        vals = f.evaluate(d, nodes) @ np.concatenate([[0.0], c])
        return f, np.polynomial.Polynomial(np.polynomial.polynomial.polyfit(nodes, vals, d))

    def _roots(self, x: np.ndarray, cumulative: bool) -> np.ndarray:
        """One germ, any degree: ``f(y) = Σ_{p(z)=y} f_ζ(z)/|p'(z)|``; ``F`` sums the germ's mass
        over the intervals between the real roots where ``p ≤ y`` (the sign alternates)."""
        f, p = self._poly
        dp = p.deriv()
        g = f.germ
        lo, hi = (float(v) for v in g.support())
        y = (x - self.mean).ravel()
        c = p.coef
        d = c.size - 1
        # roots of p(z) - y for every y at once: eigenvalues of the stacked companion matrices
        comp = np.zeros((y.size, d, d))
        comp[:, 1:, :-1] = np.eye(d - 1)
        shifted = np.tile(c[:-1], (y.size, 1))
        shifted[:, 0] -= y
        comp[:, :, -1] = -shifted / c[-1]
        r = np.linalg.eigvals(comp)
        real = np.abs(r.imag) <= 1e-9 * (1 + np.abs(r.real))
        rr = np.where(real, r.real, np.nan)
        rr = np.where((rr > lo) & (rr < hi), rr, np.nan)
        rr = np.sort(rr, axis=1)  # NaN (no root) last
        valid = np.isfinite(rr)
        if not cumulative:
            safe = np.where(valid, rr, 0.0)
            dens = np.where(valid, g.pdf(safe) / np.abs(np.where(valid, dp(safe), 1.0)), 0.0)
            return dens.sum(axis=1).reshape(x.shape)
        first = np.where(valid[:, 0], rr[:, 0], hi)
        if np.isfinite(lo):
            pt = np.where(np.isfinite(first), (lo + first) / 2, lo + 1.0)
        else:
            pt = np.where(np.isfinite(first), first - 1.0, 0.0)
        below = p(pt) <= y  # p ≤ y on the first interval
        edges = np.concatenate([np.zeros((y.size, 1)), np.where(valid, g.cdf(np.where(valid, rr, 0.0)), 1.0),
                                np.ones((y.size, 1))], axis=1)
        mass = np.diff(edges, axis=1)  # (S, d + 1), zero after the last root
        parity = (np.arange(d + 1)[None, :] % 2 == 0)
        take = np.where(below[:, None], parity, ~parity)
        return np.sum(mass * take, axis=1).reshape(x.shape)

    def _kde(self):
        if "kde" not in self._cache:
            from scipy import stats

            self._cache["kde"] = stats.gaussian_kde(self.sample(_KDE_DRAWS, seed=0))
        return self._cache["kde"]


# --- one scaled germ a·ψ_1(ζ) = a (ζ - μ_ζ) / σ_ζ ---------------------------------------------

def _germ_cf(f: Family, u: np.ndarray) -> np.ndarray:
    """Characteristic function of the standard germ ``ζ`` of ``f``."""
    if f.name == "hermite":
        return np.exp(-0.5 * u ** 2) + 0j
    if f.name == "legendre":
        return np.sinc(u / np.pi) + 0j
    if f.name == "laguerre":
        return (1.0 - 1j * u) ** (-(f.alpha + 1.0))
    # ζ = 2B - 1 with B ~ Beta(β+1, α+1): φ_B(v) = M(p, p+q, iv) (Kummer)
    p, q = f.beta + 1.0, f.alpha + 1.0
    return np.exp(-1j * u) * special.hyp1f1(p, p + q, 2j * u)


def _term_cf(f: Family, a: float, t: np.ndarray) -> np.ndarray:
    g = f.germ
    mu, sd = g.mean(), g.std()
    return np.exp(-1j * t * a * mu / sd) * _germ_cf(f, t * a / sd)


def _term_law_pdf(f: Family, a: float, y: np.ndarray) -> np.ndarray:
    g = f.germ
    mu, sd = g.mean(), g.std()
    return g.pdf(mu + y * sd / a) * sd / abs(a)


def _term_law_cdf(f: Family, a: float, y: np.ndarray) -> np.ndarray:
    g = f.germ
    mu, sd = g.mean(), g.std()
    z = mu + y * sd / a
    return g.cdf(z) if a > 0 else g.sf(z)


# --- front doors ---------------------------------------------------------------------------------

def _as_chaos(dist) -> ScalarChaos:
    if isinstance(dist, ScalarChaos):
        return dist
    fam = getattr(dist, "family", None)
    coefs = getattr(dist, "coefficients", None)
    if coefs is None:
        raise ProblemError(f"expected a ScalarChaos or a stochtp distribution, got {type(dist).__name__}")
    coefs = np.asarray(coefs, dtype=float)
    if fam is None or coefs.size < 2:
        return ScalarChaos(float(coefs[0]))
    return ScalarChaos(float(coefs[0]), (fam,), (coefs[1:],))


def chaos_pdf(dist, x: ArrayLike) -> np.ndarray:
    """Density of a one-germ chaos distribution (``st.Chaos``) at ``x``, exact for any degree.

    Examples
    --------
    >>> import numpy as np, stochtp as st
    >>> w = st.Chaos("legendre", [0.0, 0.1])
    >>> float(np.round(w.pdf(0.0), 6))  # U[-0.1√3, 0.1√3]
    2.886751
    """
    return _as_chaos(dist).pdf(x)


def pdf(chaos, x: ArrayLike) -> np.ndarray:
    """Density of a :class:`ScalarChaos` (or a stochtp distribution) at ``x``.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp import density
    >>> round(float(density.pdf(st.Normal(0.0, 2.0), 0.0)), 6)  # 1 / (2 sqrt(2π))
    0.199471
    """
    return _as_chaos(chaos).pdf(x)


def cdf(chaos, x: ArrayLike) -> np.ndarray:
    """Distribution function of a :class:`ScalarChaos` (or a stochtp distribution)."""
    return _as_chaos(chaos).cdf(x)


def probability(chaos, lower: float | None = None, upper: float | None = None) -> float:
    """``P[lower ≤ Y ≤ upper]`` of a :class:`ScalarChaos` (or a stochtp distribution).

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp import density
    >>> round(density.probability(st.Uniform(0.0, 4.0), 1.0, 2.0), 12)
    0.25
    """
    return _as_chaos(chaos).probability(lower, upper)
