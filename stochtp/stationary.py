"""The optimal stationary pair of a stochastic LQ problem.

The stationary problem minimises the stage cost over stationary joint distributions of
``(X, U)``: ``X⁺ = A X + B U + E W`` with ``W`` independent of ``(X, U)`` and ``X⁺``
distributed like ``X``, subject to the problem's (tightened) chance constraints and
variance penalties.  For linear dynamics the cost and the constraints see only the mean
``(x̄, ū)`` and the covariance of ``(X, U)``, and extra input randomness never helps, so
the optimum is a constant linear feedback on the fluctuations, ``U - ū = -K (X - x̄)``:

.. math::

    \\bar X = \\bar x + \\sum_{i \\ge 0} (A - BK)^i E \\,(W(-1-i) - \\mathbb E W),
    \\qquad \\Sigma = (A-BK) \\Sigma (A-BK)' + E \\,\\mathrm{Cov}(W) E'.

* Without active chance constraints the mean and the fluctuations separate: the mean is
  the deterministic steady-state problem (an equality-constrained QP, solved through its
  KKT system) and ``K`` is the LQR gain of the fluctuation weights ``(Q̃, R̃, S̃)`` (DARE),
  ``Σ`` its closed-loop Lyapunov solution.
* When that pair violates a tightened chance constraint, a small NLP over
  ``(x̄, ū, K, Σ)`` is solved by IPOPT (through CasADi), initialised from it, with the
  constraints in the smooth SOC-equivalent form ``mean ≤ b``, ``λ²·V ≤ (b - mean)²``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd
import scipy.linalg as sla
from numpy.typing import ArrayLike

from .density import ScalarChaos
from .distributions import VectorChaos
from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError, classify_status
from .problem import ChanceRow, StochasticLQ
from .transcribe.pce import iteration_count

__all__ = ["Stationary", "ActiveConstraint", "stationary"]

_IPOPT_SILENT = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}
#: Relative tolerance for calling a tightened constraint active (margin ≤ tol·scale).
ACTIVE_TOL = 1e-6


@dataclass(frozen=True)
class ActiveConstraint:
    """One side of a chance constraint that binds at the stationary optimum."""

    index: int  #: position in ``problem.chance``
    side: str  #: ``"lower"`` or ``"upper"``
    label: str  #: e.g. ``"P[-1.6 ≤ x ≤ 1.6] ≥ 0.8"``

    def __str__(self) -> str:
        return f"{self.label} ({self.side})"


class Stationary:
    """The optimal stationary pair of a problem (see :func:`stationary`).

    Attributes
    ----------
    problem : StochasticLQ
    state_mean, input_mean : ndarray
        ``x̄`` (n,) and ``ū`` (m,).
    gain : ndarray
        ``K`` (m, n): ``U - ū = -K (X - x̄)``.
    state_covariance : ndarray
        ``Σ`` (n, n).
    stage_cost : float
        The optimal stationary stage cost (expected cost plus variance penalties).
    active : list of ActiveConstraint
        The chance-constraint sides that bind (empty when none does).
    method : str
        ``"riccati"`` (steady-state QP + DARE/Lyapunov) or ``"nlp"`` (IPOPT).
    stats : dict
        ``status``, ``iterations`` (NLP only) and the a-posteriori residuals.
    """

    def __init__(self, problem: StochasticLQ, xbar, ubar, K, Sigma, *, method: str, stats: dict,
                 tol: float = ACTIVE_TOL):
        self.problem = problem
        self.state_mean = np.asarray(xbar, dtype=float).reshape(problem.n)
        self.input_mean = np.asarray(ubar, dtype=float).reshape(problem.m)
        self.gain = np.asarray(K, dtype=float).reshape(problem.m, problem.n)
        S = np.asarray(Sigma, dtype=float).reshape(problem.n, problem.n)
        self.state_covariance = 0.5 * (S + S.T)
        self.method = method
        self.stats = dict(stats)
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
        """Tidy frame ``variable, mean, variance`` (states then inputs)."""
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
        """Per chance constraint and side: ``constraint, side, label, mean, std, tightening,
        bound, margin, active`` (``margin`` = distance of ``mean ± λ·std`` inside the bound)."""
        rows = []
        for row in self.problem.chance_rows:
            mean, std = self._output_moments(row.c, row.d)
            for side, bound in row.sides:
                margin = _margin(side, bound, mean, std, row.tightening)
                rows.append({"constraint": row.index, "side": side, "label": row.label, "mean": mean,
                             "std": std, "tightening": row.tightening, "bound": bound, "margin": margin,
                             "active": bool(margin <= self._tol * _row_scale(row))})
        cols = ["constraint", "side", "label", "mean", "std", "tightening", "bound", "margin", "active"]
        return pd.DataFrame(rows, columns=cols)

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
    @cached_property
    def truncation(self) -> int:
        """Number of past noise steps kept: the remainder ``Acl^T Σ Acl'^T`` of the series
        is below 1e-12 of the variance (trace)."""
        return truncation_length(self.closed_loop, self.state_covariance)

    def _output_row(self, variable) -> tuple[np.ndarray, np.ndarray, str]:
        """``(c, d, name)`` of a state or input given by name."""
        c, d = self.problem.output(variable)
        return c, d, variable

    def chaos(self, variable: str) -> ScalarChaos:
        """The (truncated) stationary chaos of one state or input, a :class:`ScalarChaos`.

        ``c'X̄ + d'Ū = c'x̄ + d'ū + Σ_i (c - K'd)' Acl^i E (W(-1-i) - E W)``.
        """
        c, d, _ = self._output_row(variable)
        return self._output_chaos(c, d)

    def _output_chaos(self, c, d) -> ScalarChaos:
        noise: VectorChaos = self.problem.noise(0)
        row = c - self.gain.T @ d  # X̄ - x̄ enters c'X + d'U through c - K'd
        families, coefs = [], []
        powers = _closed_loop_rows(row, self.closed_loop, self.truncation) @ self.problem.E  # (T, n_w)
        for i in range(self.truncation):
            for g in noise.germs:
                a = powers[i] @ g.coefficients
                if np.any(a != 0):
                    families.append(g.family)
                    coefs.append(a)
        mean = float(c @ self.state_mean + d @ self.input_mean)
        return ScalarChaos(mean, tuple(families), tuple(coefs))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> pd.DataFrame:
        """``n`` draws of the stationary pair from its PCE: frame ``sample, variable, value``.

        Each draw uses ``truncation`` past noise steps, sampled through their germs (so
        non-Gaussian noise keeps its law).
        """
        X, U = self.sample_arrays(n, seed)
        P = self.problem
        V = np.hstack([X, U])
        return pd.DataFrame({"sample": np.repeat(np.arange(n), P.n + P.m),
                             "variable": np.tile(np.asarray(P.variables, dtype=object), n),
                             "value": V.ravel()})

    def sample_arrays(self, n: int, seed: int | np.random.Generator | None = None):
        """Draws as arrays: states ``(n, n_x)`` and inputs ``(n, n_u)``."""
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ProblemError(f"n: expected a positive number of samples, got {n!r}")
        rng = np.random.default_rng(seed)
        P, T = self.problem, self.truncation
        noise = P.noise(0)
        # fluctuations of W(-1-i), i = 0..T-1: (n, T, n_w)
        dw = np.zeros((n, T, P.nw))
        for g in noise.germs:
            z = g.family.sample((n, T), rng)
            dw += g.family.evaluate(g.degree, z)[..., 1:] @ g.coefficients.T
        powers = np.stack(_closed_loop_powers(self.closed_loop, T))  # (T, n, n)
        dx = np.einsum("tij,jw,stw->si", powers, P.E, dw)
        X = self.state_mean + dx
        U = self.input_mean - dx @ self.gain.T
        return X, U

    def pdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Density of one stationary state or input at ``x`` (exact for degree-1 noise; see
        :mod:`stochtp.density`)."""
        return self.chaos(variable).pdf(x)

    def cdf(self, variable: str, x: ArrayLike) -> np.ndarray:
        """Distribution function of one stationary state or input at ``x``."""
        return self.chaos(variable).cdf(x)

    def probability(self, variable: str, lower: float | None = None, upper: float | None = None) -> float:
        """``P[lower ≤ variable ≤ upper]`` under the stationary distribution."""
        return self.chaos(variable).probability(lower, upper)

    def __repr__(self) -> str:
        act = ", ".join(map(str, self.active)) or "none"
        return (f"Stationary(method={self.method!r}, stage_cost={self.stage_cost:.6g}, "
                f"mean={np.round(self.mean, 6).tolist()}, active=[{act}])")


# --- helpers -----------------------------------------------------------------------------------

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


def _margin(side: str, bound: float, mean: float, std: float, lam: float) -> float:
    return (mean - lam * std - bound) if side == "lower" else (bound - mean - lam * std)


def _row_scale(row: ChanceRow) -> float:
    return max(1.0, *(abs(b) for _, b in row.sides))


def _unit_circle_modes(A: np.ndarray, M: np.ndarray, *, controllability: bool, tol: float = 1e-9):
    """Eigenvalues ``λ`` of ``A`` that the PBH test finds uncontrollable through ``M``
    (``rank [A - λI, M] < n``, for ``|λ| ≥ 1``: not stabilisable) or unobservable through ``M``
    (``rank [A - λI; M] < n``, for ``|λ| = 1``: the DARE has no stabilising solution)."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        mod = abs(lam)
        if controllability and mod < 1 - tol:
            continue
        if not controllability and abs(mod - 1) > tol:
            continue
        Al = A - lam * np.eye(n)
        pencil = np.hstack([Al, M]) if controllability else np.vstack([Al, M])
        sv = np.linalg.svd(pencil, compute_uv=False)
        if np.sum(sv > 1e-9 * max(1.0, sv[0])) < n:
            bad.append(complex(lam))
    return bad


def _fmt(lams) -> str:
    return ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z:.6g}" for z in lams)


def check_stationary_data(P: StochasticLQ) -> None:
    """Raise for problems without an optimal stationary pair that the data decide."""
    if not P.iid:
        raise ProblemError("problem: the stationary pair needs i.i.d. noise; this problem's w is a "
                           "callable k -> list (non-i.i.d.), which has no stationary distribution in general")
    bad = _unit_circle_modes(P.A, P.B, controllability=True)
    if bad:
        raise ProblemError(f"(A, B) is not stabilisable: the mode(s) λ = {_fmt(bad)} with |λ| ≥ 1 are "
                           "uncontrollable, so no feedback makes the stationary distribution exist")
    # detectability of the fluctuation cost with the cross term removed (the DARE's own pair)
    Qt, Rt, St = P.fluctuation_weights
    Rinv_St = np.linalg.solve(Rt, St.T)
    Ah = P.A - P.B @ Rinv_St
    Qh = Qt - St @ Rinv_St
    ev, V = np.linalg.eigh(0.5 * (Qh + Qh.T))
    seen = ev > 1e-12 * max(1.0, float(ev.max()))
    C = (V[:, seen] * np.sqrt(ev[seen])).T if seen.any() else np.zeros((1, P.n))  # Qh = C'C
    bad = _unit_circle_modes(Ah, C, controllability=False)
    if bad:
        raise ProblemError(f"(A - B R̃⁻¹S̃', Q̃ - S̃R̃⁻¹S̃') is not detectable: the mode(s) λ = {_fmt(bad)} on the "
                           "unit circle are unobserved by the fluctuation cost, so the infimum over "
                           "stabilising gains is approached only as the closed loop loses stability and "
                           "no optimal stationary gain exists")
    # noise entering at every step bounds every state output's variance from below
    Wcov = P.E @ P.noise(0).covariance @ P.E.T
    for row in P.chance_rows:
        if row.involves_input or not row.two_sided:
            continue
        std_min = float(np.sqrt(max(row.c @ Wcov @ row.c, 0.0)))
        if 2 * row.tightening * std_min > (row.upper - row.lower) * (1 + 1e-9):
            raise InfeasibleError(
                f"stationary problem infeasible: chance constraint {row.index} ({row.label}) needs "
                f"λ·std ≤ {(row.upper - row.lower) / 2:.6g}, but the noise of one step alone gives "
                f"std {std_min:.6g} (λ = {row.tightening:.6g})", status="infeasible_noise")


def steady_state_qp(P: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic steady-state problem ``min x'Qx + u'Ru + 2x'Su + q'x + r'u`` s.t.
    ``x = A x + B u + E w̄``, solved through its KKT system.

    Raises
    ------
    InfeasibleError
        No steady state exists for the mean noise.
    UnboundedError
        The cost is unbounded below on the steady states.
    """
    n, m = P.n, P.m
    H = 2 * np.block([[P.Q, P.S], [P.S.T, P.R]])
    g = np.concatenate([P.q, P.r])
    G = np.hstack([np.eye(n) - P.A, -P.B])
    h = P.E @ P.noise(0).mean
    KKT = np.block([[H, G.T], [G, np.zeros((n, n))]])
    rhs = np.concatenate([-g, h])
    sol, *_ = np.linalg.lstsq(KKT, rhs, rcond=None)
    scale = 1.0 + float(np.abs(rhs).max())
    z = sol[:n + m]
    if np.abs(G @ z - h).max() > 1e-9 * scale:
        raise InfeasibleError(f"stationary problem infeasible: no steady state x̄ = A x̄ + B ū + E w̄ exists "
                              f"for the mean noise E w̄ = {h.tolist()}", status="infeasible_steady_state")
    if np.abs(KKT @ sol - rhs).max() > 1e-9 * scale * (1 + np.abs(sol).max()):
        Z = sla.null_space(G)
        raise UnboundedError("stationary problem unbounded: the steady-state cost decreases without bound "
                             f"along the steady states (x̄, ū) in the direction {np.round(Z[:, 0], 6).tolist()} "
                             "(a linear cost on a direction that the quadratic cost does not see)",
                             status="unbounded_steady_state")
    return z[:n], z[n:]


def riccati_pair(P: StochasticLQ) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain of the fluctuation weights (DARE with cross term) and its Lyapunov covariance."""
    Qt, Rt, St = P.fluctuation_weights
    try:
        X = sla.solve_discrete_are(P.A, P.B, Qt, Rt, s=St)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SolveError(f"the stationary Riccati equation has no stabilising solution: {exc}",
                         status="dare_failed") from None
    K = np.linalg.solve(Rt + P.B.T @ X @ P.B, P.B.T @ X @ P.A + St.T)
    Acl = P.A - P.B @ K
    Wc = P.E @ P.noise(0).covariance @ P.E.T
    Sigma = sla.solve_discrete_lyapunov(Acl, Wc)
    return K, 0.5 * (Sigma + Sigma.T)


def _sym_from_vec(v, n):
    import casadi as ca  # noqa: PLC0415

    M = ca.SX.zeros(n, n)
    idx = 0
    for i in range(n):
        for j in range(i, n):
            M[i, j] = v[idx]
            M[j, i] = v[idx]
            idx += 1
    return M


def _upper(M, n):
    import casadi as ca  # noqa: PLC0415

    return ca.vertcat(*[M[i, j] for i in range(n) for j in range(i, n)])


def _solve_nlp(P: StochasticLQ, x0, u0, K0, S0, solver_options: dict | None):
    """The stationary NLP over ``(x̄, ū, K, Σ)`` with the tightened chance constraints."""
    import casadi as ca  # noqa: PLC0415

    n, m = P.n, P.m
    ns = n * (n + 1) // 2
    z = ca.SX.sym("z", n + m + m * n + ns)
    xb, ub = z[:n], z[n:n + m]
    K = ca.reshape(z[n + m:n + m + m * n], m, n)
    Sig = _sym_from_vec(z[n + m + m * n:], n)
    A, B, E = (ca.DM(M) for M in (P.A, P.B, P.E))
    Acl = A - B @ K
    Wc = ca.DM(P.E @ P.noise(0).covariance @ P.E.T)
    wbar = ca.DM(P.noise(0).mean)
    Qt, Rt, St = P.fluctuation_weights
    SK = Sig @ K.T
    cov = ca.vertcat(ca.horzcat(Sig, -SK), ca.horzcat(-SK.T, K @ SK))
    Wt = ca.DM(np.block([[Qt, St], [St.T, Rt]]))
    f = (ca.bilin(ca.DM(P.Q), xb, xb) + ca.bilin(ca.DM(P.R), ub, ub) + 2 * ca.dot(xb, ca.DM(P.S) @ ub)
         + ca.dot(ca.DM(P.q), xb) + ca.dot(ca.DM(P.r), ub) + ca.sum1(ca.sum2(Wt * cov)))
    g = [xb - A @ xb - B @ ub - E @ wbar, _upper(Sig - Acl @ Sig @ Acl.T - Wc, n)]
    lbg, ubg = [0.0] * (n + ns), [0.0] * (n + ns)
    mean_cd = ca.vertcat(xb, ub)
    for row in P.chance_rows:
        cd = ca.DM(np.concatenate([row.c, row.d]))
        y = ca.dot(cd, mean_cd)
        var = ca.bilin(cov, cd, cd)
        lam2 = row.tightening ** 2
        for side, b in row.sides:
            gap = (b - y) if side == "upper" else (y - b)
            g += [gap, gap ** 2 - lam2 * var]
            lbg += [0.0, 0.0]
            ubg += [np.inf, np.inf]
    lbx = -np.inf * np.ones(z.shape[0])
    diag_ix = [n + m + m * n + i * n - i * (i - 1) // 2 for i in range(n)]
    lbx[diag_ix] = 0.0
    opts = dict(_IPOPT_SILENT)
    for key, val in (solver_options or {}).items():
        opts[key if key.startswith("ipopt.") or key == "print_time" else f"ipopt.{key}"] = val
    try:
        solver = ca.nlpsol("stationary", "ipopt", {"x": z, "f": f, "g": ca.vertcat(*g)}, opts)
    except RuntimeError as exc:
        raise ProblemError(f"solver_options: IPOPT refused the options {solver_options}: "
                           f"{str(exc).splitlines()[-1]}") from None
    iu = np.triu_indices(n)
    init = np.concatenate([x0, u0, K0.ravel(order="F"), S0[iu]])
    res = solver(x0=init, lbx=lbx, ubx=np.inf, lbg=np.array(lbg), ubg=np.array(ubg))
    st = solver.stats()
    zopt = np.asarray(res["x"]).ravel()
    Kopt = zopt[n + m:n + m + m * n].reshape((m, n), order="F")
    Sopt = np.zeros((n, n))
    Sopt[iu] = zopt[n + m + m * n:]
    Sopt = Sopt + np.triu(Sopt, 1).T
    return zopt[:n], zopt[n:n + m], Kopt, Sopt, st.get("return_status", "unknown"), iteration_count(st)


def _violated(P: StochasticLQ, xbar, ubar, K, Sigma, tol=ACTIVE_TOL) -> list[str]:
    mean = np.concatenate([xbar, ubar])
    cov = joint_covariance(Sigma, K)
    out = []
    for row in P.chance_rows:
        cd = np.concatenate([row.c, row.d])
        y, std = float(cd @ mean), float(np.sqrt(max(cd @ cov @ cd, 0.0)))
        for side, b in row.sides:
            if _margin(side, b, y, std, row.tightening) < -tol * _row_scale(row):
                out.append(f"{row.label} ({side})")
    return out


def stationary(problem: StochasticLQ, *, solver_options: dict | None = None) -> Stationary:
    """The optimal stationary pair of ``problem``.

    Parameters
    ----------
    problem : StochasticLQ
        With i.i.d. noise.
    solver_options : dict, optional
        IPOPT options for the constrained case (e.g. ``{"print_level": 5}``).

    Returns
    -------
    Stationary

    Raises
    ------
    ProblemError
        Non-i.i.d. noise, an unstabilisable ``(A, B)``, or fluctuation weights that leave a
        unit-circle mode unobserved (no optimal gain exists).
    InfeasibleError
        No stationary pair satisfies the tightened chance constraints.
    UnboundedError
        The steady-state cost is unbounded below.
    SolveError
        IPOPT fails otherwise, or its answer fails the a-posteriori check.

    Examples
    --------
    Example 1: ``X̄ ~ N(0, 1/3)`` under ``K = 1.5``; the chance constraint is inactive.

    >>> import stochtp as st
    >>> s = st.stationary(st.examples.scalar_noise())
    >>> round(float(s.gain[0, 0]), 6), round(s.stage_cost, 6), s.active
    (1.5, 0.75, [])
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ProblemError(f"solver_options: expected a dict of IPOPT options, got {type(solver_options).__name__}")
    P = problem
    check_stationary_data(P)
    xbar, ubar = steady_state_qp(P)
    K, Sigma = riccati_pair(P)
    stats = {"status": "closed_form", "iterations": 0}
    violated = _violated(P, xbar, ubar, K, Sigma)
    if not violated:
        out = Stationary(P, xbar, ubar, K, Sigma, method="riccati", stats=stats)
        out.stats.update(_residuals(P, out))
        if not out.stats["spectral_radius"] < 1:
            raise SolveError(f"the stationary Riccati gain does not stabilise A - BK (spectral radius "
                             f"{out.stats['spectral_radius']:.6g})", status="not_stable")
        return out
    xbar, ubar, K, Sigma, status, iters = _solve_nlp(P, xbar, ubar, K, Sigma, solver_options)
    stats = {"status": status, "iterations": iters, "violated_by_unconstrained": violated}
    err = classify_status(status)
    stuck_infeasible = status == "Restoration_Failed" and bool(_violated(P, xbar, ubar, K, Sigma, 1e-4))
    if err is InfeasibleError or stuck_infeasible:
        raise InfeasibleError(f"stationary problem infeasible: IPOPT returned {status!r}; no stationary "
                              f"pair satisfies the tightened chance constraints {violated}",
                              status=status, iterations=iters)
    if err is not None:
        raise err(f"stationary NLP failed: IPOPT returned {status!r} after {iters} iterations",
                  status=status, iterations=iters)
    out = Stationary(P, xbar, ubar, K, Sigma, method="nlp", stats=stats)
    res = _residuals(P, out)
    out.stats.update(res)
    rho = res["spectral_radius"]
    if not rho < 1:
        raise SolveError(f"stationary NLP returned a non-stabilising gain (spectral radius of A - BK "
                         f"= {rho:.6g})", status="check_failed", iterations=iters)
    bad = [k for k in ("lyapunov_residual", "steady_state_residual", "chance_violation") if res[k] > 1e-6]
    if bad:
        raise SolveError(f"stationary NLP ({status}) fails the a-posteriori check: "
                         + ", ".join(f"{k} = {res[k]:.3g}" for k in bad), status="check_failed",
                         iterations=iters)
    return out


def _residuals(P: StochasticLQ, s: Stationary) -> dict:
    Acl = s.closed_loop
    Wc = P.E @ P.noise(0).covariance @ P.E.T
    scale = 1.0 + float(np.abs(s.state_covariance).max())
    lyap = float(np.abs(s.state_covariance - Acl @ s.state_covariance @ Acl.T - Wc).max()) / scale
    ss = float(np.abs(s.state_mean - P.A @ s.state_mean - P.B @ s.input_mean
                      - P.E @ P.noise(0).mean).max()) / (1.0 + float(np.abs(s.mean).max()))
    viol = 0.0
    for r in s.constraints.itertuples():
        row = P.chance_rows[r.constraint]
        viol = max(viol, -r.margin / _row_scale(row))
    return {"spectral_radius": float(max(abs(np.linalg.eigvals(Acl)))), "lyapunov_residual": lyap,
            "steady_state_residual": ss, "chance_violation": viol}

