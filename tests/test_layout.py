"""The package's layering: every import of a ``stochtp`` module, at module level or inside a function,
points down, so that together they form no cycle. Read from the source with :mod:`ast` (nothing is
imported to check it), over every module of the package and its subpackages.

The layers follow the data flow: distributions → basis → problem → kernels → methods → solution →
analysis, with ``spec`` (plain dicts and TOML → problems) above ``problem``; ``docs/architecture.md``
names them.

The version is written once, in ``pyproject.toml``; ``st.__version__`` reads it.
"""

from __future__ import annotations

import ast
import graphlib
import importlib.metadata
import pickle
import textwrap
from pathlib import Path

import pytest
import tomllib

import stochtp as st

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "stochtp"

# -- the import graph, from the source ---------------------------------------------------------------
def _modules(package: Path) -> dict[str, Path]:
    """Module name → file, for every ``*.py`` of ``package`` and of its subpackages."""
    files = sorted(package.rglob("*.py"))
    out = {}
    for path in files:
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool, modules) -> set[str]:
    """The package modules one import statement loads (their parent packages included)."""
    names = []
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        if node.level:
            base = importer.split(".") if is_package else importer.split(".")[:-1]
            base = base[: len(base) - node.level + 1]
            source = ".".join(base + ([node.module] if node.module else []))
        else:
            source = node.module or ""
        submodules = [f"{source}.{alias.name}" for alias in node.names if f"{source}.{alias.name}" in modules]
        names = submodules + ([source] if len(submodules) < len(node.names) else [])
    out = set()
    ancestors = {".".join(importer.split(".")[:i]) for i in range(1, importer.count(".") + 1)}
    for name in names:
        parts = name.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a/__init__ and a/b/__init__ first
            prefix = ".".join(parts[:i])
            # the importer's own packages are already being imported: a dependency only if named
            if prefix in modules and (prefix == name or prefix not in ancestors):
                out.add(prefix)
    out.discard(importer)
    return out


def _is_type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def import_graph(package: Path) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """``(module_level, lazy)``: for each module, the package modules it imports when it is imported,
    and those it imports only inside a function. ``if TYPE_CHECKING:`` blocks are not run: skipped."""
    modules = _modules(package)
    top: dict[str, set[str]] = {m: set() for m in modules}
    lazy: dict[str, set[str]] = {m: set() for m in modules}

    for name, path in modules.items():
        is_package = path.name == "__init__.py"

        def visit(node, inside_function: bool, name=name, is_package=is_package):
            for child in ast.iter_child_nodes(node):
                if _is_type_checking(child):
                    for sub in child.orelse:
                        visit(ast.Module(body=[sub], type_ignores=[]), inside_function)
                    continue
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    (lazy if inside_function else top)[name] |= _targets(child, name, is_package, modules)
                visit(child, inside_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                    ast.Lambda)))

        visit(ast.parse(path.read_text(encoding="utf-8"), str(path)), False)
        lazy[name] -= top[name]
    return top, lazy


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (``[a, b, …, a]``), or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        return list(reversed(exc.args[1]))
    return None


def _reaches(graph: dict[str, set[str]], start: str, goal: str) -> bool:
    seen, todo = set(), [start]
    while todo:
        node = todo.pop()
        if node == goal:
            return True
        if node not in seen:
            seen.add(node)
            todo.extend(graph.get(node, ()))
    return False


def cycle_closing_lazy_imports(package: Path) -> set[tuple[str, str]]:
    """The lazy imports ``a → b`` for which ``b`` already imports ``a`` at module level."""
    top, lazy = import_graph(package)
    return {(a, b) for a, targets in lazy.items() for b in targets if _reaches(top, b, a)}


# -- the package -------------------------------------------------------------------------------------
def test_the_module_level_imports_form_no_cycle():
    top, _ = import_graph(PACKAGE)
    assert "stochtp.problem" in top and "stochtp.transcribe.conic" in top
    cycle = find_cycle(top)
    assert cycle is None, "module-level import cycle: " + " → ".join(cycle)


def _every_import(package: Path) -> dict[str, set[str]]:
    """For each module, the package modules it imports, at module level or inside a function."""
    top, lazy = import_graph(package)
    return {m: top[m] | lazy[m] for m in top}


def test_problem_sits_below_spec():
    top, lazy = import_graph(PACKAGE)
    every = _every_import(PACKAGE)
    assert "stochtp.problem" in top["stochtp.spec"]
    for upper in ("stochtp.spec", "stochtp.solve", "stochtp.sweep", "stochtp.stationary", "stochtp"):
        assert not _reaches(every, "stochtp.problem", upper), f"stochtp.problem imports {upper}"
    assert not lazy["stochtp.problem"]


def test_the_subpackages_are_read():
    top, lazy = import_graph(PACKAGE)
    assert {"stochtp.stationary.pair", "stochtp.mpc.runner", "stochtp.lq", "stochtp.metrics"} <= set(top)
    assert "stochtp.stationary.cone_program" in top["stochtp.stationary.pair"]
    assert "stochtp.transcribe.galerkin" in lazy["stochtp.solve"]  # a function-level import is seen
    assert {"stochtp.transcribe.structured.ipm", "stochtp.transcribe.galerkin.chaos",
            "stochtp.plotting.trajectories"} <= set(top)


