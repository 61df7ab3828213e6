"""A seeded family of chance-constrained stochastic LQ problems, across the regimes a fast path must handle.

The family is built here, from its own random process and a few physical models, and it decides what
it can about each problem with its own arithmetic, not with any method under test:

* **random systems** (:func:`random_member`): an open loop of prescribed spectral radius (stable,
  marginal ``ρ = 1`` or unstable up to ``ρ ≈ 1.1``) drawn as a random similarity of a real block-diagonal
  form, sparse input and noise matrices, cheap (``R`` 0.01–0.1) or expensive (``R`` 1–10) inputs, noise laws
  Normal, Uniform, Beta or Gamma; bounds that bind in the *transient* (``x0`` of unit size, bounds from the
  first quarter of the unconstrained optimum's tightened spread ``mean ± λ·std``) or in the *middle*
  (``x0`` near 0, bounds from the middle third, where that spread is stationary); one-sided, two-sided or
  mixed, on states, on inputs or both, from one output up to every state.
* **infeasible systems** (:func:`infeasible_member`): bounds tighter than the noise allows, with the proof
  in the data: a two-sided state band narrower than ``λ`` times the std of the noise entering that
  state in one step (``"noise"``, visible to a check of the data alone); a band on a state that no input
  and no noise reaches in one step, narrower than ``λ`` times the std of the noise that reaches it in two
  (``"delay"``, for which a solver needs a certificate); and such a band where an input does reach the
  state but its own band is too narrow to cancel that noise (``"input-limited"``).
* **apex problems** (:func:`apex_members`): inputs pinned at a value by two one-sided constraints, so that
  their optimal spread is zero; a 3-echelon inventory with Gamma demand and ``stock ≥ 0``, ``order ≥ 0``;
  a 12-state quadrotor near hover with Gaussian-tightened angle and torque bands; a 6-state thermal network
  with Beta heat gains, comfort bands and heater limits; chains of tanks with a pump that may be off.

Each :class:`Member` carries ``feasible``: ``True`` where a *witness*, an affine state feedback
``u = v − K x`` whose means and variances are propagated here exactly, meets every tightened constraint
with a margin; ``False`` where the construction proves infeasibility; ``None`` where neither is known.
Where the bounds of a random member are placed between the witness's tightened spread and the unconstrained
optimum's, the unconstrained optimum violates them (``binding``) and the witness meets them. The unconstrained
optimum's moments come from ``st.solve(problem_without_chance, N, method="riccati")``; the witnesses'
from this module's own recursion.

``size`` classes the members by the number of cone rows of the causal PCE SOCP (``Σ`` over chance rows and
steps of one plus the fluctuation basis functions alive at that step): ``"small"`` (at most
:data:`SMALL_ROWS`; the conic path solves these in under 2 s), ``"medium"`` (at most :data:`MEDIUM_ROWS`)
and ``"large"``.

Examples
--------
>>> from helpers.family import family
>>> members = family()
>>> len(members) >= 200
True
>>> m = members[0]
>>> m.name, m.kind, m.size in ("small", "medium", "large")
('random-000', 'random', True)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
from scipy import stats

import stochtp as st

__all__ = ["Bound", "Law", "Member", "family", "member", "subset", "selection", "choose_selection", "composition",
           "random_member", "infeasible_member", "apex_members", "policy_moments", "tightening",
           "SMALL_ROWS", "MEDIUM_ROWS"]

#: Most cone rows of a ``"small"`` member (the conic path solves these in under 2 s on 2 cores).
SMALL_ROWS = 8_000
#: Most cone rows of a ``"medium"`` member (the conic path takes up to about a minute).
MEDIUM_ROWS = 150_000

#: Members of each part of the family.
RANDOM_COUNT = 160
TEN_FOUR_HUNDRED = 12  # random members with n = 10, N = 400, one per regime
INFEASIBLE_COUNT = 21

OPEN_LOOPS = ("stable", "marginal", "unstable")
INPUT_COSTS = ("cheap", "expensive")
BINDINGS = ("transient", "middle")
LAWS = ("normal", "uniform", "beta", "gamma")


# -- laws and bounds ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Law:
    """A scalar random input with its mean and std, as this module computes them.

    Attributes
    ----------
    kind : str
        ``"normal"``, ``"uniform"``, ``"beta"``, ``"gamma"`` or ``"deterministic"``.
    mean, std : float
    dist : stochtp.Distribution
        The same law as a stochtp distribution.
    """

    kind: str
    mean: float
    std: float
    dist: object = field(repr=False)


def make_law(kind: str, mean: float, std: float, rng: np.random.Generator) -> Law:
    """A law of ``kind`` with the given mean and std (Beta and Gamma shapes drawn from ``rng``).

    Parameters
    ----------
    kind : {"normal", "uniform", "beta", "gamma", "deterministic"}
    mean, std : float
    rng : numpy.random.Generator

    Returns
    -------
    Law
    """
    mean, std = float(mean), float(std)
    if kind == "deterministic" or std == 0.0:
        return Law("deterministic", mean, 0.0, st.Deterministic(mean))
    if kind == "normal":
        return Law(kind, mean, std, st.Normal(mean, std))
    if kind == "uniform":
        half = math.sqrt(3.0) * std
        return Law(kind, mean, std, st.Uniform(mean - half, mean + half))
    if kind == "beta":
        a, b = rng.uniform(1.5, 5.0, size=2)
        # on [0, 1]: mean a/(a+b), variance ab/((a+b)²(a+b+1)); stretched to the requested std
        m01 = a / (a + b)
        s01 = math.sqrt(a * b / ((a + b) ** 2 * (a + b + 1.0)))
        width = std / s01
        low = mean - width * m01
        return Law(kind, mean, std, st.Beta(float(a), float(b), low, low + width))
    if kind == "gamma":
        shape = float(rng.uniform(1.5, 6.0))
        scale = std / math.sqrt(shape)
        return Law(kind, mean, std, st.Gamma(shape, scale, mean - shape * scale))
    raise ValueError(f"unknown law {kind!r}")


def tightening(prob: float, rule: str, two_sided: bool) -> float:
    """The factor ``λ`` of a tightened chance constraint, from its definition.

    Parameters
    ----------
    prob : float
        The probability the constraint promises.
    rule : {"cantelli", "gaussian"}
    two_sided : bool
        A two-sided constraint gives each side half the risk.

    Returns
    -------
    float
        ``sqrt((1 − r)/r)`` (Cantelli) or ``Φ⁻¹(1 − r)`` (Gaussian) for the risk per side ``r``.
    """
    risk = (1.0 - prob) / (2.0 if two_sided else 1.0)
    if rule == "cantelli":
        return math.sqrt((1.0 - risk) / risk)
    return float(stats.norm.ppf(1.0 - risk))


@dataclass(frozen=True)
class Bound:
    """One chance constraint on one state or one input.

    Attributes
    ----------
    kind : {"state", "input"}
    index : int
    lower, upper : float or None
    prob : float
    rule : {"cantelli", "gaussian"}
    """

    kind: str
    index: int
    lower: float | None
    upper: float | None
    prob: float = 0.9
    rule: str = "cantelli"

    @property
    def lam(self) -> float:
        """``λ`` of this constraint (:func:`tightening`)."""
        return tightening(self.prob, self.rule, self.lower is not None and self.upper is not None)

    def chance(self) -> st.Chance:
        """The constraint as a :class:`stochtp.Chance`."""
        return st.Chance(**{self.kind: self.index}, lower=self.lower, upper=self.upper, prob=self.prob,
                         rule=self.rule)


# -- systems and their moments ------------------------------------------------------------------

@dataclass
class System:
    """The data of one problem, in this module's own terms (laws with their moments)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    x0: list
    w: list
    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray
    q: np.ndarray | None = None
    r: np.ndarray | None = None
    qf: np.ndarray | None = None
    state_names: tuple | None = None
    input_names: tuple | None = None

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    def problem(self, bounds=()) -> st.StochasticLQ:
        """The :class:`stochtp.StochasticLQ` with these chance constraints."""
        opt = {k: v for k, v in (("q", self.q), ("r", self.r), ("qf", self.qf), ("state_names", self.state_names),
                                 ("input_names", self.input_names)) if v is not None}
        return st.StochasticLQ(self.A, self.B, self.E, x0=[law.dist for law in self.x0],
                               w=[law.dist for law in self.w], Q=self.Q, R=self.R, Qf=self.Qf,
                               chance=[b.chance() for b in bounds], **opt)

    def noise_cov(self) -> np.ndarray:
        """``E W E'`` of one step."""
        sd = np.array([law.std for law in self.w])
        return (self.E * sd ** 2) @ self.E.T


