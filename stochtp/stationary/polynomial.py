"""The stationary problem of a :class:`~stochtp.PolynomialOCP` at a fixed memory ``K``.

With a memory cap ``K`` every step of the Galerkin NLP past the first ``K`` is one map ``F`` of the
coefficients ``(X, U)`` on the basis ``B_K`` (the germs of ``X0``, ``Θ`` and ``W(k−K..k−1)``) to
those of ``X⁺`` on ``B_K``: ``f`` evaluated exactly on the chaos, the noise germs shifted by one
step, the oldest ``W(k−K−1)`` dropped and the degree cap applied (the step pattern of
:class:`~stochtp.transcribe.galerkin.GalerkinTranscription`).  Its optimal time-invariant chaos
solves

.. math::

    \\min_{X, U} \\; \\mathbb E[\\ell(X, U)] \\quad \\text{s.t.} \\quad X = F(X, U), \\quad
    \\text{lower} \\le \\text{mean} \\pm \\lambda\\,\\text{std} \\le \\text{upper},

``U`` on the same causal basis (it sees the germs of earlier steps and of ``Θ`` only), the chance
constraints tightened as in the OCP.  For linear dynamics ``X = A X + B U + E W`` the lag-``i``
coefficients of a fixed point are the impulse response ``Φx(i−1)``, ``Φx(0) = E``, ``Φx(i) =
A Φx(i−1) + B Φu(i−1)``, cut after ``K`` lags: the fluctuation part is the ``K``-step LQR problem
from ``E`` with zero terminal weight, whose value increases to the stationary LQ value as ``K → ∞``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from ..errors import ProblemError, SolveError, classify_status
from ..polynomial import MAX_DEGREE, PolynomialOCP
from ..records import Attempt, SolverStats
from ..settings import Settings, resolve_settings

__all__ = ["PolynomialStationary", "stationary_polynomial"]


@dataclass(frozen=True)
class PolynomialStationary:
    """The optimal time-invariant chaos of a :class:`~stochtp.PolynomialOCP`'s lifted map at memory ``K``.

    Made by :func:`~stochtp.stationary`.  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    problem : PolynomialOCP
        The problem at the memory and degree solved (``problem.memory == memory``).
    memory, degree : int
        ``K`` and the total-degree cap of the basis.
    X, U : arrays ``(n, L)`` and ``(m, L)``
        Orthonormal coefficients of the state and the input on :attr:`basis`.
    basis : tuple
        The ``L`` basis functions as relative multi-indices: germ keys ``("x0", -1, i)``,
        ``("theta", -1, i)`` and ``("w", lag, i)`` (the noise ``lag`` steps back), with degrees.
    cost : float
        The stationary expected stage cost ``E[ℓ(X, U)]``.
    truncation : (n,) array
        ``E[(f − Πf)²]`` per state at the fixed point: the mean square of what the step drops
        (the oldest lag and the terms above the degree cap).
    status : str
        IPOPT's return status.
    stats : SolverStats
        ``method`` (``"galerkin_stationary"``), ``iterations``, ``build_s``, ``solve_s``,
        ``attempts``; ``variables`` and ``basis_size`` among the extra keys.
    """

    problem: PolynomialOCP
    memory: int
    degree: int
    X: np.ndarray
    U: np.ndarray
    basis: tuple
    cost: float
    truncation: np.ndarray
    status: str
    stats: SolverStats

    @property
    def state_mean(self) -> np.ndarray:
        """The state mean ``(n,)``."""
        return self.X[:, 0].copy()

    @property
    def input_mean(self) -> np.ndarray:
        """The input mean ``(m,)``."""
        return self.U[:, 0].copy()

    @property
    def state_variance(self) -> np.ndarray:
        """The state variances ``(n,)``."""
        return np.sum(self.X[:, 1:] ** 2, axis=1)

    @property
    def input_variance(self) -> np.ndarray:
        """The input variances ``(m,)``."""
        return np.sum(self.U[:, 1:] ** 2, axis=1)

    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``variable, mean, variance`` (states then inputs).

        The columns of :attr:`stochtp.PolynomialSolution.moments` without ``k``, the law being the
        same at every step.
        """
        P = self.problem
        return pd.DataFrame({"variable": list(P.state_names) + list(P.input_names),
                             "mean": np.concatenate([self.state_mean, self.input_mean]),
                             "variance": np.concatenate([self.state_variance, self.input_variance])})

    def to_pandas(self) -> pd.DataFrame:
        """Give the frame :attr:`moments`.

        Returns
        -------
        DataFrame
            ``variable, mean, variance``.
        """
        return self.moments

    def __repr__(self) -> str:
        return (f"PolynomialStationary(memory={self.memory}, degree={self.degree}, status={self.status!r}, "
                f"cost={self.cost:.6g})")


