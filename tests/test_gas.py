"""Gas phase (fibrejax.cfd): MAC Navier-Stokes with implicit drag and pressure projection.

Every check compares with an independent reference: the analytic Taylor-Green
decay, the hydrostatic and Darcy momentum balances derived by hand for the
discretisation, the continuity equation (2.14), dense linear algebra, and
central finite differences for the gradients. float64 (conftest.py).
"""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fibrejax.cfd import (GasBC, GasParams, GasState, Grid, correction_gradient, divergence,
                          face_average_of_cells, gas_step, gas_time_step, initial_gas_state,
                          make_preconditioner, poisson_matvec, pressure_drop, pressure_gradient,
                          solve_pressure, viscous_term)

TOL = 1e-10  # CG relative residual used below (the float64 default)


# ----------------------------------------------------------------------------------------------
# 1. Taylor-Green vortex in the periodic x-z plane (closed slip box, field independent of y)
# ----------------------------------------------------------------------------------------------
TG_L, TG_U0, TG_T = 0.02, 0.05, 0.1          # m, m/s, s  -> Re = U0/(nu k) ~ 10
TG_PARAMS = GasParams.create(U_in=0.0, gravity=(0.0, 0.0, 0.0))
TG_BC = GasBC.create(0.0, inlet_tangential="slip", outlet="wall")
TG_K = 2 * math.pi / TG_L


def _taylor_green(n):
    """Run the TGV on an n x 2 x n grid to t = TG_T; return (ke(t), t, L2 error, iterations)."""
    grid = Grid((n, 2, n), (TG_L, 2 * TG_L / n, TG_L))
    nu = float(TG_PARAMS.nu_g)
    X, _, Z = grid.face_mesh(0)
    u0 = TG_U0 * jnp.sin(TG_K * X) * jnp.cos(TG_K * Z)
    Xw, _, Zw = grid.face_mesh(2)
    w0 = -TG_U0 * jnp.cos(TG_K * Xw) * jnp.sin(TG_K * Zw)
    gas = GasState(u=u0, v=jnp.zeros(grid.face_shapes[1]), w=w0, p=jnp.zeros(grid.shape))
    dt0 = float(gas_time_step(grid, TG_PARAMS, TG_U0, cfl=0.5, viscous_number=0.25))
    nsteps = int(math.ceil(TG_T / dt0))
    dt = TG_T / nsteps
    eps_c, eps_f = jnp.ones(grid.shape), grid.full_faces(1.0)

    def body(g, _):
        g, info = gas_step(g, grid, TG_PARAMS, eps_c, eps_c, eps_f, None, None, None, dt,
                           bc=TG_BC, tol=TOL, advection_damping=0.0)
        return g, (0.5 * jnp.mean(g.u ** 2 + g.w ** 2), info["iterations"], jnp.max(jnp.abs(g.v)))

    gT, (ke, iters, vmax) = jax.jit(lambda g: jax.lax.scan(body, g, None, length=nsteps))(gas)
    decay = math.exp(-nu * 2 * TG_K ** 2 * TG_T)
    err = jnp.sqrt(jnp.mean((gT.u - u0 * decay) ** 2 + (gT.w - w0 * decay) ** 2)) / (TG_U0 * decay)
    t = dt * np.arange(1, nsteps + 1)
    return np.asarray(ke), t, float(err), int(np.max(iters)), float(np.max(vmax)), grid


@pytest.fixture(scope="module")
def taylor_green_runs():
    return {n: _taylor_green(n) for n in (8, 16, 32)}