def policy_moments(system: System, K: np.ndarray, v: np.ndarray, N: int):
    """Means and variances of states and inputs under the causal policy ``u(k) = v − K x(k)``.

    Parameters
    ----------
    system : System
    K : (m, n) array
    v : (m,) array
    N : int

    Returns
    -------
    x_mean, x_var : (N + 1, n) arrays
    u_mean, u_var : (N, m) arrays
    """
    A, B, E = system.A, system.B, system.E
    n, m = system.n, system.m
    Acl = A - B @ K
    Wc = system.noise_cov()
    drift = B @ v + E @ np.array([law.mean for law in system.w])
    xm, xv = np.zeros((N + 1, n)), np.zeros((N + 1, n))
    um, uv = np.zeros((N, m)), np.zeros((N, m))
    mean = np.array([law.mean for law in system.x0])
    cov = np.diag([law.std ** 2 for law in system.x0])
    xm[0], xv[0] = mean, np.diag(cov)
    for k in range(N):
        um[k] = v - K @ mean
        uv[k] = np.einsum("ij,jk,ik->i", K, cov, K)
        mean = Acl @ mean + drift
        cov = Acl @ cov @ Acl.T + Wc
        cov = 0.5 * (cov + cov.T)
        xm[k + 1], xv[k + 1] = mean, np.diag(cov)
    return xm, np.maximum(xv, 0.0), um, np.maximum(uv, 0.0)


def free_moments(system: System, N: int):
    """The unconstrained optimum's means and variances, by ``st.solve(..., method="riccati")``."""
    sol = st.solve(system.problem(), N, method="riccati")
    return (np.asarray(sol.state_mean), np.asarray(sol.state_variance), np.asarray(sol.input_mean),
            np.asarray(sol.input_variance))


def envelope(moments, kind: str, index: int, lam: float):
    """``(mean − λ·std, mean + λ·std)`` of one state or input, over its steps."""
    xm, xv, um, uv = moments
    mean, var = (xm[:, index], xv[:, index]) if kind == "state" else (um[:, index], uv[:, index])
    spread = lam * np.sqrt(np.maximum(var, 0.0))
    return mean - spread, mean + spread


def margin(moments, bounds) -> float:
    """The smallest slack of the tightened constraints ``bounds`` under ``moments``, relative to each
    bound's scale ``max(1, |bound|)`` (negative: violated)."""
    worst = math.inf
    for b in bounds:
        lo, hi = envelope(moments, b.kind, b.index, b.lam)
        if b.upper is not None:
            worst = min(worst, float(np.min(b.upper - hi)) / max(1.0, abs(b.upper)))
        if b.lower is not None:
            worst = min(worst, float(np.min(lo - b.lower)) / max(1.0, abs(b.lower)))
    return worst


def lqr_gain(A, B, Q, R) -> np.ndarray | None:
    """The stationary LQR gain (``u = −K x``) by scipy's DARE, or ``None`` where it has none."""
    try:
        P = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    if not np.all(np.isfinite(K)) or max(abs(np.linalg.eigvals(A - B @ K))) >= 1.0:
        return None
    return K


def steady_input(system: System, target: np.ndarray, free: np.ndarray | None = None):
    """``(x_ref, u_ref)`` with ``x_ref = A x_ref + B u_ref + E w̄`` closest to ``target`` (least squares)."""
    n, m = system.n, system.m
    wbar = system.E @ np.array([law.mean for law in system.w])
    M = np.hstack([np.eye(n) - system.A, -system.B])  # M [x; u] = E w̄
    H = np.diag(np.concatenate([np.ones(n), 1e-6 * np.ones(m)]))
    g = np.concatenate([target, np.zeros(m)])
    kkt = np.block([[H, M.T], [M, np.zeros((n, n))]])
    sol = np.linalg.lstsq(kkt, np.concatenate([g, wbar]), rcond=None)[0]
    return sol[:n], sol[n:n + m]


def find_witness(system: System, N: int, bounds, candidates, target=None, keep_zero=()) -> tuple[float, str]:
    """The best margin of the affine feedback candidates and which one gave it.

    ``candidates`` are ``(label, Qw, Rw)``: the policy is the stationary LQR gain of ``(A, B, Qw, Rw)``
    around the steady state closest to ``target`` (0 when omitted); inputs in ``keep_zero`` stay at 0.
    """
    n, m = system.n, system.m
    target = np.zeros(n) if target is None else np.asarray(target, float)
    free_inputs = [j for j in range(m) if j not in keep_zero]
    Bf = system.B[:, free_inputs]
    best, label = -math.inf, ""
    for name, Qw, Rw in candidates:
        Kf = lqr_gain(system.A, Bf, Qw, Rw[np.ix_(free_inputs, free_inputs)])
        if Kf is None:
            continue
        K = np.zeros((m, n))
        K[free_inputs] = Kf
        sub = System(system.A, Bf, system.E, system.x0, system.w, system.Q, system.R, system.Qf)
        x_ref, u_ref_f = steady_input(sub, target)
        v = np.zeros(m)
        v[free_inputs] = u_ref_f + Kf @ x_ref
        mom = policy_moments(system, K, v, N)
        value = margin(mom, bounds)
        if value > best:
            best, label = value, name
    return best, label


def cone_rows(x0, w, N: int, bounds) -> int:
    """Cone rows of the causal PCE SOCP: over chance rows and steps, one plus the fluctuation basis
    functions alive at that step (the random initial states and the random noise components of every
    elapsed step)."""
    n0 = sum(1 for law in x0 if law.std > 0)
    nw = sum(1 for law in w if law.std > 0)
    rows = 0
    for b in bounds:
        ks = np.arange(N) if b.kind == "input" else np.arange(N + 1)
        rows += int(np.sum(1 + n0 + nw * ks))
    return rows


