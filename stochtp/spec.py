"""Plain problem descriptions (dicts, TOML files) → :class:`~stochtp.StochasticLQ`.

A spec file is TOML, parsed with :mod:`tomllib` (never evaluated) and validated key by key;
every error names the key and the line it sits on.  The format (the full schema is in the
documentation, ``docs/guide/spec-files.md``):

.. code-block:: toml

    [system]                 # A B E states inputs x0 w  (state_names, input_names: aliases of states, inputs)
    [cost]                   # Q R S q r Qf qf (as in st.StochasticLQ)
    [[variance]]             # state | input | c, d ; weight (required)
    [[chance]]               # state | input | c, d ; lower upper prob rule
    [sweep]                  # horizons, and optional grids: gamma (variance weight), prob (chance prob)

The names of the states and inputs may be given as ``states``/``inputs`` or as
``state_names``/``input_names`` (the arguments of :class:`~stochtp.StochasticLQ`), in a spec file
as in the dict of :func:`~stochtp.problem.problem_from_dict`; giving both spellings of one is an error.  Every
``[[variance]]`` table needs its ``weight`` (a ``[sweep]`` ``gamma`` grid then overrides it).  An
error inside a distribution names its key, e.g. ``system.x0[0].std``.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import tomllib

from .distributions import MultivariateNormal
from .errors import ProblemError
from .problem import NAME_ALIASES, ROW_KEYS, Chance, StochasticLQ, Variance, distributions_of
from .settings import METHOD_NAMES, Settings

__all__ = ["load_spec", "parse_spec", "SweepSpec", "SpecError", "GRID_PARAMETERS",
           "with_parameters", "grid_points"]

# --- grid parameters ---------------------------------------------------------------------------

def _set_gamma(problem: StochasticLQ, value: float) -> StochasticLQ:
    if not problem.variance:
        raise ProblemError("gamma: the problem has no variance penalty (st.Variance / [[variance]]) to weight")
    return problem.replace(variance=[_replace(v, weight=value) for v in problem.variance])


def _set_prob(problem: StochasticLQ, value: float) -> StochasticLQ:
    if not problem.chance:
        raise ProblemError("prob: the problem has no chance constraint (st.Chance / [[chance]]) to set")
    return problem.replace(chance=[_replace(c, prob=value) for c in problem.chance])


def _replace(obj, **changes):
    from dataclasses import replace

    return replace(obj, **changes)


#: Grid parameters understood for a :class:`StochasticLQ` (and in a spec's ``[sweep]`` table):
#: ``gamma`` is the weight of every variance penalty, ``prob`` the probability of every chance
#: constraint.
GRID_PARAMETERS = {"gamma": _set_gamma, "prob": _set_prob}


def with_parameters(problem: StochasticLQ, params: Mapping[str, float]) -> StochasticLQ:
    """``problem`` with grid parameters applied (see :data:`GRID_PARAMETERS`).

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.spec import with_parameters
    >>> with_parameters(st.examples.cstr_variance(), {"gamma": 100.0}).variance_rows[0][2]
    100.0
    """
    for name, value in params.items():
        if name not in GRID_PARAMETERS:
            raise ProblemError(f"grid: unknown parameter {name!r}; expected one of {sorted(GRID_PARAMETERS)} "
                               "(pass a function make_problem(**params) to sweep any other parameter)")
        problem = GRID_PARAMETERS[name](problem, value)
    return problem


def grid_points(grid: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """The Cartesian product of a grid ``{name: values}`` as a list of dicts (``[{}]`` for none).

    Examples
    --------
    >>> grid_points({"gamma": [0, 1], "prob": [0.8]})
    [{'gamma': 0, 'prob': 0.8}, {'gamma': 1, 'prob': 0.8}]
    """
    if grid is None:
        return [{}]
    if not isinstance(grid, Mapping):
        raise ProblemError(f"grid: expected a mapping {{name: [values]}}, got {type(grid).__name__}")
    names = list(grid)
    values = []
    for name in names:
        if not isinstance(name, str) or not name.isidentifier():
            raise ProblemError(f"grid: parameter names must be identifiers, got {name!r}")
        if name == "N":
            raise ProblemError("grid: 'N' is the horizon; pass horizons separately")
        vals = grid[name]
        if isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence) or len(vals) == 0:
            raise ProblemError(f"grid[{name!r}]: expected a non-empty list of values, got {vals!r}")
        if len(set(map(repr, vals))) != len(vals):
            raise ProblemError(f"grid[{name!r}]: values must be distinct, got {list(vals)}")
        values.append(list(vals))
    return [dict(zip(names, combo, strict=True)) for combo in product(*values)]


# --- TOML spec files ---------------------------------------------------------------------------

class SpecError(ProblemError):
    """A bad spec file; the message names the file, the line and the key.

    Each keyword is kept as the attribute of the same name, ``message`` as ``reason``; the error's
    text is ``"path:line: key: message"``.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str
        The spec file (``"<spec>"`` for a text parsed without one).
    line : int or None
        1-based line of the offending key (``None`` for a missing section or key).
    key : str
        The key, as ``section.key`` (``chance[1].prob`` for the second ``[[chance]]``).
    """

    def __init__(self, message: str, *, path: str = "<spec>", line: int | None = None, key: str = ""):
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {key + ': ' if key else ''}{message}")
        self.path, self.line, self.key, self.reason = path, line, key, message


@dataclass
class SweepSpec:
    """A parsed spec file: the problem, its horizons and the parameter grid.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    problem : StochasticLQ
        The base problem (grid parameters not applied).
    horizons : list of int
        The horizons ``N`` of ``sweep.horizons``.
    grid : dict
        ``name -> list of values`` (``gamma``, ``prob``), in file order.
    method : str
        The method of ``sweep.method`` (``"auto"`` when the file names none).
    path : str
        The spec file (``"<spec>"`` for a text parsed without one).
    lines : dict
        ``"section.key" -> 1-based line`` of the keys of the file's sections, for the errors of
        checks made later (:meth:`error`).
    settings : Settings
        The file's ``[settings]`` table (its sections as ``[settings.ipm]``, ...); the defaults without one.
    """

    problem: StochasticLQ
    horizons: list[int]
    grid: dict[str, list[float]] = field(default_factory=dict)
    method: str = "auto"
    path: str = "<spec>"
    lines: dict[str, int] = field(default_factory=dict, repr=False)
    settings: Settings = field(default_factory=Settings)

    def error(self, key: str, message: str) -> SpecError:
        """Make a :class:`SpecError` at the line of ``key``, for checks made later.

        Parameters
        ----------
        key : str
            The key, as ``section.key`` (``"sweep.method"``); its line is looked up in ``lines``
            (``None`` when the file does not have it).
        message : str
            What is wrong.

        Returns
        -------
        SpecError
            The error, not raised.
        """
        return SpecError(message, path=self.path, line=self.lines.get(key), key=key)

    def points(self) -> list[dict[str, float]]:
        """The grid points (``[{}]`` without a grid)."""
        return grid_points(self.grid or None)


_SECTIONS = {
    "system": ({"A", "B", "E", "states", "inputs", "state_names", "input_names", "x0", "w"}, {"A", "B", "x0", "w"}),
    "cost": ({"Q", "R", "S", "q", "r", "Qf", "qf"}, set()),
    "sweep": ({"horizons", "method", *GRID_PARAMETERS}, {"horizons"}),
}
_ARRAYS = ("variance", "chance")
_MATRICES = {"A", "B", "E", "Q", "R", "S", "Qf"}
_VECTORS = {"q", "r", "qf"}
_KEY_RE = re.compile(r"""^\s*("?)([A-Za-z0-9_\-]+)\1\s*=""")
_HEADER_RE = re.compile(r"""^\s*(\[\[?)\s*([A-Za-z0-9_\-.]+)\s*\]\]?""")


