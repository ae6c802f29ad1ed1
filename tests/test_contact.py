"""Physics tests of the sphere contact laws (fibrejax.dem.contact).

Sizes are the seed paper's (r = 1.092 mm, rho 500 kg/m^3, E_c = 4.4 GPa,
nu_c = 0.3, mu = 0.485). Every reference is independent of the code under test:
Hertz's closed-form impact, an ODE solved by scipy, the closed-form
Mindlin-Deresiewicz curves, rigid rotation, and central finite differences.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _drivers import (batch_params, crossing_times, damped_hertz_restitution, drive_contact,
                      hertz_impact_theory, normal_impact_states, peak, simulate)
from fibrejax.dem.contact import ContactLaw, contact_force, effective_moduli
from fibrejax.dem.tangential import TANGENTIAL_MODELS, empty_history
from fibrejax.registry import UnknownName
from fibrejax.dem.params import DEMParams

R_S, RHO, E_C, NU, MU = 1.092e-3, 500.0, 4.4e9, 0.3, 0.485
M_S = RHO * 4.0 / 3.0 * math.pi * R_S ** 3
E_STAR = E_C / (2.0 * (1.0 - NU ** 2))           # identical materials
G_STAR = E_C / (2.0 * (1.0 + NU)) / (2.0 * (2.0 - NU))
NPER = 2000      # steps per Hertz contact time: dt = t_c / 2000
N_STEPS = 3000   # covers approach (3 steps), contact (~2000) and separation


# ----------------------------------------------------------------------------
# 1-2. head-on impacts of two equal spheres, one batch of runs, one compilation
# ----------------------------------------------------------------------------
ELASTIC_SPEEDS = [0.5, 2.0, 5.0]
PAPER_SPEEDS = [0.2, 1.0, 5.0]
BETAS = [0.005, 0.0163, 0.05, 0.1, 0.2, 0.3]
SWEEP_SPEEDS = [0.2, 5.0]
# DEM (leapfrog, dt = t_c/2000) vs the ODE of the same impact law: the discretisation
# error, measured 4.9e-7 (beta = 0.005) to 5.1e-5 (beta = 0.3) absolute without the clamp,
# 1.0e-6 to 3.0e-5 with it; relative at most 1.4e-4 (unclamped, beta = 0.3).
RTOL_ODE = 2e-4
# eq 2.7 as written vs the paper's correlation, absolute: the same discretisation error
# (the ODE equals the correlation to 3e-13); 1e-4 is twice the largest measured, and
# below the gap the clamp opens at every beta of the sweep but the smallest (4.9e-5 at
# beta = 0.005, which the clamped test resolves against its own ODE).
ATOL_CORR = 1e-4


def _law(model, beta_c=0.0, e_star=E_STAR, g_star=G_STAR):
    """Hertz with the tangential ``model`` between two of the paper's spheres (friction MU)."""
    return ContactLaw.create(e_star, g_star, MU, beta_c, tangential=model)


def _pair_runs(runs, clamp):
    betas = np.array([b for b, _ in runs])
    speeds = np.array([v for _, v in runs])
    m_eff, r_eff = M_S / 2.0, R_S / 2.0
    t_c = np.array([hertz_impact_theory(m_eff, r_eff, E_STAR, v)[1] for v in speeds])
    dts = t_c / NPER
    prm = batch_params(len(runs), per_run=dict(beta_c=betas), radius=R_S, rho=RHO, E_c=E_C,
                       nu_c=NU, mu=MU, gravity=(0.0, 0.0, 0.0))
    x0, v0, w0 = normal_impact_states("pair", speeds, dts, R_S)
    out = simulate(prm, x0, v0, w0, jnp.asarray(dts), kind="pair", model="thornton-yin",
                   n_steps=N_STEPS, normal_clamp=clamp)
    v = np.asarray(out["v"])
    e = (v[:, 1, 0] - v[:, 0, 0]) / speeds      # separation / approach speed
    return dict(betas=betas, speeds=speeds, dts=dts, e=e, delta=np.asarray(out["delta"]),
                force=np.asarray(out["force"]))


