"""What a velocity sweep shows: U_mf, the plateau, dP*, H/H_mf, the Ergun line, warnings.

Functions of the per-velocity summary columns of a results.h5 (host numpy, SI
units), so every number the fluidization job reports can be recomputed from the
saved file (docs/output.md).
"""
from __future__ import annotations

import math

import numpy as np

from ._checks import check_positive, check_range
from .pressure import chain_sphericity, ergun_pressure_gradient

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


class BranchBendsOver(ValueError):
    """The packed branch's fit never reaches the plateau (its points bend over below it)."""


_FITS = {"ergun": 2, "linear": 1}
"""The packed-branch fits of :func:`minimum_fluidization_velocity`: name -> parameters."""


def minimum_fluidization_velocity(U, dp, dp_std, fit="ergun", packed_fraction=0.9,
                                  min_plateau_points=MIN_PLATEAU_POINTS, intercept=False,
                                  return_details=False):
    """Minimum fluidization velocity U_mf: where the packed branch meets the plateau (m/s).

    Method (fig 7a's construction):
      1. the plateau points are :func:`plateau_points` (the one plateau rule; from the
         data alone, no bed weight), the plateau level P their mean dp;
      2. packed-branch points: U below the lowest plateau velocity and
         dp < packed_fraction * P (clearly below the plateau, which keeps the
         rounded transition out of the fit), and only the leading run over which dp
         rises with U: a drop below an earlier point means the bed has already lifted
         (a slug in a small bed), not a packed bed;
      3. least-squares fit of the branch, through the origin unless
         ``intercept``: 'ergun' dp = a U + b U^2 (Ergun's shape at fixed
         porosity), 'linear' dp = a U (the viscous limit);
      4. U_mf = the smallest positive root of fit(U) = P.

    Failure modes (ValueError, saying what is needed): fewer than
    ``min_plateau_points`` plateau points (a sweep that still rises at its end);
    fewer packed points than fit parameters (add lower velocities or choose
    'linear'); a fit that never reaches P (BranchBendsOver). A bed that expands before
    U_mf (very flexible fibres, fig 20) bends its branch below Ergun's shape; the fit then
    follows the points on average and U_mf shifts accordingly, and where it bends over
    below P, :func:`plateau_onset_velocity` reads U_mf off the data instead. When the measured dp
    includes the gas column's hydrostatic head, subtract it from dp first (or pass
    intercept=True, which costs one more point).

    Accuracy: for points exactly on an Ergun-shaped branch and a flat plateau the
    result is exact. A branch point just below U_mf that reaches the peak's band
    (dp >= peak - std_peak) counts as plateau: with m such points among n_p true plateau
    points P falls by (P - their mean dp) m / (m + n_p) <= std_peak m / (m + n_p), and
    U_mf by that amount over the branch slope dp/dU at U_mf.

    Args:
      U, dp, dp_std: the sweep [N]: velocities (m/s), window means (Pa) and their
        standard deviations over the window (Pa, >= 0; 0 for exact data), any order.
      fit: 'ergun' or 'linear'.
      packed_fraction: in (0, 1]; packed points have dp < packed_fraction * P.
      min_plateau_points: fewest plateau points (int >= 1).
      intercept: add a constant term c to the fit.
      return_details: also return a dict with 'plateau', 'coefficients'
        (c, a[, b]), 'packed_mask', 'plateau_mask'.
    Returns:
      U_mf (m/s), or (U_mf, details).
    """
    if fit not in _FITS:
        raise ValueError(f"fit must be one of {tuple(_FITS)}, got {fit!r}")
    check_range("packed_fraction", packed_fraction, 0.0, 1.0, closed=True)
    check_positive("packed_fraction", packed_fraction)
    U, dp = (np.asarray(a, float) for a in (U, dp))
    pmask = plateau_points(U, dp, dp_std)
    if pmask.sum() < min_plateau_points:
        raise ValueError(f"needs at least {min_plateau_points} plateau points, got "
                         f"{int(pmask.sum())} (the pressure drop still rises at the end of "
                         "the sweep, or falls right after its peak); extend the sweep")
    P = float(np.mean(dp[pmask]))
    packed = (U < U[pmask].min()) & (dp < packed_fraction * P)
    order = np.argsort(U, kind="stable")
    rising = np.concatenate([[True], np.diff(dp[order]) > 0])
    lead = np.zeros(U.size, bool)
    lead[order] = np.cumprod(rising).astype(bool)     # the leading rising run only
    packed &= lead
    n_par = _FITS[fit] + int(bool(intercept))
    if packed.sum() < n_par:
        raise ValueError(
            f"minimum_fluidization_velocity with fit={fit!r}{' and intercept' if intercept else ''} "
            f"needs at least {n_par} packed-bed points (U below the plateau and dp < "
            f"packed_fraction * plateau = {packed_fraction * P:.4g} Pa); found {int(packed.sum())}. "
            f"Add velocities below U_mf" + (", or use fit='linear'" if fit == "ergun" else ""))
    Up, dpp = U[packed], dp[packed]
    cols = [Up] if fit == "linear" else [Up, Up ** 2]
    if intercept:
        cols = [np.ones_like(Up)] + cols
    A = np.stack(cols, axis=1)
    coef, _, rank, _ = np.linalg.lstsq(A, dpp, rcond=None)
    if rank < n_par:
        raise ValueError(
            f"the packed-bed points do not determine a {n_par}-parameter fit "
            f"(need {n_par} distinct velocities); add velocities below U_mf")
    c = float(coef[0]) if intercept else 0.0
    rest = coef[1:] if intercept else coef
    a = float(rest[0])
    b = float(rest[1]) if fit == "ergun" else 0.0
    # roots of b U^2 + a U + (c - P) = 0
    roots = np.roots([b, a, c - P]) if b != 0.0 else (
        np.array([(P - c) / a]) if a != 0.0 else np.array([]))
    roots = np.real(roots[np.abs(np.imag(roots)) <= 1e-12 * np.maximum(1.0, np.abs(roots))])
    roots = roots[roots > 0]
    if roots.size == 0:
        raise BranchBendsOver(
            f"the packed-branch fit (c, a, b) = ({c:.4g}, {a:.4g}, {b:.4g}) never reaches the "
            f"plateau {P:.4g} Pa at U > 0; the packed points do not rise towards the plateau")
    U_mf = float(roots.min())
    if return_details:
        details = {"plateau": P, "coefficients": (c, a) if fit == "linear" else (c, a, b),
                   "packed_mask": packed, "plateau_mask": pmask}
        return U_mf, details
    return U_mf


