"""The problems of the paper (Ou, Baumann, Grüne, Faulwasser) and of its follow-ups."""

from __future__ import annotations

from .distributions import Chaos, Deterministic, Normal, Uniform
from .problem import Chance, StochasticLQ, Variance

__all__ = ["motivating", "scalar_noise", "cstr", "cstr_variance", "four_tank", "PAPER_HORIZONS", "FOUR_TANK_MPC"]

#: The horizons the paper sweeps, per example.
PAPER_HORIZONS: dict[str, tuple[int, ...]] = {
    "motivating": tuple(range(3, 25, 3)),
    "scalar_noise": tuple(range(3, 25, 3)),
    "cstr": tuple(range(10, 81, 10)),
    "cstr_variance": tuple(range(10, 81, 10)),
}

_CSTR_A = [[0.76, 0.0], [0.12, 0.88]]
_CSTR_B = [[0.005], [-0.005]]


def motivating(x0: float = 1.0) -> StochasticLQ:
    """The deterministic motivating example: ``x+ = 2x + u``, ``x ∈ [-2, 2]``, ``min Σ u²``.

    The state bound is a chance constraint on a deterministic state, i.e. a hard bound.

    Parameters
    ----------
    x0 : float
        The (deterministic) initial state.

    Returns
    -------
    StochasticLQ
        The problem, state ``x``, input ``u``.
    """
    return StochasticLQ(2.0, 1.0, x0=[Deterministic(x0)], w=[Deterministic(0.0)], R=1.0,
                        chance=[Chance(state="x", lower=-2.0, upper=2.0, prob=0.8)],
                        state_names=["x"], input_names=["u"])


def scalar_noise(lower: float = -2.0, upper: float = 2.0, prob: float = 0.8) -> StochasticLQ:
    """Example 1: ``x+ = 2x + u + w``, ``x0 ~ U[0.6, 1.4]``, ``w ~ N(0, 0.5²)``.

    The cost is ``min Σ E[u²]`` s.t. ``P[lower ≤ x ≤ upper] ≥ prob`` (Cantelli, λ = 3 at 0.8).

    Parameters
    ----------
    lower : float
        The lower bound of the state's chance constraint.
    upper : float
        Its upper bound.
    prob : float
        The probability the state must stay within ``[lower, upper]`` with, in (0, 1).

    Returns
    -------
    StochasticLQ
        The problem, state ``x``, input ``u``.
    """
    return StochasticLQ(2.0, 1.0, x0=[Uniform(0.6, 1.4)], w=[Normal(0.0, 0.5)], R=1.0,
                        chance=[Chance(state="x", lower=lower, upper=upper, prob=prob)],
                        state_names=["x"], input_names=["u"])


def cstr() -> StochasticLQ:
    """Example 2: the linearised CSTR, ``ℓ = E[xA + 0.1u² + 24xB - 0.5u]``.

    The noise is uniform on [-0.1, 0.1] per state, ``X0`` Gaussian with mean (0.5, 0.8) and std
    (0.05, 0.08).

    Returns
    -------
    StochasticLQ
        The problem, states ``xA, xB``, input ``u``.
    """
    return StochasticLQ(_CSTR_A, _CSTR_B, x0=[Normal(0.5, 0.05), Normal(0.8, 0.08)],
                        w=[Uniform(-0.1, 0.1), Uniform(-0.1, 0.1)], R=[[0.1]], q=[1.0, 24.0], r=[-0.5],
                        state_names=["xA", "xB"], input_names=["u"])


def cstr_variance(gamma: float = 1e4) -> StochasticLQ:
    """Example 3: the CSTR with the variance penalty ``γ·V[xA]``.

    Parameters
    ----------
    gamma : float
        The weight ``γ`` of the variance of ``xA`` in the stage cost.

    Returns
    -------
    StochasticLQ
        The problem of :func:`cstr` with that penalty.
    """
    return cstr().replace(variance=[Variance(state="xA", weight=gamma)])


# The four-tank system of PolyOCP.jl (Ou, Faulwasser et al.; examples/Tank.jl and test/mpc.jl of the
# OptCon/PolyOCP.jl repository, the package of arXiv 2511.19084): linearised and discretised dynamics.
_FOUR_TANK_A = [[0.921, 0.0, 0.041, 0.0],
                [0.0, 0.918, 0.0, 0.033],
                [0.0, 0.0, 0.924, 0.0],
                [0.0, 0.0, 0.0, 0.937]]
