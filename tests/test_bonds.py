"""Bonded-sphere fibre model (fibrejax.dem.bonds) against beam theory and conservation laws.

The test driver integrates a chain with fibrejax.dem.integrate.leapfrog_update
in one jit-compiled lax.scan; clamped spheres get zero force and torque (and
start at rest), so they never move. Static loads are reached by dynamic
relaxation: a mass-proportional drag -c m v (and -c J w) on the free spheres,
with c = 2 omega_1, so every mode decays at least like exp(-omega_1 t); after
20 000 steps omega_1 t ~ 40 and the transient is below 1e-16 of the load.

Units SI. Spheres of radius 1 mm (bond length 2 mm), rho = 500 kg/m^3,
E_b = 4.4e6 Pa (inside the paper's range 4.4e2..4.4e9), zeta = 0.3. Time step
dt = 0.25 dt_cri of eq 3.1; eq 3.1 is the leapfrog limit of the axial mode
(omega_max dt_cri ~ 2), so omega_max dt ~ 0.5.
"""
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem.bonds import (
    BondState, bond_damping_from_restitution, bond_elastic_energy, bond_forces,
    bond_restitution_from_damping, bond_stiffness, init_bonds)
from fibrejax.dem.integrate import Spheres, kinetic_energy, leapfrog_update
from fibrejax.dem.params import DEMParams

R = 1.0e-3                  # sphere radius (m)
L_B = 2.0 * R               # bond length (m)
RHO = 500.0                 # kg/m^3
E_B = 4.4e6                 # Pa
NU_B = 0.3
G_B = E_B / (2.0 * (1.0 + NU_B))
AREA = np.pi * R ** 2
I_AREA = np.pi * R ** 4 / 4.0
I_POLAR = np.pi * R ** 4 / 2.0
M_S = RHO * 4.0 / 3.0 * np.pi * R ** 3
J_S = 0.4 * M_S * R ** 2
DT_CRI = 0.8165 * L_B * np.sqrt(RHO / E_B)          # eq 3.1
DT = 0.25 * DT_CRI
N_CHAIN = 11                                        # spheres of the test chain
N_LINKS = N_CHAIN - 1
L_CHAIN = N_LINKS * L_B                             # clamped centre to tip centre
N_STEPS = 20_000


def make_params(beta_b=3.35e-2, E_b=E_B):
    return DEMParams.create(radius=R, rho=RHO, E_b=E_b, zeta=NU_B, beta_b=beta_b,
                            gravity=(0.0, 0.0, 0.0))


# ---------------------------------------------------------------- independent reference
def chain_bending_matrices(n):
    """Linearised planar bending of a chain clamped at sphere 0, built from the spring
    energies only: U = sum K_t/2 (y_{k+1} - y_k - l (th_k + th_{k+1})/2)^2
    + K_ben/2 (th_{k+1} - th_k)^2, masses diag(m, J). Returns (K, M) on the free dofs."""
    k_t = G_B * AREA / L_B
    k_b = E_B * I_AREA / L_B
    K = np.zeros((2 * n, 2 * n))
    for k in range(n - 1):
        g = np.zeros(2 * n)
        g[2 * k + 2], g[2 * k], g[2 * k + 1], g[2 * k + 3] = 1.0, -1.0, -L_B / 2, -L_B / 2
        h = np.zeros(2 * n)
        h[2 * k + 3], h[2 * k + 1] = 1.0, -1.0
        K += k_t * np.outer(g, g) + k_b * np.outer(h, h)
    M = np.diag([M_S, J_S] * n)
    return K[2:, 2:], M[2:, 2:]


def chain_first_bending_omega(n):
    K, M = chain_bending_matrices(n)
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return float(np.sqrt(np.min(w2)))


OMEGA_1 = chain_first_bending_omega(N_CHAIN)         # rad/s


