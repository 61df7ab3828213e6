"""Random inputs and their orthonormal polynomial chaos.

A scalar random input ``X`` is a polynomial of one standard germ ``ζ`` of a
:class:`~stochtp.basis.Family`: ``X = Σ_n x_n ψ_n(ζ)``.  The classical laws map onto
the Wiener–Askey family of their germ by an increasing affine map, so their chaos
has degree one and ``x_1`` is the standard deviation.  :class:`Chaos` takes the
coefficients directly, of any degree.

Random *vectors* (the initial state, the noise of one step) are represented by
:class:`VectorChaos`: a mean and a list of independent germs, each with a
coefficient matrix ``(dimension, degree)`` on ``ψ_1..ψ_degree`` of that germ.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .basis import Family, family
from .basis import family as _family  # Chaos takes a parameter called ``family``
from .errors import ProblemError
from .validate import real_array, real_number

__all__ = [
    "Distribution",
    "Normal",
    "Uniform",
    "Beta",
    "Gamma",
    "Deterministic",
    "Chaos",
    "MultivariateNormal",
    "Germ",
    "VectorChaos",
    "vector_chaos",
    "distribution_from_spec",
]


def _finite(name: str, value) -> float:
    return real_number(value, name)


def _check_size(size):
    """``size`` of a sample: ``None``, a non-negative integer or a tuple of them."""
    if size is None:
        return None
    dims = size if isinstance(size, tuple) else (size,)
    if not all(isinstance(d, (int, np.integer)) and not isinstance(d, (bool, np.bool_)) and d >= 0 for d in dims):
        raise ProblemError(f"size: expected None, a non-negative integer or a tuple of them, got {size!r}")
    return size


class Distribution:
    """A scalar random input: a chaos of one germ (or none, if deterministic)."""

    #: family of the germ (``None`` for a deterministic value)
    family: Family | None
    #: orthonormal chaos coefficients ``x_0 .. x_degree``
    coefficients: np.ndarray

    @property
    def degree(self) -> int:
        """The degree of the chaos (``0`` for a deterministic value)."""
        return len(self.coefficients) - 1

    @property
    def mean(self) -> float:
        """The mean, the coefficient ``x_0``."""
        return float(self.coefficients[0])

    @property
    def variance(self) -> float:
        """The variance, ``Σ_{n ≥ 1} x_n²``."""
        return float(np.sum(self.coefficients[1:] ** 2))

    @property
    def std(self) -> float:
        """The standard deviation, the square root of :attr:`variance`."""
        return float(np.sqrt(self.variance))

    def from_germ(self, z: ArrayLike) -> np.ndarray:
        """Evaluate the random variable at germ value(s) ``z``.

        Parameters
        ----------
        z : array_like
            Values of the germ ``ζ``, of any shape.

        Returns
        -------
        ndarray
            The realisations ``Σ_n x_n ψ_n(z)``, of the shape of ``z`` (the mean everywhere for a
            deterministic value).
        """
        z = np.asarray(z, dtype=float)
        if self.family is None:
            return np.full(z.shape, self.mean)
        return self.family.evaluate(self.degree, z) @ self.coefficients

    def sample(self, size=None, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Draw realisations (through the germ, so that they match the chaos exactly).

        Parameters
        ----------
        size : int or tuple of int, optional
            The shape of the sample; ``None`` (the default) draws one value.
        rng : numpy.random.Generator or int, optional
            The random generator, or a seed for :func:`numpy.random.default_rng`.

        Returns
        -------
        ndarray
            The realisations, of shape ``size`` (a 0-d array when ``size`` is ``None``).
        """
        size = _check_size(size)
        rng = np.random.default_rng(rng)
        if self.family is None:
            return np.full(size if size is not None else (), self.mean)
        return self.from_germ(self.family.sample(size, rng))

    def to_germ(self, value: ArrayLike) -> np.ndarray:
        """Find the germ value ``ζ`` whose realisation is ``value`` (the chaos must be invertible).

        Parameters
        ----------
        value : array_like
            Realisations of the random variable, of any shape.

        Returns
        -------
        ndarray
            The germ values, of the shape of ``value`` (zeros for a deterministic value).

        Raises
        ------
        ProblemError
            If the chaos is not monotone in its germ.
        """
        value = np.asarray(value, dtype=float)
        if self.family is None:
            return np.zeros(value.shape)
        c = self.coefficients
        if self.degree == 1:
            # ψ_1 = (ζ - E ζ) / std ζ with positive leading coefficient
            mu, sd = self.family.germ.mean(), self.family.germ.std()
            return mu + sd * (value - c[0]) / c[1]
        lo, hi = self.family.support
        grid = np.linspace(max(lo, -12.0), min(hi, 60.0), 4001)
        vals = self.from_germ(grid)
        if not (np.all(np.diff(vals) > 0) or np.all(np.diff(vals) < 0)):
            raise ProblemError("value: this chaos is not monotone in its germ, a realisation "
                               "does not determine the germ")
        order = np.argsort(vals)
        z0 = np.interp(value, vals[order], grid[order])
        # polish by Newton steps on the polynomial
        dpoly = np.polynomial.Polynomial(self._power_coefficients()).deriv()
        poly = np.polynomial.Polynomial(self._power_coefficients())
        for _ in range(30):
            step = (poly(z0) - value) / dpoly(z0)
            z0 = z0 - step
            if np.all(np.abs(step) < 1e-14 * (1 + np.abs(z0))):
                break
        return z0

    def _power_coefficients(self) -> np.ndarray:
        d = self.degree
        nodes, _ = self.family.quadrature(d + 1)
        vals = self.from_germ(nodes)
        return np.polynomial.polynomial.polyfit(nodes, vals, d)

    def pdf(self, x: ArrayLike) -> np.ndarray:
        """Evaluate the density of the random variable (exact for the classical laws).

        Parameters
        ----------
        x : array_like
            The points, of any shape.

        Returns
        -------
        ndarray
            The density at ``x``.
        """
        raise NotImplementedError

    def to_spec(self) -> dict:
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": ..., <parameters>}``, which :func:`distribution_from_spec` inverts.
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_spec().items() if k != "dist")
        return f"{type(self).__name__}({args})"

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and self.to_spec() == other.to_spec()

    def __hash__(self) -> int:
        return hash(repr(self))


