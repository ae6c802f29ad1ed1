"""A coupled DEM-CFD scene from a config: the one place that assembles it.

:func:`build_coupled_scene` is what the jobs (fibrejax.jobs.fluidization's
FluidizationSetup, and through it the ensemble), the benchmarks and the notebooks build
a coupled run from: the DEM scene (:func:`fibrejax.scene.build.build_scene`), the gas grid,
the gas and drag parameters, the two clocks (the one step rule,
:func:`fibrejax.scene.gas.gas_dt_and_substeps`) and the static
:class:`fibrejax.coupling.system.CoupledSystem` with every [gas] and [drag] choice of the
config (drag law, kernel, frozen bed, porosity knobs, advection damping).
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ..cfd import GasParams, Grid
from ..config import Config
from ..coupling.step import init_coupled
from ..coupling.system import CoupledState, CoupledSystem, make_coupled_system
from .build import Scene, build_scene
from .gas import (drag_params_from_config, gas_dt_and_substeps, gas_params_from_config,
                       grid_from_config, porosity_from_config)
from .sizes import sphere_diameter


@dataclasses.dataclass(frozen=True)
class CoupledScene:
    """A built coupled scene: the DEM :class:`Scene`, the gas ``grid``, ``gas_params`` (at
    U = 0), the drag law's ``drag_params``, the clocks ``dt_gas`` (s) and ``n_sub`` and the
    static ``system``."""

    scene: Scene
    grid: Grid
    gas_params: GasParams
    drag_params: object
    dt_gas: float
    n_sub: int
    system: CoupledSystem

    @property
    def dt_dem(self) -> float:
        """The DEM step of the coupled run, dt_gas / n_sub (s)."""
        return self.dt_gas / self.n_sub

    def gas_params_at(self, U) -> GasParams:
        """The gas parameters at the superficial inlet velocity U (m/s)."""
        return self.gas_params.replace(U_in=jnp.asarray(U, self.gas_params.U_in.dtype))

    def start_state(self, dem_state, U) -> CoupledState:
        """The coupled state of ``dem_state`` with the gas started at U (m/s)."""
        return init_coupled(dem_state, self.system, self.scene.params, self.gas_params_at(U),
                            self.drag_params)


def build_coupled_scene(cfg: Config, scene: Scene | None = None,
                        clocks: tuple[float, int] | None = None) -> CoupledScene:
    """The :class:`CoupledScene` of ``cfg``.

    ``scene``: the DEM scene (default :func:`build_scene` of ``cfg``; an ensemble gives
    its members' scenes, which share one DEM step); ``clocks`` = (dt_gas, n_sub) (default
    the config's own, :func:`gas_dt_and_substeps` at the scene's DEM step; an ensemble
    gives the members' common ones, a resumed run those it started with).
    """
    scene = build_scene(cfg) if scene is None else scene
    grid = grid_from_config(cfg, sphere_diameter(cfg))
    gas_params = gas_params_from_config(cfg)
    if clocks is None:
        clocks = gas_dt_and_substeps(cfg, grid, gas_params, scene.dt)
    dt_gas, n_sub = float(clocks[0]), int(clocks[1])
    system = make_coupled_system(scene.system, grid, drag=cfg.drag.law, kernel=cfg.gas.kernel,
                                 n_sub=n_sub, frozen_bed=cfg.gas.frozen_bed,
                                 porosity=porosity_from_config(cfg),
                                 advection_damping=cfg.gas.advection_damping)
    return CoupledScene(scene=scene, grid=grid, gas_params=gas_params,
                        drag_params=drag_params_from_config(cfg), dt_gas=dt_gas, n_sub=n_sub,
                        system=system)


__all__ = ["CoupledScene", "build_coupled_scene"]
