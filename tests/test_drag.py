"""Drag laws (eqs 2.17-2.20; Ergun / Wen-Yu) against hand-written references.

References are written here from the formulas (numpy, not the library code):
Dallavalle single-sphere drag, a scalar root-finder for the terminal velocity,
Ergun's and Wen-Yu's pressure gradients, and central finite differences.
"""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from fibrejax.coupling.drag import (
    DRAG_LAWS, DiFelice, DiFeliceParams, Gidaspow, GidaspowParams, constants,
    di_felice_coefficient, drag_force, gidaspow_coefficient, terminal_velocity,
    uniform_bed_pressure_gradient,
)
from fibrejax.registry import UnknownName

RHO_G, MU_G = 1.205, 1.81e-5        # air at 20 C
D_S = 2.184e-3                      # AR = 6 fibre element (Table 1)


def dallavalle_force(u, d, rho, mu):
    """Single sphere (eps = 1): F = 1/2 C_D rho (pi d^2/4) |u| u, C_D = (0.63 + 4.8/sqrt(Re))^2."""
    u = np.asarray(u, float)
    speed = np.linalg.norm(u, axis=-1)
    re = rho * d * speed / mu
    cd = (0.63 + 4.8 / np.sqrt(re)) ** 2
    return (0.5 * cd * rho * np.pi * d ** 2 / 4 * speed)[..., None] * u


def di_felice_force_by_hand(u, eps, d, rho, mu):
    """Eq 2.17 with 2.18-2.20 written literally (no regularisation)."""
    speed = np.linalg.norm(u, axis=-1)
    re = rho * d * eps * speed / mu
    cd = (0.63 + 4.8 / np.sqrt(re)) ** 2
    chi = 3.7 - 0.65 * np.exp(-(1.5 - np.log10(re)) ** 2 / 2)
    return (0.5 * cd * rho * np.pi * d ** 2 / 4 * eps ** 2 * speed * eps ** (-(chi + 1)))[..., None] * u


def ergun_by_hand(U, eps, d, rho, mu):
    """Ergun (1952): -dp/dy = 150 mu U (1-eps)^2/(eps^3 d^2) + 1.75 rho U^2 (1-eps)/(eps^3 d)."""
    return 150 * mu * U * (1 - eps) ** 2 / (eps ** 3 * d ** 2) + 1.75 * rho * U ** 2 * (1 - eps) / (eps ** 3 * d)


def test_di_felice_single_sphere_is_dallavalle():
    # slips spanning Re = rho d |u| / mu from 1e-3 to 3e4, random directions
    rng = np.random.default_rng(1)
    speeds = np.logspace(-5, 2.3, 12)
    dirs = rng.normal(size=(12, 3))
    u = speeds[:, None] * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()
    got = np.asarray(drag_force(law, p, jnp.asarray(u), 1.0, D_S, RHO_G, MU_G))
    ref = dallavalle_force(u, D_S, RHO_G, MU_G)
    # float64 algebra rearranged ((c0 sqrt|s| + c1 sqrt(nu/d))^2 vs C_D |s|): round-off ~1e-15
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)

    # eps < 1: the literal eq 2.17 (the regular rewrite must not change the value)
    for eps in (0.4, 0.55, 0.7, 0.9):
        got = np.asarray(drag_force(law, p, jnp.asarray(u), eps, D_S, RHO_G, MU_G))
        np.testing.assert_allclose(got, di_felice_force_by_hand(u, eps, D_S, RHO_G, MU_G), rtol=1e-12)


@pytest.mark.parametrize("d,rho_s", [(2.184e-3, 500.0), (3.969e-3, 500.0), (1e-4, 2500.0), (5e-3, 7800.0)])
def test_terminal_velocity_matches_root_of_drag_balance(d, rho_s):
    g = 9.81
    weight = np.pi * d ** 3 / 6 * (rho_s - RHO_G) * g

    def balance(U):
        return dallavalle_force([0.0, U, 0.0], d, RHO_G, MU_G)[1] - weight

    ref = brentq(balance, 1e-9, 1e3, xtol=1e-15, rtol=1e-14)
    got = float(terminal_velocity(d, rho_s, RHO_G, MU_G, g))
    # closed form vs bracketing root to 1e-14: agreement limited by round-off only
    assert got == pytest.approx(ref, rel=1e-10)
    if d == 2.184e-3:
        print(f"\nterminal velocity d=2.184 mm, rho_s=500: {got:.6f} m/s (brentq {ref:.6f})")


def test_terminal_velocity_refuses_bad_input():
    with pytest.raises(ValueError, match="rho_s must be > rho_g"):
        terminal_velocity(1e-3, 1.0, 1.2, 1.8e-5, 9.81)
    with pytest.raises(ValueError, match="d must be > 0"):
        terminal_velocity(-1e-3, 500.0, 1.2, 1.8e-5, 9.81)


