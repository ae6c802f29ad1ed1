"""The main job end to end on a small bed of spheres (the paper's fig. 6 set-up, scaled down).

One sweep (about a minute on 2 cores) is shared by the physics checks; a second, tiny sweep
checks that a stopped and resumed run equals an uninterrupted one.
"""
import contextlib
import os
import signal
import xml.etree.ElementTree as ET

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from scipy.optimize import brentq

from fibrejax import config
from fibrejax.cli import main
from fibrejax.cfd.grid import Grid
from fibrejax.coupling.drag import DRAG_LAWS, uniform_bed_pressure_gradient
from fibrejax.coupling.mapping import (coupling_weights, interpolate_cells_to_spheres,
                                       porosity_cells)
from fibrejax.errors import SimulationError
from fibrejax.jobs import fluidization, run_job
from fibrejax.io.checkpoint import read_checkpoint_meta
from fibrejax.io.results import read_results
from fibrejax.progress import NullMeter
from fibrejax.runner import CoupledProgram
from fibrejax.runner import ensemble

SPHERES = [
    "scene.seed=4", "fibres.n_fibres=300", "fibres.spheres_per_fibre=1", "fibres.d_eq=4.0e-3",
    "material.E_c=4.4e5", "domain.size=[0.024, 0.12, 0.024]", "dem.chunk_steps=500",
    "deposition.time=0.4", "grid.cell_size=2.0",
    "protocol.velocities=[0.15, 0.3, 0.45, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6]",
    "protocol.hold_time=0.4", "protocol.average_time=0.25",
    "fidelity.precision=\"float64\"", "output.snapshot_interval=0.5", "output.series_interval=0.01",
]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "quickstart.toml")


@pytest.fixture(scope="module")
def sphere_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("spheres")
    cfg = config.load(QUICK, SPHERES)
    summary = run_job(cfg, str(out))
    return cfg, summary, str(out)


def _rows(res):
    s = res["summary"]
    return np.asarray(s["U"]), np.asarray(s["pressure_drop"])


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_plateau_equals_bed_weight(sphere_sweep):
    # Well fluidized points (U >= 1.6 U_mf) carry the buoyant bed weight per area W. Tolerance
    # 8 %: a 300-sphere bed in a 24 mm box bubbles one bubble at a time and, between bubbles,
    # part of it rests on the distributor (just above U_mf the mean drop is 10-13 % under W for
    # that reason), and a 0.25 s window holds only a few bubble periods.
    cfg, summary, out = sphere_sweep
    res = read_results(os.path.join(out, "results.h5"))
    U, dp = _rows(res)
    W = res["attrs"]["bed_weight_per_area"]
    U_mf = res["attrs"]["U_mf"]
    fluid = U >= 1.6 * U_mf
    print("U", U, "dp", dp, "W", W, "U_mf", U_mf)
    assert fluid.sum() >= 2
    assert abs(dp[fluid].mean() / W - 1) < 0.08


def _local_drag_dp(res, U):
    """The drag law's steady pressure drop (Pa) of the deposited bed, sphere by sphere.

    Each sphere of the first fluidization snapshot (the packed bed) is taken in locally
    uniform flow at its own porosity eps_s (the model's mapping of that snapshot,
    coupling.mapping): the total gas force on it is V_s G(U, eps_s) / (1 - eps_s), with G
    the drag law's uniform-bed gradient (coupling.drag.uniform_bed_pressure_gradient), and
    at steady state the bed's pressure drop carries their sum over the cross-section. No
    gas solver is involved. (A single uniform bed at the mean porosity and height instead
    gives 0.89-0.92 of the simulated drop: the loose inlet and surface layers.)
    """
    snap = next(s for s in res["particles"] if s["attrs"]["phase"] == "fluidization")
    box = tuple(float(b) for b in res["attrs"]["box"])
    grid = Grid(shape=tuple(int(c) for c in res["attrs"]["grid_cells"]), lengths=box)
    x = jnp.asarray(snap["position"])
    r = float(snap["radius"][0])
    w = coupling_weights(x, grid, "cic")
    eps_s = np.asarray(interpolate_cells_to_spheres(porosity_cells(x, r, grid, "cic", weights=w), w))
    law = DRAG_LAWS.get("di_felice")
    V_s = 4.0 / 3.0 * np.pi * r ** 3
    G = lambda u: np.asarray(uniform_bed_pressure_gradient(law, law.default_params(), u, eps_s,
                                                           2 * r, 1.204, 1.81e-5))
    return np.array([np.sum(V_s * G(u) / (1 - eps_s)) / (box[0] * box[2])
                     for u in np.atleast_1d(U)])


