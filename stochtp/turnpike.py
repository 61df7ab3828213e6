"""Turnpike measures: distances of finite-horizon optimal solutions to the optimal stationary
pair, the count of steps away from it, the exponential rate, coefficient distances between
horizons, and the fixed-noise experiment.

The count is the measure of Grüne & Guglielmi: for a horizon ``N``, the number of steps
``k ∈ {0..N}`` at which the solution lies farther than ``eps`` from the turnpike.  A problem
with a turnpike has counts bounded independently of ``N``; without one, they grow with ``N``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from .dissipativity import dissipativity
from .errors import ProblemError
from .metrics import gaussian_w2, l2_frames, same_problem
from .polynomial import PolynomialSolution
from .problem import StochasticLQ
from .solution import Solution
from .solve import check_horizon, solve
from .stationary import PeriodicStationary, Stationary
from .stationary import stationary as _stationary
from .sweep import Sweep

__all__ = ["Turnpike", "Rate", "RateFitWarning", "turnpike", "coefficient_distance", "fixed_noise_experiment", "METRICS",
           "PolynomialTurnpike"]

#: The distances to the stationary pair.
METRICS = ("moments", "wasserstein2", "l2")


class RateFitWarning(UserWarning):
    """A turnpike rate fitted from a single horizon.

    ``q`` and ``C`` are still reported, but the decay towards the turnpike and the growth of the
    constant with ``N`` are only separated by several horizons, so the fit does not say whether
    there is a turnpike.
    """


@dataclass(frozen=True)
class Rate:
    """A fitted exponential turnpike bound ``distance(N, k) ≤ C (q^k + q^(N-k))``.

    ``q < 1`` is a turnpike (the rate), ``q ≥ 1`` is none.  ``q`` is fitted by least squares
    on the log of the distances above the solver's noise floor (see :func:`fit_rate`); ``C``
    is the smallest constant for which the bound holds at every point.  Each parameter is kept as
    the attribute of the same name.

    Parameters
    ----------
    q : float
        The fitted rate.
    C : float
        The smallest constant of the bound over all horizons, for the fitted ``q``.
    depths : int
        How many depths ``min(k, N-k)`` entered the fit.
    C_by_N : dict, optional
        ``N -> C_N``: the smallest constant of each horizon alone, for the fitted ``q``.
    """

    q: float
    C: float
    depths: int  # how many depths ``min(k, N-k)`` entered the fit
    C_by_N: dict = None  # the smallest constant of each horizon alone, for the fitted ``q``

    @property
    def growth(self) -> float:
        """``max_N C_N / min_N C_N``: how much the constant grows over the horizons."""
        vals = [v for v in (self.C_by_N or {}).values() if v > 0]
        return float(max(vals) / min(vals)) if vals else 1.0

    @property
    def turnpike(self) -> bool:
        """``q < 1`` with a constant that does not grow with ``N`` (``growth ≤ 10``).

        The bound is symmetric in ``k ↔ N-k``, so a distance that grows like ``4^k`` towards the
        end also fits a ``q < 1``, but only with ``C_N`` growing like ``4^N``.
        """
        return self.q < 1.0 and self.growth <= 10.0


@dataclass(frozen=True)
class Turnpike:
    """The result of :func:`turnpike`.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    distances : DataFrame
        ``N, k, distance``: the distance of the joint law of all states and inputs at step
        ``k`` (states only at ``k = N``) to the stationary pair.
    by_variable : DataFrame
        ``N, k, variable, distance``: the same per state and input.
    counts : DataFrame
        ``N, count, steps``: the number of steps with ``distance > eps`` out of ``steps``.
    rate : Rate
        The fitted exponential bound.
    eps : float
        The threshold of the counts.
    metric : str
        The distance, one of ``METRICS`` (``"moments"``, ``"wasserstein2"``, ``"l2"``).
    """

    distances: pd.DataFrame
    by_variable: pd.DataFrame
    counts: pd.DataFrame
    rate: Rate
    eps: float
    metric: str

    @property
    def max_count(self) -> int:
        """The largest count over the horizons."""
        return int(self.counts["count"].max())


def _solutions(sweep) -> dict[int, Solution]:
    """``N -> Solution`` of one problem, from a sweep, a mapping or a list."""
    if isinstance(sweep, Sweep):
        if sweep.grid:
            raise ProblemError(f"sweep: it has a parameter grid {list(sweep.grid)}; pass the solutions of one "
                               "grid point (a dict N -> Solution)")
        values = list(sweep.solutions.values())
    elif isinstance(sweep, Mapping):
        values = list(sweep.values())
    elif isinstance(sweep, Solution):
        values = [sweep]
    else:
        try:
            values = list(sweep)
        except TypeError:
            raise ProblemError(f"sweep: expected a st.Sweep, a dict N -> Solution or a list of Solutions, "
                               f"got {type(sweep).__name__}") from None
    if not values or not all(isinstance(v, Solution) for v in values):
        raise ProblemError("sweep: expected at least one st.Solution (and nothing else)")
    first = values[0].problem
    if not all(same_problem(v.problem, first) for v in values):
        raise ProblemError("sweep: the solutions belong to different problems")
    sols = {v.N: v for v in values}
    if len(sols) != len(values):
        raise ProblemError("sweep: two solutions share a horizon N")
    return dict(sorted(sols.items()))



def turnpike(sweep: Sweep | Mapping[int, Solution] | Iterable[Solution],
             stationary: Stationary | PeriodicStationary | None = None,
             *, eps: float = 1e-3, metric: str = "moments") -> Turnpike:
    """Measure the distances of the solutions of a sweep to the optimal stationary pair.

    With the distances come the counts of steps farther than ``eps`` and a fitted exponential
    rate.

    Parameters
    ----------
    sweep : Sweep, dict N -> Solution, or list of Solution
        Solutions of one problem over several horizons.
    stationary : Stationary or PeriodicStationary, optional
        The turnpike; ``st.stationary(problem)`` by default.  For a periodic orbit
        (``st.stationary(problem, period=p)``) step ``k`` is compared with the phase ``k mod p``
        (metrics ``"moments"`` and ``"wasserstein2"``).
    eps : float
        Threshold of the count (> 0).
    metric : {"moments", "wasserstein2", "l2"}
        ``"moments"``: ``max_v max(|E v(k) - E v̄|, |V v(k) - V v̄|)`` over the states and inputs
        ``v``.  ``"wasserstein2"``: the W2 distance between Gaussians with the joint means and
        covariances of ``(X(k), U(k))`` and of the stationary pair (Bures formula) — exact for
        Gaussian problems, Gelbrich's lower bound on the true W2 otherwise; per variable it is
        ``sqrt((μ - μ̄)² + (σ - σ̄)²)``.  ``"l2"``: the pathwise distance
        ``‖(X, U)(k) - (X^s, U^s)(k)‖_L2`` to the stationary process driven by the same noise
        (:func:`stochtp.l2_distance`), an upper bound on the W2 distance of the laws; per
        variable its L² distance.

    Returns
    -------
    Turnpike
        ``.distances`` (``N, k, distance``), ``.by_variable``, ``.counts`` (``N, count, steps``, and
        for ``metric="l2"`` the dissipativity certificate's ``certified_bound`` on each count),
        ``.rate`` (``q``, ``C``).

    Warns
    -----
    RateFitWarning
        For a single horizon: the rate is still fitted, but a rate needs several horizons.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.scalar_noise()
    >>> tp = st.turnpike(st.sweep(p, [10, 20, 30]), st.stationary(p), eps=1e-3)
    >>> tp.counts["count"].tolist(), tp.rate.turnpike
    ([11, 16, 16], True)

    Periodic noise: the distance of step ``k`` is to the phase ``k mod 2`` of the periodic orbit,
    approached at the rate ``0.88`` of the CSTR's ``A`` (here ``K = 0``).

    >>> q = st.examples.cstr_periodic()
    >>> tp = st.turnpike(st.sweep(q, [40, 80], progress=False), st.stationary(q, period=2), eps=1e-2)
    >>> round(tp.rate.q, 2), tp.rate.turnpike
    (0.88, True)
    """
    if holds_polynomial(sweep):  # PCE solutions of a PolynomialOCP: moment distances to a reference
        return polynomial_turnpike(sweep, stationary, eps=eps, metric=metric)
    sols = _solutions(sweep)
    if isinstance(eps, (bool, np.bool_)) or not isinstance(eps, (int, float, np.floating)) \
            or not np.isfinite(eps) or eps <= 0:
        raise ProblemError(f"eps: expected a positive threshold, got {eps!r}")
    if metric not in METRICS:
        raise ProblemError(f"metric: expected one of {list(METRICS)}, got {metric!r}")
    problem = next(iter(sols.values())).problem
    if stationary is None:
        stationary = _stationary(problem)
    if not isinstance(stationary, (Stationary, PeriodicStationary)):
        raise ProblemError(f"stationary: expected a st.Stationary (or the periodic orbit of "
                           f"st.stationary(problem, period=p)), got {type(stationary).__name__}")
    periodic = isinstance(stationary, PeriodicStationary)
    if periodic and metric == "l2":
        raise ProblemError("metric: 'l2' (the coupled stationary process) is not available for a periodic "
                           "orbit; use 'moments' or 'wasserstein2'")
    if list(stationary.problem.variables) != list(problem.variables):
        raise ProblemError(f"stationary: its variables {list(stationary.problem.variables)} differ from the "
                           f"solutions' {list(problem.variables)}")
    n = problem.n
    names = list(problem.variables)
    # one law per phase (a single one for a stationary pair): step k is compared with phase k mod p
    means = stationary.mean if periodic else stationary.mean[None]
    covs = stationary.covariance if periodic else stationary.covariance[None]
    rows, per_var = [], []
    for N, sol in sols.items():
        if metric == "l2":

            joint, each = l2_frames(sol, stationary)
            rows.extend((N, int(k), float(v)) for k, v in zip(joint["k"], joint["l2"], strict=True))
            per_var.extend((N, int(r.k), r.variable, float(r.distance)) for r in each.itertuples())
            continue
        for k in range(N + 1):
            mbar, Cbar = means[k % len(means)], covs[k % len(covs)]
            vbar = np.diag(Cbar)
            d = n + problem.m if k < N else n
            mean = np.concatenate([sol.state_mean[k], sol.input_mean[k]]) if k < N else sol.state_mean[k]
            C = sol.covariance(k)
            var = np.diag(C)
            if metric == "moments":
                each = np.maximum(np.abs(mean - mbar[:d]), np.abs(var - vbar[:d]))
                total = float(each.max())
            else:
                each = np.sqrt((mean - mbar[:d]) ** 2 + (np.sqrt(np.maximum(var, 0)) - np.sqrt(vbar[:d])) ** 2)
                total = gaussian_w2(mean, C, mbar[:d], Cbar[:d, :d])
            rows.append((N, k, total))
            per_var.extend((N, k, names[i], float(each[i])) for i in range(d))
    distances = pd.DataFrame(rows, columns=["N", "k", "distance"])
    by_variable = pd.DataFrame(per_var, columns=["N", "k", "variable", "distance"])
    counts = (distances.assign(away=distances["distance"] > eps).groupby("N", as_index=False)
              .agg(count=("away", "sum"), steps=("k", "size")))
    counts["count"] = counts["count"].astype(int)
    if metric == "l2":
        counts["certified_bound"] = _certified_bounds(problem, stationary, sols, counts["N"], eps)
    rate = fit_rate(distances)
    if len(sols) == 1:
        (N,) = sols
        warnings.warn(f"turnpike: the rate q = {rate.q:.4g} was fitted from the single horizon N = {N}; "
                      f"a turnpike rate needs several horizons (e.g. st.sweep(problem, [N1, N2, N3]))",
                      RateFitWarning, stacklevel=2)
    return Turnpike(distances, by_variable, counts, rate, float(eps), metric)


def _certified_bounds(problem, stationary, sols, horizons, eps: float) -> pd.Series:
    """The dissipativity certificate's bound on each count (``<NA>`` where no certificate applies:
    not strictly dissipative, or a chance constraint binds at the stationary optimum)."""

    d = dissipativity(problem, stationary)
    values = [d.bound(sols[N], eps) if d.strict and d.applies else pd.NA for N in horizons]
    return pd.Series(values, index=horizons.index, dtype="Int64")


def fit_rate(distances: pd.DataFrame, floor: float = 1e-9) -> Rate:
    """Fit ``distance ≤ C (q^k + q^(N-k))`` to a frame ``N, k, distance`` (see :class:`Rate`).

    ``log q`` is the least-squares slope of the log of the largest distance at each depth
    ``min(k, N-k)`` (over the points above the solver's noise floor); ``C`` is the smallest
    constant for which the bound holds at every point, ``C_by_N`` the same per horizon.

    Parameters
    ----------
    distances : DataFrame
        ``N, k, distance``.
    floor : float
        The solver's noise floor: only distances above it (and above ``1e-12`` times the largest)
        enter the fit.

    Returns
    -------
    Rate
        The fitted bound.

    Examples
    --------
    >>> import pandas as pd
    >>> from stochtp.turnpike import fit_rate
    >>> f = pd.DataFrame([(N, k, 0.5 ** k + 0.5 ** (N - k)) for N in (10, 20) for k in range(N + 1)],
    ...                  columns=["N", "k", "distance"])
    >>> r = fit_rate(f)
    >>> round(r.q, 1), r.turnpike
    (0.5, True)
    """
    N = distances["N"].to_numpy(dtype=float)
    k = distances["k"].to_numpy(dtype=float)
    dist = distances["distance"].to_numpy(dtype=float)
    top = float(dist.max()) if dist.size else 0.0
    keep = dist > max(floor, 1e-12 * top)
    if keep.sum() < 3:
        return Rate(q=0.0, C=top, depths=int(keep.sum()), C_by_N={})
    depth = np.minimum(k, N - k)
    env = pd.Series(dist[keep]).groupby(depth[keep]).max()
    from scipy import stats as _stats

    slope = _stats.linregress(env.index.to_numpy(dtype=float), np.log(env.to_numpy())).slope \
        if len(env) > 1 else 0.0

    lq = float(slope)

    def log_bound(lq):
        return np.logaddexp(k[keep] * lq, (N[keep] - k[keep]) * lq)

    ratio = pd.Series(np.log(dist[keep]) - log_bound(lq)).groupby(N[keep].astype(int)).max()
    C_by_N = {int(n): float(np.exp(v)) for n, v in ratio.items()}
    return Rate(q=float(np.exp(lq)), C=float(np.exp(ratio.max())), depths=len(env), C_by_N=C_by_N)


def _shared_prefix(a: Solution, b: Solution) -> int:
    """Number of leading basis functions the two solutions share up to the shorter horizon."""
    Nmin = min(a.N, b.N)
    la, lb = a.lifting, b.lifting
    L = la.alive(Nmin)
    same = (L == lb.alive(Nmin) and a.problem.n == b.problem.n and a.problem.m == b.problem.m
            and np.array_equal(la.birth[:L], lb.birth[:L]) and np.array_equal(la.degree[:L], lb.degree[:L])
            and np.array_equal(la.component[:L], lb.component[:L])
            and la.families[:L] == lb.families[:L]
            and np.allclose(la.initial[:, :L], lb.initial[:, :L], rtol=0, atol=1e-14)
            and np.allclose(la.noise_coef[:, :L], lb.noise_coef[:, :L], rtol=0, atol=1e-14))
    if not same:
        raise ProblemError("a, b: the two solutions do not share their germs (different initial laws, "
                           "noise or dimensions), so their coefficients cannot be compared")
    return L


def coefficient_distance(a: Solution, b: Solution) -> pd.DataFrame:
    """Compute the L2 distance between the PCE coefficient trajectories of two solutions that share germs.

    Because the basis is orthonormal, ``sqrt(Σ_b (z_a,b(k) - z_b,b(k))²)`` is the distance
    ``E[(Z_a(k) - Z_b(k))²]^(1/2)`` of the two random variables realised on the same germs
    (e.g. two horizons of one problem, compared step by step from ``k = 0``).

    Parameters
    ----------
    a, b : Solution
        Two solutions of one problem (their common germs are those of the shorter horizon).

    Returns
    -------
    DataFrame
        ``k, variable, distance`` for the states (``k = 0..min N``) and inputs
        (``k = 0..min N - 1``); ``frame.attrs["l2"]`` holds the norm over the whole trajectory.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.scalar_noise()
    >>> d = st.coefficient_distance(st.solve(p, 20), st.solve(p, 40))
    >>> bool(d.query("variable == 'x' and k == 10")["distance"].iloc[0] < 1e-3)
    True
    """
    if not (isinstance(a, Solution) and isinstance(b, Solution)):
        raise ProblemError("a, b: expected two st.Solution objects")
    L = _shared_prefix(a, b)
    Nmin = min(a.N, b.N)
    P = a.problem
    frames = []
    for names, Ca, Cb, K in ((P.state_names, a.X, b.X, Nmin + 1), (P.input_names, a.U, b.U, Nmin)):
        diff = Ca[:K, :, :L] - Cb[:K, :, :L]
        # beyond L only one of them could have coefficients: none are born before Nmin
        extra = (np.sum(Ca[:K, :, L:] ** 2, axis=2) + np.sum(Cb[:K, :, L:] ** 2, axis=2))
        dist = np.sqrt(np.sum(diff ** 2, axis=2) + extra)
        frames.append(pd.DataFrame({"k": np.repeat(np.arange(K), len(names)),
                                    "variable": np.tile(np.asarray(names, dtype=object), K),
                                    "distance": dist.ravel()}))
    out = pd.concat(frames, ignore_index=True)
    out.attrs["l2"] = float(np.sqrt(np.sum(out["distance"] ** 2)))
    return out


def fixed_noise_experiment(problem: StochasticLQ, horizons: Iterable[int], x0s: int | ArrayLike,
                           seed: int | np.random.Generator | None = None, *, pairing: str = "product",
                           solutions: Mapping[int, Solution] | Sweep | None = None) -> pd.DataFrame:
    """Run the paper's fixed-noise experiment.

    One noise realisation, several initial states and horizons, each simulated under its optimal
    causal policy.

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    horizons : iterable of int
        The horizons ``N`` (positive).
    x0s : int or (s, n) array_like
        Initial states, or how many to draw from the problem's ``X0``.
    seed : int or Generator, optional
        Draws the noise sequence (length ``max(horizons)``) and, if asked, the initial states.
    pairing : {"product", "zip"}
        Every horizon with every initial state, or the i-th horizon with the i-th state.
    solutions : Sweep or dict N -> Solution, optional
        Reuse solved horizons (solved here otherwise).

    Returns
    -------
    DataFrame
        ``N, run, k, variable, value`` (``run`` indexes the initial state);
        ``frame.attrs["noise"]`` holds the noise sequence and ``frame.attrs["x0"]`` the initial
        states (lists).

    Examples
    --------
    >>> import stochtp as st
    >>> f = st.fixed_noise_experiment(st.examples.cstr(), [20, 30], 2, seed=1)
    >>> sorted(f["N"].unique().tolist()), sorted(f["run"].unique().tolist())
    ([20, 30], [0, 1])
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    try:
        hs = [check_horizon(N, "horizons") for N in horizons]
    except TypeError:
        raise ProblemError(f"horizons: expected an iterable of positive integers, got {horizons!r}") from None
    if not hs:
        raise ProblemError("horizons: expected at least one horizon")
    if pairing not in ("product", "zip"):
        raise ProblemError(f"pairing: expected 'product' or 'zip', got {pairing!r}")
    rng = np.random.default_rng(seed)
    M = max(hs)
    w = np.vstack([problem.noise(j).from_germs(problem.noise(j).sample_germs(1, rng)) for j in range(M)])
    if isinstance(x0s, (int, np.integer)) and not isinstance(x0s, (bool, np.bool_)):
        if x0s < 1:
            raise ProblemError(f"x0s: expected a positive number of initial states, got {x0s}")
        x0 = problem.x0.from_germs(problem.x0.sample_germs(int(x0s), rng)) if problem.x0.germs else \
            np.tile(problem.x0.mean, (int(x0s), 1))
    else:
        x0 = np.asarray(x0s, dtype=float)
        if x0.ndim == 1 and problem.n == 1:
            x0 = x0[:, None]
        if x0.ndim != 2 or x0.shape[1] != problem.n or x0.shape[0] < 1:
            raise ProblemError(f"x0s: expected a count or an array of shape (s, {problem.n}), got shape {x0.shape}")
    if pairing == "zip" and len(hs) != x0.shape[0]:
        raise ProblemError(f"x0s: pairing='zip' needs one initial state per horizon ({len(hs)}), got {x0.shape[0]}")
    sols = dict(_solutions(solutions)) if solutions is not None else {}
    pairs = [(N, i) for N in hs for i in range(x0.shape[0])] if pairing == "product" else \
        [(N, i) for i, N in enumerate(hs)]
    frames = []
    for N, i in pairs:
        if N not in sols:
            sols[N] = solve(problem, N)
        traj = sols[N].simulate(x0[i], w[:N])
        frames.append(traj.assign(N=N, run=i))
    out = pd.concat(frames, ignore_index=True)[["N", "run", "k", "variable", "value"]]
    out.attrs["noise"] = w.tolist()
    out.attrs["x0"] = x0.tolist()
    return out


# -- polynomial dynamics: moment distances -----------------------------------------------------------
@dataclass(frozen=True)
class PolynomialTurnpike(Turnpike):
    """The :class:`~stochtp.turnpike.Turnpike` of PCE solutions of a :class:`~stochtp.PolynomialOCP`.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    distances : DataFrame
        ``N, k, distance``: the distance of the joint law of all states and inputs at step
        ``k`` (states only at ``k = N``) to the stationary pair.
    by_variable : DataFrame
        ``N, k, variable, distance``: the same per state and input.
    counts : DataFrame
        ``N, count, steps``: the number of steps with ``distance > eps`` out of ``steps``.
    rate : Rate
        The fitted exponential bound.
    eps : float
        The threshold of the counts.
    metric : str
        The distance, one of ``METRICS`` (``"moments"``, ``"wasserstein2"``, ``"l2"``).
    reference : str
        Which law the distances are to (``"middle of the longest horizon, N = 100, k = 50"`` or
        ``"given"``).
    reference_moments : DataFrame
        ``variable, mean, variance`` of the reference.
    """

    reference: str = ""
    reference_moments: pd.DataFrame = field(default_factory=pd.DataFrame)


def holds_polynomial(sweep) -> bool:
    """Tell whether ``sweep`` holds PCE solutions of a :class:`~stochtp.PolynomialOCP`.

    Parameters
    ----------
    sweep : Sweep, dict, list, tuple or solution
        A sweep, a dict or a sequence of solutions, or one solution.

    Returns
    -------
    bool
        Whether its first solution is a :class:`~stochtp.PolynomialSolution`.
    """
    if isinstance(sweep, Sweep):
        values = list(sweep.solutions.values())
    elif isinstance(sweep, dict):
        values = list(sweep.values())
    elif isinstance(sweep, (list, tuple)):
        values = list(sweep)
    else:
        values = [sweep]
    return bool(values) and isinstance(values[0], PolynomialSolution)


def _polynomial_solutions(sweep) -> dict[int, PolynomialSolution]:
    if isinstance(sweep, Sweep):
        values = list(sweep.solutions.values())
    elif isinstance(sweep, dict):
        values = list(sweep.values())
    elif isinstance(sweep, PolynomialSolution):
        values = [sweep]
    else:
        values = list(sweep)
    if not values or not all(isinstance(v, PolynomialSolution) for v in values):
        raise ProblemError("sweep: expected st.PolynomialSolution objects (and nothing else)")
    first = values[0].problem
    if not all(v.problem is first for v in values):
        raise ProblemError("sweep: the solutions belong to different problems")
    sols = {v.N: v for v in values}
    if len(sols) != len(values):
        raise ProblemError("sweep: two solutions share a horizon N")
    return dict(sorted(sols.items()))


def polynomial_turnpike(sweep, reference: pd.DataFrame | None = None, *, eps: float = 1e-3,
                        metric: str = "moments") -> PolynomialTurnpike:
    """Measure the moment distances of PCE solutions over several horizons to a reference law.

    Parameters
    ----------
    sweep : Sweep, dict N -> PolynomialSolution, or list of them
        Solutions of one :class:`~stochtp.PolynomialOCP` over several horizons.
    reference : DataFrame, optional
        ``variable, mean, variance`` of the reference (``st.turnpike``'s ``stationary``); the middle
        step of the longest horizon by default (see the module notes).
    eps : float
        Threshold of the counts.
    metric : {"moments"}
        ``max_v max(|E v(k) − E v̄|, |V v(k) − V v̄|)`` over the states and inputs ``v``.

    Returns
    -------
    PolynomialTurnpike
        The distances, counts and fitted rate, with the reference law.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.PolynomialOCP(lambda x, u, w, th: x - 0.1 * x**3 + u + w, x0=st.Normal(1.5, 0.1),
    ...                      w=st.Normal(0, 0.1), stage_cost=lambda x, u: x[0]**2 + u[0]**2,
    ...                      degree=2, memory=1)
    >>> tp = st.turnpike(st.sweep(p, [10, 20]))
    >>> tp.reference
    'middle of the longest horizon, N = 20, k = 10'
    """
    sols = _polynomial_solutions(sweep)
    if isinstance(eps, (bool, np.bool_)) or not isinstance(eps, (int, float, np.floating)) \
            or not np.isfinite(eps) or eps <= 0:
        raise ProblemError(f"eps: expected a positive threshold, got {eps!r}")
    if metric != "moments":
        raise ProblemError(f"metric: a PolynomialOCP's turnpike is measured in moments ('moments'), got {metric!r}")
    P = next(iter(sols.values())).problem
    names = list(P.state_names) + list(P.input_names)
    if reference is None:
        Nmax = max(sols)
        kmid = Nmax // 2
        ref = sols[Nmax].moments.query("k == @kmid")[["variable", "mean", "variance"]].reset_index(drop=True)
        label = f"middle of the longest horizon, N = {Nmax}, k = {kmid}"
    else:
        if not isinstance(reference, pd.DataFrame) or not {"variable", "mean", "variance"} <= set(reference.columns):
            raise ProblemError("stationary: for the solutions of a PolynomialOCP, expected the reference as a "
                               "DataFrame with columns variable, mean, variance")
        ref = reference[["variable", "mean", "variance"]].reset_index(drop=True)
        missing = set(names) - set(ref["variable"])
        if missing:
            raise ProblemError(f"stationary: the reference has no moments of {sorted(missing)}")
        label = "given"
    rmean = dict(zip(ref["variable"], ref["mean"], strict=True))
    rvar = dict(zip(ref["variable"], ref["variance"], strict=True))
    rows, per_var = [], []
    for N, sol in sols.items():
        mom = sol.moments
        d = np.maximum(np.abs(mom["mean"].to_numpy() - mom["variable"].map(rmean).to_numpy()),
                       np.abs(mom["variance"].to_numpy() - mom["variable"].map(rvar).to_numpy()))
        frame = pd.DataFrame({"N": N, "k": mom["k"].to_numpy(), "variable": mom["variable"].to_numpy(),
                              "distance": d})
        per_var.append(frame)
        rows.append(frame.groupby(["N", "k"], as_index=False)["distance"].max())
    distances = pd.concat(rows, ignore_index=True)
    by_variable = pd.concat(per_var, ignore_index=True)
    counts = (distances.assign(away=distances["distance"] > eps).groupby("N", as_index=False)
              .agg(count=("away", "sum"), steps=("k", "size")))
    counts["count"] = counts["count"].astype(int)
    return PolynomialTurnpike(distances, by_variable, counts, fit_rate(distances), float(eps), metric,
                              reference=label, reference_moments=ref)


# -- closed-loop MPC on the true plant -----------------------------------------------------------
