"""Time integration of sphere translation and rotation (eqs 2.5-2.6).

Leapfrog (kick-drift) scheme. The state holds positions x_n at t_n and
velocities at the half step, v_{n-1/2}, omega_{n-1/2}. One step:

    v_{n+1/2} = v_{n-1/2} + dt F(x_n, v_{n-1/2}) / m_s
    w_{n+1/2} = w_{n-1/2} + dt M(x_n, w_{n-1/2}) / J_s
    x_{n+1}   = x_n + dt v_{n+1/2}

Because v_{n-1/2} dt = x_n - x_{n-1} exactly, the incremental (velocity times dt)
bond and contact laws of eqs 2.1-2.4 accumulate the true displacement increments,
and the scheme is symplectic for the elastic part: energy stays bounded.
Spheres are isotropic, so no orientation needs to be tracked.

Compensated positions (float32). In float32 a position of 0.12 m is stored to 7.5e-9 m,
the size of a Hertz overlap at E = 4.4e9 Pa, and a drift dt v of 1e-9 m per step is
rounded away. A state may therefore carry each position as two float32 numbers, x (the
nearest float32: the sphere's local origin) and x_lo (the small offset from it), the
position being x + x_lo to about 1e-15 m relative (a double-float). The drift is added
by an error-free sum (:func:`two_sum`), and the contact laws take separations as
(x_j - x_i) + (x_lo_j - x_lo_i), in which the first difference of two nearby float32
numbers is exact (Sterbenz), so an overlap is resolved as in float64. Everything that
needs positions only to the float32 spacing (neighbour lists, gas mapping, analysis,
output) reads x alone.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass


@pytree_dataclass
class Spheres:
    """Kinematic state of all spheres, stored per fibre.

    Attributes:
      x: positions at t_n, shape [F, n, 3] (m).
      v: translational velocities at t_n - dt/2, [F, n, 3] (m/s).
      w: angular velocities at t_n - dt/2, [F, n, 3] (rad/s).
      x_lo: None (positions are x), or the low-order part of compensated positions
        (module docstring): the position is x + x_lo, |x_lo| <= half the float32
        spacing of x, [F, n, 3] (m).
    """

    x: jnp.ndarray
    v: jnp.ndarray
    w: jnp.ndarray
    x_lo: jnp.ndarray | None = None


def two_sum(a, b):
    """Error-free sum of two floats: (s, e) with s = fl(a + b) and a + b = s + e exactly.

    Knuth's TwoSum (six operations, no condition on |a| and |b|); elementwise.
    """
    s = a + b
    b_virtual = s - a
    a_virtual = s - b_virtual
    return s, (a - a_virtual) + (b - b_virtual)


def split_positions(x64):
    """(x, x_lo) float32 arrays whose sum is the float64 array ``x64`` to float32's
    relative precision squared (host numpy): the compensated form of positions."""
    x64 = np.asarray(x64, np.float64)
    hi = x64.astype(np.float32)
    return hi, (x64 - hi.astype(np.float64)).astype(np.float32)


def leapfrog_update(spheres: Spheres, force, torque, mass, inertia, dt) -> Spheres:
    """Advance one step: kick with F/m and M/J, then drift (eqs 2.5-2.6).

    Args:
      force, torque: total force (N) and moment (N m) on each sphere, [F, n, 3].
      mass, inertia: sphere mass m_s (kg) and moment of inertia J_s (kg m^2),
        scalars or broadcastable to [F, n, 1].
      dt: time step (s).
    The fields of ``spheres`` and the forces may also be (x, y, z) tuples of arrays
    (component form, :mod:`fibrejax.dem.vectors`) with scalar mass and inertia.
    """
    kick = lambda u, a, m: u + dt * a / m
    v = jax.tree_util.tree_map(lambda u, a: kick(u, a, mass), spheres.v, force)
    w = jax.tree_util.tree_map(lambda u, a: kick(u, a, inertia), spheres.w, torque)
    if spheres.x_lo is None:
        x = jax.tree_util.tree_map(lambda p, u: p + dt * u, spheres.x, v)
        return Spheres(x=x, v=v, w=w)
    # compensated: x + x_lo + dt v, renormalised so that x is the nearest float32
    drift = jax.tree_util.tree_map(lambda lo, u: lo + dt * u, spheres.x_lo, v)
    leaves, tree = jax.tree_util.tree_flatten(spheres.x)
    sums = [two_sum(a, b) for a, b in zip(leaves, tree.flatten_up_to(drift))]
    x = tree.unflatten([s for s, _ in sums])
    x_lo = tree.unflatten([e for _, e in sums])
    return Spheres(x=x, v=v, w=w, x_lo=x_lo)



def kinetic_energy(spheres: Spheres, mass, inertia):
    """Translational and rotational kinetic energy (J) from the stored velocities.

    Returns (E_trans, E_rot) = (sum m v^2 / 2, sum J w^2 / 2). Velocities are those
    of the half step, which is the usual leapfrog estimate (second-order accurate).
    """
    e_t = 0.5 * jnp.sum(mass * jnp.sum(spheres.v ** 2, axis=-1))
    e_r = 0.5 * jnp.sum(inertia * jnp.sum(spheres.w ** 2, axis=-1))
    return e_t, e_r


def potential_energy(spheres: Spheres, mass, gravity):
    """Gravitational potential energy sum(-m g . x) (J), zero at the origin."""
    return -jnp.sum(mass * (spheres.x @ gravity))
