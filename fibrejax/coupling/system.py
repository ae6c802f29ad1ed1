"""The static description of a coupled DEM-CFD scene and the state that evolves in it.

:class:`CoupledSystem` fixes the compiled program: the DEM system, the gas grid,
the drag law and mapping kernel (by registered name), the two clocks' ratio
n_sub, whether the bed is frozen, the gas solver's tolerances and the gas
boundary conditions (inlet tangential kind and outlet kind, by name; the inlet
velocity U_in stays traced in :class:`fibrejax.cfd.projection.GasParams`).
:class:`CoupledState` holds everything that evolves. See docs/coupling.md.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import defaults
from .._pytree import pytree_dataclass, static
from ..cfd.boundary import INLET_TANGENTIAL, GasBC
from ..cfd.grid import Grid
from ..cfd.outlets import OUTLETS
from ..cfd.projection import GasParams, GasState
from ..dem import system as dem
from .drag import DRAG_LAWS
from .kernels import KERNELS
from .mapping import EPS_MIN, PorosityKnobs

NO_KNOBS = (1.0, 1.0, 0.0)
"""(volume_scale, scale, offset) of unadjusted porosity."""


@pytree_dataclass
class CoupledSystem:
    """Static description of a coupled scene (fixes the compiled program).

    Attributes:
      dem: the :class:`fibrejax.dem.system.DEMSystem`.
      grid: the gas :class:`Grid` (lengths equal to the DEM domain), or None for
        a dry scene (DEM only, no gas).
      drag: drag-law name, registered in :data:`fibrejax.coupling.drag.DRAG_LAWS`.
      kernel: mapping-kernel name, registered in :data:`fibrejax.coupling.kernels.KERNELS`.
      n_sub: DEM sub-steps per gas step (dt_dem = dt_gas / n_sub), see
        :func:`fibrejax.coupling.timestep.two_clocks`.
      frozen_bed: True for a fixed bed: no DEM, spheres held at rest, gas only.
      eps_min: porosity floor of the mapping (mapping.EPS_MIN).
      gas_tol: pressure-solver relative residual (None = 1e-10 float64 / 1e-5 float32).
      maxiter: pressure-solver iteration cap per RK stage.
      inlet_tangential: gas inlet condition on u, w at y = 0, "no-slip" or "slip"
        (:class:`fibrejax.cfd.boundary.GasBC`).
      outlet: gas outlet condition at y = Ly, registered in
        :data:`fibrejax.cfd.outlets.OUTLETS` ("pressure" or "wall").
      porosity: (volume_scale, scale, offset) of the mapped porosity
        (:class:`fibrejax.coupling.mapping.PorosityKnobs`); (1, 1, 0) = none.
      advection_damping: kappa in [0, 1] of the gas's grid-scale advection dissipation
        (:func:`fibrejax.cfd.projection.advection_term`), acting where the gas is dilute
        (:func:`fibrejax.cfd.projection.damping_weight`); 0 = central differences alone.
    The defaults of drag, kernel and advection_damping are the config's
    (:mod:`fibrejax.defaults`), so a system built without them runs the scheme a run does.
    """

    dem: dem.DEMSystem = static()
    grid: Grid | None = static()
    drag: str = static(default=defaults.DRAG_LAW)
    kernel: str = static(default=defaults.MAPPING_KERNEL)
    n_sub: int = static(default=1)
    frozen_bed: bool = static(default=False)
    eps_min: float = static(default=EPS_MIN)
    gas_tol: float | None = static(default=None)
    maxiter: int = static(default=200)
    inlet_tangential: str = static(default="no-slip")
    outlet: str = static(default="pressure")
    porosity: tuple = static(default=NO_KNOBS)
    advection_damping: float = static(default=defaults.ADVECTION_DAMPING)

    @property
    def dry(self) -> bool:
        return self.grid is None

    @property
    def porosity_knobs(self) -> PorosityKnobs | None:
        """The porosity knobs as constants, or None when they are the identity (1, 1, 0)."""
        return None if self.porosity == NO_KNOBS else PorosityKnobs.create(*self.porosity)

    def gas_bc(self, gas_params: GasParams) -> GasBC:
        """The gas boundary conditions: this system's kinds with the traced U_in (m/s)."""
        return GasBC.create(gas_params.U_in, inlet_tangential=self.inlet_tangential,
                            outlet=self.outlet)