def size_class(rows: int) -> str:
    """``"small"``, ``"medium"`` or ``"large"`` by the number of cone rows."""
    return "small" if rows <= SMALL_ROWS else "medium" if rows <= MEDIUM_ROWS else "large"


# -- members ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Built:
    """What building a member gives: the problem and what is known of it."""

    problem: st.StochasticLQ
    bounds: tuple
    feasible: bool | None
    reason: str
    rows: int
    binds: bool | None = None


@dataclass
class Member:
    """One problem of the family with its horizon and what is known of it.

    The problem is built on first use (``problem``, ``feasible``, ``reason``, ``bounds``).

    Attributes
    ----------
    name : str
        Unique within the family (``"random-017"``, ``"inventory-N30"``, ...).
    kind : str
        ``"random"``, ``"infeasible"``, ``"pinned"``, ``"inventory"``, ``"quadrotor"``, ``"thermal"``, ``"tanks"``.
    seed : int
        The seed of its random draws.
    N, n, m, nw : int
        Horizon, states, inputs, noise components.
    tags : dict
        Regime tags: ``open_loop`` (stable/marginal/unstable), ``inputs`` (cheap/expensive), ``binding``
        (transient/middle), ``sides`` (one/two/mixed), ``on`` (states/inputs/both), ``outputs`` (number of
        constrained outputs, ``"all"`` when every state is), ``noise`` (normal/uniform/beta/gamma/mixed),
        ``rule`` (cantelli/gaussian/mixed), ``apex`` (True where an optimal spread is zero by design),
        ``infeasible`` (noise/delay/input-limited, for the infeasible members).
    """

    name: str
    kind: str
    seed: int
    N: int
    n: int
    m: int
    nw: int
    tags: dict
    recipe: Callable[[], Built] = field(repr=False)

    @cached_property
    def built(self) -> Built:
        return self.recipe()

    @property
    def problem(self) -> st.StochasticLQ:
        """The :class:`stochtp.StochasticLQ` (built once)."""
        return self.built.problem

    def fresh(self) -> st.StochasticLQ:
        """A new problem object with the same data (no cached transcription)."""
        return self.built.problem.replace()

    @property
    def feasible(self) -> bool | None:
        """``True`` (a witness policy meets every constraint), ``False`` (proved infeasible) or ``None``."""
        return self.built.feasible

    @property
    def reason(self) -> str:
        """Why :attr:`feasible` is what it is."""
        return self.built.reason

    @property
    def bounds(self) -> tuple:
        """The chance constraints as :class:`Bound` objects."""
        return self.built.bounds

    @property
    def binds(self) -> bool | None:
        """Whether the unconstrained optimum violates a tightened bound (random members; ``None`` elsewhere)."""
        return self.built.binds

    @property
    def cone_rows(self) -> int:
        return self.built.rows

    @property
    def size(self) -> str:
        """``"small"``, ``"medium"`` or ``"large"`` (:func:`size_class` of the cone rows)."""
        return size_class(self.built.rows)

    def row(self) -> dict:
        """The metadata as one flat record (for a CSV)."""
        return {"member": self.name, "kind": self.kind, "seed": self.seed, "n": self.n, "m": self.m,
                "nw": self.nw, "N": self.N, "size": self.size, "cone_rows": self.cone_rows,
                "feasible": self.feasible, "binds": self.binds, **{k: self.tags.get(k, "") for k in TAG_KEYS}}


TAG_KEYS = ("open_loop", "inputs", "binding", "sides", "on", "outputs", "noise", "rule", "apex", "infeasible")


# -- the random systems -------------------------------------------------------------------------

def draw_dynamics(rng: np.random.Generator, n: int, open_loop: str) -> np.ndarray:
    """``A = T D T⁻¹`` with ``D`` real block diagonal of spectral radius set by ``open_loop``."""
    rho = {"stable": rng.uniform(0.7, 0.97), "marginal": 1.0, "unstable": rng.uniform(1.02, 1.1)}[open_loop]
    blocks, size = [], 0
    while size < n:
        modulus = rho if size == 0 else rng.uniform(0.2, rho if open_loop == "stable" else 0.95)
        if n - size >= 2 and rng.random() < 0.5:
            angle = rng.uniform(0.05, 1.2)
            c, s = math.cos(angle), math.sin(angle)
            blocks.append(modulus * np.array([[c, -s], [s, c]]))
            size += 2
        else:
            blocks.append(np.array([[modulus * (1.0 if rng.random() < 0.8 or size == 0 else -1.0)]]))
            size += 1
    D = sla.block_diag(*blocks)
    Q1, _ = np.linalg.qr(rng.normal(size=(n, n)))
    Q2, _ = np.linalg.qr(rng.normal(size=(n, n)))
    T = Q1 @ np.diag(np.exp(rng.uniform(-0.4, 0.4, size=n))) @ Q2
    return T @ D @ np.linalg.inv(T)


def sparse_columns(rng: np.random.Generator, n: int, cols: int, keep: float, zero_rows=()) -> np.ndarray:
    """An ``(n, cols)`` matrix of normal entries, each kept with probability ``keep`` (at least one per
    column), with the rows ``zero_rows`` left zero."""
    allowed = np.array([i for i in range(n) if i not in set(zero_rows)])
    M = np.zeros((n, cols))
    for j in range(cols):
        mask = rng.random(allowed.size) < keep
        if not mask.any():
            mask[rng.integers(allowed.size)] = True
        M[allowed[mask], j] = rng.normal(size=int(mask.sum()))
    return M


