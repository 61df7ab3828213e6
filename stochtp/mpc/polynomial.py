"""Closed-loop MPC of a :class:`~stochtp.PolynomialOCP` on its true nonlinear plant (``st.mpc``'s path for it).

The plant is ``f`` itself, driven by sampled parameters ``θ`` (one per run, drawn from the problem's
``theta``) and sampled noise.  At every step the OCP is re-solved from the measured state, which becomes
the constant coefficient of ``X(0)``: the NLP is built once, ``X(0)``'s coefficients being its parameter.
The controller does not know ``θ``: it applies the mean of ``U(0)``, the constant coefficient, which is
the input a policy that may depend on ``θ`` gives in expectation over the prior.
"""

from __future__ import annotations

import time
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import ProblemError, SolveError
from ..polynomial import PolynomialOCP
from ..settings import Settings, resolve_settings
from ..solve import check_horizon
from .result import VIOLATION_COLUMNS

__all__ = ["polynomial_mpc", "PolynomialClosedLoop"]


@dataclass
class PolynomialClosedLoop:
    """Closed-loop Monte Carlo of :func:`polynomial_mpc` on the true nonlinear plant.

    Made by :func:`polynomial_mpc`.  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    problem : PolynomialOCP
        The problem controlled.
    N, steps, runs : int
        The prediction horizon, the closed-loop steps per run and the number of runs.
    states : (runs, steps+1, n) array
        The plant's states; NaN after a run's failure.
    inputs : (runs, steps, m) array
        The inputs applied; NaN after a run's failure.
    theta : (runs, n_θ) array
        The parameters of each run's plant.
    noise : (runs, steps, n_w) array
        The noise each run's plant was driven with.
    solve_s : (runs, steps) array
        The time of each re-solve, in seconds (NaN where none was made).
    failures : DataFrame
        ``run, k, status, message`` of the re-solves that failed (the run stops there), ``k`` the
        step, as in :attr:`stochtp.ClosedLoop.failures`.
    wall_s : float
        The wall time of the whole call, in seconds.
    """

    problem: PolynomialOCP
    N: int
    steps: int
    runs: int
    states: np.ndarray
    inputs: np.ndarray
    theta: np.ndarray
    noise: np.ndarray
    solve_s: np.ndarray
    failures: pd.DataFrame
    wall_s: float = 0.0

    @property
    def moments(self) -> pd.DataFrame:
        """``k, variable, mean, variance, runs`` of the closed-loop states and inputs."""
        P = self.problem
        frames = []
        for names, V in ((P.state_names, self.states), (P.input_names, self.inputs)):
            for i, name in enumerate(names):
                v = V[:, :, i]
                frames.append(pd.DataFrame({"k": np.arange(V.shape[1]), "variable": name,
                                            "mean": np.nanmean(v, axis=0), "variance": np.nanvar(v, axis=0, ddof=1),
                                            "runs": np.sum(np.isfinite(v), axis=0)}))
        return pd.concat(frames, ignore_index=True)

    def violations(self, level: float = 0.95) -> pd.DataFrame:
        """Count how often the closed loop violates each chance constraint at each step.

        Parameters
        ----------
        level : float
            The confidence level of the Clopper–Pearson interval of each frequency, in (0, 1).

        Returns
        -------
        DataFrame
            ``constraint, label, k, runs, violations, frequency, ci_low, ci_high, prob``: the frequency of
            violation with its interval, next to the probability ``prob`` the constraint promises (the
            allowed risk is ``1 − prob``): the columns of :meth:`stochtp.ClosedLoop.violations`.
        """
        from scipy import stats as _stats  # scipy.stats only where a frequency's interval is asked for

        P = self.problem
        rows = []
        for row in P.chance_rows:
            for k in range(self.steps + (0 if row.involves_input else 1)):
                if not row.involves_input and k == 0:
                    continue
                y = self.states[:, k] @ row.c
                if row.involves_input:
                    y = y + self.inputs[:, k] @ row.d
                y = y[np.isfinite(y)]
                bad = np.zeros(y.size, dtype=bool)
                if row.lower is not None:
                    bad |= y < row.lower
                if row.upper is not None:
                    bad |= y > row.upper
                n, v = int(y.size), int(bad.sum())
                lo = _stats.beta.ppf((1 - level) / 2, v, n - v + 1) if v > 0 else 0.0
                hi = _stats.beta.ppf(1 - (1 - level) / 2, v + 1, n - v) if v < n else 1.0
                rows.append((row.index, row.label, k, n, v, v / max(n, 1), lo, hi, row.prob))
        return pd.DataFrame(rows, columns=list(VIOLATION_COLUMNS))


def _sample(vc, runs: int, rng: np.random.Generator) -> np.ndarray:
    if not vc.germs:
        return np.tile(vc.mean, (runs, 1))
    return vc.from_germs([g.family.sample(runs, rng) for g in vc.germs])


