"""The causal joint basis of one horizon.

The joint basis of a horizon ``N`` is ``[1]`` followed by the polynomials
``ψ_1..ψ_d`` of every germ of ``X0`` and of every germ of ``W(0), …, W(N-1)``.
Because the dynamics are linear, every ``X(k)`` and every optimal ``U(k)`` lies in
the span of these univariate polynomials; no products of germs are needed.

Each basis function ``b`` is *born* at the step ``s_b`` where it first reaches the
state: ``s_b = 0`` for the mean and the germs of ``X0``, ``s_b = j + 1`` for a germ
of ``W(j)``.  Causality is the statement that the coefficients of ``X(k)`` and
``U(k)`` on ``b`` vanish for ``k < s_b`` (and those of ``U(k)`` also at ``k = s_b - 1``,
which is the same since ``U(j)`` cannot see ``W(j)``).  At its birth the state
coefficient is fixed: ``x_b(s_b)`` is the coefficient of ``X0`` on ``b``, or
``E w_b`` with ``w_b`` the coefficient of ``W(j)`` on ``b``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from .basis import Family
from .distributions import Germ
from .problem import StochasticLQ

__all__ = ["Lifting", "lift"]


@dataclass(frozen=True)
class Lifting:
    """The basis of one horizon and the coefficients it fixes.

    Attributes
    ----------
    N : int
    birth : (L,) int array
        ``s_b``: the first step at which basis function ``b`` enters ``X``.
    source : (L,) array of {"mean", "x0", "w"}
    time : (L,) int array
        The step ``j`` of ``W(j)`` for noise germs, ``-1`` otherwise.
    component : (L,) int array
        The component of ``X0`` or ``W(j)`` the germ belongs to (the germ index for a
        correlated Gaussian), ``-1`` for the mean.
    degree : (L,) int array
    germ : (L,) int array
        Index into :attr:`germs` (``-1`` for the mean).
    germs : tuple of Germ
        All germs: those of ``X0``, then those of ``W(0)``, ``W(1)``, …
    initial : (n, L) array
        ``x_b(s_b)``: the fixed state coefficient of each basis function at its birth
        (column 0 holds the mean of ``X0``).
    noise_mean : (N, n_w) array
        ``E[W(k)]``.
    noise_coef : (n_w, L) array
        The coefficient of ``W(time_b)`` on each noise basis function (zero elsewhere).
    """

    N: int
    birth: np.ndarray
    source: np.ndarray
    time: np.ndarray
    component: np.ndarray
    degree: np.ndarray
    germ: np.ndarray
    germs: tuple[Germ, ...]
    germ_time: np.ndarray
    initial: np.ndarray
    noise_mean: np.ndarray
    noise_coef: np.ndarray

    @property
    def L(self) -> int:
        return self.birth.shape[0]

    @property
    def families(self) -> list[Family | None]:
        return [None if g < 0 else self.germs[g].family for g in self.germ]

    def alive(self, k: int) -> int:
        """Number of basis functions born at or before step ``k`` (they come first)."""
        return int(np.searchsorted(self.birth, k, side="right"))

    @cached_property
    def monic_norm(self) -> np.ndarray:
        """``⟨φ_b, φ_b⟩`` of each basis function in the paper's monic convention (1 for the mean)."""
        out = np.ones(self.L)
        for b in range(1, self.L):
            out[b] = float(self.germs[self.germ[b]].family.monic_norm(self.degree[b]))
        return out

    @cached_property
    def frame(self) -> pd.DataFrame:
        """The basis as a tidy frame: ``basis, source, time, component, degree, family, norm``."""
        return pd.DataFrame({
            "basis": np.arange(self.L),
            "source": pd.Categorical(self.source, categories=["mean", "x0", "w"]),
            "time": pd.Series(self.time, dtype="Int64").mask(self.time < 0),
            "component": self.component,
            "degree": self.degree,
            "family": [f.name if f is not None else "" for f in self.families],
            "norm": self.monic_norm,
        })

    def germ_values(self, germ_samples: list[np.ndarray]) -> np.ndarray:
        """Basis functions evaluated at sampled germs: ``(samples, L)``."""
        size = germ_samples[0].shape[0] if germ_samples else 1
        out = np.empty((size, self.L))
        out[:, 0] = 1.0
        for g, z in enumerate(germ_samples):
            cols = np.flatnonzero(self.germ == g)
            if cols.size:
                deg = self.germs[g].degree
                out[:, cols] = self.germs[g].family.evaluate(deg, z)[:, 1:][:, self.degree[cols] - 1]
        return out


def lift(problem: StochasticLQ, N: int) -> Lifting:
    """The causal joint basis of ``problem`` over horizon ``N``."""
    n, nw = problem.n, problem.nw
    germs: list[Germ] = []
    germ_time: list[int] = []
    birth, source, time, component, degree, germ_ix = [0], ["mean"], [-1], [-1], [0], [-1]
    init_cols = [problem.x0.mean]
    noise_cols = [np.zeros(nw)]
    for g in problem.x0.germs:
        gi = len(germs)
        germs.append(g)
        germ_time.append(-1)
        for d in range(g.degree):
            birth.append(0)
            source.append("x0")
            time.append(-1)
            component.append(g.component)
            degree.append(d + 1)
            germ_ix.append(gi)
            init_cols.append(g.coefficients[:, d])
            noise_cols.append(np.zeros(nw))
    noise_mean = np.zeros((N, nw))
    E = problem.E
    for j in range(N):
        wj = problem.noise(j)
        noise_mean[j] = wj.mean
        for g in wj.germs:
            gi = len(germs)
            germs.append(g)
            germ_time.append(j)
            for d in range(g.degree):
                birth.append(j + 1)
                source.append("w")
                time.append(j)
                component.append(g.component)
                degree.append(d + 1)
                germ_ix.append(gi)
                init_cols.append(E @ g.coefficients[:, d])
                noise_cols.append(g.coefficients[:, d])
    arr = lambda v, dt=int: np.asarray(v, dtype=dt)  # noqa: E731
    return Lifting(N=N, birth=arr(birth), source=np.asarray(source), time=arr(time),
                   component=arr(component), degree=arr(degree), germ=arr(germ_ix), germs=tuple(germs),
                   germ_time=arr(germ_time), initial=np.column_stack(init_cols).reshape(n, -1),
                   noise_mean=noise_mean, noise_coef=np.column_stack(noise_cols).reshape(nw, -1))