# ---------------------------------------------------------------- driver
@partial(jax.jit, static_argnames="n_steps")
def run_chain(params, spheres, bonds, free, f_ext, t_ext, dt, drag, n_steps):
    """Leapfrog a chain with bond loads, external loads and a relaxation drag.

    Records per step: tip x, first x, tip v, first v (half step), accumulated
    rotation angle of the tip (sum w dt) and total energy E_n = kinetic energy of
    the mid-step velocity (v_{n-1/2} + v_{n+1/2})/2 plus bond elastic energy at t_n.
    """
    m, j = params.sphere_mass, params.sphere_inertia

    def step(carry, _):
        s, b, ang = carry
        f, t, b = bond_forces(s.x, s.v, s.w, b, params, dt)
        f = (f + f_ext - drag * m * s.v) * free
        t = (t + t_ext - drag * j * s.w) * free
        s1 = leapfrog_update(s, f, t, m, j, dt)
        ang = ang + dt * s1.w
        mid = Spheres(x=s.x, v=0.5 * (s.v + s1.v), w=0.5 * (s.w + s1.w))
        e = sum(kinetic_energy(mid, m, j)) + bond_elastic_energy(b, params)
        return (s1, b, ang), (s.x[0, -1], s.x[0, 0], s.v[0, -1], s.v[0, 0], ang[0, -1], e)

    (s, b, ang), rec = jax.lax.scan(step, (spheres, bonds, jnp.zeros_like(spheres.x)),
                                    None, length=n_steps)
    return s, b, ang, rec


def straight_chain(n=N_CHAIN):
    x = np.zeros((1, n, 3))
    x[0, :, 0] = np.arange(n) * L_B
    z = jnp.zeros((1, n, 3))
    return Spheres(x=jnp.asarray(x), v=z, w=z)


def clamp_first(n=N_CHAIN):
    return jnp.ones((1, n, 1)).at[:, 0].set(0.0)


def tip_load(force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), n=N_CHAIN):
    f = jnp.zeros((1, n, 3)).at[0, -1].set(jnp.asarray(force))
    t = jnp.zeros((1, n, 3)).at[0, -1].set(jnp.asarray(torque))
    return f, t


def relax(force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0)):
    f, t = tip_load(force, torque)
    return run_chain(make_params(), straight_chain(), init_bonds(1, N_CHAIN), clamp_first(),
                     f, t, DT, 2.0 * OMEGA_1, N_STEPS)


# Static tolerance for tests 1-3: the relaxation transient is < 1e-16 (see module
# docstring), geometric nonlinearity is (strain or deflection/L)^2 <= 1e-6 for the
# axial/torsion loads (it does not enter 1D stretching or twisting at all) and 1e-10
# for the bending load, rounding of 2e4 float64 increments ~1e-12. 1e-8 leaves room
# while any wrong stiffness, wrong lever arm or missing couple shows up at >= 1e-3.
STATIC_RTOL = 1e-8


# ---------------------------------------------------------------- 1. axial stiffness
def test_axial_extension_springs_in_series():
    P = 1e-3 * E_B * AREA                      # strain 1e-3 in every bond (N)
    s, _, _, _ = relax(force=(P, 0.0, 0.0))
    ext = np.asarray(s.x[0, :, 0]) - np.arange(N_CHAIN) * L_B
    ref = np.arange(N_CHAIN) * P * L_B / (E_B * AREA)   # k links in series: k P l_b / (E_b A)
    tip_err = abs(ext[-1] / ref[-1] - 1.0)
    print(f"axial: tip extension {ext[-1]:.6e} m vs P (n-1) l_b/(E_b A) = {ref[-1]:.6e}, "
          f"rel err {tip_err:.1e}")
    assert tip_err < STATIC_RTOL
    np.testing.assert_allclose(ext[1:], ref[1:], rtol=STATIC_RTOL)
    assert np.abs(np.asarray(s.x[0, :, 1:])).max() < 1e-12 * L_B    # no lateral motion


# ---------------------------------------------------------------- 2. torsional stiffness
def test_torsion_angle_under_end_torque():
    T = 1e-3 * G_B * I_POLAR / R               # surface shear strain 1e-3 (N m)
    _, _, ang, _ = relax(torque=(T, 0.0, 0.0))
    theta = np.asarray(ang[0, :, 0])
    ref = np.arange(N_CHAIN) * T * L_B / (G_B * I_POLAR)  # T (n-1) l_b / (G_b I_p) at the tip
    err = abs(theta[-1] / ref[-1] - 1.0)
    print(f"torsion: tip twist {theta[-1]:.6e} rad vs {ref[-1]:.6e}, rel err {err:.1e}")
    assert err < STATIC_RTOL
    np.testing.assert_allclose(theta[1:], ref[1:], rtol=STATIC_RTOL)


