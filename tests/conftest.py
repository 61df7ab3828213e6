"""Shared fixtures: the paper's problems and independent reference computations."""

import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st


@pytest.fixture(autouse=True)
def kernels_ready(monkeypatch):
    """``auto`` orders its chain by its time models, which add numba's compile time where a kernel is
    neither compiled nor cached: every kernel counts as ready here, so that the chains the tests check do not
    depend on what this machine's cache holds (the compile times are tested in ``test_startup.py``, which
    sets readiness itself, and in fresh processes with empty caches)."""
    from stochtp import _kernels

    monkeypatch.setattr(_kernels.Kernel, "ready", lambda self: True)


@pytest.fixture(scope="session")
def scalar_noise():
    return st.examples.scalar_noise()


@pytest.fixture(scope="session")
def cstr():
    return st.examples.cstr()


@pytest.fixture(scope="session")
def cstr_variance():
    return st.examples.cstr_variance()


def lqr(A, B, Q, R):
    """Infinite-horizon LQR gain ``K`` (u = -Kx) and Riccati solution, from scipy."""
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def closed_loop_covariance(A, B, K, W):
    """Stationary covariance of x+ = (A - BK) x + w, w with covariance W (scipy Lyapunov)."""
    Acl = A - B @ K
    return sla.solve_discrete_lyapunov(Acl, W)


# --- shared by the reliability tests (test_properties, test_bad_input, test_scaling) -------------

import json  # noqa: E402
import os  # noqa: E402
from pathlib import Path  # noqa: E402

_RELIABILITY: dict = {}


@pytest.fixture(scope="session")
def reliability_record():
    """A dict the reliability tests fill with their figures; written as JSON to the path in
    ``$STOCHTP_RELIABILITY_OUT`` at the end of the session (``benchmarks/reliability_table.py``
    turns it into ``docs/reliability.md``)."""
    yield _RELIABILITY
    out = os.environ.get("STOCHTP_RELIABILITY_OUT")
    if out:
        Path(out).write_text(json.dumps(_RELIABILITY, indent=1, default=float))


def realise_closed_loop(sol, n_samples, seed):
    """Monte Carlo of the real system: sample X0 and W, evaluate U(k) at the sampled germs and
    simulate x(k+1) = A x + B u + E w (the chaos of X is not used)."""
    P, lf = sol.problem, sol.lifting
    rng = np.random.default_rng(seed)
    germs = [g.family.sample(n_samples, rng) for g in lf.germs]
    phi = lf.germ_values(germs)
    U = np.einsum("kib,sb->ski", sol.U, phi)
    x = np.empty((n_samples, sol.N + 1, P.n))
    x0_germs = [z for z, t in zip(germs, lf.germ_time, strict=True) if t < 0]
    x[:, 0] = P.x0.from_germs(x0_germs) if x0_germs else P.x0.mean
    for k in range(sol.N):
        wk = P.noise(k).from_germs([z for z, t in zip(germs, lf.germ_time, strict=True) if t == k])
        x[:, k + 1] = x[:, k] @ P.A.T + U[:, k] @ P.B.T + wk @ P.E.T
    return x, U


def affine_riccati(A, B, E, Q, R, S, q, r, Qf, qf, N, mu0, Sigma0, w_mean, w_cov, fluct=None):
    """Optimal cost and moments of a stochastic LQ problem without chance constraints, by the
    backward Riccati recursion (full state information, independent noise).

    The mean obeys the deterministic affine LQ problem with weights ``(Q, R, S, q, r)``; the
    fluctuation the LQG problem with weights ``fluct = (Q̃, R̃, S̃)`` (variance penalties
    included; ``(Q, R, S)`` when omitted).  Value function ``V_k(x) = x'P x + p'x + s``.

    Returns ``cost, x_mean (N+1, n), u_mean (N, m), x_var (N+1, n), u_var (N, m)``.
    """
    Qt, Rt, St = fluct if fluct is not None else (Q, R, S)
    c = np.asarray(w_mean) @ E.T * np.ones((N, 1))  # E w̄, one row per step
    Wc = E @ w_cov @ E.T

    def backward(Qw, Rw, Sw, lin):
        P, p, s = Qf.copy(), (qf.copy() if lin else np.zeros(len(qf))), 0.0
        gains, ffs, Ps = [], [], [P]
        for k in reversed(range(N)):
            ck = c[k] if lin else np.zeros(A.shape[0])
            Hxx, Hxu, Huu = Qw + A.T @ P @ A, Sw + A.T @ P @ B, Rw + B.T @ P @ B
            gx = (q if lin else 0) + A.T @ (2 * P @ ck + p)
            gu = (r if lin else 0) + B.T @ (2 * P @ ck + p)
            K = np.linalg.solve(Huu, Hxu.T)
            kff = np.linalg.solve(Huu, gu) / 2
            s = s + ck @ P @ ck + p @ ck - gu @ kff / 2
            P, p = Hxx - Hxu @ K, gx - Hxu @ np.linalg.solve(Huu, gu)
            gains.append(K)
            ffs.append(kff)
            Ps.append(P)
        return P, p, s, gains[::-1], ffs[::-1], Ps[::-1]

    P0, p0, s0, K_mean, kff, _ = backward(Q, R, S, True)
    mean_cost = mu0 @ P0 @ mu0 + p0 @ mu0 + s0
    Pt0, _, _, K_fl, _, Pts = backward(Qt, Rt, St, False)
    fl_cost = np.trace(Pt0 @ Sigma0) + sum(np.trace(Pts[k + 1] @ Wc) for k in range(N))
    n, m = B.shape
    xm, um = np.zeros((N + 1, n)), np.zeros((N, m))
    xv, uv = np.zeros((N + 1, n)), np.zeros((N, m))
    xm[0], Sig = mu0, Sigma0.copy()
    xv[0] = np.diag(Sig)
    for k in range(N):
        um[k] = -K_mean[k] @ xm[k] - kff[k]
        xm[k + 1] = A @ xm[k] + B @ um[k] + c[k]
        uv[k] = np.diag(K_fl[k] @ Sig @ K_fl[k].T)
        Acl = A - B @ K_fl[k]
        Sig = Acl @ Sig @ Acl.T + Wc
        xv[k + 1] = np.diag(Sig)
    return mean_cost + fl_cost, xm, um, xv, uv


def load_script(path, name: str):
    """A Python file that is not part of the package (a docs or notebooks script) as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
