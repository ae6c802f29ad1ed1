"""The results file of a run, results.h5 (layout: docs/output.md).

:class:`ResultsRecorder` accumulates everything a job produces in host memory
(numpy arrays, as given: float32 stays float32) and writes the whole file at once,
atomically (temporary file + rename, :func:`fibrejax.io.atomic.atomic_path`), so a
run that is killed while writing keeps the previous complete file. The job calls
:meth:`ResultsRecorder.write` after each completed superficial velocity.

Every dataset gets a ``units`` attribute from the one table
:data:`fibrejax.io.units.DATASET_UNITS`; a dataset that is not in the table must be
given its units explicitly (``units={"name": "m"}``), otherwise ValueError. Known
attributes get a sibling ``<attr>_units`` attribute (:data:`fibrejax.io.units.ATTR_UNITS`).

:func:`read_results` reads a file back into plain dicts and lists of numpy arrays.
An ensemble's file (:func:`write_ensemble`) holds one such run per member in
``/members/NNNNN`` and the ensemble's own ``/ensemble`` group; the reader returns the
members as ``"members"``, each read like a run's file.

Every file is sealed with a ``content_sha256`` root attribute over its content (every
dataset's path, dtype, shape and bytes, every attribute's path, name and value); the
reader refuses a file whose content does not match it (a disk or copy error, an edit),
naming the file. A file without the attribute (written before it existed) is read
unchecked.
"""
from __future__ import annotations

import hashlib
import numbers
import os

import h5py
import numpy as np

from .atomic import atomic_h5
from .units import ATTR_UNITS, DATASET_UNITS, sphere_snapshot_arrays

PHASES = ("deposition", "fluidization")
RESERVED_GROUPS = ("summary", "timeseries", "particles", "gas", "members", "ensemble")
MEMBERS = "members"
"""The group of an ensemble's file that holds one run-like group per member."""
COMPRESSIONS = (None, "gzip")
MIN_COMPRESSED_SIZE = 1024  # elements; smaller datasets are stored contiguous


# --------------------------------------------------------------------------- helpers
def _host(a) -> np.ndarray:
    """A host numpy copy of an array-like (jax arrays are transferred once)."""
    return np.array(a, copy=True)


def _unit_for(group: str, name: str, explicit: dict) -> str:
    key = f"{group}/{name}"
    if key in explicit:
        return explicit[key]
    unit = DATASET_UNITS.get(group, {}).get(name)
    if unit is None:
        raise ValueError(
            f"no units known for dataset {key!r}: pass units={{{name!r}: '...'}} "
            "(SI, '1' for dimensionless)")
    return unit


def _check_units_arg(units, names, where: str) -> dict:
    units = dict(units or {})
    for k, v in units.items():
        if k not in names:
            raise ValueError(f"{where}: units given for {k!r}, which is not among the data {sorted(names)}")
        if not isinstance(v, str) or not v:
            raise ValueError(f"{where}: units[{k!r}] must be a non-empty string, got {v!r}")
    return units


def _check_attr_value(name: str, value):
    if isinstance(value, (str, bool, numbers.Number, np.generic)):
        return value
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"attribute {name!r} must be a string, a number or a numeric array, "
                         f"got {type(value).__name__}")
    return arr


def cell_centre_velocity(u, v, w):
    """Interstitial gas velocity at cell centres from MAC face values (m/s).

    Linear interpolation between the two faces of each cell along the velocity's
    own axis (MAC staggering of fibrejax.cfd.grid): u_c[i] = (u[i] + u[i+1]) / 2 with u[i]
    at x = i dx and u[nx] = u[0] (periodic in x); v_c[:, j] = (v[:, j] + v[:, j+1]) / 2
    with v on the ny+1 y-faces (bounded in y); w_c[..., k] = (w[..., k] + w[..., k+1]) / 2,
    periodic in z. Second-order accurate at the centre.

    Args:
      u: x-face velocity [nx, ny, nz]; v: y-face velocity [nx, ny+1, nz];
      w: z-face velocity [nx, ny, nz].
    Returns:
      [nx, ny, nz, 3] (m/s), numpy, dtype of the inputs.
    """
    u, v, w = np.asarray(u), np.asarray(v), np.asarray(w)
    if u.ndim != 3 or v.shape != (u.shape[0], u.shape[1] + 1, u.shape[2]) or w.shape != u.shape:
        raise ValueError(
            "face velocities must have shapes u (nx, ny, nz), v (nx, ny+1, nz), w (nx, ny, nz); "
            f"got {u.shape}, {v.shape}, {w.shape}")
    uc = 0.5 * (u + np.roll(u, -1, axis=0))
    vc = 0.5 * (v[:, :-1, :] + v[:, 1:, :])
    wc = 0.5 * (w + np.roll(w, -1, axis=2))
    return np.stack([uc, vc, wc], axis=-1)