# ---------------------------------------------------------------- 3. cantilever
def discrete_cantilever_deflection(P, n=N_CHAIN):
    """Exact small-deflection shape of the clamped chain under tip load P (derivation).

    Force balance on spheres 1..n-1 gives the same shear force P in every bond;
    moment balance (shear couple (l/2) P on both ends of each bond) gives the bending
    moment M_k = P (L - x_k - l/2) = P (L - mid-point of bond k): the beam's moment
    at the bond mid-point. Bending springs: th_{k+1} - th_k = M_k l / (E I), and the
    mid-point rule is exact for a linear moment, so th_m = P (L x_m - x_m^2/2)/(E I),
    the Euler-Bernoulli slope at the sphere centres. Shear springs:
    y_{k+1} - y_k = l (th_k + th_{k+1})/2 + P / K_t. Summing, the tip is the trapezoid
    rule of the slope plus (n-1) P / K_t:
      y_tip = P L^3/(3 E I) - P L l^2/(12 E I) + P L/(G A),
    the trapezoid error (l^2/12)(th'(L) - th'(0)) being the discrete correction and
    the last term Timoshenko's shear deflection with shear coefficient 1 (the bond's
    K_t = G_b A / l_b carries no Timoshenko coefficient).
    """
    xs = np.arange(n) * L_B
    L = xs[-1]
    th = P * (L * xs - xs ** 2 / 2) / (E_B * I_AREA)
    y = np.concatenate([[0.0], np.cumsum(L_B * (th[:-1] + th[1:]) / 2 + P * L_B / (G_B * AREA))])
    return y, th


P_BEND = 1e-5 * 3.0 * E_B * I_AREA / L_CHAIN ** 2    # tip deflection ~1e-5 L (N)


@pytest.fixture(scope="module")
def bent_cantilever():
    s, b, ang, _ = relax(force=(0.0, P_BEND, 0.0))
    return s, b, ang


def test_cantilever_tip_deflection(bent_cantilever):
    s, _, ang = bent_cantilever
    y = np.asarray(s.x[0, :, 1])
    y_ref, th_ref = discrete_cantilever_deflection(P_BEND)
    err = abs(y[-1] / y_ref[-1] - 1.0)
    eb = P_BEND * L_CHAIN ** 3 / (3.0 * E_B * I_AREA)
    timo = eb + P_BEND * L_CHAIN / (G_B * AREA)
    print(f"cantilever: tip {y[-1]:.8e} m, discrete chain {y_ref[-1]:.8e} (rel err {err:.1e}); "
          f"Euler-Bernoulli {eb:.6e} ({y[-1] / eb - 1:+.2e}), Timoshenko k=1 {timo:.6e} "
          f"({y[-1] / timo - 1:+.2e})")
    assert err < STATIC_RTOL
    np.testing.assert_allclose(y[1:], y_ref[1:], rtol=STATIC_RTOL)
    np.testing.assert_allclose(np.asarray(ang[0, 1:, 2]), th_ref[1:], rtol=STATIC_RTOL)
    # Loose: Euler-Bernoulli misses shear (+3 E I/(G A L^2) = +0.49%) and the discrete
    # term (-l^2/(4 L^2) = -0.25%): 1% tolerance. Timoshenko (k = 1) misses only the
    # discrete term -0.25%: 0.5% tolerance.
    assert abs(y[-1] / eb - 1.0) < 1e-2
    assert abs(y[-1] / timo - 1.0) < 5e-3


# ---------------------------------------------------------------- 4. free vibration
@pytest.fixture(scope="module")
def released_cantilever(bent_cantilever):
    """Release the statically bent cantilever (loads and bonds kept), no damping."""
    s, b, _ = bent_cantilever
    f, t = tip_load()
    start = Spheres(x=s.x, v=jnp.zeros_like(s.v), w=jnp.zeros_like(s.w))
    return run_chain(make_params(beta_b=0.0), start, b, clamp_first(), f, t, DT, 0.0, N_STEPS)


