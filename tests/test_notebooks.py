"""The notebooks run top to bottom in a real Jupyter kernel (nbclient), in a scratch folder, with
JAXBED_NOTEBOOK_FAST=1 (the shorter runs they offer for CI), and show their figures as images."""

import json
import os
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_in_a_kernel_and_shows_its_figures(path, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("JAXBED_NOTEBOOK_FAST", "1")  # inherited by the kernel
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=1200, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    data = [o.get("data", {}) for o in outputs]
    assert any("image/png" in d for d in data), f"{path.name}: no figure was displayed as an image"
    text_only = [d["text/plain"] for d in data if d.get("text/plain", "").startswith("<Figure") and "image/png" not in d]
    assert not text_only, f"{path.name}: figures printed as text only: {text_only}"
    assert any(os.scandir(tmp_path)), "the notebook wrote no output"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path):
    cells = json.loads(path.read_text())["cells"]
    code = [c for c in cells if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] and c["execution_count"] is None for c in code)
