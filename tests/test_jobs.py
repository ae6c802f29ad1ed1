"""The jobs layer: a dry run resumes where it stopped, a blown-out bed is reported, registries
reach the config.

References: the uninterrupted run (a resumed one must equal it bit for bit), the box (a bed
at the outlet is flagged, never reported as fluidized), and the registries themselves.
"""
import os
import signal

import numpy as np
import pytest
from _signals import SignalAt

from fibrejax import config
from fibrejax.jobs import JOBS, job_for, run_job
from fibrejax.io.checkpoint import read_checkpoint_meta
from fibrejax.io.results import read_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")
DRY = ["gas.enabled=false", "fibres.n_fibres=30", "domain.size=[0.03, 0.05, 0.015]",
       "deposition.time=0.03", "dem.chunk_steps=100", "output.snapshots=3",
       'fidelity.precision="float64"']




def test_a_stopped_dry_run_resumes_where_it_stopped(tmp_path):
    cfg = config.load(QUICK, DRY)
    assert job_for(cfg) is JOBS.get("deposition")
    run_job(cfg, str(tmp_path / "a"), quiet=True)
    b = str(tmp_path / "b")
    with pytest.raises(KeyboardInterrupt):
        run_job(cfg, b, quiet=True, meter=SignalAt("deposition", signal.SIGTERM, 3))
    meta = read_checkpoint_meta(os.path.join(b, "checkpoint.h5"))
    assert meta["deposition"][0]["stage"] == -1 and meta["deposition"][0]["steps"] == 300
    run_job(cfg, b, quiet=True, resume=True)
    ra, rb = (read_results(os.path.join(d, "results.h5")) for d in (str(tmp_path / "a"), b))
    for k in ("time", "kinetic_energy", "bed_height"):
        np.testing.assert_array_equal(rb["deposition"][k], ra["deposition"][k], err_msg=k)
    np.testing.assert_array_equal(rb["particles"][-1]["position"], ra["particles"][-1]["position"])
    assert len(rb["particles"]) == len(ra["particles"])
    assert rb["deposition"]["attrs"]["steps"] == ra["deposition"]["attrs"]["steps"]


@pytest.mark.slow   # 20-45 s: in CI's slow pass
def test_a_bed_blown_to_the_outlet_is_reported(tmp_path, capsys):
    # Ten times the quickstart's top velocity: the bed is thrown against the top wall within
    # a hold. The summary must say so (outlet_fraction > 0, a warning naming the velocity),
    # not report a fluidized bed.
    cfg = config.load(QUICK, ["fibres.n_fibres=30", "domain.size=[0.03, 0.05, 0.015]",
                              "deposition.time=0.05", "protocol.velocities=[0.6, 21.0]",
                              "protocol.hold_time=0.04", "protocol.average_time=0.02",
                              "output.series_interval=0.005", "output.snapshot_interval=0.02",
                              'fidelity.precision="float64"'])
    summary = run_job(cfg, str(tmp_path / "blow"), quiet=True)
    res = read_results(str(tmp_path / "blow" / "results.h5"), snapshots=False)
    frac = np.asarray(res["summary"]["outlet_fraction"])
    print("outlet fraction per U:", frac, summary["warnings"])
    assert frac[0] == 0.0 and frac[1] > 0.5
    assert len(summary["warnings"]) == 1 and "U = 21 m/s" in summary["warnings"][0]
    assert "reaches the outlet" in res["attrs"]["warnings"]
    assert np.asarray(res["timeseries"]["at_outlet"]).max() == 1.0


def test_registries_are_the_configs_choices():
    from fibrejax.scene.names import check_names
    from fibrejax.coupling.drag import DRAG_LAWS
    from fibrejax.coupling.kernels import KERNELS
    from fibrejax.dem.tangential import TANGENTIAL_MODELS
    from fibrejax.scene.shapes import FIBRE_SHAPES
    for key, reg in (("drag.law", DRAG_LAWS), ("gas.kernel", KERNELS),
                     ("dem.tangential", TANGENTIAL_MODELS), ("fibres.shape", FIBRE_SHAPES)):
        for name in reg.names():
            assert getattr(config.replace(config.Config(), key, name),
                           key.split(".")[0]).__getattribute__(key.split(".")[1]) == name
        # the config checks the form; the name is checked where the scene is built
        unknown = config.replace(config.Config(), key, "no-such-thing")
        with pytest.raises(config.ConfigError, match=", ".join(reg.names())):
            check_names(unknown)
    assert config.replace(config.Config(), "scene.job", "fluidization").scene.job == "fluidization"
    assert set(JOBS.names()) >= {"deposition", "fluidization"}


def test_a_sweep_resumed_from_a_record_without_theta_fractions_goes_on_without_them():
    # a checkpoint of a run made before fig 8b's fractions were recorded: its samples get
    # NaN fractions (so that old and new samples stack) and its /timeseries keeps the names
    # it had (add_timeseries refuses new names midway)
    from fibrejax.analysis.sampling import Sample
    from fibrejax.io.results import ResultsRecorder
    from fibrejax.jobs.fluidization import (FluidizationJob, _samples_from_meta,
                                            _samples_meta)
    s = Sample(time=0.1, U=0.5, pressure_drop=1.0, bed_height=0.01, kinetic_energy=0.0,
               potential_energy=0.0, vertical_fraction=0.3, S_mean=0.0,
               fibre_height=np.zeros(4), fgf_over_gf=np.ones(4), theta=np.zeros(4),
               theta_fraction=np.full(6, 1 / 6))
    old = {k: v for k, v in _samples_meta([s, s]).items() if k != "theta_fraction"}
    back = _samples_from_meta(old)
    assert np.isnan(back[0].theta_fraction).all() and back[0].theta_fraction.shape == (6,)
    assert _samples_meta(back + [s])["theta_fraction"].shape == (3, 6)
    job = FluidizationJob.__new__(FluidizationJob)
    fresh, before = ResultsRecorder(), ResultsRecorder()
    before.add_timeseries({"time": np.ones(1), "fibre_height": np.ones((1, 4))})
    job.recorders = [fresh, before]
    assert job._records_theta_fraction(0) and not job._records_theta_fraction(1)