GAS_FILE_AXES = "z y x"
"""Axis order of the gas snapshot arrays in the file (attribute ``axes`` of /gas/NNNNN)."""


def gas_file_layout(a) -> np.ndarray:
    """A gas array [nx, ny, nz, ...] as the file stores it: [nz, ny, nx, ...], x fastest.

    That is the order VTK, XDMF and ParaView read a structured grid in (the fastest axis is
    their X), so the viewer's X is the physical x (docs/output.md, "ParaView"); vector
    components stay (x, y, z). The recorder keeps the engine's [nx, ny, nz]."""
    a = np.asarray(a)
    return np.ascontiguousarray(a.transpose((2, 1, 0) + tuple(range(3, a.ndim))))


def _snapshot_name(i: int) -> str:
    return f"{i:05d}"


# --------------------------------------------------------------------------- recorder
class ResultsRecorder:
    """In-memory accumulator of a run's results, written whole by :meth:`write`.

    Content (names and units: docs/output.md):
      attrs      root attributes (:meth:`set_attrs`)
      summary    one row per superficial velocity (:meth:`set_summary`, :meth:`add_summary_row`)
      timeseries records over the whole run, appended (:meth:`add_timeseries`)
      particles  particle snapshots (:meth:`add_particle_snapshot`)
      gas        gas snapshots at cell centres (:meth:`add_gas_snapshot`)
      groups     other groups such as orientation, forces, deposition (:meth:`set_group`)

    The recorder mutates itself (it is host-side bookkeeping, never traced);
    arrays are copied on the way in, so later changes to the caller's arrays do
    not leak into the record.
    """

    def __init__(self):
        self.attrs: dict = {}
        self.summary: dict = {}
        self._series: dict = {}          # name -> list of chunks
        self.particles: list = []        # [{"attrs": {...}, name: array}]
        self.gas: list = []
        self.groups: dict = {}           # name -> {"data": {}, "attrs": {}}
        self.units: dict = {}            # "group/name" -> unit, explicit overrides
        # viewer clock of the snapshots (see _run_time): offset, last time, last run time
        self.clock: dict = dict(offset=0.0, last_time=None, last_run_time=None)

    def _run_time(self, time: float) -> float:
        """Monotone snapshot time for viewers (attr ``run_time``, used by the XDMF sidecar).

        The job's clock restarts: the coupled state starts at t = 0 after the deposition,
        and in protocol mode "independent" every U restarts from the deposited bed. A
        snapshot whose time is earlier than the previous snapshot's starts a new segment,
        which is placed after the previous one: run_time = time + offset, offset = the
        previous run_time. Snapshots taken at the same time (a particle and a gas snapshot
        of one state) get the same run_time. Without restarts run_time = time.
        """
        c = self.clock
        if c["last_time"] is not None and time < c["last_time"]:
            c["offset"] = c["last_run_time"]
        run = time + c["offset"]
        if c["last_run_time"] is not None:
            run = max(run, c["last_run_time"])
        c["last_time"], c["last_run_time"] = time, run
        return run

    # ----------------------------------------------------------------- attributes
    def set_attrs(self, attrs: dict) -> None:
        """Merge root attributes (strings, numbers, numeric arrays such as box (3,) m)."""
        for k, v in dict(attrs).items():
            if not isinstance(k, str) or not k:
                raise ValueError(f"attribute names must be non-empty strings, got {k!r}")
            self.attrs[k] = _check_attr_value(k, v)

    # ----------------------------------------------------------------- summary
    def set_summary(self, data: dict, units: dict | None = None) -> None:
        """Replace /summary: 1-D arrays of equal length n_U (one entry per velocity U)."""
        arrays = {k: _host(v) for k, v in dict(data).items()}
        lengths = {k: a.shape for k, a in arrays.items()}
        if any(a.ndim != 1 for a in arrays.values()) or len({a.shape for a in arrays.values()}) > 1:
            raise ValueError(f"summary arrays must be 1-D of equal length n_U, got shapes {lengths}")
        units = _check_units_arg(units, arrays, "set_summary")
        for k in arrays:
            _unit_for("summary", k, {f"summary/{n}": u for n, u in units.items()})
        self.summary = arrays
        self.units = {k: v for k, v in self.units.items() if not k.startswith("summary/")}
        self.units.update({f"summary/{k}": u for k, u in units.items()})

    def add_summary_row(self, row: dict, units: dict | None = None) -> None:
        """Append one row (scalars) to /summary; the first row fixes the column names."""
        row = {k: np.asarray(v) for k, v in dict(row).items()}
        if any(v.ndim != 0 for v in row.values()):
            raise ValueError("add_summary_row takes scalars; use set_summary for whole columns")
        if self.summary and set(row) != set(self.summary):
            raise ValueError(
                f"summary row has columns {sorted(row)}, the summary has {sorted(self.summary)}")
        data = {k: (np.append(self.summary[k], v) if self.summary else v[None])
                for k, v in row.items()}
        old_units = {k.split("/", 1)[1]: u for k, u in self.units.items() if k.startswith("summary/")}
        old_units.update(units or {})
        self.set_summary(data, old_units)

    # ----------------------------------------------------------------- time series
    def add_timeseries(self, data: dict, units: dict | None = None) -> None:
        """Append records to /timeseries.

        Every array has the same number of records n along axis 0 (1-D [n], or
        [n, ...] such as fibre_height [n, F]); the first call fixes the names and
        the trailing shapes, later calls must give the same names.
        """
        arrays = {k: _host(v) for k, v in dict(data).items()}
        if not arrays:
            raise ValueError("add_timeseries needs at least one array")
        if any(a.ndim < 1 for a in arrays.values()) or len({a.shape[0] for a in arrays.values()}) > 1:
            raise ValueError("time-series arrays must have the same number of records along axis 0, "
                             f"got shapes {({k: a.shape for k, a in arrays.items()})}")
        if self._series:
            if set(arrays) != set(self._series):
                raise ValueError(f"time series have names {sorted(self._series)}, "
                                 f"add_timeseries got {sorted(arrays)}")
            for k, a in arrays.items():
                old = self._series[k][0]
                if a.shape[1:] != old.shape[1:]:
                    raise ValueError(f"timeseries/{k}: record shape {a.shape[1:]} differs from "
                                     f"the earlier {old.shape[1:]}")
        units = _check_units_arg(units, arrays, "add_timeseries")
        explicit = dict(self.units)
        explicit.update({f"timeseries/{k}": u for k, u in units.items()})
        for k in arrays:
            _unit_for("timeseries", k, explicit)
        self.units = explicit
        for k, a in arrays.items():
            self._series.setdefault(k, []).append(a)

    @property
    def series_names(self) -> set:
        """The names of /timeseries so far (empty before the first add_timeseries)."""
        return set(self._series)

    @property
    def timeseries(self) -> dict:
        """The time series so far, each concatenated along axis 0."""
        return {k: np.concatenate(chunks, axis=0) for k, chunks in self._series.items()}

    # ----------------------------------------------------------------- snapshots
    def add_particle_snapshot(self, time, U, phase: str, dem_state, params, gas_force=None) -> int:
        """Record a particle snapshot /particles/NNNNN of a DEM state; returns its index.

        Args:
          time: simulated time (s).
          U: superficial gas velocity (m/s) at that time (0 during deposition).
          phase: "deposition" or "fluidization".
          dem_state: a fibrejax.dem.system.DEMState (positions [F, n, 3] unwrapped).
          params: its DEMParams (radius, sphere mass).
          gas_force: gas force on each sphere, eq 2.13 (N), [F, n, 3] or [N, 3];
            None (dry) stores zeros.
        """
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")
        arrays = {k: _host(v) for k, v in sphere_snapshot_arrays(dem_state, params).items()}
        N = arrays["position"].shape[0]
        if gas_force is None:
            gf = np.zeros_like(arrays["position"])
        else:
            gf = _host(gas_force)
            if gf.shape not in ((N, 3), tuple(np.shape(dem_state.spheres.x))):
                raise ValueError(f"gas_force must have shape [F, n, 3] or [{N}, 3], got {gf.shape}")
            gf = gf.reshape(N, 3)
        arrays["gas_force"] = gf
        arrays["attrs"] = dict(time=float(time), U=float(U), phase=phase,
                               run_time=self._run_time(float(time)))
        self.particles.append(arrays)
        return len(self.particles) - 1

    def add_gas_snapshot(self, time, U, eps_c, gas_state, grid) -> int:
        """Record a gas snapshot /gas/NNNNN at the cell centres; returns its index.

        Stores porosity eps_c [nx, ny, nz], pressure p [nx, ny, nz] (Pa) and the
        interstitial velocity interpolated to the centres (:func:`cell_centre_velocity`)
        [nx, ny, nz, 3] (m/s), with attrs origin = the first cell centre
        (dx/2, dy/2, dz/2) and spacing = (dx, dy, dz) (m). The file holds the arrays
        x fastest, [nz, ny, nx(, 3)] (:func:`gas_file_layout`).

        Args:
          time: simulated time (s); U: superficial inlet velocity (m/s).
          eps_c: cell porosity [nx, ny, nz].
          gas_state: fibrejax.cfd.projection.GasState (u, v, w on faces, p at centres).
          grid: fibrejax.cfd.grid.Grid (static .shape, .lengths).
        """
        shape = tuple(grid.shape)
        eps = _host(eps_c)
        p = _host(gas_state.p)
        if eps.shape != shape:
            raise ValueError(f"eps_c must have the grid shape {shape}, got {eps.shape}")
        if p.shape != shape:
            raise ValueError(f"gas_state.p must have the grid shape {shape}, got {p.shape}")
        nx, ny, nz = shape
        want = ((nx, ny, nz), (nx, ny + 1, nz), (nx, ny, nz))
        got = tuple(np.shape(f) for f in (gas_state.u, gas_state.v, gas_state.w))
        if got != want:
            raise ValueError(f"gas_state face velocities must have shapes {want}, got {got}")
        spacing = np.array([L / n for L, n in zip(grid.lengths, shape)], dtype=float)
        vel = cell_centre_velocity(gas_state.u, gas_state.v, gas_state.w)
        self.gas.append(dict(porosity=eps, pressure=p, velocity=vel,
                             attrs=dict(time=float(time), U=float(U),
                                        run_time=self._run_time(float(time)),
                                        origin=0.5 * spacing, spacing=spacing)))
        return len(self.gas) - 1

    # ----------------------------------------------------------------- other groups
    def set_group(self, name: str, data: dict, attrs: dict | None = None,
                  units: dict | None = None) -> None:
        """Replace group /name (e.g. orientation, forces, deposition) with arrays and attrs."""
        if not isinstance(name, str) or not name or "/" in name:
            raise ValueError(f"group name must be a non-empty string without '/', got {name!r}")
        if name in RESERVED_GROUPS:
            raise ValueError(f"group {name!r} has its own method (set_summary, add_timeseries, "
                             "add_particle_snapshot, add_gas_snapshot)")
        arrays = {k: _host(v) for k, v in dict(data).items()}
        if "attrs" in arrays:
            raise ValueError("'attrs' is reserved and cannot name a dataset")
        units = _check_units_arg(units, arrays, f"set_group({name!r})")
        explicit = {k: v for k, v in self.units.items() if not k.startswith(f"{name}/")}
        explicit.update({f"{name}/{k}": u for k, u in units.items()})
        for k in arrays:
            _unit_for(name, k, explicit)
        self.units = explicit
        self.groups[name] = dict(data=arrays,
                                 attrs={k: _check_attr_value(k, v) for k, v in (attrs or {}).items()})

    def copy_from(self, other: "ResultsRecorder", groups=()) -> None:
        """Take ``other``'s snapshots (particles, gas), its snapshot clock and its ``groups``
        (copies): a phase that several members share (an ensemble's one deposition)."""
        self.particles = [_copy_snapshot(s) for s in other.particles]
        self.gas = [_copy_snapshot(s) for s in other.gas]
        self.clock = dict(other.clock)
        for name in groups:
            if name in other.groups:
                c = other.groups[name]
                self.groups[name] = dict(data={k: np.array(v) for k, v in c["data"].items()},
                                         attrs=dict(c["attrs"]))
                self.units.update({k: u for k, u in other.units.items()
                                   if k.startswith(f"{name}/")})

    # ----------------------------------------------------------------- write
    def write(self, path: str, compression: str | None = None, xdmf: bool = True) -> None:
        """Write the whole results file to ``path`` atomically.

        Args:
          path: target file (normally OUT/results.h5).
          compression: None or "gzip" (level 4, datasets of >= 1024 elements).
          xdmf: also write the XDMF sidecar beside it (path with suffix .xdmf),
            atomically too (:func:`fibrejax.io.xdmf.write_xdmf`).
        """
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        with atomic_h5(path) as f:
            self._write_into(f, compression)
            _seal(f)
        if xdmf:
            from .xdmf import write_xdmf
            write_xdmf(path)

    def _write_into(self, f, compression) -> None:
        """Write the content into an open file or group ``f`` (its attributes are the root's)."""
        from .. import __version__

        attrs = dict(self.attrs)
        attrs.setdefault("fibrejax_version", __version__)
        _write_attrs(f, attrs, ATTR_UNITS["/"])
        g = f.create_group("summary")
        for k, a in self.summary.items():
            _dataset(g, k, a, _unit_for("summary", k, self.units), compression)
        g = f.create_group("timeseries")
        for k, a in self.timeseries.items():
            _dataset(g, k, a, _unit_for("timeseries", k, self.units), compression)
        for gname, snaps in (("particles", self.particles), ("gas", self.gas)):
            g = f.create_group(gname)
            gas = gname == "gas"
            for i, snap in enumerate(snaps):
                sg = g.create_group(_snapshot_name(i))
                _write_attrs(sg, dict(snap["attrs"], axes=GAS_FILE_AXES) if gas else
                             snap["attrs"], ATTR_UNITS[gname])
                for k, a in snap.items():
                    if k != "attrs":
                        _dataset(sg, k, gas_file_layout(a) if gas else a,
                                 DATASET_UNITS[gname][k], compression)
        for gname, content in self.groups.items():
            g = f.create_group(gname)
            _write_attrs(g, content["attrs"], ATTR_UNITS.get(gname, {}))
            for k, a in content["data"].items():
                _dataset(g, k, a, _unit_for(gname, k, self.units), compression)

    # ----------------------------------------------------------------- checkpoint
    def to_state_dict(self, records: bool = True) -> dict:
        """The recorder's whole content as nested dicts/lists of numpy arrays and scalars.

        Suitable as (part of) the ``meta`` of :func:`fibrejax.io.checkpoint.save_checkpoint`;
        :meth:`from_state_dict` rebuilds an equal recorder. ``records=False`` leaves out the
        bulk: every time series is kept with no records (its names and record shapes, so
        that appending goes on) and the particle and gas snapshots are left out; attrs,
        summary, groups and units are kept whole (a few MB less per hold of a 10,000-sphere
        run: what carries a run to another machine, fibrejax.studies.packs).
        """
        series = self.timeseries
        if not records:
            series = {k: a[:0] for k, a in series.items()}
        return dict(
            attrs={k: (np.array(v) if isinstance(v, np.ndarray) else _py(v))
                   for k, v in self.attrs.items()},
            summary={k: np.array(v) for k, v in self.summary.items()},
            timeseries=series,
            particles=[_copy_snapshot(s) for s in self.particles] if records else [],
            gas=[_copy_snapshot(s) for s in self.gas] if records else [],
            groups={n: dict(data={k: np.array(v) for k, v in c["data"].items()},
                            attrs={k: (np.array(v) if isinstance(v, np.ndarray) else _py(v))
                                   for k, v in c["attrs"].items()})
                    for n, c in self.groups.items()},
            units=dict(self.units),
            clock=dict(self.clock),
        )

    @classmethod
    def from_state_dict(cls, state: dict) -> "ResultsRecorder":
        """Inverse of :meth:`to_state_dict`."""
        missing = {"attrs", "summary", "timeseries", "particles", "gas", "groups", "units"} - set(state)
        if missing:
            raise ValueError(f"recorder state is missing {sorted(missing)}")
        rec = cls()
        rec.units = dict(state["units"])
        rec.attrs = {k: (np.asarray(v) if isinstance(v, (list, np.ndarray)) else v)
                     for k, v in state["attrs"].items()}
        rec.summary = {k: np.array(v) for k, v in state["summary"].items()}
        rec._series = {k: [np.array(v)] for k, v in state["timeseries"].items()}
        rec.particles = [_copy_snapshot(s) for s in state["particles"]]
        rec.gas = [_copy_snapshot(s) for s in state["gas"]]
        rec.groups = {n: dict(data={k: np.array(v) for k, v in c["data"].items()},
                              attrs=dict(c["attrs"]))
                      for n, c in state["groups"].items()}
        rec.clock = dict(state.get("clock", rec.clock))
        return rec


