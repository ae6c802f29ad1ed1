"""The notebooks run end to end on a tiny setting, so they cannot rot."""
import os

import nbformat
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _execute(name: str, out, monkeypatch, timeout: int):
    """Run notebooks/<name> on the tiny setting, writing to ``out``; returns its text outputs.

    The kernel imports the fibrejax of this checkout (PYTHONPATH), not an installed copy.
    """
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(out))
    monkeypatch.setenv("FIBREJAX_PRECISION", "float32")
    path = [ROOT] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(path))
    nb = nbformat.read(os.path.join(ROOT, "notebooks", name), as_version=4)
    NotebookClient(nb, timeout=timeout, kernel_name="python3",
                   resources={"metadata": {"path": os.path.join(ROOT, "notebooks")}}).execute()
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []))


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    outputs = _execute("quickstart.ipynb", tmp_path / "nb", monkeypatch, 600)
    assert (tmp_path / "nb" / "results.h5").exists()
    assert "U_mf =" in outputs


def test_sweep_notebook_executes(tmp_path, monkeypatch):
    # The bending-modulus sweep (an ensemble of three E_b) end to end on the tiny setting.
    outputs = _execute("sweep_bending_modulus.ipynb", tmp_path / "sweep", monkeypatch, 900)
    assert (tmp_path / "sweep" / "results.h5").exists()
    assert (tmp_path / "sweep" / "umf.png").exists()
    assert "members: 3" in outputs and "stiffest" in outputs
