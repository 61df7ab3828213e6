"""The package as a user gets it: a wheel built from the sources, installed into a fresh virtual
environment (dependencies from the current one, nothing downloaded for the install) and used
from a folder outside the source tree, through the API and the ``stochtp`` command.

The fresh environment sees the packages of the running one, wherever they live: installed system-wide,
or in the virtual environment pytest itself runs in (whose packages a venv made with
``system_site_packages=True`` would not see: it exposes the base interpreter's).  The README's quick
start (an editable install, then the tests that depend on where packages live) runs in such an
environment too."""

import os
import shutil
import site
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


def package_dirs() -> list[str]:
    """The directories the running interpreter imports installed packages from: its site-packages
    (a virtual environment's own, and the base's where that one includes them), the user's, and any
    other such directory on ``sys.path`` (one added by a ``.pth`` file); never the source tree."""
    dirs = [*site.getsitepackages(), *([site.getusersitepackages()] if site.ENABLE_USER_SITE else [])]
    dirs += [p for p in sys.path if {"site-packages", "dist-packages"} & set(Path(p).parts)]
    out = []
    for d in dirs:
        path = Path(d).resolve()
        if path.is_dir() and not path.is_relative_to(ROOT) and str(path) not in out:
            out.append(str(path))
    return out


def fresh_venv(env_dir: Path) -> tuple[Path, Path]:
    """A virtual environment made from the current interpreter that sees the current environment's
    packages (a ``.pth`` file listing :func:`package_dirs`, after its own site-packages): ``(python,
    bin dir)``.  Its own site-packages come first, so what is installed into it wins."""
    venv.EnvBuilder(system_site_packages=False, with_pip=False, symlinks=os.name != "nt").create(env_dir)
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    (purelib / "_stochtp_test_parent.pth").write_text("\n".join(package_dirs()) + "\n", encoding="utf-8")
    return python, bindir


def clean_env(bindir: Path | None = None) -> dict:
    """The environment of a child process: no PYTHONPATH (the sources), no active virtual environment
    but ``bindir``'s (first on ``PATH``)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    if bindir is not None:
        env["PATH"] = os.pathsep.join([str(bindir), env.get("PATH", "")])
        env["VIRTUAL_ENV"] = str(bindir.parent)
    return env


def _local_backend_builds() -> bool:
    """Whether the installed setuptools meets the build requirement (``setuptools>=77``, which
    reads the SPDX ``license`` string and writes wheels itself)."""
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


def _unreachable(proc) -> bool:
    """Whether pip failed because the package index could not be reached (no network)."""
    return any(s in proc.stdout + proc.stderr for s in ("No matching distribution", "Could not find a version",
                                                        "NewConnectionError", "Network is unreachable"))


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
    env = clean_env()
    dist = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-w", str(dist), "--quiet"]
    if _local_backend_builds():
        cmd.append("--no-build-isolation")
    proc = _run(cmd, cwd=tmp, env=env)
    if proc.returncode != 0 and not _local_backend_builds() and _unreachable(proc):
        pytest.skip("the build backend (setuptools>=77) is neither installed nor reachable")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (wheel,) = dist.glob("stochtp-*.whl")
    env_dir = tmp / "venv"
    python, bindir = fresh_venv(env_dir)
    env = clean_env(bindir)
    # the venv's python runs the current environment's pip to install the wheel alone (a stochtp the
    # current environment has is left where it is: the venv's own copy comes first on its path)
    proc = _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "--quiet",
                 str(wheel)], cwd=tmp, env=env)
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


def test_the_fresh_venv_sees_the_current_environments_packages(tmp_path):
    python, bindir = fresh_venv(tmp_path / "venv")
    code = ("import sys, clarabel, casadi, numba, pandas, scipy; "
            "print(sys.prefix != sys.base_prefix, clarabel.__file__)")
    proc = _run([str(python), "-c", code], cwd=tmp_path, env=clean_env(bindir))
    assert proc.returncode == 0, proc.stderr
    inside, where = proc.stdout.split()
    assert inside == "True"
    import clarabel

    assert Path(where).resolve() == Path(clarabel.__file__).resolve()  # the current environment's copy


def test_the_readme_quick_start_in_a_fresh_venv(tmp_path):
    """The README's install command in a virtual environment made from the current interpreter (an
    editable install; the dependencies resolved from the current environment, nothing downloaded),
    then, inside it, ``stochtp --help`` and the tests that depend on where packages live: this file's
    wheel test runs with pytest inside a venv and makes its own venv from that one."""
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", ".git", "build", "dist",
                                                             "docs", "notebooks", "benchmarks", ".pytest_cache",
                                                             ".hypothesis", "stochtp-paper", "out"))
    python, bindir = fresh_venv(tmp_path / "venv")
    env = clean_env(bindir)
    cmd = [str(python), "-m", "pip", "install", "--no-deps", "--ignore-installed", "--quiet", "-e", "."]
    if _local_backend_builds():  # else pip fetches the build backend alone (never a dependency: --no-deps)
        cmd += ["--no-build-isolation", "--no-index"]
    proc = _run(cmd, cwd=src, env=env)
    if proc.returncode != 0 and not _local_backend_builds() and _unreachable(proc):
        pytest.skip("the build backend (setuptools>=77) is neither installed nor reachable")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = _run([str(bindir / "stochtp"), "--help"], cwd=tmp_path, env=env)
    assert proc.returncode == 0 and "paper" in proc.stdout and "sweep" in proc.stdout, proc.stderr
    where = _run([str(python), "-c", "import stochtp; print(stochtp.__file__)"], cwd=tmp_path, env=env)
    assert Path(where.stdout.strip()).resolve().is_relative_to(src.resolve()), where.stdout + where.stderr
    proc = _run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_wheel.py",
                 "-k", "not quick_start"], cwd=src, env=env, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert " passed" in proc.stdout and "skipped" not in proc.stdout, proc.stdout[-1000:]
