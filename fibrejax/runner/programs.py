"""What the runner drives: the DEM alone, or the coupled DEM-CFD step.

A program is a pytree: static fields fix the compiled code (the system), leaves
are traced (parameters, time step), so one compilation serves every value a
sweep or a gradient gives them. Besides ``prepare``/``step`` (used inside jit,
:mod:`.scan`) a program answers the host loop's questions between chunks:
did the neighbour table overflow (``overflowed``), give me a state with a
larger one (``regrow``), is this state sane (``check``, raising
:class:`fibrejax.errors.SimulationError` with what and where; ``sane`` is the same test
inside jit, for the members of an ensemble, :mod:`.ensemble`).
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass, static
from ..coupling.exchange import system_geometry
from ..coupling.step import coupled_step_with_aux
from ..coupling.system import CoupledState, CoupledSystem
from ..dem import system as dem
from ..errors import SimulationError


def _finite(*arrays):
    ok = jnp.bool_(True)
    for a in arrays:
        ok = ok & jnp.all(jnp.isfinite(a))
    return ok


def _below(ke, limit: float):
    return ke < limit if math.isfinite(limit) else jnp.bool_(True)


COUPLED_HINT = ("with the gas, the forces may be what runs away: check drag.constants (a "
                "voidage exponent such as chi0 far from its law's default multiplies the drag "
                "by eps^-chi0), gas.rho_g and gas.mu_g against material.rho")
"""What a stop of a coupled run names besides the DEM step (a drag or a gas far from the
law's defaults blows a bed up at any step)."""


def _check_kinetic_energy(ke: float, limit: float, time: float, coupled: bool = False) -> None:
    if not ke < limit:
        raise SimulationError(f"runaway kinetic energy {ke:.3g} J at t = {time:.4g} s (limit "
                              f"{limit:.3g} J): the step is unstable; reduce dem.dt_fraction "
                              "(or gas.cfl) or check the moduli"
                              + (f"; {COUPLED_HINT}" if coupled else ""))


@pytree_dataclass
class DEMProgram:
    """DEM steps of ``dt`` (s) with an optional constant external force ``f_ext`` [F, n, 3] (N).

    ``max_kinetic_energy`` (J, static): a state above it stops the run (inf = no limit).
    The aux of a step is :class:`fibrejax.dem.system.StepAux` (wall forces).
    """

    system: dem.DEMSystem = static()
    params: object
    dt: jnp.ndarray
    f_ext: jnp.ndarray | None = None
    max_kinetic_energy: float = static(default=math.inf)

    @staticmethod
    def create(system, params, dt, f_ext=None, max_kinetic_energy=math.inf) -> "DEMProgram":
        return DEMProgram(system=system, params=params, dt=jnp.asarray(dt, params.radius.dtype),
                          f_ext=f_ext, max_kinetic_energy=float(max_kinetic_energy))

    @property
    def dem_system(self) -> dem.DEMSystem:
        return self.system

    @property
    def dem_params(self):
        return self.params

    def dem_state(self, state) -> dem.DEMState:
        return state

    def prepare(self, state):
        return None

    def step(self, state, ctx=None):
        return dem.step_with_aux(state, self.system, self.params, self.dt, self.f_ext)

    # -- host side --------------------------------------------------------------------------
    def overflowed(self, state) -> bool:
        return dem.overflowed(state)

    def regrow(self, state):
        return dem.regrow(state, self.system)

    def sane(self, state):
        """Traced: True where :meth:`check` passes (finite spheres, kinetic energy below the limit)."""
        e = dem.energies(state, self.system, self.params)
        return (_finite(state.spheres.x, state.spheres.v)
                & _below(e["kinetic_translational"] + e["kinetic_rotational"],
                         self.max_kinetic_energy))

    def check(self, state, step_index: int) -> None:
        dem.check_finite(state, step_index)
        if math.isfinite(self.max_kinetic_energy):
            e = dem.energies(state, self.system, self.params)
            ke = float(e["kinetic_translational"] + e["kinetic_rotational"])
            _check_kinetic_energy(ke, self.max_kinetic_energy, float(state.time))


@pytree_dataclass
class CoupledProgram:
    """Coupled gas steps of ``dt_gas`` (s), each with csys.n_sub DEM sub-steps.

    The aux of a step is :class:`fibrejax.coupling.step.CoupledAux` (the gas exchange
    and the DEM's mean wall forces). A frozen bed is mapped once per chunk (``prepare``).
    """

    csys: CoupledSystem = static()
    dem_params: object
    gas_params: object
    drag_params: object
    dt_gas: jnp.ndarray
    max_kinetic_energy: float = static(default=math.inf)

    @staticmethod
    def create(csys, dem_params, gas_params, drag_params, dt_gas,
               max_kinetic_energy=math.inf) -> "CoupledProgram":
        return CoupledProgram(csys=csys, dem_params=dem_params, gas_params=gas_params,
                              drag_params=drag_params,
                              dt_gas=jnp.asarray(dt_gas, dem_params.radius.dtype),
                              max_kinetic_energy=float(max_kinetic_energy))

    @property
    def dt(self):
        return self.dt_gas

    @property
    def dem_system(self) -> dem.DEMSystem:
        return self.csys.dem

    def dem_state(self, state: CoupledState) -> dem.DEMState:
        return state.dem

    def prepare(self, state: CoupledState):
        if not self.csys.frozen_bed:
            return None
        x_flat = state.dem.spheres.x.reshape(-1, 3)
        return system_geometry(self.csys, x_flat, self.dem_params.radius)

    def step(self, state: CoupledState, ctx=None):
        return coupled_step_with_aux(state, self.csys, self.dem_params, self.gas_params,
                                          self.drag_params, self.dt_gas, geometry=ctx)

    # -- host side --------------------------------------------------------------------------
    def overflowed(self, state: CoupledState) -> bool:
        return (not self.csys.frozen_bed) and dem.overflowed(state.dem)

    def regrow(self, state: CoupledState) -> CoupledState:
        return state.replace(dem=dem.regrow(state.dem, self.csys.dem))

    def sane(self, state: CoupledState):
        """Traced: True where :meth:`check` passes (finite spheres and gas, kinetic energy below
        the limit)."""
        ok = jnp.bool_(True)
        if state.gas is not None:
            ok = _finite(state.gas.u, state.gas.v, state.gas.w, state.gas.p)
        if not self.csys.frozen_bed:
            d = state.dem
            e = dem.energies(d, self.csys.dem, self.dem_params)
            ok = ok & _finite(d.spheres.x, d.spheres.v) & _below(
                e["kinetic_translational"] + e["kinetic_rotational"], self.max_kinetic_energy)
        return ok

    def check(self, state: CoupledState, step_index: int) -> None:
        bad = [] if state.gas is None else [
            n for n in ("u", "v", "w", "p") if not np.isfinite(np.asarray(getattr(state.gas, n))).all()]
        hint = ("set gas.advection_damping = 1 (grid-scale dissipation for the freeboard's "
                "under-resolved shear layers, docs/gas.md), or reduce gas.cfl"
                if not self.csys.advection_damping else "reduce gas.cfl (or gas.dt)")
        if not self.csys.frozen_bed:
            try:
                dem.check_finite(state.dem, step_index)
            except SimulationError as e:
                if not bad:
                    raise SimulationError(f"{e} {COUPLED_HINT[0].upper()}{COUPLED_HINT[1:]}."
                                          ) from None
                # within a chunk either can poison the other through the drag
                raise SimulationError(f"{e}; the gas field {'/'.join(bad)} is non-finite too: "
                                      f"if the gas went first, {hint}") from None
        if bad:
            raise SimulationError(
                f"non-finite gas field {'/'.join(bad)} by gas step {step_index} "
                f"(t = {float(state.time):.4g} s): the gas flow went unstable; {hint}")
        if math.isfinite(self.max_kinetic_energy) and not self.csys.frozen_bed:
            e = dem.energies(state.dem, self.csys.dem, self.dem_params)
            ke = float(e["kinetic_translational"] + e["kinetic_rotational"])
            _check_kinetic_energy(ke, self.max_kinetic_energy, float(state.time), coupled=True)
