"""What every method shares: the raw result of a transcription, IPOPT's iteration count and the
scale of a squared cone row."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RawSolution", "cone_scale", "iteration_count"]


@dataclass
class RawSolution:
    """What a transcription returns: coefficient arrays and the solver's account."""

    X: np.ndarray | None  # (N+1, n, L); None where ``feedback`` holds the answer
    U: np.ndarray | None  # (N, m, L)
    status: str
    iterations: int
    solve_s: float
    build_s: float
    objective: float | None = None
    warm: dict | None = None  # primal/dual point for warm starts
    gain_residual: float | None = None  # reduced NLP only: distance from the full optimum's gains
    runs: list | None = None  # the solver runs inside one method, in order (the reduced NLP's restarts)
    certificate: object | None = None  # conic only: a verified infeasibility certificate
    slack: np.ndarray | None = None  # softened conic only: the slack of every tightened cone side
    feedback: object | None = None  # closed-form and reduced paths: the FeedbackLaw (X, U built on demand)
    dual_bound: float | None = None  # structured path: a lower bound on the optimal cost (weak duality)


def iteration_count(stats: dict) -> int:
    """IPOPT's iteration count from a CasADi solver's ``stats()``; 0 where IPOPT stopped before
    its first iteration (e.g. ``Invalid_Option``: CasADi then reports an uninitialised count)."""
    if stats.get("return_status") in ("Invalid_Option", "Invalid_Problem_Definition"):
        return 0
    count = int(stats.get("iter_count", 0))
    return count if count >= 0 else 0


def cone_scale(bound):
    """The factor ``κ = 1 / max(|b|, 1)²`` of a squared cone row ``κ(λ²V − (b − E y)²) ≤ 0``, which
    keeps the row of order one for large bounds (works on scalars and arrays)."""
    return 1.0 / np.maximum(np.abs(bound), 1.0) ** 2