def test_the_methods_share_only_what_lies_below_them():
    """The conic interior-point method and the structured one share the BLAS thread limit
    (``stochtp._threads``), not each other's modules."""
    every = _every_import(PACKAGE)
    assert "stochtp._threads" in every["stochtp.transcribe.socp.method"]
    assert not _reaches(every, "stochtp.transcribe.socp", "stochtp.transcribe.structured")
    assert not _reaches(every, "stochtp.transcribe.structured", "stochtp.transcribe.socp")


def test_no_import_points_up():
    cycle = find_cycle(_every_import(PACKAGE))
    assert cycle is None, ("an import, at module level or inside a function, closes a cycle (move the code to "
                           "the layer it belongs to): " + " → ".join(cycle))


def test_no_lazy_import_closes_a_cycle():
    closing = cycle_closing_lazy_imports(PACKAGE)
    assert not closing, f"lazy imports that close a cycle: {sorted(closing)}"


def test_a_pickled_problem_is_rebuilt_through_its_spec():
    p = st.examples.cstr()
    q = pickle.loads(pickle.dumps(p))
    assert q.spec_hash() == p.spec_hash() and q is not p


# -- the check itself can fail ---------------------------------------------------------------------------
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "stochtp"
    (root / "transcribe").mkdir(parents=True)
    for rel, text in {"__init__.py": "", "transcribe/__init__.py": "", **files}.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(textwrap.dedent(text), encoding="utf-8")
    return root


def test_the_check_finds_a_module_level_cycle(tmp_path):
    pkg = _package(tmp_path, {
        "problem.py": "from .errors import ProblemError\nfrom .spec import load_spec\n",
        "spec.py": "from .problem import StochasticLQ\n",
        "errors.py": "",
    })
    top, _ = import_graph(pkg)
    assert top["stochtp.problem"] == {"stochtp.errors", "stochtp.spec"}
    cycle = find_cycle(top)
    assert cycle is not None and set(cycle) == {"stochtp.problem", "stochtp.spec"} and cycle[0] == cycle[-1]


@pytest.mark.parametrize("importer, text", [
    ("store.py", "from . import __version__\n"),                      # a name of the package itself
    ("store.py", "import stochtp\n"),
    ("transcribe/conic.py", "from ..spec import SweepSpec\n"),        # two levels up
    ("transcribe/conic.py", "try:\n    from stochtp.spec import x\nexcept ImportError:\n    x = None\n"),
    ("transcribe/conic.py", "class C:\n    from .. import spec\n"),   # a class body runs on import
])
def test_the_check_follows_every_spelling_of_an_import(tmp_path, importer, text):
    pkg = _package(tmp_path, {
        "__init__.py": "from .transcribe.conic import Certificate\nfrom .store import ResultStore\n"
                       "__version__ = '1'\n",
        "spec.py": "from .transcribe import conic\n",
        "store.py": "", "transcribe/conic.py": "",
        importer: text,
    })
    top, _ = import_graph(pkg)
    assert find_cycle(top) is not None


def test_lazy_and_type_checking_imports_are_not_module_level(tmp_path):
    pkg = _package(tmp_path, {
        "problem.py": """
            from typing import TYPE_CHECKING
            from .errors import ProblemError
            if TYPE_CHECKING:
                from .spec import SweepSpec
            else:
                from .errors import ProblemError as E

            def to_problem(spec):
                from .spec import problem_from_dict
                return problem_from_dict(spec)
            """,
        "spec.py": "from .problem import StochasticLQ\nfrom . import errors\n",
        "errors.py": "",
    })
    top, lazy = import_graph(pkg)
    assert top["stochtp.problem"] == {"stochtp.errors"} and lazy["stochtp.problem"] == {"stochtp.spec"}
    assert top["stochtp.spec"] == {"stochtp.problem", "stochtp.errors"}  # `from . import errors`: the submodule
    assert find_cycle(top) is None
    assert cycle_closing_lazy_imports(pkg) == {("stochtp.problem", "stochtp.spec")}
    cycle = find_cycle(_every_import(pkg))  # the lazy import closes a cycle of the whole graph
    assert cycle is not None and set(cycle) == {"stochtp.problem", "stochtp.spec"}


def test_the_check_reads_subpackages(tmp_path):
    pkg = _package(tmp_path, {
        "lq.py": "def gain():\n    from .mpc.runner import mpc\n",
        "mpc/__init__.py": "from .runner import mpc\n",
        "mpc/runner.py": "from ..lq import gain\n",
    })
    top, lazy = import_graph(pkg)
    assert top["stochtp.mpc.runner"] == {"stochtp.lq"} and lazy["stochtp.lq"] == {"stochtp.mpc", "stochtp.mpc.runner"}
    assert find_cycle(top) is None and find_cycle(_every_import(pkg)) is not None


# -- one version ----------------------------------------------------------------------------------------
def _pyproject_version() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]


def test_the_version_is_written_once():
    assert st.__version__ == _pyproject_version() == importlib.metadata.version("stochtp")
    text = (PACKAGE / "__init__.py").read_text(encoding="utf-8")
    assert _pyproject_version() not in text


def test_an_uninstalled_tree_reads_its_pyproject(monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    from stochtp.version import version

    assert version() == _pyproject_version()
