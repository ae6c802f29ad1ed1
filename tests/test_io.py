"""Output layer: results.h5 recorder, atomic writes, XDMF sidecar, checkpoints, docs snippets.

References are independent of the writer: the arrays fed in (round trips), analytic
signals with known window means (docs snippets), the XDMF rules as the XDMF spec states
them (re-implemented here, and checked against VTK's reader when it is installed), and
the bits of the saved state (checkpoints).
"""
import os
import re
import signal
import subprocess
import sys
import types
import xml.etree.ElementTree as ET

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax import analysis
from fibrejax.cfd.grid import Grid
from fibrejax.cfd.projection import GasState
from fibrejax.dem import system as dem
from fibrejax.dem.integrate import Spheres
from fibrejax.io import results as results_mod
from fibrejax.io.checkpoint import (checkpoint_leaves, load_checkpoint, read_checkpoint_meta,
                                    save_checkpoint)
from fibrejax.io.units import ATTR_UNITS, DATASET_UNITS
from fibrejax.io.results import ResultsRecorder, cell_centre_velocity, read_results
from fibrejax.io.xdmf import write_xdmf
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.scene.fibres import insert_fibres

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs", "output.md")

R = 1.0e-3                         # sphere radius (m)
F, NPF = 4, 3                      # fibres, spheres per fibre of the synthetic run
RHO_F, RHO_G, MU_G = 500.0, 1.2, 1.8e-5
BOX = (0.02, 0.1, 0.02)
G = (0.0, -9.81, 0.0)
U_SWEEP = np.array([0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
# synthetic sweep: packed branch dp = W (1.5 U + U^2) meets the plateau dp = W (the bed
# weight per area) at U = 0.5 m/s
DP_A, DP_B = 1.5, 1.0
U_MF = 0.5
H_U = np.where(U_SWEEP <= U_MF, 0.03, 0.03 + 0.03 * (U_SWEEP - U_MF))   # bed height per U (m)
H0 = 0.03                                                               # deposited bed (m)
T_DP, T_PE = 0.1, 0.125            # periods of the synthetic fluctuations (s)
GRID = Grid(shape=(4, 5, 3), lengths=BOX)   # dx, dy, dz all different


# --------------------------------------------------------------------------- helpers
def _params():
    return DEMParams.create(radius=R, rho=RHO_F, gravity=G)


def _fake_state(x, v=None, w=None):
    """Only .spheres is read by the snapshot writer."""
    v = np.zeros_like(x) if v is None else v
    w = np.zeros_like(x) if w is None else w
    return types.SimpleNamespace(spheres=Spheres(x=x, v=v, w=w))


def _straight_fibres(axes, centres):
    """[F, NPF, 3] straight touching chains along unit vectors ``axes`` around ``centres``."""
    offs = (np.arange(NPF) - (NPF - 1) / 2) * 2 * R
    return centres[:, None, :] + offs[None, :, None] * axes[:, None, :]


def _gas_state(rng):
    nx, ny, nz = GRID.shape
    shapes = GRID.face_shapes
    u, v, w = (rng.normal(size=s) for s in shapes)
    return GasState(u=jnp.asarray(u), v=jnp.asarray(v), w=jnp.asarray(w),
                    p=jnp.asarray(rng.normal(size=(nx, ny, nz))))


def _walk_datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, dict(obj.attrs))
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def _full_recorder(rng, float32_snapshot=False):
    """A recorder with every part of the layout filled from known arrays; returns (rec, inputs)."""
    rec = ResultsRecorder()
    inp = {}
    inp["attrs"] = dict(config="[scene]\nname = 'io'\n", box=np.array(BOX), gravity=np.array(G),
                        U_mf=float("nan"), U_mf_method="none", dP_plateau=98.0, H_mf=0.03,
                        bed_weight_per_area=97.0, porosity_initial=0.6, sphere_diameter=2 * R,
                        n_fibres=F, spheres_per_fibre=NPF, rho_g=RHO_G, mu_g=MU_G, rho_f=RHO_F)
    rec.set_attrs(inp["attrs"])
    rows = [{k: rng.normal() for k in DATASET_UNITS["summary"]} for _ in range(3)]
    for row in rows:
        rec.add_summary_row(row)
    inp["summary"] = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    chunks = []
    for n in (5, 7):
        c = {k: rng.normal(size=n) for k in DATASET_UNITS["timeseries"] if k != "fibre_height"}
        c["fibre_height"] = rng.normal(size=(n, F))
        rec.add_timeseries(c)
        chunks.append(c)
    inp["timeseries"] = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    params = _params()
    inp["particles"] = []
    for i, phase in enumerate(("deposition", "fluidization")):
        x, v, w = (rng.normal(size=(F, NPF, 3)) for _ in range(3))
        if float32_snapshot:
            x, v, w = (a.astype(np.float32) for a in (x, v, w))
        gf = None if i == 0 else rng.normal(size=(F, NPF, 3))
        rec.add_particle_snapshot(0.1 * i, 0.3 * i, phase, _fake_state(jnp.asarray(x), jnp.asarray(v),
                                                                        jnp.asarray(w)), params, gf)
        inp["particles"].append(dict(x=x, v=v, w=w, gas_force=gf, time=0.1 * i, U=0.3 * i,
                                     phase=phase))
    eps = rng.uniform(0.4, 1.0, size=GRID.shape)
    gas = _gas_state(rng)
    rec.add_gas_snapshot(0.2, 0.3, jnp.asarray(eps), gas, GRID)
    inp["gas"] = dict(eps=eps, gas=gas)
    inp["orientation"] = dict(theta_pdf=rng.uniform(size=(3, 18)), theta_edges=np.linspace(0, 90, 19))
    inp["forces"] = dict(Fgf_over_Gf=rng.uniform(size=(3, F)))
    inp["deposition"] = {k: rng.normal(size=9) for k in DATASET_UNITS["deposition"]}
    rec.set_group("orientation", inp["orientation"])
    rec.set_group("forces", inp["forces"])
    rec.set_group("deposition", inp["deposition"],
                  attrs=dict(porosity=0.6, bed_height=H0, settled=1))
    return rec, inp


def _check_against_inputs(r, inp):
    """Every value read back equals what was fed in (bit for bit, dtypes kept)."""
    for k, v in inp["attrs"].items():
        got = r["attrs"][k]
        if isinstance(v, str):
            assert got == v
        else:
            np.testing.assert_array_equal(got, v)
    assert r["attrs"]["box_units"] == "m" and r["attrs"]["fibrejax_version"]
    for grp in ("summary", "timeseries", "orientation", "forces", "deposition"):
        assert set(r[grp]) - {"attrs"} == set(inp[grp]), grp
        for k, v in inp[grp].items():
            assert r[grp][k].dtype == np.asarray(v).dtype
            np.testing.assert_array_equal(r[grp][k], v)
    assert r["deposition"]["attrs"]["bed_height"] == H0
    assert r["deposition"]["attrs"]["bed_height_units"] == "m"
    assert len(r["particles"]) == len(inp["particles"])
    for snap, want in zip(r["particles"], inp["particles"]):
        N = F * NPF
        for key, arr in (("position", want["x"]), ("velocity", want["v"]),
                         ("angular_velocity", want["w"])):
            assert snap[key].dtype == arr.dtype
            np.testing.assert_array_equal(snap[key], arr.reshape(N, 3))
        gf = np.zeros((N, 3)) if want["gas_force"] is None else want["gas_force"].reshape(N, 3)
        np.testing.assert_array_equal(snap["gas_force"], gf)
        # sphere s = fibre_id * n + element: the [fibre, element] layout is recovered
        np.testing.assert_array_equal(want["x"][snap["fibre_id"], snap["element"]], snap["position"])
        np.testing.assert_allclose(snap["radius"], R, rtol=1e-15)
        assert (snap["attrs"]["time"], snap["attrs"]["U"], snap["attrs"]["phase"]) == (
            want["time"], want["U"], want["phase"])
    # the file holds the gas arrays x fastest: [nz, ny, nx], vectors' components (x, y, z)
    g = r["gas"][0]
    assert g["attrs"]["axes"] == "z y x"
    np.testing.assert_array_equal(g["porosity"], inp["gas"]["eps"].transpose(2, 1, 0))
    np.testing.assert_array_equal(g["pressure"], np.asarray(inp["gas"]["gas"].p).transpose(2, 1, 0))
    gas = inp["gas"]["gas"]
    vel = np.asarray(cell_centre_velocity(gas.u, gas.v, gas.w))            # [nx, ny, nz, 3]
    np.testing.assert_array_equal(g["velocity"], vel.transpose(2, 1, 0, 3))


# --------------------------------------------------------------------------- recorder
@pytest.mark.parametrize("compression", [None, "gzip"])
def test_recorder_round_trip_and_units(tmp_path, compression):
    # Reference: the arrays fed in. HDF5 stores them exactly (gzip is lossless), so
    # equality is bit for bit; float32 snapshots must stay float32.
    rec, inp = _full_recorder(np.random.default_rng(0), float32_snapshot=True)
    path = str(tmp_path / "results.h5")
    rec.write(path, compression=compression)
    r = read_results(path)
    _check_against_inputs(r, inp)
    assert r["particles"][0]["position"].dtype == np.float32
    # every dataset carries the units of the one table
    dsets = _walk_datasets(path)
    assert len(dsets) > 40
    for name, attrs in dsets.items():
        parts = name.split("/")
        assert attrs["units"] == DATASET_UNITS[parts[0]][parts[-1]], name
    with h5py.File(path, "r") as f:
        assert f["particles/00000"].attrs["time_units"] == "s"
        assert list(f["gas/00000"].attrs["spacing"]) == list(GRID.spacing)
        if compression:
            assert f["particles/00001/position"].compression is None     # 36 values: contiguous
            assert f["timeseries/time"].compression is None
    # the sidecar references the float32 snapshot with Precision 4 (checked in _resolve)
    root = ET.parse(str(tmp_path / "results.xdmf")).getroot()
    for item in root.iter("DataItem"):
        if item.get("Format") == "HDF":
            _resolve(item, str(tmp_path))
    if compression:
        # a long series is compressed, losslessly
        big = ResultsRecorder()
        series = np.random.default_rng(9).normal(size=5000)
        big.add_timeseries({"time": series})
        big.write(str(tmp_path / "big.h5"), compression=compression, xdmf=False)
        with h5py.File(str(tmp_path / "big.h5"), "r") as f:
            assert f["timeseries/time"].compression == "gzip"
            np.testing.assert_array_equal(f["timeseries/time"][()], series)


def test_recorder_state_dict_through_checkpoint(tmp_path):
    # Reference: the file the original recorder writes. A recorder rebuilt from its state
    # dict after a checkpoint round trip must write the same content, and keep appending.
    rec, inp = _full_recorder(np.random.default_rng(1))
    p1, p2 = str(tmp_path / "a" / "results.h5"), str(tmp_path / "b" / "results.h5")
    rec.write(p1, xdmf=False)
    ck = str(tmp_path / "checkpoint.h5")
    save_checkpoint(ck, {"t": jnp.zeros(2)}, {"recorder": rec.to_state_dict(), "u_index": 2,
                                             "time_in_hold": 0.25, "config": "x = 1"})
    meta = read_checkpoint_meta(ck)
    assert (meta["u_index"], meta["time_in_hold"], meta["config"]) == (2, 0.25, "x = 1")
    rec2 = ResultsRecorder.from_state_dict(meta["recorder"])
    rec2.write(p2, xdmf=False)
    _check_against_inputs(read_results(p2), inp)
    assert _walk_datasets(p1) == _walk_datasets(p2)
    extra = {k: np.ones(1) for k in inp["timeseries"] if k != "fibre_height"}
    extra["fibre_height"] = np.ones((1, F))
    rec2.add_timeseries(extra)
    assert rec2.timeseries["time"].shape == (13,)


def test_a_recorder_state_without_records_keeps_all_but_the_series_and_snapshots(tmp_path):
    # Reference: the full recorder. Without records (what a hold checkpoint keeps) the state
    # through a checkpoint round trip has the same attrs, summary and groups, every series
    # name with its record shape and no records, no snapshots; appending goes on
    rec, inp = _full_recorder(np.random.default_rng(2))
    ck = str(tmp_path / "checkpoint.h5")
    save_checkpoint(ck, {"t": jnp.zeros(2)}, {"recorder": rec.to_state_dict(records=False)})
    lean = ResultsRecorder.from_state_dict(read_checkpoint_meta(ck)["recorder"])
    assert lean.particles == [] and lean.gas == [] and rec.particles and rec.gas
    assert lean.series_names == rec.series_names
    for k, a in rec.timeseries.items():
        assert lean.timeseries[k].shape == (0,) + a.shape[1:]
    for k, a in rec.summary.items():
        np.testing.assert_array_equal(lean.summary[k], a)
    assert set(lean.groups) == set(rec.groups) and lean.attrs.keys() == rec.attrs.keys()
    extra = {k: np.ones(1) for k in inp["timeseries"] if k != "fibre_height"}
    extra["fibre_height"] = np.ones((1, F))
    lean.add_timeseries(extra)
    assert lean.timeseries["time"].shape == (1,) and lean.timeseries["fibre_height"].shape == (1, F)
    lean.write(str(tmp_path / "lean.h5"), xdmf=False)
    assert read_results(str(tmp_path / "lean.h5"))["timeseries"]["time"].shape == (1,)


def test_gas_snapshot_centre_velocity_is_exact_for_trig_and_linear_fields():
    # Reference: the mean of a sinusoid at two faces a cell apart is, exactly,
    # cos(pi dx / L) times its value at the centre (sum-to-product identity); the mean of a
    # linear field is its centre value. Periodic wrap in x and z is exercised by the sinusoid.
    nx, ny, nz = GRID.shape
    Lx, Ly, Lz = GRID.lengths
    xf, yf, zf = (np.asarray(a) for a in GRID.faces_1d())
    xc, yc, zc = (np.asarray(a) for a in GRID.centres_1d())
    u = np.broadcast_to(np.sin(2 * np.pi * xf / Lx)[:, None, None], (nx, ny, nz))
    v = np.broadcast_to((0.3 + 2.0 * yf)[None, :, None], (nx, ny + 1, nz))
    w = np.broadcast_to(np.cos(2 * np.pi * zf / Lz)[None, None, :], (nx, ny, nz))
    c = cell_centre_velocity(u, v, w)
    # 1e-14: a handful of float64 operations on O(1) values
    np.testing.assert_allclose(c[:, 0, 0, 0], np.cos(np.pi / nx) * np.sin(2 * np.pi * xc / Lx),
                               atol=1e-14)
    np.testing.assert_allclose(c[0, :, 0, 1], 0.3 + 2.0 * yc, atol=1e-14)
    np.testing.assert_allclose(c[0, 0, :, 2], np.cos(np.pi / nz) * np.cos(2 * np.pi * zc / Lz),
                               atol=1e-14)
    rec = ResultsRecorder()
    gas = GasState(u=u, v=v, w=w, p=np.zeros(GRID.shape))
    rec.add_gas_snapshot(0.1, 0.2, np.full(GRID.shape, 0.5), gas, GRID)
    snap = rec.gas[0]
    np.testing.assert_array_equal(snap["velocity"], c)
    np.testing.assert_allclose(snap["attrs"]["origin"], [xc[0], yc[0], zc[0]], rtol=1e-15)
    with pytest.raises(ValueError, match="eps_c must have the grid shape"):
        rec.add_gas_snapshot(0.1, 0.2, np.zeros((4, 5, 4)), gas, GRID)
    with pytest.raises(ValueError, match="face velocities"):
        rec.add_gas_snapshot(0.1, 0.2, np.zeros(GRID.shape), gas.replace(v=u), GRID)


def test_recorder_input_checks():
    rec = ResultsRecorder()
    x = jnp.zeros((F, NPF, 3))
    with pytest.raises(ValueError, match="phase must be one of"):
        rec.add_particle_snapshot(0.0, 0.0, "sedimentation", _fake_state(x), _params())
    with pytest.raises(ValueError, match="gas_force must have shape"):
        rec.add_particle_snapshot(0.0, 0.0, "deposition", _fake_state(x), _params(), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="no units known for dataset 'timeseries/foo'"):
        rec.add_timeseries({"time": np.zeros(3), "foo": np.zeros(3)})
    rec.add_timeseries({"time": np.zeros(3), "foo": np.zeros(3)}, units={"foo": "kg"})
    with pytest.raises(ValueError, match="time series have names"):
        rec.add_timeseries({"time": np.zeros(2)})
    with pytest.raises(ValueError, match="same number of records"):
        rec.add_timeseries({"time": np.zeros(2), "foo": np.zeros(3)})
    with pytest.raises(ValueError, match="1-D of equal length"):
        rec.set_summary({"U": np.zeros(3), "bed_height": np.zeros(2)})
    with pytest.raises(ValueError, match="has its own method"):
        rec.set_group("summary", {})
    with pytest.raises(ValueError, match="compression must be one of"):
        rec.write("unused.h5", compression="lzf")


# --------------------------------------------------------------------------- atomicity
def test_crash_inside_write_keeps_previous_file(tmp_path, monkeypatch):
    # A write that fails half-way (here: the 6th dataset raises) must leave the previous
    # file byte-identical and readable, and no temporary file behind.
    rng = np.random.default_rng(2)
    rec, inp = _full_recorder(rng)
    path = str(tmp_path / "results.h5")
    rec.write(path, xdmf=False)
    before = open(path, "rb").read()
    rec2, _ = _full_recorder(rng)
    calls = {"n": 0}
    real = results_mod._dataset

    def failing(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 6:
            raise RuntimeError("simulated crash")
        return real(*a, **kw)

    monkeypatch.setattr(results_mod, "_dataset", failing)
    with pytest.raises(RuntimeError, match="simulated crash"):
        rec2.write(path, xdmf=False)
    assert open(path, "rb").read() == before
    _check_against_inputs(read_results(path), inp)
    assert os.listdir(tmp_path) == ["results.h5"]


_KILLED_WRITER = """
import sys, time
import h5py, numpy as np
from fibrejax.io.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    with h5py.File(tmp, "w") as f:
        f.create_dataset("half_written", data=np.zeros(100000))
        f.flush()
        print("writing", flush=True)
        time.sleep(120)
"""


def test_killed_writer_keeps_previous_file(tmp_path):
    # A writer process killed with SIGKILL in the middle of its write cannot clean up;
    # the target must still be the previous complete file (the rename never happened).
    rec, inp = _full_recorder(np.random.default_rng(3))
    path = str(tmp_path / "results.h5")
    rec.write(path, xdmf=False)
    before = open(path, "rb").read()
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, path], stdout=subprocess.PIPE,
                            cwd=ROOT, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert open(path, "rb").read() == before
    _check_against_inputs(read_results(path), inp)
    leftovers = [n for n in os.listdir(tmp_path) if n != "results.h5"]
    assert len(leftovers) == 1 and leftovers[0].startswith(".tmp-")   # documented stray file


# --------------------------------------------------------------------------- XDMF
def _resolve(item, base, root=None):
    """Array described by an XDMF DataItem, by the XDMF spec: Uniform (XML or HDF),
    HyperSlab (start / stride / count rows, then the source), the JOIN function
    (components side by side along the last axis) and a Reference (Reference="XML", the
    XPath /Xdmf/Domain/DataItem[@Name="..."] of an item under the Domain of ``root``)."""
    if item.get("Reference") == "XML":
        m = re.fullmatch(r'/Xdmf/Domain/DataItem\[@Name="([^"]+)"\]', item.text.strip())
        assert m, item.text
        (target,) = [d for d in root.find("Domain").findall("DataItem") if d.get("Name") == m[1]]
        return _resolve(target, base, root)
    dims = tuple(int(v) for v in item.get("Dimensions").split())
    kind = item.get("ItemType", "Uniform")
    if kind == "Uniform":
        if item.get("Format", "XML") == "XML":
            return np.array(item.text.split(), dtype=float).reshape(dims)
        fname, dpath = item.text.strip().split(":", 1)
        with h5py.File(os.path.join(base, fname), "r") as f:
            ds = f[dpath]
            assert ds.shape == dims, (dpath, ds.shape, dims)
            nt = {"f": "Float", "i": "Int", "u": "UInt"}[ds.dtype.kind]
            assert (item.get("NumberType"), int(item.get("Precision"))) == (nt, ds.dtype.itemsize)
            return ds[()]
    if kind == "HyperSlab":
        sel, src = list(item)
        data = _resolve(src, base)
        start, stride, count = _resolve(sel, base).astype(int).reshape(3, data.ndim)
        assert np.all(start + stride * (count - 1) < data.shape)
        out = data[tuple(slice(a, a + s * c, s) for a, s, c in zip(start, stride, count))]
        assert out.shape == dims
        return out
    if kind == "Function":
        assert item.get("Function") == "JOIN($0, $1, $2)"
        out = np.concatenate([_resolve(c, base) for c in item], axis=-1)
        assert out.shape == dims
        return out
    raise AssertionError(f"unexpected ItemType {kind}")


def _corect_points(grid_el):
    """Viewer coordinates of the nodes of a 3DCoRectMesh, by the XDMF rule: Dimensions,
    Origin and Spacing slowest axis first ("Z Y X"); the fastest array axis is X."""
    dims = tuple(int(v) for v in grid_el.find("Topology").get("Dimensions").split())
    origin, spacing = (_resolve(d, ".") for d in grid_el.find("Geometry"))
    idx = np.stack(np.meshgrid(*(np.arange(n) for n in dims), indexing="ij"), axis=-1)
    zyx = origin + idx * spacing            # coordinates in the order of the array axes
    return zyx[..., ::-1]                   # (X, Y, Z) of the viewer


def _xdmf_case(tmp_path):
    """Particles of the last snapshot sit exactly at chosen cell centres."""
    rng = np.random.default_rng(4)
    cells = np.array([[0, 0, 0], [3, 4, 2], [1, 2, 0], [2, 1, 1]] * NPF)[: F * NPF]
    centres = np.stack([np.asarray(c) for c in GRID.cell_mesh()], axis=-1)   # [nx, ny, nz, 3]
    x = centres[cells[:, 0], cells[:, 1], cells[:, 2]].reshape(F, NPF, 3)
    rec = ResultsRecorder()
    rec.add_particle_snapshot(0.0, 0.0, "deposition",
                              _fake_state(jnp.asarray(rng.normal(size=(F, NPF, 3)))), _params())
    v = rng.normal(size=(F, NPF, 3))
    rec.add_particle_snapshot(0.5, 0.4, "fluidization", _fake_state(jnp.asarray(x), jnp.asarray(v)),
                              _params(), rng.normal(size=(F, NPF, 3)))
    eps = rng.uniform(0.4, 1.0, size=GRID.shape)
    rec.add_gas_snapshot(0.5, 0.4, eps, _gas_state(rng), GRID)
    path = str(tmp_path / "results.h5")
    rec.write(path)
    return path, cells, eps


def test_xdmf_references_exist_with_stated_dimensions(tmp_path):
    # Every heavy-data reference must name an existing dataset with the stated Dimensions
    # and number type (checked inside _resolve), times must equal the snapshot times.
    path, _, _ = _xdmf_case(tmp_path)
    xdmf = str(tmp_path / "results.xdmf")
    root = ET.parse(xdmf).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    n_hdf = 0
    for item in root.iter("DataItem"):
        if item.get("Format") == "HDF":
            fname, _ = item.text.strip().split(":", 1)
            assert fname == "results.h5"                  # relative to the .xdmf
            _resolve(item, str(tmp_path))
            n_hdf += 1
    assert n_hdf > 10
    r = read_results(path)
    colls = {c.get("Name"): c for c in root.find("Domain").findall("Grid")}
    assert set(colls) == {"particles", "gas"}
    for name, snaps in (("particles", r["particles"]), ("gas", r["gas"])):
        assert colls[name].get("CollectionType") == "Temporal"
        grids = colls[name].findall("Grid")
        assert [float(g.find("Time").get("Value")) for g in grids] == [s["attrs"]["run_time"]
                                                                      for s in snaps]
    for g, snap in zip(colls["particles"].findall("Grid"), r["particles"]):
        topo = g.find("Topology")             # one polyline cell per fibre
        assert topo.get("TopologyType") == "Polyline"
        assert (int(topo.get("NumberOfElements")), int(topo.get("NodesPerElement"))) == (F, NPF)
        np.testing.assert_array_equal(_resolve(topo.find("DataItem"), str(tmp_path), root),
                                      np.arange(F * NPF).reshape(F, NPF))
        names = {a.get("Name"): a.get("AttributeType") for a in g.findall("Attribute")}
        assert {k: names[k] for k in ("velocity", "angular_velocity", "gas_force")} == dict.fromkeys(
            ("velocity", "angular_velocity", "gas_force"), "Vector")
        assert names["radius"] == names["fibre_id"] == "Scalar"
    g = colls["gas"].find("Grid")
    assert g.find("Topology").get("TopologyType") == "3DCoRectMesh"
    assert tuple(int(v) for v in g.find("Topology").get("Dimensions").split()) == GRID.shape[::-1]
    # a write with no snapshots leaves the collections out and still parses
    empty = str(tmp_path / "empty.h5")
    ResultsRecorder().write(empty)
    assert ET.parse(str(tmp_path / "empty.xdmf")).getroot().find("Domain").findall("Grid") == []


def test_viewer_time_is_monotone_across_clock_restarts(tmp_path):
    # The job restarts its clock (coupled state at t = 0 after the deposition; every U in
    # mode "independent"). Reference: segments laid end to end, run_time = time + offset
    # with offset = the run time where the previous segment stopped; a gas snapshot of
    # the same state shares the particle snapshot's run time.
    rec = ResultsRecorder()
    x = _fake_state(jnp.zeros((F, NPF, 3)))
    gas = GasState(*[np.zeros(sh) for sh in GRID.face_shapes], p=np.zeros(GRID.shape))
    events = [(0.08, "deposition"), (0.005, "fluidization"), (0.025, "fluidization"),
              (0.005, "fluidization")]            # the last one: a restart from the bed
    for t, phase in events:
        rec.add_particle_snapshot(t, 0.3, phase, x, _params())
        if phase == "fluidization":
            rec.add_gas_snapshot(t, 0.3, np.ones(GRID.shape), gas, GRID)
    path = str(tmp_path / "results.h5")
    rec.write(path)
    r = read_results(path)
    want = [0.08, 0.08 + 0.005, 0.08 + 0.025, 0.08 + 0.025 + 0.005]
    np.testing.assert_allclose([p["attrs"]["run_time"] for p in r["particles"]], want, rtol=1e-15)
    np.testing.assert_allclose([g["attrs"]["run_time"] for g in r["gas"]], want[1:], rtol=1e-15)
    assert [p["attrs"]["time"] for p in r["particles"]] == [t for t, _ in events]
    root = ET.parse(str(tmp_path / "results.xdmf")).getroot()
    for coll in root.find("Domain").findall("Grid"):
        times = [float(g.find("Time").get("Value")) for g in coll.findall("Grid")]
        assert np.all(np.diff(times) > 0), coll.get("Name")
    # the clock survives a checkpoint of the recorder
    rec2 = ResultsRecorder.from_state_dict(rec.to_state_dict())
    assert rec2.add_particle_snapshot(0.01, 0.3, "fluidization", x, _params()) == 4
    assert rec2.particles[-1]["attrs"]["run_time"] == pytest.approx(want[-1] + 0.005, rel=1e-15)


def test_xdmf_is_in_the_physical_frame(tmp_path):
    # Reference: the XDMF placement rule (slowest-first Dimensions/Origin/Spacing, fastest
    # axis = X). The viewer's (X, Y, Z) must be the physical (x, y, z): a particle's viewer
    # point is its position, and a particle placed at the centre of cell (i, j, k) lands on
    # the mesh node that carries that cell's values. dx, dy, dz differ, so any axis mix-up
    # shows. Tolerance 1e-15 m: the coordinates are the same float64 sums.
    path, cells, eps = _xdmf_case(tmp_path)
    root = ET.parse(str(tmp_path / "results.xdmf")).getroot()
    colls = {c.get("Name"): c for c in root.find("Domain").findall("Grid")}
    pg = colls["particles"].findall("Grid")[-1]
    r = read_results(path)
    snap = r["particles"][-1]
    (geometry,) = pg.find("Geometry")
    viewer_xyz = _resolve(geometry, str(tmp_path))
    np.testing.assert_array_equal(viewer_xyz, snap["position"])
    gg = colls["gas"].find("Grid")
    nodes = _corect_points(gg)                       # [nz, ny, nx, 3]: array order, x fastest
    i, j, k = cells.T
    np.testing.assert_allclose(viewer_xyz, nodes[k, j, i], rtol=0, atol=1e-15)
    gattrs = {a.get("Name"): a for a in gg.findall("Attribute")}
    por = _resolve(gattrs["porosity"][0], str(tmp_path))
    np.testing.assert_array_equal(por[k, j, i], eps[i, j, k])
    # vectors as stored: components (x, y, z), no permutation
    attrs = {a.get("Name"): a for a in pg.findall("Attribute")}
    np.testing.assert_array_equal(_resolve(attrs["velocity"][0], str(tmp_path)), snap["velocity"])
    np.testing.assert_array_equal(_resolve(gattrs["velocity"][0], str(tmp_path)),
                                  r["gas"][0]["velocity"])


def test_xdmf_with_vtk_reader(tmp_path):
    # The same file through VTK's XDMF reader (ParaView's XDMF Reader); VTK is a test
    # dependency. References: the positions given to the recorder (X is x) and the fibre
    # layout (sphere s = fibre * NPF + element): every fibre is one polyline cell from its
    # first sphere to its last, and a known gas cell carries its own porosity.
    import vtkmodules.vtkIOXdmf2 as vtk_xdmf
    from vtkmodules.util.numpy_support import vtk_to_numpy

    path, cells, eps = _xdmf_case(tmp_path)
    with h5py.File(path) as f:
        x = f["particles/00001/position"][()].reshape(F, NPF, 3)
    reader = vtk_xdmf.vtkXdmfReader()
    reader.SetFileName(str(tmp_path / "results.xdmf"))
    reader.UpdateInformation()
    reader.UpdateTimeStep(0.5)
    out = reader.GetOutputDataObject(0)
    blocks = {out.GetMetaData(b).Get(out.NAME()): out.GetBlock(b) for b in range(out.GetNumberOfBlocks())}
    img, pts = blocks["gas"], blocks["particles"]
    if hasattr(img, "GetNumberOfBlocks"):
        img = img.GetBlock(0)
    if hasattr(pts, "GetNumberOfBlocks"):
        pts = pts.GetBlock(0)
    p_xyz = vtk_to_numpy(pts.GetPoints().GetData())
    np.testing.assert_array_equal(p_xyz, x.reshape(-1, 3))          # the physical frame
    assert pts.GetNumberOfCells() == F
    for fibre in range(F):
        cell = pts.GetCell(fibre)
        assert cell.GetClassName() == "vtkPolyLine"
        ids = [cell.GetPointId(e) for e in range(cell.GetNumberOfPoints())]
        assert ids == list(range(fibre * NPF, (fibre + 1) * NPF))
        np.testing.assert_array_equal(pts.GetPoint(ids[0]), x[fibre, 0])    # its end points
        np.testing.assert_array_equal(pts.GetPoint(ids[-1]), x[fibre, -1])
    assert img.GetDimensions() == GRID.shape                         # (nx, ny, nz) as X, Y, Z
    np.testing.assert_allclose(img.GetSpacing(), np.array(BOX) / np.array(GRID.shape),
                               rtol=1e-15)
    por = vtk_to_numpy(img.GetPointData().GetArray("porosity"))
    for s, (i, j, k) in enumerate(cells):
        pid = img.FindPoint(p_xyz[s])
        np.testing.assert_allclose(img.GetPoint(pid), p_xyz[s], rtol=0, atol=1e-12)
        assert por[pid] == eps[i, j, k]


# --------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def dem_case():
    dom = Domain(lengths=(0.03, 0.04, 0.02), top_wall=False)
    model = DEMModel(n_fibres=6, n_per_fibre=3, domain=dom, walls=True)
    x = insert_fibres(6, 3, 2 * R, dom.lengths, 0.03, seed=1)
    params = _params()
    system = dem.make_system(model, params)
    return system, x, dem.init_state(system, jnp.asarray(x)), params


def _scramble(tree, seed):
    """Replace every array leaf by random bits of its dtype (NaN payloads, infinities,
    subnormals, negative zeros and arbitrary integers included)."""
    rng = np.random.default_rng(seed)

    def f(leaf):
        a = np.asarray(leaf)
        if a.dtype == np.bool_:
            return jnp.asarray(rng.integers(0, 2, size=a.shape).astype(bool))
        bits = rng.integers(0, 256, size=a.nbytes, dtype=np.uint8)
        return jnp.asarray(bits.view(a.dtype).reshape(a.shape))

    return jax.tree_util.tree_map(f, tree)


def _bits(tree):
    return [np.asarray(leaf).tobytes() for leaf in jax.tree_util.tree_leaves(tree)]


def test_checkpoint_is_bit_exact_on_a_dem_state(tmp_path, dem_case):
    # Reference: the bytes of every leaf. Leaves are random bit patterns, so a lossy
    # conversion (float cast, NaN canonicalisation, int narrowing) would show.
    system, x, state, params = dem_case
    saved = (_scramble(state, 5), np.array([True, False, True]), jnp.array([False, True]), 7, 2.5,
             True, jax.random.key(42))
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, saved, {"u_index": 3, "summary": {"U": np.array([0.2, 0.4])}})
    template = (dem.init_state(system, jnp.asarray(x)), np.zeros(3, bool), jnp.zeros(2, bool), 0,
                0.0, False, jax.random.key(0))
    loaded = load_checkpoint(path, template)
    meta = read_checkpoint_meta(path)
    assert _bits(loaded[:6]) == _bits(saved[:6])
    for a, b in zip(jax.tree_util.tree_leaves(loaded[:3]), jax.tree_util.tree_leaves(saved[:3])):
        assert np.asarray(a).dtype == np.asarray(b).dtype and type(a) is type(b)
    assert loaded[3:6] == (7, 2.5, True) and type(loaded[3]) is int
    assert np.array_equal(jax.random.key_data(loaded[6]), jax.random.key_data(saved[6]))
    # static fields come from the template: jax-md's neighbour-list functions and capacity
    assert jax.tree_util.tree_structure(loaded) == jax.tree_util.tree_structure(template)
    assert loaded[0].nbrs.update_fn is template[0].nbrs.update_fn
    assert loaded[0].nbrs.max_occupancy == state.nbrs.max_occupancy
    assert meta["u_index"] == 3 and np.array_equal(meta["summary"]["U"], [0.2, 0.4])
    stored = checkpoint_leaves(path)
    assert stored[0] == ("[0].spheres.x", (6, 3, 3), "float64")
    assert ("[0].nbrs.idx", tuple(state.nbrs.idx.shape), "int32") in stored


