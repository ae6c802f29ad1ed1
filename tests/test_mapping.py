"""Sphere <-> grid mapping: conservation, exactness, transposition, porosity noise.

Independent references: conservation laws (volume, momentum), exact reproduction
of linear fields, a hand-computed periodic stencil, Poisson statistics of random
sphere centres, Ergun's equation through the full eq 2.13 path.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.coupling.drag import DRAG_LAWS
from fibrejax.cfd.grid import Grid
from fibrejax.coupling.kernels import KERNELS
from fibrejax.registry import UnknownName
from fibrejax.coupling.mapping import (
    cell_volume, coupling_weights, face_control_volumes, interpolate_cells_to_spheres,
    PorosityKnobs, interpolate_faces_to_spheres, porosity_cells, porosity_faces,
    solid_fraction_cells, solid_fraction_faces, sphere_gas_forces, sphere_volume,
    spread_spheres_to_faces,
)


def make_grid(shape, lengths):
    """The gas solver's Grid (a broken import or constructor fails the tests, never hides)."""
    return Grid(shape=tuple(shape), lengths=tuple(lengths))


GRID = make_grid((6, 5, 4), (0.024, 0.020, 0.016))   # 4 mm cells
R = 0.9e-3                                           # d = 1.8 mm < 4 mm


def _scattered_spheres(n=120, seed=0):
    """Random spheres plus spheres on the walls, near the walls and across periodic seams."""
    rng = np.random.default_rng(seed)
    L = np.array(GRID.lengths)
    x = rng.uniform(size=(n, 3)) * L
    special = np.array([
        [0.001, 0.0, 0.002],            # on the bottom wall
        [0.010, 0.020, 0.008],          # on the top wall
        [0.005, 0.0007, 0.004],         # below the first cell centre
        [0.013, 0.0195, 0.015],         # above the last cell centre
        [-0.0004, 0.009, 0.0159],       # across x = 0 and close to z = Lz
        [0.0239, 0.011, -0.0003],       # close to x = Lx, across z = 0
        [0.0245, 0.003, 0.0165],        # beyond x = Lx and z = Lz (wraps)
        [0.012, -1e-5, 0.008],          # slightly overlapping the bottom wall
    ])
    return jnp.asarray(np.concatenate([x, special]))


@pytest.mark.parametrize("kernel", KERNELS.names())
def test_volume_conserved_cells_and_faces(kernel):
    x = _scattered_spheres()
    n = x.shape[0]
    w = coupling_weights(x, GRID, kernel)
    for nw in (w.cells, *w.faces):
        assert np.all(np.asarray(nw.weight) >= 0)
        np.testing.assert_allclose(np.asarray(nw.weight.sum(axis=1)), 1.0, rtol=0, atol=1e-14)
    total = n * float(sphere_volume(R))
    eps_c = porosity_cells(x, R, GRID, kernel, weights=w)
    assert float(eps_c.min()) > 0.2  # the floor is not active, so conservation must be exact
    # sum over cells of (1 - eps) V_cell = N V_s, to round-off (N ~ 130 terms of 1e-15 relative)
    assert float(jnp.sum(1.0 - eps_c)) * cell_volume(GRID) == pytest.approx(total, rel=1e-13)
    vols = face_control_volumes(GRID)
    for a, eps_f in enumerate(porosity_faces(x, R, GRID, kernel, weights=w)):
        assert eps_f.shape == ((6, 6, 4) if a == 1 else (6, 5, 4))
        assert float(eps_f.min()) > 0.2
        assert float(jnp.sum((1.0 - eps_f) * vols[a])) == pytest.approx(total, rel=1e-13)


