"""The version: one number, pyproject.toml's, printed by ``fibrejax --version`` and stored
in every results file (root attribute ``fibrejax_version``, docs/output.md); the ``gpu``
extra installs JAX's CUDA build at the JAX version constraints.txt pins."""
import os
import re
import tomllib

import h5py
import pytest

import fibrejax
from fibrejax.cli import main
from fibrejax.io.results import ResultsRecorder, write_ensemble

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _pyproject():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        return tomllib.load(f)["project"]


def test_package_version_is_pyprojects():
    # the installed metadata: after changing pyproject.toml's version, reinstall (setup.sh)
    assert fibrejax.__version__ == _pyproject()["version"]


def test_cli_prints_the_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"fibrejax {_pyproject()['version']}"


def test_every_results_file_records_the_version(tmp_path):
    want = _pyproject()["version"]
    rec = ResultsRecorder()
    rec.set_attrs(dict(n_fibres=3))
    rec.write(str(tmp_path / "results.h5"), xdmf=False)
    write_ensemble(str(tmp_path / "ensemble.h5"), [rec, rec], dict(n_members=2),
                   dict(data={}), xdmf=False)
    for name in ("results.h5", "ensemble.h5"):
        with h5py.File(tmp_path / name) as f:
            assert f.attrs["fibrejax_version"] == want, name


def test_gpu_extra_pins_the_constrained_jax():
    with open(os.path.join(ROOT, "constraints.txt"), encoding="utf-8") as f:
        pinned = re.search(r"^jax==(\S+)$", f.read(), flags=re.M).group(1)
    assert _pyproject()["optional-dependencies"]["gpu"] == [f"jax[cuda12]=={pinned}"]