def test_taylor_green_decay_rate(taylor_green_runs):
    nu = float(TG_PARAMS.nu_g)
    analytic = -2 * nu * (2 * TG_K ** 2)            # KE ~ exp(-2 nu (kx^2 + kz^2) t)
    for n, (ke, t, err, iters, vmax, grid) in taylor_green_runs.items():
        rate = np.polyfit(t, np.log(ke), 1)[0]
        dx = grid.spacing[0]
        # the discrete Laplacian's eigenvalue for this mode: k^2 -> (4/dx^2) sin^2(k dx / 2)
        discrete = analytic * (4 / dx ** 2) * math.sin(TG_K * dx / 2) ** 2 / TG_K ** 2
        print(f"TGV n={n}: rate {rate:.6f} 1/s, analytic {analytic:.6f}, discrete-Laplacian "
              f"{discrete:.6f}, rel {rate / analytic - 1:.2e}; L2 err {err:.3e}; CG iters {iters}")
        # Against the analytic law: the scheme's second-order deficit is (k dx)^2/12
        # (5.1e-2 at n=8, 3.2e-3 at n=32); allow 1.2x that plus 1e-3.
        assert abs(rate / analytic - 1) <= 1.2 * (TG_K * dx) ** 2 / 12 + 1e-3
        # Against the discrete eigenvalue: what remains is time discretisation (RK3, O(dt^3))
        # and the non-gradient part of the discrete advection; both well under 1e-4.
        assert abs(rate / discrete - 1) < 1e-4
        # the field stays independent of y (no spurious v)
        assert vmax < 1e-12 * TG_U0
        # constant coefficients: the FFT/tridiagonal preconditioner is the exact inverse,
        # so one CG iteration reaches the 1e-10 tolerance
        assert iters <= 1


def test_taylor_green_order_of_accuracy(taylor_green_runs):
    errs = [taylor_green_runs[n][2] for n in (8, 16, 32)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    print(f"TGV L2 velocity errors {errs}, observed orders {orders}")
    # Central differences in space, dt ~ dx^2 when viscous-limited: the error is
    # C dx^2 + O(dx^4); the coarse pair (8 -> 16) still carries the dx^4 part,
    # hence 1.8 there and 1.9 for 16 -> 32.
    assert orders[0] >= 1.8
    assert orders[1] >= 1.9


# ----------------------------------------------------------------------------------------------
# 2-3. A vertical column: empty, and with a fixed porous slab (one compiled scan for both)
# ----------------------------------------------------------------------------------------------
COL_GRID = Grid((4, 40, 4), (0.02, 0.1, 0.02))
COL_U = 0.5
COL_PARAMS = GasParams.create(U_in=COL_U)
COL_STEPS = 30


def _run_column(*args):
    """Cast to float64 arrays first so that both column tests share one compilation."""
    return _run_column_jit(*jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), args))


@jax.jit
def _run_column_jit(eps_c, eps_f, beta_f, gas0, dt):
    def body(g, _):
        g2, info = gas_step(g, COL_GRID, COL_PARAMS, eps_c, eps_c, eps_f, beta_f, None, None, dt,
                            tol=TOL, preconditioner="constant", advection_damping=0.0)
        defect = divergence(tuple(e * q for e, q in zip(eps_f, g2.velocity)), COL_GRID)
        return g2, (pressure_drop(g2, COL_GRID), info, jnp.sqrt(jnp.sum(defect ** 2)))
    return jax.lax.scan(body, gas0, None, length=COL_STEPS)


def _check_continuity(info, defect_norm):
    # CG stops at ||r|| <= tol ||b||; the defect recomputed from the returned velocity is
    # the same residual up to round-off in the correction (factor 2 margin).
    assert np.all(np.asarray(info["residual"]) <= TOL)
    bound = 2 * TOL * np.asarray(info["rhs_norm"])[:, -1] + 1e-13
    assert np.all(np.asarray(defect_norm) <= bound)


def test_empty_column_uniform_flow_and_hydrostatic_drop():
    grid = COL_GRID
    eps_c, eps_f = jnp.ones(grid.shape), grid.full_faces(1.0)
    gas0 = initial_gas_state(grid, COL_PARAMS).replace(p=jnp.zeros(grid.shape))
    dt = gas_time_step(grid, COL_PARAMS, COL_U, cfl=0.5)
    g, (dp, info, dnorm) = _run_column(eps_c, eps_f, grid.zeros_faces(), gas0, dt)
    rho, gy, Ly = float(COL_PARAMS.rho_g), 9.81, grid.lengths[1]
    print(f"empty column: dp {float(dp[-1]):.12f} Pa vs rho g Ly {rho * gy * Ly:.12f}; "
          f"CG iterations per step {np.asarray(info['iterations']).max(axis=1)}")
    # uniform flow is an exact discrete solution: only round-off (1e-16 per op) remains
    assert float(jnp.max(jnp.abs(g.v - COL_U))) < 1e-12 * COL_U
    assert float(jnp.max(jnp.abs(g.u))) < 1e-12 * COL_U
    assert float(jnp.max(jnp.abs(g.w))) < 1e-12 * COL_U
    # pressure drop = gas hydrostatic head only (every step), to the CG tolerance
    np.testing.assert_allclose(np.asarray(dp), rho * gy * Ly, rtol=1e-9)
    # and the pressure field is the hydrostatic line p = rho g (Ly - y) everywhere
    _, Y, _ = grid.cell_mesh()
    np.testing.assert_allclose(np.asarray(g.p), np.asarray(rho * gy * (Ly - Y)), rtol=1e-9)
    _check_continuity(info, dnorm)


