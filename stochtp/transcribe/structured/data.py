"""The data of the structured method: one chance-constrained problem and horizon in the variables it
works on, the closed forms of its Newton steps and its certificate.

The structural fact of :mod:`~stochtp.transcribe.moment`: at the optimum of the convex PCE SOCP every
fluctuation basis function obeys one time-varying LQ problem, the fluctuation weights plus
``ν_i (c_i, d_i)(c_i, d_i)'`` at the step ``k_i`` of each constrained output ``y_i = c_i'x + d_i'u``.
For fixed weights ``ν`` one backward Riccati pass gives the gains ``K(ν)`` shared by all basis
functions, one forward Lyapunov pass the covariances ``Σ(k)`` and so the output variances
``v_i(ν) = ĉ_i'Σ(k_i)ĉ_i`` (``ĉ = c − K'd``) (:meth:`StructuredProblem.fluctuations`).  The mean is a
deterministic LQ problem; the multipliers ``μ`` of the tightened constraints ``±ȳ_i + λ_i t_i ≤ ±b``
enter it as linear terms, so its outputs are ``ȳ = ȳ₀ − G ŝ`` with ``ŝ_i = μ_upper − μ_lower`` and
``G`` the mean's output Green's matrix (:attr:`StructuredProblem.G`, computed once).

The Jacobian ``H = ∂v/∂ν`` has the closed form of :func:`variance_jacobian`.  Both ``G`` and ``H`` are
truncated where the closed loop has forgotten an output (:func:`memory_steps`;
:attr:`~stochtp.transcribe.structured.StructuredTuning.forgotten`, ``H``'s columns at its square root,
its terms being products of two propagations), so that they are band matrices
(:class:`~stochtp.transcribe.structured.linalg.BandMatrix`).  Only the Newton steps use them; the
residuals, the convergence test and the certificate are exact.  The passes over the steps (Riccati,
covariances, Green's matrices) are compiled (:mod:`~stochtp._kernels`).

Every answer carries a certificate of optimality from weak duality of the SOCP (:func:`dual_bound`):
the mean's exact dual value at the multipliers and the fluctuations' exact value at the weights give a
lower bound on the optimum, so ``cost − bound`` bounds the distance to the exact optimum.
"""

from __future__ import annotations

import numpy as np

from ..._kernels import green_pass
from ...errors import ProblemError
from ...lifting import Lifting, lift
from ...lq import closed_loop_covariances, stage_costs, weighted_riccati
from ...problem import StochasticLQ
from ...settings import Settings
from ..feedback import affine_riccati, affine_value, fresh_covariances, mean_pass, stabilising_gains
from .linalg import BandMatrix
from .options import StructuredTuning

__all__ = ["StructuredProblem", "memory_steps", "variance_jacobian", "dual_bound", "primal_dual"]


