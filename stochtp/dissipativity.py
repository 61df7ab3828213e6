"""Dissipativity of the stochastic LQ problem at its optimal stationary pair, in L².

The problem is ``min Σ_k ℓ(X(k), U(k))`` subject to ``X(k+1) = A X(k) + B U(k) + E W(k)`` with
the stage cost (variance penalties included)

.. math::

    \\ell(X, U) = \\mathbb E[x'Qx + u'Ru + 2x'Su + q'x + r'u] + \\sum_v w_v \\mathbb V[c_v'x + d_v'u]
                = m'Hm + g'm + \\mathbb E[\\tilde z' \\tilde W \\tilde z],

where ``z = (X, U)``, ``m = E z``, ``z̃ = z - m``, ``g = (q, r)``,
``H = [[Q, S], [S', R]]`` and ``W̃ = [[Q̃, S̃], [S̃', R̃]]`` (the fluctuation weights,
``problem.fluctuation_weights``).

**The coupled stationary process.**  For the stationary pair ``(x̄, ū, K, Σ)`` (``A_K = A - BK``)

.. math::

    X^s(k) = \\bar x + \\sum_{i \\ge 0} A_K^i E\\,(W(k-1-i) - \\bar w), \\qquad
    U^s(k) = \\bar u - K (X^s(k) - \\bar x),

driven by the same noise ``W(0), W(1), …`` as the finite-horizon optimum, and by noise
``W(-1), W(-2), …`` from before time 0 that is independent of ``X0`` and of everything the
optimum sees.  ``X^s(k+1) = A X^s(k) + B U^s(k) + E W(k)`` and ``(X^s(k), U^s(k))`` has the
stationary law at every ``k``.  In PCE coordinates its coefficient on a germ of ``W(j)``,
``j < k``, is ``A_K^(k-1-j) E w_b``; it has none on the germs of ``X0``, and its part from before
time 0 has covariance ``A_K^k Σ A_K^k'``.  The L² distance of ``(X(k), U(k))`` to
``(X^s(k), U^s(k))`` is therefore exact from the coefficients, and it bounds the Wasserstein-2
distance of their laws (W2 is an infimum over couplings; this is one).  The deviation obeys
``δx(k+1) = A δx(k) + B δu(k)``; along the optimum its fluctuation decays like ``A_K^k`` and its
mean like the closed loop of the LQR gain of ``H`` (the two differ when variance penalties
make ``W̃ ≠ H``), which sets the rate of the L² turnpike.

**The storage.**  Let ``μ`` be the multiplier of the deterministic steady-state problem
``min m'Hm + g'm`` s.t. ``x̄ = A x̄ + B ū + E w̄``, with the Lagrangian
``ℓ(x, u) + μ'(A x + B u + E w̄ - x)``, so that ``2 H (x̄, ū) + g = ((I - A)'μ, -B'μ)``, and ``P``
the stabilising solution of the DARE of the fluctuation weights (``K`` its gain).  With
``δz = (δx, δu) = (X - X^s(k), U - U^s(k))``:

.. math::

    \\lambda(k, X) = -\\mu'(\\mathbb E X - \\bar x)
                     - 2\\,\\mathbb E[(X - X^s(k))' P (X^s(k) - \\bar x)],

.. math::

    \\ell(X(k), U(k)) - \\ell^s + \\lambda(k, X(k)) - \\lambda(k+1, X(k+1))
    = \\mathbb E[\\delta z]' H\\, \\mathbb E[\\delta z] + \\mathbb E[\\widetilde{\\delta z}' \\tilde W \\widetilde{\\delta z}]

exactly, for every causal input (``U(k)`` a function of ``X0, W(0..k-1)``).  The mean part
follows from the KKT conditions (the linear term of ``ℓ`` at ``(x̄, ū)`` is
``μ'(δm_x(k) - δm_x(k+1))``, the mean deviation obeying ``δm_x(k+1) = A δm_x(k) + B δm_u(k)``).
The fluctuation part follows from the DARE identities ``Q̃ - S̃K = P - A'P A_K`` and
``S̃' - R̃K = -B'P A_K``, which turn the cross term ``2E[z̃^s' W̃ δz̃]`` into
``2E[δx̃(k)'P X̃^s(k)] - 2E[δx̃(k+1)'P X̃^s(k+1)]``, and from causality: ``δx(k+1)`` does not
depend on ``W(k)``.  Summed over the horizon,

.. math::

    \\sum_{k=0}^{N-1} \\mathrm{rotated}(k) = J_N - N \\ell^s + \\lambda(0, X(0)) - \\lambda(N, X(N)),

``J_N = Σ_{k<N} ℓ(X(k), U(k))`` the cost without the terminal term (the terminal cost changes
the optimum, not the identity).

**Strictness.**  The rotated cost is a positive semidefinite form in ``δz``; it bounds
``α‖δz‖²_L2`` only when ``H`` and ``W̃`` are definite.  Otherwise the storage is augmented by
Lyapunov terms, ``λ_Y(k, X) = λ(k, X) + E[δx]'Y_m E[δx] + E[δx̃'Y_f δx̃]`` with
``Y_m, Y_f ⪰ 0``, whose rotated cost is

.. math::

    \\mathbb E[\\delta z]' T_H(Y_m)\\, \\mathbb E[\\delta z]
    + \\mathbb E[\\widetilde{\\delta z}' T_{\\tilde W}(Y_f) \\widetilde{\\delta z}]
    \\ge \\alpha \\|\\delta z\\|_{L^2}^2, \\qquad
    T_M(Y) = M + \\mathrm{diag}(Y, 0) - [A\\ B]' Y [A\\ B],

``α = min(λ_min T_H(Y_m), λ_min T_W̃(Y_f))``.  Such ``Y ⪰ 0`` with ``T_M(Y) ≻ 0`` exists if and
only if ``(A - BR⁻¹S', Q - SR⁻¹S')`` (with the blocks of ``M``) is detectable: detectability
gives ``Y = εZ`` from an output-injection Lyapunov equation; conversely an undetectable mode
``A v + B u = λ v``, ``|λ| ≥ 1``, with ``M (v, u) = 0`` gives ``(v, u)' T_M(Y) (v, u)
= (1 - |λ|²) v'Yv ≤ 0``.  ``Y ⪰ 0`` makes the storage bounded below (its linear part is
``O(‖δx‖)``), which is what the turnpike needs: the problem is *strictly dissipative* exactly
when both pairs are detectable.  With a definite ``M`` the plain storage already works
(``Y = 0``, ``α = λ_min(M)``); otherwise ``Y`` is the trace-minimal solution with ``α`` at
least 90 % of the largest attainable one (two small semidefinite programs, Clarabel), and
``α`` is then recomputed from the eigenvalues of ``T_M(Y)``.

Example 1 without its chance constraint (``x⁺ = 2x + u + w``, ``ℓ = E[u²]``, ``u ≡ 0`` optimal)
is not strictly dissipative: the unstable mode ``2`` is not seen by the cost, and its rotated
cost ``E[δu²]`` stays bounded while ``δx`` grows like ``2^k``.  With its chance constraint it has a
turnpike all the same: the constraint bounds the state, on which an indefinite storage
(``Y_m < 0``) makes the rotated cost strict; that certificate is not built here.

**The certified count.**  Every augmented rotated cost is ``≥ α‖δz(k)‖²``, so

.. math::

    \\#\\{k < N : \\|\\delta z(k)\\|_{L^2} > \\varepsilon\\}
    \\le \\frac{J_N - N\\ell^s + \\lambda_Y(0) - \\lambda_Y(N)}{\\alpha \\varepsilon^2},

and the count of states ``k ∈ {0..N}`` with ``‖X(k) - X^s(k)‖_L2 > ε`` is at most one more
(the step ``N``).  Chebyshev's inequality turns the distances into probabilities,
``P[|X(k) - X^s(k)| ≥ ε] ≤ ‖X(k) - X^s(k)‖²_L2 / ε²``.

When a chance constraint binds at the stationary optimum, the stationary pair is not the one
of the DARE and the steady-state QP, and the identity above does not certify a turnpike at
it: the storage and the rotated cost are then those of the pair without chance constraints
(still an exact identity), :attr:`Dissipativity.applies` is ``False`` and :meth:`bound` raises.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import scipy.linalg as sla

from .errors import ProblemError, SolveError
from .lq import solve_clarabel
from .metrics import check_solution, deviation, l2_frames, pre_joint, same_problem
from .problem import StochasticLQ
from .settings import DissipativityOptions, Settings, resolve_settings
from .solution import Solution
from .stationary import Stationary
from .stationary import stationary as _stationary

__all__ = ["Dissipativity", "dissipativity"]

# --- strictness ----------------------------------------------------------------------------------

def _undetectable(A: np.ndarray, B: np.ndarray, M: np.ndarray, tol: float) -> list[complex]:
    """Modes ``|λ| ≥ 1`` of ``A - B R⁻¹S'`` that ``Q - S R⁻¹ S'`` does not see (PBH), for
    ``M = [[Q, S], [S', R]]`` with ``R ≻ 0``; ``tol`` is relative."""
    n = A.shape[0]
    Q, S, R = M[:n, :n], M[:n, n:], M[n:, n:]
    RS = np.linalg.solve(R, S.T)
    Ah, Qh = A - B @ RS, Q - S @ RS
    ev, V = np.linalg.eigh(0.5 * (Qh + Qh.T))
    seen = ev > tol * max(1.0, float(np.abs(ev).max()))
    C = (V[:, seen] * np.sqrt(ev[seen])).T if seen.any() else np.zeros((1, n))
    bad = []
    for lam in np.linalg.eigvals(Ah):
        if abs(lam) < 1 - tol:
            continue
        sv = np.linalg.svd(np.vstack([Ah - lam * np.eye(n), C]), compute_uv=False)
        if np.sum(sv > tol * max(1.0, sv[0])) < n:
            bad.append(complex(lam))
    return bad


def dissipation_matrix(M: np.ndarray, A: np.ndarray, B: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Form ``T_M(Y) = M + diag(Y, 0) - [A B]' Y [A B]``.

    It is the rotated cost of the storage augmented by ``E[δx' Y δx]``, as a quadratic form in
    ``δz = (δx, δu)``.

    Parameters
    ----------
    M : numpy.ndarray
        The stage cost's form on ``δz``, ``(n+m, n+m)``.
    A : numpy.ndarray
        The state matrix, ``(n, n)``.
    B : numpy.ndarray
        The input matrix, ``(n, m)``.
    Y : numpy.ndarray
        The augmentation of the storage, symmetric ``(n, n)``.

    Returns
    -------
    numpy.ndarray
        ``T_M(Y)``, symmetrised, ``(n+m, n+m)``.
    """
    n = A.shape[0]
    AB = np.hstack([A, B])
    T = M - AB.T @ Y @ AB
    T[:n, :n] += Y
    return 0.5 * (T + T.T)


def _svec(M: np.ndarray) -> np.ndarray:
    n = M.shape[0]
    r2 = np.sqrt(2.0)
    return np.array([M[i, j] * (1.0 if i == j else r2) for j in range(n) for i in range(j + 1)])


def _sym_basis(n: int) -> list[np.ndarray]:
    out = []
    for j in range(n):
        for i in range(j + 1):
            E = np.zeros((n, n))
            E[i, j] = E[j, i] = 1.0
            out.append(E)
    return out


def _lyapunov_augmentation(M: np.ndarray, A: np.ndarray, B: np.ndarray, fraction: float) -> np.ndarray:
    """``Y ⪰ 0`` with ``T_M(Y) ≻ 0``: the largest attainable ``λ_min T_M(Y)`` first, then the
    trace-minimal ``Y`` keeping ``fraction`` of it (two semidefinite programs)."""
    import scipy.sparse as sp

    n, m = B.shape
    basis = _sym_basis(n)
    p = len(basis)
    zero = np.zeros_like(M)
    # T_M(Y) - t I ⪰ 0 and Y ⪰ 0, written as b - A x in the PSD triangle cones, x = (y, t)
    A1 = np.column_stack([-_svec(dissipation_matrix(zero, A, B, E)) for E in basis] + [_svec(np.eye(n + m))])
    A2 = np.column_stack([-_svec(E) for E in basis] + [np.zeros(p)])
    cones = [("psd", n + m), ("psd", n)]

    def run(q, rows, b, extra_cones):
        Am = sp.csc_matrix(np.vstack([*rows, A1, A2]))
        bm = np.concatenate([*b, _svec(M), np.zeros(p)])
        res = solve_clarabel(sp.csc_matrix((p + 1, p + 1)), q, Am, bm, extra_cones + cones)
        if res.status not in ("Solved", "AlmostSolved"):
            raise SolveError(f"the storage's semidefinite program ended with Clarabel status {res.status}",
                             status=res.status)
        x = res.x
        return sum(xi * E for xi, E in zip(x[:p], basis, strict=True)), float(x[-1])

    q = np.zeros(p + 1)
    q[-1] = -1.0
    _, best = run(q, [], [], [])
    q = np.array([np.trace(E) for E in basis] + [0.0])
    row = np.zeros((1, p + 1))
    row[0, -1] = -1.0
    Y, _ = run(q, [row], [np.array([-fraction * best])], [("nonnegative", 1)])
    w, V = np.linalg.eigh(0.5 * (Y + Y.T))
    return (V * np.maximum(w, 0.0)) @ V.T


def _strictness(M: np.ndarray, A: np.ndarray, B: np.ndarray, options: DissipativityOptions):
    """``(Y, α)`` for one block (``α > 0``), or ``(None, reason)`` when none exists."""
    bad = _undetectable(A, B, M, options.tol)
    if bad:
        modes = ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z:.6g}" for z in bad)
        return None, modes
    n = A.shape[0]
    lam = float(np.linalg.eigvalsh(0.5 * (M + M.T)).min())
    if lam > options.tol * max(1.0, float(np.abs(M).max())):
        return np.zeros((n, n)), lam
    Y = _lyapunov_augmentation(M, A, B, options.alpha_fraction)
    alpha = float(np.linalg.eigvalsh(dissipation_matrix(M, A, B, Y)).min())
    if not alpha > 0:
        raise SolveError(f"the pair is detectable, but the storage's semidefinite program returned no "
                         f"certificate (λ_min T(Y) = {alpha:.3g})", status="no_certificate")
    return Y, alpha


# --- the result ----------------------------------------------------------------------------------

class Dissipativity:
    """The dissipativity of a problem at its optimal stationary pair (see :func:`dissipativity`).

    Built by :func:`dissipativity`, which checks its arguments; the constructor solves the
    fluctuation DARE and the steady-state KKT conditions.  Each parameter is kept as the attribute
    of the same name.

    Parameters
    ----------
    problem : StochasticLQ
        The problem, with i.i.d. noise.
    stationary : Stationary
        The optimal stationary pair, ``st.stationary(problem)``.
    reference : Stationary
        The pair the storage is built on: :attr:`stationary`, or, when a chance constraint binds
        there, the pair of the problem without chance constraints.
    settings : Settings, optional
        Whose ``dissipativity`` section sets the tolerance of the certificate and the share of the
        largest admissible rate it reports (default ``Settings()``).

    Attributes
    ----------
    P : ndarray
        ``(n, n)``: the stabilising DARE solution of the fluctuation weights.
    multiplier : ndarray
        ``μ`` (n,): the steady-state multiplier (Lagrangian ``ℓ + μ'(Ax + Bu + Ew̄ - x)``).
    weights : tuple of ndarray
        ``(H, W̃)``: the rotated cost's forms on the mean and the fluctuation of ``δz``.
    lyapunov : tuple of ndarray
        ``(Y_m, Y_f)``: the augmentation of the storage (zero where the form is definite; None
        when not strict).
    strict : bool
        Strict L² dissipativity with a storage bounded below.
    alpha : float or None
        ``α > 0`` with augmented rotated cost ``≥ α‖δz‖²_L2`` (None when not strict).
    applies : bool
        Whether the certificate is one for :attr:`stationary` (no chance constraint binds there).
    reason : str
        Why ``strict`` or ``applies`` is False (empty otherwise).
    """

    def __init__(self, problem: StochasticLQ, stationary: Stationary, reference: Stationary,
                 settings: Settings | None = None):
        self.problem, self.stationary, self.reference = problem, stationary, reference
        P = problem
        Qt, Rt, St = P.fluctuation_weights
        H = np.block([[P.Q, P.S], [P.S.T, P.R]])
        Wt = np.block([[Qt, St], [St.T, Rt]])
        self.weights = (H, Wt)
        try:
            self.P = sla.solve_discrete_are(P.A, P.B, Qt, Rt, s=St)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise SolveError(f"the fluctuation Riccati equation has no stabilising solution: {exc}",
                             status="dare_failed") from None
        self.P = 0.5 * (self.P + self.P.T)
        K = np.linalg.solve(Rt + P.B.T @ self.P @ P.B, P.B.T @ self.P @ P.A + St.T)
        scale = 1.0 + float(np.abs(K).max())
        if np.abs(K - reference.gain).max() > 1e-7 * scale:
            raise SolveError("the stationary gain is not the DARE gain of the fluctuation weights "
                             f"(max difference {np.abs(K - reference.gain).max():.3g})", status="gain_mismatch")
        # ∇ℓ(x̄, ū) = G'μ, G = [I - A, -B]
        z = reference.mean
        grad = 2 * H @ z + np.concatenate([P.q, P.r])
        G = np.hstack([np.eye(P.n) - P.A, -P.B])
        mu, *_ = np.linalg.lstsq(G.T, grad, rcond=None)
        if np.abs(G.T @ mu - grad).max() > 1e-7 * (1.0 + np.abs(grad).max()):
            raise SolveError("the steady state does not satisfy the steady-state KKT conditions "
                             f"(residual {np.abs(G.T @ mu - grad).max():.3g})", status="kkt_residual")
        self.multiplier = mu

        reasons = []
        options = resolve_settings(settings).dissipativity
        Ym, am = _strictness(H, P.A, P.B, options)
        Yf, af = _strictness(Wt, P.A, P.B, options)
        if Ym is None or Yf is None:
            self.strict, self.alpha, self.lyapunov = False, None, None
            which = "H = [[Q, S], [S', R]]" if Ym is None else "the fluctuation weights [[Q̃, S̃], [S̃', R̃]]"
            modes = am if Ym is None else af
            reasons.append(f"not strictly dissipative: the mode(s) λ = {modes} of A - BR⁻¹S' with |λ| ≥ 1 are "
                           f"not seen by {which}, so the state can leave the stationary process at a bounded "
                           "rotated cost; no storage bounded below makes the rotated cost strict")
        else:
            self.strict, self.alpha, self.lyapunov = True, float(min(am, af)), (Ym, Yf)
        self.applies = not stationary.active
        if not self.applies:
            act = ", ".join(map(str, stationary.active))
            reasons.append(f"the chance constraint(s) {act} bind at the stationary optimum, whose pair is then "
                           "not the DARE/steady-state pair; the storage is that of the problem without chance "
                           "constraints and certifies no turnpike at the constrained pair")
        self.reason = "; ".join(reasons)

    # -- storage and rotated cost ----------------------------------------------------------------
    def _parts(self, sol: Solution):
        sol = check_solution(sol, self.problem)
        dX, dU, c = deviation(sol, self.reference)
        tr_pre = np.einsum("ij,kji->k", self.P, c.pre)
        cross = np.einsum("kib,ij,kjb->k", dX[:, :, 1:], self.P, c.X[:, :, 1:]) - tr_pre
        storage = -dX[:, :, 0] @ self.multiplier - 2 * cross
        if self.strict:
            Ym, Yf = self.lyapunov
            aug = (np.einsum("ki,ij,kj->k", dX[:, :, 0], Ym, dX[:, :, 0])
                   + np.einsum("kib,ij,kjb->k", dX[:, :, 1:], Yf, dX[:, :, 1:])
                   + np.einsum("ij,kji->k", Yf, c.pre))
        else:
            aug = np.zeros_like(storage)
        N = sol.N
        dev2 = (np.sum(dX[:N] ** 2, axis=(1, 2)) + np.sum(dU ** 2, axis=(1, 2))
                + np.einsum("kii->k", pre_joint(c.pre[:N], c.gain)))
        return sol, storage, storage + aug, dev2

    def storage(self, sol: Solution) -> pd.DataFrame:
        """Evaluate the storage along a solution.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).

        Returns
        -------
        DataFrame
            ``k`` (0..N), ``storage`` (``λ(k, X(k))``) and ``augmented`` (``λ_Y(k, X(k))``, the
            storage of the strict certificate; equal to ``storage`` when ``Y = 0`` or not strict).

        Examples
        --------
        >>> import stochtp as st
        >>> p = st.examples.cstr()
        >>> f = st.dissipativity(p).storage(st.solve(p, 30))
        >>> list(f.columns), len(f)
        (['k', 'storage', 'augmented'], 31)
        """
        _, lam, aug, _ = self._parts(sol)
        return pd.DataFrame({"k": np.arange(lam.size), "storage": lam, "augmented": aug})

    def rotated(self, sol: Solution) -> pd.DataFrame:
        """Evaluate the rotated stage cost along a solution.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).

        Returns
        -------
        DataFrame
            ``k`` (0..N-1), ``rotated`` (``ℓ(X(k), U(k)) - ℓ^s + λ(k) - λ(k+1) ≥ 0``), ``augmented``
            (the same with ``λ_Y``), ``deviation`` (``‖δz(k)‖²_L2``) and ``lower``
            (``α‖δz(k)‖²_L2 ≤ augmented``; NaN when not strict).

        Examples
        --------
        The rotated costs sum to ``J_N - Nℓ^s + λ(0) - λ(N)``:

        >>> import stochtp as st
        >>> p = st.examples.cstr()
        >>> d, sol = st.dissipativity(p), st.solve(p, 30)
        >>> lam = d.storage(sol)["storage"]
        >>> J = sol.stage_costs[:-1].sum()
        >>> total = J - 30 * d.stationary.stage_cost + lam.iloc[0] - lam.iloc[-1]
        >>> bool(abs(d.rotated(sol)["rotated"].sum() - total) < 1e-9 * abs(total))
        True
        """
        sol, lam, aug, dev2 = self._parts(sol)
        N = sol.N
        ell = sol.stage_costs[:N] - self.reference.stage_cost
        lower = self.alpha * dev2 if self.strict else np.full(N, np.nan)
        return pd.DataFrame({"k": np.arange(N), "rotated": ell + lam[:-1] - lam[1:],
                             "augmented": ell + aug[:-1] - aug[1:], "deviation": dev2, "lower": lower})

    def supply(self, sol: Solution) -> float:
        """Sum the augmented rotated costs along a solution: ``J_N - Nℓ^s + λ_Y(0) - λ_Y(N)``.

        ``J_N`` is without the terminal cost.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).

        Returns
        -------
        float
            The sum.
        """
        sol, _, aug, _ = self._parts(sol)
        return float(sol.stage_costs[:sol.N].sum() - sol.N * self.reference.stage_cost + aug[0] - aug[-1])

    # -- distances and the certified count -------------------------------------------------------
    def distance(self, sol: Solution) -> pd.DataFrame:
        """Compute the pathwise L² distance to the coupled stationary process of :attr:`stationary`.

        See :func:`~stochtp.l2_distance`.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).

        Returns
        -------
        DataFrame
            The frame of :func:`~stochtp.l2_distance`.

        Examples
        --------
        >>> import stochtp as st
        >>> p = st.examples.cstr()
        >>> f = st.dissipativity(p).distance(st.solve(p, 40))
        >>> list(f.columns)
        ['k', 'l2', 'state_l2', 'input_l2', 'w2_bound', 'w2_lower']
        """
        return l2_frames(check_solution(sol, self.problem), self.stationary)[0]

    def probability_bound(self, sol: Solution, eps: float) -> pd.DataFrame:
        """Bound ``P[|X(k) - X^s(k)| ≥ eps]`` by Chebyshev: ``‖X(k) - X^s(k)‖²_L2 / eps²``, capped at 1.

        The norm is the Euclidean norm of the state deviation.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).
        eps : float
            The threshold, positive.

        Returns
        -------
        DataFrame
            ``k``, ``state_l2`` and ``probability`` (the bound).

        Examples
        --------
        >>> import stochtp as st
        >>> p = st.examples.cstr()
        >>> f = st.dissipativity(p).probability_bound(st.solve(p, 80), 0.1)
        >>> float(f["probability"].iloc[0]), bool(f["probability"].iloc[40] < 0.01)
        (1.0, True)
        """
        eps = check_eps(eps)
        f = self.distance(sol)
        return pd.DataFrame({"k": f["k"], "state_l2": f["state_l2"],
                             "probability": np.minimum(1.0, f["state_l2"] ** 2 / eps ** 2)})

    def bound(self, sol: Solution, eps: float) -> int:
        """A certified upper bound on ``#{k ∈ 0..N : ‖X(k) - X^s(k)‖_L2 > eps}``.

        ``floor((J_N - Nℓ^s + λ_Y(0) - λ_Y(N)) / (α eps²)) + 1``: the steps ``k < N`` with
        ``‖δz(k)‖ > eps`` each take ``> α eps²`` of the sum of the augmented rotated costs, and
        the step ``N`` adds at most one.

        Parameters
        ----------
        sol : Solution
            A solution of the same problem (any causal :class:`~stochtp.Solution`).
        eps : float
            The threshold, positive.

        Returns
        -------
        int
            The bound on the count.

        Raises
        ------
        ProblemError
            The problem is not strictly dissipative, or a chance constraint binds at the
            stationary optimum (:attr:`applies` is False).

        Examples
        --------
        >>> import stochtp as st
        >>> p = st.examples.cstr()
        >>> d, sol = st.dissipativity(p), st.solve(p, 40)
        >>> count = int((d.distance(sol)["state_l2"] > 0.05).sum())
        >>> count <= d.bound(sol, 0.05)
        True
        """
        eps = check_eps(eps)
        if not self.strict:
            raise ProblemError(f"no certified bound: {self.reason}")
        if not self.applies:
            raise ProblemError(f"no certified bound: {self.reason}")
        total = max(self.supply(sol), 0.0)
        return int(np.floor(total / (self.alpha * eps ** 2) * (1 + 1e-12))) + 1

    def __repr__(self) -> str:
        alpha = "None" if self.alpha is None else f"{self.alpha:.6g}"
        return f"Dissipativity(strict={self.strict}, alpha={alpha}, applies={self.applies})"


def check_eps(eps) -> float:
    """Check a threshold: ``eps`` as a float.

    Parameters
    ----------
    eps : float
        The threshold.

    Returns
    -------
    float
        ``float(eps)``.

    Raises
    ------
    ProblemError
        ``eps`` is not a positive finite number (a bool is refused).
    """
    if isinstance(eps, (bool, np.bool_)) or not isinstance(eps, (int, float, np.floating, np.integer)) \
            or not np.isfinite(eps) or eps <= 0:
        raise ProblemError(f"eps: expected a positive threshold, got {eps!r}")
    return float(eps)


def dissipativity(problem: StochasticLQ, stationary: Stationary | None = None, *,
                  settings: Settings | None = None) -> Dissipativity:
    """Certify the strict L² dissipativity of ``problem`` at its optimal stationary pair.

    The certificate holds the storage and the rotated cost (see the module docstring for the
    equations).

    Parameters
    ----------
    problem : StochasticLQ
        With i.i.d. noise.
    stationary : Stationary, optional
        ``st.stationary(problem, settings=settings)`` by default.
    settings : Settings or dict, optional
        Its section ``dissipativity`` holds the tolerance of the definiteness and rank tests and the
        share of the largest ``α`` the augmented storage keeps (and ``stationary`` those of the
        stationary pair); the defaults when omitted.

    Returns
    -------
    Dissipativity
        The storage, the rotated cost, whether they are strict (``strict``, ``alpha``) and whether
        the certificate is one for the pair (``applies``).

    Raises
    ------
    ProblemError
        Not a problem, non-i.i.d. noise, or a stationary pair of another problem.

    Examples
    --------
    The CSTR (``Q = 0``, stable ``A``) is strictly dissipative through a Lyapunov term; Example 1
    without its chance constraint is not.

    >>> import stochtp as st
    >>> d = st.dissipativity(st.examples.cstr())
    >>> d.strict, d.alpha > 0, d.applies
    (True, True, True)
    >>> d = st.dissipativity(st.examples.scalar_noise().replace(chance=()))
    >>> d.strict, d.alpha, round(float(d.P[0, 0]), 9)
    (False, None, 3.0)
    """
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    settings = resolve_settings(settings)
    if stationary is None:
        stationary = _stationary(problem, settings=settings)
    if not isinstance(stationary, Stationary):
        raise ProblemError(f"stationary: expected a st.Stationary, got {type(stationary).__name__}")
    if not same_problem(stationary.problem, problem):
        raise ProblemError("stationary: it belongs to a different problem")
    reference = stationary if not stationary.active else _stationary(problem.replace(chance=()), settings=settings)
    return Dissipativity(problem, stationary, reference, settings)
