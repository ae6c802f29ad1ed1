"""The two-clock coupled DEM-CFD step (fibrejax.coupling: system, exchange, step, timestep,
run) and the fixed-bed experiment (fibrejax.jobs.fixed_bed).

Independent references: the single-sphere terminal velocity of the Di Felice /
Dallavalle drag balance; Ergun's (1952) packed-bed law at the measured porosity
of a bed deposited by the DEM; central finite differences of the fixed-bed
pressure drop; the transpose identities of the mapping (momentum exchanged to
round-off); the structure of the traced program (what a frozen or a dry scene
computes). float64 (conftest.py).
"""
import functools

import jax
import jax.extend as jex
import jax.numpy as jnp
import numpy as np
import pytest
from _beds import deposited_bed

from fibrejax import analysis
from fibrejax.cfd import GasParams, Grid, viscous_term
from fibrejax.cfd.projection import gas_step, gas_time_step, initial_gas_state
from fibrejax.coupling.drag import (DRAG_LAWS, DiFeliceParams, GidaspowParams, terminal_velocity,
                                    uniform_bed_pressure_gradient)
from fibrejax.coupling.mapping import (coupling_weights, face_control_volumes,
                                       interpolate_cells_to_spheres,
                                       interpolate_faces_to_spheres)
from fibrejax.coupling.exchange import bed_geometry, gas_pressure_gradient, implicit_drag
from fibrejax.coupling.step import coupled_step, coupled_step_with_aux, init_coupled
from fibrejax.runner import CoupledProgram, SaveAt, advance, observers, run_chunk
from fibrejax.coupling.system import make_coupled_system
from fibrejax.coupling.timestep import choose_gas_time_step, drag_relaxation_time, two_clocks
from fibrejax.dem import system as dem
from fibrejax.dem.timestep import choose_time_step
from fibrejax.jobs.fixed_bed import fixed_bed_pressure_drop, steady_bed_pressure_drop
from fibrejax.dem.params import DEMModel, DEMParams, Domain

RHO_G, MU_AIR, G = 1.204, 1.81e-5, 9.81
D_SPHERE = 3.969e-3           # AR = 1 spheres of the paper's cases 1 and 4
CROSS = 0.016                 # bed cross-section 16 x 16 mm (the paper's 60 x 24 mm scaled down)


# One compiled program per drag law and bed shape, reused by every velocity and parameter.
@functools.partial(jax.jit, static_argnames=("grid", "n_steps"))
def _gidaspow_dp(x, r, U, dt, grid, n_steps):
    gp = GasParams.create(U_in=U)
    return fixed_bed_pressure_drop(x, r, grid, gp, GidaspowParams.create(), "gidaspow", "cic", dt,
                                   n_steps, tail=4, history=True, tol=1e-12)


@functools.partial(jax.jit, static_argnames=("grid", "n_steps"))
def _di_felice_dp_and_grad(x, r, U, c0, c1, r_porosity, dt, grid, n_steps):
    """Di Felice fixed-bed pressure drop and its gradient w.r.t. (c0, c1, porosity radius)."""
    gp = GasParams.create(U_in=U)

    def f(c0, c1, rp):
        p = DiFeliceParams.create().replace(c0=c0, c1=c1)
        return fixed_bed_pressure_drop(x, r, grid, gp, p, "di_felice", "cic", dt, n_steps, tail=4,
                                       porosity_radius=rp, history=True, tol=1e-12)

    return jax.value_and_grad(f, argnums=(0, 1, 2), has_aux=True)(c0, c1, r_porosity)


def _bed_dt(grid, U_max, eps):
    # interstitial speed up to ~3 U/eps in the loosest channels; drag is implicit in the gas
    return choose_gas_time_step(grid, GasParams.create(), 3.0 * U_max / eps, cfl=0.5)


def _di_felice_over_ergun(U, eps, d):
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()
    return float(uniform_bed_pressure_gradient(law, p, U, eps, d, RHO_G, MU_AIR)
                 / analysis.ergun_pressure_gradient(U, eps, d, RHO_G, MU_AIR))


# ----------------------------------------------------------------------------------------------
# 4 (fast variant). a column filled with a simple cubic lattice of touching spheres
# ----------------------------------------------------------------------------------------------
LATTICE_NY = 8          # cells of 2 d; 4 x 16 x 4 = 256 spheres
LATTICE_STEPS = 16


def _lattice_column(jitter=0.0, seed=0):
    """Sphere centres of a simple cubic packing (spacing d) filling a 2 x 8 x 2 cell column.

    Cells are 2 d, so the lattice sits at the quarter points of every cell and the
    mirrored CIC kernel gives the same porosity 1 - pi/6 on every cell and face,
    boundaries included (tests/test_mapping.py). ``jitter`` (in d) displaces the
    spheres at random, for a non-uniform bed.
    """
    d = D_SPHERE
    h = 2 * d
    grid = Grid((2, LATTICE_NY, 2), (2 * h, LATTICE_NY * h, 2 * h))
    axes = [(np.arange(2 * m) + 0.5) * d for m in grid.shape]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 1, 3)
    if jitter:
        x = x + jitter * d * np.random.default_rng(seed).uniform(-1, 1, size=x.shape)
        x[..., 1] = np.clip(x[..., 1], 0.0, grid.lengths[1])
    return jnp.asarray(x), d / 2, grid