class _Affine(Distribution):
    """A law that is an increasing affine image of its family's germ: the chaos ``[mean, std]`` on
    ``ψ_1``, or ``[mean]`` and no germ (as :class:`Deterministic`) when its spread is zero."""

    def __init__(self, mean: float, std: float, fam: Family):
        self.family = fam if std > 0 else None
        self.coefficients = np.array([mean, std] if std > 0 else [mean])
        self.coefficients.setflags(write=False)

    def _frozen(self):
        raise NotImplementedError

    @property
    def law(self):
        """The law as a frozen :mod:`scipy.stats` distribution."""
        if self.family is None:
            raise ProblemError(f"{self!r} is a deterministic value (zero spread): it has no scipy.stats law")
        return self._frozen()

    def pdf(self, x):
        """Evaluate the density of the law, by :mod:`scipy.stats`.

        Parameters
        ----------
        x : array_like
            The points, of any shape.

        Returns
        -------
        ndarray
            The density at ``x``.

        Raises
        ------
        ProblemError
            If the spread is zero (a deterministic value has no density).
        """
        if self.family is None:
            raise ProblemError(f"{self!r} is a deterministic value (zero spread): it has no density")
        return self.law.pdf(x)


class Normal(_Affine):
    """Gaussian ``N(mean, std²)``; germ: Hermite.

    Its parameters are its moments: :attr:`mean` and :attr:`std` (as for every
    :class:`Distribution`) return exactly the values given.  ``std = 0`` is the known value
    ``mean``: no germ, exactly as ``Deterministic(mean)`` in every method.

    Parameters
    ----------
    mean : float, default 0.0
        The mean.
    std : float, default 1.0
        The standard deviation, ``>= 0``.

    Examples
    --------
    >>> import stochtp as st
    >>> st.Normal(0.0, 0.5).coefficients
    array([0. , 0.5])
    >>> st.Normal(1.0, 0.5).mean, st.Normal(1.0, 0.5).std
    (1.0, 0.5)
    """

    def __init__(self, mean: float = 0.0, std: float = 1.0):
        self._mean, self._std = _finite("Normal mean", mean), _finite("Normal std", std)
        if self._std < 0:
            raise ProblemError(f"Normal std: expected >= 0, got {self._std}")
        super().__init__(self._mean, self._std, family("hermite"))

    def _frozen(self):
        from scipy import stats  # only where a density or quantile is computed

        return stats.norm(self._mean, self._std)

    @property
    def mean(self) -> float:
        """The mean parameter (the law's mean)."""
        return self._mean

    @property
    def std(self) -> float:
        """The standard deviation parameter (the law's standard deviation)."""
        return self._std

    def to_spec(self):
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "normal", "mean": ..., "std": ...}``.
        """
        return {"dist": "normal", "mean": self._mean, "std": self._std}


class Uniform(_Affine):
    """Uniform on ``[low, high]``; germ: Legendre.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    low : float, default 0.0
        The lower end of the interval.
    high : float, default 1.0
        The upper end, ``> low``.
    """

    def __init__(self, low: float = 0.0, high: float = 1.0):
        self.low, self.high = _finite("Uniform low", low), _finite("Uniform high", high)
        if not self.low < self.high:
            raise ProblemError(f"Uniform: expected low < high, got low={self.low}, high={self.high}")
        width = self.high - self.low  # the moments as scipy.stats computes them, to the last bit
        super().__init__(width * 0.5 + self.low, float(np.sqrt((1.0 / 12.0) * width * width)), family("legendre"))

    def _frozen(self):
        from scipy import stats

        return stats.uniform(self.low, self.high - self.low)

    def to_spec(self):
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "uniform", "low": ..., "high": ...}``.
        """
        return {"dist": "uniform", "low": self.low, "high": self.high}


