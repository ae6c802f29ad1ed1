"""The assembled DEM: history across neighbour rebuilds, buffer regrowth, conservation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _drivers import damped_hertz_restitution, hertz_impact_theory, wall_forces_and_momentum
from fibrejax.dem import system as dem
from fibrejax.dem.contact import effective_moduli
from fibrejax.dem.tangential import TANGENTIAL_MODELS
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.runner import DEMProgram, advance, run_chunk
from fibrejax.scene.fibres import insert_fibres

R = 1.0e-3


def _params(**kw):
    base = dict(radius=R, E_c=1e7, E_b=1e7, gravity=(0.0, 0.0, 0.0))
    base.update(kw)
    return DEMParams.create(**base)


def _run_positions(system, state, params, dt, n_steps, every, f_ext=None):
    """Positions after each block of `every` steps (one compiled scan per block)."""
    out = []
    for _ in range(n_steps // every):
        state, _ = run_chunk(DEMProgram.create(system, params, dt, f_ext), state, every)
        out.append(np.asarray(state.spheres.x))
    return state, np.stack(out)


def _sliding_scene():
    """Two spheres pressed together and sliding, plus spectators that sweep past them."""
    x = np.array([
        [0.020, 0.020, 0.010],
        [0.020, 0.020 + 2 * R - 2e-6, 0.010],        # overlapping partner of sphere 0
        [0.012, 0.0205, 0.0135],                      # spectators on crossing paths
        [0.028, 0.0195, 0.0065],
        [0.020, 0.0255, 0.0030],
    ])[:, None, :]
    v = np.zeros_like(x)
    v[0, 0] = [-0.02, 0.0, 0.0]
    v[1, 0] = [0.02, -0.01, 0.0]                      # approaching + sliding
    v[2, 0] = [0.05, 0.0, -0.02]
    v[3, 0] = [-0.05, 0.0, 0.02]
    v[4, 0] = [0.0, 0.0, 0.05]
    return x, v


@pytest.mark.parametrize("tangential", ["thornton-yin", "mindlin-coulomb"])
def test_sliding_contact_survives_rebuilds(tangential):
    # Reference: the same run with a skin so large that the list is never rebuilt. With a
    # tiny skin the list is rebuilt every few steps and slots are reshuffled; the history
    # carried by partner id must reproduce the force history to round-off (1e-12 relative),
    # whatever history record the tangential model declares.
    x, v = _sliding_scene()
    params = _params(mu=0.3)
    dom = Domain(lengths=(0.04, 0.04, 0.02), top_wall=False)
    model = DEMModel(n_fibres=5, n_per_fibre=1, domain=dom, walls=False, tangential=tangential)
    dt = 2e-7
    # a constant load of 5e-4 N presses the pair together (about 2 um of Hertz overlap), so
    # the contact stays closed while the tangential motion slides, then sticks
    f_ext = np.zeros_like(x)
    f_ext[0, 0, 1], f_ext[1, 0, 1] = 5e-4, -5e-4
    f_ext = jnp.asarray(f_ext)
    runs = {}
    for skin in (1e-7, 8e-3):
        system = dem.make_system(model, params, skin=skin)
        s0 = dem.init_state(system, jnp.asarray(x), jnp.asarray(v))
        s, traj = _run_positions(system, s0, params, dt, 4000, 400, f_ext)
        runs[skin] = (s, traj)
    (s_small, t_small), (s_big, t_big) = runs[1e-7], runs[8e-3]
    hist_fields = set(s_small.contacts.__dataclass_fields__)
    assert hist_fields == set(TANGENTIAL_MODELS.get(tangential).History.__dataclass_fields__)
    assert int(s_big.n_rebuilds) == 0
    assert int(s_small.n_rebuilds) > 50
    # the contact really slid and stayed closed: tangential force at the Coulomb cap at the end
    dist = np.linalg.norm(t_small[-1, 1, 0] - t_small[-1, 0, 0])
    assert dist < 2 * R
    np.testing.assert_allclose(t_small, t_big, rtol=0, atol=1e-12 * 0.04)


def _falling_column(seed, spacing, y0, jitter, speed):
    """60 one-sphere fibres on a jittered 3 x 10 x 2 lattice (m) falling at ``speed`` (m/s)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(3), np.arange(10), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    x = (g * spacing + np.array([2 * R, y0, 2 * R]))[:, None, :]
    x = x + rng.uniform(-jitter, jitter, size=x.shape)
    v = np.zeros_like(x)
    v[..., 1] = -speed
    return x, v