def test_terminal_velocity_gradient_matches_fd():
    # dU_t/dc1 (a drag parameter one would calibrate): jax.grad vs central difference
    p = DiFeliceParams.create()
    f = lambda c1: terminal_velocity(D_S, 500.0, RHO_G, MU_G, 9.81, p.replace(c1=c1))
    g = float(jax.grad(f)(jnp.asarray(4.8)))
    h = 1e-5
    fd = (float(f(4.8 + h)) - float(f(4.8 - h))) / (2 * h)
    # central FD error ~h^2 f''' ~1e-10 relative, round-off ~1e-16/1e-5
    assert g == pytest.approx(fd, rel=1e-7)
    assert g < 0  # more viscous drag -> slower settling


@pytest.mark.parametrize("name", ["di_felice", "gidaspow"])
@pytest.mark.parametrize("eps", [0.45, 0.9, 1.0])
def test_zero_slip_value_and_gradients_are_finite(name, eps):
    law = DRAG_LAWS.get(name)
    p = law.default_params()
    zero = jnp.zeros(3)
    c0 = law.coefficient(p, zero, eps, D_S, RHO_G, MU_G)
    # Stokes-like limits computed by hand
    if name == "di_felice":
        ref = np.pi / 8 * 4.8 ** 2 * MU_G * D_S * eps ** -3.7
    elif eps < 0.8:   # Ergun viscous term, C_s = V_s/eps * 150 (1-eps) mu/(eps d^2)
        ref = np.pi * D_S ** 3 / 6 / eps * 150 * (1 - eps) * MU_G / (eps * D_S ** 2)
    else:             # Wen-Yu, C_s = (pi/8) d^2 rho (24 mu/(eps rho d)) eps^-2.65
        ref = np.pi / 8 * D_S * 24 * MU_G / eps * eps ** -2.65
    assert float(c0) == pytest.approx(ref, rel=1e-12)

    # Jacobian of F = C_s s at s = 0 is C_s(0) I exactly, forward and reverse mode
    force = lambda s: drag_force(law, p, s, eps, D_S, RHO_G, MU_G)
    for jac in (jax.jacfwd(force)(zero), jax.jacrev(force)(zero)):
        np.testing.assert_allclose(np.asarray(jac), ref * np.eye(3), rtol=1e-12, atol=0)
    # ... and is continuous: at |s| = 1e-10 m/s within 1e-3 (the C_s - C_s(0) ~ sqrt|s| term)
    tiny = jnp.array([3e-11, -8e-11, 5e-11])
    np.testing.assert_allclose(np.asarray(jax.jacfwd(force)(tiny)), ref * np.eye(3), rtol=1e-3,
                               atol=1e-3 * ref)

    # gradients of C_s w.r.t. slip, porosity, gas properties, diameter and law leaves: finite
    grads = jax.grad(lambda s, e, r, m, d, pp: law.coefficient(pp, s, e, d, r, m), argnums=(0, 1, 2, 3, 4, 5))(
        zero, jnp.asarray(eps), jnp.asarray(RHO_G), jnp.asarray(MU_G), jnp.asarray(D_S), p)
    for leaf in jax.tree_util.tree_leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf)))
    np.testing.assert_array_equal(np.asarray(grads[0]), 0.0)  # even function: symmetric choice


def _central_fd(f, params, name, h_rel=1e-6):
    v = float(getattr(params, name))
    h = h_rel * max(abs(v), 1.0)
    return (float(f(params.replace(**{name: jnp.asarray(v + h)})))
            - float(f(params.replace(**{name: jnp.asarray(v - h)})))) / (2 * h)


@pytest.mark.parametrize("speed,eps", [(0.0, 0.5), (3e-3, 0.45), (0.25, 0.6), (1.5, 0.8), (20.0, 0.95)])
def test_di_felice_param_gradients_match_fd(speed, eps):
    # Re = 0, ~0.2, ~22 (near chi_center, where chi is most sensitive), ~170, ~2800
    slip = jnp.array([0.3, -0.9, 0.3]) / math.sqrt(0.99) * speed
    p = DiFeliceParams.create()
    f = lambda pp: di_felice_coefficient(pp, slip, eps, D_S, RHO_G, MU_G)
    g = jax.grad(f)(p)
    c = float(f(p))
    for name in ("c0", "c1", "chi0", "chi1", "chi_center"):
        fd = _central_fd(f, p, name)
        # central FD: truncation ~h^2 ~1e-12 relative, round-off ~1e-16/h = 1e-10 -> 1e-7 of C_s
        assert float(getattr(g, name)) == pytest.approx(fd, rel=1e-6, abs=1e-7 * c), name


