"""One exchange between the phases: bed geometry, implicit drag, gas step, eq 2.13 forces.

Steps 2-4 of a coupled step (:mod:`fibrejax.coupling.step`, docs/coupling.md):

    2. mapping at the new sphere positions: weights W, eps_c^{n+1}, eps_f^{n+1}
       (same kernel, :func:`bed_geometry`); drag coefficients C_s from the slip
       u^n - v and the implicit drag fields beta_f = sum_s W_sf eps_s C_s / V_f,
       vs_f (:func:`implicit_drag`)
    3. gas: gas_step(gas^n, eps_c^n, eps_c^{n+1}, eps_f^{n+1}, beta_f, vs_f, 0, dt_gas)
       -> (u, p)^{n+1}; continuity sees (eps_c^{n+1} - eps_c^n)/dt_gas (eq 2.14)
    4. F^{n+1} = -V_s grad p^{n+1} + V_s div tau^{n+1} + eps_s C_s (u^{n+1}_s - v_s)
       (eq 2.13) with the SAME W, eps_s, C_s and v as in 2
       (:func:`gas_force_with_coefficient`).

Momentum exchange. With the same W, C_s and v, the drag the spheres are given
in 4 is exactly minus the implicit drag the gas felt at the end of its step:
sum_f V_f beta_f (u^{n+1}_f - vs_f) = sum_s eps_s C_s (u^{n+1}_s - v_s); and the
model-A split (1 - eps_f)(div tau - grad p) of the gas equation carries exactly
the pressure and viscous forces of 4 (sum_f V_f (1-eps_f) g_f = sum_s V_s g_s,
mapping.py). Both identities hold to round-off at every exchange (unless eps
is clipped at eps_min). Every gas call uses the system's boundary conditions
(:meth:`fibrejax.coupling.system.CoupledSystem.gas_bc`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import defaults
from .._pytree import pytree_dataclass
from ..cfd.boundary import GasBC
from ..cfd.grid import Grid
from ..cfd.projection import GasParams, GasState, gas_step, pressure_gradient, viscous_term
from .mapping import (EPS_MIN, CouplingWeights, PorosityKnobs, coupling_weights,
                      interpolate_faces_to_spheres, porosity_cells, porosity_faces,
                      pressure_viscous_force, sphere_gas_forces)
from .system import CoupledSystem


@pytree_dataclass
class BedGeometry:
    """Mapping of the spheres at one instant: weights, cell and face porosity, and the
    porosity knobs the drag applies at the spheres (None: none)."""

    weights: CouplingWeights
    eps_c: jnp.ndarray
    eps_f: tuple
    knobs: PorosityKnobs | None = None


@pytree_dataclass
class Exchange:
    """What one exchange hands to each phase (returned by :func:`gas_exchange`).

    Attributes:
      eps_f: face porosity used by the gas step (model-A split), face tuple.
      beta_face, vs_face: implicit drag fields given to the gas step.
      force: F_gs per sphere [N, 3] (N) at the end of the step (eq 2.13).
      drag: its drag part eps_s C_s (u_s - v_s) [N, 3] (N).
      eps_s, coefficient: porosity at the spheres and C_s (N s/m), [N].
      sphere_velocity: v_s used in both beta/vs and the drag [N, 3] (m/s).
      gas_info: the gas step's diagnostics (iterations, residual, continuity).
    """

    eps_f: tuple
    beta_face: tuple
    vs_face: tuple
    force: jnp.ndarray
    drag: jnp.ndarray
    eps_s: jnp.ndarray
    coefficient: jnp.ndarray
    sphere_velocity: jnp.ndarray
    gas_info: dict


def bed_geometry(x_flat, radius, grid: Grid, kernel: str = defaults.MAPPING_KERNEL,
                 eps_min: float = EPS_MIN,
                 porosity_radius=None, knobs: PorosityKnobs | None = None) -> BedGeometry:
    """Weights W and the cell/face porosities eps = max(1 - sum W V_s / V, eps_min).

    ``porosity_radius`` (m) is the sphere radius used for the solid volume
    V_s = 4/3 pi r^3 in the porosity only (default: ``radius``); it exists so the
    porosity model can be perturbed or differentiated on its own. ``knobs``
    (:class:`fibrejax.coupling.mapping.PorosityKnobs`, traced) adjust the porosity model
    (None: none): their volume scale the mapped porosity here, their scale and offset the
    porosity the drag sees at the spheres (kept in the geometry for :func:`implicit_drag`).
    With a volume scale other than 1 the pressure and viscous parts of eq 2.13 (V_s of the
    spheres themselves) no longer match the solid fraction 1 - eps the gas sees; the drag
    is still exchanged exactly.
    """
    r = radius if porosity_radius is None else porosity_radius
    w = coupling_weights(x_flat, grid, kernel)
    return BedGeometry(weights=w,
                       eps_c=porosity_cells(x_flat, r, grid, kernel, eps_min, weights=w,
                                            knobs=knobs),
                       eps_f=porosity_faces(x_flat, r, grid, kernel, eps_min, weights=w,
                                            knobs=knobs),
                       knobs=knobs)


def system_geometry(csys: CoupledSystem, x_flat, radius) -> BedGeometry:
    """:func:`bed_geometry` of a coupled system: its grid, kernel, porosity floor and knobs."""
    return bed_geometry(x_flat, radius, csys.grid, csys.kernel, csys.eps_min,
                        knobs=csys.porosity_knobs)


def implicit_drag(gas: GasState, geom: BedGeometry, sphere_velocity, radius, gas_params: GasParams,
                  grid: Grid, drag: str, drag_params):
    """Drag coefficients C_s from the slip u_g - v_s and the gas fields beta_f, vs_f.

    C_s is the drag law's coefficient (F_drag = C_s (u_g - v_s), eq 2.17 for Di
    Felice) at the interpolated gas velocity of ``gas``; beta_f = sum W eps_s C_s / V_f
    and vs_f its drag-weighted sphere velocity (mapping.implicit_drag_fields, eq 2.16).
    Returns the :class:`SphereGasCoupling` of mapping (only eps, coefficient,
    beta_face, vs_face are meant to be used: its force is the drag alone here, nothing
    of the pressure or viscous stress being interpolated).
    """
    return sphere_gas_forces(gas.velocity, None, None, geom.eps_c, sphere_velocity, radius,
                             gas_params.rho_g, gas_params.mu_g, geom.weights, grid, law=drag,
                             law_params=drag_params, knobs=geom.knobs)


def gas_pressure_gradient(gas: GasState, grid: Grid, bc: GasBC):
    """grad p on all faces (Pa/m) as the gas step balances it (cfd.pressure_gradient).

    When the gas state carries an inlet-plane pressure (GasState.p_in, the momentum
    balance of the inlet half cell), the inlet face takes (p_0 - p_in)/(dy/2), so the
    spheres of that half cell feel the pressure gradient that carries their drag.
    """
    return pressure_gradient(gas.p, grid, bc=bc, p_in=gas.p_in)


def gas_force_with_coefficient(gas: GasState, weights: CouplingWeights, eps_s, coefficient,
                               sphere_velocity, radius, gas_params: GasParams, grid: Grid,
                               bc: GasBC):
    """Eq 2.13 with a given drag coefficient: F = -V_s grad p + V_s div tau + eps_s C_s (u_s - v_s).

    u_s and div tau - grad p are interpolated from the faces of ``gas`` with the
    weights W (:func:`gas_pressure_gradient`, cfd.viscous_term, both with the gas
    boundary conditions ``bc``; mapping.pressure_viscous_force). With the W, eps_s, C_s and v_s that built beta_f
    and vs_f, the drag returned is exactly minus sum_f V_f beta_f (u_f - vs_f) of
    the gas. Returns (force, drag), [N, 3] (N).
    """
    u_s = interpolate_faces_to_spheres(gas.velocity, weights)
    drag = (eps_s * coefficient)[:, None] * (u_s - sphere_velocity)
    rest = pressure_viscous_force(gas_pressure_gradient(gas, grid, bc),
                                  viscous_term(gas, grid, gas_params, bc), radius, weights)
    return rest + drag, drag


def gas_exchange(gas: GasState, eps_c_old, geom: BedGeometry, sphere_velocity, radius,
                 gas_params: GasParams, drag_params, dt_gas, csys: CoupledSystem):
    """Steps 2-4 of the module docstring for the new geometry and sphere velocities.

    Args:
      gas: GasState at t_n; eps_c_old: cell porosity at t_n.
      geom: :class:`BedGeometry` of the spheres at t_{n+1}.
      sphere_velocity: v_s [N, 3] (m/s); radius: r_s (m).
      gas_params, drag_params: traced gas and drag-law parameters; dt_gas (s).
      csys: the :class:`CoupledSystem` (grid, drag law, solver options, gas BC).
    Returns (GasState at t_{n+1}, :class:`Exchange`).
    """
    grid, bc = csys.grid, csys.gas_bc(gas_params)
    with jax.named_scope("drag_fields"):
        out = implicit_drag(gas, geom, sphere_velocity, radius, gas_params, grid, csys.drag,
                            drag_params)
    with jax.named_scope("projection"):
        gas_new, info = gas_step(gas, grid, gas_params, eps_c_old, geom.eps_c, geom.eps_f,
                                 out.beta_face, out.vs_face, None, dt_gas, bc=bc,
                                 tol=csys.gas_tol, maxiter=csys.maxiter,
                                 advection_damping=csys.advection_damping)
    with jax.named_scope("sphere_force"):
        force, drag = gas_force_with_coefficient(gas_new, geom.weights, out.eps,
                                                 out.coefficient, sphere_velocity, radius,
                                                 gas_params, grid, bc)
    ex = Exchange(eps_f=geom.eps_f, beta_face=out.beta_face, vs_face=out.vs_face, force=force,
                  drag=drag, eps_s=out.eps, coefficient=out.coefficient,
                  sphere_velocity=sphere_velocity, gas_info=info)
    return gas_new, ex


__all__ = ["BedGeometry", "Exchange", "bed_geometry", "system_geometry", "implicit_drag", "gas_pressure_gradient",
           "gas_force_with_coefficient", "gas_exchange"]
