"""The calibration job: fit drag-law constants and porosity knobs to a packed bed's dP(U).

``fibrejax calibrate CONFIG`` (docs/calibration.md):

1. the frozen bed: deposited from the config (the deposition phase of
   :mod:`fibrejax.jobs.deposition`; kept as DIR/bed.h5, a deposition's results file),
   or read from an earlier results.h5 or bed.h5 (its last deposition snapshot, else its
   last fluidization snapshot) or checkpoint.h5 (``calibration.bed``); or several beds
   (``calibration.beds`` deposited from consecutive seeds as one batched program, kept in
   DIR/beds/, or ``calibration.bed_files``), fitted at once;
2. the target data: inline, CSV or HDF5 (``calibration.data``), U (m/s), the bed's
   pressure drop (Pa) and optionally its uncertainty;
3. the fit: the loss L = sum_i w_i ((dp_i - D_i) / D_i)^2 of the steady frozen-bed
   pressure drop at every U, one vmapped call (on several beds the mean of their losses,
   vmapped over the beds too; with ``calibration.umf`` plus the term of the model's U_mf,
   a root of dp(U) = W), its gradient by the implicit function theorem
   (fibrejax.jobs.calibration_fit), Adam or L-BFGS in transformed coordinates, a
   progress bar with the loss;
4. the analysis: the Gauss-Newton covariance (J^T W J)^-1, standard errors, correlations,
   eigenvectors and condition number; on several beds beside it the packing's share from
   the between-bed scatter (a sandwich over the beds);
5. the outputs, written atomically: DIR/calibration.h5 (fibrejax.io.calibration),
   DIR/calibration.png, DIR/fitted.toml (the fitted values as config keys).

Ctrl-C or SIGTERM stops after the evaluation in flight and keeps the best parameters so
far (written to calibration.h5 and fitted.toml, then exit 130 / 143); a non-finite loss
or gradient stops with SimulationError naming the step and the parameter values (exit 3).
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import time

import h5py
import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..cfd.projection import GasParams, gas_time_step
from ..config import Config, loads, replace, to_dict, to_toml
from ..config.schema import POROSITY_KNOBS
from ..config.tomlfile import toml_string, toml_value
from ..errors import ConfigError, SimulationError
from ..io import checkpoint as ckpt
from ..io.atomic import atomic_path
from ..io.calibration import PER_PARAMETER, write_calibration
from ..io.results import read_results
from ..scene.gas import PACKED_POROSITY, grid_from_config
from ..scene.sizes import sphere_diameter
from ..coupling.mapping import EPS_MIN
from .base import Briefing, Job
from .calibration_fit import (BedModel, ModelSettings, Objective, UmfTarget,
                              describe_combination, gauss_newton, make_steps,
                              packing_covariance, parameter_space)

CALIBRATION = "calibration.h5"
FITTED = "fitted.toml"
FIGURE = "calibration.png"
BED = "bed.h5"                # the bed a calibration deposited (calibration.bed = "deposit")
BEDS = "beds"                 # the folder of the beds it deposited when calibration.beds > 1
VISCOUS_NUMBER = 0.5          # of the gas steps towards the steady state (stable to 0.6)


def default_steady_tolerance(precision: str) -> float:
    """calibration.steady_tolerance = 0: 1e-7 in float64, 1e-4 in float32 (whose pressure
    solver stops at 1e-5)."""
    return 1e-7 if precision == "float64" else 1e-4


# --------------------------------------------------------------------------------------------
# target data
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class TargetData:
    """Superficial velocities U (m/s), the bed's pressure drop (Pa), its uncertainty (Pa,
    None = not given) and where they came from."""

    U: np.ndarray
    pressure_drop: np.ndarray
    uncertainty: np.ndarray | None
    source: str

    @property
    def raw_weight(self) -> np.ndarray:
        """w_i: (D_i / sigma_i)^2 with uncertainties (chi^2 of the pressure drops), else 1."""
        if self.uncertainty is None:
            return np.ones_like(self.U)
        return (self.pressure_drop / self.uncertainty) ** 2


PRESSURE_COLUMNS = {"plenum": "pressure_drop_plenum", "face": "pressure_drop_face"}
"""Columns that name which pressure drop they hold (a fluidization's results.h5 holds
``pressure_drop_plenum`` and, for the face, ``pressure_drop``)."""
DATA_COLUMNS = ("U", "pressure_drop", "uncertainty") + tuple(PRESSURE_COLUMNS.values())
"""The columns (datasets) of a data file that a calibration reads (docs/calibration.md)."""
_UNCERTAINTY_LIKE = re.compile(r"sigma|uncert|err|std|stdev|deviation|^s$|^sd$|^se$|^ci$|\u00b1",
                               re.IGNORECASE)


def _looks_like_uncertainty(name: str) -> bool:
    """Whether a column name not among DATA_COLUMNS reads as an uncertainty (sigma, std,
    err, ...): such a column is refused, never silently dropped."""
    return name not in DATA_COLUMNS and bool(_UNCERTAINTY_LIKE.search(name))


def _refuse_unread_columns(path: str, found: list, unread: list, where: str = "") -> None:
    """ConfigError naming the columns found when ``unread`` (columns the fit would not
    read) is not empty."""
    if not unread:
        return
    hint = [c for c in unread if _looks_like_uncertainty(c)]
    say = (f"; {', '.join(hint)} looks like an uncertainty: name it 'uncertainty' (one "
           "standard deviation of pressure_drop, Pa)" if hint else
           "; remove it or rename it to a documented column")
    raise ConfigError("calibration.data", f"{path}{where} has the column(s) "
                      f"{', '.join(unread)}, which a calibration does not read (columns "
                      f"found: {', '.join(found)}; read: U, pressure_drop or "
                      f"{' / '.join(PRESSURE_COLUMNS.values())}, optional uncertainty){say}")


def _read_csv(path: str) -> dict:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
    except OSError as e:
        raise ConfigError("calibration.data", f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError("calibration.data", f"{path} is not UTF-8 text (byte {e.start} is "
                          f"0x{e.object[e.start]:02x}); a data file is CSV in UTF-8 or "
                          "HDF5") from None
    except csv.Error as e:
        raise ConfigError("calibration.data", f"{path} is not CSV ({e})") from None
    if not rows:
        raise ConfigError("calibration.data", f"{path} is empty")
    if len(rows) < 2:
        raise ConfigError("calibration.data", f"{path} has a header line but no data rows")
    header = [h.strip() for h in rows[0]]
    # a CSV is made for the fit: every column is one it reads, so a misnamed uncertainty
    # (sigma, std, ...) is refused instead of dropped
    _refuse_unread_columns(path, header, [h for h in header if h not in DATA_COLUMNS])
    try:
        cols = {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(header)}
    except (ValueError, IndexError):
        raise ConfigError("calibration.data", f"{path}: every row after the header "
                          f"({', '.join(header)}) must hold {len(header)} numbers") from None
    return cols


def _read_hdf5(path: str) -> dict:
    """The columns of an HDF5 data file (root or /summary), with "results" = True where the
    group is a fluidization's /summary (it holds pressure_drop_plenum: then pressure_drop
    is the inlet face's) and the ``pressure`` attribute of a pressure_drop dataset."""
    names = DATA_COLUMNS
    try:
        with h5py.File(path, "r") as f:
            for where in ("/", "/summary"):
                g = f[where] if where in f else None
                if g is not None and "U" in g and ("pressure_drop" in g or any(
                        c in g for c in PRESSURE_COLUMNS.values())):
                    # a fluidization's /summary holds many datasets (pressure_drop_std is a
                    # hold's fluctuation, not an uncertainty: docs/calibration.md); any other
                    # file's uncertainty-like dataset not named "uncertainty" is refused
                    if not (where == "/summary" and PRESSURE_COLUMNS["plenum"] in g):
                        found = [k for k in g if isinstance(g[k], h5py.Dataset)]
                        _refuse_unread_columns(path, found, [k for k in found
                                                             if _looks_like_uncertainty(k)],
                                               f":{where.rstrip('/') or '/'}")
                    cols = {k: _hdf5_column(g, k, path) for k in names if k in g}
                    cols["_where"] = where.rstrip("/")
                    if "pressure_drop" in g and "pressure" in g["pressure_drop"].attrs:
                        a = g["pressure_drop"].attrs["pressure"]
                        cols["_attr"] = a.decode() if isinstance(a, bytes) else str(a)
                    return cols
    except OSError as e:
        raise ConfigError("calibration.data", f"{path} is not a readable HDF5 file ({e})") from None
    raise ConfigError("calibration.data", f"{path} has no datasets U and pressure_drop (at the "
                      "root or in /summary)")


