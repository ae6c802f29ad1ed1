"""Vector helpers of the contact laws whose values AND gradients stay finite at zero.

A plain sqrt or norm has an infinite or NaN gradient at 0; here the square root
only sees positive arguments ("double where"), so a contact law built from these
has finite gradients at delta <= 0, at zero tangential force and at zero slip.
"""
from __future__ import annotations

import jax.numpy as jnp


def dot(a, b):
    """a . b over the last axis."""
    return jnp.sum(a * b, axis=-1)


def safe_sqrt(x):
    """sqrt(x) for x >= 0 with a zero (not infinite) gradient at x = 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v):
    """|v| over the last axis, gradient 0 at v = 0."""
    return safe_sqrt(dot(v, v))


def unit(v):
    """v / |v|, or the zero vector where v = 0."""
    nrm = safe_norm(v)
    pos = nrm > 0
    return jnp.where(pos[..., None], v / jnp.where(pos, nrm, 1.0)[..., None], 0.0)


def safe_cbrt01(x):
    """x^(1/3) for x in [0, 1]; zero gradient (not infinite) near x = 0."""
    big = x > 1e-12
    return jnp.where(big, jnp.cbrt(jnp.where(big, x, 1.0)), 0.0)


__all__ = ["dot", "safe_sqrt", "safe_norm", "unit", "safe_cbrt01"]
