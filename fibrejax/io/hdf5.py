"""HDF5 output of runs (layout documented in docs/output.md)."""
from __future__ import annotations

import h5py
import numpy as np

from .atomic import atomic_path


def sphere_snapshot_arrays(state, params) -> dict:
    """Per-sphere arrays of a DEM state for output (flat [N, ...], SI units)."""
    x = np.asarray(state.spheres.x)
    F, n, _ = x.shape
    N = F * n
    return dict(
        position=x.reshape(N, 3),
        velocity=np.asarray(state.spheres.v).reshape(N, 3),
        angular_velocity=np.asarray(state.spheres.w).reshape(N, 3),
        radius=np.full(N, float(params.radius)),
        mass=np.full(N, float(params.sphere_mass)),
        fibre_id=np.repeat(np.arange(F, dtype=np.int64), n),
        element=np.tile(np.arange(n, dtype=np.int64), F),
    )


# --------------------------------------------------------------------------- units
# The one units table of results.h5 (docs/output.md).
# DATASET_UNITS[group][dataset] is written as the dataset's ``units`` attribute;
# ATTR_UNITS[group][attr] as a sibling attribute ``<attr>_units`` ("/" is the root).
# SI throughout, "1" for dimensionless; snapshot groups /particles/NNNNN and
# /gas/NNNNN are listed under "particles" and "gas".
DATASET_UNITS = {
    "summary": dict(
        U="m/s", pressure_drop="Pa", pressure_drop_std="Pa", dP_star="1", bed_height="m",
        H_over_Hmf="1", U_over_Umf="1", vertical_fraction="1", mixing_rate="%/s", S_mean="1",
        porosity="1", Fgf_over_Gf_mean="1", kinetic_energy="J", potential_energy="J",
        energy_period="s", ergun_pressure_drop="Pa", t_start="s", t_end="s"),
    "timeseries": dict(
        time="s", U="m/s", pressure_drop="Pa", bed_height="m", kinetic_energy="J",
        potential_energy="J", vertical_fraction="1", S_mean="1", fibre_height="m"),
    "deposition": dict(
        time="s", kinetic_energy="J", potential_energy="J", bond_elastic_energy="J"),
    "particles": dict(
        position="m", velocity="m/s", angular_velocity="rad/s", radius="m", mass="kg",
        fibre_id="1", element="1", gas_force="N"),
    "gas": dict(porosity="1", pressure="Pa", velocity="m/s"),
    "orientation": dict(theta_pdf="1/deg", theta_edges="deg"),
    "forces": dict(Fgf_over_Gf="1"),
}
ATTR_UNITS = {
    "/": dict(
        box="m", gravity="m/s^2", U_mf="m/s", dP_plateau="Pa", H_mf="m",
        bed_weight_per_area="Pa", porosity_initial="1", sphere_diameter="m", n_fibres="1",
        spheres_per_fibre="1", rho_g="kg/m^3", mu_g="Pa s", rho_f="kg/m^3", gas_head="Pa",
        dt_dem="s", dt_gas="s", n_sub="1", grid_cells="1"),
    "deposition": dict(porosity="1", bed_height="m", settled="1"),
    "particles": dict(time="s", U="m/s", run_time="s"),
    "gas": dict(time="s", U="m/s", run_time="s", origin="m", spacing="m"),
}
UNITS = DATASET_UNITS["particles"]


def write_snapshot_group(group: h5py.Group, state, params, time_s: float) -> None:
    """One particle snapshot as datasets of ``group`` with units attributes."""
    group.attrs["time"] = float(time_s)
    group.attrs["time_units"] = "s"
    for name, arr in sphere_snapshot_arrays(state, params).items():
        ds = group.create_dataset(name, data=arr)
        ds.attrs["units"] = UNITS[name]


def write_deposition(path: str, cfg_text: str, lengths, gravity, snapshots, times_s, series: dict,
                     summary: dict, params) -> None:
    """Write a dry-deposition result atomically: config, summary, time series, snapshots."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["config"] = cfg_text
            f.attrs["box"] = np.asarray(lengths, float)
            f.attrs["box_units"] = "m"
            f.attrs["gravity"] = np.asarray(gravity, float)
            f.attrs["gravity_units"] = "m/s^2"
            s = f.create_group("summary")
            for k, (v, unit) in summary.items():
                s.attrs[k] = v
                s.attrs[k + "_units"] = unit
            ts = f.create_group("timeseries")
            ts.create_dataset("time", data=np.asarray(times_s)).attrs["units"] = "s"
            for k, (arr, unit) in series.items():
                ts.create_dataset(k, data=np.asarray(arr)).attrs["units"] = unit
            snaps = f.create_group("particles")
            for i, (t, st) in enumerate(snapshots):
                write_snapshot_group(snaps.create_group(f"{i:05d}"), st, params, t)
