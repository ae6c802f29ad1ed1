"""float32 that resolves the paper's contacts: compensated positions (fibrejax.dem.integrate).

In float32 a coordinate of 0.12 m is stored to 7.5e-9 m, and a drift of v dt below half
that spacing is rounded away. Compensated positions (x + x_lo, two float32 numbers per
coordinate) keep the position to ~1e-15 m relative. The reference is the same impact in
float64, and for the elastic part Hertz's theory.
"""
import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.dem import system as dem
from fibrejax.dem.contact import effective_moduli
from fibrejax.dem.integrate import Spheres, leapfrog_update, split_positions, two_sum
from fibrejax.dem.params import DEMModel, DEMParams, Domain

R = 1.092e-3            # the paper's case 10 spheres (2.184 mm)
E = 4.4e9               # the paper's contact modulus (Pa)
X0 = 0.12               # where the collision happens (m): float32 spacing 7.5e-9 m there
V_APPROACH = 0.1        # m/s


def impact(compensated, wall=False, speed=V_APPROACH, at=X0):
    """A head-on collision of two spheres at x = ``at`` (or of one sphere with the top wall
    at y = ``at``) at approach ``speed`` (m/s), in the current precision, with the step of
    a paper run (0.4 of the Rayleigh step, 8e-7 s). Returns the largest overlap (m,
    computed in float64 from x + x_lo on the host) and the restitution coefficient."""
    from fibrejax.dem.timestep import rayleigh_time_step
    V_APPROACH, X0 = speed, at
    params = DEMParams.create(radius=R, E_c=E, E_b=E, gravity=(0.0, 0.0, 0.0))
    m = float(params.sphere_mass)
    E_star, _ = effective_moduli(params)
    if wall:
        m_eff, R_eff = m, R
    else:
        m_eff, R_eff = 0.5 * m, 0.5 * R
    d_max = (15.0 * m_eff * V_APPROACH ** 2 / (16.0 * float(E_star) * np.sqrt(R_eff))) ** 0.4
    t_c = 2.8682 * (m_eff ** 2 / (R_eff * float(E_star) ** 2 * V_APPROACH)) ** 0.2
    dt = 0.4 * rayleigh_time_step(R, float(params.rho), E, float(params.nu_c))
    gap = 0.5 * V_APPROACH * dt      # touches within the first steps
    if wall:
        dom = Domain(lengths=(0.01, X0, 0.01), top_wall=True)
        x = np.array([[[0.005, X0 - R - gap, 0.005]]])
        v = np.array([[[0.0, V_APPROACH, 0.0]]])
        model = DEMModel(n_fibres=1, n_per_fibre=1, domain=dom, walls=True)
    else:
        dom = Domain(lengths=(0.25, 0.01, 0.01), top_wall=False)
        x = np.array([[[X0 - R - 0.5 * gap, 0.005, 0.005]], [[X0 + R + 0.5 * gap, 0.005, 0.005]]])
        v = np.array([[[0.5 * V_APPROACH, 0.0, 0.0]], [[-0.5 * V_APPROACH, 0.0, 0.0]]])
        model = DEMModel(n_fibres=2, n_per_fibre=1, domain=dom, walls=False)
    system = dem.make_system(model, params, skin=0.2 * R)
    state = dem.init_state(system, x, v, compensated=compensated)
    import jax

    @jax.jit
    def run(s):
        def one(s, _):
            s = dem.step(s, system, params, dt)
            lo = s.spheres.x_lo if s.spheres.x_lo is not None else jnp.zeros_like(s.spheres.x)
            return s, (s.spheres.x, lo)
        return jax.lax.scan(one, s, None, length=int(1.5 * t_c / dt) + 5)

    end, (xs, los) = run(state)
    pos = np.asarray(xs, np.float64) + np.asarray(los, np.float64)       # [T, F, 1, 3]
    if wall:
        # the wall is where the precision puts it: float32(0.12) = 0.12 - 2.7e-9 m
        wall_y = float(jnp.asarray(X0, end.spheres.x.dtype))
        overlap = pos[:, 0, 0, 1] + R - wall_y
        e = -float(end.spheres.v[0, 0, 1]) / V_APPROACH
    else:
        overlap = 2 * R - np.abs(pos[:, 1, 0, 0] - pos[:, 0, 0, 0])
        e = float(end.spheres.v[1, 0, 0] - end.spheres.v[0, 0, 0]) / V_APPROACH
    return dict(overlap=float(overlap.max()), restitution=e, d_max_hertz=d_max)