def test_lattice_column_pressure_drop_is_ergun():
    # Every face has porosity 1 - pi/6 and every sphere the same eps_s, so the steady state is
    # v = U/eps, p linear: the Gidaspow law (Ergun for eps < 0.8) must give Ergun's pressure
    # gradient over the whole column exactly, up to the pressure-solver tolerance (1e-12) and the
    # last 1e-10 of the approach to steady state. Di Felice gives its own uniform-bed gradient.
    x, r, grid = _lattice_column()
    d = 2 * r
    eps = 1 - np.pi / 6
    geom = bed_geometry(x.reshape(-1, 3), r, grid)
    for e in (geom.eps_c, *geom.eps_f):
        np.testing.assert_allclose(np.asarray(e), eps, rtol=1e-12)
    Ly = grid.lengths[1]
    head = RHO_G * G * Ly
    dt = _bed_dt(grid, 0.5, eps)
    for U in (0.1, 0.3, 0.5):
        ergun = float(analysis.ergun_pressure_gradient(U, eps, d, RHO_G, MU_AIR)) * Ly
        dp_g, hist = _gidaspow_dp(x, r, U, dt, grid, LATTICE_STEPS)
        (dp_f, _), _ = _di_felice_dp_and_grad(x, r, U, 0.63, 4.8, r, dt, grid, LATTICE_STEPS)
        dp_g, dp_f = float(dp_g) - head, float(dp_f) - head
        ratio = _di_felice_over_ergun(U, eps, d)
        print(f"lattice U = {U}: Gidaspow {dp_g:.6f} Pa, Ergun {ergun:.6f} Pa (rel "
              f"{dp_g/ergun - 1:.1e}); Di Felice {dp_f:.6f} Pa = {dp_f/ergun:.4f} Ergun "
              f"(law ratio {ratio:.4f})")
        assert dp_g == pytest.approx(ergun, rel=1e-8)
        assert dp_f == pytest.approx(ratio * ergun, rel=1e-8)
        assert abs(float(hist[-1]) - float(hist[-5])) < 1e-10 * float(hist[-1])


def test_steady_fixed_point_equals_a_long_march():
    # The fixed-point solver (fibrejax.fixed_point: iterate until one step changes the scaled state
    # by < 1e-10) against an independent path to the same steady state: 1500 plain gas steps
    # of the checkpointed scan. On the disordered column the fixed point stops after 40-90
    # steps; both must agree to the last 1e-9 of the approach (measured: ~2e-13).
    x, r, grid = _lattice_column(jitter=0.3, seed=1)
    dt = _bed_dt(grid, 0.5, 0.45)
    geom = bed_geometry(x.reshape(-1, 3), r, grid)

    @jax.jit
    def both(U):
        gp = GasParams.create(U_in=U)
        p = DiFeliceParams.create()
        s = steady_bed_pressure_drop(geom, r, grid, gp, p, "di_felice", dt, rtol=1e-10)
        march = fixed_bed_pressure_drop(x, r, grid, gp, p, "di_felice", "cic", dt, 1500)
        return s.pressure_drop, s.steps, s.converged, march

    for U in (0.1, 0.5):
        dp, steps, ok, march = both(U)
        print(f"U = {U}: fixed point {float(dp):.12f} Pa after {int(steps)} steps, 1500-step "
              f"march {float(march):.12f} Pa (rel {float(dp / march) - 1:.1e})")
        assert bool(ok) and int(steps) < 1500
        assert float(dp) == pytest.approx(float(march), rel=1e-9)


# ----------------------------------------------------------------------------------------------
# 4. packed beds deposited by the DEM (soft contacts for speed), the paper's cases 1 and 4
# ----------------------------------------------------------------------------------------------
N_BED_STEPS = 64   # from plug flow to steady: the last 8 steps agree to < 1e-5 (asserted below)


def _deposited_bed(n_spheres, height, time, seed=3):
    return deposited_bed(n_spheres, 1, [CROSS, height, CROSS], time, d_eq=D_SPHERE, seed=seed)


@pytest.fixture(scope="module")
def shallow_bed():
    # case 1 scaled: 864 spheres on 60 x 24 mm^2 -> 154 on 16 x 16 mm^2, same height (~34 mm)
    return _deposited_bed(154, 0.09, 0.25)


def _bed_grid(scene):
    """Gas grid spanning the deposition box: 8 mm (2 d) cells across, ~8 mm vertically."""
    Lx, Ly, Lz = scene.model.domain.lengths
    return Grid((2, int(round(Ly / 0.0082)), 2), (Lx, Ly, Lz))