def test_cantilever_first_bending_frequency(released_cantilever):
    _, _, _, rec = released_cantilever
    y = np.asarray(rec[0][:, 1])
    i = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
    t_cross = (i + y[i] / (y[i] - y[i + 1])) * DT
    omega = np.pi * (len(t_cross) - 1) / (t_cross[-1] - t_cross[0])
    err = abs(omega / OMEGA_1 - 1.0)
    # Euler-Bernoulli with rho_lin = m_s / l_b, corrected for the lumped masses by
    # Rayleigh's quotient with the continuous mode shape phi: the chain's kinetic
    # energy is sum m_s phi(x_k)^2 over the free sphere centres, not int rho_lin phi^2.
    bl = 1.8751040687
    sig = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
    phi = lambda x: (np.cosh(bl * x / L_CHAIN) - np.cos(bl * x / L_CHAIN)
                     - sig * (np.sinh(bl * x / L_CHAIN) - np.sin(bl * x / L_CHAIN)))
    xs = np.linspace(0.0, L_CHAIN, 100_001)
    ratio = np.trapezoid(phi(xs) ** 2, xs) / L_B / np.sum(phi(np.arange(1, N_CHAIN) * L_B) ** 2)
    omega_eb = bl ** 2 * np.sqrt(E_B * I_AREA / (M_S / L_B * L_CHAIN ** 4))
    omega_lumped = omega_eb * np.sqrt(ratio)
    print(f"vibration: {len(t_cross)} zero crossings, omega {omega:.4f} rad/s vs chain "
          f"eigenvalue {OMEGA_1:.4f} (rel err {err:.1e}); EB {omega_eb:.2f}, EB lumped-mass "
          f"{omega_lumped:.2f} ({omega / omega_lumped - 1:+.2e})")
    assert len(t_cross) >= 10
    # Tight: the release shape is 98+% mode 1; higher modes shift single crossings
    # (half periods scatter ~1%) but the mean over ~6 periods is good to ~1e-4, leapfrog
    # dispersion (omega dt)^2/24 ~ 2e-7. Tolerance 1e-3.
    assert err < 1e-3
    # Loose: shear flexibility and rotary inertia J_s of the chain lower omega by
    # O(3 E I/(G A L^2)) ~ 0.5% below the lumped-mass Euler-Bernoulli value: 1%.
    assert abs(omega / omega_lumped - 1.0) < 1e-2


# ---------------------------------------------------------------- 5. energy
def test_energy_bounded_without_damping(released_cantilever):
    """Free, tumbling, vibrating fibre (all four bond modes and large frame rotation)."""
    rng = np.random.default_rng(1)
    s0 = straight_chain()
    x0 = np.asarray(s0.x)
    spin = np.array([15.0, -25.0, 60.0])      # rad/s: 5.8 rad of tumbling in the run
    v0 = np.cross(spin, x0[0] - x0[0].mean(0))[None] + 0.05 * rng.normal(size=x0.shape)
    v0 -= v0.mean(axis=1, keepdims=True)
    w0 = spin + 20.0 * rng.normal(size=x0.shape)
    f, t = tip_load()
    _, _, _, rec = run_chain(make_params(beta_b=0.0), Spheres(jnp.asarray(x0), jnp.asarray(v0),
                             jnp.asarray(w0)), init_bonds(1, N_CHAIN), jnp.ones((1, N_CHAIN, 1)),
                             f, t, DT, 0.0, N_STEPS)
    e = np.asarray(rec[5])
    w = N_STEPS // 20
    drift = abs(e[-w:].mean() - e[:w].mean()) / e[0]
    dev = np.abs(e / e[0] - 1.0).max()
    # Released cantilever too (the clamp does no work): its energy is P y_tip / 2.
    e_c = np.asarray(released_cantilever[3][5])
    drift_c = abs(e_c[-w:].mean() - e_c[:w].mean()) / e_c[0]
    print(f"energy: free fibre drift {drift:.1e}, max deviation {dev:.1e}; "
          f"cantilever drift {drift_c:.1e}, max deviation {np.abs(e_c / e_c[0] - 1).max():.1e}")
    # Leapfrog is symplectic: for elastic forces the energy error oscillates with
    # amplitude O((omega dt)^2) and has no secular part; the incremental bond law is
    # elastic up to O((w dt)^2) frame-rotation terms. Drift (mean of the last 5% minus
    # the first 5%) < 1e-3 as asked (measured ~1e-6; projecting on the current instead
    # of the half-step axis gives 1.5e-3 here). The fluctuation is bounded by
    # (omega_max dt)^2/8 ~ 3% of the high-mode share: 1e-2.
    assert drift < 1e-3 and drift_c < 1e-3
    assert dev < 1e-2
    np.testing.assert_allclose(e_c[0], 0.5 * P_BEND * discrete_cantilever_deflection(P_BEND)[0][-1],
                               rtol=1e-5)   # first mid-step KE is ~(omega_1 dt)^2 of U


