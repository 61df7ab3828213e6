"""``st.sweep``: one problem over horizons × parameter grids, through any executor, into tidy frames.

Each point (a horizon ``N`` and a set of grid parameters) is solved on its own.  With an
``executor`` (any :class:`concurrent.futures.Executor`: a ``ProcessPoolExecutor``, or
``dask.distributed.Client(...).get_executor()``) each task ships the point's plain problem spec
(:meth:`StochasticLQ.to_spec`, a dict of lists) and gets plain coefficient arrays back; no CasADi
object crosses a process boundary.  With ``store=DIR`` every finished point is written atomically
(:mod:`stochtp.store`), so a killed sweep, restarted, recomputes nothing that was solved.  A point
that failed is recorded in the store with the reason (error class, solver status, message,
iterations) and solved again on the next run, unless ``retry_failed=False`` keeps the failure.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import errors as _errors
from .errors import ProblemError, SolveError
from .lifting import lift
from .methods import METHODS
from .polynomial import PolynomialOCP
from .problem import StochasticLQ, problem_from_dict
from .records import Attempt, SolverStats
from .settings import Settings, resolve_settings
from .solution import Solution
from .solve import check_horizon, solve
from .spec import grid_points, with_parameters
from .store import MANIFEST, ResultStore, StoreError

__all__ = ["Sweep", "sweep", "load_sweep"]

_ERRORS = ("raise", "record")
_SUMMARY = ["N", "cost", "status", "iterations", "build_s", "solve_s"]


@dataclass
class Sweep:
    """Solutions of one problem over several horizons (and grid points).

    Made by :func:`sweep` and :func:`load_sweep`.  Each parameter is kept as the attribute of the
    same name.

    Parameters
    ----------
    problem : StochasticLQ or None
        The base problem (``None`` when the points came from a function ``make_problem``).
    solutions : dict, optional
        ``key -> Solution`` of the solved points; the key is ``N`` without a grid and the tuple
        ``(N, *values)`` (values in the order of :attr:`grid`) with one.
    grid : dict, optional
        ``name -> list of values`` of the parameter grid (empty without one).
    failures : dict, optional
        ``key -> SolveError`` of the points that failed (``errors="record"``).
    loaded : set, optional
        Keys of the points read from the store instead of being computed.
    order : list, optional
        The keys of the points in the sweep's order, the order of the rows of its frames (keys not
        in it come after, by their ``repr``).
    retried : set, optional
        Keys of the points the store held as failed and that were solved again
        (``retry_failed=True``), whatever the new outcome.
    """

    problem: StochasticLQ | None
    solutions: dict[Any, Solution] = field(default_factory=dict)
    grid: dict[str, list] = field(default_factory=dict)
    failures: dict[Any, SolveError] = field(default_factory=dict)
    loaded: set = field(default_factory=set)
    order: list = field(default_factory=list)
    retried: set = field(default_factory=set)

    @property
    def horizons(self) -> list[int]:
        """The horizons of the solved points, in increasing order."""
        return sorted({self._N(key) for key in self.solutions})

    @property
    def parameters(self) -> list[str]:
        """The names of the grid parameters (empty without a grid)."""
        return list(self.grid)

    def _N(self, key) -> int:
        return key[0] if isinstance(key, tuple) else key

    def params(self, key) -> dict[str, Any]:
        """Return the grid parameters of a point key (``{}`` without a grid).

        Parameters
        ----------
        key : int or tuple
            The key of a point: ``N``, or ``(N, *values)`` with a grid.

        Returns
        -------
        dict
            ``name -> value`` of the point's grid parameters.
        """
        return dict(zip(self.grid, key[1:], strict=True)) if isinstance(key, tuple) else {}

    def _keys(self, which: Iterable) -> list:
        rank = {k: i for i, k in enumerate(self.order)}
        return sorted(which, key=lambda k: (rank.get(k, len(rank)), repr(k)))

    def _stack(self, attr: str) -> pd.DataFrame:
        frames = [getattr(self.solutions[key], attr).assign(N=self._N(key), **self.params(key))
                  for key in self._keys(self.solutions)]
        if not frames:
            return pd.DataFrame()
        out = pd.concat(frames, ignore_index=True)
        lead = ["N", *self.grid]
        return out[[*lead, *[c for c in out.columns if c not in lead]]]

    @cached_property
    def moments(self) -> pd.DataFrame:
        """``N, <grid parameters>, k, variable, mean, variance``."""
        return self._stack("moments")

    @cached_property
    def coefficients(self) -> pd.DataFrame:
        """``N, <grid parameters>, k, variable, basis, value`` (orthonormal)."""
        return self._stack("coefficients")

    @cached_property
    def summary(self) -> pd.DataFrame:
        """``N, cost, status, iterations, build_s, solve_s, <grid parameters>``: one row per point.

        A failed point (``errors="record"``) has its status, ``cost`` NaN and NaN timings.
        """
        rows = []
        for key in self._keys([*self.solutions, *self.failures]):
            if key in self.solutions:
                s = self.solutions[key]
                row = {"N": self._N(key), "cost": s.cost, "status": s.status,
                       "iterations": s.stats.get("iterations"), "build_s": s.stats.get("build_s"),
                       "solve_s": s.stats.get("solve_s")}
            else:
                e = self.failures[key]
                row = {"N": self._N(key), "cost": math.nan, "status": e.status, "iterations": e.iterations,
                       "build_s": math.nan, "solve_s": math.nan}
            rows.append({**row, **self.params(key)})
        return pd.DataFrame(rows, columns=[*_SUMMARY, *self.grid])

    @cached_property
    def attempts(self) -> pd.DataFrame:
        """``N, <grid parameters>, attempt, <the fields of an Attempt>``: one row per solver run of
        every point, solved or failed (:attr:`Solution.stats.attempts <stochtp.records.SolverStats>`,
        ``SolveError.attempts``), ``attempt`` numbering the runs of a point from 0.

        Examples
        --------
        >>> import stochtp as st
        >>> sw = st.sweep(st.examples.scalar_noise(), [4, 8], progress=False)
        >>> sw.attempts[["N", "attempt", "method", "outcome"]].values.tolist()
        [[4, 0, 'conic', 'accepted'], [8, 0, 'conic', 'accepted']]
        """
        frames = []
        for key in self._keys([*self.solutions, *self.failures]):
            runs = self.solutions[key].stats.attempts if key in self.solutions else self.failures[key].attempts
            frame = Attempt.frame(runs)
            frame.insert(0, "attempt", np.arange(len(frame)))
            frames.append(frame.assign(N=self._N(key), **self.params(key)))
        columns = ["N", *self.grid, "attempt", *Attempt.frame(()).columns]
        if not frames:
            return pd.DataFrame(columns=columns)
        return pd.concat(frames, ignore_index=True)[columns]

    @property
    def ok(self) -> bool:
        """Whether every point was solved."""
        return not self.failures

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> pd.DataFrame:
        """Draw ``n`` realisations of every solved point.

        Each point draws from its own stream ``SeedSequence(seed, spawn_key=(N, crc32(params)))``,
        so the samples depend only on ``seed`` and the point, not on the order or place of solving.
        Without a ``seed`` (as in :meth:`Solution.sample`) the root entropy is fresh, one for the
        whole call; a ``Generator`` gives it by one draw.

        Parameters
        ----------
        n : int
            The number of realisations of each point, ``>= 1``.
        seed : int or numpy.random.Generator, optional
            The root seed, a non-negative integer.

        Returns
        -------
        DataFrame
            ``N, <grid parameters>, sample, k, variable, value``.

        Examples
        --------
        >>> import stochtp as st
        >>> sw = st.sweep(st.examples.scalar_noise(), [4, 8], progress=False)
        >>> sw.sample(3, seed=1).equals(sw.sample(3, seed=1))
        True
        """
        if seed is None:
            seed = np.random.SeedSequence().entropy
        elif isinstance(seed, np.random.Generator):
            seed = int(seed.integers(0, 2 ** 63))
        elif isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ProblemError(f"seed: expected a non-negative integer, a numpy Generator or None, got {seed!r}")
        if not self.solutions:
            raise ProblemError("sample: the sweep has no solved point to sample")
        frames = []
        for key in self._keys(self.solutions):
            params = self.params(key)
            stream = np.random.SeedSequence(int(seed), spawn_key=(self._N(key), _crc(params)))
            frames.append(self.solutions[key].sample(n, np.random.default_rng(stream))
                          .assign(N=self._N(key), **params))
        out = pd.concat(frames, ignore_index=True)
        lead = ["N", *self.grid]
        return out[[*lead, *[c for c in out.columns if c not in lead]]]

    def __getitem__(self, key) -> Solution:
        """The :class:`Solution` of a point: ``sw[N]`` without a grid, ``sw[N, *values]`` with one.

        A failed point raises its error; an unknown key a ``KeyError`` that names the valid keys.
        """
        try:
            if key in self.failures:
                raise self.failures[key]
            return self.solutions[key]
        except (KeyError, TypeError):  # TypeError: an unhashable key
            pass
        raise KeyError(self._key_message(key)) from None

    def _key_message(self, key) -> str:
        keys = self._keys([*self.solutions, *self.failures])
        shown = ", ".join(map(repr, keys[:6])) + (f", ... ({len(keys)} in all)" if len(keys) > 6 else "")
        form = f"(N, {', '.join(self.grid)})" if self.grid else "N"
        hint = ""
        if self.grid and not isinstance(key, tuple):
            hint = f"; a sweep over the grid {list(self.grid)} is indexed by tuples {form}"
            if keys and isinstance(keys[0], tuple):
                hint += f", e.g. sw[{', '.join(map(repr, keys[0]))}]"
        elif not self.grid and isinstance(key, tuple):
            hint = "; a sweep without a grid is indexed by the horizon N alone"
        return f"no point {key!r} in the sweep{hint}; valid keys {form}: {shown or 'none'}"


def _crc(params: Mapping[str, Any]) -> int:
    return zlib.crc32(repr(sorted(params.items())).encode())


# --- points -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Point:
    N: int
    params: tuple[tuple[str, Any], ...]

    @property
    def key(self):
        return (self.N, *[v for _, v in self.params]) if self.params else self.N

    @property
    def name(self) -> str:
        """The point's file name in a store, e.g. ``N=40_gamma=10000.0``."""
        text = "_".join([f"N={self.N}", *[f"{k}={v!r}" for k, v in self.params]])
        safe = re.sub(r"[^A-Za-z0-9.+\-=_]", "_", text)
        return safe if safe == text else f"{safe}_{zlib.crc32(text.encode()):08x}"


