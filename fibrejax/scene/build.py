"""From a validated config to the static system, traced parameters and initial state."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ..dem import system as dem
from ..dem.timestep import choose_time_step
from ..errors import ConfigError
from ..params import DEMModel, DEMParams, Domain, equal_volume_sphere_diameter
from .fibres import check_fits, insert_fibres


@dataclasses.dataclass(frozen=True)
class Scene:
    """A built scene: static system, traced parameters, initial state and DEM step."""

    cfg: dict
    system: dem.DEMSystem
    params: DEMParams
    dt: float
    state: dem.DEMState

    @property
    def model(self) -> DEMModel:
        return self.system.model


def sphere_diameter(cfg: dict) -> float:
    f = cfg["fibres"]
    if f["sphere_diameter"] > 0:
        return f["sphere_diameter"]
    return equal_volume_sphere_diameter(f["d_eq"], f["spheres_per_fibre"])


def params_from_config(cfg: dict) -> DEMParams:
    m = cfg["material"]
    d = sphere_diameter(cfg)
    return DEMParams.create(
        radius=d / 2.0, rho=m["rho"], E_c=m["E_c"], nu_c=m["nu"], mu=m["mu"],
        mu_wall=m["mu_wall"], beta_c=m["beta_c"], E_b=m["E_b"], zeta=m["zeta"],
        beta_b=m["beta_b"], gravity=(0.0, -cfg["domain"]["gravity"], 0.0))


def model_from_config(cfg: dict) -> DEMModel:
    f, dom, d = cfg["fibres"], cfg["domain"], cfg["dem"]
    return DEMModel(n_fibres=f["n_fibres"], n_per_fibre=f["spheres_per_fibre"],
                    domain=Domain(lengths=tuple(dom["size"]), top_wall=True),
                    tangential=d["tangential"], skin=d["skin"] * sphere_diameter(cfg), walls=True)


def check_scene(cfg: dict) -> None:
    """All static checks that need no arrays (sizes, fits, time step)."""
    d = sphere_diameter(cfg)
    f, dom = cfg["fibres"], cfg["domain"]
    H = dom["insert_height"] or dom["size"][1]
    check_fits(f["n_fibres"], f["spheres_per_fibre"], d, dom["size"], H)
    if dom["size"][1] < 4 * d:
        raise ConfigError("domain.size", f"height {dom['size'][1]:.4g} m must be >= 4 sphere diameters ({4*d:.4g} m)")
    choose_time_step(params_from_config(cfg), f["spheres_per_fibre"] > 1,
                     fraction=cfg["dem"]["dt_fraction"], dt=cfg["dem"]["dt"] or None)
    if cfg["gas"]["enabled"]:
        from .gasbuild import grid_from_config
        grid_from_config(cfg, d)
        proto = cfg["protocol"]
        U = proto["velocities"]
        if any(b <= a for a, b in zip(U, U[1:])):
            raise ConfigError("protocol.velocities", f"must be strictly ascending (m/s), got {U}")
        if proto["average_time"] > proto["hold_time"]:
            raise ConfigError("protocol.average_time", f"must be <= protocol.hold_time = "
                              f"{proto['hold_time']} s, got {proto['average_time']}")


def build_scene(cfg: dict) -> Scene:
    """Validate, insert fibres at random, allocate the neighbour list."""
    check_scene(cfg)
    params = params_from_config(cfg)
    model = model_from_config(cfg)
    d = sphere_diameter(cfg)
    system = dem.make_system(model, params, skin=model.skin)
    dt = choose_time_step(params, model.has_bonds, fraction=cfg["dem"]["dt_fraction"],
                          dt=cfg["dem"]["dt"] or None)
    dom = cfg["domain"]
    x = insert_fibres(model.n_fibres, model.n_per_fibre, d, dom["size"],
                      dom["insert_height"] or None, seed=cfg["scene"]["seed"])
    state = dem.init_state(system, jnp.asarray(x))
    return Scene(cfg=cfg, system=system, params=params, dt=dt, state=state)
