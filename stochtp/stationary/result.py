"""The stationary laws a solve returns: :class:`Stationary` (one pair), :class:`PeriodicStationary`
and its phases (:class:`StationaryPhase`), with their moments, chance constraints and chaos over the
past noise."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ..density import ScalarChaos
from ..distributions import VectorChaos
from ..errors import ProblemError, SolveError
from ..problem import StochasticLQ
from ..records import Record
from ..settings import DEFAULT_SETTINGS
from ..solution import CONSTRAINT_COLUMNS


@dataclass(frozen=True)
class ActiveConstraint:
    """One side of a chance constraint that binds at the stationary optimum.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    index : int
        The constraint's position in ``problem.chance``.
    side : {"lower", "upper"}
        The side that binds.
    label : str
        The constraint's label, e.g. ``"P[-1.6 ≤ x ≤ 1.6] ≥ 0.8"``.
    """

    index: int
    side: str
    label: str

    def __str__(self) -> str:
        return f"{self.label} ({self.side})"


@dataclass(frozen=True)
class StationaryStats(Record):
    """What the solve of a stationary law did: a typed, read-only record.

    As :class:`~stochtp.SolverStats` is a :class:`~stochtp.Solution`'s.  Each parameter is kept as
    the attribute of the same name.

    Parameters
    ----------
    solver_status : str, default ""
        ``"closed_form"`` (the steady-state QP, DARE and Lyapunov equation) or Clarabel's status of
        the last cone program.
    iterations : int, default 0
        Solver iterations (0 in closed form).
    solve_s : float, default 0.0
        Seconds of the solve (0 where not timed).
    check : dict or None, default None
        The residuals of the a-posteriori check: ``spectral_radius`` (of ``A - BK``),
        ``lyapunov_residual``, ``steady_state_residual``, ``chance_violation`` and, for a periodic
        orbit, ``monodromy_spectral_radius`` (of ``(A - BK)^period``).
    lags : int or None, default None
        Free lags of the last cone program (``"conic"`` only, as the five below).
    solves : int or None, default None
        Cone programs solved.
    conic_cost : float or None, default None
        The cost of the last cone program (an upper bound).
    violated_by_unconstrained : list of str, optional
        The tightened constraints the unconstrained pair violates (empty by default).
    polish : dict or None, default None
        The exact refinement: ``converged``, its Newton iterations, residual and active-set
        rounds, or the ``reason`` it failed.
    multipliers : dict, optional
        ``"label (side)" -> μ`` of the binding sides (empty by default).
    variance_weights : dict, optional
        ``label -> ν`` of the tightened constraints' variance weights (empty by default).
    deterministic_outputs : list of str, optional
        The rows whose output has zero variance at the optimum (empty by default).
    period, phase : int or None, default None
        The period of a periodic orbit and the phase of one of its phases.
    """

    solver_status: str = ""
    iterations: int = 0
    solve_s: float = 0.0
    check: dict | None = None
    lags: int | None = None
    solves: int | None = None
    conic_cost: float | None = None
    violated_by_unconstrained: list = field(default_factory=list)
    polish: dict | None = None
    multipliers: dict = field(default_factory=dict)
    variance_weights: dict = field(default_factory=dict)
    deterministic_outputs: list = field(default_factory=list)
    period: int | None = None
    phase: int | None = None


class _StationaryLaw:
    """The law of a stationary pair ``(X, U)`` with ``U - ū = -K (X - x̄)``: its moments, its
    chance constraints and its chaos over the past noise (the shared part of :class:`Stationary`
    and :class:`StationaryPhase`)."""

    def __init__(self, problem: StochasticLQ, xbar, ubar, K, Sigma, *, method: str,
                 stats: StationaryStats | None = None, tol: float = DEFAULT_SETTINGS.stationary.active_tol):
        self.problem = problem
        self.state_mean = np.asarray(xbar, dtype=float).reshape(problem.n)
        self.input_mean = np.asarray(ubar, dtype=float).reshape(problem.m)
        self.gain = np.asarray(K, dtype=float).reshape(problem.m, problem.n)
        S = np.asarray(Sigma, dtype=float).reshape(problem.n, problem.n)
        self.state_covariance = 0.5 * (S + S.T)
        self.method = method
        self.stats = StationaryStats() if stats is None else stats
        self._tol = tol

    # -- moments -----------------------------------------------------------------------------
    @property
    def closed_loop(self) -> np.ndarray:
        """``A - B K``."""
        return self.problem.A - self.problem.B @ self.gain

    @property
    def mean(self) -> np.ndarray:
        """Mean of ``(X, U)``: ``(x̄, ū)``, shape (n + m,)."""
        return np.concatenate([self.state_mean, self.input_mean])

    @property
    def covariance(self) -> np.ndarray:
        """Joint covariance of ``(X, U)``: ``[[Σ, -ΣK'], [-KΣ, KΣK']]``."""
        return joint_covariance(self.state_covariance, self.gain)

    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``variable, mean, variance`` (states then inputs).

        The columns of :attr:`stochtp.Solution.moments` without ``k``, the law being the same at
        every step.
        """
        return pd.DataFrame({"variable": list(self.problem.variables), "mean": self.mean,
                             "variance": np.diag(self.covariance).copy()})

    @cached_property
    def stage_cost(self) -> float:
        """``E[x'Qx + u'Ru + 2x'Su + q'x + r'u] + Σ weight·V[c'x + d'u]`` at stationarity."""
        return stationary_stage_cost(self.problem, self.state_mean, self.input_mean, self.state_covariance,
                                     self.gain)

    # -- constraints -------------------------------------------------------------------------
    @cached_property
    def constraints(self) -> pd.DataFrame:
        """Frame of the chance constraints, one row per constraint and side.

        Its columns are ``constraint, label, side, bound, mean, std, tightening, margin, prob,
        active``: the columns of :meth:`stochtp.Solution.constraint_report` (without its ``k`` and sampled
        probabilities, the law being the same at every step): ``margin`` is the distance of
        ``mean ± tightening·std`` inside the side's ``bound``, ``prob`` the probability promised,
        ``active`` whether the side binds (``margin`` within ``Settings.stationary.active_tol`` of
        the row's scale). A property: it takes no argument.
        """
        rows = []
        for row in self.problem.chance_rows:
            mean, std = self._output_moments(row.c, row.d)
            for side, bound in row.sides:
                margin = row.margin(side, mean, std)
                rows.append({"constraint": row.index, "label": row.label, "side": side, "bound": bound,
                             "mean": mean, "std": std, "tightening": row.tightening, "margin": margin,
                             "prob": row.prob, "active": bool(margin <= self._tol * row.scale)})
        return pd.DataFrame(rows, columns=[*CONSTRAINT_COLUMNS, "active"])

    @cached_property
    def active(self) -> list[ActiveConstraint]:
        """The chance-constraint sides that bind at the optimum."""
        f = self.constraints
        return [ActiveConstraint(int(r.constraint), str(r.side), str(r.label))
                for r in f.itertuples() if r.active]

    def _output_moments(self, c: np.ndarray, d: np.ndarray) -> tuple[float, float]:
        cd = np.concatenate([c, d])
        return float(cd @ self.mean), float(np.sqrt(max(cd @ self.covariance @ cd, 0.0)))

    # -- the infinite PCE --------------------------------------------------------------------
    def _lag_step(self, i: int) -> int:
        """The step ``j`` whose law ``problem.noise(j)`` is the law of ``W(-1-i)``."""
        return 0

    @cached_property
    def truncation(self) -> int:
        """Number of past noise steps kept.

        The remainder ``Acl^T Σ Acl'^T`` of the series is below 1e-12 of the variance (trace).
        """
        return truncation_length(self.closed_loop, self.state_covariance)

    def _output_row(self, variable) -> tuple[np.ndarray, np.ndarray, str]:
        """``(c, d, name)`` of a state or input given by name."""
        c, d = self.problem.output(variable)
        return c, d, variable

    def chaos(self, variable: str) -> ScalarChaos:
        """Return the (truncated) stationary chaos of one state or input.

        ``c'X̄ + d'Ū = c'x̄ + d'ū + Σ_i (c - K'd)' Acl^i E (W(-1-i) - E W)``.

        Parameters
        ----------
        variable : str
            The name of a state or an input.

        Returns
        -------
        ScalarChaos
            The chaos over the :attr:`truncation` past noise steps.
        """
        c, d, _ = self._output_row(variable)
        return self._output_chaos(c, d)

    def _output_chaos(self, c, d) -> ScalarChaos:
        row = c - self.gain.T @ d  # X̄ - x̄ enters c'X + d'U through c - K'd
        families, coefs = [], []
        powers = _closed_loop_rows(row, self.closed_loop, self.truncation) @ self.problem.E  # (T, n_w)
        for i in range(self.truncation):
            noise: VectorChaos = self.problem.noise(self._lag_step(i))
            for g in noise.germs:
                a = powers[i] @ g.coefficients
                if np.any(a != 0):
                    families.append(g.family)
                    coefs.append(a)
        mean = float(c @ self.state_mean + d @ self.input_mean)
        return ScalarChaos(mean, tuple(families), tuple(coefs))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> pd.DataFrame:
        """Draw ``n`` realisations of the stationary pair from its PCE.

        Each draw uses ``truncation`` past noise steps, sampled through their germs (so
        non-Gaussian noise keeps its law).

        Parameters
        ----------
        n : int
            The number of draws, ``>= 1``.
        seed : int or numpy.random.Generator, optional
            The seed of the germs' draws.

        Returns
        -------
        DataFrame
            ``sample, variable, value``.
        """
        X, U = self.sample_arrays(n, seed)
        P = self.problem
        V = np.hstack([X, U])
        return pd.DataFrame({"sample": np.repeat(np.arange(n), P.n + P.m),
                             "variable": np.tile(np.asarray(P.variables, dtype=object), n),
                             "value": V.ravel()})

    def sample_arrays(self, n: int, seed: int | np.random.Generator | None = None):
        """Draw realisations as arrays: states ``(n, n_x)`` and inputs ``(n, n_u)``.

        Parameters
        ----------
        n : int
            The number of draws, ``>= 1``.
        seed : int or numpy.random.Generator, optional
            The seed of the germs' draws.

        Returns
        -------
        states : ndarray
            Shape ``(n, n_x)``.
        inputs : ndarray
            Shape ``(n, n_u)``.
        """
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ProblemError(f"n: expected a positive number of samples, got {n!r}")
        rng = np.random.default_rng(seed)
        P, T = self.problem, self.truncation
        steps = np.array([self._lag_step(i) for i in range(T)])
        # fluctuations of W(-1-i), i = 0..T-1: (n, T, n_w)
        dw = np.zeros((n, T, P.nw))
        for step in np.unique(steps):
            lags = np.flatnonzero(steps == step)
            for g in P.noise(int(step)).germs:
                z = g.family.sample((n, lags.size), rng)
                dw[:, lags] += g.family.evaluate(g.degree, z)[..., 1:] @ g.coefficients.T
        powers = np.stack(_closed_loop_powers(self.closed_loop, T))  # (T, n, n)
        dx = np.einsum("tij,jw,stw->si", powers, P.E, dw)
        X = self.state_mean + dx
        U = self.input_mean - dx @ self.gain.T
        return X, U

    def pdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Evaluate the density of one stationary state or input at ``x``.

        Exact for degree-1 noise; see :mod:`stochtp.density`.

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        x : array_like
            The points.

        Returns
        -------
        ndarray
            The density at ``x``.
        """
        return self.chaos(variable).pdf(x)

    def cdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Evaluate the distribution function of one stationary state or input at ``x``.

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        x : array_like
            The points.

        Returns
        -------
        ndarray
            ``P[variable ≤ x]``, of the shape of ``x``.
        """
        return self.chaos(variable).cdf(x)

    def probability(self, variable: str, lower: float | None = None, upper: float | None = None) -> float:
        """Compute ``P[lower ≤ variable ≤ upper]`` under the stationary distribution.

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        lower, upper : float or None, default None
            The bounds; ``None`` for no bound on that side.

        Returns
        -------
        float
            The probability.
        """
        return self.chaos(variable).probability(lower, upper)


