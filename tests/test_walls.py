"""Physics tests of the sphere-wall contacts (fibrejax.dem.walls).

A wall is a flat of the fibres' material: Hertz with R* = r and the sphere mass as
m*, the same Mindlin-Deresiewicz / Thornton-Yin tangential law, friction mu_wall.
Seed-paper sizes (r = 1.092 mm, rho 500, E_c = 4.4 GPa, nu_c = 0.3, mu = 0.485).
References: Hertz's impact solution, ODEs solved by diffrax and scipy, the rigid-body impulse
solution of a sliding impact (Chung & Ooi 2011, test 6 style).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from _drivers import (batch_params, crossing_times, damped_hertz_restitution,
                      hertz_impact_theory, normal_impact_states, peak, simulate)
from fibrejax.dem.walls import empty_wall_history, wall_forces
from fibrejax.dem.params import DEMParams
from fibrejax.registry import UnknownName

R_S, RHO, E_C, NU, MU = 1.092e-3, 500.0, 4.4e9, 0.3, 0.485
M_S = RHO * 4.0 / 3.0 * math.pi * R_S ** 3
J_S = 0.4 * M_S * R_S ** 2
E_STAR = E_C / (2.0 * (1.0 - NU ** 2))
G_STAR = E_C / (2.0 * (1.0 + NU)) / (2.0 * (2.0 - NU))
NPER, N_STEPS = 2000, 3000      # dt = t_c / 2000; the run covers the whole impact
NO_G = (0.0, 0.0, 0.0)


def t_contact(v):
    return hertz_impact_theory(M_S, R_S, E_STAR, v)[1]


# ----------------------------------------------------------------------------
# normal impacts on the bottom wall
# ----------------------------------------------------------------------------
SPEEDS = [0.5, 2.0, 5.0]


@pytest.fixture(scope="module")
def wall_impacts():
    # runs: elastic at 3 speeds; beta_c = 0.0163 at 3 speeds; fibre-mass scaling pair
    betas = [0.0] * 3 + [1.63e-2] * 3 + [1.63e-2, 2 * 1.63e-2]
    speeds = SPEEDS * 2 + [1.0, 1.0]
    fibre = [M_S] * 6 + [4.0 * M_S, M_S]
    dts = np.array([t_contact(v) / NPER for v in speeds])
    prm = batch_params(len(betas), per_run=dict(beta_c=betas), radius=R_S, rho=RHO, E_c=E_C,
                       nu_c=NU, mu=MU, gravity=NO_G)
    x0, v0, w0 = normal_impact_states("wall", speeds, dts, R_S)
    out = simulate(prm, x0, v0, w0, jnp.asarray(dts), fibre_mass=jnp.asarray(fibre),
                   kind="wall", model="thornton-yin", n_steps=N_STEPS)
    e = np.asarray(out["v"])[:, 0, 1] / np.asarray(speeds)
    return dict(dts=dts, e=e, delta=np.asarray(out["delta"]), force=np.asarray(out["force"]))


def test_hertz_elastic_impact_on_wall(wall_impacts):
    """beta_c = 0: overlap and contact time of a sphere on a flat (R* = r, m* = m)."""
    d = wall_impacts
    for i, v in enumerate(SPEEDS):
        d_max, t_c = hertz_impact_theory(M_S, R_S, E_STAR, v)
        t_in, t_out = crossing_times(d["delta"][i], d["dts"][i])
        # leapfrog O((dt/t_c)^2) (measured 1.1e-7); an R* = r/2 slip would be off by 13%
        assert peak(d["delta"][i]) == pytest.approx(d_max, rel=1e-5)
        assert t_out - t_in == pytest.approx(t_c, rel=1e-5)     # measured 1.3e-7
        assert d["e"][i] == pytest.approx(1.0, abs=1e-8)          # energy conserved
    # the wall pushes up only (elastic runs; damped by eq 2.7 as written it pulls a little
    # at the end of the rebound, tests/test_contact.py)
    assert np.all(d["force"][:3, :, 1] >= 0.0)


def test_restitution_on_wall(wall_impacts):
    """beta_c = 0.0163: e from the ODE of eq 2.7 and 0.95 from the paper's correlation."""
    e = wall_impacts["e"][3:6]
    np.testing.assert_allclose(e, damped_hertz_restitution(1.63e-2), rtol=2e-4)  # as for pairs
    # eq 2.7 as written gives the correlation's 0.9500746 exactly; the leapfrog run at
    # dt = t_c/2000 is within 1e-5 of it (as for pairs, measured 2.3e-6)
    np.testing.assert_allclose(e, math.exp(-math.pi * 1.63e-2 / math.sqrt(1 - 1.63e-2 ** 2)),
                               atol=1e-5)
    np.testing.assert_allclose(e, 0.95, atol=1e-4)     # the paper's rounded value
    assert np.ptp(e) < 1e-6                            # speed independent