def test_restored_dem_state_runs_identically(tmp_path, dem_case):
    # Reference: the original state advanced by the same compiled steps. A restored state
    # whose neighbour list were not usable, or whose leaves differed, would diverge.
    system, x, state, params = dem_case
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, state, {})
    loaded = load_checkpoint(path, dem.init_state(system, jnp.asarray(x) + 1e-3))
    step = jax.jit(dem.step, static_argnums=1)     # one compile, cheaper than a scan
    a, b = state, loaded
    for _ in range(20):
        a, b = step(a, system, params, 1e-5), step(b, system, params, 1e-5)
    assert float(jnp.max(jnp.abs(a.spheres.v))) > 0.0     # gravity moved the spheres
    assert _bits(a) == _bits(b)


def test_checkpoint_mismatch_is_refused_clearly(tmp_path, dem_case):
    system, x, state, params = dem_case
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, state, {})
    bigger = dem.init_state(system, jnp.asarray(x), extra_capacity=10)
    K, K2 = state.contacts.fn.shape[1], bigger.contacts.fn.shape[1]
    assert K2 > K
    want = re.escape(f"checkpoint does not match this config: leaf 7 (.contacts.ft) shape "
                     f"(18, {K}, 3) vs (18, {K2}, 3)")
    with pytest.raises(ValueError, match=want):
        load_checkpoint(path, bigger)
    f32 = jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, state)
    with pytest.raises(ValueError, match=re.escape("leaf 0 (.spheres.x) dtype float64 vs float32")):
        load_checkpoint(path, f32)
    with pytest.raises(ValueError, match="leaves stored vs"):
        load_checkpoint(path, (state, jnp.zeros(1)))
    with pytest.raises(ValueError, match="not a fibrejax checkpoint"):
        empty = str(tmp_path / "other.h5")
        h5py.File(empty, "w").close()
        load_checkpoint(empty, state)


