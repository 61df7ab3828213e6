"""Sweeps over horizons x parameter grids, executors, failed points, the CLI, reproducibility."""

import importlib
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import stochtp as st
from stochtp.cli import main
from stochtp.sweep import solve_point

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(2) as ex:
        yield ex


def _cantelli_infeasible_at_start(prob: float) -> bool:
    """Example 1's x0 ~ U[0.6, 1.4] against P[-2 <= x <= 2] >= prob, worked out by hand:
    two-sided Cantelli, risk (1 - prob)/2 per side, std of U[a, b] = (b - a)/sqrt(12)."""
    risk = (1 - prob) / 2
    lam = np.sqrt((1 - risk) / risk)
    return 1.0 + lam * 0.8 / np.sqrt(12) > 2.0


def test_grid_points_equal_directly_built_problems():
    sw = st.sweep(st.examples.cstr_variance(), [10, 20], grid={"gamma": [0.0, 1e2, 1e4]}, progress=False)
    assert list(sw.summary.columns) == ["N", "cost", "status", "iterations", "build_s", "solve_s", "gamma"]
    assert len(sw.summary) == 6 and sw.ok
    # gamma = 0 is Example 2 (no variance row at all), gamma = 1e2 / 1e4 built by hand
    for gamma, ref in ((0.0, st.examples.cstr()), (1e2, st.examples.cstr_variance(1e2)),
                       (1e4, st.examples.cstr_variance(1e4))):
        for N in (10, 20):
            direct = st.solve(ref, N)
            assert sw[N, gamma].cost == pytest.approx(direct.cost, rel=1e-9)
            np.testing.assert_allclose(sw[N, gamma].X, direct.X, atol=1e-9)
            row = sw.summary.query("N == @N and gamma == @gamma")
            assert row["cost"].item() == pytest.approx(direct.cost, rel=1e-9)
    # a larger variance weight lowers the stationary variance of xA in the middle of the horizon
    mid = sw.moments.query("N == 20 and k == 10 and variable == 'xA'").set_index("gamma")["variance"]
    assert mid[0.0] > mid[1e2] > mid[1e4]
    assert set(sw.coefficients.columns[:2]) == {"N", "gamma"}


def test_two_parameter_grid_with_a_function():
    def make(lower, prob):
        return st.examples.scalar_noise(lower=lower, prob=prob)

    sw = st.sweep(make, [6], grid={"lower": [-2.0, -3.0], "prob": [0.7, 0.8]}, progress=False)
    assert list(sw.summary.columns)[-2:] == ["lower", "prob"]
    assert sorted(sw.solutions) == sorted([(6, lo, p) for lo in (-2.0, -3.0) for p in (0.7, 0.8)])
    for (N, lo, p), sol in sw.solutions.items():
        assert sol.cost == pytest.approx(st.solve(make(lo, p), N).cost, rel=1e-9)
    # a looser chance constraint never costs more
    assert sw[6, -3.0, 0.8].cost <= sw[6, -2.0, 0.8].cost + 1e-9
    assert sw[6, -2.0, 0.7].cost <= sw[6, -2.0, 0.8].cost + 1e-9


def test_process_pool_gives_the_sequential_results(pool):
    problem = st.examples.scalar_noise()
    seq = st.sweep(problem, [6, 12], grid={"prob": [0.7, 0.8]}, progress=False)
    par = st.sweep(problem, [6, 12], grid={"prob": [0.7, 0.8]}, progress=False, executor=pool)
    assert sorted(par.solutions) == sorted(seq.solutions)
    for key in seq.solutions:
        np.testing.assert_array_equal(par[key].X, seq[key].X)
        np.testing.assert_array_equal(par[key].U, seq[key].U)
        assert par[key].cost == seq[key].cost
    pd.testing.assert_frame_equal(par.moments, seq.moments)
    cols = ["N", "cost", "status", "iterations", "prob"]
    pd.testing.assert_frame_equal(par.summary[cols], seq.summary[cols])