def _plain_stats(stats: SolverStats) -> dict:
    return SolverStats.from_mapping(stats).as_dict()


def _failure(exc: SolveError) -> dict:
    return {"ok": False, "error": type(exc).__name__, "message": str(exc), "status": exc.status,
            "iterations": exc.iterations, "horizon": exc.horizon,
            "runs": [a.as_dict() for a in getattr(exc, "attempts", ())]}


def _error_from(record: Mapping[str, Any]) -> SolveError:
    cls = getattr(_errors, str(record.get("error")), SolveError)
    if not (isinstance(cls, type) and issubclass(cls, SolveError)):
        cls = SolveError
    error = cls(record.get("message", ""), status=record.get("status", "unknown"),
                iterations=record.get("iterations"), horizon=record.get("horizon"))
    error.attempts = [Attempt.from_dict(a) for a in record.get("runs") or ()]
    return error


def solve_point(spec: dict, N: int, method: str = "auto", settings: Settings | None = None) -> dict:
    """Solve one point from its plain spec and return plain data (the task an executor runs).

    Returns ``{"ok": True, "X", "U", "status", "cost", "stats"}`` (``stats`` as plain data,
    :meth:`~stochtp.records.SolverStats.as_dict`) or, for a failed solve,
    ``{"ok": False, "error", "message", "status", "iterations", "horizon", "runs"}`` (``runs`` the
    solver runs of the call, :meth:`~stochtp.Attempt.as_dict`).

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.sweep import solve_point
    >>> out = solve_point(st.examples.scalar_noise().to_spec(), 6)
    >>> out["ok"], out["X"].shape
    (True, (7, 1, 8))
    """
    problem = problem_from_dict(spec)
    try:
        sol = solve(problem, N, method=method, settings=settings)
    except SolveError as exc:
        return _failure(exc)
    return {"ok": True, "X": sol.X, "U": sol.U, "status": sol.status, "cost": sol.cost,
            "stats": _plain_stats(sol.stats), "feedback": sol.feedback}


