"""Conversion of user data to real numbers and arrays, with errors that name the argument.

Every number that enters a problem goes through :func:`real_number` or
:func:`real_array`: text (``"1.5"``), booleans, complex numbers, ragged nested
lists, ``None`` and non-finite values are refused with a :class:`~stochtp.ProblemError`
that names the argument and says what was expected.
"""

from __future__ import annotations

import numbers

import numpy as np

from .errors import ProblemError

__all__ = ["real_number", "real_array"]


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_text(value) -> bool:
    return isinstance(value, (str, bytes, np.str_, np.bytes_))


def real_number(value, name: str, expected: str = "a finite real number") -> float:
    """``value`` as a finite float; ``name`` and ``expected`` go into the error message.

    Examples
    --------
    >>> from stochtp.validate import real_number
    >>> real_number(2, "std")
    2.0
    """
    if _is_text(value) or isinstance(value, (bool, np.bool_)) or value is None:
        raise ProblemError(f"{name}: expected {expected}, got {_describe(value)}")
    if isinstance(value, np.ndarray) and value.size == 1 and value.dtype.kind in "iuf":
        value = value.reshape(())[()]
    if not isinstance(value, numbers.Real):
        raise ProblemError(f"{name}: expected {expected}, got {_describe(value)}")
    v = float(value)
    if not np.isfinite(v):
        raise ProblemError(f"{name}: expected {expected}, got {v} (NaN and inf are not allowed)")
    return v


def real_array(value, name: str, expected: str) -> np.ndarray:
    """``value`` as a float array of any shape; refuses text, booleans, complex, ragged
    nesting and non-finite entries.  ``expected`` describes the wanted shape.

    Examples
    --------
    >>> from stochtp.validate import real_array
    >>> real_array([[1, 2]], "B", "shape (1, 2)").shape
    (1, 2)
    """
    if value is None or _is_text(value):
        raise ProblemError(f"{name}: expected a numeric array ({expected}), got {_describe(value)}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ProblemError(f"{name}: expected a numeric array ({expected}), got a ragged or non-numeric "
                           f"value {_describe(value)}") from None
    if raw.dtype.kind == "O":
        try:
            raw = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ProblemError(f"{name}: expected a numeric array ({expected}), got a ragged or "
                               f"non-numeric value {_describe(value)}") from None
    if raw.dtype.kind not in "iuf":
        kind = {"b": "booleans", "c": "complex numbers", "U": "text", "S": "text"}.get(raw.dtype.kind,
                                                                                     str(raw.dtype))
        raise ProblemError(f"{name}: expected a numeric array ({expected}), got {kind}: {_describe(value)}")
    arr = raw.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ProblemError(f"{name}: expected finite numbers ({expected}), got NaN or inf in {_describe(value)}")
    return arr