@pytest.fixture(scope="module")
def pair_impacts():
    """Eq 2.7 as written (the default): elastic runs, the paper's beta_c, a beta sweep."""
    runs = ([(0.0, v) for v in ELASTIC_SPEEDS] + [(1.63e-2, v) for v in PAPER_SPEEDS]
            + [(b, v) for b in BETAS for v in SWEEP_SPEEDS])
    return _pair_runs(runs, clamp=False)


@pytest.fixture(scope="module")
def clamped_pair_impacts():
    """The same damped runs with the net normal force clamped at >= 0 (normal_clamp=True)."""
    runs = [(1.63e-2, v) for v in PAPER_SPEEDS] + [(b, v) for b in BETAS for v in SWEEP_SPEEDS]
    return _pair_runs(runs, clamp=True)


def correlation_restitution(beta):
    """The seed paper's beta = -ln e / sqrt(pi^2 + ln^2 e), solved for e."""
    return math.exp(-math.pi * beta / math.sqrt(1.0 - beta ** 2))


def test_hertz_elastic_impact_sphere_sphere(pair_impacts):
    """beta_c = 0: max overlap and contact time vs Hertz, e = 1 (energy conserved)."""
    d = pair_impacts
    for i, v in enumerate(ELASTIC_SPEEDS):
        d_max, t_c = hertz_impact_theory(M_S / 2.0, R_S / 2.0, E_STAR, v)
        t_in, t_out = crossing_times(d["delta"][i], d["dts"][i])
        # leapfrog error is O((dt/t_c)^2) with dt = t_c/2000 (measured 1.1e-7); 1e-5 leaves
        # margin and would catch any wrong factor in F_n, R* or E* (a 1% error in E* moves
        # delta_max by 0.4%).
        assert peak(d["delta"][i]) == pytest.approx(d_max, rel=1e-5)
        # crossing times linearly interpolated between steps (error O(dt^2) since
        # F ~ delta^(3/2) vanishes at touch); measured 1.3e-7, tolerance 1e-5
        assert t_out - t_in == pytest.approx(t_c, rel=1e-5)
        # symplectic scheme, conservative force: the rebound speed returns (measured 1e-11)
        assert d["e"][i] == pytest.approx(1.0, abs=1e-8)


def test_restitution_paper_value(pair_impacts):
    """beta_c = 1.63e-2 gives e = 0.95 (seed paper, section 3), at every speed."""
    d = pair_impacts
    e = d["e"][3:6]
    # eq 2.7 as written reproduces the correlation exactly (e = 0.9500746 at beta = 0.0163);
    # the DEM differs from it by its discretisation at dt = t_c/2000 (measured 2.3e-6, e =
    # 0.9500769); the paper's rounded 0.95 is 7.5e-5 away from the correlation
    np.testing.assert_allclose(e, 0.95, atol=1e-4)
    np.testing.assert_allclose(e, correlation_restitution(1.63e-2), atol=1e-5)
    # speed independence: dt scales with t_c, so the runs differ only by rounding (3e-8)
    assert np.ptp(e) < 1e-6


def test_restitution_vs_beta_and_speed(pair_impacts):
    """e(beta_c) of eq 2.7 as written: independent of speed, equal to an independent ODE
    solution of the damped Hertz impact, and equal to the linear-oscillator correlation
    for every beta_c (ds = delta^(1/4) dt, z = delta^(5/4) turn the impact into a linear
    oscillator of damping ratio beta_c)."""
    d = pair_impacts
    e = d["e"][6:].reshape(len(BETAS), len(SWEEP_SPEEDS))
    # speed independence (v from 0.2 to 5 m/s): dimensionless analysis says e = e(beta);
    # runs use dt = t_c/2000 so discretisation is alike (measured 5e-12); 1e-9 absolute
    np.testing.assert_allclose(e[:, 0], e[:, 1], atol=1e-9)
    for k, beta in enumerate(BETAS):
        e_ode = damped_hertz_restitution(beta)
        e_corr = correlation_restitution(beta)
        # the ODE (diffrax, rtol 1e-13) is the correlation: the change of variables is exact
        # (measured 3e-13)
        assert e_ode == pytest.approx(e_corr, abs=1e-10)
        # the DEM run vs both (see RTOL_ODE, ATOL_CORR)
        np.testing.assert_allclose(e[k], e_ode, rtol=RTOL_ODE)
        np.testing.assert_allclose(e[k], e_corr, atol=ATOL_CORR)