def _py(v):
    """numpy scalars -> Python scalars (for JSON-able checkpoint metadata)."""
    return v.item() if isinstance(v, np.generic) else v


def _copy_snapshot(s: dict) -> dict:
    out = {k: np.array(v) for k, v in s.items() if k != "attrs"}
    out["attrs"] = {k: (np.array(v) if isinstance(v, (np.ndarray, list)) else _py(v))
                    for k, v in s["attrs"].items()}
    return out


def _write_attrs(obj, attrs: dict, units: dict) -> None:
    for k, v in attrs.items():
        obj.attrs[k] = v
        if k in units:
            obj.attrs[k + "_units"] = units[k]


def _dataset(group, name, arr, unit: str, compression) -> None:
    arr = np.asarray(arr)
    kw = {}
    if compression == "gzip" and arr.size >= MIN_COMPRESSED_SIZE:
        kw = dict(compression="gzip", compression_opts=4, shuffle=True)
    ds = group.create_dataset(name, data=arr, **kw)
    ds.attrs["units"] = unit


# --------------------------------------------------------------------------- ensembles
def write_ensemble(path: str, recorders: list, attrs: dict, ensemble: dict,
                   compression: str | None = None, xdmf: bool = True) -> None:
    """Write an ensemble's results file to ``path`` atomically (layout: docs/ensembles.md).

    Args:
      recorders: one :class:`ResultsRecorder` per member, written as the run-like group
        ``/members/NNNNN`` (everything a run's file holds, its root attributes on the group).
      attrs: root attributes of the ensemble (its config, the varied key, the shared steps).
      ensemble: the ``/ensemble`` group: ``data`` (1-D arrays over the members, e.g. the
        varied values), ``units`` for those not in the units table, ``attrs``.
      compression, xdmf: as :meth:`ResultsRecorder.write` (the sidecar shows every member).
    """
    from .. import __version__

    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
    data = {k: _host(v) for k, v in ensemble.get("data", {}).items()}
    explicit = {f"ensemble/{k}": u for k, u in _check_units_arg(ensemble.get("units"), data,
                                                                "write_ensemble").items()}
    with atomic_h5(path) as f:
        _write_attrs(f, dict(attrs, fibrejax_version=__version__), ATTR_UNITS["/"])
        g = f.create_group("ensemble")
        _write_attrs(g, {k: _check_attr_value(k, v)
                         for k, v in ensemble.get("attrs", {}).items()}, {})
        for k, a in data.items():
            _dataset(g, k, a, _unit_for("ensemble", k, explicit), compression)
        members = f.create_group(MEMBERS)
        for m, rec in enumerate(recorders):
            rec._write_into(members.create_group(_snapshot_name(m)), compression)
        _seal(f)
    if xdmf:
        from .xdmf import write_xdmf
        write_xdmf(path)


