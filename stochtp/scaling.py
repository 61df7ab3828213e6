"""Numerical scaling of a problem before transcription, undone after.

IPOPT's termination tests are absolute (constraint violation, dual infeasibility), so a
problem whose states live at 1e-4 or whose cost is 1e-7 can stop at a point that is
"optimal" to IPOPT but wrong by percents.  stochtp solves instead the equivalent problem in

.. math::

    x = D_x \\tilde x, \\qquad u = D_u \\tilde u, \\qquad J = c_J \\tilde J,

with ``Ã = D_x⁻¹ A D_x``, ``B̃ = D_x⁻¹ B D_u``, ``Ẽ = D_x⁻¹ E`` (the noise itself is
unchanged), ``Q̃ = D_x Q D_x / c_J`` and so on, each chance constraint's output divided by
its typical magnitude (the larger of its bound and its output at the variables' typical sizes)
when that is small.  The factors are powers of two (so scaling is exact in floating
point) and equal to one for data that are already of order one, so well-scaled problems
are solved exactly as given.  The solution is mapped back by ``X = D_x X̃``, ``U = D_u Ũ``.

The factors come from the data alone: the magnitudes of ``X0``, of ``E W``, of the bounds
of single-state chance constraints (for ``D_x``); of single-input bounds, else the input
that moves a state by its own magnitude in one step (for ``D_u``); and of the scaled cost
matrices (for ``c_J``).
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .distributions import Beta, Chaos, Deterministic, Distribution, Gamma, MultivariateNormal, Normal, Uniform
from .errors import ProblemError
from .lifting import Lifting
from .problem import Chance, StochasticLQ, Variance
from .settings import Settings, resolve_settings

__all__ = ["Scaling", "problem_scaling", "run_scaled"]

# Magnitudes inside [1/band, band] are left alone (factor 1); the bands are the options state_band,
# input_band, cost_band and row_band of Settings.scaling.


@dataclass(frozen=True)
class Scaling:
    """The factors of one problem and the scaled problem: one reduction of the solve chain, in the manner
    of cvxpy's, with :meth:`apply` (problem → scaled problem) and :meth:`invert` (raw solution → original
    units).

    Attributes
    ----------
    x : (n,) array
        ``X = x · X̃`` per state.
    u : (m,) array
        ``U = u · Ũ`` per input.
    cost : float
        ``J = cost · J̃``.
    problem : StochasticLQ or None
        The scaled problem (``None`` when every factor is one).
    """

    x: np.ndarray
    u: np.ndarray
    cost: float
    problem: StochasticLQ | None

    @property
    def identity(self) -> bool:
        return self.problem is None

    def as_dict(self) -> dict:
        return {"x": self.x.tolist(), "u": self.u.tolist(), "cost": self.cost}

    def apply(self, lifting: Lifting, x0_mean=None) -> tuple[StochasticLQ, Lifting, np.ndarray | None]:
        """The reduction's forward map: the scaled problem, its lifting and mean of ``X(0)``.

        The scaled lifting is ``lifting`` with its fixed state coefficients divided by ``D_x`` (same
        basis, same order), so that coefficients map back one to one."""
        slift = dataclasses.replace(lifting, initial=lifting.initial / self.x[:, None])
        return self.problem, slift, None if x0_mean is None else x0_mean / self.x

    def invert(self, raw):
        """The reduction's backward map: a raw solution of the scaled problem in the original units, its
        coefficients (``X = D_x X̃``, ``U = D_u Ũ``), feedback law, objective and dual bound."""
        if raw.feedback is not None:
            raw.feedback = raw.feedback.scaled(self.x, self.u)
        for name, factor in (("X", self.x), ("U", self.u)):
            if getattr(raw, name) is None:
                continue
            arr = np.asarray(getattr(raw, name), dtype=float)
            if np.any(factor != 1.0):  # in place: at long horizons these arrays hold tens of MB
                arr = arr if arr.flags.writeable and arr.flags.owndata else arr.copy()
                arr *= factor[None, :, None]
            setattr(raw, name, arr)
        if getattr(raw, "objective", None) is not None:
            raw.objective = raw.objective * self.cost
        if getattr(raw, "dual_bound", None) is not None:
            raw.dual_bound = raw.dual_bound * self.cost
        return raw


def _pow2(magnitude: np.ndarray, band: float) -> np.ndarray:
    """Nearest power of two of each magnitude, or 1 where it lies inside the band (or is 0)."""
    mag = np.atleast_1d(np.asarray(magnitude, dtype=float))
    out = np.ones_like(mag)
    scale = (mag > 0) & ((mag > band) | (mag < 1.0 / band))
    out[scale] = 2.0 ** np.round(np.log2(mag[scale]))
    return out


def _scaled_distribution(d, f: float):
    """The law of ``f · D`` for a positive power of two ``f`` (``None`` if unknown)."""
    if isinstance(d, bool):
        return None
    if isinstance(d, (int, float, np.integer, np.floating)):
        return float(d) * f
    if type(d) is Normal:
        return Normal(d.mean * f, d.std * f)
    if type(d) is Uniform:
        return Uniform(d.low * f, d.high * f)
    if type(d) is Beta:
        return Beta(d.a, d.b, d.low * f, d.high * f)
    if type(d) is Gamma:
        return Gamma(d.shape, d.scale * f, d.loc * f)
    if type(d) is Deterministic:
        return Deterministic(d.value * f)
    if type(d) is Chaos:
        return Chaos(d.family.name, np.asarray(d.coefficients) * f, alpha=d.family.alpha, beta=d.family.beta)
    return None


def _scaled_x0(x0_input, factors: np.ndarray, n: int):
    if isinstance(x0_input, MultivariateNormal):
        return MultivariateNormal(x0_input.mean * factors, x0_input.cov * np.outer(factors, factors))
    items = [x0_input] if (n == 1 and isinstance(x0_input, (Distribution, int, float))) else list(x0_input)
    out = [_scaled_distribution(d, f) for d, f in zip(items, factors, strict=True)]
    return None if any(o is None for o in out) else out


def _magnitudes(problem: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    P = problem
    x0 = P.x0
    mag_x = np.maximum(np.abs(x0.mean), np.sqrt(np.diag(x0.covariance)))
    w0 = P.noise(0)
    Ew = np.maximum(np.abs(P.E @ w0.mean), np.sqrt(np.diag(P.E @ w0.covariance @ P.E.T)))
    mag_x = np.maximum(mag_x, Ew)
    mag_u = np.zeros(P.m)
    for row in P.chance_rows:
        bound = max(abs(b) for _, b in row.sides)
        if not row.involves_input and np.count_nonzero(row.c) == 1:
            i = int(np.flatnonzero(row.c)[0])
            mag_x[i] = max(mag_x[i], bound / abs(row.c[i]))
        if not np.any(row.c) and np.count_nonzero(row.d) == 1:
            j = int(np.flatnonzero(row.d)[0])
            mag_u[j] = max(mag_u[j], bound / abs(row.d[j]))
    mag_x = np.where(mag_x > 0, mag_x, 1.0)
    return mag_x, mag_u


def choose_factors(problem: StochasticLQ, settings: Settings | None = None, *,
                   solver: str | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The factors ``(D_x, D_u, c_J)`` (powers of two) for ``problem``, with the bands of
    ``settings`` (the defaults when omitted).

    With ``solver="ipopt"`` a cost above its band is not scaled down (``c_J ≤ 1``): IPOPT's
    gradient-based NLP scaling already scales a large objective down to a maximal gradient of 100
    (and its tests then hold for that), while it never scales a small one up.  Scaling a large cost
    down as well makes its tolerance on the dual infeasibility relatively tighter than needed: the
    paper's CSTR with a chance constraint at N = 1000 took 33 iterations with ``c_J = 8192`` and
    13 without, to the same optimum (``benchmarks/bench_scale.py``)."""
    P, s = problem, resolve_settings(settings)
    mag_x, mag_u = _magnitudes(P)
    sx = _pow2(mag_x, s.scaling.state_band)
    # an input with no bound of its own: the input that moves a state by its magnitude in one step
    for j in np.flatnonzero(mag_u == 0):
        col = np.abs(P.B[:, j])
        mag_u[j] = np.min(mag_x[col > 0] / col[col > 0]) if np.any(col > 0) else 1.0
    su = _pow2(mag_u, s.scaling.input_band)
    Dx, Du = np.diag(sx), np.diag(su)
    weights = [Dx @ P.Q @ Dx, Du @ P.R @ Du, Dx @ P.S @ Du, sx * P.q, su * P.r, Dx @ P.Qf @ Dx, sx * P.qf]
    mag_c = max(float(np.abs(w).max(initial=0.0)) for w in weights)
    for c, d, w in P.variance_rows:
        mag_c = max(mag_c, w * float(np.abs(np.concatenate([sx * c, su * d])).max()) ** 2)
    cost = float(_pow2(mag_c, s.scaling.cost_band)[0])
    if solver == "ipopt":
        cost = min(cost, 1.0)
    return sx, su, cost


