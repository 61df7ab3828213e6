"""The package as a user gets it: a wheel built from the sources, installed into a fresh virtual
environment (dependencies from the current one, nothing downloaded for the install) and used
from a folder outside the source tree, through the API and the ``stochtp`` command."""

import os
import shutil
import subprocess
import sys
import textwrap
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow

SPEC = """\
[system]
A = 2.0
B = 1.0
states = ["x"]
inputs = ["u"]
x0 = [{dist = "uniform", low = 0.6, high = 1.4}]
w = [{dist = "normal", mean = 0.0, std = 0.5}]

[cost]
R = 1.0

[[chance]]
state = "x"
lower = -2.0
upper = 2.0
prob = 0.8

[sweep]
horizons = [6, 12]
"""


def _local_backend_builds() -> bool:
    """Whether the installed setuptools meets the build requirement (``setuptools>=77``, which
    reads the SPDX ``license`` string and writes wheels itself)."""
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


def _run(args, cwd, env, timeout=300):
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(python, stochtp script, work dir, env)`` of a venv with the built wheel installed."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy, so that the build leaves no build/ or egg-info in the work tree
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "stochtp", src / "stochtp", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    dist = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-w", str(dist), "--quiet"]
    if _local_backend_builds():
        cmd.append("--no-build-isolation")
    proc = _run(cmd, cwd=tmp, env=env)
    if proc.returncode != 0 and not _local_backend_builds() and \
            any(s in proc.stdout + proc.stderr for s in ("No matching distribution", "Could not find a version",
                                                         "NewConnectionError", "Network is unreachable")):
        pytest.skip("the build backend (setuptools>=77) is neither installed nor reachable")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (wheel,) = dist.glob("stochtp-*.whl")
    env_dir = tmp / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    # the venv's python runs the current pip (a system site package) to install the wheel alone
    proc = _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)],
                cwd=tmp, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    work = tmp / "work"
    work.mkdir()
    return python, bindir / "stochtp", work, env_dir, env


def test_the_installed_wheel_solves_and_loads_a_spec(installed):
    python, _, work, env_dir, env = installed
    (work / "scalar.toml").write_text(SPEC, encoding="utf-8")
    code = textwrap.dedent("""
        import stochtp as st
        sol = st.solve(st.examples.scalar_noise(), 12)
        spec = st.load_spec("scalar.toml")
        print(st.__file__)
        print(sol.success, round(float(sol.state_variance[6, 0]), 2), spec.horizons, spec.problem.state_names)
    """)
    proc = _run([str(python), "-c", code], cwd=work, env=env)
    assert proc.returncode == 0, proc.stderr
    where, result = proc.stdout.strip().splitlines()[-2:]
    module = Path(where).resolve()
    assert module.is_relative_to(env_dir.resolve()), where  # the wheel's copy, not the sources
    assert not module.is_relative_to(ROOT)
    assert result == "True 0.33 [6, 12] ('x',)"  # Var x → 1/3 in the middle of the horizon


def test_the_installed_command_runs_a_sweep(installed):
    _, script, work, env_dir, env = installed
    assert script.exists()
    (work / "scalar.toml").write_text(SPEC, encoding="utf-8")
    proc = _run([str(script), "sweep", "scalar.toml", "--out", "out", "--no-progress"], cwd=work, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = (work / "out" / "summary.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("N,cost,status") and len(lines) == 3  # the header and N = 6, 12
