"""Pressure drop: Ergun's law, the bed weight, the gas head, dP* (sections 3, 4.1, 5.1).

The pressure drop dp is the gas pressure at the inlet minus that at the outlet
(section 3) as a function of the superficial gas velocity U. It rises along the
packed-bed (Ergun) branch, then stays on a plateau once the bed is fluidized.
The closed-form laws here are jax and can be traced; the point-set analysis of a
sweep (the plateau, U_mf: host numpy) is :mod:`fibrejax.analysis.fluidization`.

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