def _build(problem: StochasticLQ, settings: Settings, solver: str | None) -> Scaling:
    P = problem
    sx, su, cf = choose_factors(P, settings, solver=solver)
    row_band = settings.scaling.row_band
    mag_x, mag_u = _magnitudes(P)
    mag_u = np.where(mag_u > 0, mag_u, su)
    rows_scale = []
    for row in P.chance_rows:
        # the row's typical magnitude: its bound, or its output at the variables' typical sizes;
        # IPOPT relaxes constraint bounds by an absolute 1e-8, so rows are brought to order one
        typical = max(max(abs(b) for _, b in row.sides),
                      float(np.abs(row.c) @ mag_x + np.abs(row.d) @ mag_u))
        # only small rows are scaled up: the transcriptions already divide large rows by their bound
        rows_scale.append(float(_pow2(typical, row_band)[0]) if typical < 1.0 / row_band else 1.0)
    if np.all(sx == 1) and np.all(su == 1) and cf == 1 and all(r == 1 for r in rows_scale):
        return Scaling(sx, su, cf, None)
    x0 = _scaled_x0(P._x0_input, 1.0 / sx, P.n)
    if x0 is None:  # a distribution stochtp does not know how to scale: solve as given
        return Scaling(np.ones(P.n), np.ones(P.m), 1.0, None)
    Dx, Du, iDx = np.diag(sx), np.diag(su), np.diag(1.0 / sx)
    chance = []
    for row, rho in zip(P.chance_rows, rows_scale, strict=True):
        chance.append(Chance(c=sx * row.c / rho, d=su * row.d / rho,
                             lower=None if row.lower is None else row.lower / rho,
                             upper=None if row.upper is None else row.upper / rho,
                             prob=row.prob, rule=row.rule))
    variance = [Variance(c=sx * c, d=su * d, weight=w / cf) for c, d, w in P.variance_rows]
    scaled = StochasticLQ(iDx @ P.A @ Dx, iDx @ P.B @ Du, iDx @ P.E, x0=x0, w=P._w_input,
                          Q=Dx @ P.Q @ Dx / cf, R=Du @ P.R @ Du / cf, S=Dx @ P.S @ Du / cf, q=sx * P.q / cf,
                          r=su * P.r / cf, Qf=Dx @ P.Qf @ Dx / cf, qf=sx * P.qf / cf, variance=variance,
                          chance=chance, state_names=P.state_names, input_names=P.input_names)
    return Scaling(sx, su, cf, scaled)


