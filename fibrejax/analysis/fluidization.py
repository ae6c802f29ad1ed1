"""What a velocity sweep shows: U_mf, the plateau, dP*, H/H_mf, the Ergun line, warnings.

Functions of the per-velocity summary columns of a results.h5 (host numpy, SI
units), so every number the fluidization job reports can be recomputed from the
saved file (docs/output.md).
"""
from __future__ import annotations

import math

import numpy as np

from .pressure import chain_sphericity, ergun_pressure_gradient, minimum_fluidization_velocity

# Fewest points a plateau must have: one point cannot tell a plateau from a curve that
# still rises at the end of the sweep.
MIN_PLATEAU_POINTS = 2


def plateau_points(U, dp, dp_std):
    """Which points of a dp(U) sweep form the fluidized plateau, from the data alone (mask).

    No bed weight is used. In the order of U:

    1. the peak is the largest mean dp, and its band is that hold's own fluctuation
       dp_std (the standard deviation of the pressure over the averaging window);
    2. the plateau starts at the first point that reaches the band, dp >= peak - std_peak
       (the points below rise along the packed branch);
    3. it goes on while each next point stays within its own hold's fluctuation of the
       plateau's running mean, dp_j >= mean(plateau so far) - std_j, and ends before the
       first point that falls further: a small bed that slugs or lifts as a plug rests on
       the distributor between slugs, and its mean drop falls below the plateau.

    A point's mean has a statistical error of about std / sqrt(independent samples), well
    inside the std it is compared with, so noise alone seldom ends a plateau. Limits: an
    overshoot peak at U_mf larger than the next point's fluctuation (a cohesive or
    interlocked packed bed) ends the plateau at the peak; with dp_std = 0 (exact data) the
    bands shrink to 1e-9 of the peak.

    Args:
      U, dp, dp_std: [N] velocities (m/s), window means (Pa) and their standard
        deviations (Pa, >= 0), finite, any order.
    Returns:
      boolean mask [N] in the input order.
    """
    U, dp, sd = (np.asarray(a, float) for a in (U, dp, dp_std))
    if not (U.ndim == 1 and U.shape == dp.shape == sd.shape):
        raise ValueError(f"U, dp and dp_std must be 1-D of one length, got {U.shape}, "
                         f"{dp.shape}, {sd.shape}")
    if U.size == 0 or not np.all(np.isfinite(U) & np.isfinite(dp) & np.isfinite(sd)):
        raise ValueError("U, dp and dp_std must be finite and not empty")
    if np.any(sd < 0):
        raise ValueError("dp_std must be >= 0 (Pa)")
    order = np.argsort(U, kind="stable")
    d, s = dp[order], np.maximum(sd[order], 1e-9 * np.max(np.abs(dp)))
    k = int(np.argmax(d))
    start = int(np.argmax(d >= d[k] - s[k]))
    on = [start]
    for j in range(start + 1, d.size):
        if d[j] < np.mean(d[on]) - s[j]:
            break
        on.append(j)
    mask = np.zeros(U.size, bool)
    mask[order[on]] = True
    return mask


def find_umf(U, dp, dp_std):
    """U_mf (m/s), plateau level (Pa), the plateau mask and a description of the method.

    The plateau points are :func:`plateau_points` (from the data alone; the bed weight is
    not used, so the plateau's difference from it is a result). U_mf is where an
    Ergun-shaped least-squares fit (a U + b U^2) of the rising packed branch below the
    plateau meets the plateau's mean (:func:`minimum_fluidization_velocity` given these
    plateau points). Non-finite rows (a failed member's) are left out. With fewer than
    MIN_PLATEAU_POINTS plateau points, or too few packed points, U_mf is NaN; the plateau
    is NaN when there is no plateau.
    """
    U, dp, sd = (np.asarray(a, float) for a in (U, dp, dp_std))
    ok = np.isfinite(U) & np.isfinite(dp) & np.isfinite(sd)
    mask = np.zeros(U.size, bool)
    if ok.sum() < 2:
        return math.nan, math.nan, mask, "not found: fewer than two finite points"
    sub = plateau_points(U[ok], dp[ok], sd[ok])
    mask[np.nonzero(ok)[0][sub]] = True
    if sub.sum() < MIN_PLATEAU_POINTS:
        return math.nan, math.nan, mask, (
            f"not found: the plateau has {int(sub.sum())} point(s), fewer than "
            f"{MIN_PLATEAU_POINTS} (the pressure drop still rises at the end of the sweep, or "
            "falls right after its peak); extend the sweep")
    plateau = float(np.mean(dp[mask]))
    try:
        U_mf = float(minimum_fluidization_velocity(U[ok], dp[ok], plateau_points=sub,
                                                   min_plateau_points=MIN_PLATEAU_POINTS))
    except ValueError as e:
        return math.nan, plateau, mask, f"not found: {e}"
    return U_mf, plateau, mask, (
        "intersection of an Ergun-shaped (aU + bU^2) least-squares fit of the rising packed "
        "branch with the plateau; plateau = mean of the points from the first one within the "
        "peak's fluctuation band up to the last one before a fall larger than its own "
        "fluctuation (analysis.fluidization.plateau_points; the bed weight is not used)")


