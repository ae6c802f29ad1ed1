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
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass


@pytree_dataclass
class Spheres:
    """Kinematic state of all spheres, stored per fibre.

    Attributes:
      x: positions at t_n, shape [F, n, 3] (m).
      v: translational velocities at t_n - dt/2, [F, n, 3] (m/s).
      w: angular velocities at t_n - dt/2, [F, n, 3] (rad/s).
    """

    x: jnp.ndarray
    v: jnp.ndarray
    w: jnp.ndarray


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
    x = jax.tree_util.tree_map(lambda p, u: p + dt * u, spheres.x, v)
    return Spheres(x=x, v=v, w=w)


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