def _with_cap(problem: PolynomialOCP, memory: int, degree: int) -> PolynomialOCP:
    """``problem`` with another memory cap and degree (the same data otherwise)."""
    if memory == problem.memory and degree == problem.degree:
        return problem
    return PolynomialOCP(problem.f, x0=problem._x0_input, w=problem._w_input, theta=problem._theta_input,
                         stage_cost=problem.stage_cost, terminal_cost=problem.terminal_cost, chance=problem.chance,
                         degree=degree, memory=memory, inputs=problem.m, state_names=problem.state_names,
                         input_names=problem.input_names, theta_names=problem.theta_names or None)


def _cap(value, default, argname: str, upper: int | None = None) -> int:
    if value is None:
        value = default
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1 or (
            upper is not None and value > upper):
        bound = "" if upper is None else f" ≤ {upper}"
        raise ProblemError(f"{argname}: expected a positive integer{bound}, got {value!r}")
    return int(value)


def _check_size(problem: PolynomialOCP, K: int, fraction: float) -> None:
    """Guard the size of the one step pattern the stationary NLP builds (the estimate of
    :func:`~stochtp.transcribe.galerkin.check_size` for the pattern ``(K, K)`` alone)."""
    from ..checks import _physical_memory
    from ..transcribe.galerkin.chaos import BYTES_PER_TERM, MAX_TERMS, product_count

    L = int(problem.basis_sizes(K)[-1])
    Lw = L * (1 + len(problem.w.germs))  # the current noise's germs enter the step too
    products = product_count(problem.f_function) + product_count(problem.stage_function)
    terms = float(max(products, 1) * Lw * Lw * (1 + problem.degree))
    need = BYTES_PER_TERM * terms + 8.0 * (problem.n + problem.m) * L
    have = fraction * _physical_memory()
    if terms > MAX_TERMS or need > have:
        raise ProblemError(
            f"degree/memory: the stationary basis at memory K = {K} has {L} functions; projecting the dynamics "
            f"on it would take about {terms:.3g} symbolic terms (~{need / 2**30:.3g} GiB, limit "
            f"{min(have, MAX_TERMS * BYTES_PER_TERM) / 2**30:.3g} GiB): lower the memory K or the degree")


