"""Two-body DEM test drivers: sphere-sphere and sphere-wall impacts.

The same scheme the simulator uses: forces from fibrejax.dem.contact /
fibrejax.dem.walls at x_n with the half-step velocities, then
fibrejax.dem.integrate.leapfrog_update; the whole run is one jit-compiled
lax.scan, vmapped over a batch of runs (parameters, initial states and dt may
all differ per run), so one compilation serves a whole parametrization.

Every body is a one-sphere fibre: the fibre mass in eqs 2.7-2.8 is the sphere mass.
"""
from __future__ import annotations

from functools import partial

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from fibrejax.dem.contact import ContactLaw, contact_force, effective_moduli
from fibrejax.dem.integrate import Spheres, leapfrog_update
from fibrejax.dem.tangential import empty_history
from fibrejax.dem.walls import empty_wall_history, wall_forces
from fibrejax.dem.params import DEMParams


def _pair_forces(s, hist, params, dt, model, m_f, normal_clamp):
    """Contact force/torque between sphere 0 and sphere 1 (fibre masses m_f each)."""
    r = params.radius
    x, v, w = s.x[:, 0], s.v[:, 0], s.w[:, 0]
    d = x[1] - x[0]
    dist = jnp.sqrt(jnp.sum(d * d))
    n = d / dist
    delta = 2.0 * r - dist
    lever = (r - 0.5 * delta) * n
    v_rel = (v[0] + jnp.cross(w[0], lever)) - (v[1] + jnp.cross(w[1], -lever))
    e_star, g_star = effective_moduli(params)
    law = ContactLaw.create(e_star, g_star, params.mu, params.beta_c, tangential=model,
                            normal_clamp=normal_clamp)
    f, hist = contact_force(law, n, delta, v_rel, hist, 0.5 * r, 0.5 * m_f, dt)
    tq = jnp.cross(lever, f)
    force = jnp.stack([f, -f])[:, None]
    torque = jnp.stack([tq, tq])[:, None]
    return force, torque, hist, delta, f


def _wall_forces(s, hist, params, dt, model, m_f, Ly, top_wall, normal_clamp):
    x, v, w = s.x[:, 0], s.v[:, 0], s.w[:, 0]
    f, tq, hist = wall_forces(x, v, w, params.radius, m_f, hist, params,
                              Ly, top_wall, dt, model, normal_clamp)
    f, tq = jnp.sum(f, axis=1), jnp.sum(tq, axis=1)      # both walls on each sphere
    y = x[0, 1]
    delta = params.radius - y if not top_wall else jnp.maximum(params.radius - y, y + params.radius - Ly)
    return f[:, None], tq[:, None], hist, delta, f[0]


def simulate(params, x0, v0, w0, dt, Ly=1.0, fibre_mass=None, *, kind, model, n_steps,
             top_wall=False, normal_clamp=False):
    """Run a batch of two-body problems.

    Args:
      params: DEMParams whose leaves carry a leading batch axis [B, ...].
      x0, v0, w0: initial positions, half-step velocities, spins, [B, S, 3] with
        S = 2 spheres ("pair") or S = 1 ("wall").
      dt: time step per run, [B] (s).
      Ly: top wall height (m), used when top_wall.
      fibre_mass: fibre mass per run [B] (kg) for the damping of eqs 2.7-2.8;
        default: the sphere mass (one-sphere fibres).
      kind: "pair" | "wall".
      normal_clamp: clamp the net normal force at >= 0 (contact_force's option).

    Returns:
      dict with the final velocities "v", "w" [B, S, 3] and per-step records
      "delta" [B, T] (overlap at x_n), "force" [B, T, 3] (contact force on sphere 0
      at x_n), "v_hist" [B, T, S, 3] (velocities after the kick of step n).
    """

    if fibre_mass is None:
        fibre_mass = params.sphere_mass
    return _simulate(params, x0, v0, w0, jnp.asarray(dt), jnp.asarray(Ly),
                     jnp.asarray(fibre_mass), kind=kind, model=model, n_steps=n_steps,
                     top_wall=top_wall, normal_clamp=normal_clamp)


