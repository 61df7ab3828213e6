"""Plain problem descriptions (dicts, TOML files) → :class:`~stochtp.StochasticLQ`."""

from __future__ import annotations

from .distributions import MultivariateNormal, distribution_from_spec
from .errors import ProblemError
from .problem import Chance, StochasticLQ, Variance

__all__ = ["problem_from_dict"]

_ROW_KEYS = {"variance": {"state", "input", "c", "d", "weight"},
             "chance": {"state", "input", "c", "d", "lower", "upper", "prob", "rule"}}


def _dists(value, where):
    if isinstance(value, dict):
        return distribution_from_spec(value, where)
    if not isinstance(value, (list, tuple)):
        raise ProblemError(f"{where}: expected a list of distribution tables, got {value!r}")
    return [distribution_from_spec(v, f"{where}[{i}]") for i, v in enumerate(value)]


def problem_from_dict(spec: dict) -> StochasticLQ:
    """Build a problem from the dict of :meth:`StochasticLQ.to_spec`."""
    spec = dict(spec)
    rows = {}
    for kind, cls in (("variance", Variance), ("chance", Chance)):
        items = []
        for i, row in enumerate(spec.pop(kind, []) or []):
            if not isinstance(row, dict):
                raise ProblemError(f"{kind}[{i}]: expected a table, got {row!r}")
            unknown = set(row) - _ROW_KEYS[kind]
            if unknown:
                raise ProblemError(f"{kind}[{i}]: unknown key(s) {sorted(unknown)}; expected {sorted(_ROW_KEYS[kind])}")
            items.append(cls(**row))
        rows[kind] = items
    for key in ("A", "B", "x0", "w"):
        if key not in spec:
            raise ProblemError(f"{key}: missing (required)")
    x0 = _dists(spec.pop("x0"), "x0")
    w = _dists(spec.pop("w"), "w")
    A, B, E = spec.pop("A"), spec.pop("B"), spec.pop("E", None)
    x0 = x0 if isinstance(x0, (list, MultivariateNormal)) else [x0]
    w = w if isinstance(w, (list, MultivariateNormal)) else [w]
    return StochasticLQ(A, B, E, x0=x0, w=w, **rows, **spec)