class Stationary(_StationaryLaw):
    """The optimal stationary pair of a problem (see :func:`stationary`).

    Parameters
    ----------
    problem : StochasticLQ
        The problem, kept as the attribute ``problem``.
    xbar, ubar : array_like
        The means ``x̄`` (n,) and ``ū`` (m,), kept as :attr:`state_mean` and :attr:`input_mean`.
    K : array_like
        The gain (m, n): ``U - ū = -K (X - x̄)``, kept as :attr:`gain`.
    Sigma : array_like
        The state covariance ``Σ`` (n, n), kept (symmetrised) as :attr:`state_covariance`.
    method : str
        ``"riccati"`` (steady-state QP + DARE/Lyapunov: no chance constraint binds) or
        ``"conic"`` (the cone program and its exact refinement); kept as the attribute ``method``.
    stats : StationaryStats, optional
        What the solve did, kept as the attribute ``stats`` (an empty record by default):
        ``solver_status`` (``"closed_form"`` or Clarabel's status of the last cone program),
        ``iterations``, ``solve_s`` and the a-posteriori residuals in ``check``
        (``spectral_radius``, ``lyapunov_residual``, ``steady_state_residual``,
        ``chance_violation``).  For ``"conic"`` also: ``lags``, ``solves``, ``conic_cost``,
        ``polish``, ``multipliers``, ``variance_weights``, ``deterministic_outputs`` and
        ``violated_by_unconstrained`` (see :class:`StationaryStats`).
    tol : float, default ``STATIONARY_ACTIVE_TOL``
        The tolerance of :attr:`active` (``Settings.stationary_active_tol``): a side binds when its
        margin is within ``tol`` of the row's scale.

    Attributes
    ----------
    stage_cost : float
        The optimal stationary stage cost (expected cost plus variance penalties).
    active : list of ActiveConstraint
        The chance-constraint sides that bind (empty when none does).
    """

    def __repr__(self) -> str:
        act = ", ".join(map(str, self.active)) or "none"
        return (f"Stationary(method={self.method!r}, stage_cost={self.stage_cost:.6g}, "
                f"mean={np.round(self.mean, 6).tolist()}, active=[{act}])")


