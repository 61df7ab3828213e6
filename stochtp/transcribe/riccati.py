"""The closed form of the PCE problem when no chance constraint is present.

Without chance constraints the causal PCE problem splits into independent LQ problems:

* the mean ``x_0(k)``: a deterministic LQ with weights ``(Q, R, S)``, linear terms
  ``q, r, qf`` and the known disturbance ``E w̄(k)``, solved exactly by the Riccati
  recursion with affine terms;
* every fluctuation basis function ``b ≥ 1``: the same LQ with weights
  ``(Q̃, R̃, S̃) = problem.fluctuation_weights`` and terminal ``Qf`` from its birth on,
  so ``u_b(k) = -K(k) x_b(k)`` with the gains of one backward Riccati recursion.

The full coefficient arrays are recovered by propagating every basis function from its
birth through the closed loop ``A − B K(k)`` (:func:`~stochtp.transcribe.feedback.propagate_fluctuations`).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import ProblemError
from ..lifting import Lifting, lift
from ..lq import riccati_pass
from ..problem import StochasticLQ
from .base import RawSolution
from .feedback import FeedbackLaw, affine_riccati, affine_value, coefficient_arrays, fresh_covariances

__all__ = ["solve_riccati", "closed_form_cost", "cost_magnitude"]


def closed_form_cost(problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                     x0_mean: np.ndarray | None = None) -> float:
    """The optimal cost of ``problem`` over ``N`` without its chance constraints, from the value
    functions of the closed form alone, in O(N·n³) (no coefficient arrays).

    The mean's deterministic LQ costs ``V(0, x̄0)`` (:func:`~stochtp.transcribe.feedback.affine_value`);
    a fluctuation basis function born at ``s_b`` with ``x_b(s_b)`` fixed costs ``x_b(s_b)'P̃(s_b)x_b(s_b)``
    from then on under its optimal gains, ``P̃`` the value matrices of the fluctuation weights
    (:func:`~stochtp.lq.riccati_pass`), so all of them together cost
    ``Σ_k tr(P̃(k) W(k))`` with ``W(k)`` the covariance born at step ``k``
    (:func:`~stochtp.transcribe.feedback.fresh_covariances`).  Equal to the summed
    :func:`~stochtp.lq.stage_costs` of :func:`solve_riccati`'s solution.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.lq import stage_costs
    >>> p = st.examples.cstr_variance()
    >>> raw = solve_riccati(p, 30)
    >>> bool(abs(closed_form_cost(p, 30) - stage_costs(p, raw.X, raw.U).sum()) < 1e-9)
    True
    """
    lf = lifting if lifting is not None else lift(problem, N)
    x0 = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
    mean = affine_value(problem, lf.noise_mean @ problem.E.T, x0, N)
    Qt, Rt, St = problem.fluctuation_weights
    P = riccati_pass(problem.A, problem.B, Qt, Rt, St, problem.Qf, N)[2]
    return mean + float(np.einsum("kij,kji->", P, fresh_covariances(lf)))


def cost_magnitude(problem: StochasticLQ, N: int, lifting: Lifting, x0_mean=None) -> float:
    """The magnitude of the optimal cost without chance constraints: the scale of the conic path's
    objective, so that its gap tolerance is relative to the cost (a cost of 0.7 in data whose weights
    are of order 1e5 otherwise ends 1e-5 above the optimum).  From the closed form's value functions
    (:func:`closed_form_cost`, O(N·n³)), without its coefficient arrays."""
    J = abs(closed_form_cost(problem, N, lifting, x0_mean=x0_mean))
    return J if np.isfinite(J) and J > 1e-12 else 1.0


def solve_riccati(problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                  x0_mean: np.ndarray | None = None, coefficients: bool = True) -> RawSolution:
    """The exact optimum of a problem without chance constraints, status ``"closed_form"``.

    Parameters
    ----------
    problem : StochasticLQ
        Must have no chance constraints.
    N : int
    lifting : Lifting, optional
        The basis of horizon ``N`` (built when omitted).
    x0_mean : (n,) array, optional
        Replaces the mean of ``X(0)``.
    coefficients : bool
        Build the coefficient arrays (``O(N · L)``); otherwise ``X`` and ``U`` are ``None`` and
        the answer is ``raw.feedback`` alone (a :class:`~stochtp.transcribe.feedback.FeedbackLaw`).

    Returns
    -------
    RawSolution

    Raises
    ------
    ProblemError
        When the problem has chance constraints.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.transcribe.riccati import solve_riccati
    >>> raw = solve_riccati(st.examples.cstr_variance(), 40)
    >>> raw.status, raw.X.shape
    ('closed_form', (41, 2, 83))
    """
    if problem.chance_rows:
        raise ProblemError("method: 'riccati' is the closed form without chance constraints; this problem "
                           f"has {len(problem.chance_rows)} (use method='moment' or 'pce')")
    t0 = time.perf_counter()
    lf = lifting if lifting is not None else lift(problem, N)
    x0 = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
    dist = lf.noise_mean @ problem.E.T
    x_mean, u_mean = affine_riccati(problem, dist, x0, N)
    Qt, Rt, St = problem.fluctuation_weights
    K = riccati_pass(problem.A, problem.B, Qt, Rt, St, problem.Qf, N)[0]
    law = FeedbackLaw(K=K, x_mean=x_mean, u_mean=u_mean)
    X, U = coefficient_arrays(problem, lf, K, x_mean, u_mean) if coefficients else (None, None)
    elapsed = time.perf_counter() - t0
    return RawSolution(X=X, U=U, status="closed_form", iterations=0, solve_s=elapsed, build_s=0.0,
                       objective=None, warm=None, feedback=law)