def umf_weight_intersection(U, dp, weight_per_area: float) -> float:
    """U_mf (m/s) where an Ergun-shaped least-squares fit a U + b U^2 of the packed branch
    meets the bed weight per area W/A (Pa): the classic intersection of the packed line
    with the level a fluidized bed must carry. The packed branch is every point before the
    first peak (the first point followed by a lower one); one point gives the line a U.

    Unlike :func:`find_umf` it presumes the fluidized level (W/A) instead of measuring it,
    so it is defined for short or slugging sweeps whose plateau has too few points; NaN
    when no point precedes the peak or the fit never reaches W/A.
    """
    U, dp = np.asarray(U, float), np.asarray(dp, float)
    falls = np.nonzero(np.diff(dp) < 0)[0]
    k = int(falls[0]) if len(falls) else len(dp) - 1
    u, p = U[:k], dp[:k]
    if len(u) == 0:
        return math.nan
    if len(u) == 1:
        a, b = p[0] / u[0], 0.0
    else:
        a, b = np.linalg.lstsq(np.stack([u, u * u], axis=1), p, rcond=None)[0]
    if b == 0.0:
        return float(weight_per_area / a) if a > 0 else math.nan
    disc = a * a + 4.0 * b * weight_per_area
    root = (-a + math.sqrt(disc)) / (2.0 * b) if disc >= 0 else math.nan
    return float(root) if root > 0 else math.nan


def momentum_budget_columns(summary: dict, *, area: float, weight_per_area: float) -> dict:
    """Per-U closure of the vertical momentum budget of the gas and the bed (dict of [n_U]).

    Gas and spheres together, vertical, in the time mean over a hold's window
    (docs/analysis.md, "Momentum budget"):

        dP_plenum A + S = W_b + dP_bed/dt,

    dP_plenum A = dP_face A + rho_g U^2 sum (1/eps_in - 1) dA (the face pressure drop plus
    the excess momentum flux entering the bed, :func:`fibrejax.analysis.plenum_pressure_drop`;
    both with the gas head rho_g g L_y removed, which cancels the gas weight and leaves
    the spheres' buoyancy), S = -(F_bottom + F_top) the upward force of the walls on the
    bed (F: force of the spheres on a wall), W_b = ``weight_per_area`` A the buoyant bed
    weight and dP_bed/dt the rate of change of the bed's vertical momentum (the storage
    term). Left out: the gas's own momentum storage (rho_g/rho_f of the bed's) and the
    viscous normal stress on the inlet plane (mu dv/dy, ~1e-4 of W_b/A here).

    ``summary`` holds pressure_drop_plenum (Pa), wall_support (N) and bed_momentum_rate
    (N). Columns: wall_support_fraction = S / W_b; budget_closure = (dP_plenum A + S) / W_b
    - 1; budget_closure_storage = (dP_plenum A + S - dP_bed/dt) / W_b - 1. NaN where the
    wall forces are (a frozen bed, to which the budget does not apply).
    """
    W_b = weight_per_area * area
    dp = np.asarray(summary["pressure_drop_plenum"], float)
    S = np.asarray(summary["wall_support"], float)
    rate = np.asarray(summary["bed_momentum_rate"], float)
    lhs = dp * area + S
    return dict(wall_support_fraction=S / W_b, budget_closure=lhs / W_b - 1.0,
                budget_closure_storage=(lhs - rate) / W_b - 1.0)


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

    Columns: dP* (eq: dp / plateau, dp the plenum pressure drop ``pressure_drop_plenum``
    where the summary has it, else ``pressure_drop``), H/H_mf, U/U_mf, the porosity at
    eq 4.1's height and the Ergun line (given). ``summary`` holds at least U,
    pressure_drop, bed_height.
    """
    U, H = np.asarray(summary["U"], float), np.asarray(summary["bed_height"], float)
    H_mf = float(np.interp(U_mf, U, H)) if math.isfinite(U_mf) else math.nan
    V_s = math.pi / 6.0 * sphere_diameter ** 3
    dp = summary.get("pressure_drop_plenum", summary["pressure_drop"])
    return dict(dP_star=np.asarray(dp, float) / plateau,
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