def test_clamped_restitution_matches_the_clamped_ode(clamped_pair_impacts, pair_impacts):
    """normal_clamp=True: the net normal force is never attractive, e(beta_c) equals the ODE
    of the clamped impact, and lies above the correlation (0.9506 at beta_c = 1.63e-2,
    where the paper asks 0.95)."""
    d = clamped_pair_impacts
    e_paper = d["e"][:3]
    e_ode = damped_hertz_restitution(1.63e-2, clamp=True)        # 0.9505797
    np.testing.assert_allclose(e_paper, e_ode, rtol=RTOL_ODE)
    np.testing.assert_allclose(e_paper, 0.95, atol=1e-3)    # the clamp's excess is 5.8e-4
    e = d["e"][3:].reshape(len(BETAS), len(SWEEP_SPEEDS))
    np.testing.assert_allclose(e[:, 0], e[:, 1], atol=1e-9)     # speed independent
    e_free = pair_impacts["e"][6:].reshape(len(BETAS), len(SWEEP_SPEEDS))
    for k, beta in enumerate(BETAS):
        e_ode = damped_hertz_restitution(beta, clamp=True)
        # the DEM run vs the clamped ODE (see RTOL_ODE)
        np.testing.assert_allclose(e[k], e_ode, rtol=RTOL_ODE)
        # the clamp raises e, as much as it does in the ODEs (4.9e-5 at beta = 0.005 to
        # 0.079 at 0.3; the DEM's discretisation errors partly cancel in the difference)
        gap = e_ode - damped_hertz_restitution(beta)
        np.testing.assert_allclose(e[k] - e_free[k], gap, rtol=0.1)
    # clamped: the normal force on sphere 0 (partner at +x, n = +x) never pulls, f_x <= 0,
    # and the clamp is really exercised: at beta = 0.3 some steps in contact carry 0
    fx = d["force"][..., 0]
    assert np.all(fx <= 0.0)
    k = 3 + 2 * BETAS.index(0.3)
    in_contact = d["delta"][k] > 0
    assert np.any(fx[k][in_contact] == 0.0)


def test_eq_2_7_as_written_turns_attractive_before_separation(pair_impacts):
    """Without the clamp the net normal force of a damped rebound pulls (f_x > 0 on sphere 0)
    in its last part, while the overlap is still positive, and only then; elastic runs
    never pull."""
    d = pair_impacts
    fx = d["force"][..., 0]
    assert np.all(fx[:3] <= 0.0)
    k = 6 + 2 * BETAS.index(0.3)
    in_contact = d["delta"][k] > 0
    pulling = in_contact & (fx[k] > 0.0)
    assert np.any(pulling)
    first, last = np.nonzero(in_contact)[0][[0, -1]]
    # pulling only after the maximum overlap: the rebound's end, never the approach
    assert np.nonzero(pulling)[0].min() > first + np.argmax(d["delta"][k][in_contact])
    assert np.all(fx[k][~in_contact] == 0.0)         # and nothing once apart


# ----------------------------------------------------------------------------
# 3. tangential force laws under prescribed kinematics (quasi-static, no damping)
# ----------------------------------------------------------------------------
R_EFF = R_S / 2.0
DELTA_N = 2e-6                                   # overlap (m) of the static tests
A = math.sqrt(R_EFF * DELTA_N)                   # contact radius
N_HERTZ = 4.0 / 3.0 * E_STAR * A * DELTA_N       # 0.213 N
MU_N = MU * N_HERTZ
K0 = 8.0 * G_STAR * A                            # Mindlin no-slip stiffness
D_STAR = 3.0 * MU * N_HERTZ / (16.0 * G_STAR * A)  # displacement to gross sliding (TY)
DT = 1e-8                                        # any value: v_rel = increment / dt


def md_loading(x, mu_n=MU_N, d_star=D_STAR):
    """Mindlin-Deresiewicz monotonic loading at constant N: mu N [1 - (1 - x/d*)^(3/2)]."""
    x = np.minimum(np.abs(x), d_star)
    return mu_n * (1.0 - (1.0 - x / d_star) ** 1.5)


