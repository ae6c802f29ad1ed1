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


# --------------------------------------------------------------------------- in the DEM system
from fibrejax.dem import system as dem                       # noqa: E402
from fibrejax.dem.params import DEMModel, DEMParams, Domain       # noqa: E402


def _two_chains(fibre_model, mu, beta_c, n=4, speed=0.4):
    """Two straight chains on a crossing course (off-centre: the collision spins them),
    no gravity, no walls, in a periodic box far larger than they travel."""
    L = (0.05, 0.05, 0.05)
    model = DEMModel(n_fibres=2, n_per_fibre=n, domain=Domain(lengths=L, top_wall=False),
                     walls=False, fibre_model=fibre_model)
    params = DEMParams.create(radius=A, E_c=4.4e7, mu=mu, beta_c=beta_c, gravity=(0, 0, 0))
    x = np.zeros((2, n, 3))
    x[0, :, 0] = 0.02 + 2 * A * np.arange(n)
    x[1, :, 1] = 0.02 + 2 * A * np.arange(n) - 3 * A    # chain 1 along y, crossing chain 0's end
    x[0, :, 1], x[0, :, 2] = 0.02 + 0.3 * A, 0.02
    x[1, :, 0], x[1, :, 2] = 0.02 + 2 * A * (n - 1) - 0.5 * A, 0.02 + 2.6 * A
    v = np.zeros_like(x)
    v[0, :, 2], v[1, :, 2] = speed, -speed
    system = dem.make_system(model, params)
    state = dem.init_state(system, jnp.asarray(x), jnp.asarray(v), params=params)
    return system, params, state


def _totals(state, params):
    """Linear momentum, angular momentum about the origin and kinetic energy of the spheres."""
    m, J = float(params.sphere_mass), float(params.sphere_inertia)
    x, v, w = (np.asarray(a).reshape(-1, 3) for a in (state.spheres.x, state.spheres.v,
                                                      state.spheres.w))
    P = m * v.sum(0)
    L = m * np.cross(x, v).sum(0) + J * w.sum(0)
    E = 0.5 * m * np.sum(v * v) + 0.5 * J * np.sum(w * w)
    return P, L, E


