"""The gas half of a scene: grid, gas parameters, drag law and its constants, gas step size."""
from __future__ import annotations

import math

from ..cfd import GasParams, Grid, gas_time_step
from ..cfd.projection import MAX_CFL, MAX_VISCOUS_NUMBER
from ..config import Config
from ..coupling.drag import DRAG_LAWS
from ..coupling.timestep import choose_gas_time_step, two_clocks
from ..errors import ConfigError
from .sizes import grid_shape, sphere_diameter

# The largest interstitial gas speed of a sweep is taken as max(U) / PACKED_POROSITY (a
# packed bed's porosity is above ~0.35), and at least SETTLING_GAS_SPEED for the gas
# that the settling bed stirs.
PACKED_POROSITY = 0.35
SETTLING_GAS_SPEED = 0.5   # m/s


def grid_from_config(cfg: Config, sphere_diameter: float) -> Grid:
    """Gas grid: [grid] cells, or cells of about cell_size sphere diameters."""
    L = cfg.domain.size
    cells = grid_shape(cfg, sphere_diameter)
    if cells[1] < 3:
        if any(cfg.grid.cells):
            raise ConfigError("grid.cells", f"need at least 3 cells in y, got {cells[1]}")
        most = L[1] / 3 / sphere_diameter
        raise ConfigError("grid.cell_size", f"cells of {cfg.grid.cell_size:g} sphere diameters "
                          f"({cfg.grid.cell_size * sphere_diameter:.4g} m) leave {cells[1]} "
                          f"cell(s) in the box height {L[1]:.4g} m, the gas needs 3; allowed: "
                          f"<= {most:.4g}")
    grid = Grid(shape=cells, lengths=tuple(float(v) for v in L))
    for axis, (Li, n) in enumerate(zip(L, cells)):
        if Li / n < sphere_diameter:
            raise ConfigError(
                "grid.cells", f"cell size {Li / n:.4g} m along {'xyz'[axis]} must be >= the sphere "
                f"diameter {sphere_diameter:.4g} m (at most {int(Li // sphere_diameter)} cells)")
    if cells[1] < 3:
        raise ConfigError("grid.cells", f"need at least 3 cells in y, got {cells[1]}")
    return grid


def gas_params_from_config(cfg: Config, U: float = 0.0) -> GasParams:
    g = cfg.gas
    return GasParams.create(rho_g=g.rho_g, mu_g=g.mu_g, U_in=U,
                            gravity=(0.0, -cfg.domain.gravity, 0.0))


def drag_params_from_config(cfg: Config):
    """The drag law's parameter pytree: its defaults with ``drag.constants`` put in."""
    return DRAG_LAWS.get(cfg.drag.law).Params.create(**dict(cfg.drag.constants))


def porosity_from_config(cfg: Config) -> tuple[float, float, float]:
    """(volume_scale, scale, offset) of the mapped porosity ([gas] porosity knobs)."""
    g = cfg.gas
    return (g.solid_volume_scale, g.porosity_scale, g.porosity_offset)


def sweep_gas_speed(cfg: Config) -> float:
    """Largest interstitial gas speed (m/s) expected in the sweep (see PACKED_POROSITY)."""
    return max(max(cfg.protocol.velocities) / PACKED_POROSITY, SETTLING_GAS_SPEED)


def check_gas_dt(cfg: Config, grid: Grid, gas_params: GasParams) -> None:
    """Refuse a ``gas.dt`` that the grid cannot carry or that the sampling cannot resolve.

    The stability limit is :func:`fibrejax.cfd.gas_time_step` at CFL = MAX_CFL and the
    largest stable viscous number, at the sweep's largest gas speed.
    """
    dt = cfg.gas.dt
    if dt <= 0:
        return
    limit = float(gas_time_step(grid, gas_params, sweep_gas_speed(cfg), cfl=MAX_CFL,
                                viscous_number=MAX_VISCOUS_NUMBER))
    if dt > limit:
        raise ConfigError("gas.dt", f"{dt:g} s is above the gas stability limit {limit:.4g} s of "
                          f"this grid (CFL {MAX_CFL:g}, viscous number {MAX_VISCOUS_NUMBER:g}, "
                          f"{sweep_gas_speed(cfg):.3g} m/s); use a smaller gas.dt or 0")
    if dt > cfg.protocol.hold_time / 2:
        raise ConfigError("gas.dt", f"{dt:g} s is above half of protocol.hold_time "
                          f"({cfg.protocol.hold_time:g} s): a hold would be one or two gas steps")
    if dt > cfg.output.series_interval:
        raise ConfigError("gas.dt", f"{dt:g} s is above output.series_interval "
                          f"({cfg.output.series_interval:g} s): records would be further apart "
                          "than asked")


HOLD_STRETCH = 0.01
"""A hold runs as whole records of ``output.series_interval`` (whole gas steps each); one
that this lengthens by more than this fraction of ``protocol.hold_time`` is warned of."""