def test_gidaspow_reproduces_ergun_and_wen_yu_pressure_gradient():
    law = DRAG_LAWS.get("gidaspow")
    p = law.default_params()
    for eps in (0.36, 0.45, 0.6, 0.75):
        for U in (1e-3, 0.1, 1.0, 3.0):
            got = float(uniform_bed_pressure_gradient(law, p, U, eps, D_S, RHO_G, MU_G))
            # exact algebra: the coefficient must reproduce Ergun to round-off
            assert got == pytest.approx(ergun_by_hand(U, eps, D_S, RHO_G, MU_G), rel=1e-12)
    for eps in (0.8, 0.9, 0.99):
        for U in (1e-3, 0.1, 1.0, 10.0):
            # Wen-Yu beta = 3/4 C_D eps (1-eps) rho |u| / d eps^-2.65, u = U/eps interstitial;
            # steady model-A gas balance: -eps dp/dy = beta u
            u = U / eps
            re = eps * RHO_G * D_S * u / MU_G
            cd = 24 / re * (1 + 0.15 * re ** 0.687) if re < 1000 else 0.44
            beta = 0.75 * cd * eps * (1 - eps) * RHO_G * u / D_S * eps ** -2.65
            got = float(uniform_bed_pressure_gradient(law, p, U, eps, D_S, RHO_G, MU_G))
            assert got == pytest.approx(beta * u / eps, rel=1e-12)


def test_di_felice_vs_ergun_in_uniform_bed():
    """Informative ratio table; the low-Re limit is checked exactly, the rest loosely.

    Low Re: chi -> 3.7 and C_D |s| -> c1^2 mu/(rho d eps), so -dp/dy(DF)/-dp/dy(Ergun)
    -> (3/4) c1^2 / (150 (1 - eps)) eps^(2 - chi0). Elsewhere the two correlations are
    independent fits to bed data; a ratio outside [0.3, 1.5] over eps 0.4-0.7 and
    Re 0.1-1000 would mean a wrong voidage exponent or a lost factor of eps.
    """
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()
    eps_list = np.array([0.4, 0.5, 0.6, 0.7])
    re_list = np.array([0.1, 1.0, 10.0, 100.0, 1000.0])
    table = np.zeros((eps_list.size, re_list.size))
    for i, eps in enumerate(eps_list):
        for j, re in enumerate(re_list):
            U = re * MU_G / (RHO_G * D_S)   # Re of eq 2.19 = rho d eps |U/eps| / mu = rho d U / mu
            table[i, j] = float(uniform_bed_pressure_gradient(law, p, U, eps, D_S, RHO_G, MU_G)) / \
                ergun_by_hand(U, eps, D_S, RHO_G, MU_G)
        # Re = 1e-14: leading correction 2 (c0/c1) sqrt(Re) = 2.6e-8; chi dip, Ergun inertia ~0
        U0 = 1e-14 * MU_G / (RHO_G * D_S)
        low = float(uniform_bed_pressure_gradient(law, p, U0, eps, D_S, RHO_G, MU_G)) / \
            ergun_by_hand(U0, eps, D_S, RHO_G, MU_G)
        assert low == pytest.approx(0.75 * 4.8 ** 2 / (150 * (1 - eps)) * eps ** (2 - 3.7), rel=1e-6)
    print("\nDi Felice / Ergun, rows eps =", eps_list, "cols Re =", re_list)
    print(np.array2string(table, precision=3))
    assert np.all((table > 0.3) & (table < 1.5))


def test_registry_and_parameter_pytrees():
    assert set(DRAG_LAWS) >= {"di_felice", "gidaspow", "ergun_wen_yu"}
    law = DRAG_LAWS.get("di_felice")
    p = law.default_params()
    assert law is DiFelice and law.coefficient is di_felice_coefficient
    assert isinstance(p, DiFeliceParams) and len(jax.tree_util.tree_leaves(p)) == 5
    law2 = DRAG_LAWS.get("ergun_wen_yu")        # a second name of the same law
    p2 = law2.default_params()
    assert law2 is Gidaspow and law2.coefficient is gidaspow_coefficient
    assert isinstance(p2, GidaspowParams)
    with pytest.raises(UnknownName, match="unknown drag law 'stokes_typo'; registered: di_felice"):
        DRAG_LAWS.get("stokes_typo")
    # every constant documents its unit and allowed range, and the range is enforced
    for name in DRAG_LAWS:
        for key, info in constants(DRAG_LAWS.get(name).Params).items():
            assert info["unit"] == "1" and info["doc"], (name, key)
            lo, hi = info["range"]
            assert lo <= info["default"] <= hi, (name, key)
    assert constants(DiFeliceParams)["c0"]["default"] == 0.63
    with pytest.raises(ValueError, match="eps_switch"):
        GidaspowParams.create(eps_switch=1.5)
    with pytest.raises(TypeError, match="c2"):
        DiFeliceParams.create(c2=1.0)
    # a sweep over c1 with vmap: C_s at zero slip is proportional to c1^2 (Stokes-like limit)
    c1s = jnp.array([4.0, 4.8, 6.0])
    sweep = jax.vmap(lambda c1: law.coefficient(p.replace(c1=c1), jnp.zeros(3), 0.5, D_S, RHO_G, MU_G))(c1s)
    np.testing.assert_allclose(np.asarray(sweep) / np.asarray(c1s) ** 2,
                               np.pi / 8 * MU_G * D_S * 0.5 ** -3.7, rtol=1e-12)