def _hdf5_column(g, name: str, path: str) -> np.ndarray:
    """Dataset ``name`` of group ``g``: a 1-D array of numbers, else ConfigError naming it."""
    where = f"{path}:{g.name.rstrip('/')}/{name}"
    obj = g[name]
    if not isinstance(obj, h5py.Dataset):
        raise ConfigError("calibration.data", f"{where} must be a dataset of numbers, one per "
                          "point; it is a group")
    a = np.asarray(obj[()])
    if a.dtype.kind not in "iuf":
        raise ConfigError("calibration.data", f"{where} must hold numbers, got {a.dtype}")
    if a.ndim != 1:
        raise ConfigError("calibration.data", f"{where} must be 1-D (one value per point), "
                          f"got shape {a.shape}")
    return a.astype(float)


def _pressure_column(cols: dict, path: str, pressure: str) -> str:
    """The column of ``cols`` that holds the ``pressure`` ("plenum" | "face") pressure drop:
    pressure_drop_plenum / pressure_drop_face where present; in a fluidization's results
    (pressure_drop_plenum beside pressure_drop) pressure_drop is the face's; elsewhere
    pressure_drop is the one calibration.pressure names (an HDF5 ``pressure`` attribute on
    it must agree). ConfigError naming calibration.pressure when the file holds the other."""
    want = PRESSURE_COLUMNS[pressure]
    if want in cols:
        return want
    other = "face" if pressure == "plenum" else "plenum"
    results = "pressure_drop" in cols and PRESSURE_COLUMNS["plenum"] in cols
    held = ("face" if results else cols.get("_attr")) if "pressure_drop" in cols else other
    if held in (None, pressure):
        return "pressure_drop"
    found = ", ".join(k for k in cols if not k.startswith("_"))
    raise ConfigError("calibration.pressure", f"is {pressure!r}, but {path} holds the {held} "
                      f"pressure drop (columns {found}): set calibration.pressure = {held!r} "
                      "if that is what the data are")


def load_target_data(cal) -> TargetData:
    """The target points of [calibration] (inline, CSV or HDF5), those above max_velocity
    left out; ConfigError (one line) for anything unusable."""
    if cal.data:
        path = cal.data
        if not os.path.isfile(path):
            raise ConfigError("calibration.data", f"file not found: {path}")
        with open(path, "rb") as f:
            is_hdf5 = f.read(8) == b"\x89HDF\r\n\x1a\n"
        cols = _read_hdf5(path) if is_hdf5 else _read_csv(path)
        missing = [k for k in ("U",) if k not in cols] + (
            [] if any(k in cols for k in ("pressure_drop",) + tuple(PRESSURE_COLUMNS.values()))
            else ["pressure_drop"])
        if missing:
            raise ConfigError("calibration.data", f"{path} lacks the column(s) "
                              f"{', '.join(missing)} (has {', '.join(cols)})")
        column = _pressure_column(cols, path, cal.pressure)
        U, dp, sigma = cols["U"], cols[column], cols.get("uncertainty")
        if len(dp) != len(U):
            raise ConfigError("calibration.data", f"{path}: {column} has {len(dp)} values for "
                              f"{len(U)} U; give one per point")
        where = f"{cols['_where']}/{column}" if "_where" in cols else f"column {column}"
        source = f"{path} ({where}: the {cal.pressure} pressure drop)"
    else:
        if not cal.velocities:
            raise ConfigError("calibration.velocities", "no target data: give "
                              "calibration.velocities and calibration.pressure_drop, or "
                              "calibration.data")
        U, dp = np.array(cal.velocities), np.array(cal.pressure_drop)
        sigma = np.array(cal.uncertainty) if cal.uncertainty else None
        source = f"inline (the {cal.pressure} pressure drop)"
    key = "calibration.data" if cal.data else "calibration.pressure_drop"
    if sigma is not None and len(sigma) != len(U):
        raise ConfigError(key, f"{len(sigma)} uncertainties for {len(U)} points")
    keep = U <= cal.max_velocity if cal.max_velocity > 0 else np.ones(len(U), bool)
    U, dp = U[keep], dp[keep]
    sigma = None if sigma is None else sigma[keep]
    if not len(U):
        raise ConfigError("calibration.max_velocity", f"leaves no target point (all U > "
                          f"{cal.max_velocity:g} m/s)")
    for name, v in (("U", U), ("pressure_drop", dp)) + ((("uncertainty", sigma),)
                                                       if sigma is not None else ()):
        if not np.all(np.isfinite(v) & (v > 0)):
            raise ConfigError(key, f"every {name} must be finite and > 0 (the loss is a "
                              f"relative error), got {list(map(float, v))}")
    return TargetData(U=U, pressure_drop=dp, uncertainty=sigma, source=source)


# --------------------------------------------------------------------------------------------
# the frozen bed
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FrozenBed:
    """Sphere centres [N, 3] (m), radius (m) and where the bed came from."""

    x: np.ndarray
    radius: float
    source: str


def _check_bed_box(cfg: Config, path: str, box, diameter: float) -> None:
    size = np.asarray(cfg.domain.size, float)
    # float32's precision: a float32 run stores its box and radius in float32
    if not np.allclose(np.asarray(box, float), size, rtol=1e-6, atol=0.0):
        raise ConfigError("calibration.bed", f"{path} holds a bed in a box "
                          f"{list(map(float, box))} m, the config's domain.size is "
                          f"{list(size)} m: calibrate with the config the bed was made with")
    d = sphere_diameter(cfg)
    if not math.isclose(diameter, d, rel_tol=1e-6):
        raise ConfigError("calibration.bed", f"{path} holds spheres of {diameter:.6g} m, the "
                          f"config's are {d:.6g} m: calibrate with the config the bed was "
                          "made with")


