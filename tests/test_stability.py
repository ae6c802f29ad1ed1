"""Stability at the extremes (issue 9; the map is docs/accuracy.md, "Stability at the extremes").

Each test drives one extreme setting and compares it with an independent reference:

* the moduli at their ends (E_b 4.4e2 ... 4.4e9 Pa, E_c 4.4e5 ... 4.4e9 Pa) at the largest step
  allowed, 0.5 of the critical one: the total energy of a closed, undamped, frictionless box
  (kinetic + gravitational + bond + Hertz elastic) is conserved, and with damping and friction
  the momentum changes by exactly dt (weight - wall forces) each step;
* one Hertz impact at 0.5 of the Rayleigh step against the restitution of eq 2.7's correlation;
* float32 against float64 over long closed-box runs (energy drift per second);
* a scene that straddles the periodic seams against the same scene shifted inside the box;
* the drag laws at vanishing slip (Re -> 0) against their Stokes limits, in both precisions;
* the mapping's porosity floor: what is still exchanged exactly and what is not (the clipped
  volume times the gradient, to round-off);
* a coupled bed from still gas (U = 0: the hydrostatic buoyancy) to 3 U_mf and a blow-out
  velocity that pins the bed against the top wall: finite, and the spheres' momentum balance of
  every gas step closes to round-off.

float64 (conftest.py) unless a test says float32.
"""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from _drivers import batch_params, normal_impact_states, simulate, wall_forces_and_momentum
from fibrejax import config, set_precision
from fibrejax.cfd import GasParams, Grid
from fibrejax.cfd.projection import initial_gas_state
from fibrejax.coupling.drag import DRAG_LAWS, terminal_velocity, uniform_bed_pressure_gradient
from fibrejax.coupling.exchange import bed_geometry, gas_exchange, gas_pressure_gradient
from fibrejax.coupling.mapping import face_control_volumes, solid_fraction_faces, sphere_volume
from fibrejax.coupling.step import coupled_step_with_aux, init_coupled
from fibrejax.coupling.system import make_coupled_system
from fibrejax.coupling.timestep import choose_gas_time_step, two_clocks
from fibrejax.cfd.projection import viscous_term
from fibrejax.dem import system as dem
from fibrejax.dem.contact import effective_moduli
from fibrejax.dem.timestep import (choose_time_step, critical_time_step, hertz_contact_time,
                                   rayleigh_time_step)
from fibrejax.errors import ConfigError
from fibrejax.dem.params import DEMModel, DEMParams, Domain
from fibrejax.runner import DEMProgram, SaveAt, advance
from fibrejax.scene.fibres import insert_fibres

R = 1.0e-3                      # sphere radius (m)
BOX = (0.012, 0.012, 0.012)     # closed box: periodic x, z; walls at y = 0 and y = Ly
RHO_G, MU_G, G = 1.204, 1.81e-5, 9.81


