"""Sphere <-> gas-grid mapping: porosity, interpolation, spreading (eqs 2.13-2.16).

Grid layout (docs/gas.md): ``grid.shape = (nx, ny, nz)``, ``grid.lengths =
(Lx, Ly, Lz)``; periodic in x and z, bounded in y (inlet y = 0, outlet y = Ly).
Cell (i, j, k) has centre ((i+1/2)dx, (j+1/2)dy, (k+1/2)dz). MAC faces: u[i] at
x = i dx (shape (nx, ny, nz)), v[:, j] at y = j dy (shape (nx, ny+1, nz)), w[..., k]
at z = k dz (shape (nx, ny, nz)). Only ``.shape`` and ``.lengths`` of the grid
are read, so ``fibrejax.cfd.grid.Grid`` or any object with those two attributes
works.

Kernel (static option ``kernel``, a name registered in
:data:`fibrejax.coupling.kernels.KERNELS`): ``"cic"`` (default, trilinear
cloud-in-cell, 8 nodes per sphere; continuous in the sphere position and as
local as the paper's cell averaging, whose cells are slightly larger than a
sphere) or ``"tsc"`` (quadratic B-spline, 27 nodes; smoother, for cells close
to the sphere diameter where the CIC porosity is too noisy).

Boundaries: x and z wrap periodically. In y, positions are clipped into
[0, Ly], and a stencil node that falls outside the lattice is mirrored about
the wall onto the node it reflects to (for cell centres that is the boundary
cell itself; for y-faces the ghost below face 0 reflects onto face 1). Mirroring
keeps sum_f W_sf = 1 (every sphere's volume and force is conserved) and makes
the deposit of a uniform sphere density uniform up to the wall.

Control volumes: every cell and every x- and z-face owns V_cell = dx dy dz. The
boundary y-faces j = 0 (inlet) and j = ny (outlet) sit on the wall, so their
control volume is only the half cell inside the domain, V_cell / 2; the face
volumes tile the domain exactly like the cells. Deposits on faces are divided
by these volumes (:func:`face_control_volumes`): a uniform bed then has the same
porosity on every face, boundary faces included. (Interior faces, where the gas
momentum equation is solved, use V_cell exactly as the gas solver does.)

The same weights W_sf serve interpolation (faces -> spheres) and spreading
(spheres -> faces, divided by the control volume): the two are transposes, so
momentum leaves the spheres and reaches the gas to round-off.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import defaults
from .._pytree import pytree_dataclass, static
from .drag import DRAG_LAWS
from .kernels import KERNELS

EPS_MIN = 0.2
"""Default porosity floor. Below every physical packing of spheres (FCC/HCP 0.26,
random close packing 0.36; fibre beds are looser): it only acts where the kernel
or overlapping spheres give unphysically low values, and keeps eps^-(chi+1) of
eq 2.17 finite (0.2^-3.7 ~ 390)."""


# ---------------------------------------------------------------------------
# weights
# ---------------------------------------------------------------------------
@pytree_dataclass
class NodeWeights:
    """Stencil of every sphere on one lattice (cell centres or one face family).

    Attributes:
      index: flat indices into the lattice array (C order of ``shape``), [N, K] int32.
      weight: weights W >= 0, [N, K]; each row sums to 1.
      shape: the lattice array shape (static).
    """

    index: jnp.ndarray
    weight: jnp.ndarray
    shape: tuple = static()


@pytree_dataclass
class CouplingWeights:
    """Weights of all spheres to the cell centres and the three face families."""

    cells: NodeWeights
    faces: tuple  # (NodeWeights for u/x-faces, v/y-faces, w/z-faces)
    kernel: str = static(default=defaults.MAPPING_KERNEL)


def grid_spacing(grid):
    """(dx, dy, dz) = (Lx/nx, Ly/ny, Lz/nz) (m), from ``grid.shape`` and ``grid.lengths``."""
    return tuple(float(l) / int(n) for l, n in zip(grid.lengths, grid.shape))


def cell_volume(grid):
    """V_cell = dx dy dz (m^3)."""
    dx, dy, dz = grid_spacing(grid)
    return dx * dy * dz


def face_control_volumes(grid):
    """Control volumes of the three face families (m^3), broadcastable to their shapes.

    x- and z-faces: V_cell. y-faces: V_cell, except the boundary faces j = 0 and
    j = ny, which own V_cell / 2 (half of their cell lies outside the domain).
    """
    nx, ny, nz = grid.shape
    vc = cell_volume(grid)
    vy = jnp.full((1, ny + 1, 1), vc).at[:, 0].set(0.5 * vc).at[:, ny].set(0.5 * vc)
    return (jnp.asarray(vc), vy, jnp.asarray(vc))


def _axis_stencil(s, n_nodes, kernel, periodic, wall_at_node):
    """1-D stencil: node indices and weights of positions s (in node units).

    s: position divided by the spacing minus the lattice offset (node j at s = j).
    n_nodes: nodes on this axis. periodic: wrap indices mod n_nodes.
    wall_at_node: for bounded axes, True when the walls coincide with nodes 0 and
      n_nodes-1 (y-faces), False when they are half a spacing outside them
      (cell centres); ghosts are mirrored accordingly.
    Returns (index [N, k] int32, weight [N, k]).
    """
    first, w = KERNELS.get(kernel).stencil(s)
    nodes = first[:, None] + jnp.arange(w.shape[-1], dtype=jnp.int32)
    if periodic:
        nodes = jnp.mod(nodes, n_nodes)
    else:
        last = n_nodes - 1
        if wall_at_node:   # walls at nodes 0 and last: ghost -m -> m, last+m -> last-m
            nodes = jnp.where(nodes < 0, -nodes, nodes)
            nodes = jnp.where(nodes > last, 2 * last - nodes, nodes)
        else:              # walls half a spacing outside: ghost -1-m -> m
            nodes = jnp.where(nodes < 0, -1 - nodes, nodes)
            nodes = jnp.where(nodes > last, 2 * last + 1 - nodes, nodes)
        nodes = jnp.clip(nodes, 0, last)
    return nodes, w


def _lattice_weights(x, grid, offsets, y_faces, kernel):
    """Tensor-product stencil of positions x [N, 3] on one lattice."""
    nx, ny, nz = grid.shape
    h = grid_spacing(grid)
    counts = (nx, ny + 1 if y_faces else ny, nz)
    idx, wts = [], []
    for a in range(3):
        s = x[:, a] / h[a] - offsets[a]
        i, w = _axis_stencil(s, counts[a], kernel, periodic=(a != 1), wall_at_node=y_faces)
        idx.append(i)
        wts.append(w)
    k = idx[0].shape[1]
    flat = ((idx[0][:, :, None, None] * counts[1] + idx[1][:, None, :, None]) * counts[2]
            + idx[2][:, None, None, :])
    weight = wts[0][:, :, None, None] * wts[1][:, None, :, None] * wts[2][:, None, None, :]
    n = x.shape[0]
    return NodeWeights(index=flat.reshape(n, k ** 3), weight=weight.reshape(n, k ** 3),
                       shape=counts)


def wrap_positions(x_flat, grid):
    """Sphere centres [N, 3] mapped into the domain: x, z modulo the period, y clipped to [0, Ly]."""
    lx, ly, lz = (float(l) for l in grid.lengths)
    return jnp.stack([jnp.mod(x_flat[:, 0], lx), jnp.clip(x_flat[:, 1], 0.0, ly),
                      jnp.mod(x_flat[:, 2], lz)], axis=-1)


def coupling_weights(x_flat, grid, kernel: str = defaults.MAPPING_KERNEL) -> CouplingWeights:
    """Weights W of every sphere to cell centres and to the u, v, w faces.

    Args:
      x_flat: sphere centres (m), [N, 3] (e.g. ``spheres.x.reshape(-1, 3)``).
      grid: object with ``.shape`` (nx, ny, nz) and ``.lengths`` (Lx, Ly, Lz).
      kernel: a registered kernel name (static), "cic" (8 nodes) or "tsc" (27 nodes).
    Lattice offsets (in spacings): centres (1/2, 1/2, 1/2), u (0, 1/2, 1/2),
    v (1/2, 0, 1/2), w (1/2, 1/2, 0).
    """
    KERNELS.get(kernel)  # an unknown name raises UnknownName listing the registered ones
    x = wrap_positions(jnp.asarray(x_flat), grid)
    cells = _lattice_weights(x, grid, (0.5, 0.5, 0.5), False, kernel)
    fu = _lattice_weights(x, grid, (0.0, 0.5, 0.5), False, kernel)
    fv = _lattice_weights(x, grid, (0.5, 0.0, 0.5), True, kernel)
    fw = _lattice_weights(x, grid, (0.5, 0.5, 0.0), False, kernel)
    return CouplingWeights(cells=cells, faces=(fu, fv, fw), kernel=kernel)


# ---------------------------------------------------------------------------
# elementary transfer operators (transposes of each other)
# ---------------------------------------------------------------------------
def interpolate(field, w: NodeWeights):
    """Value at every sphere: q_s = sum_f W_sf field_f; field has shape ``w.shape``.

    The field is computed once, on the lattice, before it is read at the spheres (an
    optimization barrier): XLA would otherwise fuse the field's own expression (a
    gradient, a viscous stress divergence) into the gather and evaluate it again for each
    of a sphere's stencil nodes, 8-27 times per sphere instead of once per node.
    """
    field = jax.lax.optimization_barrier(field)
    return jnp.sum(field.reshape(-1)[w.index] * w.weight, axis=-1)


def deposit(q, w: NodeWeights):
    """Sum of sphere quantities on the lattice, D_f = sum_s W_sf q_s (NOT divided by volume)."""
    n = w.shape[0] * w.shape[1] * w.shape[2]
    out = jnp.zeros(n, dtype=jnp.result_type(q, w.weight)).at[w.index.reshape(-1)].add(
        (w.weight * q[:, None]).reshape(-1))
    return out.reshape(w.shape)


def interpolate_faces_to_spheres(face_tuple, weights: CouplingWeights):
    """Face tuple (fx, fy, fz) -> vectors at the spheres [N, 3], component a from family a.

    q_s,a = sum_f W^a_sf f^a_f (e.g. the interstitial gas velocity u_g at a sphere, or
    grad p / div tau for eq 2.13).
    """
    return jnp.stack([interpolate(f, w) for f, w in zip(face_tuple, weights.faces)], axis=-1)


def interpolate_cells_to_spheres(cell_field, weights: CouplingWeights):
    """Cell-centred scalar -> value at every sphere [N] (e.g. the local porosity eps_s)."""
    return interpolate(cell_field, weights.cells)


def spread_spheres_to_faces(vec, weights: CouplingWeights, grid):
    """Sphere vectors [N, 3] -> face tuple of densities: (sum_s W^a_sf vec_s,a) / V_f.

    The transpose of :func:`interpolate_faces_to_spheres` up to the control volume:
    sum_f V_f spread(a)_f . f_f = sum_s a_s . interp(f)_s (exact momentum exchange).
    """
    vols = face_control_volumes(grid)
    return tuple(deposit(vec[:, a], w) / vols[a] for a, w in enumerate(weights.faces))


def spread_scalar_to_faces(q, weights: CouplingWeights, grid):
    """Sphere scalars [N] -> face tuple of densities (sum_s W^a_sf q_s) / V_f, one per family."""
    vols = face_control_volumes(grid)
    return tuple(deposit(q, w) / vols[a] for a, w in enumerate(weights.faces))


def spread_spheres_to_cells(q, weights: CouplingWeights, grid):
    """Sphere scalars [N] -> cell densities (sum_s W_sc q_s) / V_cell."""
    return deposit(q, weights.cells) / cell_volume(grid)


# ---------------------------------------------------------------------------
# porosity
# ---------------------------------------------------------------------------
def check_cell_size(grid, radius):
    """Refuse cells smaller than a sphere diameter (ValueError with the numbers).

    The local-average drag of eqs 2.13-2.20 needs cells at least as large as a
    sphere (paper section 2.3). Skipped when ``radius`` is a tracer (checked on
    the host before tracing).
    """
    try:
        d = 2.0 * float(radius)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return
    for name, h in zip(("dx", "dy", "dz"), grid_spacing(grid)):
        if h < d:
            raise ValueError(f"cell size {name}={h:.6g} m must be >= sphere diameter d={d:.6g} m")


def _check_eps_min(eps_min):
    try:
        e = float(eps_min)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return
    if not 0.0 < e < 1.0:
        raise ValueError(f"eps_min must be in (0, 1), got {e}")


def sphere_volume(radius):
    """V_s = 4/3 pi r_s^3 (m^3)."""
    return 4.0 / 3.0 * jnp.pi * radius ** 3


def solid_fraction_cells(x_flat, radius, grid, kernel=defaults.MAPPING_KERNEL, weights=None):
    """Unclipped solid fraction at cell centres, phi_c = sum_s W_sc V_s / V_cell."""
    check_cell_size(grid, radius)
    w = coupling_weights(x_flat, grid, kernel) if weights is None else weights
    vs = jnp.broadcast_to(sphere_volume(radius), (w.cells.index.shape[0],))
    return spread_spheres_to_cells(vs, w, grid)


def solid_fraction_faces(x_flat, radius, grid, kernel=defaults.MAPPING_KERNEL, weights=None):
    """Unclipped solid fraction on the face families, phi_f = sum_s W_sf V_s / V_f."""
    check_cell_size(grid, radius)
    w = coupling_weights(x_flat, grid, kernel) if weights is None else weights
    vs = jnp.broadcast_to(sphere_volume(radius), (w.cells.index.shape[0],))
    return spread_scalar_to_faces(vs, w, grid)


@pytree_dataclass
class PorosityKnobs:
    """Adjustments of the porosity model, traced (a calibration fits them; docs/calibration.md).

    - ``volume_scale`` k_V acts on the mapping: each sphere deposits k_V V_s of solid, so
      eps = max(1 - k_V phi, eps_min) on every cell and face (phi the unclipped solid
      fraction of :func:`solid_fraction_cells`); empty cells keep eps = 1.
    - ``scale`` s and ``offset`` delta act on the porosity the drag sees at each sphere
      (eqs 2.13 and 2.17-2.20): eps_s = min(max(s eps_s + delta, eps_min), 1), eps_s
      interpolated from the cells as before (:func:`sphere_gas_forces`). The gas's own
      volume fraction (continuity, the model-A split) is not changed by them, so they have
      no effect where there are no spheres, and the drag is still exchanged exactly.

    At (1, 1, 0) both formulas give the unadjusted values (1 x = x, x + 0 = x) up to the
    cap at 1, which a sphere's eps_s can exceed only by round-off; the coupled model
    passes no knobs at all then (:attr:`fibrejax.coupling.system.CoupledSystem.porosity_knobs`),
    so the default path is bit for bit the unadjusted one.

    Attributes:
      volume_scale: k_V > 0 (dimensionless); scale: s > 0; offset: delta.
    """

    volume_scale: jnp.ndarray
    scale: jnp.ndarray
    offset: jnp.ndarray

    @staticmethod
    def create(volume_scale=1.0, scale=1.0, offset=0.0) -> "PorosityKnobs":
        f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))
        return PorosityKnobs(volume_scale=f(volume_scale), scale=f(scale), offset=f(offset))

    def porosity(self, phi, eps_min):
        """Mapped porosity max(1 - k_V phi, eps_min) from the unclipped solid fraction phi."""
        return jnp.maximum(1.0 - self.volume_scale * phi, eps_min)

    def drag_porosity(self, eps_s, eps_min=EPS_MIN):
        """The porosity the drag law sees at the spheres, min(max(s eps_s + delta, eps_min), 1)."""
        return jnp.minimum(jnp.maximum(self.scale * eps_s + self.offset, eps_min), 1.0)


def _porosity(phi, eps_min, knobs: PorosityKnobs | None):
    if knobs is None:
        return jnp.maximum(1.0 - phi, eps_min)
    return knobs.porosity(phi, eps_min)


def porosity_cells(x_flat, radius, grid, kernel=defaults.MAPPING_KERNEL, eps_min=EPS_MIN,
                   weights=None, knobs: PorosityKnobs | None = None):
    """Cell porosity eps_c = max(1 - sum_s W_sc V_s / V_cell, eps_min), shape (nx, ny, nz).

    Args:
      x_flat: sphere centres [N, 3] (m); radius: sphere radius r_s (m).
      grid: ``.shape``/``.lengths`` grid; kernel: "cic"/"tsc"; eps_min: floor (see EPS_MIN).
      weights: precomputed :func:`coupling_weights` (else computed from x_flat).
      knobs: :class:`PorosityKnobs` applied to the porosity (None: none).
    Raises ValueError for cells smaller than a sphere diameter.
    """
    _check_eps_min(eps_min)
    return _porosity(solid_fraction_cells(x_flat, radius, grid, kernel, weights), eps_min, knobs)


def porosity_faces(x_flat, radius, grid, kernel=defaults.MAPPING_KERNEL, eps_min=EPS_MIN,
                   weights=None, knobs: PorosityKnobs | None = None):
    """Face porosity tuple eps_f = max(1 - sum_s W_sf V_s / V_f, eps_min), MAC face shapes.

    Same kernel as the spreading of forces, which makes the model-A split of the
    pressure and viscous terms conserve momentum (see docs/coupling.md). ``knobs`` as in
    :func:`porosity_cells`.
    """
    _check_eps_min(eps_min)
    return tuple(_porosity(phi, eps_min, knobs)
                 for phi in solid_fraction_faces(x_flat, radius, grid, kernel, weights))


# ---------------------------------------------------------------------------
# gas force on every sphere (eq 2.13) and its implicit reaction on the gas
# ---------------------------------------------------------------------------
@pytree_dataclass
class SphereGasCoupling:
    """Result of :func:`sphere_gas_forces`.

    Attributes:
      force: F_gs per sphere (N), [N, 3] (eq 2.13).
      drag: the drag part eps_s C_s (u_s - v_s) (N), [N, 3].
      eps: porosity at the spheres [N]; coefficient: C_s (N s/m) [N];
      gas_velocity: interstitial gas velocity at the spheres u_s (m/s) [N, 3].
      beta_face: face tuple of beta_f = sum_s W_sf eps_s C_s / V_f (kg m^-3 s^-1).
      vs_face: face tuple of vs_f = sum_s W_sf eps_s C_s v_s / (beta_f V_f) (m/s), 0 where beta_f = 0.
    """

    force: jnp.ndarray
    drag: jnp.ndarray
    eps: jnp.ndarray
    coefficient: jnp.ndarray
    gas_velocity: jnp.ndarray
    beta_face: tuple
    vs_face: tuple


def implicit_drag_fields(eps_c_s, sphere_velocity, weights: CouplingWeights, grid):
    """beta_f and vs_f for the gas solver's implicit drag from per-sphere eps_s C_s.

    beta_f = sum_s W_sf eps_s C_s / V_f,  vs_f = sum_s W_sf eps_s C_s v_s,a / (beta_f V_f)
    (0 where beta_f = 0), so that sum_f V_f beta_f (u_f - vs_f) = sum_s eps_s C_s (u_s - v_s)
    exactly when u_s is interpolated from the same u_f.
    """
    vols = face_control_volumes(grid)
    beta, vsf = [], []
    for a, w in enumerate(weights.faces):
        b_dep = deposit(eps_c_s, w)
        m_dep = deposit(eps_c_s * sphere_velocity[:, a], w)
        pos = b_dep > 0
        beta.append(b_dep / vols[a])
        vsf.append(jnp.where(pos, m_dep / jnp.where(pos, b_dep, 1.0), 0.0))
    return tuple(beta), tuple(vsf)


def pressure_viscous_force(grad_p_faces, div_tau_faces, radius, weights: CouplingWeights):
    """The pressure and viscous parts of eq 2.13 on every sphere, [N, 3] (N):

        F_s = V_s (div tau - grad p)_s

    with (div tau - grad p) formed on the faces and interpolated once (the
    interpolation is linear: the same as interpolating each and subtracting, in one
    gather instead of two).
    """
    net = tuple(t - g for t, g in zip(div_tau_faces, grad_p_faces))
    return sphere_volume(radius) * interpolate_faces_to_spheres(net, weights)


def sphere_gas_forces(gas_velocity_faces, grad_p_faces, div_tau_faces, eps_cells,
                      sphere_velocity, radius, rho_g, mu_g, weights: CouplingWeights, grid,
                      law: str = defaults.DRAG_LAW, law_params=None,
                      knobs: PorosityKnobs | None = None) -> SphereGasCoupling:
    """Gas force on every sphere, eq 2.13, and the implicit drag fields for the gas.

        F_gs = -V_s grad p + V_s div tau + eps_s C_s (u_s - v_s)            (eq 2.13)

    with u_s, grad p and div tau interpolated from faces (MAC face tuples: the gas
    state's u, v, w and cfd.projection's pressure_gradient / viscous_term), eps_s
    interpolated from the cell porosity, and C_s the drag coefficient of ``law``
    (F_drag = C_s (u - v), eq 2.17 for Di Felice).

    Args:
      gas_velocity_faces: interstitial gas velocity face tuple (m/s).
      grad_p_faces: grad p face tuple (Pa/m). div_tau_faces: div tau face tuple (N/m^3).
        None for both: no pressure or viscous part (the drag alone, as the implicit drag
        fields need it), and nothing of them is interpolated.
      eps_cells: cell porosity (nx, ny, nz), e.g. :func:`porosity_cells`.
      sphere_velocity: v_s [N, 3] (m/s). radius: r_s (m). rho_g, mu_g: gas density, viscosity.
      weights: :func:`coupling_weights` of the current positions.
      law: drag-law name (static), registered in :data:`fibrejax.coupling.drag.DRAG_LAWS`.
      law_params: that law's traced parameter pytree (default constants if None).
      knobs: :class:`PorosityKnobs` whose scale and offset adjust eps_s (None: none).
    """
    drag_law = DRAG_LAWS.get(law)
    params = drag_law.default_params() if law_params is None else law_params
    if (grad_p_faces is None) != (div_tau_faces is None):
        raise ValueError("grad_p_faces and div_tau_faces are both face tuples or both None")
    u_s = interpolate_faces_to_spheres(gas_velocity_faces, weights)
    eps_s = interpolate_cells_to_spheres(eps_cells, weights)
    if knobs is not None:
        eps_s = knobs.drag_porosity(eps_s)
    slip = u_s - sphere_velocity
    c = drag_law.coefficient(params, slip, eps_s, 2.0 * radius, rho_g, mu_g)
    ec = eps_s * c
    drag = ec[:, None] * slip
    force = drag
    if grad_p_faces is not None:
        force = force + pressure_viscous_force(grad_p_faces, div_tau_faces, radius, weights)
    beta, vsf = implicit_drag_fields(ec, sphere_velocity, weights, grid)
    return SphereGasCoupling(force=force, drag=drag, eps=eps_s, coefficient=c,
                             gas_velocity=u_s, beta_face=beta, vs_face=vsf)


__all__ = [
    "EPS_MIN", "NodeWeights", "CouplingWeights", "SphereGasCoupling", "PorosityKnobs",
    "grid_spacing", "cell_volume", "face_control_volumes", "wrap_positions",
    "coupling_weights", "interpolate", "deposit", "interpolate_faces_to_spheres",
    "interpolate_cells_to_spheres", "spread_spheres_to_faces", "spread_scalar_to_faces",
    "spread_spheres_to_cells", "check_cell_size", "sphere_volume", "solid_fraction_cells",
    "solid_fraction_faces", "porosity_cells", "porosity_faces", "implicit_drag_fields",
    "pressure_viscous_force", "sphere_gas_forces",
]