def _checkpoint_positions(path: str, root: str, missing: str | None = None) -> np.ndarray:
    """The sphere centres stored under ``root`` of a checkpoint: a run's one member
    (``root[0]``, as jobs store them) or a plain state; the float32 low words added.
    ``missing``: the message where nothing is stored there (default: a generic one)."""
    leaves = {p for p, _, _ in ckpt.checkpoint_leaves(path)}
    if f"{root}[1].spheres.x" in leaves:
        raise ConfigError("calibration.bed", f"{path} holds the beds of an ensemble's members: "
                          "give one member's bed (a results.h5 or bed.h5) instead")
    for base in (f"{root}[0].spheres", f"{root}.spheres"):
        if f"{base}.x" in leaves:
            x = np.asarray(ckpt.read_checkpoint_leaf(path, f"{base}.x"), float)
            if f"{base}.x_lo" in leaves:
                x = x + np.asarray(ckpt.read_checkpoint_leaf(path, f"{base}.x_lo"), float)
            return x
    raise ConfigError("calibration.bed", missing or f"{path} holds no bed under {root}: "
                      "give a results.h5 or bed.h5")


def bed_from_file(cfg: Config, path: str) -> FrozenBed:
    """The packed bed of a results.h5 (its last deposition snapshot, else its last
    fluidization snapshot) or of a checkpoint.h5 (the deposited bed of a sweep, or the
    state of a finished deposition)."""
    if not os.path.isfile(path):
        raise ConfigError("calibration.bed", f"file not found: {path} (or use \"deposit\")")
    try:
        with h5py.File(path, "r") as f:
            is_checkpoint = f.attrs.get("format") == ckpt.FORMAT
    except OSError as e:
        raise ConfigError("calibration.bed", f"{path} is not a readable HDF5 file ({e})") from None
    if is_checkpoint:
        try:
            meta = ckpt.read_checkpoint_meta(path)
            stored = loads(meta["config"])
            dep = meta.get("deposition")
            dep = dep[0] if isinstance(dep, list) and len(dep) == 1 else dep
            missing = None
            if meta.get("stage") == "sweep":
                which, root = "deposited bed", "['deposited']"
                missing = (f"{path} holds no deposited bed (a hold checkpoint of an ascending "
                           "sweep, or a run resumed from one): give the results.h5 or "
                           "checkpoint.h5 of the run that deposited it, or \"deposit\"")
            elif meta.get("job") == "deposition" and isinstance(dep, dict) \
                    and dep["stage"] >= 10 ** 6:
                which, root = "final state", "['state']"
            elif isinstance(dep, list):
                raise ConfigError("calibration.bed", f"{path} holds the beds of an ensemble of "
                                  f"{len(dep)} members: give one member's results.h5 instead")
            else:
                raise ConfigError("calibration.bed", f"{path} holds a deposition that has not "
                                  "finished (continue it with fibrejax run --resume)")
            x = _checkpoint_positions(path, root, missing)
        except ckpt.CheckpointError as e:
            raise ConfigError("calibration.bed", str(e)) from None
        d = sphere_diameter(stored)
        _check_bed_box(cfg, path, stored.domain.size, d)
        return FrozenBed(x=np.asarray(x, float).reshape(-1, 3), radius=d / 2,
                         source=f"{path} ({which} of the {meta['job']} checkpoint)")
    try:
        res = read_results(path)
    except ValueError as e:
        raise ConfigError("calibration.bed", str(e)) from None
    snaps = res["particles"]
    for phase in ("deposition", "fluidization"):
        picked = [s for s in snaps if s["attrs"].get("phase") == phase]
        if picked:
            snap = picked[-1]
            break
    else:
        raise ConfigError("calibration.bed", f"{path} holds no particle snapshot")
    r = np.asarray(snap["radius"], float)
    _check_bed_box(cfg, path, res["attrs"]["box"], 2 * float(r[0]))
    a = snap["attrs"]
    return FrozenBed(x=np.asarray(snap["position"], float), radius=float(r[0]),
                     source=f"{path} ({a['phase']} snapshot at t = {float(a['time']):.4g} s, "
                            f"U = {float(a['U']):.4g} m/s)")


# --------------------------------------------------------------------------------------------
# the set-up: everything a fit needs, built from the config (also for notebooks, benchmarks)
# --------------------------------------------------------------------------------------------
def check_calibration(cfg: Config) -> None:
    """Every static check of a calibration before anything is written (ConfigError)."""
    cal = cfg.calibration
    parameter_space(cfg)
    umf_target(cfg, load_target_data(cal), 1, None)
    for path in cal.bed_files:
        if not os.path.isfile(path):
            raise ConfigError("calibration.bed_files", f"file not found: {path}")
    if not cal.bed_files and cal.bed == "deposit":
        from ..scene.build import check_scene
        check_scene(cfg)
    elif not cal.bed_files and not os.path.isfile(cal.bed):
        raise ConfigError("calibration.bed", f"file not found: {cal.bed} (or use "
                          "\"deposit\")")
    grid_from_config(cfg, sphere_diameter(cfg))


def beds_from_files(cfg: Config, paths) -> list[FrozenBed]:
    """The frozen beds of ``calibration.bed_files`` (:func:`bed_from_file` each); beds fitted
    together are one program, so they must hold as many spheres (ConfigError naming them)."""
    beds = [bed_from_file(cfg, p) for p in paths]
    counts = [b.x.shape[0] for b in beds]
    if len(set(counts)) > 1:
        raise ConfigError("calibration.bed_files", f"the beds hold {counts} spheres; beds "
                          "fitted together must hold as many (deposit them with one config "
                          "and other seeds)")
    return beds


def umf_target(cfg: Config, data: TargetData, n_spheres: int, dt_of) -> UmfTarget | None:
    """The measured U_mf of [calibration] as a fit target (None when not given): W the
    buoyant weight per area of the bed (:func:`fibrejax.analysis.bed_weight_per_area` of
    its n_spheres spheres of the config's mass, the definition the fluidization job uses),
    the loss weight (umf / sigma)^2 over the sum of all points' (D_i / sigma_i)^2 and it."""
    cal = cfg.calibration
    if not cal.umf > 0:
        return None
    if data.uncertainty is None:
        raise ConfigError("calibration.umf", "a joint fit of the pressure drops and U_mf "
                          "weighs each by its own uncertainty: give the pressure drops' too "
                          "(calibration.uncertainty, or an uncertainty column in "
                          "calibration.data)")
    from ..scene.build import params_from_config
    Lx, _, Lz = cfg.domain.size
    W = float(analysis.bed_weight_per_area(n_spheres, float(params_from_config(cfg).sphere_mass),
                                           cfg.domain.gravity, Lx * Lz, rho_g=cfg.gas.rho_g,
                                           rho_f=cfg.material.rho))
    w_u = (cal.umf / cal.umf_uncertainty) ** 2
    total = float(np.sum(data.raw_weight)) + w_u
    rtol = cal.steady_tolerance or default_steady_tolerance(cfg.fidelity.precision)
    eps = float(np.finfo(np.dtype(jnp.result_type(float))).eps)
    return UmfTarget(value=cal.umf, sigma=cal.umf_uncertainty, weight_per_area=W,
                     weight=w_u / total, tolerance=max(1e-3 * rtol, 1000 * eps), dt_of=dt_of)