# ---------------------------------------------------------------------------------------------
# the total energy of a DEM state, with the Hertz elastic energy of every contact
# ---------------------------------------------------------------------------------------------
def hertz_energy(x_flat, params, model):
    """Elastic energy of the Hertz contacts (J): sum (8/15) E* sqrt(R*) delta^(5/2) over the
    overlapping sphere pairs (R* = r/2; the pairs the DEM computes: not the bonded neighbours
    of a fibre, no pair of one rigid fibre) and sphere-wall contacts (R* = r), the integral of
    F_n = 4/3 E* sqrt(R*) delta^(3/2). All pairs by brute force (a test scene is small)."""
    e_star, _ = effective_moduli(params)
    r = params.radius
    Lx, Ly, Lz = model.domain.lengths
    N, n = x_flat.shape[0], model.n_per_fibre
    d = x_flat[None, :, :] - x_flat[:, None, :]
    d = jnp.stack([d[..., 0] - Lx * jnp.round(d[..., 0] / Lx), d[..., 1],
                   d[..., 2] - Lz * jnp.round(d[..., 2] / Lz)], -1)
    dist = jnp.sqrt(jnp.sum(d * d, -1) + jnp.eye(N, dtype=x_flat.dtype))
    i = jnp.arange(N)
    same = (i[:, None] // n) == (i[None, :] // n)
    bonded = same & (jnp.abs(i[:, None] % n - i[None, :] % n) == 1)
    counted = (i[:, None] < i[None, :]) & ~bonded & ~(same & model.rigid)
    delta = jnp.where(counted, jnp.maximum(2.0 * r - dist, 0.0), 0.0)
    y = x_flat[:, 1]
    walls = jnp.maximum(jnp.stack([r - y, y + r - Ly]), 0.0) if model.walls else jnp.zeros(1)
    c = 8.0 / 15.0 * e_star
    return c * jnp.sqrt(0.5 * r) * jnp.sum(delta ** 2.5) + c * jnp.sqrt(r) * jnp.sum(walls ** 2.5)


def total_energy(state, aux, program):
    """Observer: (total mechanical energy, its Hertz part) (J)."""
    s = program.dem_state(state)
    e = dem.energies(s, program.dem_system, program.dem_params)
    h = hertz_energy(s.spheres.x.reshape(-1, 3), program.dem_params, program.dem_system.model)
    return jnp.stack([e["kinetic_translational"] + e["kinetic_rotational"] + e["potential"]
                      + e["bond_elastic"] + h, h])


def _colliding_box(fibre_model="bonded", speed=1.0):
    """Four 3-sphere fibres in the closed box, each 0.1 r from a partner or a wall and moving
    into it at ``speed`` (m/s): a crossing pair in the middle (head-on in y, one fibre also
    spinning), one fibre falling onto the floor, one rising into the top wall, both tilted so
    that the impacts also bend and turn the fibres. Uniform fibre velocities (rigid motions)."""
    Lx, Ly, Lz = BOX
    k = (np.arange(3) - 1.0) * 2 * R
    c = np.array([Lx / 2, Ly / 2, Lz / 2])
    gap = 0.1 * R
    x = np.stack([
        c + np.stack([k, 0 * k, 0 * k], -1),                                   # along x
        c + np.stack([0.3 * R + 0 * k, 2 * R + gap + 0 * k, k], -1),           # along z, above
        np.stack([2.5 * R + 0.98 * k, R + gap + 0.2 * (k - k[0]), 0.003 + 0 * k], -1),  # floor
        np.stack([0.006 + 0 * k, Ly - R - gap - 0.2 * (k - k[0]), 0.009 + 0.98 * k], -1),  # top
    ])
    v = np.zeros_like(x)
    v[0, :, 1], v[1, :, 1], v[2, :, 1], v[3, :, 1] = speed / 2, -speed / 2, -speed, speed
    v[:, :, 0] += 0.1 * speed
    model = DEMModel(n_fibres=4, n_per_fibre=3, domain=Domain(lengths=BOX, top_wall=True),
                     fibre_model=fibre_model)
    return model, x, v, np.zeros_like(x)


def _closed_box(n_fibres=6, n=3, seed=2, speed=0.6, fibre_model="bonded"):
    """Fibres inserted by the scene builder (non-touching), converging on the box centre at
    up to ``speed`` (m/s) plus a random part, bonded fibres also spinning."""
    x = insert_fibres(n_fibres, n, 2 * R, BOX, seed=seed)
    rng = np.random.default_rng(seed)
    centres = x.mean(1)
    v = (np.array(BOX) / 2 - centres) / 0.006 * speed + rng.normal(scale=0.3 * speed,
                                                                    size=centres.shape)
    v = np.repeat(v[:, None, :], n, axis=1)
    w = np.zeros_like(v) if fibre_model == "rigid" else np.repeat(
        rng.normal(scale=200.0, size=(n_fibres, 1, 3)), n, axis=1)
    model = DEMModel(n_fibres=n_fibres, n_per_fibre=n, domain=Domain(lengths=BOX, top_wall=True),
                     fibre_model=fibre_model)
    return model, x, v, w


def _energy_run(model, x, v, w, params, dt, n_steps, chunk=2000, every=10):
    """Total energy every ``every`` steps over n_steps (whole chunks: one compilation serves
    every dt). Returns (times (s), energies [T, 2] (J), final state)."""
    system = dem.make_system(model, params)
    s0 = dem.init_state(system, x, v, w, params=params)
    program = DEMProgram.create(system, params, dt)
    res = advance(program, s0, n_steps, chunk=chunk, save=SaveAt.of(every, energy=total_energy))
    e0 = np.asarray(jax.jit(lambda s: total_energy(s, None, program))(s0))
    E = np.concatenate([e0[None], np.asarray(res.records["energy"], float)])
    t = np.arange(E.shape[0]) * every * dt
    return t, E, res.state


def _drift(t, E):
    """(largest |E - E0| / E0, the drift |mean of the last 10 % - mean of the first 10 %| / E0
    divided by the time between them (1/s))."""
    e = E[:, 0] / E[0, 0]
    k = max(1, len(e) // 10)
    return float(np.abs(e - 1).max()), float(abs(e[-k:].mean() - e[:k].mean())
                                             / (t[-k:].mean() - t[:k].mean()))


ELASTIC = dict(beta_c=0.0, beta_b=0.0, mu=0.0, mu_wall=0.0)
SLOW = pytest.mark.slow
CORNERS = [pytest.param(4.4e2, 4.4e5, id="Eb4.4e2-Ec4.4e5", marks=SLOW),
           pytest.param(4.4e2, 4.4e9, id="Eb4.4e2-Ec4.4e9", marks=SLOW),
           pytest.param(4.4e9, 4.4e5, id="Eb4.4e9-Ec4.4e5", marks=SLOW),
           pytest.param(4.4e9, 4.4e9, id="Eb4.4e9-Ec4.4e9", marks=SLOW),
           pytest.param(None, 4.4e9, id="rigid-Ec4.4e9", marks=SLOW)]


@pytest.mark.parametrize("E_b,E_c", CORNERS)   # 10-40 s each
def test_moduli_at_their_ends_at_half_the_critical_step_conserve_energy(E_b, E_c):
    # Reference: energy conservation. A closed box (walls in y, periodic x and z) with no
    # damping and no friction, with gravity, at dt = 0.5 dt_crit (the largest step the config
    # accepts; eq 3.1 or Rayleigh, whichever is smaller), 2000 steps: sphere-sphere and both
    # wall impacts at 1 m/s that also bend, twist and spin the fibres. Leapfrog keeps the
    # energy within an O((w dt)^2) band and has no secular drift; an unstable step instead
    # grows it exponentially (by 1e3 within 4000 steps at 1.1 x eq 3.1,
    # tests/test_timestep.py). Bound: 10 % of the energy at any time. The soft corners are the
    # widest: an impact of E_c = 4.4e5 contacts at 1 m/s lasts 4 steps at 0.5 dt_R and its
    # restitution errs by 3e-2 (test_impact_restitution_at_half_the_rayleigh_step), i.e. up
    # to 7 % of the colliding fibres' energy; measured 4e-4 (E_b 4.4e9, E_c 4.4e5) to 4.9e-2
    # (E_b 4.4e2, E_c 4.4e5).
    rigid = E_b is None
    model, x, v, w = _colliding_box(fibre_model="rigid" if rigid else "bonded")
    params = DEMParams.create(radius=R, E_c=E_c, E_b=E_b or 4.4e9, **ELASTIC)
    dt = choose_time_step(params, model.has_bonds, fraction=0.5)
    t, E, s = _energy_run(model, x, v, w, params, dt, 2000)
    dev, drift = _drift(t, E)
    hertz = E[:, 1].max() / E[0, 0]
    print(f"\nE_b={E_b} E_c={E_c}: dt={dt:.3g} s, 2000 steps ({1e3 * t[-1]:.3g} ms), "
          f"max |E/E0 - 1| = {dev:.2e}, drift {drift:.2e}/s, largest Hertz share {hertz:.3f}")
    assert np.isfinite(E).all()
    assert hertz > 1e-2                       # the fibres did collide
    assert dev < 0.10


@SLOW   # ~25 s each
@pytest.mark.parametrize("E_b,E_c", [(4.4e2, 4.4e9), (4.4e9, 4.4e5)])
def test_damped_extremes_keep_the_momentum_budget(E_b, E_c):
    # With the paper's damping and friction at the moduli's ends and 0.5 dt_crit: no NaN, and
    # every step the spheres' momentum changes by exactly dt (N m_s g - F_bottom - F_top)
    # (contacts and bonds cancel in pairs), to round-off: 1e-12 of the momentum scale.
    model, x, v, w = _colliding_box()
    params = DEMParams.create(radius=R, E_c=E_c, E_b=E_b)
    system = dem.make_system(model, params)
    s0 = dem.init_state(system, x, v, w)
    dt = choose_time_step(params, True, fraction=0.5)
    n_steps = 2000
    m = float(params.sphere_mass)
    s1, bottom, top, P = wall_forces_and_momentum(system, params, s0, dt, n_steps)
    walls = bottom + top
    assert not dem.overflowed(s1)
    dem.check_finite(s1, n_steps)
    weight = model.n_spheres * m * np.asarray(params.gravity)
    scale = m * np.abs(v).sum()
    np.testing.assert_allclose(np.diff(P, axis=0), dt * (weight - np.asarray(walls)), rtol=0,
                               atol=1e-12 * scale)
    assert np.abs(np.asarray(walls)).max() > 0          # the walls were hit



# ---------------------------------------------------------------------------------------------
# one impact at the largest step: the restitution of eq 2.7
# ---------------------------------------------------------------------------------------------
def test_impact_restitution_at_half_the_rayleigh_step():
    # Reference: eq 2.7's damping gives exactly the restitution of the correlation
    # beta_c = -ln e / sqrt(pi^2 + ln^2 e) (tests/test_contact.py, at t_c/2000). At 0.5 of the
    # Rayleigh step a contact lasts only 2 (E_c 4.4e5, 5 m/s) to 16 steps (E_c 4.4e9,
    # 0.1 m/s); the restitution error is then set by the step, not by the law. Bounds: 1e-2 at the
    # paper's E_c = 4.4e9 (e = 0.95 within 1 %), and the second-order bound below at any E_c.
    beta = 1.63e-2
    e_ref = math.exp(-math.pi * beta / math.sqrt(1 - beta ** 2))
    Es, speeds, fracs = [4.4e5, 4.4e9], [0.1, 1.0, 5.0], [0.4, 0.5]
    cases = [(E, v, f) for E in Es for v in speeds for f in fracs]
    E_c = [c[0] for c in cases]
    params = batch_params(len(cases), per_run={"E_c": E_c}, radius=R, beta_c=beta, mu=0.0,
                          gravity=(0.0, 0.0, 0.0))
    dts = np.array([f * rayleigh_time_step(R, 500.0, E, 0.3) for E, _, f in cases])
    v = np.array([c[1] for c in cases])
    x0, v0, w0 = normal_impact_states("pair", v, dts, R)
    out = simulate(params, x0, v0, w0, dts, kind="pair", model="thornton-yin", n_steps=200)
    e_num = (np.asarray(out["v"])[:, 1, 0] - np.asarray(out["v"])[:, 0, 0]) / v
    steps_in_contact = (np.asarray(out["delta"]) > 0).sum(1)
    err = np.abs(e_num - e_ref)
    for (E, s, f), n_c, e in zip(cases, steps_in_contact, err):
        print(f"E_c={E:.1e} v={s} fraction={f}: {n_c} steps in contact, |e - e_ref| = {e:.2e}")
    assert (np.asarray(out["delta"])[:, -1] <= 0).all()        # every impact is over
    # second order: the error falls like (dt / t_c)^2, i.e. like 1 / n_c^2 with n_c the steps in
    # contact (measured n_c^2 |e - e_ref| = 0.1-0.6); bound 1 / n_c^2
    assert np.all(err * steps_in_contact ** 2 < 1.0)
    paper = np.array([c[0] == 4.4e9 for c in cases])
    assert err[paper].max() < 1e-2               # the paper's modulus: within 1 % up to 5 m/s



def test_contact_time_step_rule_resolves_fast_soft_impacts():
    # Reference: Hertz's duration of an elastic head-on impact of two equal spheres,
    # t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5), and the restitution of eq 2.7's correlation. With
    # `dem.impact_speed` = v and `dem.contact_steps` = 20 the step is capped at t_c(v) / 20,
    # so the impact the stability limit resolves with 2 steps (E_c 4.4e5 at 5 m/s: the test
    # above) lasts ~20. Bounds: the elastic impact's measured duration within 1.5 steps of
    # t_c / dt (a step's worth from counting whole steps in contact, plus the start and end
    # inside a step); the damped restitution within 1 / n_c^2 = 2.5e-3 (the second-order bound
    # of the test above), which the 0.5 dt_R step misses by 30x at 5 m/s.
    cases = [(E, v) for E in (4.4e5, 4.4e9) for v in (1.0, 5.0)]
    for beta, check in ((0.0, "duration"), (1.63e-2, "restitution")):
        params = batch_params(len(cases), per_run={"E_c": [E for E, _ in cases]}, radius=R,
                              beta_c=beta, mu=0.0, gravity=(0.0, 0.0, 0.0))
        dts, t_cs = [], []
        for E, v in cases:
            p = DEMParams.create(radius=R, rho=500.0, E_c=E, E_b=E, nu_c=0.3)
            dt = choose_time_step(p, False, fraction=0.5, impact_speed=v, contact_steps=20)
            assert dt <= 0.5 * critical_time_step(p, False)
            dts.append(dt)
            t_cs.append(hertz_contact_time(R, 500.0, E, 0.3, v))
        dts, t_cs = np.array(dts), np.array(t_cs)
        v = np.array([c[1] for c in cases])
        x0, v0, w0 = normal_impact_states("pair", v, dts, R)
        out = simulate(params, x0, v0, w0, dts, kind="pair", model="thornton-yin", n_steps=120)
        n_c = (np.asarray(out["delta"]) > 0).sum(1)
        assert (np.asarray(out["delta"])[:, -1] <= 0).all()
        if check == "duration":
            print("steps in contact", n_c, "t_c / dt", t_cs / dts)
            np.testing.assert_allclose(n_c, t_cs / dts, rtol=0, atol=1.5)
        else:
            e_ref = math.exp(-math.pi * beta / math.sqrt(1 - beta ** 2))
            e_num = (np.asarray(out["v"])[:, 1, 0] - np.asarray(out["v"])[:, 0, 0]) / v
            print("steps in contact", n_c, "|e - e_ref|", np.abs(e_num - e_ref))
            assert np.all(np.abs(e_num - e_ref) < 2.5e-3)

# ---------------------------------------------------------------------------------------------
# float32 long runs
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def _restore_float64():
    yield
    set_precision("float64")


def _closed_box_drift(precision, E, fraction, n_steps):
    set_precision(precision)
    model, x, v, w = _closed_box()
    params = DEMParams.create(radius=R, E_c=E, E_b=E, **ELASTIC)
    dt = choose_time_step(params, True, fraction=fraction)
    t, Es, s = _energy_run(model, x, v, w, params, dt, n_steps, chunk=5000, every=50)
    assert s.spheres.x.dtype == (jnp.float32 if precision == "float32" else jnp.float64)
    return dt, _drift(t, Es)


@pytest.mark.slow   # ~1.5 min: two runs of 1e4 steps
def test_float32_long_run_energy_drift_of_a_closed_box(_restore_float64):
    # Reference: energy conservation of the closed undamped, frictionless box with gravity
    # (the scene builder's six 3-sphere fibres converging at up to 0.6 m/s, E_c = E_b = 4.4e5)
    # over 1e4 steps at 0.4 dt_crit (0.22 s, every fibre hits others and the walls several
    # times), in float64 and in float32. Drift: mean energy of the last tenth minus the first,
    # per second of simulated time. Bounds: both within the 10 % band of the soft impacts
    # (see above) and a drift below 2e-2 of the energy per second, so that an undamped bed
    # loses or gains < 5 % over a run of the quickstart's length (2.4 s; a damped bed dissipates
    # 1 - e^2 = 10 % per impact). Measured: float64 4.4e-2 and 6.1e-3/s, float32 4.3e-2 and
    # 4.2e-3/s: at these moduli the impacts' discretisation, not float32 round-off, sets the
    # drift (the trajectories part chaotically, so only the statistics compare).
    out = {p: _closed_box_drift(p, 4.4e5, 0.4, 10000) for p in ("float64", "float32")}
    for p, (dt, (dev, drift)) in out.items():
        print(f"\n{p}: dt = {dt:.3g} s, max |E/E0 - 1| = {dev:.2e}, drift {drift:.2e} per s")
    for p in out:
        assert out[p][1][0] < 0.10 and out[p][1][1] < 2e-2, p


# ---------------------------------------------------------------------------------------------
# a scene straddling the periodic seams against the same scene shifted inside
# ---------------------------------------------------------------------------------------------
SEAM_BOX = (0.024, 0.012, 0.024)


def _seam_scene():
    """Five 4-sphere fibres (unwrapped positions): A along x across the seam x = 0, B beyond
    A's end on the far side of the seam moving into it, C along z across the seam z = 0
    falling onto the bottom wall, D along x across the seam x = Lx (positions > Lx) rising
    into the top wall, E inside as a bystander. Uniform velocities (rigid motions)."""
    Lx, Ly, Lz = SEAM_BOX
    k = (np.arange(4) - 1.5) * 2 * R
    along_x = lambda x0, y, z: np.stack([x0 + k, np.full(4, y), np.full(4, z)], -1)
    along_z = lambda x, y, z0: np.stack([np.full(4, x), np.full(4, y), z0 + k], -1)
    x = np.stack([along_x(0.0, 0.004, 0.006), along_z(Lx - 5.2 * R, 0.004, 0.006),
                  along_z(0.006, 1.3 * R, 0.0), along_x(Lx, Ly - 1.3 * R, 0.003),
                  along_x(0.006, 0.008, 0.015)])
    v = np.zeros_like(x)
    v[0, :, 0], v[1, :, 0] = -0.2, 0.5
    v[2, :, 1], v[3, :, 1] = -0.3, 0.3
    v[4, :, :] = [0.1, -0.1, 0.2]
    return x, v


def _shift_inside(x, shift):
    """x + shift, each fibre then moved by whole periods so that its centre is in the box."""
    L = np.array(SEAM_BOX)
    y = x + shift
    c = y.mean(1)
    per = np.where([True, False, True], np.floor(c / L), 0.0)
    return y - (per * L)[:, None, :], shift - per * L          # positions, per-fibre shift


@SLOW   # 40-80 s each (two runs of 1000 steps and their compilation)
@pytest.mark.parametrize("fibre_model", ["bonded", "rigid"])
def test_fibres_straddling_the_periodic_seams_equal_their_shifted_copy(fibre_model):
    # Reference: the same scene shifted by (Lx/2, 0, Lz/2), where no fibre crosses a seam.
    # Contacts (across the seams and with both walls), bonds and the pair list must give the
    # same motion: positions to 1e-12 m (the shift changes the round-off of the positions,
    # ~1e-18 m, and contacts amplify it: measured 1.7e-15 m; a missed contact, a wrong image or
    # a bond pulled across the box would show at the overlap scale, >= 1e-7 m here).
    x, v = _seam_scene()
    shifted, per_fibre = _shift_inside(x, np.array([SEAM_BOX[0] / 2, 0.0, SEAM_BOX[2] / 2]))
    L = np.array(SEAM_BOX)
    assert ((x[..., [0, 2]] < 0) | (x[..., [0, 2]] > L[[0, 2]])).any()      # the seams are crossed
    assert ((shifted[..., [0, 2]] > R) & (shifted[..., [0, 2]] < L[[0, 2]] - R)).all()
    params = DEMParams.create(radius=R, E_c=4.4e6, E_b=4.4e6)
    model = DEMModel(n_fibres=5, n_per_fibre=4, domain=Domain(lengths=SEAM_BOX, top_wall=True),
                     fibre_model=fibre_model)
    system = dem.make_system(model, params)
    dt = choose_time_step(params, model.has_bonds)
    program = DEMProgram.create(system, params, dt)
    save = SaveAt.of(5, x=lambda s, a, p: s.spheres.x)
    runs = []
    for pos in (x, shifted):
        s0 = dem.init_state(system, pos, v, params=params)
        runs.append(advance(program, s0, 1000, chunk=1000, save=save))
    a, b = runs
    xa, xb = np.asarray(a.records["x"]), np.asarray(b.records["x"])
    # the seams were crossed in contact: A-B closer than 2 r (minimum image), C on the floor,
    # D at the top wall, in the straddling run
    d = xa[:, 0, :, None, :] - xa[:, 1, None, :, :]
    d[..., [0, 2]] -= L[[0, 2]] * np.round(d[..., [0, 2]] / L[[0, 2]])
    assert np.linalg.norm(d, axis=-1).min() < 2 * R
    assert xa[:, 2, :, 1].min() < R and xa[:, 3, :, 1].max() > L[1] - R
    print(f"\n{fibre_model}: largest position difference from the shifted copy "
          f"{np.abs(xb - per_fibre[None, :, None, :] - xa).max():.2e} m")
    np.testing.assert_allclose(xb - per_fibre[None, :, None, :], xa, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(b.state.spheres.v), np.asarray(a.state.spheres.v),
                               rtol=0, atol=1e-7)
    if fibre_model == "bonded":
        for la, lb in zip(jax.tree_util.tree_leaves(a.state.bonds),
                          jax.tree_util.tree_leaves(b.state.bonds)):
            la, lb = np.asarray(la), np.asarray(lb)
            np.testing.assert_allclose(lb, la, rtol=0, atol=1e-6 * max(np.abs(la).max(), 1e-30))


# ---------------------------------------------------------------------------------------------
# Re -> 0
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("name", ["di_felice", "gidaspow"])
def test_drag_at_vanishing_reynolds_number_is_finite_continuous_and_stokes(name, dtype):
    # References: Stokes drag 3 pi mu d (u - v) of one sphere (eps = 1) and the leading
    # corrections of each law. At eps = 1 Di Felice's C_D = (c0 + c1/sqrt(Re))^2 gives
    # C_s(0) = (pi/8) c1^2 mu d, i.e. c1^2/24 = 0.96 of Stokes, approached as
    # (1 + (c0/c1) sqrt(Re))^2; Wen-Yu (Gidaspow at eps = 1) is Stokes exactly at Re = 0,
    # approached as 1 + 0.15 Re^0.687. Slip from 1e-12 m/s (Re ~1e-10) to 1 m/s and exactly
    # 0: finite, positive, within 8 ulp (plus the correction) of the limit, in float32
    # arrays as in float64. Bed porosity 0.45: C_s(Re -> 0) tends to its Re = 0 value too.
    dt = jnp.dtype(dtype)
    law = DRAG_LAWS.get(name)
    p = jax.tree_util.tree_map(lambda a: a.astype(dt), law.default_params())
    d = 2.184e-3
    speeds = np.concatenate([[0.0], 10.0 ** np.arange(-12.0, 0.5, 0.5)])
    slip = jnp.asarray(np.stack([0 * speeds, speeds, 0 * speeds], -1), dt)
    ulp = float(jnp.finfo(dt).eps)
    stokes = 3 * math.pi * MU_G * d
    re = RHO_G * d * speeds / MU_G
    for eps in (1.0, 0.45):
        c = np.asarray(law.coefficient(p, slip, jnp.asarray(eps, dt), jnp.asarray(d, dt),
                                       jnp.asarray(RHO_G, dt), jnp.asarray(MU_G, dt)))
        assert c.dtype == dt and np.isfinite(c).all() and (c > 0).all()
        rel = c / c[0] - 1
        if name == "di_felice":
            corr = (1 + 0.63 / 4.8 * np.sqrt(re * eps)) ** 2 - 1
        else:
            corr = 0.15 * (re * eps) ** 0.687 if eps >= 0.8 else 1.75 * re * eps / (
                150 * (1 - eps))
        small = re < 1e-2
        assert np.all(np.abs(rel[small]) <= 1.5 * corr[small] + 8 * ulp), rel[small]
        if eps == 1.0:
            ratio = 4.8 ** 2 / 24 if name == "di_felice" else 1.0
            assert c[0] / stokes == pytest.approx(ratio, rel=8 * ulp)
    # the force's Jacobian at zero slip is finite in this precision (implicit drag, gradients)
    f = lambda s: law.coefficient(p, s, jnp.asarray(0.45, dt), jnp.asarray(d, dt),
                                  jnp.asarray(RHO_G, dt), jnp.asarray(MU_G, dt)) * s
    assert np.isfinite(np.asarray(jax.jacfwd(f)(jnp.zeros(3, dt)))).all()


# ---------------------------------------------------------------------------------------------
# the porosity floor
# ---------------------------------------------------------------------------------------------
def test_porosity_floor_reached_in_an_exchange():
    # 40 spheres piled into one cell (solid fraction ~2) beside 20 scattered ones, in gas
    # flowing up at 0.5 m/s: one full exchange (mapping, implicit drag, gas step, eq 2.13).
    # References: (1) the floor is exactly eps_min where reached and every field stays
    # finite; (2) the drag is still exchanged to round-off (1e-12 of the total force); (3) the
    # pressure/viscous split is not: the spheres feel V_s (div tau - grad p) of their full
    # volume while the gas gives (1 - eps_f) of each face, and the difference is exactly the
    # clipped volume sum_f V_f (phi_f - (1 - eps_f)) (div tau - grad p)_f (to round-off). That
    # is the documented momentum leak where the floor acts (docs/accuracy.md).
    L = (0.024, 0.020, 0.016)
    grid = Grid((6, 5, 4), L)
    r = 0.9e-3
    rng = np.random.default_rng(0)
    scattered = rng.uniform((2 * r, 2 * r, 2 * r), (L[0] - 2 * r, L[1] - 2 * r, L[2] - 2 * r),
                            size=(20, 3))
    pile = np.array([0.010, 0.006, 0.008]) + rng.uniform(-3e-4, 3e-4, size=(40, 3))
    x = jnp.asarray(np.concatenate([scattered, pile]))
    N = x.shape[0]
    model = DEMModel(n_fibres=N, n_per_fibre=1, domain=Domain(lengths=L, top_wall=True))
    params = DEMParams.create(radius=r)
    csys = make_coupled_system(dem.make_system(model, params), grid)
    gp = GasParams.create(U_in=0.5)
    dfp = DRAG_LAWS.get("di_felice").default_params()
    geom = bed_geometry(x, r, grid, eps_min=csys.eps_min)
    bc = csys.gas_bc(gp)
    gas0 = initial_gas_state(grid, gp, geom.eps_f, bc=bc)
    dt_gas = choose_gas_time_step(grid, gp, 2.0, r, 500.0, cfl=0.5)
    v = jnp.zeros_like(x)
    gas, ex = gas_exchange(gas0, geom.eps_c, geom, v, r, gp, dfp, dt_gas, csys)
    assert float(geom.eps_c.min()) == csys.eps_min
    assert float(ex.eps_s.min()) >= csys.eps_min
    for a in (gas.u, gas.v, gas.w, gas.p, ex.force, ex.coefficient):
        assert np.isfinite(np.asarray(a)).all()
    vols = face_control_volumes(grid)
    F = np.asarray(ex.force)
    scale = np.abs(F).sum()
    phi = solid_fraction_faces(x, r, grid)
    g_f = [t - p for t, p in zip(viscous_term(gas, grid, gp, bc),
                                 gas_pressure_gradient(gas, grid, bc))]
    leak = 0.0
    for a in range(3):
        gas_drag = float(jnp.sum(vols[a] * ex.beta_face[a] * (gas.velocity[a] - ex.vs_face[a])))
        assert gas_drag == pytest.approx(float(ex.drag[:, a].sum()), abs=1e-12 * scale)
        split = float(jnp.sum(vols[a] * (1 - ex.eps_f[a]) * g_f[a]))
        clipped = float(jnp.sum(vols[a] * (phi[a] - (1 - ex.eps_f[a])) * g_f[a]))
        spheres = float((ex.force[:, a] - ex.drag[:, a]).sum())
        assert split + clipped == pytest.approx(spheres, abs=1e-12 * scale)
        leak = max(leak, abs(clipped) / scale)
    print(f"\nfloor reached: min eps_c = {float(geom.eps_c.min())}, momentum not exchanged "
          f"(clipped volume x gradient) = {leak:.2e} of sum |F|")
    assert leak > 1e-6                          # the floor did act on the split


# ---------------------------------------------------------------------------------------------
# U from 0 to 3 U_mf and a blow-out velocity that pins the bed at the top wall
# ---------------------------------------------------------------------------------------------
D_BED = 2e-3
BED_BOX = (0.016, 0.032, 0.016)


def _u_mf(eps=0.45, rho_s=500.0):
    """U_mf of a uniform bed of porosity eps by Di Felice: -dp/dy = (1 - eps)(rho_s - rho_g) g."""
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()
    w = (1 - eps) * (rho_s - RHO_G) * G
    return brentq(lambda U: float(uniform_bed_pressure_gradient(law, p, U, eps, D_BED, RHO_G,
                                                                MU_G)) - w, 1e-4, 20.0)


@pytest.fixture(scope="module")
def gas_bed():
    """24 spheres (d = 2 mm) inserted in the lower half of a 16 x 32 x 16 mm box, cells of 4 d;
    one compiled coupled run (gas step and DEM sub-steps fixed for the largest U)."""
    U_t = float(terminal_velocity(D_BED, 500.0, RHO_G, MU_G, G))
    U_max = 2.0 * U_t
    grid = Grid((2, 4, 2), BED_BOX)
    model = DEMModel(n_fibres=24, n_per_fibre=1, domain=Domain(lengths=BED_BOX, top_wall=True))
    params = DEMParams.create(radius=D_BED / 2, E_c=4.4e6)
    system = dem.make_system(model, params)
    x = insert_fibres(24, 1, D_BED, BED_BOX, insert_height=0.5 * BED_BOX[1], seed=3)
    gp0 = GasParams.create(U_in=U_max)
    dt_gas, n_sub = two_clocks(choose_gas_time_step(grid, gp0, U_max / 0.4, D_BED / 2, 500.0,
                                                    cfl=0.5), choose_time_step(params, False))
    csys = make_coupled_system(system, grid, n_sub=n_sub)
    dfp = DRAG_LAWS.get("di_felice").default_params()
    n_steps = int(math.ceil(0.06 / dt_gas))
    m = float(params.sphere_mass)

    @jax.jit
    def run(state, gp):
        def one(s, _):
            new, aux = coupled_step_with_aux(s, csys, params, gp, dfp, dt_gas)
            P0, P1 = (m * jnp.sum(q.dem.spheres.v, (0, 1)) for q in (s, new))
            given = dt_gas * (jnp.sum(s.gas_force, (0, 1)) - aux.dem.bottom_wall_force
                              - aux.dem.top_wall_force)
            return new, (P1 - P0, given, aux.dem.top_wall_force[1],
                         jnp.max(new.dem.spheres.x[..., 1]), jnp.min(new.dem.spheres.x[..., 1]))
        return jax.lax.scan(one, state, None, length=n_steps)

    def go(U):
        gp = GasParams.create(U_in=U)
        s0 = init_coupled(dem.init_state(system, x), csys, params, gp, dfp)
        s1, rec = run(s0, gp)
        return s0, s1, [np.asarray(a) for a in rec]

    return dict(go=go, m=m, params=params, U_t=U_t, U_mf=_u_mf(), dt_gas=dt_gas, csys=csys,
                n=model.n_spheres, n_steps=n_steps)


@SLOW   # one compiled coupled run, ~1 min for the three
@pytest.mark.parametrize("which", ["still", "3umf", "blowout"])
def test_gas_velocity_from_zero_to_blow_out(gas_bed, which):
    # References: the spheres' momentum balance of each gas step, P(t+dt) - P(t) =
    # dt_gas (N m_s g + sum F_gas - mean wall forces), to round-off (1e-12 of the momentum
    # scale) at every U; for still gas (U = 0) the initial gas force on each resting sphere is
    # its buoyancy rho_g V_s g (hydrostatic pressure, no flow: 1e-9); at 2 U_t (the terminal
    # velocity) the whole bed is blown up against the top wall within 0.06 s and pushes it (a
    # job flags such a velocity:
    # tests/test_jobs.py::test_a_bed_blown_to_the_outlet_is_reported).
    B = gas_bed
    U = {"still": 0.0, "3umf": 3.0 * B["U_mf"], "blowout": 2.0 * B["U_t"]}[which]
    s0, s1, (dP, given, top, y_max, y_min) = B["go"](U)
    for a in (s1.gas.u, s1.gas.v, s1.gas.w, s1.gas.p, s1.dem.spheres.x, s1.dem.spheres.v):
        assert np.isfinite(np.asarray(a)).all()
    m, n = B["m"], B["n"]
    weight = n * m * np.asarray(B["params"].gravity)
    scale = B["dt_gas"] * (np.abs(weight).sum() + np.abs(np.asarray(s1.gas_force)).sum()) + \
        m * np.abs(np.asarray(s1.dem.spheres.v)).sum()
    np.testing.assert_allclose(dP, given + B["dt_gas"] * weight, rtol=0, atol=1e-12 * scale)
    print(f"\nU = {U:.3g} m/s (U_mf {B['U_mf']:.3g}, U_t {B['U_t']:.3g}): y range at the end "
          f"{1e3 * y_min[-1]:.1f}-{1e3 * y_max[-1]:.1f} mm, top wall load {top[-20:].mean():.3g} N")
    if which == "still":
        buoy = RHO_G * float(sphere_volume(D_BED / 2)) * G
        np.testing.assert_allclose(np.asarray(s0.gas_force)[..., 1], buoy, rtol=1e-9)
        np.testing.assert_allclose(np.asarray(s0.gas_force)[..., [0, 2]], 0.0, atol=1e-9 * buoy)
    if which == "blowout":
        Ly = BED_BOX[1]
        assert y_max.max() > Ly - D_BED / 2                  # spheres reached the top wall
        assert top.max() > 0                                 # and pushed it
        assert y_min[-1] > 0.5 * Ly                          # the whole bed is blown up
    if which == "still":
        assert y_max.max() < BED_BOX[1] - D_BED              # the bed stays below the top


def test_zero_velocity_and_step_above_half_are_refused_by_the_config():
    # U = 0 is the deposition (the job's still-gas stage), not a sweep point: protocol
    # velocities must be > 0; a DEM step above 0.5 dt_crit is refused (one line naming the key,
    # exit status 2 from the command line: tests/test_cli.py).
    import os
    quick = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                         "configs", "quickstart.toml")
    with pytest.raises(ConfigError, match=r"^protocol\.velocities: "):
        config.load(quick, ["protocol.velocities=[0.0, 0.5]"])
    with pytest.raises(ConfigError, match=r"^dem\.dt_fraction: .*0\.5"):
        config.load(quick, ["dem.dt_fraction=0.51"])
    p = DEMParams.create(radius=R, E_b=4.4e2, E_c=4.4e9)
    crit = critical_time_step(p, True)
    assert choose_time_step(p, True, fraction=0.5) == pytest.approx(0.5 * crit)
