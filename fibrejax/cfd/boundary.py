"""Boundary conditions of the gas, as data.

x and z are periodic (seed paper §3). The two y-boundaries are described by a
small pytree, :class:`GasBC`, and every operator that needs a boundary value
asks the helpers below for it, so there are no special cases elsewhere:

- inlet, y = 0: uniform superficial velocity U_in, i.e. the interstitial normal
  velocity v = U_in / eps_f on the inlet face (eps_f the face porosity there);
  tangential velocity "no-slip" (u = w = 0 on the plane, the seed paper's purely
  vertical inflow, default) or "slip" (zero normal gradient). The pressure
  correction has a homogeneous Neumann condition there (v is prescribed).
- outlet, y = Ly: a condition registered in :data:`fibrejax.cfd.outlets.OUTLETS`:
  "pressure" (default, seed paper §3): zero-gradient velocity (u, w and v copied
  across the plane) and Dirichlet reference pressure p = p_out on the outlet
  face (p_out = 0 by default); or "wall": an impermeable slip lid (v = 0,
  zero-gradient u, w, Neumann pressure). With a wall and U_in = 0 the domain is
  a closed box and the pressure is fixed only up to a constant (its mean is set
  to 0); this case exists for closed-box tests such as the Taylor-Green vortex.

Ghost values (cell rows outside y in [0, Ly]) for the cell-row fields u, w:
  Dirichlet 0 on the plane -> ghost = -first row (linear interpolation gives 0);
  zero gradient            -> ghost = first/last row.
"""
from __future__ import annotations

import jax.numpy as jnp

from .._pytree import pytree_dataclass, static
from .grid import Grid
from .outlets import OUTLETS, Outlet

INLET_TANGENTIAL = ("no-slip", "slip")


@pytree_dataclass
class GasBC:
    """Conditions on the y-boundaries (x and z are always periodic).

    Attributes:
      U_in: superficial gas velocity through the inlet y = 0 (m/s), traced.
      p_out: outlet reference pressure (Pa), traced; used by the "pressure" outlet.
      inlet_tangential: "no-slip" (u = w = 0 at y = 0) or "slip" (zero gradient).
      outlet: a name in :data:`fibrejax.cfd.outlets.OUTLETS`, "pressure" (zero-gradient
        velocity, p = p_out) or "wall" (slip lid).
    """

    U_in: jnp.ndarray
    p_out: jnp.ndarray
    inlet_tangential: str = static(default="no-slip")
    outlet: str = static(default="pressure")

    def __post_init__(self):
        if self.inlet_tangential not in INLET_TANGENTIAL:
            raise ValueError(f"GasBC.inlet_tangential must be one of {INLET_TANGENTIAL}, "
                             f"got {self.inlet_tangential!r}")
        if self.outlet not in OUTLETS:
            raise ValueError(f"GasBC.outlet must be one of {OUTLETS.names()}, "
                             f"got {self.outlet!r}")

    @staticmethod
    def create(U_in, p_out=0.0, inlet_tangential="no-slip", outlet="pressure") -> "GasBC":
        f = lambda x: jnp.asarray(x, dtype=jnp.result_type(float))
        return GasBC(U_in=f(U_in), p_out=f(p_out), inlet_tangential=inlet_tangential,
                     outlet=outlet)

    @staticmethod
    def from_params(params, **kwargs) -> "GasBC":
        """The seed paper's conditions with U_in taken from :class:`GasParams`."""
        return GasBC.create(params.U_in, **kwargs)

    @property
    def outlet_condition(self) -> Outlet:
        """The registered :class:`~fibrejax.cfd.outlets.Outlet` named by ``outlet``."""
        return OUTLETS.get(self.outlet)

    @property
    def pressure_outlet(self) -> bool:
        """True when the outlet plane carries the Dirichlet pressure p_out."""
        return self.outlet_condition.dirichlet_pressure

    @property
    def closed(self) -> bool:
        """True when no face carries a pressure condition (null space = constants)."""
        return self.outlet_condition.closed


# --- velocity ghost values --------------------------------------------------------

