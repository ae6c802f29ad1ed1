"""3-vectors as tuples of component arrays, and helpers whose values AND gradients stay finite.

The contact, wall and bond kernels work on a batch of vectors as three arrays of
the batch's shape, ``v = (v_x, v_y, v_z)`` (structure of arrays), never as one
``[..., 3]`` array: on a CPU every operation is then a vectorised loop over the
batch (a size-3 minor axis is a scalar loop, and its sums are slow reductions),
on a GPU the same code is a handful of elementwise kernels. :func:`split` and
:func:`join` convert at the boundaries of the public ``[..., 3]`` functions.

A plain sqrt or norm has an infinite or NaN gradient at 0; here the square root
only sees positive arguments ("double where"), so a contact law built from these
has finite gradients at delta <= 0, at zero tangential force and at zero slip.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


# --------------------------------------------------------------------------- layout
def split(a):
    """[..., 3] array -> (a_x, a_y, a_z), each [...]."""
    a = jnp.asarray(a)
    return a[..., 0], a[..., 1], a[..., 2]


def join(v):
    """(v_x, v_y, v_z) -> [..., 3] array."""
    return jnp.stack(jnp.broadcast_arrays(*v), axis=-1)


def materialize(tree):
    """``tree`` unchanged, computed once and stored (an XLA optimisation barrier) on a CPU.

    XLA:CPU recomputes cheap expressions inside every loop that uses them; where many
    loops use the same intermediates (the stages of a contact law) computing them once
    is faster. On an accelerator the barrier would only split kernels, so there (decided
    when the function is traced) ``tree`` is returned as is. Transparent to jit, grad
    and vmap.
    """
    if jax.default_backend() != "cpu":
        return tree
    return jax.lax.optimization_barrier(tree)


# --------------------------------------------------------------------------- algebra
def add(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def neg(a):
    return -a[0], -a[1], -a[2]


def scale(s, a):
    """s a for a scalar (array) s."""
    return s * a[0], s * a[1], s * a[2]


def dot(a, b):
    """a . b"""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    """a x b"""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def where(mask, a, b):
    """Componentwise jnp.where(mask, a, b); b may be the scalar 0."""
    if not isinstance(b, tuple):
        b = (b, b, b)
    return tuple(jnp.where(mask, x, y) for x, y in zip(a, b))


# --------------------------------------------------------------------------- safe functions
def safe_sqrt(x):
    """sqrt(x) for x >= 0 with a zero (not infinite) gradient at x = 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v):
    """|v|, gradient 0 at v = 0."""
    return safe_sqrt(dot(v, v))


def unit(v):
    """v / |v|, or the zero vector where v = 0."""
    nrm = safe_norm(v)
    pos = nrm > 0
    den = jnp.where(pos, nrm, 1.0)
    return tuple(jnp.where(pos, c / den, 0.0) for c in v)


def safe_cbrt01(x):
    """x^(1/3) for x in [0, 1]; zero gradient (not infinite) near x = 0."""
    big = x > 1e-12
    safe = jnp.where(big, x, 1.0)
    # exp(log(x) / 3), then one Newton step for y^3 = x (to ~1 ulp): on a CPU half the
    # cost of XLA's cbrt (18 ns per float64 there against 6-8 ns)
    y = jnp.exp(jnp.log(safe) * (1.0 / 3.0))
    y = y * (2.0 / 3.0) + safe / (3.0 * y * y)
    return jnp.where(big, y, 0.0)


__all__ = ["split", "join", "materialize", "add", "sub", "neg", "scale", "dot", "cross",
           "where", "safe_sqrt", "safe_norm", "unit", "safe_cbrt01"]