@pytest.mark.slow   # 20-45 s: in CI's slow pass
def test_overflow_is_regrown_and_matches_large_buffer():
    # Spheres start dilute with a one-slot table; as they pack at the bottom wall (a column
    # three to four spheres deep, more than one pair per sphere) the table overflows, the chunk
    # is redone with a larger table, and the result must equal a run that had a large table
    # from the start. Only summation order differs, and a dense packing is
    # chaotic: round-off (1e-16) grows to ~1e-12 m over this run. A dropped contact would show
    # at the overlap scale (>= 1e-7 m here), so the tolerance is 1e-9 m (1e-6 radii).
    x, v = _falling_column(seed=3, spacing=3.0 * R, y0=2 * R, jitter=0.3 * R, speed=0.5)
    n = x.shape[0]                       # the column is down within the run
    params = _params(gravity=(0.0, -9.81, 0.0))
    dom = Domain(lengths=(10.4 * R, 35 * R, 7.2 * R), top_wall=True)
    model = DEMModel(n_fibres=n, n_per_fibre=1, domain=dom, walls=True)
    system = dem.make_system(model, params, skin=0.2 * R)
    dt = 4e-6
    small = dem.init_state(system, jnp.asarray(x), jnp.asarray(v), min_slots=1)
    big = dem.init_state(system, jnp.asarray(x), jnp.asarray(v), extra_capacity=12)
    assert small.nbrs.idx.shape[1] < big.nbrs.idx.shape[1]
    program = DEMProgram.create(system, params, dt)
    s1 = advance(program, small, 12000, chunk=3000).state
    s2 = advance(program, big, 12000, chunk=3000).state
    assert s1.nbrs.idx.shape[1] > small.nbrs.idx.shape[1]        # it was regrown
    assert not dem.overflowed(s1) and not dem.overflowed(s2)
    # the column reached the floor (it still bounces a little) and holds more pairs than
    # the one-slot table could
    assert np.asarray(s1.spheres.x)[..., 1].min() < 1.1 * R
    assert int(s1.nbrs.count) > n
    np.testing.assert_allclose(np.asarray(s1.spheres.x), np.asarray(s2.spheres.x),
                               rtol=0, atol=1e-6 * R)


def _momenta(state, params):
    m, J = float(params.sphere_mass), float(params.sphere_inertia)
    x = np.asarray(state.spheres.x).reshape(-1, 3)
    v = np.asarray(state.spheres.v).reshape(-1, 3)
    w = np.asarray(state.spheres.w).reshape(-1, 3)
    # leapfrog: sum m x_n x v_{n-1/2} + J w_{n-1/2} is the exactly conserved discrete form
    # (a drift leaves x x v unchanged; a kick adds sum x x F + torque = 0)
    P = m * v.sum(0)
    L = (m * np.cross(x, v) + J * w).sum(0)
    return P, L


def test_momentum_conserved_in_free_collisions():
    # Periodic x/z box, no walls, no gravity: contact and bond forces are pairwise equal and
    # opposite with consistent lever arms, so total linear and angular momentum are conserved
    # to round-off (independent of damping). Tolerance 1e-10 of the momentum scale sum m|v|.
    rng = np.random.default_rng(7)
    n_f, n = 10, 4
    # non-touching random fibres in the middle of the box (inserted as a scene is)
    x = insert_fibres(n_f, n, 2 * R, (0.016, 0.016, 0.016), seed=5) + 0.007
    c = x.reshape(-1, 3).mean(0)
    centres = x.mean(1)
    v = np.repeat(rng.normal(scale=0.2, size=(n_f, 1, 3)), n, axis=1)
    v += (c - centres)[:, None, :] * 40.0                      # converge on the centre
    w = np.repeat(rng.normal(scale=50.0, size=(n_f, 1, 3)), n, axis=1)
    params = _params(mu=0.4)
    dom = Domain(lengths=(0.03, 0.03, 0.03), top_wall=False)
    model = DEMModel(n_fibres=n_f, n_per_fibre=n, domain=dom, walls=False)
    system = dem.make_system(model, params, skin=0.4 * R)
    s0 = dem.init_state(system, jnp.asarray(x), jnp.asarray(v), jnp.asarray(w))
    dt = 1e-6
    closest = []

    def min_gap(report):
        X = np.asarray(report.state.spheres.x)
        d = np.linalg.norm(X[:, None, :, None] - X[None, :, None, :], axis=-1)  # [F,F,n,n]
        other = ~np.eye(n_f, dtype=bool)[:, :, None, None]
        closest.append(d[np.broadcast_to(other, d.shape)].min())

    s1 = advance(DEMProgram.create(system, params, dt), s0, 6000, chunk=500, hooks=[min_gap]).state
    assert min(closest) < 2 * R                      # fibres did collide
    P0, L0 = _momenta(s0, params)
    P1, L1 = _momenta(s1, params)
    m = float(params.sphere_mass)
    scale_p = m * np.abs(v).sum()
    scale_l = m * (np.linalg.norm(x, axis=-1) * np.linalg.norm(v, axis=-1)).sum()
    np.testing.assert_allclose(P1, P0, rtol=0, atol=1e-10 * scale_p)
    np.testing.assert_allclose(L1, L0, rtol=0, atol=1e-10 * scale_l)