def test_wall_damping_uses_fibre_mass(wall_impacts):
    """Eq 2.7 uses m_f*, the fibre mass: with m_f = 4 m_s the damping equals that of
    beta_c doubled with m_f = m_s (sqrt(4) = 2), while the inertia is the sphere's."""
    e = wall_impacts["e"]
    assert e[6] == pytest.approx(e[7], rel=1e-12)          # the same equations, rounding
    assert e[6] == pytest.approx(damped_hertz_restitution(2 * 1.63e-2), rel=2e-4)
    assert e[6] < e[4] - 0.03                              # and it does damp more


def test_top_wall_impact_and_switch():
    """A sphere rising into y = Ly rebounds like on the bottom wall; with top_wall=False
    it passes through."""
    v, ly = 1.0, 0.01
    dt = t_contact(v) / NPER
    x0 = jnp.array([[[0.0, ly - R_S - 3 * v * dt, 0.0]]] * 2)
    v0 = jnp.array([[[0.0, v, 0.0]]] * 2)
    prm = batch_params(2, radius=R_S, rho=RHO, E_c=E_C, nu_c=NU, mu=MU, beta_c=0.0, gravity=NO_G)
    d_max, t_c = hertz_impact_theory(M_S, R_S, E_STAR, v)
    out = simulate(prm, x0, v0, jnp.zeros_like(x0), jnp.full(2, dt), Ly=ly, kind="wall",
                   model="thornton-yin", n_steps=N_STEPS, top_wall=True)
    np.testing.assert_allclose(np.asarray(out["v"])[:, 0, 1], -v, rtol=1e-8)
    delta = np.asarray(out["delta"][0])
    assert peak(delta) == pytest.approx(d_max, rel=1e-5)
    t_in, t_out = crossing_times(delta, dt)
    assert t_out - t_in == pytest.approx(t_c, rel=1e-5)
    assert np.all(np.asarray(out["force"])[:, :, 1] <= 0.0)          # pushes down only
    out = simulate(prm, x0, v0, jnp.zeros_like(x0), jnp.full(2, dt), Ly=ly, kind="wall",
                   model="thornton-yin", n_steps=N_STEPS, top_wall=False)
    np.testing.assert_array_equal(np.asarray(out["v"])[:, 0, 1], v)