# ---------------------------------------------------------------- 6. bond damping
def test_bond_damping_restitution_two_spheres():
    beta = 3.35e-2
    p = make_params(beta_b=beta)
    strain = 1e-3
    k_n = float(bond_stiffness(p)[0])
    x = np.zeros((1, 2, 3))
    x[0, 1, 0] = L_B * (1.0 + strain)          # released from rest, stretched
    s0 = Spheres(jnp.asarray(x), jnp.zeros((1, 2, 3)), jnp.zeros((1, 2, 3)))
    b0 = init_bonds(1, 2).replace(f_n=jnp.full((1, 1), k_n * L_B * strain))
    dt = 0.02 * DT_CRI                          # ~220 steps per period of the pair
    z = jnp.zeros((1, 2, 3))
    _, _, _, rec = run_chain(p, s0, b0, jnp.ones((1, 2, 1)), z, z, dt, 0.0, 4000)
    xt, xf, vt, vf = (np.asarray(a) for a in rec[:4])
    delta = (xt[:, 0] - xf[:, 0] - L_B)[:-1]    # stretch at t_n
    vr = vt[:, 0] - vf[:, 0]
    v_n = 0.5 * (vr[:-1] + vr[1:])              # relative velocity at t_n
    i = np.nonzero(np.sign(delta[1:]) != np.sign(delta[:-1]))[0]
    frac = delta[i] / (delta[i] - delta[i + 1])
    v_eq = np.abs(v_n[i] + frac * (v_n[i + 1] - v_n[i]))   # at the equilibrium passages
    ratios = v_eq[1:] / v_eq[:-1]
    # Independent reference: free pair, reduced mass m/2, c = beta sqrt(2 m K) is a
    # damping ratio beta; passages are half a damped period apart, so
    # e_b = exp(-pi beta / sqrt(1 - beta^2)), i.e. beta = -ln e / sqrt(pi^2 + ln^2 e).
    e_ref = np.exp(-np.pi * beta / np.sqrt(1.0 - beta ** 2))
    print(f"damping: {len(ratios)} passage ratios, mean {ratios.mean():.6f} "
          f"(min {ratios.min():.6f}, max {ratios.max():.6f}) vs e_b {e_ref:.6f}")
    assert abs(e_ref - 0.9) < 1e-3            # the paper's pairing 3.35e-2 <-> 0.9
    assert len(ratios) >= 30
    # The explicit damping (v_{n-1/2}) biases the decay rate by ~beta omega dt = 1e-3
    # relative, i.e. e by ~1e-4; interpolation at the passage ~(omega dt)^2/8 = 1e-4.
    assert abs(ratios.mean() - e_ref) < 3e-4
    assert np.abs(ratios - e_ref).max() < 5e-4
    np.testing.assert_allclose(float(bond_damping_from_restitution(0.9)), 3.35e-2, atol=5e-5)
    np.testing.assert_allclose(float(bond_restitution_from_damping(
        bond_damping_from_restitution(0.7))), 0.7, rtol=1e-12)


# ---------------------------------------------------------------- 7. rigid motion
def _rotation(axis, angle):
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@jax.jit
def _prescribed(params, bonds, xs, vs, ws, dt):
    def step(b, inp):
        f, t, b = bond_forces(*inp, b, params, dt)
        return b, (jnp.abs(f).max(), jnp.abs(t).max())
    return jax.lax.scan(step, bonds, (xs, vs, ws))


