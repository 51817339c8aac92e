"""notebooks/demo.ipynb runs end to end (small size) in a real Jupyter kernel."""
from __future__ import annotations

import json

import pytest

from tests.conftest import ROOT, check_figures


@pytest.mark.slow
def test_demo_notebook_executes(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("TRIPOSE_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("TRIPOSE_NOTEBOOK_RUN", str(tmp_path / "run"))
    monkeypatch.setenv("TRIPOSE_NOTEBOOK_CACHE", str(tmp_path / "cache"))
    nb = nbformat.read(ROOT / "notebooks" / "demo.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "rotation error" in text and "classification" in text
    # The model file answers as the run, and poses two objects of one photo.
    assert "from the model file: " in text and "the same pose as the run's: True" in text
    assert text.count("(true toy") >= 3 and (tmp_path / "run" / "toy.tripose").is_file()
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # histogram, confusion matrix, the predicted pose, the drawn poses
    check_figures(json.loads((tmp_path / "run" / "eval" / "toy" / "metrics.json").read_text()))
