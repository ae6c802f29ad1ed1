"""Outlet conditions of the gas at y = Ly, by name (``GasBC.outlet``).

``OUTLETS.get(name)`` gives an :class:`Outlet`, which supplies what the
boundary helpers of :mod:`fibrejax.cfd.boundary` and the pressure solver need:

* ``dirichlet_pressure``: whether the outlet plane carries p = p_out (then the
  outlet y-face velocity is an unknown of the momentum equation), or is an
  impermeable lid with a Neumann pressure condition (its face velocity is 0);
* ``closed``: whether no face carries a pressure condition, so the pressure is
  fixed only up to a constant (its mean is set to 0);
* ``normal_ghost(v)``: the ghost row of the y-face velocity v above the outlet face;
* ``prescribe(v)``: v with the outlet-face velocity the condition prescribes.

Registered conditions:

* ``"pressure"`` (default, seed paper §3): zero-gradient velocity across the
  plane and p = p_out on it;
* ``"wall"``: an impermeable slip lid (v = 0, zero-gradient u and w, Neumann
  pressure). With U_in = 0 the domain is a closed box, e.g. for the Taylor-Green
  vortex.
"""
from __future__ import annotations

from ..registry import Registry

OUTLETS: Registry = Registry("outlet condition")


class Outlet:
    """An outlet condition at y = Ly (see the module docstring)."""

    name: str = ""
    dirichlet_pressure: bool = True
    closed: bool = False

    @staticmethod
    def normal_ghost(v):
        """Ghost row (nx, 1, nz) of v (nx, ny+1, nz) above the outlet face (m/s)."""
        raise NotImplementedError

    @staticmethod
    def prescribe(v):
        """v (nx, ny+1, nz) with the outlet face set where the condition prescribes it."""
        raise NotImplementedError


@OUTLETS.register("pressure")
class PressureOutlet(Outlet):
    """Zero-gradient velocity, v[ny+1] = v[ny]; Dirichlet pressure p_out on the plane."""

    name = "pressure"
    dirichlet_pressure = True
    closed = False

    @staticmethod
    def normal_ghost(v):
        return v[:, -1:]

    @staticmethod
    def prescribe(v):
        return v


@OUTLETS.register("wall")
class WallOutlet(Outlet):
    """Impermeable slip lid: v[ny] = 0, odd reflection v[ny+1] = -v[ny-1]; Neumann pressure."""

    name = "wall"
    dirichlet_pressure = False
    closed = True

    @staticmethod
    def normal_ghost(v):
        return -v[:, -2:-1]

    @staticmethod
    def prescribe(v):
        return v.at[:, -1, :].set(0.0)


__all__ = ["OUTLETS", "Outlet", "PressureOutlet", "WallOutlet"]