def md_unloading(x, x_turn, t_turn):
    """Unloading from the turning point (x_turn, t_turn = T*): Masing's rule, the loading
    curve doubled in both axes: T = T* - 2 mu N [1 - (1 - (x_turn - x)/(2 d*))^(3/2)].
    Reloading from (x_turn, T**) is the mirror image."""
    return t_turn - 2.0 * md_loading((x_turn - x) / 2.0)


def run_path(path, model, delta=None, mu=MU):
    """Tangential force (aligned with the displacement) along a displacement path."""
    path = np.asarray(path, float)
    inc = np.zeros((len(path), 3))
    inc[:, 0] = np.diff(np.concatenate([[0.0], path]))
    delta = np.full(len(path), DELTA_N) if delta is None else np.asarray(delta, float)
    f, hist = drive_contact(jnp.asarray(delta), jnp.asarray(inc), R_EFF, 1e-6, E_STAR, G_STAR,
                            mu, 0.0, DT, model=model)
    return -np.asarray(f[:, 0]), np.asarray(f[:, 2]), hist


def segment(a, b, k):
    return np.linspace(a, b, k + 1)[1:]


K_SEG = 1000   # steps per d* of path; explicit first-order integration error ~ 0.17/K mu N



def test_cube_root_of_the_stick_ratio_matches_numpy():
    """theta = x^(1/3) of the Thornton-Yin law (exp/log and one Newton step, not XLA's
    slower cbrt): within 4 ulp of numpy's cbrt over [1e-12, 1] in float64, 0 at and
    below 1e-12, and its derivative 1 / (3 x^(2/3)) to 1e-12 (float64: 4 ulp is the
    exp/log's error after the Newton step; the derivative's is the same relative)."""
    from fibrejax.dem.vectors import safe_cbrt01
    x = np.concatenate([np.logspace(-11.99, 0, 3000),
                        np.random.default_rng(3).random(3000)])
    y = np.asarray(safe_cbrt01(jnp.asarray(x)))
    np.testing.assert_allclose(y, np.cbrt(x), rtol=4 * np.finfo(float).eps, atol=0)
    assert float(safe_cbrt01(jnp.asarray(1e-12))) == 0.0
    assert float(safe_cbrt01(jnp.asarray(0.0))) == 0.0
    grad = np.asarray(jax.vmap(jax.grad(safe_cbrt01))(jnp.asarray(x)))
    np.testing.assert_allclose(grad, 1.0 / (3.0 * np.cbrt(x) ** 2), rtol=1e-12)
    assert float(jax.grad(safe_cbrt01)(jnp.asarray(0.0))) == 0.0

def test_thornton_yin_loading_loop_and_sliding():
    """Virgin loading, unloading, reloading (closing the loop), gross sliding vs the
    closed-form Mindlin-Deresiewicz curves."""
    d1 = 0.7 * D_STAR
    legs = [segment(0.0, d1, K_SEG), segment(d1, -d1, 2 * K_SEG), segment(-d1, d1, 2 * K_SEG),
            segment(d1, 1.5 * D_STAR, K_SEG)]
    path = np.concatenate(legs)
    t, fz, _ = run_path(path, "thornton-yin")
    t_star = md_loading(d1)
    i1, i2, i3 = (sum(len(l) for l in legs[:j]) for j in (1, 2, 3))
    ref = np.concatenate([
        md_loading(legs[0]),
        md_unloading(legs[1], d1, t_star),                 # ends at -T* at -d1
        -md_unloading(-legs[2], d1, t_star),               # reload from T** = -T*, closes at T*
        md_loading(legs[3]),                               # Masing: back on the virgin curve
    ])
    err = np.abs(t - ref) / MU_N
    # measured 1.7e-4 (first-order explicit integration, error ~ 0.17/K_SEG); 5e-4 is tight
    # enough to see a wrong branch (the unloading curve differs from the loading one by
    # up to 0.5 mu N)
    assert err[:i1].max() < 5e-4
    assert err[i1:i2].max() < 5e-4
    assert err[i2:i3].max() < 5e-4
    assert err[i3:].max() < 5e-4
    # hysteresis: the closed loop dissipates W = closed integral of T dx > 0 (the reloading
    # branch lies above the unloading one); the analytic curves give the reference, the
    # trapezoid rule on the steps is second-order accurate (1e-3 is ample)
    loop = slice(i1 - 1, i3)
    w_sim = np.sum(0.5 * (t[loop][1:] + t[loop][:-1]) * np.diff(path[loop]))
    w_ref = np.sum(0.5 * (ref[loop][1:] + ref[loop][:-1]) * np.diff(path[loop]))
    assert w_ref > 0.05 * MU_N * d1
    assert w_sim == pytest.approx(w_ref, rel=1e-3)
    # gross sliding: exactly mu F_n once x > d*
    np.testing.assert_allclose(t[path > 1.01 * D_STAR], MU_N, rtol=1e-12)
    # the normal force is the Hertz force throughout (z: n points from i to j, so -F_n)
    np.testing.assert_allclose(fz, -N_HERTZ, rtol=1e-12)