class _Lines:
    """Line numbers of the keys of a TOML text (tomllib reports none for values)."""

    def __init__(self, text: str):
        self.headers: dict[tuple[str, int], int] = {}
        self.keys: dict[tuple[str, int, str], int] = {}
        table, index, counts = "", 0, {}
        depth = 0  # bracket depth: keys inside multi-line arrays / inline tables are not top keys
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = _strip_comment(raw)
            if depth == 0:
                h = _HEADER_RE.match(line)
                if h:
                    table = h.group(2)
                    if h.group(1) == "[[":
                        index = counts.get(table, 0)
                        counts[table] = index + 1
                    else:
                        index = 0
                    self.headers.setdefault((table, index), lineno)
                    continue
                k = _KEY_RE.match(line)
                if k:
                    self.keys.setdefault((table, index, k.group(2)), lineno)
                    line = line[k.end():]
            depth = max(0, depth + line.count("[") + line.count("{") - line.count("]") - line.count("}"))

    def line(self, table: str, index: int = 0, key: str | None = None) -> int | None:
        if key is not None and (table, index, key) in self.keys:
            return self.keys[(table, index, key)]
        return self.headers.get((table, index))


def _strip_comment(line: str) -> str:
    """The line without a trailing ``# comment`` (quotes respected) and without string contents."""
    out, quote = [], None
    for ch in line:
        if quote:
            if ch == quote:
                quote = None
                out.append(ch)
            continue
        if ch in "\"'":
            quote = ch
            out.append(ch)
        elif ch == "#":
            break
        else:
            out.append(ch)
    return "".join(out)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_numeric(value, depth: int, what: str) -> str | None:
    """A reason why ``value`` is not a numeric array of ``depth`` (0 scalar, 1 vector, 2 matrix)."""
    if _is_number(value):
        return None if math.isfinite(value) else f"expected finite numbers, got {value!r}"
    if depth == 0 or not isinstance(value, list):
        return f"expected {what}, got {value!r} ({type(value).__name__})"
    for item in value:
        reason = _check_numeric(item, depth - 1, what)
        if reason:
            return reason
    return None