# --- the sweep --------------------------------------------------------------------------------

def sweep(problem: StochasticLQ | Callable[..., StochasticLQ], horizons: Iterable[int], *,
          method: str = "auto", settings: Settings | None = None, executor: Executor | None = None, store: str | Path | None = None, progress: bool = True,
          errors: str = "raise", grid: Mapping[str, Sequence[Any]] | None = None,
          retry_failed: bool = True) -> Sweep:
    """Solve ``problem`` for every horizon in ``horizons`` (and every point of ``grid``).

    Parameters
    ----------
    problem : StochasticLQ, or a function ``make_problem(**params) -> StochasticLQ``
        With a :class:`StochasticLQ`, ``grid`` may hold ``gamma`` (weight of every variance
        penalty) and ``prob`` (probability of every chance constraint); with a function, any
        keyword parameters it accepts.
    horizons : iterable of int
        The distinct horizons ``N`` to solve for.
    method, settings
        As in :func:`stochtp.solve`.
    executor : concurrent.futures.Executor, optional
        Where to solve the points (``ProcessPoolExecutor(k)``, or a dask ``Client.get_executor()``);
        in this process, one point after the other, by default.
    store : path, optional
        A results directory: each finished point is written atomically and points already solved
        there are loaded instead of solved again.  A failed point is recorded with why it failed
        (``error``, ``status``, ``message``, ``iterations``, the solver ``runs`` of the call and the
        number of ``attempts`` at the point in its manifest entry).  A store of another problem, method or stochtp version is refused
        (:class:`~stochtp.store.StoreError`).
    progress : bool
        Show a tqdm progress bar.
    errors : {"raise", "record"}
        ``"raise"`` stops at the first failed point with its typed error; ``"record"`` records it
        (status in :attr:`Sweep.summary`, cost NaN, the error in :attr:`Sweep.failures`) and goes on.
    grid : dict, optional
        ``name -> list of values``; the sweep runs over horizons × the Cartesian product.
    retry_failed : bool
        With a ``store``: solve again the points it holds as failed (default; they are listed in
        :attr:`Sweep.retried`), or, with ``False``, read them back as failed without calling the
        solver (they are then in :attr:`Sweep.loaded` and :attr:`Sweep.failures`).

    Returns
    -------
    Sweep
        The solutions (and failures) of every point.

    Examples
    --------
    >>> import stochtp as st
    >>> sw = st.sweep(st.examples.scalar_noise(), [3, 6], progress=False)
    >>> list(sw.summary["N"])
    [3, 6]
    >>> sw = st.sweep(st.examples.cstr_variance(), [10], grid={"gamma": [0.0, 1e4]}, progress=False)
    >>> list(sw.summary.columns)
    ['N', 'cost', 'status', 'iterations', 'build_s', 'solve_s', 'gamma']
    """
    if isinstance(problem, PolynomialOCP):  # Galerkin PCE, one horizon after the other
        if grid or store is not None or executor is not None or method not in ("auto", "galerkin"):
            raise ProblemError("problem: a PolynomialOCP is swept over horizons only (no grid, store, executor; "
                               "method 'galerkin')")
        return polynomial_sweep(problem, horizons, settings=settings, progress=progress, errors=errors)
    base = problem if isinstance(problem, StochasticLQ) else None
    if base is None and not callable(problem):
        raise ProblemError(f"problem: expected a st.StochasticLQ or a function make_problem(**params), "
                           f"got {type(problem).__name__}")
    if base is None and not grid:
        raise ProblemError("grid: a function make_problem(**params) needs a grid of parameters")
    hs = _horizons(horizons)
    if not isinstance(method, str) or (method != "auto" and method not in METHODS):
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    if errors not in _ERRORS:
        raise ProblemError(f"errors: expected one of {list(_ERRORS)}, got {errors!r}")
    if not isinstance(retry_failed, (bool, np.bool_)):
        raise ProblemError(f"retry_failed: expected True or False, got {retry_failed!r}")
    if executor is not None and not isinstance(executor, Executor):
        raise ProblemError(f"executor: expected a concurrent.futures.Executor, got {type(executor).__name__}")
    settings = resolve_settings(settings)

    # every point's problem is built (and validated) here, before any solve
    combos = grid_points(grid)
    problems: list[StochasticLQ] = []
    for params in combos:
        if base is not None:
            p = with_parameters(base, params) if params else base
        else:
            try:
                p = problem(**params)
            except TypeError as exc:  # e.g. a grid name the function does not take
                raise ProblemError(f"grid: make_problem(**{params}) failed: {exc}") from None
            if not isinstance(p, StochasticLQ):
                raise ProblemError(f"problem: make_problem(**{params}) returned {type(p).__name__}, "
                                   "expected a st.StochasticLQ")
        problems.append(p)
    points = [(_Point(N, tuple(params.items())), p) for params, p in zip(combos, problems, strict=True) for N in hs]
    if executor is not None and not all(p.iid for _, p in points):
        raise ProblemError("executor: a problem with callable (non-i.i.d.) noise has no plain spec to ship; "
                           "run it without an executor")

    out = Sweep(base, grid={k: list(v) for k, v in (grid or {}).items()}, order=[pt.key for pt, _ in points])
    db = None
    if store is not None:
        if not all(p.iid for _, p in points):
            raise ProblemError("store: a problem with callable (non-i.i.d.) noise has no plain spec to store")
        identity = {"spec_hash": base.spec_hash() if base is not None else None,
                    "make_problem": None if base is not None else getattr(problem, "__qualname__", repr(problem)),
                    "method": method, "grid": list(out.grid)}
        if settings.changed():  # only settings that differ from the defaults: stores of before stay readable
            identity["settings"] = {k: repr(v) for k, v in sorted(settings.changed().items())}
        db = ResultStore(store, identity, problem=base.to_spec() if base is not None else None)

    try:
        _run(points, db, out, method, settings, executor, progress, errors,
             bool(retry_failed))
    finally:
        if db is not None:
            db.close()
    return out


