"""Every number the structured interior-point method runs on, in one frozen struct.

The user's options come from ``Settings.structured`` (:meth:`StructuredTuning.from_settings` is the
one place that reads it); the rest are the method's own constants, each named here with what it means.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ...settings import Settings, resolve_settings

__all__ = ["StructuredTuning"]

#: The fields of :class:`StructuredTuning` read from ``Settings.structured`` (same names there), each
#: with its kind.
_FROM_SETTINGS = {"tol": float, "gap_tol": float, "max_iter": int, "stall": int, "line_search": bool,
                  "retry_line_search": bool, "backtracks": int, "neighbourhood": float, "apex_switch": float,
                  "initial_weight": float, "max_outputs": int, "max_seconds": float}


@dataclass(frozen=True)
class StructuredTuning:
    """The options and constants of ``method="structured"``.

    The first twelve fields are the user's (``Settings.structured``, documented there); the others are
    the method's constants.
    """

    # -- the user's options (Settings.structured) ------------------------------------------------------
    tol: float
    gap_tol: float
    max_iter: int
    stall: int
    line_search: bool
    retry_line_search: bool
    backtracks: int
    neighbourhood: float
    apex_switch: float
    initial_weight: float
    max_outputs: int
    max_seconds: float

    # -- the truncation of the Green's matrices ---------------------------------------------------------
    #: Relative size below which the closed loop has forgotten an output: its column of the Green's
    #: matrices is dropped from the earlier steps.  Only the Newton steps use them (their Jacobians are
    #: then accurate to about this much); the residuals, the convergence test and the certificate are
    #: exact.  The variance Jacobian's columns are dropped at its square root (its terms are products of
    #: two propagations: :meth:`~stochtp.transcribe.structured.StructuredProblem._green`).
    forgotten: float = 1e-3
    #: The truncation of the first run's Newton steps while the iterate's relative infeasibility is above
    #: ``early_infeasibility`` (its first iterations, whose steps the slacks block): narrower bands.
    forgotten_early: float = 1e-2
    early_infeasibility: float = 1e-2
    #: The Newton system is factored as a band matrix (LAPACK's ``gbtrf``) where its half-bandwidth is
    #: below this fraction of its order, else densely (``getrf``).
    band_fraction: float = 0.3

    # -- the start ---------------------------------------------------------------------------------
    #: The start's std bounds: this factor times the unconstrained stds, plus ``start_std_offset`` times
    #: one plus the largest of them.
    start_std_factor: float = 1.05
    start_std_offset: float = 1e-6
    #: The least cone slack ``w = t² − v``, as a fraction of ``t²`` (the start keeps it positive).
    min_cone_slack: float = 1e-2
    #: The least start slack ``z`` of the mean's constraints: ``slack_floor`` times the mean start slack,
    #: the latter at least ``min_slack_scale``.
    slack_floor: float = 0.1
    min_slack_scale: float = 1e-3
    #: The small weights of the first pass, ``start_weight · λ/(2t)``, at least ``min_start_weight``,
    #: that measure each input's curvature.
    start_weight: float = 1e-2
    min_start_weight: float = 1e-8
    #: The least start multiplier, as a fraction of the largest (itself at least ``min_multiplier``).
    min_multiplier_fraction: float = 1e-3
    min_multiplier: float = 1e-12
    #: The weight of an output whose spread no weight moves (kept positive for the divisions; never updated).
    no_weight: float = 1e-300

    # -- the convergence test ---------------------------------------------------------------------------
    #: The certificate (a dual bound) is evaluated where the infeasibility is below this many ``tol``.
    certify_below: float = 10.0
    #: The share of ``gap_tol`` the iteration drives the certified duality gap to (the rest is the
    #: a-posteriori check's margin).
    gap_share: float = 0.1
    #: A run counts progress where its least infeasibility, gap or residual falls below this fraction of
    #: the previous least.
    progress: float = 0.99
    #: A run that stalls with its best iterate within this many times its tolerances returns that
    #: iterate (what the check and the certificate accept).
    stalled_accept: float = 10.0
    #: The complementarity gap is not driven below this fraction of what the certificate needs
    #: (``gap_share·gap_tol·max(1, |cost|)`` spread over the complementarity pairs, the start's cost):
    #: where the gap collapses ahead of the residuals the Newton systems lose the accuracy that reduces
    #: them.  Not in the apex rung.
    gap_floor: float = 1e-3

    # -- the step -----------------------------------------------------------------------------------
    #: Mehrotra's centring ``σ = (gap_aff / gap)^centring_power``.
    centring_power: int = 3
    #: After a step shorter than ``short_step`` the next centring is at least ``short_step_centring``.
    short_step: float = 0.1
    short_step_centring: float = 0.5
    #: The fraction of the step to the boundary of the cones taken.
    to_boundary: float = 0.99
    #: The line search's sufficient decrease (Armijo) of the residual norm, per unit step.
    armijo: float = 1e-4
    #: The line search's step reduction per backtrack.
    backtrack: float = 0.5

    # -- the apex of an input's cone ---------------------------------------------------------------------
    #: The weight, relative to its curvature, that holds an input output at the apex of its cone (the
    #: apex rung): its std is then ~1e-8 of its unweighted size.
    apex_weight: float = 1e8
    #: An input output whose weight is above this fraction of its curvature at a failed run's best
    #: iterate is taken to be at the apex of its cone by the apex rung.
    apex_guess: float = 0.5
    #: Rounds of the apex rung (each releases the outputs whose dual pair shows a nonzero optimal spread).
    apex_rounds: int = 4
    #: A held output is released where the dual pair it needs exceeds what its multipliers give by more
    #: than this relative amount.
    release_tol: float = 1e-6

    # -- the polish --------------------------------------------------------------------------------
    #: The mean's QP with the stds fixed moves its bounds inside by this fraction of each row's size
    #: (more than Clarabel's tolerance).
    polish_margin: float = 3e-9

    @classmethod
    def from_settings(cls, settings: Settings | None = None) -> StructuredTuning:
        """The options of ``settings`` (default ``Settings()``) with the method's constants: the one place
        that reads ``settings.structured``."""
        options = resolve_settings(settings).structured
        return cls(**{key: kind(getattr(options, key)) for key, kind in _FROM_SETTINGS.items()})

    def replace(self, **changes) -> StructuredTuning:
        """A copy with ``changes``."""
        return dataclasses.replace(self, **changes)

