"""The staggered (MAC) Cartesian grid of the gas phase and its difference operators.

Layout (docs/gas.md, seed paper §2.2 "staggered grid"): the domain is
[0, Lx) x [0, Ly] x [0, Lz), periodic in x and z, bounded in y (inlet at y = 0,
outlet at y = Ly). Cell (i, j, k) has centre ((i+1/2)dx, (j+1/2)dy, (k+1/2)dz).

- scalars (pressure p, porosity eps): cell centres, shape (nx, ny, nz);
- u on x-faces, shape (nx, ny, nz): u[i] sits at x = i dx (left face of cell i);
- v on y-faces, shape (nx, ny+1, nz): v[:, j] sits at y = j dy (j = 0 inlet, j = ny outlet);
- w on z-faces, shape (nx, ny, nz): w[..., k] sits at z = k dz.

A "face tuple" is (fx, fy, fz) with these three shapes. All lengths in metres.
"""
from __future__ import annotations

import math
import operator

import jax.numpy as jnp

from .._pytree import pytree_dataclass, static


@pytree_dataclass
class Grid:
    """Uniform MAC grid (all fields static: the grid fixes the compiled program).

    Attributes:
      shape: (nx, ny, nz) number of cells; nx, nz >= 1, ny >= 2 (the inlet
        pressure is extrapolated from the first two cell rows).
      lengths: (Lx, Ly, Lz) domain size in m, each > 0.
    """

    shape: tuple = static()
    lengths: tuple = static()

    def __post_init__(self):
        try:
            shape = tuple(operator.index(n) for n in self.shape)
        except TypeError:
            shape = ()
        lengths = tuple(self.lengths)
        if len(shape) != 3 or any(isinstance(n, bool) for n in self.shape):
            raise ValueError(f"Grid.shape must be three integers (nx, ny, nz), got {self.shape!r}")
        if shape[0] < 1 or shape[2] < 1 or shape[1] < 2:
            raise ValueError(f"Grid.shape needs nx >= 1, ny >= 2, nz >= 1, got {shape}")
        if len(lengths) != 3:
            raise ValueError(f"Grid.lengths must be (Lx, Ly, Lz), got {self.lengths!r}")
        lengths = tuple(float(L) for L in lengths)
        if not all(math.isfinite(L) and L > 0.0 for L in lengths):
            raise ValueError(f"Grid.lengths must be finite and > 0 (m), got {lengths}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "lengths", lengths)

    # --- sizes -----------------------------------------------------------------
    @property
    def spacing(self) -> tuple:
        """(dx, dy, dz) in m."""
        return tuple(L / n for L, n in zip(self.lengths, self.shape))

    @property
    def cell_volume(self) -> float:
        """dx dy dz (m^3)."""
        dx, dy, dz = self.spacing
        return dx * dy * dz

    @property
    def n_cells(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def face_shapes(self) -> tuple:
        """Shapes of the x-, y- and z-face arrays."""
        nx, ny, nz = self.shape
        return ((nx, ny, nz), (nx, ny + 1, nz), (nx, ny, nz))

    # --- coordinates -------------------------------------------------------------
    def centres_1d(self):
        """Cell-centre coordinates along x, y, z (three 1-D arrays, m)."""
        return tuple((jnp.arange(n) + 0.5) * d for n, d in zip(self.shape, self.spacing))

    def faces_1d(self):
        """Face coordinates: x = i dx (nx), y = j dy (ny+1), z = k dz (nz) (m)."""
        (nx, ny, nz), (dx, dy, dz) = self.shape, self.spacing
        return (jnp.arange(nx) * dx, jnp.arange(ny + 1) * dy, jnp.arange(nz) * dz)

    def cell_mesh(self):
        """(X, Y, Z) coordinates of the cell centres, each of shape (nx, ny, nz)."""
        return tuple(jnp.meshgrid(*self.centres_1d(), indexing="ij"))

    def face_mesh(self, axis: int):
        """(X, Y, Z) coordinates of the faces normal to ``axis`` (0, 1 or 2)."""
        if axis not in (0, 1, 2):
            raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
        c = list(self.centres_1d())
        c[axis] = self.faces_1d()[axis]
        return tuple(jnp.meshgrid(*c, indexing="ij"))

    # --- allocation -----------------------------------------------------------------
    def zeros_cells(self, dtype=None):
        return jnp.zeros(self.shape, dtype=dtype or jnp.result_type(float))

    def zeros_faces(self, dtype=None):
        dtype = dtype or jnp.result_type(float)
        return tuple(jnp.zeros(s, dtype=dtype) for s in self.face_shapes)

    def full_faces(self, value, dtype=None):
        dtype = dtype or jnp.result_type(float)
        return tuple(jnp.full(s, value, dtype=dtype) for s in self.face_shapes)


def check_face_tuple(faces, grid: Grid, name: str):
    """Raise ValueError unless ``faces`` is a face tuple of ``grid``'s shapes."""
    if not isinstance(faces, (tuple, list)) or len(faces) != 3:
        raise ValueError(f"{name} must be a face tuple (fx, fy, fz)")
    for f, s, c in zip(faces, grid.face_shapes, "xyz"):
        if tuple(jnp.shape(f)) != s:
            raise ValueError(f"{name}: {c}-face array must have shape {s}, got {tuple(jnp.shape(f))}")


def divergence(faces, grid: Grid):
    """Discrete divergence of a face field at cell centres (field units / m).

    (div F)_ijk = (Fx[i+1]-Fx[i])/dx + (Fy[j+1]-Fy[j])/dy + (Fz[k+1]-Fz[k])/dz,
    periodic in x and z; the y-faces array contains both boundary faces, so
    this needs no boundary condition. Applied to eps_f u it is the discrete
    volume flux balance of eq 2.14 (per unit volume, 1/s).
    """
    fx, fy, fz = faces
    dx, dy, dz = grid.spacing
    return ((jnp.roll(fx, -1, axis=0) - fx) / dx
            + (fy[:, 1:, :] - fy[:, :-1, :]) / dy
            + (jnp.roll(fz, -1, axis=2) - fz) / dz)


def face_average_of_cells(c, grid: Grid):
    """Arithmetic mean of a cell field onto the faces (a face tuple).

    Interior faces take the mean of the two neighbouring cells; the inlet and
    outlet y-faces take the value of the adjacent cell (zero-gradient). A
    convenience for gas-only scenes and tests; the coupling supplies its own
    kernel-consistent face porosity.
    """
    cx = 0.5 * (c + jnp.roll(c, 1, axis=0))
    cz = 0.5 * (c + jnp.roll(c, 1, axis=2))
    cy = jnp.concatenate([c[:, :1], 0.5 * (c[:, 1:] + c[:, :-1]), c[:, -1:]], axis=1)
    return (cx, cy, cz)