def stationary_polynomial(problem: PolynomialOCP, memory: int | None = None, degree: int | None = None,
                          settings: Settings | None = None) -> PolynomialStationary:
    """The optimal stationary chaos of a :class:`~stochtp.PolynomialOCP` at memory ``K``.

    One NLP over the coefficients ``(X, U)`` on the memory-``K`` basis: ``X`` is a fixed point of
    the step pattern of the Galerkin transcription, the expected stage cost is minimised and the
    chance constraints are tightened as in the OCP (see the module docstring).  Solved by IPOPT
    from ``X`` equal to the mean of ``X0`` and ``U = 0``.

    Parameters
    ----------
    problem : PolynomialOCP
    memory : int, optional
        ``K``, the number of noise steps the basis keeps; the problem's ``memory`` by default
        (one of them is needed).
    degree : int, optional
        The total-degree cap; the problem's ``degree`` by default.
    settings : Settings, optional
        IPOPT options (``ipopt``, ``ipopt_chance``) and CasADi options; IPOPT's ``print_level``
        is 0 unless given.

    Returns
    -------
    PolynomialStationary

    Raises
    ------
    ProblemError
        ``problem`` not a PolynomialOCP, a bad ``memory`` or ``degree``, or a basis too large.
    SolveError
        IPOPT fails (its ``status``); :class:`~stochtp.InfeasibleError` when it reports the
        constraints infeasible.

    Examples
    --------
    ``x⁺ = 2x + u + w``, ``ℓ = x² + u²``, ``W ~ N(0, 0.5²)``: at ``K = 1`` the fixed point is
    ``X = W(−1)`` with ``U = 0`` (``U``'s response to ``W(−1)`` would act on the dropped lag only), so
    the cost is ``Var(W)``; as ``K`` grows it rises to the stationary LQ value.

    >>> import stochtp as st
    >>> p = st.PolynomialOCP(lambda x, u, w, th: 2 * x + u + w, x0=st.Normal(0, 1), w=st.Normal(0, 0.5),
    ...                      stage_cost=lambda x, u: x[0] ** 2 + u[0] ** 2, degree=1)
    >>> s = st.stationary(p, memory=1)
    >>> round(s.cost, 8)  # K = 1: E[X²] = Var(W) = 0.25, U = 0
    0.25
    """
    if not isinstance(problem, PolynomialOCP):
        raise ProblemError(f"problem: expected a st.PolynomialOCP, got {type(problem).__name__}")
    if memory is None and problem.memory is None:
        raise ProblemError("memory: the stationary problem needs a memory cap K (give memory=K, or build the "
                           "PolynomialOCP with memory=K)")
    K = _cap(memory, problem.memory, "memory")
    d = _cap(degree, problem.degree, "degree", MAX_DEGREE)
    P = _with_cap(problem, K, d)

    import casadi as ca

    from ..transcribe.galerkin import GalerkinTranscription

    settings = resolve_settings(settings)
    t0 = time.perf_counter()
    _check_size(P, K, settings.memory_fraction)
    # horizon K + 1: step K is the first with the full pattern (K, K), the map onto itself
    T = GalerkinTranscription(P, K + 1, settings=settings, build=False)
    B = T.basis(K)
    L = len(B)
    nx, nu = P.n * L, P.m * L
    xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    G = T.stage_block(K)[0](xs, us)  # [−F(x, u); chance entries]
    keep, lb, ub = T._chance_selection(K)
    g = ca.vertcat(xs + G[:nx], G[nx + np.array(keep, dtype=int)] if keep else ca.SX(0, 1))
    lbg = np.concatenate([np.zeros(nx), np.asarray(lb, dtype=float)])
    ubg = np.concatenate([np.zeros(nx), np.asarray(ub, dtype=float)])
    cost = T.stage(K)(xs, us)
    ip = {"print_level": 0, "sb": "yes", **settings.ipopt}
    if P.chance_rows:
        ip = {**settings.ipopt_chance, **ip}
    solver = ca.nlpsol("stochtp_galerkin_stationary", "ipopt", {"x": ca.vertcat(xs, us), "f": cost, "g": g},
                       {"print_time": False, "ipopt": ip, **settings.casadi})
    build_s = time.perf_counter() - t0

    z0 = np.zeros(nx + nu)
    z0[np.arange(P.n) * L] = P.x0.mean  # the constant coefficient of each state: the mean of X0
    t1 = time.perf_counter()

    def attempt(status, iters, outcome, message=""):
        return Attempt("galerkin_stationary", status, int(iters or 0), time.perf_counter() - t0, outcome, message)

    try:
        out = solver(x0=z0, lbg=lbg, ubg=ubg)
    except RuntimeError as exc:
        message = f"the stationary Galerkin NLP at memory K = {K} failed inside the solver: {exc}"
        raise SolveError(message, status="solver_exception",
                         attempts=[attempt("solver_exception", 0, "failed", message)]) from exc
    solve_s = time.perf_counter() - t1
    st_ = solver.stats()
    status = st_.get("return_status", "unknown")
    iters = int(st_.get("iter_count", 0) or 0)
    error = classify_status(status)
    if error is not None:
        message = (f"the stationary Galerkin NLP at memory K = {K}, degree {d} failed: IPOPT returned "
                   f"{status!r} after {iters} iterations")
        outcome = "infeasible_claim" if "Infeasible" in status else "failed"
        raise error(message, status=status, iterations=iters, attempts=[attempt(status, iters, outcome, message)])
    z = np.asarray(out["x"]).ravel()
    if not np.all(np.isfinite(z)):
        message = f"the stationary Galerkin NLP at memory K = {K} returned non-finite coefficients"
        raise SolveError(message, status="non_finite", iterations=iters,
                         attempts=[attempt("non_finite", iters, "failed", message)])
    X, U = z[:nx].reshape(P.n, L), z[nx:].reshape(P.m, L)
    trunc = T.dropped(K, X, U)
    stats = SolverStats.from_mapping(
        {"method": "galerkin_stationary", "solver_status": status, "iterations": iters, "build_s": build_s,
         "solve_s": solve_s, "variables": nx + nu, "basis_size": L, "objective": float(out["f"]),
         "fixed_point_residual": float(np.max(np.abs(np.asarray(out["g"]).ravel()[:nx]), initial=0.0)),
         "attempts": [attempt(status, iters, "accepted").as_dict()]})
    return PolynomialStationary(P, K, d, X, U, B, float(T.stage(K)(X.ravel(), U.ravel())), trunc, status, stats)