def record_time(cfg: Config, dt_gas: float) -> float:
    """The simulated time (s) between two records of a sweep: ``output.series_interval`` as
    a whole number (>= 1) of gas steps of ``dt_gas`` (the chunk of the fluidization)."""
    return max(1, int(round(cfg.output.series_interval / dt_gas))) * dt_gas


def check_holds(cfg: Config, dt_gas: float) -> list[str]:
    """Refuse holds and averaging windows that the records cannot carry: a hold of fewer
    than two records, a window shorter than one record (fibrejax/jobs/fluidization.py
    runs each hold as ``max(2, ceil(hold_time / record))`` records). Returns the warning
    for a hold that whole records lengthen by more than HOLD_STRETCH ([] if none)."""
    hold, series = cfg.protocol.hold_time, cfg.output.series_interval
    rec = record_time(cfg, dt_gas)
    if 2 * rec > hold * (1 + 1e-9):
        key = "output.series_interval" if 2 * series > hold else "protocol.hold_time"
        raise ConfigError(key, f"a hold must be at least two records: protocol.hold_time = "
                          f"{hold:g} s, output.series_interval = {series:g} s ({rec:.4g} s as "
                          f"whole gas steps of {dt_gas:.4g} s); allowed: hold_time >= "
                          f"{2 * rec:.4g} s, or series_interval <= {hold / 2:.4g} s")
    if cfg.protocol.average_time < rec * (1 - 1e-9):
        raise ConfigError("protocol.average_time", f"{cfg.protocol.average_time:g} s is shorter "
                          f"than one record of output.series_interval ({rec:.4g} s): the window "
                          f"would hold no record; allowed: >= {rec:.4g} s")
    n = math.ceil(hold / rec)
    ran = n * rec
    if ran > hold * (1 + HOLD_STRETCH):
        below = math.floor(hold / rec) * rec
        return [f"protocol.hold_time = {hold:g} s runs as {n} records of output.series_interval "
                f"({rec:.4g} s in whole gas steps of {dt_gas:.4g} s): {ran:.4g} s, "
                f"{100 * (ran / hold - 1):.0f} % longer than asked; {below:.4g} s or "
                f"{ran:.4g} s run as asked"]
    return []


def gas_dt_and_substeps(cfg: Config, grid: Grid, gas_params: GasParams, dt_dem: float):
    """(dt_gas, n_sub) of a run of ``cfg``: the one rule of :mod:`fibrejax.coupling.timestep`
    (s, 1), with the DEM step ``dt_dem`` (s) of the scene.

    The largest gas step is ``gas.dt`` if given (checked by :func:`check_gas_dt`), else
    :func:`fibrejax.coupling.timestep.choose_gas_time_step` at ``gas.cfl``, the sweep's
    largest gas speed (:func:`sweep_gas_speed`) and the spheres' drag relaxation time
    (``drag.law`` and its constants); :func:`fibrejax.coupling.timestep.two_clocks` makes it
    n_sub whole DEM steps of ``dt_dem``.
    """
    check_gas_dt(cfg, grid, gas_params)
    if 0 < cfg.gas.dt < dt_dem * (1 - 1e-9):
        raise ConfigError("gas.dt", f"{cfg.gas.dt:g} s is below one DEM step ({dt_dem:.4g} s): "
                          f"the gas step is a whole number of DEM steps; allowed: >= "
                          f"{dt_dem:.4g} s, or 0 (from gas.cfl)")
    if cfg.gas.dt > 0:
        dt_max = cfg.gas.dt
    else:
        dt_max = choose_gas_time_step(grid, gas_params, sweep_gas_speed(cfg),
                                      sphere_diameter(cfg) / 2.0, cfg.material.rho,
                                      drag=cfg.drag.law, drag_params=drag_params_from_config(cfg),
                                      cfl=cfg.gas.cfl)
    return two_clocks(dt_max, dt_dem)


def started_gas_dt_and_substeps(cfg: Config, grid: Grid, gas_params: GasParams,
                                dt_dem: float) -> tuple[float, int]:
    """(dt_gas, n_sub) of a sweep whose checkpoint does not store its clocks (one written
    before checkpoints stored them): the rule of that time, n_sub = max(1, floor(dt_max /
    dt_dem)), dt_gas = n_sub dt_dem, with dt_max ``gas.dt`` or the gas CFL/viscous limit
    alone (no drag relaxation bound; dt_gas = dt_dem where the limit is below it). For
    resuming such a sweep at the step it started with; it equals
    :func:`gas_dt_and_substeps` for every config of configs/paper at every preset and for
    configs/quickstart.toml (tests/test_timestep.py)."""
    dt_max = cfg.gas.dt or float(gas_time_step(grid, gas_params, sweep_gas_speed(cfg),
                                               cfl=cfg.gas.cfl))
    n_sub = max(1, int(math.floor(dt_max / dt_dem)))
    return n_sub * dt_dem, n_sub
