"""The distances the analysis shares: the Gaussian Wasserstein-2 distance of two laws' moments, whether
two solutions belong to one problem, and the pathwise L² distance of a solution to the stationary process
coupled to its noise (:func:`l2_distance`), used by :func:`stochtp.turnpike`, :func:`stochtp.dissipativity`
and :func:`stochtp.mpc`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import ProblemError
from .lq import closed_loop_covariances
from .problem import StochasticLQ
from .solution import Solution
from .stationary import Stationary
from .stationary import stationary as _stationary

__all__ = ["same_problem", "psd_sqrt", "gaussian_w2", "Coupled", "coupled_stationary", "l2_frames", "l2_distance"]


def same_problem(a: StochasticLQ, b: StochasticLQ) -> bool:
    """Tell whether ``a`` and ``b`` are the same problem (the same object or the same plain spec).

    Parameters
    ----------
    a, b : StochasticLQ
        The two problems.

    Returns
    -------
    bool
        ``True`` for the same object or equal :meth:`~stochtp.StochasticLQ.spec_hash`; ``False``
        otherwise, and for a problem without a plain spec (callable noise).
    """
    if a is b:
        return True
    try:
        return a.spec_hash() == b.spec_hash()
    except ProblemError:  # callable noise has no plain spec
        return False


def psd_sqrt(M: np.ndarray) -> np.ndarray:
    """Compute the symmetric square root of the positive semidefinite part of ``M``.

    Parameters
    ----------
    M : numpy.ndarray
        A square matrix; its symmetric part is used, negative eigenvalues set to 0.

    Returns
    -------
    numpy.ndarray
        The symmetric positive semidefinite ``S`` with ``S @ S`` the PSD part of ``(M + M')/2``.
    """
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.maximum(w, 0.0))) @ V.T


def gaussian_w2(m1, C1, m2, C2) -> float:
    """Wasserstein-2 distance between ``N(m1, C1)`` and ``N(m2, C2)`` (Bures formula).

    For other laws with these moments it is Gelbrich's lower bound on their W2 distance.

    Parameters
    ----------
    m1, m2 : array_like
        The two means, of one length ``d``.
    C1, C2 : numpy.ndarray
        The two covariances, ``(d, d)``.

    Returns
    -------
    float
        ``sqrt(‖m1 - m2‖² + tr C1 + tr C2 - 2 tr (C2^½ C1 C2^½)^½)`` (clipped at 0 under the root).

    Examples
    --------
    >>> import numpy as np
    >>> from stochtp.metrics import gaussian_w2
    >>> round(gaussian_w2([0.0], np.eye(1), [3.0], 4 * np.eye(1)), 12)  # sqrt(3² + (1 - 2)²)
    3.162277660168
    """
    S2 = psd_sqrt(C2)
    cross = psd_sqrt(S2 @ C1 @ S2)
    val = float(np.sum((np.asarray(m1) - m2) ** 2) + np.trace(C1) + np.trace(C2) - 2 * np.trace(cross))
    return float(np.sqrt(max(val, 0.0)))



@dataclass(frozen=True)
class Coupled:
    """The stationary process ``(X^s, U^s)`` on the germs of one solution.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    X : numpy.ndarray
        Its state coefficients on the solution's basis, of the shape of ``sol.X``.
    U : numpy.ndarray
        Its input coefficients, of the shape of ``sol.U``.
    pre : numpy.ndarray
        ``pre[k] = A_K^k Σ A_K^k'`` (N+1, n, n), the covariance of its part from before time 0.
    gain : numpy.ndarray
        The stationary feedback gain ``K`` (``u = ū - K (x - x̄)``).
    """

    X: np.ndarray
    U: np.ndarray
    pre: np.ndarray
    gain: np.ndarray


def coupled_stationary(sol: Solution, stationary: Stationary) -> Coupled:
    """The stationary process of ``stationary`` coupled to the noise of ``sol``.

    Parameters
    ----------
    sol : Solution
        A solution of a problem with i.i.d. noise; its germs drive the stationary process.
    stationary : Stationary
        The optimal stationary pair of the same problem (its mean, covariance and gain).

    Returns
    -------
    Coupled
        ``X`` (N+1, n, L) and ``U`` (N, m, L) coefficients on ``sol.lifting`` and ``pre``
        (N+1, n, n), the covariance of the part from before time 0.

    Examples
    --------
    Example 1: ``X^s(k)`` has the coefficient ``0.5^(k-1-j)·0.5`` on the germ of ``W(j)``.

    >>> import stochtp as st
    >>> from stochtp.metrics import coupled_stationary
    >>> p = st.examples.scalar_noise()
    >>> sol = st.solve(p, 4)
    >>> c = coupled_stationary(sol, st.stationary(p))
    >>> [round(float(v), 6) for v in c.X[3, 0, sol.lifting.source == "w"]]
    [0.125, 0.25, 0.5, 0.0]
    """
    P, lf, N = sol.problem, sol.lifting, sol.N
    Acl, K = stationary.closed_loop, stationary.gain
    noise = lf.source == "w"
    X = np.zeros((N + 1, P.n, lf.L))
    for k in range(N):
        X[k + 1] = Acl @ X[k]
        born = noise & (lf.birth == k + 1)
        X[k + 1][:, born] = lf.initial[:, born]
    X[:, :, 0] = stationary.state_mean
    U = np.zeros((N, P.m, lf.L))
    U[:, :, 1:] = -np.einsum("ij,kjb->kib", K, X[:N, :, 1:])
    U[:, :, 0] = stationary.input_mean
    fresh = np.zeros((N + 1, P.n, P.n))
    fresh[0] = stationary.state_covariance
    pre = closed_loop_covariances(np.broadcast_to(Acl, (N, P.n, P.n)), fresh)
    return Coupled(X, U, pre, K)


def pre_joint(pre: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Compute the covariance of ``(δx, δu)`` from before time 0: ``[I; -K] pre [I; -K]'`` per step.

    Parameters
    ----------
    pre : numpy.ndarray
        The state covariances of the part from before time 0, ``(steps, n, n)``.
    K : numpy.ndarray
        The stationary gain, ``(m, n)``.

    Returns
    -------
    numpy.ndarray
        ``(steps, n+m, n+m)``.
    """
    n = pre.shape[1]
    G = np.vstack([np.eye(n), -K])
    return np.einsum("ij,kjl,ml->kim", G, pre, G)


def check_solution(sol, problem: StochasticLQ, argname: str = "sol") -> Solution:
    """Check that ``sol`` is a solution of ``problem``.

    Parameters
    ----------
    sol : Solution
        The object to check.
    problem : StochasticLQ
        The problem it must belong to (the same variables and :func:`same_problem`).
    argname : str
        The argument's name in the error.

    Returns
    -------
    Solution
        ``sol``.

    Raises
    ------
    ProblemError
        ``sol`` is not a :class:`~stochtp.Solution`, or one of another problem.
    """
    if not isinstance(sol, Solution):
        raise ProblemError(f"{argname}: expected a st.Solution, got {type(sol).__name__}")
    if list(sol.problem.variables) != list(problem.variables) or not same_problem(sol.problem, problem):
        raise ProblemError(f"{argname}: the solution belongs to a different problem")
    return sol


def deviation(sol: Solution, stationary: Stationary):
    """Compute the deviation of a solution from the coupled stationary process.

    Parameters
    ----------
    sol : Solution
        The solution.
    stationary : Stationary
        The optimal stationary pair of the same problem.

    Returns
    -------
    dX : numpy.ndarray
        The coefficients of ``δx``, ``(N+1, n, L)``.
    dU : numpy.ndarray
        The coefficients of ``δu``, ``(N, m, L)``.
    coupled : Coupled
        The coupled process (:func:`coupled_stationary`).
    """
    c = coupled_stationary(sol, stationary)
    return sol.X - c.X, sol.U - c.U, c


def l2_frames(sol: Solution, stationary: Stationary) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Compute the distance frame of :func:`l2_distance` and the per-variable L² distances.

    Parameters
    ----------
    sol : Solution
        The solution (not checked: :func:`l2_distance` checks it).
    stationary : Stationary
        The optimal stationary pair of the same problem.

    Returns
    -------
    frame : pandas.DataFrame
        The frame :func:`l2_distance` returns.
    per_variable : pandas.DataFrame
        ``k``, ``variable``, ``distance``: the L² distance of each state (k = 0..N) and input
        (k < N) to its stationary counterpart.
    """
    P, N = sol.problem, sol.N
    dX, dU, c = deviation(sol, stationary)
    pre_u = np.einsum("ij,kjl,ml->kim", c.gain, c.pre[:N], c.gain)
    x2 = np.sum(dX ** 2, axis=2) + np.einsum("kii->ki", c.pre)  # (N+1, n)
    u2 = np.sum(dU ** 2, axis=2) + np.einsum("kii->ki", pre_u)  # (N, m)
    state = np.sqrt(x2.sum(axis=1))
    inp = np.full(N + 1, np.nan)
    inp[:N] = np.sqrt(u2.sum(axis=1))
    joint = state.copy()
    joint[:N] = np.sqrt(x2[:N].sum(axis=1) + u2.sum(axis=1))
    mbar, Cbar = stationary.mean, stationary.covariance
    lower = np.empty(N + 1)
    for k in range(N + 1):
        d = P.n + P.m if k < N else P.n
        mean = np.concatenate([sol.state_mean[k], sol.input_mean[k]]) if k < N else sol.state_mean[k]
        lower[k] = gaussian_w2(mean, sol.covariance(k), mbar[:d], Cbar[:d, :d])
    frame = pd.DataFrame({"k": np.arange(N + 1), "l2": joint, "state_l2": state, "input_l2": inp,
                          "w2_bound": joint, "w2_lower": np.minimum(lower, joint)})
    names = list(P.variables)
    per = [(k, names[i], float(np.sqrt(x2[k, i]))) for k in range(N + 1) for i in range(P.n)]
    per += [(k, names[P.n + i], float(np.sqrt(u2[k, i]))) for k in range(N) for i in range(P.m)]
    per.sort(key=lambda t: (t[0], names.index(t[1])))
    return frame, pd.DataFrame(per, columns=["k", "variable", "distance"])


def l2_distance(sol: Solution, stationary: Stationary | None = None) -> pd.DataFrame:
    """Pathwise L² distance of a solution to the stationary process coupled to its noise.

    Parameters
    ----------
    sol : Solution
        A solution of a problem with i.i.d. noise.
    stationary : Stationary, optional
        The optimal stationary pair of the same problem; ``st.stationary(sol.problem)`` by default.

    Returns
    -------
    DataFrame
        ``k`` (0..N), ``l2`` (``‖(X, U)(k) - (X^s, U^s)(k)‖_L2``; states only at ``k = N``),
        ``state_l2``, ``input_l2`` (NaN at ``k = N``), ``w2_bound`` (the same as ``l2``: an upper
        bound on the Wasserstein-2 distance of the laws) and ``w2_lower`` (the Gaussian W2 of the
        moments, Gelbrich's lower bound; exact W2 for Gaussian problems).

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.cstr()
    >>> f = st.l2_distance(st.solve(p, 80), st.stationary(p))
    >>> bool((f["w2_lower"] <= f["w2_bound"]).all()), bool(f["l2"].iloc[40] < 1e-2)
    (True, True)

    Raises
    ------
    ProblemError
        ``sol`` is not a :class:`~stochtp.Solution`, ``stationary`` not a :class:`~stochtp.Stationary`
        or of other variables, or the noise is not i.i.d.
    """
    if not isinstance(sol, Solution):
        raise ProblemError(f"sol: expected a st.Solution, got {type(sol).__name__}")
    if stationary is None:
        stationary = _stationary(sol.problem)
    if not isinstance(stationary, Stationary):
        raise ProblemError(f"stationary: expected a st.Stationary, got {type(stationary).__name__}")
    if list(stationary.problem.variables) != list(sol.problem.variables):
        raise ProblemError(f"stationary: its variables {list(stationary.problem.variables)} differ from the "
                           f"solution's {list(sol.problem.variables)}")
    if not sol.problem.iid:
        raise ProblemError("sol: the coupled stationary process needs i.i.d. noise")
    return l2_frames(sol, stationary)[0]