_FOUR_TANK_B = [[0.017, 0.001],
                [0.001, 0.023],
                [0.0, 0.061],
                [0.072, 0.0]]

#: The closed-loop experiment of PolyOCP.jl's four-tank example: horizon, closed-loop steps,
#: realisations, and the law of each run's initial state (``2·rand - 1``: uniform on [-1, 1]).
FOUR_TANK_MPC: dict = {"N": 10, "steps": 50, "runs": 1000, "x0": [Uniform(-1.0, 1.0)] * 4}


def four_tank(x0=(1.0, 1.0, 1.0, 1.0)) -> StochasticLQ:
    """The four-tank system of PolyOCP.jl: 4 levels, 2 pumps, non-Gaussian noise.

    ``X(k+1) = A X(k) + B U(k) + W(k)`` with i.i.d. components ``W_i = 0.05 (ξ + ξ²)``,
    ``ξ ~ N(0, 1)`` (orthonormal Hermite coefficients ``0.05·(1, 1, √2)``), stage cost
    ``E[x'(3I)x + u'(1e-4 I)u]``, terminal cost ``E[x'(3I)x]``, and the chance constraints
    ``P[x_i ≤ 2] ≥ 0.9`` and ``P[x_i ≥ -2] ≥ 0.9`` for the levels ``x1, x2`` (Cantelli, λ = 3).
    The initial state is deterministic, ``(1, 1, 1, 1)`` as in the open-loop example; the
    closed-loop experiment (:data:`FOUR_TANK_MPC`) draws it uniformly on ``[-1, 1]⁴`` per run.
    The horizon of the source is ``N = 10``.

    Parameters
    ----------
    x0 : sequence of 4 floats
        The (deterministic) initial levels.

    Returns
    -------
    StochasticLQ
        The problem, states ``x1, …, x4``, inputs ``u1, u2``.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.four_tank()
    >>> p.n, p.m, len(p.chance_rows), round(p.chance_rows[0].tightening, 12)
    (4, 2, 4, 3.0)
    """
    noise = Chaos("hermite", [0.05, 0.05, 0.05 * 2 ** 0.5])
    # PolyOCP.jl states each side as its own one-sided constraint, lbx = ([-2, -2, -Inf, -Inf], risk 0.1)
    # and ubx = ([2, 2, Inf, Inf], risk 0.1), i.e. P[x_i > -2] ≥ 0.9 and P[x_i < 2] ≥ 0.9, each with
    # γ = sqrt((1 - 0.1)/0.1) = 3.  Two one-sided st.Chance with prob = 0.9 say exactly that, and the
    # closed-loop violation frequencies are then reported per side against the source's risk 0.1.  (A
    # two-sided Chance with prob = 0.8 gives the same tightening λ = 3 but promises only the union bound.)
    chance = [Chance(state=name, **side, prob=0.9) for name in ("x1", "x2")
              for side in ({"lower": -2.0}, {"upper": 2.0})]
    Q = [[3.0 if i == j else 0.0 for j in range(4)] for i in range(4)]
    R = [[1e-4, 0.0], [0.0, 1e-4]]
    return StochasticLQ(_FOUR_TANK_A, _FOUR_TANK_B, x0=[Deterministic(float(v)) for v in x0], w=[noise] * 4,
                        Q=Q, R=R, Qf=Q, chance=chance, state_names=["x1", "x2", "x3", "x4"],
                        input_names=["u1", "u2"])


def _cstr_periodic_noise(k: int) -> list:
    """``U[-0.1, 0.1]`` per state at even steps, ``U[-0.2, 0.2]`` at odd steps."""
    half_width = 0.1 if k % 2 == 0 else 0.2
    return [Uniform(-half_width, half_width)] * 2


def cstr_periodic() -> StochasticLQ:
    """The CSTR of :func:`cstr` with periodic noise (period 2).

    ``W(k)`` is uniform on ``[-0.1, 0.1]`` per state at even ``k`` and on ``[-0.2, 0.2]`` at odd
    ``k``.  Its turnpike is the periodic orbit ``st.stationary(p, period=2)``.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.cstr_periodic()
    >>> p.iid, p.nw, [round(float(p.noise(k).covariance[0, 0]), 6) for k in range(3)]
    (False, 2, [0.003333, 0.013333, 0.003333])

    Returns
    -------
    StochasticLQ
        The problem, its noise a function of the step.
    """
    return cstr().replace(w=_cstr_periodic_noise)


__all__.append("cstr_periodic")