def parse_spec(text: str, path: str = "<spec>") -> SweepSpec:
    """Parse and validate the text of a spec file (see :func:`load_spec`); ``path`` names it in errors.

    Examples
    --------
    >>> from stochtp.spec import parse_spec
    >>> text = '''
    ... [system]
    ... A = 2.0
    ... B = 1.0
    ... x0 = [{dist = "uniform", low = 0.6, high = 1.4}]
    ... w = [{dist = "normal", mean = 0.0, std = 0.5}]
    ... [cost]
    ... R = 1.0
    ... [sweep]
    ... horizons = [6, 12]
    ... '''
    >>> parse_spec(text).horizons
    [6, 12]
    >>> parse_spec(text.replace("R = 1.0", 'R = "one"'), "my.toml")
    Traceback (most recent call last):
    ...
    stochtp.spec.SpecError: my.toml:8: cost.R: expected a number or a matrix (list of rows of numbers), got 'one' (str)
    """
    lines = _Lines(text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SpecError(f"not valid TOML ({exc})", path=path, line=int(m.group(1)) if m else None) from None

    def fail(message, table="", index=0, key=None, label=None):
        label = label if label is not None else ".".join(p for p in (table, key) if p)
        raise SpecError(message, path=path, line=lines.line(table, index, key), key=label)

    known = {*_SECTIONS, *_ARRAYS, "settings"}
    for name, value in data.items():
        if name not in known:
            fail(f"unknown section or key; expected the sections {sorted(known)}",
                 table=name if isinstance(value, (dict, list)) else "", key=None if isinstance(value, (dict, list)) else name,
                 label=name)
    for name, (allowed, required) in _SECTIONS.items():
        if name not in data:
            if required or name == "cost":
                fail(f"missing section [{name}] (required)", label=f"[{name}]")
            continue
        section = data[name]
        if not isinstance(section, dict):
            fail(f"expected a table [{name}], got {type(section).__name__}", key=name, label=name)
        for key in section:
            if key not in allowed:
                fail(f"unknown key; expected one of {sorted(allowed)}", name, 0, key)
        for key in sorted(required - set(section), key=sorted(required).index):
            fail("missing (required)", name, 0, None, label=f"{name}.{key}")
    for kind in _ARRAYS:
        rows = data.get(kind, [])
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            fail(f"expected [[{kind}]] tables", key=kind, label=kind)
        for i, row in enumerate(rows):
            for key in row:
                if key not in ROW_KEYS[kind]:
                    fail(f"unknown key; expected one of {sorted(ROW_KEYS[kind])}", kind, i, key,
                         label=f"{kind}[{i}].{key}")
            if kind == "variance" and "weight" not in row:
                fail("missing (required): the weight of the penalty weight · V[output], a number >= 0",
                     kind, i, None, label=f"{kind}[{i}].weight")

    system, cost, sw = data["system"], data.get("cost", {}), data["sweep"]
    for short, long in NAME_ALIASES.items():
        if short in system and long in system:
            second = max((short, long), key=lambda k: lines.line("system", 0, k) or 0)
            fail(f"give {short} or {long}, not both (they are the same list)", "system", 0, second)
    name_key = {long: (long if long in system else short) for short, long in NAME_ALIASES.items()}
    # types, key by key
    for section, table in (("system", system), ("cost", cost)):
        for key, value in table.items():
            if key in _MATRICES:
                reason = _check_numeric(value, 2, "a number or a matrix (list of rows of numbers)")
            elif key in _VECTORS:
                reason = _check_numeric(value, 1, "a number or a list of numbers")
            elif key in ("states", "inputs", "state_names", "input_names"):
                ok = isinstance(value, list) and all(isinstance(s, str) for s in value)
                reason = None if ok else f"expected a list of names (strings), got {value!r}"
            else:
                reason = None
            if reason:
                fail(reason, section, 0, key)
    for kind in _ARRAYS:
        for i, row in enumerate(data.get(kind, [])):
            for key, value in row.items():
                if key in ("c", "d"):
                    reason = _check_numeric(value, 1, "a list of numbers")
                elif key in ("weight", "lower", "upper", "prob"):
                    reason = _check_numeric(value, 0, "a number")
                elif key in ("state", "input"):
                    ok = isinstance(value, str) or (isinstance(value, int) and not isinstance(value, bool))
                    reason = None if ok else f"expected a name or an index, got {value!r}"
                else:
                    reason = None if isinstance(value, str) else f"expected a string, got {value!r}"
                if reason:
                    fail(reason, kind, i, key, label=f"{kind}[{i}].{key}")

    # rows, one by one
    built = {}
    for kind, cls in (("variance", Variance), ("chance", Chance)):
        items = []
        for i, row in enumerate(data.get(kind, [])):
            try:
                items.append(cls(**row))
            except ProblemError as exc:
                key = _key_in_message(str(exc), ROW_KEYS[kind])
                fail(_message_tail(str(exc)), kind, i, key, label=f"{kind}[{i}]" + (f".{key}" if key else ""))
        built[kind] = items

    # distributions
    dists = {}
    for key in ("x0", "w"):
        value = system[key]
        try:
            d = distributions_of(value, key)
        except ProblemError as exc:
            head, sep, tail = str(exc).partition(":")
            head = head.strip()
            if sep and head != key and re.fullmatch(rf"{key}(\[\d+\])?(\.\w+)?", head):
                # the precise path inside the distribution list: system.x0[0].std
                fail(tail.strip(), "system", 0, key, label=f"system.{head}")
            fail(_message_tail(str(exc), key), "system", 0, key)
        dists[key] = d if isinstance(d, (list, MultivariateNormal)) else [d]

    kwargs = {k: cost[k] for k in cost}
    try:
        problem = StochasticLQ(system["A"], system["B"], system.get("E"), x0=dists["x0"], w=dists["w"],
                               state_names=system.get(name_key["state_names"]),
                               input_names=system.get(name_key["input_names"]), **kwargs, **built)
    except ProblemError as exc:
        _fail_problem(str(exc), fail, name_key)

    # [sweep]
    horizons = sw["horizons"]
    if not (isinstance(horizons, list) and horizons
            and all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in horizons)):
        fail(f"expected a non-empty list of positive integers, got {horizons!r}", "sweep", 0, "horizons")
    if len(set(horizons)) != len(horizons):
        fail(f"horizons must be distinct, got {horizons}", "sweep", 0, "horizons")
    method = sw.get("method", "auto")
    if not isinstance(method, str):
        fail(f"expected a method name (string), got {method!r}", "sweep", 0, "method")
    if method != "auto" and method not in METHOD_NAMES:
        close = difflib.get_close_matches(method, ["auto", *METHOD_NAMES], n=1)
        fail(f"expected 'auto' or one of {sorted(METHOD_NAMES)}, got {method!r}"
             + (f"; did you mean {close[0]!r}?" if close else ""), "sweep", 0, "method")
    grid = {}
    for name in GRID_PARAMETERS:
        if name not in sw:
            continue
        values = sw[name]
        if not isinstance(values, list):
            values = [values]
        reason = _check_numeric(values, 1, "a number or a list of numbers")
        if reason or not values:
            fail(reason or "expected at least one value", "sweep", 0, name)
        if len(set(values)) != len(values):
            fail(f"values must be distinct, got {values}", "sweep", 0, name)
        for v in values:
            try:
                with_parameters(problem, {name: v})
            except ProblemError as exc:
                fail(_message_tail(str(exc), name), "sweep", 0, name)
        grid[name] = [float(v) for v in values]
    where = {f"{t}.{k}": line for (t, i, k), line in lines.keys.items() if i == 0 and t in _SECTIONS}
    return SweepSpec(problem, list(horizons), grid, method, path, where, settings=_settings(data, lines, fail))