@partial(jax.jit, static_argnames=("kind", "model", "n_steps", "top_wall", "normal_clamp"))
def _simulate(params, x0, v0, w0, dt, Ly, fibre_mass, *, kind, model, n_steps, top_wall,
              normal_clamp):
    def one(params, x0, v0, w0, dt, m_f):
        s = Spheres(x=x0[:, None], v=v0[:, None], w=w0[:, None])
        mass, inertia = params.sphere_mass, params.sphere_inertia
        if kind == "pair":
            hist0 = empty_history(model, (), x0.dtype)
        else:
            hist0 = empty_wall_history(1, model, x0.dtype)

        def step(carry, _):
            s, hist = carry
            if kind == "pair":
                force, torque, hist, delta, f0 = _pair_forces(s, hist, params, dt, model, m_f,
                                                              normal_clamp)
            else:
                force, torque, hist, delta, f0 = _wall_forces(s, hist, params, dt, model, m_f, Ly,
                                                              top_wall, normal_clamp)
            force = force + mass * params.gravity
            s = leapfrog_update(s, force, torque, mass, inertia, dt)
            return (s, hist), (delta, f0, s.v[:, 0])

        (s, _), (delta, f0, vh) = jax.lax.scan(step, (s, hist0), None, length=n_steps)
        return dict(v=s.v[:, 0], w=s.w[:, 0], delta=delta, force=f0, v_hist=vh)

    return jax.vmap(one)(params, x0, v0, w0, dt, fibre_mass)


def batch_params(n_batch, per_run=None, **scalars):
    """DEMParams with a leading batch axis [n_batch].

    ``scalars`` go to DEMParams.create and are repeated for every run; ``per_run``
    maps field names to length-n_batch sequences (one value per run).
    """
    base = DEMParams.create(**scalars)
    per_run = per_run or {}
    out = {}
    for name in base.__dataclass_fields__:
        leaf = getattr(base, name)
        if name in per_run:
            out[name] = jnp.asarray(per_run[name], leaf.dtype).reshape((n_batch,) + leaf.shape)
        else:       # (a law's constants: a pytree, None for its defaults)
            out[name] = jax.tree.map(lambda a: jnp.broadcast_to(a, (n_batch,) + a.shape), leaf)
    return DEMParams(**out)


def crossing_times(delta, dt):
    """Linearly interpolated times (s) at which the overlap turns positive and back.

    ``delta[k]`` is the overlap at t_k = k dt. Returns (t_in, t_out) for the first
    contact episode.
    """
    delta = np.asarray(delta)
    pos = np.nonzero(delta > 0)[0]
    k0, k1 = pos[0], pos[-1]
    assert np.all(delta[k0:k1 + 1] > 0), "more than one contact episode"
    t_in = (k0 - 1 + (-delta[k0 - 1]) / (delta[k0] - delta[k0 - 1])) * dt
    t_out = (k1 + delta[k1] / (delta[k1] - delta[k1 + 1])) * dt
    return t_in, t_out


def peak(values):
    """Maximum of a sampled smooth curve, refined by a parabola through 3 samples."""
    values = np.asarray(values)
    k = int(np.argmax(values))
    ym, y0, yp = values[k - 1], values[k], values[k + 1]
    denom = ym - 2.0 * y0 + yp
    return y0 - 0.125 * (yp - ym) ** 2 / denom


@partial(jax.jit, static_argnames=("model",))
def drive_contact(delta, ddisp, R_eff, m_eff, E_eff, G_eff, mu, beta_c, dt, *, model):
    """Prescribed-kinematics contact: overlap and tangential displacement per step.

    The normal is fixed, n = +z; at step k the overlap is ``delta[k]`` and sphere
    i's contact point moves by ``ddisp[k]`` (m, in the x-y plane) relative to the
    partner (v_rel = ddisp / dt). Returns the contact force on i per step [T, 3]
    and the history after each step.
    """
    n = jnp.array([0.0, 0.0, 1.0], delta.dtype)
    law = ContactLaw.create(E_eff, G_eff, mu, beta_c, tangential=model)

    def step(hist, inp):
        d, dd = inp
        f, hist = contact_force(law, n, d, dd / dt, hist, R_eff, m_eff, dt)
        return hist, (f, hist)

    _, (f, hists) = jax.lax.scan(step, empty_history(model, (), delta.dtype), (delta, ddisp))
    return f, hists


# --------------------------------------------------------------------------
# set-ups and independent references
# --------------------------------------------------------------------------
def hertz_impact_theory(m_eff, R_eff, E_eff, v):
    """Hertz (1882) elastic impact at approach speed v: (delta_max (m), t_c (s)).

    delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5) from energy conservation;
    t_c = 2 (delta_max / v) int_0^1 dx / sqrt(1 - x^(5/2)), the integral being
    (2/5) B(2/5, 1/2) = 1.47161..., i.e. t_c = 2.8682 (m*^2 / (R* E*^2 v))^(1/5).
    """
    import math
    d_max = (15.0 * m_eff * v ** 2 / (16.0 * E_eff * np.sqrt(R_eff))) ** 0.4
    integral = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
    return d_max, 2.0 * integral * d_max / v


