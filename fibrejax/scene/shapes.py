"""Fibre shapes at insertion: the sphere centres of one fibre in its own frame.

A shape is a function ``offsets(n, d, curvature) -> [n, 3]`` (m): the centres of
n touching spheres of diameter d (consecutive centres exactly d apart, the bond
length), relative to the fibre's centre, in a body frame whose first axis is the
fibre's main direction. Insertion (:func:`fibrejax.scene.fibres.insert_fibres`)
turns the frame at random. The bonds are incremental (eqs 2.1-2.4), so the shape
a fibre is inserted with is its stress-free shape, and the bonds keep it.

A new shape is one function here (or in a file of its own) plus one registration
in :data:`FIBRE_SHAPES`; ``fibres.shape`` then accepts its name.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..registry import Registry

FIBRE_SHAPES: Registry = Registry("fibre shape")


@FIBRE_SHAPES.register("straight")
def straight(n: int, d: float, curvature: float = 0.0) -> np.ndarray:
    """A straight chain along the first axis: x_k = (k - (n - 1) / 2) d."""
    out = np.zeros((n, 3))
    out[:, 0] = (np.arange(n) - (n - 1) / 2.0) * d
    return out


@FIBRE_SHAPES.register("arc")
def arc(n: int, d: float, curvature: float = 0.0) -> np.ndarray:
    """Centres on a circle of radius R = 1 / curvature in the first two axes, chord d apart.

    The angle between consecutive centres is 2 asin(d / (2 R)); the offsets are taken
    from the centres' mean. A curvature of 0 is the straight chain. Refused when the chain would close on itself
    (total angle above 0.9 of a turn) or d > 2 R.
    """
    if curvature <= 0.0:
        return straight(n, d)
    R = 1.0 / curvature
    if d > 2.0 * R:
        raise ConfigError("fibres.curvature", f"{curvature:g} 1/m is too tight for spheres of "
                          f"{d:.4g} m: the radius must be at least d/2, i.e. curvature <= "
                          f"{2.0 / d:.4g} 1/m")
    step = 2.0 * math.asin(d / (2.0 * R))
    if (n - 1) * step > 0.9 * 2.0 * math.pi:
        raise ConfigError("fibres.curvature", f"{curvature:g} 1/m closes a fibre of {n} spheres "
                          f"on itself; use a curvature below "
                          f"{2.0 * math.sin(0.9 * math.pi / (n - 1)) / d:.4g} 1/m")
    phi = (np.arange(n) - (n - 1) / 2.0) * step
    out = np.zeros((n, 3))
    out[:, 0] = R * np.sin(phi)
    out[:, 1] = R * (1.0 - np.cos(phi))
    return out - out.mean(axis=0)