def test_porous_slab_darcy_balance():
    grid = COL_GRID
    nx, ny, nz = grid.shape
    dy = grid.spacing[1]
    B, eps_s = 2000.0, 0.4                       # kg m^-3 s^-1, slab porosity
    j0, j1 = 10, 22                              # slab = cells j0..j1-1 (H = 12 dy = 3 cm)
    rows = jnp.arange(ny)
    slab = jnp.broadcast_to((((rows >= j0) & (rows < j1)) * 1.0)[None, :, None], grid.shape)
    eps_c = 1.0 - (1.0 - eps_s) * slab
    eps_f = face_average_of_cells(eps_c, grid)   # 0.4 inside, 0.7 on the two edge faces
    beta_f = face_average_of_cells(B * slab, grid)
    gas0 = initial_gas_state(grid, COL_PARAMS)   # plug flow v = U_in: not yet the slab's flow
    dt = gas_time_step(grid, COL_PARAMS, COL_U / eps_s, cfl=0.5)
    g, (dp, info, dnorm) = _run_column(eps_c, eps_f, beta_f, gas0, dt)

    # Steady 1-D balance of (M) divided by eps_f on face j (momentum per unit volume of
    # mixture / eps_f): (p[j-1] - p[j]) / dy = rho g + (beta_f/eps_f) v_j + rho (adv + visc terms),
    # with eps_f v = U_in from continuity. The central advective and viscous terms telescope
    # to boundary values that cancel because the flow is uniform next to both ends; the outlet
    # face (weight dy/2) and the inlet extrapolation (dy/2) complete the hydrostatic part, so
    #   dp = rho g Ly + sum_j dy beta_j U_in / eps_j^2   over faces 1..ny-1.
    ey = np.asarray(eps_f[1][0, :, 0])
    by = np.asarray(beta_f[1][0, :, 0])
    rho, gy, Ly = float(COL_PARAMS.rho_g), 9.81, grid.lengths[1]
    expected = rho * gy * Ly + dy * np.sum(by[1:ny] * COL_U / ey[1:ny] ** 2)
    continuum = rho * gy * Ly + (j1 - j0) * dy * B * COL_U / eps_s ** 2
    iters = np.asarray(info["iterations"])
    print(f"porous slab: dp {float(dp[-1]):.10f} Pa, derived discrete balance {expected:.10f}, "
          f"continuum (sharp slab) {continuum:.4f}; CG iterations first steps {iters[:3].tolist()}, "
          f"max residual {float(np.max(info['residual'])):.2e}")
    # CG tolerance 1e-10 relative and round-off: 1e-9 relative on the drop
    np.testing.assert_allclose(float(dp[-1]), expected, rtol=1e-9)
    # steady: the drop no longer changes
    assert abs(float(dp[-1] - dp[-2])) < 1e-10 * expected
    # continuity: eps_f v = U_in on every y-face
    assert float(jnp.max(jnp.abs(eps_f[1] * g.v - COL_U))) < 1e-11 * COL_U
    # the edge faces (0.7 porosity, half drag) are the only difference to the sharp slab:
    # |continuum - discrete| = dy B U (1/eps^2 - 1/0.7^2) exactly
    assert abs(continuum - expected - dy * B * COL_U * (1 / eps_s ** 2 - 1 / 0.7 ** 2)) < 1e-9 * expected
    _check_continuity(info, dnorm)
    assert iters.max() < 50