class Beta(_Affine):
    """Beta law with shapes ``a, b`` on ``[low, high]``; germ: Jacobi(α = b-1, β = a-1).

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    a, b : float
        The shapes, ``> 0`` (those of :data:`scipy.stats.beta`).
    low : float, default 0.0
        The lower end of the support.
    high : float, default 1.0
        The upper end, ``> low``.
    """

    def __init__(self, a: float, b: float, low: float = 0.0, high: float = 1.0):
        self.a, self.b = _finite("Beta a", a), _finite("Beta b", b)
        self.low, self.high = _finite("Beta low", low), _finite("Beta high", high)
        if self.a <= 0 or self.b <= 0:
            raise ProblemError(f"Beta: expected shapes a > 0 and b > 0, got a={self.a}, b={self.b}")
        if not self.low < self.high:
            raise ProblemError(f"Beta: expected low < high, got low={self.low}, high={self.high}")
        a, b, width = self.a, self.b, self.high - self.low
        variance = a * b / ((a + b) ** 2 * (a + b + 1.0))
        super().__init__(a / (a + b) * width + self.low, float(np.sqrt(variance * width * width)),
                         family("jacobi", alpha=self.b - 1.0, beta=self.a - 1.0))

    def _frozen(self):
        from scipy import stats

        return stats.beta(self.a, self.b, loc=self.low, scale=self.high - self.low)

    def to_spec(self):
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "beta", "a": ..., "b": ..., "low": ..., "high": ...}``.
        """
        return {"dist": "beta", "a": self.a, "b": self.b, "low": self.low, "high": self.high}


class Gamma(_Affine):
    """Gamma law ``loc + scale·G`` with ``G ~ Gamma(shape, 1)``; germ: Laguerre(α = shape-1).

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    shape : float
        The shape of ``G``, ``> 0``.
    scale : float, default 1.0
        The scale, ``> 0``.
    loc : float, default 0.0
        The shift, the lower end of the support.
    """

    def __init__(self, shape: float, scale: float = 1.0, loc: float = 0.0):
        self.shape = _finite("Gamma shape", shape)
        self.scale, self.loc = _finite("Gamma scale", scale), _finite("Gamma loc", loc)
        if self.shape <= 0:
            raise ProblemError(f"Gamma shape: expected > 0, got {self.shape}")
        if self.scale <= 0:
            raise ProblemError(f"Gamma scale: expected > 0, got {self.scale}")
        super().__init__(self.shape * self.scale + self.loc, float(np.sqrt(self.shape * self.scale * self.scale)),
                         family("laguerre", alpha=self.shape - 1.0))

    def _frozen(self):
        from scipy import stats

        return stats.gamma(self.shape, loc=self.loc, scale=self.scale)

    def to_spec(self):
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "gamma", "shape": ..., "scale": ..., "loc": ...}``.
        """
        return {"dist": "gamma", "shape": self.shape, "scale": self.scale, "loc": self.loc}


