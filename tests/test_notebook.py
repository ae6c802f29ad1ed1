"""The notebooks run end to end on tiny settings, so they cannot rot."""
import os

import nbformat
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _execute(name, monkeypatch):
    """Run notebooks/<name> in a fresh kernel that imports this checkout's fibrejax; return
    the text of its outputs."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    nb = nbformat.read(os.path.join(ROOT, "notebooks", name), as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": os.path.join(ROOT, "notebooks")}}).execute()
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []))


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(tmp_path / "nb"))
    monkeypatch.setenv("FIBREJAX_PRECISION", "float32")
    outputs = _execute("quickstart.ipynb", monkeypatch)
    assert (tmp_path / "nb" / "results.h5").exists()
    assert "U_mf =" in outputs


def test_calibrate_notebook_executes(tmp_path, monkeypatch, calibration_bed):
    # tiny settings: three fit steps on the session's bed (conftest.py), float64 (the config's)
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(tmp_path / "nb"))
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_BED", os.path.join(calibration_bed, "bed.h5"))
    outputs = _execute("calibrate.ipynb", monkeypatch)
    for f in ("calibration.h5", "calibration.png", "fitted.toml"):
        assert (tmp_path / "nb" / f).exists()
    assert "condition number" in outputs and "least determined" in outputs