def test_bed_touching_the_inlet_counts_its_half_cell():
    # A uniform porous bed filling the column, with twice the drag in the inlet half cell
    # 0 < y < dy/2 (a denser bottom layer, whose drag the coupling spreads onto the inlet
    # face). The inlet face's velocity is prescribed, so only the half cell's momentum
    # balance (projection.inlet_half_cell_pressure) can carry that drag into the inlet
    # pressure: dp = rho g Ly + B U Ly / eps^2 + (dy/2) B U / eps^2 exactly. A linear
    # extrapolation of the cell pressures would miss the extra (dy/2) B U / eps^2.
    # Tolerance 1e-9: CG tolerance and round-off.
    grid = COL_GRID
    B, eps_s = 2000.0, 0.4
    eps_c = jnp.full(grid.shape, eps_s)
    eps_f = face_average_of_cells(eps_c, grid)
    beta_f = tuple(jnp.full_like(e, B) for e in eps_f)
    beta_f = (beta_f[0], beta_f[1].at[:, 0, :].set(2 * B), beta_f[2])
    gas0 = initial_gas_state(grid, COL_PARAMS, eps_f)
    dt = gas_time_step(grid, COL_PARAMS, COL_U / eps_s, cfl=0.5)
    g, (dp, info, dnorm) = _run_column(eps_c, eps_f, beta_f, gas0, dt)
    rho, gy, Ly = float(COL_PARAMS.rho_g), 9.81, grid.lengths[1]
    dy = grid.spacing[1]
    expected = rho * gy * Ly + B * COL_U * (Ly + 0.5 * dy) / eps_s ** 2
    np.testing.assert_allclose(float(dp[-1]), expected, rtol=1e-9)
    extrapolated = float(jnp.mean(1.5 * g.p[:, 0] - 0.5 * g.p[:, 1]))
    np.testing.assert_allclose(expected - extrapolated, 0.5 * dy * B * COL_U / eps_s ** 2, rtol=1e-6)


# ----------------------------------------------------------------------------------------------
# 4. Mass conservation with a porosity that changes in time
# ----------------------------------------------------------------------------------------------
def test_continuity_with_changing_porosity():
    grid = Grid((8, 16, 6), (0.04, 0.08, 0.03))
    U = 0.5
    params = GasParams.create(U_in=U)
    X, Y, Z = grid.cell_mesh()
    bump = jnp.exp(-((X - 0.02) ** 2 / 0.008 ** 2 + (Y - 0.03) ** 2 / 0.01 ** 2
                     + (Z - 0.015) ** 2 / 0.006 ** 2))
    omega = 2 * math.pi * 20.0

    def eps_at(t):                                    # a "bubble" of solids breathing at 20 Hz
        return 1.0 - 0.5 * bump * (0.5 - 0.5 * jnp.cos(omega * t))

    dt = 0.5 * float(gas_time_step(grid, params, 2 * U, cfl=0.5))
    dxdz = grid.spacing[0] * grid.spacing[2]

    def body(g, n):
        e0, e1 = eps_at(n * dt), eps_at((n + 1) * dt)
        ef = face_average_of_cells(e1, grid)
        bf = face_average_of_cells(3000.0 * (1.0 - e1), grid)
        g2, info = gas_step(g, grid, params, e0, e1, ef, bf, None, None, dt, tol=TOL,
                            advection_damping=0.0)
        defect = divergence(tuple(a * b for a, b in zip(ef, g2.velocity)), grid) + (e1 - e0) / dt
        outflow = jnp.sum(ef[1][:, -1] * g2.v[:, -1]) * dxdz
        rate = jnp.sum(e1 - e0) * grid.cell_volume / dt  # d/dt of the gas volume
        return g2, (info, jnp.sqrt(jnp.sum(defect ** 2)), outflow, rate)

    run = jax.jit(lambda g: jax.lax.scan(body, g, jnp.arange(40)))
    _, (info, dnorm, outflow, rate) = run(initial_gas_state(grid, params))
    iters = np.asarray(info["iterations"])
    print(f"changing porosity: CG iterations max {iters.max()}, mean {iters.mean():.1f}; "
          f"max residual {float(np.max(info['residual'])):.2e}; "
          f"max |d eps/dt| integral {float(np.max(np.abs(rate))):.3e} m^3/s")
    # local: div(eps_f u) = -d eps / dt to the solver tolerance, every step
    _check_continuity(info, dnorm)
    # global: outflow = inflow - d/dt (gas volume); the porosity change is ~14% of the inflow
    inflow = U * grid.lengths[0] * grid.lengths[2]
    assert float(np.max(np.abs(rate))) > 0.1 * inflow
    np.testing.assert_allclose(np.asarray(outflow), inflow - np.asarray(rate), rtol=0,
                               atol=1e-9 * inflow)
    assert iters.max() < 50