class Deterministic(Distribution):
    """A known value: no germ, zero variance.

    Parameters
    ----------
    value : float
        The value, kept as the attribute of the same name.
    """

    def __init__(self, value: float):
        self.value = _finite("Deterministic value", value)
        self.family = None
        self.coefficients = np.array([self.value])
        self.coefficients.setflags(write=False)

    def pdf(self, x):
        """Raise: a deterministic value has no density.

        Parameters
        ----------
        x : array_like
            The points (not used).

        Returns
        -------
        ndarray
            Never: the method raises.

        Raises
        ------
        ProblemError
            Always.
        """
        raise ProblemError("a Deterministic value has no density")

    def to_spec(self):
        """Describe the value in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "deterministic", "value": ...}``.
        """
        return {"dist": "deterministic", "value": self.value}


class Chaos(Distribution):
    """A random variable given by its orthonormal chaos on one standard germ.

    Parameters
    ----------
    family : {"hermite", "legendre", "laguerre", "jacobi"} or Family
        The germ's family (a :class:`~stochtp.basis.Family` carries its own ``alpha``, ``beta``).
    coefficients : sequence of float
        ``x_0, x_1, ...`` on the orthonormal polynomials of the germ (any degree).
    alpha, beta : float
        Parameters of the Laguerre (``alpha``) or Jacobi (``alpha``, ``beta``) germ.

    Examples
    --------
    The non-Gaussian noise ``0.05 (ξ + ξ²)`` with ``ξ ~ N(0, 1)``:

    >>> import stochtp as st
    >>> w = st.Chaos("hermite", [0.05, 0.05, 0.05 * 2 ** 0.5])
    >>> round(w.mean, 12), round(w.variance, 12)
    (0.05, 0.0075)
    >>> st.Chaos(family="legendre", coefficients=[0.0, 1.0])
    Chaos(family='legendre', coefficients=[0.0, 1.0])
    """

    def __init__(self, family: str | Family | None = None, coefficients: Sequence[float] | None = None, *,
                 alpha: float = 0.0, beta: float = 0.0):
        if family is None:
            raise ProblemError("Chaos family: missing; expected one of 'hermite', 'legendre', 'laguerre', "
                               "'jacobi'")
        if coefficients is None:
            raise ProblemError("Chaos coefficients: missing; expected a non-empty 1-D sequence")
        alpha, beta = real_number(alpha, "Chaos alpha"), real_number(beta, "Chaos beta")
        if isinstance(family, Family):
            if (alpha, beta) != (0.0, 0.0):
                raise ProblemError("Chaos: alpha and beta come with the Family object; do not give them too")
            self.family = family
        else:
            try:
                self.family = _family(family, alpha, beta)
            except ValueError as exc:
                raise ProblemError(f"Chaos family: {exc}") from None
        c = np.atleast_1d(real_array(coefficients, "Chaos coefficients", "a non-empty 1-D sequence"))
        if c.ndim != 1 or c.size == 0:
            raise ProblemError(f"Chaos coefficients: expected a non-empty 1-D sequence, got shape {c.shape}")
        self.coefficients = c
        self.coefficients.setflags(write=False)

    def pdf(self, x):
        """Evaluate the density of the chaos, by :func:`stochtp.density.chaos_pdf`.

        Parameters
        ----------
        x : array_like
            The points, of any shape.

        Returns
        -------
        ndarray
            The density at ``x``.
        """
        from .density import chaos_pdf  # density builds on this module

        return chaos_pdf(self, x)

    def to_spec(self):
        """Describe the chaos in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "chaos", "family": ..., "coefficients": [...]}`` (and the family's ``alpha``,
            ``beta`` when it has them).
        """
        return {"dist": "chaos", **self.family.to_spec(), "coefficients": [float(v) for v in self.coefficients]}


