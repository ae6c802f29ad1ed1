"""Rigid fibres (fibrejax.dem.rigid) against the analytic torque-free rigid body.

References: Euler's equations of a free asymmetric body have the closed-form solution
in Jacobi elliptic functions (Landau & Lifshitz, Mechanics, section 37); a free body
conserves its angular momentum L exactly and its energy; the sphere kinematics of a
body must carry exactly the body's momentum, angular momentum and kinetic energy.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ellipj

from fibrejax.dem import rigid

jax.config.update("jax_enable_x64", True)

A = 1.092e-3                              # m, a paper sphere (d_eq 3.969 mm, n = 6)
M_S = 1000.0 * 4.0 / 3.0 * np.pi * A ** 3  # kg
J_S = 0.4 * M_S * A ** 2                   # kg m^2


def arc_fibre(n=6, bend=1.2, tilt=0.4):
    """Sphere centres of a bent fibre (an arc of total angle ``bend`` rad, touching
    spheres), turned out of the coordinate planes: three distinct principal moments."""
    phi = np.linspace(-bend / 2, bend / 2, n)
    radius = 2 * A / (2 * np.sin(bend / (2 * (n - 1))))
    x = np.stack([radius * np.sin(phi), radius * (1 - np.cos(phi)), np.zeros(n)], -1)
    c, s = np.cos(tilt), np.sin(tilt)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return (x @ rot.T)[None] + np.array([0.01, 0.02, 0.03])


def bodies_with_body_omega(omega_body):
    b = rigid.bodies_from_spheres(arc_fibre(), sphere_mass=M_S, sphere_inertia=J_S)
    inertia = rigid.principal_inertia(b.offsets, M_S, J_S)
    R = rigid.quat_to_matrix(b.q)
    L = jnp.einsum("fij,fj->fi", R, inertia * jnp.asarray(omega_body)[None])
    return b.replace(L=L), np.asarray(inertia[0])


def run_free(bodies, dt, n_steps):
    zero = jnp.zeros((bodies.x.shape[0], 3))

    def one(b, _):
        b = rigid.rigid_update(b, zero, zero, M_S, J_S, dt)
        R = rigid.quat_to_matrix(b.q)
        pi = jnp.einsum("fji,fj->fi", R, b.L)
        return b, pi[0] / rigid.principal_inertia(b.offsets, M_S, J_S)[0]

    return jax.lax.scan(one, bodies, None, length=n_steps)


def euler_solution(omega0, inertia, t):
    """Body angular velocity of the free asymmetric top with omega(0) = (w1, 0, w3),
    I1 < I2 < I3 and L^2 > 2 E I2 (Landau & Lifshitz eq 37.10)."""
    I1, I2, I3 = inertia
    w1, _, w3 = omega0
    L2 = (I1 * w1) ** 2 + (I3 * w3) ** 2
    E2 = I1 * w1 ** 2 + I3 * w3 ** 2
    assert L2 > E2 * I2
    rate = np.sqrt((I3 - I2) * (L2 - E2 * I1) / (I1 * I2 * I3))
    k2 = (I2 - I1) * (E2 * I3 - L2) / ((I3 - I2) * (L2 - E2 * I1))
    sn, cn, dn, _ = ellipj(rate * t, k2)
    w2m = np.sqrt((E2 * I3 - L2) / (I2 * (I3 - I2)))
    return np.stack([w1 * cn, w2m * sn, w3 * dn], -1)


def test_principal_moments_are_distinct_and_ordered():
    _, inertia = bodies_with_body_omega([0.0, 0.0, 0.0])
    assert inertia[0] < inertia[1] < inertia[2]
    assert (inertia[1] - inertia[0]) / inertia[2] > 0.05   # a real asymmetric top


def test_torque_free_asymmetric_body_follows_eulers_analytic_solution():
    """The body angular velocity over ~3 nutation periods against the elliptic-function
    solution; the splitting is second order, so halving dt must cut the error 4x.
    Tolerance: at dt = 2e-4 s (0.0017 rad per step) the measured error is 3.8e-5 of |omega|
    after 6 s (a phase error that grows with time); 1e-4 bounds it, and the order check
    (measured ratio 4.00) is what a first-order or wrong-axis scheme cannot pass."""
    omega0 = np.array([3.0, 0.0, 8.0])     # rad/s, mostly about the largest axis
    bodies, inertia = bodies_with_body_omega(omega0)
    T = 6.0
    errs = []
    for dt in (4e-4, 2e-4):
        n = int(round(T / dt))
        _, w = run_free(bodies, dt, n)
        t = dt * np.arange(1, n + 1)
        ref = euler_solution(omega0, inertia, t)
        errs.append(np.max(np.abs(np.asarray(w) - ref)) / np.linalg.norm(omega0))
    # nutation really happened: omega_2 swings through a good part of |omega|
    assert np.max(np.abs(ref[:, 1])) > 0.2 * np.linalg.norm(omega0)
    assert errs[1] < 1e-4, errs
    assert 3.5 < errs[0] / errs[1] < 4.5, errs


def test_free_body_conserves_angular_momentum_and_energy():
    """L in space is conserved to round-off by every sub-rotation; the energy error of
    the splitting is bounded (no drift) and O(dt^2): below 1e-6 relative here."""
    bodies, inertia = bodies_with_body_omega(np.array([5.0, 4.0, -7.0]))
    final, w = run_free(bodies, 1e-3, 20000)
    L0, L1 = np.asarray(bodies.L[0]), np.asarray(final.L[0])
    assert np.linalg.norm(L1 - L0) <= 1e-13 * np.linalg.norm(L0)
    # L recomputed from the orientation and the body angular velocity (not the stored L)
    R1 = np.asarray(rigid.quat_to_matrix(final.q)[0])
    assert np.linalg.norm(R1 @ (inertia * np.asarray(w[-1])) - L0) < 1e-12 * np.linalg.norm(L0)
    energy = 0.5 * np.sum(inertia * np.asarray(w) ** 2, axis=-1)
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift < 1e-6, drift
    assert abs(np.linalg.norm(np.asarray(final.q[0])) - 1.0) < 1e-14


def test_sphere_kinematics_carry_the_body_momenta_and_energy():
    """Sum of sphere momenta = M V; sum of r x m v + J w = L; sphere kinetic energy =
    M V^2/2 + omega . I omega / 2; rebuilding bodies from those spheres gives them back."""
    bodies, inertia = bodies_with_body_omega(np.array([2.0, -1.0, 3.0]))
    bodies = bodies.replace(v=jnp.asarray([[0.1, -0.2, 0.05]]))
    sph = rigid.sphere_kinematics(bodies, M_S, J_S)
    x, v, w = (np.asarray(a[0]) for a in (sph.x, sph.v, sph.w))
    n = x.shape[0]
    assert np.allclose(M_S * v.sum(0), n * M_S * np.asarray(bodies.v[0]), rtol=1e-13, atol=0)
    r = x - x.mean(0)
    L = M_S * np.cross(r, v).sum(0) + J_S * w.sum(0)
    assert np.allclose(L, np.asarray(bodies.L[0]), rtol=1e-12, atol=0)
    omega = np.asarray(rigid.angular_velocity(bodies, M_S, J_S)[0])
    e_body = 0.5 * n * M_S * np.sum(np.asarray(bodies.v[0]) ** 2) + 0.5 * omega @ np.asarray(bodies.L[0])
    e_spheres = 0.5 * M_S * np.sum(v ** 2) + 0.5 * J_S * np.sum(w ** 2)
    assert abs(e_spheres - e_body) < 1e-13 * e_body
    again = rigid.bodies_from_spheres(sph.x, sph.v, sph.w, M_S, J_S)
    assert np.allclose(np.asarray(again.L), np.asarray(bodies.L), rtol=1e-11, atol=0)
    assert np.allclose(np.asarray(again.v), np.asarray(bodies.v), rtol=1e-12, atol=0)
    assert np.allclose(np.asarray(rigid.sphere_kinematics(again, M_S, J_S).x), np.asarray(sph.x),
                       rtol=0, atol=1e-15)


def test_a_tumbling_straight_chain_keeps_its_shape():
    """A straight chain (I_1 << I_2 = I_3, degenerate) spun about an oblique axis: the
    sphere distances are those it was built with, to round-off, after 10^4 steps."""
    n = 6
    x = np.zeros((1, n, 3))
    x[0, :, 0] = 2 * A * np.arange(n)
    b = rigid.bodies_from_spheres(x, sphere_mass=M_S, sphere_inertia=J_S)
    b = b.replace(L=jnp.asarray([[1e-7, 3e-7, -2e-7]]))
    final, _ = run_free(b, 1e-4, 10000)
    xs = np.asarray(rigid.sphere_kinematics(final, M_S, J_S).x[0])
    d = np.linalg.norm(np.diff(xs, axis=0), axis=-1)
    assert np.max(np.abs(d - 2 * A)) < 1e-15
    moved = np.linalg.norm(xs - x[0] - (xs.mean(0) - x[0].mean(0)), axis=-1).max()
    assert moved > A                      # it really turned


def test_body_force_and_torque_of_a_force_couple():
    """Equal and opposite forces f at the two ends: zero force, moment = r_end x f x 2."""
    n = 4
    x = np.zeros((1, n, 3))
    x[0, :, 0] = 2 * A * np.arange(n)
    b = rigid.bodies_from_spheres(x, sphere_mass=M_S, sphere_inertia=J_S)
    f = np.zeros((1, n, 3))
    f[0, 0, 1], f[0, -1, 1] = -1.0, 1.0
    F, T = rigid.body_force_and_torque(b, jnp.asarray(f), jnp.zeros((1, n, 3)))
    half = 3 * A
    assert np.allclose(np.asarray(F), 0.0, atol=1e-15)
    assert np.allclose(np.asarray(T[0]), [0.0, 0.0, 2 * half], rtol=1e-12, atol=1e-18)