# ----------------------------------------------------------------------------------------------
# 5. Reverse mode through several steps vs central finite differences
# ----------------------------------------------------------------------------------------------
def test_pressure_drop_gradient_matches_finite_differences():
    grid = Grid((4, 12, 4), (0.02, 0.06, 0.02))
    params = GasParams.create(U_in=0.5)
    X, Y, Z = grid.cell_mesh()
    slab = ((Y > 0.015) & (Y < 0.04)) * 1.0
    pert = (jnp.sin(2 * math.pi * X / 0.02) * jnp.cos(2 * math.pi * Z / 0.02)
            * jnp.exp(-((Y - 0.03) / 0.01) ** 2))
    eps0 = 1.0 - 0.55 * slab
    beta0 = face_average_of_cells(2000.0 * slab, grid)
    dt = float(gas_time_step(grid, params, 2 * 0.5 / 0.45, cfl=0.5))

    def dp(s, a):
        eps = eps0 + a * pert                      # porosity field perturbation (amplitude a)
        ef = face_average_of_cells(eps, grid)
        bf = tuple(s * b for b in beta0)           # drag coefficient scale s
        gas = initial_gas_state(grid, params, ef)

        def body(g, _):
            return gas_step(g, grid, params, eps, eps, ef, bf, None, None, dt, tol=1e-13,
                            advection_damping=0.0)[0], None
        g, _ = jax.lax.scan(body, gas, None, length=3)
        return pressure_drop(g, grid)

    # one compiled function gives the gradient and, at shifted points, the FD values
    vg = jax.jit(jax.value_and_grad(dp, argnums=(0, 1)))
    f = lambda s, a: float(vg(s, a)[0])
    s0, a0, h = 1.0, 0.05, 1e-4
    _, grad = vg(s0, a0)
    fd_s = (f(s0 + h, a0) - f(s0 - h, a0)) / (2 * h)
    fd_a = (f(s0, a0 + h) - f(s0, a0 - h)) / (2 * h)
    print(f"d dp / d s: AD {float(grad[0]):.10f}, FD {float(fd_s):.10f}; "
          f"d dp / d a: AD {float(grad[1]):.10f}, FD {float(fd_a):.10f}")
    # Central FD truncation ~h^2 f'''/6 ~ 1e-8 relative at h = 1e-4; CG noise 1e-13 / h ~ 1e-9.
    assert abs(float(grad[0]) / float(fd_s) - 1) < 1e-6
    assert abs(float(grad[1]) / float(fd_a) - 1) < 1e-6
    assert abs(float(grad[1])) > 1e-3 * abs(float(grad[0]))  # the eps path is not trivially zero


# ----------------------------------------------------------------------------------------------
# Pieces: Poisson solver, operators, time step, validation
# ----------------------------------------------------------------------------------------------
def _dense(fn, grid):
    n = grid.n_cells
    return np.asarray(jax.jit(jax.vmap(lambda e: fn(e.reshape(grid.shape)).ravel()))(jnp.eye(n)))