def joint_covariance(Sigma: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``Cov(X, U)`` for ``U - ū = -K (X - x̄)``."""
    SK = Sigma @ K.T
    return np.block([[Sigma, -SK], [-SK.T, K @ SK]])


def stationary_stage_cost(P: StochasticLQ, xbar, ubar, Sigma, K) -> float:
    """Stage cost of a stationary pair: mean part plus ``tr(W̃ Cov(X, U))``."""
    Qt, Rt, St = P.fluctuation_weights
    W = np.block([[Qt, St], [St.T, Rt]])
    mean = xbar @ P.Q @ xbar + ubar @ P.R @ ubar + 2 * xbar @ P.S @ ubar + P.q @ xbar + P.r @ ubar
    return float(mean + np.sum(W * joint_covariance(Sigma, K)))


def _closed_loop_powers(Acl: np.ndarray, T: int) -> list[np.ndarray]:
    out, M = [], np.eye(Acl.shape[0])
    for _ in range(T):
        out.append(M)
        M = Acl @ M
    return out


def _closed_loop_rows(row: np.ndarray, Acl: np.ndarray, T: int) -> np.ndarray:
    """``row' Acl^i`` for i = 0..T-1, shape (T, n)."""
    out = np.empty((T, Acl.shape[0]))
    v = row.astype(float)
    for i in range(T):
        out[i] = v
        v = v @ Acl
    return out


def truncation_length(Acl: np.ndarray, Sigma: np.ndarray, rel: float = 1e-12, cap: int = 100_000) -> int:
    """Smallest ``T`` with ``tr(Acl^T Σ Acl'^T) ≤ rel·tr(Σ)`` (the remainder of the series)."""
    total = float(np.trace(Sigma))
    if total <= 0:
        return 1
    M, T = Sigma.copy(), 0
    while float(np.trace(M)) > rel * total:
        M = Acl @ M @ Acl.T
        T += 1
        if T > cap:
            raise SolveError(f"the stationary series does not converge within {cap} terms "
                             f"(spectral radius of A - BK = {max(abs(np.linalg.eigvals(Acl))):.6g})",
                             status="not_stable")
    return max(T, 1)


class StationaryPhase(_StationaryLaw):
    """One phase of a :class:`PeriodicStationary` orbit: the law of ``(X(k), U(k))`` at the
    steps ``k ≡ phase (mod period)``.

    It has the moments, chance-constraint frame, chaos, samples and densities of
    :class:`Stationary`, with the periodic noise: ``X(k) - x̄(phase) =
    Σ_i (A-BK)^i E (W(k-1-i) - E W(k-1-i))``.  Its ``stage_cost`` is the expected stage cost at
    this phase.  It is not a :class:`Stationary` (whose consumers assume time-invariant laws).

    Made by :class:`PeriodicStationary`, which passes its own ``problem``, ``method`` and
    ``period``; ``state_mean``, ``input_mean``, ``gain``, ``state_covariance`` and ``stats`` are
    as in :class:`Stationary`, for this phase.

    Parameters
    ----------
    orbit : PeriodicStationary
        The orbit, kept as the attribute ``orbit``.
    phase : int
        The phase, ``0..period-1``, kept as the attribute ``phase``.
    xbar, ubar : array_like
        The means ``x̄(phase)`` (n,) and ``ū(phase)`` (m,), kept as :attr:`state_mean` and
        :attr:`input_mean`.
    K : array_like
        The gain (m, n), kept as :attr:`gain`.
    Sigma : array_like
        The state covariance ``Σ(phase)`` (n, n), kept (symmetrised) as :attr:`state_covariance`.
    tol : float, default ``STATIONARY_ACTIVE_TOL``
        The tolerance of :attr:`active`, as in :class:`Stationary`.
    """

    def __init__(self, orbit: PeriodicStationary, phase: int, xbar, ubar, K, Sigma, *, tol: float = DEFAULT_SETTINGS.stationary.active_tol):
        super().__init__(orbit.problem, xbar, ubar, K, Sigma, method=orbit.method,
                         stats=StationaryStats(solver_status="closed_form", phase=int(phase), period=orbit.period),
                         tol=tol)
        self.orbit = orbit
        self.phase = int(phase)
        self.period = orbit.period

    def _lag_step(self, i: int) -> int:
        return (self.phase - 1 - i) % self.period

    @cached_property
    def truncation(self) -> int:
        """Number of past noise steps kept.

        As :attr:`Stationary.truncation`, for the largest covariance of the orbit.
        """
        return max(truncation_length(self.closed_loop, S) for S in self.orbit.state_covariance)

    def __repr__(self) -> str:
        return (f"StationaryPhase(phase={self.phase}, period={self.period}, stage_cost={self.stage_cost:.6g}, "
                f"mean={np.round(self.mean, 6).tolist()})")


class PeriodicStationary:
    """The optimal periodic orbit of a problem with periodic noise (see :func:`periodic_stationary`).

    The orbit is ``period`` laws, one per phase: ``(X(k), U(k))`` for ``k ≡ j (mod period)``
    has the mean ``(x̄(j), ū(j))`` and the state covariance ``Σ(j)``, with the time-invariant
    fluctuation gain ``U - ū(j) = -K (X - x̄(j))``.

    Parameters
    ----------
    problem : StochasticLQ
        The problem, kept as the attribute ``problem``.
    period : int
        The period, kept as the attribute ``period``.
    xbar, ubar : array_like
        The means ``x̄(j)`` (period, n) and ``ū(j)`` (period, m), kept as :attr:`state_mean` and
        :attr:`input_mean`.
    K : array_like
        The time-invariant gain (m, n), the DARE gain: :attr:`gain` holds it per phase.
    Sigma : array_like
        The state covariances ``Σ(j)`` (period, n, n), kept as :attr:`state_covariance`.
    stats : StationaryStats, optional
        What the solve did, kept as the attribute ``stats``: ``solver_status``
        (``"closed_form"``), ``iterations`` (0), ``period`` and in ``check`` the a-posteriori
        residuals ``spectral_radius`` (of ``A - BK``), ``monodromy_spectral_radius`` (of
        ``(A - BK)^period``), ``lyapunov_residual``, ``steady_state_residual`` (of the periodic
        mean dynamics) and ``chance_violation``.  By default a record of the ``period`` only.
    tol : float, default ``STATIONARY_ACTIVE_TOL``
        The tolerance of :attr:`active`, as in :class:`Stationary`.

    Attributes
    ----------
    phases : tuple of StationaryPhase
        One per phase (``at(k)`` picks phase ``k mod period``).
    method : str
        ``"riccati"``: the periodic KKT system, the DARE and the periodic Lyapunov equation.
    stage_cost : float
        The average stage cost over one period (expected cost plus variance penalties).
    stage_costs : ndarray
        The expected stage cost of each phase, (period,).
    """

    def __init__(self, problem: StochasticLQ, period: int, xbar, ubar, K, Sigma, *,
                 stats: StationaryStats | None = None, tol: float = DEFAULT_SETTINGS.stationary.active_tol):
        p, n, m = int(period), problem.n, problem.m
        self.problem = problem
        self.period = p
        self.method = "riccati"
        self.stats = StationaryStats(solver_status="closed_form", period=p) if stats is None else stats
        xbar = np.asarray(xbar, dtype=float).reshape(p, n)
        ubar = np.asarray(ubar, dtype=float).reshape(p, m)
        Sigma = np.asarray(Sigma, dtype=float).reshape(p, n, n)
        K = np.asarray(K, dtype=float).reshape(m, n)
        self.phases = tuple(StationaryPhase(self, j, xbar[j], ubar[j], K, Sigma[j], tol=tol) for j in range(p))

    def at(self, k: int) -> StationaryPhase:
        """Return the phase of step ``k``: ``phases[k mod period]``.

        Parameters
        ----------
        k : int
            A step (any integer).

        Returns
        -------
        StationaryPhase
            The law of ``(X(k), U(k))``.
        """
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise ProblemError(f"k: expected an integer step, got {k!r}")
        return self.phases[int(k) % self.period]

    # -- per-phase arrays ---------------------------------------------------------------------
    @property
    def state_mean(self) -> np.ndarray:
        """``x̄(j)`` per phase, (period, n)."""
        return np.stack([ph.state_mean for ph in self.phases])

    @property
    def input_mean(self) -> np.ndarray:
        """``ū(j)`` per phase, (period, m)."""
        return np.stack([ph.input_mean for ph in self.phases])

    @property
    def gain(self) -> np.ndarray:
        """``K`` per phase, (period, m, n) (all equal: the DARE gain)."""
        return np.stack([ph.gain for ph in self.phases])

    @property
    def state_covariance(self) -> np.ndarray:
        """``Σ(j)`` per phase, (period, n, n)."""
        return np.stack([ph.state_covariance for ph in self.phases])

    @property
    def mean(self) -> np.ndarray:
        """Means of ``(X, U)`` per phase, (period, n + m)."""
        return np.stack([ph.mean for ph in self.phases])

    @property
    def covariance(self) -> np.ndarray:
        """Joint covariances of ``(X, U)`` per phase, (period, n + m, n + m)."""
        return np.stack([ph.covariance for ph in self.phases])

    @property
    def closed_loop(self) -> np.ndarray:
        """``A - B K`` (time-invariant)."""
        return self.phases[0].closed_loop

    @property
    def monodromy(self) -> np.ndarray:
        """``(A - B K)^period``: the map of the fluctuations over one period."""
        return np.linalg.matrix_power(self.closed_loop, self.period)

    # -- frames and costs ---------------------------------------------------------------------
    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``phase, variable, mean, variance`` (per phase: states then inputs).

        The columns of :attr:`stochtp.Solution.moments`, with the phase ``k mod period`` in the
        place of ``k``.
        """
        frames = [ph.moments.assign(phase=ph.phase) for ph in self.phases]
        return pd.concat(frames, ignore_index=True)[["phase", "variable", "mean", "variance"]]

    @cached_property
    def stage_costs(self) -> np.ndarray:
        """The expected stage cost of each phase, (period,)."""
        return np.array([ph.stage_cost for ph in self.phases])

    @cached_property
    def stage_cost(self) -> float:
        """The average stage cost over one period."""
        return float(self.stage_costs.mean())

    @cached_property
    def constraints(self) -> pd.DataFrame:
        """:attr:`Stationary.constraints` per phase, with a first column ``phase``."""
        frames = [ph.constraints.assign(phase=ph.phase) for ph in self.phases]
        out = pd.concat(frames, ignore_index=True)
        return out[["phase"] + [c for c in out.columns if c != "phase"]]

    @cached_property
    def active(self) -> list[tuple[int, ActiveConstraint]]:
        """``(phase, side)`` of the chance-constraint sides at their bound.

        Within the tolerance ``Settings.stationary.active_tol``.
        """
        return [(ph.phase, a) for ph in self.phases for a in ph.active]

    def __repr__(self) -> str:
        return (f"PeriodicStationary(period={self.period}, method={self.method!r}, "
                f"stage_cost={self.stage_cost:.6g}, mean={np.round(self.mean, 6).tolist()})")
