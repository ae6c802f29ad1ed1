"""Gas through a fixed bed: the pressure drop of spheres held at rest (gas only, no DEM)."""
from __future__ import annotations

import jax.numpy as jnp

from ..cfd.grid import Grid
from ..cfd.projection import GasParams, GasState, gas_step, initial_gas_state, pressure_drop
from ..coupling.exchange import bed_geometry, implicit_drag
from ..coupling.mapping import EPS_MIN
from ..scan import checkpointed_scan


def fixed_bed_pressure_drop(x_spheres, radius, grid: Grid, gas_params: GasParams, drag_params,
                            drag: str = "di_felice", kernel: str = "cic", dt_gas=None,
                            n_steps: int = 100, *, tail: int = 1, porosity_radius=None,
                            eps_min: float = EPS_MIN, tol=None, maxiter: int = 200,
                            gas0: GasState | None = None, history: bool = False):
    """Pressure drop (Pa, inlet minus outlet, gas head included) of gas through a fixed bed.

    Gas only (no DEM): the spheres at ``x_spheres`` ([F, n, 3] or [N, 3], m) are
    at rest; ``n_steps`` implicit-drag gas steps of ``dt_gas`` from plug flow
    (or ``gas0``) with the drag law ``drag`` and its parameters ``drag_params``;
    returns the mean pressure drop over the last ``tail`` steps (1 = final).
    Differentiable with respect to everything traced: drag_params, gas_params
    (U_in, rho_g, mu_g), radius, porosity_radius (the radius used only in the
    porosity model, default radius), x_spheres. The steps are a two-level
    checkpointed scan (:func:`fibrejax.scan.checkpointed_scan`), so reverse-mode memory grows
    like sqrt(n_steps) gas states when n_steps has a divisor near its square root.
    The gas has the seed paper's boundary conditions (GasBC.from_params).
    With ``history=True`` returns (mean, pressure drop after every step [n_steps]).
    Subtract rho_g g Ly for the bed's own drop.
    """
    if dt_gas is None:
        raise ValueError("dt_gas (s) is required, e.g. from fibrejax.coupling.timestep.choose_gas_time_step")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if isinstance(tail, bool) or not isinstance(tail, int) or not 1 <= tail <= n_steps:
        raise ValueError(f"tail must be an integer in [1, n_steps={n_steps}], got {tail!r}")
    x_flat = jnp.asarray(x_spheres).reshape(-1, 3)
    geom = bed_geometry(x_flat, radius, grid, kernel, eps_min, porosity_radius)
    v0 = jnp.zeros_like(x_flat)
    gas = initial_gas_state(grid, gas_params, geom.eps_f) if gas0 is None else gas0

    def step(carry, k):
        g, acc = carry
        out = implicit_drag(g, geom, v0, radius, gas_params, grid, drag, drag_params)
        g, _ = gas_step(g, grid, gas_params, geom.eps_c, geom.eps_c, geom.eps_f, out.beta_face,
                        out.vs_face, None, dt_gas, tol=tol, maxiter=maxiter)
        dp = pressure_drop(g, grid)
        weight = jnp.where(k >= n_steps - tail, 1.0 / tail, 0.0)
        return (g, acc + weight * dp), (dp if history else None)

    acc0 = jnp.zeros((), gas.p.dtype)
    (_, dp), series = checkpointed_scan(step, (gas, acc0), jnp.arange(n_steps))
    return (dp, series) if history else dp


__all__ = ["fixed_bed_pressure_drop"]