class CalibrationSetup:
    """The objective of a config's calibration for a given bed, or several (a list of
    :class:`FrozenBed` with as many spheres each: the model then holds their centres as
    [B, N, 3], fibrejax.jobs.calibration_fit): grid, gas steps per U, model arrays,
    fitted parameters, the U_mf target. ``bed`` is the first bed, ``beds`` all of them."""

    def __init__(self, cfg: Config, bed, data: TargetData | None = None):
        self.beds = list(bed) if isinstance(bed, (list, tuple)) else [bed]
        self.cfg, self.bed = cfg, self.beds[0]
        bed = self.bed
        self.data = load_target_data(cfg.calibration) if data is None else data
        self.space = parameter_space(cfg)
        cal, gas = cfg.calibration, cfg.gas
        self.grid = grid_from_config(cfg, 2 * bed.radius)
        gp = GasParams.create(rho_g=gas.rho_g, mu_g=gas.mu_g,
                              gravity=(0.0, -cfg.domain.gravity, 0.0))

        def dt_of(U):
            """The gas step (s) at each U (m/s): the stable step of the steady iteration."""
            return np.array([float(gas_time_step(self.grid, gp, u / PACKED_POROSITY,
                                                 cfl=cal.cfl, viscous_number=VISCOUS_NUMBER))
                             for u in np.ravel(U)]).reshape(np.shape(U))

        self.dt = dt_of(np.asarray(self.data.U, float))
        self.steady_tolerance = (cal.steady_tolerance
                                 or default_steady_tolerance(cfg.fidelity.precision))
        self.settings = ModelSettings(grid=self.grid, law=cfg.drag.law, kernel=gas.kernel,
                                      eps_min=EPS_MIN, rtol=self.steady_tolerance,
                                      max_steps=cal.max_gas_steps, pressure_tol=None,
                                      pressure=cal.pressure)
        Ly = cfg.domain.size[1]
        self.head = float(analysis.gas_hydrostatic_head(gas.rho_g, cfg.domain.gravity, Ly))
        w = self.data.raw_weight
        f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))
        x = (bed.x if len(self.beds) == 1 else np.stack([b.x for b in self.beds]))
        self.umf = umf_target(cfg, self.data, int(bed.x.shape[0]), dt_of)
        # the loss's weights sum to 1 over every point: the pressure drops and U_mf
        total = float(np.sum(w)) + ((cal.umf / cal.umf_uncertainty) ** 2 if self.umf else 0.0)
        self.model = BedModel(x=f(x), radius=f(bed.radius), rho_g=gp.rho_g, mu_g=gp.mu_g,
                              gravity=gp.gravity, U=f(self.data.U), dt=f(self.dt),
                              head=f(self.head), data=f(self.data.pressure_drop),
                              weight=f(w / total))
        self.objective = Objective(self.settings, self.model, self.space, self.umf)
        Lx, _, Lz = cfg.domain.size
        heights, porosities = [], []
        for b in self.beds:
            xb = b.x.reshape(-1, 1, 3)
            heights.append(float(analysis.bed_height(xb)))
            porosities.append(float(analysis.bed_porosity(xb, b.radius, Lx * Lz, heights[-1])))
        self.bed_heights, self.bed_porosities = np.array(heights), np.array(porosities)
        self.bed_height, self.bed_porosity = heights[0], porosities[0]


# --------------------------------------------------------------------------------------------
# the job
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class FitHistory:
    """The accepted evaluations of a fit, in order (the first is the start)."""

    evaluations: list = dataclasses.field(default_factory=list)

    @property
    def best(self):
        return min(self.evaluations, key=lambda e: e.loss)