def _check_packed_bed(scene, res, label):
    x = res.state.spheres.x
    r = float(scene.params.radius)
    d = 2 * r
    grid = _bed_grid(scene)
    H = float(analysis.bed_height(x))
    eps = float(analysis.bed_porosity(x, r, CROSS * CROSS, H))
    head = RHO_G * G * grid.lengths[1]        # gas column, included in the measured drop
    # U_mf: Ergun = buoyant bed weight per area
    w = float(analysis.bed_weight_per_area(x.shape[0], float(scene.params.sphere_mass), G,
                                           CROSS * CROSS, RHO_G, float(scene.params.rho)))
    Us = np.linspace(0.01, 2.0, 2000)
    ergun_dp = np.asarray(analysis.ergun_pressure_gradient(Us, eps, d, RHO_G, MU_AIR)) * H
    U_mf = Us[np.argmax(ergun_dp > w)]
    eps_y = np.asarray(bed_geometry(x.reshape(-1, 3), r, grid).eps_f[1])
    velocities = (0.1, 0.3, 0.5)
    assert max(velocities) < 0.8 * U_mf       # all on the packed-bed branch
    dt = _bed_dt(grid, max(velocities), eps)
    print(f"\n{label}: {x.shape[0]} spheres, H = {H*1e3:.2f} mm, eps = {eps:.4f}, "
          f"U_mf = {U_mf:.3f} m/s, grid {grid.shape}, "
          f"plane porosity {np.round(eps_y.mean(axis=(0, 2)), 3)}")
    for U in velocities:
        ergun = float(analysis.ergun_pressure_gradient(U, eps, d, RHO_G, MU_AIR)) * H
        dp_g, hist_g = _gidaspow_dp(x, r, U, dt, grid, N_BED_STEPS)
        (dp_f, hist_f), _ = _di_felice_dp_and_grad(x, r, U, 0.63, 4.8, r, dt, grid, N_BED_STEPS)
        for hist in (hist_g, hist_f):   # steady: the last 8 steps drift by < 1e-5, far below
            hist = np.asarray(hist)      # the tolerances below (slow lateral redistribution)
            assert abs(hist[-1] - hist[-9]) < 1e-5 * hist[-1]
        dp_g, dp_f = float(dp_g) - head, float(dp_f) - head
        law_ratio = _di_felice_over_ergun(U, eps, d)
        print(f"  U = {U}: Gidaspow {dp_g:.4f} Pa, Ergun(H, eps) {ergun:.4f} Pa (ratio "
              f"{dp_g/ergun:.4f}); Di Felice {dp_f:.4f} Pa ({dp_f/ergun:.4f} of Ergun; ratio of "
              f"the laws at eps: {law_ratio:.4f}, of the runs {dp_f/dp_g:.4f})")
        # Tight: Ergun's law at the bed's measured porosity (eq 4.1 height). Why not closer: the
        # bed is only 4-8 cells high and its mapped porosity is not uniform. The lowest half cell
        # (the inlet face's control volume, a fraction f = (dy/2)/H = 12 % of the shallow bed,
        # 6 % of the deep one) holds the looser wall layer (face porosity 0.47-0.48 against ~0.40
        # above), whose Ergun resistance (1-eps)^2/eps^3 is less than half the bulk's, so that
        # share of dp is uncertain by ~f/2; 2 % more for the smeared free surface (~1.5 cells),
        # the convexity of Ergun in eps, the per-sphere drag (C_s at each sphere's eps_s) and the
        # 2 x 2 lateral columns. Tolerance 2 % + f/2 (8 % shallow, 5 % deep); measured -5.0 %
        # (shallow), +0.7 % (deep).
        f = 0.5 * grid.spacing[1] / H
        assert dp_g == pytest.approx(ergun, rel=0.02 + 0.5 * f)
        # Looser: Di Felice differs from Ergun by the law itself (docs/coupling.md table: 0.90-0.98
        # at eps 0.4 in this Re range, lower at higher eps). Geometry effects cancel in the ratio
        # of the two runs, which must equal the ratio of the laws at the bed porosity to 3 % (the
        # laws weigh the looser wall and surface layers differently; measured < 1 %).
        assert 0.8 < dp_f / ergun < 1.05
        assert dp_f / dp_g == pytest.approx(law_ratio, rel=0.03)


@pytest.mark.slow
def test_packed_bed_pressure_drop_matches_ergun_shallow(shallow_bed):
    # deposition ~20 s plus two compilations: slow; the lattice column above is the fast variant
    _check_packed_bed(*shallow_bed, "shallow bed (case 1 scaled)")


@pytest.mark.slow
def test_packed_bed_pressure_drop_matches_ergun_deep():
    # case 4 scaled: twice the spheres of the shallow bed, ~68 mm high (deposition ~1 min)
    _check_packed_bed(*_deposited_bed(308, 0.15, 0.35), "deep bed (case 4 scaled)")


# ----------------------------------------------------------------------------------------------
# 6. gradients of the fixed-bed pressure drop, and bounded backward memory
# ----------------------------------------------------------------------------------------------
def test_fixed_bed_gradients_match_finite_differences():
    # a disordered bed (the lattice column with every sphere displaced by up to 0.3 d): the gas
    # flows around denser spots, eps varies from cell to cell
    x, r, grid = _lattice_column(jitter=0.3, seed=1)
    dt = _bed_dt(grid, 0.5, 0.45)
    U = 0.3
    base = (0.63, 4.8, r)
    (val, _), grads = _di_felice_dp_and_grad(x, r, U, *base, dt, grid, LATTICE_STEPS)
    # relative steps: 1e-5 of the Di Felice constants, 1e-6 of the radius (porosity moves by
    # ~2e-6, far from the eps_min floor; kernel kinks depend on x only, which is fixed)
    for i, h in ((0, 1e-5 * 0.63), (1, 1e-5 * 4.8), (2, 1e-6 * r)):
        up, dn = list(base), list(base)
        up[i] += h
        dn[i] -= h
        f_up = float(_di_felice_dp_and_grad(x, r, U, *up, dt, grid, LATTICE_STEPS)[0][0])
        f_dn = float(_di_felice_dp_and_grad(x, r, U, *dn, dt, grid, LATTICE_STEPS)[0][0])
        fd = (f_up - f_dn) / (2 * h)
        print(f"d dp / d {('c0', 'c1', 'r_porosity')[i]}: AD {float(grads[i]):.10e}, "
              f"FD {fd:.10e}, rel {float(grads[i]) / fd - 1:.2e}")
        # central FD: truncation O(h^2) ~ 1e-10 relative; the pressure solves converge to 1e-12,
        # which perturbs dp by ~1e-12 and the FD quotient by ~1e-12/1e-5: allow 1e-6
        assert float(grads[i]) == pytest.approx(fd, rel=1e-6)
    # the physics signs: more drag (c0, c1) and a denser bed (larger solid volume) raise dp
    assert all(float(g) > 0 for g in grads)
    assert float(val) > 0


