"""Bonded-sphere fibres: parallel bonds between consecutive spheres (eqs 2.1-2.4, 2.9-2.12).

A fibre is a chain of ``n`` identical spheres; bond ``k`` joins element ``k``
(called *i* below) and element ``k + 1`` (called *j*) of the same fibre. The
bond is a massless elastic cylinder of radius r_b = r_s and length
l_b = 2 r_s (Potyondy & Cundall 2004, as summarised in seed paper §2.1) that
carries a normal force, a shear force, a twisting moment and a bending moment.
All four are *incremental*: each step adds stiffness times the relative
displacement (or rotation) increment, v dt, to the stored loads.

Layout: spheres are stored per fibre, arrays [F, n, 3], and every bond
quantity is a slice ``a[:, 1:] - a[:, :-1]`` of neighbouring elements, shape
[F, n - 1, ...]; no gathers, no scatters. Inside :func:`bond_force_rows` the bonds are
flattened and vectors split into components (:mod:`fibrejax.dem.vectors`). Positions of a fibre must be given unwrapped
(contiguous across periodic boundaries), so plain differences are bond vectors.

Sign convention: the stored loads are those the bond exerts on its *first*
sphere i (tension positive: a stretched bond pulls i towards j). Sphere j gets
the opposite force and moment, and both spheres get the couple of the shear
force, which acts at the bond mid-point x_c.

Numerical notes:

* The velocities handed in are the leapfrog half-step ones (v_{n-1/2} dt is
  the displacement from t_{n-1} to t_n), so the deformation increments are
  measured on the half-step geometry d_{n-1/2} = d_n - dt (v_j - v_i) / 2: the
  normal increment is then exactly zero for any rigid rotation (it equals
  (|d_n|^2 - |d_{n-1}|^2) / (2 |d_{n-1/2}|)), whereas projecting on the current
  axis would stretch a tumbling bond by l (1 - cos(w dt)) every step.
* Stored shear force and bending moment vectors are carried into the current
  bond frame before the increment is added: the minimal rotation taking the
  previous axis onto the current one (this removes their component along the new
  axis and keeps their magnitude), followed by a turn about the axis by the
  pair's mean spin, ((w_i + w_j)/2 . n) dt. A rigidly moving fibre therefore
  keeps its loads fixed in the body frame and builds no spurious load.
* Cost on a CPU (the largest part of a step in a dilute fibre bed, the second after the
  pair contacts in a settled one: benchmarks/README.md): the two turns share one sine and
  one cosine (of half the twist, :func:`twist_turns`), each unit axis and each turn
  costs one division, and the per-sphere arrays are read once, into the per-bond
  differences and means (a slice of a reshaped component array costs index arithmetic
  per element on XLA:CPU); intermediates are materialised where many loops use them
  (:func:`fibrejax.dem.vectors.materialize`).

All quantities SI: m, s, kg, N, N m, J.
"""
from __future__ import annotations

import operator

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from ..precision import real_dtype
from . import vectors as vec
from .oscillator import damping_ratio_from_restitution, restitution_from_damping_ratio


@pytree_dataclass
class BondState:
    """Accumulated (elastic) bond loads, leading shape [F, n - 1].

    All loads are those the bond exerts on its first sphere i = k; sphere
    j = k + 1 receives the opposite ones.

    Attributes:
      f_n: normal force along the axis n = (x_j - x_i)/|x_j - x_i|, scalar,
        tension positive, [F, n-1] (N). Eq 2.1.
      f_t: shear force vector, perpendicular to the axis, [F, n-1, 3] (N). Eq 2.2.
      m_n: twisting moment about the axis n, scalar, [F, n-1] (N m). Eq 2.3.
      m_t: bending moment vector, perpendicular to the axis, [F, n-1, 3] (N m). Eq 2.4.
    """

    f_n: jnp.ndarray
    f_t: jnp.ndarray
    m_n: jnp.ndarray
    m_t: jnp.ndarray


