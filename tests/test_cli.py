"""Command line: bad input gets one line naming the key, exit status 2, and no output left."""
import json
import os

import h5py
import pytest

from fibrejax import config
from fibrejax.cli import main
from fibrejax.config.tomlfile import toml_string
from fibrejax.scene import budget

from _beds import TINY_DRY as TINY  # noqa: E402



def _write(tmp_path, text):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("override,key", [
    ("material.E_c=-1", "material.E_c"),
    ("material.E_b=0", "material.E_b"),
    ("fibres.d_eq=-0.001", "fibres.d_eq"),
    ("fibres.n_fibres=100000", "fibres.n_fibres"),
    ("domain.size=[0.005, 0.03, 0.03]", "domain.size"),
    ("dem.dt=1.0", "dem.dt"),
    ("dem.dt_fraction=0.7", "dem.dt_fraction"),
    ("material.colour=3", "material.colour"),
    ("fibres.n_fibres=2.5", "fibres.n_fibres"),
    ("gas.enabled=true", "grid.cells"),   # with gas on, the default 2-diameter cells ...
    ("dem.tangential=\"coulomb\"", "dem.tangential"),
    ("drag.law=\"stokes\"", "drag.law"),
    ("drag.constants.c9=1.0", "drag.constants.c9"),
    ("material.nu=0.3", "material.nu"),
])
def test_bad_input_exit_2_one_line_no_output(tmp_path, capsys, override, key):
    cfg = _write(tmp_path, TINY)
    out = tmp_path / "out"
    extra = ["--set", "grid.cells=[40, 3, 3]"] if key == "grid.cells" else []
    rc = main(["run", cfg, "--out", str(out), "--set", override] + extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and key in err[0]
    assert not out.exists()


def test_unknown_section_and_missing_file(tmp_path, capsys):
    assert main(["run", _write(tmp_path, TINY + "\n[gass]\nx = 1\n")]) == 2
    assert "gass" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_dry_deposition_writes_results(tmp_path, capsys):
    out = tmp_path / "dep"
    assert main(["run", _write(tmp_path, TINY), "--out", str(out)]) == 0
    assert (out / "deposition.png").stat().st_size > 0      # the run draws its plot itself
    text = capsys.readouterr().out
    assert "bed height (eq 4.1)" in text and "porosity" in text
    with h5py.File(out / "results.h5") as f:
        assert "config" in f.attrs
        assert f.attrs["job"] == "deposition"          # analyze and plot dispatch on it
        # each fidelity knob's value and where it came from (TINY writes the precision only)
        sources = json.loads(f.attrs["fidelity_sources"])
        assert sources["fidelity.precision"] == {"value": "float64", "source": "file"}
        assert sources["dem.dt_fraction"] == {"value": 0.4, "source": "default"}
        assert sources["fidelity.preset"] == {"value": "", "source": "default"}
        assert f["particles/00000/position"].shape == (24, 3)
        assert f["particles/00000/position"].attrs["units"] == "m"
        assert f["deposition"].attrs["bed_height"] > 0 and "time" in f["deposition"]
    assert not [p for p in os.listdir(out) if p.startswith(".tmp-")]
    # the one reader reads a deposition's file: analyze prints it, plot draws it
    assert main(["analyze", str(out)]) == 0
    assert "deposition: bed height" in capsys.readouterr().out
    assert main(["plot", str(out / "results.h5")]) == 0
    assert (out / "deposition.png").exists()


def test_a_folder_holding_a_run_is_never_overwritten(tmp_path, capsys):
    cfg, out = _write(tmp_path, TINY), tmp_path / "dep"
    assert main(["run", cfg, "--out", str(out)]) == 0
    capsys.readouterr()
    before = {p: (out / p).read_bytes() for p in ("checkpoint.h5", "results.h5")}
    assert main(["run", cfg, "--out", str(out)]) == 2
    _one_error_line(capsys, "--resume", "--overwrite")
    assert {p: (out / p).read_bytes() for p in before} == before
    assert main(["run", cfg, "--out", str(out), "--resume", "--overwrite"]) == 2
    _one_error_line(capsys, "not both")
    assert main(["run", cfg, "--out", str(tmp_path / "empty"), "--resume"]) == 2
    _one_error_line(capsys, "no checkpoint")
    assert not (tmp_path / "empty").exists()
    assert main(["run", cfg, "--out", str(out), "--overwrite"]) == 0


def test_files_that_are_not_results_name_themselves(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF but not really" * 20)
    assert main(["analyze", str(junk)]) == 2
    _one_error_line(capsys, "junk.h5")
    assert main(["analyze", str(tmp_path / "nothing")]) == 2
    _one_error_line(capsys, "nothing")


def _one_error_line(capsys, *needles):
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fibrejax: "), captured.err
    assert "Traceback" not in captured.err + captured.out
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


def test_gas_dt_above_the_stability_limit_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["run", _write(tmp_path, TINY), "--out", str(out), "--set", "gas.enabled=true",
               "--set", "gas.dt=1.0"])
    assert rc == 2
    _one_error_line(capsys, "config error: gas.dt:", "stability limit")
    assert not out.exists()


def test_scalar_where_a_section_is_expected_exit_2(tmp_path, capsys):
    path = _write(tmp_path, "fibres = 3\n")
    assert main(["run", path, "--set", "fibres.n_fibres=5"]) == 2
    _one_error_line(capsys, "config error: fibres:")
    assert main(["run", path]) == 2
    _one_error_line(capsys, "config error: fibres:")


def test_undecodable_file_exit_2_names_the_file(tmp_path, capsys):
    p = tmp_path / "binary.toml"
    p.write_bytes(bytes(range(256)) * 4)
    assert main(["run", str(p)]) == 2
    _one_error_line(capsys, "config error: config:", str(p))


@pytest.mark.parametrize("name", ["../escape", "sub/dir", "", "..", "two\nlines"])
def test_scene_name_must_be_a_plain_folder_name(tmp_path, monkeypatch, capsys, name):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    rc = main(["run", _write(tmp_path, TINY), "--set", f"scene.name={toml_string(name)}"])
    assert rc == 2
    _one_error_line(capsys, "config error: scene.name:")
    assert not (tmp_path / "escape").exists() and not (work / "runs").exists()


def test_stored_config_reads_back_for_any_scene_name(tmp_path, capsys):
    name = 'it\'s "quoted" \\ back\\slash\nnew line, ünïcødé'
    out = tmp_path / "dep"
    text = TINY.replace('name = "tiny"', f"name = {toml_string(name)}")
    assert main(["run", _write(tmp_path, text), "--out", str(out)]) == 0
    with h5py.File(out / "results.h5") as f:
        stored = f.attrs["config"]
    stored = stored.decode() if isinstance(stored, bytes) else stored
    cfg = config.loads(stored)
    assert cfg.scene.name == name
    assert cfg == config.load(_write(tmp_path, text))


def test_one_metre_box_is_refused_at_once(tmp_path, capsys, monkeypatch):
    # the quickstart in a 1 m box: 8e6 gas cells and a 4e7-cell neighbour hash, refused by the
    # memory estimate before anything is allocated (it used to build for minutes); the limit
    # of a 16 GiB laptop (this project's 23 GiB machine refuses it by its own MemAvailable)
    monkeypatch.setenv(budget.ENV, "16")
    quick = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                         "configs", "quickstart.toml")
    out = tmp_path / "big"
    import fibrejax.scene.build as build

    def built(*args, **kwargs):                 # refused before any scene is checked or built
        raise AssertionError("the scene was checked or built before the memory refusal")

    monkeypatch.setattr(build, "check_scene", built)
    monkeypatch.setattr(build, "build_scene", built)
    rc = main(["run", quick, "--out", str(out), "--set", "domain.size=[1.0, 1.0, 1.0]"])
    assert rc == 2
    _one_error_line(capsys, "config error: domain.size", "GiB", "available")
    assert not out.exists()


def test_memory_error_is_one_line(tmp_path, capsys, monkeypatch):
    import fibrejax.jobs

    def oom(*args, **kwargs):
        raise MemoryError("Unable to allocate 7.7 GiB for an array")

    monkeypatch.setattr(fibrejax.jobs, "run_job", oom)
    assert main(["run", _write(tmp_path, TINY), "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys, "out of memory", "7.7 GiB")
