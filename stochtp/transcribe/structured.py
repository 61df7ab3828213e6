"""The chance-constrained problem by an interior-point method whose every step is Riccati passes.

The structural fact of :mod:`~stochtp.transcribe.moment`: at the optimum of the convex PCE SOCP every
fluctuation basis function obeys one time-varying LQ problem, the fluctuation weights plus
``ν_i (c_i, d_i)(c_i, d_i)'`` at the step ``k_i`` of each constrained output ``y_i = c_i'x + d_i'u``.
For fixed weights ``ν`` one backward Riccati pass gives the gains ``K(ν)`` shared by all basis
functions, one forward Lyapunov pass the covariances ``Σ(k)`` and so the output variances
``v_i(ν) = ĉ_i'Σ(k_i)ĉ_i`` (``ĉ = c − K'd``).  The mean is a deterministic LQ problem; the
multipliers ``μ`` of the tightened constraints ``±ȳ_i + λ_i t_i ≤ ±b`` enter it as linear terms, so
its outputs are ``ȳ = ȳ₀ − G ŝ`` with ``ŝ_i = μ_upper − μ_lower`` and ``G`` the mean's output Green's
matrix (:attr:`StructuredProblem.G`, computed once).

With ``t_i`` the std bound of output ``i`` and ``w_i = t_i² − v_i(ν) ≥ 0`` its slack, the optimality
conditions of the SOCP in these variables are

* ``±ȳ_i + λ_i t_i + z_j = ±b_j``, ``z ≥ 0``, ``μ ≥ 0``, ``μ_j z_j = 0`` (the mean's constraints);
* ``λ_i Σ_{sides} μ_j = 2 ν_i t_i`` (stationarity in ``t``);
* ``ν_i w_i = 0``, ``ν ≥ 0``, ``w ≥ 0`` (the fluctuation's cone).

They are the central path, at ``μz = νw = τ → 0``, of the SOC log-barrier problem (the weights
``ν = τ/w`` are exactly the barrier's stationarity in the fluctuations), so a primal-dual
interior-point method with Mehrotra's predictor-corrector follows it.  Its Newton systems are in
the ``p = rows × steps`` outputs only: the Jacobian ``H = ∂v/∂ν`` has the closed form of
:func:`variance_jacobian`, the mean enters through ``G``; both are truncated where the closed loop
has forgotten an output to 1e-3 (:func:`memory_steps`; ``H``'s columns at √1e-3, its terms being
products of two propagations; the first run's steps at 1e-2 while far from feasible), so that the Newton
matrix, its unknowns interleaved per output, is a band matrix (:class:`_NewtonSystem`).  No coefficient array of the
PCE is ever formed; the answer is a :class:`~stochtp.transcribe.feedback.FeedbackLaw`.  The passes
over the steps (Riccati, covariances, Green's matrices, the Newton matrix's band storage) are
compiled (:mod:`~stochtp._kernels`), and the solve runs BLAS on one thread.

Where an input's optimal spread is zero (the apex of its cone) its weight grows without bound;
those outputs are iterated in ``ω = 1/ν`` (the complementarity ``w = τω``), in which the apex is a
regular point.

Every answer carries a certificate of optimality from weak duality of the SOCP
(:func:`dual_bound`): the mean's exact dual value at the multipliers and the fluctuations' exact
value at the weights give a lower bound on the optimum, so ``cost − bound`` bounds the distance to
the exact optimum; :func:`stochtp.solve` rejects an answer whose gap exceeds its tolerance.
"""

from __future__ import annotations

import functools
import time
import warnings

import numpy as np
from scipy.linalg import LinAlgWarning, lu_factor, lu_solve
from scipy.linalg.lapack import dgbtrf, dgbtrs

from .._kernels import green_pass, newton_band
from ..errors import ProblemError
from ..lifting import Lifting, lift
from ..lq import closed_loop_covariances, stage_costs, weighted_riccati
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .base import RawSolution
from .feedback import FeedbackLaw, affine_riccati, affine_value, fresh_covariances, mean_pass, stabilising_gains

__all__ = ["StructuredProblem", "BandMatrix", "solve_structured", "variance_jacobian", "dual_bound", "primal_dual",
           "memory_steps"]

#: Relative size below which the closed loop has forgotten an output: its column of the Green's
#: matrices is dropped from the earlier steps.  Only the Newton steps use them (their Jacobians are
#: then accurate to about this much); the residuals, the convergence test and the certificate are
#: exact.  Measured against 1e-8 (the Jacobians to rounding): the same iterations on the random
#: family (146 of 150 feasible problems, 1620 iterations against 1611) and on the scale benchmark
#: (n = 10, N = 400: 15 in 1.0 s against 2.2 s; n = 20, N = 400: 21 in 4.4 s against 20 in 19.5 s).
#: The variance Jacobian's columns are dropped at its square root (:meth:`StructuredProblem._green`):
#: the same 146 of 150 in 1618 iterations.
_FORGOTTEN = 1e-3

#: Where the iterate's relative infeasibility is above ``_EARLY_INFEASIBILITY`` (its first iterations,
#: whose steps the slacks block), the first run's Newton steps truncate the Green's matrices at
#: ``_FORGOTTEN_EARLY``: bands about a third narrower, the same iterations on the scale grid
#: (n = 10, N = 400: 0.34 against 0.39 s).  Where that run fails, the ladder of
#: :func:`solve_structured` starts again with them at ``_FORGOTTEN``.
_FORGOTTEN_EARLY = 1e-2
_EARLY_INFEASIBILITY = 1e-2

#: The weight of an output whose spread no weight moves (kept positive for the divisions; never updated).
_NO_WEIGHT = 1e-300

#: The weight, relative to its curvature, that holds an input output at the apex of its cone (the
#: apex rung of :func:`solve_structured`): its std is then ~1e-8 of its unweighted size.
_APEX_WEIGHT = 1e8

#: An input output whose weight is above this fraction of its curvature at a failed run's best
#: iterate is taken to be at the apex of its cone by the apex rung.
_APEX_GUESS = 0.5

#: The complementarity gap is not driven below this fraction of what the certificate needs
#: (``0.1·gap_tol·max(1, |cost|)`` spread over the complementarity pairs, the start's cost): where
#: the gap collapses ahead of the residuals the Newton systems lose the accuracy that reduces them
#: (n = 20, N = 100 of the scale benchmark: 87 iterations in two runs without it, 22 in one with it).
#: Not in the apex rung, where it kept three apex problems of the test family from converging.
_GAP_FLOOR = 1e-3

#: Rounds of the apex rung (each releases the outputs whose dual pair shows a nonzero optimal spread).
_APEX_ROUNDS = 4