def test_packed_branch_follows_the_drag_law_through_the_beds_porosity(sphere_sweep):
    # Packed points (U <= 0.9 U_mf) against the drag law sphere by sphere at the porosity
    # of each sphere in the deposited bed (_local_drag_dp; independent of the gas solver).
    # Left over: the flow is not locally uniform (it finds the looser paths; measured
    # +2 % to -1 %) and the bed loosens by < 1 % in height over the packed points:
    # tolerance 5 %, so a drag law 20 % off fails.
    cfg, summary, out = sphere_sweep
    res = read_results(os.path.join(out, "results.h5"))
    U, dp = _rows(res)
    packed = U <= 0.9 * res["attrs"]["U_mf"]
    assert packed.sum() >= 3
    ratio = dp[packed] / _local_drag_dp(res, U[packed])
    print("packed dp / local drag law:", ratio)
    assert np.all(np.abs(ratio - 1) < 0.05)
    # and the Ergun line stored in the file is Ergun's equation written out by hand
    eps0, H0 = res["attrs"]["porosity_initial"], res["deposition"]["attrs"]["bed_height"]
    ergun = np.asarray(res["summary"]["ergun_pressure_drop"])
    hand = (150 * 1.81e-5 * U * (1 - eps0) ** 2 / (eps0 ** 3 * 0.004 ** 2)
            + 1.75 * 1.204 * U ** 2 * (1 - eps0) / (eps0 ** 3 * 0.004)) * H0
    np.testing.assert_allclose(ergun, hand, rtol=1e-9)


def test_umf_is_where_the_drag_law_carries_the_bed(sphere_sweep):
    # U_mf from the sweep (an Ergun-shaped fit of the packed points meeting the plateau)
    # against the velocity at which the drag law through the bed's own porosity
    # (_local_drag_dp) reaches the same plateau. Tolerance 6 %: the fit's shape against the
    # law's and the 5 % of the packed-branch check; a drag law 20 % off would move U_mf by
    # ~20 % (viscous regime, U_mf ~ 1/C_s).
    cfg, summary, out = sphere_sweep
    res = read_results(os.path.join(out, "results.h5"))
    U, dp = _rows(res)
    U_mf, W = res["attrs"]["U_mf"], res["attrs"]["bed_weight_per_area"]
    P = res["attrs"]["dP_plateau"]
    expected = brentq(lambda u: float(_local_drag_dp(res, u)[0]) - P, 0.05, 5.0)
    print(f"U_mf {U_mf:.4f} m/s, local drag law {expected:.4f} m/s")
    assert abs(U_mf / expected - 1) < 0.06
    # below U_mf the drop is clearly under the weight; the first point at or above U_mf is on it
    assert np.all(dp[U < 0.8 * U_mf] < 0.9 * W)
    first = np.argmax(U >= U_mf)
    assert abs(dp[first] / W - 1) < 0.12