def _runs(P: PolynomialOCP, N: int, settings: Settings, x_start: np.ndarray, theta: np.ndarray, W: np.ndarray,
          progress: bool) -> tuple:
    """The closed loops of the runs starting at ``x_start`` (runs × n) with parameters ``theta`` and noise
    ``W`` (runs × steps × n_w): the NLP of horizon ``N`` built once, re-solved from each measured state.
    Returns ``(X, U, solve_s, failures)``."""
    from ..transcribe.galerkin import GalerkinTranscription

    runs, steps = W.shape[0], W.shape[1]
    T = GalerkinTranscription(P, N, settings=settings)
    B0 = T.bases[0]
    const = B0.index(())
    X = np.full((runs, steps + 1, P.n), np.nan)
    U = np.full((runs, steps, P.m), np.nan)
    X[:, 0] = x_start
    F = P.f_function
    solve_s = np.full((runs, steps), np.nan)
    failures = []
    iterator = range(runs)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc="polynomial mpc")
    for r in iterator:
        warm = None
        for t in range(steps):
            coeffs = np.zeros((P.n, len(B0)))
            coeffs[:, const] = X[r, t]
            t0 = time.perf_counter()
            try:
                sol = T.solve(warm=warm, x0=coeffs)
            except SolveError as exc:
                failures.append((r, t, exc.status, str(exc)))
                break
            solve_s[r, t] = time.perf_counter() - t0
            warm = sol.stats.warm
            U[r, t] = sol.U[0][:, const]
            X[r, t + 1] = np.asarray(F(X[r, t], U[r, t], W[r, t], theta[r])).ravel()
    return X, U, solve_s, failures


def polynomial_mpc(problem: PolynomialOCP, N: int, steps: int, *, runs: int = 1, seed: int | None = None,
                   x0=None, executor: Executor | None = None, chunks: int | None = None,
                   settings: Settings | None = None, progress: bool = False) -> PolynomialClosedLoop:
    """Run closed-loop stochastic MPC of a :class:`~stochtp.PolynomialOCP` on the true plant.

    It is ``st.mpc``'s path for such a problem; see the module notes.

    Parameters
    ----------
    problem : PolynomialOCP
        The problem, whose ``f`` is the plant.
    N : int
        Prediction horizon.
    steps : int
        Closed-loop steps per run.
    runs : int
        Independent realisations: initial state (from ``x0`` or the problem's), parameters, noise.
    seed : int, optional
        The seed of the realisations (drawn before any solve); fresh entropy when omitted.
    x0 : array_like (n,), optional
        A fixed initial state of every run.
    executor : concurrent.futures.Executor, optional
        Runs the chunks of runs in its workers (each builds its NLP once); the realisations are drawn
        here, so the answer is the same with or without it.
    chunks : int, optional
        How many chunks the runs are split into with an executor (``min(runs, 4)`` by default).
    settings
        As in :func:`stochtp.solve`.
    progress : bool
        Show a progress bar (tqdm) over the runs, or over the chunks with an executor.

    Returns
    -------
    PolynomialClosedLoop
        The states, inputs, parameters and noise of every run, and the failed re-solves.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.PolynomialOCP(lambda x, u, w, th: th[0] * x + u + w, x0=st.Uniform(0.6, 1.4),
    ...                      w=st.Normal(0, 0.5), theta=st.Uniform(1.8, 2.2),
    ...                      stage_cost=lambda x, u: x[0]**2 + u[0]**2, degree=2, memory=1)
    >>> cl = st.mpc(p, 5, 4, runs=3, seed=1)
    >>> cl.states.shape, len(cl.failures)
    ((3, 5, 1), 0)
    """
    from ..transcribe.galerkin import check_size

    t_start = time.perf_counter()
    if not isinstance(problem, PolynomialOCP):
        raise ProblemError(f"problem: expected a st.PolynomialOCP, got {type(problem).__name__}")
    N = check_horizon(N)
    for name, value in (("steps", steps), ("runs", runs)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ProblemError(f"{name}: expected a positive integer, got {value!r}")
    steps, runs = int(steps), int(runs)
    P = problem
    if x0 is not None:
        try:
            x0 = np.asarray(x0, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ProblemError(f"x0: expected a finite initial state of shape ({P.n},), got {x0!r}") from None
        if x0.shape != (P.n,) or not np.all(np.isfinite(x0)):
            raise ProblemError(f"x0: expected a finite initial state of shape ({P.n},), got {x0!r}")
    settings = resolve_settings(settings)
    check_size(P, N, settings.memory_fraction)
    if chunks is not None and (isinstance(chunks, (bool, np.bool_)) or not isinstance(chunks, (int, np.integer))
                               or chunks < 1):
        raise ProblemError(f"chunks: expected a positive integer, got {chunks!r}")
    rng = np.random.default_rng(seed)
    X = np.full((runs, steps + 1, P.n), np.nan)
    U = np.full((runs, steps, P.m), np.nan)
    W = np.zeros((runs, steps, P.nw))
    X[:, 0] = np.tile(x0, (runs, 1)) if x0 is not None else _sample(P.x0, runs, rng)
    theta = _sample(P.theta, runs, rng) if P.ntheta else np.zeros((runs, 0))
    if P.nw:
        W[:] = _sample(P.w, runs * steps, rng).reshape(runs, steps, P.nw)
    solve_s = np.full((runs, steps), np.nan)
    failures = []
    if executor is None:
        parts = [(np.arange(runs), _runs(P, N, settings, X[:, 0], theta, W, progress))]
    else:
        pieces = np.array_split(np.arange(runs), min(runs, int(chunks) if chunks is not None else 4))
        futures = {executor.submit(_runs, P, N, settings, X[idx, 0], theta[idx], W[idx], False): idx
                   for idx in pieces if idx.size}
        done = as_completed(futures)
        if progress:
            from tqdm.auto import tqdm

            done = tqdm(done, total=len(futures), desc="polynomial mpc")
        parts = [(futures[f], f.result()) for f in done]
    for idx, (Xc, Uc, sc, fc) in parts:
        X[idx], U[idx], solve_s[idx] = Xc, Uc, sc
        failures += [(int(idx[r]), t, status, message) for r, t, status, message in fc]
    failures.sort()
    return PolynomialClosedLoop(P, N, steps, runs, X, U, theta, W, solve_s,
                                pd.DataFrame(failures, columns=["run", "k", "status", "message"]),
                                time.perf_counter() - t_start)