class CalibrationJob(Job):
    """Fit [calibration]'s parameters to a frozen bed's pressure drops (module docstring)."""

    name = "calibration"
    run_files = (CALIBRATION,)
    outputs = (CALIBRATION, FIGURE, FITTED, BED, BEDS)
    resumable = False
    command = "calibrate"
    kept_on_interrupt = ("calibration.h5 and fitted.toml hold the best parameters so far, if "
                         "the fit had started")

    @classmethod
    def check(cls, cfg: Config) -> Briefing:
        """The names of models (:func:`fibrejax.scene.names.check_names`), then
        :func:`check_calibration` (the scene only where the bed is deposited)."""
        from ..scene.names import check_names
        check_names(cfg)
        check_calibration(cfg)
        return Briefing()

    @staticmethod
    def summarize(res: dict) -> str:
        """What ``fibrejax analyze DIR`` prints of a calibration.h5 (:func:`calibration_summary`)."""
        return calibration_summary(_as_calibration(res))

    @staticmethod
    def plot(res: dict, out_dir: str) -> list[str]:
        """``fibrejax plot DIR``: calibration.png redrawn into ``out_dir``
        (:func:`fibrejax.plots.plot_calibration`)."""
        from ..plots import plot_calibration
        return [plot_calibration(_as_calibration(res), os.path.join(out_dir, FIGURE))]

    @staticmethod
    def inputs(cfg: Config) -> list[tuple[str, str]]:
        cal = cfg.calibration
        return ([("calibration.bed", cal.bed)] if cal.bed != "deposit" else []) + [
            ("calibration.bed_files", p) for p in cal.bed_files] + (
            [("calibration.data", cal.data)] if cal.data else [])

    def deposit(self) -> list[FrozenBed]:
        """The beds deposited from the config (the one deposition path, DepositionPhase):
        ``calibration.beds`` of them, from the seeds scene.seed, scene.seed + 1, ..., as one
        batched program (the members of an ensemble over scene.seed:
        :func:`fibrejax.jobs.ensemble.member_scenes`, one DEM step for all); each kept
        as a deposition's results file (a later calibration can read it): DIR/bed.h5 for
        one bed, DIR/beds/seed_<seed>.h5 for several. Public for notebooks and tests: a job
        made with a JobContext on an existing folder deposits without fitting."""
        from ..io.results import ResultsRecorder
        from ..runner import Ensemble
        from ..scene.build import build_scene
        from .deposition import Beds, DepositionPhase, static_attrs
        from .ensemble import member_scenes
        cfg, n = self.cfg, self.cfg.calibration.beds
        if n == 1:
            scenes = [build_scene(cfg)]
            beds = Beds.one(scenes[0])
            paths = [self.ctx.folder.file(BED)]
        else:
            seeds = [cfg.scene.seed + k for k in range(n)]
            cfgs = [replace(cfg, "scene.seed", s) for s in seeds]
            scenes, _ = member_scenes(cfgs, "scene.seed")
            beds = Beds(scenes=scenes, members=Ensemble(n),
                        labels=tuple(f"bed {k} (seed {s}): " for k, s in enumerate(seeds)))
            os.makedirs(self.ctx.folder.file(BEDS), exist_ok=True)
            paths = [os.path.join(self.ctx.folder.file(BEDS), f"seed_{s}.h5") for s in seeds]
        recorders = [ResultsRecorder() for _ in scenes]
        for rec, sc in zip(recorders, scenes):
            rec.set_attrs(static_attrs(sc.cfg, sc))
        done = DepositionPhase(self, scenes[0] if n == 1 else beds,
                               recorders[0] if n == 1 else recorders, lambda progress: None).run()
        done = [done] if n == 1 else done
        out = []
        for k, (bed, rec, path, sc) in enumerate(zip(done, recorders, paths, scenes)):
            rec.write(path, xdmf=False)
            if not bed.settled:
                self.ctx.say(f"calibration: the deposited bed {path} has not settled; it is "
                             "calibrated as it lies")
            out.append(FrozenBed(x=np.asarray(bed.state.spheres.x, float).reshape(-1, 3),
                                 radius=float(sc.params.radius),
                                 source=f"deposited from the config (seed {sc.cfg.scene.seed}, "
                                        f"{bed.steps} DEM steps, {bed.time:.4g} s), kept in "
                                        f"{path}"))
        return out

    def _beds(self) -> list[FrozenBed]:
        """The frozen beds of [calibration]: deposited, or read from calibration.bed_files or
        calibration.bed."""
        cal = self.cfg.calibration
        if cal.bed_files:
            return beds_from_files(self.cfg, cal.bed_files)
        if cal.bed == "deposit":
            return self.deposit()
        return [bed_from_file(self.cfg, cal.bed)]

    def run(self) -> dict:
        t0 = time.perf_counter()
        cfg, ctx = self.cfg, self.ctx
        check_calibration(cfg)
        setup = CalibrationSetup(cfg, self._beds())
        n, P = len(setup.data.U), len(setup.space.fitted)
        if n <= P:
            ctx.say(f"calibration: {n} target points for {P} parameters: the fit is not "
                    "determined (standard errors are not available)")
        history = FitHistory()
        status = "max steps"
        try:
            status = self._fit(setup, history)
        except KeyboardInterrupt:
            if history.evaluations:
                self._finish(setup, history, "interrupted", t0)
                ctx.say(f"interrupted; the best parameters so far are in "
                        f"{ctx.folder.file(CALIBRATION)} and {ctx.folder.file(FITTED)}")
            raise
        except SimulationError:
            if history.evaluations:
                self._finish(setup, history, "non-finite", t0)
            raise
        return self._finish(setup, history, status, t0)

    def _check(self, ev, k: int, setup: CalibrationSetup) -> None:
        """Stop on a non-finite loss or gradient, or a gas that did not reach steady state."""
        values = ", ".join(f"{n} = {v:.8g}" for n, v in setup.space.values(ev.theta_full).items())
        kept = (f"; the best parameters so far are in {self.ctx.folder.file(CALIBRATION)}"
                if k else "")
        if not ev.finite:
            what = "loss" if not np.isfinite(ev.loss) else "gradient"
            raise SimulationError(f"calibration step {k}: non-finite {what} (loss = "
                                  f"{ev.loss:.6g}) at {values}{kept}")
        if ev.umf is not None and not ev.umf.converged:
            raise SimulationError(f"calibration step {k}: the model's U_mf was not found: "
                                  f"{ev.umf.message} ({values}){kept}")
        if not np.all(ev.converged):
            ok = np.all(np.reshape(ev.converged, (-1, len(setup.data.U))), axis=0)
            U = [float(u) for u, fine in zip(setup.data.U, ok) if not fine]
            raise SimulationError(f"calibration step {k}: the gas did not reach its steady "
                                  f"state within calibration.max_gas_steps = "
                                  f"{setup.settings.max_steps} steps at U = {U} m/s ({values}): "
                                  f"raise calibration.max_gas_steps or calibration.cfl{kept}")

    def _fit(self, setup: CalibrationSetup, history: FitHistory) -> str:
        cal, ctx = self.cfg.calibration, self.ctx
        obj = setup.objective
        ev = obj(setup.space.z_of(setup.space.base))
        self._check(ev, 0, setup)
        history.evaluations.append(ev)
        stepper = make_steps(cal, ev.z)
        with ctx.meter.phase("calibration", total=cal.steps, unit="steps") as bar:
            bar.update(0, loss=ev.loss)
            for k in range(1, cal.steps + 1):
                if ctx.interrupt is not None:
                    ctx.interrupt.raise_if_set()
                new = stepper.step(ev, obj)
                if new is None:
                    return "converged (no step lowers the loss)"
                self._check(new, k, setup)
                history.evaluations.append(new)
                bar.update(k, loss=new.loss)
                if new.loss == 0.0:
                    return "converged (zero loss)"
                if 0.0 <= ev.loss - new.loss <= cal.tolerance * ev.loss:
                    return f"converged (relative decrease below {cal.tolerance:g})"
                ev = new
        return "max steps"

    # -- outputs -------------------------------------------------------------------------------
    def _finish(self, setup: CalibrationSetup, history: FitHistory, status: str, t0) -> dict:
        first, best = history.evaluations[0], history.best
        result = analyse(setup, first, best)
        result.update(status=status, steps=len(history.evaluations) - 1,
                      evaluations=setup.objective.calls, wall_seconds=time.perf_counter() - t0)
        folder = self.ctx.folder
        write_calibration(folder.file(CALIBRATION), *calibration_content(setup, history, result))
        write_fitted_toml(folder.file(FITTED), setup, best, result)
        from ..io.calibration import read_calibration
        from ..plots import plot_calibration
        plot_calibration(read_calibration(folder.file(CALIBRATION)), folder.file(FIGURE))
        if not self.ctx.quiet:
            print(calibration_table(setup, result))
            print(f"wall time {result['wall_seconds']:.1f} s; wrote {CALIBRATION}, {FITTED} and "
                  f"{FIGURE} in {folder.path}")
        return result


def joint_rows(data: TargetData, umf: UmfTarget | None, index, dp, J_beds, umf_U=None,
               umf_gradient=None):
    """The fit's rows, per bed: (Jacobian [B, m, P], data [m], raw weights [m], relative
    residuals [B, m]) from the pressure drops dp [B, n] (or [n]) and their Jacobians J_beds
    [B, n, P]; m = n target points, plus one for U_mf in a joint fit (``umf``): its row
    d U_mf / d theta (``umf_gradient`` [B, P_full], the fitted ``index`` taken), datum umf,
    weight (umf / sigma_umf)^2, residual (U_mf - umf) / umf (``umf_U`` [B]): the residual
    vector [(dp_i - D_i) / sigma_i ..., (U_mf - umf) / sigma_umf] of chi^2."""
    D, w = data.pressure_drop, data.raw_weight
    B = np.shape(J_beds)[0]
    rel = (np.reshape(dp, (B, -1)) - D) / D
    if umf is None:
        return J_beds, D, w, rel
    g = np.reshape(umf_gradient, (B, -1))[:, list(index)]
    Um = np.reshape(umf_U, (B,))
    return (np.concatenate([J_beds, g[:, None, :]], axis=1), np.append(D, umf.value),
            np.append(w, (umf.value / umf.sigma) ** 2),
            np.concatenate([rel, ((Um - umf.value) / umf.value)[:, None]], axis=1))