# --------------------------------------------------------------------------- checksum
CHECKSUM = "content_sha256"


def _digest(f) -> str:
    """sha256 over every attribute (but the checksum) and dataset of an open file."""
    h = hashlib.sha256()

    def attrs(name, obj):
        for k in sorted(obj.attrs):
            if not (name == "/" and k == CHECKSUM):
                h.update(f"{name}@{k}={np.asarray(obj.attrs[k]).tolist()!r}|".encode())

    attrs("/", f)

    def visit(name, obj):
        attrs(name, obj)
        if isinstance(obj, h5py.Dataset):
            a = np.ascontiguousarray(obj[()])
            h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
            h.update(a.tobytes() if a.dtype.kind != "O" else repr(a.tolist()).encode())

    f.visititems(visit)
    return h.hexdigest()


def _seal(f) -> None:
    """Store the checksum of a file being written (open) in its root attribute
    ``content_sha256``."""
    f.attrs[CHECKSUM] = _digest(f)


def _verify(f, path: str) -> None:
    want = f.attrs.get(CHECKSUM)
    if want is None:
        return
    want = want.decode() if isinstance(want, bytes) else str(want)
    if _digest(f) != want:
        raise ValueError(f"{path} is corrupted: its content does not match the sha256 "
                         "checksum written with it (a disk or copy error, or an edit)")


