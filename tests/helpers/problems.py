"""Problems several test modules share: random chance-constrained problems of the kinds users write
(:func:`random_problem`) and a mass-spring-damper with an actuator lag (:func:`msd_problem`)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

import stochtp as st

#: How the bounds of a :func:`random_problem` sit against the unconstrained spread.
KINDS = ("loose", "near", "tight", "infeasible")


def random_problem(seed: int, N: int | None = None):
    """A random problem, its horizon (drawn from 3..8 unless given) and its kind (how its bounds
    sit against the unconstrained spread)."""
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    n, m = int(rng.integers(1, 6)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.5, 1.25) / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    G = rng.normal(size=(n, n))
    Q = G @ G.T / n + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.1, 2.0, size=m))
    x0 = [st.Normal(float(rng.normal()), float(rng.uniform(0.01, 0.3))) if rng.random() < 0.7
          else st.Uniform(float(v) - 0.2, float(v) + 0.2) for v in rng.normal(size=n)]
    w = [st.Normal(0.0, float(rng.uniform(0.01, 0.2))) if rng.random() < 0.8
         else st.Uniform(-0.2, 0.2) for _ in range(n)]
    N = int(rng.integers(3, 9)) if N is None else int(N)
    base = st.StochasticLQ(A, B, x0=x0, w=w, Q=Q, R=R, Qf=Q)
    free = st.solve(base, N)
    chances = []
    for _ in range(int(rng.integers(1, 3))):
        on_input = rng.random() < 0.5
        index = int(rng.integers(0, m if on_input else n))
        two = rng.random() < 0.5
        sides = "both" if two else ("upper" if rng.random() < 0.5 else "lower")
        probe = st.Chance(input=index, lower=-1.0, upper=1.0, prob=0.9) if two else \
            st.Chance(input=index, upper=1.0, prob=0.9)
        lam = probe.tightening
        y = free.U[:, index] if on_input else free.X[1:, index]  # k = 0 of a state is data
        mean, std = y[:, 0], np.sqrt(np.sum(y[:, 1:] ** 2, axis=1))
        hi, lo = float((mean + lam * std).max()), float((mean - lam * std).min())
        spread = max(hi - lo, 1e-3)
        cut = {"loose": -0.2, "near": rng.uniform(-0.005, 0.01), "tight": rng.uniform(0.1, 0.3),
               "infeasible": rng.uniform(0.6, 1.2)}[kind]
        upper = hi - cut * spread if sides != "lower" else None
        lower = lo + cut * spread if sides != "upper" else None
        if lower is not None and upper is not None and lower >= upper:
            lower, upper = upper - 1e-3 * spread, upper
        if not on_input:  # the initial distribution must meet a state constraint
            y0 = free.X[0, index]
            m0, s0 = y0[0], np.sqrt(np.sum(y0[1:] ** 2))
            if upper is not None:
                upper = max(upper, m0 + lam * s0 + 1e-3)
            if lower is not None:
                lower = min(lower, m0 - lam * s0 - 1e-3)
            if lower is not None and upper is not None and lower >= upper:
                continue
        target = {"input": index} if on_input else {"state": index}
        chances.append(st.Chance(**target, lower=lower, upper=upper, prob=0.9))
    if kind == "infeasible":  # inputs that can hardly act: the state constraint cannot be steered into
        for j in range(m):
            u = free.U[:, j, 0]
            chances.append(st.Chance(input=j, lower=-0.02 * float(np.abs(u).max()) - 1e-6,
                                     upper=0.02 * float(np.abs(u).max()) + 1e-6, prob=0.9))
    if not chances:
        chances.append(st.Chance(input=0, lower=-10.0, upper=10.0, prob=0.9))
    return base.replace(chance=chances), N, kind


def msd(dt=0.1, m=1.0, k=2.0, c=0.4, tau=0.2):
    """A mass-spring-damper with an actuator lag, discretised exactly."""
    Ac = np.array([[0, 1, 0], [-k / m, -c / m, 1 / m], [0, 0, -1 / tau]])
    Bc = np.array([[0], [0], [1 / tau]])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = Ac, Bc
    Md = sla.expm(M * dt)
    return Md[:3, :3], Md[:3, 3:]


def msd_problem(pmax=0.3, chance=("u", "p")):
    A, B = msd()
    ch = []
    if "u" in chance:
        ch.append(st.Chance(input=0, lower=-1.0, upper=1.0, prob=0.9))
    if "p" in chance:
        ch.append(st.Chance(state=0, lower=-pmax, upper=1.5, prob=0.9))
    return st.StochasticLQ(A, B, np.eye(3), x0=[st.Normal(1.0, 0.05), st.Normal(0.0, 0.05), st.Normal(0.0, 0.01)],
                           w=[st.Normal(0, 0.01), st.Normal(0, 0.02), st.Normal(0, 0.01)],
                           Q=np.diag([10.0, 1.0, 0.0]), R=0.1, Qf=np.diag([10.0, 1.0, 0.0]), chance=ch)
