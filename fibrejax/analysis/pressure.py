"""Pressure drop, Ergun's law, the fluidized plateau and U_mf (sections 3, 4.1, 5.1).

The pressure drop dp is the gas pressure at the inlet minus that at the outlet
(section 3) as a function of the superficial gas velocity U. It rises along the
packed-bed (Ergun) branch, then stays on a plateau once the bed is fluidized.
Point-set functions (plateau, U_mf) take host arrays and return Python floats;
the closed-form laws are jax and can be traced.

What the plateau should equal: in steady fluidization the gas carries the bed,
so dp = W_bed/A (1 - rho_g/rho_f) + rho_g g L: the bed weight per area less its
buoyancy (:func:`bed_weight_per_area`) plus the hydrostatic head of the gas
column between inlet and outlet (:func:`gas_hydrostatic_head`) when the gas
momentum equation carries eps rho_g g (eq 2.15; fibrejax's does). For the AR = 6
case 10 (1728 x 6 spheres of 2.184 mm, A = 120 x 24 mm^2, L = 150 mm) these are
96.1 Pa and 1.8 Pa, so the gas head is not negligible against a few-% tolerance.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._checks import check_positive, check_range, is_concrete


def ergun_pressure_gradient(U, eps, d_p, rho_g, mu_g, sphericity=1.0):
    """Ergun (1952) packed-bed pressure gradient dp/L (Pa/m).

    dp/L = 150 mu_g U (1 - eps)^2 / (eps^3 d^2) + 1.75 rho_g U |U| (1 - eps) / (eps^3 d),
    d = sphericity * d_p. The inertial term is written U|U| so that the drop
    changes sign with the flow; for U >= 0 it is the textbook U^2.
    Multiply by the bed height H for the pressure drop across a packed bed
    (the comparison of fig 6).

    Args:
      U: superficial gas velocity (m/s).
      eps: bed porosity, in (0, 1).
      d_p: particle volume-equivalent diameter d_v (m).
      rho_g: gas density (kg/m^3).
      mu_g: gas dynamic viscosity (Pa s).
      sphericity: psi in (0, 1]; see :func:`chain_sphericity` for a fibre.
    Returns:
      dp/L (Pa/m), broadcast shape of the inputs.
    """
    check_range("eps", eps, 0.0, 1.0)
    check_positive("d_p", d_p)
    check_positive("rho_g", rho_g)
    check_positive("mu_g", mu_g)
    check_range("sphericity", sphericity, 0.0, 1.0, closed=True)
    check_positive("sphericity", sphericity)
    U = jnp.asarray(U)
    d = jnp.asarray(sphericity) * jnp.asarray(d_p)
    e3 = jnp.asarray(eps) ** 3
    viscous = 150.0 * mu_g * U * (1.0 - eps) ** 2 / (e3 * d ** 2)
    inertial = 1.75 * rho_g * U * jnp.abs(U) * (1.0 - eps) / (e3 * d)
    return viscous + inertial


def chain_sphericity(n_per_fibre):
    """Sphericity of a straight chain of n touching equal spheres: psi = n^(-1/3).

    psi = (surface of the volume-equivalent sphere) / (surface of the chain)
    = pi d_v^2 / (n pi d_s^2) with d_v = n^(1/3) d_s (touching spheres share no
    volume or surface). Ergun's d = psi d_v then equals d_s, the sphere diameter.
    """
    check_positive("n_per_fibre", n_per_fibre)
    return jnp.asarray(n_per_fibre, dtype=jnp.result_type(float)) ** (-1.0 / 3.0)


def bed_weight_per_area(n_spheres, sphere_mass, g, area, rho_g=0.0, rho_f=None):
    """Buoyant bed weight per unit area, W/A (1 - rho_g/rho_f) (Pa).

    W = N m_s g is the solids' weight; the gas pressure field lifts the solids by
    their displaced gas weight, the factor (1 - rho_g/rho_f) (0.24 % for the
    paper's rho_g = 1.204, rho_f = 500 kg/m^3). With rho_g = 0 (default) the plain
    W/A is returned. The fluidized plateau equals this plus the gas column's
    hydrostatic head (:func:`gas_hydrostatic_head`) when the measured pressure
    includes it.

    Args:
      n_spheres: total number of spheres N = N_f n.
      sphere_mass: m_s (kg).
      g: gravitational acceleration magnitude (m/s^2).
      area: horizontal cross-section A (m^2).
      rho_g: gas density (kg/m^3), >= 0.
      rho_f: solid density (kg/m^3); required when rho_g > 0.
    Returns:
      pressure (Pa).
    """
    check_positive("n_spheres", n_spheres)
    check_positive("sphere_mass", sphere_mass)
    check_positive("g", g)
    check_positive("area", area)
    if is_concrete(rho_g) and np.any(np.asarray(rho_g, dtype=float) < 0):
        raise ValueError(f"rho_g must be >= 0, got {rho_g!r}")
    weight = n_spheres * jnp.asarray(sphere_mass) * g / area
    if rho_f is None:
        if not is_concrete(rho_g) or np.any(np.asarray(rho_g, dtype=float) != 0):
            raise ValueError("rho_f (solid density, kg/m^3) is needed for the buoyancy "
                             "correction when rho_g is given")
        return weight
    check_positive("rho_f", rho_f)
    return weight * (1.0 - rho_g / rho_f)


def gas_hydrostatic_head(rho_g, g, height):
    """Hydrostatic pressure difference of the gas column, rho_g g L (Pa)."""
    check_positive("rho_g", rho_g)
    check_positive("g", g)
    check_positive("height", height)
    return rho_g * g * height


def inlet_momentum_excess(U, eps_inlet, rho_g):
    """Excess momentum flux of the gas entering the bed, rho_g U^2 <1/eps_in - 1> (Pa).

    At the inlet plane the gas moves at U/eps_in through the open fraction eps_in of
    each face cell, so it brings rho_g U^2 / eps_in per unit area where a plenum below
    (eps = 1) carries rho_g U^2. The mean is over the inlet face cells (equal areas on
    the uniform grid). ``eps_inlet``: face porosities on y = 0, any shape (1), traced.
    """
    eps = jnp.asarray(eps_inlet)
    return rho_g * U * U * jnp.mean(1.0 / eps - 1.0)


def plenum_pressure_drop(dp_face, U, eps_inlet, rho_g):
    """Pressure drop from a plenum below the distributor, dp_face + rho_g U^2 <1/eps_in - 1> (Pa).

    The momentum balance of a thin layer across the distributor face, face cell by face
    cell: p_plenum + rho_g U^2 = p_face + rho_g U^2 / eps_in (the gas is accelerated
    from U below to U/eps_in in the bed's open area), area-averaged. ``dp_face``: the
    inlet-plane pressure minus the outlet's (Pa, what :func:`fibrejax.cfd.pressure_drop`
    gives, with or without the gas head). This is what a manometer in a rig's plenum
    reads, and the pressure that, with the walls' support, carries the bed's buoyant
    weight in the time mean (docs/analysis.md, "Momentum budget").
    """
    return dp_face + inlet_momentum_excess(U, eps_inlet, rho_g)


def dimensionless_pressure_drop(dp, plateau):
    """Dimensionless pressure drop dP* = dp / dp_plateau (figs 5, 7, 16)."""
    check_positive("plateau", plateau)
    return jnp.asarray(dp) / plateau


# ----------------------------------------------------------------------------
# Point-set analysis of a dp(U) sweep (host numpy)
# ----------------------------------------------------------------------------

def _sweep(U, dp):
    U = np.asarray(U, dtype=float)
    dp = np.asarray(dp, dtype=float)
    if U.ndim != 1 or U.shape != dp.shape:
        raise ValueError(f"U and dp must be 1-D arrays of the same length, got {U.shape}, {dp.shape}")
    if U.size < 2:
        raise ValueError(f"a pressure-drop sweep needs at least 2 points, got {U.size}")
    if not (np.all(np.isfinite(U)) and np.all(np.isfinite(dp))):
        raise ValueError("U and dp must be finite")
    return U, dp


def plateau_mask(U, dp, rel_tol=0.05, reference=None, n_end=3):
    """Which points of a dp(U) sweep lie on the fluidized plateau.

    The plateau level is ``reference`` when given (e.g. bed_weight_per_area
    plus gas_hydrostatic_head), otherwise the median dp of the ``n_end``
    highest-U points. Going down in U from the highest velocity, points belong
    to the plateau while |dp - level| <= rel_tol * level; the first point
    outside stops the run, so an overshoot peak at U_mf, or a packed-bed point
    that happens to lie near the level lower down, is not taken.

    Args:
      U: superficial velocities [N] (m/s), any order.
      dp: pressure drops [N] (Pa).
      rel_tol: relative band around the level, in (0, 1).
      reference: plateau level (Pa) or None.
      n_end: points used for the level when reference is None (int >= 1).
    Returns:
      boolean mask [N] in the input order.
    """
    U, dp = _sweep(U, dp)
    check_range("rel_tol", rel_tol, 0.0, 1.0)
    if int(n_end) != n_end or n_end < 1:
        raise ValueError(f"n_end must be an integer >= 1, got {n_end!r}")
    order = np.argsort(U, kind="stable")[::-1]
    if reference is None:
        level = float(np.median(dp[order[:int(n_end)]]))
    else:
        level = float(reference)
    if not level > 0:
        raise ValueError(f"the plateau level must be > 0 Pa, got {level}")
    inside = np.abs(dp[order] - level) <= rel_tol * level
    run = np.cumprod(inside).astype(bool)
    mask = np.zeros(U.size, bool)
    mask[order[run]] = True
    return mask


def plateau_pressure_drop(U, dp, rel_tol=0.05, reference=None, n_end=3, min_points=2):
    """Mean pressure drop over the fluidized plateau (Pa), the scale of dP*.

    The plateau points are those of :func:`plateau_mask`; their mean dp is
    returned. Fails with ValueError when fewer than ``min_points`` qualify
    (extend the sweep to higher U or widen rel_tol).
    """
    U, dp = _sweep(U, dp)
    mask = plateau_mask(U, dp, rel_tol=rel_tol, reference=reference, n_end=n_end)
    if mask.sum() < min_points:
        raise ValueError(
            f"plateau_pressure_drop needs at least {min_points} points within rel_tol = {rel_tol} "
            f"of the plateau level at the high-U end; found {int(mask.sum())}. Extend the sweep "
            f"to higher U or widen rel_tol")
    return float(np.mean(dp[mask]))


_FITS = {"ergun": 2, "linear": 1}


def minimum_fluidization_velocity(U, dp, fit="ergun", rel_tol=0.05, packed_fraction=0.9,
                                  reference=None, n_end=3, min_plateau_points=2,
                                  intercept=False, return_details=False, plateau_points=None):
    """Minimum fluidization velocity U_mf: where the packed branch meets the plateau (m/s).

    Method (fig 7a's construction):
      1. plateau level P = :func:`plateau_pressure_drop` (points of
         :func:`plateau_mask`);
      2. packed-branch points: U below the lowest plateau velocity and
         dp < packed_fraction * P (clearly below the plateau, which keeps the
         rounded transition and any overshoot peak out of the fit), and only the
         leading run over which dp rises with U: a drop below an earlier point
         means the bed has already lifted (a slug in a small bed), not a packed bed;
      3. least-squares fit of the branch, through the origin unless
         ``intercept``: 'ergun' dp = a U + b U^2 (Ergun's shape at fixed
         porosity), 'linear' dp = a U (the viscous limit);
      4. U_mf = the smallest positive root of fit(U) = P.

    Failure modes: fewer packed points than fit parameters (ValueError: add
    lower velocities or choose 'linear'); too few plateau points (ValueError);
    a fit that never reaches P (ValueError). A bed that expands before U_mf
    (very flexible fibres, fig 20) bends its branch below Ergun's shape; the
    fit then follows the points on average and U_mf shifts accordingly. When
    the measured dp includes the gas column's hydrostatic head, subtract it
    from dp first (or pass intercept=True, which costs one more point).

    Accuracy: for points exactly on an Ergun-shaped branch and a flat plateau
    the result is exact. The plateau mean is biased only if branch points just
    below U_mf fall inside the rel_tol band (they count as plateau); that lowers
    P by at most rel_tol P m / (m + n_p) for m such points among n_p true plateau
    points, and U_mf by that amount divided by the branch slope dp/dU at U_mf.

    Args:
      U, dp: the sweep [N] (m/s, Pa), any order.
      fit: 'ergun' or 'linear'.
      rel_tol, reference, n_end: plateau detection, see :func:`plateau_mask`.
      packed_fraction: in (0, 1]; packed points have dp < packed_fraction * P.
      min_plateau_points: minimum plateau points.
      intercept: add a constant term c to the fit.
      return_details: also return a dict with 'plateau', 'coefficients'
        (c, a[, b]), 'packed_mask', 'plateau_mask'.
      plateau_points: a boolean mask [N] of the plateau points chosen by the caller
        (e.g. :func:`fibrejax.analysis.fluidization.plateau_points`, from the data
        alone); then rel_tol, reference and n_end are not used.
    Returns:
      U_mf (m/s), or (U_mf, details).
    """
    if fit not in _FITS:
        raise ValueError(f"fit must be one of {tuple(_FITS)}, got {fit!r}")
    check_range("packed_fraction", packed_fraction, 0.0, 1.0, closed=True)
    check_positive("packed_fraction", packed_fraction)
    U, dp = _sweep(U, dp)
    if plateau_points is None:
        pmask = plateau_mask(U, dp, rel_tol=rel_tol, reference=reference, n_end=n_end)
        P = plateau_pressure_drop(U, dp, rel_tol=rel_tol, reference=reference, n_end=n_end,
                                  min_points=min_plateau_points)
    else:
        pmask = np.asarray(plateau_points, bool)
        if pmask.shape != U.shape:
            raise ValueError(f"plateau_points must be a boolean mask of shape {U.shape}, "
                             f"got {pmask.shape}")
        if pmask.sum() < min_plateau_points:
            raise ValueError(f"needs at least {min_plateau_points} plateau points, "
                             f"got {int(pmask.sum())}")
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
        raise ValueError(
            f"the packed-branch fit (c, a, b) = ({c:.4g}, {a:.4g}, {b:.4g}) never reaches the "
            f"plateau {P:.4g} Pa at U > 0; the packed points do not rise towards the plateau")
    U_mf = float(roots.min())
    if return_details:
        details = {"plateau": P, "coefficients": (c, a) if fit == "linear" else (c, a, b),
                   "packed_mask": packed, "plateau_mask": pmask}
        return U_mf, details
    return U_mf
