"""Gas through a fixed bed: the pressure drop of spheres held at rest (gas only, no DEM).

Two ways to the gas through a frozen bed, with one step map G (:func:`frozen_bed_step`,
one implicit-drag gas step of eqs 2.14-2.15 with the spheres at rest):

- :func:`fixed_bed_pressure_drop`: ``n_steps`` steps of G from plug flow, a checkpointed
  ``lax.scan`` (:func:`fibrejax.checkpointed_scan.checkpointed_scan`); reverse mode differentiates
  every step, memory ~ sqrt(n_steps) gas states.
- :func:`steady_bed_pressure_drop`: the steady state itself, the fixed point g* = G(g*),
  iterated until the change of one step is below a tolerance
  (:func:`fibrejax.fixed_point.fixed_point`); its derivatives come from the implicit
  function theorem: one linear solve with the Jacobian of G at g* (GMRES, ``lineax``),
  so no iteration is stored: the backward pass holds one step's linearisation and the
  GMRES Krylov basis (restart 50), whatever the number of steps.
  docs/calibration.md compares the two (and diffrax's and optimistix's steady-state
  solvers).

Both return the inlet-minus-outlet pressure drop with the gas head rho_g g L_y included.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .. import defaults
from .._pytree import pytree_dataclass
from ..cfd.grid import Grid
from ..cfd.projection import GasParams, GasState, gas_step, initial_gas_state, pressure_drop
from ..coupling.exchange import BedGeometry, bed_geometry, implicit_drag
from ..coupling.mapping import EPS_MIN
from ..fixed_point import fixed_point
from ..checkpointed_scan import checkpointed_scan


FROZEN_BED_DAMPING = 0.0
"""The advection damping of the frozen bed's gas steps: central differences alone, the
scheme the calibration's fits were measured with (docs/calibration.md); a coupled run's
frozen bed (``gas.frozen_bed``) takes ``gas.advection_damping`` like any coupled run."""


def frozen_bed_step(gas: GasState, geom: BedGeometry, radius, grid: Grid, gas_params: GasParams,
                    drag: str, drag_params, dt_gas, *, tol=None, maxiter: int = 200) -> GasState:
    """One gas step of ``dt_gas`` (s) through the spheres of ``geom`` held at rest.

    The drag coefficients C_s come from the slip of the current gas (implicit drag,
    :func:`fibrejax.coupling.exchange.implicit_drag`); the porosity is constant in time,
    so continuity sees no d eps/dt. The seed paper's boundary conditions
    (GasBC.from_params); ``tol``, ``maxiter``: the pressure solver's.
    """
    v0 = jnp.zeros((geom.weights.cells.index.shape[0], 3), gas.p.dtype)
    out = implicit_drag(gas, geom, v0, radius, gas_params, grid, drag, drag_params)
    new, _ = gas_step(gas, grid, gas_params, geom.eps_c, geom.eps_c, geom.eps_f, out.beta_face,
                      out.vs_face, None, dt_gas, tol=tol, maxiter=maxiter,
                      advection_damping=FROZEN_BED_DAMPING)
    return new


def fixed_bed_pressure_drop(x_spheres, radius, grid: Grid, gas_params: GasParams, drag_params,
                            drag: str = defaults.DRAG_LAW, kernel: str = defaults.MAPPING_KERNEL,
                            dt_gas=None,
                            n_steps: int = 100, *, tail: int = 1, porosity_radius=None,
                            eps_min: float = EPS_MIN, tol=None, maxiter: int = 200,
                            gas0: GasState | None = None, history: bool = False, knobs=None):
    """Pressure drop (Pa, inlet minus outlet, gas head included) of gas through a fixed bed.

    Gas only (no DEM): the spheres at ``x_spheres`` ([F, n, 3] or [N, 3], m) are
    at rest; ``n_steps`` implicit-drag gas steps of ``dt_gas`` from plug flow
    (or ``gas0``) with the drag law ``drag`` and its parameters ``drag_params``;
    returns the mean pressure drop over the last ``tail`` steps (1 = final).
    Differentiable with respect to everything traced: drag_params, gas_params
    (U_in, rho_g, mu_g), radius, porosity_radius (the radius used only in the
    porosity model, default radius), the porosity ``knobs``
    (:class:`fibrejax.coupling.mapping.PorosityKnobs`, default none), x_spheres. The steps
    are a two-level checkpointed scan (:func:`fibrejax.checkpointed_scan.checkpointed_scan`), so
    reverse-mode memory grows like sqrt(n_steps) gas states when n_steps has a divisor
    near its square root. The gas has the seed paper's boundary conditions
    (GasBC.from_params). With ``history=True`` returns (mean, pressure drop after every
    step [n_steps]). Subtract rho_g g Ly for the bed's own drop.
    """
    if dt_gas is None:
        raise ValueError("dt_gas (s) is required, e.g. from fibrejax.coupling.timestep.choose_gas_time_step")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if isinstance(tail, bool) or not isinstance(tail, int) or not 1 <= tail <= n_steps:
        raise ValueError(f"tail must be an integer in [1, n_steps={n_steps}], got {tail!r}")
    x_flat = jnp.asarray(x_spheres).reshape(-1, 3)
    geom = bed_geometry(x_flat, radius, grid, kernel, eps_min, porosity_radius, knobs=knobs)
    gas = initial_gas_state(grid, gas_params, geom.eps_f) if gas0 is None else gas0

    def step(carry, k):
        g, acc = carry
        g = frozen_bed_step(g, geom, radius, grid, gas_params, drag, drag_params, dt_gas,
                            tol=tol, maxiter=maxiter)
        dp = pressure_drop(g, grid)
        weight = jnp.where(k >= n_steps - tail, 1.0 / tail, 0.0)
        return (g, acc + weight * dp), (dp if history else None)

    acc0 = jnp.zeros((), gas.p.dtype)
    (_, dp), series = checkpointed_scan(step, (gas, acc0), jnp.arange(n_steps))
    return (dp, series) if history else dp


# --------------------------------------------------------------------------------------------
# the steady state as a fixed point
# --------------------------------------------------------------------------------------------
@pytree_dataclass
class SteadyBed:
    """The steady gas through a frozen bed (returned by :func:`steady_bed_pressure_drop`).

    Attributes:
      gas: the steady :class:`GasState`.
      pressure_drop: inlet minus outlet (Pa), gas head included.
      steps: gas steps taken, int.
      converged: whether the change of one step fell below the tolerance within max_steps.
    """

    gas: GasState
    pressure_drop: jnp.ndarray
    steps: jnp.ndarray
    converged: jnp.ndarray


def _rescale(gas: GasState, velocity, pressure) -> GasState:
    """The gas with velocities multiplied by ``velocity`` and pressures by ``pressure``."""
    return gas.replace(u=gas.u * velocity, v=gas.v * velocity, w=gas.w * velocity,
                       p=gas.p * pressure,
                       p_in=None if gas.p_in is None else gas.p_in * pressure)


def scaled_step(y: GasState, params, statics) -> GasState:
    """G in units of the velocity and pressure scales (the map that is iterated).

    ``params`` = (geom, radius, gas_params, drag_params, dt_gas, velocity scale, pressure
    scale), traced; ``statics`` = (grid, drag law, pressure-solver tol, maxiter).
    """
    geom, radius, gas_params, drag_params, dt_gas, vs, ps = params
    grid, drag, tol, maxiter = statics
    g = frozen_bed_step(_rescale(y, vs, ps), geom, radius, grid, gas_params, drag, drag_params,
                        dt_gas, tol=tol, maxiter=maxiter)
    return _rescale(g, 1.0 / vs, 1.0 / ps)


def scaled_problem(geom: BedGeometry, radius, grid: Grid, gas_params: GasParams, drag_params,
                   drag: str, dt_gas, *, tol=None, maxiter: int = 200,
                   gas0: GasState | None = None):
    """The steady state as a fixed-point problem in units of order one.

    Velocities are measured in U_in, pressures in P, the mean inlet pressure of the start
    (``gas0``, default plug flow with hydrostatic pressure); both scales are held constant
    (stop_gradient: a choice of units, no derivative flows through them). Returns
    (step, y0, params, unscale): ``step(y, params)`` is :func:`scaled_step`, y0 the scaled
    start, ``unscale(y)`` the GasState in SI units. Needs U_in > 0.
    """
    gas = initial_gas_state(grid, gas_params, geom.eps_f) if gas0 is None else gas0
    vs = jax.lax.stop_gradient(gas_params.U_in)
    ps = jax.lax.stop_gradient(jnp.abs(pressure_drop(gas, grid)))
    step = functools.partial(scaled_step, statics=(grid, drag, tol, maxiter))
    params = (geom, radius, gas_params, drag_params, dt_gas, vs, ps)
    return step, _rescale(gas, 1.0 / vs, 1.0 / ps), params, lambda y: _rescale(y, vs, ps)


def steady_bed_pressure_drop(geom: BedGeometry, radius, grid: Grid, gas_params: GasParams,
                             drag_params, drag: str = defaults.DRAG_LAW, dt_gas=None, *,
                             rtol: float = 1e-7, max_steps: int = 2000, tol=None,
                             maxiter: int = 200, adjoint_rtol: float | None = None,
                             gas0: GasState | None = None) -> SteadyBed:
    """The steady gas through the frozen bed ``geom``: the fixed point g* = G(g*).

    G is :func:`frozen_bed_step` with ``dt_gas`` (s; the steady state does not depend on
    it, only the number of steps to reach it: fibrejax.cfd.projection). From ``gas0``
    (default plug flow, fibrejax.cfd.projection.initial_gas_state) G is iterated until
    one step changes no velocity by more than ``rtol`` (U_in + |u|) and no pressure by
    more than ``rtol`` (P + |p|), P the inlet pressure of ``gas0``, at most ``max_steps``
    steps (:func:`fibrejax.fixed_point.fixed_point`).

    Reverse-mode derivatives (with respect to everything traced: drag_params, gas_params,
    radius, the porosities and weights of ``geom``) are those of the exact fixed point, by
    the implicit function theorem: (I - dG/dg)^T lambda = dL/dg* is solved by GMRES to the
    relative residual ``adjoint_rtol`` (default ``rtol``), one vector-Jacobian product of G
    per iteration; nothing of the forward iterations is stored. Needs U_in > 0 (the
    velocity scale).

    Returns a :class:`SteadyBed` (pressure drop inlet minus outlet, gas head included).
    """
    if dt_gas is None:
        raise ValueError("dt_gas (s) is required, e.g. from fibrejax.coupling.timestep.choose_gas_time_step")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    if not 0.0 < rtol < 1.0:
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    adjoint_rtol = rtol if adjoint_rtol is None else adjoint_rtol
    step, y0, params, unscale = scaled_problem(geom, radius, grid, gas_params, drag_params, drag,
                                               dt_gas, tol=tol, maxiter=maxiter, gas0=gas0)
    y, steps, ok = fixed_point(step, y0, params, rtol, max_steps, adjoint_rtol)
    steady = unscale(y)
    return SteadyBed(gas=steady, pressure_drop=pressure_drop(steady, grid), steps=steps,
                     converged=ok)


__all__ = ["frozen_bed_step", "fixed_bed_pressure_drop", "SteadyBed", "scaled_step",
           "scaled_problem", "steady_bed_pressure_drop"]
