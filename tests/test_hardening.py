"""Issue 21's hostile inputs: each refused in one line naming its key and what is allowed
(exit 2, nothing written), or run and said so; nothing silently changed."""
import os
import subprocess
import sys

import numpy as np
import pytest

from _beds import TINY_DRY

from fibrejax import config, set_precision
from fibrejax.cli import main
from fibrejax.errors import ConfigError
from fibrejax.scene.build import check_scene, params_from_config, time_step

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
SMALL = ["fibres.n_fibres=20", "protocol.velocities=[0.5]"]


@pytest.fixture(autouse=True)
def _keep_float64():
    yield
    set_precision("float64")


def _refused(key, overrides, *needles):
    """check_scene of the quickstart with ``overrides`` raises one line naming ``key``."""
    with pytest.raises(ConfigError) as e:
        check_scene(config.load(QUICK, SMALL + list(overrides)))
    msg = str(e.value)
    assert e.value.key == key and "\n" not in msg, msg
    for n in needles:
        assert n in msg, msg
    return msg


def _cli_refuses(tmp_path, capsys, overrides, *needles):
    out = tmp_path / "out"
    args = ["run", QUICK, "--out", str(out)]
    for o in SMALL + list(overrides):
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fibrejax: config error: "), err
    for n in needles:
        assert n in err[0], err[0]
    assert not out.exists()
    return err[0]


# ------------------------------------------------------------------ #6 preset of the wrong type
@pytest.mark.parametrize("text", ['preset = ["paper"]', "preset = { a = 1 }", "preset = 3"])
def test_a_preset_that_is_not_a_name_is_one_line(tmp_path, capsys, text):
    p = tmp_path / "c.toml"
    p.write_text(f"[fidelity]\n{text}\n")
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fidelity.preset: must be a string" in err[0], err


# ------------------------------------------------------------------ #8 fluidization without gas
def test_fluidization_job_without_gas_is_refused(tmp_path, capsys):
    _cli_refuses(tmp_path, capsys, ['scene.job="fluidization"', "gas.enabled=false"],
                 "scene.job:", "gas.enabled")
    # the dry deposition and the automatic choice stay allowed
    check_scene(config.load(QUICK, SMALL + ['scene.job="deposition"', "gas.enabled=false"]))
    check_scene(config.load(QUICK, SMALL + ["gas.enabled=false"]))


# ------------------------------------------------------------------ #9 no gravity
@pytest.mark.parametrize("gas", ["true", "false"])
def test_zero_gravity_is_refused_by_the_schema_with_or_without_gas(gas):
    with pytest.raises(ConfigError, match=r"domain.gravity: must be > 0 m/s\^2"):
        config.load(QUICK, [f"gas.enabled={gas}", "domain.gravity=0"])
    config.load(QUICK, [f"gas.enabled={gas}", "domain.gravity=1e-3"])


def test_the_docs_say_gravity_must_be_positive():
    text = open(os.path.join(ROOT, "docs", "configs.md"), encoding="utf-8").read()
    row = next(line for line in text.splitlines() if line.startswith("| `domain.gravity`"))
    assert "(0, inf)" in row and "[0, inf)" not in row, row


# ------------------------------------------------------------------ #10 holds and records
def _record(overrides=()):
    from fibrejax.scene.gas import (gas_dt_and_substeps, gas_params_from_config,
                                         grid_from_config, record_time)
    from fibrejax.scene.sizes import sphere_diameter
    cfg = config.load(QUICK, SMALL + list(overrides))
    grid = grid_from_config(cfg, sphere_diameter(cfg))
    dt_gas, _ = gas_dt_and_substeps(cfg, grid, gas_params_from_config(cfg),
                                    time_step(cfg, params_from_config(cfg)))
    return record_time(cfg, dt_gas)


def test_a_hold_shorter_than_two_records_is_refused():
    msg = _refused("output.series_interval", ["protocol.hold_time=0.001",
                                               "protocol.average_time=0.001"],
                   "at least two records", "hold_time >=")
    assert "0.001" in msg
    _refused("output.series_interval", ["protocol.hold_time=0.1", "protocol.average_time=0.05",
                                        "output.series_interval=0.2"], "series_interval <= 0.05")