@pytree_dataclass
class CoupledState:
    """Everything that evolves in a coupled run.

    Attributes:
      dem: :class:`DEMState` (positions at t, half-step velocities, contacts, ...).
      gas: :class:`GasState` at t (None for a dry scene).
      eps_c: cell porosity at the current sphere positions, (nx, ny, nz) (None if dry).
      gas_force: F_gs on every sphere (eq 2.13), [F, n, 3] (N); the spheres hold it
        constant over the next dt_gas.
      time: simulated time (s).
    """

    dem: dem.DEMState
    gas: GasState | None
    eps_c: jnp.ndarray | None
    gas_force: jnp.ndarray
    time: jnp.ndarray


def _one_of(value, known, name):
    if value not in known:
        raise ValueError(f"{name} must be one of {tuple(known)}, got {value!r}")


def make_coupled_system(dem_system: dem.DEMSystem, grid: Grid | None,
                        drag: str = defaults.DRAG_LAW, kernel: str = defaults.MAPPING_KERNEL,
                        n_sub: int = 1, frozen_bed: bool = False,
                        eps_min: float = EPS_MIN, gas_tol: float | None = None,
                        maxiter: int = 200, inlet_tangential: str = "no-slip",
                        outlet: str = "pressure", porosity=NO_KNOBS,
                        advection_damping: float = defaults.ADVECTION_DAMPING) -> CoupledSystem:
    """Check and bundle the static pieces of a coupled scene.

    The gas grid must span the DEM domain exactly (same Lx, Ly, Lz), because
    the mapping wraps positions with the grid's periods. grid=None is a dry
    scene (then frozen_bed must be False). Names are checked against their
    registries. Raises ValueError naming the bad argument.
    """
    _one_of(drag, DRAG_LAWS, "drag")
    _one_of(kernel, KERNELS, "kernel")
    _one_of(inlet_tangential, INLET_TANGENTIAL, "inlet_tangential")
    _one_of(outlet, OUTLETS, "outlet")
    if isinstance(n_sub, bool) or not isinstance(n_sub, (int, np.integer)) or n_sub < 1:
        raise ValueError(f"n_sub must be an integer >= 1, got {n_sub!r}")
    if not (isinstance(eps_min, (int, float)) and 0.0 < eps_min < 1.0):
        raise ValueError(f"eps_min must be in (0, 1), got {eps_min!r}")
    if isinstance(maxiter, bool) or not isinstance(maxiter, int) or maxiter < 1:
        raise ValueError(f"maxiter must be an integer >= 1, got {maxiter!r}")
    if gas_tol is not None and not (isinstance(gas_tol, (int, float)) and 0.0 < gas_tol < 1.0):
        raise ValueError(f"gas_tol must be None or in (0, 1), got {gas_tol!r}")
    if (isinstance(advection_damping, bool) or not isinstance(advection_damping, (int, float))
            or not 0.0 <= advection_damping <= 1.0):
        raise ValueError(f"advection_damping must be a number in [0, 1], got {advection_damping!r}")
    porosity = tuple(float(v) for v in porosity)
    if len(porosity) != 3 or not (porosity[0] > 0 and porosity[1] > 0
                                  and all(np.isfinite(porosity))):
        raise ValueError(f"porosity must be (volume_scale > 0, scale > 0, offset), finite, "
                         f"got {porosity!r}")
    if grid is None:
        if frozen_bed:
            raise ValueError("frozen_bed=True needs a gas grid (a frozen dry scene does nothing)")
    else:
        dom = tuple(float(v) for v in dem_system.model.domain.lengths)
        if len(grid.lengths) != 3 or not np.allclose(grid.lengths, dom, rtol=1e-12, atol=0.0):
            raise ValueError(f"grid.lengths {tuple(grid.lengths)} must equal the DEM domain "
                             f"lengths {dom} (m)")
    return CoupledSystem(dem=dem_system, grid=grid, drag=drag, kernel=kernel, n_sub=int(n_sub),
                         frozen_bed=bool(frozen_bed), eps_min=float(eps_min),
                         gas_tol=None if gas_tol is None else float(gas_tol), maxiter=maxiter,
                         inlet_tangential=inlet_tangential, outlet=outlet, porosity=porosity,
                         advection_damping=float(advection_damping))


__all__ = ["CoupledSystem", "CoupledState", "make_coupled_system", "NO_KNOBS"]
