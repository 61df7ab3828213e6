"""The :class:`Solution` of one horizon: coefficient arrays and the tidy frames built from them."""

from __future__ import annotations

import warnings
from functools import cached_property
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from .checks import check_memory
from .distributions import Distribution, MultivariateNormal, VectorChaos
from .errors import SUCCESS_STATUSES, ProblemError
from .lifting import Lifting
from .lq import stage_costs
from .problem import StochasticLQ
from .records import SolverStats
from .transcribe.feedback import FeedbackLaw

__all__ = ["Solution", "CONSTRAINT_COLUMNS"]

#: The leading columns of every chance-constraint frame, one row per constraint and side:
#: :meth:`Solution.constraint_report` (with ``k`` after ``label``), :attr:`stochtp.Stationary.constraints`
#: and the periodic orbit's (``phase`` first). ``margin`` is the distance of ``mean ± tightening·std``
#: inside the side's ``bound``, ``prob`` the probability the constraint promises.
CONSTRAINT_COLUMNS = ("constraint", "label", "side", "bound", "mean", "std", "tightening", "margin", "prob")


class Solution:
    """Optimal solution of one horizon.

    Made by :func:`~stochtp.solve`.  Each parameter is kept as the attribute of the same name
    (``stats`` as a :class:`SolverStats`).

    Parameters
    ----------
    problem : StochasticLQ
        The problem solved.
    N : int
        The horizon.
    lifting : Lifting
        The joint basis.
    X, U : ndarray or None
        Orthonormal coefficients, shapes ``(N+1, n, L)`` and ``(N, m, L)``; ``None`` with a
        ``feedback``.  Where the method returns its answer in feedback form (``"riccati"``,
        ``"moment"``: :attr:`feedback`), they are built on first access, ``O(N · L)`` numbers; the
        means, variances, covariances, costs and :attr:`moments` are then computed from the gains
        in ``O(N)`` without them.
    status : str
        The solver's return status (``"closed_form"`` for the Riccati path).
    stats : mapping
        ``method``, ``iterations``, ``build_s``, ``solve_s``, ``attempts``, the a-posteriori
        check's residuals (kept as a read-only :class:`SolverStats`, also readable as a mapping).
    cost : float, optional
        Optimal objective (expected costs plus variance penalties); by default the sum of
        :attr:`stage_costs`.
    feedback : FeedbackLaw or None, default None
        The policy ``U(k) = ū(k) − K(k)(X(k) − x̄(k))`` where the method returned one.

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 6)
    >>> sol.success, sorted(sol.moments.columns)
    (True, ['k', 'mean', 'variable', 'variance'])
    """

    def __init__(self, problem: StochasticLQ, N: int, lifting: Lifting, X: np.ndarray | None = None,
                 U: np.ndarray | None = None, *, status: str, stats: dict[str, Any], cost: float | None = None,
                 feedback: FeedbackLaw | None = None):
        self.problem, self.N, self.lifting = problem, N, lifting
        if (X is None or U is None) and feedback is None:
            raise ProblemError("X, U: expected coefficient arrays, or feedback= (a FeedbackLaw) to build them from")
        self._X, self._U = X, U
        self.feedback = feedback
        self.status = status
        self.stats = SolverStats.from_mapping(stats)
        self.cost = float(self.stage_costs.sum()) if cost is None else float(cost)

    @property
    def success(self) -> bool:
        """Whether the status is a success (every returned solution's is)."""
        return self.status in SUCCESS_STATUSES or self.status == "closed_form"

    # -- coefficients (built on demand from a feedback law) -----------------------------------
    def _coefficients(self) -> None:
        try:
            check_memory(self.problem, self.N)
        except ProblemError as exc:
            raise ProblemError(f"{exc}; the solution's means, covariances, costs and moments do not need "
                               "them") from exc
        self._X, self._U = self.feedback.coefficients(self.problem, self.lifting)

    @property
    def X(self) -> np.ndarray:
        """State coefficients ``(N+1, n, L)``.

        Built on first access from :attr:`feedback`; a :class:`~stochtp.ProblemError` names the
        memory they would need when that is too much.
        """
        if self._X is None:
            self._coefficients()
        return self._X

    @property
    def U(self) -> np.ndarray:
        """Input coefficients ``(N, m, L)`` (built on first access, as :attr:`X`)."""
        if self._U is None:
            self._coefficients()
        return self._U

    @cached_property
    def covariances(self) -> np.ndarray | None:
        """``Cov X(k)``, ``k = 0..N`` (``(N+1, n, n)``), from the feedback law (``None`` without one)."""
        return None if self.feedback is None else self.feedback.covariances(self.problem, self.lifting)

    @cached_property
    def stage_costs(self) -> np.ndarray:
        """Expected stage costs ``k = 0..N-1`` followed by the terminal cost."""
        if self.feedback is not None:
            return self.feedback.stage_costs(self.problem, self.covariances)
        return stage_costs(self.problem, self.X, self.U)

    # -- moments -----------------------------------------------------------------------------
    @property
    def state_mean(self) -> np.ndarray:
        """``E[X(k)]``, shape ``(N+1, n)``."""
        return self.feedback.x_mean if self.feedback is not None else self.X[:, :, 0]

    @property
    def input_mean(self) -> np.ndarray:
        """``E[U(k)]``, shape ``(N, m)``."""
        return self.feedback.u_mean if self.feedback is not None else self.U[:, :, 0]

    @property
    def state_variance(self) -> np.ndarray:
        """``Var X_i(k)``, shape ``(N+1, n)``."""
        if self.feedback is not None:
            return np.diagonal(self.covariances, axis1=1, axis2=2).copy()
        return np.sum(self.X[:, :, 1:] ** 2, axis=2)

    @property
    def input_variance(self) -> np.ndarray:
        """``Var U_j(k)``, shape ``(N, m)``."""
        if self.feedback is not None:
            K, Sig = self.feedback.K, self.covariances[:-1]
            return np.einsum("kmn,knl,kml->km", K, Sig, K)
        return np.sum(self.U[:, :, 1:] ** 2, axis=2)

    def covariance(self, k: int) -> np.ndarray:
        """Compute the joint covariance of ``(X(k), U(k))`` (states only at ``k = N``).

        Parameters
        ----------
        k : int
            The step, ``0..N``.

        Returns
        -------
        ndarray
            Shape ``(n+m, n+m)``, or ``(n, n)`` at ``k = N``.
        """
        k = self._check_k(k, self.N)
        if self.feedback is not None:
            Sig = self.covariances[k]
            if k == self.N:
                return Sig.copy()
            F = np.vstack([np.eye(self.problem.n), -self.feedback.K[k]])  # (X, U) = F X fluctuations
            return F @ Sig @ F.T
        Z = self.X[k, :, 1:] if k == self.N else np.vstack([self.X[k, :, 1:], self.U[k, :, 1:]])
        return Z @ Z.T

    def _check_k(self, k, kmax) -> int:
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or not 0 <= k <= kmax:
            raise ProblemError(f"k: expected an integer step in 0..{kmax}, got {k!r}")
        return int(k)

    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``k, variable, mean, variance`` (states k = 0..N, inputs k = 0..N-1).

        The moments frames of stochtp share these columns, in this order, extra columns after them:
        :attr:`stochtp.ClosedLoop.moments` (``runs`` after them), :attr:`stochtp.Stationary.moments`
        (no ``k``: the law is the same at every step), :attr:`stochtp.PeriodicStationary.moments`
        (``phase`` in the place of ``k``); :attr:`stochtp.Sweep.moments` puts the point's keys (``N``,
        grid parameters) before them.
        """
        P = self.problem
        frames = []
        for names, mean, var in ((P.state_names, self.state_mean, self.state_variance),
                                 (P.input_names, self.input_mean, self.input_variance)):
            K = mean.shape[0]
            frames.append(pd.DataFrame({
                "k": np.repeat(np.arange(K), len(names)),
                "variable": np.tile(np.asarray(names, dtype=object), K),
                "mean": mean.ravel(), "variance": var.ravel()}))
        return pd.concat(frames, ignore_index=True)

    def to_pandas(self) -> pd.DataFrame:
        """The :attr:`moments` frame."""
        return self.moments

    @property
    def basis(self) -> pd.DataFrame:
        """The joint basis: ``basis, source, time, component, degree, family, norm``.

        ``norm`` is ``⟨φ, φ⟩`` of the basis function in the paper's monic convention
        (a monic coefficient is an orthonormal one divided by ``sqrt(norm)``).
        """
        return self.lifting.frame

    def coefficient_frame(self, convention: str = "orthonormal") -> pd.DataFrame:
        """Tabulate the causal coefficients in a long frame ``k, variable, basis, value``.

        Parameters
        ----------
        convention : {"orthonormal", "monic"}, default "orthonormal"
            The basis: ``"monic"`` gives the coefficients on the paper's monic polynomials
            (PolyChaos' default, e.g. ``φ_1 = ξ - 0.5`` for a uniform germ on [0, 1]).

        Returns
        -------
        DataFrame
            ``k, variable, basis, value``, one row per causal entry.
        """
        if convention not in ("orthonormal", "monic"):
            raise ProblemError(f"convention: expected 'orthonormal' or 'monic', got {convention!r}")
        P, lf = self.problem, self.lifting
        scale = 1.0 if convention == "orthonormal" else 1.0 / np.sqrt(lf.monic_norm)
        frames = []
        for names, C in ((P.state_names, self.X), (P.input_names, self.U)):
            K = C.shape[0]
            kk, bb = np.nonzero(lf.birth[None, :] <= np.arange(K)[:, None])
            vals = (C[kk, :, bb] * (scale if np.isscalar(scale) else scale[bb][:, None]))
            frames.append(pd.DataFrame({
                "k": np.repeat(kk, len(names)),
                "variable": np.tile(np.asarray(names, dtype=object), kk.size),
                "basis": np.repeat(bb, len(names)), "value": vals.ravel()}))
        return pd.concat(frames, ignore_index=True)

    @cached_property
    def coefficients(self) -> pd.DataFrame:
        """Long frame ``k, variable, basis, value`` (orthonormal basis, causal entries only)."""
        return self.coefficient_frame("orthonormal")

    # -- realisations ------------------------------------------------------------------------
    def _realise(self, basis_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(S, N+1, n)`` and inputs ``(S, N, m)`` at basis values ``(S, L)``."""
        if self.feedback is not None:  # the closed loop, not the arrays (the same numbers in any process)
            return self.feedback.simulate(self.problem, self.lifting, basis_values)
        return (np.einsum("kib,sb->ski", self.X, basis_values),
                np.einsum("kib,sb->ski", self.U, basis_values))

    def _long(self, Xs: np.ndarray, Us: np.ndarray, index_name: str) -> pd.DataFrame:
        P = self.problem
        frames = []
        for names, V in ((P.state_names, Xs), (P.input_names, Us)):
            S, K, d = V.shape
            frames.append(pd.DataFrame({
                index_name: np.repeat(np.arange(S), K * d),
                "k": np.tile(np.repeat(np.arange(K), d), S),
                "variable": np.tile(np.asarray(names, dtype=object), S * K),
                "value": V.ravel()}))
        return pd.concat(frames, ignore_index=True)

    def sample_arrays(self, n: int, seed: int | np.random.Generator | None = None):
        """Draw realisations as arrays: states ``(n, N+1, n_x)`` and inputs ``(n, N, n_u)``.

        Parameters
        ----------
        n : int
            The number of realisations, ``>= 1``.
        seed : int or numpy.random.Generator, optional
            The seed of the germs' draws.

        Returns
        -------
        states : ndarray
            Shape ``(n, N+1, n_x)``.
        inputs : ndarray
            Shape ``(n, N, n_u)``.
        """
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ProblemError(f"n: expected a positive number of samples, got {n!r}")
        rng = np.random.default_rng(seed)
        germs = [g.family.sample(n, rng) for g in self.lifting.germs]
        return self._realise(self.lifting.germ_values(germs))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> pd.DataFrame:
        """Draw ``n`` realisations of the optimal trajectories.

        Germs are drawn from their laws and the chaos is evaluated (vectorised), so the
        samples follow the PCE solution exactly.

        Parameters
        ----------
        n : int
            The number of realisations, ``>= 1``.
        seed : int or numpy.random.Generator, optional
            The seed of the germs' draws.

        Returns
        -------
        DataFrame
            ``sample, k, variable, value``.
        """
        Xs, Us = self.sample_arrays(n, seed)
        return self._long(Xs, Us, "sample")

    def simulate(self, x0: ArrayLike, w: ArrayLike) -> pd.DataFrame:
        """Simulate the realised trajectory for one initial state and one noise sequence.

        Each realisation is mapped to its germ, the causal policy ``U(k)`` is evaluated
        at those germs, and the real system ``x(k+1) = A x + B u + E w(k)`` is simulated.

        Parameters
        ----------
        x0 : (n,) array_like
            The realised initial state (inside the support of the problem's ``x0``).
        w : (N, n_w) array_like
            The realised noise, one row per step (at least ``N`` steps; extra steps are ignored).

        Returns
        -------
        DataFrame
            ``k, variable, value``: the states ``k = 0..N`` and the inputs ``k = 0..N-1``.
        """
        P, lf, N = self.problem, self.lifting, self.N
        x0 = np.atleast_1d(np.asarray(x0, dtype=float))
        if x0.shape != (P.n,):
            raise ProblemError(f"x0: expected shape ({P.n},), got {x0.shape}")
        w = np.asarray(w, dtype=float)
        if w.ndim == 1 and P.nw == 1:
            w = w[:, None]
        if w.ndim != 2 or w.shape[1] != P.nw or w.shape[0] < N:
            raise ProblemError(f"w: expected shape ({N}, {P.nw}) (one row per step), got {w.shape}")
        src0 = P._x0_input
        germs = _germs_of(P.x0, [src0] if isinstance(src0, (Distribution, int, float)) else src0, x0, "x0")
        for j in range(N):
            # the problem's validated noise of step j (a noise callable is called once per step)
            germs += _germs_of(P.noise(j), P._noise_input(j), w[j], f"w[{j}]")
        phi = lf.germ_values([np.array([g]) for g in germs])
        _, Us = self._realise(phi)
        u = Us[0]
        x = np.empty((N + 1, P.n))
        x[0] = x0
        for k in range(N):
            x[k + 1] = P.A @ x[k] + P.B @ u[k] + P.E @ w[k]
        return self._long(x[None], u[None], "sample").drop(columns="sample")


    # -- densities and the chance-constraint audit --------------------------------------------
    def _output(self, variable) -> tuple[np.ndarray, np.ndarray, int]:
        """``(c, d, kmax)`` of a state or input given by name."""
        c, d = self.problem.output(variable)
        return c, d, self.N if variable in self.problem.state_names else self.N - 1

    def _output_chaos(self, c: np.ndarray, d: np.ndarray, k: int):
        from .density import ScalarChaos

        lf = self.lifting
        if self.feedback is not None:  # one step from the gains, not the arrays
            xk, uk = self.feedback.step_coefficients(self.problem, lf, k)
        else:
            xk, uk = self.X[k], (self.U[k] if k < self.N else None)
        y = c @ xk + (d @ uk if np.any(d) else 0.0)
        coefs = [np.zeros(g.degree) for g in lf.germs]
        alive = lf.alive(k)
        for b in range(1, alive):
            coefs[lf.germ[b]][lf.degree[b] - 1] = y[b]
        used = [g for g in range(len(lf.germs)) if np.any(coefs[g])]
        return ScalarChaos(float(y[0]), tuple(lf.germs[g].family for g in used), tuple(coefs[g] for g in used))

    def chaos(self, variable: str, k: int):
        """Return the chaos of one state or input at step ``k``.

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        k : int
            The step, ``0..N`` for a state, ``0..N-1`` for an input.

        Returns
        -------
        ScalarChaos
            A :class:`~stochtp.density.ScalarChaos`, with its ``pdf``, ``cdf``, ``probability``,
            ``method`` and ``exact``.
        """
        c, d, kmax = self._output(variable)
        return self._output_chaos(c, d, self._check_k(k, kmax))

    def pdf(self, variable: str, k: int, x: ArrayLike) -> np.ndarray:
        """Evaluate the density of ``variable`` at step ``k`` at ``x``.

        Exact for a degree-one chaos (the product of the germs' characteristic functions,
        inverted, or a closed form); a chaos of degree > 1 in several germs falls back to a
        kernel density estimate and warns (see :mod:`stochtp.density`).

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        k : int
            The step.
        x : array_like
            The points.

        Returns
        -------
        ndarray
            The density at ``x``.

        Examples
        --------
        >>> import numpy as np, stochtp as st
        >>> sol = st.solve(st.examples.scalar_noise(), 12)
        >>> x = np.linspace(-4, 4, 2001)
        >>> round(float(np.trapezoid(sol.pdf("x", 6, x), x)), 6)
        1.0
        """
        return self.chaos(variable, k).pdf(x)

    def cdf(self, variable: str, k: int, x: ArrayLike) -> np.ndarray:
        """Evaluate the distribution function ``P[variable(k) ≤ x]``.

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        k : int
            The step.
        x : array_like
            The points.

        Returns
        -------
        ndarray
            The probabilities, of the shape of ``x``.
        """
        return self.chaos(variable, k).cdf(x)

    def probability(self, variable: str, k: int, lower: float | None = None,
                    upper: float | None = None) -> float:
        """Compute the exact ``P[lower ≤ variable(k) ≤ upper]`` (a missing bound is infinite).

        Parameters
        ----------
        variable : str
            The name of a state or an input.
        k : int
            The step.
        lower, upper : float or None, default None
            The bounds; ``None`` for no bound on that side.

        Returns
        -------
        float
            The probability.
        """
        return self.chaos(variable, k).probability(lower, upper)

    def constraint_report(self, n_samples: int = 10_000, seed: int | np.random.Generator | None = 0,
                          confidence: float = 0.95) -> pd.DataFrame:
        """Audit the real satisfaction of every chance constraint next to its tightened bound.

        A method, as it samples; the frame of the argument-free
        :attr:`stochtp.Stationary.constraints` has the same first columns.

        Parameters
        ----------
        n_samples : int, default 10_000
            The number of PCE realisations of the Monte Carlo column ``mc``.
        seed : int or numpy.random.Generator or None, default 0
            The seed of their draws.
        confidence : float, default 0.95
            The level of the Wilson interval ``ci_low, ci_high``, in ``(0, 1)``.

        Returns
        -------
        DataFrame
            One row per constraint, step and side (a two-sided constraint has two):
            ``constraint`` (its index in ``problem.chance``), ``label``, ``k``, ``side``
            (``"lower"`` or ``"upper"``), ``bound``, ``mean``, ``std``, ``tightening`` (``λ``),
            ``margin`` (the distance of ``mean ± λ·std`` inside this side's bound; ≥ 0 when the
            tightened constraint holds), ``prob`` (the probability promised), then for the whole
            constraint at that step: ``exact`` (the probability from the exact density),
            ``method`` (how it was computed), ``mc`` (the fraction of ``n_samples`` PCE
            realisations inside the bounds) and ``ci_low``, ``ci_high`` (its Wilson
            ``confidence`` interval).

        Warns
        -----
        DensityApproximationWarning
            When some ``exact`` values are approximations (a kernel density estimate, or a capped
            inversion: see :mod:`stochtp.density`): one for the whole report, saying how many.

        Examples
        --------
        >>> import stochtp as st
        >>> rep = st.solve(st.examples.scalar_noise(), 12).constraint_report(n_samples=2000)
        >>> bool((rep["exact"] >= rep["prob"]).all())  # Cantelli is distribution-free
        True
        """
        from scipy import stats as _stats

        from .density import DensityApproximationWarning

        if not isinstance(confidence, (int, float)) or not 0 < confidence < 1:
            raise ProblemError(f"confidence: expected a level in (0, 1), got {confidence!r}")
        Xs, Us = self.sample_arrays(n_samples, seed)
        rows, approximate = [], {}
        with warnings.catch_warnings():
            # one warning for the whole report (below), not one per constraint, step and bound
            warnings.simplefilter("ignore", DensityApproximationWarning)
            for row in self.problem.chance_rows:
                for k in row.steps(self.N):
                    chaos = self._output_chaos(row.c, row.d, k)
                    ys = Xs[:, k] @ row.c + (Us[:, k] @ row.d if row.involves_input else 0.0)
                    inside = np.ones(n_samples, dtype=bool)
                    if row.lower is not None:
                        inside &= ys >= row.lower
                    if row.upper is not None:
                        inside &= ys <= row.upper
                    hits = int(inside.sum())
                    ci = _stats.binomtest(hits, n_samples).proportion_ci(confidence, method="wilson")
                    exact = chaos.probability(row.lower, row.upper)
                    for side, bound in row.sides:
                        if chaos.method != "constant" and not chaos.exact:
                            approximate[chaos.method] = approximate.get(chaos.method, 0) + 1
                        rows.append({"constraint": row.index, "label": row.label, "k": k, "side": side,
                                     "bound": bound, "mean": chaos.mean, "std": chaos.std,
                                     "tightening": row.tightening,
                                     "margin": row.margin(side, chaos.mean, chaos.std), "prob": row.prob,
                                     "exact": exact, "method": chaos.method, "mc": hits / n_samples,
                                     "ci_low": ci.low, "ci_high": ci.high})
        if approximate:
            how = ", ".join(f"{n} by {m!r}" for m, n in approximate.items())
            warnings.warn(f"constraint_report: the 'exact' probability of {sum(approximate.values())} of "
                          f"{len(rows)} rows is an approximation ({how}; see the 'method' column: 'kde' is a "
                          "Gaussian kernel density estimate, not exact)", DensityApproximationWarning, stacklevel=2)
        cols = [*CONSTRAINT_COLUMNS[:2], "k", *CONSTRAINT_COLUMNS[2:], "exact", "method", "mc", "ci_low",
                "ci_high"]
        return pd.DataFrame(rows, columns=cols)


def _germs_of(vc: VectorChaos, source, value: np.ndarray, argname: str) -> list[float]:
    """Germ values of a random vector whose realisation is ``value``."""
    if not vc.germs:
        return []
    if all(g.degree == 1 for g in vc.germs):
        C = np.column_stack([g.coefficients[:, 0] for g in vc.germs])
        psi, *_ = np.linalg.lstsq(C, value - vc.mean, rcond=None)
        if not np.allclose(C @ psi, value - vc.mean, atol=1e-9 * (1 + np.abs(value).max())):
            raise ProblemError(f"{argname}: the realisation {value} is outside the support of the "
                               "distribution's chaos")
        out = []
        for g, ps in zip(vc.germs, psi, strict=True):
            germ = g.family.germ
            out.append(float(germ.mean() + germ.std() * ps))
            lo, hi = g.family.support
            if not lo - 1e-9 * (1 + abs(lo)) <= out[-1] <= hi + 1e-9 * (1 + abs(hi)):
                raise ProblemError(f"{argname}: the realisation {value} is outside the support of the "
                                   "distribution")
        return out
    if isinstance(source, MultivariateNormal) or not isinstance(source, (list, tuple)):
        raise ProblemError(f"{argname}: cannot map a realisation to germs for this distribution")
    out = []
    for g in vc.germs:
        dist = source[g.component]
        if not isinstance(dist, Distribution):
            raise ProblemError(f"{argname}: cannot map a realisation to germs for {dist!r}")
        out.append(float(dist.to_germ(value[g.component])))
    return out
