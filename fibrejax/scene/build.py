"""From a validated config to the static system, traced parameters and initial state."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..dem import system as dem
from ..dem.contact import law_constants
from ..dem.timestep import choose_time_step
from ..errors import ConfigError
from ..dem.params import DEMModel, DEMParams, Domain
from .budget import check_memory
from .names import check_names
from .fibres import check_fits, insert_fibres
from .shapes import FIBRE_SHAPES
from .sizes import sphere_diameter

__all__ = ["Scene", "sphere_diameter", "simulated_moduli", "fibre_model", "params_from_config", "model_from_config", "time_step",
           "check_scene", "build_scene"]


@dataclasses.dataclass(frozen=True)
class Scene:
    """A built scene: static system, traced parameters, initial state and DEM step."""

    cfg: Config
    system: dem.DEMSystem
    params: DEMParams
    dt: float
    state: dem.DEMState

    @property
    def model(self) -> DEMModel:
        return self.system.model


def simulated_moduli(cfg: Config) -> tuple[float, float]:
    """(E_c, E_b) in Pa that the simulation uses: [material]'s, capped by
    ``fidelity.contact_modulus_cap`` and ``fidelity.bond_modulus_cap`` (0 = no cap)."""
    fid, mat = cfg.fidelity, cfg.material
    cap = lambda E, c: min(E, c) if c > 0 else E
    return cap(mat.E_c, fid.contact_modulus_cap), cap(mat.E_b, fid.bond_modulus_cap)


def fibre_model(cfg: Config) -> str:
    """How the fibres are simulated: ``fibres.model``, or "rigid" for bonded fibres whose
    simulated E_b reaches ``fidelity.rigid_above`` (> 0)."""
    above = cfg.fidelity.rigid_above
    if (cfg.fibres.model == "bonded" and cfg.fibres.spheres_per_fibre > 1 and above > 0
            and simulated_moduli(cfg)[1] >= above):
        return "rigid"
    return cfg.fibres.model


def params_from_config(cfg: Config) -> DEMParams:
    """DEMParams of the scene: every [material] key under its engine name (SI units), the
    moduli as the simulation uses them (:func:`simulated_moduli`), the contact laws'
    constants (``dem.normal_constants``, ``dem.tangential_constants``)."""
    material = dataclasses.asdict(cfg.material)
    material["E_c"], material["E_b"] = simulated_moduli(cfg)
    d = cfg.dem
    return DEMParams.create(radius=sphere_diameter(cfg) / 2.0,
                            gravity=(0.0, -cfg.domain.gravity, 0.0), **material,
                            **law_constants(d.normal, d.tangential, d.normal_constants,
                                            d.tangential_constants))


def model_from_config(cfg: Config) -> DEMModel:
    f, d = cfg.fibres, cfg.dem
    return DEMModel(n_fibres=f.n_fibres, n_per_fibre=f.spheres_per_fibre,
                    domain=Domain(lengths=tuple(cfg.domain.size), top_wall=True),
                    normal=d.normal, tangential=d.tangential,
                    skin=d.skin * sphere_diameter(cfg), walls=True,
                    fibre_model=fibre_model(cfg))


def time_step(cfg: Config, params: DEMParams) -> float:
    """The DEM step (s) of ``params`` under the config's [dem] rule (eq 3.1 / Rayleigh)."""
    bonded = cfg.fibres.spheres_per_fibre > 1 and fibre_model(cfg) == "bonded"
    return choose_time_step(params, bonded,
                            fraction=cfg.dem.dt_fraction, dt=cfg.dem.dt or None,
                            impact_speed=cfg.dem.impact_speed,
                            contact_steps=cfg.dem.contact_steps)


MAX_DEM_STEPS = 10 ** 9
"""The most DEM steps a phase of a run may take (a paper case's deposition is ~1e6, its
sweep ~1e7): more cannot finish in any reasonable time on any machine (at 1e5 steps/s,
fast for this code, 1e9 steps are 3 hours) and are refused before anything runs."""


MAX_CHUNK_STEPS = 1_000_000
"""The most DEM steps of one compiled chunk (``dem.chunk_steps``, ``deposition.quench_steps``,
a sweep's record): the host sees Ctrl-C, SIGTERM, NaN and progress only between chunks."""


def _step_setter(cfg: Config, params: DEMParams, dt: float) -> tuple[str, str]:
    """(key, phrase): the setting that made the DEM step ``dt`` what it is."""
    if cfg.dem.dt > 0:
        return "dem.dt", f"dem.dt = {cfg.dem.dt:g} s"
    if cfg.dem.impact_speed > 0:
        bonded = cfg.fibres.spheres_per_fibre > 1 and fibre_model(cfg) == "bonded"
        free = choose_time_step(params, bonded, fraction=cfg.dem.dt_fraction)
        if dt < free * (1 - 1e-9):
            return "dem.impact_speed", (f"dem.impact_speed = {cfg.dem.impact_speed:g} m/s over "
                                        f"{cfg.dem.contact_steps} steps per contact")
    return "", "the stability limit of material.E_c / E_b, material.rho and the sphere size"


