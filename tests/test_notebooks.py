"""The notebooks: stored without outputs, in sync with notebooks/build.py, and they run
(small version, ``STOCHTP_FAST=1``) with nbclient on the python3 kernel."""

import importlib.util
import os
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


def _builder():
    spec = importlib.util.spec_from_file_location("notebooks_build", NOTEBOOKS / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_notebooks_are_stored_without_outputs_and_match_their_builder(tmp_path):
    builder = _builder()
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(builder.NOTEBOOKS)
    assert {"01_motivating", "02_scalar_noise", "03_cstr", "04_variance_penalisation",
            "05_your_own_problem"} == set(builder.NOTEBOOKS)
    for fresh in builder.build(tmp_path):
        stored = nbformat.read(NOTEBOOKS / fresh.name, as_version=4)
        nbformat.validate(stored)
        code = [c for c in stored.cells if c.cell_type == "code"]
        assert code and all(c.outputs == [] and c.execution_count is None for c in code), fresh.name
        assert any(c.cell_type == "markdown" and "turnpike" in c.source for c in stored.cells)
        assert any("STOCHTP_FAST" in c.source for c in code)
        ours = nbformat.read(fresh, as_version=4)
        assert [c.source for c in ours.cells] == [c.source for c in stored.cells], \
            f"{fresh.name} is out of date: run python notebooks/build.py"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")))
def test_notebook_runs(name, tmp_path, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("STOCHTP_FAST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    NotebookClient(nb, kernel_name="python3", timeout=120, resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    # every figure cell produced an image
    figure_cells = [c for c in nb.cells if c.cell_type == "code" and "plotting." in c.source]
    for cell in figure_cells:
        assert any("image/png" in o.get("data", {}) for o in cell.outputs), cell.source