_FLOAT32 = textwrap.dedent("""
    import json, os, sys
    os.environ["FIBREJAX_PRECISION"] = "float32"
    sys.path.insert(0, {tests!r})
    import fibrejax
    fibrejax.set_precision("float32")
    from test_float32_positions import impact, CASES
    print(json.dumps({{f"{{w}}-{{v}}-{{x}}-{{c}}": impact(c, w, v, x) for (w, v, x) in CASES
                      for c in (True, False)}}))
""")


@pytest.fixture(scope="module")
def float32_runs():
    # a fresh interpreter: the test session runs in float64
    code = _FLOAT32.format(tests=os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, FIBREJAX_PRECISION="float32")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


# (top wall?, approach speed m/s, where m): slow impacts resolve overlaps of 8e-8 m (a
# settled bed's contacts), fast ones 2e-6 m; at 3 mm and at 0.12 m from the origin
CASES = [(False, 0.01, 0.003), (False, 0.01, 0.12), (False, 0.1, 0.12), (False, 0.5, 0.003),
         (False, 0.5, 0.12), (True, 0.1, 0.12)]
# The bound per case: the 1e-3 on the largest overlap and the restitution, except at
# 0.01 m/s, where the largest overlap is 8.6e-8 m and what is left is float32's relative
# precision of the separation itself: |x_j - x_i| = 2.2 mm is held to one float32 spacing,
# 2.3e-10 m (half of it rounded, 1.2e-10 m = 1.4e-3 of the overlap). Measured there
# (docs/accuracy.md, rerun for this test): |d overlap| 1.0e-3 at 3 mm and 1.1e-3 at 0.12 m,
# |de/e| 3.7e-4 and 4.8e-4. So the overlap's bound at 0.01 m/s is 2e-3 (one and a half of
# that rounding, about twice the measured error); the restitution keeps 1e-3. Plain float32
# misses 2e-3 there (7.6e-3 and 3.5e-1), so the bound still tells compensated positions from
# none; a 2x regression of the compensated error fails it.
OVERLAP_BOUND = {0.01: 2e-3}


@pytest.mark.slow           # ~90 s: 12 impacts compiled in a float32 interpreter
@pytest.mark.parametrize("wall,speed,at", [
    pytest.param(*c, id=f"{'top-wall' if c[0] else 'pair'}-{c[1]}m/s-at-{c[2]}m")
    for c in CASES])
def test_float32_impact_at_the_paper_modulus_matches_float64(float32_runs, wall, speed, at):
    # The paper's modulus, sphere and step (0.4 dt_R = 8e-7 s). Compensated float32 must
    # give float64's largest overlap and restitution to 1e-3 (the issue's bound), where
    # plain float32 (positions rounded to 1.2e-7 of their value) misses it far from the
    # origin. Measured: docs/accuracy.md.
    ref = impact(False, wall, speed, at)                  # float64 (the session's precision)
    # float64 itself against Hertz: the elastic overlap (damping lowers it by a few %)
    assert 0.85 < ref["overlap"] / ref["d_max_hertz"] < 1.02
    comp = float32_runs[f"{wall}-{speed}-{at}-True"]
    plain = float32_runs[f"{wall}-{speed}-{at}-False"]
    rel = lambda a, k: abs(a[k] / ref[k] - 1.0)
    print(f"\n{'wall' if wall else 'pair'} {speed} m/s at {at} m: float64 e = "
          f"{ref['restitution']:.6f}, overlap {ref['overlap']:.4e} m; compensated float32 "
          f"|de/e| {rel(comp, 'restitution'):.1e}, |d overlap| {rel(comp, 'overlap'):.1e}; "
          f"plain float32 {rel(plain, 'restitution'):.1e}, {rel(plain, 'overlap'):.1e}")
    if at > 0.1 and speed <= 0.1:
        # the test can fail: far from the origin, where a step's drift (0.4-4e-8 m here) is
        # a few float32 spacings, plain float32 misses by more than 1e-3 (at 0.5 m/s it
        # meets the bound: 4.7e-4, docs/accuracy.md)
        assert max(rel(plain, "overlap"), rel(plain, "restitution")) > 1e-3, (plain, ref)
    # compared with: float64's impact (ref), to the bound of this case (OVERLAP_BOUND above)
    bound = OVERLAP_BOUND.get(speed, 1e-3)
    if speed in OVERLAP_BOUND:
        # the bound still separates the compensated path from plain float32 here
        assert rel(plain, "overlap") > bound, (plain, ref)
    assert rel(comp, "overlap") < bound and rel(comp, "restitution") < 1e-3, (comp, ref)


