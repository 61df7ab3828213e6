"""numpydoc validation of the public API.

Every public object of ``stochtp`` (``stochtp.__all__``, less its modules and plain constants), every
public method and property that stochtp's own classes define for them, and the public objects of the
submodules users call (those of each module of ``SUBMODULES``) pass numpydoc's checks ``CHECKS``.
``docs/conf.py`` reports the same checks, with the same objects left out, while Sphinx builds the
reference (``numpydoc_validation_checks``, ``numpydoc_validation_exclude``).
"""

import ast
import functools
import importlib
import inspect
import re
import types
from pathlib import Path

import pytest

import stochtp as st

numpydoc_validate = pytest.importorskip("numpydoc.validate")
from numpydoc.docscrape import get_doc_object  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: GL08 no docstring; PR01 a parameter not documented; PR02 a documented parameter that does not exist;
#: PR07 a parameter without a description; PR08 one whose description starts in lower case; RT03 a
#: return value without a description; SS05 a summary in the third person ("Returns" for "Return");
#: GL02 the closing quotes not on the line after the text.
CHECKS = frozenset({"GL02", "GL08", "PR01", "PR02", "PR07", "PR08", "RT03", "SS05"})

#: The submodules whose public objects users call by their module's name: the names of their
#: ``__all__`` and every function and class they define under a name without a leading underscore.
SUBMODULES = ("examples", "checks", "metrics", "turnpike", "dissipativity", "paper", "mpc.polynomial",
              "plotting", "transcribe.structured")

# docstrings being rewritten in the same release: the public names defined in the files of
# PENDING_FILES, skipped with their methods and properties for now
PENDING: set[str] = set()
PENDING_FILES: set[str] = set()


def _members(qualname: str, cls: type):
    """Yield ``(name, object)`` for the public methods and properties stochtp's classes define on ``cls``."""
    seen = set()
    for base in cls.__mro__:
        if not base.__module__.startswith("stochtp"):
            continue  # object, Exception, tuple, dataclass machinery
        for attr, value in vars(base).items():
            if attr.startswith("_") or attr in seen:
                continue
            seen.add(attr)
            if isinstance(value, (staticmethod, classmethod)):
                value = getattr(cls, attr)
            if inspect.isfunction(value) or inspect.ismethod(value) \
                    or isinstance(value, (property, functools.cached_property)):
                yield f"{qualname}.{attr}", value


def _public_objects():
    """Yield ``(name, object)`` for every object the test validates (each object once)."""
    seen = set()

    def emit(name, obj):
        if id(obj) in seen:
            return
        seen.add(id(obj))
        yield name, obj
        if inspect.isclass(obj):
            yield from _members(name, obj)

    for name in st.__all__:
        obj = getattr(st, name)
        if name in PENDING or isinstance(obj, types.ModuleType) or not callable(obj):
            continue
        yield from emit(f"stochtp.{name}", obj)
    for module_name in SUBMODULES:
        module = importlib.import_module(f"stochtp.{module_name}")
        defined = [name for name, obj in vars(module).items()
                   if not name.startswith("_") and getattr(obj, "__module__", None) == module.__name__]
        for name in dict.fromkeys([*module.__all__, *defined]):
            obj = getattr(module, name)
            if name in PENDING or not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            yield from emit(f"stochtp.{module_name}.{name}", obj)


def _errors(name: str, obj) -> list[tuple[str, str]]:
    loaded = numpydoc_validate.Validator._load_obj(name)
    if isinstance(loaded, types.ModuleType):
        # ``stochtp.turnpike`` names the module to an importer; the function is the package's attribute
        report = numpydoc_validate.validate(get_doc_object(obj))
    else:
        report = numpydoc_validate.validate(name)
    return [(code, message) for code, message in report["errors"] if code in CHECKS]


def test_public_api_passes_numpydoc_validation():
    objects = list(_public_objects())
    assert len(objects) > 100, "the walk over the public API found too little"
    failures = []
    for name, obj in objects:
        failures += [f"{name}: {code} {message}" for code, message in _errors(name, obj)]
    assert not failures, f"{len(failures)} numpydoc errors:\n" + "\n".join(failures)


def _source(obj) -> str:
    path = Path(inspect.getsourcefile(obj)).resolve()
    return path.relative_to(ROOT / "stochtp").as_posix()


def test_pending_names_are_those_of_the_files_being_rewritten():
    for name in PENDING:
        assert _source(getattr(st, name)) in PENDING_FILES, name
    for name in set(st.__all__) - PENDING:
        obj = getattr(st, name, None)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert _source(obj) not in PENDING_FILES, f"{name}: add it to PENDING or rewrite its file"


def _conf_value(name: str):
    tree = ast.parse((ROOT / "docs" / "conf.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        else:
            continue
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"docs/conf.py does not set {name}")


def test_sphinx_reports_the_same_checks_and_leaves_out_the_same_names():
    conf = (ROOT / "docs" / "conf.py").read_text(encoding="utf-8")
    assert re.search(r'^\s*"numpydoc",$', conf, flags=re.M), "docs/conf.py loads numpydoc"
    assert _conf_value("numpydoc_validation_checks") == set(CHECKS)
    exclude = re.compile("|".join(_conf_value("numpydoc_validation_exclude")))
    for name in PENDING:
        assert exclude.search(f"stochtp.{name}") and exclude.search(f"stochtp.{name}.method"), name
    for name, _ in _public_objects():
        assert not exclude.search(name), f"docs/conf.py leaves out {name}, which the test validates"