def memory_steps(problem: StochasticLQ) -> float:
    """The steps after which the stationary unconstrained closed loop ``A − B K∞`` (the DARE gain of
    the fluctuation weights) has forgotten the constrained outputs to ``_FORGOTTEN``, as
    :meth:`StructuredProblem._green` measures it: the first ``j`` at which every output's
    ``‖β(j)‖ + ‖α(j)‖`` (``β(j) = A_cl'ʲ ĉ``, ``α(j) = B'β(j − 1)``, ``ĉ = c − K∞'d``) is below
    ``_FORGOTTEN`` of ``‖ĉ‖ + ‖d‖``; ``inf`` where no stabilising gain exists.  About
    ``log(1e-3) / log ρ`` with ``ρ`` the loop's spectral radius, plus its transient.

    It predicts the band of the mean's Green's matrix :attr:`StructuredProblem.G`, and so of the
    Newton systems (the chance constraints' weights only shorten it; the variance Jacobian's
    band, truncated at ``√_FORGOTTEN``, is about half of it).  Measured on the problems of ``benchmarks/bench_scale.py``
    (prediction against the band, in steps): 57 against 57 (the CSTR), 60 against 66 (n = 4),
    26 against 28 (n = 10), 74 against 74 (n = 20), 39 against 40 (n = 50).

    Examples
    --------
    >>> import stochtp as st
    >>> memory_steps(st.examples.scalar_noise())  # x+ = 2x + u under u = -1.5x: 3·2⁻ʲ ≤ 1e-3
    12.0
    """
    K = stabilising_gains(problem)[0]  # zero where none exists: the open loop's ρ, ≥ 1 then
    Acl = problem.A - problem.B @ K
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    if not rho < 1.0:
        return np.inf
    asymptotic = float(np.log(_FORGOTTEN) / np.log(rho)) if rho > 0.0 else 1.0
    rows = problem.chance_rows
    if not rows:
        return asymptotic
    c = np.array([r.c for r in rows], dtype=float).T  # (n, rows)
    d = np.array([r.d for r in rows], dtype=float).T  # (m, rows)
    beta = c - K.T @ d
    top = np.maximum(np.linalg.norm(beta, axis=0) + np.linalg.norm(d, axis=0), 1e-300)
    for j in range(1, 4 * int(np.ceil(asymptotic)) + 10):
        alpha, beta = problem.B.T @ beta, Acl.T @ beta
        if np.all(np.linalg.norm(beta, axis=0) + np.linalg.norm(alpha, axis=0) <= _FORGOTTEN * top):
            return float(j)
    return asymptotic