def damped_hertz_restitution(beta, clamp=False):
    """Restitution coefficient of a Hertz contact with eq 2.7 damping, by ODE.

    In units delta = L x, t = tau s (L, tau from m*, E*, R*, v) eq 2.7 with
    K_n = 2 E* a becomes x'' = -(x^(3/2) + sqrt(5) beta x^(1/4) x') with x(0) = 0,
    x'(0) = 1, or x'' = -max(x^(3/2) + sqrt(5) beta x^(1/4) x', 0) with the
    no-attraction clamp; e = -x' when x returns to 0. No speed or material constant
    remains, so e depends on beta only. Solved by diffrax (Dopri8, an integrator
    independent of the leapfrog DEM scheme) at rtol 1e-13 / atol 1e-15, the
    separation found by a Newton root of x = 0 on the dense output (an event).
    Without the clamp the result equals exp(-pi beta / sqrt(1 - beta^2)) to ~3e-13.
    """
    return float(_damped_hertz_restitution(jnp.asarray(beta, jnp.float64), clamp))


@partial(jax.jit, static_argnames=("clamp",))
def _damped_hertz_restitution(beta, clamp):
    def rhs(t, y, args):
        x, u = y[0], y[1]
        xp = jnp.maximum(x, 0.0)
        f = xp ** 1.5 + jnp.sqrt(5.0) * beta * xp ** 0.25 * u
        if clamp:
            f = jnp.maximum(f, 0.0)
        return jnp.stack([u, -f])

    back_at_zero = diffrax.Event(lambda t, y, args, **kw: y[0],
                                 root_finder=optx.Newton(rtol=1e-13, atol=1e-15), direction=False)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs), diffrax.Dopri8(), t0=0.0, t1=20.0, dt0=1e-4,
        y0=jnp.array([0.0, 1.0]), stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-15),
        event=back_at_zero, max_steps=100_000, saveat=diffrax.SaveAt(t1=True))
    return -sol.ys[0, 1]


def normal_impact_states(kind, speeds, dts, r):
    """Initial states for head-on impacts at approach speeds ``speeds`` [B].

    "pair": two spheres on the x axis approaching each other at +-v/2;
    "wall": one sphere falling onto y = 0 at speed v. The gap is 3 v dt, so the
    contact starts within a few steps.
    """
    speeds, dts = np.asarray(speeds, float), np.asarray(dts, float)
    b = len(speeds)
    gap = 3.0 * speeds * dts
    if kind == "pair":
        x0, v0 = np.zeros((b, 2, 3)), np.zeros((b, 2, 3))
        x0[:, 0, 0], x0[:, 1, 0] = -(r + gap / 2), r + gap / 2
        v0[:, 0, 0], v0[:, 1, 0] = speeds / 2, -speeds / 2
    else:
        x0, v0 = np.zeros((b, 1, 3)), np.zeros((b, 1, 3))
        x0[:, 0, 1] = r + gap
        v0[:, 0, 1] = -speeds
    return jnp.asarray(x0), jnp.asarray(v0), jnp.zeros_like(jnp.asarray(x0))


def wall_forces_and_momentum(system, params, state, dt, n_steps):
    """``n_steps`` DEM steps from ``state`` (one compiled scan): the force of the spheres on
    the bottom and on the top wall at every step, [T, 3] each (N, the step's StepAux), and
    the spheres' total momentum sum m_s v before and after every step, [T + 1, 3] (kg m/s):
    what a per-step momentum budget compares."""
    from fibrejax.dem import system as dem
    m = float(params.sphere_mass)

    @jax.jit
    def run(s):
        def one(s, _):
            s, aux = dem.step_with_aux(s, system, params, dt)
            return s, (aux.bottom_wall_force, aux.top_wall_force, m * jnp.sum(s.spheres.v, (0, 1)))
        return jax.lax.scan(one, s, None, length=n_steps)

    end, (bottom, top, P) = run(state)
    P = np.concatenate([m * np.asarray(state.spheres.v).sum((0, 1))[None], np.asarray(P)])
    return end, np.asarray(bottom), np.asarray(top), P