def pad_tangential(f, bc: GasBC):
    """Cell-row field u or w of shape (nx, ny, nz) -> (nx, ny+2, nz) with y ghosts.

    Row 0 of the result is the ghost below the inlet, row ny+1 the ghost above
    the outlet (zero gradient for both outlet kinds).
    """
    lo = -f[:, :1] if bc.inlet_tangential == "no-slip" else f[:, :1]
    hi = f[:, -1:]
    return jnp.concatenate([lo, f, hi], axis=1)


def pad_normal(v, bc: GasBC):
    """y-face field v of shape (nx, ny+1, nz) -> (nx, ny+2, nz) with a ghost above the outlet.

    The ghost is the outlet condition's (pressure outlet: zero gradient,
    v[ny+1] = v[ny]; wall: odd reflection, v[ny+1] = -v[ny-1]). The inlet face
    itself is prescribed, so no ghost is needed below it.
    """
    return jnp.concatenate([v, bc.outlet_condition.normal_ghost(v)], axis=1)


def inlet_velocity(eps_face_y, bc: GasBC):
    """Interstitial inlet velocity v = U_in / eps_f on the face y = 0, shape (nx, nz) (m/s)."""
    return bc.U_in / eps_face_y[:, 0, :]


def apply_velocity_bc(v, eps_face_y, bc: GasBC):
    """Overwrite the prescribed normal velocities: inlet face, and the outlet face where
    the outlet condition prescribes it (the lid of a wall outlet)."""
    v = v.at[:, 0, :].set(inlet_velocity(eps_face_y, bc))
    return bc.outlet_condition.prescribe(v)


# --- pressure gradients --------------------------------------------------------------

def correction_gradient(p, grid: Grid, bc: GasBC):
    """Gradient of p on faces with HOMOGENEOUS boundary conditions (Pa/m).

    The operator of the pressure equation: periodic differences in x and z;
    interior y-faces (p[j] - p[j-1]) / dy; inlet face 0 (Neumann: v is
    prescribed); outlet face (0 - p[ny-1]) / (dy/2) for the pressure outlet
    (Dirichlet on the plane, half-cell distance), 0 for a wall.
    """
    dx, dy, dz = grid.spacing
    gx = (p - jnp.roll(p, 1, axis=0)) / dx
    gz = (p - jnp.roll(p, 1, axis=2)) / dz
    zero = jnp.zeros_like(p[:, :1])
    top = -p[:, -1:] / (0.5 * dy) if bc.pressure_outlet else zero
    gy = jnp.concatenate([zero, (p[:, 1:] - p[:, :-1]) / dy, top], axis=1)
    return gx, gy, gz


def face_gradient(p, grid: Grid, bc: GasBC):
    """Physical pressure gradient on every face, boundary faces included (Pa/m).

    Interior faces: central differences of the cell-centre pressure. Outlet
    face of a pressure outlet: (p_out - p[ny-1]) / (dy/2), the gradient its
    momentum equation uses. Faces whose velocity is prescribed (the inlet, and
    the lid of a wall outlet) take the gradient of the adjacent interior face,
    i.e. p is extrapolated linearly across them, consistent with
    :func:`inlet_pressure`.
    """
    dx, dy, dz = grid.spacing
    gx = (p - jnp.roll(p, 1, axis=0)) / dx
    gz = (p - jnp.roll(p, 1, axis=2)) / dz
    inner = (p[:, 1:] - p[:, :-1]) / dy
    if bc.pressure_outlet:
        top = (bc.p_out - p[:, -1:]) / (0.5 * dy)
    else:
        top = inner[:, -1:]
    gy = jnp.concatenate([inner[:, :1], inner, top], axis=1)
    return gx, gy, gz


def inlet_pressure(p):
    """Pressure on the inlet plane y = 0, shape (nx, nz) (Pa).

    Linear extrapolation from the first two cell centres (y = dy/2, 3dy/2):
    p(0) = (3 p[0] - p[1]) / 2, second-order accurate and exact for the linear
    (hydrostatic or Darcy) profiles of a uniform region next to the inlet.
    """
    return 1.5 * p[:, 0, :] - 0.5 * p[:, 1, :]