def test_thornton_yin_unloading_past_mirror_rejoins_virgin_curve():
    """Unloading from T* past -T* continues on the virgin curve to -mu N (Masing)."""
    d1 = 0.5 * D_STAR
    legs = [segment(0.0, d1, K_SEG), segment(d1, -1.3 * D_STAR, 3 * K_SEG)]
    t, _, _ = run_path(np.concatenate(legs), "thornton-yin")
    x = legs[1]
    ref = np.where(x >= -d1, md_unloading(x, d1, md_loading(d1)), -md_loading(x))
    err = np.abs(t[K_SEG:] - ref) / MU_N
    assert err.max() < 5e-4   # same first-order integration error as above
    assert t[-1] == pytest.approx(-MU_N, rel=1e-12)


def test_mindlin_coulomb_linear_then_capped():
    """'mindlin-coulomb': T = 8 G* a x up to mu N, then sliding; elastic unloading."""
    x_slide = MU_N / K0
    legs = [segment(0.0, 2.0 * x_slide, K_SEG), segment(2.0 * x_slide, -x_slide, K_SEG)]
    t, _, _ = run_path(np.concatenate(legs), "mindlin-coulomb")
    x0, x1 = legs
    ref0 = np.minimum(K0 * x0, MU_N)
    ref1 = np.maximum(MU_N - K0 * (2.0 * x_slide - x1), -MU_N)   # unload from the slid state
    # the path is piecewise linear and so is the law: exact to rounding
    np.testing.assert_allclose(t, np.concatenate([ref0, ref1]), atol=1e-12 * MU_N)


def test_thornton_yin_varying_normal_force_matches_mindlin_deresiewicz():
    """Growing contact with a shrinking stick zone: exact solution by the Jaeger /
    Ciavarella superposition, T = mu [N(a) - N(c)], delta_t = mu E*/(4 G* R*) (a^2 - c^2)
    (c the stick radius, N(x) the Hertz force of contact radius x)."""
    a0 = A
    s = np.linspace(0.0, 0.9, 2 * K_SEG + 1)[1:]
    a, c = a0 * (1.0 + 0.5 * s), a0 * (1.0 - 0.7 * s)
    n_of = lambda x: 4.0 * E_STAR * x ** 3 / (3.0 * R_EFF)
    pre = np.linspace(0.0, DELTA_N, 51)[1:]          # normal loading first, no tangential motion
    delta = np.concatenate([pre, a ** 2 / R_EFF])
    path = np.concatenate([np.zeros(50), MU * E_STAR / (4.0 * G_STAR * R_EFF) * (a ** 2 - c ** 2)])
    t, fz, _ = run_path(path, "thornton-yin", delta=delta)
    np.testing.assert_allclose(t[:50], 0.0, atol=1e-18)   # pure normal loading: no T
    ref = MU * (n_of(a) - n_of(c))
    # first-order integration error (measured 5.9e-5 mu N_max at this resolution); a
    # model ignoring dN (T* updates, the mu dN term) is off by O(1e-1)
    assert np.max(np.abs(t[50:] - ref)) < 2e-4 * MU * n_of(a[-1])


