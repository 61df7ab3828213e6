"""Checks made around every solve: infeasibility that the data already decide, and the
a-posteriori verification of a returned solution."""

from __future__ import annotations

import os

import numpy as np
from scipy.special import ndtr

from .errors import InfeasibleError, ProblemError, SolveError
from .lifting import Lifting
from .problem import StochasticLQ
from .scaling import choose_factors
from .settings import DEFAULT_SETTINGS, Settings, resolve_settings

__all__ = ["check_data_feasibility", "check_memory", "check_parallel_feasibility", "check_solve_options",
           "verify", "verify_feedback", "problem_scale", "basis_size"]


def basis_size(problem: StochasticLQ, N: int) -> int:
    """Count the functions ``L`` of the causal joint basis of horizon ``N``, without building it.

    Parameters
    ----------
    problem : StochasticLQ
        The problem: the germs of its initial state and of its noise at each step.
    N : int
        The horizon.

    Returns
    -------
    int
        ``1 +`` the degrees of the germs of ``X0`` and of ``W(0), …, W(N-1)``.
    """
    L = 1 + sum(g.degree for g in problem.x0.germs)
    if problem.iid:
        return L + N * sum(g.degree for g in problem.noise(0).germs)
    return L + sum(sum(g.degree for g in problem.noise(j).germs) for j in range(N))


def _physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not a POSIX system: assume a small machine
        return 8.0 * 2 ** 30


def check_memory(problem: StochasticLQ, N: int, fraction: float | None = None) -> None:
    """Refuse a horizon whose coefficient arrays would not fit in memory.

    The arrays ``X (N+1, n, L)`` and ``U (N, m, L)`` of horizon ``N`` may take at most ``fraction``
    of physical memory.  Their size grows like ``N²``: at ``N = 10⁵`` a two-state problem needs
    about 240 GB.

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    N : int
        The horizon.
    fraction : float, optional
        The share of physical memory the arrays may take; ``Settings.memory_fraction`` by default.

    Raises
    ------
    ProblemError
        The arrays would take more than that.
    """
    fraction = DEFAULT_SETTINGS.memory_fraction if fraction is None else fraction
    L = basis_size(problem, N)
    need = 8.0 * L * ((N + 1) * problem.n + N * problem.m)
    have = fraction * _physical_memory()
    if need > have:
        raise ProblemError(
            f"N: horizon N = {N} needs {need / 2 ** 30:.3g} GiB for its PCE coefficient arrays (basis of "
            f"L = {L} functions, (N+1)·n·L + N·m·L numbers), more than {fraction:.0%} of this machine's "
            f"{_physical_memory() / 2 ** 30:.3g} GiB; choose a shorter horizon")


def _violation(row, mean, std):
    """How far ``mean ± λ·std`` lies outside the bounds (≤ 0 when it is inside)."""
    return max(-row.margin(side, mean, std) for side, _ in row.sides)