def test_checkpoint_meta_round_trip(tmp_path):
    # Reference: the metadata given, with tuples read back as lists and arrays with
    # their dtype and shape (0-d included).
    meta = dict(config="[scene]\n", u_index=np.int64(2), t=0.5, nan=float("nan"), none=None,
                flag=True, nested={"rows": [1, (2.5, "x")], "a": np.arange(4, dtype=np.int8)},
                scalar=np.array(3.5, np.float32), mask=np.array([True, False]))
    path = str(tmp_path / "checkpoint.h5")
    save_checkpoint(path, [], meta)
    m = read_checkpoint_meta(path)
    assert m["config"] == "[scene]\n" and m["u_index"] == 2 and m["t"] == 0.5
    assert np.isnan(m["nan"]) and m["none"] is None and m["flag"] is True
    assert m["nested"]["rows"] == [1, [2.5, "x"]]
    for k, want in (("scalar", meta["scalar"]), ("mask", meta["mask"])):
        assert m[k].dtype == want.dtype and m[k].shape == want.shape and np.array_equal(m[k], want)
    assert m["nested"]["a"].dtype == np.int8
    with pytest.raises(ValueError, match="dict keys must be strings"):
        save_checkpoint(path, [], {1: 2})
    with pytest.raises(ValueError, match="cannot store a object"):
        save_checkpoint(path, [], {"x": object()})