def test_no_microslip_when_ratio_below_mu():
    """Mindlin-Deresiewicz: if dT < mu dN throughout, nothing slips and the no-slip
    stiffness 8 G* a applies, so proportional loading T = k N (k < mu) is reproduced."""
    k = 0.3
    a = A * np.linspace(1.0, 2.0, K_SEG + 1)[1:]
    n_hz = 4.0 * E_STAR * a ** 3 / (3.0 * R_EFF)
    d_n = np.diff(np.concatenate([[0.0], n_hz]))
    path = np.cumsum(k * d_n / (8.0 * G_STAR * a))
    for model in ("thornton-yin", "mindlin-coulomb"):
        t, _, _ = run_path(path, model, delta=a ** 2 / R_EFF)
        np.testing.assert_allclose(t, k * n_hz, rtol=1e-10)   # exact up to rounding


def test_decreasing_normal_force_reduces_cap_and_history_resets():
    """Sliding while the overlap falls: T = mu F_n(delta) every step; then the contact
    opens (history emptied) and a new contact starts from zero tangential force."""
    n_dec = 200
    d_dec = np.linspace(DELTA_N, 0.2 * DELTA_N, n_dec)
    delta = np.concatenate([np.full(K_SEG, DELTA_N), d_dec, [-1e-7], np.full(5, DELTA_N)])
    path = np.concatenate([np.linspace(0, 2 * D_STAR, K_SEG), 2 * D_STAR + 1e-9 * np.arange(1, n_dec + 1),
                           [0.0], np.zeros(5)])
    for model in ("thornton-yin", "mindlin-coulomb"):
        t, fz, hist = run_path(path, model, delta=delta)
        f_n = 4.0 / 3.0 * E_STAR * np.sqrt(R_EFF) * d_dec ** 1.5
        np.testing.assert_allclose(t[K_SEG:K_SEG + n_dec], MU * f_n, rtol=1e-12)
        k_open = K_SEG + n_dec
        assert t[k_open] == 0.0 and fz[k_open] == 0.0
        for leaf in jax.tree.leaves(jax.tree.map(lambda h: h[k_open], hist)):
            assert np.all(np.asarray(leaf) == 0)
        # re-contact without tangential motion: no tangential force at all
        np.testing.assert_array_equal(t[k_open + 1:], 0.0)


def test_model_registry_and_declared_histories():
    """Each registered model declares the history it carries (mindlin-coulomb only its
    spring force and contact flag); an unknown name is refused with the known ones."""
    assert TANGENTIAL_MODELS.names() == ("thornton-yin", "mindlin-coulomb")
    fields = {name: tuple(TANGENTIAL_MODELS.get(name).History.__dataclass_fields__)
              for name in TANGENTIAL_MODELS}
    assert fields["mindlin-coulomb"] == ("ft", "mode")
    assert fields["thornton-yin"] == ("ft", "direction", "fn", "t_star", "t_2star", "t_env",
                                      "mode")
    for name in TANGENTIAL_MODELS:
        h = empty_history(name, (4, 3))
        assert h.mode.dtype == jnp.int32 and h.mode.shape == (4, 3) and h.ft.shape == (4, 3, 3)
        assert all(np.all(np.asarray(leaf) == 0) for leaf in jax.tree.leaves(h))
    with pytest.raises(UnknownName, match="unknown tangential contact model 'hooke'; "
                                          "registered: thornton-yin, mindlin-coulomb"):
        ContactLaw.create(E_STAR, G_STAR, MU, 0.0, tangential="hooke")


