"""Tests of fibrejax.analysis on constructed states with known answers.

Every expected value comes from geometry or arithmetic done here independently
of the implementation (hand-built chains, set bookkeeping, closed forms).
Tolerances: 1e-12-ish for exact float64 geometry (a few ulps of the O(1)-O(100)
numbers involved); statistical or resolution-based ones are derived where used.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax import analysis as fa

D_S = 2.184e-3          # sphere diameter of the paper's AR = 6 fibre (m)
R_S = D_S / 2


def chain(start, directions, spacing=D_S):
    """Sphere centres of a chain from its first centre and unit bond directions."""
    pts = [np.asarray(start, float)]
    for d in directions:
        d = np.asarray(d, float)
        pts.append(pts[-1] + spacing * d / np.linalg.norm(d))
    return np.array(pts)


def straight(start, direction, n, spacing=D_S):
    return chain(start, [direction] * (n - 1), spacing)


def rotate(v, axis, angle):
    """Rodrigues rotation of v about a unit axis by angle (rad)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return (v * math.cos(angle) + np.cross(axis, v) * math.sin(angle)
            + axis * np.dot(axis, v) * (1 - math.cos(angle)))


# ---------------------------------------------------------------- orientation

def test_orientation_of_aligned_beds():
    n = 6
    up, x_dir, z_dir = (0, 1, 0), (1, 0, 0), (0, 0, 1)
    d30 = (math.sin(math.radians(30)), math.cos(math.radians(30)), 0.0)
    # 30 deg from y with a different azimuth, and a fibre pointing downwards (axis has no sign)
    d30b = rotate(np.array(d30), (0, 1, 0), 1.1)
    down60 = (math.sin(math.radians(60)) / math.sqrt(2), -math.cos(math.radians(60)),
              math.sin(math.radians(60)) / math.sqrt(2))
    x = np.stack([straight((0.01 * i, 0.02, 0.003), d, n)
                  for i, d in enumerate([up, x_dir, z_dir, d30, d30b, down60])])
    theta = np.asarray(fa.orientation_angles(x))
    # exact geometry; 1e-10 deg covers float64 rounding of the chain construction
    np.testing.assert_allclose(theta, [0, 90, 90, 30, 30, 60], atol=1e-10)
    # the leading (time) axis is kept
    assert fa.orientation_angles(np.stack([x, x])).shape == (2, 6)
    with pytest.raises(ValueError, match="at least 2 spheres"):
        fa.orientation_angles(x[:, :1])


def test_orientation_pdf_and_vertical_fraction():
    # 3 fibres at 30 deg, 5 at 60 deg, 2 at 90 deg
    theta = np.array([30.0] * 3 + [60.0] * 5 + [90.0] * 2)
    dens, edges = fa.orientation_pdf(theta, bins=9)
    dens, edges = np.asarray(dens), np.asarray(edges)
    width = np.diff(edges)
    assert edges[0] == 0 and edges[-1] == 90
    np.testing.assert_allclose(np.sum(dens * width), 1.0, rtol=1e-12)
    # bin [30, 40) holds 3/10 of the fibres, [60, 70) 5/10, the last bin [80, 90] 2/10
    np.testing.assert_allclose(dens * width, [0, 0, 0, .3, 0, 0, .5, 0, .2], atol=1e-12)
    assert float(fa.vertical_fraction(theta)) == pytest.approx(0.3, abs=1e-12)
    # time series [T, F] -> fraction per instant; 45 deg counts as vertical
    series = np.array([[0.0, 45.0, 46.0, 90.0], [10.0, 20.0, 30.0, 80.0]])
    np.testing.assert_allclose(np.asarray(fa.vertical_fraction(series)), [0.5, 0.75])


