"""Observers: functions ``fn(state, aux, program) -> arrays`` recorded by :class:`SaveAt`.

Each works for the DEM-only and the coupled programs alike (it asks the program
for the DEM part of the state), except those that need the gas. They are plain
module-level functions, so SaveAts built from them hash equal and reuse the
compiled chunk. Any other function of the same signature is an observer too:

    save = SaveAt.of(100, height=observers.bed_height,
                     top_layer=lambda s, a, p: p.dem_state(s).spheres.x[..., 1].max())

(a lambda works, but a new lambda object recompiles the chunk).
"""
from __future__ import annotations

import jax.numpy as jnp

from ..analysis.bed import bed_height as _bed_height
from ..analysis.pressure import inlet_momentum_excess
from ..cfd.projection import pressure_drop as _pressure_drop
from ..dem import system as dem


def time(state, aux, program):
    """Simulated time (s)."""
    return state.time


def positions(state, aux, program):
    """Sphere positions [F, n, 3] (m, unwrapped): the trajectory."""
    return program.dem_state(state).spheres.x


def velocities(state, aux, program):
    """Sphere (half-step) velocities [F, n, 3] (m/s)."""
    return program.dem_state(state).spheres.v


def energies(state, aux, program):
    """Kinetic (translational, rotational), potential and bond elastic energy (J), a dict."""
    return dem.energies(program.dem_state(state), program.dem_system, program.dem_params)


def kinetic_energy(state, aux, program):
    """Translational plus rotational kinetic energy (J)."""
    e = energies(state, aux, program)
    return e["kinetic_translational"] + e["kinetic_rotational"]


def bed_height(state, aux, program):
    """Bed height, eq 4.1 (m)."""
    return _bed_height(program.dem_state(state).spheres.x)


def rms_speed(state, aux, program):
    """Root-mean-square sphere speed (m/s)."""
    v = program.dem_state(state).spheres.v
    return jnp.sqrt(jnp.mean(jnp.sum(v * v, axis=-1)))


def wall_forces(state, aux, program):
    """Force of the spheres on the bottom and top walls at the last step, [2, 3] (N)."""
    a = getattr(aux, "dem", aux)
    return jnp.stack([a.bottom_wall_force, a.top_wall_force])


def pressure_drop(state, aux, program):
    """Gas pressure at the inlet minus at the outlet (Pa), the gas column's head included."""
    csys = program.csys
    return _pressure_drop(state.gas, csys.grid, csys.gas_bc(program.gas_params))


def momentum_budget(state, aux, program):
    """The terms of the vertical momentum budget of gas and spheres after a gas step, a dict:

    - ``pressure_drop``: inlet-plane minus outlet pressure, gas head included (Pa), as
      :func:`pressure_drop`;
    - ``inlet_momentum_flux``: rho_g U^2 <1/eps_in - 1> over the inlet face porosities
      the step's gas used (Pa; :func:`fibrejax.analysis.inlet_momentum_excess`);
    - ``wall_forces``: [2] y components of the force of the spheres on the bottom and
      the top wall, mean over the step's DEM sub-steps (N; zero for a frozen bed).

    Coupled programs with gas only. Recorded after every gas step (``SaveAt.of(1, ...)``)
    their means over a chunk are time means (docs/analysis.md, "Momentum budget").
    """
    gp = program.gas_params
    eps_in = aux.exchange.eps_f[1][:, 0, :]
    a = aux.dem
    return dict(pressure_drop=pressure_drop(state, aux, program),
                inlet_momentum_flux=inlet_momentum_excess(gp.U_in, eps_in, gp.rho_g),
                wall_forces=jnp.stack([a.bottom_wall_force[1], a.top_wall_force[1]]))


def gas_force(state, aux, program):
    """Gas force on every sphere, eq 2.13, [F, n, 3] (N)."""
    return state.gas_force