def memory_steps(problem: StochasticLQ, options: StructuredTuning | None = None) -> float:
    """Count the steps after which the unconstrained stationary closed loop forgets the outputs.

    The closed loop is ``A − B K∞`` (the DARE gain of the fluctuation weights); it has forgotten the
    constrained outputs to ``options.forgotten``, as :meth:`StructuredProblem._green` measures it,
    at the first ``j`` at which every output's
    ``‖β(j)‖ + ‖α(j)‖`` (``β(j) = A_cl'ʲ ĉ``, ``α(j) = B'β(j − 1)``, ``ĉ = c − K∞'d``) is below
    ``forgotten`` of ``‖ĉ‖ + ‖d‖``; ``inf`` where no stabilising gain exists.  About
    ``log(1e-3) / log ρ`` with ``ρ`` the loop's spectral radius, plus its transient.

    It predicts the band of the mean's Green's matrix :attr:`StructuredProblem.G`, and so of the
    Newton systems (the chance constraints' weights only shorten it; the variance Jacobian's
    band, truncated at ``√forgotten``, is about half of it).

    Parameters
    ----------
    problem : StochasticLQ
        The problem (its chance constraints' outputs; without any, the asymptotic count).
    options : StructuredTuning, optional
        Whose ``forgotten`` is the truncation (default: the options of ``Settings()``).

    Returns
    -------
    float
        The number of steps, ``inf`` where no stabilising gain exists.

    Examples
    --------
    >>> import stochtp as st
    >>> memory_steps(st.examples.scalar_noise())  # x+ = 2x + u under u = -1.5x: 3·2⁻ʲ ≤ 1e-3
    12.0
    """
    forgotten = (options or StructuredTuning.from_settings()).forgotten
    K = stabilising_gains(problem)[0]  # zero where none exists: the open loop's ρ, ≥ 1 then
    Acl = problem.A - problem.B @ K
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    if not rho < 1.0:
        return np.inf
    asymptotic = float(np.log(forgotten) / np.log(rho)) if rho > 0.0 else 1.0
    rows = problem.chance_rows
    if not rows:
        return asymptotic
    c = np.array([r.c for r in rows], dtype=float).T  # (n, rows)
    d = np.array([r.d for r in rows], dtype=float).T  # (m, rows)
    beta = c - K.T @ d
    top = np.maximum(np.linalg.norm(beta, axis=0) + np.linalg.norm(d, axis=0), 1e-300)
    for j in range(1, 4 * int(np.ceil(asymptotic)) + 10):
        alpha, beta = problem.B.T @ beta, Acl.T @ beta
        if np.all(np.linalg.norm(beta, axis=0) + np.linalg.norm(alpha, axis=0) <= forgotten * top):
            return float(j)
    return asymptotic