@pytest.mark.parametrize("outlet", ["pressure", "wall"])
def test_pressure_solver_against_dense_solve(outlet):
    grid = Grid((4, 6, 4), (0.02, 0.03, 0.016))
    bc = GasBC.create(0.0, outlet=outlet)
    rng = np.random.default_rng(1)
    coeff = tuple(jnp.asarray(0.3 + 2.7 * rng.random(s)) for s in grid.face_shapes)
    src = jnp.asarray(rng.standard_normal(grid.shape))
    if bc.closed:
        src = src - jnp.mean(src)                 # compatibility of the all-Neumann problem
    A = _dense(lambda q: poisson_matvec(q, coeff, grid, bc), grid)
    M = _dense(lambda r: make_preconditioner(coeff, grid, bc, method="thomas")(r), grid)
    # the two batched tridiagonal solvers (Thomas sweeps on CPU, LAPACK/cuSPARSE gtsv) agree
    M_lax = _dense(lambda r: make_preconditioner(coeff, grid, bc, method="lax")(r), grid)
    assert np.abs(M - M_lax).max() < 1e-12 * np.abs(M).max()
    # CG needs a symmetric operator and a symmetric positive definite preconditioner
    assert np.abs(A - A.T).max() < 1e-12 * np.abs(A).max()
    assert np.abs(M - M.T).max() < 1e-12 * np.abs(M).max()
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0
    p, info = jax.jit(lambda c, s: solve_pressure(c, s, grid, bc, tol=TOL))(coeff, src)
    if bc.closed:                                  # reference: minimum-norm (zero-mean) solution
        ref = np.linalg.lstsq(A, -np.asarray(src).ravel(), rcond=None)[0]
    else:
        ref = np.linalg.solve(A, -np.asarray(src).ravel())
    cond = np.linalg.cond(A) if not bc.closed else 1e3
    print(f"{outlet}: CG iterations {int(info['iterations'])}, residual {float(info['residual']):.2e}")
    assert float(info["residual"]) <= TOL
    # ||x - x*|| / ||x*|| <= cond(A) * relative residual
    err = np.linalg.norm(np.asarray(p).ravel() - ref) / np.linalg.norm(ref)
    assert err <= cond * TOL
    # and the pressure equation D(c G p) = s holds in the original (un-shifted) form
    g = correction_gradient(p, grid, bc)
    resid = divergence(tuple(c * q for c, q in zip(coeff, g)), grid) - src
    assert float(jnp.linalg.norm(resid)) <= 2 * TOL * float(jnp.linalg.norm(src))


def test_viscous_term_against_analytic_stress():
    """div tau for a shear wave and a compressible wave (checks the 1/3 grad div part)."""
    grid = Grid((32, 4, 32), (0.02, 0.004, 0.02))
    params = GasParams.create(mu_g=1.8e-5)
    bc = GasBC.create(0.0, inlet_tangential="slip")
    k = 2 * math.pi / 0.02
    X, _, Z = grid.face_mesh(0)
    zero = grid.zeros_faces()
    mu = float(params.mu_g)
    # shear u = sin(k z): div tau_x = -mu k^2 sin(k z)
    gas = GasState(u=jnp.sin(k * Z), v=zero[1], w=zero[2], p=jnp.zeros(grid.shape))
    tx, _, _ = viscous_term(gas, grid, params, bc=bc)
    ref = -mu * k ** 2 * jnp.sin(k * Z)
    # central second differences: relative error (k dz)^2 / 12 = 3.2e-3 at 32 cells
    assert float(jnp.max(jnp.abs(tx - ref))) < 4e-3 * mu * k ** 2
    # compressional u = sin(k x): div tau_x = mu (u_xx + 1/3 u_xx) = -4/3 mu k^2 sin(k x)
    gas = GasState(u=jnp.sin(k * X), v=zero[1], w=zero[2], p=jnp.zeros(grid.shape))
    tx, _, _ = viscous_term(gas, grid, params, bc=bc)
    ref = -4.0 / 3.0 * mu * k ** 2 * jnp.sin(k * X)
    assert float(jnp.max(jnp.abs(tx - ref))) < 4e-3 * 4.0 / 3.0 * mu * k ** 2