def check_step_counts(cfg: Config, params: DEMParams, dt: float) -> None:
    """Refuse a deposition, a stiffening or a sweep of more than MAX_DEM_STEPS DEM steps of
    ``dt`` (s), naming the step count and what set the step."""
    key, why = _step_setter(cfg, params, dt)
    limit = f"more than the {MAX_DEM_STEPS:.0e} a run can finish"
    phases = [("deposition.time", cfg.deposition.time, "the fall")]
    if cfg.gas.enabled and not cfg.gas.frozen_bed and cfg.scene.job != "deposition":
        phases.append(("protocol.hold_time", cfg.protocol.hold_time * len(cfg.protocol.velocities),
                       f"the sweep ({len(cfg.protocol.velocities)} holds)"))
    for own_key, seconds, what in phases:
        steps = seconds / dt
        if steps > MAX_DEM_STEPS:
            raise ConfigError(key or own_key, f"{what} is {seconds:g} s at a DEM step of "
                              f"{dt:.3g} s ({why}): {steps:.3g} steps, {limit}; shorten it or "
                              "allow a larger step")
    if cfg.deposition.modulus > 0:
        from .stiffening import stiffening_moduli
        target = max(float(params.E_c), float(params.E_b) if cfg.fibres.spheres_per_fibre > 1
                     else 0.0)
        stages = len(stiffening_moduli(min(cfg.deposition.modulus, target), target))
        steps = cfg.deposition.quench_steps * cfg.deposition.quench_cycles * (stages + 1)
        if steps > MAX_DEM_STEPS:
            raise ConfigError("deposition.quench_steps", f"the stiffening is {steps:.3g} steps "
                              f"({stages} stages of {cfg.deposition.quench_cycles} cycles of "
                              f"{cfg.deposition.quench_steps} steps), {limit}")


def check_scene(cfg: Config) -> list[str]:
    """All static checks that need no arrays (memory, sizes, fits, time steps): ConfigError
    (one line) for what cannot run; returns the warnings about what runs otherwise than
    asked (a hold stretched to whole records), for the caller to say. The names of models
    first (fibrejax.scene.names: the config checks only form and ranges)."""
    check_names(cfg)
    check_memory(cfg)
    d = sphere_diameter(cfg)
    f, dom = cfg.fibres, cfg.domain
    H = dom.insert_height or dom.size[1]
    if not dom.insert_height and dom.size[1] <= (f.spheres_per_fibre + 1) * d:
        raise ConfigError("domain.size", f"the box height {dom.size[1]:.4g} m must exceed the "
                          f"fibre length plus one sphere diameter "
                          f"({(f.spheres_per_fibre + 1) * d:.4g} m) so a fibre can be inserted")
    check_fits(f.n_fibres, f.spheres_per_fibre, d, dom.size, H)
    FIBRE_SHAPES.get(f.shape)(f.spheres_per_fibre, d, f.curvature)   # refuses a bad curvature
    if dom.size[1] < 4 * d:
        raise ConfigError("domain.size", f"height {dom.size[1]:.4g} m must be >= 4 sphere "
                                         f"diameters ({4*d:.4g} m)")
    params = params_from_config(cfg)
    dt_dem = time_step(cfg, params)
    check_step_counts(cfg, params, dt_dem)
    if cfg.scene.job == "fluidization" and not cfg.gas.enabled:
        raise ConfigError("scene.job", "\"fluidization\" needs the gas, but gas.enabled = false: "
                          "set gas.enabled = true, or scene.job = \"deposition\" (or \"auto\") "
                          "for a dry run")
    if cfg.gas.enabled and cfg.gas.rho_g >= cfg.material.rho:
        raise ConfigError("gas.rho_g", f"{cfg.gas.rho_g:g} kg/m^3 must be below material.rho = "
                          f"{cfg.material.rho:g} kg/m^3: fibres lighter than their gas float "
                          "(a negative bed weight) and no bed forms or fluidizes")
    if cfg.gas.enabled:
        from .gas import (check_holds, gas_dt_and_substeps, gas_params_from_config,
                               grid_from_config, record_time)
        grid = grid_from_config(cfg, d)
        proto = cfg.protocol
        U = proto.velocities
        if any(b <= a for a, b in zip(U, U[1:])):
            raise ConfigError("protocol.velocities",
                              f"must be strictly ascending (m/s), got {list(U)}")
        if proto.average_time > proto.hold_time:
            raise ConfigError("protocol.average_time", f"must be <= protocol.hold_time = "
                              f"{proto.hold_time} s, got {proto.average_time}")
        dt_gas, _ = gas_dt_and_substeps(cfg, grid, gas_params_from_config(cfg), dt_dem)
        warnings = check_holds(cfg, dt_gas)
        per_record = record_time(cfg, dt_gas) / dt_dem
        if per_record > MAX_CHUNK_STEPS and not cfg.gas.frozen_bed:
            raise ConfigError("output.series_interval", f"a record of "
                              f"{cfg.output.series_interval:g} s is {per_record:.3g} DEM steps "
                              f"of {dt_dem:.3g} s, one compiled "
                              f"chunk that Ctrl-C and SIGTERM wait for; allowed: at most "
                              f"{MAX_CHUNK_STEPS:.0e} steps, i.e. output.series_interval <= "
                              f"{MAX_CHUNK_STEPS * dt_dem:.3g} s")
        return warnings
    return []


def build_scene(cfg: Config) -> Scene:
    """Validate, insert fibres at random, allocate the neighbour list."""
    check_scene(cfg)
    params = params_from_config(cfg)
    model = model_from_config(cfg)
    d = sphere_diameter(cfg)
    system = dem.make_system(model, params, skin=model.skin)
    dt = time_step(cfg, params)
    dom = cfg.domain
    x = insert_fibres(model.n_fibres, model.n_per_fibre, d, dom.size,
                      dom.insert_height or None, seed=cfg.scene.seed, shape=cfg.fibres.shape,
                      curvature=cfg.fibres.curvature)
    compensated = (cfg.fidelity.precision == "float32" and cfg.fidelity.compensated_positions
                   and not model.rigid)
    state = dem.init_state(system, np.asarray(x), params=params, compensated=compensated)
    return Scene(cfg=cfg, system=system, params=params, dt=dt, state=state)