def test_periodic_stencil_by_hand():
    # sphere at x = -0.1 dx wraps to x = (nx - 0.1) dx: cell-centre weights in x are
    # 0.6 to cell nx-1 (centre (nx-1/2) dx, distance 0.4 dx) and 0.4 to cell 0.
    dx, dy, dz = (l / n for l, n in zip(GRID.lengths, GRID.shape))
    x = jnp.array([[-0.1 * dx, 2.5 * dy, 1.5 * dz]])   # y, z exactly on cell centres
    w = coupling_weights(x, GRID, "cic").cells
    got = {}
    for i, wt in zip(np.asarray(w.index[0]), np.asarray(w.weight[0])):
        if wt > 0:
            ix, iy, iz = np.unravel_index(i, GRID.shape)
            got[(ix, iy, iz)] = got.get((ix, iy, iz), 0.0) + wt
    assert got.keys() == {(5, 2, 1), (0, 2, 1)}
    assert got[(5, 2, 1)] == pytest.approx(0.6, abs=1e-14)
    assert got[(0, 2, 1)] == pytest.approx(0.4, abs=1e-14)


@pytest.mark.parametrize("kernel", KERNELS.names())
def test_uniform_lattice_bed_has_uniform_porosity_up_to_the_walls(kernel):
    # 8 spheres per cell on the sub-lattice (1/4, 3/4) h: the exact local solid fraction
    # is 8 V_s / V_cell everywhere; mirror folding and the half control volumes of the
    # boundary y-faces must keep the deposit uniform in the boundary cells and faces too.
    nx, ny, nz = GRID.shape
    h = np.array(GRID.lengths) / np.array(GRID.shape)
    axes = [(np.arange(2 * m) + 0.5) * hh / 2 for m, hh in zip(GRID.shape, h)]
    x = jnp.asarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    phi = 8 * float(sphere_volume(R)) / cell_volume(GRID)
    np.testing.assert_allclose(np.asarray(solid_fraction_cells(x, R, GRID, kernel)), phi, rtol=1e-12)
    for f in solid_fraction_faces(x, R, GRID, kernel):
        np.testing.assert_allclose(np.asarray(f), phi, rtol=1e-12)