def init_bonds(n_fibres: int, n_per_fibre: int, dtype=None) -> BondState:
    """Unloaded bonds (every bond at its rest length and unbent) for F fibres of n spheres.

    The state handed to :func:`bond_forces` belongs to the previous step's
    positions, x - v dt (v the half-step velocity), so these zero loads say the
    fibre is at rest in that configuration. A fibre built at rest length with
    zero relative velocities (or any rigid motion) starts exactly unloaded; with
    relative velocities v_rel, the first call already adds K v_rel dt.
    ``n_per_fibre == 1`` (plain spheres) gives zero-size arrays.
    """
    for name, val in (("n_fibres", n_fibres), ("n_per_fibre", n_per_fibre)):
        try:
            ok = not isinstance(val, bool) and operator.index(val) >= 1
        except TypeError:
            ok = False
        if not ok:
            raise ValueError(f"{name} must be an integer >= 1, got {val!r}")
    dtype = real_dtype() if dtype is None else dtype
    nb = int(n_per_fibre) - 1
    nf = int(n_fibres)
    return BondState(f_n=jnp.zeros((nf, nb), dtype), f_t=jnp.zeros((nf, nb, 3), dtype),
                     m_n=jnp.zeros((nf, nb), dtype), m_t=jnp.zeros((nf, nb, 3), dtype))


# --------------------------------------------------------------------------- stiffness
def bond_stiffness(params):
    """Bond stiffnesses of a cylinder of radius r_b = r_s and length l_b = 2 r_s (eqs 2.1-2.4).

    K_n   = E_b A / l_b      (N/m),   A   = pi r_b^2        eq 2.1
    K_t   = G_b A / l_b      (N/m),                         eq 2.2
    K_tor = G_b I_p / l_b    (N m),   I_p = pi r_b^4 / 2    eq 2.3
    K_ben = E_b I / l_b      (N m),   I   = pi r_b^4 / 4    eq 2.4

    with G_b = E_b / (2 (1 + zeta)) (``params.G_b``).
    Returns (K_n, K_t, K_tor, K_ben).
    """
    r_b = params.radius
    l_b = params.bond_length
    area = jnp.pi * r_b ** 2
    inertia_area = jnp.pi * r_b ** 4 / 4.0
    inertia_polar = jnp.pi * r_b ** 4 / 2.0
    k_n = params.E_b * area / l_b
    k_t = params.G_b * area / l_b
    k_tor = params.G_b * inertia_polar / l_b
    k_ben = params.E_b * inertia_area / l_b
    return k_n, k_t, k_tor, k_ben


def bond_damping_coefficients(params):
    """Viscous bond damping coefficients (eqs 2.9-2.12).

    c_n   = beta_b sqrt(2 m_s K_n)     (N s/m)     eq 2.9
    c_t   = beta_b sqrt(2 m_s K_t)     (N s/m)     eq 2.10
    c_tor = beta_b sqrt(2 J_s K_tor)   (N m s)     eq 2.11
    c_ben = beta_b sqrt(2 J_s K_ben)   (N m s)     eq 2.12

    For two free spheres (reduced mass m_s/2) this is a damping ratio of exactly
    beta_b, so consecutive equilibrium passages have velocity ratio
    e_b = exp(-pi beta_b / sqrt(1 - beta_b^2)).
    Returns (c_n, c_t, c_tor, c_ben).
    """
    k_n, k_t, k_tor, k_ben = bond_stiffness(params)
    m_s = params.sphere_mass
    j_s = params.sphere_inertia
    b = params.beta_b
    return (b * jnp.sqrt(2.0 * m_s * k_n), b * jnp.sqrt(2.0 * m_s * k_t),
            b * jnp.sqrt(2.0 * j_s * k_tor), b * jnp.sqrt(2.0 * j_s * k_ben))