def _plain_fixed_bed(x, r, grid, gp, p, dt, n):
    """The same fixed-bed run as a plain lax.scan, without checkpoints (for comparison)."""
    geom = bed_geometry(x.reshape(-1, 3), r, grid)
    v0 = jnp.zeros_like(x.reshape(-1, 3))

    def body(g, _):
        out = implicit_drag(g, geom, v0, r, gp, grid, "di_felice", p)
        g, _ = gas_step(g, grid, gp, geom.eps_c, geom.eps_c, geom.eps_f, out.beta_face,
                        out.vs_face, None, dt, advection_damping=0.0)
        return g, None

    g, _ = jax.lax.scan(body, initial_gas_state(grid, gp, geom.eps_f), None, length=n)
    return jnp.mean(g.p[:, 0])


def _residual_bytes(fun, *args):
    """Bytes reverse mode keeps between the forward and the backward pass (traced, not run)."""
    vjp = jax.eval_shape(lambda *a: jax.vjp(fun, *a)[1], *args)
    return sum(l.size * l.dtype.itemsize for l in jax.tree_util.tree_leaves(vjp))


def _memory_setup():
    x, r, grid = _lattice_column(jitter=0.3, seed=1)
    return x, r, grid, GasParams.create(U_in=0.3), _bed_dt(grid, 0.5, 0.45)


def test_backward_memory_stays_bounded_as_steps_grow():
    x, r, grid, gp, dt = _memory_setup()
    sizes = {}
    for n in (16, 64):
        ckpt = lambda c1, n=n: fixed_bed_pressure_drop(
            x, r, grid, gp, DiFeliceParams.create().replace(c1=c1), "di_felice", "cic", dt, n)
        plain = lambda c1, n=n: _plain_fixed_bed(x, r, grid, gp,
                                                 DiFeliceParams.create().replace(c1=c1), dt, n)
        sizes[n] = (_residual_bytes(ckpt, 4.8), _residual_bytes(plain, 4.8))
    ck, pl = sizes[64][0] / sizes[16][0], sizes[64][1] / sizes[16][1]
    print(f"\nresiduals kept for the backward pass: checkpointed {sizes[16][0]} -> "
          f"{sizes[64][0]} B (x{ck:.2f} for 4x the steps); plain scan {sizes[16][1]} -> "
          f"{sizes[64][1]} B (x{pl:.2f})")
    # plain scan: every step's intermediates are kept, memory grows like n (ratio ~4); the
    # checkpointed scan keeps one carry per block of ~sqrt(n) steps (plus the fixed bed
    # geometry), so 4x the steps may at most double it. Loose bounds, as promised.
    assert pl > 3.0
    assert ck < 1.5
    assert sizes[64][0] < 0.25 * sizes[64][1]


@pytest.mark.slow
def test_backward_compiled_temp_memory_stays_bounded():
    # XLA's own accounting of the compiled gradient (two compilations, ~20 s each here)
    x, r, grid, gp, dt = _memory_setup()
    temp = {}
    for n in (16, 64):
        f = lambda c1, n=n: fixed_bed_pressure_drop(
            x, r, grid, gp, DiFeliceParams.create().replace(c1=c1), "di_felice", "cic", dt, n)
        ma = jax.jit(jax.grad(f)).lower(4.8).compile().memory_analysis()
        temp[n] = ma.temp_size_in_bytes
    print(f"\ncompiled temp memory of the gradient: n=16 {temp[16]} B, n=64 {temp[64]} B")
    assert temp[64] < 1.5 * temp[16]


# ----------------------------------------------------------------------------------------------
# 3. one sphere settling in still gas (DEM active, cells 6 d, eps -> 1), and 7. its exchanges
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def settling():
    # a light 2 mm sphere (rho_s = 50) in a gas 10x as viscous as air: U_t = 0.368 m/s, Re = 4.9,
    # relaxation time tau_p = 0.04 s, steady within ~0.17 s (~6 cm of fall)
    d, rho_s, mu = 2e-3, 50.0, 10 * MU_AIR
    h = 6 * d
    L = (8 * h, 12 * h, 8 * h)
    grid = Grid((8, 12, 8), L)
    model = DEMModel(n_fibres=1, n_per_fibre=1, domain=Domain(lengths=L, top_wall=True))
    params = DEMParams.create(radius=d / 2, rho=rho_s, E_c=4.4e3)   # soft: it never touches
    system = dem.make_system(model, params)
    x0 = jnp.array([[[0.53 * L[0], L[1] - 2.5 * h, 0.52 * L[2]]]])
    gp = GasParams.create(mu_g=mu, U_in=0.0)
    dt_gas, n_sub = two_clocks(choose_gas_time_step(
        grid, gp, 1.5 * float(terminal_velocity(d, rho_s, RHO_G, mu, G)), d / 2, rho_s, eps=1.0,
        cfl=0.5), choose_time_step(params, False))
    csys = make_coupled_system(system, grid, n_sub=n_sub)
    state = init_coupled(dem.init_state(system, x0), csys, params, gp)
    step = jax.jit(coupled_step_with_aux, static_argnames=("csys",))
    n = int(np.ceil(0.22 / dt_gas))
    dfp = DiFeliceParams.create()
    speeds, ex = [], None
    prev = state
    for _ in range(n):
        prev = state
        state, aux = step(state, csys, params, gp, dfp, dt_gas)
        ex = aux.exchange
        speeds.append(float(jnp.linalg.norm(state.dem.spheres.v)))
    return dict(d=d, rho_s=rho_s, mu=mu, h=h, grid=grid, params=params, gp=gp, csys=csys,
                dt_gas=dt_gas, n=n, state=state, prev=prev, exchange=ex, speeds=np.array(speeds))