def check_data_feasibility(problem: StochasticLQ, lifting: Lifting, x0_mean: np.ndarray | None = None,
                           tol: float | None = None, *, settings: Settings | None = None) -> None:
    """Raise :class:`InfeasibleError` when the data alone violate a tightened constraint.

    * at ``k = 0`` a state constraint sees only ``X0``, which no input changes;
    * at ``k ≥ 1`` the noise born at that step enters ``c'X(k)`` with a variance that no
      causal input can cancel; if ``λ·std`` of it exceeds half the width of a two-sided
      constraint, no mean can fit.

    ``tol`` (relative to each row's scale) is, unless given, ``settings.check.feasibility_tol``
    (``1e-9`` by default); the same
    tolerance is passed to :func:`check_parallel_feasibility`.

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    lifting : Lifting
        The causal basis of the horizon (:class:`~stochtp.lifting.Lifting`): the initial
        coefficients and the birth step of each germ.
    x0_mean : numpy.ndarray, optional
        The mean of the initial state, when it differs from the problem's (a closed-loop step);
        the lifting's by default.
    tol : float, optional
        The tolerance relative to each row's scale.
    settings : Settings, optional
        Where ``tol`` is read from when it is not given.

    Raises
    ------
    InfeasibleError
        With status ``"infeasible_initial"``, ``"infeasible_noise"`` or
        ``"infeasible_constraints"`` (from :func:`check_parallel_feasibility`).
    """
    tol = resolve_settings(settings).check.feasibility_tol if tol is None else tol
    N = lifting.N
    mean0 = lifting.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
    x0_coef = lifting.initial[:, 1:lifting.alive(0)]
    for row in problem.chance_rows:
        if not row.involves_input:
            std = float(np.sqrt(np.sum((row.c @ x0_coef) ** 2)))
            v = _violation(row, float(row.c @ mean0), std)
            if v > tol * row.scale:
                raise InfeasibleError(
                    f"chance constraint {row.index} ({row.label}) is violated at k = 0 by the initial "
                    f"distribution alone: mean {row.c @ mean0:.6g}, std {std:.6g}, λ = {row.tightening:.6g}",
                    status="infeasible_initial", horizon=N)
            if row.two_sided:
                # the std of c'X(k) that the noise born at step k alone gives, for every k at once
                fresh = np.bincount(lifting.birth, weights=(row.c @ lifting.initial) ** 2, minlength=N + 1)
                too_wide = np.flatnonzero(2 * row.tightening * np.sqrt(fresh[1:N + 1])
                                          > (row.upper - row.lower) * (1 + tol))
                if too_wide.size:
                    k = int(too_wide[0]) + 1
                    std_k = float(np.sqrt(fresh[k]))
                    raise InfeasibleError(
                        f"chance constraint {row.index} ({row.label}) cannot hold at k = {k}: the noise "
                        f"entering at that step alone has std {std_k:.6g}, and λ·std exceeds half the "
                        f"width {(row.upper - row.lower) / 2:.6g}", status="infeasible_noise", horizon=N)
    check_parallel_feasibility(problem, lifting, tol)


def _parallel_groups(problem: StochasticLQ) -> list[list[tuple]]:
    """Chance rows on the same output direction, as ``(row, sign, norm)`` with
    ``output = sign · norm · v`` for the group's unit direction ``v``."""
    groups: list[tuple[np.ndarray, list]] = []
    for row in problem.chance_rows:
        vec = np.concatenate([row.c, row.d])
        norm = float(np.linalg.norm(vec))
        unit = vec / norm
        sign = 1.0 if unit[np.flatnonzero(unit)[0]] > 0 else -1.0
        unit = sign * unit
        for key, members in groups:
            if np.allclose(key, unit, rtol=0, atol=1e-12):
                members.append((row, sign, norm))
                break
        else:
            groups.append((unit, [(row, sign, norm)]))
    return [members for _, members in groups if len(members) > 1]


def _interval(row, sign, norm):
    """The bounds of a row expressed on the group's unit output ``v`` (``v = sign·y/norm``)."""
    lo = None if row.lower is None else row.lower / norm
    hi = None if row.upper is None else row.upper / norm
    return (lo, hi) if sign > 0 else (None if hi is None else -hi, None if lo is None else -lo)


def check_parallel_feasibility(problem: StochasticLQ, lifting: Lifting, tol: float | None = None, *,
                               settings: Settings | None = None) -> None:
    """Raise :class:`InfeasibleError` when chance constraints on the same output contradict
    each other: the mean must lie in ``[max(lower_i + λ_i σ), min(upper_j − λ_j σ)]`` where
    ``σ`` is the std that no causal input can remove (the fresh noise of a state-only output).

    They contradict when that interval is empty by more than ``tol`` times the size of its ends;
    ``tol`` is, unless given, ``settings.check.feasibility_tol`` (``1e-9`` by default).

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    lifting : Lifting
        The causal basis of the horizon (:class:`~stochtp.lifting.Lifting`): the initial
        coefficients and the birth step of each germ.
    tol : float, optional
        The tolerance relative to the size of the interval's ends.
    settings : Settings, optional
        Where ``tol`` is read from when it is not given.

    Raises
    ------
    InfeasibleError
        With status ``"infeasible_constraints"``.
    """
    tol = resolve_settings(settings).check.feasibility_tol if tol is None else tol
    N = lifting.N
    for members in _parallel_groups(problem):
        rows = [r for r, _, _ in members]
        state_only = not any(r.involves_input for r in rows)
        steps = range(1, N + 1) if state_only else range(0, N)
        direction = np.concatenate([rows[0].c, rows[0].d]) * members[0][1] / members[0][2]
        c_unit = direction[:problem.n]
        for k in steps:
            sigma = 0.0
            if state_only:
                fresh = lifting.birth == k
                sigma = float(np.sqrt(np.sum((c_unit @ lifting.initial[:, fresh]) ** 2)))
            lows, highs = [], []
            for row, sign, norm in members:
                lo, hi = _interval(row, sign, norm)
                lam = row.tightening
                if lo is not None:
                    lows.append((lo + lam * sigma, row))
                if hi is not None:
                    highs.append((hi - lam * sigma, row))
            if not lows or not highs:
                continue
            lo_v, lo_row = max(lows, key=lambda t: t[0])
            hi_v, hi_row = min(highs, key=lambda t: t[0])
            if lo_row is hi_row:
                continue  # a single two-sided row: covered by check_data_feasibility
            scale = max(1e-300, abs(lo_v), abs(hi_v))
            if lo_v - hi_v > tol * scale:
                raise InfeasibleError(
                    f"chance constraints {lo_row.index} ({lo_row.label}) and {hi_row.index} ({hi_row.label}) "
                    f"contradict each other at k = {k}: the mean would have to lie in [{lo_v:.6g}, {hi_v:.6g}]"
                    + (f" (the noise entering at that step has std {sigma:.6g})" if sigma > 0 else ""),
                    status="infeasible_constraints", horizon=N)


