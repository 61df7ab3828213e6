"""The package's layering: the module-level imports of ``stochtp/*.py`` and ``stochtp/transcribe/*.py``
form no cycle, read from the source with :mod:`ast` (nothing is imported to check it).

The layers follow the data flow: distributions → basis → problem → transcription → solution →
analysis, with ``spec`` (plain dicts and TOML → problems) above ``problem``. A module may still import
a higher one inside a function (a lazy import, run once the package is fully imported); those that
close a cycle are listed in :data:`LAZY`, with the reason, so that a new one is a decision, not an
accident.

The version is written once, in ``pyproject.toml``; ``st.__version__`` reads it.
"""

from __future__ import annotations

import ast
import graphlib
import importlib.metadata
import pickle
import textwrap
import tomllib
from pathlib import Path

import pytest

import stochtp as st

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "stochtp"

#: Lazy imports (inside a function) that would close a cycle at module level: importer → imported.
LAZY = {
    ("stochtp.problem", "stochtp.spec"):
        "StochasticLQ.__reduce__ pickles a problem as its plain spec, rebuilt by spec.problem_from_dict",
    ("stochtp.store", "stochtp"):
        "the package version, written into and checked against a store's manifest",
    ("stochtp.turnpike", "stochtp.dissipativity"):
        "the pathwise L2 distance of st.turnpike(metric='l2') is computed by the dissipativity module",
    ("stochtp.sweep", "stochtp.polynomial_analysis"):
        "st.sweep of a PolynomialOCP dispatches to its sweep over horizons, which returns a Sweep",
    ("stochtp.turnpike", "stochtp.polynomial_analysis"):
        "st.turnpike of PolynomialSolutions dispatches to the moment turnpike, whose result is a Turnpike",
}


# -- the import graph, from the source ---------------------------------------------------------------
def _modules(package: Path) -> dict[str, Path]:
    """Module name → file, for ``package/*.py`` and ``package/transcribe/*.py``."""
    files = sorted(package.glob("*.py")) + sorted((package / "transcribe").glob("*.py"))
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

        def visit(node, inside_function: bool):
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


def test_problem_sits_below_spec():
    top, lazy = import_graph(PACKAGE)
    assert "stochtp.problem" in top["stochtp.spec"]
    for upper in ("stochtp.spec", "stochtp.solve", "stochtp.sweep", "stochtp.stationary", "stochtp"):
        assert not _reaches(top, "stochtp.problem", upper), f"stochtp.problem imports {upper} at module level"
    assert lazy["stochtp.problem"] <= {"stochtp.spec"}


def test_every_lazy_import_that_closes_a_cycle_is_noted():
    closing = cycle_closing_lazy_imports(PACKAGE)
    unnoted = closing - set(LAZY)
    assert not unnoted, (f"lazy imports that close a cycle, not in LAZY (add them with the reason, or "
                         f"move the code to the layer it belongs to): {sorted(unnoted)}")


def test_a_pickled_problem_is_rebuilt_through_its_spec():
    p = st.examples.cstr()
    q = pickle.loads(pickle.dumps(p))
    assert q.spec_hash() == p.spec_hash() and q is not p


# -- the check itself can fail ---------------------------------------------------------------------------
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "stochtp"
    (root / "transcribe").mkdir(parents=True)
    for rel, text in {"__init__.py": "", "transcribe/__init__.py": "", **files}.items():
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
    assert st._version() == _pyproject_version()