def analyse(setup: CalibrationSetup, first, best) -> dict:
    """Model curves, residuals and the Gauss-Newton analysis at the best parameters.

    On one bed the covariance is :func:`gauss_newton`'s. On several, the loss is their
    mean, and the analysis gives two: the pooled (packing-blind) one, :func:`gauss_newton`
    of the beds' mean model (mean Jacobian, mean residual: the noise of the data alone,
    what one bed would report), and beside it the packing's share from the between-bed
    scatter (:func:`fibrejax.jobs.calibration_fit.packing_covariance`), their sum
    ``covariance_total`` and ``standard_error_total``. In a joint fit to a measured U_mf
    its row is one more of every Jacobian (the implicit gradient of the model's U_mf)."""
    sp = setup.space
    J_beds = setup.objective.bed_jacobians(best.theta_full)
    umf_grad = best.umf.gradient if setup.umf is not None else None
    Jb, D, w, rel_b = joint_rows(setup.data, setup.umf, [p.index for p in sp.fitted], best.dp,
                                 J_beds, best.umf.U if setup.umf is not None else None,
                                 umf_grad)
    theta = np.array([best.theta_full[p.index] for p in sp.fitted])
    sigma_given = setup.data.uncertainty is not None
    gn = gauss_newton(Jb.mean(axis=0), D, w, rel_b.mean(axis=0), theta, sigma_given,
                      sp.fitted_names)
    B = len(setup.beds)
    gn.update(packing_covariance(Jb, D, w, rel_b, theta))     # NaN on one bed
    gn["covariance_total"] = gn["covariance"] + gn["covariance_packing"]
    gn["standard_error_total"] = np.sqrt(np.diag(gn["covariance_total"]))
    gn["n_beds"] = B
    if gn["weak_directions"]:
        gn["profile"] = loss_profile(setup, best.theta_full, gn)
    Dp = setup.data.pressure_drop
    mean = lambda ev: np.mean(np.reshape(ev.dp, (B, -1)), axis=0)
    rel_all = lambda ev: (np.reshape(ev.dp, (B, -1)) - Dp) / Dp
    out = dict(gn, theta_initial=np.array([first.theta_full[p.index] for p in sp.fitted]),
               theta_final=theta, loss_initial=first.loss, loss_final=best.loss,
               gradient_norm=float(np.max(np.abs(best.grad))) if len(best.grad) else 0.0,
               rms_relative_initial=float(np.sqrt(np.mean(rel_all(first) ** 2))),
               rms_relative_final=float(np.sqrt(np.mean(rel_all(best) ** 2))),
               model_initial=mean(first), model_final=mean(best),
               gas_steps_initial=np.max(np.reshape(first.steps, (B, -1)), axis=0),
               gas_steps_final=np.max(np.reshape(best.steps, (B, -1)), axis=0),
               model_final_beds=np.reshape(best.dp, (B, -1)))
    if setup.umf is not None:
        out.update(umf_initial=np.reshape(first.umf.U, (B,)), umf_final=np.reshape(best.umf.U, (B,)),
                   umf_gradient=np.reshape(umf_grad, (B, -1))[:, [p.index for p in sp.fitted]])
    return out


PROFILE_OFFSETS = np.linspace(-0.2, 0.2, 9)
"""Offsets t of the loss profile: relative changes of up to 20 % along a direction."""


def loss_profile(setup: CalibrationSetup, theta_full, gn: dict) -> dict:
    """The loss along the weakest and the strongest direction of the scaled Gauss-Newton
    matrix through the fit: L(theta_j = theta^_j + t a_j v_j) for t in PROFILE_OFFSETS
    (a_j the scales, v the unit eigenvector; t a relative change), 2 x 9 forward
    evaluations. Flat along the weakest: the data do not fix that combination. Points
    outside a parameter's bounds are NaN."""
    sp = setup.space
    out = {"offset": PROFILE_OFFSETS}
    for key, k in (("loss_weakest", 0), ("loss_strongest", -1)):
        v = gn["eigenvectors"][:, k] * gn["scales"]
        losses = []
        for t in PROFILE_OFFSETS:
            full = np.array(theta_full, float)
            for j, p in enumerate(sp.fitted):
                full[p.index] += t * v[j]
            inside = all(p.lower < full[p.index] < p.upper for p in sp.fitted)
            if not inside:
                losses.append(math.nan)
            elif setup.umf is None:
                losses.append(float(setup.objective._run(full, 1.0,
                                                         np.zeros(setup.objective.n))[1]))
            else:                   # the U_mf term too
                losses.append(setup.objective(sp.z_of(full)).loss)
        out[key] = np.array(losses)
    names = sp.fitted_names
    out["weakest"] = describe_combination(gn["eigenvectors"][:, 0], names)
    out["strongest"] = describe_combination(gn["eigenvectors"][:, -1], names)
    return out


def calibration_content(setup: CalibrationSetup, history: FitHistory, r: dict):
    """(root attributes, groups) of calibration.h5 (docs/calibration.md)."""
    names = list(setup.space.fitted_names)
    sp = setup.space
    evs = history.evaluations
    D, sigma = setup.data.pressure_drop, setup.data.uncertainty
    w = setup.data.raw_weight
    attrs = dict(job=CalibrationJob.name, config=to_toml(setup.cfg), status=r["status"],
                 optimizer=setup.cfg.calibration.optimizer,
                 pressure=setup.cfg.calibration.pressure,
                 steps=r["steps"], evaluations=r["evaluations"], loss_initial=r["loss_initial"],
                 loss_final=r["loss_final"], gradient_norm=r["gradient_norm"],
                 condition_number=r["condition_number"],
                 residual_variance=r["residual_variance"],
                 rms_relative_initial=r["rms_relative_initial"],
                 rms_relative_final=r["rms_relative_final"], drag_law=sp.law,
                 parameter_names=names, bed_source=setup.bed.source,
                 data_source=setup.data.source, n_spheres=int(setup.bed.x.shape[0]),
                 sphere_diameter=2 * setup.bed.radius, bed_height=setup.bed_height,
                 bed_porosity=setup.bed_porosity, gas_head=setup.head,
                 steady_tolerance=setup.steady_tolerance, grid_cells=np.asarray(setup.grid.shape),
                 wall_seconds=r["wall_seconds"], undetermined=r["undetermined"],
                 chi2=r["chi2"], dof=r["dof"], chi2_per_dof=r["chi2_per_dof"],
                 chi2_far=int(r["chi2_far"]), n_beds=int(r["n_beds"]),
                 packing_dof=int(r["packing_dof"]),
                 umf=setup.cfg.calibration.umf if setup.umf is not None else math.nan,
                 umf_uncertainty=(setup.cfg.calibration.umf_uncertainty
                                  if setup.umf is not None else math.nan))
    data = ({"U": setup.data.U, "pressure_drop": D,
             "uncertainty": sigma if sigma is not None else np.full_like(D, np.nan),
             "weight": w / np.sum(w), "model_initial": r["model_initial"],
             "model_final": r["model_final"],
             "relative_residual_initial": (r["model_initial"] - D) / D,
             "relative_residual_final": (r["model_final"] - D) / D,
             "gas_steps_initial": r["gas_steps_initial"], "gas_steps_final": r["gas_steps_final"],
             "dt_gas": setup.dt},
            dict(U="m/s", pressure_drop="Pa", uncertainty="Pa", weight="1", model_initial="Pa",
                 model_final="Pa", relative_residual_initial="1", relative_residual_final="1",
                 gas_steps_initial="1", gas_steps_final="1", dt_gas="s"), {})
    hist = ({"step": np.arange(len(evs)), "loss": np.array([e.loss for e in evs]),
             "gradient_norm": np.array([np.max(np.abs(e.grad)) for e in evs]),
             "parameters": np.array([[e.theta_full[p.index] for p in sp.fitted] for e in evs])},
            dict(step="1", loss="1", gradient_norm="1", parameters=PER_PARAMETER), {})
    par = ({"name": np.array(names), "unit": np.array([p.unit for p in sp.fitted]),
            "transform": np.array([p.transform for p in sp.fitted]),
            "initial": r["theta_initial"], "final": r["theta_final"],
            "standard_error": r["standard_error"],
            "standard_error_packing": r["standard_error_packing"],
            "standard_error_total": r["standard_error_total"],
            "determined": np.asarray(r["determined"], np.int8),
            "lower": np.array([p.lower for p in sp.fitted]),
            "upper": np.array([p.upper for p in sp.fitted])},
           dict(name="1", unit="1", transform="1", initial=PER_PARAMETER, final=PER_PARAMETER,
                standard_error=PER_PARAMETER, standard_error_packing=PER_PARAMETER,
                standard_error_total=PER_PARAMETER, determined="1", lower=PER_PARAMETER,
                upper=PER_PARAMETER), {})
    pcov = "parameter units, row x column"
    cov = ({k: r[k] for k in ("jacobian", "gauss_newton", "covariance", "correlation", "scales",
                               "eigenvalues", "eigenvectors", "combination_standard_error",
                               "covariance_packing", "covariance_one_bed", "covariance_beds",
                               "covariance_total")},
           dict(jacobian="Pa per parameter unit (columns: /parameters/unit); a U_mf row: m/s "
                "per parameter unit", gauss_newton="1 / (parameter units, row x column)",
                covariance=pcov, correlation="1",
                scales=PER_PARAMETER, eigenvalues="1", eigenvectors="1",
                combination_standard_error="1", covariance_packing=pcov,
                covariance_one_bed=pcov, covariance_beds=pcov, covariance_total=pcov),
           dict(condition_number=r["condition_number"],
                least_determined=describe_combination(r["eigenvectors"][:, 0], names)
                if names else "", weak_directions=r["weak_directions"],
                n_beds=int(r["n_beds"]), packing_dof=int(r["packing_dof"])))
    groups = {"data": data, "history": hist, "parameters": par, "covariance": cov}
    beds = ({"source": np.array([b.source for b in setup.beds]),
             "porosity": setup.bed_porosities, "height": setup.bed_heights,
             "model_final": r["model_final_beds"],
             "relative_residual_final": (r["model_final_beds"] - D) / D,
             "scores": r["scores"]},
            dict(source="1", porosity="1", height="m", model_final="Pa",
                 relative_residual_final="1",
                 scores="1 / (parameter units): J_b^T W (dp_b - D), per bed and parameter"), {})
    groups["beds"] = beds
    if setup.umf is not None:
        t = setup.umf
        groups["umf"] = ({"model_initial": r["umf_initial"], "model_final": r["umf_final"],
                          "gradient": r["umf_gradient"]},
                         dict(model_initial="m/s", model_final="m/s",
                              gradient="m/s per parameter unit (columns: /parameters/unit)"),
                         dict(measured=t.value, uncertainty=t.sigma,
                              weight_per_area=t.weight_per_area,
                              residual=float((np.mean(r["umf_final"]) - t.value) / t.sigma)))
    if "profile" in r:
        pr = r["profile"]
        groups["profile"] = ({k: pr[k] for k in ("offset", "loss_weakest", "loss_strongest")},
                             dict(offset="1", loss_weakest="1", loss_strongest="1"),
                             dict(weakest=pr["weakest"], strongest=pr["strongest"]))
    return attrs, groups