# --- random vectors ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Germ:
    """One independent germ of a random vector and its coefficients on ``ψ_1..ψ_degree``."""

    family: Family
    coefficients: np.ndarray  # (dimension, degree)
    component: int  # the vector component (or the germ's index for a correlated law)

    @property
    def degree(self) -> int:
        return self.coefficients.shape[1]


@dataclass(frozen=True)
class VectorChaos:
    """A random vector ``V = mean + Σ_g Σ_d C_g[:, d-1] ψ_d(ζ_g)`` with independent germs."""

    mean: np.ndarray
    germs: tuple[Germ, ...] = field(default_factory=tuple)

    @property
    def dimension(self) -> int:
        return self.mean.shape[0]

    @property
    def covariance(self) -> np.ndarray:
        cov = np.zeros((self.dimension, self.dimension))
        for g in self.germs:
            cov += g.coefficients @ g.coefficients.T
        return cov

    def sample_germs(self, size: int, rng: np.random.Generator) -> list[np.ndarray]:
        return [g.family.sample(size, rng) for g in self.germs]

    def from_germs(self, germ_values: Sequence[np.ndarray]) -> np.ndarray:
        """Realisations ``(size, dimension)`` at the given germ values (one array per germ)."""
        size = np.shape(germ_values[0])[0] if germ_values else 1
        out = np.tile(self.mean, (size, 1))
        for g, z in zip(self.germs, germ_values, strict=True):
            out += g.family.evaluate(g.degree, z)[:, 1:] @ g.coefficients.T
        return out