def test_results_file_holds_the_documented_datasets(sphere_sweep):
    cfg, summary, out = sphere_sweep
    path = os.path.join(out, "results.h5")
    with h5py.File(path) as f:
        for name in ("U", "pressure_drop", "pressure_drop_std", "dP_star", "bed_height",
                     "H_over_Hmf", "U_over_Umf", "vertical_fraction", "mixing_rate", "S_mean",
                     "porosity", "ergun_pressure_drop"):
            assert f"summary/{name}" in f, name
            assert "units" in f[f"summary/{name}"].attrs
        for name in ("time", "U", "pressure_drop", "bed_height", "kinetic_energy",
                     "potential_energy", "fibre_height"):
            assert f"timeseries/{name}" in f, name
        for a in ("config", "box", "gravity", "U_mf", "dP_plateau", "bed_weight_per_area"):
            assert a in f.attrs, a
        snap = f["particles"][sorted(f["particles"])[-1]]
        for name in ("position", "velocity", "angular_velocity", "radius", "mass", "fibre_id"):
            assert name in snap and "units" in snap[name].attrs
        gas = f["gas"][sorted(f["gas"])[-1]]
        for name in ("porosity", "pressure", "velocity"):
            assert name in gas
    # the XDMF sidecar parses and every dataset it names exists with its dimensions
    tree = ET.parse(os.path.join(out, "results.xdmf"))
    items = [e for e in tree.iter() if e.tag.endswith("DataItem") and e.get("Format") == "HDF"]
    assert items
    with h5py.File(path) as f:
        for e in items:
            ref = e.text.strip().split(":", 1)[1]
            assert ref in f, ref
    pngs = [p for p in os.listdir(out) if p.endswith(".png")]
    assert len(pngs) >= 3


TINY = ["fibres.n_fibres=40", "domain.size=[0.03, 0.06, 0.015]", "deposition.time=0.04",
        "protocol.velocities=[0.6, 1.2]", "protocol.hold_time=0.03", "protocol.average_time=0.02",
        "output.series_interval=0.005", "output.snapshot_interval=0.01",
        "fidelity.precision=\"float64\""]


@pytest.mark.slow   # 20-45 s: in CI's slow pass
def test_resumed_run_equals_uninterrupted(tmp_path, monkeypatch):
    cfg = config.load(QUICK, TINY)
    a = tmp_path / "a"
    run_job(cfg, str(a))
    # second run: Ctrl-C (a real SIGINT) during the second velocity, then --resume
    b = tmp_path / "b"

    class StopMidway(NullMeter):
        """A meter whose fluidization bar sends a real signal at its at-th update."""
        def __init__(self, signum, at):
            self.signum, self.at, self.n = signum, at, 0

        @contextlib.contextmanager
        def phase(self, label, total, unit=""):
            meter = self

            class Bar:
                def update(self, done, **fields):
                    if label == "fluidization":
                        meter.n += 1
                        if meter.n == meter.at:
                            os.kill(os.getpid(), meter.signum)
            yield Bar()

    with pytest.raises(KeyboardInterrupt):                 # in the first hold (6 chunks)
        run_job(cfg, str(b), meter=StopMidway(signal.SIGINT, 4))
    assert (b / "checkpoint.h5").exists()
    # stopped before any velocity ended, results.h5 still holds the packed bed: the
    # deposited porosity the checkpoint's sweep starts from, and no velocity yet
    from fibrejax.studies.summary import summarize
    bed = read_checkpoint_meta(str(b / "checkpoint.h5"))["bed"][0]
    part = summarize(str(b / "results.h5"), {"id": "b"}, 2)
    assert part["status"] == "partial" and part["per_U"].get("U", []) == []
    assert part["scalars"]["deposition_porosity"] == bed["porosity"]
    # a run stopped so by an older fibrejax had no results.h5: resumed, it writes one at once
    (b / "results.h5").unlink()
    with pytest.raises(KeyboardInterrupt):                 # the first chunk after the resume
        run_job(cfg, str(b), resume=True, meter=StopMidway(signal.SIGINT, 1))
    assert read_results(str(b / "results.h5"))["deposition"]["attrs"]["porosity"] == \
        bed["porosity"]
    # without --resume (or --overwrite) the folder is refused, the checkpoint untouched
    before = (b / "checkpoint.h5").read_bytes()
    with pytest.raises(config.ConfigError, match="--resume"):
        run_job(cfg, str(b))
    assert (b / "checkpoint.h5").read_bytes() == before
    # a changed config is refused naming the key
    with pytest.raises(config.ConfigError, match="protocol.hold_time"):
        run_job(config.replace(cfg, "protocol.hold_time", 0.04), str(b), resume=True)
    # SIGTERM (a scheduler's stop) is handled like Ctrl-C: checkpoint, then stop
    with pytest.raises(KeyboardInterrupt) as stop:          # in the second hold
        run_job(cfg, str(b), resume=True, meter=StopMidway(signal.SIGTERM, 4))
    assert stop.value.signum == signal.SIGTERM
    assert read_checkpoint_meta(str(b / "checkpoint.h5"))["sweep"]["k"] == 1
    run_job(cfg, str(b), resume=True)
    ra, rb = read_results(str(a / "results.h5")), read_results(str(b / "results.h5"))
    for k, v in ra["summary"].items():
        if k not in ("attrs", "wall_time"):     # wall_time: the seconds a hold took, a cost
            np.testing.assert_array_equal(np.asarray(rb["summary"][k]), np.asarray(v), err_msg=k)
    for k in ("time", "pressure_drop", "bed_height", "fibre_height"):
        np.testing.assert_array_equal(rb["timeseries"][k], ra["timeseries"][k], err_msg=k)