def test_porosity_knobs_act_as_documented_and_are_the_identity_by_default():
    # References: the exact solid fraction of the lattice of the test above (8 V_s / V_cell on
    # every cell and face) and the documented formulas, by hand: the volume scale k gives
    # max(1 - k phi, 0.2) on cells and faces (s and d leave them alone), s and d give the
    # porosity the drag sees at each sphere, min(max(s eps_s + d, 0.2), 1); the identity
    # knobs reproduce the unadjusted porosity bit for bit.
    h = np.array(GRID.lengths) / np.array(GRID.shape)
    axes = [(np.arange(2 * m) + 0.5) * hh / 2 for m, hh in zip(GRID.shape, h)]
    lattice = jnp.asarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    phi = 8 * float(sphere_volume(R)) / cell_volume(GRID)
    w = coupling_weights(lattice, GRID)
    zeros = tuple(jnp.zeros(sh) for sh in GRID.face_shapes)
    v0 = jnp.zeros_like(lattice)
    for k, s, d in ((1.1, 1.0, 0.0), (1.0, 0.95, 0.0), (1.0, 1.0, -0.03), (0.9, 1.05, 0.02)):
        knobs = PorosityKnobs.create(k, s, d)
        eps = max(1 - k * phi, 0.2)
        eps_c = porosity_cells(lattice, R, GRID, knobs=knobs)
        np.testing.assert_allclose(np.asarray(eps_c), eps, rtol=1e-12)
        for f in porosity_faces(lattice, R, GRID, knobs=knobs):
            np.testing.assert_allclose(np.asarray(f), eps, rtol=1e-12)
        out = sphere_gas_forces(zeros, zeros, zeros, eps_c, v0, R, 1.2, 1.8e-5, w, GRID,
                                knobs=knobs)
        np.testing.assert_allclose(np.asarray(out.eps), min(max(s * eps + d, 0.2), 1.0),
                                   rtol=1e-12)
    # a non-uniform bed: every cell follows the formula, empty cells (phi = 0) stay at 1,
    # piles at the floor 0.2
    x = _scattered_spheres()
    pile = jnp.concatenate([x[:12], jnp.zeros((60, 3)) + jnp.array([0.01, 0.01, 0.008])])
    phi = np.asarray(solid_fraction_cells(pile, R, GRID))
    assert phi.min() == 0.0 and phi.max() > 1.0
    eps = np.asarray(porosity_cells(pile, R, GRID, knobs=PorosityKnobs.create(1.1, 1.2, 0.05)))
    np.testing.assert_allclose(eps, np.maximum(1 - 1.1 * phi, 0.2), rtol=1e-14)
    ident = PorosityKnobs.create()
    np.testing.assert_array_equal(np.asarray(porosity_cells(x, R, GRID, knobs=ident)),
                                  np.asarray(porosity_cells(x, R, GRID)))
    for a, b in zip(porosity_faces(x, R, GRID, knobs=ident), porosity_faces(x, R, GRID)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("kernel", KERNELS.names())
def test_interpolation_of_linear_fields_is_exact(kernel):
    dx, dy, dz = h = [l / n for l, n in zip(GRID.lengths, GRID.shape)]
    nx, ny, nz = GRID.shape
    rng = np.random.default_rng(3)
    m = 1.5  # margin in cells so that no stencil wraps or reaches a wall
    lo = np.array([m * dx, m * dy, m * dz])
    hi = np.array(GRID.lengths) - lo
    x = jnp.asarray(lo + rng.uniform(size=(64, 3)) * (hi - lo))
    a, b = 0.7, np.array([3.0, -2.0, 5.0])

    def lin(ix, iy, iz, off):  # linear field sampled at lattice nodes with offsets (in cells)
        return a + b[0] * (ix + off[0]) * dx + b[1] * (iy + off[1]) * dy + b[2] * (iz + off[2]) * dz

    fu = lin(*np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), (0, .5, .5))
    fv = lin(*np.meshgrid(np.arange(nx), np.arange(ny + 1), np.arange(nz), indexing="ij"), (.5, 0, .5))
    fw = lin(*np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), (.5, .5, 0))
    fc = lin(*np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), (.5, .5, .5))
    w = coupling_weights(x, GRID, kernel)
    exact = a + np.asarray(x) @ b
    got = np.asarray(interpolate_faces_to_spheres(tuple(map(jnp.asarray, (fu, fv, fw))), w))
    # weights are sums of products of O(1) numbers: round-off ~1e-15 of |field| ~ 1
    np.testing.assert_allclose(got, np.repeat(exact[:, None], 3, axis=1), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(interpolate_cells_to_spheres(jnp.asarray(fc), w)), exact,
                               rtol=0, atol=1e-13)
    if kernel == "cic":
        # y-faces sit on the walls: trilinear interpolation of v stays exact down to y = 0 and up to Ly
        xw = x.at[:4, 1].set(jnp.array([0.0, 0.1 * dy, GRID.lengths[1] - 0.2 * dy, GRID.lengths[1]]))
        got = np.asarray(interpolate_faces_to_spheres(tuple(map(jnp.asarray, (fu, fv, fw))),
                                                      coupling_weights(xw, GRID, kernel)))[:, 1]
        np.testing.assert_allclose(got, a + np.asarray(xw) @ b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("kernel", KERNELS.names())
def test_spreading_conserves_momentum_and_is_the_transpose(kernel):
    x = _scattered_spheres(seed=5)
    rng = np.random.default_rng(7)
    vec = jnp.asarray(rng.normal(size=(x.shape[0], 3)))
    w = coupling_weights(x, GRID, kernel)
    dens = spread_spheres_to_faces(vec, w, GRID)
    vols = face_control_volumes(GRID)
    total = np.array([float(jnp.sum(d * v)) for d, v in zip(dens, vols)])
    # momentum exchange: sum_f V_f spread_f = sum_s vec_s (sum of ~130 O(1) terms: 1e-13 absolute)
    np.testing.assert_allclose(total, np.asarray(vec.sum(axis=0)), rtol=0, atol=1e-13)
    # transpose: sum_f V_f spread(a)_f f_f = sum_s a_s . interp(f)_s   (V_f = V_cell inside)
    field = tuple(jnp.asarray(rng.normal(size=d.shape)) for d in dens)
    lhs = sum(float(jnp.sum(d * v * f)) for d, v, f in zip(dens, vols, field))
    rhs = float(jnp.sum(vec * interpolate_faces_to_spheres(field, w)))
    assert lhs == pytest.approx(rhs, rel=1e-12)


def _ngp_solid_fraction(x, grid, v_s):
    """Single-cell (nearest-grid-point) deposit, written independently with numpy."""
    h = np.array(grid.lengths) / np.array(grid.shape)
    idx = np.minimum(np.floor(np.asarray(x) / h).astype(int), np.array(grid.shape) - 1)
    counts = np.zeros(grid.shape)
    np.add.at(counts, tuple(idx.T), 1.0)
    return counts * v_s / np.prod(h)


@pytest.mark.parametrize("cell_over_d", [1.5, 2.0])
def test_porosity_of_random_bed_is_smooth(cell_over_d):
    """Std of eps over cells for i.i.d. uniform sphere centres vs Poisson theory.

    With lambda spheres per cell on average and a = V_s / V_cell, the single-cell
    (NGP) solid fraction has std a sqrt(lambda); a separable kernel K has std
    a sqrt(lambda * (int K^2 / h)^3): (2/3)^3 for CIC, (11/20)^3 for TSC. Real
    (non-overlapping) packings fluctuate less than i.i.d. centres, so this is the
    worst case of a random bed.
    """
    n_cells = (16, 16, 16)
    d = 2e-3
    h = cell_over_d * d
    grid = make_grid(n_cells, tuple(h * n for n in n_cells))
    a = np.pi / 6 * d ** 3 / h ** 3
    phi_mean = 0.3
    n = int(round(phi_mean / a * np.prod(n_cells)))
    lam = n / np.prod(n_cells)
    rng = np.random.default_rng(11)
    x = jnp.asarray(rng.uniform(size=(n, 3)) * np.array(grid.lengths))
    interior = (slice(None), slice(1, -1), slice(None))  # y-boundary cells also get the mirror fold
    std_ngp = np.std(_ngp_solid_fraction(x, grid, np.pi / 6 * d ** 3)[interior])
    assert std_ngp == pytest.approx(a * np.sqrt(lam), rel=0.1)  # sanity of the Poisson model
    out = []
    for kernel, k2 in (("cic", 2 / 3), ("tsc", 11 / 20)):
        eps = porosity_cells(x, d / 2, grid, kernel)
        std = float(jnp.std(eps[interior]))
        theory = a * np.sqrt(lam * k2 ** 3)
        out.append((kernel, std, theory))
        # ~3600 correlated cells: sampling error of the std ~3%; 10% is > 3 sigma
        assert std == pytest.approx(theory, rel=0.1)
        assert std < 0.65 * std_ngp
        # unclipped mean solid fraction = N V_s / (cells V_cell) (volume conservation)
        phi = solid_fraction_cells(x, d / 2, grid, kernel)
        assert float(jnp.mean(phi)) == pytest.approx(n * a / np.prod(n_cells), rel=1e-12)
    print(f"\ncell/d={cell_over_d}: lambda={lam:.2f} spheres/cell, one sphere = {a:.3f} of a cell; "
          f"std(eps) NGP={std_ngp:.4f}, " + ", ".join(f"{k}={s:.4f} (Poisson {t:.4f})" for k, s, t in out))


def test_refusals():
    x = jnp.zeros((1, 3)) + 0.005
    with pytest.raises(ValueError, match=r"cell size dx=0.004 m must be >= sphere diameter d=0.005 m"):
        porosity_cells(x, 2.5e-3, GRID)
    with pytest.raises(UnknownName, match="unknown mapping kernel 'gaussian'; registered: cic, tsc"):
        coupling_weights(x, GRID, "gaussian")
    with pytest.raises(ValueError, match="eps_min must be in"):
        porosity_faces(x, R, GRID, eps_min=1.5)
    # floor is applied where spheres pile up
    pile = jnp.zeros((40, 3)) + jnp.array([0.01, 0.01, 0.008])
    assert float(porosity_cells(pile, R, GRID).min()) == pytest.approx(0.2)


def _lattice_bed(eps_target, grid):
    """8 spheres per cell on the (1/4, 3/4) sub-lattice; radius chosen for eps_target."""
    h = np.array(grid.lengths) / np.array(grid.shape)
    axes = [(np.arange(2 * m) + 0.5) * hh / 2 for m, hh in zip(grid.shape, h)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    r = (3 * (1 - eps_target) * np.prod(h) / (32 * np.pi)) ** (1 / 3)
    return jnp.asarray(x), r


@pytest.mark.parametrize("eps_target", [0.45, 0.6, 0.75])
def test_uniform_bed_through_eq_2_13_gives_ergun(eps_target):
    # Fixed lattice bed, uniform upward interstitial gas velocity U/eps on the y-faces.
    # Steady model-A gas momentum on an interior y-face: -eps_f dp/dy = beta_f v, which
    # must equal Ergun's pressure gradient (drag law "gidaspow", eps < 0.8).
    grid = make_grid((4, 6, 4), (0.016, 0.024, 0.016))
    x, r = _lattice_bed(eps_target, grid)
    d = 2 * r
    assert 4e-3 >= d   # cells allowed
    rho, mu, U = 1.205, 1.81e-5, 0.8
    eps_c = porosity_cells(x, r, grid)
    eps_f = porosity_faces(x, r, grid)
    np.testing.assert_allclose(np.asarray(eps_c), eps_target, rtol=1e-12)
    shapes = [f.shape for f in eps_f]
    u = (jnp.zeros(shapes[0]), jnp.full(shapes[1], U / eps_target), jnp.zeros(shapes[2]))
    zeros = tuple(jnp.zeros(s) for s in shapes)
    w = coupling_weights(x, grid)
    out = sphere_gas_forces(u, zeros, zeros, eps_c, jnp.zeros_like(x), r, rho, mu, w, grid,
                            law="gidaspow")
    ergun = 150 * mu * U * (1 - eps_target) ** 2 / (eps_target ** 3 * d ** 2) + \
        1.75 * rho * U ** 2 * (1 - eps_target) / (eps_target ** 3 * d)
    dpdy = np.asarray(out.beta_face[1] * u[1] / eps_f[1])
    # every y-face, boundary faces included (half control volumes), exact algebra
    np.testing.assert_allclose(dpdy, ergun, rtol=1e-12)
    # no pressure or viscous faces at all (the implicit drag's call): the force is the drag
    # alone, the same numbers as with fields of zeros; one given without the other: refused
    bare = sphere_gas_forces(u, None, None, eps_c, jnp.zeros_like(x), r, rho, mu, w, grid,
                             law="gidaspow")
    np.testing.assert_array_equal(np.asarray(bare.force), np.asarray(out.drag))
    np.testing.assert_array_equal(np.asarray(bare.beta_face[1]), np.asarray(out.beta_face[1]))
    with pytest.raises(ValueError, match="both face tuples or both None"):
        sphere_gas_forces(u, zeros, None, eps_c, jnp.zeros_like(x), r, rho, mu, w, grid)
    # with that steady pressure gradient, grad p = -Ergun, the gas force on all spheres
    # (buoyancy -V_s grad p plus drag) carries the whole pressure drop: sum F_y = Ergun * volume
    gp = (zeros[0], jnp.full(shapes[1], -ergun), zeros[2])
    out = sphere_gas_forces(u, gp, zeros, eps_c, jnp.zeros_like(x), r, rho, mu, w, grid,
                            law="gidaspow")
    assert float(out.force[:, 1].sum()) == pytest.approx(ergun * np.prod(grid.lengths), rel=1e-12)
    np.testing.assert_allclose(np.asarray(out.force[:, 0::2]), 0.0, atol=1e-18)


@pytest.mark.parametrize("law", ["di_felice", "gidaspow"])
def test_implicit_drag_and_pressure_split_conserve_momentum(law):
    # random sphere velocities and gas fields: the gas-side terms built from beta_f, vs_f
    # and (1 - eps_f) must carry exactly the momentum of the particle-side forces.
    x = _scattered_spheres(seed=9)
    rng = np.random.default_rng(13)
    w = coupling_weights(x, GRID)
    shapes = [(6, 5, 4), (6, 6, 4), (6, 5, 4)]
    u = tuple(jnp.asarray(rng.normal(size=s)) for s in shapes)
    gp = tuple(jnp.asarray(100 * rng.normal(size=s)) for s in shapes)
    dtau = tuple(jnp.asarray(10 * rng.normal(size=s)) for s in shapes)
    vs = jnp.asarray(0.5 * rng.normal(size=(x.shape[0], 3)))
    eps_c = porosity_cells(x, R, GRID, weights=w)
    eps_f = porosity_faces(x, R, GRID, weights=w)
    out = sphere_gas_forces(u, gp, dtau, eps_c, vs, R, 1.205, 1.81e-5, w, GRID, law=law)
    vols = face_control_volumes(GRID)
    for a in range(3):
        gas_drag = float(jnp.sum(vols[a] * out.beta_face[a] * (u[a] - out.vs_face[a])))
        # sum_f V_f beta_f (u_f - vs_f) = sum_s eps_s C_s (u_s - v_s): transposition, round-off
        assert gas_drag == pytest.approx(float(out.drag[:, a].sum()), rel=1e-11, abs=1e-16)
        split = float(jnp.sum(vols[a] * (1 - eps_f[a]) * (dtau[a] - gp[a])))
        particle = float((out.force[:, a] - out.drag[:, a]).sum())
        # model A: sum_f V_f (1-eps_f)(div tau - grad p) = sum_s V_s (div tau - grad p)_s
        assert split == pytest.approx(particle, rel=1e-11)
    for b in out.beta_face:
        assert float(b.min()) >= 0


def test_forces_jit_and_gradient_wrt_positions_match_fd():
    x0 = _scattered_spheres(n=20, seed=17)
    rng = np.random.default_rng(19)
    shapes = [(6, 5, 4), (6, 6, 4), (6, 5, 4)]
    u = tuple(jnp.asarray(rng.normal(size=s)) for s in shapes)
    gp = tuple(jnp.asarray(100 * rng.normal(size=s)) for s in shapes)
    zeros = tuple(jnp.zeros(s) for s in shapes)
    vs = jnp.zeros_like(x0)
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()

    @jax.jit
    def total_fy(x, params):
        w = coupling_weights(x, GRID)
        eps_c = porosity_cells(x, R, GRID, weights=w)
        return jnp.sum(sphere_gas_forces(u, gp, zeros, eps_c, vs, R, 1.205, 1.81e-5, w, GRID,
                                         law_params=params).force[:, 1])

    gx, gp_ = jax.grad(total_fy, argnums=(0, 1))(x0, p)
    assert np.all(np.isfinite(np.asarray(gx)))
    h = 1e-7  # 1e-7 m << 4 mm cells: no kink of the piecewise-linear stencil is crossed
    for s, a in [(0, 0), (3, 1), (7, 2), (20, 1)]:
        e = jnp.zeros_like(x0).at[s, a].set(h)
        fd = (float(total_fy(x0 + e, p)) - float(total_fy(x0 - e, p))) / (2 * h)
        # piecewise-quadratic in x between kinks: central FD exact up to round-off ~1e-16/h
        assert float(gx[s, a]) == pytest.approx(fd, rel=1e-5, abs=1e-6)
    hc = 1e-6
    fd = (float(total_fy(x0, p.replace(c1=p.c1 + hc))) - float(total_fy(x0, p.replace(c1=p.c1 - hc)))) / (2 * hc)
    assert float(gp_.c1) == pytest.approx(fd, rel=1e-6)


def test_fibre_across_the_flow_feels_more_drag_than_aligned():
    """Seed paper fig 3: an 8-sphere fibre held fixed, cells twice the sphere diameter.

    Across the flow every sphere sees nearly the approach velocity; along the flow
    each cell slows the gas for the next (U3 < U2 < U1 < U0), so the aligned fibre
    feels less total drag. Runs the real gas solver to steady state (300 implicit
    steps, one jit-compiled scan shared by both orientations).
    """
    import fibrejax.cfd.projection as cfd
    from fibrejax.cfd import pressure_drop

    d, U = 2e-3, 0.5
    h = 2 * d
    grid = make_grid((8, 16, 8), (8 * h, 16 * h, 8 * h))
    params = cfd.GasParams.create(U_in=U, gravity=(0.0, 0.0, 0.0))
    dt = float(cfd.gas_time_step(grid, params, 2 * U, cfl=0.5))
    n_steps = 300
    centre = np.array([4 * h, 6 * h, 4 * h])
    s = (np.arange(8) - 3.5) * d                  # touching spheres, 16 mm = 4 cells long
    across = jnp.asarray(centre + np.stack([s, 0 * s, 0 * s], -1))   # along x, normal to the flow
    aligned = jnp.asarray(centre + np.stack([0 * s, s, 0 * s], -1))  # along y, with the flow

    @jax.jit
    def steady_drag(x):
        w = coupling_weights(x, grid)
        eps_c = porosity_cells(x, d / 2, grid, weights=w)
        eps_f = porosity_faces(x, d / 2, grid, weights=w)
        vs = jnp.zeros_like(x)

        def forces(gas):
            return sphere_gas_forces(gas.velocity, cfd.pressure_gradient(gas.p, grid, params),
                                     cfd.viscous_term(gas, grid, params), eps_c, vs, d / 2,
                                     params.rho_g, params.mu_g, w, grid)

        def body(gas, _):
            out = forces(gas)
            gas, _ = cfd.gas_step(gas, grid, params, eps_c, eps_c, eps_f, out.beta_face,
                                  out.vs_face, None, dt, advection_damping=0.0)
            return gas, out.drag[:, 1].sum()

        gas, hist = jax.lax.scan(body, cfd.initial_gas_state(grid, params, eps_f), None,
                                 length=n_steps)
        out = forces(gas)
        dp_area = pressure_drop(gas, grid) * grid.lengths[0] * grid.lengths[2]
        mom_out = jnp.sum(params.rho_g * gas.v[:, -1] ** 2) * grid.spacing[0] * grid.spacing[2]
        mom_in = params.rho_g * U ** 2 * grid.lengths[0] * grid.lengths[2]
        return hist, out.force[:, 1].sum(), out.gas_velocity[:, 1], dp_area, mom_out - mom_in

    res = {k: steady_drag(x) for k, x in (("across", across), ("aligned", aligned))}
    drag = {}
    for k, (hist, f_tot, u_s, dp_area, dmom) in res.items():
        tail = np.asarray(hist[-100:])
        assert tail.std() < 0.01 * tail.mean()   # steady: the last 100 steps vary < 1 %
        drag[k] = tail.mean()
        # gas momentum balance: dP A = force on the fibre + outlet momentum-flux excess.
        # 5 %: the inlet pressure is a linear extrapolation and outlet viscous stress is
        # left out of the balance (measured 0.2 % across, 2.3 % aligned)
        assert float(dp_area) == pytest.approx(float(f_tot + dmom), rel=0.05)
    # 8 isolated spheres in the free stream (eps = 1, Dallavalle by hand) bound the scale
    re = 1.204 * d * U / 1.81e-5
    f_free = 8 * 0.5 * (0.63 + 4.8 / np.sqrt(re)) ** 2 * 1.204 * np.pi * d ** 2 / 4 * U ** 2
    ratio = drag["across"] / drag["aligned"]
    print(f"\nfibre drag across {drag['across']:.4e} N, aligned {drag['aligned']:.4e} N, "
          f"ratio {ratio:.3f}; 8 free spheres {f_free:.4e} N")
    u_al = np.asarray(res["aligned"][2])
    print("gas speed at the aligned fibre's spheres (upstream first):", np.round(u_al, 4))
    assert np.all(np.diff(u_al) < 0)      # U3 < U2 < U1 < U0 along the aligned fibre
    assert ratio > 1.05                   # measured 1.19; the paper's trend, with margin
    for k in drag:                        # local-average drag stays of free-sphere size
        assert 0.5 * f_free < drag[k] < 1.5 * f_free
