"""The problems of the paper (Ou, Baumann, Grüne, Faulwasser) and of its follow-ups."""

from __future__ import annotations

from .distributions import Deterministic, Normal, Uniform
from .problem import Chance, StochasticLQ, Variance

__all__ = ["motivating", "scalar_noise", "cstr", "cstr_variance", "PAPER_HORIZONS"]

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
    """
    return StochasticLQ(2.0, 1.0, x0=[Deterministic(x0)], w=[Deterministic(0.0)], R=1.0,
                        chance=[Chance(state="x", lower=-2.0, upper=2.0, prob=0.8)],
                        state_names=["x"], input_names=["u"])


def scalar_noise(lower: float = -2.0, upper: float = 2.0, prob: float = 0.8) -> StochasticLQ:
    """Example 1: ``x+ = 2x + u + w``, ``x0 ~ U[0.6, 1.4]``, ``w ~ N(0, 0.5²)``,
    ``min Σ E[u²]`` s.t. ``P[lower ≤ x ≤ upper] ≥ prob`` (Cantelli, λ = 3 at 0.8)."""
    return StochasticLQ(2.0, 1.0, x0=[Uniform(0.6, 1.4)], w=[Normal(0.0, 0.5)], R=1.0,
                        chance=[Chance(state="x", lower=lower, upper=upper, prob=prob)],
                        state_names=["x"], input_names=["u"])


def cstr() -> StochasticLQ:
    """Example 2: the linearised CSTR, ``ℓ = E[xA + 0.1u² + 24xB - 0.5u]``, uniform noise on
    [-0.1, 0.1] per state, ``X0`` Gaussian with mean (0.5, 0.8) and std (0.05, 0.08)."""
    return StochasticLQ(_CSTR_A, _CSTR_B, x0=[Normal(0.5, 0.05), Normal(0.8, 0.08)],
                        w=[Uniform(-0.1, 0.1), Uniform(-0.1, 0.1)], R=[[0.1]], q=[1.0, 24.0], r=[-0.5],
                        state_names=["xA", "xB"], input_names=["u"])


def cstr_variance(gamma: float = 1e4) -> StochasticLQ:
    """Example 3: the CSTR with the variance penalty ``γ·V[xA]``."""
    return cstr().replace(variance=[Variance(state="xA", weight=gamma)])