class MultivariateNormal:
    """Gaussian random vector ``N(mean, cov)`` (e.g. for a correlated initial state).

    The chaos uses one Hermite germ per nonzero eigenvalue of ``cov``: ``X = mean + L ζ``
    with ``L L' = cov``.

    Parameters
    ----------
    mean : array_like
        The mean, a vector of shape ``(n,)``; kept as the attribute ``mean``.
    cov : array_like
        The covariance, a symmetric positive semidefinite matrix of shape ``(n, n)``; kept as the
        attribute ``cov``.
    """

    def __init__(self, mean: ArrayLike, cov: ArrayLike):
        mean = np.atleast_1d(real_array(mean, "MultivariateNormal mean", "a vector of shape (n,)"))
        if mean.ndim != 1 or mean.size == 0:
            raise ProblemError(f"MultivariateNormal mean: expected a non-empty vector, got shape {mean.shape}")
        n = mean.shape[0]
        cov = np.atleast_2d(real_array(cov, "MultivariateNormal cov", f"shape ({n}, {n})"))
        if cov.shape != (n, n):
            raise ProblemError(f"MultivariateNormal cov: expected shape ({n}, {n}), got {cov.shape}")
        if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-14 * max(1.0, np.abs(cov).max())):
            raise ProblemError("MultivariateNormal cov: expected a symmetric matrix")
        cov = 0.5 * (cov + cov.T)
        evals, evecs = np.linalg.eigh(cov)
        tol = 1e-12 * max(1.0, np.abs(evals).max())
        if evals.min() < -tol:
            raise ProblemError(f"MultivariateNormal cov: expected positive semidefinite, smallest "
                               f"eigenvalue {evals.min():.3g}")
        keep = evals > tol
        self.mean = mean
        self.cov = cov
        self.factor = evecs[:, keep] * np.sqrt(evals[keep])

    @property
    def dimension(self) -> int:
        """The dimension ``n`` of the vector."""
        return self.mean.shape[0]

    def chaos(self) -> VectorChaos:
        """Build the chaos of the vector, one Hermite germ per nonzero eigenvalue of ``cov``.

        Returns
        -------
        VectorChaos
            ``mean + L ζ`` with ``L L' = cov``, one germ per column of ``L``.
        """
        h = family("hermite")
        germs = tuple(Germ(h, self.factor[:, [j]], j) for j in range(self.factor.shape[1]))
        return VectorChaos(self.mean.copy(), germs)

    def sample(self, size=None, rng=None) -> np.ndarray:
        """Draw realisations of the vector.

        Parameters
        ----------
        size : int or tuple of int, optional
            The shape of the sample; ``None`` (the default) draws one vector.
        rng : numpy.random.Generator or int, optional
            The random generator, or a seed for :func:`numpy.random.default_rng`.

        Returns
        -------
        ndarray
            The realisations, of shape ``(*size, n)``.
        """
        return np.random.default_rng(rng).multivariate_normal(self.mean, self.cov, size=_check_size(size))

    def to_spec(self) -> dict:
        """Describe the law in plain, JSON/TOML-compatible values.

        Returns
        -------
        dict
            ``{"dist": "mvnormal", "mean": [...], "cov": [[...], ...]}``.
        """
        return {"dist": "mvnormal", "mean": self.mean.tolist(), "cov": self.cov.tolist()}

    def __repr__(self):
        return f"MultivariateNormal(mean={self.mean.tolist()}, cov={self.cov.tolist()})"


def vector_chaos(dists, dimension: int, argname: str) -> VectorChaos:
    """Turn one scalar distribution per component (or a :class:`MultivariateNormal`) into a
    :class:`VectorChaos`; ``argname`` names the argument in error messages."""
    if isinstance(dists, MultivariateNormal):
        if dists.dimension != dimension:
            raise ProblemError(f"{argname}: expected a MultivariateNormal of dimension {dimension}, "
                               f"got {dists.dimension}")
        return dists.chaos()
    if isinstance(dists, (str, bytes, dict)) or dists is None:
        raise ProblemError(f"{argname}: expected a list of {dimension} distributions or a "
                           f"MultivariateNormal, got {type(dists).__name__} {dists!r}")
    if isinstance(dists, (Distribution, int, float)) and not isinstance(dists, bool):
        dists = [dists]
    if isinstance(dists, np.ndarray) and dists.ndim != 1:
        raise ProblemError(f"{argname}: expected {dimension} values or distributions, got an array of "
                           f"shape {dists.shape}")
    try:
        dists = list(dists)
    except TypeError:
        raise ProblemError(f"{argname}: expected a list of {dimension} distributions or a "
                           f"MultivariateNormal, got {type(dists).__name__}") from None
    if len(dists) != dimension:
        raise ProblemError(f"{argname}: expected {dimension} distributions (one per component), got {len(dists)}")
    mean = np.zeros(dimension)
    germs = []
    for i, d in enumerate(dists):
        if isinstance(d, (int, float, np.floating, np.integer)) and not isinstance(d, (bool, np.bool_)):
            d = Deterministic(real_number(d, f"{argname}[{i}]", "a finite number or a distribution"))
        if not isinstance(d, Distribution):
            raise ProblemError(f"{argname}[{i}]: expected a stochtp distribution or a number, got {d!r}")
        mean[i] = d.mean
        if d.family is not None and d.degree >= 1 and np.any(d.coefficients[1:] != 0):
            coef = np.zeros((dimension, d.degree))
            coef[i] = d.coefficients[1:]
            germs.append(Germ(d.family, coef, i))
    return VectorChaos(mean, tuple(germs))


