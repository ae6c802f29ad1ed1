"""What a velocity sweep shows: U_mf, the plateau, dP*, H/H_mf, the Ergun line, warnings.

Functions of the per-velocity summary columns of a results.h5 (host numpy, SI
units), so every number the fluidization job reports can be recomputed from the
saved file (docs/output.md).
"""
from __future__ import annotations

import math

import numpy as np

from .pressure import chain_sphericity, ergun_pressure_gradient, minimum_fluidization_velocity

# A fluidized small bed's pressure drop fluctuates by several percent around its weight
# (a few bubbles at a time); points within 10 % of the bed weight count as the plateau.
PLATEAU_TOL = 0.10


def find_umf(U, dp, W):
    """U_mf (m/s), plateau level (Pa) and a description of the method.

    The plateau points are those within PLATEAU_TOL of the buoyant bed weight per area W
    (Pa). The sweep is cut after its last plateau point (above it a small bed may slug or
    lift as a plug, and its mean drop falls below W), then U_mf is where an Ergun-shaped
    fit of the rising packed branch meets the plateau (minimum_fluidization_velocity).
    """
    U, dp = np.asarray(U, float), np.asarray(dp, float)
    on = np.abs(dp / W - 1.0) < PLATEAU_TOL
    if not on.any():
        return math.nan, W, (f"not found: no velocity has a pressure drop within "
                             f"{PLATEAU_TOL:.0%} of the bed weight {W:.4g} Pa")
    last = int(np.max(np.nonzero(on)[0]))
    plateau = float(np.mean(dp[on]))
    try:
        U_mf = float(minimum_fluidization_velocity(
            U[:last + 1], dp[:last + 1], reference=W, rel_tol=PLATEAU_TOL, min_plateau_points=1))
    except ValueError as e:
        return math.nan, plateau, f"not found: {e}"
    return U_mf, plateau, ("intersection of an Ergun-shaped (aU + bU^2) least-squares fit of the "
                           "rising packed branch with the bed weight; plateau = mean of the points "
                           f"within {PLATEAU_TOL:.0%} of the bed weight")


def packed_bed_ergun(U, porosity, bed_height, sphere_diameter, n_per_fibre, rho_g, mu_g):
    """Ergun's pressure drop (Pa) of the packed bed at its own porosity and height, per U.

    The particle is the fibre: its volume-equivalent diameter d_v = d_s n^(1/3) and the
    sphericity of a chain of n spheres (:func:`chain_sphericity`).
    """
    d_v = sphere_diameter * n_per_fibre ** (1.0 / 3.0)
    grad = ergun_pressure_gradient(np.asarray(U, float), porosity, d_v, rho_g, mu_g,
                                   chain_sphericity(n_per_fibre))
    return np.asarray(grad) * bed_height


def sweep_columns(summary: dict, *, U_mf: float, plateau: float, n_spheres: int,
                  sphere_diameter: float, area_xz: float, ergun) -> tuple[dict, float]:
    """The derived per-U columns and H_mf (m, the bed height interpolated at U_mf).

    Columns: dP* (eq: dp / plateau), H/H_mf, U/U_mf, the porosity at eq 4.1's height and
    the Ergun line (given). ``summary`` holds at least U, pressure_drop, bed_height.
    """
    U, H = np.asarray(summary["U"], float), np.asarray(summary["bed_height"], float)
    H_mf = float(np.interp(U_mf, U, H)) if math.isfinite(U_mf) else math.nan
    V_s = math.pi / 6.0 * sphere_diameter ** 3
    return dict(dP_star=np.asarray(summary["pressure_drop"], float) / plateau,
                H_over_Hmf=H / H_mf, U_over_Umf=U / U_mf,
                porosity=1.0 - n_spheres * V_s / (area_xz * H),
                ergun_pressure_drop=np.asarray(ergun, float)), H_mf


def outlet_warnings(U, outlet_fraction, bed_height, box_height) -> list[str]:
    """One sentence per velocity at which the bed reached the top of the box (the outlet).

    There the bed is pinned against the top wall or blown out of the model's box: its
    pressure drop and height are not those of a fluidized bed.
    """
    out = []
    for u, f, h in zip(np.asarray(U, float), np.asarray(outlet_fraction, float),
                       np.asarray(bed_height, float)):
        if f > 0 or h > box_height:
            out.append(f"U = {u:.4g} m/s: the bed reaches the outlet (spheres at the top of the "
                       f"box in {100 * f:.0f} % of the window's samples, eq 4.1 height "
                       f"{1e3 * h:.1f} mm of a {1e3 * box_height:.1f} mm box): the bed is "
                       "pinned at the top wall, so its pressure drop and height are not a "
                       "fluidized bed's; lower the velocity or use a taller box")
    return out