# one scaling per problem object and bands, so that the compiled NLPs of the scaled problem are reused
_SCALINGS: weakref.WeakKeyDictionary[StochasticLQ, dict[tuple, Scaling]] = weakref.WeakKeyDictionary()


def problem_scaling(problem: StochasticLQ, settings: Settings | None = None, *, solver: str | None = None) -> Scaling:
    """The (cached) :class:`Scaling` of ``problem`` with the bands of ``settings`` (a
    :class:`~stochtp.Settings`; the defaults when omitted), for the NLP/conic ``solver`` that will
    see the scaled problem (``"ipopt"`` leaves large costs to IPOPT: :func:`choose_factors`).

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.scaling import problem_scaling
    >>> problem_scaling(st.examples.scalar_noise()).identity   # already of order one
    True
    >>> p = st.StochasticLQ(2.0, 1e-3, x0=[st.Uniform(6e-4, 1.4e-3)], w=[st.Normal(0, 5e-4)], R=1.0,
    ...                     chance=[st.Chance(state=0, lower=-2e-3, upper=2e-3)])
    >>> problem_scaling(p).x.tolist() == [2.0 ** -9]
    True
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    settings = resolve_settings(settings)
    per_problem = _SCALINGS.setdefault(problem, {})
    key = (settings.key("scaling"), solver == "ipopt")
    if key not in per_problem:
        per_problem[key] = _build(problem, settings, solver if solver == "ipopt" else None)
    return per_problem[key]


def run_scaled(method: Callable, problem: StochasticLQ, N: int, lifting: Lifting, *, x0_mean, scaling: bool,
               settings: Settings | None = None, solver: str | None = None, **kwargs):
    """Run a solution ``method`` through the scaling reduction: :meth:`Scaling.apply` to the problem (the
    bands of ``settings``; ``solver`` as in :func:`problem_scaling`), the method, :meth:`Scaling.invert` of
    its raw solution; ``method`` is called with ``settings=`` and ``kwargs``."""
    settings = resolve_settings(settings)
    sc = problem_scaling(problem, settings, solver=solver) if scaling else None
    if sc is None or sc.identity:
        return method(problem, N, lifting, x0_mean=x0_mean, settings=settings, **kwargs)
    scaled, slift, sx0 = sc.apply(lifting, x0_mean)
    return sc.invert(method(scaled, N, slift, x0_mean=sx0, settings=settings, **kwargs))
