"""Closed-loop stochastic MPC on the PCE OCP: Monte Carlo over realisations, and the
turnpike-based performance check against the optimal stationary distribution.

At each step of each run the OCP of horizon ``N`` is solved from the measured
(deterministic) state, its first input is applied, and the real noise is drawn from
the problem's noise law.  Because the measured state is deterministic, ``U(0)`` has
only its mean coefficient (causality), which is the applied input.

The OCP is transcribed once per horizon (and per worker process) and re-solved with the
measured state as its parameter (the mean of ``X(0)``).  With chance constraints the
default method (``"auto"``) is the convex second-order cone program of
:mod:`stochtp.transcribe.conic`, solved by Clarabel; ``method="pce"`` or ``"moment"``
re-solve an IPOPT NLP instead, warm-started from the run's previous NLP step.

**Explicit screen.**  Without its chance constraints the causal PCE problem
(:class:`~stochtp.transcribe.causal.CausalQP`) is an equality-constrained convex QP whose
optimiser is an affine function ``z(p) = z_0 + Z p`` of the measured state ``p`` (one
sparse KKT factorisation per horizon, of the matrices of the transcription the re-solves
use, so the screen builds nothing of its own).  The full OCP is convex, so when ``z(p)``
satisfies every tightened chance constraint it *is* the optimum; otherwise the OCP is
re-solved.  The check is conservative: a state whose ``z(p)`` comes within
``Settings.screen_margin`` (``1e-9``, relative to ``max(1, |bound|)``) of a tightened bound is
re-solved too.  ``screen=False`` re-solves at every step.  The runs of a chunk advance in
lockstep, so the explicit check is one batched evaluation per step; only the runs it does
not serve are re-solved.

**Softened steps.**  The noise may carry a run to a state from which no causal policy
satisfies the tightened chance constraints: the measured state itself lies outside a state
constraint, or the convex problem has a verified infeasibility certificate (Clarabel's, also
when an NLP method reports infeasibility, see :func:`stochtp.solve`).  Such a step does not
end the run: the *softened* SOCP, in which every tightened cone gets a slack ``t ≥ 0``
(``λ‖r‖ ≤ b − m + t``) and the cost the exact penalty ``ρ·Σt``, is solved from that state
and its first input applied (state constraints at ``k = 0`` concern the measured state,
which no input changes, and are not part of it).  For ``ρ`` above the largest multiplier
of the tightened cones the softened problem has the optimum of the hard one wherever that
exists; where the hard problem is infeasible a large ``ρ`` asks for little total violation
first and low cost second.  A conic re-solve that ends in neither an optimum nor a
certificate after the retries of :func:`stochtp.solve` (its ladder, ``Settings.conic_retries``;
typically from a state on the boundary of the feasible set) is softened too.  Every other
failure stops the run (recorded in
:attr:`ClosedLoop.failures`): a solver failure, an infeasibility that no state could avoid
(the noise alone defeating a two-sided constraint), and any infeasibility with
``soften=None``.

Each step's ``path`` is ``0`` explicit solution, ``1`` OCP re-solve, ``2`` softened OCP,
``-1`` not reached.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import time
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .distributions import Deterministic
from .errors import InfeasibleError, ProblemError, SolveError
from .lifting import lift
from .problem import StochasticLQ
from .scaling import problem_scaling
from .settings import SCREEN_MARGIN, Settings, resolve_settings
from .solve import SOLVER_OF, check_horizon, compiled, compiled_conic, solve
from .turnpike import gaussian_w2

__all__ = ["mpc", "ClosedLoop", "ClosedLoopSummary", "StationaryComparison", "plot_closed_loop"]

#: Clarabel statuses of a hard conic re-solve that decide nothing (no optimum, no certificate): the
#: step goes to the softened SOCP (measured: 1 step of 50 000 in the 1000 x 50 mass-spring-damper run,
#: a state on the boundary of feasibility, MaxIterations at every tolerance).
_STALLED = frozenset({"MaxIterations", "AlmostSolved", "InsufficientProgress", "NumericalError", "MaxTime"})

#: Default exact-penalty weight of softened steps (see :func:`mpc`).
SOFTEN = 1e4

#: Clarabel statuses accepted from a softened solve.  Its optimum at an infeasible state is
#: degenerate (slacks and cone sides active together), where Clarabel may stop at its reduced
#: tolerances (``AlmostSolved``); the first input is then as accurate (measured within 1e-10 of
#: the fully solved one), which is all a closed-loop step uses.
_SOFT_ACCEPTED = frozenset({"Solved", "AlmostSolved"})

#: Path codes of a closed-loop step.
EXPLICIT, RESOLVED, SOFTENED, NOT_REACHED = 0, 1, 2, -1


def _count(value, argname: str, what: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ProblemError(f"{argname}: expected a positive integer number of {what}, got {value!r}")
    return int(value)


def _penalty(value) -> float | None:
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) \
            or not (np.isfinite(value) and value > 0):
        raise ProblemError(f"soften: expected a positive finite penalty weight or None, got {value!r}")
    return float(value)


# --- one controller per worker: the OCP built once, re-solved from each measured state ------------

class _ExplicitMap:
    """The optimiser of the PCE OCP without its chance constraints, affine in the parameter, and the
    tightened chance constraints along it (the transcription's
    :meth:`~stochtp.transcribe.causal.CausalQP.explicit_screen`), so that a check costs a few small
    mat-vecs.

    The screen may be of the transcription of the scaled problem (:mod:`stochtp.scaling`): the
    measured state is then divided by ``x_scale`` and the input multiplied by ``u_scale``
    (powers of two, so exactly).  ``problem`` is the problem of that transcription.  ``margin``
    (``Settings.screen_margin``, :data:`~stochtp.settings.SCREEN_MARGIN`) makes the screen
    conservative: a state whose optimiser comes within ``margin·max(1, |bound|)`` of a tightened
    bound goes to the OCP.
    """

    def __init__(self, screen, problem: StochasticLQ, x_scale: np.ndarray | None = None,
                 u_scale: np.ndarray | None = None, margin: float = SCREEN_MARGIN):
        n, m = problem.n, problem.m
        self.x_scale = np.ones(n) if x_scale is None else np.asarray(x_scale, dtype=float)
        self.u_scale = np.ones(m) if u_scale is None else np.asarray(u_scale, dtype=float)
        self.s = screen
        self.grouped = screen.tightening.size > 0
        if self.grouped:
            # screen conservatively: a state within this margin of a bound goes to the OCP
            scale = np.maximum(1.0, np.maximum(np.abs(np.nan_to_num(screen.lower, posinf=0, neginf=0)),
                                               np.abs(np.nan_to_num(screen.upper, posinf=0, neginf=0))))
            self.margin = margin * scale
        # state constraints at k = 0 act on the measured state itself
        self.rows0 = [row for row in problem.chance_rows if not row.involves_input]

    def first_inputs(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First inputs ``(R, m)`` for measured states ``P`` ``(R, n)``, and the mask of the
        states whose unconstrained optimiser satisfies every tightened chance constraint
        (where the mask is False the input is not the optimum and must not be used)."""
        s = self.s
        P = P / self.x_scale[None, :]
        ok = np.ones(P.shape[0], dtype=bool)
        for row in self.rows0:
            y = _rows_times(P, row.c[None, :])[:, 0]
            if row.lower is not None:
                ok &= y >= row.lower
            if row.upper is not None:
                ok &= y <= row.upper
        if self.grouped:
            mean = s.mean0[None, :] + _rows_times(P, s.mean_p)
            var = s.var0[None, :] + _rows_times(P, s.var_p)
            for j in range(P.shape[1]):
                var += P[:, j, None] * _rows_times(P, s.var_pp[:, j, :])
            spread = s.tightening[None, :] * np.sqrt(np.clip(var, 0.0, None))
            ok &= np.all((mean - spread >= (s.lower + self.margin)[None, :])
                         & (mean + spread <= (s.upper - self.margin)[None, :]), axis=1)
        u = s.u0[None, :] + _rows_times(P, s.u_p)
        return u * self.u_scale[None, :], ok


