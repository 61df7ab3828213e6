"""The results store: atomic per-point Parquet files, a manifest, resume after a real kill."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import stochtp as st
import stochtp.store as store_mod
from stochtp.store import ResultStore, StoreError, atomic_write_bytes

ROOT = Path(__file__).resolve().parents[1]


def _manifest(d):
    return json.loads((Path(d) / "manifest.json").read_text())


def test_store_round_trip_is_exact(tmp_path):
    sw = st.sweep(st.examples.cstr_variance(), [10, 20], grid={"gamma": [0.0, 1e4]}, store=tmp_path,
                  progress=False)
    back = st.load_sweep(tmp_path)
    assert sorted(back.solutions) == sorted(sw.solutions) and back.loaded == set(sw.solutions)
    for key, sol in sw.solutions.items():
        np.testing.assert_array_equal(back[key].X, sol.X)
        np.testing.assert_array_equal(back[key].U, sol.U)
        assert back[key].cost == sol.cost and back[key].status == sol.status
        assert back[key].problem.spec_hash() == sol.problem.spec_hash()
    pd.testing.assert_frame_equal(back.moments, sw.moments)
    pd.testing.assert_frame_equal(back.coefficients, sw.coefficients)
    pd.testing.assert_frame_equal(back.summary, sw.summary)
    # results are Parquet and JSON only, never pickle
    files = [p for p in tmp_path.iterdir() if p.name != store_mod.LOCK]
    assert {p.suffix for p in files} == {".parquet", ".json"}
    for p in files:
        assert not p.read_bytes().startswith(b"\x80")  # pickle's protocol marker
    table = pq.read_table(next(tmp_path.glob("*.parquet")))
    assert table.column_names == ["array", "k", "index", "basis", "value"]


def test_restart_recomputes_nothing(tmp_path):
    p = st.examples.scalar_noise()
    first = st.sweep(p, [4, 8], store=tmp_path, progress=False)
    stamps = {k: v["finished"] for k, v in _manifest(tmp_path)["points"].items()}
    again = st.sweep(p, [4, 8, 12], store=tmp_path, progress=False)
    assert again.loaded == {4, 8}
    after = _manifest(tmp_path)["points"]
    assert {k: after[k]["finished"] for k in stamps} == stamps
    assert set(after) == {"N=4", "N=8", "N=12"}
    np.testing.assert_array_equal(again[8].X, first[8].X)


def test_failures_are_recorded_and_reloaded(tmp_path):
    p = st.examples.scalar_noise()
    sw = st.sweep(p, [4], grid={"prob": [0.8, 0.9]}, store=tmp_path, errors="record", progress=False)
    entry = _manifest(tmp_path)["points"]["N=4_prob=0.9"]
    assert entry["status"] == "infeasible_initial" and "file" not in entry
    assert entry["error"] == "InfeasibleError" and entry["ok"] is False and entry["attempts"] == 1
    kept = st.sweep(p, [4], grid={"prob": [0.8, 0.9]}, store=tmp_path, errors="record", progress=False,
                    retry_failed=False)
    assert kept.loaded == {(4, 0.8), (4, 0.9)} and kept.retried == set()
    pd.testing.assert_frame_equal(kept.summary, sw.summary)
    assert isinstance(kept.failures[4, 0.9], st.InfeasibleError)
    # by default the failed point is solved again (and, infeasible for good, fails again)
    again = st.sweep(p, [4], grid={"prob": [0.8, 0.9]}, store=tmp_path, errors="record", progress=False)
    assert again.loaded == {(4, 0.8)} and again.retried == {(4, 0.9)}
    cols = ["N", "cost", "status", "iterations", "prob"]
    pd.testing.assert_frame_equal(again.summary[cols], sw.summary[cols])
    assert _manifest(tmp_path)["points"]["N=4_prob=0.9"]["attempts"] == 2
    with pytest.raises(st.InfeasibleError):
        st.sweep(p, [4], grid={"prob": [0.8, 0.9]}, store=tmp_path, errors="record", progress=False)[4, 0.9]


def test_half_written_files_are_never_read(tmp_path):
    p = st.examples.scalar_noise()
    ref = st.sweep(p, [4, 8], progress=False)
    good = tmp_path / "ref"
    st.sweep(p, [4, 8], store=good, progress=False)
    # a store killed mid-write: a temp file, and a truncated point file the manifest never listed
    d = tmp_path / "killed"
    ResultStore(d, {"spec_hash": p.spec_hash(), "make_problem": None, "method": "auto", "grid": []}).close()
    data = (good / "N=4.parquet").read_bytes()
    (d / ".tmp-abc123.parquet").write_bytes(data[: len(data) // 2])
    (d / "N=4.parquet").write_bytes(data[: len(data) // 3])
    sw = st.sweep(p, [4, 8], store=d, progress=False)
    assert sw.loaded == set()  # nothing was taken from the half-written files
    assert not list(d.glob(".tmp-*"))
    for N in (4, 8):
        np.testing.assert_array_equal(sw[N].X, ref[N].X)
    np.testing.assert_array_equal(st.load_sweep(d)[4].X, ref[4].X)


def test_a_damaged_finished_file_is_refused(tmp_path):
    st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)
    (tmp_path / "N=4.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(StoreError, match="N=4.parquet"):
        st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)


def test_atomic_write_survives_a_crash_before_the_rename(tmp_path, monkeypatch):
    target = tmp_path / "manifest.json"
    atomic_write_bytes(target, b'{"old": true}')

    def crash(src, dst):
        raise KeyboardInterrupt  # the process dies between the fsync and the rename

    monkeypatch.setattr(store_mod.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(target, b'{"new": tru')
    assert target.read_bytes() == b'{"old": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["manifest.json"]


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_store_files_respect_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        st.sweep(st.examples.scalar_noise(), [4], store=tmp_path / "s", progress=False)
        atomic_write_bytes(tmp_path / "summary.csv", b"N,cost")
        assert store_mod._umask() == umask
    finally:
        os.umask(old)
    files = [*(tmp_path / "s").glob("*.parquet"), tmp_path / "s" / "manifest.json", tmp_path / "summary.csv"]
    assert len(files) == 3
    for f in files:  # as open() would create them, not mkstemp's 0600
        assert f.stat().st_mode & 0o777 == 0o666 & ~umask, f.name


def test_one_writer_at_a_time(tmp_path):
    identity = {"spec_hash": "0", "method": "auto"}
    with ResultStore(tmp_path, identity):
        with pytest.raises(StoreError, match="another sweep is writing"):
            st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)
        assert not (tmp_path / "N=4.parquet").exists()
        st.load_sweep(tmp_path)  # reading is always allowed
    with ResultStore(tmp_path, identity) as again:  # released on close
        assert again.finished == {}


def test_other_problem_is_refused(tmp_path):
    st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)
    with pytest.raises(StoreError, match="spec_hash") as info:
        st.sweep(st.examples.scalar_noise(upper=3.0), [4], store=tmp_path, progress=False)
    assert isinstance(info.value, st.ProblemError) and "refusing to mix" in str(info.value)
    with pytest.raises(StoreError, match="method"):
        st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False, method="pce")
    with pytest.raises(StoreError, match="settings"):
        st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False,
                 settings=st.Settings(clarabel={"tol_gap_abs": 1e-10}))


def test_other_problem_from_the_same_function_is_refused(tmp_path):
    def make(prob):
        return st.examples.scalar_noise(prob=prob)

    st.sweep(make, [4], grid={"prob": [0.8]}, store=tmp_path, progress=False)

    def make(prob):
        return st.examples.scalar_noise(upper=3.0, prob=prob)

    with pytest.raises(StoreError, match="another problem spec"):
        st.sweep(make, [4], grid={"prob": [0.8]}, store=tmp_path, progress=False)


def test_other_version_is_refused(tmp_path):
    st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)
    m = _manifest(tmp_path)
    m["stochtp_version"] = "0.0.1"
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    for call in (lambda: st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False),
                 lambda: st.load_sweep(tmp_path)):
        with pytest.raises(StoreError, match=r"written by stochtp 0\.0\.1"):
            call()


def test_store_bad_input(tmp_path):
    with pytest.raises(StoreError, match="no manifest.json"):
        st.load_sweep(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(StoreError, match="cannot read manifest.json"):
        st.load_sweep(tmp_path)
    (tmp_path / "manifest.json").write_text('{"points": {}}')
    with pytest.raises(StoreError, match="not a stochtp sweep store"):
        st.sweep(st.examples.scalar_noise(), [4], store=tmp_path, progress=False)
    afile = tmp_path / "file"
    afile.write_text("")
    with pytest.raises(StoreError, match="not a directory"):
        st.sweep(st.examples.scalar_noise(), [4], store=afile, progress=False)
    with pytest.raises(st.ProblemError, match="identity"):
        ResultStore(tmp_path / "x", "id")
    noise_fn = st.StochasticLQ(0.5, 1.0, x0=[st.Normal(0, 1)], w=lambda k: [st.Normal(0, 0.1)], R=1.0)
    with pytest.raises(st.ProblemError, match="store"):
        st.sweep(noise_fn, [3], store=tmp_path / "y", progress=False)


HORIZONS = [30, 50, 70, 90]
GAMMAS = [0.0, 1e4]
METHOD = "pce"  # the full NLP: slow enough per point for a kill to land between points


def _sweep_then_kill(d: Path, at_least: int) -> dict:
    """Run the sweep in a fresh process and SIGKILL it once the manifest lists ``at_least`` points;
    return the manifest as it was left."""
    code = ("import stochtp as st\n"
            f"st.sweep(st.examples.cstr_variance(), {HORIZONS}, grid={{'gamma': {GAMMAS}}}, "
            f"method={METHOD!r}, store={str(d)!r}, progress=False)\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            # the manifest is replaced atomically: every read parses, never a partial file
            if (d / "manifest.json").exists() and len(_manifest(d)["points"]) >= at_least:
                break
            time.sleep(0.002)
        assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.stderr.read()!r}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    return _manifest(d)["points"]


@pytest.mark.slow
def test_kill_and_resume_a_real_sweep(tmp_path):
    d = tmp_path / "store"
    total = len(HORIZONS) * len(GAMMAS)
    first = _sweep_then_kill(d, at_least=1)
    assert 1 <= len(first) < total, "the first kill did not land mid-way"
    # the restarted process must not redo those points: it is killed again after one more
    second = _sweep_then_kill(d, at_least=len(first) + 1)
    assert len(first) < len(second) < total, "the second kill did not land mid-way"
    assert {k: second[k]["finished"] for k in first} == {k: v["finished"] for k, v in first.items()}
    killed_at = time.time()

    sw = st.sweep(st.examples.cstr_variance(), HORIZONS, grid={"gamma": GAMMAS}, method=METHOD, store=d,
                  progress=False)
    after = _manifest(d)["points"]
    assert sw.loaded == {(e["N"], e["params"]["gamma"]) for e in second.values()}  # read, not solved
    assert {k: after[k]["finished"] for k in second} == {k: v["finished"] for k, v in second.items()}
    from datetime import datetime
    new = [datetime.fromisoformat(v["finished"]).timestamp() for k, v in after.items() if k not in second]
    assert len(new) == total - len(second) and min(new) >= killed_at - 1e-3
    assert len(after) == total and not list(d.glob(".tmp-*"))

    ref = st.sweep(st.examples.cstr_variance(), HORIZONS, grid={"gamma": GAMMAS}, method=METHOD, progress=False)
    for key, sol in ref.solutions.items():
        np.testing.assert_array_equal(sw[key].X, sol.X)
        np.testing.assert_array_equal(sw[key].U, sol.U)
        assert sw[key].cost == sol.cost
    cols = ["N", "cost", "status", "iterations", "gamma"]
    pd.testing.assert_frame_equal(sw.summary[cols], ref.summary[cols])