def test_a_hold_that_whole_records_stretch_is_warned_of():
    rec = _record(["output.series_interval=0.03"])
    hold = 3.5 * rec                               # runs 4 records: 14 % longer
    warnings = check_scene(config.load(QUICK, SMALL + ["output.series_interval=0.03",
                                                       f"protocol.hold_time={hold}",
                                                       f"protocol.average_time={rec}"]))
    assert len(warnings) == 1 and "protocol.hold_time" in warnings[0], warnings
    assert "runs as 4 records" in warnings[0] and "14 % longer" in warnings[0]
    assert check_scene(config.load(QUICK, SMALL + ["output.series_interval=0.03",  # 4 records
                                                   f"protocol.hold_time={4 * rec}",
                                                   f"protocol.average_time={rec}"])) == []


def test_an_averaging_window_shorter_than_a_record_is_refused():
    rec = _record()
    _refused("protocol.average_time", [f"protocol.average_time={0.5 * rec}"], "no record")


# ------------------------------------------------------------------ #11 gas step below the DEM's
def test_a_gas_step_below_one_dem_step_is_refused():
    cfg = config.load(QUICK, SMALL)
    dt_dem = time_step(cfg, params_from_config(cfg))
    _refused("gas.dt", [f"gas.dt={0.5 * dt_dem}"], "below one DEM step")
    check_scene(config.replace(cfg, "gas.dt", 2.0 * dt_dem))


