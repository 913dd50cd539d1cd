"""Every notebook in notebooks/ executes top to bottom, and matches its jupytext script."""

import glob
import os

import nbclient
import nbformat
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_executes(path):
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": os.path.dirname(path)}}
    )
    client.execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_matches_its_script(path):
    """The .ipynb is generated from the paired .py (jupytext): their code cells agree."""
    import jupytext

    script = path[:-6] + ".py"
    assert os.path.exists(script), f"{script} (jupytext pair) is missing"
    a = [c.source.strip() for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
    b = [c.source.strip() for c in jupytext.read(script).cells if c.cell_type == "code"]
    assert a == b


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_carries_its_outputs(path):
    """The committed notebook was executed (`make notebooks`): every code cell ran, in order,
    so a reader of the repository or of the documentation site sees the results."""
    cells = [c for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
    counts = [c.get("execution_count") for c in cells]
    assert all(isinstance(k, int) for k in counts), f"cells not executed: {counts} (run `make notebooks`)"
    assert counts == sorted(counts), f"cells executed out of order: {counts}"
    assert any(c.get("outputs") for c in cells)
    errors = [o for c in cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
