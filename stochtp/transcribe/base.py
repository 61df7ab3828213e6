"""What every method shares: the raw result of a transcription and the solver defaults.

The dictionaries here are the defaults of the fields of :class:`stochtp.Settings`
(``ipopt``, ``ipopt_chance``, ``clarabel``); the transcriptions read their options from the
settings object they are given, not from these constants.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

import functools

import numpy as np

from ..errors import ProblemError

if TYPE_CHECKING:
    import clarabel

__all__ = ["RawSolution", "DEFAULT_IPOPT", "TIGHT_IPOPT", "DEFAULT_CLARABEL", "clarabel_names",
           "clarabel_settings", "cone_scale", "iteration_count"]

#: IPOPT options every NLP starts from: silent.
DEFAULT_IPOPT = {"print_level": 0, "sb": "yes"}

#: IPOPT options added where an NLP has chance constraints: a returned point must meet every
#: tightened constraint to 1e-9 of its scale (:func:`stochtp.checks.verify`), and IPOPT's default
#: relaxation of the bounds by 1e-8 and its tolerance of 1e-8 let the squared cone rows exceed
#: that; with these the optimum is within 1e-7 (relative) of the conic path's.
TIGHT_IPOPT = {"tol": 1e-10, "constr_viol_tol": 1e-10, "bound_relax_factor": 1e-12}

#: Clarabel settings every conic solve starts from: silent, and tolerances that put the
#: optimum within 1e-7 (relative) of the exact one (the defaults of 1e-8 leave ~1e-6 on
#: badly scaled problems; measured in ``benchmarks/bench_robust.py``).
DEFAULT_CLARABEL = {"verbose": False, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9,
                    "tol_ktratio": 1e-8, "max_iter": 200}


@functools.lru_cache(maxsize=1)
def clarabel_names() -> frozenset[str]:
    """The names of Clarabel's settings (the attributes of ``clarabel.DefaultSettings()``)."""
    import clarabel  # noqa: PLC0415  (only where a conic problem is set up)

    return frozenset(a for a in dir(clarabel.DefaultSettings()) if not a.startswith("_") and a != "default")


def __getattr__(name: str):
    if name == "CLARABEL_SETTINGS":  # the names of Clarabel's settings, read from Clarabel on first use
        return clarabel_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def clarabel_settings(options: Mapping[str, Any] | None, *, base: Mapping[str, Any] | None = DEFAULT_CLARABEL,
                      argname: str = "solver_options") -> clarabel.DefaultSettings:
    """Clarabel settings: Clarabel's defaults, then ``base`` (:data:`DEFAULT_CLARABEL` unless given;
    ``None`` for none), then ``options``.

    Raises :class:`~stochtp.ProblemError` naming ``argname`` and an unknown key (with the close
    matches among Clarabel's settings), or a value Clarabel refuses.
    """
    import clarabel  # noqa: PLC0415

    names = clarabel_names()
    settings = clarabel.DefaultSettings()
    for key, value in {**(base or {}), **(options or {})}.items():
        if key not in names:
            close = difflib.get_close_matches(str(key), sorted(names), n=3)
            hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
            raise ProblemError(f"{argname}: {key!r} is not a Clarabel setting{hint} (expected one of "
                               f"{sorted(names)})")
        try:
            setattr(settings, key, value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ProblemError(f"{argname}: Clarabel setting {key!r} cannot be {value!r} ({exc})") from None
    return settings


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