def test_rigid_motion_builds_no_load():
    """Prescribed rigid rotation + translation of a crooked fibre; leapfrog velocities."""
    rng = np.random.default_rng(0)
    n, n_steps, dt = 6, 3000, 2e-5
    dirs = np.array([1.0, 0.0, 0.0]) + 0.3 * rng.normal(size=(n - 1, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    X = np.concatenate([np.zeros((1, 3)), np.cumsum(L_B * dirs, axis=0)])
    spin = np.array([20.0, -35.0, 50.0])        # rad/s
    vel = np.array([0.3, -0.2, 0.1])            # m/s
    th = np.linalg.norm(spin) * dt              # rotation per step, 1.3e-3 rad
    c = X.mean(0)
    ts = np.arange(n_steps + 1) * dt
    xs = np.stack([c + vel * t + (X - c) @ _rotation(spin, np.linalg.norm(spin) * t).T
                   for t in ts])[:, None]
    vs = (xs[1:] - xs[:-1]) / dt                 # half-step (chord) velocities, as leapfrog
    ws = np.broadcast_to(spin, vs.shape)
    p = make_params()
    k_n, k_t, k_tor, k_ben = (float(k) for k in bond_stiffness(p))
    axis0 = (X[1:] - X[:-1]) / L_B

    def perp(a):
        return a - np.sum(a * axis0, 1, keepdims=True) * axis0

    pre = BondState(f_n=jnp.asarray(1e-3 * k_n * L_B * rng.normal(size=(1, n - 1))),
                    f_t=jnp.asarray(1e-3 * k_t * L_B * perp(rng.normal(size=(n - 1, 3)))[None]),
                    m_n=jnp.asarray(1e-3 * k_tor * rng.normal(size=(1, n - 1))),
                    m_t=jnp.asarray(1e-3 * k_ben * perp(rng.normal(size=(n - 1, 3)))[None]))
    q_end = _rotation(spin, np.linalg.norm(spin) * ts[-1])
    # Error budget: the chord velocity (x_n - x_{n-1})/dt and the spin w differ in the
    # rotation by O(theta^3): each step leaves a shear slip <= l theta^3/12, and the
    # linear twist (w . n) dt differs from the exact swing-twist angle by O(theta^3);
    # over N steps both stay below N theta^3/12 = 5e-7 (relative to K_t l, or to the
    # load). Tolerance 2x that. Without carrying the stored vectors with the frame the
    # preloaded f_t, m_t would be off by O(1) after 3.9 rad of rotation.
    budget = 2.0 * n_steps * th ** 3 / 12.0
    jargs = (jnp.asarray(xs[1:]), jnp.asarray(vs), jnp.asarray(ws), dt)
    for b0 in (init_bonds(1, n), pre):
        b, (fmax, tmax) = _prescribed(p, b0, *jargs)
        ft_body = np.asarray(b.f_t[0]) @ q_end      # Q^T f, rows
        mt_body = np.asarray(b.m_t[0]) @ q_end
        err_ft = np.abs(ft_body - np.asarray(b0.f_t[0])).max()
        err_mt = np.abs(mt_body - np.asarray(b0.m_t[0])).max()
        scale_mt = max(np.abs(np.asarray(b0.m_t)).max(), 1e-300)
        print(f"rigid motion ({'preloaded' if b0 is pre else 'unloaded'}), {th * n_steps:.2f} rad:"
              f" f_n err {np.abs(b.f_n - b0.f_n).max():.1e} N, f_t err {err_ft:.1e} N"
              f" (K_t l = {k_t * L_B:.2e}), m_n err {np.abs(b.m_n - b0.m_n).max():.1e},"
              f" m_t err {err_mt:.1e} N m (scale {scale_mt:.1e})")
        np.testing.assert_allclose(np.asarray(b.f_n), np.asarray(b0.f_n), rtol=0,
                                   atol=1e-12 * k_n * L_B)   # exact up to rounding
        np.testing.assert_allclose(np.asarray(b.m_n), np.asarray(b0.m_n), rtol=0,
                                   atol=1e-12 * k_tor)
        assert err_ft < budget * (k_t * L_B + np.abs(np.asarray(b0.f_t)).max())
        assert err_mt <= budget * np.abs(np.asarray(b0.m_t)).max()
        if b0 is not pre:
            # unloaded: sphere loads are only the slip residual and its damping
            assert float(jnp.max(fmax)) < budget * k_t * L_B


# ---------------------------------------------------------------- 8. vmap and grad
N_GRAD_STEPS = 300


def _tip_deflection(E_b):
    """Tip y of the damped, clamped chain 300 steps after a tip load is applied."""
    p = make_params(E_b=E_b)
    f, t = tip_load(force=(0.0, P_BEND, 0.0))
    s, _, _, _ = run_chain(p, straight_chain(), init_bonds(1, N_CHAIN), clamp_first(), f, t,
                           DT, 0.0, N_GRAD_STEPS)
    return s.x[0, -1, 1]


def test_vmap_and_grad_over_bond_modulus():
    e0 = E_B
    h = 1e-4 * e0
    batch = jax.jit(jax.vmap(_tip_deflection))(jnp.array([e0 - h, e0, e0 + h]))
    value, grad = jax.jit(jax.value_and_grad(_tip_deflection))(jnp.asarray(e0))
    fd = (batch[2] - batch[0]) / (2 * h)
    err = abs(float(grad) / float(fd) - 1.0)
    print(f"grad: d y_tip/d E_b = {float(grad):.10e} m/Pa, central FD {float(fd):.10e}, "
          f"rel err {err:.1e}; vmap vs single {abs(float(batch[1]) / float(value) - 1):.1e}")
    # vmap runs the same float64 program per element: agreement to rounding.
    np.testing.assert_allclose(float(batch[1]), float(value), rtol=1e-12)
    # Central FD with h/E = 1e-4: truncation (h/E)^2 ~ 1e-8 relative (y is smooth in E,
    # roughly E^-1 to E^-1/2 over 300 steps), rounding eps |y| / (h dy/dE) ~ 1e-12.
    assert err < 1e-6
    assert float(grad) != 0.0


# ---------------------------------------------------------------- brute-force reference
def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _bond_forces_reference(x, v, w, b, dt, beta_b):
    """Eqs 2.1-2.4 and 2.9-2.12 bond by bond in numpy, with explicit 3x3 matrices: the frame
    carry of a stored vector is Q(n, spin dt) (I - n n^T) R(n_from -> n) with R the minimal
    rotation I + [u]x + [u]x^2 / (1 + c) and Q the Rodrigues matrix (module docstring of
    fibrejax.dem.bonds). Written independently of the kernel's component form."""
    k_n, k_t = E_B * AREA / L_B, G_B * AREA / L_B
    k_tor, k_ben = G_B * I_POLAR / L_B, E_B * I_AREA / L_B
    c_n, c_t = beta_b * np.sqrt(2 * M_S * k_n), beta_b * np.sqrt(2 * M_S * k_t)
    c_tor, c_ben = beta_b * np.sqrt(2 * J_S * k_tor), beta_b * np.sqrt(2 * J_S * k_ben)
    unit = lambda a: a / np.linalg.norm(a)
    f_n, f_t, m_n, m_t = (np.array(a, dtype=float) for a in (b.f_n, b.f_t, b.m_n, b.m_t))
    force, torque = np.zeros_like(x), np.zeros_like(x)
    for f in range(x.shape[0]):
        for k in range(x.shape[1] - 1):
            i, j = k, k + 1
            d, dv = x[f, j] - x[f, i], v[f, j] - v[f, i]
            d_half = d - 0.5 * dt * dv
            n_new, n_half, n_old = unit(d), unit(d_half), unit(d - dt * dv)
            w_mean = 0.5 * (w[f, i] + w[f, j])
            v_rel = dv - np.cross(w_mean, d_half)
            w_rel = w[f, j] - w[f, i]
            v_n, w_n = v_rel @ n_half, w_rel @ n_half
            v_t, w_t = v_rel - v_n * n_half, w_rel - w_n * n_half
            theta = (w_mean @ n_half) * dt

            def carry(n_from, angle):
                u, c = np.cross(n_from, n_new), n_from @ n_new
                rot = np.eye(3) + _skew(u) + _skew(u) @ _skew(u) / (1 + c)
                proj = np.eye(3) - np.outer(n_new, n_new)
                return _rotation(n_new, angle) @ proj @ rot

            whole, half = carry(n_old, theta), carry(n_half, 0.5 * theta)
            f_t[f, k] = whole @ f_t[f, k] + half @ (k_t * dt * v_t)
            m_t[f, k] = whole @ m_t[f, k] + half @ (k_ben * dt * w_t)
            f_n[f, k] += k_n * dt * v_n
            m_n[f, k] += k_tor * dt * w_n
            shear = f_t[f, k] + c_t * v_t
            f_i = f_n[f, k] * n_new + shear + c_n * v_n * n_new
            m_i = m_n[f, k] * n_new + m_t[f, k] + c_tor * w_n * n_half + c_ben * w_t
            couple = np.cross(0.5 * d, shear)
            force[f, i] += f_i
            force[f, j] -= f_i
            torque[f, i] += m_i + couple
            torque[f, j] += couple - m_i
    return force, torque, (f_n, f_t, m_n, m_t)


def test_bond_forces_match_a_brute_force_evaluation():
    """The vectorised kernel (component form, shared sine and cosine of the half twist,
    reciprocal norms) against the bond-by-bond matrix formulas above, on crooked, preloaded
    fibres whose bonds turn by up to ~0.3 rad and twist by up to ~0.5 rad in one step (so
    the frame carry and the double-angle twist are exercised far from the small-angle limit).
    Tolerance 1e-12 of each quantity's largest magnitude: both sides are the same formulas
    to rounding (~1e2 float64 operations of unit-scale vectors: ~1e-14); a wrong sign, a
    missing half step or carry, a swapped stiffness or the couple on the wrong sphere is an
    O(1) error."""
    rng = np.random.default_rng(7)
    nf, n, dt, beta_b = 5, 6, 2e-4, 0.1
    x = np.cumsum(L_B * (np.array([1.0, 0, 0]) + 0.5 * rng.normal(size=(nf, n, 3))), axis=1)
    v = 0.3 * rng.normal(size=(nf, n, 3))                       # bond turns ~ dv dt / l
    w = 2.0e3 * rng.normal(size=(nf, n, 3))                     # twist ~ w dt, up to ~0.5 rad
    b = BondState(f_n=jnp.asarray(1e-3 * rng.normal(size=(nf, n - 1))),
                  f_t=jnp.asarray(1e-3 * rng.normal(size=(nf, n - 1, 3))),
                  m_n=jnp.asarray(1e-6 * rng.normal(size=(nf, n - 1))),
                  m_t=jnp.asarray(1e-6 * rng.normal(size=(nf, n - 1, 3))))
    p = make_params(beta_b=beta_b)
    f, t, b1 = jax.jit(bond_forces)(jnp.asarray(x), jnp.asarray(v), jnp.asarray(w), b, p, dt)
    f_ref, t_ref, b_ref = _bond_forces_reference(x, v, w, b, dt, beta_b)
    twist = np.abs(0.5 * np.sum((w[:, 1:] + w[:, :-1]) * (x[:, 1:] - x[:, :-1]), -1)) / L_B * dt
    assert twist.max() > 0.2                                    # far from small angles
    for name, got, ref in (("force", f, f_ref), ("torque", t, t_ref), ("f_n", b1.f_n, b_ref[0]),
                           ("f_t", b1.f_t, b_ref[1]), ("m_n", b1.m_n, b_ref[2]),
                           ("m_t", b1.m_t, b_ref[3])):
        got = np.asarray(got)
        err = np.abs(got - ref).max() / np.abs(ref).max()
        print(f"{name}: max |kernel - reference| / max |reference| = {err:.1e}")
        assert err < 1e-12, name


# ---------------------------------------------------------------- other properties
def test_single_sphere_fibres_have_no_bonds():
    b = init_bonds(3, 1)
    assert b.f_n.shape == (3, 0) and b.f_t.shape == (3, 0, 3)
    x = jnp.asarray(np.random.default_rng(2).normal(size=(3, 1, 3)))
    f, t, b1 = jax.jit(bond_forces)(x, x, x, b, make_params(), DT)
    assert f.shape == (3, 1, 3) and t.shape == (3, 1, 3)
    assert float(jnp.abs(f).max()) == 0.0 and float(jnp.abs(t).max()) == 0.0
    assert float(bond_elastic_energy(b1, make_params())) == 0.0


def test_bond_loads_conserve_momentum():
    """Newton's third law: sum of forces and of moments (x cross F + T) vanish."""
    rng = np.random.default_rng(3)
    n, nf = 7, 4
    x = np.cumsum(L_B * (np.array([1.0, 0, 0]) + 0.4 * rng.normal(size=(nf, n, 3))), axis=1)
    v = 0.1 * rng.normal(size=(nf, n, 3))
    w = 50.0 * rng.normal(size=(nf, n, 3))
    b = BondState(f_n=jnp.asarray(1e-3 * rng.normal(size=(nf, n - 1))),
                  f_t=jnp.asarray(1e-3 * rng.normal(size=(nf, n - 1, 3))),
                  m_n=jnp.asarray(1e-6 * rng.normal(size=(nf, n - 1))),
                  m_t=jnp.asarray(1e-6 * rng.normal(size=(nf, n - 1, 3))))
    f, t, _ = bond_forces(jnp.asarray(x), jnp.asarray(v), jnp.asarray(w), b, make_params(), DT)
    f, t = np.asarray(f), np.asarray(t)
    scale_f = np.abs(f).max()
    np.testing.assert_allclose(f.sum(axis=1), 0.0, atol=1e-13 * scale_f)
    moment = (np.cross(x, f) + t).sum(axis=1)
    np.testing.assert_allclose(moment, 0.0, atol=1e-13 * scale_f * np.abs(x).max())


def test_bad_input_raises():
    with pytest.raises(ValueError, match="n_per_fibre"):
        init_bonds(2, 0)
    with pytest.raises(ValueError, match="n_fibres"):
        init_bonds(2.5, 3)
    x = jnp.zeros((2, 4, 3))
    with pytest.raises(ValueError, match="bonds"):
        bond_forces(x, x, x, init_bonds(2, 5), make_params(), DT)
    with pytest.raises(ValueError, match="x must have shape"):
        bond_forces(jnp.zeros((4, 3)), jnp.zeros((4, 3)), jnp.zeros((4, 3)),
                    init_bonds(1, 4), make_params(), DT)
    with pytest.raises(ValueError, match="e_b"):
        bond_damping_from_restitution(1.5)
    with pytest.raises(ValueError, match="beta_b"):
        bond_restitution_from_damping(1.2)