def stabilizable(A, B, tol=1e-7) -> bool:
    """The PBH test on the eigenvalues of modulus ≥ 0.999."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 0.999:
            M = np.hstack([A - lam * np.eye(n), B])
            if np.linalg.svd(M, compute_uv=False)[-1] < tol * max(1.0, np.linalg.norm(M)):
                return False
    return True


def _plan_random(seed: int, size: str | None = None, n: int | None = None, N: int | None = None,
                 regime: int | None = None) -> dict:
    """The planned shape of random member ``seed`` (what is drawn before any matrix)."""
    rng = np.random.default_rng([seed, 0])
    r = seed % 12 if regime is None else regime
    plan = {"open_loop": OPEN_LOOPS[r % 3], "inputs": INPUT_COSTS[(r // 3) % 2], "binding": BINDINGS[(r // 6) % 2],
            "noise": LAWS[(seed // 12) % 4]}
    if size is None:
        size = rng.choice(["small", "medium", "large"], p=[0.6, 0.28, 0.12])
    if n is None:
        n = int({"small": rng.integers(2, 7), "medium": rng.integers(4, 13), "large": rng.integers(10, 51)}[size])
    if N is None:
        N = int({"small": rng.integers(10, 41), "medium": rng.integers(40, 201),
                 "large": rng.integers(200, 1001)}[size])
    m = int(rng.integers(1, max(1, round(n / 3)) + 1))
    on = str(rng.choice(["states", "inputs", "both"], p=[0.45, 0.25, 0.3]))
    if on == "states":
        outputs = rng.choice([1, 2, 3, n], p=[0.35, 0.25, 0.2, 0.2])
        outputs = int(min(outputs, n))
    elif on == "inputs":
        outputs = int(rng.integers(1, m + 1))
    else:
        outputs = int(min(rng.integers(1, 3), n)) + 1
    nw_kind = str(rng.choice(["every", "subset", "dense"], p=[0.45, 0.35, 0.2]))
    nw = n if nw_kind == "every" else max(1, n // 2)
    plan.update(size=str(size), n=n, m=m, N=N, on=on, outputs=outputs, nw=nw, nw_kind=nw_kind,
                sides=str(rng.choice(["one", "two", "mixed"], p=[0.4, 0.4, 0.2])),
                rule=str(rng.choice(["cantelli", "gaussian"], p=[0.7, 0.3])),
                prob=float(rng.choice([0.8, 0.9, 0.95])))
    if plan["sides"] == "mixed" and outputs == 1:
        plan["sides"] = "two"
    if size == "small":  # keep the small members small: shorten the horizon to the row budget
        while N > 10 and _planned_rows(plan | {"N": N}) > SMALL_ROWS:
            N = max(10, int(N * 0.8))
        plan["N"] = N
    return plan


def _planned_rows(plan: dict) -> int:
    n0 = plan["n"] if plan["binding"] == "transient" else plan["n"]
    per = {"states": plan["outputs"], "inputs": plan["outputs"], "both": plan["outputs"]}[plan["on"]]
    N, nw = plan["N"], plan["nw"]
    return per * int((N + 1) * (1 + n0) + nw * N * (N + 1) / 2)


def _random_system(rng: np.random.Generator, plan: dict, zero_b_rows=(), zero_e_rows=()) -> System:
    n, m, nw = plan["n"], plan["m"], plan["nw"]
    for _ in range(50):
        A = draw_dynamics(rng, n, plan["open_loop"])
        B = 0.6 * sparse_columns(rng, n, m, 0.6, zero_b_rows)
        if stabilizable(A, B):
            break
    else:
        raise RuntimeError("no stabilizable system drawn")
    if plan["nw_kind"] == "every" and not zero_e_rows:
        E = np.eye(n)
    elif plan["nw_kind"] == "dense" and not zero_e_rows:
        E = rng.normal(size=(n, nw)) / math.sqrt(nw)
    else:
        allowed = [i for i in range(n) if i not in set(zero_e_rows)]
        rows = rng.choice(allowed, size=min(nw, len(allowed)), replace=False)
        E = np.zeros((n, len(rows)))
        E[rows, np.arange(len(rows))] = 1.0
    transient = plan["binding"] == "transient"
    sigma = rng.uniform(0.02, 0.05) if transient else rng.uniform(0.05, 0.2)
    law = plan["noise"]
    w = [make_law(law, 0.0, sigma * rng.uniform(0.7, 1.3), rng) for _ in range(E.shape[1])]
    if transient:
        x0_mean = rng.choice([-1.0, 1.0], size=n) * rng.uniform(0.5, 1.0, size=n)
        x0_mean[rng.random(n) < 0.4] *= 0.05  # some states start near 0 and are driven by the others
        x0 = [make_law(law, mu, rng.uniform(0.01, 0.03), rng) for mu in x0_mean]
    else:
        x0 = [make_law(law, mu, sigma * rng.uniform(0.2, 0.6), rng) for mu in 0.03 * rng.normal(size=n)]
    Q = np.diag(rng.uniform(0.5, 2.0, size=n))
    lo, hi = (0.01, 0.1) if plan["inputs"] == "cheap" else (1.0, 10.0)
    R = math.exp(rng.uniform(math.log(lo), math.log(hi))) * np.diag(rng.uniform(0.8, 1.25, size=m))
    return System(A, B, E, x0, w, Q, R, Q.copy())


def _window(N: int, binding: str, kind: str) -> slice:
    if binding == "transient":
        first = 1 if kind == "state" else 0
        return slice(first, max(first + 2, N // 4 + 1))
    return slice(N // 3, max(N // 3 + 2, (2 * N) // 3 + 1))


def _witness_candidates(system: System, states, inputs):
    """``(label, Qw, Rw)`` of the LQR witnesses tried: the problem's weights with the constrained states
    weighted more and the inputs (the constrained ones, or all) dearer or cheaper, and weights on the
    constrained states alone."""
    n, m = system.n, system.m
    S = np.zeros(n)
    S[list(states)] = 1.0
    free = np.ones(m)
    free[list(inputs)] = 0.0
    qs = float(np.max(np.diag(system.Q)))
    rs = float(np.max(np.diag(system.R)))
    alphas = (0.0, 3.0, 30.0, 300.0) if states else (0.0,)
    betas = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0) if inputs else (1.0, 0.1, 3.0, 10.0, 30.0)
    out = []

    def add(label, Qw, scale):
        Rw = system.R * np.sqrt(np.outer(scale, scale))
        out.append((label, Qw + 1e-9 * qs * np.eye(n), Rw + 1e-12 * rs * np.eye(m)))

    for b in betas:
        for a in alphas:
            # inputs: the constrained ones b times dearer; with none constrained, all of them
            add(f"lqr(alpha={a:g}, beta={b:g})", system.Q + a * qs * np.diag(S),
                np.where(free == 0, b, 1.0) if inputs else np.full(m, b))
    if states:
        for a in (1.0, 10.0):
            for b in (0.1, 1.0, 10.0, 100.0):
                add(f"lqr(constrained states only ×{a:g}, beta={b:g})", a * qs * np.diag(S) + 1e-3 * system.Q,
                    np.where(free == 0, b, 1.0) if inputs else np.full(m, b))
    return out


def _choose_outputs(rng, plan, free, system, N):
    """The constrained outputs: those whose unconstrained spread in the window reaches furthest beyond
    their spread at ``k = 0`` (states), or furthest from 0 (inputs)."""
    n, m = system.n, system.m
    lam = tightening(plan["prob"], plan["rule"], True)

    def reach(kind, i):
        lo, hi = envelope(free, kind, i, lam)
        win = _window(N, plan["binding"], kind)
        if kind == "state":
            return max(hi[win].max() - hi[0], lo[0] - lo[win].min())
        return max(hi[win].max(), -lo[win].min())

    states = sorted(range(n), key=lambda i: -reach("state", i))
    inputs = sorted(range(m), key=lambda j: -reach("input", j))
    if plan["on"] == "states":
        pick = plan["outputs"]
        chosen_s = states[:pick] if pick == n else list(rng.choice(states[:min(n, pick + 2)], size=pick, replace=False))
        return sorted(int(i) for i in chosen_s), []
    if plan["on"] == "inputs":
        return [], sorted(int(j) for j in inputs[:plan["outputs"]])
    return sorted(int(i) for i in states[:plan["outputs"] - 1]), [int(inputs[0])]


def _sides_for(rng, plan, count):
    if plan["sides"] == "one":
        return ["one"] * count
    if plan["sides"] == "two":
        return ["two"] * count
    sides = list(rng.choice(["one", "two"], size=count))
    if count >= 2 and len(set(sides)) == 1:
        sides[0] = "one" if sides[0] == "two" else "two"
    return sides


def _place(free_lo, free_hi, wit_lo, wit_hi, side, theta):
    """Bounds from the witness's tightened spread (over the whole horizon) and the free optimum's (in the
    window): between the two where the free optimum reaches further (a binding side), beyond both where
    it does not (a side that holds for both).  Returns ``(lower, upper, binding sides)``."""
    lower = upper = None
    binding = 0
    tol = 0.02
    width = max(float(free_hi.max() - free_lo.min()), float(wit_hi.max() - wit_lo.min()), 1e-3)
    if side in ("upper", "two"):
        f, w = float(free_hi.max()), float(wit_hi.max())
        if f - w > tol * max(abs(f), abs(w), 1e-3):
            upper, binding = w + theta * (f - w), binding + 1
        else:
            upper = max(f, w) + 0.2 * width
    if side in ("lower", "two"):
        f, w = float(free_lo.min()), float(wit_lo.min())
        if w - f > tol * max(abs(f), abs(w), 1e-3):
            lower, binding = w - theta * (w - f), binding + 1
        else:
            lower = min(f, w) - 0.2 * width
    return lower, upper, binding


def _narrower_than_noise(system: System, bounds) -> str:
    """Why a two-sided state band is narrower than ``λ`` times the std of the noise entering that state in
    one step (no causal input cancels it), or ``""``."""
    W = system.noise_cov()
    for b in bounds:
        if b.kind == "state" and b.lower is not None and b.upper is not None:
            sigma = math.sqrt(max(W[b.index, b.index], 0.0))
            if b.lam * sigma > 0.5 * (b.upper - b.lower):
                return (f"x{b.index + 1}(k) takes noise of std {sigma:.4g} in one step that no input can cancel: "
                        f"λ·std = {b.lam * sigma:.4g} > half-width {0.5 * (b.upper - b.lower):.4g}")
    return ""


def random_member(seed: int, name: str | None = None, **plan_overrides) -> Member:
    """A random member (see the module docstring): its plan now, its problem on first use.

    Parameters
    ----------
    seed : int
    name : str, optional
        Default ``"random-{seed:03d}"``.
    **plan_overrides
        ``size``, ``n``, ``N`` or ``regime`` (an index 0–11 into open loop × input cost × binding).

    Returns
    -------
    Member
    """
    plan = _plan_random(seed, **plan_overrides)
    tags = {k: plan[k] for k in ("open_loop", "inputs", "binding", "sides", "on", "noise", "rule")}
    tags["outputs"] = "all" if plan["on"] == "states" and plan["outputs"] == plan["n"] else plan["outputs"]
    tags["apex"] = False

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 1])
        system = _random_system(rng, plan)
        N = plan["N"]
        free = free_moments(system, N)
        states, inputs = _choose_outputs(rng, plan, free, system, N)
        lam_two = tightening(plan["prob"], plan["rule"], True)
        lam_one = tightening(plan["prob"], plan["rule"], False)
        candidates = _witness_candidates(system, states, inputs)
        outputs = [("state", i) for i in states] + [("input", j) for j in inputs]
        sides = _sides_for(rng, plan, len(outputs))
        # the bounds of each witness; the first that makes every output bind wins, else the one that makes
        # the most bind
        best = None
        for label, Qw, Rw in candidates:
            K = lqr_gain(system.A, system.B, Qw, Rw)
            if K is None:
                continue
            wit = policy_moments(system, K, np.zeros(system.m), N)
            theta = rng.uniform(0.3, 0.7)
            bounds, binding = [], 0
            for (kind, i), s in zip(outputs, sides, strict=True):
                lam = lam_two if s == "two" else lam_one
                flo, fhi = envelope(free, kind, i, lam)
                wlo, whi = envelope(wit, kind, i, lam)
                win = _window(N, plan["binding"], kind)
                if s == "one":  # the side where the free optimum reaches further beyond the witness
                    up = (fhi[win].max() - whi.max()) / max(abs(fhi[win].max()), 1e-3)
                    down = (wlo.min() - flo[win].min()) / max(abs(flo[win].min()), 1e-3)
                    side = "upper" if up >= down else "lower"
                else:
                    side = "two"
                lo, hi, b = _place(flo[win], fhi[win], wlo, whi, side, theta)
                binding += b
                bounds.append(Bound(kind, i, None if lo is None else float(lo), None if hi is None else float(hi),
                                    plan["prob"], plan["rule"]))
            value = margin(wit, bounds)
            if value > 1e-6 and binding and (best is None or (binding, value) > best[:2]):
                best = (binding, value, label, tuple(bounds))
                if binding == sum(2 if s == "two" else 1 for s in sides) and value > 1e-3:
                    break
        if best is not None:
            binding, value, label, bounds = best
            feasible = True
            reason = (f"witness {label} meets every tightened constraint (margin {value:.3g}); the unconstrained "
                      f"optimum violates {binding} of {sum(2 if s == 'two' else 1 for s in sides)} sides")
        else:
            # no witness separates any side: bounds at 75 % of the unconstrained spread in the window
            bounds = []
            for (kind, i), s in zip(outputs, sides, strict=True):
                lam = lam_two if s == "two" else lam_one
                flo, fhi = envelope(free, kind, i, lam)
                win = _window(N, plan["binding"], kind)
                lo_w, hi_w = float(flo[win].min()), float(fhi[win].max())
                centre, half = 0.5 * (lo_w + hi_w), 0.5 * (hi_w - lo_w)
                lo, hi = centre - 0.75 * half, centre + 0.75 * half
                if kind == "state":  # X(0) stays inside: the data alone must not decide
                    lo, hi = min(lo, float(flo[0]) - 1e-3), max(hi, float(fhi[0]) + 1e-3)
                if s == "one":
                    lo, hi = (None, hi) if rng.random() < 0.5 else (lo, None)
                bounds.append(Bound(kind, i, lo, hi, plan["prob"], plan["rule"]))
            bounds = tuple(bounds)
            value, label = find_witness(system, N, bounds, candidates)
            narrow = _narrower_than_noise(system, bounds)
            if value > 1e-6:
                feasible, reason = True, f"witness {label} meets every tightened constraint (margin {value:.3g})"
            elif narrow:
                feasible, reason = False, narrow
            else:
                feasible, reason = None, "bounds at 75 % of the unconstrained spread; no witness found"
        binds = margin(free, bounds) < -1e-9
        if not binds:
            reason += "; the unconstrained optimum meets the bounds (not binding)"
        problem = system.problem(bounds)
        return Built(problem, bounds, feasible, reason, cone_rows(system.x0, system.w, N, bounds), binds)

    return Member(name or f"random-{seed:03d}", "random", seed, plan["N"], plan["n"], plan["m"], plan["nw"], tags,
                  recipe)


# -- infeasible members -------------------------------------------------------------------------

def infeasible_member(seed: int, how: str, name: str | None = None, **plan_overrides) -> Member:
    """A member whose bounds are tighter than the noise allows (see the module docstring).

    Parameters
    ----------
    seed : int
    how : {"noise", "delay", "input-limited"}
    name : str, optional
    **plan_overrides
        As for :func:`random_member`.

    Returns
    -------
    Member
        ``feasible`` is ``False``; ``reason`` holds the arithmetic of the proof.
    """
    plan = _plan_random(seed, **plan_overrides)
    plan.update(binding="middle", nw_kind="subset", nw=max(1, plan["n"] // 2))
    if plan["n"] < 3:
        plan["n"] = 3
        plan["nw"] = 1
    plan["m"] = max(1, min(plan["m"], plan["n"] // 3 or 1))
    tags = {"open_loop": plan["open_loop"], "inputs": plan["inputs"], "binding": "middle", "sides": "two",
            "on": "both" if how == "input-limited" else "states", "outputs": 1 + (plan["m"] if how == "input-limited" else 0),
            "noise": plan["noise"], "rule": plan["rule"], "apex": False, "infeasible": how}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 2])
        n = plan["n"]
        target = int(rng.integers(n))
        lam = tightening(plan["prob"], plan["rule"], True)
        N = plan["N"]
        if how == "noise":
            system = _random_system(rng, plan | {"nw_kind": "every", "nw": n})
            sigma = math.sqrt(system.noise_cov()[target, target])
            half = rng.uniform(0.5, 0.9) * lam * sigma
            centre = system.x0[target].mean
            bounds = (Bound("state", target, centre - half, centre + half, plan["prob"], plan["rule"]),)
            reason = (f"x{target + 1}(k) takes noise of std {sigma:.4g} in one step that no input can cancel: "
                      f"λ·std = {lam * sigma:.4g} > half-width {half:.4g}")
        else:
            zero_b = [target] if how == "delay" else []
            system = _random_system(rng, plan, zero_b_rows=zero_b, zero_e_rows=[target])
            if how == "input-limited" and not np.any(system.B[target]):
                system.B[target, 0] = 0.6 * rng.choice([-1.0, 1.0])
            W = np.diag([law.std ** 2 for law in system.w])
            AE = system.A @ system.E
            sigma2 = math.sqrt(float(AE[target] @ W @ AE[target]))
            if sigma2 < 1e-3:  # the noise must reach the state in two steps
                system.A[target, :] += 0.3 * system.E.sum(axis=1)
                AE = system.A @ system.E
                sigma2 = math.sqrt(float(AE[target] @ W @ AE[target]))
            centre = system.x0[target].mean
            bounds = []
            cancel = 0.0
            if how == "input-limited":
                eta = rng.uniform(0.2, 0.5)
                reach = np.abs(system.B[target])
                lam_u = tightening(plan["prob"], plan["rule"], True)
                for j in range(system.m):
                    h = eta * lam_u * sigma2 / reach.sum()
                    bounds.append(Bound("input", j, -h, h, plan["prob"], plan["rule"]))
                    cancel += reach[j] * h / lam_u
            floor = sigma2 - cancel
            half = rng.uniform(0.5, 0.85) * lam * floor
            if lam * system.x0[target].std >= half:  # X(0) inside the band: only the noise decides
                system.x0[target] = make_law("deterministic", centre, 0.0, rng)
            bounds.insert(0, Bound("state", target, centre - half, centre + half, plan["prob"], plan["rule"]))
            bounds = tuple(bounds)
            reason = (f"x{target + 1} takes no input and no noise in one step, but the noise of step k reaches "
                      f"x{target + 1}(k+2) with std {sigma2:.4g}"
                      + (f", of which the bounded inputs can cancel at most {cancel:.4g}" if cancel else "")
                      + f": λ·{floor:.4g} = {lam * floor:.4g} > half-width {half:.4g}")
        problem = system.problem(bounds)
        return Built(problem, bounds, False, reason, cone_rows(system.x0, system.w, N, bounds))

    return Member(name or f"infeasible-{how}-{seed:03d}", "infeasible", seed, plan["N"], plan["n"], plan["m"],
                  plan["nw"] if how != "noise" else plan["n"], tags, recipe)


# -- apex members: pinned inputs and physical models ---------------------------------------------

def _apex_built(system: System, N: int, bounds, candidates, target=None, keep_zero=()) -> Built:
    value, label = find_witness(system, N, bounds, candidates, target, keep_zero)
    if value > 1e-6:
        feasible, reason = True, f"witness {label} meets every tightened constraint (margin {value:.3g})"
    else:
        feasible, reason = None, f"no witness found (best margin {value:.3g})"
    return Built(system.problem(bounds), tuple(bounds), feasible, reason,
                 cone_rows(system.x0, system.w, N, bounds))


def _weights(system: System, qs=(1.0, 10.0, 100.0), rs=(1.0, 10.0, 100.0)):
    return [(f"lqr(Q·{a:g}, R·{b:g})", system.Q * a + 1e-9 * np.eye(system.n), system.R * b)
            for a in qs for b in rs]


def pinned_member(seed: int, N: int) -> Member:
    """A random system with ``m ≥ 2`` whose first input is pinned at 0 (``u1 ≤ 0`` and ``u1 ≥ 0`` as two
    one-sided constraints: its optimal spread is zero at every step) and a second input bounded below at 0,
    where its unconstrained mean lies (the middle regime)."""
    plan = _plan_random(seed, n=int(np.random.default_rng([seed, 5]).integers(4, 8)), N=N, regime=6 + seed % 6)
    plan.update(m=2, nw_kind="every", nw=plan["n"])
    tags = {"open_loop": plan["open_loop"], "inputs": plan["inputs"], "binding": "middle", "sides": "one",
            "on": "inputs", "outputs": 2, "noise": plan["noise"], "rule": "cantelli", "apex": True}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 3])
        system = _random_system(rng, plan)
        bounds = (Bound("input", 0, None, 0.0, 0.9), Bound("input", 0, 0.0, None, 0.9),
                  Bound("input", 1, 0.0, None, 0.8))
        # u = 0 is the only policy for the pinned input and meets the other input's bound exactly; the
        # states are not constrained
        zero = policy_moments(system, np.zeros((system.m, system.n)), np.zeros(system.m), N)
        exact = all(np.all(zero[3][:, j] == 0.0) and np.all(zero[2][:, j] == 0.0) for j in (0, 1))
        return Built(system.problem(bounds), bounds, True if exact else None,
                     "u = 0 meets every constraint exactly (only inputs are constrained, at bounds that admit 0)",
                     cone_rows(system.x0, system.w, N, bounds))


    return Member(f"pinned-{seed:03d}-N{N}", "pinned", seed, N, plan["n"], 2, plan["n"], tags, recipe)


def inventory_member(N: int, seed: int = 0) -> Member:
    """A 3-echelon inventory (retailer, warehouse, factory): stocks ``s``, shipments and production ``o``,
    Gamma demand at the retailer, linear holding costs and quadratic costs about a target stock; stock ≥ 0
    and order ≥ 0 (one-sided, prob 0.9).  The stocks start high, so that orders are first pinned at 0."""
    tags = {"open_loop": "marginal", "inputs": "cheap", "binding": "transient", "sides": "one", "on": "both",
            "outputs": 6, "noise": "gamma", "rule": "cantelli", "apex": True}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 7])
        A = np.eye(3)
        B = np.array([[1.0, 0, 0], [-1.0, 1.0, 0], [0, -1.0, 1.0]])
        E = np.array([[-1.0], [0.0], [0.0]])
        demand = make_law("gamma", 1.0, 0.3 + 0.1 * rng.random(), rng)
        x0 = [make_law("deterministic", v, 0.0, rng) for v in (4.0, 6.0, 6.0)]
        target = np.array([2.0, 2.0, 2.0])
        Q = np.diag([1.0, 0.5, 0.25])
        q = -2 * Q @ target + np.array([0.3, 0.2, 0.1])  # quadratic about the target plus holding costs
        R = np.diag([0.05, 0.05, 0.1])
        r = np.array([0.05, 0.05, 0.1])
        system = System(A, B, E, x0, [demand], Q, R, Q.copy(), q=q, r=r, qf=q.copy(),
                        state_names=("retail", "warehouse", "factory"), input_names=("ship_r", "ship_w", "make"))
        bounds = [Bound("state", i, 0.0, None, 0.9) for i in range(3)]
        bounds += [Bound("input", j, 0.0, None, 0.9) for j in range(3)]
        return _apex_built(system, N, bounds, _weights(system, (0.1, 0.3, 1.0), (3.0, 10.0, 30.0, 100.0)), target)

    return Member(f"inventory-N{N}" + (f"-s{seed}" if seed else ""), "inventory", seed, N, 3, 3, 1, tags, recipe)


def quadrotor_member(N: int, seed: int = 0) -> Member:
    """A quadrotor linearised about hover (12 states: position, angles, velocity, rates; 4 inputs: thrust and
    three torques), sampled at 0.05 s, Gaussian gusts on velocities and rates; Gaussian-tightened bands on
    roll and pitch and on the roll and pitch torques (prob 0.95); it starts 1 m off its hover point."""
    tags = {"open_loop": "marginal", "inputs": "cheap", "binding": "transient", "sides": "two", "on": "both",
            "outputs": 4, "noise": "normal", "rule": "gaussian", "apex": True}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 8])
        g, mass, J, dt = 9.81, 0.5, np.array([4e-3, 4e-3, 8e-3]), 0.05
        Ac = np.zeros((12, 12))
        Ac[0:3, 6:9] = np.eye(3)
        Ac[3:6, 9:12] = np.eye(3)
        Ac[6, 4], Ac[7, 3] = g, -g
        Bc = np.zeros((12, 4))
        Bc[8, 0] = 1.0 / mass
        Bc[9:12, 1:4] = np.diag(1.0 / J)
        M = sla.expm(np.block([[Ac, Bc], [np.zeros((4, 16))]]) * dt)
        A, B = M[:12, :12], M[:12, 12:]
        E = np.zeros((12, 6))
        E[6:12, :] = np.eye(6)
        w = [make_law("normal", 0.0, s, rng) for s in (0.02, 0.02, 0.02, 0.05, 0.05, 0.02)]
        x0_mean = np.zeros(12)
        x0_mean[0:3] = (1.0, -0.8, 0.3)
        x0 = [make_law("normal", mu, 0.01, rng) if i < 6 else make_law("deterministic", mu, 0.0, rng)
              for i, mu in enumerate(x0_mean)]
        Q = np.diag([10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1]).astype(float)
        R = np.diag([0.1, 50.0, 50.0, 50.0])
        names = ("px", "py", "pz", "roll", "pitch", "yaw", "vx", "vy", "vz", "p", "q", "r")
        system = System(A, B, E, x0, w, Q, R, Q.copy(), state_names=names, input_names=("thrust", "tx", "ty", "tz"))
        bounds = [Bound("state", 3, -0.15, 0.15, 0.95, "gaussian"), Bound("state", 4, -0.15, 0.15, 0.95, "gaussian"),
                  Bound("input", 1, -0.02, 0.02, 0.95, "gaussian"), Bound("input", 2, -0.02, 0.02, 0.95, "gaussian")]
        return _apex_built(system, N, bounds, _weights(system, (0.03, 0.1, 1.0), (10.0, 100.0, 1000.0, 3000.0)))

    return Member(f"quadrotor-N{N}", "quadrotor", seed, N, 12, 4, 6, tags, recipe)


def thermal_member(N: int, seed: int = 0) -> Member:
    """A 6-state thermal network (three rooms and their walls; temperatures about a set point), two heaters
    with ``0 ≤ u ≤ 1.5``, Beta heat gains in the rooms, comfort bands ``±1`` on the rooms, an energy price
    (linear input cost); the rooms start warm, so the heaters are first off."""
    tags = {"open_loop": "stable", "inputs": "cheap", "binding": "transient", "sides": "two", "on": "both",
            "outputs": 5, "noise": "beta", "rule": "cantelli", "apex": True}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 9])
        dt = 0.25
        C = np.array([1.0, 1.2, 0.9, 4.0, 4.0, 4.0])
        K = np.zeros((6, 6))
        for i, j, kij in [(0, 1, 0.3), (1, 2, 0.3), (0, 3, 0.8), (1, 4, 0.8), (2, 5, 0.8)]:
            K[i, j] = K[j, i] = kij
        out = np.array([0.2, 0.1, 0.25, 0.15, 0.15, 0.15])  # conductances to the outside
        Ac = (K - np.diag(K.sum(axis=1) + out)) / C[:, None]
        # inputs of the continuous model: two heaters (rooms 1 and 3), the heat gains of the three rooms and
        # the outside, 1 below the set point (a constant: a noise component of zero variance)
        G = np.zeros((6, 6))
        G[0, 0], G[2, 1] = 1.0, 1.0
        G[0:3, 2:5] = np.eye(3)
        G[:, 5] = -out
        G /= C[:, None]
        M = sla.expm(np.block([[Ac, G], [np.zeros((6, 12))]]) * dt)
        A, Gd = M[:6, :6], M[:6, 6:]
        B, E = Gd[:, :2], Gd[:, 2:]
        w = [make_law("beta", 0.06, 0.03, rng) for _ in range(3)] + [make_law("deterministic", 1.0, 0.0, rng)]
        x0 = [make_law("beta", 0.6, 0.05, rng) for _ in range(3)] + [make_law("deterministic", 0.3, 0.0, rng)] * 3
        Q = np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]) + 1e-6 * np.eye(6)
        R = 0.05 * np.eye(2)
        system = System(A, B, E, x0, w, Q, R, Q.copy(), r=np.array([0.4, 0.4]),
                        state_names=("room1", "room2", "room3", "wall1", "wall2", "wall3"),
                        input_names=("heat1", "heat3"))
        bounds = [Bound("state", i, -1.0, 1.0, 0.8) for i in range(3)]
        bounds += [Bound("input", j, 0.0, 1.5, 0.8) for j in range(2)]
        return _apex_built(system, N, bounds, _weights(system, (1.0, 10.0), (1.0, 10.0, 100.0)), np.zeros(6))

    return Member(f"thermal-N{N}", "thermal", seed, N, 6, 2, 4, tags, recipe)


def tanks_member(n: int, N: int, seed: int = 0, noise_at: str = "last") -> Member:
    """``n`` tanks in series (levels about a set point, each draining a share ``a`` into the next, the last
    draining slowly), a pump into the first; noise into the first or last tank; a two-sided band on
    the last tank and ``pump ≥ −u_set`` (the pump can only be switched off); the first tank starts high."""
    law = LAWS[seed % 4]
    tags = {"open_loop": "marginal", "inputs": "cheap" if seed % 2 == 0 else "expensive", "binding": "transient",
            "sides": "mixed", "on": "both", "outputs": 2, "noise": law, "rule": "cantelli", "apex": True}

    def recipe() -> Built:
        rng = np.random.default_rng([seed, 10, n])
        a = 0.15 + 0.1 * rng.random()
        A = np.diag(np.full(n, 1.0 - a)) + np.diag(np.full(n - 1, a), -1)
        A[-1, -1] = 0.98  # the last tank drains slowly
        B = np.zeros((n, 1))
        B[0, 0] = 0.3
        E = np.zeros((n, 1))
        E[0 if noise_at == "first" else n - 1, 0] = 1.0
        w = [make_law(law, 0.0, 0.04 if noise_at == "first" else 0.015, rng)]
        x0 = [make_law("deterministic", 0.4 if i == 0 else 0.0, 0.0, rng) for i in range(n)]
        Q = np.diag([0.1] * (n - 1) + [1.0])
        R = np.array([[0.1 if seed % 2 == 0 else 2.0]])
        system = System(A, B, E, x0, w, Q, R, Q.copy())
        bounds = [Bound("state", n - 1, -0.3, 0.3, 0.9), Bound("input", 0, -0.5, None, 0.9)]
        return _apex_built(system, N, bounds, _weights(system, (1.0, 10.0), (1.0, 10.0, 100.0)))

    return Member(f"tanks{n}-{noise_at}-N{N}" + (f"-s{seed}" if seed else ""), "tanks", seed, N, n, 1, 1, tags,
                  recipe)


def apex_members() -> list[Member]:
    """The apex part of the family: pinned inputs, inventory, quadrotor, thermal network, tanks."""
    out = [pinned_member(900 + s, N) for s, N in enumerate((12, 20, 30, 60, 120, 400))]
    out += [inventory_member(N) for N in (10, 30, 60, 200)] + [inventory_member(20, seed=1)]
    out += [quadrotor_member(N) for N in (12, 20, 50, 200)]
    out += [thermal_member(N) for N in (12, 24, 36, 144)]
    out += [tanks_member(n, N, seed=s, noise_at=at) for s, (n, N, at) in
            enumerate([(3, 10, "first"), (4, 12, "last"), (4, 30, "first"), (6, 20, "last"), (8, 60, "first"),
                       (5, 300, "last")])]
    return out


# -- the family ---------------------------------------------------------------------------------

_FAMILY: list[Member] | None = None


def family() -> list[Member]:
    """Every member, in a fixed order (plans only: each problem is built on first use).

    Returns
    -------
    list of Member
        :data:`RANDOM_COUNT` random members (``random-000`` ...), :data:`TEN_FOUR_HUNDRED` random members with
        ``n = 10, N = 400`` (``random10x400-00`` ..., one per regime), :data:`INFEASIBLE_COUNT` infeasible ones
        (``infeasible-{noise,delay,input-limited}-…``) and the apex members (:func:`apex_members`).
    """
    global _FAMILY
    if _FAMILY is None:
        out = [random_member(seed) for seed in range(RANDOM_COUNT)]
        out += [random_member(500 + r, name=f"random10x400-{r:02d}", size="large", n=10, N=400, regime=r)
                for r in range(TEN_FOUR_HUNDRED)]
        hows = ("noise", "delay", "input-limited")
        out += [infeasible_member(700 + s, hows[s % 3], size="small" if s < 15 else "medium")
                for s in range(INFEASIBLE_COUNT)]
        out += apex_members()
        names = [m.name for m in out]
        assert len(set(names)) == len(names), "member names must be unique"
        _FAMILY = out
    return list(_FAMILY)


def member(name: str) -> Member:
    """The member called ``name``."""
    for m in family():
        if m.name == name:
            return m
    raise KeyError(f"no member {name!r} in the family")


def subset(which: str = "all", members: list[Member] | None = None) -> list[Member]:
    """The members of one size class (``"small"``, ``"medium"``, ``"large"``), ``"all"``, or the fast
    suite's ``"selection"`` (:func:`selection`)."""
    members = family() if members is None else members
    if which == "all":
        return list(members)
    if which == "selection":
        names = set(selection())
        return [m for m in members if m.name in names]
    if which not in ("small", "medium", "large"):
        raise ValueError(f"subset: expected 'all', 'selection', 'small', 'medium' or 'large', got {which!r}")
    return [m for m in members if m.size == which]