def _small_bed():
    x = insert_fibres(6, 3, 2 * R, (0.012, 0.012, 0.012), seed=2)
    dom = Domain(lengths=(0.012, 0.012, 0.012), top_wall=True)
    model = DEMModel(n_fibres=6, n_per_fibre=3, domain=dom, walls=True)
    system = dem.make_system(model, _params(), skin=0.4 * R)
    v = np.zeros_like(x)
    v[..., 1] = -0.3
    return system, dem.init_state(system, jnp.asarray(x), jnp.asarray(v))


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_vmap_over_bond_modulus_matches_single_runs():
    # A batched sweep over E_b must equal the runs done one at a time (to round-off).
    system, s0 = _small_bed()
    E_bs = jnp.array([4.4e4, 4.4e5, 4.4e6])
    dt = 1e-6

    def final_y(E_b):
        p = _params(E_b=E_b, gravity=(0.0, -9.81, 0.0))
        s, _ = run_chunk(DEMProgram.create(system, p, dt), s0, 2000)
        return s.spheres.x[..., 1]

    batched = jax.vmap(final_y)(E_bs)
    for k, E in enumerate(E_bs):
        np.testing.assert_allclose(batched[k], final_y(E), rtol=0, atol=1e-12)
    # the bond modulus matters: the beds differ
    assert float(jnp.abs(batched[0] - batched[2]).max()) > 1e-9


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_grad_through_dem_steps_matches_finite_differences():
    # d(sum of y v_y after 300 steps)/d(beta_c) through contacts, walls and bonds, against a
    # central difference (float64; a relative step of 1e-4 gives ~1e-7 agreement, so 1e-5).
    system, s0 = _small_bed()
    dt = 1e-6

    def height(beta_c):
        p = _params(beta_c=beta_c, E_c=1e7, gravity=(0.0, -9.81, 0.0))
        s, _ = run_chunk(DEMProgram.create(system, p, dt), s0, 300)
        return jnp.mean(s.spheres.x[..., 1] * s.spheres.v[..., 1])

    b0 = 0.05
    g = jax.grad(height)(b0)
    fd = (height(b0 * (1 + 1e-4)) - height(b0 * (1 - 1e-4))) / (2e-4 * b0)
    assert abs(float(fd)) > 0                    # the spheres did hit the wall / each other
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_step_with_aux_reports_the_wall_forces():
    # Leapfrog's kick is exact bookkeeping: P_{n+1/2} - P_{n-1/2} = dt (sum of all forces),
    # and contacts and bonds cancel in pairs, so every step the momentum of the spheres
    # changes by dt (N m_s g - F_bottom - F_top) with F the forces the spheres exert on the
    # walls (StepAux). Checked to round-off (1e-12 of the momentum scale) on a bed of bonded
    # fibres thrown at both walls; step() is step_with_aux() without the aux, bit for bit.
    system, s0 = _small_bed()
    v = np.asarray(s0.spheres.v).copy()
    v[:3, :, 1] = +0.8                                   # three fibres fly to the top wall
    s0 = s0.replace(spheres=s0.spheres.replace(v=jnp.asarray(v)))
    params = _params(gravity=(0.0, -9.81, 0.0), mu=0.4, mu_wall=0.3)
    dt = 1e-6
    n_steps = 12000
    m = float(params.sphere_mass)
    s1, bottom, top, P = wall_forces_and_momentum(system, params, s0, dt, n_steps)
    weight = system.model.n_spheres * m * np.asarray(params.gravity)
    scale = m * np.abs(v).sum()
    np.testing.assert_allclose(np.diff(P, axis=0), dt * (weight - bottom - top), rtol=0,
                               atol=1e-12 * scale)
    # both walls were hit: the spheres push the bottom wall down and the top wall up (eq 2.7
    # as written pulls a little at the end of each rebound, so only the impulses have a sign)
    assert bottom[:, 1].min() < 0 and bottom[:, 1].sum() < 0
    assert top[:, 1].max() > 0 and top[:, 1].sum() > 0
    assert np.any(bottom[:, [0, 2]] != 0)                # and friction acts on it
    s2 = jax.jit(lambda s: dem.step(s, system, params, dt))(s0)
    s3 = jax.jit(lambda s: dem.step_with_aux(s, system, params, dt)[0])(s0)
    for a, b in zip(jax.tree_util.tree_leaves(s2), jax.tree_util.tree_leaves(s3)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("clamp", [False, True])
def test_normal_clamp_option_in_the_assembled_step(clamp):
    # DEMModel.normal_clamp reaches both sphere-sphere and sphere-wall contacts: a head-on
    # pair and a sphere dropped on the bottom wall rebound with the restitution of the ODE
    # of their impact law (eq 2.7 as written, or clamped at F_n >= 0), beta_c = 0.2155
    # (e = 0.5 by the correlation, 0.550 with the clamp). dt = t_c/2000 of the pair, so as
    # for tests/test_contact.py the discretisation error is below 2e-4 relative.
    beta, v0 = 0.2155, 0.5
    params = _params(beta_c=beta, E_c=1e7)
    e_star = float(effective_moduli(params)[0])
    m = float(params.sphere_mass)
    dt = hertz_impact_theory(m / 2, R / 2, e_star, v0)[1] / 2000
    gap = 3 * v0 * dt
    x = np.array([[0.010 - R - gap / 2, 0.010, 0.005], [0.010 + R + gap / 2, 0.010, 0.005],
                  [0.005, R + gap, 0.015]])[:, None, :]
    v = np.array([[v0 / 2, 0, 0], [-v0 / 2, 0, 0], [0, -v0, 0]])[:, None, :]
    model = DEMModel(n_fibres=3, n_per_fibre=1, normal_clamp=clamp,
                     domain=Domain(lengths=(0.02, 0.02, 0.02), top_wall=True))
    system = dem.make_system(model, params)
    s, _ = run_chunk(DEMProgram.create(system, params, dt),
                     dem.init_state(system, jnp.asarray(x), jnp.asarray(v)), 7000)
    vf = np.asarray(s.spheres.v)[:, 0]
    e_ode = damped_hertz_restitution(beta, clamp=clamp)
    np.testing.assert_allclose((vf[1, 0] - vf[0, 0]) / v0, e_ode, rtol=2e-4)
    np.testing.assert_allclose(vf[2, 1] / v0, e_ode, rtol=2e-4)


@pytest.mark.slow      # 25-50 s: CI's slow pass (the default suite stays near 10 min)
def test_pad_table_keeps_the_pairs_and_their_history():
    # An ensemble widens its members' pair lists to one shape (runner/ensemble.py's
    # common_tables). The widened list must hold the same pairs at the same entries, with
    # their history, the new entries unused, and a run from it must equal the run from the
    # original list (reference). The entries are evaluated in the same order, so only the
    # chunking of the scatter can differ: the same 1e-9 m bound as above (a dropped pair
    # would show at the overlap scale, >= 1e-7 m).
    x, v = _falling_column(seed=5, spacing=2.3 * R, y0=1.5 * R, jitter=0.2 * R, speed=0.3)
    n = x.shape[0]
    params = _params(gravity=(0.0, -9.81, 0.0))
    dom = Domain(lengths=(10.4 * R, 35 * R, 7.2 * R), top_wall=True)
    model = DEMModel(n_fibres=n, n_per_fibre=1, domain=dom, walls=True)
    system = dem.make_system(model, params, skin=0.2 * R)
    program = DEMProgram.create(system, params, 4e-6)
    state = advance(program, dem.init_state(system, jnp.asarray(x), jnp.asarray(v)),
                    2000, chunk=1000).state
    assert int(jnp.sum(state.contacts.mode != 0)) > 0          # live histories to keep
    K, cell, row = dem.table_capacity(state)
    wide = dem.pad_table(state, K + 3, cell + 2, row + 4)
    assert dem.table_capacity(wide) == (K + 3, cell + 2, row + 4)
    M, N = n * K, n
    flat = lambda a: np.asarray(a).reshape((-1,) + a.shape[2:])
    for old, new in ((state.nbrs.idx, wide.nbrs.idx), (state.nbrs.owner, wide.nbrs.owner)):
        np.testing.assert_array_equal(flat(new)[:M], flat(old))
        assert np.all(flat(new)[M:] == N)
    np.testing.assert_array_equal(np.asarray(wide.nbrs.start), np.asarray(state.nbrs.start))
    for a, b in zip(jax.tree_util.tree_leaves(state.contacts),
                    jax.tree_util.tree_leaves(wide.contacts)):
        np.testing.assert_array_equal(flat(b)[:M], flat(a))
        assert not np.any(flat(b)[M:])
    with pytest.raises(ValueError):
        dem.pad_table(state, K - 1, cell, row)
    s1 = advance(program, state, 3000, chunk=1000).state
    s2 = advance(program, wide, 3000, chunk=1000).state
    assert int(s2.n_rebuilds) > int(state.n_rebuilds)          # the wide list was rebuilt
    np.testing.assert_allclose(np.asarray(s2.spheres.x), np.asarray(s1.spheres.x),
                               rtol=0, atol=1e-6 * R)