@pytest.mark.parametrize("use_pool", [False, True])
def test_errors_record_keeps_going(use_pool, pool):
    assert _cantelli_infeasible_at_start(0.9) and not _cantelli_infeasible_at_start(0.8)
    sw = st.sweep(st.examples.scalar_noise(), [6, 12], grid={"prob": [0.8, 0.9]}, errors="record",
                  progress=False, executor=pool if use_pool else None)
    s = sw.summary
    assert len(s) == 4 and not sw.ok
    bad = s[s["prob"] == 0.9]
    assert bad["cost"].isna().all() and set(bad["status"]) == {"infeasible_initial"}
    good = s[s["prob"] == 0.8]
    assert good["cost"].notna().all() and set(good["status"]) == {"Solved"}  # "auto": the conic path
    assert all(isinstance(e, st.InfeasibleError) for e in sw.failures.values())
    assert sorted(sw.failures) == [(6, 0.9), (12, 0.9)]
    with pytest.raises(st.InfeasibleError):
        sw[6, 0.9]


@pytest.mark.parametrize("use_pool", [False, True])
def test_errors_raise_stops_with_the_typed_error(use_pool, pool):
    with pytest.raises(st.InfeasibleError) as info:
        st.sweep(st.examples.scalar_noise(), [6], grid={"prob": [0.9]}, progress=False,
                 executor=pool if use_pool else None)
    assert info.value.status == "infeasible_initial" and info.value.horizon == 6


def _plain(value) -> bool:
    """Plain data: numbers, strings, None, and lists and str-keyed dicts of them."""
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    if isinstance(value, list):
        return all(_plain(v) for v in value)
    return isinstance(value, (int, float, str, type(None)))


def test_solve_point_is_plain_data():
    out = solve_point(st.examples.scalar_noise().to_spec(), 6)
    assert out["ok"] and isinstance(out["X"], np.ndarray)
    assert all(_plain(v) for v in out["stats"].values()), out["stats"]
    assert not _plain({"warm": np.zeros(2)}) and not _plain([object()])
    # every solver run of the point, as plain dicts
    assert [(a["method"], a["outcome"]) for a in out["stats"]["attempts"]] == [("conic", "accepted")]
    bad = solve_point(st.examples.scalar_noise(prob=0.9).to_spec(), 6)
    assert not bad["ok"] and bad["error"] == "InfeasibleError" and bad["status"] == "infeasible_initial"
    with pytest.raises(st.ProblemError, match="x0: missing"):
        solve_point({"A": 1.0, "B": 1.0, "w": [{"dist": "normal", "mean": 0.0, "std": 1.0}]}, 3)
    with pytest.raises(st.ProblemError, match="N"):
        solve_point(st.examples.scalar_noise().to_spec(), 0)


def test_sweep_bad_input():
    p = st.examples.scalar_noise()
    cases = [
        (dict(problem=42), "problem"),
        (dict(problem=lambda **kw: p), "grid"),
        (dict(errors="ignore"), "errors"),
        (dict(executor="pool"), "executor"),
        (dict(method="simplex"), "method"),
        (dict(horizons=[]), "horizons"),
        (dict(horizons=[3, -1]), "horizons"),
        (dict(horizons=5), "horizons"),
        (dict(grid={"gamma": [1.0]}), "gamma"),
        (dict(grid={"alpha": [1.0]}), "alpha"),
        (dict(grid={"prob": [1.5]}), "prob"),
        (dict(grid={"prob": []}), "prob"),
        (dict(settings={"clarabel": ["tol"]}), "Settings.clarabel"),
        (dict(problem=lambda x: 3, grid={"x": [1]}), "returned int"),
        (dict(problem=lambda x: p, grid={"y": [1]}), "make_problem"),
    ]
    for kw, word in cases:
        args = {"problem": p, "horizons": [3], "progress": False, **kw}
        with pytest.raises(st.ProblemError, match=word):
            st.sweep(args.pop("problem"), args.pop("horizons"), **args)


def test_callable_noise_cannot_be_shipped(pool):
    p = st.StochasticLQ(0.5, 1.0, x0=[st.Normal(0, 1)], w=lambda k: [st.Normal(0, 0.1)], R=1.0)
    assert st.sweep(p, [3], progress=False).ok  # in-process it works
    with pytest.raises(st.ProblemError, match="executor"):
        st.sweep(p, [3], progress=False, executor=pool)


