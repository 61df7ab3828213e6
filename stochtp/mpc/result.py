"""What ``st.mpc`` returns: :class:`ClosedLoop` (the realised states, inputs and noise, the path of
every step), its stats (:class:`ClosedLoopStats`), summary and violations frames and its comparison
with the optimal stationary pair (:class:`StationaryComparison`; the figure is
:func:`stochtp.plotting.closed_loop_trajectories`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from ..errors import ProblemError
from ..metrics import gaussian_w2
from ..records import Record
from ..stationary import stationary as _stationary
from .controller import EXPLICIT, RESOLVED, SOFTENED


def _ensemble_moments(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and unbiased variance over the runs (axis 0), skipping NaN (stopped runs).

    The arithmetic of ``np.nanmean`` / ``np.nanvar(ddof=1)``, but a slice with no finite value
    has a NaN mean and one with fewer than two a NaN variance, without a RuntimeWarning.
    """
    ok = np.isfinite(V)
    cnt = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, np.where(ok, V, 0.0).sum(axis=0) / np.maximum(cnt, 1), np.nan)
        dev = np.where(ok, V - mean, 0.0)
        var = np.where(cnt > 1, (dev * dev).sum(axis=0) / np.maximum(cnt - 1, 1), np.nan)
    return mean, var


@dataclass(frozen=True)
class ClosedLoopStats(Record):
    """What the :func:`~stochtp.mpc` call of a :class:`ClosedLoop` did: a typed, read-only record.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    wall_s : float, default 0.0
        Seconds of the whole call.
    builds : int, default 0
        Transcription builds over all workers.
    chunks : int, default 0
        The chunks the runs were split into.
    method : str, default ""
        The ``method=`` of the OCP solves.
    screen : bool, default False
        Whether the explicit screen was on.
    soften : float or None, default None
        The penalty weight of the softened OCP (``None`` when off).
    seed : int or None, default None
        The entropy of the root ``SeedSequence``.
    """

    wall_s: float = 0.0
    builds: int = 0
    chunks: int = 0
    method: str = ""
    screen: bool = False
    soften: float | None = None
    seed: int | None = None


#: The columns of :meth:`ClosedLoop.summarize` (and :attr:`ClosedLoop.summary`), in order.
SUMMARY_COLUMNS = ("N", "steps", "runs", "completed", "burn_in", "cost", "std_error", "ci_low", "ci_high", "level",
                   "solves", "explicit", "nlp", "softened", "median_s", "mean_s", "p95_s", "max_s",
                   "nlp_median_s", "nlp_iterations", "total_s", "wall_s", "builds", "failures", "reached")

#: The columns of :meth:`ClosedLoop.violations` (and of ``PolynomialClosedLoop.violations``).
VIOLATION_COLUMNS = ("constraint", "label", "k", "runs", "violations", "frequency", "ci_low", "ci_high", "prob")


@dataclass
class StationaryComparison:
    """The closed loop against the optimal stationary pair.

    Made by :meth:`ClosedLoop.compare`.  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    cost : DataFrame
        One row: ``closed_loop, ci_low, ci_high, stationary, gap, within_ci`` (NaN interval and
        ``within_ci`` false with fewer than two completed runs).
    moments : DataFrame
        ``k, variable, mean, variance, runs, stationary_mean, stationary_variance``: the closed-loop
        ensemble moments at each step (:attr:`ClosedLoop.moments`) beside the stationary pair's.
    distance : DataFrame
        ``k, moments, wasserstein2``: the metrics of :func:`stochtp.turnpike` between the
        closed-loop ensemble of ``(X(k), U(k))`` (states only at ``k = steps``) and the
        stationary pair: ``moments`` is ``max_v max(|E v - E v̄|, |V v - V v̄|)`` over the
        variables, ``wasserstein2`` the W2 distance of the moments (Bures formula: exact for
        Gaussians, Gelbrich's lower bound otherwise).
    """

    cost: pd.DataFrame
    moments: pd.DataFrame
    distance: pd.DataFrame