class StructuredProblem:
    """The data of one chance-constrained problem and horizon in the form the method works on.

    Parameters
    ----------
    problem : StochasticLQ
        With chance constraints.
    N : int
    lifting : Lifting, optional
    x0_mean : (n,) array, optional
        Replaces the mean of ``X(0)``.

    Attributes
    ----------
    p : int
        Number of constrained outputs (rows × their steps), ordered by step, then row.
    step, row : (p,) int arrays
        Step and chance row of each output.
    G : BandMatrix
        The mean's output Green's matrix: ``ȳ = ȳ₀ − G ŝ`` for linear terms ``ŝ_i y_i`` in the cost
        (zero beyond ``G.band`` from its diagonal).
    G_early : BandMatrix
        ``G`` truncated at ``_FORGOTTEN_EARLY`` (the first run's Newton steps far from feasibility).
    y0 : (p,) array
        The mean outputs of the unconstrained mean.
    """

    def __init__(self, problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                 x0_mean: np.ndarray | None = None):
        if not problem.chance_rows:
            raise ProblemError("method: 'structured' solves chance-constrained problems; this one has none "
                               "(use method='riccati')")
        self.problem, self.N = problem, N
        self.lifting = lifting if lifting is not None else lift(problem, N)
        P = problem
        self.A, self.B = P.A, P.B
        self.n, self.m = P.n, P.m
        rows = P.chance_rows
        # rows on the same output (e.g. its two bounds given as two one-sided rows) share one cone:
        # one std bound t and one weight ν per step, each row's sides keeping their own λ
        groups: list[list[int]] = []
        for j, r in enumerate(rows):
            for g in groups:
                first = rows[g[0]]
                if np.array_equal(first.c, r.c) and np.array_equal(first.d, r.d):
                    g.append(j)
                    break
            else:
                groups.append([j])
        # the rows that involve an input last: their outputs of step N (which do not exist) are
        # then the last ones of the order, so that the outputs are a prefix of (step, row)
        groups.sort(key=lambda g: rows[g[0]].involves_input)
        self.groups = groups
        self.R = len(groups)
        self.c = np.array([rows[g[0]].c for g in groups], dtype=float)
        self.d = np.array([rows[g[0]].d for g in groups], dtype=float)
        valid = np.ones((N + 1, self.R), dtype=bool)
        valid[N, [j for j, g in enumerate(groups) if rows[g[0]].involves_input]] = False
        self.index = np.flatnonzero(valid.ravel())  # output i ↔ flat (step, output row) position
        self.p = self.index.size
        assert np.array_equal(self.index, np.arange(self.p))
        self.step = self.index // self.R
        self.row = self.index % self.R  # the output row (group) of each output
        side_out, side_sign, side_bound, side_lam, side_row = [], [], [], [], []
        for i, g in enumerate(self.row):
            for j in groups[g]:
                for name, bound in rows[j].sides:
                    side_out.append(i)
                    side_sign.append(1.0 if name == "upper" else -1.0)
                    side_bound.append(float(bound))
                    side_lam.append(rows[j].tightening)
                    side_row.append(j)
        self.side_out = np.array(side_out, dtype=int)
        self.side_sign = np.array(side_sign)
        self.side_lam = np.array(side_lam)
        self.side_row = np.array(side_row, dtype=int)  # the chance row of each side
        self.lam = np.zeros(self.p)  # the largest tightening on each output
        np.maximum.at(self.lam, self.side_out, self.side_lam)
        self.side_bound = np.array(side_bound)
        self.W = fresh_covariances(self.lifting)
        self._last_passes = None
        self.weights = P.fluctuation_weights
        self.x0 = (self.lifting.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float))
        self.dist = self.lifting.noise_mean @ P.E.T
        K, G, _, Acl = mean_pass(P, N, None)
        self.G = self._green(K, Acl, G, None).scaled(0.5)
        self.G_early = self._green(K, Acl, G, None, _FORGOTTEN_EARLY).scaled(0.5)
        self.y0 = self.mean_outputs(*self.mean_trajectory(np.zeros(self.p)))

    # -- the mean -----------------------------------------------------------------------------
    def _linear_terms(self, shat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-step linear cost terms ``(q_x (N+1, n), r_u (N, m))`` of ``Σ_i ŝ_i y_i``."""
        full = np.zeros((self.N + 1) * self.R)
        full[self.index] = shat
        full = full.reshape(self.N + 1, self.R)
        return full @ self.c, full[:self.N] @ self.d

    def mean_trajectory(self, shat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mean ``x (N+1, n)``, ``u (N, m)`` minimising the mean cost plus ``Σ ŝ_i ȳ_i``."""
        return affine_riccati(self.problem, self.dist, self.x0, self.N, linear=self._linear_terms(shat))

    def mean_dual_value(self, shat: np.ndarray) -> float:
        """``min`` over the mean of its cost plus ``Σ ŝ_i ȳ_i`` (the value function at ``x̄(0)``)."""
        return affine_value(self.problem, self.dist, self.x0, self.N, linear=self._linear_terms(shat))

    def outputs(self, shat: np.ndarray) -> np.ndarray:
        """The mean's constrained outputs ``ȳ(ŝ)`` from its trajectory (one affine Riccati pass): exact,
        where ``ȳ₀ − G ŝ`` carries the truncation of ``G`` (entries below ``_FORGOTTEN`` of their column
        dropped).  The Newton steps use ``G``; every
        residual, and so the convergence test, uses this."""
        return self.mean_outputs(*self.mean_trajectory(shat))

    def mean_outputs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        y = x @ self.c.T
        y[:self.N] += u @ self.d.T
        return y.ravel()[self.index]

    def mean_cost(self, x: np.ndarray, u: np.ndarray) -> float:
        """The mean's part of the cost of the trajectory ``x (N+1, n)``, ``u (N, m)``."""
        return float(stage_costs(self.problem, x[:, :, None], u[:, :, None]).sum())

    def polish_mean(self, sigma: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The mean's convex QP with the stds fixed: ``min`` mean cost subject to
        ``±ȳ_i + λ_i σ_i ≤ ±b`` (the bounds moved inside by 3e-9 of
        each row's size, more than Clarabel's tolerance), solved by Clarabel.
        Returns ``(x, u, μ)`` (the sides' multipliers), or ``None`` if Clarabel does not solve it."""
        import scipy.sparse as sp

        from ..lq import clarabel_settings, solve_clarabel

        P_, N, n, m = self.problem, self.N, self.n, self.m
        nx, nu_ = (N + 1) * n, N * m
        eye_N = sp.identity(N, format="csc")
        Pm = sp.block_diag([sp.kron(eye_N, sp.csc_matrix(np.block([[P_.Q, P_.S], [P_.S.T, P_.R]]))), P_.Qf]).tocsc()
        # the variables stacked per step: (x(0), u(0), x(1), u(1), ..., x(N))
        size = nx + nu_
        q = np.concatenate([np.concatenate([P_.q, P_.r])] * N + [P_.qf])
        blk = n + m
        rows, cols, vals = [], [], []
        beq = [self.x0]
        for i in range(n):
            rows.append(i), cols.append(i), vals.append(1.0)
        AB = np.hstack([P_.A, P_.B])
        for k in range(N):
            r0 = n + k * n
            for i in range(n):
                for j in range(blk):
                    if AB[i, j] != 0:
                        rows.append(r0 + i), cols.append(k * blk + j), vals.append(-AB[i, j])
                rows.append(r0 + i), cols.append((k + 1) * blk + i), vals.append(1.0)
            beq.append(self.dist[k])
        Aeq = sp.csc_matrix((vals, (rows, cols)), shape=((N + 1) * n, size))
        # inequality rows: s_j (c'x(k) + d'u(k)) ≤ s_j b_j − λσ − margin
        k_side = self.step[self.side_out]
        r_side = self.row[self.side_out]
        rows, cols, vals = [], [], []
        for j, (k, r) in enumerate(zip(k_side, r_side, strict=True)):
            for i in np.flatnonzero(self.c[r]):
                rows.append(j), cols.append(k * blk + i), vals.append(self.side_sign[j] * self.c[r, i])
            if k < N:
                for i in np.flatnonzero(self.d[r]):
                    rows.append(j), cols.append(k * blk + n + i), vals.append(self.side_sign[j] * self.d[r, i])
        Ain = sp.csc_matrix((vals, (rows, cols)), shape=(self.side_out.size, size))
        size = np.zeros(self.R)  # each row's size as the a-posteriori check measures it (bounds, spreads)
        np.maximum.at(size, r_side, np.abs(self.side_bound))
        np.maximum.at(size, self.row, self.lam * sigma)
        scale = size[r_side]
        bin_ = self.side_sign * self.side_bound - self.side_lam * sigma[self.side_out] - 3e-9 * scale
        A = sp.vstack([Aeq, Ain]).tocsc()
        b = np.concatenate([np.concatenate(beq), bin_])
        cones = [("zero", Aeq.shape[0]), ("nonnegative", Ain.shape[0])]
        out = solve_clarabel(sp.triu(2.0 * Pm).tocsc(), q, A, b, cones, clarabel_settings(settings.clarabel))
        if out.status != "Solved":
            return None
        stacked = np.concatenate([out.x, np.zeros(m)]).reshape(N + 1, blk)
        mu = np.maximum(out.z[Aeq.shape[0]:], 0.0)
        return stacked[:, :n].copy(), stacked[:N, n:].copy(), mu

    # -- the fluctuations ---------------------------------------------------------------------
    def fluctuations(self, nu: np.ndarray):
        """One Riccati pass with the weights ``ν`` and one covariance pass.

        Returns ``(v, K, A_cl, G, Σ, value)``: the output variances, the gains, the closed loops,
        the matrices ``R + B'PB`` of each step, the covariances and the optimal weighted cost
        ``Σ_k tr(P(k) W(k))`` (the fluctuations' cost plus ``Σ ν_i v_i``).  The last result is kept:
        the residuals, the certificate and the next Newton step of one iterate share its passes."""
        key = np.asarray(nu, dtype=float).tobytes()
        if self._last_passes is not None and self._last_passes[0] == key:
            return self._last_passes[1]
        out = self._fluctuations(np.asarray(nu, dtype=float))
        self._last_passes = (key, out)
        return out

    def _fluctuations(self, nu: np.ndarray):
        N, R, A, B, n = self.N, self.R, self.A, self.B, self.n
        Qt, Rt, St = self.weights
        full = np.zeros((N + 1) * R)
        full[self.index] = nu
        full = full.reshape(N + 1, R)
        # each step's joint (x, u) weight: the fluctuation weights plus ν_i g_i g_i', g_i = (c_i, d_i)
        g = np.concatenate([self.c, self.d], axis=1)
        Wk = np.matmul(g.T[None] * full[:, None, :], g)
        Wk[:, :n, :n] += Qt
        Wk[:, n:, n:] += Rt
        Wk[:, :n, n:] += St
        Wk[:, n:, :n] += St.T
        AB = np.concatenate([A, B], axis=1)
        P = self.problem.Qf + Wk[N, :n, :n] - Qt
        K, G, value, failed = weighted_riccati(AB, Wk, np.ascontiguousarray(P), self.W)
        if failed >= 0:
            raise np.linalg.LinAlgError(f"singular R + B'PB at step {failed} of the fluctuations' Riccati pass")
        Acl = A[None] - np.matmul(B, K)
        Sig = closed_loop_covariances(Acl, self.W)
        chat = np.empty((N + 1, R, n))
        chat[:N] = self.c[None] - np.matmul(self.d[None], K)
        chat[N] = self.c
        v = np.einsum("kri,kri->kr", np.matmul(chat, Sig), chat).ravel()[self.index]
        return v, K, Acl, G, Sig, value

    @property
    def G_band(self) -> int:
        """The band of :attr:`G` (in outputs)."""
        return self.G.band

    def _green(self, K, Acl, G, Sig, forgotten: float | None = None) -> BandMatrix:
        """``Σ_l (α_i(l)' G_l⁻¹ α_j(l)) · (β_i(l)' Σ_l β_j(l))`` over the steps ``l ≤ min(k_i, k_j)``
        (the second factor is 1 when ``Sig`` is None), for all pairs of outputs, in band storage.

        ``β_i(k_i) = ĉ_i``, ``β_i(l) = A_cl(l)'β_i(l+1)`` and ``α_i(k_i) = d_i``,
        ``α_i(l) = B'β_i(l+1)`` below: ``α_i(l)`` is how the input of step ``l`` moves output ``i``
        under the closed loop, ``β_i(l)`` how its state does.  Each step adds one dense block on the
        diagonal, of the outputs from that step on which the closed loop still remembers.

        A column is forgotten where its ``‖β‖ + ‖α‖`` falls below ``_FORGOTTEN`` of its start.  The
        terms of the variance Jacobian (``Sig`` given) are products of two such factors per output,
        ``(α_i'G⁻¹α_j)(β_i'Σβ_j)``, so there a column is forgotten at ``√_FORGOTTEN``: its terms are
        then below ``_FORGOTTEN`` of its first, as those of the mean's ``G`` are at ``_FORGOTTEN``."""
        N, R, p, n = self.N, self.R, self.p, self.n
        forgotten = _FORGOTTEN if forgotten is None else forgotten
        forgotten = forgotten if Sig is None else float(np.sqrt(forgotten))
        chat = self.c[None] - np.matmul(self.d[None], K)  # (N, R, n): ĉ_i' of each step's outputs
        top = np.empty((N + 1) * R)  # each output's ‖ĉ‖ + ‖d‖ at its own step
        top[:N * R] = (np.linalg.norm(chat, axis=2) + np.linalg.norm(self.d, axis=1)).ravel()
        top[N * R:] = np.linalg.norm(self.c, axis=1)
        np.maximum(top, 1e-300, out=top)
        G_inv = np.linalg.inv(G)  # (N, m, m): one batched inversion instead of a solve per step
        spread = Sig is not None
        store, cap, band = green_pass(chat, self.c, self.d, np.ascontiguousarray(self.B), Acl, G_inv,
                                      Sig if spread else np.zeros((1, n, n)), spread, forgotten, top)
        # the outputs are the first p of (step, row) (the missing ones, inputs at step N, are last)
        rows = store[:p, cap - band:cap + band + 1].copy()
        rows[np.arange(p)[:, None] + np.arange(-band, band + 1)[None, :] >= p] = 0.0
        return BandMatrix(rows)

    def variance_jacobian(self, K, Acl, G, Sig, forgotten: float | None = None) -> BandMatrix:
        """``H = ∂v/∂ν`` (symmetric, negative semidefinite): ``H_ij = −2 Σ_l (α_i'G_l⁻¹α_j)(β_i'Σ_l β_j)``,
        in band storage (zero beyond ``H.band`` from its diagonal; its columns dropped at
        ``√forgotten``, by default ``√_FORGOTTEN``: :meth:`_green`)."""
        return self._green(K, Acl, G, Sig, forgotten).scaled(-2.0)


def variance_jacobian(data: StructuredProblem, nu: np.ndarray) -> np.ndarray:
    """``∂v/∂ν`` at the weights ``nu`` as a dense ``(p, p)`` array: the closed form of
    :meth:`StructuredProblem.variance_jacobian`."""
    _, K, Acl, G, Sig, _ = data.fluctuations(nu)
    return data.variance_jacobian(K, Acl, G, Sig).toarray()


def primal_dual(data: StructuredProblem, mu: np.ndarray, nu: np.ndarray) -> tuple[float, float]:
    """The cost of the policy of ``(mu, nu)`` (the mean of the multipliers ``mu``, the gains of the
    weights ``nu``) and the dual bound :func:`dual_bound` of the same pair."""
    shat = np.bincount(data.side_out, weights=data.side_sign * mu, minlength=data.p)
    v, *_, value = data.fluctuations(nu)
    mean_cost = data.mean_cost(*data.mean_trajectory(shat))
    return mean_cost + value - float(nu @ v), dual_bound(data, mu, nu)


def dual_bound(data: StructuredProblem, mu: np.ndarray, nu: np.ndarray) -> float:
    """A lower bound on the optimal cost from weak duality of the SOCP, at side multipliers ``mu``
    and fluctuation weights ``nu``.

    With the cone of output ``i`` written ``‖y_i‖ ≤ t_i`` and its dual pair ``(η_i, ξ_i)``,
    ``‖ξ_i‖ ≤ η_i``, take ``ξ_i = 2 ν_i y_i`` (``y_i`` the fluctuation outputs under the gains of
    ``ν``) and ``η_i = Σ_{sides} λ_j μ_j``; where ``2ν_i√v_i`` exceeds ``η_i`` the multipliers of that
    output are raised until the pair is feasible.  The fluctuations under the gains of ``ν`` are then
    the exact minimisers of the Lagrangian's fluctuation part, whose value is the weighted Riccati
    cost ``Σ tr(P W)`` plus ``Σ ν_i v_i``; the mean's part is its LQ value with the linear terms of
    ``μ``.  Their sum minus ``Σ μ_j b_j`` is the dual function: at most the optimal cost.
    """
    v, *_, value = data.fluctuations(nu)
    sigma = np.sqrt(np.maximum(v, 0.0))
    need = 2.0 * nu * sigma  # Σ_{sides} λ_j μ_j needed for a feasible dual pair
    mu = np.array(mu, dtype=float)
    have = np.bincount(data.side_out, weights=data.side_lam * mu, minlength=data.p)
    short = np.flatnonzero(need > have)
    for i in short:
        sides = np.flatnonzero(data.side_out == i)
        if have[i] > 0:
            mu[sides] *= need[i] / have[i]
        else:  # any side makes a feasible pair
            mu[sides[0]] = need[i] / data.side_lam[sides[0]]
    shat = np.bincount(data.side_out, weights=data.side_sign * mu, minlength=data.p)
    mean_part = data.mean_dual_value(shat) - float(mu @ (data.side_sign * data.side_bound))
    return mean_part + value + float(nu @ v)


class BandMatrix:
    """A square matrix that vanishes beyond ``band`` from its diagonal, stored by rows:
    ``rows[i, band + e]`` is its entry ``(i, i + e)`` (zero where ``i + e`` is outside).

    Holds ``p·(2·band + 1)`` numbers instead of ``p²``; ``M @ x`` is one pass over them.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 2.0]])
    >>> M = BandMatrix.from_dense(X, 1)
    >>> M @ np.ones(3), np.array_equal(M.toarray(), X)
    (array([3., 4., 3.]), True)
    """

    def __init__(self, rows: np.ndarray):
        self.rows = rows
        self.p = rows.shape[0]
        self.band = (rows.shape[1] - 1) // 2
        self.shape = (self.p, self.p)

    @classmethod
    def from_dense(cls, X: np.ndarray, band: int) -> BandMatrix:
        """The band of ``X`` (its entries beyond ``band`` are dropped)."""
        p = X.shape[0]
        rows = np.zeros((p, 2 * band + 1))
        for e in range(-band, band + 1):
            i = np.arange(max(0, -e), min(p, p - e))
            rows[i, band + e] = X[i, i + e]
        return cls(rows)

    def _shifted(self, x: np.ndarray) -> np.ndarray:
        """``S[i, band + e] = x[i + e]`` (zero outside), a read-only view of a padded copy."""
        b = self.band
        pad = np.zeros(self.p + 2 * b)
        pad[b:b + self.p] = x
        return np.lib.stride_tricks.as_strided(pad, shape=(self.p, 2 * b + 1), strides=(8, 8), writeable=False)

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", self.rows, self._shifted(np.asarray(x, dtype=float)))

    def scaled(self, factor: float) -> BandMatrix:
        return BandMatrix(self.rows * factor)

    def scale_columns(self, J: np.ndarray) -> BandMatrix:
        """``M · diag(J)``."""
        return BandMatrix(self.rows * self._shifted(J))

    def toarray(self) -> np.ndarray:
        X = np.zeros((self.p, self.p))
        for e in range(-self.band, self.band + 1):
            i = np.arange(max(0, -e), min(self.p, self.p - e))
            X[i, i + e] = self.rows[i, self.band + e]
        return X


# -- the interior-point method ------------------------------------------------------------------

#: The Newton system is factored as a band matrix (LAPACK's ``gbtrf``) where its half-bandwidth is
#: below this fraction of its order, else densely (``getrf``).  Measured on 2 cores at order 2400:
#: half-band 391 in 54 ms against 176–315 ms dense; half-band 1255 in 225 ms against 206 ms.
_BAND_FRACTION = 0.3


class _NewtonSystem:
    """The Newton matrix of one iterate, factored once and solved for several right-hand sides:

    ``[[I + diag(a) G, diag(r12) K], [diag(r21) G, diag(r22) K + diag(e2)]]`` with
    ``K = H diag(J) + diag(b)``, the rows ``fixed`` of its second block replaced by identity rows.

    ``G`` and ``H`` (symmetric) vanish beyond the offset ``band`` from their diagonals (the closed loop forgets an
    output: :meth:`StructuredProblem._green`), so with the unknowns interleaved per output,
    ``(dŝ_1, dθ_1, dŝ_2, …)``, the matrix is a band matrix of half-bandwidth ``2·band + 1``, its rows
    equilibrated before LAPACK's ``gbtrf`` factors it (:func:`~stochtp._kernels.newton_band`)."""

    def __init__(self, G: BandMatrix, H: BandMatrix, J, band, a, r12, r21, r22, b, e2, fixed,
                 buffer: np.ndarray | None = None):
        p = G.p
        self.p = p
        half = 2 * band + 1
        self.banded = half < _BAND_FRACTION * 2 * p
        if not self.banded:
            M = np.empty((2 * p, 2 * p))
            G, HJ = G.toarray(), H.toarray() * J[None, :]
            np.multiply(G, a[:, None], out=M[:p, :p])
            M[:p, :p][np.diag_indices(p)] += 1.0
            np.multiply(HJ, r12[:, None], out=M[:p, p:])
            M[:p, p:][np.diag_indices(p)] += r12 * b
            np.multiply(G, r21[:, None], out=M[p:, :p])
            np.multiply(HJ, r22[:, None], out=M[p:, p:])
            M[p:, p:][np.diag_indices(p)] += r22 * b + e2
            rows = p + np.flatnonzero(fixed)
            M[rows, :] = 0.0
            M[rows, rows] = 1.0
            with warnings.catch_warnings():
                # an ill-conditioned Newton system: a numerical failure of this run, not a warning
                warnings.simplefilter("error", LinAlgWarning)
                try:
                    self.lu = lu_factor(M, check_finite=False, overwrite_a=True)
                except LinAlgWarning as exc:
                    raise np.linalg.LinAlgError(str(exc)) from None
            return
        kl = ku = half
        ab, self.scale = newton_band(G.rows, H.rows, J, a, r12, r21, r22, b, e2, fixed, kl, ku,
                                     buffer if buffer is not None else np.empty((0, 0)).T)
        self.buffer = ab  # overwritten by its factors; free for the next iterate's matrix
        lu, piv, info = dgbtrf(ab, kl, ku, overwrite_ab=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular Newton system (gbtrf info {info})")
        self.lu, self.piv, self.kl, self.ku = lu, piv, kl, ku

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """The solution ``(dŝ, dθ)`` (stacked, not interleaved) for ``rhs`` stacked the same way."""
        p = self.p
        if not self.banded:
            return lu_solve(self.lu, rhs, check_finite=False)
        y = np.empty(2 * p)
        y[0::2], y[1::2] = rhs[:p], rhs[p:]
        y *= self.scale
        x, info = dgbtrs(self.lu, self.kl, self.ku, y, self.piv)
        if info != 0:
            raise np.linalg.LinAlgError(f"band solve failed (gbtrs info {info})")
        return np.concatenate([x[0::2], x[1::2]])


def _step_to_boundary(x: np.ndarray, dx: np.ndarray) -> float:
    neg = dx < 0
    return min(1.0, float(np.min(-x[neg] / dx[neg]))) if neg.any() else 1.0


class _Failure(Exception):
    def __init__(self, status: str, message: str, best=None):
        super().__init__(message)
        self.status = status
        self.best = best  # (mu, nu) of the best iterate, or None


def _ipm(data: StructuredProblem, options: dict, record: list, start: tuple | None = None,
         forced: np.ndarray | None = None, free_curvature: bool = False):
    """The primal-dual iteration (module docstring); returns ``(mu, nu, iterations)``.

    ``forced`` (a mask of input outputs) holds those outputs at the apex of their cones: their weight
    is fixed at ``_APEX_WEIGHT`` times their curvature, so their spread is ~1e-8 of its natural size,
    and only the mean sees their constraint (as for the outputs whose spread no weight moves).

    ``free_curvature`` scales the inputs' starting weights by their curvature without weights,
    ``d'(R + B'PB)d``, instead of that under the small weights ``λ/(2t)/100`` (whose size depends on the
    units of the outputs)."""
    p, ps = data.p, data.side_out.size
    so, sg, lam = data.side_out, data.side_sign, data.lam
    lam_s = data.side_lam
    bhat = sg * data.side_bound
    tol, max_iter, switch = float(options["tol"]), int(options["max_iter"]), float(options["apex_switch"])
    line_search = bool(options["line_search"])
    coarse_start = bool(options.get("coarse_start", False))
    dd = data.d[data.row]
    has_u = np.any(dd != 0, axis=1)
    dnorm2 = np.maximum((dd ** 2).sum(1), 1e-300)
    kk = np.minimum(data.step, data.N - 1)

    def outputs_of(side_values):  # Σ over the sides of each output
        return np.bincount(so, weights=side_values, minlength=p)

    # start: the std bounds a little above the unconstrained stds, small weights on the natural
    # scale of each output (its curvature: d'(R + B'PB)d for an input, c'Q̃c for a state), the
    # multipliers that meet the t-stationarity, the slacks of the constraints (kept positive)
    v, K, Acl, G, Sig, _ = data.fluctuations(np.zeros(p))
    dGd_free = np.einsum("pi,pij,pj->p", dd, G[kk], dd)  # the inputs' curvature without weights
    t = np.sqrt(np.maximum(v, 0.0)) * 1.05 + 1e-6 * (1.0 + np.sqrt(max(float(v.max()), 0.0)))
    slack = bhat - sg * data.y0[so] - lam_s * t[so]
    floor = 0.1 * max(1e-3, float(np.abs(slack).mean()))
    w = np.maximum(t ** 2 - v, 1e-2 * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    lam_sum = np.bincount(so, weights=lam_s, minlength=p)  # Σ_{sides} λ_j of each output
    v, K, Acl, G, Sig, _ = data.fluctuations(np.maximum(1e-2 * lam_sum / (2 * t), 1e-8))
    w = np.maximum(t ** 2 - v, 1e-2 * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    dGd = np.einsum("pi,pij,pj->p", dd, G[kk], dd)
    cc = data.c[data.row]
    cQc = np.einsum("pi,ij,pj->p", cc, data.weights[0], cc)
    cnorm2 = (cc ** 2).sum(1)
    curvature, size = np.where(has_u, dGd_free if free_curvature else dGd, cQc), np.where(has_u, dnorm2, cnorm2) ** 2
    scale = np.ones(p)
    np.divide(curvature, size, out=scale, where=(size > 0) & (curvature > 0))
    nu = float(options["initial_weight"]) * scale
    v, K, Acl, G, Sig, _ = data.fluctuations(nu)
    w = np.maximum(t ** 2 - v, 1e-2 * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    # outputs whose spread no weight moves (a state, or any output without initial spread, at k = 0):
    # their std bound is their std, their weight stays 0; only the mean sees their constraint
    fixed = (data.step == 0) & ((~has_u) | (float(np.abs(data.W[0]).max()) == 0.0))
    if data.lifting.L == 1:
        fixed[:] = True
    nu[fixed] = _NO_WEIGHT
    v, K, Acl, G, Sig, _ = data.fluctuations(nu)
    w[fixed] = 0.0
    t = np.sqrt(np.maximum(v, 0.0) + w)
    mu = (2 * nu * t / np.maximum(lam_sum, 1e-300))[so]
    mu = np.maximum(mu, 1e-3 * max(float(mu.max()), 1e-12))
    z = np.maximum(bhat - sg * data.y0[so] - lam_s * t[so], floor)
    if start is not None:  # a restart from an earlier run's least infeasible iterate
        mu, z, w, nu = (np.array(a, dtype=float) for a in start)
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
    if forced is not None and (forced & ~fixed).any():
        forced = forced & ~fixed
        nu[forced] = _APEX_WEIGHT * scale[forced]
        w[forced] = 0.0
        fixed = fixed | forced
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
        z = np.maximum(z, floor)

    def residuals(mu, z, w, nu, apex, target):
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
        y = data.outputs(outputs_of(sg * mu))
        r1 = sg * y[so] + lam_s * t[so] + z - bhat
        r3 = outputs_of(lam_s * mu) - 2 * nu * t
        r3 = np.where(apex, r3 / np.where(fixed, 1.0, nu), r3)
        r3[fixed] = 0.0
        c5 = np.where(apex, w - target / np.where(fixed, 1.0, nu), nu * w - target)
        return (v, K, Acl, G, Sig, t, y), r1, r3, c5

    last_step = 1.0
    gap = np.inf
    gap_tol, stall = float(options["gap_tol"]), int(options["stall"])
    bound_size = np.zeros(data.R)
    np.maximum.at(bound_size, data.row[so], np.abs(data.side_bound))
    best = (np.inf, -1, mu, nu)  # the lowest score, where it was reached
    closest = (np.inf, None)  # the least infeasibility and its iterate (mu, z, w, nu), to restart from
    least = (np.inf, np.inf, np.inf, 0)  # the least infeasibility, duality gap, residual; the last progress
    deadline = float(options.get("deadline", np.inf))
    buffers: list = []  # the band storage of the Newton systems, kept across iterates
    for it in range(max_iter + 1):
        if time.perf_counter() > deadline:
            raise _Failure("TimeLimit", f"stopped at its time limit at iteration {it} "
                           f"(Settings.structured['max_seconds'] = {options['max_seconds']})")
        dGd = np.einsum("pi,pij,pj->p", dd, G[kk], dd)
        apex = has_u & (nu * dnorm2 ** 2 > switch * np.maximum(dGd, 1e-300)) & ~fixed
        state, r1, r3, _ = residuals(mu, z, w, nu, apex, 0.0)
        gap = (mu @ z + nu @ w) / (ps + p)
        res = max(float(np.abs(r1).max()), float(np.abs(r3).max()))
        if it == 0:
            gap0, res0 = gap, max(res, 1e-300)
            # the complementarity the certificate needs, with three digits to spare (_GAP_FLOOR)
            start_cost = abs(primal_dual(data, mu, nu)[0])
            cost_scale = max(1.0, start_cost) if np.isfinite(start_cost) else 1.0
            gap_floor = _GAP_FLOOR * 0.1 * gap_tol * cost_scale / (ps + p)
        if not (np.isfinite(gap) and np.isfinite(res)):
            raise _Failure("NumericalError", f"non-finite iterate at iteration {it}")
        # optimality, measured as what the answer is held to: the tightened constraints (r1 bounds
        # their violation, since t ≥ σ and z ≥ 0) and the certified duality gap
        # relative to each row's size as the a-posteriori check measures it: its bounds, means and spreads
        y_now = state[-1]
        size = bound_size.copy()
        np.maximum.at(size, data.row, np.maximum(np.abs(y_now), lam * t))
        infeasibility = max(float((r1 / np.maximum(size[data.row[so]], 1e-300)).max()), 0.0)
        certified = np.inf
        if infeasibility <= 10 * tol:
            cost, bound = primal_dual(data, mu, nu)
            certified = (cost - bound) / max(1.0, abs(cost))
        score = max(infeasibility / tol, certified / (0.1 * gap_tol))
        record.append({"iteration": it, "gap": gap, "residual": res, "infeasibility": infeasibility,
                       "duality_gap": certified, "step": last_step, "apex": int(apex.sum())})
        if score <= 1.0:
            return mu, nu, it
        if score < best[0]:
            best = (score, it, mu.copy(), nu.copy())
        if infeasibility < closest[0]:
            closest = (infeasibility, (mu.copy(), z.copy(), w.copy(), nu.copy()))
        if infeasibility < 0.99 * least[0] or certified < 0.99 * least[1] or res < 0.99 * least[2]:  # progress
            least = (min(infeasibility, least[0]), min(certified, least[1]), min(res, least[2]), it)
        if it == max_iter or it - least[3] >= stall:
            break
        # far from feasibility the Newton steps are short (blocked by the slacks) and their Jacobians
        # need less accuracy: truncated at _FORGOTTEN_EARLY, a narrower band
        early = coarse_start and infeasibility > _EARLY_INFEASIBILITY
        Gm = data.G_early if early else data.G
        H = data.variance_jacobian(K, Acl, G, Sig, _FORGOTTEN_EARLY if early else None)
        band = max(Gm.band, H.band)  # G and H vanish beyond it
        om = np.where(fixed, 0.0, 1.0 / nu)
        lmu = outputs_of(lam_s * mu)  # Σ λ_j μ_j
        J = np.where(apex, -nu ** 2, 1.0)  # dν = J dθ, θ = ν or ω
        E1 = np.where(apex, -2.0, -2 * nu)  # the t-stationarity row (divided by ν where apex)
        E2 = np.where(apex, lmu, -2 * t)
        E3 = np.where(apex, om, 1.0)  # on d(Σ λ_j μ_j)
        HJ = H.scale_columns(J)
        q = mu / z

        # over an output's sides: Σ μ/z, Σ s λ μ/z, Σ λ² μ/z
        a_i = outputs_of(q)
        b_i = outputs_of(sg * lam_s * q)
        c_i = outputs_of(lam_s ** 2 * q)
        Dt = np.where(fixed, 0.0, 0.5 / np.where(fixed, 1.0, t))
        factors: dict = {}

        def factor(b_, Gm=Gm, H=H, J=J, band=band, a_i=a_i, b_i=b_i, Dt=Dt, E1=E1, E2=E2, E3=E3, c_i=c_i,
                   apex=apex, factors=factors):
            # unknowns (dŝ, dθ): dȳ = −G dŝ, dμ_j = q_j (s_j dȳ + λ_j dt + ρ_j), 2t dt = (HJ + diag b) dθ + a
            key = float(b_[apex].sum()) if apex.any() else 0.0
            if key not in factors:
                slot = len(factors)  # this iterate's systems reuse the band storage of the last one's
                factors[key] = _NewtonSystem(Gm, H, J, band, a_i, -b_i * Dt, -E3 * b_i, (E1 + E3 * c_i) * Dt,
                                             b_, E2, fixed, buffers[slot] if slot < len(buffers) else None)
                if factors[key].banded:  # a new storage where the band changed
                    buffers[slot:slot + 1] = [factors[key].buffer]
            return factors[key]

        def direction(r2, corr5, target, Gm=Gm, HJ=HJ, Dt=Dt, E1=E1, E3=E3, b_i=b_i, c_i=c_i, q=q, r1=r1, r3=r3,
                      apex=apex, mu=mu, z=z, w=w, nu=nu, om=om):
            r5 = np.where(apex, w - target * om, nu * w + corr5 - target)
            nu_safe = np.where(fixed, 1.0, nu)
            a_ = np.where(apex, -r5, -r5 / nu_safe)  # dw = a + b dθ
            b_ = np.where(apex, target, -w / nu_safe)
            a_[fixed], b_[fixed] = 0.0, 0.0  # dθ = dt = dw = 0 there
            newton = factor(b_)
            rho = r1 - r2 / mu
            e_i = outputs_of(sg * q * rho)
            f_i = outputs_of(lam_s * q * rho)
            rhs = np.concatenate([e_i + b_i * Dt * a_,
                                  -r3 - E3 * f_i - (E1 + E3 * c_i) * Dt * a_])
            rhs[p + np.flatnonzero(fixed)] = 0.0
            sol = newton.solve(rhs)
            if not np.all(np.isfinite(sol)):
                raise np.linalg.LinAlgError("non-finite Newton step")
            ds, dth = sol[:p], sol[p:]
            dt = Dt * (HJ @ dth + b_ * dth + a_)
            dy = -(Gm @ ds)
            dmu = q * (sg * dy[so] + lam_s * dt[so] + rho)
            dz = (-r2 - z * dmu) / mu
            dw = a_ + b_ * dth
            return dmu, dz, dth, dw

        def longest(dmu, dz, dth, dw, mu=mu, z=z, w=w, nu=nu, om=om, apex=apex):
            a = min(_step_to_boundary(mu, dmu), _step_to_boundary(z, dz), _step_to_boundary(w, dw),
                    _step_to_boundary(nu[~apex], dth[~apex]))
            return min(a, _step_to_boundary(om[apex], dth[apex]) if apex.any() else 1.0)

        def weights_at(a, dth, nu=nu, om=om, apex=apex):
            return np.where(apex, 1.0 / np.maximum(om + a * dth, 1e-300), nu + a * dth)


        try:
            dmu_a, dz_a, dth_a, dw_a = direction(mu * z, 0.0, 0.0)
            a = longest(dmu_a, dz_a, dth_a, dw_a)
            comp = np.where(apex, nu * (w + a * dw_a), (nu + a * dth_a) * (w + a * dw_a))
            gap_aff = ((mu + a * dmu_a) @ (z + a * dz_a) + comp.sum()) / (ps + p)
            sigma = min(1.0, gap_aff / gap) ** 3
            if last_step < 0.1:
                sigma = max(sigma, 0.5)
            tau = max(sigma * gap, min(gap, gap_floor)) if forced is None else sigma * gap
            corr5 = np.where(apex, 0.0, dth_a * dw_a)
            dmu, dz, dth, dw = direction(mu * z + dmu_a * dz_a - tau, corr5, tau)
        except np.linalg.LinAlgError as exc:
            raise _Failure("NumericalError", f"singular Newton system at iteration {it} ({exc})") from None
        a = min(1.0, 0.99 * longest(dmu, dz, dth, dw))
        if line_search:
            # backtrack on the residual norm of the centred system; where the corrected direction
            # does not descend (its second-order terms dominate), the plain Newton direction does
            def merit(r1, r3, c5, mu_, z_, tau=tau):
                return float(np.sqrt(r1 @ r1 + r3 @ r3 + np.sum((mu_ * z_ - tau) ** 2) + c5 @ c5))
            _, r1_0, r3_0, c5_0 = residuals(mu, z, w, nu, apex, tau)
            phi0 = merit(r1_0, r3_0, c5_0, mu, z)

            def descends(a, dmu, dz, dth, dw, mu=mu, z=z, w=w, apex=apex, tau=tau, phi0=phi0, gap0=gap0,
                         res0=res0):
                mu_, z_, w_, nu_ = mu + a * dmu, z + a * dz, w + a * dw, weights_at(a, dth)
                trial = residuals(mu_, z_, w_, nu_, apex, tau)
                if not merit(*trial[1:], mu_, z_) <= (1 - 1e-4 * a) * phi0:
                    return False
                # the neighbourhood of infeasible-start methods: the residuals fall with the gap
                res_ = max(float(np.abs(trial[1]).max()), float(np.abs(trial[2]).max()))
                gap_ = (mu_ @ z_ + nu_ @ w_) / (ps + p)
                return res_ * gap0 <= float(options["neighbourhood"]) * max(gap_, tol) * res0 or res_ < tol

            for plain in (False, True):
                if plain:
                    try:
                        dmu, dz, dth, dw = direction(mu * z - tau, 0.0, tau)
                    except np.linalg.LinAlgError as exc:
                        raise _Failure("NumericalError", f"singular Newton system at iteration {it} ({exc})") from None
                    a = min(1.0, 0.99 * longest(dmu, dz, dth, dw))
                for _ in range(int(options["backtracks"])):
                    if descends(a, dmu, dz, dth, dw):
                        break
                    a *= 0.5
                else:
                    continue
                break
        last_step = a
        mu, z, w = mu + a * dmu, z + a * dz, w + a * dw
        nu = weights_at(a, dth)
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
    last = (mu, nu)
    score, at, mu, nu = best
    if at >= 0 and score <= 10.0:  # stalled short of the target, within what the check and certificate accept
        return mu, nu, it
    pair = (mu, nu) if at >= 0 else last
    if it == max_iter:
        failure = _Failure("MaxIterations", f"no convergence in {max_iter} iterations (gap {gap:.3g})", pair)
    else:
        failure = _Failure("InsufficientProgress", f"no progress in the last {stall} iterations (best at "
                           f"iteration {at}: infeasibility and duality gap {score:.3g} times their tolerances)", pair)
    failure.closest = closest[1]
    # the apex rung's guess: the inputs whose weights ran away, above _APEX_GUESS of their curvature
    failure.apex = has_u & (data.step < data.N) & ~fixed & (pair[1] * dnorm2 ** 2 > _APEX_GUESS * dGd_free)
    raise failure


def solve_structured(problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                     x0_mean: np.ndarray | None = None, settings: Settings | None = None) -> RawSolution:
    """Solve the chance-constrained problem by the structured interior-point method.

    Returns a :class:`~stochtp.transcribe.base.RawSolution` in feedback form (``X``, ``U`` are
    ``None``) with status ``"Solved"``, its ``dual_bound`` set (:func:`dual_bound`); or, where the
    iteration does not converge, status ``"MaxIterations"``, ``"InsufficientProgress"``,
    ``"NumericalError"``, ``"TimeLimit"`` (after ``settings.structured["max_seconds"]``) or ``"TooLarge"``
    (more outputs than ``settings.structured["max_outputs"]``) and no feedback law.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.transcribe.structured import solve_structured
    >>> p = st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    >>> raw = solve_structured(p, 40)
    >>> raw.status, raw.X is None
    ('Solved', True)
    """
    t0 = time.perf_counter()
    with _blas_controller().limit(limits=1, user_api="blas"):
        try:
            return _solve_structured(problem, N, lifting, x0_mean=x0_mean, settings=settings)
        except np.linalg.LinAlgError:
            # a Riccati pass of the weights whose R + B'PB is singular (the weights of an infeasible
            # problem's outputs run away): the iteration's numerical failure, which auto moves on from
            return RawSolution(X=None, U=None, status="NumericalError", iterations=0,
                               solve_s=time.perf_counter() - t0, build_s=0.0)


@functools.cache
def _blas_controller():
    """The BLAS libraries' thread pools, which the structured solve runs on one thread: LAPACK's band
    factorisation blocks its updates into small products, which a second thread slows (n = 10,
    N = 400: 8.0 against 9.3 ms a factorisation on 2 cores; the whole solve 0.39 against 0.42 s)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _solve_structured(problem: StochasticLQ, N: int, lifting: Lifting | None, *, x0_mean, settings) -> RawSolution:
    options = resolve_settings(settings).structured
    t0 = time.perf_counter()
    lf = lifting if lifting is not None else lift(problem, N)
    outputs = sum(len(r.steps(N)) for r in problem.chance_rows)
    if outputs > int(options["max_outputs"]):
        return RawSolution(X=None, U=None, status="TooLarge", iterations=0, solve_s=0.0,
                           build_s=time.perf_counter() - t0)
    data = StructuredProblem(problem, N, lf, x0_mean=x0_mean)
    build = time.perf_counter() - t0
    record: list = []
    t1 = time.perf_counter()
    settings = resolve_settings(settings)
    # full Newton steps first (fast where they work); then, if asked, again with backtracking
    options = {**options, "deadline": t0 + float(options["max_seconds"])}
    # the first run with coarse Jacobians while far from feasible (_FORGOTTEN_EARLY); where it fails, the
    # same run with every Jacobian at _FORGOTTEN, and the ladder goes on from there
    ladder = [{**options, "coarse_start": True}, dict(options)]
    if options["retry_line_search"] and not options["line_search"]:
        ladder.append({**options, "line_search": True})
    restart = None
    for run_options in ladder:
        try:
            mu, nu, iterations = _ipm(data, run_options, record, restart)
            break
        except _Failure as exc:
            failure = exc
            if exc.status == "TimeLimit":
                return RawSolution(X=None, U=None, status=exc.status, iterations=len(record),
                                   solve_s=time.perf_counter() - t1, build_s=build)
            # the next rung starts where this one came closest (the run after the coarse one afresh)
            restart = None if run_options.get("coarse_start") else getattr(exc, "closest", None)
            polished = None if exc.best is None else _polished(data, *exc.best, settings)
            if polished is not None:
                law, bound, cost = polished
                if (cost - bound) / max(1.0, abs(cost)) <= float(options["gap_tol"]):
                    return RawSolution(X=None, U=None, status="Solved", iterations=len(record),
                                       solve_s=time.perf_counter() - t1, build_s=build, feedback=law,
                                       dual_bound=bound)
    else:
        failed = RawSolution(X=None, U=None, status=failure.status, iterations=len(record),
                             solve_s=time.perf_counter() - t1, build_s=build)
        try:
            solved = _apex_rung(data, options, record, getattr(failure, "apex", None))
            if solved is None:  # a fresh start whose weights do not depend on the units of the outputs
                mu, nu, _ = _ipm(data, options, record, free_curvature=True)
                solved = (mu, nu)
        except _Failure as exc:
            if exc.status == "TimeLimit":
                failed.status = exc.status
            solved = None
        if solved is None:
            failed.iterations = len(record)
            return failed
        mu, nu = solved
        iterations = len(record)
    shat = np.bincount(data.side_out, weights=data.side_sign * mu, minlength=data.p)
    x_mean, u_mean = data.mean_trajectory(shat)
    _, K, *_ = data.fluctuations(nu)
    law = FeedbackLaw(K=K, x_mean=x_mean, u_mean=u_mean)
    bound = dual_bound(data, mu, nu)
    return RawSolution(X=None, U=None, status="Solved", iterations=iterations, solve_s=time.perf_counter() - t1,
                       build_s=build, feedback=law, dual_bound=bound)


def _apex_rung(data: StructuredProblem, options: dict, record: list, forced: np.ndarray | None):
    """The inputs ``forced`` (whose weights ran away) held at the apex of their cones and the rest
    solved again, releasing every held output whose dual pair shows a nonzero optimal spread; the
    certificate decides whether the guess was right.  ``(mu, nu)``, or ``None`` where it fails;
    raises the :class:`_Failure` of a time limit."""
    if forced is None or not forced.any():
        return None
    for _ in range(_APEX_ROUNDS):
        try:
            mu, nu, _ = _ipm(data, {**options, "line_search": True}, record, None, forced)
        except _Failure as exc:
            if exc.status == "TimeLimit":
                raise
            return None
        # an output at the apex needs a dual pair with ‖ξ‖ = 2ν·std ≤ λΣμ; where that fails its
        # optimal spread is not zero: release it and solve again
        v = data.fluctuations(nu)[0]
        need = 2.0 * nu * np.sqrt(np.maximum(v, 0.0))
        have = np.bincount(data.side_out, weights=data.side_lam * mu, minlength=data.p)
        release = forced & (need > (1.0 + 1e-6) * have)
        if not release.any():
            return mu, nu
        forced = forced & ~release
    return None


def _polished(data: StructuredProblem, mu: np.ndarray, nu: np.ndarray, settings: Settings):
    """The policy of the weights ``nu`` with the mean of its QP (:meth:`StructuredProblem.polish_mean`):
    ``(law, dual bound, cost)``, or ``None``."""
    v, K, *_, value = data.fluctuations(nu)
    out = data.polish_mean(np.sqrt(np.maximum(v, 0.0)), settings)
    if out is None:
        return None
    x, u, mu_qp = out
    law = FeedbackLaw(K=K, x_mean=x, u_mean=u)
    # the weights that the QP's multipliers ask for (t-stationarity λ Σμ = 2νσ), for the dual pair
    sigma = np.sqrt(np.maximum(v, 0.0))
    need = np.bincount(data.side_out, weights=data.side_lam * mu_qp, minlength=data.p)
    nu_dual = np.where(sigma > 0, need / (2 * np.maximum(sigma, 1e-300)), nu)
    bound = max(dual_bound(data, mu_qp, nu_dual), dual_bound(data, mu_qp, nu))
    return law, bound, data.mean_cost(x, u) + value - float(nu @ v)