# --------------------------------------------------------------------------- docs
def _synthetic_run(folder):
    """A results file whose summary is known analytically (see the module constants).

    Holds of 1 s per U, records every 0.01 s, window = the last 0.5 s (51 records) of
    each hold. Each series is its window mean plus a sinusoid with a whole number of
    periods in the window and zeros at both ends, so the plain mean over the 51 records
    is exact; the standard deviation of A sin over them is A sqrt(25/51) (sum of sin^2 over
    10 equally spaced phases per period is 5). Fibres swap halves at every record in even
    holds (eq 4.2: both upper fibres are new every 0.01 s = 1e4 %/s) and never in odd ones.
    """
    n_U = U_SWEEP.size
    i = np.arange(100 * n_U + 1)
    t = i / 100.0
    hold = np.minimum(np.maximum(i - 1, 0) // 100, n_U - 1)   # record at t = k + 1 ends hold k
    d = 2 * R
    V_s = np.pi * d ** 3 / 6
    m_s = RHO_F * V_s
    A = BOX[0] * BOX[2]
    W = F * NPF * m_s * 9.81 / A * (1 - RHO_G / RHO_F)
    dp_k = np.where(U_SWEEP < U_MF, W * (DP_A * U_SWEEP + DP_B * U_SWEEP ** 2), W)
    E_k, Ep_k = 1e-4 * (1 + np.arange(n_U)), 2e-3 * (1 + 0.1 * np.arange(n_U))
    vf_k, S_k = 0.3 + 0.05 * np.arange(n_U), 0.01 * (1 + np.arange(n_U))
    wave = np.sin(2 * np.pi * t / T_DP)
    base_h = np.array([0.01, 0.02, 0.03, 0.04])
    swapped = np.array([0.03, 0.04, 0.01, 0.02])
    fh = np.where(((hold % 2 == 0) & (i % 2 == 1))[:, None], swapped, base_h)
    # the plenum's drop is the analytic sweep; the face's lies the inlet momentum flux under
    # it; the walls carry a share of the weight that fluctuates with the sinusoid; the bed's
    # momentum grows linearly in each hold (its storage rate is R_k)
    flux_k = 0.01 * W * U_SWEEP ** 2
    frac_k = np.where(U_SWEEP < U_MF, 1 - dp_k / W, 0.0) + 0.02   # closure 2 % (no exact 0)
    R_k = 1e-6 * (1 + np.arange(n_U))
    W_b = W * A
    ts = dict(time=t, U=U_SWEEP[hold], pressure_drop=dp_k[hold] - flux_k[hold] + 0.02 * W * wave,
              pressure_drop_plenum=dp_k[hold] + 0.02 * W * wave, inlet_momentum_flux=flux_k[hold],
              bottom_wall_force=-W_b * frac_k[hold] * (1 + 0.1 * wave),
              top_wall_force=np.zeros_like(t), bed_momentum=R_k[hold] * t,
              bed_height=H_U[hold] + 1e-3 * wave, kinetic_energy=E_k[hold] * (1 + 0.1 * wave),
              potential_energy=Ep_k[hold] * (1 + 0.01 * np.sin(2 * np.pi * t / T_PE)),
              vertical_fraction=vf_k[hold] + 0.01 * wave, S_mean=S_k[hold] + 1e-3 * wave,
              fibre_height=fh)
    t_start, t_end = (100 * np.arange(n_U) + 50) / 100.0, (100 * np.arange(n_U) + 100) / 100.0
    # energy period: computed as the job does (dominant_period over the window records);
    # test_docs_snippets checks it against the true period T_PE
    T_E = np.array([analysis.dominant_period(t[(t >= a) & (t <= b)],
                                             ts["potential_energy"][(t >= a) & (t <= b)])
                    for a, b in zip(t_start, t_end)])
    eps0 = 1 - F * NPF * V_s / (A * H0)
    H_mf = np.interp(U_MF, U_SWEEP, H_U)          # 0.0315 m: between the 0.4 and 0.6 rows
    ergun = (150 * MU_G * U_SWEEP * (1 - eps0) ** 2 / (eps0 ** 3 * d ** 2)
             + 1.75 * RHO_G * U_SWEEP ** 2 * (1 - eps0) / (eps0 ** 3 * d)) * H0
    Fgf = (0.5 + 0.1 * np.arange(n_U))[:, None] + np.array([-0.3, -0.1, 0.1, 0.3])[None, :]
    std = np.full(n_U, 0.02 * W * np.sqrt(25 / 51))
    closure = dp_k * A / W_b + frac_k - 1
    summary = dict(
        U=U_SWEEP, pressure_drop=dp_k - flux_k, pressure_drop_std=std,
        pressure_drop_plenum=dp_k, pressure_drop_plenum_std=std, inlet_momentum_flux=flux_k,
        bottom_wall_force=-W_b * frac_k, top_wall_force=np.zeros(n_U), wall_support=W_b * frac_k,
        bed_momentum_rate=R_k, wall_support_fraction=frac_k, budget_closure=closure,
        budget_closure_storage=closure - R_k / W_b, on_plateau=(U_SWEEP > U_MF).astype(float),
        outlet_fraction=np.zeros(n_U),
        dP_star=dp_k / W, bed_height=H_U, H_over_Hmf=H_U / H_mf, U_over_Umf=U_SWEEP / U_MF,
        vertical_fraction=vf_k, mixing_rate=np.where(np.arange(n_U) % 2 == 0, 1e4, 0.0), S_mean=S_k,
        porosity=1 - F * NPF * V_s / (A * H_U), Fgf_over_Gf_mean=Fgf.mean(axis=1),
        kinetic_energy=E_k, potential_energy=Ep_k, energy_period=T_E, ergun_pressure_drop=ergun,
        t_start=t_start, t_end=t_end)
    rec = ResultsRecorder()
    rec.set_attrs(dict(config="[scene]\nname = 'docs'\n", box=np.array(BOX), gravity=np.array(G),
                       U_mf=U_MF, U_mf_method="Ergun-shaped fit meets the plateau",
                       dP_plateau=W, plateau_deviation=0.0, H_mf=H_mf, bed_weight_per_area=W,
                       gas_head=RHO_G * 9.81 * BOX[1],
                       porosity_initial=eps0, sphere_diameter=d, n_fibres=F,
                       spheres_per_fibre=NPF, rho_g=RHO_G, mu_g=MU_G, rho_f=RHO_F))
    rec.set_summary(summary)
    rec.add_timeseries(ts)
    rec.set_group("forces", dict(Fgf_over_Gf=Fgf))
    rec.set_group("orientation", dict(theta_pdf=np.full((n_U, 18), 1 / 90),
                                      theta_edges=np.linspace(0, 90, 19)))
    rec.set_group("deposition", dict(time=np.linspace(0, 1, 5), kinetic_energy=np.zeros(5),
                                     potential_energy=np.zeros(5), bond_elastic_energy=np.zeros(5)),
                  attrs=dict(porosity=eps0, bed_height=H0, settled=1))
    # particle snapshots: fibres 0, 1 vertical (theta = 0), 2, 3 along x (theta = 90);
    # sphere gas forces (0, r_i G_f / n, 0), so |F_res| / G_f = r_i
    params = _params()
    axes = np.array([[0, 1, 0], [0, 1, 0], [1, 0, 0], [1, 0, 0]], float)
    centres = np.array([[0.005, 0.01, 0.005], [0.015, 0.01, 0.015],
                        [0.01, 0.02, 0.005], [0.01, 0.03, 0.015]])
    G_f = NPF * m_s * 9.81
    r_i = np.array([0.5, 1.0, 1.5, 2.0])
    gf = np.zeros((F, NPF, 3))
    gf[..., 1] = (r_i * G_f / NPF)[:, None]
    x = _straight_fibres(axes, centres)
    rec.add_particle_snapshot(0.0, 0.0, "deposition", _fake_state(jnp.asarray(x)), params)
    for time in (4.2, 5.6, 5.8):
        rec.add_particle_snapshot(time, U_SWEEP[min(int(time), n_U - 1)], "fluidization",
                                  _fake_state(jnp.asarray(x)), params, gf)
    nx, ny, nz = GRID.shape
    eps = np.broadcast_to((0.4 + 0.1 * np.arange(ny))[None, :, None], GRID.shape).copy()
    zeros = [np.zeros(s) for s in GRID.face_shapes]
    rec.add_gas_snapshot(5.8, U_SWEEP[-1], eps, GasState(*zeros, p=np.zeros(GRID.shape)), GRID)
    os.makedirs(folder / "out")
    rec.write(str(folder / "out" / "results.h5"))
    return dict(r_i=r_i, T_E=T_E, eps_profile=0.4 + 0.1 * np.arange(ny))


def _python_blocks(text):
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_docs_snippets_recompute_the_summary(tmp_path, monkeypatch):
    # The docs' snippets run on a synthetic file whose summary is analytic; their own
    # asserts compare every recomputed summary column and root attribute with the file
    # (rtol 1e-6). Here: the results they leave behind against the analytic truths.
    expect = _synthetic_run(tmp_path)
    # the job's energy period is the true one to 1e-3 (4 periods in a 51-record window;
    # dominant_period's parabolic peak refinement, measured error 3.2e-4)
    np.testing.assert_allclose(expect["T_E"], T_PE, rtol=1e-3)
    monkeypatch.chdir(tmp_path)
    blocks = _python_blocks(open(DOCS).read())
    assert len(blocks) >= 5
    ns = {}
    for block in blocks:
        exec(compile(block, DOCS, "exec"), ns)
    # tolerances: 1e-12 for exact arithmetic in float64; the mixing rate is a count
    np.testing.assert_allclose(ns["recomputed"]["mixing_rate"], [1e4, 0, 1e4, 0, 1e4, 0], atol=1e-9)
    W = ns["W"]
    np.testing.assert_allclose(ns["recomputed"]["pressure_drop_std"], 0.02 * W * np.sqrt(25 / 51),
                               rtol=1e-9)       # the end samples are zero only to ~1e-14
    np.testing.assert_allclose(ns["recomputed"]["pressure_drop_plenum"][2:], W, rtol=1e-12)
    np.testing.assert_allclose(ns["recomputed"]["bed_momentum_rate"], 1e-6 * (1 + np.arange(6)),
                               rtol=1e-9)
    np.testing.assert_allclose(ns["dP_plateau"], W, rtol=1e-12)
    np.testing.assert_allclose(ns["U_mf"], U_MF, rtol=1e-12)
    np.testing.assert_allclose(ns["theta"], [0, 0, 90, 90], atol=1e-12)
    np.testing.assert_allclose(ns["ratio"], expect["r_i"], rtol=1e-12)
    # two snapshots in the last window, half the fibres in [0, 5) deg, half in [85, 90]
    assert np.allclose(ns["pdf"][[0, -1]], 0.5 / 5.0) and np.all(ns["pdf"][1:-1] == 0)
    np.testing.assert_allclose(ns["eps_profile"], expect["eps_profile"], rtol=1e-15)
    for axis, name in enumerate(("xc", "yc", "zc")):     # from a file stored x fastest
        np.testing.assert_allclose(ns[name], np.asarray(GRID.centres_1d()[axis]), rtol=1e-15)


def _docs_tables(text):
    """{section: {name: units}} from the markdown tables of docs/output.md."""
    out, section = {}, None
    for line in text.splitlines():
        if line.startswith("#"):
            m = re.match(r"^#{2,3} (?:/(\w+)/|(Root attributes))", line)
            section = (m.group(1) or "/") if m else None
            if section is not None:
                out.setdefault(section, {})
            continue
        m = re.match(r"^\| `(\w+)` \|(.*)\|$", line)
        if m and section is not None:
            cells = [c.strip() for c in m.group(2).split("|")]
            out[section][m.group(1)] = cells[1] if section != "/" else cells[0]
    return out


def test_docs_tables_match_the_units_table():
    # Every dataset of the code's units table is documented with the same units, and
    # nothing undocumented is written (and vice versa).
    tables = _docs_tables(open(DOCS).read())
    for group, units in DATASET_UNITS.items():
        assert tables[group] == units, group
    documented_root = {k: u for k, u in tables["/"].items() if u}
    assert documented_root == ATTR_UNITS["/"]


def _docs_rows(text):
    """{section: {name: (shape, units)}} of the dataset tables of docs/output.md (the root
    attributes: {name: ("", units)})."""
    out, section = {}, None
    for line in text.splitlines():
        if line.startswith("#"):
            m = re.match(r"^#{2,3} (?:/(\w+)/|(Root attributes))", line)
            section = (m.group(1) or "/") if m else None
            continue
        m = re.match(r"^\| `(\w+)` \|(.*)\|$", line)
        if m and section is not None:
            cells = [c.strip() for c in m.group(2).split("|")]
            row = ("", cells[0]) if section == "/" else (cells[0], cells[1])
            out.setdefault(section, {})[m.group(1)] = row
    return out


# the root attributes docs/output.md marks "an ensemble's file only"
_ENSEMBLE_ONLY = {"ensemble_vary", "n_members", "dt_dem_member", "devices", "lanes", "clocks"}
# and the one of a run resumed from another machine's hold checkpoint only
_RESUMED_ELSEWHERE_ONLY = {"records_from_hold"}
# attributes of the groups, as the prose of docs/output.md lists them
_GROUP_ATTRS = {
    "deposition": {"porosity", "bed_height", "settled", "simulated_time", "steps",
                   "rms_speed", "wall_seconds"},
    "particles": {"time", "U", "phase", "run_time"},
    "gas": {"axes", "time", "U", "run_time", "origin", "spacing"},
}


@pytest.mark.slow   # one tiny coupled run: 205 s on 2 cores at load 8
def test_a_real_runs_file_is_what_docs_output_md_says(tmp_path):
    # Compared with: the tables of docs/output.md as written (not the code's units table):
    # every documented group, dataset and root attribute of a fluidization run is in the
    # file with the documented shape (the symbols evaluated from the run's own sizes) and
    # the documented unit; nothing in the file is undocumented; group attributes carry the
    # `NAME_units` the docs give. A dataset added, dropped, renamed, reshaped or with
    # another unit fails it.
    from fibrejax import config
    from fibrejax.jobs import run_job
    quick = os.path.join(ROOT, "configs", "quickstart.toml")
    cfg = config.load(quick, [
        "fibres.n_fibres=20", "domain.size=[0.03, 0.05, 0.015]", "deposition.time=0.02",
        "protocol.velocities=[0.6, 1.2]", "protocol.hold_time=0.02",
        "protocol.average_time=0.01", "output.series_interval=0.005",
        "output.snapshot_interval=0.01", 'fidelity.precision="float64"'])
    run_job(cfg, str(tmp_path / "run"), quiet=True)
    docs = _docs_rows(open(DOCS).read())
    run_groups = {"summary", "timeseries", "deposition", "particles", "gas", "orientation",
                  "forces"}
    assert run_groups | {"/", "ensemble"} == set(docs), set(docs)   # the docs' sections
    with h5py.File(tmp_path / "run" / "results.h5") as f:
        assert set(f) == run_groups, sorted(f)
        A = dict(f.attrs)
        n, F = int(A["spheres_per_fibre"]), int(A["n_fibres"])
        assert (F, n) == (20, 4)
        nx, ny, nz = (int(c) for c in A["grid_cells"])
        sizes = dict(n_U=2, n_t=f["timeseries/time"].shape[0], F=F, N=F * n,
                     n_d=f["deposition/time"].shape[0], nx=nx, ny=ny, nz=nz,
                     n_bins=f["orientation/theta_pdf"].shape[1])
        assert sizes["n_t"] > 2 and sizes["n_d"] > 2 and min(nx, ny, nz) > 1

        def shape_of(text):                # "[n_t, F]" -> (n_t, F); "[n_bins + 1]"
            return tuple(int(eval(t, {}, sizes)) for t in text.strip("[]").split(","))

        def check_group(g, table, where):
            assert set(g) == set(table), (where, sorted(set(g) ^ set(table)))
            for name, (shape, units) in table.items():
                ds = g[name]
                assert ds.shape == shape_of(shape), (where, name, ds.shape, shape)
                assert ds.attrs["units"] == units, (where, name, ds.attrs["units"], units)

        for group in ("summary", "timeseries", "deposition", "orientation", "forces"):
            check_group(f[group], docs[group], group)
        for group in ("particles", "gas"):
            snaps = sorted(f[group])
            assert snaps and snaps == [f"{i:05d}" for i in range(len(snaps))], (group, snaps)
            for name in snaps:
                check_group(f[group][name], docs[group], f"{group}/{name}")
        # group attributes: the documented ones, each with its documented unit
        for group, names in _GROUP_ATTRS.items():
            units = ATTR_UNITS[group]
            gs = [f[group]] if group == "deposition" else [f[group][k] for k in f[group]]
            for g in gs:
                plain = {k for k in g.attrs if not k.endswith("_units")}
                assert plain == names, (g.name, sorted(plain ^ names))
                assert {k[:-6] for k in g.attrs if k.endswith("_units")} == set(units), g.name
                for k, u in units.items():
                    assert g.attrs[k + "_units"] == u, (g.name, k)
        assert f["particles/00000"].attrs["phase"] == "deposition"
        # root attributes: every documented one of a run (not the ensemble's), nothing else
        root = {k: u for k, (_, u) in docs["/"].items()
                if k not in _ENSEMBLE_ONLY | _RESUMED_ELSEWHERE_ONLY}
        plain = {k for k in A if not k.endswith("_units")}
        assert plain == set(root), sorted(plain ^ set(root))
        with_units = {k for k, u in root.items() if u}
        assert {k[:-6] for k in A if k.endswith("_units")} == with_units
        for k in with_units:
            assert A[k + "_units"] == root[k], (k, A[k + "_units"], root[k])
        assert A["job"] == "fluidization"
        assert A["box"].shape == (3,) and A["gravity"].shape == (3,)
