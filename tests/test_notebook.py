"""The quickstart notebook runs end to end on a tiny setting, so it cannot rot."""
import os

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(tmp_path / "nb"))
    monkeypatch.setenv("FIBREJAX_PRECISION", "float32")
    nb = nbformat.read(os.path.join(ROOT, "notebooks", "quickstart.ipynb"), as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": os.path.join(ROOT, "notebooks")}}).execute()
    assert (tmp_path / "nb" / "results.h5").exists()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.get("outputs", []))
    assert "U_mf =" in outputs


def test_sweep_notebook_executes(tmp_path, monkeypatch):
    # The bending-modulus sweep (an ensemble of three E_b) end to end on the tiny setting.
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(tmp_path / "sweep"))
    monkeypatch.setenv("FIBREJAX_PRECISION", "float32")
    nb = nbformat.read(os.path.join(ROOT, "notebooks", "sweep_bending_modulus.ipynb"), as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": os.path.join(ROOT, "notebooks")}}).execute()
    assert (tmp_path / "sweep" / "results.h5").exists()
    assert (tmp_path / "sweep" / "umf.png").exists()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.get("outputs", []))
    assert "members: 3" in outputs and "stiffest" in outputs
