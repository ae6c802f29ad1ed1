"""Fibre orientation angle theta and its distribution (section 4.2, fig 8).

theta is the angle between a fibre's axis, the line joining the centres of
its two end spheres (fig 8a), and the streamwise direction y. It is folded
into [0, 90] degrees: the axis has no sign. theta = 0 is a vertical fibre,
theta = 90 a horizontal one.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._checks import check_positions, check_range
from .geometry import end_to_end_vectors, safe_norm
from .timeseries import probability_density


def orientation_angles(x):
    """Orientation angle theta of each fibre (degrees, in [0, 90]), fig 8(a).

    theta = atan2(|d - (d.e_y) e_y|, |d.e_y|) with d = x_n - x_1 the end-to-end
    vector, i.e. arccos(|d_y| / |d|), computed through atan2 so that it stays
    accurate near 0 and 90 degrees. For a bent flexible fibre this is the angle
    of its end-to-end chord, the paper's definition for stiff fibres.

    Args:
      x: sphere positions [..., F, n, 3] (m) with n >= 2 (a single sphere has
        no axis; ValueError otherwise).
    Returns:
      theta [..., F] (deg).
    """
    check_positions("x", x, min_per_fibre=2)
    d = end_to_end_vectors(x)
    along = jnp.abs(d[..., 1])
    across = safe_norm(d[..., jnp.array([0, 2])])
    return jnp.degrees(jnp.arctan2(across, along))


def orientation_pdf(theta, bins=18):
    """Probability density of theta over [0, 90] deg (fig 8c), in 1/deg.

    Histogram of all given angles (every axis of ``theta`` is pooled, so a time
    series [T, F] gives the time-averaged distribution) normalised so that
    sum(density * bin_width) = 1. theta = 90 falls in the last bin.

    Args:
      theta: angles (deg), any shape, values in [0, 90].
      bins: number of equal bins over [0, 90] (static int).
    Returns:
      (density [bins] (1/deg), edges [bins + 1] (deg)).
    """
    return probability_density(theta, bins=bins, value_range=(0.0, 90.0))


def vertical_fraction(theta, theta_max=45.0):
    """Fraction of fibres aligned with the flow, 0 <= theta <= theta_max (fig 8d).

    The paper's "vertically aligned" fibres have theta in [0, 45] deg (the bound
    is inclusive here). Taken over the last axis, so theta [T, F] gives the time
    series of fig 8(b). An isotropic 3-D orientation distribution gives
    1 - cos(theta_max) = 0.293 at 45 deg.

    Args:
      theta: angles [..., F] (deg).
      theta_max: upper bound (deg), in [0, 90].
    Returns:
      fraction [...] (dimensionless, in [0, 1]).
    """
    check_range("theta_max", theta_max, 0.0, 90.0, closed=True)
    theta = jnp.asarray(theta)
    return jnp.mean((theta <= theta_max).astype(theta.dtype), axis=-1)


THETA_RANGES = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)   # deg: fig 8b's ranges, chosen here


def orientation_fractions(theta, edges=THETA_RANGES):
    """Fraction of fibres with theta in each range [e_k, e_k+1) of ``edges`` (the last range
    closed), fig 8(b): the time evolution of the fractions in "specified ranges" (the paper
    does not list its ranges; fibrejax takes 15 deg steps). Over the last axis: theta [T, F]
    gives [T, len(edges) - 1]; the fractions of ranges that tile [0, 90] sum to 1, and
    those of 0-15, 15-30 and 30-45 sum to vertical_fraction(theta) (but for fibres at
    exactly 45 deg).

    Args:
      theta: angles [..., F] (deg), in [0, 90].
      edges: increasing range bounds (deg), in [0, 90].
    Returns:
      fractions [..., len(edges) - 1] (dimensionless).
    """
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0) or e[0] < 0 or e[-1] > 90:
        raise ValueError(f"edges must increase within [0, 90] deg, got {list(edges)}")
    theta = jnp.asarray(theta)
    k = jnp.searchsorted(jnp.asarray(e), theta, side="right") - 1
    k = jnp.where(theta == e[-1], e.size - 2, k)          # the last range is closed
    one_hot = (k[..., None] == jnp.arange(e.size - 1)).astype(theta.dtype)
    return jnp.mean(one_hot, axis=-2)