# --- reproducibility ---------------------------------------------------------------------------

def _samples_in_worker(spec, N, n, seed):
    from stochtp.problem import problem_from_dict

    sol = st.solve(problem_from_dict(spec), N)
    Xs, Us = sol.sample_arrays(n, seed)
    return Xs, Us, os.getpid()


def test_same_seed_same_samples_across_processes(pool):
    p = st.examples.scalar_noise()
    here = st.solve(p, 12).sample_arrays(500, seed=7)
    futs = [pool.submit(_samples_in_worker, p.to_spec(), 12, 500, 7) for _ in range(4)]
    results = [f.result() for f in futs]
    assert any(pid != os.getpid() for *_, pid in results)
    for Xs, Us, _ in results:
        np.testing.assert_array_equal(Xs, here[0])
        np.testing.assert_array_equal(Us, here[1])
    other = st.solve(p, 12).sample_arrays(500, seed=8)
    assert not np.array_equal(other[0], here[0])  # the seed matters


def test_sweep_samples_depend_on_seed_and_point_only(pool):
    p = st.examples.scalar_noise()
    seq = st.sweep(p, [6, 12], progress=False)
    par = st.sweep(p, [12, 6], progress=False, executor=pool)
    a, b = seq.sample(200, seed=3), par.sample(200, seed=3)
    pd.testing.assert_frame_equal(a, b)
    # a Monte Carlo figure: the sample variance of x at the middle of N = 12
    mc = a.query("N == 12 and k == 6 and variable == 'x'")["value"].var()
    assert mc == b.query("N == 12 and k == 6 and variable == 'x'")["value"].var()
    # and it agrees with the PCE variance within a 99.9 % chi-square bound (200 samples)
    from scipy import stats
    v = float(seq[12].state_variance[6, 0])
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 199) / 199 * v
    assert lo < mc < hi
    assert not a.equals(seq.sample(200, seed=4))
    with pytest.raises(st.ProblemError, match="seed"):
        seq.sample(10, seed=-1)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_sequential_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    problem = st.examples.cstr_variance()
    seq = st.sweep(problem, [10, 20], grid={"gamma": [0.0, 1e4]}, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        par = st.sweep(problem, [10, 20], grid={"gamma": [0.0, 1e4]}, progress=False,
                       executor=client.get_executor())
        seeds = client.get_executor().submit(_samples_in_worker, problem.to_spec(), 10, 100, 11).result()
        assert main(["sweep", str(ROOT / "examples" / "cstr.toml"), "--out", str(tmp_path / "cli"),
                     "--dask", cluster.scheduler_address, "--no-progress"]) == 0
    from_cli = st.load_sweep(tmp_path / "cli")
    assert len(from_cli.solutions) == 24
    np.testing.assert_array_equal(from_cli[20, 1e4].X, seq[20, 1e4].X)
    for key in seq.solutions:
        np.testing.assert_array_equal(par[key].X, seq[key].X)
    np.testing.assert_array_equal(seeds[0], seq[10, 1e4].sample_arrays(100, 11)[0])


# --- the command line --------------------------------------------------------------------------

def _spec(tmp_path, prob_grid="[0.7, 0.8]", horizons="[4, 8]"):
    text = (ROOT / "examples" / "scalar_chance.toml").read_text()
    text = text.replace("horizons = [6, 12, 24]", f"horizons = {horizons}").replace(
        "prob = [0.7, 0.8]", f"prob = {prob_grid}")
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_cli_sweep_writes_parquet_and_summary(tmp_path):
    out = tmp_path / "out"
    assert main(["sweep", str(_spec(tmp_path)), "--out", str(out), "--no-progress"]) == 0
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == ["N", "cost", "status", "iterations", "build_s", "solve_s", "prob"]
    assert sorted(p.name for p in out.glob("*.parquet")) == sorted(
        f"N={N}_prob={p!r}.parquet" for N in (4, 8) for p in (0.7, 0.8))
    for _, row in summary.iterrows():
        direct = st.solve(st.examples.scalar_noise(prob=row["prob"]), int(row["N"]))
        assert row["cost"] == pytest.approx(direct.cost, rel=1e-9)
    loaded = st.load_sweep(out)
    assert loaded[8, 0.8].cost == pytest.approx(summary.query("N == 8 and prob == 0.8")["cost"].item(), rel=1e-15)


def test_cli_sweep_exit_codes(tmp_path, capsys):
    assert main(["sweep", str(_spec(tmp_path, "[0.8, 0.9]")), "--out", str(tmp_path / "o1"), "--no-progress"]) == 1
    summary = pd.read_csv(tmp_path / "o1" / "summary.csv")
    assert summary.query("prob == 0.9")["status"].eq("infeasible_initial").all()
    assert summary.query("prob == 0.9")["cost"].isna().all()
    assert "infeasible" in capsys.readouterr().err.lower()
    bad = tmp_path / "bad.toml"
    bad.write_text(_spec(tmp_path).read_text().replace("R = 1.0", 'R = "one"'))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o2"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml:" in err and "cost.R" in err
    assert main(["sweep", str(_spec(tmp_path)), "--out", str(tmp_path / "o3"), "--workers", "0"]) == 2
    capsys.readouterr()
    text = _spec(tmp_path).read_text().replace("horizons = [4, 8]", 'horizons = [4, 8]\nmethod = "simplex"')
    bad.write_text(text)
    line = text.splitlines().index('method = "simplex"') + 1
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o5"), "--no-progress"]) == 2
    assert f"bad.toml:{line}: sweep.method: expected 'auto'" in capsys.readouterr().err
    assert main(["sweep", str(_spec(tmp_path, "[0.9]")), "--out", str(tmp_path / "o4"), "--errors", "raise",
                 "--no-progress"]) == 1


def test_cli_sweep_entry_point_with_workers(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "stochtp", "sweep", str(_spec(tmp_path)), "--out", str(out),
                           "--workers", "2", "--no-progress"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert len(pd.read_csv(out / "summary.csv")) == 4


def test_sequential_sweep_reuses_the_compiled_builds(monkeypatch):
    methods_module = importlib.import_module("stochtp.methods")
    built = []

    def counting(cls):
        def make(*args, **kwargs):
            built.append((cls.__name__, args[1]))
            return cls(*args, **kwargs)
        return make

    monkeypatch.setattr(methods_module, "ConicTranscription", counting(methods_module.ConicTranscription))
    for kind, cls in list(methods_module.TRANSCRIPTIONS.items()):
        monkeypatch.setitem(methods_module.TRANSCRIPTIONS, kind, counting(cls))
    p = st.examples.scalar_noise(upper=2.5)  # an object of this test alone
    first = st.sweep(p, [4, 8], progress=False)
    assert {N for _, N in built} == {4, 8}  # the first sweep builds one transcription per horizon
    n_first = len(built)
    again = st.sweep(p, [4, 8], progress=False)
    assert len(built) == n_first  # the second re-solves the transcriptions of the first
    assert list(again.summary["cost"]) == list(first.summary["cost"])


@pytest.mark.parametrize("method,status", [("conic", "MaxIterations"), ("pce", "Maximum_Iterations_Exceeded")])
def test_a_solver_failure_is_recorded_with_its_status(pool, method, status):
    # an iteration limit of 2 cannot reach the optimum of Example 1 at N = 4 and 6 (with "auto" the
    # structured conic IPM, which these options do not limit, answers after the conic path's ladder)
    options = {"clarabel": {"max_iter": 2}} if method == "conic" else {"ipopt": {"max_iter": 2}}
    for ex in (None, pool):
        sw = st.sweep(st.examples.scalar_noise(), [4, 6], method=method, settings=options,
                      errors="record", progress=False, executor=ex)
        s = sw.summary.set_index("N")
        assert set(s["status"]) == {status}
        assert s["cost"].isna().all()
        # the recorded iterations are the failure's own, from a solver that ran
        assert all(s.loc[N, "iterations"] == e.iterations > 0 for N, e in sw.failures.items())
        assert all(type(e) is st.SolveError and e.horizon == N for N, e in sw.failures.items())
