"""What a new process pays: ``import stochtp`` and ``stochtp --help`` import none of the heavy
dependencies (each is imported by the code that needs it), and numba's one-off compilation of the
kernels is announced once, the first time it happens, and not when the kernels come from its cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from helpers.problems import msd_problem

import stochtp as st

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy.stats", "casadi", "numba", "matplotlib", "clarabel")


def _run(code: str, env: dict | None = None) -> subprocess.CompletedProcess:
    environ = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env=environ, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


def _loaded(code: str, names=HEAVY) -> list[str]:
    """The modules of ``names`` in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    out = _run(textwrap.dedent(code) + f"\nimport json, sys\nprint(json.dumps([m for m in {list(names)!r} if m in sys.modules]))")
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_stochtp_loads_no_heavy_dependency():
    assert _loaded("import stochtp") == []
    assert _loaded("import stochtp", ("numpy", "pandas", "scipy")) == []


def test_every_public_name_resolves_without_a_heavy_dependency():
    code = """
        import stochtp as st
        for name in st.__all__:
            getattr(st, name)
        assert callable(st.solve) and callable(st.sweep) and callable(st.mpc) and callable(st.stationary)
        assert callable(st.turnpike) and callable(st.dissipativity) and st.examples.cstr().n == 2
    """
    assert _loaded(code) == []


def test_a_solve_imports_what_its_method_needs_only():
    code = """
        import stochtp as st
        p = st.examples.scalar_noise()
        st.solve(p.replace(chance=[]), 12).moments
        st.solve(p, 12, method="conic").moments
    """
    # the closed form and the conic path: no NLP (CasADi), no plotting, no quantile of scipy.stats
    assert _loaded(code, ("casadi", "matplotlib", "scipy.stats")) == []


def test_the_check_sees_a_dependency_that_is_loaded():
    assert _loaded("import stochtp.plotting") == ["matplotlib"]
    assert _loaded("import stochtp as st; st.solve(st.examples.scalar_noise(), 6, method='pce')",
                   ("casadi",)) == ["casadi"]


def test_stochtp_help_imports_no_numerical_library():
    code = """
        from stochtp.cli import main
        try:
            main(["--help"])
        except SystemExit as exc:
            assert exc.code == 0
    """
    assert _loaded(code, ("numpy", "pandas", "scipy", *HEAVY)) == []


def test_the_package_attribute_stays_the_function_when_its_module_is_imported():
    code = """
        import importlib, types
        import stochtp as st
        importlib.import_module("stochtp.sweep")  # imports stochtp.solve, stochtp.stationary, ... first
        importlib.import_module("stochtp.mpc")
        for name in ("solve", "sweep", "stationary", "turnpike", "dissipativity", "mpc"):
            assert callable(getattr(st, name)) and not isinstance(getattr(st, name), types.ModuleType), name
        from stochtp import solve
        assert solve is importlib.import_module("stochtp.solve").solve
    """
    _run(code)


ANNOUNCED = "numba is compiling stochtp's kernels"


@pytest.mark.slow
def test_the_kernels_compile_on_first_call_and_say_so_once(tmp_path):
    code = """
        import numpy as np
        from stochtp import _kernels as K
        three = (K.forward_affine, K.backward_affine, K.closed_loop_covariances)
        print(K.ready(three))                                  # before any call: compiled or cached?
        Acl = np.tile(0.5 * np.eye(2), (4, 1, 1))
        x = K.forward_affine(Acl, np.zeros((4, 2)), np.array([1.0, 2.0]))
        assert np.allclose(x[-1], [0.0625, 0.125])            # x(k) = 0.5^k x(0)
        p = K.backward_affine(Acl, np.zeros((2, 4, 2)), np.array([1.0, 1.0]))
        assert np.allclose(p[0], [0.0625, 0.0625])
        sig = K.closed_loop_covariances(Acl, np.tile(np.eye(2), (5, 1, 1)))
        assert np.allclose(sig[1], 1.25 * np.eye(2))
        print(sum(len(k.dispatcher.signatures) for k in three), K.ready(three))
    """
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    cold = _run(code, env)
    assert cold.stderr.count(ANNOUNCED) == 1, cold.stderr  # three kernels compiled, one line
    assert str(tmp_path) in cold.stderr
    warm = _run(code, env)
    assert ANNOUNCED not in warm.stderr, warm.stderr  # loaded from the cache: nothing to say
    assert cold.stdout.split() == ["False", "3", "True"]  # not ready before the first call, then compiled
    assert warm.stdout.split() == ["True", "3", "True"]  # in the disk cache before any call


def test_auto_predicts_the_compilation_where_the_kernels_are_not_ready(monkeypatch):
    import importlib

    from stochtp import _kernels
    from stochtp.transcribe.socp import _compiled

    solve = importlib.import_module("stochtp.solve")  # the module (stochtp.solve is the function)

    p = msd_problem()
    monkeypatch.setattr(_kernels.Kernel, "ready", lambda self: True)
    ready = {m: getattr(solve, f"{m}_seconds")(p, 30) for m in ("ipm", "structured")}
    monkeypatch.setattr(_kernels.Kernel, "ready", lambda self: self not in _compiled.KERNELS)
    auto = st.Settings().auto
    assert solve.ipm_seconds(p, 30) == pytest.approx(ready["ipm"] + auto.ipm_compile_time)
    assert solve.structured_seconds(p, 30) == pytest.approx(ready["structured"])
    monkeypatch.setattr(_kernels.Kernel, "ready", lambda self: self in _compiled.KERNELS)
    assert solve.structured_seconds(p, 30) == pytest.approx(ready["structured"] + auto.structured_compile_time)
    slow = st.Settings(auto={"structured_compile_time": 100.0})
    assert solve.structured_seconds(p, 30, slow) == pytest.approx(ready["structured"] + 100.0)
    # a kernel not compiled yet costs its share of the compile time
    monkeypatch.setattr(_kernels.Kernel, "ready", lambda self: self is not _kernels.newton_band)
    share = auto.structured_compile_time / len(_kernels.KERNELS)
    assert solve.structured_seconds(p, 30) == pytest.approx(ready["structured"] + share)
    # the first solve of a small problem after installing is not held up by a compilation: the conic
    # path, predicted far cheaper than the compilation, goes first
    steps = [s.method for s in solve._chain(p, 30, "auto", st.Settings())]
    assert steps[0] == "conic", steps


def test_a_kernel_is_compiled_once_whatever_its_callers_hand_it():
    # writeable or read-only, C- or Fortran-ordered inputs: one compiled signature
    code = """
        import numpy as np
        from stochtp import _kernels as K
        Acl = np.tile(0.5 * np.eye(2), (3, 1, 1))
        offset = np.zeros((3, 2))
        frozen = Acl.copy(); frozen.flags.writeable = False
        for a, x0 in ((Acl, np.ones(2)), (frozen, np.ones((2, 2))[:, 0]), (np.asfortranarray(Acl), np.ones(2))):
            assert np.allclose(K.forward_affine(a, offset, x0)[-1], 0.125)
        print(len(K.forward_affine.dispatcher.signatures))
    """
    assert _run(code).stdout.split()[-1] == "1"
