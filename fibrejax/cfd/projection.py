"""Volume-averaged incompressible gas: explicit transport, implicit drag, pressure projection.

Equations (seed paper §2.2, eqs 2.14-2.15 with constant rho_g, in the "model A"
split of docs/gas.md): on every face f of the MAC grid

  eps_f rho_g (du/dt + u.grad u) = -eps_f grad p + eps_f div(tau) - beta_f (u - vs_f)
                                   + eps_f rho_g g + f_f                       (M)
  (eps_c^{n+1} - eps_c^n)/dt + div(eps_f u^{n+1}) = 0                          (C)

u is the interstitial gas velocity, tau the plain Newtonian stress of u,
tau = mu_g (grad u + grad u^T - 2/3 (div u) I), so div tau = mu_g (lap u + 1/3 grad div u)
for constant mu_g (div u != 0 where eps varies).

Discretisation (docs/gas.md):
- advection: advective form u.grad u, second-order central differences on the
  MAC stencil (velocities averaged to the face where they are not stored);
- viscous: second-order central Laplacian and grad(div u);
- time: low-storage three-stage Runge-Kutta of Wray (as in Le & Moin 1991),
  gamma = (8/15, 5/12, 3/4), zeta = (0, -17/60, -5/12), for the explicit terms;
  each stage k (length h_k = (gamma_k + zeta_k) dt, sum h_k = dt) treats drag and
  pressure implicitly and projects onto (C):
     a_f   = eps_f rho_g + h_k beta_f
     u_hat = [eps_f rho_g (u^{k-1} + dt(gamma_k N^{k-1} + zeta_k N^{k-2}))
              + h_k (beta_f vs_f + eps_f rho_g g + f_f)] / a_f
     D(c_f G p^k) = D(eps_f u_hat) + (eps_c^{n+1} - eps_c^n)/dt,
                    c_f = eps_f^2 / (eps_f rho_g / h_k + beta_f)
     u^k = u_hat - (h_k eps_f / a_f) G p^k
  with N = -u.grad u + div(tau)/rho_g. A steady solution of the discrete
  equations is a fixed point of every stage, so steady states do not depend on dt.
  Central advection with this RK3 is linearly stable for
  u_max dt / min(dx) <= 1 and (mu/rho) dt sum(1/dx_i^2) <= 0.6 (see gas_time_step).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import defaults
from .._pytree import pytree_dataclass
from .boundary import (GasBC, apply_velocity_bc, correction_gradient, face_gradient,
                       inlet_pressure, pad_normal, pad_tangential)
from .grid import Grid, check_face_tuple, divergence
from .poisson import solve_pressure

# Wray's low-storage RK3 coefficients (Spalart, Moser & Rogers 1991; Le & Moin 1991).
RK3_GAMMA = (8.0 / 15.0, 5.0 / 12.0, 3.0 / 4.0)
RK3_ZETA = (0.0, -17.0 / 60.0, -5.0 / 12.0)

MAX_CFL = 1.0
# the advection damping acts where the gas is dilute: its weight rises from 0 at this face
# porosity to 1 at eps = 1 (damping_weight)
DAMPING_EPS_START = 0.9
MAX_VISCOUS_NUMBER = 0.6
VISCOUS_NUMBER = 0.5
"""The viscous number of :func:`gas_time_step` unless one is given (no config key)."""


@pytree_dataclass
class GasParams:
    """Gas properties and the inlet condition (all traced, SI).

    Attributes:
      rho_g: gas density (kg/m^3), constant (incompressible, docs/gas.md).
      mu_g: dynamic viscosity (Pa s).
      U_in: superficial inlet velocity (m/s), upward through y = 0.
      gravity: gravitational acceleration (m/s^2), shape (3,).
    """

    rho_g: jnp.ndarray
    mu_g: jnp.ndarray
    U_in: jnp.ndarray
    gravity: jnp.ndarray

    @staticmethod
    def create(rho_g=defaults.RHO_G, mu_g=defaults.MU_G, U_in=0.0,
               gravity=(0.0, -9.81, 0.0)) -> "GasParams":
        """Air at 20 C (seed paper §3: rho_g = 1.204 kg/m^3) by default (fibrejax.defaults,
        the config's defaults too)."""
        for name, val in (("rho_g", rho_g), ("mu_g", mu_g)):
            if isinstance(val, (int, float)) and not val > 0:
                raise ValueError(f"{name} must be > 0, got {val}")
        f = lambda x: jnp.asarray(x, dtype=jnp.result_type(float))
        g = f(gravity)
        if g.shape != (3,):
            raise ValueError(f"gravity must have shape (3,), got {g.shape}")
        return GasParams(rho_g=f(rho_g), mu_g=f(mu_g), U_in=f(U_in), gravity=g)

    @property
    def nu_g(self):
        """Kinematic viscosity mu_g / rho_g (m^2/s)."""
        return self.mu_g / self.rho_g


@pytree_dataclass
class GasState:
    """Gas fields on the MAC grid (layout in :mod:`fibrejax.cfd.grid`).

    Attributes:
      u, v, w: interstitial gas velocity on x-, y- and z-faces (m/s).
      p: pressure at cell centres (Pa), relative to the outlet reference.
      p_in: pressure on the inlet plane y = 0, shape (nx, nz) (Pa), from the momentum
        balance of the inlet half cell (:func:`inlet_half_cell_pressure`); None means
        "extrapolate p linearly" (boundary.inlet_pressure).
    """

    u: jnp.ndarray
    v: jnp.ndarray
    w: jnp.ndarray
    p: jnp.ndarray
    p_in: jnp.ndarray | None = None

    @property
    def velocity(self):
        return (self.u, self.v, self.w)


def _bc(params, bc):
    return GasBC.from_params(params) if bc is None else bc


def initial_gas_state(grid: Grid, params: GasParams, eps_face=None, bc: GasBC | None = None):
    """Plug flow v = U_in / eps_f, u = w = 0, hydrostatic p = p_out + rho_g g_y (y - Ly)."""
    bc = _bc(params, bc)
    u, v, w = grid.zeros_faces()
    ey = jnp.ones_like(v) if eps_face is None else eps_face[1]
    v = apply_velocity_bc(jnp.broadcast_to(bc.U_in / ey, v.shape), ey, bc)
    _, Y, _ = grid.cell_mesh()
    p = params.rho_g * params.gravity[1] * (Y - grid.lengths[1])
    p = p + (bc.p_out if bc.pressure_outlet else -jnp.mean(p))
    return GasState(u=u, v=v, w=w, p=p, p_in=inlet_pressure(p))


def inlet_half_cell_pressure(p, v, grid: Grid, params: GasParams, eps_y, beta_y, vs_y, f_y):
    """Pressure on the inlet plane from the momentum balance of the inlet half cell (Pa).

    The inlet face's velocity is prescribed, so its momentum equation is not solved;
    the gas in the half cell 0 < y < dy/2 still pushes on the spheres there (their drag
    is spread onto the inlet face with half a cell as control volume), and the reaction
    is carried by the inlet pressure. With model A (eq 2.15, gas inertia in the half cell
    neglected: the inlet velocity is steady):

        0 = -eps_0 dp/dy - beta_0 (v_0 - vs_0) + eps_0 rho_g g_y + f_0,
        p(0) = p_0 + (dy/2) [beta_0 (v_0 - vs_0) - f_0] / eps_0 - (dy/2) rho_g g_y.

    Without particles this is the linear (hydrostatic) extrapolation of p.
    """
    dy = grid.spacing[1]
    dpdy = (-beta_y[:, 0, :] * (v[:, 0, :] - vs_y[:, 0, :]) + f_y[:, 0, :]) / eps_y[:, 0, :] \
        + params.rho_g * params.gravity[1]
    return p[:, 0, :] - 0.5 * dy * dpdy


# --- explicit terms --------------------------------------------------------------------

def _c(f, axis):
    """Central difference numerator f[i+1] - f[i-1] along a periodic axis."""
    return jnp.roll(f, -1, axis=axis) - jnp.roll(f, 1, axis=axis)


def _lap_periodic(f, axis, d):
    return (jnp.roll(f, -1, axis=axis) - 2.0 * f + jnp.roll(f, 1, axis=axis)) / d ** 2


def _d4_periodic(f, axis):
    """Fourth difference f[i+2] - 4 f[i+1] + 6 f[i] - 4 f[i-1] + f[i-2] along a periodic axis."""
    r = lambda k: jnp.roll(f, k, axis=axis)
    return r(-2) - 4.0 * r(-1) + 6.0 * f - 4.0 * r(1) + r(2)


def _d4_rows(f):
    """The fourth difference along y (axis 1) where its five-point stencil lies inside the
    array; zero in the two rows at each end (next to the inlet and the outlet), and
    everywhere in an array of fewer than five rows."""
    if f.shape[1] < 5:
        return jnp.zeros_like(f)
    inner = f[:, 4:] - 4.0 * f[:, 3:-1] + 6.0 * f[:, 2:-2] - 4.0 * f[:, 1:-3] + f[:, :-4]
    edge = jnp.zeros_like(f[:, :2])
    return jnp.concatenate([edge, inner, edge], axis=1)


def damping_weight(eps_face, eps_start: float = DAMPING_EPS_START):
    """Where the advection damping acts: w_f = clip((eps_f - eps_start) / (1 - eps_start), 0, 1)
    per face, 0 inside a bed (eps <= 0.9), 1 in the freeboard (eps = 1). Inside a bed the
    implicit drag already damps grid-scale gas modes, and damping them there too changes
    a bubbling bed (docs/gas.md: the plateau of a bed of spheres -4 %, H/H_mf +8 %); above
    it nothing else does."""
    return tuple(jnp.clip((e - eps_start) / (1.0 - eps_start), 0.0, 1.0) for e in eps_face)


def advecting_velocities(vel, grid: Grid, bc: GasBC):
    """The velocity that carries each face family: for the x-faces (u, v at u, w at u), the
    y-faces (u at v, v, w at v) and the z-faces (u at w, v at w, w) (m/s). Components not
    stored on a face are four-point averages; the y-face entries are faces 0..ny, with
    face 0 (the prescribed inlet) 0 in the averaged components."""
    u, v, w = vel
    ny = grid.shape[1]
    up, wp = pad_tangential(u, bc), pad_tangential(w, bc)
    sv = v + jnp.roll(v, 1, axis=0)
    v_at_u = 0.25 * (sv[:, :-1] + sv[:, 1:])
    sw = w + jnp.roll(w, 1, axis=0)
    w_at_u = 0.25 * (sw + jnp.roll(sw, -1, axis=2))
    su = u + jnp.roll(u, 1, axis=2)
    u_at_w = 0.25 * (su + jnp.roll(su, -1, axis=0))
    sv = v + jnp.roll(v, 1, axis=2)
    v_at_w = 0.25 * (sv[:, :-1] + sv[:, 1:])
    su = up + jnp.roll(up, -1, axis=0)
    sw = wp + jnp.roll(wp, -1, axis=2)
    at_v = lambda s: jnp.concatenate(
        [jnp.zeros_like(v[:, :1]), 0.25 * (s[:, 1:ny + 1] + s[:, 2:ny + 2])], axis=1)
    return (u, v_at_u, w_at_u), (at_v(su), v, at_v(sw)), (u_at_w, v_at_w, w)


def advection_term(vel, grid: Grid, bc: GasBC, damping: float = 0.0, weight=None):
    """u.grad u on the faces (m/s^2), advective form, second-order central.

    The velocity components not stored on a face are four-point averages
    (:func:`advecting_velocities`). y-faces: values on faces 1..ny (the inlet entry is
    0; a wall lid entry is unused). Ghost rows from :mod:`fibrejax.cfd.boundary`.

    ``damping`` (static, kappa in [0, 1]) adds the fourth-difference dissipation of a
    third-order upwind scheme (Kawamura & Kuwahara 1984 use 3 x this), per direction j

        kappa |a_j| dx_j^3 / 12  d^4 phi / dx_j^4  ~  kappa |a_j| delta_j^4 phi / (12 dx_j),

    a the advecting velocity of the face: with kappa = 1, central plus this term is the
    third-order upwind-biased derivative less its fourth-order central part. It removes
    energy at the grid scale only (a mode of wavelength 2 dx loses kappa 4|a|/(3 dx) per
    second, one of 10 dx 0.1 % of that), so resolved flow keeps the central scheme's
    accuracy, while under-resolved shear layers (cell Reynolds numbers ~ 1e3 in a
    freeboard) cannot pile energy up at the grid scale until the step is unstable
    (docs/gas.md). In y it acts where its five-point stencil lies inside the domain.
    kappa <= 1 leaves the RK3 step stable up to cfl = 1 (gas_time_step). ``weight``: a face
    tuple multiplying the dissipation (gas_step passes :func:`damping_weight`), None = 1.
    """
    u, v, w = vel
    dx, dy, dz = grid.spacing
    ny = grid.shape[1]
    up, wp, vp = pad_tangential(u, bc), pad_tangential(w, bc), pad_normal(v, bc)
    carriers = advecting_velocities(vel, grid, bc)
    (_, v_at_u, w_at_u), (u_at_v, _, w_at_v), (u_at_w, v_at_w, _) = carriers

    adv_u = (u * _c(u, 0) / (2 * dx) + v_at_u * (up[:, 2:] - up[:, :-2]) / (2 * dy)
             + w_at_u * _c(u, 2) / (2 * dz))
    adv_w = (u_at_w * _c(w, 0) / (2 * dx) + v_at_w * (wp[:, 2:] - wp[:, :-2]) / (2 * dy)
             + w * _c(w, 2) / (2 * dz))
    vi = v[:, 1:]
    adv_vi = (u_at_v[:, 1:] * _c(vi, 0) / (2 * dx) + vi * (vp[:, 2:ny + 2] - vp[:, 0:ny]) / (2 * dy)
              + w_at_v[:, 1:] * _c(vi, 2) / (2 * dz))
    adv_v = jnp.concatenate([jnp.zeros_like(v[:, :1]), adv_vi], axis=1)
    if not damping:
        return adv_u, adv_v, adv_w

    def dissipation(f, a):
        ax, ay, az = a
        return damping / 12.0 * (jnp.abs(ax) * _d4_periodic(f, 0) / dx
                                 + jnp.abs(ay) * _d4_rows(f) / dy
                                 + jnp.abs(az) * _d4_periodic(f, 2) / dz)

    diss = [dissipation(f, a) for f, a in zip((u, v, w), carriers)]
    if weight is not None:
        diss = [wt * d for wt, d in zip(weight, diss)]
    return adv_u + diss[0], adv_v + diss[1], adv_w + diss[2]


def _viscous_interior(vel, grid: Grid, mu, bc: GasBC):
    """div(tau) on x-, z-faces and y-faces 1..ny (N/m^3)."""
    u, v, w = vel
    dx, dy, dz = grid.spacing
    ny = grid.shape[1]
    up, wp, vp = pad_tangential(u, bc), pad_tangential(w, bc), pad_normal(v, bc)
    lap_u = _lap_periodic(u, 0, dx) + (up[:, 2:] - 2 * u + up[:, :-2]) / dy ** 2 + _lap_periodic(u, 2, dz)
    lap_w = _lap_periodic(w, 0, dx) + (wp[:, 2:] - 2 * w + wp[:, :-2]) / dy ** 2 + _lap_periodic(w, 2, dz)
    vi = v[:, 1:]
    lap_v = (_lap_periodic(vi, 0, dx) + (vp[:, 2:ny + 2] - 2 * vi + vp[:, 0:ny]) / dy ** 2
             + _lap_periodic(vi, 2, dz))
    div = divergence(vel, grid)
    gdx = (div - jnp.roll(div, 1, axis=0)) / dx
    gdz = (div - jnp.roll(div, 1, axis=2)) / dz
    # zero gradient of div u across the outlet plane
    gdy = jnp.concatenate([(div[:, 1:] - div[:, :-1]) / dy, jnp.zeros_like(div[:, :1])], axis=1)
    third = 1.0 / 3.0
    return (mu * (lap_u + third * gdx), mu * (lap_v + third * gdy), mu * (lap_w + third * gdz))


def viscous_term(gas: GasState, grid: Grid, params: GasParams, bc: GasBC | None = None):
    """div(tau_g) on all faces (N/m^3): tau_g = mu_g (grad u + grad u^T - 2/3 div u I).

    For constant mu_g this is mu_g (lap u + 1/3 grad div u), central second
    order, ghosts per :class:`GasBC`. The inlet y-face (and a wall lid), where
    v is prescribed, carries the value of the adjacent interior face.
    """
    bc = _bc(params, bc)
    tx, ty_i, tz = _viscous_interior(gas.velocity, grid, params.mu_g, bc)
    if bc.pressure_outlet:
        ty = jnp.concatenate([ty_i[:, :1], ty_i], axis=1)
    else:
        ty = jnp.concatenate([ty_i[:, :1], ty_i[:, :-1], ty_i[:, -2:-1]], axis=1)
    return tx, ty, tz


def pressure_gradient(p, grid: Grid, params: GasParams | None = None, bc: GasBC | None = None,
                      p_in=None):
    """grad p on all faces, boundary faces included (Pa/m); see boundary.face_gradient.

    ``params`` only supplies the default :class:`GasBC` (p_out = 0 either way).
    ``p_in`` (GasState.p_in): the inlet-plane pressure; when given, the inlet face
    takes (p_0 - p_in) / (dy/2), the gradient of the inlet half cell's balance.
    """
    if bc is None:
        bc = GasBC.from_params(params) if params is not None else GasBC.create(0.0)
    gx, gy, gz = face_gradient(p, grid, bc)
    if p_in is not None:
        gy = gy.at[:, 0, :].set((p[:, 0, :] - p_in) / (0.5 * grid.spacing[1]))
    return gx, gy, gz


def explicit_acceleration(vel, grid: Grid, params: GasParams, bc: GasBC,
                          advection_damping: float, damping_weight=None):
    """N = -u.grad u + div(tau)/rho_g on the faces (m/s^2): the explicit part of (M)
    (``advection_damping``: :func:`advection_term`'s kappa; required, a run's is
    ``gas.advection_damping``)."""
    adv = advection_term(vel, grid, bc, advection_damping, damping_weight)
    tx, ty_i, tz = _viscous_interior(vel, grid, params.mu_g, bc)
    ty = jnp.concatenate([jnp.zeros_like(ty_i[:, :1]), ty_i], axis=1)
    rho = params.rho_g
    return tuple(-a + t / rho for a, t in zip(adv, (tx, ty, tz)))


# --- the step -----------------------------------------------------------------------------

def _zeros_if_none(x, grid):
    return grid.zeros_faces() if x is None else tuple(x)


def gas_step(gas: GasState, grid: Grid, params: GasParams, eps_c_old, eps_c_new, eps_face,
             beta_face, vs_face, f_face, dt, *, bc: GasBC | None = None, tol=None,
             advection_damping: float, maxiter: int = 200, preconditioner: str = "levels",
             tridiagonal: str = "auto"):
    """Advance the gas by dt (s): eqs 2.14-2.15 in the form (M), (C) of the module docstring.

    Args:
      gas: :class:`GasState` at t_n.
      eps_c_old, eps_c_new: cell porosity at t_n and t_{n+1}, shape (nx, ny, nz).
      eps_face: face tuple of porosity at t_{n+1}, each in (0, 1].
      beta_face: face tuple of implicit drag coefficients beta_f >= 0 (kg m^-3 s^-1);
        None means no drag.
      vs_face: face tuple of the drag-weighted solid velocity (m/s); None = 0.
      f_face: face tuple of extra explicit force per unit volume on the gas (N/m^3); None = 0.
      dt: time step (s), traced; stay under :func:`gas_time_step`.
      bc: boundary conditions (default: GasBC.from_params(params), the seed paper's).
      advection_damping: static kappa in [0, 1] of the grid-scale dissipation added to
        the central advection (:func:`advection_term`) where the gas is dilute
        (:func:`damping_weight` of eps_face); 0 = central alone. Required (keyword):
        a run's is ``gas.advection_damping`` (fibrejax.defaults.ADVECTION_DAMPING), which a
        coupled system carries.
      tol, maxiter, preconditioner, tridiagonal: pressure solver options
        (fibrejax.cfd.poisson.solve_pressure);
        tol is the relative residual ||D(eps u) + deps/dt||_2 / ||rhs||_2 per stage.

    Returns:
      (GasState at t_{n+1}, info) with info["iterations"] (3,) CG iterations per
      RK stage, info["residual"] (3,) achieved relative residuals, info["rhs_norm"]
      (3,) the 2-norms of the pressure-equation sources (1/s), and
      info["continuity"] = max |div(eps_f u^{n+1}) + (eps_c^{n+1} - eps_c^n)/dt| (1/s).
    """
    bc = _bc(params, bc)
    check_face_tuple(eps_face, grid, "eps_face")
    beta_face = _zeros_if_none(beta_face, grid)
    vs_face = _zeros_if_none(vs_face, grid)
    f_face = _zeros_if_none(f_face, grid)
    for name, ft in (("beta_face", beta_face), ("vs_face", vs_face), ("f_face", f_face)):
        check_face_tuple(ft, grid, name)
    for name, c in (("eps_c_old", eps_c_old), ("eps_c_new", eps_c_new)):
        if tuple(jnp.shape(c)) != grid.shape:
            raise ValueError(f"{name} must have shape {grid.shape}, got {tuple(jnp.shape(c))}")

    rho, g = params.rho_g, params.gravity
    shift = 0.0 if bc.closed else bc.p_out
    deps_dt = (eps_c_new - eps_c_old) / dt
    eps_y = eps_face[1]
    vel = (gas.u, apply_velocity_bc(gas.v, eps_y, bc), gas.w)
    weight = damping_weight(eps_face) if advection_damping else None

    def stage(carry, coef):
        # one RK3 stage; a lax.scan over the three stages keeps one copy of the
        # stage (and of its pressure solve) in the compiled program
        vel, p, n_prev = carry
        gamma, zeta = coef[0], coef[1]
        n_now = explicit_acceleration(vel, grid, params, bc, advection_damping, weight)
        h = (gamma + zeta) * dt
        u_hat, coeff, corr = [], [], []
        for c in range(3):
            eps, beta = eps_face[c], beta_face[c]
            a = eps * rho + h * beta
            num = (eps * rho * (vel[c] + dt * (gamma * n_now[c] + zeta * n_prev[c]))
                   + h * (beta * vs_face[c] + eps * rho * g[c] + f_face[c]))
            u_hat.append(num / a)
            corr.append(h * eps / a)
            coeff.append(h * eps * eps / a)
        u_hat[1] = apply_velocity_bc(u_hat[1], eps_y, bc)
        source = divergence(tuple(e * uh for e, uh in zip(eps_face, u_hat)), grid) + deps_dt
        p, info = solve_pressure(tuple(coeff), source, grid, bc, p0=p, tol=tol,
                                 maxiter=maxiter, preconditioner=preconditioner,
                                 tridiagonal=tridiagonal)
        grad = correction_gradient(p - shift, grid, bc)
        vel = tuple(uh - k * gr for uh, k, gr in zip(u_hat, corr, grad))
        return (vel, p, n_now), (info["iterations"], info["residual"],
                                 jnp.sqrt(jnp.sum(source ** 2)))

    coefs = jnp.asarray([RK3_GAMMA, RK3_ZETA], dtype=gas.p.dtype).T      # (3, 2)
    zeros = tuple(jnp.zeros_like(q) for q in vel)
    (vel, p, _), (iters, resid, norms) = jax.lax.scan(stage, (vel, gas.p, zeros), coefs)

    defect = divergence(tuple(e * q for e, q in zip(eps_face, vel)), grid) + deps_dt
    # the tree keeps its structure (lax.scan carries): a state built without p_in stays so
    p_in = None if gas.p_in is None else inlet_half_cell_pressure(
        p, vel[1], grid, params, eps_y, beta_face[1], vs_face[1], f_face[1])
    out = GasState(u=vel[0], v=vel[1], w=vel[2], p=p, p_in=p_in)
    info = {"iterations": iters, "residual": resid, "rhs_norm": norms,
            "continuity": jnp.max(jnp.abs(defect))}
    return out, info


# --- diagnostics and step size ----------------------------------------------------------------

def gas_time_step(grid: Grid, params: GasParams, u_max, cfl=defaults.GAS_CFL,
                  viscous_number=VISCOUS_NUMBER):
    """Largest stable gas time step (s) for the explicit terms.

    dt = 1 / ( u_max / (cfl min(dx)) + nu_g sum_i(1/dx_i^2) / viscous_number ),

    the harmonic combination of the advective limit dt_a = cfl min(dx)/u_max and
    the viscous limit dt_v = viscous_number / (nu_g sum 1/dx_i^2). With the
    central scheme and Wray's RK3 the linearised 3-D scheme is stable for
    cfl <= 1 and viscous_number <= 0.6 together (RK3 reaches sqrt(3) on the
    imaginary and -2.51 on the real axis). Drag and pressure are implicit and
    do not limit dt. u_max: largest interstitial gas speed expected (m/s), >= 0.
    The default cfl is ``gas.cfl``'s (fibrejax.defaults.GAS_CFL).
    """
    for name, val, hi in (("cfl", cfl, MAX_CFL), ("viscous_number", viscous_number,
                                                  MAX_VISCOUS_NUMBER)):
        if isinstance(val, (int, float)) and not (0.0 < val <= hi):
            raise ValueError(f"{name} must be in (0, {hi}], got {val}")
    if isinstance(u_max, (int, float)) and not u_max >= 0.0:
        raise ValueError(f"u_max must be >= 0 (m/s), got {u_max}")
    dxs = grid.spacing
    inv = (jnp.asarray(u_max, dtype=jnp.result_type(float)) / (cfl * min(dxs))
           + params.nu_g * sum(1.0 / d ** 2 for d in dxs) / viscous_number)
    return 1.0 / inv


def pressure_drop(gas: GasState, grid: Grid, bc: GasBC | None = None):
    """Inlet minus outlet pressure (Pa), as measured in the seed paper §3.

    Mean over the inlet plane of p(y=0) = (3 p[:,0] - p[:,1]) / 2 (linear
    extrapolation of the cell-centre pressure, boundary.inlet_pressure) minus
    the outlet reference pressure p_out (0 by default).
    """
    p_out = 0.0 if bc is None else bc.p_out
    p_in = inlet_pressure(gas.p) if gas.p_in is None else gas.p_in
    return jnp.mean(p_in) - p_out
