"""Sphinx configuration of the stochtp documentation.

Build with ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` (needs the ``docs``
extra: ``pip install -e ".[docs]"``).  At build time this file

* copies the notebooks of ``notebooks/`` into ``docs/notebooks/``, where myst-nb executes them
  (in full; ``STOCHTP_FAST=1 python -m sphinx ...`` runs their small version instead);
* writes the benchmark pages from ``benchmarks/results/`` (``docs/make_benchmark_pages.py``).
"""

from __future__ import annotations

import os
import runpy
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

import stochtp  # noqa: E402

# -- project ------------------------------------------------------------------------------------
project = "stochtp"
author = "the stochtp authors"
copyright = "the stochtp authors"
version = release = stochtp.__version__

# -- generated sources --------------------------------------------------------------------------
# The notebooks' kernels inherit this environment (STOCHTP_FAST=1 there selects their small version);
# their figures are captured by the inline backend, whatever backend the shell asks for.
os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)


def _copy_notebooks() -> None:
    """Copy ``notebooks/*.ipynb`` next to their index page (only those that changed)."""
    target = DOCS / "notebooks"
    target.mkdir(exist_ok=True)
    for source in sorted((ROOT / "notebooks").glob("*.ipynb")):
        dest = target / source.name
        if not dest.exists() or dest.read_bytes() != source.read_bytes():
            shutil.copyfile(source, dest)
    for stale in target.glob("*.ipynb"):
        if not (ROOT / "notebooks" / stale.name).exists():
            stale.unlink()


_copy_notebooks()
runpy.run_path(str(DOCS / "make_benchmark_pages.py"), run_name="__docs__")["write_pages"]()

# -- extensions ---------------------------------------------------------------------------------
extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
]
templates_path = ["_templates"]
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "README.md"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"

# MyST
myst_enable_extensions = ["amsmath", "colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# myst-nb: execute every notebook at build time (they are stored without outputs)
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_in_temp = True
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# autodoc / autosummary / numpydoc
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
# numpydoc's validation of every object the reference renders, with the checks tests/test_numpydoc.py
# runs over the public API (a warning each, so an error under -W): no docstring (GL08), a parameter
# not documented (PR01), a documented one that does not exist (PR02), one without a description (PR07)
# or whose description starts in lower case (PR08), a return value without one (RT03), a summary in
# the third person (SS05), closing quotes not on their own line (GL02).
numpydoc_validation_checks = {"GL02", "GL08", "PR01", "PR02", "PR07", "PR08", "RT03", "SS05"}
# Left out: the plain constants the module pages render (numpydoc validates the docstring of their
# value's type, a dict's or a tuple's; their own is the ``#:`` comment); and for now, docstrings being
# rewritten in the same release, the names of PENDING in tests/test_numpydoc.py (which checks that the
# two agree) and the module transcribe.galerkin (not rendered: the reference does not list it).
numpydoc_validation_exclude = {
    r"^stochtp\.examples\.(PAPER_HORIZONS|FOUR_TANK_MPC)$",
    r"^stochtp\.paper\.PAPER_FIGURES$",
    r"^stochtp\.transcribe\.galerkin\.",
}

# -- HTML ---------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"stochtp {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_static_path: list[str] = []
html_show_sourcelink = False