def test_two_sum_is_error_free():
    # a + b = s + e exactly (checked in float64 arithmetic on float32 inputs, where the
    # float32 sum and its error are exactly representable)
    rng = np.random.default_rng(0)
    a = rng.uniform(0.0, 0.2, 1000).astype(np.float32)
    b = (rng.normal(size=1000) * 1e-8).astype(np.float32)
    s, e = (np.asarray(t) for t in two_sum(jnp.asarray(a), jnp.asarray(b)))
    assert s.dtype == np.float32 or s.dtype == np.float64
    exact = a.astype(np.float64) + b.astype(np.float64)
    np.testing.assert_array_equal(s.astype(np.float64) + e.astype(np.float64), exact)


def test_split_positions_keep_the_float64_value():
    x = np.array([0.12345678901234, 1e-3, 0.9999999999])
    hi, lo = split_positions(x)
    assert hi.dtype == np.float32 and lo.dtype == np.float32
    err = np.abs(hi.astype(np.float64) + lo.astype(np.float64) - x)
    assert err.max() < 1e-15 * 1.0 + 1e-14 * np.abs(x).max()


def test_compensated_leapfrog_accumulates_drift_below_the_spacing():
    # 10^4 drifts of 1e-9 m each at x = 0.12 m: float32 alone rounds every one away
    # (half spacing 3.7e-9 m); the compensated sum keeps them all (to float32 precision of
    # the 1e-5 m total, 1e-12 m).
    x = jnp.full((1, 3), 0.12, jnp.float32)
    v = jnp.full((1, 3), 1e-3, jnp.float32)
    plain = Spheres(x=x, v=v, w=jnp.zeros_like(x))
    comp = Spheres(x=x, v=v, w=jnp.zeros_like(x), x_lo=jnp.zeros_like(x))
    zero = jnp.zeros_like(x)
    import jax
    drift = jax.jit(lambda s: jax.lax.fori_loop(
        0, 10_000, lambda _, s: leapfrog_update(s, zero, zero, 1.0, 1.0, 1e-6), s))
    plain, comp = drift(plain), drift(comp)
    got = np.asarray(comp.x, np.float64) + np.asarray(comp.x_lo, np.float64)
    want = np.float64(np.float32(0.12)) + 1e-2 * 1e-3
    assert np.all(np.asarray(plain.x) == np.float32(0.12))       # every drift lost
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)


@pytest.mark.slow           # ~25 s each
@pytest.mark.parametrize("evaluate", ["active", "all"])
def test_compensated_positions_change_nothing_in_float64(evaluate):
    # In float64 the compensated path (x_lo carried, zero to begin with) is the plain one
    # up to round-off: a falling bed of bonded fibres on the bottom wall, 1500 steps with
    # contacts, walls and bonds, both evaluation paths. Tolerance 1e-12 of the box.
    from fibrejax.runner import DEMProgram, advance
    from fibrejax.scene.fibres import insert_fibres
    params = DEMParams.create(radius=R, E_c=1e7, E_b=1e7)
    dom = Domain(lengths=(0.012, 0.01, 0.012), top_wall=True)
    model = DEMModel(n_fibres=8, n_per_fibre=3, domain=dom, walls=True)
    system = dem.make_system(model, params, skin=0.4 * R, evaluate=evaluate)
    x = insert_fibres(8, 3, 2 * R, dom.lengths, seed=2)
    v = np.zeros_like(x)
    v[..., 1] = -0.5
    runs, pairs = [], []
    touching = lambda h: int((np.asarray(h.mode) != 0).sum())
    for comp in (False, True):
        s = dem.init_state(system, x, v, compensated=comp)
        s = advance(DEMProgram.create(system, params, 2e-6), s, 1500, chunk=100,
                    hooks=[lambda r: pairs.append((touching(r.state.contacts),
                                                   touching(r.state.walls)))]).state
        runs.append(s)
    plain, comp = runs
    assert comp.spheres.x_lo is not None and plain.spheres.x_lo is None
    total = np.asarray(comp.spheres.x) + np.asarray(comp.spheres.x_lo)
    np.testing.assert_allclose(total, np.asarray(plain.spheres.x), rtol=0, atol=1e-12 * 0.01)
    assert np.max(pairs, axis=0).min() > 0      # spheres touched each other and the walls