def _run(points, db, out, method, settings, executor, progress, errors,
         retry_failed) -> None:
    pending = []
    finished = db.finished if db is not None else {}
    for pt, p in points:
        entry = finished.get(pt.name)
        if entry is not None and retry_failed and "file" not in entry:
            _check_point(db, pt, p, entry)
            out.retried.add(pt.key)
            pending.append((pt, p))
        elif entry is not None:
            _load_point(db, pt, p, out, errors)
        else:
            pending.append((pt, p))

    from tqdm import tqdm

    bar = tqdm(total=len(points), initial=len(points) - len(pending), desc="sweep", unit="point",
               disable=not progress, leave=False)
    try:
        if executor is None:
            for pt, p in pending:
                try:
                    sol = solve(p, pt.N, method=method, settings=settings)
                except SolveError as exc:
                    _record_failure(db, pt, p, exc, out, errors)
                else:
                    _record_solution(db, pt, sol, out)
                bar.update()
        else:
            futures = {executor.submit(solve_point, p.to_spec(), pt.N, method, settings): (pt, p)
                       for pt, p in pending}
            try:
                for fut in as_completed(futures):
                    pt, p = futures[fut]
                    res = fut.result()
                    if res["ok"]:
                        sol = Solution(p, pt.N, lift(p, pt.N), res["X"], res["U"], status=res["status"],
                                       stats=res["stats"], cost=res["cost"], feedback=res.get("feedback"))
                        _record_solution(db, pt, sol, out)
                    else:
                        _record_failure(db, pt, p, _error_from(res), out, errors)
                    bar.update()
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    finally:
        bar.close()