# --------------------------------------------------------------------------- reader
def read_results(path: str, snapshots: bool | tuple = True) -> dict:
    """Read a results.h5 (of any job, finished or partial) into plain Python containers.

    Returns a dict with
      "attrs": root attributes;
      "summary", "timeseries", and every other plain group: {dataset: array,
        "attrs": {group attributes}};
      "particles", "gas": lists of snapshots in index order, each
        {dataset: array, "attrs": {...}} (empty lists with ``snapshots=False``); the gas
        arrays as the file holds them, [nz, ny, nx(, 3)] (:func:`gas_file_layout`);
        ``snapshots=False`` reads neither, a tuple such as ``("gas",)`` only those named;
      "units": {"group/dataset": unit} for every dataset read (snapshots as
        "particles/00000/position");
      "members" (an ensemble's file only): one such dict per member, in member order
        (their units keyed without the "members/NNNNN/" prefix), beside the file's own
        "ensemble" group.
    Raises FileNotFoundError for a missing file and ValueError naming the file when
    HDF5 cannot read it.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"results file not found: {path}")
    try:
        with h5py.File(path, "r") as f:
            _verify(f, path)
            out = _read_run(f, snapshots)
            if MEMBERS in f:
                out["members"] = [_read_run(f[MEMBERS][k], snapshots) for k in sorted(f[MEMBERS])]
    except OSError as e:
        raise ValueError(f"{path} is not a readable results file (HDF5: {e})") from None
    return out


def _read_run(f, snapshots: bool | tuple) -> dict:
    """One run's content from an open file or group (the root, or a member's group)."""
    out: dict = {"units": {}, "particles": [], "gas": []}
    out["attrs"] = {k: _attr(v) for k, v in f.attrs.items()}
    for gname, g in f.items():
        if gname == MEMBERS:
            continue
        if not isinstance(g, h5py.Group):
            raise ValueError(f"{f.file.filename}: unexpected dataset {g.name!r}")
        if gname in ("particles", "gas"):
            if snapshots is True or (snapshots and gname in snapshots):
                out[gname] = [_read_group(g[s], f"{gname}/{s}", out["units"]) for s in sorted(g)]
        else:
            out[gname] = _read_group(g, gname, out["units"])
    return out


def _attr(v):
    return v.decode() if isinstance(v, bytes) else v


def _read_group(g, prefix: str, units: dict) -> dict:
    d = {"attrs": {k: _attr(v) for k, v in g.attrs.items()}}
    for k, ds in g.items():
        d[k] = ds[()]
        units[f"{prefix}/{k}"] = _attr(ds.attrs.get("units"))
    return d