def check_solve_options(warm_start, check, scaling) -> None:
    """Check the types of the options of :func:`stochtp.solve`.

    Parameters
    ----------
    warm_start : dict or None
        A solution's ``stats['warm']``: the keys ``'x'``, ``'lam_g'``, ``'lam_x'``, each a finite
        1-D numeric array.
    check : bool
        Must be ``True`` or ``False``.
    scaling : bool
        Must be ``True`` or ``False``.

    Raises
    ------
    ProblemError
        Naming the first option of the wrong kind.
    """
    if warm_start is not None:
        if not isinstance(warm_start, dict) or not {"x", "lam_g", "lam_x"} <= set(warm_start):
            raise ProblemError("warm_start: expected a dict with keys 'x', 'lam_g', 'lam_x' (a solution's "
                               f"stats['warm']), got {warm_start!r:.80}")
        for key in ("x", "lam_g", "lam_x"):
            arr = np.asarray(warm_start[key])
            if arr.dtype.kind not in "iuf" or arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise ProblemError(f"warm_start: {key!r} must be a finite 1-D numeric array")
    for name, value in (("check", check), ("scaling", scaling)):
        if not isinstance(value, (bool, np.bool_)):
            raise ProblemError(f"{name}: expected True or False, got {value!r}")


def violation_probability(rule: str, gap: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Bound ``P[side violated]`` as the tightening rule does.

    The output's mean lies ``gap`` inside its bound, with standard deviation ``std``.

    Parameters
    ----------
    rule : {"cantelli", "gaussian"}
        Cantelli's ``σ²/(σ² + gap²)`` or the normal tail ``1 − Φ(gap/σ)``.
    gap : numpy.ndarray
        How far the mean lies inside the bound (negative outside).
    std : numpy.ndarray
        The standard deviation of the output (broadcast with ``gap``).

    Returns
    -------
    numpy.ndarray
        The bound on the violation probability: 1 where ``gap ≤ 0 < σ`` (Cantelli) and 0 where
        ``σ = 0 ≤ gap``.
    """
    gap, std = np.asarray(gap, dtype=float), np.asarray(std, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        if rule == "gaussian":
            out = ndtr(-(gap / std))  # the normal tail P[Z > gap / std]
        else:
            out = np.where(gap > 0, std ** 2 / (std ** 2 + gap ** 2), 1.0)
    out = np.where(std > 0, out, np.where(gap >= 0, 0.0, 1.0))
    # a zero-std output exactly on (or within rounding of) its bound violates it with probability 0
    return np.where((std == 0) & (gap > -1e-12 * np.maximum(1.0, np.abs(gap))), 0.0, out)


def _relative(res: np.ndarray, scale: np.ndarray) -> float:
    """The largest ``res / scale`` (a nonzero residual on a zero scale is infinite)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(scale > 0, res / np.where(scale > 0, scale, 1.0), np.where(res > 0, np.inf, 0.0))
    return float(np.max(r, initial=0.0))


def _absmax(a: np.ndarray) -> np.ndarray:
    """The largest magnitude of each state (axis 1) over the steps and the basis."""
    return np.maximum(a.max(axis=(0, 2), initial=0.0), -a.min(axis=(0, 2), initial=0.0))


def problem_scale(problem: StochasticLQ, x_size: np.ndarray, u_size: np.ndarray,
                  settings: Settings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The scale of each state and input of a solution whose states and inputs have the largest
    magnitudes ``x_size`` ``(n,)`` and ``u_size`` ``(m,)``: the largest of them in the units of the
    problem's scaling (:func:`stochtp.scaling.choose_factors`, powers of two from the data, one
    for data of order one), mapped back to each variable's units.

    A state that the solution leaves at zero (one the inputs and the noise do not reach within the
    horizon) has round-off for its own size; its residuals are measured against this scale, the
    size of the problem's variables, not against that round-off.

    Parameters
    ----------
    problem : StochasticLQ
        The problem, whose data set the scaling.
    x_size : numpy.ndarray
        The largest magnitude of each state, ``(n,)``.
    u_size : numpy.ndarray
        The largest magnitude of each input, ``(m,)``.
    settings : Settings, optional
        The settings of the scaling; the defaults when omitted.

    Returns
    -------
    x_scale : numpy.ndarray
        The scale of each state, ``(n,)``.
    u_scale : numpy.ndarray
        The scale of each input, ``(m,)``.

    Examples
    --------
    >>> import numpy as np, stochtp as st
    >>> from stochtp.checks import problem_scale
    >>> p = st.StochasticLQ(np.eye(2), [[1.0], [0.0]], [[1.0], [0.0]], x0=[st.Normal(0, 1), st.Deterministic(0.0)],
    ...                     w=[st.Normal(0, 1)], R=1.0)
    >>> [v.tolist() for v in problem_scale(p, np.array([2.0, 1e-30]), np.array([0.5]))]
    [[2.0, 2.0], [2.0]]
    """
    sx, su, _ = choose_factors(problem, settings)
    largest = max(float(np.max(x_size / sx, initial=0.0)), float(np.max(u_size / su, initial=0.0)))
    return sx * largest, su * largest


def _dynamics_and_causality(P: StochasticLQ, lifting: Lifting, X: np.ndarray, U: np.ndarray,
                            settings: Settings | None = None, chunk: int = 32):
    """Relative dynamics and causality residuals, and the per-state scales of ``X`` and ``U``.

    The residual ``X(k+1) - A X(k) - B U(k) - E W(k)`` is formed a few steps at a time, so the
    temporaries stay small (at N = 1000 the coefficient arrays hold tens of MB); each state's
    residual is relative to the largest of its terms ``X(k+1)``, ``|A||X(k)|``, ``|B||U(k)|``,
    ``E W(k)`` over the trajectory, and at least to the problem's scale (:func:`problem_scale`).
    ``E W(k)`` is sparse: the noise mean on column 0 and each noise germ's column at its own step.
    """
    N = lifting.N
    n, m = P.n, P.m
    ew_mean = lifting.noise_mean @ P.E.T  # (N, n)
    noise = np.flatnonzero(lifting.time >= 0)
    ew_germs = (P.E @ lifting.noise_coef[:, noise]).T  # (germs, n)
    germ_step = lifting.time[noise]
    dyn, scale = np.zeros(n), np.maximum(np.abs(ew_mean).max(axis=0, initial=0.0),
                                         np.abs(ew_germs).max(axis=0, initial=0.0))
    x_size, u_size = _absmax(X[:1]), np.zeros(m)
    future_u = np.zeros(m)
    absA, absB = np.abs(P.A), np.abs(P.B)
    # causality: the basis functions are ordered by birth, so those not yet born at k are a tail
    alive = np.searchsorted(lifting.birth, np.arange(N + 1), side="right")
    future_x = np.abs(X[0, :, alive[0]:]).max(axis=1, initial=0.0)
    for k0 in range(0, N, chunk):
        k1 = min(k0 + chunk, N)
        Xn, Uc = X[k0 + 1:k1 + 1], U[k0:k1]
        AX = P.A @ X[k0:k1]  # broadcast matrix products over the steps (BLAS)
        BU = P.B @ Uc
        x_size = np.maximum(x_size, _absmax(Xn))
        u_size = np.maximum(u_size, _absmax(Uc))
        # the sizes of the terms of each row: |A||X(k)| and |B||U(k)| bound the sums' magnitudes
        terms = absA @ np.abs(X[k0:k1]).max(axis=2).T + absB @ np.abs(Uc).max(axis=2).T  # (n, steps)
        scale = np.maximum(scale, np.maximum(_absmax(Xn), terms.max(axis=1, initial=0.0)))
        r = Xn - AX
        r -= BU
        r[:, :, 0] -= ew_mean[k0:k1]
        here = (germ_step >= k0) & (germ_step < k1)
        r[germ_step[here] - k0, :, noise[here]] -= ew_germs[here]
        dyn = np.maximum(dyn, _absmax(r))
        for k in range(k0, k1):
            future_x = np.maximum(future_x, np.abs(X[k + 1, :, alive[k + 1]:]).max(axis=1, initial=0.0))
            future_u = np.maximum(future_u, np.abs(U[k, :, alive[k]:]).max(axis=1, initial=0.0))
    x_floor, u_floor = problem_scale(P, x_size, u_size, settings)
    x_scale, u_scale = np.maximum(x_size, x_floor), np.maximum(u_size, u_floor)
    return (_relative(dyn, np.maximum(scale, x_floor)) if N else 0.0, _relative(future_x, x_scale),
            _relative(future_u, u_scale), x_scale, u_scale)


def verify(problem: StochasticLQ, lifting: Lifting, X: np.ndarray, U: np.ndarray, *,
           x0_mean: np.ndarray | None = None, rtol: float | None = None, chance_rtol: float | None = None,
           prob_tol: float | None = None, status: str = "", iterations=None,
           settings: Settings | None = None) -> dict:
    """Check a solution a posteriori; raise :class:`SolveError` when it fails.

    The tolerances ``rtol``, ``chance_rtol`` and ``prob_tol`` are, unless given, those of
    ``settings.check`` (``1e-6``, ``1e-9``, ``5e-7``; a :class:`~stochtp.Settings`, the defaults when
    omitted).

    Checks, each relative to the magnitude of the quantities involved (so that the test
    means the same for states of size 1e-4 and 1e4), and never to less than the problem's scale
    (:func:`problem_scale`: the largest variable of the solution in the units of the problem's
    scaling), so that a state the solution leaves at zero is not judged against its own round-off:

    * the lifted dynamics residual of every state, relative to the largest of the terms
      ``X(k+1)``, ``|A||X(k)|``, ``|B||U(k)|``, ``E W(k)`` of that state over the trajectory;
    * the initial coefficients against the data;
    * causality: coefficients on germs not yet realised, relative to the variable's scale;
    * the tightened chance constraints ``mean ± λ·std`` against their bounds, relative to the
      largest of the bound, the mean and ``λ·std`` of that constraint (``chance_rtol``);
    * the probability each side promises: the violation probability that the constraint's rule
      bounds (Cantelli's ``σ²/(σ² + gap²)``, distribution-free, or the normal tail for
      ``rule="gaussian"``) at most the side's risk plus ``prob_tol`` (both sides of a two-sided
      constraint together within ``1e-6``), for the bound moved out by the tolerance of the test
      above.  Where the optimum sits at the apex of a cone (mean
      on the bound, std near zero), a point a hair outside the bound promises almost nothing
      (probability ½) although ``mean ± λ·std`` is within any absolute tolerance; this test
      refuses it.

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    lifting : Lifting
        The causal basis of the horizon (:class:`~stochtp.lifting.Lifting`): the initial
        coefficients and the birth step of each germ.
    X : numpy.ndarray
        The state coefficients ``(N+1, n, L)``.
    U : numpy.ndarray
        The input coefficients ``(N, m, L)``.
    x0_mean : numpy.ndarray, optional
        The mean of the initial state the solution was solved from, when it differs from the
        lifting's.
    rtol : float, optional
        The tolerance of the dynamics, initial and causality residuals.
    chance_rtol : float, optional
        The tolerance of the tightened chance constraints.
    prob_tol : float, optional
        The tolerance of the probabilities the constraints promise.
    status : str
        The solver's status, quoted in the error's message.
    iterations : int, optional
        The solver's iterations, kept on the error.
    settings : Settings, optional
        Where the tolerances not given are read from.

    Returns
    -------
    dict
        The residuals: ``dynamics_residual``, ``initial_residual``, ``causality_residual``,
        ``chance_violation``, ``probability_shortfall``.

    Raises
    ------
    SolveError
        With status ``"check_failed"`` when a residual exceeds its tolerance (``error.failed``
        names them, ``error.report`` holds the residuals).
    ProblemError
        ``X`` or ``U`` is not of the shape of the horizon and basis.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.checks import verify
    >>> sol = st.solve(st.examples.scalar_noise(), 5)
    >>> verify(sol.problem, sol.lifting, sol.X, sol.U)["dynamics_residual"] < 1e-12
    True
    """
    P, N = problem, lifting.N
    s = resolve_settings(settings)
    rtol = s.check.rtol if rtol is None else rtol
    chance_rtol = s.check.chance_rtol if chance_rtol is None else chance_rtol
    prob_tol = s.check.prob_tol if prob_tol is None else prob_tol
    X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
    if X.shape != (N + 1, P.n, lifting.L) or U.shape != (N, P.m, lifting.L):
        raise ProblemError(f"X, U: expected shapes {(N + 1, P.n, lifting.L)} and {(N, P.m, lifting.L)}, "
                           f"got {X.shape} and {U.shape}")
    dyn_res, caus_x, caus_u, x_scale, _ = _dynamics_and_causality(P, lifting, X, U, s)
    expected0 = lifting.initial[:, :lifting.alive(0)].copy()
    if x0_mean is not None:
        expected0[:, 0] = x0_mean
    init_err = np.abs(X[0][:, :expected0.shape[1]] - expected0).max(axis=1)
    init_res = _relative(init_err, np.maximum(np.abs(expected0).max(axis=1), x_scale))
    def row_moments(row):
        steps = list(row.steps(N))
        y = (row.c @ X)[steps]  # (steps, L); the product first: no copy of X's steps
        if row.involves_input:
            y = y + (row.d @ U)[steps]
        return y[:, 0], np.sqrt(np.sum(y[:, 1:] ** 2, axis=1))

    sx, su = problem_scale(P, _absmax(X), _absmax(U), s)
    chance_res, prob_short = _chance_report(P, row_moments, chance_rtol, sx, su)
    report = {"dynamics_residual": dyn_res, "initial_residual": init_res,
              "causality_residual": max(caus_x, caus_u), "chance_violation": chance_res,
              "probability_shortfall": max(prob_short, 0.0)}
    tolerance = {"dynamics_residual": rtol, "initial_residual": rtol, "causality_residual": rtol,
                 "chance_violation": chance_rtol, "probability_shortfall": prob_tol}
    _raise_if_failed(report, tolerance, status, iterations, N)
    return report


def _chance_report(P: StochasticLQ, row_moments, chance_rtol: float, x_scale=None, u_scale=None) -> tuple[float, float]:
    """The largest tightened-constraint violation (relative) and probability shortfall over the
    chance rows, given ``row_moments(row) -> (mean, std)`` over the row's steps.

    A violation is relative to the largest of the bounds, the output's mean and ``λ·std``, and at
    least to the output's size at the problem's scale, ``|c|'x_scale + |d|'u_scale``
    (:func:`problem_scale`): an input pinned at a bound of zero has round-off for its mean and std."""
    chance_res, prob_short = 0.0, 0.0
    for row in P.chance_rows:
        mean, std = row_moments(row)
        floor = 0.0
        if x_scale is not None:
            floor = float(np.abs(row.c) @ x_scale + (np.abs(row.d) @ u_scale if u_scale is not None else 0.0))
        scale = max(max(abs(b) for _, b in row.sides), float(np.abs(mean).max()),
                    float(row.tightening * std.max()), floor)
        spread = row.tightening * std
        for side, b in row.sides:
            gap = (b - mean) if side == "upper" else (mean - b)  # ≥ 0 on the feasible side
            # the tightened constraint itself, mean ± λ·std inside the bound, in the output's units
            chance_res = max(chance_res, _relative(np.array([max((spread - gap).max(), 0.0)]), np.array([scale])))
            # the probability of the bound moved out by the tolerance of the test above: the rounding
            # of a cone's apex (std ~1e-13, mean 1e-10 past the bound) is not a violation
            slack = chance_rtol * scale
            prob_short = max(prob_short, float(np.max(violation_probability(row.rule, gap + slack, std),
                                                      initial=0.0)) - row.risk_per_side)
    return chance_res, prob_short


def verify_feedback(problem: StochasticLQ, lifting: Lifting, law, Sigma: np.ndarray, *,
                    x0_mean: np.ndarray | None = None, status: str = "", iterations=None,
                    settings: Settings | None = None) -> dict:
    """Check a policy in feedback form a posteriori, as :func:`verify` does, in ``O(N)``.

    The policy is a :class:`~stochtp.transcribe.feedback.FeedbackLaw` and its covariances ``Sigma``.

    The fluctuations of such a policy satisfy the lifted dynamics and causality by construction
    (every germ enters at its birth and moves through ``A − B K(k)``), so those residuals are the
    mean's: its dynamics ``x̄(k+1) = A x̄ + B ū + E w̄(k)`` and its initial value, each state's
    relative to the largest of its terms and at least to the problem's scale (:func:`problem_scale`
    of the means' and standard deviations' magnitudes).  The chance
    constraints and the probabilities they promise are checked as by :func:`verify`, from the
    means and standard deviations of the constrained outputs.

    Parameters
    ----------
    problem : StochasticLQ
        The problem.
    lifting : Lifting
        The causal basis of the horizon (:class:`~stochtp.lifting.Lifting`): the initial
        coefficients and the birth step of each germ.
    law : FeedbackLaw
        The policy: its mean trajectories ``x_mean``, ``u_mean`` and its gains ``K``.
    Sigma : numpy.ndarray
        The state covariances of the closed loop, ``(N+1, n, n)``.
    x0_mean : numpy.ndarray, optional
        The mean of the initial state the policy was computed from, when it differs from the
        lifting's.
    status : str
        The solver's status, quoted in the error's message.
    iterations : int, optional
        The solver's iterations, kept on the error.
    settings : Settings, optional
        Where the tolerances are read from; the defaults when omitted.

    Returns
    -------
    dict
        The residuals, under the names of :func:`verify` (``causality_residual`` is 0).

    Raises
    ------
    SolveError
        With status ``"check_failed"`` when a residual exceeds its tolerance.
    """
    P, N = problem, lifting.N
    s = resolve_settings(settings)
    x, u = law.x_mean, law.u_mean
    dist = lifting.noise_mean @ P.E.T
    Ax, Bu = x[:-1] @ P.A.T, u @ P.B.T
    res = x[1:] - Ax - Bu - dist
    terms = np.abs(x[:-1]) @ np.abs(P.A).T + np.abs(u) @ np.abs(P.B).T
    size = np.maximum.reduce([np.abs(x[1:]), terms, np.abs(dist)]).max(axis=0, initial=0.0)
    x_size = np.maximum(np.abs(x).max(axis=0), np.sqrt(np.max(np.diagonal(Sigma, axis1=1, axis2=2), axis=0)))
    u_var = np.einsum("kmn,knl,kml->km", law.K, Sigma[:-1], law.K)  # diag K Σ K'
    u_size = np.maximum(np.abs(u).max(axis=0, initial=0.0), np.sqrt(np.maximum(u_var, 0.0)).max(axis=0, initial=0.0))
    sx, su = problem_scale(P, x_size, u_size, s)
    x_scale = np.maximum(x_size, sx)
    dyn_res = _relative(np.abs(res).max(axis=0, initial=0.0), np.maximum(size, x_scale))
    expected0 = lifting.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
    init_res = _relative(np.abs(x[0] - expected0), np.maximum(np.abs(expected0), x_scale))
    chance_res, prob_short = _chance_report(
        P, lambda row: law.output_moments(Sigma, row.c, row.d, row.steps(N)), s.check.chance_rtol, sx, su)
    report = {"dynamics_residual": dyn_res, "initial_residual": init_res, "causality_residual": 0.0,
              "chance_violation": chance_res, "probability_shortfall": max(prob_short, 0.0)}
    tolerance = {"dynamics_residual": s.check.rtol, "initial_residual": s.check.rtol, "causality_residual": s.check.rtol,
                 "chance_violation": s.check.chance_rtol, "probability_shortfall": s.check.prob_tol}
    _raise_if_failed(report, tolerance, status, iterations, N)
    return report


def _raise_if_failed(report: dict, tolerance: dict, status: str, iterations, N: int) -> None:
    """The :class:`SolveError` (status ``check_failed``) of a report with residuals above their
    tolerances; ``error.failed`` names them and ``error.report`` holds the report."""
    failed = [k for k, v in report.items() if not v <= tolerance[k]]
    if failed:
        raise SolveError(f"the solver reported {status!r} but the solution fails the a-posteriori check "
                         f"({', '.join(f'{k} = {report[k]:.3g} > {tolerance[k]:g}' for k in failed)}; "
                         "residuals relative to the problem's scale)",
                         status="check_failed", iterations=iterations, horizon=N, failed=failed, report=report)