def fitted_config(setup: CalibrationSetup, best) -> Config:
    """The calibration's config with the fitted values in place (``drag.constants``, the
    [gas] porosity knobs), ``scene.job = "calibration"`` turned back to ``"auto"`` (so that
    ``fibrejax run`` runs the scene, not the fit again)."""
    from ..config import replace_keys
    cfg, sp = setup.cfg, setup.space
    values = dict(zip(sp.names, (float(v) for v in best.theta_full)))
    fitted = set(sp.fitted_names)
    constants = dict(cfg.drag.constants)
    constants.update({k: values[k] for k in sp.names[:sp.n_law] if k in fitted})
    keys = {"drag.constants": dict(sorted(constants.items()))}
    keys.update({f"gas.{k}": values[k] for k in POROSITY_KNOBS if k in fitted})
    if cfg.scene.job == CalibrationJob.name:
        keys["scene.job"] = "auto"
    return replace_keys(cfg, keys)


def write_fitted_toml(path: str, setup: CalibrationSetup, best, r: dict) -> None:
    """DIR/fitted.toml, written atomically: the fitted values as the config keys ``fibrejax
    run`` reads (``[drag] constants``, the [gas] porosity knobs), first, then the rest of
    the calibration's config (:func:`fitted_config`), so the file is a whole config that
    runs as it is (``fibrejax run DIR/fitted.toml``: the calibrated scene with the fitted
    constants). Values are printed with repr, so reading the file back gives the same floats."""
    cfg, sp = fitted_config(setup, best), setup.space
    fitted = set(sp.fitted_names)
    knobs = [k for k in POROSITY_KNOBS if k in fitted]
    lines = [f"# fitted by fibrejax calibrate ({r['status']}); loss {r['loss_initial']:.6g} -> "
             f"{r['loss_final']:.6g}, rms relative error {r['rms_relative_initial']:.4g} -> "
             f"{r['rms_relative_final']:.4g}",
             f"# bed: {setup.bed.source}", f"# data: {setup.data.source}",
             "# the fitted keys first ([drag] constants" + (", [gas] " + ", ".join(knobs)
                                                           if knobs else "")
             + "), then the rest of the calibration's config: `fibrejax run` runs this file as "
             "it is"]
    if r["undetermined"]:
        lines += [f"# NOT DETERMINED: {r['undetermined']}; the values below reproduce the data "
                  "but are one point of a valley of equally good ones"]
    table = to_dict(cfg)
    first = {"drag": table.pop("drag"), "gas": table.pop("gas")}
    for section, entries in list(first.items()) + list(table.items()):
        lines += [f"[{section}]"]
        if section == "drag":       # the fitted constants at the head of the file
            entries = dict(law=entries.pop("law"), constants=entries.pop("constants"), **entries)
        elif section == "gas":
            entries = dict({k: entries.pop(k) for k in knobs}, **entries)
        lines += [f"{k} = {toml_value(v)}" for k, v in entries.items()] + [""]
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write("\n".join(lines))


PRESSURE_WORDS = {"plenum": "a plenum below the distributor minus the outlet, what a rig's "
                            "manometer reads",
                  "face": "the inlet face minus the outlet"}


def beds_lines(n_beds: int, porosities, packing_dof: int) -> list[str]:
    """The table's line on the beds of a fit on several (none for one)."""
    if n_beds < 2:
        return []
    eps = np.asarray(porosities, float)
    return [f"  fitted on {n_beds} beds at once (porosity {np.min(eps):.4f}-{np.max(eps):.4f}, "
            f"eq 4.1): 'with packing' adds the between-bed scatter of the packing (sandwich "
            f"over the beds, {packing_dof} degrees of freedom; the data's bed one more draw) "
            "to the one-bed standard error of the data's noise"]


def parameter_rows(names, initial, final, se, determined, n_beds: int, se_total) -> list[str]:
    """The parameter rows of the printed tables: initial, fitted (in parentheses and starred
    where not determined), the one-bed standard error and, on several beds, the one with
    the packing's scatter."""
    head = f"  {'parameter':<20}{'initial':>12}{'fitted':>14}{'std error':>12}"
    rows = [head + (f"{'with packing':>14}" if n_beds > 1 else "")]
    for n, a, b, e, ok, et in zip(names, np.atleast_1d(initial), np.atleast_1d(final),
                                  np.atleast_1d(se), determined, np.atleast_1d(se_total)):
        fitted = f"{float(b):.8g}" if ok else f"({float(b):.6g})*"
        rows.append(f"  {n:<20}{float(a):>12.6g}{fitted:>14}{float(e):>12.3g}"
                    + (f"{float(et):>14.3g}" if n_beds > 1 else ""))
    return rows


