"""The gas's grid-scale advection dissipation (``gas.advection_damping``, kappa).

References: the exact symbol of the fourth difference on a Fourier mode; the energy
inequality of a closed box (no inflow, no forcing: the kinetic energy cannot grow); the
Taylor-Green vortex's analytic decay (a resolved flow keeps the central scheme's accuracy).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.cfd import GasBC, GasParams, GasState, Grid, advection_term, gas_step, gas_time_step
from fibrejax.coupling.system import make_coupled_system


def test_dissipation_is_the_fourth_difference_symbol_on_a_grid_mode():
    """u = U0 uniform, v = B cos(theta i) across x: the only dissipation is that of v along
    x, kappa |U0| (2 - 2 cos theta)^2 / (12 dx) v, exactly (rounding only: 1e-12)."""
    nx, ny, nz = 16, 10, 6
    grid = Grid((nx, ny, nz), (0.032, 0.02, 0.012))
    dx = grid.spacing[0]
    bc = GasBC.create(0.0, inlet_tangential="slip")
    U0, B, kappa = 1.7, 0.3, 0.8
    for m in (1, 3, 8):                                   # 8 = the 2 dx mode
        theta = 2 * math.pi * m / nx
        i = jnp.arange(nx, dtype=jnp.float64)[:, None, None]
        u = jnp.full(grid.face_shapes[0], U0)
        v = jnp.broadcast_to(B * jnp.cos(theta * i), grid.face_shapes[1])
        w = jnp.zeros(grid.face_shapes[2])
        plain = advection_term((u, v, w), grid, bc)
        damped = advection_term((u, v, w), grid, bc, kappa)
        du, dv, dw = (np.asarray(a - b) for a, b in zip(damped, plain))
        expect = kappa * U0 * (2 - 2 * math.cos(theta)) ** 2 / (12 * dx) * np.asarray(v)
        scale = np.abs(expect).max()
        assert np.abs(du).max() <= 1e-12 * scale and np.abs(dw).max() <= 1e-12 * scale
        # interior y-faces (the inlet face 0 carries no advection)
        np.testing.assert_allclose(dv[:, 1:], expect[:, 1:], rtol=1e-12, atol=1e-12 * scale)
    # a mode along y is damped only where the five-point stencil fits (faces 2..ny-2)
    j = jnp.arange(ny + 1, dtype=jnp.float64)[None, :, None]
    v = jnp.broadcast_to(B * jnp.cos(math.pi * j), grid.face_shapes[1])   # the 2 dy mode
    u = jnp.zeros(grid.face_shapes[0])
    dv = np.asarray(advection_term((u, v, w), grid, bc, 1.0)[1]
                    - advection_term((u, v, w), grid, bc)[1])
    dy = grid.spacing[1]
    expect = np.abs(np.asarray(v)) * 16.0 / (12 * dy) * np.asarray(v)
    np.testing.assert_allclose(dv[:, 2:ny - 1], expect[:, 2:ny - 1], rtol=1e-12)
    assert np.all(dv[:, [0, 1, ny - 1, ny]] == 0.0)


def _closed_box_energy(kappa, steps=100, n=12, speed=3.0):
    """A random velocity field at cell Reynolds number ~900 in a closed box (slip walls
    in y, periodic x and z, air): the kinetic energy sum(u^2)/2 after each step."""
    L = n * 4.4e-3                                       # the quickstart's cell, 4.4 mm
    grid = Grid((n, n, n), (L, L, L))
    params = GasParams.create(U_in=0.0, gravity=(0.0, 0.0, 0.0))
    bc = GasBC.create(0.0, inlet_tangential="slip", outlet="wall")
    rng = np.random.default_rng(0)
    vel = [jnp.asarray(speed * rng.standard_normal(s)) for s in grid.face_shapes]
    eps_c, eps_f = jnp.ones(grid.shape), grid.full_faces(1.0)
    gas = GasState(u=vel[0], v=vel[1], w=vel[2], p=jnp.zeros(grid.shape))
    # a vanishing step projects the field onto the divergence-free one
    gas, _ = gas_step(gas, grid, params, eps_c, eps_c, eps_f, None, None, None, 1e-12, bc=bc,
                      advection_damping=0.0)
    dt = float(gas_time_step(grid, params, 3 * speed, cfl=0.5))
    ke = lambda g: 0.5 * (jnp.sum(g.u ** 2) + jnp.sum(g.v ** 2) + jnp.sum(g.w ** 2))

    def body(g, _):
        g, _ = gas_step(g, grid, params, eps_c, eps_c, eps_f, None, None, None, dt, bc=bc,
                        advection_damping=kappa)
        return g, ke(g)

    _, series = jax.jit(lambda g: jax.lax.scan(body, g, None, length=steps))(gas)
    return float(ke(gas)), np.asarray(series)


def test_closed_box_at_high_cell_reynolds_number_loses_energy_only_with_damping():
    """No inflow and no forcing: the exact solution's kinetic energy can only fall. The
    central scheme alone creates energy at the grid scale and blows up (the failure of
    bonded AR 6 beds fluidized at 1.8 m/s, docs/accuracy.md, in a box); with kappa = 1 the
    energy falls at every step. (Measured: kappa = 0 non-finite within 100 steps, also at
    a third of the step; kappa = 1 falls monotonically.)"""
    ke0, central = _closed_box_energy(0.0)
    assert not (np.isfinite(central).all() and central.max() <= ke0)
    ke0, damped = _closed_box_energy(1.0)
    assert np.isfinite(damped).all()
    assert np.all(np.diff(np.concatenate([[ke0], damped])) < 0.0)


def test_taylor_green_keeps_its_decay_rate_with_damping():
    """The resolved Taylor-Green vortex (32 cells per wavelength, Re ~ 10) decays at the
    analytic rate 4 nu k^2 within the central scheme's own bound, 1.2 (k dx)^2 / 12 + 1e-3
    (tests/test_gas.py), with kappa = 1: its estimate, kappa |a| theta^4 / (12 dx) for
    theta = k dx, is 8e-4 of the rate."""
    L, U0, T, n = 0.02, 0.05, 0.1, 32
    k = 2 * math.pi / L
    params = GasParams.create(U_in=0.0, gravity=(0.0, 0.0, 0.0))
    bc = GasBC.create(0.0, inlet_tangential="slip", outlet="wall")
    grid = Grid((n, 2, n), (L, 2 * L / n, L))
    X, _, Z = grid.face_mesh(0)
    Xw, _, Zw = grid.face_mesh(2)
    gas = GasState(u=U0 * jnp.sin(k * X) * jnp.cos(k * Z), v=jnp.zeros(grid.face_shapes[1]),
                   w=-U0 * jnp.cos(k * Xw) * jnp.sin(k * Zw), p=jnp.zeros(grid.shape))
    dt0 = float(gas_time_step(grid, params, U0, cfl=0.5, viscous_number=0.25))
    steps = int(math.ceil(T / dt0))
    dt = T / steps
    eps_c, eps_f = jnp.ones(grid.shape), grid.full_faces(1.0)

    def body(g, _):
        g, _ = gas_step(g, grid, params, eps_c, eps_c, eps_f, None, None, None, dt, bc=bc,
                        advection_damping=1.0)
        return g, 0.5 * jnp.mean(g.u ** 2 + g.w ** 2)

    _, ke = jax.jit(lambda g: jax.lax.scan(body, g, None, length=steps))(gas)
    rate = np.polyfit(dt * np.arange(1, steps + 1), np.log(np.asarray(ke)), 1)[0]
    analytic = -4 * float(params.nu_g) * k ** 2
    dx = grid.spacing[0]
    assert abs(rate / analytic - 1) <= 1.2 * (k * dx) ** 2 / 12 + 1e-3


def test_damping_outside_zero_one_is_refused():
    """kappa > 1 leaves the RK3 region at cfl = 1 (tests/test_gas.py); the config and
    the coupled system refuse it, naming the key."""
    from fibrejax.config import from_dict
    from fibrejax.errors import ConfigError
    with pytest.raises(ConfigError, match="advection_damping"):
        from_dict({"gas": {"advection_damping": 1.5}})
    assert from_dict({"gas": {"advection_damping": 1.0}}).gas.advection_damping == 1.0
    with pytest.raises(ValueError, match="advection_damping"):
        make_coupled_system(None, None, advection_damping=-0.1)


def test_damping_acts_only_where_the_gas_is_dilute():
    """The weight is 0 for face porosities <= 0.9 and 1 at eps = 1 (linear between): a gas
    step through a uniform bed of eps 0.6 with kappa = 1 is bit-for-bit the central one,
    while in empty gas (eps = 1) the same random field is damped."""
    from fibrejax.cfd.projection import damping_weight
    weights = damping_weight((jnp.asarray([0.5, 0.9, 0.95, 1.0]),))[0]
    np.testing.assert_allclose(np.asarray(weights), [0.0, 0.0, 0.5, 1.0], atol=1e-12)
    grid = Grid((8, 10, 6), (0.035, 0.044, 0.026))
    params = GasParams.create(U_in=0.5)
    rng = np.random.default_rng(1)
    vel = [jnp.asarray(2.0 * rng.standard_normal(s)) for s in grid.face_shapes]
    gas = GasState(u=vel[0], v=vel[1], w=vel[2], p=jnp.zeros(grid.shape))
    dt = float(gas_time_step(grid, params, 6.0, cfl=0.5))
    for eps, same in ((0.6, True), (1.0, False)):
        eps_c, eps_f = jnp.full(grid.shape, eps), grid.full_faces(eps)
        beta = grid.full_faces(0.0)
        step = lambda kappa: gas_step(gas, grid, params, eps_c, eps_c, eps_f, beta, None, None,
                                      dt, advection_damping=kappa)[0]
        a, b = step(0.0), step(1.0)
        diff = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(a.velocity, b.velocity))
        assert (diff == 0.0) if same else (diff > 1e-3)
