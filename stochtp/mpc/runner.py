"""``st.mpc``: the closed-loop Monte Carlo, its runs in chunks through an executor, each chunk advanced
in lockstep by one controller."""

from __future__ import annotations

import json
import time
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..distributions import Deterministic
from ..errors import InfeasibleError, ProblemError, SolveError
from ..methods import METHODS
from ..polynomial import PolynomialOCP
from ..problem import StochasticLQ, problem_from_dict
from ..settings import Settings, resolve_settings
from ..solve import check_horizon
from .controller import _STALLED, EXPLICIT, NOT_REACHED, RESOLVED, SOFTENED, _Controller
from .polynomial import polynomial_mpc
from .result import ClosedLoop
from .screen import _rows_times


def _count(value, argname: str, what: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ProblemError(f"{argname}: expected a positive integer number of {what}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class _Task:
    """What a worker needs, as plain data: the problem's spec, the runs and their seeds."""

    problem: Any  # a StochasticLQ in-process, its plain spec (dict) for a worker process
    N: int
    steps: int
    runs: tuple[int, ...]
    seeds: tuple[tuple[Any, tuple[int, ...]], ...]  # (entropy, spawn_key) of each run
    method: str
    screen: bool
    soften: float | None
    settings: Settings


def _draw(vc, size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` realisations ``(size, dim)`` of a random vector, through its germs."""
    if not vc.germs:
        return np.tile(vc.mean, (size, 1))
    return vc.from_germs(vc.sample_germs(size, rng))


#: Runs advanced in lockstep at once (each keeps a warm start while its block runs).
_LOCKSTEP = 256

# Controllers of a worker process, so that a worker builds its transcriptions once for all the chunks
# it runs: (problem spec hash, N, method, screen, soften, settings) -> (problem, controller).
_WORKER_CONTROLLERS: dict = {}


def _worker_controller(task: _Task):
    key = (json.dumps(task.problem, sort_keys=True, default=float), task.N, task.method, task.screen,
           task.soften, task.settings)
    if key not in _WORKER_CONTROLLERS:
        if len(_WORKER_CONTROLLERS) >= 4:
            _WORKER_CONTROLLERS.pop(next(iter(_WORKER_CONTROLLERS)))
        P = problem_from_dict(task.problem)
        _WORKER_CONTROLLERS[key] = (P, _Controller(P, task.N, method=task.method, screen=task.screen,
                                                   soften=task.soften, settings=task.settings))
    return _WORKER_CONTROLLERS[key]


def _failure(run: int, k: int, exc: SolveError) -> dict:
    return {"run": run, "k": k, "status": exc.status, "error": type(exc).__name__, "message": str(exc),
            "attempts": tuple(getattr(exc, "attempts", ()))}


def _softened(run: int, k: int, status: str, cause: tuple[int, int], detail: list[dict]) -> dict:
    """The row of :attr:`ClosedLoop.softened` of one softened step, from its rows of
    :attr:`ClosedLoop.softening` (one per chance constraint)."""
    violations = [d["violation"] for d in detail if np.isfinite(d["violation"])]
    return {"run": run, "k": k, "status": status, "constraint": cause[0], "step": cause[1],
            "slack": max((d["slack"] for d in detail), default=0.0),
            "slack_sum": float(sum(d["slack_sum"] for d in detail)),
            "violation": max(violations, default=0.0)}


def _run_chunk(task: _Task, ctrl: _Controller | None = None) -> dict:
    """Run the closed loop for the task's runs with one controller.

    In a worker process (``task.problem`` a spec) the controller is the worker's cached
    one; in-process the caller passes its own.
    """
    if ctrl is None:
        P, ctrl = _worker_controller(task)
    else:
        P = task.problem
    builds_before = ctrl.builds
    R, S, n, m, nw = len(task.runs), task.steps, P.n, P.m, P.nw
    X = np.full((R, S + 1, n), np.nan)
    U = np.full((R, S, m), np.nan)
    W = np.empty((R, S, nw))
    secs = np.full((R, S), np.nan)
    path = np.full((R, S), NOT_REACHED, dtype=np.int8)
    iters = np.zeros((R, S), dtype=np.int32)
    failures, softened, softening = [], [], []
    A, B, E = P.A, P.B, P.E
    noise = P.noise(0)
    for i, (entropy, key) in enumerate(task.seeds):
        rng = np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=key))
        X[i, 0] = _draw(P.x0, 1, rng)[0]
        W[i] = _draw(noise, S, rng)
    # the runs advance in lockstep, in blocks of at most _LOCKSTEP runs (which bounds the memory of
    # their warm starts): one batched explicit check per step, the OCP re-solved only for the runs
    # whose explicit solution is not the optimum
    for lo in range(0, R, _LOCKSTEP):
        ctrl.reset()
        alive = np.zeros(R, dtype=bool)
        alive[lo:lo + _LOCKSTEP] = True
        for k in range(S):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            t0 = time.perf_counter()
            u_exp, ok = ctrl.explicit_inputs(X[idx, k])
            batch_s = time.perf_counter() - t0
            U[idx[ok], k] = u_exp[ok]
            path[idx[ok], k] = EXPLICIT
            secs[idx, k] = batch_s / idx.size  # the batched check, shared by the runs it served
            for i in idx[~ok]:
                t0 = time.perf_counter()
                try:
                    U[i, k], iters[i, k] = ctrl.ocp_input(X[i, k], i)
                    path[i, k] = RESOLVED
                except InfeasibleError as exc:
                    cause = ctrl.infeasibility(exc, X[i, k]) if ctrl.soften is not None else None
                    if cause is None:
                        failures.append(_failure(task.runs[i], k, exc))
                        alive[i] = False
                    else:
                        try:
                            U[i, k], largest, total, iters[i, k] = ctrl.soft_input(X[i, k])
                            path[i, k] = SOFTENED
                            detail = ctrl.softened_rows(task.runs[i], k, X[i, k], largest, total)
                            softening.extend(detail)
                            softened.append(_softened(task.runs[i], k, exc.status, cause, detail))
                        except SolveError as soft_exc:
                            failures.append(_failure(task.runs[i], k, soft_exc))
                            alive[i] = False
                except SolveError as exc:
                    # a conic solve that stalls at the boundary of feasibility, with neither an optimum
                    # nor a certificate: the softened SOCP decides (its optimum is the hard one where
                    # that exists, the penalty being exact)
                    stalled = ctrl.soften is not None and ctrl.kind == "conic" and exc.status in _STALLED
                    try:
                        if not stalled:
                            raise exc
                        U[i, k], largest, total, iters[i, k] = ctrl.soft_input(X[i, k])
                        path[i, k] = SOFTENED
                        detail = ctrl.softened_rows(task.runs[i], k, X[i, k], largest, total)
                        softening.extend(detail)
                        softened.append(_softened(task.runs[i], k, exc.status, (-1, -1), detail))
                    except SolveError as final:
                        failures.append(_failure(task.runs[i], k, final))
                        alive[i] = False
                secs[i, k] += time.perf_counter() - t0
            go = idx[alive[idx]]
            X[go, k + 1] = _rows_times(X[go, k], A) + _rows_times(U[go, k], B) + _rows_times(W[go, k], E)
    return {"runs": np.asarray(task.runs), "X": X, "U": U, "W": W, "solve_s": secs, "path": path,
            "iterations": iters, "failures": failures, "softened": softened, "softening": softening,
            "builds": ctrl.builds - builds_before}


def mpc(problem: StochasticLQ, N: int, steps: int, *, runs: int = 1,
        seed: int | np.random.SeedSequence | None = None, x0=None, executor: Executor | None = None,
        progress: bool = True, method: str = "auto", screen: bool = True, chunks: int | None = None,
        settings: Settings | None = None) -> ClosedLoop:
    """Closed-loop stochastic MPC on the PCE OCP, over ``runs`` noise realisations.

    At each step the OCP of horizon ``N`` is solved from the measured state (transcribed
    once and re-solved with that state as its parameter), the mean of ``U(0)`` is applied
    and the real noise is drawn from the problem's noise law.  Every argument after
    ``steps`` is keyword-only.

    Parameters
    ----------
    problem : StochasticLQ
        With i.i.d. noise.  Its ``x0`` is the law of the initial state unless ``x0`` is given.
    N : int
        Prediction horizon.
    steps : int
        Closed-loop steps per run (``steps ≥ 1``).
    runs : int
        Independent realisations (initial state and noise).
    seed : int or numpy.random.SeedSequence, optional
        Per-run seeds are ``SeedSequence(seed).spawn(runs)``: results do not depend on the
        executor or the chunking.
    x0 : array_like (n,) or distributions, optional
        A fixed initial state, or one distribution per state / a ``MultivariateNormal``
        (each run draws its own initial state).  Default: the problem's ``x0``.
    executor : concurrent.futures.Executor, optional
        Runs are split into chunks and submitted as plain specs; each worker process builds
        its transcriptions once (kept for its later chunks) and runs the chunks' runs.
        ``None`` runs in this process.
    progress : bool
        Show a tqdm progress bar.
    method : str
        The solve method of the OCP re-solves, as in :func:`stochtp.solve`: ``"auto"`` (the
        default: the convex SOCP, ``"conic"``, with chance constraints, the closed form
        without), ``"conic"``, or an IPOPT NLP, ``"pce"`` (warm-started from the run's
        previous NLP step) or ``"moment"``.
    screen : bool
        Try the explicit (unconstrained-optimiser) solution first; it is the exact optimum
        whenever it satisfies the tightened chance constraints (see the module notes), within
        the margin ``settings.mpc.screen_margin``.
    chunks : int, optional
        Number of chunks for an executor (default: 4 per worker, at most ``runs``).
    settings : Settings or dict, optional
        The settings of every OCP solve, as in :func:`stochtp.solve` (Clarabel's for the conic
        re-solves and the softened SOCP, IPOPT's for the NLPs, the retry ladder, the tolerances of
        the checks, the scaling bands) and of the closed loop (``settings.mpc``: the screen's margin,
        the penalty weight ``soften`` of softened steps, ``None`` to stop a run at an infeasible
        step instead); the defaults when omitted.

    Returns
    -------
    ClosedLoop
        The states, inputs and noise of every run, the path each step took, the softened steps and
        the failures.

    Raises
    ------
    ProblemError
        Bad arguments (``steps < 1``, ``runs < 1``, a wrong ``x0``, non-i.i.d. noise, a
        ``soften`` that is not a positive number).  A failed OCP from a measured state is not
        raised: it is softened (see ``soften``) or recorded in :attr:`ClosedLoop.failures`
        (run, step, status) and that run stops.

    Examples
    --------
    >>> import stochtp as st
    >>> cl = st.mpc(st.examples.cstr(), 10, 5, runs=3, seed=1, progress=False)
    >>> cl.states.shape, len(cl.failures), len(cl.softened)
    ((3, 6, 2), 0, 0)
    """
    if isinstance(problem, PolynomialOCP):  # the true nonlinear plant: stochtp.mpc.polynomial
        return polynomial_mpc(problem, N, steps, runs=runs, seed=seed, x0=x0, executor=executor, chunks=chunks,
                              settings=settings, progress=progress)
    t_start = time.perf_counter()
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    N = check_horizon(N)
    steps = _count(steps, "steps", "closed-loop steps")
    runs = _count(runs, "runs", "runs")
    if not problem.iid:
        raise ProblemError("problem: closed-loop MPC needs i.i.d. noise (w given as distributions), "
                           "got a callable w")
    if x0 is not None:
        arr = None
        try:
            arr = np.asarray(x0, dtype=float)
        except (TypeError, ValueError):
            pass
        if arr is not None and arr.ndim <= 1:
            arr = np.atleast_1d(arr)
            if arr.shape != (problem.n,) or not np.all(np.isfinite(arr)):
                raise ProblemError(f"x0: expected a finite initial state of shape ({problem.n},) or one "
                                   f"distribution per state, got {x0!r}")
            x0 = [Deterministic(float(v)) for v in arr]
        problem = problem.replace(x0=x0)
    if not isinstance(method, str) or (method != "auto" and method not in METHODS):
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    settings = resolve_settings(settings)
    soften = settings.mpc.soften
    if executor is not None and not isinstance(executor, Executor):
        raise ProblemError(f"executor: expected a concurrent.futures.Executor or None, got {type(executor).__name__}")
    if chunks is not None:
        chunks = _count(chunks, "chunks", "chunks")
    if isinstance(seed, np.random.SeedSequence):  # a copy: the same SeedSequence gives the same runs
        root = np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size)
    else:
        root = np.random.SeedSequence(seed)
    children = root.spawn(runs)
    seeds = tuple((c.entropy, tuple(c.spawn_key)) for c in children)

    def task(idx, ship):
        return _Task(problem.to_spec() if ship else problem, N, steps, tuple(int(i) for i in idx),
                     tuple(seeds[i] for i in idx), method, bool(screen), soften, settings)

    from tqdm import tqdm

    bar = tqdm(total=runs, desc=f"mpc N={N}", disable=not progress, leave=False)
    results = []
    try:
        if executor is None:
            ctrl = _Controller(problem, N, method=method, screen=screen, soften=soften, settings=settings)
            per = max(1, runs // 20) if progress else runs
            for lo in range(0, runs, per):
                results.append(_run_chunk(task(range(lo, min(runs, lo + per)), ship=False), ctrl))
                bar.update(len(results[-1]["runs"]))
        else:
            workers = int(getattr(executor, "_max_workers", 2) or 2)
            if chunks is None:
                chunks = min(runs, 4 * workers)
            chunks = min(chunks, runs)
            parts = np.array_split(np.arange(runs), chunks)
            futures = [executor.submit(_run_chunk, task(part, ship=True)) for part in parts]
            for fut in as_completed(futures):
                results.append(fut.result())
                bar.update(len(results[-1]["runs"]))
    finally:
        bar.close()
    return ClosedLoop._from_chunks(problem, N, steps, results, seed=root, method=method, screen=screen,
                                   soften=soften, wall_s=time.perf_counter() - t_start)