def _run(system, params, state, dt, n_steps):
    step = jax.jit(lambda s: jax.lax.fori_loop(0, 100, lambda _, s: dem.step(s, system, params, dt), s))
    for _ in range(n_steps // 100):
        state = step(state)
    return state


@pytest.mark.parametrize("mu,beta_c", [(0.0, 0.0), (0.485, 1.63e-2)])
def test_colliding_rigid_fibres_conserve_momentum_and_angular_momentum(mu, beta_c):
    """Contact forces are equal and opposite at one contact point, so P and L about the
    origin are conserved to round-off (leapfrog: sum m x_{n+1} x v_{n+1/2} is invariant
    under central pair forces) whatever the friction and damping; without either the
    Hertz collision is elastic: the kinetic energy after it equals that before to the
    O(dt^2) of the scheme (measured 3.3e-8 at dt = 2e-7 s; tolerance 1e-6). Measured:
    |dP| 1e-15 of one fibre's momentum, |dL|/|L| 5e-14 (frictionless) and 9e-15."""
    system, params, state = _two_chains("rigid", mu, beta_c)
    P0, L0, E0 = _totals(state, params)
    dt = 2e-7
    final = _run(system, params, state, dt, 6000)
    P1, L1, E1 = _totals(final, params)
    # they did collide and turn
    w = np.asarray(final.spheres.w)
    assert np.abs(w).max() > 1.0
    assert np.linalg.norm(P1 - P0) < 1e-12 * np.abs(np.asarray(state.spheres.v)).max() * 8 * \
        float(params.sphere_mass)
    assert np.linalg.norm(L1 - L0) < 1e-10 * np.linalg.norm(L0)
    if mu == 0.0 and beta_c == 0.0:
        assert abs(E1 - E0) < 1e-6 * E0, (E0, E1)
    else:
        assert E1 < E0
    # the fibres stayed rigid: neighbour distances as built
    d = np.linalg.norm(np.diff(np.asarray(final.spheres.x), axis=1), axis=-1)
    assert np.abs(d - 2 * A).max() < 1e-14


def test_rigid_fibres_have_no_bonds_and_no_bond_step_limit():
    """A rigid model carries no bond forces (a bent rigid fibre stays bent with no
    restoring force) and its step is the Rayleigh limit alone."""
    from fibrejax.dem.timestep import critical_time_step, rayleigh_time_step
    system, params, state = _two_chains("rigid", 0.0, 0.0)
    assert not system.model.has_bonds and system.model.rigid
    assert critical_time_step(params, system.model.has_bonds) == pytest.approx(
        rayleigh_time_step(A, 500.0, 4.4e7, 0.3), rel=1e-14)
    bonded, _, _ = _two_chains("bonded", 0.0, 0.0)
    assert critical_time_step(params, bonded.model.has_bonds) < critical_time_step(
        params, system.model.has_bonds)
    with pytest.raises(ValueError, match="fibre_model"):
        DEMModel(n_fibres=1, n_per_fibre=2, domain=Domain(lengths=(1, 1, 1)), fibre_model="stiff")


def _hairpin_fibres():
    """Two folded fibres of six spheres (a hairpin: sphere 5 comes back beside sphere 0,
    within the list's reach) side by side, so that the list holds same-fibre pairs that
    are not bonded neighbours and pairs between the fibres."""
    half = np.array([[0.0, 0.0, 0.0], [2 * A, 0.0, 0.0], [4 * A, 0.0, 0.0]])
    hairpin = np.concatenate([half, half[::-1] + np.array([0.0, 2.1 * A, 0.0])])
    x = np.stack([hairpin, hairpin + np.array([0.0, 0.0, 2.2 * A])]) + 0.01
    return x


def _brute_pairs(x_flat, lengths, cutoff, n, whole_fibre):
    """Every pair i < j within the cut-off (minimum image in x and z), less the bonded
    neighbours, or less every same-fibre pair with ``whole_fibre``: the list's definition."""
    out = set()
    L = np.asarray(lengths)
    for i in range(len(x_flat)):
        for j in range(i + 1, len(x_flat)):
            d = x_flat[j] - x_flat[i]
            d[[0, 2]] -= L[[0, 2]] * np.round(d[[0, 2]] / L[[0, 2]])
            same = i // n == j // n
            dropped = same if whole_fibre else (same and j == i + 1)
            if np.linalg.norm(d) < cutoff and not dropped:
                out.add((i, j))
    return out


@pytest.mark.parametrize("evaluate", ["active", "all"])
@pytest.mark.parametrize("fibre_model", ["bonded", "rigid"])
def test_pair_list_drops_every_same_fibre_pair_of_rigid_fibres(fibre_model, evaluate):
    """The pair list equals the brute-force enumeration of its definition: bonded fibres
    keep their non-neighbouring same-fibre pairs (a hairpin's ends touch), rigid fibres
    drop every pair within a fibre and keep those between fibres (exact sets)."""
    x = _hairpin_fibres()
    model = DEMModel(n_fibres=2, n_per_fibre=6, domain=Domain(lengths=(0.05, 0.05, 0.05)),
                     walls=False, fibre_model=fibre_model)
    params = DEMParams.create(radius=A, E_c=4.4e7, gravity=(0, 0, 0))
    system = dem.make_system(model, params, evaluate=evaluate)
    state = dem.init_state(system, jnp.asarray(x))
    for s in (state, dem.rebuild(state, system)):   # the host build and the in-jit rebuild
        owner = np.asarray(s.nbrs.owner).reshape(-1)
        idx = np.asarray(s.nbrs.idx).reshape(-1)
        got = {(int(i), int(j)) for i, j in zip(owner, idx) if j < 12}
        want = _brute_pairs(x.reshape(-1, 3), model.domain.lengths, system.spec.cutoff, 6,
                            fibre_model == "rigid")
        assert got == want
    same = {p for p in want if p[0] // 6 == p[1] // 6}
    assert bool(same) == (fibre_model == "bonded")   # the hairpin's (0, 5) and its likes
    assert any(p[0] // 6 != p[1] // 6 for p in want)
