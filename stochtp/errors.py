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

__all__ = [
    "ProblemError",
    "SolveError",
    "InfeasibleError",
    "UnboundedError",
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


class ProblemError(ValueError):
    """Invalid problem data or arguments; the message names the argument."""


class SolveError(RuntimeError):
    """A solve that did not end in a verified optimum.

    Attributes
    ----------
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
    """

    def __init__(self, message: str, *, status: str = "unknown", iterations: int | None = None,
                 horizon: int | None = None):
        super().__init__(message)
        self.status = status
        self.iterations = iterations
        self.horizon = horizon
        self.attempts: list = []

    def __reduce__(self):
        # the attributes, those set after construction included (attempts, certificate), cross
        # process boundaries
        state = {k: v for k, v in self.__dict__.items() if k not in ("status", "iterations", "horizon")}
        return (_rebuild, (type(self), str(self), self.status, self.iterations, self.horizon), state)


class InfeasibleError(SolveError):
    """The (tightened) problem has no feasible solution."""


class UnboundedError(SolveError):
    """The objective is unbounded below."""


def _rebuild(cls, message, status, iterations, horizon):
    return cls(message, status=status, iterations=iterations, horizon=horizon)


def classify_status(status: str) -> type[SolveError] | None:
    """Return the error class for a solver status, or ``None`` when it is a success."""
    if status in SUCCESS_STATUSES:
        return None
    if status in INFEASIBLE_STATUSES:
        return InfeasibleError
    if status in UNBOUNDED_STATUSES:
        return UnboundedError
    return SolveError
