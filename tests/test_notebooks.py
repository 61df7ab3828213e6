"""The notebooks: stored without outputs, in sync with notebooks/build.py, and they run
(small version, ``STOCHTP_FAST=1``) with nbclient on the python3 kernel."""

import os
from pathlib import Path

import nbformat
import pytest
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


def _builder():
    return load_script(NOTEBOOKS / "build.py", "notebooks_build")


def test_notebooks_are_stored_without_outputs_and_match_their_builder(tmp_path):
    builder = _builder()
    assert {"01_motivating", "02_scalar_noise", "03_cstr", "04_variance_penalisation",
            "05_your_own_problem"} <= set(builder.NOTEBOOKS)
    for path in NOTEBOOKS.glob("*.ipynb"):  # every notebook here, built or not, is stored clean
        stored = nbformat.read(path, as_version=4)
        nbformat.validate(stored)
        code = [c for c in stored.cells if c.cell_type == "code"]
        assert code and all(c.outputs == [] and c.execution_count is None for c in code), path.name
    for fresh in builder.build(tmp_path):
        stored = nbformat.read(NOTEBOOKS / fresh.name, as_version=4)
        assert any(c.cell_type == "markdown" and "turnpike" in c.source for c in stored.cells)
        assert any("STOCHTP_FAST" in c.source for c in stored.cells if c.cell_type == "code")
        ours = nbformat.read(fresh, as_version=4)
        assert [c.source for c in ours.cells] == [c.source for c in stored.cells], \
            f"{fresh.name} is out of date: run python notebooks/build.py"


@pytest.mark.slow
def test_notebooks_run(tmp_path, monkeypatch):
    """Every notebook, in one kernel (its imports paid once), the namespace reset between
    notebooks so that none can lean on another's variables."""
    from nbclient import NotebookClient
    from nbformat.v4 import new_code_cell, new_notebook

    monkeypatch.setenv("STOCHTP_FAST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    paths = sorted(NOTEBOOKS.glob("*.ipynb"))
    cells, owner = [], []
    for path in paths:
        cells.append(new_code_cell("%reset -f"))
        owner.append(None)
        for cell in nbformat.read(path, as_version=4).cells:
            cells.append(cell)
            owner.append(path.stem)
    nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                            "language": "python"}})
    NotebookClient(nb, kernel_name="python3", timeout=180, allow_errors=True,
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    for cell, name in zip(nb.cells, owner, strict=True):
        if cell.cell_type != "code":
            continue
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, f"{name}: {errors[0].ename}: {errors[0].evalue}\n{cell.source}"
        if name and "plotting." in cell.source:  # a figure cell shows its figure
            assert any("image/png" in o.get("data", {}) for o in cell.outputs), f"{name}: {cell.source}"