# ----------------------------------------------------------------------------
# 4. a rigidly rotating contact carries its tangential force
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["thornton-yin", "mindlin-coulomb"])
def test_rotating_contact_keeps_tangential_force(model):
    """The contact normal turns by 90 degrees about an axis in the tangent plane (no
    relative motion at the contact point): |F_t| is kept, F_t stays in the tangent plane
    and turns with the contact."""
    n0 = jnp.array([0.0, 0.0, 1.0])
    hist = empty_history(model, ())
    for _ in range(20):      # build a tangential force with x and y parts, below the cap
        f, hist = contact_force(_law(model), n0, DELTA_N, jnp.array([1e-4, 5e-5, 0.0]), hist,
                                R_EFF, 1e-6, 1e-6)
    ft0 = np.asarray(hist.ft)
    assert 0.0 < np.linalg.norm(ft0) < MU_N

    n_rot = 900
    phis = np.linspace(0.0, np.pi / 2, n_rot + 1)[1:]
    normals = jnp.asarray(np.stack([np.sin(phis), np.zeros_like(phis), np.cos(phis)], -1))

    def step(h, n):
        f, h = contact_force(_law(model), n, DELTA_N, jnp.zeros(3), h, R_EFF, 1e-6, 1e-6)
        return h, (f, h.ft)

    _, (forces, fts) = jax.lax.scan(step, hist, normals)
    fts, normals = np.asarray(fts), np.asarray(normals)
    mags = np.linalg.norm(fts, axis=-1)
    np.testing.assert_allclose(mags, np.linalg.norm(ft0), rtol=1e-12)        # rounding only
    assert np.max(np.abs(np.sum(fts * normals, -1))) < 1e-12 * np.linalg.norm(ft0)
    # the total force has the same tangential part and the Hertz normal part
    np.testing.assert_allclose(np.asarray(forces), fts - N_HERTZ * normals, atol=1e-12)
    # direction: compare with the exactly rotated initial force (rotation about y by 90
    # degrees maps (x, y, z) to (z, y, -x)). Projection carries the vector exactly in the
    # plane of rotation; with a part along the axis the error is O(dphi) (dphi = 1.7e-3
    # rad per step, measured 5.5e-4 rad after 90 degrees); tolerance 2e-3 rad
    exact = np.array([ft0[2], ft0[1], -ft0[0]])
    cosang = fts[-1] @ exact / np.linalg.norm(exact) ** 2
    assert cosang > math.cos(2e-3)


# ----------------------------------------------------------------------------
# 5. gradients
# ----------------------------------------------------------------------------
def _force_of(E_c, beta_c, delta, hist, model):
    params = DEMParams.create(radius=R_S, E_c=E_c, beta_c=beta_c)
    e_star, g_star = effective_moduli(params)
    n = jnp.array([0.0, 0.0, 1.0])
    v_rel = jnp.array([0.03, -0.02, 0.2])       # approaching, sliding obliquely
    f, _ = contact_force(_law(model, beta_c, e_star, g_star), n, delta, v_rel, hist, R_EFF,
                         2e-6, 1e-6)
    return f


