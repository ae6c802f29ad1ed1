"""The notebooks run end to end on tiny settings, so they cannot rot.

Each takes 40-50 s (a fresh kernel compiles everything), so they are `slow`: CI runs them
in its slow pass (.ci/run)."""
import os

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.slow


def _execute(name: str, out, monkeypatch, timeout: int, precision: str | None = "float32"):
    """Run notebooks/<name> on the tiny setting, writing to ``out``; returns its text outputs.

    The kernel imports the fibrejax of this checkout (PYTHONPATH), not an installed copy.
    ``precision`` None leaves the notebook's config to choose it.
    """
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_OUT", str(out))
    if precision:
        monkeypatch.setenv("FIBREJAX_PRECISION", precision)
    else:
        monkeypatch.delenv("FIBREJAX_PRECISION", raising=False)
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


def test_calibrate_notebook_executes(tmp_path, monkeypatch, calibration_bed):
    # tiny settings: three fit steps on the session's bed (conftest.py), float64 (the config's)
    monkeypatch.setenv("FIBREJAX_NOTEBOOK_BED", os.path.join(calibration_bed, "bed.h5"))
    outputs = _execute("calibrate.ipynb", tmp_path / "nb", monkeypatch, 600, precision=None)
    for f in ("calibration.h5", "calibration.png", "fitted.toml"):
        assert (tmp_path / "nb" / f).exists()
    assert "condition number" in outputs and "least determined" in outputs