def test_single_sphere_settles_at_the_terminal_velocity(settling):
    S = settling
    s, grid, h = S["state"], S["grid"], S["h"]
    U_t = float(terminal_velocity(S["d"], S["rho_s"], RHO_G, S["mu"], G))
    v = np.asarray(s.dem.spheres.v).reshape(3)
    w = coupling_weights(s.dem.spheres.x.reshape(-1, 3), grid)
    u_s = np.asarray(interpolate_faces_to_spheres(s.gas.velocity, w)).reshape(3)
    eps_s = float(interpolate_cells_to_spheres(s.eps_c, w)[0])
    y_end = float(s.dem.spheres.x[0, 0, 1])
    slip = np.linalg.norm(u_s - v)
    print(f"\nU_t = {U_t:.5f} m/s; sphere {abs(v[1]):.5f} m/s ({abs(v[1])/U_t - 1:+.4f}), "
          f"gas at the sphere {u_s[1]:+.5f} m/s, local slip {slip:.5f} ({slip/U_t - 1:+.4f}), "
          f"eps_s = {eps_s:.5f}, y = {y_end*1e3:.1f} mm, {S['n']} gas steps of "
          f"{S['dt_gas']:.3e} s x {S['csys'].n_sub} DEM")
    assert y_end > 2 * h                                   # still far from the bottom
    speed = S["speeds"]
    assert np.all(np.abs(np.diff(speed[-4:])) < 2e-3 * U_t)   # steady (changes < 0.2 %)
    assert abs(v[0]) < 1e-2 * U_t and abs(v[2]) < 1e-2 * U_t  # falls straight
    # The sphere's own drag, spread over its CIC stencil, pulls the gas of its cells down: the
    # gas at the sphere moves with it (measured 1.4 % of U_t at cells of 6 d; 3.3 % at 4 d, it
    # falls roughly like (d/h)^2), so the sphere falls that much faster than U_t relative to the
    # still gas far away (measured +1.2 %). Tolerance 3 % for cells of 6 d.
    assert abs(v[1]) == pytest.approx(U_t, rel=0.03)
    assert abs(v[1]) > U_t                                 # and the excess has that sign
    # the slip relative to the local (disturbed) gas is what the correlation balances: 1 %, the
    # residue being the local porosity eps_s = 0.9993 (eps^(2-chi) raises the drag ~0.1 %), the
    # pressure disturbance of the sphere's own force acting on its volume (~0.3 %) and the
    # interpolation of the disturbed gas velocity over the stencil (measured -0.2 %)
    assert slip == pytest.approx(U_t, rel=0.01)
    assert 0.99 < eps_s < 1.0
    # two clocks: the DEM made n_sub sub-steps of dt_gas / n_sub per gas step
    assert float(s.dem.time) == pytest.approx(S["n"] * S["dt_gas"], rel=1e-12)
    assert float(s.time) == pytest.approx(S["n"] * S["dt_gas"], rel=1e-12)


def test_momentum_exchange_is_exact_in_a_coupled_step(settling):
    # the last exchange of the settling run: DEM active, sphere moving at U_t, gas disturbed
    S = settling
    s, ex, grid, gp = S["state"], S["exchange"], S["grid"], S["gp"]
    vols = face_control_volumes(grid)
    gas = s.gas
    bc = S["csys"].gas_bc(gp)
    gp_f = gas_pressure_gradient(gas, grid, bc)     # incl. the inlet half cell's balance
    tau_f = viscous_term(gas, grid, gp, bc)
    assert min(float(e.min()) for e in ex.eps_f) > S["csys"].eps_min   # no clipping: split exact
    F = np.asarray(ex.force)
    np.testing.assert_array_equal(np.asarray(s.gas_force).reshape(-1, 3), F)
    np.testing.assert_array_equal(np.asarray(ex.sphere_velocity),
                                  np.asarray(s.dem.spheres.v).reshape(-1, 3))
    scale = np.abs(F).sum()
    for a in range(3):
        # drag: the gas's implicit drag at the end of its step, sum_f V_f beta_f (u_f - vs_f),
        # is the drag handed to the spheres for the next step, to round-off (1e-12 of |F|)
        gas_drag = float(jnp.sum(vols[a] * ex.beta_face[a] * (gas.velocity[a] - ex.vs_face[a])))
        assert gas_drag == pytest.approx(float(ex.drag[:, a].sum()), abs=1e-12 * scale)
        # pressure and viscous stress: the model-A split (1 - eps_f)(div tau - grad p) carries
        # exactly the spheres' -V_s grad p + V_s div tau
        split = float(jnp.sum(vols[a] * (1 - ex.eps_f[a]) * (tau_f[a] - gp_f[a])))
        assert split == pytest.approx(float((ex.force[:, a] - ex.drag[:, a]).sum()),
                                      abs=1e-12 * scale)
        # total: sum of the gas forces on the spheres = minus what the gas was given
        assert float(F[:, a].sum()) == pytest.approx(gas_drag + split, abs=2e-12 * scale)
    # the exchange is the physical one: at terminal velocity the gas force carries the weight (1 %)
    m = float(S["params"].sphere_mass)
    assert F[0, 1] == pytest.approx(m * G, rel=0.01)
    # beta and vs are those of the spheres' positions and velocities at the end of the DEM
    # sub-steps (not of the start of the step): vs_f = v_s wherever a single sphere deposits
    for a in range(3):
        mask = np.asarray(ex.beta_face[a]) > 0
        np.testing.assert_allclose(np.asarray(ex.vs_face[a])[mask], float(ex.sphere_velocity[0, a]),
                                   rtol=1e-12, atol=1e-18)