# ------------------------------------------------------------------ #11 precision variable
def test_the_precision_variable_a_config_run_does_not_use_is_named(tmp_path, capsys,
                                                                    monkeypatch):
    monkeypatch.setenv("FIBREJAX_PRECISION", "float64")
    out = tmp_path / "out"
    # refused after the precision is chosen (a gas step below the DEM's): nothing runs
    assert main(["run", QUICK, "--out", str(out), "--set", "gas.dt=1e-9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("fibrejax: warning: FIBREJAX_PRECISION=float64"), err
    assert "fidelity.precision = 'float32'" in err[0] and "gas.dt" in err[1]
    monkeypatch.setenv("FIBREJAX_PRECISION", "float16")
    assert main(["run", QUICK, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["fibrejax: config error: FIBREJAX_PRECISION: must be one of float32, "
                   "float64 (or unset), got 'float16'"]
    assert not out.exists()


def test_a_bad_precision_variable_is_no_traceback_at_import():
    env = dict(os.environ, FIBREJAX_PRECISION="float16")
    r = subprocess.run([sys.executable, "-c", "import fibrejax; print(fibrejax.get_precision())"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "float32", r.stderr
    assert "Traceback" not in r.stderr and "FIBREJAX_PRECISION" in r.stderr


# ------------------------------------------------------------------ #11 no plateau
def test_a_sweep_without_a_plateau_is_not_printed_as_agreeing_with_the_weight(tmp_path):
    import h5py
    from test_plots import write_results

    from fibrejax.jobs import summarize_results
    path = tmp_path / "results.h5"
    write_results(path, U_mf_found=False, name="no_plateau")
    with h5py.File(path, "a") as f:        # as the fluidization job writes a sweep with none
        W = float(f.attrs["bed_weight_per_area"])
        f.attrs["dP_plateau"] = W
        f.attrs["plateau_deviation"] = np.nan
    text = summarize_results(str(path))
    assert "plateau dP: none found" in text and "plateau dP =" not in text
    assert "plateau / (W/A) - 1" not in text


# ------------------------------------------------------------------ #5 beyond float32's range
@pytest.mark.parametrize("override,key", [
    ("material.E_c=1e39", "material.E_c"), ("material.E_b=1e300", "material.E_b"),
    ("fibres.d_eq=1e300", "fibres.d_eq"), ("material.rho=1e300", "material.rho"),
    ("domain.size=[1e300, 0.1, 0.024]", "domain.size"),
    ("output.series_interval=1e300", "output.series_interval"),
    ("fibres.d_eq=1e-300", "fibres.d_eq"), ("drag.constants.c0=1e300", "drag.constants.c0"),
])
def test_numbers_beyond_float32_are_refused_in_one_line(tmp_path, capsys, override, key):
    line = _cli_refuses(tmp_path, capsys, [override], f"{key}:", "float32's range")
    assert "Traceback" not in line


# ------------------------------------------------------------------ #3 runs that cannot finish
def test_a_chunk_longer_than_a_million_steps_is_refused():
    with pytest.raises(ConfigError, match=r"dem.chunk_steps: must be in \[1, 1e\+06\]"):
        config.load(QUICK, ["dem.chunk_steps=100000000"])
    with pytest.raises(ConfigError, match=r"deposition.quench_steps: must be in \[1, 1e\+06\]"):
        config.load(QUICK, ["deposition.quench_steps=100000000"])


def test_a_step_too_small_to_finish_is_refused_naming_the_step_count():
    msg = _refused("dem.impact_speed", ["dem.impact_speed=1e30"], "steps", "1e+09",
                   "dem.impact_speed = 1e+30")
    steps = float(msg.split(": ")[2].split(" steps")[0])
    assert steps > 1e9
    msg = _refused("deposition.time", ["material.E_c=1e20"], "material.E_c", "1e+09")
    # the sweep too: 1e9 steps of the quickstart's step are 2.8e4 s of holds
    _refused("protocol.hold_time", ["protocol.hold_time=1e5", "protocol.average_time=0.2"],
             "the sweep (1 holds)")
    check_scene(config.load(QUICK, SMALL + ["dem.impact_speed=1.0"]))     # a real cap: runs


@pytest.mark.slow      # one tiny deposition (~20-40 s with its compilation)
def test_a_chunk_longer_than_the_fall_does_not_stretch_it(tmp_path):
    import h5py
    out = tmp_path / "dep"
    cfg = config.load(QUICK, SMALL + ["gas.enabled=false", "deposition.time=0.004",
                                      "dem.chunk_steps=100000", "output.snapshots=1",
                                      'fidelity.precision="float64"'])
    dt = time_step(cfg, params_from_config(cfg))
    from fibrejax.jobs import run_job
    run_job(cfg, str(out), quiet=True)
    with h5py.File(out / "results.h5") as f:
        steps = int(f["deposition"].attrs["steps"])
    assert 0.004 <= steps * dt < 0.004 + dt * (1 + 1e-9)     # 146 steps, not 100000


# ------------------------------------------------------------------ #13 a gas denser than the fibres
def test_a_gas_denser_than_the_fibres_is_refused_before_it_runs():
    _refused("gas.rho_g", ["gas.rho_g=600", "material.rho=500"], "material.rho = 500", "float")
    check_scene(config.load(QUICK, SMALL + ["gas.rho_g=600", "gas.enabled=false"]))   # dry: no gas


# ------------------------------------------------------------------ #12 refusals that name the key
def test_cells_too_large_for_the_box_name_grid_cell_size():
    msg = _refused("grid.cell_size", ["grid.cell_size=100"], "allowed: <=")
    most = float(msg.rsplit("<= ", 1)[1])
    check_scene(config.load(QUICK, SMALL + [f"grid.cell_size={0.99 * most}"]))


def test_a_box_too_low_for_a_fibre_names_domain_size():
    _refused("domain.size", ["domain.size=[0.04, 0.012, 0.024]"], "box height 0.012 m")


@pytest.mark.parametrize("value", ["nan", "-1", "0", "inf", "lots"])
def test_a_memory_limit_that_is_no_size_is_refused(monkeypatch, value):
    from fibrejax.scene import budget
    monkeypatch.setenv(budget.ENV, value)
    with pytest.raises(ConfigError, match=r"FIBREJAX_MEMORY_GB: must be a number of GiB > 0"):
        check_scene(config.load(QUICK, SMALL))


# ------------------------------------------------------------------ #15 files that hold no results
def test_analyze_of_a_file_without_results_is_refused(tmp_path, capsys):
    import h5py

    from fibrejax.config import to_toml
    from fibrejax.io.checkpoint import save_checkpoint
    empty = tmp_path / "empty.h5"
    h5py.File(empty, "w").close()
    renamed = tmp_path / "results.h5"            # a checkpoint renamed results.h5
    save_checkpoint(str(renamed), {"x": np.zeros(3)}, {"config": to_toml(config.load(QUICK)),
                                                      "job": "deposition"})
    for path in (empty, renamed):
        assert main(["analyze", str(path)]) == 2
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert len(err) == 1 and "neither a /summary nor a /deposition" in err[0], err
        assert "scene" not in captured.out


def test_plot_of_a_stopped_sweep_says_why(tmp_path, capsys):
    import h5py
    from test_plots import write_results
    path = tmp_path / "results.h5"
    write_results(path, name="stopped")
    with h5py.File(path, "a") as f:             # what a sweep stopped before its end holds
        del f["summary/dP_star"]
    assert main(["analyze", str(path)]) == 0
    assert "partial run" in capsys.readouterr().out
    assert main(["plot", str(path), "--out", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "partial sweep" in err[0] and "--resume" in err[0], err


# ------------------------------------------------------------------ #15 a results file is checksummed
def test_a_corrupted_results_file_is_refused(tmp_path, capsys):
    import h5py
    from test_plots import write_results

    from fibrejax.io.results import ResultsRecorder, read_results
    rec = ResultsRecorder()
    rec.set_attrs({"config": "", "box": np.array([0.03, 0.03, 0.03])})
    rec.set_summary({"U": np.array([0.1, 0.2]), "pressure_drop": np.array([10.0, 20.0])})
    path = str(tmp_path / "results.h5")
    rec.write(path, xdmf=False)
    read_results(path)                                      # intact: read
    with h5py.File(path, "a") as f:                         # a flipped number, as a bad disk
        f["summary/pressure_drop"][1] = 21.0
    with pytest.raises(ValueError, match="is corrupted"):
        read_results(path)
    assert main(["analyze", path]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupted" in err[0] and path in err[0], err
    old = tmp_path / "old.h5"                               # a file without a checksum: read
    write_results(old, name="unsealed")
    read_results(str(old))


# ------------------------------------------------------------------ #4 a full disk
def test_a_failed_write_keeps_the_previous_file_in_one_line(tmp_path, monkeypatch):
    import errno

    import fibrejax.io.atomic as atomic
    from fibrejax.io.checkpoint import load_checkpoint, save_checkpoint
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, {"x": np.arange(4.0)}, {"step": 1})
    before = open(path, "rb").read()

    class FullDisk:
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic, "open", FullDisk, raising=False)
    with pytest.raises(atomic.WriteError) as e:
        save_checkpoint(path, {"x": np.arange(4.0) + 1}, {"step": 2})
    msg = str(e.value)
    assert "\n" not in msg and path in msg and "No space left" in msg and "kept" in msg
    assert open(path, "rb").read() == before
    assert os.listdir(tmp_path) == ["checkpoint.h5"]          # no temporary file left
    monkeypatch.undo()
    np.testing.assert_array_equal(load_checkpoint(path, {"x": np.zeros(4)})["x"], np.arange(4.0))


@pytest.mark.slow      # a tiny deposition into a 64 KiB tmpfs (root and mount needed)
def test_a_run_onto_a_full_filesystem_stops_in_one_line(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        scene = tmp_path / "tiny.toml"
        scene.write_text(TINY_DRY)
        r = subprocess.run([sys.executable, "-m", "fibrejax", "run", str(scene), "--out",
                            str(mnt / "run")], capture_output=True, text=True, timeout=600,
                           cwd=ROOT)
        assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
        err = [ln for ln in r.stderr.splitlines() if ln.startswith("fibrejax: error")]
        assert len(err) == 1 and "No space left on device" in err[0] and "kept" in err[0]
        assert "Traceback" not in r.stderr and "HDF5" not in r.stderr
        assert not [n for n in os.listdir(mnt / "run") if n.startswith(".tmp-")]
    finally:
        subprocess.run(["umount", str(mnt)])


# ------------------------------------------------------------------ #7, #12 calibration data files
def _hdf5_data(path, U, dp=np.array([10.0, 20.0, 30.0])):
    import h5py
    with h5py.File(path, "w") as f:
        if isinstance(U, str):
            f.create_group("U")
        else:
            f["U"] = U
        f["pressure_drop"] = dp


@pytest.mark.parametrize("name,U,dp,needle", [
    ("group", "group", np.array([10.0, 20.0, 30.0]), "is a group"),
    ("scalar", np.float64(0.3), np.array([10.0, 20.0, 30.0]), "must be 1-D"),
    ("matrix", np.ones((3, 2)), np.array([10.0, 20.0, 30.0]), "must be 1-D"),
    ("strings", np.array([b"a", b"b", b"c"]), np.array([10.0, 20.0, 30.0]), "must hold numbers"),
    ("mismatched", np.array([0.1, 0.2, 0.3]), np.array([10.0, 20.0]), "2 values for 3 U"),
])
def test_bad_hdf5_calibration_data_is_one_line(tmp_path, name, U, dp, needle):
    from fibrejax.jobs.calibration import load_target_data
    path = tmp_path / f"{name}.h5"
    _hdf5_data(path, U, dp)
    cal = config.from_dict({"calibration": {"data": str(path)}}).calibration
    with pytest.raises(ConfigError) as e:
        load_target_data(cal)
    assert e.value.key == "calibration.data" and needle in str(e.value), str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("name,data,needle", [
    ("latin1", "U,pressure_drop\n0.1,10\n0.2,20 \xb0C\n".encode("latin-1"), "not UTF-8"),
    ("header", b"U,pressure_drop\n", "no data rows"),
])
def test_bad_csv_calibration_data_is_one_line(tmp_path, name, data, needle):
    from fibrejax.jobs.calibration import load_target_data
    path = tmp_path / f"{name}.csv"
    path.write_bytes(data)
    cal = config.from_dict({"calibration": {"data": str(path)}}).calibration
    with pytest.raises(ConfigError) as e:
        load_target_data(cal)
    assert e.value.key == "calibration.data" and needle in str(e.value), str(e.value)


# ------------------------------------------------------------------ #7 a checkpoint as the bed
@pytest.mark.parametrize("job", ["deposition", "fluidization"])
def test_a_jobs_checkpoint_is_a_calibration_bed(tmp_path, job):
    # the layout the jobs write: one entry per member, float32 positions as x + x_lo
    import collections

    from fibrejax.config import to_toml
    from fibrejax.jobs.calibration import bed_from_file
    from fibrejax.io.checkpoint import save_checkpoint
    from fibrejax.scene.sizes import sphere_diameter
    Spheres = collections.namedtuple("Spheres", "x x_lo")
    State = collections.namedtuple("State", "spheres")
    cfg = config.load(QUICK, SMALL)
    rng = np.random.default_rng(0)
    x = rng.random((20, 4, 3)).astype(np.float32) * 0.02
    lo = (rng.random((20, 4, 3)).astype(np.float32) - 0.5) * 1e-9
    bed = [State(Spheres(x, lo))]
    if job == "deposition":
        tree, meta = {"state": bed}, {"deposition": [{"stage": 10 ** 6}]}
    else:
        tree, meta = {"deposited": bed, "state": bed}, {"stage": "sweep"}
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, tree, dict(meta, config=to_toml(cfg), job=job))
    got = bed_from_file(cfg, path)
    np.testing.assert_array_equal(got.x, (x.astype(float) + lo.astype(float)).reshape(-1, 3))
    assert got.radius == pytest.approx(sphere_diameter(cfg) / 2, rel=1e-12)
    if job == "fluidization":                     # an ensemble's two beds: refused, named
        save_checkpoint(path, {"deposited": bed * 2}, dict(meta, config=to_toml(cfg), job=job))
        with pytest.raises(ConfigError, match="calibration.bed: .*ensemble"):
            bed_from_file(cfg, path)


def test_an_ensemble_member_without_a_plateau_shows_none(tmp_path):
    from fibrejax import plots
    W = 123.0
    members = [{"attrs": {"plateau_deviation": 0.02, "dP_plateau": 1.02 * W}},
               {"attrs": {"plateau_deviation": np.nan, "dP_plateau": W}}]   # no plateau
    res = {"attrs": {}, "members": members,
           "ensemble": {"values": np.array([1.0, 2.0]), "failed": np.array([0, 0]),
                        "U_mf": np.array([0.5, np.nan]), "dP_plateau": np.array([1.02 * W, W]),
                        "H_mf": np.array([0.01, np.nan]), "attrs": {"vary": "material.rho"}}}
    got = plots.member_plateaus(res)
    assert got[0] == pytest.approx(1.02 * W) and np.isnan(got[1])
    rows = [ln for ln in plots.format_ensemble_table(res).splitlines()
            if ln.strip().startswith(("0 ", "1 "))]
    assert "125.5" in rows[0] and "123.0" not in rows[1] and "nan" in rows[1], rows


def test_a_record_of_more_than_a_million_dem_steps_is_refused():
    cfg = config.load(QUICK, SMALL)
    dt = time_step(cfg, params_from_config(cfg))
    # 2e6 steps of the quickstart's step per record (a hold of 2 records, 20 such holds' worth
    # stays below the 1e9-step cap of a sweep)
    series = 2e6 * dt
    _refused("output.series_interval", [f"output.series_interval={series}",
                                        f"protocol.hold_time={2 * series}",
                                        f"protocol.average_time={series}"],
             "one compiled chunk", "at most 1e+06 steps")