class StructuredProblem:
    """The data of one chance-constrained problem and horizon in the form the method works on.

    Parameters
    ----------
    problem : StochasticLQ
        With chance constraints.
    N : int
        The horizon.
    lifting : Lifting, optional
        The joint basis (default: ``lift(problem, N)``).
    x0_mean : (n,) array, optional
        Replaces the mean of ``X(0)``.
    options : StructuredTuning, optional
        The truncation of the Green's matrices (default: those of ``Settings()``).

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
        ``G`` truncated at ``options.forgotten_early`` (the first run's Newton steps far from feasibility).
    y0 : (p,) array
        The mean outputs of the unconstrained mean.
    """

    def __init__(self, problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                 x0_mean: np.ndarray | None = None, options: StructuredTuning | None = None):
        if not problem.chance_rows:
            raise ProblemError("method: 'structured' solves chance-constrained problems; this one has none "
                               "(use method='riccati')")
        self.problem, self.N = problem, N
        self.options = options if options is not None else StructuredTuning.from_settings()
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
        self.G_early = self._green(K, Acl, G, None, self.options.forgotten_early).scaled(0.5)
        self.y0 = self.mean_outputs(*self.mean_trajectory(np.zeros(self.p)))

    # -- the mean -----------------------------------------------------------------------------
    def _linear_terms(self, shat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-step linear cost terms ``(q_x (N+1, n), r_u (N, m))`` of ``Σ_i ŝ_i y_i``."""
        full = np.zeros((self.N + 1) * self.R)
        full[self.index] = shat
        full = full.reshape(self.N + 1, self.R)
        return full @ self.c, full[:self.N] @ self.d

    def mean_trajectory(self, shat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compute the mean ``x (N+1, n)``, ``u (N, m)`` minimising the mean cost plus ``Σ ŝ_i ȳ_i``.

        Parameters
        ----------
        shat : ndarray
            The linear cost terms ``ŝ`` of the constrained outputs, shape ``(p,)``.

        Returns
        -------
        x : ndarray
            The mean states, shape ``(N+1, n)``.
        u : ndarray
            The mean inputs, shape ``(N, m)``.
        """
        return affine_riccati(self.problem, self.dist, self.x0, self.N, linear=self._linear_terms(shat))

    def mean_dual_value(self, shat: np.ndarray) -> float:
        """Compute the ``min`` over the mean of its cost plus ``Σ ŝ_i ȳ_i`` (the value function at ``x̄(0)``).

        Parameters
        ----------
        shat : ndarray
            The linear cost terms ``ŝ`` of the constrained outputs, shape ``(p,)``.

        Returns
        -------
        float
            The minimum.
        """
        return affine_value(self.problem, self.dist, self.x0, self.N, linear=self._linear_terms(shat))

    def outputs(self, shat: np.ndarray) -> np.ndarray:
        """Compute the mean's constrained outputs ``ȳ(ŝ)`` from its trajectory (one affine Riccati pass).

        Exact, where ``ȳ₀ − G ŝ`` carries the truncation of ``G`` (entries below
        ``options.forgotten`` of their column dropped).  The Newton steps use ``G``; every
        residual, and so the convergence test, uses this.

        Parameters
        ----------
        shat : ndarray
            The linear cost terms ``ŝ`` of the constrained outputs, shape ``(p,)``.

        Returns
        -------
        ndarray
            The outputs ``ȳ``, shape ``(p,)``.
        """
        return self.mean_outputs(*self.mean_trajectory(shat))

    def mean_outputs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Compute the constrained outputs of a mean trajectory.

        Parameters
        ----------
        x : ndarray
            The mean states, shape ``(N+1, n)``.
        u : ndarray
            The mean inputs, shape ``(N, m)``.

        Returns
        -------
        ndarray
            The outputs ``c'x(k) + d'u(k)``, shape ``(p,)``, in the order of the outputs.
        """
        y = x @ self.c.T
        y[:self.N] += u @ self.d.T
        return y.ravel()[self.index]

    def mean_cost(self, x: np.ndarray, u: np.ndarray) -> float:
        """Compute the mean's part of the cost of a trajectory.

        Parameters
        ----------
        x : ndarray
            The mean states, shape ``(N+1, n)``.
        u : ndarray
            The mean inputs, shape ``(N, m)``.

        Returns
        -------
        float
            The sum of the stage costs and the terminal cost of the mean.
        """
        return float(stage_costs(self.problem, x[:, :, None], u[:, :, None]).sum())

    def polish_mean(self, sigma: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Solve the mean's convex QP with the stds fixed, by Clarabel.

        ``min`` mean cost subject to ``±ȳ_i + λ_i σ_i ≤ ±b`` (the bounds moved inside by
        ``options.polish_margin`` of each row's size, more than Clarabel's tolerance).

        Parameters
        ----------
        sigma : ndarray
            The stds of the constrained outputs, shape ``(p,)``.
        settings : Settings
            Whose ``clarabel`` options the QP is solved with.

        Returns
        -------
        tuple of ndarray or None
            ``(x, u, μ)``: the mean states ``(N+1, n)``, inputs ``(N, m)`` and the sides'
            multipliers, or ``None`` if Clarabel does not solve it.
        """
        import scipy.sparse as sp

        from ...lq import clarabel_settings, solve_clarabel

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
        bin_ = self.side_sign * self.side_bound - self.side_lam * sigma[self.side_out] - self.options.polish_margin * scale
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
        """Run one Riccati pass with the weights ``ν`` and one covariance pass.

        The last result is kept: the residuals, the certificate and the next Newton step of one
        iterate share its passes.

        Parameters
        ----------
        nu : ndarray
            The fluctuation weights of the constrained outputs, shape ``(p,)``.

        Returns
        -------
        tuple
            ``(v, K, A_cl, G, Σ, value)``: the output variances, the gains, the closed loops, the
            matrices ``R + B'PB`` of each step, the covariances and the optimal weighted cost
            ``Σ_k tr(P(k) W(k))`` (the fluctuations' cost plus ``Σ ν_i v_i``).
        """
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

        A column is forgotten where its ``‖β‖ + ‖α‖`` falls below ``forgotten`` (default ``options.forgotten``) of its start.  The
        terms of the variance Jacobian (``Sig`` given) are products of two such factors per output,
        ``(α_i'G⁻¹α_j)(β_i'Σβ_j)``, so there a column is forgotten at ``√forgotten``: its terms are
        then below ``forgotten`` of its first, as those of the mean's ``G`` are at ``forgotten``."""
        N, R, p, n = self.N, self.R, self.p, self.n
        forgotten = self.options.forgotten if forgotten is None else forgotten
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
        """Compute ``H = ∂v/∂ν`` (symmetric, negative semidefinite) in band storage.

        ``H_ij = −2 Σ_l (α_i'G_l⁻¹α_j)(β_i'Σ_l β_j)``, zero beyond ``H.band`` from its diagonal; its
        columns dropped at ``√forgotten``, by default ``√options.forgotten``: :meth:`_green`.

        Parameters
        ----------
        K : ndarray
            The gains of the fluctuations' Riccati pass, shape ``(N, m, n)``.
        Acl : ndarray
            The closed loops ``A − B K(k)``, shape ``(N, n, n)``.
        G : ndarray
            The matrices ``R + B'PB`` of each step, shape ``(N, m, m)``.
        Sig : ndarray
            The state covariances of the closed loop, shape ``(N+1, n, n)``.
        forgotten : float, optional
            The truncation, before its square root (default ``options.forgotten``).

        Returns
        -------
        BandMatrix
            ``H``, shape ``(p, p)``.
        """
        return self._green(K, Acl, G, Sig, forgotten).scaled(-2.0)


def variance_jacobian(data: StructuredProblem, nu: np.ndarray) -> np.ndarray:
    """Compute ``∂v/∂ν`` at the weights ``nu`` as a dense array.

    The closed form of :meth:`StructuredProblem.variance_jacobian`.

    Parameters
    ----------
    data : StructuredProblem
        The problem in the method's variables.
    nu : ndarray
        The fluctuation weights of the constrained outputs, shape ``(p,)``.

    Returns
    -------
    ndarray
        The Jacobian of the output variances, shape ``(p, p)``.
    """
    _, K, Acl, G, Sig, _ = data.fluctuations(nu)
    return data.variance_jacobian(K, Acl, G, Sig).toarray()


def primal_dual(data: StructuredProblem, mu: np.ndarray, nu: np.ndarray) -> tuple[float, float]:
    """Compute the cost of the policy of ``(mu, nu)`` and the dual bound of the same pair.

    The policy is the mean of the multipliers ``mu`` and the gains of the weights ``nu``.

    Parameters
    ----------
    data : StructuredProblem
        The problem in the method's variables.
    mu : ndarray
        The multipliers of the sides of the chance constraints, one per side of each output.
    nu : ndarray
        The fluctuation weights of the constrained outputs, shape ``(p,)``.

    Returns
    -------
    cost : float
        The cost of the policy.
    bound : float
        The dual bound :func:`dual_bound` of ``(mu, nu)``.
    """
    shat = np.bincount(data.side_out, weights=data.side_sign * mu, minlength=data.p)
    v, *_, value = data.fluctuations(nu)
    mean_cost = data.mean_cost(*data.mean_trajectory(shat))
    return mean_cost + value - float(nu @ v), dual_bound(data, mu, nu)


def dual_bound(data: StructuredProblem, mu: np.ndarray, nu: np.ndarray) -> float:
    """Compute a lower bound on the optimal cost from weak duality of the SOCP.

    At side multipliers ``mu`` and fluctuation weights ``nu``.

    With the cone of output ``i`` written ``‖y_i‖ ≤ t_i`` and its dual pair ``(η_i, ξ_i)``,
    ``‖ξ_i‖ ≤ η_i``, take ``ξ_i = 2 ν_i y_i`` (``y_i`` the fluctuation outputs under the gains of
    ``ν``) and ``η_i = Σ_{sides} λ_j μ_j``; where ``2ν_i√v_i`` exceeds ``η_i`` the multipliers of that
    output are raised until the pair is feasible.  The fluctuations under the gains of ``ν`` are then
    the exact minimisers of the Lagrangian's fluctuation part, whose value is the weighted Riccati
    cost ``Σ tr(P W)`` plus ``Σ ν_i v_i``; the mean's part is its LQ value with the linear terms of
    ``μ``.  Their sum minus ``Σ μ_j b_j`` is the dual function: at most the optimal cost.

    Parameters
    ----------
    data : StructuredProblem
        The problem in the method's variables.
    mu : ndarray
        The multipliers of the sides of the chance constraints, one per side of each output.
    nu : ndarray
        The fluctuation weights of the constrained outputs, shape ``(p,)``.

    Returns
    -------
    float
        The value of the dual function, at most the optimal cost.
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