_SPEC_KEYS = {
    "normal": (Normal, {"mean", "std"}),
    "uniform": (Uniform, {"low", "high"}),
    "beta": (Beta, {"a", "b", "low", "high"}),
    "gamma": (Gamma, {"shape", "scale", "loc"}),
    "deterministic": (Deterministic, {"value"}),
}


def distribution_from_spec(spec: dict, where: str = "distribution") -> Distribution | MultivariateNormal:
    """Build a distribution from its plain description (the inverse of ``to_spec``)."""
    if not isinstance(spec, dict):
        raise ProblemError(f"{where}: expected a table such as {{dist = \"normal\", mean = 0, std = 1}}, got {spec!r}")
    spec = dict(spec)
    kind = spec.pop("dist", None)
    if kind == "chaos":
        allowed = {"family", "coefficients", "alpha", "beta"}
        unknown = set(spec) - allowed
        if unknown:
            raise ProblemError(f"{where}: unknown key(s) {sorted(unknown)} for dist = \"chaos\"; expected {sorted(allowed)}")
        if "family" not in spec or "coefficients" not in spec:
            raise ProblemError(f"{where}: dist = \"chaos\" needs keys 'family' and 'coefficients'")
        with _key_path(where, allowed):
            return Chaos(family=spec.pop("family"), coefficients=spec.pop("coefficients"), **spec)
    if kind == "mvnormal":
        unknown = set(spec) - {"mean", "cov"}
        if unknown:
            raise ProblemError(f"{where}: unknown key(s) {sorted(unknown)} for dist = \"mvnormal\"")
        with _key_path(where, {"mean", "cov"}):
            return MultivariateNormal(spec.get("mean"), spec.get("cov"))
    if kind not in _SPEC_KEYS:
        raise ProblemError(f"{where}.dist: expected one of "
                           f"{sorted([*_SPEC_KEYS, 'chaos', 'mvnormal'])}, got {kind!r}")
    cls, allowed = _SPEC_KEYS[kind]
    unknown = set(spec) - allowed
    if unknown:
        raise ProblemError(f"{where}: unknown key(s) {sorted(unknown)} for dist = {kind!r}; expected {sorted(allowed)}")
    for key, value in spec.items():
        if isinstance(value, (bool, str)) or not isinstance(value, (int, float)):
            raise ProblemError(f"{where}.{key}: expected a number, got {value!r}")
    try:
        with _key_path(where, allowed):
            return cls(**spec)
    except TypeError as exc:
        raise ProblemError(f"{where}: {exc}") from None


@contextmanager
def _key_path(where: str, keys) -> Iterator[None]:
    """Re-raise a constructor's ``"Normal std: reason"`` as ``"<where>.std: reason"`` (``"<where>:
    Uniform: reason"`` when the message names no single key)."""
    try:
        yield
    except ProblemError as exc:
        head, sep, tail = str(exc).partition(":")
        words = head.split()
        if sep and len(words) == 2 and words[1] in keys:
            raise ProblemError(f"{where}.{words[1]}: {tail.strip()}") from None
        raise ProblemError(f"{where}: {exc}") from None
