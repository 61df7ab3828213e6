"""Failed sweep points in a store: recorded with their reason, solved again on a rerun, or kept."""

import importlib
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import stochtp as st
from stochtp.cli import main
from stochtp.store import ResultStore

ROOT = Path(__file__).resolve().parents[1]
sweep_mod = importlib.import_module("stochtp.sweep")  # ``stochtp.sweep`` the attribute is the function


def _manifest(d):
    return json.loads((Path(d) / "manifest.json").read_text())


def _fail_once(monkeypatch, N_bad: int) -> list:
    """Make the in-process solve of horizon ``N_bad`` end in a solver failure the first time only;
    return the list of horizons the solver was called for."""
    real, calls, failed = sweep_mod.solve, [], []

    def solve(problem, N, **kw):
        calls.append(N)
        if N == N_bad and not failed:
            failed.append(N)
            raise st.SolveError(f"IPOPT stopped at N = {N}", status="Maximum_Iterations_Exceeded",
                                iterations=3, horizon=N)
        return real(problem, N, **kw)

    monkeypatch.setattr(sweep_mod, "solve", solve)
    return calls


def _no_solve(monkeypatch):
    def solve(*args, **kw):
        raise AssertionError("the solver was called")

    monkeypatch.setattr(sweep_mod, "solve", solve)


def test_a_failed_point_is_retried_and_solved_on_rerun(tmp_path, monkeypatch):
    p = st.examples.scalar_noise()
    calls = _fail_once(monkeypatch, 8)
    first = st.sweep(p, [4, 8], store=tmp_path, errors="record", progress=False)
    assert sorted(first.solutions) == [4] and sorted(first.failures) == [8] and first.retried == set()
    entry = _manifest(tmp_path)["points"]["N=8"]
    # why it failed, in the manifest
    assert "file" not in entry and entry["ok"] is False
    assert entry["error"] == "SolveError" and entry["status"] == "Maximum_Iterations_Exceeded"
    assert entry["message"] == "IPOPT stopped at N = 8" and entry["iterations"] == 3 and entry["horizon"] == 8
    assert entry["attempts"] == 1
    assert set(ResultStore.existing(tmp_path).failed) == {"N=8"}
    stamp4 = _manifest(tmp_path)["points"]["N=4"]["finished"]

    calls.clear()
    again = st.sweep(p, [4, 8], store=tmp_path, errors="record", progress=False)
    assert calls == [8]  # only the failed point was solved again
    assert again.ok and again.loaded == {4} and again.retried == {8}
    after = _manifest(tmp_path)["points"]
    assert after["N=4"]["finished"] == stamp4
    assert after["N=8"]["file"] == "N=8.parquet" and after["N=8"]["status"] == "Solved"  # the conic path
    assert after["N=8"]["attempts"] == 2 and "error" not in after["N=8"]
    direct = st.solve(p, 8)
    np.testing.assert_array_equal(again[8].X, direct.X)
    np.testing.assert_array_equal(st.load_sweep(tmp_path)[8].X, direct.X)
    # solved now: a third run reads it back
    calls.clear()
    third = st.sweep(p, [4, 8], store=tmp_path, errors="record", progress=False)
    assert calls == [] and third.loaded == {4, 8} and third.retried == set()


def test_keep_failed_reads_the_failure_without_solving(tmp_path, monkeypatch):
    p = st.examples.scalar_noise()
    _fail_once(monkeypatch, 8)
    st.sweep(p, [4, 8], store=tmp_path, errors="record", progress=False)
    before = _manifest(tmp_path)
    _no_solve(monkeypatch)
    kept = st.sweep(p, [4, 8], store=tmp_path, errors="record", progress=False, retry_failed=False)
    assert kept.loaded == {4, 8} and kept.retried == set() and sorted(kept.failures) == [8]
    exc = kept.failures[8]
    assert type(exc) is st.SolveError and exc.status == "Maximum_Iterations_Exceeded"
    assert exc.iterations == 3 and exc.horizon == 8
    row = kept.summary.set_index("N").loc[8]
    assert row["status"] == "Maximum_Iterations_Exceeded" and np.isnan(row["cost"])
    assert _manifest(tmp_path) == before  # nothing was written
    with pytest.raises(st.SolveError, match="IPOPT stopped"):
        st.sweep(p, [4, 8], store=tmp_path, progress=False, retry_failed=False)


def test_a_failure_under_errors_raise_is_recorded_with_its_reason(tmp_path):
    p = st.examples.scalar_noise(prob=0.9)  # infeasible at the start (Cantelli, by hand in test_sweep_batch)
    with pytest.raises(st.InfeasibleError):
        st.sweep(p, [4], store=tmp_path, progress=False)
    entry = _manifest(tmp_path)["points"]["N=4"]
    assert entry["error"] == "InfeasibleError" and entry["status"] == "infeasible_initial"
    assert entry["message"] and "iterations" in entry and entry["attempts"] == 1
    with pytest.raises(st.InfeasibleError):  # solved again, and infeasible again
        st.sweep(p, [4], store=tmp_path, progress=False)
    assert _manifest(tmp_path)["points"]["N=4"]["attempts"] == 2


def test_a_failed_point_is_retried_through_an_executor(tmp_path, monkeypatch):
    p = st.examples.scalar_noise()
    _fail_once(monkeypatch, 6)
    st.sweep(p, [3, 6], store=tmp_path, errors="record", progress=False)
    monkeypatch.undo()  # the workers solve with the real solver
    with ProcessPoolExecutor(1) as pool:
        again = st.sweep(p, [3, 6], store=tmp_path, errors="record", progress=False, executor=pool)
    assert again.ok and again.loaded == {3} and again.retried == {6}
    np.testing.assert_array_equal(again[6].X, st.solve(p, 6).X)
    assert _manifest(tmp_path)["points"]["N=6"]["attempts"] == 2


def test_retry_failed_bad_input():
    with pytest.raises(st.ProblemError, match="retry_failed"):
        st.sweep(st.examples.scalar_noise(), [3], progress=False, retry_failed="no")


def _spec(tmp_path):
    text = (ROOT / "examples" / "scalar_chance.toml").read_text()
    text = text.replace("horizons = [6, 12, 24]", "horizons = [4]").replace("prob = [0.7, 0.8]", "prob = [0.8, 0.9]")
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_cli_sweep_retries_failed_points_unless_keep_failed(tmp_path, capsys):
    spec, out = str(_spec(tmp_path)), tmp_path / "out"
    assert main(["sweep", spec, "--out", str(out), "--no-progress"]) == 1
    bad = _manifest(out)["points"]["N=4_prob=0.9"]
    assert bad["error"] == "InfeasibleError" and bad["status"] == "infeasible_initial" and bad["attempts"] == 1
    capsys.readouterr()
    assert main(["sweep", spec, "--out", str(out), "--keep-failed", "--no-progress"]) == 1
    assert "2 read from" in capsys.readouterr().out
    assert _manifest(out)["points"]["N=4_prob=0.9"] == bad  # kept, not solved
    assert main(["sweep", spec, "--out", str(out), "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert "1 read from" in text and "1 failed before and solved again" in text
    again = _manifest(out)["points"]["N=4_prob=0.9"]
    assert again["attempts"] == 2 and again["finished"] > bad["finished"]