class ClosedLoop:
    """Closed-loop trajectories of :func:`mpc` and what they say.

    Made by :func:`mpc`.  Each parameter is kept as the attribute of the same name (the rows of
    ``failures``, ``softened`` and ``softening`` as DataFrames, ``stats`` as a
    :class:`ClosedLoopStats`).

    Parameters
    ----------
    problem : StochasticLQ
        With the law of the runs' initial state as its ``x0``.
    N : int
        The horizon of the OCP solved at each step.
    steps : int
        The closed-loop steps of each run.
    states : (runs, steps+1, n) array
        NaN after a run's failure.
    inputs : (runs, steps, m) array
        The applied inputs, NaN after a run's failure.
    noise : (runs, steps, n_w) array
        The realised noise.
    solve_s : (runs, steps) array
        Seconds of each step's OCP solve (an explicit step carries its share of the batched
        check of its chunk's runs; a re-solved step its re-solve on top, a softened step the
        hard and the softened solve).
    path : (runs, steps) int array
        ``0`` explicit solution, ``1`` OCP re-solve, ``2`` softened OCP (the hard OCP was
        proved infeasible from the measured state), ``-1`` not reached.
    iterations : (runs, steps) int array
        Solver iterations of each re-solved (softened: of the softened) step; 0 for explicit steps.
    failures : list of dict
        ``run, k, status, error, message, attempts`` of every run that stopped: its OCP failed and
        was not softened (the run stops there); ``attempts`` the solver runs of that OCP's solve (a
        tuple of :class:`~stochtp.Attempt`).
    stats : ClosedLoopStats or mapping
        ``wall_s`` (the whole call), ``builds`` (transcription builds over all workers),
        ``chunks``, ``method``, ``screen``, ``soften`` (the penalty weight, ``None`` when off),
        ``seed`` (the root SeedSequence's entropy).
    softened : list of dict, optional
        ``run, k, status, constraint, step, slack, slack_sum, violation`` of every softened step: the
        status of the hard solve (``"PrimalInfeasible"`` with a certificate, ``"infeasible_initial"``
        for a measured state outside a state constraint), the index in ``problem.chance`` of the
        constraint that proves the infeasibility and its step in the OCP's horizon (the cone the
        certificate weighs most; ``0`` for the measured state; ``-1`` for both where the hard solve
        stalled without a certificate, e.g. ``"MaxIterations"`` at the boundary of feasibility), the
        largest slack of the softened solve and the sum of its slacks (the softening it used, in the
        constraints' units), and how far the measured state lies outside the bounds of the chance
        constraints, the largest over them (0 inside every one).  The softened SOCP leaves out the
        constraints at ``k = 0`` on the measured state, which no input changes: a measured state
        beyond a bound shows in ``violation``, not in the slacks.
    softening : list of dict, optional
        ``run, k, constraint, label, measured, violation, slack, slack_sum``: one row per softened
        step and chance constraint, its output at the measured state (NaN for a constraint on an
        input), how far that lies outside its bounds (0 inside, NaN for a constraint on an input),
        and the largest slack and the sum of the slacks of its cones in the softened solve.

    Attributes
    ----------
    runs : int
        The number of runs.
    summary : DataFrame
        :meth:`summarize` with ``burn_in = 0`` and 95 % intervals: one row.
    stage_costs : (runs, steps) array
        The realised stage costs (NaN where a run stopped).
    """

    def __init__(self, problem, N, steps, states, inputs, noise, solve_s, path, iterations, failures, stats,
                 softened=None, softening=None):
        self.problem, self.N, self.steps = problem, N, steps
        self.states, self.inputs, self.noise = states, inputs, noise
        self.solve_s, self.path, self.iterations = solve_s, path, iterations
        self.failures = pd.DataFrame(failures, columns=["run", "k", "status", "error", "message", "attempts"])
        self.softened = pd.DataFrame(softened or [], columns=["run", "k", "status", "constraint", "step", "slack",
                                                              "slack_sum", "violation"])
        self.softening = pd.DataFrame(softening or [], columns=["run", "k", "constraint", "label", "measured",
                                                                "violation", "slack", "slack_sum"])
        self.stats = stats if isinstance(stats, ClosedLoopStats) else ClosedLoopStats(**stats)

    @classmethod
    def _from_chunks(cls, problem, N, steps, results, *, seed, method, screen, soften, wall_s):
        order = np.argsort(np.concatenate([r["runs"] for r in results]))
        cat = {key: np.concatenate([r[key] for r in results])[order]
               for key in ("X", "U", "W", "solve_s", "path", "iterations")}

        def by_step(key):  # stable: the rows of one step keep their order
            return sorted((f for r in results for f in r[key]), key=lambda f: (f["run"], f["k"]))

        stats = ClosedLoopStats(wall_s=wall_s, builds=int(sum(r["builds"] for r in results)),
                                chunks=len(results), method=method, screen=bool(screen), soften=soften,
                                seed=seed.entropy)
        return cls(problem, N, steps, cat["X"], cat["U"], cat["W"], cat["solve_s"], cat["path"],
                   cat["iterations"], by_step("failures"), stats, softened=by_step("softened"),
                   softening=by_step("softening"))

    @property
    def runs(self) -> int:
        """The number of runs."""
        return self.states.shape[0]

    @cached_property
    def completed(self) -> np.ndarray:
        """Boolean mask of the runs that completed every step."""
        return np.all(np.isfinite(self.inputs), axis=(1, 2))

    # -- frames ------------------------------------------------------------------------------
    @cached_property
    def trajectories(self) -> pd.DataFrame:
        """Long frame ``run, k, variable, value`` (states k = 0..steps, inputs k = 0..steps-1).

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.cstr(), 10, 3, runs=2, seed=0, progress=False)
        >>> cl.trajectories.shape[0]              # 2 runs × (4 steps × 2 states + 3 steps × 1 input)
        22
        """
        P = self.problem
        frames = []
        for names, V in ((P.state_names, self.states), (P.input_names, self.inputs)):
            R, K, d = V.shape
            frames.append(pd.DataFrame({
                "run": np.repeat(np.arange(R), K * d), "k": np.tile(np.repeat(np.arange(K), d), R),
                "variable": np.tile(np.asarray(names, dtype=object), R * K), "value": V.ravel()}))
        out = pd.concat(frames, ignore_index=True)
        return out[np.isfinite(out["value"].to_numpy())].reset_index(drop=True)

    @cached_property
    def stage_costs(self) -> np.ndarray:
        """Realised stage costs ``(runs, steps)`` (NaN where a run stopped).

        A property, as :attr:`stochtp.Solution.stage_costs`:
        ``x'Qx + u'Ru + 2x'Su + q'x + r'u``, plus for each variance penalty
        ``weight·(y - ȳ_k)²`` with ``ȳ_k`` the ensemble mean of ``y = c'x + d'u`` at step ``k``,
        so that the mean over runs is the empirical expected stage cost of the problem.
        """
        P = self.problem
        X, U = self.states[:, :-1], self.inputs
        cost = (np.einsum("rki,ij,rkj->rk", X, P.Q, X) + np.einsum("rki,ij,rkj->rk", U, P.R, U)
                + 2 * np.einsum("rki,ij,rkj->rk", X, P.S, U) + X @ P.q + U @ P.r)
        for c, d, w in P.variance_rows:
            y = X @ c + U @ d
            cost = cost + w * (y - _ensemble_moments(y)[0]) ** 2
        return cost

    @property
    def moments(self) -> pd.DataFrame:
        """Ensemble moments at each step: ``k, variable, mean, variance, runs``.

        Unbiased; NaN variance where fewer than two runs are alive; ``runs`` the runs alive at that
        step.
        The columns of :attr:`Solution.moments` (``k, variable, mean, variance``), in its order, with
        ``runs`` after them.  A property, as :attr:`Solution.moments` (a new frame at each access).

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 3, runs=4, seed=0, progress=False)
        >>> list(cl.moments.columns)
        ['k', 'variable', 'mean', 'variance', 'runs']
        """
        return self._moments()

    def _moments(self) -> pd.DataFrame:
        P = self.problem
        frames = []
        for names, V in ((P.state_names, self.states), (P.input_names, self.inputs)):
            alive = np.isfinite(V[:, :, 0])
            cnt = alive.sum(axis=0)
            mean, var = _ensemble_moments(V)  # NaN variance where fewer than two runs are alive
            K = V.shape[1]
            frames.append(pd.DataFrame({
                "k": np.repeat(np.arange(K), len(names)),
                "variable": np.tile(np.asarray(names, dtype=object), K),
                "mean": mean.ravel(), "variance": var.ravel(), "runs": np.repeat(cnt, len(names))}))
        return pd.concat(frames, ignore_index=True)

    # -- summary -----------------------------------------------------------------------------
    def _check_burn_in(self, burn_in) -> int:
        if isinstance(burn_in, (bool, np.bool_)) or not isinstance(burn_in, (int, np.integer)) \
                or not 0 <= burn_in < self.steps:
            raise ProblemError(f"burn_in: expected an integer step in 0..{self.steps - 1}, got {burn_in!r}")
        return int(burn_in)

    @staticmethod
    def _check_level(level) -> float:
        if not 0.0 < float(level) < 1.0:
            raise ProblemError(f"level: expected a confidence level in (0, 1), got {level!r}")
        return float(level)

    def run_costs(self, burn_in: int = 0) -> pd.DataFrame:
        """Average each run's stage cost over ``k ≥ burn_in``.

        Parameters
        ----------
        burn_in : int, default 0
            The first step averaged, ``0..steps-1``.

        Returns
        -------
        DataFrame
            ``run, steps, average_cost``: each run's steps reached and its average stage cost.

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 4, runs=3, seed=0, progress=False)
        >>> list(cl.run_costs(burn_in=1).columns)
        ['run', 'steps', 'average_cost']
        """
        burn_in = self._check_burn_in(burn_in)
        ell = self.stage_costs[:, burn_in:]
        done = np.isfinite(ell).sum(axis=1)
        with np.errstate(invalid="ignore"):
            avg = np.where(done > 0, np.nansum(ell, axis=1) / np.maximum(done, 1), np.nan)
        return pd.DataFrame({"run": np.arange(self.runs), "steps": np.isfinite(self.inputs[:, :, 0]).sum(axis=1),
                             "average_cost": avg})

    def summarize(self, burn_in: int = 0, level: float = 0.95) -> pd.DataFrame:
        """Summarize the closed loop in one row, averaging the stage cost over ``k ≥ burn_in``.

        Parameters
        ----------
        burn_in : int, default 0
            The first step of the average stage cost, ``0..steps-1``.
        level : float, default 0.95
            The confidence level of the cost's interval, in ``(0, 1)``.

        Returns
        -------
        DataFrame
            One row, the columns :data:`SUMMARY_COLUMNS`: ``N, steps, runs``; ``completed`` (the runs
            that completed every step); ``burn_in``; ``cost``, ``std_error``, ``ci_low``, ``ci_high``
            (the mean over the completed runs of their average stage cost (:meth:`run_costs`), its
            standard error and Student-t interval at ``level``, NaN with fewer than two completed
            runs, ``cost`` too with none); ``level``; then the solve times: ``solves`` (the steps
            solved), ``explicit`` (``path`` 0), ``nlp`` (an OCP re-solve, ``path`` 1, whatever the
            method; ``nlp_median_s`` and ``nlp_iterations`` are of these), ``softened`` (``path``
            2), ``median_s, mean_s, p95_s, max_s, total_s`` (seconds per solved step), ``wall_s``
            and ``builds`` (of :attr:`stats`), ``failures`` (the runs that stopped) and ``reached``
            (the steps reached).  A DataFrame, as :attr:`stochtp.Sweep.summary` (one row per point
            there).

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 4, runs=5, seed=0, progress=False)
        >>> s = cl.summarize(burn_in=1)
        >>> int(s.loc[0, "completed"]), int(s.loc[0, "burn_in"])
        (5, 1)
        """
        burn_in, level = self._check_burn_in(burn_in), self._check_level(level)
        avg = self.run_costs(burn_in)["average_cost"].to_numpy()
        full = avg[self.completed]
        cnt = full.size
        mean = float(np.mean(full)) if cnt else np.nan
        # fewer than two completed runs: no spread to estimate, so NaN intervals (never a ddof warning)
        se = float(np.std(full, ddof=1) / np.sqrt(cnt)) if cnt > 1 else np.nan
        from scipy import stats  # only where a quantile is computed

        half = float(stats.t.ppf(0.5 + level / 2, cnt - 1) * se) if cnt > 1 else np.nan
        row = {"N": self.N, "steps": self.steps, "runs": self.runs, "completed": cnt, "burn_in": burn_in,
               "cost": mean, "std_error": se, "ci_low": mean - half, "ci_high": mean + half, "level": level,
               **self._solve_time()}
        return pd.DataFrame([row], columns=list(SUMMARY_COLUMNS))

    @cached_property
    def summary(self) -> pd.DataFrame:
        """:meth:`summarize` with ``burn_in = 0`` and 95 % intervals: one row."""
        return self.summarize()

    def violations(self, level: float = 0.95) -> pd.DataFrame:
        """Count how often the closed loop violates each chance constraint at each step.

        Parameters
        ----------
        level : float, default 0.95
            The confidence level of the Clopper–Pearson intervals, in ``(0, 1)``.

        Returns
        -------
        DataFrame
            The columns :data:`VIOLATION_COLUMNS`: ``constraint`` (its index in ``problem.chance``),
            ``label``, ``k``, ``runs`` (alive at ``k``), ``violations``, ``frequency`` (their
            fraction), ``ci_low``, ``ci_high`` (its Clopper–Pearson interval at ``level``) and
            ``prob``, the probability the constraint promises (the allowed risk is ``1 - prob``):
            the names of :meth:`stochtp.Solution.constraint_report` for the same quantities.

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 4, runs=5, seed=0, progress=False)
        >>> float(cl.violations()["prob"].iloc[0])
        0.8
        """
        level = self._check_level(level)
        from scipy import stats

        rows = []
        for row in self.problem.chance_rows:
            K = self.steps if row.involves_input else self.steps + 1
            X = self.states[:, :K]
            y = X @ row.c
            if row.involves_input:
                y = y + self.inputs @ row.d
            alive = np.isfinite(y)
            bad = np.zeros_like(alive)
            if row.lower is not None:
                bad |= alive & (y < row.lower)
            if row.upper is not None:
                bad |= alive & (y > row.upper)
            for k in range(K):
                n_k, v_k = int(alive[:, k].sum()), int(bad[:, k].sum())
                lo, hi = (stats.binomtest(v_k, n_k).proportion_ci(level, method="exact") if n_k
                          else (np.nan, np.nan))
                rows.append({"constraint": row.index, "label": row.label, "k": k, "runs": n_k, "violations": v_k,
                             "frequency": v_k / n_k if n_k else np.nan, "ci_low": float(lo), "ci_high": float(hi),
                             "prob": row.prob})
        return pd.DataFrame(rows, columns=list(VIOLATION_COLUMNS))

    def _solve_time(self) -> dict:
        reached = self.path >= 0
        t = self.solve_s[np.isfinite(self.solve_s)]
        nlp = self.path == RESOLVED
        return {
            "solves": int(t.size), "explicit": int((self.path == EXPLICIT).sum()), "nlp": int(nlp.sum()),
            "softened": int((self.path == SOFTENED).sum()),
            "median_s": float(np.median(t)) if t.size else np.nan, "mean_s": float(np.mean(t)) if t.size else np.nan,
            "p95_s": float(np.percentile(t, 95)) if t.size else np.nan, "max_s": float(t.max()) if t.size else np.nan,
            "nlp_median_s": float(np.median(self.solve_s[nlp])) if nlp.any() else np.nan,
            "nlp_iterations": float(np.mean(self.iterations[nlp])) if nlp.any() else np.nan,
            "total_s": float(t.sum()), "wall_s": self.stats.wall_s, "builds": self.stats.builds,
            "failures": len(self.failures), "reached": int(reached.sum())}

    # -- the turnpike check ------------------------------------------------------------------
    def compare(self, stationary=None, *, burn_in: int = 0, level: float = 0.95) -> StationaryComparison:
        """Compare with the optimal stationary pair (``st.stationary(problem)`` by default).

        Parameters
        ----------
        stationary : Stationary, optional
            Any object with ``moments`` (``variable, mean, variance``, as
            :attr:`stochtp.Stationary.moments`), ``covariance`` (joint, states first) and
            ``stage_cost``; by default ``st.stationary(problem)``.
        burn_in : int, default 0
            The first step of the closed loop's average stage cost, as in :meth:`summarize`.
        level : float, default 0.95
            The confidence level of its interval, in ``(0, 1)``.

        Returns
        -------
        StationaryComparison
            The cost, moments and distances of the closed loop beside the stationary pair's.

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.cstr(), 20, 30, runs=20, seed=0, progress=False)
        >>> cmp = cl.compare(burn_in=10)       # against st.stationary(problem)
        >>> sorted(cmp.distance.columns)
        ['k', 'moments', 'wasserstein2']
        """
        if stationary is None:
            stationary = _stationary(self.problem)
        for attr in ("moments", "covariance", "stage_cost"):
            if not hasattr(stationary, attr):
                raise ProblemError(f"stationary: expected an object with .{attr} (st.stationary's result), "
                                   f"got {type(stationary).__name__}")
        P = self.problem
        sm = stationary.moments.set_index("variable")
        missing = [v for v in P.variables if v not in sm.index]
        if missing:
            raise ProblemError(f"stationary: its moments lack the variables {missing}")
        s = self.summarize(burn_in=burn_in, level=level).iloc[0]
        stage = float(stationary.stage_cost)
        cost = pd.DataFrame([{"closed_loop": s["cost"], "ci_low": s["ci_low"], "ci_high": s["ci_high"],
                              "stationary": stage, "gap": s["cost"] - stage,
                              "within_ci": bool(s["ci_low"] <= stage <= s["ci_high"])}])
        mom = self._moments()
        mom["stationary_mean"] = sm.loc[mom["variable"], "mean"].to_numpy()
        mom["stationary_variance"] = sm.loc[mom["variable"], "variance"].to_numpy()
        # the metrics of st.turnpike, on the closed-loop ensemble: joint (X(k), U(k)), states only at k = steps
        mbar = np.concatenate([sm.loc[list(P.variables), "mean"].to_numpy(dtype=float)])
        Cbar = np.asarray(stationary.covariance, dtype=float)
        vbar = np.diag(Cbar)
        rows = []
        for k in range(self.steps + 1):
            Z = self.states[:, k] if k == self.steps else np.hstack([self.states[:, k], self.inputs[:, k]])
            Z = Z[np.all(np.isfinite(Z), axis=1)]
            if Z.shape[0] < 2:
                rows.append({"k": k, "moments": np.nan, "wasserstein2": np.nan})
                continue
            d = Z.shape[1]
            mean, C = Z.mean(axis=0), np.atleast_2d(np.cov(Z, rowvar=False))
            rows.append({"k": k,
                         "moments": float(np.max(np.maximum(np.abs(mean - mbar[:d]), np.abs(np.diag(C) - vbar[:d])))),
                         "wasserstein2": gaussian_w2(mean, C, mbar[:d], Cbar[:d, :d])})
        return StationaryComparison(cost=cost, moments=mom, distance=pd.DataFrame(rows))

    def __repr__(self) -> str:
        return (f"ClosedLoop(N={self.N}, steps={self.steps}, runs={self.runs}, failures={len(self.failures)}, "
                f"softened={len(self.softened)}, wall_s={self.stats.wall_s:.3g})")
