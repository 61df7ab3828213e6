"""The names of the solvers' options, checked before any solver runs: IPOPT's (the list of
:mod:`stochtp.ipopt_options`, then the installed IPOPT), CasADi's ``nlpsol`` and Clarabel's, each refused
with a :class:`~stochtp.ProblemError` that names the option and its close matches."""

from __future__ import annotations

import contextlib
import difflib
import functools
import io
import re
from collections.abc import Mapping
from typing import Any

from .errors import ProblemError
from .ipopt_options import IPOPT_OPTIONS

__all__ = ["check_ipopt_names", "check_casadi_names", "check_clarabel_settings", "clarabel_names", "hint",
           "IPOPT_REFERENCE"]

IPOPT_REFERENCE = "https://coin-or.github.io/Ipopt/OPTIONS.html"


def hint(key: str, names) -> str:
    """``; did you mean ...?`` with the names of ``names`` closest to ``key`` (empty where none is close)."""
    close = difflib.get_close_matches(str(key), sorted(names), n=3)
    return f"; did you mean {', '.join(map(repr, close))}?" if close else ""


@functools.cache
def _ipopt_knows(key: str) -> bool:
    """Whether the installed IPOPT registers an option ``key`` (for names of a newer IPOPT than the
    list of :mod:`stochtp.ipopt_options`): CasADi refuses an unknown name while building
    the solver ("No such IPOPT option"), and a known one with a value of the wrong type otherwise."""
    import casadi as ca

    x = ca.MX.sym("x")
    try:
        with _quiet_stdout():  # IPOPT prints its complaint about the probe's value itself
            ca.nlpsol("stochtp_probe", "ipopt", {"x": x, "f": x * x}, {"print_time": False, "ipopt": {key: 0}})
    except RuntimeError as exc:
        return "No such IPOPT option" not in str(exc)
    return True


@contextlib.contextmanager
def _quiet_stdout():
    """Silence file descriptor 1 (output of C libraries) for the duration of the block."""
    import os
    import sys

    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no real stdout: nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def check_ipopt_names(options: Mapping[str, Any], argname: str) -> None:
    """Raise :class:`~stochtp.ProblemError` naming ``argname`` and the first name of ``options`` that
    is not an IPOPT option (with the close matches); values are left to IPOPT.

    Examples
    --------
    >>> from stochtp.settings import check_ipopt_names
    >>> check_ipopt_names({"tol": 1e-8, "print_level": 0}, "Settings.ipopt")
    >>> try:
    ...     check_ipopt_names({"linear_solvr": "mumps"}, "Settings.ipopt")
    ... except ValueError as exc:
    ...     print(str(exc).split(" (")[0])
    Settings.ipopt: 'linear_solvr' is not an IPOPT option; did you mean 'linear_solver'?
    """
    for key in options:
        if not isinstance(key, str):
            raise ProblemError(f"{argname}: expected IPOPT option names (str), got {key!r}")
        if key in IPOPT_OPTIONS or _ipopt_knows(key):
            continue
        raise ProblemError(f"{argname}: {key!r} is not an IPOPT option{hint(key, IPOPT_OPTIONS)} (IPOPT's "
                           f"options: {IPOPT_REFERENCE})")


@functools.lru_cache(maxsize=1)
def _casadi_names() -> frozenset[str]:
    """The option names of CasADi's ``nlpsol`` with the IPOPT plugin (from ``print_options`` of a
    tiny instance; empty when that output cannot be read, and the names are then not checked)."""
    import casadi as ca

    x = ca.MX.sym("x")
    solver = ca.nlpsol("stochtp_probe", "ipopt", {"x": x, "f": x * x}, {"print_time": False})
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        solver.print_options()
    return frozenset(re.findall(r'^> "([A-Za-z_][A-Za-z0-9_]*)"', out.getvalue(), flags=re.M))


def check_casadi_names(options: Mapping[str, Any], argname: str) -> None:
    """Raise :class:`~stochtp.ProblemError` naming ``argname`` and an option that CasADi's ``nlpsol``
    does not have (with the close matches), or ``"ipopt"``, whose options belong in
    :attr:`Settings.ipopt`."""
    names = _casadi_names() if options else frozenset()  # CasADi is asked only about a name given
    for key in options:
        if not isinstance(key, str):
            raise ProblemError(f"{argname}: expected CasADi option names (str), got {key!r}")
        if key == "ipopt":
            raise ProblemError(f"{argname}: IPOPT's options are not CasADi options here; give them as "
                               "Settings(ipopt={...})")
        if names and key not in names:
            raise ProblemError(f"{argname}: {key!r} is not an option of CasADi's nlpsol{hint(key, names)} "
                               f"(expected one of {sorted(names)})")



@functools.lru_cache(maxsize=1)
def clarabel_names() -> frozenset[str]:
    """The names of Clarabel's settings (the attributes of ``clarabel.DefaultSettings()``)."""
    import clarabel  # (only where Clarabel settings are given)

    return frozenset(a for a in dir(clarabel.DefaultSettings()) if not a.startswith("_") and a != "default")


def check_clarabel_settings(options: Mapping[str, Any], argname: str):
    """``clarabel.DefaultSettings()`` with ``options`` set on it.

    Raises :class:`~stochtp.ProblemError` naming ``argname`` and an unknown key (with the close
    matches among Clarabel's settings), or a value Clarabel refuses.
    """
    import clarabel

    names = clarabel_names()
    out = clarabel.DefaultSettings()
    for key, value in options.items():
        if key not in names:
            raise ProblemError(f"{argname}: {key!r} is not a Clarabel setting{hint(key, names)} (expected one of "
                               f"{sorted(names)})")
        try:
            setattr(out, key, value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ProblemError(f"{argname}: Clarabel setting {key!r} cannot be {value!r} ({exc})") from None
    return out