def plateau_onset_velocity(U, dp, plateau_mask) -> float:
    """Where the measured branch reaches the plateau (m/s), read off the data, not a fit.

    For a bed whose packed branch bends over below Ergun's shape and flattens onto the
    plateau (it expands before it fluidizes: the paper's most flexible fibres, section
    5.2, fig 20), the Ergun-shaped fit of :func:`minimum_fluidization_velocity` can stay
    below the plateau level P. Its construction then falls back to this one: between the
    last point before the plateau, (U_a, dp_a), and the plateau's first, (U_b, dp_b),

        U_mf = U_a + (U_b - U_a) (min(P, dp_b) - dp_a) / (dp_b - dp_a),

    the straight line between them at the plateau level (at the first plateau point where
    that one lies below P: the band of :func:`plateau_points` admits it). Its error is that
    of a chord: at most the spacing U_b - U_a, and U_a where dp_a >= P.

    Args:
      U, dp: the sweep [N] (m/s, Pa), finite where ``plateau_mask`` and below it.
      plateau_mask: [N] boolean, :func:`plateau_points`' mask (in the input order).
    Returns:
      U_mf (m/s); NaN when no point lies below the plateau's first velocity.
    """
    U, dp, on = np.asarray(U, float), np.asarray(dp, float), np.asarray(plateau_mask, bool)
    if not on.any():
        raise ValueError("plateau_mask marks no plateau point")
    P = float(np.mean(dp[on]))
    U_b = float(U[on].min())
    b = int(np.nonzero(on & (U == U_b))[0][0])
    before = np.nonzero((U < U_b) & np.isfinite(dp))[0]
    if before.size == 0:
        return math.nan
    a = int(before[np.argmax(U[before])])
    level = min(P, float(dp[b]))
    if dp[a] >= level:
        return float(U[a])
    return float(U[a] + (U_b - U[a]) * (level - dp[a]) / (dp[b] - dp[a]))


def find_umf(U, dp, dp_std):
    """U_mf (m/s), plateau level (Pa), the plateau mask and a description of the method.

    :func:`minimum_fluidization_velocity` over the finite rows (a failed member's are
    not): the plateau points are :func:`plateau_points` (from the data alone; the bed
    weight is not used, so the plateau's difference from it is a result), U_mf where an
    Ergun-shaped least-squares fit (a U + b U^2) of the rising packed branch below the
    plateau meets the plateau's mean. With fewer than MIN_PLATEAU_POINTS plateau points,
    or too few packed points, U_mf is NaN; the plateau is NaN when there is no plateau.
    Where that fit bends over below the plateau (BranchBendsOver), U_mf is
    :func:`plateau_onset_velocity`'s, and the description says so.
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
        U_mf = float(minimum_fluidization_velocity(U[ok], dp[ok], sd[ok]))
    except BranchBendsOver as e:
        return plateau_onset_velocity(U[ok], dp[ok], sub), plateau, mask, (
            f"where the measured branch reaches the plateau (analysis.fluidization."
            f"plateau_onset_velocity: the chord from the last point below the plateau to its "
            f"first, at the plateau's level), because the Ergun-shaped fit bends over below "
            f"it: {e} (a bed that expands before it fluidizes)")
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