def test_nan_stops_the_run_and_keeps_the_checkpoint(tmp_path, monkeypatch, capsys):
    # A state that turns non-finite (forced here at the start of the second hold) stops the
    # run with a message naming what and where, exit status 3 from the command line, and the
    # checkpoint of the first hold stays loadable.
    real = ensemble.advance
    calls = {"n": 0}

    def poisoned(program, state, *a, **k):
        if isinstance(program, CoupledProgram):
            calls["n"] += 1
            if calls["n"] == 2:
                x = state.dem.spheres.x.at[0, 0, 1].set(np.nan)
                state = state.replace(
                    dem=state.dem.replace(spheres=state.dem.spheres.replace(x=x)))
        return real(program, state, *a, **k)

    monkeypatch.setattr(ensemble, "advance", poisoned)   # the one run's loop (runner.Single)
    out = tmp_path / "nan"
    args = ["run", QUICK, "--out", str(out)] + sum((["--set", t] for t in TINY), [])
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 3
    assert "non-finite" in err and "sphere 0" in err
    meta = read_checkpoint_meta(str(out / "checkpoint.h5"))
    assert meta["stage"] == "sweep" and meta["sweep"]["k"] == 1
    # the partial results (one velocity done) are readable by `fibrejax analyze`
    assert main(["analyze", str(out)]) == 0
    assert "partial run: 1 of 2 velocities" in capsys.readouterr().out


def test_runaway_energy_is_refused(tmp_path):
    # A kinetic energy above 100 x (N m_s g Ly) cannot come from a bed driven by gas at these
    # speeds (the whole bed falling the full box height has 1 x): the run stops and says so.
    cfg = config.load(QUICK, TINY)
    setup = fluidization.FluidizationSetup(cfg)
    state = setup.start_state(setup.scene.state, 0.6)
    program = setup.program(0.6)
    program.check(state, 0)                           # a fresh bed passes
    m, N = setup.m_s, setup.scene.model.n_spheres
    v = np.sqrt(2 * 2.0 * setup.runaway / (m * N))    # twice the limit as kinetic energy
    fast = state.dem.spheres.replace(v=np.full(state.dem.spheres.v.shape, v / np.sqrt(3)))
    with pytest.raises(SimulationError, match="runaway kinetic energy"):
        program.check(state.replace(dem=state.dem.replace(spheres=fast)), 0)