def _concrete(a):
    """numpy values of ``a``, or None while it is being traced (cannot be checked)."""
    if isinstance(a, jax.core.Tracer):
        return None
    return np.asarray(a)


def bond_damping_from_restitution(e_b):
    """beta_b = -ln e_b / sqrt(pi^2 + ln^2 e_b) (seed paper §3, after Guo et al. 2017).

    e_b is the ratio of the relative velocities of two bonded spheres at two
    consecutive equilibrium passages, 0 < e_b <= 1 (e_b = 0.9 -> beta_b = 3.35e-2).
    """
    vals = _concrete(e_b)
    if vals is not None and not np.all((vals > 0.0) & (vals <= 1.0)):
        raise ValueError(f"e_b must lie in (0, 1], got {e_b!r}")
    return damping_ratio_from_restitution(e_b)


def bond_restitution_from_damping(beta_b):
    """Inverse of :func:`bond_damping_from_restitution`: e_b = exp(-pi beta_b / sqrt(1 - beta_b^2)).

    Valid for an underdamped bond, 0 <= beta_b < 1.
    """
    vals = _concrete(beta_b)
    if vals is not None and not np.all((vals >= 0.0) & (vals < 1.0)):
        raise ValueError(f"beta_b must lie in [0, 1) for an oscillating bond, got {beta_b!r}")
    return restitution_from_damping_ratio(beta_b)


# --------------------------------------------------------------------------- geometry
# Inside the kernels a bond quantity is a flat array over all bonds [F (n-1)], and a
# vector is a tuple of three such arrays (fibrejax.dem.vectors): every operation is then
# one vectorised loop over the bonds.
def _bond_pairs(c):
    """A per-sphere component [F, n] -> (first sphere, second sphere) of every bond, flat."""
    return c[:, :-1].reshape(-1), c[:, 1:].reshape(-1)


def _unit(a):
    """a / |a| of a bond vector (never zero): one division per bond, not three, written
    as sqrt(s) / s, which XLA leaves as it is (1 / sqrt(s) becomes rsqrt, 2.2x slower on a
    CPU: 4.8 against 2.4 ns per float64)."""
    s = vec.dot(a, a)
    return vec.scale(jnp.sqrt(s) / s, a)


def bond_axes(x, v, dt):
    """Bond vectors and unit axes at t_n, t_{n-1/2} and t_{n-1}.

    d_n = x_j - x_i at the given positions; with half-step velocities,
    d_{n-1} = d_n - dt (v_j - v_i) and d_{n-1/2} = d_n - dt (v_j - v_i) / 2.
    ``x``, ``v``: per-sphere components, tuples of [F, n] arrays. Returns (d_n, d_half,
    n_new, n_half, n_old), component tuples over the bonds [F (n-1)] (m, -).
    """
    d, dv = [], []
    for xc, vc in zip(x, v):
        (xi, xj), (vi, vj) = _bond_pairs(xc), _bond_pairs(vc)
        d.append(xj - xi)
        dv.append(vj - vi)
    # the per-sphere arrays are read here only (each read of a slice of the [F, n]
    # components costs index arithmetic per element)
    d, dv = vec.materialize((tuple(d), tuple(dv)))
    d_half = vec.sub(d, vec.scale(0.5 * dt, dv))
    d_old = vec.sub(d, vec.scale(dt, dv))
    return d, d_half, _unit(d), _unit(d_half), _unit(d_old)


