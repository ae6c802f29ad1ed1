"""What a run will cost before it starts: its steps, and the wall time measured rates make of them.

A coupled run's wall time is the DEM's plus the gas's,

    wall = c_dem N (t_dep + t_sweep) / dt_dem + c_gas n_cells t_sweep / dt_gas       (C)

with N spheres, n_cells gas cells, t_dep the deposition's simulated time (an upper bound:
the fall ends once settled) and t_sweep = hold_time x velocities; c_dem (s per sphere-step)
and c_gas (s per cell-step, the mapping included) are measured (``DEFAULT_RATES``,
benchmarks/paper_case_cost.py). ``fibrejax run`` prints it before a run starts; a study
rescales the rates by the holds it has timed (fibrejax/studies/models.py).
"""
from __future__ import annotations

import dataclasses

from ..config import Config

DEFAULT_RATES = dict(c_dem=1.1e-6, c_gas=7.1e-6)
"""s per sphere-step and s per cell-step (gas step with the mapping): paper case 10 under
``fast`` (10,368 spheres as rigid AR 6 fibres, 4,590 cells), benchmarks/paper_case_cost.py on
this project's 2-core CPU while other work shared it (load 6); the study rescales them by the
holds it has measured (:func:`measured_scale`)."""


@dataclasses.dataclass(frozen=True)
class RunSize:
    """The work of one coupled run: spheres, cells, steps and simulated times."""

    n_spheres: int
    n_cells: int
    dt_dem: float          # s
    dt_gas: float          # s
    t_deposition: float    # s of simulated time (upper bound)
    t_sweep: float         # s of simulated time
    fibre_model: str

    @property
    def dem_steps(self) -> float:
        return (self.t_deposition + self.t_sweep) / self.dt_dem

    @property
    def gas_steps(self) -> float:
        return self.t_sweep / self.dt_gas

    def wall_seconds(self, c_dem: float, c_gas: float) -> float:
        """Eq (C) of the module docstring (s)."""
        return (c_dem * self.n_spheres * self.dem_steps
                + c_gas * self.n_cells * self.gas_steps)


def run_size(cfg: Config) -> RunSize:
    """The :class:`RunSize` of a coupled run of ``cfg`` (its steps from the config's own
    step rules, nothing built but the parameters)."""
    from ..scene.build import fibre_model, params_from_config, sphere_diameter, time_step
    from ..scene.gas import gas_dt_and_substeps, gas_params_from_config, grid_from_config
    params = params_from_config(cfg)
    dt = time_step(cfg, params)
    grid = grid_from_config(cfg, sphere_diameter(cfg))
    dt_gas, _ = gas_dt_and_substeps(cfg, grid, gas_params_from_config(cfg), dt)
    p = cfg.protocol
    model = "spheres" if cfg.fibres.spheres_per_fibre == 1 else fibre_model(cfg)
    return RunSize(n_spheres=cfg.fibres.n_fibres * cfg.fibres.spheres_per_fibre,
                   n_cells=int(grid.n_cells), dt_dem=float(dt), dt_gas=float(dt_gas),
                   t_deposition=float(cfg.deposition.time),
                   t_sweep=float(p.hold_time) * len(p.velocities), fibre_model=model)


def cost_line(cfg: Config) -> str:
    """One line for the user before a coupled run starts: its steps and eq (C)'s hours."""
    s = run_size(cfg)
    hours = s.wall_seconds(**DEFAULT_RATES) / 3600
    return (f"this run: {s.n_spheres} spheres, {s.n_cells} gas cells, {s.dem_steps:.3g} DEM "
            f"steps of {s.dt_dem:.3g} s and {s.gas_steps:.3g} gas steps: about {hours:.2g} h "
            "on a 2-core CPU at the measured rates (fibrejax/scene/cost.py; a GPU is faster)")
