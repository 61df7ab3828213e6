"""The records of a solve: each solver run of a call (:class:`Attempt`, with the one outcome
vocabulary :data:`OUTCOMES`), what the accepted solve did (:class:`SolverStats`), and what the typed
records of the stationary and closed-loop results share (:class:`Record`)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import pandas as pd

from .errors import ProblemError

__all__ = ["OUTCOMES", "Attempt", "Record", "SolverStats"]


#: The outcomes of an :class:`Attempt`, with their meaning: the one vocabulary of every run of a call.
OUTCOMES = {
    "accepted": "its answer passed the a-posteriori check and is the call's",
    "restarted": "a run inside a method after which the method ran its solver again (the reduced NLP's restarts)",
    "failed": "its solver stopped without an answer, or its answer failed the a-posteriori check",
    "infeasible": "a convex solver proved infeasibility (a verified certificate)",
    "unbounded": "a dual certificate: the cost is unbounded below",
    "infeasible_claim": "a non-convex solver reported infeasibility, which is no proof: the convex problem decides",
    "not_certified": "an infeasibility claim that the convex problem contradicts",
    "budget": "stopped at, or failed past, the time auto gave it, the chain going on",
    "time_limit": "stopped at, or failed past, the call's Settings.time_limit",
}


@dataclass(frozen=True)
class Attempt:
    """One solver run of a :func:`~stochtp.solve` call.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    method : str
        The name of a method of :data:`stochtp.methods.METHODS`.
    status : str
        The solver's raw status (``"closed_form"`` for the Riccati path, stochtp's own
        ``"check_failed"`` when the answer failed the a-posteriori check).
    iterations : int
        The solver's iterations in this run.
    seconds : float
        Build plus solve time of this attempt.
    outcome : str
        One of :data:`OUTCOMES`: ``"accepted"``, ``"restarted"``, or why the chain moved on or
        stopped.
    message : str, default ""
        The solver's or the check's message, empty when there is none.
    budget : float or None, default None
        The wall time (seconds) the attempt was given, ``None`` for no limit.

    Examples
    --------
    >>> import stochtp as st
    >>> a = st.solve(st.examples.scalar_noise(), 10).stats["attempts"][0]
    >>> a.method, a.outcome
    ('conic', 'accepted')
    >>> st.Attempt.from_dict(a.as_dict()) == a
    True
    """

    method: str
    status: str
    iterations: int
    seconds: float
    outcome: str
    message: str = ""
    budget: float | None = None

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ProblemError(f"Attempt: outcome {self.outcome!r} is not one of {sorted(OUTCOMES)}")

    def as_dict(self) -> dict:
        """Return the attempt as plain data (a JSON object).

        Returns
        -------
        dict
            ``field -> value``, every field of the attempt.
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | Attempt) -> Attempt:
        """Build an attempt from :meth:`as_dict`'s plain data (an :class:`Attempt` is returned as it is).

        Parameters
        ----------
        data : Mapping or Attempt
            The fields of an attempt, as :meth:`as_dict` gives them (``message`` and ``budget`` may
            be missing).

        Returns
        -------
        Attempt
            The attempt.

        Raises
        ------
        ProblemError
            For a mapping without the fields of an attempt, or with others.
        """
        if isinstance(data, Attempt):
            return data
        if not isinstance(data, Mapping):
            raise ProblemError(f"Attempt: expected a mapping of its fields, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        missing = [n for n in ("method", "status", "iterations", "seconds", "outcome") if n not in data]
        if unknown or missing:
            raise ProblemError(f"Attempt: expected the fields {names}; "
                               + (f"unknown {unknown}" if unknown else f"missing {missing}"))
        return cls(**dict(data))

    @staticmethod
    def frame(attempts) -> pd.DataFrame:
        """Tabulate attempts, one row per attempt, the columns their fields.

        Parameters
        ----------
        attempts : iterable of Attempt or of mappings
            The attempts (e.g. ``solution.stats.attempts``), or their :meth:`as_dict` data.

        Returns
        -------
        DataFrame
            ``method, status, iterations, seconds, outcome, message, budget``.
        """
        return pd.DataFrame([Attempt.from_dict(a).as_dict() for a in attempts],
                            columns=[f.name for f in fields(Attempt)])

    def __str__(self) -> str:
        return (f"{self.method} ({self.status}, {self.iterations} iterations, {self.seconds:.3g} s): "
                f"{self.outcome}")


class Record:
    """What the typed, read-only records of a solve share (:class:`~stochtp.StationaryStats`,
    :class:`~stochtp.ClosedLoopStats`): plain data and changed copies."""

    def as_dict(self) -> dict:
        """Return the record as plain data (as :meth:`stochtp.SolverStats.as_dict`).

        Returns
        -------
        dict
            ``field -> value``, every field of the record.
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def replace(self, **changes):
        """Return a copy with some fields changed (the record itself is read-only).

        Parameters
        ----------
        **changes
            New values of fields, by name.

        Returns
        -------
        Record
            The copy, of the same type, the other fields those of this record.
        """
        return replace(self, **changes)


@dataclass(frozen=True)
class SolverStats(Mapping):
    """What the solve of a :class:`Solution` did: a typed, read-only record.

    It also reads as a mapping of its fields (``stats["iterations"]``, ``stats.get("check")``,
    ``dict(stats)``; keys outside the fields come from ``extra``).  Each parameter is kept as the
    attribute of the same name.

    Parameters
    ----------
    method : str, default ""
        The method whose answer was accepted.
    status : str, default "optimal"
        One vocabulary for every method: ``"optimal"`` (every returned solution is one).
    solver_status : str, default ""
        The solver's raw status (``"Solved"`` for Clarabel, ``"Solve_Succeeded"`` for IPOPT,
        ``"closed_form"`` for the Riccati path).
    iterations : int, default 0
        The solver's iterations in the accepted run.
    build_s, solve_s : float, default 0.0
        Seconds spent building the transcription (0 when it was cached) and solving it.
    attempts : tuple of Attempt, default ()
        Every solver run of the :func:`~stochtp.solve` call, in order (:class:`Attempt`).
    check : dict or None, default None
        The residuals of the a-posteriori check (:func:`stochtp.checks.verify`).
    scaling : dict or None, default None
        The scaling factors the problem was solved in.
    warm : dict or None, default None
        A primal-dual point for a warm start of the same NLP (NLP methods only; never stored).
    extra : dict, optional
        Anything else a stored solution carried (empty by default).
    """

    method: str = ""
    status: str = "optimal"
    solver_status: str = ""
    iterations: int = 0
    build_s: float = 0.0
    solve_s: float = 0.0
    attempts: tuple = ()
    check: dict | None = None
    scaling: dict | None = None
    warm: dict | None = field(default=None, repr=False, compare=False)
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | SolverStats | None) -> SolverStats:
        """Build a record from a mapping (a stored solution's stats); unknown keys go to ``extra``.

        Parameters
        ----------
        data : Mapping, SolverStats or None
            The fields by name (``attempts`` as :class:`Attempt` objects or their plain data); a
            :class:`SolverStats` is returned as it is, ``None`` gives the defaults.

        Returns
        -------
        SolverStats
            The record.
        """
        if isinstance(data, SolverStats):
            return data
        data = dict(data or {})
        names = {f.name for f in fields(cls)} - {"extra"}
        known = {k: data.pop(k) for k in list(data) if k in names}
        if "attempts" in known:
            known["attempts"] = tuple(Attempt.from_dict(a) for a in known["attempts"])
        extra = dict(data.pop("extra", None) or {})
        extra.update(data)  # the keys no field holds
        return cls(**known, extra=extra)

    def _as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        out["attempts"] = list(self.attempts)
        out.update(self.extra)
        return out

    def as_dict(self) -> dict:
        """Return the record as plain data, for JSON.

        Its attempts are dicts (:meth:`Attempt.as_dict`) and the warm start is left out (arrays for
        the NLP of this process only).

        Returns
        -------
        dict
            ``key -> value``: the fields but ``warm`` and ``extra``, then the keys of ``extra``.
        """
        out = {k: v for k, v in self._as_dict().items() if k != "warm"}
        out["attempts"] = [a.as_dict() for a in self.attempts]
        return out

    def replace(self, **changes) -> SolverStats:
        """Return a copy with some fields changed (the record itself is read-only).

        Parameters
        ----------
        **changes
            New values of fields, by name.

        Returns
        -------
        SolverStats
            The copy, the other fields those of this record.
        """
        return replace(self, **changes)

    def __getitem__(self, key: str) -> Any:
        data = self._as_dict()
        if key not in data:
            raise KeyError(f"{key!r}: SolverStats has {sorted(data)}")
        return data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._as_dict())

    def __len__(self) -> int:
        return len(self._as_dict())