def test_pressure_gradient_is_exact_for_linear_pressure():
    grid = Grid((5, 8, 3), (0.05, 0.08, 0.03))
    _, Y, _ = grid.cell_mesh()
    G = -123.4                                    # Pa/m, with p = 0 on the outlet plane
    p = G * (Y - grid.lengths[1])
    gx, gy, gz = pressure_gradient(p, grid)
    assert float(jnp.max(jnp.abs(gx))) < 1e-12 and float(jnp.max(jnp.abs(gz))) < 1e-12
    # every y-face, inlet (extrapolated) and outlet (one-sided to p_out = 0) included
    np.testing.assert_allclose(np.asarray(gy), G, rtol=1e-12)
    gas = GasState(*grid.zeros_faces(), p=p)
    np.testing.assert_allclose(float(pressure_drop(gas, grid)), -G * grid.lengths[1], rtol=1e-12)


def test_time_step_is_inside_rk3_stability_region():
    """Von Neumann check of gas_time_step's limits for central differences + RK3."""
    theta = np.linspace(-math.pi, math.pi, 41)
    T = np.stack(np.meshgrid(theta, theta, theta, indexing="ij"))
    amp = lambda z: np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6)  # any 3-stage 3rd-order RK

    def worst(grid, params, u_max, cfl, vn, scale=1.0, kappa=0.0):
        dx = np.array(grid.spacing)
        dirs = [np.array(d, float) / np.linalg.norm(d)
                for d in ([1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 1, 1], 1 / dx)]
        dt = scale * float(gas_time_step(grid, params, u_max, cfl=cfl, viscous_number=vn))
        nu = float(params.nu_g)
        diff = -nu * sum(4 / dx[i] ** 2 * np.sin(T[i] / 2) ** 2 for i in range(3))
        # gas.advection_damping: kappa |a_i| (2 - 2 cos theta_i)^2 / (12 dx_i) per direction
        damp = lambda d: -kappa * sum(u_max * abs(d[i]) / (12 * dx[i])
                                      * (2 - 2 * np.cos(T[i])) ** 2 for i in range(3))
        return max(amp(dt * (diff + damp(d)
                             + 1j * sum(u_max * d[i] / dx[i] * np.sin(T[i]) for i in range(3))))
                   .max() for d in dirs)

    for grid in (Grid((10, 20, 5), (0.02, 0.05, 0.012)), Grid((8, 8, 8), (0.02, 0.02, 0.02))):
        for mu in (1e-9, 1.8e-5, 1e-3, 1e-1):             # advection- to diffusion-dominated
            for kappa in (0.0, 0.5, 1.0):                 # with the advection damping too
                assert worst(grid, GasParams.create(mu_g=mu), 2.0, 1.0, 0.6,
                             kappa=kappa) <= 1 + 1e-12
    # the limits are not loose: on cubic cells, pure advection with 15% more dt is unstable
    cubic = Grid((8, 8, 8), (0.02, 0.02, 0.02))
    assert worst(cubic, GasParams.create(mu_g=1e-12), 2.0, 1.0, 0.6, scale=1.15) > 1 + 1e-6


def test_invalid_inputs_raise():
    with pytest.raises(ValueError, match="shape"):
        Grid((4, 1, 4), (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="lengths"):
        Grid((4, 4, 4), (1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="outlet"):
        GasBC.create(1.0, outlet="open")
    with pytest.raises(ValueError, match="inlet_tangential"):
        GasBC.create(1.0, inlet_tangential="free")
    grid = Grid((4, 4, 4), (1.0, 1.0, 1.0))
    params = GasParams.create()
    with pytest.raises(ValueError, match="cfl"):
        gas_time_step(grid, params, 1.0, cfl=1.5)
    with pytest.raises(ValueError, match="viscous_number"):
        gas_time_step(grid, params, 1.0, viscous_number=0.0)
    with pytest.raises(ValueError, match="u_max"):
        gas_time_step(grid, params, -1.0)
    with pytest.raises(ValueError, match="mu_g"):
        GasParams.create(mu_g=-1.0)
    with pytest.raises(ValueError, match="preconditioner"):
        solve_pressure(grid.full_faces(1.0), jnp.zeros(grid.shape), grid, GasBC.create(0.0),
                       preconditioner="multigrid")
    with pytest.raises(ValueError, match="eps_face"):
        gas_step(initial_gas_state(grid, params), grid, params, jnp.ones(grid.shape),
                 jnp.ones(grid.shape), (jnp.ones((4, 4, 4)),) * 3, None, None, None, 1e-3,
                 advection_damping=0.0)
