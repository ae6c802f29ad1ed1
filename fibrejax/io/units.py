"""What results.h5 holds, as tables: the units of every dataset and attribute, and the
per-sphere arrays of a particle snapshot (layout documented in docs/output.md; the
writer and reader are fibrejax.io.results)."""
from __future__ import annotations

import numpy as np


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
        energy_period="s", ergun_pressure_drop="Pa", t_start="s", t_end="s",
        outlet_fraction="1", wall_time="s", pressure_drop_plenum="Pa",
        pressure_drop_plenum_std="Pa",
        inlet_momentum_flux="Pa", bottom_wall_force="N", top_wall_force="N", wall_support="N",
        bed_momentum_rate="N", wall_support_fraction="1", budget_closure="1",
        budget_closure_storage="1", on_plateau="1"),
    "timeseries": dict(
        time="s", U="m/s", pressure_drop="Pa", bed_height="m", kinetic_energy="J",
        potential_energy="J", vertical_fraction="1", S_mean="1", fibre_height="m",
        at_outlet="1", pressure_drop_plenum="Pa", inlet_momentum_flux="Pa",
        bottom_wall_force="N", top_wall_force="N", bed_momentum="kg m/s", theta_fraction="1"),
    "deposition": dict(
        time="s", kinetic_energy="J", potential_energy="J", bond_elastic_energy="J",
        bed_height="m", rms_speed="m/s"),
    "particles": dict(
        position="m", velocity="m/s", angular_velocity="rad/s", radius="m", mass="kg",
        fibre_id="1", element="1", gas_force="N"),
    "gas": dict(porosity="1", pressure="Pa", velocity="m/s"),
    "orientation": dict(theta_pdf="1/deg", theta_edges="deg"),
    "forces": dict(Fgf_over_Gf="1"),
    # an ensemble's file (fibrejax.io.results.write_ensemble): one entry per member;
    # `values` takes the unit of the varied key (given by the writer)
    "ensemble": dict(failed="1", dt_dem_own="s", U_mf="m/s", dP_plateau="Pa", H_mf="m"),
}
ATTR_UNITS = {
    "/": dict(
        box="m", gravity="m/s^2", U_mf="m/s", dP_plateau="Pa", H_mf="m", plateau_deviation="1",
        bed_weight_per_area="Pa", porosity_initial="1", sphere_diameter="m", n_fibres="1",
        spheres_per_fibre="1", rho_g="kg/m^3", mu_g="Pa s", rho_f="kg/m^3", gas_head="Pa",
        dt_dem="s", dt_gas="s", n_sub="1", grid_cells="1", n_members="1",
        dt_dem_member="1", devices="1", lanes="1", records_from_hold="1"),
    "deposition": dict(porosity="1", bed_height="m", settled="1", simulated_time="s",
                       steps="1", rms_speed="m/s", wall_seconds="s"),
    "particles": dict(time="s", U="m/s", run_time="s"),
    "gas": dict(time="s", U="m/s", run_time="s", origin="m", spacing="m"),
}
