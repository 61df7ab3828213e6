"""What every method shares: the raw result of a transcription and the solver defaults."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RawSolution", "DEFAULT_IPOPT", "TIGHT_IPOPT", "cone_scale", "iteration_count"]

#: IPOPT options every NLP starts from: silent.
DEFAULT_IPOPT = {"print_level": 0, "sb": "yes"}

#: IPOPT options added where an NLP has chance constraints: a returned point must meet every
#: tightened constraint to 1e-9 of its scale (:func:`stochtp.checks.verify`), and IPOPT's default
#: relaxation of the bounds by 1e-8 and its tolerance of 1e-8 let the squared cone rows exceed
#: that; with these the optimum is within 1e-7 (relative) of the conic path's.
TIGHT_IPOPT = {"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 1e-12}


@dataclass
class RawSolution:
    """What a transcription returns: coefficient arrays and the solver's account."""

    X: np.ndarray  # (N+1, n, L)
    U: np.ndarray  # (N, m, L)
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