def test_wall_forces_vectorised_and_validated():
    """Several spheres at once: each feels only its own wall, torques are lever x F,
    the top slot stays empty without a top wall; bad shapes are refused."""
    prm = DEMParams.create(radius=R_S, gravity=NO_G)
    ly, d = 0.01, 1e-6
    x = jnp.array([[0.0, R_S - d, 0.0], [0.0, ly - R_S + d, 0.0], [0.0, 0.005, 0.0]])
    v = jnp.array([[0.1, -0.2, 0.0], [0.0, 0.2, 0.05], [1.0, 1.0, 1.0]])
    w = jnp.array([[0.0, 0.0, 3.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    hist = empty_wall_history(3)
    f_w, tq_w, h = wall_forces(x, v, w, R_S, M_S, hist, prm, ly, True, 1e-8, "thornton-yin")
    f_w, tq_w = np.asarray(f_w), np.asarray(tq_w)
    assert f_w.shape == tq_w.shape == (3, 2, 3)          # [sphere, wall (bottom, top), xyz]
    # each sphere feels only its own wall: the other wall's column is exactly 0
    np.testing.assert_array_equal(f_w[[0, 1], [1, 0]], 0.0)
    np.testing.assert_array_equal(tq_w[[0, 1], [1, 0]], 0.0)
    f, tq = f_w.sum(axis=1), tq_w.sum(axis=1)
    f_hertz = 4.0 / 3.0 * E_STAR * math.sqrt(R_S) * d ** 1.5
    assert f[0, 1] > f_hertz and f[1, 1] < -f_hertz      # + damping (approaching)
    np.testing.assert_array_equal(f[2], 0.0)
    np.testing.assert_array_equal(np.asarray(h.mode)[:, :], [[1, 0], [0, 1], [0, 0]])
    levers = np.array([[0.0, -(R_S - d / 2), 0.0], [0.0, R_S - d / 2, 0.0]])
    np.testing.assert_allclose(tq[:2], np.cross(levers, f[:2]), rtol=1e-12)
    f2, tq2, h2 = wall_forces(x, v, w, R_S, M_S, hist, prm, ly, False, 1e-8, "thornton-yin")
    f2 = np.asarray(f2)
    np.testing.assert_array_equal(f2[1], 0.0)
    np.testing.assert_array_equal(f2[:, 1], 0.0)               # no top wall: its column is 0
    np.testing.assert_allclose(f2[0].sum(axis=0), f[0], rtol=1e-14)
    assert np.all(np.asarray(h2.mode)[:, 1] == 0)
    with pytest.raises(ValueError, match="wall_hist"):
        wall_forces(x, v, w, R_S, M_S, empty_wall_history(2), prm, ly, True, 1e-8, "thornton-yin")
    with pytest.raises(UnknownName, match="tangential contact model 'linear'"):
        wall_forces(x, v, w, R_S, M_S, hist, prm, ly, True, 1e-8, "linear")
    with pytest.raises(ValueError, match="n_spheres"):
        empty_wall_history(-1)
    # reverse-mode through the wall forces is finite
    g = jax.grad(lambda e_c: jnp.sum(wall_forces(x, v, w, R_S, M_S, hist,
                                                 prm.replace(E_c=e_c), ly, True, 1e-8,
                                                 "thornton-yin")[0] ** 2))(prm.E_c)
    assert np.isfinite(float(g)) and float(g) > 0


# ----------------------------------------------------------------------------
# oblique impacts (Chung & Ooi 2011, test 6 style): v_n = 1 m/s, v_t = q v_n
# ----------------------------------------------------------------------------
V_N = 1.0
RATIOS = np.array([0.02, 0.1, 0.2, 0.7, 1.0, 1.5, 2.0, 3.0, 4.5, 6.0, 10.0])
SLIDING = RATIOS >= 4.5     # rigid-body gross sliding needs q > (7/2) mu (1 + e) = 3.3


def oblique(model, mu, beta, ratios=RATIOS):
    dt = t_contact(V_N) / NPER
    b = len(ratios)
    x0 = np.zeros((b, 1, 3))
    x0[:, 0, 1] = R_S + 3 * V_N * dt
    v0 = np.zeros((b, 1, 3))
    v0[:, 0, 1], v0[:, 0, 0] = -V_N, ratios * V_N
    prm = batch_params(b, radius=R_S, rho=RHO, E_c=E_C, nu_c=NU, mu=mu, beta_c=beta, gravity=NO_G)
    out = simulate(prm, jnp.asarray(x0), jnp.asarray(v0), jnp.zeros((b, 1, 3)), jnp.full(b, dt),
                   kind="wall", model=model, n_steps=N_STEPS)
    v, w = np.asarray(out["v"])[:, 0], np.asarray(out["w"])[:, 0]
    return dict(e=v[:, 1] / V_N, vt=v[:, 0], wz=w[:, 2], u=v[:, 0] + R_S * w[:, 2],
                d_max=np.asarray(out["delta"]).max(axis=1))


@pytest.fixture(scope="module", params=["thornton-yin", "mindlin-coulomb"])
def oblique_paper(request):
    return request.param, oblique(request.param, MU, 1.63e-2)


def test_oblique_gross_sliding_matches_rigid_body_impulse(oblique_paper):
    """Large v_t / v_n: sliding throughout, so dv_t = -mu (1 + e) v_n and
    w = 5 mu (1 + e) v_n / (2 r), with e measured in the same run."""
    _, o = oblique_paper
    e = o["e"][SLIDING]
    q = RATIOS[SLIDING]
    dv_rigid = -MU * (1.0 + e) * V_N
    w_rigid = -5.0 * MU * (1.0 + e) * V_N / (2.0 * R_S)     # back-spin about -z
    # the friction impulse is mu int F_n dt, the normal one int (F_n + F_dn) dt; they
    # differ by the dashpot impulse int c(delta) d delta, zero over the closed loop of
    # eq 2.7 as written (the overlap returns to 0), up to discretisation (measured
    # 2.6e-5; 2.9e-4 with the no-attraction clamp); tolerance 1e-3
    np.testing.assert_allclose(o["vt"][SLIDING] - q * V_N, dv_rigid, rtol=1e-3)
    # spin: the lever is r - delta/2, not r, so w is low by a fraction between 0 and
    # delta_max / (2 r) = 1.9e-3 (measured 1.75e-3)
    shortfall = 1.0 - o["wz"][SLIDING] / w_rigid
    assert np.all(shortfall > 0.0)
    assert np.all(shortfall < o["d_max"][SLIDING] / (2.0 * R_S) + 1e-4)


def test_oblique_partial_slip_regime(oblique_paper):
    """Below gross sliding, the friction impulse is less than the Coulomb value and the
    elastic tangential compliance makes the contact-point velocity reverse in the
    mid-range (Maw, Barber & Fawcett 1976; Thornton & Yin 1991), something a rigid
    Coulomb model (u_out >= 0) cannot do; at small angles the contact sticks and the
    contact-point velocity is only reduced."""
    _, o = oblique_paper
    e = o["e"]
    coulomb = MU * (1.0 + e) * V_N
    dv = o["vt"] - RATIOS * V_N
    # partial slip (q <= 2): friction impulse below the Coulomb value (measured 0.2% to 85%
    # of it); by q = 3 the impact already slides throughout (elastic theory slides
    # earlier than the rigid-body threshold 3.3 because of the compliance)
    stick = RATIOS <= 2.0
    assert np.all(np.abs(dv[stick]) < 0.9 * coulomb[stick])
    # |dv_t| grows monotonically with the impact angle up to the sliding value
    assert np.all(np.diff(np.abs(dv[RATIOS <= 3.0])) > 0.0)
    ratio = o["u"] / (RATIOS * V_N)
    mid = (RATIOS >= 1.5) & (RATIOS <= 2.0)
    assert np.all(ratio[mid] < -0.2)              # reversed (measured -0.34 .. -0.43)
    small = RATIOS <= 0.2
    # reduced, same sign (measured 0.48 .. 0.65 thornton-yin, 0.69 .. 0.80 mindlin-coulomb)
    assert np.all((ratio[small] > 0.3) & (ratio[small] < 1.0))
    # gross sliding: the contact point keeps sliding forwards, u_out = u_in - 7/2 |dv_t|
    assert np.all(ratio[RATIOS >= 4.5] > 0.0)


def no_slip_reference(q):
    """Hertz normal + Mindlin no-slip tangential impact on a flat, by ODE (DOP853).

    State (y, v_y, v_x, w_z, T): dT/dt = 8 G* a u with the contact-point velocity
    u = v_x + (r - delta/2) w_z, m dv_x/dt = -T, J dw_z/dt = -(r - delta/2) T.
    Returns u_out / u_in.
    """
    def rhs(_, s):
        y, vy, vx, wz, t = s
        d = max(R_S - y, 0.0)
        a = math.sqrt(R_S * d)
        lever = R_S - d / 2.0
        return [vy, 4.0 / 3.0 * E_STAR * a * d / M_S, -t / M_S, -lever * t / J_S,
                8.0 * G_STAR * a * (vx + lever * wz)]

    def leaves(_, s):
        return s[0] - R_S - 1e-13

    leaves.terminal, leaves.direction = True, 1
    sol = solve_ivp(rhs, [0.0, 1e-3], [R_S, -V_N, q * V_N, 0.0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-22, events=leaves, max_step=5e-8)
    _, _, vx, wz, _ = sol.y[:, -1]
    return (vx + R_S * wz) / (q * V_N)


@pytest.mark.parametrize("model", ["thornton-yin", "mindlin-coulomb"])
def test_oblique_small_angle_no_slip_limit(model):
    """With a large friction coefficient (no micro-slip, beta_c = 0) the rebound
    contact-point velocity equals that of the no-slip Hertz-Mindlin ODE."""
    qs = np.array([0.02, 0.1])
    o = oblique(model, 1e3, 0.0, ratios=qs)
    ref = np.array([no_slip_reference(q) for q in qs])
    # u_out = 0.952 u_in (the tangential oscillation nearly completes a cycle); the DEM
    # run at dt = t_c/2000 agrees to 5e-6 (the last, partial step releases a spring force
    # ~0.2 q N, which bounds the error by ~T dt / (m_t u_in) ~ 2e-3); tolerance 1e-4
    np.testing.assert_allclose(o["u"] / (qs * V_N), ref, atol=1e-4)
