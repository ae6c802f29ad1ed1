"""The normal contact laws registered beside Hertz: the linear spring-dashpot ("linear").

The reference is the damped linear oscillator, solved in closed form
(fibrejax/dem/oscillator.py, docs/model.md): a head-on impact of two equal spheres
(m* = m/2) or of a sphere on a wall (m* = m) with ``k_n``, ``e`` rebounds with exactly e
after the damped half period ``t_c = pi / sqrt(k_n/m* - (c_n/(2 m*))^2)``. The runs go
through the assembled DEM step (fibrejax.dem.system: pairs.py and walls.py with the law
resolved once in make_system), its leapfrog scheme, with the law's constants traced leaves
of DEMParams, batched with vmap (one compilation for every e and step).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _drivers import crossing_times
from fibrejax import config
from fibrejax.dem import system as dem
from fibrejax.dem.contact import ContactLaw
from fibrejax.dem.normal import NORMAL_LAWS, Linear, LinearParams
from fibrejax.dem.oscillator import damping_ratio_from_restitution
from fibrejax.dem.timestep import choose_time_step
from fibrejax.errors import ConfigError
from fibrejax.dem.params import DEMModel, DEMParams, Domain

R, RHO, K_N = 1.092e-3, 500.0, 1e5              # the paper's sphere, k_n the law's default
M = RHO * 4.0 / 3.0 * math.pi * R ** 3
BOX = (0.02, 0.02, 0.02)
RESTITUTIONS = (0.9, 0.5, 0.1)
STEPS = (100, 400)          # steps per damped half period of the pair
V0 = 1.0                    # approach speed (m/s); the linear law's e and t_c do not depend on it


def _half_period(m_eff, e):
    """t_c = pi / omega_d of the damped linear oscillator (s)."""
    zeta = float(damping_ratio_from_restitution(e))
    c = 2.0 * zeta * math.sqrt(m_eff * K_N)
    return math.pi / math.sqrt(K_N / m_eff - (c / (2.0 * m_eff)) ** 2), zeta


def _impacts():
    """Every (e, N) run of a pair (spheres 0, 1, at the box centre, approaching at V0) and
    of a sphere falling at V0 onto the bottom wall (sphere 2), in one batched program.

    Returns {(e, N): (dt, delta_pair [T], delta_wall [T], v_pair_out, v_wall_out)}.
    """
    model = DEMModel(n_fibres=3, n_per_fibre=1, domain=Domain(lengths=BOX, top_wall=False),
                     normal="linear")
    base = DEMParams.create(radius=R, rho=RHO, gravity=(0.0, 0.0, 0.0),
                            normal_constants=LinearParams.create(k_n=K_N))
    system = dem.make_system(model, base, evaluate="all")
    assert system.model.normal is Linear                 # resolved once, a static class
    runs = [(e, n) for e in RESTITUTIONS for n in STEPS]
    dts = np.array([_half_period(M / 2, e)[0] / n for e, n in runs])
    gap = 3.0 * V0 * dts.max()                           # contact within a few steps
    x = np.array([[[0.01 - R - gap / 2, 0.01, 0.01]], [[0.01 + R + gap / 2, 0.01, 0.01]],
                  [[0.005, R + gap, 0.005]]])
    v = np.array([[[V0 / 2, 0, 0]], [[-V0 / 2, 0, 0]], [[0, -V0, 0]]])
    state = dem.init_state(system, x, v)
    params = jax.tree.map(lambda *a: jnp.stack(a), *[
        base.replace(normal_constants=LinearParams.create(k_n=K_N, e=e)) for e, _ in runs])
    n_steps = int(math.sqrt(2.0) * max(STEPS)) + 40      # the wall's m* is twice the pair's

    @jax.jit
    def run(params, dt):
        def one(s, _):
            s = dem.step(s, system, params, dt)
            return s, s.spheres.x[:, 0]
        end, xs = jax.lax.scan(one, state, None, length=n_steps)
        return xs, end.spheres.v[:, 0]

    xs, vs = jax.vmap(run)(params, jnp.asarray(dts))
    xs, vs = np.asarray(xs), np.asarray(vs)
    out = {}
    for b, run_id in enumerate(runs):
        d_pair = 2 * R - np.linalg.norm(xs[b, :, 1] - xs[b, :, 0], axis=-1)
        d_wall = R - xs[b, :, 2, 1]
        out[run_id] = (dts[b], d_pair, d_wall, vs[b, 1, 0] - vs[b, 0, 0], vs[b, 2, 1])
    return out


@pytest.fixture(scope="module")
def impacts():
    return _impacts()


def _tolerance_e(zeta, omega0_dt, e):
    """Bound on |e_DEM - e| at a step dt: the dashpot force jumps from 0 to c_n v0 at the
    touch and from -c_n e v0 to 0 at the separation, and the leapfrog samples the force once
    a step, so each jump is misplaced by up to one step: an impulse error of at most
    c_n dt (1 + e) v0, i.e. 2 zeta omega_0 dt (1 + e) in e; plus the scheme's second-order
    error of the smooth part, (omega_0 dt)^2."""
    return 2.0 * zeta * omega0_dt * (1.0 + e) + omega0_dt ** 2


@pytest.mark.parametrize("kind", ["pair", "wall"])
def test_linear_law_head_on_restitution_and_contact_time(impacts, kind):
    """Measured restitution (rebound / approach speed) equals the law's e within the bound of
    the step's error (:func:`_tolerance_e`; e = 0.9, 0.5, 0.1 at 100 and 400 steps per
    contact: measured |e_DEM - e| 3.7e-5 .. 3.6e-3, bounds 7.4e-4 .. 5.2e-2), and the contact
    lasts the damped half period within one step (measured 0.05 .. 0.54 steps short); the
    duration's error falls fourfold with a fourfold smaller step (first order: measured ratios
    4.0 .. 4.2), so the runs converge to the oscillator, not to another law."""
    m_eff = M / 2 if kind == "pair" else M
    for e in RESTITUTIONS:
        t_c, zeta = _half_period(m_eff, e)
        errors = []
        for n in STEPS:
            dt, d_pair, d_wall, v_pair, v_wall = impacts[(e, n)]
            delta, v_out = (d_pair, v_pair) if kind == "pair" else (d_wall, v_wall)
            e_dem = v_out / V0                    # separated: the speeds are constant
            omega0_dt = math.sqrt(K_N / m_eff) * dt
            assert abs(e_dem - e) < _tolerance_e(zeta, omega0_dt, e), (kind, e, n, e_dem)
            t_in, t_out = crossing_times(np.concatenate([[-1.0], delta]), dt)
            errors.append(abs((t_out - t_in) - t_c))
            assert errors[-1] < dt, (kind, e, n, (t_out - t_in) / t_c - 1)
        assert errors[1] < errors[0] / 3.0, (kind, e, errors)


def test_linear_law_constants_come_from_the_config_and_set_the_step():
    """dem.normal = "linear" with dem.normal_constants: the scene's model holds the law's
    class, DEMParams its constants (the rest at their defaults); a name the law lacks, a
    value outside its range and a constant given to Hertz (which has none of its own) are
    one-line errors naming the key; the DEM step is the law's critical step (a fraction of
    the half period pi sqrt(m_s / (2 k_n))), not the Rayleigh limit of E_c."""
    from fibrejax.scene.build import build_scene, check_scene
    quick = config.from_dict({"fibres": {"n_fibres": 4, "spheres_per_fibre": 1},
                              "domain": {"size": [0.02, 0.03, 0.02]},
                              "gas": {"enabled": False}, "deposition": {"time": 0.01},
                              "dem": {"normal": "linear", "normal_constants": {"e": 0.7}}})
    scene = build_scene(quick)
    assert scene.model.normal is Linear and NORMAL_LAWS.get("linear") is Linear
    c = scene.params.normal_constants
    assert isinstance(c, LinearParams) and float(c.e) == 0.7 and float(c.k_n) == K_N
    m_s = float(scene.params.sphere_mass)
    assert scene.dt == pytest.approx(0.4 * math.pi * math.sqrt(m_s / (2 * K_N)) / 5, rel=1e-12)
    assert scene.dt == pytest.approx(choose_time_step(scene.params, False), rel=1e-12)
    for key, value, match in (
            ("dem.normal_constants", {"k": 1.0}, r"^dem\.normal_constants\.k: not a constant of "
             r"normal contact law 'linear'; allowed: k_n, e$"),
            ("dem.normal_constants", {"e": 1.5}, r"^dem\.normal_constants\.e: must be in "
             r"\[0\.001, 1\]"),
            ("dem.normal", "hertz", r"^dem\.normal_constants\.e: not a constant of normal "
             r"contact law 'hertz'; allowed: none"),
            ("dem.tangential_constants", {"mu": 0.3}, r"^dem\.tangential_constants\.mu: not a "
             r"constant of tangential contact model 'thornton-yin'; allowed: none")):
        bad = config.replace(quick, key, value)               # the config: form only
        with pytest.raises(ConfigError, match=match):
            check_scene(bad)
    # a law's constants belong to that law: the contact law refuses another's
    with pytest.raises(TypeError, match="LinearParams"):
        ContactLaw.create(1.0, 1.0, 0.5, 0.0, normal="hertz",
                          normal_constants=LinearParams.create())


@pytest.mark.slow   # ~60 s on the shared 2-core machine (one forward-mode compilation)
def test_linear_law_restitution_is_differentiable_in_its_constant():
    """d e_DEM / d e through 120 DEM steps (forward mode) equals the central finite
    difference of the same runs (the law's constant is a traced leaf: calibratable), and is
    near the oscillator's 1 (the DEM's e_DEM - e is a step error, here below 1e-2)."""
    model = DEMModel(n_fibres=2, n_per_fibre=1, domain=Domain(lengths=BOX, top_wall=False),
                     normal="linear", walls=False)
    base = DEMParams.create(radius=R, rho=RHO, gravity=(0.0, 0.0, 0.0),
                            normal_constants=LinearParams.create())
    system = dem.make_system(model, base, evaluate="all")
    dt = _half_period(M / 2, 0.5)[0] / 100
    gap = 3.0 * V0 * dt
    x = np.array([[[0.01 - R - gap / 2, 0.01, 0.01]], [[0.01 + R + gap / 2, 0.01, 0.01]]])
    v = np.array([[[V0 / 2, 0, 0]], [[-V0 / 2, 0, 0]]])
    state = dem.init_state(system, x, v)

    @jax.jit
    def restitution(e):
        p = base.replace(normal_constants=LinearParams(k_n=base.normal_constants.k_n, e=e))
        end = jax.lax.fori_loop(0, 120, lambda i, s: dem.step(s, system, p, dt), state)
        return (end.spheres.v[1, 0, 0] - end.spheres.v[0, 0, 0]) / V0

    e0, h = jnp.asarray(0.5), 1e-6
    value, slope = jax.jvp(restitution, (e0,), (jnp.ones_like(e0),))
    fd = (restitution(e0 + h) - restitution(e0 - h)) / (2 * h)
    # central differences: truncation O(h^2) ~ 1e-12, rounding ~ 1e-16 / 1e-6 = 1e-10
    np.testing.assert_allclose(float(slope), float(fd), rtol=1e-6)
    assert abs(float(value) - 0.5) < 1e-2 and abs(float(slope) - 1.0) < 0.1
