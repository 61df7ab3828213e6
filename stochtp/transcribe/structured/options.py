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
    the method's constants.  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    tol : float
        The relative infeasibility the method iterates to (and a tenth of ``gap_tol`` on the gap).
    gap_tol : float
        The largest duality gap, relative to ``max(1, |cost|)``, of an answer accepted.
    max_iter : int
        The iteration limit of a run.
    stall : int
        Iterations without progress before a run stops (status ``InsufficientProgress``).
    line_search : bool
        Whether a run backtracks on the residual norm (``False``: full Newton steps).
    retry_line_search : bool
        Whether a first run that does not converge is followed by a second one, from its least
        infeasible iterate, with backtracking.
    backtracks : int
        The most halvings of a step in the line search.
    neighbourhood : float
        The line search's neighbourhood: how far the residual-to-gap ratio may grow over that of
        its start.
    apex_switch : float
        An input output whose weight exceeds this share of its curvature is iterated in ``1/ν``
        (the apex of its cone).
    initial_weight : float
        The initial weights, times each output's natural scale.
    max_outputs : int
        The most constrained outputs (rows × steps) the method takes on (status ``TooLarge`` above).
    max_seconds : float
        The wall time after which it stops (status ``TimeLimit``); ``math.inf`` for none.
    forgotten : float, default 1e-3
        Relative size below which the closed loop has forgotten an output: its column of the Green's
        matrices is dropped from the earlier steps.  Only the Newton steps use them (their Jacobians
        are then accurate to about this much); the residuals, the convergence test and the
        certificate are exact.  The variance Jacobian's columns are dropped at its square root (its
        terms are products of two propagations:
        :meth:`~stochtp.transcribe.structured.StructuredProblem._green`).
    forgotten_early : float, default 1e-2
        The truncation of the first run's Newton steps while the iterate's relative infeasibility is
        above ``early_infeasibility`` (its first iterations, whose steps the slacks block): narrower
        bands.
    early_infeasibility : float, default 1e-2
        The relative infeasibility above which ``forgotten_early`` applies.
    band_fraction : float, default 0.3
        The Newton system is factored as a band matrix (LAPACK's ``gbtrf``) where its half-bandwidth
        is below this fraction of its order, else densely (``getrf``).
    start_std_factor : float, default 1.05
        The start's std bounds: this factor times the unconstrained stds, plus ``start_std_offset``
        times one plus the largest of them.
    start_std_offset : float, default 1e-6
        The offset of the start's std bounds (see ``start_std_factor``).
    min_cone_slack : float, default 1e-2
        The least cone slack ``w = t² − v``, as a fraction of ``t²`` (the start keeps it positive).
    slack_floor : float, default 0.1
        The least start slack ``z`` of the mean's constraints: ``slack_floor`` times the mean start
        slack, the latter at least ``min_slack_scale``.
    min_slack_scale : float, default 1e-3
        The least mean start slack (see ``slack_floor``).
    start_weight : float, default 1e-2
        The small weights of the first pass, ``start_weight · λ/(2t)``, at least
        ``min_start_weight``, that measure each input's curvature.
    min_start_weight : float, default 1e-8
        The least weight of the first pass (see ``start_weight``).
    min_multiplier_fraction : float, default 1e-3
        The least start multiplier, as a fraction of the largest (itself at least
        ``min_multiplier``).
    min_multiplier : float, default 1e-12
        The least largest start multiplier (see ``min_multiplier_fraction``).
    no_weight : float, default 1e-300
        The weight of an output whose spread no weight moves (kept positive for the divisions; never
        updated).
    certify_below : float, default 10.0
        The certificate (a dual bound) is evaluated where the infeasibility is below this many
        ``tol``.
    gap_share : float, default 0.1
        The share of ``gap_tol`` the iteration drives the certified duality gap to (the rest is the
        a-posteriori check's margin).
    progress : float, default 0.99
        A run counts progress where its least infeasibility, gap or residual falls below this
        fraction of the previous least.
    stalled_accept : float, default 10.0
        A run that stalls with its best iterate within this many times its tolerances returns that
        iterate (what the check and the certificate accept).
    gap_floor : float, default 1e-3
        The complementarity gap is not driven below this fraction of what the certificate needs
        (``gap_share·gap_tol·max(1, |cost|)`` spread over the complementarity pairs, the start's
        cost): where the gap collapses ahead of the residuals the Newton systems lose the accuracy
        that reduces them.  Not in the apex rung.
    centring_power : int, default 3
        Mehrotra's centring ``σ = (gap_aff / gap)^centring_power``.
    short_step : float, default 0.1
        After a step shorter than ``short_step`` the next centring is at least
        ``short_step_centring``.
    short_step_centring : float, default 0.5
        The least centring after a short step (see ``short_step``).
    to_boundary : float, default 0.99
        The fraction of the step to the boundary of the cones taken.
    armijo : float, default 1e-4
        The line search's sufficient decrease (Armijo) of the residual norm, per unit step.
    backtrack : float, default 0.5
        The line search's step reduction per backtrack.
    apex_weight : float, default 1e8
        The weight, relative to its curvature, that holds an input output at the apex of its cone
        (the apex rung): its std is then ~1e-8 of its unweighted size.
    apex_guess : float, default 0.5
        An input output whose weight is above this fraction of its curvature at a failed run's best
        iterate is taken to be at the apex of its cone by the apex rung.
    apex_rounds : int, default 4
        Rounds of the apex rung (each releases the outputs whose dual pair shows a nonzero optimal
        spread).
    release_tol : float, default 1e-6
        A held output is released where the dual pair it needs exceeds what its multipliers give by
        more than this relative amount.
    polish_margin : float, default 3e-9
        The mean's QP with the stds fixed moves its bounds inside by this fraction of each row's
        size (more than Clarabel's tolerance).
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
    forgotten: float = 1e-3
    forgotten_early: float = 1e-2
    early_infeasibility: float = 1e-2
    band_fraction: float = 0.3

    # -- the start ---------------------------------------------------------------------------------
    start_std_factor: float = 1.05
    start_std_offset: float = 1e-6
    min_cone_slack: float = 1e-2
    slack_floor: float = 0.1
    min_slack_scale: float = 1e-3
    start_weight: float = 1e-2
    min_start_weight: float = 1e-8
    min_multiplier_fraction: float = 1e-3
    min_multiplier: float = 1e-12
    no_weight: float = 1e-300

    # -- the convergence test ---------------------------------------------------------------------------
    certify_below: float = 10.0
    gap_share: float = 0.1
    progress: float = 0.99
    stalled_accept: float = 10.0
    gap_floor: float = 1e-3

    # -- the step -----------------------------------------------------------------------------------
    centring_power: int = 3
    short_step: float = 0.1
    short_step_centring: float = 0.5
    to_boundary: float = 0.99
    armijo: float = 1e-4
    backtrack: float = 0.5

    # -- the apex of an input's cone ---------------------------------------------------------------------
    apex_weight: float = 1e8
    apex_guess: float = 0.5
    apex_rounds: int = 4
    release_tol: float = 1e-6

    # -- the polish --------------------------------------------------------------------------------
    polish_margin: float = 3e-9

    @classmethod
    def from_settings(cls, settings: Settings | None = None) -> StructuredTuning:
        """Build the options of ``settings`` with the method's constants.

        The one place that reads ``settings.structured``.

        Parameters
        ----------
        settings : Settings, optional
            The settings whose ``structured`` options are read (default ``Settings()``).

        Returns
        -------
        StructuredTuning
            The user's options of ``settings``, the constants at their defaults.
        """
        options = resolve_settings(settings).structured
        return cls(**{key: kind(getattr(options, key)) for key, kind in _FROM_SETTINGS.items()})

    def replace(self, **changes) -> StructuredTuning:
        """Return a copy with some fields changed (the options themselves are frozen).

        Parameters
        ----------
        **changes
            New values of fields, by name.

        Returns
        -------
        StructuredTuning
            The copy, the other fields those of these options.
        """
        return dataclasses.replace(self, **changes)

