"""Mapping kernels of the sphere <-> grid transfer (eqs 2.13-2.16), by name.

A kernel is the 1-D weight function whose tensor product over x, y, z gives
the weights W_sf of a sphere to the lattice nodes (cell centres or faces) of
:mod:`fibrejax.coupling.mapping`. ``KERNELS.get(name)`` gives a
:class:`MappingKernel` with

* ``support``: nodes per axis (static), and
* ``stencil(s)``: for positions ``s`` in node units (node j at s = j), the first
  node of each stencil, int [N], and the weights of the ``support`` consecutive
  nodes from it, [N, support]; every row sums to 1.

Registered kernels:

* ``"cic"``: trilinear cloud-in-cell, the 1-D hat ``max(0, 1 - |s - j|)``; 2 nodes
  per axis, 8 per sphere. The lowest-order kernel that is continuous in the
  sphere position (no force jumps when a sphere crosses a cell boundary),
  reproduces linear fields exactly and keeps the support to one cell per side.
  For uniform random sphere positions it cuts the standard deviation of the
  cell porosity to sqrt(8/27) = 0.54 of the single-cell (nearest-grid-point) value.
* ``"tsc"``: triangular-shaped cloud, the quadratic B-spline over 3 nodes per
  axis, 27 per sphere. Continuous first derivative in the position,
  linear-exact, porosity noise sqrt((11/20)^3) = 0.41 of nearest-grid-point.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..registry import Registry

KERNELS: Registry = Registry("mapping kernel")


class MappingKernel:
    """A 1-D mapping kernel: ``support`` nodes per axis and its ``stencil``."""

    name: str = ""
    support: int = 0

    @staticmethod
    def stencil(s):
        """(first node [N] int32, weights [N, support]) of positions s [N] in node units."""
        raise NotImplementedError


@KERNELS.register("cic")
class CloudInCell(MappingKernel):
    """Linear hat on the two nearest nodes: weights (1 - f, f), f = s - floor(s)."""

    name = "cic"
    support = 2

    @staticmethod
    def stencil(s):
        j0 = jnp.floor(s)
        f = s - j0
        return j0.astype(jnp.int32), jnp.stack([1.0 - f, f], axis=-1)


@KERNELS.register("tsc")
class TriangularShapedCloud(MappingKernel):
    """Quadratic B-spline on the three nearest nodes around j0 = round(s), t = s - j0:
    weights ((1/2 - t)^2 / 2, 3/4 - t^2, (1/2 + t)^2 / 2)."""

    name = "tsc"
    support = 3

    @staticmethod
    def stencil(s):
        j0 = jnp.floor(s + 0.5)
        t = s - j0  # in [-1/2, 1/2)
        w = jnp.stack([0.5 * (0.5 - t) ** 2, 0.75 - t ** 2, 0.5 * (0.5 + t) ** 2], axis=-1)
        return (j0 - 1.0).astype(jnp.int32), w


__all__ = ["KERNELS", "MappingKernel", "CloudInCell", "TriangularShapedCloud"]