def test_orientation_fractions_count_fibres_in_each_range():
    # by hand: ranges 0-15, 15-30, ..., 75-90 (the last closed); 45 deg falls in 45-60,
    # so 0-45 adds up to vertical_fraction except for fibres at exactly 45 deg
    theta = np.array([[0.0, 10.0, 15.0, 44.0, 50.0, 90.0, 89.9, 30.0],
                      [45.0, 45.0, 60.0, 61.0, 75.0, 1.0, 2.0, 3.0]])
    f = np.asarray(fa.orientation_fractions(theta))
    np.testing.assert_allclose(f, [[2, 1, 2, 1, 0, 2], [3, 0, 0, 2, 2, 1]] / np.float64(8),
                               atol=1e-15)
    np.testing.assert_allclose(f.sum(axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(f[0, :3].sum(), fa.vertical_fraction(theta[0]), atol=1e-15)
    assert f[1, :3].sum() == pytest.approx(float(fa.vertical_fraction(theta[1])) - 2 / 8)
    assert np.asarray(fa.orientation_fractions(theta[0], edges=(0, 45, 90))) == \
        pytest.approx([5 / 8, 3 / 8])
    with pytest.raises(ValueError, match="edges"):
        fa.orientation_fractions(theta, edges=(0, 50, 40))


def test_isotropic_orientations_follow_sin_theta():
    # Isotropic axes: p(theta) = sin(theta) on [0, 90] deg, vertical fraction 1 - cos 45.
    rng = np.random.default_rng(0)
    m = 20000
    d = rng.normal(size=(m, 3))
    x = np.stack([np.zeros((m, 3)), d / np.linalg.norm(d, axis=1, keepdims=True) * D_S], axis=1)
    theta = fa.orientation_angles(x)
    p = 1 - math.cos(math.radians(45))
    sigma = math.sqrt(p * (1 - p) / m)
    # binomial standard error 3.2e-3; 4 sigma keeps a correct code failing < 1e-4 of the time
    assert abs(float(fa.vertical_fraction(theta)) - p) < 4 * sigma
    dens, edges = map(np.asarray, fa.orientation_pdf(theta, bins=9))
    a, b = np.radians(edges[:-1]), np.radians(edges[1:])
    expected = (np.cos(a) - np.cos(b)) / np.degrees(b - a)   # bin-averaged sin, per degree
    counts_sigma = np.sqrt(expected * np.diff(edges) * m) / (m * np.diff(edges))
    assert np.all(np.abs(dens - expected) < 4 * counts_sigma + 1e-12)
    # the fractions of fig 8b: cos a - cos b per range, within 4 binomial standard errors
    e = np.radians(np.array([0, 15, 30, 45, 60, 75, 90.0]))
    q = np.cos(e[:-1]) - np.cos(e[1:])
    got = np.asarray(fa.orientation_fractions(theta))
    assert np.all(np.abs(got - q) < 4 * np.sqrt(q * (1 - q) / m))


# ------------------------------------------------------------ height, porosity

def test_bed_height_of_hand_made_fibres():
    n = 4
    L = (n - 1) * D_S
    # horizontal fibre at y = 1 mm, vertical fibre centred at 5 mm, tilted centred at 3 mm
    f1 = straight((0.0, 1e-3, 0.0), (1, 0, 0), n)
    f2 = straight((0.01, 5e-3 - L / 2, 0.0), (0, 1, 0), n)
    f3 = straight((0.02, 3e-3 - L / 2 * math.cos(0.4), 0.0), (math.sin(0.4), math.cos(0.4), 0), n)
    x = np.stack([f1, f2, f3])
    # eq 4.1 by hand: 2 (1 + 5 + 3) mm / 3 = 6 mm
    assert float(fa.bed_height(x)) == pytest.approx(6e-3, rel=1e-12)
    assert float(fa.bed_height(x, y_bottom=1e-3)) == pytest.approx(4e-3, rel=1e-12)
    np.testing.assert_allclose(np.asarray(fa.bed_height(np.stack([x, x + [0, 1e-3, 0]]))),
                               [6e-3, 8e-3], rtol=1e-12)


def test_simple_cubic_lattice_porosity():
    # Spheres (AR = 1 "fibres", n = 1) on a simple cubic lattice of spacing d filling
    # [0, nx d] x [0, ny d] x [0, nz d]: eq 4.1 gives the top ny d exactly and the
    # porosity is 1 - pi/6 (one sphere of volume pi d^3 / 6 per cube d^3).
    nx, ny, nz = 5, 7, 3
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    centres = (np.stack([i, j, k], -1).reshape(-1, 3) + 0.5) * D_S
    x = centres[:, None, :]
    H = fa.bed_height(x)
    assert float(H) == pytest.approx(ny * D_S, rel=1e-12)
    eps = fa.bed_porosity(x, R_S, (nx * D_S) * (nz * D_S), H)
    assert float(eps) == pytest.approx(1 - math.pi / 6, rel=1e-12)
    # the same spheres grouped as fibres of 3 along x (same N, same volume)
    assert float(fa.bed_porosity(x.reshape(-1, 1, 3).reshape(35, 3, 3), R_S,
                                 nx * nz * D_S ** 2, H)) == pytest.approx(1 - math.pi / 6)
    with pytest.raises(ValueError, match="height"):
        fa.bed_porosity(x, R_S, 1.0, 0.0)


# --------------------------------------------------------------------- mixing

def set_reference_rate(y0, y1, dt):
    """Eq 4.2 by explicit set bookkeeping (sorted ids), independent of the code."""
    n = len(y0)
    half = n // 2
    order0 = sorted(range(n), key=lambda i: (y0[i], i))
    order1 = sorted(range(n), key=lambda i: (y1[i], i))
    lower0 = set(order0[:half])
    upper1 = set(order1[n - half:])
    return 100.0 * len(upper1 & lower0) / (half * dt)


def test_mixing_rate_hand_made_swap():
    n, k, dt = 10, 2, 0.05
    y0 = np.arange(n) * 1e-3                    # fibres 0-4 lower, 5-9 upper
    y1 = y0.copy()
    y1[[0, 3]], y1[[7, 9]] = y0[[7, 9]], y0[[0, 3]]   # exchange k = 2 fibres
    # R = k / (N/2 dt) * 100 = 2 / (5 * 0.05) * 100 = 800 %/s
    assert float(fa.mixing_rate(y0, y1, dt)) == pytest.approx(100 * k / (5 * dt), rel=1e-12)
    # a whole-bed shift with no reordering mixes nothing
    assert float(fa.mixing_rate(y0, y0 + 0.02, dt)) == 0.0
    # odd N: the median fibre is in neither half; moving it to the top is not "new"
    y0 = np.arange(11) * 1e-3                   # lower 0-4, median 5, upper 6-10
    y1 = y0.copy()
    y1[5], y1[10] = 20e-3, 5e-3                 # median -> top, fibre 10 -> median
    assert float(fa.mixing_rate(y0, y1, dt)) == 0.0
    y1[2] = 30e-3                               # a lower fibre jumps to the top
    assert float(fa.mixing_rate(y0, y1, dt)) == pytest.approx(100 / (5 * dt), rel=1e-12)


def test_mixing_rate_against_set_bookkeeping_and_series_mean():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.01, 0.03, size=12))
    for n in (9, 16):
        y = rng.uniform(0, 0.05, size=(t.size, n))
        tk, dtk, r = fa.mixing_rate_series(t, y)
        ref = [set_reference_rate(y[i], y[i + 1], t[i + 1] - t[i]) for i in range(t.size - 1)]
        np.testing.assert_allclose(r, ref, rtol=1e-12)
        # time average weighted by dt: sum dN / (N_up sum dt) * 100
        dN = np.array(ref) * (n // 2) * dtk / 100
        expected = 100 * dN.sum() / ((n // 2) * dtk.sum())
        assert fa.mean_mixing_rate(t, y) == pytest.approx(expected, rel=1e-12)
        # lag 2 uses pairs (k, k + 2)
        _, _, r2 = fa.mixing_rate_series(t, y, lag=2)
        np.testing.assert_allclose(r2[0], set_reference_rate(y[0], y[2], t[2] - t[0]))
    with pytest.raises(ValueError, match="no snapshot pair"):
        fa.mean_mixing_rate(t, y, t_start=t[-1])
    with pytest.raises(ValueError, match="dt"):
        fa.mixing_rate(y[0], y[1], 0.0)


# ---------------------------------------------------------------- deformation

def test_deformation_of_bent_and_straight_chains():
    n = 8
    straight_x = straight((0, 0.01, 0), (1, 0.3, -0.2), n)
    # planar chain turning by 30 deg at every joint
    dirs = [rotate(np.array([1.0, 0, 0]), (0, 0, 1), math.radians(30) * j) for j in range(n - 1)]
    planar = chain((0, 0.01, 0), dirs)
    # non-planar chain: each bond turns by 30 deg about a random axis normal to the previous bond
    rng = np.random.default_rng(2)
    dirs = [np.array([0.0, 1.0, 0.0])]
    for _ in range(n - 2):
        axis = np.cross(dirs[-1], rng.normal(size=3))
        dirs.append(rotate(dirs[-1], axis, math.radians(30)))
    spatial = chain((0, 0.01, 0), dirs)
    x = np.stack([straight_x, planar, spatial])
    S = np.asarray(fa.deformation_parameter(x))
    # S = (pi/6) / (2 pi/3) = 0.25 for a constant 30 deg turn; 1e-12 for float64 rounding
    np.testing.assert_allclose(S, [0.0, 0.25, 0.25], atol=1e-12)
    assert float(fa.mean_deformation_parameter(x)) == pytest.approx(0.5 / 3, abs=1e-12)
    # rigid motions leave S unchanged
    Rz = np.array([[0.6, -0.8, 0], [0.8, 0.6, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(np.asarray(fa.deformation_parameter(x @ Rz.T + 0.3)), S, atol=1e-12)


def test_deformation_with_mixed_angles_and_limits():
    turns = np.radians([10.0, 50.0, 90.0, 120.0])
    dirs = [np.array([1.0, 0, 0])]
    for a in turns:
        dirs.append(rotate(dirs[-1], (0, 0, 1), a))
    x = chain((0, 0, 0), dirs)[None]
    np.testing.assert_allclose(np.asarray(fa.bond_angles(x))[0], turns, atol=1e-12)
    expected = math.sqrt(np.mean(turns ** 2)) / (2 * math.pi / 3)
    assert float(fa.deformation_parameter(x)[0]) == pytest.approx(expected, rel=1e-12)
    # phi_max: a zigzag whose spheres j and j+2 touch (equilateral triangles) has S = 1
    zig = chain((0, 0, 0), [rotate(np.array([1.0, 0, 0]), (0, 0, 1), (-1) ** j * math.radians(60))
                            for j in range(6)])[None]
    assert np.min(np.linalg.norm(zig[0, 2:] - zig[0, :-2], axis=1)) == pytest.approx(D_S, rel=1e-12)
    assert float(fa.deformation_parameter(zig)[0]) == pytest.approx(1.0, rel=1e-12)
    # AR = 1 and 2-sphere fibres have no bond angle: S = 0 by definition
    two = np.stack([straight((0, 0, 0), (1, 1, 0), 2)] * 3)
    np.testing.assert_array_equal(np.asarray(fa.deformation_parameter(two)), 0.0)
    np.testing.assert_array_equal(np.asarray(fa.deformation_parameter(two[:, :1])), 0.0)


# --------------------------------------------------------------------- forces

def test_resultant_force_and_torque():
    n = 5
    L = (n - 1) * D_S
    x = np.stack([straight((0, 0.01, 0), (1, 0, 0), n), straight((0.02, 0.01, 0), (0, 1, 1), n)])
    f = np.zeros_like(x)
    f[0] = [0.0, 2e-5, 1e-5]                       # uniform force on fibre 0
    f[1, 0], f[1, -1] = [0, 0, -3e-5], [0, 0, 3e-5]  # a couple on fibre 1
    F, T = map(np.asarray, fa.fibre_resultant(f, x))
    np.testing.assert_allclose(F[0], n * f[0, 0], rtol=1e-12)
    np.testing.assert_allclose(T[0], 0.0, atol=1e-20)      # uniform force: no torque
    np.testing.assert_allclose(F[1], 0.0, atol=1e-20)      # a couple: no force ...
    # ... and torque d x f with d = L (0, 1, 1)/sqrt 2, f = 3e-5 z: L 3e-5 / sqrt 2 (1, 0, 0)
    np.testing.assert_allclose(T[1], [L * 3e-5 / math.sqrt(2), 0, 0], rtol=1e-12, atol=1e-22)
    # random forces: torque about the origin = T_res + x_c x F_res (transfer of moments)
    rng = np.random.default_rng(3)
    f = rng.normal(size=x.shape) * 1e-5
    F, T = map(np.asarray, fa.fibre_resultant(f, x))
    T_origin = np.sum(np.cross(x, f), axis=1)
    xc = x.mean(axis=1)
    np.testing.assert_allclose(T_origin, T + np.cross(xc, F), rtol=1e-10, atol=1e-22)


def test_normalized_force_of_a_supported_fibre():
    n, m_s = 6, 500 * math.pi * D_S ** 3 / 6
    G = fa.fibre_weight(n, m_s, (0.0, -9.81, 0.0))
    assert float(G) == pytest.approx(n * m_s * 9.81, rel=1e-12)
    x = np.stack([straight((0.01 * i, 0.01, 0), (1, 0, 0), n) for i in range(4)])
    # gas force per sphere exactly carrying each sphere's weight: F_gf / G_f = 1
    f = np.broadcast_to([0.0, m_s * 9.81, 0.0], x.shape)
    F, _ = fa.fibre_resultant(f, x)
    np.testing.assert_allclose(np.asarray(fa.normalized_gas_fibre_force(F, G)), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(fa.normalized_gas_fibre_force(F, G, component=1)), 1.0)
    dens, edges = fa.gas_fibre_force_pdf(np.linspace(0.2, 2.0, 50), bins=10)
    assert float(jnp.sum(dens * jnp.diff(edges))) == pytest.approx(1.0, rel=1e-12)


# --------------------------------------------------------------------- energy

def test_energies_of_rigid_motion():
    n, rho = 6, 500.0
    m_s = rho * math.pi * D_S ** 3 / 6
    J_s = 0.4 * m_s * R_S ** 2
    x = straight((0.0, 0.02, 0.0), (1, 0, 0), n)[None]
    xc = x[0].mean(axis=0)
    Omega = np.array([0.0, 0.0, 3.0])
    V = np.array([0.1, -0.2, 0.05])
    v = (V + np.cross(Omega, x[0] - xc))[None]
    w = np.broadcast_to(Omega, x.shape)
    # rigid body: KE = M V^2 / 2 + I Omega^2 / 2, I = n J_s + m_s sum d_j^2 (parallel axes)
    I = n * J_s + m_s * np.sum(np.sum((x[0] - xc)[:, :2] ** 2, axis=1))
    expected = 0.5 * n * m_s * V @ V + 0.5 * I * Omega @ Omega
    assert float(fa.kinetic_energy(v, w, m_s, J_s)) == pytest.approx(expected, rel=1e-12)
    assert float(fa.rotational_kinetic_energy(w, J_s)) == pytest.approx(
        0.5 * n * J_s * 9.0, rel=1e-12)
    # potential energy of a fibre at centre height 0.02 m is M g 0.02; lifting by 1 cm adds M g 0.01
    series = np.stack([x, x + [0, 0.01, 0]])
    Ep = np.asarray(fa.gravitational_potential_energy(series, m_s))
    np.testing.assert_allclose(Ep, n * m_s * 9.81 * np.array([0.02, 0.03]), rtol=1e-12)
    assert float(fa.gravitational_potential_energy(x, m_s, reference_height=0.02)) == \
        pytest.approx(0.0, abs=1e-18)


def test_dominant_period_of_noisy_sinusoids():
    rng = np.random.default_rng(4)
    dt = 2e-3
    t = np.arange(0.0, 4.1, dt)          # 10.25 periods of 0.4 s: the peak falls between bins
    base = 0.05 * t + 1.0                 # trend, removed by the detrending
    noise = 0.3 * rng.normal(size=t.size)
    s1 = base + np.sin(2 * np.pi * t / 0.4) + 0.35 * np.sin(2 * np.pi * t / 0.13 + 1) + noise
    s2 = base + 0.35 * np.sin(2 * np.pi * t / 0.4) + np.sin(2 * np.pi * t / 0.13 + 1) + noise
    # Resolution: df = 1 / 4.1 s = 0.24 Hz, padded grid df/8 = 0.03 Hz, so the grid peak alone
    # is within 0.6 % of 2.5 Hz. Measured after interpolation: -3e-4 and -7e-5 with the noise
    # (SNR ~ 40 dB in the peak); 2e-3 would fail for an answer off by one padded bin or more.
    assert fa.dominant_period(t, s1) == pytest.approx(0.4, rel=2e-3)
    assert fa.dominant_period(t, s2) == pytest.approx(0.13, rel=2e-3)
    # a clean sinusoid: the interpolated estimate is far finer than the 0.6 % grid (measured
    # 3e-6; the residual is the Hann lobe's departure from the parabola in log magnitude)
    assert fa.dominant_period(t, np.sin(2 * np.pi * t / 0.4)) == pytest.approx(0.4, rel=1e-4)
    with pytest.raises(ValueError, match="uniformly spaced"):
        fa.dominant_period(t ** 1.01 + t, s1)


def test_window_mean():
    t = np.sort(np.random.default_rng(5).uniform(0, 2, size=400))
    # linear signal: exact (trapezoid rule), window edges between samples
    assert fa.window_mean(t, 3.0 * t + 1.0, 0.3, 1.7) == pytest.approx(3.0 + 1.0, rel=1e-12)
    # t^2 over [0.3, 1.7]: (1.7^3 - 0.3^3) / (3 * 1.4); trapezoid error <= h_max^2 / 12 * 2
    exact = (1.7 ** 3 - 0.3 ** 3) / (3 * 1.4)
    h = np.max(np.diff(t))
    assert abs(fa.window_mean(t, t ** 2, 0.3, 1.7) - exact) <= h ** 2 / 6
    # vector-valued series along axis 0
    m = fa.window_mean(t, np.stack([t, 2 * t], axis=1), 0.5, 1.5)
    np.testing.assert_allclose(m, [1.0, 2.0], rtol=1e-12)
    with pytest.raises(ValueError, match="t_start"):
        fa.window_mean(t, t, 1.5, 0.5)


# ------------------------------------------------------------------- pressure

def test_ergun_against_hand_computation():
    # U = 1 m/s, eps = 0.4, d = 3.969 mm, air: 150 mu U (0.6)^2 / (0.4^3 d^2) = 964.10 Pa/m,
    # 1.75 rho U^2 0.6 / (0.4^3 d) = 4976.85 Pa/m (worked by hand to 6 digits).
    g = fa.ergun_pressure_gradient(1.0, 0.4, 3.969e-3, 1.204, 1.8e-5)
    assert float(g) == pytest.approx(964.104 + 4976.852, rel=2e-6)
    # viscous limit: linear in U with the Blake-Kozeny coefficient
    g0 = fa.ergun_pressure_gradient(1e-6, 0.4, 3.969e-3, 1.204, 1.8e-5)
    assert float(g0) == pytest.approx(964.104e-6, rel=1e-4)  # inertial part is 5e-6 of it
    # sphericity psi acts as d -> psi d_v; a chain of n touching spheres has d = d_s
    n = 6
    psi = fa.chain_sphericity(n)
    d_v = D_S * n ** (1 / 3)
    assert float(fa.ergun_pressure_gradient(1.0, 0.45, d_v, 1.204, 1.8e-5, psi)) == pytest.approx(
        float(fa.ergun_pressure_gradient(1.0, 0.45, D_S, 1.204, 1.8e-5)), rel=1e-12)
    with pytest.raises(ValueError, match="eps"):
        fa.ergun_pressure_gradient(1.0, 1.2, D_S, 1.204, 1.8e-5)


def test_bed_weight_of_case_10():
    m_s = 500 * math.pi * D_S ** 3 / 6
    # 1728 x 6 spheres, A = 0.12 x 0.024 m^2: W/A = 96.316 Pa (hand computation)
    assert float(fa.bed_weight_per_area(1728 * 6, m_s, 9.81, 0.12 * 0.024)) == pytest.approx(
        96.316, rel=1e-4)
    assert float(fa.bed_weight_per_area(1728 * 6, m_s, 9.81, 0.12 * 0.024, rho_g=1.204,
                                        rho_f=500)) == pytest.approx(96.316 * (1 - 1.204 / 500),
                                                                     rel=1e-4)
    assert float(fa.gas_hydrostatic_head(1.204, 9.81, 0.15)) == pytest.approx(1.7717, rel=1e-4)
    with pytest.raises(ValueError, match="rho_f"):
        fa.bed_weight_per_area(10, m_s, 9.81, 1.0, rho_g=1.204)


def synthetic_sweep(U, eps=0.45, H=0.03, P=96.0):
    """dp(U) = min(H Ergun(U), P): an Ergun packed branch meeting a flat plateau."""
    a = 150 * 1.8e-5 * (1 - eps) ** 2 / (eps ** 3 * D_S ** 2) * H
    b = 1.75 * 1.204 * (1 - eps) / (eps ** 3 * D_S) * H
    U_mf = (-a + math.sqrt(a * a + 4 * b * P)) / (2 * b)   # quadratic formula, by hand
    return np.minimum(a * U + b * U ** 2, P), U_mf, a, b


def test_umf_from_a_synthetic_curve():
    # the one plateau rule (analysis.fluidization.plateau_points) inside U_mf, against the
    # quadratic formula for an Ergun branch meeting a flat plateau
    U = np.arange(0.1, 3.01, 0.1)
    dp, U_true, a, b = synthetic_sweep(U)
    branch = U < U_true
    exact = np.zeros(U.size)                     # exact data: dp_std = 0
    U_mf, info = fa.minimum_fluidization_velocity(U, dp, exact, return_details=True)
    assert U_mf == pytest.approx(U_true, rel=1e-9)          # exact data: round-off only
    assert info["plateau"] == pytest.approx(96.0, rel=1e-12)
    np.testing.assert_array_equal(info["plateau_mask"], ~branch)
    np.testing.assert_array_equal(info["plateau_mask"], fa.plateau_points(U, dp, exact))
    np.testing.assert_allclose(info["coefficients"][1:], [a, b], rtol=1e-8)
    np.testing.assert_allclose(np.asarray(fa.dimensionless_pressure_drop(dp, info["plateau"]))[
        ~branch], 1.0, rtol=1e-12)
    # shuffled order and 1 % noise on the means, holds that fluctuate by 4 % of P (the
    # band): over 300 noise seeds the relative error of U_mf has sigma 0.65 % (max 1.7 %),
    # set by the 5 noisy branch points extrapolated to U_mf; 2 % is ~3 sigma
    rng = np.random.default_rng(6)
    dpn = dp * (1 + 0.01 * rng.normal(size=U.size))
    perm = rng.permutation(U.size)
    U_mf_n = fa.minimum_fluidization_velocity(U[perm], dpn[perm], np.full(U.size, 0.04 * 96.0))
    assert U_mf_n == pytest.approx(U_true, rel=2e-2)
    # 'linear': one-parameter least squares through the origin, a = sum U dp / sum U^2 over
    # the packed points (closed form), then U_mf = P / a
    a_lin = np.sum(U[branch] * dp[branch]) / np.sum(U[branch] ** 2)
    assert fa.minimum_fluidization_velocity(U, dp, exact, fit="linear") == pytest.approx(
        96.0 / a_lin, rel=1e-12)


def test_umf_from_the_weight_intersection_of_a_slugging_sweep():
    """fibrejax.analysis.fluidization.umf_weight_intersection against the quadratic formula:
    the packed points are exact Ergun values, so the fit and its root are exact (round-off,
    1e-9), whatever the noisy, slugging points after the first peak do."""
    from fibrejax.analysis.fluidization import umf_weight_intersection
    U = np.arange(0.2, 2.01, 0.2)
    dp, U_true, a, b = synthetic_sweep(U)
    k = int(np.argmax(U > U_true))                 # the first point past U_mf: an overshoot
    dp = dp.copy()
    dp[k] = 1.1 * 96.0
    dp[k + 1:] = 96.0 * np.resize([0.8, 1.3, 0.7, 1.2, 0.9, 1.0], U.size - k - 1)
    assert umf_weight_intersection(U, dp, 96.0) == pytest.approx(U_true, rel=1e-9)
    # one packed point: the line through the origin, U_mf = W / (dp_0 / U_0)
    assert umf_weight_intersection(U[:3], np.array([40.0, 120.0, 90.0]), 96.0) == pytest.approx(
        0.2 * 96.0 / 40.0, rel=1e-12)
    # no point before the peak, or a branch that never reaches W: NaN
    assert math.isnan(umf_weight_intersection(U[:3], np.array([120.0, 90.0, 80.0]), 96.0))
    # a packed branch levelling off at ~12 Pa (a concave fit, b < 0): it never reaches 96
    assert math.isnan(umf_weight_intersection(U[:4], np.array([10.0, 12.0, 12.2, 5.0]), 96.0))


def test_umf_band_bias_and_errors():
    # A branch point that reaches the peak's fluctuation band counts as plateau: then the
    # plateau is the mean of it and the true plateau points, and U_mf the root of the exact
    # Ergun branch at that level (quadratic formula), to round-off
    U = np.arange(0.1, 3.01, 0.1)
    _, U_true, a, b = synthetic_sweep(U)
    U2 = np.sort(np.append(U, 0.985 * U_true))
    dp2, _, _, _ = synthetic_sweep(U2)
    sd2 = np.full(U2.size, 0.05 * 96.0)
    near = (U2 < U_true) & (dp2 >= 96.0 - sd2)
    assert int(near.sum()) == 1
    n_p = int(np.sum(U2 >= U_true))
    P = (dp2[near].sum() + n_p * 96.0) / (1 + n_p)
    U_mf, info = fa.minimum_fluidization_velocity(U2, dp2, sd2, return_details=True)
    assert info["plateau"] == pytest.approx(P, rel=1e-12)
    assert U_mf == pytest.approx((-a + math.sqrt(a * a + 4 * b * P)) / (2 * b), rel=1e-9)
    assert U_true - 0.05 * 96.0 / (1 + n_p) / (a + 2 * b * U_true) <= U_mf < U_true  # the bound
    # too few packed points for the Ergun fit: a clear message; 'linear' needs only one
    Uc = np.array([0.5, 2.0, 2.5, 3.0])
    dpc = synthetic_sweep(Uc)[0]
    with pytest.raises(ValueError, match="needs at least 2 packed-bed points"):
        fa.minimum_fluidization_velocity(Uc, dpc, np.zeros(4))
    assert fa.minimum_fluidization_velocity(Uc, dpc, np.zeros(4), fit="linear") > 0
    Ud = np.array([0.3, 0.6, 2.5, 3.0])
    with pytest.raises(ValueError, match="needs at least 3 packed-bed points"):
        fa.minimum_fluidization_velocity(Ud, synthetic_sweep(Ud)[0], np.zeros(4), intercept=True)
    # no plateau: a sweep that never levels off has a one-point plateau (its last point)
    with pytest.raises(ValueError, match="at least 2 plateau points, got 1"):
        fa.minimum_fluidization_velocity(U[:5], synthetic_sweep(U[:5])[0], np.full(5, 0.5))


# ------------------------------------------------------------------------ jit

def test_snapshot_functions_trace_under_jit():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(7, 4, 3)) * 1e-3 + [0, 0.02, 0]
    y1 = rng.uniform(size=7)

    @jax.jit
    def all_of_them(x, y1, dt):
        yc = fa.fibre_centres(x)[:, 1]
        th = fa.orientation_angles(x)
        return (fa.bed_height(x), fa.mixing_rate(yc, y1, dt), fa.mean_deformation_parameter(x),
                fa.vertical_fraction(th), fa.orientation_pdf(th)[0],
                fa.gravitational_potential_energy(x, 1e-6))

    jitted = all_of_them(x, y1, 0.01)
    yc = np.asarray(fa.fibre_centres(x))[:, 1]
    th = fa.orientation_angles(x)
    eager = (fa.bed_height(x), fa.mixing_rate(yc, y1, 0.01), fa.mean_deformation_parameter(x),
             fa.vertical_fraction(th), fa.orientation_pdf(th)[0],
             fa.gravitational_potential_energy(x, 1e-6))
    for a, b in zip(jitted, eager):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


def test_unwrap_fibres_across_the_periodic_boundary():
    Lx, Lz = 0.06, 0.024
    x = straight((0.058, 0.01, 0.023), (1, 0.2, 1), 6)[None]
    wrapped = x.copy()
    wrapped[..., 0] %= Lx
    wrapped[..., 2] %= Lz
    assert np.any(wrapped != x)
    np.testing.assert_allclose(np.asarray(fa.unwrap_fibres(wrapped, (Lx, 0.15, Lz))), x,
                               rtol=0, atol=1e-15)


def test_umf_ignores_a_slug_dip_before_the_plateau():
    # A small bed can lift as a plug before it fluidizes: the mean drop at one velocity
    # falls far below the branch. That point must not join the packed-branch fit (the
    # leading rising run only), nor start the plateau. Synthetic Ergun branch
    # dp = a U + b U^2 meeting W = 50 Pa at U_mf (solved by hand), a dip at 0.9 U_mf.
    a, b, W = 20.0, 10.0, 50.0
    U_mf = (-a + np.sqrt(a * a + 4 * b * W)) / (2 * b)
    U = np.array([0.25, 0.5, 0.75, 0.9, 1.25, 1.5, 1.8]) * U_mf
    dp = np.where(U < U_mf, a * U + b * U ** 2, W)
    dp[3] = 0.55 * W                                     # the plug
    sd = np.full(U.size, 0.02 * W)
    got, info = fa.minimum_fluidization_velocity(U, dp, sd, return_details=True)
    np.testing.assert_array_equal(info["packed_mask"], [1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(info["plateau_mask"], [0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(got, U_mf, rtol=1e-9)


def test_umf_of_a_branch_that_bends_over_is_where_it_meets_the_plateau():
    # A bed that expands before it fluidizes (the paper's E_b = 4.4e2 Pa, section 5.2):
    # its branch rises steeply and flattens below Ergun's shape, here dp = P (1 - e^(-U/u0))
    # with u0 = 0.25 m/s. Its packed points (dp < 0.9 P: 0.2, 0.4 m/s) give an Ergun-shaped
    # fit a U + b U^2 with b < 0 whose peak a^2 / (-4 b) lies below P: it never reaches it,
    # so U_mf is read off the data, on the chord from the last point before the plateau
    # (0.6 m/s) to its first (0.8 m/s) at the plateau's level, here P (by hand: the plateau
    # points are 1.02 P and 0.98 P alternating, six of them: mean P; the expression below)
    P, u0 = 92.0, 0.25
    U = np.round(np.arange(0.2, 1.81, 0.2), 10)
    dp = P * (1 - np.exp(-U / u0))
    on = U >= 0.8
    dp[on] = P * np.resize([1.02, 0.98], on.sum())
    sd = np.full(U.size, 0.05 * P)                          # the holds' fluctuation
    A = np.stack([U[:2], U[:2] ** 2], 1)
    a, b = np.linalg.solve(A, dp[:2])
    assert b < 0 and a * a / (-4 * b) < P                    # the fit bends over below P
    with pytest.raises(fa.BranchBendsOver, match="never reaches the plateau"):
        fa.minimum_fluidization_velocity(U, dp, sd)
    U_mf, plateau, mask, how = fa.find_umf(U, dp, sd)
    np.testing.assert_array_equal(mask, on)
    assert plateau == pytest.approx(P, rel=1e-12)
    d_a, d_b = dp[2], dp[3]                                  # 0.6 and 0.8 m/s
    assert U_mf == pytest.approx(0.6 + 0.2 * (P - d_a) / (d_b - d_a), rel=1e-12)
    assert 0.6 < U_mf < 0.8 and how.startswith("where the measured branch reaches the plateau")
    # a first plateau point below the plateau's mean (inside the band): the chord ends on it
    dp2 = dp.copy()
    dp2[3] = 0.985 * P
    dp2[4] = 1.015 * P                                       # the mean stays P
    U2, _, _, _ = fa.find_umf(U, dp2, sd)
    assert U2 == pytest.approx(0.8, rel=1e-12)
    # a fit that reaches the plateau is not touched by the fallback
    Ue = np.arange(0.1, 3.01, 0.1)
    dpe, U_true, _, _ = synthetic_sweep(Ue)
    assert fa.find_umf(Ue, dpe, np.zeros(Ue.size))[0] == pytest.approx(U_true, rel=1e-9)
