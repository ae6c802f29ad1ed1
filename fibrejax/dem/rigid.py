"""Rigid fibres: one rigid body of n spheres per fibre (no bonds, no eq 3.1 step limit).

A rigid fibre keeps the sphere offsets it was built with. Its state is the centre of
mass X (m), the orientation quaternion q (body -> space, scalar first), the velocity
of the centre of mass V (m/s) and the angular momentum about it, L (kg m^2/s, space
frame). Like the spheres' leapfrog (:mod:`fibrejax.dem.integrate`), X and q are at
t_n and V, L at the half step t_n - dt/2. One step, with F and T the sum of the
forces on the fibre's spheres and of their moments about X (contacts, walls,
gravity, gas):

    V_{n+1/2} = V_{n-1/2} + dt F / M                  (eq 2.5 for the body)
    L_{n+1/2} = L_{n-1/2} + dt T                      (eq 2.6 for the body)
    X_{n+1}   = X_n + dt V_{n+1/2}
    q_{n+1}   = free rotation of q_n with L_{n+1/2} over dt

The free rotation is the symmetric splitting of the free rigid body's Hamiltonian
H = sum_i pi_i^2 / (2 I_i) (pi = R^T L, the angular momentum in the principal body
frame) into its three terms, each an exact rotation about one principal axis at the
rate pi_i / I_i, composed as 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2) (Dullweber,
Leimkuhler & McLachlan 1997). Every sub-rotation leaves L fixed in space, so the
torque-free body conserves L to round-off; the energy error is bounded and second
order in dt; the map is symplectic and time-reversible.

The spheres then follow the body: x_k = X + R b_k, w_k = omega = R I^-1 R^T L and
v_k = V + omega x (R b_k), with b_k the body-frame offsets. The inertia tensor about
X is sum_k m_s (|b_k|^2 1 - b_k b_k^T) + n J_s 1 (point masses plus each sphere's own
J_s = 2/5 m_s a^2); the body frame is chosen at construction to be its principal
frame, so I is the diagonal (I_1, I_2, I_3) for any sphere mass.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from .integrate import Spheres


@pytree_dataclass
class RigidBodies:
    """Kinematic state of rigid fibres.

    Attributes:
      x: centres of mass at t_n, [F, 3] (m).
      q: orientations at t_n, unit quaternions (w, x, y, z) body -> space, [F, 4].
      v: centre-of-mass velocities at t_n - dt/2, [F, 3] (m/s).
      L: angular momenta about the centre of mass at t_n - dt/2, space frame,
        [F, 3] (kg m^2/s).
      offsets: sphere centres in the principal body frame, [F, n, 3] (m); constant.
    """

    x: jnp.ndarray
    q: jnp.ndarray
    v: jnp.ndarray
    L: jnp.ndarray
    offsets: jnp.ndarray


# --------------------------------------------------------------------------- quaternions
def quat_multiply(a, b):
    """Hamilton product a b of quaternions (w, x, y, z), [..., 4]."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_to_matrix(q):
    """Rotation matrix R (body -> space) of unit quaternions q [..., 4] -> [..., 3, 3]."""
    w, x, y, z = (q[..., i] for i in range(4))
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of proper rotation matrices R [F, 3, 3] (host, numpy)."""
    out = np.empty(R.shape[:-2] + (4,))
    for f, m in enumerate(R.reshape(-1, 3, 3)):
        tr = np.trace(m)
        if tr > 0:
            s = 2.0 * np.sqrt(1.0 + tr)
            qv = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        else:
            i = int(np.argmax(np.diag(m)))
            j, k = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
            qv = [0.0] * 4
            qv[0] = (m[k, j] - m[j, k]) / s
            qv[1 + i] = 0.25 * s
            qv[1 + j] = (m[j, i] + m[i, j]) / s
            qv[1 + k] = (m[k, i] + m[i, k]) / s
        out.reshape(-1, 4)[f] = qv
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- body quantities
def principal_inertia(offsets, sphere_mass, sphere_inertia):
    """Principal moments (I_1, I_2, I_3) about the centre of mass, [F, 3] (kg m^2).

    I_i = m_s sum_k (|b_k|^2 - b_ki^2) + n J_s, the diagonal of the inertia tensor in
    the principal frame of the offsets b [F, n, 3] (m).
    """
    b2 = offsets ** 2
    n = offsets.shape[-2]
    return sphere_mass * (jnp.sum(b2, axis=-2).sum(-1, keepdims=True) - jnp.sum(b2, axis=-2)) \
        + n * sphere_inertia


def angular_velocity(bodies: RigidBodies, sphere_mass, sphere_inertia):
    """omega = R I^-1 R^T L, [F, 3] (rad/s)."""
    R = quat_to_matrix(bodies.q)
    pi = jnp.einsum("fji,fj->fi", R, bodies.L)
    return jnp.einsum("fij,fj->fi", R, pi / principal_inertia(bodies.offsets, sphere_mass,
                                                               sphere_inertia))


def sphere_kinematics(bodies: RigidBodies, sphere_mass, sphere_inertia) -> Spheres:
    """The spheres of the bodies: x = X + R b, v = V + omega x R b, w = omega, [F, n, 3]."""
    R = quat_to_matrix(bodies.q)
    r = jnp.einsum("fij,fkj->fki", R, bodies.offsets)
    omega = angular_velocity(bodies, sphere_mass, sphere_inertia)
    v = bodies.v[:, None, :] + jnp.cross(omega[:, None, :], r)
    w = jnp.broadcast_to(omega[:, None, :], r.shape)
    return Spheres(x=bodies.x[:, None, :] + r, v=v, w=w)


def body_force_and_torque(bodies: RigidBodies, force, torque):
    """Total force sum_k f_k [F, 3] (N) and moment about the centre of mass
    sum_k (x_k - X) x f_k + sum_k tau_k [F, 3] (N m) of the sphere forces and moments."""
    r = jnp.einsum("fij,fkj->fki", quat_to_matrix(bodies.q), bodies.offsets)
    return jnp.sum(force, axis=-2), jnp.sum(jnp.cross(r, force) + torque, axis=-2)


# --------------------------------------------------------------------------- time step
def _axis_rotation(q, pi, inertia, axis: int, h):
    """Exact flow of H_axis = pi_axis^2 / (2 I_axis) over h: the body turns about its
    principal axis ``axis`` by theta = h pi_axis / I_axis (q -> q (cos theta/2, sin theta/2 e));
    the fixed space vector L seen from the turned body is pi -> Rot_axis(-theta) pi."""
    theta = h * pi[:, axis] / inertia[:, axis]
    c, s = jnp.cos(theta), jnp.sin(theta)
    half = jnp.zeros_like(q).at[:, 0].set(jnp.cos(0.5 * theta)).at[:, 1 + axis].set(
        jnp.sin(0.5 * theta))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    pj, pk = pi[:, j], pi[:, k]
    pi = pi.at[:, j].set(c * pj + s * pk).at[:, k].set(-s * pj + c * pk)
    return quat_multiply(q, half), pi


def free_rotation(q, L, inertia, dt):
    """Orientation after dt (s) of free bodies with space angular momentum L [F, 3]:
    the symmetric splitting 1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2), renormalised."""
    pi = jnp.einsum("fji,fj->fi", quat_to_matrix(q), L)
    for axis, h in ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)):
        q, pi = _axis_rotation(q, pi, inertia, axis, h * dt)
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def rigid_update(bodies: RigidBodies, force, torque, sphere_mass, sphere_inertia,
                 dt) -> RigidBodies:
    """One leapfrog step of the bodies (module docstring) under the body force [F, 3]
    (N) and moment [F, 3] (N m) at t_n."""
    n = bodies.offsets.shape[-2]
    v = bodies.v + dt * force / (n * sphere_mass)
    L = bodies.L + dt * torque
    q = free_rotation(bodies.q, L, principal_inertia(bodies.offsets, sphere_mass,
                                                     sphere_inertia), dt)
    return bodies.replace(x=bodies.x + dt * v, q=q, v=v, L=L)


# --------------------------------------------------------------------------- construction
def bodies_from_spheres(x, v=None, w=None, sphere_mass=1.0, sphere_inertia=0.0) -> RigidBodies:
    """Rigid bodies of the spheres x [F, n, 3] (m), on the host.

    The principal frame is that of the offsets from the centroid (equal sphere masses,
    so it does not depend on the mass); V is the mean sphere velocity and L the total
    angular momentum sum_k m_s r_k x v_k + J_s w_k about the centre of mass of the
    sphere velocities v, w [F, n, 3] (zero by default). Spheres that do not move as a
    rigid body lose their deformation rate: only V and L are kept.
    """
    x = np.asarray(x, dtype=float)
    F, n, _ = x.shape
    v = np.zeros_like(x) if v is None else np.asarray(v, dtype=float)
    w = np.zeros_like(x) if w is None else np.asarray(w, dtype=float)
    com = x.mean(axis=1)
    r = x - com[:, None, :]
    tensor = np.einsum("fk,ij->fij", np.sum(r * r, -1), np.eye(3)) \
        - np.einsum("fki,fkj->fij", r, r)
    _, axes = np.linalg.eigh(tensor)               # columns: principal axes, ascending
    flip = np.linalg.det(axes) < 0
    axes[flip, :, 2] *= -1.0                       # proper rotations only
    offsets = np.einsum("fji,fkj->fki", axes, r)
    m, J = float(sphere_mass), float(sphere_inertia)
    L = m * np.cross(r, v - v.mean(axis=1, keepdims=True)).sum(1) + J * w.sum(1)
    dtype = jnp.result_type(float)
    return RigidBodies(x=jnp.asarray(com, dtype), q=jnp.asarray(_matrix_to_quat(axes), dtype),
                       v=jnp.asarray(v.mean(axis=1), dtype), L=jnp.asarray(L, dtype),
                       offsets=jnp.asarray(offsets, dtype))


__all__ = ["RigidBodies", "quat_multiply", "quat_to_matrix", "principal_inertia",
           "angular_velocity", "sphere_kinematics", "body_force_and_torque", "free_rotation",
           "rigid_update", "bodies_from_spheres"]