# ----------------------------------------------------------------------------------------------
# 8. a frozen and a dry scene compile only their part
# ----------------------------------------------------------------------------------------------
def _primitives(jaxpr):
    names = set()
    for eqn in jaxpr.eqns:
        names.add(eqn.primitive.name)
        for sub in jex.core.jaxprs_in_params(eqn.params):
            names |= _primitives(sub)
    return names


def _small_bed_scene(n=24, seed=5):
    """A few spheres at random (non-touching) positions in the lower half of a 24 mm box."""
    d = 2e-3
    L = (0.024, 0.032, 0.024)
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform((d, d, d), (L[0] - d, 0.5 * L[1], L[2] - d))
        if all(np.linalg.norm(p - q) > 1.05 * d for q in pts):
            pts.append(p)
    model = DEMModel(n_fibres=n, n_per_fibre=1, domain=Domain(lengths=L, top_wall=True))
    params = DEMParams.create(radius=d / 2, E_c=4.4e6)
    system = dem.make_system(model, params)
    state = dem.init_state(system, jnp.asarray(np.array(pts))[:, None, :])
    return system, params, state, Grid((3, 4, 3), L)


def test_frozen_and_dry_scenes_compile_only_their_part():
    system, params, dstate, grid = _small_bed_scene()
    gp = GasParams.create(U_in=0.2)
    dfp = DiFeliceParams.create()
    dt_gas, n_sub = two_clocks(1e-3, choose_time_step(params, False))
    # frozen: no DEM in the program; the DEM state is returned untouched (the very input
    # variables) and no DEM-only parameter is used at all
    csys = make_coupled_system(system, grid, n_sub=n_sub, frozen_bed=True)
    state = init_coupled(dstate, csys, params, gp)
    jaxpr = jax.make_jaxpr(lambda s, p: coupled_step(s, csys, p, gp, dfp, dt_gas))(
        state, params).jaxpr
    n_dem = len(jax.tree_util.tree_leaves(state.dem))
    n_state = len(jax.tree_util.tree_leaves(state))
    # flattening order of CoupledState: dem first, so the first n_dem leaves in and out are DEM
    for vin, vout in zip(jaxpr.invars[:n_dem], jaxpr.outvars[:n_dem]):
        assert vout is vin
    used = {v for e in jaxpr.eqns for v in e.invars if isinstance(v, jex.core.Var)}
    p_vars = dict(zip(params.__dataclass_fields__, jaxpr.invars[n_state:]))
    for name in ("rho", "E_c", "nu_c", "mu", "mu_wall", "beta_c", "E_b", "zeta", "beta_b",
                 "gravity"):
        assert p_vars[name] not in used, name
    assert p_vars["radius"] in used                     # the porosity needs the sphere size
    # and a frozen run (one compiled chunk of 4 gas steps) leaves the DEM state bit-for-bit
    # unchanged, advances the clock and records the pressure drop of the bed
    program = CoupledProgram.create(csys, params, gp, dfp, dt_gas)
    save = SaveAt.of(2, time=observers.time, pressure_drop=observers.pressure_drop,
                     kinetic=observers.kinetic_energy)
    out, rec = run_chunk(program, state, 4, save)
    for a, b in zip(jax.tree_util.tree_leaves(out.dem), jax.tree_util.tree_leaves(state.dem)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_allclose(np.asarray(rec["time"]), [2 * dt_gas, 4 * dt_gas], rtol=1e-12)
    head = RHO_G * G * grid.lengths[1]
    assert np.all(np.asarray(rec["pressure_drop"]) > head)   # the bed adds drag to the gas head
    assert np.all(np.asarray(rec["kinetic"]) == 0.0)
    # the host loop over compiled chunks (same compiled program) gives the same run
    res2 = advance(program, state, 4, chunk=4, save=save)
    out2, rec2 = res2.state, res2.records
    np.testing.assert_array_equal(np.asarray(out2.gas.p), np.asarray(out.gas.p))
    np.testing.assert_array_equal(np.asarray(rec2["pressure_drop"]),
                                  np.asarray(rec["pressure_drop"]))
    # dry: DEM only, no pressure solve, no FFT preconditioner; exactly n_sub DEM steps of dt/n_sub
    csys_d = make_coupled_system(system, None, n_sub=n_sub)
    state_d = init_coupled(dstate, csys_d, params, None)
    jaxpr_d = jax.make_jaxpr(lambda s: coupled_step(s, csys_d, params, None, None, dt_gas))(
        state_d).jaxpr
    assert not _primitives(jaxpr_d) & {"custom_linear_solve", "fft"}
    scans = [e for e in jaxpr_d.eqns if e.primitive.name == "scan"]
    assert [e.params["length"] for e in scans] == [n_sub]
    assert _primitives(jaxpr) >= {"custom_linear_solve", "fft"}    # (the frozen one has gas)


def test_coupled_system_carries_its_gas_boundary_conditions():
    # The CoupledSystem's inlet/outlet kinds reach every gas call of the coupling: a closed
    # box (wall outlet, U_in = 0) starts with zero-mean pressure and keeps its lid shut and
    # its mean pressure at 0 through a coupled step; the default pressure outlet holds
    # p = p_out = 0 on the outlet plane instead (hydrostatic: the top cell is rho_g g dy/2
    # above it).
    system, params, dstate, grid = _small_bed_scene()
    gp = GasParams.create(U_in=0.0)
    dfp = DiFeliceParams.create()
    closed = make_coupled_system(system, grid, frozen_bed=True, outlet="wall",
                                 inlet_tangential="slip")
    bc = closed.gas_bc(gp)
    assert (bc.outlet, bc.inlet_tangential, bc.closed) == ("wall", "slip", True)
    assert float(bc.U_in) == float(gp.U_in)          # U_in stays traced in GasParams
    head = RHO_G * G * grid.lengths[1]
    for csys in (closed, make_coupled_system(system, grid, frozen_bed=True)):
        state = init_coupled(dstate, csys, params, gp)
        state = coupled_step(state, csys, params, gp, dfp, 1e-3)
        p = np.asarray(state.gas.p)
        if csys.outlet == "wall":
            assert abs(p.mean()) < 1e-10 * head
            np.testing.assert_array_equal(np.asarray(state.gas.v)[:, -1, :], 0.0)
        else:
            dy = grid.lengths[1] / grid.shape[1]
            np.testing.assert_allclose(p[:, -1, :], RHO_G * G * dy / 2, rtol=1e-3)


# ----------------------------------------------------------------------------------------------
# the two clocks: sub-steps, gas step choice, refusals
# ----------------------------------------------------------------------------------------------
def test_two_clock_helpers_and_refusals():
    # whole DEM steps of dt_dem below the gas limit: floor(21.59) = 21
    assert two_clocks(1e-3, 4.631e-5) == (pytest.approx(21 * 4.631e-5, rel=1e-15), 21)
    # a ratio that is whole but for round-off (3e-4 / 1e-4 is 2.9999999999999996 in
    # binary) loses no step: 3, not 2
    assert two_clocks(3e-4, 1e-4) == (pytest.approx(3e-4, rel=1e-12), 3)
    # a gas limit below the DEM step sets both: one DEM step of 1e-5 s
    assert two_clocks(1e-5, 1e-4) == (1e-5, 1)
    # both clocks at or below their limits, the DEM step exactly dt_dem, over many ratios
    rng = np.random.default_rng(0)
    for hi, dt in zip(10 ** rng.uniform(-5, -2, 200), 10 ** rng.uniform(-7, -3, 200)):
        dt_gas, n = two_clocks(hi, dt)
        assert dt_gas <= hi * (1 + 1e-9) and dt_gas / n <= dt * (1 + 1e-12)
        if hi >= dt:
            assert dt_gas == n * dt and dt_gas + dt > hi     # the largest whole number
    # drag relaxation time in the Stokes-like limit of Di Felice (zero slip, eps = 1):
    # C_s = (pi/8) c1^2 mu d, so tau_p = m / C_s = (4/3) rho_s d^2 / (c1^2 mu), by hand
    gp = GasParams.create()
    d, rho_s = 2e-3, 500.0
    tau = float(drag_relaxation_time(d / 2, rho_s, gp, eps=1.0, slip_speed=0.0))
    assert tau == pytest.approx(4 / 3 * rho_s * d ** 2 / (4.8 ** 2 * MU_AIR), rel=1e-12)
    # the gas step: the CFL/viscous limit, or 0.2 tau_p when that is smaller
    grid = Grid((4, 4, 4), (0.02, 0.02, 0.02))
    gas_only = float(gas_time_step(grid, gp, 1.0))
    assert choose_gas_time_step(grid, gp, 1.0) == pytest.approx(gas_only, rel=1e-12)
    light = choose_gas_time_step(grid, gp, 1.0, 0.5e-3, 1.0, eps=1.0)   # a 1 mm sphere of 1 kg/m^3
    tau_l = float(drag_relaxation_time(0.5e-3, 1.0, gp, eps=1.0, slip_speed=1.0))
    assert light == pytest.approx(min(gas_only, 0.2 * tau_l), rel=1e-12) and light < gas_only
    # refusals name the parameter
    model = DEMModel(n_fibres=1, n_per_fibre=1, domain=Domain(lengths=(0.02, 0.02, 0.02)))
    params = DEMParams.create(radius=1e-3)
    system = dem.make_system(model, params)
    with pytest.raises(ValueError, match="dt_dem"):
        two_clocks(1e-3, 0.0)
    with pytest.raises(ValueError, match="dt_gas_max"):
        two_clocks(float("nan"), 1e-4)
    with pytest.raises(ValueError, match="drag"):
        make_coupled_system(system, grid, drag="stokes")
    with pytest.raises(ValueError, match="kernel"):
        make_coupled_system(system, grid, kernel="ngp")
    with pytest.raises(ValueError, match="n_sub"):
        make_coupled_system(system, grid, n_sub=0)
    with pytest.raises(ValueError, match="grid.lengths"):
        make_coupled_system(system, Grid((4, 4, 4), (0.02, 0.03, 0.02)))
    with pytest.raises(ValueError, match="frozen_bed"):
        make_coupled_system(system, None, frozen_bed=True)
    with pytest.raises(ValueError, match="outlet"):
        make_coupled_system(system, grid, outlet="open")
    with pytest.raises(ValueError, match="inlet_tangential"):
        make_coupled_system(system, grid, inlet_tangential="free")
    with pytest.raises(ValueError, match="relaxation_fraction"):
        choose_gas_time_step(grid, gp, 1.0, 1e-3, 500.0, relaxation_fraction=3.0)
    csys = make_coupled_system(system, grid)
    state = init_coupled(dem.init_state(system, jnp.full((1, 1, 3), 0.01)), csys, params, gp)
    with pytest.raises(ValueError, match="SaveAt.every"):
        SaveAt.of(0, time=observers.time)
    with pytest.raises(ValueError, match="gravity"):
        init_coupled(state.dem, csys, params, GasParams.create(gravity=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="cell size"):
        init_coupled(state.dem, csys, DEMParams.create(radius=4e-3), gp)
    with pytest.raises(ValueError, match="tail"):
        fixed_bed_pressure_drop(jnp.full((1, 3), 0.01), 1e-3, grid, gp, DiFeliceParams.create(),
                                dt_gas=1e-4, n_steps=5, tail=6)


# ----------------------------------------------------------------------------------------------
# the coupled bed with the DEM active (slow: two DEM + gas compilations)
# ----------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_coupled_packed_bed_below_u_mf_stays_packed(shallow_bed):
    scene, res = shallow_bed
    grid = _bed_grid(scene)
    U = 0.3
    gp = GasParams.create(U_in=U)
    x0 = res.state.spheres.x
    r = float(scene.params.radius)
    H0 = float(analysis.bed_height(x0))
    dt_gas, n_sub = two_clocks(_bed_dt(grid, 0.5, 0.42), scene.dt)
    csys = make_coupled_system(scene.system, grid, n_sub=n_sub)
    dfp = DiFeliceParams.create()
    state = init_coupled(res.state, csys, scene.params, gp)
    save = SaveAt.of(10, bed_height=observers.bed_height, pressure_drop=observers.pressure_drop)
    out, rec = run_chunk(CoupledProgram.create(csys, scene.params, gp, dfp, dt_gas), state, 40,
                         save, remat=True)
    # U = 0.3 m/s is ~half of U_mf: the bed stays where it is (eq 4.1 height within 1 %)
    assert float(rec["bed_height"][-1]) == pytest.approx(H0, rel=0.01)
    # and the pressure drop is that of the same bed held fixed (0.5 %: the spheres settle by
    # micrometres under the drag)
    (dp_fixed, _), _ = _di_felice_dp_and_grad(x0, r, U, 0.63, 4.8, r, dt_gas, grid, N_BED_STEPS)
    assert float(rec["pressure_drop"][-1]) == pytest.approx(float(dp_fixed), rel=5e-3)
    # momentum exchange with 154 spheres in contact: round-off
    out, aux = jax.jit(coupled_step_with_aux, static_argnames=("csys",))(
        out, csys, scene.params, gp, dfp, dt_gas)
    ex = aux.exchange
    vols = face_control_volumes(grid)
    F = np.asarray(ex.force)
    scale = np.abs(F).sum()
    bc = csys.gas_bc(gp)
    gp_f, tau_f = gas_pressure_gradient(out.gas, grid, bc), viscous_term(out.gas, grid, gp, bc)
    for a in range(3):
        gas_side = float(jnp.sum(vols[a] * (ex.beta_face[a] * (out.gas.velocity[a] - ex.vs_face[a])
                                            + (1 - ex.eps_f[a]) * (tau_f[a] - gp_f[a]))))
        assert float(F[:, a].sum()) == pytest.approx(gas_side, abs=2e-12 * scale)


def test_a_non_finite_gas_field_stops_with_the_setting_to_change():
    """The host check of a coupled chunk: a non-finite gas field alone names the gas and
    gas.advection_damping (with damping already on: gas.cfl); with a non-finite sphere too
    the sphere message comes first and the gas is named after it (either can poison the
    other through the drag within one chunk)."""
    from fibrejax.errors import SimulationError
    system, params, dstate, grid = _small_bed_scene()
    gp, dfp = GasParams.create(U_in=0.2), DiFeliceParams.create()
    for kappa, hint in ((0.0, "gas.advection_damping = 1"), (1.0, "reduce gas.cfl")):
        csys = make_coupled_system(system, grid, advection_damping=kappa)
        program = CoupledProgram.create(csys, params, gp, dfp, 1e-3)
        state = init_coupled(dstate, csys, params, gp)
        program.check(state, 0)                              # a sane state passes
        bad_gas = state.replace(gas=state.gas.replace(v=state.gas.v.at[0, 3, 0].set(jnp.nan)))
        with pytest.raises(SimulationError, match="non-finite gas field v") as e:
            program.check(bad_gas, 7)
        assert hint in str(e.value)
        sph = bad_gas.dem.spheres
        both = bad_gas.replace(dem=bad_gas.dem.replace(
            spheres=sph.replace(x=sph.x.at[0, 0, 1].set(jnp.nan))))
        with pytest.raises(SimulationError, match="non-finite sphere state") as e:
            program.check(both, 7)
        assert "gas field v is non-finite too" in str(e.value) and hint in str(e.value)