def selection() -> list[str]:
    """The selection of small members the fast test suite checks against the reference
    (:data:`SELECTION`, the result of :func:`choose_selection` on the family, kept as a literal so that
    the tests need not build the whole family to find it)."""
    return list(SELECTION)


def choose_selection(members: list[Member] | None = None) -> list[str]:
    """The rule behind :data:`SELECTION`: among the small members, by fewest cone rows, the random member
    with a witness of each regime (open loop × input cost × binding), the one with mixed sides and the one
    with three outputs if those are not yet among them, the random member without a witness, the two
    smallest infeasible members of the ``delay`` and ``input-limited`` kinds and the smallest of the
    ``noise`` kind, and the smallest inventory, quadrotor, thermal, tanks and pinned members."""
    members = family() if members is None else members
    small = sorted((m for m in members if m.size == "small"), key=lambda m: (m.cone_rows, m.name))
    rand = [m for m in small if m.kind == "random"]
    picks: list[Member] = []
    for ol in OPEN_LOOPS:
        for cost in INPUT_COSTS:
            for binding in BINDINGS:
                picks += [next(m for m in rand if m.feasible is True and (m.tags["open_loop"], m.tags["inputs"],
                                                                           m.tags["binding"]) == (ol, cost, binding))]
    if not any(m.tags["sides"] == "mixed" for m in picks):
        picks.append(next(m for m in rand if m.feasible is True and m.tags["sides"] == "mixed"))
    if not any(m.tags["outputs"] == 3 for m in picks):
        picks.append(next(m for m in rand if m.feasible is True and m.tags["outputs"] == 3))
    picks += [m for m in rand if m.feasible is not True][:1]
    for how, count in (("delay", 2), ("input-limited", 2), ("noise", 1)):
        picks += [m for m in small if m.kind == "infeasible" and m.tags["infeasible"] == how][:count]
    for kind in ("inventory", "quadrotor", "thermal", "tanks", "pinned"):
        picks += [m for m in small if m.kind == kind][:1]
    return [m.name for m in picks]


#: The fast suite's members (:func:`choose_selection` of the family).
SELECTION: tuple[str, ...] = (
    "random-156", "random-126", "random-039", "random-129", "random-109", "random-127", "random-136", "random-034",
    "random-026", "random-152", "random-053", "random-059", "random-060", "random-087", "infeasible-delay-710",
    "infeasible-delay-707", "infeasible-input-limited-705", "infeasible-input-limited-702", "infeasible-noise-712",
    "inventory-N10", "quadrotor-N12", "thermal-N12", "tanks3-first-N10", "pinned-900-N12",
)


def composition(members: list[Member] | None = None):
    """Counts of the members by kind, size, feasibility and each regime tag (a pandas frame)."""
    import pandas as pd

    frame = pd.DataFrame([m.row() for m in (family() if members is None else members)])
    return frame