def bond_relative_motion(v, w, d_half, n_half):
    """Relative velocity at the bond mid-point and relative spin, split along the axis.

    v_rel = (v_j + w_j x (x_c - x_j)) - (v_i + w_i x (x_c - x_i)),
    x_c - x_i = d/2, x_c - x_j = -d/2, so
    v_rel = (v_j - v_i) - ((w_i + w_j)/2) x d, evaluated on the half-step bond
    vector d_half; w_rel = w_j - w_i. Normal parts are along n_half, the rest is
    shear (v_t) or bending (w_t). Velocities in m/s, spins in rad/s; ``v``, ``w``
    per-sphere components [F, n], ``d_half``, ``n_half`` per bond.

    Returns (v_n, v_t, w_n, w_t, spin) with v_n, w_n, spin scalars and v_t, w_t
    vectors (component tuples) over the bonds; spin = ((w_i + w_j)/2) . n_half is the
    pair's mean spin about the axis.
    """
    vp = [_bond_pairs(c) for c in v]
    wp = [_bond_pairs(c) for c in w]
    dv, w_mean, w_rel = vec.materialize((tuple(vj - vi for vi, vj in vp),
                                          tuple(0.5 * (wj + wi) for wi, wj in wp),
                                          tuple(wj - wi for wi, wj in wp)))
    v_rel = vec.sub(dv, vec.cross(w_mean, d_half))
    v_n = vec.dot(v_rel, n_half)
    w_n = vec.dot(w_rel, n_half)
    v_t = vec.sub(v_rel, vec.scale(v_n, n_half))
    w_t = vec.sub(w_rel, vec.scale(w_n, n_half))
    return v_n, v_t, w_n, w_t, vec.dot(w_mean, n_half)


def bond_frame_turn(n_from, n_to, cos_twist, sin_twist):
    """The rotation carrying vectors from the bond frame of axis n_from to that of n_to.

    The minimal rotation R taking the unit axis ``n_from`` onto ``n_to`` (about
    u = n_from x n_to, c = n_from . n_to: R = I + [u]x + [u]x^2 / (1 + c)), then a turn
    about ``n_to`` by the angle whose cosine and sine are given. Returns its pieces
    (u, c, 1 / (1 + c), cos, sin, n_to), computed once for every vector it carries
    (:func:`carry_to_bond_frame`).
    """
    c = vec.dot(n_from, n_to)
    u, c, inv_1pc = vec.materialize((vec.cross(n_from, n_to), c, 1.0 / (1.0 + c)))
    return u, c, inv_1pc, cos_twist, sin_twist, n_to


def twist_turns(twist):
    """(cos, sin) of the angle ``twist`` and of half of it, from one sine and one cosine:
    with s, c those of twist/2, cos(twist) = 1 - 2 s^2 and sin(twist) = 2 s c (exact
    identities; the double-angle forms keep the accuracy of s and c, also near 0)."""
    s, c = vec.materialize((jnp.sin(0.5 * twist), jnp.cos(0.5 * twist)))
    return (1.0 - 2.0 * s * s, 2.0 * s * c), (c, s)


def carry_to_bond_frame(v, turn):
    """Carry a vector perpendicular to the old axis into the current bond frame.

    ``turn`` from :func:`bond_frame_turn`: the minimal rotation removes the vector's
    component along the new axis while keeping its magnitude, then the twist about
    the new axis (Rodrigues). Any component along the new axis left by rounding is
    removed. Without this carry a rigidly rotating fibre would build up spurious loads.
    """
    u, c, inv_1pc, cs, sn, n_to = turn
    v = vec.add(vec.add(vec.scale(c, v), vec.cross(u, v)), vec.scale(vec.dot(u, v) * inv_1pc, u))
    v = vec.sub(v, vec.scale(vec.dot(v, n_to), n_to))
    return vec.add(vec.scale(cs, v), vec.scale(sn, vec.cross(n_to, v)))


