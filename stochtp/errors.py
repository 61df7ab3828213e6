"""Typed errors and the one place for solver status constants.

Every failure of stochtp is one of these classes:

* :class:`ProblemError` (a :class:`ValueError`) for bad input, raised before any
  symbolic work and naming the argument and what was expected;
* :class:`SolveError` for a solve that did not return a verified optimum, with the
  solver's ``status``, its ``iterations`` and the ``horizon``;
* :class:`InfeasibleError` and :class:`UnboundedError`, its subclasses for the two
  outcomes that have a mathematical meaning.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ProblemError",
    "SolveError",
    "InfeasibleError",
    "UnboundedError",
    "Certificate",
    "SUCCESS_STATUSES",
    "INFEASIBLE_STATUSES",
    "UNBOUNDED_STATUSES",
    "classify_status",
]

#: Return statuses of IPOPT (as CasADi reports them) and Clarabel that count as a solved problem.
SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level", "Optimal", "optimal", "Solved"})
#: Statuses meaning that no feasible point exists.
INFEASIBLE_STATUSES = frozenset({"Infeasible_Problem_Detected", "infeasible", "Infeasible"})
#: Statuses meaning that the objective is unbounded below.
UNBOUNDED_STATUSES = frozenset({"Diverging_Iterates", "unbounded", "Unbounded"})


@dataclass(frozen=True)
class Certificate:
    """A verified primal infeasibility certificate, reduced to what a user acts on.

    It is the evidence of an :class:`InfeasibleError` raised by the conic path
    (``exc.certificate``).  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    constraint : int
        Index in ``problem.chance`` of the constraint the certificate weighs most.
    side : str
        ``"lower"`` or ``"upper"``.
    step : int
        The step ``k`` of that cone.
    weight : float
        Its share of the certificate's total weight (0..1).
    label : str
        The constraint's label.
    residual : float
        ``‖A'y‖∞ / ‖|A|'|y|‖∞``, the relative violation of the Farkas condition ``A'y = 0``.
    gap : float
        ``b'y / (‖b‖∞ ‖y‖₁)`` (< 0 for a certificate).
    """

    constraint: int
    side: str
    step: int
    weight: float
    label: str
    residual: float
    gap: float

    def __str__(self) -> str:
        return (f"{self.label}, {self.side} side at k = {self.step} ({100 * self.weight:.0f} % of the "
                f"certificate's weight)")


def _rebuild(cls, args):
    """An error of class ``cls`` with ``args``, its fields then set by pickle from the saved state."""
    error = cls.__new__(cls, *args)
    error.args = args
    return error


class _Picklable:
    """Pickled as its class, its ``args`` and every attribute (its fields and any other), so that an
    error keeps its evidence across process boundaries (a sweep on a process pool or a dask cluster)
    without its ``__init__`` being called again."""

    def __reduce__(self):
        return (_rebuild, (type(self), self.args), dict(self.__dict__))


class ProblemError(_Picklable, ValueError):
    """Invalid problem data or arguments; the message names the argument."""


class SolveError(_Picklable, RuntimeError):
    """A solve that did not end in a verified optimum.

    Every field is a keyword of the constructor, kept as the attribute of the same name, and
    survives pickling.

    Parameters
    ----------
    message : str
        The error's message (``str(exc)``).
    status : str
        The solver's return status (IPOPT's, or stochtp's own for checks made
        before or after the solver ran).
    iterations : int or None
        Iterations the solver made, when it ran.
    horizon : int or None
        The horizon ``N`` of the failed problem.
    attempts : list of Attempt
        Every solver run of the :func:`~stochtp.solve` call that raised it, in order
        (:class:`~stochtp.Attempt`; empty for an error raised before any solver ran).
    certificate : Certificate or None
        The verified infeasibility certificate of the conic path (``None`` when the
        error rests on something else: the data alone, or no proof at all).
    claim : str or None
        The report of infeasibility of a non-convex solver that the conic path then
        certified.
    failed : tuple of str
        Status ``"check_failed"``: the residuals of the a-posteriori check above their
        tolerances.
    report : dict or None
        Status ``"check_failed"``: the check's report (residual name → value).
    """

    def __init__(self, message: str, *, status: str = "unknown", iterations: int | None = None,
                 horizon: int | None = None, attempts: list | None = None,
                 certificate: Certificate | None = None, claim: str | None = None,
                 failed: tuple[str, ...] = (), report: dict | None = None):
        super().__init__(message)
        self.status = status
        self.iterations = iterations
        self.horizon = horizon
        self.attempts = [] if attempts is None else list(attempts)
        self.certificate = certificate
        self.claim = claim
        self.failed = tuple(failed)
        self.report = report


class InfeasibleError(SolveError):
    """The (tightened) problem has no feasible solution.

    Parameters
    ----------
    message, status, iterations, horizon, attempts, certificate, claim, failed, report
        As for :class:`SolveError`.
    """


class UnboundedError(SolveError):
    """The objective is unbounded below.

    Parameters
    ----------
    message, status, iterations, horizon, attempts, certificate, claim, failed, report
        As for :class:`SolveError`.
    """


def classify_status(status: str) -> type[SolveError] | None:
    """Return the error class for a solver status, or ``None`` when it is a success."""
    if status in SUCCESS_STATUSES:
        return None
    if status in INFEASIBLE_STATUSES:
        return InfeasibleError
    if status in UNBOUNDED_STATUSES:
        return UnboundedError
    return SolveError
