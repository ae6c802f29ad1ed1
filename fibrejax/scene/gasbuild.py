"""The gas half of a scene: grid, gas parameters, drag law, gas step size."""
from __future__ import annotations

import math

from ..cfd import GasParams, Grid, gas_time_step
from ..coupling.drag import DRAG_LAWS
from ..errors import ConfigError


def grid_from_config(cfg: dict, sphere_diameter: float) -> Grid:
    """Gas grid: [grid] cells, or cells of about cell_size sphere diameters."""
    L = cfg["domain"]["size"]
    cells = list(cfg["grid"]["cells"])
    if any(c == 0 for c in cells):
        if any(c != 0 for c in cells):
            raise ConfigError("grid.cells", "give all three counts (nx, ny, nz) or none (0, 0, 0)")
        h = cfg["grid"]["cell_size"] * sphere_diameter
        cells = [max(1, int(math.floor(Li / h * (1 + 1e-9)))) for Li in L]  # 0.03/0.005 -> 6, not 5
    grid = Grid(shape=tuple(int(c) for c in cells), lengths=tuple(float(v) for v in L))
    for axis, (Li, n) in enumerate(zip(L, cells)):
        if Li / n < sphere_diameter:
            raise ConfigError(
                "grid.cells", f"cell size {Li / n:.4g} m along {'xyz'[axis]} must be >= the sphere "
                f"diameter {sphere_diameter:.4g} m (at most {int(Li // sphere_diameter)} cells)")
    if cells[1] < 3:
        raise ConfigError("grid.cells", f"need at least 3 cells in y, got {cells[1]}")
    return grid


def gas_params_from_config(cfg: dict, U: float = 0.0) -> GasParams:
    g = cfg["gas"]
    return GasParams.create(rho_g=g["rho_g"], mu_g=g["mu_g"], U_in=U,
                            gravity=(0.0, -cfg["domain"]["gravity"], 0.0))


def drag_params_from_config(cfg: dict):
    return DRAG_LAWS.get(cfg["gas"]["drag"]).default_params()


def gas_dt_and_substeps(cfg: dict, grid: Grid, gas_params: GasParams, dt_dem: float):
    """(dt_gas, n_sub): dt_gas = n_sub dt_dem below the gas CFL/viscous limit.

    The largest interstitial speed is taken as max(U) / 0.35 (a packed bed's
    porosity is above ~0.35), with a floor of 0.5 m/s for the settling gas.
    """
    if cfg["gas"]["dt"] > 0:
        dt_max = cfg["gas"]["dt"]
    else:
        u_max = max(max(cfg["protocol"]["velocities"]) / 0.35, 0.5)
        dt_max = float(gas_time_step(grid, gas_params, u_max, cfl=cfg["gas"]["cfl"]))
    n_sub = max(1, int(math.floor(dt_max / dt_dem)))
    return n_sub * dt_dem, n_sub
