"""``st.sweep``: one problem over many horizons, collected into tidy frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Iterable

import pandas as pd

from .errors import ProblemError
from .problem import StochasticLQ
from .solution import Solution
from .solve import check_horizon, solve

__all__ = ["Sweep", "sweep"]


@dataclass
class Sweep:
    """Solutions of one problem over several horizons.

    Attributes
    ----------
    problem : StochasticLQ
    solutions : dict
        ``N -> Solution``, in increasing ``N``.
    """

    problem: StochasticLQ
    solutions: dict[int, Solution] = field(default_factory=dict)

    @property
    def horizons(self) -> list[int]:
        return sorted(self.solutions)

    def _stack(self, attr: str) -> pd.DataFrame:
        frames = [getattr(self.solutions[N], attr).assign(N=N) for N in self.horizons]
        if not frames:
            return pd.DataFrame()
        out = pd.concat(frames, ignore_index=True)
        return out[["N", *[c for c in out.columns if c != "N"]]]

    @cached_property
    def moments(self) -> pd.DataFrame:
        """``N, k, variable, mean, variance``."""
        return self._stack("moments")

    @cached_property
    def coefficients(self) -> pd.DataFrame:
        """``N, k, variable, basis, value`` (orthonormal)."""
        return self._stack("coefficients")

    @cached_property
    def summary(self) -> pd.DataFrame:
        """``N, cost, status, iterations, build_s, solve_s`` (one row per horizon)."""
        rows = [{"N": N, "cost": s.cost, "status": s.status, "iterations": s.stats.get("iterations"),
                 "build_s": s.stats.get("build_s"), "solve_s": s.stats.get("solve_s")}
                for N, s in sorted(self.solutions.items())]
        return pd.DataFrame(rows, columns=["N", "cost", "status", "iterations", "build_s", "solve_s"])

    def __getitem__(self, N: int) -> Solution:
        return self.solutions[N]


def sweep(problem: StochasticLQ, horizons: Iterable[int], *, method: str = "auto",
          solver_options: dict | None = None, casadi_options: dict | None = None) -> Sweep:
    """Solve ``problem`` for every horizon in ``horizons``.

    Examples
    --------
    >>> import stochtp as st
    >>> sw = st.sweep(st.examples.scalar_noise(), [3, 6])
    >>> list(sw.summary["N"])
    [3, 6]
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    try:
        hs = sorted({check_horizon(N, "horizons") for N in horizons})
    except TypeError:
        raise ProblemError(f"horizons: expected an iterable of positive integers, got {horizons!r}") from None
    if not hs:
        raise ProblemError("horizons: expected at least one horizon")
    out = Sweep(problem)
    for N in hs:
        out.solutions[N] = solve(problem, N, method=method, solver_options=solver_options,
                                 casadi_options=casadi_options)
    return out