def _entry(pt: _Point, p: StochasticLQ) -> dict:
    return {"N": pt.N, "params": dict(pt.params), "spec_hash": p.spec_hash()}


def _record_solution(db: ResultStore | None, pt: _Point, sol: Solution, out: Sweep) -> None:
    if db is not None:
        stats = _plain_stats(sol.stats)
        entry = {**_entry(pt, sol.problem), "status": sol.status, "cost": sol.cost,
                 "iterations": stats.get("iterations"), "build_s": stats.get("build_s"),
                 "solve_s": stats.get("solve_s"), "attempts": _attempts(db, pt)}
        meta = {"N": pt.N, "params": dict(pt.params), "status": sol.status, "cost": sol.cost, "stats": stats,
                "spec": sol.problem.to_spec(), "spec_hash": sol.problem.spec_hash()}
        db.write(pt.name, entry, sol.X, sol.U, meta)
    out.solutions[pt.key] = sol


def _attempts(db: ResultStore, pt: _Point) -> int:
    """How many times the point has been solved, this time included."""
    before = db.finished.get(pt.name)
    return 1 if before is None else int(before.get("attempts", 1)) + 1


def _record_failure(db: ResultStore | None, pt: _Point, p: StochasticLQ, exc: SolveError, out: Sweep,
                    errors: str) -> None:
    if db is not None:  # recorded with its reason before any raise, so the store tells why it failed
        db.write(pt.name, {**_entry(pt, p), **_failure(exc), "attempts": _attempts(db, pt)})
    if errors == "raise":
        raise exc
    out.failures[pt.key] = exc