def umf_line(measured: float, sigma: float, model, weight_per_area: float) -> str:
    """The table's line on the U_mf of a joint fit."""
    U = np.atleast_1d(np.asarray(model, float))
    shown = f"{np.mean(U):.5g} m/s" + (f" (mean of {len(U)} beds, {np.min(U):.5g}-"
                                         f"{np.max(U):.5g})" if len(U) > 1 else "")
    return (f"  U_mf: measured {measured:.5g} +- {sigma:.3g} m/s, model {shown} (where its "
            f"pressure drop reaches the buoyant weight per area, {weight_per_area:.4g} Pa); "
            f"residual {(np.mean(U) - measured) / sigma:+.2f} sigma")


def calibration_table(setup: CalibrationSetup, r: dict) -> str:
    """The printed summary: parameters, errors, loss, conditioning."""
    rows = [f"calibration: {r['status']}, {r['steps']} steps ({r['evaluations']} evaluations)",
            f"  loss {r['loss_initial']:.4g} -> {r['loss_final']:.4g}; rms relative error "
            f"{r['rms_relative_initial']:.4g} -> {r['rms_relative_final']:.4g}",
            f"  fitted to the {setup.cfg.calibration.pressure} pressure drop "
            f"({PRESSURE_WORDS[setup.cfg.calibration.pressure]}); data: {setup.data.source}",
            *beds_lines(r["n_beds"], setup.bed_porosities, r["packing_dof"])]
    rows += parameter_rows(setup.space.fitted_names, r["theta_initial"], r["theta_final"],
                           r["standard_error"], r["determined"], r["n_beds"],
                           r["standard_error_total"])
    if setup.umf is not None:
        rows.append(umf_line(setup.umf.value, setup.umf.sigma, r["umf_final"],
                             setup.umf.weight_per_area))
    names = setup.space.fitted_names
    if names:
        rows.append(f"  condition number of the scaled J^T W J: {r['condition_number']:.3g}; "
                    f"least determined: {describe_combination(r['eigenvectors'][:, 0], names)}")
    if r["undetermined"]:
        rows.append(f"  * NOT A RESULT: {r['undetermined']}. The values in parentheses are one "
                    "point of a valley of equally good fits (their standard errors say how "
                    "long it is)")
    if setup.data.uncertainty is not None:
        line = f"  chi^2 / dof = {r['chi2_per_dof']:.3g} ({r['dof']} degrees of freedom)"
        if r["chi2_far"]:
            line += (": FAR FROM 1: the model cannot fit the data within their uncertainties, "
                     "or the uncertainties are too small" if r["chi2_per_dof"] > 1 else
                     ": FAR FROM 1 (below): the uncertainties are too large, or the points "
                     "are not independent")
        rows.append(line)
    rows.append(f"  gas steps to steady state: {int(np.min(r['gas_steps_final']))}-"
                f"{int(np.max(r['gas_steps_final']))} per U")
    return "\n".join(rows)


def _as_calibration(res: dict) -> dict:
    """A calibration.h5 as :func:`fibrejax.io.results.read_results` gives it, in the form of
    :func:`fibrejax.io.calibration.read_calibration` (strings decoded)."""
    from ..io.calibration import _plain
    return {k: ({kk: _plain(vv) for kk, vv in v.items()} if isinstance(v, dict) and k != "units"
                else v) for k, v in res.items()}


def calibration_summary(cal: dict) -> str:
    """The summary of a calibration.h5 (:func:`fibrejax.io.calibration.read_calibration`):
    status, loss, which pressure was fitted, the parameters with their standard errors (in
    parentheses and starred where the data do not determine them), conditioning, chi^2 and
    the data points against the model; what ``fibrejax analyze DIR`` prints."""
    a, par, data = cal["attrs"], cal["parameters"], cal["data"]
    pressure = a.get("pressure", "face")
    rows = [f"calibration: {a['status']}, {int(a['steps'])} steps ({int(a['evaluations'])} "
            f"evaluations, {a['optimizer']}), {float(a['wall_seconds']):.1f} s",
            f"  loss {float(a['loss_initial']):.4g} -> {float(a['loss_final']):.4g}; rms relative "
            f"error {float(a['rms_relative_initial']):.4g} -> {float(a['rms_relative_final']):.4g}",
            f"  fitted to the {pressure} pressure drop ({PRESSURE_WORDS.get(pressure, '?')}); "
            f"data: {a['data_source']}",
            f"  bed: {a['bed_source']}; {int(a['n_spheres'])} spheres of "
            f"{1e3 * float(a['sphere_diameter']):.4g} mm, height {1e3 * float(a['bed_height']):.4g} "
            f"mm, porosity {float(a['bed_porosity']):.4f} (eq 4.1)",
            f"  drag law {a['drag_law']}"]
    names = list(par["name"])
    n_beds = int(a.get("n_beds", 1))
    if n_beds > 1:
        rows += beds_lines(n_beds, cal["beds"]["porosity"], int(a["packing_dof"]))
    determined = np.asarray(par.get("determined", np.ones(len(names))), int)
    rows += parameter_rows(names, par["initial"], par["final"], par["standard_error"],
                           determined, n_beds,
                           par.get("standard_error_total", np.full(len(names), math.nan)))
    if "umf" in cal:
        u = cal["umf"]["attrs"]
        rows.append(umf_line(float(u["measured"]), float(u["uncertainty"]),
                             cal["umf"]["model_final"], float(u["weight_per_area"])))
    if names:
        least = cal.get("covariance", {}).get("attrs", {}).get("least_determined", "")
        rows.append(f"  condition number of the scaled J^T W J: "
                    f"{float(a['condition_number']):.3g}; least determined: {least}")
    if a.get("undetermined"):
        rows.append(f"  * NOT A RESULT: {a['undetermined']}. The values in parentheses are one "
                    "point of a valley of equally good fits (their standard errors say how "
                    "long it is)")
    if np.isfinite(float(a.get("chi2_per_dof", math.nan))):
        line = f"  chi^2 / dof = {float(a['chi2_per_dof']):.3g} ({int(a['dof'])} degrees of freedom)"
        if int(a.get("chi2_far", 0)):
            line += ": FAR FROM 1" + (" (above: the model cannot fit the data within their "
                                      "uncertainties, or they are too small)"
                                      if float(a["chi2_per_dof"]) > 1 else
                                      " (below: the uncertainties are too large, or the points "
                                      "are not independent)")
        rows.append(line)
    rows.append(f"  {'U (m/s)':>10}{'data (Pa)':>12}{'sigma (Pa)':>12}{'model (Pa)':>12}"
                f"{'rel. residual':>15}")
    for u, d, s, m, r in zip(data["U"], data["pressure_drop"], data["uncertainty"],
                             data["model_final"], data["relative_residual_final"]):
        sig = f"{float(s):>12.4g}" if np.isfinite(s) else f"{'-':>12}"
        rows.append(f"  {float(u):>10.4g}{float(d):>12.4g}{sig}{float(m):>12.4g}{float(r):>15.3e}")
    return "\n".join(rows)


__all__ = ["CALIBRATION", "FITTED", "FIGURE", "BED", "TargetData", "load_target_data",
           "FrozenBed", "bed_from_file", "check_calibration", "CalibrationSetup",
           "CalibrationJob", "analyse", "calibration_content", "write_fitted_toml",
           "calibration_table", "calibration_summary", "fitted_config",
           "default_steady_tolerance", "DATA_COLUMNS", "BEDS", "beds_from_files", "umf_target",
           "joint_rows"]