def _settings(data: Mapping, lines: _Lines, fail) -> Settings:
    """The ``[settings]`` table as a :class:`~stochtp.Settings`: its keys are the fields, a section is a
    sub-table (``[settings.ipm]``) or an inline table; an error names the line of the key it is about."""
    table = data.get("settings", {})
    if not isinstance(table, dict):
        fail(f"expected a table [settings], got {type(table).__name__}", key="settings", label="settings")
    try:
        return Settings(**table)
    except ProblemError as exc:
        m = re.match(r"Settings(?:\.(\w+))?(?:\['(\w+)'\])?", str(exc))
        field_name, option = (m.group(1), m.group(2)) if m else (None, None)
        if field_name is None:  # an unknown field: the first key of the table that is not one
            field_name = next((k for k in table if k not in Settings.__dataclass_fields__), None)
        if option is not None and lines.line(f"settings.{field_name}", 0, option) is not None:
            table_name, key, label = f"settings.{field_name}", option, f"settings.{field_name}.{option}"
        else:
            table_name, key = "settings", field_name
            label = ".".join(p for p in ("settings", field_name, option) if p)
        fail(str(exc), table_name, 0, key, label=label)


def load_spec(path: str | Path) -> SweepSpec:
    """Read a spec file (TOML): the problem, the horizons and the parameter grid.

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file.

    Returns
    -------
    SweepSpec
        The problem, its horizons, the grid and the method the file names.

    Raises
    ------
    SpecError
        (a :class:`~stochtp.ProblemError`) naming the file, line and key of the first problem found:
        unknown keys, wrong shapes, a string where a number belongs, a missing section.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import stochtp as st
    >>> path = Path(tempfile.mkdtemp()) / "scalar.toml"
    >>> _ = path.write_text('''
    ... [system]
    ... A = 2.0
    ... B = 1.0
    ... states = ["x"]
    ... x0 = [{dist = "uniform", low = 0.6, high = 1.4}]
    ... w = [{dist = "normal", mean = 0.0, std = 0.5}]
    ... [cost]
    ... R = 1.0
    ... [sweep]
    ... horizons = [10, 20]
    ... ''', encoding="utf-8")
    >>> spec = st.load_spec(path)
    >>> spec.problem.state_names, spec.horizons
    (('x',), [10, 20])
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("no such file", path=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the file ({exc})", path=str(p)) from None
    return parse_spec(text, str(p))


# Where a ProblemError of StochasticLQ points in the spec file: its leading argument name.
_ARG_TO_KEY = {
    "A": ("system", "A"), "B": ("system", "B"), "E": ("system", "E"), "x0": ("system", "x0"),
    "w": ("system", "w"), "state_names": ("system", "states"), "input_names": ("system", "inputs"),
    "Q": ("cost", "Q"), "R": ("cost", "R"), "S": ("cost", "S"), "q": ("cost", "q"), "r": ("cost", "r"),
    "Qf": ("cost", "Qf"), "qf": ("cost", "qf"),
}


def _fail_problem(message: str, fail, name_key: Mapping[str, str] | None = None):
    head = message.split(":", 1)[0].strip()
    name_key = name_key or {"state_names": "states", "input_names": "inputs"}
    m = re.match(r"^(variance|chance)\[(\d+)\](?:\.(\w+))?", head)
    if m:
        kind, i, key = m.group(1), int(m.group(2)), m.group(3)
        fail(_message_tail(message), kind, i, key, label=f"{kind}[{i}]" + (f".{key}" if key else ""))
    base = re.split(r"[\[\s]", head, maxsplit=1)[0]
    if head.startswith("state_names and input_names"):
        fail(f"{name_key['state_names']} and {name_key['input_names']} must not share a name", "system", 0,
             name_key["input_names"])
    if base in name_key:
        fail(_message_tail(message, base), "system", 0, name_key[base])
    if base in _ARG_TO_KEY:
        table, key = _ARG_TO_KEY[base]
        fail(_message_tail(message, base), table, 0, key)
    if head.startswith("[[Q, S]"):
        fail(message, "cost", 0, None, label="cost")
    fail(message, "system", 0, None, label="system")


def _key_in_message(message: str, keys) -> str | None:
    words = re.findall(r"[A-Za-z_]+", message.split(":", 1)[0])
    for w in reversed(words):
        if w in keys:
            return w
    return None


def _message_tail(message: str, key: str | None = None) -> str:
    """The reason part of a ``"name: reason"`` message (keeps sub-indices such as ``x0[1]``)."""
    head, sep, tail = message.partition(":")
    if not sep:
        return message
    if key is not None and head.strip() != key and head.strip().startswith(key):
        return f"{head.strip()}: {tail.strip()}"
    return tail.strip()