@pytest.mark.parametrize("model", ["thornton-yin", "mindlin-coulomb"])
def test_force_gradient_matches_finite_differences(model):
    """d F / d E_c and d F / d beta_c at an overlap (with history, micro-slip, damping)
    equal central finite differences."""
    hist = empty_history(model, ())
    for k in range(5):      # tangential loading while the overlap grows: dN != 0 below
        _, hist = contact_force(_law(model), jnp.array([0.0, 0.0, 1.0]),
                                DELTA_N * (0.95 + 0.01 * k), jnp.array([0.05, 0.0, 0.0]), hist,
                                R_EFF, 2e-6, 1e-6)
    assert 0.0 < np.linalg.norm(hist.ft) < 0.5 * MU_N
    e0, b0 = 4.4e9, 1.63e-2
    jac = jax.jacfwd(_force_of, argnums=(0, 1))(e0, b0, DELTA_N, hist, model)
    jrev = jax.jacrev(_force_of, argnums=(0, 1))(e0, b0, DELTA_N, hist, model)
    for k, (x0, h) in enumerate([(e0, 1e-5 * e0), (b0, 1e-5 * b0)]):
        args = [e0, b0]
        args[k] = x0 + h
        fp = _force_of(*args, DELTA_N, hist, model)
        args[k] = x0 - h
        fm = _force_of(*args, DELTA_N, hist, model)
        fd = (np.asarray(fp) - np.asarray(fm)) / (2 * h)
        g = np.asarray(jac[k])
        assert np.all(np.isfinite(g)) and np.linalg.norm(g) > 0
        # central differences: truncation O(h^2) ~ 1e-10, rounding ~ 1e-16/1e-5 (measured
        # 1e-11 relative); 1e-6
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
        np.testing.assert_allclose(np.asarray(jrev[k]), g, rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("delta", [-1e-6, 0.0])
def test_gradient_zero_without_contact(delta):
    """No contact: zero force, and finite (zero) gradients, also with a stale history."""
    for model in ("thornton-yin", "mindlin-coulomb"):
        empty = empty_history(model, ())
        stale = empty.replace(ft=jnp.array([1e-3, 0.0, 0.0]), mode=jnp.array(1, jnp.int32))
        if hasattr(stale, "fn"):
            stale = stale.replace(fn=jnp.array(0.1))
        for hist in (empty, stale):
            f = _force_of(4.4e9, 1.63e-2, delta, hist, model)
            np.testing.assert_array_equal(np.asarray(f), 0.0)
            g = jax.jacrev(_force_of, argnums=(0, 1, 2))(4.4e9, 1.63e-2, delta, hist, model)
            for gi in g:
                np.testing.assert_array_equal(np.asarray(gi), 0.0)


@pytest.mark.parametrize("clamp,steps_per_contact,n_steps", [(True, 500, 800),
                                                               (False, 1000, 1600)])
def test_gradient_through_impact(clamp, steps_per_contact, n_steps):
    """Reverse-mode through a whole damped impact (one lax.scan): d e / d beta_c equals a
    central difference and the derivative of the ODE solution; with the clamp, d e / d E_c
    = 0 (e depends on beta_c only)."""
    v = 1.0
    t_c = hertz_impact_theory(M_S / 2.0, R_S / 2.0, E_STAR, v)[1]
    dt = t_c / steps_per_contact
    x0, v0, w0 = normal_impact_states("pair", [v], [dt], R_S)

    def restitution(beta_c, E_c):
        prm = batch_params(1, per_run=dict(beta_c=[beta_c], E_c=[E_c]), radius=R_S, rho=RHO,
                           nu_c=NU, mu=MU, gravity=(0.0, 0.0, 0.0))
        out = simulate(prm, x0, v0, w0, jnp.array([dt]), kind="pair", model="thornton-yin",
                       n_steps=n_steps, normal_clamp=clamp)
        return (out["v"][0, 1, 0] - out["v"][0, 0, 0]) / v

    b0 = 1.63e-2
    de_db, de_de = jax.grad(restitution, argnums=(0, 1))(b0, E_C)
    h = 1e-4 * b0
    fd = (restitution(b0 + h, E_C) - restitution(b0 - h, E_C)) / (2 * h)
    # the step at which the contact ends could move under the perturbation (its force is
    # tiny, delta ~ v dt); measured agreement 1e-7, tolerance 1e-5
    assert float(de_db) == pytest.approx(float(fd), rel=1e-5)
    # and the physics: the derivative of the ODE solution of the impact (clamped -2.9255,
    # DEM at dt = t_c/500 -2.9246, 3e-4; as written -pi e / (1 - beta^2)^(3/2) = -2.9859,
    # DEM at dt = t_c/1000 -2.9844, 5e-4: the attractive tail needs the finer step, at
    # t_c/500 it is off by 2.6e-3); tolerance 2e-3
    h_ode = 1e-4
    de_db_ode = (damped_hertz_restitution(b0 + h_ode, clamp)
                 - damped_hertz_restitution(b0 - h_ode, clamp)) / (2 * h_ode)
    assert float(de_db) == pytest.approx(de_db_ode, rel=2e-3)
    if clamp:
        # e depends on beta_c only; with dt fixed a discretisation dependence on E_c remains
        # (measured |de/dE_c| E_c = 6e-5 |de/dbeta| beta); tolerance 1e-3. Without the clamp
        # the net force near separation goes like delta^(1/4) v, whose derivative in delta is
        # unbounded, so at fixed dt the discrete e is a fine sawtooth in E_c (measured: e
        # within 1.2e-5 over E_c +- 2 % at dt = t_c/1000; 5e-7 with the clamp) whose slope
        # is not small: 0.03 to 0.17 of |de/dbeta| beta at dt = t_c/2000 .. t_c/500. No
        # bound is asserted there.
        assert abs(float(de_de)) * E_C < 1e-3 * abs(float(de_db)) * b0