# --------------------------------------------------------------------------- loads
def update_bond_loads(bonds: BondState, params, kin, axes, dt) -> BondState:
    """Add one step's elastic increments to the stored bond loads (eqs 2.1-2.4).

    dF_n = K_n v_n dt,  dF_t = K_t v_t dt,  dM_n = K_tor w_n dt,  dM_t = K_ben w_t dt.

    The stored shear force and bending moment are first carried from the bond
    frame of t_{n-1} into that of t_n (:func:`carry_to_bond_frame`, mean spin
    times dt about the axis); the increments, measured on the half-step frame,
    are carried by half a step the same way.

    Args:
      bonds: the stored loads over the bonds, flat, vectors as component tuples.
      kin: (v_n, v_t, w_n, w_t, spin) from :func:`bond_relative_motion`.
      axes: (n_new, n_half, n_old) unit axes from :func:`bond_axes`.
    """
    v_n, v_t, w_n, w_t, spin = kin
    n_new, n_half, n_old = axes
    k_n, k_t, k_tor, k_ben = bond_stiffness(params)
    whole_twist, half_twist = twist_turns(spin * dt)
    whole = bond_frame_turn(n_old, n_new, *whole_twist)
    half = bond_frame_turn(n_half, n_new, *half_twist)
    f_t = vec.add(carry_to_bond_frame(bonds.f_t, whole),
                  carry_to_bond_frame(vec.scale(k_t * dt, v_t), half))
    m_t = vec.add(carry_to_bond_frame(bonds.m_t, whole),
                  carry_to_bond_frame(vec.scale(k_ben * dt, w_t), half))
    return BondState(f_n=bonds.f_n + k_n * dt * v_n, f_t=f_t,
                     m_n=bonds.m_n + k_tor * dt * w_n, m_t=m_t)


def bond_damping_loads(params, kin, n_half, n_new):
    """Bond damping loads on sphere i (eqs 2.9-2.12), vectors over the bonds.

    F_dn = c_n v_n n,  F_dt = c_t v_t,  M_d = c_tor w_n n_h + c_ben w_t on sphere i,
    i.e. minus the paper's expressions for sphere j (the damping opposes the rate of
    deformation of j relative to i). Rates from :func:`bond_relative_motion`
    (measured on the half-step axis n_h); the normal force acts along the current
    axis n between the centres, so it exerts no net moment, and F_dt acts at the
    bond mid-point. Returns (F_dn, F_dt, M_d) in N, N, N m.
    """
    v_n, v_t, w_n, w_t, _ = kin
    c_n, c_t, c_tor, c_ben = bond_damping_coefficients(params)
    m_d = vec.add(vec.scale(c_tor * w_n, n_half), vec.scale(c_ben, w_t))
    return vec.scale(c_n * v_n, n_new), vec.scale(c_t, v_t), m_d


def _on_spheres(load_i, load_j, shape):
    """Per-bond loads [F (n-1)] on spheres [F, n]: load_i on element k, load_j on k + 1."""
    a, b = load_i.reshape(shape), load_j.reshape(shape)
    return jnp.pad(a, ((0, 0), (0, 1))) + jnp.pad(b, ((0, 0), (1, 0)))


def bond_forces(x, v, w, bonds: BondState, params, dt):
    """Bond forces and moments on every sphere, elastic plus damping (eqs 2.1-2.4, 2.9-2.12).

    Args:
      x: positions at t_n, [F, n, 3] (m), each fibre unwrapped (contiguous).
      v, w: half-step velocities v_{n-1/2} (m/s), w_{n-1/2} (rad/s), [F, n, 3].
      bonds: stored loads at t_{n-1}, i.e. for the positions x - v dt.
      params: :class:`fibrejax.dem.params.DEMParams` (E_b, zeta, beta_b, radius, rho used).
      dt: time step (s); v dt is the displacement increment of the last step.

    Returns:
      (force [F, n, 3] (N), torque [F, n, 3] (N m), new_bonds at t_n).
      On sphere i of bond k: F = f_n n + f_t + F_d and
      M = m_n n + m_t + M_d + (d/2) x (f_t + F_dt); on sphere j: -F and
      -(m_n n + m_t + M_d) + (d/2) x (f_t + F_dt) (the shear force acts at x_c).
    """
    x = jnp.asarray(x)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"x must have shape [F, n, 3], got {x.shape}")
    for name, a in (("v", v), ("w", w)):
        if jnp.shape(a) != x.shape:
            raise ValueError(f"{name} must have the shape of x {x.shape}, got {jnp.shape(a)}")
    nf, n, _ = x.shape
    if bonds.f_n.shape != (nf, n - 1) or bonds.f_t.shape != (nf, n - 1, 3):
        raise ValueError(f"bonds must have leading shape [F, n-1] = {(nf, n - 1)}, "
                         f"got f_n {bonds.f_n.shape}, f_t {bonds.f_t.shape}")
    rows, new = bond_force_rows(x, jnp.asarray(v), jnp.asarray(w), bonds, params, dt)
    rows = rows.reshape(nf, n, 6)
    return rows[..., :3], rows[..., 3:], new