def _check_point(db: ResultStore, pt: _Point, p: StochasticLQ, entry: Mapping[str, Any]) -> None:
    if entry.get("spec_hash") != p.spec_hash():
        raise StoreError(f"store {db.path}: point {pt.name} was solved for another problem spec "
                         f"({entry.get('spec_hash')} there, {p.spec_hash()} here); refusing to mix results")


def _load_point(db: ResultStore, pt: _Point, p: StochasticLQ, out: Sweep, errors: str) -> None:
    entry, X, U, meta = db.read(pt.name)
    _check_point(db, pt, p, entry)
    out.loaded.add(pt.key)
    if X is None:
        exc = _error_from(entry)
        if errors == "raise":
            raise exc
        out.failures[pt.key] = exc
        return
    out.solutions[pt.key] = Solution(p, pt.N, lift(p, pt.N), X, U, status=meta["status"], stats=meta["stats"],
                                     cost=meta["cost"])


def load_sweep(store: str | Path) -> Sweep:
    """Read every finished point of a results directory into a :class:`Sweep` (nothing is solved).

    Each point's problem is rebuilt from the spec stored with it, and :attr:`Sweep.problem` (the base
    problem, grid parameters not applied) from the store's manifest; it is ``None`` only for a sweep
    of a function ``make_problem`` (or a store written before the manifest kept the base problem,
    with a grid).  A store written by another stochtp version is refused with a
    :class:`~stochtp.store.StoreError`.

    Parameters
    ----------
    store : str or Path
        The results directory of a :func:`sweep` with ``store=``.

    Returns
    -------
    Sweep
        The points of the store, solved or failed; :attr:`Sweep.loaded` holds them all.

    Examples
    --------
    >>> import tempfile, stochtp as st
    >>> d = tempfile.mkdtemp()
    >>> _ = st.sweep(st.examples.scalar_noise(), [3, 6], store=d, progress=False)
    >>> sorted(st.load_sweep(d).solutions)
    [3, 6]
    >>> g = tempfile.mkdtemp()
    >>> _ = st.sweep(st.examples.cstr_variance(), [5], grid={"gamma": [0.0, 1e2]}, store=g, progress=False)
    >>> st.load_sweep(g).problem.spec_hash() == st.examples.cstr_variance().spec_hash()
    True
    """
    path = Path(store)
    db = ResultStore.existing(path)
    names = db.identity.get("grid") or []
    out = Sweep(None, grid={n: [] for n in names})
    for name, entry in db.finished.items():
        params = tuple((n, entry["params"][n]) for n in names)
        pt = _Point(int(entry["N"]), params)
        for n, v in params:
            if v not in out.grid[n]:
                out.grid[n].append(v)
        out.order.append(pt.key)
        _, X, U, meta = db.read(name)
        out.loaded.add(pt.key)
        if X is None:
            out.failures[pt.key] = _error_from(entry)
            continue
        p = problem_from_dict(meta["spec"])
        if p.spec_hash() != meta["spec_hash"]:
            raise StoreError(f"store {path}: point {name} does not rebuild its stored problem spec")
        out.solutions[pt.key] = Solution(p, pt.N, lift(p, pt.N), X, U, status=meta["status"],
                                         stats=meta["stats"], cost=meta["cost"])
    spec = db.problem_spec
    if spec is not None:
        base = problem_from_dict(spec)
        if base.spec_hash() != db.identity.get("spec_hash"):
            raise StoreError(f"store {path}: the base problem in {MANIFEST} does not match its spec_hash "
                             f"({base.spec_hash()} rebuilt, {db.identity.get('spec_hash')} recorded)")
        out.problem = base
    elif db.identity.get("spec_hash") and out.solutions and not names:
        out.problem = next(iter(out.solutions.values())).problem
    out.order.sort(key=lambda k: (k[1:], k[0]) if isinstance(k, tuple) else k)
    return out