def _rows_times(P: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``P @ M.T`` accumulated over the inner index in a fixed order, so that each row is
    bitwise the same whatever the number of rows (BLAS kernels round differently by size),
    which keeps the closed loop independent of how runs are batched."""
    out = np.zeros((P.shape[0], M.shape[0]))
    for j in range(P.shape[1]):
        out += P[:, j, None] * M[None, :, j]
    return out


class _Controller:
    """Receding-horizon controller: the OCP of one horizon from a measured state."""

    def __init__(self, problem: StochasticLQ, N: int, *, method: str, screen: bool, soften: float | None,
                 settings: Settings):
        self.ocp = problem.replace(x0=[Deterministic(float(v)) for v in problem.x0.mean])
        self.N, self.method = N, method
        # the method that actually re-solves ("auto" resolved as st.solve resolves it)
        self.kind = method if method != "auto" else ("conic" if self.ocp.chance_rows else "riccati")
        self.settings = settings
        self.soften = soften
        self.builds = 0
        self.screen = screen
        self.explicit = None  # built at the first step (so that the build is counted where it happens)
        self.warm: dict = {}  # run -> primal-dual point of its last NLP solve

    def reset(self):
        """Forget the warm starts (each run starts cold, so runs do not depend on their order)."""
        self.warm = {}

    def _transcription(self):
        """The causal QP of the re-solves (the scaled problem's, where :func:`stochtp.solve`
        scales), built as :func:`stochtp.scaling.run_scaled` builds it so that the screen and
        the re-solves share one cached transcription; its problem and the state and input factors."""
        lifting = lift(self.ocp, self.N)
        sc = problem_scaling(self.ocp, self.settings, solver=SOLVER_OF.get(self.kind))
        if sc.identity:
            problem, x_scale, u_scale = self.ocp, None, None
        else:
            problem, x_scale, u_scale = sc.problem, sc.x, sc.u
            lifting = dataclasses.replace(lifting, initial=lifting.initial / sc.x[:, None])
        if self.kind == "pce":
            qp, built = compiled(problem, self.N, lifting=lifting, settings=self.settings)
        else:
            qp, built = compiled_conic(problem, self.N, lifting=lifting, settings=self.settings)
        self.builds += int(built)
        return qp.explicit_screen(), problem, x_scale, u_scale

    def explicit_inputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Explicit first inputs for measured states ``X`` ``(R, n)`` and where they are optimal."""
        if not self.screen:
            return np.full((X.shape[0], self.ocp.m), np.nan), np.zeros(X.shape[0], dtype=bool)
        if self.explicit is None:
            self.explicit = _ExplicitMap(*self._transcription(), margin=self.settings.screen_margin)
        return self.explicit.first_inputs(X)

    def ocp_input(self, x: np.ndarray, run: int) -> tuple[np.ndarray, int]:
        """``(u, iterations)`` of the OCP re-solved from ``x`` (an NLP warm-started from the run's
        previous NLP step); raises :class:`SolveError` when the OCP fails.

        :func:`stochtp.solve` runs its own retries (the conic path's ladder,
        ``Settings.conic_retries``); a conic solve that ends in neither an optimum nor a
        certificate after them is softened by the caller.
        """
        sol = solve(self.ocp, self.N, method=self.method, settings=self.settings, x0_mean=x,
                    warm_start=self.warm.get(run))
        self.builds += int(sol.stats.get("build_s", 0.0) > 0.0)
        self.warm[run] = sol.stats.get("warm")
        return np.array(sol.input_mean[0], dtype=float), int(sol.stats.get("iterations") or 0)

    def infeasibility(self, exc: InfeasibleError, x: np.ndarray) -> tuple[int, int] | None:
        """``(constraint, step)`` of an infeasibility that the measured state ``x`` causes and that
        is proved (a verified certificate, or ``x`` itself outside a state constraint at ``k = 0``);
        ``None`` for any other (e.g. the noise alone defeating a constraint, whatever the state)."""
        cert = getattr(exc, "certificate", None)
        if cert is not None:
            return int(cert.constraint), int(cert.step)
        if exc.status == "infeasible_initial":
            for row in self.ocp.chance_rows:
                if row.involves_input:
                    continue
                y = float(row.c @ x)
                if (row.lower is not None and y < row.lower) or (row.upper is not None and y > row.upper):
                    return int(row.index), 0
        return None

    def measured_violation(self, x: np.ndarray) -> np.ndarray:
        """How far the measured state ``x`` lies outside the bounds of each chance constraint, one
        entry per ``problem.chance`` (in the constraint's units; 0 inside its bounds, NaN for a
        constraint on an input, which the measured state alone does not decide).  A measured state
        is deterministic, so its constraints at ``k = 0`` are the bounds themselves."""
        out = np.full(len(self.ocp.chance_rows), np.nan)
        for row in self.ocp.chance_rows:
            if row.involves_input:
                continue
            y = float(row.c @ x)
            below = row.lower - y if row.lower is not None else 0.0
            above = y - row.upper if row.upper is not None else 0.0
            out[row.index] = max(0.0, below, above)
        return out

    def soft_input(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``(u, largest slack, slack sum, iterations)`` of the softened SOCP from ``x``, the slacks
        per chance constraint (over its cones, in the constraint's units); raises
        :class:`SolveError` unless Clarabel solves it."""
        socp, built = compiled_conic(self.ocp, self.N, soft=self.soften, settings=self.settings)
        self.builds += int(built)
        raw = socp.solve(x)
        if raw.status not in _SOFT_ACCEPTED or not (np.all(np.isfinite(raw.U)) and np.all(np.isfinite(raw.slack))):
            raise SolveError(f"softened conic solve of horizon N = {self.N} (penalty {self.soften:g}) failed: "
                             f"Clarabel returned {raw.status!r} after {raw.iterations} iterations",
                             status=raw.status, iterations=raw.iterations, horizon=self.N)
        largest, total = socp.constraint_slacks(raw.slack)
        return raw.U[0, :, 0].copy(), largest, total, int(raw.iterations)

    def softened_rows(self, run: int, k: int, x: np.ndarray, largest: np.ndarray,
                      total: np.ndarray) -> list[dict]:
        """The rows of :attr:`ClosedLoop.softening` of one softened step."""
        violation = self.measured_violation(x)
        out = []
        for row in self.ocp.chance_rows:
            i = row.index
            out.append({"run": run, "k": k, "constraint": i, "label": row.label,
                        "measured": np.nan if row.involves_input else float(row.c @ x),
                        "violation": float(violation[i]), "slack": float(largest[i]),
                        "slack_sum": float(total[i])})
        return out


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
    from .spec import problem_from_dict  # noqa: PLC0415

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


def _run_chunk(task: _Task, ctrl: "_Controller | None" = None) -> dict:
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


# --- the public entry point ----------------------------------------------------------------------

def mpc(problem: StochasticLQ, N: int, steps: int, *, runs: int = 1,
        seed: int | np.random.SeedSequence | None = None, x0=None, executor: Executor | None = None,
        progress: bool = True, method: str = "auto", screen: bool = True, soften: float | None = SOFTEN,
        chunks: int | None = None, settings: Settings | None = None, solver_options: dict | None = None,
        casadi_options: dict | None = None) -> "ClosedLoop":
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
        the margin ``settings.screen_margin``.
    soften : float or None
        The exact-penalty weight ``ρ`` of softened steps, in the cost's units per unit of a
        constraint's output (the softened SOCP adds ``ρ·Σt`` for the slacks ``t`` of the
        tightened cones).  A step whose OCP is proved infeasible from the measured state
        applies the first input of the softened SOCP instead (``path`` 2, a row of
        :attr:`ClosedLoop.softened`) and the run goes on; ``None`` stops the run there (a row
        of :attr:`ClosedLoop.failures`).  The penalty is exact (the softened optimum is the
        hard one wherever that exists) once ``ρ`` exceeds the largest multiplier of the
        tightened cones, the marginal cost of moving a bound by one unit.  The default
        ``1e4`` leaves two to three orders of magnitude above the multipliers of problems
        stated in order-one units (measured at the re-solved steps of closed loops: at most
        4 for ``examples.scalar_noise``, 43 for ``examples.four_tank`` with a binding level
        bound, 13 for a mass–spring–damper at its position bound), so that at an infeasible
        step the violation outweighs the cost and the softened input is close to the
        least-violation one; larger weights only worsen the conditioning of the softened
        SOCP.  Scale it with the cost for problems whose costs are far from order one.
    chunks : int, optional
        Number of chunks for an executor (default: 4 per worker, at most ``runs``).
    settings : Settings or dict, optional
        The settings of every OCP solve, as in :func:`stochtp.solve` (Clarabel's for the conic
        re-solves and the softened SOCP, IPOPT's for the NLPs, the retry ladder, the tolerances of
        the checks, the scaling bands); the defaults when omitted.
    solver_options, casadi_options : dict, optional
        Merged into ``settings`` as in :func:`stochtp.solve` (their keys win): the options of the
        re-solves' solver (Clarabel settings for ``"conic"`` and ``"auto"`` with chance
        constraints, IPOPT options for the NLPs) / CasADi's.

    Returns
    -------
    ClosedLoop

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
    from .polynomial import PolynomialOCP  # noqa: PLC0415

    if isinstance(problem, PolynomialOCP):  # the true nonlinear plant: stochtp.polynomial_analysis
        from .polynomial_analysis import polynomial_mpc  # noqa: PLC0415

        return polynomial_mpc(problem, N, steps, runs=runs, seed=seed, x0=x0, settings=settings,
                              solver_options=solver_options, casadi_options=casadi_options, progress=progress)
    t_start = time.perf_counter()
    if not isinstance(problem, StochasticLQ):
        raise ProblemError(f"problem: expected a st.StochasticLQ, got {type(problem).__name__}")
    N = check_horizon(N)
    steps = _count(steps, "steps", "closed-loop steps")
    runs = _count(runs, "runs", "runs")
    soften = _penalty(soften)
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
    from .solve import METHODS  # noqa: PLC0415  (the registry grows as methods are added)

    if not isinstance(method, str) or (method != "auto" and method not in METHODS):
        raise ProblemError(f"method: expected 'auto' or one of {sorted(METHODS)}, got {method!r}")
    for name, value in (("solver_options", solver_options), ("casadi_options", casadi_options)):
        if value is not None and not isinstance(value, dict):
            raise ProblemError(f"{name}: expected a dict of option name (str) -> value, got {value!r}")
    kind = method if method != "auto" else ("conic" if problem.chance_rows else "riccati")
    settings = resolve_settings(settings, solver=SOLVER_OF[kind], solver_options=solver_options,
                                casadi_options=casadi_options)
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

    from tqdm import tqdm  # noqa: PLC0415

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


# --- results ------------------------------------------------------------------------------------

def _ensemble_moments(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and unbiased variance over the runs (axis 0), skipping NaN (stopped runs).

    The arithmetic of ``np.nanmean`` / ``np.nanvar(ddof=1)``, but a slice with no finite value
    has a NaN mean and one with fewer than two a NaN variance, without a RuntimeWarning.
    """
    ok = np.isfinite(V)
    cnt = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, np.where(ok, V, 0.0).sum(axis=0) / np.maximum(cnt, 1), np.nan)
        dev = np.where(ok, V - mean, 0.0)
        var = np.where(cnt > 1, (dev * dev).sum(axis=0) / np.maximum(cnt - 1, 1), np.nan)
    return mean, var


@dataclass
class ClosedLoopSummary:
    """The closed loop in numbers.

    Attributes
    ----------
    cost : DataFrame
        One row: ``runs, burn_in, mean, std_error, ci_low, ci_high, level`` of the per-run
        average stage cost (runs that completed every step); ``std_error`` and the Student-t
        interval are NaN with fewer than two completed runs (``mean`` too with none).
    run_costs : DataFrame
        ``run, steps, average_cost``.
    violations : DataFrame
        ``constraint, label, k, runs, violations, frequency, ci_low, ci_high, allowed_risk``:
        the empirical frequency of violating each chance constraint at each step (the
        Clopper–Pearson interval at ``level``) next to its allowed risk ``1 - prob``.
    solve_time : DataFrame
        One row: ``steps, explicit, nlp, softened, median_s, mean_s, p95_s, max_s,
        nlp_median_s, nlp_iterations, total_s, wall_s, builds, failures, reached``: the steps
        solved explicitly (``path`` 0), by an OCP re-solve (``nlp``: ``path`` 1, whatever the
        method; ``nlp_median_s`` and ``nlp_iterations`` are of these), by the softened OCP
        (``path`` 2), and the runs that stopped (``failures``).
    """

    cost: pd.DataFrame
    run_costs: pd.DataFrame
    violations: pd.DataFrame
    solve_time: pd.DataFrame

    def __repr__(self) -> str:
        worst = self.violations.groupby("label", sort=False)[["frequency", "allowed_risk"]].max()
        return (f"ClosedLoopSummary\n-- average stage cost --\n{self.cost.to_string(index=False)}\n"
                f"-- max violation frequency over k --\n{worst.to_string()}\n"
                f"-- solve time --\n{self.solve_time.to_string(index=False)}")


@dataclass
class StationaryComparison:
    """The closed loop against the optimal stationary pair.

    Attributes
    ----------
    cost : DataFrame
        One row: ``closed_loop, ci_low, ci_high, stationary, gap, within_ci`` (NaN interval and
        ``within_ci`` false with fewer than two completed runs).
    moments : DataFrame
        ``k, variable, mean, variance, runs, stationary_mean, stationary_variance``: the closed-loop
        ensemble moments at each step (:attr:`ClosedLoop.moments`) beside the stationary pair's.
    distance : DataFrame
        ``k, moments, wasserstein2``: the metrics of :func:`stochtp.turnpike` between the
        closed-loop ensemble of ``(X(k), U(k))`` (states only at ``k = steps``) and the
        stationary pair: ``moments`` is ``max_v max(|E v - E v̄|, |V v - V v̄|)`` over the
        variables, ``wasserstein2`` the W2 distance of the moments (Bures formula: exact for
        Gaussians, Gelbrich's lower bound otherwise).
    """

    cost: pd.DataFrame
    moments: pd.DataFrame
    distance: pd.DataFrame


class ClosedLoop:
    """Closed-loop trajectories of :func:`mpc` and what they say.

    Attributes
    ----------
    problem : StochasticLQ
        With the law of the runs' initial state as its ``x0``.
    N, steps, runs : int
    states : (runs, steps+1, n) array
        NaN after a run's failure.
    inputs : (runs, steps, m) array
    noise : (runs, steps, n_w) array
        The realised noise.
    solve_s : (runs, steps) array
        Seconds of each step's OCP solve (an explicit step carries its share of the batched
        check of its chunk's runs; a re-solved step its re-solve on top, a softened step the
        hard and the softened solve).
    path : (runs, steps) int array
        ``0`` explicit solution, ``1`` OCP re-solve, ``2`` softened OCP (the hard OCP was
        proved infeasible from the measured state), ``-1`` not reached.
    iterations : (runs, steps) int array
        Solver iterations of each re-solved (softened: of the softened) step; 0 for explicit steps.
    failures : DataFrame
        ``run, k, status, error, message, attempts`` of every run that stopped: its OCP failed and
        was not softened (the run stops there); ``attempts`` the solver runs of that OCP's solve (a
        tuple of :class:`~stochtp.Attempt`).
    softened : DataFrame
        ``run, k, status, constraint, step, slack, slack_sum, violation`` of every softened step: the
        status of the hard solve (``"PrimalInfeasible"`` with a certificate, ``"infeasible_initial"``
        for a measured state outside a state constraint), the index in ``problem.chance`` of the
        constraint that proves the infeasibility and its step in the OCP's horizon (the cone the
        certificate weighs most; ``0`` for the measured state; ``-1`` for both where the hard solve
        stalled without a certificate, e.g. ``"MaxIterations"`` at the boundary of feasibility), the
        largest slack of the softened solve and the sum of its slacks (the softening it used, in the
        constraints' units), and how far the measured state lies outside the bounds of the chance
        constraints, the largest over them (0 inside every one).  The softened SOCP leaves out the
        constraints at ``k = 0`` on the measured state, which no input changes: a measured state
        beyond a bound shows in ``violation``, not in the slacks.
    softening : DataFrame
        ``run, k, constraint, label, measured, violation, slack, slack_sum``: one row per softened
        step and chance constraint, its output at the measured state (NaN for a constraint on an
        input), how far that lies outside its bounds (0 inside, NaN for a constraint on an input),
        and the largest slack and the sum of the slacks of its cones in the softened solve.
    stats : dict
        ``wall_s`` (the whole call), ``builds`` (transcription builds over all workers),
        ``chunks``, ``method``, ``screen``, ``soften`` (the penalty weight, ``None`` when off),
        ``seed`` (the root SeedSequence's entropy).
    """

    def __init__(self, problem, N, steps, states, inputs, noise, solve_s, path, iterations, failures, stats,
                 softened=None, softening=None):
        self.problem, self.N, self.steps = problem, N, steps
        self.states, self.inputs, self.noise = states, inputs, noise
        self.solve_s, self.path, self.iterations = solve_s, path, iterations
        self.failures = pd.DataFrame(failures, columns=["run", "k", "status", "error", "message", "attempts"])
        self.softened = pd.DataFrame(softened or [], columns=["run", "k", "status", "constraint", "step", "slack",
                                                              "slack_sum", "violation"])
        self.softening = pd.DataFrame(softening or [], columns=["run", "k", "constraint", "label", "measured",
                                                                "violation", "slack", "slack_sum"])
        self.stats = stats

    @classmethod
    def _from_chunks(cls, problem, N, steps, results, *, seed, method, screen, soften, wall_s):
        order = np.argsort(np.concatenate([r["runs"] for r in results]))
        cat = {key: np.concatenate([r[key] for r in results])[order]
               for key in ("X", "U", "W", "solve_s", "path", "iterations")}

        def by_step(key):  # stable: the rows of one step keep their order
            return sorted((f for r in results for f in r[key]), key=lambda f: (f["run"], f["k"]))

        stats = {"wall_s": wall_s, "builds": int(sum(r["builds"] for r in results)),
                 "chunks": len(results), "method": method,
                 "screen": bool(screen), "soften": soften, "seed": seed.entropy}
        return cls(problem, N, steps, cat["X"], cat["U"], cat["W"], cat["solve_s"], cat["path"],
                   cat["iterations"], by_step("failures"), stats, softened=by_step("softened"),
                   softening=by_step("softening"))

    @property
    def runs(self) -> int:
        return self.states.shape[0]

    @cached_property
    def completed(self) -> np.ndarray:
        """Boolean mask of the runs that completed every step."""
        return np.all(np.isfinite(self.inputs), axis=(1, 2))

    # -- frames ------------------------------------------------------------------------------
    @cached_property
    def trajectories(self) -> pd.DataFrame:
        """Long frame ``run, k, variable, value`` (states k = 0..steps, inputs k = 0..steps-1).

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.cstr(), 10, 3, runs=2, seed=0, progress=False)
        >>> cl.trajectories.shape[0]              # 2 runs × (4 steps × 2 states + 3 steps × 1 input)
        22
        """
        P = self.problem
        frames = []
        for names, V in ((P.state_names, self.states), (P.input_names, self.inputs)):
            R, K, d = V.shape
            frames.append(pd.DataFrame({
                "run": np.repeat(np.arange(R), K * d), "k": np.tile(np.repeat(np.arange(K), d), R),
                "variable": np.tile(np.asarray(names, dtype=object), R * K), "value": V.ravel()}))
        out = pd.concat(frames, ignore_index=True)
        return out[np.isfinite(out["value"].to_numpy())].reset_index(drop=True)

    def stage_costs(self) -> np.ndarray:
        """Realised stage costs ``(runs, steps)`` (NaN where a run stopped).

        ``x'Qx + u'Ru + 2x'Su + q'x + r'u``, plus for each variance penalty
        ``weight·(y - ȳ_k)²`` with ``ȳ_k`` the ensemble mean of ``y = c'x + d'u`` at step ``k``,
        so that the mean over runs is the empirical expected stage cost of the problem.
        """
        P = self.problem
        X, U = self.states[:, :-1], self.inputs
        cost = (np.einsum("rki,ij,rkj->rk", X, P.Q, X) + np.einsum("rki,ij,rkj->rk", U, P.R, U)
                + 2 * np.einsum("rki,ij,rkj->rk", X, P.S, U) + X @ P.q + U @ P.r)
        for c, d, w in P.variance_rows:
            y = X @ c + U @ d
            cost = cost + w * (y - _ensemble_moments(y)[0]) ** 2
        return cost

    class _MomentsFrame(pd.DataFrame):
        """The frame of :attr:`ClosedLoop.moments`; calling it, as the former method, is deprecated."""

        def __call__(self) -> pd.DataFrame:
            import warnings  # noqa: PLC0415

            warnings.warn("ClosedLoop.moments is a property (as Solution.moments): write cl.moments, not "
                          "cl.moments()", DeprecationWarning, stacklevel=2)
            return pd.DataFrame(self)

    @property
    def moments(self) -> pd.DataFrame:
        """Ensemble moments at each step: ``k, variable, mean, variance, runs`` (unbiased; NaN
        variance where fewer than two runs are alive; ``runs`` the runs alive at that step).

        The columns of :attr:`Solution.moments` (``k, variable, mean, variance``), in its order, with
        ``runs`` after them.  A property, as :attr:`Solution.moments` (a new frame at each access);
        the former call ``cl.moments()`` still works and warns (``DeprecationWarning``).

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 3, runs=4, seed=0, progress=False)
        >>> list(cl.moments.columns)
        ['k', 'variable', 'mean', 'variance', 'runs']
        """
        return ClosedLoop._MomentsFrame(self._moments())

    def _moments(self) -> pd.DataFrame:
        P = self.problem
        frames = []
        for names, V in ((P.state_names, self.states), (P.input_names, self.inputs)):
            alive = np.isfinite(V[:, :, 0])
            cnt = alive.sum(axis=0)
            mean, var = _ensemble_moments(V)  # NaN variance where fewer than two runs are alive
            K = V.shape[1]
            frames.append(pd.DataFrame({
                "k": np.repeat(np.arange(K), len(names)),
                "variable": np.tile(np.asarray(names, dtype=object), K),
                "mean": mean.ravel(), "variance": var.ravel(), "runs": np.repeat(cnt, len(names))}))
        return pd.concat(frames, ignore_index=True)

    # -- summary -----------------------------------------------------------------------------
    def summarize(self, burn_in: int = 0, level: float = 0.95) -> ClosedLoopSummary:
        """The :class:`ClosedLoopSummary`, averaging the stage cost over ``k ≥ burn_in``.

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.scalar_noise(), 6, 4, runs=5, seed=0, progress=False)
        >>> s = cl.summarize(burn_in=1)
        >>> int(s.cost.loc[0, "runs"]), round(float(s.violations["allowed_risk"].iloc[0]), 12)
        (5, 0.2)
        """
        if isinstance(burn_in, (bool, np.bool_)) or not isinstance(burn_in, (int, np.integer)) \
                or not 0 <= burn_in < self.steps:
            raise ProblemError(f"burn_in: expected an integer step in 0..{self.steps - 1}, got {burn_in!r}")
        if not 0.0 < float(level) < 1.0:
            raise ProblemError(f"level: expected a confidence level in (0, 1), got {level!r}")
        ell = self.stage_costs()[:, burn_in:]
        done = np.isfinite(ell).sum(axis=1)
        with np.errstate(invalid="ignore"):
            avg = np.where(done > 0, np.nansum(ell, axis=1) / np.maximum(done, 1), np.nan)
        run_costs = pd.DataFrame({"run": np.arange(self.runs), "steps": np.isfinite(self.inputs[:, :, 0]).sum(axis=1),
                                  "average_cost": avg})
        full = avg[self.completed]
        cnt = full.size
        mean = float(np.mean(full)) if cnt else np.nan
        # fewer than two completed runs: no spread to estimate, so NaN intervals (never a ddof warning)
        se = float(np.std(full, ddof=1) / np.sqrt(cnt)) if cnt > 1 else np.nan
        from scipy import stats  # noqa: PLC0415  (only where a quantile is computed)

        half = float(stats.t.ppf(0.5 + level / 2, cnt - 1) * se) if cnt > 1 else np.nan
        cost = pd.DataFrame([{"runs": cnt, "burn_in": burn_in, "mean": mean, "std_error": se,
                              "ci_low": mean - half, "ci_high": mean + half, "level": level}])
        return ClosedLoopSummary(cost=cost, run_costs=run_costs, violations=self._violations(level),
                                 solve_time=self._solve_time())

    @cached_property
    def summary(self) -> ClosedLoopSummary:
        """:meth:`summarize` with ``burn_in = 0`` and 95 % intervals."""
        return self.summarize()

    def _violations(self, level: float) -> pd.DataFrame:
        from scipy import stats  # noqa: PLC0415

        rows = []
        for row in self.problem.chance_rows:
            K = self.steps if row.involves_input else self.steps + 1
            X = self.states[:, :K]
            y = X @ row.c
            if row.involves_input:
                y = y + self.inputs @ row.d
            alive = np.isfinite(y)
            bad = np.zeros_like(alive)
            if row.lower is not None:
                bad |= alive & (y < row.lower)
            if row.upper is not None:
                bad |= alive & (y > row.upper)
            for k in range(K):
                n_k, v_k = int(alive[:, k].sum()), int(bad[:, k].sum())
                lo, hi = (stats.binomtest(v_k, n_k).proportion_ci(level, method="exact") if n_k
                          else (np.nan, np.nan))
                rows.append({"constraint": row.index, "label": row.label, "k": k, "runs": n_k, "violations": v_k,
                             "frequency": v_k / n_k if n_k else np.nan, "ci_low": float(lo), "ci_high": float(hi),
                             "allowed_risk": 1.0 - row.prob})
        cols = ["constraint", "label", "k", "runs", "violations", "frequency", "ci_low", "ci_high", "allowed_risk"]
        return pd.DataFrame(rows, columns=cols)

    def _solve_time(self) -> pd.DataFrame:
        reached = self.path >= 0
        t = self.solve_s[np.isfinite(self.solve_s)]
        nlp = self.path == RESOLVED
        return pd.DataFrame([{
            "steps": int(t.size), "explicit": int((self.path == EXPLICIT).sum()), "nlp": int(nlp.sum()),
            "softened": int((self.path == SOFTENED).sum()),
            "median_s": float(np.median(t)) if t.size else np.nan, "mean_s": float(np.mean(t)) if t.size else np.nan,
            "p95_s": float(np.percentile(t, 95)) if t.size else np.nan, "max_s": float(t.max()) if t.size else np.nan,
            "nlp_median_s": float(np.median(self.solve_s[nlp])) if nlp.any() else np.nan,
            "nlp_iterations": float(np.mean(self.iterations[nlp])) if nlp.any() else np.nan,
            "total_s": float(t.sum()), "wall_s": self.stats["wall_s"], "builds": self.stats["builds"],
            "failures": len(self.failures), "reached": int(reached.sum())}])

    # -- the turnpike check ------------------------------------------------------------------
    def compare(self, stationary=None, *, burn_in: int = 0, level: float = 0.95) -> StationaryComparison:
        """Compare with the optimal stationary pair (``st.stationary(problem)`` by default).

        ``stationary`` is any object with ``moments`` (``variable, mean, variance``, as
        :attr:`stochtp.Stationary.moments`),
        ``covariance`` (joint, states first) and ``stage_cost``.

        Examples
        --------
        >>> import stochtp as st
        >>> cl = st.mpc(st.examples.cstr(), 20, 30, runs=20, seed=0, progress=False)
        >>> cmp = cl.compare(burn_in=10)       # against st.stationary(problem)
        >>> sorted(cmp.distance.columns)
        ['k', 'moments', 'wasserstein2']
        """
        if stationary is None:
            from .stationary import stationary as _stationary  # noqa: PLC0415

            stationary = _stationary(self.problem)
        for attr in ("moments", "covariance", "stage_cost"):
            if not hasattr(stationary, attr):
                raise ProblemError(f"stationary: expected an object with .{attr} (st.stationary's result), "
                                   f"got {type(stationary).__name__}")
        P = self.problem
        sm = stationary.moments.set_index("variable")
        missing = [v for v in P.variables if v not in sm.index]
        if missing:
            raise ProblemError(f"stationary: its moments lack the variables {missing}")
        s = self.summarize(burn_in=burn_in, level=level).cost.iloc[0]
        stage = float(stationary.stage_cost)
        cost = pd.DataFrame([{"closed_loop": s["mean"], "ci_low": s["ci_low"], "ci_high": s["ci_high"],
                              "stationary": stage, "gap": s["mean"] - stage,
                              "within_ci": bool(s["ci_low"] <= stage <= s["ci_high"])}])
        mom = self._moments()
        mom["stationary_mean"] = sm.loc[mom["variable"], "mean"].to_numpy()
        mom["stationary_variance"] = sm.loc[mom["variable"], "variance"].to_numpy()
        # the metrics of st.turnpike, on the closed-loop ensemble: joint (X(k), U(k)), states only at k = steps
        mbar = np.concatenate([sm.loc[list(P.variables), "mean"].to_numpy(dtype=float)])
        Cbar = np.asarray(stationary.covariance, dtype=float)
        vbar = np.diag(Cbar)
        rows = []
        for k in range(self.steps + 1):
            Z = self.states[:, k] if k == self.steps else np.hstack([self.states[:, k], self.inputs[:, k]])
            Z = Z[np.all(np.isfinite(Z), axis=1)]
            if Z.shape[0] < 2:
                rows.append({"k": k, "moments": np.nan, "wasserstein2": np.nan})
                continue
            d = Z.shape[1]
            mean, C = Z.mean(axis=0), np.atleast_2d(np.cov(Z, rowvar=False))
            rows.append({"k": k,
                         "moments": float(np.max(np.maximum(np.abs(mean - mbar[:d]), np.abs(np.diag(C) - vbar[:d])))),
                         "wasserstein2": gaussian_w2(mean, C, mbar[:d], Cbar[:d, :d])})
        return StationaryComparison(cost=cost, moments=mom, distance=pd.DataFrame(rows))

    def plot(self, **kwargs):
        """:func:`plot_closed_loop` of this closed loop."""
        return plot_closed_loop(self, **kwargs)

    def __repr__(self) -> str:
        return (f"ClosedLoop(N={self.N}, steps={self.steps}, runs={self.runs}, failures={len(self.failures)}, "
                f"softened={len(self.softened)}, wall_s={self.stats['wall_s']:.3g})")


def plot_closed_loop(closed_loop: ClosedLoop, variables: Sequence[str] | None = None, stationary=None,
                     comparison: StationaryComparison | None = None, n_trajectories: int = 10, fig=None):
    """Closed-loop realisations with the ensemble mean ± 2 std and the stationary mean ± 2 std,
    and (given ``stationary`` or ``comparison``) the Wasserstein-2 distance to the stationary
    distribution over ``k``.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import stochtp as st
    >>> cl = st.mpc(st.examples.cstr(), 10, 8, runs=20, seed=0, progress=False)
    >>> fig = st.plot_closed_loop(cl)
    >>> len(fig.axes)
    3
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415

    if not isinstance(closed_loop, ClosedLoop):
        raise ProblemError(f"closed_loop: expected the st.ClosedLoop of st.mpc, got {type(closed_loop).__name__}")
    P = closed_loop.problem
    names = list(variables) if variables is not None else list(P.variables)
    unknown = [v for v in names if v not in P.variables]
    if unknown:
        raise ProblemError(f"variables: unknown {unknown}; expected names from {list(P.variables)}")
    if comparison is None and stationary is not None:
        comparison = closed_loop.compare(stationary)
    panels = len(names) + (comparison is not None)
    if fig is None:
        fig = plt.figure(figsize=(7, 1.9 * panels), layout="constrained")
    axes = fig.subplots(panels, 1, sharex=True, squeeze=False)[:, 0]
    mom = closed_loop.moments
    rows = {r.index: r for r in P.chance_rows}
    for ax, name in zip(axes, names):
        is_state = name in P.state_names
        V = closed_loop.states if is_state else closed_loop.inputs
        j = (P.state_names if is_state else P.input_names).index(name)
        k = np.arange(V.shape[1])
        ax.plot(k, V[:n_trajectories, :, j].T, lw=0.6, alpha=0.6, color="0.5")
        mv = mom[mom["variable"] == name]
        mean, std = mv["mean"].to_numpy(), np.sqrt(mv["variance"].to_numpy())
        ax.plot(mv["k"], mean, color="C0", lw=1.5, label="closed-loop mean ± 2 std")
        ax.fill_between(mv["k"], mean - 2 * std, mean + 2 * std, color="C0", alpha=0.2)
        if comparison is not None:
            sm = comparison.moments[comparison.moments["variable"] == name].iloc[0]
            s_std = np.sqrt(sm["stationary_variance"])
            for level, style in ((sm["stationary_mean"], "-"), (sm["stationary_mean"] - 2 * s_std, ":"),
                                 (sm["stationary_mean"] + 2 * s_std, ":")):
                ax.axhline(level, color="C3", ls=style, lw=1.0)
            ax.plot([], [], color="C3", lw=1.0, label="stationary mean ± 2 std")
        for row in rows.values():
            vec = row.c if is_state else row.d
            if np.count_nonzero(vec) == 1 and vec[j] == 1:
                for _, b in row.sides:
                    ax.axhline(b, color="k", ls="--", lw=0.8)
        ax.set_ylabel(name)
    axes[0].legend(loc="upper right", fontsize="small")
    if comparison is not None:
        d = comparison.distance
        axes[-1].semilogy(d["k"], d["wasserstein2"], color="C3", label="W2 (moments) to stationary")
        axes[-1].set_ylabel("distance")
        axes[-1].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("k")
    return fig