def bond_force_rows(x, v, w, bonds: BondState, params, dt):
    """:func:`bond_forces` as rows [F n, 6] of the force (columns 0-2, N) and torque (3-5,
    N m) on every sphere (spheres flat, fibre-major): the layout of the step's force
    accumulator. ``x``, ``v``, ``w`` [F, n, 3]; ``bonds`` and the new BondState as stored
    ([F, n-1, ...]). Returns (rows, new BondState)."""
    nf, n, _ = x.shape
    shape = (nf, n - 1)
    x, v, w = (vec.split(a) for a in (x, v, w))
    flat = lambda a: a.reshape(-1)
    old = BondState(f_n=flat(bonds.f_n), f_t=tuple(map(flat, vec.split(bonds.f_t))),
                    m_n=flat(bonds.m_n), m_t=tuple(map(flat, vec.split(bonds.m_t))))

    d, d_half, n_new, n_half, n_old = vec.materialize(bond_axes(x, v, dt))
    kin = vec.materialize(bond_relative_motion(v, w, d_half, n_half))
    new = vec.materialize(update_bond_loads(old, params, kin, (n_new, n_half, n_old), dt))
    f_dn, f_dt, m_d = bond_damping_loads(params, kin, n_half, n_new)
    shear = vec.add(new.f_t, f_dt)              # acts at the bond mid-point x_c
    force_i = vec.add(vec.add(vec.scale(new.f_n, n_new), shear), f_dn)
    moment_i = vec.add(vec.add(vec.scale(new.m_n, n_new), new.m_t), m_d)
    couple = vec.cross(vec.scale(0.5, d), shear)
    force_i, moment_i, couple = vec.materialize((force_i, moment_i, couple))
    force = tuple(_on_spheres(f, -f, shape) for f in force_i)
    torque = tuple(_on_spheres(m + c, c - m, shape) for m, c in zip(moment_i, couple))
    # one loop writes the rows, padding as it goes (no per-component arrays stored first)
    rows = jnp.stack([c.reshape(-1) for c in force + torque], axis=1)
    unflat = lambda c: c.reshape(shape)
    new_bonds = BondState(f_n=unflat(new.f_n), f_t=vec.join(tuple(map(unflat, new.f_t))),
                          m_n=unflat(new.m_n), m_t=vec.join(tuple(map(unflat, new.m_t))))
    return rows, new_bonds


def bond_elastic_energy(bonds: BondState, params):
    """Elastic energy stored in all bonds (J).

    U = sum F_n^2/(2 K_n) + |F_t|^2/(2 K_t) + M_n^2/(2 K_tor) + |M_t|^2/(2 K_ben)
    (linear springs of eqs 2.1-2.4).
    """
    k_n, k_t, k_tor, k_ben = bond_stiffness(params)
    return (jnp.sum(bonds.f_n ** 2) / (2.0 * k_n) + jnp.sum(bonds.f_t ** 2) / (2.0 * k_t)
            + jnp.sum(bonds.m_n ** 2) / (2.0 * k_tor) + jnp.sum(bonds.m_t ** 2) / (2.0 * k_ben))