def _horizons(horizons) -> list[int]:
    """The distinct horizons, in increasing order (a ProblemError naming ``horizons`` otherwise)."""
    try:
        hs = sorted({check_horizon(N, "horizons") for N in horizons})
    except TypeError:
        raise ProblemError(f"horizons: expected an iterable of positive integers, got {horizons!r}") from None
    if not hs:
        raise ProblemError("horizons: expected at least one horizon")
    return hs


# -- polynomial dynamics -------------------------------------------------------------------------------
def polynomial_sweep(problem: PolynomialOCP, horizons, *, settings: Settings | None = None,
                     progress: bool = False, errors: str = "raise", warm_start: bool = True) -> Sweep:
    """Solve a :class:`~stochtp.PolynomialOCP` for every horizon (``st.sweep``'s path for it).

    Parameters
    ----------
    problem : PolynomialOCP
    horizons : iterable of int
    settings
        As in :func:`stochtp.solve`.
    progress : bool
        Show a tqdm progress bar.
    errors : {"raise", "record"}
        Stop at the first failed horizon with its typed error, or record it in
        :attr:`Sweep.failures` and go on.
    warm_start : bool
        Start each horizon's NLP from the solution of the one before, stretched at its middle
        (:meth:`~stochtp.transcribe.galerkin.GalerkinTranscription.guess_from`); the horizons run in
        increasing order.

    Returns
    -------
    Sweep
        ``solutions`` maps ``N`` to a :class:`~stochtp.PolynomialSolution`.
    """
    from .transcribe.galerkin import solve_galerkin

    if not isinstance(problem, PolynomialOCP):
        raise ProblemError(f"problem: expected a st.PolynomialOCP, got {type(problem).__name__}")
    if errors not in ("raise", "record"):
        raise ProblemError(f"errors: expected one of ['raise', 'record'], got {errors!r}")
    hs = _horizons(horizons)
    out = Sweep(problem, order=list(hs))
    iterator = hs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(hs, desc="galerkin sweep")
    previous = None  # each horizon starts from the one before, stretched at its middle (the turnpike)
    for N in iterator:
        try:
            out.solutions[N] = previous = solve_galerkin(
                problem, N, settings=settings, guess_from=previous if warm_start else None)
        except SolveError as exc:
            if errors == "raise":
                raise
            out.failures[N] = exc
    return out
